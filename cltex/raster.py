"""Mesh -> G-buffer: a vectorised Z-buffered rasteriser, camera view and uv space.

Pixel convention (``cltex.gbuffer``): pixel (i, j) is sampled at its centre; in continuous
screen coordinates (x right, y down, in pixels) the centre is (j + 1/2, i + 1/2). Cameras
(``Camera``, ``OrthoCamera``) and their rays are ``cltex.camera``'s: a ``rasterize`` pixel
shows the first surface the ray ``pixel_rays`` gives for it meets. UV space: x = u W,
y = (1 - v) H, so row 0 is v = 1 (OpenGL textures, top row first).

Two phases (Mitsuba's split of visibility from attributes), each a module of its own:

* visibility (``cltex.raster_visibility``, NumPy): near-plane clipping, optional back-face
  culling, coverage with a watertight tie rule, and the z-test: per pixel the winning
  raster triangle;
* attributes (``cltex.raster_attributes``, kernels/gbuffer.cl): perspective-correct
  barycentrics of the winners, the interpolated channels and their pixel footprint, in
  one launch for all the views of a canvas; then G-buffer assembly.

The public calls: ``rasterize`` (one camera view: ``GBuffer`` + ``MeshHits``),
``uv_gbuffer`` (the mesh laid out in its uvs, for baking), and for a renderer that
interleaves its own work between the phases, ``visibility`` (several views of one eye
stacked into one canvas: a ``Frame``) followed by ``attributes`` (the channels at chosen
canvas pixels) and ``to_gbuffer``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import checks, device
from .camera import Camera, OrthoCamera, check_camera, pixel_rays
from .errors import InputError
from .gbuffer import GBuffer
from .mesh import Mesh
from . import raster_attributes
from .raster_attributes import FOOTPRINT_CHANNELS, Frame, build_kernels, stack, to_gbuffer
from .raster_scan import CHUNK, SPAN_WIDTH
from .raster_visibility import camera_view
from .runtime import resolve

MAX_SUPERSAMPLE = 16       # the largest ``supersample`` factor
MAX_PIXELS = 1 << 26       # the most pixels of one ``rasterize`` image after supersampling
BYTES_PER_PIXEL = 200      # peak memory of ``rasterize`` per (supersampled) pixel, measured
UV_BYTES_PER_PIXEL = 250   # and of ``uv_gbuffer`` per texel (177 and 218 at 2048^2)

__all__ = ["MeshHits", "UVHits", "OrthoCamera", "pixel_rays", "Frame", "CHUNK", "SPAN_WIDTH",
           "MAX_SUPERSAMPLE", "MAX_PIXELS", "rasterize", "uv_gbuffer", "downsample",
           "near_distance", "visibility", "attributes", "attributes_on_device",
           "attributes_on_device_all", "to_gbuffer", "build_kernels"]


@dataclass(frozen=True, eq=False)
class MeshHits:
    """Per-pixel channels the ``GBuffer`` lacks (same (H, W) layout; 0 on a miss). The
    footprint channels (all but ``triangle``) are None when not asked for (``footprint``).

    triangle     : (H, W) int32     face index into ``mesh.faces``, -1 on a miss
    bary         : (H, W, 3) float32  barycentric coordinates of the hit in that face
    face_normal  : (H, W, 3) float32  unit geometric normal of the face
    duv_dx, duv_dy : (H, W, 2) float32  change of uv one pixel right / one pixel down
    dp_dx, dp_dy   : (H, W, 3) float32  change of position one pixel right / down
    """

    triangle: np.ndarray
    bary: np.ndarray
    face_normal: np.ndarray
    duv_dx: np.ndarray
    duv_dy: np.ndarray
    dp_dx: np.ndarray
    dp_dy: np.ndarray


@dataclass(frozen=True, eq=False)
class UVHits(MeshHits):
    """``MeshHits`` of a uv-space G-buffer, plus the island bookkeeping.

    inside  : (H, W) bool   texel centre inside a uv triangle (the margin is not)
    overlap : (H, W) bool   texel covered by two or more triangles (overlapping islands)
    overlap_texels : int    number of such texels
    """

    inside: np.ndarray = None
    overlap: np.ndarray = None
    overlap_texels: int = 0


def _check_mesh(mesh):
    if not isinstance(mesh, Mesh):
        raise checks.fail("mesh", "a cltex.mesh.Mesh", type(mesh).__name__)


def _hits(ch, tri, w, h, cls=None, **extra):
    img = lambda k: ch[k].reshape((h, w) + ch[k].shape[1:]) if k in ch else None
    return (cls or MeshHits)(triangle=tri.reshape(h, w),
                             **{k: img(k) for k, _ in FOOTPRINT_CHANNELS}, **extra)


def near_distance(mesh: Mesh, near: float | None = None) -> float:
    """The near clipping distance along the forward axis: ``near`` (checked: > 0), or by
    default 1e-4 x the mesh's bounding-box diagonal (``Mesh.scale``)."""
    if near is None:
        near = 1e-4 * max(mesh.scale, 1e-300)
    return checks.number("near", near, 0, lo_open=True)


