"""Batches on a Dask cluster (``cltex bake --cluster local:N | --scheduler tcp://...``):
the jobs of a batch run as tasks on worker processes, which write the outputs themselves.

``distributed`` is imported only here, and this module only when a cluster is asked for
(``pip install "cltex[cluster]"``). The client needs no OpenCL device: a task carries its
jobs (a few KB, pickled) and comes back with each job's status, seconds, host, device and
attempt, never image bytes. Each worker process makes its own runtime on first use, its
device chosen by ``CLTEX_DEVICE`` in the worker's environment (``cltex worker --device``);
workers are spawned processes, so no OpenCL state is inherited through a fork.

Paths: the outputs must be visible to every worker under the names the batch gives them
(relative ones resolved against the batch file's folder, as always), or under those
``path_map`` maps them to (``--path-map /mnt/assets=/srv/assets``).

Failure semantics:

* a deterministic failure (bad input, a kernel that does not build) fails the job at once;
* a transient one (``cltex.bake.transient``: ``OSError``, a lost device) is retried on the
  same worker up to ``retries`` times; the result says which attempt succeeded;
* a job whose worker dies (killed, out of memory, a segfault) is run again on a worker
  that lives; after ``DEATHS`` deaths it is reported failed ("worker died 3 times") and
  the rest of the batch goes on (the scheduler's ``allowed-failures``, which clusters
  cltex starts set to ``DEATHS - 1``; for a scheduler started elsewhere its own setting
  counts and the message says how many). A task of several jobs that hits this limit is
  split and each job tried alone once more;
* a job whose ``resources`` no worker offers fails at once, before anything is submitted
  (workers that join later are not waited for);
* every file is written to a temporary beside it and renamed (``imageio.atomic_write``;
  ``CLTEX_FSYNC=1`` for power-loss safety, ``fsync=``), so two workers running the same
  job cannot corrupt its output and a killed worker leaves no partial file at an output
  path; its temporary is swept at the next start (``bake_outputs.sweep_temporaries``).

Jobs that rasterise the same mesh at the same size and margin (one uv G-buffer) run in one
task, ``GROUP_MAX`` at most, so the mesh and G-buffer are made once per task as in the
thread pool.

``TEST_HOOK`` (tests only): ``kill=NAME`` SIGKILLs the worker process inside the write of
an output whose file name contains NAME (after its temporary is written, before the
rename); ``pause=NAME@MARKER`` writes the worker's pid to the file MARKER and sleeps there
instead, once (while MARKER exists, it does not pause again). Rules are separated by ";".
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import signal
import socket
import time
import uuid
from collections import Counter, defaultdict
from dataclasses import dataclass

from . import checks
from .bake_outputs import map_job
from .errors import CltexError

__all__ = ["DEATHS", "EXTRA", "GROUP_MAX", "LOCAL_MAX", "TEST_HOOK", "Session",
           "check_cluster", "connect", "groups", "local_cluster", "parse_cluster",
           "parse_resources", "run_group", "serve_worker"]

EXTRA = 'pip install "cltex[cluster]"'
LOCAL_MAX = 64          # worker processes a "local:N" cluster may start
GROUP_MAX = 4           # jobs that share a uv G-buffer, run in one task at most
DEATHS = 3              # worker deaths after which a job is reported failed
TEST_HOOK = "CLTEX_TEST_BEFORE_RENAME"
# Dask's nannies start workers with MALLOC_TRIM_THRESHOLD_=65536, which also turns off
# glibc's dynamic mmap threshold: every array over 128 KiB is then a fresh mmap, zeroed
# page by page. cltex's jobs allocate many such arrays; measured on a 32-job batch, one
# worker process: 1.46x the time with it (bench/RESULTS_distributed.md)
_NANNY = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}
_EXPECTED = (f"local:N (N worker processes on this machine, 1..{LOCAL_MAX}), a scheduler "
             "address tcp://host:port or a distributed.Client")


def _distributed():
    try:
        import distributed
    except ImportError:
        raise CltexError(f"a cluster needs Dask distributed: {EXTRA}") from None
    return distributed


def parse_cluster(cluster, scheduler_file=None):
    """("local", N), ("address", "tcp://..."), ("file", path) or ("client", Client)."""
    if scheduler_file is not None:
        if cluster is not None:
            raise checks.fail("cluster", "either a cluster or a scheduler file, not both",
                              repr(cluster))
        if not os.path.isfile(scheduler_file):
            raise checks.fail("--scheduler-file", "a Dask scheduler file (JSON) that exists",
                              repr(str(scheduler_file)))
        return "file", str(scheduler_file)
    if isinstance(cluster, str):
        if cluster.startswith("local:"):
            n = cluster[len("local:"):]
            if n.isdigit() and 1 <= int(n) <= LOCAL_MAX:
                return "local", int(n)
        elif "://" in cluster and cluster.split("://", 1)[1]:
            return "address", cluster
        raise checks.fail("--cluster", _EXPECTED, repr(cluster))
    if type(cluster).__name__ == "Client" and hasattr(cluster, "submit"):
        return "client", cluster
    raise checks.fail("cluster", _EXPECTED, repr(cluster))


def check_cluster(cluster, scheduler_file=None) -> None:
    """The checks ``connect`` makes before it imports or reaches anything."""
    parse_cluster(cluster, scheduler_file)


def local_cluster(n: int, *, env=None, **kwargs):
    """A ``distributed.LocalCluster`` as cltex uses it: ``n`` worker processes of one
    thread on 127.0.0.1, no dashboard, a job failed after ``DEATHS`` worker deaths. PoCL's
    compute units are split between the workers (``POCL_CPU_MAX_CU_COUNT``, unless set);
    ``env`` adds to the workers' environment; ``kwargs`` go to ``LocalCluster``. The
    workers keep glibc's malloc defaults (``_NANNY``)."""
    import dask

    distributed = _distributed()
    worker_env = {} if "POCL_CPU_MAX_CU_COUNT" in os.environ else {
        "POCL_CPU_MAX_CU_COUNT": str(max(1, (os.cpu_count() or 1) // n))}
    worker_env.update(env or {})
    options = dict(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                   dashboard_address=None, silence_logs=logging.ERROR, env=worker_env,
                   # no dashboard; the HTTP servers Dask starts anyway (health, metrics)
                   # on 127.0.0.1 and a free port, not on every interface at 8787
                   scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                   worker_dashboard_address="127.0.0.1:0")
    options.update(kwargs)
    with dask.config.set({"distributed.scheduler.allowed-failures": DEATHS - 1, **_NANNY}):
        return distributed.LocalCluster(**options)


def _scheduler_facts(dask_scheduler=None):
    """(Run on the scheduler.) Its threads, the most of each resource one worker offers,
    and its allowed failures."""
    offered: dict = defaultdict(float)
    for ws in dask_scheduler.workers.values():
        for name, amount in (ws.resources or {}).items():
            offered[name] = max(offered[name], float(amount))
    return {"threads": sum(ws.nthreads for ws in dask_scheduler.workers.values()),
            "resources": dict(offered), "allowed_failures": dask_scheduler.allowed_failures}


def groups(jobs) -> list:
    """The tasks a batch becomes: jobs that share a uv G-buffer (and ask for the same
    resources) together, ``GROUP_MAX`` at most, in file order; every other job alone."""
    from .bake_jobs import job_keys

    by_key: dict = {}
    out = []
    for job in jobs:
        keys = job_keys(job)
        if not keys:
            out.append([job])
            continue
        key = (keys[-1], job.spec.resources)
        group = by_key.get(key)
        if group is None or len(group) >= GROUP_MAX:
            group = by_key[key] = []
            out.append(group)
        group.append(job)
    return out


@dataclass
class Session:
    """A connected cluster: ``name`` (for the report), ``threads`` (its worker threads)."""

    client: object
    name: str
    fsync: bool = False

    @property
    def threads(self) -> int:
        return int(self.client.run_on_scheduler(_scheduler_facts)["threads"])

    def execute(self, todo, record, *, retries: int = 0, path_map=(), digests=None) -> None:
        """Run ``todo`` (``Job`` objects) on the cluster, ``record(JobResult)`` as each one
        finishes. Interrupted, the tasks not finished are cancelled and the interrupt is
        raised again (a task already running finishes its job on its worker: every file it
        writes is whole)."""
        from .bake import JobResult

        distributed = _distributed()
        facts = self.client.run_on_scheduler(_scheduler_facts)
        offered, deaths = facts["resources"], facts["allowed_failures"] + 1
        digests = digests or {}
        runnable = []
        for job in todo:
            missing = [f"{n}={a:g}" for n, a in job.spec.resources if offered.get(n, 0) < a]
            if missing:
                have = ", ".join(f"{n}={a:g}" for n, a in sorted(offered.items())) or "none"
                record(JobResult(job, "failed", error=f"needs resources {', '.join(missing)}, "
                                 f"which no worker of the cluster has (workers offer: {have})"))
            else:
                runnable.append(job)
        batch, serial = uuid.uuid4().hex[:8], itertools.count()
        tasks: dict = {}
        pending = distributed.as_completed()

        def submit(jobs) -> None:
            key = f"cltex-bake-{batch}-{next(serial)}-jobs-{'-'.join(str(j.index) for j in jobs)}"
            fut = self.client.submit(
                run_group, [map_job(j, path_map) for j in jobs],
                [digests.get(j.index) for j in jobs], retries, self.fsync, key=key,
                pure=False, resources=dict(jobs[0].spec.resources) or None)
            tasks[fut] = jobs
            pending.add(fut)

        try:
            for group in groups(runnable):
                submit(group)
            for fut in pending:
                jobs = tasks.pop(fut)
                if fut.status == "finished":
                    for job, out in zip(jobs, fut.result()):
                        record(JobResult(job, **out))
                elif isinstance(fut.exception(), distributed.KilledWorker) and len(jobs) > 1:
                    for job in jobs:               # which one killed it? each alone, once
                        submit([job])
                else:
                    exc = fut.exception()
                    error = (f"worker died {deaths} times" if isinstance(
                        exc, distributed.KilledWorker) else _one_line(exc))
                    for job in jobs:
                        record(JobResult(job, "failed", error=error))
                fut.release()
        except BaseException:
            for fut in list(tasks):
                fut.cancel()
            raise


def _one_line(exc) -> str:
    from .bake_jobs import one_line

    return one_line(exc)


@contextlib.contextmanager
def connect(cluster, scheduler_file=None, *, runtime=None, wait: float = 30.0,
            fsync: bool | None = None):
    """A ``Session`` on ``cluster`` (``parse_cluster``): a ``local:N`` cluster is started
    and closed with the block (``runtime``, a device spec, becomes its workers'
    ``CLTEX_DEVICE``); an address or scheduler file is connected to and waited on until a
    worker has joined (``wait`` seconds); a ``Client`` is used as it is. ``fsync`` (default:
    ``CLTEX_FSYNC`` set here) makes the workers fsync what they write."""
    kind, value = parse_cluster(cluster, scheduler_file)
    if fsync is None:
        fsync = os.environ.get("CLTEX_FSYNC", "0") not in ("", "0")
    distributed = _distributed()
    if kind == "client":
        yield Session(value, str(value.scheduler.address), fsync)
        return
    if kind == "local":
        env = {}
        if runtime is not None:
            if not isinstance(runtime, str):
                raise checks.fail("runtime", "a device spec (a string) for local:N workers, "
                                  "each of which makes its own runtime", type(runtime).__name__)
            env["CLTEX_DEVICE"] = runtime
        with local_cluster(value, env=env) as lc, distributed.Client(lc) as client:
            yield Session(client, f"local:{value}", fsync)
        return
    where = value if kind == "address" else f"the scheduler in {value}"
    try:
        client = (distributed.Client(value, timeout=wait) if kind == "address"
                  else distributed.Client(scheduler_file=value, timeout=wait))
    except (OSError, TimeoutError, ValueError) as exc:
        raise CltexError(f"cluster {where}: cannot reach the scheduler ({_one_line(exc)})") \
            from None
    with client:
        try:
            client.wait_for_workers(1, timeout=wait)
        except TimeoutError:
            raise CltexError(f"cluster {where}: no worker joined within {wait:g} s "
                             f"(start some with `cltex worker {client.scheduler.address}`)") \
                from None
        yield Session(client, str(client.scheduler.address), fsync)


# --- on the workers ---------------------------------------------------------------------

def _hook(job):
    """The test hook's check for ``job`` (``TEST_HOOK``), or None."""
    rules = [r.partition("=") for r in os.environ.get(TEST_HOOK, "").split(";") if r]
    names = [o.name for o in job.outputs]
    active = [(what, arg) for what, _, arg in rules
              if any(arg.partition("@")[0] in n for n in names)]
    if not active:
        return None
    from .imageio import temporaries

    def check():
        if not temporaries(*job.outputs):
            return                              # not inside a write
        for what, arg in active:
            if what == "kill":
                os.kill(os.getpid(), signal.SIGKILL)
            marker = arg.partition("@")[2]
            if what == "pause" and marker and not os.path.exists(marker):
                with open(marker, "w") as f:
                    f.write(str(os.getpid()))
                time.sleep(120)

    return check


def run_group(jobs, digests, retries: int = 0, fsync: bool = False) -> list:
    """(A task, run on a worker.) Bake ``jobs`` in turn, sharing their meshes and uv
    G-buffers; one dict of ``JobResult`` fields per job (not the job itself).
    ``fsync``: CLTEX_FSYNC=1 while the task runs, put back as it was after it (a long-lived
    worker serves later batches that did not ask for it)."""
    before = os.environ.get("CLTEX_FSYNC")
    if fsync:                                   # this task's batch only: restored below
        os.environ["CLTEX_FSYNC"] = "1"
    try:
        return _run_group(jobs, digests, retries)
    finally:
        if before is None:
            os.environ.pop("CLTEX_FSYNC", None)
        else:
            os.environ["CLTEX_FSYNC"] = before


def _run_group(jobs, digests, retries: int) -> list:
    from .bake import bake_one
    from .bake_jobs import Shared, job_keys
    from .runtime import default_runtime

    host = socket.gethostname()
    try:
        device = default_runtime().device.name.strip()
    except Exception:                           # the jobs will say why
        device = "no device"
    shared = Shared(Counter(k for job in jobs for k in job_keys(job)))
    out = []
    for job, digest in zip(jobs, digests):
        try:
            r = bake_one(job, shared=shared, retries=retries, digest=digest, check=_hook(job))
        finally:
            for key in job_keys(job):
                shared.done(key)
        out.append({"status": r.status, "seconds": r.seconds, "error": r.error,
                    "notes": tuple(r.notes), "host": host, "device": device,
                    "attempt": r.attempt})
    return out


# --- cltex worker -----------------------------------------------------------------------

def parse_resources(items) -> dict:
    """``--resources GPU=1`` values -> {"GPU": 1.0}."""
    out = {}
    for item in items or ():
        for part in str(item).replace(",", " ").split():
            name, sep, amount = part.partition("=")
            try:
                value = float(amount)
            except ValueError:
                value = -1.0
            if not sep or not name or not value > 0:
                raise checks.fail("--resources", "NAME=AMOUNT pairs (GPU=1) with positive "
                                  "amounts", repr(item))
            out[name] = value
    return out


def serve_worker(address: str, *, device=None, resources=None, nthreads: int = 1,
                 name=None) -> int:
    """``cltex worker``: a Dask worker (under a nanny, which restarts it if it dies)
    connected to the scheduler at ``address``, its environment set for cltex
    (``CLTEX_DEVICE`` from ``device``). Refuses to start when no OpenCL device matches.
    Runs until the scheduler closes or the process is interrupted."""
    import asyncio

    import dask

    from .runtime import Runtime

    kind, value = parse_cluster(address)
    if kind != "address":
        raise checks.fail("scheduler", "a scheduler address tcp://host:port", repr(address))
    if isinstance(nthreads, bool) or not isinstance(nthreads, int) or not 1 <= nthreads <= 256:
        raise checks.fail("--nthreads", "a thread count 1..256", repr(nthreads))
    resources = parse_resources(resources) if not isinstance(resources, dict) else resources
    chosen = Runtime(device).device            # DeviceError: no device matches
    distributed = _distributed()
    env = {"CLTEX_DEVICE": device} if device else {}
    print(f"cltex worker: {chosen.name.strip()} ({chosen.platform.name.strip()}), "
          f"{nthreads} thread{'s' if nthreads != 1 else ''}, resources "
          f"{resources or 'none'}; joining {value}", flush=True)

    async def serve():
        async with distributed.Nanny(value, nthreads=nthreads, resources=resources or None,
                                     env=env, name=name) as nanny:
            stop = asyncio.Event()               # SIGINT / SIGTERM: close the nanny and
            loop = asyncio.get_running_loop()    # its worker, leave the cluster cleanly
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, stop.set)
            ends = [asyncio.ensure_future(nanny.finished()), asyncio.ensure_future(stop.wait())]
            await asyncio.wait(ends, return_when=asyncio.FIRST_COMPLETED)
            for task in ends:
                task.cancel()

    with dask.config.set(_NANNY):
        asyncio.run(serve())
    return 0
