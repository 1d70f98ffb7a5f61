"""Environment maps on the OpenCL device: cube maps (OpenGL conventions exactly), lat-long
panoramas, GL sphere maps and Debevec angular maps; lookups by direction and conversions.

Conventions (formulas in cltex/envmap_reference.py, the float64 reference)
--------------------------------------------------------------------------
* Cube: faces +X, -X, +Y, -Y, +Z, -Z; the OpenGL 4.6 face-selection table; face images
  stored top row first and used unflipped (row = floor(t N), column = floor(s N)); ties
  X > Y > Z. Filters: "nearest", "bilinear" (GL LINEAR, each face clamped: seams show),
  "seamless" (ARB_seamless_cube_map; at a corner the missing texel is the mean of three).
* Lat-long "y_up" (default): +Y up, +Z at the centre, +X at u = 3/4, seam at -Z (as
  py360convert; the +Z cube face appears unmirrored in the middle). ``latlong_axes``:
  "y_up_mirrored" (+X at u = 1/4) and "z_up" (Blender: +Z up, +X centre, -Y at u = 3/4).
* Sphere map (GL SPHERE_MAP) and angular map (Debevec): +z at the centre, -z the rim,
  pictures with +y up (row 0 at the top is +y). A mirror-ball photograph cropped to the
  ball is a sphere map (layout "mirrorball", see MIRROR_BALL).
* Storage: ``EnvMap.data`` is planar float32 linear radiance, (C, 6, N, N) for a cube and
  (C, H, W) for the 2D maps, C in 1..4. Directions are (..., 3), any non-zero length.

* Mipmaps: ``mip_pyramid`` (solid-angle-weighted 2x2 box per face), ``glossy_pyramid``
  (Phong lobes), ``sample_lod`` (trilinear; lambda = log2 rho, rho the footprint in
  level-0 texels after face selection, ``lod``). Shading of G-buffers: cltex/reflect.py.

Files: LDR images (.png, .jpg) are decoded from sRGB to linear on load and encoded to sRGB
on save (values clipped to [0, 1]); .npy and .tif are linear as stored. HDR formats
(.hdr, .exr) are not read yet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import envmap_reference as ref
from . import imageio
from .errors import InputError
from .runtime import Runtime, resolve

PROJECTIONS = ref.PROJECTIONS            # cube, latlong, sphere, angular
FILTERS = ref.FILTERS                    # nearest, bilinear, seamless
STORAGES = ("float32", "half")           # a cube's texels on the device (see _device_cube)
LATLONG_AXES = tuple(ref.LATLONG_AXES)   # y_up, y_up_mirrored, z_up
CUBE_LAYOUTS = ("hcross", "vcross", "strip", "vstrip", "faces")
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
LDR_SUFFIXES = (".png", ".jpg", ".jpeg")
MAX_SUPERSAMPLE = 16
_KERNEL_FILE = "envmap.cl"

# (row, column) of each face in the crosses, in face-size units
_HCROSS = {0: (1, 2), 1: (1, 0), 2: (0, 1), 3: (2, 1), 4: (1, 1), 5: (1, 3)}
_VCROSS = {0: (1, 2), 1: (1, 0), 2: (0, 1), 3: (2, 1), 4: (1, 1), 5: (3, 1)}  # -Z rotated 180


@dataclass(frozen=True)
class EnvMap:
    """An environment: ``projection`` in PROJECTIONS and planar float32 ``data``,
    (C, 6, N, N) for "cube", (C, H, W) for "latlong", "sphere" and "angular".
    ``latlong_axes`` says how a lat-long's pixels map to directions."""

    projection: str
    data: np.ndarray
    latlong_axes: str = "y_up"

    def __post_init__(self):
        if self.projection not in PROJECTIONS:
            raise InputError(f"projection: expected one of {', '.join(PROJECTIONS)}, "
                             f"got {self.projection!r}")
        if self.latlong_axes not in LATLONG_AXES:
            raise InputError(f"latlong_axes: expected one of {', '.join(LATLONG_AXES)}, "
                             f"got {self.latlong_axes!r}")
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
    def _trusted(cls, projection: str, data: np.ndarray, latlong_axes: str = "y_up") -> "EnvMap":
        """An EnvMap of a kernel's output, without the O(size) checks of __init__ (the
        shape is right by construction; finite input gives finite output)."""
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
        """A cube's faces as (6, N, N, C) (+X..-Z, top row first)."""
        if self.projection != "cube":
            raise InputError(f"env: faces() needs a cube map, got a {self.projection} map")
        return np.moveaxis(self.data, 0, -1)

    def image(self) -> np.ndarray:
        """A 2D map as (H, W, C)."""
        if self.projection == "cube":
            raise InputError("env: image() needs a 2D map; use faces() or to_layout() for a cube")
        return np.moveaxis(self.data, 0, -1)


# Construction from arrays ------------------------------------------------------------
def _hwc(arr, name: str) -> np.ndarray:
    a = np.asarray(arr)
    if a.dtype.kind not in "fiu":
        raise InputError(f"{name}: expected a numeric image, got dtype {a.dtype}")
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or not 1 <= a.shape[2] <= 4:
        raise InputError(f"{name}: expected an (H, W) or (H, W, 1..4) image, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name}: contains NaN or infinite values")
    return a.astype(np.float32)


def from_faces(faces) -> EnvMap:
    """A cube from six face images, +X, -X, +Y, -Y, +Z, -Z, each (N, N) or (N, N, C)
    (a list, or one (6, N, N[, C]) array), top row first, as OpenGL takes them."""
    if isinstance(faces, np.ndarray) and faces.ndim in (3, 4) and faces.shape[0] == 6:
        faces = list(faces)
    if not isinstance(faces, (list, tuple)) or len(faces) != 6:
        raise InputError(f"faces: expected six face images (+X, -X, +Y, -Y, +Z, -Z), "
                         f"got {len(faces) if isinstance(faces, (list, tuple)) else type(faces).__name__}")
    imgs = [_hwc(f, f"faces[{ref.FACES[i]}]") for i, f in enumerate(faces)]
    for i, im in enumerate(imgs):
        if im.shape[0] != im.shape[1]:
            raise InputError(f"faces[{ref.FACES[i]}]: a cube face must be square, got "
                             f"{im.shape[1]}x{im.shape[0]} (width x height)")
    first = imgs[0].shape
    for i, im in enumerate(imgs):
        if im.shape != first:
            raise InputError(f"faces[{ref.FACES[i]}]: all faces must have the same size and "
                             f"channels; +X is {first}, {ref.FACES[i]} is {im.shape}")
    return EnvMap("cube", np.moveaxis(np.stack(imgs), -1, 0))


