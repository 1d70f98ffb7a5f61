"""Results in the layout NumPy uses at full speed: kernels that work on planar (C, H, W)
storage (one plane per channel: what their vector loads want) hand the caller an
interleaved, C-contiguous (H, W, C) array, interleaved on the device
(``kernels/layout.cl``) instead of returned as a strided view of the planes, on which the
first NumPy operation costs several times the kernel (issue 12, item 4).

    planes, finish = pixel_result(rt, channels, (H, W), dtype)
    ... enqueue kernels that write (channels, H, W) planes into ``planes`` ...
    return finish()          # (H, W, channels) C-contiguous host array, same values

``planes`` is a pooled scratch buffer (``device.scratch``), returned to the pool by
``finish``; the result is written straight into a new page-aligned host array
(``device.host_result``).
"""

from __future__ import annotations

import numpy as np

from . import device

__all__ = ["pixel_result", "planes_on_device"]

_FILE = "layout.cl"


def _program(channels: int, dtype) -> tuple:
    """(file, options) of the interleave program for ``channels`` of ``dtype``."""
    fp64 = ("-DCLTEX_FP64",) if np.dtype(dtype) == np.float64 else ()
    return _FILE, (f"-DCLTEX_CHANNELS={int(channels)}",) + fp64


def pixel_result(rt, channels: int, shape, dtype=np.float32, planar: bool = False):
    """(planes buffer, finish) for a (channels, *shape) planar kernel result that the
    caller receives as a C-contiguous (*shape, channels) array of ``dtype`` (float32 or
    float64). ``finish()`` interleaves on the device, reads back and returns the array.
    ``planar=True``: no interleave pass; ``finish()`` returns the (*shape, channels) view of
    the planes read back as they are (for pipelines that keep planes, such as the renderer,
    whose next steps read a channel at a time)."""
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64) or not 1 <= channels <= 4:
        raise ValueError(f"pixel_result: float32/float64 and 1..4 channels, got {dtype}, {channels}")
    if planar:
        _, buf, read = device.host_result(rt, (channels, *shape), dtype)
        return buf, lambda: np.moveaxis(read(), 0, -1)
    n = int(np.prod(shape))
    pool = device.scratch(rt)
    planes = pool.take(max(1, channels * n) * dtype.itemsize)
    arr, out, read = device.host_result(rt, (*shape, channels), dtype)

    def finish() -> np.ndarray:
        try:
            if n:
                file, options = _program(channels, dtype)
                kern = rt.kernel(file, "planes_to_pixels", options)
                device.enqueue(rt, kern, (planes, out, np.int32(n)), n, group=64)
            return read()
        finally:
            pool.give(planes)

    return planes, finish


def planes_on_device(rt, values: np.ndarray):
    """(buffer, release): the (..., C) array ``values`` as C float32 planes of its pixels
    in a pooled device buffer (``device.scratch``), written straight into the mapped
    buffer (one strided copy, no host temporary); ``release()`` gives the buffer back
    once the kernels that read it are done."""
    v = np.asarray(values)
    c = v.shape[-1]
    n = int(np.prod(v.shape[:-1]))
    pool = device.scratch(rt)
    buf = pool.take(max(c * n, 1) * 4)
    if n:
        arr, release = device.map_for_write(rt, buf, c * n, np.float32)
        try:
            np.copyto(arr.reshape(c, n), v.reshape(n, c).T, casting="unsafe")
        finally:
            release()
    return buf, lambda: pool.give(buf)
