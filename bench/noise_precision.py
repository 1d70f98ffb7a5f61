"""Where float32 noise breaks down, and what the lattice/fraction split buys.

A 128x128 window of 8-octave fBm (1/32 cell per pixel) is centred at |coordinate| = C for
C from 1 to 1e7. Each variant is compared with the float64 reference at the exact float64
pixel centres:
  naive float32   pixel positions formed in float32 (what a plain kernel does), then
                  noise evaluated exactly (float64 reference) at those rounded positions
  cltex float32   noise_image: origin split into lattice cell + fraction on the host
  cltex float64   the same kernel built with double precision

    python bench/noise_precision.py        # prints a table, writes docs/noise_precision.png
"""

import sys
from pathlib import Path

import numpy as np

import cltex
from cltex import reference

N, STEP = 128, 1.0 / 32
NOISE = cltex.Noise(octaves=8, normalize=False)


def window(center):
    j = np.arange(N)
    xs = center + (j - (N - 1) / 2) * STEP
    X, Y = np.meshgrid(xs, xs[::-1])
    return X, Y


def errors(center):
    X, Y = window(center)
    exact = reference.fractal(np.stack([X.ravel(), Y.ravel()], 1), octaves=8, normalize=False)
    c32 = np.float32(center)
    j32 = np.arange(N, dtype=np.float32)
    xs32 = c32 + (j32 - np.float32((N - 1) / 2)) * np.float32(STEP)
    X32, Y32 = np.meshgrid(xs32, xs32[::-1])
    naive = reference.fractal(np.stack([X32.ravel(), Y32.ravel()], 1).astype(np.float64),
                              octaves=8, normalize=False)
    kw = dict(extent=N * STEP, center=(center, center), band_limit=False)
    ours32 = cltex.noise_image(NOISE, N, **kw).ravel()
    ours64 = cltex.noise_image(NOISE, N, dtype=np.float64, **kw).ravel()
    return [np.abs(v - exact).max() for v in (naive, ours32, ours64)]


def main(argv=None) -> int:
    centers = [1.2345678 * 10.0 ** k for k in np.arange(0, 7.01, 0.5)]  # not exactly representable
    rows = [(c, *errors(c)) for c in centers]
    print(f"{'|coord|':>10} {'naive f32':>11} {'cltex f32':>11} {'cltex f64':>11}")
    for c, a, b, d in rows:
        print(f"{c:10.3g} {a:11.3e} {b:11.3e} {d:11.3e}")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no chart (pip install -e '.[bench]')")
        return 0
    arr = np.array(rows)
    fig, ax = plt.subplots(figsize=(6.4, 4))
    ax.loglog(arr[:, 0], np.maximum(arr[:, 1], 1e-17), "o-", label="naive float32 positions")
    ax.loglog(arr[:, 0], np.maximum(arr[:, 2], 1e-17), "s-", label="cltex float32 (cell + fraction)")
    ax.loglog(arr[:, 0], np.maximum(arr[:, 3], 1e-17), "^-", label="cltex float64 kernel")
    ax.axhline(1e-4, color="gray", ls=":", lw=1)
    ax.text(1.2, 1.3e-4, "1e-4 target", color="gray", fontsize=8)
    ax.set_xlabel("|coordinate| of the window centre (noise cells)")
    ax.set_ylabel("max |error| vs float64 reference")
    ax.set_title("8-octave fBm, 1/32 cell per pixel")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    out = Path(__file__).resolve().parent.parent / "docs" / "noise_precision.png"
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
