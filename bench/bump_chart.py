"""Charts for bump mapping: angular error against time per derivative scheme, and angular
error against amplitude (float32 and float64), on the unit sphere with the analytic height
d = A cos(6 pi u) sin^2(pi v) against the exact normal of the displaced surface (1 + d) p.

    python bench/bump_chart.py           # writes docs/bump_error_vs_time.png, prints the table
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cltex import bump as B            # noqa: E402
from cltex import gbuffer as G         # noqa: E402
from cltex import shade as S           # noqa: E402
from cltex.imageio import write_image  # noqa: E402


height = B.sphere_test_height
exact = B.displaced_sphere_normal


def texture(f, W=1024, H=512):
    u = (np.arange(W) + 0.5) / W
    v = 1 - (np.arange(H) + 0.5) / H
    return f(np.broadcast_to(u[None], (H, W)), np.broadcast_to(v[:, None], (H, W)))[0]


def timed(fn, repeat=3):
    fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return out, min(ts)


def main() -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    size = 256
    gb = G.sphere_gbuffer(size, size)
    hit = (gb.mask > 0.5) & (np.abs(gb.position[..., 2]) < 0.999)
    A = 0.01
    f = height(A)
    ex = exact(gb.uv, f)
    tex = texture(f)
    rows = []
    for scheme in B.SCHEMES:
        for filt in (("bilinear", "bicubic") if scheme != "analytic" else ("exact",)):
            src = B.UVHeight(f) if scheme == "analytic" else tex
            kw = {} if scheme == "analytic" else {"filter": filt}
            n, t = timed(lambda: B.perturb_normals(gb, src, strength=1.0, scheme=scheme, **kw))
            e = B.angle_deg(n[hit], ex[hit])
            rows.append((scheme, filt, t, e.mean(), e.max()))
            print(f"{scheme:9s} {filt:8s} {t * 1e3:7.1f} ms  mean {e.mean():.5f} deg  max {e.max():.5f} deg",
                  flush=True)

    amps = np.geomspace(0.001, 0.2, 9)
    curves = {}
    for label, scheme, dtype in (("analytic f32", "analytic", np.float32),
                                 ("analytic f64", "analytic", np.float64),
                                 ("central bicubic f32", "central", np.float32),
                                 ("backward bilinear f32", "backward", np.float32)):
        errs = []
        for a in amps:
            fa = height(a)
            src = B.UVHeight(fa) if scheme == "analytic" else texture(fa)
            kw = {} if scheme == "analytic" else {"filter": "bicubic" if scheme == "central" else "bilinear"}
            n = B.perturb_normals(gb, src, strength=1.0, scheme=scheme, dtype=dtype, **kw)
            errs.append(B.angle_deg(n[hit], exact(gb.uv, fa)[hit]).max())
        curves[label] = errs
    wrong = []
    for a in amps:                          # the lecture's + sign, float64
        fa = height(a)
        u, v = gb.uv[..., 0].astype(np.float64), gb.uv[..., 1].astype(np.float64)
        _, pu, pv = G.sphere_frame(u, v)
        _, du, dv = (x[..., None] for x in fa(u, v))
        nn = np.cross(pu, pv)
        w = nn + (du * np.cross(nn, pv) + dv * np.cross(nn, pu)) / np.linalg.norm(nn, axis=-1, keepdims=True)
        wrong.append(B.angle_deg(w[hit], exact(gb.uv, fa)[hit]).max())

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    markers = {"bilinear": "o", "bicubic": "s", "exact": "*"}
    for scheme, filt, t, mean, mx in rows:
        ax1.scatter(t * 1e3, mx, marker=markers[filt], s=60 if filt != "exact" else 140,
                    label=f"{scheme} ({filt})")
    ax1.set_xlabel(f"time per call, ms ({size}x{size} G-buffer, 1024x512 height, float32)")
    ax1.set_ylabel("max angular error, degrees")
    ax1.set_yscale("log")
    ax1.set_title(f"Error vs time per scheme (A = {A})")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=7, ncol=2)
    for label, errs in curves.items():
        ax2.loglog(amps, errs, marker="o", label=label)
    ax2.loglog(amps, wrong, "k--", label="lecture's + sign (wrong), f64")
    ax2.loglog(amps, 0.0086 * (amps / 0.01) ** 2, ":", color="gray", label="~ A^2")
    ax2.set_xlabel("amplitude A (world units, unit sphere)")
    ax2.set_ylabel("max angular error, degrees")
    ax2.set_title("Error vs amplitude: first-order formula grows as A^2")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    out = ROOT / "docs" / "bump_error_vs_time.png"
    out.parent.mkdir(exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    print("amplitudes", " ".join(f"{a:.4g}" for a in amps))
    for label, errs in list(curves.items()) + [("lecture + sign", wrong)]:
        print(f"{label:24s}", " ".join(f"{e:.4g}" for e in errs))

    both = np.concatenate([S.render_bump_sphere(384, bump=False), S.render_bump_sphere(384)], axis=1)
    write_image(ROOT / "docs" / "bump_sphere_compare.png", both)
    write_image(ROOT / "docs" / "bump_sphere.png", S.render_bump_sphere(512))
    print("wrote docs/bump_sphere_compare.png, docs/bump_sphere.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
