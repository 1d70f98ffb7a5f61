"""A scene made ready to render: world meshes, materials, lights, environment, and the one
mesh that every view of the scene rasterises.

World space is right-handed with +Z up. An object's mesh is a primitive of unit size (or a
mesh file) under ``transform_matrix``: scale, then rotate about x, y, z, then translate.
All objects are concatenated into one ``SceneMesh`` per prepared scene, so that its
tangents and the rasteriser's device tables are made once for every view.
"""

from __future__ import annotations

import functools
import math
import os
import threading
from dataclasses import dataclass, field

import numpy as np

from . import envmap, mesh as meshes
from .errors import InputError
from .scene import IMAGE_KEYS, PRIMITIVES, MaterialSpec, ObjectSpec, Scene, at_input_key

DEFAULT_MATERIAL = MaterialSpec()
MIRROR_THRESHOLD = 0.5     # reflectivity from which an object gets its own captured cube map
# primitives that are closed surfaces (outward faces): seen from outside, their back faces
# are always hidden behind front faces, so visibility can skip them
CLOSED_PRIMITIVES = ("sphere", "icosphere", "torus", "box", "cylinder")

__all__ = ["DEFAULT_MATERIAL", "MIRROR_THRESHOLD", "CLOSED_PRIMITIVES", "Prepared", "SceneMesh", "transform_matrix",
           "object_mesh", "environment", "prepare", "prepare_meshes", "scene_mesh",
           "adopt_scene_mesh", "programs", "environment_standin"]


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
        base = _primitive(obj.mesh)
        base.tangents        # once per process: objects placed by a uniform scale share it
    else:
        base = meshes.load_mesh(obj.mesh)
    return base.transformed(transform_matrix(obj))


@functools.lru_cache(maxsize=len(PRIMITIVES))
def _primitive(name: str) -> meshes.Mesh:
    """A primitive of unit size, made once per process (a Mesh is frozen, its arrays
    read-only): the default scene's two spheres share one (a uv sphere costs ~30 ms)."""
    return {"sphere": lambda: meshes.uv_sphere(segments=96, rings=48),
            "icosphere": lambda: meshes.ico_sphere(subdivisions=4),
            "torus": lambda: meshes.torus(),
            "plane": lambda: meshes.plane(),
            "box": lambda: meshes.box(),
            "cylinder": lambda: meshes.cylinder()}[name]()


# World space is right-handed with +Z up, environment maps OpenGL's +Y up: a world
# direction w is the environment's ENV_FROM_WORLD @ w (world +Z -> environment +Y)
ENV_FROM_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _signed_permutation(m):
    """(perm, sign) with m @ v == sign * v[perm] when ``m`` is a signed permutation, else None."""
    m = np.asarray(m)
    perm = np.argmax(np.abs(m), axis=1)
    sign = m[np.arange(3), perm]
    if np.array_equal(np.abs(sign), np.ones(3)) and np.count_nonzero(m) == 3:
        return perm, sign.astype(np.float32)
    return None


_ENV_PERM = _signed_permutation(ENV_FROM_WORLD)


def env_vectors(a: np.ndarray) -> np.ndarray:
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


def environment(scene: Scene, runtime=None) -> envmap.EnvMap:
    """The scene's environment map: the file it names, or the procedural sky (made on
    ``runtime``'s device: ``envmap_device.sky_cube``) or room."""
    from .envmap_device import sky_cube

    spec = scene.environment
    if spec.kind == "file":
        return envmap.load(spec.file, spec.layout or None)
    if spec.kind == "sky":
        return sky_cube(spec.size, runtime=runtime)
    return envmap.procedural(spec.kind, spec.size)


def scene_lights(scene: Scene) -> tuple:
    """The scene's [[lights]] as ``shade.Light`` objects (an extracted sun comes later:
    ``render_light.environment_lighting``)."""
    from .shade import Light

    return tuple(Light(l.kind, l.vector, l.color) for l in scene.lights)


