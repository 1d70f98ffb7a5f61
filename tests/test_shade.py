"""Shading: Lambert + Blinn-Phong in linear light, the sRGB transfer function, albedo
sources, and the orange-peel sphere. sRGB values from IEC 61966-2-1; the kernel's
call-free pow is held to 2e-6 relative, shaded colours to 1e-5 against float64 NumPy."""

import numpy as np
import pytest

from cltex import bump as B
from cltex import gbuffer as G
from cltex import shade as S
from cltex.errors import InputError
from cltex.noise import Noise, noise_at


def test_srgb_reference_values():
    assert np.isclose(S.srgb_encode(0.5), 0.7353569830524495)
    assert np.isclose(S.srgb_encode(0.0031308), 0.04045, atol=1e-6)    # the two pieces meet
    x = np.linspace(0, 1, 101)
    assert np.allclose(S.srgb_decode(S.srgb_encode(x)), x, atol=1e-12)


def test_color_rules_one_home():
    """cltex.color, the one home of the colour rules: IEC 61966-2-1 both ways with the
    thresholds on the linear piece (c <= 0.04045, L <= 0.0031308, exactly), clipping to
    [0, 1], float64 out; noise values to [0, 1] by pattern (fBm (v + 1) / 2, the others as
    they are) or by a given range, clipped, float32 kept and anything else float64."""
    from cltex import color as C
    lin = C.srgb_to_linear([-0.5, 0.0, 0.02, 0.04045, 0.5, 1.0, 1.5])
    np.testing.assert_array_equal(lin[:4], [0.0, 0.0, 0.02 / 12.92, 0.04045 / 12.92])
    np.testing.assert_allclose(lin[4:], [0.21404114048223255, 1.0, 1.0], rtol=1e-15)
    enc = C.linear_to_srgb([-1.0, 0.001, 0.0031308, 0.5, 2.0])
    np.testing.assert_array_equal(enc[:3], [0.0, 12.92 * 0.001, 12.92 * 0.0031308])
    np.testing.assert_allclose(enc[3:], [0.7353569830524495, 1.0], rtol=1e-15)
    half = np.float32(0.5)
    assert C.srgb_to_linear(half).dtype == C.linear_to_srgb(half).dtype == np.float64
    assert C.linear_to_srgb(half) == pytest.approx(0.7353569830524495, rel=1e-15)
    assert C.noise_range("fbm") == (-1.0, 1.0) and C.noise_range("ridged") == (0.0, 1.0)
    v = np.array([-3.0, -0.5, 0.25, 0.5, 5.0])
    np.testing.assert_array_equal(C.noise_to_unit(v, "fbm"), [0, 0.25, 0.625, 0.75, 1])
    np.testing.assert_array_equal(C.noise_to_unit(v, "turbulence"), [0, 0, 0.25, 0.5, 1])
    np.testing.assert_array_equal(C.noise_to_unit(v, "fbm", (0.0, 2.0)), [0, 0, 0.125, 0.25, 1])
    np.testing.assert_array_equal(C.noise_to_unit(v, "marble", (-1.0, 0.0)), [0, 0.5, 1, 1, 1])
    assert C.noise_to_unit(v.astype(np.float32), "fbm").dtype == np.float32
    assert C.noise_to_unit(v.astype(np.float16), "wood").dtype == np.float64
    np.testing.assert_array_equal(C.noise_to_unit(np.array([-1, 0, 1]), "fbm"), [0, 0.5, 1])


