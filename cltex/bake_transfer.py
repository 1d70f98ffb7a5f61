"""High-to-low baking ("selected to active"): the detail of a high-poly ``high`` mesh
transferred onto a low-poly target's uv layout, as Blender's, xNormal's and Marmoset's
bakers do.

The source G-buffer (``cast``). For every texel of the target's uv G-buffer (a band of
``raster_uv.UVLayout``) with position p, unit interpolated normal n, face f and
barycentrics b on the target, a ray is cast in NumPy (``cltex.raycast``: Embree through
embreex, or a BVH of NumPy's) against the high mesh:

    no cage:  origin o = p + e n, direction -n            (e = ``extrusion``)
    cage:     origin o = c = sum_k b_k C_k (the cage face f's corners), direction
              (p - c) / |p - c| (-n where the cage point is the target's own)

and takes the nearest hit within ``max_ray_distance`` of o, as Blender's baker does
(``cage_extrusion``, ``max_ray_distance``). Its signed distance from the target along the
ray, d = |p - o| - t, is > 0 where the high surface lies outside the target (the
displacement a ``height`` bake writes). A texel whose ray finds nothing is a miss: counted,
reported and filled by the margin (``fill``).

Defaults, for a user who sets neither: e = 2% of the target's bounding-box diagonal (a
cage just outside a low-poly mesh that approximates the sculpt), the reach 2 e (rays search
the shell |d| <= e). Blender's own defaults, extrusion 0 and max_ray_distance 0
(unlimited), are those values set explicitly: 0 means unlimited, as in Blender.

The per-texel work after the cast runs in kernels (kernels/bake_transfer.cl,
``normal_rgb``): the high mesh's interpolated vertex normal at the hit, written in the
target's MikkTSpace frame at (f, b) (``cltex.mikktspace``, the exact inverse of how
glTF, Blender and cltex's renderer read a map) or in its object space, swizzled as
Blender's ``normal_r/g/b`` (``swizzle``) and encoded (c + 1) / 2. ``normal_rgb_reference``
is the same in float64 NumPy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import checks, device, mikktspace
from .errors import InputError
from .raycast import Hits

__all__ = ["NORMAL_SPACES", "SWIZZLE_AXES", "Transfer", "SourceHits", "transfer", "cast",
           "high_points", "high_normals", "normal_rgb", "normal_rgb_reference", "fill",
           "swizzle_codes", "DEFAULT_EXTRUSION", "MAX_REACH", "KERNEL_FILE"]

KERNEL_FILE = "bake_transfer.cl"
NORMAL_SPACES = ("tangent", "object")
SWIZZLE_AXES = ("+x", "+y", "+z", "-x", "-y", "-z")
DEFAULT_EXTRUSION = 0.02          # x the target's bounding-box diagonal, when not given
MAX_REACH = 1e3                   # extrusion, max_ray_distance: at most this x the meshes'
                                  # size (float32 rays keep their precision)


def _diagonal(mesh) -> float:
    v = mesh.vertices
    return float(np.linalg.norm(v.max(0) - v.min(0))) if len(v) else 0.0


@dataclass(frozen=True, eq=False)
class Transfer:
    """What a high-to-low bake casts against: ``high`` (its ``caster``), the ``low`` target,
    an optional ``cage`` (as many triangles as ``low``), ``extrusion`` and the ray's reach
    ``max_distance`` (inf: unlimited), both world units."""

    high: object
    low: object
    cage: object
    extrusion: float
    max_distance: float
    caster: object


def transfer(high, low, *, extrusion=None, max_ray_distance=None, cage=None,
             backend: str = "auto", name: str = "high") -> Transfer:
    """A ``Transfer`` of ``high`` onto ``low`` (``cltex.mesh.Mesh`` objects, world space).
    ``extrusion`` None: ``DEFAULT_EXTRUSION`` x the target's diagonal; ``max_ray_distance``
    None: 2 x extrusion, 0: unlimited. Errors name ``name`` (the job key of the high mesh):
    a high mesh whose bounding box misses the target's (grown by the reach), a cage whose
    triangle count is not the target's."""
    from .raycast import RayCaster

    e = DEFAULT_EXTRUSION * _diagonal(low) if extrusion is None else \
        checks.number("extrusion", extrusion, lo=0.0)
    if max_ray_distance is None:
        reach = 2.0 * e if e > 0 else math.inf
    else:
        reach = checks.number("max_ray_distance", max_ray_distance, lo=0.0) or math.inf
    size = max(_diagonal(low), _diagonal(high), 1e-30)
    for key, v in (("extrusion", e), ("max_ray_distance", reach)):
        if math.isfinite(v) and v > MAX_REACH * size:
            raise InputError(f"{key}: expected at most {MAX_REACH:g} x the meshes' size "
                             f"({MAX_REACH * size:.6g} world units; 0 is unlimited), got {v:g}")
    if cage is not None and len(cage.faces) != len(low.faces):
        raise InputError(f"cage: {cage.name}: expected as many triangles as the target "
                         f"({len(low.faces)}), got {len(cage.faces)}")
    grow = (e if cage is None else _diagonal(cage)) + (0.0 if math.isinf(reach) else reach)
    lo_box = low.vertices.min(0) - grow
    hi_box = low.vertices.max(0) + grow
    if np.any(high.vertices.max(0) < lo_box) or np.any(high.vertices.min(0) > hi_box):
        raise InputError(f"{name}: {high.name}: does not overlap the target {low.name} "
                         "(their bounding boxes are apart): nothing to bake from")
    return Transfer(high, low, cage, float(e), float(reach),
                    RayCaster(high.vertices, high.faces, backend=backend))


