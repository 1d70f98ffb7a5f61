"""Batches on a Dask cluster (cltex.bake_cluster): the same files as the thread pool, a
worker killed inside a write, a job that kills its worker every time, resources no worker
has, --skip-up-to-date, path mapping, `cltex worker`, and the CLI's one-line errors.

One LocalCluster for the module (2 worker processes of 1 thread, 127.0.0.1, no dashboard,
scratch under tmp_path, PoCL on 1 compute unit each, the session's kernel cache), so the
tests of this file run in one xdist worker (``xdist_group``; ``--dist loadgroup``)."""

import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
import types
from pathlib import Path

import numpy as np
import pytest

import cli
import distributed          # the cluster extra (the test extra brings it)
from cltex import bake, bake_cluster, bake_outputs
from cltex.errors import InputError
from cltex.imageio import read_image, temporaries
from cltex.runtime import cache_dir


pytestmark = pytest.mark.xdist_group("bake_cluster")


def batch(folder: Path, text: str, name="batch.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


def outputs(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())
            if p.is_file() and p.suffix != ".toml"}


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    root = tmp_path_factory.mktemp("cluster")
    marker = root / "paused.pid"
    env = {"POCL_CPU_MAX_CU_COUNT": "1",
           bake_cluster.TEST_HOOK: f"pause=pausejob@{marker};kill=killjob"}
    if cache_dir():
        env["CLTEX_CACHE_DIR"] = cache_dir()          # the session's warm kernel cache
    lc = bake_cluster.local_cluster(2, env=env, local_directory=str(root / "scratch"))
    client = distributed.Client(lc)
    yield types.SimpleNamespace(client=client, marker=marker)
    client.close()
    lc.close()


SMALL = """
    [defaults]
    noise = { octaves = 3, frequency = 6.0 }
    [[jobs]]
    kind = "albedo"
    size = [128, 64]
    [[jobs]]
    kind = "normal"
    size = [128, 64]
    strength = 0.02
    [[jobs]]
    kind = "height"
    mesh = "box"
    size = [96, 64]
    output = "box.npy"
    [[jobs]]
    kind = "noise"
    size = 64
    [[jobs]]
    kind = "envmap"
    size = 16
    layout = "faces"
    output = "sky_{face}.png"
    [[jobs]]
    kind = "height"
    size = [128, 64]
"""


def test_cluster_writes_what_the_thread_pool_writes(tmp_path, cluster, runtime):
    """Bit for bit: the same device (PoCL), 1 compute unit per worker against all of them."""
    pool = bake.run_batch(batch(tmp_path / "pool", SMALL), progress=False, runtime=runtime)
    dask = bake.run_batch(batch(tmp_path / "dask", SMALL), progress=False, cluster=cluster.client)
    assert pool.exit_code == 0 and dask.exit_code == 0, dask.format()
    a, b = outputs(tmp_path / "pool"), outputs(tmp_path / "dask")
    assert len(a) == 6 + 5 and a == b
    assert all(r.host and r.device and r.attempt == 1 for r in dask.results)
    assert dask.cluster == str(cluster.client.scheduler.address) and dask.workers == 2
    assert "jobs/s" in dask.summary() and f"[{dask.results[0].host}, " in dask.results[0].line()


def test_jobs_sharing_a_gbuffer_share_a_task(tmp_path):
    jobs = bake.load_batch(batch(tmp_path, SMALL + """
    [[jobs]]
    kind = "albedo"
    size = [128, 64]
    output = "again.png"
    [[jobs]]
    kind = "albedo"
    size = [128, 64]
    output = "more.png"
    resources = { GPU = 1 }
    """)).jobs
    tasks = [[j.index for j in g] for g in bake_cluster.groups(jobs)]
    # the sphere at 128x64: albedo, normal, height, again (same G-buffer); the GPU one apart
    assert tasks == [[0, 1, 5, 6], [2], [3], [4], [7]]
    many = bake.load_batch(batch(tmp_path / "m", "".join(
        f'[[jobs]]\nkind = "albedo"\nsize = 32\noutput = "a{i}.png"\n' for i in range(6)))).jobs
    assert [len(g) for g in bake_cluster.groups(many)] == [bake_cluster.GROUP_MAX, 2]


def _run_in_thread(**kwargs):
    box = {}
    thread = threading.Thread(target=lambda: box.update(report=bake.run_batch(**kwargs)))
    thread.start()
    return thread, box


