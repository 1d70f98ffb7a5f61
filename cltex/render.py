"""Rendering a scene: mesh G-buffer (NumPy) -> bump, albedo, shading, reflection (kernels).

Pipeline for one view (``shade_view``):
  1. visibility (``_visibility``, NumPy): every object rasterised into one canvas
     (``raster._view``), the triangle and object per pixel; back faces of closed
     primitives are skipped when the eye is outside them (they never win the z-test);
  2. attributes (``raster._resolve``, kernels/gbuffer.cl): one launch for the hit pixels,
     ordered object by object, so each object's G-buffer is a slice of the result;
  3. per object: normals (bumped by ``bump.perturb_normals`` where its material has a bump,
     on the bounding box of the object's pixels), albedo (constant or a noise pattern at
     the world position), Lambert + Blinn-Phong (``shade.shade``, linear light), then
     (1 - reflectivity) of that plus the environment from ``reflect.reflect_shade``: along
     r = 2 (n . v) n - v (mirror), or refracted and reflected with Schlick's Fresnel for
     glass (``ior`` > 0);
  4. the environment along the camera ray where nothing was hit (skybox), misses only;
  5. resolve supersampling, encode sRGB (IEC 61966-2-1).

Mirror-like objects (reflectivity >= 0.5) are shaded with the lecture's two-pass method:
the rest of the scene is first rendered from the object's centre into a cube map with six
90-degree cameras (``capture_cube``: the six views share one canvas, one attribute launch
and one launch per shading pass), so the other objects appear in its reflection; the
distant environment is used for everything else. No shadows, no inter-reflection beyond
that one bounce: the method's known limits (see README). What renders of one prepared
scene share (the concatenated scene mesh with its tangents and device tables, the
captured cube maps) is kept in ``Prepared.cache``.

World space is right-handed with +Z up; environment maps use OpenGL's +Y up, so
directions are mapped with ``ENV_FROM_WORLD`` (world +Z -> environment +Y).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, replace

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
    """A scene made ready to render: world meshes per object, materials, environment.
    ``cache`` holds what the renders of this scene share (concatenated scene meshes, the
    captured cube maps): keyed by everything they depend on, so a changed object, mesh or
    environment misses the cache instead of reading a stale entry."""

    scene: Scene
    objects: list
    meshes: list
    materials: list
    env: envmap.EnvMap
    lights: tuple
    cache: dict = field(default_factory=dict, repr=False, compare=False)


def prepare(scene: Scene) -> Prepared:
    prep = _prepare_meshes(scene)
    prep.env = environment(scene)
    return prep


def _prepare_meshes(scene: Scene) -> Prepared:
    """``prepare`` without the environment (``env`` None until it is set)."""
    if not scene.objects:
        raise InputError(f"{scene.source}: objects: the scene has no objects")
    mats = [scene.materials.get(o.material, DEFAULT_MATERIAL) for o in scene.objects]
    return Prepared(scene, list(scene.objects), [object_mesh(o) for o in scene.objects], mats,
                    None, _lights(scene))


def _signed_permutation(m):
    """(perm, sign) with m @ v == sign * v[perm] when ``m`` is a signed permutation, else None."""
    m = np.asarray(m)
    perm = np.argmax(np.abs(m), axis=1)
    sign = m[np.arange(3), perm]
    if np.array_equal(np.abs(sign), np.ones(3)) and np.count_nonzero(m) == 3:
        return perm, sign.astype(np.float32)
    return None


_ENV_PERM = _signed_permutation(ENV_FROM_WORLD)


def _env_vectors(a: np.ndarray) -> np.ndarray:
    """(..., 3) world vectors in the environment's frame, float32: ENV_FROM_WORLD is a
    signed permutation (x, y, z) -> (x, z, -y), so columns are copied, not multiplied
    (a float32 (N, 3) @ (3, 3) product runs far below memory speed in NumPy)."""
    a = np.asarray(a, np.float32)
    if _ENV_PERM is None:  # pragma: no cover - a general ENV_FROM_WORLD
        return np.ascontiguousarray(a @ ENV_FROM_WORLD.T.astype(np.float32))
    perm, sign = _ENV_PERM
    out = np.empty(a.shape, np.float32)
    for k in range(3):
        np.multiply(a[..., perm[k]], sign[k], out=out[..., k])
    return out


def _env_lookup(env: envmap.EnvMap, world_dirs: np.ndarray, runtime) -> np.ndarray:
    return envmap.sample(env, _env_vectors(world_dirs), "seamless", runtime=runtime)[..., :3]


def _to_env_space(gb: GBuffer) -> GBuffer:
    """The G-buffer's vectors rotated into the environment's frame (+Y up)."""
    return replace(gb, position=_env_vectors(gb.position), normal=_env_vectors(gb.normal),
                   p_u=_env_vectors(gb.p_u), p_v=_env_vectors(gb.p_v),
                   view_dir=_env_vectors(gb.view_dir))


def _albedo(mat: MaterialSpec, positions: np.ndarray, runtime, footprint=None) -> np.ndarray:
    """(N, 3) float32 linear albedo at world ``positions`` (N, 3); ``footprint`` (N,) the
    pixels' world-space size, which band-limits a noise albedo (no octave finer than the
    pixel: ``noise_at(footprint=)``)."""
    if mat.albedo_noise is None:
        return np.broadcast_to(np.asarray(mat.albedo, np.float32), positions.shape).copy()
    noise = _noise(mat.albedo_noise)
    t = noise_at(np.asarray(positions, np.float32), noise, footprint=footprint, runtime=runtime)
    t = np.asarray(t, np.float32)
    if noise.pattern == "fbm":
        t = (t + np.float32(1.0)) * np.float32(0.5)
    t = np.clip(t, 0.0, 1.0)[:, None]
    a, b = (np.asarray(c, np.float32) for c in mat.albedo_colors)
    return a + t * (b - a)


# primitives that are closed surfaces (outward faces): seen from outside, their back faces
# are always hidden behind front faces, so visibility can skip them
CLOSED_PRIMITIVES = ("sphere", "icosphere", "torus", "box", "cylinder")


@dataclass(frozen=True, eq=False)
class _SceneMesh:
    """All objects' world meshes as one mesh, made once per prepared scene: its tangents,
    corner tables and their device copy then serve every view. ``face_object`` (F,) the
    object of each face; ``closed`` (objects,) bool; ``lo``, ``hi`` (objects, 3) bounds."""

    mesh: meshes.Mesh
    face_object: np.ndarray
    closed: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


_SCENE_MESH_LOCK = threading.Lock()


def _scene_mesh(prep: Prepared) -> _SceneMesh:
    key = ("mesh", tuple(id(m) for m in prep.meshes), tuple(o.mesh for o in prep.objects))
    with _SCENE_MESH_LOCK:  # made once even when two views ask at the same time
        return prep.cache.get(key) or _make_scene_mesh(prep, key)


def _make_scene_mesh(prep: Prepared, key) -> _SceneMesh:
    parts = prep.meshes
    mesh = meshes.concatenate(parts)
    mesh.tangents  # computed once here, reused by every view
    got = _SceneMesh(mesh, np.repeat(np.arange(len(parts)), [len(m.faces) for m in parts]),
                     np.array([o.mesh in CLOSED_PRIMITIVES for o in prep.objects]),
                     np.array([m.vertices.min(0) for m in parts]),
                     np.array([m.vertices.max(0) for m in parts]))
    prep.cache[key] = got
    return got


def _visible_faces(sm: _SceneMesh, keep, eye, near: float) -> np.ndarray:
    """Faces that can be seen from ``eye``: those of the kept objects, less the back faces
    of closed objects whose bounding box (grown by ``near``) the eye is outside of."""
    obj = sm.face_object
    keep_obj = np.zeros(len(sm.closed), bool)
    keep_obj[list(keep)] = True
    outside = np.any((eye < sm.lo - near) | (eye > sm.hi + near), axis=1)
    cull = sm.closed & outside
    ok = keep_obj[obj]
    if cull.any():
        m = sm.mesh
        front = np.einsum("ij,ij->i", m._face_cross, eye - m.vertices[m.faces[:, 0]]) > 0
        ok &= front | ~cull[obj]
    return np.flatnonzero(ok)


def _sub_gbuffer(ch: dict, a: int, b: int) -> GBuffer:
    """Items a..b - 1 of resolved channels as a (1, N) G-buffer (views, no copies):
    shading is per pixel, so the pixels' order is free."""
    take = lambda k: ch[k][a:b][None]
    return GBuffer(position=take("position"), normal=take("normal"), p_u=take("p_u"),
                   p_v=take("p_v"), uv=take("uv"), depth=take("depth"),
                   mask=take("mask"), view_dir=take("view_dir"))


