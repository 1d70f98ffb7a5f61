"""cltex.noise against the float64 reference (cltex.reference), the published values of
Perlin's Improved Noise (docs/conventions.md section 1) and properties
(lattice zeros, periods, continuity, gradients, ranges, band limiting).

Tolerances, each stated again at its assertion:
  float32 kernel vs reference at the same float32 point, |x| < 1e4:  1e-5
  float64 kernel vs reference, |x| < 50:                              1e-12
  noise-space coordinates near 1e6 (float64 input, images):           1e-4
Every kernel variant (pattern, dimension, octave count, ...) is a separate program, so the
tests reuse a few Noise settings to keep the number of builds (1-3 s each on a cold PoCL
cache) small.
"""

import math

import numpy as np
import pytest

from cltex import reference as ref
from cltex.errors import InputError
from cltex.noise import (MAX_IMAGE_SIDE, PATTERNS, Noise, band_limited_octaves, defaults,
                         noise_at, noise_image)
from cltex.permutation import PERLIN_2002, permutation

F32_TOL = 1e-5
F64_TOL = 1e-12
LARGE_TOL = 1e-4
# |d noise / d x| <= 1 + max fade' * max |corner difference| = 1 + 1.875 * 4 = 8.5 per axis:
# the trilinear weights sum to 1 and each corner gradient has |G.x| <= 1, fade'(t) =
# 30 t^2 (t - 1)^2 <= 1.875, and a corner value G.d has two unit terms, so |G.d| <= 2.
LIPSCHITZ_AXIS = 8.5

ONE_OCTAVE = Noise(octaves=1, normalize=False)
# two settings reused across tests: the defaults, and one that changes every knob
PLAIN = {}
KNOBS = dict(octaves=5.5, lacunarity=1.9, gain=0.6, frequency=1.7, offset=(0.3, -12.5, 7.25),
             ridge_offset=0.9)
SETTINGS = {"plain": PLAIN, "knobs": KNOBS}

PUBLISHED = [((3.14, 42.0, 7.0), 0.13691995878400012),
             ((-4.2, 10.0, 6.0), 0.14208000000000043),
             ((0.5, 0.5, 0.5), -0.25)]


def reference(points, nz: Noise) -> np.ndarray:
    """The float64 reference of ``nz`` at ``points`` (cast to float64)."""
    pts = np.asarray(points, np.float64)
    kw = dict(octaves=nz.octaves, lacunarity=nz.lacunarity, gain=nz.gain,
              frequency=nz.frequency, offset=nz.offset, seed=nz.seed, period=nz.period,
              normalize=nz.normalize, ridge_offset=nz.ridge_offset)
    if nz.pattern in ("marble", "wood"):
        return ref.pattern(pts, pattern=nz.pattern, pattern_frequency=nz.pattern_frequency,
                           distortion=nz.distortion, **kw)
    return ref.fractal(pts, fractal=nz.pattern, **kw)


def error(got, expected, pattern="fbm") -> np.ndarray:
    """|got - expected|; for wood, whose value is a ring phase in [0, 1), the distance on
    the circle (a phase of 0.999999 and one of 0.000001 are 2e-6 apart)."""
    d = np.abs(np.asarray(got, np.float64) - expected)
    return np.minimum(d, 1.0 - d) if pattern == "wood" else d


def needs_fp64_for(pattern, runtime):
    if pattern == "wood" and not runtime.fp64:
        pytest.skip("wood's ring radius needs float64 at |q| >= 1e4 (README, known limit)")


def pixel_centres(width, height, extent, center, zoom, rotation):
    """Domain (x, y) of every pixel centre, (height, width) each, written from
    noise_image's docstring: the image spans extent / zoom units across with square
    pixels, is centred at ``center`` and rotated ``rotation`` degrees counter-clockwise;
    row 0 is on top, x grows to the right and y upwards."""
    s = extent / zoom / width
    u = (np.arange(width) + 0.5 - width / 2) * s            # right of the centre
    v = -(np.arange(height) + 0.5 - height / 2) * s         # above the centre
    u, v = np.meshgrid(u, v)
    a = math.radians(rotation)
    return (center[0] + u * math.cos(a) - v * math.sin(a),
            center[1] + u * math.sin(a) + v * math.cos(a))


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(20261213)


# Published values, lattice, period -------------------------------------------------------

def test_reference_reproduces_published_values():
    pts = np.array([p for p, _ in PUBLISHED])
    got = ref.noise(pts)
    for (p, want), g in zip(PUBLISHED, got):
        assert abs(g - want) <= 1e-15, f"reference noise{p} = {g!r}, published {want!r} (tol 1e-15)"