def test_no_highlight_where_the_light_is_behind():
    """Blinn-Phong's highlight needs n . L > 0: with the light just below the surface's
    horizon (n . L < 0) and the half vector still above it (n . H > 0), a pixel gets the
    ambient term alone; lit from above, the highlight is there (both linear, exact)."""
    n = np.array([0.0, 0.0, 1.0])
    view = np.array([-0.2, 0.0, 1.0]) / np.hypot(0.2, 1.0)
    z3 = np.zeros((1, 2, 3))
    gb = G.GBuffer(position=z3, normal=np.broadcast_to(n, (1, 2, 3)), p_u=z3, p_v=z3,
                   uv=np.zeros((1, 2, 2)), depth=np.ones((1, 2)), mask=np.ones((1, 2)),
                   view_dir=np.broadcast_to(view, (1, 2, 3)))
    kw = dict(albedo=(0.5, 0.4, 0.3), ambient=(0.1, 0.1, 0.1), ks=0.8, shininess=2.0, srgb=False)
    below = S.Light("directional", (1.0, 0.0, -0.1), (2.0, 2.0, 2.0))
    lit = np.asarray(below.vector) + view
    assert np.asarray(below.vector) @ n < 0 < lit @ n        # n . L < 0 < n . H
    got = S.shade(gb, gb.normal, lights=(below,), **kw)
    np.testing.assert_allclose(got[0, 0], [0.05, 0.04, 0.03], rtol=1e-6)
    above = S.Light("directional", (1.0, 0.0, 1.0), (2.0, 2.0, 2.0))
    L = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)
    H = (L + view) / np.linalg.norm(L + view)
    want = np.array([0.05, 0.04, 0.03]) + 2.0 * (np.array([0.5, 0.4, 0.3]) * L[2] + 0.8 * H[2] ** 2)
    np.testing.assert_allclose(S.shade(gb, gb.normal, lights=(above,), **kw)[0, 1], want, rtol=1e-5)


def _shade_both(gb, n, **kw):
    got = S.shade(gb, n, **kw)
    ref = S.shade_reference(gb, n, **kw)
    return got, ref


@pytest.mark.parametrize("srgb", [True, False])
def test_shade_matches_reference(srgb):
    gb = G.sphere_gbuffer(48, 40)
    n = B.perturb_normals(gb, np.random.default_rng(2).random((32, 64)), strength=0.01)
    lights = (S.Light("directional", (-0.5, -1, 0.7), (1.5, 1.4, 1.2)),
              S.Light("point", (2.0, -2.0, 1.0), (4.0, 4.0, 5.0)))
    got, ref = _shade_both(gb, n, lights=lights, albedo=(0.7, 0.3, 0.1), ks=0.4, shininess=33.0,
                           background=(0.1, 0.2, 0.3), srgb=srgb)
    assert np.abs(got - ref).max() < 1e-5
    assert np.allclose(got[0, 0], (0.1, 0.2, 0.3))                     # a miss: background


def test_lambert_cosine_law_and_srgb_out():
    """n . L = 1/2, no specular, no ambient: linear = albedo E / 2; sRGB-encoded on output."""
    gb = G.plane_gbuffer(8, 8)
    hit = gb.mask > 0.5
    L = S.Light("directional", (np.sqrt(3) / 2, 0, 0.5), (1.0, 1.0, 1.0))
    lin = S.shade(gb, gb.normal, lights=(L,), albedo=(0.6, 0.4, 0.2), ks=0, ambient=(0, 0, 0), srgb=False)
    assert np.allclose(lin[hit], (0.3, 0.2, 0.1), atol=1e-6)
    enc = S.shade(gb, gb.normal, lights=(L,), albedo=(0.6, 0.4, 0.2), ks=0, ambient=(0, 0, 0))
    assert np.allclose(enc[hit], S.srgb_encode([0.3, 0.2, 0.1]), rtol=2e-6, atol=1e-7)


