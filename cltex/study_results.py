"""What the studies of ``cltex.study`` measure and how they are timed: the work sizes
(``Sizes``: ``QUICK``, ``FULL``), the results (``Measurement`` of a Pareto study, ``Point``
of a stability map, ``Chart``), the Pareto front, and the timing protocol (``Task``,
``run_tasks``: one warm-up call per task, then rounds that time every task once).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import checks
from .runtime import Runtime

__all__ = ["Chart", "FRONT_RTOL", "FULL", "Measurement", "PEER_SERIES", "Point", "QUICK",
           "Sizes", "Task",
           "dtypes", "pareto_front", "progress_step", "run_tasks"]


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


PEER_SERIES = "peer"            # series kind (``Measurement.series[1]``) of a peer's row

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
class Chart:
    """How a study's chart is drawn: its title and axis labels, log axes, horizontal
    reference lines (y, label), and the abscissa's CSV column of a stability map."""

    title: str
    xlabel: str = ""
    ylabel: str = ""
    xlog: bool = True
    ylog: bool = True
    hlines: tuple = ()          # (y, label)
    x_name: str = "x"           # the stability CSV's abscissa column
    notes: tuple = ()           # lines printed under the chart (the peers, left-off ones)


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
        raise checks.fail("times, errors", "the same length", f"{t.size} and {e.size}")
    if not 0 <= rtol < 1:
        raise checks.fail("rtol", "a fraction in [0, 1)", repr(rtol))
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


def progress_step(bar, label: str, detail: str) -> None:
    """One variant done on a study's ``cltex.progress.Progress``: the line
    ``study <name> [i/n] <label>: <detail>``, or ``label`` after the tqdm bar."""
    bar.step(f"{label}: {detail}", postfix=label)


@dataclass
class Task:
    """One variant of a Pareto study: ``run()`` computes its output (the call that is
    timed), ``error(output)`` measures it; ``series`` (group, kind) as in ``Measurement``."""

    label: str
    series: tuple
    params: dict
    run: Callable               # () -> output
    error: Callable             # output -> float
    block: object = None        # tasks of one block share device caches: timed together


def run_tasks(tasks, unit: str, sizes: Sizes, bar) -> list[Measurement]:
    """Per block of tasks: one warm-up call each (builds, uploads, caches; its output gives
    the error), then ``repeats`` rounds that time every task of the block once, so that the
    other jobs on a shared machine slow all of them alike; the median of its rounds is a
    task's time. Blocks keep what one task caches (a cube's mip pyramid) from being evicted
    by the others before it is timed. ``bar``: a ``cltex.progress.Progress`` (a step per
    warm-up call, a tick per round). Returns one ``Measurement`` per task, in order."""
    errors, times = {}, {id(t): [] for t in tasks}
    blocks = list(dict.fromkeys(t.block for t in tasks))
    for block in blocks:
        group = [t for t in tasks if t.block == block]
        for task in group:
            errors[id(task)] = float(task.error(task.run()))
            progress_step(bar, task.label, f"error {errors[id(task)]:.3g} {unit}")
        for r in range(sizes.repeats):
            for task in group:
                t0 = time.perf_counter()
                task.run()
                times[id(task)].append(time.perf_counter() - t0)
            bar.tick()
    return [Measurement(t.label, t.series, t.params, float(np.median(times[id(t)])),
                        errors[id(t)], unit) for t in tasks]


def dtypes(rt: Runtime) -> tuple:
    """The float types a study runs its kernels in: float32, and float64 where the device
    has it."""
    return (np.float32, np.float64) if rt.fp64 else (np.float32,)
