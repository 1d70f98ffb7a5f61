"""Bump mapping: perturbed normals, height sampling and normal-map baking.

Expected values come from docs/conventions.md section 3 (Blinn 1978; the minus sign; the plane
and sphere checks) and from closed forms computed here in float64. Tolerances are stated
per test: float32 kernels are held to a few float32 ulps of the angle (1e-3 degrees is
about 2e-5 rad, i.e. ~100 ulps of a unit vector's components after the texel-size
division), float64 kernels to 1e-9 degrees.
"""

import numpy as np
import pytest

from cltex import bump as B
from cltex import gbuffer as G
from cltex.errors import InputError
from cltex.imageio import read_image, write_image

DIFF = B.SCHEMES[:-1]


def texel_grid(W, H):
    """(u, v) of every texel centre of a (H, W) image, v up."""
    u = (np.arange(W) + 0.5) / W
    v = 1 - (np.arange(H) + 0.5) / H
    return np.broadcast_to(u[None, :], (H, W)), np.broadcast_to(v[:, None], (H, W))


# G-buffers ------------------------------------------------------------------------------
def test_sphere_gbuffer_frame():
    gb = G.sphere_gbuffer(48, 40)
    hit = gb.mask > 0.5
    assert 0.3 < hit.mean() < 0.9
    n = gb.normal[hit].astype(np.float64)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-6)
    assert np.allclose(n, gb.position[hit], atol=1e-6)          # unit sphere: n = p
    cr = np.cross(gb.p_u[hit], gb.p_v[hit]).astype(np.float64)
    assert np.all(np.sum(cr * n, -1) > 0)                       # n along p_u x p_v, outwards
    assert np.allclose(np.linalg.norm(gb.view_dir[hit], axis=-1), 1, atol=1e-6)
    assert np.all(np.sum(gb.view_dir[hit] * n, -1) > -1e-6)    # front faces only
    p, _, _ = G.sphere_frame(gb.uv[hit][:, 0], gb.uv[hit][:, 1])
    assert np.allclose(p, gb.position[hit], atol=1e-5)          # uv round trip
    for name in ("position", "normal", "p_u", "uv", "depth", "view_dir"):
        assert not np.any(getattr(gb, name)[~hit])             # a miss holds zeros


def test_plane_gbuffer_frame():
    gb = G.plane_gbuffer(32, 24)
    hit = gb.mask > 0.5
    assert hit.any() and not hit.all()
    assert np.array_equal(gb.uv[hit], gb.position[hit][:, :2])
    assert np.all(gb.normal[hit] == (0, 0, 1)) and np.all(gb.p_u[hit] == (1, 0, 0))
    assert np.all(gb.depth[hit] > 0)


# Sampling ---------------------------------------------------------------------------------
def test_sample_texel_centres_and_wraps():
    rng = np.random.default_rng(1)
    tex = rng.random((5, 7))
    u, v = texel_grid(7, 5)
    for f in B.FILTERS:
        assert np.allclose(B.sample(tex, u, v, filter=f), tex, atol=1e-12)   # interpolating
    # u = 0: half a texel left of column 0, at row 2 centre
    u0, v0 = np.array([0.0]), np.array([1 - 2.5 / 5])
    rep = B.sample(tex, u0, v0, wrap="repeat")
    assert np.isclose(rep[0], 0.5 * (tex[2, 6] + tex[2, 0]))
    cla = B.sample(tex, u0, v0, wrap="clamp")
    assert np.isclose(cla[0], tex[2, 0])
    mir = B.sample(tex, u0, v0, wrap="mirror")
    assert np.isclose(mir[0], tex[2, 0])                     # mirrored: texel -1 is texel 0
    assert np.array_equal(B.wrap_index(np.array([-2, -1, 7, 8]), 7, "mirror"), [1, 0, 6, 5])


def test_bicubic_reproduces_quadratics():
    W = H = 16
    u, v = texel_grid(W, H)
    tex = (u - 0.3) ** 2 + 2 * v
    uq = np.linspace(0.2, 0.8, 50)
    vq = np.linspace(0.7, 0.25, 50)
    got = B.sample(tex, uq, vq, filter="bicubic", wrap="clamp")
    assert np.allclose(got, (uq - 0.3) ** 2 + 2 * vq, atol=1e-12)


# The plane with a linear height: exact for every scheme --------------------------------
A_, B_ = 0.25, -0.125     # dyadic: the texels are exact in float32


def _plane_case(size=48, tex=64):
    gb = G.plane_gbuffer(size, size)
    u, v = texel_grid(tex, tex)
    hgt = A_ * u + B_ * v
    inner = (gb.mask > 0.5) & np.all((gb.uv > 4 / tex) & (gb.uv < 1 - 4 / tex), axis=-1)
    expect = np.array([-A_, -B_, 1.0])
    return gb, hgt, inner, expect / np.linalg.norm(expect)


