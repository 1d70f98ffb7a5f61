"""The light a render shades with: its lights' shadow maps, fitted to the view, and the
environment's light (its sun as a directional light, its diffuse irradiance, its glossy
specular).

``shadow_maps`` makes one map per light whose ``shadow.filter`` is not "off" and which has
a caster in view (``cltex.shadow_fit``), from the main view's visibility phase, kept in
the prepared scene's cache (keyed by the camera, the lights and the objects: a second
render of the same view reuses them, and so do its mirrors' captures). ``visibility``
gives the (N, L) visibility of shaded points, which ``shade.shade`` multiplies into each
light's term. ``specs`` pairs each of the prepared scene's lights with its ShadowSpec.
"""

from __future__ import annotations

import math
import threading
import time

from dataclasses import replace

import numpy as np

from . import raster, shadow, shadow_fit
from .scene import ShadowSpec

__all__ = ["specs", "shadow_maps", "shadow_depths", "CHILD_TEXELS", "visibility",
           "visibility_on_device", "environment_lighting", "glossy", "specular_factor",
           "SPECULAR_MU", "GLOSSY_MAX", "LIGHTING_SIZE"]


def specs(prep) -> tuple:
    """The ShadowSpec of each of ``prep.lights``: the scene's lights' own, the extracted
    sun's ``environment.sun_shadow`` (its light_size, if not given, the sun's measured
    angular diameter), ``ShadowSpec()`` for any other light added to ``prep.lights``."""
    given = tuple(l.shadow for l in prep.scene.lights)
    out = []
    for k, light in enumerate(prep.lights):
        if prep.sun is not None and light is prep.sun[0]:
            spec = prep.scene.environment.sun_shadow
            if spec.light_size < 0:
                spec = replace(spec, light_size=float(prep.sun[1]))
            out.append(spec)
        else:
            out.append(given[k] if k < len(given) else ShadowSpec())
    return tuple(out)


CHILD_TEXELS = 1 << 23     # maps up to this size may be drawn by cltex.render's forked child


def _plans(prep, sm, canvas, want) -> list:
    samples = shadow_fit.receiver_samples(sm.mesh, canvas.frame, canvas.obj, canvas.cameras[0],
                                          canvas.height)
    return [shadow_fit.plan(prep, sm.face_object, light, spec, samples)
            for light, spec in zip(prep.lights, want)]


def shadow_depths(prep, sm, canvas):
    """The host half of ``shadow_maps`` (NumPy only, no runtime: cltex.render's forked
    child, given ``prep.lights`` and ``prep.sun``): per light (``shadow_fit.Plan`` or None,
    its map's depth texels, or None for a map over ``CHILD_TEXELS`` that ``shadow_maps``
    then draws), for ``shadow_maps(host=)``; None when no light casts shadows or nothing
    is in view."""
    want = specs(prep)
    if not any(s.filter != "off" for s in want) or canvas.frame is None:
        return None
    out = []
    for p, light in zip(_plans(prep, sm, canvas, want), prep.lights):
        texels = 0 if p is None else p.width * p.height * len(p.cameras)
        out.append((p, None if p is None or texels > CHILD_TEXELS else shadow.depth_map(
            sm.mesh, p.cameras, p.width, p.height, faces=p.faces,
            cull=_cullable(sm, light)[sm.face_object])))
    return tuple(out)


