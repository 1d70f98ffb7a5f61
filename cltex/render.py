"""Rendering a scene: mesh G-buffer (NumPy) -> bump, albedo, shading, reflection (kernels).

Pipeline for one view (``shade_view``):
  1. rasterise every object into one G-buffer (``raster.rasterize``), object id per pixel;
  2. per object: normals (bumped by ``bump.perturb_normals`` where its material has a bump),
     albedo (constant or a noise pattern at the world position), Lambert + Blinn-Phong
     (``shade.shade``, linear light), then (1 - reflectivity) of that plus the environment
     from ``reflect.reflect_shade``: along r = 2 (n . v) n - v (mirror), or refracted and
     reflected with Schlick's Fresnel for glass (``ior`` > 0);
  3. the environment along the camera ray where nothing was hit (skybox);
  4. resolve supersampling, encode sRGB (IEC 61966-2-1).

Mirror-like objects (reflectivity >= 0.5) are shaded with the lecture's two-pass method:
the rest of the scene is first rendered from the object's centre into a cube map with six
90-degree cameras (``capture_cube``), so the other objects appear in its reflection; the
distant environment is used for everything else. No shadows, no inter-reflection beyond
that one bounce: the method's known limits (see README).

World space is right-handed with +Z up; environment maps use OpenGL's +Y up, so
directions are mapped with ``ENV_FROM_WORLD`` (world +Z -> environment +Y).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from . import envmap, mesh as meshes
from .errors import InputError
from .gbuffer import Camera, GBuffer
from .noise import Noise, noise_at
from .scene import PRIMITIVES, MaterialSpec, NoiseSpec, ObjectSpec, Scene

ENV_FROM_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
MIRROR_THRESHOLD = 0.5     # reflectivity from which an object gets its own captured cube map
DEFAULT_MATERIAL = MaterialSpec()

# OpenGL cube faces as (forward, up) in environment space (conventions.md section 2):
# texel (s, t) of face +X looks along (1, -(2t - 1), -(2s - 1)), so s runs along -Z and
# t (down the image) along -Y.
_FACE_AXES = (
    ((1, 0, 0), (0, 1, 0)), ((-1, 0, 0), (0, 1, 0)),
    ((0, 1, 0), (0, 0, -1)), ((0, -1, 0), (0, 0, 1)),
    ((0, 0, 1), (0, 1, 0)), ((0, 0, -1), (0, 1, 0)),
)


def _noise(spec: NoiseSpec) -> Noise:
    extra = {}
    if spec.pattern_frequency >= 0:
        extra["pattern_frequency"] = spec.pattern_frequency
    if spec.distortion >= 0:
        extra["distortion"] = spec.distortion
    return Noise(pattern=spec.pattern, octaves=spec.octaves, frequency=spec.frequency,
                 lacunarity=spec.lacunarity, gain=spec.gain, seed=spec.seed, **extra)


def transform_matrix(obj: ObjectSpec) -> np.ndarray:
    """World-from-object 4x4: scale, then rotate about x, y, z (degrees), then translate."""
    s = np.broadcast_to(np.asarray(obj.scale, np.float64), (3,))
    rx, ry, rz = (math.radians(a) for a in obj.rotate)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    m = np.eye(4)
    m[:3, :3] = Rz @ Ry @ Rx @ np.diag(s)
    m[:3, 3] = obj.translate
    return m


def object_mesh(obj: ObjectSpec) -> meshes.Mesh:
    """The object's mesh in world space (a primitive of unit size, or a mesh file)."""
    if obj.mesh in PRIMITIVES:
        base = {"sphere": lambda: meshes.uv_sphere(segments=96, rings=48),
                "icosphere": lambda: meshes.ico_sphere(subdivisions=4),
                "torus": lambda: meshes.torus(),
                "plane": lambda: meshes.plane(),
                "box": lambda: meshes.box(),
                "cylinder": lambda: meshes.cylinder()}[obj.mesh]()
    else:
        base = meshes.load_mesh(obj.mesh)
    return base.transformed(transform_matrix(obj))


def environment(scene: Scene) -> envmap.EnvMap:
    spec = scene.environment
    if spec.kind == "file":
        return envmap.load(spec.file, spec.layout or None)
    return envmap.procedural(spec.kind, spec.size)


def _lights(scene: Scene):
    from .shade import Light

    return tuple(Light(l.kind, l.vector, l.color) for l in scene.lights)