def test_published_values_float64_kernel(runtime, fp64):
    pts = np.array([p for p, _ in PUBLISHED])
    got = noise_at(pts, ONE_OCTAVE, dtype=np.float64, runtime=runtime)
    for (p, want), g in zip(PUBLISHED, got):
        assert abs(g - want) <= F64_TOL, f"noise{p} = {g!r}, published {want!r} (tol 1e-12)"


def test_published_values_float32_kernel(runtime):
    pts = np.array([p for p, _ in PUBLISHED], np.float32)
    got = noise_at(pts, ONE_OCTAVE, runtime=runtime)
    expected = ref.noise(pts.astype(np.float64))  # the reference at the same float32 point
    for (p, want), g, e in zip(PUBLISHED, got, expected):
        assert abs(g - e) <= F32_TOL, f"noise{p} float32 = {g!r}, reference {e!r} (tol 1e-5)"
        assert abs(g - want) <= F32_TOL, f"noise{p} float32 = {g!r}, published {want!r} (tol 1e-5)"


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("octaves", [1, 8])
def test_zero_at_lattice_points(runtime, rng, dim, octaves):
    # exact: at a lattice point every corner term is 0 or has weight fade(0) = 0, and an
    # integer lacunarity maps lattice points to lattice points in every octave
    pts = rng.integers(-3000, 3000, (2000, dim)).astype(np.float32)
    nz = ONE_OCTAVE if octaves == 1 else Noise()
    got = noise_at(pts, nz, runtime=runtime)
    assert np.all(got == 0), f"noise at lattice points not exactly 0: max |n| = {np.abs(got).max()}"
    got = noise_at(pts.astype(np.float64), nz, runtime=runtime)
    assert np.all(got == 0), f"float64 points: max |n| = {np.abs(got).max()} at lattice points"


@pytest.mark.parametrize("dim", [2, 3])
def test_period_256(runtime, rng, dim):
    # dyadic points (k / 1024) are exact in float32 after adding 256 k, so the lattice cell
    # moves by a multiple of 256 and the fraction stays bit for bit: expect exact equality
    pts = (rng.integers(-8192, 8192, (2000, dim)) / 1024).astype(np.float32)
    nz = Noise()
    base = noise_at(pts, nz, runtime=runtime)
    for axis in range(dim):
        for shift in (256, -256, 256 * 37):
            moved = pts.copy()
            moved[:, axis] += shift
            got = noise_at(moved, nz, runtime=runtime)
            assert np.array_equal(got, base), \
                f"axis {axis}, shift {shift}: max diff {np.abs(got - base).max()} (expected exact)"


# Against the reference ------------------------------------------------------------------

# the pattern code is the same in 2D and 3D: 2D with every knob turned is checked for fbm only
F32_CASES = [(p, d, s) for p in PATTERNS for d in (2, 3) for s in SETTINGS
             if not (d == 2 and s == "knobs" and p != "fbm")]


@pytest.mark.parametrize("pattern, dim, setting", F32_CASES)
def test_float32_matches_reference(runtime, rng, pattern, dim, setting):
    needs_fp64_for(pattern, runtime)
    nz = Noise(pattern=pattern, **SETTINGS[setting])
    pts = np.concatenate([rng.uniform(-1e4, 1e4, (2000, dim)),
                          rng.uniform(-4, 4, (1000, dim))]).astype(np.float32)
    got = noise_at(pts, nz, runtime=runtime)
    err = error(got, reference(pts, nz), pattern)
    worst = int(np.argmax(err))
    assert err.max() <= F32_TOL, \
        f"{nz}: max error {err.max():.3g} at {pts[worst]} (tol 1e-5 against float64 reference)"


@pytest.mark.parametrize("pattern, dim, setting",
                         [(p, 3, "knobs") for p in PATTERNS] + [("fbm", 2, "knobs"), ("fbm", 3, "plain")])
def test_float64_matches_reference(runtime, fp64, rng, pattern, dim, setting):
    nz = Noise(pattern=pattern, **SETTINGS[setting])
    pts = rng.uniform(-50, 50, (1000, dim))
    err = error(noise_at(pts, nz, dtype=np.float64, runtime=runtime), reference(pts, nz), pattern)
    assert err.max() <= F64_TOL, f"{nz}: max error {err.max():.3g} (tol 1e-12, |x| < 50)"


@pytest.mark.parametrize("seed", [1, 2, 12345, 2 ** 40 + 3])
def test_seed_matches_reference_and_differs(runtime, rng, seed):
    pts = rng.uniform(-100, 100, (2000, 3)).astype(np.float32)
    nz = Noise(seed=seed)
    got = noise_at(pts, nz, runtime=runtime)
    err = error(got, reference(pts, nz))
    assert err.max() <= F32_TOL, f"seed {seed}: max error {err.max():.3g} (tol 1e-5)"
    base = noise_at(pts, Noise(), runtime=runtime)
    differ = np.mean(np.abs(got - base) > 1e-3)
    assert differ > 0.95, f"seed {seed} equals seed 0 at {1 - differ:.1%} of the points"


