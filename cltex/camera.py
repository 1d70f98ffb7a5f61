"""Cameras and the rays through their pixel centres: one home for both.

Camera frame (right-handed): ``forward`` from the eye towards the target, ``right`` =
forward x up, ``up`` = right x forward, all unit vectors (``basis``).

Pixel convention (``cltex.gbuffer``): pixel (i, j) of a (H, W) image is sampled at its
centre, i.e. at the image-plane coordinates

    x = ((j + 1/2) / W * 2 - 1) s W / H,     y = (1 - (i + 1/2) / H * 2) s,

with s = ``half_height()``: tan(fov / 2) for the pinhole ``Camera`` (the image plane at
distance 1 along forward), height / 2 world units for ``OrthoCamera``. A pinhole ray leaves
the eye along d = forward + x right + y up (normalised unless asked not to); an
orthographic ray leaves eye + x right + y up along forward. ``cltex.raster`` projects
with the inverse of this map, so its pixels and these rays agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import checks
from .errors import InputError

__all__ = ["Camera", "OrthoCamera", "check_camera", "ray_directions", "pixel_rays",
           "camera_rays"]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: eye at ``eye`` looking at ``target``, ``up`` roughly upwards,
    vertical field of view ``fov`` in degrees."""

    eye: tuple = (0.0, -3.2, 1.2)
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 0.0, 1.0)
    fov: float = 40.0

    def basis(self):
        """(eye, forward, right, up) as float64 unit vectors (right-handed camera frame)."""
        eye = np.asarray(self.eye, np.float64)
        fwd = np.asarray(self.target, np.float64) - eye
        if not np.all(np.isfinite(fwd)) or np.linalg.norm(fwd) == 0:
            raise InputError("camera: eye and target must be finite and distinct")
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, np.asarray(self.up, np.float64))
        if np.linalg.norm(right) < 1e-9:
            raise InputError("camera: up must not be parallel to the viewing direction")
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        if not 0 < float(self.fov) < 180:
            raise InputError(f"camera.fov: expected degrees in (0, 180), got {self.fov!r}")
        return eye, fwd, right, up

    def half_height(self) -> float:
        """tan(fov / 2): half the image plane's height at distance 1 along forward."""
        return math.tan(math.radians(self.fov) / 2)


@dataclass(frozen=True)
class OrthoCamera:
    """An orthographic camera: looks from ``eye`` towards ``target``, ``up`` roughly up;
    ``height`` is the world-space height of the view (the width follows the aspect)."""

    eye: tuple = (0.0, -3.2, 1.2)
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 0.0, 1.0)
    height: float = 2.5

    def basis(self):
        """(eye, forward, right, up) as float64 unit vectors, as ``Camera.basis``."""
        checks.number("camera.height", self.height, 0, lo_open=True)
        return Camera(self.eye, self.target, self.up, 40.0).basis()

    def half_height(self) -> float:
        """height / 2: half the view's height in world units."""
        return 0.5 * float(self.height)


def check_camera(camera, name: str = "camera"):
    """``camera`` if it is a valid ``Camera`` or ``OrthoCamera`` (its ``basis`` is checked)."""
    if not isinstance(camera, (Camera, OrthoCamera)):
        raise checks.fail(name, "Camera or OrthoCamera", type(camera).__name__)
    camera.basis()
    return camera


def _plane_coords(camera, w, h, rows, cols):
    """Image-plane coordinates (x of ``cols``, y of ``rows``) of pixel centres, float64."""
    s = camera.half_height()
    x = ((cols + 0.5) / w * 2 - 1) * s * w / h
    y = (1 - (rows + 0.5) / h * 2) * s
    return x, y


def ray_directions(camera, width: int, height: int | None = None, *, pixels=None,
                   frame=None, normalize: bool = True, dtype=np.float64) -> np.ndarray:
    """Directions of the rays through pixel centres (module docstring).

    camera   : ``Camera`` (d = forward + x right + y up) or ``OrthoCamera`` (forward)
    width, height : the image size in pixels (height defaults to width)
    pixels   : None for every pixel, giving (H, W, 3); or (N,) flat indices i W + j,
               giving (N, 3)
    frame    : a (3, 3) matrix applied to the camera's basis vectors first (directions
               in another frame, e.g. ``render.ENV_FROM_WORLD``); None: world space
    normalize : unit directions (float64 callers); False leaves |d| >= 1 (a lookup by
               direction does not need it)
    dtype    : float64, or float32: x and y are rounded to float32 and the sum is formed
               in float32 (the renderer's skybox rays)
    """
    w, h = checks.image_size(width, height)
    real = checks.real_dtype(dtype)
    _, fwd, right, up = camera.basis()
    if frame is not None:
        m = np.asarray(frame, np.float64)
        fwd, right, up = m @ fwd, m @ right, m @ up
    if pixels is not None:
        pixels = checks.array("pixels", pixels, ndim=1, kinds="iu")
    shape = (h, w) if pixels is None else (len(pixels),)
    if isinstance(camera, OrthoCamera):
        return np.broadcast_to(fwd.astype(real), shape + (3,)).copy()
    if pixels is None:
        x, y = _plane_coords(camera, w, h, np.arange(h)[:, None], np.arange(w)[None, :])
    else:
        x, y = _plane_coords(camera, w, h, *np.divmod(pixels, w))
    x, y = np.broadcast_to(x.astype(real), shape), np.broadcast_to(y.astype(real), shape)
    d = np.empty(shape + (3,), real)
    for k in range(3):
        d[..., k] = real(fwd[k]) + x * real(right[k]) + y * real(up[k])
    if normalize:
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d


def pixel_rays(camera, width: int, height: int | None = None):
    """Ray origins and unit directions, each (H, W, 3) float64, through the pixel centres:
    origins at the eye for ``Camera``, on the image plane through the eye for
    ``OrthoCamera`` (eye + x right + y up)."""
    w, h = checks.image_size(width, height)
    d = ray_directions(camera, w, h)
    eye, _, right, up = camera.basis()
    if isinstance(camera, OrthoCamera):
        x, y = _plane_coords(camera, w, h, np.arange(h), np.arange(w))
        o = eye + x[None, :, None] * right + y[:, None, None] * up
        return o, d
    return np.broadcast_to(eye, d.shape).copy(), d


def camera_rays(camera: Camera, width: int, height: int):
    """Unit ray directions (H, W, 3) float64 through pixel centres, and the eye (3,)
    (``ray_directions``; the return order of ``pixel_rays`` swapped, as it always was)."""
    return ray_directions(camera, width, height), camera.basis()[0]