# ------------------------------------------------------------------ the two phases, public

def visibility(mesh: Mesh, cameras, width: int, height: int | None = None, *,
               faces=None, near: float | None = None, cull_backfaces=False,
               chunk: int = CHUNK, timings: dict | None = None) -> Frame:
    """The visibility phase of one or more views of ``mesh``, stacked into one canvas.

    cameras   : a sequence of ``Camera`` or of ``OrthoCamera`` with one eye (e.g. the six
                faces of a cube capture); each view is (height, width) pixels, view v at
                canvas rows ``frame.rows[v]`` onwards, one empty row between views
    faces     : (K,) indices of the faces to draw (default all)
    near      : see ``near_distance``
    cull_backfaces : False; True (drop every face whose geometric normal points away
                from the eye); or a (F,) bool array: only those faces are culled so
    timings   : if a dict, filled with seconds per stage and counts, summed over views

    Returns the ``Frame`` that ``attributes`` resolves (its ``winner`` and
    ``pixel_faces()`` say which raster triangle and face won each canvas pixel).
    """
    _check_mesh(mesh)
    cameras = list(cameras)
    if not cameras:
        raise checks.fail("cameras", "at least one camera", "none")
    for cam in cameras:
        check_camera(cam)
    w, h = checks.image_size(width, height)
    near = near_distance(mesh, near)
    if isinstance(cull_backfaces, (bool, np.bool_)):
        cull_backfaces = bool(cull_backfaces)
    else:
        cull_backfaces = checks.array("cull_backfaces", cull_backfaces, ndim=1, kinds="b")
        if len(cull_backfaces) != len(mesh.faces):
            raise checks.fail("cull_backfaces", f"{len(mesh.faces)} flags (one per face)",
                              f"{len(cull_backfaces)}")
    views, total = [], {}
    for cam in cameras:
        t = {} if timings is not None else None
        views.append(camera_view(mesh, cam, w, h, near=near, cull_backfaces=cull_backfaces,
                                 faces=faces, chunk=chunk, timings=t))
        for k, v in (t or {}).items():
            total[k] = total.get(k, 0) + v
    if timings is not None:
        timings.update(total)
    try:
        return stack(views)
    except ValueError:
        raise checks.fail("cameras", "one eye and one kind of projection",
                          "cameras that differ") from None


def attributes(mesh: Mesh, frame: Frame, pixels=None, *, footprint: bool | str = False,
               runtime=None) -> dict:
    """The attribute phase (kernels/gbuffer.cl) of ``frame`` (``visibility`` of ``mesh``).

    pixels    : (N,) canvas pixel indices (row * frame.width + column), -1 for a miss;
                default every canvas pixel (``frame.items()``)
    footprint : also the ``MeshHits`` channels bary, face_normal, duv_dx, duv_dy, dp_dx,
                dp_dy; "width": only the pixel's world-space width max(|dp_dx|, |dp_dy|)
                as channel "footprint" (N,)
    runtime   : the OpenCL runtime (or device spec) of the kernel

    Returns name -> (N, C) float32 (N for depth and mask), 0 at misses: the ``GBuffer``
    channels (``to_gbuffer`` makes one of them) and the footprint's if asked for.
    """
    return raster_attributes.resolve(mesh, frame, frame.items() if pixels is None else pixels,
                                     footprint=footprint, runtime=runtime)