def _layout_grid(layout: str, h: int, w: int, name: str):
    cols, rows = {"hcross": (4, 3), "vcross": (3, 4), "strip": (6, 1), "vstrip": (1, 6)}[layout]
    if w * rows != h * cols or w % cols:
        raise InputError(f"{name}: a {layout} image needs width:height = {cols}:{rows} with "
                         f"whole square faces, got {w}x{h}")
    return w // cols


def from_layout(image, layout: str, name: str = "image") -> EnvMap:
    """A cube from one (H, W[, C]) image in ``layout``: "hcross" (4x3, -X +Z +X -Z across
    the middle, +Y above and -Y below +Z), "vcross" (3x4, -Z below -Y rotated 180 degrees),
    "strip" (6x1, +X..-Z left to right) or "vstrip" (1x6, OpenEXR's N x 6N, top to bottom)."""
    if layout not in CUBE_LAYOUTS[:4]:
        raise InputError(f"layout: expected one of {', '.join(CUBE_LAYOUTS[:4])}, got {layout!r}")
    img = _hwc(image, name)
    n = _layout_grid(layout, img.shape[0], img.shape[1], name)
    faces = []
    for f in range(6):
        if layout in ("hcross", "vcross"):
            r, c = (_HCROSS if layout == "hcross" else _VCROSS)[f]
        else:
            r, c = (0, f) if layout == "strip" else (f, 0)
        face = img[r * n:(r + 1) * n, c * n:(c + 1) * n]
        if layout == "vcross" and f == 5:
            face = face[::-1, ::-1]
        faces.append(face)
    return from_faces(faces)


def to_layout(env: EnvMap, layout: str) -> np.ndarray:
    """A cube's (H, W, C) image in ``layout`` (see ``from_layout``); unused cross cells are 0."""
    faces = _cube(env, "env").faces()
    if layout not in CUBE_LAYOUTS[:4]:
        raise InputError(f"layout: expected one of {', '.join(CUBE_LAYOUTS[:4])}, got {layout!r}")
    n, c = faces.shape[1], faces.shape[3]
    cols, rows = {"hcross": (4, 3), "vcross": (3, 4), "strip": (6, 1), "vstrip": (1, 6)}[layout]
    out = np.zeros((rows * n, cols * n, c), np.float32)
    for f in range(6):
        if layout in ("hcross", "vcross"):
            r, cc = (_HCROSS if layout == "hcross" else _VCROSS)[f]
        else:
            r, cc = (0, f) if layout == "strip" else (f, 0)
        face = faces[f][::-1, ::-1] if layout == "vcross" and f == 5 else faces[f]
        out[r * n:(r + 1) * n, cc * n:(cc + 1) * n] = face
    return out


def from_image(image, projection: str, latlong_axes: str = "y_up", name: str = "image") -> EnvMap:
    """A 2D map ("latlong" 2:1, "sphere" or "angular" square) from an (H, W[, C]) image."""
    img = _hwc(image, name)
    h, w = img.shape[:2]
    if projection == "latlong" and w != 2 * h:
        raise InputError(f"{name}: a lat-long image needs width = 2 x height, got {w}x{h}")
    if projection in ("sphere", "angular") and w != h:
        raise InputError(f"{name}: a {projection} map must be square, got {w}x{h}")
    if projection not in PROJECTIONS[1:]:
        raise InputError(f"projection: expected latlong, sphere or angular, got {projection!r}")
    return EnvMap(projection, np.moveaxis(img, -1, 0), latlong_axes)


def _cube(env, name):
    if not isinstance(env, EnvMap):
        raise InputError(f"{name}: expected an EnvMap, got {type(env).__name__}")
    if env.projection != "cube":
        raise InputError(f"{name}: expected a cube map, got a {env.projection} map")
    return env