@pytest.mark.parametrize("scheme", DIFF)
@pytest.mark.parametrize("filt", B.FILTERS)
def test_plane_linear_height_exact(scheme, filt, fp64):
    gb, hgt, inner, expect = _plane_case()
    n = B.perturb_normals(gb, hgt, strength=1.0, scheme=scheme, filter=filt, wrap="clamp")
    assert B.angle_deg(n[inner], expect).max() < 1e-3
    n64 = B.perturb_normals(gb, hgt, strength=1.0, scheme=scheme, filter=filt, wrap="clamp",
                            dtype=np.float64)
    assert B.angle_deg(n64[inner], expect).max() < 1e-9


def test_plane_strength_scales_slope(fp64):
    gb, hgt, inner, _ = _plane_case()
    n = B.perturb_normals(gb, hgt, strength=3.0, scheme="central", wrap="clamp", dtype=np.float64)
    e = np.array([-3 * A_, -3 * B_, 1.0])
    assert B.angle_deg(n[inner], e).max() < 1e-9


def test_plane_degenerate_frame_uses_surface_gradient(fp64):
    """p_v = p_u (zero-area uv): no tangent frame; the screen-space surface gradient still
    gives the exact normal of the linear height (interior pixels, 0.01 degrees in float32)."""
    gb, hgt, inner, expect = _plane_case()
    broken = G.GBuffer(position=gb.position, normal=gb.normal, p_u=gb.p_u, p_v=gb.p_u, uv=gb.uv,
                       depth=gb.depth, mask=gb.mask, view_dir=gb.view_dir)
    n = B.perturb_normals(broken, hgt, strength=1.0, scheme="central", wrap="clamp")
    hit = gb.mask > 0.5
    assert np.all(np.isfinite(n)) and np.allclose(np.linalg.norm(n[hit], axis=-1), 1, atol=1e-5)
    assert B.angle_deg(n[inner], expect).max() < 1e-2
    n64 = B.perturb_normals(broken, hgt, strength=1.0, scheme="central", wrap="clamp", dtype=np.float64)
    assert B.angle_deg(n64[inner], expect).max() < 1e-6


def test_degenerate_frame_to_the_image_borders(fp64):
    """A plane p = (u, v, 0) filling a 40 x 24 image head-on (uv in [1/4, 3/4], so the
    height's bilinear samples stay inside the texture) with no tangent frame: every pixel
    takes the screen-space gradient, forward differences inside, backward ones in the last
    column and row (whose forward neighbours are off the image). A linear height gets the
    exact normal (0.01 degrees in float32, 1e-6 in float64), borders included; a curved
    one, h + C u^2, the normal of its slope within one pixel's difference (measured 0.34
    degrees; a difference to a pixel across the image errs by degrees)."""
    w, h = 40, 24
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    u, v = 0.25 + 0.5 * (jj + 0.5) / w, 0.75 - 0.5 * (ii + 0.5) / h
    zero, one = np.zeros((h, w)), np.ones((h, w))
    pos = np.stack([u, v, zero], -1)
    up = np.stack([zero, zero, one], -1)
    flat = np.stack([one, zero, zero], -1)            # p_u = p_v: a degenerate frame
    gb = G.GBuffer(position=pos, normal=up, p_u=flat, p_v=flat, uv=np.stack([u, v], -1),
                   depth=one, mask=one, view_dir=up)
    tu, tv = texel_grid(64, 64)
    expect = np.array([-A_, -B_, 1.0]) / np.linalg.norm([-A_, -B_, 1.0])
    for dtype, tol in ((np.float32, 1e-2), (np.float64, 1e-6)):
        n = B.perturb_normals(gb, A_ * tu + B_ * tv, strength=1.0, scheme="central",
                              wrap="clamp", dtype=dtype)
        assert B.angle_deg(n.reshape(-1, 3), expect).max() < tol, dtype
    c = 0.5
    n = B.perturb_normals(gb, A_ * tu + B_ * tv + c * tu ** 2, strength=1.0, scheme="central",
                          wrap="clamp")
    slope = np.stack([-(A_ + 2 * c * u), np.full_like(u, -B_), np.ones_like(u)], -1)
    slope /= np.linalg.norm(slope, axis=-1, keepdims=True)
    err = B.angle_deg(n.reshape(-1, 3), slope.reshape(-1, 3))
    assert err.max() < 0.5, err.max()


def test_constant_height_leaves_normals_unchanged_exactly():
    gb = G.sphere_gbuffer(40, 40)
    for scheme in DIFF:
        for filt in B.FILTERS:
            n = B.perturb_normals(gb, np.full((16, 32), 0.37), strength=5.0, scheme=scheme, filter=filt)
            assert np.array_equal(n, gb.normal)
    n = B.perturb_normals(gb, np.random.default_rng(0).random((16, 32)), strength=0.0)
    assert np.array_equal(n, gb.normal)


# The sphere: error against the exact displaced surface ---------------------------------
sphere_height = B.sphere_test_height          # d = A cos(2 pi k u) sin^2(pi v), exact derivatives
exact_displaced_normal = B.displaced_sphere_normal   # float64 closed form of (1 + d) p


