"""The G-buffer on the device: the planar layout the bump and shade kernels read.

``device_gbuffer(rt, gbuffer)`` uploads a ``GBuffer`` once per (runtime, G-buffer object,
dtype) into one buffer: ``pad`` leading values (>= the width, a multiple of 32, so that
the neighbour loads g[i - 1] and g[i - width] of the first row stay in bounds), then
GPLANES planes of height x width values,

    0-2 position, 3-5 normal, 6-8 p_u, 9-11 p_v, 12-14 view_dir, 15 mask, 16-17 u, v

(``PLANES`` then uv; kernels/bump.cl reads the same order). It also lists the hit pixels
whose uv frame is degenerate or nearly so (a sphere's poles): the main kernels skip the
screen-space fallback there, and ``run_fix`` launches a *_fix kernel over those pixels only.

``texture_buffer(rt, height)`` gives a height array's device buffer (a read-only array
uploaded once while it lives, a writable one wrapped per call without a copy).

Both caches go through ``cltex.device.cached`` (keyed by the object's identity, one
eviction rule). Launches use ``cltex.device.enqueue`` with GROUP (or 4 GROUP for 1-D
passes) work-items along axis 0.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from . import device
from .bump_height import check_height_span, check_slope
from .checks import fail
from .gbuffer import GBuffer
from .runtime import Runtime, entry_options

PLANES = ("position", "normal", "p_u", "p_v", "view_dir", "mask")   # then uv on the device
GPLANES = 18                 # device G-buffer planes: the 16 of pack_gbuffer, then u, v
GROUP = 64    # local size along axis 0 of the bump and shade kernels (64 or more: measured
              # 10-15% faster than 16 at 2048^2, fewer work-groups for PoCL to schedule)
KERNEL_FILE = "gbuffer_device.cl"   # the upload and the degenerate-frame list, in a program each:
FLAGS, DEINTERLEAVE = entry_options("flags"), entry_options("deinterleave")


def _real_option(real) -> tuple:
    return ("-DCLTEX_FP64",) if real is np.float64 else ()


def pack_gbuffer(gbuffer: GBuffer, dtype=np.float32) -> np.ndarray:
    """The G-buffer as planes: (16, H, W) position xyz, normal xyz, p_u xyz, p_v xyz,
    view_dir xyz, mask (the first 16 planes of ``device_gbuffer``'s layout)."""
    H, W = gbuffer.shape
    out = np.empty((16, H, W), dtype)
    k = 0
    for name in PLANES:
        arr = getattr(gbuffer, name)
        if arr.ndim == 2:
            out[k] = arr
            k += 1
        else:
            c = arr.shape[-1]
            np.copyto(out[k:k + c], np.moveaxis(arr, -1, 0), casting="unsafe")
            k += c
    return out


def _pad(width: int) -> int:
    """Leading values before plane 0 (>= width, a multiple of 32 floats): the kernels load
    the neighbours i - 1 and i - width of every pixel unconditionally."""
    return -(-max(int(width), 1) // 32) * 32


@dataclass(frozen=True)
class DeviceGBuffer:
    """A G-buffer on the device, planar: ``buf`` holds ``pad`` values then GPLANES planes
    of height x width (the module docstring gives the plane order). ``fix`` lists the hit
    pixels whose uv frame is degenerate or nearly so: the main kernels skip the
    screen-space fallback (16 neighbour loads and ~50 operations a pixel) and *_fix
    kernels redo these pixels only (a sphere's poles: a few dozen). The list is found on
    first use (a kernel and a read-back on ``runtime``'s queue): only the bump passes read it,
    and the renderer's other G-buffers never wait for it."""

    buf: object
    pad: int
    width: int
    height: int
    dtype: type
    runtime: object = None   # weakref.ref of the runtime that finds ``fix``
    _found: list = field(default_factory=list, repr=False, compare=False)

    @property
    def npix(self) -> int:
        return self.width * self.height

    @property
    def fix(self):
        """int32 device indices of the pixels the *_fix kernels redo, or None."""
        return self._fixes()[0]

    @property
    def nfix(self) -> int:
        return self._fixes()[1]

    def _fixes(self) -> tuple:
        if not self._found:       # two threads may both find it: the same list
            got = _fix_list(self.runtime(), self.buf, self.pad, self.npix, self.dtype)
            if not self._found:
                self._found.append(got)
        return self._found[0]


def _upload_gbuffer(rt: Runtime, gbuffer: GBuffer, real) -> DeviceGBuffer:
    """Each GBuffer field is wrapped without a copy (``device.host_buffer``) and split into
    planes by the deinterleave kernel (2048^2: ~0.1 s against ~0.3 s for NumPy's strided
    copies into a mapped buffer; 8192^2: seconds less)."""
    import pyopencl as cl

    H, W = gbuffer.shape
    pad, npix = _pad(W), H * W
    count = pad + GPLANES * npix
    if count >= 2 ** 31:
        raise fail("gbuffer", "fewer pixels than int32 plane offsets reach", f"{H} x {W} pixels")
    isz = np.dtype(real).itemsize
    buf = cl.Buffer(rt.context, cl.mem_flags.READ_WRITE, size=count * isz)
    cl.enqueue_fill_buffer(rt.queue, buf, real(0), 0, pad * isz)
    k, held = 0, []
    for name in PLANES + ("uv",):
        arr = np.ascontiguousarray(getattr(gbuffer, name), np.float32)
        ch = 1 if arr.ndim == 2 else arr.shape[-1]
        src = device.host_buffer(rt, arr)
        kern = rt.kernel(KERNEL_FILE, f"deinterleave{ch}", _real_option(real) + DEINTERLEAVE)
        device.enqueue(rt, kern, (src, np.int32(npix), np.int32(pad + k * npix), buf),
                       (npix, 1), 4 * GROUP)
        held.append((src, arr))
        k += ch
        if len(held) > 2:                      # bound the wrapped sources in flight
            rt.queue.finish()
            held.clear()
    rt.queue.finish()                          # the wrapped sources read: let them go
    del held
    return DeviceGBuffer(buf, pad, W, H, real, weakref.ref(rt))


def _fix_list(rt: Runtime, buf, pad: int, npix: int, real):
    """(device int32 indices or None, count) of the hit pixels of the device G-buffer
    ``buf`` whose uv frame is degenerate (``DeviceGBuffer.fix``)."""
    flags = rt.empty(npix)
    kern = rt.kernel(KERNEL_FILE, "bump_fallback_flags", _real_option(real) + FLAGS)
    device.enqueue(rt, kern, (buf, np.int32(pad), np.int32(npix), flags), (npix, 1), 4 * GROUP)
    idx = np.flatnonzero(rt.from_device(flags, (npix,), np.int8)).astype(np.int32)
    return (rt.to_device(idx) if idx.size else None), int(idx.size)


def new_planes(rt: Runtime, shape):
    """(buffer, pad): a float32 device G-buffer of ``shape`` (H, W) for a kernel to fill in
    place (the attribute kernel's GB_DEVICE build), its leading ``pad`` values zeroed;
    ``adopt`` then makes it a GBuffer's device copy."""
    import pyopencl as cl

    H, W = (int(v) for v in shape)
    pad, npix = _pad(W), H * W
    if pad + GPLANES * npix >= 2 ** 31:
        raise fail("gbuffer", "fewer pixels than int32 plane offsets reach", f"{H} x {W} pixels")
    buf = cl.Buffer(rt.context, cl.mem_flags.READ_WRITE, size=(pad + GPLANES * npix) * 4)
    cl.enqueue_fill_buffer(rt.queue, buf, np.float32(0), 0, pad * 4)
    return buf, pad


def adopt(rt: Runtime, gbuffer: GBuffer, buf, pad: int) -> DeviceGBuffer:
    """``buf`` (``new_planes``, filled with ``gbuffer``'s own values by a kernel) as the
    float32 device copy that ``device_gbuffer(rt, gbuffer)`` returns: no upload."""
    H, W = gbuffer.shape
    dg = DeviceGBuffer(buf, pad, W, H, np.float32, weakref.ref(rt))
    return device.cached(rt, gbuffer, "gbuffer_device.float32", lambda: dg)


def device_gbuffer(rt: Runtime, gbuffer: GBuffer, dtype=np.float32) -> DeviceGBuffer:
    """``gbuffer`` on ``rt``'s device in the kernels' planar layout, uploaded once per
    (runtime, G-buffer object, dtype) and reused while the GBuffer lives and stays among
    the recently used (``cltex.device.cached``: its entry and byte limits): a GBuffer is
    frozen and its arrays are read-only (memory changed behind its back, through another
    view of an array it was built from, is not seen)."""
    real = np.dtype(dtype).type
    return device.cached(rt, gbuffer, f"gbuffer_device.{np.dtype(real).name}",
                         lambda: _upload_gbuffer(rt, gbuffer, real))


def run_fix(rt: Runtime, kern, dg: DeviceGBuffer, *args) -> None:
    """Enqueue a *_fix kernel over dg's listed pixels: ``args`` are its arguments before
    the index buffer, then the output."""
    if not dg.nfix:
        return
    *head, out = args
    device.enqueue(rt, kern, (*head, dg.fix, out), (dg.nfix, 1), GROUP)


def texture_buffer(rt: Runtime, height, strength: float | None = None):
    """(device buffer, (H, W) float32 texture) for a height array, checked
    (``check_height_span``; with ``strength``, also ``check_slope``).

    Read-only arrays (nobody can change them in place: ``device.read_only``) are uploaded
    once per runtime and reused while the array lives (``device.cached``); writable ones
    are wrapped per call without a copy (``device.host_buffer``): hashing them to detect
    changes costs more than that (measured 8 ms for crc32 of 8 MB against 3 ms to upload).
    Hold the texture until the queue is done with the buffer."""
    if isinstance(height, np.ndarray) and device.read_only(height):
        def upload():
            tex, span = check_height_span(height)
            return rt.to_device(tex), tex, span

        buf, tex, span = device.cached(rt, height, "gbuffer_device.texture", upload,
                                       4 * height.size)
    else:
        tex, span = check_height_span(height)
        # a read-only view of writable memory is copied: it may change behind our back
        buf = rt.to_device(tex) if not tex.flags.writeable else device.host_buffer(rt, tex)
    if strength is not None:
        check_slope(strength, span, max(tex.shape))
    return buf, tex
