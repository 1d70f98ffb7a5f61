"""Primitive meshes built in NumPy, with the uv conventions of ``cltex.gbuffer``.

The uv sphere is p(u, v) = (cos 2 pi u sin pi v, sin 2 pi u sin pi v, -cos pi v), the same
map as ``gbuffer.sphere_gbuffer``; the torus, plane, box and cylinder document their maps
below. Every primitive is re-exported from ``cltex.mesh``, where it used to be defined.
"""

from __future__ import annotations

import math

import numpy as np

from . import checks
from .mesh import MAX_SEGMENTS, Mesh, with_uv
from .stats import distinct

__all__ = ["uv_sphere", "ico_sphere", "torus", "plane", "box", "cylinder"]


def _grid(nu, nv):
    """Quad grid faces over an (nv + 1) x (nu + 1) vertex lattice, index i * (nu + 1) + j,
    two triangles per cell, counter-clockwise in (u, v)."""
    i, j = np.meshgrid(np.arange(nv), np.arange(nu), indexing="ij")
    a = (i * (nu + 1) + j).ravel()
    b, c, d = a + 1, a + nu + 2, a + nu + 1
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _lattice(nu, nv):
    u = np.linspace(0.0, 1.0, nu + 1)
    v = np.linspace(0.0, 1.0, nv + 1)
    return np.meshgrid(u, v, indexing="xy")  # (nv + 1, nu + 1) each


def uv_sphere(radius: float = 1.0, segments: int = 64, rings: int = 32) -> Mesh:
    """Sphere with the map of ``gbuffer.sphere_frame``: p = r (cos 2 pi u sin pi v,
    sin 2 pi u sin pi v, -cos pi v). The u = 0/1 seam is duplicated; each pole is one
    vertex per segment at u = (j + 1/2) / segments, with one triangle per segment."""
    nu = checks.integer("segments", segments, 3, MAX_SEGMENTS)
    nv = checks.integer("rings", rings, 2, MAX_SEGMENTS)
    u, v = _lattice(nu, nv)
    u = u.copy()
    u[0, :-1] += 0.5 / nu  # south pole: kept triangles use columns 0..nu-1
    u[-1, 1:] -= 0.5 / nu  # north pole: columns 1..nu
    cu, su = np.cos(2 * np.pi * u), np.sin(2 * np.pi * u)
    cv, sv = np.cos(np.pi * v), np.sin(np.pi * v)
    sv[0], sv[-1] = 0.0, 0.0
    p = np.stack([cu * sv, su * sv, -cv], -1).reshape(-1, 3)
    f = _grid(nu, nv)
    # drop the zero-area triangle of each pole quad (and the unused pole vertex)
    rows = f // (nu + 1)
    pole = ((rows == 0).sum(1) == 2) | ((rows == nv).sum(1) == 2)
    f = f[~pole]
    uv = np.stack([u, v], -1).reshape(-1, 2)
    return _compact(radius * p, f, uv, p, "uv_sphere")


def _compact(v, f, uv, n, name):
    used = distinct(f, len(v))          # the used vertices, sorted
    remap = np.full(len(v), -1, np.int64)
    remap[used] = np.arange(len(used))
    return Mesh(v[used], remap[f], None if uv is None else uv[used],
                None if n is None else n[used], name)