def lecture_sign_normal(uv, f):
    """The lecture's printed formula n + d_u n x p_v + d_v n x p_u (wrong sign), float64."""
    u, v = uv[..., 0].astype(np.float64), uv[..., 1].astype(np.float64)
    _, pu, pv = G.sphere_frame(u, v)
    _, du, dv = (a[..., None] for a in f(u, v))
    n = np.cross(pu, pv)
    with np.errstate(invalid="ignore", divide="ignore"):
        return n + (du * np.cross(n, pv) + dv * np.cross(n, pu)) / np.linalg.norm(n, axis=-1, keepdims=True)


def test_sphere_error_grows_as_amplitude_squared(fp64):
    """Measured (analytic derivatives, 96^2 pixels): 0.0086 deg at A = 0.01, 0.88 deg at 0.1
    (docs/conventions.md quotes 0.02 and 1.6 for its height); the lecture's + sign: 1.1 deg at 0.01."""
    gb = G.sphere_gbuffer(96, 96)
    hit = gb.mask > 0.5
    err = {}
    for A in (0.01, 0.1):
        f = sphere_height(A)
        ex = exact_displaced_normal(gb.uv, f)
        n = B.perturb_normals(gb, B.UVHeight(f), strength=1.0, scheme="analytic")
        err[A] = B.angle_deg(n[hit], ex[hit]).max()
        n64 = B.perturb_normals(gb, B.UVHeight(f), strength=1.0, scheme="analytic", dtype=np.float64)
        assert abs(B.angle_deg(n64[hit], ex[hit]).max() - err[A]) < 1e-3 * max(err[A], 1e-2)
    assert err[0.01] < 0.02
    assert err[0.1] < 1.6
    assert 70 < err[0.1] / err[0.01] < 130            # amplitude^2
    wrong = B.angle_deg(lecture_sign_normal(gb.uv, sphere_height(0.01))[hit],
                        exact_displaced_normal(gb.uv, sphere_height(0.01))[hit]).max()
    assert wrong > 0.5                                 # degrees already at 0.01


@pytest.mark.parametrize("scheme,bound", [("backward", 0.05), ("forward", 0.05), ("central", 0.012),
                                          ("sobel", 0.012), ("scharr", 0.012)])
def test_sphere_texture_schemes(scheme, bound):
    """The height sampled into a 512 x 256 texture, bicubic: the difference schemes add
    their truncation error to the formula's 0.0086 degrees at A = 0.01 (first-order
    schemes measured 0.036, second-order 0.0087)."""
    f = sphere_height(0.01)
    gb = G.sphere_gbuffer(96, 96)
    hit = gb.mask > 0.5
    u, v = texel_grid(512, 256)
    tex = f(u, v)[0]
    n = B.perturb_normals(gb, tex, strength=1.0, scheme=scheme, filter="bicubic", wrap="repeat")
    ex = exact_displaced_normal(gb.uv, f)
    assert B.angle_deg(n[hit], ex[hit]).max() < bound


def _pole_gbuffer(size=33):
    """The sphere seen from below, the pole v = 0 at the centre pixel."""
    return G.sphere_gbuffer(size, size, G.Camera(eye=(0, 0, -3), target=(0, 0, 0), up=(0, 1, 0)))


@pytest.mark.parametrize("scheme", DIFF)
def test_pole_finite_and_unit(scheme):
    gb = _pole_gbuffer()
    hit = gb.mask > 0.5
    c = gb.shape[0] // 2
    assert gb.uv[c, c, 1] < 1e-3 and np.abs(gb.p_u[c, c]).max() < 1e-2   # the frame degenerates
    tex = np.random.default_rng(3).random((64, 128))
    n = B.perturb_normals(gb, tex, strength=0.01, scheme=scheme)
    assert np.all(np.isfinite(n))
    assert np.allclose(np.linalg.norm(n[hit], axis=-1), 1, atol=1e-5)
    assert B.angle_deg(n[c, c], gb.normal[c, c]) < 60        # sensible: tilted, not flipped


def test_pole_analytic_noise():
    gb = _pole_gbuffer()
    hit = gb.mask > 0.5
    n = B.perturb_normals(gb, B.NoiseHeight(), strength=0.005, scheme="analytic")
    assert np.all(np.isfinite(n)) and np.allclose(np.linalg.norm(n[hit], axis=-1), 1, atol=1e-5)
    assert B.angle_deg(n[hit], gb.normal[hit]).max() < 45


# Kernel against the float64 reference ---------------------------------------------------
REF_CASES = [(s, "bilinear", "repeat") for s in DIFF] + [
    ("central", "bicubic", "clamp"), ("central", "bilinear", "mirror"), ("scharr", "bicubic", "mirror")]