def attributes_on_device(mesh: Mesh, frame: Frame, pixels, shape, *,
                         footprint: bool | str = False, runtime=None):
    """``attributes`` of ``pixels`` as a GBuffer of ``shape`` (H, W = len(pixels)) that
    already has its device copy (the kernel writes the device G-buffer's planes in the
    same launch: ``gbuffer_device.device_gbuffer`` of it uploads nothing), and the
    channels (footprint "width" included, if asked for). Not with ``footprint=True``."""
    return attributes_on_device_all(mesh, frame, [(pixels, shape)], footprint=footprint,
                                    runtime=runtime)[0]


def attributes_on_device_all(mesh: Mesh, frame: Frame, items, *,
                             footprint: bool | str = False, runtime=None) -> list:
    """``attributes_on_device`` of each (pixels, shape) of ``items``: every launch queued,
    then one wait for all their channels (a band's objects: one sync, not one each)."""
    from .gbuffer_device import adopt, new_planes

    rt = resolve(runtime)
    pending, made = [], []
    for pixels, shape in items:
        if len(pixels) == 0 or frame.tri_q.shape[1] == 0:   # nothing to resolve: no planes
            ch = raster_attributes.resolve(mesh, frame, pixels, footprint=footprint, runtime=rt)
            made.append((ch, shape, None))
            continue
        planes = new_planes(rt, shape)
        ch = raster_attributes.resolve(mesh, frame, pixels, footprint=footprint, runtime=rt,
                                       planes=planes, pending=pending)
        made.append((ch, shape, planes))
    device.read_back_all(rt, pending)
    out = []
    for ch, shape, planes in made:
        gb = to_gbuffer(ch, shape)
        if planes is not None:
            adopt(rt, gb, *planes)
        out.append((gb, ch))
    return out


# ------------------------------------------------------------------------- camera view

def rasterize(mesh: Mesh, camera=Camera(), width: int = 512, height: int | None = None, *,
              supersample: int = 1, near: float | None = None, cull_backfaces: bool = False,
              chunk: int = CHUNK, footprint: bool = True, runtime=None,
              timings: dict | None = None) -> tuple[GBuffer, MeshHits]:
    """Camera-view G-buffer of ``mesh`` (see the module docstring for the method).

    camera     : ``Camera`` (pinhole) or ``OrthoCamera``
    width, height : output size in pixels (height defaults to width), times ``supersample``
                  (render at k x resolution; average after shading with ``downsample``)
    near       : near clipping distance along the forward axis; default 1e-4 x the mesh's
                 bounding-box diagonal. Geometry nearer than that is clipped away, so a
                 camera inside a closed mesh sees its inside (normals point away from it).
    cull_backfaces : drop faces whose geometric normal points away from the eye (exact
                 for closed meshes and faster; open meshes lose their back side)
    footprint  : also compute the ``MeshHits`` channels bary, face_normal, duv_dx, duv_dy,
                 dp_dx, dp_dy (None otherwise)
    runtime    : the OpenCL runtime (or device spec) of the attribute kernel
    timings    : if a dict, filled with seconds per stage and the candidate count

    Returns (GBuffer, MeshHits). ``GBuffer.normal`` is the interpolated smooth normal
    (unit; ``MeshHits.face_normal`` is the geometric one); p_u, p_v are the interpolated
    per-corner tangents projected onto the normal's plane; depth is eye-space z; misses
    hold 0 (triangle -1). Normals are not flipped towards the viewer.
    """
    clock = time.perf_counter
    _check_mesh(mesh)
    k = checks.integer("supersample", supersample, 1, MAX_SUPERSAMPLE)
    w, h = checks.image_size(width, height)
    w, h = w * k, h * k
    if w * h > MAX_PIXELS:
        raise InputError(f"width, height: {w} x {h} pixels after supersampling exceed 2^26")
    device.check_memory(resolve(runtime), "width, height", f"a {w} x {h} G-buffer",
                        BYTES_PER_PIXEL * w * h, 12 * w * h)
    check_camera(camera)
    frame = visibility(mesh, [camera], w, h, near=near, cull_backfaces=cull_backfaces,
                       chunk=chunk, timings=timings)
    t_raster = clock()
    ch = attributes(mesh, frame, footprint=footprint, runtime=runtime)
    gb, hits = to_gbuffer(ch, (h, w)), _hits(ch, frame.pixel_faces(), w, h)
    if timings is not None:
        timings["interpolate_s"] = clock() - t_raster
    return gb, hits


