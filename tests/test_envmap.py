"""Environment maps: the OpenGL face table, projections and their inverses, the kernels
against the float64 reference, seamless filtering, conversions and bad input."""

import numpy as np
import pytest

from cltex import envmap as E
from cltex import envmap_reference as R
from cltex.envmap_maps import require_cube, require_env
from cltex.errors import InputError

RNG = np.random.default_rng(4)


def smooth(d):
    """A smooth RGB function of direction (continuous over the sphere)."""
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([0.5 + 0.3 * x + 0.1 * y * z, 0.4 + 0.2 * y - 0.1 * x * x, 0.6 + 0.25 * z * x], -1)


def smooth_env(projection, size):
    dirs = E.texel_directions(projection, size)
    return E.EnvMap(projection, np.moveaxis(smooth(dirs), -1, 0))


def random_directions(n):
    return RNG.normal(size=(n, 3))


# The face table --------------------------------------------------------------------------
@pytest.mark.parametrize("d, face, s, t", [
    ((1, 0.5, -0.25), "+X", 0.625, 0.25),
    ((-0.3, 0.2, -1), "-Z", 0.65, 0.4),
    ((0.1, -2, 0.4), "-Y", 0.525, 0.4),
    ((0.5, 1, 0.5), "+Y", 0.75, 0.75),
])
def test_worked_examples_of_the_face_table(d, face, s, t):
    """conventions.md section 2 (OpenGL 4.6, cube-map face selection)."""
    f, ss, tt = R.cube_face_st(np.array([d], float))
    assert R.FACES[f[0]] == face
    assert ss[0] == pytest.approx(s, abs=1e-15) and tt[0] == pytest.approx(t, abs=1e-15)


def test_worked_examples_sampled_on_the_device_hit_the_right_texel():
    n = 8
    cube = np.arange(6 * n * n, dtype=np.float32).reshape(1, 6, n, n)
    env = E.EnvMap("cube", cube)
    d = np.array([(1, 0.5, -0.25), (-0.3, 0.2, -1), (0.1, -2, 0.4), (0.5, 1, 0.5)])
    expect = [(0, 2, 5), (5, 3, 5), (3, 3, 4), (2, 6, 6)]   # (face, floor(t N), floor(s N))
    got = E.sample(env, d, "nearest")[:, 0]
    assert got.tolist() == [(f * n + r) * n + c for f, r, c in expect]


def test_ties_are_deterministic_and_zero_is_rejected():
    f, _, _ = R.cube_face_st(np.array([(1, 1, 1), (-1, 1, 1), (0, -1, 1), (-0.0, 0, 0.0 + 1e-300)]))
    assert [R.FACES[i] for i in f] == ["+X", "-X", "-Y", "+Z"]
    with pytest.raises(InputError, match="directions: zero-length direction at index 1"):
        R.cube_face_st(np.array([(1, 0, 0), (0, 0, 0)]))
    env = E.procedural("room", 4)
    with pytest.raises(InputError, match="directions: zero-length"):
        E.sample(env, np.zeros((2, 3)))
    with pytest.raises(InputError, match="directions: expected finite"):
        E.sample(env, np.array([[np.nan, 0, 1]]))
    with pytest.raises(InputError, match=r"directions: expected shape \(\.\.\., 3\)"):
        E.sample(env, np.ones((4, 2)))


def test_exact_ties_on_the_device_follow_the_convention():
    """Directions on cube edges and corners (|x| = |y|, |x| = |z|, |y| = |z|, all three;
    every sign, -0.0 among the others, three lengths) sampled through the kernels: X wins
    ties over Y and Z, Y over Z, r >= 0 is the + face (docs/conventions.md section 6), as
    the float64 reference says. The faces hold different random texels, so another face
    (or the next texel) reads another value: nearest is exact, bilinear (GL LINEAR,
    each face clamped to its edge: a tie picks which edge) within float32 rounding
    (measured 1.7e-7). Seamless filtering reads the same texels from either side of an
    edge, so it cannot tell and is not asserted here."""
    n = 8
    env = E.EnvMap("cube", RNG.random((3, 6, n, n)).astype(np.float32))
    d = []
    for a in (1.0, -1.0):
        for b in (1.0, -1.0):
            for c in (0.3, -0.3, 0.55, 0.0, -0.0):
                d += [(a, b, c), (a, c, b), (c, a, b)]
            d += [(a, b, 1.0), (a, b, -1.0)]
    d = np.array(d)
    d = np.concatenate([d, 0.5 * d, 3.0 * d])
    assert np.signbit(d).sum() > np.sum(d < 0)          # -0.0 is among the components
    face, s, t = R.cube_face_st(d)
    ax = np.abs(d)
    assert np.all(face[(ax[:, 0] == ax.max(1))] < 2)     # every tie with X went to X
    assert np.all((s == 0) | (s == 1) | (t == 0) | (t == 1))  # all on a face edge
    np.testing.assert_array_equal(E.sample(env, d, "nearest"),
                                  R.sample_cube(env.data, d, "nearest").astype(np.float32))
    got = E.sample(env, d, "bilinear")
    assert np.abs(got - R.sample_cube(env.data, d, "bilinear")).max() < 1e-6


def test_direction_texel_direction_round_trip():
    n = 32
    face = np.repeat(np.arange(6), n * n)
    row = np.tile(np.repeat(np.arange(n), n), 6)
    col = np.tile(np.arange(n), 6 * n)
    d = R.cube_texel_direction(face, row, col, n)
    f2, r2, c2 = R.cube_texel(d * RNG.uniform(0.1, 10, (len(d), 1)), n)
    assert np.array_equal(f2, face) and np.array_equal(r2, row) and np.array_equal(c2, col)
    d = random_directions(2000)
    f, s, t = R.cube_face_st(d)
    back = R.cube_direction(f, s, t)
    assert np.abs(back - d / np.linalg.norm(d, axis=1, keepdims=True)).max() < 1e-14


