"""Scene files: TOML read into frozen dataclasses (through ``cltex.schema``).

Every field has a default, so a scene file says only what differs from the built-in
default scene. An unknown key, a wrong type or a bad value is an ``InputError`` that names
the file, the key's path and what was expected, e.g.
``scene.toml: objects[1].scale: expected a number or 3 numbers, got 'big'``.

    [camera]            eye, target, up, fov (degrees), width, height, exposure (EV)
    [environment]       kind = "sky" | "room" | "file"; file, layout, size, background,
                        lighting = "ibl" | "none", sun = "extract" | "off", sun_shadow
    [[lights]]          kind = "directional" | "point"; vector, color,
                        shadow = { filter, size, kernel, bias, slope_bias, normal_offset,
                                   light_size }   (``ShadowSpec``)
    [materials.NAME]    albedo, albedo_noise, albedo_colors, albedo_image, bump_noise,
                        bump_image, bump_strength, normal_image, normal_green =
                        "opengl" | "directx", normal_strength, specular, shininess,
                        reflectivity, ior
    [[objects]]         mesh (primitive name or file), material, translate, rotate, scale
    [output]            path, supersample

Light: a scene without [[lights]] is lit by its environment (``environment.sun =
"extract"``, the default): the environment's sun, extracted as a directional light,
casts the shadows and the rest lights by IBL; an environment with no distinct sun (the
room, an overcast probe) gets one default ``LightSpec`` instead. With [[lights]], the
sun (if extracted) is added to them; ``sun = "off"`` leaves it in the IBL, and
``lighting = "none"`` replaces IBL by a constant ambient 0.03.

Relative paths in a scene file (meshes, images, ``output.path``) are taken relative to the
scene file's folder. The file may write only there and below (``output_path``: a render
farm runs scene files it did not write); a path on the command line (``cltex render -o``)
is the user's own and is not confined.
"""

from __future__ import annotations

import typing
from dataclasses import dataclass, field, replace
from pathlib import Path

from .errors import InputError  # noqa: F401  (importable here as before)
from .schema import confine, error, load_toml, resolve_path, table, write_roots

Vec3 = typing.Tuple[float, float, float]
PRIMITIVES = ("sphere", "icosphere", "torus", "plane", "box", "cylinder")
IMAGE_KEYS = ("albedo_image", "bump_image", "normal_image")    # a material's image files
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")   # mesh files by name


@dataclass(frozen=True)
class CameraSpec:
    eye: Vec3 = (0.0, -5.2, 1.9)
    target: Vec3 = (0.0, 0.0, 0.55)
    up: Vec3 = (0.0, 0.0, 1.0)
    fov: float = 38.0
    width: int = 1024
    height: int = 0          # 0: same as width
    exposure: float = 0.0    # EV stops: the linear image times 2^exposure before encoding


SHADOW_FILTERS = ("off", "hard", "pcf", "pcss")


@dataclass(frozen=True)
class ShadowSpec:
    """A light's shadow map (``cltex.shadow``). Bias and offsets are in texels of the map
    at the shaded point, so they hold at any map size."""

    filter: str = "pcf"          # off | hard | pcf (kernel x kernel taps) | pcss (soft)
    size: int = 0                # texels a side (a cube: a face); 0: sized by the scene
    kernel: int = 3              # PCF taps a side, one texel apart
    bias: float = 1.0            # constant depth bias
    slope_bias: float = 1.0      # times tan of the light's angle of incidence (at most 10)
    normal_offset: float = 1.0   # the point moved along its normal by this, times sin
    light_size: float = -1.0     # pcss: a sun's angular diameter (degrees) or a point
                                 # light's radius (world units); < 0: 0.53 deg / 0.05


@dataclass(frozen=True)
class EnvironmentSpec:
    kind: str = "sky"        # sky | room | file
    file: str = ""           # for kind = "file": an image (cross, strip, lat-long, ...)
    layout: str = ""         # "" guesses from the image's aspect
    size: int = 256          # cube face size the environment is resampled to
    background: bool = True  # show the environment where no object is hit (skybox)
    lighting: str = "ibl"    # "ibl": it lights the scene (diffuse irradiance, glossy specular)
                             # "none": a constant ambient 0.03 instead
    sun: str = "extract"     # "extract": its brightest region becomes a directional light
                             # that casts shadows, the rest lights by IBL; "off": it
                             # stays in the IBL (only [[lights]] cast shadows)
    sun_shadow: ShadowSpec = ShadowSpec()   # the extracted sun's shadow


@dataclass(frozen=True)
class LightSpec:
    kind: str = "directional"
    vector: Vec3 = (-0.5, -0.8, 0.9)
    color: Vec3 = (1.35, 1.3, 1.2)
    shadow: ShadowSpec = ShadowSpec()


