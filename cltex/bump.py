"""Bump mapping (Blinn 1978): perturbed normals on a G-buffer, and normal-map baking.

For a surface p(u, v) with n = p_u x p_v and a height s d(u, v) (s the ``strength``, in
world units per unit of d), the perturbed normal is, to first order in d,

    n' = n + s (d_u (n x p_v) - d_v (n x p_u)) / |n|        (docs/conventions.md section 3;
                                                            the lecture prints a + sign)

normalised. Height sources (``cltex.bump_height``): a 2D array (or a grayscale image file,
``load_height``) sampled at the G-buffer's uv, or an analytic source (``NoiseHeight``,
``UVHeight``, or any object with ``evaluate(gbuffer, runtime=None) -> (d, d_u, d_v)``,
(H, W) arrays) that also gives exact derivatives (``scheme="analytic"``).

Texture space (as in ``cltex.gbuffer``): an (H, W) height array has row 0 on top; texel
(r, c) has its centre at u = (c + 1/2) / W, v = 1 - (r + 1/2) / H (v upwards, OpenGL).
Derivatives are per unit of u and v: texel differences are divided by the texel size
1/W (1/H), so the result does not depend on the resolution.

Derivative schemes (h the texel size, d sampled with the chosen filter):
  backward  (d(u) - d(u - h)) / h          the lecture's d_ij - d_(i-1)j; first order
  forward   (d(u + h) - d(u)) / h          first order
  central   (d(u + h) - d(u - h)) / 2h     second order
  sobel     1/8 [1 2 1]^T [-1 0 1] / h     central, smoothed across
  scharr    1/32 [3 10 3]^T [-1 0 1] / h   central, smoothed across (better isotropy)
  analytic  exact derivatives of a procedural source

The technique's modules: this one (the kernels' calls), ``cltex.bump_height`` (options
and height sources), ``cltex.bump_reference`` (the float64 NumPy reference),
``cltex.gbuffer_device`` (the device-side G-buffer and textures); every public name of
those is importable from here too. Plumbing is ``cltex.device``'s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import device
from .bump_height import (DEFAULT_STRENGTH, FILTERS, GREENS, SCHEMES, WRAPS, NoiseHeight,
                          UVHeight, build_options, channel_signs, check_bump_options,
                          check_height, check_slope, check_span, height_array, load_height)
from .bump_reference import (angle_deg, derivatives_reference, displaced_sphere_normal,
                             normal_map_reference, perturb_reference, sample,
                             sphere_test_height, wrap_index)
from .checks import choice, fail, number, real_dtype
from .device import HOST_POOL_BYTES, SCRATCH_BYTES, host_result, map_for_write, scratch
from .device_layout import pixel_result
from .gbuffer import GBuffer
from .gbuffer_device import (GPLANES, GROUP, PLANES, DeviceGBuffer, device_gbuffer,
                             pack_gbuffer, run_fix, texture_buffer)
from .imageio import write_image
from .noise import height_on_device
from .runtime import Runtime, entry_options, resolve

__all__ = [
    # options and height sources (cltex.bump_height)
    "SCHEMES", "FILTERS", "WRAPS", "GREENS", "DEFAULT_STRENGTH", "build_options",
    "check_bump_options", "channel_signs", "check_height", "load_height", "UVHeight",
    "NoiseHeight",
    # the float64 reference (cltex.bump_reference)
    "angle_deg", "wrap_index", "sample", "derivatives_reference", "sphere_test_height",
    "displaced_sphere_normal", "perturb_reference", "normal_map_reference",
    # the device-side G-buffer (cltex.gbuffer_device)
    "PLANES", "GPLANES", "GROUP", "DeviceGBuffer", "pack_gbuffer", "device_gbuffer",
    "run_fix", "texture_buffer",
    # plumbing kept importable from here (cltex.device)
    "host_result", "map_for_write", "scratch", "SCRATCH_BYTES", "HOST_POOL_BYTES",
    "GBUFFER_CACHE_ENTRIES", "launch",
    # the kernels' calls
    "height_planes", "run_bump_pass", "perturb_normals", "perturb_on_device", "normal_map",
    "run_normal_map", "normal_map_file",
]

_FILE = "bump.cl"
GBUFFER_CACHE_ENTRIES = device.CACHE_ENTRIES   # one identity cache for all kinds now
GROUP_NM = 128           # work-items per group of the normal-map kernel (a 2048-wide row)


def launch(rt: Runtime, kern, n0: int, n1: int = 1, group: int = 16) -> None:
    """Kept for callers of the old helper: ``device.enqueue(rt, kern, None, (n0, n1),
    group)`` (``kern``'s arguments already set). New code calls ``device.enqueue``."""
    device.enqueue(rt, kern, None, (n0, n1), group)


def height_planes(rt: Runtime, dg: DeviceGBuffer, gbuffer: GBuffer, height, scheme: str,
                  filter: str, wrap: str, real=np.float32, strength: float | None = None):
    """The height and its derivatives at every pixel of ``gbuffer``, on the device.

    Returns a device buffer from ``device.scratch(rt)`` (give it back once the queue is
    done with it) holding ``dg.pad`` leading values, then three planes of H x W ``real``
    values: h, d_u, d_v (per unit of u and v), the layout the bump and shade kernels read
    after ``dg`` (``device_gbuffer(rt, gbuffer, real)``). ``height`` is an analytic source
    (``scheme="analytic"``: its ``evaluate`` is copied in) or an array (sampled at the
    pixels' uv with ``filter`` and ``wrap``, differentiated by ``scheme`` on the device,
    kernel bump_derivs). The queue is drained on return. ``scheme``, ``filter`` and
    ``wrap`` are trusted (validated by the callers); the height is checked here (with
    ``strength``, also against ``check_slope``).
    """
    import pyopencl as cl

    npix, isz = dg.npix, np.dtype(real).itemsize
    pool = device.scratch(rt)
    if scheme == "analytic":
        if not hasattr(height, "evaluate"):
            raise fail("scheme", "an analytic height (NoiseHeight or UVHeight) for 'analytic'",
                       "an array; pick a difference scheme for arrays")
        if (isinstance(height, NoiseHeight) and height.space == "position"
                and real is np.float32):   # solid noise: made on the device G-buffer itself
            out = pool.take((dg.pad + 3 * npix) * isz)
            if height_on_device(rt, height.noise, dg.buf, dg.pad, npix, height.scale, out):
                return out
            pool.give(out)                 # out of reach or not finite: the host names it
        own = {"dtype": real} if isinstance(height, NoiseHeight) else {}   # planes made as real
        planes = [np.ascontiguousarray(a, real) for a in height.evaluate(gbuffer, runtime=rt, **own)]
        if not all(np.all(np.isfinite(a)) for a in planes):
            raise fail("height", "finite values from the analytic source", "NaN or infinity")
        out = pool.take((dg.pad + 3 * npix) * isz)
        for k, a in enumerate(planes):
            cl.enqueue_copy(rt.queue, out, np.ascontiguousarray(np.broadcast_to(a, gbuffer.shape)),
                            dst_offset=(dg.pad + k * npix) * isz)
        rt.queue.finish()
        return out
    if hasattr(height, "evaluate"):
        raise fail("scheme", "'analytic' for an analytic height", repr(scheme))
    tex_b, tex = texture_buffer(rt, height, strength)
    out = pool.take((dg.pad + 3 * npix) * isz)
    kern = rt.kernel(_FILE, "bump_derivs",
                     build_options(scheme, filter, wrap, real) + entry_options("derivs"))
    device.enqueue(rt, kern, (tex_b, np.int32(tex.shape[1]), np.int32(tex.shape[0]), dg.buf,
                              np.int32(dg.pad), np.int32(npix), out), (npix, 1), 4 * GROUP)
    rt.queue.finish()                 # tex_b and tex are held until here
    return out


def perturb_normals(gbuffer: GBuffer, height, *, strength: float = DEFAULT_STRENGTH,
                    scheme: str = "central", filter: str = "bilinear", wrap: str = "repeat",
                    face_viewer: bool = False, dtype=np.float32,
                    runtime: Runtime | str | None = None, planar: bool = False) -> np.ndarray:
    """Bump-mapped unit normals n' per pixel of ``gbuffer``: (H, W, 3) ``dtype``, 0 on a miss
    (C-contiguous; ``planar=True``: the (H, W, 3) view of (3, H, W) planes, no interleave
    pass, for pipelines that read a channel at a time).

    height : (H', W') array (sampled at the G-buffer's uv with ``filter`` and ``wrap``), or
        an analytic source (``NoiseHeight``, ``UVHeight``) for ``scheme="analytic"``.
    strength : float
        World units of displacement per unit of height (s in n' = n + s(...)).
    face_viewer : bool
        Normals with n' . view_dir < 0 (possible at grazing angles and silhouettes) are
        bent back to n' + (0.01 - n' . v) v, normalised. Off: they are returned as they are.
    dtype : float32 or float64 (the float64 kernel needs cl_khr_fp64).

    The G-buffer is uploaded once per GBuffer object and runtime (``device_gbuffer``), a
    read-only height array once per array (``texture_buffer``), both in
    ``cltex.device``'s identity cache.
    """
    strength = check_bump_options(gbuffer, scheme, filter, wrap, strength)
    real = real_dtype(dtype)
    rt = resolve(runtime)
    if real is np.float64:
        rt.require_fp64("dtype=float64")
    H, W = gbuffer.shape
    isz = np.dtype(real).itemsize
    device.check_memory(rt, "gbuffer", f"bump mapping a {W} x {H} G-buffer",
                        (GPLANES + 6) * H * W * isz, GPLANES * H * W * isz)
    dg = device_gbuffer(rt, gbuffer, real)
    out, finish = pixel_result(rt, 3, (H, W), real, planar=planar)
    perturb_on_device(rt, gbuffer, dg, height, strength=strength, scheme=scheme,
                      filter=filter, wrap=wrap, face_viewer=face_viewer, real=real, out=out)
    return finish()


def perturb_on_device(rt: Runtime, gbuffer: GBuffer, dg, height, *, strength, scheme, filter,
                      wrap, face_viewer, real=np.float32, out=None):
    """``perturb_normals`` on device buffers: ``dg`` the ``device_gbuffer`` of ``gbuffer``;
    writes the (3, H, W) normals into ``out`` (a new buffer if None) and returns it, the
    queue drained. Arguments are trusted (validated by the callers)."""
    if out is None:
        out = rt.empty(3 * gbuffer.shape[0] * gbuffer.shape[1] * np.dtype(real).itemsize)
    opts = build_options(real=real) + (f"-DCLTEX_FACE_VIEWER={int(bool(face_viewer))}",) \
        + entry_options("normals")
    return run_bump_pass(rt, gbuffer, dg, height, (_FILE, "bump_normals", opts),
                         strength=strength, scheme=scheme, filter=filter, wrap=wrap,
                         face_viewer=face_viewer, real=real, out=out)


def run_bump_pass(rt: Runtime, gbuffer: GBuffer, dg: DeviceGBuffer, height, kernel, *,
                  strength, scheme, filter, wrap, face_viewer, real=np.float32, extra=(),
                  out):
    """One pass over ``gbuffer``'s pixels that reads the bumped height: ``height_planes``,
    then kernel = (file, name, options) over every pixel ((W, H), GROUP along a row) and
    its ``name``_fix twin over dg's degenerate-frame pixels (``run_fix``), both with the
    arguments (g, hd, pad, W, H, strength, face_viewer, *extra, out). Returns ``out``, the
    queue drained and the height planes given back. Arguments are trusted."""
    file, name, opts = kernel
    H, W = gbuffer.shape
    hd = height_planes(rt, dg, gbuffer, height, scheme, filter, wrap, real, strength)
    try:
        head = (dg.buf, hd, np.int32(dg.pad), np.int32(W), np.int32(H), real(strength),
                np.int32(bool(face_viewer)), *extra)
        device.enqueue(rt, rt.kernel(file, name, opts), (*head, out), (W, H), GROUP)
        run_fix(rt, rt.kernel(file, name + "_fix", opts), dg, *head, out)
        rt.queue.finish()
    finally:
        device.scratch(rt).give(hd)
    return out


# Normal-map baking -----------------------------------------------------------------------
def normal_map(height, *, scheme: str = "central", strength: float = DEFAULT_STRENGTH,
               wrap: str = "repeat", green: str = "opengl", invert_x: bool = False,
               invert_y: bool = False, pixels_per_item: int = 16,
               runtime: Runtime | str | None = None) -> np.ndarray:
    """Tangent-space normal map of an (H, W) height image: (H, W, 3) float32 RGB in [0, 1].

    n = normalize(-s W dx, -s H dy, 1), RGB = (n + 1) / 2, with dx, dy the ``scheme``'s
    texel differences towards +X (right, +u) and +Y (up, +v, towards row 0) and s the
    ``strength`` in world units per unit of height over a texture one unit across (GIMP's
    per-texel "scale" k is strength = k / W). ``green="directx"`` flips +Y (DirectX,
    Unreal); ``invert_x`` / ``invert_y`` flip a channel on top. A flat height gives
    (0.5, 0.5, 1). The result is C-contiguous (the kernel writes interleaved RGB, in
    vectors of ``pixels_per_item`` pixels: 1, 2, 4, 8, 16 or 32 along a row; the results
    do not depend on it).
    """
    choice("scheme", scheme, SCHEMES[:-1])
    choice("wrap", wrap, WRAPS)
    strength = number("strength", strength)
    sx, sy = channel_signs(green, invert_x, invert_y)
    if pixels_per_item not in (1, 2, 4, 8, 16, 32):
        raise fail("pixels_per_item", "1, 2, 4, 8, 16 or 32", repr(pixels_per_item))
    rt = resolve(runtime)
    hw = np.shape(height)
    if len(hw) == 2:
        device.check_memory(rt, "height", f"a {hw[1]} x {hw[0]} normal map",
                            16 * hw[0] * hw[1], 12 * hw[0] * hw[1])
    if isinstance(height, np.ndarray) and device.read_only(height):
        src, tex = texture_buffer(rt, height, strength)   # checked once, uploaded once
        checked = True
    else:
        # no host copies in or out: a writable float32 array is wrapped as it is, and its
        # values are checked from the min and max the kernel gives back (2 fewer passes)
        tex, checked = height_array(height), False
        check_slope(strength, 0.0, max(tex.shape))       # |strength| x texels; span later
        src = rt.to_device(tex) if not tex.flags.writeable else device.host_buffer(rt, tex)
    H, W = tex.shape
    arr, out, finish = host_result(rt, (H, W, 3), np.float32)
    span = run_normal_map(rt, src, out, W, H, scheme, wrap, sx * strength * W,
                          sy * strength * H, pixels_per_item)
    if not checked:                    # the columns no vector kernel saw: on the host
        rest = tex[:, W // pixels_per_item * pixels_per_item if span else 0:]
        lo, hi = (rest.min(), rest.max()) if rest.size else (np.inf, -np.inf)
    finish()                           # the queue drained: nothing writes arr any more
    if not checked:
        if span:
            vlo, vhi = span()
            lo, hi = np.minimum(lo, vlo), np.maximum(hi, vhi)     # NaN propagates
        check_slope(strength, check_span(lo, hi), max(H, W))
    return arr


def run_normal_map(rt, src, out, W, H, scheme, wrap, su, sv, pix=16):
    """Enqueue the normal-map kernel on device buffers (used by ``normal_map`` and the
    bench): ``src`` the (H, W) float32 height, ``out`` the (H, W, 3) float32 result
    (interleaved RGB), ``su`` and ``sv`` the signed slope scales (sx s W, sy s H), ``pix``
    pixels per work-item along a row (the last W % pix columns run one per item).

    Returns a function giving the least and greatest height of columns 0 .. W // pix pix - 1
    (NaN if one of them is NaN or infinite; the queue drained), from the values the
    vector kernel writes per work-item; None where no vector kernel ran (pix 1, W < pix)."""
    main = W // pix if pix > 1 else 0
    head = (src, np.int32(W), np.int32(H), np.float32(su), np.float32(sv))
    span = None
    if main:
        kern = rt.kernel(_FILE, "normal_map",
                         build_options(scheme, wrap=wrap, pix=pix) + entry_options("map"))
        parts, pbuf, pfinish = host_result(rt, (H * main, 2), np.float32)
        device.enqueue(rt, kern, (*head, np.int32(0), out, pbuf), (main, H), _group(main))

        def span():
            pfinish()
            return parts[:, 0].min(), parts[:, 1].max()
    if W > main * pix:                 # the last W % pix columns: one pixel per item
        tail = rt.kernel(_FILE, "normal_map",
                         build_options(scheme, wrap=wrap, pix=1) + entry_options("map"))
        rest = W - main * pix
        device.enqueue(rt, tail, (*head, np.int32(main * pix), out), (rest, H), group=rest)
    return span


def _group(items: int) -> int:
    """Local size along a row of ``items`` work-items of the normal-map kernel."""
    return GROUP_NM if items >= GROUP_NM else items


def normal_map_file(in_path, out_path, *, bits: int = 8, **options) -> Path:
    """Bake ``in_path`` (grayscale PNG/TIFF/NPY, see ``load_height``) into a normal map
    written to ``out_path`` (PNG 8 or 16 bits, or .npy floats); ``options`` go to
    ``normal_map``. Returns the written path."""
    if bits not in (8, 16):
        raise fail("bits", "8 or 16", repr(bits))
    rgb = normal_map(load_height(in_path), **options)
    if Path(out_path).suffix.lower() in (".tif", ".tiff"):
        raise fail(str(out_path), "a .png or .npy path (a normal map has 3 channels)",
                   Path(out_path).suffix)
    return write_image(out_path, rgb, bits=bits)
