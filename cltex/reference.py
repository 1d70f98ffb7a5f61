"""Slow, obvious float64 NumPy references that the kernels are tested and charted against.

Written from the published definitions, not from the kernels: Perlin's Java reference
(hash chain A, AA, AB, B, BA, BB) for noise, and fractal sums evaluated directly as
noise(L^i q) in float64, with no lattice/fraction splitting. The hash lattice
(``lattice="hash"``) replaces the table by h = rev4(((s ^ X Px ^ Y Py ^ Z Pz) M mod 2^32)
>> 28) on cells mod 2^32 (or mod the period), s the 32-bit seed (``cltex.noise.hash_seed``)
and rev4 the four bits in reverse order (bit 31 of the product is h & 1).
"""

from __future__ import annotations

import numpy as np

from .permutation import permutation


def fade(t):
    """f(t) = t^3 (t (6 t - 15) + 10)."""
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def grad(h, x, y, z):
    """Perlin's grad(): dot of one of 12 edge vectors (h & 15) with (x, y, z)."""
    h = h & 15
    u = np.where(h < 8, x, y)
    v = np.where(h < 4, y, np.where((h == 12) | (h == 14), x, z))
    return np.where(h & 1, -u, u) + np.where(h & 2, -v, v)


def _lerp(t, a, b):
    return a + t * (b - a)


HASH_PRIMES = (501125321, 1136930381, 1720413743)   # FastNoise2's, per axis
HASH_MULTIPLIER = 0x27D4EB2D
HASH_CELLS = 1 << 32                                  # the hash lattice repeats this often


def hash_corner(s: int, X, Y, Z):
    """The hash lattice's gradient index (0..15) of cells X, Y, Z (int64 arrays)."""
    m = 0xFFFFFFFF
    v = np.int64(s & m) ^ (X * HASH_PRIMES[0] & m) ^ (Y * HASH_PRIMES[1] & m) \
        ^ (Z * HASH_PRIMES[2] & m)
    t = ((v * HASH_MULTIPLIER) & m) >> 28
    return ((t & 1) << 3) | ((t & 2) << 1) | ((t & 4) >> 1) | ((t & 8) >> 3)


def _hash_perlin3(x, y, z, s: int, period):
    fx, fy, fz = np.floor(x), np.floor(y), np.floor(z)
    x, y, z = x - fx, y - fy, z - fz
    P = np.broadcast_to(np.asarray(HASH_CELLS if period is None else period, np.int64), (3,))
    c0 = [np.mod(f.astype(np.int64), Pi) for f, Pi in zip((fx, fy, fz), P)]
    c1 = [(c + 1) % Pi for c, Pi in zip(c0, P)]
    u, v, w = fade(x), fade(y), fade(z)

    def n(i, j, k):
        h = hash_corner(s, (c0, c1)[i][0], (c0, c1)[j][1], (c0, c1)[k][2])
        return grad(h, x - i, y - j, z - k)
    return _lerp(w, _lerp(v, _lerp(u, n(0, 0, 0), n(1, 0, 0)), _lerp(u, n(0, 1, 0), n(1, 1, 0))),
                    _lerp(v, _lerp(u, n(0, 0, 1), n(1, 0, 1)), _lerp(u, n(0, 1, 1), n(1, 1, 1))))


