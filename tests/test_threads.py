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


def test_identity_cache_makes_a_value_once_for_threads_asking_at_once():
    """``device.cached`` from several threads at once (a render's bands and capture all ask
    for the scene's corner table as they start): ``make`` runs once, every thread gets
    that one value; another key is made on its own, beside it."""
    import threading
    import time

    from cltex.device import IdentityCache

    cache = IdentityCache(16, 1 << 30)
    key_obj, other = np.zeros(3), np.zeros(3)
    calls = []

    def make(tag):
        calls.append(tag)
        time.sleep(0.05)                 # long enough for every thread to arrive
        return np.full(2, len(calls))

    got = [None] * 6
    start = threading.Barrier(6)

    def ask(i):
        start.wait()
        obj, tag = (key_obj, "a") if i < 5 else (other, "b")
        got[i] = cache.get_or_make(obj, "k", lambda: make(tag))

    threads = [threading.Thread(target=ask, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(calls) == ["a", "b"]
    assert all(g is got[0] for g in got[:5]) and got[5] is not got[0]
    assert not cache._making                       # no key left behind
