"""cltex's noise, bump and envmap kernels on every OpenCL CPU implementation a user may have.

Each implementation runs in its own worker process with its own environment (loader
variables, CLTEX_DEVICE, a fresh empty cache folder: the first call of each job includes
its compile). The parent interleaves rounds: every job once per round on every
implementation, one process at a time (the machine has few cores), so each figure pairs
with the PoCL wheel's figure of the same round. Reported per job and implementation:

  first   the first call in a fresh process with empty cltex / PoCL / Mesa caches (ms)
  warm    median over rounds of the repeated call, wall and CPU time (process_time of the
          worker, all its threads: the device's threads run in-process)
  rate    M points/s from the warm wall median (points: noise points or pixels, normal-map
          texels, envmap directions)
  ratio   median over rounds of (this implementation's wall time / the wheel's) in the same
          round (> 1: slower than the wheel), with the CPU-time ratio beside it
  diff    max |result - the wheel's result| / max |the wheel's result|, first calls

Jobs (float32 throughout):
  noise_at  1M random 3D points in [0, 64)^3, fBm, 8 octaves, Noise(octaves=8) (Perlin's
            table) and Noise(octaves=8, lattice="hash"), each with CLTEX_NOISE_LANES = 1 and
            16 (the default: 1 for Perlin's table, 16 for the hash lattice on a CPU)
  image     noise_image(Noise(octaves=8), 1024, band_limit=False) (2D), default lanes
  normal    bump.normal_map of a 2048 x 2048 float32 height (default scheme and wrap)
  envmap    envmap.sample of 1M random directions on procedural("sky", 256) (a cube,
            seamless filter), the same EnvMap kept across calls

Implementations (a missing one is reported and left out):
  wheel     the pip PoCL wheel (pocl-binary-distribution), this venv, no loader variables
  debian    Debian's pocl-opencl-icd:  OCL_ICD_VENDORS=/opt/cltex-icds/pocl-debian
  intel     Intel's CPU runtime (pip intel-opencl-rt) in its own venv (--intel-python),
            OCL_ICD_VENDORS=/opt/cltex-icds/intel (a .icd naming that venv's libintelocl.so:
            the wheel's own etc/OpenCL/vendors/intel-cpu.icd holds a conda placeholder path)
  rusticl   Mesa's rusticl on llvmpipe (mesa-opencl-icd): OCL_ICD_VENDORS=/opt/cltex-icds/rusticl,
            RUSTICL_ENABLE=llvmpipe

No .icd file is registered in /etc/OpenCL/vendors: each folder above holds one copied .icd,
so other processes on the machine keep their default device. pyopencl's bundled ocl-icd
loader honours OCL_ICD_VENDORS (a folder) and still adds the wheel's PoCL, so CLTEX_DEVICE
picks the implementation by a name substring.

    python bench/devices.py                       # all, 7 rounds
    python bench/devices.py --quick               # 3 rounds
    python bench/devices.py --only wheel,debian --rounds 5
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ICDS = Path("/opt/cltex-icds")
N_POINTS = 1 << 20
IMAGE = 1024
HEIGHT = 2048
ENV_SIZE = 256

# (job id, label, points per call); noise jobs carry (lattice, lanes or None = default)
JOBS = [
    ("perlin_l1", "noise_at Perlin table, lanes 1 (default)", N_POINTS),
    ("perlin_l16", "noise_at Perlin table, lanes 16", N_POINTS),
    ("hash_l1", "noise_at hash lattice, lanes 1", N_POINTS),
    ("hash_l16", "noise_at hash lattice, lanes 16 (default)", N_POINTS),
    ("image", "noise_image Perlin 1024^2 2D, default lanes", IMAGE * IMAGE),
    ("normal", "bump.normal_map 2048^2", HEIGHT * HEIGHT),
    ("envmap", "envmap.sample 1M dirs, sky cube 256", N_POINTS),
]


def implementations(intel_python: str) -> dict:
    """name -> (python, extra environment, CLTEX_DEVICE, why missing or None)."""
    me = sys.executable
    impls = {
        "wheel": (me, {}, "pthread-Intel", None),
        "debian": (me, {"OCL_ICD_VENDORS": str(ICDS / "pocl-debian")}, "skylake",
                   None if (ICDS / "pocl-debian").is_dir() else f"{ICDS}/pocl-debian missing"),
        "intel": (intel_python, {"OCL_ICD_VENDORS": str(ICDS / "intel")}, "Intel(R) Xeon",
                  None if (ICDS / "intel").is_dir() and Path(intel_python).exists()
                  else f"{ICDS}/intel or {intel_python} missing"),
        "rusticl": (me, {"OCL_ICD_VENDORS": str(ICDS / "rusticl"), "RUSTICL_ENABLE": "llvmpipe"},
                    "llvmpipe",
                    None if (ICDS / "rusticl").is_dir() else f"{ICDS}/rusticl missing"),
    }
    return impls


# Worker ------------------------------------------------------------------------------------
def worker(outdir: str) -> None:
    """Read job ids on stdin, run each once, answer one JSON line per job on stdout."""
    import numpy as np

    import cltex
    from cltex import bump, envmap
    from cltex.runtime import default_runtime

    rt = default_runtime()
    dev = rt.device
    info = {"device": dev.name.strip(), "platform": dev.platform.name.strip(),
            "platform_version": dev.platform.version.strip(),
            "driver": dev.driver_version.strip(), "units": dev.max_compute_units,
            "max_wg": dev.max_work_group_size}
    print(json.dumps(info), flush=True)

    rng = np.random.default_rng(1)
    pts = (rng.random((N_POINTS, 3)) * 64).astype(np.float32)
    height = rng.random((HEIGHT, HEIGHT)).astype(np.float32) * np.float32(0.01)
    dirs = rng.standard_normal((N_POINTS, 3)).astype(np.float32)
    env = envmap.procedural("sky", ENV_SIZE)
    perlin = cltex.Noise(octaves=8)
    hashed = cltex.Noise(octaves=8, lattice="hash")

    def lanes(value):
        if value is None:
            os.environ.pop("CLTEX_NOISE_LANES", None)
        else:
            os.environ["CLTEX_NOISE_LANES"] = str(value)

    def run(job):
        if job == "image":
            lanes(None)
            return cltex.noise_image(perlin, IMAGE, band_limit=False)
        if job == "normal":
            return bump.normal_map(height)
        if job == "envmap":
            return envmap.sample(env, dirs)
        lattice, count = job.split("_l")
        lanes(int(count))
        return cltex.noise_at(pts, perlin if lattice == "perlin" else hashed)

    seen = set()
    for line in sys.stdin:
        job = line.strip()
        if not job:
            continue
        try:
            w0, c0 = time.perf_counter(), time.process_time()
            out = run(job)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            answer = {"job": job, "wall": wall, "cpu": cpu}
            if job not in seen:
                seen.add(job)
                np.save(os.path.join(outdir, job + ".npy"), np.asarray(out))
        except Exception as exc:  # a build failure is a finding: report its first line
            text = str(exc).strip().splitlines()
            answer = {"job": job, "error": f"{type(exc).__name__}: {text[0] if text else ''}"}
        print(json.dumps(answer), flush=True)


# Parent ------------------------------------------------------------------------------------
class Worker:
    def __init__(self, name, python, extra, device, root):
        self.name = name
        self.out = Path(root) / name
        cache = Path(root) / (name + "-cache")
        self.out.mkdir()
        cache.mkdir()
        env = {k: v for k, v in os.environ.items()
               if not k.startswith(("OCL_ICD", "CLTEX_", "PYOPENCL_CTX", "POCL_", "RUSTICL"))}
        env.update(extra)
        env.update({"CLTEX_DEVICE": device, "CLTEX_CACHE_DIR": str(cache / "cltex"),
                    "POCL_CACHE_DIR": str(cache / "pocl"), "XDG_CACHE_HOME": str(cache),
                    "MESA_SHADER_CACHE_DIR": str(cache / "mesa"), "PYTHONWARNINGS": "ignore"})
        self.proc = subprocess.Popen([python, __file__, "--worker", str(self.out)], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     cwd=str(HERE.parent))
        first = self.proc.stdout.readline()
        if not first:
            self.proc.wait()
            raise RuntimeError(f"{name}: worker exited ({self.proc.returncode}) before its device")
        self.info = json.loads(first)

    def ask(self, job):
        self.proc.stdin.write(job + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            return {"job": job, "error": f"worker exited ({self.proc.poll()})"}
        return json.loads(line)

    def close(self):
        if self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(timeout=60)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="3 rounds")
    ap.add_argument("--only", default="", help="comma-separated implementations")
    ap.add_argument("--jobs", default="", help="comma-separated job ids")
    ap.add_argument("--intel-python", default="/work/ocl-venv-intel/bin/python")
    ap.add_argument("--json", help="write the raw figures here")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.worker)
        return
    import numpy as np

    rounds = 3 if args.quick else args.rounds
    impls = implementations(args.intel_python)
    names = [n for n in (args.only.split(",") if args.only else impls) if n]
    jobs = [j for j in JOBS if not args.jobs or j[0] in args.jobs.split(",")]
    root = tempfile.mkdtemp(prefix="cltex-devices-")
    workers, missing = {}, {}
    try:
        for name in names:
            python, extra, device, why = impls[name]
            if why:
                missing[name] = why
                continue
            try:
                workers[name] = Worker(name, python, extra, device, root)
            except Exception as exc:
                missing[name] = str(exc)
        for name, w in workers.items():
            print(f"{name:8s} {w.info['device']} | {w.info['platform_version']} | driver "
                  f"{w.info['driver']} | {w.info['units']} compute units", flush=True)
        for name, why in missing.items():
            print(f"{name:8s} left out: {why}")
        res = {n: {j[0]: {"wall": [], "cpu": [], "error": None} for j in jobs} for n in workers}
        # round 0 is the first call (cold caches); rounds 1..R the warm ones
        for r in range(rounds + 1):
            for job, _, _ in jobs:
                for name, w in workers.items():
                    rec = res[name][job]
                    if rec["error"]:
                        continue
                    ans = w.ask(job)
                    if "error" in ans:
                        rec["error"] = ans["error"]
                        continue
                    if r == 0:
                        rec["first"] = ans["wall"]
                    else:
                        rec["wall"].append(ans["wall"])
                        rec["cpu"].append(ans["cpu"])
            print(f"round {r}/{rounds} done", file=sys.stderr, flush=True)
    finally:
        for w in workers.values():
            w.close()

    def diff(name, job):
        a, b = Path(root) / name / f"{job}.npy", Path(root) / "wheel" / f"{job}.npy"
        if name == "wheel" or not (a.exists() and b.exists()):
            return ""
        x, y = np.load(a), np.load(b)
        if x.shape != y.shape:
            return "shape"
        return f"{float(np.max(np.abs(x.astype(np.float64) - y)) / max(np.max(np.abs(y)), 1e-30)):.1e}"

    base = "wheel" if "wheel" in workers else None
    print(f"\n{rounds} warm rounds, medians; ratio = median per-round time / the wheel's "
          "(> 1: slower), wall (cpu)")
    print("| job | impl | first ms | warm ms | CPU ms | M points/s | ratio wall (cpu) | rel. diff vs wheel |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for job, label, count in jobs:
        for name in workers:
            rec = res[name][job]
            if rec["error"]:
                print(f"| {label} | {name} | failed: {rec['error']} | | | | | |")
                continue
            wall, cpu = statistics.median(rec["wall"]), statistics.median(rec["cpu"])
            ratio = ""
            if base and name != base and not res[base][job]["error"]:
                bw, bc = res[base][job]["wall"], res[base][job]["cpu"]
                rw = statistics.median(a / b for a, b in zip(rec["wall"], bw))
                rc = statistics.median(a / b for a, b in zip(rec["cpu"], bc))
                ratio = f"{rw:.2f} ({rc:.2f})"
            print(f"| {label} | {name} | {rec['first'] * 1e3:.0f} | {wall * 1e3:.1f} | "
                  f"{cpu * 1e3:.1f} | {count / wall / 1e6:.1f} | {ratio} | {diff(name, job)} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"info": {n: w.info for n, w in workers.items()},
                                               "missing": missing, "results": res}, indent=1))
    shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
