"""Triangle meshes for the G-buffer rasteriser: the Mesh type, normals, tangents, uvs, loading.

A ``Mesh`` is plain NumPy: ``vertices`` (V, 3) float64, ``faces`` (F, 3) int64 (counter-
clockwise seen from outside, so (p1 - p0) x (p2 - p0) points outwards), ``uv`` (V, 2) float64
or None, ``normals`` (V, 3) float64 unit. World space is z-up, as ``cltex.gbuffer.Camera``.

Files are read through trimesh, imported only inside ``load_mesh`` (it costs ~0.6 s).
The primitives (``uv_sphere``, ``ico_sphere``, ``torus``, ``plane``, ``box``,
``cylinder``) are built in ``cltex.mesh_primitives`` and re-exported here.

Tangents (``tangents``): per triangle, with edges e1 = p1 - p0, e2 = p2 - p0 and uv deltas
(du1, dv1), (du2, dv2), det = du1 dv2 - du2 dv1,

    dp/du = (dv2 e1 - dv1 e2) / det,    dp/dv = (du1 e2 - du2 e1) / det,

accumulated per vertex weighted by the triangle's area, separately for each handedness
(sign of (dp/du x dp/dv) . n), so a vertex on the mirror line of a mirrored uv island keeps
one frame per side. Triangles with |det| <= 1e-12 (|duv1|^2 + |duv2|^2) have no uv
parametrisation ("degenerate") and borrow their vertices' frames.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .errors import InputError
from .stats import distinct

__all__ = ["Mesh", "Tangents", "UV_PROJECTIONS", "MAX_SEGMENTS", "smooth_normals", "tangents",
           "project_uv", "with_uv", "load_mesh", "concatenate", "uv_sphere", "ico_sphere",
           "torus", "plane", "box", "cylinder"]

UV_PROJECTIONS = ("spherical", "box", "cylindrical")
MAX_SEGMENTS = 1 << 14   # the most segments, rings or subdivided quads along one axis


@dataclass(frozen=True, eq=False)
class Tangents:
    """The tangent frame of a mesh, per face corner (see the module docstring).

    p_u, p_v   : (F, 3, 3) float64  dp/du, dp/dv at corner k of face f, projected onto the
                                    plane of that vertex's normal; not normalised
    degenerate : (F,) bool          the face's uv triangle has (numerically) zero area
    mirrored   : (F,) bool          the face's uv triangle is flipped: (dp/du x dp/dv) . n < 0
    fallback   : (F, 3) bool or None  corners given the orthonormal frame around the normal
                                    (their vertex has no non-degenerate face)
    """

    p_u: np.ndarray
    p_v: np.ndarray
    degenerate: np.ndarray
    mirrored: np.ndarray
    fallback: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh (see the module docstring for conventions).

    vertices : (V, 3) float64   positions
    faces    : (F, 3) int64     vertex indices, counter-clockwise seen from outside
    uv       : (V, 2) float64 or None   texture coordinates (v up, OpenGL)
    normals  : (V, 3) float64   unit vertex normals; None -> smooth area-weighted normals
    name     : str              where the mesh came from (a file or primitive), for messages
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None
    normals: np.ndarray | None = None
    name: str = "mesh"

    def __post_init__(self):
        name = self.name
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces)
        if v.ndim != 2 or v.shape[1] != 3:
            raise InputError(f"{name}: vertices: expected shape (V, 3), got {v.shape}")
        if f.size == 0 or v.shape[0] == 0:
            raise InputError(f"{name}: empty mesh, expected at least one triangle")
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise InputError(f"{name}: faces: expected (F, 3) integers, got {f.dtype} {f.shape}")
        f = f.astype(np.int64)
        if not np.all(np.isfinite(v)):
            raise InputError(f"{name}: vertices: expected finite values, found NaN or infinity")
        if f.min() < 0 or f.max() >= len(v):
            raise InputError(f"{name}: faces: vertex index out of range 0..{len(v) - 1} "
                             f"(found {f.min()}..{f.max()})")
        uv = self.uv
        if uv is not None:
            uv = np.asarray(uv, dtype=np.float64)
            if uv.shape != (len(v), 2):
                raise InputError(f"{name}: uv: expected shape ({len(v)}, 2), got {uv.shape}")
            if not np.all(np.isfinite(uv)):
                raise InputError(f"{name}: uv: expected finite values, found NaN or infinity")
        n = self.normals
        if n is None:
            n = smooth_normals(v, f)
        else:
            n = np.asarray(n, dtype=np.float64)
            if n.shape != v.shape:
                raise InputError(f"{name}: normals: expected shape {v.shape}, got {n.shape}")
            if not np.all(np.isfinite(n)):
                raise InputError(f"{name}: normals: expected finite values, found NaN or infinity")
            n = _normalize_or(n, lambda: smooth_normals(v, f))
        for key, arr in (("vertices", v), ("faces", f), ("uv", uv), ("normals", n)):
            if arr is not None:
                arr = np.ascontiguousarray(arr)
                arr.setflags(write=False)
            object.__setattr__(self, key, arr)

    @property
    def face_normals(self) -> np.ndarray:
        """(F, 3) unit geometric normals ((p1 - p0) x (p2 - p0), zero for zero-area faces)."""
        return _normalize_or(self.face_cross, 0.0)

    @cached_property
    def face_cross(self) -> np.ndarray:
        """(F, 3) float64 (p1 - p0) x (p2 - p0) per face (read-only, computed once): twice
        the area times the outward normal. Its sign against a view vector says whether a
        face is seen from the front (``cltex.raster``'s back-face culling)."""
        t = self.vertices[self.faces]
        cross = _cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        cross.setflags(write=False)
        return cross

    @property
    def areas(self) -> np.ndarray:
        """(F,) triangle areas."""
        return 0.5 * np.linalg.norm(self.face_cross, axis=1)

    @cached_property
    def tangents(self) -> Tangents:
        """The per-corner tangent frame (computed once, see ``tangents``). A mesh made by
        ``transformed`` under a positive uniform scale and a translation from a mesh whose
        frame was computed, or by ``concatenate``, derives it from theirs: the same frame
        (to rounding), without the per-vertex accumulation again."""
        src = self.__dict__.get("_tangent_source")
        if src is not None and src[0] == "scaled":
            t, k = src[1], src[2]
            keep = t.fallback[..., None]            # the unit fallback frames stay unit
            return Tangents(np.where(keep, t.p_u, k * t.p_u), np.where(keep, t.p_v, k * t.p_v),
                            t.degenerate, t.mirrored, t.fallback)
        if src is not None and src[0] == "parts":   # disjoint vertices: frame by frame
            ts = [m.tangents for m in src[1]]
            fb = None if any(t.fallback is None for t in ts) else np.concatenate(
                [t.fallback for t in ts])
            return Tangents(*(np.concatenate([getattr(t, k) for t in ts])
                              for k in ("p_u", "p_v", "degenerate", "mirrored")), fallback=fb)
        return tangents(self)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounding box (min, max) of the vertices used by faces."""
        used = self.vertices[distinct(self.faces, len(self.vertices))]   # np.unique without numpy.ma
        return np.stack([used.min(0), used.max(0)])

    @cached_property
    def scale(self) -> float:
        """Diagonal of the bounding box (the scene size that tolerances refer to): computed
        once (``bounds`` finds the used vertices), the mesh being frozen."""
        return float(np.linalg.norm(np.diff(self.bounds, axis=0)))

    def transformed(self, matrix) -> "Mesh":
        """The mesh under the 4x4 affine ``matrix`` (world-from-object); normals use its
        inverse transpose, and faces are reversed if the matrix mirrors."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise InputError(f"{self.name}: transform: expected a finite 4x4 matrix, got {m.shape}")
        lin = m[:3, :3]
        det = np.linalg.det(lin)
        if abs(det) < 1e-300:
            raise InputError(f"{self.name}: transform: matrix is singular")
        v = self.vertices @ lin.T + m[:3, 3]
        n = self.normals @ np.linalg.inv(lin)
        f = self.faces[:, ::-1] if det < 0 else self.faces
        out = Mesh(v, f, self.uv, n, self.name)
        k = float(lin[0, 0])
        done = self.__dict__.get("tangents")
        if done is not None and done.fallback is not None and k > 0 and np.array_equal(lin, k * np.eye(3)):
            # dp/du scales with the mesh, the area weights' ratios and the normals stay
            out.__dict__["_tangent_source"] = ("scaled", done, k)
        return out


def _normalize_or(a, fallback):
    """``a`` normalised row by row; zero rows from ``fallback`` (an array, or a function
    that makes one: called only when some row is zero)."""
    norm = np.linalg.norm(a, axis=-1, keepdims=True)
    ok = norm > 1e-300
    out = np.divide(a, norm, out=np.zeros_like(a), where=ok)
    if ok.all():
        return out
    return np.where(ok, out, fallback() if callable(fallback) else fallback)


def smooth_normals(vertices, faces) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals: n_v = normalise(sum over faces at v of
    (p1 - p0) x (p2 - p0)); a vertex with only zero-area faces gets (0, 0, 1)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    t = v[f]
    cross = _cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])  # length = 2 * area: area weight
    acc = _scatter_add(f, cross, len(v))
    return _normalize_or(acc, np.array([0.0, 0.0, 1.0]))


