"""The bake's ray caster (cltex/raycast.py): rays/s of both backends, AO error against N.

1. speed: a displaced icosphere (``--subdivisions`` 7: 327,680 triangles; radius
   1 + 0.04 sin(7x) sin(5y) sin(6z) + 0.02 sin(23x + 17y)) and bake-like rays: from a
   cage at radius 1.25 towards the centre with a tilt, ``--rays`` of them (the numpy
   backend gets ``--numpy-rays``). Per backend: the build (``RayCaster(...)``: new
   arrays, nothing pre-built) separately from the casts, then ``first_hit`` and
   ``occluded`` (tmax = inf, and tmax = 0.05: AO-like short rays) as one-off (first call
   on a fresh caster) and repeated (median of ``--repeat``), in rays/s, host NumPy arrays
   in and out. Embree with THREADS = 1 and 2, alternated on one caster (its ``run``
   releases the GIL). And the first call after import: a fresh process that imports
   cltex.raycast, builds the caster and casts once (the arrays read from an .npz).
2. AO against the closed forms (tests/test_raycast.py derives them): the bottom of an
   open hemispherical bowl (1/2) and a floor point at d = 1 from a wall of height 1.5
   (1 - (1 - d / sqrt(d^2 + H^2)) / 2), N = 4 .. 1024 rays: the RMS error over
   ``--replicas`` independent estimates of one point (seeds differ by row), against the
   binomial sqrt(p (1 - p) / N) that unstratified rays would give; and the time per point
   (``ambient_occlusion`` on the 327k-triangle sphere's surface points, embree), as points/s.
   Chart: docs/study_ao.png.

    python bench/raycast.py [--quick] [--out docs] [--json rows.json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from cltex import mesh as meshes
from cltex import raycast
from cltex.raycast import RayCaster, ambient_occlusion
from cltex.study_charts import figure

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_raycast import bowl_mesh, wall_mesh, wall_visible  # noqa: E402  (the closed forms' home)


def displaced_sphere(subdivisions: int):
    s = meshes.ico_sphere(radius=1.0, subdivisions=subdivisions)
    v = s.vertices
    x, y, z = v.T
    r = 1 + 0.04 * np.sin(7 * x) * np.sin(5 * y) * np.sin(6 * z) + 0.02 * np.sin(23 * x + 17 * y)
    return v * r[:, None], s.faces


def cage_rays(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o /= np.linalg.norm(o, axis=1, keepdims=True)
    d = -o + 0.3 * rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return 1.25 * o, d


def _time(fn, repeat):
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    rest = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        rest.append(time.perf_counter() - t0)
    return first, statistics.median(rest) if rest else first


def speed(args, rows):
    threads_default = raycast.THREADS
    v, f = displaced_sphere(args.subdivisions)
    print(f"mesh: {len(f)} triangles")
    configs = [("numpy", 1, args.numpy_rays)]
    if raycast.embree_available():
        configs += [("embree", 1, args.rays), ("embree", 2, args.rays)]
    for backend, threads, n in configs:
        raycast.THREADS = threads
        o, d = cage_rays(n)
        t0 = time.perf_counter()
        c = RayCaster(v.copy(), f.copy(), backend=backend)
        build = time.perf_counter() - t0
        hits = c.first_hit(o, d)
        row = {"backend": backend, "threads": threads, "triangles": len(f), "rays": n,
               "build_s": build, "hit_frac": float(hits.hit.mean())}
        calls = {"first_hit": lambda c: c.first_hit(o, d), "occluded": lambda c: c.occluded(o, d),
                 "occluded_0.05": lambda c: c.occluded(o, d, 0.05)}
        for name, call in calls.items():
            # one-off: the first call on a fresh caster (its build reported apart, above)
            fresh = RayCaster(v.copy(), f.copy(), backend=backend)
            one, rep = _time(lambda: call(fresh), args.repeat)
            row[name + "_oneoff_rays_s"] = n / one
            row[name + "_repeated_rays_s"] = n / rep
        rows.append(row)
        print(json.dumps(row))
    raycast.THREADS = threads_default


_FRESH = """
import sys, time, json
t0 = time.perf_counter()
import numpy as np
from cltex.raycast import RayCaster
t1 = time.perf_counter()
z = np.load(sys.argv[1])
v, f, o, d = z["v"], z["f"], z["o"], z["d"]
t2 = time.perf_counter()
c = RayCaster(v, f, backend=sys.argv[2])
t3 = time.perf_counter()
c.first_hit(o, d)
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "build_s": t3 - t2, "first_hit_s": t4 - t3}))
"""


def first_after_import(args, rows):
    """One-off in a fresh process: import cltex.raycast (and cltex, numpy), build the
    caster (Embree's import in it), the first first_hit; arrays from an .npz."""
    import subprocess
    import tempfile

    v, f = displaced_sphere(args.subdivisions)
    with tempfile.TemporaryDirectory() as tmp:
        for backend, n in (("numpy", args.numpy_rays), ("embree", args.rays)):
            if backend == "embree" and not raycast.embree_available():
                continue
            o, d = cage_rays(n, seed=2)
            path = Path(tmp) / f"{backend}.npz"
            np.savez(path, v=v, f=f, o=o, d=d)
            out = subprocess.run([sys.executable, "-c", _FRESH, str(path), backend],
                                 capture_output=True, text=True, check=True).stdout
            row = {"case": "fresh process", "backend": backend, "rays": n,
                   "triangles": len(f), **json.loads(out)}
            row["first_hit_rays_s"] = n / row["first_hit_s"]
            rows.append(row)
            print(json.dumps(row))


def threads_ab(args, rows):
    """Embree with 1 and 2 threads, alternated on one caster (a shared machine's load
    drifts; side by side it hits both alike): first_hit and occluded, median of 5."""
    v, f = displaced_sphere(args.subdivisions)
    c = RayCaster(v, f, backend="embree")
    o, d = cage_rays(args.rays, seed=1)
    keep = raycast.THREADS
    times = {(th, q): [] for th in (1, 2) for q in ("first_hit", "occluded")}
    for _ in range(5):
        for th in (1, 2):
            raycast.THREADS = th
            for q, call in (("first_hit", c.first_hit), ("occluded", c.occluded)):
                t0 = time.perf_counter()
                call(o, d)
                times[th, q].append(time.perf_counter() - t0)
    raycast.THREADS = keep
    for (th, q), ts in times.items():
        row = {"case": "threads", "threads": th, "query": q, "rays": args.rays,
               "triangles": len(f), "rays_s": args.rays / statistics.median(ts)}
        rows.append(row)
        print(json.dumps(row))


def ao_error(args, rows):
    backend = "embree" if raycast.embree_available() else "numpy"
    cases = [("bowl bottom", bowl_mesh(), 0.5),
             ("floor by a wall", wall_mesh(1.0, 1.5), wall_visible(1.0, 1.5))]
    ns = [4, 16, 64, 256, 1024] if args.quick else [4, 8, 16, 32, 64, 128, 256, 512, 1024]
    for name, (v, f), p in cases:
        c = RayCaster(v, f, backend=backend)
        m = args.replicas
        P, N = np.zeros((m, 3)), np.tile([0.0, 0.0, 1.0], (m, 1))
        for n in ns:
            ao = ambient_occlusion(c, P, N, n).astype(np.float64)
            rms = math.sqrt(np.mean((ao - p) ** 2))
            row = {"case": name, "rays": n, "exact": p, "mean": float(ao.mean()), "rms": rms,
                   "binomial": math.sqrt(p * (1 - p) / n), "replicas": m, "backend": backend}
            rows.append(row)
            print(json.dumps(row))
    # time per point on the big sphere's own surface (its face centres and normals)
    v, f = displaced_sphere(args.subdivisions)
    c = RayCaster(v, f, backend=backend)
    tri = v[f]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    rng = np.random.default_rng(1)
    pick = rng.choice(len(f), args.ao_points, replace=False)
    pts, nn = tri[pick].mean(1), nrm[pick]
    for n in ns:
        k = max(64, min(args.ao_points, args.ao_points * 64 // n))
        first, rep = _time(lambda: ambient_occlusion(c, pts[:k], nn[:k], n), 1)
        row = {"case": "sphere time", "rays": n, "points": k, "backend": backend, "triangles": len(f),
               "threads": raycast.THREADS, "points_s": k / rep, "rays_s": k * n / rep,
               "mean_ao": float(ambient_occlusion(c, pts[:64], nn[:64], n).mean())}
        rows.append(row)
        print(json.dumps(row))


def chart(rows, path: Path):
    fig, ax = figure(11, 4.6)
    fig.clf()
    a1, a2 = fig.subplots(1, 2)
    for case, mk in (("bowl bottom", "o"), ("floor by a wall", "s")):
        r = [x for x in rows if x.get("case") == case]
        if not r:
            continue
        n = [x["rays"] for x in r]
        l, = a1.loglog(n, [x["rms"] for x in r], mk + "-", label=f"{case}: stratified (RMS of {r[0]['replicas']})")
        a1.loglog(n, [x["binomial"] for x in r], ":", color=l.get_color(),
                  label=f"{case}: binomial sqrt(p(1-p)/N)")
    a1.set_xlabel("rays per point N")
    a1.set_ylabel("RMS error of the visible fraction")
    a1.set_title("AO error against the closed forms", fontsize=10)
    a1.legend(fontsize=7)
    a1.grid(True, which="both", alpha=0.3)
    r = [x for x in rows if x.get("case") == "sphere time"]
    if r:
        a2.loglog([x["rays"] for x in r], [x["points_s"] for x in r], "o-")
        a2.set_xlabel("rays per point N")
        a2.set_ylabel("points/s")
        a2.set_title(f"time: {r[0]['triangles']} triangles, {r[0]['backend']}, {r[0]['threads']} threads",
                     fontsize=10)
        a2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--subdivisions", type=int, default=None)
    ap.add_argument("--rays", type=int, default=None)
    ap.add_argument("--numpy-rays", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=None)
    ap.add_argument("--replicas", type=int, default=None)
    ap.add_argument("--ao-points", type=int, default=None)
    ap.add_argument("--out", type=Path, default=Path("docs"))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    q = args.quick
    for name, full, quick in (("subdivisions", 7, 5), ("rays", 1_000_000, 100_000),
                              ("numpy_rays", 50_000, 10_000), ("repeat", 3, 1),
                              ("replicas", 256, 64), ("ao_points", 20000, 2000)):
        if getattr(args, name) is None:
            setattr(args, name, quick if q else full)
    rows: list = []
    first_after_import(args, rows)
    speed(args, rows)
    if raycast.embree_available():
        threads_ab(args, rows)
    ao_error(args, rows)
    args.out.mkdir(parents=True, exist_ok=True)
    chart(rows, args.out / "study_ao.png")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
