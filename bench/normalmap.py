"""What a tangent-space normal map costs a render (issue 16): the default scene at 1024^2
with the orange sphere's bump noise replaced by a normal map (``normal_image``), against
the same scene with neither, and the default scene (its bump noise) for scale.

Whole process (``cltex render scene.toml``, PYTHONDONTWRITEBYTECODE unset: bytecode cached
as a user has it; warm kernel caches), interleaved rounds (``whole_process.paired``):
median wall and user + system CPU. Then one ``--timings`` line per scene.

    python bench/normalmap.py [--runs N] [--out DIR] [--cltex PATH]
    python bench/normalmap.py --api      # normalmap.perturb, host arrays in and out

--api: ``normalmap.perturb`` at the 143k pixels a 1024^2 view of the 96 x 48 uv sphere
shows (faces, barycentrics, uv from ``raster.rasterize``), the 1024 x 512 map: the
one-off call (first after import: the mesh's MikkTSpace table, the program's load from
the binary cache, the uploads) and repeated calls (median of 9), in points/s.

The map: a 1024 x 512 PNG, 8-bit (map8) and 16-bit (map16: read through OpenCV, whose
import is part of its cost), of raised tiles with a dimple each (24 x 12 over the uv
sphere), made from a height image by ``bump.normal_map``; the renders are written to
DIR/map8.png, DIR/map16.png (look at them).
"""
import argparse
import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from whole_process import paired  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

ORANGE = """[materials.orange]
albedo_noise = { octaves = 4, frequency = 3.0, lattice = "hash" }
albedo_colors = [[0.50, 0.10, 0.005], [0.85, 0.28, 0.02]]
specular = 0.35
shininess = 40.0
"""


def tiles_map(path: Path, bits: int, w: int = 1024, h: int = 512) -> None:
    from cltex import bump, imageio

    u = (np.arange(w) + 0.5) / w
    v = 1 - (np.arange(h) + 0.5) / h
    U, V = np.meshgrid(u, v)
    fu, fv = (U * 24) % 1, (V * 12) % 1
    edge = np.minimum(np.minimum(fu, 1 - fu), np.minimum(fv, 1 - fv))
    height = np.clip(edge / 0.08, 0, 1)
    r2 = (fu - 0.5) ** 2 + (fv - 0.5) ** 2
    height -= 0.5 * np.sqrt(np.clip(0.06 - r2, 0, None) / 0.06)
    imageio.write_image(path, bump.normal_map(height.astype(np.float32), strength=0.003), bits=bits)


def api() -> int:
    import time

    from cltex import normalmap, raster
    from cltex.camera import Camera
    from cltex.render_prepare import object_mesh
    from cltex.scene import CameraSpec, ObjectSpec

    t0 = time.perf_counter()
    h = (np.arange(512)[:, None] % 37 + np.arange(1024)[None, :] % 23) / 60.0
    from cltex import bump
    img = bump.normal_map(h.astype(np.float32), strength=0.01)
    m = object_mesh(ObjectSpec(mesh="sphere", translate=(-1.05, 0, 0.75), scale=0.75))
    c = CameraSpec()
    gb, hits = raster.rasterize(m, Camera(c.eye, c.target, c.up, c.fov), 1024, footprint=True)
    tri = hits.triangle.ravel()
    pix = np.flatnonzero(tri >= 0)
    f, b, uv = tri[pix], hits.bary.reshape(-1, 3)[pix], gb.uv.reshape(-1, 2)[pix]
    print(f"setup (not timed) {time.perf_counter() - t0:.3f} s, {len(pix)} points")
    t = time.perf_counter()
    normalmap.perturb(m, f, b, uv, img)
    one = time.perf_counter() - t
    reps = []
    for _ in range(9):
        t = time.perf_counter()
        normalmap.perturb(m, f, b, uv, img)
        reps.append(time.perf_counter() - t)
    rep = sorted(reps)[4]
    print(f"one-off {one * 1e3:.1f} ms ({len(pix) / one / 1e6:.2f} M points/s), "
          f"repeated {rep * 1e3:.1f} ms ({len(pix) / rep / 1e6:.1f} M points/s)")
    return 0


def main() -> int:
    if "--api" in sys.argv:
        return api()
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--out", default="/tmp/cltex-normalmap-bench")
    ap.add_argument("--cltex", default=str(ROOT / ".venv" / "bin" / "cltex"))
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    tiles_map(out / "tiles8.png", 8)
    tiles_map(out / "tiles16.png", 16)
    scenes = {"nomap": ORANGE, "map8": ORANGE + 'normal_image = "tiles8.png"\n',
              "map16": ORANGE + 'normal_image = "tiles16.png"\n', "bump": ""}
    for name, mat in scenes.items():
        (out / f"{name}.toml").write_text(f'{mat}[output]\npath = "{name}.png"\n')
    cmds = {k: f"{a.cltex} render {k}.toml" for k in scenes}
    res = paired(cmds, a.runs, out)
    for k, (wall, cpu) in res.items():
        print(f"{k:6s} wall {wall:.3f} s  cpu {cpu:.3f} s  "
              f"({wall / res['nomap'][0]:.2f}x, cpu {cpu / res['nomap'][1]:.2f}x of nomap)")
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    for k in scenes:
        got = subprocess.run(shlex.split(cmds[k]) + ["--timings"], cwd=out, env=env,
                             capture_output=True, text=True, check=True).stdout
        print(k, " ".join(got.split()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
