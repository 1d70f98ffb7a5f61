"""The uv-space G-buffer in bands of rows: what ``raster.uv_gbuffer`` returns whole, made
so a bake of any size holds only a few bytes per texel of its own (``UVLayout``).

``uv_layout(mesh, W, H, margin)`` does the visibility phase band by band (``raster_scan.
scan`` of the faces that reach the band's rows, as those rows of the whole image: the same
arithmetic, coverage and tie rule as one scan of the whole layout) into one (H W,) int32
map of winning faces, then the margin: each texel within ``margin`` texels (Chebyshev) of
an island takes the index of the texel it copies, found by the same repeated 3 x 3
dilation as before (edge neighbours before diagonal ones) but run only over the texels
that can still change (``dilate``: the empty texels, then the empty neighbours of the
texels filled by the previous step): the "extend" margin. ``margin_type=
"adjacent_faces"`` then sends the margin texels past an edge with a twin across the seam
(``raster_margin``): each names a raster triangle of its own (the face across, its
barycentrics composed with the map over the seam) and copies itself. ``UVLayout.band(r0,
r1)`` resolves the attributes (kernels/gbuffer.cl) of rows r0..r1 only, from the rows
that band's margin texels copy.

Whole-image state: the winner map, the copy map and the overlap map, 9 bytes a texel; a
band of ``band_rows(W)`` rows (about ``BAND_TEXELS`` texels) costs the attribute
channels of its texels only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import checks, raster_attributes
from .raster_margin import MARGIN_TYPES, adjacent_faces
from .raster_attributes import Frame, face_ids, stack, to_gbuffer
from .raster_scan import CHUNK, lambda_coeffs, origins, scan
from .raster_visibility import UV, View

BAND_TEXELS = 1 << 20        # texels per band of a banded bake (about 4 MB per channel)

__all__ = ["BAND_TEXELS", "MARGIN_TYPES", "UVLayout", "band_rows", "dilate", "uv_layout"]


def band_rows(width: int, texels: int | None = None) -> int:
    """Rows per band of a ``width``-texel-wide texture: about ``texels`` (default
    ``BAND_TEXELS``, read at the call) texels, >= 1."""
    texels = BAND_TEXELS if texels is None else texels
    return max(1, int(texels) // max(int(width), 1))


@dataclass(frozen=True, eq=False)
class UVLayout:
    """A mesh's uv layout in a (height, width) texture, ready to be resolved band by band.

    frame   : the attribute phase's ``Frame`` (winner: (H W,) int32 face or -1)
    src     : (H W,) int32 the texel whose attributes each texel takes (itself inside an
              island and where the margin lands across a seam, else the nearest island
              texel in the margin), -1 off the islands+margin
    overlap : (H W,) bool texel centre covered by two or more triangles
    overlap_texels : their number
    """

    mesh: object
    width: int
    height: int
    margin: int
    frame: Frame
    src: np.ndarray
    overlap: np.ndarray
    overlap_texels: int
    margin_type: str = "extend"

    @property
    def inside(self) -> np.ndarray:
        """(H W,) bool texel centre inside a uv triangle (the margin is not: its
        "adjacent_faces" texels name raster triangles past the mesh's faces)."""
        win = self.frame.winner
        return (win >= 0) & (win < len(self.mesh.faces))

    def faces(self, r0: int, r1: int) -> np.ndarray:
        """(n,) int32 the face each texel of rows r0..r1 takes its attributes from, or -1."""
        src = self.src[max(0, int(r0)) * self.width:min(self.height, int(r1)) * self.width]
        win = np.where(src >= 0, self.frame.winner[np.maximum(src, 0)], -1)
        return face_ids(win, self.frame.face)

    def band(self, r0: int, r1: int, *, footprint: bool = False, runtime=None) -> tuple:
        """The attributes of rows r0..r1 (clipped to the image): (GBuffer of (r1 - r0, W),
        channels dict as ``raster_attributes.resolve``): the band's texels resolved on the
        whole frame (its tables are wrapped once per frame and runtime), the same arithmetic,
        bit for bit, as one launch over the whole image."""
        w, h = self.width, self.height
        r0, r1 = max(0, int(r0)), min(h, int(r1))
        pix = self.src[r0 * w:r1 * w]           # int32 texel indices of the frame, or -1
        ch = raster_attributes.resolve(self.mesh, self.frame, pix, footprint=footprint,
                                       runtime=runtime)
        return to_gbuffer(ch, (r1 - r0, w)), ch


def _band_scan(sx, sy, w, r0, r1, chunk):
    """(winner (rows W,) int64 face or -1, cover count) of rows r0..r1: the faces whose
    y range reaches the band, scanned as rows r0.. of the whole image (``scan(row0=)``)."""
    with np.errstate(invalid="ignore"):      # NaN corners: never selected (scan drops them)
        ylo, yhi = sy.min(1), sy.max(1)
        sel = np.flatnonzero((yhi >= r0) & (ylo <= r1))
    rows = r1 - r0
    if sel.size == 0:
        return np.full(rows * w, -1, np.int64), np.zeros(rows * w, np.int64)
    win, cover = scan(sx[sel], sy[sel], w, rows, chunk=chunk, count=True, row0=r0)
    hit = win >= 0
    win[hit] = sel[win[hit]]                  # back to face indices (order kept: ties alike)
    return win, cover


def uv_layout(mesh, width: int, height: int, *, margin: int = 16,
              margin_type: str = "extend", chunk: int = CHUNK,
              band_texels: int | None = None) -> UVLayout:
    """The ``UVLayout`` of ``mesh`` (with uvs; size and margin checked by the caller) in a
    (height, width) texture: visibility in bands of about ``band_texels`` texels, then
    the margin: "extend" (``dilate``: the nearest island texel's attributes) or
    "adjacent_faces" (``raster_margin.adjacent_faces``: the surface across the seam where
    the texel's edge has a twin, "extend" elsewhere)."""
    margin_type = checks.choice("margin_type", margin_type, MARGIN_TYPES)
    w, h = int(width), int(height)
    uvc = mesh.uv[mesh.faces]
    sx = uvc[..., 0] * w
    sy = (1 - uvc[..., 1]) * h
    winner = np.empty(w * h, np.int32)
    overlap = np.empty(w * h, bool)
    step = band_rows(w, band_texels)
    for r0 in range(0, h, step):
        r1 = min(h, r0 + step)
        win, cover = _band_scan(sx, sy, w, r0, r1, chunk)
        winner[r0 * w:r1 * w] = win
        overlap[r0 * w:r1 * w] = cover >= 2
    src = np.where(winner >= 0, np.arange(w * h, dtype=np.int32), np.int32(-1))
    src = dilate(src, w, h, margin)
    Q = lambda_coeffs(sx, sy)
    ox, oy = origins(sx, sy, w, h)
    faces = np.arange(len(mesh.faces))
    if margin_type == "adjacent_faces":
        # the texels that land across a seam name a raster triangle of their own (their
        # chain's composed map) and copy themselves (written into winner and src)
        rm = adjacent_faces(mesh, sx, sy, Q, winner, src, w, h)
        faces, Q = np.concatenate([faces, rm.face]), np.concatenate([Q, rm.Q])
        ox, oy = np.concatenate([ox, rm.ox]), np.concatenate([oy, rm.oy])
    view = View(winner, faces, Q, ox, oy, w, h, UV, np.zeros(3), np.zeros(3))
    frame = stack([view])
    del view, winner
    return UVLayout(mesh, w, h, int(margin), frame, src, overlap,
                    int(np.count_nonzero(overlap)), margin_type)


# the 3 x 3 neighbours in the order a texel looks at them: edges, then corners
_SHIFTS = ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))


