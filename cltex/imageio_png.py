"""cltex's own PNG encoder (``cltex.imageio`` writes PNGs through it): 8- and 16-bit gray,
RGB and RGBA, one zlib stream at ``PNG_COMPRESS_LEVEL``; whole images (``png_bytes``) or
rows as they are made, compressed on a thread of their own (``PngStream``)."""

from __future__ import annotations

import numpy as np

from . import checks

# zlib level for PNG output: 1 encodes a 1024x1024 RGB image in 60 ms against 180 ms at
# Pillow's default 6, for files about 15% larger (measured on the default render)
PNG_COMPRESS_LEVEL = 1

__all__ = ["PNG_COMPRESS_LEVEL", "PngStream", "png_bytes"]


def _png_rows(q: np.ndarray, prev) -> np.ndarray:
    """The filtered scanlines of rows ``q`` (n, W[, C]) of levels: filter type 2 (Up: each
    byte minus the one above it, ``prev`` the last row before these, None at the top) for
    8-bit images, 0 (none) for 16-bit ones. (n, 1 + W C bytes) uint8."""
    h = q.shape[0]
    rows = q.astype(">u2" if q.dtype.itemsize == 2 else np.uint8, copy=False).reshape(h, -1)
    rows = rows.view(np.uint8)
    raw = np.empty((h, 1 + rows.shape[1]), np.uint8)
    if q.dtype.itemsize == 2:
        raw[:, 0] = 0
        raw[:, 1:] = rows
        return raw
    raw[:, 0] = 2
    np.subtract(rows[1:], rows[:-1], out=raw[1:, 1:])
    if prev is None:
        raw[0, 1:] = rows[0]
    else:
        np.subtract(rows[0], np.asarray(prev).reshape(-1).view(np.uint8), out=raw[0, 1:])
    return raw


def _png_chunk(tag: bytes, data: bytes) -> bytes:
    import struct
    import zlib

    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


def _png_header(w: int, h: int, c: int, bits: int) -> bytes:
    import struct

    color_type = {1: 0, 3: 2, 4: 6}[c]
    return b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bits, color_type, 0, 0, 0))


def png_bytes(q: np.ndarray) -> bytes:
    """A PNG of uint8 (H, W), (H, W, 3) or (H, W, 4) levels, or uint16 (H, W, 3|4): gray, RGB
    or RGBA, one zlib stream at PNG_COMPRESS_LEVEL. 8-bit rows use filter type 2 (Up) and
    16-bit ones type 0 (none). Pillow picks a filter per row by trying them, which costs
    more than it saves at this level; Up alone, measured on baked maps: a 4096 x 2048
    normal map 0.61 s and 8.6 MB against 1.10 s and 15.0 MB unfiltered, an 8192 x 4096
    albedo 0.59 s and 4.6 MB against 0.60 s and 6.1 MB. (Unfiltered against Pillow: a
    2048 x 1024 RGB sky 24 ms and 110 kB against 57 ms and 132 kB, a marble 85 ms and
    1.48 MB against 217 ms and 1.37 MB.)"""
    import zlib

    h, w = q.shape[:2]
    c = q.shape[2] if q.ndim == 3 else 1
    raw = _png_rows(q, None)
    return _png_header(w, h, c, 8 * q.dtype.itemsize) \
        + _png_chunk(b"IDAT", zlib.compress(raw.data, PNG_COMPRESS_LEVEL)) + _png_chunk(b"IEND", b"")


class PngStream:
    """An 8- or 16-bit PNG encoded while its rows are being made: ``add(rows)`` takes the
    next rows, top to bottom ((n, W[, C]) levels, as ``png_bytes`` takes the whole image;
    they must not change afterwards), and hands filtering and compression to one worker
    thread (zlib and NumPy release the GIL, so it runs beside the caller's own work);
    ``data()`` waits and returns the file's bytes, the same file ``png_bytes`` makes of
    the whole image but for zlib's block boundaries. ``imageio.write_image`` writes one."""

    def __init__(self, width: int, height: int, channels: int = 3, dtype=np.uint8):
        import zlib
        from concurrent.futures import ThreadPoolExecutor

        self.width, self.height, self.channels = int(width), int(height), int(channels)
        self.dtype = np.dtype(dtype)
        self._rows, self._prev, self._parts, self._jobs = 0, None, [], []
        self._z = zlib.compressobj(PNG_COMPRESS_LEVEL)
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="cltex-png")

    def _encode(self, q, prev):
        self._parts.append(self._z.compress(_png_rows(q, prev).data))

    def add(self, rows) -> None:
        q = np.asarray(rows)
        shape = (self.width,) + ((self.channels,) if self.channels > 1 else ())
        if q.shape[1:] != shape or q.dtype != self.dtype or self._rows + len(q) > self.height:
            raise checks.fail("rows", f"{self.dtype.name} rows of shape (n, {', '.join(map(str, shape))}) "
                              f"within {self.height} rows", f"{q.dtype} {q.shape} after {self._rows} rows")
        if len(q):
            self._jobs.append(self._pool.submit(self._encode, q, self._prev))
            self._prev, self._rows = q[-1], self._rows + len(q)

    def data(self) -> bytes:
        try:
            for job in self._jobs:
                job.result()
        finally:
            self._pool.shutdown(wait=True)
        if self._rows != self.height:
            raise checks.fail("rows", f"{self.height} rows", f"{self._rows}")
        idat = b"".join(self._parts) + self._z.flush()
        self._parts.clear()
        return _png_header(self.width, self.height, self.channels, 8 * self.dtype.itemsize) \
            + _png_chunk(b"IDAT", idat) + _png_chunk(b"IEND", b"")