@dataclass(frozen=True)
class NoiseSpec:
    pattern: str = "fbm"
    octaves: float = 5.0
    frequency: float = 4.0
    lacunarity: float = 2.0
    gain: float = 0.5
    seed: int = 0
    lattice: str = "perlin"           # cltex.Noise's lattice: "perlin" or "hash"
    pattern_frequency: float = -1.0   # < 0: the pattern's default
    distortion: float = -1.0          # < 0: the pattern's default


@dataclass(frozen=True)
class MaterialSpec:
    albedo: Vec3 = (0.8, 0.8, 0.8)           # linear RGB
    albedo_noise: typing.Optional[NoiseSpec] = None
    albedo_colors: typing.Tuple[Vec3, Vec3] = ((0.2, 0.2, 0.2), (0.9, 0.9, 0.9))
    albedo_image: str = ""                   # an sRGB image sampled at uv
    bump_noise: typing.Optional[NoiseSpec] = None
    bump_image: str = ""                     # a height image sampled at uv
    bump_strength: float = 0.02              # world units per unit of height
    normal_image: str = ""                   # a tangent-space normal map (MikkTSpace) at uv
    normal_green: str = "opengl"             # +G is +v (bitangent); "directx": +G is -v
    normal_strength: float = 1.0             # the map's x, y scaled (glTF's normalTexture.scale)
    specular: float = 0.25
    shininess: float = 60.0
    reflectivity: float = 0.0                # 1 = mirror (environment along the reflected ray)
    ior: float = 0.0                         # > 0: refractive (glass), Schlick Fresnel mix


@dataclass(frozen=True)
class ObjectSpec:
    mesh: str = "sphere"
    material: str = "default"
    translate: Vec3 = (0.0, 0.0, 0.0)
    rotate: Vec3 = (0.0, 0.0, 0.0)           # degrees about x, then y, then z
    scale: typing.Union[float, Vec3] = 1.0


@dataclass(frozen=True)
class OutputSpec:
    path: str = "render.png"
    supersample: int = 1


@dataclass(frozen=True)
class Scene:
    camera: CameraSpec = CameraSpec()
    environment: EnvironmentSpec = EnvironmentSpec()
    lights: typing.Tuple[LightSpec, ...] = ()   # none: the environment's sun (module doc)
    materials: typing.Dict[str, MaterialSpec] = field(default_factory=dict)
    objects: typing.Tuple[ObjectSpec, ...] = ()
    output: OutputSpec = OutputSpec()
    source: str = "<default scene>"


def default_scene() -> Scene:
    """The built-in scene that shows the three techniques together: an orange-peel
    bump-mapped sphere with a noise albedo, a chrome sphere reflecting the environment,
    a marble floor, and the environment as the background. It is lit by its sky alone:
    the sky's sun, extracted as a directional light, casts the shadows, and the rest of
    the sky lights every surface (image-based lighting), so what the mirror shows is what
    lights the scene. Its noise is on the hash
    lattice (``Noise(lattice="hash")``): the same statistics as Perlin's table, and
    kernels that run 2.5x faster and compile 2-3x faster (a fresh machine's first render)."""
    return Scene(
        materials={
            "orange": MaterialSpec(albedo_noise=NoiseSpec(octaves=4, frequency=3.0, lattice="hash"),
                                   albedo_colors=((0.50, 0.10, 0.005), (0.85, 0.28, 0.02)),
                                   bump_noise=NoiseSpec(octaves=4, frequency=22.0, lattice="hash"),
                                   bump_strength=0.012, specular=0.35, shininess=40.0),
            "chrome": MaterialSpec(albedo=(0.95, 0.95, 0.95), specular=0.0, reflectivity=0.92),
            "marble": MaterialSpec(albedo_noise=NoiseSpec(pattern="marble", octaves=6, frequency=0.7,
                                                          lattice="hash"),
                                   albedo_colors=((0.10, 0.11, 0.15), (0.75, 0.74, 0.70)),
                                   specular=0.3, shininess=120.0, reflectivity=0.04),
        },
        objects=(
            ObjectSpec(mesh="sphere", material="orange", translate=(-1.05, 0.0, 0.75), scale=0.75),
            ObjectSpec(mesh="sphere", material="chrome", translate=(1.05, 0.2, 0.75), scale=0.75),
            ObjectSpec(mesh="plane", material="marble", translate=(0.0, 40.0, 0.0), scale=(120.0, 120.0, 1.0)),
        ),
    )


# --- validation ------------------------------------------------------------------

