"""Image-based lighting (cltex/ibl.py): SH projection and irradiance against closed forms
(constant, linear and single-band environments), the exact convolution, the frame, the
SH9 kernel against float64, the sun's extraction, and bad input.

Normal grids are Fibonacci spheres; relative errors are max |E - E_ref| / E_ref over the
grid and the channels."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cltex import envmap as E
from cltex import ibl
from cltex.errors import InputError
from cltex.ibl_reference import sh_basis, texel_nodes
from cltex.render import ENV_FROM_WORLD

BPY = Path("/work/bpy-venv/lib/python3.11/site-packages/bpy")
STINSON = BPY / "lib/usd/hdx/resources/textures/StinsonBeach.hdr"


def fibonacci(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    p = np.pi * (1 + 5 ** 0.5) * i
    return np.stack([r * np.cos(p), r * np.sin(p), z], 1)


def rel(a, b) -> float:
    return float(np.max(np.abs(a - b) / np.abs(b)))


def env_of(func, projection="cube", size=32, frame=np.eye(3)):
    """An EnvMap whose texel at env direction d holds func(w), w = frame.T d the world one."""
    d = E.texel_directions(projection, size)
    vals = func(d.reshape(-1, 3) @ frame)
    return E.EnvMap(projection, np.moveaxis(vals.reshape(d.shape[:-1] + (-1,)), -1, 0))


def sh9_error(env, normals, frame=ENV_FROM_WORLD) -> float:
    ref = ibl.irradiance_reference(env, normals, frame)
    sh = np.maximum(ibl.sh_irradiance(ibl.sh_project(env, 2, frame), normals), 0)
    return rel(sh, ref)


NORMALS = fibonacci(300)
L_CONST = np.array([0.7, 1.3, 2.0], np.float32).astype(np.float64)   # as stored


# Closed forms --------------------------------------------------------------------------
@pytest.mark.parametrize("projection,size", [("cube", 32), ("latlong", 64)])
def test_constant_environment(projection, size):
    """L constant: L_00 = sqrt(4 pi) L (the solid angles sum to 4 pi to rounding: 1e-12),
    the other coefficients 0 up to the texel-centre quadrature of Y_lm (measured 4.6e-4
    of L_00 at order 4 on the 32^2 cube, 3e-4 on the 64 x 128 lat-long; tolerance 1e-3);
    E = pi L for SH (2e-4), the reference and the cube (5e-4; measured 1.8e-4)."""
    shape = (3, 6, size, size) if projection == "cube" else (3, size, 2 * size)
    env = E.EnvMap(projection, np.broadcast_to(L_CONST.reshape((3,) + (1,) * (len(shape) - 1)), shape))
    c = ibl.sh_project(env, 4, ENV_FROM_WORLD)
    assert np.allclose(c[0], math.sqrt(4 * math.pi) * L_CONST, rtol=1e-12)
    assert np.abs(c[1:]).max() < 1e-3 * np.abs(c[0]).max()
    pil = math.pi * L_CONST
    assert rel(ibl.sh_irradiance(c, NORMALS), pil) < 2e-4
    assert rel(ibl.sh_irradiance(c[:1], NORMALS), pil) < 1e-12          # order 0
    assert rel(ibl.irradiance_reference(env, NORMALS, ENV_FROM_WORLD), pil) < 5e-4
    cube = ibl.irradiance_cube(env, 8, ENV_FROM_WORLD)
    assert rel(cube.data.reshape(3, -1).T, pil) < 5e-4


@pytest.mark.parametrize("projection,order", [("cube", 1), ("cube", 2), ("latlong", 1), ("latlong", 4)])
def test_linear_environment(projection, order):
    """L(w) = a + b . w in the world frame gives E = pi a + (2 pi / 3) b . n exactly for
    order >= 1; the texels hold L at their centres, so the error is the quadrature's at
    32^2 per face (measured 3e-4 at most; tolerance 1e-3)."""
    a = np.array([1.0, 0.8, 1.5])
    b = np.array([[0.3, -0.2, 0.5], [0.1, 0.4, -0.3], [-0.6, 0.2, 0.2]])   # rows: channels
    env = env_of(lambda w: a + w @ b.T, projection, 32, ENV_FROM_WORLD)
    want = math.pi * a + (2 * math.pi / 3) * NORMALS @ b.T
    c = ibl.sh_project(env, order, ENV_FROM_WORLD)
    assert rel(ibl.sh_irradiance(c, NORMALS), want) < 1e-3
    assert rel(ibl.irradiance_reference(env, NORMALS, ENV_FROM_WORLD), want) < 1e-3
    if order > 1:        # no l >= 2 content, to the quadrature (measured 1.2e-3 of L_00)
        assert np.abs(c[4:]).max() < 3e-3 * np.abs(c[:4]).max()


@pytest.mark.parametrize("l", [2, 3, 4, 6])
def test_cosine_lobe_of_one_band(l):
    """Funk-Hecke: an environment equal to Y_lm has irradiance A_l Y_lm(n), A_l the
    closed form of Ramamoorthi-Hanrahan eq. 8 (A_2 = pi/4, A_3 = 0, A_4 = -pi/24); checked
    through the SH path and against the direct convolution (independent of A_l; 64^2 per
    face: quadrature error under 2e-4 of max |Y|)."""
    idx = l * l + l + 1                               # m = 1
    env = env_of(lambda w: sh_basis(l, w)[idx][:, None], "cube", 64)
    want = ibl.cosine_lobe(l) * sh_basis(l, NORMALS)[idx]
    assert ibl.cosine_lobe(2) == pytest.approx(math.pi / 4) and ibl.cosine_lobe(4) == pytest.approx(-math.pi / 24)
    got_sh = ibl.sh_irradiance(ibl.sh_project(env, l), NORMALS)[:, 0]
    got_ref = ibl.irradiance_reference(env, NORMALS)[:, 0]
    scale = math.pi * np.abs(sh_basis(l, NORMALS)[idx]).max()
    assert np.abs(got_sh - want).max() < 2e-4 * scale
    assert np.abs(got_ref - want).max() < 2e-4 * scale


def test_basis_orthonormal():
    """sum over a 64^2 cube's texels of Y_i Y_j dOmega = delta_ij to 2e-4 (quadrature)."""
    d, om, _ = texel_nodes(E.procedural("sky", 64, sun_intensity=0.0))
    B = sh_basis(4, d)
    assert np.abs((B * om) @ B.T - np.eye(25)).max() < 2e-4


