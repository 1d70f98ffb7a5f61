"""The environment map's parallax limit, measured, and the box-projected remedy.

    python bench/envmap_parallax.py      # ~20 s on 2 cores; prints a table, writes
                                         # docs/envmap_parallax.png

Scene: a mirror sphere of radius r at the centre of a box room of half-size R = 1, whose
walls carry 4 x 4 checks per wall (``envmap.room_radiance`` of the wall point, analytic).
The sphere is seen orthographically along +Z (view_dir = (0, 0, -1), a distant camera),
200 x 200 pixels over its disc. The cube map (256^2 faces) is the room captured at its
centre, which is the sphere's centre: what the lecture's two-pass method would render.

* reference (float64): the reflected ray r = 2 (n.v) n - v from the hit point p = r n,
  intersected with the box; the check colour at the wall point it hits;
* infinitely distant cube map: ``reflect_shade(g, None, cube)`` (looks up along r);
* box-projected (parallax-corrected): ``reflect_shade(g, None, cube, box=Box())`` (looks
  up along q - centre, q the same wall point the reference hits).

Error: mean |RGB difference| over the sphere's pixels, and the share of pixels showing the
wrong check (difference > 0.1). As r/R -> 0 the infinite map becomes exact; the box-projected
error is the bilinear filtering of the check edges at any size.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from cltex import envmap as E
from cltex import envmap_reference as R
from cltex import reflect as RF
from cltex.gbuffer import GBuffer

RATIOS = (0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
PIXELS = 200
CUBE = 256


def sphere_orthographic(r: float, pixels: int = PIXELS):
    """G-buffer of the sphere |p| = r seen along +Z orthographically (eye at -Z)."""
    from cltex.study import orthographic_sphere

    return orthographic_sphere(r, pixels)


def reference(g: GBuffer) -> np.ndarray:
    """Ray-traced float64 colours of the hit pixels (M, 3)."""
    hit = g.mask.reshape(-1) > 0
    n = g.normal.reshape(-1, 3)[hit].astype(np.float64)
    v = g.view_dir.reshape(-1, 3)[hit].astype(np.float64)
    p = g.position.reshape(-1, 3)[hit].astype(np.float64)
    q = R.box_project(p, R.reflect(n, v), (-1, -1, -1), (1, 1, 1), (0, 0, 0))
    return E.room_radiance(q)


def measure():
    cube = E.procedural("room", CUBE)
    rows = []
    for ratio in RATIOS:
        g = sphere_orthographic(ratio)
        hit = g.mask > 0
        want = reference(g)
        far = RF.reflect_shade(g, None, cube)[hit]
        box = RF.reflect_shade(g, None, cube, box=RF.Box())[hit]
        ef, eb = np.abs(far - want), np.abs(box - want)
        rows.append((ratio, ef.mean(), eb.mean(), (ef.max(axis=1) > 0.1).mean(),
                     (eb.max(axis=1) > 0.1).mean()))
    return rows


def chart(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = np.array(rows)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].loglog(a[:, 0], a[:, 1], "o-", label="infinitely distant cube map")
    ax[0].loglog(a[:, 0], a[:, 2], "s-", label="box-projected (parallax-corrected)")
    ax[0].set_xlabel("sphere radius / room half-size  r/R")
    ax[0].set_ylabel("mean |RGB error| over the sphere")
    ax[0].set_title("mirror sphere at the centre of a checkered box room")
    ax[0].grid(True, which="both", alpha=0.3)
    ax[0].legend()
    ax[1].semilogx(a[:, 0], 100 * a[:, 3], "o-", label="infinitely distant cube map")
    ax[1].semilogx(a[:, 0], 100 * a[:, 4], "s-", label="box-projected")
    ax[1].set_xlabel("r/R")
    ax[1].set_ylabel("% of sphere pixels showing the wrong check")
    ax[1].set_title(f"cube map {CUBE}^2 captured at the centre, {PIXELS}^2 pixels")
    ax[1].grid(True, which="both", alpha=0.3)
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main() -> int:
    rows = measure()
    print("| r/R | mean abs error, infinite | mean abs error, box-projected | "
          "wrong pixels, infinite | wrong pixels, box-projected |")
    print("|---|---|---|---|---|")
    for ratio, ef, eb, wf, wb in rows:
        print(f"| {ratio:g} | {ef:.4f} | {eb:.5f} | {100 * wf:.1f}% | {100 * wb:.2f}% |")
    out = Path(__file__).resolve().parent.parent / "docs" / "envmap_parallax.png"
    chart(rows, out)
    print(f"\nchart: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