@dataclass(frozen=True, eq=False)
class SourceHits(Hits):
    """The source G-buffer of n texels (``cast``), flat arrays: the rays' ``raycast.Hits``
    on the high mesh (face (n,) int32, -1 a miss; bary (n, 3) float32; t (n,) float32) and

    low_face (n,) int32, low_bary (n, 3) float32   where each texel lies on the target
    distance (n,) float32 signed distance of the hit from the target along the ray (> 0:
              outside), 0 on a miss
    origin, direction (n, 3) float32: the rays
    """

    low_face: np.ndarray
    low_bary: np.ndarray
    distance: np.ndarray
    origin: np.ndarray
    direction: np.ndarray

    def __len__(self) -> int:
        return len(self.face)


def cast(tr: Transfer, position, normal, low_face, low_bary) -> SourceHits:
    """Cast the rays of n target points: ``position`` and unit ``normal`` (n, 3) (a uv
    G-buffer's, flattened), their target faces (n,) and barycentrics (n, 3)."""
    # float32 throughout: the rays are float32 for Embree anyway (positions to ~1e-7 x
    # the scene's size), and a 2048^2 bake's 3M texels stay 36 MB an array
    p = np.asarray(position, np.float32)
    nrm = mikktspace.unit(np.asarray(normal, np.float32))
    f = np.asarray(low_face, np.int32)
    b = np.asarray(low_bary, np.float32)
    if tr.cage is None:
        d = -nrm
        o = p - np.float32(tr.extrusion) * d
        back = np.float32(tr.extrusion)
    else:
        corners = tr.cage.vertices[tr.cage.faces[f]].astype(np.float32)
        o = np.einsum("nk,nkj->nj", b, corners)
        v = p - o
        back = np.linalg.norm(v, axis=-1)
        d = np.where(back[:, None] > 1e-12, v / np.maximum(back, 1e-30)[:, None], -nrm)
    tmax = np.float32(tr.max_distance) if math.isfinite(tr.max_distance) else None
    h = tr.caster.first_hit(o, d, tmax)
    hit = h.face >= 0
    dist = np.where(hit, back - h.t, np.float32(0)).astype(np.float32)
    return SourceHits(face=h.face.astype(np.int32, copy=False),
                      bary=h.bary.astype(np.float32, copy=False),
                      t=h.t.astype(np.float32, copy=False), low_face=f, low_bary=b,
                      distance=dist, origin=o, direction=d.astype(np.float32))


def high_points(tr: Transfer, hits: SourceHits) -> np.ndarray:
    """(n, 3) float64 positions of the hits on the high mesh (the rays' origin + t dir)."""
    t = np.where(hits.hit, hits.t, 0.0)[:, None]
    return hits.origin.astype(np.float64) + t * hits.direction.astype(np.float64)


def high_normals(tr: Transfer, hits: SourceHits) -> np.ndarray:
    """(n, 3) float64 unit interpolated vertex normals of the high mesh at the hits (the
    target's ray direction reversed on a miss)."""
    f = np.maximum(hits.face, 0)
    n = np.einsum("nk,nkj->nj", hits.bary.astype(np.float64), tr.high.normals[tr.high.faces[f]])
    return np.where(hits.hit[:, None], mikktspace.unit(n), -hits.direction.astype(np.float64))


def swizzle_codes(swizzle=("+x", "+y", "+z"), green: str = "opengl") -> tuple:
    """(axes (3,) ints, signs (3,) floats) of a Blender-style swizzle: output channel k is
    sign_k c[axis_k]; ``green`` "directx" negates the green channel after it."""
    if len(swizzle) != 3:
        raise InputError(f"swizzle: expected three axes of {', '.join(SWIZZLE_AXES)}, "
                         f"got {list(swizzle)!r}")
    axes, signs = [], []
    for k, s in enumerate(swizzle):
        checks.choice(f"swizzle[{k}]", s, SWIZZLE_AXES)
        axes.append("xyz".index(s[1]))
        signs.append(-1.0 if s[0] == "-" else 1.0)
    if sorted(axes) != [0, 1, 2]:
        raise InputError(f"swizzle: expected each of x, y, z once, got {list(swizzle)!r}")
    checks.choice("green", green, ("opengl", "directx"))
    if green == "directx":
        signs[1] = -signs[1]
    return tuple(axes), tuple(signs)


