"""Environment shading of G-buffers (cltex/reflect.py, kernels/reflect.cl): reflection,
refraction with total internal reflection, Schlick Fresnel, skybox, box projection, mip."""

from dataclasses import replace

import numpy as np
import pytest

from cltex import envmap as E
from cltex import envmap_reference as R
from cltex import reflect as RF
from cltex.errors import InputError
from cltex.gbuffer import Camera, GBuffer, camera_rays, sphere_gbuffer

RNG = np.random.default_rng(7)


def smooth(d):
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([0.5 + 0.3 * x + 0.1 * y * z, 0.4 + 0.2 * y - 0.1 * x * x, 0.6 + 0.25 * z * x], -1)


def smooth_cube(n=32):
    return E.EnvMap("cube", np.moveaxis(smooth(E.texel_directions("cube", n)), -1, 0))


def gbuffer_of(normals, views, positions=None, mask=None):
    """A 1 x M G-buffer holding the given normals and view directions."""
    n = np.asarray(normals, float).reshape(1, -1, 3)
    v = np.asarray(views, float).reshape(1, -1, 3)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    m = n.shape[1]
    z3 = np.zeros((1, m, 3))
    p = z3 if positions is None else np.asarray(positions, float).reshape(1, m, 3)
    return GBuffer(position=p, normal=n, p_u=z3, p_v=z3, uv=np.zeros((1, m, 2)),
                   depth=np.ones((1, m)), mask=np.ones((1, m)) if mask is None else mask,
                   view_dir=v)


def test_reflection_of_a_known_normal_and_view():
    n, v = np.array([[0, 0, 1.0]]), np.array([[1, 0, 1.0]]) / np.sqrt(2)
    np.testing.assert_allclose(R.reflect(n, v), [[-1 / np.sqrt(2), 0, 1 / np.sqrt(2)]], atol=1e-15)
    # grazing and head-on
    np.testing.assert_allclose(R.reflect([[0, 1.0, 0]], [[0, 1.0, 0]]), [[0, 1, 0]])
    env = smooth_cube()
    got = RF.reflect_shade(gbuffer_of(n, v), None, env)[0, 0]
    want = E.sample(env, np.array([[-1, 0, 1.0]]))[0]
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_snell_and_total_internal_reflection_beyond_the_critical_angle():
    ior = 1.5
    crit = np.arcsin(1 / ior)                       # 41.8 degrees
    n = np.array([[0, 0, 1.0]])
    # from outside: sin(theta_t) = sin(theta_i) / ior, never TIR
    th = np.radians(60)
    t, F, tir = R.refract(n, [[np.sin(th), 0, np.cos(th)]], ior)
    assert not tir[0]
    sin_t = np.hypot(t[0, 0], t[0, 1])
    assert sin_t == pytest.approx(np.sin(th) / ior, rel=1e-12) and t[0, 2] < 0
    assert np.linalg.norm(t[0]) == pytest.approx(1, rel=1e-12)
    # from inside (n . v < 0): TIR beyond the critical angle, refraction below it
    for deg, want_tir in ((np.degrees(crit) + 0.5, True), (75, True), (89.9, True),
                          (np.degrees(crit) - 0.5, False), (20, False)):
        th = np.radians(deg)
        v = np.array([[np.sin(th), 0, -np.cos(th)]])     # eye inside the glass
        t, F, tir = R.refract(n, v, ior)
        assert tir[0] == want_tir, deg
        if want_tir:
            assert F[0] == 1.0
            np.testing.assert_allclose(t, R.reflect(-n, v), atol=1e-15)
        else:
            assert np.hypot(t[0, 0], t[0, 1]) == pytest.approx(np.sin(th) * ior, rel=1e-12)
    # the device: under TIR the glass shows the reflection only (weight reflectivity)
    env = smooth_cube()
    th = np.radians(60)
    v = np.array([[np.sin(th), 0, -np.cos(th)]])
    got = RF.reflect_shade(gbuffer_of(n, v), None, env, ior=ior, reflectivity=0.7)[0, 0]
    np.testing.assert_allclose(got, 0.7 * E.sample(env, R.reflect(-n, v))[0], atol=1e-6)