def test_texel_solid_angles_sum_to_4pi():
    assert 6 * R.cube_texel_solid_angle(16).sum() == pytest.approx(4 * np.pi, rel=1e-12)


@pytest.mark.parametrize("projection", ["latlong", "sphere", "angular"])
def test_2d_projection_round_trips(projection):
    d = random_directions(5000)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    for axes in (E.LATLONG_AXES if projection == "latlong" else ["y_up"]):
        u, v = R.image_uv(projection, d, axes)
        assert np.all((u >= 0) & (u <= 1) & (v >= 0) & (v <= 1))
        back = R.image_direction(projection, u, v, axes)
        keep = d[:, 2] > -0.999 if projection == "sphere" else slice(None)   # rim: ill-conditioned
        assert np.abs(back - d)[keep].max() < 1e-6


def test_latlong_axes_as_documented():
    d = np.array([(0, 0, 1), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, 0, -1.0)])
    u, v = R.latlong_uv(d)
    np.testing.assert_allclose(u[:4], [0.5, 0.75, 0.25, 0.5])
    np.testing.assert_allclose(v[:4], [0.5, 0.5, 0.5, 0.0])
    assert u[4] in (0.0, 1.0)
    u, v = R.latlong_uv(np.array([(1, 0, 0), (0, -1, 0), (0, 0, 1.0)]), "z_up")   # Blender
    np.testing.assert_allclose(u, [0.5, 0.75, 0.5])
    np.testing.assert_allclose(v, [0.5, 0.5, 0.0], atol=1e-15)   # +Z is straight up
    u, _ = R.latlong_uv(np.array([(1.0, 0, 0)]), "y_up_mirrored")
    assert u[0] == pytest.approx(0.25)


def test_disc_map_formulas():
    # GL sphere map: r = +z is the centre; r = +x lands at s = 1/2 + 1/(2 sqrt 2)
    s, t = R.sphere_map_st(np.array([(0, 0, 1.0), (1, 0, 0), (0, 1, 0)]))
    np.testing.assert_allclose(s, [0.5, 0.5 + 1 / (2 * np.sqrt(2)), 0.5])
    np.testing.assert_allclose(t, [0.5, 0.5, 0.5 + 1 / (2 * np.sqrt(2))])
    # Debevec angular map: 90 degrees off +z is half way to the rim
    u, v = R.angular_uv(np.array([(1, 0, 0.0), (0, -1, 0), (0, 0, 1)]))
    np.testing.assert_allclose(u, [0.75, 0.5, 0.5])
    np.testing.assert_allclose(v, [0.5, 0.25, 0.5])


@pytest.mark.parametrize("projection", ["cube", "latlong", "sphere", "angular"])
def test_singular_directions_are_finite(projection):
    sing = np.array([(0, 0, -1.0), (0, 0, 1), (0, 1, 0), (0, -1, 0), (0, 1e-30, -1), (1e-30, 0, 1)])
    env = smooth_env(projection, 16)
    for f in E.FILTERS:
        got = E.sample(env, sing, f)
        assert np.all(np.isfinite(got))
    # the exact singular directions agree with the reference (the near ones pick other
    # points of the rim circle in float32: the same direction, so any is right)
    got = E.sample(env, sing[:4], "bilinear")
    np.testing.assert_allclose(got, R.sample(projection, env.data, sing[:4], "bilinear"), atol=2e-5)
    if projection != "cube":
        u, v = R.image_uv(projection, sing)
        assert np.all(np.isfinite(u) & np.isfinite(v))
        assert np.all(np.isfinite(R.image_direction(projection, np.array([0.5, 1.0, 0.0]),
                                                    np.array([0.5, 0.5, 0.0]))))


# Kernels against the reference ----------------------------------------------------------
def test_nearest_sampling_is_exact():
    n = 24
    env = E.EnvMap("cube", RNG.random((3, 6, n, n)))
    d = random_directions(20000)
    _, s, t = R.cube_face_st(d)
    frac = np.minimum(np.abs(s * n - np.round(s * n)), np.abs(t * n - np.round(t * n)))
    away = frac > 1e-4                   # float32 cannot decide texel boundaries exactly
    got = E.sample(env, d, "nearest")
    assert away.mean() > 0.99
    assert np.array_equal(got[away], R.sample_cube(env.data, d, "nearest")[away].astype(np.float32))
    centres = R.cube_texel_direction(*np.unravel_index(np.arange(6 * n * n), (6, n, n)), n)
    assert np.array_equal(E.sample(env, centres, "nearest"), np.moveaxis(env.data, 0, -1).reshape(-1, 3))


@pytest.mark.parametrize("projection", ["cube", "latlong", "sphere", "angular"])
@pytest.mark.parametrize("filter", ["bilinear", "seamless"])
def test_bilinear_against_the_float64_reference(projection, filter):
    shape = {"cube": (3, 6, 20, 20), "latlong": (3, 20, 40)}.get(projection, (3, 20, 20))
    env = E.EnvMap(projection, RNG.random(shape))
    d = random_directions(20000)
    want = R.sample(projection, env.data, d, filter)
    got = E.sample(env, d, filter)
    assert np.abs(got - want).max() < 5e-6        # float32 coordinates, values in [0, 1]


def test_fp64_kernel_variant_matches_the_reference(fp64):
    env = E.EnvMap("cube", RNG.random((2, 6, 9, 9)))
    d = random_directions(5000)
    got = E.sample(env, d, "seamless", dtype=np.float64)
    # 1e-7: the padded ring stores the corner means of three texels in float32
    assert np.abs(got - R.sample_cube(env.data, d, "seamless")).max() < 1e-7


