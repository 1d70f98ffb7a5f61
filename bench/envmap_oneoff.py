"""One-off and repeated environment-map API calls against py360convert, in one process
(issue 12, item 3): the contenders alternate within each round, so a burst of load from
the machine's other tenants hits all of them; medians of the rounds.

    python bench/envmap_oneoff.py [ROUNDS] [--pair]   (default 11 rounds)

--pair: only the one-off call and c2e, alternating (a user's loop of one-off conversions:
each round's cube dies before the next is made, so its memory is reused).

Cases, 6 x 512^2 RGB float32 faces made on the host (not timed), a 2048 x 1024 lat-long:
  first      envmap.to_latlong(envmap.from_faces(faces), 1024) as the process's first
             cltex call (runtime, programs, tables), and c2e's first call (its maps)
  one-off    the same with new faces every call (nothing of them pre-built)
  from_faces envmap.from_faces(new faces) alone (its part of one-off)
  kept       to_latlong of one EnvMap kept across calls
  c2e        py360convert.c2e(list(faces), 1024, 2048, "bilinear", "list"), new faces
  sample     envmap.sample of 1M and 2M random float32 directions: "kept" on one EnvMap,
             "fresh" with from_faces(new faces) in the timed call

CLTEX_BENCH_KERNELS=DIR reads the kernels from DIR: for an A/B of another tree
(``PYTHONPATH=TREE``), since the editable install maps cltex.kernels to its own tree.
"""

import os
import sys
import time
from pathlib import Path

import numpy as np

if os.environ.get("CLTEX_BENCH_KERNELS"):
    import cltex.runtime

    cltex.runtime.kernel_dir = lambda: Path(os.environ["CLTEX_BENCH_KERNELS"])

import py360convert

from cltex import envmap

ARGS = [a for a in sys.argv[1:] if a != "--pair"]
ROUNDS = int(ARGS[0]) if ARGS else 11
PAIR = "--pair" in sys.argv
RNG = np.random.default_rng(0)
N, H = 512, 1024


def faces():
    return RNG.random((6, N, N, 3), dtype=np.float32)


def timed(call):
    t = time.perf_counter()
    call()
    return time.perf_counter() - t


def c2e(f):
    return py360convert.c2e(list(f), H, 2 * H, mode="bilinear", cube_format="list")


def main():
    f = faces()
    first = timed(lambda: envmap.to_latlong(envmap.from_faces(f), H))
    c2e_first = timed(lambda: c2e(f))
    kept = envmap.from_faces(faces())
    dirs = {m: RNG.normal(size=(m, 3)).astype(np.float32) for m in (1 << 20, 1 << 21)}
    for d in dirs.values():
        envmap.sample(kept, d)
    envmap.to_latlong(kept, H)
    cases = {
        "one-off": lambda f: envmap.to_latlong(envmap.from_faces(f), H),
        "from_faces": envmap.from_faces,
        "kept": lambda f: envmap.to_latlong(kept, H),
        "c2e": c2e,
        "sample 1M kept": lambda f: envmap.sample(kept, dirs[1 << 20]),
        "sample 1M fresh": lambda f: envmap.sample(envmap.from_faces(f), dirs[1 << 20]),
        "sample 2M kept": lambda f: envmap.sample(kept, dirs[1 << 21]),
        "sample 2M fresh": lambda f: envmap.sample(envmap.from_faces(f), dirs[1 << 21]),
    }
    if PAIR:
        cases = {k: cases[k] for k in ("one-off", "c2e")}
    times = {k: [] for k in cases}
    for _ in range(ROUNDS):
        for name, case in cases.items():
            f = faces()
            times[name].append(timed(lambda: case(f)))
    med = {k: 1e3 * float(np.median(v)) for k, v in times.items()}
    print(f"numpy {np.__version__}, py360convert {getattr(py360convert, '__version__', '?')}, "
          f"{ROUNDS} rounds, load {os.getloadavg()[0]:.2f}")
    print(f"first call after import: ours {1e3 * first:.1f} ms, c2e {1e3 * c2e_first:.1f} ms "
          f"(c2e / ours {c2e_first / first:.2f}x)")
    for name, ms in med.items():
        ratio = f"  c2e / it {med['c2e'] / ms:.2f}x" if name != "c2e" else ""
        print(f"{name:16s} {ms:8.2f} ms{ratio}")


if __name__ == "__main__":
    main()
