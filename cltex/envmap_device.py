"""Environment maps on the OpenCL device (kernels/envmap.cl): lookups by direction
(``sample``) and resampling into another projection (``convert``, ``to_latlong``,
``to_cube``), with the device copies of the maps they read.

Device copies. A map's texels go to the device once and stay there while its ``data``
array lives (``device.cached``, keyed by the array's identity; ``release`` drops them at
once): a cube padded with its seamless ring (``device_cube``, in float32 or half-float
``storage``), a 2D map as it is. Conversions of a cube with one seamless subsample per
texel keep a footprint table per destination grid from their second conversion onto it
(``enqueue_remap``), bounded by the identity cache's eviction rule like the maps; a large
float32 array given to ``envmap.from_faces`` gets its padded cube in the same pass
(``faces_on_device``). Size-only tables: cltex/envmap_tables.py.

Directions: ``sample`` takes (..., 3) directions of any non-zero length; up to 64K of
them go to the kernel as a page-aligned planar host array read in place, more are
written straight into a pooled device buffer (``device.scratch``, ``map_for_write``).

Launch geometry (``device.enqueue``, kept for bit-identical results): lookups in
work-groups of 128 directions, conversions and the interior copy of the padding in
work-groups of 128 texels of a row, the padding's ring list in groups of 16.
Mip pyramids and trilinear lookups: cltex/envmap_mip.py.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from . import checks, device
from . import envmap_reference as ref
from .envmap_maps import FILTERS, LATLONG_AXES, PROJECTIONS, STORAGES, EnvMap, require_env
from .envmap_tables import destination_grid, dummy_buffer, ring_entries, trig_tables
from .errors import InputError
from .runtime import Runtime, resolve

KERNEL_FILE = "envmap.cl"
PACK_FILE = "envmap_pack.cl"         # device_cube's padding kernels: a small program
MAX_SUPERSAMPLE = 16
_SAMPLE_GROUP = 128
# work-groups of 128 texels of a row: 10-15% faster than 16 on PoCL (fewer work-groups)
_CONVERT_GROUP = 128
MAPPED_MIN = 1 << 16            # from here on directions reach the device through a mapped write
_REMAP_MAX_TEXELS = 1 << 23      # a 96 MiB table: 4096 x 2048 lat-longs and 1024^2 cubes fit

# Kinds of the identity-cache entries (``device.cached``) made from an EnvMap's data
DATA_KIND = "envmap data"            # a 2D map's texels
CUBE_KIND = "envmap cube "           # + storage: the padded (and packed) cube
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


def device_cube(rt: Runtime, data: np.ndarray, storage: str):
    """A new device buffer of the cube ``data`` (C, 6, N, N), padded as ``pad_cube`` pads
    it, in the layout of ``storage``: "float32" planar (C, 6, N + 2, N + 2), bit for bit
    ``pad_cube(data)``; "half" planar (ceil(C / 2), 6, N + 2, N + 2) words of two IEEE
    half floats (kernels/envmap.h; relative error 2^-11, 4.9e-4, at most; magnitudes under
    2^-14, 6.1e-5, stored as 0 and over 65504 clamped). Two kernels: the interior copy
    (contiguous, vectorised) and the listed ring texels (``envmap_tables.ring_entries``);
    the source is read in place on a CPU device. Waits for both."""
    c, _, n, _ = data.shape
    np2 = n + 2
    opts = (f"-DCLTEX_CHANNELS={c}", f"-DCLTEX_STORAGE={STORAGES.index(storage)}")
    words = (c if storage == "float32" else (c + 1) // 2) * 6 * np2 * np2
    dst = _padded_buffer(rt, words)
    src = device.host_buffer(rt, data)
    inner = rt.kernel(PACK_FILE, "envmap_pack_interior", opts)
    device.enqueue(rt, inner, (src, np.int32(n), dst), (n, n, 6), _CONVERT_GROUP)
    ent, count = ring_entries(rt, n, storage == "half" and c % 2 == 1)
    ring = rt.kernel(PACK_FILE, "envmap_pack_ring", opts)
    device.enqueue(rt, ring, (src, np.int32(n), ent, dst), (count,))
    rt.queue.finish()
    src.release()
    return dst


def _padded_buffer(rt: Runtime, words: int):
    """A read-write buffer of ``words`` 32-bit words over a page-aligned host array
    (``device.aligned_empty``: pre-faulted, and recycled once a cube dies) rather than a
    fresh device allocation, whose pages the two PoCL threads faulted one at a time:
    8 ms of a 6 x 512^2 RGB cube's 10 ms padding here. On a CPU device the kernels use the
    array in place; the buffer keeps it alive."""
    import pyopencl as cl

    mf = cl.mem_flags
    host = device.aligned_empty((max(words, 1),), np.uint32)
    return cl.Buffer(rt.context, mf.READ_WRITE | mf.USE_HOST_PTR, hostbuf=host)


FACES_ON_DEVICE_MIN = 1 << 20     # bytes of faces from which from_faces packs on the device


def faces_on_device(rt: Runtime, faces: np.ndarray) -> EnvMap | None:
    """``envmap_maps.from_faces(faces)`` for a C-contiguous (6, N, N, C) float32 array with
    its float32 padded cube made in the same pass (``envmap_pack_faces``; the ring by
    ``envmap_pack_ring``) and cached for the new EnvMap as ``upload`` caches it: the
    one-off ``to_latlong(from_faces(faces), ...)`` reads the faces once instead of three
    times (finiteness check, transposing copy, padding). The same data to the bit; None
    when a value is not finite (the host path then refuses the faces with its message) or
    the array is not of that form."""
    import pyopencl as cl

    if not (isinstance(faces, np.ndarray) and faces.dtype == np.float32 and faces.ndim == 4
            and faces.shape[0] == 6 and faces.shape[1] == faces.shape[2] > 0
            and 1 <= faces.shape[3] <= 4 and faces.flags.c_contiguous):
        return None
    _, n, _, c = faces.shape
    np2 = n + 2
    data = device.aligned_empty((c, 6, n, n), np.float32)
    mf = cl.mem_flags                     # written by the first kernel, read by the ring's
    out = cl.Buffer(rt.context, mf.READ_WRITE | mf.USE_HOST_PTR, hostbuf=data)
    src = device.host_buffer(rt, faces)
    dst = _padded_buffer(rt, c * 6 * np2 * np2)
    flag = device.scratch(rt).take(4)
    found = np.zeros(1, np.int32)
    try:
        opts = (f"-DCLTEX_CHANNELS={c}", "-DCLTEX_STORAGE=0")
        cl.enqueue_copy(rt.queue, flag, found, is_blocking=False)
        kern = rt.kernel(PACK_FILE, "envmap_pack_faces", opts)
        device.enqueue(rt, kern, (src, np.int32(n), out, dst, flag), (n, n, 6), _CONVERT_GROUP)
        cl.enqueue_copy(rt.queue, found, flag, is_blocking=True)
        if found[0]:
            return None
        ent, count = ring_entries(rt, n, False)
        ring = rt.kernel(PACK_FILE, "envmap_pack_ring", opts)
        device.enqueue(rt, ring, (out, np.int32(n), ent, dst), (count,))
        device.read_back(rt, out, data)
    finally:
        rt.queue.finish()
        src.release()
        out.release()
        device.scratch(rt).give(flag)
    env = EnvMap.unchecked("cube", data)
    device.cached(rt, env.data, CUBE_KIND + "float32", lambda: dst)
    return env


def release(env: EnvMap) -> None:
    """Drop the device copies made for ``env`` (padded cubes in either storage, its mip
    levels and pyramid) on every runtime now, rather than when the cache lets them go
    (``device.cached``: when ``env.data`` dies or falls out of the recently used): for
    loops over many environments that want their device memory back at once."""
    if not isinstance(env, EnvMap):
        return
    for rt in Runtime.instances():
        levels = device.cache(rt).get(env.data, LEVELS_KIND)
        for lev in levels or ():
            device.release(lev.data)       # the pyramid is keyed on its last level
    device.release(env.data)


# 8-bit sRGB output ------------------------------------------------------------------------
_BUCKET_SHIFT = 13           # kernels/envmap_pack.cl envmap_encode_srgb8


@lru_cache(maxsize=1)
def srgb8_tables() -> tuple[np.ndarray, np.ndarray]:
    """(t, lo), the tables of ``envmap_encode_srgb8``. t (257,) float32: entry k (1..255)
    is the least float32 whose 8-bit sRGB code is k, the code
    ``imageio.to_unorm(color.linear_to_srgb(x), 8)`` that ``envmap.save`` writes (t[0] is
    -inf, t[256] +inf). That code is a non-decreasing step function of x (checked over
    every float32 in [0, 1], tests/test_envmap_encode.py), so counting the thresholds <= x
    gives it exactly; t is found by bisection over the float32 bit patterns of [0, 1] with
    the host rule itself. lo (uint8): the code of the least float of each bucket of 2^13
    consecutive floats (checked here: no bucket spans two steps). Read-only."""
    from .color import linear_to_srgb
    from .imageio import to_unorm

    k = np.arange(1, 256)
    one = int(np.float32(1).view(np.int32))
    lo = np.zeros(255, np.int64)                      # code(lo) < k <= code(hi)
    hi = np.full(255, one, np.int64)
    while (hi - lo > 1).any():
        mid = (lo + hi) // 2
        code = to_unorm(linear_to_srgb(mid.astype(np.int32).view(np.float32)), 8)
        up = code >= k
        hi, lo = np.where(up, mid, hi), np.where(up, lo, mid)
    t = np.concatenate([[-np.inf], hi.astype(np.int32).view(np.float32), [np.inf]]).astype(np.float32)
    start = np.arange(0, (one >> _BUCKET_SHIFT) + 1, dtype=np.int64) << _BUCKET_SHIFT
    first = np.searchsorted(t[1:256], start.astype(np.int32).view(np.float32), side="right")
    last = np.minimum(start + (1 << _BUCKET_SHIFT) - 1, one).astype(np.int32).view(np.float32)
    if (np.searchsorted(t[1:256], last, side="right") - first > 1).any():
        raise AssertionError("srgb8_tables: a bucket spans two code steps")
    buckets = first.astype(np.uint8)
    for a in (t, buckets):
        a.setflags(write=False)
    return t, buckets


def encode_srgb8(rt: Runtime, data: np.ndarray, planar: bool = True) -> np.ndarray:
    """The 8-bit sRGB codes of linear float32 ``data`` on the device, bit for bit
    ``to_unorm(linear_to_srgb(x), 8)`` (``srgb8_tables``): planar (C, H, W) data gives the
    (H, W, C) uint8 image (transposed on the way), other data (``planar`` False) the codes
    in its own shape. ``data`` is read in place where it is page-aligned (a kernel's
    result); 30 ms for a 2048 x 1024 RGB lat-long against 130-270 ms on the host here."""
    data = np.ascontiguousarray(data, np.float32)
    c = data.shape[0] if planar and data.ndim else 1
    count = data.size // c if c else 0
    shape = (*data.shape[1:], c) if planar and data.ndim else data.shape
    if count == 0:
        return np.zeros(shape, np.uint8)
    tables = srgb8_tables()
    t, lo = device.cached(rt, tables, "envmap srgb8", lambda: tuple(rt.to_device(a) for a in tables))
    src = device.host_buffer(rt, data)
    try:
        res, out, finish = device.host_result(rt, (count * c,), np.uint8)
        # the build options device_cube's padding used: no other program to load
        opts = (f"-DCLTEX_CHANNELS={min(max(c, 1), 4)}", "-DCLTEX_STORAGE=0")
        kern = rt.kernel(PACK_FILE, "envmap_encode_srgb8", opts)
        device.enqueue(rt, kern, (src, np.int32(count), np.int32(c), t, lo, out), (count,),
                       _CONVERT_GROUP)
        return finish().reshape(shape)
    finally:
        src.release()


# Directions ------------------------------------------------------------------------------
def _direction_rows(directions, dtype, name: str) -> np.ndarray:
    """(M, 3) rows of (..., 3) numeric ``directions``, in their own type; tiny float64
    values rescaled per direction when ``dtype`` is narrower, so none flushes to zero."""
    d = np.asarray(directions)
    if d.dtype.kind not in "fiu":
        raise checks.fail(name, "a numeric (M, 3) array", f"dtype {d.dtype}")
    if d.ndim < 1 or d.shape[-1] != 3:
        raise checks.fail(name, "shape (..., 3)", str(d.shape))
    d = d.reshape(-1, 3)
    if d.dtype != dtype and d.dtype.kind == "f" and np.dtype(dtype).itemsize < d.dtype.itemsize:
        big = np.abs(d).max(axis=1) if len(d) else np.ones(0)
        if len(d) and 0 < big.min() < 1e-30:
            d = d / np.where(big > 0, big, 1)[:, None]
    return d


def _fill_planar(rows: np.ndarray, out: np.ndarray, name: str) -> np.ndarray:
    """``out`` (3, M) := ``rows`` (M, 3) transposed and cast, then checked: NaN or infinity
    anywhere is refused, and so are zero rows. Directions whose largest |component| lies
    outside [2^-60, 2^60] are rescaled by a power of two (exact, the same direction): a
    device flushes subnormals to zero (a direction of 1e-40 would reach the kernel as
    (0, 0, 0)) and squares overflow float32 past 1.8e19.

    One look at each component after the copy: the per-row maximum and minimum (NaN
    propagates through both), then O(M) work on those: whether the largest is finite and
    at most 2^60 and the smallest at least -2^60, and whether any row's largest magnitude,
    max(max, -min), is under 2^-60 (a zero row is). Only a batch with such a row takes the
    slow path. 1M directions: 1.0 ms of checks against 3.3 ms for the sum, the six
    comparisons and the two extrema that did it before."""
    with np.errstate(over="ignore", invalid="ignore"):
        out[...] = rows.T
    if out.shape[1] == 0:
        return out
    lo, hi = out.dtype.type(DIRECTION_MIN), out.dtype.type(DIRECTION_MAX)
    top = np.maximum.reduce(out, axis=0)
    bottom = np.minimum.reduce(out, axis=0)
    largest, smallest = top.max(), bottom.min()
    if not (np.isfinite(largest) and np.isfinite(smallest)):
        raise checks.fail(name, "finite values", "NaN or infinity")
    np.negative(bottom, out=bottom)
    np.maximum(top, bottom, out=top)            # each row's largest |component|
    if top.min() < lo or largest > hi or smallest < -hi:
        big = top
        if (big == 0).any():
            raise InputError(f"{name}: zero-length direction at index "
                             f"{int(np.argmax(big == 0))}; a direction must be non-zero")
        odd = (big < lo) | (big > hi)
        _, e = np.frexp(big[odd])
        out[:, odd] = np.ldexp(out[:, odd], -e[None, :])
    return out


DIRECTION_MIN, DIRECTION_MAX = 2.0 ** -60, 2.0 ** 60   # rescaled outside (see _fill_planar)


def planar_directions(directions, dtype=np.float32, name: str = "directions") -> np.ndarray:
    """Validate (..., 3) directions and return them as one contiguous planar (3, M) array of
    ``dtype`` (the kernels' layout, page-aligned): one copy, checked on the copy. Other
    input types are checked in their own type before the cast (tiny float64 values are
    rescaled per direction first, so none flushes to zero). Messages as
    ``envmap_reference.float64_directions``."""
    rows = _direction_rows(directions, dtype, name)
    return _fill_planar(rows, device.aligned_empty((3, len(rows)), dtype), name)


def validated_directions(directions, dtype=np.float32, name: str = "directions") -> np.ndarray:
    """(M, 3) finite, non-zero directions of ``dtype``, validated as the kernels take them
    (``planar_directions``, whose (3, M) copy this views transposed) without a float64
    copy. Also importable as ``cltex.envmap.check_directions``, its old name."""
    return planar_directions(directions, dtype, name).T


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
    rows = _direction_rows(directions, real, "directions")
    m = len(rows)
    if m == 0:
        return np.zeros(shape + (env.channels,), real)
    rt = resolve(runtime)
    if real is np.float64:
        rt.require_fp64("dtype=float64")
    pack = (f"-DCLTEX_CHANNELS={env.channels}",     # the padding's program (any options do)
            f"-DCLTEX_STORAGE={STORAGES.index(storage) if storage in STORAGES else 0}")
    dirs, scratch = _directions_on_device(rt, rows, real, pack)
    try:
        _, out, finish = device.host_result(rt, (env.channels, m), real)
        enqueue_sample(rt, env, filter, real, storage, dirs, m, out)
        res = finish()
    finally:
        if scratch:
            device.scratch(rt).give(dirs)
    return res.T.reshape(shape + (env.channels,))


def _directions_on_device(rt: Runtime, rows: np.ndarray, real, pack=None):
    """(device buffer of the planar (3, M) directions ``rows``, checked on the way; whether
    it is a scratch buffer to give back once the queue is done). Under MAPPED_MIN a
    page-aligned host array the kernel reads in place; from there on a pooled device
    buffer: contiguous float32 rows are made planar and checked by
    ``envmap_pack_directions`` (program options ``pack``; 1M directions: 2.5 ms against
    10-12 ms for NumPy's transposing copy and checks, on a loaded machine), and the batch goes the host's way only when that kernel flags a row (tiny,
    huge, zero or not finite: rescaled or refused by ``_fill_planar``, the same result as
    before). Other rows are written by the host into the mapped buffer: a mapped write
    costs ~60 us more per call, fresh host pages 0.25 ms and more per MB (the host pool
    keeps one dead array per size, and the result is an array of the same size for RGB)."""
    m = len(rows)
    if m < MAPPED_MIN:
        planar = _fill_planar(rows, device.aligned_empty((3, m), real), "directions")
        return device.host_buffer(rt, planar), False
    buf = device.scratch(rt).take(3 * m * np.dtype(real).itemsize)
    if pack is not None and rows.dtype == real == np.float32 and rows.flags.c_contiguous:
        try:
            if _pack_directions(rt, rows, buf, pack):
                return buf, True
        except BaseException:
            device.scratch(rt).give(buf)
            raise
    try:
        planar, unmap = device.map_for_write(rt, buf, 3 * m, real)
        try:
            _fill_planar(rows, planar.reshape(3, m), "directions")
        finally:
            unmap()
    except BaseException:
        device.scratch(rt).give(buf)
        raise
    return buf, True


def _pack_directions(rt: Runtime, rows: np.ndarray, buf, pack) -> bool:
    """Make float32 ``rows`` (M, 3) planar (3, M) in ``buf`` with ``envmap_pack_directions``
    (``rows`` wrapped as a host-pointer buffer: read in place on a CPU device, copied
    once on others); True when no row is flagged (``buf`` is ready), False when the host
    must redo the batch (``buf`` holds nothing of use). Waits."""
    import pyopencl as cl

    m = len(rows)
    pool = device.scratch(rt)
    flag = pool.take(4)
    src = None
    try:
        found = np.zeros(1, np.int32)
        cl.enqueue_copy(rt.queue, flag, found, is_blocking=False)
        src = device.host_buffer(rt, rows)      # read in place on a CPU device
        kern = rt.kernel(PACK_FILE, "envmap_pack_directions", pack)
        device.enqueue(rt, kern, (src, np.int32(m), buf, flag), (m,), _SAMPLE_GROUP)
        cl.enqueue_copy(rt.queue, found, flag, is_blocking=True)
    finally:
        rt.queue.finish()
        if src is not None:
            src.release()
        pool.give(flag)
    return not found[0]


def enqueue_sample(rt: Runtime, env: EnvMap, filter: str, real, storage: str, dirs, m: int,
                   out) -> None:
    """Enqueue ``envmap_sample`` of ``m`` planar (3, M) directions of ``real`` (device
    buffer ``dirs``) into the planar (C, M) device buffer ``out``; no wait. The kernel
    ``sample`` runs (and the benchmark times)."""
    kern = rt.kernel(KERNEL_FILE, "envmap_sample", kernel_options(env, filter, real, storage=storage))
    args = (*source_args(rt, env, real, storage), dirs, np.int32(m), out)
    device.enqueue(rt, kern, args, (m,), _SAMPLE_GROUP)


# Conversions -----------------------------------------------------------------------------
def _density(projection: str, size: int) -> float:
    """Texels per radian at the centre of the map (texel spacing there)."""
    return {"cube": size / 2, "latlong": size / math.pi, "sphere": size / 4,
            "angular": size / (2 * math.pi)}[projection]


def supersample_factor(src: EnvMap, to: str, size: int) -> int:
    """k of the k x k subsamples per output texel: the source's texel density over the
    output's (at the maps' centres), rounded up, in [1, MAX_SUPERSAMPLE]."""
    ratio = _density(src.projection, src.size) / _density(to, size)
    return int(min(max(math.ceil(ratio - 1e-9), 1), MAX_SUPERSAMPLE))


def convert(env: EnvMap, to: str, size: int, *, filter: str = "seamless",
            supersample: int | None = None, latlong_axes: str = "y_up",
            storage: str = "float32", runtime: Runtime | str | None = None) -> EnvMap:
    """Resample ``env`` into projection ``to`` on the device.

    size : face size N for "cube", height H for "latlong" (width 2H), diameter for the discs.
    supersample : k x k subsamples per output texel, each weighted by its solid angle, so
        a map shrunk is averaged over each output texel's solid angle; None chooses k from
        the size change (``supersample_factor``). Each subsample is a ``filter`` lookup.
    storage : a cube source's texels on the device, "float32" or "half" (see ``sample``).
    Disc-map texels outside the disc are 0.
    """
    require_env(env)
    checks.choice("to", to, PROJECTIONS)
    size = checks.integer("size", size, 1, checks.MAX_SIDE)
    k = supersample_factor(env, to, size) if supersample is None else supersample
    k = checks.integer("supersample", k, 1, 64)
    checks.choice("latlong_axes", latlong_axes, LATLONG_AXES)
    check_storage(env, storage)
    rt = resolve(runtime)
    w, h, _ = destination_grid(to, size)
    shape = (env.channels, 6, h, w) if to == "cube" else (env.channels, h, w)
    texels = int(np.prod(shape[1:]))
    device.check_memory(rt, "size", f"a {to} map of size {size}",
                        texels * (4 * env.channels + 12), texels * 4 * env.channels)
    res, out, finish = device.host_result(rt, shape, np.float32)   # written in place
    if remappable(env, to, k, filter, size):
        enqueue_remap(rt, env, to, size, storage, latlong_axes, out)
    else:
        enqueue_resample(rt, env, to, size, k, filter, storage, latlong_axes, out)
    return EnvMap.unchecked(to, finish(), latlong_axes)


def remappable(env: EnvMap, to: str, k: int, filter: str, size: int) -> bool:
    """Whether ``convert`` takes the footprint-table path (``enqueue_remap``): a cube
    source, one seamless subsample per texel, a cube or lat-long grid of at most
    2^23 texels (its table takes 12 bytes per texel)."""
    w, h, planes = destination_grid(to, size)
    return (env.projection == "cube" and to in ("cube", "latlong") and k == 1
            and filter == "seamless" and w * h * planes <= _REMAP_MAX_TEXELS)


def _remap_kind(n: int, to: str, size: int, latlong_axes: str) -> str:
    """The identity-cache kind of a footprint table; its entries are keyed on the runtime."""
    return f"envmap remap {n} {to} {size} {latlong_axes}"


def remap_table(rt: Runtime, n: int, to: str, size: int, latlong_axes: str):
    """The cached footprint table (idx, wu, wv device buffers) of a cube of face size ``n``
    on the ``to`` grid of ``size``, or None (see ``enqueue_remap``)."""
    return device.cache(rt).get(rt, _remap_kind(n, to, size, latlong_axes))


def enqueue_remap(rt: Runtime, env: EnvMap, to: str, size: int, storage: str,
                  latlong_axes: str, out) -> None:
    """Enqueue the conversion of a cube into device buffer ``out`` through the footprint
    table of the destination grid: ``envmap_remap`` when the table is cached, else
    ``envmap_remap_build``, which converts and fills a new table in one pass; the first
    conversion onto a grid on ``rt`` takes the direct kernel (``enqueue_resample``), since
    a one-off (the CLI's) never reads a table back: 43-56 ms against 62-77 ms for the
    build, 32-41 ms from a table, 2048 x 1024 from 6 x 512^2 RGB on a loaded machine; no
    wait. Same result as
    ``enqueue_resample`` with k = 1 and the seamless filter, bit for bit. The table, 12
    bytes per destination texel (the top-left tap's padded index, int32, and the two
    weights, float32), is cached per runtime and (face size, grid), like py360convert's
    remap maps, in the identity cache (keyed on ``rt``), whose eviction bounds them."""
    w, h, planes = destination_grid(to, size)
    count = w * h * planes
    kind = _remap_kind(env.size, to, size, latlong_axes)
    table = device.cache(rt).get(rt, kind)
    if table is None:
        seen = rt.cached(("cltex.envmap", "remap grids seen"), set)
        if kind not in seen:      # a first conversion onto this grid may be the only one:
            seen.add(kind)        # the direct kernel, without the table's 12 B per texel
            enqueue_resample(rt, env, to, size, 1, "seamless", storage, latlong_axes, out)
            return
    src = upload(rt, env, storage)
    if table is not None:
        opts = kernel_options(env, "seamless", np.float32, storage=storage)
        kern = rt.kernel(KERNEL_FILE, "envmap_remap", opts)
        args = (src, np.int32(env.size), *table, np.int32(count), out)
        device.enqueue(rt, kern, args, (count,), _CONVERT_GROUP)
        return
    table = tuple(rt.empty(count * 4) for _ in range(3))
    opts, grid_args = _destination(rt, env, "seamless", to, size, 1, storage, latlong_axes)
    kern = rt.kernel(KERNEL_FILE, "envmap_remap_build", opts)
    args = (src, np.int32(env.size), *grid_args, *table, out)
    device.enqueue(rt, kern, args, (w, h, planes), _CONVERT_GROUP)
    device.cache(rt).put(rt, kind, table)


def enqueue_resample(rt: Runtime, env: EnvMap, to: str, size: int, k: int, filter: str,
                     storage: str, latlong_axes: str, out) -> None:
    """Enqueue ``envmap_resample`` (the direct kernel: each texel's footprint computed
    from its direction) of ``env`` into the device buffer ``out`` (planar float32 of the
    destination grid); no wait. Also the benchmark's kernel timing."""
    opts, grid_args = _destination(rt, env, filter, to, size, k, storage, latlong_axes)
    kern = rt.kernel(KERNEL_FILE, "envmap_resample", opts)
    args = (*source_args(rt, env, np.float32, storage), *grid_args, out)
    device.enqueue(rt, kern, args, destination_grid(to, size), _CONVERT_GROUP)


def _destination(rt, env: EnvMap, filter: str, to: str, size: int, k: int, storage: str,
                 latlong_axes: str):
    """(build options, kernel arguments) of a destination grid, shared by envmap_resample
    and envmap_remap_build: w, h, world_from_map (9 floats; "y_up" lat-longs build with
    CLTEX_DST_IDENTITY instead) and the lat-long trig tables (dummies otherwise)."""
    opts = kernel_options(env, filter, np.float32, to, k, storage)
    if to == "latlong" and latlong_axes == "y_up":
        opts += ("-DCLTEX_DST_IDENTITY",)
    w, h, _ = destination_grid(to, size)
    world_from_map = ref.LATLONG_AXES[latlong_axes].T
    lon, lat = trig_tables(rt, w, h, k) if to == "latlong" else (dummy_buffer(rt), dummy_buffer(rt))
    return opts, (np.int32(w), np.int32(h), *[np.float32(v) for v in world_from_map.reshape(-1)],
                  lon, lat)


def prepare_convert(rt: Runtime, projection: str, channels: int, n: int, to: str, size: int, *,
                    filter: str = "seamless", supersample: int | None = None,
                    latlong_axes: str = "y_up", storage: str = "float32",
                    encode: bool = False) -> None:
    """Make ahead what ``convert`` of a ``projection`` map of ``channels`` channels and size
    ``n`` into ``to`` at ``size`` will need on ``rt``: its programs (built, or loaded from
    the binary cache), the padding's ring table and the lat-long trig tables, and with
    ``encode`` the 8-bit sRGB tables. For ``envmap.convert_file``, which runs this on a
    thread while it reads the file. Arguments outside what ``convert`` accepts make nothing
    (``convert`` reports them)."""
    try:
        checks.choice("to", to, PROJECTIONS)
        size = checks.integer("size", size, 1, checks.MAX_SIDE)
        checks.choice("latlong_axes", latlong_axes, LATLONG_AXES)
        shape = (channels, 6, n, n) if projection == "cube" else (channels, n, 2 * n if projection == "latlong" else n)
        dummy = EnvMap.unchecked(projection, np.lib.stride_tricks.as_strided(
            np.zeros(1, np.float32), shape, (0,) * len(shape)), latlong_axes)
        k = supersample_factor(dummy, to, size) if supersample is None else supersample
        k = checks.integer("supersample", k, 1, 64)
        opts, _ = _destination(rt, dummy, filter, to, size, k, storage, latlong_axes)
    except (InputError, ValueError, KeyError, TypeError):
        return
    programs = [(KERNEL_FILE, opts)]
    if projection == "cube":
        programs.append((PACK_FILE, (f"-DCLTEX_CHANNELS={channels}",
                                     f"-DCLTEX_STORAGE={STORAGES.index(storage)}")))
    if encode:
        programs.append((PACK_FILE, (f"-DCLTEX_CHANNELS={channels}", "-DCLTEX_STORAGE=0")))
    rt.build(programs, workers=1)
    if projection == "cube":
        ring_entries(rt, n, storage == "half" and channels % 2 == 1)
    if encode:
        tables = srgb8_tables()
        device.cached(rt, tables, "envmap srgb8", lambda: tuple(rt.to_device(a) for a in tables))


def to_latlong(env: EnvMap, height: int, **kw) -> EnvMap:
    """``convert(env, "latlong", height, ...)``: a (C, H, 2H) panorama."""
    return convert(env, "latlong", height, **kw)


def to_cube(env: EnvMap, size: int, **kw) -> EnvMap:
    """``convert(env, "cube", size, ...)``: a (C, 6, N, N) cube."""
    return convert(env, "cube", size, **kw)
