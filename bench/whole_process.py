"""Every cltex command as a user runs it, the whole process, paired with the peer a user
would pick instead (issue 12, item 1): interleaved rounds, each side once per round in
alternating order, wall clock and the child's user + system CPU, medians. Warm kernel caches
(warm-up rounds first); Python's bytecode cache is allowed (PYTHONDONTWRITEBYTECODE is unset
for the runs).

    python bench/whole_process.py [--runs N] [--only render,envmap,...] [--json FILE]

Pairs (each side writes its own PNG of the same size):
  noise      cltex noise --size 1024 --z 0.5 --no-band-limit   | FastNoiseSIMD 3D fBm slice
  normalmap  cltex normalmap h2048.png                        | NumPy central differences
  envmap     cltex envmap convert cross.png --to latlong 1024  | py360convert.c2e + OpenCV
  render     cltex render (the default scene, 1024^2)          | GLSL on Mesa llvmpipe
  bake       cltex bake: the sphere albedo, then the normal    | Blender Cycles bake (bpy)
             job of examples/bake.toml (1024x512), one job per process on each side
  bump       cltex bump (the orange-peel sphere, 1024^2)       | (no peer: reported alone)

Interpreters: cltex's console script beside this checkout's .venv (--cltex to change); the
peers from --peers-python (default /work/peers-venv/bin/python) and --bpy-python (default
/work/bpy-venv/bin/python). A pair whose peer is missing is run alone and says so.
Prints one line per pair (medians, ratio) and a Markdown table.
"""
import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PEERS = ROOT.parent / "shared" / "peers"
if not PEERS.exists():
    PEERS = Path("/work/shared/peers")