# SH9 accuracy and where it fails ---------------------------------------------------------
def test_sh9_smooth_probe_within_3_percent():
    """The issue's done-line: on the sunless procedural sky SH9 is within 3% of the
    integrated reference (measured 2.6% at 64^2), and the bright default sun
    (SUN_INTENSITY 450) takes it far past (80%)."""
    assert sh9_error(E.procedural("sky", 64, sun_intensity=0.0), NORMALS) < 0.03
    assert sh9_error(E.procedural("sky", 64), NORMALS) > 0.05


def test_sh9_sun_crossing():
    """The stability point: SH9's max error crosses 3% between sun_intensity 12 and 15 on
    the procedural sky (64^2 cube, the sky of SKY_ZENITH / SKY_HORIZON; measured 2.7% at
    12, 3.3% at 15, crossing at 13.5; bench/RESULTS_ibl.md has the sweep against the sun's
    share of the energy)."""
    assert sh9_error(E.procedural("sky", 64, sun_intensity=12.0), NORMALS) < 0.03
    assert sh9_error(E.procedural("sky", 64, sun_intensity=15.0), NORMALS) > 0.03


def test_extract_sun_restores_sh9():
    """With the sun 19% of the probe's energy (sun_intensity 50, 128^2 cube), SH9 misses
    by 11%; extracting the sun first and adding it as a directional light brings it back
    within 3% (measured 2.6%, the sunless sky's own error)."""
    env = E.procedural("sky", 128, sun_intensity=50.0)
    assert sh9_error(env, NORMALS) > 0.1
    sun, rest = ibl.extract_sun(env, ENV_FROM_WORLD)
    ref = ibl.irradiance_reference(env, NORMALS, ENV_FROM_WORLD)
    light = np.maximum(NORMALS @ np.array(sun.direction), 0)[:, None] * np.array(sun.color)
    sh = np.maximum(ibl.sh_irradiance(ibl.sh_project(rest, 2, ENV_FROM_WORLD), NORMALS), 0) + light
    assert rel(sh, ref) < 0.03


