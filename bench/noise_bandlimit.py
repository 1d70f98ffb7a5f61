"""Octaves clamped to the pixel footprint: time saved and aliasing removed.

A marble-free 8-octave fBm floor (the plane z = 0, noise at the world position, 2 cells per
unit) seen at a grazing angle, 512x512. Three renders of the same G-buffer:
  full        all 8 octaves at every pixel centre (what a plain shader does)
  band        noise_at(..., footprint=|dp/dx|): octaves finer than two pixels faded out
  truth       all octaves, 8x8 supersampled per pixel and box-averaged (the pixel's mean)
Error is RMS against the truth; "aliasing" is the part of the full render the truth does not
have (its RMS difference), which the band limit removes. Times are the noise_at calls.

    python bench/noise_bandlimit.py
"""

import sys
import time

import numpy as np

import cltex
from cltex.gbuffer import Camera, camera_rays

W = H = 512
SS = 8
NOISE = cltex.Noise(octaves=8, frequency=2.0)
CAM = Camera(eye=(0.0, -6.0, 1.2), target=(0.0, 10.0, 0.0), fov=50.0)


def floor_points(width, height):
    d, eye = camera_rays(CAM, width, height)
    t = -eye[2] / np.minimum(d[..., 2], -1e-9)
    hit = d[..., 2] < -1e-6
    p = eye + t[..., None] * d
    return p, hit


def timed(f, reps=3):
    f()
    best = 1e9
    for _ in range(reps):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return out, best


def main() -> int:
    p, hit = floor_points(W, H)
    pts = p[hit].astype(np.float32)
    # footprint: the larger of the world-space steps to the next pixel right and down
    dx = np.linalg.norm(np.diff(p, axis=1, append=p[:, -1:] * 2 - p[:, -2:-1]), axis=-1)
    dy = np.linalg.norm(np.diff(p, axis=0, append=p[-1:] * 2 - p[-2:-1]), axis=-1)
    fp = np.maximum(dx, dy)[hit]
    full, t_full = timed(lambda: cltex.noise_at(pts, NOISE))
    band, t_band = timed(lambda: cltex.noise_at(pts, NOISE, footprint=fp))
    ps, hs = floor_points(W * SS, H * SS)
    vals = np.zeros(ps.shape[:2], np.float32)
    vals[hs] = cltex.noise_at(ps[hs].astype(np.float32), NOISE)
    truth = vals.reshape(H, SS, W, SS).mean(axis=(1, 3))[hit]
    rms = lambda a: float(np.sqrt(np.mean((a - truth) ** 2)))
    limits = np.clip(1 + np.log(1 / (2 * fp * NOISE.frequency)) / np.log(2), 0, 8)
    print(f"{W}x{H} floor, {len(pts)} pixels, mean octaves needed {limits.mean():.2f} (max {limits.max():.2f})")
    print(f"{'variant':10s} {'time ms':>9s} {'RMS vs 8x8 supersampled truth':>32s}")
    print(f"{'full':10s} {t_full * 1e3:9.1f} {rms(full):32.4f}")
    print(f"{'band':10s} {t_band * 1e3:9.1f} {rms(band):32.4f}")
    far = fp > np.percentile(fp, 75)
    print(f"farthest quarter of the floor: RMS full {np.sqrt(np.mean((full - truth)[far] ** 2)):.4f}, "
          f"band {np.sqrt(np.mean((band - truth)[far] ** 2)):.4f}")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return 0
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.3))
    for ax, (name, v) in zip(axes, (("all 8 octaves per pixel (aliased)", full),
                                    ("octaves clamped to the footprint", band),
                                    ("8x8 supersampled reference", truth))):
        img = np.full((H, W), np.nan)
        img[hit] = v
        ax.imshow(img, cmap="gray", vmin=-0.6, vmax=0.6)
        ax.set_title(name, fontsize=10)
        ax.axis("off")
    from pathlib import Path
    out = Path(__file__).resolve().parent.parent / "docs" / "noise_bandlimit.png"
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