def test_seed_zero_is_perlins_table():
    p = permutation(0)
    assert tuple(p[:6]) == (151, 160, 137, 91, 90, 15), "Perlin's table begins 151, 160, 137, 91, 90, 15"
    assert tuple(p[:256]) == PERLIN_2002 and np.array_equal(p[256:], p[:256])
    for seed in (1, 2, 12345):
        q = permutation(seed)
        assert sorted(q[:256]) == list(range(256)) and np.array_equal(q[256:], q[:256])
        assert not np.array_equal(q, p), f"seed {seed} gives Perlin's table"


# Large coordinates -----------------------------------------------------------------------

@pytest.mark.parametrize("case", ["fbm-2d", "fbm-3d", "knobs-fbm", "knobs-turbulence",
                                  "knobs-ridged", "knobs-marble", "knobs-wood"])
def test_large_coordinates_float64_points(runtime, rng, case):
    # the same settings as test_float32_matches_reference, so no new programs are built
    name, pattern = case.split("-")
    dim = 2 if pattern == "2d" else 3
    pattern = "fbm" if pattern in ("2d", "3d") else pattern
    needs_fp64_for(pattern, runtime)
    nz = Noise(pattern=pattern, **(KNOBS if name == "knobs" else PLAIN))
    sign = rng.choice([-1.0, 1.0], (2000, dim))
    pts = sign * 1e6 / nz.frequency + rng.uniform(-100, 100, (2000, dim))
    err = error(noise_at(pts, nz, runtime=runtime), reference(pts, nz), pattern)
    assert err.max() <= LARGE_TOL, f"{nz}: max error {err.max():.3g} at |q| ~ 1e6 (tol 1e-4)"


@pytest.mark.parametrize("center, z, tol", [
    ((1.3, -2.1), None, F32_TOL),
    ((1e6 + 0.3, -1e6 + 0.7), None, LARGE_TOL),
    ((-1e6 + 0.1, 1e6 - 0.2), 1e6 + 0.25, LARGE_TOL),
])
def test_image_matches_reference_at_pixel_centres(runtime, center, z, tol):
    # 48 x 32 (not square), rotated: a swapped axis, a half-pixel shift or a wrong
    # rotation sense moves every sample; tolerance 1e-5 near the origin, 1e-4 at 1e6
    w, h, extent, zoom, rotation = 48, 32, 3.0, 1.5, 30.0
    nz = Noise()
    img = noise_image(nz, w, h, extent=extent, center=center, zoom=zoom, rotation=rotation,
                      z=z, band_limit=False, runtime=runtime)
    assert img.shape == (h, w)
    x, y = pixel_centres(w, h, extent, center, zoom, rotation)
    cols = [x.ravel(), y.ravel()] + ([] if z is None else [np.full(x.size, z)])
    expected = reference(np.stack(cols, 1), nz).reshape(h, w)
    err = error(img, expected)
    assert err.max() <= tol, f"center {center}, z {z}: max error {err.max():.3g} (tol {tol})"


def _far_samples(nz, how, rng, cells):
    """(noise values, the points they sample) ``cells`` noise-space cells from the origin
    along x: 64 points, or a 16 x 16 image centred there."""
    f = nz.frequency
    if how == "points":
        pts = np.stack([(cells + rng.uniform(0, 1000, 64)) / f,
                        rng.uniform(-10, 10, 64), rng.uniform(-10, 10, 64)], 1)
        return noise_at(pts, nz), pts
    c, extent = ((cells + 100.3) / f, 0.7), 16.0 / f
    got = noise_image(nz, 16, extent=extent, center=c, band_limit=False)
    x, y = pixel_centres(16, 16, extent, c, 1.0, 0.0)
    return got, np.stack([x.ravel(), y.ravel()], 1)


@pytest.mark.parametrize("pattern, setting, why", [
    ("fbm", "knobs", "fractional lacunarity"), ("marble", "plain", "marble")],
    ids=["lacunarity1.9", "marble"])
@pytest.mark.parametrize("how", ["points", "image"])
def test_beyond_2_24_cells_is_refused(runtime, rng, pattern, setting, why, how):
    """Fractional lacunarity and marble carry noise-space coordinates exactly only below
    2^24 cells (noise.py ``_cell_limit``): just below, the right value (measured 1.1e-6;
    tolerance 1e-5); from 2^24 on, an InputError naming the argument and the limit, not a
    wrong value."""
    nz = Noise(pattern=pattern, **SETTINGS[setting])
    got, pts = _far_samples(nz, how, rng, 2.0 ** 24 - 2000)
    assert error(got.ravel(), reference(pts, nz)).max() <= 1e-5
    arg = "points" if how == "points" else "center"
    with pytest.raises(InputError, match=rf"^{arg}: expected noise-space coordinates "
                                         rf"\|q\| < 1\.68e\+07 \(2\^24\) for {why}, got"):
        _far_samples(nz, how, rng, 2.0 ** 24)


