"""Time the G-buffer of a 100k-triangle mesh and the end-to-end ``cltex render``, and say
where the time goes (issue 5 section 7).

1. ``rasterize`` of a 100,000-triangle torus (500 x 100 segments) at --size^2, per stage:
   transform + clip, visibility (candidates, edge tests, z-test), attributes (the
   gbuffer.cl kernel and the GBuffer assembly); with and without the footprint channels
   and back-face culling. Median of --repeat, wall clock and the process's CPU time.
2. ``cltex render -o OUT --size N`` of the built-in default scene in a subprocess with
   warm kernel caches (one untimed run first): median of --runs, wall clock of the whole
   command and its CPU time (user + system of the child), and the command's own
   ``--timings`` line.
3. Where the time of one render goes, measured in this process with the default runtime
   (its queue swapped for a profiling one): start-up (a fresh interpreter importing what
   the command imports), scene preparation, kernel builds (warm caches), NumPy
   visibility, the attribute kernel, each shading pass, device time of kernels and of
   transfers (OpenCL profiling events), host copies into device buffers, sRGB, PNG.

    python bench/render.py [--size 1024] [--repeat 5] [--runs 5]

Run it from a checkout (or with PYTHONPATH pointing at one) to time that code.
"""

from __future__ import annotations

import argparse
import collections
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from render_gbuffer import median_run  # noqa: E402  one timing helper for both


def gbuffer_100k(size: int, repeat: int) -> None:
    from cltex import mesh as M
    from cltex.gbuffer import Camera
    from cltex.raster import rasterize

    mesh = M.torus(major_segments=500, minor_segments=100)
    mesh.tangents  # cached per mesh: not part of the G-buffer's time
    cam = Camera(eye=(0.0, -4.6, 2.6), target=(0.0, 0.0, 0.3), fov=45.0)
    rasterize(mesh, cam, 64)  # builds the kernel, uploads the corner table
    stages = ("transform_clip_s", "candidates_s", "edge_test_s", "z_resolve_s", "interpolate_s")
    print(f"## 1. rasterize: 100k-triangle torus at {size} x {size}, median of {repeat} (ms)\n")
    print("| variant | candidates | transform+clip | candidates | edge test | z-test |"
          " attributes | total | CPU |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    variants = [("all channels", {}), ("no footprint", {"footprint": False}),
                ("no footprint, cull", {"footprint": False, "cull_backfaces": True})]
    import inspect
    if "footprint" not in inspect.signature(rasterize).parameters:  # an older checkout
        variants = [("all channels", {}), ("cull", {"cull_backfaces": True})]
    for name, kw in variants:
        t = median_run(lambda d: rasterize(mesh, cam, size, timings=d, **kw), repeat)
        cells = " | ".join(f"{1e3 * t.get(k, 0.0):.0f}" for k in stages + ("total_s", "cpu_s"))
        print(f"| {name} | {t.get('candidates', 0):,.0f} | {cells} |")
    print()


def _command(size: int, out: str) -> list[str]:
    exe = shutil.which("cltex")
    if exe and "PYTHONPATH" not in os.environ:
        return [exe, "render", "-o", out, "--size", str(size), "--timings"]
    return [sys.executable, "-c", "import sys, cli; sys.exit(cli.main())", "render", "-o", out,
            "--size", str(size), "--timings"]


def end_to_end(size: int, runs: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "render.png")
        cmd = _command(size, out)
        subprocess.run(cmd, check=True, capture_output=True)  # warm the kernel caches
        walls, cpus, lines = [], [], []
        for _ in range(runs):
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            res = subprocess.run(cmd, check=True, capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
            lines.append(res.stdout.strip().splitlines()[-1].strip())
    shown = " ".join(c if c != sys.executable else "python" for c in cmd)
    print(f"## 2. end to end: `{shown}`, warm caches, {runs} runs\n")
    print(f"wall: median {statistics.median(walls):.2f} s (min {min(walls):.2f}, max {max(walls):.2f}); "
          f"CPU (user + sys): median {statistics.median(cpus):.2f} s")
    med = sorted(range(runs), key=lambda k: walls[k])[runs // 2]
    print(f"the median run's --timings: {lines[med]}\n")


def startup() -> float:
    code = ("import time; t = time.perf_counter(); import cli, numpy, pyopencl; "
            "import cltex.render, cltex.raster, cltex.bump, cltex.shade, cltex.reflect, cltex.imageio; "
            "print(time.perf_counter() - t)")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    bare = time.perf_counter() - t0
    imports = [float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                    text=True).stdout) for _ in range(3)]
    return bare, statistics.median(imports)


