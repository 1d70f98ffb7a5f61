"""Throughput of the bump-mapping kernels against vectorised NumPy, peers, and a copy kernel.

    python bench/bump.py                       # 2048^2 and 8192^2 (8192^2 bump+shade: ~11.5 GiB)
    python bench/bump.py --sizes 2048          # one size
    python bench/bump.py --sizes 1024 --repeat 5
    python bench/bump.py --vectorization       # which kernels PoCL vectorises, per variant (~1 min)
    python bench/bump.py --host                # normal_map host -> host, 2048^2, 5 fresh processes
    python bench/bump.py --host --against /path/to/other/checkout --rounds 7   # paired A/B

For each size, in one run:
  * a plain copy kernel: this machine's attainable bandwidth (read + write);
  * the normal-map filter: kernel time on device buffers (16 and 1 pixels per work item),
    NumPy float32 (central, repeat), and peers on the same Sobel 3x3 filter with clamp
    edges, whole call (host array in, interleaved (H, W, 3) RGB out): ``normal_map`` against
    scipy.ndimage.sobel and cv2.Sobel (where installed) + NumPy normalisation;
  * bump + shading (sphere G-buffer, 1024x2048 height texture, central differences of
    bilinear samples, one directional light, sRGB out): ``render()`` per call with the
    G-buffer already on the device (warm) and on first use (cold: includes the upload),
    the kernels alone, and a NumPy float32 implementation of the same scheme (run in bands
    of about 2 Mpx, so that its temporaries stay small; not timed: building its planar
    input), with ratio and effective bandwidth (bytes the kernels must move / time).

Best of --repeat runs (the machine is shared: figures move by up to 2x between runs).

--host: ``normal_map`` of a 2048^2 float32 host array to a host array, as a user calls it,
each round in a fresh process (``HOST_SNIPPET``), alternating with --against's tree if
given: the first call after import (new input: runtime, programs from the binary cache,
fresh output pages), a one-off call in the warm process (new input, fresh output: the
previous result still held), repeated calls (median of 9, the previous result dropped:
pooled output), NumPy's ``numpy_normal_map`` (the same formula, median of 3), the user's
first NumPy op on the result (``2 * n - 1``), and the copy bandwidth in the same process:
np.copyto of 64 MiB into a pre-faulted array and np.copy into fresh memory, counted as read +
write bytes. Bytes normal_map must move: 4 B in + 12 B out per pixel (64 MiB at 2048^2);
fraction of copy bandwidth = (16 B x pixels / time) / copy bandwidth (repeated calls against
the pre-faulted copy, one-off calls against the fresh-memory copy). Medians over rounds.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cltex import bump as B            # noqa: E402
from cltex import device as D          # noqa: E402
from cltex import gbuffer as G         # noqa: E402
from cltex import shade as S           # noqa: E402
from cltex.runtime import resolve      # noqa: E402

CAMERA = G.Camera(eye=(0, -2.2, 0.6), fov=50)


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def mem_available() -> float:
    """Bytes of MemAvailable (Linux), or inf where unknown."""
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemAvailable:"):
                return float(line.split()[1]) * 1024
    except OSError:
        pass
    return math.inf


def copy_bandwidth(rt, n, repeat):
    """Bytes/s of the copy_f32 kernel over n floats (read n, write n), the best over local
    sizes 16, 64 and 256 (256 is usually best: ~1.5x the 16 used before 2026-12-13)."""
    src, dst = rt.empty(4 * n), rt.empty(4 * n)
    kern = rt.kernel("bump.cl", "copy_f32", B.build_options())
    kern.set_args(src, dst)
    out = 0.0
    for group in (16, 64, 256):
        def run():
            D.enqueue(rt, kern, None, (n, 1), group)
            rt.queue.finish()
        run()
        out = max(out, 8 * n / best(run, repeat))
    return out


# The sphere G-buffer in row bands (G.sphere_gbuffer's float64 temporaries at 8192^2
# would take ~15 GB): the same formulas, checked against it at a small size -------------
def sphere_gbuffer_banded(n, camera=CAMERA, band=256) -> G.GBuffer:
    eye, fwd, right, up = camera.basis()
    t = math.tan(math.radians(camera.fov) / 2)
    x = ((np.arange(n) + 0.5) / n * 2 - 1) * t
    f = {k: np.empty((n, n, c) if c else (n, n), np.float32) for k, c in
         (("position", 3), ("normal", 3), ("p_u", 3), ("p_v", 3), ("uv", 2), ("depth", 0),
          ("mask", 0), ("view_dir", 3))}
    for r0 in range(0, n, band):
        rows = np.arange(r0, min(n, r0 + band))
        y = (1 - (rows + 0.5) / n * 2) * t
        d = fwd + x[None, :, None] * right + y[:, None, None] * up
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        hit, p = G.unit_sphere_hits(d, eye)
        u = np.mod(np.arctan2(p[..., 1], p[..., 0]) / (2 * np.pi), 1.0)
        v = np.arccos(np.clip(-p[..., 2], -1, 1)) / np.pi
        _, pu, pv = G.sphere_frame(u, v)
        view = eye - p
        view /= np.maximum(np.linalg.norm(view, axis=-1, keepdims=True), 1e-300)
        m = hit[..., None]
        sl = slice(rows[0], rows[-1] + 1)
        for name, a in (("position", p), ("normal", p), ("p_u", pu), ("p_v", pv),
                        ("uv", np.stack([u, v], -1)), ("view_dir", view)):
            f[name][sl] = np.where(m, a, 0.0)
        f["depth"][sl] = np.where(hit, (p - eye) @ fwd, 0.0)
        f["mask"][sl] = hit
    return G.GBuffer(**f)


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


def _pack_rgb(gx, gy, su, sv):
    """Planar RGB of n = normalize(-su dx, -sv dy, 1) from Sobel sums gx = 8 dx (towards
    +X) and gy = 8 (h[r + 1] - h[r - 1]) = -8 dy, in float32 NumPy."""
    x = np.float32(-su / 8) * gx
    y = np.float32(sv / 8) * gy
    k = 1 / np.sqrt(x * x + y * y + 1)
    out = np.empty((3,) + gx.shape, np.float32)
    np.multiply(x, k, out=out[0])
    np.multiply(y, k, out=out[1])
    out[2] = k
    out *= 0.5
    out += 0.5
    return np.moveaxis(out, 0, -1)


def scipy_normal_map(h, su, sv):
    """A GIMP-normalmap-like Sobel 3x3 filter with scipy.ndimage (clamp edges)."""
    import scipy.ndimage as nd

    return _pack_rgb(nd.sobel(h, axis=1, mode="nearest"), nd.sobel(h, axis=0, mode="nearest"), su, sv)


def cv2_normal_map(h, su, sv):
    """The same with cv2.Sobel (BORDER_REPLICATE = clamp; OpenCV's Sobel has no wrap)."""
    import cv2

    gx = cv2.Sobel(h, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(h, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    return _pack_rgb(gx, gy, su, sv)


def peers():
    out = {}
    try:
        import scipy.ndimage  # noqa: F401
        import scipy
        out[f"scipy {scipy.__version__}"] = scipy_normal_map
    except ImportError:
        pass
    try:
        import cv2
        out[f"cv2 {cv2.__version__} ({cv2.getNumThreads()} threads)"] = cv2_normal_map
    except ImportError:
        pass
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
    Blinn-Phong with one directional light and sRGB output, all float32 planar NumPy
    (the regular frame only: no screen-space fallback, which the kernel also runs)."""
    with np.errstate(divide="ignore", invalid="ignore"):     # misses: n = 0
        return _numpy_bump_shade(planes, tex, strength, light, albedo, ks, shininess)


def _numpy_bump_shade(planes, tex, strength, light, albedo, ks, shininess):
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


def numpy_bump_shade_banded(gb, tex, *args, band_px=1 << 21, keep=8):
    """numpy_bump_shade over row bands of about band_px pixels: (seconds, every keep-th row
    of the (3, H, W) result). Building each band's planar input (the G-buffer as 18 float32
    planes) is not timed."""
    H, W = gb.shape
    rows = max(keep, band_px // W // keep * keep)
    out = np.empty((3, -(-H // keep), W), np.float32)
    total = 0.0
    for r0 in range(0, H, rows):
        sl = slice(r0, min(H, r0 + rows))
        planes = np.empty((18, sl.stop - sl.start, W), np.float32)
        k = 0
        for name in B.PLANES + ("uv",):
            a = getattr(gb, name)[sl]
            a = a[None] if a.ndim == 2 else np.moveaxis(a, -1, 0)
            planes[k:k + len(a)] = a
            k += len(a)
        t = time.perf_counter()
        res = numpy_bump_shade(planes, tex, *args)
        total += time.perf_counter() - t
        for c in range(3):
            out[c, sl.start // keep:-(-sl.stop // keep)] = res[c][::keep]
        del planes, res
    return total, out


# Which kernels PoCL vectorises (--vectorization) ----------------------------------------------
VEC_SNIPPET = r"""
import sys, numpy as np
sys.path.insert(0, {root!r})
from cltex import bump as B, shade as S, gbuffer as G
gb = G.sphere_gbuffer(64, 64, G.Camera(eye=(0, 0, -3), target=(0, 0, 0), up=(0, 1, 0)))  # a pole: *_fix run
tex = np.random.default_rng(0).random((32, 64), dtype=np.float32)
{call}
"""


EXPLICIT = "explicit: "   # a case whose kernel is written in vector types (expected: no widening)


def vectorization_report(root) -> int:
    """Runs each case in its own process with POCL_VECTORIZER_REMARKS=1 POCL_KERNEL_CACHE=0
    PYOPENCL_NO_CACHE=1 CLTEX_CACHE_DIR=off (LLVM buffers its remarks, so one process per case) and prints whether LLVM's loop
    vectoriser took every work-group function compiled for it (one SLP-paired instruction
    or one builtin call costs 2-5x silently). Returns the number of failing cases."""
    import re
    import subprocess

    cases = [("G-buffer upload, bump_derivs, bump_normals(_fix), central bilinear repeat",
              "B.perturb_normals(gb, tex)")]
    cases += [(f"  same, {s} {f} {w}", f"B.perturb_normals(gb, tex, scheme={s!r}, filter={f!r}, wrap={w!r})")
              for s in B.SCHEMES[:-1] for f in B.FILTERS
              for w in (("repeat", "clamp", "mirror") if s == "central" else ("repeat",))
              if (s, f, w) != ("central", "bilinear", "repeat")]
    cases += [
        ("  same, float64, face_viewer", "B.perturb_normals(gb, tex, dtype=np.float64, face_viewer=True)"),
        ("shade, constant albedo, directional + point light",
         "S.shade(gb, gb.normal, lights=(S.Light(), S.Light('point', (1, -2, 2))))"),
        ("shade, texture albedo", "S.shade(gb, gb.normal, albedo=np.full((8, 8, 3), 0.5, np.float32))"),
        ("shade, per-pixel albedo", "S.shade(gb, gb.normal, albedo=np.full((64, 64, 3), 0.5, np.float32))"),
        ("render: bump_derivs + bump_shade(_fix), face_viewer", "S.render(gb, tex)"),
        ("render: no face_viewer, 2 lights, linear out",
         "S.render(gb, tex, face_viewer=False, srgb=False, lights=(S.Light(), S.Light()))"),
        ("normal_map, 1 px/item (also the tail columns of the others)",
         "B.normal_map(tex, pixels_per_item=1)"),
        (EXPLICIT + "normal_map, 16 px/item (default): explicit float16", "B.normal_map(tex)"),
        (EXPLICIT + "normal_map, 32 px/item: explicit float16", "B.normal_map(tex, pixels_per_item=32)"),
    ]
    env = dict(os.environ, POCL_VECTORIZER_REMARKS="1", POCL_KERNEL_CACHE="0",
               PYOPENCL_NO_CACHE="1", CLTEX_CACHE_DIR="off")   # binary caches skip the compile
    bad = 0
    for label, call in cases:
        out = subprocess.run([sys.executable, "-c", VEC_SNIPPET.format(root=str(root), call=call)],
                             env=env, capture_output=True, text=True)
        text = out.stdout + out.stderr
        verdicts = [p.split(":0:0:")[-1].strip() for p in re.split(r"<unknown>|\n", text)]
        loops = [v for v in verdicts if v.startswith(("vectorized loop", "loop not vectorized:"))]
        widths = sorted({re.search(r"width: (\d+)", v).group(1) for v in loops if v.startswith("vec")})
        fails = sorted({v for v in loops if v.startswith("loop not")})
        explicit = label.startswith(EXPLICIT)
        label = label.removeprefix(EXPLICIT)
        if out.returncode:
            fails = ["error: " + (text.strip().splitlines() or ["?"])[-1]]
        elif not loops:
            fails = ["no vectoriser verdict (remarks not printed?)"]
        elif explicit:       # written in vector types: the loop vectoriser leaves it alone
            fails, widths = [], ["explicit float16"]
        bad += bool(fails)
        print(f"{label:72s} " + (f"NOT vectorized: {'; '.join(fails)}" if fails else
                                 f"vectorized, width {'/'.join(widths)} ({len(loops)} functions)"),
              flush=True)
    print(f"{bad} case(s) with a kernel not vectorized")
    return bad


# Benchmarks ----------------------------------------------------------------------------------
def bench_normal_map(rt, n, repeat, copy_bw):
    h = np.random.default_rng(0).random((n, n), dtype=np.float32)
    src, out = rt.to_device(h), rt.empty(12 * n * n)
    s = B.DEFAULT_STRENGTH
    rows = []
    for pix in (16, 4, 1):
        def run():
            B.run_normal_map(rt, src, out, n, n, "central", "repeat", s * n, s * n, pix)
            rt.queue.finish()
        run()
        rows.append((pix, best(run, repeat)))
    tnp = best(lambda: numpy_normal_map(h, s * n, s * n), 1 if n > 4096 else 2)
    mp = n * n / 1e6
    nbytes = 16 * n * n                       # read 4 B of height, write 12 B of RGB per pixel
    for pix, t in rows:
        print(f"normal map  {n:5d}^2  central/repeat  {pix:2d} px/item: {mp / t:8.1f} Mpx/s  "
              f"NumPy {mp / tnp:6.1f} Mpx/s  ratio {tnp / t:5.1f}x  "
              f"bandwidth {nbytes / t / 1e9:5.2f} GB/s = {nbytes / t / copy_bw:4.0%} of copy", flush=True)
    del src, out

    # peers: Sobel 3x3, clamp edges, whole call from a host array to interleaved RGB
    ours = lambda: B.normal_map(h, scheme="sobel", wrap="clamp", strength=s)
    ref = ours()
    t_ours = best(ours, repeat)
    print(f"normal map  {n:5d}^2  sobel/clamp whole call: cltex {mp / t_ours:7.1f} Mpx/s", flush=True)
    del ref
    for name, fn in peers().items():
        got = fn(h, s * n, s * n)
        diff = float(np.abs(got - B.normal_map(h, scheme="sobel", wrap="clamp", strength=s)).max())
        del got
        t = best(lambda: fn(h, s * n, s * n), 1 if n > 4096 else repeat)
        print(f"            {n:5d}^2  sobel/clamp whole call: {name:24s} {mp / t:7.1f} Mpx/s  "
              f"cltex / peer = {t / t_ours:5.1f}x  (max |difference| {diff:.1e})", flush=True)


def bench_bump_shade(rt, n, repeat, copy_bw):
    gb = sphere_gbuffer_banded(n)
    tex = np.random.default_rng(1).random((1024, 2048), dtype=np.float32)
    tex.setflags(write=False)                 # read-only: uploaded once (texture_buffer)
    light = S.Light(vector=(-0.6, -0.9, 0.8), color=(1, 1, 1))
    kw = dict(lights=(light,), albedo=(0.8, 0.2, 0.01), ambient=(0, 0, 0), ks=0.3, shininess=40.0,
              background=(0, 0, 0), srgb=True)
    call = lambda: S.render(gb, tex, strength=0.002, face_viewer=False, **kw)
    mp = n * n / 1e6
    hit = float(gb.mask.mean())

    # NumPy first (its temporaries are gone before the device copies exist)
    tnp, ref = numpy_bump_shade_banded(gb, tex, np.float32(0.002), light.vector, kw["albedo"],
                                       np.float32(0.3), 40.0)
    if n <= 4096:                             # best of 2 where it is quick
        tnp = min(tnp, numpy_bump_shade_banded(gb, tex, np.float32(0.002), light.vector,
                                               kw["albedo"], np.float32(0.3), 40.0)[0])

    warmup = sphere_gbuffer_banded(64)        # builds the programs: not part of the cold call
    S.render(warmup, tex, strength=0.002, face_viewer=False, **kw)
    del warmup
    t = time.perf_counter()
    img = call()                              # cold: packs and uploads the G-buffer
    t_cold = time.perf_counter() - t
    diff = np.abs(np.moveaxis(img[::8], -1, 0) - ref)
    agree = float(np.mean(diff < 1e-3))       # NumPy has no screen-space fallback
    del img, ref, diff

    def warm():
        img = call()
        del img
    t_warm = best(warm, repeat)

    # the kernels alone (device buffers, G-buffer and texture already uploaded)
    dg = B.device_gbuffer(rt, gb)
    out = rt.empty(12 * n * n)

    def kernels():
        S.bump_shade_on_device(rt, gb, dg, tex, strength=0.002, scheme="central", filter="bilinear",
                               wrap="repeat", face_viewer=False, out=out, **kw)
    kernels()
    t_kern = best(kernels, repeat)
    del out
    # bytes: bump_derivs reads u, v (8) and writes h, d_u, d_v (12); bump_shade reads 19
    # planes (normal, p_u, p_v, position, view 15, mask 1, h d_u d_v 3: 76 B; neighbours
    # come from cache) and writes RGB (12); the 8 MB texture once
    nbytes = n * n * (8 + 12 + 76 + 12) + tex.nbytes
    print(f"bump+shade  {n:5d}^2  central/bilinear, {hit:.0%} hits: render() {mp / t_warm:7.1f} Mpx/s "
          f"(first call, G-buffer upload included: {mp / t_cold:6.1f})  NumPy {mp / tnp:5.2f} Mpx/s  "
          f"ratio {tnp / t_warm:5.1f}x  (first call {tnp / t_cold:4.1f}x)", flush=True)
    print(f"            {n:5d}^2  kernels alone {mp / t_kern:7.1f} Mpx/s = {t_kern * 1e3:.0f} ms of "
          f"{t_warm * 1e3:.0f} ms per call; bandwidth {nbytes / t_kern / 1e9:5.2f} GB/s = "
          f"{nbytes / t_kern / copy_bw:4.0%} of copy ({nbytes / (n * n):.0f} B/px); "
          f"{dg.nfix} degenerate-frame pixels redone; {agree:.2%} of pixels within 1e-3 of NumPy",
          flush=True)


# normal_map host -> host (--host), each round a fresh process ---------------------------------
HOST_SNIPPET = r"""
import json, os, sys, time
t0 = time.perf_counter()
import numpy as np
import cltex.runtime as R
from pathlib import Path
if (Path({tree!r}) / "kernels" / "bump.cl").is_file():   # that tree's kernels, not the installed ones
    R.kernel_dir = lambda: Path({tree!r}) / "kernels"
from cltex import bump as B
t_import = time.perf_counter() - t0
sys.path.insert(0, {bench!r})
from bump import numpy_normal_map

def med(fn, k):
    ts = []
    for _ in range(k):
        t = time.perf_counter(); x = fn(); ts.append(time.perf_counter() - t); del x
    return float(np.median(ts))

n = {n}
rng = np.random.default_rng(0)
h1, h2, h = (rng.random((n, n), dtype=np.float32) for _ in range(3))
t = time.perf_counter(); r1 = B.normal_map(h1); first = time.perf_counter() - t
t = time.perf_counter(); r2 = B.normal_map(h2); oneoff = time.perf_counter() - t   # r1 held
del r1, r2
keep = [B.normal_map(h)]
def again():
    keep[0] = None              # the previous result dies first, as in  n = normal_map(h)
    keep[0] = B.normal_map(h)
repeated = med(again, 9)
res = keep[0]
first_op = med(lambda: 2 * res - 1, 5)
ref = numpy_normal_map(h, B.DEFAULT_STRENGTH * n, B.DEFAULT_STRENGTH * n)
diff = float(np.abs(np.asarray(res) - ref).max())
numpy_t = med(lambda: numpy_normal_map(h, B.DEFAULT_STRENGTH * n, B.DEFAULT_STRENGTH * n), 3)
src = np.ones(16 << 20, np.float32)
dst = np.zeros_like(src)
copy = med(lambda: np.copyto(dst, src), 9)
fresh = med(lambda: src.copy(), 9)
print(json.dumps(dict(import_s=t_import, first=first, oneoff=oneoff, repeated=repeated,
                      numpy=numpy_t, first_op=first_op, copy=copy, fresh=fresh,
                      copy_bytes=2 * src.nbytes, contiguous=bool(res.flags.c_contiguous),
                      diff_numpy=diff, load=os.getloadavg()[0])))
"""


def bench_host(trees, n=2048, rounds=5):
    """normal_map host -> host in fresh processes, the trees alternated each round (A/B):
    prints each round and the medians; returns {tree: {figure: median}}."""
    import json
    import statistics
    import subprocess

    bench = str(Path(__file__).resolve().parent)
    runs = {t: [] for t in trees}
    nbytes = 16 * n * n
    for r in range(rounds):
        for tree in trees:
            env = dict(os.environ, PYTHONPATH=tree + os.pathsep + os.environ.get("PYTHONPATH", ""))
            out = subprocess.run([sys.executable, "-c", HOST_SNIPPET.format(bench=bench, n=n, tree=tree)],
                                 env=env, capture_output=True, text=True, cwd=tree)
            if out.returncode:
                raise SystemExit(f"{tree}: {out.stderr.strip()[-2000:]}")
            d = json.loads(out.stdout.strip().splitlines()[-1])
            runs[tree].append(d)
            print(f"round {r + 1} {Path(tree).name:12s} load {d['load']:.1f}: first {d['first'] * 1e3:6.1f} ms  "
                  f"one-off {d['oneoff'] * 1e3:5.1f}  repeated {d['repeated'] * 1e3:5.2f}  NumPy "
                  f"{d['numpy'] * 1e3:5.1f} ({d['numpy'] / d['repeated']:4.1f}x)  copy "
                  f"{d['copy_bytes'] / d['copy'] / 1e9:4.1f} GB/s, fresh {d['copy_bytes'] / d['fresh'] / 1e9:4.1f}  "
                  f"first op {d['first_op'] * 1e3:5.1f} ms", flush=True)
    summary = {}
    for tree, ds in runs.items():
        m = {k: statistics.median(d[k] for d in ds) for k in ds[0] if k not in ("contiguous",)}
        ratio = statistics.median(d["numpy"] / d["repeated"] for d in ds)
        ratio1 = statistics.median(d["numpy"] / d["oneoff"] for d in ds)
        frac = statistics.median(nbytes / d["repeated"] / (d["copy_bytes"] / d["copy"]) for d in ds)
        frac1 = statistics.median(nbytes / d["oneoff"] / (d["copy_bytes"] / d["fresh"]) for d in ds)
        frac1c = statistics.median(nbytes / d["oneoff"] / (d["copy_bytes"] / d["copy"]) for d in ds)
        m.update(ratio=ratio, ratio_oneoff=ratio1, frac=frac, frac_oneoff=frac1, frac_oneoff_prefaulted=frac1c)
        summary[tree] = m
        print(f"{tree}: medians of {len(ds)} rounds, {n}^2, {nbytes / 2 ** 20:.0f} MiB moved "
              f"(4 B in + 12 B out per pixel), result C-contiguous: {ds[0]['contiguous']}, max |diff| to "
              f"NumPy {m['diff_numpy']:.1e}\n"
              f"  first call after import {m['first'] * 1e3:.1f} ms (import {m['import_s'] * 1e3:.0f} ms before it)\n"
              f"  one-off (warm process, new input, fresh output) {m['oneoff'] * 1e3:.1f} ms = {ratio1:.1f}x NumPy, "
              f"{frac1:.2f} of fresh-memory copy bandwidth ({m['copy_bytes'] / m['fresh'] / 1e9:.1f} GB/s), "
              f"{frac1c:.2f} of pre-faulted copy\n"
              f"  repeated {m['repeated'] * 1e3:.2f} ms = {ratio:.1f}x NumPy ({m['numpy'] * 1e3:.1f} ms), "
              f"{frac:.2f} of copy bandwidth ({m['copy_bytes'] / m['copy'] / 1e9:.1f} GB/s, np.copyto of 64 MiB)\n"
              f"  first NumPy op on the result (2 * n - 1) {m['first_op'] * 1e3:.1f} ms", flush=True)
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[2048, 8192])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--vectorization", action="store_true",
                    help="only report which bump/shade kernels PoCL vectorises (~1 minute)")
    ap.add_argument("--host", action="store_true",
                    help="only normal_map host -> host at 2048^2, in fresh processes (A/B with --against)")
    ap.add_argument("--against", metavar="TREE", action="append", default=[],
                    help="with --host: another checkout, alternated (may be repeated)")
    ap.add_argument("--rounds", type=int, default=5, help="with --host: processes per tree")
    args = ap.parse_args(argv)
    if args.host:
        root = str(Path(__file__).resolve().parent.parent)
        bench_host([root] + [str(Path(t).resolve()) for t in args.against], rounds=args.rounds)
        return 0
    if args.vectorization:
        return int(vectorization_report(Path(__file__).resolve().parent.parent) > 0)
    rt = resolve(None)
    print(f"device: {rt.device.name.strip()} ({rt.device.max_compute_units} compute units); "
          f"load average {os.getloadavg()[0]:.1f}")
    small = sphere_gbuffer_banded(96, band=40)
    check = G.sphere_gbuffer(96, 96, CAMERA)
    assert all(np.array_equal(getattr(small, k), getattr(check, k)) for k in B.PLANES + ("uv", "depth"))
    sizes = sorted(set(args.sizes))
    bw = {}
    for n in sizes:
        bw[n] = copy_bandwidth(rt, n * n, args.repeat)
        print(f"copy kernel {n:5d}^2 floats: {bw[n] / 1e9:5.2f} GB/s (read + write)", flush=True)
    for n in sizes:
        bench_normal_map(rt, n, args.repeat, bw[n])
    for n in sizes:
        need = n * n * (76 + 72 + 12 + 12) + (1 << 30)   # host G-buffer, device copy, h/d, RGB
        if need > mem_available():
            print(f"bump+shade  {n:5d}^2  skipped: needs ~{need / 2 ** 30:.1f} GiB, "
                  f"{mem_available() / 2 ** 30:.1f} GiB available")
            continue
        bench_bump_shade(rt, n, max(args.repeat, 5), bw[n])
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
