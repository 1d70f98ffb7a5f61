"""Environment maps on the OpenCL device: cube maps (OpenGL conventions exactly), lat-long
panoramas, GL sphere maps and Debevec angular maps; lookups by direction, conversions,
mipmaps, and reading and writing them as files.

This module is the public face of the technique: everything below is importable from
``cltex.envmap``. The code lives by concern in

* cltex/envmap_maps.py: the ``EnvMap`` type, maps from faces, layouts and images, texel
  directions, the procedural sky and room;
* cltex/envmap_device.py: ``sample``, the device copies of maps and ``release``;
* cltex/envmap_convert.py: ``convert`` (``to_latlong``, ``to_cube``);
* cltex/envmap_directions.py: directions checked and made planar for the kernels;
* cltex/envmap_pack.py: cubes padded and packed on the device, 8-bit sRGB encoding;
* cltex/envmap_mip.py: ``mip_pyramid``, ``glossy_pyramid``, ``lod``, ``sample_lod``;
* cltex/envmap_tables.py: the size-only tables (seamless ring, ``pad_cube``, grids);
* here: files (``load``, ``save``, ``convert_file``).

Conventions (formulas in cltex/envmap_reference.py, the float64 reference; sources in
docs/conventions.md sections 2 and 4)
--------------------------------------------------------------------------------------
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

Files (through cltex/imageio.py): LDR images (.png, .jpg) are decoded from sRGB to linear
on load and encoded to sRGB on save (``cltex.color``, values clipped to [0, 1]); .npy,
.tif, and the HDR formats .exr (OpenEXR) and .hdr (Radiance RGBE, through OpenCV; both
need the ``hdr`` extra) are linear as stored.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import checks, imageio
from . import envmap_maps as _maps
from . import envmap_reference as ref
from .color import linear_to_srgb, srgb_to_linear
from .envmap_convert import MAX_SUPERSAMPLE, convert, supersample_factor, to_cube, to_latlong
from .envmap_device import release, sample
from .envmap_directions import planar_directions, validated_directions
from .envmap_pack import FACES_ON_DEVICE_MIN, encode_srgb8, faces_on_device
from .envmap_maps import (CUBE_LAYOUTS, FACE_NAMES, FILTERS, IMAGE_LAYOUTS, LATLONG_AXES, LAYOUTS,
                          MIRROR_BALL, PROJECTIONS, STORAGES, SKY_GROUND, SKY_HORIZON, SKY_ZENITH,
                          SUN_DIRECTION, SUN_INTENSITY, EnvMap,
                          from_image, from_layout, from_levels, layout_image, procedural,
                          room_radiance, sky_radiance, texel_directions, to_layout)
from .envmap_mip import glossy_pyramid, lod, mip_pyramid, sample_lod
from .envmap_tables import pad_cube
from .errors import DeviceError, InputError
from .runtime import Runtime, resolve

check_directions = validated_directions      # its name before the split (kept for users)


def from_faces(faces) -> EnvMap:
    """A cube from six face images, +X, -X, +Y, -Y, +Z, -Z, each (N, N) or (N, N, C)
    (a list, or one (6, N, N[, C]) array), top row first, as OpenGL takes them
    (``envmap_maps.from_faces``). One (6, N, N, C) float32 array of 1 MB or more, while
    the process has a runtime already, is made planar on the device in one pass that
    checks it too (``envmap_pack.faces_on_device``): the same EnvMap. Nothing more is
    built until a call needs it: a conversion through a cached footprint table reads this
    data as it is; the padded cube waits for the first lookup or direct conversion."""
    if (isinstance(faces, np.ndarray) and faces.nbytes >= FACES_ON_DEVICE_MIN
            and faces.dtype == np.float32 and faces.ndim == 4):
        rt = _runtime_made()
        env = faces_on_device(rt, faces) if rt is not None else None
        if env is not None:
            return env
    return _maps.from_faces(faces)


def _runtime_made() -> Runtime | None:
    """The default runtime if this process has made it (none is made here)."""
    from . import runtime as _runtime

    return _runtime._default

LDR_SUFFIXES = (".png", ".jpg", ".jpeg")
# The CLI's `cltex envmap convert IN OUT --to ... --size N`: one call.
CONVERT_TARGETS = ("cube", "cross", "vcross", "strip", "vstrip", "latlong", "sphere", "angular",
                   "mirrorball")

__all__ = [
    "CONVERT_TARGETS", "CUBE_LAYOUTS", "FACE_NAMES", "FILTERS", "LATLONG_AXES", "LAYOUTS",
    "LDR_SUFFIXES", "MAX_SUPERSAMPLE", "MIRROR_BALL", "PROJECTIONS", "STORAGES", "SKY_GROUND",
    "SKY_HORIZON", "SKY_ZENITH", "SUN_DIRECTION", "SUN_INTENSITY",
    "EnvMap", "check_directions", "convert", "convert_file", "from_faces", "from_image",
    "from_layout", "glossy_pyramid", "linear_to_srgb", "load", "lod", "mip_pyramid", "pad_cube",
    "planar_directions", "procedural", "release", "room_radiance", "sample", "sample_lod", "save",
    "sky_radiance", "srgb_to_linear", "supersample_factor", "texel_directions", "to_cube",
    "to_latlong", "to_layout", "validated_directions",
]

_GUESSES = {(4, 3): "hcross", (3, 4): "vcross", (6, 1): "strip", (1, 6): "vstrip", (2, 1): "latlong"}


@lru_cache(maxsize=2)
def _decode_table(top: int) -> np.ndarray:
    """float32 linear radiance of each level 0..top of an sRGB file: the value the float
    path gives, ``srgb_to_linear(level / top)`` cast to float32, so a lookup is the same to
    the bit (read-only, shared)."""
    table = srgb_to_linear(np.arange(top + 1, dtype=np.float32) / np.float32(top)).astype(np.float32)
    table.setflags(write=False)
    return table


def _levels(path: Path, srgb):
    """(levels, decode table) of an sRGB-decoded 8- or 16-bit file (``imageio.read_levels``),
    or None: a file read as floats (``_read``)."""
    if not (srgb if srgb is not None else path.suffix.lower() in LDR_SUFFIXES):
        return None
    lv = imageio.read_levels(path)
    return None if lv is None else (lv[0], _decode_table(lv[1]))


def _read(path, srgb) -> np.ndarray:
    path = Path(path)
    lv = _levels(path, srgb)
    if lv is not None:                     # a lookup per texel, not a float64 pow
        levels, table = lv
        return np.take(table, levels, mode="clip")
    img = imageio.read_image(path)
    if srgb if srgb is not None else path.suffix.lower() in LDR_SUFFIXES:
        img = srgb_to_linear(img).astype(np.float32)
    return img


def load(path, layout: str | None = None, *, srgb: bool | None = None,
         latlong_axes: str = "y_up") -> EnvMap:
    """Read an environment map.

    path : a file, six files (+X, -X, +Y, -Y, +Z, -Z), or a template containing "{face}"
        (filled with posx, negx, posy, negy, posz, negz). Any format ``imageio.read_image``
        reads: .png, .jpg, .npy, .tif, .exr, .hdr.
    layout : one of LAYOUTS, or None to guess from the aspect (4:3 hcross, 3:4 vcross,
        6:1 strip, 1:6 vstrip, 2:1 latlong; a square image needs "sphere", "angular" or
        "mirrorball": a mirror-ball photograph cropped to the ball, read as a sphere map,
        see MIRROR_BALL).
    srgb : decode sRGB to linear (``cltex.color.srgb_to_linear``, which clips to [0, 1]);
        None: for .png/.jpg only.
    """
    if isinstance(path, (list, tuple)) or "{face}" in str(path):
        paths = list(path) if isinstance(path, (list, tuple)) else \
            [str(path).replace("{face}", f) for f in FACE_NAMES]
        if len(paths) != 6:
            raise checks.fail("path", "six face files", str(len(paths)))
        return from_faces([_read(p, srgb) for p in paths])
    file = Path(path)
    lv = _levels(file, srgb)              # 8/16-bit sRGB: decoded by a table, straight to planar
    img = lv[0] if lv is not None else _read(file, srgb)
    h, w = img.shape[:2]
    if layout is None:
        g = math.gcd(w, h)
        layout = _GUESSES.get((w // g, h // g))
        if layout is None:
            raise InputError(f"{path}: cannot tell the layout of a {w}x{h} image; pass layout= "
                             f"one of {', '.join(LAYOUTS)}")
    checks.choice("layout", layout, LAYOUTS)
    if lv is not None and layout != "faces":
        return from_levels(img, lv[1], MIRROR_BALL if layout == "mirrorball" else layout,
                           latlong_axes, name=str(path))
    if layout in IMAGE_LAYOUTS:
        return from_layout(img, layout, name=str(path))
    if layout == "faces":
        raise checks.fail("path", "six face files or a '{face}' template for layout 'faces'",
                          repr(str(path)))
    return from_image(img, MIRROR_BALL if layout == "mirrorball" else layout, latlong_axes,
                      name=str(path))


def save(env: EnvMap, path, layout: str | None = None, *, srgb: bool | None = None,
         bits: int = 8, runtime: Runtime | str | None = None) -> list[Path]:
    """Write ``env``; a cube as ``layout`` (default "hcross"; "faces" needs a "{face}"
    template). PNG output is sRGB-encoded (srgb=None), .npy/.tif/.exr/.hdr linear.
    8-bit sRGB PNGs are encoded on the device (``runtime``; ``envmap_pack.encode_srgb8``,
    the same bytes as the host's ``linear_to_srgb`` and ``to_unorm``), on the host where
    there is no device. Returns the paths."""
    path = str(path)
    suffix = Path(path).suffix.lower()
    encode = srgb if srgb is not None else suffix in LDR_SUFFIXES
    if env.projection == "cube":
        layout = layout or "hcross"
        if layout == "faces" and "{face}" not in path:
            raise checks.fail("path", "a template with {face} for layout 'faces'", repr(path))
        if layout != "faces":
            checks.choice("layout", layout, IMAGE_LAYOUTS)
    elif layout not in (None, env.projection):
        raise InputError(f"layout: a {env.projection} map is written as itself; convert() first")
    codes = _srgb8_codes(env, runtime) if encode and suffix == ".png" and bits == 8 else None

    def write(p, img, levels=False):
        img = linear_to_srgb(img) if encode and not levels else img
        return imageio.write_image(p, img, bits=bits, levels=levels)

    if env.projection == "cube":
        faces = env.faces() if codes is None else codes
        if layout == "faces":
            return [write(path.replace("{face}", n), f, codes is not None)
                    for n, f in zip(FACE_NAMES, faces)]
        img = to_layout(env, layout) if codes is None else layout_image(codes, layout)
        return [write(path, img, codes is not None)]
    return [write(path, env.image() if codes is None else codes, codes is not None)]


def _srgb8_codes(env: EnvMap, runtime):
    """The 8-bit sRGB codes of ``env``'s texels, (6, N, N, C) for a cube, else (H, W, C),
    encoded on the device; None where no device can be had (then the host encodes)."""
    try:
        rt = resolve(runtime)
    except DeviceError:
        return None
    return encode_srgb8(rt, env.data)


def convert_file(src, dst, to: str, size: int, *, layout: str | None = None,
                 latlong_axes: str = "y_up", out_latlong_axes: str | None = None,
                 filter: str = "seamless", supersample: int | None = None,
                 storage: str = "float32", runtime: Runtime | str | None = None) -> list[Path]:
    """Read ``src`` (``load``; ``layout`` None guesses), convert to ``to`` (a projection, or a
    cube layout: "cube" writes six files from a "{face}" template if ``dst`` has one, else a
    horizontal cross; "cross" = hcross), write ``dst``. Returns the written paths.
    ``storage``: a cube input's texels on the device (see ``sample``)."""
    checks.choice("to", to, CONVERT_TARGETS)
    proj = MIRROR_BALL if to == "mirrorball" else (to if to in PROJECTIONS else "cube")
    ahead = _device_ahead(src, layout, proj, size, dst, runtime, filter=filter,
                          supersample=supersample, storage=storage,
                          latlong_axes=out_latlong_axes or latlong_axes)
    try:
        env = load(src, layout, latlong_axes=latlong_axes)
    finally:
        if ahead is not None:
            ahead.join()
    out = convert(env, proj, size, filter=filter, supersample=supersample,
                  latlong_axes=out_latlong_axes or latlong_axes, storage=storage, runtime=runtime)
    if proj != "cube":
        return save(out, dst, runtime=runtime)
    lay = {"cross": "hcross", "cube": "faces" if "{face}" in str(dst) else "hcross"}.get(to, to)
    return save(out, dst, lay, runtime=runtime)


def _header(src, layout) -> tuple[str, int, int] | None:
    """(projection, channels, size) that ``load(src, layout)`` will give, from an image
    file's header alone (Pillow reads no pixels for it); None where that cannot be told
    cheaply (six files, NPY, EXR, HDR) or the file will not load."""
    from PIL import Image

    if isinstance(src, (list, tuple)) or "{face}" in str(src):
        return None
    path = Path(src)
    if path.suffix.lower() not in (".png", ".jpg", ".jpeg", ".tif", ".tiff"):
        return None
    try:
        with Image.open(path) as img:
            (w, h), mode = img.size, img.mode
    except Exception:       # whatever it is, load reports it
        return None
    channels = {"L": 1, "I": 1, "F": 1, "LA": 2, "RGB": 3, "RGBA": 4}.get(
        mode, 1 if mode.startswith("I;16") else 4 if "A" in mode else 3)
    g = math.gcd(w, h) or 1
    layout = layout or _GUESSES.get((w // g, h // g))
    if layout in IMAGE_LAYOUTS:
        cols, rows = {"hcross": (4, 3), "vcross": (3, 4), "strip": (6, 1), "vstrip": (1, 6)}[layout]
        return ("cube", channels, w // cols) if w * rows == h * cols and w % cols == 0 else None
    if layout in ("latlong", "sphere", "angular", "mirrorball"):
        return (MIRROR_BALL if layout == "mirrorball" else layout), channels, h
    return None


def _device_ahead(src, layout, to: str, size, dst, runtime, **convert_kw):
    """A started thread that makes the device ready for ``convert_file`` while it reads and
    decodes the file: the runtime (importing pyopencl and creating the context: 0.1-0.2 s
    of a one-off conversion's 0.5 s), the programs and the size-only tables that the
    conversion of ``src``, as its header says, will use (``prepare_convert``). Its errors
    are dropped: ``convert`` meets them again on the main thread and reports them there.
    None (no thread) when the header does not tell what ``load`` will give."""
    import threading

    hint = _header(src, layout)
    if hint is None or not isinstance(size, int):
        return None
    encode = str(dst).lower().endswith(".png")
    from .envmap_convert import prepare_convert

    def work():
        try:
            prepare_convert(resolve(runtime), *hint, to, size, encode=encode, **convert_kw)
        except Exception:
            pass

    thread = threading.Thread(target=work, name="cltex-device-ahead", daemon=True)
    thread.start()
    return thread
