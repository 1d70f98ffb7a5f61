"""The light a render shades with (cltex/render_light.py): image-based lighting and the
environment's sun in whole renders, against closed forms and properties.

* White furnace: a white Lambertian sphere inside a uniform environment of radiance L
  reflects exactly L (albedo E / pi with E = pi L), so it vanishes into the background.
* A linear environment L(w) = a + b . w gives E(n) = pi a + (2 pi / 3) b . n exactly for
  SH9 (Ramamoorthi and Hanrahan), so the sphere's shading is known per pixel.
* The sky's sun is found where the sky puts it, as a light of colour E / pi.
* Scene files turn shadows and IBL off; --timings reports their costs.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cltex import envmap, render, render_light
from cltex.color import srgb_to_linear
from cltex.scene import (CameraSpec, EnvironmentSpec, LightSpec, MaterialSpec, ObjectSpec, Scene,
                         ShadowSpec, default_scene, load_scene)


def _sphere_in(tmp_path, data, **env):
    """A white diffuse sphere (no specular) seen in an environment given as a cube."""
    f = tmp_path / "env.npy"
    np.save(f, envmap.to_layout(envmap.EnvMap("cube", np.asarray(data, np.float32)), "hcross"))
    mat = MaterialSpec(albedo=(1.0, 1.0, 1.0), specular=0.0)
    return Scene(camera=CameraSpec(eye=(0.0, -4.0, 0.0), target=(0, 0, 0), fov=30, width=64),
                 environment=EnvironmentSpec(kind="file", file=str(f), size=32, **env),
                 materials={"m": mat}, objects=(ObjectSpec(mesh="sphere", material="m"),))


def test_white_furnace(tmp_path, runtime):
    """Uniform radiance 0.4 (no sun: the default light stands in only without one; here
    lights = () and sun = "off"): every sphere pixel is 0.4 in linear light, to float32
    rounding of nine SH terms (1e-5), and the background too."""
    scene = replace(_sphere_in(tmp_path, np.full((3, 6, 32, 32), 0.4), sun="off"), lights=())
    aux = {}
    img = render.render_scene(scene, runtime=runtime, aux=aux)
    lin = srgb_to_linear(img.astype(np.float64))
    hit = aux["gbuffer"].mask > 0.5
    assert hit.mean() > 0.2
    np.testing.assert_allclose(lin[hit], 0.4, atol=1e-5)
    np.testing.assert_allclose(lin[~hit], 0.4, atol=1e-5)


def test_linear_environment_exact(tmp_path, runtime):
    """L(w) = 0.5 + 0.3 w_y (environment frame, +Y = world +Z up): E(n) = pi 0.5 +
    (2 pi / 3) 0.3 n_z, so a white sphere shows 0.5 + 0.2 n_z at its normal (n from
    the G-buffer); the cube's quadrature holds it to 2e-3 at 32^2 faces."""
    d = envmap.texel_directions("cube", 32)
    data = np.repeat((0.5 + 0.3 * d[..., 1])[None], 3, 0)
    scene = replace(_sphere_in(tmp_path, data, sun="off"), lights=())
    aux = {}
    img = render.render_scene(scene, runtime=runtime, aux=aux)
    lin = srgb_to_linear(img.astype(np.float64))
    gb = aux["gbuffer"]
    hit = gb.mask > 0.5
    want = 0.5 + 0.2 * aux["normals"][..., 2]
    assert np.abs(lin[hit] - want[hit][:, None]).max() < 2e-3


def test_sky_sun_is_the_light(runtime):
    """The default scene has no [[lights]]: its one light is the sky's sun, in the
    direction the sky puts it (SUN_DIRECTION, world = ENV_FROM_WORLD.T env) within 0.5
    degree, of colour SUN_INTENSITY x the disc's solid angle x (1, 0.95, 0.85) / pi
    (5%), casting the sun_shadow (PCF) with its measured angular diameter."""
    scene = replace(default_scene(), camera=replace(default_scene().camera, width=64))
    prep = render.prepare(scene)
    render.render_scene(scene, runtime=runtime, prepared=prep)
    assert len(prep.lights) == 1 and prep.sun is not None and prep.lights[0] is prep.sun[0]
    light = prep.lights[0]
    want = render.ENV_FROM_WORLD.T @ (np.array(envmap.SUN_DIRECTION) / np.linalg.norm(envmap.SUN_DIRECTION))
    assert np.degrees(np.arccos(np.clip(np.dot(light.vector, want), -1, 1))) < 0.5
    disc = 2 * np.pi * (1 - np.cos(np.radians(3.0)))     # the 3-degree disc, +-0.5 deg edge
    np.testing.assert_allclose(light.color, envmap.SUN_INTENSITY * disc * np.array([1, .95, .85]) / np.pi,
                               rtol=0.05)
    spec = render_light.specs(prep)[0]
    assert spec.filter == "pcf" and 5 < spec.light_size < 7
    assert prep.irradiance is not None and prep.irradiance.shape == (9, 3)


