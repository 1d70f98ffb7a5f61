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
    """The G-buffer as the kernels read it: (16, H, W) planes position xyz, normal xyz,
    p_u xyz, p_v xyz, view_dir xyz, mask."""
    H, W = gbuffer.shape
    out = np.empty((16, H, W), dtype)
    k = 0
    for name in _PLANES:
        arr = getattr(gbuffer, name)
        if arr.ndim == 2:
            out[k] = arr
            k += 1
        else:
            for c in range(arr.shape[-1]):
                out[k] = arr[..., c]
                k += 1
    return out


def _height_planes(rt, gbuffer, height, scheme, filter, wrap, real):
    """Device buffer of (3, H, W) planes h, d_u, d_v."""
    H, W = gbuffer.shape
    npix = H * W
    if scheme == "analytic":
        if not hasattr(height, "evaluate"):
            raise InputError("scheme: 'analytic' needs an analytic height (NoiseHeight or "
                             "UVHeight), got an array; pick a difference scheme for arrays")
        planes = np.stack([np.asarray(a, real) for a in height.evaluate(gbuffer, runtime=rt)])
        if not np.all(np.isfinite(planes)):
            raise InputError("height: the analytic source gave NaN or infinite values")
        return rt.to_device(planes)
    if hasattr(height, "evaluate"):
        raise InputError(f"scheme: an analytic height takes scheme 'analytic', got {scheme!r}")
    tex = check_height(height)
    uv = np.stack([gbuffer.uv[..., 0].ravel(), gbuffer.uv[..., 1].ravel()]).astype(real)
    out = rt.empty(3 * npix * np.dtype(real).itemsize)
    kern = rt.kernel(_FILE, "bump_derivs", _options(scheme, filter, wrap, real))
    tex_b, uv_b = rt.to_device(tex), rt.to_device(uv)   # held: set_args keeps no reference
    kern.set_args(tex_b, np.int32(tex.shape[1]), np.int32(tex.shape[0]), uv_b, np.int32(npix), out)
    launch(rt, kern, npix)
    rt.queue.finish()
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
    g = rt.to_device(pack_gbuffer(gbuffer, real))
    out = perturb_on_device(rt, gbuffer, g, height, strength=strength, scheme=scheme,
                            filter=filter, wrap=wrap, face_viewer=face_viewer, real=real)
    H, W = gbuffer.shape
    return np.moveaxis(rt.from_device(out, (3, H, W), real), 0, -1)


def perturb_on_device(rt: Runtime, gbuffer: GBuffer, g, height, *, strength, scheme, filter,
                      wrap, face_viewer, real=np.float32):
    """``perturb_normals`` on device buffers: ``g`` the packed G-buffer (``pack_gbuffer``)
    already on the device; returns the device buffer of (3, H, W) normals. Arguments are
    trusted (validated by the callers)."""
    H, W = gbuffer.shape
    hd = _height_planes(rt, gbuffer, height, scheme, filter, wrap, real)
    out = rt.empty(3 * H * W * np.dtype(real).itemsize)
    kern = rt.kernel(_FILE, "bump_normals", _options(real=real))
    kern.set_args(g, hd, np.int32(W), np.int32(H), real(strength), np.int32(bool(face_viewer)), out)
    launch(rt, kern, W, H)
    rt.queue.finish()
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
    tex = check_height(height)
    if pixels_per_item not in (1, 2, 4, 8, 16, 32):
        raise InputError(f"pixels_per_item: expected 1, 2, 4, 8, 16 or 32, got {pixels_per_item!r}")
    rt = resolve(runtime)
    H, W = tex.shape
    out = rt.empty(3 * H * W * 4)
    src = rt.to_device(tex)
    run_normal_map(rt, src, out, W, H, scheme, wrap, sx * strength * W, sy * strength * H,
                   pixels_per_item)
    return np.moveaxis(rt.from_device(out, (3, H, W), np.float32), 0, -1)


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