# Files -------------------------------------------------------------------------------
def srgb_to_linear(c):
    """IEC 61966-2-1 decode."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    """IEC 61966-2-1 encode, input clipped to [0, 1]."""
    c = np.clip(np.asarray(c, np.float64), 0, 1)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _read(path, srgb) -> np.ndarray:
    path = Path(path)
    img = imageio.read_image(path)
    if srgb if srgb is not None else path.suffix.lower() in LDR_SUFFIXES:
        img = srgb_to_linear(img).astype(np.float32)
    return img


def load(path, layout: str | None = None, *, srgb: bool | None = None,
         latlong_axes: str = "y_up") -> EnvMap:
    """Read an environment map.

    path : a file, six files (+X, -X, +Y, -Y, +Z, -Z), or a template containing "{face}"
        (filled with posx, negx, posy, negy, posz, negz).
    layout : one of LAYOUTS, or None to guess from the aspect (4:3 hcross, 3:4 vcross,
        6:1 strip, 1:6 vstrip, 2:1 latlong; a square image needs "sphere", "angular" or
        "mirrorball": a mirror-ball photograph cropped to the ball, read as a sphere map,
        see MIRROR_BALL).
    srgb : decode sRGB to linear; None: for .png/.jpg only.
    """
    if isinstance(path, (list, tuple)) or "{face}" in str(path):
        paths = list(path) if isinstance(path, (list, tuple)) else \
            [str(path).replace("{face}", f) for f in FACE_NAMES]
        if len(paths) != 6:
            raise InputError(f"path: expected six face files, got {len(paths)}")
        return from_faces([_read(p, srgb) for p in paths])
    img = _read(path, srgb)
    h, w = img.shape[:2]
    if layout is None:
        guesses = {(4, 3): "hcross", (3, 4): "vcross", (6, 1): "strip", (1, 6): "vstrip",
                   (2, 1): "latlong"}
        g = math.gcd(w, h)
        layout = guesses.get((w // g, h // g))
        if layout is None:
            raise InputError(f"{path}: cannot tell the layout of a {w}x{h} image; pass layout= "
                             f"one of {', '.join(LAYOUTS)}")
    if layout in CUBE_LAYOUTS[:4]:
        return from_layout(img, layout, name=str(path))
    if layout in ("latlong", "sphere", "angular", "mirrorball"):
        return from_image(img, MIRROR_BALL if layout == "mirrorball" else layout, latlong_axes,
                          name=str(path))
    raise InputError(f"layout: expected one of {', '.join(LAYOUTS)}, got {layout!r}")


def save(env: EnvMap, path, layout: str | None = None, *, srgb: bool | None = None,
         bits: int = 8) -> list[Path]:
    """Write ``env``; a cube as ``layout`` (default "hcross"; "faces" needs a "{face}"
    template). PNG output is sRGB-encoded (srgb=None), .npy/.tif linear. Returns the paths."""
    path = str(path)
    suffix = Path(path).suffix.lower()
    encode = srgb if srgb is not None else suffix in LDR_SUFFIXES

    def write(p, img):
        img = linear_to_srgb(img) if encode else img
        return imageio.write_image(p, img, bits=bits)

    if env.projection == "cube":
        layout = layout or "hcross"
        if layout == "faces":
            if "{face}" not in path:
                raise InputError(f"path: layout 'faces' needs a template with {{face}}, got {path!r}")
            return [write(path.replace("{face}", n), f) for n, f in zip(FACE_NAMES, env.faces())]
        return [write(path, to_layout(env, layout))]
    if layout not in (None, env.projection):
        raise InputError(f"layout: a {env.projection} map is written as itself; convert() first")
    return [write(path, env.image())]


# Device execution ----------------------------------------------------------------------
def _check_storage(src: EnvMap, storage: str) -> None:
    if storage not in STORAGES:
        raise InputError(f"storage: expected one of {', '.join(STORAGES)}, got {storage!r}")
    if storage != "float32" and src.projection != "cube":
        raise InputError(f"storage: {storage!r} is for cube maps; a {src.projection} map "
                         "is stored as float32")


def _options(src: EnvMap, filter: str, real, dst: str | None = None, k: int = 1,
             storage: str = "float32"):
    if filter not in FILTERS:
        raise InputError(f"filter: expected one of {', '.join(FILTERS)}, got {filter!r}")
    _check_storage(src, storage)
    opts = [f"-DCLTEX_SRC={PROJECTIONS.index(src.projection)}",
            f"-DCLTEX_FILTER={FILTERS.index(filter)}", f"-DCLTEX_CHANNELS={src.channels}"]
    if storage != "float32":
        opts.append(f"-DCLTEX_STORAGE={STORAGES.index(storage)}")
    if dst is not None:
        opts += [f"-DCLTEX_DST={PROJECTIONS.index(dst)}", f"-DCLTEX_SUPER={k}"]
    if real is np.float64:
        opts.append("-DCLTEX_FP64")
    return tuple(opts)


def _src_args(rt, env: EnvMap, real, storage: str = "float32"):
    buf = _upload(rt, env, storage)
    n0 = env.data.shape[-1]
    n1 = env.data.shape[-2]
    m = ref.LATLONG_AXES[env.latlong_axes]
    return [buf, np.int32(n0), np.int32(n1), *[real(v) for v in m.reshape(-1)]]


_CACHE_ENTRIES = 8
_device_cache: "OrderedDict" = None


def _cached(rt, key_obj, kind: str, make):
    """Device data derived from ``key_obj`` (an array, by identity), made once by
    ``make()`` and kept per runtime while ``key_obj`` is alive and among the last
    _CACHE_ENTRIES used (the entry holds references to both, so neither id is reused while
    cached). Padded cubes, padded mip pyramids and geometry tables live here."""
    value = _cache_get(rt, key_obj, kind)
    if value is None:
        value = make()
        _cache_put(rt, key_obj, kind, value)
    return value


def _cache_get(rt, key_obj, kind: str):
    """The cached value (see ``_cached``) or None."""
    if _device_cache is None:
        return None
    key = (id(rt), kind, id(key_obj))
    hit = _device_cache.get(key)
    if hit is not None and hit[0] is key_obj and hit[1] is rt:
        _device_cache.move_to_end(key)
        return hit[2]
    return None


def release(env: EnvMap) -> None:
    """Drop the device copies made for ``env`` (padded cubes in either storage, mip
    pyramids) now, rather than when the cache (the last _CACHE_ENTRIES) lets them go: for
    loops over many environments that want their device memory back at once."""
    if _device_cache is None or not isinstance(env, EnvMap):
        return
    owned = {id(env.data)}
    for key, (key_obj, _, value) in list(_device_cache.items()):
        if key_obj is env.data and key[1] == "levels":     # its pyramid is keyed on a level
            owned.update(id(lev.data) for lev in value)
    for key in [k for k, v in _device_cache.items() if id(v[0]) in owned]:
        del _device_cache[key]


def _cache_put(rt, key_obj, kind: str, value) -> None:
    from collections import OrderedDict

    global _device_cache
    if _device_cache is None:
        _device_cache = OrderedDict()
    _device_cache[(id(rt), kind, id(key_obj))] = (key_obj, rt, value)
    while len(_device_cache) > _CACHE_ENTRIES:
        _device_cache.popitem(last=False)


def _upload(rt, env: EnvMap, storage: str = "float32"):
    """Device copy of env.data, cached per runtime: a cube padded (and packed) on the device
    by ``_device_cube``, a 2D map as it is."""
    if env.projection == "cube":
        return _cached(rt, env.data, "cube-" + storage, lambda: _device_cube(rt, env.data, storage))
    return _cached(rt, env.data, "data", lambda: rt.to_device(env.data))


def _device_cube(rt, data: np.ndarray, storage: str):
    """The cube (C, 6, N, N) on the device, padded as ``pad_cube`` pads it, in the layout of
    ``storage``: "float32" planar (C, 6, N + 2, N + 2), bit for bit ``pad_cube(data)``;
    "half" planar (ceil(C / 2), 6, N + 2, N + 2) words of two IEEE half floats
    (kernels/envmap.h; relative error 2^-11, 4.9e-4, at most; magnitudes under 2^-14,
    6.1e-5, stored as 0 and over 65504 clamped). Two kernels: the interior copy
    (contiguous, vectorised) and the listed ring texels (``_ring_entries``); the source is
    read in place on a CPU device."""
    import pyopencl as cl

    c, _, n, _ = data.shape
    np2 = n + 2
    opts = (f"-DCLTEX_CHANNELS={c}", f"-DCLTEX_STORAGE={STORAGES.index(storage)}")
    words = (c if storage == "float32" else (c + 1) // 2) * 6 * np2 * np2
    dst = cl.Buffer(rt.context, cl.mem_flags.READ_WRITE, words * 4)
    src = _host_buffer(rt, data)
    inner = rt.kernel(_KERNEL_FILE, "envmap_pack_interior", opts)
    inner.set_args(src, np.int32(n), dst)
    _launch(rt, inner, (n, n, 6), _CONVERT_GROUP)
    ent, count = _ring_entries(rt, n, storage == "half" and c % 2 == 1)
    ring = rt.kernel(_KERNEL_FILE, "envmap_pack_ring", opts)
    ring.set_args(src, np.int32(n), ent, dst)
    _launch(rt, ring, (count,))
    rt.queue.finish()
    src.release()
    return dst


def _ring_entries(rt, n: int, pairs: bool):
    """(device table, entry count) for ``envmap_pack_ring``: 8 ints per padded texel to
    write, d, its three sources, its right neighbour's three, flags (kernels/envmap.cl);
    the ring of every face, and column N - 1 too when ``pairs`` (half storage, odd C).
    Cached per runtime and (n, pairs)."""
    def make():
        dst, src, cdst, three = _ring_index(n)
        np2 = n + 2
        total = 6 * np2 * np2

        def sources(p):
            """(three source indices, corner flag) of padded texels p (ring or interior)."""
            f, rest = np.divmod(p, np2 * np2)
            jj, ii = np.divmod(rest, np2)
            s3 = np.repeat(((f * n + jj - 1) * n + ii - 1)[:, None], 3, axis=1)
            on_ring = (ii == 0) | (ii == np2 - 1) | (jj == 0) | (jj == np2 - 1)
            at = np.minimum(np.searchsorted(dst, p), len(dst) - 1)
            edge = on_ring & (dst[at] == p)
            s3[edge] = src[at[edge], None]
            cat = np.minimum(np.searchsorted(cdst, p), len(cdst) - 1)
            corner = on_ring & (cdst[cat] == p)
            s3[corner] = three[:, cat[corner]].T
            return s3, corner.astype(np.int32)

        rows = np.concatenate([dst, cdst])
        if pairs:
            rows = np.concatenate([rows, ((np.arange(6)[:, None] * np2 + np.arange(n) + 1) * np2 + n).ravel()])
        right = np.minimum(rows + 1, total - 1)
        (s_self, c_self), (s_right, c_right) = sources(rows), sources(right)
        ent = np.empty((len(rows), 8), np.int32)
        ent[:, 0] = rows
        ent[:, 1:4] = s_self
        ent[:, 4:7] = s_right
        ent[:, 7] = c_self | (c_right << 1)
        return rt.to_device(ent), len(rows)
    key = _ring_keys.setdefault((n, pairs), np.empty(0))
    return _cached(rt, key, "ring", make)


_ring_keys: dict = {}


_PAGE = 4096


def _aligned_empty(shape, dtype=np.float32) -> np.ndarray:
    """np.empty(shape, dtype) starting on a page boundary (PoCL's CPU devices use such
    memory in place for CL_MEM_USE_HOST_PTR buffers instead of copying it)."""
    nbytes = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    raw = np.empty(nbytes + _PAGE, np.uint8)
    off = (-raw.ctypes.data) % _PAGE
    return raw[off:off + nbytes].view(dtype).reshape(shape)


def _host_buffer(rt, array: np.ndarray, write: bool = False):
    """A buffer over ``array``'s own memory (CL_MEM_USE_HOST_PTR): zero-copy on CPU devices
    (page-aligned arrays, see ``_aligned_empty``), a copy at creation / at ``_read_back`` on
    others. The buffer keeps the array referenced."""
    import pyopencl as cl

    mf = cl.mem_flags
    flags = (mf.WRITE_ONLY if write else mf.READ_ONLY) | mf.USE_HOST_PTR
    return cl.Buffer(rt.context, flags, hostbuf=array)


def _read_back(rt, buf, array: np.ndarray) -> np.ndarray:
    """``array`` (the host memory of ``_host_buffer(rt, array, write=True)``) made current
    after the kernels that write ``buf``: a map and unmap (no copy on CPU devices), then the
    buffer released."""
    import pyopencl as cl

    if array.size:
        mapped, _ = cl.enqueue_map_buffer(rt.queue, buf, cl.map_flags.READ, 0, array.shape,
                                          array.dtype, is_blocking=True)
        if mapped.ctypes.data != array.ctypes.data:    # a device with its own memory
            array[...] = mapped
        mapped.base.release(rt.queue)
        rt.queue.finish()
    buf.release()
    return array


def _ring_index(n: int):
    """Cached gather tables of ``pad_cube`` for face size n: (destination flat indices
    into a (6, N + 2, N + 2) face stack, source flat indices into (6, N, N) for the edge
    texels, and for the 24 corner texels the three source indices each); destinations
    ascending. O(N) work: only the 6 (4 N + 4) ring texels are enumerated."""
    hit = _ring_cache.get(n)
    if hit is not None:
        return hit
    k = np.arange(-1, n + 1)
    inner = np.arange(n)
    i1 = np.concatenate([k, k, np.full(n, -1), np.full(n, n)])     # top, bottom, left, right
    j1 = np.concatenate([np.full(n + 2, -1), np.full(n + 2, n), inner, inner])
    f = np.repeat(np.arange(6), len(i1))
    i, j = np.tile(i1, 6), np.tile(j1, 6)
    order = np.argsort((f * (n + 2) + j + 1) * (n + 2) + i + 1)
    f, i, j = f[order], i[order], j[order]
    f2, i2, j2, corner = ref.seamless_texel(f, i, j, n)
    dst = (f * (n + 2) + j + 1) * (n + 2) + i + 1
    src = (f2 * n + j2) * n + i2
    ci, cj = np.clip(i, 0, n - 1), np.clip(j, 0, n - 1)
    three = []
    for ii, jj in ((ci, cj), (i, cj), (ci, j)):
        g, a, b, _ = ref.seamless_texel(f[corner], ii[corner], jj[corner], n)
        three.append((g * n + b) * n + a)
    hit = (dst[~corner], src[~corner], dst[corner], np.stack(three))
    if len(_ring_cache) > 16:
        _ring_cache.clear()
    _ring_cache[n] = hit
    return hit


_ring_cache: dict = {}


def pad_cube(data: np.ndarray) -> np.ndarray:
    """(C, 6, N, N) -> (C, 6, N + 2, N + 2) with a one-texel border ring per face holding
    the ARB_seamless_cube_map neighbours (``envmap_reference.seamless_texel``); each ring
    corner is the mean of the three texels that meet at that cube corner. The kernels
    read the seamless 2x2 footprint from it directly."""
    c, _, n, _ = data.shape
    out = _aligned_empty((c, 6, n + 2, n + 2), np.float32)
    out[:, :, 1:-1, 1:-1] = data
    dst, src, cdst, three = _ring_index(n)
    flat = data.reshape(c, -1)
    o = out.reshape(c, -1)
    o[:, dst] = flat[:, src]
    o[:, cdst] = (flat[:, three[0]] + flat[:, three[1]] + flat[:, three[2]]) / np.float32(3)
    return out


def _launch(rt, kern, size, group: int = 16):
    """Exact launches (no bounds checks in the kernels): axis 0 as a multiple of ``group``
    (work-groups of group x 1 x 1) plus a tail."""
    import pyopencl as cl

    n0, rest = size[0], tuple(size[1:])
    main = n0 // group * group
    if main:
        cl.enqueue_nd_range_kernel(rt.queue, kern, (main, *rest), (group, *(1 for _ in rest)))
    if n0 > main:
        cl.enqueue_nd_range_kernel(rt.queue, kern, (n0 - main, *rest), None,
                                   global_work_offset=(main, *(0 for _ in rest)))


def _real(dtype):
    real = np.dtype(dtype).type
    if real not in (np.float32, np.float64):
        raise InputError(f"dtype: expected float32 or float64, got {np.dtype(dtype)}")
    return real


def check_directions(directions, dtype=np.float32, name: str = "directions") -> np.ndarray:
    """(M, 3) finite, non-zero directions of ``dtype`` (``envmap_reference.check_directions``'s
    checks, same messages) without a float64 copy; see ``planar_directions``."""
    return planar_directions(directions, dtype, name).T


def planar_directions(directions, dtype=np.float32, name: str = "directions") -> np.ndarray:
    """Validate (..., 3) directions and return them as one contiguous planar (3, M) array of
    ``dtype`` (the kernels' layout): one copy, checks on the contiguous rows (a NaN or
    infinity anywhere makes the sum non-finite; zero rows are found without reducing over
    the short axis). Other input types are checked in their own type before the cast
    (tiny float64 values are rescaled per direction first, so none flushes to zero)."""
    d = np.asarray(directions)
    if d.dtype.kind not in "fiu":
        raise InputError(f"{name}: expected a numeric (M, 3) array, got dtype {d.dtype}")
    if d.ndim < 1 or d.shape[-1] != 3:
        raise InputError(f"{name}: expected shape (..., 3), got {d.shape}")
    d = d.reshape(-1, 3)
    if d.dtype != dtype and d.dtype.kind == "f" and np.dtype(dtype).itemsize < d.dtype.itemsize:
        big = np.abs(d).max(axis=1) if len(d) else np.ones(0)
        if len(d) and 0 < big.min() < 1e-30:
            d = d / np.where(big > 0, big, 1)[:, None]
    out = _aligned_empty((3, len(d)), dtype)
    with np.errstate(over="ignore", invalid="ignore"):
        out[...] = d.T
    if not np.isfinite(np.add.reduce(out, axis=None, dtype=np.float64)):
        if not np.isfinite(d).all() or not np.isfinite(out).all():
            raise InputError(f"{name}: expected finite values, found NaN or infinity")
    zero = (out[0] == 0) & (out[1] == 0) & (out[2] == 0)
    if zero.any():
        raise InputError(f"{name}: zero-length direction at index {int(np.argmax(zero))}; "
                         "a direction must be non-zero")
    return out


def _planar(d: np.ndarray, real) -> np.ndarray:
    """(M, 3) -> contiguous (3, M) of ``real`` (one copy)."""
    out = np.empty((3, len(d)), real)
    out[...] = d.T
    return out


def sample(env: EnvMap, directions, filter: str = "seamless", *, dtype=np.float32,
           storage: str = "float32", runtime: Runtime | str | None = None) -> np.ndarray:
    """Look ``env`` up along ``directions``.

    Parameters
    ----------
    env : EnvMap
    directions : (..., 3) float, finite and non-zero (need not be unit length)
    filter : "nearest", "bilinear" or "seamless" (2D maps: "seamless" is bilinear)
    dtype : float32, or float64 (the device's fp64 variant, for accuracy checks)
    storage : a cube's texels on the device, "float32" or "half" (IEEE half floats: 2/3 of
        the memory for RGB and, with the seamless filter, half the gathers; relative error
        up to 4.9e-4, magnitudes under 6.1e-5 stored as 0; see ``_device_cube``)

    Returns
    -------
    (..., C) array of ``dtype``: linear radiance.
    """
    if not isinstance(env, EnvMap):
        raise InputError(f"env: expected an EnvMap, got {type(env).__name__}")
    real = _real(dtype)
    shape = np.shape(directions)[:-1]
    planar = planar_directions(directions, real)
    m = planar.shape[1]
    if m == 0:
        return np.zeros(shape + (env.channels,), real)
    rt = resolve(runtime)
    if real is np.float64:
        rt.require_fp64("dtype=float64")
    dirs = _host_buffer(rt, planar)
    res = _aligned_empty((env.channels, m), real)
    out = _host_buffer(rt, res, write=True)
    _enqueue_sample(rt, env, filter, real, storage, dirs, m, out)
    _read_back(rt, out, res)
    dirs.release()
    return res.T.reshape(shape + (env.channels,))


def _enqueue_sample(rt, env: EnvMap, filter: str, real, storage: str, dirs, m: int, out) -> None:
    """Enqueue ``envmap_sample`` of m planar directions (device buffer ``dirs``) into
    ``out``; no wait. Also the benchmark's kernel timing."""
    kern = rt.kernel(_KERNEL_FILE, "envmap_sample", _options(env, filter, real, storage=storage))
    kern.set_args(*_src_args(rt, env, real, storage), dirs, np.int32(m), out)
    _launch(rt, kern, (m,), _SAMPLE_GROUP)