def test_higher_order_helps_on_sun():
    """With the default sun, more bands lower the error (order 2 > 4 > 8, mean relative)."""
    env = E.procedural("sky", 64)
    ref = ibl.irradiance_reference(env, NORMALS, ENV_FROM_WORLD)
    errs = [np.mean(np.abs(ibl.sh_irradiance(ibl.sh_project(env, o, ENV_FROM_WORLD), NORMALS) - ref) / ref)
            for o in (2, 4, 8)]
    assert errs[0] > errs[1] > errs[2]


# The frame ------------------------------------------------------------------------------
def test_frame_equals_rotated_environment():
    """sh_project(env, frame=F) = sh_project(env') with env'(d) = env(F d): F is a signed
    axis permutation, which maps the cube's texel set onto itself, so equal to rounding
    (1e-12 of the largest coefficient); likewise the reference and the cube."""
    F = ENV_FROM_WORLD
    sky = lambda d: E.sky_radiance(d, sun_intensity=5.0)     # noqa: E731
    env = env_of(sky, "cube", 32)
    env_rot = env_of(lambda w: sky(w @ F.T), "cube", 32)      # env'(w) = env(F w)
    c1, c2 = ibl.sh_project(env, 3, F), ibl.sh_project(env_rot, 3)
    assert np.abs(c1 - c2).max() < 1e-12 * np.abs(c1).max()
    assert rel(ibl.irradiance_reference(env, NORMALS, F), ibl.irradiance_reference(env_rot, NORMALS)) < 1e-12
    assert rel(ibl.irradiance_cube(env, 4, F).data, ibl.irradiance_cube(env_rot, 4).data) < 1e-5
    # and the frame matters: the sky's Y-up coefficients differ from the Z-up ones
    assert np.abs(c1 - ibl.sh_project(env, 3)).max() > 0.1


def test_disc_maps_through_cube():
    """An angular map of the sunless sky projects as its cube does (converted at half its
    diameter; 1% of L_00)."""
    cube = E.procedural("sky", 64, sun_intensity=0.0)
    ang = E.procedural("sky", 256, "angular", sun_intensity=0.0)
    c1, c2 = ibl.sh_project(cube, 2, ENV_FROM_WORLD), ibl.sh_project(ang, 2, ENV_FROM_WORLD)
    assert np.abs(c1 - c2).max() < 0.01 * np.abs(c1[0]).max()


def test_extract_sun_disc_map():
    """A sphere map's sun is found on its cube (128^2 for the 256 disc), which is the
    remainder: direction within 0.5 degree, solid angle within 10% of the disc's."""
    sph = E.procedural("sky", 256, "sphere")
    s, rest = ibl.extract_sun(sph, ENV_FROM_WORLD)
    want = ENV_FROM_WORLD.T @ (np.array(E.SUN_DIRECTION) / np.linalg.norm(E.SUN_DIRECTION))
    assert angle_deg(s.direction, want) < 0.5
    assert abs(s.solid_angle / disc_solid_angle() - 1) < 0.10
    assert rest.projection == "cube" and rest.size == 128


