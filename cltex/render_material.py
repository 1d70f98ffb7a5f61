"""What a scene material says per pixel: the albedo and the bump height source.

Albedo (``material_albedo``), linear RGB, by the first of these the material sets:

* ``albedo_image``: an sRGB image (PNG, JPEG, ... through ``imageio.read_image``; gray is
  used for all three channels, alpha is ignored) sampled at the pixel's uv, bilinearly
  with repeat wrapping (``bump.sample``: texel (r, c) at u = (c + 1/2) / w,
  v = 1 - (r + 1/2) / h), filtered in sRGB and then decoded (``color.srgb_to_linear``):
  the bake's ``source = "image"`` rule;
* ``albedo_noise``: a + t (b - a) with (a, b) = ``albedo_colors`` and
  t = ``color.noise_to_unit(N(p), pattern)`` of the noise at the world position p
  ((N + 1) / 2 for fBm, N for the other patterns, clipped to [0, 1]), band-limited to
  the pixel footprint when one is given;
* ``albedo``: the constant.

Bump (``bump_source``), by the first of these the material sets, displacing the surface
by ``bump_strength`` world units per unit of height (``bump.perturb_normals``):

* ``bump_image``: a height image (``bump.load_height``: 8/16-bit PNG scaled to [0, 1],
  colour reduced to luma; float TIFF or .npy as stored) sampled at uv, bilinear with
  repeat wrapping, central differences per unit of u and v;
* ``bump_noise``: the noise at the world position with its analytic gradient
  (``bump.NoiseHeight``).

No bump when ``bump_strength`` is 0.

Normal map (``has_normal_map``): ``normal_image``, a tangent-space normal map
(``normalmap.load_normal_image``: RGB = (c + 1) / 2, non-colour, 8/16-bit PNG or .npy in
[0, 1]) sampled at uv as the albedo image is, read on the mesh's MikkTSpace frame with
``normal_green`` ("opengl": +G is +v; "directx") and ``normal_strength`` (c.x, c.y
scaled, as glTF's ``normalTexture.scale``): ``normalmap.perturb``. A material takes a
normal map or a bump, not both (``scene.check_normal_map``).
"""

from __future__ import annotations

import os

import numpy as np

from .color import noise_to_unit, srgb_to_linear
from .errors import InputError
from .noise import Noise, noise_at
from .scene import MaterialSpec, NoiseSpec

IMAGE_FILTER, IMAGE_WRAP = "bilinear", "repeat"   # how both image keys are sampled at uv
BUMP_IMAGE_SCHEME = "central"                     # derivatives of a bump image

__all__ = ["noise_settings", "material_albedo", "image_albedo", "load_albedo_image",
           "load_bump_image", "load_normal_image", "has_bump", "has_normal_map", "bump_source", "file_key", "IMAGE_FILTER",
           "IMAGE_WRAP", "BUMP_IMAGE_SCHEME"]


def noise_settings(spec: NoiseSpec) -> Noise:
    """The ``cltex.Noise`` of a scene file's noise table (``scene.NoiseSpec``): the same
    fields, with ``pattern_frequency`` and ``distortion`` left at the pattern's defaults
    where the spec holds a negative value (its "unset")."""
    extra = {}
    if spec.pattern_frequency >= 0:
        extra["pattern_frequency"] = spec.pattern_frequency
    if spec.distortion >= 0:
        extra["distortion"] = spec.distortion
    return Noise(pattern=spec.pattern, octaves=spec.octaves, frequency=spec.frequency,
                 lacunarity=spec.lacunarity, gain=spec.gain, seed=spec.seed,
                 lattice=spec.lattice, **extra)


def _frozen(arr: np.ndarray) -> np.ndarray:
    """``arr`` made read-only, so that device caches may keep its upload by identity."""
    arr.setflags(write=False)
    return arr


def load_albedo_image(path) -> np.ndarray:
    """An ``albedo_image`` file as (h, w, 3) float32 sRGB values in [0, 1], read-only
    (gray images are repeated over the three channels, alpha is dropped)."""
    from .imageio import read_image

    img = read_image(path)
    img = np.repeat(img[..., None], 3, -1) if img.ndim == 2 else img[..., :3]
    if img.shape[2] < 3:
        img = np.repeat(img[..., :1], 3, -1)
    return _frozen(np.ascontiguousarray(img, np.float32))


