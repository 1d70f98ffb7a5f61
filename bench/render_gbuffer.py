"""Time the NumPy G-buffer rasteriser (cltex.raster) by stage.

Scenes: a 100k-triangle torus (500 x 100 segments) filling the view, and a "default
scene" of a few simple objects (uv sphere, torus, floor plane), at 1024 x 1024, with and
without back-face culling; the uv-space G-buffer of the torus at 1024^2 with a 16 texel
margin; trimesh's import time in a fresh interpreter. Median of --repeat runs, wall clock
per stage and the process's CPU time in total (on a shared machine the wall clock also
counts time spent descheduled).

    python bench/render_gbuffer.py [--size 1024] [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

import numpy as np

from cltex import mesh as M
from cltex.gbuffer import Camera
from cltex.raster import rasterize, uv_gbuffer

STAGES = ("transform_clip_s", "candidates_s", "edge_test_s", "z_resolve_s", "interpolate_s")


def median_run(fn, repeat):
    """Call fn(timings) ``repeat`` times; the median of each key present in every run,
    plus wall (total_s) and process CPU time (cpu_s)."""
    runs = []
    for _ in range(repeat):
        t = {}
        t0, c0 = time.perf_counter(), time.process_time()
        fn(t)
        t["total_s"] = time.perf_counter() - t0
        t["cpu_s"] = time.process_time() - c0
        runs.append(t)
    keys = set.intersection(*(set(r) for r in runs))
    return {k: statistics.median(r[k] for r in runs) for k in keys}


def _row(name, t):
    cells = " | ".join(f"{1e3 * t.get(k, 0.0):.0f}" for k in STAGES + ("total_s", "cpu_s"))
    return f"| {name} | {t.get('triangles', 0):,} | {t.get('candidates', 0):,} | {cells} |"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--image", help="also write the scene's G-buffer channels as a PNG strip")
    args = ap.parse_args(argv)
    n = args.size
    cam = Camera(eye=(0.0, -4.6, 2.6), target=(0.0, 0.0, 0.3), fov=45.0)

    t0 = time.perf_counter()
    big = M.torus(major_segments=500, minor_segments=100)
    t1 = time.perf_counter()
    big.tangents
    t2 = time.perf_counter()
    print(f"100k torus: build {1e3 * (t1 - t0):.0f} ms, tangents {1e3 * (t2 - t1):.0f} ms")

    t0 = time.perf_counter()
    sphere = M.uv_sphere(radius=0.6, segments=128, rings=64).transformed(_move(-1.1, 0, 0.6))
    tor = M.torus(0.55, 0.2, 96, 48).transformed(_move(1.1, 0, 0.45))
    floor = M.plane(size=8.0, segments=1)
    scene = M.concatenate([sphere, tor, floor])
    scene.tangents
    t_scene = time.perf_counter() - t0
    print(f"default-like scene ({len(scene.faces):,} triangles): build + tangents "
          f"{1e3 * t_scene:.0f} ms")

    print(f"\n{n} x {n}, median of {args.repeat}; milliseconds\n")
    print("| scene | triangles | candidates | transform+clip | candidates | edge test |"
          " z-resolve | interpolate | total | CPU |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, mesh, cull in (("100k torus", big, False), ("100k torus, cull", big, True),
                             ("scene", scene, False), ("scene, cull", scene, True)):
        t = median_run(lambda d: rasterize(mesh, cam, n, cull_backfaces=cull, timings=d),
                        args.repeat)
        print(_row(name, t))

    t = median_run(lambda d: uv_gbuffer(big, n, margin=16), max(1, args.repeat // 2))
    print(f"\nuv_gbuffer(100k torus, {n}^2, margin 16): {1e3 * t['total_s']:.0f} ms "
          f"(CPU {1e3 * t['cpu_s']:.0f} ms)")

    if args.image:
        _image(scene, cam, args.image)
        print(f"wrote {args.image}")
    cmd = [sys.executable, "-c", "import time; t = time.perf_counter(); import trimesh; "
           "print(time.perf_counter() - t)"]
    imp = [float(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
           for _ in range(3)]
    print(f"import trimesh (fresh interpreter, median of 3): {1e3 * statistics.median(imp):.0f} ms")
    return 0


def _image(mesh, cam, path, n=256):
    """normal, uv, depth, triangle id, |duv/dx| (log) side by side, 256 px each."""
    from PIL import Image
    gb, hits = rasterize(mesh, cam, n, supersample=1)
    m = gb.mask[..., None] > 0
    tiles = [0.5 + 0.5 * gb.normal,
             np.concatenate([np.mod(gb.uv * 8, 1), np.zeros((n, n, 1))], -1),
             np.repeat((gb.depth / max(gb.depth.max(), 1e-9))[..., None], 3, -1),
             np.stack([(hits.triangle * k % 251) / 250 for k in (37, 91, 151)], -1),
             np.repeat(np.clip((np.log2(np.abs(hits.duv_dx).max(-1) + 1e-9) + 14) / 10, 0, 1)[..., None], 3, -1)]
    img = np.concatenate([np.where(m, t, 0.08) for t in tiles], 1)
    Image.fromarray((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)).save(path)


def _move(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


if __name__ == "__main__":
    raise SystemExit(main())
