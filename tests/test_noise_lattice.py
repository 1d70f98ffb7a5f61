"""The hash lattice (``Noise(lattice="hash")``) and the CLTEX_LANES kernels.

The hash lattice is checked the way Perlin's is in test_noise.py: against the float64
reference (cltex.reference, written from the definition h = ((s ^ X Px ^ Y Py ^ Z Pz) M
mod 2^32) >> 28, not from the kernel), for large coordinates, periods and gradients; then
for the properties that make it a stand-in for Perlin's table (the same moments, range and
per-axis slope, measured on 2^18 points, and the same radial power spectrum). The lanes kernels (16 points per work-item) must give
exactly what the one-point kernels give, including blocks cut short at the end of an array
or an image row.

Tolerances, each stated again at its assertion:
  float32 kernel vs reference at the same float32 point, |x| < 1e4:  1e-5
  float64 kernel vs reference, |x| < 50:                              1e-12
  noise-space coordinates near 1e6 (float64 input):                   1e-4
  moments of one octave, hash vs Perlin's table, 2^18 points:         3% (sampling: ~0.5%)
"""

import numpy as np
import pytest

from cltex import reference as ref
from cltex.errors import InputError
from cltex.noise import PATTERNS, Noise, hash_seed, noise_at, noise_image, noise_lanes

F32_TOL = 1e-5
F64_TOL = 1e-12
LARGE_TOL = 1e-4
KNOBS = dict(octaves=5.5, lacunarity=1.9, gain=0.6, frequency=1.7, offset=(0.3, -12.5, 7.25),
             ridge_offset=0.9, seed=77)


def reference(points, nz: Noise) -> np.ndarray:
    pts = np.asarray(points, np.float64)
    kw = dict(octaves=nz.octaves, lacunarity=nz.lacunarity, gain=nz.gain,
              frequency=nz.frequency, offset=nz.offset, seed=nz.seed, period=nz.period,
              normalize=nz.normalize, ridge_offset=nz.ridge_offset, lattice=nz.lattice)
    if nz.pattern in ("marble", "wood"):
        return ref.pattern(pts, pattern=nz.pattern, pattern_frequency=nz.pattern_frequency,
                           distortion=nz.distortion, **kw)
    return ref.fractal(pts, fractal=nz.pattern, **kw)


def error(got, expected, pattern="fbm"):
    d = np.abs(np.asarray(got, np.float64) - expected)
    return np.minimum(d, 1.0 - d) if pattern == "wood" else d


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(20261216)


@pytest.fixture
def lanes(monkeypatch):
    """Set CLTEX_NOISE_LANES for one test."""
    def set_lanes(n):
        monkeypatch.setenv("CLTEX_NOISE_LANES", str(n))
    return set_lanes


# Against the reference ------------------------------------------------------------------

CASES = [(p, 3, "plain") for p in PATTERNS] + [("fbm", 2, "plain"), ("fbm", 2, "knobs"),
                                               ("turbulence", 3, "knobs"), ("wood", 3, "knobs")]


@pytest.mark.parametrize("pattern, dim, setting", CASES)
def test_hash_float32_matches_reference(runtime, rng, pattern, dim, setting):
    if pattern == "wood" and not runtime.fp64:
        pytest.skip("wood's ring radius needs float64 at |q| >= 1e4 (README, known limit)")
    nz = Noise(pattern=pattern, lattice="hash", **(KNOBS if setting == "knobs" else {}))
    pts = np.concatenate([rng.uniform(-1e4, 1e4, (2000, dim)),
                          rng.uniform(-4, 4, (1000, dim))]).astype(np.float32)
    err = error(noise_at(pts, nz, runtime=runtime), reference(pts, nz), pattern)
    assert err.max() <= F32_TOL, f"{nz}: max error {err.max():.3g} (tol 1e-5 against float64)"


@pytest.mark.parametrize("pattern", ["fbm", "ridged", "marble"])
def test_hash_float64_matches_reference(runtime, fp64, rng, pattern):
    nz = Noise(pattern=pattern, lattice="hash", **KNOBS)
    pts = rng.uniform(-50, 50, (1000, 3))
    err = error(noise_at(pts, nz, dtype=np.float64, runtime=runtime), reference(pts, nz))
    assert err.max() <= F64_TOL, f"{nz}: max error {err.max():.3g} (tol 1e-12, |x| < 50)"