@pytest.mark.parametrize("how", ["points", "image"])
def test_integer_lacunarity_is_right_beyond_2_24_cells(runtime, rng, how):
    """Integer lacunarity carries the lattice cell exactly for any |q| (noise.cl): fBm at
    2^24 and 2^30 cells matches the float64 reference (measured 7e-7; tolerance 1e-5)."""
    nz = Noise()
    for cells in (2.0 ** 24, 2.0 ** 30):
        got, pts = _far_samples(nz, how, rng, cells)
        err = error(got.ravel(), reference(pts, nz))
        assert err.max() <= 1e-5, f"max error {err.max():.3g} at {cells:.3g} cells"


# Periodic noise -------------------------------------------------------------------------

@pytest.mark.parametrize("period, lacunarity, octaves, dim", [
    ((4, 6, 5), 2.0, 4, 3),
    (5, 3.0, 4, 2),
])
def test_periodic_points(runtime, rng, period, lacunarity, octaves, dim):
    nz = Noise(period=period, lacunarity=lacunarity, octaves=octaves)
    pts = (rng.integers(-4096, 4096, (2000, dim)) / 256).astype(np.float32)  # dyadic: exact
    base = noise_at(pts, nz, runtime=runtime)
    err = error(base, reference(pts, nz))
    assert err.max() <= F32_TOL, f"{nz}: max error {err.max():.3g} against reference (tol 1e-5)"
    for axis in range(dim):
        moved = pts.copy()
        moved[:, axis] += nz.period[axis] * 3
        got = noise_at(moved, nz, runtime=runtime)
        # same fraction, lattice cell moved by a multiple of the period: expect exact
        assert np.array_equal(got, base), \
            f"axis {axis}: f(p + 3 period) - f(p) up to {np.abs(got - base).max()} (expected exact)"


@pytest.mark.parametrize("z", [None, 0.3])
def test_periodic_image_tiles(runtime, z):
    # period = extent * frequency lattice cells: the image is one tile
    extent, frequency, w = 4.0, 1.5, 96
    nz = Noise(period=int(extent * frequency), frequency=frequency)
    img = noise_image(nz, w, extent=extent, z=z, runtime=runtime)
    for axis, name in ((1, "column"), (0, "row")):
        inside = np.abs(np.diff(img, axis=axis)).max()
        first, last = np.take(img, 0, axis), np.take(img, -1, axis)
        wrap = np.abs(first - last).max()
        assert wrap <= inside, \
            f"first {name} does not continue the last: step {wrap:.3g} > largest inside {inside:.3g}"
    # and the tile is the reference periodic noise at the pixel centres (tol 1e-5)
    octaves = band_limited_octaves(nz, frequency * extent / w)
    x, y = pixel_centres(w, w, extent, (extent / 2, extent / 2), 1.0, 0.0)
    cols = [x.ravel(), y.ravel()] + ([] if z is None else [np.full(x.size, z)])
    expected = reference(np.stack(cols, 1), nz.replace(octaves=octaves)).reshape(w, w)
    err = error(img, expected)
    assert err.max() <= F32_TOL, f"max error {err.max():.3g} against periodic reference (tol 1e-5)"


# Continuity and determinism -------------------------------------------------------------

def lipschitz_bound(nz: Noise) -> float:
    """Upper bound on |d value / d x_axis| from LIPSCHITZ_AXIS per octave."""
    term = 2 * (abs(nz.ridge_offset) + 1) if nz.pattern == "ridged" else 1.0
    full = math.floor(nz.octaves)
    total = sum(nz.gain ** i * nz.lacunarity ** i for i in range(full))
    total += (nz.octaves - full) * (nz.gain * nz.lacunarity) ** full
    amps = sum(nz.gain ** i for i in range(full)) + (nz.octaves - full) * nz.gain ** full
    norm = 1.0 / (amps * (nz.ridge_offset ** 2 if nz.pattern == "ridged" else 1.0)) \
        if nz.normalize else 1.0
    return LIPSCHITZ_AXIS * term * total * norm * nz.frequency


@pytest.mark.parametrize("nz", [ONE_OCTAVE, Noise(), Noise(pattern="turbulence"),
                                Noise(pattern="ridged")], ids=["1oct", "fbm", "turb", "ridged"])