def load_bump_image(path) -> np.ndarray:
    """A ``bump_image`` file as an (h, w) float32 height array, read-only
    (``bump.load_height``)."""
    from .bump import load_height

    return _frozen(np.array(load_height(path), np.float32))


def load_normal_image(path) -> np.ndarray:
    """A ``normal_image`` file as an (h, w, 3) float32 array in [0, 1], read-only
    (``normalmap.load_normal_image``)."""
    from .normalmap import load_normal_image as load

    return load(path)


def image_albedo(image, uv) -> np.ndarray:
    """(N, 3) float32 linear albedo of an sRGB ``image`` (h, w, 3) at texture coordinates
    ``uv`` (N, 2): each channel sampled bilinearly with repeat wrapping in sRGB, then
    decoded (IEC 61966-2-1)."""
    from .bump import sample

    uv = np.asarray(uv, np.float64)
    rgb = np.stack([sample(image[..., c], uv[:, 0], uv[:, 1], filter=IMAGE_FILTER,
                           wrap=IMAGE_WRAP) for c in range(3)], -1)
    return srgb_to_linear(rgb).astype(np.float32)


def material_albedo(mat: MaterialSpec, positions: np.ndarray, runtime, footprint=None, *,
                    uv=None, image=None) -> np.ndarray:
    """(N, 3) float32 linear albedo of material ``mat`` (module docstring for the rule): for
    a constant or noise albedo the transposed view of (3, N) planes (what the shading
    kernels read), ``np.ascontiguousarray`` of it for interleaved rows.

    positions : (N, 3) world positions (the noise albedo's domain)
    runtime   : the OpenCL runtime of the noise kernel
    footprint : (N,) the pixels' world-space size: band-limits a noise albedo (no octave
                finer than the pixel: ``noise_at(footprint=)``); None: every octave
    uv        : (N, 2) texture coordinates; needed when ``mat.albedo_image`` is set
    image     : that image already loaded (``load_albedo_image``); None reads the file
    """
    if mat.albedo_image:
        if uv is None:
            raise InputError(f"albedo_image: {mat.albedo_image} needs the pixels' uv")
        return image_albedo(load_albedo_image(mat.albedo_image) if image is None else image, uv)
    # made as (3, N) planes, returned as their (N, 3) view: the shading kernels read
    # planes (no transpose pass), and NumPy's (N, 1) x (3,) broadcast runs 10x slower
    if mat.albedo_noise is None:
        planes = np.empty((3, len(positions)), np.float32)
        planes[...] = np.asarray(mat.albedo, np.float32)[:, None]
        return planes.T
    noise = noise_settings(mat.albedo_noise)
    t = noise_at(np.asarray(positions, np.float32), noise, footprint=footprint, runtime=runtime)
    t = noise_to_unit(np.asarray(t, np.float32), noise.pattern)
    a, b = (np.asarray(c, np.float32) for c in mat.albedo_colors)
    planes = (b - a)[:, None] * t[None, :]            # a + t (b - a), as before, per channel
    planes += a[:, None]
    return planes.T


def has_bump(mat: MaterialSpec) -> bool:
    """True when the material bumps its normals (a bump image or noise, strength > 0)."""
    return bool(mat.bump_image or mat.bump_noise is not None) and mat.bump_strength > 0


def has_normal_map(mat: MaterialSpec) -> bool:
    """True when the material reads its normals from a tangent-space normal map."""
    return bool(mat.normal_image)


def bump_source(mat: MaterialSpec, image=None):
    """(height, scheme) for ``bump.perturb_normals``: the bump image's (h, w) height array
    (``image`` if already loaded, else read) with central differences, or the noise's
    ``NoiseHeight`` with its analytic gradient."""
    from .bump import NoiseHeight

    if mat.bump_image:
        return (load_bump_image(mat.bump_image) if image is None else image), BUMP_IMAGE_SCHEME
    return NoiseHeight(noise_settings(mat.bump_noise)), "analytic"


def file_key(path) -> tuple:
    """A cache key for an image file: its path, modification time and size (a file
    rewritten between two renders of one prepared scene is read again)."""
    try:
        st = os.stat(path)
    except OSError:
        raise InputError(f"{path}: image file not found") from None
    return (os.fspath(path), st.st_mtime_ns, st.st_size)