def perlin3(x, y, z, seed: int = 0, period=None, lattice: str = "perlin"):
    """Improved Noise at float64 points, Perlin's reference structure.

    period : int, (3,) ints or None
        Wrap lattice cells modulo ``period`` (per axis) before hashing.
    lattice : "perlin" (the table) or "hash" (``hash_corner``, seed folded to 32 bits)
    """
    if lattice == "hash":
        s = (int(seed) ^ (int(seed) >> 32)) & 0xFFFFFFFF
        return _hash_perlin3(*(np.asarray(a, np.float64) for a in (x, y, z)), s, period)
    p = permutation(seed).astype(np.int64)
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    z = np.asarray(z, np.float64)
    fx, fy, fz = np.floor(x), np.floor(y), np.floor(z)
    x, y, z = x - fx, y - fy, z - fz
    if period is None:
        X0 = fx.astype(np.int64) & 255
        Y0 = fy.astype(np.int64) & 255
        Z0 = fz.astype(np.int64) & 255
        X1, Y1, Z1 = X0 + 1, Y0 + 1, Z0 + 1  # Perlin's own +1: p has 512 entries
    else:
        P = np.broadcast_to(np.asarray(period, np.int64), (3,))
        X0, Y0, Z0 = (np.mod(f, Pi).astype(np.int64) for f, Pi in zip((fx, fy, fz), P))
        X1, Y1, Z1 = ((c + 1) % Pi & 255 for c, Pi in zip((X0, Y0, Z0), P))
        X0, Y0, Z0 = X0 & 255, Y0 & 255, Z0 & 255
    u, v, w = fade(x), fade(y), fade(z)
    if period is None:
        A = p[X0] + Y0
        AA, AB = p[A] + Z0, p[A + 1] + Z0
        B = p[X1] + Y0
        BA, BB = p[B] + Z0, p[B + 1] + Z0
        h000, h100, h010, h110 = p[AA], p[BA], p[AB], p[BB]
        h001, h101, h011, h111 = p[AA + 1], p[BA + 1], p[AB + 1], p[BB + 1]
    else:
        def h(X, Y, Z):
            return p[p[p[X] + Y] + Z]
        h000, h100, h010, h110 = h(X0, Y0, Z0), h(X1, Y0, Z0), h(X0, Y1, Z0), h(X1, Y1, Z0)
        h001, h101, h011, h111 = h(X0, Y0, Z1), h(X1, Y0, Z1), h(X0, Y1, Z1), h(X1, Y1, Z1)
    return _lerp(w,
                 _lerp(v, _lerp(u, grad(h000, x, y, z), grad(h100, x - 1, y, z)),
                          _lerp(u, grad(h010, x, y - 1, z), grad(h110, x - 1, y - 1, z))),
                 _lerp(v, _lerp(u, grad(h001, x, y, z - 1), grad(h101, x - 1, y, z - 1)),
                          _lerp(u, grad(h011, x, y - 1, z - 1), grad(h111, x - 1, y - 1, z - 1))))


def noise(points, seed: int = 0, period=None, lattice: str = "perlin"):
    """Improved Noise at (N, 2) or (N, 3) float64 points; 2D is 3D at z = 0."""
    q = np.asarray(points, np.float64)
    z = q[:, 2] if q.shape[1] == 3 else np.zeros(len(q))
    return perlin3(q[:, 0], q[:, 1], z, seed, period, lattice)


def fractal(points, *, fractal="fbm", octaves=8.0, lacunarity=2.0, gain=0.5, frequency=1.0,
            offset=(0.0, 0.0, 0.0), seed=0, period=None, normalize=False, ridge_offset=1.0,
            lattice="perlin"):
    """Fractal sum at (N, D) points, all in float64, straight from the definition.

    q = frequency x + offset; octave i adds weight_i gain^i f(noise(lacunarity^i q)) with
    f = identity (fbm), |n| (turbulence) or (ridge_offset - |n|)^2 (ridged); weight_i = 1
    except the last octave of a fractional count (weight = the fraction). Periodic noise
    wraps octave i's lattice modulo period lacunarity^i.
    """
    x = np.asarray(points, np.float64)
    d = x.shape[1]
    q = frequency * x + np.asarray(offset, np.float64)[:d]
    total = np.zeros(len(q))
    amp_sum = 0.0
    count = int(np.ceil(octaves))
    for i in range(count):
        weight = gain ** i * (1.0 if i < np.floor(octaves) else octaves - np.floor(octaves))
        scale = lacunarity ** i
        per = None if period is None else np.round(np.asarray(period, np.float64) * scale).astype(np.int64)
        n = noise(q * scale, seed, per, lattice)
        if fractal == "fbm":
            f = n
        elif fractal == "turbulence":
            f = np.abs(n)
        elif fractal == "ridged":
            f = (ridge_offset - np.abs(n)) ** 2
        else:
            raise ValueError(f"unknown fractal {fractal!r}")
        total += weight * f
        amp_sum += weight * (ridge_offset ** 2 if fractal == "ridged" else 1.0)
    return total / amp_sum if normalize and amp_sum > 0 else total


def pattern(points, *, pattern="fbm", pattern_frequency=4.0, distortion=4.0, **kw):
    """marble = (1 + sin(2 pi s q.x + a T)) / 2 and wood = fract(s |q.xy| + a T), T turbulence."""
    if pattern in ("fbm", "turbulence", "ridged"):
        return fractal(points, fractal=pattern, **kw)
    x = np.asarray(points, np.float64)
    q = kw.get("frequency", 1.0) * x + np.asarray(kw.get("offset", (0.0, 0.0, 0.0)), np.float64)[:x.shape[1]]
    t = fractal(points, fractal="turbulence", **kw)
    if pattern == "marble":
        return 0.5 + 0.5 * np.sin(2 * np.pi * np.mod(pattern_frequency * q[:, 0], 1.0) + distortion * t)
    if pattern == "wood":
        v = pattern_frequency * np.hypot(q[:, 0], q[:, 1]) + distortion * t
        return v - np.floor(v)
    raise ValueError(f"unknown pattern {pattern!r}")
