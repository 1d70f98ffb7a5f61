"""Throughput of the bump-mapping kernels against vectorised NumPy, and against a copy kernel.

    python bench/bump.py                 # 2048^2 (normal map also at 8192^2)
    python bench/bump.py --big           # bump + shading at 8192^2 too (~10 GB of memory)
    python bench/bump.py --sizes 1024    # other sizes

For each size: megapixels/s of the OpenCL kernels (device buffers already uploaded; best
of --repeat runs, queue drained) and of a NumPy float32 implementation of the same
scheme in the same run, their ratio, and the kernel's effective bandwidth (bytes it must
read + write / time) as a fraction of a plain copy kernel timed in the same run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cltex import bump as B            # noqa: E402
from cltex import gbuffer as G         # noqa: E402
from cltex import shade as S           # noqa: E402
from cltex.runtime import resolve      # noqa: E402


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def copy_bandwidth(rt, n, repeat):
    """Bytes/s of the copy_f32 kernel over n floats (read n, write n)."""
    src, dst = rt.empty(4 * n), rt.empty(4 * n)
    kern = rt.kernel("bump.cl", "copy_f32", B._options())
    kern.set_args(src, dst)

    def run():
        B.launch(rt, kern, n)
        rt.queue.finish()
    run()
    return 8 * n / best(run, repeat)


# NumPy float32 implementations of the same schemes ------------------------------------------
def numpy_normal_map(h, su, sv):
    """Central differences, repeat wrap: the kernel's formula in float32 NumPy."""
    dx = np.roll(h, -1, 1) - np.roll(h, 1, 1)
    dy = np.roll(h, 1, 0) - np.roll(h, -1, 0)
    x = np.float32(-0.5 * su) * dx
    y = np.float32(-0.5 * sv) * dy
    k = 1 / np.sqrt(x * x + y * y + 1)
    out = np.empty(h.shape + (3,), np.float32)
    out[..., 0] = 0.5 + 0.5 * x * k
    out[..., 1] = 0.5 + 0.5 * y * k
    out[..., 2] = 0.5 + 0.5 * k
    return out


def numpy_bilinear(tex, u, v):
    h, w = tex.shape
    x = u * w - 0.5
    y = (1 - v) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    c0 = x0.astype(np.int32) % w
    c1 = (c0 + 1) % w
    r0 = y0.astype(np.int32) % h
    r1 = (r0 + 1) % h
    top = tex[r0, c0] + fx * (tex[r0, c1] - tex[r0, c0])
    bot = tex[r1, c0] + fx * (tex[r1, c1] - tex[r1, c0])
    return top + fy * (bot - top)


def numpy_bump_shade(planes, tex, strength, light, albedo, ks, shininess):
    """Central differences of bilinear samples, the surface-gradient form, Lambert +
    Blinn-Phong with one directional light and sRGB output, all float32 planar NumPy."""
    P, N, PU, PV, V, M = planes[0:3], planes[3:6], planes[6:9], planes[9:12], planes[12:15], planes[15]
    u, v = planes[16], planes[17]
    th, tw = tex.shape
    hu, hv = np.float32(1 / tw), np.float32(1 / th)
    du = (numpy_bilinear(tex, u + hu, v) - numpy_bilinear(tex, u - hu, v)) * np.float32(tw / 2)
    dv = (numpy_bilinear(tex, u, v + hv) - numpy_bilinear(tex, u, v - hv)) * np.float32(th / 2)
    cross = lambda a, b: (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    A = cross(PV, N)
    Bv = cross(N, PU)
    det = PU[0] * A[0] + PU[1] * A[1] + PU[2] * A[2]
    inv = np.where(np.abs(det) > 1e-3 * (PU ** 2).sum(0) + (PV ** 2).sum(0) * 1e-3, 1 / np.where(det == 0, 1, det), 0)
    n = [N[k] - strength * (du * A[k] + dv * Bv[k]) * inv for k in range(3)]
    k = 1 / np.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
    n = [c * k for c in n]
    L = np.asarray(light, np.float32)
    Hx, Hy, Hz = L[0] + V[0], L[1] + V[1], L[2] + V[2]
    hk = 1 / np.sqrt(Hx * Hx + Hy * Hy + Hz * Hz)
    ndl = np.maximum(n[0] * L[0] + n[1] * L[1] + n[2] * L[2], 0)
    ndh = np.maximum((n[0] * Hx + n[1] * Hy + n[2] * Hz) * hk, 0)
    spec = np.where(ndl > 0, ks * ndh ** np.float32(shininess), 0)
    out = []
    for c in range(3):
        lin = np.clip(albedo[c] * ndl + spec, 0, 1)
        enc = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** np.float32(1 / 2.4) - 0.055)
        out.append(np.where(M > 0.5, enc, 0).astype(np.float32))
    return out