def test_worker_killed_inside_a_write(tmp_path, cluster, runtime):
    """SIGKILL while the worker holds the written temporary, before the rename: the job
    runs again elsewhere, the file is whole and equals the thread pool's, nothing partial
    stands at an output path, and the next start sweeps the dead worker's temporary."""
    text = """
        [[jobs]]
        kind = "albedo"
        size = [128, 64]
        noise = { octaves = 4, frequency = 3.0 }
        output = "pausejob.png"
        [[jobs]]
        kind = "noise"
        size = 64
    """
    ref = bake.run_batch(batch(tmp_path / "ref", text), progress=False, runtime=runtime)
    assert ref.exit_code == 0
    path = batch(tmp_path / "dask", text)
    out = tmp_path / "dask" / "pausejob.png"
    thread, box = _run_in_thread(path=path, progress=False, cluster=cluster.client)
    deadline = time.monotonic() + 90
    while not (cluster.marker.is_file() and cluster.marker.read_text()):
        assert time.monotonic() < deadline and thread.is_alive(), "the job never paused"
        time.sleep(0.05)
    pid = int(cluster.marker.read_text())
    assert temporaries(out) and not out.exists(), "paused inside the write, before the rename"
    os.kill(pid, signal.SIGKILL)
    thread.join(120)
    report = box["report"]
    assert report.exit_code == 0, report.format()
    assert out.read_bytes() == (tmp_path / "ref" / "pausejob.png").read_bytes()
    assert read_image(out).shape == (64, 128, 3)
    names = sorted(p.name for p in out.parent.iterdir())
    stale = [p.name for p in temporaries(out)]
    assert len(stale) == 1 and names == sorted(["batch.toml", "noise_fbm_64x64.png",
                                                "pausejob.png"] + stale)
    again = bake.run_batch(path, progress=False, skip_existing=True, cluster=cluster.client)
    assert len(again.skipped) == 2 and temporaries(out) == [], "swept at the next start"


def test_resource_no_worker_has_fails_fast(tmp_path, cluster):
    path = batch(tmp_path, """
        [[jobs]]
        kind = "noise"
        size = 32
        resources = { GPU = 1 }
        [[jobs]]
        kind = "noise"
        size = 48
    """)
    t0 = time.perf_counter()
    report = bake.run_batch(path, progress=False, cluster=cluster.client)
    assert time.perf_counter() - t0 < 30
    assert report.exit_code == 1 and [r.status for r in report.results] == ["failed", "ok"]
    assert "needs resources GPU=1, which no worker of the cluster has" in report.results[0].error
    assert not (tmp_path / "noise_fbm_32x32.png").exists()


def test_skip_up_to_date_rebakes_exactly_the_changed_jobs(tmp_path, cluster):
    text = """
        [[jobs]]
        kind = "noise"
        size = 32
        output = "a.png"
        [[jobs]]
        kind = "noise"
        size = 32
        noise = { frequency = FREQ }
        output = "b.png"
        [[jobs]]
        kind = "envmap"
        size = 8
        layout = "faces"
        output = "c_{face}.png"
    """
    path = batch(tmp_path, text.replace("FREQ", "2.0"))
    first = bake.run_batch(path, progress=False, skip_up_to_date=True, cluster=cluster.client)
    assert [r.status for r in first.results] == ["ok"] * 3
    assert bake_outputs.manifest_path(tmp_path / "c_negz.png").is_file()
    mtimes = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.png")}
    same = bake.run_batch(path, progress=False, skip_up_to_date=True, cluster=cluster.client)
    assert [r.status for r in same.results] == ["skipped"] * 3
    batch(tmp_path, text.replace("FREQ", "3.0"))
    (tmp_path / "c_posy.png").unlink()       # a multi-file job is done only with all files
    changed = bake.run_batch(path, progress=False, skip_up_to_date=True, cluster=cluster.client)
    assert [r.status for r in changed.results] == ["skipped", "ok", "ok"]
    now = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.png")}
    assert now["a.png"] == mtimes["a.png"] and now["b.png"] != mtimes["b.png"]
    # the thread pool reads the same manifests
    pool = bake.run_batch(path, progress=False, skip_up_to_date=True)
    assert [r.status for r in pool.results] == ["skipped"] * 3


def test_path_map_sends_the_workers_paths(tmp_path, cluster):
    path = batch(tmp_path / "client_view", """
        [[jobs]]
        kind = "noise"
        size = 32
        output = "sub/n.png"
    """)
    worker_view = tmp_path / "worker_view"
    report = bake.run_batch(path, progress=False, cluster=cluster.client,
                            path_map=[f"{tmp_path / 'client_view'}={worker_view}"])
    assert report.exit_code == 0, report.format()
    assert (worker_view / "sub" / "n.png").is_file()
    assert not (tmp_path / "client_view" / "sub").exists()


