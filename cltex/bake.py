"""Batch texture baking (``cltex bake batch.toml``): albedo, height, normal, noise and
environment textures over meshes and resolutions, written atomically, failures collected.

Batch file (TOML). Every key has a default; ``[defaults]`` takes any job key and gives it
to every job that does not set it (a ``noise`` table there is merged key by key with the
job's). Relative paths (outputs, mesh files, images, scenes) are taken relative to the
batch file's folder; output folders are created. ``jobs[0]`` is the first ``[[jobs]]``.
A job that sets a key its kind does not read is an error (in ``[defaults]`` it is not).

    kind          "albedo" | "height" | "normal" | "ao" | "noise" | "envmap"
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
    margin_type   "extend" (the nearest island texel's value, Blender's EXTEND) |
                  "adjacent_faces" (the surface across the seam, Blender's ADJACENT_FACES)
    supersample   k: k x k jittered samples per texel (one per cell of a k x k grid),
                  averaged (normal maps: the decoded vectors, renormalised); 1..8
    high          a high-poly mesh (file or primitive) to bake from onto ``mesh``'s uvs
                  ("selected to active"), placed as ``mesh`` is: see below
    cage          high: a mesh file with ``mesh``'s triangles moved outward; rays go from
                  its points towards the target's (Blender's cage)
    extrusion     high: no cage: rays start this far out along the target's normal
                  (world units; default 2% of the target's bounding-box diagonal)
    max_ray_distance  high: how far a ray looks from its start (default 2 x extrusion;
                  0: unlimited, as Blender's 0)
    miss_mask     high: a PNG marking the island texels whose ray found nothing
    normal_space  normal: "tangent" (the target's MikkTSpace frame) | "object" (high)
    swizzle       normal: Blender's normal_r/g/b, three of "+x" "+y" "+z" "-x" "-y" "-z"
                  (default ["+x", "+y", "+z"]; ``green = "directx"`` negates G after it)
    rays          ao: hemisphere rays per texel (1..4096, default 64)
    ao_distance   ao: rays longer than this do not occlude (0: unlimited)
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
    resources     on a cluster: worker resources the job needs, ``{ GPU = 1 }`` (Dask's
                  abstract resources, which ``cltex worker --resources`` offers); ignored
                  by the thread pool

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
           (``bump.perturb_normals``, scheme "analytic"), expressed in the texel's
           MikkTSpace frame (``cltex.mikktspace``: c = normalize(M^-1 n'), M = [vT vB vN],
           the frame glTF, Blender, Unity and Unreal read with), RGB = (c + 1) / 2,
           OpenGL green; or from ``high`` (below); or ``bump.normal_map`` of a height
           image (resampled bicubic if ``size``).
* ao       ambient occlusion: the fraction of ``rays`` cosine-weighted hemisphere rays
           about the surface normal that escape (within ``ao_distance``), against the
           target itself, or at the high-poly surface against ``high`` (``cltex.raycast``).
           PNG: linear 8-bit levels; .tif/.npy float32.
* noise    ``noise.noise_image`` of the pattern (no mesh), stored as height is.
* envmap   ``envmap.procedural`` sky or room, or ``render.capture_cube`` of a scene at
           ``center``, saved by ``envmap.save`` (PNG sRGB, .npy linear).

High-to-low (``high`` set; ``cltex.bake_transfer``): every texel of the target's uv
layout casts a ray inward from its cage point (extrusion along the normal, or the cage)
and takes the nearest high-poly hit within ``max_ray_distance``. ``normal``: the high
mesh's interpolated normal there, in the target's MikkTSpace frame (tangent, the exact
inverse of how glTF / Blender / cltex's renderer read it) or object space; ``height``:
the signed distance from the target to the hit along the ray (> 0 outside; PNG 16-bit
scaled to the largest, the scale in the job's note), or with a ``noise`` table the noise
at the hit; ``albedo`` (source noise): the noise colours at the hit; ``ao``: occlusion at
the hit by the high mesh. A texel whose ray finds nothing is counted in the job's note,
marked in ``miss_mask`` and filled by the margin. A target file without uvs is an
error here (unless ``uv_projection`` is set).

Execution (``run_batch``): jobs run in a thread pool (``DEFAULT_WORKERS``: two workers
measured faster than one on the 2-core PoCL machine). Host work (meshes,
rasterising, resampling, PNG encoding) overlaps across workers; calls into the device
hold the runtime's lock (``device_lock``: ``Runtime.lock``, the one ``device.enqueue``
takes), because cached kernel objects are shared and ``clSetKernelArg`` on one kernel
from two threads races (PoCL spreads each kernel over every core anyway). Meshes and uv
G-buffers are shared by the jobs that need them and dropped after the last one. A failing
job is recorded and the others go on.

Guarantees: a batch file writes only in its own folder and below, or in the folders
``allow`` names (the CLI's ``--allow-path``), every symlink resolved; an output elsewhere
is an error before any job runs (reading meshes and images from anywhere is fine). Every
file is written atomically (``imageio``): whole or not at all, an older file kept until
the new one is complete. Ctrl-C (``KeyboardInterrupt``) stops the batch: jobs not begun
are cancelled, running ones stop at their next stage and write nothing, and
``BatchInterrupted`` carries the report of what finished (``--skip-existing`` resumes).
``skip_up_to_date`` keeps a manifest beside each output (``cltex.bake_outputs``) and
re-bakes only the jobs whose spec, cltex's version or kernels changed. ``retries`` re-runs
a job whose failure is transient (``transient``: an ``OSError`` such as a full or absent
network disk, a lost device) up to that many times; a deterministic failure (bad input, a
kernel that does not build) is reported at once.

On a cluster (``cluster=``: ``cltex.bake_cluster``, Dask distributed) the same jobs run as
tasks on worker processes, which write the outputs themselves; the report and progress
lines are the same, with each job's worker host, device and attempt.

Where the code is: this module runs batches (``run_batch``, ``run_jobs``,
``BatchReport``); ``cltex.bake_jobs`` runs one job (``bake_job``, the bakers per kind);
``cltex.bake_schema`` reads batch files (``JobSpec``, ``Job``,
``Batch``, ``load_batch``); ``cltex.bake_outputs`` the manifests, temporary-file sweep
and path mapping; ``cltex.bake_cluster`` the Dask runner; ``cltex.bake_textures`` holds the
texture functions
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

from . import bake_outputs, checks
from .bake_schema import (ALBEDO_SOURCES, ENV_LAYOUTS, ENVS, KEYS, KINDS, MESH_SUFFIXES,
                          NORMAL_SOURCES, SPACES, Batch, Job, JobSpec, load_batch)
from .bake_textures import (FLAT_NORMAL, albedo_texture, device_lock, encode_levels,
                            from_tangent_space,
                            height_texture, job_mesh, normal_texture, tangent_frame,
                            tangent_space, value_encoding)
from .bake_jobs import Shared, Stopped, bake_job, jitter, job_keys, one_line, stop_check
from .bump import DEFAULT_STRENGTH
from .envmap import FACE_NAMES
from .errors import InputError  # noqa: F401  (importable here as before)
from .progress import Progress
from .scene import PRIMITIVES, NoiseSpec, Vec3  # noqa: F401  (importable here as before)

__all__ = [
    "ALBEDO_SOURCES", "DEFAULT_STRENGTH", "DEFAULT_WORKERS", "ENVS", "ENV_LAYOUTS",
    "FACE_NAMES", "FLAT_NORMAL", "KEYS", "KINDS", "MAX_WORKERS", "MESH_SUFFIXES",
    "NORMAL_SOURCES", "SPACES", "Batch", "BatchInterrupted", "BatchReport", "Job", "JobResult", "JobSpec",
    "albedo_texture", "bake_job", "bake_one", "device_lock", "encode_levels",
    "from_tangent_space", "height_texture",
    "jitter", "job_mesh", "load_batch", "normal_texture", "run_batch", "run_jobs", "tangent_frame",
    "tangent_space", "transient", "value_encoding",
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
    done: it wrote nothing); error: one line for a failure; notes: warnings (uv overlaps);
    host, device: where it ran (on a cluster; "" in the thread pool); attempt: 1, or more
    when a transient failure was retried."""

    job: Job
    status: str
    seconds: float = 0.0
    error: str = ""
    notes: tuple = ()
    host: str = ""
    device: str = ""
    attempt: int = 1

    def line(self) -> str:
        extra = f": {self.error}" if self.error else ""
        note = "".join(f" [{n}]" for n in self.notes)
        secs = f" ({self.seconds:.2f} s)" if self.status in ("ok", "failed") else ""
        where = [w for w in (self.host, self.device) if w]
        if self.attempt > 1:
            where.append(f"attempt {self.attempt}")
        at = f" [{', '.join(where)}]" if where else ""
        return f"{self.status:7s} {self.job.describe()}{secs}{at}{extra}{note}"


