"""Speed against accuracy: every variant of each technique timed and measured against an
independent float64 reference, and stability maps of where the techniques fail.

    from cltex.study import run_study
    run_study("study", quick=True)        # a CSV and a PNG per technique, under a minute

Pareto studies (``TECHNIQUES``: noise, bump, envmap, envmap_latlong, gbuffer;
``cltex.study_cases`` says what each measures): one CSV (variant, parameters, time_s,
error, error_unit, pareto: 1 on cltex's front) and one chart (error against time, log-log,
the Pareto front marked and labelled) each. The peers (``cltex.study_peers``: FastNoiseLite,
FastNoiseSIMD, NumPy, py360convert, OpenGL on llvmpipe) run on the same work in the same
rounds whenever their modules import, and are drawn beside the front (peer=... in their
CSV parameters); a missing one is left off with a note on the chart. Stability maps
(``MAPS``: noise_coordinate, bump_amplitude, bump_latitude, envmap_parallax;
``cltex.study_maps``): one CSV (variant, parameters, x, error, error_unit) and one chart
each.

Times are the median of ``repeats`` calls after one warm-up call (kernel builds, uploads,
caches), all in one run, the variants timed in turn round by round (so that other jobs on a
shared machine slow them alike); the error is that of the warm-up call's output (every
call is deterministic). Charts need matplotlib (``pip install 'cltex[charts]'``).

Where the code is: this module runs studies (``measure``, ``run_study``);
``cltex.study_results`` holds the sizes (``QUICK``, ``FULL``), the result types, the
Pareto front and the timing protocol; ``cltex.study_cases`` and ``cltex.study_maps`` the
studies and their references; ``cltex.study_charts`` the CSV and chart writers. Every
name that was public here stays importable from ``cltex.study``.
"""

from __future__ import annotations

from pathlib import Path

from . import checks
from .errors import InputError  # noqa: F401  (importable here as before)
from .progress import Progress
from .runtime import Runtime, resolve
from .study_cases import (BUMP_AMPLITUDE, ENV_SQUARES, NOISE_PIXEL, NOISE_REF_OCTAVES,
                          STUDIES, box_average, bump_height, checker_shade,
                          displaced_normal, height_array, mirror_sphere_reference,
                          noise_pixel_means, noise_window)
from .study_charts import figure, map_chart, pareto_chart, write_csv
from .study_maps import (MAP_STUDIES, orthographic_sphere, polar_gbuffer, solid_height,
                         solid_normal)
from .study_results import FRONT_RTOL, FULL, QUICK, Measurement, Point, Sizes, pareto_front

__all__ = [
    "ALL", "BUMP_AMPLITUDE", "ENV_SQUARES", "FRONT_RTOL", "FULL", "MAPS", "Measurement",
    "NOISE_PIXEL", "NOISE_REF_OCTAVES", "Point", "QUICK", "Sizes", "TECHNIQUES",
    "box_average", "bump_height", "checker_shade", "displaced_normal", "height_array",
    "measure", "mirror_sphere_reference", "noise_pixel_means", "noise_window",
    "orthographic_sphere", "pareto_front", "polar_gbuffer", "run_study", "solid_height",
    "solid_normal",
]

TECHNIQUES = ("noise", "bump", "envmap", "envmap_latlong", "gbuffer")
MAPS = ("noise_coordinate", "bump_amplitude", "bump_latitude", "envmap_parallax")
ALL = TECHNIQUES + MAPS
_STUDIES = {**STUDIES, **MAP_STUDIES}         # name -> (sizes, runtime, bars) -> (rows, chart)


def _names(techniques) -> list[str]:
    if techniques is None:
        return list(ALL)
    names = [techniques] if isinstance(techniques, str) else list(techniques)
    bad = [n for n in names if n not in ALL]
    if bad or not names:
        raise checks.fail("techniques", f"one or more of {', '.join(ALL)}",
                          ', '.join(map(repr, bad)) if bad else 'none')
    return list(dict.fromkeys(names))


def measure(name: str, *, quick: bool = False, progress: bool = False,
            runtime: Runtime | str | None = None):
    """Run one study: (rows, chart) with rows a list of ``Measurement`` (``TECHNIQUES``)
    or ``Point`` (``MAPS``)."""
    (name,) = _names([name])
    rt = resolve(runtime)
    def bars(label, total, rounds=0):
        return Progress(total, enabled=progress, name=label, prefix=f"study {label}",
                        extra=rounds)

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
    figure(1, 1)                               # fail before minutes of work, not after
    rt = resolve(runtime)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name in names:
        rows, chart = measure(name, quick=quick, progress=progress, runtime=rt)
        csv_path, png_path = out / f"study_{name}.csv", out / f"study_{name}.png"
        write_csv(csv_path, rows, chart)
        if name in TECHNIQUES:
            pareto_chart(png_path, rows, chart, quick)
        else:
            map_chart(png_path, rows, chart, quick)
        written += [csv_path, png_path]
    return written

