"""Conversions of environment maps on the device (kernels/envmap.cl): ``convert``
(``to_latlong``, ``to_cube``) resamples a map into another projection, each output texel
the solid-angle-weighted mean of k x k subsamples (``supersample_factor``). A cube with one
seamless subsample per texel goes through a footprint table per destination grid from its
second conversion onto it (``enqueue_remap``), bounded by the identity cache's eviction
rule like the maps. ``prepare_convert`` makes a conversion's programs and tables ahead (the
CLI's thread). Lookups and device copies: cltex/envmap_device.py.

Launch geometry (``device.enqueue``, kept for bit-identical results): work-groups of
ROW_GROUP texels of a row.
"""

from __future__ import annotations

import math

import numpy as np

from . import checks, device
from . import envmap_reference as ref
from .envmap_device import KERNEL_FILE, check_storage, kernel_options, source_args, upload
from .envmap_maps import LATLONG_AXES, PROJECTIONS, STORAGES, EnvMap, require_env
from .envmap_pack import PACK_FILE, ROW_GROUP, planar_cube, srgb8_tables
from .envmap_tables import destination_grid, dummy_buffer, ring_entries, ring_sources, trig_tables
from .errors import InputError
from .runtime import Runtime, entry_options, resolve

MAX_SUPERSAMPLE = 16
REMAP_MAX_TEXELS = 1 << 23      # a 96 MiB table: 4096 x 2048 lat-longs and 1024^2 cubes fit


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
            and filter == "seamless" and w * h * planes <= REMAP_MAX_TEXELS)


def _remap_kind(n: int, to: str, size: int, latlong_axes: str, storage: str) -> str:
    """The identity-cache kind of a footprint table; its entries are keyed on the runtime."""
    return f"envmap remap {n} {to} {size} {latlong_axes} {storage}"


def remap_table(rt: Runtime, n: int, to: str, size: int, latlong_axes: str,
                storage: str = "float32"):
    """The cached footprint table of a cube of face size ``n`` on the ``to`` grid of
    ``size`` for ``storage``, or None (see ``enqueue_remap``): (idx, wu, wv) device
    buffers for half storage; (sidx, wu, wv, edges, edge count) for float32."""
    return device.cache(rt).get(rt, _remap_kind(n, to, size, latlong_axes, storage))


def enqueue_remap(rt: Runtime, env: EnvMap, to: str, size: int, storage: str,
                  latlong_axes: str, out) -> None:
    """Enqueue the conversion of a cube into device buffer ``out`` through the footprint
    table of the destination grid; the same result as ``enqueue_resample`` with k = 1 and
    the seamless filter, bit for bit. The first conversion onto a grid on ``rt`` takes the
    direct kernel (``enqueue_resample``), since a one-off (the CLI's) never reads a table
    back; the second, ``envmap_remap_build``, converts and fills the table in one pass;
    later ones read it:

    * float32 storage: ``envmap_remap_planar`` reads the cube's own unpadded planar data
      (``envmap_pack.planar_cube``: nothing to build for a new cube, so a one-off
      ``to_latlong(from_faces(faces))`` never pads it) through the top-left tap of each
      footprint inside its face (int32) and the two weights (float32), 12 bytes per
      texel; then ``envmap_remap_edges`` redoes the texels whose footprint touches the
      seamless ring (a few per cent: those next to face edges) from a list of their taps'
      sources (``envmap_tables.ring_sources``: a ring corner is the mean of three);
    * half storage: ``envmap_remap`` reads the padded half-float cube (``upload``) at the
      top-left tap's padded index.

    The table is cached per runtime, (face size, grid, storage), like py360convert's remap
    maps, in the identity cache (keyed on ``rt``), whose eviction bounds them. No wait,
    except on the build of a float32 table (its edge list is made on the host)."""
    w, h, planes = destination_grid(to, size)
    count = w * h * planes
    kind = _remap_kind(env.size, to, size, latlong_axes, storage)
    table = device.cache(rt).get(rt, kind)
    if table is None:
        seen = rt.cached(("cltex.envmap", "remap grids seen"), set)
        if kind not in seen:      # a first conversion onto this grid may be the only one:
            seen.add(kind)        # the direct kernel, without the table's 12 B per texel
            enqueue_resample(rt, env, to, size, 1, "seamless", storage, latlong_axes, out)
            return
    opts = kernel_options(env, "seamless", np.float32, storage=storage) + entry_options("remap")
    if table is not None and storage == "float32":
        sidx, wu, wv, edges, n_edges = table
        src = planar_cube(rt, env)
        kern = rt.kernel(KERNEL_FILE, "envmap_remap_planar", opts)
        device.enqueue(rt, kern, (src, np.int32(env.size), sidx, wu, wv, np.int32(count), out),
                       (count,), ROW_GROUP)
        if n_edges:
            kern = rt.kernel(KERNEL_FILE, "envmap_remap_edges", opts)
            device.enqueue(rt, kern, (src, np.int32(env.size), edges, wu, wv, np.int32(count),
                                      out), (n_edges,), ROW_GROUP)
        return
    src = upload(rt, env, storage)
    if table is not None:
        kern = rt.kernel(KERNEL_FILE, "envmap_remap", opts)
        args = (src, np.int32(env.size), *table, np.int32(count), out)
        device.enqueue(rt, kern, args, (count,), ROW_GROUP)
        return
    idx = device.aligned_empty(count, np.int32)
    float32 = storage == "float32"          # its edge list needs both tap tables on the host
    sidx = device.aligned_empty(count, np.int32) if float32 else None
    # the other storages drop the unpadded taps at once: a device buffer, not host memory
    # that would be freed while the kernel still writes it (it crashed a test worker)
    bufs = [device.host_buffer(rt, idx, write=True),
            device.host_buffer(rt, sidx, write=True) if float32 else rt.empty(count * 4)]
    wu, wv = rt.empty(count * 4), rt.empty(count * 4)
    opts, grid_args = _destination(rt, env, "seamless", to, size, 1, storage, latlong_axes)
    kern = rt.kernel(KERNEL_FILE, "envmap_remap_build", opts)
    args = (src, np.int32(env.size), *grid_args, bufs[0], wu, wv, bufs[1], out)
    device.enqueue(rt, kern, args, (w, h, planes), ROW_GROUP)
    if not float32:
        bufs[1].release()           # device memory: kept by the driver until the kernel ran
        device.cache(rt).put(rt, kind, (bufs[0], wu, wv))   # bufs[0] holds idx's memory
        return
    device.read_back_all(rt, list(zip(bufs, (idx, sidx))))
    bufs[0].release()
    sbuf, edges, n_edges = _edge_table(rt, env.size, idx, sidx)
    device.cache(rt).put(rt, kind, (sbuf, wu, wv, edges, n_edges))