def _cross(a, b):
    """np.cross of (..., 3) arrays, the same products and differences in the same order
    (bit-identical), 2-4x faster: column arithmetic instead of np.cross's axis moves."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(np.shape(a), np.shape(b)))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _scatter_add(index, values, size):
    """out[index[f, k]] += values[f] for every corner k: (size, C) from (F, K) and (F, C)."""
    idx = np.asarray(index).ravel()
    rep = np.repeat(values, index.shape[1], axis=0)
    return np.stack([np.bincount(idx, weights=rep[:, c], minlength=size)
                     for c in range(values.shape[1])], -1)


def tangents(mesh: Mesh) -> Tangents:
    """Per-corner tangents dp/du, dp/dv of ``mesh`` from its uvs (module docstring).

    Without uvs every face is degenerate. Corners whose vertex has no non-degenerate face
    get an orthonormal frame around the vertex normal (p_u, p_v unit, p_u x p_v = n).
    """
    v, f, n = mesh.vertices, mesh.faces, mesh.normals
    F, V = len(f), len(v)
    t = v[f]
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    if mesh.uv is None:
        duv1 = duv2 = np.zeros((F, 2))
    else:
        tuv = mesh.uv[f]
        duv1, duv2 = tuv[:, 1] - tuv[:, 0], tuv[:, 2] - tuv[:, 0]
    det = duv1[:, 0] * duv2[:, 1] - duv2[:, 0] * duv1[:, 1]
    degenerate = np.abs(det) <= 1e-12 * (np.sum(duv1 ** 2, 1) + np.sum(duv2 ** 2, 1))
    safe = np.where(degenerate, 1.0, det)[:, None]
    dpdu = (duv2[:, 1:2] * e1 - duv1[:, 1:2] * e2) / safe
    dpdv = (duv1[:, 0:1] * e2 - duv2[:, 0:1] * e1) / safe
    cross = _cross(e1, e2)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    mirrored = ~degenerate & (np.einsum("ij,ij->i", _cross(dpdu, dpdv), cross) < 0)
    degenerate |= area <= 0
    w = np.where(degenerate, 0.0, area)[:, None]

    # accumulate per (vertex, handedness): slot 2 v + mirrored
    slot = 2 * f + mirrored[:, None]
    acc = _scatter_add(slot, np.concatenate([w * dpdu, w * dpdv, w], 1), 2 * V)
    acc_u, acc_v, wsum = acc[:, :3], acc[:, 3:6], acc[:, 6]
    has = wsum > 0
    acc_u[has] /= wsum[has, None]
    acc_v[has] /= wsum[has, None]
    # a degenerate face's corners use the vertex's non-mirrored frame, else the mirrored one
    own = np.where(degenerate[:, None], 2 * f, slot)
    own = np.where(has[own], own, own ^ 1)
    pu, pv = acc_u[own], acc_v[own]
    ok = has[own]

    nc = n[f]
    pu = pu - np.sum(pu * nc, -1, keepdims=True) * nc
    pv = pv - np.sum(pv * nc, -1, keepdims=True) * nc
    # fallback frame: any unit vector perpendicular to n, then n x it
    ref = np.where(np.abs(nc[..., 0:1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    fu = _normalize_or(_cross(ref, nc), np.array([1.0, 0.0, 0.0]))
    fv = _cross(nc, fu)
    pu = np.where(ok[..., None], pu, fu)
    pv = np.where(ok[..., None], pv, fv)
    return Tangents(pu, pv, degenerate, mirrored, ~ok)


# ---------------------------------------------------------------------------------- uvs

def project_uv(vertices, faces, projection: str = "spherical"):
    """Generated uvs for a mesh without them: returns (vertices, faces, uv, corner_index)
    with vertices duplicated where the projection needs a seam.

    spherical   : u = atan2(y, x) / 2 pi, v = acos(-z / r) / pi about the bounding-box centre
    cylindrical : u = atan2(y, x) / 2 pi, v = (z - zmin) / (zmax - zmin), axis z
    box         : each face projected along its dominant normal axis into one cell of a
                  3 x 2 atlas (+x, +y, +z on the top row, -x, -y, -z below), no overlaps

    The wrapping projections make seam-crossing triangles continuous by adding 1 to their
    small u values, so u reaches slightly past 1 there (use repeat addressing).
    ``corner_index`` (F, 3) maps each new corner back to the original vertex.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if projection not in UV_PROJECTIONS:
        raise InputError(f"uv projection: expected one of {', '.join(UV_PROJECTIONS)}, "
                         f"got {projection!r}")
    used = v[distinct(f, len(v))]
    lo, hi = used.min(0), used.max(0)
    c = 0.5 * (lo + hi)
    d = v - c
    if projection == "box":
        t = v[f]
        fn = _cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        axis = np.argmax(np.abs(fn), axis=1)
        neg = fn[np.arange(len(f)), axis] < 0
        group = axis + 3 * neg  # 0..5: +x +y +z -x -y -z
        ext = np.maximum(hi - lo, 1e-300)
        q = (v - lo) / ext  # in [0, 1]^3
        # (a, b) tangent axes per group, chosen so that the image is not mirrored
        a_ax = np.array([1, 0, 0, 1, 0, 0])
        b_ax = np.array([2, 2, 1, 2, 2, 1])
        flip = np.array([False, True, False, True, False, True])
        g = np.repeat(group, 3)
        qc = q[f.ravel()]
        a = qc[np.arange(len(qc)), a_ax[g]]
        a = np.where(flip[g], 1 - a, a)
        b = qc[np.arange(len(qc)), b_ax[g]]
        cell_u = (g % 3).astype(float)
        cell_v = np.where(g < 3, 1.0, 0.0)
        pad = 0.02
        uvc = np.stack([(cell_u + pad + a * (1 - 2 * pad)) / 3,
                        (cell_v + pad + b * (1 - 2 * pad)) / 2], -1)
        key = f.ravel() * 6 + g
    else:
        u = np.mod(np.arctan2(d[:, 1], d[:, 0]) / (2 * np.pi), 1.0)
        if projection == "spherical":
            r = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
            vv = np.arccos(np.clip(-d[:, 2] / r, -1, 1)) / np.pi
        else:
            vv = (v[:, 2] - lo[2]) / max(hi[2] - lo[2], 1e-300)
        # a vertex on the axis has no longitude: each of its corners takes the mean u of
        # the face's other two corners (a vertex of its own per face)
        pole = (np.hypot(d[:, 0], d[:, 1]) <= 1e-9 * np.max(np.abs(d)))[f]
        uf = u[f]
        far = np.where(pole, np.nan, uf)
        wrap = (np.nanmax(far, 1, initial=-1.0, where=~pole)
                - np.nanmin(far, 1, initial=2.0, where=~pole)) > 0.5
        shift = wrap[:, None] & (uf < 0.5) & ~pole
        uf = uf + shift
        others = np.where(pole, 0.0, uf)
        cnt = np.maximum((~pole).sum(1, keepdims=True), 1)
        uf = np.where(pole, others.sum(1, keepdims=True) / cnt, uf)
        uvc = np.stack([uf.ravel(), vv[f].ravel()], -1)
        key = f.ravel() * 2 + shift.ravel()
        key = np.where(pole.ravel(), -1 - np.arange(f.size), key)
    uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
    corner = f.ravel()
    return (v[corner[first]], inv.reshape(f.shape).astype(np.int64), uvc[first],
            corner.reshape(f.shape))