def test_cltex_worker_joins_and_offers_its_resources(tmp_path, cluster):
    address = cluster.client.scheduler.address
    env = dict(os.environ, POCL_CPU_MAX_CU_COUNT="1")
    proc = subprocess.Popen([sys.executable, "-c", "import sys, cli; sys.exit(cli.main())",
                             "worker", address, "--resources", "GPU=1", "--name", "gpu0"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=Path(cli.__file__).parent)
    try:
        cluster.client.wait_for_workers(3, timeout=60)
        path = batch(tmp_path, """
            [[jobs]]
            kind = "noise"
            size = 32
            resources = { GPU = 1 }
        """)
        report = bake.run_batch(path, progress=False, cluster=cluster.client)
        assert report.exit_code == 0, report.format()
    finally:
        proc.send_signal(signal.SIGTERM)
        text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, text
    assert text.startswith("cltex worker: ") and "resources {'GPU': 1.0}" in text, text


def test_a_job_that_kills_its_worker_fails_after_three_deaths(tmp_path, cluster):
    """Last in the file: the cluster's workers die three times (their nannies restart them)."""
    path = batch(tmp_path, """
        [[jobs]]
        kind = "noise"
        size = 32
        output = "killjob.png"
        [[jobs]]
        kind = "noise"
        size = 40
        [[jobs]]
        kind = "albedo"
        size = 32
    """)
    report = bake.run_batch(path, progress=False, cluster=cluster.client)
    assert [r.status for r in report.results] == ["failed", "ok", "ok"], report.format()
    assert report.results[0].error == f"worker died {bake_cluster.DEATHS} times"
    assert report.exit_code == 1 and not (tmp_path / "killjob.png").exists()


def test_cli_local_cluster_lines_and_summary(tmp_path, capsys):
    """`cltex bake --cluster local:1`: a cluster of its own, started and closed; per-job
    lines with host and device, the summary with jobs/s, a failed job's exit status 1."""
    path = batch(tmp_path, """
        [[jobs]]
        kind = "noise"
        size = 24
        [[jobs]]
        kind = "albedo"
        mesh = "missing.obj"
        size = 16
    """)
    assert cli.main(["bake", str(path), "--cluster", "local:1"]) == 1
    out, err = capsys.readouterr()
    ok = [ln for ln in err.splitlines() if " ok " in f" {ln} " and "noise (fbm) 24x24" in ln]
    assert len(ok) == 1 and re.search(r"\(\d+\.\d\d s\) \[[^,\]]+, [^\]]+\]$", ok[0]), err
    assert "failed: jobs[1] albedo (constant) of missing 16x16 -> " in out
    assert "mesh: " in out and "1 baked, 0 skipped, 1 failed in " in out
    assert "(1 worker on local:1, " in out and " jobs/s)" in out, out


# --- without a cluster --------------------------------------------------------------------

@pytest.mark.parametrize("argv, needle", [
    (["--path-map", "relative=/x"], "--path-map: expected FROM=TO with FROM an absolute folder"),
    (["--path-map", "/abs"], "--path-map: expected FROM=TO"),
    (["--cluster", "local:0"], "--cluster: expected local:N (N worker processes"),
    (["--cluster", "lots"], "--cluster: expected local:N"),
    (["--scheduler", "nowhere"], "--cluster: expected local:N"),
    (["--scheduler-file", "missing.json"], "--scheduler-file: expected a Dask scheduler file"),
    (["--retries", "-1"], "retries: expected a count of retries 0..100, got -1"),
])
def test_cli_errors_are_one_line(tmp_path, capsys, argv, needle):
    path = batch(tmp_path, '[[jobs]]\nkind = "noise"\nsize = 8\n')
    assert cli.main(["bake", str(path)] + argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("cltex: error: ") and needle in err and "\n" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["batch.toml"]


@pytest.mark.parametrize("argv, needle", [
    (["--device", "no such device", "worker", "tcp://127.0.0.1:9"], "no such device"),
    (["worker", "127.0.0.1"], "scheduler"),
    (["worker", "tcp://127.0.0.1:9", "--device", "no such device"], "no such device"),
    (["worker", "tcp://127.0.0.1:9", "--resources", "GPU"], "--resources: expected NAME=AMOUNT"),
])
def test_worker_refuses_to_start(capsys, argv, needle):
    assert cli.main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("cltex: error: ") and needle in err and "\n" not in err, err


def test_transient_failures_and_path_maps():
    import pyopencl as cl

    from cltex.errors import KernelBuildError, WriteError

    assert bake.transient(OSError(5, "I/O error")) and bake.transient(WriteError("x: full"))
    assert bake.transient(TimeoutError())
    assert not bake.transient(InputError("batch.toml: jobs[0].size: ..."))
    assert not bake.transient(KernelBuildError("kernels/x.cl: build failed"))
    assert not bake.transient(ValueError("a bug"))
    record = cl._cl._ErrorRecord      # how pyopencl builds the errors it raises
    assert bake.transient(cl.RuntimeError(record("out of resources", -5, "clEnqueueNDRangeKernel")))
    assert not bake.transient(cl.LogicError(record("invalid value", -30, "clSetKernelArg")))
    pairs = bake_outputs.parse_path_map(["/a=/w/a", "/a/b=/x"])
    assert pairs == (("/a/b", "/x"), ("/a", "/w/a"))
    assert bake_outputs._map("/a/b/c.png", pairs) == "/x/c.png"
    assert bake_outputs._map("/a/bc.png", pairs) == "/w/a/bc.png"
    assert bake_outputs._map("/ab/c.png", pairs) == "/ab/c.png"
    with pytest.raises(InputError, match="--path-map"):
        bake_outputs.parse_path_map(["a=b"])


def test_retries_rerun_transient_failures_in_the_thread_pool(tmp_path, monkeypatch):
    """A job whose first write fails with an OSError succeeds on its second attempt with
    --retries 1 and fails without it; a deterministic failure is not retried."""
    from cltex import bake_jobs

    real = bake_jobs.bake_job
    calls = []

    def flaky(job, **kw):
        calls.append(job.index)
        if job.index == 0 and calls.count(0) == 1:
            raise OSError(5, "Input/output error")
        return real(job, **kw)

    monkeypatch.setattr(bake, "bake_job", flaky)
    path = batch(tmp_path, """
        [[jobs]]
        kind = "noise"
        size = 16
        [[jobs]]
        kind = "albedo"
        mesh = "missing.obj"
        size = 16
    """)
    report = bake.run_batch(path, progress=False, retries=1, jobs=1)
    assert [(r.status, r.attempt) for r in report.results] == [("ok", 2), ("failed", 1)]
    assert "attempt 2" in report.results[0].line() and calls.count(1) == 1
    calls.clear()
    (tmp_path / "noise_fbm_16x16.png").unlink()
    report = bake.run_batch(path, progress=False, jobs=1)
    assert report.results[0].status == "failed" and "Input/output error" in report.results[0].error


def test_fsync_flushes_the_file_and_its_folder(tmp_path, monkeypatch):
    from cltex.imageio import write_image

    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: synced.append(os.readlink(f"/proc/self/fd/{fd}"))
                        or real(fd))
    write_image(tmp_path / "a.png", np.zeros((4, 4)))
    assert synced == []
    monkeypatch.setenv("CLTEX_FSYNC", "1")
    write_image(tmp_path / "b.png", np.zeros((4, 4)))
    assert len(synced) == 2 and synced[0].startswith(str(tmp_path / ".b.png."))
    assert synced[1] == str(tmp_path)


def test_the_thread_pool_does_not_import_distributed(tmp_path):
    path = batch(tmp_path, '[[jobs]]\nkind = "noise"\nsize = 8\n')
    code = ("import sys, cli; assert cli.main(['bake', sys.argv[1], '--no-progress']) == 0; "
            "assert 'distributed' not in sys.modules and 'dask' not in sys.modules")
    run = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True,
                         cwd=Path(cli.__file__).parent)
    assert run.returncode == 0, run.stderr


def test_run_group_fsync_is_for_its_own_task_only(monkeypatch):
    """A task of a batch with --fsync sets CLTEX_FSYNC while it runs and puts it back, so a
    long-lived worker does not fsync later batches that did not ask for it."""
    from cltex import bake_cluster

    monkeypatch.delenv("CLTEX_FSYNC", raising=False)
    seen = []
    monkeypatch.setattr(bake_cluster, "_run_group",
                        lambda jobs, digests, retries: seen.append(os.environ.get("CLTEX_FSYNC")) or [])
    assert bake_cluster.run_group([], [], fsync=True) == []
    assert seen == ["1"] and "CLTEX_FSYNC" not in os.environ
    monkeypatch.setenv("CLTEX_FSYNC", "1")
    bake_cluster.run_group([], [], fsync=False)
    assert os.environ["CLTEX_FSYNC"] == "1"