def test_hash_seeds_differ_and_fold_to_32_bits(runtime, rng):
    pts = rng.uniform(-100, 100, (2000, 3)).astype(np.float32)
    base = noise_at(pts, Noise(lattice="hash"), runtime=runtime)
    for seed in (1, 2 ** 40 + 3):
        nz = Noise(lattice="hash", seed=seed)
        got = noise_at(pts, nz, runtime=runtime)
        assert error(got, reference(pts, nz)).max() <= F32_TOL, f"seed {seed} (tol 1e-5)"
        assert np.mean(np.abs(got - base) > 1e-3) > 0.95, f"seed {seed} repeats seed 0"
    # the two halves of a 64-bit seed are xored: (a << 32) | b and b ^ a are one lattice
    assert hash_seed((5 << 32) | 9) == hash_seed(9 ^ 5) == 12
    assert hash_seed(0xFFFFFFFF) == -1
    assert np.array_equal(noise_at(pts, Noise(lattice="hash", seed=(5 << 32) | 9)),
                          noise_at(pts, Noise(lattice="hash", seed=12)))


def test_hash_differs_from_the_table(runtime, rng):
    pts = rng.uniform(-100, 100, (2000, 3)).astype(np.float32)
    a = noise_at(pts, Noise(lattice="hash"), runtime=runtime)
    b = noise_at(pts, Noise(), runtime=runtime)
    assert np.mean(np.abs(a - b) > 1e-3) > 0.95, "the hash lattice reproduces Perlin's table"


@pytest.mark.parametrize("dim", [2, 3])
def test_hash_large_coordinates(runtime, rng, dim):
    # float64 points near 1e6 / frequency (host split) and float32 ones near 1e7 cells,
    # where the float32 input itself is the point (the kernel splits it exactly)
    nz = Noise(lattice="hash", **KNOBS)
    sign = rng.choice([-1.0, 1.0], (2000, dim))
    far = sign * 1e6 / nz.frequency + rng.uniform(-100, 100, (2000, dim))
    err = error(noise_at(far, nz, runtime=runtime), reference(far, nz))
    assert err.max() <= LARGE_TOL, f"max error {err.max():.3g} at |q| ~ 1e6 (tol 1e-4)"
    plain = Noise(lattice="hash")
    p32 = (sign * 1e7 + rng.uniform(-100, 100, (2000, dim))).astype(np.float32)
    err = error(noise_at(p32, plain, runtime=runtime), reference(p32, plain))
    assert err.max() <= F32_TOL, f"float32 points at 1e7: max error {err.max():.3g} (tol 1e-5)"


def test_hash_wraps_every_2_32_cells(runtime, rng):
    # the lattice is the cell mod 2^32: q and q + 2^32 (float64 points, exact) agree, and
    # a point beyond 2^31 cells is refused as for the table (int32 cells on the host)
    nz = Noise(lattice="hash", octaves=1, normalize=False)
    pts = rng.uniform(-2.0 ** 30, 2.0 ** 30, (500, 3)).round(3)
    assert error(noise_at(pts, nz, runtime=runtime), reference(pts, nz)).max() <= LARGE_TOL
    with pytest.raises(InputError, match="points"):
        noise_at(np.full((4, 3), 2.0 ** 31 + 5), nz, runtime=runtime)


@pytest.mark.parametrize("period, dim", [((4, 6, 5), 3), ((300, 7), 2)])
def test_hash_periodic(runtime, rng, period, dim):
    # 300 cells: not a multiple of 256, where the table would repeat on its own
    nz = Noise(lattice="hash", period=period, octaves=4)
    pts = (rng.integers(-4096, 4096, (2000, dim)) / 256).astype(np.float32)   # dyadic
    base = noise_at(pts, nz, runtime=runtime)
    assert error(base, reference(pts, nz)).max() <= F32_TOL, "periodic: tol 1e-5"
    for axis in range(dim):
        moved = pts.copy()
        moved[:, axis] += nz.period[axis] * 3
        assert np.array_equal(noise_at(moved, nz, runtime=runtime), base), \
            f"axis {axis}: f(p + 3 period) != f(p) (expected exact)"