def with_uv(mesh: Mesh, projection: str = "spherical") -> Mesh:
    """``mesh`` with generated uvs (``project_uv``); normals follow the split vertices."""
    v, f, uv, corner = project_uv(mesh.vertices, mesh.faces, projection)
    n = np.zeros_like(v)
    n[f.ravel()] = mesh.normals[corner.ravel()]
    return Mesh(v, f, uv, n, mesh.name)


# ----------------------------------------------------------------------------- loading

def load_mesh(path, uv_projection: str = "spherical") -> Mesh:
    """Read a mesh file (OBJ, PLY, STL, OFF, glTF/GLB, ... anything trimesh reads).

    Scenes are flattened with their node transforms. The file's uvs and normals are kept
    (trimesh may split vertices at uv seams); if any part lacks uvs the whole mesh gets
    ``project_uv(.., uv_projection)`` ("none": it is an error instead, naming the file;
    "keep": the mesh stays without uvs); without normals it gets smooth normals, after
    merging vertices at identical positions (an STL stores every triangle separately).
    Errors (missing file, not a mesh, no triangles, NaN or out-of-range data) raise
    ``InputError`` naming the file.
    """
    path = os.fspath(path)
    if uv_projection not in UV_PROJECTIONS + ("none", "keep"):
        raise InputError(f"uv projection: expected one of {', '.join(UV_PROJECTIONS)}, "
                         f"got {uv_projection!r}")
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file")
    try:
        import trimesh
    except ImportError:  # pragma: no cover - the mesh extra is missing
        raise InputError(f"{path}: reading mesh files needs trimesh "
                         "(pip install 'cltex[mesh]')") from None
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: not a readable mesh file ({msg})") from None

    parts = []
    if isinstance(loaded, trimesh.Scene):
        for node in loaded.graph.nodes_geometry:
            matrix, gname = loaded.graph[node]
            geom = loaded.geometry.get(gname)
            if isinstance(geom, trimesh.Trimesh):
                parts.append((geom, np.asarray(matrix, np.float64)))
    elif isinstance(loaded, trimesh.Trimesh):
        parts.append((loaded, np.eye(4)))
    parts = [(g, m) for g, m in parts if len(g.faces) and len(g.vertices)]
    if not parts:
        raise InputError(f"{path}: not a mesh, expected triangles but the file has none")

    verts, faces, uvs, normals = [], [], [], []
    offset = 0
    for g, m in parts:
        v = np.asarray(g.vertices, np.float64)
        if not np.all(np.isfinite(v)):
            raise InputError(f"{path}: vertices: expected finite values, found NaN or infinity")
        f = np.asarray(g.faces, np.int64)
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise InputError(f"{path}: faces: vertex index out of range 0..{len(v) - 1}")
        lin = m[:3, :3]
        verts.append(v @ lin.T + m[:3, 3])
        faces.append((f[:, ::-1] if np.linalg.det(lin) < 0 else f) + offset)
        offset += len(v)
        uv = getattr(getattr(g, "visual", None), "uv", None)
        uvs.append(None if uv is None or len(uv) != len(v) else np.asarray(uv, np.float64))
        cache = getattr(g, "_cache", None)
        has_n = cache is not None and "vertex_normals" in cache.cache
        normals.append(np.asarray(g.vertex_normals, np.float64) @ np.linalg.inv(lin)
                       if has_n else None)
    v = np.concatenate(verts)
    f = np.concatenate(faces)
    uv = np.concatenate(uvs) if all(u is not None for u in uvs) else None
    n = np.concatenate(normals) if all(x is not None for x in normals) else None
    if n is not None and not np.all(np.isfinite(n)):
        n = None
    if uv is not None and not np.all(np.isfinite(uv)):
        uv = None
    if uv is None and n is None:
        v, f = _merge_positions(v, f)
    mesh = Mesh(v, f, uv, n, path)
    if uv is not None or uv_projection == "keep":
        return mesh
    if uv_projection == "none":
        raise InputError(f"{path}: no texture coordinates (uvs): the bake's target needs "
                         "its own uv layout (or set uv_projection to generate one)")
    return with_uv(mesh, uv_projection)


def _merge_positions(v, f):
    uniq, inv = np.unique(v, axis=0, return_inverse=True)
    return uniq, inv.reshape(-1)[f]


def concatenate(meshes, name: str = "scene") -> Mesh:
    """One mesh from several (uvs kept only if every mesh has them)."""
    meshes = list(meshes)
    if not meshes:
        raise InputError(f"{name}: empty mesh list, expected at least one mesh")
    off = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    uv = None
    if all(m.uv is not None for m in meshes):
        uv = np.concatenate([m.uv for m in meshes])
    out = Mesh(np.concatenate([m.vertices for m in meshes]),
               np.concatenate([m.faces + o for m, o in zip(meshes, off)]),
               uv, np.concatenate([m.normals for m in meshes]), name)
    if uv is not None or all(m.uv is None for m in meshes):   # each part's frame holds
        out.__dict__["_tangent_source"] = ("parts", tuple(meshes))
    return out


# the primitives live in mesh_primitives (imported last: they build on Mesh and with_uv)
from .mesh_primitives import box, cylinder, ico_sphere, plane, torus, uv_sphere  # noqa: E402
