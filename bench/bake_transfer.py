"""Issue 16's exact case: a low-poly sphere carrying a normal map baked from a high-poly
sculpt, against the sculpt rendered directly, both against the float64 ray-traced truth.

The sculpt is examples/make_highpoly.py's: the unit sphere displaced by the analytic
h(d) = A cos(K d_x) cos(K d_y) cos(K d_z), whose every normal is known. Per pixel of a
view (``VIEW``, ``--width``), the truth is the analytic surface's normal where the pixel's
ray meets it (float64: marched in steps of 0.004 from the bounding sphere, then bisected).

* high-poly direct: the 204k-triangle sculpt rasterised (its interpolated vertex normals);
* low-poly + map: the 2.2k-triangle target rasterised and its normals read from the baked
  8-bit tangent map by the renderer's own normal-map pass (``cltex.normalmap.perturb``,
  kernels/normalmap.cl: bilinear at the pixel's uv, the target's MikkTSpace frame at the
  pixel's face and barycentrics, as glTF and Blender read a map), for bakes of W x W/2 texels (``--sizes``) and k x k jittered
  samples per texel (``--ks``), and as 16-bit PNGs (k = 1), each timed as the whole ``cltex.bake.run_batch`` call
  (meshes from files, one job, warm kernels: the in-process figure).
* Blender (peer): a map Blender 5.0 baked from the same meshes (``--blender PNG``, e.g.
  docs/highpoly_blender_tangent.png from bench/peers/blender_highpoly.py), read the same
  way, at its bake time (``--blender-seconds``).

Two errors, the angle (degrees) between a pixel's normal and

* view truth: the analytic normal where the pixel's own ray meets the sculpt. A normal
  map moves no surface: the low-poly pixel shows the sculpt's normal from the point its
  bake ray found (along the target's normal), not from where the eye's ray meets the
  sculpt, and that parallax is a floor no bake resolution lowers (the method's limit);
* bake truth: the analytic normal where the bake's ray from the pixel's low-poly point
  (inward along its normal from the extrusion) meets the sculpt: what the map should hold
  there, the error the baker controls;

over the pixels all of them show, away from the silhouette (``--edge`` pixels), mean
and 95th percentile. Chart: docs/study_highpoly.png (both errors against bake time, one
line per k).

    python bench/bake_transfer.py [--width 512] [--sizes 256 512 1024 2048] [--ks 1 2 4]
        [--blender docs/highpoly_blender_tangent.png --blender-seconds 4.1] [--json F]
    python bench/bake_transfer.py --montage    # docs/highpoly.png from examples/ outputs

--montage: the README's figure: examples/highpoly_render.png (``cltex render
examples/highpoly_scene.toml``) above the maps of ``cltex bake examples/highpoly.toml``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cltex import bake, raster  # noqa: E402
from cltex.gbuffer import Camera  # noqa: E402
from cltex.imageio import read_image  # noqa: E402
from cltex.mesh import load_mesh  # noqa: E402

_spec = importlib.util.spec_from_file_location("make_highpoly", ROOT / "examples" / "make_highpoly.py")
mh = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mh)

VIEW = Camera(eye=(0.0, -3.2, 1.2), target=(0.0, 0.0, 0.0), fov=40.0)


def truth(width: int):
    """(mask (H, W), normals (H, W, 3)) of the analytic surface seen through VIEW."""
    cam = VIEW
    gb, _ = raster.rasterize(load_mesh_sphere(), cam, width, width)   # only for ray dirs
    eye = np.asarray(cam.eye, np.float64)
    d = -np.asarray(gb.view_dir, np.float64).reshape(-1, 3)
    hit0 = (gb.mask > 0.5).reshape(-1)
    d = d[hit0]
    # enter the bounding sphere of radius 1 + A
    R = 1.0 + mh.AMPLITUDE + 1e-3
    b = d @ eye
    c = eye @ eye - R * R
    t = -b - np.sqrt(np.maximum(b * b - c, 0))
    f = lambda t: np.linalg.norm(eye + t[:, None] * d, axis=1) - (  # noqa: E731
        1 + mh.height(_unit(eye + t[:, None] * d)))
    lo = t.copy()
    found = np.zeros(len(t), bool)
    hi = t.copy()
    for _ in range(int(2 * R / 0.004) + 2):
        nxt = lo + 0.004
        crossed = ~found & (f(nxt) < 0)
        hi = np.where(crossed, nxt, hi)
        found |= crossed
        lo = np.where(found, lo, nxt)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        neg = f(mid) < 0
        hi, lo = np.where(neg, mid, hi), np.where(neg, lo, mid)
    p = eye + (0.5 * (lo + hi))[:, None] * d
    n = np.zeros((width * width, 3))
    mask = np.zeros(width * width, bool)
    idx = np.flatnonzero(hit0)
    mask[idx[found]] = True
    n[idx[found]] = mh.normal(_unit(p[found]))
    return mask.reshape(width, width), n.reshape(width, width, 3)


def bake_truth(gb, extrusion=0.06):
    """(H, W, 3) the analytic normal where each low-poly pixel's bake ray meets the
    sculpt: from p + e n along -n (n the interpolated unit normal), bisected in float64."""
    p = np.asarray(gb.position, np.float64).reshape(-1, 3)
    n = _unit(np.asarray(gb.normal, np.float64).reshape(-1, 3) + 1e-300)
    lo, hi = np.full(len(p), -extrusion), np.full(len(p), extrusion)

    def f(s):
        q = p + s[:, None] * n
        r = np.linalg.norm(q, axis=1)
        return r - (1 + mh.height(q / r[:, None]))

    for _ in range(60):
        mid = 0.5 * (lo + hi)
        neg = f(mid) < 0
        lo, hi = np.where(neg, mid, lo), np.where(neg, hi, mid)
    q = p + (0.5 * (lo + hi))[:, None] * n
    return mh.normal(_unit(q)).reshape(gb.normal.shape)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def load_mesh_sphere():
    from cltex.mesh import uv_sphere

    return uv_sphere(1.0 + mh.AMPLITUDE + 2e-3, 128, 64)


def angles(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(_unit(a) * _unit(b), -1), -1, 1)))


def erode(mask, px):
    out = mask.copy()
    for _ in range(px):
        pad = np.pad(out, 1)
        out = out & pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    return out


def read_map(low, hits, gb, rgb):
    """The low-poly's normals with map ``rgb`` (H, W, 3) in [0, 1] at the view's pixels,
    as the renderer reads them: ``cltex.normalmap.perturb`` (kernels/normalmap.cl, the
    pass ``normal_image`` runs) at each pixel's face, barycentrics and uv, normals facing
    away bent towards the eye as the renderer does."""
    from cltex import normalmap

    f = hits.triangle.reshape(-1)
    ok = f >= 0
    out = np.zeros((f.size, 3))
    out[ok] = normalmap.perturb(low, f[ok], hits.bary.reshape(-1, 3)[ok],
                                gb.uv.reshape(-1, 2)[ok], np.ascontiguousarray(rgb, np.float32),
                                view=gb.view_dir.reshape(-1, 3)[ok])
    return out.reshape(gb.normal.shape)


def bake_map(folder: Path, meshes: Path, w: int, k: int, bits: int = 8):
    text = textwrap.dedent(f"""
        [[jobs]]
        kind = "normal"
        mesh = "{meshes / 'sphere_low.obj'}"
        high = "{meshes / 'sphere_high.ply'}"
        size = [{w}, {w // 2}]
        supersample = {k}
        bits = {bits}
        extrusion = 0.06
        max_ray_distance = 0.12
        output = "n_{w}_{k}_{bits}.png"
    """)
    path = folder / f"b_{w}_{k}_{bits}.toml"
    path.write_text(text)
    t = time.perf_counter()
    report = bake.run_batch(path, progress=False)
    sec = time.perf_counter() - t
    assert report.exit_code == 0, report.format()
    return read_image(folder / f"n_{w}_{k}_{bits}.png"), sec


def montage(out: Path):
    """The README figure: the render above the baked maps, labelled."""
    from PIL import Image, ImageDraw

    ex = ROOT / "examples"
    render = Image.open(ex / "highpoly_render.png").convert("RGB")
    W = render.width
    maps = [("tangent-space normal (MikkTSpace)", "highpoly_normal.png"),
            ("object-space normal", "highpoly_normal_object.png"),
            ("displacement (signed distance, scaled)", "highpoly_displacement.tif"),
            ("ambient occlusion, 64 rays (0.86-1: a gentle relief)", "highpoly_ao.png")]
    tiles = []
    for label, name in maps:
        a = np.atleast_3d(read_image(ex / "textures" / name)).astype(np.float64)
        if name.endswith(".tif"):
            a = 0.5 + a / (2 * max(np.abs(a).max(), 1e-12))
        a = np.clip(np.repeat(a, 3, 2) if a.shape[2] == 1 else a[..., :3], 0, 1)
        img = Image.fromarray((a * 255 + 0.5).astype(np.uint8)).resize((W // 4, W // 8))
        d = ImageDraw.Draw(img)
        d.rectangle((0, 0, 7 * len(label) + 10, 16), fill=(0, 0, 0))
        d.text((6, 3), label, fill=(255, 255, 255))
        tiles.append(img)
    sheet = Image.new("RGB", (W, render.height + W // 8), (0, 0, 0))
    sheet.paste(render, (0, 0))
    for i, t in enumerate(tiles):
        sheet.paste(t, (i * (W // 4), render.height))
    d = ImageDraw.Draw(sheet)
    for x, label in ((0.18, "target, 2.2k triangles"), (0.43, "target + baked map"),
                     (0.68, "sculpt, 204k triangles")):
        d.text((int(x * W), 12), label, fill=(0, 0, 0))
    sheet.save(out)
    print("wrote", out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--montage", action="store_true")
    ap.add_argument("--width", type=int, default=512)
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 512, 1024, 2048])
    ap.add_argument("--ks", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--edge", type=int, default=3)
    ap.add_argument("--blender", default="")
    ap.add_argument("--blender-seconds", type=float, default=float("nan"))
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    if a.montage:
        return montage(Path(a.out) / "highpoly.png")
    meshes = ROOT / "examples" / "meshes"
    if not (meshes / "sphere_high.ply").exists():
        mh.main(["--out", str(meshes)])
    high = load_mesh(meshes / "sphere_high.ply", "keep")
    low = load_mesh(meshes / "sphere_low.obj", "none")
    W = a.width
    tmask, tn = truth(W)
    ghi, _ = raster.rasterize(high, VIEW, W, W)
    glo, hlo = raster.rasterize(low, VIEW, W, W)
    both = tmask & (ghi.mask > 0.5) & (glo.mask > 0.5)
    sel = erode(both, a.edge)
    bt = bake_truth(glo)
    rows = []

    def row(what, n, **kw):
        e = angles(n, tn)[sel]
        b = angles(n, bt)[sel]
        rows.append({"what": what, **kw, "mean": float(e.mean()), "p95": float(np.percentile(e, 95)),
                     "bake_mean": float(b.mean()), "bake_p95": float(np.percentile(b, 95))})

    row("high-poly direct", np.asarray(ghi.normal, np.float64))
    row("low-poly, no map", np.asarray(glo.normal, np.float64))
    bake.run_batch  # kernels warm: one small bake first
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bake_map(tmp, meshes, 64, 1)
        for k in a.ks:
            for w in a.sizes:
                rgb, sec = bake_map(tmp, meshes, w, k)
                row("cltex", read_map(low, hlo, glo, rgb), size=w, k=k, seconds=sec)
                print(rows[-1], flush=True)
        for w in a.sizes:       # 16-bit PNGs: the 8-bit levels' share of the floor
            rgb, sec = bake_map(tmp, meshes, w, 1, bits=16)
            row("cltex 16-bit", read_map(low, hlo, glo, rgb), size=w, k=1, seconds=sec)
            print(rows[-1], flush=True)
    if a.blender:
        rgb = read_image(a.blender)[..., :3]
        row("Blender", read_map(low, hlo, glo, rgb), size=rgb.shape[1], k=1,
            seconds=a.blender_seconds)
    for r in rows:
        print(r)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    chart(Path(a.out) / "study_highpoly.png", rows, sel.sum())


def chart(path: Path, rows, npix):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4.8), dpi=100)
    axes = fig.subplots(1, 2)
    for ax, key, title in ((axes[0], "bake_mean", "against the bake's truth (what the map should hold)"),
                           (axes[1], "mean", "against the view's truth (with normal mapping's parallax)")):
        series = [("cltex", k, f"cltex, k = {k}", "o-") for k in
                  sorted({r["k"] for r in rows if r["what"] == "cltex"})]
        series.append(("cltex 16-bit", 1, "cltex, k = 1, 16-bit PNG", "s--"))
        for what, k, label, style in series:
            rs = [r for r in rows if r["what"] == what and r["k"] == k]
            if not rs:
                continue
            ax.plot([r["seconds"] for r in rs], [r[key] for r in rs], style, label=label)
            for r in rs if key == "bake_mean" else ():   # sizes: the left panel only
                ax.annotate(f"{r['size']}", (r["seconds"], r[key]), textcoords="offset points",
                            xytext=(4, 4), fontsize=7)
        for r in rows:
            if r["what"] == "Blender" and np.isfinite(r["seconds"]):
                ax.plot([r["seconds"]], [r[key]], "h", ms=10, color="tab:purple",
                        label=f"Blender 5.0 Cycles ({r['size']} wide)")
            elif r["what"] == "Blender":
                ax.axhline(r[key], color="tab:purple", ls="-.", label=f"Blender 5.0 map ({r['size']} wide)")
        hi = [r for r in rows if r["what"] == "high-poly direct"][0]
        no = [r for r in rows if r["what"] == "low-poly, no map"][0]
        if key == "mean":
            ax.axhline(hi[key], color="k", ls="--", label="high-poly rendered directly")
        ax.axhline(no[key], color="gray", ls=":", label="low-poly, no map")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("bake time, s (in process: run_batch of one job, meshes read from files)")
        ax.set_ylabel("mean angle, degrees")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(f"Low-poly + baked tangent map vs the sculpt's float64 normals ({npix} pixels)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    print("wrote", path)


if __name__ == "__main__":
    main()
