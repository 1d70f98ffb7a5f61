"""Noise throughput, cltex against FastNoiseLite (pyfastnoiselite) and NumPy, in one run.

Rates are million noise evaluations per second, one octave at one point being one
evaluation, so an 8-octave call over N points is 8 N evaluations. Cases: 2D and 3D,
1 and 8 octaves of fBm (lacunarity 2, gain 0.5), on a 1024 x 1024 grid (cltex:
``noise_image(..., band_limit=False)``) and on 1M scattered float32 points (``noise_at``).
The grid and the points cover 64 lattice cells per axis.

  cltex            the public calls end to end: upload, kernel, download (default device)
  pyfastnoiselite  FastNoiseLite Perlin + FBm, ``gen_from_coords`` over the same points
                   (a (dims, N) float32 array; single-threaded: see the CPU/wall column)
  numpy            ``cltex.reference.fractal`` in float64 on fewer points, rate scaled

Each figure is the median of several repeats after one warm-up call. The last part times
the start-up of building the noise programs in a fresh process: cold (PoCL's binary cache
emptied by pointing POCL_CACHE_DIR at a new temporary folder) and warm (a second process
with that cache filled).

    python bench/noise.py            # full sizes, 5 repeats
    python bench/noise.py --quick    # 256 x 256 grid, 64K points, 3 repeats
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


def timed(fn, repeats: int) -> tuple[float, float]:
    """(median wall seconds, CPU seconds / wall seconds) of ``fn()`` after one warm-up."""
    fn()
    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    wall = statistics.median(walls)
    return wall, statistics.median(cpus) / wall


def grid_points(side: int, dim: int) -> np.ndarray:
    """(side * side, dim) float32 pixel centres of noise_image's default view (row 0 on
    top, y up), z = 0.5 in 3D: the points the grid case evaluates."""
    s = CELLS / side
    x = (np.arange(side) + 0.5) * s
    y = CELLS - (np.arange(side) + 0.5) * s
    xx, yy = np.meshgrid(x, y)
    cols = [xx.ravel(), yy.ravel()] + ([np.full(side * side, 0.5)] if dim == 3 else [])
    return np.stack(cols, 1).astype(np.float32)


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
    fnl.frequency = 1.0  # coordinates are already in lattice cells
    return fnl


def run_throughput(side: int, npoints: int, nnumpy: int, repeats: int) -> list[dict]:
    import cltex.noise as N
    from cltex import reference

    rng = np.random.default_rng(0)
    rows = []
    for dim in (2, 3):
        scattered = rng.uniform(0, CELLS, (npoints, dim)).astype(np.float32)
        grid = grid_points(side, dim)
        for octaves in (1, 8):
            nz = N.Noise(octaves=octaves)
            fnl = fastnoiselite(octaves)
            for layout, pts in (("grid", grid), ("points", scattered)):
                if layout == "grid":
                    def ours():
                        N.noise_image(nz, side, extent=CELLS, z=None if dim == 2 else 0.5,
                                      band_limit=False)
                else:
                    def ours():
                        N.noise_at(pts, nz)
                count = len(pts)
                row = {"case": f"{dim}D {octaves} oct {layout}", "n": count, "octaves": octaves}
                wall, ratio = timed(ours, repeats)
                row["cltex"], row["cltex_cpu"] = count * octaves / wall / 1e6, ratio
                if fnl is not None:
                    coords = np.ascontiguousarray(pts.T)
                    wall, ratio = timed(lambda: fnl.gen_from_coords(coords), repeats)
                    row["fnl"], row["fnl_cpu"] = count * octaves / wall / 1e6, ratio
                sub = pts[np.linspace(0, count - 1, nnumpy).astype(int)].astype(np.float64)
                wall, _ = timed(lambda: reference.fractal(sub, octaves=octaves),
                                max(1, repeats // 2))
                row["numpy"] = nnumpy * octaves / wall / 1e6
                rows.append(row)
                print_row(row, flush=True)
    return rows


HEADER = (f"{'case':22s} {'points':>9s} {'cltex':>8s} {'FNL':>8s} {'numpy':>8s} "
          f"{'cltex/FNL':>9s} {'cltex/np':>9s} {'CPU/wall cltex':>14s} {'FNL':>5s}")


def print_row(r: dict, flush=False) -> None:
    fnl = r.get("fnl")
    f = lambda v, w=8, p=1: f"{v:{w}.{p}f}" if v is not None else f"{'n/a':>{w}s}"  # noqa: E731
    print(f"{r['case']:22s} {r['n']:9d} {f(r['cltex'])} {f(fnl)} {f(r['numpy'], 8, 2)} "
          f"{f(r['cltex'] / fnl if fnl else None, 9, 2)} {f(r['cltex'] / r['numpy'], 9, 0)} "
          f"{f(r['cltex_cpu'], 14, 2)} {f(r.get('fnl_cpu'), 5, 2)}", flush=flush)


STARTUP = """
import time
t0 = time.perf_counter()
import cltex.noise as N
t1 = time.perf_counter()
for z in (None, 0.5):
    for octaves in (1, 8):
        N.noise_image(N.Noise(octaves=octaves), 16, extent=4.0, z=z, band_limit=False)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def run_startup(warm_runs: int) -> dict:
    """Seconds to import cltex.noise and to make the first call of each of the 4 benchmark
    programs (2D/3D x 1/8 octaves), in a fresh process: cold cache, then warm."""
    def once(cache):
        env = dict(os.environ, POCL_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", STARTUP], env=env, capture_output=True,
                             text=True, check=True)
        imp, build = (float(v) for v in out.stdout.split())
        return imp, build

    with tempfile.TemporaryDirectory(prefix="cltex-pocl-cache-") as cache:
        cold = once(cache)
        warm = [once(cache) for _ in range(warm_runs)]
    return {"cold_import": cold[0], "cold_build": cold[1],
            "warm_import": statistics.median(w[0] for w in warm),
            "warm_build": statistics.median(w[1] for w in warm)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="256 x 256 grid, 64K points, 3 repeats")
    parser.add_argument("--repeats", type=int, default=None, help="timed repeats per case")
    parser.add_argument("--no-startup", action="store_true", help="skip the cold/warm start")
    args = parser.parse_args(argv)
    side, npoints, nnumpy, repeats = (256, 1 << 16, 1 << 13, 3) if args.quick \
        else (1024, 1 << 20, 1 << 15, 5)
    repeats = args.repeats or repeats

    from cltex.runtime import default_runtime

    rt = default_runtime()
    print(f"device: {rt.device.name.strip()} ({rt.device.platform.name.strip()}, "
          f"{rt.device.max_compute_units} compute units); host: {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; numpy {np.__version__}")
    print(f"grid {side} x {side}, {npoints} scattered points, numpy on {nnumpy} points; "
          f"median of {repeats}; rates in million evaluations/s (points x octaves / s)")
    if fastnoiselite(1) is None:
        print("pyfastnoiselite not installed (pip install 'cltex[bench]'): FNL column n/a")
    print(HEADER)
    run_throughput(side, npoints, nnumpy, repeats)
    print("CPU/wall: process CPU time over wall time; 1.0 = one thread busy "
          f"(load average now {os.getloadavg()[0]:.2f})")

    if not args.no_startup:
        s = run_startup(warm_runs=1 if args.quick else 3)
        print(f"start-up, first calls of the 4 programs (2D/3D x 1/8 octaves) in a fresh process: "
              f"cold PoCL cache {s['cold_build']:.2f} s, warm {s['warm_build']:.2f} s "
              f"(import cltex.noise: cold {s['cold_import']:.2f} s, warm {s['warm_import']:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