def _bumped_normals(mat, mesh, frame, obj, i, pix, runtime):
    """Bump-mapped normals (N, 3) of object ``i`` at its canvas pixels ``pix`` (sorted).

    The bump kernel falls back to screen-space differences with hit neighbours where the
    uv frame degenerates (the sphere's poles), so it needs the object's pixels in their
    image layout: the G-buffer of the object's bounding box in the canvas, mask 1 on the
    object only. Pixels outside the box are not the object's either, so the result equals
    that of the whole frame with the object's mask."""
    from . import raster
    from .bump import NoiseHeight, perturb_normals

    W = frame.width
    rows, cols = np.divmod(pix, W)
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols.min()), int(cols.max()) + 1
    box = (np.arange(r0, r1)[:, None] * W + np.arange(c0, c1)[None, :]).ravel()
    items = np.where(obj[box] == i, box, -1).astype(np.int32)
    gb = raster._gbuffer(raster._resolve(mesh, frame, items, runtime=runtime), c1 - c0, r1 - r0)
    n = perturb_normals(gb, NoiseHeight(_noise(mat.bump_noise)), scheme="analytic",
                        strength=mat.bump_strength, face_viewer=True, runtime=runtime)
    return n.reshape(-1, 3)[items >= 0]


def _sky_directions(camera, view_width: int, view_height: int, local: np.ndarray):
    """Ray directions (N, 3) float32 in environment space through the pixel centres
    ``local`` (flat indices of a (view_height, view_width) view), not normalised (the
    lookup does not need it): as ``raster.pixel_rays``, for the misses only."""
    from .raster import OrthoCamera

    _, fwd, right, up = camera.basis()
    if isinstance(camera, OrthoCamera):  # parallel rays
        return np.broadcast_to((ENV_FROM_WORLD @ fwd).astype(np.float32), (len(local), 3)).copy()
    t = math.tan(math.radians(camera.fov) / 2)
    i, j = np.divmod(local, view_width)
    x = (((j + 0.5) / view_width * 2 - 1) * (t * view_width / view_height)).astype(np.float32)
    y = ((1 - (i + 0.5) / view_height * 2) * t).astype(np.float32)
    f, r, u = (ENV_FROM_WORLD @ v for v in (fwd, right, up))
    d = np.empty((len(local), 3), np.float32)
    for k in range(3):
        d[:, k] = np.float32(f[k]) + x * np.float32(r[k]) + y * np.float32(u[k])
    return d


