"""Speed against accuracy: every variant of each technique timed and measured against an
independent float64 reference, and stability maps of where the techniques fail.

    from cltex.study import run_study
    run_study("study", quick=True)        # a CSV and a PNG per technique, under a minute

Pareto studies (``TECHNIQUES``): one CSV (variant, parameters, time_s, error, error_unit,
pareto: 1 on the front) and one chart (error against time, log-log, the Pareto front
marked and labelled) each.

  noise    fBm (lacunarity 2, gain 0.5, not normalised) at the N x N pixel centres of a
           window of 1/32 noise cell per pixel, through ``noise_at``; octaves 1..12 and
           fractional counts, float32 and float64 kernels, point-sampled (float64 points,
           and float32 points for the float32 kernel) and band-limited (``footprint`` =
           the pixel size, and the pixel size / sqrt 2: half an octave more). Error: RMS against the pixel means of the 16-octave
           float64 reference (``reference.fractal``) over s x s stratified subsamples per
           pixel: what the pixel should show, not the 16-octave value at its centre.
  bump     ``perturb_normals`` on a sphere G-buffer, height d = A cos(6 pi u) sin^2(pi v),
           each scheme by height-array resolution (bilinear) by float32/float64, and the
           analytic derivative. Error: RMS angle (degrees) to the exact normal of the
           displaced sphere (1 + d) p, computed in float64 (poles excluded: |z| < 0.999).
  envmap   a mirror sphere reflecting a checkered room cube map (5 x 5 checks per wall,
           not aligned with any power-of-two texel grid): nearest, bilinear, seamless,
           trilinear (lod_bias 0 and -1) and, in full runs, glossy-prefiltered levels, by
           cube size. Error: RMS linear RGB against the pixel means of the analytic room
           along the reflected rays of s x s subpixel rays (float64 ray-sphere hits),
           over the pixels whose subsamples all hit.
  gbuffer  ``rasterize(supersample=k)`` of a uv sphere, shaded (uv checker x Lambert) and
           box-averaged (``downsample``), against the same at k_ref (16 or more). Error:
           RMS of the shaded value; time: ``rasterize`` alone.

Stability maps (``MAPS``): one CSV (variant, parameters, x, error, error_unit) and one
chart each.

  noise_coordinate  max |error| of 8-octave fBm against the float64 reference at the exact
                    pixel centres, against |coordinate| (naive float32 positions, cltex
                    float32 with its host-side cell/fraction split, cltex float64)
  bump_amplitude    max angle against the amplitude A (first-order formula error ~ A^2,
                    float32 floor at small A)
  bump_latitude     max angle on rings of longitudes against the angular distance from
                    the north pole (0.001 to 90 degrees), for a solid height that, unlike
                    the sin^2 height above, does not vanish at the poles
  envmap_parallax   mean |RGB| error of a mirror sphere in a box room against its radius
                    over the room's half-size, infinitely distant vs box-projected lookups
                    (the setup of bench/envmap_parallax.py)

Times are the median of ``repeats`` calls after one warm-up call (kernel builds, uploads,
caches), all in one run, the variants timed in turn round by round (so that other jobs on a
shared machine slow them alike); the error is that of the warm-up call's output (every
call is deterministic). Charts need matplotlib (``pip install 'cltex[bench]'``).
"""

from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import bump as B
from . import envmap as E
from . import envmap_reference as ER
from . import mesh as M
from . import raster as RA
from . import reference as NR
from . import reflect as RF
from .errors import CltexError, InputError
from .gbuffer import unit_sphere_hits, Camera, GBuffer, camera_rays, sphere_frame, sphere_gbuffer
from .noise import Noise, noise_at, noise_image
from .runtime import Runtime, resolve

TECHNIQUES = ("noise", "bump", "envmap", "gbuffer")
MAPS = ("noise_coordinate", "bump_amplitude", "bump_latitude", "envmap_parallax")
ALL = TECHNIQUES + MAPS


