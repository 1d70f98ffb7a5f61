"""float64 NumPy references of the peers' own noise algorithms, for ``cltex.study_peers``:
FastNoiseLite's 2D Perlin fBm and FastNoiseSIMD's 3D Perlin fBm, written from their
sources (github.com/Auburn/FastNoiseLite Cpp/FastNoiseLite.h: ``SinglePerlin``,
``GradCoord``, ``Hash``, ``GenFractalFBm``; github.com/Auburn/FastNoiseSIMD
FastNoiseSIMD/FastNoiseSIMD_internal.cpp: ``PerlinSingle``, ``GradCoord`` (the AVX-512
gradient tables), ``Hash``, ``FBM_SINGLE``). The integer hashes are the peers' own
(int32 arithmetic, wrapped here in int64); the positions, fractions, fades and sums are
float64, so a peer's float32 output differs from these only by its float32 arithmetic
and its float32 positions. Both peers normalise fBm by 1 / sum(gain^i); these return the
un-normalised sum (as cltex's ``reference.fractal(normalize=False)``): multiply a peer's
output by ``fbm_amplitude(octaves)`` to compare. A test (tests/test_study.py) checks each
against its peer at small coordinates, where float32 positions are exact to 1e-7.
"""

from __future__ import annotations

import numpy as np

from .reference import fade

__all__ = ["FNL_SEED", "FNS_SEED", "fbm_amplitude", "fnl_perlin", "fnl_perlin_fbm",
           "fns_perlin", "fns_perlin_fbm"]

FNL_SEED = 1337          # FastNoiseLite's default seed
FNS_SEED = 1337          # set explicitly on FastNoiseSIMD (its default is random)

_FNL_PRIMES = (501125321, 1136930381)
_FNL_MUL = 0x27d4eb2d
# FastNoiseLite's Gradients2D: 128 unit vectors, entries 0..119 at 82.5 - 15 k degrees
# (k mod 24), 120..127 at 67.5 - 45 (k - 120) degrees (checked against the table)
_K = np.arange(128)
_FNL_ANGLE = np.radians(np.where(_K < 120, 82.5 - 15.0 * (_K % 24), 67.5 - 45.0 * (_K - 120)))
_FNL_GRAD = np.stack([np.cos(_FNL_ANGLE), np.sin(_FNL_ANGLE)], -1)

_FNS_PRIMES = (1619, 31337, 6971)
# FastNoiseSIMD's AVX-512 gradient tables, element 0 first (_mm512_set_ps lists 15 first)
_FNS_GRAD = np.array([
    [1, -1, 1, -1, 1, -1, 1, -1, 0, 0, 0, 0, 1, 0, -1, 0],
    [1, 1, -1, -1, 0, 0, 0, 0, 1, -1, 1, -1, 1, -1, 1, -1],
    [0, 0, 0, 0, 1, 1, -1, -1, 1, 1, -1, -1, 0, 1, 0, -1]], np.float64).T


