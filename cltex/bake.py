"""Batch texture baking (``cltex bake batch.toml``): albedo, height, normal, noise and
environment textures over meshes and resolutions, written atomically, failures collected.

Batch file (TOML). Every key has a default; ``[defaults]`` takes any job key and gives it
to every job that does not set it (a ``noise`` table there is merged key by key with the
job's). Relative paths (outputs, mesh files, images, scenes) are taken relative to the
batch file's folder; output folders are created. ``jobs[0]`` is the first ``[[jobs]]``.
A job that sets a key its kind does not read is an error (in ``[defaults]`` it is not).

    kind          "albedo" | "height" | "normal" | "noise" | "envmap"
    output        file to write ("" -> "<mesh>_<kind>_<W>x<H>.<ext>"; envmap layout
                  "faces" takes a template with "{face}": posx, negx, ... negz)
    size          N (N x N) or [W, H]; 0: the kind's default (1024 for mesh bakes, 512 for
                  noise, the image's size for a normal map from an image, 256 per cube face)
    bits          PNG bits per channel: 8 | 16; 0: 16 for height and noise, 8 otherwise
    mesh          a primitive (sphere, icosphere, torus, plane, box, cylinder: as in scene
                  files) or a mesh file; translate, rotate (degrees), scale place it as a
                  scene object is placed, so world-space noise matches the scene's render
    uv_projection uvs for a mesh file without them: spherical | box | cylindrical
    margin        texels of dilation past the uv islands (Blender's default 16)
    source        albedo: constant | noise | image; normal: noise | image;
                  "" picks image if ``image`` is set, else noise if ``noise`` is (albedo:
                  else constant; normal: noise)
    color         constant albedo, linear RGB
    colors        noise albedo: linear RGB pair mixed by the noise (as scene materials)
    noise         a noise table as in scene files: pattern, octaves, frequency, ...
    space         where the noise is evaluated: "position" (world, seamless) | "uv"
    image         albedo: an sRGB image sampled at uv; normal: a height image
    strength      normal: world units of displacement per unit of height
    green         normal: "opengl" (+Y = +v) | "directx"
    scheme, wrap  normal from an image: the difference scheme and edge handling
    extent        noise: domain units across the image (``noise_image``)
    env           envmap: "sky" | "room" (procedural) | "scene" (captured from ``center``)
    scene         envmap "scene": a scene file ("" the built-in default scene)
    center        envmap "scene": the capture point, world space
    layout        envmap: hcross | vcross | strip | vstrip | faces

What each kind writes (texels outside the islands and their margin: albedo 0, height 0,
normal (0.5, 0.5, 1)):

* albedo   A(p) in linear RGB: ``color``; mix(colors[0], colors[1], t) with t the noise at
           the texel's world position (the scene renderer's formula,
           ``render.material_albedo``: t = ``color.noise_to_unit``(N), i.e. (N + 1) / 2
           for fbm, N otherwise, clipped to [0, 1]); or the ``image``
           sampled bilinearly (repeat) at uv, filtered in sRGB as the shading kernel does.
           PNG: sRGB-encoded; .npy: linear float32 (H, W, 3).
* height   h = N(p) as it is (.tif/.npy float32); PNG stores t as for albedo (16-bit).
* normal   n' = Blinn's perturbed normal of the analytic noise height on the uv G-buffer
           (``bump.perturb_normals``, scheme "analytic"), expressed in the texel's tangent
           frame (``tangent_space``): c = (n'.T, n'.B, n'.N), RGB = (c + 1) / 2, OpenGL
           green; or ``bump.normal_map`` of a height image (resampled bicubic if ``size``).
* noise    ``noise.noise_image`` of the pattern (no mesh), stored as height is.
* envmap   ``envmap.procedural`` sky or room, or ``render.capture_cube`` of a scene at
           ``center``, saved by ``envmap.save`` (PNG sRGB, .npy linear).

Execution (``run_batch``): jobs run in a thread pool (``DEFAULT_WORKERS``: two workers
measured faster than one on the 2-core PoCL machine). Host work (meshes,
rasterising, resampling, PNG encoding) overlaps across workers; calls into the device
hold the runtime's lock (``device_lock``: ``Runtime.lock``, the one ``device.enqueue``
takes), because cached kernel objects are shared and ``clSetKernelArg`` on one kernel
from two threads races (PoCL spreads each kernel over every core anyway). Meshes and uv
G-buffers are shared by the jobs that need them and dropped after the last one. A failing
job is recorded and the others go on.

Where the code is: this module runs jobs (``run_batch``, ``run_jobs``, ``bake_job``,
``BatchReport``); ``cltex.bake_schema`` reads batch files (``JobSpec``, ``Job``,
``Batch``, ``load_batch``); ``cltex.bake_textures`` holds the texture functions
(``albedo_texture``, ``height_texture``, ``normal_texture``, ``tangent_space``, ...).
Every name is importable from ``cltex.bake``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import checks
from .bake_schema import (ALBEDO_SOURCES, ENV_LAYOUTS, ENVS, KEYS, KINDS, MESH_SUFFIXES,
                          NORMAL_SOURCES, SPACES, Batch, Job, JobSpec, load_batch)
from .bake_textures import (FLAT_NORMAL, albedo_texture, device_lock, from_tangent_space,
                            height_texture, job_mesh, normal_texture, tangent_frame,
                            tangent_space, value_encoding)
from .bump import DEFAULT_STRENGTH
from .envmap import FACE_NAMES
from .errors import CltexError, InputError  # noqa: F401  (InputError: importable here as before)
from .noise import noise_image
from .imageio import commit_check
from .progress import Progress
from .scene import PRIMITIVES, NoiseSpec, Vec3  # noqa: F401  (importable here as before)

__all__ = [
    "ALBEDO_SOURCES", "DEFAULT_STRENGTH", "DEFAULT_WORKERS", "ENVS", "ENV_LAYOUTS",
    "FACE_NAMES", "FLAT_NORMAL", "KEYS", "KINDS", "MAX_WORKERS", "MESH_SUFFIXES",
    "NORMAL_SOURCES", "SPACES", "Batch", "BatchInterrupted", "BatchReport", "Job", "JobResult", "JobSpec",
    "albedo_texture", "bake_job", "device_lock", "from_tangent_space", "height_texture",
    "job_mesh", "load_batch", "normal_texture", "run_batch", "run_jobs", "tangent_frame",
    "tangent_space", "value_encoding",
]

# Measured on the 2-core machine (PoCL CPU device, warm kernels, other work running: load
# 2-3.7), 4 runs each, 1 vs 2 workers, median (best): examples/bake.toml 2.63 (2.38) vs
# 1.77 (1.71) s and, under heavier load, 1.90 (1.85) vs 2.04 (1.27) s; six mixed noise
# albedo / normal / noise jobs 3.84 (3.66) vs 3.01 (2.26) s; four host-only constant
# albedo jobs 4.74 (4.14) vs 2.90 (2.69) s. Two workers win when a core is free and are
# about even when the machine is busy, so they are the default.
DEFAULT_WORKERS = min(2, os.cpu_count() or 1)
MAX_WORKERS = 16


@dataclass(frozen=True)
class JobResult:
    """The outcome of one job. status: "ok", "failed", "skipped" (outputs existed),
    "planned" (dry run) or "interrupted" (the batch was interrupted before the job was
    done: it wrote nothing); error: one line for a failure; notes: warnings (uv overlaps)."""

    job: Job
    status: str
    seconds: float = 0.0
    error: str = ""
    notes: tuple = ()

    def line(self) -> str:
        extra = f": {self.error}" if self.error else ""
        note = "".join(f" [{n}]" for n in self.notes)
        secs = f" ({self.seconds:.2f} s)" if self.status in ("ok", "failed") else ""
        return f"{self.status:7s} {self.job.describe()}{secs}{extra}{note}"


@dataclass(frozen=True)
class BatchReport:
    """What ``run_batch`` did.

    source  : str                the batch file
    results : tuple[JobResult]   one per job, in file order
    workers : int                threads used (0 for a dry run)
    seconds : float              wall time of the whole batch
    """

    source: str
    results: tuple
    workers: int
    seconds: float

    def _with(self, status):
        return tuple(r for r in self.results if r.status == status)

    @property
    def ok(self) -> tuple:
        return self._with("ok")

    @property
    def failed(self) -> tuple:
        return self._with("failed")

    @property
    def skipped(self) -> tuple:
        return self._with("skipped")

    @property
    def planned(self) -> tuple:
        return self._with("planned")

    @property
    def interrupted(self) -> tuple:
        return self._with("interrupted")

    @property
    def exit_code(self) -> int:
        """The CLI's exit status: 130 when the batch was interrupted, else 1 when a job
        failed, else 0."""
        return 130 if self.interrupted else 1 if self.failed else 0

    def failure_lines(self) -> list:
        """One line per failed job: ``jobs[i] <what> -> <output>: <error>``."""
        return [f"{r.job.describe()}: {r.error}" for r in self.failed]

    def summary(self) -> str:
        if self.planned:
            return (f"{self.source}: {len(self.planned)} jobs planned, {len(self.skipped)} "
                    f"would be skipped (dry run: nothing written)")
        stopped = (f"interrupted: {len(self.interrupted)} not done "
                   f"(--skip-existing resumes), " if self.interrupted else "")
        return (f"{self.source}: {stopped}{len(self.ok)} baked, {len(self.skipped)} skipped, "
                f"{len(self.failed)} failed in {self.seconds:.2f} s ({self.workers} "
                f"worker{'s' if self.workers != 1 else ''})")

    def format(self) -> str:
        """The text the CLI prints: a dry run lists every job; a run lists its failures;
        an interrupted run also lists the jobs that finished."""
        if self.workers == 0:                      # a dry run
            body = [r.line() for r in self.results]
        else:
            done = [f"done: {r.job.describe()}" for r in self.ok] if self.interrupted else []
            body = done + [f"failed: {line}" for line in self.failure_lines()]
        return "\n".join(body + [self.summary()])



# --- running jobs ------------------------------------------------------------------

class _Shared:
    """Values (meshes, uv G-buffers) computed once and shared by the jobs that need them;
    dropped when the last such job is done. A failure is shared too (it is the same)."""

    def __init__(self, uses: Counter):
        self.uses = uses
        self.values: dict = {}
        self.keylocks: dict = {}
        self.lock = threading.Lock()

    def get(self, key, make):
        with self.lock:
            klock = self.keylocks.setdefault(key, threading.Lock())
        with klock:
            with self.lock:
                if key in self.values:
                    ok, value = self.values[key]
                    if ok:
                        return value
                    raise value
            try:
                value = make()
            except Exception as exc:
                with self.lock:
                    if self.uses[key] > 1:
                        self.values[key] = (False, exc)
                raise
            with self.lock:
                if self.uses[key] > 0:
                    self.values[key] = (True, value)
            return value

    def done(self, key):
        with self.lock:
            self.uses[key] -= 1
            if self.uses[key] <= 0:
                self.values.pop(key, None)
                self.keylocks.pop(key, None)


def _mesh_key(job: Job):
    s = job.spec
    return ("mesh", s.mesh, s.uv_projection, s.translate, s.rotate, s.scale)


def _gbuffer_key(job: Job):
    return ("uv", _mesh_key(job), job.width, job.height, job.spec.margin)


def _keys(job: Job):
    return (_mesh_key(job), _gbuffer_key(job)) if job.uses_mesh else ()


def _write(path: Path, values, bits: int):
    from .imageio import write_image

    _checkpoint()                          # an interrupted batch does not encode the file
    _make_folder(path)
    return write_image(path, values, bits=bits)


def _make_folder(path: Path) -> None:
    from .imageio import WriteError

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(f"{path.parent}: cannot create the output folder "
                         f"({exc.strerror or exc})") from None


def _reading(key: str, read):
    """``read()``, its input errors prefixed with the job key that named the file."""
    try:
        return read()
    except (InputError, OSError) as exc:
        raise InputError(f"{key}: {_one_line(exc)}") from None


def bake_job(job: Job, *, runtime=None, shared: _Shared | None = None) -> tuple:
    """Run one job and write its files; returns its notes (warnings). Raises on failure.
    ``shared`` holds the meshes and uv G-buffers that several jobs of a batch use."""
    from .raster import uv_gbuffer

    s = job.spec
    shared = shared or _Shared(Counter(_keys(job)))
    gb, notes = None, []
    if job.uses_mesh:
        mesh = shared.get(_mesh_key(job), lambda: _reading("mesh", lambda: job_mesh(s)))
        gb, hits = shared.get(_gbuffer_key(job),
                              lambda: uv_gbuffer(mesh, job.width, job.height, margin=s.margin))
        if hits.overlap_texels:
            notes.append(f"{hits.overlap_texels} texels covered by overlapping uv islands")
        _checkpoint()
    _BAKERS[s.kind](job, gb, runtime)
    return tuple(notes)


def _is_png(job: Job) -> bool:
    return job.outputs[0].suffix.lower() == ".png"


def _bake_albedo(job: Job, gb, runtime):
    from .color import linear_to_srgb

    s = job.spec
    image = _reading("image", lambda: _read_image(s.image)) if job.source == "image" else None
    lin = albedo_texture(gb, source=job.source, color=s.color, colors=s.colors,
                         noise=s.noise, space=s.space, image=image, runtime=runtime)
    if _is_png(job):
        _write(job.outputs[0], linear_to_srgb(lin), s.bits or 8)
    else:
        _write(job.outputs[0], lin, 8)


def _bake_height(job: Job, gb, runtime):
    s = job.spec
    h = height_texture(gb, s.noise, space=s.space, runtime=runtime)
    _write(job.outputs[0], value_encoding(h, s.noise.pattern) if _is_png(job) else h,
           s.bits or 16)


def _bake_normal(job: Job, gb, runtime):
    s = job.spec
    if job.source == "noise":
        rgb = normal_texture(gb, s.noise, strength=s.strength, space=s.space,
                             green=s.green, runtime=runtime)
    else:
        rgb = _normal_from_image(job, runtime)
    _write(job.outputs[0], rgb, s.bits or 8)


def _bake_noise(job: Job, gb, runtime):
    from .render import noise_settings

    s = job.spec
    with device_lock(runtime):
        v = noise_image(noise_settings(s.noise), job.width, job.height, extent=s.extent,
                        runtime=runtime)
    _write(job.outputs[0], value_encoding(v, s.noise.pattern) if _is_png(job) else v,
           s.bits or 16)


def _read_image(path):
    from .imageio import read_image

    return read_image(path)


def _normal_from_image(job: Job, runtime) -> np.ndarray:
    from .bump import load_height, normal_map, sample

    s = job.spec
    height = _reading("image", lambda: load_height(s.image))
    if job.width and (job.width, job.height) != (height.shape[1], height.shape[0]):
        u = (np.arange(job.width) + 0.5) / job.width
        v = 1 - (np.arange(job.height) + 0.5) / job.height
        uu, vv = np.meshgrid(u, v)
        height = sample(height, uu, vv, filter="bicubic", wrap=s.wrap).astype(np.float32)
    with device_lock(runtime):
        rgb = normal_map(height, scheme=s.scheme, strength=s.strength, wrap=s.wrap,
                         green=s.green, runtime=runtime)
    return np.ascontiguousarray(rgb)


def _bake_envmap(job: Job, gb, runtime):
    from . import envmap

    s = job.spec
    if s.env == "scene":
        from .render import capture_cube, prepare
        from .scene import default_scene, load_scene

        scene = _reading("scene", lambda: load_scene(s.scene)) if s.scene else default_scene()
        prep = prepare(scene)
        with device_lock(runtime):
            env = capture_cube(prep, s.center, job.width, runtime=runtime)
    else:
        env = envmap.procedural(s.env, job.width)
    _checkpoint()
    for p in job.outputs:
        _make_folder(p)
    envmap.save(env, s.output, s.layout, bits=s.bits or 8)


_BAKERS = {"albedo": _bake_albedo, "height": _bake_height, "normal": _bake_normal,
           "noise": _bake_noise, "envmap": _bake_envmap}


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    if isinstance(exc, CltexError):
        return msg or type(exc).__name__
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def _report(bar: Progress, result: JobResult):
    """A finished job on the progress bar; failures and warnings stay on screen."""
    bar.step(result.line(), keep=result.status == "failed" or bool(result.notes))


class _Stopped(Exception):
    """Raised inside a job that is still running when its batch is interrupted."""


_STOP = threading.local()           # the running job's stop check (set by run_jobs)


def _checkpoint() -> None:
    """Between a job's stages: raise ``_Stopped`` if the batch was interrupted."""
    check = getattr(_STOP, "check", None)
    if check is not None:
        check()


