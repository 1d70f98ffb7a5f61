"""Study of diffuse IBL (cltex/ibl.py): irradiance error against time per variant, and SH
error against the sun's share of the probe's energy.

    .venv/bin/python bench/ibl.py            # -> docs/study_ibl.png, docs/study_ibl_sun.png
    .venv/bin/python bench/ibl.py --suns     # extract_sun on every real probe here (a table)

Error: max and mean relative |E - E_ref| / E_ref over a Fibonacci grid of GRID normals and
the RGB channels, E_ref = ibl.irradiance_reference (every texel, float64), world frame
render.ENV_FROM_WORLD. Time: host arrays in, host arrays out, projection (or cube build) +
evaluation at RENDER_NORMALS (a 1024^2 render's worth) new random unit normals, on the
StinsonBeach probe (lat-long 512 x 1024: the size sets the cost, not the content): one-off
= a fresh process, the call timed after import and after loading the probe and making the
normals (kernel binaries in the disk cache, as after any first use), ONE_OFF_RUNS processes
per variant; repeated = REPEATS interleaved rounds over all variants in one process. Both
reported as the best and the median: the 2-core machine is shared and other sessions' load
comes in bursts (seen: the same call 0.11 s, then 0.59 s a second later), so the charts use
the best. Variants: SH order 1..4 evaluated by NumPy (sh_irradiance,
clamped at 0), SH order 2 by the kernel (sh9_evaluate), the exact convolution sampled at a
size^2 cube's texel centres looked up with the seamless bilinear filter (irradiance_cube
+ envmap.sample).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cltex import envmap as E  # noqa: E402
from cltex import ibl  # noqa: E402
from cltex.ibl_reference import luminance, texel_nodes  # noqa: E402
from cltex.render import ENV_FROM_WORLD as F  # noqa: E402

BPY = Path("/work/bpy-venv/lib/python3.11/site-packages/bpy")
STINSON = BPY / "lib/usd/hdx/resources/textures/StinsonBeach.hdr"
STUDIO = BPY / "5.0/datafiles/studiolights/world/courtyard.exr"
GRID = 2000
RENDER_NORMALS = 1 << 20
REPEATS = 5                  # interleaved rounds over the variants; best and median reported
ONE_OFF_RUNS = 3             # fresh processes per variant; best and median reported
VARIANTS = [("sh", 1), ("sh", 2), ("sh9-kernel", 2), ("sh", 3), ("sh", 4),
            ("cube", 4), ("cube", 8), ("cube", 16), ("cube", 32)]


def fibonacci(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    p = np.pi * (1 + 5 ** 0.5) * i
    return np.stack([r * np.cos(p), r * np.sin(p), z], 1)


def random_normals(n: int, seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def run_variant(kind: str, k: int, env, normals) -> np.ndarray:
    """(N, 3) irradiance of ``env`` at world ``normals`` by one variant, host to host."""
    if kind == "sh":
        return np.maximum(ibl.sh_irradiance(ibl.sh_project(env, k, F), normals), 0)
    if kind == "sh9-kernel":
        return ibl.sh9_evaluate(ibl.sh_project(env, 2, F), normals)
    return E.sample(ibl.irradiance_cube(env, k, F), normals)


def label(kind: str, k: int) -> str:
    return {"sh": f"SH order {k} ({(k + 1) ** 2})", "sh9-kernel": "SH9 kernel",
            "cube": f"cube {k}^2"}[kind]


def probes():
    out = {}
    if STINSON.is_file():
        out["StinsonBeach.hdr"] = E.load(STINSON)
    if STUDIO.is_file():
        out["courtyard.exr (Blender)"] = E.load(STUDIO)
    out[f"procedural sky 128^2 (sun {E.SUN_INTENSITY:g})"] = E.procedural("sky", 128)
    return out


def errors(envs, grid):
    rows = {}
    for name, env in envs.items():
        ref = ibl.irradiance_reference(env, grid, F)
        for kind, k in VARIANTS:
            r = np.abs(run_variant(kind, k, env, grid) - ref) / ref
            rows[(name, kind, k)] = (float(r.max()), float(r.mean()))
    return rows


ONE_OFF = """
import sys, time, json, numpy as np
sys.path.insert(0, {root!r}); sys.path.insert(0, {bench!r})
from ibl import run_variant, random_normals, STINSON
from cltex import envmap as E
env = E.load(STINSON); n = random_normals({n}, 7)
t = time.perf_counter(); run_variant({kind!r}, {k}, env, n); print(json.dumps(time.perf_counter() - t))
"""


def timings(env):
    n = random_normals(RENDER_NORMALS, 1)
    one = {v: [] for v in VARIANTS}
    for _ in range(ONE_OFF_RUNS):
        for kind, k in VARIANTS:
            code = ONE_OFF.format(root=str(ROOT), bench=str(ROOT / "bench"), n=RENDER_NORMALS, kind=kind, k=k)
            one[(kind, k)].append(json.loads(subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True,
                check=True).stdout.strip().splitlines()[-1]))
    for kind, k in VARIANTS:
        run_variant(kind, k, env, n)
    rep = {v: [] for v in VARIANTS}
    for _ in range(REPEATS):                # rounds over every variant: side by side
        for kind, k in VARIANTS:
            rep[(kind, k)].append(_timed(lambda: run_variant(kind, k, env, n)))
    rows = {v: (min(one[v]), float(min(rep[v])), float(np.median(one[v])), float(np.median(rep[v])))
            for v in VARIANTS}
    # the parts: projection alone, cached coefficients, evaluation alone
    parts = {}
    c9 = ibl.sh_project(env, 2, F)
    for name, fn in [("sh_project order 2", lambda: ibl.sh_project(env, 2, F)),
                     ("irradiance_sh9 (cached)", lambda: ibl.irradiance_sh9(env, F)),
                     ("sh9_evaluate 1M normals", lambda: ibl.sh9_evaluate(c9, n)),
                     ("sh_irradiance order 2, 1M normals", lambda: ibl.sh_irradiance(c9, n)),
                     ("irradiance_cube 16", lambda: ibl.irradiance_cube(env, 16, F)),
                     ("extract_sun", lambda: ibl.extract_sun(env, F))]:
        fn()
        rep = []
        for _ in range(REPEATS):
            t = time.perf_counter()
            fn()
            rep.append(time.perf_counter() - t)
        parts[name] = float(min(rep))
    sky = E.procedural("sky", 256)
    parts["sh_project order 2, 256^2 cube"] = float(np.min([_timed(lambda: ibl.sh_project(sky, 2, F))
                                                               for _ in range(5)]))
    return rows, parts


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def sun_sweep(grid):
    """(share, SH9 max error, SH9 max error after extract_sun) per sun_intensity."""
    base = E.procedural("sky", 128, sun_intensity=0.0)
    def y(env):           # the probe's energy: sum of luminance x solid angle
        _, omega, values = texel_nodes(env)
        return float(luminance(values) @ omega)
    y0 = y(base)
    out = []
    for s in [0, 2, 5, 10, 15, 20, 25, 30, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 30000, 100000]:
        env = E.procedural("sky", 128, sun_intensity=float(s))
        share = 1 - y0 / y(env)
        ref = ibl.irradiance_reference(env, grid, F)
        sh = np.maximum(ibl.sh_irradiance(ibl.sh_project(env, 2, F), grid), 0)
        e_sh = float((np.abs(sh - ref) / ref).max())
        sun, rest = ibl.extract_sun(env, F)
        if sun is None:
            e_split, e_exact = e_sh, float("nan")     # nothing extracted
        else:
            light = np.maximum(grid @ np.array(sun.direction), 0)[:, None] * np.array(sun.color)
            sh2 = np.maximum(ibl.sh_irradiance(ibl.sh_project(rest, 2, F), grid), 0) + light
            e_split = float((np.abs(sh2 - ref) / ref).max())
            exact = ibl.irradiance_reference(rest, grid, F) + light
            e_exact = float((np.abs(exact - ref) / ref).max())
        out.append((s, share, e_sh, e_split, e_exact, sun is not None))
    return out


def pareto(points):
    """Indices of the points no other beats in both time and error (lower is better)."""
    keep = []
    for i, (t, e) in enumerate(points):
        if not any((t2 <= t and e2 <= e) and (t2, e2) != (t, e) for t2, e2 in points):
            keep.append(i)
    return sorted(keep, key=lambda i: points[i][0])


def charts(err, tim, sweep):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(k[0] for k in err))
    fig, axes = plt.subplots(1, len(names), figsize=(5.6 * len(names), 5.2), sharey=True)
    colours = {"sh": "tab:blue", "sh9-kernel": "tab:purple", "cube": "tab:green"}
    for ax, name in zip(np.atleast_1d(axes), names):
        pts = []
        for kind, k in VARIANTS:
            one, rep = tim[(kind, k)][:2]
            emax, emean = err[(name, kind, k)]
            pts.append((rep, emax))
            ax.scatter(rep, emax, color=colours[kind], marker="o")
            ax.scatter(one, emax, facecolors="none", edgecolors=colours[kind], marker="o")
            ax.plot([rep, one], [emax, emax], color=colours[kind], lw=0.5, alpha=0.6)
            ax.scatter(rep, emean, color=colours[kind], marker="x")
            text = {"sh": f"SH{k}", "sh9-kernel": "SH2k", "cube": f"C{k}"}[kind]
            off = {"sh": (-4, 5), "sh9-kernel": (-4, -12), "cube": (5, -10)}[kind]
            if (kind, k) == ("sh", 3):
                text, off = "SH3 (= SH2)", (4, 5)
            ax.annotate(text, (rep, emax), fontsize=7, xytext=off, textcoords="offset points",
                        ha="right" if off[0] < 0 else "left")
        front = pareto(pts)
        ax.plot([pts[i][0] for i in front], [pts[i][1] for i in front], "k--", lw=1, label="Pareto front (max)")
        ax.axhline(0.03, color="tab:red", lw=0.8, label="3%")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("time, s, best of runs: filled repeated, hollow one-off\n(1M normals, 512x1024 probe)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("relative error vs exact (o max, x mean)")
    axes[0].legend(fontsize=8, loc="lower left")
    axes[-1].text(0.98, 0.98, "SHk: SH order k, NumPy eval\nSH2k: SH9, kernel eval (sh9_evaluate)\n"
                  "SH3 = SH2: A_3 = 0\nCn: exact convolution at an n^2 cube,\n   seamless bilinear lookup",
                  transform=axes[-1].transAxes, fontsize=7, va="top", ha="right",
                  bbox=dict(facecolor="white", alpha=0.8, lw=0.3))
    fig.suptitle("Diffuse IBL: irradiance error against time (projection + evaluation, host to host)", fontsize=11)
    fig.tight_layout()
    fig.savefig(ROOT / "docs/study_ibl.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    share = np.array([r[1] for r in sweep])
    ax.plot(share * 100, [r[2] for r in sweep], "o-", label="SH9 of the whole probe")
    ax.plot(share * 100, [r[3] for r in sweep], "s-", label="extract_sun, then SH9 of the rest + sun light")
    ax.plot(share * 100, [r[4] for r in sweep], "^:", color="gray",
            label="extract_sun, exact irradiance of the rest + sun light\n(the floor: a 3-degree disc as a directional light)")
    ax.axhline(0.03, color="tab:red", lw=0.8, label="3%")
    e = np.array([r[2] for r in sweep])
    above = np.flatnonzero(e > 0.03)
    i = int(above[0]) if len(above) else 0
    if i:       # the first crossing, interpolated between the two sweep points around it
        x = share[i - 1] + (0.03 - e[i - 1]) / (e[i] - e[i - 1]) * (share[i] - share[i - 1])
        ax.axvline(x * 100, color="tab:red", lw=0.6, ls=":")
        ax.annotate(f"SH9 passes 3% at {x * 100:.1f}% share", (x * 100, 0.03), fontsize=8,
                    xytext=(6, -16), textcoords="offset points", color="tab:red")
    ax.set_yscale("log")
    ax.set_xlabel("sun's share of the probe's energy, % (procedural sky, sun_intensity swept)")
    ax.set_ylabel("max relative error vs exact irradiance")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("SH9 ringing on a bright sun", fontsize=11)
    fig.tight_layout()
    fig.savefig(ROOT / "docs/study_ibl_sun.png", dpi=110)
    plt.close(fig)


def real_suns() -> int:
    """``--suns``: extract_sun on every real probe here: where the sun is (world frame of
    cltex render: elevation above the +Z horizon, azimuth atan2(y, x)), its size and share,
    the split's exactness and SH9's max error before and after (1000 normals)."""
    grid = fibonacci(1000)
    paths = [STINSON] + sorted((BPY / "5.0/datafiles/studiolights/world").glob("*.exr"))
    print("probe | peak/median | elevation, azimuth deg | diameter deg | sun share | "
          "split error (of max E) | SH9 max err before | after")
    for path in paths:
        if not path.is_file():
            continue
        env = E.load(path)
        _, omega, values = texel_nodes(env)
        total = float(luminance(values) @ omega)
        ref = ibl.irradiance_reference(env, grid, F)
        sh = np.maximum(ibl.sh_irradiance(ibl.sh_project(env, 2, F), grid), 0)
        before = float((np.abs(sh - ref) / ref).max())
        sun, rest = ibl.extract_sun(env, F)
        if sun is None:
            print(f"{path.name} | - | no sun | | | | {before * 100:.1f}% |")
            continue
        d = np.array(sun.direction)
        light = np.maximum(grid @ d, 0)[:, None] * np.array(sun.color)
        split = ibl.irradiance_reference(rest, grid, F) + light
        after = np.maximum(ibl.sh_irradiance(ibl.sh_project(rest, 2, F), grid), 0) + light
        share = float(luminance(np.array([sun.color]))[0] / total)
        print(f"{path.name} | {sun.peak_ratio:.0f} | {math.degrees(math.asin(d[2])):.1f}, "
              f"{math.degrees(math.atan2(d[1], d[0])):.1f} | {sun.angular_diameter:.2f} | "
              f"{share * 100:.1f}% | {np.abs(split - ref).max() / ref.max() * 100:.3f}% | "
              f"{before * 100:.1f}% | {(np.abs(after - ref) / ref).max() * 100:.1f}%")
    return 0


def main() -> int:
    if "--suns" in sys.argv[1:]:
        return real_suns()
    grid = fibonacci(GRID)
    envs = probes()
    err = errors(envs, grid)
    tim, parts = timings(envs.get("StinsonBeach.hdr", next(iter(envs.values()))))
    sweep = sun_sweep(grid)
    charts(err, tim, sweep)
    print("variant | one-off s best (median) | repeated s best (median) | "
          + " | ".join(f"{n} max / mean" for n in envs))
    for kind, k in VARIANTS:
        one, rep, one_med, rep_med = tim[(kind, k)]
        cells = " | ".join(f"{err[(n, kind, k)][0] * 100:.2f}% / {err[(n, kind, k)][1] * 100:.3f}%" for n in envs)
        print(f"{label(kind, k)} | {one:.3f} ({one_med:.3f}) | {rep:.3f} ({rep_med:.3f}) | {cells}")
    print()
    for name, t in parts.items():
        print(f"{name}: {t * 1e3:.1f} ms (repeated, best of {REPEATS})")
    print()
    print("sun_intensity | share | SH9 max err | extract_sun + SH9 | extract_sun + exact | sun found")
    for s, share, e1, e2, e3, found in sweep:
        print(f"{s} | {share * 100:.1f}% | {e1 * 100:.2f}% | {e2 * 100:.2f}% | {e3 * 100:.2f}% | {found}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