# Sizes of the work: one place for the quick and the full run -----------------------------
@dataclass(frozen=True)
class Sizes:
    """How much work each study does (``QUICK``: the whole study under a minute on 2 cores)."""

    repeats: int
    noise_pixels: int           # N of the N x N noise window
    noise_sub: int              # s x s reference subsamples per pixel
    noise_octaves: tuple
    bump_pixels: int            # square sphere G-buffer
    bump_widths: tuple          # height arrays W x W/2
    env_pixels: int
    env_sub: int
    env_sizes: tuple            # cube face sizes
    env_prefiltered_max: int    # glossy_pyramid variants up to this face size (0: none)
    mesh_pixels: int
    mesh_ks: tuple
    mesh_kref: int
    coord_pixels: int
    coord_exponents: tuple      # |coordinate| = 1.2345678 x 10^e
    amp_pixels: int
    amplitudes: tuple
    amp_width: int
    lat_rows: int               # rings between 0.001 and 90 degrees from the pole
    lat_columns: int            # longitudes per ring
    par_pixels: int
    par_cube: int
    par_ratios: tuple


QUICK = Sizes(
    repeats=3, noise_pixels=64, noise_sub=4, noise_octaves=(1, 2, 3, 4, 5, 6, 8, 12, 2.5, 4.5),
    bump_pixels=96, bump_widths=(64, 256, 1024), env_pixels=96, env_sub=4,
    env_sizes=(16, 64, 256), env_prefiltered_max=16, mesh_pixels=64, mesh_ks=(1, 2, 4),
    mesh_kref=12, coord_pixels=32, coord_exponents=(0, 2, 4, 5, 6, 7), amp_pixels=48,
    amplitudes=(1e-5, 1e-4, 1e-3, 0.01, 0.1), amp_width=512, lat_rows=16, lat_columns=32,
    par_pixels=64, par_cube=64, par_ratios=(0.02, 0.1, 0.3, 0.8))

FULL = Sizes(
    repeats=7, noise_pixels=256, noise_sub=8,
    noise_octaves=tuple(range(1, 13)) + (2.5, 4.5, 5.5, 7.5),
    bump_pixels=384, bump_widths=(64, 128, 256, 512, 1024, 2048), env_pixels=256, env_sub=8,
    env_sizes=(16, 32, 64, 128, 256, 512), env_prefiltered_max=128, mesh_pixels=128,
    mesh_ks=(1, 2, 3, 4, 6), mesh_kref=24, coord_pixels=128,
    coord_exponents=tuple(np.arange(0, 7.01, 0.5).tolist()), amp_pixels=128,
    amplitudes=tuple(np.geomspace(1e-5, 0.3, 14).tolist()), amp_width=1024, lat_rows=41,
    lat_columns=128, par_pixels=200, par_cube=256,
    par_ratios=(0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8))


# Results -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Measurement:
    """One variant of a Pareto study. ``series`` is (group, kind): the chart draws one
    curve per series, colour by group, marker by kind."""

    variant: str
    series: tuple
    params: dict
    time_s: float
    error: float
    error_unit: str


@dataclass(frozen=True)
class Point:
    """One point of a stability map: ``variant`` at abscissa ``x``."""

    variant: str
    x: float
    error: float
    error_unit: str
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class _Chart:
    title: str
    xlabel: str = ""
    ylabel: str = ""
    xlog: bool = True
    ylog: bool = True
    hlines: tuple = ()          # (y, label)
    x_name: str = "x"           # the stability CSV's abscissa column


def pareto_front(times, errors, rtol: float = 0.0) -> np.ndarray:
    """Indices of the Pareto-optimal points, fastest first: those that no other point
    beats in both time and error (<= in both and < in one). Of exact duplicates only the
    first is listed; non-finite points are never on the front.

    times, errors : (n,) floats
    rtol : each step along the front must cut the error by more than this fraction: a
        point joins only if its error is below (1 - rtol) times that of the last point
        on the front (0: the plain front; the charts use FRONT_RTOL, so that a 0.1% gain
        at twice the time is not drawn as a choice). The front's points are still never
        beaten in both time and error.
    Returns (k,) int64 indices into ``times``.
    """
    t = np.asarray(times, np.float64).reshape(-1)
    e = np.asarray(errors, np.float64).reshape(-1)
    if t.shape != e.shape:
        raise InputError(f"times, errors: expected the same length, got {t.size} and {e.size}")
    if not 0 <= rtol < 1:
        raise InputError(f"rtol: expected a fraction in [0, 1), got {rtol!r}")
    ok = np.flatnonzero(np.isfinite(t) & np.isfinite(e))
    order = ok[np.lexsort((ok, e[ok], t[ok]))]     # by time, then error, then input order
    front, best = [], math.inf
    for i in order:
        # every faster point has an error >= best: i is beaten by none of them iff e < best
        if e[i] < best and (not front or e[i] < (1 - rtol) * best):
            front.append(i)
            best = e[i]
    return np.asarray(front, np.int64)