def test_seamless_neighbours_match_the_geometric_neighbour():
    """The integer edge construction against 'push the texel centre off the face and
    select the face again', for every texel one past an edge of a 7x7 cube."""
    n = 7
    for f in range(6):
        for i in range(-1, n + 1):
            for j in range(-1, n + 1):
                oi, oj = not 0 <= i < n, not 0 <= j < n
                if oi == oj:
                    continue
                f2, i2, j2, corner = R.seamless_texel(f, i, j, n)
                row = R.FACE_TABLE[f]
                v = np.zeros(3)
                v[row[0]] = row[1]
                v[row[2]] = row[3] * (2 * (i + 0.5) / n - 1)
                v[row[4]] = row[5] * (2 * (j + 0.5) / n - 1)
                g = R.cube_texel(v[None], n)
                assert (f2, j2, i2) == (g[0][0], g[1][0], g[2][0]) and not corner


# Seamless filtering -----------------------------------------------------------------------
def _edge_walk(edge_dir, across, n_steps=401):
    """Directions on an arc that crosses a cube edge (or corner) at its middle."""
    t = np.linspace(-1, 1, n_steps)[:, None] * 0.02
    return np.asarray(edge_dir, float) + t * np.asarray(across, float)


@pytest.mark.parametrize("where, across", [
    ((1, 0, 1), (1, 0.3, -1)),       # the +X / +Z edge
    ((0, 1, -1), (0.2, 1, 1)),       # +Y / -Z
    ((-1, -1, 0), (1, -1, 0.4)),     # -X / -Y
    ((1, 1, 1), (1, -0.5, -0.5)),    # a corner
    ((-1, 1, -1), (0.3, 1, -1.3)),   # another corner
])
def test_no_step_across_edges_and_corners_with_seamless(where, across):
    n = 16
    env = smooth_env("cube", n)
    d = _edge_walk(where, across)
    seam = E.sample(env, d, "seamless")
    plain = E.sample(env, d, "bilinear")
    exact = smooth(d)
    # texel gradient: how much the function changes over one sample step, from the exact values
    grad = np.abs(np.diff(exact, axis=0)).max()
    step_seam = np.abs(np.diff(seam, axis=0)).max()
    step_plain = np.abs(np.diff(plain, axis=0)).max()
    assert step_seam < 3 * grad + 1e-6, (step_seam, grad)
    assert step_plain > 5 * step_seam, (step_plain, step_seam)


def test_corner_texel_is_the_mean_of_the_three():
    n = 4
    cube = np.zeros((1, 6, n, n), np.float32)
    cube[0, 0, 0, 0] = 3.0       # +X, top-left texel: the corner (x, y, z) = (1, 1, 1)
    cube[0, 2, n - 1, n - 1] = 6.0   # +Y bottom-right: the same corner
    cube[0, 4, 0, n - 1] = 9.0   # +Z top-right: the same corner
    got = E.sample(E.EnvMap("cube", cube), np.array([(1.0, 1, 1)]), "seamless")
    assert got[0, 0] == pytest.approx(6.0, abs=1e-5)   # every face sees (3 + 6 + 9)/3


# Conversions --------------------------------------------------------------------------------
def test_latlong_to_cube_to_latlong_within_stated_error():
    """Smooth content, 256x128 -> 64^2 cube -> 256x128: max error < 2e-3 (bilinear twice)."""
    src = smooth_env("latlong", 128)
    back = E.to_latlong(E.to_cube(src, 64), 128)
    err = np.abs(back.data - src.data)
    assert err.max() < 2e-3 and err.mean() < 2e-4


@pytest.mark.parametrize("to", ["cube", "latlong", "sphere", "angular"])
def test_conversions_reproduce_the_function(to):
    src = smooth_env("cube", 48)
    out = E.convert(src, to, 40)
    dirs = E.texel_directions(to, 40)
    want = np.moveaxis(smooth(dirs), -1, 0)
    mask = np.ones(out.data.shape[1:], bool)
    if to in ("sphere", "angular"):
        u = (np.arange(40) + 0.5) / 20 - 1
        rr = u[None, :] ** 2 + u[:, None] ** 2
        mask = rr < 0.9                               # the rim is a single direction, blurred
        assert np.all(out.data[:, rr > 1.25] == 0)   # wholly outside the disc: 0
    assert np.abs(out.data - want)[:, mask].max() < 5e-3


def test_shrinking_averages_over_the_solid_angle():
    """A 4x4-per-face checker room shrunk to a 4x4 cube: every output texel covers one
    whole check, so it must be that check's colour, not an aliased mixture."""
    big = E.procedural("room", 128)
    assert E.supersample_factor(big, "cube", 4) == 16
    small = E.to_cube(big, 4)
    want = E.procedural("room", 4)
    assert np.abs(small.data - want.data).max() < 0.02


def _asymmetric_cube(n, seed=5):
    """A cube whose radiance has no mirror symmetry and depends strongly on latitude
    (most of it near +Y, where lat-long texels are smallest), times 10% texel noise."""
    d = E.texel_directions("cube", n)
    x, y, z = np.moveaxis(d / np.linalg.norm(d, axis=-1, keepdims=True), -1, 0)
    L = np.stack([np.exp(3 * y) * (1 + 0.3 * x), 1 + 0.8 * y ** 3 + 0.3 * x * z,
                  np.where(y > 0.9, 4.0, 0.2) + 0.1 * z])
    noise = 1 + 0.1 * np.random.default_rng(seed).random(L.shape)
    return E.EnvMap("cube", (L * noise).astype(np.float32))