def downsample(image, factor: int) -> np.ndarray:
    """Box-average a (k H, k W[, C]) image to (H, W[, C]): resolves a ``supersample=k``
    render after shading (the fine pixel centres average to the coarse ones)."""
    k = checks.integer("factor", factor, 1, MAX_SUPERSAMPLE)
    a = np.asarray(image)
    H, W = a.shape[0] // k, a.shape[1] // k
    if H * k != a.shape[0] or W * k != a.shape[1]:
        raise checks.fail("image", f"a size divisible by {k}", f"{a.shape[:2]}")
    return a.reshape((H, k, W, k) + a.shape[2:]).mean(axis=(1, 3))


# ---------------------------------------------------------------------------- uv space

def uv_gbuffer(mesh: Mesh, width: int = 1024, height: int | None = None, *,
               margin: int = 16, margin_type: str = "extend", chunk: int = CHUNK,
               runtime=None) -> tuple[GBuffer, UVHits]:
    """The G-buffer of ``mesh`` laid out in its uvs, for baking a (H, W) texture.

    Texel (i, j) is the uv point ((j + 1/2) / W, 1 - (i + 1/2) / H): row 0 is v = 1.
    Channels as ``rasterize``; ``view_dir`` is the normal (seen straight on) and depth 0.
    Both uv windings are filled (mirrored islands); uvs outside [0, 1] are not wrapped.
    ``margin`` texels past the island edges (Chebyshev distance, Blender's default 16)
    copy the attributes of the nearest texel inside, found by repeated 3 x 3 dilation
    (edge neighbours before diagonal ones), so mipmaps do not bleed background at seams
    (``margin_type`` "extend"; "adjacent_faces": the surface across the seam where there
    is one, ``cltex.raster_margin``); ``mask`` is 1 on islands and margin, ``UVHits.inside`` only on islands. Texels covered
    by two or more triangles (overlapping islands) are counted in ``overlap_texels``;
    the lowest face index wins there.
    """
    _check_mesh(mesh)
    w, h = checks.image_size(width, height)
    margin = checks.integer("margin", margin, 0)
    device.check_memory(resolve(runtime), "width, height", f"a {w} x {h} uv G-buffer",
                        UV_BYTES_PER_PIXEL * w * h, 12 * w * h)
    if mesh.uv is None:
        raise InputError(f"{mesh.name}: uv_gbuffer needs uvs (use mesh.with_uv first)")
    from .raster_uv import uv_layout          # (the uv rasteriser: bakes, not views)

    layout = uv_layout(mesh, w, h, margin=margin, margin_type=margin_type, chunk=chunk)
    gb, ch = layout.band(0, h, footprint=True, runtime=runtime)
    tri = layout.faces(0, h)
    over = layout.overlap.reshape(h, w)
    return gb, _hits(ch, tri, w, h, UVHits, inside=layout.inside.reshape(h, w),
                     overlap=over, overlap_texels=layout.overlap_texels)
