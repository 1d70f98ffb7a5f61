"""Hand-picked one-line mutants of the kernels (and of a few Python modules): does the
test suite notice each plausible bug?

    python bench/mutants.py                  # every mutant, ~20 min on 2 cores
    python bench/mutants.py --only E01,P02   # some of them
    python bench/mutants.py --list           # the list, nothing run

Each mutant replaces one exact piece of text (found exactly once, or the mutant is
reported "stale") in a throw-away copy of the tree under --scratch: the copy has its own
``cltex/kernels`` package (kernels/*.cl, *.h and an empty __init__.py), because an
editable install maps ``cltex.kernels`` to the original ``kernels/``; the script checks
that ``cltex.runtime.kernel_dir()`` of the copy is the copy's. Each mutant runs with its
own ``CLTEX_CACHE_DIR`` (PoCL's own cache, keyed by the source text like ours, is left
shared: unmutated programs then cost a warm build, a mutated one a cold build). Only the
test files that exercise the mutated code run, with ``-x``: a failure, a crash or a
timeout kills the mutant; a run that passes lets it survive.

Output: a line per mutant, then a Markdown report (--out, default
bench/RESULTS_mutation.md) with the kill rate per file. Results are kept by mutant id in
--scratch/results.json, so a run of some mutants (``--only``, e.g. the survivors after a
new test) updates their rows and the report still covers every mutant run so far (a
mutant's row says when it ran). Mutants marked ``equivalent``
(no input the API accepts tells them apart from the original; the reason is written in
the list) are run all the same but left out of the rate. What follows the line KEEP in
the report (the Python mutation testing with mutmut) is kept as it is.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KEEP = "<!-- kept: written by hand below, not by this script -->"

ENV = ("tests/test_envmap.py", "tests/test_envmap_storage.py")
REFL = ("tests/test_reflect.py",)
BUMP = ("tests/test_bump.py", "tests/test_shade.py")
NOISE = ("tests/test_noise.py",)
RAST = ("tests/test_raster.py",)
SHADE = ("tests/test_shade.py",)


@dataclass(frozen=True)
class Mutant:
    id: str
    path: str            # relative to the tree: kernels/... or cltex/...
    old: str             # exact text, found exactly once
    new: str
    tests: tuple         # test files (or node ids) to run
    what: str            # the bug, in a few words
    equivalent: str = ""  # why no accepted input can tell it apart (then not counted)


M = Mutant
MUTANTS = [
    # envmap.h: face selection, footprints, image coordinates, mip levels, half floats
    M("E01", "kernels/envmap.h", "int isx = ax >= ay && ax >= az;",
      "int isx = ax > ay && ax >= az;", ENV, "cube tie |x| = |y| goes to Y"),
    M("E02", "kernels/envmap.h", "int isy = !isx && ay >= az;",
      "int isy = !isx && ay > az;", ENV, "cube tie |y| = |z| goes to Z"),
    M("E03", "kernels/envmap.h", "*tc = isx ? -y :", "*tc = isx ? y :", ENV,
      "X faces' t axis flipped"),
    M("E04", "kernels/envmap.h", "return isx ? (x < 0 ? 1 : 0)", "return isx ? (x < 0 ? 0 : 1)",
      ENV, "+X and -X faces swapped"),
    M("E05", "kernels/envmap.h", "real u = sc * scale + (half_n - REAL_C(0.5));",
      "real u = sc * scale + half_n;", ENV, "bilinear footprint half a texel off in u"),
    M("E06", "kernels/envmap.h", "    i = i > n - 1 ? n - 1 : i;\n",
      "    i = i > n ? n : i;\n", ENV, "nearest column clamp off by one (s = 1 reads the ring)"),
    M("E07", "kernels/envmap.h", "*v = REAL_C(0.5) - envmap_atan2(y + REAL_C(0.0) * uu, h)",
      "*v = REAL_C(0.5) + envmap_atan2(y + REAL_C(0.0) * uu, h)", ENV, "lat-long upside down"),
    M("E08", "kernels/envmap.h", "mn = ax > ay ? ay : ax;", "mn = ax > ay ? ax : ay;", ENV,
      "atan2's octant ratio swapped"),
    M("E09", "kernels/envmap.h", "REAL_C(0.5) - y * im + REAL_C(0.0) * uu;   /* 1 - t */",
      "REAL_C(0.5) + y * im + REAL_C(0.0) * uu;   /* 1 - t */", ENV, "sphere map upside down"),
    M("E10", "kernels/envmap.h", "real theta = envmap_atan2(rho, z);",
      "real theta = envmap_atan2(z, rho);", ENV, "angular map: atan2 arguments swapped"),
    M("E11", "kernels/envmap.h", "c1 = c0 + 1 >= w ? 0 : c0 + 1;",
      "c1 = c0 + 1 > w ? 0 : c0 + 1;", ENV, "lat-long wrap off by one at the seam"),
    M("E12", "kernels/envmap.h", "(REAL_C(1.0) + a * a + b * b);",
      "(REAL_C(1.0) + a * a - b * b);", ENV, "mip footprint sign of b^2"),
    M("E13", "kernels/envmap.h", "envmap_cube_at(src, lv[l1], n >> l1,",
      "envmap_cube_at(src, lv[l1], n >> l0,", ENV, "trilinear: upper level with the lower size"),
    M("E14", "kernels/envmap.h", "a = a < 0x1p-14f ? 0.0f : a;", "a = a <= 0x1p-14f ? 0.0f : a;",
      ENV, "half storage flushes the smallest normal half 2^-14"),
    M("E15", "kernels/envmap.h", "u = u + 0x0fffu + ((u >> 13) & 1u);", "u = u + 0x0fffu;",
      ENV, "half rounding: ties not to even"),
    # envmap.cl: conversions and packing
    M("C01", "kernels/envmap.cl", "    wgt = cl;\n", "    wgt = REAL_C(1.0);\n", ENV,
      "lat-long subsamples not weighted by solid angle"),
    M("C02", "kernels/envmap.cl", "wgt = r * r * r;", "wgt = r * r;", ENV,
      "cube subsamples weighted by the wrong solid angle"),
    M("C03", "kernels/envmap.cl", "real v = ((real)iy + ((real)q + REAL_C(0.5)) * step) / (real)h;",
      "real v = ((real)iy + ((real)q + REAL_C(1.0)) * step) / (real)h;", ENV,
      "destination subsample rows half a step off"),
    M("C04", "kernels/envmap.cl", "real sa = ((33 >> f) & 1) ? -a : a",
      "real sa = ((34 >> f) & 1) ? -a : a", ENV, "destination face table: sc sign mask"),
    M("C05", "kernels/envmap.cl", "*y = (f >> 1) == 1 ? mm : tb;", "*y = (f >> 1) == 2 ? mm : tb;",
      ENV, "destination face table: major axis of the Y faces"),
    M("C06", "kernels/envmap.cl", "*z = REAL_C(2.0) * nz * nz - REAL_C(1.0);",
      "*z = REAL_C(1.0) - REAL_C(2.0) * nz * nz;", ENV, "sphere-map destination z flipped"),
    M("C07", "kernels/envmap.cl", "    wgt = kk;\n", "    wgt = REAL_C(1.0);\n", ENV,
      "angular subsamples not weighted by solid angle"),
    M("C08", "kernels/envmap.cl", "int a = (f * np2 + j0 + 1) * np2 + i0 + 1;",
      "int a = (f * np2 + j0) * np2 + i0 + 1;", ENV, "remap table one padded row off"),
    M("C09", "kernels/envmap_pack.cl", "(p[q[1]] + p[q[2]] + p[q[3]]) / 3.0f : p[q[1]];",
      "(p[q[1]] + p[q[2]] + p[q[3]]) / 2.0f : p[q[1]];", ENV, "ring corner not the mean of three"),
    M("C10", "kernels/envmap_pack.cl", "int d = (f * np2 + j + 1) * np2 + i + 1;",
      "int d = (f * np2 + j + 1) * np2 + i;", ENV, "padded interior one column off"),
    M("C11", "kernels/envmap.cl", "real inv = wsum > REAL_C(0.0) ?", "real inv = wsum >= REAL_C(0.0) ?",
      ENV, "texels outside a disc divide by zero"),
    # reflect.cl
    M("R01", "kernels/reflect.cl", "real rz = REAL_C(2.0) * c * nz - vz",
      "real rz = REAL_C(2.0) * c * nz + vz", REFL, "reflection z sign"),
    M("R02", "kernels/reflect.cl", "int inside = c < REAL_C(0.0);", "int inside = c > REAL_C(0.0);",
      REFL, "glass: inside and outside swapped"),
    M("R03", "kernels/reflect.cl", "real cf = eta > REAL_C(1.0) ? ct : cs;",
      "real cf = eta < REAL_C(1.0) ? ct : cs;", REFL, "Schlick cosine on the denser side"),
    M("R04", "kernels/reflect.cl", "(REAL_C(1.0) - f0) * m2 * m2 * m;",
      "(REAL_C(1.0) - f0) * m2 * m2;", REFL, "Schlick power 4 for 5"),
    M("R05", "kernels/reflect.cl", "fr = tir ? REAL_C(1.0) : fr;", "fr = tir ? REAL_C(0.0) : fr;",
      REFL, "total internal reflection reflects nothing"),
    M("R06", "kernels/reflect.cl", "real tx = ((x >= REAL_C(0.0) ? hx : lx) - px)",
      "real tx = ((x >= REAL_C(0.0) ? lx : hx) - px)", REFL, "box projection: x wall swapped"),
    M("R07", "kernels/reflect.cl", "int same = o[7] == q[7];", "int same = o[7] != q[7];", REFL,
      "mip footprint across hit / miss pixels"),
    M("R08", "kernels/reflect.cl", "xr = ix < w - 1 ? ix + 1 : ix;", "xr = ix < w ? ix + 1 : ix;",
      REFL, "mip footprint: the last column's right neighbour off by one"),
    M("R09", "kernels/reflect.cl", "o[3], o[4], o[5], dt, bias);", "o[3], o[4], o[5], dr, bias);",
      REFL, "mip: the refraction takes the reflection's footprint"),
    M("R10", "kernels/reflect.cl", "real wr = hit ? refl * o[6] : REAL_C(1.0);",
      "real wr = hit ? refl * o[6] : refl;", REFL, "skybox dimmed by the reflectivity"),
    # bump.cl (also in shade.cl)
    M("B01", "kernels/bump.cl", "du = (CLTEX_S_E - CLTEX_S_W) * (REAL_C(0.5) * fw);",
      "du = (CLTEX_S_W - CLTEX_S_E) * (REAL_C(0.5) * fw);", BUMP, "central d_u sign"),
    M("B02", "kernels/bump.cl", "real y = (REAL_C(1.0) - v) * fh - REAL_C(0.5)",
      "real y = v * fh - REAL_C(0.5)", BUMP, "texture rows: v not flipped"),
    M("B03", "kernels/bump.cl", "int regular = cltex_abs(det) > REAL_C(1e-3) * scale;",
      "int regular = det > REAL_C(1e-3) * scale;", BUMP, "mirrored uv frames taken as degenerate"),
    M("B04", "kernels/bump.cl", "real px = nx - strength * gx,", "real px = nx + strength * gx,",
      BUMP, "perturbation sign in x"),
    M("B05", "kernels/bump.cl", "int fwd_x = (col + 1 < w) &", "int fwd_x = (col + 1 <= w) &",
      BUMP, "screen-space fallback: last column's neighbour off by one"),
    M("B06", "kernels/bump.cl", "real bend = bent ? REAL_C(0.01) - nv : REAL_C(0.0);",
      "real bend = bent ? REAL_C(0.01) + nv : REAL_C(0.0);", BUMP, "face-viewer bend sign"),
    M("B07", "kernels/bump.cl", "float dy = 0.5f * (hgt[rn + c] - hgt[rs + c]);",
      "float dy = 0.5f * (hgt[rs + c] - hgt[rn + c]);", BUMP, "normal map green flipped"),
    M("B08", "kernels/bump.cl", "int cw = c > 0 ? c - 1 : cltex_wrap(-1, w)",
      "int cw = c > 1 ? c - 1 : cltex_wrap(-1, w)", BUMP, "normal map: column 1 wraps"),
    M("B09", "kernels/bump.cl", "const float wc = 0.25f, we = 0.125f;",
      "const float wc = 0.125f, we = 0.25f;", BUMP, "normal map Sobel weights swapped"),
    # noise.cl and perlin.h
    M("N01", "kernels/perlin.h", "(t * REAL_C(6.0) - REAL_C(15.0))", "(t * REAL_C(6.0) + REAL_C(15.0))",
      NOISE, "fade polynomial sign"),
    M("N02", "kernels/perlin.h", "((h == 12 || h == 14) ? x : z), u);",
      "((h == 12 || h == 13) ? x : z), u);", NOISE, "grad(): Perlin's 12/14 special case"),
    M("N03", "kernels/perlin.h", "int vy = h < 4;", "int vy = h <= 4;", NOISE,
      "gradient vector table off by one"),
    M("N04", "kernels/perlin.h", "cltex_dfade(y) * CLTEX_LERP(w, a1 - a0, a3 - a2);",
      "cltex_dfade(y) * CLTEX_LERP(w, a0 - a1, a3 - a2);", NOISE, "d/dy of the blend: a sign"),
    M("N05", "kernels/perlin.h", "real n01 = cltex_grad(p[AB] | CLTEX_HLINK(n10), x + CLTEX_LINK(n10),",
      "real n01 = cltex_grad(p[AB] | CLTEX_HLINK(n10), x1 + CLTEX_LINK(n10),", NOISE,
      "2D corner (0, 1) with the x of corner (1, 1)"),
    M("N06", "kernels/noise.cl", "int i1 = (c) + 1 == (per) ? 0 : ((c) + 1) & 255;",
      "int i1 = (c) == (per) ? 0 : ((c) + 1) & 255;", NOISE, "periodic wrap off by one"),
    M("N07", "kernels/noise.cl", "(r) = s_ - k_; (c) = ((c) * ilac + (int)k_) & 255; }",
      "(r) = s_ - k_; (c) = ((c) * ilac - (int)k_) & 255; }", NOISE, "octave cell carry sign"),
    M("N08", "kernels/noise.cl", "real dw = sgn * weight * scale;", "real dw = weight * scale;",
      NOISE, "turbulence gradient without the sign"),
    M("N09", "kernels/noise.cl", "real ridge = ridge_offset - sgn * n;",
      "real ridge = ridge_offset + sgn * n;", NOISE, "ridged: offset + |n|"),
    M("N10", "kernels/noise.cl", "*dx = half_cos * (REAL_C(2.0) * CLTEX_PI *",
      "*dx = half_cos * (CLTEX_PI *", NOISE, "marble d/dx: pi for 2 pi"),
    M("N11", "kernels/noise.cl", "sum += (weight - weight * keep) * octave_mean;",
      "sum += (weight * keep) * octave_mean;", NOISE, "band limit: the faded part's mean"),
    M("N12", "kernels/noise.cl", "real ry = cltex_split(ofy + fj * sxy, fi * syy",
      "real ry = cltex_split(ofy + fi * sxy, fj * syy", NOISE, "image grid: rows and columns swapped in y"),
    M("N13", "kernels/noise.cl", "real inv = rho > 0 ? (real)(rings / rho) : REAL_C(0.0);",
      "real inv = rho > 0 ? (real)(rho / rings) : REAL_C(0.0);", NOISE, "wood gradient: rings / rho"),
    # gbuffer.cl
    M("G01", "kernels/gbuffer.cl", "float dx = (float)(col - tri_i[t]),",
      "float dx = (float)(col - tri_i[T + t]),", RAST, "x offset from the origin row"),
    M("G02", "kernels/gbuffer.cl", "float q1 = a1 * dx + b1 * dy + tri_q[5 * T + t];",
      "float q1 = a1 * dx + b1 * dy + tri_q[4 * T + t];", RAST, "barycentric constant off by one plane"),
    M("G03", "kernels/gbuffer.cl", "int smooth = n2 > 1e-24f;", "int smooth = n2 < 1e-24f;", RAST,
      "face normal where the smooth one exists"),
    M("G04", "kernels/gbuffer.cl", "ux -= du * nx;", "ux += du * nx;", RAST,
      "p_u projection sign in x"),
    M("G05", "kernels/gbuffer.cl", "(uvs ? nx : -fx);", "(uvs ? nx : fx);", RAST,
      "orthographic view_dir x sign"),
    M("G06", "kernels/gbuffer.cl", "float depth = persp ? inv :", "float depth = persp ? S :", RAST,
      "perspective depth 1 / S"),
    M("G07", "kernels/gbuffer.cl", "float x0 = (a0 - w0 * sa) * inv,", "float x0 = (a0 + w0 * sa) * inv,",
      RAST, "footprint d beta_0 / dx sign"),
    M("G08", "kernels/gbuffer.cl", "hit ? GB_MIX(y0, y1, y2, 7) : z)", "hit ? GB_MIX(x0, x1, x2, 7) : z)",
      RAST, "duv_dy's v from the x footprint"),
    # shade.cl
    M("S01", "kernels/shade.cl", "float ndl = nx * lx + ny * ly + nz * lz;",
      "float ndl = nx * lx + ny * ly - nz * lz;", SHADE, "n . L sign of z"),
    M("S02", "kernels/shade.cl", "float spec = ndl > 0.0f ?", "float spec = ndl >= 0.0f ?", SHADE,
      "highlight on the unlit side (n . L clamped to 0)"),
    M("S03", "kernels/shade.cl", "fall = inv * inv;", "fall = inv;", SHADE,
      "point light falls off as 1 / d"),
    M("S04", "kernels/shade.cl", "float hx = lx + vx,", "float hx = lx - vx,", SHADE,
      "half vector x sign"),
    M("S05", "kernels/shade.cl", "cb += fall * L[6] * (ab * ndl + spec);",
      "cb += fall * L[5] * (ab * ndl + spec);", SHADE, "blue lit by the light's green"),
    M("S06", "kernels/shade.cl", "ag = cltex_srgb_to_linear(cltex_bilinear_fetch(alb + plane,",
      "ag = cltex_srgb_to_linear(cltex_bilinear_fetch(alb + 2 * plane,", SHADE,
      "texture green read from the blue plane"),
    # Python: the probe's bugs outside the kernels
    M("P01", "cltex/raster_scan.py", "tie = (ody < 0) | ((ody == 0) & (odx > 0))",
      "tie = (ody < 0) | ((ody == 0) & (odx < 0))", RAST,
      "tie rule: horizontal shared edges go to the other triangle"),
    M("P02", "cltex/raster_scan.py", "tie = (ody < 0) | ((ody == 0) & (odx > 0))",
      "tie = (ody <= 0)", RAST, "tie rule: horizontal edges win on both sides"),
    M("P03", "cltex/raster_uv.py", "src = dilate(src, w, h, margin)",
      "src = dilate(src, h, w, margin)", RAST + ("tests/test_bake_tiles.py", "tests/test_bake.py"),
      "uv margin on a W x H grid"),
    M("P04", "cltex/runtime.py", "prg = self._from_binary(cached, build_options)",
      "prg = None", ("tests/test_runtime.py",), "binary cache never read"),
    M("P05", "cltex/runtime.py", 'ident = "\\0".join([source, " ".join(options), d.name,',
      'ident = "\\0".join([source, d.name,', ("tests/test_runtime.py",),
      "binary cache key without the build options"),
    M("P06", "cltex/raster.py", "shifts = [(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1),",
      "shifts = [(1, 1), (0, 1), (0, -1), (1, 0), (-1, 0),", RAST,
      "uv margin: a diagonal neighbour before the edge ones"),
    M("P07", "cltex/noise.py", 'return 2.0 ** 24, "fractional lacunarity"',
      'return 2.0 ** 31, "fractional lacunarity"', NOISE,
      "fractional lacunarity accepted past 2^24 cells (wrong values)"),
]


def make_copy(dst: Path) -> None:
    """The tree at ``dst`` with its own cltex/kernels package."""
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(ROOT, dst, ignore=shutil.ignore_patterns(
        ".git", "__pycache__", "*.pyc", ".pytest_cache", ".venv", "*.png", "*.exr", "*.hdr"),
        symlinks=True)
    kdir = dst / "cltex" / "kernels"
    kdir.mkdir(exist_ok=True)
    for src in (ROOT / "kernels").iterdir():
        if src.suffix in (".cl", ".h"):
            shutil.copy2(src, kdir / src.name)
    (kdir / "__init__.py").write_text("")


def mutate(copy: Path, m: Mutant) -> bool:
    """Apply ``m`` in ``copy``; False when its text is not found exactly once."""
    rel = m.path
    if rel.startswith("kernels/"):
        rel = "cltex/" + rel            # the copy's own kernels package
    target = copy / rel
    text = target.read_text()
    if text.count(m.old) != 1:
        return False
    target.write_text(text.replace(m.old, m.new))
    return True


def environment(copy: Path, cache: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy)
    env["CLTEX_CACHE_DIR"] = str(cache)
    env.pop("PYTEST_ADDOPTS", None)
    return env


def check_kernel_dir(copy: Path, cache: Path) -> None:
    out = subprocess.run([sys.executable, "-c", "import cltex.runtime as r; print(r.kernel_dir())"],
                         cwd=copy, env=environment(copy, cache), capture_output=True, text=True)
    got = out.stdout.strip()
    if not got.startswith(str(copy)):
        sys.exit(f"the copy's kernels are not used: kernel_dir() = {got!r} {out.stderr[-500:]}")


def run_tests(copy: Path, cache: Path, tests, timeout: float):
    """(status, first failing test or '', seconds): status 'passed', 'failed', 'timeout'."""
    cmd = [sys.executable, "-m", "pytest", *tests, "-x", "-q", "-rf", "-p", "no:cacheprovider"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=copy, env=environment(copy, cache), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)          # the pytest process group this function started
        proc.communicate()
        return "timeout", "", time.perf_counter() - t0
    dt = time.perf_counter() - t0
    if proc.returncode == 0:
        return "passed", "", dt
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", out, re.MULTILINE)
    if failed:
        why = failed[0]
    elif proc.returncode < 0:
        why = f"crash (signal {-proc.returncode})"
    else:
        why = f"exit {proc.returncode}: " + (out.strip().splitlines() or [""])[-1][:80]
    return "failed", why, dt


def load_results(path: Path) -> dict:
    """{mutant id: {"status", "why", "seconds", "when"}} of earlier runs."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def report(rows, args, elapsed: float) -> str:
    lines = ["# Mutation testing: hand-picked one-line mutants", "",
             "Command: `python bench/mutants.py` (every mutant; each row is dated by the run "
             "that made it, a run of `--only` ids replaces theirs; the last run: "
             f"`{' '.join(args) or '(no options)'}`, {elapsed / 60:.1f} min on this machine). "
             "Each mutant is one edit in a scratch copy "
             "of the tree (its own `cltex/kernels` and `CLTEX_CACHE_DIR`); only the test files "
             "that exercise the edited code run, with `-x`. Killed: a test failed, crashed or "
             "timed out. Equivalent mutants (no accepted input tells them apart) are left out "
             "of the rates, with the reason.", "",
             "| file | mutants | killed | equivalent | kill rate (non-equivalent) |",
             "| --- | ---: | ---: | ---: | ---: |"]
    by = {}
    for m, status, why, dt, _ in rows:
        by.setdefault(m.path, []).append((m, status))
    tot_n = tot_k = 0
    for path, items in by.items():
        eq = sum(1 for m, _ in items if m.equivalent)
        ne = [(m, s) for m, s in items if not m.equivalent and s != "stale"]
        k = sum(1 for _, s in ne if s != "passed")
        tot_n += len(ne)
        tot_k += k
        rate = f"{100 * k / len(ne):.0f}%" if ne else "-"
        lines.append(f"| {path} | {len(items)} | {k} | {eq} | {rate} |")
    lines.append(f"| **all** | {len(rows)} | {tot_k} | "
                 f"{sum(1 for r in rows if r[0].equivalent)} | "
                 f"**{100 * tot_k / max(tot_n, 1):.0f}%** |")
    lines += ["", "| id | file | bug | result | by | s | run |",
              "| --- | --- | --- | --- | --- | ---: | --- |"]
    for m, status, why, dt, when in rows:
        res = {"failed": "killed", "timeout": "killed (timeout)", "passed": "SURVIVED",
               "stale": "stale (text not found)"}[status]
        if m.equivalent:
            res += " (equivalent: " + m.equivalent + ")"
        what = m.what.replace("|", "\\|")
        lines.append(f"| {m.id} | {m.path} | {what} | {res} | {why.replace('|', '/')} | "
                     f"{dt:.0f} | {when} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="comma-separated mutant ids")
    ap.add_argument("--timeout", type=float, default=240.0, help="seconds per mutant")
    ap.add_argument("--scratch", default="/tmp/cltex-mutants", help="folder for the copies")
    ap.add_argument("--out", default=str(ROOT / "bench" / "RESULTS_mutation.md"))
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args(argv)
    chosen = MUTANTS
    if a.only:
        want = set(a.only.split(","))
        chosen = [m for m in MUTANTS if m.id in want]
    if a.list:
        for m in chosen:
            print(f"{m.id}  {m.path:22s} {m.what}")
        return 0
    scratch = Path(a.scratch)
    scratch.mkdir(parents=True, exist_ok=True)
    copy = scratch / "tree"
    t_all = time.perf_counter()
    rows = []
    for m in chosen:
        make_copy(copy)
        cache = scratch / f"cache-{m.id}"
        shutil.rmtree(cache, ignore_errors=True)
        if not rows:
            check_kernel_dir(copy, cache)
        if not mutate(copy, m):
            rows.append((m, "stale", "", 0.0))
            print(f"{m.id} stale: {m.old!r} not found exactly once in {m.path}", flush=True)
            continue
        status, why, dt = run_tests(copy, cache, m.tests, a.timeout)
        shutil.rmtree(cache, ignore_errors=True)
        rows.append((m, status, why, dt))
        word = {"failed": "killed", "timeout": "killed (timeout)", "passed": "SURVIVED"}[status]
        print(f"{m.id} {word:16s} {dt:6.1f} s  {m.path}: {m.what}  {why}", flush=True)
    elapsed = time.perf_counter() - t_all
    store = scratch / "results.json"
    saved = load_results(store)
    today = time.strftime("%Y-%m-%d %H:%M")
    for m, status, why, dt in rows:
        saved[m.id] = {"status": status, "why": why, "seconds": round(dt, 1), "when": today}
    store.write_text(json.dumps(saved, indent=1))
    every = [(m, saved[m.id]["status"], saved[m.id]["why"], saved[m.id]["seconds"],
              saved[m.id]["when"]) for m in MUTANTS if m.id in saved]
    shown = [x for x in (sys.argv[1:] if argv is None else argv)]
    out = Path(a.out)
    kept = out.read_text().split(KEEP, 1) if out.is_file() else []
    tail = KEEP + kept[1] if len(kept) == 2 else ""
    out.write_text(report(every, shown, elapsed) + ("\n" + tail if tail else ""))
    killed = sum(1 for _, s, _, _ in rows if s in ("failed", "timeout"))
    print(f"{killed} of {len(rows)} killed in {elapsed / 60:.1f} min; report: {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
