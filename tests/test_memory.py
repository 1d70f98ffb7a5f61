"""Sizes are checked before memory is spent: a call whose buffers would exceed the device's
per-buffer limit or the memory budget (``CLTEX_MEMORY_BUDGET``, default 80% of the smaller
of host and device memory) fails at once with the bytes it would need."""

from __future__ import annotations

import time

import numpy as np
import pytest

import cltex
from cltex import bump, device, envmap
from cltex.errors import InputError
from cltex.gbuffer import sphere_gbuffer
from cltex.mesh import torus
from cltex.raster import rasterize, uv_gbuffer
from cltex.mesh import uv_sphere


def test_a_buffer_past_the_device_limit_fails_at_once(runtime):
    huge = np.broadcast_to(np.float32(0), (60000, 60000))     # no memory behind it
    start = time.perf_counter()
    with pytest.raises(InputError, match=r"^height: a 60000 x 60000 normal map needs a buffer "
                                         r"of 43.2 GB; this device allows .* per buffer$"):
        bump.normal_map(huge)
    assert time.perf_counter() - start < 1.0


CALLS = {
    "noise_image": (lambda: cltex.noise_image(cltex.Noise(octaves=1), 4096, 4096), "width, height"),
    "normal_map": (lambda: bump.normal_map(np.zeros((1024, 1024), np.float32)), "height"),
    "perturb": (lambda: bump.perturb_normals(sphere_gbuffer(256), np.zeros((8, 8))), "gbuffer"),
    "convert": (lambda: envmap.convert(envmap.procedural("sky", 8), "latlong", 2048), "size"),
    "rasterize": (lambda: rasterize(torus(), width=1024), "width, height"),
    "uv_gbuffer": (lambda: uv_gbuffer(uv_sphere(), 1024, 512), "width, height"),
}


@pytest.mark.parametrize("name", sorted(CALLS))
def test_the_memory_budget_is_checked_first(monkeypatch, runtime, name):
    call, arg = CALLS[name]
    monkeypatch.setenv("CLTEX_MEMORY_BUDGET", "1M")
    with pytest.raises(InputError, match=rf"^{arg}: .* needs about .*; the memory budget is "
                                         r"1.05 MB \(set CLTEX_MEMORY_BUDGET"):
        call()


def test_render_checks_its_budget(monkeypatch, runtime):
    from cltex.render import render_scene
    from cltex.scene import default_scene, override

    monkeypatch.setenv("CLTEX_MEMORY_BUDGET", "64M")
    with pytest.raises(InputError, match=r"^camera.width: a 1024 x 1024 render"):
        render_scene(override(default_scene(), width=512, supersample=2), runtime=runtime)


def test_budget_text_is_checked(monkeypatch, runtime):
    monkeypatch.setenv("CLTEX_MEMORY_BUDGET", "lots")
    with pytest.raises(InputError, match="^CLTEX_MEMORY_BUDGET: expected bytes"):
        device.memory_budget(runtime)
    monkeypatch.setenv("CLTEX_MEMORY_BUDGET", "1.5G")
    assert device.memory_budget(runtime) == int(1.5 * 2 ** 30)


def test_large_host_arrays_are_zeroed_aligned_and_recycled():
    """host_array of >= HUGE_MIN_BYTES: zero-filled, writable, page-aligned (2 MB aligned
    where the system gives transparent huge pages), and the memory of a dead array is
    handed out again for the same size; small arrays stay page-aligned."""
    import gc

    n = device.HUGE_MIN_BYTES + 12345
    a = device.host_array(n)
    assert a.size == n and not a.any() and a.ctypes.data % device.PAGE == 0
    a[:] = 7
    if device._huge_mapping(device.HUGE) is not None:      # noqa: SLF001 (the probe itself)
        assert a.ctypes.data % device.HUGE == 0
    addr = a.ctypes.data
    del a
    gc.collect()
    b = device.host_array(n)
    assert b.ctypes.data == addr and b.size == n
    s = device.host_array(4096 * 3 + 5)
    assert s.ctypes.data % device.PAGE == 0
    # a typed view (what aligned_empty returns) holds the memory: no other array gets it
    v = device.aligned_empty((n // 4,), np.float32)
    v[:] = 1.0
    gc.collect()
    w = device.aligned_empty((n // 4,), np.float32)
    assert w.ctypes.data != v.ctypes.data
    w[:] = 2.0
    assert np.all(v == 1.0)