@pytest.mark.parametrize("scheme,filt,wrap", REF_CASES)
def test_kernel_matches_reference(scheme, filt, wrap, fp64):
    gb = G.sphere_gbuffer(40, 40)
    tex = np.random.default_rng(7).random((24, 48)).astype(np.float32)
    d, du, dv = B.derivatives_reference(tex, gb.uv[..., 0], gb.uv[..., 1], scheme=scheme,
                                        filter=filt, wrap=wrap)
    ref = B.perturb_reference(gb, d, du, dv, strength=0.002)
    n64 = B.perturb_normals(gb, tex, strength=0.002, scheme=scheme, filter=filt, wrap=wrap,
                            dtype=np.float64)
    # 2e-7, not 1e-9: the kernel leans on the G-buffer's float32 unit normal N, the
    # reference on p_u x p_v, and the two agree to float32 rounding only
    assert np.abs(n64 - ref).max() < 2e-7
    n32 = B.perturb_normals(gb, tex, strength=0.002, scheme=scheme, filter=filt, wrap=wrap)
    assert np.abs(n32 - ref).max() < 2e-6


def test_kernel_matches_reference_mirrored_uv(fp64):
    """Mirrored uv (p_u negated, so p_u x p_v points inwards): still displaced along N."""
    gb = G.sphere_gbuffer(32, 32)
    hit = gb.mask > 0.5
    flip = G.GBuffer(position=gb.position, normal=gb.normal, p_u=-gb.p_u, p_v=gb.p_v,
                     uv=gb.uv, depth=gb.depth, mask=gb.mask, view_dir=gb.view_dir)
    f = sphere_height(0.01)
    src = B.UVHeight(lambda u, v: (lambda d, du, dv: (d, -du, dv))(*f(u, v)))   # d_u flips with p_u
    n = B.perturb_normals(flip, src, strength=1.0, scheme="analytic", dtype=np.float64)
    n0 = B.perturb_normals(gb, B.UVHeight(f), strength=1.0, scheme="analytic", dtype=np.float64)
    assert np.abs(n - n0)[hit].max() < 1e-9
    d, du, dv = src.evaluate(flip)
    assert np.abs(B.perturb_reference(flip, d, du, dv, strength=1.0) - n).max() < 2e-7


def test_face_viewer_bends_back():
    gb = G.sphere_gbuffer(48, 48)
    hit = gb.mask > 0.5
    tex = np.random.default_rng(5).random((64, 128))
    raw = B.perturb_normals(gb, tex, strength=0.05)
    nv = np.sum(raw * gb.view_dir, -1)
    assert (nv[hit] < 0).any()                         # grazing pixels do face away
    bent = B.perturb_normals(gb, tex, strength=0.05, face_viewer=True)
    nvb = np.sum(bent * gb.view_dir, -1)
    assert nvb[hit].min() > 0
    assert np.array_equal(bent[hit & (nv >= 0)], raw[hit & (nv >= 0)])   # others untouched
    assert np.allclose(np.linalg.norm(bent[hit], axis=-1), 1, atol=1e-5)


# Device-side caches -----------------------------------------------------------------------
def test_gbuffer_and_texture_uploads_are_cached_by_identity(runtime):
    """device_gbuffer uploads once per (GBuffer object, dtype) through cltex.device's one
    identity cache (so device.release drops it); texture_buffer caches read-only arrays
    only: a writable one could change behind the cache's back, so it is wrapped per call."""
    from cltex import device

    gb = G.sphere_gbuffer(16, 16)
    dg = B.device_gbuffer(runtime, gb)
    assert B.device_gbuffer(runtime, gb) is dg
    assert B.device_gbuffer(runtime, G.sphere_gbuffer(16, 16)) is not dg    # a new object
    device.release(gb)
    assert B.device_gbuffer(runtime, gb) is not dg
    tex = np.random.default_rng(0).random((8, 8)).astype(np.float32)
    assert B.texture_buffer(runtime, tex)[0] is not B.texture_buffer(runtime, tex)[0]
    tex.setflags(write=False)
    buf, held = B.texture_buffer(runtime, tex)
    assert B.texture_buffer(runtime, tex)[0] is buf and np.array_equal(held, tex)


# Bad input ---------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_heights_raise(bad):
    tex = np.zeros((8, 8))
    tex[3, 4] = bad
    with pytest.raises(InputError, match="height"):
        B.perturb_normals(G.plane_gbuffer(8, 8), tex)
    with pytest.raises(InputError, match="height"):
        B.normal_map(tex)


def test_bad_arguments_raise():
    gb = G.plane_gbuffer(8, 8)
    for kwargs, word in [({"scheme": "prewitt"}, "scheme"), ({"filter": "nearest"}, "filter"),
                         ({"wrap": "border"}, "wrap"), ({"strength": np.nan}, "strength"),
                         ({"scheme": "analytic"}, "analytic")]:
        with pytest.raises(InputError, match=word):
            B.perturb_normals(gb, np.zeros((4, 4)), **kwargs)
    with pytest.raises(InputError, match="height"):
        B.normal_map(np.zeros((4, 4, 3)))
    with pytest.raises(InputError, match="green"):
        B.normal_map(np.zeros((4, 4)), green="metal")