def check_scene(scene: Scene) -> Scene:
    """``scene`` if its values are in range and its names resolve (sizes, angles, kinds,
    materials, mesh names); else an ``InputError`` at the offending key's path. Types and
    keys were checked when the file was read (``cltex.schema``)."""
    src = scene.source
    cam = scene.camera
    if not 1 <= cam.width <= 16384 or not 0 <= cam.height <= 16384:
        raise error(src, "camera.width", f"expected 1..16384 pixels, got {cam.width} x {cam.height}")
    if not 0 < cam.fov < 180:
        raise error(src, "camera.fov", f"expected degrees in (0, 180), got {cam.fov}")
    if not -20 <= cam.exposure <= 20:
        raise error(src, "camera.exposure", f"expected -20..20 EV stops, got {cam.exposure}")
    env = scene.environment
    if env.kind not in ("sky", "room", "file"):
        raise error(src, "environment.kind", f"expected sky, room or file, got {env.kind!r}")
    if env.kind == "file" and not env.file:
        raise error(src, "environment.file", "expected an image path for kind = \"file\"")
    if not 4 <= env.size <= 4096:
        raise error(src, "environment.size", f"expected 4..4096, got {env.size}")
    if env.lighting not in ("ibl", "none"):
        raise error(src, "environment.lighting", f"expected ibl or none, got {env.lighting!r}")
    if env.sun not in ("extract", "off"):
        raise error(src, "environment.sun", f"expected extract or off, got {env.sun!r}")
    check_shadow(src, "environment.sun_shadow", env.sun_shadow)
    for i, light in enumerate(scene.lights):
        if light.kind not in ("directional", "point"):
            raise error(src, f"lights[{i}].kind", f"expected directional or point, got {light.kind!r}")
        if light.kind == "directional" and not any(light.vector):
            raise error(src, f"lights[{i}].vector", "expected a non-zero direction towards the light, got [0, 0, 0]")
        if min(light.color) < 0:
            raise error(src, f"lights[{i}].color", f"expected 3 numbers >= 0, got {list(light.color)}")
        check_shadow(src, f"lights[{i}].shadow", light.shadow)
    for name, mat in scene.materials.items():
        for key in ("bump_strength", "specular", "shininess", "ior"):
            if getattr(mat, key) < 0:
                raise error(src, f"materials.{name}.{key}", f"expected >= 0, got {getattr(mat, key)}")
        if not 0 <= mat.reflectivity <= 1:
            raise error(src, f"materials.{name}.reflectivity", f"expected 0..1, got {mat.reflectivity}")
        check_normal_map(src, name, mat)
    for i, obj in enumerate(scene.objects):
        if obj.material != "default" and obj.material not in scene.materials:
            raise error(src, f"objects[{i}].material",
                  f"no material {obj.material!r}; defined: {', '.join(sorted(scene.materials)) or 'none'}")
        if obj.mesh not in PRIMITIVES and not obj.mesh.lower().endswith(MESH_SUFFIXES):
            raise error(src, f"objects[{i}].mesh",
                  f"expected a primitive ({', '.join(PRIMITIVES)}) or a mesh file, got {obj.mesh!r}")
    if not 1 <= scene.output.supersample <= 8:
        raise error(src, "output.supersample", f"expected 1..8, got {scene.output.supersample}")
    return scene


NORMAL_GREENS = ("opengl", "directx")
NORMAL_STRENGTH_MAX = 100.0


def check_normal_map(src: str, name: str, mat: MaterialSpec) -> MaterialSpec:
    """``mat`` if its normal-map keys are in range, else an ``InputError`` at the key. A
    material takes a normal map or a bump, not both (one rule for its shading normal)."""
    key = f"materials.{name}"
    if mat.normal_green not in NORMAL_GREENS:
        raise error(src, f"{key}.normal_green", f"expected opengl or directx, got {mat.normal_green!r}")
    if not 0 <= mat.normal_strength <= NORMAL_STRENGTH_MAX:
        raise error(src, f"{key}.normal_strength",
                    f"expected 0..{NORMAL_STRENGTH_MAX:g}, got {mat.normal_strength}")
    if mat.normal_image and (mat.bump_image or mat.bump_noise is not None):
        other = "bump_image" if mat.bump_image else "bump_noise"
        raise error(src, f"{key}.normal_image",
                    f"expected a normal map or a bump ({other}), not both")
    return mat


