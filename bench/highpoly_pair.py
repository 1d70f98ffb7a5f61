"""High-to-low baking, cltex against Blender: whole processes paired, and the maps compared.

    python bench/highpoly_pair.py pair BATCH [--runs 3] [--warmup 1] [--cltex PATH]
        [--bpy-python PATH] [--threads 2] [--blender-args "..."] [--only cltex|blender]
        [--keep DIR] [--json FILE]
    python bench/highpoly_pair.py compare A.png B.png
    python bench/highpoly_pair.py mikk OBJECT_MAP TANGENT_MAP [--low LOW.obj]
    python bench/highpoly_pair.py truth OBJECT_MAP [--low LOW.obj] [--extrusion 0.06]
    python bench/highpoly_pair.py ao-truth AO_MAP [--texels 400] [--rays 1024] [--seed 0]

pair     runs, alternately (the order flipping each round, so load drift hits both
         sides alike), N times each after --warmup rounds: (a) ``cltex bake BATCH -q``,
         (b) Blender (bench/peers/blender_highpoly.py) baking the same jobs, one process
         per group of jobs sharing meshes, size, margin and ray settings, saving its PNGs
         to a temporary folder (--keep DIR: to DIR). Whole process: ``time.perf_counter``
         around ``subprocess.run`` with PYTHONDONTWRITEBYTECODE unset (the bytecode cache
         allowed, as a user has it), warm kernel caches after the warm-up; beside it the
         child's user + system CPU seconds (getrusage). Prints both medians, cltex /
         Blender, and Blender's in-process figures (its JSON: import bpy, setup with the
         OBJ imports, each bake call and PNG save, medians over the runs).
         --only runs one side alone (no ratio): Blender's before cltex has the jobs.
         Job keys read (the batch's [defaults] apply): kind ("normal" with normal_space
         "tangent" | "object", "ao" with rays and ao_distance, 0 = unlimited), high (the
         source mesh; a job without it is not a high-to-low job), mesh (the low target),
         extrusion and max_ray_distance (cltex's defaults when absent: 2% of the target's
         bounding-box diagonal, twice that), margin, margin_type, size; paths relative to
         the batch's folder. Blender bakes no height (left out); supersample, swizzle,
         green and cage are not passed on (a warning says so). A batch with no high-to-low
         job (to test this script before cltex has them) pairs each albedo/normal job on
         the built-in sphere with /work/shared/peers/blender/blender_bake.py instead.
compare  the angle (degrees) between two 8-bit normal maps' decoded normals (2 c / 255 - 1,
         normalised) over the texels where both are non-flat: neither the flat value
         (128, 128, 255) +-1 of a tangent map's background nor black (0, 0, 0: nothing
         written, as the pole notches Blender's margin leaves); mean,
         p95, max and the texel counts. A .npy map (H, W, >=3 floats in 0..1, row 0 on
         top) is read as such.
mikk     is Blender's tangent map the MikkTSpace frame of the low mesh's imported normals?
         Converts OBJECT_MAP to tangent space with cltex.mikktspace's frames of LOW (the
         file's normals and uvs) at each island texel's centre and reports the angle to
         TANGENT_MAP for both writing rules: normalize(M^T n) and normalize(M^-1 n).
truth    OBJECT_MAP against the high mesh's exact normals (examples/make_highpoly.py's
         float64 normal()): per island texel, the ray Blender casts (from the low surface
         point p + e n, e = --extrusion, along -n, n the interpolated normal normalised)
         intersected with the analytic surface |q| = 1 + h(q / |q|) (first crossing,
         bisected), and the angle between the map's normal and normal(hit).
ao-truth an 8-bit AO map (grey = the unoccluded fraction) at --texels random island texels
         against Monte Carlo AO of the analytic surface at the same hit: --rays stratified
         directions about the exact normal, occluded where the ray re-enters the surface
         |q| < 1 + h(q/|q|) (marched every 0.002) before it passes radius 1 + A; for
         cosine-weighted and for uniform hemisphere directions. Mean and RMS of map - truth.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PEER = ROOT / "bench" / "peers" / "blender_highpoly.py"
SPHERE_PEER = Path("/work/shared/peers/blender/blender_bake.py")
DEFAULT_LOW = ROOT / "examples" / "meshes" / "sphere_low.obj"


def median(v):
    v = sorted(v)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


# ---------------------------------------------------------------- pairing

def _size(v, default=1024):
    if v is None:
        return (default, default)
    if isinstance(v, int):
        return (v, v)
    return (int(v[0]), int(v[1]))


def _diagonal(path) -> float:
    """The bounding-box diagonal of a mesh file's vertices."""
    sys.path.insert(0, str(ROOT))
    from cltex.mesh import load_mesh
    v = load_mesh(path).vertices
    return float(np.linalg.norm(v.max(0) - v.min(0)))


