"""The stability maps of ``cltex.study`` (``MAPS``): where the techniques fail, the error
against one parameter. One CSV (variant, parameters, x, error, error_unit) and one chart
each.

  noise_coordinate  max |error| of 8-octave fBm against the float64 reference at the exact
                    pixel centres, against |coordinate| (naive float32 positions, cltex
                    float32 with its host-side cell/fraction split, cltex float64)
  bump_amplitude    max angle against the amplitude A (first-order formula error ~ A^2,
                    float32 floor at small A)
  bump_latitude     max angle on rings of longitudes against the angular distance from
                    the north pole (0.001 to 90 degrees), for a solid height that, unlike
                    the sin^2 height of the bump study, does not vanish at the poles
  envmap_parallax   mean |RGB| error of a mirror sphere in a box room against its radius
                    over the room's half-size, infinitely distant vs box-projected lookups
                    (the setup of bench/envmap_parallax.py)

``MAP_STUDIES`` maps each name to its function ``(sizes, runtime, bar_factory) ->
(points, chart)``, as ``study_cases.STUDIES`` does.
"""

from __future__ import annotations

import numpy as np

from . import bump as B
from . import envmap as E
from . import envmap_reference as ER
from . import reference as NR
from . import reflect as RF
from . import study_peers as SP
from .gbuffer import GBuffer, sphere_frame, sphere_gbuffer
from .noise import Noise, noise_image
from .runtime import Runtime
from .study_cases import bump_height, displaced_normal, height_array
from .study_results import Chart, Point, Sizes, dtypes, progress_step

__all__ = ["MAP_STUDIES", "orthographic_sphere", "polar_gbuffer", "solid_height",
           "solid_normal"]

_COORD_STEP = 1.0 / 32
_COORD_NOISE = Noise(octaves=8, normalize=False)


def _coordinate_errors(center: float, n: int, rt: Runtime):
    j = np.arange(n)
    xs = center + (j - (n - 1) / 2) * _COORD_STEP
    X, Y = np.meshgrid(xs, xs[::-1])
    exact = NR.fractal(np.stack([X.ravel(), Y.ravel()], 1), octaves=8, normalize=False)
    c32, j32 = np.float32(center), np.arange(n, dtype=np.float32)
    xs32 = c32 + (j32 - np.float32((n - 1) / 2)) * np.float32(_COORD_STEP)
    X32, Y32 = np.meshgrid(xs32, xs32[::-1])
    naive = NR.fractal(np.stack([X32.ravel(), Y32.ravel()], 1).astype(np.float64),
                       octaves=8, normalize=False)
    out = {"naive float32 positions": np.abs(naive - exact).max()}
    out.update(SP.noise_coordinate(xs32, xs32, np.stack([X.ravel(), Y.ravel()], 1)))
    for dt in dtypes(rt):
        v = noise_image(_COORD_NOISE, n, extent=n * _COORD_STEP, center=(center, center),
                        band_limit=False, dtype=dt, runtime=rt).ravel()
        out[f"cltex {np.dtype(dt).name}"] = np.abs(v - exact).max()
    return out


def _noise_coordinate(sizes: Sizes, rt: Runtime, bar_factory):
    n = sizes.coord_pixels
    bar = bar_factory("noise_coordinate", len(sizes.coord_exponents))
    points = []
    for e in sizes.coord_exponents:
        c = 1.2345678 * 10.0 ** e               # not exactly representable
        errs = _coordinate_errors(c, n, rt)
        for name, err in errs.items():
            points.append(Point(name, c, float(err), "max abs (fBm units)",
                                {"pixels": f"{n}x{n}", "octaves": 8,
                                 "cells_per_pixel": _COORD_STEP}))
        progress_step(bar, f"|coordinate| {c:.3g}",
                      ", ".join(f"{p.variant} {p.error:.2g}" for p in points[-len(errs):]))
    bar.close()
    chart = Chart(f"8-octave fBm, {n}x{n} window at 1/32 cell per pixel",
                   "|coordinate| of the window centre (noise cells)",
                   "max |error| vs float64 reference (each function's own)",
                   hlines=((1e-4, "1e-4 target"),),
                   x_name="coordinate")
    return points, chart


def _bump_variants(rt, width):
    out = [("analytic float32", "analytic", np.float32)]
    if rt.fp64:
        out.append(("analytic float64", "analytic", np.float64))
    out += [(f"central {width}x{width // 2} float32", "central", np.float32),
            (f"backward {width}x{width // 2} float32", "backward", np.float32)]
    return out