# The exact convolution's cube ---------------------------------------------------------------
def test_irradiance_cube_matches_reference():
    """irradiance_cube's texels (the source gathered into a 64^2 cube's bins) against the
    full reference at the same directions: within 0.3% on the 128^2 sky with its sun; the
    seamless bilinear lookup between the texels of a 16^2 cube within 2% (measured 1.3%;
    8^2: 4.6%, 32^2: 0.34%; SH9: 9.7%)."""
    env = E.procedural("sky", 128, sun_intensity=50.0)
    cube = ibl.irradiance_cube(env, 8, ENV_FROM_WORLD)
    t = E.texel_directions("cube", 8).reshape(-1, 3)
    assert rel(cube.data.reshape(3, -1).T, ibl.irradiance_reference(env, t, ENV_FROM_WORLD)) < 3e-3
    looked = E.sample(ibl.irradiance_cube(env, 16, ENV_FROM_WORLD), NORMALS, dtype=np.float64)
    assert rel(looked, ibl.irradiance_reference(env, NORMALS, ENV_FROM_WORLD)) < 0.02


# The kernel -----------------------------------------------------------------------------------
def test_kernel_equals_float64():
    """sh9_evaluate (kernels/ibl.cl through ibl.h) = max(scale * sh_irradiance, 0) in float64
    within 1e-5 relative plus 1e-6 of the largest |E| (float32 rounding of 9 terms), on the
    bright-sun sky where SH9 rings negative: the clamp is exercised (zeros where E < 0)."""
    env = E.procedural("sky", 64, sun_intensity=3000.0)     # rings below 0 (92 of 300)
    c = ibl.sh_project(env, 2, ENV_FROM_WORLD)
    n = fibonacci(4099)                                   # not a multiple of the group size
    for scale in (1.0, 0.25):
        want = scale * ibl.sh_irradiance(c, n)
        assert (want < 0).any()                           # the ringing the clamp removes
        got = ibl.sh9_evaluate(c, n, scale)
        assert got.dtype == np.float32 and got.shape == (len(n), 3)
        clamped = np.maximum(want, 0)
        tol = 1e-5 * clamped + 1e-6 * np.abs(want).max()
        assert (np.abs(got - clamped) <= tol).all()
    grey = ibl.sh9_evaluate(c[:, :1], n[:5])             # one channel: grey
    assert np.allclose(grey[:, 0], grey[:, 2]) and np.allclose(grey[:, 0], np.maximum(ibl.sh_irradiance(c[:, :1], n[:5])[:, 0], 0), rtol=1e-5)


def test_sh9_constants_layout():
    """The packing: c[3k + ch] is the coefficient of SH9_LAYOUT[k]; evaluating the polynomial
    on the host gives sh_irradiance (1e-6)."""
    c = ibl.sh_project(E.procedural("sky", 32), 2, ENV_FROM_WORLD)
    k = ibl.sh9_constants(c, 2.0).astype(np.float64).reshape(9, 3)
    x, y, z = NORMALS.T
    q = np.stack([np.ones_like(x), x, y, z, x * y, y * z, x * z, x * x - y * y, z * z], 1)
    assert len(ibl.SH9_LAYOUT) == 9
    want = 2 * ibl.sh_irradiance(c, NORMALS)
    assert np.abs(q @ k - want).max() < 1e-6 * np.abs(want).max()      # float32 constants


# The cache ---------------------------------------------------------------------------------------
def test_irradiance_sh9_cached():
    env = E.procedural("sky", 32)
    a = ibl.irradiance_sh9(env, ENV_FROM_WORLD)
    assert ibl.irradiance_sh9(env, ENV_FROM_WORLD) is a
    assert not a.flags.writeable
    assert np.array_equal(a, ibl.sh_project(env, 2, ENV_FROM_WORLD))
    b = ibl.irradiance_sh9(env)                           # another frame, another entry
    assert b is not a and not np.allclose(a, b)
    other = E.EnvMap("cube", env.data.copy())             # same texels, a new environment
    assert ibl.irradiance_sh9(other, ENV_FROM_WORLD) is not a


