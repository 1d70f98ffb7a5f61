"""Environment shading of a G-buffer: mirror reflection, glass (Snell refraction with total
internal reflection, Schlick Fresnel mix), skybox background, mipmapped (trilinear)
lookups and parallax-corrected (box-projected) cube maps. Kernel: kernels/reflect.cl.

Per pixel, with n the (possibly bumped) unit normal and v = ``gbuffer.view_dir`` (from the
surface towards the eye), c = n.v:

* reflection r = 2 c n - v;
* glass (``ior`` > 0, the object's index over the surrounding medium's): a ray from
  outside (c >= 0) enters with eta = 1/ior, one from inside (c < 0) sees -n and
  eta = ior; k = 1 - eta^2 (1 - c^2) < 0 is total internal reflection, else
  t = -eta v + (eta c - sqrt k) n. Schlick: F = F0 + (1 - F0)(1 - cos)^5,
  F0 = ((ior - 1)/(ior + 1))^2, cos on the less dense side; F = 1 under TIR.
  colour = reflectivity (F env(r) + (1 - F) env(t)): the weights sum to reflectivity;
* mirror (``ior`` = 0): colour = reflectivity env(r);
* background (mask 0): env along the camera ray (``background``: a Camera, whose rays
  ``gbuffer.camera_rays`` gives, or an (H, W, 3) array of directions), else 0;
* ``box``: a parallax-corrected lookup (Lagarde and Zanuttini 2012, "box projection"):
  the ray from the hit point p along r (or t) is intersected with the room's box, and the
  cube map, captured at ``box.capture``, is read along q - capture instead of r;
* ``mip``: trilinear lookups in the cube's mip pyramid (``envmap.mip_pyramid`` or a
  prefiltered ``levels`` list), the footprint of each pixel's lookup being its largest
  chord to the same lookup in the 4 neighbour pixels of the same kind (hit or miss), the
  level as ``envmap.sample_lod``.

``reflect_shade_reference`` is the float64 NumPy version (no mip). ``skybox`` looks the
environment up along camera rays alone; ``spheres_gbuffer`` and ``render_demo`` make the
demo image (docs/envmap_mirror.png). Lookup options and device copies come from
cltex/envmap_device.py and cltex/envmap_mip.py (``kernel_options``, ``source_args``,
``device_pyramid``), so a reflection reads exactly what ``envmap.sample`` would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import checks, device
from . import envmap as E
from . import envmap_reference as ref
from .envmap_device import check_storage, kernel_options, source_args
from .envmap_maps import require_env
from .envmap_mip import device_pyramid
from .envmap_tables import dummy_buffer
from .device_layout import pixel_result
from .errors import InputError
from .gbuffer import Camera, GBuffer, camera_rays
from .runtime import Runtime, resolve

_FILE = "reflect.cl"


@dataclass(frozen=True)
class Box:
    """An axis-aligned room [lo, hi] whose cube map was captured at ``capture``
    (default: the box centre), for parallax-corrected lookups."""

    lo: tuple = (-1.0, -1.0, -1.0)
    hi: tuple = (1.0, 1.0, 1.0)
    capture: tuple | None = None

    def __post_init__(self):
        lo = np.asarray(self.lo, np.float64).reshape(-1)
        hi = np.asarray(self.hi, np.float64).reshape(-1)
        if lo.size != 3 or hi.size != 3 or not np.all(np.isfinite(lo) & np.isfinite(hi)) \
                or np.any(hi <= lo):
            raise checks.fail("box", "finite lo < hi (3 values each)", f"{self.lo}, {self.hi}")
        cap = (lo + hi) / 2 if self.capture is None else np.asarray(self.capture, np.float64).reshape(-1)
        if cap.size != 3 or not np.all(np.isfinite(cap)):
            raise checks.fail("box.capture", "3 finite numbers", repr(self.capture))
        object.__setattr__(self, "lo", tuple(lo.tolist()))
        object.__setattr__(self, "hi", tuple(hi.tolist()))
        object.__setattr__(self, "capture", tuple(cap.tolist()))

    def args(self):
        return [*self.lo, *self.hi, *self.capture]


def _normals(gbuffer: GBuffer, normals) -> np.ndarray:
    if normals is None:
        return gbuffer.normal
    n = np.asarray(normals, np.float32)
    if n.shape != gbuffer.shape + (3,):
        raise checks.fail("normals", f"shape {gbuffer.shape + (3,)}", str(n.shape))
    if not np.all(np.isfinite(n)):
        raise checks.fail("normals", "finite values", "NaN or infinity")
    return n


def _background(gbuffer: GBuffer, background):
    """None, or (H, W, 3) directions for the miss pixels."""
    if background is None:
        return None
    h, w = gbuffer.shape
    if isinstance(background, Camera):
        return camera_rays(background, w, h)[0]
    d = np.asarray(background)
    if d.shape != (h, w, 3):
        raise checks.fail("background", f"a Camera or directions of shape {(h, w, 3)}", str(d.shape))
    return d


def _checks(gbuffer, env, reflectivity, ior):
    if not isinstance(gbuffer, GBuffer):
        raise checks.fail("gbuffer", "a GBuffer", type(gbuffer).__name__)
    require_env(env)
    r = checks.number("reflectivity", reflectivity)
    if not 0 <= r <= 1:
        raise checks.fail("reflectivity", "a number in [0, 1]", repr(reflectivity))
    i = checks.number("ior", ior)
    if i < 0:
        raise checks.fail("ior", "0 (mirror) or an index of refraction > 0", repr(ior))
    return r, i


def box_ok(box) -> bool:
    """Whether ``box`` is a valid ``box`` argument: None or a Box."""
    return box is None or isinstance(box, Box)


def _check_lookups(env, filter, box, mip, levels, storage) -> bool:
    """Checks of the lookup options of ``reflect_shade``; returns whether it is mipmapped."""
    if not box_ok(box):
        raise checks.fail("box", "a reflect.Box or None", type(box).__name__)
    checks.choice("filter", filter, E.FILTERS)
    if (mip or levels is not None) and env.projection != "cube":
        raise InputError(f"mip: trilinear lookups need a cube map, got a {env.projection} map")
    mip = bool(mip or levels is not None)
    check_storage(env, storage)
    if mip and storage != "float32":
        raise InputError(f"storage: {storage!r} has no mip pyramids; use storage='float32' for "
                         "trilinear lookups (mip=True or levels=)")
    return mip


def reflect_shade(gbuffer: GBuffer, normals, env: E.EnvMap, *, reflectivity: float = 1.0,
                  ior: float = 0.0, filter: str = "seamless", background=None,
                  box: Box | None = None, mip: bool = False, levels=None, lod_bias: float = 0.0,
                  storage: str = "float32", runtime: Runtime | str | None = None,
                  planar: bool = False) -> np.ndarray:
    """Environment colour per pixel, (H, W, C) float32 linear radiance (C = env.channels),
    C-contiguous (``planar=True``: the view of (C, H, W) planes, no interleave pass).

    gbuffer : GBuffer (mask, view_dir, and position when ``box`` is given)
    normals : (H, W, 3) shading normals (bumped ones, any length), or None for gbuffer.normal
    env : EnvMap of any projection (``mip`` needs a cube)
    reflectivity : weight in [0, 1] of the environment (mirror), of the Fresnel mix (glass)
    ior : 0 for a mirror, else the relative index of refraction (glass 1.5, water 1.33)
    filter : "nearest", "bilinear" or "seamless" (within each mip level when ``mip``)
    background : Camera or (H, W, 3) directions: the skybox shown where mask == 0
    box : Box: parallax-corrected lookups; the cube map was captured at box.capture
    mip, levels, lod_bias : trilinear lookups (see the module docstring); levels a list of
        cube EnvMaps (``envmap.glossy_pyramid``), default the box pyramid of ``env``
    storage : a cube's texels on the device, "float32" or "half" (``envmap.sample``;
        single-level lookups only)
    """
    r, i = _checks(gbuffer, env, reflectivity, ior)
    mip = _check_lookups(env, filter, box, mip, levels, storage)
    n = _normals(gbuffer, normals)
    bg = _background(gbuffer, background)
    h, w = gbuffer.shape
    rt = resolve(runtime)
    opts = list(kernel_options(env, filter, np.float32, storage=storage))
    opts += ["-DREFLECT_GLASS"] * (i > 0) + ["-DREFLECT_BOX"] * (box is not None)
    opts += ["-DREFLECT_SKY"] * (bg is not None) + ["-DREFLECT_LOD"] * mip
    kern = rt.kernel(_FILE, "reflect_shade", tuple(opts))
    dummy = dummy_buffer(rt)
    planes = lambda a: rt.to_device(np.ascontiguousarray(np.moveaxis(np.asarray(a, np.float32), -1, 0)))
    if mip:
        levs, (src, lv) = device_pyramid(rt, env, levels)
        src_args = [src, np.int32(env.size), np.int32(env.size), *[np.float32(0)] * 9]
        nlev = len(levs)
    else:
        src_args = source_args(rt, env, np.float32, storage)
        lv, nlev = rt.to_device(np.zeros(1, np.int32)), 1
    out, finish = pixel_result(rt, env.channels, (h, w), np.float32, planar=planar)
    boxargs = (box.args() if box is not None else [0.0] * 9)
    bufs = [planes(n), planes(gbuffer.view_dir),
            planes(gbuffer.position) if box is not None else dummy,
            rt.to_device(gbuffer.mask), planes(bg) if bg is not None else dummy]
    args = (*src_args, lv, np.int32(nlev), np.float32(lod_bias), *bufs,
            np.int32(w), np.int32(h), np.float32(r), np.float32(i),
            *[np.float32(v) for v in boxargs], out)
    device.enqueue(rt, kern, args, (w, h))
    return finish()


def add_on_device(rt: Runtime, dg, nrm, env: E.EnvMap, out, *, weight: float,
                  keep: float = 1.0, table=None, hold: list | None = None,
                  nrm_offset: int = 0) -> None:
    """The renderer's environment terms, in place on device colour planes: each of the 3
    planes of ``out`` (the pixels of the device G-buffer ``dg``, ``gbuffer_device``)
    becomes out keep + w env(r) (kernels/reflect.cl ``reflect_add``), r the mirror
    direction of the G-buffer's view about the unit world normals ``nrm`` (3 planes on
    the device, from value ``nrm_offset`` on: ``dg.buf`` and ``dg.pad + 3 n`` are the
    G-buffer's own), both turned into the environment's frame (ENV_FROM_WORLD of
    cltex.render); w = ``weight`` (a mirror's reflectivity), or times ``table`` (33
    values at n.v = 0, 1/32, ..., 1: a glossy lobe's energy, render_light.glossy).
    Seamless single-level lookups; the queue drained, or with a list ``hold`` not: the
    buffers made here are appended to it, which the caller keeps until its read-back of
    ``out`` (which waits for this kernel). For
    the render's opaque mirrors and glossy terms: ``reflect_shade`` is the general (and
    checked) call."""
    n = dg.npix
    if n == 0:
        return
    opts = kernel_options(env, "seamless", np.float32) + ("-DREFLECT_ADD",)
    tab = dummy_buffer(rt)
    if table is not None:
        opts += ("-DREFLECT_TABLE",)
        t = np.ascontiguousarray(table, np.float32)
        if t.shape != (33,):
            raise ValueError(f"add_on_device: table of 33 values, got shape {t.shape}")
        tab = rt.to_device(t)
    kern = rt.kernel(_FILE, "reflect_add", opts)
    args = (*source_args(rt, env, np.float32), dg.buf, np.int32(dg.pad), nrm,
            np.int32(nrm_offset), np.int32(n), np.float32(keep), np.float32(weight), tab, out)
    device.enqueue(rt, kern, args, n, 64)
    if hold is not None:
        hold.append(args)
        return
    rt.queue.finish()


def skybox(env: E.EnvMap, directions, *, width: int | None = None, height: int | None = None,
           filter: str = "seamless", runtime: Runtime | str | None = None) -> np.ndarray:
    """The environment along camera rays: ``directions`` an (H, W, 3) array, or a Camera
    with ``width`` and ``height`` (its rays through the pixel centres). (H, W, C) float32."""
    if isinstance(directions, Camera):
        if width is None:
            raise InputError("skybox: a Camera needs width (and height)")
        directions = camera_rays(directions, int(width), int(height or width))[0]
    d = np.asarray(directions)
    if d.ndim != 3 or d.shape[-1] != 3:
        raise checks.fail("directions", "an (H, W, 3) array or a Camera", f"shape {d.shape}")
    return E.sample(env, d, filter, runtime=runtime)


def reflect_shade_reference(gbuffer: GBuffer, normals, env: E.EnvMap, *, reflectivity: float = 1.0,
                            ior: float = 0.0, filter: str = "seamless", background=None,
                            box: Box | None = None) -> np.ndarray:
    """float64 NumPy version of ``reflect_shade`` (without mip): (H, W, C) float64."""
    r, i = _checks(gbuffer, env, reflectivity, ior)
    n = np.asarray(_normals(gbuffer, normals), np.float64).reshape(-1, 3)
    zero = ~np.any(n != 0, axis=1)
    n[zero] = (0, 0, 1)
    v = np.asarray(gbuffer.view_dir, np.float64).reshape(-1, 3)
    hit = gbuffer.mask.reshape(-1) > 0.5
    h, w = gbuffer.shape
    out = np.zeros((h * w, env.channels))
    p = np.asarray(gbuffer.position, np.float64).reshape(-1, 3)

    def look(d, k):
        if box is not None:
            d = ref.box_project(p[k], d, box.lo, box.hi, box.capture)
        return ref.sample(env.projection, env.data, d, filter, env.latlong_axes)

    k = np.flatnonzero(hit)
    if len(k):
        rr = ref.reflect(n[k], v[k])
        if i > 0:
            t, F, _ = ref.refract(n[k], v[k], i)
            out[k] = r * (F[:, None] * look(rr, k) + (1 - F[:, None]) * look(t, k))
        else:
            out[k] = r * look(rr, k)
    bg = _background(gbuffer, background)
    miss = np.flatnonzero(~hit)
    if bg is not None and len(miss):
        out[miss] = ref.sample(env.projection, env.data, np.asarray(bg, np.float64).reshape(-1, 3)[miss],
                               filter, env.latlong_axes)
    return out.reshape(h, w, env.channels)


# The demo image (docs/envmap_mirror.png) ------------------------------------------------------
DEMO_CAMERA = Camera(eye=(0.0, 0.9, -5.2), target=(0.0, 0.1, 0.0), up=(0, 1, 0), fov=40)


def spheres_gbuffer(width: int, height: int, camera: Camera, centres, radius: float = 1.0):
    """G-buffer of spheres of ``radius`` at ``centres`` (nearest hit wins), and the (H, W)
    index of the sphere each pixel shows (-1 on a miss). Tangents and uv are 0."""
    d, eye = camera_rays(camera, width, height)
    best = np.full((height, width), np.inf)
    p = np.zeros((height, width, 3))
    n = np.zeros((height, width, 3))
    which = np.full((height, width), -1)
    for k, c in enumerate(centres):
        c = np.asarray(c, np.float64)
        oc = eye - c
        b = d @ oc
        disc = b * b - (oc @ oc - radius ** 2)
        t = -b - np.sqrt(np.maximum(disc, 0))
        hit = (disc >= 0) & (t > 0) & (t < best)
        best = np.where(hit, t, best)
        which = np.where(hit, k, which)
        q = eye + t[..., None] * d
        p = np.where(hit[..., None], q, p)
        n = np.where(hit[..., None], (q - c) / radius, n)
    m = which >= 0
    _, fwd, _, _ = camera.basis()
    z3 = np.zeros_like(p)
    g = GBuffer(position=p, normal=n, p_u=z3, p_v=z3, uv=np.zeros((height, width, 2)),
                depth=np.where(m, (p - eye) @ fwd, 0.0), mask=m.astype(np.float32),
                view_dir=np.where(m[..., None], -d, 0.0))
    return g, which


def render_demo(width: int = 640, height: int = 300, size: int = 256, *,
                runtime: Runtime | str | None = None) -> np.ndarray:
    """A mirror sphere (reflectivity 0.9, left) and a glass sphere (ior 1.5, right) in the
    procedural sky (top) and the checkered room (bottom), skybox behind, trilinear
    (mipmapped) lookups: (2 height, width, 3) linear RGB. +Y is up in both environments;
    the camera looks along +Z, so +X is to the left in the picture."""
    g, which = spheres_gbuffer(width, height, DEMO_CAMERA, [(1.15, 0, 0), (-1.15, 0, 0)])
    rows = []
    for name in ("sky", "room"):
        env = E.procedural(name, size)
        mirror = reflect_shade(g, None, env, reflectivity=0.9, background=DEMO_CAMERA, mip=True,
                               runtime=runtime)
        glass = reflect_shade(g, None, env, ior=1.5, background=DEMO_CAMERA, mip=True, runtime=runtime)
        rows.append(np.where((which == 1)[..., None], glass, mirror))
    return np.concatenate(rows, axis=0)
