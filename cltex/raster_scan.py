"""Coverage and z-test of screen triangles in NumPy: the scan of the visibility phase.

Edge functions E_k(p) = (b - a) x (p - a) for edge a -> b opposite vertex k are evaluated
from the lexicographically smaller endpoint, so the two triangles of a shared edge get
exactly opposite values; a pixel centre is inside when every E_k > 0, or E_k == 0 on a
"top-left" edge (an antisymmetric tie rule: a pixel centre on a shared edge belongs to
exactly one side). Narrow triangles test every pixel of their bounding box, column offset
by column offset over all their rows at once; wide ones (``SPAN_WIDTH`` pixels or more)
solve each row for its inside span [L, R] and test only its ends: the rounded E_k is
monotone along a row, so the span holds exactly the pixels that pass the test.

Z-test: per pixel the smallest key (np.minimum.at), ties to the lowest triangle index, in
batches of about ``CHUNK`` candidates (which bound the memory).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

CHUNK = 1 << 16  # candidate (triangle, pixel) pairs per pass: ~12 MB of temporaries, which
                 # stay in cache and are not fresh pages (1 << 21: 0.4 GB of them; the
                 # 1024^2 render 0.96x its whole-process time with 1 << 16, 20 rounds)
SPAN_WIDTH = 8   # triangles whose bounding box is this many pixels wide are scanned by spans

__all__ = ["CHUNK", "SPAN_WIDTH", "scan", "lambda_coeffs", "origins"]


def lambda_coeffs(sx, sy):
    """Affine screen barycentrics of triangles (T, 3) corners: returns (T, 3, 3) with
    l_k(x, y) = c[:, 0, k] x + c[:, 1, k] y + c[:, 2, k] (edge k from corner k+1 to k+2);
    non-finite for zero-area triangles (``scan`` drops those)."""
    a, b = [1, 2, 0], [2, 0, 1]
    ex, ey = sx[:, b] - sx[:, a], sy[:, b] - sy[:, a]
    with np.errstate(divide="ignore", invalid="ignore"):
        A = (ex[:, 0] * (sy[:, 0] - sy[:, 1]) - ey[:, 0] * (sx[:, 0] - sx[:, 1]))[:, None]
        return np.stack([-ey / A, ex / A, (ey * sx[:, a] - ex * sy[:, a]) / A], 1)


def _min3(a):
    """Row minima of a (T, 3) array (np.minimum over columns: a reduction over an axis of
    3 costs several times more in NumPy); NaN propagates as in a.min(1)."""
    return np.minimum(np.minimum(a[:, 0], a[:, 1]), a[:, 2])


def _max3(a):
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])


def origins(sx, sy, w, h):
    """(ox, oy) (T,) int64: each triangle's origin pixel, the floor of its smallest screen
    coordinates clamped into the image (the attribute kernel's coefficients are relative
    to it, so float32 keeps their precision)."""
    with np.errstate(invalid="ignore"):
        ox = np.floor(np.clip(np.nan_to_num(_min3(sx)), 0, w - 1)).astype(np.int64)
        oy = np.floor(np.clip(np.nan_to_num(_min3(sy)), 0, h - 1)).astype(np.int64)
    return ox, oy


# E >= 0 is E > -5e-324 (the negative number nearest 0; -0.0 == 0): a tie edge is one
# comparison against this threshold, any other edge against 0
_TIE = -np.nextafter(0.0, 1.0)


def _inside(A, BC, thr, j):
    """The coverage test of one edge at columns j of a row: E = A (j + 1/2) + BC > 0, or
    >= 0 on a tie edge (``thr`` 0 or _TIE), BC = B (i + 1/2) + C the row's constant. One
    formula on every path, so that the bounding-box and span scans agree bit for bit; the
    two triangles of a shared edge have exactly negated A, B, C, so their rounded E are
    negated too."""
    return A * (j + 0.5) + BC > thr


def _first(test, lo, hi):
    """Per row the first column j in [lo, hi] where ``test(j, rows)`` holds (monotone:
    false then true), hi if none before it: a vectorised bisection."""
    lo, hi = lo.copy(), hi.copy()
    while True:
        act = np.flatnonzero(lo < hi)
        if not len(act):
            return lo
        mid = (lo[act] + hi[act]) // 2
        m = test(mid, act)
        hi[act[m]] = mid[m]
        lo[act[~m]] = mid[~m] + 1


def _edge_start(a, bc, t, lo, hi, flip):
    """Per row the first column in [lo, hi] (hi: none) where the edge test holds (flip
    False: inside, A > 0) or fails (flip True: A < 0). The root of E is a guess, checked
    there and one column before; wrong guesses are found again by bisection."""
    with np.errstate(all="ignore"):
        js = -bc / a - 0.5
    js = np.where(np.isnan(js), lo, js)
    b = np.floor(np.clip(js, lo - 1, hi - 1)).astype(np.int64) + 1

    def g(j, s):
        return _inside(a[s], bc[s], t[s], j) != flip

    every = slice(None)
    ok = ((b >= hi) | g(b, every)) & ((b <= lo) | ~g(b - 1, every))
    bad = np.flatnonzero(~ok)
    if len(bad):
        b[bad] = _first(lambda j, s: g(j, bad[s]), lo[bad], hi[bad])
    return b


def _spans(A3, BC3, tie3, x0, x1):
    """Inside columns [L, R] (L > R: none) of rows with edge coefficients (3, R) each,
    within their bounding boxes [x0, x1]. Rounded E is monotone along a row (each rounded
    operation is), so per edge ``_edge_start`` finds where its inside begins (A > 0) or
    ends (A < 0). Edges with A = 0 (and NaN coefficients: never inside) are constant
    along the row."""
    L, R = x0.copy(), x1.copy()
    for A, BC, tf in zip(A3, BC3, tie3):
        pos, neg = A > 0, A < 0
        flat = np.flatnonzero(~(pos | neg))
        if len(flat):
            out = ~_inside(A[flat], BC[flat], tf[flat], x0[flat])
            L[flat[out]] = x1[flat[out]] + 1
        for rows, flip in ((np.flatnonzero(pos), False), (np.flatnonzero(neg), True)):
            if not len(rows):
                continue
            b = _edge_start(A[rows], BC[rows], tf[rows], x0[rows], x1[rows] + 1, flip)
            if flip:
                R[rows] = np.minimum(R[rows], b - 1)
            else:
                L[rows] = np.maximum(L[rows], b)
    return L, R


def _rows(tri, nrow, r0, r1):
    """Rows r0..r1 - 1 of the row list of triangles ``tri`` (nrow[k] rows each, in order):
    (triangle per row, row index within its triangle)."""
    end = np.cumsum(nrow)
    start = end - nrow
    t0 = int(np.searchsorted(end, r0, "right"))
    t1 = int(np.searchsorted(start, r1, "left"))
    cnt = np.minimum(end[t0:t1], r1) - np.maximum(start[t0:t1], r0)
    k = np.repeat(np.arange(t0, t1), cnt)
    return tri[k], np.arange(r0, r1) - start[k]


# ---------------------------------------------------------------------------- the scan

@dataclass(frozen=True, eq=False)
class _Edges:
    """Per kept triangle (index into ``tid``): bounding box [x0, x1] x [y0, y1], edge
    coefficients (3 edges, T') with E = EA x + EB y + EC, tie thresholds, and the z-test
    key K0 x + K1 y + K2 (K (3, T'))."""

    tid: np.ndarray
    x0: np.ndarray
    x1: np.ndarray
    y0: np.ndarray
    y1: np.ndarray
    EA: np.ndarray
    EB: np.ndarray
    EC: np.ndarray
    tie: np.ndarray
    K: np.ndarray

    def row_setup(self, tt, r):
        """Rows r of triangles tt: (image row i, edge constants BC (3, n), K0, key at x=0)."""
        i = self.y0[tt] + r
        py = i + 0.5
        BC = self.EB[:, tt] * py + self.EC[:, tt]
        return i, BC, self.K[0, tt], self.K[1, tt] * py + self.K[2, tt]


def _edges(sx, sy, width, height, depth, row0=0):
    """The ``_Edges`` of the triangles with non-zero finite area that touch the image
    (rows row0 .. row0 + height - 1; None if there are none)."""
    area = (sx[:, 1] - sx[:, 0]) * (sy[:, 2] - sy[:, 0]) - (sx[:, 2] - sx[:, 0]) * (sy[:, 1] - sy[:, 0])
    with np.errstate(invalid="ignore"):
        x0 = np.ceil(np.clip(_min3(sx) - 0.5, -1, width)).astype(np.int64)
        x1 = np.floor(np.clip(_max3(sx) - 0.5, -1, width)).astype(np.int64)
        y0 = np.ceil(np.clip(_min3(sy) - 0.5, row0 - 1, row0 + height)).astype(np.int64)
        y1 = np.floor(np.clip(_max3(sy) - 0.5, row0 - 1, row0 + height)).astype(np.int64)
    x0, y0 = np.maximum(x0, 0), np.maximum(y0, row0)
    x1, y1 = np.minimum(x1, width - 1), np.minimum(y1, row0 + height - 1)
    ok = (area != 0) & np.isfinite(area) & (x1 >= x0) & (y1 >= y0)
    tid = np.flatnonzero(ok)
    if not len(tid):
        return None
    X, Y = sx[tid], sy[tid]
    orient = np.sign(area[tid])[:, None]
    # edge k runs from corner k+1 to k+2; E = (b - a) x (p - a) written from the
    # lexicographically smaller endpoint c: E = s (d_x (y - c_y) - d_y (x - c_x)), an
    # affine form whose coefficients are exact negatives for the two triangles of a
    # shared edge (so are the rounded values: round-to-nearest is symmetric)
    ea, eb = [1, 2, 0], [2, 0, 1]
    ax, ay, bx, by = X[:, ea], Y[:, ea], X[:, eb], Y[:, eb]
    fwd = (ax < bx) | ((ax == bx) & (ay < by))
    cx, cy = np.where(fwd, ax, bx), np.where(fwd, ay, by)
    ddx, ddy = np.where(fwd, bx - ax, ax - bx), np.where(fwd, by - ay, ay - by)
    s = np.where(fwd, 1.0, -1.0) * orient  # orient: inside is E > 0 for either winding
    odx, ody = (bx - ax) * orient, (by - ay) * orient
    tie = (ody < 0) | ((ody == 0) & (odx > 0))  # antisymmetric: exactly one side wins
    tie = np.where(tie, _TIE, 0.0)  # the threshold of _inside
    EA, EB, EC = (np.ascontiguousarray(a.T) for a in (-s * ddy, s * ddx, s * (ddy * cx - ddx * cy)))
    K = np.zeros((3, len(tid))) if depth is None else np.ascontiguousarray(depth[tid].T)
    return _Edges(tid, x0[tid], x1[tid], y0[tid], y1[tid], EA, EB, EC,
                  np.ascontiguousarray(tie.T), K)


TID_BITS = 24               # a packed z-test key: the depth's top 64 - TID_BITS bits, then t
_TID_MASK = np.int64((1 << TID_BITS) - 1)


def _packed_keys(key: np.ndarray, t: np.ndarray) -> np.ndarray:
    """int64 keys ordered as (key, t): the float64 key's bits made order-preserving as a
    signed integer (negative floats: all bits but the sign flipped), its low TID_BITS
    bits replaced by t (int64, < 2^TID_BITS). Truncation keeps the order (a < b gives packed a <= packed b):
    keys equal in their top 40 bits (a relative 4e-9) tie, and the lower t wins, as an
    exact tie does."""
    b = np.ascontiguousarray(key, np.float64).view(np.int64)
    flip = b >> 63                                 # arithmetic: all ones where negative
    flip &= np.int64(0x7FFFFFFFFFFFFFFF)
    b = np.bitwise_xor(b, flip, out=flip)          # signed order of the floats' order
    b &= ~np.int64((1 << TID_BITS) - 1)
    b |= t
    return b


class _ZBuffer:
    """The z-test over batches of about ``chunk`` candidates (triangle index into
    ``tid``, pixel, key); state carried in the buffers, so batches may come in any order.

    With fewer than 2^TID_BITS triangles (every mesh this side of 16M) one packed key per
    candidate (``_packed_keys``): a single ``minimum.at`` finds the nearest and, among
    ties, the lowest triangle; otherwise the depth, then the lowest index among the
    nearest, in separate passes."""

    def __init__(self, tid, HW, chunk, count):
        self.tid, self.HW, self.chunk = tid, HW, chunk
        self.cover = np.zeros(HW, np.int64) if count else None
        self.packed = len(tid) < (1 << TID_BITS)     # index 2^TID_BITS - 1: no winner
        self.none = np.iinfo(np.int64).max
        if self.packed:
            self.zkey = np.full(HW, self.none, np.int64)
        else:
            self._winner = np.full(HW, -1, np.int64)
            self.zbuf = np.full(HW, np.inf)
            self.big = np.iinfo(np.int64).max
            self.tbuf = np.full(HW, self.big, np.int64)
        self.pending = []
        self.first = True

    def winner(self) -> np.ndarray:
        """(HW,) int64: the winning triangle per pixel, -1 where none covers it. The last
        call: the packed keys' memory becomes the result's."""
        if not self.packed:
            return self._winner
        # the packed index of an untouched pixel is all ones (2^TID_BITS - 1 >= len(tid)):
        # clipped to len(tid), it reads the table's appended -1 (three passes, no masks)
        idx = np.bitwise_and(self.zkey, _TID_MASK, out=self.zkey)
        self.zkey = None
        np.minimum(idx, len(self.tid), out=idx)
        return np.append(self.tid, -1).take(idx, out=idx, mode="clip")   # unbuffered

    def add(self, t=None, pix=None, key=None, flush=False):
        pending = self.pending
        if t is not None:
            pending.append((t, pix, key))
        if not pending or (sum(len(p[0]) for p in pending) < self.chunk and not flush):
            return
        if len(pending) == 1:
            t, pix, key = pending[0]
        else:
            t, pix, key = (np.concatenate([p[k] for p in pending]) for k in range(3))
        pending.clear()
        if self.cover is not None:
            self.cover[:] += np.bincount(pix, minlength=self.HW)
        if self.packed:
            np.minimum.at(self.zkey, pix, _packed_keys(key, t.astype(np.int64, copy=False)))
            return
        tid, zbuf, tbuf, winner = self.tid, self.zbuf, self.tbuf, self._winner
        if self.first:  # empty z-buffer: no earlier winner to beat or reset
            self.first = False
            np.minimum.at(zbuf, pix, key)
            keep = np.flatnonzero(key == zbuf[pix])
            kp = pix[keep]
            np.minimum.at(tbuf, kp, tid[t[keep]])  # ties: the lowest triangle index
            winner[kp] = tbuf[kp]
            return
        before = zbuf[pix]
        np.minimum.at(zbuf, pix, key)
        keep = key == zbuf[pix]
        tbuf[pix[keep & (key < before)]] = self.big
        np.minimum.at(tbuf, pix[keep], tid[t[keep]])
        win = keep & (tbuf[pix] == tid[t])
        winner[pix[win]] = tid[t[win]]


def _scan_narrow(e: _Edges, small, width, zb: _ZBuffer, chunk, span, tick, row0=0):
    """Triangles ``small`` (narrower than the span width), widest first: per column offset
    dj of their bounding boxes, the rows wider than dj are a prefix of the row list, tested
    as whole arrays. Returns the number of candidates tested."""
    clock = time.perf_counter
    ncand = 0
    bw = e.x1 - e.x0 + 1
    nrow = e.y1 - e.y0 + 1
    small = small[np.argsort(-bw[small], kind="stable")]
    total = int(nrow[small].sum())
    step = max(chunk // span, 1)  # rows narrower than ``span``: at most ``chunk`` pixels
    for r0 in range(0, total, step):
        c0 = clock()
        tt, r = _rows(small, nrow[small], r0, min(r0 + step, total))
        i, BC, K0, KB = e.row_setup(tt, r)
        A, tf, xs, wv = e.EA[:, tt], e.tie[:, tt], e.x0[tt], bw[tt]
        base = (i - row0) * width
        c1 = clock()
        parts = []
        for dj in range(int(wv[0])):
            n = int(np.searchsorted(-wv, -dj, "left"))  # rows with width > dj
            j = xs[:n] + dj
            px = j + 0.5
            m = A[0, :n] * px + BC[0, :n] > tf[0, :n]  # _inside, edge by edge
            m &= A[1, :n] * px + BC[1, :n] > tf[1, :n]
            m &= A[2, :n] * px + BC[2, :n] > tf[2, :n]
            sel = np.flatnonzero(m)
            parts.append((sel, base[sel] + j[sel], K0[sel] * px[sel] + KB[sel]))
            ncand += n
        sel = np.concatenate([p[0] for p in parts])
        pix = np.concatenate([p[1] for p in parts])
        key = np.concatenate([p[2] for p in parts])
        c2 = clock()
        zb.add(tt[sel], pix, key)
        tick["candidates_s"] += c1 - c0
        tick["edge_test_s"] += c2 - c1
        tick["z_resolve_s"] += clock() - c2
    return ncand


def _scan_wide(e: _Edges, wide, width, zb: _ZBuffer, chunk, tick, row0=0):
    """Triangles ``wide``: per row the inside span (``_spans``), in chunks of rows whose
    bounding-box widths add up to ``chunk`` pixels at most (or one row). Returns the
    number of candidates (span pixels)."""
    clock = time.perf_counter
    ncand = 0
    bww, nrw = (e.x1 - e.x0 + 1)[wide], (e.y1 - e.y0 + 1)[wide]
    end = np.cumsum(bww * nrw)
    start = end - bww * nrw
    total = int(end[-1]) if len(end) else 0
    for k0 in range(0, total, chunk):
        c0 = clock()
        k1 = min(k0 + chunk, total)
        t0 = int(np.searchsorted(end, k0, "right"))
        t1 = int(np.searchsorted(start, k1, "left"))
        st, wv = start[t0:t1], bww[t0:t1]
        r_lo = np.maximum(-((st - k0) // wv), 0)       # rows whose first pixel is in [k0, k1)
        r_hi = np.minimum(-((st - k1) // wv), nrw[t0:t1])
        cnt = np.maximum(r_hi - r_lo, 0)
        tt = wide[np.repeat(np.arange(t0, t1), cnt)]
        r = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt - r_lo, cnt)
        i, BC, K0, KB = e.row_setup(tt, r)
        L, R = _spans(e.EA[:, tt], BC, e.tie[:, tt], e.x0[tt], e.x1[tt])
        c1 = clock()
        # each row's values repeated over its span (no gathers): column j = L + k for the
        # k-th pixel of a row, the same key arithmetic as per pixel, K0 (j + 1/2) + KB
        m = np.maximum(R - L + 1, 0)
        n = int(m.sum())
        j = np.repeat(L - (np.cumsum(m) - m), m)
        j += np.arange(n)
        key = j + 0.5
        key *= np.repeat(K0, m)
        key += np.repeat(KB, m)
        pix = np.repeat((i - row0) * width, m)
        pix += j
        c2 = clock()
        zb.add(np.repeat(tt, m), pix, key)
        tick["edge_test_s"] += c1 - c0
        tick["candidates_s"] += c2 - c1
        tick["z_resolve_s"] += clock() - c2
        ncand += n
    return ncand


def scan(sx, sy, width, height, *, depth=None, chunk=CHUNK, count=False, stats=None,
         span_width=None, row0=0):
    """Z-buffered coverage of screen triangles (steps 2 and 3 of the module docstring).

    sx, sy : (T, 3) screen coordinates in pixels (x right, y down)
    depth  : (T, 3) affine coefficients (x, y, 1) of the z-test key, smaller wins (None:
             all 0, ties to the lowest index)
    count  : also count the triangles covering each pixel
    stats  : if a dict, seconds per stage and the candidate count are added to it
    span_width : bounding-box width from which rows are scanned by spans (default
             ``SPAN_WIDTH``; both scans give the same pixels)
    row0   : the image is rows row0 .. row0 + height - 1 of a taller one (a band: the
             same arithmetic as the whole image's scan, bit for bit)

    Returns (winner (H*W,) int64 triangle or -1, coverage count (H*W,) int64 or None).
    """
    HW = width * height
    e = _edges(sx, sy, width, height, depth, row0) if len(sx) else None
    if e is None:
        return np.full(HW, -1, np.int64), (np.zeros(HW, np.int64) if count else None)
    zb = _ZBuffer(e.tid, HW, chunk, count)
    tick = {"candidates_s": 0.0, "edge_test_s": 0.0, "z_resolve_s": 0.0}
    bw = e.x1 - e.x0 + 1
    span = SPAN_WIDTH if span_width is None else span_width
    ncand = _scan_narrow(e, np.flatnonzero(bw < span), width, zb, chunk, span, tick, row0)
    ncand += _scan_wide(e, np.flatnonzero(bw >= span), width, zb, chunk, tick, row0)
    c2 = time.perf_counter()
    zb.add(flush=True)
    tick["z_resolve_s"] += time.perf_counter() - c2
    if stats is not None:
        stats["candidates"] = stats.get("candidates", 0) + ncand
        for k, val in tick.items():
            stats[k] = stats.get(k, 0.0) + val
    return zb.winner(), zb.cover
