"""Environment-map throughput on the OpenCL device, side by side with py360convert and NumPy.

    python bench/envmap.py            # about a minute on 2 cores; prints a Markdown table

1. Seamless bilinear sampling of a 6x512x512 RGB float32 cube by 1024x1024 directions,
   coherent (a lat-long grid of directions) and incoherent (uniformly random), measured
   as the kernel alone (buffers on the device) and through ``envmap.sample`` (validation,
   upload of the directions, download of the result); NumPy: the float64 reference.
2. Cube to a 2048x1024 lat-long (bilinear, k = 1): ``envmap.to_latlong`` (upload of the
   cube, kernel, download) against py360convert.c2e (bilinear; cv2.remap when OpenCV is
   installed, its fastest backend; its remap tables are cached after the first call, so
   its best-of-3 is remap only) and NumPy (texel directions, then the reference); then
   the same conversion of the same EnvMap again, its padded cube cached on the device.

Bytes per sample: sampling streams 12 B of directions in and 12 B of RGB out (float32);
the four taps x 3 channels (48 B) come from cache for coherent directions. The
conversion writes 12 B per output texel and reads the 18.9 MB cube once (9 B per texel at
2048x1024). The bandwidth-bound rate is the copy kernel's bandwidth over those bytes.
"""

from __future__ import annotations

import platform
import sys
import time

import numpy as np

from cltex import envmap as E
from cltex import envmap_reference as R
from cltex.runtime import default_runtime


CPU = {}   # id(fn) -> median CPU seconds (time.process_time: all threads of this process)


def best(fn, reps=5):
    """Median wall time of ``reps`` runs (another worker shares the 2 cores, so the median,
    not the minimum); the median CPU time goes to CPU[id(fn)]."""
    times, cpu = [], []
    for _ in range(reps):
        t, c = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c)
        times.append(time.perf_counter() - t)
    CPU[id(fn)] = float(np.median(cpu))
    return float(np.median(times))


def copy_bandwidth(rt, nbytes=256 << 20):
    import pyopencl as cl

    n = nbytes // 4
    src = rt.to_device(np.ones(n, np.float32))
    dst = rt.empty(nbytes)
    kern = rt.kernel("envmap.cl", "envmap_copy")
    kern.set_args(src, dst)

    def run():
        cl.enqueue_nd_range_kernel(rt.queue, kern, (n,), (16,))
        rt.queue.finish()

    run()
    return 2 * nbytes / best(run, 5)     # bytes read + written per second


def main() -> int:
    import pyopencl as cl

    rt = default_runtime()
    n, side = 512, 1024
    cube = E.procedural("sky", n)
    cube = E.EnvMap("cube", cube.data + 0.01 * np.random.default_rng(0).random(cube.data.shape, np.float32))
    m = side * side
    coherent = E.texel_directions("latlong", side // 2).reshape(-1, 3)   # 1024 x 512 ...
    coherent = np.concatenate([coherent, coherent[::-1]])                 # ... twice: 1024^2
    rng = np.random.default_rng(1)
    incoherent = rng.normal(size=(m, 3))
    rows = []
    bw = copy_bandwidth(rt)

    # 1. sampling -----------------------------------------------------------------------
    kern = rt.kernel("envmap.cl", "envmap_sample", E._options(cube, "seamless", np.float32))
    src = E._src_args(rt, cube, np.float32)
    out = rt.empty(m * 3 * 4)
    for name, dirs in (("coherent", coherent), ("random", incoherent)):
        dbuf = rt.to_device(np.ascontiguousarray(dirs.T, np.float32))
        kern.set_args(*src, dbuf, np.int32(m), out)

        def run():
            E._launch(rt, kern, (m,), E._SAMPLE_GROUP)
            rt.queue.finish()

        run()
        t_kernel = best(run)
        d32 = dirs.astype(np.float32)
        E.sample(cube, d32)
        t_api = best(lambda: E.sample(cube, d32))
        sub = slice(0, m // 8)             # the reference is slow: time an eighth, scale up
        t_np = best(lambda: R.sample_cube(cube.data, dirs[sub], "seamless"), 1) * 8
        rows.append((f"seamless sampling, {name} directions", m, t_kernel, t_api, None, t_np, 24))

    # 2. cube -> lat-long -----------------------------------------------------------------
    import py360convert

    h, w = side, 2 * side
    faces = [np.ascontiguousarray(f) for f in cube.faces()]
    assert E.supersample_factor(cube, "latlong", h) == 1

    def ours():
        env = E.EnvMap("cube", cube.data.copy())   # a new array: the upload is timed too
        t = time.perf_counter()
        E.to_latlong(env, h)
        return time.perf_counter() - t

    ours()
    t_ours = float(np.median([ours() for _ in range(5)]))
    kern = rt.kernel("envmap.cl", "envmap_resample", E._options(cube, "seamless", np.float32, "latlong", 1))
    obuf = rt.empty(h * w * 3 * 4)
    lon, lat = E._trig_tables(rt, w, h, 1)
    kern.set_args(*src, np.int32(w), np.int32(h), *[np.float32(v) for v in np.eye(3).reshape(-1)],
                  lon, lat, obuf)

    def run_k():
        E._launch(rt, kern, (w, h, 1), E._CONVERT_GROUP)
        rt.queue.finish()

    run_k()
    t_k = best(run_k)
    py360convert.c2e(faces, h, w, mode="bilinear", cube_format="list")
    t_py = best(lambda: py360convert.c2e(faces, h, w, mode="bilinear", cube_format="list"))
    t_np = best(lambda: R.sample_cube(cube.data, E.texel_directions("latlong", h // 4).reshape(-1, 3),
                                      "seamless"), 1) * 16
    rows.append(("cube 6x512^2 -> lat-long 2048x1024", h * w, t_k, t_ours, t_py, t_np, 12 + 9))
    E.to_latlong(cube, h)                          # the padded cube stays on the device
    f_cached = lambda: E.to_latlong(cube, h)
    t_cached = best(f_cached)
    print(f"cached conversion: {t_cached * 1e3:.1f} ms wall, {CPU[id(f_cached)] * 1e3:.1f} ms CPU; "
          f"py360convert {t_py * 1e3:.1f} ms wall")
    rows.append(("the same, cube cached on the device (2nd call)", h * w, t_k, t_cached, t_py, t_np, 12 + 9))

    try:
        import cv2
        backend = f"cv2 {cv2.__version__}"
    except ImportError:
        backend = "scipy (no OpenCV)"
    print(f"device: {rt.device.name.strip()} ({rt.device.platform.name.strip()}), "
          f"{rt.device.max_compute_units} compute units; python {platform.python_version()}, "
          f"numpy {np.__version__}, py360convert {py360convert.__version__} with {backend}")
    print(f"copy kernel bandwidth: {bw / 1e9:.1f} GB/s (read + write)\n")
    print("| task | kernel Ms/s | API Ms/s | py360convert Ms/s | NumPy Ms/s | API / py360 | "
          "API / NumPy | B/sample | bandwidth-bound Ms/s | kernel fraction |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, count, tk, ta, tp, tn, bps in rows:
        ms = lambda t: count / t / 1e6 if t else float("nan")
        bound = bw / bps / 1e6
        py = f"{ms(tp):.1f}" if tp else "-"
        ratio_py = f"{tp / ta:.1f}x" if tp else "-"
        print(f"| {name} | {ms(tk):.1f} | {ms(ta):.1f} | {py} | {ms(tn):.2f} | {ratio_py} | "
              f"{tn / ta:.0f}x | {bps} | {bound:.0f} | {ms(tk) / bound:.0%} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
