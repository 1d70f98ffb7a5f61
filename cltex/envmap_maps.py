"""The ``EnvMap`` type and the maps made from arrays on the host: six faces, one image of
a cube in a layout (crosses, strips), a 2D map (lat-long, sphere, angular), and the
procedural environments (a sky, a checkered room) that the tests use for exact values.

Conventions (formulas in cltex/envmap_reference.py; sources in ``docs/conventions.md``
sections 2 and 4): cube faces +X, -X, +Y, -Y, +Z, -Z, each stored top row first and used
unflipped (OpenGL); ``EnvMap.data`` is planar float32 linear radiance, (C, 6, N, N) for a
cube and (C, H, W) for the 2D maps, C in 1..4. Nothing here touches the device (maps made
here get page-aligned host memory from ``device.aligned_empty``, which a CPU device reads in
place): cltex/envmap_device.py samples maps, cltex/envmap_convert.py converts them, cltex/envmap.py reads and writes
files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import checks, device
from . import envmap_reference as ref
from .errors import InputError

PROJECTIONS = ref.PROJECTIONS            # cube, latlong, sphere, angular
FILTERS = ref.FILTERS                    # nearest, bilinear, seamless
STORAGES = ("float32", "half")           # a cube's texels on the device (envmap_pack.device_cube)
LATLONG_AXES = tuple(ref.LATLONG_AXES)   # y_up, y_up_mirrored, z_up
CUBE_LAYOUTS = ("hcross", "vcross", "strip", "vstrip", "faces")
IMAGE_LAYOUTS = CUBE_LAYOUTS[:4]         # the cube layouts that are one image
LAYOUTS = CUBE_LAYOUTS + ("latlong", "sphere", "angular", "mirrorball")
# A photograph of a mirror ball cropped to the ball (HDRShop's "mirrored ball", Debevec's
# light probes before unwrapping), taken from far away (orthographic): the ball's centre
# reflects the direction back to the camera (+z), its rim the direction straight behind
# the ball (-z), +y up and +x right in the picture. That is the GL sphere map exactly, so a
# mirror ball is read as a "sphere" map. A perspective camera d ball radii away sees other
# reflections: up to 1/d radians off at the rim, half that halfway out (ray traced:
# d = 10 gives 5.7 and 2.8 degrees, d = 100 0.57 and 0.29), so shoot from afar and crop.
MIRROR_BALL = "sphere"
FACE_NAMES = ("posx", "negx", "posy", "negy", "posz", "negz")   # "{face}" in file templates

# (columns, rows) of each one-image layout, in face sizes, and the (row, column) cell of
# each face in the crosses; the vertical cross stores -Z rotated 180 degrees
_GRID = {"hcross": (4, 3), "vcross": (3, 4), "strip": (6, 1), "vstrip": (1, 6)}
_HCROSS = {0: (1, 2), 1: (1, 0), 2: (0, 1), 3: (2, 1), 4: (1, 1), 5: (1, 3)}
_VCROSS = {0: (1, 2), 1: (1, 0), 2: (0, 1), 3: (2, 1), 4: (1, 1), 5: (3, 1)}


@dataclass(frozen=True)
class EnvMap:
    """An environment: ``projection`` in PROJECTIONS and planar float32 ``data``,
    (C, 6, N, N) for "cube", (C, H, W) for "latlong", "sphere" and "angular".
    ``latlong_axes`` says how a lat-long's pixels map to directions.

    The device copies of ``data`` are cached by the array's identity while it lives
    (``envmap_device.release`` drops them at once): do not write into ``data`` after
    sampling a map; make a new EnvMap instead."""

    projection: str
    data: np.ndarray
    latlong_axes: str = "y_up"

    def __post_init__(self):
        checks.choice("projection", self.projection, PROJECTIONS)
        checks.choice("latlong_axes", self.latlong_axes, LATLONG_AXES)
        d = np.ascontiguousarray(self.data, dtype=np.float32)
        want = 4 if self.projection == "cube" else 3
        if d.ndim != want or not 1 <= d.shape[0] <= 4:
            raise InputError(f"data: expected planar {'(C, 6, N, N)' if want == 4 else '(C, H, W)'} "
                             f"with C in 1..4 for a {self.projection} map, got shape {d.shape}")
        if self.projection == "cube" and (d.shape[1] != 6 or d.shape[2] != d.shape[3]):
            raise InputError(f"data: a cube needs shape (C, 6, N, N), got {d.shape}")
        if self.projection in ("sphere", "angular") and d.shape[1] != d.shape[2]:
            raise InputError(f"data: a {self.projection} map must be square, got {d.shape[1:]}")
        if min(d.shape[1:]) < 1 or not np.all(np.isfinite(d)):
            raise InputError("data: expected a non-empty array of finite values")
        object.__setattr__(self, "data", d)

    @classmethod
    def unchecked(cls, projection: str, data: np.ndarray, latlong_axes: str = "y_up") -> "EnvMap":
        """An EnvMap of data known to be valid (a kernel's output: planar float32 of the
        right shape by construction, finite from finite input), without the O(size)
        checks of the constructor. ``data`` is used as it is."""
        env = object.__new__(cls)
        object.__setattr__(env, "projection", projection)
        object.__setattr__(env, "data", data)
        object.__setattr__(env, "latlong_axes", latlong_axes)
        return env

    @property
    def channels(self) -> int:
        return self.data.shape[0]

    @property
    def size(self) -> int:
        """Face size N for a cube, height for the 2D maps."""
        return self.data.shape[-1] if self.projection == "cube" else self.data.shape[1]

    def faces(self) -> np.ndarray:
        """A cube's faces as (6, N, N, C) (+X..-Z, top row first): a view of the planar
        ``data`` (no copy, so not C-contiguous for C > 1). NumPy's operations follow its
        memory order, so they cost what they cost on a copy (tests/test_api_layout.py);
        ``np.ascontiguousarray`` gives interleaved texels where a library needs them."""
        if self.projection != "cube":
            raise InputError(f"env: faces() needs a cube map, got a {self.projection} map")
        return np.moveaxis(self.data, 0, -1)

    def image(self) -> np.ndarray:
        """A 2D map as (H, W, C): a view of the planar ``data`` (no copy, so not
        C-contiguous for C > 1; see ``faces``)."""
        if self.projection == "cube":
            raise InputError("env: image() needs a 2D map; use faces() or to_layout() for a cube")
        return np.moveaxis(self.data, 0, -1)


def require_env(env, name: str = "env") -> EnvMap:
    """``env`` if it is an EnvMap, else InputError naming ``name``."""
    if not isinstance(env, EnvMap):
        raise checks.fail(name, "an EnvMap", type(env).__name__)
    return env


def require_cube(env, name: str = "env") -> EnvMap:
    """``env`` if it is a cube EnvMap, else InputError naming ``name``."""
    if require_env(env, name).projection != "cube":
        raise checks.fail(name, "a cube map", f"a {env.projection} map")
    return env


# Construction from arrays ------------------------------------------------------------
def _hwc_view(arr, name: str) -> np.ndarray:
    """``arr`` as an (H, W, C) numeric image, checked (numeric, 1..4 channels, finite in its
    own type), not copied."""
    a = np.asarray(arr)
    if a.dtype.kind not in "fiu":
        raise checks.fail(name, "a numeric image", f"dtype {a.dtype}")
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or not 1 <= a.shape[2] <= 4:
        raise checks.fail(name, "an (H, W) or (H, W, 1..4) image", f"shape {a.shape}")
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise InputError(f"{name}: contains NaN or infinite values")
    return a


def _hwc(arr, name: str) -> np.ndarray:
    return _hwc_view(arr, name).astype(np.float32)


def _planar_cube(imgs, whole=None) -> EnvMap:
    """The cube EnvMap of six checked, equal (N, N, C) images (``_hwc_view``): one
    transposing copy into a page-aligned planar (C, 6, N, N) float32 array (which the
    device reads in place), from ``whole`` (their (6, N, N, C) array) where given. A
    float32 cast can overflow a wider type: such data is refused as the constructor
    refuses it."""
    n, _, c = imgs[0].shape
    if n == 0:
        raise InputError("data: expected a non-empty array of finite values")
    data = device.aligned_empty((c, 6, n, n), np.float32)
    with np.errstate(over="ignore"):
        if whole is not None:
            data[...] = np.moveaxis(whole, -1, 0)
        else:
            for f, im in enumerate(imgs):
                data[:, f] = np.moveaxis(im, -1, 0)
    if imgs[0].dtype.itemsize > 4 and not np.isfinite(data).all():
        raise InputError("data: expected a non-empty array of finite values")
    return EnvMap.unchecked("cube", data)


def from_faces(faces) -> EnvMap:
    """A cube from six face images, +X, -X, +Y, -Y, +Z, -Z, each (N, N) or (N, N, C)
    (a list, or one (6, N, N[, C]) array), top row first, as OpenGL takes them."""
    whole = None
    if isinstance(faces, np.ndarray) and faces.ndim in (3, 4) and faces.shape[0] == 6:
        whole = faces if faces.ndim == 4 else faces[..., None]
        faces = list(faces)
    if not isinstance(faces, (list, tuple)) or len(faces) != 6:
        got = len(faces) if isinstance(faces, (list, tuple)) else type(faces).__name__
        raise checks.fail("faces", "six face images (+X, -X, +Y, -Y, +Z, -Z)", str(got))
    imgs = [_hwc_view(f, f"faces[{ref.FACES[i]}]") for i, f in enumerate(faces)]
    return _checked_faces(imgs, whole)


def _checked_faces(imgs, whole=None) -> EnvMap:
    for i, im in enumerate(imgs):
        if im.shape[0] != im.shape[1]:
            raise InputError(f"faces[{ref.FACES[i]}]: a cube face must be square, got "
                             f"{im.shape[1]}x{im.shape[0]} (width x height)")
    first = imgs[0].shape
    for i, im in enumerate(imgs):
        if im.shape != first:
            raise InputError(f"faces[{ref.FACES[i]}]: all faces must have the same size and "
                             f"channels; +X is {first}, {ref.FACES[i]} is {im.shape}")
    return _planar_cube(imgs, whole)


def _cell(layout: str, face: int) -> tuple[int, int]:
    """(row, column) of ``face`` in a one-image layout, in face sizes."""
    if layout in ("hcross", "vcross"):
        return (_HCROSS if layout == "hcross" else _VCROSS)[face]
    return (0, face) if layout == "strip" else (face, 0)


def _face_size(layout: str, h: int, w: int, name: str) -> int:
    cols, rows = _GRID[layout]
    if w * rows != h * cols or w % cols or w == 0:
        raise InputError(f"{name}: a {layout} image needs width:height = {cols}:{rows} with "
                         f"whole square faces, got {w}x{h}")
    return w // cols


def from_layout(image, layout: str, name: str = "image") -> EnvMap:
    """A cube from one (H, W[, C]) image in ``layout``: "hcross" (4x3, -X +Z +X -Z across
    the middle, +Y above and -Y below +Z), "vcross" (3x4, -Z below -Y rotated 180 degrees),
    "strip" (6x1, +X..-Z left to right) or "vstrip" (1x6, OpenEXR's N x 6N, top to bottom)."""
    checks.choice("layout", layout, IMAGE_LAYOUTS)
    img = _hwc_view(image, name)
    n = _face_size(layout, img.shape[0], img.shape[1], name)
    return _checked_faces(layout_faces(img, layout, n))


def layout_faces(img: np.ndarray, layout: str, n: int) -> list[np.ndarray]:
    """The six (N, N, C) face views of an (H, W, C) image in ``layout``."""
    faces = []
    for f in range(6):
        r, c = _cell(layout, f)
        face = img[r * n:(r + 1) * n, c * n:(c + 1) * n]
        faces.append(face[::-1, ::-1] if layout == "vcross" and f == 5 else face)
    return faces


def from_levels(levels: np.ndarray, table: np.ndarray, layout: str, latlong_axes: str = "y_up",
                name: str = "image") -> EnvMap:
    """``from_layout(table[levels], layout)`` for a one-image cube layout, else
    ``from_image(table[levels], layout, latlong_axes)``, the same EnvMap with the same
    checks and messages, made in one pass: each texel's level looked up in ``table``
    (float32, finite, one entry per level: an image file's decode, such as sRGB to linear
    for 8-bit files) straight into the planar data, with no float image between."""
    if layout not in IMAGE_LAYOUTS:
        checks.choice("projection", layout, PROJECTIONS[1:])
    lv = _hwc_view(levels, name)
    h, w, c = lv.shape
    if layout in IMAGE_LAYOUTS:
        n = _face_size(layout, h, w, name)
        if n == 0:
            raise InputError("data: expected a non-empty array of finite values")
        data = device.aligned_empty((c, 6, n, n), np.float32)
        for f, face in enumerate(layout_faces(lv, layout, n)):
            for k in range(c):
                np.take(table, face[..., k], out=data[k, f], mode="clip")
        return EnvMap.unchecked("cube", data)
    _check_image_shape(layout, h, w, name)
    checks.choice("latlong_axes", latlong_axes, LATLONG_AXES)
    if min(h, w) < 1:
        raise InputError("data: expected a non-empty array of finite values")
    data = device.aligned_empty((c, h, w), np.float32)
    for k in range(c):
        np.take(table, lv[..., k], out=data[k], mode="clip")
    return EnvMap.unchecked(layout, data, latlong_axes)


def to_layout(env: EnvMap, layout: str) -> np.ndarray:
    """A cube's (H, W, C) image in ``layout`` (see ``from_layout``); unused cross cells are 0."""
    faces = require_cube(env).faces()
    checks.choice("layout", layout, IMAGE_LAYOUTS)
    return layout_image(faces, layout)


def layout_image(faces: np.ndarray, layout: str) -> np.ndarray:
    """(6, N, N, C) faces of any dtype as the (H, W, C) image of a one-image ``layout``
    (``to_layout``'s arrangement; unused cross cells 0)."""
    n, c = faces.shape[1], faces.shape[3]
    cols, rows = _GRID[layout]
    out = np.zeros((rows * n, cols * n, c), faces.dtype)
    for f in range(6):
        r, cc = _cell(layout, f)
        face = faces[f][::-1, ::-1] if layout == "vcross" and f == 5 else faces[f]
        out[r * n:(r + 1) * n, cc * n:(cc + 1) * n] = face
    return out


def from_image(image, projection: str, latlong_axes: str = "y_up", name: str = "image") -> EnvMap:
    """A 2D map ("latlong" 2:1, "sphere" or "angular" square) from an (H, W[, C]) image."""
    checks.choice("projection", projection, PROJECTIONS[1:])
    img = _hwc(image, name)
    _check_image_shape(projection, *img.shape[:2], name)
    return EnvMap(projection, np.moveaxis(img, -1, 0), latlong_axes)


def _check_image_shape(projection: str, h: int, w: int, name: str) -> None:
    if projection == "latlong" and w != 2 * h:
        raise InputError(f"{name}: a lat-long image needs width = 2 x height, got {w}x{h}")
    if projection in ("sphere", "angular") and w != h:
        raise InputError(f"{name}: a {projection} map must be square, got {w}x{h}")


def texel_directions(projection: str, size: int, latlong_axes: str = "y_up") -> np.ndarray:
    """Unit directions through the texel centres: (6, N, N, 3) for a cube, (H, W, 3) else
    (outside a disc map's disc: the rim direction -z)."""
    if projection == "cube":
        # ref.cube_direction face by face, broadcast (no per-texel index tables)
        c = 2 * (np.arange(size) + 0.5) / size - 1
        out = np.empty((6, size, size, 3))
        for f, (major, sign, s_axis, s_sign, t_axis, t_sign) in enumerate(ref.FACE_TABLE):
            out[f, :, :, major] = sign
            out[f, :, :, s_axis] = s_sign * c[None, :]
            out[f, :, :, t_axis] = t_sign * c[:, None]
        out /= np.sqrt(np.einsum("...i,...i->...", out, out))[..., None]
        return out
    w = 2 * size if projection == "latlong" else size
    u, v = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(size) + 0.5) / size)
    return ref.image_direction(projection, u.ravel(), v.ravel(), latlong_axes).reshape(size, w, 3)