_SAMPLE_GROUP = 128


# Mipmaps: pyramid, level of detail, trilinear lookups ------------------------------------
def mip_pyramid(env: EnvMap) -> list[EnvMap]:
    """The cube's mip levels, level 0 (``env`` itself) first: 2x2 box filtering per face,
    each texel weighted by its solid angle (``envmap_reference.cube_mipmaps``), down to a
    face size of 1 or the first odd size. Blocks never straddle a face edge; the seams are
    handled when a level is sampled (each level is padded with its seamless ring)."""
    cube = _cube(env, "env")
    return [cube] + [EnvMap("cube", lev.astype(np.float32)) for lev in ref.cube_mipmaps(cube.data)[1:]]


def _device_pyramid(rt, levels: list[EnvMap], key_obj):
    """(buffer of the concatenated padded levels, buffer of int32 level offsets), cached."""
    def make():
        padded = [pad_cube(l.data).reshape(-1) for l in levels]
        offs = np.cumsum([0] + [p.size for p in padded[:-1]]).astype(np.int32)
        return rt.to_device(np.concatenate(padded)), rt.to_device(offs)
    return _cached(rt, key_obj, "pyramid", make)


def _pyramid_of(rt, env, levels):
    """Levels and device pyramid for ``env``: ``levels`` given (a list of cube EnvMaps,
    level 0 first, each half the size of the one before), else ``mip_pyramid(env)``."""
    if levels is None:
        levels = _cached(rt, env.data, "levels", lambda: mip_pyramid(env))
    else:
        levels = list(levels)
        for l, lev in enumerate(levels):
            _cube(lev, f"levels[{l}]")
            if lev.size != env.size >> l or lev.size << l != env.size or lev.channels != env.channels:
                raise InputError(f"levels[{l}]: expected a {env.size >> l}^2 face with "
                                 f"{env.channels} channels, got {lev.size}^2 x {lev.channels}")
    key = levels[0].data if len(levels) == 1 else levels[-1].data
    return levels, _device_pyramid(rt, levels, key)