def test_shrinking_to_latlong_keeps_the_solid_angle_mean():
    """The integral of radiance over the sphere, sum L(texel) x solid angle(texel), is kept
    by a supersampled cube -> lat-long conversion: each lat-long texel averages its k x k
    subsamples weighted by cos(latitude). Lat-long row r spans latitudes lat_r..lat_r+1,
    solid angle dphi (sin lat_r - sin lat_r+1) per texel. Measured relative error 1.8e-6,
    2.6e-5 and 3.3e-4 (the blue cap's sharp edge); unweighted subsamples give 6.4e-3 and
    1.7e-2 on the red and blue channels (their radiance grows towards the +Y pole)."""
    src = _asymmetric_cube(64)
    h = 16
    k = E.supersample_factor(src, "latlong", h)
    assert k == 7
    ll = E.to_latlong(src, h)
    lat = np.pi * (0.5 - np.arange(h + 1) / h)
    row = (np.sin(lat[:-1]) - np.sin(lat[1:])) * (2 * np.pi / (2 * h))
    assert row.sum() * 2 * h == pytest.approx(4 * np.pi, rel=1e-12)
    target = (ll.data * row[None, :, None]).sum(axis=(1, 2))
    source = (src.data * R.cube_texel_solid_angle(64)).sum(axis=(1, 2, 3))
    np.testing.assert_allclose(target, source, rtol=1e-3)


def _subsamples(to, size, k):
    """Directions (M, 3) of the k x k subsample centres of every texel of the ``to`` grid
    of ``size`` (``convert``'s docstring), and their solid angle per unit of map area,
    shaped (grid..., k * k): cube 1 / (1 + a^2 + b^2)^(3/2) (a, b the face coordinates in
    [-1, 1]), lat-long cos(latitude), sphere map 1 inside the disc, angular map
    sin(pi r) / r (r the radius in [0, 1]); 0 outside a disc."""
    w = 2 * size if to == "latlong" else size
    o = (np.arange(k) + 0.5) / k
    if to == "cube":
        f, iy, ix, q, p = np.meshgrid(np.arange(6), np.arange(size), np.arange(w), o, o,
                                      indexing="ij")
        s, t = (ix + p) / w, (iy + q) / size
        d = R.cube_direction(f.ravel(), s.ravel(), t.ravel())
        wgt = (1 + (2 * s - 1) ** 2 + (2 * t - 1) ** 2) ** -1.5
        return d, wgt.reshape(6, size, w, k * k)
    iy, ix, q, p = np.meshgrid(np.arange(size), np.arange(w), o, o, indexing="ij")
    u, v = (ix + p) / w, (iy + q) / size
    d = R.image_direction(to, u.ravel(), v.ravel())
    r = np.hypot(2 * u - 1, 1 - 2 * v)
    wgt = {"latlong": lambda: np.cos(np.pi * (0.5 - v)),
           "sphere": lambda: (r <= 1) * 1.0,
           "angular": lambda: (r <= 1) * np.sin(np.pi * r) / np.maximum(r, 1e-300)}[to]()
    return d, wgt.reshape(size, w, k * k)


@pytest.mark.parametrize("to, size, k, tol", [
    ("latlong", 16, 4, 2e-6), ("cube", 8, 4, 2e-6), ("sphere", 16, 4, 4e-6),
    ("angular", 16, 7, 5e-5)])
def test_supersampled_conversion_is_the_solid_angle_weighted_mean(to, size, k, tol):
    """Each texel of a supersampled conversion is the mean of its k x k seamless lookups
    weighted by their solid angle (float64 here). Measured 3e-7 (lat-long), 1.4e-7 (cube),
    7e-7 (sphere) and 1e-5 (angular: the rim); unweighted means differ by 0.15 (lat-long),
    0.02 (cube) and 0.16 (angular) on random texels."""
    src = E.EnvMap("cube", RNG.random((3, 6, 32, 32)).astype(np.float32))
    assert E.supersample_factor(src, to, size) == k
    got = E.convert(src, to, size).data
    d, wgt = _subsamples(to, size, k)
    vals = R.sample_cube(src.data, d, "seamless").reshape(wgt.shape + (3,))
    total = wgt.sum(-1)[..., None]
    want = np.moveaxis((vals * wgt[..., None]).sum(-2) / np.where(total > 0, total, 1), -1, 0)
    assert np.abs(got - want).max() < tol


def test_layouts_round_trip_and_vertical_cross_rotates_minus_z(tmp_path):
    env = E.EnvMap("cube", RNG.random((3, 6, 8, 8)))
    for layout in ("hcross", "vcross", "strip", "vstrip"):
        img = E.to_layout(env, layout)
        assert np.array_equal(E.from_layout(img, layout).data, env.data)
    v = E.to_layout(env, "vcross")
    np.testing.assert_array_equal(v[24:32, 8:16], env.faces()[5][::-1, ::-1])
    h = E.to_layout(env, "hcross")
    np.testing.assert_array_equal(h[8:16, 24:32], env.faces()[5])
    paths = E.save(env, tmp_path / "c.npy", "hcross")
    assert np.allclose(E.load(paths[0]).data, env.data)
    E.save(env, str(tmp_path / "{face}.npy"), "faces")
    assert np.allclose(E.load(str(tmp_path / "{face}.npy")).data, env.data)


def test_png_is_decoded_from_srgb_to_linear(tmp_path):
    env = E.EnvMap("latlong", np.full((3, 8, 16), 0.2, np.float32))
    path = E.save(env, tmp_path / "l.png")[0]
    from cltex import imageio
    stored = imageio.read_image(path)
    assert stored.mean() == pytest.approx(E.linear_to_srgb(0.2), abs=1 / 255)
    assert E.load(path).data.mean() == pytest.approx(0.2, abs=3e-3)