@dataclass(frozen=True)
class BatchReport:
    """What ``run_batch`` did.

    source  : str                the batch file
    results : tuple[JobResult]   one per job, in file order
    workers : int                threads used (0 for a dry run; on a cluster its threads)
    seconds : float              wall time of the whole batch
    cluster : str                "" (the thread pool) or the cluster ("local:2", an address)
    """

    source: str
    results: tuple
    workers: int
    seconds: float
    cluster: str = ""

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
        where = f" on {self.cluster}" if self.cluster else ""
        rate = len(self.ok) / self.seconds if self.seconds > 0 else 0.0
        return (f"{self.source}: {stopped}{len(self.ok)} baked, {len(self.skipped)} skipped, "
                f"{len(self.failed)} failed in {self.seconds:.2f} s ({self.workers} "
                f"worker{'s' if self.workers != 1 else ''}{where}, {rate:.2f} jobs/s)")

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

def _report(bar: Progress, result: JobResult):
    """A finished job on the progress bar; failures and warnings stay on screen."""
    bar.step(result.line(), keep=result.status == "failed" or bool(result.notes))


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


# pyopencl error codes that say the device, not the job, failed: out of resources / host
# memory, allocation failure, device not available, an invalid queue after a device loss
# and NVIDIA's -9999 (the context is lost after a fault)
_TRANSIENT_CL = {-2, -4, -5, -6, -36, -9999}