def blender_commands(batch: Path, bpy_python: str, out: Path, threads: int, extra: str = ""):
    """The Blender processes that bake ``batch``'s jobs: a list of argv lists."""
    doc = tomllib.loads(batch.read_text())
    defaults = doc.get("defaults", {})
    folder = batch.resolve().parent
    groups: dict = {}
    plain = []
    for i, raw in enumerate(doc.get("jobs", [])):
        job = {**defaults, **raw}
        kind = job.get("kind", "albedo")
        if "high" not in job:
            if kind in ("albedo", "normal") and job.get("mesh", "sphere") == "sphere":
                plain.append((kind, _size(job.get("size"))))
            else:
                print(f"jobs[{i}]: {kind} on {job.get('mesh', 'sphere')} has no Blender "
                      "counterpart here; Blender's side leaves it out", file=sys.stderr, flush=True)
            continue
        if kind == "normal":
            bake, samples = job.get("normal_space", "tangent"), None
            if bake not in ("tangent", "object"):
                raise SystemExit(f"{batch}: jobs[{i}].normal_space: expected tangent or "
                                 f"object, got {bake!r}")
        elif kind == "ao":
            bake, samples = "ao", int(job.get("rays", 64))
        else:
            print(f"jobs[{i}]: kind {kind!r} from a high mesh has no Blender bake here "
                  "(Blender bakes no signed height); left out", file=sys.stderr, flush=True)
            continue
        for key, fine in (("supersample", 1), ("swizzle", ["+x", "+y", "+z"]),
                          ("green", "opengl"), ("cage", "")):
            if job.get(key, fine) != fine:
                print(f"jobs[{i}].{key} = {job[key]!r}: Blender's side bakes without it",
                      file=sys.stderr, flush=True)
        low = str(folder / job.get("mesh", ""))
        ext = job.get("extrusion")
        if ext is None:                     # cltex's default: 2% of the target's diagonal
            ext = 0.02 * _diagonal(low)
        mrd = job.get("max_ray_distance")
        mrd = 2.0 * ext if mrd is None else mrd
        dist = float(job.get("ao_distance", 0.0)) if kind == "ao" else None
        base = (str(folder / job["high"]), low, _size(job.get("size")), float(ext), float(mrd),
                int(job.get("margin", 16)), str(job.get("margin_type", "extend")).upper(), dist)
        # one process per (meshes, size, ray and margin settings; AO apart from the normal
        # maps, by its distance); an AO job whose rays differ gets a process of its own
        key = base
        if samples is not None and groups.get(base, ([], None))[1] not in (None, samples):
            key = base + (samples,)
        bakes, have = groups.setdefault(key, ([], None))
        bakes.append(bake)
        groups[key] = (bakes, samples if samples is not None else have)
    cmds = []
    for n, (key, (bakes, samples)) in enumerate(groups.items()):
        high, low, size, ext, mrd, margin, margin_type, dist = key[:8]
        cmd = [bpy_python, str(PEER), "--high", high, "--low", low, "--bakes", ",".join(bakes),
               "--size", f"{size[0]}x{size[1]}", "--extrusion", repr(ext),
               "--max-ray-distance", repr(mrd), "--margin", str(margin),
               "--margin-type", margin_type, "--threads", str(threads), "--out", str(out),
               "--tag", f"_{n}"]
        if samples is not None:
            cmd += ["--ao-samples", str(samples)]
        if dist is not None:                # cltex's 0 = unlimited: far past this scene
            cmd += ["--ao-distance", repr(dist if dist > 0 else 1e6)]
        cmds.append(cmd + shlex.split(extra))
    for n, (kind, size) in enumerate(plain):
        cmds.append([bpy_python, str(SPHERE_PEER), "--jobs", kind, "--size", f"{size[0]}x{size[1]}",
                     "--threads", str(threads), "--out", str(out), "--tag", f"_p{n}"]
                    + shlex.split(extra))
    return cmds