@dataclass
class Prepared:
    """A scene made ready to render: world meshes per object, materials, environment."""

    scene: Scene
    objects: list
    meshes: list
    materials: list
    env: envmap.EnvMap
    lights: tuple


def prepare(scene: Scene) -> Prepared:
    if not scene.objects:
        raise InputError(f"{scene.source}: objects: the scene has no objects")
    mats = [scene.materials.get(o.material, DEFAULT_MATERIAL) for o in scene.objects]
    return Prepared(scene, list(scene.objects), [object_mesh(o) for o in scene.objects], mats,
                    environment(scene), _lights(scene))


def _env_lookup(env: envmap.EnvMap, world_dirs: np.ndarray, runtime) -> np.ndarray:
    d = np.asarray(world_dirs, np.float64) @ ENV_FROM_WORLD.T
    return envmap.sample(env, d.astype(np.float32), "seamless", runtime=runtime)[..., :3]


def _sub_gbuffer(gb: GBuffer, sel: np.ndarray) -> GBuffer:
    """The selected pixels as a (1, N) G-buffer: shading is per pixel, so order is free."""
    take = lambda a: np.ascontiguousarray(a[sel][None])
    return GBuffer(position=take(gb.position), normal=take(gb.normal), p_u=take(gb.p_u),
                   p_v=take(gb.p_v), uv=take(gb.uv), depth=take(gb.depth),
                   mask=np.ones((1, int(sel.sum())), np.float32), view_dir=take(gb.view_dir))


def _to_env_space(gb: GBuffer) -> GBuffer:
    """The G-buffer's vectors rotated into the environment's frame (+Y up)."""
    rot = lambda a: np.ascontiguousarray(a @ ENV_FROM_WORLD.T.astype(np.float32))
    return replace(gb, position=rot(gb.position), normal=rot(gb.normal), p_u=rot(gb.p_u),
                   p_v=rot(gb.p_v), view_dir=rot(gb.view_dir))


def _albedo(mat: MaterialSpec, positions: np.ndarray, runtime) -> np.ndarray:
    if mat.albedo_noise is None:
        return np.broadcast_to(np.asarray(mat.albedo, np.float32), positions.shape).copy()
    noise = _noise(mat.albedo_noise)
    t = noise_at(positions.astype(np.float32), noise, runtime=runtime).astype(np.float64)
    if noise.pattern == "fbm":
        t = (t + 1.0) / 2.0
    t = np.clip(t, 0.0, 1.0)[:, None]
    a, b = (np.asarray(c, np.float64) for c in mat.albedo_colors)
    return (a + t * (b - a)).astype(np.float32)


def shade_view(prep: Prepared, camera, width: int, height: int, *, exclude=(), cubes=None,
               supersample: int = 1, runtime=None, timings=None, aux: dict | None = None) -> np.ndarray:
    """Linear RGB (height, width, 3) of the prepared scene seen by ``camera``, without the
    objects whose indices are in ``exclude``; ``cubes`` maps an object index to the cube
    map its reflections use (default: the scene's environment). ``aux``, if a dict, receives
    the G-buffer, the shading normals (H, W, 3) and the object id per pixel."""
    from . import raster
    from .bump import NoiseHeight, perturb_normals
    from .reflect import reflect_shade
    from .shade import shade

    clock = time.perf_counter
    t0 = clock()
    keep = [i for i in range(len(prep.objects)) if i not in set(exclude)]
    mesh = meshes.concatenate([prep.meshes[i] for i in keep])
    face_object = np.repeat(np.array(keep), [len(prep.meshes[i].faces) for i in keep])
    gb, hits = raster.rasterize(mesh, camera, width, height, supersample=supersample)
    t1 = clock()
    obj = np.where(hits.triangle >= 0, face_object[np.maximum(hits.triangle, 0)], -1)
    H, W = gb.shape
    out = np.zeros((H, W, 3), np.float32)
    all_normals = np.array(gb.normal) if aux is not None else None
    for i in keep:
        sel = obj == i
        if not sel.any():
            continue
        mat = prep.materials[i]
        if mat.bump_noise is not None and mat.bump_strength > 0:
            only = replace(gb, mask=sel.astype(np.float32))
            normals = perturb_normals(only, NoiseHeight(_noise(mat.bump_noise)), scheme="analytic",
                                      strength=mat.bump_strength, face_viewer=True,
                                      runtime=runtime)[sel]
        else:
            normals = gb.normal[sel]
        if all_normals is not None:
            all_normals[sel] = normals
        sub = _sub_gbuffer(gb, sel)
        albedo = _albedo(mat, sub.position[0], runtime)
        color = shade(sub, normals[None], lights=prep.lights, albedo=albedo[None],
                      ks=mat.specular, shininess=mat.shininess, srgb=False, runtime=runtime)[0]
        if mat.reflectivity > 0:
            env = (cubes or {}).get(i, prep.env)
            mirror = reflect_shade(_to_env_space(sub), (normals @ ENV_FROM_WORLD.T)[None], env,
                                   reflectivity=mat.reflectivity, ior=mat.ior, runtime=runtime)
            color = (1 - mat.reflectivity) * color + mirror[0, :, :3]
        out[sel] = color
    miss = obj < 0
    if prep.scene.environment.background and miss.any():
        _, dirs = raster.pixel_rays(camera, W, H)
        out[miss] = _env_lookup(prep.env, dirs[miss], runtime)
    t2 = clock()
    if aux is not None:
        aux.update(gbuffer=gb, normals=all_normals, object=obj)
    if timings is not None:
        timings["gbuffer"] = timings.get("gbuffer", 0.0) + t1 - t0
        timings["shading"] = timings.get("shading", 0.0) + t2 - t1
    return raster.downsample(out, supersample) if supersample > 1 else out