def test_convert_file_writes_each_target(tmp_path):
    src = tmp_path / "sky.npy"
    E.save(E.procedural("sky", 16, "latlong"), src)
    for to, shape in (("cross", (48, 64, 3)), ("strip", (16, 96, 3)), ("latlong", (16, 32, 3)),
                      ("sphere", (16, 16, 3)), ("angular", (16, 16, 3))):
        out = E.convert_file(src, tmp_path / f"{to}.npy", to, 16)
        assert np.load(out[0]).shape == shape


def test_procedural_environments_as_documented():
    """The sky at documented points (+Y up): straight up the zenith colour, below the
    horizon the ground, on the horizon line half of each, above it horizon + (zenith -
    horizon) sqrt(y); the sun disc adds ``sun_intensity`` x (1, 0.95, 0.85), fully within
    ``sun_radius_deg``, fading over the next degree (half at radius + 0.5). The room: the
    unit box's walls in checks of ``squares`` (parity of the check indices), each wall
    its tint, the other checks 0.08."""
    zenith, horizon = np.array(E.SKY_ZENITH), np.array(E.SKY_HORIZON)
    ground = np.array(E.SKY_GROUND)
    y, low = 0.05, 0.01                 # blend = clip(20 y + 1/2, 0, 1): 1 at y, 0.7 at low
    d = np.array([(0, 1.0, 0), (0, -1.0, 0), (1.0, 0, 0), (np.sqrt(1 - y * y), y, 0),
                  (np.sqrt(1 - low * low), low, 0)])
    above = lambda t: horizon + (zenith - horizon) * np.sqrt(t)
    want = np.stack([zenith, ground, (ground + horizon) / 2, above(y),
                     0.3 * ground + 0.7 * above(low)])
    np.testing.assert_allclose(E.sky_radiance(d), want, rtol=1e-12)
    sun = np.array(E.SUN_DIRECTION) / np.linalg.norm(E.SUN_DIRECTION)
    side = np.cross(sun, [0, 1.0, 0])
    side /= np.linalg.norm(side)
    rot = lambda deg: np.cos(np.radians(deg)) * sun + np.sin(np.radians(deg)) * side
    dirs = np.array([sun, rot(2.5), rot(3.25), rot(3.5), rot(4.0)])
    base = E.sky_radiance(dirs, sun_intensity=0.0)
    extra = E.sky_radiance(dirs, sun_intensity=8.0) - base
    np.testing.assert_allclose(extra / (8.0 * np.array([1.0, 0.95, 0.85])),
                               np.repeat([[1.0], [1.0], [0.25], [0.0], [0.0]], 3, 1), atol=1e-9)
    np.testing.assert_allclose(E.sky_radiance(dirs[:1])[0] - base[0],
                               E.SUN_INTENSITY * np.array([1.0, 0.95, 0.85]))
    small = E.sky_radiance(dirs, sun_radius_deg=1.0, sun_intensity=8.0) - base
    assert small[1:].max() == 0 and small[0, 0] == pytest.approx(8.0)
    other = E.sky_radiance(np.array([[0, 1.0, 0]]), sun=(0, 1, 0), sun_intensity=2.0)
    np.testing.assert_allclose(other[0], zenith + 2.0 * np.array([1.0, 0.95, 0.85]))
    # the room: +X wall at (p_y, p_z) = (0.1, 0.2) is check (3, 2, 2), parity 1: the +X tint
    room = E.room_radiance(np.array([(1.0, 0.1, 0.2), (1.0, -0.6, 0.2), (2.0, -0.8, 0.4),
                                     (0.3, -0.2, -1.0), (0.3, 1.0, 0.6)]))
    np.testing.assert_allclose(room, [[.9, .3, .3], [.9, .3, .3], [.08] * 3, [.9, .8, .3],
                                      [.08] * 3])
    two = E.room_radiance(np.array([(1.0, 0.1, 0.2), (1.0, -0.1, 0.2)]), squares=2)
    np.testing.assert_allclose(two, [[.9, .3, .3], [.08] * 3])
    np.testing.assert_allclose(E.procedural("room", 2, squares=1).data, 0.08)
    with pytest.raises(InputError) as info:
        E.procedural("forest", 4)
    assert str(info.value) == "name: expected one of sky, room, got 'forest'"


def test_procedural_environments():
    sky = E.sky_radiance(np.array([E.SUN_DIRECTION, (0, 1, 0), (0, -1, 0)]))
    assert sky[0].min() > 10 and sky[1, 2] > sky[1, 0] and sky[2].max() < 0.3
    room = E.procedural("room", 8)
    assert np.isclose(room.data, 0.08).mean() == pytest.approx(0.5, abs=0.05)
    assert room.data.max() == pytest.approx(0.9)


# Bad input ------------------------------------------------------------------------------------
def test_bad_inputs_name_the_input(tmp_path):
    face = np.zeros((8, 8, 3))
    with pytest.raises(InputError, match=r"faces\[\+Y\]: a cube face must be square"):
        E.from_faces([face, face, np.zeros((8, 9, 3)), face, face, face])
    with pytest.raises(InputError, match=r"faces\[-Z\]: all faces must have the same size"):
        E.from_faces([face] * 5 + [np.zeros((4, 4, 3))])
    with pytest.raises(InputError, match="faces: expected six face images"):
        E.from_faces([face] * 5)
    with pytest.raises(InputError, match="img: a hcross image needs width:height = 4:3"):
        E.from_layout(np.zeros((30, 32, 3)), "hcross", name="img")
    with pytest.raises(InputError, match="a vcross image needs width:height = 3:4"):
        E.from_layout(np.zeros((32, 32, 3)), "vcross")
    with pytest.raises(InputError, match="lat-long image needs width = 2 x height"):
        E.from_image(np.zeros((10, 30, 3)), "latlong")
    bad = tmp_path / "odd.npy"
    np.save(bad, np.zeros((10, 13, 3), np.float32))
    with pytest.raises(InputError, match="odd.npy: cannot tell the layout of a 13x10 image"):
        E.load(bad)
    env = E.procedural("room", 4)
    with pytest.raises(InputError, match="filter: expected one of"):
        E.sample(env, np.ones((1, 3)), "cubic")
    with pytest.raises(InputError, match="to: expected one of"):
        E.convert(env, "mercator", 8)
    with pytest.raises(InputError, match="size: expected an integer"):
        E.convert(env, "cube", 0)
    with pytest.raises(InputError, match="latlong_axes: expected one of"):
        E.EnvMap("latlong", np.zeros((3, 4, 8)), "x_up")


