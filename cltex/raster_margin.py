"""The bake margin "adjacent_faces" (Blender's ADJACENT_FACES): a margin texel past an
island edge takes the surface across the seam, not the edge's own texel.

The margin texels and the face each one starts from come from the "extend" margin
(``raster_uv.dilate``: the face of the nearest island texel, the role of Blender's
Dijkstra map). In pixel space (x = u W, y = (1 - v) H) a texel centre p outside face F
picks F's nearest edge (a, b) that it lies outside of and projects onto (0 <= t <= 1,
t = (p - a).(b - a) / |b - a|^2, distance d = (p - a).n, n the unit normal of the edge
pointing away from F), as Blender's ``lookup_pixel``. The edge's twin is the other face G
that uses the same two welded vertex positions (``WELD``; exactly two faces on the edge:
open or non-manifold edges have none): the texel's point goes to

    p' = a' + t (b' - a') - d n'       (a', b' G's corners at the same vertices, n' G's
                                        outward normal of that edge)

the same parameter along the edge and the same distance in texels on G's side: an affine
map. If p' lies in G (its barycentrics >= -INSIDE_TOL) the texel is G's at p'; otherwise
the step repeats from G, at most ``MAX_STEPS`` edges (Blender's three polygons). A texel
with no such edge (a convex island corner), an edge with no twin, or no landing within
the steps keeps its "extend" texel (Blender's final extend filter).

A texel that lands is resolved exactly at p', not at the texel nearest p': the maps
compose to one affine map per chain of edges, and G's affine barycentrics after that map
are affine in the texel's own pixel position, so each distinct chain becomes one more
raster triangle of the uv view (face G, coefficients Q_G composed with the map), and the
texel names it in the frame's winner map and copies itself in the src map: no state per
texel beyond the "extend" layout's maps (9 bytes a texel), a few per distinct chain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MARGIN_TYPES = ("extend", "adjacent_faces")
MAX_STEPS = 3                 # edges crossed at most (Blender: "hard-code it to 3")
INSIDE_TOL = 1e-9             # barycentric slack of "p' lies in G"
CHUNK_TEXELS = 1 << 18        # margin texels mapped at a time (bounds the temporaries)
# vertices weld where their positions round to the same point of a grid this fine (times
# the mesh's size): a seam's two copies of a vertex computed apart (the uv sphere's
# cos/sin of 0 and 2 pi) are the same position
WELD = 1e-6

__all__ = ["MARGIN_TYPES", "MAX_STEPS", "INSIDE_TOL", "WELD", "EdgeMaps", "Remap", "edge_maps",
           "adjacent_faces"]


@dataclass(frozen=True, eq=False)
class EdgeMaps:
    """Per directed face edge e = 3 f + k (corner k to k + 1 of face f), in pixel space.

    a, ab : (3F, 2) the edge's start and b - a;  inv_len2 : (3F,) 1 / |b - a|^2 (0 if
    degenerate);  n : (3F, 2) unit normal pointing away from the face
    twin  : (3F,) int64 the face across the edge, -1 for none (open, non-manifold, or a
            degenerate edge on either side)
    M, off : (3F, 2, 2), (3F, 2) the affine map p' = M p + off into the twin's uv pixels
    seamless : (3F,) bool the twin has the same corner pixels (an edge inside an island)
    geo, affine : (3F, 6) the same packed for one gather per edge: a, ab / |ab|^2, n; and
             M00, M01, M10, M11, off
    """

    a: np.ndarray
    ab: np.ndarray
    inv_len2: np.ndarray
    n: np.ndarray
    twin: np.ndarray
    M: np.ndarray
    off: np.ndarray
    seamless: np.ndarray
    geo: np.ndarray
    affine: np.ndarray


def _outward(a, b, c):
    """(ab, 1 / |ab|^2 or 0, unit normal of edge a -> b pointing away from c, or 0)."""
    ab = b - a
    l2 = np.einsum("...i,...i", ab, ab)
    perp = np.stack([-ab[..., 1], ab[..., 0]], -1)
    side = np.einsum("...i,...i", perp, c - a)
    ok = (l2 > 0) & (side != 0) & np.isfinite(side)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.where(ok[..., None], -np.sign(side)[..., None] * perp
                     / np.sqrt(np.where(ok, l2, 1.0))[..., None], 0.0)
        inv = np.where(ok, 1.0 / np.where(ok, l2, 1.0), 0.0)
    return ab, inv, n


def edge_maps(mesh, sx, sy) -> EdgeMaps:
    """The ``EdgeMaps`` of ``mesh`` whose face corners are at pixels (sx, sy) (F, 3)."""
    F = len(mesh.faces)
    P = np.stack([sx, sy], -1)                                    # (F, 3, 2)
    cell = WELD * max(mesh.scale, np.finfo(float).tiny)
    _, weld = np.unique(np.round(mesh.vertices / cell), axis=0, return_inverse=True)
    wv = weld.reshape(-1)[mesh.faces]                             # (F, 3) welded vertex
    k0, k1, k2 = np.arange(3), (np.arange(3) + 1) % 3, (np.arange(3) + 2) % 3
    a, b, c = P[:, k0].reshape(-1, 2), P[:, k1].reshape(-1, 2), P[:, k2].reshape(-1, 2)
    ab, inv, n = _outward(a, b, c)
    wa, wb = wv[:, k0].reshape(-1), wv[:, k1].reshape(-1)
    big = np.int64(wv.max()) + 1
    key = np.minimum(wa, wb) * big + np.maximum(wa, wb)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.r_[True, ks[1:] != ks[:-1]]
    run = np.cumsum(first) - 1
    count = np.bincount(run)[run]
    pair = (count == 2) & first                                   # first of a run of two
    e1, e2 = order[pair], order[np.flatnonzero(pair) + 1]
    twin_edge = np.full(3 * F, -1, np.int64)
    twin_edge[e1], twin_edge[e2] = e2, e1
    twin_edge[wa == wb] = -1                                      # an edge of one vertex
    e = np.flatnonzero(twin_edge >= 0)
    o = twin_edge[e]
    g, ko = o // 3, o % 3
    same = wa[o] == wa[e]                       # the twin runs the same way (misoriented)
    pa = np.where(same[:, None], a[o], b[o])    # G's corner at this edge's start vertex
    pb = np.where(same[:, None], b[o], a[o])
    pc = P[g, (ko + 2) % 3]
    ab2, inv2, n2 = _outward(pa, pb, pc)
    M = (ab2[:, :, None] * ab[e][:, None, :] * inv[e][:, None, None]
         - n2[:, :, None] * n[e][:, None, :])
    off = pa - np.einsum("nij,nj->ni", M, a[e])
    ok = (inv[e] > 0) & (inv2 > 0) & np.isfinite(M).all((1, 2)) & np.isfinite(off).all(1)
    twin = np.full(3 * F, -1, np.int64)
    twin[e[ok]] = g[ok]
    Mall = np.zeros((3 * F, 2, 2))
    Mall[e] = M
    offall = np.zeros((3 * F, 2))
    offall[e] = off
    seamless = np.zeros(3 * F, bool)
    seamless[e] = ok & (pa == a[e]).all(1) & (pb == b[e]).all(1)
    geo = np.concatenate([a, ab * inv[:, None], n], 1)
    affine = np.concatenate([Mall.reshape(-1, 4), offall], 1)
    return EdgeMaps(a, ab, inv, n, twin, Mall, offall, seamless, geo, affine)


def _crossing(em: EdgeMaps, face, p):
    """(edge id or -1, its distance d or inf) per point p (n, 2) outside ``face`` (n,): the
    nearest edge of the face that p lies outside of (d > 0) and projects onto
    (0 <= t <= 1). A degenerate edge's normal is 0: never d > 0."""
    best = np.full(len(face), -1, np.int64)
    dist = np.full(len(face), np.inf)
    px, py = p[:, 0], p[:, 1]
    for k in range(3):
        e = 3 * face + k
        g = em.geo[e]
        rx, ry = px - g[:, 0], py - g[:, 1]
        t = rx * g[:, 2] + ry * g[:, 3]
        d = rx * g[:, 4] + ry * g[:, 5]
        take = (t >= 0) & (t <= 1) & (d > 0) & (d < dist)
        best[take], dist[take] = e[take], d[take]
    return best, dist