def bench_normal_map(rt, n, repeat, copy_bw, numpy_too=True):
    h = np.random.default_rng(0).random((n, n), dtype=np.float32)
    src, out = rt.to_device(h), rt.empty(12 * n * n)
    s = B.DEFAULT_STRENGTH
    rows = []
    for pix in (16, 1):
        def run():
            B.run_normal_map(rt, src, out, n, n, "central", "repeat", s * n, s * n, pix)
            rt.queue.finish()
        run()
        t = best(run, repeat)
        rows.append((pix, t))
    tnp = best(lambda: numpy_normal_map(h, s * n, s * n), 1 if n > 4096 else 2) if numpy_too else float("nan")
    mp = n * n / 1e6
    nbytes = 16 * n * n                       # read 4 B of height, write 12 B of RGB per pixel
    for pix, t in rows:
        print(f"normal map  {n:5d}^2  central/repeat  {pix:2d} px/item: {mp / t:8.1f} Mpx/s  "
              f"NumPy {mp / tnp:6.1f} Mpx/s  ratio {tnp / t:5.1f}x  "
              f"bandwidth {nbytes / t / 1e9:5.2f} GB/s = {nbytes / t / copy_bw:4.0%} of copy", flush=True)
    del src, out


def bench_bump_shade(rt, n, repeat, copy_bw, numpy_too=True):
    gb = G.sphere_gbuffer(n, n, G.Camera(eye=(0, -2.2, 0.6), fov=50))
    tex = np.random.default_rng(1).random((1024, 2048), dtype=np.float32)
    packed = B.pack_gbuffer(gb)
    g = rt.to_device(packed)
    light = S.Light(vector=(-0.6, -0.9, 0.8), color=(1, 1, 1))
    kw = dict(lights=(light,), albedo=(0.8, 0.2, 0.01), ambient=(0, 0, 0), ks=0.3, shininess=40.0,
              background=(0, 0, 0), srgb=True)

    def run():
        nrm = B.perturb_on_device(rt, gb, g, tex, strength=0.002, scheme="central", filter="bilinear",
                                  wrap="repeat", face_viewer=False)
        S.shade_on_device(rt, gb, g, nrm, **kw)
    run()
    t = best(run, repeat)
    mp = n * n / 1e6
    hit = float(gb.mask.mean())
    # bytes: uv 8, G-buffer planes read by bump_normals (15 x 4) + h/du/dv written and read
    # (2 x 12) + normals written and read (2 x 12) + shade reads (7 x 4) + writes 12
    nbytes = n * n * (8 + 12 + 60 + 12 + 24 + 28 + 12)
    line = (f"bump+shade  {n:5d}^2  central/bilinear ({hit:.0%} hits, incl. host uv/albedo prep): "
            f"{mp / t:8.1f} Mpx/s")
    if numpy_too:
        planes = np.concatenate([packed, np.moveaxis(gb.uv, -1, 0)])
        tnp = best(lambda: numpy_bump_shade(planes, tex, np.float32(0.002), light.vector,
                                            kw["albedo"], np.float32(0.3), 40.0), 1)
        line += f"  NumPy {mp / tnp:6.1f} Mpx/s  ratio {tnp / t:5.1f}x"
        del planes
    line += f"  bandwidth {nbytes / t / 1e9:5.2f} GB/s = {nbytes / t / copy_bw:4.0%} of copy"
    print(line, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[2048])
    ap.add_argument("--big", action="store_true", help="also bump+shade at 8192^2 (slow, ~10 GB)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    rt = resolve(None)
    print(f"device: {rt.device.name.strip()} ({rt.device.max_compute_units} compute units)")
    sizes = sorted(set(args.sizes))
    bw = {}
    for n in sorted(set(sizes + [8192])):
        bw[n] = copy_bandwidth(rt, n * n, args.repeat)
        print(f"copy kernel {n:5d}^2 floats: {bw[n] / 1e9:5.2f} GB/s (read + write)", flush=True)
    for n in sorted(set(sizes + [8192])):
        bench_normal_map(rt, n, args.repeat, bw[n])
    for n in sizes + ([8192] if args.big else []):
        bench_bump_shade(rt, n, args.repeat, bw[n])
    return 0


if __name__ == "__main__":
    sys.exit(main())