def _cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(argv, env, cwd):
    """(wall s, the child's user + system CPU s, its BENCH JSON objects)."""
    c = _cpu()
    t = time.perf_counter()
    p = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True)
    dt = time.perf_counter() - t
    cpu = _cpu() - c
    if p.returncode != 0:
        raise SystemExit(f"`{shlex.join(argv)}` failed ({p.returncode}): {p.stderr[-600:]}")
    bench = [json.loads(line[6:]) for line in p.stdout.splitlines() if line.startswith("BENCH ")]
    return dt, cpu, bench


def pair(a) -> dict:
    batch = Path(a.batch)
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    out = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="cltex-hp-"))
    try:
        return _pair(a, batch, env, out)
    finally:
        if not a.keep:
            shutil.rmtree(out, ignore_errors=True)


def _pair(a, batch, env, out) -> dict:
    sides = {"cltex": [[a.cltex, "bake", str(batch), "-q"]],
             "blender": blender_commands(batch, a.bpy_python, out, a.threads, a.blender_args)}
    if not sides["blender"]:
        raise SystemExit(f"{batch}: no job that Blender can bake")
    if a.only:
        sides = {a.only: sides[a.only]}
    for k, cmds in sides.items():
        for c in cmds:
            print(f"{k}: {shlex.join(c)}")
    wall = {k: [] for k in sides}
    cpu = {k: [] for k in sides}
    inproc = []
    load0 = os.getloadavg()
    for r in range(a.warmup + a.runs):
        for k in (list(sides) if r % 2 == 0 else list(sides)[::-1]):
            total = used = 0.0
            for c in sides[k]:
                dt, dc, bench = _run(c, env, ROOT)
                total += dt
                used += dc
                if k == "blender" and r >= a.warmup:
                    inproc.extend((c[c.index("--tag") + 1], b) for b in bench)
            if r >= a.warmup:
                wall[k].append(total)
                cpu[k].append(used)
                print(f"  round {r - a.warmup + 1}: {k} {total:.3f} s (CPU {used:.2f} s)",
                      flush=True)
    res = {"batch": str(batch), "runs": a.runs, "warmup": a.warmup, "threads": a.threads,
           "load_before": load0, "load": os.getloadavg(), "wall": wall, "cpu": cpu,
           "median": {k: median(v) for k, v in wall.items()},
           "median_cpu": {k: median(v) for k, v in cpu.items()}}
    print(f"whole process, median of {a.runs}: " + ", ".join(
        f"{k} {v:.3f} s (CPU {res['median_cpu'][k]:.2f} s)" for k, v in res["median"].items()),
        end="")
    if len(sides) == 2:
        res["ratio"] = res["median"]["cltex"] / res["median"]["blender"]
        print(f", cltex / Blender {res['ratio']:.3f}", end="")
    print(f" (1-min load average {load0[0]:.2f} before, {res['load'][0]:.2f} after)")
    figures: dict = {}
    for tag, b in inproc:
        f = figures.setdefault(tag, {"t_import": [], "t_setup": [], "t_total": [],
                                     "bake": {}, "save": {}})
        for k in ("t_import", "t_setup", "t_total"):
            f[k].append(b[k])
        for name, v in b["bake"].items():
            f["bake"].setdefault(name, []).append(median(v))
        for name, v in b.get("save", {}).items():
            f["save"].setdefault(name, []).append(v)
    res["blender_in_process"] = {}
    for tag, f in figures.items():
        m = {k: median(f[k]) for k in ("t_import", "t_setup", "t_total")}
        m["bake"] = {n: median(v) for n, v in f["bake"].items()}
        m["save"] = {n: median(v) for n, v in f["save"].items()}
        res["blender_in_process"][tag] = m
        print(f"Blender {tag} in process (medians): import bpy {m['t_import']:.3f} s, setup "
              f"{m['t_setup']:.3f} s, " + ", ".join(
                  f"{n}: bake call {v:.3f} s + save {m['save'].get(n, 0.0):.3f} s"
                  for n, v in m["bake"].items()) + f", script total {m['t_total']:.3f} s")
    if a.json:
        with open(a.json, "a") as fh:
            fh.write(json.dumps(res) + "\n")
    return res


# ---------------------------------------------------------------- maps