def _world_to_object(matrix) -> np.ndarray:
    """World -> object for normals: A^T of the world-from-object linear part A (normals
    go object -> world by A^-T)."""
    return np.asarray(matrix, np.float64)[:3, :3].T


def _tables(rt, tr: Transfer):
    def high():
        return rt.to_device(np.ascontiguousarray(tr.high.normals[tr.high.faces], np.float32))

    return (device.cached(rt, tr.high, "transfer.normals", high),
            mikktspace.frames_buffer(rt, tr.low))


def normal_rgb(tr: Transfer, hits: SourceHits, *, space: str = "tangent",
               swizzle=("+x", "+y", "+z"), green: str = "opengl", object_matrix=None,
               runtime=None) -> np.ndarray:
    """(n, 3) float32 normal-map RGB of the hits (kernels/bake_transfer.cl): the high
    mesh's normal in the target's MikkTSpace frame (``space`` "tangent") or object space
    (world -> object through ``object_matrix``, the target's world-from-object 4 x 4;
    identity if None); a miss (0.5, 0.5, 1) / 0."""
    from .runtime import resolve

    checks.choice("normal_space", space, NORMAL_SPACES)
    axes, signs = swizzle_codes(swizzle, green)
    W = _world_to_object(np.eye(4) if object_matrix is None else object_matrix)
    n = len(hits)
    out = np.empty((n, 3), np.float32)
    if n == 0:
        return out
    rt = resolve(runtime)
    with rt.lock:
        hn, lt = _tables(rt, tr)
        ins = [rt.to_device(np.ascontiguousarray(a)) for a in
               (hits.face, hits.bary, hits.low_face, hits.low_bary)]
        ob = device.host_buffer(rt, out, write=True)
        kern = rt.kernel(KERNEL_FILE, "transfer_normal_rgb")
        args = (np.int32(n), ins[0], ins[1], hn, np.int32(len(tr.high.faces)), ins[2], ins[3],
                lt, np.int32(len(tr.low.faces)), np.int32(NORMAL_SPACES.index(space)),
                *map(np.float32, W.reshape(-1)), *map(np.int32, axes), *map(np.float32, signs),
                ob)
        device.enqueue(rt, kern, args, n, 64)
        device.read_back(rt, ob, out)
    return out


def normal_rgb_reference(tr: Transfer, hits: SourceHits, *, space: str = "tangent",
                         swizzle=("+x", "+y", "+z"), green: str = "opengl",
                         object_matrix=None) -> np.ndarray:
    """``normal_rgb`` in float64 NumPy."""
    axes, signs = swizzle_codes(swizzle, green)
    nh = high_normals(tr, hits)
    if space == "tangent":
        T, s, N = mikktspace.frames_at(mikktspace.corner_frames(tr.low), hits.low_face,
                                       hits.low_bary)
        c = mikktspace.from_world(nh, T, s, N)
        miss = np.array([0.0, 0.0, 1.0])
    else:
        W = _world_to_object(np.eye(4) if object_matrix is None else object_matrix)
        c = mikktspace.unit(nh @ W.T)
        miss = np.array([-1.0, -1.0, -1.0])
    c = np.where(hits.hit[:, None], c, miss)
    sw = np.stack([signs[k] * c[:, axes[k]] for k in range(3)], -1)
    return np.where(hits.hit[:, None], 0.5 * (sw + 1.0), 0.5 * (miss + 1.0))


def fill(values, valid, steps: int, keep=None) -> np.ndarray:
    """``values`` (H, W[, C]) with every texel not ``valid`` (H, W) within ``steps``
    texels (Chebyshev) of a valid one set to the nearest valid texel's value (the margin's
    repeated 3 x 3 dilation, ``raster_uv.dilate``: misses inside an island are filled
    by their neighbours as the margin fills past the island's edge). Texels outside
    ``keep`` (the layout's islands + margin; None: all) are left as they were."""
    from .raster_uv import dilate

    h, w = valid.shape
    idx = np.where(valid.reshape(-1), np.arange(h * w, dtype=np.int32), np.int32(-1))
    src = dilate(idx, w, h, steps)
    todo = (src >= 0) & ~valid.reshape(-1)
    if keep is not None:
        todo &= keep.reshape(-1)
    flat = values.reshape((h * w,) + values.shape[2:])
    flat[todo] = flat[src[todo]]
    return values
