"""Noise throughput, cltex against FastNoiseSIMD, FastNoiseLite and NumPy, in one run.

Two units, both stated in every row: **points/s** (one fractal value per point, whatever
its octave count) and **octave evaluations/s** (points x octaves). Cases: 2D and 3D, 1 and
8 octaves of fBm (lacunarity 2, gain 0.5), on a 1024 x 1024 grid (cltex:
``noise_image(..., band_limit=False)``) and on 1M random float32 points (``noise_at``),
64 lattice cells per axis; cltex with Perlin's table (the default, seed 0 = Perlin's
reference) and with the hash lattice (``Noise(lattice="hash")``); then turbulence,
ridged and the gradient on the 3D points.

  cltex          the public calls, host NumPy arrays in and out (default device)
  FastNoiseSIMD  pyfastnoisesimd, PerlinFractal, all cores (numWorkers = CPUs):
                 ``genFromCoords`` on the same points, ``genAsGrid`` for the grid; it is
                 3D only, so its 2D rows are 3D noise at z = 0; turbulence is its Billow,
                 ridged its RigidMulti; no gradient
  FastNoiseLite  pyfastnoiselite, Perlin + FBm, ``gen_from_coords`` (one core)
  numpy          ``cltex.reference.fractal`` in float64 on 32K points, rate scaled

Rounds are interleaved (every job once per round) and each figure is the median over
rounds, after one warm-up call each; "vs FNS" is the median of the per-round ratios
FastNoiseSIMD time / cltex time (> 1: cltex faster). A peer that is not installed is left
out with a note (../shared/peers/setup.sh makes a venv with both). The last part times
the first calls of the benchmark's programs in a fresh process: cold (empty PoCL and
cltex caches) and warm.

    python bench/noise.py            # full sizes, 7 rounds
    python bench/noise.py --quick    # 256 x 256 grid, 64K points, 3 rounds
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

CELLS = 64.0  # lattice cells spanned per axis


def grid_points(side: int, dim: int) -> np.ndarray:
    """(side * side, dim) float32 pixel centres of noise_image's default view (row 0 on
    top, y up), z = 0.5 in 3D: the points the grid case evaluates."""
    s = CELLS / side
    x = (np.arange(side) + 0.5) * s
    y = CELLS - (np.arange(side) + 0.5) * s
    xx, yy = np.meshgrid(x, y)
    cols = [xx.ravel(), yy.ravel()] + ([np.full(side * side, 0.5)] if dim == 3 else [])
    return np.stack(cols, 1).astype(np.float32)


def fastnoisesimd(octaves: int, fractal: str = "fbm"):
    try:
        import pyfastnoisesimd as fns
    except ImportError:
        return None
    f = fns.Noise(numWorkers=os.cpu_count() or 1)
    f.noiseType = fns.NoiseType.PerlinFractal
    f.fractal.fractalType = {"fbm": fns.FractalType.FBM, "turbulence": fns.FractalType.Billow,
                             "ridged": fns.FractalType.RigidMulti}[fractal]
    f.fractal.octaves = octaves
    f.fractal.lacunarity = 2.0
    f.fractal.gain = 0.5
    f.frequency = 1.0  # coordinates are already in lattice cells
    return f


def fastnoiselite(octaves: int):
    try:
        from pyfastnoiselite.pyfastnoiselite import FastNoiseLite, FractalType, NoiseType
    except ImportError:
        return None
    fnl = FastNoiseLite(0)
    fnl.noise_type = NoiseType.NoiseType_Perlin
    fnl.fractal_type = FractalType.FractalType_FBm
    fnl.fractal_octaves = octaves
    fnl.fractal_lacunarity = 2.0
    fnl.fractal_gain = 0.5
    fnl.frequency = 1.0
    return fnl


def cases(side: int, npoints: int):
    """(name, points, octaves, {job: callable}) for every row."""
    import cltex.noise as N

    rng = np.random.default_rng(0)
    for dim in (2, 3):
        scattered = rng.uniform(0, CELLS, (npoints, dim)).astype(np.float32)
        grid = grid_points(side, dim)
        for octaves in (1, 8):
            fns, fnl = fastnoisesimd(octaves), fastnoiselite(octaves)
            for layout, pts in (("grid", grid), ("points", scattered)):
                jobs = {}
                for lattice in ("perlin", "hash"):
                    nz = N.Noise(octaves=octaves, lattice=lattice)
                    if layout == "grid":
                        jobs[f"cltex {lattice}"] = (lambda nz=nz: N.noise_image(
                            nz, side, extent=CELLS, z=None if dim == 2 else 0.5,
                            band_limit=False))
                    else:
                        jobs[f"cltex {lattice}"] = lambda nz=nz: N.noise_at(pts, nz)
                if fns is not None:
                    if layout == "grid":
                        jobs["FNS"] = lambda f=fns: f.genAsGrid(shape=[1, side, side])
                    else:
                        import pyfastnoisesimd
                        coords = pyfastnoisesimd.empty_coords(len(pts))
                        coords[:dim] = pts.T
                        coords[dim:] = 0.0
                        jobs["FNS"] = lambda f=fns, c=coords: f.genFromCoords(c)
                if fnl is not None:
                    c = np.ascontiguousarray(pts.T)
                    jobs["FNL"] = lambda f=fnl, c=c: f.gen_from_coords(c)
                yield f"{dim}D fbm {octaves} oct {layout}", pts, octaves, jobs
    pts = rng.uniform(0, CELLS, (npoints, 3)).astype(np.float32)
    for fractal in ("turbulence", "ridged"):
        fns = fastnoisesimd(8, fractal)
        jobs = {f"cltex {lat}": (lambda nz=N.Noise(pattern=fractal, lattice=lat): N.noise_at(pts, nz))
                for lat in ("perlin", "hash")}
        if fns is not None:
            import pyfastnoisesimd
            coords = pyfastnoisesimd.empty_coords(len(pts))
            coords[:] = pts.T
            jobs["FNS"] = lambda f=fns, c=coords: f.genFromCoords(c)
        yield f"3D {fractal} 8 oct points", pts, 8, jobs
    jobs = {f"cltex {lat}": (lambda nz=N.Noise(lattice=lat): N.noise_at(pts, nz, gradient=True))
            for lat in ("perlin", "hash")}
    yield "3D fbm 8 oct + gradient", pts, 8, jobs


def run_throughput(side: int, npoints: int, nnumpy: int, rounds: int) -> list[dict]:
    from cltex import reference

    rows = []
    for name, pts, octaves, jobs in cases(side, npoints):
        for fn in jobs.values():
            fn()
        walls = {k: [] for k in jobs}
        for _ in range(rounds):
            for k, fn in jobs.items():
                t0 = time.perf_counter()
                fn()
                walls[k].append(time.perf_counter() - t0)
        sub = pts[np.linspace(0, len(pts) - 1, nnumpy).astype(int)].astype(np.float64)
        t0 = time.perf_counter()
        reference.fractal(sub, octaves=octaves)
        numpy_rate = nnumpy / (time.perf_counter() - t0)
        row = {"case": name, "n": len(pts), "octaves": octaves, "numpy": numpy_rate}
        for k, w in walls.items():
            row[k] = len(pts) / statistics.median(w)
            if "FNS" in walls and k != "FNS":
                row[k + " vs FNS"] = statistics.median(
                    f / c for f, c in zip(walls["FNS"], w))
        rows.append(row)
        print_row(row, flush=True)
    return rows


COLUMNS = ("cltex perlin", "cltex hash", "FNS", "FNL")
HEADER = (f"{'case':26s} {'points':>8s} | " + " ".join(f"{c:>13s}" for c in COLUMNS)
          + f" {'numpy':>8s} | {'perlin/FNS':>10s} {'hash/FNS':>9s}")


def print_row(r: dict, flush=False) -> None:
    def rate(key):
        v = r.get(key)
        return f"{v / 1e6:13.1f}" if v else f"{'n/a':>13s}"

    def ratio(key):
        v = r.get(key)
        return f"{v:.2f}x" if v else "n/a"

    print(f"{r['case']:26s} {r['n']:8d} | " + " ".join(rate(c) for c in COLUMNS)
          + f" {r['numpy'] / 1e6:8.3f} | {ratio('cltex perlin vs FNS'):>10s} "
          f"{ratio('cltex hash vs FNS'):>9s}", flush=flush)


STARTUP = """
import time
t0 = time.perf_counter()
import cltex.noise as N
t1 = time.perf_counter()
for lattice in ("perlin", "hash"):
    for z in (None, 0.5):
        for octaves in (1, 8):
            N.noise_image(N.Noise(octaves=octaves, lattice=lattice), 16, extent=4.0, z=z,
                          band_limit=False)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def run_startup(warm_runs: int) -> dict:
    """Seconds to import cltex.noise and to make the first call of each benchmark program
    (2D/3D x 1/8 octaves x both lattices), in a fresh process: cold caches, then warm."""
    def once(cache):
        env = dict(os.environ, POCL_CACHE_DIR=cache + "/pocl", CLTEX_CACHE_DIR=cache + "/cltex")
        out = subprocess.run([sys.executable, "-c", STARTUP], env=env, capture_output=True,
                             text=True, check=True)
        imp, build = (float(v) for v in out.stdout.split()[-2:])
        return imp, build

    with tempfile.TemporaryDirectory(prefix="cltex-noise-cache-") as cache:
        cold = once(cache)
        warm = [once(cache) for _ in range(warm_runs)]
    return {"cold_import": cold[0], "cold_build": cold[1],
            "warm_import": statistics.median(w[0] for w in warm),
            "warm_build": statistics.median(w[1] for w in warm)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="256 x 256 grid, 64K points, 3 rounds")
    parser.add_argument("--rounds", type=int, default=None, help="interleaved rounds")
    parser.add_argument("--no-startup", action="store_true", help="skip the cold/warm start")
    args = parser.parse_args(argv)
    side, npoints, nnumpy, rounds = (256, 1 << 16, 1 << 13, 3) if args.quick \
        else (1024, 1 << 20, 1 << 15, 7)
    rounds = args.rounds or rounds

    from cltex.runtime import default_runtime

    rt = default_runtime()
    print(f"device: {rt.device.name.strip()} ({rt.device.platform.name.strip()}, "
          f"{rt.device.max_compute_units} compute units); host: "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f}; numpy {np.__version__}")
    print(f"grid {side} x {side}, {npoints} random points; median of {rounds} interleaved "
          "rounds; rates in million points/s (one fractal value per point: multiply by "
          "the octaves for octave evaluations/s)")
    if fastnoisesimd(1) is None:
        print("pyfastnoisesimd not installed (../shared/peers/setup.sh): FNS column n/a")
    if fastnoiselite(1) is None:
        print("pyfastnoiselite not installed: FNL column n/a")
    print(HEADER)
    rows = run_throughput(side, npoints, nnumpy, rounds)
    best = max((r.get("cltex hash") or 0) * r["octaves"] for r in rows)
    print(f"best cltex rate: {best / 1e6:.0f} M octave evaluations/s; load average now "
          f"{os.getloadavg()[0]:.2f}")
    if not args.no_startup:
        s = run_startup(warm_runs=1 if args.quick else 3)
        print(f"start-up, first calls of the 8 programs (2D/3D x 1/8 octaves x 2 lattices) in "
              f"a fresh process: cold caches {s['cold_build']:.2f} s, warm {s['warm_build']:.2f} s "
              f"(import cltex.noise: cold {s['cold_import']:.2f} s, warm {s['warm_import']:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
