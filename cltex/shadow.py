"""Shadow maps (Williams 1978): the scene's depth seen from a light, looked up per pixel.

Like the two-pass environment map, which renders colour from an object's centre and
reads it along each pixel's reflected ray, a shadow map renders depth from the light once
(the NumPy rasteriser, ``cltex.raster.visibility``, then each texel's depth from its
triangle's plane, ``depth_texels``) and each shaded point compares its own depth from the
light with it (``shadow_lookup`` in kernels/shadow.cl): nearer than the map, lit; farther, something is in between.

* A directional light gets one orthographic map along its direction; a point light a
  cube of six 90-degree perspective faces at its position (+X, -X, +Y, -Y, +Z, -Z, world
  axes), stacked one row apart in one canvas as the mirror's capture is.
* Filters (``ShadowSpec.filter``): "hard" (the nearest texel), "pcf" (percentage-closer
  filtering: ``kernel`` x ``kernel`` bilinear compares one texel apart, Reeves et al.
  1987), "pcss" (Fernando 2005: a blocker search gives the blockers' mean depth z_b, the
  penumbra's half width is (z_r - z_b) tan(a / 2) for a sun of angular diameter a, or
  R (z_r - z_b) / z_b for a point light of radius R, and PCF filters over it).
* Bias, in texels of the map at the point (t its world size), with c = n . L:
  depth bias t (bias + slope_bias min(tan(acos c), 10)), and the point moved by
  t normal_offset sin(acos c) along its normal first (normal offset): what keeps a lit
  surface from shadowing itself (acne) without detaching shadows from their casters
  (peter-panning). ``cltex.shadow_fit`` decides where the map looks and how large it is.

``build`` makes a map for a ``shadow_fit.Plan``; ``lookup`` returns the visibility of
points. The render (cltex/render.py) multiplies each light's term by it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import checks, device, raster
from .camera import Camera, OrthoCamera
from .runtime import resolve
from .scene import SHADOW_FILTERS, ShadowSpec

__all__ = ["SHADOW_FILTERS", "ShadowSpec", "ShadowMap", "build", "depth_map", "lookup",
           "kernel_options", "KERNEL_FILE", "FAR", "PARAMS", "cube_cameras", "depth_texels"]

KERNEL_FILE = "shadow.cl"
FAR = 3.0e38            # a texel nothing covers (kernels/shadow.cl CLTEX_SHADOW_FAR)
PARAMS = 66             # floats of a map's constant parameters (``_params``)
PCSS_MAX_RADIUS = 16.0  # texels: the largest blocker search and penumbra filter
BYTES_PER_TEXEL = 24    # peak memory of a map's build per texel (measured ~20 on the host)


@dataclass(frozen=True, eq=False)
class ShadowMap:
    """A light's depth map on the device.

    cube   : False: one orthographic map (directional light); True: six faces
    width, height : texels of a face (a cube's faces are square)
    depth  : device buffer, (height, width) float32, or the six faces one row apart
    params : (PARAMS,) float32, what ``lookup`` passes to the kernel
    spec   : the ShadowSpec (filter, kernel, bias, ...)
    casters : (K,) int the objects drawn into it;  seconds : time to build it
    """

    cube: bool
    width: int
    height: int
    depth: object
    params: np.ndarray
    spec: ShadowSpec
    casters: tuple
    seconds: float


def kernel_options(spec: ShadowSpec, cube: bool) -> tuple:
    """Build options of ``shadow_lookup`` for ``spec`` (kernels/shadow.cl's header)."""
    filt = {"hard": 0, "pcf": 1, "pcss": 2}[spec.filter]
    return (f"-DCLTEX_SHADOW_CUBE={int(bool(cube))}", f"-DCLTEX_SHADOW_FILTER={filt}",
            f"-DCLTEX_SHADOW_TAPS={int(spec.kernel)}")


def cube_cameras(position) -> list:
    """The six 90-degree cameras of a point light's depth cube at ``position``: forward
    +X, -X, +Y, -Y, +Z, -Z (world), the order the lookup selects a face by the major axis."""
    p = np.asarray(position, np.float64)
    axes = np.eye(3)
    cams = []
    for k in range(6):
        fwd = axes[k // 2] * (1 - 2 * (k % 2))
        up = axes[2] if k < 4 else axes[1]
        cams.append(Camera(eye=tuple(p), target=tuple(p + fwd), up=tuple(up), fov=90.0))
    return cams


def _depth_planes(mesh, frame, cameras, perspective: bool) -> np.ndarray:
    """(3, T) float32 (A, B, C) per raster triangle: depth (orthographic) or 1 / depth
    (perspective) = A dx + B dy + C, (dx, dy) relative to the origin pixel's centre."""
    q = frame.tri_q.astype(np.float64).reshape(3, 3, -1)      # corner j: (a_j, b_j, c_j)
    if perspective:                                            # sum_j q_j = 1 / depth
        return q.sum(axis=0).astype(np.float32)
    views = np.repeat(np.arange(len(frame.base)),
                      np.diff(np.append(frame.base, frame.tri_q.shape[1])))
    eyes = np.array([c.basis()[0] for c in cameras])[views]
    fwds = np.array([c.basis()[1] for c in cameras])[views]
    corners = mesh.vertices[mesh.faces[frame.face]]            # (T, 3 corners, 3)
    z = np.einsum("tjc,tc->tj", corners - eyes[:, None, :], fwds)   # camera depth per corner
    return np.einsum("jkt,tj->kt", q, z).astype(np.float32)


def _params(cameras, width: int, height: int, spec: ShadowSpec, light_size: float,
            zmin: float) -> np.ndarray:
    """The lookup's constants (kernels/shadow.cl ``shadow_lookup``: P)."""
    p = np.zeros(PARAMS, np.float64)
    p[0:3] = cameras[0].basis()[0]
    for f, cam in enumerate(cameras):
        _, fwd, right, up = cam.basis()
        p[4 + 9 * f: 13 + 9 * f] = np.concatenate([right, up, fwd])
    if isinstance(cameras[0], OrthoCamera):
        s = cameras[0].half_height()
        p[58], p[59] = s * width / height, s
    p[60], p[61], p[62] = spec.bias, spec.slope_bias, spec.normal_offset
    p[63], p[64], p[65] = light_size, zmin, PCSS_MAX_RADIUS
    return p.astype(np.float32)


def depth_map(mesh, cameras, width: int, height: int, *, faces=None, cull=False) -> np.ndarray:
    """The host half of ``build`` (NumPy only, no runtime): the (texels,) float32 depth of
    ``mesh`` seen by ``cameras`` (checked by the caller), as ``build`` uploads it."""
    cube = len(cameras) == 6
    frame = raster.visibility(mesh, cameras, width, height, faces=faces, cull_backfaces=cull)
    return depth_texels(frame, _depth_planes(mesh, frame, cameras, cube), cube)


def build(mesh, cameras, width: int, height: int, spec: ShadowSpec, *, faces=None,
          cull=False, light_size: float = 0.0, zmin: float = 1e-3, casters=(),
          runtime=None, depth=None) -> ShadowMap:
    """The depth map of ``mesh`` (its ``faces``, default all) seen by ``cameras``: one
    ``OrthoCamera`` (a directional light) or six ``cube_cameras`` (a point light), each
    view ``width`` x ``height`` texels. ``light_size``: for PCSS, tan of half the sun's
    angular diameter (directional) or the light's radius (point); ``zmin`` the nearest
    caster's depth (PCSS's search bound); ``cull`` as ``raster.visibility``'s
    ``cull_backfaces`` (a closed caster's faces turned from the light are hidden behind
    its lit ones: culled, the map is drawn from half the triangles). ``depth``: that map's
    texels already made (``depth_map``, by cltex.render's forked child), uploaded as they are."""
    t0 = time.perf_counter()
    cameras = list(cameras)
    cube = len(cameras) == 6
    if not (cube or (len(cameras) == 1 and isinstance(cameras[0], OrthoCamera))):
        raise checks.fail("cameras", "one OrthoCamera or six cube_cameras", f"{len(cameras)}")
    rt = resolve(runtime)
    w, h = checks.image_size(width, height)
    texels = w * (6 * h + 5 if cube else h)
    # the rasteriser's tables and the depth: ~24 bytes a texel on the host, 4 on the device
    device.check_memory(rt, "shadow.size", f"a {w} x {h}{' cube' if cube else ''} shadow map",
                        BYTES_PER_TEXEL * texels, 4 * texels)
    if depth is None or np.shape(depth) != (texels,):
        depth = depth_map(mesh, cameras, w, h, faces=faces, cull=cull)
    return ShadowMap(cube, w, h, rt.to_device(np.asarray(depth, np.float32)),
                     _params(cameras, w, h, spec, light_size, zmin), spec,
                     tuple(casters), time.perf_counter() - t0)


def depth_texels(frame, planes: np.ndarray, perspective: bool) -> np.ndarray:
    """(H W,) float32 depth of each canvas texel of ``frame`` from the plane (A, B, C) of
    the raster triangle that won it (``_depth_planes``): A dx + B dy + C, or its inverse
    in perspective, with (dx, dy) the texel centre relative to the triangle's origin
    pixel; FAR where no triangle won (and where a perspective plane is not positive).
    NumPy over the covered texels (a kernel's first launch costs more than this)."""
    out = np.full(frame.winner.size, np.float32(FAR), np.float32)
    hit = np.flatnonzero(frame.winner >= 0)
    if not len(hit):
        return out
    t = frame.winner[hit]
    rows, cols = np.divmod(hit, frame.width)
    dx = (cols - frame.tri_i[0, t]).astype(np.float32)
    dy = (rows - frame.tri_i[1, t]).astype(np.float32)
    z = planes[0, t] * dx + planes[1, t] * dy + planes[2, t]
    if perspective:
        with np.errstate(divide="ignore"):
            z = np.where(z > 0, np.float32(1) / z, np.float32(FAR))
    out[hit] = z
    return out


def lookup(smap: ShadowMap, positions, normals, *, closed: bool = False,
           runtime=None) -> np.ndarray:
    """(N,) float32 visibility in [0, 1] (1 lit) of world ``positions`` (N, 3) with unit
    ``normals`` (N, 3; the surface's, for the bias and the normal offset) from ``smap``.
    ``closed``: the points lie on a closed surface (outward normals), so those turned from
    the light are in shadow without a lookup; else a surface is lit from either side."""
    pos = checks.array("positions", positions, ndim=2, kinds="f")
    nrm = checks.array("normals", normals, ndim=2, kinds="f")
    if pos.shape[1:] != (3,) or nrm.shape != pos.shape:
        raise checks.fail("positions, normals", "two (N, 3) arrays",
                          f"shapes {pos.shape} and {nrm.shape}")
    _check_map(smap)
    rt = resolve(runtime)
    n = len(pos)
    if n == 0:
        return np.ones(0, np.float32)
    pos = np.ascontiguousarray(pos, np.float32)      # (N, 3) as the G-buffer gives them
    nrm = np.ascontiguousarray(nrm, np.float32)
    out, buf, finish = device.host_result(rt, (n,), np.float32)
    kern = rt.kernel(KERNEL_FILE, "shadow_lookup", kernel_options(smap.spec, smap.cube))
    device.enqueue(rt, kern, (device.host_buffer(rt, pos), device.host_buffer(rt, nrm),
                              np.int32(n), np.int32(bool(closed)), smap.depth,
                              np.int32(smap.width),
                              np.int32(smap.height), _params_buffer(rt, smap), buf), n)
    return finish()


def lookup_on_device(rt, smap: ShadowMap, dg, vis, plane: int, *, closed: bool = False) -> None:
    """``lookup`` of the pixels of the device G-buffer ``dg`` (``gbuffer_device``: its
    positions and normals read in place) into plane ``plane`` of the device buffer ``vis``
    (dg.npix values a plane: the shade kernel's visibility planes). Enqueued, not waited."""
    _check_map(smap)
    n = dg.npix
    if n == 0:
        return
    opts = kernel_options(smap.spec, smap.cube) + ("-DCLTEX_SHADOW_GBUFFER",)
    kern = rt.kernel(KERNEL_FILE, "shadow_lookup_gbuffer", opts)
    device.enqueue(rt, kern, (dg.buf, np.int32(dg.pad), np.int32(n), np.int32(bool(closed)),
                              smap.depth, np.int32(smap.width), np.int32(smap.height),
                              _params_buffer(rt, smap), np.int32(plane), vis), n)


def _check_map(smap: ShadowMap) -> None:
    """``smap`` if its buffers hold what the kernel reads: the depth buffer at least
    width x height texels (a cube: six faces one row apart), PARAMS parameters (a
    ShadowMap is public and may be built by hand)."""
    if not isinstance(smap, ShadowMap):
        raise checks.fail("smap", "a ShadowMap (shadow.build)", type(smap).__name__)
    w = checks.integer("smap.width", smap.width, 1)
    h = checks.integer("smap.height", smap.height, 1)
    texels = w * (6 * h + 5 if smap.cube else h)
    if getattr(smap.depth, "size", 0) < 4 * texels:
        raise checks.fail("smap.depth", f"a buffer of {4 * texels} bytes or more",
                          f"{getattr(smap.depth, 'size', 0)} bytes")
    p = np.asarray(smap.params)
    if p.shape != (PARAMS,) or p.dtype != np.float32:
        raise checks.fail("smap.params", f"{PARAMS} float32 values", f"shape {p.shape}, {p.dtype}")


def _params_buffer(rt, smap: ShadowMap):
    """The map's parameters on the device, made once per map and runtime."""
    return device.cached(rt, smap.params, "shadow.params", lambda: rt.to_device(smap.params))