_FACE = np.zeros((4, 4, 3))
_LL = lambda: E.EnvMap("latlong", np.zeros((3, 4, 8)))
BAD_MAPS = [   # (the call, its one-line message, whole): the message format is the API's
    (lambda: E.EnvMap("mercator", np.zeros((3, 4, 8))),
     "projection: expected one of cube, latlong, sphere, angular, got 'mercator'"),
    (lambda: E.EnvMap("cube", np.zeros((3, 6, 4))),
     "data: expected planar (C, 6, N, N) with C in 1..4 for a cube map, got shape (3, 6, 4)"),
    (lambda: E.EnvMap("cube", np.zeros((5, 6, 4, 4))),
     "data: expected planar (C, 6, N, N) with C in 1..4 for a cube map, got shape (5, 6, 4, 4)"),
    (lambda: E.EnvMap("latlong", np.zeros((0, 4, 8))),
     "data: expected planar (C, H, W) with C in 1..4 for a latlong map, got shape (0, 4, 8)"),
    (lambda: E.EnvMap("cube", np.zeros((3, 5, 4, 4))),
     "data: a cube needs shape (C, 6, N, N), got (3, 5, 4, 4)"),
    (lambda: E.EnvMap("cube", np.zeros((3, 6, 4, 5))),
     "data: a cube needs shape (C, 6, N, N), got (3, 6, 4, 5)"),
    (lambda: E.EnvMap("sphere", np.zeros((3, 4, 5))), "data: a sphere map must be square, got (4, 5)"),
    (lambda: E.EnvMap("angular", np.zeros((3, 4, 5))), "data: a angular map must be square, got (4, 5)"),
    (lambda: E.EnvMap("latlong", np.zeros((3, 0, 8))), "data: expected a non-empty array of finite values"),
    (lambda: E.EnvMap("latlong", np.full((3, 4, 8), np.nan)),
     "data: expected a non-empty array of finite values"),
    (lambda: _LL().faces(), "env: faces() needs a cube map, got a latlong map"),
    (lambda: E.EnvMap("cube", np.zeros((1, 6, 2, 2))).image(),
     "env: image() needs a 2D map; use faces() or to_layout() for a cube"),
    (lambda: require_env(3, "src"), "src: expected an EnvMap, got int"),
    (lambda: require_env(None), "env: expected an EnvMap, got NoneType"),
    (lambda: require_cube(3, "src"), "src: expected an EnvMap, got int"),
    (lambda: require_cube(_LL(), "src"), "src: expected a cube map, got a latlong map"),
    (lambda: E.from_faces("x"), "faces: expected six face images (+X, -X, +Y, -Y, +Z, -Z), got str"),
    (lambda: E.from_faces([_FACE] * 7), "faces: expected six face images (+X, -X, +Y, -Y, +Z, -Z), got 7"),
    (lambda: E.from_faces(np.zeros((5, 4, 4, 3))),
     "faces: expected six face images (+X, -X, +Y, -Y, +Z, -Z), got ndarray"),
    (lambda: E.from_faces([_FACE] * 5 + [np.array([["a"]])]),
     "faces[-Z]: expected a numeric image, got dtype <U1"),
    (lambda: E.from_faces([_FACE] * 2 + [np.zeros((4, 4, 5))] + [_FACE] * 3),
     "faces[+Y]: expected an (H, W) or (H, W, 1..4) image, got shape (4, 4, 5)"),
    (lambda: E.from_faces([_FACE] * 3 + [np.zeros(4)] + [_FACE] * 2),
     "faces[-Y]: expected an (H, W) or (H, W, 1..4) image, got shape (4,)"),
    (lambda: E.from_faces([_FACE] * 4 + [np.full((4, 4), np.nan)] + [_FACE]),
     "faces[+Z]: contains NaN or infinite values"),
    (lambda: E.from_faces([_FACE] + [np.zeros((4, 5, 3))] + [_FACE] * 4),
     "faces[-X]: a cube face must be square, got 5x4 (width x height)"),
    (lambda: E.from_faces([_FACE] * 5 + [np.zeros((4, 4))]),
     "faces[-Z]: all faces must have the same size and channels; +X is (4, 4, 3), -Z is (4, 4, 1)"),
    (lambda: E.from_faces([np.zeros((4, 4))] + [_FACE] * 5),
     "faces[-X]: all faces must have the same size and channels; +X is (4, 4, 1), -X is (4, 4, 3)"),
    (lambda: E.from_layout(np.zeros((6, 8, 5)), "hcross", name="pic"),
     "pic: expected an (H, W) or (H, W, 1..4) image, got shape (6, 8, 5)"),
    (lambda: E.from_image(np.zeros((4, 8, 3), bool), "latlong", name="pano"),
     "pano: expected a numeric image, got dtype bool"),
    (lambda: E.from_layout(np.zeros((6, 8, 3)), "cross"),
     "layout: expected one of hcross, vcross, strip, vstrip, got 'cross'"),
    (lambda: E.from_layout(np.zeros((4, 25, 3)), "strip", name="pic"),
     "pic: a strip image needs width:height = 6:1 with whole square faces, got 25x4"),
    (lambda: E.from_layout(np.zeros((24, 5)), "vstrip"),
     "image: a vstrip image needs width:height = 1:6 with whole square faces, got 5x24"),
    (lambda: E.to_layout(_LL(), "hcross"), "env: expected a cube map, got a latlong map"),
    (lambda: E.to_layout(E.EnvMap("cube", np.zeros((1, 6, 2, 2))), "faces"),
     "layout: expected one of hcross, vcross, strip, vstrip, got 'faces'"),
    (lambda: E.from_image(np.zeros((4, 8, 3)), "cube"),
     "projection: expected one of latlong, sphere, angular, got 'cube'"),
    (lambda: E.from_image(np.zeros((4, 8, 3)), "sphere", name="ball"),
     "ball: a sphere map must be square, got 8x4"),
    (lambda: E.from_image(np.zeros((4, 5, 3)), "angular"), "image: a angular map must be square, got 5x4"),
    (lambda: E.from_image(np.zeros((4, 9, 3)), "latlong", name="pano"),
     "pano: a lat-long image needs width = 2 x height, got 9x4"),
    (lambda: E.from_image(np.zeros((4, 8, 3)), "latlong", "x_up"),
     "latlong_axes: expected one of y_up, y_up_mirrored, z_up, got 'x_up'"),
]


