"""The peer of `cltex noise --size N --z 0.5 --no-band-limit -o OUT.png`: FastNoiseSIMD
(pyfastnoisesimd, all cores) fills an N x N slice of 3D Perlin fBm (8 octaves, lacunarity
2, gain 0.5) spanning 8 noise cells, as cltex's default extent does, and Pillow writes it as
an 8-bit grayscale PNG mapped from [-1, 1], as cltex's default range for normalised fBm.

    python bench/peers/fns_noise_png.py OUT.png N
"""
import sys

import numpy as np
import pyfastnoisesimd as fns
from PIL import Image

dst, n = sys.argv[1], int(sys.argv[2])
f = fns.Noise(numWorkers=fns.num_virtual_cores())
f.noiseType = fns.NoiseType.PerlinFractal
f.fractal.fractalType = fns.FractalType.FBM
f.fractal.octaves = 8
f.fractal.lacunarity = 2.0
f.fractal.gain = 0.5
f.frequency = 8.0 / n                      # 8 cells across the image
v = f.genAsGrid(shape=[1, n, n], start=[n // 2, 0, 0])[0]
img = np.clip((v + 1.0) * 127.5 + 0.5, 0, 255).astype(np.uint8)
Image.fromarray(img, "L").save(dst)