def median(v):
    v = sorted(v)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def paired(cmds: dict, runs: int, cwd: Path, warmup: int = 2) -> dict:
    """Interleaved rounds (each command once per round, the order alternating), so load
    drift on a shared machine hits both sides alike, which hyperfine's back-to-back blocks
    do not: {name: (median wall s, median user+sys CPU s)}."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    names = list(cmds)
    wall = {k: [] for k in names}
    cpu = {k: [] for k in names}
    for r in range(warmup + runs):
        for k in (names if r % 2 == 0 else names[::-1]):
            t0 = time.perf_counter()
            p = subprocess.Popen(shlex.split(cmds[k]), cwd=cwd, env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            _, status, ru = os.wait4(p.pid, 0)
            dt = time.perf_counter() - t0
            if os.waitstatus_to_exitcode(status) != 0:
                raise SystemExit(f"{k}: `{cmds[k]}` failed: {p.stderr.read().decode()[-400:]}")
            p.stderr.close()
            if r >= warmup:
                wall[k].append(dt)
                cpu[k].append(ru.ru_utime + ru.ru_stime)
    return {k: (median(wall[k]), median(cpu[k])) for k in names}


def have(python: str, module: str) -> bool:
    return Path(python).exists() and subprocess.run(
        [python, "-c", f"import {module}"], capture_output=True).returncode == 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--only", default="")
    ap.add_argument("--json", default="")
    ap.add_argument("--cltex", default=str(ROOT / ".venv" / "bin" / "cltex"))
    ap.add_argument("--peers-python", default="/work/peers-venv/bin/python")
    ap.add_argument("--bpy-python", default="/work/bpy-venv/bin/python")
    a = ap.parse_args()
    cl, pp, bp = a.cltex, a.peers_python, a.bpy_python
    py = str(Path(cl).parent / "python")
    only = set(a.only.split(",")) - {""}
    work = Path(tempfile.mkdtemp(prefix="cltex-whole-"))
    rows = []
    try:
        subprocess.run([py, "-c", "import numpy as np; from PIL import Image; "
                        "from cltex import envmap; "
                        "envmap.save(envmap.procedural('sky', 512), 'cross.png'); "
                        "r = np.random.default_rng(0); "
                        "Image.fromarray((r.random((2048, 2048)) * 65535).astype(np.uint16)).save('h2048.png')"],
                       cwd=work, check=True)
        (work / "albedo.toml").write_text(
            '[[jobs]]\nkind = "albedo"\nmesh = "sphere"\nmargin = 16\nsize = [1024, 512]\n'
            'noise = { pattern = "fbm", octaves = 4, frequency = 3.0 }\n'
            'colors = [[0.50, 0.10, 0.005], [0.85, 0.28, 0.02]]\noutput = "albedo.png"\n')
        (work / "normal.toml").write_text(
            '[[jobs]]\nkind = "normal"\nmesh = "sphere"\nmargin = 16\nsize = [1024, 512]\n'
            'noise = { octaves = 3, frequency = 8.0 }\nstrength = 0.03\noutput = "normal.png"\n')
        pairs = {
            "noise": (f"{cl} noise --size 1024 --z 0.5 --no-band-limit -o n.png",
                      (pp, "pyfastnoisesimd", f"{pp} {ROOT}/bench/peers/fns_noise_png.py n_peer.png 1024")),
            "normalmap": (f"{cl} normalmap h2048.png -o nm.png",
                          (pp, "PIL", f"{pp} {ROOT}/bench/peers/numpy_normalmap.py h2048.png nm_peer.png")),
            "envmap": (f"{cl} envmap convert cross.png ll.png --to latlong --size 1024",
                       (pp, "py360convert", f"{pp} {ROOT}/bench/peers/py360_convert.py cross.png ll_peer.png 1024")),
            "render": (f"{cl} render -o r.png",
                       (pp, "moderngl", f"{pp} {PEERS}/gl/glsl_scene.py --out r_peer.png")),
            "bake albedo": (f"{cl} bake albedo.toml -q",
                            (bp, "bpy", f"{bp} {PEERS}/blender/blender_bake.py --jobs albedo --out {work}/bl")),
            "bake normal": (f"{cl} bake normal.toml -q",
                            (bp, "bpy", f"{bp} {PEERS}/blender/blender_bake.py --jobs normal --out {work}/bl")),
            "bump": (f"{cl} bump --size 1024 -o b.png", None),
        }
        for name, (mine, peer) in pairs.items():
            if only and name.split()[0] not in only and name not in only:
                continue
            cmds = {"cltex": mine}
            note = ""
            if peer is None:
                note = "no peer"
            elif have(peer[0], peer[1]):
                cmds["peer"] = peer[2]
            else:
                note = f"peer not installed ({peer[1]} in {peer[0]})"
            # Blender takes seconds per run: fewer runs for the bake pairs
            runs = max(3, a.runs // 3) if name.startswith("bake") else a.runs
            res = paired(cmds, runs, work, warmup=1 if name.startswith("bake") else 2)
            m = {k: v[0] for k, v in res.items()}
            c = {k: v[1] for k, v in res.items()}
            ratio = m["cltex"] / m["peer"] if "peer" in m else None
            rows.append({"command": name, "cltex_s": m["cltex"], "peer_s": m.get("peer"),
                         "ratio": ratio, "cltex_cpu_s": c["cltex"], "peer_cpu_s": c.get("peer"),
                         "note": note, "runs": runs})
            print(f"{name:12s} cltex {m['cltex']:.3f} s (CPU {c['cltex']:.3f})" +
                  (f"  peer {m['peer']:.3f} s (CPU {c['peer']:.3f})  cltex/peer {ratio:.2f}"
                   if ratio else f"  ({note})"), flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print("\n| command (whole process, warm, median of interleaved runs) | cltex: wall (CPU) | "
          "peer: wall (CPU) | cltex / peer, wall |")
    print("|---|---:|---:|---:|")
    for r in rows:
        peer = f"{r['peer_s']:.3f} s ({r['peer_cpu_s']:.2f})" if r["peer_s"] else r["note"]
        ratio = f"{r['ratio']:.2f}" if r["ratio"] else "-"
        print(f"| {r['command']} ({r['runs']} runs) | {r['cltex_s']:.3f} s ({r['cltex_cpu_s']:.2f}) "
              f"| {peer} | {ratio} |")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