@dataclass(frozen=True, eq=False)
class _Canvas:
    """The visibility phase of one or more views with one eye (``_visibility``), stacked
    into one canvas one row apart (``raster._stack``), so that one attribute launch and
    one launch per shading pass serve them all.

    frame : raster._Frame or None (no objects kept)    obj : (H W,) int32 object or -1
    lists : [(object, its canvas pixels, sorted int32)]  rows : first canvas row per view
    """

    cameras: tuple
    width: int
    height: int
    frame: object
    obj: np.ndarray
    lists: list
    rows: np.ndarray
    seconds: float


def _visibility(prep: Prepared, cameras, width: int, height: int, exclude=()) -> _Canvas:
    """NumPy only (no OpenCL): may run beside the shading of another canvas."""
    from . import raster

    t0 = time.perf_counter()
    drop = set(exclude)
    keep = [i for i in range(len(prep.objects)) if i not in drop]
    if not keep:
        return _Canvas(tuple(cameras), width, height, None, None, [],
                       np.arange(len(cameras)) * height, time.perf_counter() - t0)
    sm = _scene_mesh(prep)
    mesh = sm.mesh
    near = raster._near(mesh, None)
    eye = np.asarray(cameras[0].eye, np.float64)
    faces = _visible_faces(sm, keep, eye, near) if not isinstance(
        cameras[0], raster.OrthoCamera) else np.flatnonzero(np.isin(sm.face_object, keep))
    frame = raster._stack([raster._view(mesh, cam, width, height, near=near, faces=faces)
                           for cam in cameras])
    hit = frame.winner >= 0
    obj = np.full(frame.winner.shape, -1, np.int32)
    obj[hit] = sm.face_object[frame.face[frame.winner[hit]]]
    lists = [(i, np.flatnonzero(obj == i).astype(np.int32)) for i in keep]
    return _Canvas(tuple(cameras), width, height, frame, obj,
                   [(i, p) for i, p in lists if len(p)], frame.rows, time.perf_counter() - t0)


