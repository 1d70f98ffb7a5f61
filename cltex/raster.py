"""Mesh -> G-buffer in NumPy: a vectorised Z-buffered rasteriser, camera view and uv space.

Pixel convention (``cltex.gbuffer``): pixel (i, j) is sampled at its centre; in continuous
screen coordinates (x right, y down, in pixels) the centre is (j + 1/2, i + 1/2).
Perspective (``Camera``): a camera-space point (x_c, y_c, z_c) (right, up, forward) maps to

    x = W/2 (1 + x_c / (z_c tan(fov/2) W/H)),   y = H/2 (1 - y_c / (z_c tan(fov/2))),

the same rays as ``gbuffer.camera_rays``; orthographic (``OrthoCamera``) drops the 1/z_c
and uses the half extents (height/2) W/H and height/2. UV space: x = u W, y = (1 - v) H,
so row 0 is v = 1 (OpenGL textures, top row first).

Algorithm, in two phases (Mitsuba's split of visibility from attributes):

Visibility, NumPy over arrays (chunks of candidates bound the memory):
1. transform to camera space; clip triangles crossing the near plane z_c = near (a clipped
   vertex keeps its barycentric coordinates in the original face); optional back-face cull;
2. edge functions E_k(p) = (b - a) x (p - a) for edge a -> b opposite vertex k, evaluated
   from the lexicographically smaller endpoint so the two triangles of a shared edge get
   exactly opposite values; inside when every E_k > 0, or E_k == 0 on a "top-left" edge
   (an antisymmetric tie rule: a pixel centre on a shared edge belongs to exactly one side).
   Narrow triangles test every pixel of their bounding box, column offset by column
   offset over all their rows at once; wide ones (``SPAN_WIDTH`` pixels or more) solve
   each row for its inside span [L, R] and test only its ends: the rounded E_k is
   monotone along a row, so the span holds exactly the pixels that pass the test;
3. z-test: per pixel the smallest depth 1 / sum(l_k / z_k) (np.minimum.at), ties to the
   lowest triangle index.

Attributes, one OpenCL kernel per G-buffer (kernels/gbuffer.cl) for the winners:
4. perspective-correct barycentrics b_k = (l_k / z_k) / S, S = sum_j l_j / z_j, mapped to
   the original face (affine coefficients per raster triangle, relative to an origin pixel
   of the triangle so float32 keeps their precision); footprint from their derivatives

    db_k/dx = (a_k / z_k - b_k sum_j a_j / z_j) / S,   a_k = dl_k/dx (constant per triangle).

``_attributes`` is the same phase in float64 NumPy: the reference the kernel is tested
against.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .runtime import resolve
from .gbuffer import GBuffer, Camera, _size
from .mesh import Mesh

CHUNK = 1 << 21  # candidate (triangle, pixel) pairs per pass: ~0.4 GB of temporaries
SPAN_WIDTH = 8   # triangles whose bounding box is this many pixels wide are scanned by spans
_KERNEL_FILE = "gbuffer.cl"


@dataclass(frozen=True)
class OrthoCamera:
    """An orthographic camera: looks from ``eye`` towards ``target``, ``up`` roughly up;
    ``height`` is the world-space height of the view (the width follows the aspect)."""

    eye: tuple = (0.0, -3.2, 1.2)
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 0.0, 1.0)
    height: float = 2.5

    def basis(self):
        """(eye, forward, right, up) as float64 unit vectors, as ``Camera.basis``."""
        if not (math.isfinite(float(self.height)) and float(self.height) > 0):
            raise InputError(f"camera.height: expected a positive size, got {self.height!r}")
        return Camera(self.eye, self.target, self.up, 40.0).basis()


@dataclass(frozen=True, eq=False)
class MeshHits:
    """Per-pixel channels the ``GBuffer`` lacks (same (H, W) layout; 0 on a miss). The
    footprint channels (all but ``triangle``) are None when not asked for (``footprint``).

    triangle     : (H, W) int32     face index into ``mesh.faces``, -1 on a miss
    bary         : (H, W, 3) float32  barycentric coordinates of the hit in that face
    face_normal  : (H, W, 3) float32  unit geometric normal of the face
    duv_dx, duv_dy : (H, W, 2) float32  change of uv one pixel right / one pixel down
    dp_dx, dp_dy   : (H, W, 3) float32  change of position one pixel right / down
    """

    triangle: np.ndarray
    bary: np.ndarray
    face_normal: np.ndarray
    duv_dx: np.ndarray
    duv_dy: np.ndarray
    dp_dx: np.ndarray
    dp_dy: np.ndarray


@dataclass(frozen=True, eq=False)
class UVHits(MeshHits):
    """``MeshHits`` of a uv-space G-buffer, plus the island bookkeeping.

    inside  : (H, W) bool   texel centre inside a uv triangle (the margin is not)
    overlap : (H, W) bool   texel covered by two or more triangles (overlapping islands)
    overlap_texels : int    number of such texels
    """

    inside: np.ndarray = None
    overlap: np.ndarray = None
    overlap_texels: int = 0


def pixel_rays(camera, width: int, height: int | None = None):
    """Ray origins and unit directions (H, W, 3) float64 through the pixel centres:
    the eye for ``Camera`` (as ``gbuffer.camera_rays``), the image plane for ``OrthoCamera``."""
    w, h = _size(width, height)
    eye, fwd, right, up = camera.basis()
    if isinstance(camera, OrthoCamera):
        hh = 0.5 * float(camera.height)
        x = ((np.arange(w) + 0.5) / w * 2 - 1) * hh * w / h
        y = (1 - (np.arange(h) + 0.5) / h * 2) * hh
        o = eye + x[None, :, None] * right + y[:, None, None] * up
        return o, np.broadcast_to(fwd, o.shape).copy()
    t = math.tan(math.radians(camera.fov) / 2)
    x = ((np.arange(w) + 0.5) / w * 2 - 1) * t * w / h
    y = (1 - (np.arange(h) + 0.5) / h * 2) * t
    d = fwd + x[None, :, None] * right + y[:, None, None] * up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.broadcast_to(eye, d.shape).copy(), d


# ------------------------------------------------------------------------------ clipping

def _clip_near(zc, near):
    """Clip triangles against z >= near. zc: (F, 3) camera depths of the corners.
    Returns (face (T,), weights (T - K, 3, 3), K): the first K raster triangles are the
    unclipped faces themselves; raster triangle t >= K has corner r at
    sum_j weights[t - K, r, j] * corner j of face[t]."""
    behind = zc < near
    nb = behind[:, 0] + behind[:, 1].astype(np.int64) + behind[:, 2]
    keep = np.flatnonzero(nb == 0)
    faces = [keep]
    weights = [np.zeros((0, 3, 3))]
    for count in (1, 2):
        sel = np.flatnonzero(nb == count)
        if not len(sel):
            continue
        # roll so that corner 0 is the odd one out (behind for 1, in front for 2)
        odd = behind[sel] if count == 1 else ~behind[sel]
        r = np.argmax(odd, axis=1)
        idx = (r[:, None] + np.arange(3)) % 3  # rolled corner k is original corner idx[:, k]
        z = np.take_along_axis(zc[sel], idx, 1)
        tb = (near - z[:, 0]) / (z[:, 1] - z[:, 0])
        tc = (near - z[:, 0]) / (z[:, 2] - z[:, 0])
        n = len(sel)
        A, B, C = (np.zeros((n, 3)) for _ in range(3))
        A[:, 0] = B[:, 1] = C[:, 2] = 1
        Pab = (1 - tb)[:, None] * A + tb[:, None] * B
        Pac = (1 - tc)[:, None] * A + tc[:, None] * C
        if count == 1:  # polygon Pab, b, c, Pac -> two triangles
            tris = [np.stack([Pab, B, C], 1), np.stack([Pab, C, Pac], 1)]
        else:  # polygon a, Pab, Pac
            tris = [np.stack([A, Pab, Pac], 1)]
        # un-roll the columns: rolled column k belongs to original corner idx[:, k]
        inv = np.argsort(idx, axis=1)
        for t in tris:
            faces.append(sel)
            weights.append(np.take_along_axis(t, inv[:, None, :], 2))
    return np.concatenate(faces), np.concatenate(weights).astype(np.float64), len(keep)


# ---------------------------------------------------------------------------- rasterise

def _lambda_coeffs(sx, sy):
    """Affine screen barycentrics of triangles (T, 3) corners: returns (T, 3, 3) with
    l_k(x, y) = c[:, 0, k] x + c[:, 1, k] y + c[:, 2, k] (edge k from corner k+1 to k+2)."""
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


def _spans(A3, BC3, tie3, x0, x1):
    """Inside columns [L, R] (L > R: none) of rows with edge coefficients (3, R) each,
    within their bounding boxes [x0, x1]. Rounded E is monotone along a row (each rounded
    operation is), so per edge the root of E gives a guess of the first column on its
    inside (A > 0) or outside (A < 0), checked exactly there and one column before; a
    wrong guess (rounding in nearly horizontal edges) is found again by bisection.
    Edges with A = 0 (and NaN coefficients: never inside) are constant along the row."""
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
            a, bc, t = A[rows], BC[rows], tf[rows]
            lo, hi = x0[rows], x1[rows] + 1
            with np.errstate(all="ignore"):
                js = -bc / a - 0.5
            js = np.where(np.isnan(js), lo, js)
            # g(j): inside (A > 0) or outside (A < 0), false then true along the row;
            # b = its first column in [lo, hi] (hi: never in the box)
            b = np.floor(np.clip(js, lo - 1, hi - 1)).astype(np.int64) + 1
            g = lambda j, s: _inside(a[s], bc[s], t[s], j) != flip
            every = slice(None)
            ok = ((b >= hi) | g(b, every)) & ((b <= lo) | ~g(b - 1, every))
            bad = np.flatnonzero(~ok)
            if len(bad):
                b[bad] = _first(lambda j, s: g(j, bad[s]), lo[bad], hi[bad])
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


def _raster(sx, sy, width, height, *, depth=None, chunk=CHUNK, count=False, stats=None):
    """Z-buffered coverage of screen triangles. sx, sy: (T, 3) screen coordinates in
    pixels; ``depth`` (T, 3) affine coefficients (x, y, 1) of the z-test key, smaller
    wins (None: all 0, ties to the lowest index). Returns (winner (H*W,) int64 triangle
    or -1, coverage count (H*W,) or None)."""
    T = len(sx)
    HW = width * height
    winner = np.full(HW, -1, np.int64)
    cover = np.zeros(HW, np.int64) if count else None
    if T == 0:
        return winner, cover
    area = (sx[:, 1] - sx[:, 0]) * (sy[:, 2] - sy[:, 0]) - (sx[:, 2] - sx[:, 0]) * (sy[:, 1] - sy[:, 0])
    with np.errstate(invalid="ignore"):
        x0 = np.ceil(np.clip(_min3(sx) - 0.5, -1, width)).astype(np.int64)
        x1 = np.floor(np.clip(_max3(sx) - 0.5, -1, width)).astype(np.int64)
        y0 = np.ceil(np.clip(_min3(sy) - 0.5, -1, height)).astype(np.int64)
        y1 = np.floor(np.clip(_max3(sy) - 0.5, -1, height)).astype(np.int64)
    x0, y0 = np.maximum(x0, 0), np.maximum(y0, 0)
    x1, y1 = np.minimum(x1, width - 1), np.minimum(y1, height - 1)
    ok = (area != 0) & np.isfinite(area) & (x1 >= x0) & (y1 >= y0)
    tid = np.flatnonzero(ok)
    if not len(tid):
        return winner, cover
    x0, x1, y0, y1 = x0[tid], x1[tid], y0[tid], y1[tid]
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
    # (3 edges, T') each: E = EA x + EB y + EC; the z-test key K0 x + K1 y + K2
    EA, EB, EC = (np.ascontiguousarray(a.T) for a in (-s * ddy, s * ddx, s * (ddy * cx - ddx * cy)))
    tie = np.ascontiguousarray(tie.T)
    K = np.zeros((3, len(tid))) if depth is None else np.ascontiguousarray(depth[tid].T)

    zbuf = np.full(HW, np.inf)
    big = np.iinfo(np.int64).max
    tbuf = np.full(HW, big, np.int64)
    clock = time.perf_counter
    tick = {"candidates_s": 0.0, "edge_test_s": 0.0, "z_resolve_s": 0.0}
    ncand = 0

    pending = []       # candidates (t indexing tid, pixel, key) not yet z-tested
    first = [True]

    def z_resolve(t=None, pix=None, key=None, flush=False):
        # batches of about ``chunk`` candidates; state carried in zbuf/tbuf, so batches
        # may come in any order
        if t is not None:
            pending.append((t, pix, key))
        if not pending or (sum(len(p[0]) for p in pending) < chunk and not flush):
            return
        t, pix, key = (np.concatenate([p[k] for p in pending]) for k in range(3))
        pending.clear()
        if count:
            cover[:] += np.bincount(pix, minlength=HW)
        if first[0]:  # empty z-buffer: no earlier winner to beat or reset
            first[0] = False
            np.minimum.at(zbuf, pix, key)
            keep = np.flatnonzero(key == zbuf[pix])
            kp = pix[keep]
            np.minimum.at(tbuf, kp, tid[t[keep]])  # ties: the lowest triangle index
            winner[kp] = tbuf[kp]
            return
        before = zbuf[pix]
        np.minimum.at(zbuf, pix, key)
        keep = key == zbuf[pix]
        tbuf[pix[keep & (key < before)]] = big
        np.minimum.at(tbuf, pix[keep], tid[t[keep]])
        win = keep & (tbuf[pix] == tid[t])
        winner[pix[win]] = tid[t[win]]

    def row_setup(tt, r):
        i = y0[tt] + r
        py = i + 0.5
        BC = EB[:, tt] * py + EC[:, tt]
        return i, BC, K[0, tt], K[1, tt] * py + K[2, tt]

    bw = x1 - x0 + 1
    nrow = y1 - y0 + 1
    # narrow triangles, widest first: per column offset dj of their bounding boxes, the
    # rows wider than dj are a prefix of the row list, tested as whole arrays
    small = np.flatnonzero(bw < SPAN_WIDTH)
    small = small[np.argsort(-bw[small], kind="stable")]
    total = int(nrow[small].sum())
    step = max(chunk // SPAN_WIDTH, 1)
    for r0 in range(0, total, step):
        c0 = clock()
        tt, r = _rows(small, nrow[small], r0, min(r0 + step, total))
        i, BC, K0, KB = row_setup(tt, r)
        A, tf, xs, wv = EA[:, tt], tie[:, tt], x0[tt], bw[tt]
        base = i * width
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
        z_resolve(tt[sel], pix, key)
        tick["candidates_s"] += c1 - c0
        tick["edge_test_s"] += c2 - c1
        tick["z_resolve_s"] += clock() - c2

    # wide triangles: per row the inside span; chunks of rows whose bounding-box widths
    # add up to ``chunk`` pixels at most (or one row)
    wide = np.flatnonzero(bw >= SPAN_WIDTH)
    bww, nrw = bw[wide], nrow[wide]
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
        rep = np.repeat(np.arange(t0, t1), cnt)
        tt = wide[rep]
        r = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt - r_lo, cnt)
        i, BC, K0, KB = row_setup(tt, r)
        L, R = _spans(EA[:, tt], BC, tie[:, tt], x0[tt], x1[tt])
        c1 = clock()
        m = np.maximum(R - L + 1, 0)
        rows = np.repeat(np.arange(len(m)), m)
        j = L[rows] + np.arange(int(m.sum())) - np.repeat(np.cumsum(m) - m, m)
        key = K0[rows] * (j + 0.5) + KB[rows]
        c2 = clock()
        z_resolve(tt[rows], i[rows] * width + j, key)
        tick["edge_test_s"] += c1 - c0
        tick["candidates_s"] += c2 - c1
        tick["z_resolve_s"] += clock() - c2
        ncand += len(j)
    c2 = clock()
    z_resolve(flush=True)
    tick["z_resolve_s"] += clock() - c2
    if stats is not None:
        stats["candidates"] = stats.get("candidates", 0) + ncand
        for k, val in tick.items():
            stats[k] = stats.get(k, 0.0) + val
    return winner, cover


def _corner_attributes(mesh):
    """(3 corners, 14, F) float64: position, normal, uv, p_u, p_v per face corner, laid
    out channel-first so per-pixel gathers and sums run over long contiguous rows."""
    got = mesh.__dict__.get("_cltex_corners")
    if got is None:
        f = mesh.faces
        uv = mesh.uv[f] if mesh.uv is not None else np.zeros(f.shape + (2,))
        tg = mesh.tangents
        got = np.concatenate([mesh.vertices[f], mesh.normals[f], uv, tg.p_u, tg.p_v], -1)
        got = np.ascontiguousarray(got.transpose(1, 2, 0))
        mesh.__dict__["_cltex_corners"] = got  # frozen dataclass: cache beside cached_property
    return got


def _corner_buffer(rt, mesh):
    """The kernel's (45, F) float32 corner table of ``mesh`` on ``rt``'s device (planes
    14 j + c: channel c of corner j, then the face normal), uploaded once per mesh."""
    got = mesh.__dict__.get("_cltex_corner_buf")
    if got is not None and got[0] is rt:
        return got[1]
    table = np.empty((45, len(mesh.faces)), np.float32)
    table[:42] = _corner_attributes(mesh).reshape(42, -1)
    table[42:] = mesh.face_normals.T
    buf = rt.to_device(table)
    mesh.__dict__["_cltex_corner_buf"] = (rt, buf)
    return buf


# per-pixel channel layout of the packed NumPy reference output (channel-first)
_LAYOUT = {"position": (0, 3), "normal": (3, 6), "uv": (6, 8), "p_u": (8, 11),
           "p_v": (11, 14), "bary": (14, 17), "face_normal": (17, 20), "duv_dx": (20, 22),
           "duv_dy": (22, 24), "dp_dx": (24, 27), "dp_dy": (27, 30)}
_WIDTH = 30
# channels the kernel writes, with their widths: the G-buffer's, then the footprint's
_GB_CHANNELS = (("position", 3), ("normal", 3), ("p_u", 3), ("p_v", 3), ("uv", 2),
                ("depth", 1), ("view_dir", 3), ("mask", 1))
_FOOTPRINT = (("bary", 3), ("face_normal", 3), ("duv_dx", 2), ("duv_dy", 2), ("dp_dx", 3),
              ("dp_dy", 3))


def _attributes(mesh, face, Q, pix, width):
    """Packed (30, N) float32 channels at winning pixels, in float64 NumPy (the reference
    for kernels/gbuffer.cl). face: (N,) original face; Q: (3 coef, 3 corners, N) affine
    coefficients (x, y, 1) of Q_j, beta_j = Q_j / sum Q."""
    i, j = np.divmod(pix, width)
    x, y = j + 0.5, i + 0.5
    q = Q[0] * x + Q[1] * y + Q[2]  # (3, N)
    S = q[0] + q[1] + q[2]
    beta = q / S
    bx = (Q[0] - beta * (Q[0, 0] + Q[0, 1] + Q[0, 2])) / S
    by = (Q[1] - beta * (Q[1, 0] + Q[1, 1] + Q[1, 2])) / S
    A = np.take(_corner_attributes(mesh), face, axis=2)  # (3, 14, N)
    out = np.empty((_WIDTH, len(face)), np.float32)
    val = A[0] * beta[0] + A[1] * beta[1] + A[2] * beta[2]  # (14, N)
    n = val[3:6]
    nl = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    fn = np.take(mesh.face_normals.T, face, axis=1)
    n = np.where(nl > 1e-12, n / np.maximum(nl, 1e-300), fn)
    for a in (8, 11):  # p_u, p_v minus their normal component
        t = val[a:a + 3]
        t -= (t[0] * n[0] + t[1] * n[1] + t[2] * n[2]) * n
    val[3:6] = n
    out[:14] = val
    out[14:17] = beta
    out[17:20] = fn
    for duv, dp, d in ((20, 24, bx), (22, 27, by)):  # one pixel right, one pixel down
        for lo, hi, dst in ((0, 3, dp), (6, 8, duv)):  # position, uv
            out[dst:dst + hi - lo] = A[0, lo:hi] * d[0] + A[1, lo:hi] * d[1] + A[2, lo:hi] * d[2]
    return out


def _camera_space(mesh, camera):
    eye, fwd, right, up = camera.basis()
    d = mesh.vertices - eye
    return eye, fwd, np.stack([d @ right, d @ up, d @ fwd], -1)


def _check_mesh(mesh):
    if not isinstance(mesh, Mesh):
        raise InputError(f"mesh: expected a cltex.mesh.Mesh, got {type(mesh).__name__}")


def _factor(supersample):
    try:
        k = int(supersample)
    except (TypeError, ValueError):
        raise InputError(f"supersample: expected an integer >= 1, got {supersample!r}") from None
    if k < 1 or k > 16:
        raise InputError(f"supersample: expected 1..16, got {supersample!r}")
    return k


# ------------------------------------------------------------------ the two phases, inside

_PERSPECTIVE, _ORTHOGRAPHIC, _UV = 0, 1, 2


@dataclass(frozen=True, eq=False)
class _View:
    """The visibility phase of one view: per pixel the winning raster triangle, and per
    raster triangle what the attribute phase needs.

    winner : (h w,) int64 raster triangle or -1     face : (T,) int64 original face
    Q      : (T, 3, 3) float64, q_j(x, y) = Q[t, 0, j] x + Q[t, 1, j] y + Q[t, 2, j]
    ox, oy : (T,) int64 origin pixel of each raster triangle (inside the image)
    mode   : _PERSPECTIVE, _ORTHOGRAPHIC or _UV;  eye, fwd : (3,) camera position, axis
    """

    winner: np.ndarray
    face: np.ndarray
    Q: np.ndarray
    ox: np.ndarray
    oy: np.ndarray
    width: int
    height: int
    mode: int
    eye: np.ndarray
    fwd: np.ndarray


def _origins(sx, sy, w, h):
    with np.errstate(invalid="ignore"):
        ox = np.floor(np.clip(np.nan_to_num(_min3(sx)), 0, w - 1)).astype(np.int64)
        oy = np.floor(np.clip(np.nan_to_num(_min3(sy)), 0, h - 1)).astype(np.int64)
    return ox, oy


def _view(mesh, camera, w, h, *, near=None, cull_backfaces=False, faces=None, chunk=CHUNK,
          timings=None):
    """The visibility phase of ``rasterize`` (arguments checked by the caller), over the
    faces ``faces`` (indices, default all)."""
    clock = time.perf_counter
    t_start = clock()
    ortho = isinstance(camera, OrthoCamera)
    eye, fwd, cam = _camera_space(mesh, camera)
    cand = np.arange(len(mesh.faces)) if faces is None else np.asarray(faces, np.int64)
    fc = cam[mesh.faces]  # (F, 3, 3) camera space corners
    if cull_backfaces:
        view = -fwd if ortho else eye - mesh.vertices[mesh.faces[:, 0]]
        if not ortho:
            view = view[cand]
        facing = np.einsum("ij,ij->i", mesh._face_cross[cand], np.broadcast_to(view, (len(cand), 3)))
        cand = cand[facing > 0]
    face, Wc, nk = _clip_near(fc[cand, :, 2], near)
    face = cand[face]
    rc = fc[face]  # raster corners in camera space
    if len(Wc):
        rc[nk:] = np.einsum("trj,tjc->trc", Wc, rc[nk:])
    if ortho:
        hh = 0.5 * float(camera.height)
        sx = 0.5 * w * (1 + rc[..., 0] / (hh * w / h))
        sy = 0.5 * h * (1 - rc[..., 1] / hh)
        wq = np.ones_like(sx)  # affine: q_k = l_k
    else:
        t = math.tan(math.radians(camera.fov) / 2)
        wq = 1.0 / rc[..., 2]  # perspective: q_k = l_k / z_k
        sx = 0.5 * w * (1 + rc[..., 0] * wq / (t * w / h))
        sy = 0.5 * h * (1 - rc[..., 1] * wq / t)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        # zero-area triangles get non-finite coefficients here; _raster drops them
        L = _lambda_coeffs(sx, sy)  # (T, 3 coef, 3 corners)
        Lq = L * wq[:, None, :]
        # z-test key: perspective -1 / depth = -sum l_k / z_k; orthographic sum l_k z_k
        key = -(Lq[..., 0] + Lq[..., 1] + Lq[..., 2]) if not ortho else np.einsum("tck,tk->tc", L, rc[..., 2])
        # affine Q_j of the original corners, (T, 3 coef, 3 corners): Lq unless clipped
        Q = Lq
        if len(Wc):
            Q[nk:] = np.einsum("tck,tkj->tcj", Lq[nk:], Wc)
    t_clip = clock()
    stats = {}
    winner, _ = _raster(sx, sy, w, h, depth=key, chunk=chunk, stats=stats)
    ox, oy = _origins(sx, sy, w, h)
    if timings is not None:
        timings.update(transform_clip_s=t_clip - t_start, raster_s=clock() - t_clip,
                       triangles=len(face), **stats)
    return _View(winner, face, Q, ox, oy, w, h, _ORTHOGRAPHIC if ortho else _PERSPECTIVE,
                 eye, fwd)


@dataclass(frozen=True, eq=False)
class _Frame:
    """Views stacked top to bottom into one canvas (``gap`` empty rows between them, so
    that no pixel has a neighbour in another view): what one kernel launch resolves.

    winner : (H W,) int32 canvas raster triangle or -1; tri_i (3, T) int32 origin column,
    canvas origin row, face; tri_q (9, T) float32 a_j, b_j, c_j relative to the origin;
    rows : (V,) first canvas row of each view; face (T,) int64; base (V,) first triangle.
    """

    winner: np.ndarray
    tri_i: np.ndarray
    tri_q: np.ndarray
    face: np.ndarray
    width: int
    height: int
    rows: np.ndarray
    base: np.ndarray
    views: tuple


def _stack(views, gap: int = 1) -> _Frame:
    w = views[0].width
    if any(v.width != w or v.mode != views[0].mode or not np.array_equal(v.eye, views[0].eye)
           for v in views):
        raise ValueError("stacked views need the same width, projection and eye")
    heights = np.array([v.height for v in views])
    rows = np.concatenate([[0], np.cumsum(heights + gap)[:-1]]).astype(np.int64)
    H = int(rows[-1] + heights[-1])
    counts = np.array([len(v.face) for v in views])
    base = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    winner = np.full(H * w, -1, np.int32)
    for v, r, b in zip(views, rows, base):
        seg = winner[r * w:(r + v.height) * w]
        np.add(v.winner, b, out=seg, where=v.winner >= 0, casting="unsafe")
    Q = np.concatenate([v.Q for v in views])
    ox = np.concatenate([v.ox for v in views])
    oy = np.concatenate([v.oy for v in views])
    oyc = oy + np.repeat(rows, counts)
    tri_i = np.stack([ox, oyc, np.concatenate([v.face for v in views])]).astype(np.int32)
    tri_q = np.empty((9, len(Q)), np.float32)
    with np.errstate(invalid="ignore", over="ignore"):
        for j in range(3):  # c_j at the origin pixel's centre: small offsets in the kernel
            tri_q[3 * j] = Q[:, 0, j]
            tri_q[3 * j + 1] = Q[:, 1, j]
            tri_q[3 * j + 2] = Q[:, 0, j] * (ox + 0.5) + Q[:, 1, j] * (oy + 0.5) + Q[:, 2, j]
    return _Frame(winner, tri_i, tri_q, tri_i[2].astype(np.int64), w, H, rows, base, tuple(views))


def _items(frame: _Frame) -> np.ndarray:
    """Every canvas pixel as an item: its index where a triangle won, else -1."""
    return np.where(frame.winner >= 0, np.arange(frame.winner.size, dtype=np.int32),
                    np.int32(-1))


def _channels(footprint):
    return _GB_CHANNELS + (_FOOTPRINT if footprint else ())


def _empty_channels(n, footprint):
    return {k: np.zeros((n, c) if c > 1 else n, np.float32) for k, c in _channels(footprint)}


def _resolve(mesh, frame: _Frame, pix, *, footprint=False, runtime=None):
    """The attribute phase (kernels/gbuffer.cl): channels at items ``pix`` ((N,) canvas
    pixel indices, -1 for a miss) as name -> (N, C) float32 (N for depth and mask)."""
    import pyopencl as cl

    pix = np.ascontiguousarray(pix, np.int32)
    n = len(pix)
    T = frame.tri_q.shape[1]
    if n == 0 or T == 0:
        return _empty_channels(n, footprint)
    rt = resolve(runtime)
    view = frame.views[0]
    kern = rt.kernel(_KERNEL_FILE, "gbuffer_resolve", ("-DGB_FOOTPRINT",) if footprint else ())
    out = _empty_like_channels(n, footprint)
    mf = cl.mem_flags
    bufs = [cl.Buffer(rt.context, mf.WRITE_ONLY | mf.USE_HOST_PTR, hostbuf=a) for a in out.values()]
    f32 = np.float32
    # every buffer stays referenced until the queue drains (set_args keeps no reference)
    ins = [rt.to_device(a) for a in (pix, frame.winner, frame.tri_i, frame.tri_q)]
    kern.set_args(ins[0], ins[1], np.int32(frame.width), ins[2], ins[3], np.int32(T),
                  _corner_buffer(rt, mesh), np.int32(len(mesh.faces)), np.int32(view.mode),
                  *map(f32, view.eye), *map(f32, view.fwd), *bufs)
    main = n // 16 * 16
    if main:
        cl.enqueue_nd_range_kernel(rt.queue, kern, (main,), (16,))
    if n > main:
        cl.enqueue_nd_range_kernel(rt.queue, kern, (n - main,), None, global_work_offset=(main,))
    for buf, a in zip(bufs, out.values()):  # sync the host copies (no copy on a CPU device)
        arr, _ = cl.enqueue_map_buffer(rt.queue, buf, cl.map_flags.READ, 0, a.shape, a.dtype)
        arr.base.release(rt.queue)
    rt.queue.finish()
    return out


def _empty_like_channels(n, footprint):
    return {k: np.empty((n, c) if c > 1 else n, np.float32) for k, c in _channels(footprint)}


def _resolve_reference(mesh, frame: _Frame, pix):
    """``_resolve`` in float64 NumPy through ``_attributes`` (footprint included)."""
    out = _empty_channels(len(pix), True)
    hit = np.flatnonzero(pix >= 0)
    if not len(hit) or frame.tri_q.shape[1] == 0:
        return out
    p = pix[hit].astype(np.int64)
    t = frame.winner[p].astype(np.int64)
    view = frame.views[0]
    # per-pixel Q in canvas coordinates: shift each view's rows by its canvas row
    Q = np.concatenate([v.Q for v in frame.views])[t].copy()  # (N, 3 coef, 3 corners)
    vrow = np.repeat(frame.rows, [len(v.face) for v in frame.views])[t]
    Q[:, 2] -= Q[:, 1] * vrow[:, None]
    rows = _attributes(mesh, frame.face[t], np.ascontiguousarray(Q.transpose(1, 2, 0)), p,
                       frame.width)
    for k, (a, b) in _LAYOUT.items():
        out[k][hit] = rows[a:b].T if b - a > 1 else rows[a]
    pos = rows[0:3].T.astype(np.float64)
    if view.mode == _PERSPECTIVE:
        d = view.eye - pos
        out["view_dir"][hit] = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        i = p // frame.width
        x, y = p % frame.width + 0.5, i + 0.5
        S = sum(Q[:, 0, j] * x + Q[:, 1, j] * y + Q[:, 2, j] for j in range(3))
        out["depth"][hit] = 1.0 / S
    elif view.mode == _ORTHOGRAPHIC:
        out["view_dir"][hit] = -view.fwd
        out["depth"][hit] = (pos - view.eye) @ view.fwd
    else:
        out["view_dir"][hit] = out["normal"][hit]
    out["mask"][hit] = 1
    return out


def _gbuffer(ch, w, h) -> GBuffer:
    img = lambda k: ch[k].reshape((h, w) + ch[k].shape[1:])
    return GBuffer(position=img("position"), normal=img("normal"), p_u=img("p_u"),
                   p_v=img("p_v"), uv=img("uv"), depth=img("depth"), mask=img("mask"),
                   view_dir=img("view_dir"))


def _hits(ch, tri, w, h, cls=None, **extra):
    img = lambda k: ch[k].reshape((h, w) + ch[k].shape[1:]) if k in ch else None
    return (cls or MeshHits)(triangle=tri.reshape(h, w),
                             **{k: img(k) for k, _ in _FOOTPRINT}, **extra)


def rasterize(mesh: Mesh, camera=Camera(), width: int = 512, height: int | None = None, *,
              supersample: int = 1, near: float | None = None, cull_backfaces: bool = False,
              chunk: int = CHUNK, footprint: bool = True, runtime=None,
              timings: dict | None = None) -> tuple[GBuffer, MeshHits]:
    """Camera-view G-buffer of ``mesh`` (see the module docstring for the method).

    camera     : ``gbuffer.Camera`` (pinhole) or ``OrthoCamera``
    width, height : output size in pixels (height defaults to width), times ``supersample``
                  (render at k x resolution; average after shading with ``downsample``)
    near       : near clipping distance along the forward axis; default 1e-4 x the mesh's
                 bounding-box diagonal. Geometry nearer than that is clipped away, so a
                 camera inside a closed mesh sees its inside (normals point away from it).
    cull_backfaces : drop faces whose geometric normal points away from the eye (exact
                 for closed meshes and faster; open meshes lose their back side)
    footprint  : also compute the ``MeshHits`` channels bary, face_normal, duv_dx, duv_dy,
                 dp_dx, dp_dy (None otherwise)
    runtime    : the OpenCL runtime (or device spec) of the attribute kernel
    timings    : if a dict, filled with seconds per stage and the candidate count

    Returns (GBuffer, MeshHits). ``GBuffer.normal`` is the interpolated smooth normal
    (unit; ``MeshHits.face_normal`` is the geometric one); p_u, p_v are the interpolated
    per-corner tangents projected onto the normal's plane; depth is eye-space z; misses
    hold 0 (triangle -1). Normals are not flipped towards the viewer.
    """
    clock = time.perf_counter
    _check_mesh(mesh)
    k = _factor(supersample)
    w, h = _size(width, height)
    w, h = w * k, h * k
    if w * h > 1 << 26:
        raise InputError(f"width, height: {w} x {h} pixels after supersampling exceed 2^26")
    ortho = isinstance(camera, OrthoCamera)
    if not (ortho or isinstance(camera, Camera)):
        raise InputError(f"camera: expected Camera or OrthoCamera, got {type(camera).__name__}")
    camera.basis()  # validates the camera
    near = _near(mesh, near)
    view = _view(mesh, camera, w, h, near=near, cull_backfaces=cull_backfaces, chunk=chunk,
                 timings=timings)
    t_raster = clock()
    frame = _stack([view])
    ch = _resolve(mesh, frame, _items(frame), footprint=footprint, runtime=runtime)
    tri = _face_ids(view.winner, view.face)
    gb, hits = _gbuffer(ch, w, h), _hits(ch, tri, w, h)
    if timings is not None:
        timings["interpolate_s"] = clock() - t_raster
    return gb, hits


def _face_ids(winner, face):
    """(N,) int32 original face per pixel from raster triangles ``winner`` (-1 kept)."""
    out = np.full(winner.shape, -1, np.int32)
    hit = winner >= 0
    out[hit] = face[winner[hit]]
    return out


def _near(mesh, near):
    if near is None:
        scale = mesh.__dict__.get("_cltex_scale")
        if scale is None:  # Mesh.scale is a property over np.unique(faces): keep it
            scale = mesh.__dict__["_cltex_scale"] = mesh.scale
        near = 1e-4 * max(scale, 1e-300)
    near = float(near)
    if not (math.isfinite(near) and near > 0):
        raise InputError(f"near: expected a positive distance, got {near!r}")
    return near


def downsample(image, factor: int) -> np.ndarray:
    """Box-average a (k H, k W[, C]) image to (H, W[, C]): resolves a ``supersample=k``
    render after shading (the fine pixel centres average to the coarse ones)."""
    k = _factor(factor)
    a = np.asarray(image)
    H, W = a.shape[0] // k, a.shape[1] // k
    if H * k != a.shape[0] or W * k != a.shape[1]:
        raise InputError(f"image: expected a size divisible by {k}, got {a.shape[:2]}")
    return a.reshape((H, k, W, k) + a.shape[2:]).mean(axis=(1, 3))


# ---------------------------------------------------------------------------- uv space

def uv_gbuffer(mesh: Mesh, width: int = 1024, height: int | None = None, *,
               margin: int = 16, chunk: int = CHUNK, runtime=None) -> tuple[GBuffer, UVHits]:
    """The G-buffer of ``mesh`` laid out in its uvs, for baking a (H, W) texture.

    Texel (i, j) is the uv point ((j + 1/2) / W, 1 - (i + 1/2) / H): row 0 is v = 1.
    Channels as ``rasterize``; ``view_dir`` is the normal (seen straight on) and depth 0.
    Both uv windings are filled (mirrored islands); uvs outside [0, 1] are not wrapped.
    ``margin`` texels past the island edges (Chebyshev distance, Blender's default 16)
    copy the attributes of the nearest texel inside, found by repeated 3 x 3 dilation
    (edge neighbours before diagonal ones), so mipmaps do not bleed background at seams;
    ``mask`` is 1 on islands and margin, ``UVHits.inside`` only on islands. Texels covered
    by two or more triangles (overlapping islands) are counted in ``overlap_texels``;
    the lowest face index wins there.
    """
    _check_mesh(mesh)
    w, h = _size(width, height)
    try:
        margin = int(margin)
    except (TypeError, ValueError):
        raise InputError(f"margin: expected an integer >= 0, got {margin!r}") from None
    if margin < 0:
        raise InputError(f"margin: expected an integer >= 0, got {margin}")
    if mesh.uv is None:
        raise InputError(f"{mesh.name}: uv_gbuffer needs uvs (use mesh.with_uv first)")
    uvc = mesh.uv[mesh.faces]
    sx = uvc[..., 0] * w
    sy = (1 - uvc[..., 1]) * h
    winner, cover = _raster(sx, sy, w, h, chunk=chunk, count=True)
    inside = winner >= 0
    ox, oy = _origins(sx, sy, w, h)
    view = _View(winner, np.arange(len(mesh.faces)), _lambda_coeffs(sx, sy), ox, oy, w, h,
                 _UV, np.zeros(3), np.zeros(3))
    frame = _stack([view])
    src = np.where(inside, np.arange(w * h), -1)
    src = _dilate(src.reshape(h, w), margin).ravel()  # the texel each one copies, or -1
    ch = _resolve(mesh, frame, src, footprint=True, runtime=runtime)
    tri = _face_ids(np.where(src >= 0, winner[np.maximum(src, 0)], -1), view.face)
    over = (cover >= 2).reshape(h, w)
    return _gbuffer(ch, w, h), _hits(ch, tri, w, h, UVHits, inside=inside.reshape(h, w),
                                     overlap=over, overlap_texels=int(over.sum()))


def _dilate(src, steps):
    """Grow the non-negative entries of an (H, W) index map by ``steps`` texels: each step
    an empty texel takes the value of its first filled neighbour (edges, then corners)."""
    h, w = src.shape
    shifts = [(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)]
    for _ in range(steps):
        empty = src < 0
        if not empty.any() or empty.all():
            break
        pad = np.pad(src, 1, constant_values=-1)
        out = src.copy()
        todo = empty.copy()
        for di, dj in shifts:
            nb = pad[1 + di:1 + di + h, 1 + dj:1 + dj + w]
            take = todo & (nb >= 0)
            out[take] = nb[take]
            todo &= ~take
        if np.array_equal(out, src):
            break
        src = out
    return src
