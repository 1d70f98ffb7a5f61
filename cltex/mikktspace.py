"""MikkTSpace tangents (Morten Mikkelsen 2008, the basis glTF, Blender, Unity and Unreal
build): the per-corner tangent frame a tangent-space normal map must be baked and read in.

What ``corner_tangents`` computes, per triangle corner, following the reference
implementation's default (``genTangSpaceDefault``: angular threshold 180 degrees):

1. corners are welded by exact (position, normal, uv) equality;
2. per triangle, with d1, d2 the edges from corner 0 and (s1, t1), (s2, t2) their uv
   deltas, the signed uv area A = s1 t2 - t1 s2 gives the orientation (A > 0 preserving)
   and the tangent t = sign(A) normalize(t2 d1 - t1 d2) (the direction of increasing u);
3. the corners around a welded vertex form groups: triangles joined through a shared edge
   and of the same orientation (a triangle of zero uv area joins its neighbours' groups
   whatever their orientation, taking theirs);
4. a group's tangent is the sum over its corners of t projected onto the corner's normal
   plane and normalised, each weighted by the corner's angle in that plane, normalised;
5. position-degenerate triangles (two corners at one point) take the tangent of another
   corner at the same welded vertex; a corner with no tangent to be had (an isolated
   triangle of zero uv area) gets the reference's default (1, 0, 0).

Reading and baking a map (``frames_at``, ``to_world``, ``from_world``; kernels/mikktspace.h
is the same in float32). At a point of face f with barycentrics b, the frame is the
*unnormalised* interpolation the reference's notes prescribe for the pixel shader:
vT = sum b_k T_k, vN = sum b_k N_k (the mesh's vertex normals), s = the sign of
sum b_k s_k, vB = s (vN x vT); a tangent-space value c reads as
n = normalize(c.x vT + c.y vB + c.z vN) (``to_world``). A baker must write the exact
inverse, c = normalize(M^-1 n) with M = [vT vB vN] (``from_world``), so that an engine
that reads the map this way gets back the baked normal exactly. Blender 5.0's baker
writes the same: its float tangent bake matches normalize(M^-1 n) of its object bake to
0.0034 degrees mean and M^T n only to 0.058 (bench/RESULTS_highpoly.md).

Sign convention (glTF's tangent.w, Blender's ``bitangent_sign``): bitangent =
sign x (normal x tangent), sign +1 for orientation-preserving triangles, -1 for mirrored
uvs. Tested against Blender 5.0's own tangents (``MeshLoop.tangent``, which calls
MikkTSpace) on a UV sphere, a torus, mirrored uvs and a zero-uv-area triangle to 1e-5
(tests/test_mikktspace.py; the fixture comes from bench/peers/blender_mikktspace.py).
"""

from __future__ import annotations

import numpy as np

from . import checks

__all__ = ["corner_tangents", "mesh_corner_tangents", "corner_frames", "frames_at",
           "frames_buffer", "unit",
           "to_world", "from_world", "FRAME_WIDTH"]

