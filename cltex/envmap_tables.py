"""Geometry tables of the environment kernels: which texels the seamless ring around each
cube face copies (``ring_index`` on the host, ``ring_entries`` on the device), the padded
cube itself on the host (``pad_cube``), the destination grids of conversions and the
lat-long trigonometry tables.

They depend only on sizes, so they are cached by value: host tables in a bounded
``functools`` cache, device tables per runtime (``Runtime.cached``; each is O(N) bytes for
a face size N, or O(W + H) for a grid). Seamless addressing is
``envmap_reference.seamless_texel`` (ARB_seamless_cube_map, docs/conventions.md section 2).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import device
from . import envmap_reference as ref
from .runtime import Runtime


@lru_cache(maxsize=16)
def ring_index(n: int):
    """The gather tables of ``pad_cube`` for face size ``n``, read-only arrays:
    (dst, src, cdst, three) = destination flat indices into a (6, N + 2, N + 2) face stack
    for the edge texels of the ring, their source flat indices into (6, N, N), the
    destinations of the 24 ring corners and, (3, 24), the three source indices each
    corner averages. Destinations ascending. O(N) work: only the 6 (4 N + 4) ring texels
    are enumerated."""
    k = np.arange(-1, n + 1)
    inner = np.arange(n)
    i1 = np.concatenate([k, k, np.full(n, -1), np.full(n, n)])     # top, bottom, left, right
    j1 = np.concatenate([np.full(n + 2, -1), np.full(n + 2, n), inner, inner])
    f = np.repeat(np.arange(6), len(i1))
    i, j = np.tile(i1, 6), np.tile(j1, 6)
    order = np.argsort((f * (n + 2) + j + 1) * (n + 2) + i + 1)
    f, i, j = f[order], i[order], j[order]
    f2, i2, j2, corner = ref.seamless_texel(f, i, j, n)
    dst = (f * (n + 2) + j + 1) * (n + 2) + i + 1
    src = (f2 * n + j2) * n + i2
    ci, cj = np.clip(i, 0, n - 1), np.clip(j, 0, n - 1)
    three = []
    for ii, jj in ((ci, cj), (i, cj), (ci, j)):
        g, a, b, _ = ref.seamless_texel(f[corner], ii[corner], jj[corner], n)
        three.append((g * n + b) * n + a)
    out = (dst[~corner], src[~corner], dst[corner], np.stack(three))
    for a in out:
        a.setflags(write=False)     # shared by every caller
    return out


def pad_cube(data: np.ndarray) -> np.ndarray:
    """(C, 6, N, N) -> (C, 6, N + 2, N + 2) with a one-texel border ring per face holding
    the ARB_seamless_cube_map neighbours (``envmap_reference.seamless_texel``); each ring
    corner is the mean of the three texels that meet at that cube corner. The kernels
    read the seamless 2x2 footprint from it directly."""
    c, _, n, _ = data.shape
    out = device.aligned_empty((c, 6, n + 2, n + 2), np.float32)
    out[:, :, 1:-1, 1:-1] = data
    dst, src, cdst, three = ring_index(n)
    flat = data.reshape(c, -1)
    o = out.reshape(c, -1)
    o[:, dst] = flat[:, src]
    o[:, cdst] = (flat[:, three[0]] + flat[:, three[1]] + flat[:, three[2]]) / np.float32(3)
    return out


def ring_sources(n: int, p: np.ndarray):
    """(three source indices (M, 3), corner flags (M,) int32) of padded texels ``p``
    (ring or interior) of face size ``n``: an interior texel or an edge texel repeats its
    one source three times, a corner lists the three it averages."""
    dst, src, cdst, three = ring_index(n)
    np2 = n + 2
    f, rest = np.divmod(p, np2 * np2)
    jj, ii = np.divmod(rest, np2)
    s3 = np.repeat(((f * n + jj - 1) * n + ii - 1)[:, None], 3, axis=1)
    on_ring = (ii == 0) | (ii == np2 - 1) | (jj == 0) | (jj == np2 - 1)
    at = np.minimum(np.searchsorted(dst, p), len(dst) - 1)
    edge = on_ring & (dst[at] == p)
    s3[edge] = src[at[edge], None]
    cat = np.minimum(np.searchsorted(cdst, p), len(cdst) - 1)
    corner = on_ring & (cdst[cat] == p)
    s3[corner] = three[:, cat[corner]].T
    return s3, corner.astype(np.int32)


def ring_entries(rt: Runtime, n: int, pairs: bool):
    """(device table, entry count) for the ``envmap_pack_ring`` kernel: 8 int32 per padded
    texel to write (kernels/envmap.cl): its flat index d, its three sources, its right
    neighbour's three, and flags (bit 0: d is a corner, bit 1: its right neighbour is).
    The ring of every face, and column N - 1 too when ``pairs`` (half storage with an odd
    channel count packs each texel with its right neighbour). Cached per runtime and
    (n, pairs)."""
    def make():
        dst, _, cdst, _ = ring_index(n)
        np2 = n + 2
        rows = np.concatenate([dst, cdst])
        if pairs:
            last = (np.arange(6)[:, None] * np2 + np.arange(n) + 1) * np2 + n
            rows = np.concatenate([rows, last.ravel()])
        right = np.minimum(rows + 1, 6 * np2 * np2 - 1)
        (s_self, c_self), (s_right, c_right) = ring_sources(n, rows), ring_sources(n, right)
        ent = np.empty((len(rows), 8), np.int32)
        ent[:, 0] = rows
        ent[:, 1:4] = s_self
        ent[:, 4:7] = s_right
        ent[:, 7] = c_self | (c_right << 1)
        return rt.to_device(ent), len(rows)
    return rt.cached(("cltex.envmap", "ring", int(n), bool(pairs)), make)


def destination_grid(to: str, size: int) -> tuple[int, int, int]:
    """(width, height, planes) of the grid that ``convert(env, to, size)`` writes: a cube
    (size, size, 6), a lat-long (2 size, size, 1), a disc map (size, size, 1)."""
    return {"cube": (size, size, 6), "latlong": (2 * size, size, 1)}.get(to, (size, size, 1))


def trig_tables(rt: Runtime, w: int, h: int, k: int):
    """Device tables of a lat-long destination of w x h texels with k x k subsamples each:
    (lon, lat), lon holding the sines then the cosines of the longitude 2 pi (u - 1/2) of
    the w k subsample columns, lat those of the latitude pi (1/2 - v) of the h k rows
    (float64 on the host, then float32). Cached per runtime and size."""
    def make():
        u = (np.arange(w * k) + 0.5) / (w * k)
        v = (np.arange(h * k) + 0.5) / (h * k)
        lon = 2 * np.pi * (u - 0.5)
        lat = np.pi * (0.5 - v)
        return (rt.to_device(np.concatenate([np.sin(lon), np.cos(lon)]).astype(np.float32)),
                rt.to_device(np.concatenate([np.sin(lat), np.cos(lat)]).astype(np.float32)))
    return rt.cached(("cltex.envmap", "trig", int(w), int(h), int(k)), make)


def dummy_buffer(rt: Runtime):
    """A small device buffer (4 float32 zeros) for kernel arguments a variant ignores."""
    return rt.cached(("cltex.envmap", "dummy"), lambda: rt.to_device(np.zeros(4, np.float32)))
