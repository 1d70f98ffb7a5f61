"""Shadow maps (cltex/shadow.py, shadow_fit.py, kernels/shadow.cl) against closed forms.

Geometry whose shadows are known exactly: a horizontal square under a vertical sun
(its shadow is the square), a sphere under a point light (a point is shadowed iff the
segment to the light meets the sphere), and penumbra widths that follow PCSS's model.
The float64 ray-cast comparison on the default scene is tests/test_shadow_stability.py.
"""

from dataclasses import replace

import numpy as np
import pytest

from cltex import mesh as meshes
from cltex import render, render_light, shadow, shadow_fit
from cltex.camera import OrthoCamera
from cltex.errors import InputError
from cltex.mesh_primitives import plane, uv_sphere
from cltex.scene import LightSpec, Scene, ShadowSpec, default_scene, load_scene
from cltex.shade import Light, shade, shade_reference
from cltex.gbuffer import sphere_gbuffer


def _square_map(spec, height=1.0, size=256, runtime=None):
    """A unit square at z = height over the floor, seen straight down by the light."""
    sq = plane((1.0, 1.0), center=(0.0, 0.0, height))
    cam = OrthoCamera(eye=(0.0, 0.0, height + 1.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                      height=4.0)
    return shadow.build(sq, [cam], size, size, spec, light_size=np.tan(np.radians(2.0) / 2),
                        zmin=1.0, runtime=runtime)


def _floor_points(n=201, extent=1.5):
    x, y = np.meshgrid(np.linspace(-extent, extent, n), np.linspace(-extent, extent, n))
    pts = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1).astype(np.float32)
    up = np.tile(np.float32([0, 0, 1]), (len(pts), 1))
    return pts, up


@pytest.mark.parametrize("filt", ["hard", "pcf", "pcss"])
def test_square_casts_its_own_shape_under_a_vertical_sun(filt, runtime):
    """Floor points under the square are shadowed, the rest lit, except within the
    filter's reach of the edge (pcf: 2 texels of 4 / 256; pcss: the penumbra of a 2-degree
    sun from 1 unit, tan(1 deg) = 0.0175, plus its filter)."""
    spec = ShadowSpec(filter=filt)
    smap = _square_map(spec, runtime=runtime)
    pts, up = _floor_points()
    vis = shadow.lookup(smap, pts, up, runtime=runtime)
    edge = np.maximum(np.abs(pts[:, 0]), np.abs(pts[:, 1])) - 0.5   # signed distance to the square
    texel = 4.0 / 256
    reach = {"hard": 1.0 * texel, "pcf": 2.5 * texel, "pcss": 0.0175 + 3 * texel}[filt]
    inside, outside = edge < -reach, edge > reach
    assert inside.sum() > 1000 and outside.sum() > 1000
    assert vis[inside].max() == 0.0, vis[inside].max()
    assert vis[outside].min() == 1.0, vis[outside].min()
    assert np.all((vis >= 0) & (vis <= 1))


def test_pcss_penumbra_grows_with_the_distance_to_the_blocker(runtime):
    """PCSS's penumbra is (receiver - blocker) tan(a / 2) each side: from twice as high,
    the partly lit band across the edge is about twice as wide (within 30%: the band is
    measured in 0.0075-unit steps and the filter's taps add a texel)."""
    pts = np.stack([np.linspace(0.3, 0.7, 801), np.zeros(801), np.zeros(801)], 1).astype(np.float32)
    up = np.tile(np.float32([0, 0, 1]), (len(pts), 1))
    widths = []
    for h in (1.0, 2.0):
        smap = _square_map(ShadowSpec(filter="pcss"), height=h, size=1024, runtime=runtime)
        # the sun's size is given as tan(1 deg): the light_size of _square_map
        v = shadow.lookup(smap, pts, up, runtime=runtime)
        part = pts[(v > 0.05) & (v < 0.95), 0]
        widths.append(part.max() - part.min())
        want = 2 * h * np.tan(np.radians(1.0))
        assert 0.5 * want < widths[-1] < 1.6 * want, (h, widths[-1], want)
    assert 1.4 < widths[1] / widths[0] < 2.6, widths


