"""Bump mapping (Blinn 1978): perturbed normals on a G-buffer, and normal-map baking.

For a surface p(u, v) with n = p_u x p_v and a height s d(u, v) (s the ``strength``, in
world units per unit of d), the perturbed normal is, to first order in d,

    n' = n + s (d_u (n x p_v) - d_v (n x p_u)) / |n|        (conventions.md section 3;
                                                            the lecture prints a + sign)

normalised. Height sources: a 2D array (or a grayscale image file, ``load_height``)
sampled at the G-buffer's uv, or an analytic source (``NoiseHeight``, ``UVHeight``, or any
object with ``evaluate(gbuffer, runtime=None) -> (d, d_u, d_v)``, (H, W) arrays) that also
gives exact derivatives (``scheme="analytic"``).

Texture space (as in ``cltex.gbuffer``): an (H, W) height array has row 0 on top; texel
(r, c) has its centre at u = (c + 1/2) / W, v = 1 - (r + 1/2) / H (v upwards, OpenGL).
Derivatives are per unit of u and v: texel differences are divided by the texel size
1/W (1/H), so the result does not depend on the resolution.

Derivative schemes (h the texel size, d sampled with the chosen filter):
  backward  (d(u) - d(u - h)) / h          the lecture's d_ij - d_(i-1)j; first order
  forward   (d(u + h) - d(u)) / h          first order
  central   (d(u + h) - d(u - h)) / 2h     second order
  sobel     1/8 [1 2 1]^T [-1 0 1] / h     central, smoothed across
  scharr    1/32 [3 10 3]^T [-1 0 1] / h   central, smoothed across (better isotropy)
  analytic  exact derivatives of a procedural source
"""

from __future__ import annotations

import math
import mmap
import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import InputError
from .gbuffer import GBuffer
from .imageio import read_image, write_image
from .noise import Noise, noise_at
from .runtime import Runtime, resolve

SCHEMES = ("backward", "forward", "central", "sobel", "scharr", "analytic")
FILTERS = ("bilinear", "bicubic")
WRAPS = ("repeat", "clamp", "mirror")
GREENS = ("opengl", "directx")
DEFAULT_STRENGTH = 0.01      # world units (uv square = 1 unit) per unit of height
_FILE = "bump.cl"
_WEIGHTS = {"sobel": (0.25, 0.5, 0.25), "scharr": (0.1875, 0.625, 0.1875)}


# Validation ------------------------------------------------------------------------------
def _choice(name, value, allowed):
    if value not in allowed:
        raise InputError(f"{name}: expected one of {', '.join(allowed)}, got {value!r}")
    return value


def _number(name, value, lo=None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v) or (lo is not None and v < lo):
        raise InputError(f"{name}: expected a finite number{f' >= {lo}' if lo is not None else ''}, "
                         f"got {value!r}")
    return v


