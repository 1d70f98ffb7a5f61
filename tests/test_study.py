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

SUBSET = ["noise", "bump", "envmap_latlong", "gbuffer", "noise_coordinate", "bump_amplitude",
          "bump_latitude", "envmap_parallax"]


def read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def params(row):
    return dict(kv.split("=", 1) for kv in row["parameters"].split("; "))


def own(rows):
    """cltex's rows of a Pareto study's CSV (peers carry peer=... in their parameters)."""
    return [r for r in rows if "peer" not in params(r)]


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
            mine = own(rows)                    # the front is cltex's; peers are never on it
            assert all(r["pareto"] == "0" for r in rows if r not in mine)
            flagged = [i for i, r in enumerate(mine) if r["pareto"] == "1"]
            t = [float(r["time_s"]) for r in mine]
            e = [float(r["error"]) for r in mine]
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
    for r in own(rows):
        p = params(r)
        by[(p["lattice"], p["dtype"], p["footprint"], p["points"])][float(p["octaves"])] = \
            float(r["error"])
    hash_point, hash_band = (by[("hash", "float32", f, "float64")]
                             for f in ("none", "0.7071 pixel"))
    by = {k[1:]: v for k, v in by.items() if k[0] == "perlin"}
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
    # the hash lattice against its own reference: the same fall, the same band limit
    herrs = [hash_point[o] for o in whole]
    assert all(a > b for a, b in zip(herrs, herrs[1:])), herrs
    assert hash_band[top] < hash_point[top] and hash_band[top] < 1.5 * min(herrs)


def test_latlong_error_falls_with_cube_size_and_supersampling(quick):
    rows = own(read(quick[0] / "study_envmap_latlong.csv"))
    err = {(params(r)["filter"], params(r)["supersample"], int(params(r)["cube"])):
           float(r["error"]) for r in rows}
    sizes = sorted({k[2] for k in err})
    seamless = [err[("seamless", "1", n)] for n in sizes]
    assert all(a > b for a, b in zip(seamless, seamless[1:])), seamless
    assert all(err[("nearest", "1", n)] > err[("seamless", "1", n)] for n in sizes)
    # a cube larger than the lat-long's texels aliases at one lookup per texel; the
    # solid-angle supersampling averages it away
    assert err[("seamless", "auto", sizes[-1])] < 0.6 * err[("seamless", "1", sizes[-1])]


def test_bump_error_falls_with_height_resolution(quick):
    rows = read(quick[0] / "study_bump.csv")
    by = defaultdict(dict)
    for r in own(rows):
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
    analytic = [float(r["error"]) for r in own(rows) if params(r)["scheme"] == "analytic"]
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


# The peers' adapters and references (cltex.study_peers, cltex.study_peer_refs) ---------------
def test_latlong_reference_is_the_room_at_texel_centres():
    from cltex import envmap as E
    from cltex import envmap_reference as ER
    from cltex.study_cases import ENV_SQUARES, latlong_reference
    H = 6
    ref = latlong_reference(H, 1)
    u, v = np.meshgrid((np.arange(2 * H) + 0.5) / (2 * H), (np.arange(H) + 0.5) / H)
    want = E.room_radiance(ER.latlong_direction(u, v), ENV_SQUARES).reshape(H, 2 * H, 3)
    np.testing.assert_allclose(ref, want, rtol=0, atol=1e-12)
    # endpoints: column 0 at u = 0 and the last at u = 1 (the seam, -Z, both)
    ends = latlong_reference(H, 1, endpoints=True)
    np.testing.assert_allclose(ends[:, 0], ends[:, -1], atol=1e-12)


def test_numpy_bump_peer_is_blinn_central_in_float32():
    from cltex import bump as B
    from cltex.gbuffer import sphere_gbuffer
    from cltex.study_peers import bump_numpy
    f = S.bump_height(0.002)
    gb = sphere_gbuffer(40, 40)
    tex = S.height_array(f, 128)
    H, W = tex.shape
    u, v = gb.uv[..., 0].astype(np.float64), gb.uv[..., 1].astype(np.float64)
    d, du, dv = B.derivatives_reference(tex.astype(np.float64), u, v, scheme="central")
    want = B.perturb_reference(gb, d, du, dv, strength=1.0)
    got = bump_numpy(gb, tex)
    assert got.dtype == np.float32 and got.shape == gb.normal.shape
    m = gb.mask > 0.5
    assert np.all(got[~m] == 0)
    assert B.angle_deg(got[m], want[m]).max() < 2e-3          # float32 rounding, degrees


