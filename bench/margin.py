"""uv_layout's margin types side by side (issue 16, part 4): host NumPy in, host NumPy out
(the layout's maps; no G-buffer resolve: that launch is the same size either way).

    python bench/margin.py              # repeated: both types alternating in one process
    python bench/margin.py --one-off T --mesh M  # one-off: the first call after import
    python bench/margin.py --resolve    # the same, plus the layout's whole G-buffer
    python bench/margin.py --blender-input IN.npz   # the mesh of bench/peers/blender_margin.py
    python bench/margin.py --image docs/margin_adjacent.png

Prints ms per call and margin texels per second for the 2048^2 uv sphere and box
primitives, margin 16.
"""

import argparse
import time

import numpy as np

from cltex import mesh as meshes
from cltex.raster_uv import MARGIN_TYPES, uv_layout

N, MARGIN = 2048, 16
MESHES = {"sphere": meshes.uv_sphere, "box": meshes.box}


def one(name, margin_type, resolve=False):
    m = MESHES[name]()                            # new inputs each call
    t, c = time.perf_counter(), time.process_time()
    lay = uv_layout(m, N, N, margin=MARGIN, margin_type=margin_type)
    if resolve:
        lay.band(0, N)                            # the whole G-buffer (host arrays)
    t, c = time.perf_counter() - t, time.process_time() - c
    idx = np.arange(N * N)
    margin = (lay.src >= 0) & ~lay.inside
    landed = int(np.count_nonzero((lay.src == idx) & margin))
    return (t, c), int(np.count_nonzero(margin)), landed


def image(path):
    """A box's wood albedo baked at 256 x 171 (margin 16) with both margin types and their
    difference (x4): row 1 the box primitive's atlas, row 2 a 16x crop where four of its
    islands meet (red box), row 3 the box with its islands shrunk to 0.6 about their
    centres (wide margins)."""
    from PIL import Image, ImageDraw

    from cltex.bake_textures import albedo_texture, encode_levels
    from cltex.scene import NoiseSpec

    w, h = 256, 171
    box = meshes.box()
    uv = box.uv.copy()
    for g in range(6):
        s = slice(4 * g, 4 * g + 4)
        uv[s] = uv[s].mean(0) + (uv[s] - uv[s].mean(0)) * 0.6
    shrunk = meshes.Mesh(box.vertices, box.faces, uv, box.normals, "box")
    noise = NoiseSpec(pattern="wood", octaves=3, frequency=2.5)
    colors = ((0.18, 0.08, 0.03), (0.75, 0.45, 0.2))

    def bake(mesh, margin_type):
        gb = uv_layout(mesh, w, h, margin=16, margin_type=margin_type).band(0, h)[0]
        lin = albedo_texture(gb, source="noise", noise=noise, colors=colors)
        return encode_levels(lin, 8, srgb=True)

    def trio(mesh):
        a, b = bake(mesh, "extend"), bake(mesh, "adjacent_faces")
        diff = np.clip(np.abs(a.astype(int) - b.astype(int)) * 4, 0, 255).astype(np.uint8)
        return [a, b, diff]

    full, wide = trio(box), trio(shrunk)
    cx, cy, cw, ch = 85 - 16, 85 - 8, 32, 16          # the four-island junction of the atlas
    crop = [im[cy:cy + ch, cx:cx + cw] for im in full]
    S, Z, pad = 2, 16, 10
    heights = [h * S, ch * Z, h * S]
    titles = [["box: extend", "box: adjacent_faces", "box: |difference| x 4"],
              [f"{Z}x crop (red box): extend", "crop: adjacent_faces", "crop: |difference| x 4"],
              ["shrunk islands: extend", "shrunk islands: adjacent_faces",
               "shrunk: |difference| x 4"]]
    sheet = Image.new("RGB", (3 * w * S + 2 * pad, sum(heights) + 3 * 16 + 2 * pad), "white")
    draw = ImageDraw.Draw(sheet)
    y = 0
    for r, ims in enumerate([full, crop, wide]):
        z = Z if r == 1 else S
        for c, im in enumerate(ims):
            x = c * (w * S + pad)
            draw.text((x + 2, y + 2), titles[r][c], fill=(0, 0, 0))
            big = Image.fromarray(im).resize((im.shape[1] * z, im.shape[0] * z), Image.NEAREST)
            sheet.paste(big, (x, y + 16))
            if r == 0:
                draw.rectangle((x + cx * S, y + 16 + cy * S, x + (cx + cw) * S - 1,
                                y + 16 + (cy + ch) * S - 1), outline=(255, 0, 0))
        y += heights[r] + 16 + pad
    sheet.save(path)

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--one-off", choices=MARGIN_TYPES)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--mesh", choices=sorted(MESHES), help="only this mesh")
    ap.add_argument("--resolve", action="store_true", help="also resolve the G-buffer")
    ap.add_argument("--blender-input")
    ap.add_argument("--image", help="write the comparison PNG (docs/margin_adjacent.png)")
    a = ap.parse_args()
    if a.image:
        image(a.image)
        return
    if a.blender_input:
        import sys
        sys.path.insert(0, "tests")
        import test_margin as tm
        m = tm.shrunk_box()
        np.savez(a.blender_input, vertices=m.vertices, faces=m.faces, uv=m.uv, width=tm.W,
                 height=tm.H, margin=tm.MARGIN)
        return
    names = [a.mesh] if a.mesh else list(MESHES)
    if a.one_off:
        for name in names:
            t, n, landed = one(name, a.one_off, a.resolve)
            print(f"one-off {name} {a.one_off}: {t[0] * 1e3:.0f} ms, CPU {t[1] * 1e3:.0f} ms "
                  f"({n} margin texels, "
                  f"{landed} across seams)")
        return
    what = "uv_layout + band(0, N)" if a.resolve else "uv_layout"
    print(f"{what}, {N}^2, margin {MARGIN}")
    for name in names:
        times = {t: [] for t in MARGIN_TYPES}
        cpu = {t: [] for t in MARGIN_TYPES}
        for r in range(a.reps):
            for mt in (MARGIN_TYPES if r % 2 == 0 else MARGIN_TYPES[::-1]):
                (t, c), n, landed = one(name, mt, a.resolve)
                times[mt].append(t)
                cpu[mt].append(c)
        med = {mt: float(np.median(v)) for mt, v in times.items()}
        mc = {mt: float(np.median(v)) for mt, v in cpu.items()}
        for mt in MARGIN_TYPES:
            print(f"repeated {name} {mt}: median {med[mt] * 1e3:.0f} ms of {a.reps} "
                  f"(min {min(times[mt]) * 1e3:.0f}), CPU median {mc[mt] * 1e3:.0f} ms "
                  f"(min {min(cpu[mt]) * 1e3:.0f})")
        extra = mc["adjacent_faces"] - mc["extend"]
        print(f"repeated {name}: adjacent_faces / extend = "
              f"{med['adjacent_faces'] / med['extend']:.2f} wall, "
              f"{mc['adjacent_faces'] / mc['extend']:.2f} CPU; extra CPU {extra * 1e3:.0f} ms"
              f" for {landed} texels across seams"
              + (f" ({landed / extra / 1e6:.1f} M texels/s)" if extra > 0 else ""))

if __name__ == "__main__":
    main()