def breakdown(size: int) -> None:
    import pyopencl as cl

    from cltex import bump, envmap, imageio, raster, render, render_material, runtime, shade
    from cltex.scene import default_scene
    from dataclasses import replace

    bare, imports = startup()
    rt = runtime.default_runtime()
    rt.queue = cl.CommandQueue(rt.context, properties=cl.command_queue_properties.PROFILING_ENABLE)
    acc = collections.defaultdict(lambda: [0, 0.0])
    events = collections.defaultdict(list)

    def wrap(owner, name, label):
        f = getattr(owner, name, None)
        if f is None:
            return

        def timed(*a, **k):
            t = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                acc[label][0] += 1
                acc[label][1] += time.perf_counter() - t
        setattr(owner, name, timed)

    def record(name, kind):
        f = getattr(cl, name)

        def rec(*a, **k):
            res = f(*a, **k)
            ev = res[1] if isinstance(res, tuple) else res
            if isinstance(ev, cl.Event):
                events[kind].append(ev)
            return res
        setattr(cl, name, rec)

    record("enqueue_nd_range_kernel", "kernels")
    record("enqueue_copy", "transfers")
    record("enqueue_map_buffer", "transfers")
    # public names only, patched where the renderer looks them up at call time
    wrap(render, "prepare", "prepare (meshes, procedural environment)")
    wrap(render, "prepare_meshes", "prepare: meshes")
    wrap(render, "environment", "prepare: procedural environment")
    wrap(runtime.Runtime, "program", "kernel builds (warm caches)")
    wrap(runtime.Runtime, "to_device", "host copies into device buffers")
    wrap(raster, "visibility", "visibility (NumPy)")
    wrap(raster, "rasterize", "rasterize (old path)")
    wrap(raster, "attributes", "attributes (gbuffer.cl + its uploads)")
    wrap(bump, "perturb_normals", "bump (perturb_normals)")
    wrap(render_material, "material_albedo", "albedo (noise kernels)")
    wrap(shade, "shade", "shade (Blinn-Phong kernel)")
    from cltex import reflect
    wrap(reflect, "reflect_shade", "reflect (environment kernel)")
    wrap(envmap, "sample", "skybox (envmap.sample)")
    # the sRGB encode is a kernel per band since 2026-12-16 (shade.cl srgb_encode): in the
    # kernels' device time, no host stage of its own
    wrap(imageio, "write_image", "PNG encode + write")

    sc = default_scene()
    sc = replace(sc, camera=replace(sc.camera, width=size))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        img = render.render_scene(sc, runtime=rt)
        t_render = time.perf_counter() - t0
        imageio.write_image(Path(tmp) / "render.png", img)
        t_total = time.perf_counter() - t0
    rt.queue.finish()
    dev = {k: sum(1e-9 * (e.profile.end - e.profile.start) for e in v) for k, v in events.items()}
    print(f"## 3. where the time goes: one render in this process ({size} x {size}, warm caches)\n")
    print("| stage | calls | wall ms |")
    print("|---|---:|---:|")
    print(f"| start-up: bare interpreter | 1 | {1e3 * bare:.0f} |")
    print(f"| start-up: imports (cli, numpy, pyopencl, cltex) | 1 | {1e3 * imports:.0f} |")
    for k, (n, s) in acc.items():
        print(f"| {k} | {n} | {1e3 * s:.0f} |")
    for k, s in dev.items():
        print(f"| device time of {k} (profiling events) | {len(events[k])} | {1e3 * s:.0f} |")
    print(f"| render_scene total | 1 | {1e3 * t_render:.0f} |")
    print(f"| render_scene + PNG | 1 | {1e3 * t_total:.0f} |")
    print("\nStages nest (kernel builds and host copies happen inside the passes; the device "
          "times overlap the passes that wait for them), so the rows do not add up.\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=5, help="repeats of the G-buffer timing")
    ap.add_argument("--runs", type=int, default=5, help="timed runs of the whole command")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: gbuffer,e2e,breakdown")
    args = ap.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    if ROOT.as_posix() not in sys.path and "PYTHONPATH" not in os.environ:
        sys.path.insert(0, ROOT.as_posix())
    import cltex
    print(f"cltex from {Path(cltex.__file__).parent}; {os.cpu_count()} CPUs; "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    if "gbuffer" not in skip:
        gbuffer_100k(args.size, args.repeat)
    if "e2e" not in skip:
        end_to_end(args.size, args.runs)
    if "breakdown" not in skip:
        breakdown(args.size)
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