@dataclass
class Prepared:
    """A scene made ready to render: world meshes per object, materials, environment.
    ``cache`` holds what the renders of this scene share (concatenated scene meshes, the
    captured cube maps, the materials' images): keyed by everything they depend on, so a changed object, mesh or
    environment misses the cache instead of reading a stale entry."""

    scene: Scene
    objects: list
    meshes: list
    materials: list
    env: envmap.EnvMap
    lights: tuple
    cache: dict = field(default_factory=dict, repr=False, compare=False)
    # image-based lighting (render_light.environment_lighting, once the environment is
    # made): the SH9 coefficients of its diffuse light, the environment it lights with
    # (the sun taken out when extracted), and the extracted sun's Light
    irradiance: object = field(default=None, repr=False, compare=False)
    lighting_env: object = field(default=None, repr=False, compare=False)
    sun: object = field(default=None, repr=False, compare=False)


def prepare(scene: Scene) -> Prepared:
    """The scene's world meshes, materials, lights and environment, ready to render. An
    error about a file the scene reads names the key that named it (``at_input_key``)."""
    prep = prepare_meshes(scene)
    try:
        prep.env = environment(scene)
    except InputError as exc:
        raise at_input_key(scene, exc) from None
    return prep


def prepare_meshes(scene: Scene) -> Prepared:
    """``prepare`` without the environment (``env`` None until it is set). The image files
    the objects' materials name must exist (they are read when first rendered); a
    normal-mapped object's mesh must have uvs (its MikkTSpace frame is built on them)."""
    if not scene.objects:
        raise InputError(f"{scene.source}: objects: the scene has no objects")
    mats = [scene.materials.get(o.material, DEFAULT_MATERIAL) for o in scene.objects]
    for o, mat in zip(scene.objects, mats):
        for key in IMAGE_KEYS:
            path = getattr(mat, key)
            if path and not os.path.isfile(path):
                raise InputError(f"{scene.source}: materials.{o.material}.{key}: "
                                 f"no such file {path}")
    try:
        meshes = [object_mesh(o) for o in scene.objects]
    except InputError as exc:
        raise at_input_key(scene, exc) from None
    for i, (o, mat, m) in enumerate(zip(scene.objects, mats, meshes)):
        if mat.normal_image and m.uv is None:
            raise InputError(f"{scene.source}: materials.{o.material}.normal_image: expected "
                             f"a mesh with uvs (a tangent-space normal map), objects[{i}].mesh "
                             f"{o.mesh} has none")
    return Prepared(scene, list(scene.objects), meshes, mats, None, scene_lights(scene))


@dataclass(frozen=True, eq=False)
class SceneMesh:
    """All objects' world meshes as one mesh, made once per prepared scene: its tangents,
    corner tables and their device copy then serve every view. ``face_object`` (F,) the
    object of each face; ``closed`` (objects,) bool; ``lo``, ``hi`` (objects, 3) bounds."""

    mesh: meshes.Mesh
    face_object: np.ndarray
    closed: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def closed_outside(self, point, margin: float = 0.0) -> np.ndarray:
        """(objects,) bool: the closed objects whose bounding box (grown by ``margin``)
        ``point`` is outside of: seen from there, their faces turned away are hidden behind
        their others and may be culled (from inside, every face is turned away)."""
        p = np.asarray(point, np.float64)
        return self.closed & np.any((p < self.lo - margin) | (p > self.hi + margin), axis=1)


_SCENE_MESH_LOCK = threading.Lock()


def scene_mesh(prep: Prepared) -> SceneMesh:
    """The ``SceneMesh`` of ``prep``, made on first use and kept in ``prep.cache``."""
    key = ("mesh", tuple(id(m) for m in prep.meshes), tuple(o.mesh for o in prep.objects))
    with _SCENE_MESH_LOCK:  # made once even when two views ask at the same time
        return prep.cache.get(key) or _make_scene_mesh(prep, key)