@pytest.mark.parametrize("call, message", BAD_MAPS, ids=range(len(BAD_MAPS)))
def test_bad_maps_give_their_whole_message(call, message):
    with pytest.raises(InputError) as info:
        call()
    assert str(info.value) == message


def test_maps_from_arrays():
    """from_faces takes a list, a tuple or one (6, N, N[, C]) array, (N, N) faces as one
    channel; the data is planar float32; sizes and channels as stated."""
    rgba = E.from_faces(RNG.random((6, 3, 3, 4)))
    assert rgba.channels == 4
    lay = E.to_layout(rgba, "strip")
    assert lay.dtype == np.float32 and lay.shape == (3, 18, 4)
    assert E.from_image(RNG.random((4, 4)), "sphere").latlong_axes == "y_up"
    faces = RNG.random((6, 5, 5, 2))
    env = E.from_faces(faces)
    assert env.data.dtype == np.float32 and env.data.shape == (2, 6, 5, 5)
    np.testing.assert_array_equal(env.data, np.moveaxis(faces, -1, 0).astype(np.float32))
    assert (env.size, env.channels) == (5, 2)
    np.testing.assert_array_equal(E.from_faces(tuple(faces)).data, env.data)
    gray = E.from_faces(faces[..., 0])
    assert gray.data.shape == (1, 6, 5, 5) and np.array_equal(gray.data[0], env.data[0])
    ll = E.from_image(RNG.random((4, 8)), "latlong", "z_up")
    assert ll.data.shape == (1, 4, 8) and ll.latlong_axes == "z_up" and ll.size == 4
    np.testing.assert_array_equal(ll.image()[..., 0], ll.data[0])
    raw = np.zeros((3, 4, 8), np.float32)
    fast = E.EnvMap.unchecked("latlong", raw, "z_up")
    assert fast.data is raw and fast.latlong_axes == "z_up" and fast.projection == "latlong"
    assert E.EnvMap.unchecked("latlong", raw).latlong_axes == "y_up"


# Mipmaps ---------------------------------------------------------------------------------------
def test_mip_pyramid_keeps_the_solid_angle_integral():
    env = E.EnvMap("cube", RNG.random((2, 6, 16, 16)))
    levels = E.mip_pyramid(env)
    assert [l.size for l in levels] == [16, 8, 4, 2, 1]
    assert levels[0] is env
    for l in levels:
        w = R.cube_texel_solid_angle(l.size)
        np.testing.assert_allclose((l.data * w).sum(axis=(1, 2, 3)), (env.data * R.cube_texel_solid_angle(16)).sum(axis=(1, 2, 3)), rtol=1e-5)
    assert [l.size for l in E.mip_pyramid(E.EnvMap("cube", np.zeros((1, 6, 12, 12))))] == [12, 6, 3]


def test_mip_level_is_monotonic_in_footprint_and_continuous_across_faces():
    env = E.procedural("room", 64)
    d = random_directions(500)
    feet = np.geomspace(1e-4, 3.0, 60)
    lams = np.stack([E.sample_lod(env, d, f, return_lod=True)[1] for f in feet])
    assert np.all(np.diff(lams, axis=0) >= -1e-6)                   # monotonic per direction
    assert lams.min() == 0 and lams.max() == pytest.approx(6)       # clamped to [0, levels - 1]
    np.testing.assert_allclose(lams, np.stack([E.lod(env, d, f) for f in feet]), atol=2e-5)
    # lambda = log2(footprint N / 2 (1 + a^2 + b^2)): at a face centre 1 texel is lambda 0
    _, lam = E.sample_lod(env, np.array([[0, 0, 1.0], [1, 0, 0]]), 2 / 64 * 8, return_lod=True)
    np.testing.assert_allclose(lam, 3, atol=1e-5)
    # across an edge and a corner the level changes no more than the walk allows
    for where, across in (((1, 0, 1), (1, 0.3, -1)), ((1, 1, 1), (1, -0.5, -0.5))):
        walk = _edge_walk(where, across)
        _, lam = E.sample_lod(env, walk, 0.05, return_lod=True)
        assert np.abs(np.diff(lam)).max() < 2e-3