@pytest.mark.parametrize("pattern, dim", [("fbm", 3), ("ridged", 2), ("marble", 3)])
def test_hash_gradient_matches_finite_differences(runtime, rng, pattern, dim):
    nz = Noise(pattern=pattern, lattice="hash", octaves=5, frequency=1.3)
    pts = rng.uniform(-20, 20, (1000, dim)).astype(np.float32)
    value, grad = noise_at(pts, nz, gradient=True, runtime=runtime)
    p = pts.astype(np.float64)
    h = 1e-6
    fd = np.zeros(p.shape)
    kink = np.zeros(len(p), bool)
    f0 = reference(p, nz)
    for axis in range(dim):
        e = np.zeros(dim)
        e[axis] = h
        fp, fm = reference(p + e, nz), reference(p - e, nz)
        kink |= np.abs((fp - f0) - (f0 - fm)) / h > 1e-3      # |n| kinks of ridged
        fd[:, axis] = (fp - fm) / (2 * h)
    assert kink.mean() < 0.01
    assert error(value, f0).max() <= F32_TOL
    err = (np.abs(grad - fd) / (1 + np.abs(fd)))[~kink]
    assert err.max() <= 1e-4, f"{pattern} {dim}D: gradient error {err.max():.3g} (tol 1e-4 (1 + |g|))"


# Statistics: a stand-in for the table ------------------------------------------------------

@pytest.mark.parametrize("dim", [2, 3])
def test_hash_has_the_tables_statistics(runtime, dim):
    # one octave at 2^18 points over 2^18 / 64 cells: mean, E|n|, E n^2, range, and the
    # gradient's spread per axis (isotropy), hash against Perlin's table
    pts = np.random.default_rng(dim).uniform(0, 4096, (1 << 18, dim)).astype(np.float32)
    stats = {}
    for lattice in ("perlin", "hash"):
        nz = Noise(octaves=1, normalize=False, lattice=lattice)
        v, g = noise_at(pts, nz, gradient=True, runtime=runtime)
        stats[lattice] = dict(mean=float(v.mean()), abs=float(np.abs(v).mean()),
                              sq=float((v * v).mean()), lo=float(v.min()), hi=float(v.max()),
                              axes=np.sqrt((g.astype(np.float64) ** 2).mean(0)))
    t, h = stats["perlin"], stats["hash"]
    assert abs(h["mean"]) < 0.01, f"hash mean {h['mean']:.4f} (expected ~0)"
    for key in ("abs", "sq"):
        assert abs(h[key] / t[key] - 1) < 0.03, f"{key}: hash {h[key]:.4f}, table {t[key]:.4f}"
    assert -1.2 < h["lo"] < -0.8 and 0.8 < h["hi"] < 1.2, f"range [{h['lo']:.3f}, {h['hi']:.3f}]"
    # Perlin's 16 gradients favour y (12 of 16 have a y component, 11 an x, 9 a z: about
    # 5% more rms slope along y), and the hash, which picks among the same 16 uniformly,
    # must show the same spread per axis, not a new one
    axes = h["axes"]
    assert np.all(np.abs(axes / t["axes"] - 1) < 0.03), f"hash {axes}, table {t['axes']}"