def _execute(run, todo, workers: int, stop: threading.Event, record) -> None:
    """``record(run(job))`` for each job of ``todo`` on ``workers`` threads, as they finish
    (in order on one worker, in this thread). Interrupted (``KeyboardInterrupt``): ``stop``
    is set, the jobs not begun are cancelled, the running ones are waited for (they see
    ``stop`` at their next stage or before renaming a file into place, and write nothing)
    and recorded, then the interrupt is raised again."""
    if workers == 1:
        for job in todo:
            record(run(job))
        return
    pool = ThreadPoolExecutor(workers, thread_name_prefix="cltex-bake")
    futures = []
    try:
        with _signals_deferred():                 # not inside the pool's own bookkeeping
            futures.extend(pool.submit(run, job) for job in todo)
        for fut in as_completed(futures):
            record(fut.result())
    except BaseException:
        stop.set()
        for fut in futures:
            fut.cancel()
        pool.shutdown(wait=True)
        for fut in futures:
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                record(fut.result())
        raise
    pool.shutdown(wait=True)


@contextlib.contextmanager
def _signals_deferred():
    """Run the block with SIGINT (and SIGTERM, where Python handles it) held back: one that
    arrives is handled, by its own handler, when the block ends. In the main thread only
    (elsewhere no signal handler runs anyway)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught, old = [], {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(sig)
        if callable(handler):
            old[sig] = handler
            signal.signal(sig, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if caught:
            old[caught[0]](caught[0], None)


def _runner(shared: _Shared, stop: threading.Event, runtime):
    """The function a worker runs per job: a ``JobResult``, never an exception."""
    def check():
        if stop.is_set():
            raise _Stopped()

    def run(job: Job) -> JobResult:
        t0 = time.perf_counter()
        _STOP.check = check
        try:
            check()
            with commit_check(check):
                notes = bake_job(job, runtime=runtime, shared=shared)
            return JobResult(job, "ok", time.perf_counter() - t0, notes=notes)
        except _Stopped:
            return JobResult(job, "interrupted", time.perf_counter() - t0)
        except Exception as exc:                  # one job's failure never stops the batch
            return JobResult(job, "failed", time.perf_counter() - t0, _one_line(exc))
        finally:
            _STOP.check = None
            for key in _keys(job):
                shared.done(key)

    return run


class BatchInterrupted(KeyboardInterrupt):
    """``run_batch`` stopped by Ctrl-C (a ``KeyboardInterrupt``): ``report`` is the
    ``BatchReport`` of what finished (``interrupted``: the jobs not done). Each output file
    is whole or absent: a job still running wrote nothing and left no temporary file."""

    def __init__(self, report: "BatchReport"):
        super().__init__(report.summary())
        self.report = report


def _workers(jobs) -> int:
    workers = DEFAULT_WORKERS if jobs is None else jobs
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
        raise checks.fail("jobs", f"a worker count 1..{MAX_WORKERS}", repr(jobs))
    return workers


def run_jobs(batch: Batch, *, skip_existing: bool = False, dry_run: bool = False,
             jobs: int | None = None, progress: bool = True, runtime=None) -> BatchReport:
    """Run a loaded batch (see ``run_batch``)."""
    start = time.perf_counter()
    workers = _workers(jobs)
    results: dict = {}
    todo = []
    for job in batch.jobs:
        if skip_existing and all(p.is_file() for p in job.outputs):
            results[job.index] = JobResult(job, "skipped")
        elif dry_run:
            results[job.index] = JobResult(job, "planned")
        else:
            todo.append(job)
    if dry_run:
        return BatchReport(batch.source, tuple(results[j.index] for j in batch.jobs), 0,
                           time.perf_counter() - start)
    shared = _Shared(Counter(k for job in todo for k in _keys(job)))
    bar = Progress(len(batch.jobs), enabled=progress, name="cltex bake", unit="job",
                   prefix="cltex bake:")
    for r in results.values():
        _report(bar, r)
    workers = max(1, min(workers, len(todo)))
    stop = threading.Event()

    def record(r: JobResult) -> None:
        results[r.job.index] = r
        if not stop.is_set():
            _report(bar, r)

    def report() -> BatchReport:
        return BatchReport(batch.source, tuple(results.get(j.index, JobResult(j, "interrupted"))
                                               for j in batch.jobs), workers,
                           time.perf_counter() - start)

    try:
        _execute(_runner(shared, stop, runtime), todo, workers, stop, record)
    except KeyboardInterrupt as exc:
        stop.set()
        raise BatchInterrupted(report()) from exc
    finally:
        bar.close()
    return report()


def run_batch(path, *, skip_existing: bool = False, dry_run: bool = False,
              jobs: int | None = None, progress: bool = True, runtime=None,
              allow=()) -> BatchReport:
    """Bake every job of the batch file at ``path``.

    skip_existing : bool   skip a job whose output files all exist (resume a batch)
    dry_run : bool         check the file and list the jobs; nothing is computed or written
    jobs : int or None     worker threads (None: ``DEFAULT_WORKERS``)
    progress : bool        a progress bar on stderr (tqdm if installed, else a line per job)
    runtime                a ``Runtime``, a device spec or None (the default runtime)
    allow : paths          folders the batch may write in besides its own folder and
                           below (``load_batch``; the CLI's ``--allow-path``)

    A bad batch file raises ``InputError`` (file, key path, what was expected) before any
    job runs; so does an output outside the allowed folders. A failing job is reported in
    the returned ``BatchReport`` (``failed``, ``failure_lines()``, ``exit_code`` 1) and the
    other jobs still run. Ctrl-C raises ``BatchInterrupted`` (a ``KeyboardInterrupt``)
    carrying the report of what finished; no partial or temporary file is left.
    """
    _workers(jobs)                       # the arguments before the file
    return run_jobs(load_batch(path, allow=allow), skip_existing=skip_existing,
                    dry_run=dry_run, jobs=jobs, progress=progress, runtime=runtime)