def _bump_normals(gb, f, scheme, dt, width, rt):
    src = B.UVHeight(f) if scheme == "analytic" else height_array(f, width)
    return B.perturb_normals(gb, src, strength=1.0, scheme=scheme, dtype=dt, runtime=rt)


def _bump_amplitude(sizes: Sizes, rt: Runtime, bar_factory):
    gb = sphere_gbuffer(sizes.amp_pixels, sizes.amp_pixels)
    variants = _bump_variants(rt, sizes.amp_width)
    bar = bar_factory("bump_amplitude", len(sizes.amplitudes))
    points = []
    for A in sizes.amplitudes:
        f = bump_height(A)
        exact = displaced_normal(gb.uv, f)
        mask = (gb.mask > 0.5) & (np.abs(gb.position[..., 2]) < 0.999)
        for name, scheme, dt in variants:
            n = _bump_normals(gb, f, scheme, dt, sizes.amp_width, rt)
            e = B.angle_deg(n[mask], exact[mask]).max()
            points.append(Point(name, A, float(e), "deg (max)", {"pixels": sizes.amp_pixels}))
        progress_step(bar, f"A {A:.3g}", f"analytic float32 {points[-len(variants)].error:.3g} deg")
    bar.close()
    chart = Chart(f"bump error against amplitude, {sizes.amp_pixels}^2 sphere, |z| < 0.999",
                   "amplitude A (world units, unit sphere)",
                   "max angle to the exact normal, degrees",
                   hlines=((1.0, "1 degree"),), x_name="amplitude")
    return points, chart


def solid_height(A: float, k: float = 6.0):
    """d = A g(p(u, v)), g(p) = sin(k x + 1) cos(k y + 1/2): a solid texture, smooth on the
    whole sphere and not 0 at the poles (unlike ``bump_height``), as ``UVHeight`` needs it:
    (d, d_u, d_v) with d_u = A grad g . p_u, d_v = A grad g . p_v. ``f.value(p)`` and
    ``f.grad(p)`` give A g and grad g at points (..., 3)."""
    def value(p):
        return A * np.sin(k * p[..., 0] + 1) * np.cos(k * p[..., 1] + 0.5)

    def grad(p):
        x, y = p[..., 0], p[..., 1]
        return np.stack([k * np.cos(k * x + 1) * np.cos(k * y + 0.5),
                         -k * np.sin(k * x + 1) * np.sin(k * y + 0.5), np.zeros_like(x)], -1)

    def f(u, v):
        p, pu, pv = sphere_frame(u, v)
        gr = grad(p)
        return value(p), A * np.sum(gr * pu, -1), A * np.sum(gr * pv, -1)

    f.value, f.grad = value, grad
    return f


def solid_normal(p, f, A: float) -> np.ndarray:
    """Exact unit normal (..., 3) float64 of the radially displaced sphere r = (1 + d) p,
    free of the uv parametrisation (exact at the poles): N = (1 + d) p - A grad_T g, with
    grad_T g = grad g - (grad g . p) p the tangential gradient."""
    p = np.asarray(p, np.float64)
    p = p / np.linalg.norm(p, axis=-1, keepdims=True)
    gr = f.grad(p)
    gt = gr - np.sum(gr * p, -1, keepdims=True) * p
    n = (1 + f.value(p))[..., None] * p - A * gt
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def polar_gbuffer(distances_deg, longitudes: int) -> GBuffer:
    """A G-buffer of the unit sphere sampled on rings around the north pole: row i at
    angular distance ``distances_deg[i]`` from the pole, ``longitudes`` columns at
    u = (j + 0.37) / longitudes (off the texel centres); seen head-on (view_dir = normal).
    Exact tangents from ``sphere_frame``."""
    delta = np.radians(np.asarray(distances_deg, np.float64))
    u = (np.arange(longitudes) + 0.37) / longitudes
    U, V = np.meshgrid(u, 1 - delta / np.pi)
    p, pu, pv = sphere_frame(U, V)
    one = np.ones(U.shape)
    return GBuffer(position=p, normal=p, p_u=pu, p_v=pv, uv=np.stack([U, V], -1), depth=one,
                   mask=one, view_dir=p)