def adopt_scene_mesh(prep: Prepared, sm: SceneMesh) -> SceneMesh:
    """Keep ``sm``, made elsewhere from ``prep``'s own meshes (a forked child's, in
    cltex.render), as ``prep``'s scene mesh unless it already has one; returns the one kept
    (the same faces in the same order either way)."""
    key = ("mesh", tuple(id(m) for m in prep.meshes), tuple(o.mesh for o in prep.objects))
    with _SCENE_MESH_LOCK:
        return prep.cache.setdefault(key, sm)


def _make_scene_mesh(prep: Prepared, key) -> SceneMesh:
    parts = prep.meshes
    mesh = meshes.concatenate(parts)
    mesh.tangents  # computed once here, reused by every view
    got = SceneMesh(mesh, np.repeat(np.arange(len(parts)), [len(m.faces) for m in parts]),
                     np.array([o.mesh in CLOSED_PRIMITIVES for o in prep.objects]),
                     np.array([m.vertices.min(0) for m in parts]),
                     np.array([m.vertices.max(0) for m in parts]))
    prep.cache[key] = got
    return got


def programs(prep: Prepared, runtime, env=None) -> list:
    """The (kernel file, build options) of the programs a render of ``prep`` runs, roughly
    in the order it first needs them, for ``Runtime.prebuild`` (a first run compiles them
    in parallel). A hint, not a contract: a program missed here is built where it is used,
    one listed and not used costs a compile. ``env`` stands for ``prep.env`` (which may
    not exist yet): only its projection and channel count are read; None leaves the
    environment's lookups out. tests/test_render.py checks the list against what a
    render builds."""
    from . import (bump_height, envmap_device, gbuffer_device, normalmap, raster_attributes,
                   render_light, shadow)
    from .noise import build_options, height_entry
    from .render_material import (BUMP_IMAGE_SCHEME, IMAGE_FILTER, IMAGE_WRAP, has_bump,
                                  noise_settings)
    from .runtime import entry_options

    f32 = np.float32
    gb = raster_attributes.KERNEL_FILE
    mats = list(dict.fromkeys(prep.materials))
    noisy = [m for m in mats if m.albedo_noise is not None and not m.albedo_image]
    out = [(envmap_device.SKY_FILE, ())] * (prep.env is None and prep.scene.environment.kind == "sky")
    # each object's G-buffer with its device planes (raster.attributes_on_device): with
    # the footprint width when a noise albedo is shaded, plain for the bump pass's boxes
    dev = ("-DGB_DEVICE",)
    out += [(gb, raster_attributes.WIDTH_OPTIONS + dev) if noisy else (gb, dev)]
    if noisy and any(has_bump(m) for m in mats):
        out.append((gb, dev))
    for mat in mats:
        if has_bump(mat):
            if mat.bump_image:
                out.append(("bump.cl", bump_height.build_options(
                    BUMP_IMAGE_SCHEME, IMAGE_FILTER, IMAGE_WRAP, f32) + entry_options("derivs")))
            else:
                bump_noise = noise_settings(mat.bump_noise)   # bump.height_planes
                out.append(("noise.cl", build_options(bump_noise, 3, gradient=True, runtime=runtime,
                                                      entry=height_entry(bump_noise, runtime))))
            out.append((gbuffer_device.KERNEL_FILE, gbuffer_device.FLAGS))
            # bump.perturb_normals(face_viewer=True), as render_object._bumped_normals calls it
            out.append(("bump.cl", bump_height.build_options(real=f32) + ("-DCLTEX_FACE_VIEWER=1",)
                        + entry_options("normals")))
        if mat.normal_image:   # render_object._mapped_normals: barycentrics, then the map
            out += [(gb, raster_attributes.FOOTPRINT_OPTIONS), (normalmap.KERNEL_FILE, ())]
        if mat in noisy:   # band-limited to the pixel footprint (render_object.shade_object)
            out.append(("noise.cl", build_options(noise_settings(mat.albedo_noise), 3,
                                                  band_limit=True, runtime=runtime,
                                                  entry="noise_points")))
    shadowed = [(l, s) for l, s in expected_lights(prep) if s.filter != "off"]
    if shadowed:          # shadow maps (render_light.shadow_maps) and their lookups: in
        # the device G-buffer for opaque materials (render_object._lit_on_device), else of arrays
        glass = any(m.ior > 0 for m in mats)
        for l, s in shadowed:
            opts = shadow.kernel_options(s, l.kind == "point")
            out.append((shadow.KERNEL_FILE, opts + ("-DCLTEX_SHADOW_GBUFFER",)))
            if glass:
                out.append((shadow.KERNEL_FILE, opts))
    out.append(("shade.cl", shade_build_options(prep)))
    if env is not None:
        if env.projection == "cube":   # its upload (envmap_device.device_cube)
            out.append(("envmap_pack.cl", (f"-DCLTEX_CHANNELS={env.channels}", "-DCLTEX_STORAGE=0")))
        look = envmap_device.kernel_options(env, "seamless", f32) + entry_options("sample")
        ibl = prep.scene.environment.lighting == "ibl"
        # mirrors and glass; captured cubes are 3-channel cubes. Opaque materials add
        # their environment terms in place (render_object._lit_on_device: reflect_add), glass
        # and a 2-channel map go through reflect.reflect_shade
        add = ("-DREFLECT_ADD",)
        for mat in mats:
            if mat.reflectivity > 0:
                cube = mat.reflectivity >= MIRROR_THRESHOLD and len(prep.objects) > 1
                src = _CUBE_STANDIN if cube else env
                general = mat.ior > 0 or src.channels == 2
                out.append(("reflect.cl", envmap_device.kernel_options(src, "seamless", f32)
                            + (("-DREFLECT_GLASS",) * (mat.ior > 0) if general else add)))
        if ibl and any(m.specular > 0 for m in mats):
            # glossy specular (render_light.glossy): lookups in its levels
            glossy = envmap.EnvMap.unchecked("cube", np.zeros((env.channels, 6, 1, 1), np.float32))
            look_g = envmap_device.kernel_options(glossy, "seamless", f32)
            if any(m.specular > 0 and m.ior == 0 for m in mats):
                out.append(("reflect.cl", look_g + add + ("-DREFLECT_TABLE",)))
            if any(m.specular > 0 and m.ior > 0 for m in mats):
                out.append(("reflect.cl", look_g))
        if prep.scene.environment.background:
            out.append(("envmap.cl", look))         # the skybox (render._skybox)
    return list(dict.fromkeys(out))