def transient(exc: BaseException) -> bool:
    """Whether a job's failure may pass on a second try (``retries``): a system error
    (``OSError``, a ``WriteError`` included: a full or unreachable disk, a timeout) or an
    OpenCL error of a lost or exhausted device. Bad input, a kernel build error and any
    other error are deterministic: the same job fails the same way again."""
    from .errors import DeviceError, InputError, KernelBuildError

    if isinstance(exc, (InputError, KernelBuildError, DeviceError)):
        return False
    if isinstance(exc, (OSError, MemoryError)):
        return True
    return type(exc).__module__.startswith("pyopencl") and getattr(exc, "code", None) in _TRANSIENT_CL


def bake_one(job: Job, *, runtime=None, shared: Shared | None = None, retries: int = 0,
             digest: str | None = None, check=None) -> JobResult:
    """Run one job (``bake_job``) as a batch does: its failure is the returned result, a
    transient one retried up to ``retries`` times; with ``digest`` (``--skip-up-to-date``)
    its manifests are removed first and written once all its files are. ``check`` raises
    ``Stopped`` when the job must stop (``stop_check``). The cluster's tasks call it too."""
    t0 = time.perf_counter()
    attempt = 1
    check = check or (lambda: None)
    while True:
        try:
            check()
            with stop_check(check):
                if digest:
                    bake_outputs.remove_manifests(job)
                notes = bake_job(job, runtime=runtime, shared=shared)
                if digest:
                    bake_outputs.write_manifests(job, digest)
            return JobResult(job, "ok", time.perf_counter() - t0, notes=notes, attempt=attempt)
        except Stopped:
            return JobResult(job, "interrupted", time.perf_counter() - t0)
        except Exception as exc:                  # one job's failure never stops the batch
            if attempt <= retries and transient(exc):
                attempt += 1
                continue
            return JobResult(job, "failed", time.perf_counter() - t0, one_line(exc),
                             attempt=attempt)


def _runner(shared: Shared, stop: threading.Event, runtime, retries: int, digests: dict):
    """The function a worker runs per job: a ``JobResult``, never an exception."""
    def check():
        if stop.is_set():
            raise Stopped()

    def run(job: Job) -> JobResult:
        try:
            return bake_one(job, runtime=runtime, shared=shared, retries=retries,
                            digest=digests.get(job.index), check=check)
        finally:
            for key in job_keys(job):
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


def _retries(retries) -> int:
    if isinstance(retries, bool) or not isinstance(retries, int) or not 0 <= retries <= 100:
        raise checks.fail("retries", "a count of retries 0..100", repr(retries))
    return retries