def read_map(path) -> tuple[np.ndarray, np.ndarray | None]:
    """(normals (H, W, 3) float64 decoded, not normalised; the 8-bit codes or None)."""
    path = str(path)
    if path.endswith(".npy"):
        v = np.load(path)[..., :3].astype(np.float64)
        return 2.0 * v - 1.0, None
    from PIL import Image
    img = Image.open(path)
    codes = np.asarray(img.convert("RGB"), dtype=np.int32)
    if img.mode not in ("RGB", "RGBA"):
        raise SystemExit(f"{path}: expected an 8-bit RGB normal map, got mode {img.mode}")
    return codes * (2.0 / 255.0) - 1.0, codes


def unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def angles(a, b) -> np.ndarray:
    """Degrees between the unit rows of a and b."""
    return np.degrees(np.arccos(np.clip(np.sum(unit(a) * unit(b), -1), -1.0, 1.0)))


def summary(ang, extra=None) -> dict:
    d = {"texels": int(ang.size), "mean_deg": float(ang.mean()) if ang.size else float("nan"),
         "p95_deg": float(np.percentile(ang, 95)) if ang.size else float("nan"),
         "max_deg": float(ang.max()) if ang.size else float("nan")}
    d.update(extra or {})
    return d


def _flat(codes, values):
    if codes is None:
        return np.linalg.norm(values - np.array([0.0, 0.0, 1.0]), axis=-1) < 1.5 / 255 * 2
    return np.all(np.abs(codes - np.array([128, 128, 255])) <= 1, -1)


def _black(values):
    """Texels stored as 0 in every channel (decoded -1, -1, -1): no normal written there
    (Blender's cleared background, e.g. the pole notches its margin leaves)."""
    return np.all(values <= -1.0 + 0.5 / 255, -1)


def compare_maps(path_a, path_b) -> dict:
    """Angle error between two normal maps over the texels where both are non-flat."""
    a, ca = read_map(path_a)
    b, cb = read_map(path_b)
    if a.shape != b.shape:
        raise SystemExit(f"{path_b}: size {b.shape[1]}x{b.shape[0]}, expected "
                         f"{a.shape[1]}x{a.shape[0]} as {path_a}")
    empty_a = _flat(ca, a) | _black(a)
    empty_b = _flat(cb, b) | _black(b)
    keep = ~(empty_a | empty_b)
    return summary(angles(a[keep], b[keep]),
                   {"flat_or_empty_a": int(empty_a.sum()), "flat_or_empty_b": int(empty_b.sum()),
                    "total": int(keep.size)})


