"""Image-based lighting, the diffuse half: the irradiance of an environment,
E(n) = integral of L(w) max(n . w, 0) dw, as spherical harmonics (Ramamoorthi and Hanrahan
2001: nine coefficients, A_0 = pi, A_1 = 2 pi / 3, A_2 = pi / 4) or as a small cube of the
exact convolution, and a probe's sun extracted as a directional light.

* ``sh_project(env, order, frame)``: the SH coefficients L_lm of L as a function of the
  WORLD direction (``frame`` maps world to the environment, e.g. render.ENV_FROM_WORLD).
* ``sh_irradiance(coefs, normals)``: E(n) = sum_l A_l sum_m L_lm Y_lm(n), any order.
* ``irradiance_reference(env, normals, frame)``: the exact sum over every texel (float64).
* ``irradiance_cube(env, size, frame)``: the exact convolution at a cube's texel centres.
* ``sh9_constants(coefs, scale)``: 27 float32 for kernels/ibl.h ``cltex_sh9_irradiance``;
  ``sh9_evaluate`` runs it (kernels/ibl.cl). ``irradiance_sh9(env, frame)``: the order-2
  coefficients, computed once per environment (cached on ``env.data``'s identity).
* ``extract_sun(env, frame)``: (Sun, remainder environment), or (None, env).

Conventions and the float64 pieces (texel solid angles, the SH basis, A_l): cltex/ibl_reference.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import checks, device, stats
from . import envmap_reference as ref
from .envmap_maps import EnvMap, require_env
from .ibl_reference import (CHUNK, MAX_ORDER, check_coefs, check_frame, check_normals, check_order,
                            convolve_nodes, cosine_lobe, disc_to_cube, binned_nodes,
                            irradiance_reference, luminance, project_nodes, sh_basis,
                            texel_nodes)
from .runtime import Runtime, resolve

__all__ = ["MAX_ORDER", "SH9_LAYOUT", "Sun", "sh_project", "sh_irradiance", "irradiance_reference",
           "irradiance_cube", "sh9_constants", "sh9_evaluate", "irradiance_sh9", "extract_sun",
           "cosine_lobe", "sh_basis"]

KERNEL_FILE = "ibl.cl"
CUBE_BINS = 64               # irradiance_cube gathers the source into a 64^2 cube's texels
SH9_LAYOUT = ("1", "x", "y", "z", "xy", "yz", "xz", "x^2 - y^2", "z^2")
SH9_KIND = "ibl sh9"         # identity-cache kind of irradiance_sh9
_SH9 = device.IdentityCache(16, 1 << 20)   # host-side: a few hundred bytes an entry


def sh_project(env: EnvMap, order: int = 2, frame=None) -> np.ndarray:
    """((order + 1)^2, C) float64 real SH coefficients L_lm = sum over texels of
    L(d) Y_lm(frame.T d) dOmega: the radiance as a function of the world direction w
    (L(frame @ w)). Every texel is weighted by its exact solid angle (cube faces:
    ``cube_texel_solid_angle``; lat-long: the row's band); sphere and angular maps are
    converted to a cube first (``ibl_reference.disc_to_cube``). NumPy, chunked."""
    order = check_order(order)
    env = disc_to_cube(require_env(env))
    dirs, omega, values = texel_nodes(env)
    return project_nodes(dirs, omega, values, order, check_frame(frame))


def sh_irradiance(coefs, normals) -> np.ndarray:
    """(N, C) float64 E(n) = sum_l A_l sum_m L_lm Y_lm(n) for coefs ((L + 1)^2, C) (any
    order L <= MAX_ORDER) and world ``normals`` (N, 3) (normalised here). Not clamped."""
    c, order = check_coefs(coefs)
    n = check_normals(normals)
    a = np.array([cosine_lobe(l) for l in range(order + 1) for _ in range(2 * l + 1)])
    ca = c * a[:, None]
    out = np.empty((len(n), c.shape[1]))
    for s in range(0, len(n), CHUNK):
        out[s:s + CHUNK] = sh_basis(order, n[s:s + CHUNK]).T @ ca
    return out


def irradiance_cube(env: EnvMap, size: int, frame=None) -> EnvMap:
    """A (C, 6, size, size) cube whose texel at unit direction t holds the exact E(t),
    t a WORLD normal (look it up with world normals; identity frame: the env's own frame).

    The source's texels are first gathered into the texels of a CUBE_BINS^2 cube
    (``ibl_reference.binned_nodes``: each bin's integral of L dOmega exactly, at its
    luminance-weighted centroid), then E(t) = sum over bins of max(frame t . d, 0) L dOmega.
    Between texel centres, ``envmap.sample``'s seamless bilinear filter interpolates."""
    size = checks.integer("size", size, 1, 512)
    env = disc_to_cube(require_env(env))
    f = check_frame(frame)
    dirs, ov = binned_nodes(env, CUBE_BINS)
    t = ref.cube_texel_direction(*np.unravel_index(np.arange(6 * size * size), (6, size, size)), size)
    e = convolve_nodes(dirs, ov, t @ f.T)
    data = device.aligned_empty((env.channels, 6, size, size), np.float32)
    data[...] = np.moveaxis(e.reshape(6, size, size, env.channels), -1, 0)
    return EnvMap.unchecked("cube", data)


# SH9 on the device ------------------------------------------------------------------------
def sh9_constants(coefs, scale: float = 1.0) -> np.ndarray:
    """(27,) float32 of kernels/ibl.h: scale * E(n) = sum_k c[3k + ch] q_k(n) for channel
    ch in (r, g, b), with q = SH9_LAYOUT = (1, x, y, z, xy, yz, xz, x^2 - y^2, z^2) of the
    unit world normal (Ramamoorthi-Hanrahan eq. 13 with exact constants). ``coefs``: (9, C)
    (``sh_project(order=2)``); C = 1 is grey (replicated to r, g, b), C >= 3 uses the first
    three channels."""
    c, order = check_coefs(coefs)
    if order != 2:
        raise checks.fail("coefs", "9 coefficients (order 2)", f"shape {c.shape}")
    if c.shape[1] == 2:
        raise checks.fail("coefs", "1 (grey) or at least 3 channels", "2 channels")
    scale = checks.number("scale", scale)
    c = np.repeat(c, 3, axis=1) if c.shape[1] == 1 else c[:, :3]
    pi = math.pi
    k00, k1 = math.sqrt(1 / (4 * pi)), math.sqrt(3 / (4 * pi))
    k2m, k20, k22 = math.sqrt(15 / (4 * pi)), math.sqrt(5 / (16 * pi)), math.sqrt(15 / (16 * pi))
    a0, a1, a2 = pi, 2 * pi / 3, pi / 4
    L = lambda l, m: c[l * l + l + m]          # noqa: E731
    rows = [a0 * k00 * L(0, 0) - a2 * k20 * L(2, 0),       # 1  (Y20 = k20 (3 z^2 - 1))
            a1 * k1 * L(1, 1), a1 * k1 * L(1, -1), a1 * k1 * L(1, 0),   # x, y, z
            a2 * k2m * L(2, -2), a2 * k2m * L(2, -1), a2 * k2m * L(2, 1),  # xy, yz, xz
            a2 * k22 * L(2, 2), 3 * a2 * k20 * L(2, 0)]    # x^2 - y^2, z^2
    return (np.stack(rows) * scale).astype(np.float32).reshape(27)


def sh9_evaluate(coefs, normals, scale: float = 1.0, runtime: Runtime | str | None = None) -> np.ndarray:
    """(N, 3) float32 max(scale * E(n), 0) from the device function ``cltex_sh9_irradiance``
    (kernel ``ibl_sh9`` of kernels/ibl.cl; planar normals in, planar RGB out). ``normals``
    (N, 3) are normalised on the host (the device function takes unit normals)."""
    const = sh9_constants(coefs, scale)
    n = check_normals(normals)
    count = len(n)
    if count == 0:
        return np.zeros((0, 3), np.float32)
    rt = resolve(runtime)
    device.check_memory(rt, "normals", f"{count} normals", count * 24)
    planar = device.aligned_empty((3, count), np.float32)
    planar[...] = n.T
    kern = rt.kernel(KERNEL_FILE, "ibl_sh9")
    out, buf, finish = device.host_result(rt, (3, count), np.float32)
    args = (rt.to_device(const), device.host_buffer(rt, planar), np.int32(count), buf)
    device.enqueue(rt, kern, args, count, 64)
    return finish().T


def irradiance_sh9(env: EnvMap, frame=None) -> np.ndarray:
    """(9, C) read-only ``sh_project(env, 2, frame)``, computed once while ``env.data``
    lives (the same array object on later calls with the same frame). Do not write into
    ``env.data`` afterwards (EnvMap's rule)."""
    require_env(env)
    f = check_frame(frame)
    kind = f"{SH9_KIND} {f.tobytes().hex()}"
    value = _SH9.get(env.data, kind)
    if value is None:
        value = sh_project(env, 2, f)
        value.setflags(write=False)
        _SH9.put(env.data, kind, value, value.nbytes)
    return value


# The sun -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Sun:
    """A probe's sun as a directional light.

    direction : unit world 3-tuple towards the sun (the region's excess-luminance centroid)
    color : linear RGB (C values) integral of (L - fill) dOmega over the region: the
        irradiance it gives a surface facing it, a directional light's colour as it is
    solid_angle : sr, of a uniform disc at the region's peak radiance carrying its energy
        (integral of excess luminance / peak excess luminance)
    angular_diameter : degrees, of the disc with that solid angle: 2 acos(1 - omega / 2 pi)
    peak_ratio : the peak texel's luminance over the environment's median luminance
    """

    direction: tuple
    color: tuple
    solid_angle: float
    angular_diameter: float
    peak_ratio: float


def _neighbours(env: EnvMap, idx: np.ndarray) -> np.ndarray:
    """(4, K) flat indices of the 4-neighbours of flat texels ``idx`` (cube: across face
    edges, ARB_seamless addressing; lat-long: wrapping in u, over the poles)."""
    if env.projection == "cube":
        n = env.size
        face, rem = np.divmod(idx, n * n)
        row, col = np.divmod(rem, n)
        out = []
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            f2, i2, j2, _ = ref.seamless_texel(face, col + di, row + dj, n)
            out.append((f2 * n + j2) * n + i2)
        return np.stack(out)
    h, w = env.data.shape[1:]
    row, col = np.divmod(idx, w)
    flip = (col + w // 2) % w
    up = np.where(row > 0, (row - 1) * w + col, flip)
    down = np.where(row < h - 1, (row + 1) * w + col, (h - 1) * w + flip)
    return np.stack([row * w + (col + 1) % w, row * w + (col - 1) % w, up, down])


def _grow(env: EnvMap, seed: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """Bool mask of the texels in ``allowed`` connected to ``seed`` (4-neighbours)."""
    mask = np.zeros(allowed.shape, bool)
    mask[seed] = True
    front = np.asarray(seed)
    while len(front):
        nb = stats.distinct(_neighbours(env, front), allowed.size)
        nb = nb[allowed[nb] & ~mask[nb]]
        mask[nb] = True
        front = nb
    return mask


def _dilate(env: EnvMap, mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    out[_neighbours(env, np.flatnonzero(mask)).reshape(-1)] = True
    return out


def _descend(env: EnvMap, core: np.ndarray, y: np.ndarray, floor: float, steps: int) -> np.ndarray:
    """``core`` grown by up to ``steps`` texels into neighbours that are no brighter than
    the texel they are reached from and at least ``floor``: a sun's falling rim."""
    mask = core.copy()
    front = np.flatnonzero(core)
    for _ in range(steps):
        nb = _neighbours(env, front)                          # (4, K)
        ok = (y[nb] <= y[front][None]) & (y[nb] >= floor) & ~mask[nb]
        front = stats.distinct(nb[ok], y.size)
        if not len(front):
            break
        mask[front] = True
    return mask


def extract_sun(env: EnvMap, frame=None, *, fraction: float = 0.02, contrast: float = 4.0,
                rim: int = 2, min_peak_ratio: float = 50.0, max_solid_angle: float = 0.05):
    """(Sun, remainder EnvMap), or (None, env) when the probe has no distinct sun.

    Rule, on the texels' Rec. 709 luminance Y (sphere and angular maps: on
    ``disc_to_cube(env)``, and the remainder is that cube):

    * distinct sun: the peak texel's Y >= ``min_peak_ratio`` x the median Y (a sunless
      sky's brightest texel is 2-5x its median; a sun in a real probe is 10^3-10^5x);
    * region: the core, the texels 4-connected to the peak (across cube face edges,
      lat-long seam and poles) with Y >= max(``fraction`` x peak, ``contrast`` x median),
      what is far above the sky; then its rim, up to ``rim`` texels more outwards while Y
      falls and stays >= ``contrast`` x median (a soft edge below 2% of a very bright peak
      would otherwise stay in the remainder and ring there);
    * the region must be small (solid angle <= ``max_solid_angle`` sr, a disc of 14.5
      degrees), else it is a bright part of the sky, not a sun: (None, env);
    * fill: the solid-angle-weighted mean of the ring 2 to 3 texels outside the region
      (past any sub-threshold edge); the remainder has the region's texels set to it;
    * colour = sum over the region of (L - fill) dOmega (clipped at 0), so
      IBL(remainder) + colour max(n . direction, 0) ~ IBL(env); direction = the unit
      (Y - Y_fill)-weighted centroid of the region, through ``frame`` to the world.
    """
    env0 = require_env(env)
    f = check_frame(frame)
    fraction = checks.number("fraction", fraction, 0, 1, lo_open=True)
    contrast = checks.number("contrast", contrast, 0)
    rim = checks.integer("rim", rim, 0, 64)
    min_peak_ratio = checks.number("min_peak_ratio", min_peak_ratio, 1)
    max_solid_angle = checks.number("max_solid_angle", max_solid_angle, 0, 4 * math.pi, lo_open=True)
    env = disc_to_cube(env0)
    dirs, omega, values = texel_nodes(env)
    y = luminance(values)
    peak = int(np.argmax(y))
    median = stats.median(y)
    ratio = float(y[peak] / median) if median > 0 else math.inf
    if not y[peak] > 0 or ratio < min_peak_ratio:
        return None, env0
    thresh = max(fraction * y[peak], contrast * median)
    region = _descend(env, _grow(env, np.array([peak]), y >= thresh), y, contrast * median, rim)
    if omega[region].sum() > max_solid_angle:
        return None, env0
    inner = _dilate(env, _dilate(env, region))
    ring = _dilate(env, inner) & ~inner
    if not ring.any():                                   # a map too small to have a sky
        return None, env0
    wring = omega[ring]
    fill = (values[ring].astype(np.float64) * wring[:, None]).sum(0) / wring.sum()
    excess = values[region].astype(np.float64) - fill
    w = omega[region]
    color = np.maximum((excess * w[:, None]).sum(0), 0.0)
    ey = np.maximum(y[region] - luminance(fill[None])[0], 0) * w
    d = (dirs[region] * ey[:, None]).sum(0)
    d = f.T @ (d / np.linalg.norm(d))
    peak_excess = y[peak] - luminance(fill[None])[0]
    solid = float(ey.sum() / peak_excess)
    diameter = math.degrees(2 * math.acos(max(-1.0, 1 - solid / (2 * math.pi))))
    data = device.aligned_empty(env.data.shape, np.float32)
    data[...] = env.data
    flat = data.reshape(env.channels, -1)
    flat[:, np.flatnonzero(region)] = fill.astype(np.float32)[:, None]
    rest = EnvMap.unchecked(env.projection, data, env.latlong_axes)
    sun = Sun(tuple(float(v) for v in d), tuple(float(v) for v in color), solid, diameter, ratio)
    return sun, rest