def _shade(prep: Prepared, canvas: _Canvas, *, cubes=None, runtime=None, timings=None,
           aux: dict | None = None) -> list:
    """Linear RGB (height, width, 3) per camera of ``canvas``: attributes, then per object
    bump, albedo, shading and reflection, then the skybox where nothing was hit."""
    from . import raster
    from .reflect import reflect_shade
    from .shade import shade

    clock = time.perf_counter
    t0 = clock()
    frame, obj, lists, rows = canvas.frame, canvas.obj, canvas.lists, canvas.rows
    W, height = canvas.width, canvas.height
    if frame is None:
        out = np.zeros((len(canvas.cameras) * height * W, 3), np.float32)
    else:
        mesh = _scene_mesh(prep).mesh
        items = np.concatenate([p for _, p in lists]) if lists else np.zeros(0, np.int32)
        # the footprint channels only when a noise albedo will read them
        want_fp = any(prep.materials[i].albedo_noise is not None for i, _ in lists)
        ch = raster._resolve(mesh, frame, items, footprint=want_fp, runtime=runtime)
        out = np.zeros((frame.winner.size, 3), np.float32)
    t1 = clock()
    normals_of = {}
    a = 0
    for i, pix in lists:
        b = a + len(pix)
        mat = prep.materials[i]
        sub = _sub_gbuffer(ch, a, b)
        if mat.bump_noise is not None and mat.bump_strength > 0:
            normals = _bumped_normals(mat, mesh, frame, obj, i, pix, runtime)
        else:
            normals = sub.normal[0]
        normals_of[i] = normals
        fp = None
        if mat.albedo_noise is not None and "dp_dx" in ch:
            fp = np.maximum(np.linalg.norm(ch["dp_dx"][a:b], axis=1),
                            np.linalg.norm(ch["dp_dy"][a:b], axis=1))
        albedo = _albedo(mat, sub.position[0], runtime, footprint=fp)
        color = shade(sub, normals[None], lights=prep.lights, albedo=albedo[None],
                      ks=mat.specular, shininess=mat.shininess, srgb=False, runtime=runtime)[0]
        if mat.reflectivity > 0:
            env = (cubes or {}).get(i, prep.env)
            mirror = reflect_shade(_to_env_space(sub), _env_vectors(normals)[None], env,
                                   reflectivity=mat.reflectivity, ior=mat.ior, runtime=runtime)
            color = (1 - mat.reflectivity) * color + mirror[0, :, :3]
        out[pix] = color
        a = b
    if prep.scene.environment.background:
        miss, dirs = [], []
        for cam, r in zip(canvas.cameras, rows):
            seg = slice(int(r) * W, (int(r) + height) * W)
            local = np.flatnonzero(obj[seg] < 0) if obj is not None else np.arange(height * W)
            miss.append(local + int(r) * W)
            dirs.append(_sky_directions(cam, W, height, local))
        miss = np.concatenate(miss)
        if len(miss):
            d = np.concatenate(dirs)
            out[miss] = envmap.sample(prep.env, d, "seamless", runtime=runtime)[:, :3]
    t2 = clock()
    if aux is not None:
        if frame is None:
            raise InputError("aux: the view has no objects to show G-buffer channels of")
        gb = raster._gbuffer(raster._resolve(mesh, frame, raster._items(frame), runtime=runtime),
                             W, frame.height)
        normals = np.array(gb.normal).reshape(-1, 3)
        for i, pix in lists:
            normals[pix] = normals_of[i]
        aux.update(gbuffer=gb, normals=normals.reshape(gb.shape + (3,)),
                   object=obj.reshape(gb.shape))
    if timings is not None:
        timings["gbuffer"] = timings.get("gbuffer", 0.0) + canvas.seconds + t1 - t0
        timings["shading"] = timings.get("shading", 0.0) + t2 - t1
    return [out[int(r) * W:(int(r) + height) * W].reshape(height, W, 3) for r in rows]


def shade_view(prep: Prepared, camera, width: int, height: int, *, exclude=(), cubes=None,
               supersample: int = 1, runtime=None, timings=None, aux: dict | None = None) -> np.ndarray:
    """Linear RGB (height, width, 3) of the prepared scene seen by ``camera``, without the
    objects whose indices are in ``exclude``; ``cubes`` maps an object index to the cube
    map its reflections use (default: the scene's environment). ``aux``, if a dict, receives
    the G-buffer, the shading normals (H, W, 3) and the object id per pixel."""
    from . import raster

    k = raster._factor(supersample)
    canvas = _visibility(prep, [camera], width * k, height * k, exclude)
    out = _shade(prep, canvas, cubes=cubes, runtime=runtime, timings=timings, aux=aux)[0]
    return raster.downsample(out, k) if k > 1 else out


