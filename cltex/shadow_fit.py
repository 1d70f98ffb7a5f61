"""Where a shadow map looks and how large it is: sized by the scene, as the mirror's capture.

A map only has to cover what the camera sees of the surfaces a caster can darken. From a
sparse grid of the view's hit pixels (``receiver_samples``: world position, object, and
the pixel's world size), each object is asked which samples it could shadow:

* a planar object (all faces parallel): the samples on its far side from the light,
  inside its outline seen from the light;
* any other object: the samples inside its outline seen from the light (directional:
  its light-space rectangle; point: the cone of its bounding sphere) and farther from the
  light than its nearest point. A convex closed primitive (sphere, icosphere, box,
  cylinder) or a plane cannot shadow itself (its far side is already dark: n . L < 0), so
  its own samples do not count.

The objects with such samples are the map's casters (only they are drawn); a light with
none gets no map. A directional light's orthographic map covers the samples' light-space
rectangle, grown by the grid's spacing and the filter's reach; its texel is the median
world size of those samples' pixels (texels match pixels where the shadows fall, as the
capture's face size matches the mirror's pixels), or ``ShadowSpec.size`` texels on the
rectangle's longer side; at most ``MAX_AUTO`` texels a side. A point light's cube face is
N = median(2 z / pixel size) over the samples (z the distance along the face's axis), at
most ``MAX_AUTO_CUBE``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import OrthoCamera
from .scene import ShadowSpec
from .shadow import PCSS_MAX_RADIUS, cube_cameras
from .stats import median

__all__ = ["Plan", "receiver_samples", "plan", "MAX_AUTO", "MAX_AUTO_CUBE", "SAMPLES",
           "CONVEX_PRIMITIVES", "DEFAULT_SUN_DEGREES", "DEFAULT_POINT_RADIUS"]

MAX_AUTO = 2048            # texels a side of a map sized by the scene
MAX_AUTO_CUBE = 1024       # ... of a cube face
SAMPLES = 1 << 13          # receiver samples per view, about
CONVEX_PRIMITIVES = ("sphere", "icosphere", "box", "cylinder")
DEFAULT_SUN_DEGREES = 0.53      # PCSS: the sun's angular diameter
DEFAULT_POINT_RADIUS = 0.05     # PCSS: a point light's radius (world units)


@dataclass(frozen=True, eq=False)
class Plan:
    """What ``shadow.build`` draws: ``cameras`` (one OrthoCamera or six cube cameras),
    ``width`` x ``height`` texels a view, the scene mesh's ``faces`` of the ``casters``,
    ``light_size`` (PCSS: tan of half the sun's diameter, or the point light's radius),
    ``zmin`` (the nearest caster's depth from the map's eye)."""

    cameras: tuple
    width: int
    height: int
    faces: np.ndarray
    casters: tuple
    light_size: float
    zmin: float


@dataclass(frozen=True, eq=False)
class Samples:
    """Receiver samples: ``position`` (M, 3) float64, ``object`` (M,), ``pixel`` (M,) the
    world size of each sample's pixel, ``stride`` the grid's spacing in pixels."""

    position: np.ndarray
    object: np.ndarray
    pixel: np.ndarray
    stride: int


def receiver_samples(mesh, frame, obj, camera, height: int, *, runtime=None,
                     samples: int = SAMPLES) -> Samples:
    """Every ``stride``-th hit pixel in rows and columns of the canvas ``frame``
    (``raster.visibility`` of ``mesh`` by cameras like ``camera``, each view ``height``
    pixels high; ``obj`` its object per pixel), about ``samples`` of them. Positions and
    depths from the frame's barycentric planes on the host (float64, a few thousand
    points: no kernel launch): b_j = q_j / sum_i q_i, depth = 1 / sum_i q_i in
    perspective (``raster_attributes``' formulas)."""
    W, H = frame.width, int(height)
    hits = obj >= 0
    stride = max(1, int(math.sqrt(np.count_nonzero(hits) / max(samples, 1))))
    # the hit pixels of the grid of every stride-th row and column, in canvas order (the
    # grid's few thousand pixels tested, not a division of every hit pixel's index)
    grid = (np.arange(0, len(obj) // W, stride)[:, None] * W
            + np.arange(0, W, stride)[None, :]).ravel()
    pick = grid[hits[grid]]
    if not len(pick):
        pick = np.flatnonzero(hits)[:1]
    t = frame.winner[pick].astype(np.int64)
    r, c = np.divmod(pick, W)
    dx = (c - frame.tri_i[0, t]).astype(np.float64)
    dy = (r - frame.tri_i[1, t]).astype(np.float64)
    tq = frame.tri_q[:, t].astype(np.float64)
    q = np.stack([tq[3 * j] * dx + tq[3 * j + 1] * dy + tq[3 * j + 2] for j in range(3)], 1)
    total = q.sum(axis=1)
    corners = mesh.vertices[mesh.faces[frame.face[t]]]              # (M, 3 corners, 3)
    pos = np.einsum("mj,mjc->mc", q / total[:, None], corners)
    if isinstance(camera, OrthoCamera):
        pixel = np.full(len(pick), 2 * camera.half_height() / H)
    else:
        pixel = (1.0 / total) * 2 * camera.half_height() / H
    return Samples(pos, obj[pick], pixel, stride)


def _planar(vertices, faces) -> tuple | None:
    """(point, unit normal) if every face of the mesh lies in one plane, else None."""
    v = np.asarray(vertices, np.float64)
    if len(faces) == 0:
        return None
    c = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    big = np.argmax(np.einsum("ij,ij->i", c, c))
    n = c[big] / max(np.linalg.norm(c[big]), 1e-300)
    scale = max(float(np.ptp(v, axis=0).max()), 1e-300)
    if np.abs((v - v[0]) @ n).max() > 1e-6 * scale:
        return None
    return v[0], n


def _objects(prep):
    """Per object: (vertices, planar (point, normal) or None, self-shadowing)."""
    out = []
    for o, m in zip(prep.objects, prep.meshes):
        pl = _planar(m.vertices, m.faces)
        out.append((np.asarray(m.vertices, np.float64), pl,
                    pl is None and o.mesh not in CONVEX_PRIMITIVES))
    return out


def _receivers_directional(objs, s: Samples, L, right, up, fwd):
    su, sv, sd = s.position @ right, s.position @ up, s.position @ fwd
    recv = np.zeros(len(su), bool)
    casters, dmin = [], math.inf
    for o, (v, pl, selfish) in enumerate(objs):
        u, w, d = v @ right, v @ up, v @ fwd
        inside = (su >= u.min()) & (su <= u.max()) & (sv >= w.min()) & (sv <= w.max())
        if pl is not None:
            p0, n = pl
            side = np.sign(n @ L) or 1.0
            inside &= (s.position - p0) @ n * side < -1e-9 * max(np.ptp(v), 1.0)
        else:
            inside &= sd > d.min()
        if not selfish:
            inside &= s.object != o
        if inside.any():
            recv |= inside
            casters.append(o)
            dmin = min(dmin, float(d.min()))
    return recv, casters, dmin, su, sv


def _extent(spec, taps_pad, du, dv, pixel):
    """(texel, width, height) of a map of the rectangle du x dv."""
    if spec.size:
        t = max(du, dv) / max(spec.size - 2 * taps_pad, 1)
    else:
        t = median(pixel)
        t = max(t, max(du, dv) / (MAX_AUTO - 2 * taps_pad))
    t = max(t, 1e-9)
    return t, int(math.ceil(du / t)) + 2 * taps_pad, int(math.ceil(dv / t)) + 2 * taps_pad


def _pad(spec: ShadowSpec) -> int:
    if spec.filter == "pcss":
        return int(PCSS_MAX_RADIUS) + 2
    if spec.filter == "pcf":
        return spec.kernel // 2 + 2
    return 1


def plan(prep, face_object, light, spec: ShadowSpec, samples: Samples) -> Plan | None:
    """The map of ``light`` (a ``shade.Light``) for a view whose receivers are ``samples``
    (``receiver_samples``); None when nothing in view can be shadowed (or the filter is
    "off"). ``face_object`` maps the scene mesh's faces to objects (``SceneMesh``)."""
    if spec.filter == "off" or not len(samples.position):
        return None
    objs = _objects(prep)
    if light.kind == "directional":
        return _plan_directional(objs, face_object, light, spec, samples)
    return _plan_point(objs, face_object, light, spec, samples)


def _plan_directional(objs, face_object, light, spec, s):
    L = np.asarray(light.vector, np.float64)
    upv = (0.0, 0.0, 1.0) if abs(L[2]) < 0.99 else (0.0, 1.0, 0.0)
    _, fwd, right, up = OrthoCamera((0.0, 0.0, 0.0), tuple(-L), upv, 1.0).basis()
    recv, casters, dmin, su, sv = _receivers_directional(objs, s, L, right, up, fwd)
    if not casters:
        return None
    grow = s.stride * float(s.pixel[recv].max())        # the grid's spacing
    u0, u1 = su[recv].min() - grow, su[recv].max() + grow
    v0, v1 = sv[recv].min() - grow, sv[recv].max() + grow
    pad = _pad(spec)
    t, W, H = _extent(spec, pad, u1 - u0, v1 - v0, s.pixel[recv])
    uc, vc = (u0 + u1) / 2, (v0 + v1) / 2
    scale = max(float(np.ptp(np.concatenate([v for v, _, _ in objs]), axis=0).max()), 1.0)
    d_eye = dmin - 1e-3 * scale
    eye = uc * right + vc * up + d_eye * fwd
    cam = OrthoCamera(tuple(eye), tuple(eye + fwd), tuple(up), H * t)
    deg = DEFAULT_SUN_DEGREES if spec.light_size < 0 else spec.light_size
    faces = np.flatnonzero(np.isin(face_object, casters))
    return Plan((cam,), W, H, faces, tuple(casters), math.tan(math.radians(deg) / 2),
                max(dmin - d_eye, 1e-6))


def _plan_point(objs, face_object, light, spec, s):
    lp = np.asarray(light.vector, np.float64)
    rel = s.position - lp
    dist = np.linalg.norm(rel, axis=1)
    unit = rel / np.maximum(dist, 1e-300)[:, None]
    recv = np.zeros(len(dist), bool)
    casters, zmin = [], math.inf
    for o, (v, pl, selfish) in enumerate(objs):
        c = (v.min(0) + v.max(0)) / 2
        r = float(np.linalg.norm(v - c, axis=1).max())
        dc = float(np.linalg.norm(c - lp))
        if dc > r:
            cos_cone = math.cos(math.asin(min(r / dc, 1.0)))
            inside = (unit @ ((c - lp) / dc) >= cos_cone) & (dist > dc - r)
        else:
            inside = np.ones(len(dist), bool)
        if pl is not None:
            p0, n = pl
            inside &= np.sign((s.position - p0) @ n) * np.sign((lp - p0) @ n) < 0
        if not selfish:
            inside &= s.object != o
        if inside.any():
            recv |= inside
            casters.append(o)
            zmin = min(zmin, max(dc - r, 0.0))
    if not casters:
        return None
    if spec.size:
        N = int(spec.size)
    else:
        major = np.abs(rel[recv]).max(axis=1)
        N = int(min(max(median(2 * major / s.pixel[recv]), 16), MAX_AUTO_CUBE))
        N = -(-N // 8) * 8
    radius = DEFAULT_POINT_RADIUS if spec.light_size < 0 else spec.light_size
    faces = np.flatnonzero(np.isin(face_object, casters))
    return Plan(tuple(cube_cameras(lp)), N, N, faces, tuple(casters), radius,
                max(zmin, 1e-3))