def _i32(a):
    """int64 array wrapped to int32 values (two's complement), still int64."""
    return ((np.asarray(a, np.int64) + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)


def _mul32(a, b):
    """int32 product with wrap-around, exact in int64 (16-bit halves)."""
    a = _i32(a) & 0xFFFFFFFF
    b = _i32(b) & 0xFFFFFFFF
    lo = (a * (b & 0xFFFF)) & 0xFFFFFFFF
    hi = ((a * (b >> 16)) & 0xFFFF) << 16
    return _i32(lo + hi)


def fbm_amplitude(octaves: int, gain: float = 0.5) -> float:
    """sum_{i < octaves} gain^i: the peers' fBm divides by this."""
    return float(sum(gain ** i for i in range(int(octaves))))


def fnl_perlin(x, y, seed: int = FNL_SEED):
    """FastNoiseLite 2D Perlin (frequency 1) at float64 x, y."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    fx, fy = np.floor(x), np.floor(y)
    xd0, yd0 = x - fx, y - fy
    xd1, yd1 = xd0 - 1, yd0 - 1
    xs, ys = fade(xd0), fade(yd0)
    x0 = _mul32(fx.astype(np.int64), _FNL_PRIMES[0])
    y0 = _mul32(fy.astype(np.int64), _FNL_PRIMES[1])
    x1, y1 = _i32(x0 + _FNL_PRIMES[0]), _i32(y0 + _FNL_PRIMES[1])

    def grad(xp, yp, xd, yd):
        h = _mul32(seed ^ xp ^ yp, _FNL_MUL)
        h = (h ^ (h >> 15)) & 254
        g = _FNL_GRAD[h >> 1]
        return xd * g[..., 0] + yd * g[..., 1]

    xf0 = grad(x0, y0, xd0, yd0) + xs * (grad(x1, y0, xd1, yd0) - grad(x0, y0, xd0, yd0))
    xf1 = grad(x0, y1, xd0, yd1) + xs * (grad(x1, y1, xd1, yd1) - grad(x0, y1, xd0, yd1))
    return (xf0 + ys * (xf1 - xf0)) * 1.4247691104677813


def fnl_perlin_fbm(points, octaves: int, seed: int = FNL_SEED, lacunarity: float = 2.0,
                   gain: float = 0.5):
    """Un-normalised FastNoiseLite Perlin fBm at (N, 2) float64 points: octave i is
    gain^i fnl_perlin(lacunarity^i p, seed + i)."""
    p = np.asarray(points, np.float64)
    total = np.zeros(len(p))
    for i in range(int(octaves)):
        s = lacunarity ** i
        total += gain ** i * fnl_perlin(p[:, 0] * s, p[:, 1] * s, seed + i)
    return total


def fns_perlin(x, y, z, seed: int = FNS_SEED):
    """FastNoiseSIMD 3D Perlin (frequency 1) at float64 x, y, z."""
    c = [np.asarray(a, np.float64) for a in (x, y, z)]
    f = [np.floor(a) for a in c]
    d0 = [a - b for a, b in zip(c, f)]
    d1 = [a - 1 for a in d0]
    s = [fade(a) for a in d0]
    i0 = [_mul32(b.astype(np.int64), p) for b, p in zip(f, _FNS_PRIMES)]
    i1 = [_i32(a + p) for a, p in zip(i0, _FNS_PRIMES)]

    def grad(ix, iy, iz, dx, dy, dz):
        h = seed ^ ix ^ iy ^ iz
        h = _mul32(_mul32(_mul32(h, h), 60493), h)
        h = h ^ (h >> 13)
        g = _FNS_GRAD[h & 15]
        return dx * g[..., 0] + dy * g[..., 1] + dz * g[..., 2]

    def lerp(a, b, t):
        return a + t * (b - a)

    ix, iy, iz = zip(i0, i1)
    dx, dy, dz = zip(d0, d1)
    corner = {(a, b, e): grad(ix[a], iy[b], iz[e], dx[a], dy[b], dz[e])
              for a in (0, 1) for b in (0, 1) for e in (0, 1)}
    z0 = lerp(lerp(corner[0, 0, 0], corner[1, 0, 0], s[0]),
              lerp(corner[0, 1, 0], corner[1, 1, 0], s[0]), s[1])
    z1 = lerp(lerp(corner[0, 0, 1], corner[1, 0, 1], s[0]),
              lerp(corner[0, 1, 1], corner[1, 1, 1], s[0]), s[1])
    return lerp(z0, z1, s[2])


def fns_perlin_fbm(points, octaves: int, seed: int = FNS_SEED, lacunarity: float = 2.0,
                   gain: float = 0.5):
    """Un-normalised FastNoiseSIMD Perlin fBm at (N, 2) float64 points (z = 0) or (N, 3)."""
    p = np.asarray(points, np.float64)
    z = p[:, 2] if p.shape[1] == 3 else np.zeros(len(p))
    total = np.zeros(len(p))
    for i in range(int(octaves)):
        s = lacunarity ** i
        total += gain ** i * fns_perlin(p[:, 0] * s, p[:, 1] * s, z * s, seed + i)
    return total