def _start(em: EdgeMaps, face, p):
    """(face, its crossing edge or -1) each walk starts from: ``face``, or where p
    projects onto none of its outer edges, the neighbour inside the same island (across a
    seamless edge) with the nearest such edge (Blender's
    ``lookup_pixel_polygon_neighbourhood``: the nearest island texel's face need not be
    the one whose edge the texel is beside)."""
    e, _ = _crossing(em, face, p)
    miss = np.flatnonzero(e < 0)
    if miss.size == 0:
        return face, e
    face = face.copy()
    dist = np.full(miss.size, np.inf)
    start = face[miss]
    for k in range(3):
        edge = 3 * start + k
        nb = np.where(em.seamless[edge], em.twin[edge], -1)
        has = np.flatnonzero(nb >= 0)
        got, d = _crossing(em, nb[has], p[miss[has]])
        take = (got >= 0) & (d < dist[has])
        face[miss[has[take]]] = nb[has[take]]
        e[miss[has[take]]] = got[take]
        dist[has[take]] = d[take]
    return face, e


def _inside(Q, face, p):
    """p (n, 2) within ``face``'s barycentrics Q (T, 3 coef, 3 corner), INSIDE_TOL slack."""
    q = Q[face]
    lam = q[:, 0, :] * p[:, :1] + q[:, 1, :] * p[:, 1:] + q[:, 2, :]
    return np.all(lam >= -INSIDE_TOL, axis=1)