def test_continuity_across_cells(runtime, nz):
    # lines along each axis through lattice planes, including the 255 -> 256 wrap, 0 and
    # a large coordinate; a step between neighbours h apart is at most bound * h
    h = 1.0 / 1024
    t = np.arange(-3 * 1024, 3 * 1024) * h
    bound = lipschitz_bound(nz) * h
    for start in ((0.37, 0.61, 0.13), (256.2, 255.7, -0.4), (-9999.7, 4096.3, 1234.9)):
        for axis in range(3):
            pts = np.tile(np.asarray(start, np.float64), (t.size, 1))
            pts[:, axis] += t
            # float32 points where float32 resolves h well, float64 (host split) beyond
            pts = pts.astype(np.float32 if np.abs(start).max() < 1000 else np.float64)
            v = noise_at(pts, nz, runtime=runtime)
            step = np.abs(np.diff(v)).max()
            assert step <= bound, f"start {start}, axis {axis}: step {step:.3g} > bound {bound:.3g}"


def test_image_continuity(runtime):
    # one octave on a rotated 2D image with pixels 1/256 cell apart, across the lattice
    # lines x = 0 and y = 255 (the wrap of the 256-cell table)
    nz = Noise(octaves=1, normalize=False)
    w, extent = 256, 1.0
    img = noise_image(nz, w, extent=extent, center=(0.0, 255.0), rotation=17.0,
                      band_limit=False, runtime=runtime)
    bound = lipschitz_bound(nz) * math.sqrt(2) * extent / w  # any direction in 2D
    step = max(np.abs(np.diff(img, axis=0)).max(), np.abs(np.diff(img, axis=1)).max())
    assert step <= bound, f"largest neighbour step {step:.3g} > Lipschitz bound {bound:.3g}"


def test_deterministic(runtime, rng):
    from cltex.runtime import Runtime

    pts = rng.uniform(-100, 100, (3000, 3)).astype(np.float32)
    nz = Noise()
    a = noise_at(pts, nz, runtime=runtime)
    assert np.array_equal(a, noise_at(pts, nz, runtime=runtime)), "two calls differ"
    img = noise_image(nz, 64, runtime=runtime)
    assert np.array_equal(img, noise_image(nz, 64, runtime=runtime)), "two images differ"
    fresh = Runtime()  # a new context on the same device (same environment)
    assert np.array_equal(a, noise_at(pts, nz, runtime=fresh)), "a new runtime differs"


# Gradients ------------------------------------------------------------------------------

def central_differences(points, nz, h=1e-6):
    """(N, D) central differences of the float64 reference, and a mask of points near a
    kink (|n| of turbulence or ridged, or a wood ring edge), where the one-sided
    differences disagree and no derivative exists."""
    p = np.asarray(points, np.float64)
    f0 = reference(p, nz)
    fd = np.zeros(p.shape)
    kink = np.zeros(len(p), bool)
    for axis in range(p.shape[1]):
        e = np.zeros(p.shape[1])
        e[axis] = h
        fp, fm = reference(p + e, nz), reference(p - e, nz)
        # smooth points: h |f''| < 6e-4 (measured, 20000 points); a kink within h: > 1e-3
        kink |= np.abs((fp - f0) - (f0 - fm)) / h > 1e-3
        fd[:, axis] = (fp - fm) / (2 * h)
    return fd, kink


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("pattern", ["fbm", "turbulence", "ridged", "marble", "wood"])
def test_gradient_matches_finite_differences(runtime, rng, pattern, dim):
    # wood: the ring phase jumps from 1 to 0 between rings, where the kink test drops the
    # points; elsewhere its gradient is rings x q / |q| plus the distortion's
    nz = Noise(pattern=pattern, octaves=5, frequency=1.3)
    pts = rng.uniform(-20, 20, (1000, dim)).astype(np.float32)
    value, grad = noise_at(pts, nz, gradient=True, runtime=runtime)
    assert grad.shape == (1000, dim)
    fd, kink = central_differences(pts, nz)
    assert kink.mean() < 0.01, f"{kink.mean():.1%} of the points sit on a kink"
    verr = error(value, reference(pts, nz), pattern).max()
    assert verr <= F32_TOL, f"value beside the gradient: error {verr:.3g} (tol 1e-5)"
    # float32 rounding of ~6e-8 per step, times the octave frequencies: measured 5e-6
    err = (np.abs(grad - fd) / (1 + np.abs(fd)))[~kink]
    assert err.max() <= 1e-4, f"{pattern} {dim}D: gradient error {err.max():.3g} (tol 1e-4 (1 + |g|))"


def test_gradient_float64_kernel(runtime, fp64, rng):
    nz = Noise(octaves=5, frequency=1.3)
    pts = rng.uniform(-20, 20, (500, 3))
    _, grad = noise_at(pts, nz, gradient=True, dtype=np.float64, runtime=runtime)
    fd, _ = central_differences(pts, nz)
    # central differences with h = 1e-6: truncation ~ h^2 |f'''| < 1e-7 here
    err = np.abs(grad - fd).max()
    assert err <= 1e-6, f"float64 gradient vs central differences: {err:.3g} (tol 1e-6)"


