"""Bump mapping in float64 NumPy: the slow, obvious reference the kernels are tested against.

Written from the formulas, not from the kernels (``cltex.bump`` gives the conventions):

- ``sample``: a height at texture coordinates (u, v), bilinear or Catmull-Rom bicubic, with
  repeat, clamp or mirror wrapping (``wrap_index``); texel (r, c) sits at
  u = (c + 1/2) / W, v = 1 - (r + 1/2) / H.
- ``derivatives_reference``: (d, d_u, d_v) by a difference scheme over samples a texel
  apart (per unit of u and v).
- ``perturb_reference``: Blinn's n' = n + s (d_u (n x p_v) - d_v (n x p_u)) / |n|,
  normalised, with the screen-space surface gradient where the uv frame degenerates.
- ``normal_map_reference``: the tangent-space normal map of ``cltex.bump.normal_map``.
- The displaced-sphere check: ``sphere_test_height`` (an analytic height with exact
  derivatives) and ``displaced_sphere_normal`` (the exact normal of the displaced surface);
  ``angle_deg`` measures the error.
"""

from __future__ import annotations

import numpy as np

from .bump_height import DEFAULT_STRENGTH, FILTERS, SCHEMES, WRAPS, channel_signs
from .checks import choice
from .gbuffer import GBuffer

# Sobel and Scharr: (edge, centre, edge) weights of the smoothing across the difference
_WEIGHTS = {"sobel": (0.25, 0.5, 0.25), "scharr": (0.1875, 0.625, 0.1875)}


def angle_deg(a, b) -> np.ndarray:
    """Angle between vectors (..., 3) in degrees, float64, as atan2(|a x b|, a . b): accurate
    near 0, where arccos of a rounded dot product is not (1e-8 off gives 0.008 degrees)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, -1)))


# Sampling -----------------------------------------------------------------------------------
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
    choice("filter", filter, FILTERS)
    choice("wrap", wrap, WRAPS)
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
    choice("scheme", scheme, SCHEMES[:-1])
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

# Normal maps --------------------------------------------------------------------------------
def normal_map_reference(height, *, scheme: str = "central", strength: float = DEFAULT_STRENGTH,
                         wrap: str = "repeat", green: str = "opengl", invert_x: bool = False,
                         invert_y: bool = False, dtype=np.float64) -> np.ndarray:
    """Vectorised NumPy normal map, the same formula as the kernel (``cltex.bump.normal_map``):
    (H, W, 3) ``dtype`` RGB in [0, 1]."""
    choice("scheme", scheme, SCHEMES[:-1])
    choice("wrap", wrap, WRAPS)
    sx, sy = channel_signs(green, invert_x, invert_y)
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