def lod(env: EnvMap, directions, footprint, *, bias: float = 0.0, levels: int | None = None) -> np.ndarray:
    """The level of detail lambda (...,) that ``sample_lod`` uses (float64 formula of
    ``envmap_reference.cube_lambda``): rho = footprint (N / 2) (1 + a^2 + b^2) texels of
    level 0 after face selection, lambda = log2(rho) + bias in [0, levels - 1]."""
    cube = _cube(env, "env")
    shape = np.shape(directions)[:-1]
    d = ref.check_directions(directions)
    foot = np.broadcast_to(np.asarray(footprint, np.float64), shape).reshape(-1)
    nlev = len(ref.cube_mipmaps(np.zeros((1, 6, cube.size, cube.size)))) if levels is None else levels
    return ref.cube_lambda(d, foot, cube.size, nlev, bias).reshape(shape)


def sample_lod(env: EnvMap, directions, footprint, *, filter: str = "seamless",
               bias: float = 0.0, levels: list[EnvMap] | None = None, return_lod: bool = False,
               runtime: Runtime | str | None = None):
    """Trilinear (mipmapped) cube lookups: ``filter`` within mip levels floor(lambda) and
    floor(lambda) + 1, mixed linearly, lambda = log2(rho) + bias from the footprint.

    footprint : angular width (radians) of each lookup's cone of directions, a scalar or
        an array broadcast to directions.shape[:-1] (for pixels: the angle between
        neighbouring pixels' directions; ``reflect.reflect_shade(mip=True)`` takes it from
        the G-buffer neighbours). rho = footprint (N / 2) (1 + a^2 + b^2) level-0 texels
        after face selection (a, b the face coordinates in [-1, 1]), which is the same on
        both sides of a face edge, so the level is continuous across faces.
    levels : a prefiltered pyramid (``mip_pyramid``, ``glossy_pyramid``), else the box one.
    Returns (..., C) float32; with ``return_lod`` also lambda (...,).
    """
    cube = _cube(env, "env")
    if filter not in FILTERS:
        raise InputError(f"filter: expected one of {', '.join(FILTERS)}, got {filter!r}")
    shape = np.shape(directions)[:-1]
    planar = planar_directions(directions)
    foot = np.asarray(footprint, np.float32)
    if not np.all(np.isfinite(foot)) or np.any(foot < 0):
        raise InputError("footprint: expected finite angles >= 0 (radians)")
    try:
        foot = np.ascontiguousarray(np.broadcast_to(foot, shape).reshape(-1))
    except ValueError:
        raise InputError(f"footprint: shape {foot.shape} does not broadcast to {shape}") from None
    m = planar.shape[1]
    rt = resolve(runtime)
    levs, (buf, offs) = _pyramid_of(rt, cube, levels)
    if m == 0:
        out = np.zeros(shape + (cube.channels,), np.float32)
        return (out, np.zeros(shape, np.float32)) if return_lod else out
    kern = rt.kernel(_KERNEL_FILE, "envmap_sample_lod", _options(cube, filter, np.float32))
    res = rt.empty(m * cube.channels * 4)
    lam = rt.empty(m * 4)
    # the argument buffers are kept referenced until the launch (set_args does not)
    dbuf, fbuf = rt.to_device(planar), rt.to_device(foot)
    kern.set_args(buf, offs, np.int32(cube.size), np.int32(len(levs)), np.float32(bias),
                  dbuf, fbuf, np.int32(m), res, lam)
    _launch(rt, kern, (m,))
    out = rt.from_device(res, (cube.channels, m), np.float32).T.reshape(shape + (cube.channels,))
    if return_lod:
        return out, rt.from_device(lam, (m,), np.float32).reshape(shape)
    return out


