"""Procedural noise on the OpenCL device: Improved Perlin noise, fractal sums, marble and wood.

Conventions
-----------
A point x of the domain maps to noise space as q = frequency * x + offset. Octave i
evaluates noise(lacunarity^i q) with amplitude gain^i (see kernels/noise.cl for every
formula). 2D noise is Perlin's 3D noise at z = 0. Gradients are d value / d x, in the
domain's units. ``noise_image`` samples pixel (i, j) (row 0 on top) at the centre of the
pixel, with x to the right and y up.

Measured output ranges (normalize=True, 8 octaves, 4M points; see README):
fbm within (-1, 1), turbulence and ridged within [0, 1], marble [0, 1], wood [0, 1).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, fields

import numpy as np

from . import device
from .checks import MAX_SIDE, array, choice, fail, image_size, number, real_dtype
from .permutation import permutation
from .runtime import Runtime, entry_options, is_mesa, resolve

FRACTALS = ("fbm", "turbulence", "ridged")
LATTICES = ("perlin", "hash")
PATTERNS = FRACTALS + ("marble", "wood")
# Per-pattern defaults of the fields left as None: one place, read by Noise and the CLI.
PATTERN_DEFAULTS = {
    "marble": {"pattern_frequency": 0.5, "distortion": 4.0},
    "wood": {"pattern_frequency": 1.5, "distortion": 0.8},
}
MAX_OCTAVES = 32
# Moments of one octave of Improved Noise, measured on 4M random points per dimension
# (E n = 0 by symmetry): used for the mean of octaves faded out by a band limit.
ABS_MEAN = {2: 0.2074, 3: 0.2204}      # E|n|
SQUARE_MEAN = {2: 0.0653, 3: 0.0731}   # E n^2
MAX_IMAGE_SIDE = MAX_SIDE      # the largest image side (``cltex.checks.MAX_SIDE``)
_KERNEL_FILE = "noise.cl"


@dataclass(frozen=True)
class Noise:
    """Settings of a noise pattern; every evaluation call takes one.

    pattern : str
        "fbm", "turbulence", "ridged", "marble" or "wood".
    octaves : float in [0, 32]
        Number of octaves; a fraction blends the last octave in by that weight.
    lacunarity : float > 0
        Frequency ratio between octaves (integer values take the exact-lattice path).
    gain : float >= 0
        Amplitude ratio between octaves.
    frequency : float > 0
        Noise-space cells per domain unit.
    offset : (3,) float
        Added in noise space after the frequency (q = frequency x + offset).
    seed : int
        0 is Perlin's published permutation; others shuffle it deterministically (with
        ``lattice="hash"``, the seed is hashed into the corners instead).
    lattice : str
        "perlin": Perlin's permutation table (seed 0 is his reference noise), which repeats
        every 256 cells. "hash": the corner gradients come from an integer hash of the cell
        (FastNoise2's primes) instead of table lookups, 2-3x faster on a CPU, repeating
        every 2^32 cells; the same 12 gradients and the same statistics
        (bench/RESULTS_noise_quality.md), but other values.
    period : int or (D,) ints or None
        Lattice cells per axis after which the noise repeats (needs integer lacunarity).
    normalize : bool
        Divide by the sum of octave amplitudes (FastNoiseLite's "fractal bounding").
    ridge_offset : float
        The ridged sum's offset: octave term (ridge_offset - |n|)^2.
    pattern_frequency : float or None
        Marble: stripes per noise-space unit along x; wood: rings per unit of radius
        around the z axis. None takes ``PATTERN_DEFAULTS`` of the pattern.
    distortion : float or None
        Marble and wood: amplitude of the turbulence added to the stripe phase.
    """

    pattern: str = "fbm"
    octaves: float = 8.0
    lacunarity: float = 2.0
    gain: float = 0.5
    frequency: float = 1.0
    offset: tuple = (0.0, 0.0, 0.0)
    seed: int = 0
    lattice: str = "perlin"
    period: object = None
    normalize: bool = True
    ridge_offset: float = 1.0
    pattern_frequency: float | None = None
    distortion: float | None = None

    def __post_init__(self):
        choice("pattern", self.pattern, PATTERNS)
        choice("lattice", self.lattice, LATTICES)
        for name, value in PATTERN_DEFAULTS.get(self.pattern, PATTERN_DEFAULTS["marble"]).items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        number("octaves", self.octaves, 0, MAX_OCTAVES)
        number("lacunarity", self.lacunarity, 0, 1e6, lo_open=True)
        number("gain", self.gain, 0, 1e6)
        number("frequency", self.frequency, 0, 1e12, lo_open=True)
        number("ridge_offset", self.ridge_offset, -1e6, 1e6)
        number("pattern_frequency", self.pattern_frequency, -1e12, 1e12)
        number("distortion", self.distortion, -1e6, 1e6)
        off = np.asarray(self.offset, dtype=np.float64).reshape(-1)
        if off.size not in (2, 3) or not np.all(np.isfinite(off)):
            raise fail("offset", "2 or 3 finite numbers", repr(self.offset))
        object.__setattr__(self, "offset", tuple(float(v) for v in np.pad(off, (0, 3 - off.size))))
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise fail("seed", "an integer", repr(self.seed))
        if not 0 <= int(self.seed) < 2 ** 63:
            raise fail("seed", "0 <= seed < 2**63", repr(self.seed))
        if self.period is not None:
            per = np.atleast_1d(np.asarray(self.period, dtype=np.float64))
            if per.size not in (1, 2, 3) or np.any(per < 1) or np.any(per != np.round(per)) \
                    or np.any(per > 2 ** 20):
                raise fail("period", "whole numbers of lattice cells in [1, 2**20]",
                           repr(self.period))
            if not self.integer_lacunarity:
                raise fail("period", "an integer lacunarity (only then does every octave repeat)",
                           f"lacunarity {self.lacunarity!r}")
            per = np.broadcast_to(per, (3,)) if per.size == 1 else np.pad(per, (0, 3 - per.size),
                                                                          constant_values=256)
            object.__setattr__(self, "period", tuple(int(v) for v in per))
            _period_table(self)  # validates that the per-octave moduli fit in int32

    @property
    def integer_lacunarity(self) -> bool:
        return float(self.lacunarity).is_integer()

    def replace(self, **changes) -> "Noise":
        """A copy with some fields changed (validated again)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return Noise(**values)


def defaults() -> dict:
    """Field name to default value of ``Noise``: the one place the CLI reads them from."""
    return {f.name: f.default for f in fields(Noise)}


def _period_table(noise: Noise) -> np.ndarray:
    """Per octave i: the period P L^i per axis (256 once it is a multiple of 256) and the
    mask the lattice cell is carried with (255 from then on, else -1: no reduction);
    int32 rows of 8, with two rows more than octaves (the kernel reads the next row)."""
    count = int(math.ceil(noise.octaves)) + 2
    L = int(noise.lacunarity)
    rows = np.zeros((count, 8), dtype=np.int64)
    per = noise.period if noise.period is not None else (256, 256, 256)
    # the hash lattice has no 256-cell repeat to fall back on (and without a period the
    # kernel reads no period)
    table = noise.lattice == "perlin" or noise.period is None
    for i in range(count):
        p_i = [int(p) * L ** i for p in per]
        periods = [256 if table and p % 256 == 0 else p for p in p_i]
        rows[i, 0:3] = periods
        rows[i, 4:7] = [255 if table and p == 256 else -1 for p in periods]
        if i < count - 1 and max(periods) * max(L, 1) >= 2 ** 31:
            hint = "a period that divides 256" if table else "a smaller period"
            raise fail("period", "lattice periods within int32 (use fewer octaves, an even "
                       f"lacunarity or {hint})",
                       f"{noise.period} with lacunarity {L} over {noise.octaves} octaves")
    return rows.astype(np.int32)


def _two_float(value: float, dtype) -> tuple:
    hi = dtype(value)
    lo = dtype(value - float(hi))
    return hi, lo


def _octave_table(noise: Noise, dtype) -> np.ndarray:
    """Per octave i, four reals: L^i as hi + lo (exact products for fractional lacunarity),
    the amplitude norm g^i w_i and L^i; all formed in float64, two spare rows."""
    count = int(math.ceil(noise.octaves)) + 2
    full = math.floor(noise.octaves)
    norm = _norm(noise)
    out = np.zeros((count, 4), dtype=np.float64)
    for i in range(count):
        scale = float(noise.lacunarity) ** i
        weight = 1.0 if i < full else (noise.octaves - full if i == full else 0.0)
        hi, lo = _two_float(scale, dtype)
        out[i] = (hi, lo, norm * noise.gain ** i * weight if weight else 0.0, scale)
    with np.errstate(over="ignore"):
        finite = np.all(np.isfinite(out[:, 2:].astype(dtype)))
    if not finite:
        raise fail("gain", f"octave amplitudes within {np.dtype(dtype).name} (normalize, or "
                   "use fewer octaves or dtype=float64)", f"{noise.gain} over {noise.octaves} "
                   f"octaves (lacunarity {noise.lacunarity}), which overflows")
    return out.astype(dtype).reshape(-1)


def _norm(noise: Noise) -> float:
    """1, or 1 / the sum of the octave amplitudes (ridged: times ridge_offset^2)."""
    if not noise.normalize:
        return 1.0
    full = math.floor(noise.octaves)
    total = math.fsum(float(noise.gain) ** i for i in range(full))
    if noise.octaves > full:
        total += (noise.octaves - full) * float(noise.gain) ** full
    if noise.pattern == "ridged":
        total *= noise.ridge_offset ** 2
    return 1.0 / total if 0 < total < math.inf else 1.0


# the program of one kernel of kernels/noise.cl: a first run compiles only that one
ENTRIES = {"noise_points": entry_options("points"), "noise_points_split": entry_options("split"),
           "noise_grid": entry_options("grid"), "noise_height": entry_options("height")}


def build_options(noise: Noise, dim: int, *, gradient: bool = False, dtype=np.float32,
                  band_limit: bool = False, count: int | None = None,
                  runtime: Runtime | str | None = None, entry: str | None = None) -> tuple:
    """The build options of kernels/noise.cl that evaluate ``noise`` in ``dim`` (2 or 3)
    dimensions: ``count`` octaves computed (default all, ceil(octaves)), d value / d x if
    ``gradient``, per-point octave limits if ``band_limit``, a float32 or float64
    ``dtype`` (wood in float32 takes its ring phase in float64 where the ``runtime``'s
    device has cl_khr_fp64). ``entry``: the one kernel of ``ENTRIES`` the program holds
    (``noise_at`` runs noise_points for float32 points, noise_points_split for float64 ones
    evaluated in float32; ``height_on_device`` noise_height); None: all of them."""
    octaves = int(math.ceil(noise.octaves))
    count = octaves if count is None else min(count, octaves)
    fractal = noise.pattern if noise.pattern in FRACTALS else "turbulence"
    opts = [f"-DCLTEX_DIM={dim}", f"-DCLTEX_FRACTAL={FRACTALS.index(fractal)}",
            f"-DCLTEX_PATTERN={max(PATTERNS.index(noise.pattern) - 2, 0)}",
            f"-DCLTEX_OCTAVE_COUNT={count}"]
    lanes = noise_lanes(noise, dtype, runtime)
    if lanes > 1:
        opts[-1] = f"-DCLTEX_LANES={lanes}"     # the octave count is an argument then
    elif count <= (3 if dim == 2 else 1):   # measured: see CLTEX_SERIAL_CORNERS in perlin.h
        opts.append("-DCLTEX_SERIAL_CORNERS")
    if noise.lattice == "hash":
        opts.append("-DCLTEX_HASH")
    if noise.period is not None:
        opts.append("-DCLTEX_PERIODIC")
    if not noise.integer_lacunarity:
        opts.append("-DCLTEX_FRACTIONAL_LACUNARITY")
    if gradient:
        opts.append("-DCLTEX_GRADIENT")
    if band_limit:
        opts.append("-DCLTEX_BAND_LIMIT")
    if np.dtype(dtype).type is np.float64:
        opts.append("-DCLTEX_FP64")
    elif noise.pattern == "wood" and resolve(runtime).fp64:
        opts.append("-DCLTEX_WOOD_FP64")
    return tuple(opts) + (ENTRIES[entry] if entry is not None else ())


def noise_lanes(noise: Noise, dtype=np.float32, runtime: Runtime | str | None = None) -> int:
    """Points per work-item of the noise kernels (kernels/common.h's CLTEX_LANES).

    Measured on the CPU implementations a user may have (bench/RESULTS_devices.md):
    the hash lattice wants 16 (one AVX-512 register of float32 points) everywhere but
    Mesa's rusticl (llvmpipe, 2.6x slower at 16); Perlin's table wants 1 (PoCL's work-item
    loop vectoriser makes gathers of its lookups) where PoCL is built on LLVM 14 or Intel's
    runtime runs it, but 16 on PoCL with LLVM 15 or later, whose vectoriser gives up on the
    one-lane kernels (6.9x slower) and which makes real gathers of the 16 lanes. 1 on a GPU
    (a work-item is a lane already) and in float64. ``CLTEX_NOISE_LANES`` (1, 4, 8 or 16)
    overrides the choice for float32, for tests and measurements."""
    if np.dtype(dtype).type is np.float64:
        return 1
    env = os.environ.get("CLTEX_NOISE_LANES", "").strip()
    if env:
        if env not in ("1", "4", "8", "16"):
            raise fail("CLTEX_NOISE_LANES", "1, 4, 8 or 16", repr(env))
        return int(env)
    import pyopencl as cl

    dev = resolve(runtime).device
    if not dev.type & cl.device_type.CPU or is_mesa(dev):
        return 1
    if noise.lattice == "hash":
        return 16
    platform = f"{dev.platform.name} {dev.platform.version}"
    llvm = re.search(r"LLVM (\d+)", platform)
    return 16 if "PoCL" in platform and llvm and int(llvm.group(1)) >= 15 else 1


class _Program:
    """The built kernels and uploaded tables for one (runtime, Noise, dim, gradient, dtype)."""

    def __init__(self, rt: Runtime, noise: Noise, dim: int, gradient: bool, dtype,
                 band_limit: bool = False, count: int | None = None):
        self.rt, self.noise, self.dim, self.gradient = rt, noise, dim, gradient
        self.real = np.dtype(dtype).type
        if self.real is np.float64:
            rt.require_fp64("dtype=float64")
        octaves = int(math.ceil(noise.octaves))
        count = octaves if count is None else min(count, octaves)
        self.options = build_options(noise, dim, gradient=gradient, dtype=dtype,
                                     band_limit=band_limit, count=count, runtime=rt)
        self.lanes = noise_lanes(noise, dtype, rt)
        self.perm = rt.cached(("permutation", noise.seed if noise.lattice == "perlin" else 0),
                              lambda: rt.to_device(permutation(noise.seed)))
        self.seed = np.int32(hash_seed(noise.seed) if noise.lattice == "hash" else 0)
        self.itab = rt.to_device(_period_table(noise))
        self.otab = rt.to_device(_octave_table(noise, self.real))
        R = self.real
        pat_hi, pat_lo = _two_float(noise.pattern_frequency, R)
        self.tail = [np.int32(count),
                     np.int32(int(noise.lacunarity) if noise.integer_lacunarity else 0),
                     R(noise.lacunarity), R(noise.ridge_offset), R(_octave_mean(noise, dim)),
                     pat_hi, pat_lo,
                     R(noise.distortion), R(noise.frequency)]

    def params(self, out, grad, band):
        return [self.perm, self.seed, self.itab, self.otab, *self.tail, band, out, grad]

    def kernel(self, name):
        return self.rt.kernel(_KERNEL_FILE, name, self.options + ENTRIES[name])

    def run(self, name, global_size, args, count, band=None):
        """Run kernel ``name`` over ``global_size``; return (values (count,), gradients
        (count, dim) or None). The kernels have no bounds checks (an early exit stops
        PoCL's vectoriser), so axis 0 runs as a multiple of 16 plus an exact tail launch
        (``device.enqueue``)."""
        rt = self.rt
        vals, out, finish = device.host_result(rt, (count,), self.real)
        if self.gradient:
            grads, grad, finish_grad = device.host_result(rt, (count, self.dim), self.real)
        else:
            grad = rt.empty(4)
        band_buf = rt.to_device(band) if band is not None else rt.empty(4)
        lanes = self.lanes
        size = (-(-global_size[0] // lanes), *global_size[1:])   # a work-item per lanes
        device.enqueue(rt, self.kernel(name), (*args, *self.params(out, grad, band_buf)),
                       size, 16 if lanes == 1 else 4)
        return finish(), finish_grad() if self.gradient else None


def hash_seed(seed: int) -> int:
    """The hash lattice's 32-bit seed (as int32) of a ``Noise.seed``: its two halves xored."""
    s = (int(seed) ^ (int(seed) >> 32)) & 0xFFFFFFFF
    return s - (1 << 32) if s >= 1 << 31 else s


def _scalars(values, dtype, count):
    """``count`` numpy scalars of ``dtype`` (zero-padded): kernels take per-axis scalars."""
    v = list(values) + [0] * (count - len(values))
    return [dtype(x) for x in v[:count]]


def _split64(q: np.ndarray, name: str = "points"):
    """float64 noise-space coordinates to (int32 lattice cell, fraction in [0, 1))."""
    cell = np.floor(q)
    frac = q - cell
    if np.any(np.abs(cell) >= 2 ** 31):
        raise fail(name, "noise-space coordinates within 2**31 cells", "coordinates beyond")
    return cell.astype(np.int32), frac


def _device_reach(noise: Noise, offset: np.ndarray) -> float:
    """The largest |coordinate| the lanes kernel passes unflagged: within the cell limit
    once scaled and offset (rounded down to float32, so that it never passes more)."""
    limit, _ = _cell_limit(noise)
    x = (limit - float(np.abs(offset).max(initial=0.0))) / noise.frequency
    x32 = np.float32(max(x, 0.0))
    return float(np.nextafter(x32, np.float32(0)) if x32 > x else x32)


def _cell_limit(noise: Noise) -> tuple[float, str]:
    """The largest |noise-space coordinate| the kernels carry exactly, and why."""
    if noise.period is not None:
        return 2.0 ** 24, "periodic noise"
    if not noise.integer_lacunarity:
        return 2.0 ** 24, "fractional lacunarity"
    if noise.pattern == "marble":
        return 2.0 ** 24, "marble"
    return 2.0 ** 31, "noise"


def _split_args(noise: Noise, dim: int, real) -> list:
    """The kernel arguments of the split of frequency x + offset that noise_points and
    noise_height make on the device: f_hi, f_lo, the offset's cells (3 int32) and
    fractions (3 real), the reach of float32 points."""
    offset = np.asarray(noise.offset[:dim], np.float64)
    o_cell, o_frac = _split64(offset)
    f_hi, f_lo = _two_float(noise.frequency, real)
    return [f_hi, f_lo, *_scalars(o_cell, np.int32, 3), *_scalars(o_frac, real, 3),
            real(_device_reach(noise, offset))]


def _check_reach(name: str, reach: float, noise: Noise) -> None:
    limit, what = _cell_limit(noise)
    if reach >= limit:
        raise fail(name, f"noise-space coordinates |q| < {limit:.3g} (2^{int(math.log2(limit))}) "
                   f"for {what}", f"coordinates reaching {reach:.3g} cells")


def _check_points(points) -> np.ndarray:
    """``points`` as an (N, 2) or (N, 3) numeric array (values are checked by _largest, or
    by a lanes kernel itself)."""
    arr = array("points", points, ndim=2, kinds="fiu", finite=False)
    if arr.shape[1] not in (2, 3):
        raise fail("points", "shape (N, 2) or (N, 3)", f"shape {arr.shape}")
    return arr


def _largest(arr: np.ndarray) -> float:
    """max |coordinate|; one pass for the minimum and one for the maximum, which also find
    a NaN or an infinity (they propagate through both)."""
    if not arr.size:
        return 0.0
    lo, hi = float(arr.min()), float(arr.max())
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise fail("points", "finite values", "NaN or infinity")
    return max(-lo, hi)


def noise_at(points, noise: Noise = Noise(), *, gradient: bool = False, dtype=np.float32,
             footprint=None, runtime: Runtime | str | None = None):
    """Evaluate ``noise`` at points.

    Parameters
    ----------
    points : (N, 2) or (N, 3) array
        Domain coordinates. float32 points are transformed on the device with exact
        products (fma); float64 points are split into lattice cell and fraction on the
        host, so the result is as precise for |q| ~ 1e6 as near the origin.
    gradient : bool
        Also return d value / d x, shape (N, D).
    dtype : float32 or float64
        The device precision (float64 needs cl_khr_fp64).
    footprint : (N,) float or None
        The size of each point's pixel in domain units (e.g. |dp/dx| of a G-buffer). Octaves
        whose wavelength is under two pixels are faded out per point (limit 1 + log_L(1/(2c)),
        c cells per pixel, fractionally, down to no octave at all), the faded part replaced by
        the octave's mean (``_octave_mean``), and no octave finer than the finest pixel needs
        is computed at all.

    Returns
    -------
    values : (N,) dtype, or (values, gradients) when ``gradient``.
    """
    real = real_dtype(dtype)
    rt = resolve(runtime)
    arr = _check_points(points)
    n, dim = arr.shape
    # float32 points on a lanes kernel are checked by the kernel itself (``bad``)
    lanes = noise_lanes(noise, real, rt)
    on_device = lanes > 1 and arr.dtype == np.float32 and real is np.float32 and n > 0
    if not on_device:
        largest = _largest(arr)
    band, count = None, None
    if footprint is not None:
        band, count = _band(footprint, n, noise)
        if band is not None and noise.pattern not in FRACTALS:
            # marble and wood map the sum through sin / fract: the faded octaves' mean
            # must enter the sum in the kernel (per point), not the result after it, so
            # every octave runs; a point's value then does not depend on the others'
            # footprints (the renderer shades in bands)
            count = int(math.ceil(noise.octaves))
        band = None if band is None else band.astype(real)   # the kernel reads real[]
    prog = _Program(rt, noise, dim, gradient, real, band_limit=band is not None, count=count)
    if n == 0:
        vals, grads = np.zeros(0, real), np.zeros((0, dim), real)
        return (vals, grads) if gradient else vals
    offset = np.asarray(noise.offset[:dim], np.float64)
    if not on_device:
        _check_reach("points", largest * noise.frequency + float(np.abs(offset).max()), noise)
    if real is np.float64 or arr.dtype != np.float64:
        pts = np.ascontiguousarray(arr, dtype=real)
        # the caller's own memory where it can be (no copy on a CPU device): the call
        # returns only once the kernel has finished with it
        src = device.host_buffer(rt, pts) if pts.flags.writeable else rt.to_device(pts)
        if on_device:
            _, bad_buf, bad_done = device.host_result(rt, (-(-n // lanes),), np.int32)
        else:
            bad_buf = rt.empty(4)
        args = [src, np.int32(n), *_split_args(noise, dim, real), bad_buf]
        vals, grads = prog.run("noise_points", (n,), args, n, band)
        if on_device and bad_done().any():
            # a point the kernel flagged: the host check names it (or, at the last ulp of
            # the float32 limit, accepts it: the values stand)
            _check_reach("points", _largest(arr) * noise.frequency
                         + float(np.abs(offset).max()), noise)
    else:
        cell, frac = _split64(noise.frequency * arr + offset)
        args = [rt.to_device(cell), rt.to_device(frac.astype(real)), np.int32(n)]
        vals, grads = prog.run("noise_points_split", (n,), args, n, band)
    if band is not None and count < math.ceil(noise.octaves):
        # octaves past the finest pixel's limit were not computed: all of them faded to
        # their mean at every point, so add that mean once
        amps = _octave_table(noise, np.float64).reshape(-1, 4)[count:math.ceil(noise.octaves), 2]
        vals += real(_octave_mean(noise, dim) * amps.sum())
    return (vals, grads) if gradient else vals


def height_entry(noise: Noise, runtime: Runtime | str | None = None) -> str:
    """The kernel of ``ENTRIES`` a solid noise bump's height runs (``bump.height_planes``):
    noise_height on the device G-buffer where this device takes float32 points in lanes,
    else noise_points (``NoiseHeight.evaluate`` through ``noise_at``)."""
    return "noise_height" if noise_lanes(noise, np.float32, runtime) > 1 else "noise_points"


def height_on_device(rt: Runtime, noise: Noise, g, pad: int, npix: int, scale: float,
                     out) -> bool:
    """A solid noise height and its derivatives along p_u and p_v at the hit pixels of a
    float32 device G-buffer (``g``: its buffer, ``pad``, ``npix``: cltex.gbuffer_device's
    layout), what ``bump_height.NoiseHeight(noise, "position", scale).evaluate`` computes,
    written on the device into ``out`` as ``pad`` values then the planes h, d_u, d_v
    (``bump.height_planes``' layout): kernels/noise.cl ``noise_height``, no host pass.
    False, ``out`` not to be used, where ``height_entry`` is not noise_height (the host
    path then) or a hit point is out of float32 reach or a value is not finite (the host
    path names it). The queue is drained on return."""
    if height_entry(noise, rt) != "noise_height":
        return False
    if npix == 0:
        return True
    prog = _Program(rt, noise, 3, True, np.float32)
    groups = -(-npix // prog.lanes)
    _, bad_buf, bad_done = device.host_result(rt, (groups,), np.int32)
    none = rt.empty(4)
    args = [g, np.int32(pad), np.int32(npix), np.float32(scale),
            *_split_args(noise, 3, np.float32), bad_buf, *prog.params(out, none, none)]
    device.enqueue(rt, prog.kernel("noise_height"), args, groups, 4)
    return not bad_done().any()


def _octave_mean(noise: Noise, dim: int) -> float:
    """The mean of one octave's term f(n): 0 (fbm), E|n| (turbulence, marble, wood) or
    E (ridge_offset - |n|)^2 (ridged)."""
    if noise.pattern == "fbm":
        return 0.0
    if noise.pattern == "ridged":
        ro = noise.ridge_offset
        return ro * ro - 2 * ro * ABS_MEAN[dim] + SQUARE_MEAN[dim]
    return ABS_MEAN[dim]


def _band(footprint, n: int, noise: Noise):
    """Per-point octave limits 1 + log_L(1 / (2 c)), c = footprint x frequency cells per
    pixel, and the number of octaves the largest limit needs (the normalisation stays that
    of all ``noise.octaves``: a band-limited value is the same sum, less its fine octaves)."""
    fp = np.asarray(footprint, np.float64).reshape(-1)
    if fp.shape != (n,) or not np.all(np.isfinite(fp)) or np.any(fp < 0):
        raise fail("footprint", f"{n} finite values >= 0 (one per point)",
                   f"shape {np.shape(footprint)}")
    if noise.lacunarity <= 1:
        return None, None
    with np.errstate(divide="ignore"):
        limit = 1.0 + np.log(1.0 / (2.0 * fp * noise.frequency)) / math.log(noise.lacunarity)
    limit = np.clip(limit, 0.0, noise.octaves)
    needed = float(limit.max()) if n else noise.octaves
    return limit, max(int(math.ceil(needed)), 1)


def band_limited_octaves(noise: Noise, cells_per_pixel: float) -> float:
    """Octave count after dropping octaves finer than about two pixels.

    Octave i has a wavelength of 1 / L^i noise cells, i.e. 1 / (L^i c) pixels for c cells
    per pixel; it is kept while that is >= 2 pixels, so the count is 1 + log_L(1 / (2 c)),
    fractional so that octaves fade in and out smoothly as the zoom changes; never below 1.
    """
    if cells_per_pixel <= 0 or noise.lacunarity <= 1:
        return noise.octaves
    if not math.isfinite(cells_per_pixel):
        return float(min(1.0, noise.octaves))
    limit = 1.0 + math.log(1.0 / (2.0 * cells_per_pixel)) / math.log(noise.lacunarity)
    return float(min(noise.octaves, max(limit, min(1.0, noise.octaves))))


def noise_image(noise: Noise = Noise(), width: int = 512, height: int | None = None, *,
                extent: float = 8.0, center=None, zoom: float = 1.0, rotation: float = 0.0,
                z: float | None = None, band_limit: bool = True, gradient: bool = False,
                dtype=np.float32, runtime: Runtime | str | None = None):
    """An image of ``noise``: (height, width) values, row 0 on top.

    The image spans ``extent / zoom`` domain units across (square pixels), centred at
    ``center`` (default: extent/2 on each axis, so at zoom 1 the image covers
    [0, extent] x [0, extent * height / width]), rotated by ``rotation`` degrees
    counter-clockwise; x grows to the right, y upwards. ``z=None`` evaluates 2D noise,
    a number evaluates the 3D noise on the plane z = that value.

    band_limit : bool
        Drop octaves whose wavelength is under two pixels (``band_limited_octaves``):
        zooming in brings new octaves in, zooming out costs fewer.
    gradient : bool
        Also return d value / d (x, y[, z]) as (height, width, D).
    """
    width, height = image_size(width, height)
    extent = number("extent", extent, 1e-12, 1e12)
    zoom = number("zoom", zoom, 1e-12, 1e12)
    rotation = number("rotation", rotation)
    if center is None:
        center = (extent / 2, extent * height / width / 2)
    center = np.asarray(center, np.float64).reshape(-1)
    if center.size != 2 or not np.all(np.isfinite(center)):
        raise fail("center", "2 finite numbers", repr(center))
    dim = 2 if z is None else 3
    zval = 0.0 if z is None else number("z", z)
    real = real_dtype(dtype)
    rt = resolve(runtime)
    plane = width * height * np.dtype(real).itemsize
    device.check_memory(rt, "width, height", f"a {width} x {height} noise image",
                        plane * (1 + dim * bool(gradient)), plane * (dim if gradient else 1))

    pixel = extent / (zoom * width)   # domain units per pixel
    a = math.radians(rotation)
    ex = np.array([math.cos(a), math.sin(a), 0.0]) * pixel      # one column to the right
    ey = np.array([math.sin(a), -math.cos(a), 0.0]) * pixel     # one row down
    corner = np.array([center[0], center[1], zval]) \
        - ex * (width - 1) / 2 - ey * (height - 1) / 2          # centre of pixel (0, 0)
    f = noise.frequency
    q0 = f * corner + np.asarray(noise.offset)
    if dim == 2:
        q0[2] = 0.0
    if band_limit:
        noise = noise.replace(octaves=band_limited_octaves(noise, f * pixel))
    prog = _Program(rt, noise, dim, gradient, real)
    reach = float(np.abs(q0).max()) + f * pixel * (width + height)
    if noise.period is None:
        _check_reach("center", reach, noise)
    o_cell, o_frac = _split64(q0, "center")
    if noise.period is not None:   # exact: the noise repeats; keeps the kernel's cells < 2^24
        o_cell = np.mod(o_cell, np.asarray(noise.period[:3])).astype(np.int32)
    args = [np.int32(width), np.int32(height), *_scalars(o_cell, np.int32, 3),
            *_scalars(o_frac, real, 3), *_scalars(f * ex, real, 3), *_scalars(f * ey, real, 3)]
    vals, grads = prog.run("noise_grid", (width, height), args, width * height)
    vals = vals.reshape(height, width)
    if gradient:
        return vals, grads.reshape(height, width, dim)
    return vals