def test_specular_peak_blinn_phong():
    """Light along the mirror direction: n . H = 1, so the highlight adds exactly ks E."""
    gb = G.plane_gbuffer(16, 16)
    hit = gb.mask > 0.5
    i, j = np.argwhere(hit)[len(np.argwhere(hit)) // 2]
    V = gb.view_dir[i, j].astype(np.float64)
    Lvec = 2 * V[2] * np.array([0, 0, 1.0]) - V                         # reflect V about n
    L = S.Light("directional", Lvec, (1, 1, 1))
    a = S.shade(gb, gb.normal, lights=(L,), albedo=(0, 0, 0), ks=0.25, shininess=100,
                ambient=(0, 0, 0), srgb=False)
    assert np.isclose(a[i, j, 0], 0.25, rtol=1e-4)


def test_albedo_sources():
    gb = G.sphere_gbuffer(32, 32)
    hit = gb.mask > 0.5
    kw = dict(ks=0.0, ambient=(1, 1, 1), lights=(S.Light(color=(0, 0, 0)),), srgb=False)
    per_pixel = np.broadcast_to(np.float32([0.2, 0.5, 0.7]), gb.shape + (3,))
    assert np.allclose(S.shade(gb, gb.normal, albedo=per_pixel, **kw)[hit], (0.2, 0.5, 0.7))
    tex = np.broadcast_to(S.srgb_encode([0.2, 0.5, 0.7]).astype(np.float32), (5, 9, 3))  # sRGB image
    assert np.allclose(S.shade(gb, gb.normal, albedo=tex, **kw)[hit], (0.2, 0.5, 0.7), rtol=1e-5)
    pat = S.shade(gb, gb.normal, albedo=S.NoiseAlbedo(Noise(octaves=3, frequency=4)), **kw)[hit]
    lo, hi = np.minimum(S.NoiseAlbedo.color_a, S.NoiseAlbedo.color_b), np.maximum(
        S.NoiseAlbedo.color_a, S.NoiseAlbedo.color_b)
    assert np.all(pat >= lo - 1e-6) and np.all(pat <= hi + 1e-6) and pat[:, 0].std() > 0.01


@pytest.mark.parametrize("pattern", ["fbm", "turbulence", "marble"])
def test_noise_albedo_maps_each_pattern_by_the_one_rule(pattern):
    """fBm is signed and maps through t = clip((v + 1) / 2, 0, 1); every other pattern is
    used as it is, t = clip(v, 0, 1) (cltex.color.noise_to_unit, the rule the renderer
    follows); colour = a + t (b - a). Expected values computed here in float64 from
    noise_at at the same points; tolerance 1e-6 (the colours are stored as float32, under
    1: half an ulp is 3e-8). Before the fix every pattern took (v + 1) / 2."""
    gb = G.sphere_gbuffer(32, 32)
    hit = gb.mask > 0.5
    alb = S.NoiseAlbedo(Noise(pattern=pattern, octaves=3, frequency=4), scale=1.5)
    v = noise_at(gb.position[hit] * np.float32(1.5), alb.noise).astype(np.float64)
    t = np.clip((v + 1) / 2 if pattern == "fbm" else v, 0, 1)[:, None]
    a, b = np.asarray(alb.color_a), np.asarray(alb.color_b)
    want = a + t * (b - a)
    got = alb.evaluate(gb)
    assert np.abs(got[hit] - want).max() <= 1e-6
    assert not got[~hit].any()
    lit = S.shade(gb, gb.normal, albedo=alb, ks=0.0, ambient=(1, 1, 1), srgb=False,
                  lights=(S.Light(color=(0, 0, 0)),))          # colour = albedo x 1
    assert np.abs(lit[hit] - want).max() <= 1e-6
    if pattern != "fbm":       # the old rule is off by (1 - v) / 2 (b - a): ~0.1 in red
        old = a + np.clip((v + 1) / 2, 0, 1)[:, None] * (b - a)
        assert np.abs(got[hit] - old).max() > 0.05


def test_shade_bad_input():
    gb = G.plane_gbuffer(8, 8)
    with pytest.raises(InputError, match="normals"):
        S.shade(gb, np.zeros((4, 4, 3)))
    with pytest.raises(InputError, match="albedo"):
        S.shade(gb, gb.normal, albedo=np.zeros((8, 8, 2)))
    with pytest.raises(InputError, match="light"):
        S.Light("spot")
    with pytest.raises(InputError, match="light vector"):
        S.Light("directional", (0, 0, 0))
    with pytest.raises(InputError, match="lights"):
        S.shade(gb, gb.normal, lights=("sun",))


def test_render_bump_sphere():
    img = S.render_bump_sphere(96)
    smooth = S.render_bump_sphere(96, bump=False)
    assert img.shape == (96, 96, 3) and img.dtype == np.float32
    assert np.all(np.isfinite(img)) and img.min() >= 0 and img.max() <= 1
    assert np.allclose(img[0, 0], (0.08, 0.08, 0.09), atol=1e-6)      # background, as given
    centre = img[30:66, 30:66]
    assert centre[..., 0].mean() > centre[..., 2].mean() + 0.3                # orange
    diff = np.abs(img - smooth).max(-1)[30:66, 30:66]
    assert diff.mean() > 0.01                                                 # the bumps show
