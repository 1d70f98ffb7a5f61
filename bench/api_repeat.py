"""Repeated API calls from host arrays, for A/B runs of two trees on one machine:
``PYTHONPATH=TREE python bench/api_repeat.py LABEL`` prints the median of 15 calls (9 for
the one-off conversion) of envmap.sample (1M random directions, a kept 6 x 512^2 cube),
bump.normal_map (2048^2) and a cube -> lat-long conversion from new host faces."""
import sys, time, numpy as np
from cltex import envmap, bump
rng = np.random.default_rng(0)
faces = rng.random((6, 512, 512, 3)).astype(np.float32)
env = envmap.from_faces(faces)
d = rng.normal(size=(1 << 20, 3)).astype(np.float32)
h = rng.random((2048, 2048)).astype(np.float32)
envmap.sample(env, d); bump.normal_map(h); envmap.convert(envmap.from_faces(faces), "latlong", 1024)
def med(f, n=15):
    ts = []
    for _ in range(n):
        t = time.perf_counter(); f(); ts.append(time.perf_counter() - t)
    return np.median(ts) * 1e3
print(sys.argv[1], "sample_1M_ms %.2f" % med(lambda: envmap.sample(env, d)),
      "normal_map_2048_ms %.2f" % med(lambda: bump.normal_map(h)),
      "fresh_latlong_1024_ms %.2f" % med(lambda: envmap.convert(envmap.from_faces(faces), "latlong", 1024), 9))