@pytest.mark.parametrize("ior", [1.33, 1.5, 2.4])
def test_fresnel_at_normal_incidence(ior):
    f0 = ((ior - 1) / (ior + 1)) ** 2
    _, F, _ = R.refract([[0, 0, 1.0]], [[0, 0, 1.0]], ior)
    assert F[0] == pytest.approx(f0, rel=1e-12)
    # device: +Z face 1, all else 0 -> reflection (+Z) weight F, refraction (-Z) weight 0
    cube = np.zeros((1, 6, 4, 4), np.float32)
    cube[0, 4] = 1.0
    got = RF.reflect_shade(gbuffer_of([[0, 0, 1.0]], [[0, 0, 1.0]]), None, E.EnvMap("cube", cube),
                           ior=ior, filter="nearest")
    assert got[0, 0, 0] == pytest.approx(f0, abs=1e-6)
    # and from inside at normal incidence: the same F0 (cos on the less dense side is 1)
    _, F, _ = R.refract([[0, 0, 1.0]], [[0, 0, -1.0]], ior)
    assert F[0] == pytest.approx(f0, rel=1e-12)


def test_energy_in_0_1():
    m = 4000
    n = RNG.normal(size=(m, 3))
    v = RNG.normal(size=(m, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for ior in (1.1, 1.5, 2.4, 0.8):
        _, F, _ = R.refract(n, v, ior)
        f0 = ((ior - 1) / (ior + 1)) ** 2
        assert np.all((F >= f0 - 1e-15) & (F <= 1))
    one = E.EnvMap("cube", np.ones((3, 6, 4, 4), np.float32))
    g = gbuffer_of(n, v)
    for ior, refl in ((0.0, 0.8), (1.5, 1.0), (1.5, 0.6), (1.33, 0.25)):
        got = RF.reflect_shade(g, None, one, ior=ior, reflectivity=refl)
        assert np.all(got >= 0) and np.all(got <= refl + 1e-6)
        np.testing.assert_allclose(got, refl, atol=1e-6)    # weights F, 1 - F sum to 1


@pytest.mark.parametrize("ior", [0.0, 1.5])
@pytest.mark.parametrize("env", ["cube", "latlong"])
def test_sphere_gbuffer_against_the_float64_reference(ior, env):
    """Mirror / glass sphere (sphere_gbuffer, 96^2) in the sky (sun radiance 50), with a
    skybox: |device - float64 reference| <= 1e-5 (1 + |reference|) for 99.5% of the
    values, and <= 5e-4 (1e-5 of the sun's radiance) everywhere: at the sun's edge the map
    steps by up to 50 per texel, so the float32 direction (rounding ~1e-7 rad) moves the
    bilinear result by up to ~1e-4 there."""
    g = sphere_gbuffer(96)
    e = E.procedural("sky", 48, env, sun_intensity=50.0)
    kw = dict(ior=ior, reflectivity=0.9, background=Camera())
    got = RF.reflect_shade(g, None, e, **kw)
    want = RF.reflect_shade_reference(g, None, e, **kw)
    err = np.abs(got - want)
    assert np.mean(err <= 1e-5 * (1 + np.abs(want))) >= 0.995
    assert err.max() <= 5e-4, err.max()
    assert g.mask.mean() > 0.2 and (g.mask == 0).any()


def test_half_storage_shading_within_the_half_bound():
    """Mirror and glass with a half-float cube: within 2^-11 (relative) of the float64
    shading of the same cube, as each lookup is (tests/test_envmap_storage.py)."""
    g = sphere_gbuffer(32)
    env = smooth_cube()
    for kw in ({}, {"ior": 1.5}):
        got = RF.reflect_shade(g, None, env, storage="half", **kw)
        want = RF.reflect_shade_reference(g, None, env, **kw)
        assert np.all(np.abs(got - want) <= (2.0 ** -11 + 1e-5) * np.abs(want) + 1e-6)
        assert np.abs(got - RF.reflect_shade(g, None, env, **kw)).max() > 0
    with pytest.raises(InputError, match="storage: 'half' has no mip pyramids"):
        RF.reflect_shade(g, None, env, mip=True, storage="half")


def test_bumped_normals_are_used_and_checked():
    g = sphere_gbuffer(32)
    env = smooth_cube()
    tilted = g.normal + 0.3 * np.array([1.0, 0, 0]) * g.mask[..., None]
    a = RF.reflect_shade(g, tilted, env)
    b = RF.reflect_shade_reference(g, tilted, env)
    assert np.abs(a - b).max() < 1e-5
    assert np.abs(a - RF.reflect_shade(g, None, env)).max() > 0.01
    with pytest.raises(InputError, match=r"normals: expected shape \(32, 32, 3\)"):
        RF.reflect_shade(g, np.zeros((32, 31, 3)), env)
    with pytest.raises(InputError, match="reflectivity: expected a number in"):
        RF.reflect_shade(g, None, env, reflectivity=1.5)
    with pytest.raises(InputError, match="ior: expected 0"):
        RF.reflect_shade(g, None, env, ior=-1)
    with pytest.raises(InputError, match="mip: trilinear lookups need a cube"):
        RF.reflect_shade(g, None, E.procedural("sky", 8, "latlong"), mip=True)


def test_skybox_shows_the_environment_along_the_camera_rays():
    g = sphere_gbuffer(40)
    env = E.procedural("sky", 32)
    cam = Camera()
    got = RF.reflect_shade(g, None, env, background=cam)
    rays = camera_rays(cam, 40, 40)[0]
    sky = RF.skybox(env, cam, width=40, height=40)
    np.testing.assert_array_equal(sky, RF.skybox(env, rays))
    miss = g.mask == 0
    np.testing.assert_allclose(got[miss], sky[miss], rtol=1e-6, atol=1e-6)
    none = RF.reflect_shade(g, None, env)
    assert np.all(none[miss] == 0) and np.array_equal(none[~miss], got[~miss])


def wall_colour(q):
    """A smooth colour of the wall point q of the box [-1, 1]^3."""
    return np.stack([0.5 + 0.4 * np.sin(2.0 * q[:, 0] + q[:, 1]),
                     0.5 + 0.4 * np.cos(1.5 * q[:, 1] - q[:, 2]),
                     0.5 + 0.3 * np.sin(q[:, 2] + 0.5 * q[:, 0])], -1)


def test_box_projection_is_exact_away_from_the_capture_centre():
    """A room [-1, 1]^3 captured at its centre (a 64^2 cube of the wall colours seen from
    there). Points at 0.3..0.6 from the centre: the box-projected lookup reads the wall
    point the reflected ray hits, within bilinear filtering error; the infinitely distant
    lookup is off by far more (parallax)."""
    n = 64
    dirs = E.texel_directions("cube", n).reshape(-1, 3)
    q = dirs / np.abs(dirs).max(axis=1, keepdims=True)
    cube = E.EnvMap("cube", np.moveaxis(wall_colour(q).reshape(6, n, n, 3), -1, 0))
    m = 3000
    p = RNG.normal(size=(m, 3))
    p *= RNG.uniform(0.3, 0.6, (m, 1)) / np.linalg.norm(p, axis=1, keepdims=True)
    nrm = RNG.normal(size=(m, 3))
    v = RNG.normal(size=(m, 3))
    v *= np.sign(np.sum(v * nrm, axis=1, keepdims=True))     # the eye on the outer side
    g = gbuffer_of(nrm, v, positions=p)
    r = R.reflect(nrm, g.view_dir.reshape(-1, 3))
    hitq = p + R.box_project(p, r, (-1, -1, -1), (1, 1, 1), (0, 0, 0)) - p   # capture at 0
    assert np.allclose(np.abs(hitq).max(axis=1), 1.0)                         # on a wall
    exact = wall_colour(hitq)
    box = RF.reflect_shade(g, None, cube, box=RF.Box())[0]
    far = RF.reflect_shade(g, None, cube)[0]
    err = np.abs(box - exact)
    # bilinear error: mean 6e-5, 99th percentile 5e-4; the largest (9e-3) where the
    # footprint straddles a cube edge, across which the wall colour (a function of the
    # wall point) has a kink as a function of direction: about half a texel times its slope
    assert err.mean() < 2e-4 and np.percentile(err, 99) < 1e-3 and err.max() < 1.5e-2
    assert np.abs(far - exact).mean() > 100 * err.mean()      # parallax: 0.08
    # the device agrees with the float64 reference of the same lookup
    ref_box = RF.reflect_shade_reference(g, None, cube, box=RF.Box())[0]
    assert np.abs(box - ref_box).max() < 1e-5
    # an off-centre capture point is honoured
    cap = (0.2, -0.1, 0.3)
    q2 = E.texel_directions("cube", n).reshape(-1, 3)
    wall = R.box_project(np.tile(cap, (len(q2), 1)), q2, (-1, -1, -1), (1, 1, 1), (0, 0, 0))
    cube2 = E.EnvMap("cube", np.moveaxis(wall_colour(wall).reshape(6, n, n, 3), -1, 0))
    box2 = RF.reflect_shade(g, None, cube2, box=RF.Box(capture=cap))[0]
    assert np.abs(box2 - exact).mean() < 2e-4 and np.abs(box2 - exact).max() < 1.5e-2


def _unit(a):
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def mip_reference(g, env, background, ior=0.0, reflectivity=1.0):
    """float64 version of reflect_shade(..., mip=True), written from the module docstring:
    per pixel the lookup directions (reflection, and refraction for glass; on a miss the
    background ray), each one's footprint the largest chord |d - d'| to the same lookup
    of the 4 neighbour pixels (clamped at the image edges) of the same kind (hit or miss),
    then trilinear lookups (envmap_reference.sample_cube_trilinear) in the box pyramid
    of ``env`` (cube_mipmaps), mixed by reflectivity and Schlick's F."""
    h, w = g.shape
    hit = g.mask.reshape(-1) > 0.5
    bg = _unit(camera_rays(background, w, h)[0].reshape(-1, 3))
    dr, dt = bg.copy(), bg.copy()
    wr, wt = np.ones(h * w), np.zeros(h * w)
    n = _unit(g.normal.reshape(-1, 3)[hit].astype(np.float64))
    v = g.view_dir.reshape(-1, 3)[hit].astype(np.float64)
    dr[hit] = _unit(R.reflect(n, v))
    F = np.ones(len(n))
    if ior > 0:
        t, F, _ = R.refract(n, v, ior)
        dt[hit] = _unit(t)
    wr[hit], wt[hit] = reflectivity * F, reflectivity * (1 - F)
    idx = np.arange(h * w).reshape(h, w)
    ii, jj = np.mgrid[0:h, 0:w]
    out = np.zeros((h * w, env.channels))
    pyramid = R.cube_mipmaps(env.data)
    for d, weight in ((dr, wr), (dt, wt)):
        foot = np.zeros(h * w)
        for di, dj in ((0, -1), (0, 1), (-1, 0), (1, 0)):
            nb = idx[np.clip(ii + di, 0, h - 1), np.clip(jj + dj, 0, w - 1)].ravel()
            chord = np.linalg.norm(d - d[nb], axis=1)
            foot = np.maximum(foot, np.where(hit == hit[nb], chord, 0.0))
        out += weight[:, None] * R.sample_cube_trilinear(pyramid, d, foot)
    return out.reshape(h, w, env.channels)


def test_mip_shading_matches_the_float64_reference():
    """Trilinear (mip) shading of a sphere G-buffer with a skybox: mirror, glass
    (reflectivity 0.8) and glass seen from inside (total internal reflection), in a
    smooth environment with 30% texel noise (no symmetry; the noise makes the result
    depend on the level): within 5e-6 of ``mip_reference`` (measured 7e-7, hits and misses
    alike), while the single-level lookup differs by 0.16 and 0.11. A footprint so small
    that lambda is 0 everywhere gives the plain lookup bit for bit."""
    n = 64
    d = _unit(E.texel_directions("cube", n))
    L = np.moveaxis(smooth(d), -1, 0) + 0.3 * RNG.random((3, 6, n, n))
    env = E.EnvMap("cube", L.astype(np.float32))
    g = sphere_gbuffer(64)
    cam = Camera()
    plain = RF.reflect_shade(g, None, env, background=cam)
    fine = RF.reflect_shade(g, None, env, background=cam, mip=True, lod_bias=-30)
    np.testing.assert_array_equal(fine, plain)
    hit = g.mask > 0
    assert 0.3 < hit.mean() < 0.9
    # seen from inside the glass (normals turned away from the eye): total internal
    # reflection near the rim, where the refracted lookup is the reflected one
    inner = replace(g, normal=-g.normal)
    _, _, tir = R.refract(-g.normal[hit].astype(float), g.view_dir[hit].astype(float), 1.5)
    assert 0.1 < tir.mean() < 0.9
    for gb, ior, refl in ((g, 0.0, 1.0), (g, 1.5, 0.8), (inner, 1.5, 1.0)):
        got = RF.reflect_shade(gb, None, env, background=cam, mip=True, ior=ior,
                               reflectivity=refl)
        want = mip_reference(gb, env, cam, ior, refl)
        assert np.abs(got - want).max() < 5e-6, (ior, np.abs(got - want).max())
        single = RF.reflect_shade(gb, None, env, background=cam, ior=ior, reflectivity=refl)
        assert np.abs(single - want).max() > 0.05
    # near the silhouette the reflected directions spread: there the mip result is smoother
    mip = RF.reflect_shade(g, None, env, background=cam, mip=True)
    rough = lambda a: np.abs(np.diff(a, axis=1))[hit[:, 1:] & hit[:, :-1]].mean()
    assert rough(mip) < rough(plain)


@pytest.mark.parametrize("glossy", [False, True])
def test_add_on_device_against_the_float64_reflection(runtime, glossy):
    """reflect.add_on_device (the renderer's in-place mirror and glossy terms, world
    vectors turned by ENV_FROM_WORLD in the kernel) against reflect_shade_reference of the
    turned vectors: out = base keep + w env(r), w the weight, or times the table
    interpolated at n . v; misses keep base keep. 2e-5 relative to the environment."""
    from cltex import device
    from cltex.device_layout import planes_on_device
    from cltex.gbuffer_device import device_gbuffer
    from cltex.render_prepare import ENV_FROM_WORLD

    rng = np.random.default_rng(7)
    m = 4000
    n = rng.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    v = n + rng.normal(size=(m, 3)) * 0.8
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    mask = (rng.random((1, m)) > 0.1).astype(float)
    env = smooth_cube(32)
    gb = gbuffer_of(n, v, mask=mask)
    base = rng.random((3, m)).astype(np.float32)
    keep, weight = 0.3, 0.7
    table = np.linspace(1.0, 0.2, 33) ** 2 if glossy else None
    dg = device_gbuffer(runtime, gb)
    nrm, give = planes_on_device(runtime, n.astype(np.float32))
    arr, buf, finish = device.host_result(runtime, (3, m), np.float32)
    arr[:] = base
    try:
        RF.add_on_device(runtime, dg, nrm, env, buf, weight=weight, keep=keep, table=table)
        got = finish()
    finally:
        give()
    ne, ve = n @ ENV_FROM_WORLD.T, v @ ENV_FROM_WORLD.T
    ref = RF.reflect_shade_reference(gbuffer_of(ne, ve, mask=mask), ne[None], env)[0]   # (m, 3)
    w = np.full(m, weight)
    if glossy:
        w *= np.interp(np.clip(np.sum(ne * ve, axis=1), 0, 1), np.linspace(0, 1, 33), table)
    want = base.T.astype(np.float64) * keep + w[:, None] * ref * mask[0][:, None]
    np.testing.assert_allclose(got.T, want, rtol=0, atol=2e-5)
