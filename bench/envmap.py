"""Environment-map throughput on the OpenCL device, side by side with py360convert and NumPy.

    python bench/envmap.py            # about a minute on 2 cores; prints Markdown tables

1. Seamless bilinear sampling of a 6x512x512 RGB cube by 1024x1024 directions, coherent
   (a lat-long grid of directions) and incoherent (uniformly random), measured as the
   kernel alone (buffers on the device) and through ``envmap.sample`` (validation, the
   directions wrapped, the result mapped back); NumPy: the float64 reference.
2. Cube to a 2048x1024 lat-long (seamless bilinear, k = 1): ``envmap.to_latlong`` of a new
   EnvMap each time ("fresh": the cube padded, and packed for half storage, on the device
   in the timed call) and of the same EnvMap again ("cached": the padded cube stays on
   the device, as a GL texture would), against py360convert.c2e (bilinear; cv2.remap when
   OpenCV is installed, its fastest backend; its remap tables are cached after the first
   call, so it is remap only) and NumPy (texel directions, then the reference). Our
   conversion likewise keeps the footprint of each texel of a destination grid (the
   "kernel" column is that remap kernel); the last rows time the direct kernel, which
   computes the footprint from the direction per texel (supersampled conversions and
   the other filters take it).
Each row comes in the two cube storages, float32 and half (IEEE half floats: 6 gathers
per seamless RGB lookup instead of 12, relative error at most 2^-11).

The machine is shared: our figures are medians of rounds that interleave the contenders
(py360convert and our conversions alternate; the sampling kernels alternate, and so do the
sampling API calls, in rounds of their own); the NumPy reference is one run of a part of
the work, scaled up; the bandwidths are the best of three medians. "Fresh" is a new cube
each call with the geometry tables of its size already made (ours: the seamless ring
list and the footprint table; py360convert: its remap maps); a one-off conversion also
builds them (the footprint table in the same pass as the conversion).

Bytes per sample. Streamed: sampling moves 12 B of directions in and 12 B of RGB out
and reads the padded cube once (19.0 MB float32 or 12.7 MB half over 1M lookups: 18 or 12
B); the conversion writes 12 B per texel, reads its footprint table (12 B per texel; the
direct kernel reads none) and the cube once (over 2M texels: 9 or 6 B). The "DRAM-bound" rate is the copy kernel's DRAM bandwidth over those bytes.
Random directions also pull every cache line their taps touch (counted from the tap
addresses below; on this machine the 13-19 MB cube stays in the 480 MB L3 cache, not in
DRAM: check `lscpu` elsewhere), so their second bound is the copy kernel's bandwidth on
L3-resident buffers over (lines x 64 B + 24 B).
"""

from __future__ import annotations

import platform
import sys
import time

import numpy as np

from cltex import device
from cltex import envmap as E
from cltex import envmap_device as D
from cltex import envmap_convert as C
from cltex import envmap_reference as R
from cltex.runtime import default_runtime

STORAGES = ("float32", "half")
CUBE_BYTES = {"float32": 19.0e6, "half": 12.7e6}      # the padded cube: 6 x 514^2 x 12 or 8 B


def interleaved(fns: dict, rounds: int = 9) -> dict:
    """Median wall time per function over ``rounds`` rounds, each round running every
    function once in turn (so load changes hit all of them alike)."""
    for fn in fns.values():
        fn()
    times = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    return {k: float(np.median(v)) for k, v in times.items()}


