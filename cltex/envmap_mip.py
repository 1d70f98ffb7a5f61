"""Mipmapped cube maps: the box pyramid (``mip_pyramid``, solid-angle-weighted 2x2 boxes
per face), prefiltered glossy levels (``glossy_pyramid``, Phong lobes), the level of
detail (``lod``) and trilinear lookups on the device (``sample_lod``, kernels/envmap.cl).

lambda = log2(rho) + bias, rho the footprint in level-0 texels after face selection
(docs/conventions.md section 2; the float64 formulas are ``envmap_reference.cube_lambda``
and ``sample_cube_trilinear``). A cube's box levels and its padded device pyramid are
cached while its ``data`` lives (``envmap_device.release`` drops them with the cube).
"""

from __future__ import annotations

import numpy as np

from . import checks, device
from . import envmap_reference as ref
from .envmap_device import KERNEL_FILE, LEVELS_KIND, PYRAMID_KIND, kernel_options
from .envmap_directions import planar_directions
from .envmap_maps import FILTERS, EnvMap, require_cube
from .envmap_tables import pad_cube
from .errors import InputError
from .runtime import Runtime, entry_options, resolve


def mip_pyramid(env: EnvMap) -> list[EnvMap]:
    """The cube's mip levels, level 0 (``env`` itself) first: 2x2 box filtering per face,
    each texel weighted by its solid angle (``envmap_reference.cube_mipmaps``), down to a
    face size of 1 or the first odd size. Blocks never straddle a face edge; the seams are
    handled when a level is sampled (each level is padded with its seamless ring)."""
    cube = require_cube(env)
    return [cube] + [EnvMap("cube", lev.astype(np.float32)) for lev in ref.cube_mipmaps(cube.data)[1:]]


def _level_count(n: int) -> int:
    """Levels of ``mip_pyramid`` for face size n: halve while the size is even and > 1."""
    count = 1
    while n > 1 and n % 2 == 0:
        n //= 2
        count += 1
    return count


def _check_levels(env: EnvMap, levels) -> list[EnvMap]:
    levels = list(levels)
    for l, lev in enumerate(levels):
        require_cube(lev, f"levels[{l}]")
        if lev.size != env.size >> l or lev.size << l != env.size or lev.channels != env.channels:
            raise checks.fail(f"levels[{l}]", f"a {env.size >> l}^2 face with {env.channels} "
                              "channels", f"{lev.size}^2 x {lev.channels}")
    return levels


def device_pyramid(rt: Runtime, env: EnvMap, levels=None):
    """(levels, (pyramid, offsets)) for trilinear lookups in the cube ``env`` on ``rt``:
    ``levels`` as given (cube EnvMaps, level 0 first, each half the size of the one
    before; checked), else ``mip_pyramid(env)`` (cached while ``env.data`` lives);
    ``pyramid`` the device buffer of every level padded (``pad_cube``) and concatenated,
    ``offsets`` the int32 device buffer of each level's first float in it. The device
    pyramid is cached while the last level's data lives."""
    if levels is None:
        rest = device.cached(rt, env.data, LEVELS_KIND, lambda: tuple(mip_pyramid(env)[1:]))
        levels = [env, *rest]
    else:
        levels = _check_levels(env, levels)

    def make():
        padded = [pad_cube(lev.data).reshape(-1) for lev in levels]
        offs = np.cumsum([0] + [p.size for p in padded[:-1]]).astype(np.int32)
        return rt.to_device(np.concatenate(padded)), rt.to_device(offs)
    return levels, device.cached(rt, levels[-1].data, PYRAMID_KIND, make)


def lod(env: EnvMap, directions, footprint, *, bias: float = 0.0, levels: int | None = None) -> np.ndarray:
    """The level of detail lambda (...,) that ``sample_lod`` uses (float64 formula of
    ``envmap_reference.cube_lambda``): rho = footprint (N / 2) (1 + a^2 + b^2) texels of
    level 0 after face selection, lambda = log2(rho) + bias in [0, levels - 1]."""
    cube = require_cube(env)
    shape = np.shape(directions)[:-1]
    d = ref.float64_directions(directions)
    foot = np.broadcast_to(np.asarray(footprint, np.float64), shape).reshape(-1)
    nlev = _level_count(cube.size) if levels is None else levels
    return ref.cube_lambda(d, foot, cube.size, nlev, bias).reshape(shape)