# The sun ------------------------------------------------------------------------------------------
def disc_solid_angle(radius_deg=3.0, edge_deg=1.0) -> float:
    """Integral of sky_radiance's disc weight clip(r + edge/2 - angle, 0, 1) over the sphere
    (= 8.6905e-3 sr for 3 + 1 degrees; pi r^2 = 8.6129e-3)."""
    th = np.linspace(0, math.radians(radius_deg + edge_deg / 2), 200001)
    wgt = np.clip(radius_deg + edge_deg / 2 - np.degrees(th), 0, 1)
    return float(np.trapezoid(wgt * np.sin(th), th) * 2 * math.pi)


def angle_deg(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.degrees(math.acos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def split_error(env, sun, rest, normals, frame=ENV_FROM_WORLD) -> float:
    ref = ibl.irradiance_reference(env, normals, frame)
    split = ibl.irradiance_reference(rest, normals, frame) + \
        np.maximum(normals @ np.array(sun.direction), 0)[:, None] * np.array(sun.color)
    return rel(split, ref)


@pytest.mark.parametrize("projection,size,sun", [("cube", 64, E.SUN_DIRECTION),
                                               ("latlong", 128, (0.05, 0.2, -1.0))])
def test_extract_sun_procedural(projection, size, sun):
    """The sky's sun (the lat-long case on the seam at -Z, so the region crosses it; 64 x 128
    samples the 3-degree disc too coarsely for 5%: 9% off): its direction within 0.5 degree (world = frame.T env), solid angle within 10% of the disc's
    8.69e-3 sr, and IBL(remainder) + the sun as a light within 2% of IBL(original) for
    upward normals (measured 1.2%) at sun_intensity 50 (the split's error is the disc's
    part seen past the terminator, proportional to the sun: 3.4% at 150, 9.5% at the
    default 450); the sun's colour is 50 x disc x (1, 0.95, 0.85) (5%;
    measured 2-3%)."""
    env = env_of(lambda d: E.sky_radiance(d, sun=sun, sun_intensity=50.0), projection, size)
    s, rest = ibl.extract_sun(env, ENV_FROM_WORLD)
    assert s is not None
    want = ENV_FROM_WORLD.T @ (np.array(sun) / np.linalg.norm(sun))
    assert angle_deg(s.direction, want) < 0.5
    assert abs(np.linalg.norm(s.direction) - 1) < 1e-12
    omega = disc_solid_angle()
    assert abs(s.solid_angle / omega - 1) < 0.10
    assert abs(s.angular_diameter - 2 * math.degrees(math.acos(1 - omega / (2 * math.pi)))) < 0.4
    assert np.allclose(s.color, 50 * omega * np.array([1.0, 0.95, 0.85]), rtol=0.05)
    up = NORMALS[NORMALS[:, 2] > 0.05]
    assert split_error(env, s, rest, up) < 0.02
    assert rest.data.max() < 2.0                          # the disc is gone from the remainder
    assert env.data.max() > 40                            # and the input is untouched


def test_sunless_environment():
    env = E.procedural("sky", 64, sun_intensity=0.0)
    s, rest = ibl.extract_sun(env)
    assert s is None and rest is env
    assert ibl.extract_sun(E.EnvMap("cube", np.ones((3, 6, 8, 8), np.float32)))[0] is None


@pytest.mark.skipif(not STINSON.is_file(), reason="StinsonBeach.hdr (in the bpy wheel) not here")
def test_extract_sun_stinson_beach():
    """The real probe: its sun at elevation 51.5 degrees, azimuth -138.7 degrees
    (atan2(y, x) in cltex render's world, +Z up; lat-long column 373, row 109 of 1024 x 512:
    left of the image centre, halfway up the sky: not low), within 1 degree; 0.4-0.7 degrees
    across (the real sun: 0.53); sun + remainder within 0.5% of the original's irradiance
    (of the largest E); SH9 after the split within 3% (measured 1.5%; 97% before)."""
    env = E.load(STINSON)
    s, rest = ibl.extract_sun(env, ENV_FROM_WORLD)
    d = np.array(s.direction)
    assert math.degrees(math.asin(d[2])) == pytest.approx(51.5, abs=1.0)
    assert math.degrees(math.atan2(d[1], d[0])) == pytest.approx(-138.7, abs=1.0)
    assert 0.4 < s.angular_diameter < 0.7
    n = fibonacci(200)
    ref = ibl.irradiance_reference(env, n, ENV_FROM_WORLD)
    light = np.maximum(n @ d, 0)[:, None] * np.array(s.color)
    split = ibl.irradiance_reference(rest, n, ENV_FROM_WORLD) + light
    assert np.abs(split - ref).max() < 5e-3 * ref.max()
    sh = np.maximum(ibl.sh_irradiance(ibl.sh_project(rest, 2, ENV_FROM_WORLD), n), 0) + light
    assert rel(sh, ref) < 0.03
    assert sh9_error(env, n) > 0.5


# Bad input ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("call,field", [
    (lambda env: ibl.sh_project(env, -1), "order"),
    (lambda env: ibl.sh_project(env, 9), "order"),
    (lambda env: ibl.sh_project(env, 2.5), "order"),
    (lambda env: ibl.sh_project(env, 2, np.eye(2)), "frame"),
    (lambda env: ibl.sh_project(env, 2, 2 * np.eye(3)), "frame"),
    (lambda env: ibl.sh_project("sky.hdr"), "env"),
    (lambda env: ibl.sh_irradiance(np.zeros((9, 3)), np.zeros(3)), "normals"),
    (lambda env: ibl.sh_irradiance(np.zeros((9, 3)), np.zeros((4, 2))), "normals"),
    (lambda env: ibl.sh_irradiance(np.zeros((9, 3)), np.zeros((4, 3))), "normals"),
    (lambda env: ibl.sh_irradiance(np.zeros((8, 3)), np.ones((4, 3))), "coefs"),
    (lambda env: ibl.irradiance_reference(env, [[0, 0, np.nan]]), "normals"),
    (lambda env: ibl.irradiance_cube(env, 0), "size"),
    (lambda env: ibl.sh9_constants(np.zeros((16, 3))), "coefs"),
    (lambda env: ibl.sh9_constants(np.zeros((9, 2))), "coefs"),
    (lambda env: ibl.sh9_evaluate(np.zeros((9, 3)), np.ones((4, 4))), "normals"),
    (lambda env: ibl.extract_sun(env, fraction=0), "fraction"),
])
def test_bad_input(call, field):
    env = E.procedural("sky", 8)
    with pytest.raises(InputError) as exc:
        call(env)
    msg = str(exc.value)
    assert msg.startswith(f"{field}:") and "\n" not in msg


@pytest.mark.parametrize("n", [1, 2, 7, 10, 1001])
@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int64])
def test_stats_median_is_numpys(n, dtype):
    """cltex.stats.median (no numpy.ma import on a first call) equals np.median exactly,
    NaN propagating as in np.median."""
    from cltex.stats import median

    rng = np.random.default_rng(n)
    a = (rng.normal(size=(n,)) * 100).astype(dtype)
    assert median(a) == float(np.median(a))
    if dtype != np.int64:
        a[n // 3] = np.nan
        assert np.isnan(median(a))


def test_stats_distinct_is_numpys_unique():
    """cltex.stats.distinct (the meshes' used vertices, the sun's region growth) equals
    np.unique of indices in [0, count), with repeats, any shape, and empty input."""
    from cltex.stats import distinct

    rng = np.random.default_rng(3)
    for shape, count in (((40, 3), 500), ((4, 7), 9), ((0,), 5)):
        a = rng.integers(0, count, shape) if shape != (0,) else np.zeros(0, np.int64)
        np.testing.assert_array_equal(distinct(a, count), np.unique(a))