def test_trilinear_equals_bilinear_at_lambda_0_and_matches_the_reference():
    env = E.EnvMap("cube", RNG.random((3, 6, 32, 32)))
    d = random_directions(5000)
    got, lam = E.sample_lod(env, d, 1e-6, return_lod=True)
    assert np.all(lam == 0)
    assert np.array_equal(got, E.sample(env, d, "seamless"))
    foot = RNG.uniform(0, 0.5, len(d))
    got = E.sample_lod(env, d, foot)
    want = R.sample_cube_trilinear(R.cube_mipmaps(env.data), d, foot)
    assert np.abs(got - want).max() < 2e-5
    # a coarser level blurs: the variance over random directions drops with the footprint
    assert E.sample_lod(env, d, 0.3).std() < 0.5 * got.std()
    with pytest.raises(InputError, match="footprint: expected finite angles"):
        E.sample_lod(env, d, -1.0)


def test_glossy_levels_are_phong_lobes():
    env = E.procedural("sky", 16, sun_intensity=5.0)
    lev = E.glossy_pyramid(env)
    assert [l.size for l in lev] == [16, 8, 4, 2, 1]
    const = R.phong_prefilter(np.ones((1, 6, 4, 4)), 8.0, 4)
    np.testing.assert_allclose(const, 1.0, rtol=1e-12)       # normalised by the lobe's weight
    # the sun spreads: its peak falls and the energy (solid-angle integral) is about kept
    sun = np.array([E.SUN_DIRECTION])
    peaks = [E.sample(l, sun)[0, 0] for l in lev]
    assert peaks[1] < peaks[0] and peaks[3] < peaks[1]
    integral = lambda l: (l.data * R.cube_texel_solid_angle(l.size)).sum()
    assert integral(lev[2]) == pytest.approx(integral(env), rel=0.05)
    got = E.sample_lod(env, sun, 0.5, levels=lev)
    assert np.all(np.isfinite(got))


def test_glossy_levels_match_the_phong_lobe_in_closed_form():
    """For a linear environment L(w) = c + k (a . w) the normalised Phong lobe
    max(d . w, 0)^e has the closed form c + k (a . d) (e + 1) / (e + 2) (the lobe's mean
    direction is d (e + 1)/(e + 2)): each prefiltered level must give it at its texel
    centres, within 1e-3 for faces of 2 texels and more (source discretisation)."""
    n0 = 64
    d = E.texel_directions("cube", n0).reshape(-1, 3)
    a = np.array([0.3, -0.5, 0.8])
    a /= np.linalg.norm(a)
    L = 0.5 + 0.4 * d @ a
    env = E.EnvMap("cube", np.repeat(L.reshape(1, 6, n0, n0), 3, 0).astype(np.float32))
    for lev in E.glossy_pyramid(env)[1:]:
        n = lev.size
        if n < 2:
            continue
        e = max(1.0, n * n / 4)   # glossy_pyramid's default exponent for this level
        dd = E.texel_directions("cube", n).reshape(-1, 3)
        want = 0.5 + 0.4 * (dd @ a) * (e + 1) / (e + 2)
        for c in range(3):
            assert np.abs(lev.data[c].reshape(-1) - want).max() < 1e-3, f"level of size {n}"


def test_mirror_ball_photograph_is_read_as_the_reflected_environment(tmp_path):
    """A mirror ball ray traced in float64 (orthographic camera on +z, the unit ball filling
    the picture) and saved as an image reads back, with layout "mirrorball", as the
    environment it reflects: lookups match the environment itself away from the rim."""
    n = 256
    v, u = (np.mgrid[0:n, 0:n] + 0.5) / n
    a, b = 2 * u - 1, 1 - 2 * v
    inside = a * a + b * b < 1
    nz = np.sqrt(np.clip(1 - a * a - b * b, 0, 1))
    normal = np.stack([a, b, nz], -1)
    view = np.array([0.0, 0.0, -1.0])
    r = view - 2 * (normal @ view)[..., None] * normal
    photo = np.where(inside[..., None], smooth(np.where(inside[..., None], r, 1.0)), 0.0)
    path = tmp_path / "ball.npy"
    np.save(path, photo.astype(np.float32))
    env = E.load(path, "mirrorball")
    assert env.projection == "sphere"
    d = random_directions(4000)
    d = d[d[:, 2] / np.linalg.norm(d, axis=1) > -0.7]      # the rim compresses the back
    assert np.abs(E.sample(env, d) - smooth(d)).max() < 0.01
    # and the CLI's --to mirrorball writes a sphere map
    out = tmp_path / "ball2.npy"
    E.convert_file(path, out, "mirrorball", 64, layout="mirrorball")
    assert np.load(out).shape == (64, 64, 3)


@pytest.mark.parametrize("n", [7, 100, 256])
def test_sky_cube_on_the_device_matches_the_float64_sky(runtime, n):
    """envmap_device.sky_cube (the render's sky, float32 on the device) against the float64
    reference envmap_maps.procedural("sky"): 1e-5 relative off the sun's disc, 1e-5 of the
    sun's radiance on it (where the angle to the sun sets the soft edge)."""
    from cltex import envmap_device, envmap_maps

    got = envmap_device.sky_cube(n, runtime=runtime)
    ref = envmap_maps.procedural("sky", n)
    assert got.projection == "cube" and got.data.shape == ref.data.shape == (3, 6, n, n)
    d = envmap_maps.texel_directions("cube", n).reshape(-1, 3)
    s = np.asarray(envmap_maps.SUN_DIRECTION) / np.linalg.norm(envmap_maps.SUN_DIRECTION)
    near = (d @ s > np.cos(np.radians(envmap_maps.SUN_RADIUS_DEG + 0.6))).reshape(6, n, n)
    err = np.abs(got.data.astype(np.float64) - ref.data)
    assert np.all(err[:, ~near] <= 1e-5 * np.abs(ref.data[:, ~near]))
    assert np.all(err[:, near] <= 1e-5 * envmap_maps.SUN_INTENSITY)
    if n >= 100:
        assert near.any() and ref.data[:, near].max() > 100    # the disc is there