def glossy_pyramid(env: EnvMap, exponents=None, *, max_size: int = 32) -> list[EnvMap]:
    """Prefiltered glossy levels for rough reflections: level l (face size N_l = N >> l)
    is the Phong lobe convolution max(d.w, 0)^e_l of the environment, each source texel
    weighted by its solid angle (``envmap_reference.phong_prefilter``, brute force, float64
    on the host), from the finest box level of at most 4 N_l and 64 texels a side. Default
    e_l = N_l^2 / 4: the lobe width 1/sqrt(e) is about one texel of level l (2 / N_l rad).
    Levels larger than ``max_size`` (lobes no wider than a texel) are the box levels, and
    level 0 is ``env`` itself. Use with ``sample_lod(levels=...)``."""
    cube = _cube(env, "env")
    box = mip_pyramid(cube)
    if exponents is None:
        exponents = [None] + [max(1.0, b.size ** 2 / 4) for b in box[1:]]
    exponents = list(exponents)
    if len(exponents) != len(box):
        raise InputError(f"exponents: expected {len(box)} values (one per level), got {len(exponents)}")
    out = [cube]
    for l in range(1, len(box)):
        if box[l].size > max_size:
            out.append(box[l])
            continue
        src = next(b for b in box if b.size <= min(4 * box[l].size, 64))
        out.append(EnvMap("cube", ref.phong_prefilter(src.data, float(exponents[l]),
                                                      box[l].size).astype(np.float32)))
    return out


def _density(projection: str, size: int) -> float:
    """Texels per radian at the centre of the map (texel spacing there)."""
    return {"cube": size / 2, "latlong": size / math.pi, "sphere": size / 4,
            "angular": size / (2 * math.pi)}[projection]