def _peer(name):
    from cltex.study_peers import peer_module
    mod, why = peer_module(name)
    if mod is None:
        pytest.skip(why)
    return mod


@pytest.mark.parametrize("name", ["FastNoiseLite", "FastNoiseSIMD"])
def test_peer_noise_references_match_the_peers(name):
    """Each float64 reference reproduces its peer's float32 output near the origin (where
    float32 positions are exact to 1e-7 cells), so the study's peer errors are the
    peers' own: 1-octave and 5-octave fBm, 4000 points."""
    from cltex import study_peer_refs as PR
    from cltex import study_peers as SP
    _peer("pyfastnoiselite.pyfastnoiselite" if name == "FastNoiseLite" else "pyfastnoisesimd")
    peer = {p[0]: p for p in SP.NOISE_PEERS}[name]
    _, _, factory, layout, ref = peer
    pts = (np.random.default_rng(3).random((4000, 2)) * 9).astype(np.float32)
    for octaves in (1, 5):
        gen, _ = factory(octaves)
        out = np.asarray(gen(layout(pts))[:len(pts)], np.float64)
        want = ref(pts.astype(np.float64), octaves)
        assert np.abs(out - want).max() < 1e-5, (name, octaves)
        assert want.std() > 0.1                                   # not a flat function
    assert PR.fbm_amplitude(5) == pytest.approx(1.9375)


def test_gl_reflect_peer_matches_the_float64_sampler():
    """The GL peer's seamless cube lookups agree with cltex's float64 reference sampler
    (GL's bilinear weights are 8-bit fixed point on llvmpipe: a few 1e-3)."""
    _peer("moderngl")
    from cltex import envmap as E
    from cltex import envmap_reference as ER
    from cltex.gbuffer import sphere_gbuffer
    from cltex.study_peers import GLReflect, gl_context
    if gl_context()["ctx"] is None:
        pytest.skip(gl_context()["note"])
    gb = sphere_gbuffer(32, 32)
    cube = E.procedural("room", 16, squares=5)
    got = GLReflect(gb, cube.faces(), "seamless")()
    m = gb.mask > 0.5
    n, v = gb.normal[m].astype(np.float64), gb.view_dir[m].astype(np.float64)
    r = 2 * np.sum(n * v, -1, keepdims=True) * n - v
    want = ER.sample_cube(cube.data, r, "seamless")
    assert np.abs(got[m] - want).max() < 0.02
    assert np.all(got[~m] == 0)


def test_peers_are_drawn_beside_the_front_not_on_it(tmp_path):
    """A peer row (series kind PEER_SERIES) that beats every cltex variant is still not on
    the CSV's front, and the chart with it and its note is written."""
    from cltex.study_charts import cltex_front, pareto_chart, write_csv
    from cltex.study_results import PEER_SERIES, Chart, Measurement
    rows = [Measurement("a", ("cltex", ""), {"k": 1}, 2e-3, 0.1, "u"),
            Measurement("b", ("cltex", ""), {"k": 2}, 4e-3, 0.05, "u"),
            Measurement("c", ("cltex", ""), {"k": 3}, 5e-3, 0.2, "u"),
            Measurement("peer 1", ("Peer", PEER_SERIES), {"peer": "x 1.0"}, 1e-3, 0.01, "u")]
    assert cltex_front(rows) == [0, 1]
    chart = Chart("t", "time", "error", notes=("Peer: x 1.0",))
    write_csv(tmp_path / "s.csv", rows, chart)
    assert [r["pareto"] for r in read(tmp_path / "s.csv")] == ["1", "1", "0", "0"]
    pareto_chart(tmp_path / "s.png", rows, chart, quick=True)
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