def _compose(Q, M, off):
    """Barycentric coefficients (n, 3, 3) of Q (n, 3, 3) after the map p -> M p + off."""
    out = np.empty_like(Q)
    out[:, 0] = Q[:, 0] * M[:, 0, 0, None] + Q[:, 1] * M[:, 1, 0, None]
    out[:, 1] = Q[:, 0] * M[:, 0, 1, None] + Q[:, 1] * M[:, 1, 1, None]
    out[:, 2] = Q[:, 0] * off[:, 0, None] + Q[:, 1] * off[:, 1, None] + Q[:, 2]
    return out


def _walk(em: EdgeMaps, Q, face, p):
    """(landed (n,) bool, chains (n, MAX_STEPS) int64 edge ids, -1 padded) of texel
    centres p (n, 2) starting from ``face``."""
    n = len(face)
    chains = np.full((n, MAX_STEPS), -1, np.int64)
    landed = np.zeros(n, bool)
    live = np.arange(n)
    face, e = _start(em, face, p)
    for step in range(MAX_STEPS):
        if step:
            e, _ = _crossing(em, face, p)
        go = e >= 0
        go[go] = em.twin[e[go]] >= 0
        live, e, p = live[go], e[go], p[go]
        if live.size == 0:
            break
        chains[live, step] = e
        m = em.affine[e]
        p = np.stack([m[:, 0] * p[:, 0] + m[:, 1] * p[:, 1] + m[:, 4],
                      m[:, 2] * p[:, 0] + m[:, 3] * p[:, 1] + m[:, 5]], -1)
        face = em.twin[e]
        got = _inside(Q, face, p)
        landed[live[got]] = True
        live, face, p = live[~got], face[~got], p[~got]
    return landed, chains