def test_shadows_and_ibl_off_in_a_scene_file(tmp_path, runtime):
    """lighting = "none" and the sun's filter "off": no irradiance, no map, and the
    floor's shading is albedo x (0.03 + the sun's term) as before IBL."""
    f = tmp_path / "s.toml"
    f.write_text('[camera]\nwidth = 64\n[environment]\nlighting = "none"\n'
                 'sun_shadow = { filter = "off" }\n')
    scene = load_scene(f)
    prep = render.prepare(scene)
    aux = {}
    render.render_scene(scene, runtime=runtime, prepared=prep, aux=aux)
    assert prep.irradiance is None and prep.lighting_env is None
    assert aux["shadow"].min() == 1.0
    assert not any(k[0] == "shadows" and v for k, v in prep.cache.items())
    on = replace(scene, environment=replace(scene.environment, lighting="ibl",
                                            sun_shadow=ShadowSpec()))
    prep2 = render.prepare(on)
    aux2 = {}
    render.render_scene(on, runtime=runtime, prepared=prep2, aux=aux2)
    assert prep2.irradiance is not None and aux2["shadow"].min() < 0.05


def test_environment_without_a_sun_gets_the_default_light(runtime):
    """The room has no sun: a scene without [[lights]] is lit by one default LightSpec;
    with lights given, none is added."""
    base = replace(default_scene(), camera=replace(default_scene().camera, width=48),
                   environment=EnvironmentSpec(kind="room", size=32))
    prep = render.prepare(base)
    render.render_scene(base, runtime=runtime, prepared=prep)
    d = LightSpec()
    assert len(prep.lights) == 1
    np.testing.assert_allclose(prep.lights[0].color, d.color)
    lit = replace(base, lights=(LightSpec(vector=(0, 0, 1)),))
    prep = render.prepare(lit)
    render.render_scene(lit, runtime=runtime, prepared=prep)
    assert len(prep.lights) == 1 and prep.lights[0].vector == (0.0, 0.0, 1.0)


def test_second_render_reuses_the_lighting(runtime):
    """environment_lighting is idempotent: a second render of one prepared scene keeps
    one sun (not two) and the same cached irradiance."""
    scene = replace(default_scene(), camera=replace(default_scene().camera, width=48))
    prep = render.prepare(scene)
    render.render_scene(scene, runtime=runtime, prepared=prep)
    first = (prep.lights, prep.irradiance)
    render.render_scene(scene, runtime=runtime, prepared=prep)
    assert prep.lights == first[0] and len(prep.lights) == 1
    assert prep.irradiance is first[1]


def test_specular_factor_against_monte_carlo():
    """render_light.specular_factor (midpoint rule over the half vector) against a Monte
    Carlo estimate over the hemisphere of w (2e6 uniform directions, seeded): (2 pi / pi)
    mean((n . h)^s), within 3% (the estimate's own error at s = 120: ~1%); and near
    8 / (s + 4) head-on (15%), falling at grazing views."""
    rng = np.random.default_rng(7)
    u = rng.random((2_000_000, 2))
    z = u[:, 0]
    r = np.sqrt(1 - z * z)
    w = np.stack([r * np.cos(2 * np.pi * u[:, 1]), r * np.sin(2 * np.pi * u[:, 1]), z], 1)
    for s, mu in ((10.0, 1.0), (40.0, 0.5), (120.0, 0.17)):
        v = np.array([np.sqrt(1 - mu * mu), 0.0, mu])
        h = w + v
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        mc = 2 * np.mean(h[:, 2] ** s)
        got = render_light.specular_factor(s, [mu])[0]
        assert abs(got / mc - 1) < 0.03, (s, mu, got, mc)
    for s in (10.0, 40.0, 120.0):
        f = render_light.specular_factor(s, [1.0, 0.5, 0.17])
        assert abs(f[0] / (8 / (s + 4)) - 1) < 0.15 and f[0] > f[1] > f[2]