def shadow_maps(prep, sm, canvas, *, runtime=None, timings: dict | None = None,
                host=None) -> tuple:
    """(ShadowMap or None,) per light of ``prep`` (() when no light casts shadows: the
    shading then reads no visibility) for the views of ``canvas`` (a
    ``render._Canvas``: its cameras, frame and object per pixel; the main view, or a
    mirror's six capture views) of the scene mesh ``sm`` (``render_prepare.SceneMesh``:
    closed objects' faces turned from the light are culled). ``host``: ``shadow_depths``
    of the same canvas and lights, made elsewhere (the plans and depths are used as
    they are)."""
    mesh, face_object = sm.mesh, sm.face_object
    t0 = time.perf_counter()
    if prep.env is not None:
        environment_lighting(prep)        # the sun is one of the lights
    want = specs(prep)
    if not any(s.filter != "off" for s in want):
        return ()
    if canvas.frame is None:
        return (None,) * len(prep.lights)
    key = ("shadows", canvas.cameras, canvas.width, canvas.height, prep.lights, want,
           tuple(prep.objects), tuple(id(m) for m in prep.meshes))
    got = prep.cache.get(key)
    if got is None:
        if len(canvas.cameras) == 1:        # a new view: the last view's maps go
            for k in [k for k in list(prep.cache) if k[0] == "shadows" and len(k[1]) == 1]:
                prep.cache.pop(k, None)
        if host is None or len(host) != len(prep.lights):
            host = [(p, None) for p in _plans(prep, sm, canvas, want)]
        maps = []
        for (p, depth), light, spec in zip(host, prep.lights, want):
            maps.append(None if p is None else shadow.build(
                mesh, p.cameras, p.width, p.height, spec, faces=p.faces,
                cull=_cullable(sm, light)[face_object], light_size=p.light_size, zmin=p.zmin,
                casters=p.casters, runtime=runtime, depth=depth))
        got = prep.cache[key] = tuple(maps)
    _add_time(timings, "shadows", time.perf_counter() - t0)
    return got


_LOCK = threading.Lock()       # timings from two threads; one glossy level made once


def _add_time(timings, name: str, seconds: float) -> None:
    if timings is not None:
        with _LOCK:
            timings[name] = timings.get(name, 0.0) + seconds


def _cullable(sm, light) -> np.ndarray:
    """(objects,) bool: the closed objects whose faces turned from ``light`` may be culled
    from its map: all of them for a directional light; for a point light those whose
    bounding box it is outside (from inside, every face is turned away)."""
    if light.kind == "directional":
        return sm.closed
    return sm.closed_outside(light.vector, raster.near_distance(sm.mesh))


def visibility(maps, positions, normals, *, closed: bool = False, runtime=None):
    """(N, L) float32 visibility of world ``positions`` with ``normals`` (N, 3) from each
    light's map (1 where a light has none: no caster in view), or None for ``maps`` ()
    (no light casts shadows). ``closed``: see ``shadow.lookup``."""
    if not maps:
        return None
    out = np.ones((len(positions), len(maps)), np.float32)
    for l, m in enumerate(maps):
        if m is not None:
            out[:, l] = shadow.lookup(m, positions, normals, closed=closed, runtime=runtime)
    return out


def visibility_on_device(maps, dg, *, closed: bool = False, runtime=None):
    """``visibility`` of the pixels of the device G-buffer ``dg`` as (L, N) planes on the
    device: (host view of the planes, valid once the queue has drained; the buffer, for
    ``shade.shade_on_device(visibility_buffer=)``), or None for ``maps`` ()."""
    if not maps:
        return None
    import pyopencl as cl

    from . import device
    from .runtime import resolve

    rt = resolve(runtime)
    n = dg.npix
    planes, buf, finish = device.host_result(rt, (len(maps), max(n, 1)), np.float32)
    for l, m in enumerate(maps):
        if m is None:                        # no caster in view: lit
            cl.enqueue_fill_buffer(rt.queue, buf, np.float32(1), 4 * l * n, 4 * n)
        else:
            shadow.lookup_on_device(rt, m, dg, buf, l, closed=closed)
    return planes[:, :n], buf, finish


# Image-based lighting ------------------------------------------------------------------
GLOSSY_MAX = 8        # face size of the largest prefiltered glossy level (the lighting
                      # cube has its sun taken out: what remains is smooth)
LIGHTING_SIZE = 64    # the cube the environment lights from (sun, SH9, glossy levels)