def test_image_gradient_in_domain_axes(runtime):
    # a rotated image's gradient is d / d(x, y) of the domain, not of the image axes
    nz = Noise(octaves=5, frequency=1.3)
    w, h, extent, center, rotation = 40, 24, 5.0, (2.0, -3.0), 30.0
    img, grad = noise_image(nz, w, h, extent=extent, center=center, rotation=rotation,
                            band_limit=False, gradient=True, runtime=runtime)
    assert grad.shape == (h, w, 2)
    x, y = pixel_centres(w, h, extent, center, 1.0, rotation)
    fd, kink = central_differences(np.stack([x.ravel(), y.ravel()], 1), nz)
    err = (np.abs(grad.reshape(-1, 2) - fd) / (1 + np.abs(fd)))[~kink]
    assert err.max() <= 1e-4, f"image gradient error {err.max():.3g} (tol 1e-4 (1 + |g|))"


# Band limiting and zoom -----------------------------------------------------------------

def test_band_limited_octaves():
    nz = Noise(octaves=8)
    c = 1 / 64  # cells per pixel: octave i has 64 / 2^i pixels per wavelength
    base = band_limited_octaves(nz, c)
    assert base == pytest.approx(6.0), "wavelengths 64 .. 2 pixels: octaves 0..5 kept"
    assert band_limited_octaves(nz, 0.5) == pytest.approx(1.0), "1 cell = 2 pixels: one octave"
    zin = band_limited_octaves(nz, c / 16)
    assert zin > base and zin == 8.0, "zooming in 16x adds octaves up to the requested 8"
    assert band_limited_octaves(nz.replace(octaves=20), c / 16) == pytest.approx(base + 4), \
        "zooming in 16x adds log2(16) = 4 octaves when the request allows"
    zout = band_limited_octaves(nz, c * 16)
    assert zout == pytest.approx(base - 4) and zout < base, "zooming out 16x drops 4 octaves"
    assert band_limited_octaves(nz, 1e6) == 1.0, "never below one octave"
    frac = band_limited_octaves(nz.replace(lacunarity=1.5, octaves=32), c)
    assert frac == pytest.approx(1 + math.log(32) / math.log(1.5))
    sweep = [band_limited_octaves(nz, 2.0 ** k) for k in np.arange(-12, 8, 0.25)]
    assert all(a >= b for a, b in zip(sweep, sweep[1:])), "octaves fall as pixels grow"
    assert min(sweep) == 1.0 and max(sweep) == 8.0


def test_band_limit_is_what_noise_image_uses(runtime):
    nz = Noise()
    w, extent, zoom = 64, 8.0, 3.0
    octaves = band_limited_octaves(nz, nz.frequency * extent / (zoom * w))
    a = noise_image(nz, w, extent=extent, zoom=zoom, runtime=runtime)
    b = noise_image(nz.replace(octaves=octaves), w, extent=extent, zoom=zoom,
                    band_limit=False, runtime=runtime)
    assert np.array_equal(a, b), f"band-limited image is not the {octaves}-octave image"


def test_zoom_reevaluates(runtime):
    """A 16x zoom renders new octaves: it has curvature inside each unzoomed pixel that
    neither a nearest-neighbour upscale (none) nor the unzoomed octaves (smooth) have."""
    nz, w, extent = Noise(), 128, 8.0
    small = noise_image(nz, w, extent=extent, runtime=runtime)            # 4 octaves
    oct_small = band_limited_octaves(nz, extent / w)
    # centred so that B's pixel (16 a + 8, 16 b + 8) lies on small's pixel (64 + a, 64 + b)
    center = (4.25 - 0.5 / 256, 3.75 + 0.5 / 256)
    big = noise_image(nz, w, extent=extent, zoom=16, center=center, runtime=runtime)
    big_low = noise_image(nz.replace(octaves=oct_small), w, extent=extent, zoom=16,
                          center=center, band_limit=False, runtime=runtime)
    assert band_limited_octaves(nz, extent / w / 16) == 8.0
    crop = small[64:72, 64:72]
    upscale = np.kron(crop, np.ones((16, 16), np.float32))
    # the zoom looks where expected: with the unzoomed octaves it passes through the
    # unzoomed pixels (tol 1e-5), and the zoomed image stays near them
    assert np.abs(big_low[8::16, 8::16] - crop).max() <= F32_TOL
    assert np.abs(big[8::16, 8::16] - crop).max() <= 0.05

    def detail(img):
        """Mean squared discrete Laplacian inside the 16 x 16 blocks (the upscale's block
        edges are steps, not detail, so pixels next to them are left out)."""
        img = img.astype(np.float64)
        lap = 4 * img[1:-1, 1:-1] - img[:-2, 1:-1] - img[2:, 1:-1] - img[1:-1, :-2] - img[1:-1, 2:]
        inner = (np.arange(1, w - 1) % 16 >= 1) & (np.arange(1, w - 1) % 16 <= 14)
        return float(np.mean(lap[np.ix_(inner, inner)] ** 2))

    e_big, e_low, e_up = detail(big), detail(big_low), detail(upscale)
    assert e_up == 0.0
    # measured: e_big / e_low ~ 110 (octaves 5..8 carry the curvature); require 10
    assert e_big > 10 * e_low, f"zoomed detail {e_big:.3g} vs unzoomed octaves {e_low:.3g}"