def check_shadow(src: str, key: str, spec: ShadowSpec) -> ShadowSpec:
    """``spec`` if its values are in range, else an ``InputError`` at ``key``."""
    if spec.filter not in SHADOW_FILTERS:
        raise error(src, f"{key}.filter", f"expected {', '.join(SHADOW_FILTERS)}, got {spec.filter!r}")
    if spec.size != 0 and not 64 <= spec.size <= 8192:
        # at least 64: a map keeps up to 18 texels a side for its filter's reach (PCSS)
        raise error(src, f"{key}.size", f"expected 0 (sized by the scene) or 64..8192 texels, got {spec.size}")
    if not 1 <= spec.kernel <= 9:
        raise error(src, f"{key}.kernel", f"expected 1..9 taps a side, got {spec.kernel}")
    for name in ("bias", "slope_bias", "normal_offset"):
        v = getattr(spec, name)
        if not 0 <= v <= 100:
            raise error(src, f"{key}.{name}", f"expected 0..100 texels, got {v}")
    if spec.light_size > 45 or spec.light_size != spec.light_size:
        raise error(src, f"{key}.light_size", f"expected < 0 (the default) or 0..45, got {spec.light_size}")
    return spec


def override(scene: Scene, *, width: int | None = None,
             supersample: int | None = None) -> Scene:
    """``scene`` with another camera width (a set camera height scales along, rounded) and
    another ``output.supersample``; None keeps a value. The result is checked
    (``check_scene``)."""
    if width is not None:
        cam = scene.camera
        height = round(cam.height * width / cam.width) if cam.height else 0
        scene = replace(scene, camera=replace(cam, width=width, height=height))
    if supersample is not None:
        scene = replace(scene, output=replace(scene.output, supersample=supersample))
    return check_scene(scene)


def load_scene(path) -> Scene:
    """Read a scene file over the default scene: tables given replace the default's
    (a file with [[objects]] replaces all default objects; [materials.x] adds or replaces
    material x). Relative file paths inside are taken relative to the scene file."""
    path = Path(path)
    data = load_toml(path, "scene")
    src = str(path)
    base = default_scene()
    parsed = table(src, "", Scene, data)
    given = set(data)
    scene = replace(
        base,
        camera=parsed.camera if "camera" in given else base.camera,
        environment=parsed.environment if "environment" in given else base.environment,
        lights=parsed.lights if "lights" in given else base.lights,
        materials={**base.materials, **parsed.materials},
        objects=parsed.objects if "objects" in given else base.objects,
        output=parsed.output if "output" in given else base.output,
        source=src,
    )
    scene = _resolve_paths(scene, path.parent)
    return check_scene(scene)


def _resolve_paths(scene: Scene, folder: Path) -> Scene:
    def fix(p: str) -> str:
        return resolve_path(folder, p)

    env = replace(scene.environment, file=fix(scene.environment.file))
    out = replace(scene.output, path=fix(scene.output.path))
    mats = {k: replace(m, albedo_image=fix(m.albedo_image), bump_image=fix(m.bump_image),
                       normal_image=fix(m.normal_image))
            for k, m in scene.materials.items()}
    objs = tuple(o if o.mesh in PRIMITIVES else replace(o, mesh=fix(o.mesh)) for o in scene.objects)
    return replace(scene, environment=env, materials=mats, objects=objs, output=out)


def input_files(scene: Scene) -> tuple:
    """(key path, file) for every file ``scene`` reads: ``environment.file``,
    ``materials.<name>.albedo_image``, ``bump_image`` and ``normal_image``,
    ``objects[i].mesh``."""
    files = [("environment.file", scene.environment.file)] if scene.environment.kind == "file" else []
    for name, mat in scene.materials.items():
        files += [(f"materials.{name}.{key}", getattr(mat, key))
                  for key in IMAGE_KEYS if getattr(mat, key)]
    files += [(f"objects[{i}].mesh", o.mesh) for i, o in enumerate(scene.objects)
              if o.mesh not in PRIMITIVES]
    return tuple(files)


def at_input_key(scene: Scene, exc: InputError) -> InputError:
    """``exc``, an error about a file ``scene`` reads (its message starts with the file's
    path), with the scene file and the key that named the file put in front:
    ``scene.toml: objects[0].mesh: /m/x.obj: no such file``. Other errors as they are."""
    msg = str(exc)
    for key, path in input_files(scene):
        if msg.startswith(f"{path}:"):
            return InputError(f"{scene.source}: {key}: {msg}")
    return exc


def output_path(scene: Scene, allow=()) -> str:
    """The file ``scene`` renders to, ``output.path``: for a scene read from a file it must
    lie in the file's folder or below, or in one of the folders ``allow``, every symlink
    resolved (else an ``InputError`` at ``output.path``). The built-in scene's path is
    taken as it is."""
    path = scene.output.path
    if scene.source != Scene.source:
        confine(scene.source, "output.path", path,
                write_roots(Path(scene.source).parent, allow))
    return path