# Normal maps -------------------------------------------------------------------------------
def test_normal_map_flat():
    rgb = B.normal_map(np.full((9, 21), 0.5))
    assert np.array_equal(rgb, np.broadcast_to(np.float32([0.5, 0.5, 1.0]), rgb.shape))


@pytest.mark.parametrize("scheme", DIFF)
def test_normal_map_linear_ramp_exact(scheme):
    """h = a u + b v: n = normalize(-s a, -s b, 1) in every interior texel (+Y up = +v)."""
    W, H, a, b, s = 40, 24, 0.5, 0.25, 0.75
    u, v = texel_grid(W, H)
    rgb = B.normal_map(a * u + b * v, scheme=scheme, strength=s, wrap="clamp")
    n = 2 * rgb[1:-1, 1:-1].astype(np.float64) - 1
    assert B.angle_deg(n, [-s * a, -s * b, 1]).max() < 1e-3
    dx = B.normal_map(a * u + b * v, scheme=scheme, strength=s, wrap="clamp", green="directx")
    assert np.allclose(dx[..., 1], 1 - rgb[..., 1], atol=1e-6) and np.array_equal(dx[..., 0], rgb[..., 0])
    ix = B.normal_map(a * u + b * v, scheme=scheme, strength=s, wrap="clamp", invert_x=True)
    assert np.allclose(ix[..., 0], 1 - rgb[..., 0], atol=1e-6)


@pytest.mark.parametrize("scheme,wrap,pix", [(s, w, 16) for s in DIFF for w in B.WRAPS]
                         + [("sobel", "repeat", 1)])
def test_normal_map_kernel_matches_numpy(scheme, wrap, pix):
    """37 columns: 2 groups of 16 pixels per work item plus a tail launch of 5."""
    tex = np.random.default_rng(11).random((23, 37)).astype(np.float32)
    got = B.normal_map(tex, scheme=scheme, wrap=wrap, strength=0.02, pixels_per_item=pix)
    ref = B.normal_map_reference(tex, scheme=scheme, wrap=wrap, strength=0.02)
    assert np.abs(got - ref).max() < 1e-6


@pytest.mark.parametrize("pix", [1, 2, 4, 8, 32])
def test_normal_map_every_run_length_matches_numpy(pix):
    """Every pixels_per_item, on a width with a tail launch (70 = 2 x 32 + 6) and rows that
    wrap; the result is C-contiguous (H, W, 3) float32 whatever the run length."""
    tex = np.random.default_rng(12).random((9, 70)).astype(np.float32)
    for scheme, wrap in (("sobel", "repeat"), ("central", "mirror"), ("backward", "clamp")):
        got = B.normal_map(tex, scheme=scheme, wrap=wrap, strength=0.03, pixels_per_item=pix)
        ref = B.normal_map_reference(tex, scheme=scheme, wrap=wrap, strength=0.03)
        assert got.shape == (9, 70, 3) and got.dtype == np.float32 and got.flags.c_contiguous
        assert np.abs(got - ref).max() < 1e-6
        assert np.array_equal(got, B.normal_map(tex, scheme=scheme, wrap=wrap, strength=0.03))


@pytest.mark.parametrize("pix", [1, 16, 32])
@pytest.mark.parametrize("col", [0, 15, 16, 40, 68])      # vector runs and the tail columns
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e39])
def test_normal_map_refuses_non_finite_heights_anywhere(bad, col, pix):
    """The kernel reports each run's min and max (the host checks the tail columns): a NaN,
    an infinity or a float64 beyond float32 anywhere is refused, in float32 arrays (wrapped
    without a copy) and float64 ones (converted) alike."""
    for dtype in (np.float32, np.float64):
        if dtype is np.float32 and bad == 1e39:
            continue
        tex = np.zeros((5, 70), dtype)
        tex[3, col] = bad
        with pytest.raises(InputError, match="height"):
            B.normal_map(tex, pixels_per_item=pix)


@pytest.mark.parametrize("col", [5, 66])
def test_normal_map_refuses_overflowing_slopes_from_the_kernels_span(col):
    """|strength| x height range x texels > SLOPE_MAX is refused whether the range is seen
    by the kernel (column 5) or by the host (tail column 66); read-only arrays (checked on
    the host when uploaded) too."""
    tex = np.zeros((4, 70), np.float32)
    tex[1, col] = 1e12
    with pytest.raises(InputError, match="strength"):
        B.normal_map(tex, strength=1e3)
    tex.setflags(write=False)
    with pytest.raises(InputError, match="strength"):
        B.normal_map(tex, strength=1e3)
    assert np.isfinite(B.normal_map(tex, strength=1e-3)).all()