def _unique_rows(chains, base):
    """(unique rows, inverse) of (n, MAX_STEPS) edge chains (-1 padded, entries < base - 1):
    one int64 key per row where base ** MAX_STEPS fits (sorting rows as void records costs
    several times more), rows otherwise."""
    if base ** MAX_STEPS < 2 ** 62:
        key = np.zeros(len(chains), np.int64)
        for step in range(MAX_STEPS):
            key = key * base + (chains[:, step] + 1)
        ukey, inv = np.unique(key, return_inverse=True)
        uniq = np.empty((len(ukey), MAX_STEPS), np.int64)
        for step in range(MAX_STEPS - 1, -1, -1):
            ukey, digit = np.divmod(ukey, base)
            uniq[:, step] = digit - 1
        return uniq, inv.reshape(-1)
    uniq, inv = np.unique(chains, axis=0, return_inverse=True)
    return uniq, inv.reshape(-1)


@dataclass(frozen=True, eq=False)
class Remap:
    """The chains of edges that margin texels landed through, one raster triangle each.

    face   : (G,) int64 the face each chain ends in
    Q      : (G, 3, 3) that face's barycentric coefficients in the texel's own pixels
    ox, oy : (G,) int64 origin pixel of each chain (its first edge's start, clamped into
             the image), as ``raster_scan.origins``
    chains : (G, MAX_STEPS) int64 the edges crossed (-1 padded)
    texels : the number of texels that landed
    """

    face: np.ndarray
    Q: np.ndarray
    ox: np.ndarray
    oy: np.ndarray
    chains: np.ndarray
    texels: int


def adjacent_faces(mesh, sx, sy, Q, winner, src, width: int, height: int) -> Remap:
    """Send the margin texels (``src`` >= 0 where ``winner`` < 0) of a uv layout across
    their seams, in place: a texel that lands through chain g gets ``winner`` = F + g (F
    the mesh's faces: the chain's raster triangle after the faces') and ``src`` = itself.
    ``winner`` (H W,) int32 face or -1 per texel, ``src`` (H W,) int32 the "extend" copy
    map, (sx, sy) the faces' corner pixels, Q their ``raster_scan.lambda_coeffs``. Work
    per ``CHUNK_TEXELS`` texels; chains are numbered as first met (dict of chain keys),
    so nothing per margin texel outlives its chunk. Returns the chains' ``Remap``."""
    F = len(mesh.faces)
    em = edge_maps(mesh, sx, sy)
    margin = np.flatnonzero((winner < 0) & (src >= 0))
    ids, rows, landed_total = {}, [], 0
    for c0 in range(0, margin.size, CHUNK_TEXELS):
        m = margin[c0:c0 + CHUNK_TEXELS]
        face = winner[src[m]].astype(np.int64)
        i, j = np.divmod(m, width)
        p = np.stack([j + 0.5, i + 0.5], -1)
        landed, ch = _walk(em, Q, face, p)
        m, ch = m[landed], ch[landed]
        if m.size == 0:
            continue
        uniq, inv = _unique_rows(ch, 3 * F + 1)
        gid = np.empty(len(uniq), np.int64)
        for k, row in enumerate(map(tuple, uniq.tolist())):
            if row not in ids:
                ids[row] = len(ids)
                rows.append(row)
            gid[k] = ids[row]
        winner[m] = F + gid[inv]
        src[m] = m
        landed_total += m.size
    uniq = np.array(rows, np.int64).reshape(-1, MAX_STEPS)
    G = len(uniq)
    M = np.broadcast_to(np.eye(2), (G, 2, 2)).copy()
    off = np.zeros((G, 2))
    face = np.full(G, -1, np.int64)
    for step in range(MAX_STEPS):
        e = uniq[:, step]
        on = e >= 0
        Me, oe = em.M[e[on]], em.off[e[on]]
        off[on] = np.einsum("nij,nj->ni", Me, off[on]) + oe
        M[on] = Me @ M[on]
        face[on] = em.twin[e[on]]
    # origin: the first edge's start pixel (its texels are within the margin of it)
    start = em.a[uniq[:, 0]]
    ox = np.floor(np.clip(start[:, 0], 0, width - 1)).astype(np.int64)
    oy = np.floor(np.clip(start[:, 1], 0, height - 1)).astype(np.int64)
    Qg = _compose(Q[face], M, off)
    return Remap(face, Qg, ox, oy, uniq, int(landed_total))
