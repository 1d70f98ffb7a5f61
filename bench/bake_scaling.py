"""Time and peak memory of whole processes against texture size: ``cltex bake`` (one
albedo and one normal job per process, bench/bake_production.toml's two jobs at N x N),
Blender's Cycles bake of the same jobs (../shared/peers/blender/blender_bake.py), and
``cltex render --size N``. Each run is its own child process, timed from spawn to exit
(wall clock) with its peak resident memory from ``os.wait4`` (ru_maxrss of that child
alone), PYTHONDONTWRITEBYTECODE unset (as a user's shell has it).

    .venv/bin/python bench/bake_scaling.py [--sizes 512,1024,2048,4096,8192]
        [--blender-max 4096] [--render-max 4096] [--repeat 1] [--out DIR]
        [--write-jobs DIR]

Writes bench/bake_scaling.json and bench/bake_scaling.png (log-log: seconds and peak MB
against texels; the dotted lines: slope 1, linear cost, and the 8-bit RGB output's own
size), and prints a table; the baked files go to a temporary folder in DIR (default
bench/out/, removed after). ``--write-jobs DIR`` only writes the one-job batch files
(albedo_WxH.toml, normal_WxH.toml) of the production sizes for pairing with hyperfine.
The median of ``--repeat`` runs is kept (time and memory of that run).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PRODUCTION = ROOT / "bench" / "bake_production.toml"
BLENDER_PY = Path(os.environ.get("BPY_PYTHON", "/work/bpy-venv/bin/python"))
BLENDER_SCRIPT = ROOT.parent.parent / "shared" / "peers" / "blender" / "blender_bake.py"
if not BLENDER_SCRIPT.is_file():
    BLENDER_SCRIPT = Path("/work/shared/peers/blender/blender_bake.py")
CLTEX = Path(sys.executable).with_name("cltex")


def job_toml(kind: str, w: int, h: int, out_name: str) -> str:
    """A batch file of one job: the production file's job of ``kind`` at w x h."""
    text = PRODUCTION.read_text()
    head, *jobs = text.split("[[jobs]]")
    job = next(j for j in jobs if f'kind = "{kind}"' in j)
    job = re.sub(r"size = \[\d+, \d+\]", f"size = [{w}, {h}]", job)
    job = re.sub(r'output = "[^"]*"', f'output = "{out_name}"', job)
    return head + "[[jobs]]" + job


def run(cmd, cwd=None) -> tuple[float, float]:
    """(wall seconds, peak resident MB) of one child process running ``cmd``."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE)
    _, status, ru = os.wait4(p.pid, 0)
    secs = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    err = p.stderr.read().decode(errors="replace")
    if p.returncode:
        raise SystemExit(f"{' '.join(map(str, cmd))}: exit {p.returncode}\n{err[-2000:]}")
    return secs, ru.ru_maxrss / 1024.0


def median_run(cmd, repeat, cwd=None):
    runs = sorted((run(cmd, cwd) for _ in range(repeat)), key=lambda r: r[0])
    return runs[len(runs) // 2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="512,1024,2048,4096,8192")
    ap.add_argument("--blender-max", type=int, default=4096)
    ap.add_argument("--render-max", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out"))
    ap.add_argument("--chart", default=str(ROOT / "bench" / "bake_scaling.png"))
    ap.add_argument("--json", default=str(ROOT / "bench" / "bake_scaling.json"))
    ap.add_argument("--write-jobs", default="")
    ap.add_argument("--skip", default="", help="series to leave out: bake,blender,render")
    args = ap.parse_args()
    if args.write_jobs:
        d = Path(args.write_jobs)
        d.mkdir(parents=True, exist_ok=True)
        for kind, (w, h) in (("albedo", (8192, 4096)), ("normal", (4096, 2048))):
            (d / f"{kind}_{w}x{h}.toml").write_text(job_toml(kind, w, h, f"{kind}_{w}x{h}.png"))
        print(f"wrote {d}/albedo_8192x4096.toml, {d}/normal_4096x2048.toml")
        return
    sizes = [int(s) for s in args.sizes.split(",")]
    skip = set(args.skip.split(",")) - {""}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="bake_scaling_", dir=out))
    rows = []

    def record(series, n, secs, mb):
        rows.append({"series": series, "size": [n, n], "texels": n * n, "seconds": secs,
                     "peak_mb": mb})
        print(f"{series:24s} {n:5d}^2  {secs:8.2f} s  {mb:8.0f} MB", flush=True)

    # warm the kernel cache (a user's second run); not recorded
    (work / "warm.toml").write_text(job_toml("normal", 64, 64, "warm.png"))
    run([CLTEX, "bake", work / "warm.toml", "-j", "1", "-q"])
    (work / "warm_a.toml").write_text(job_toml("albedo", 64, 64, "warm_a.png"))
    run([CLTEX, "bake", work / "warm_a.toml", "-j", "1", "-q"])
    for n in sizes:
        for kind in ("albedo", "normal"):
            if "bake" not in skip:
                f = work / f"{kind}_{n}.toml"
                f.write_text(job_toml(kind, n, n, f"{kind}_{n}.png"))
                record(f"cltex bake {kind}", n, *median_run(
                    [CLTEX, "bake", f, "-j", "1", "-q"], args.repeat))
            if "blender" not in skip and n <= args.blender_max and BLENDER_PY.is_file():
                record(f"blender bake {kind}", n, *median_run(
                    [BLENDER_PY, BLENDER_SCRIPT, "--jobs", kind, "--size", f"{n}x{n}",
                     "--out", work / "blender"], args.repeat))
        if "render" not in skip and n <= args.render_max:
            record("cltex render", n, *median_run(
                [CLTEX, "render", "--size", str(n), "-o", work / f"render_{n}.png"],
                args.repeat))
    result = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "machine": f"{os.cpu_count()} CPUs", "repeat": args.repeat,
              "note": "whole processes, wall seconds and ru_maxrss (os.wait4)", "runs": rows}
    Path(args.json).write_text(json.dumps(result, indent=1))
    shutil.rmtree(work, ignore_errors=True)
    chart(rows, Path(args.chart))
    print(f"wrote {args.json}, {args.chart}")


def chart(rows, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = {"cltex bake albedo": ("C1", "o-"), "cltex bake normal": ("C0", "o-"),
              "blender bake albedo": ("C1", "s--"), "blender bake normal": ("C0", "s--"),
              "cltex render": ("C2", "^-")}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    for ax, key, label in ((axes[0], "seconds", "whole process, s"),
                           (axes[1], "peak_mb", "peak resident memory, MB")):
        for series, (color, style) in styles.items():
            pts = sorted((r["texels"], r[key]) for r in rows if r["series"] == series)
            if pts:
                ax.plot(*zip(*pts), style, color=color, label=series, ms=4)
        xs = sorted({r["texels"] for r in rows})
        if xs and key == "seconds":
            base = [r for r in rows if r["series"] == "cltex bake albedo"]
            if base:
                x0, y0 = max((r["texels"], r[key]) for r in base)
                ax.plot([xs[0], x0], [y0 * xs[0] / x0, y0], ":", color="gray",
                        label="linear (slope 1)")
        if key == "peak_mb":
            ax.plot(xs, [3 * x / 2 ** 20 for x in xs], ":", color="gray",
                    label="the 8-bit RGB output itself")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("texels (pixels for render), N x N")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    fig.suptitle("cltex bake / render and Blender's Cycles bake: sphere albedo and normal jobs, "
                 "one job per process", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)


if __name__ == "__main__":
    main()
