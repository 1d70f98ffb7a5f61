"""Batches in the thread pool against a Dask LocalCluster (cltex.bake_cluster).

    python bench/distributed.py [--rounds 3] [--out bench/distributed.json]

One batch of 32 jobs (8 uv G-buffers: sphere, torus, box, cylinder at 512x256 and 384x192,
each baked as albedo, normal and height; 8 noise images of 256x256) in five set-ups:
thread pool with 1 and 2 workers (``run_batch(jobs=N)``), LocalCluster 1x1, 1x2 (one worker
process, two threads) and 2x1 (two processes of one thread); PoCL capped to 1 compute unit
per cluster worker process (``POCL_CPU_MAX_CU_COUNT=1``; the thread pool's process has both
cores). Each set-up runs in a fresh process, all of them in turn per round (alternated, the
machine is shared and noisy), and reports:

  start   the LocalCluster's start (scheduler, worker processes spawned, client) - cluster only
  first   the first batch: worker imports, OpenCL runtime and program loads from the warm
          kernel cache, meshes; for the thread pool the first call after import
  steady  the median of two more runs of the same batch (new output folders)

and a per-task overhead: 200 no-op tasks on the 2x1 cluster, submitted at once and
gathered (scheduler and transport round trip per task), against the time per job.
Jobs/s = 32 / steady; scaling efficiency = (jobs/s) / (workers x jobs/s of 1 worker).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# this file's folder is sys.path[0] when run as a script, and this file is named
# distributed.py: without this, `import distributed` would import it
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
MODES = ["pool1", "pool1cu1", "pool2", "dask1x1", "dask1x2", "dask2x1"]
# dask1x1trim: a LocalCluster made as Dask makes it, with its nannies' MALLOC_TRIM_THRESHOLD_
# (which bake_cluster.local_cluster unsets): `--modes dask1x1 dask1x1trim`
EXTRA_MODES = ["dask1x1trim"]


def batch_text() -> str:
    jobs = []
    for mesh in ("sphere", "torus", "box", "cylinder"):
        for w, h in ((512, 256), (384, 192)):
            for kind, extra in (("albedo", 'noise = { octaves = 4, frequency = 3.0 }'),
                                ("normal", 'noise = { octaves = 3, frequency = 8.0 }\nstrength = 0.03'),
                                ("height", 'noise = { octaves = 3, frequency = 8.0 }')):
                jobs.append(f'[[jobs]]\nkind = "{kind}"\nmesh = "{mesh}"\nsize = [{w}, {h}]\n'
                            f'{extra}\noutput = "{mesh}_{kind}_{w}.png"\n')
    for i, pattern in enumerate(("fbm", "turbulence", "ridged", "marble") * 2):
        jobs.append(f'[[jobs]]\nkind = "noise"\nsize = 256\nnoise = {{ pattern = "{pattern}", '
                    f'octaves = 5, frequency = {1.0 + i} }}\noutput = "noise_{i}.png"\n')
    assert len(jobs) == 32
    return "\n".join(jobs)


def _noop(x):
    return x


def one(mode: str, folder: Path) -> dict:
    """(In a fresh process.) Time one set-up: start, first batch, two steady batches."""
    t_import = time.perf_counter()
    from cltex import bake

    out: dict = {"mode": mode, "import": time.perf_counter() - t_import}
    text = batch_text()

    def run(i, **kw):
        sub = folder / f"run{i}"
        sub.mkdir()
        (sub / "b.toml").write_text(text)
        t0 = time.perf_counter()
        report = bake.run_batch(sub / "b.toml", progress=False, **kw)
        dt = time.perf_counter() - t0
        assert report.exit_code == 0, report.format()
        out.setdefault("bytes", sum(p.stat().st_size for p in sub.glob("*.png")))
        return dt

    if mode.startswith("pool"):
        n = int(mode[4:5])
        times = [run(i, jobs=n) for i in range(3)]
        out["workers"] = n
    else:
        import distributed

        from cltex import bake_cluster

        procs, threads = (int(x) for x in mode[4:7].split("x"))
        t0 = time.perf_counter()
        options = dict(threads_per_worker=threads, env={"POCL_CPU_MAX_CU_COUNT": "1"},
                       local_directory=str(folder / "scratch"))
        if mode.endswith("trim"):
            import dask

            with dask.config.set({"distributed.scheduler.allowed-failures": 2}):
                lc = distributed.LocalCluster(n_workers=procs, processes=True, host="127.0.0.1",
                                              dashboard_address=None, **options)
        else:
            lc = bake_cluster.local_cluster(procs, **options)
        client = distributed.Client(lc)
        out["start"] = time.perf_counter() - t0
        times = [run(i, cluster=client) for i in range(3)]
        out["workers"] = procs * threads
        if mode == "dask2x1":
            client.gather(client.map(_noop, range(20), pure=False))     # warm
            t0 = time.perf_counter()
            client.gather(client.map(_noop, range(200), pure=False))
            out["noop_task"] = (time.perf_counter() - t0) / 200
        client.close()
        lc.close()
    out["first"], out["steady"] = times[0], statistics.median(times[1:])
    return out


def write_rate(total: int, files: int = 32) -> tuple:
    """MB/s writing ``files`` files of ``total`` bytes together beside each other in a
    temporary folder here, renamed into place as cltex does: plain and fsynced."""
    data = os.urandom(total // files)
    rates = []
    with tempfile.TemporaryDirectory(dir=ROOT / "bench") as tmp:
        for sync in (False, True):
            t0 = time.perf_counter()
            for i in range(files):
                part = Path(tmp) / f".f{sync}{i}.tmp"
                with open(part, "wb") as f:
                    f.write(data)
                    if sync:
                        f.flush()
                        os.fsync(f.fileno())
                os.replace(part, Path(tmp) / f"f{sync}{i}.png")
            rates.append(len(data) * files / (time.perf_counter() - t0) / 1e6)
    return tuple(rates)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench" / "distributed.json"))
    ap.add_argument("--modes", nargs="+", choices=MODES + EXTRA_MODES, default=MODES)
    ap.add_argument("--one", choices=MODES + EXTRA_MODES, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        with tempfile.TemporaryDirectory() as tmp:
            print(json.dumps(one(args.one, Path(tmp))))
        return 0
    modes = args.modes
    rows: dict = {m: [] for m in modes}
    for r in range(args.rounds):
        for mode in (modes if r % 2 == 0 else modes[::-1]):
            env = dict(os.environ)
            if mode.endswith("cu1"):                   # the thread pool as one worker sees PoCL
                env["POCL_CPU_MAX_CU_COUNT"] = "1"
            res = subprocess.run([sys.executable, __file__, "--one", mode], capture_output=True,
                                 text=True, cwd=ROOT, env=env)
            if res.returncode:
                sys.exit(f"{mode}: {res.stderr[-2000:]}")
            rows[mode].append(json.loads(res.stdout.strip().splitlines()[-1]))
            print(f"round {r + 1} {mode}: {rows[mode][-1]}", file=sys.stderr)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    med = {m: {k: statistics.median(x[k] for x in v) for k in v[0] if k != "mode"}
           for m, v in rows.items()}
    if set(modes) != set(MODES):
        for m in modes:
            print(f"{m}: " + ", ".join(f"{k} {v:.2f}" for k, v in med[m].items()))
        return 0
    base = 32 / med["pool1"]["steady"]
    cbase = 32 / med["dask1x1"]["steady"]
    print(f"32 jobs, {med['pool1']['bytes'] / 1e6:.1f} MB of PNG per batch; medians of "
          f"{args.rounds} rounds (steady: median of runs 2-3 in each process)\n")
    print("| set-up | workers | start s | first batch s | steady s | jobs/s | efficiency "
          "vs pool 1 | vs cluster 1x1 |")
    print("|---|---|---|---|---|---|---|---|")
    for m in modes:
        v = med[m]
        rate = 32 / v["steady"]
        start = f"{v['start']:.2f}" if "start" in v else "-"
        print(f"| {m} | {v['workers']:.0f} | {start} | {v['first']:.2f} | {v['steady']:.2f} | "
              f"{rate:.2f} | {rate / (v['workers'] * base):.2f} | "
              f"{rate / (v['workers'] * cbase):.2f} |")
    per_job = med["pool1"]["steady"] / 32
    print(f"\nper job (pool 1, steady): {per_job * 1e3:.0f} ms; per no-op task on the 2x1 "
          f"cluster: {med['dask2x1']['noop_task'] * 1e3:.2f} ms; cluster 1x1 minus pool 1 "
          f"per job: {(med['dask1x1']['steady'] - med['pool1']['steady']) / 32 * 1e3:.0f} ms, "
          f"minus pool 1 at 1 compute unit: "
          f"{(med['dask1x1']['steady'] - med['pool1cu1']['steady']) / 32 * 1e3:.0f} ms")
    plain, synced = write_rate(int(med["pool1"]["bytes"]))
    print(f"local disk, 32 files of the batch's mean size: {plain:.0f} MB/s written and "
          f"renamed, {synced:.0f} MB/s with fsync")
    return 0


if __name__ == "__main__":
    sys.exit(main())