def _block_mean(cube, size: int):
    """The cube ``cube`` reduced to faces of ``size`` by the mean of each k x k block
    (k = N / size, a power of two): radiance averaged, so a small bright sun keeps its
    energy (a point-sampled resize could miss it)."""
    from .envmap import EnvMap

    n, c = cube.size, cube.channels
    k = max(n // size, 1)
    if k == 1:
        return cube
    # the k^2 strided sub-grids added (a mean over two strided axes of a 6-d view is
    # several times slower in NumPy), float32 as the mean was
    d = np.asarray(cube.data, np.float32)
    acc = np.zeros((c, 6, n // k, n // k), np.float32)
    for a in range(k):
        for b in range(k):
            acc += d[:, :, a::k, b::k]
    acc *= np.float32(1.0 / (k * k))
    return EnvMap("cube", acc)


def _lighting_sources(env, extract: bool, runtime=None):
    """(ibl.Sun or None, the LIGHTING_SIZE cube that lights): another projection is first
    resampled to a cube of 4 LIGHTING_SIZE (``envmap.to_cube``, supersampled: a small sun
    keeps its energy, StinsonBeach's within 0.3%), a cube is block-averaged to
    LIGHTING_SIZE, then its sun is extracted (StinsonBeach's within 0.25 degree of the
    full-resolution lat-long's)."""
    from . import ibl
    from .envmap import to_cube
    from .render_prepare import ENV_FROM_WORLD

    if env.projection != "cube":
        env = to_cube(env, 4 * LIGHTING_SIZE, runtime=runtime)
    small = _block_mean(env, min(LIGHTING_SIZE, env.size))
    return ibl.extract_sun(small, ENV_FROM_WORLD) if extract else (None, small)


def environment_lighting(prep, timings: dict | None = None, runtime=None) -> None:
    """Image-based lighting of ``prep`` once ``prep.env`` exists, per ``[environment]``:

    * sun = "extract": the environment's sun (``ibl.extract_sun``) becomes a directional
      ``Light`` of colour E / pi (E the irradiance its disc gives) appended to
      ``prep.lights`` (``prep.sun`` = (light, its angular diameter in degrees)), casting
      ``environment.sun_shadow``; the rest of the environment lights. No sun found and
      the scene has no [[lights]]: a default ``LightSpec`` light stands in;
    * lighting = "ibl": ``prep.irradiance``, the SH9 coefficients (world frame) of that
      environment's diffuse light (``ibl.irradiance_sh9``), which the shading uses as
      its ambient term, and ``prep.lighting_env`` the environment its glossy specular
      reads (``glossy``); "none": neither (a constant ambient).

    Idempotent (a second render of ``prep`` changes nothing); what it computes is kept in
    ``prep.cache`` by the environment's identity. ``timings["lighting"]`` gets the time
    it took when it computed anything."""
    from . import ibl
    from .render_prepare import ENV_FROM_WORLD
    from .scene import LightSpec
    from .shade import Light
    from .shadow_fit import DEFAULT_SUN_DEGREES

    spec = prep.scene.environment
    key = ("lighting", id(prep.env), spec.lighting, spec.sun)
    got = prep.cache.get(key)
    if got is None:
        t0 = time.perf_counter()
        sun = None
        if spec.sun == "off" and spec.lighting == "none":
            found, rest = None, prep.env        # nothing lights from the environment
        else:
            found, rest = _lighting_sources(prep.env, spec.sun == "extract", runtime)
        if spec.sun == "extract":
            if found is not None:    # a light's colour is irradiance / pi (shade.Light)
                color = tuple(float(c) / math.pi for c in found.color[:3])
                sun = (Light("directional", found.direction, color), found.angular_diameter)
            elif not prep.scene.lights:       # no sun, no lights: the one default light
                d = LightSpec()
                sun = (Light(d.kind, d.vector, d.color), DEFAULT_SUN_DEGREES)
        coefs = ibl.irradiance_sh9(rest, ENV_FROM_WORLD) if spec.lighting == "ibl" else None
        got = prep.cache[key] = (sun, rest, coefs)
        _add_time(timings, "lighting", time.perf_counter() - t0)
    sun, rest, coefs = got
    old = prep.sun[0] if prep.sun else None
    lights = tuple(l for l in prep.lights if l is not old)
    prep.sun = sun
    prep.lights = lights + ((sun[0],) if sun else ())
    prep.irradiance = coefs
    prep.lighting_env = rest if coefs is not None else None


SPECULAR_MU = np.linspace(0.0, 1.0, 33)   # n . v of specular_factor's table


def specular_factor(shininess: float, mu) -> np.ndarray:
    """(1 / pi) times the integral over the hemisphere of directions w (n . w > 0) of
    Blinn-Phong's (n . h)^s, h = normalize(v + w), for n . v = ``mu`` (an array): the
    specular light an environment of radiance 1 gives (every direction a light of colour
    dw / pi, shade.Light's convention). Integrated over h around n, where the lobe is:
    dw = 4 (v . h) dh, h up to the angle where cos^s falls under 1e-6, 96 x 192 nodes
    (midpoint rule). About 8 / (s + 4) at mu = 1, falling towards grazing views."""
    s = max(float(shininess), 0.0)
    mu = np.clip(np.asarray(mu, np.float64), 0.0, 1.0)
    top = math.pi / 2 if s < 1e-3 else min(math.pi / 2, math.acos(1e-6 ** (1.0 / s)))
    nt, nphi = 96, 192
    th = (np.arange(nt) + 0.5) / nt * top
    ph = (np.arange(nphi) + 0.5) / nphi * 2 * math.pi
    st, ct = np.sin(th)[:, None], np.cos(th)[:, None]
    hx, hy, hz = st * np.cos(ph)[None], st * np.sin(ph)[None], np.broadcast_to(ct, (nt, nphi))
    dh = (st * (top / nt) * (2 * math.pi / nphi))          # solid angle of each h node
    lobe = ct ** s * dh
    out = np.empty(mu.shape)
    for k, m in np.ndenumerate(mu):
        vx = math.sqrt(max(1.0 - m * m, 0.0))
        vh = hx * vx + hz * m                               # v = (vx, 0, m)
        wz = 2 * vh * hz - m                                # n . w, w the reflection of v
        out[k] = float(np.sum(np.where((vh > 0) & (wz > 0), 4 * vh * lobe, 0.0))) / math.pi
    return out


def glossy(prep, shininess: float, *, runtime=None, timings: dict | None = None):
    """(EnvMap, table): the environment's specular light for a Blinn-Phong exponent s:
    ``np.interp(n . v, SPECULAR_MU, table)`` x the cube looked up along the reflected ray
    (times the material's ks). The energy is exact (``specular_factor``: the integral of
    the kernel's own (n . h)^s over the environment's directions, per view angle: at
    grazing views it falls, at s = 120 and 80 degrees to 1/6 of its value head-on); its
    distribution is approximated by a Phong lobe (r . w)^e around the reflected ray with
    e = s / 4 (Blinn-Phong's half-vector lobe seen head-on): the cube is the lobe-weighted
    mean of the environment (``envmap_reference.phong_prefilter``, normalised), of face
    size sqrt(s) rounded up to a power of two (a texel per lobe width, at most
    ``GLOSSY_MAX``), convolved in float64 on the host (at most 384 x 384 texel pairs, a
    few ms) from the lighting cube averaged to that size. Cached per environment and
    exponent; made once when two threads ask together."""
    from . import envmap_reference as ref
    from .envmap import EnvMap

    env = prep.lighting_env
    s = max(float(shininess), 0.0)
    n = int(min(GLOSSY_MAX, env.size, 2 ** max(math.ceil(math.log2(max(math.sqrt(s), 1.0))), 0)))
    key = ("glossy", id(env), n, s)
    got = prep.cache.get(key)
    if got is None:
        with _GLOSSY_LOCK:
            got = prep.cache.get(key)
            if got is None:
                t0 = time.perf_counter()
                data = ref.phong_prefilter(_block_mean(env, n).data, s / 4, n).astype(np.float32)
                got = prep.cache[key] = (EnvMap("cube", data), specular_factor(s, SPECULAR_MU))
                _add_time(timings, "lighting", time.perf_counter() - t0)
    return got


_GLOSSY_LOCK = threading.Lock()