def check_height(height, name: str = "height") -> np.ndarray:
    """``height`` as a contiguous (H, W) float32 array; InputError if it is not 2D, not
    numeric or not finite."""
    arr = np.asarray(height)
    if arr.dtype.kind not in "fiub":
        raise InputError(f"{name}: expected a numeric (H, W) array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise InputError(f"{name}: expected a 2D (H, W) array, got shape {arr.shape}")
    if arr.shape[0] * arr.shape[1] >= 2 ** 31:
        raise InputError(f"{name}: at most 2**31 texels, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite values, found NaN or infinity")
    return np.ascontiguousarray(arr, np.float32)


def load_height(path) -> np.ndarray:
    """A height map from a grayscale image (8/16-bit PNG scaled to [0, 1], float TIFF or
    .npy as stored; colour images are reduced to luma): (H, W) float32."""
    arr = read_image(path, gray=True)
    return check_height(arr, str(path))


def _real(dtype):
    real = np.dtype(dtype).type
    if real not in (np.float32, np.float64):
        raise InputError(f"dtype: expected float32 or float64, got {np.dtype(dtype).name}")
    return real


# Analytic height sources -------------------------------------------------------------------
class UVHeight:
    """An analytic height d(u, v) given as ``func(u, v) -> (d, d_u, d_v)`` on float64
    arrays (derivatives per unit of u and v)."""

    def __init__(self, func: Callable):
        self.func = func

    def evaluate(self, gbuffer: GBuffer, runtime=None):
        u = gbuffer.uv[..., 0].astype(np.float64)
        v = gbuffer.uv[..., 1].astype(np.float64)
        d, du, dv = (np.broadcast_to(np.asarray(a, np.float64), u.shape) for a in self.func(u, v))
        return d, du, dv


@dataclass(frozen=True)
class NoiseHeight:
    """A procedural height from ``cltex.noise`` with its analytic gradient.

    space : "position" evaluates the noise at the world position (a solid texture: no uv
        seam or pole distortion), d_u = grad . p_u, d_v = grad . p_v;
        "uv" evaluates it at (scale u, scale v), d_u = scale dN/dx, d_v = scale dN/dy.
    """

    noise: Noise = Noise(octaves=4, frequency=24.0)
    space: str = "position"
    scale: float = 1.0

    def __post_init__(self):
        _choice("space", self.space, ("position", "uv"))
        _number("scale", self.scale)

    def evaluate(self, gbuffer: GBuffer, runtime=None):
        hit = gbuffer.mask > 0.5
        shape = gbuffer.shape
        d, du, dv = (np.zeros(shape) for _ in range(3))
        if not hit.any():
            return d, du, dv
        if self.space == "position":
            pts = gbuffer.position[hit] * np.float32(self.scale)
            val, grad = noise_at(pts, self.noise, gradient=True, runtime=runtime)
            grad = grad.astype(np.float64) * self.scale
            du[hit] = np.einsum("ij,ij->i", grad, gbuffer.p_u[hit])
            dv[hit] = np.einsum("ij,ij->i", grad, gbuffer.p_v[hit])
        else:
            pts = gbuffer.uv[hit] * np.float32(self.scale)
            val, grad = noise_at(pts, self.noise, gradient=True, runtime=runtime)
            du[hit] = grad[:, 0] * self.scale
            dv[hit] = grad[:, 1] * self.scale
        d[hit] = val
        return d, du, dv


def angle_deg(a, b) -> np.ndarray:
    """Angle between vectors (..., 3) in degrees, float64, as atan2(|a x b|, a . b): accurate
    near 0, where arccos of a rounded dot product is not (1e-8 off gives 0.008 degrees)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, -1)))


# NumPy sampling (float64): the reference the kernels are tested against ------------------
def wrap_index(i, n: int, wrap: str):
    """Texel indices wrapped into [0, n): repeat, clamp to edge, or mirrored repeat."""
    i = np.asarray(i)
    if wrap == "repeat":
        return np.mod(i, n)
    if wrap == "clamp":
        return np.clip(i, 0, n - 1)
    t = np.mod(i, 2 * n)
    return np.where(t >= n, 2 * n - 1 - t, t)


def _catmull_rom(t):
    return [t * (t * (-0.5 * t + 1.0) - 0.5), t * t * (1.5 * t - 2.5) + 1.0,
            t * (t * (-1.5 * t + 2.0) + 0.5), t * t * (0.5 * t - 0.5)]


def sample(height, u, v, *, filter: str = "bilinear", wrap: str = "repeat") -> np.ndarray:
    """d at texture coordinates (u, v) (arrays of one shape), float64.

    bilinear: the 2 x 2 nearest texels; bicubic: Catmull-Rom over 4 x 4 (interpolating,
    smooth first derivative: removes the stair-steps of 8-bit heights). Texel (r, c) sits
    at u = (c + 1/2) / W, v = 1 - (r + 1/2) / H.
    """
    _choice("filter", filter, FILTERS)
    _choice("wrap", wrap, WRAPS)
    tex = np.asarray(height, np.float64)
    h, w = tex.shape
    x = np.asarray(u, np.float64) * w - 0.5
    y = (1.0 - np.asarray(v, np.float64)) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    if filter == "bilinear":
        taps, wx, wy = (0, 1), [1 - fx, fx], [1 - fy, fy]
    else:
        taps, wx, wy = (-1, 0, 1, 2), _catmull_rom(fx), _catmull_rom(fy)
    out = np.zeros(np.shape(x))
    for a, wa in zip(taps, wy):
        r = wrap_index(y0 + a, h, wrap)
        for b, wb in zip(taps, wx):
            out += wa * wb * tex[r, wrap_index(x0 + b, w, wrap)]
    return out


def derivatives_reference(height, u, v, *, scheme: str = "central", filter: str = "bilinear",
                          wrap: str = "repeat"):
    """(d, d_u, d_v) at (u, v) by ``scheme`` over filtered samples a texel apart, float64."""
    _choice("scheme", scheme, SCHEMES[:-1])
    h, w = np.shape(height)
    hu, hv = 1.0 / w, 1.0 / h
    S = lambda a, b: sample(height, u + a * hu, v + b * hv, filter=filter, wrap=wrap)
    c = S(0, 0)
    if scheme == "backward":
        return c, (c - S(-1, 0)) * w, (c - S(0, -1)) * h
    if scheme == "forward":
        return c, (S(1, 0) - c) * w, (S(0, 1) - c) * h
    if scheme == "central":
        return c, (S(1, 0) - S(-1, 0)) * w / 2, (S(0, 1) - S(0, -1)) * h / 2
    we, wc, _ = _WEIGHTS[scheme]
    du = sum(wk * (S(1, k) - S(-1, k)) for k, wk in zip((-1, 0, 1), (we, wc, we))) * w / 2
    dv = sum(wk * (S(k, 1) - S(k, -1)) for k, wk in zip((-1, 0, 1), (we, wc, we))) * h / 2
    return c, du, dv


def sphere_test_height(A: float, k: int = 3):
    """An analytic height on the unit sphere, smooth and 0 at the poles, with its exact
    derivatives: d(u, v) = A cos(2 pi k u) sin^2(pi v); returns f(u, v) -> (d, d_u, d_v).
    Used by the tests, benchmarks and study as the displaced-sphere check."""
    def f(u, v):
        c, s = np.cos(2 * np.pi * k * u), np.sin(2 * np.pi * k * u)
        sv, cv = np.sin(np.pi * v), np.cos(np.pi * v)
        return A * c * sv ** 2, -A * 2 * np.pi * k * s * sv ** 2, A * c * 2 * np.pi * sv * cv
    return f


def displaced_sphere_normal(uv, f) -> np.ndarray:
    """Exact unit normal (..., 3) float64 of the displaced unit sphere q = (1 + d) p
    (``gbuffer.sphere_frame``): q_u x q_v with q_u = (1 + d) p_u + d_u p, at uv (..., 2),
    for a height ``f(u, v) -> (d, d_u, d_v)``; NaN at the exact poles (0 / 0)."""
    from .gbuffer import sphere_frame

    u, v = np.asarray(uv[..., 0], np.float64), np.asarray(uv[..., 1], np.float64)
    p, pu, pv = sphere_frame(u, v)
    d, du, dv = (np.asarray(a, np.float64)[..., None] for a in f(u, v))
    n = np.cross((1 + d) * pu + du * p, (1 + d) * pv + dv * p)
    with np.errstate(invalid="ignore", divide="ignore"):
        return n / np.linalg.norm(n, axis=-1, keepdims=True)


def perturb_reference(gbuffer: GBuffer, d, du, dv, *, strength: float = 1.0,
                      face_viewer: bool = False) -> np.ndarray:
    """Blinn's formula literally, float64: n = p_u x p_v oriented like the G-buffer normal
    N (sigma = sign(n . N)), n' = n + sigma s (d_u (n x p_v) - d_v (n x p_u)) / |n|,
    normalised. Degenerate frames (|n| <= 1e-3 (|p_u|^2 + |p_v|^2)) use the screen-space
    surface gradient (see kernels/bump.cl). Returns (H, W, 3); 0 on a miss."""
    f = lambda a: np.asarray(a, np.float64)
    N, pu, pv, P = f(gbuffer.normal), f(gbuffer.p_u), f(gbuffer.p_v), f(gbuffer.position)
    du, dv, d = f(du)[..., None], f(dv)[..., None], f(d)
    n = np.cross(pu, pv)
    sigma = np.where(np.sum(n * N, -1, keepdims=True) < 0, -1.0, 1.0)
    n *= sigma
    ln = np.linalg.norm(n, axis=-1, keepdims=True)
    regular = ln > 1e-3 * (np.sum(pu * pu, -1, keepdims=True) + np.sum(pv * pv, -1, keepdims=True))
    with np.errstate(divide="ignore", invalid="ignore"):
        blinn = n + sigma * strength * (du * np.cross(n, pv) - dv * np.cross(n, pu)) / ln
        blinn /= np.linalg.norm(blinn, axis=-1, keepdims=True)
    out = np.where(regular, blinn, _screen_space(gbuffer, P, N, d, strength))
    if face_viewer:
        V = f(gbuffer.view_dir)
        nv = np.sum(out * V, -1, keepdims=True)
        out = out + np.where(nv < 0, 0.01 - nv, 0.0) * V
        out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return np.where(gbuffer.mask[..., None] > 0.5, np.nan_to_num(out), 0.0)


def _screen_space(gbuffer, P, N, d, strength):
    """normalize(N - s g), g the screen-space surface gradient (Mikkelsen 2010)."""
    m = gbuffer.mask > 0.5
    H, W = m.shape

    def pick(axis):
        idx = np.indices((H, W))
        fwd, bwd = idx.copy(), idx.copy()
        fwd[axis] = np.minimum(idx[axis] + 1, (H, W)[axis] - 1)
        bwd[axis] = np.maximum(idx[axis] - 1, 0)
        a = np.where(m[fwd[0], fwd[1]], 1, 0)
        b_ok = m[bwd[0], bwd[1]]
        ia = np.where(a[None] == 1, fwd, idx)
        ib = np.where((a[None] == 0) & b_ok[None], bwd, idx)
        return (P[ia[0], ia[1]] - P[ib[0], ib[1]]), (d[ia[0], ia[1]] - d[ib[0], ib[1]])

    sx, dhx = pick(1)
    sy, dhy = pick(0)
    r1, r2 = np.cross(sy, N), np.cross(N, sx)
    det = np.sum(sx * r1, -1, keepdims=True)
    area = np.sum(sx * sx + sy * sy, -1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where((np.abs(det) > 1e-6 * area) & (area > 0), 1.0 / det, 0.0)
    g = (dhx[..., None] * r1 + dhy[..., None] * r2) * inv
    out = N - strength * g
    return out / np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-300)


# The kernels ------------------------------------------------------------------------------
def _options(scheme="central", filter="bilinear", wrap="repeat", real=np.float32, pix=None):
    opts = [f"-DCLTEX_SCHEME={SCHEMES.index(scheme) if scheme != 'analytic' else 2}",
            f"-DCLTEX_FILTER={FILTERS.index(filter)}", f"-DCLTEX_WRAP={WRAPS.index(wrap)}"]
    if real is np.float64:
        opts.append("-DCLTEX_FP64")
    if pix:
        opts.append(f"-DCLTEX_PIX={pix}")
    return tuple(opts)


GROUP = 64    # local size along axis 0 of the bump and shade kernels (64 or more: measured
              # 10-15% faster than 16 at 2048^2, fewer work-groups for PoCL to schedule)


def launch(rt: Runtime, kern, n0: int, n1: int = 1, group: int = 16):
    """Enqueue ``kern`` over exactly (n0, n1) items: a main launch with axis 0 a multiple of
    ``group`` (local size (group, 1)) and a tail launch at an offset (no bounds checks)."""
    import pyopencl as cl

    main = n0 // group * group
    if main:
        cl.enqueue_nd_range_kernel(rt.queue, kern, (main, n1), (group, 1))
    if n0 > main:
        cl.enqueue_nd_range_kernel(rt.queue, kern, (n0 - main, n1), None,
                                   global_work_offset=(main, 0))


_PLANES = ("position", "normal", "p_u", "p_v", "view_dir", "mask")


def pack_gbuffer(gbuffer: GBuffer, dtype=np.float32) -> np.ndarray:
    """The G-buffer as planes: (16, H, W) position xyz, normal xyz, p_u xyz, p_v xyz,
    view_dir xyz, mask (the first 16 planes of ``device_gbuffer``'s layout)."""
    H, W = gbuffer.shape
    out = np.empty((16, H, W), dtype)
    _fill_planes(out, gbuffer, _PLANES)
    return out


def _fill_planes(out, gbuffer, names):
    k = 0
    for name in names:
        arr = getattr(gbuffer, name)
        if arr.ndim == 2:
            out[k] = arr
            k += 1
        else:
            c = arr.shape[-1]
            np.copyto(out[k:k + c], np.moveaxis(arr, -1, 0), casting="unsafe")
            k += c
    return k


# Device-side caches: G-buffers, textures, scratch buffers -------------------------------
GPLANES = 18                 # device G-buffer planes: the 16 of pack_gbuffer, then u, v
_CACHE_LOCK = threading.RLock()


def _pad(width: int) -> int:
    """Leading values before plane 0 (>= width, a multiple of 32 floats): the kernels load
    the neighbours i - 1 and i - width of every pixel unconditionally."""
    return -(-max(int(width), 1) // 32) * 32


@dataclass(frozen=True)
class DeviceGBuffer:
    """A G-buffer on the device, planar: ``buf`` holds ``pad`` values then GPLANES planes
    of height x width (kernels/bump.cl gives the plane order). ``fix`` lists the hit pixels
    whose uv frame is degenerate or nearly so: the main kernels skip the screen-space
    fallback (16 neighbour loads and ~50 operations a pixel) and *_fix kernels redo these
    pixels only (a sphere's poles: a few dozen)."""

    buf: object
    pad: int
    width: int
    height: int
    dtype: type
    fix: object = None       # int32 indices of the pixels the *_fix kernels redo, or None
    nfix: int = 0

    @property
    def npix(self) -> int:
        return self.width * self.height


def map_for_write(rt: Runtime, buf, count: int, dtype):
    """Map ``count`` values of device buffer ``buf`` for writing (zero copy on a CPU
    device): returns (array, release); call ``release()`` when written."""
    import pyopencl as cl

    arr, _ = cl.enqueue_map_buffer(rt.queue, buf, cl.map_flags.WRITE_INVALIDATE_REGION, 0,
                                   (int(count),), dtype)
    return arr, lambda: arr.base.release(rt.queue)


def _upload_gbuffer(rt: Runtime, gbuffer: GBuffer, real) -> DeviceGBuffer:
    """Each GBuffer field is wrapped without a copy (CL_MEM_USE_HOST_PTR) and split into
    planes by the deinterleave kernel (2048^2: ~0.1 s against ~0.3 s for NumPy's strided
    copies into a mapped buffer; 8192^2: seconds less)."""
    import pyopencl as cl

    H, W = gbuffer.shape
    pad, npix = _pad(W), H * W
    count = pad + GPLANES * npix
    if count >= 2 ** 31:
        raise InputError(f"gbuffer: {H} x {W} pixels are too many for int32 plane offsets")
    isz = np.dtype(real).itemsize
    buf = cl.Buffer(rt.context, cl.mem_flags.READ_WRITE, size=count * isz)
    cl.enqueue_fill_buffer(rt.queue, buf, real(0), 0, pad * isz)
    mf = cl.mem_flags
    k, held = 0, []
    for name in _PLANES + ("uv",):
        arr = np.ascontiguousarray(getattr(gbuffer, name), np.float32)
        ch = 1 if arr.ndim == 2 else arr.shape[-1]
        src = cl.Buffer(rt.context, mf.READ_ONLY | mf.USE_HOST_PTR, hostbuf=arr)
        kern = rt.kernel(_FILE, "deinterleave", _options(real=real) + (f"-DCLTEX_CH={ch}",))
        kern.set_args(src, np.int32(npix), np.int32(pad + k * npix), buf)
        launch(rt, kern, npix, 1, 4 * GROUP)
        held.append((src, arr))
        k += ch
        if len(held) > 2:                      # bound the wrapped sources in flight
            rt.queue.finish()
            held.clear()
    flags = rt.empty(npix)
    kern = rt.kernel(_FILE, "bump_fallback_flags", _options(real=real))
    kern.set_args(buf, np.int32(pad), np.int32(npix), flags)
    launch(rt, kern, npix, 1, 4 * GROUP)
    idx = np.flatnonzero(rt.from_device(flags, (npix,), np.int8)).astype(np.int32)
    del held
    fix = rt.to_device(idx) if idx.size else None
    return DeviceGBuffer(buf, pad, W, H, real, fix, int(idx.size))


def run_fix(rt: Runtime, kern, dg: DeviceGBuffer, *args):
    """Enqueue a *_fix kernel over dg's listed pixels: ``args`` are its arguments before
    the index buffer, then the output."""
    if not dg.nfix:
        return
    *head, out = args
    kern.set_args(*head, dg.fix, out)
    launch(rt, kern, dg.nfix, 1, GROUP)


_GB_CACHE: "OrderedDict[tuple, tuple]" = OrderedDict()
GBUFFER_CACHE_ENTRIES = 4


def device_gbuffer(rt: Runtime, gbuffer: GBuffer, dtype=np.float32) -> DeviceGBuffer:
    """``gbuffer`` on ``rt``'s device in the kernels' planar layout, uploaded once per
    (runtime, G-buffer object, dtype) and reused while the GBuffer lives: a GBuffer is
    frozen and its arrays are read-only (memory changed behind its back, through another
    view of an array it was built from, is not seen). At most GBUFFER_CACHE_ENTRIES
    G-buffers, and at most a quarter of the device's memory, stay cached (least recently
    used dropped first); an entry goes with its GBuffer."""
    real = np.dtype(dtype).type
    key = (id(rt), id(gbuffer), np.dtype(real).str)
    with _CACHE_LOCK:
        entry = _GB_CACHE.get(key)
        if entry is not None and entry[0]() is rt and entry[1]() is gbuffer:
            _GB_CACHE.move_to_end(key)
            return entry[2]
    dg = _upload_gbuffer(rt, gbuffer, real)

    def drop(ref, key=key):
        with _CACHE_LOCK:
            old = _GB_CACHE.get(key)
            if old is not None and ref in (old[0], old[1]):
                del _GB_CACHE[key]

    with _CACHE_LOCK:
        _GB_CACHE[key] = (weakref.ref(rt, drop), weakref.ref(gbuffer, drop), dg)
        _GB_CACHE.move_to_end(key)
        limit = rt.device.global_mem_size // 4
        while len(_GB_CACHE) > 1 and (len(_GB_CACHE) > GBUFFER_CACHE_ENTRIES or sum(
                e[2].buf.size for e in _GB_CACHE.values()) > limit):
            _GB_CACHE.popitem(last=False)
    return dg


_TEX_CACHE: "OrderedDict[tuple, tuple]" = OrderedDict()


def _read_only(arr: np.ndarray) -> bool:
    """True if no one can write ``arr``'s memory through numpy: it and every array it
    views are read-only (bytes-backed arrays count as read-only)."""
    a = arr
    while isinstance(a, np.ndarray):
        if a.flags.writeable:
            return False
        a = a.base
    return a is None or isinstance(a, bytes)


def texture_buffer(rt: Runtime, height):
    """(device buffer, (H, W) float32 texture) for a height array, checked (``check_height``).

    Read-only arrays (nobody can change them in place) are uploaded once per runtime and
    reused while the array lives; writable ones are wrapped per call without a copy
    (CL_MEM_USE_HOST_PTR): hashing them to detect changes costs more than that (measured
    8 ms for crc32 of 8 MB against 3 ms to upload)."""
    import pyopencl as cl

    src = height if isinstance(height, np.ndarray) else None
    if src is not None and _read_only(src):
        key = (id(rt), id(src))
        with _CACHE_LOCK:
            entry = _TEX_CACHE.get(key)
            if entry is not None and entry[0]() is rt and entry[1]() is src:
                _TEX_CACHE.move_to_end(key)
                return entry[2], entry[3]
        tex = check_height(src)
        buf = rt.to_device(tex)

        def drop(ref, key=key):
            with _CACHE_LOCK:
                old = _TEX_CACHE.get(key)
                if old is not None and ref in (old[0], old[1]):
                    del _TEX_CACHE[key]

        with _CACHE_LOCK:
            try:
                _TEX_CACHE[key] = (weakref.ref(rt, drop), weakref.ref(src, drop), buf, tex)
            except TypeError:              # an ndarray subclass without weak references
                return buf, tex
            while len(_TEX_CACHE) > 8:
                _TEX_CACHE.popitem(last=False)
        return buf, tex
    tex = check_height(height)
    if not tex.flags.writeable:        # a read-only view of writable memory: copy it
        return rt.to_device(tex), tex
    mf = cl.mem_flags
    return cl.Buffer(rt.context, mf.READ_ONLY | mf.USE_HOST_PTR, hostbuf=tex), tex


class _Scratch:
    """Device buffers reused across calls (one pool per runtime): a fresh buffer costs page
    faults on first touch (a 48 MB buffer: ~10 ms on this machine). ``take`` hands out a
    free buffer of exactly that size (or a new one), ``give`` returns it once the queue is
    done with it. At most SCRATCH_BYTES stay pooled."""

    def __init__(self):
        self.free: "OrderedDict[int, list]" = OrderedDict()
        self.lock = threading.Lock()

    def take(self, rt: Runtime, nbytes: int):
        nbytes = max(int(nbytes), 1)
        with self.lock:
            lst = self.free.get(nbytes)
            if lst:
                return lst.pop()
        return rt.empty(nbytes)

    def give(self, *bufs):
        with self.lock:
            for buf in bufs:
                self.free.setdefault(buf.size, []).append(buf)
                self.free.move_to_end(buf.size)
            total = sum(b.size for lst in self.free.values() for b in lst)
            while total > SCRATCH_BYTES and self.free:
                size, lst = next(iter(self.free.items()))
                total -= size * len(lst)
                del self.free[size]


SCRATCH_BYTES = 2 << 30
_POOLS: "weakref.WeakKeyDictionary[Runtime, _Scratch]" = weakref.WeakKeyDictionary()


def scratch(rt: Runtime) -> _Scratch:
    with _CACHE_LOCK:
        pool = _POOLS.get(rt)
        if pool is None:
            pool = _POOLS[rt] = _Scratch()
        return pool


_HOST_FREE: dict = {}         # nbytes -> [mmap] of result arrays whose arrays have died
HOST_POOL_BYTES = 1 << 30


def _recycle(mm, nbytes):
    """Keep one dead result's memory per size (enough for ``img = render(...)`` in a loop:
    the previous image dies when the call returns), HOST_POOL_BYTES in all."""
    with _CACHE_LOCK:
        lst = _HOST_FREE.setdefault(nbytes, [])
        total = sum(size * len(v) for size, v in _HOST_FREE.items())
        if not lst and total + nbytes <= HOST_POOL_BYTES:
            lst.append(mm)


def _host_array(nbytes: int) -> np.ndarray:
    """A page-aligned writable uint8 array of ``nbytes`` for a result.

    Fresh memory costs page faults when first written (this machine: 0.25 ms per MB with
    MAP_POPULATE, 0.6 ms per MB when the two OpenCL threads fault pages one at a time;
    its transparent huge pages do not apply): 12 ms of a 2048^2 render, ~0.5 s at 8192^2.
    So: anonymous memory mapped with MAP_POPULATE, and recycled once every array viewing it
    has died (a weakref.finalize on the array; see _recycle for what is kept), so that a
    loop that drops its previous image reuses the pages."""
    nbytes = max(int(nbytes), 1)
    with _CACHE_LOCK:
        lst = _HOST_FREE.get(nbytes)
        mm = lst.pop() if lst else None
    if mm is None:
        try:
            flags = mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | getattr(mmap, "MAP_POPULATE", 0)
            mm = mmap.mmap(-1, nbytes, flags=flags)
        except (AttributeError, OSError, ValueError):
            raw = np.empty(nbytes + 4096, np.uint8)
            off = (-raw.ctypes.data) % 4096
            return raw[off:off + nbytes]
    arr = np.frombuffer(mm, np.uint8, nbytes)
    weakref.finalize(arr, _recycle, mm, nbytes).atexit = False
    return arr


def host_result(rt: Runtime, shape, dtype):
    """(array, device buffer, finish) for a kernel result written straight into a new host
    array: the array is page-aligned and wrapped with CL_MEM_USE_HOST_PTR, which a CPU
    device uses in place (no device-to-host copy: 11 ms of a 2048^2 render). Enqueue the
    kernels on the buffer, then call ``finish()``: it maps the buffer (synchronising host
    memory, copying only if the device kept its own copy) and drains the queue."""
    import pyopencl as cl

    dtype = np.dtype(dtype)
    count = int(np.prod(shape))
    arr = _host_array(count * dtype.itemsize).view(dtype).reshape(shape)
    buf = cl.Buffer(rt.context, cl.mem_flags.WRITE_ONLY | cl.mem_flags.USE_HOST_PTR,
                    hostbuf=arr if count else np.empty(1, dtype))

    def finish():
        if count:
            view, _ = cl.enqueue_map_buffer(rt.queue, buf, cl.map_flags.READ, 0, (count,), dtype)
            try:
                if view.ctypes.data != arr.ctypes.data:
                    arr.reshape(-1)[:] = view
            finally:
                view.base.release(rt.queue)
        rt.queue.finish()
        return arr

    return arr, buf, finish


def _height_planes(rt, dg: DeviceGBuffer, gbuffer, height, scheme, filter, wrap, real):
    """Device buffer (from the scratch pool: give it back) of the planes h, d_u, d_v after
    ``dg.pad`` leading values."""
    import pyopencl as cl

    npix, isz = dg.npix, np.dtype(real).itemsize
    if scheme == "analytic":
        if not hasattr(height, "evaluate"):
            raise InputError("scheme: 'analytic' needs an analytic height (NoiseHeight or "
                             "UVHeight), got an array; pick a difference scheme for arrays")
        planes = [np.ascontiguousarray(a, real) for a in height.evaluate(gbuffer, runtime=rt)]
        if not all(np.all(np.isfinite(a)) for a in planes):
            raise InputError("height: the analytic source gave NaN or infinite values")
        out = scratch(rt).take(rt, (dg.pad + 3 * npix) * isz)
        for k, a in enumerate(planes):
            cl.enqueue_copy(rt.queue, out, np.ascontiguousarray(np.broadcast_to(a, gbuffer.shape)),
                            dst_offset=(dg.pad + k * npix) * isz)
        rt.queue.finish()
        return out
    if hasattr(height, "evaluate"):
        raise InputError(f"scheme: an analytic height takes scheme 'analytic', got {scheme!r}")
    tex_b, tex = texture_buffer(rt, height)
    out = scratch(rt).take(rt, (dg.pad + 3 * npix) * isz)
    kern = rt.kernel(_FILE, "bump_derivs", _options(scheme, filter, wrap, real))
    kern.set_args(tex_b, np.int32(tex.shape[1]), np.int32(tex.shape[0]), dg.buf,
                  np.int32(dg.pad), np.int32(npix), out)
    launch(rt, kern, npix, 1, 4 * GROUP)
    rt.queue.finish()                 # tex_b and tex are held until here
    return out


def perturb_normals(gbuffer: GBuffer, height, *, strength: float = DEFAULT_STRENGTH,
                    scheme: str = "central", filter: str = "bilinear", wrap: str = "repeat",
                    face_viewer: bool = False, dtype=np.float32,
                    runtime: Runtime | str | None = None) -> np.ndarray:
    """Bump-mapped unit normals n' per pixel of ``gbuffer``: (H, W, 3) ``dtype``, 0 on a miss.

    height : (H', W') array (sampled at the G-buffer's uv with ``filter`` and ``wrap``), or
        an analytic source (``NoiseHeight``, ``UVHeight``) for ``scheme="analytic"``.
    strength : float
        World units of displacement per unit of height (s in n' = n + s(...)).
    face_viewer : bool
        Normals with n' . view_dir < 0 (possible at grazing angles and silhouettes) are
        bent back to n' + (0.01 - n' . v) v, normalised. Off: they are returned as they are.
    dtype : float32 or float64 (the float64 kernel needs cl_khr_fp64).

    The G-buffer is uploaded once per GBuffer object and runtime (``device_gbuffer``), a
    read-only height array once per array (``texture_buffer``).
    """
    if not isinstance(gbuffer, GBuffer):
        raise InputError(f"gbuffer: expected a GBuffer, got {type(gbuffer).__name__}")
    _choice("scheme", scheme, SCHEMES)
    _choice("filter", filter, FILTERS)
    _choice("wrap", wrap, WRAPS)
    strength = _number("strength", strength)
    real = _real(dtype)
    rt = resolve(runtime)
    if real is np.float64:
        rt.require_fp64("dtype=float64")
    H, W = gbuffer.shape
    dg = device_gbuffer(rt, gbuffer, real)
    arr, out, finish = host_result(rt, (3, H, W), real)
    perturb_on_device(rt, gbuffer, dg, height, strength=strength, scheme=scheme,
                      filter=filter, wrap=wrap, face_viewer=face_viewer, real=real, out=out)
    return np.moveaxis(finish(), 0, -1)


def perturb_on_device(rt: Runtime, gbuffer: GBuffer, dg, height, *, strength, scheme, filter,
                      wrap, face_viewer, real=np.float32, out=None):
    """``perturb_normals`` on device buffers: ``dg`` the ``device_gbuffer`` of ``gbuffer``;
    writes the (3, H, W) normals into ``out`` (a new buffer if None) and returns it, the
    queue drained. Arguments are trusted (validated by the callers)."""
    H, W = gbuffer.shape
    hd = _height_planes(rt, dg, gbuffer, height, scheme, filter, wrap, real)
    if out is None:
        out = rt.empty(3 * H * W * np.dtype(real).itemsize)
    try:
        args = (dg.buf, hd, np.int32(dg.pad), np.int32(W), np.int32(H), real(strength),
                np.int32(bool(face_viewer)))
        opts = _options(real=real) + (f"-DCLTEX_FACE_VIEWER={int(bool(face_viewer))}",)
        kern = rt.kernel(_FILE, "bump_normals", opts)
        kern.set_args(*args, out)
        launch(rt, kern, W, H, GROUP)
        run_fix(rt, rt.kernel(_FILE, "bump_normals_fix", opts), dg, *args, out)
        rt.queue.finish()
    finally:
        scratch(rt).give(hd)
    return out


# Normal-map baking -----------------------------------------------------------------------
def _signs(green, invert_x, invert_y):
    _choice("green", green, GREENS)
    sy = -1.0 if green == "directx" else 1.0
    return (-1.0 if invert_x else 1.0), (-sy if invert_y else sy)


def normal_map_reference(height, *, scheme: str = "central", strength: float = DEFAULT_STRENGTH,
                         wrap: str = "repeat", green: str = "opengl", invert_x: bool = False,
                         invert_y: bool = False, dtype=np.float64) -> np.ndarray:
    """Vectorised NumPy normal map, the same formula as the kernel (see ``normal_map``)."""
    _choice("scheme", scheme, SCHEMES[:-1])
    _choice("wrap", wrap, WRAPS)
    sx, sy = _signs(green, invert_x, invert_y)
    d = np.asarray(height, dtype)
    H, W = d.shape
    r = np.arange(H)
    c = np.arange(W)
    rn, rs = wrap_index(r - 1, H, wrap), wrap_index(r + 1, H, wrap)     # north = up = row - 1
    cw, ce = wrap_index(c - 1, W, wrap), wrap_index(c + 1, W, wrap)
    if scheme == "backward":
        dx, dy = d - d[:, cw], d - d[rs]
    elif scheme == "forward":
        dx, dy = d[:, ce] - d, d[rn] - d
    else:
        ex, ey = d[:, ce] - d[:, cw], d[rn] - d[rs]
        if scheme == "central":
            dx, dy = 0.5 * ex, 0.5 * ey
        else:
            we, wc, _ = (np.asarray(w, dtype) / 2 for w in _WEIGHTS[scheme])
            dx = wc * ex + we * (ex[rn] + ex[rs])
            dy = wc * ey + we * (ey[:, ce] + ey[:, cw])
    x = dtype(-sx * strength * W) * dx
    y = dtype(-sy * strength * H) * dy
    k = 1 / np.sqrt(x * x + y * y + 1)
    return np.stack([0.5 + 0.5 * x * k, 0.5 + 0.5 * y * k, 0.5 + 0.5 * k], -1)


def normal_map(height, *, scheme: str = "central", strength: float = DEFAULT_STRENGTH,
               wrap: str = "repeat", green: str = "opengl", invert_x: bool = False,
               invert_y: bool = False, pixels_per_item: int = 1,
               runtime: Runtime | str | None = None) -> np.ndarray:
    """Tangent-space normal map of an (H, W) height image: (H, W, 3) float32 RGB in [0, 1].

    n = normalize(-s W dx, -s H dy, 1), RGB = (n + 1) / 2, with dx, dy the ``scheme``'s
    texel differences towards +X (right, +u) and +Y (up, +v, towards row 0) and s the
    ``strength`` in world units per unit of height over a texture one unit across (GIMP's
    per-texel "scale" k is strength = k / W). ``green="directx"`` flips +Y (DirectX,
    Unreal); ``invert_x`` / ``invert_y`` flip a channel on top. A flat height gives
    (0.5, 0.5, 1). The result is an (H, W, 3) view of planar (3, H, W) storage (the
    kernel writes planes: faster); ``np.ascontiguousarray`` it if interleaved is needed.
    """
    _choice("scheme", scheme, SCHEMES[:-1])
    _choice("wrap", wrap, WRAPS)
    strength = _number("strength", strength)
    sx, sy = _signs(green, invert_x, invert_y)
    check_height(height)
    if pixels_per_item not in (1, 2, 4, 8, 16, 32):
        raise InputError(f"pixels_per_item: expected 1, 2, 4, 8, 16 or 32, got {pixels_per_item!r}")
    rt = resolve(runtime)
    src, tex = texture_buffer(rt, height)     # no host-side copies in or out
    H, W = tex.shape
    arr, out, finish = host_result(rt, (3, H, W), np.float32)
    run_normal_map(rt, src, out, W, H, scheme, wrap, sx * strength * W, sy * strength * H,
                   pixels_per_item)
    return np.moveaxis(finish(), 0, -1)


def run_normal_map(rt, src, out, W, H, scheme, wrap, su, sv, pix=16):
    """Enqueue the normal-map kernel on device buffers (used by ``normal_map`` and the bench)."""
    main = W // pix
    if main:
        kern = rt.kernel(_FILE, "normal_map", _options(scheme, wrap=wrap, pix=pix))
        kern.set_args(src, np.int32(W), np.int32(H), np.float32(su), np.float32(sv), np.int32(0), out)
        launch(rt, kern, main, H)
    if W > main * pix:
        tail = rt.kernel(_FILE, "normal_map", _options(scheme, wrap=wrap, pix=1))
        tail.set_args(src, np.int32(W), np.int32(H), np.float32(su), np.float32(sv),
                      np.int32(main * pix), out)
        launch(rt, tail, W - main * pix, H, group=W - main * pix)


def normal_map_file(in_path, out_path, *, bits: int = 8, **options) -> Path:
    """Bake ``in_path`` (grayscale PNG/TIFF/NPY, see ``load_height``) into a normal map
    written to ``out_path`` (PNG 8 or 16 bits, or .npy/.tif floats); ``options`` go to
    ``normal_map``. Returns the written path."""
    if bits not in (8, 16):
        raise InputError(f"bits: expected 8 or 16, got {bits!r}")
    rgb = normal_map(load_height(in_path), **options)
    if Path(out_path).suffix.lower() in (".tif", ".tiff"):
        raise InputError(f"{out_path}: a normal map has 3 channels; write .png or .npy")
    return write_image(out_path, rgb, bits=bits)