# Ranges ---------------------------------------------------------------------------------

@pytest.mark.parametrize("pattern, lo, hi, hi_open", [
    ("fbm", -1.0, 1.0, True), ("turbulence", 0.0, 1.0, False), ("ridged", 0.0, 1.0, False),
    ("marble", 0.0, 1.0, False), ("wood", 0.0, 1.0, True),
])
def test_normalized_ranges(runtime, rng, pattern, lo, hi, hi_open):
    nz = Noise(pattern=pattern)
    pts = rng.uniform(-1000, 1000, (20000, 3)).astype(np.float32)
    v = np.concatenate([noise_at(pts, nz, runtime=runtime),
                        noise_at(pts[:, :2], nz, runtime=runtime)])
    assert v.min() >= lo and (v.min() > lo or pattern != "fbm"), f"{pattern}: min {v.min()}"
    assert (v.max() < hi) if hi_open else (v.max() <= hi), f"{pattern}: max {v.max()}"
    assert v.max() - v.min() > 0.3 * (hi - lo), f"{pattern}: range [{v.min()}, {v.max()}] collapsed"


def test_fractional_octaves_blend(runtime, rng):
    # octaves 3.25 = octaves 3 plus a quarter of the fourth octave (before normalising)
    pts = rng.uniform(-50, 50, (2000, 2)).astype(np.float32)
    n = lambda o: noise_at(pts, Noise(octaves=o, normalize=False), runtime=runtime)  # noqa: E731
    three, four = n(3).astype(np.float64), n(4).astype(np.float64)
    err = np.abs(n(3.25) - (three + 0.25 * (four - three))).max()
    assert err <= F32_TOL, f"fractional octave blend off by {err:.3g} (tol 1e-5)"


@pytest.mark.parametrize("gain, octaves", [(18.0, 32), (1e6, 8)])
def test_large_gain_stays_finite(runtime, gain, octaves):
    nz = Noise(gain=gain, octaves=octaves)
    pts = np.array([[0.3, 0.7, 0.1], [1.6, -2.2, 5.3]], np.float32)
    try:
        got = noise_at(pts, nz, runtime=runtime)
    except InputError as exc:
        assert str(exc).startswith("gain")
        return
    assert np.all(np.isfinite(got)), f"gain {gain}, {octaves} octaves: {got}"
    assert error(got, reference(pts, nz)).max() <= F32_TOL


def test_empty_points(runtime):
    v, g = noise_at(np.zeros((0, 3), np.float32), Noise(), gradient=True, runtime=runtime)
    assert v.shape == (0,) and g.shape == (0, 3)


def test_defaults_are_the_noise_defaults():
    assert Noise(**defaults()) == Noise()


# Bad input ------------------------------------------------------------------------------

GOOD = np.zeros((4, 3), np.float32)

BAD_INPUTS = [
    ("octaves", lambda: Noise(octaves=-1)),
    ("octaves", lambda: Noise(octaves=32.5)),
    ("octaves", lambda: Noise(octaves=float("nan"))),
    ("lacunarity", lambda: Noise(lacunarity=0)),
    ("lacunarity", lambda: Noise(lacunarity=-2)),
    ("gain", lambda: Noise(gain=-0.1)),
    ("frequency", lambda: Noise(frequency=0)),
    ("pattern", lambda: Noise(pattern="granite")),
    ("period", lambda: Noise(period=4, lacunarity=1.9)),
    ("period", lambda: Noise(period=0)),
    ("period", lambda: Noise(period=2.5)),
    ("seed", lambda: Noise(seed=-1)),
    ("offset", lambda: Noise(offset=(0, float("nan"), 0))),
    ("points", lambda: noise_at(np.array([[0.0, np.nan, 1.0]]))),
    ("points", lambda: noise_at(np.array([[0.0, np.inf]]))),
    ("points", lambda: noise_at(np.zeros((4, 4)))),
    ("points", lambda: noise_at(np.zeros((4, 1)))),
    ("points", lambda: noise_at(np.zeros(3))),
    ("points", lambda: noise_at(np.zeros((2, 4, 3)))),
    ("points", lambda: noise_at(np.array([["a", "b", "c"]]))),
    ("points", lambda: noise_at(np.zeros((4, 3), complex))),
    ("dtype", lambda: noise_at(GOOD, dtype=np.float16)),
    ("dtype", lambda: noise_at(GOOD, dtype=np.int32)),
    ("dtype", lambda: noise_image(Noise(), 8, dtype=np.float16)),
    ("width", lambda: noise_image(Noise(), 0)),
    ("width", lambda: noise_image(Noise(), MAX_IMAGE_SIDE + 1)),
    ("height", lambda: noise_image(Noise(), 8, 0)),
    ("height", lambda: noise_image(Noise(), 8, MAX_IMAGE_SIDE + 1)),
    ("extent", lambda: noise_image(Noise(), 8, extent=0)),
    ("zoom", lambda: noise_image(Noise(), 8, zoom=-1)),
    ("center", lambda: noise_image(Noise(), 8, center=(1, 2, 3))),
]


