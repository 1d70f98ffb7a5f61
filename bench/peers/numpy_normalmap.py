"""The peer of `cltex normalmap HEIGHT.png -o OUT.png`: Pillow reads the grayscale height,
NumPy float32 central differences with wrap-around edges (np.roll) give the slope, the
tangent-space normal (-s dh/du, -s dh/dv, 1) / length (s = 0.01) is packed to 8-bit RGB as
n * 0.5 + 0.5 (OpenGL green), Pillow writes the PNG. s: world units per unit of height
over a texture 1 unit across, cltex's default strength.

    python bench/peers/numpy_normalmap.py HEIGHT.png OUT.png
"""
import sys

import numpy as np
from PIL import Image

src, dst = sys.argv[1], sys.argv[2]
im = Image.open(src)
h = np.asarray(im, dtype=np.float32) / (65535.0 if im.mode.startswith("I") else 255.0)
hh, ww = h.shape
dx = (np.roll(h, -1, 1) - np.roll(h, 1, 1)) * (0.5 * ww)
dy = (np.roll(h, 1, 0) - np.roll(h, -1, 0)) * (0.5 * hh)     # +v is up the image
n = np.stack([-0.01 * dx, -0.01 * dy, np.ones_like(h)], -1)
n /= np.linalg.norm(n, axis=-1, keepdims=True)
Image.fromarray((n * 127.5 + 128.0).clip(0, 255).astype(np.uint8), "RGB").save(dst)
