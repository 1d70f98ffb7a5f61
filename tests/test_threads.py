"""Thread safety by design: every API call may run from several threads at once.

The rule (``cltex.device``): kernel objects are shared per runtime, so each argument
setting + enqueue pair runs under the runtime's ``lock``; buffers are per call; caches and
pools have locks of their own. This test runs many different calls from 8 threads at once,
each call several times, and compares every result bit for bit with the same call run
serially first.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

import cltex
from cltex import bump, envmap
from cltex.gbuffer import Camera, sphere_gbuffer
from cltex.mesh import torus
from cltex.raster import rasterize, uv_gbuffer

rng = np.random.default_rng(7)
POINTS = rng.uniform(-20, 20, (5000, 3)).astype(np.float32)
HEIGHT = rng.random((96, 80)).astype(np.float32)
FACES = rng.random((6, 16, 16, 3)).astype(np.float32)
DIRS = rng.normal(size=(4000, 3)).astype(np.float32)
GB = sphere_gbuffer(48)
MESH = torus()


def _calls():
    env = envmap.from_faces(FACES)
    return {
        "noise_at": lambda: cltex.noise_at(POINTS, cltex.Noise(octaves=5), gradient=True),
        "noise_marble": lambda: cltex.noise_image(cltex.Noise(pattern="marble", octaves=4), 64),
        "noise_fbm64": lambda: cltex.noise_image(cltex.Noise(octaves=6), 48, 40, zoom=3.0),
        "normal_map": lambda: bump.normal_map(HEIGHT, strength=0.02, scheme="sobel"),
        "perturb": lambda: bump.perturb_normals(GB, HEIGHT, strength=0.05),
        "sample": lambda: envmap.sample(env, DIRS),
        "sample_bilinear": lambda: envmap.sample(env, DIRS[:1000], "bilinear"),
        "to_latlong": lambda: envmap.convert(env, "latlong", 32).data,
        "rasterize": lambda: rasterize(MESH, Camera(eye=(0.0, -4.0, 2.0), target=(0, 0, 0)),
                                       40, 32)[0].normal,
        "uv_gbuffer": lambda: uv_gbuffer(MESH, 48, 24, margin=2)[0].position,
    }


def _flat(result):
    if isinstance(result, tuple):
        return [np.asarray(r) for r in result]
    return [np.asarray(result)]


def test_calls_from_8_threads_match_serial_bit_for_bit():
    calls = _calls()
    serial = {name: _flat(call()) for name, call in calls.items()}
    jobs = [name for name in calls for _ in range(4)]
    rng.shuffle(jobs)
    with ThreadPoolExecutor(8) as pool:
        results = list(pool.map(lambda name: (name, _flat(calls[name]())), jobs))
    assert len(results) == len(jobs)
    for name, got in results:
        want = serial[name]
        assert len(got) == len(want), name
        for g, w in zip(got, want):
            assert g.shape == w.shape and g.dtype == w.dtype, name
            assert np.array_equal(g, w, equal_nan=False), f"{name}: differs from the serial result"