FRONT_RTOL = 0.01


# Progress ------------------------------------------------------------------------------------
class _Progress:
    """A tqdm bar per study if tqdm is importable, else one line per variant on stderr.
    ``total`` variants; ``rounds`` timing rounds more on the bar (``tick``)."""

    def __init__(self, name: str, total: int, enabled: bool, rounds: int = 0):
        self.name, self.total, self.enabled, self.i = name, total, enabled, 0
        self.bar = None
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(total=total + rounds, desc=name, unit="step", file=sys.stderr)

    def note(self, text: str):
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.set_postfix_str(text)
        else:
            print(f"study {self.name}: {text}", file=sys.stderr, flush=True)

    def tick(self):
        """One timing round done (a tqdm update; no line of its own)."""
        if self.bar is not None:
            self.bar.update(1)

    def step(self, label: str, result: str):
        self.i += 1
        if self.bar is not None:
            self.bar.set_postfix_str(label, refresh=False)
            self.bar.update(1)
        elif self.enabled:
            print(f"study {self.name} [{self.i}/{self.total}] {label}: {result}",
                  file=sys.stderr, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


@dataclass
class _Task:
    label: str
    series: tuple
    params: dict
    run: Callable               # () -> output
    error: Callable             # output -> float
    block: object = None        # tasks of one block share device caches: timed together


def _run_tasks(tasks, unit, sizes, bar) -> list[Measurement]:
    """Per block of tasks: one warm-up call each (builds, uploads, caches; its output gives
    the error), then ``repeats`` rounds that time every task of the block once, so that the
    other jobs on a shared machine slow all of them alike; the median of its rounds is a
    task's time. Blocks keep what one task caches (a cube's mip pyramid) from being evicted
    by the others before it is timed."""
    errors, times = {}, {id(t): [] for t in tasks}
    blocks = list(dict.fromkeys(t.block for t in tasks))
    for block in blocks:
        group = [t for t in tasks if t.block == block]
        for task in group:
            errors[id(task)] = float(task.error(task.run()))
            bar.step(task.label, f"error {errors[id(task)]:.3g} {unit}")
        for r in range(sizes.repeats):
            for task in group:
                t0 = time.perf_counter()
                task.run()
                times[id(task)].append(time.perf_counter() - t0)
            bar.tick()
    return [Measurement(t.label, t.series, t.params, float(np.median(times[id(t)])),
                        errors[id(t)], unit) for t in tasks]


def _rms(a) -> float:
    a = np.asarray(a, np.float64)
    return float(np.sqrt(np.mean(a * a)))


def _dtypes(rt: Runtime):
    return (np.float32, np.float64) if rt.fp64 else (np.float32,)


def _short(dtype) -> str:
    return "f64" if np.dtype(dtype) == np.float64 else "f32"


# Noise -------------------------------------------------------------------------------------
NOISE_PIXEL = 1.0 / 32          # noise cells per pixel: octave limit 1 + log2(16) = 5
NOISE_REF_OCTAVES = 16
_NOISE_ORIGIN = (0.37, 0.61)    # lower-left corner of the window (off the lattice)


def noise_window(n: int, pixel: float = NOISE_PIXEL, sub: int = 1) -> np.ndarray:
    """(n n sub^2, 2) float64 points of an n x n pixel window (row 0 on top, y up): the
    pixel centres for sub = 1, else sub x sub stratified subsamples per pixel, grouped by
    pixel (pixel-major, subsamples last)."""
    j = np.arange(n)
    cx = _NOISE_ORIGIN[0] + (j + 0.5) * pixel
    cy = _NOISE_ORIGIN[1] + (n - 0.5 - j) * pixel
    off = ((np.arange(sub) + 0.5) / sub - 0.5) * pixel
    X = cx[None, :, None, None] + off[None, None, None, :]
    Y = cy[:, None, None, None] + off[None, None, :, None]
    X, Y = np.broadcast_arrays(X, Y)
    return np.stack([X, Y], -1).reshape(-1, 2)


def noise_pixel_means(n: int, sub: int, pixel: float = NOISE_PIXEL,
                      octaves: int = NOISE_REF_OCTAVES) -> np.ndarray:
    """(n n,) float64 pixel means of the un-normalised fBm reference over sub x sub
    subsamples, computed in blocks of rows to bound memory."""
    pts = noise_window(n, pixel, sub).reshape(n, n * sub * sub, 2)
    out = np.empty((n, n))
    rows = max(1, (1 << 18) // (n * sub * sub))
    for r in range(0, n, rows):
        block = pts[r:r + rows].reshape(-1, 2)
        v = NR.fractal(block, octaves=octaves, normalize=False)
        out[r:r + rows] = v.reshape(-1, n, sub * sub).mean(-1)
    return out.reshape(-1)


# (series kind, label tag, footprint in pixels or None, points' dtype): point sampling of
# float64 points (split into cell + fraction on the host) and of float32 points (formed
# on the device); the footprint band limit (octaves under 2 pixels faded out); the same
# with the footprint shrunk by sqrt 2, i.e. the limit half an octave higher
_NOISE_KINDS = (("point-sampled", "", None, np.float64),
                ("point-sampled, float32 points", " p32", None, np.float32),
                ("band-limited (footprint)", " band", 1.0, np.float64),
                ("band-limited (footprint / sqrt 2)", " band/sqrt2", 2 ** -0.5, np.float64))


def _noise(sizes: Sizes, rt: Runtime, bar_factory):
    n, s = sizes.noise_pixels, sizes.noise_sub
    points = {np.float64: noise_window(n)}
    points[np.float32] = points[np.float64].astype(np.float32)
    foot = np.full(n * n, NOISE_PIXEL)
    tasks = []
    for octaves in sorted(sizes.noise_octaves):
        for dt in _dtypes(rt):
            for kind, tag, scale, pdt in _NOISE_KINDS:
                if dt is np.float64 and pdt is np.float32:
                    continue        # float32 points: a float32-kernel path
                noise = Noise(octaves=float(octaves), normalize=False)
                kw = {"footprint": foot * scale} if scale else {}
                run = (lambda noise=noise, dt=dt, kw=kw, pts=points[pdt]:
                       noise_at(pts, noise, dtype=dt, runtime=rt, **kw))
                tasks.append(_Task(
                    f"{octaves:g} oct {_short(dt)}{tag}", (np.dtype(dt).name, kind),
                    {"octaves": octaves, "dtype": np.dtype(dt).name,
                     "points": np.dtype(pdt).name,
                     "footprint": f"{scale:.4g} pixel" if scale else "none",
                     "pixels": f"{n}x{n}", "cells_per_pixel": NOISE_PIXEL}, run, None))
    bar = bar_factory("noise", len(tasks), sizes.repeats)
    bar.note(f"reference: {NOISE_REF_OCTAVES}-octave float64 fBm, {s}x{s} subsamples "
             f"per pixel of {n}x{n}")
    ref = noise_pixel_means(n, s)
    for t in tasks:
        t.error = lambda out: _rms(out - ref)
        t.params["ref"] = f"{NOISE_REF_OCTAVES} oct f64 pixel mean {s}x{s}"
    rows = _run_tasks(tasks, "RMS (fBm units)", sizes, bar)
    bar.close()
    chart = _Chart(f"fBm at 1/32 cell per pixel ({n}x{n}): error at the pixel scale",
                   "time per noise_at call, s",
                   f"RMS vs {NOISE_REF_OCTAVES}-octave float64 pixel means")
    return rows, chart


# Bump ----------------------------------------------------------------------------------------
BUMP_AMPLITUDE = 0.002


bump_height = B.sphere_test_height
displaced_normal = B.displaced_sphere_normal


def height_array(f, width: int) -> np.ndarray:
    """The height at the texel centres of a (width/2, width) array, read-only float32 (so
    ``perturb_normals`` uploads it once)."""
    h = width // 2
    u = (np.arange(width) + 0.5) / width
    v = 1 - (np.arange(h) + 0.5) / h
    tex = np.ascontiguousarray(f(np.broadcast_to(u[None], (h, width)),
                                 np.broadcast_to(v[:, None], (h, width)))[0], np.float32)
    tex.setflags(write=False)
    return tex


def _bump_error(exact, mask):
    return lambda n: _rms(B.angle_deg(np.asarray(n)[mask], exact[mask]))


def _bump(sizes: Sizes, rt: Runtime, bar_factory):
    A = BUMP_AMPLITUDE
    f = bump_height(A)
    gb = sphere_gbuffer(sizes.bump_pixels, sizes.bump_pixels)
    exact = displaced_normal(gb.uv, f)
    mask = (gb.mask > 0.5) & (np.abs(gb.position[..., 2]) < 0.999) & np.all(np.isfinite(exact), -1)
    err = _bump_error(exact, mask)
    tasks = []
    textures = {w: height_array(f, w) for w in sizes.bump_widths}
    for scheme in B.SCHEMES[:-1]:
        for w, tex in textures.items():
            for dt in _dtypes(rt):
                run = (lambda tex=tex, scheme=scheme, dt=dt: B.perturb_normals(
                    gb, tex, strength=1.0, scheme=scheme, dtype=dt, runtime=rt))
                tasks.append(_Task(f"{scheme} {w}x{w // 2} {_short(dt)}",
                                   (scheme, np.dtype(dt).name),
                                   {"scheme": scheme, "height": f"{w}x{w // 2}",
                                    "filter": "bilinear", "dtype": np.dtype(dt).name, "A": A},
                                   run, err))
    src = B.UVHeight(f)
    for dt in _dtypes(rt):
        run = lambda dt=dt: B.perturb_normals(gb, src, strength=1.0, scheme="analytic",
                                              dtype=dt, runtime=rt)
        tasks.append(_Task(f"analytic {_short(dt)}", ("analytic", np.dtype(dt).name),
                           {"scheme": "analytic", "height": "UVHeight (host, float64)",
                            "dtype": np.dtype(dt).name, "A": A}, run, err))
    bar = bar_factory("bump", len(tasks), sizes.repeats)
    rows = _run_tasks(tasks, "deg (RMS)", sizes, bar)
    bar.close()
    n = sizes.bump_pixels
    chart = _Chart(f"bump: d = {A:g} cos(6 pi u) sin^2(pi v) on a {n}x{n} sphere G-buffer",
                   "time per perturb_normals call, s",
                   "RMS angle to the exact displaced normal, degrees")
    return rows, chart


# Environment ---------------------------------------------------------------------------------
ENV_SQUARES = 5


def mirror_sphere_reference(pixels: int, sub: int, camera: Camera = Camera(),
                            squares: int = ENV_SQUARES):
    """((P, P, 3) float64 pixel means, (P, P) bool) of the checkered room
    (``envmap.room_radiance``, infinitely distant) seen in the unit mirror sphere at the
    origin: sub x sub subpixel rays per pixel (the centres of a P sub grid), float64 ray-
    sphere hits, r = d - 2 (d.n) n. The mask keeps the pixels whose subsamples all hit."""
    d, eye = camera_rays(camera, pixels * sub, pixels * sub)
    hit, n = unit_sphere_hits(d, eye)
    r = d - 2 * np.sum(d * n, -1, keepdims=True) * n
    col = E.room_radiance(np.where(hit[..., None], r, 1.0).reshape(-1, 3), squares)
    col = col.reshape(pixels, sub, pixels, sub, 3).mean(axis=(1, 3))
    full = hit.reshape(pixels, sub, pixels, sub).all(axis=(1, 3))
    return col, full


def _envmap(sizes: Sizes, rt: Runtime, bar_factory):
    P, s = sizes.env_pixels, sizes.env_sub
    gb = sphere_gbuffer(P, P)
    tasks = []
    for N in sizes.env_sizes:
        cube = E.procedural("room", N, squares=ENV_SQUARES)
        variants = [("nearest", {"filter": "nearest"}), ("bilinear", {"filter": "bilinear"}),
                    ("seamless", {"filter": "seamless"}),
                    ("seamless half", {"filter": "seamless", "storage": "half"}),
                    ("trilinear", {"filter": "seamless", "mip": True}),
                    ("trilinear bias -1", {"filter": "seamless", "mip": True, "lod_bias": -1.0})]
        for name, kw in variants:
            run = lambda cube=cube, kw=kw: RF.reflect_shade(gb, None, cube, runtime=rt, **kw)
            tasks.append(_Task(f"{name} {N}", (name, ""), {"method": name, "cube": N, **kw},
                               run, None, block=N))
        if N <= sizes.env_prefiltered_max:
            tasks.append(_Task(f"prefiltered {N}", ("glossy prefiltered", ""),
                               {"method": "trilinear, glossy_pyramid levels", "cube": N},
                               None, None, block=N))
            tasks[-1].run = _prefiltered_run(gb, cube, rt, tasks[-1].params)
    bar = bar_factory("envmap", len(tasks), sizes.repeats * len(sizes.env_sizes))
    bar.note(f"reference: {s}x{s} float64 subpixel rays per pixel of {P}x{P}")
    ref, full = mirror_sphere_reference(P, s)
    for t in tasks:
        t.error = lambda out: _rms(np.asarray(out, np.float64)[full] - ref[full])
    rows = _run_tasks(tasks, "RMS linear RGB", sizes, bar)
    bar.close()
    chart = _Chart(f"mirror sphere in a {ENV_SQUARES}x{ENV_SQUARES}-check room, {P}x{P} "
                   "(label: method, cube face size)",
                   "time per reflect_shade call, s",
                   f"RMS vs {s}x{s}-supersampled float64 pixel means")
    return rows, chart


def _prefiltered_run(gb, cube, rt, params):
    """A run() that builds the glossy pyramid on first use (its one-off cost goes in the
    parameters as build_s, not in the lookup time)."""
    state = {}

    def run():
        if "levels" not in state:
            t0 = time.perf_counter()
            state["levels"] = E.glossy_pyramid(cube)
            params["build_s"] = round(time.perf_counter() - t0, 4)
        return RF.reflect_shade(gb, None, cube, levels=state["levels"], runtime=rt)
    return run


# Mesh G-buffer -----------------------------------------------------------------------------
_LIGHT = np.array([0.4, -0.7, 0.6]) / np.linalg.norm([0.4, -0.7, 0.6])


def checker_shade(gb: GBuffer) -> np.ndarray:
    """(H, W) float64: mask (0.2 + 0.8 checker(24 u, 12 v)) max(n.l, 0), one fixed light."""
    uv = gb.uv.astype(np.float64)
    chk = (np.floor(uv[..., 0] * 24) + np.floor(uv[..., 1] * 12)) % 2
    lam = np.clip(gb.normal.astype(np.float64) @ _LIGHT, 0, 1)
    return gb.mask * (0.2 + 0.8 * chk) * lam


def box_average(image, k: int) -> np.ndarray:
    """(k H, k W) -> (H, W) mean of each k x k block (``raster.downsample`` for any k)."""
    a = np.asarray(image, np.float64)
    h, w = a.shape[0] // k, a.shape[1] // k
    return a.reshape(h, k, w, k).mean(axis=(1, 3))


def _gbuffer(sizes: Sizes, rt: Runtime, bar_factory):
    mesh = M.uv_sphere(segments=48, rings=24)
    W, kref = sizes.mesh_pixels, sizes.mesh_kref
    tasks = []
    for k in sizes.mesh_ks:
        run = lambda k=k: RA.rasterize(mesh, Camera(), W, W, supersample=k)
        tasks.append(_Task(f"k={k}", ("rasterize", ""), {"supersample": k, "pixels": f"{W}x{W}",
                                                           "mesh": "uv_sphere(48, 24)"}, run, None))
    bar = bar_factory("gbuffer", len(tasks), sizes.repeats)
    bar.note(f"reference: rasterize supersample={kref}")
    # the k_ref x k_ref grid of every pixel is the pixel-centre grid of W k_ref pixels (so k_ref
    # may pass rasterize's supersample limit of 16); box-averaged here
    gb_ref, _ = RA.rasterize(mesh, Camera(), W * kref, W * kref)
    ref = box_average(checker_shade(gb_ref), kref)
    for t in tasks:
        k = t.params["supersample"]
        t.error = lambda out, k=k: _rms(RA.downsample(checker_shade(out[0]), k) - ref)
        t.params["ref"] = f"supersample={kref}"
    rows = _run_tasks(tasks, "RMS shade", sizes, bar)
    bar.close()
    chart = _Chart(f"rasterised uv sphere, {W}x{W}, shaded and box-averaged "
                   f"(label: supersampling k)", "time per rasterize call, s",
                   f"RMS shade vs supersample={kref}")
    return rows, chart


# Stability maps ------------------------------------------------------------------------------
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
    for dt in _dtypes(rt):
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
        bar.step(f"|coordinate| {c:.3g}", ", ".join(f"{p.variant} {p.error:.2g}"
                                                   for p in points[-len(errs):]))
    bar.close()
    chart = _Chart(f"8-octave fBm, {n}x{n} window at 1/32 cell per pixel",
                   "|coordinate| of the window centre (noise cells)",
                   "max |error| vs float64 reference", hlines=((1e-4, "1e-4 target"),),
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
        bar.step(f"A {A:.3g}", f"analytic float32 {points[-len(variants)].error:.3g} deg")
    bar.close()
    chart = _Chart(f"bump error against amplitude, {sizes.amp_pixels}^2 sphere, |z| < 0.999",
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
        bar.step(name, f"{e[0]:.3g} deg at {dist[0]:g} deg from the pole, "
                       f"{e[-1]:.3g} at the equator")
    bar.close()
    chart = _Chart(f"bump towards the north pole: solid height {A:g} sin(6x + 1) cos(6y + 1/2), "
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
        bar.step(f"r/R {ratio:g}", f"{points[-2].error:.3g} / {points[-1].error:.3g}")
    bar.close()
    chart = _Chart(f"mirror sphere at the centre of a 4x4-check box room, cube {sizes.par_cube}^2 "
                   "captured at the centre", "sphere radius / room half-size  r/R",
                   "mean |RGB error| over the sphere", x_name="radius_ratio")
    return points, chart


_STUDIES = {"noise": _noise, "bump": _bump, "envmap": _envmap, "gbuffer": _gbuffer,
            "noise_coordinate": _noise_coordinate, "bump_amplitude": _bump_amplitude,
            "bump_latitude": _bump_latitude, "envmap_parallax": _envmap_parallax}


# Output ----------------------------------------------------------------------------------------
def _params_text(params: dict) -> str:
    return "; ".join(f"{k}={v}" for k, v in params.items())


def _write_csv(path: Path, rows, chart: _Chart):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        if rows and isinstance(rows[0], Measurement):
            front = set(pareto_front([r.time_s for r in rows], [r.error for r in rows],
                                     FRONT_RTOL).tolist())
            w.writerow(["variant", "parameters", "time_s", "error", "error_unit", "pareto"])
            for i, r in enumerate(rows):
                w.writerow([r.variant, _params_text(r.params), f"{r.time_s:.6g}", f"{r.error:.6g}",
                            r.error_unit, int(i in front)])
        else:
            w.writerow(["variant", "parameters", chart.x_name, "error", "error_unit"])
            for p in rows:
                w.writerow([p.variant, _params_text(p.params), f"{p.x:.6g}", f"{p.error:.6g}",
                            p.error_unit])


def _figure(width: float, height: float):
    """A matplotlib Figure and its axes, without pyplot (so no backend or global state
    changes in the caller's session)."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise CltexError("study: charts need matplotlib; pip install 'cltex[charts]'") from None
    fig = Figure(figsize=(width, height), dpi=100)
    return fig, fig.subplots()


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def _pareto_chart(path: Path, rows: list[Measurement], chart: _Chart, quick: bool):
    fig, ax = _figure(9, 6)
    groups = list(dict.fromkeys(r.series[0] for r in rows))
    kinds = list(dict.fromkeys(r.series[1] for r in rows))
    from matplotlib import rcParams
    colours = rcParams["axes.prop_cycle"].by_key()["color"]
    for series in dict.fromkeys(r.series for r in rows):
        sel = [r for r in rows if r.series == series]
        c = colours[groups.index(series[0]) % len(colours)]
        m = _MARKERS[kinds.index(series[1]) % len(_MARKERS)]
        ls = "-" if kinds.index(series[1]) == 0 else "--"
        label = ", ".join(x for x in series if x)
        ax.plot([r.time_s for r in sel], [r.error for r in sel], marker=m, ls=ls, lw=0.8,
                ms=5, color=c, alpha=0.8, label=label)
    t = np.array([r.time_s for r in rows])
    e = np.array([r.error for r in rows])
    front = pareto_front(t, e, FRONT_RTOL)
    ax.step(t[front], e[front], where="post", color="k", lw=1.5, zorder=3,
            label=f"Pareto front (steps > {FRONT_RTOL:.0%})")
    ax.scatter(t[front], e[front], s=90, facecolors="none", edgecolors="k", zorder=4)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"{chart.xlabel} (median of {(QUICK if quick else FULL).repeats})")
    ax.set_ylabel(chart.ylabel)
    ax.set_title(chart.title + ("  (quick)" if quick else ""), fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2 if len(groups) * len(kinds) > 8 else 1)
    fig.tight_layout()                  # final axes geometry, then labels placed in it
    _label_points(fig, ax, [(t[i], e[i]) for i in front], [rows[i].variant for i in front])
    fig.savefig(path, dpi=fig.dpi)


def _label_points(fig, ax, points, labels, fontsize=7):
    """Annotate points with labels (to the right of the point, or to its left near the
    axes' right edge), each moved up or down in steps until its box (estimated from the
    text length) overlaps no label placed before."""
    placed = []
    scale = 72.0 / fig.dpi                              # display pixels -> points
    right = ax.get_window_extent().x1 * scale
    for (x, y), text in zip(points, labels):
        X, Y = (v * scale for v in ax.transData.transform((x, y)))
        w, h = 0.6 * fontsize * len(text), 1.2 * fontsize
        dx = 6 if X + 6 + w < right else -6 - w
        for dy in (3, -11, 13, -21, 23, -31, 33, -41, 43):
            box = (X + dx, Y + dy, X + dx + w, Y + dy + h)
            if not any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3]
                       for b in placed):
                break
        placed.append(box)
        ax.annotate(text, (x, y), xytext=(dx if dx > 0 else -6, dy), textcoords="offset points",
                    ha="left" if dx > 0 else "right", fontsize=fontsize, zorder=5,
                    arrowprops={"arrowstyle": "-", "lw": 0.4, "color": "0.4"}
                    if abs(dy) > 13 else None)


def _map_chart(path: Path, points: list[Point], chart: _Chart, quick: bool):
    fig, ax = _figure(8, 5)
    for k, name in enumerate(dict.fromkeys(p.variant for p in points)):
        sel = [p for p in points if p.variant == name]
        ax.plot([p.x for p in sel], [max(p.error, 1e-17) for p in sel], marker=_MARKERS[k % 8],
                label=name)
    for y, label in chart.hlines:
        ax.axhline(y, color="gray", ls=":", lw=1)
        ax.annotate(label, (0.01, y), xycoords=("axes fraction", "data"), xytext=(0, 3),
                    textcoords="offset points", color="gray", fontsize=8)
    ax.set_xscale("log" if chart.xlog else "linear")
    ax.set_yscale("log" if chart.ylog else "linear")
    ax.set_xlabel(chart.xlabel)
    ax.set_ylabel(chart.ylabel)
    ax.set_title(chart.title + ("  (quick)" if quick else ""), fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=fig.dpi)


def _names(techniques) -> list[str]:
    if techniques is None:
        return list(ALL)
    names = [techniques] if isinstance(techniques, str) else list(techniques)
    bad = [n for n in names if n not in ALL]
    if bad or not names:
        raise InputError(f"techniques: expected one or more of {', '.join(ALL)}, "
                         f"got {', '.join(map(repr, bad)) if bad else 'none'}")
    return list(dict.fromkeys(names))


def measure(name: str, *, quick: bool = False, progress: bool = False,
            runtime: Runtime | str | None = None):
    """Run one study: (rows, chart) with rows a list of ``Measurement`` (``TECHNIQUES``)
    or ``Point`` (``MAPS``)."""
    (name,) = _names([name])
    rt = resolve(runtime)
    bars = lambda label, total, rounds=0: _Progress(label, total, progress, rounds)
    return _STUDIES[name](QUICK if quick else FULL, rt, bars)


def run_study(out_dir, *, quick: bool = False, techniques=None, progress: bool = True,
              runtime: Runtime | str | None = None) -> list[Path]:
    """Time every variant of each technique and measure its error against an independent
    float64 reference; write ``study_<name>.csv`` and ``study_<name>.png`` per technique
    and per stability map into ``out_dir`` (created if needed).

    out_dir : folder for the files
    quick : the small sizes (``QUICK``: the whole study in under a minute on 2 cores)
    techniques : names from ``ALL`` (``TECHNIQUES`` are Pareto studies, ``MAPS`` stability
        maps), or None for all of them
    progress : a tqdm bar per study (if tqdm is installed), else one line per variant on stderr
    Returns the written paths, CSV then PNG per study, in the order run.
    """
    names = _names(techniques)
    _figure(1, 1)                               # fail before minutes of work, not after
    rt = resolve(runtime)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name in names:
        rows, chart = measure(name, quick=quick, progress=progress, runtime=rt)
        csv_path, png_path = out / f"study_{name}.csv", out / f"study_{name}.png"
        _write_csv(csv_path, rows, chart)
        if name in TECHNIQUES:
            _pareto_chart(png_path, rows, chart, quick)
        else:
            _map_chart(png_path, rows, chart, quick)
        written += [csv_path, png_path]
    return written