def test_seam_column_repeat_vs_clamp():
    """A tiling height sin(2 pi u): with wrap=repeat the edge columns are as good as the
    rest; clamp (a non-wrapped filter) breaks the seam columns by degrees."""
    W, H, s = 64, 8, 0.02
    u, _ = texel_grid(W, H)
    hgt = np.sin(2 * np.pi * u)
    slope = -s * 2 * np.pi * np.cos(2 * np.pi * u) * np.sinc(2 / W)   # central difference of sin
    exact = np.stack([slope, np.zeros_like(u), np.ones_like(u)], -1)
    for wrap, seam_bound in (("repeat", 1e-3), ("clamp", None)):
        n = 2 * B.normal_map(hgt, scheme="central", strength=s, wrap=wrap).astype(np.float64) - 1
        err = B.angle_deg(n, exact)
        assert err[:, 1:-1].max() < 1e-3
        if seam_bound:
            assert err[:, [0, -1]].max() < seam_bound
        else:
            assert err[:, [0, -1]].min() > 2.0


def test_quantised_ramp_8bit():
    """An 8-bit ramp over 1024 texels (4 texels per level, true slope 1): backward
    differences see 0 or one level (0.0 or 4x the true slope); central halves the steps
    (0 or 2x); Sobel and Scharr smooth across the ramp, not along it, so do not help.
    Bicubic resampling of the same heights on a G-buffer does not remove it either:
    the stair-steps are in the data. Pinned: the per-texel x-slopes take the stated values."""
    W = 1024
    u, _ = texel_grid(W, 4)
    q = np.round(u * 255) / 255
    level = W / 255                                     # one 8-bit step, as a slope
    for scheme, allowed in (("backward", (0.0, 1.0)), ("central", (0.0, 0.5)),
                            ("sobel", (0.0, 0.5)), ("scharr", (0.0, 0.5))):
        n = 2 * B.normal_map_reference(q, scheme=scheme, strength=1.0, wrap="clamp")[:, 2:-2] - 1
        steps = -n[..., 0] / n[..., 2] / level
        assert np.all(np.isin(np.round(steps, 6), allowed)), scheme
    n = 2 * B.normal_map(q, scheme="central", strength=1.0, wrap="clamp")[:, 2:-2].astype(np.float64) - 1
    assert B.angle_deg(n, [-1.0, 0, 1]).max() > 15     # true tilt 45 deg: seen as 0 or 63.5 deg


def _read_png16_rgb(path):
    """16-bit RGB PNG as written by cltex.imageio (one IDAT, filter 0): Pillow reads 16-bit
    colour PNGs as 8-bit, so read_image cannot check the 16-bit precision."""
    import struct
    import zlib

    data = path.read_bytes()[8:]
    chunks = {}
    while data:
        n = struct.unpack(">I", data[:4])[0]
        chunks.setdefault(data[4:8], b"")
        chunks[data[4:8]] += data[8:8 + n]
        data = data[12 + n:]
    w, h, depth, ctype = struct.unpack(">IIBB", chunks[b"IHDR"][:10])
    assert (depth, ctype) == (16, 2)
    raw = np.frombuffer(zlib.decompress(chunks[b"IDAT"]), np.uint8).reshape(h, 1 + 6 * w)
    assert not raw[:, 0].any()
    return raw[:, 1:].copy().view(">u2").reshape(h, w, 3).astype(np.float64) / 65535


@pytest.mark.parametrize("bits", [8, 16])
def test_normal_map_file_round_trip(tmp_path, bits):
    W, H = 32, 16
    u, v = texel_grid(W, H)
    src = tmp_path / "h.png"
    write_image(src, 0.25 + 0.5 * u, bits=16)
    out = B.normal_map_file(src, tmp_path / "n.png", bits=bits, strength=0.5, wrap="clamp")
    rgb = read_image(out) if bits == 8 else _read_png16_rgb(out)
    assert rgb.shape == (H, W, 3)
    n = 2 * rgb[:, 1:-1].astype(np.float64) - 1
    tol = 1.5 if bits == 8 else 0.01                    # degrees: one 8-bit step is ~0.45 deg
    assert B.angle_deg(n, [-0.25, 0, 1]).max() < tol
    flat = tmp_path / "f.npy"
    np.save(flat, np.zeros((4, 4), np.float32))
    got = read_image(B.normal_map_file(flat, tmp_path / "f.png", bits=8))
    assert np.array_equal(np.rint(got * 255), np.broadcast_to([128, 128, 255], got.shape))
    with pytest.raises(InputError, match="bits"):
        B.normal_map_file(flat, tmp_path / "g.png", bits=12)


