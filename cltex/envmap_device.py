"""Environment maps on the OpenCL device (kernels/envmap.cl): lookups by direction
(``sample``), the device copies of the maps they read, and the build options and leading
arguments every envmap kernel shares (also for cltex/reflect.py and cltex/envmap_mip.py).

Device copies. A map's texels go to the device once and stay there while its ``data``
array lives (``device.cached``, keyed by the array's identity; ``release`` drops them at
once): a cube padded with its seamless ring (``envmap_pack.device_cube``, in float32 or
half-float ``storage``), a 2D map as it is.

Split by concern: directions (checks, planar layout, upload) in cltex/envmap_directions.py;
packing, padding and 8-bit encoding in cltex/envmap_pack.py; conversions in
cltex/envmap_convert.py; mip pyramids and trilinear lookups in cltex/envmap_mip.py;
size-only tables in cltex/envmap_tables.py.

Launch geometry (``device.enqueue``, kept for bit-identical results): lookups in
work-groups of 128 directions.
"""

from __future__ import annotations

import numpy as np

from . import checks, device
from . import envmap_reference as ref
from .envmap_directions import SAMPLE_GROUP, direction_rows, directions_on_device
from .envmap_maps import FILTERS, PROJECTIONS, STORAGES, EnvMap, require_env
from .envmap_pack import CUBE_KIND, DATA_KIND, device_cube
from .errors import InputError
from .runtime import Runtime, entry_options, resolve

KERNEL_FILE = "envmap.cl"

# Kinds of the identity-cache entries (``device.cached``) made from an EnvMap's data; the
# padded cube's and a 2D map's (CUBE_KIND, DATA_KIND) are envmap_pack's
LEVELS_KIND = "envmap levels"        # mip levels 1.. of a cube (host EnvMaps, envmap_mip)
PYRAMID_KIND = "envmap pyramid"      # padded levels on the device, keyed on the last level


# Options and arguments shared by every envmap kernel -------------------------------------
def check_storage(src: EnvMap, storage: str) -> None:
    """InputError unless ``storage`` is one of STORAGES and fits ``src`` (half storage is
    for cube maps only)."""
    checks.choice("storage", storage, STORAGES)
    if storage != "float32" and src.projection != "cube":
        raise InputError(f"storage: {storage!r} is for cube maps; a {src.projection} map "
                         "is stored as float32")


def kernel_options(src: EnvMap, filter: str, real, dst: str | None = None, k: int = 1,
                   storage: str = "float32") -> tuple[str, ...]:
    """The build options of kernels/envmap.h for lookups in ``src``: its projection,
    ``filter``, channel count and ``storage``; ``real`` np.float64 builds the fp64
    variant; ``dst`` and ``k`` the destination projection and supersampling of a
    conversion. Checks ``filter`` and ``storage``."""
    checks.choice("filter", filter, FILTERS)
    check_storage(src, storage)
    opts = [f"-DCLTEX_SRC={PROJECTIONS.index(src.projection)}",
            f"-DCLTEX_FILTER={FILTERS.index(filter)}", f"-DCLTEX_CHANNELS={src.channels}"]
    if storage != "float32":
        opts.append(f"-DCLTEX_STORAGE={STORAGES.index(storage)}")
    if dst is not None:
        opts += [f"-DCLTEX_DST={PROJECTIONS.index(dst)}", f"-DCLTEX_SUPER={k}"]
    if real is np.float64:
        opts.append("-DCLTEX_FP64")
    return tuple(opts)


def source_args(rt: Runtime, env: EnvMap, real, storage: str = "float32") -> list:
    """The leading kernel arguments of a lookup in ``env`` (kernels/envmap.h): its device
    copy (``upload``), the last two sizes of ``env.data`` (int32) and the 9 entries of its
    lat-long map_from_world matrix (``real``), row by row."""
    buf = upload(rt, env, storage)
    m = ref.LATLONG_AXES[env.latlong_axes]
    return [buf, np.int32(env.data.shape[-1]), np.int32(env.data.shape[-2]),
            *[real(v) for v in m.reshape(-1)]]


# Device copies ---------------------------------------------------------------------------
def upload(rt: Runtime, env: EnvMap, storage: str = "float32"):
    """The device copy of ``env.data`` on ``rt``, cached while the array lives: a cube
    padded (and packed) on the device by ``device_cube``, a 2D map as it is."""
    if env.projection == "cube":
        return device.cached(rt, env.data, CUBE_KIND + storage,
                             lambda: device_cube(rt, env.data, storage))
    return device.cached(rt, env.data, DATA_KIND, lambda: rt.to_device(env.data))


