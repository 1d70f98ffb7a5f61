"""Mesh -> G-buffer in NumPy: a vectorised Z-buffered rasteriser, camera view and uv space.

Pixel convention (``cltex.gbuffer``): pixel (i, j) is sampled at its centre; in continuous
screen coordinates (x right, y down, in pixels) the centre is (j + 1/2, i + 1/2).
Perspective (``Camera``): a camera-space point (x_c, y_c, z_c) (right, up, forward) maps to

    x = W/2 (1 + x_c / (z_c tan(fov/2) W/H)),   y = H/2 (1 - y_c / (z_c tan(fov/2))),

the same rays as ``gbuffer.camera_rays``; orthographic (``OrthoCamera``) drops the 1/z_c
and uses the half extents (height/2) W/H and height/2. UV space: x = u W, y = (1 - v) H,
so row 0 is v = 1 (OpenGL textures, top row first).

Algorithm, all NumPy over arrays (chunks of candidates bound the memory):
1. transform to camera space; clip triangles crossing the near plane z_c = near (a clipped
   vertex keeps its barycentric coordinates in the original face); optional back-face cull;
2. per triangle pixel bounding box -> candidate (triangle, pixel) pairs (np.repeat);
3. edge functions E_k(p) = (b - a) x (p - a) for edge a -> b opposite vertex k, evaluated
   from the lexicographically smaller endpoint so the two triangles of a shared edge get
   exactly opposite values; inside when every E_k > 0, or E_k == 0 on a "top-left" edge
   (an antisymmetric tie rule: a pixel centre on a shared edge belongs to exactly one side);
4. z-test: per pixel the smallest depth 1 / sum(l_k / z_k) (np.minimum.at), ties to the
   lowest triangle index;
5. attributes for the winners only: perspective-correct barycentrics b_k = (l_k / z_k) / S,
   S = sum_j l_j / z_j, mapped to the original face; footprint from their derivatives

    db_k/dx = (a_k / z_k - b_k sum_j a_j / z_j) / S,   a_k = dl_k/dx (constant per triangle).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .gbuffer import GBuffer, Camera, _size
from .mesh import Mesh

CHUNK = 1 << 21  # candidate (triangle, pixel) pairs per pass: ~0.4 GB of temporaries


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
    """Per-pixel channels the ``GBuffer`` lacks (same (H, W) layout; 0 on a miss).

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
    Returns (face (T,), weights (T, 3, 3)): raster triangle t has corner r at
    sum_j weights[t, r, j] * corner j of face[t]."""
    F = len(zc)
    behind = zc < near
    nb = behind.sum(1)
    eye3 = np.eye(3)
    keep = np.flatnonzero(nb == 0)
    faces = [keep]
    weights = [np.broadcast_to(eye3, (len(keep), 3, 3))]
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
    return np.concatenate(faces), np.concatenate(weights).astype(np.float64)


# ---------------------------------------------------------------------------- rasterise

def _lambda_coeffs(sx, sy):
    """Affine screen barycentrics of triangles (T, 3) corners: returns (T, 3, 3) with
    l_k(x, y) = c[:, 0, k] x + c[:, 1, k] y + c[:, 2, k] (edge k from corner k+1 to k+2)."""
    a, b = [1, 2, 0], [2, 0, 1]
    ex, ey = sx[:, b] - sx[:, a], sy[:, b] - sy[:, a]
    with np.errstate(divide="ignore", invalid="ignore"):
        A = (ex[:, 0] * (sy[:, 0] - sy[:, 1]) - ey[:, 0] * (sx[:, 0] - sx[:, 1]))[:, None]
        return np.stack([-ey / A, ex / A, (ey * sx[:, a] - ex * sy[:, a]) / A], 1)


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
        x0 = np.ceil(np.clip(sx.min(1) - 0.5, -1, width)).astype(np.int64)
        x1 = np.floor(np.clip(sx.max(1) - 0.5, -1, width)).astype(np.int64)
        y0 = np.ceil(np.clip(sy.min(1) - 0.5, -1, height)).astype(np.int64)
        y1 = np.floor(np.clip(sy.max(1) - 0.5, -1, height)).astype(np.int64)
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
    # per triangle: 3 edges x (A, B, C), the tie flags, the depth coefficients
    coef = np.concatenate([-s * ddy, s * ddx, s * (ddy * cx - ddx * cy),
                           tie.astype(np.float64),
                           np.zeros((len(tid), 3)) if depth is None else depth[tid]], 1)
    coefT = np.ascontiguousarray(coef.T)  # (15, T)

    bw = x1 - x0 + 1
    n = bw * (y1 - y0 + 1)
    end = np.cumsum(n)
    start = end - n
    total = int(end[-1])
    if stats is not None:
        stats["candidates"] = stats.get("candidates", 0) + total
    zbuf = np.full(HW, np.inf)
    big = np.iinfo(np.int64).max
    tbuf = np.full(HW, big, np.int64)
    clock = time.perf_counter
    tick = {"candidates_s": 0.0, "edge_test_s": 0.0, "z_resolve_s": 0.0}
    for k0 in range(0, total, chunk):
        c0 = clock()
        k1 = min(k0 + chunk, total)
        t0 = int(np.searchsorted(end, k0, "right"))
        t1 = int(np.searchsorted(start, k1, "left"))
        cnt = np.minimum(end[t0:t1], k1) - np.maximum(start[t0:t1], k0)
        t = np.repeat(np.arange(t0, t1), cnt)
        local = np.arange(k0, k1) - start[t]
        di, dj = np.divmod(local, bw[t])
        i, j = y0[t] + di, x0[t] + dj
        px, py = j + 0.5, i + 0.5
        c1 = clock()
        # per-triangle coefficients expanded to the candidates (contiguous runs: np.repeat)
        col = lambda k: np.repeat(coefT[k, t0:t1], cnt)
        inside = None
        for e in range(3):
            v = col(e) * px + col(3 + e) * py + col(6 + e)
            m = v > 0
            m |= (v == 0) & (col(9 + e) > 0)
            inside = m if inside is None else inside & m
        sel = np.flatnonzero(inside)
        t, pix = t[sel], (i * width + j)[sel]
        key = col(12)[sel] * px[sel] + col(13)[sel] * py[sel] + col(14)[sel]
        c2 = clock()
        if count:
            cover += np.bincount(pix, minlength=HW)
        before = zbuf[pix]
        np.minimum.at(zbuf, pix, key)
        keep = key == zbuf[pix]
        tbuf[pix[keep & (key < before)]] = big
        np.minimum.at(tbuf, pix[keep], tid[t[keep]])
        win = keep & (tbuf[pix] == tid[t])
        winner[pix[win]] = tid[t[win]]
        c3 = clock()
        tick["candidates_s"] += c1 - c0
        tick["edge_test_s"] += c2 - c1
        tick["z_resolve_s"] += c3 - c2
    if stats is not None:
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


# per-pixel channel layout of the packed output (channel-first)
_LAYOUT = {"position": (0, 3), "normal": (3, 6), "uv": (6, 8), "p_u": (8, 11),
           "p_v": (11, 14), "bary": (14, 17), "face_normal": (17, 20), "duv_dx": (20, 22),
           "duv_dy": (22, 24), "dp_dx": (24, 27), "dp_dy": (27, 30)}
_WIDTH = 30


def _attributes(mesh, face, Q, pix, width):
    """Packed (30, N) float32 channels at winning pixels. face: (N,) original face;
    Q: (3 coef, 3 corners, N) affine coefficients (x, y, 1) of Q_j, beta_j = Q_j / sum Q."""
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


def _attributes_chunked(mesh, face, Q, qi, pix, width, step=1 << 16):
    """``_attributes`` over slices of pixels (``Q[..., qi]`` per pixel): keeps the
    temporaries small enough to stay in cache and out of the page-fault path."""
    out = np.empty((_WIDTH, len(face)), np.float32)
    for a in range(0, len(face), step):
        b = min(a + step, len(face))
        out[:, a:b] = _attributes(mesh, face[a:b], np.take(Q, qi[a:b], axis=2), pix[a:b], width)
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


def _unpack(rows, pix, w, h):
    """Scatter packed (30, N) channels into (H, W[, C]) images, by name."""
    full = np.zeros((rows.shape[0], w * h), np.float32)
    full[:, pix] = rows
    full = full.reshape(-1, h, w)
    return {k: np.moveaxis(full[a:b], 0, -1) for k, (a, b) in _LAYOUT.items()}


def rasterize(mesh: Mesh, camera=Camera(), width: int = 512, height: int | None = None, *,
              supersample: int = 1, near: float | None = None, cull_backfaces: bool = False,
              chunk: int = CHUNK, timings: dict | None = None) -> tuple[GBuffer, MeshHits]:
    """Camera-view G-buffer of ``mesh`` (see the module docstring for the method).

    camera     : ``gbuffer.Camera`` (pinhole) or ``OrthoCamera``
    width, height : output size in pixels (height defaults to width), times ``supersample``
                  (render at k x resolution; average after shading with ``downsample``)
    near       : near clipping distance along the forward axis; default 1e-4 x the mesh's
                 bounding-box diagonal. Geometry nearer than that is clipped away, so a
                 camera inside a closed mesh sees its inside (normals point away from it).
    cull_backfaces : drop faces whose geometric normal points away from the eye (exact
                 for closed meshes and faster; open meshes lose their back side)
    timings    : if a dict, filled with seconds per stage and the candidate count

    Returns (GBuffer, MeshHits). ``GBuffer.normal`` is the interpolated smooth normal
    (unit; ``MeshHits.face_normal`` is the geometric one); p_u, p_v are the interpolated
    per-corner tangents projected onto the normal's plane; depth is eye-space z; misses
    hold 0 (triangle -1). Normals are not flipped towards the viewer.
    """
    clock = time.perf_counter
    t_start = clock()
    _check_mesh(mesh)
    k = _factor(supersample)
    w, h = _size(width, height)
    w, h = w * k, h * k
    if w * h > 1 << 26:
        raise InputError(f"width, height: {w} x {h} pixels after supersampling exceed 2^26")
    ortho = isinstance(camera, OrthoCamera)
    if not (ortho or isinstance(camera, Camera)):
        raise InputError(f"camera: expected Camera or OrthoCamera, got {type(camera).__name__}")
    eye, fwd, cam = _camera_space(mesh, camera)
    if near is None:
        near = 1e-4 * max(mesh.scale, 1e-300)
    near = float(near)
    if not (math.isfinite(near) and near > 0):
        raise InputError(f"near: expected a positive distance, got {near!r}")

    fc = cam[mesh.faces]  # (F, 3, 3) camera space corners
    cand = np.arange(len(mesh.faces))
    if cull_backfaces:
        view = -fwd if ortho else eye - mesh.vertices[mesh.faces[:, 0]]
        facing = np.einsum("ij,ij->i", mesh._face_cross, np.broadcast_to(view, (len(cand), 3)))
        cand = cand[facing > 0]
    face, Wc = _clip_near(fc[cand, :, 2], near)
    face = cand[face]
    rc = np.einsum("trj,tjc->trc", Wc, fc[face])  # raster corners in camera space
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
        key = -Lq.sum(2) if not ortho else np.einsum("tck,tk->tc", L, rc[..., 2])
    t_clip = clock()
    stats = {}
    winner, _ = _raster(sx, sy, w, h, depth=key, chunk=chunk, stats=stats)
    t_raster = clock()
    pix = np.flatnonzero(winner >= 0)
    r = winner[pix]
    # affine Q_j of the original corners, (3 coef, 3 corners, T), for the winners only
    used, inv = np.unique(r, return_inverse=True)
    Q = np.einsum("tck,tkj->cjt", Lq[used], Wc[used])
    rows = _attributes_chunked(mesh, face[r], Q, inv, pix, w)
    p = rows[0:3].T.astype(np.float64)
    if ortho:
        view = np.broadcast_to(-fwd, p.shape)
    else:
        view = eye - p
        view = view / np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-300)
    ch = _unpack(rows, pix, w, h)
    mask = np.zeros(w * h, np.float32)
    mask[pix] = 1
    img = lambda vals, c: _scatter(vals, pix, w, h, c)
    tri = np.full(w * h, -1, np.int32)
    tri[pix] = face[r]
    gb = GBuffer(position=ch["position"], normal=ch["normal"], p_u=ch["p_u"], p_v=ch["p_v"],
                 uv=ch["uv"], depth=img((p - eye) @ fwd, 0), mask=mask.reshape(h, w),
                 view_dir=img(view, 3))
    hits = MeshHits(triangle=tri.reshape(h, w), **{key_: ch[key_] for key_ in
                    ("bary", "face_normal", "duv_dx", "duv_dy", "dp_dx", "dp_dy")})
    if timings is not None:
        t_end = clock()
        timings.update(transform_clip_s=t_clip - t_start, raster_s=t_raster - t_clip,
                       interpolate_s=t_end - t_raster, triangles=len(face), **stats)
    return gb, hits


def _scatter(vals, pix, w, h, c):
    out = np.zeros((w * h, c) if c else w * h, np.float32)
    out[pix] = vals
    return out.reshape((h, w, c) if c else (h, w))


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
               margin: int = 16, chunk: int = CHUNK) -> tuple[GBuffer, UVHits]:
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
    pix = np.flatnonzero(inside)
    face = winner[pix]
    Q = np.ascontiguousarray(_lambda_coeffs(sx, sy).transpose(1, 2, 0))  # (3, 3, F)
    rows = _attributes_chunked(mesh, face, Q, face, pix, w)

    src = np.full(w * h, -1, np.int64)
    src[pix] = np.arange(len(pix))
    src = _dilate(src.reshape(h, w), margin).ravel()
    filled = np.flatnonzero(src >= 0)
    s = src[filled]
    ch = _unpack(rows[:, s], filled, w, h)
    mask = np.zeros(w * h, np.float32)
    mask[filled] = 1
    gb = GBuffer(position=ch["position"], normal=ch["normal"], p_u=ch["p_u"], p_v=ch["p_v"],
                 uv=ch["uv"], depth=np.zeros((h, w), np.float32), mask=mask.reshape(h, w),
                 view_dir=ch["normal"])
    tri = np.full(w * h, -1, np.int32)
    tri[filled] = face[s]
    over = (cover >= 2).reshape(h, w)
    hits = UVHits(triangle=tri.reshape(h, w), **{k: ch[k] for k in
                  ("bary", "face_normal", "duv_dx", "duv_dy", "dp_dx", "dp_dy")},
                  inside=inside.reshape(h, w), overlap=over, overlap_texels=int(over.sum()))
    return gb, hits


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