def _cube_cameras(center):
    """The six 90-degree face cameras of an OpenGL cube map at ``center``.

    ``Camera`` builds right = forward x up, the mirror image of a cube face's s axis, so each
    face is rendered with the face's up negated and then flipped vertically."""
    world_from_env = ENV_FROM_WORLD.T
    cams = []
    for fwd, up in _FACE_AXES:
        f = world_from_env @ np.asarray(fwd, np.float64)
        u = world_from_env @ -np.asarray(up, np.float64)
        cams.append(Camera(eye=tuple(center), target=tuple(center + f), up=tuple(u), fov=90.0))
    return cams


def capture_size(mesh, camera: Camera, height: int, limit: int) -> int:
    """Cube face size for a mirror's capture: no larger than the frame can show.

    A convex mirror of on-screen diameter D pixels shows the whole sphere of directions
    over its disc, pi (D/2)^2 pixels for 4 pi steradians; a cube of face N has 6 N^2
    texels, so texels match pixels at N = sqrt(pi / 24) D = 0.36 D. Rounded to a power of
    two, between 16 and ``limit`` (the environment's face size)."""
    eye, fwd, _, _ = camera.basis()
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(mesh.vertices - centre, axis=1).max())
    dist = max(float((centre - eye) @ fwd), radius * 1.01)
    diameter = 2 * radius / (dist * math.tan(math.radians(camera.fov) / 2)) * height / 2
    n = 2 ** round(math.log2(max(0.36 * diameter, 1.0)))
    return int(min(max(n, 16), max(limit, 16)))


def capture_cube(prep: Prepared, center, size: int, *, exclude=(), runtime=None,
                 timings=None) -> envmap.EnvMap:
    """The first pass of the two-pass method: the scene (minus ``exclude``) and its
    environment rendered from ``center`` into an OpenGL cube map with six 90-degree views
    (``_cube_cameras``), shaded together as one canvas. Kept in ``prep.cache``: a static
    scene is captured once however many views are rendered of it."""
    center = np.asarray(center, np.float64)
    key = ("cube", tuple(center.tolist()), int(size), tuple(sorted(set(exclude))),
           tuple(prep.objects), tuple(prep.materials), tuple(id(m) for m in prep.meshes),
           id(prep.env), prep.lights, prep.scene.environment)
    cube = prep.cache.get(key)
    if cube is None:
        canvas = _visibility(prep, _cube_cameras(center), size, size, exclude)
        faces = _shade(prep, canvas, runtime=runtime, timings=timings)
        cube = envmap.from_faces(np.stack([img[::-1] for img in faces]))
        prep.cache[key] = cube
    return cube


def render_scene(scene: Scene, *, runtime=None, timings: dict | None = None,
                 prepared: Prepared | None = None, aux: dict | None = None) -> np.ndarray:
    """The scene's camera view: (H, W, 3) float32 sRGB in [0, 1]. ``aux``: see shade_view
    (at the supersampled resolution).

    Pipelined on one worker thread, which only builds the attribute kernel and runs the
    main view's NumPy visibility phase: both release the GIL for most of their time, so
    they overlap the environment's creation and the cube capture on the main thread."""
    from concurrent.futures import ThreadPoolExecutor

    from . import raster
    from .runtime import resolve
    from .shade import srgb_encode

    rt = resolve(runtime)
    cam = scene.camera
    camera = Camera(eye=cam.eye, target=cam.target, up=cam.up, fov=cam.fov)
    k = raster._factor(scene.output.supersample)
    w, h = cam.width * k, (cam.height or cam.width) * k
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="cltex-render") as pool:
        pool.submit(rt.program, raster._KERNEL_FILE, ())
        prep = prepared or _prepare_meshes(scene)
        main = pool.submit(_visibility, prep, [camera], w, h)
        if prep.env is None:
            prep.env = environment(scene)
        cubes = {}
        for i, (obj, mat) in enumerate(zip(prep.objects, prep.materials)):
            if mat.reflectivity >= MIRROR_THRESHOLD and len(prep.objects) > 1:
                size = capture_size(prep.meshes[i], camera, h, scene.environment.size)
                cubes[i] = capture_cube(prep, obj.translate, size,
                                        exclude=(i,), runtime=rt, timings=timings)
        linear = _shade(prep, main.result(), cubes=cubes, runtime=rt, timings=timings,
                        aux=aux)[0]
    if k > 1:
        linear = raster.downsample(linear, k)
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
