"""How close the noise kernels run to this CPU's peak: instructions per octave evaluation
against the cycles they take.

For each kernel (3D fBm, noise_at on 1M random float32 points, Perlin's table at 1 lane and
the hash lattice at 16 lanes) it

1. builds the program in a fresh PoCL cache, disassembles PoCL's work-group function
   (objdump) and counts the instructions of the octave loop: the innermost loop, found as
   the backward jump whose body holds the most vector instructions;
2. times ``noise_at`` (CPU seconds of the process, all PoCL threads: robust to other
   load on a shared machine) at 1 and 9 octaves and takes the difference / 8: CPU seconds
   per octave evaluation of 1M points, the per-call host work cancelled out;
3. converts that to cycles per loop iteration at the nominal clock (/proc/cpuinfo) and
   compares it with the issue bound: an AVX-512 core issues at most two 512-bit vector
   instructions per cycle (ports 0 and 5), so an iteration of K vector instructions needs
   at least K / 2 cycles. "of peak" = (K / 2) / measured cycles.

FastNoiseSIMD (if installed) gets the same per-octave CPU time from its own 1- and
9-octave calls (16 points per AVX-512 iteration as well).

    python bench/noise_bound.py
"""

from __future__ import annotations

import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

N = 1 << 20


def clock_hz() -> float:
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("cpu MHz"):
                return float(line.split(":")[1]) * 1e6
    return float("nan")


def cpu_seconds(fn, repeats=11) -> float:
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        ts.append(time.process_time() - t0)
    return statistics.median(ts)


def loop_instructions(so_path: str) -> int:
    """Vector instructions of the innermost loop with real work (over 40 of them): the
    octave loop where the octave count is an argument, the work-item loop (all octaves
    unrolled) where it is built in."""
    text = subprocess.run(["objdump", "-d", "--no-show-raw-insn", so_path],
                          capture_output=True, text=True, check=True).stdout
    lines = [ln for ln in text.splitlines() if re.match(r"\s+[0-9a-f]+:\t", ln)]
    addr = [int(ln.split(":")[0], 16) for ln in lines]
    best = None
    for i, ln in enumerate(lines):
        m = re.search(r"\tj\w+\s+([0-9a-f]+) <", ln)
        if not m:
            continue
        target = int(m.group(1), 16)
        if target >= addr[i]:
            continue
        body = [x for a, x in zip(addr, lines) if target <= a <= addr[i]]
        vec = sum(1 for x in body if re.search(r"\tv\w+", x))
        if vec > 40 and (best is None or vec < best):
            best = vec
    return best or 0


MEASURE = r"""
import sys, time, statistics, numpy as np, cltex
from cltex.noise import noise_lanes
N, lattice, octaves = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
pts = np.random.default_rng(0).uniform(0, 64, (N, 3)).astype(np.float32)
noise = cltex.Noise(octaves=octaves, lattice=lattice)
run = lambda: cltex.noise_at(pts, noise)
run(); ts = []
for _ in range(11):
    t0 = time.process_time(); run(); ts.append(time.process_time() - t0)
print(statistics.median(ts), noise_lanes(noise))
"""


def kernel_case(lattice: str) -> dict:
    per, vec = {}, {}
    for octaves in (1, 9):
        with tempfile.TemporaryDirectory(prefix="cltex-bound-") as tmp:
            env = dict(os.environ, POCL_CACHE_DIR=tmp + "/pocl", CLTEX_CACHE_DIR=tmp + "/cltex")
            out = subprocess.run([sys.executable, "-c", MEASURE, str(N), lattice, str(octaves)],
                                 env=env, capture_output=True, text=True, check=True)
            secs, lanes = out.stdout.split()[-2:]
            per[octaves] = float(secs)
            sos = [os.path.join(d, f) for d, _, fs in os.walk(tmp + "/pocl") for f in fs
                   if f == "noise_points.so" and "smallgrid" not in d]
            vec[octaves] = loop_instructions(sos[0]) if sos else 0
    # one octave per iteration (a loop over octaves), or all unrolled in the work-item loop
    per_octave = vec[9] if vec[9] == vec[1] else (vec[9] - vec[1]) / 8
    return {"octave_s": (per[9] - per[1]) / 8, "lanes": int(lanes), "vec": per_octave}


def fns_case() -> dict | None:
    try:
        import pyfastnoisesimd as fns
    except ImportError:
        return None
    pts = np.random.default_rng(0).uniform(0, 64, (N, 3)).astype(np.float32)
    coords = fns.empty_coords(N)
    coords[:] = pts.T
    per = {}
    for octaves in (1, 9):
        f = fns.Noise(numWorkers=os.cpu_count() or 1)
        f.noiseType = fns.NoiseType.PerlinFractal
        f.fractal.octaves = octaves
        f.frequency = 1.0
        per[octaves] = cpu_seconds(lambda: f.genFromCoords(coords))
    return {"octave_s": (per[9] - per[1]) / 8, "lanes": 16, "vec": None}


def main() -> int:
    hz = clock_hz()
    print(f"clock {hz / 1e9:.2f} GHz (nominal, /proc/cpuinfo); {N} random float32 points, 3D fBm; "
          "CPU time of all threads; bound: 2 vector instructions per cycle per core")
    print(f"{'kernel':28s} {'lanes':>5s} {'CPU ns/octave-point':>20s} {'cycles/16 octaves':>17s} "
          f"{'vector instr/16':>18s} {'bound cycles':>13s} {'of peak':>8s} "
          f"{'M octave evaluations/s (2 cores)':>34s}")
    rows = [("cltex perlin (table)", kernel_case("perlin")), ("cltex hash", kernel_case("hash")),
            ("FastNoiseSIMD", fns_case())]
    for name, r in rows:
        if r is None:
            print(f"{name:28s} not installed (../shared/peers/setup.sh)")
            continue
        ns = r["octave_s"] / N * 1e9
        cycles = r["octave_s"] / N * 16 * hz      # per 16 points: one 512-bit iteration
        rate = 2 * N / r["octave_s"] / 1e6     # two cores busy
        if r["vec"]:
            bound = r["vec"] / 2
            print(f"{name:28s} {r['lanes']:5d} {ns:20.2f} {cycles:17.1f} {r['vec']:18.0f} "
                  f"{bound:13.1f} {bound / cycles:8.2f} {rate:34.0f}")
        else:
            print(f"{name:28s} {r['lanes']:5d} {ns:20.2f} {cycles:17.1f} {'(not ours)':>18s} "
                  f"{'':13s} {'':8s} {rate:34.0f}")
    print("lanes 1 (PoCL's loop vectoriser) packs 16 work-items per iteration at 512 bits "
          "(the cycles column assumes 16 points per iteration for every kernel)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