def test_point_light_cube_matches_the_segment_test(runtime):
    """A sphere of radius 0.5 at (0, 0, 1) under a point light at (0.2, 0, 2.5): a floor
    point is shadowed iff its segment to the light meets the sphere; agreement away
    from the boundary (0.05 units of the shadow's edge), PCF on a 512 cube."""
    ball = uv_sphere(0.5, 128, 64)
    ball = meshes.Mesh(ball.vertices + [0.0, 0.0, 1.0], ball.faces, ball.uv, None, "ball")
    light = np.array([0.2, 0.0, 2.5])
    smap = shadow.build(ball, shadow.cube_cameras(light), 512, 512, ShadowSpec(filter="pcf"),
                        runtime=runtime)
    pts, up = _floor_points(161, 2.5)
    vis = shadow.lookup(smap, pts, up, runtime=runtime)
    d = light - pts.astype(np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    oc = pts - np.array([0.0, 0.0, 1.0])
    b = np.einsum("ij,ij->i", oc, d)
    miss = b * b - (np.einsum("ij,ij->i", oc, oc) - 0.25)   # > 0: the line meets the sphere
    # distance of the line from the centre, minus the radius: the margin to the edge
    margin = np.sqrt(np.maximum(np.einsum("ij,ij->i", oc, oc) - b * b, 0)) - 0.5
    shadowed = (miss > 0) & (margin < -0.05 * 0.3)
    lit = margin > 0.05 * 0.3
    assert shadowed.sum() > 200 and lit.sum() > 1000
    assert vis[shadowed].max() == 0.0
    assert vis[lit].min() == 1.0


def test_lookup_off_the_map_is_lit_and_stays_in_bounds(runtime):
    """Points far outside an orthographic map, or behind the light, read nothing out of
    bounds (the kernel clamps every fetch) and are lit."""
    smap = _square_map(ShadowSpec(), runtime=runtime)
    pts = np.float32([[100, 0, 0], [-1e6, 3e5, 0], [0, 0, 50], [0.2, 0.2, -1e4]])
    up = np.tile(np.float32([0, 0, 1]), (4, 1))
    vis = shadow.lookup(smap, pts, up, runtime=runtime)
    np.testing.assert_array_equal(vis, [1, 1, 1, 0])   # the last is under the square
    with pytest.raises(InputError, match="positions"):
        shadow.lookup(smap, np.float32([[np.nan, 0, 0]]), up[:1], runtime=runtime)


def test_shade_multiplies_each_light_by_its_visibility(runtime):
    """shade(visibility=...) equals the float64 reference with the same planes."""
    gb = sphere_gbuffer(48)
    n = gb.normal
    lights = (Light("directional", (-0.5, -0.8, 0.9), (1.2, 1.1, 1.0)),
              Light("point", (1.0, -2.0, 2.0), (3.0, 3.0, 3.0)))
    rng = np.random.default_rng(3)
    vis = rng.uniform(0, 1, gb.shape + (2,)).astype(np.float32)
    got = shade(gb, n, lights=lights, visibility=vis, runtime=runtime, srgb=False)
    want = shade_reference(gb, n, lights=lights, visibility=vis, srgb=False)
    np.testing.assert_allclose(got, want, atol=2e-5)
    with pytest.raises(InputError, match="visibility"):
        shade(gb, n, lights=lights, visibility=vis[..., :1], runtime=runtime)


def _small(scene, w=160):
    return replace(scene, camera=replace(scene.camera, width=w))


def test_default_scene_shadows_fall_under_both_spheres(runtime):
    """Each sphere (radius r, resting on the floor) casts an ellipse whose centre lies
    r / tan(elevation) from its contact point away from the light, r wide across: the
    floor beside that centre, 0.5 r across, is in shadow; the floor 1.2 units towards
    the light from the contact is lit."""
    scene = _small(default_scene(), 200)
    aux = {}
    prep = render.prepare(scene)
    render.render_scene(scene, runtime=runtime, prepared=prep, aux=aux)
    vis, obj, pos = aux["shadow"][..., 0], aux["object"], aux["gbuffer"].position
    floor = obj == 2
    light = np.asarray(prep.lights[0].vector)           # the sky's sun (no [[lights]])
    ground = light[:2] / np.linalg.norm(light[:2])
    across = np.array([-ground[1], ground[0]])       # the side the camera sees
    tan_e = light[2] / np.linalg.norm(light[:2])
    for i in (0, 1):
        c = np.asarray(scene.objects[i].translate)
        r = c[2]
        centre = c[:2] - ground * r / tan_e
        behind = floor & (np.linalg.norm(pos[..., :2] - centre - 0.5 * r * across, axis=-1) < 0.15)
        ahead = floor & (np.linalg.norm(pos[..., :2] - c[:2] - 1.2 * ground, axis=-1) < 0.25)
        assert behind.sum() >= 5 and ahead.sum() >= 5, (i, behind.sum(), ahead.sum())
        assert vis[behind].max() < 0.05, (i, vis[behind].max())
        assert vis[ahead].min() > 0.95, (i, vis[ahead].min())


def test_shadows_off_and_no_caster_give_no_map(runtime):
    """filter = "off" on every light: no map, no visibility read (the image is the
    unshadowed one); a floor alone casts on nothing: its light gets no map."""
    scene = _small(default_scene(), 96)
    off = replace(scene, environment=replace(scene.environment, sun_shadow=ShadowSpec(filter="off")))
    prep = render.prepare(off)
    aux = {}
    render.render_scene(off, runtime=runtime, prepared=prep, aux=aux)
    assert not [k for k in prep.cache if k[0] == "shadows" and prep.cache[k]]
    assert aux["shadow"].min() == 1.0
    lone = replace(scene, objects=scene.objects[2:])
    prep = render.prepare(lone)
    render.render_scene(lone, runtime=runtime, prepared=prep)
    maps = [v for k, v in prep.cache.items() if k[0] == "shadows"]
    assert maps and all(m is None for m in maps[0])


def test_map_size_follows_the_receivers_on_screen(runtime):
    """Sized by the scene: twice the camera width, about twice the texels a side (the
    texel is the receivers' median pixel size); an explicit size is kept."""
    sizes = []
    for w in (128, 256):
        scene = _small(default_scene(), w)
        prep = render.prepare(scene)
        render.render_scene(scene, runtime=runtime, prepared=prep)
        key = next(k for k in prep.cache if k[0] == "shadows" and k[2] == w)
        sizes.append(prep.cache[key][0].width)
    assert 1.6 < sizes[1] / sizes[0] < 2.4, sizes
    scene = _small(default_scene(), 128)
    fixed = replace(scene, environment=replace(scene.environment, sun_shadow=ShadowSpec(size=300)))
    prep = render.prepare(fixed)
    render.render_scene(fixed, runtime=runtime, prepared=prep)
    m = next(v for k, v in prep.cache.items() if k[0] == "shadows" and k[2] == 128)[0]
    assert max(m.width, m.height) == 300


def test_scene_file_shadow_keys(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[[lights]]\nvector = [0, 0, 1]\nshadow = { filter = "pcss", size = 512, light_size = 2.0 }\n')
    s = load_scene(f).lights[0].shadow
    assert (s.filter, s.size, s.light_size) == ("pcss", 512, 2.0)
    for body, key in [('shadow = { filter = "soft" }', "lights[0].shadow.filter"),
                      ('shadow = { size = 8 }', "lights[0].shadow.size"),
                      ('shadow = { size = 32 }', "lights[0].shadow.size"),
                      ('vector = [0, 0, 0]', "lights[0].vector"),
                      ('color = [1, -1, 1]', "lights[0].color"),
                      ('shadow = { kernel = 0 }', "lights[0].shadow.kernel"),
                      ('shadow = { bias = -1 }', "lights[0].shadow.bias"),
                      ('shadow = { blur = 1 }', "lights[0].shadow")]:
        f.write_text(f"[[lights]]\n{body}\n")
        with pytest.raises(InputError, match=f"s.toml: {key}".replace("[", r"\[").replace("]", r"\]")):
            load_scene(f)


def test_normal_along_the_light_gives_finite_visibility(runtime):
    """float32 n . L can round past 1 where the normal is the light's direction; the
    kernel clamps it (sqrt(1 - c^2) was NaN: a false shadow with "hard", NaN with "pcf").
    A map of the square from 30 random light directions per filter, floor points on the
    light's side of it with their normal exactly the light's direction: all finite and lit."""
    rng = np.random.default_rng(5)
    sq = plane((1.0, 1.0), center=(0.0, 0.0, 1.0))
    for filt in ("hard", "pcf"):
        bad = 0
        for _ in range(30):
            L = rng.normal(size=3)
            L[2] = abs(L[2]) + 0.3
            L /= np.linalg.norm(L)
            up = (0.0, 0.0, 1.0) if abs(L[2]) < 0.99 else (0.0, 1.0, 0.0)
            cam = OrthoCamera(eye=tuple(3 * L), target=(0.0, 0.0, 0.0), up=up, height=6.0)
            smap = shadow.build(sq, [cam], 128, 128, ShadowSpec(filter=filt), runtime=runtime)
            _, fwd, _, _ = cam.basis()
            n = np.tile(-fwd, (64, 1)).astype(np.float32)      # the light's direction
            g = L[:2] / np.linalg.norm(L[:2])           # towards the light: no shadow there
            pts = np.zeros((64, 3), np.float32)
            pts[:, :2] = 2.0 * g + rng.uniform(-0.2, 0.2, (64, 2))
            vis = shadow.lookup(smap, pts, n, runtime=runtime)
            bad += int(np.sum(~np.isfinite(vis) | (vis != 1.0)))
        assert bad == 0, (filt, bad)


def test_point_light_cube_all_faces_against_the_ray_cast(runtime):
    """Every face of a point light's cube: the light at (0, 0, 1.2) inside a box room of
    half size 3, a ball of radius 0.4 beside it on each axis; receivers on all six walls
    (the room's inside), PCF on 256^2 faces against the float64 ray cast
    (shadow_reference.ray_visibility) away from the shadows' edges (segments passing
    within 0.05 of a ball's surface left out)."""
    from cltex.shadow_reference import ray_visibility

    light = np.array([0.0, 0.0, 1.2])
    balls = [light + 1.3 * np.eye(3)[k // 2] * (1 - 2 * (k % 2)) for k in range(6)]
    parts = []
    for c in balls:
        b = uv_sphere(0.4, 48, 24)
        parts.append(meshes.Mesh(b.vertices + c, b.faces, b.uv, None, "ball"))
    scene = meshes.concatenate(parts)
    rng = np.random.default_rng(11)
    pts, nrm = [], []
    for k in range(6):                           # the walls, normals facing inwards
        p = rng.uniform(-2.9, 2.9, (1500, 3))
        axis, sign = k // 2, 1 - 2 * (k % 2)
        p[:, axis] = sign * 3.0 + (light[axis] if axis == 2 else 0.0)
        n = np.zeros((1500, 3))
        n[:, axis] = -sign
        pts.append(p)
        nrm.append(n)
    pts, nrm = np.vstack(pts), np.vstack(nrm)
    smap = shadow.build(scene, shadow.cube_cameras(light), 256, 256, ShadowSpec(filter="pcf"),
                        runtime=runtime)
    vis = shadow.lookup(smap, pts.astype(np.float32), nrm.astype(np.float32), runtime=runtime)
    from cltex.shade import Light as _Light
    ref = ray_visibility(scene.vertices, scene.faces, pts, _Light("point", tuple(light)))
    d = pts - light
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    clear = np.ones(len(pts), bool)
    for c in balls:
        oc = c - light
        t = d @ oc
        miss = np.sqrt(np.maximum(oc @ oc - t * t, 0))
        clear &= (np.abs(miss - 0.4) > 0.05) | (t < 0)
    assert (~ref[clear]).sum() > 300 and ref[clear].sum() > 3000
    wrong = np.abs(vis[clear] - ref[clear]) > 0.5
    assert wrong.sum() <= 0.002 * clear.sum(), (wrong.sum(), clear.sum())


def test_point_light_inside_a_closed_caster(runtime):
    """A point light inside a sphere resting on the floor: every face of the sphere is
    turned from it, so culling them all left an empty map (the floor lit around it); only
    objects the light is outside of are culled: the floor is dark, but for the contact's
    neighbourhood (0.3 units across), where the sphere is within the bias of the floor."""
    base = default_scene()
    scene = replace(base, camera=replace(base.camera, width=64),
                    environment=replace(base.environment, sun="off", lighting="none"),
                                    lights=(LightSpec(kind="point", vector=(-1.05, 0.0, 0.75), color=(2.0, 2.0, 2.0)),),
                    objects=(base.objects[0], base.objects[2]))
    aux = {}
    render.render_scene(scene, runtime=runtime, aux=aux)
    pos = aux["gbuffer"].position
    floor = (aux["object"] == 1) & (np.hypot(pos[..., 0] + 1.05, pos[..., 1]) > 0.3)
    assert floor.sum() > 500
    assert aux["shadow"][..., 0][floor].max() < 0.05


@pytest.mark.parametrize("filt", ["hard", "pcf"])
def test_lookup_in_the_device_gbuffer_equals_the_array_lookup(filt, runtime):
    """render_light.visibility_on_device (the render's lookups, reading positions and
    normals from the device G-buffer's planes) gives bit for bit what shadow.lookup gives
    for the same points as arrays, into its own plane; a light without a map is lit."""
    from cltex.gbuffer import GBuffer
    from cltex.gbuffer_device import device_gbuffer

    smap = _square_map(ShadowSpec(filter=filt), runtime=runtime)
    pts, up = _floor_points(61)
    n = len(pts)
    tilt = up + np.float32([0.3, -0.2, 0.0])
    tilt /= np.linalg.norm(tilt, axis=1, keepdims=True)
    z3 = np.zeros((1, n, 3), np.float32)
    gb = GBuffer.from_kernel(position=pts[None], normal=tilt[None], p_u=z3, p_v=z3,
                             uv=np.zeros((1, n, 2), np.float32), depth=np.zeros((1, n), np.float32),
                             view_dir=np.broadcast_to(np.float32([0, 0, 1]), (1, n, 3)).copy(),
                             mask=np.ones((1, n), np.float32))
    dg = device_gbuffer(runtime, gb)
    for closed in (False, True):
        want = shadow.lookup(smap, pts, tilt, closed=closed, runtime=runtime)
        planes, _, finish = render_light.visibility_on_device((None, smap), dg, closed=closed,
                                                              runtime=runtime)
        got = finish()
        assert got.shape[0] == 2
        assert np.all(got[0, :n] == 1.0)
        np.testing.assert_array_equal(got[1, :n], want)
        assert 0 < want.mean() < 1