def shade_build_options(prep: Prepared) -> tuple:
    """The options of the render's shading program (kernels/shade.cl, per-pixel albedo,
    linear out, every light's visibility read when any light casts shadows); the
    output's sRGB pass is built with the same (one program, not two)."""
    from . import shade

    pairs = expected_lights(prep)
    lights = tuple(l for l, _ in pairs)
    cast = any(s.filter != "off" for _, s in pairs)
    return shade.shade_options(lights, 1, srgb=False,
                               shadowed=(1 << len(lights)) - 1 if cast else 0,
                               sh=prep.scene.environment.lighting == "ibl")


def expected_lights(prep: Prepared) -> tuple:
    """((Light, ShadowSpec),) of the render of ``prep``: its lights, and before its
    environment's sun is extracted (``render_light.environment_lighting``) a directional
    stand-in for it, as ``programs`` needs before the environment exists (a guess: an
    environment without a sun, or a scene that gets the default light instead, builds
    what it uses where it is used)."""
    from . import render_light, shade

    pairs = tuple(zip(prep.lights, render_light.specs(prep)))
    env = prep.scene.environment
    if env.sun == "extract" and prep.sun is None and not any(k[0] == "lighting" for k in list(prep.cache)):
        pairs += ((shade.Light(), env.sun_shadow),)      # the sun to come
    return pairs


def environment_standin(scene: Scene):
    """What ``environment(scene)`` will be, for ``programs`` before it is made: a
    procedural environment is a 3-channel cube (``envmap.procedural``); a file's is only
    known once read (None)."""
    return None if scene.environment.kind == "file" else _CUBE_STANDIN


_CUBE_STANDIN = envmap.EnvMap.unchecked("cube", np.zeros((3, 6, 1, 1), np.float32))