def _footprints(footprint, shape) -> np.ndarray:
    """Contiguous float32 footprints (M,), broadcast to ``shape``, finite and >= 0."""
    foot = np.asarray(footprint, np.float32)
    if not np.all(np.isfinite(foot)) or np.any(foot < 0):
        raise checks.fail("footprint", "finite angles >= 0 (radians)", "NaN, infinity or < 0")
    try:
        return np.ascontiguousarray(np.broadcast_to(foot, shape).reshape(-1))
    except ValueError:
        raise InputError(f"footprint: shape {foot.shape} does not broadcast to {shape}") from None


def sample_lod(env: EnvMap, directions, footprint, *, filter: str = "seamless",
               bias: float = 0.0, levels: list[EnvMap] | None = None, return_lod: bool = False,
               runtime: Runtime | str | None = None):
    """Trilinear (mipmapped) cube lookups: ``filter`` within mip levels floor(lambda) and
    floor(lambda) + 1, mixed linearly, lambda = log2(rho) + bias from the footprint.

    footprint : angular width (radians) of each lookup's cone of directions, a scalar or
        an array broadcast to directions.shape[:-1] (for pixels: the angle between
        neighbouring pixels' directions; ``reflect.reflect_shade(mip=True)`` takes it from
        the G-buffer neighbours). rho = footprint (N / 2) (1 + a^2 + b^2) level-0 texels
        after face selection (a, b the face coordinates in [-1, 1]), which is the same on
        both sides of a face edge, so the level is continuous across faces.
    levels : a prefiltered pyramid (``mip_pyramid``, ``glossy_pyramid``), else the box one.
    Returns (..., C) float32; with ``return_lod`` also lambda (...,).
    """
    cube = require_cube(env)
    checks.choice("filter", filter, FILTERS)
    shape = np.shape(directions)[:-1]
    planar = planar_directions(directions)
    foot = _footprints(footprint, shape)
    m = planar.shape[1]
    rt = resolve(runtime)
    levs, (buf, offs) = device_pyramid(rt, cube, levels)
    if m == 0:
        out = np.zeros(shape + (cube.channels,), np.float32)
        return (out, np.zeros(shape, np.float32)) if return_lod else out
    kern = rt.kernel(KERNEL_FILE, "envmap_sample_lod",
                     kernel_options(cube, filter, np.float32) + entry_options("sample"))
    res = rt.empty(m * cube.channels * 4)
    lam = rt.empty(m * 4)
    dbuf, fbuf = rt.to_device(planar), rt.to_device(foot)
    args = (buf, offs, np.int32(cube.size), np.int32(len(levs)), np.float32(bias),
            dbuf, fbuf, np.int32(m), res, lam)
    device.enqueue(rt, kern, args, (m,))
    out = rt.from_device(res, (m, cube.channels), np.float32).reshape(shape + (cube.channels,))
    if return_lod:
        return out, rt.from_device(lam, (m,), np.float32).reshape(shape)
    return out


def glossy_pyramid(env: EnvMap, exponents=None, *, max_size: int = 32) -> list[EnvMap]:
    """Prefiltered glossy levels for rough reflections: level l (face size N_l = N >> l)
    is the Phong lobe convolution max(d.w, 0)^e_l of the environment, each source texel
    weighted by its solid angle (``envmap_reference.phong_prefilter``, brute force, float64
    on the host), from the finest box level of at most 4 N_l and 64 texels a side. Default
    e_l = N_l^2 / 4: the lobe width 1/sqrt(e) is about one texel of level l (2 / N_l rad).
    Levels larger than ``max_size`` (lobes no wider than a texel) are the box levels, and
    level 0 is ``env`` itself. Use with ``sample_lod(levels=...)``."""
    cube = require_cube(env)
    box = mip_pyramid(cube)
    if exponents is None:
        exponents = [None] + [max(1.0, b.size ** 2 / 4) for b in box[1:]]
    exponents = list(exponents)
    if len(exponents) != len(box):
        raise checks.fail("exponents", f"{len(box)} values (one per level)", str(len(exponents)))
    out = [cube]
    for l in range(1, len(box)):
        if box[l].size > max_size:
            out.append(box[l])
            continue
        src = next(b for b in box if b.size <= min(4 * box[l].size, 64))
        out.append(EnvMap("cube", ref.phong_prefilter(src.data, float(exponents[l]),
                                                      box[l].size).astype(np.float32)))
    return out
