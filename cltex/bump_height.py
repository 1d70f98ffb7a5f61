"""Bump mapping's inputs: the option values, their kernel build options, and height sources.

Options (one place: ``cltex.bump``, the CLI and the bake read them from here):
``SCHEMES`` (derivative schemes, see ``cltex.bump``), ``FILTERS`` (texture filters),
``WRAPS`` (texture wraps), ``GREENS`` (normal-map green conventions) and
``DEFAULT_STRENGTH``; ``check_bump_options`` checks them. ``build_options`` turns them
into the defines of kernels/bump.cl.

Height sources: a 2D array checked by ``check_height`` (or a grayscale image file,
``load_height``), sampled at the G-buffer's uv; or an analytic source with exact
derivatives (``NoiseHeight``, ``UVHeight``, or any object with
``evaluate(gbuffer, runtime=None) -> (d, d_u, d_v)``, (H, W) arrays, derivatives per unit
of u and v) for ``scheme="analytic"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .checks import array, choice, fail, number
from .gbuffer import GBuffer
from .imageio import read_image
from .noise import Noise, noise_at

SCHEMES = ("backward", "forward", "central", "sobel", "scharr", "analytic")
FILTERS = ("bilinear", "bicubic")
WRAPS = ("repeat", "clamp", "mirror")
GREENS = ("opengl", "directx")
DEFAULT_STRENGTH = 0.01      # world units (uv square = 1 unit) per unit of height


def build_options(scheme: str = "central", filter: str = "bilinear", wrap: str = "repeat",
                  real=np.float32, pix: int | None = None) -> tuple:
    """The build options of kernels/bump.cl: CLTEX_SCHEME (``scheme``'s index in SCHEMES;
    "analytic" builds as central), CLTEX_FILTER, CLTEX_WRAP, CLTEX_FP64 for a float64
    ``real``, CLTEX_PIX (pixels per work-item of the normal-map kernel) if ``pix``."""
    opts = [f"-DCLTEX_SCHEME={SCHEMES.index(scheme) if scheme != 'analytic' else 2}",
            f"-DCLTEX_FILTER={FILTERS.index(filter)}", f"-DCLTEX_WRAP={WRAPS.index(wrap)}"]
    if real is np.float64:
        opts.append("-DCLTEX_FP64")
    if pix:
        opts.append(f"-DCLTEX_PIX={pix}")
    return tuple(opts)


def check_bump_options(gbuffer, scheme: str, filter: str, wrap: str, strength) -> float:
    """Check the arguments every bump call on a G-buffer takes (``perturb_normals``,
    ``cltex.shade.render``): a ``GBuffer``, a scheme, filter and wrap of SCHEMES, FILTERS
    and WRAPS; returns ``strength`` as a finite float."""
    if not isinstance(gbuffer, GBuffer):
        raise fail("gbuffer", "a GBuffer", type(gbuffer).__name__)
    choice("scheme", scheme, SCHEMES)
    choice("filter", filter, FILTERS)
    choice("wrap", wrap, WRAPS)
    return number("strength", strength)


def channel_signs(green: str, invert_x: bool, invert_y: bool) -> tuple[float, float]:
    """(sx, sy), each +-1: the signs of a normal map's X and Y channels for the ``green``
    convention ("directx" flips Y) and the ``invert_x`` / ``invert_y`` flips on top."""
    choice("green", green, GREENS)
    sy = -1.0 if green == "directx" else 1.0
    return (-1.0 if invert_x else 1.0), (-sy if invert_y else sy)


SLOPE_MAX = 1e15    # |strength| x height range x texels across, at most: float32 normals
                    # square slopes of that order (1e30) and overflow past about 1.8e19


def check_height_span(height, name: str = "height") -> tuple[np.ndarray, float]:
    """``height`` as a contiguous (H, W) float32 array, and its range max - min (float).
    InputError if it is not 2D and numeric, or holds NaN, infinity or values beyond
    float32 (checked after the cast, from the min and max: one pass each, no temporaries)."""
    tex = height_array(height, name)
    return tex, check_span(tex.min(), tex.max(), name)


def height_array(height, name: str = "height") -> np.ndarray:
    """``height`` as a contiguous (H, W) float32 array, its values not checked yet
    (``check_span`` does that from their min and max): InputError if it is not 2D and
    numeric, or has 2**31 texels or more. Values beyond float32 become infinities."""
    arr = array(name, height, ndim=2, kinds="fiub", min_size=1, finite=False)
    if arr.size >= 2 ** 31:
        raise fail(name, "fewer than 2**31 texels", f"shape {arr.shape}")
    with np.errstate(over="ignore", invalid="ignore"):
        return np.ascontiguousarray(arr, np.float32)


def check_span(lo, hi, name: str = "height") -> float:
    """The range hi - lo of a height whose least and greatest values are ``lo`` and ``hi``
    (NaN where a value is NaN): InputError unless both are finite."""
    lo, hi = float(lo), float(hi)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise fail(name, "finite float32 values", "NaN, infinity or a value beyond 3.4e38")
    return hi - lo


def check_height(height, name: str = "height") -> np.ndarray:
    """``height`` as a contiguous (H, W) float32 array (``check_height_span``)."""
    return check_height_span(height, name)[0]


def check_slope(strength: float, span: float, texels: int) -> None:
    """InputError unless |strength| x ``span`` (the height's range) x ``texels`` (the
    texture's larger side) <= SLOPE_MAX, and |strength| x ``texels`` <= SLOPE_MAX^2:
    past either the float32 normals would overflow."""
    slope = abs(strength) * span * texels
    if abs(strength) * texels > SLOPE_MAX ** 2:       # float32 strength x texels overflows
        raise fail("strength", f"|strength| x texels <= {SLOPE_MAX ** 2:g}",
                   f"{abs(strength):g} x {texels}")
    if slope > SLOPE_MAX:
        raise fail("strength", f"|strength| x height range x texels <= {SLOPE_MAX:g} "
                   "(float32 normals overflow past it)",
                   f"{abs(strength):g} x {span:g} x {texels} = {slope:.3g}")


def load_height(path) -> np.ndarray:
    """A height map from a grayscale image (8/16-bit PNG scaled to [0, 1], float TIFF or
    .npy as stored; colour images are reduced to luma): (H, W) float32."""
    arr = read_image(path, gray=True)
    return check_height(arr, str(path))


class UVHeight:
    """An analytic height d(u, v) given as ``func(u, v) -> (d, d_u, d_v)`` on float64
    arrays (derivatives per unit of u and v)."""

    def __init__(self, func: Callable):
        self.func = func

    def evaluate(self, gbuffer: GBuffer, runtime=None):
        u = gbuffer.uv[..., 0].astype(np.float64)
        v = gbuffer.uv[..., 1].astype(np.float64)
        d, du, dv = (np.broadcast_to(np.asarray(a, np.float64), u.shape) for a in self.func(u, v))
        return d, du, dv


@dataclass(frozen=True)
class NoiseHeight:
    """A procedural height from ``cltex.noise`` with its analytic gradient.

    space : "position" evaluates the noise at the world position (a solid texture: no uv
        seam or pole distortion), d_u = grad . p_u, d_v = grad . p_v;
        "uv" evaluates it at (scale u, scale v), d_u = scale dN/dx, d_v = scale dN/dy.
    """

    noise: Noise = Noise(octaves=4, frequency=24.0)
    space: str = "position"
    scale: float = 1.0

    def __post_init__(self):
        choice("space", self.space, ("position", "uv"))
        number("scale", self.scale)

    def evaluate(self, gbuffer: GBuffer, runtime=None, dtype=np.float64):
        """(height, d/du, d/dv) per pixel, 0 at misses, as ``dtype`` arrays (the device
        pass asks for its own real type: float32 planes made at once, the same values as
        float64 ones cast)."""
        hit = gbuffer.mask > 0.5
        shape = gbuffer.shape
        d, du, dv = (np.zeros(shape, dtype) for _ in range(3))
        if not hit.any():
            return d, du, dv
        if self.space == "position":
            pts = gbuffer.position[hit] * np.float32(self.scale)
            val, grad = noise_at(pts, self.noise, gradient=True, runtime=runtime)
            grad = grad.astype(np.float64) * self.scale
            du[hit] = np.einsum("ij,ij->i", grad, gbuffer.p_u[hit])
            dv[hit] = np.einsum("ij,ij->i", grad, gbuffer.p_v[hit])
        else:
            pts = gbuffer.uv[hit] * np.float32(self.scale)
            val, grad = noise_at(pts, self.noise, gradient=True, runtime=runtime)
            du[hit] = grad[:, 0] * self.scale
            dv[hit] = grad[:, 1] * self.scale
        d[hit] = val
        return d, du, dv