# Procedural environments (float64 functions of direction, so tests have exact values) ----
# The sun where the default scene's light was before its sky lit it: world (-0.5, -0.8,
# 0.9), upper left behind the camera, 44 degrees up (environment frame: +Y up). Its disc
# (0.0086 sr) gives a surface facing it an irradiance of 3.9, a directional light of
# colour 3.9 / pi = 1.24 (render_light): on the floor 4-5x the sky's light, a clear day's
# ratio. The sky's colours are those of a clear sky at that exposure.
SUN_DIRECTION = (-0.5, 0.9, 0.8)
SUN_INTENSITY = 450.0
SKY_ZENITH, SKY_HORIZON, SKY_GROUND = (0.03, 0.11, 0.42), (0.28, 0.40, 0.62), (0.10, 0.075, 0.05)


SUN_RADIUS_DEG = 3.0                 # the disc's radius (then a one-degree soft edge)
SUN_COLOR = (1.0, 0.95, 0.85)        # the disc's tint, times SUN_INTENSITY


def sky_radiance(directions, sun=SUN_DIRECTION, sun_radius_deg: float = SUN_RADIUS_DEG,
                 sun_intensity: float = SUN_INTENSITY) -> np.ndarray:
    """(M, 3) linear RGB of a sky: a zenith-to-horizon blue gradient above, a brown ground
    below (+Y up), and a sun disc with a smooth one-degree edge of ``sun_intensity``.

    With y the unit direction's height, up = sqrt(clip(y, 0, 1)) and the soft horizon line
    b = clip(20 y + 1/2, 0, 1): ground (1 - b) + (horizon + (zenith - horizon) up) b, plus
    the disc. Computed from the two scalars per direction (y and the cosine to the sun),
    channel by channel, not on (M, 3) temporaries."""
    d = ref.float64_directions(directions)
    inv = 1.0 / np.sqrt(np.einsum("ij,ij->i", d, d))
    y = d[:, 1] * inv
    zenith, horizon, ground = SKY_ZENITH, SKY_HORIZON, SKY_GROUND
    up = np.sqrt(np.clip(y, 0, 1))
    blend = np.clip(y * 20 + 0.5, 0, 1)           # soft horizon line
    rgb = np.empty((len(d), 3))
    t = np.empty_like(y)
    for c in range(3):
        np.multiply(up, zenith[c] - horizon[c], out=t)
        t += horizon[c] - ground[c]
        t *= blend
        np.add(t, ground[c], out=rgb[:, c])
    s = np.asarray(sun, np.float64) / np.linalg.norm(sun)
    cos_ang = (d[:, 0] * s[0] + d[:, 1] * s[1] + d[:, 2] * s[2]) * inv   # (M, 3) @ (3,): 10x slower
    # the disc (and its edge) only where the angle is under radius + 0.5 degrees: arccos
    # of those few texels alone, the rest get exactly 0
    near = np.flatnonzero(cos_ang > np.cos(np.radians(sun_radius_deg + 0.5)))
    disc = np.clip(sun_radius_deg + 0.5 - np.degrees(np.arccos(np.clip(cos_ang[near], -1, 1))), 0, 1)
    rgb[near] += disc[:, None] * sun_intensity * np.array(SUN_COLOR)
    return rgb


