"""The attribute phase of the mesh G-buffer: one OpenCL launch (kernels/gbuffer.cl) for the
pixels the visibility phase (``cltex.raster_visibility``) found hit, then G-buffer assembly.

Views of one eye and size are stacked top to bottom into one canvas (``stack``, one empty
row between them so that no pixel has a neighbour in another view): a ``Frame``, what one
launch resolves. Per pixel, with the winning raster triangle's affine coefficients
Q_j (x, y, 1) (relative to an origin pixel of the triangle so float32 keeps their
precision), the perspective-correct barycentrics and their derivatives are

    b_k = q_k / S,   S = sum_j q_j,   db_k/dx = (a_k - b_k sum_j a_j) / S,   a_k = dq_k/dx,

(q_k = l_k / z_k in perspective), and every attribute is sum_k b_k A_k of the face's
corners. ``resolve_reference`` is the same phase in float64 NumPy: the reference the
kernel is tested against.

Device data: the mesh's corner table (45, F) float32 is uploaded once per mesh and
runtime through ``device.cached`` (keyed on the frozen Mesh's identity); the kernel writes
its outputs in place into host arrays (``device.host_buffer``, ``device.read_back``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import device
from .gbuffer import GBuffer
from .raster_visibility import ORTHOGRAPHIC, PERSPECTIVE
from .runtime import resolve as resolve_runtime

KERNEL_FILE = "gbuffer.cl"
GROUP = 16                 # work-group size of the attribute launch
FOOTPRINT_OPTIONS = ("-DGB_FOOTPRINT",)   # the program that also writes FOOTPRINT_CHANNELS
WIDTH_OPTIONS = ("-DGB_WIDTH",)           # ... and the one that also writes WIDTH_CHANNELS
# channels the kernel writes, with their widths: the G-buffer's, then the footprint's
GBUFFER_CHANNELS = (("position", 3), ("normal", 3), ("p_u", 3), ("p_v", 3), ("uv", 2),
                    ("depth", 1), ("view_dir", 3), ("mask", 1))
FOOTPRINT_CHANNELS = (("bary", 3), ("face_normal", 3), ("duv_dx", 2), ("duv_dy", 2),
                      ("dp_dx", 3), ("dp_dy", 3))
# the pixel's world-space width max(|dp_dx|, |dp_dy|) alone (a noise albedo's band limit)
WIDTH_CHANNELS = (("footprint", 1),)
# per-pixel channel layout of the packed NumPy reference output (channel-first)
_LAYOUT = {"position": (0, 3), "normal": (3, 6), "uv": (6, 8), "p_u": (8, 11),
           "p_v": (11, 14), "bary": (14, 17), "face_normal": (17, 20), "duv_dx": (20, 22),
           "duv_dy": (22, 24), "dp_dx": (24, 27), "dp_dy": (27, 30)}
_WIDTH = 30

__all__ = ["KERNEL_FILE", "GROUP", "FOOTPRINT_OPTIONS", "GBUFFER_CHANNELS", "FOOTPRINT_CHANNELS",
           "WIDTH_OPTIONS", "WIDTH_CHANNELS", "Frame", "stack",
           "face_ids", "build_kernels", "resolve", "resolve_reference", "to_gbuffer"]


@dataclass(frozen=True, eq=False)
class Frame:
    """Views stacked top to bottom into one canvas (``stack``): what one attribute launch
    resolves. Canvas pixel p is row p // width, column p % width.

    winner : (H W,) int32 canvas raster triangle or -1 (a miss)
    tri_i  : (3, T) int32 origin column, canvas origin row, face of each raster triangle
    tri_q  : (9, T) float32 a_j, b_j, c_j relative to the origin pixel's centre
    face   : (T,) int64 the original face of each raster triangle
    width, height : the canvas size (height: the views' heights plus the gaps)
    rows   : (V,) int64 first canvas row of each view;  base : (V,) first raster triangle
    views  : the stacked ``raster_visibility.View`` objects, their ``winner`` None (the
             canvas ``winner`` above holds it)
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

    def items(self) -> np.ndarray:
        """Every canvas pixel as an item: (H W,) int32, its index where a triangle won,
        else -1 (the input of ``resolve`` for whole images)."""
        return np.where(self.winner >= 0, np.arange(self.winner.size, dtype=np.int32),
                        np.int32(-1))

    def pixel_faces(self) -> np.ndarray:
        """(H W,) int32 original face index per canvas pixel, -1 on a miss."""
        return face_ids(self.winner, self.face)


def face_ids(winner, face) -> np.ndarray:
    """(N,) int32 original face per pixel from raster triangles ``winner`` (-1 kept)."""
    out = np.full(winner.shape, -1, np.int32)
    hit = winner >= 0
    out[hit] = face[winner[hit]]
    return out


def stack(views, gap: int = 1) -> Frame:
    """One ``Frame`` of ``views`` (same width, projection and eye), ``gap`` empty rows
    between consecutive views."""
    w = views[0].width
    if any(v.width != w or v.mode != views[0].mode or not np.array_equal(v.eye, views[0].eye)
           for v in views):
        raise ValueError("stacked views need the same width, projection and eye")
    heights = np.array([v.height for v in views])
    rows = np.concatenate([[0], np.cumsum(heights + gap)[:-1]]).astype(np.int64)
    H = int(rows[-1] + heights[-1])
    counts = np.array([len(v.face) for v in views])
    base = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    winner = np.empty(H * w, np.int32)
    for k, (v, r, b) in enumerate(zip(views, rows, base)):
        seg = winner[r * w:(r + v.height) * w]
        if b == 0:                      # the first view: its table as it is (-1 kept)
            np.copyto(seg, v.winner, casting="unsafe")
        else:
            np.add(v.winner, b, out=seg, casting="unsafe")
            seg[v.winner < 0] = -1
        winner[(r + v.height) * w:(rows[k + 1] if k + 1 < len(rows) else H) * w] = -1   # the gap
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
    for a in (winner, tri_i, tri_q):
        a.setflags(write=False)       # frozen: their device copies are cached (_frame_buffers)
    # the views are kept without their int64 winner tables: the frame's int32 one holds
    # them (8 bytes a pixel less while a frame is shaded)
    kept = tuple(replace(v, winner=None) for v in views)
    return Frame(winner, tri_i, tri_q, tri_i[2].astype(np.int64), w, H, rows, base, kept)


def _frame_buffers(rt, frame: Frame):
    """The device buffers of ``frame``'s winner, tri_i and tri_q: their own memory wrapped
    (``device.host_buffer``: no copy on a CPU device; the arrays are read-only, and each
    buffer holds its array), kept per frame and runtime (``device.cached``): a frame
    resolved band by band copies its canvas-sized winner table at most once, not per band
    (nor again when the band G-buffers' entries push it out of the cache)."""
    return device.cached(rt, frame, "raster.frame",
                         lambda: [device.host_buffer(rt, a)
                                  for a in (frame.winner, frame.tri_i, frame.tri_q)])


# ----------------------------------------------------------------------- corner tables

def _corner_attributes(mesh):
    """(3 corners, 14, F) float64: position, normal, uv, p_u, p_v per face corner, laid
    out channel-first so per-pixel gathers and sums run over long contiguous rows."""
    f = mesh.faces
    uv = mesh.uv[f] if mesh.uv is not None else np.zeros(f.shape + (2,))
    tg = mesh.tangents
    got = np.concatenate([mesh.vertices[f], mesh.normals[f], uv, tg.p_u, tg.p_v], -1)
    return np.ascontiguousarray(got.transpose(1, 2, 0))


def _corner_buffer(rt, mesh):
    """The kernel's (45, F) float32 corner table of ``mesh`` on ``rt``'s device (planes
    14 j + c: channel c of corner j, then the face normal), uploaded once per mesh."""
    def make():
        # _corner_attributes' values, gathered row block by row block straight into
        # float32 (no (3, 14, F) float64 temporary and transpose: ~3 ms, not ~11)
        f = mesh.faces
        table = np.empty((45, len(f)), np.float32)
        tg = mesh.tangents
        for j in range(3):
            fj, r = f[:, j], 14 * j
            table[r:r + 3] = mesh.vertices[fj].T
            table[r + 3:r + 6] = mesh.normals[fj].T
            table[r + 6:r + 8] = mesh.uv[fj].T if mesh.uv is not None else 0.0
            table[r + 8:r + 11] = tg.p_u[:, j].T
            table[r + 11:r + 14] = tg.p_v[:, j].T
        table[42:] = mesh.face_normals.T
        return rt.to_device(table)

    return device.cached(rt, mesh, "raster.corners", make)


# --------------------------------------------------------------------------- the launch

def _channels(footprint):
    if footprint == "width":
        return GBUFFER_CHANNELS + WIDTH_CHANNELS
    return GBUFFER_CHANNELS + (FOOTPRINT_CHANNELS if footprint else ())


def _options(footprint) -> tuple:
    if footprint == "width":
        return WIDTH_OPTIONS
    return FOOTPRINT_OPTIONS if footprint else ()


def _empty_channels(n, footprint):
    return {k: np.zeros((n, c) if c > 1 else n, np.float32) for k, c in _channels(footprint)}


def build_kernels(runtime=None) -> None:
    """Build the attribute kernel's program now (a first ``resolve`` then does not wait for
    the build; the renderer does this on a worker thread)."""
    resolve_runtime(runtime).program(KERNEL_FILE, ())


def resolve(mesh, frame: Frame, pix, *, footprint=False, runtime=None, planes=None,
            pending: list | None = None) -> dict:
    """The attribute phase (kernels/gbuffer.cl) at items ``pix``: (N,) canvas pixel
    indices of ``frame`` (made from ``mesh``), -1 for a miss (every channel 0).

    Returns name -> (N, C) float32 (N for depth and mask): the channels of
    ``GBUFFER_CHANNELS``, and ``FOOTPRINT_CHANNELS`` if ``footprint`` is true, or only
    ``WIDTH_CHANNELS`` if it is "width". ``planes``: (buffer, pad) of
    ``gbuffer_device.new_planes`` for N pixels, also filled, in the same launch, with the
    device G-buffer's planes (not with ``footprint=True``). ``pending``: a list the
    (buffer, array) pairs to read back are appended to, the arrays not yet current: the
    caller's ``device.read_back_all(rt, pending)`` makes several launches' channels
    current with one wait."""
    pix = np.ascontiguousarray(pix, np.int32)
    n = len(pix)
    T = frame.tri_q.shape[1]
    if n == 0 or T == 0:
        return _empty_channels(n, footprint)
    rt = resolve_runtime(runtime)
    view = frame.views[0]
    if planes is not None and footprint is True:
        raise ValueError("resolve: planes= with the footprint channels is not built")
    dev = ("-DGB_DEVICE",) if planes is not None else ()
    kern = rt.kernel(KERNEL_FILE, "gbuffer_resolve", _options(footprint) + dev)
    # outputs in NumPy's own memory, written in place (CL_MEM_USE_HOST_PTR): they become
    # the caller's G-buffer; page-aligned pooled arrays (device.host_result) were measured
    # 60 ms slower per 1024^2 rasterize here (140 MB prefaulted on one thread)
    out = {k: np.empty((n, c) if c > 1 else n, np.float32) for k, c in _channels(footprint)}
    bufs = [device.host_buffer(rt, a, write=True) for a in out.values()]
    f32 = np.float32
    # every buffer stays referenced until the queue drains (set_args keeps no reference)
    ins = [rt.to_device(pix)] + _frame_buffers(rt, frame)
    args = (ins[0], ins[1], np.int32(frame.width), ins[2], ins[3], np.int32(T),
            _corner_buffer(rt, mesh), np.int32(len(mesh.faces)), np.int32(view.mode),
            *map(f32, view.eye), *map(f32, view.fwd), *bufs)
    if planes is not None:
        args += (planes[0], np.int32(planes[1]), np.int32(n))
    device.enqueue(rt, kern, args, n, group=GROUP)
    # sync the host copies (no copy on a CPU device), one wait for them all
    pairs = list(zip(bufs, out.values()))
    if pending is not None:
        pending.extend(pairs)      # (ins: a copied upload and the frame's cached buffers)
        return out
    device.read_back_all(rt, pairs)
    return out


def to_gbuffer(channels: dict, shape, items=slice(None)) -> GBuffer:
    """The ``GBuffer`` of resolved ``channels`` (``resolve``'s result) at ``items`` (a
    slice or index array; default all), reshaped to ``shape`` (H, W): views, no copies
    where ``items`` is a slice."""
    shape = tuple(shape)

    def img(k):
        a = channels[k][items]
        return a.reshape(shape + a.shape[1:])

    # the kernel's own output: shapes checked, not rescanned for NaN (GBuffer.from_kernel)
    return GBuffer.from_kernel(position=img("position"), normal=img("normal"), p_u=img("p_u"),
                               p_v=img("p_v"), uv=img("uv"), depth=img("depth"),
                               mask=img("mask"), view_dir=img("view_dir"))


# ------------------------------------------------------------------ the float64 reference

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


def resolve_reference(mesh, frame: Frame, pix) -> dict:
    """``resolve`` in float64 NumPy (footprint included): the kernel's reference."""
    pix = np.asarray(pix)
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
    if view.mode == PERSPECTIVE:
        d = view.eye - pos
        out["view_dir"][hit] = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        i = p // frame.width
        x, y = p % frame.width + 0.5, i + 0.5
        S = sum(Q[:, 0, j] * x + Q[:, 1, j] * y + Q[:, 2, j] for j in range(3))
        out["depth"][hit] = 1.0 / S
    elif view.mode == ORTHOGRAPHIC:
        out["view_dir"][hit] = -view.fwd
        out["depth"][hit] = (pos - view.eye) @ view.fwd
    else:
        out["view_dir"][hit] = out["normal"][hit]
    out["mask"][hit] = 1
    return out
