"""The speed/accuracy study (cltex/study.py): the Pareto front on synthetic sets, the files
``run_study`` writes, and properties of the measured errors at the quick sizes.

The properties are the ones the methods must have, not today's figures: errors fall with
octaves up to the pixel footprint's limit (and the band limit never lets them rise
again), with height-array resolution for the first-order schemes, with supersampling; the
float64 kernels beat float32 where rounding is the error. The stability thresholds pinned
at the end are those bench/RESULTS_study.md documents, with margins for the quick sizes.
"""

import csv
import sys
from collections import defaultdict

import numpy as np
import pytest

from cltex import study as S
from cltex.errors import InputError

SUBSET = ["noise", "bump", "gbuffer", "noise_coordinate", "bump_amplitude", "bump_latitude",
          "envmap_parallax"]


def read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def params(row):
    return dict(kv.split("=", 1) for kv in row["parameters"].split("; "))


def curves(rows, key, x):
    """{variant group: [(x, error), ...] sorted by x} for a stability map's CSV."""
    out = defaultdict(list)
    for r in rows:
        out[r[key]].append((float(r[x]), float(r["error"])))
    return {k: sorted(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def quick(tmp_path_factory, runtime):
    out = tmp_path_factory.mktemp("study")
    paths = S.run_study(out, quick=True, techniques=SUBSET, progress=False, runtime=runtime)
    return out, paths


# The Pareto front ----------------------------------------------------------------------------
def brute_front(t, e):
    """Points no other beats (<= in both, < in one); of exact duplicates the first."""
    keep = []
    for i in range(len(t)):
        if not (np.isfinite(t[i]) and np.isfinite(e[i])):
            continue
        beaten = any(t[j] <= t[i] and e[j] <= e[i] and ((t[j], e[j]) != (t[i], e[i]) or j < i)
                     for j in range(len(t)) if j != i)
        if not beaten:
            keep.append(i)
    return sorted(keep, key=lambda i: (t[i], e[i]))


def test_pareto_front_hand_made():
    t = [1.0, 2.0, 3.0, 4.0, 5.0, 0.5]
    e = [5.0, 3.0, 4.0, 1.0, 1.0, 9.0]
    # 2 is beaten by 1 (faster and better), 4 by 3 (same error, slower)
    assert S.pareto_front(t, e).tolist() == [5, 0, 1, 3]
    assert S.pareto_front([], []).tolist() == []
    assert S.pareto_front([1.0, np.nan, 2.0], [2.0, 0.1, np.inf]).tolist() == [0]


def test_pareto_front_matches_brute_force():
    rng = np.random.default_rng(7)
    for trial in range(200):
        n = int(rng.integers(1, 30))
        t = np.round(rng.random(n) * 5, 1)          # rounded: ties and duplicates occur
        e = np.round(rng.random(n) * 5, 1)
        front = S.pareto_front(t, e)
        assert front.tolist() == brute_front(t, e), (t, e)
        assert np.all(np.diff(t[front]) >= 0) and np.all(np.diff(e[front]) < 0)


def test_pareto_front_rtol_drops_small_gains_only():
    t, e = [1.0, 2.0, 3.0, 4.0], [1.0, 0.995, 0.5, 0.499]
    assert S.pareto_front(t, e).tolist() == [0, 1, 2, 3]
    assert S.pareto_front(t, e, rtol=0.01).tolist() == [0, 2]
    rng = np.random.default_rng(3)
    for _ in range(50):
        t, e = rng.random(20), rng.random(20)
        loose = set(S.pareto_front(t, e).tolist())
        assert set(S.pareto_front(t, e, rtol=0.05).tolist()) <= loose
    with pytest.raises(InputError, match="times, errors"):
        S.pareto_front([1, 2], [1])
    with pytest.raises(InputError, match="rtol"):
        S.pareto_front([1], [1], rtol=1.0)


# run_study -----------------------------------------------------------------------------------
def test_run_study_writes_a_csv_and_a_png_per_study(quick):
    out, paths = quick
    assert paths == [out / f"study_{n}.{ext}" for n in SUBSET for ext in ("csv", "png")]
    for p in paths:
        assert p.stat().st_size > 0
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for name in SUBSET:
        rows = read(out / f"study_{name}.csv")
        assert rows
        cols = list(rows[0])
        if name in S.TECHNIQUES:
            assert cols == ["variant", "parameters", "time_s", "error", "error_unit", "pareto"]
            assert all(float(r["time_s"]) > 0 for r in rows)
            assert len({r["variant"] for r in rows}) == len(rows)
            flagged = [i for i, r in enumerate(rows) if r["pareto"] == "1"]
            t = [float(r["time_s"]) for r in rows]
            e = [float(r["error"]) for r in rows]
            assert sorted(flagged) == sorted(S.pareto_front(t, e, S.FRONT_RTOL).tolist())
        else:
            assert cols[:2] == ["variant", "parameters"] and cols[3:] == ["error", "error_unit"]
        assert all(np.isfinite(float(r["error"])) and float(r["error"]) >= 0 for r in rows)


def test_run_study_rejects_unknown_names(tmp_path):
    with pytest.raises(InputError, match="techniques: expected one or more of noise"):
        S.run_study(tmp_path, quick=True, techniques=["noise", "voxels"])
    with pytest.raises(InputError, match="techniques"):
        S.run_study(tmp_path, quick=True, techniques=[])
    assert not list(tmp_path.iterdir())


def test_progress_without_tqdm_prints_a_line_per_variant(monkeypatch, capsys, runtime):
    monkeypatch.setitem(sys.modules, "tqdm", None)      # import tqdm -> ImportError
    points, _ = S.measure("envmap_parallax", quick=True, progress=True, runtime=runtime)
    err = capsys.readouterr().err.splitlines()
    n = len(S.QUICK.par_ratios)
    want = [f"study envmap_parallax [{i}/{n}" for i in range(1, n + 1)]
    assert [ln.split("]")[0] for ln in err] == want
    assert len(points) == 2 * n


# Properties of the errors ---------------------------------------------------------------------
def test_noise_error_falls_with_octaves_up_to_the_footprint(quick):
    rows = read(quick[0] / "study_noise.csv")
    by = defaultdict(dict)
    for r in rows:
        p = params(r)
        by[(p["dtype"], p["footprint"], p["points"])][float(p["octaves"])] = float(r["error"])
    point, band = by[("float32", "none", "float64")], by[("float32", "1 pixel", "float64")]
    limit = 1 + np.log2(1 / (2 * S.NOISE_PIXEL))                # 5 octaves at 1/32 cell/pixel
    whole = sorted(o for o in point if o == int(o) and o <= limit)
    errs = [point[o] for o in whole]
    assert len(errs) >= 4 and all(a > b for a, b in zip(errs, errs[1:])), errs
    # the band limit never lets the error rise again: every count past the limit is the limit
    counts = sorted(band)
    assert all(band[b] <= band[a] * (1 + 1e-6) for a, b in zip(counts, counts[1:]))
    top = max(counts)
    assert top > limit and band[top] == pytest.approx(band[limit], rel=1e-6)
    assert band[top] < point[top]                                # the aliasing removed
    p32 = by[("float32", "none", "float32")]                     # points rounded near 1: no loss
    assert all(p32[o] == pytest.approx(point[o], rel=1e-3) for o in point)
    if ("float64", "none", "float64") in by:                     # same sums, other precision
        f64 = by[("float64", "none", "float64")]
        assert all(f64[o] == pytest.approx(point[o], rel=1e-3) for o in point)


def test_bump_error_falls_with_height_resolution(quick):
    rows = read(quick[0] / "study_bump.csv")
    by = defaultdict(dict)
    for r in rows:
        p = params(r)
        if p["scheme"] != "analytic":
            by[(p["scheme"], p["dtype"])][int(p["height"].split("x")[0])] = float(r["error"])
    for (scheme, dtype), errs in by.items():
        widths = sorted(errs)
        e = [errs[w] for w in widths]
        if scheme in ("backward", "forward"):                    # first order: ~ 1 / width
            assert all(a > 1.5 * b for a, b in zip(e, e[1:])), (scheme, dtype, e)
        else:                                                    # down to the formula floor
            assert all(b <= a * 1.01 for a, b in zip(e, e[1:])), (scheme, dtype, e)
            assert e[-1] < 0.2 * e[0]
    analytic = [float(r["error"]) for r in rows if params(r)["scheme"] == "analytic"]
    assert max(analytic) <= min(by[("central", "float32")].values()) * 1.01


def test_gbuffer_error_falls_with_supersampling(quick):
    rows = read(quick[0] / "study_gbuffer.csv")
    ks = [int(params(r)["supersample"]) for r in rows]
    errs = [float(r["error"]) for r in rows]
    assert ks == sorted(ks) and all(a > 1.5 * b for a, b in zip(errs, errs[1:])), errs
    # each level pays for itself: with fixed costs growing as k^2 (the pixels it shades;
    # the measured times are the machine's, so the CSV's own flag is not asserted here)
    # every level is on the front, each cutting the error by more than FRONT_RTOL
    cost = [float(k * k) for k in ks]
    assert S.pareto_front(cost, errs, S.FRONT_RTOL).tolist() == list(range(len(rows)))


def test_float64_beats_float32_where_rounding_is_the_error(quick, fp64):
    coord = curves(read(quick[0] / "study_noise_coordinate.csv"), "variant", "coordinate")
    for (c, e32), (_, e64) in zip(coord["cltex float32"], coord["cltex float64"]):
        assert e64 < 1e-3 * e32, c
    amp = curves(read(quick[0] / "study_bump_amplitude.csv"), "variant", "amplitude")
    (a, e32), (_, e64) = amp["analytic float32"][0], amp["analytic float64"][0]
    assert a <= 1e-5 and e64 < e32


# Documented thresholds (bench/RESULTS_study.md) ------------------------------------------------
def test_noise_coordinate_thresholds(quick):
    coord = curves(read(quick[0] / "study_noise_coordinate.csv"), "variant", "coordinate")
    # cltex float32 stays under the 1e-4 target to 1.2e7 cells; naive positions pass it by 1e4
    assert max(e for _, e in coord["cltex float32"]) < 1e-5
    naive = dict(coord["naive float32 positions"])
    assert all(e > 1e-4 for c, e in naive.items() if c > 1e4)
    assert all(e < 1e-4 for c, e in naive.items() if c < 1e2)


def test_bump_amplitude_thresholds(quick):
    amp = dict(curves(read(quick[0] / "study_bump_amplitude.csv"), "variant", "amplitude")
               ["analytic float32"])
    # the first-order formula: ~0.009 degrees at A = 0.01, ~0.9 at A = 0.1 (grows as A^2)
    assert 0.005 < amp[0.01] < 0.012 and 0.5 < amp[0.1] < 1.5
    assert 60 < amp[0.1] / amp[0.01] < 140
    assert amp[1e-5] < 3e-5                                      # the float32 G-buffer floor


def test_bump_latitude_thresholds(quick):
    lat = curves(read(quick[0] / "study_bump_latitude.csv"), "variant", "pole_distance_deg")
    assert max(e for _, e in lat["analytic float32"]) < 0.1      # fine up to the pole
    w = 2 * S.QUICK.amp_width
    array = lat[f"central {w}x{w // 2} float32"]
    # a uv height array fails within about a texel row (180 / (w / 2) degrees) of the pole
    row = 180.0 / (w // 2)
    assert all(e > 0.5 for d, e in array if d < row / 2)
    assert all(e < 0.05 for d, e in array if d > 3 * row)


def test_envmap_parallax_thresholds(quick):
    par = curves(read(quick[0] / "study_envmap_parallax.csv"), "variant", "radius_ratio")
    far = dict(par["infinitely distant cube map"])
    box = dict(par["box-projected (parallax-corrected)"])
    assert all(e < 0.02 for e in box.values())                   # the filtering floor
    assert all(far[r] > 0.04 for r in far if r >= 0.1)
    assert all(far[r] > 3 * box[r] for r in far if r >= 0.1)