def band_powers(img: np.ndarray) -> np.ndarray:
    """Share of the image's power in octave-wide rings of frequency (1-8, 8-16, 16-32,
    32-64, 64-128 cycles per image)."""
    f = np.abs(np.fft.fftshift(np.fft.fft2(img - img.mean()))) ** 2
    y, x = np.indices(f.shape)
    r = np.hypot(x - img.shape[1] // 2, y - img.shape[0] // 2)
    bands = np.array([f[(r >= lo) & (r < hi)].mean() for lo, hi in
                      ((1, 8), (8, 16), (16, 32), (32, 64), (64, 128))])
    return bands / bands.sum()


def test_hash_has_the_tables_spectrum(runtime):
    # one octave at 8 pixels per cell, three seeds per lattice averaged: the radial power
    # spectrum band by band (seeds of the table alone differ by up to 30% in a band, so
    # three are averaged; measured hash / table: 0.90-1.15)
    spectra = {}
    for lattice in ("perlin", "hash"):
        spectra[lattice] = np.mean([band_powers(noise_image(
            Noise(octaves=1, normalize=False, lattice=lattice, seed=seed), 512, extent=64,
            band_limit=False, runtime=runtime).astype(np.float64)) for seed in (0, 1, 2)], 0)
    main = spectra["perlin"] > 0.01
    ratio = spectra["hash"][main] / spectra["perlin"][main]
    assert np.all(np.abs(ratio - 1) < 0.2), f"band power hash / table {ratio.round(3)} (tol 20%)"


# Lanes: 16 points per work-item give what one point per work-item gives --------------------

@pytest.mark.parametrize("lattice", ["perlin", "hash"])
@pytest.mark.parametrize("n", [1, 15, 17, 1000])
def test_lanes_equal_one_lane_on_points(runtime, rng, lanes, lattice, n):
    # blocks of 16 cut short by n; every pattern path (value, gradient, band limit)
    nz = Noise(pattern="ridged", octaves=4.5, lattice=lattice)
    pts = rng.uniform(-30, 30, (n, 3)).astype(np.float32)
    fp = rng.uniform(0, 0.05, n)
    got = {}
    for count in (1, 16):
        lanes(count)
        got[count] = (noise_at(pts, nz, runtime=runtime),
                      noise_at(pts, nz, gradient=True, runtime=runtime),
                      noise_at(pts, nz, footprint=fp, runtime=runtime),
                      noise_at(pts[:, :2].copy(), nz, runtime=runtime))
    a, b = got[1], got[16]
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])
    assert np.array_equal(a[1][0], b[1][0]) and np.array_equal(a[1][1], b[1][1])


@pytest.mark.parametrize("lattice", ["perlin", "hash"])
@pytest.mark.parametrize("width", [1, 16, 37])
def test_lanes_equal_one_lane_on_images(runtime, lanes, lattice, width):
    # rows that end mid-block (37 = 2 x 16 + 5) and images narrower than a block
    nz = Noise(pattern="marble", octaves=3, lattice=lattice)
    got = {}
    for count in (1, 16):
        lanes(count)
        got[count] = (noise_image(nz, width, 23, z=0.4, runtime=runtime),
                      noise_image(nz, width, 23, gradient=True, runtime=runtime))
    assert np.array_equal(got[1][0], got[16][0])
    assert np.array_equal(got[1][1][0], got[16][1][0])
    assert np.array_equal(got[1][1][1], got[16][1][1])


def test_lane_choice(runtime, monkeypatch):
    monkeypatch.delenv("CLTEX_NOISE_LANES", raising=False)
    # the rule of noise_lanes' docstring, measured in bench/RESULTS_devices.md
    import re

    cpu = bool(runtime.device.type & 2)           # CL_DEVICE_TYPE_CPU
    platform = f"{runtime.device.platform.name} {runtime.device.platform.version}"
    mesa = any(m in platform for m in ("rusticl", "Clover", "Mesa"))
    llvm = re.search(r"LLVM (\d+)", platform)
    new_pocl = "PoCL" in platform and llvm and int(llvm.group(1)) >= 15
    assert noise_lanes(Noise(lattice="hash"), runtime=runtime) == (16 if cpu and not mesa else 1)
    assert noise_lanes(Noise(), runtime=runtime) == (16 if cpu and not mesa and new_pocl else 1)
    assert noise_lanes(Noise(lattice="hash"), np.float64, runtime=runtime) == 1
    monkeypatch.setenv("CLTEX_NOISE_LANES", "3")
    with pytest.raises(InputError, match="CLTEX_NOISE_LANES"):
        noise_lanes(Noise(lattice="hash"), runtime=runtime)


def test_lattice_is_validated():
    with pytest.raises(InputError, match="lattice"):
        Noise(lattice="simplex")
    with pytest.raises(InputError, match="period"):
        Noise(lattice="hash", period=2 ** 20, octaves=12)     # 2^20 x 2^11 > int32