def run_jobs(batch: Batch, *, skip_existing: bool = False, dry_run: bool = False,
             jobs: int | None = None, progress: bool = True, runtime=None,
             skip_up_to_date: bool = False, retries: int = 0, cluster=None,
             scheduler_file=None, path_map=()) -> BatchReport:
    """Run a loaded batch (see ``run_batch``)."""
    start = time.perf_counter()
    workers = _workers(jobs)
    retries = _retries(retries)
    pairs = bake_outputs.parse_path_map(path_map)
    digests = {j.index: bake_outputs.job_hash(j) for j in batch.jobs} if skip_up_to_date else {}
    results: dict = {}
    todo = []
    for job in batch.jobs:
        if skip_existing and all(p.is_file() for p in job.outputs):
            results[job.index] = JobResult(job, "skipped")
        elif skip_up_to_date and bake_outputs.up_to_date(job, digests[job.index]):
            results[job.index] = JobResult(job, "skipped")
        elif dry_run:
            results[job.index] = JobResult(job, "planned")
        else:
            todo.append(job)
    if dry_run:
        return BatchReport(batch.source, tuple(results[j.index] for j in batch.jobs), 0,
                           time.perf_counter() - start)
    bake_outputs.sweep_temporaries(batch.jobs)   # left by a writer killed earlier
    bar = Progress(len(batch.jobs), enabled=progress, name="cltex bake", unit="job",
                   prefix="cltex bake:")
    for r in results.values():
        _report(bar, r)
    workers = max(1, min(workers, len(todo)))
    stop = threading.Event()
    where = {"name": ""}

    def record(r: JobResult) -> None:
        results[r.job.index] = r
        if not stop.is_set():
            _report(bar, r)

    def report() -> BatchReport:
        return BatchReport(batch.source, tuple(results.get(j.index, JobResult(j, "interrupted"))
                                               for j in batch.jobs), workers,
                           time.perf_counter() - start, where["name"])

    try:
        if cluster is not None or scheduler_file is not None:
            from . import bake_cluster       # imports distributed: only for a cluster

            with bake_cluster.connect(cluster, scheduler_file, runtime=runtime) as session:
                where["name"], workers = session.name, session.threads
                session.execute(todo, record, retries=retries, path_map=pairs,
                                digests=digests)
        else:
            shared = Shared(Counter(k for job in todo for k in job_keys(job)))
            _execute(_runner(shared, stop, runtime, retries, digests), todo, workers, stop,
                     record)
    except KeyboardInterrupt as exc:
        stop.set()
        raise BatchInterrupted(report()) from exc
    finally:
        bar.close()
    return report()


def run_batch(path, *, skip_existing: bool = False, dry_run: bool = False,
              jobs: int | None = None, progress: bool = True, runtime=None,
              allow=(), skip_up_to_date: bool = False, retries: int = 0, cluster=None,
              scheduler_file=None, path_map=()) -> BatchReport:
    """Bake every job of the batch file at ``path``.

    skip_existing : bool   skip a job whose output files all exist (resume a batch)
    skip_up_to_date : bool skip a job whose outputs exist with manifests of its current
                           spec, cltex version and kernels; write manifests for the rest
    dry_run : bool         check the file and list the jobs; nothing is computed or written
    jobs : int or None     worker threads (None: ``DEFAULT_WORKERS``; not on a cluster)
    retries : int          times a job whose failure is ``transient`` is run again
    progress : bool        a progress bar on stderr (tqdm if installed, else a line per job)
    runtime                a ``Runtime``, a device spec or None (the default runtime); on a
                           cluster a device spec for ``local:N`` workers only
    allow : paths          folders the batch may write in besides its own folder and
                           below (``load_batch``; the CLI's ``--allow-path``)
    cluster                None (a thread pool here), ``"local:N"`` (N worker processes on
                           this machine), ``"tcp://host:8786"`` (a running Dask scheduler)
                           or a ``distributed.Client`` (``cltex.bake_cluster``)
    scheduler_file : path  a Dask scheduler file, instead of ``cluster``
    path_map : "FROM=TO"s  client path prefixes and what the workers call them

    A bad batch file raises ``InputError`` (file, key path, what was expected) before any
    job runs; so does an output outside the allowed folders. A failing job is reported in
    the returned ``BatchReport`` (``failed``, ``failure_lines()``, ``exit_code`` 1) and the
    other jobs still run. Ctrl-C raises ``BatchInterrupted`` (a ``KeyboardInterrupt``)
    carrying the report of what finished; no partial or temporary file is left.
    """
    _workers(jobs)                       # the arguments before the file
    _retries(retries)
    bake_outputs.parse_path_map(path_map)
    if cluster is not None or scheduler_file is not None:
        from .bake_cluster import check_cluster

        check_cluster(cluster, scheduler_file)
    return run_jobs(load_batch(path, allow=allow), skip_existing=skip_existing,
                    dry_run=dry_run, jobs=jobs, progress=progress, runtime=runtime,
                    skip_up_to_date=skip_up_to_date, retries=retries, cluster=cluster,
                    scheduler_file=scheduler_file, path_map=path_map)