def test_glossy_specular_of_a_uniform_environment(tmp_path, runtime):
    """A black sphere with ks = 1, s = 40 and no lights in a uniform environment of
    radiance 0.5: every pixel shows 0.5 x specular_factor(40, n . v) (the prefiltered
    cube of a uniform environment is uniform), within 1% + 2e-4."""
    scene = replace(_sphere_in(tmp_path, np.full((3, 6, 32, 32), 0.5), sun="off"), lights=(),
                    materials={"m": MaterialSpec(albedo=(0.0, 0.0, 0.0), specular=1.0, shininess=40.0)})
    aux = {}
    img = render.render_scene(scene, runtime=runtime, aux=aux)
    lin = srgb_to_linear(img.astype(np.float64))
    hit = aux["gbuffer"].mask > 0.5
    mu = np.sum(aux["normals"] * aux["gbuffer"].view_dir, -1)[hit]
    want = 0.5 * render_light.specular_factor(40.0, mu)
    assert np.all(np.abs(lin[hit] - want[:, None]) <= 0.01 * want[:, None] + 2e-4)


def test_timings_report_shadows_and_lighting(runtime):
    scene = replace(default_scene(), camera=replace(default_scene().camera, width=48))
    tm = {}
    render.render_scene(scene, runtime=runtime, timings=tm)
    assert tm["shadows"] > 0 and tm["lighting"] > 0


_BPY = "/work/bpy-venv/lib/python3.11/site-packages/bpy/lib/usd/hdx/resources/textures/StinsonBeach.hdr"
_PROBE = next((p for p in (Path(__file__).parent.parent / "examples" / "StinsonBeach.hdr", Path(_BPY))
               if p.is_file()), None)


@pytest.mark.skipif(_PROBE is None, reason="StinsonBeach.hdr (in the bpy wheel) not here")
def test_probe_scene_light_agrees_with_its_mirror(runtime):
    """examples/probe.toml with the real probe: the extracted sun is what the mirror
    shows (the chrome sphere's brightest pixel within 2 pixels of where the reflected ray
    meets the sun's direction) and what casts the shadow (the floor 0.6 units from the
    orange's contact away from the sun is dark; 1.1 units across from there, past the
    shadow's half width r = 0.75 and its penumbra, lit)."""
    scene = load_scene(Path(__file__).parent.parent / "examples" / "probe.toml")
    scene = replace(scene, camera=replace(scene.camera, width=200),
                    environment=replace(scene.environment, file=str(_PROBE)))
    prep = render.prepare(scene)
    aux = {}
    img = render.render_scene(scene, runtime=runtime, prepared=prep, aux=aux)
    assert prep.sun is not None
    sun = np.asarray(prep.sun[0].vector)
    gb, obj = aux["gbuffer"], aux["object"]
    chrome = obj == 1
    n, v = aux["normals"][chrome], gb.view_dir[chrome]
    r = 2 * np.sum(n * v, -1, keepdims=True) * n - v
    ys, xs = np.nonzero(chrome)
    k, b = np.argmax(r @ sun), np.argmax(img[chrome].sum(-1))
    assert np.hypot(xs[k] - xs[b], ys[k] - ys[b]) <= 2, ((xs[k], ys[k]), (xs[b], ys[b]))
    vis, pos = aux["shadow"][..., 0], gb.position
    floor = obj == 2
    c = np.asarray(scene.objects[0].translate)[:2]
    g = sun[:2] / np.linalg.norm(sun[:2])
    away = floor & (np.linalg.norm(pos[..., :2] - (c - 0.6 * g), axis=-1) < 0.15)
    side = [floor & (np.linalg.norm(pos[..., :2] - (c - 0.6 * g + k * 1.1 * np.array([-g[1], g[0]])),
                                    axis=-1) < 0.2) for k in (1, -1)]
    past = max(side, key=np.sum)                      # the side the camera sees more of
    assert away.sum() >= 3 and past.sum() >= 3, (away.sum(), past.sum())
    assert vis[away].max() < 0.1 and vis[past].min() > 0.9
