"""uv_layout's margin types side by side (issue 16, part 4): host NumPy in, host NumPy out
(the layout's maps; no G-buffer resolve: that launch is the same size either way).

    python bench/margin.py              # repeated: both types alternating in one process
    python bench/margin.py --one-off T  # one-off: the first call after import, type T
    python bench/margin.py --blender-input IN.npz   # the mesh of bench/peers/blender_margin.py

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


def one(name, margin_type):
    m = MESHES[name]()                            # new inputs each call
    t = time.perf_counter()
    lay = uv_layout(m, N, N, margin=MARGIN, margin_type=margin_type)
    t = time.perf_counter() - t
    idx = np.arange(N * N)
    margin = (lay.src >= 0) & ~lay.inside
    landed = int(np.count_nonzero((lay.src == idx) & margin))
    return t, int(np.count_nonzero(margin)), landed


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--one-off", choices=MARGIN_TYPES)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--blender-input")
    a = ap.parse_args()
    if a.blender_input:
        import sys
        sys.path.insert(0, "tests")
        from test_margin import H, MARGIN, W, shrunk_box
        m = shrunk_box()
        np.savez(a.blender_input, vertices=m.vertices, faces=m.faces, uv=m.uv, width=W,
                 height=H, margin=MARGIN)
        return
    if a.one_off:
        for name in MESHES:
            t, n, landed = one(name, a.one_off)
            print(f"one-off {name} {a.one_off}: {t * 1e3:.0f} ms ({n} margin texels, "
                  f"{landed} across seams)")
        return
    for name in MESHES:
        times = {t: [] for t in MARGIN_TYPES}
        for r in range(a.reps):
            for mt in (MARGIN_TYPES if r % 2 == 0 else MARGIN_TYPES[::-1]):
                t, n, landed = one(name, mt)
                times[mt].append(t)
        med = {mt: float(np.median(v)) for mt, v in times.items()}
        for mt in MARGIN_TYPES:
            print(f"repeated {name} {mt}: median {med[mt] * 1e3:.0f} ms of {a.reps} "
                  f"(min {min(times[mt]) * 1e3:.0f})")
        print(f"repeated {name}: adjacent_faces / extend = "
              f"{med['adjacent_faces'] / med['extend']:.2f}, extra "
              f"{(med['adjacent_faces'] - med['extend']) * 1e3:.0f} ms for {landed} texels "
              f"across seams ({landed / max(med['adjacent_faces'] - med['extend'], 1e-9) / 1e6:.1f}"
              f" M texels/s)")


if __name__ == "__main__":
    main()