def room_radiance(directions, squares: int = 4) -> np.ndarray:
    """(M, 3) linear RGB of a checkered room seen from its centre: the unit box |p|_inf = 1,
    each wall ``squares`` x ``squares`` checks in a wall-specific tint."""
    d = ref.float64_directions(directions)
    p = d / np.max(np.abs(d), axis=1, keepdims=True)
    face, _, _ = ref.cube_face_st(d)
    q = np.floor((p + 1) * squares / 2).clip(0, squares - 1).astype(np.int64)
    parity = (q.sum(axis=1) % 2)[:, None]
    tints = np.array([[0.9, 0.3, 0.3], [0.3, 0.9, 0.3], [0.9, 0.9, 0.9],
                      [0.4, 0.3, 0.2], [0.3, 0.3, 0.9], [0.9, 0.8, 0.3]])
    return np.where(parity == 1, tints[face], 0.08)


def procedural(name: str, size: int, projection: str = "cube", **kw) -> EnvMap:
    """"sky" or "room" evaluated at the texel centres of a ``projection`` map of ``size``."""
    funcs = {"sky": sky_radiance, "room": room_radiance}
    checks.choice("name", name, tuple(funcs))
    dirs = texel_directions(projection, size)
    vals = funcs[name](dirs.reshape(-1, 3), **kw)
    return EnvMap(projection, np.moveaxis(vals.reshape(dirs.shape[:-1] + (3,)), -1, 0))