def release(env: EnvMap) -> None:
    """Drop the device copies made for ``env`` (padded cubes in either storage, the
    unpadded planar copy, its mip levels and pyramid) on every runtime now, rather than when the cache lets them go
    (``device.cached``: when ``env.data`` dies or falls out of the recently used): for
    loops over many environments that want their device memory back at once."""
    if not isinstance(env, EnvMap):
        return
    for rt in Runtime.instances():
        levels = device.cache(rt).get(env.data, LEVELS_KIND)
        for lev in levels or ():
            device.release(lev.data)       # the pyramid is keyed on its last level
    device.release(env.data)


# Lookups -----------------------------------------------------------------------------------
def sample(env: EnvMap, directions, filter: str = "seamless", *, dtype=np.float32,
           storage: str = "float32", runtime: Runtime | str | None = None) -> np.ndarray:
    """Look ``env`` up along ``directions``.

    Parameters
    ----------
    env : EnvMap
    directions : (..., 3) float, finite and non-zero (need not be unit length)
    filter : "nearest", "bilinear" or "seamless" (2D maps: "seamless" is bilinear)
    dtype : float32, or float64 (the device's fp64 variant, for accuracy checks)
    storage : a cube's texels on the device, "float32" or "half" (IEEE half floats: 2/3 of
        the memory for RGB and, with the seamless filter, half the gathers; relative error
        up to 4.9e-4, magnitudes under 6.1e-5 stored as 0; see ``device_cube``)

    Returns
    -------
    (..., C) array of ``dtype``: linear radiance.
    """
    require_env(env)
    real = checks.real_dtype(dtype)
    shape = np.shape(directions)[:-1]
    rows = direction_rows(directions, real, "directions")
    m = len(rows)
    if m == 0:
        return np.zeros(shape + (env.channels,), real)
    rt = resolve(runtime)
    if real is np.float64:
        rt.require_fp64("dtype=float64")
    pack = (f"-DCLTEX_CHANNELS={env.channels}",     # the padding's program (any options do)
            f"-DCLTEX_STORAGE={STORAGES.index(storage) if storage in STORAGES else 0}")
    dirs, scratch = directions_on_device(rt, rows, real, pack)
    try:
        _, out, finish = device.host_result(rt, (m, env.channels), real)
        enqueue_sample(rt, env, filter, real, storage, dirs, m, out)
        res = finish()
    finally:
        if scratch:
            device.scratch(rt).give(dirs)
    return res.reshape(shape + (env.channels,))


def enqueue_sample(rt: Runtime, env: EnvMap, filter: str, real, storage: str, dirs, m: int,
                   out) -> None:
    """Enqueue ``envmap_sample`` of ``m`` planar (3, M) directions of ``real`` (device
    buffer ``dirs``) into the interleaved (M, C) device buffer ``out``; no wait. The kernel
    ``sample`` runs (and the benchmark times)."""
    kern = rt.kernel(KERNEL_FILE, "envmap_sample",
                     kernel_options(env, filter, real, storage=storage) + entry_options("sample"))
    args = (*source_args(rt, env, real, storage), dirs, np.int32(m), out)
    device.enqueue(rt, kern, args, (m,), SAMPLE_GROUP)



# Procedural maps on the device ---------------------------------------------------------------
SKY_FILE = "envmap_sky.cl"


def sky_cube(size: int, runtime: Runtime | str | None = None) -> EnvMap:
    """``envmap_maps.procedural("sky", size)`` evaluated on the device (kernels/envmap_sky.cl,
    float32): the cube a render's sky environment is, in ~3 ms where the float64 NumPy
    reference takes ~40 (256^2 faces). Within 2e-6 of the reference, relative, off the sun's
    disc edge; on it within 1e-3 of the sun's radiance (tests/test_envmap.py)."""
    from .envmap_maps import (SKY_GROUND, SKY_HORIZON, SKY_ZENITH, SUN_COLOR, SUN_DIRECTION,
                              SUN_INTENSITY, SUN_RADIUS_DEG)

    n = checks.integer("size", size, 1, 1 << 14)
    rt = resolve(runtime)
    s = np.asarray(SUN_DIRECTION, np.float64)
    s /= np.linalg.norm(s)
    edge = SUN_RADIUS_DEG + 0.5
    disc = SUN_INTENSITY * np.asarray(SUN_COLOR)
    arr, buf, finish = device.host_result(rt, (3, 6, n, n), np.float32)
    f = np.float32
    args = (buf, np.int32(n), *map(f, s), *map(f, SKY_ZENITH), *map(f, SKY_HORIZON),
            *map(f, SKY_GROUND), f(np.cos(np.radians(edge))), f(edge), *map(f, disc))
    device.enqueue(rt, rt.kernel(SKY_FILE, "envmap_sky"), args, (n, 6 * n), 16)
    return EnvMap.unchecked("cube", finish())