def copy_bandwidth(rt, nbytes: int) -> float:
    """Read + write bytes per second of the copy kernel on two buffers of ``nbytes``
    (a multiple of 512: work-groups of 128 with no tail)."""
    n = nbytes // 4
    src = rt.to_device(np.ones(n, np.float32))
    dst = rt.empty(nbytes)
    kern = rt.kernel(D.KERNEL_FILE, "envmap_copy")
    kern.set_args(src, dst)

    def run():
        device.enqueue(rt, kern, None, (n,), 128)
        rt.queue.finish()

    reps = max(3, int(1e9 // nbytes))
    # a bound is a capability: the best of three medians (a burst of load only lowers it)
    return max(2 * nbytes / interleaved({"copy": run}, reps)["copy"] for _ in range(3))


def lines_per_sample(directions, n: int, storage: str) -> float:
    """Mean number of distinct 64-byte cache lines that the seamless bilinear taps of one
    lookup read in the padded cube (float32: 3 channel planes; half: 2 word planes)."""
    face, s, t = R.cube_face_st(directions)
    u, v = s * n - 0.5, t * n - 0.5
    i0, j0 = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    np2 = n + 2
    # the taps read per plane: float32 all four of each channel plane; half all four of
    # the R|G word plane but only the left two of the B|B' plane (the pair word)
    reads = [(0, 1)] * 3 if storage == "float32" else [(0, 1), (0,)]
    lines = []
    for p, dis in enumerate(reads):
        for dj in (0, 1):
            for di in dis:
                texel = (face * np2 + j0 + dj + 1) * np2 + i0 + di + 1
                lines.append((p * 6 * np2 * np2 + texel) * 4 // 64)
    lines = np.sort(np.stack(lines, 1), axis=1)
    return float(np.mean(1 + np.count_nonzero(np.diff(lines, axis=1), axis=1)))


def sampling_rows(rt, cube, m: int, coherent, random) -> list:
    """Table rows of part 1: seamless lookups of ``m`` coherent and random directions."""
    rows = []
    out = rt.empty(m * 3 * 4)
    for name, dirs in (("coherent", coherent), ("random", random)):
        dbuf = rt.to_device(E.planar_directions(dirs))
        d32 = dirs.astype(np.float32)
        kernels, apis = {}, {}
        for st in STORAGES:
            def kernel(st=st):
                D.enqueue_sample(rt, cube, "seamless", np.float32, st, dbuf, m, out)
                rt.queue.finish()
            kernels["kernel " + st] = kernel
            apis["api " + st] = lambda st=st: E.sample(cube, d32, storage=st)
        # kernels and API calls in separate rounds: the API's 12 MB arrays (page faults,
        # copies) would otherwise land between the kernel timings
        t = {**interleaved(kernels), **interleaved(apis)}
        sub = slice(0, m // 8)             # the reference is slow: time an eighth, scale up
        t_np = interleaved({"np": lambda: R.sample_cube(cube.data, dirs[sub], "seamless")}, 1)["np"] * 8
        for st in STORAGES:
            lines = lines_per_sample(dirs[: 1 << 16], cube.size, st) if name == "random" else None
            bps = 24 + round(CUBE_BYTES[st] / m)     # directions in, RGB out, the cube once
            rows.append((f"seamless sampling, {name} directions", st, m, t["kernel " + st],
                         t["api " + st], None, t_np, bps, lines))
    return rows


def latlong_rows(rt, cube, h: int, py360convert):
    """(table rows, timings) of part 2: the cube to an (h, 2h) lat-long, fresh and cached,
    the remap and direct kernels, py360convert."""
    w = 2 * h
    faces = [np.ascontiguousarray(f) for f in cube.faces()]
    assert E.supersample_factor(cube, "latlong", h) == 1
    obuf = rt.empty(h * w * 3 * 4)
    fns = {"py360": lambda: py360convert.c2e(faces, h, w, mode="bilinear", cube_format="list")}
    fresh_cubes = {st: [] for st in STORAGES}
    for st in STORAGES:
        def kernel(st=st):
            C.enqueue_remap(rt, cube, "latlong", h, st, "y_up", obuf)
            rt.queue.finish()

        def direct(st=st):
            C.enqueue_resample(rt, cube, "latlong", h, 1, "seamless", st, "y_up", obuf)
            rt.queue.finish()

        def fresh(st=st):               # a new array each call: padding and packing timed
            env = fresh_cubes[st].pop() if fresh_cubes[st] else E.EnvMap("cube", cube.data.copy())
            E.to_latlong(env, h, storage=st)
            E.release(env)              # so the cache keeps the cached rows' cube and tables
        fns["direct " + st] = direct
        fns["kernel " + st] = kernel
        fns["fresh " + st] = fresh
        fns["cached " + st] = lambda st=st: E.to_latlong(cube, h, storage=st)
    # the fresh EnvMaps are made outside the timed calls (copying 19 MB is not ours to time)
    for st in STORAGES:
        fresh_cubes[st] = [E.EnvMap("cube", cube.data.copy()) for _ in range(11)]
    t = interleaved(fns)
    t_np = interleaved({"np": lambda: R.sample_cube(
        cube.data, E.texel_directions("latlong", h // 4).reshape(-1, 3), "seamless")}, 1)["np"] * 16
    rows = []
    for st in STORAGES:
        bps = 12 + 12 + round(CUBE_BYTES[st] / (h * w))     # out, footprint table, cube
        rows.append(("cube 6x512^2 -> lat-long 2048x1024, fresh cube", st, h * w, t["kernel " + st],
                     t["fresh " + st], t["py360"], t_np, bps, None))
        rows.append(("the same, cube cached on the device", st, h * w, t["kernel " + st],
                     t["cached " + st], t["py360"], t_np, bps, None))
    for st in STORAGES:
        rows.append(("the same, direct kernel (footprint per texel)", st, h * w, t["direct " + st],
                     None, None, t_np, 12 + round(CUBE_BYTES[st] / (h * w)), None))
    return rows, t


def print_report(rt, rows, t: dict, dram: float, l3: float, py360convert) -> None:
    """The header lines and the Markdown table of every row."""
    try:
        import cv2
        backend = f"cv2 {cv2.__version__}"
    except ImportError:
        backend = "scipy (no OpenCV)"
    print(f"device: {rt.device.name.strip()} ({rt.device.platform.name.strip()}), "
          f"{rt.device.max_compute_units} compute units; python {platform.python_version()}, "
          f"numpy {np.__version__}, py360convert {py360convert.__version__} with {backend}")
    print(f"copy kernel bandwidth: {dram / 1e9:.1f} GB/s DRAM (2 x 256 MB), {l3 / 1e9:.1f} GB/s "
          f"L3-resident (2 x 8 MB), read + write")
    print(f"py360convert c2e: {t['py360'] * 1e3:.1f} ms; to_latlong cached {t['cached float32'] * 1e3:.1f} "
          f"(float32) / {t['cached half'] * 1e3:.1f} ms (half), fresh {t['fresh float32'] * 1e3:.1f} / "
          f"{t['fresh half'] * 1e3:.1f} ms\n")
    print("| task | storage | kernel Ms/s | API Ms/s | py360convert Ms/s | NumPy Ms/s | API / py360 | "
          "API / NumPy | streamed B/sample | DRAM-bound Ms/s | kernel / DRAM bound | "
          "cache lines/sample | line-bound Ms/s | kernel / line bound |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, st, count, tk, ta, tp, tn, bps, lines in rows:
        ms = lambda t: count / t / 1e6
        bound = dram / bps / 1e6
        py = f"{ms(tp):.1f}" if tp else "-"
        ratio_py = f"{tp / ta:.1f}x" if tp else "-"
        api = f"{ms(ta):.1f}" if ta else "-"
        ratio_np = f"{tn / ta:.0f}x" if ta else "-"
        if lines is None:
            line_cols = "- | - | -"
        else:
            lb = l3 / (lines * 64 + 24) / 1e6
            line_cols = f"{lines:.2f} | {lb:.0f} | {ms(tk) / lb:.0%}"
        print(f"| {name} | {st} | {ms(tk):.1f} | {api} | {py} | {ms(tn):.2f} | {ratio_py} | "
              f"{ratio_np} | {bps} | {bound:.0f} | {ms(tk) / bound:.0%} | {line_cols} |")


def main() -> int:
    import py360convert

    rt = default_runtime()
    n, side = 512, 1024
    cube = E.procedural("sky", n)
    cube = E.EnvMap("cube", cube.data + 0.01 * np.random.default_rng(0).random(cube.data.shape, np.float32))
    m = side * side
    coherent = E.texel_directions("latlong", side // 2).reshape(-1, 3)   # 1024 x 512 ...
    coherent = np.concatenate([coherent, coherent[::-1]])                 # ... twice: 1024^2
    random = np.random.default_rng(1).normal(size=(m, 3))
    dram = copy_bandwidth(rt, 256 << 20)
    l3 = copy_bandwidth(rt, 8 << 20)        # 2 x 8 MB: beyond both L2s, inside the L3
    rows = sampling_rows(rt, cube, m, coherent, random)
    more, t = latlong_rows(rt, cube, side, py360convert)
    print_report(rt, rows + more, t, dram, l3, py360convert)
    return 0


if __name__ == "__main__":
    sys.exit(main())