def supersample_factor(src: EnvMap, to: str, size: int) -> int:
    """k of the k x k subsamples per output texel: the source's texel density over the
    output's (at the maps' centres), rounded up, in [1, MAX_SUPERSAMPLE]."""
    ratio = _density(src.projection, src.size) / _density(to, size)
    return int(min(max(math.ceil(ratio - 1e-9), 1), MAX_SUPERSAMPLE))


def convert(env: EnvMap, to: str, size: int, *, filter: str = "seamless",
            supersample: int | None = None, latlong_axes: str = "y_up",
            storage: str = "float32", runtime: Runtime | str | None = None) -> EnvMap:
    """Resample ``env`` into projection ``to`` on the device.

    size : face size N for "cube", height H for "latlong" (width 2H), diameter for the discs.
    supersample : k x k subsamples per output texel, each weighted by its solid angle, so
        a map shrunk is averaged over each output texel's solid angle; None chooses k from
        the size change (``supersample_factor``). Each subsample is a ``filter`` lookup.
    storage : a cube source's texels on the device, "float32" or "half" (see ``sample``).
    Disc-map texels outside the disc are 0.
    """
    if not isinstance(env, EnvMap):
        raise InputError(f"env: expected an EnvMap, got {type(env).__name__}")
    if to not in PROJECTIONS:
        raise InputError(f"to: expected one of {', '.join(PROJECTIONS)}, got {to!r}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 1 <= size <= 16384:
        raise InputError(f"size: expected an integer in [1, 16384], got {size!r}")
    k = supersample_factor(env, to, size) if supersample is None else supersample
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= 64:
        raise InputError(f"supersample: expected an integer in [1, 64], got {supersample!r}")
    if latlong_axes not in LATLONG_AXES:
        raise InputError(f"latlong_axes: expected one of {', '.join(LATLONG_AXES)}, got {latlong_axes!r}")
    _check_storage(env, storage)
    rt = resolve(runtime)
    w, h, _ = _grid(to, size)
    shape = (env.channels, 6, h, w) if to == "cube" else (env.channels, h, w)
    res = _aligned_empty(shape, np.float32)      # the kernel writes the result in place
    out = _host_buffer(rt, res, write=True)
    if _remappable(env, to, int(k), filter, size):
        _enqueue_remap(rt, env, to, size, storage, latlong_axes, out)
    else:
        _enqueue_resample(rt, env, to, size, int(k), filter, storage, latlong_axes, out)
    return EnvMap._trusted(to, _read_back(rt, out, res), latlong_axes)


def _remappable(env: EnvMap, to: str, k: int, filter: str, size: int) -> bool:
    """Whether ``convert`` takes the cached-geometry path (``_enqueue_remap``): a cube
    source, one seamless subsample per texel, a cube or lat-long grid of at most
    _REMAP_MAX_TEXELS texels (its table takes 12 bytes per texel, and up to _CACHE_ENTRIES
    tables stay cached)."""
    w, h, planes = _grid(to, size)
    return (env.projection == "cube" and to in ("cube", "latlong") and k == 1
            and filter == "seamless" and w * h * planes <= _REMAP_MAX_TEXELS)


_REMAP_MAX_TEXELS = 1 << 23      # a 96 MiB table: 4096 x 2048 lat-longs and 1024^2 cubes fit


def _enqueue_remap(rt, env: EnvMap, to: str, size: int, storage: str, latlong_axes: str,
                   out) -> None:
    """Enqueue the conversion of a cube into ``out`` through the footprint table of the
    destination grid: ``envmap_remap`` when the table is cached, else ``envmap_remap_build``,
    which converts and fills a new table in one pass (so a one-off conversion costs little
    more than the direct kernel); no wait. Same result as ``_enqueue_resample`` with k = 1
    and the seamless filter, bit for bit. The table, 12 bytes per destination texel (the
    top-left tap's padded index, int32, and the two weights, float32), is cached per
    runtime and (face size, grid), like py360convert's remap maps."""
    import pyopencl as cl

    w, h, planes = _grid(to, size)
    count = w * h * planes
    key = _remap_keys.setdefault((env.size, to, size, latlong_axes), np.empty(0))
    table = _cache_get(rt, key, "remap")
    src = _upload(rt, env, storage)
    if table is not None:
        kern = rt.kernel(_KERNEL_FILE, "envmap_remap", _options(env, "seamless", np.float32, storage=storage))
        kern.set_args(src, np.int32(env.size), *table, np.int32(count), out)
        _launch(rt, kern, (count,), _CONVERT_GROUP)
        return
    table = tuple(cl.Buffer(rt.context, cl.mem_flags.READ_WRITE, count * 4) for _ in range(3))
    opts, grid_args = _destination(rt, env, "seamless", to, size, 1, storage, latlong_axes)
    kern = rt.kernel(_KERNEL_FILE, "envmap_remap_build", opts)
    kern.set_args(src, np.int32(env.size), *grid_args, *table, out)
    _launch(rt, kern, (w, h, planes), _CONVERT_GROUP)
    _cache_put(rt, key, "remap", table)


def _remap_table(rt, n: int, to: str, size: int, latlong_axes: str):
    """The cached footprint table (idx, wu, wv buffers) of a cube of face size n on the
    ``to`` grid of ``size``, or None (see ``_enqueue_remap``)."""
    return _cache_get(rt, _remap_keys.get((n, to, size, latlong_axes)), "remap")


_remap_keys: dict = {}


def _grid(to: str, size: int):
    """(w, h, planes) of a destination grid."""
    return {"cube": (size, size, 6), "latlong": (2 * size, size, 1)}.get(to, (size, size, 1))


def _enqueue_resample(rt, env: EnvMap, to: str, size: int, k: int, filter: str, storage: str,
                      latlong_axes: str, out) -> None:
    """Enqueue ``envmap_resample`` of ``env`` into the device buffer ``out`` (planar
    float32 of the destination grid); no wait. Also the benchmark's kernel timing."""
    real = np.float32
    opts, grid_args = _destination(rt, env, filter, to, size, k, storage, latlong_axes)
    kern = rt.kernel(_KERNEL_FILE, "envmap_resample", opts)
    kern.set_args(*_src_args(rt, env, real, storage), *grid_args, out)
    _launch(rt, kern, _grid(to, size), _CONVERT_GROUP)


def _destination(rt, env: EnvMap, filter: str, to: str, size: int, k: int, storage: str,
                 latlong_axes: str):
    """(build options, kernel arguments) of a destination grid, shared by envmap_resample
    and envmap_remap_build: w, h, world_from_map (9 floats; "y_up" lat-longs build with
    CLTEX_DST_IDENTITY instead) and the lat-long trig tables (dummies otherwise)."""
    opts = _options(env, filter, np.float32, to, k, storage)
    if to == "latlong" and latlong_axes == "y_up":
        opts += ("-DCLTEX_DST_IDENTITY",)
    w, h, _ = _grid(to, size)
    world_from_map = ref.LATLONG_AXES[latlong_axes].T
    lon, lat = _trig_tables(rt, w, h, k) if to == "latlong" else (_dummy(rt), _dummy(rt))
    return opts, (np.int32(w), np.int32(h), *[np.float32(v) for v in world_from_map.reshape(-1)],
                  lon, lat)


# work-groups of 128 texels of a row: 10-15% faster than 16 on PoCL (fewer work-groups)
_CONVERT_GROUP = 128


def _dummy(rt):
    return _cached(rt, rt, "dummy", lambda: rt.to_device(np.zeros(4, np.float32)))


def _trig_tables(rt, w: int, h: int, k: int):
    """Device tables of the lat-long destination: sin and cos of the longitude 2 pi (u - 1/2)
    of each of the w k subsample columns, and of the latitude pi (1/2 - v) of the h k rows
    (float64 on the host, then float32), cached per size."""
    def make():
        u = (np.arange(w * k) + 0.5) / (w * k)
        v = (np.arange(h * k) + 0.5) / (h * k)
        lon = 2 * np.pi * (u - 0.5)
        lat = np.pi * (0.5 - v)
        return (rt.to_device(np.concatenate([np.sin(lon), np.cos(lon)]).astype(np.float32)),
                rt.to_device(np.concatenate([np.sin(lat), np.cos(lat)]).astype(np.float32)))
    key = _trig_keys.setdefault((w, h, k), np.empty(0))
    return _cached(rt, key, "trig", make)


_trig_keys: dict = {}


def to_latlong(env: EnvMap, height: int, **kw) -> EnvMap:
    """``convert(env, "latlong", height, ...)``: a (C, H, 2H) panorama."""
    return convert(env, "latlong", height, **kw)


def to_cube(env: EnvMap, size: int, **kw) -> EnvMap:
    """``convert(env, "cube", size, ...)``: a (C, 6, N, N) cube."""
    return convert(env, "cube", size, **kw)


# The CLI's `cltex envmap convert IN OUT --to ... --size N`: one call.
CONVERT_TARGETS = ("cube", "cross", "vcross", "strip", "vstrip", "latlong", "sphere", "angular",
                   "mirrorball")


def convert_file(src, dst, to: str, size: int, *, layout: str | None = None,
                 latlong_axes: str = "y_up", out_latlong_axes: str | None = None,
                 filter: str = "seamless", supersample: int | None = None,
                 storage: str = "float32", runtime: Runtime | str | None = None) -> list[Path]:
    """Read ``src`` (``load``; ``layout`` None guesses), convert to ``to`` (a projection, or a
    cube layout: "cube" writes six files from a "{face}" template if ``dst`` has one, else a
    horizontal cross; "cross" = hcross), write ``dst``. Returns the written paths.
    ``storage``: a cube input's texels on the device (see ``sample``)."""
    if to not in CONVERT_TARGETS:
        raise InputError(f"to: expected one of {', '.join(CONVERT_TARGETS)}, got {to!r}")
    env = load(src, layout, latlong_axes=latlong_axes)
    proj = MIRROR_BALL if to == "mirrorball" else (to if to in PROJECTIONS else "cube")
    out = convert(env, proj, size, filter=filter, supersample=supersample,
                  latlong_axes=out_latlong_axes or latlong_axes, storage=storage, runtime=runtime)
    if proj != "cube":
        return save(out, dst)
    lay = {"cross": "hcross", "cube": "faces" if "{face}" in str(dst) else "hcross"}.get(to, to)
    return save(out, dst, lay)


# Procedural environments (float64 functions of direction, so tests have exact values) ----
SUN_DIRECTION = (0.35, 0.45, 0.82)


def sky_radiance(directions, sun=SUN_DIRECTION, sun_radius_deg: float = 3.0,
                 sun_intensity: float = 50.0) -> np.ndarray:
    """(M, 3) linear RGB of a sky: a zenith-to-horizon blue gradient above, a brown ground
    below (+Y up), and a sun disc with a smooth one-degree edge of ``sun_intensity``."""
    d = ref.check_directions(directions)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    y = d[:, 1:2]
    zenith, horizon = np.array([0.10, 0.25, 0.65]), np.array([0.70, 0.80, 0.95])
    ground = np.array([0.20, 0.15, 0.10])
    up = np.clip(y, 0, 1) ** 0.5
    sky = horizon + (zenith - horizon) * up
    blend = np.clip(y * 20 + 0.5, 0, 1)           # soft horizon line
    rgb = ground * (1 - blend) + sky * blend
    s = np.asarray(sun, np.float64) / np.linalg.norm(sun)
    ang = np.degrees(np.arccos(np.clip(d @ s, -1, 1)))
    disc = np.clip(sun_radius_deg + 0.5 - ang, 0, 1)[:, None]
    return rgb + disc * sun_intensity * np.array([1.0, 0.95, 0.85])


def room_radiance(directions, squares: int = 4) -> np.ndarray:
    """(M, 3) linear RGB of a checkered room seen from its centre: the unit box |p|_inf = 1,
    each wall ``squares`` x ``squares`` checks in a wall-specific tint."""
    d = ref.check_directions(directions)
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
    if name not in funcs:
        raise InputError(f"name: expected one of {', '.join(funcs)}, got {name!r}")
    dirs = texel_directions(projection, size)
    vals = funcs[name](dirs.reshape(-1, 3), **kw)
    return EnvMap(projection, np.moveaxis(vals.reshape(dirs.shape[:-1] + (3,)), -1, 0))


def texel_directions(projection: str, size: int, latlong_axes: str = "y_up") -> np.ndarray:
    """Unit directions through the texel centres: (6, N, N, 3) for a cube, (H, W, 3) else
    (outside a disc map's disc: the rim direction -z)."""
    if projection == "cube":
        c = (np.arange(size) + 0.5) / size
        s, t = np.meshgrid(c, c)
        out = [ref.cube_direction(np.full(s.size, f), s.ravel(), t.ravel()) for f in range(6)]
        return np.stack(out).reshape(6, size, size, 3)
    w = 2 * size if projection == "latlong" else size
    u, v = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(size) + 0.5) / size)
    return ref.image_direction(projection, u.ravel(), v.ravel(), latlong_axes).reshape(size, w, 3)
