"""Per-pixel shading with bumped normals: Lambert + Blinn-Phong, linear light, sRGB out.

    c = albedo * ambient + sum_l E_l V_l (albedo max(n . L, 0) + ks [n . L > 0] max(n . H, 0)^shininess)

with V_l the light's visibility (its shadow, ``visibility``; 1 without), and ``ambient``
either a constant or, given ``irradiance`` (an environment's SH9 coefficients,
``cltex.ibl``), the environment's diffuse light E(n) / pi at the normal (image-based
lighting: Lambert's albedo / pi times the cosine-weighted irradiance E).

L the unit direction towards light l, H = normalize(L + V), V the G-buffer's view_dir,
E_l the light's colour (directional) or colour / distance^2 (point). Colours are linear
(scene-referred) inside; the output is sRGB-encoded (IEC 61966-2-1) after clipping to
[0, 1], unless ``srgb=False`` (``cltex.color``'s curves; ``srgb_encode`` / ``srgb_decode``
are its ``linear_to_srgb`` / ``srgb_to_linear``). Albedo: a constant linear RGB, an
(H, W, 3) linear per-pixel array, an sRGB texture image sampled at uv (bilinear, repeat),
or a noise pattern (``NoiseAlbedo``) mixed between two linear colours by
``cltex.color.noise_to_unit``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import device, ibl
from .bump import DEFAULT_STRENGTH, NoiseHeight, check_bump_options, run_bump_pass
from .checks import choice, fail, number
from .device_layout import pixel_result, planes_on_device
from .color import linear_to_srgb, noise_to_unit, srgb_to_linear
from .gbuffer import Camera, GBuffer, sphere_gbuffer
from .gbuffer_device import GROUP, device_gbuffer
from .noise import Noise, noise_at
from .runtime import Runtime, resolve

AMBIENT = (0.03, 0.03, 0.03)     # the default ambient light (linear RGB) of every shading call

__all__ = ["Light", "NoiseAlbedo", "srgb_encode", "srgb_decode", "shade", "shade_options",
           "shade_reference",
           "shade_on_device", "bump_shade_on_device", "render", "ORANGE", "render_bump_sphere"]

srgb_encode = linear_to_srgb     # the old names of cltex.color's curves, kept importable
srgb_decode = srgb_to_linear

_FILE = "shade.cl"


@dataclass(frozen=True)
class Light:
    """kind "directional": ``vector`` is the direction towards the light (normalised here);
    kind "point": ``vector`` is its position. ``color`` is linear RGB: the radiance a
    white Lambertian surface facing the light reflects, i.e. the irradiance it receives
    over pi (a point light's at unit distance), so that a white surface under an
    environment of radiance L and under lights of colour L dw / pi looks the same."""

    kind: str = "directional"
    vector: tuple = (-0.6, -0.9, 0.8)
    color: tuple = (3.0, 3.0, 3.0)

    def __post_init__(self):
        choice("light kind", self.kind, ("directional", "point"))
        vec = np.asarray(self.vector, np.float64).reshape(-1)
        col = np.asarray(self.color, np.float64).reshape(-1)
        if vec.size != 3 or not np.all(np.isfinite(vec)):
            raise fail("light vector", "3 finite numbers", repr(self.vector))
        if col.size != 3 or not np.all(np.isfinite(col)) or np.any(col < 0):
            raise fail("light color", "3 finite numbers >= 0", repr(self.color))
        if self.kind == "directional":
            if np.linalg.norm(vec) == 0:
                raise fail("light vector", "a non-zero direction (a directional light)",
                           repr(self.vector))
            vec = vec / np.linalg.norm(vec)
        object.__setattr__(self, "vector", tuple(vec.tolist()))
        object.__setattr__(self, "color", tuple(col.tolist()))

    def packed(self):
        return [1.0 if self.kind == "point" else 0.0, *self.vector, *self.color, 0.0]


@dataclass(frozen=True)
class NoiseAlbedo:
    """Albedo mix(color_a, color_b, t) = a + t (b - a), colours linear RGB, with
    t = ``cltex.color.noise_to_unit(noise(scale x), noise.pattern)``, x the world position:
    fBm (signed) as t = clip((n + 1) / 2, 0, 1), every other pattern (already in [0, 1])
    as t = clip(n, 0, 1). (H, W, 3) float32; 0 on a miss."""

    noise: Noise = Noise(octaves=5, frequency=3.0)
    color_a: tuple = (0.55, 0.12, 0.01)
    color_b: tuple = (0.9, 0.32, 0.03)
    scale: float = 1.0

    def evaluate(self, gbuffer: GBuffer, runtime=None) -> np.ndarray:
        hit = gbuffer.mask > 0.5
        out = np.zeros(gbuffer.shape + (3,), np.float32)
        if hit.any():
            pts = gbuffer.position[hit] * np.float32(self.scale)
            n = noise_at(pts, self.noise, runtime=runtime)
            t = noise_to_unit(n.astype(np.float64), self.noise.pattern)[:, None]
            a, b = np.asarray(self.color_a), np.asarray(self.color_b)
            out[hit] = a + t * (b - a)
        return out


def _lights(lights):
    lights = (lights,) if isinstance(lights, Light) else tuple(lights)
    if not all(isinstance(l, Light) for l in lights):
        raise fail("lights", "Light objects (none: ambient or irradiance alone)", repr(lights))
    if len(lights) > 16:
        raise fail("lights", "at most 16", str(len(lights)))
    return lights


def _rgb(name, value, lo=0.0):
    arr = np.asarray(value, np.float64).reshape(-1)
    if arr.size != 3 or not np.all(np.isfinite(arr)) or np.any(arr < lo):
        raise fail(name, f"3 finite numbers >= {lo}", repr(value))
    return arr


def _albedo_mode(albedo, gbuffer, rt):
    """(mode, planes (C, H, W) float32 or None, constant rgb, texture width, height)."""
    H, W = gbuffer.shape
    if isinstance(albedo, NoiseAlbedo):
        albedo = albedo.evaluate(gbuffer, runtime=rt)
    arr = np.asarray(albedo)
    if arr.ndim == 1 or arr.ndim == 0:
        return 0, None, _rgb("albedo", arr), 1, 1
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype.kind not in "fiu":
        raise fail("albedo", "3 numbers, an (H, W, 3) array or a NoiseAlbedo", f"shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise fail("albedo", "finite values", "NaN or infinity")
    planes = np.ascontiguousarray(np.moveaxis(arr, -1, 0), np.float32)
    if arr.shape[:2] == (H, W):
        return 1, planes, np.zeros(3), 1, 1
    return 2, planes, np.zeros(3), arr.shape[1], arr.shape[0]


def shade_options(lights, albedo_mode: int, srgb: bool, shadowed: int = 0,
                  sh: bool = False) -> tuple:
    """The build options of the shade kernel (kernels/shade.cl) for ``lights`` (Light
    objects), albedo mode 0 constant | 1 per-pixel | 2 texture, and sRGB or linear output;
    ``shadowed``: bit l set, light l's term is scaled by its visibility plane; ``sh``: the
    ambient term is SH9 irradiance (image-based lighting)."""
    lights = _lights(lights)
    points = sum(1 << k for k, l in enumerate(lights) if l.kind == "point")
    opts = [f"-DCLTEX_LIGHTS={len(lights)}", f"-DCLTEX_POINT_LIGHTS={points}",
            f"-DCLTEX_ALBEDO={albedo_mode}"]
    if shadowed:
        opts.append(f"-DCLTEX_SHADOWED={int(shadowed)}")
    if sh:
        opts.append("-DCLTEX_AMBIENT_SH")
    if not srgb:
        opts.append("-DCLTEX_LINEAR_OUT")
    return tuple(opts)


def _visibility_planes(visibility, shape, count):
    """(shadowed bits, (L, H, W) float32 planes or None) of a (H, W, L) visibility."""
    if visibility is None:
        return 0, None
    v = np.asarray(visibility)
    if v.shape != shape + (count,) or v.dtype.kind not in "fiu" or not np.all(np.isfinite(v)):
        raise fail("visibility", f"finite values of shape {shape + (count,)} (one plane per light)",
                   f"shape {v.shape}")
    return (1 << count) - 1, np.ascontiguousarray(np.moveaxis(np.clip(v, 0, 1), -1, 0), np.float32)


def _shade_setup(rt, gbuffer: GBuffer, *, lights, albedo, ambient, ks, shininess, background,
                 srgb, visibility=None, irradiance=None, visibility_buffer=None):
    """Validated shading arguments: (build options, [albedo buffer, tw, th, light buffer,
    visibility buffer, float32 scalars...] for CLTEX_SHADE_PARAMS, host arrays to hold
    until the queue drains). ``visibility_buffer``: the (L, H, W) visibility planes
    already on the device (``render_light.visibility_on_device``), instead of
    ``visibility``."""
    lights = _lights(lights)
    shadowed, vis = _visibility_planes(visibility, gbuffer.shape, len(lights))
    if visibility_buffer is not None:
        if visibility is not None or visibility_buffer.size < 4 * len(lights) * gbuffer.mask.size:
            raise fail("visibility_buffer", f"a device buffer of {len(lights)} planes "
                       "(and no visibility array)", f"{visibility_buffer.size} bytes")
        shadowed = (1 << len(lights)) - 1
    ambient = _rgb("ambient", ambient)
    background = _rgb("background", background)
    ks = number("ks", ks, 0.0)
    shininess = number("shininess", shininess, 0.0)
    mode, planes, const, tw, th = _albedo_mode(albedo, gbuffer, rt)
    sh = None if irradiance is None else ibl.sh9_constants(irradiance, 1 / np.pi)
    opts = shade_options(lights, mode, srgb, shadowed, sh is not None)
    host = planes if planes is not None else np.zeros(1, np.float32)
    alb = device.host_buffer(rt, host)                                          # no copy
    packed = np.asarray([v for l in lights for v in l.packed()], np.float32).reshape(-1)
    lb = rt.to_device(np.concatenate([packed] + ([sh] if sh is not None else [])
                                     + [np.zeros(8, np.float32)] * (not lights and sh is None)))
    vb = visibility_buffer if visibility_buffer is not None else \
        rt.to_device(vis if vis is not None else np.ones(1, np.float32))
    f = np.float32
    args = [alb, np.int32(tw), np.int32(th), lb, vb, *map(f, const), *map(f, ambient), f(ks),
            f(shininess), *map(f, background)]
    return opts, args, (host, vis)


def shade_on_device(rt, gbuffer: GBuffer, dg, nrm, *, lights, albedo, ambient, ks, shininess,
                    background, srgb, out=None, visibility=None, irradiance=None,
                    visibility_buffer=None, hold: list | None = None, nrm_offset: int = 0):
    """Run the shading kernel on device buffers (``dg`` the ``device_gbuffer``, ``nrm`` the
    (3, H, W) normals from value ``nrm_offset`` on: ``dg.buf`` and ``dg.pad + 3 H W`` are
    the G-buffer's own); writes the (3, H, W) float32 colours into ``out`` (a new buffer if
    None) and returns it, the queue drained; or, with a list ``hold``, not drained: the
    host memory the kernel reads is appended to ``hold``, which the caller keeps until it
    has read ``out`` back. Validates its own arguments."""
    opts, args, host = _shade_setup(rt, gbuffer, lights=lights, albedo=albedo, ambient=ambient,
                                    ks=ks, shininess=shininess, background=background, srgb=srgb,
                                    visibility=visibility, irradiance=irradiance,
                                    visibility_buffer=visibility_buffer)
    H, W = gbuffer.shape
    if out is None:
        out = rt.empty(3 * H * W * 4)
    device.enqueue(rt, rt.kernel(_FILE, "shade", opts),
                   (dg.buf, np.int32(dg.pad), nrm, np.int32(nrm_offset), np.int32(W), np.int32(H),
                    *args, out),
                   (W, H), GROUP)
    if hold is not None:          # the host planes and every buffer the kernel reads
        hold.append((host, args))
        return out
    rt.queue.finish()                      # host (the albedo planes) held until here
    return out


def bump_shade_on_device(rt, gbuffer: GBuffer, dg, height, *, strength, scheme, filter, wrap,
                         face_viewer, out, **shading):
    """``render`` on device buffers: bump_derivs, then bump_shade (normals and shading in
    one pass) into ``out`` ((3, H, W) float32); the queue drained."""
    opts, args, host = _shade_setup(rt, gbuffer, **shading)
    # the bend compiled in or out; bump.cl's code only in this kernel's programs
    opts += ("-DCLTEX_BUMP_SHADE", f"-DCLTEX_FACE_VIEWER={int(bool(face_viewer))}")
    return run_bump_pass(rt, gbuffer, dg, height, (_FILE, "bump_shade", opts), strength=strength,
                         scheme=scheme, filter=filter, wrap=wrap, face_viewer=face_viewer,
                         extra=args, out=out)           # host (the albedo planes) held until here


def shade(gbuffer: GBuffer, normals, *, lights=(Light(),), albedo=(0.8, 0.8, 0.8),
          ambient=AMBIENT, ks: float = 0.3, shininess: float = 40.0,
          background=(0.0, 0.0, 0.0), srgb: bool = True,
          runtime: Runtime | str | None = None, planar: bool = False,
          visibility=None, irradiance=None) -> np.ndarray:
    """Shade ``gbuffer`` with (H, W, 3) unit ``normals`` (e.g. from ``perturb_normals``):
    (H, W, 3) float32, sRGB-encoded in [0, 1] (linear if ``srgb=False``); misses get
    ``background`` (taken as already encoded). C-contiguous; ``planar=True``: the view of
    (3, H, W) planes, no interleave pass (``device_layout.pixel_result``).
    ``visibility``: (H, W, L) in [0, 1], light l's term times plane l (its shadow,
    ``cltex.shadow.lookup``); None: every light unshadowed. ``irradiance``: (9, C) SH
    coefficients of an environment's radiance in the world frame (``ibl.sh_project`` /
    ``ibl.irradiance_sh9``): the ambient term becomes albedo E(n) / pi."""
    if not isinstance(gbuffer, GBuffer):
        raise fail("gbuffer", "a GBuffer", type(gbuffer).__name__)
    n = np.asarray(normals)
    if n.shape != gbuffer.shape + (3,) or not np.all(np.isfinite(n)):
        raise fail("normals", f"finite values of shape {gbuffer.shape + (3,)}", f"shape {n.shape}")
    rt = resolve(runtime)
    H, W = gbuffer.shape
    dg = device_gbuffer(rt, gbuffer)
    nrm, give = planes_on_device(rt, n)
    try:
        out, finish = pixel_result(rt, 3, (H, W), np.float32, planar=planar)
        shade_on_device(rt, gbuffer, dg, nrm, lights=lights, albedo=albedo, ambient=ambient,
                        ks=ks, shininess=shininess, background=background, srgb=srgb, out=out,
                        visibility=visibility, irradiance=irradiance)
        return finish()
    finally:
        give()


def shade_reference(gbuffer: GBuffer, normals, *, lights=(Light(),), albedo=(0.8, 0.8, 0.8),
                    ambient=AMBIENT, ks: float = 0.3, shininess: float = 40.0,
                    background=(0.0, 0.0, 0.0), srgb: bool = True, dtype=np.float64,
                    visibility=None, irradiance=None):
    """The same shading in vectorised NumPy (constant or per-pixel albedo)."""
    lights = _lights(lights)
    vis = None if visibility is None else np.asarray(visibility, dtype)
    f = lambda a: np.asarray(a, dtype)
    P, V, n = f(gbuffer.position), f(gbuffer.view_dir), f(normals)
    alb = np.broadcast_to(f(albedo), P.shape)
    if irradiance is None:
        c = alb * f(ambient)
    else:
        nn = n.reshape(-1, 3).astype(np.float64)
        nn = nn / np.maximum(np.linalg.norm(nn, axis=1, keepdims=True), 1e-300)
        nn[~np.isfinite(nn).all(1) | (np.abs(nn).sum(1) == 0)] = (0, 0, 1)   # misses
        e = ibl.sh_irradiance(irradiance, nn)
        e = np.repeat(e, 3, 1) if e.shape[1] == 1 else e[:, :3]
        c = alb * np.maximum(e, 0).reshape(n.shape).astype(dtype) / np.pi
    for li, l in enumerate(lights):
        vec, col = f(l.vector), f(l.color)
        if l.kind == "point":
            L = vec - P
            d2 = np.sum(L * L, -1, keepdims=True)
            L = L / np.sqrt(d2)
            E = col / d2
        else:
            L, E = np.broadcast_to(vec, P.shape), col
        Hh = L + V
        Hh = Hh / np.linalg.norm(Hh, axis=-1, keepdims=True)
        ndl = np.maximum(np.sum(n * L, -1, keepdims=True), 0)
        ndh = np.maximum(np.sum(n * Hh, -1, keepdims=True), 0)
        spec = np.where(ndl > 0, ks * ndh ** dtype(shininess), 0)
        if vis is not None:
            E = E * np.clip(vis[..., li, None], 0, 1)
        c = c + E * (alb * ndl + spec)
    if srgb:
        c = linear_to_srgb(c).astype(dtype)
    return np.where(gbuffer.mask[..., None] > 0.5, c, f(background))


def render(gbuffer: GBuffer, height, *, strength: float = DEFAULT_STRENGTH, scheme: str = "central",
           filter: str = "bilinear", wrap: str = "repeat", face_viewer: bool = True,
           lights=(Light(),), albedo=(0.8, 0.8, 0.8), ambient=AMBIENT,
           ks: float = 0.3, shininess: float = 40.0, background=(0.0, 0.0, 0.0),
           srgb: bool = True, runtime: Runtime | str | None = None) -> np.ndarray:
    """Bump-map and shade ``gbuffer`` in one go, buffers staying on the device:
    (H, W, 3) float32 sRGB (see ``perturb_normals`` and ``shade`` for the arguments)."""
    strength = check_bump_options(gbuffer, scheme, filter, wrap, strength)
    rt = resolve(runtime)
    H, W = gbuffer.shape
    dg = device_gbuffer(rt, gbuffer)
    out, finish = pixel_result(rt, 3, (H, W), np.float32)
    bump_shade_on_device(rt, gbuffer, dg, height, strength=strength, scheme=scheme,
                         filter=filter, wrap=wrap, face_viewer=face_viewer, out=out,
                         lights=lights, albedo=albedo, ambient=ambient, ks=ks,
                         shininess=shininess, background=background, srgb=srgb)
    return finish()


ORANGE = (0.80, 0.20, 0.012)   # linear RGB of orange peel (sRGB about (0.91, 0.48, 0.10))


def render_bump_sphere(width: int = 512, height: int | None = None, *,
                       amplitude: float = 0.005, frequency: float = 28.0, octaves: float = 3.0,
                       seed: int = 0, bump: bool = True, camera: Camera | None = None,
                       light=(-0.6, -0.9, 0.8), ks: float = 0.35, shininess: float = 60.0,
                       runtime: Runtime | str | None = None) -> np.ndarray:
    """The lecture's orange-peel sphere: (height, width, 3) float32 sRGB in [0, 1].

    The unit sphere (``sphere_gbuffer``) bumped by a solid fBm height at the world position
    (amplitude ``amplitude`` world units, ``frequency`` noise cells per unit, analytic
    derivatives, no uv seam), turned into dimples by |noise|; orange albedo; one
    directional light from ``light`` (towards the light); ``bump=False`` gives the smooth
    sphere for comparison.
    """
    amplitude = number("amplitude", amplitude)
    cam = camera if camera is not None else Camera(eye=(0.0, -3.4, 0.9), fov=38.0)
    gb = sphere_gbuffer(width, height, cam)
    noise = Noise(pattern="fbm", octaves=octaves, frequency=number("frequency", frequency, 0.0),
                  seed=seed, gain=0.45)
    src = _Dimples(NoiseHeight(noise, space="position"))
    return render(gb, src, strength=amplitude if bump else 0.0, scheme="analytic", face_viewer=True,
                  lights=(Light("directional", light, (1.7, 1.6, 1.5)),
                          Light("directional", (0.8, 0.3, -0.2), (0.25, 0.3, 0.4))),
                  albedo=ORANGE, ambient=(0.05, 0.05, 0.06), ks=ks, shininess=shininess,
                  background=(0.08, 0.08, 0.09), runtime=runtime)


class _Dimples:
    """d = -|n|^(1/2)-like pits from fBm n: here -sqrt(n^2 + eps) (smooth |n|), whose
    derivative -n n' / sqrt(n^2 + eps) follows from the analytic gradient."""

    def __init__(self, source: NoiseHeight, eps: float = 0.01):
        self.source, self.eps = source, eps

    def evaluate(self, gbuffer, runtime=None):
        d, du, dv = self.source.evaluate(gbuffer, runtime=runtime)
        r = np.sqrt(d * d + self.eps)
        return -r, -d * du / r, -d * dv / r
