"""The main view's output rows (``render.render_scene``): each shaded band of canvas rows
box-averaged (supersampling) and sRGB-encoded into the output array, and the finished
output rows handed, top to bottom, to the caller's ``rows`` callback while later bands
are still being shaded (``cltex render`` compresses its PNG there: the encode overlaps
the last bands instead of following the whole frame)."""

from __future__ import annotations

import threading

import numpy as np

from . import device, raster

__all__ = ["BandOutput", "gbuffer_images"]


class BandOutput:
    """``render._shade``'s sink for the main view: ``self(r0, r1, rgb)`` takes the linear
    RGB ((r1 - r0) W, 3) of canvas rows [r0, r1), box-averages it (``k`` supersampling) and
    sRGB-encodes it (times 2^``exposure``) into its output rows of ``out`` by
    kernels/shade.cl's ``srgb_encode``
    (color.h's curve in float32: within 2e-7 of ``color.linear_to_srgb``), built with the
    options of the per-pixel shading program the render already loads. A uint8 ``out``
    gets 8-bit PNG levels instead (``srgb_encode_unorm8``: ``imageio.to_unorm(x, 8)`` of
    those floats, exactly), so a PNG's rows need no pass on the host.

    ``rows``: if given, ``rows(o0, o1, out[o0:o1])`` is called for each run of finished
    output rows, in order from the top (bands may finish out of order on two threads: a
    band is handed on once every band above it is), on the thread that finished the
    last of them; those rows of ``out`` do not change afterwards."""

    def __init__(self, out: np.ndarray, width: int, k: int, rt, options: tuple, rows=None,
                 exposure: float = 0.0):
        self.out, self.width, self.k, self.rt = out, width, k, rt
        self.gain = np.float32(2.0 ** float(exposure))    # the camera's exposure, EV
        self.options = tuple(options)      # render_prepare.shade_build_options
        self.rows = rows
        self._lock = threading.Lock()
        self._done = {}          # first output row -> end, of bands finished out of order
        self._next = 0           # the first output row not yet handed to ``rows``

    def __call__(self, r0: int, r1: int, rgb: np.ndarray) -> None:
        lin = rgb.reshape(r1 - r0, self.width, 3)
        if self.k > 1:
            lin = raster.downsample(lin, self.k)
        lin = np.ascontiguousarray(lin, np.float32)
        o0, o1 = r0 // self.k, r1 // self.k
        dst = self.out[o0:o1]
        rt = self.rt
        src = device.host_buffer(rt, lin)
        buf = device.host_buffer(rt, dst, write=True)
        name = "srgb_encode_unorm8" if dst.dtype == np.uint8 else "srgb_encode"
        device.enqueue(rt, rt.kernel("shade.cl", name, self.options), (src, buf, self.gain),
                       lin.size, group=64)
        device.read_back(rt, buf, dst)
        if self.rows is not None:
            self._hand_on(o0, o1)

    def _hand_on(self, o0: int, o1: int) -> None:
        with self._lock:            # one caller at a time, rows in order
            self._done[o0] = o1
            start = end = self._next
            while end in self._done:
                end = self._done.pop(end)
            if end > start:
                self._next = end
                self.rows(start, end, self.out[start:end])


def gbuffer_images(aux: dict) -> dict:
    """Viewable images of a render's G-buffer: name -> (H, W[, 3]) float in [0, 1]."""
    gb, normals = aux["gbuffer"], aux["normals"]
    hit = gb.mask > 0.5
    depth = gb.depth
    lo, hi = (float(depth[hit].min()), float(depth[hit].max())) if hit.any() else (0.0, 1.0)
    d = np.where(hit, 1 - (depth - lo) / max(hi - lo, 1e-12), 0.0)
    uv = np.concatenate([np.mod(gb.uv, 1.0), np.zeros(gb.shape + (1,))], -1) * hit[..., None]
    return {"mask": gb.mask, "depth": d, "uv": uv,
            "normal": (gb.normal + 1) / 2 * hit[..., None],
            "bumped_normal": (normals + 1) / 2 * hit[..., None],
            "position": np.clip(gb.position / (2 * max(np.abs(gb.position[hit]).max(), 1e-12)) + 0.5, 0, 1)
            * hit[..., None] if hit.any() else gb.position}