@pytest.mark.parametrize("name, call", BAD_INPUTS,
                         ids=[f"{n}-{i}" for i, (n, _) in enumerate(BAD_INPUTS)])
def test_bad_input_names_the_argument(runtime, name, call):
    with pytest.raises(InputError, match=rf"^{name}\b"):
        call()


def test_replace_validates():
    with pytest.raises(InputError, match="^octaves"):
        Noise().replace(octaves=40)


# Per-point band limit (footprint) -----------------------------------------------------------

def test_footprint_zero_changes_nothing(runtime, rng):
    pts = rng.uniform(0, 30, (3000, 3)).astype(np.float32)
    nz = Noise(octaves=8)
    np.testing.assert_array_equal(noise_at(pts, nz, footprint=np.zeros(len(pts)), runtime=runtime),
                                  noise_at(pts, nz, runtime=runtime))


def test_footprint_fades_octaves_per_point(runtime, rng):
    """Octave i gets weight clamp(1 + log2(1 / (2 c)) - i, 0, 1), c the cells per pixel;
    the normalisation stays that of all 8 octaves (float64 reference, tol 1e-5)."""
    pts = rng.uniform(0, 30, (4000, 3)).astype(np.float32)
    fp = rng.uniform(0, 0.2, len(pts))
    got = noise_at(pts, Noise(octaves=8), footprint=fp, runtime=runtime)
    limit = np.clip(1 + np.log2(1 / (2 * fp)), 0, 8)
    want = sum(np.clip(limit - i, 0, 1) * 0.5 ** i * ref.noise(pts.astype(np.float64) * 2.0 ** i)
               for i in range(8)) / sum(0.5 ** i for i in range(8))
    assert np.abs(got - want).max() <= 1e-5


def test_footprint_is_validated(runtime):
    pts = np.zeros((4, 3), np.float32)
    for bad in (np.zeros(3), np.full(4, -1.0), np.full(4, np.nan)):
        with pytest.raises(InputError, match="footprint"):
            noise_at(pts, Noise(), footprint=bad, runtime=runtime)


@pytest.mark.parametrize("pattern", ["fbm", "turbulence", "ridged"])
def test_footprint_beyond_every_octave_gives_the_mean(runtime, rng, pattern):
    """A pixel wider than the first octave's cell sees the noise's average, not an aliased
    sample: every octave faded, the value is the octave mean (0, E|n|, E(1 - |n|)^2)."""
    from cltex.noise import ABS_MEAN, SQUARE_MEAN

    pts = rng.uniform(0, 30, (500, 3)).astype(np.float32)
    got = noise_at(pts, Noise(pattern=pattern, octaves=6), footprint=np.full(len(pts), 10.0),
                   runtime=runtime)
    mean = {"fbm": 0.0, "turbulence": ABS_MEAN[3],
            "ridged": 1 - 2 * ABS_MEAN[3] + SQUARE_MEAN[3]}[pattern]
    assert np.abs(got - mean).max() < 1e-6
    # and the measured moments are right: the sample mean of one octave within 0.005
    one = noise_at(rng.uniform(-100, 100, (200000, 3)).astype(np.float32),
                   Noise(pattern=pattern, octaves=1), runtime=runtime)
    assert abs(one.mean() - mean) < 0.005


def test_footprint_in_float64_matches_float32(runtime, fp64, rng):
    """The per-point limits reach the float64 kernel as doubles (once a float32 array read as
    double: garbage and an out-of-bounds read)."""
    pts = rng.uniform(0, 30, (1000, 3))
    fp = rng.uniform(0, 0.2, len(pts))
    a = noise_at(pts.astype(np.float32), Noise(octaves=8), footprint=fp, runtime=runtime)
    b = noise_at(pts, Noise(octaves=8), footprint=fp, dtype=np.float64, runtime=runtime)
    assert np.abs(a - b).max() < 1e-5