def _neighbour(idx, w, h, di, dj):
    """(flat index of the (di, dj) neighbour of each texel ``idx``, in-image flag)."""
    i, j = np.divmod(idx, w)
    i, j = i + di, j + dj
    ok = (i >= 0) & (i < h) & (j >= 0) & (j < w)
    return i * w + j, ok


def dilate(src, w: int, h: int, steps: int) -> np.ndarray:
    """Grow the non-negative entries of a flat (h w,) index map by ``steps`` texels: each
    step every empty texel takes the value of its first filled neighbour (edges, then
    corners) in the map as the previous step left it. Only texels that can change are
    visited: at step 1 the empty ones, after that the empty neighbours of the texels the
    previous step filled (any other empty texel had no filled neighbour then, and has
    none now). A new (h w,) int32 map."""
    src = np.array(src, np.int32).reshape(-1)
    cand = np.flatnonzero(src < 0)
    if steps <= 0 or cand.size == 0 or cand.size == src.size:
        return src
    for _ in range(int(steps)):
        val = np.full(cand.size, -1, np.int32)
        todo = np.ones(cand.size, bool)
        for di, dj in _SHIFTS:
            nb, ok = _neighbour(cand, w, h, di, dj)
            got = np.where(ok, src[np.where(ok, nb, 0)], -1)
            take = todo & (got >= 0)
            val[take] = got[take]
            todo &= ~take
        new = cand[~todo]
        if new.size == 0:
            break
        src[new] = val[~todo]
        nbs = []
        for di, dj in _SHIFTS:
            nb, ok = _neighbour(new, w, h, di, dj)
            nb = nb[ok]
            nbs.append(nb[src[nb] < 0])
        cand = np.unique(np.concatenate(nbs))
        if cand.size == 0:
            break
    return src