def _bump_latitude(sizes: Sizes, rt: Runtime, bar_factory):
    A = 0.01
    f = solid_height(A)
    dist = np.geomspace(1e-3, 90.0, sizes.lat_rows)
    gb = polar_gbuffer(dist, sizes.lat_columns)
    # the exact normal at the G-buffer's own (float32) uv, so that rounding of uv is no error
    p, _, _ = sphere_frame(gb.uv[..., 0], gb.uv[..., 1])
    exact = solid_normal(p, f, A)
    w = 2 * sizes.amp_width
    variants = [(name, scheme, dt, w) for name, scheme, dt in _bump_variants(rt, w)]
    variants.insert(-1, (f"central {w // 4}x{w // 8} float32", "central", np.float32, w // 4))
    bar = bar_factory("bump_latitude", len(variants))
    points = []
    for name, scheme, dt, width in variants:
        n = _bump_normals(gb, f, scheme, dt, width, rt)
        e = B.angle_deg(n, exact).max(axis=1)       # the worst longitude of each ring
        for d, err in zip(dist, e):
            points.append(Point(name, float(d), float(err), "deg (max)",
                                {"longitudes": sizes.lat_columns, "A": A}))
        progress_step(bar, name, f"{e[0]:.3g} deg at {dist[0]:g} deg from the pole, "
                                 f"{e[-1]:.3g} at the equator")
    bar.close()
    chart = Chart(f"bump towards the north pole: solid height {A:g} sin(6x + 1) cos(6y + 1/2), "
                   f"{sizes.lat_columns} longitudes per ring",
                   "angular distance from the pole, degrees (90 - latitude)",
                   "max angle on the ring, degrees", x_name="pole_distance_deg")
    return points, chart


def orthographic_sphere(r: float, pixels: int) -> GBuffer:
    """G-buffer of the sphere |p| = r seen along +Z orthographically (bench/envmap_parallax.py)."""
    c = (np.arange(pixels) + 0.5) / pixels * 2 - 1
    x, y = np.meshgrid(c, -c)
    rr = x * x + y * y
    hit = rr < 1
    n = np.stack([x, y, -np.sqrt(np.maximum(1 - rr, 0))], -1) * hit[..., None]
    v = np.zeros_like(n)
    v[..., 2] = -1.0
    v *= hit[..., None]
    z3 = np.zeros_like(n)
    return GBuffer(position=r * n, normal=n, p_u=z3, p_v=z3, uv=np.zeros(hit.shape + (2,)),
                   depth=hit * 1.0, mask=hit * 1.0, view_dir=v)


def _room_truth(g: GBuffer) -> np.ndarray:
    """Ray-traced float64 colours (M, 3) of the hit pixels: the reflected ray from the hit
    point meets the room's wall (the unit box) at q; the colour is the wall's check there."""
    hit = g.mask.reshape(-1) > 0
    n = g.normal.reshape(-1, 3)[hit].astype(np.float64)
    v = g.view_dir.reshape(-1, 3)[hit].astype(np.float64)
    p = g.position.reshape(-1, 3)[hit].astype(np.float64)
    return E.room_radiance(ER.box_project(p, ER.reflect(n, v), (-1, -1, -1), (1, 1, 1), (0, 0, 0)))


def _envmap_parallax(sizes: Sizes, rt: Runtime, bar_factory):
    cube = E.procedural("room", sizes.par_cube)
    bar = bar_factory("envmap_parallax", len(sizes.par_ratios))
    points = []
    for ratio in sizes.par_ratios:
        g = orthographic_sphere(ratio, sizes.par_pixels)
        hit = g.mask > 0
        want = _room_truth(g)
        for name, kw in (("infinitely distant cube map", {}),
                         ("box-projected (parallax-corrected)", {"box": RF.Box()})):
            got = RF.reflect_shade(g, None, cube, runtime=rt, **kw)[hit]
            points.append(Point(name, ratio, float(np.abs(got - want).mean()), "mean abs RGB",
                                {"pixels": sizes.par_pixels, "cube": sizes.par_cube}))
        progress_step(bar, f"r/R {ratio:g}", f"{points[-2].error:.3g} / {points[-1].error:.3g}")
    bar.close()
    chart = Chart(f"mirror sphere at the centre of a 4x4-check box room, cube {sizes.par_cube}^2 "
                   "captured at the centre", "sphere radius / room half-size  r/R",
                   "mean |RGB error| over the sphere", x_name="radius_ratio")
    return points, chart


MAP_STUDIES = {"noise_coordinate": _noise_coordinate, "bump_amplitude": _bump_amplitude,
               "bump_latitude": _bump_latitude, "envmap_parallax": _envmap_parallax}


