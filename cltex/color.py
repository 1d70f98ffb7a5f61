"""Colour rules, one home each: sRGB both ways, and noise values to [0, 1].

sRGB is IEC 61966-2-1 (the piecewise curve, not a 2.2 power); both directions clip their
input to [0, 1] and work in float64. ``kernels/color.h`` holds the same curves for the
kernels.

Noise to [0, 1]: fBm is signed (about (-1, 1)), so it maps through t = (v + 1) / 2; every
other pattern (turbulence, ridged, marble, wood) is already non-negative and is used as it
is. Either way the result is clipped to [0, 1]. Shading, the renderer, the bake and the CLI
all use ``noise_to_unit``.
"""

from __future__ import annotations

import numpy as np

SIGNED_PATTERNS = ("fbm",)      # patterns whose values are centred on 0


def srgb_to_linear(c) -> np.ndarray:
    """sRGB [0, 1] to linear, float64; input clipped to [0, 1]."""
    c = np.clip(np.asarray(c, np.float64), 0, 1)
    return np.where(c <= 0.04045, c / 12.92, np.power((c + 0.055) / 1.055, 2.4))


def linear_to_srgb(c) -> np.ndarray:
    """Linear [0, 1] to sRGB, float64; input clipped to [0, 1]."""
    c = np.clip(np.asarray(c, np.float64), 0, 1)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def noise_range(pattern: str) -> tuple[float, float]:
    """The value range mapped onto [0, 1] for ``pattern``: (-1, 1) for fBm, else (0, 1)."""
    return (-1.0, 1.0) if pattern in SIGNED_PATTERNS else (0.0, 1.0)


def noise_to_unit(values, pattern: str, value_range=None) -> np.ndarray:
    """Noise ``values`` of ``pattern`` mapped to [0, 1]: (v - lo) / (hi - lo) over
    ``value_range`` (default ``noise_range(pattern)``), clipped. Keeps a float32 input in
    float32 (the renderer's albedo), anything else becomes float64."""
    v = np.asarray(values)
    if v.dtype != np.float32:
        v = v.astype(np.float64)
    lo, hi = noise_range(pattern) if value_range is None else value_range
    if (lo, hi) != (0.0, 1.0):
        v = (v - v.dtype.type(lo)) / v.dtype.type(hi - lo)
    return np.clip(v, v.dtype.type(0), v.dtype.type(1))
