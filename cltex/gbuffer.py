"""The per-pixel surface data that shading kernels read, and analytic G-buffers in NumPy.

Conventions (fixed here once, for every producer and consumer of a ``GBuffer``):

* Images are (H, W[, C]) arrays, row 0 on top, column 0 on the left; pixel (i, j) is
  sampled at its centre, ((j + 1/2) / W, (i + 1/2) / H) across the image.
* World space is right-handed. ``view_dir`` is the unit vector from the surface point
  towards the eye (pbrt's ``wo``); ``depth`` is the distance along the camera's forward
  axis (eye-space z, not the ray length).
* ``normal`` is the unit geometric normal, oriented outwards (for a closed surface) or
  along p_u x p_v (for the plane); ``p_u``, ``p_v`` are dp/du, dp/dv, not normalised.
* A miss (``mask`` 0) holds 0 in every channel, depth included, so buffers stay finite.

Texture space: uv in [0, 1]^2 with v upwards (OpenGL): a height or colour image with
its top row first covers v = 1 at row 0 and v = 0 at its last row.

Cameras and their rays live in ``cltex.camera`` (``Camera`` and ``camera_rays`` are
re-exported here, where they used to be defined).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import checks
from .camera import Camera, camera_rays
from .checks import MAX_SIDE
from .errors import InputError

__all__ = ["GBuffer", "Camera", "camera_rays", "MAX_SIDE", "sphere_frame", "unit_sphere_hits",
           "sphere_gbuffer", "plane_gbuffer"]


_CHANNELS = {"position": 3, "normal": 3, "p_u": 3, "p_v": 3, "uv": 2, "depth": 0,
             "view_dir": 3, "mask": 0}   # name -> trailing channels (0: an (H, W) plane)


@dataclass(frozen=True)
class GBuffer:
    """Surface attributes per pixel, planar float32 arrays (see the module docstring).

    position : (H, W, 3) float32   world-space hit point p
    normal   : (H, W, 3) float32   unit geometric normal
    p_u, p_v : (H, W, 3) float32   tangents dp/du, dp/dv
    uv       : (H, W, 2) float32   texture coordinates
    depth    : (H, W)    float32   eye-space depth (0 on a miss)
    mask     : (H, W)    float32   1 where a surface was hit, 0 on a miss
    view_dir : (H, W, 3) float32   unit vector towards the eye
    """

    position: np.ndarray
    normal: np.ndarray
    p_u: np.ndarray
    p_v: np.ndarray
    uv: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    view_dir: np.ndarray

    def __post_init__(self):
        self._check(finite=True)

    def _check(self, finite: bool) -> None:
        shape = np.shape(self.mask)
        if len(shape) != 2:
            raise InputError(f"mask: expected shape (H, W), got {shape}")
        for name, c in _CHANNELS.items():
            arr = np.ascontiguousarray(getattr(self, name), dtype=np.float32)
            expect = shape + ((c,) if c else ())
            if arr.shape != expect:
                raise InputError(f"{name}: expected shape {expect}, got {arr.shape}")
            if finite and not np.all(np.isfinite(arr)):
                raise InputError(f"{name}: expected finite values, found NaN or infinity")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def from_kernel(cls, **channels) -> "GBuffer":
        """A GBuffer of channels written by cltex's attribute kernel (kernels/gbuffer.cl,
        ``raster_attributes.to_gbuffer``), or of such a GBuffer's channels with others the
        renderer computed from them: shapes, dtype and layout are checked as by the
        constructor, but not the scan for NaN and infinity (a pass over every channel of
        every call; the renderer makes several G-buffers per object and band). The kernel
        only interpolates over triangles the scan kept (finite, non-degenerate screen
        coefficients) and writes 0 on a miss; inputs from elsewhere go through the
        constructor."""
        self = object.__new__(cls)
        for name in _CHANNELS:
            object.__setattr__(self, name, channels[name])
        self._check(finite=False)
        return self

    @property
    def shape(self) -> tuple[int, int]:
        return self.mask.shape

    def planar(self, name: str) -> np.ndarray:
        """Channel ``name`` as a contiguous (C, H, W) float32 array (structure of arrays)."""
        arr = getattr(self, name)
        if arr.ndim == 2:
            return arr[None]
        return np.ascontiguousarray(np.moveaxis(arr, -1, 0))


def _pack(hit, p, n, pu, pv, uv, eye, fwd) -> GBuffer:
    m = hit[..., None]
    view = eye - p
    view /= np.maximum(np.linalg.norm(view, axis=-1, keepdims=True), 1e-300)
    depth = (p - eye) @ fwd
    z = lambda a: np.where(m if a.ndim == 3 else hit, a, 0.0).astype(np.float32)
    return GBuffer(position=z(p), normal=z(n), p_u=z(pu), p_v=z(pv), uv=z(uv), depth=z(depth),
                   mask=hit.astype(np.float32), view_dir=z(view))


def sphere_frame(u, v):
    """The unit sphere p = (cos 2 pi u sin pi v, sin 2 pi u sin pi v, -cos pi v) and its
    exact tangents: returns p, p_u, p_v as (..., 3) float64."""
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    cu, su = np.cos(2 * np.pi * u), np.sin(2 * np.pi * u)
    cv, sv = np.cos(np.pi * v), np.sin(np.pi * v)
    p = np.stack([cu * sv, su * sv, -cv], -1)
    pu = 2 * np.pi * np.stack([-su * sv, cu * sv, np.zeros_like(sv)], -1)
    pv = np.pi * np.stack([cu * cv, su * cv, sv], -1)
    return p, pu, pv


def unit_sphere_hits(d, eye):
    """First hits of rays eye + t d (d unit, (..., 3)) with the unit sphere at the origin:
    (hit (...,) bool, p (..., 3) unit points; meaningless where not hit)."""
    b = d @ eye
    disc = b * b - (eye @ eye - 1.0)
    hit = disc >= 0
    t = -b - np.sqrt(np.where(hit, disc, 0.0))
    hit &= t > 0
    p = eye + t[..., None] * d
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    return hit, p


def sphere_gbuffer(width: int = 512, height: int | None = None, camera: Camera = Camera()) -> GBuffer:
    """G-buffer of the unit sphere at the origin seen by ``camera`` (ray-sphere hit).

    Parametrisation (docs/conventions.md section 3): p(u, v) = (cos 2 pi u sin pi v,
    sin 2 pi u sin pi v, -cos pi v), u = atan2(y, x) / 2 pi in [0, 1), v = acos(-z) / pi;
    the normal is p itself (outwards) and the tangents are exact. p_u vanishes at the poles.
    """
    w, h = checks.image_size(width, height)
    d, eye = camera_rays(camera, w, h)
    _, fwd, _, _ = camera.basis()
    hit, p = unit_sphere_hits(d, eye)
    u = np.mod(np.arctan2(p[..., 1], p[..., 0]) / (2 * np.pi), 1.0)
    v = np.arccos(np.clip(-p[..., 2], -1, 1)) / np.pi
    _, pu, pv = sphere_frame(u, v)
    return _pack(hit, p, p, pu, pv, np.stack([u, v], -1), eye, fwd)


def plane_gbuffer(width: int = 512, height: int | None = None,
                  camera: Camera = Camera(eye=(0.5, -0.6, 1.2), target=(0.5, 0.5, 0.0))) -> GBuffer:
    """G-buffer of the plane p(u, v) = (u, v, 0), 0 <= u, v <= 1 (ray-plane hit);
    p_u = (1, 0, 0), p_v = (0, 1, 0), normal (0, 0, 1). Only the front (z > 0) side is hit."""
    w, h = checks.image_size(width, height)
    d, eye = camera_rays(camera, w, h)
    _, fwd, _, _ = camera.basis()
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -eye[2] / d[..., 2]
    hit = np.isfinite(t) & (t > 0) & (eye[2] > 0)
    t = np.where(hit, t, 0.0)
    p = eye + t[..., None] * d
    hit &= (p[..., 0] >= 0) & (p[..., 0] <= 1) & (p[..., 1] >= 0) & (p[..., 1] <= 1)
    p[..., 2] = 0.0
    ones = np.ones(hit.shape)
    zeros = np.zeros(hit.shape)
    n = np.stack([zeros, zeros, ones], -1)
    pu = np.stack([ones, zeros, zeros], -1)
    pv = np.stack([zeros, ones, zeros], -1)
    return _pack(hit, p, n, pu, pv, p[..., :2].copy(), eye, fwd)