def _edge_table(rt: Runtime, n: int, idx: np.ndarray, sidx: np.ndarray):
    """(sidx buffer, edges buffer, edge count) of a float32 remap table from the build's
    padded top-left taps ``idx`` and unpadded ones ``sidx`` (-1 on the ring): the edges,
    14 int32 each (kernels/envmap.cl envmap_remap_edges), and ``sidx`` with 0 at them."""
    at = np.flatnonzero(sidx < 0)
    a = idx[at].astype(np.int64)
    np2 = n + 2
    taps = np.stack([a, a + 1, a + np2, a + np2 + 1], axis=1).reshape(-1)
    s3, corner = ring_sources(n, taps)
    ent = np.empty((len(at), 14), np.int32)
    ent[:, 0] = at
    ent[:, 1:13] = s3.reshape(len(at), 12)
    ent[:, 13] = (corner.reshape(len(at), 4) << np.arange(4)).sum(axis=1)
    sidx[at] = 0
    sbuf = rt.to_device(sidx)
    return sbuf, rt.to_device(ent if len(at) else np.zeros((1, 14), np.int32)), len(at)


def enqueue_resample(rt: Runtime, env: EnvMap, to: str, size: int, k: int, filter: str,
                     storage: str, latlong_axes: str, out) -> None:
    """Enqueue ``envmap_resample`` (the direct kernel: each texel's footprint computed
    from its direction) of ``env`` into the device buffer ``out`` (planar float32 of the
    destination grid); no wait. Also the benchmark's kernel timing."""
    opts, grid_args = _destination(rt, env, filter, to, size, k, storage, latlong_axes)
    kern = rt.kernel(KERNEL_FILE, "envmap_resample", opts)
    args = (*source_args(rt, env, np.float32, storage), *grid_args, out)
    device.enqueue(rt, kern, args, destination_grid(to, size), ROW_GROUP)


def _destination(rt, env: EnvMap, filter: str, to: str, size: int, k: int, storage: str,
                 latlong_axes: str):
    """(build options, kernel arguments) of a destination grid, shared by envmap_resample
    and envmap_remap_build: w, h, world_from_map (9 floats; "y_up" lat-longs build with
    CLTEX_DST_IDENTITY instead) and the lat-long trig tables (dummies otherwise)."""
    opts = kernel_options(env, filter, np.float32, to, k, storage) + entry_options("convert")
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
