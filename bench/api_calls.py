"""The public API as a program calls it: host NumPy arrays in, host NumPy arrays out, for
each function beside the peer call a user would write instead (issue 12, item 1).

    PYTHONPATH=CHECKOUT /work/peers-venv/bin/python bench/api_calls.py [--runs N] [--only a,b]

Two cases per call, both reported:
  one-off   a fresh interpreter: import, make the inputs, time the first call (kernel
            programs come from the warm on-disk caches; tables, EnvMaps, buffers are not
            pre-built). The median over --oneoff fresh processes.
  repeated  the same call again in one process with new inputs each time (the same sizes),
            after one warm-up call: the median of --runs calls.
Peers (same interpreter; left off with a note when not importable): FastNoiseSIMD for the
noise calls (both cores, its Perlin fBm: the same work, not the same function), NumPy float32
central differences for the normal map, py360convert for the cube <-> lat-long conversions.
"""
import argparse
import json
import statistics
import subprocess
import sys
import time

import numpy as np

N_POINTS = 1 << 20


def inputs(case: str, seed: int):
    r = np.random.default_rng(seed)
    if case.startswith("noise_at"):
        return r.uniform(0, 64, (N_POINTS, 3)).astype(np.float32)
    if case == "normal_map":
        return r.random((2048, 2048), dtype=np.float32)
    if case == "cube_to_latlong":
        return r.random((6, 512, 512, 3), dtype=np.float32)
    if case == "latlong_to_cube":
        return r.random((1024, 2048, 3), dtype=np.float32)
    if case == "sample":
        return r.random((6, 512, 512, 3), dtype=np.float32), r.normal(size=(N_POINTS, 3)).astype(np.float32)
    return None


def cltex_call(case: str):
    import cltex
    from cltex import bump, envmap
    if case == "noise_at_hash":
        n = cltex.Noise(octaves=8, lattice="hash")
        return lambda x: cltex.noise_at(x, n)
    if case == "noise_at_perlin":
        n = cltex.Noise(octaves=8)
        return lambda x: cltex.noise_at(x, n)
    if case == "noise_image":
        n = cltex.Noise(octaves=8)
        return lambda x: cltex.noise_image(n, 1024, z=0.5, band_limit=False)
    if case == "normal_map":
        return bump.normal_map
    if case == "cube_to_latlong":
        return lambda f: envmap.to_latlong(envmap.from_faces(f), 1024)
    if case == "latlong_to_cube":
        return lambda e: envmap.to_cube(envmap.from_image(e, "latlong"), 512)
    if case == "sample":
        return lambda fd: envmap.sample(envmap.from_faces(fd[0]), fd[1])
    raise KeyError(case)


def peer_call(case: str):
    """The peer's call, or a string saying why there is none."""
    try:
        if case.startswith("noise"):
            import pyfastnoisesimd as fns
            f = fns.Noise(numWorkers=fns.num_virtual_cores())
            f.noiseType = fns.NoiseType.PerlinFractal
            f.fractal.fractalType = fns.FractalType.FBM
            f.fractal.octaves = 8
            f.frequency = 1.0
            if case == "noise_image":
                f.frequency = 8.0 / 1024
                return lambda x: f.genAsGrid(shape=[1, 1024, 1024], start=[512, 0, 0])

            def at(x):
                c = fns.empty_coords(len(x))
                c[:, :] = x.T
                return f.genFromCoords(c)
            return at
        if case == "normal_map":
            def nm(h):
                dx = (np.roll(h, -1, 1) - np.roll(h, 1, 1)) * np.float32(0.5 * h.shape[1] * 0.01)
                dy = (np.roll(h, 1, 0) - np.roll(h, -1, 0)) * np.float32(0.5 * h.shape[0] * 0.01)
                n = np.stack([-dx, -dy, np.ones_like(h)], -1)
                n /= np.linalg.norm(n, axis=-1, keepdims=True)
                return n * np.float32(0.5) + np.float32(0.5)
            return nm
        if case in ("cube_to_latlong", "latlong_to_cube"):
            import py360convert
            if case == "cube_to_latlong":
                return lambda f: py360convert.c2e(list(f), 1024, 2048, mode="bilinear", cube_format="list")
            return lambda e: py360convert.e2c(e, 512, mode="bilinear", cube_format="list")
    except ImportError as e:
        return f"not installed ({e.name})"
    return "no peer"


CASES = ("noise_at_hash", "noise_at_perlin", "noise_image", "normal_map", "cube_to_latlong",
         "latlong_to_cube", "sample")


def oneoff_child(case: str, side: str) -> None:
    t0 = time.perf_counter()
    fn = cltex_call(case) if side == "cltex" else peer_call(case)
    t1 = time.perf_counter()
    x = inputs(case, 1)
    t2 = time.perf_counter()
    fn(x)
    t3 = time.perf_counter()
    print(json.dumps({"import_s": t1 - t0, "first_s": t3 - t2}))


def repeated(fn, case: str, runs: int) -> float:
    xs = [inputs(case, 10 + i) for i in range(runs + 1)]
    fn(xs[0])
    ts = []
    for x in xs[1:]:
        t = time.perf_counter()
        fn(x)
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--oneoff", type=int, default=3, help="fresh processes per one-off figure")
    ap.add_argument("--only", default="")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        oneoff_child(*a.child)
        return 0
    cases = [c for c in CASES if not a.only or c in a.only.split(",")]
    print("| call (host arrays in and out) | cltex one-off | peer one-off | ratio | "
          "cltex repeated | peer repeated | ratio |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for case in cases:
        peer = peer_call(case)
        sides = ["cltex"] + ([] if isinstance(peer, str) else ["peer"])
        one, rep = {}, {}
        for _ in range(a.oneoff):          # interleaved fresh processes
            for side in sides:
                out = subprocess.run([sys.executable, __file__, "--child", case, side],
                                     capture_output=True, text=True, check=True).stdout
                one.setdefault(side, []).append(json.loads(out.splitlines()[-1])["first_s"])
        for side in sides:
            rep[side] = repeated(cltex_call(case) if side == "cltex" else peer, case, a.runs)
        one = {k: statistics.median(v) for k, v in one.items()}

        def ms(d, k):
            return f"{1e3 * d[k]:.1f} ms" if k in d else (peer if k == "peer" else "-")

        def ratio(d):
            return f"{d['peer'] / d['cltex']:.2f}x" if "peer" in d else "-"
        print(f"| {case} | {ms(one, 'cltex')} | {ms(one, 'peer')} | {ratio(one)} | "
              f"{ms(rep, 'cltex')} | {ms(rep, 'peer')} | {ratio(rep)} |", flush=True)
    print("\nratio: the peer's time over cltex's (above 1: cltex is faster).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