# Height sources and argument checks (cltex/bump_height.py) --------------------------------
def test_bump_height_options_and_checks(tmp_path):
    """Build options, the channel signs of every green / invert combination, and each
    check's whole message (the argument named, the limit given)."""
    from cltex import bump_height as H
    from cltex import imageio
    assert H.build_options() == ("-DCLTEX_SCHEME=2", "-DCLTEX_FILTER=0", "-DCLTEX_WRAP=0")
    assert H.build_options("analytic", "bicubic", "mirror", np.float64, 4) == (
        "-DCLTEX_SCHEME=2", "-DCLTEX_FILTER=1", "-DCLTEX_WRAP=2", "-DCLTEX_FP64", "-DCLTEX_PIX=4")
    assert H.build_options("sobel", pix=0) == ("-DCLTEX_SCHEME=3", "-DCLTEX_FILTER=0", "-DCLTEX_WRAP=0")
    signs = [H.channel_signs(g, a, b) for g in H.GREENS for a in (False, True) for b in (False, True)]
    assert signs == [(1, 1), (1, -1), (-1, 1), (-1, -1), (1, -1), (1, 1), (-1, -1), (-1, 1)]
    tex, span = H.check_height_span(np.array([[1, 4], [2, 3]], np.int64))
    assert tex.dtype == np.float32 and tex.flags.c_contiguous and span == 3.0
    assert H.check_height(np.array([[True, False]])).tolist() == [[1.0, 0.0]]
    H.check_slope(1.0, 1e12, 1000)                       # exactly SLOPE_MAX: accepted
    H.check_slope(1e27, 0.0, 1000)                       # |strength| x texels = SLOPE_MAX^2
    gb = G.plane_gbuffer(8, 8)
    bad = [
        (lambda: H.check_bump_options("g", "central", "bilinear", "repeat", 1.0),
         "gbuffer: expected a GBuffer, got str"),
        (lambda: H.check_bump_options(gb, "sideways", "bilinear", "repeat", 1.0),
         "scheme: expected one of backward, forward, central, sobel, scharr, analytic, got 'sideways'"),
        (lambda: H.check_bump_options(gb, "central", "cubic", "repeat", 1.0),
         "filter: expected one of bilinear, bicubic, got 'cubic'"),
        (lambda: H.check_bump_options(gb, "central", "bilinear", "tile", 1.0),
         "wrap: expected one of repeat, clamp, mirror, got 'tile'"),
        (lambda: H.check_bump_options(gb, "central", "bilinear", "repeat", "1"),
         "strength: expected a number, got '1'"),
        (lambda: H.channel_signs("vulkan", False, False),
         "green: expected one of opengl, directx, got 'vulkan'"),
        (lambda: H.check_height_span(np.zeros(4), "bumps"), "bumps: expected a 2-d array, got shape (4,)"),
        (lambda: H.check_height_span(np.zeros(4)), "height: expected a 2-d array, got shape (4,)"),
        (lambda: H.check_height_span(np.zeros((2, 0)), "bumps"),
         "bumps: expected at least 1 values, got shape (2, 0)"),
        (lambda: H.check_height_span(np.array([[1.0, np.nan]]), "bumps"),
         "bumps: expected finite float32 values, got NaN, infinity or a value beyond 3.4e38"),
        (lambda: H.check_height(np.array([[1.0, 1e39]])),
         "height: expected finite float32 values, got NaN, infinity or a value beyond 3.4e38"),
        (lambda: H.check_height(np.array([["a"]]), "bumps"),
         "bumps: expected a numeric array, got dtype <U1"),
        (lambda: H.check_slope(1e28, 0.0, 1000),
         "strength: expected |strength| x texels <= 1e+30, got 1e+28 x 1000"),
        (lambda: H.check_slope(1.0, 1.01e12, 1000),
         "strength: expected |strength| x height range x texels <= 1e+15 (float32 normals "
         "overflow past it), got 1 x 1.01e+12 x 1000 = 1.01e+15"),
        (lambda: H.NoiseHeight(space="tangent"), "space: expected one of position, uv, got 'tangent'"),
        (lambda: H.NoiseHeight(scale="a"), "scale: expected a number, got 'a'"),
    ]
    for call, message in bad:
        with pytest.raises(InputError) as info:
            call()
        assert str(info.value) == message
    # a colour PNG is read as its luma (Rec. 709: pure red is 0.2126), a named error else
    rgb = np.zeros((4, 6, 3), np.float32)
    rgb[..., 0] = 1.0
    imageio.write_image(tmp_path / "red.png", rgb, bits=16)
    h = H.load_height(tmp_path / "red.png")
    assert h.shape == (4, 6) and h.dtype == np.float32
    np.testing.assert_allclose(h, 0.2126, atol=1e-4)
    np.save(tmp_path / "nan.npy", np.full((3, 3), np.nan, np.float32))
    with pytest.raises(InputError, match=r"nan\.npy: contains NaN or infinite values"):
        H.load_height(tmp_path / "nan.npy")


def test_uv_height_is_float64_of_the_gbuffer_uv():
    from cltex import bump_height as H
    gb = G.plane_gbuffer(8, 8)
    seen = []
    d, du, dv = H.UVHeight(lambda u, v: (seen.append(u.dtype) or np.float32(1.5) * u, 2, v)).evaluate(gb)
    assert seen == [np.float64] and d.dtype == du.dtype == dv.dtype == np.float64
    assert d.shape == du.shape == gb.shape and np.all(du == 2)
    np.testing.assert_array_equal(dv, gb.uv[..., 1].astype(np.float64))


@pytest.mark.parametrize("lattice, pattern", [("hash", "fbm"), ("perlin", "turbulence"),
                                              ("hash", "marble")])
