"""Directions for the environment lookups: (..., 3) arrays of any non-zero length checked
and made planar (3, M), the layout the kernels read (``planar_directions``,
``validated_directions``), and put on the device (``directions_on_device``): up to
MAPPED_MIN of them as a page-aligned planar host array read in place, more written straight
into a pooled device buffer (``device.scratch``, ``map_for_write``), contiguous float32
rows made planar and checked there by ``envmap_pack_directions`` (kernels/envmap_pack.cl).
"""

from __future__ import annotations

import numpy as np

from . import checks, device
from .envmap_pack import PACK_FILE
from .errors import InputError
from .runtime import Runtime

MAPPED_MIN = 1 << 16            # from here on directions reach the device through a mapped write
SAMPLE_GROUP = 128              # work-groups of 128 directions (lookups and their packing)


def direction_rows(directions, dtype, name: str) -> np.ndarray:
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


def fill_planar(rows: np.ndarray, out: np.ndarray, name: str) -> np.ndarray:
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


DIRECTION_MIN, DIRECTION_MAX = 2.0 ** -60, 2.0 ** 60   # rescaled outside (see fill_planar)


def planar_directions(directions, dtype=np.float32, name: str = "directions") -> np.ndarray:
    """Validate (..., 3) directions and return them as one contiguous planar (3, M) array of
    ``dtype`` (the kernels' layout, page-aligned): one copy, checked on the copy. Other
    input types are checked in their own type before the cast (tiny float64 values are
    rescaled per direction first, so none flushes to zero). Messages as
    ``envmap_reference.float64_directions``."""
    rows = direction_rows(directions, dtype, name)
    return fill_planar(rows, device.aligned_empty((3, len(rows)), dtype), name)


def validated_directions(directions, dtype=np.float32, name: str = "directions") -> np.ndarray:
    """(M, 3) finite, non-zero directions of ``dtype``, C-contiguous, validated as the
    kernels take them (``planar_directions``, then transposed back into rows: the rows
    themselves, or rescaled by a power of two as the kernels get them) without a float64
    copy. Also importable as ``cltex.envmap.check_directions``, its old name."""
    return np.ascontiguousarray(planar_directions(directions, dtype, name).T)



def directions_on_device(rt: Runtime, rows: np.ndarray, real, pack=None):
    """(device buffer of the planar (3, M) directions ``rows``, checked on the way; whether
    it is a scratch buffer to give back once the queue is done). Under MAPPED_MIN a
    page-aligned host array the kernel reads in place; from there on a pooled device
    buffer: contiguous float32 rows are made planar and checked by
    ``envmap_pack_directions`` (program options ``pack``; 1M directions: 2.5 ms against
    10-12 ms for NumPy's transposing copy and checks, on a loaded machine), and the batch goes the host's way only when that kernel flags a row (tiny,
    huge, zero or not finite: rescaled or refused by ``fill_planar``, the same result as
    before). Other rows are written by the host into the mapped buffer: a mapped write
    costs ~60 us more per call, fresh host pages 0.25 ms and more per MB (the host pool
    keeps one dead array per size, and the result is an array of the same size for RGB)."""
    m = len(rows)
    if m < MAPPED_MIN:
        planar = fill_planar(rows, device.aligned_empty((3, m), real), "directions")
        return device.host_buffer(rt, planar), False
    buf = device.scratch(rt).take(3 * m * np.dtype(real).itemsize)
    if pack is not None and rows.dtype == real == np.float32 and rows.flags.c_contiguous:
        try:
            if pack_directions(rt, rows, buf, pack):
                return buf, True
        except BaseException:
            device.scratch(rt).give(buf)
            raise
    try:
        planar, unmap = device.map_for_write(rt, buf, 3 * m, real)
        try:
            fill_planar(rows, planar.reshape(3, m), "directions")
        finally:
            unmap()
    except BaseException:
        device.scratch(rt).give(buf)
        raise
    return buf, True


def pack_directions(rt: Runtime, rows: np.ndarray, buf, pack) -> bool:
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
        device.enqueue(rt, kern, (src, np.int32(m), buf, flag), (m,), SAMPLE_GROUP)
        cl.enqueue_copy(rt.queue, found, flag, is_blocking=True)
    finally:
        rt.queue.finish()
        if src is not None:
            src.release()
        pool.give(flag)
    return not found[0]