def ico_sphere(radius: float = 1.0, subdivisions: int = 3, projection: str = "spherical") -> Mesh:
    """Icosahedron subdivided ``subdivisions`` times (20 * 4^s faces), projected onto the
    sphere, with spherical uvs (``project_uv``: same map as ``uv_sphere``; seam split,
    u slightly past 1 on seam triangles)."""
    s = checks.integer("subdivisions", subdivisions, 0, 8)
    g = (1 + math.sqrt(5)) / 2
    v = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
                  [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]],
                 np.float64)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]], np.int64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    # rotate vertex 0 onto +z so the poles of the spherical uvs are vertices
    a = v[0]
    k = np.cross(a, [0.0, 0.0, 1.0])
    k /= np.linalg.norm(k)
    ang = math.acos(a[2])
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rot = np.eye(3) + math.sin(ang) * kx + (1 - math.cos(ang)) * kx @ kx
    v = v @ rot.T
    for _ in range(s):
        edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        edges.sort(axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        mid = v[uniq[:, 0]] + v[uniq[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = inv.reshape(3, -1) + len(v)  # midpoints of edges 01, 12, 20
        v = np.concatenate([v, mid])
        a, b, c = f.T
        f = np.concatenate([np.stack([a, m[0], m[2]], 1), np.stack([b, m[1], m[0]], 1),
                            np.stack([c, m[2], m[1]], 1), np.stack(m, 1)])
    base = Mesh(radius * v, f, None, v, "ico_sphere")
    return with_uv(base, projection)


def torus(major_radius: float = 1.0, minor_radius: float = 0.35, major_segments: int = 64,
          minor_segments: int = 32) -> Mesh:
    """Torus about the z axis: p(u, v) = ((R + r cos 2 pi v) cos 2 pi u,
    (R + r cos 2 pi v) sin 2 pi u, r sin 2 pi v), seams at u = 0 and v = 0 duplicated."""
    nu = checks.integer("major_segments", major_segments, 3, MAX_SEGMENTS)
    nv = checks.integer("minor_segments", minor_segments, 3, MAX_SEGMENTS)
    u, v = _lattice(nu, nv)
    cu, su = np.cos(2 * np.pi * u), np.sin(2 * np.pi * u)
    cv, sv = np.cos(2 * np.pi * v), np.sin(2 * np.pi * v)
    R, r = float(major_radius), float(minor_radius)
    p = np.stack([(R + r * cv) * cu, (R + r * cv) * su, r * sv], -1).reshape(-1, 3)
    n = np.stack([cv * cu, cv * su, sv], -1).reshape(-1, 3)
    uv = np.stack([u, v], -1).reshape(-1, 2)
    return Mesh(p, _grid(nu, nv), uv, n, "torus")


def plane(size=(1.0, 1.0), segments=(1, 1), center=(0.0, 0.0, 0.0)) -> Mesh:
    """The rectangle p(u, v) = center + ((u - 1/2) sx, (v - 1/2) sy, 0), normal +z,
    so p_u = (sx, 0, 0), p_v = (0, sy, 0); ``segments`` quads along x and y."""
    sx, sy = np.broadcast_to(np.asarray(size, np.float64), (2,))
    segs = np.broadcast_to(np.asarray(segments), (2,))
    nu = checks.integer("segments", segs[0], 1, MAX_SEGMENTS)
    nv = checks.integer("segments", segs[1], 1, MAX_SEGMENTS)
    u, v = _lattice(nu, nv)
    c = np.asarray(center, np.float64)
    p = np.stack([(u - 0.5) * sx, (v - 0.5) * sy, np.zeros_like(u)], -1).reshape(-1, 3) + c
    uv = np.stack([u, v], -1).reshape(-1, 2)
    n = np.tile([0.0, 0.0, 1.0], (len(p), 1))
    return Mesh(p, _grid(nu, nv), uv, n, "plane")


def box(size=(1.0, 1.0, 1.0), center=(0.0, 0.0, 0.0)) -> Mesh:
    """Axis-aligned box, 4 vertices per face (flat normals), each face a uv island in a
    3 x 2 atlas (+x, +y, +z top row, -x, -y, -z bottom row), no island overlaps."""
    s = np.broadcast_to(np.asarray(size, np.float64), (3,))
    c = np.asarray(center, np.float64)
    verts, faces, uvs, norms = [], [], [], []
    pad = 0.02
    for g in range(6):
        ax, sign = g % 3, (1.0 if g < 3 else -1.0)
        a, b = [(1, 2), (2, 0), (0, 1)][ax]  # (a, b, ax) right-handed
        if sign < 0:
            a, b = b, a
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float64)
        p = np.zeros((4, 3))
        p[:, ax] = sign
        p[:, a] = corners[:, 0]
        p[:, b] = corners[:, 1]
        verts.append(c + 0.5 * s * p)
        n = np.zeros((4, 3))
        n[:, ax] = sign
        norms.append(n)
        cu, cv = g % 3, (1 if g < 3 else 0)
        q = 0.5 * (corners + 1)
        uvs.append(np.stack([(cu + pad + q[:, 0] * (1 - 2 * pad)) / 3,
                             (cv + pad + q[:, 1] * (1 - 2 * pad)) / 2], -1))
        faces.append(np.array([[0, 1, 2], [0, 2, 3]]) + 4 * g)
    return Mesh(np.concatenate(verts), np.concatenate(faces), np.concatenate(uvs),
                np.concatenate(norms), "box")


def cylinder(radius: float = 1.0, height: float = 2.0, segments: int = 64,
             caps: bool = True) -> Mesh:
    """Cylinder about the z axis, z in [-h/2, h/2]. The side is the island
    u = angle / 2 pi, v in [0, 1/2] (seam duplicated); the caps are discs of radius 0.24
    centred at uv (0.25, 0.75) (bottom) and (0.75, 0.75) (top), seen from outside."""
    nu = checks.integer("segments", segments, 3, MAX_SEGMENTS)
    r, h = float(radius), float(height)
    u, v = _lattice(nu, 1)
    cu, su = np.cos(2 * np.pi * u), np.sin(2 * np.pi * u)
    p = np.stack([r * cu, r * su, (v - 0.5) * h], -1).reshape(-1, 3)
    n = np.stack([cu, su, np.zeros_like(u)], -1).reshape(-1, 3)
    uv = np.stack([u, 0.5 * v], -1).reshape(-1, 2)
    verts, faces, uvs, norms = [p], [_grid(nu, 1)], [uv], [n]
    if caps:
        ang = 2 * np.pi * np.arange(nu) / nu
        ca, sa = np.cos(ang), np.sin(ang)
        for top in (False, True):
            z = 0.5 * h if top else -0.5 * h
            ring = np.stack([r * ca, r * sa, np.full(nu, z)], -1)
            cp = np.concatenate([[[0.0, 0.0, z]], ring])
            off = sum(len(x) for x in verts)
            k = np.arange(nu)
            tri = np.stack([np.zeros(nu, np.int64), 1 + k, 1 + (k + 1) % nu], 1)
            if not top:
                tri = tri[:, [0, 2, 1]]
            cx = 0.75 if top else 0.25
            # mirror the bottom cap in u so that it is not mirrored seen from below
            mu = 1.0 if top else -1.0
            cuv = np.concatenate([[[cx, 0.75]], np.stack([cx + mu * 0.24 * ca,
                                                          0.75 + 0.24 * sa], -1)])
            verts.append(cp)
            faces.append(tri + off)
            uvs.append(cuv)
            norms.append(np.tile([0.0, 0.0, 1.0 if top else -1.0], (nu + 1, 1)))
    return Mesh(np.concatenate(verts), np.concatenate(faces), np.concatenate(uvs),
                np.concatenate(norms), "cylinder")