def capture_cube(prep: Prepared, center, size: int, *, exclude=(), runtime=None,
                 timings=None) -> envmap.EnvMap:
    """The first pass of the two-pass method: the scene (minus ``exclude``) and its
    environment rendered from ``center`` into an OpenGL cube map with six 90-degree views.

    ``Camera`` builds right = forward x up, the mirror image of a cube face's s axis, so each
    face is rendered with the face's up negated and then flipped vertically."""
    center = np.asarray(center, np.float64)
    world_from_env = ENV_FROM_WORLD.T
    faces = []
    for fwd, up in _FACE_AXES:
        f = world_from_env @ np.asarray(fwd, np.float64)
        u = world_from_env @ -np.asarray(up, np.float64)
        cam = Camera(eye=tuple(center), target=tuple(center + f), up=tuple(u), fov=90.0)
        img = shade_view(prep, cam, size, size, exclude=exclude, runtime=runtime, timings=timings)
        faces.append(img[::-1])
    return envmap.from_faces(np.stack(faces))


def render_scene(scene: Scene, *, runtime=None, timings: dict | None = None,
                 prepared: Prepared | None = None, aux: dict | None = None) -> np.ndarray:
    """The scene's camera view: (H, W, 3) float32 sRGB in [0, 1]. ``aux``: see shade_view
    (at the supersampled resolution)."""
    from .shade import srgb_encode

    prep = prepared or prepare(scene)
    cam = scene.camera
    camera = Camera(eye=cam.eye, target=cam.target, up=cam.up, fov=cam.fov)
    cubes = {}
    for i, (obj, mat) in enumerate(zip(prep.objects, prep.materials)):
        if mat.reflectivity >= MIRROR_THRESHOLD and len(prep.objects) > 1:
            cubes[i] = capture_cube(prep, obj.translate, scene.environment.size // 2,
                                    exclude=(i,), runtime=runtime, timings=timings)
    linear = shade_view(prep, camera, cam.width, cam.height or cam.width, cubes=cubes,
                        supersample=scene.output.supersample, runtime=runtime, timings=timings,
                        aux=aux)
    return srgb_encode(linear).astype(np.float32)


def gbuffer_images(aux: dict) -> dict:
    """Viewable images of a render's G-buffer: name -> (H, W[, 3]) float in [0, 1]."""
    gb, normals = aux["gbuffer"], aux["normals"]
    hit = gb.mask > 0.5
    depth = gb.depth
    lo, hi = (float(depth[hit].min()), float(depth[hit].max())) if hit.any() else (0.0, 1.0)
    d = np.where(hit, 1 - (depth - lo) / max(hi - lo, 1e-12), 0.0)
    uv = np.concatenate([np.mod(gb.uv, 1.0), np.zeros(gb.shape + (1,))], -1) * hit[..., None]
    return {"mask": gb.mask, "depth": d, "uv": uv,
            "normal": (gb.normal + 1) / 2 * hit[..., None],
            "bumped_normal": (normals + 1) / 2 * hit[..., None],
            "position": np.clip(gb.position / (2 * max(np.abs(gb.position[hit]).max(), 1e-12)) + 0.5, 0, 1)
            * hit[..., None] if hit.any() else gb.position}