def test_noise_height_on_the_device_is_evaluate(runtime, lattice, pattern):
    """bump.height_planes' device path (kernels/noise.cl noise_height on the device G-buffer,
    for a solid NoiseHeight in float32) against NoiseHeight.evaluate on the host: the same
    height values bit for bit (the same float32 points and split), the derivatives within
    float32 products, 0 at misses; a NaN position or a point past float32 reach takes the
    host path, which names it."""
    from cltex import bump_height as H
    from cltex.bump import height_planes
    from cltex.device import scratch
    from cltex.gbuffer_device import device_gbuffer
    from cltex.noise import Noise, noise_lanes

    nz = Noise(octaves=4, frequency=22.0, lattice=lattice, pattern=pattern)
    if noise_lanes(nz, np.float32, runtime) == 1:
        pytest.skip("this device takes float32 points one at a time: the host path")
    gb = G.sphere_gbuffer(61, 47)               # an odd size: a partial last block of lanes
    hit = gb.mask > 0.5
    height = H.NoiseHeight(nz, "position", 1.3)
    want = height.evaluate(gb, runtime=runtime, dtype=np.float32)
    dg = device_gbuffer(runtime, gb)
    buf = height_planes(runtime, dg, gb, height, "analytic", "bilinear", "repeat")
    try:
        got = runtime.from_device(buf, (dg.pad + 3 * dg.npix,), np.float32)[dg.pad:]
    finally:
        scratch(runtime).give(buf)
    d, du, dv = got.reshape(3, *gb.shape)
    np.testing.assert_array_equal(d, want[0])
    for g, w in ((du, want[1]), (dv, want[2])):
        assert np.abs(g - w).max() <= 2e-6 * np.abs(w).max()
        assert not g[~hit].any() and np.abs(g[hit]).max() > 0.1
    # the host path's checks still speak
    bad = G.GBuffer(**{k: np.array(getattr(gb, k)) for k in
                       ("position", "normal", "p_u", "p_v", "uv", "depth", "mask", "view_dir")})
    far = bad.position.copy()
    far[hit] *= np.float32(1e9)
    far_gb = G.GBuffer(**{**{k: getattr(bad, k) for k in ("normal", "p_u", "p_v", "uv", "depth",
                                                           "mask", "view_dir")}, "position": far})
    with pytest.raises(InputError, match="points"):
        height_planes(runtime, device_gbuffer(runtime, far_gb), far_gb, height, "analytic",
                      "bilinear", "repeat")
    nan = bad.position.copy()
    nan[np.argwhere(hit)[0][0], np.argwhere(hit)[0][1]] = np.nan
    nan_gb = G.GBuffer.from_kernel(**{**{k: getattr(bad, k) for k in (
        "normal", "p_u", "p_v", "uv", "depth", "mask", "view_dir")}, "position": nan})
    with pytest.raises(InputError):
        height_planes(runtime, device_gbuffer(runtime, nan_gb), nan_gb, height, "analytic",
                      "bilinear", "repeat")


@pytest.mark.parametrize("space, scale", [("position", 1.7), ("uv", 3.0)])
def test_noise_height_is_the_noise_and_its_gradient(space, scale):
    """NoiseHeight.evaluate against noise_at itself: "position" d = N(s p), d_u = s grad .
    p_u, d_v = s grad . p_v; "uv" d = N(s uv), (d_u, d_v) = s grad; 0 at misses; no hit at
    all gives zeros."""
    from cltex import bump_height as H
    from cltex.noise import Noise, noise_at
    gb = G.sphere_gbuffer(24, 20)
    hit = gb.mask > 0.5
    assert 0.3 < hit.mean() < 0.9
    nz = Noise(octaves=3, frequency=2.0)
    d, du, dv = H.NoiseHeight(nz, space, scale).evaluate(gb)
    src = gb.position if space == "position" else gb.uv
    val, grad = noise_at(src[hit] * np.float32(scale), nz, gradient=True)
    grad = grad.astype(np.float64) * scale
    if space == "position":
        want_u = np.einsum("ij,ij->i", grad, gb.p_u[hit])
        want_v = np.einsum("ij,ij->i", grad, gb.p_v[hit])
    else:
        want_u, want_v = grad[:, 0], grad[:, 1]
    np.testing.assert_array_equal(d[hit], val)
    np.testing.assert_allclose(du[hit], want_u, rtol=1e-6, atol=1e-12)   # float32 products
    np.testing.assert_allclose(dv[hit], want_v, rtol=1e-6, atol=1e-12)
    assert not (d[~hit].any() or du[~hit].any() or dv[~hit].any())
    assert np.abs(du[hit]).max() > 0.1 and np.abs(dv[hit]).max() > 0.1
    empty = G.GBuffer(**{k: np.zeros_like(getattr(gb, k)) for k in
                         ("position", "normal", "p_u", "p_v", "uv", "depth", "mask", "view_dir")})
    for a in H.NoiseHeight(nz, space, scale).evaluate(empty):
        assert a.shape == gb.shape and not a.any()