def island_texels(low_path, width, height):
    """(texel index (n,), face (n,), barycentrics (n, 3), mesh) of the texel centres inside
    the low mesh's uv triangles (cltex's uv layout; the margin is left out)."""
    sys.path.insert(0, str(ROOT))
    from cltex.mesh import load_mesh
    from cltex.raster_uv import uv_layout
    mesh = load_mesh(low_path)
    lay = uv_layout(mesh, width, height, margin=0)
    idx = np.flatnonzero(lay.inside)
    face = lay.faces(0, height)[idx]
    uv = mesh.uv[mesh.faces[face]]                               # (n, 3, 2)
    x = (idx % width + 0.5) / width
    y = 1.0 - (idx // width + 0.5) / height
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    px, py = x - uv[:, 0, 0], y - uv[:, 0, 1]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    b1 = (px * e2[:, 1] - py * e2[:, 0]) / det
    b2 = (e1[:, 0] * py - e1[:, 1] * px) / det
    bary = np.stack([1.0 - b1 - b2, b1, b2], -1)
    return idx, face, bary, mesh


def mikk_check(object_map, tangent_map, low_path) -> dict:
    """Blender's tangent map against its object map taken to the low mesh's MikkTSpace
    frames (cltex.mikktspace, from the file's normals and uvs), both writing rules."""
    from cltex import mikktspace
    n_obj, _ = read_map(object_map)
    c_tan, _ = read_map(tangent_map)
    h, w = n_obj.shape[:2]
    idx, face, bary, mesh = island_texels(low_path, w, h)
    T, s, N = mikktspace.frames_at(mikktspace.corner_frames(mesh), face, bary)
    n = unit(n_obj.reshape(-1, 3)[idx])
    want = c_tan.reshape(-1, 3)[idx]
    M = np.stack([T, s[:, None] * np.cross(N, T), N], -1)      # columns vT, vB, vN
    transpose = np.einsum("nji,nj->ni", M, n)
    inverse = mikktspace.from_world(n, T, s, N)
    # what a map in the mesh's *own* smooth frame would be, ignoring tangents: z only
    return {"transpose": summary(angles(transpose, want)),
            "inverse": summary(angles(inverse, want)),
            "island_texels": int(idx.size)}


def hit_exact(p, d, tmax):
    """First t in (0, tmax] where p + t d crosses the high surface |q| = 1 + h(q/|q|)
    from outside, float64: a scan in steps of tmax / 400, then 60 bisections. NaN: none."""
    sys.path.insert(0, str(ROOT / "examples"))
    from make_highpoly import height

    def f(t):
        q = p + t[:, None] * d
        r = np.linalg.norm(q, axis=1)
        return r - 1.0 - height(q / r[:, None])

    steps = 400
    lo = np.zeros(len(p))
    flo = f(lo)
    found = np.full(len(p), np.nan)
    hi_t = np.full(len(p), np.nan)
    for k in range(1, steps + 1):
        t = np.full(len(p), tmax * k / steps)
        ft = f(t)
        new = np.isnan(found) & (flo > 0) & (ft <= 0)
        found[new] = t[new] - tmax / steps
        hi_t[new] = t[new]
        flo = ft
    ok = ~np.isnan(found)
    a, b = found[ok], hi_t[ok]
    pp, dd = p[ok], d[ok]
    for _ in range(60):
        m = 0.5 * (a + b)
        q = pp + m[:, None] * dd
        r = np.linalg.norm(q, axis=1)
        out = r - 1.0 - height(q / r[:, None]) > 0
        a, b = np.where(out, m, a), np.where(out, b, m)
    res = np.full(len(p), np.nan)
    res[ok] = 0.5 * (a + b)
    return res


def texel_hits(low_path, width, height, extrusion, max_ray_distance, pick=None):
    """(texel index (n,), hit point (n, 3), NaN where the ray misses) of the island texels
    (or ``pick`` of them: a function of their count returning positions to keep): the ray
    Blender casts from the texel's low surface point p + e n along -n, met with the
    analytic high surface."""
    idx, face, bary, mesh = island_texels(low_path, width, height)
    if pick is not None:
        keep = pick(len(idx))
        idx, face, bary = idx[keep], face[keep], bary[keep]
    corners = mesh.faces[face]
    p = np.einsum("nk,nkj->nj", bary, mesh.vertices[corners])
    nrm = unit(np.einsum("nk,nkj->nj", bary, mesh.normals[corners]))
    origin = p + extrusion * nrm
    reach = max_ray_distance if max_ray_distance > 0 else 2.0 * extrusion + 0.2
    t = hit_exact(origin, -nrm, reach)
    return idx, origin - t[:, None] * nrm


def truth_check(object_map, low_path, extrusion, max_ray_distance) -> dict:
    """OBJECT_MAP against the exact normal at the analytic surface point Blender's ray
    from the low texel reaches."""
    sys.path.insert(0, str(ROOT / "examples"))
    from make_highpoly import normal
    n_obj, _ = read_map(object_map)
    h, w = n_obj.shape[:2]
    idx, q = texel_hits(low_path, w, h, extrusion, max_ray_distance)
    ok = ~np.isnan(q[:, 0])
    exact = normal(q[ok] / np.linalg.norm(q[ok], axis=1, keepdims=True))
    got = n_obj.reshape(-1, 3)[idx[ok]]
    return summary(angles(got, exact), {"island_texels": int(idx.size), "no_hit": int((~ok).sum())})


def occluded(x, w, step=0.002):
    """(n,) bool: the ray x + t w (t > 0) enters the analytic high surface before it is
    beyond its largest radius 1 + A (points marched every ``step``, from t = step/4)."""
    sys.path.insert(0, str(ROOT / "examples"))
    from make_highpoly import AMPLITUDE, height
    top = 1.0 + AMPLITUDE
    b = np.sum(x * w, 1)
    c = np.sum(x * x, 1) - top * top
    t_out = -b + np.sqrt(np.maximum(b * b - c, 0.0))        # where |x + t w| = 1 + A
    hit = np.zeros(len(x), bool)
    t = np.full(len(x), 0.25 * step)
    live = t < t_out
    while live.any():
        i = np.flatnonzero(live)
        q = x[i] + t[i, None] * w[i]
        r = np.linalg.norm(q, axis=1)
        inside = r < 1.0 + height(q / r[:, None])
        hit[i[inside]] = True
        t[i] += step
        live[i] = ~inside & (t[i] < t_out[i])
    return hit


def ao_truth(ao_map, low_path, extrusion, max_ray_distance, texels, rays, seed) -> dict:
    """Blender's AO map at ``texels`` random island texels against Monte Carlo AO of the
    analytic surface (``rays`` stratified directions per texel about the exact normal at
    the hit), for cosine-weighted and for uniform hemisphere directions."""
    sys.path.insert(0, str(ROOT / "examples"))
    from make_highpoly import normal
    from PIL import Image
    ao = np.asarray(Image.open(ao_map).convert("L"), np.float64) / 255.0
    h, w = ao.shape
    rng = np.random.default_rng(seed)
    idx, q = texel_hits(low_path, w, h, extrusion, max_ray_distance,
                        pick=lambda n: rng.choice(n, size=min(texels, n), replace=False))
    ok = ~np.isnan(q[:, 0])
    idx, q = idx[ok], q[ok]
    n = normal(q / np.linalg.norm(q, axis=1, keepdims=True))
    # an orthonormal frame about n
    a = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    t1 = unit(np.cross(n, a))
    t2 = np.cross(n, t1)
    k = int(np.sqrt(rays))
    u = (np.arange(k)[:, None] + rng.random((len(idx), k, k))) / k   # stratified
    v = (np.arange(k)[None, :] + rng.random((len(idx), k, k))) / k
    u, v = u.reshape(len(idx), -1), v.reshape(len(idx), -1)
    out = {}
    for name, cos_t in (("cosine", np.sqrt(1.0 - u)), ("uniform", 1.0 - u)):
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t ** 2))
        phi = 2 * np.pi * v
        d = (cos_t[..., None] * n[:, None] + (sin_t * np.cos(phi))[..., None] * t1[:, None]
             + (sin_t * np.sin(phi))[..., None] * t2[:, None])
        x = np.repeat(q, d.shape[1], 0)
        vis = 1.0 - occluded(x, d.reshape(-1, 3)).reshape(len(idx), -1).mean(1)
        diff = ao.reshape(-1)[idx] - vis
        out[name] = {"mean_truth": float(vis.mean()), "mean_diff": float(diff.mean()),
                     "rms_diff": float(np.sqrt(np.mean(diff ** 2))),
                     "occluded_texels": int((vis < 1).sum())}
    out["mean_blender"] = float(ao.reshape(-1)[idx].mean())
    out["texels"] = int(len(idx))
    out["rays"] = int(k * k)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("pair")
    p.add_argument("batch")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--cltex", default=str(ROOT / ".venv" / "bin" / "cltex"))
    p.add_argument("--bpy-python", default="/work/bpy-venv/bin/python")
    p.add_argument("--threads", type=int, default=2, help="Blender's render threads")
    p.add_argument("--blender-args", default="", help="extra arguments for each Blender run")
    p.add_argument("--only", choices=("cltex", "blender"), default="")
    p.add_argument("--keep", default="", metavar="DIR",
                   help="Blender's maps go to DIR and stay (default: a temporary folder)")
    p.add_argument("--json", default="", help="append the result as one JSON line")
    p = sub.add_parser("compare")
    p.add_argument("a")
    p.add_argument("b")
    p = sub.add_parser("mikk")
    p.add_argument("object_map")
    p.add_argument("tangent_map")
    p.add_argument("--low", default=str(DEFAULT_LOW))
    p = sub.add_parser("truth")
    p.add_argument("object_map")
    p.add_argument("--low", default=str(DEFAULT_LOW))
    p.add_argument("--extrusion", type=float, default=0.06)
    p.add_argument("--max-ray-distance", type=float, default=0.12)
    p = sub.add_parser("ao-truth")
    p.add_argument("ao_map")
    p.add_argument("--low", default=str(DEFAULT_LOW))
    p.add_argument("--extrusion", type=float, default=0.06)
    p.add_argument("--max-ray-distance", type=float, default=0.12)
    p.add_argument("--texels", type=int, default=400)
    p.add_argument("--rays", type=int, default=1024, help="per texel (a square is used)")
    p.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.cmd == "pair":
        pair(a)
        return 0
    if a.cmd == "compare":
        res = compare_maps(a.a, a.b)
    elif a.cmd == "mikk":
        res = mikk_check(a.object_map, a.tangent_map, a.low)
    elif a.cmd == "truth":
        res = truth_check(a.object_map, a.low, a.extrusion, a.max_ray_distance)
    else:
        res = ao_truth(a.ao_map, a.low, a.extrusion, a.max_ray_distance, a.texels, a.rays,
                       a.seed)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
