"""The visibility phase of the mesh G-buffer, in NumPy: which triangle wins each pixel.

Projection (``camera_view``, conventions of ``cltex.camera``): a camera-space point
(x_c, y_c, z_c) (right, up, forward) maps to the screen point (x right, y down, in pixels)

    x = W/2 (1 + x_c / (z_c s W/H)),   y = H/2 (1 - y_c / (z_c s)),    s = tan(fov/2),

the inverse of ``camera.ray_directions``; orthographic drops the 1/z_c and s is
height/2. UV space (``raster_uv.uv_layout``): x = u W, y = (1 - v) H, so row 0 is v = 1.

Steps:
1. transform to camera space; clip triangles crossing the near plane z_c = near (a clipped
   vertex keeps its barycentric coordinates in the original face); optional back-face
   cull (``Mesh.face_cross`` against the view vector);
2. coverage and z-test (``cltex.raster_scan.scan``): a watertight edge-function test per
   pixel centre, the smallest key per pixel (perspective -1 / depth = -sum l_k / z_k,
   orthographic the depth), ties to the lowest triangle index.

The result, a ``View``, holds per raster triangle the affine coefficients the attribute
phase (``cltex.raster_attributes``) interpolates with.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .camera import OrthoCamera
from .raster_scan import CHUNK, lambda_coeffs, origins, scan

PERSPECTIVE, ORTHOGRAPHIC, UV = 0, 1, 2   # View.mode (kernels/gbuffer.cl's ``mode``)

__all__ = ["PERSPECTIVE", "ORTHOGRAPHIC", "UV", "View", "camera_view"]


@dataclass(frozen=True, eq=False)
class View:
    """The visibility phase of one view: per pixel the winning raster triangle, and per
    raster triangle what the attribute phase needs.

    winner : (h w,) int64 raster triangle or -1     face : (T,) int64 original face
    Q      : (T, 3, 3) float64, q_j(x, y) = Q[t, 0, j] x + Q[t, 1, j] y + Q[t, 2, j], the
             perspective-correct barycentric of original corner j is q_j / sum_i q_i
    ox, oy : (T,) int64 origin pixel of each raster triangle (inside the image)
    mode   : PERSPECTIVE, ORTHOGRAPHIC or UV;  eye, fwd : (3,) camera position, axis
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


# ------------------------------------------------------------------------------- views

def _camera_space(mesh, camera):
    eye, fwd, right, up = camera.basis()
    d = mesh.vertices - eye
    return eye, fwd, np.stack([d @ right, d @ up, d @ fwd], -1)


def _facing(mesh, cand, eye, fwd, ortho, cull):
    """The candidates ``cand`` less the faces seen from behind among those ``cull``
    selects (True: all; a (F,) bool array: those faces only)."""
    if isinstance(cull, np.ndarray):
        if not cull.any():
            return cand
    elif not cull:
        return cand
    view = -fwd if ortho else eye - mesh.vertices[mesh.faces[:, 0]]
    if not ortho:
        view = view[cand]
    facing = np.einsum("ij,ij->i", mesh.face_cross[cand], np.broadcast_to(view, (len(cand), 3)))
    front = facing > 0
    if isinstance(cull, np.ndarray):
        front |= ~cull[cand]
    return cand[front]


def _project(rc, camera, w, h, ortho):
    """Screen coordinates (sx, sy) (T, 3) of camera-space corners ``rc`` (T, 3, 3), and
    the weights wq with q_k = l_k wq_k (1 / z_k in perspective, 1 orthographic)."""
    s = camera.half_height()
    if ortho:
        sx = 0.5 * w * (1 + rc[..., 0] / (s * w / h))
        sy = 0.5 * h * (1 - rc[..., 1] / s)
        return sx, sy, np.ones_like(sx)  # affine: q_k = l_k
    wq = 1.0 / rc[..., 2]  # perspective: q_k = l_k / z_k
    sx = 0.5 * w * (1 + rc[..., 0] * wq / (s * w / h))
    sy = 0.5 * h * (1 - rc[..., 1] * wq / s)
    return sx, sy, wq


def camera_view(mesh, camera, w, h, *, near, cull_backfaces=False, faces=None, chunk=CHUNK,
                timings=None) -> View:
    """The visibility phase of one camera (arguments checked by the caller) over the
    faces ``faces`` (indices, default all). ``cull_backfaces``: False, True (every face
    whose geometric normal points away from the eye) or a (F,) bool array (only those
    faces). ``timings``: if a dict, seconds per stage and counts are added to it."""
    clock = time.perf_counter
    t_start = clock()
    ortho = isinstance(camera, OrthoCamera)
    eye, fwd, cam = _camera_space(mesh, camera)
    cand = np.arange(len(mesh.faces)) if faces is None else np.asarray(faces, np.int64)
    fc = cam[mesh.faces]  # (F, 3, 3) camera space corners
    cand = _facing(mesh, cand, eye, fwd, ortho, cull_backfaces)
    face, Wc, nk = _clip_near(fc[cand, :, 2], near)
    face = cand[face]
    rc = fc[face]  # raster corners in camera space
    if len(Wc):
        rc[nk:] = np.einsum("trj,tjc->trc", Wc, rc[nk:])
    sx, sy, wq = _project(rc, camera, w, h, ortho)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        # zero-area triangles get non-finite coefficients here; scan drops them
        L = lambda_coeffs(sx, sy)  # (T, 3 coef, 3 corners)
        Lq = L * wq[:, None, :]
        # z-test key: perspective -1 / depth = -sum l_k / z_k; orthographic sum l_k z_k
        key = -(Lq[..., 0] + Lq[..., 1] + Lq[..., 2]) if not ortho else np.einsum("tck,tk->tc", L, rc[..., 2])
        # affine Q_j of the original corners, (T, 3 coef, 3 corners): Lq unless clipped
        Q = Lq
        if len(Wc):
            Q[nk:] = np.einsum("tck,tkj->tcj", Lq[nk:], Wc)
    t_clip = clock()
    stats = {}
    winner, _ = scan(sx, sy, w, h, depth=key, chunk=chunk, stats=stats)
    ox, oy = origins(sx, sy, w, h)
    if timings is not None:
        timings.update(transform_clip_s=t_clip - t_start, raster_s=clock() - t_clip,
                       triangles=len(face), **stats)
    return View(winner, face, Q, ox, oy, w, h, ORTHOGRAPHIC if ortho else PERSPECTIVE, eye, fwd)
