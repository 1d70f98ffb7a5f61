"""Cube maps packed for the device (kernels/envmap_pack.cl, a small program of its own):
the padded cube the lookups read (``device_cube``, in float32 or half-float storage), the
unpadded one the conversions' footprint tables read (``planar_cube``), the one-pass cube
from six host faces (``faces_on_device``) and the device's 8-bit sRGB
encoding of results (``encode_srgb8``). The lookups and conversions that read these are in
cltex/envmap_device.py and cltex/envmap_convert.py; the ring tables in
cltex/envmap_tables.py.

Launch geometry (``device.enqueue``, kept for bit-identical results): the interior copy in
work-groups of ROW_GROUP texels of a row, the ring list in groups of 16.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import device
from .envmap_maps import STORAGES, EnvMap
from .envmap_tables import ring_entries
from .runtime import Runtime

PACK_FILE = "envmap_pack.cl"         # device_cube's padding kernels: a small program
# work-groups of 128 texels of a row: 10-15% faster than 16 on PoCL (fewer work-groups)
ROW_GROUP = 128

# Kinds of the identity-cache entries (``device.cached``) made from an EnvMap's data
DATA_KIND = "envmap data"            # a 2D map's texels
CUBE_KIND = "envmap cube "           # + storage: the padded (and packed) cube
PLANAR_KIND = "envmap cube planar"   # a cube's data as it is (``planar_cube``)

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
    dst = padded_buffer(rt, words)
    src = device.host_buffer(rt, data)
    inner = rt.kernel(PACK_FILE, "envmap_pack_interior", opts)
    device.enqueue(rt, inner, (src, np.int32(n), dst), (n, n, 6), ROW_GROUP)
    ent, count = ring_entries(rt, n, storage == "half" and c % 2 == 1)
    ring = rt.kernel(PACK_FILE, "envmap_pack_ring", opts)
    device.enqueue(rt, ring, (src, np.int32(n), ent, dst), (count,))
    rt.queue.finish()
    src.release()
    return dst


def padded_buffer(rt: Runtime, words: int):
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
    """``envmap_maps.from_faces(faces)`` for a C-contiguous (6, N, N, C) float32 array, made
    planar and checked in one device pass (``envmap_pack_faces``: 2 threads against
    NumPy's one for the transposing copy, and the finiteness check on the way). Only the
    planar data is made, cached as the cube's unpadded device copy (``planar_cube``, which
    the remap tables of ``envmap_convert`` read); the padded cube waits for a lookup that
    needs it (``upload``). The same data to the bit; None when a value is not finite (the
    host path then refuses the faces with its message) or the array is not of that form."""
    import pyopencl as cl

    if not (isinstance(faces, np.ndarray) and faces.dtype == np.float32 and faces.ndim == 4
            and faces.shape[0] == 6 and faces.shape[1] == faces.shape[2] > 0
            and 1 <= faces.shape[3] <= 4 and faces.flags.c_contiguous):
        return None
    _, n, _, c = faces.shape
    data = device.aligned_empty((c, 6, n, n), np.float32)
    mf = cl.mem_flags                     # written here, read by the conversions
    out = cl.Buffer(rt.context, mf.READ_WRITE | mf.USE_HOST_PTR, hostbuf=data)
    src = device.host_buffer(rt, faces)
    flag = device.scratch(rt).take(4)
    found = np.zeros(1, np.int32)
    try:
        opts = (f"-DCLTEX_CHANNELS={c}", "-DCLTEX_STORAGE=0")
        cl.enqueue_copy(rt.queue, flag, found, is_blocking=False)
        kern = rt.kernel(PACK_FILE, "envmap_pack_faces", opts)
        device.enqueue(rt, kern, (src, np.int32(n), out, flag), (n, n, 6), ROW_GROUP)
        cl.enqueue_copy(rt.queue, found, flag, is_blocking=True)
        if found[0]:
            out.release()
            return None
        device.read_back(rt, out, data)
    finally:
        rt.queue.finish()
        src.release()
        device.scratch(rt).give(flag)
    env = EnvMap.unchecked("cube", data)
    if zero_copy(rt):
        out.release()         # planar_cube wraps the array again at no cost (see there)
    else:
        device.cached(rt, env.data, PLANAR_KIND, lambda: out)
    return env


def zero_copy(rt: Runtime) -> bool:
    """Whether ``device.host_buffer`` on ``rt`` is the array's own memory (a CPU device)."""
    import pyopencl as cl

    return bool(rt.device.type & cl.device_type.CPU)


def planar_cube(rt: Runtime, env: EnvMap):
    """The device copy of a cube's unpadded planar float32 ``data`` (C, 6, N, N): on a CPU
    device the array's own memory (``host_buffer``, no copy), a new buffer each call and
    not cached, since a cached buffer holds its array and so would keep every one-off
    cube's memory from the recycling pool (``device.host_array``) until the cache evicts
    it: 6 ms of fresh pages per 19 MB cube here; on other devices one copy, cached while
    the array lives."""
    if zero_copy(rt):
        return device.host_buffer(rt, env.data)
    return device.cached(rt, env.data, PLANAR_KIND, lambda: device.host_buffer(rt, env.data))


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
                       ROW_GROUP)
        return finish().reshape(shape)
    finally:
        src.release()