FRAME_WIDTH = 7      # floats per corner of ``corner_frames``: vN xyz, T xyz, sign


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` (..., 3) normalised along its last axis; zero vectors stay zero."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def _components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) int: the connected component (its smallest member) of each of n items, given
    the pairs (a[i], b[i]) to join: min-label propagation with pointer jumping."""
    label = np.arange(n)
    if not len(a):
        return label
    while True:
        m = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, m)
        np.minimum.at(new, b, m)
        while True:                          # pointer jumping: label of the label
            jumped = new[new]
            if np.array_equal(jumped, new):
                break
            new = jumped
        if np.array_equal(new, label):
            return label
        label = new


def corner_tangents(positions, normals, uvs, *, vertex=None) -> tuple[np.ndarray, np.ndarray]:
    """MikkTSpace tangents of a triangle list: ``positions`` (3T, 3), unit ``normals``
    (3T, 3) and ``uvs`` (3T, 2), the corners of triangle t at rows 3t, 3t + 1, 3t + 2.
    ``vertex``: optional (3T,) index of the mesh vertex each corner was gathered from
    (corners of one vertex are equal, so the weld sorts the V vertices, not the 3T
    corners: the same result, 9x faster on a uv sphere). Returns (tangents (3T, 3) float64
    unit, signs (3T,) +1 / -1). See the module doc."""
    P = checks.array("positions", positions, ndim=2, last=3).astype(np.float64)
    N = checks.array("normals", normals, ndim=2, last=3).astype(np.float64)
    U = checks.array("uvs", uvs, ndim=2, last=2).astype(np.float64)
    if len(P) % 3 or len(N) != len(P) or len(U) != len(P):
        raise checks.fail("positions, normals, uvs", "3T corners each (triangles)",
                          f"{len(P)}, {len(N)}, {len(U)}")
    T = len(P) // 3
    if T == 0:
        return np.zeros((0, 3)), np.zeros(0)
    if vertex is None:
        _, weld = np.unique(np.concatenate([P, N, U], 1), axis=0, return_inverse=True)
    else:
        vertex = np.asarray(vertex, np.int64).reshape(-1)
        if vertex.shape != (len(P),) or (len(P) and vertex.min() < 0):
            raise checks.fail("vertex", f"({len(P)},) indices >= 0", f"{vertex.shape}")
        used, first, inv = np.unique(vertex, return_index=True, return_inverse=True)
        _, vweld = np.unique(np.concatenate([P[first], N[first], U[first]], 1), axis=0,
                             return_inverse=True)
        weld = vweld.reshape(-1)[inv.reshape(-1)]
    weld = weld.reshape(T, 3)
    p, u = P.reshape(T, 3, 3), U.reshape(T, 3, 2)
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    s1, s2 = u[:, 1] - u[:, 0], u[:, 2] - u[:, 0]
    area = s1[:, 0] * s2[:, 1] - s1[:, 1] * s2[:, 0]
    scale = np.maximum(np.abs(s1).max(1), np.abs(s2).max(1)) ** 2
    anyorient = np.abs(area) <= 1e-12 * np.maximum(scale, 1e-300)   # zero uv area
    orient = area > 0
    tang = unit(s2[:, 1, None] * d1 - s1[:, 1, None] * d2) * np.where(orient, 1.0, -1.0)[:, None]
    degen = ((np.abs(d1).max(1) == 0) | (np.abs(d2).max(1) == 0)
             | (np.abs(p[:, 2] - p[:, 1]).max(1) == 0))
    # directed edges k -> k+1 by welded index; an edge (i, j) meets its twin (j, i)
    i0, i1 = weld.ravel(), np.roll(weld, -1, axis=1).ravel()
    tri = np.repeat(np.arange(T), 3)
    corner = np.arange(3 * T)
    nxt = tri * 3 + (corner % 3 + 1) % 3
    big = weld.max() + 1
    fwd, rev = i0 * big + i1, i1 * big + i0
    order = np.argsort(fwd, kind="stable")
    pos = np.searchsorted(fwd[order], rev)
    pos = np.minimum(pos, len(fwd) - 1)
    twin = order[pos]
    has = (fwd[twin] == rev) & ~degen[tri] & ~degen[tri[twin]] & (tri[twin] != tri)
    e, f = np.flatnonzero(has), twin[has]
    # a zero-area triangle takes the orientation of a neighbour that has one
    ot = orient.copy()
    fix = np.flatnonzero(anyorient[tri[e]] & ~anyorient[tri[f]])
    ot[tri[e[fix]]] = orient[tri[f[fix]]]
    same = (ot[tri[e]] == ot[tri[f]]) | anyorient[tri[e]] | anyorient[tri[f]]
    e, f = e[same], f[same]
    # edge e: corner e (i0) -> nxt[e] (i1); its twin f: corner f (i1) -> nxt[f] (i0)
    root = _components(3 * T, np.concatenate([e, nxt[e]]), np.concatenate([nxt[f], f]))
    n = N
    t = np.repeat(tang, 3, axis=0)
    t = unit(t - np.sum(t * n, 1, keepdims=True) * n)
    pc = P
    pp = np.roll(p, 1, axis=1).reshape(-1, 3)
    pn = np.roll(p, -1, axis=1).reshape(-1, 3)
    proj = lambda v: unit(v - np.sum(v * n, 1, keepdims=True) * n)   # noqa: E731
    ang = np.arccos(np.clip(np.sum(proj(pp - pc) * proj(pn - pc), 1), -1.0, 1.0))
    ang[np.repeat(degen, 3)] = 0.0
    acc = np.zeros((3 * T, 3))
    np.add.at(acc, root, ang[:, None] * t)
    out = unit(acc[root])
    out[~np.any(out, axis=1)] = (1.0, 0.0, 0.0)     # no tangent to be had: the reference's default
    sign = np.where(np.repeat(ot, 3), 1.0, -1.0)
    dc = np.flatnonzero(np.repeat(degen, 3))
    if len(dc):     # a degenerate triangle's corners: another corner at the same vertex
        good = np.flatnonzero(~np.repeat(degen, 3))
        w = weld.ravel()
        first = np.full(big, -1)
        first[w[good][::-1]] = good[::-1]
        src = first[w[dc]]
        ok = src >= 0
        out[dc[ok]], sign[dc[ok]] = out[src[ok]], sign[src[ok]]
    return out, sign


def mesh_corner_tangents(mesh) -> np.ndarray:
    """(F, 3, 4) float64 MikkTSpace frames of a ``cltex.mesh.Mesh`` with uvs, per face
    corner: the unit tangent and, in [..., 3], the bitangent sign (glTF's tangent.w)."""
    if mesh.uv is None:
        raise checks.fail(f"{mesh.name}: uv", "texture coordinates (MikkTSpace needs uvs)", "none")
    c = mesh.faces.reshape(-1)
    t, s = corner_tangents(mesh.vertices[c], mesh.normals[c], mesh.uv[c], vertex=c)
    return np.concatenate([t, s[:, None]], 1).reshape(len(mesh.faces), 3, 4)


def corner_frames(mesh) -> np.ndarray:
    """(F, 3, ``FRAME_WIDTH``) float64 per face corner: the vertex normal (the one the
    tangents were built on), the MikkTSpace tangent, the bitangent sign: the table
    ``frames_at`` and kernels/mikktspace.h interpolate."""
    tan = mesh_corner_tangents(mesh)
    return np.concatenate([mesh.normals[mesh.faces], tan], -1)


def frames_buffer(rt, mesh):
    """``corner_frames(mesh)`` as a float32 device buffer (the table kernels/mikktspace.h
    reads), uploaded once per mesh and runtime (``device.cached``)."""
    from . import device

    return device.cached(rt, mesh, "mikktspace.frames", lambda: rt.to_device(
        np.ascontiguousarray(corner_frames(mesh), np.float32)))


def frames_at(table, faces, bary) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The unnormalised frame (vT (n, 3), s (n,) +-1, vN (n, 3)), float64, at points of
    ``faces`` (n,) with barycentrics ``bary`` (n, 3), from a ``corner_frames`` table."""
    c = np.asarray(table, np.float64)[np.asarray(faces)]            # (n, 3, 7)
    b = np.asarray(bary, np.float64)[..., None]
    v = np.sum(c * b, axis=1)
    return v[:, 3:6], np.where(v[:, 6] < 0, -1.0, 1.0), v[:, :3]


def _basis(T, s, N):
    B = s[:, None] * np.cross(N, T)
    return np.stack([T, B, N], -1)                  # (n, 3, 3): columns vT, vB, vN


def to_world(c, T, s, N) -> np.ndarray:
    """Tangent-space values ``c`` (n, 3) as unit world-space normals: normalize(c.x vT +
    c.y vB + c.z vN), vB = s (vN x vT) (how glTF, Blender and cltex's renderer read a map)."""
    n = np.einsum("nij,nj->ni", _basis(T, s, N), np.asarray(c, np.float64))
    return unit(n)


def from_world(n, T, s, N) -> np.ndarray:
    """The tangent-space value (n, 3), unit, that ``to_world`` reads back as the unit
    world-space normal ``n``: normalize(M^-1 n), M = [vT vB vN]. Where M is singular
    (no tangent frame: a degenerate triangle) the value is (0, 0, 1)."""
    M = _basis(T, s, N)
    det = np.linalg.det(M)
    ok = np.abs(det) > 1e-12
    c = np.zeros((len(M), 3))
    c[:, 2] = 1.0
    if ok.any():
        c[ok] = np.linalg.solve(M[ok], np.asarray(n, np.float64)[ok][..., None])[..., 0]
    return unit(c)
