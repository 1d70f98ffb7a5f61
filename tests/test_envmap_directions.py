"""Large direction batches (from ``envmap_device.MAPPED_MIN`` rows on) of contiguous
float32 go to the device as they are and are made planar and checked there
(``envmap_pack_directions``, issue 12); a batch with a tiny, huge, zero or non-finite row
is redone on the host's path (``envmap_directions.fill_planar``). Both paths must give the same lookups
and the same errors, and nothing the host accepts may reach a lookup unrescaled."""

import numpy as np
import pytest

from cltex import device
from cltex import envmap as E
from cltex import envmap_device as D
from cltex import envmap_directions as DR
from cltex.errors import InputError

RNG = np.random.default_rng(21)
M = DR.MAPPED_MIN + 37                 # past the mapped threshold, not a multiple of a group
ENV = E.from_faces(RNG.random((6, 8, 8, 3), dtype=np.float32))
ENVS = {"cube": ENV, "latlong": E.convert(ENV, "latlong", 8), "sphere": E.convert(ENV, "sphere", 8)}


def host_only(monkeypatch):
    calls = []
    monkeypatch.setattr(DR, "pack_directions", lambda *a: calls.append(1) and False)
    return calls


def batch(special=None, at=(5, M // 2, M - 1)):
    d = RNG.normal(size=(M, 3)).astype(np.float32)
    if special is not None:
        for i in at:
            d[i] = special
    return d


@pytest.mark.parametrize("projection", sorted(ENVS))
@pytest.mark.parametrize("special", [None, [1e-41, -3e-42, 0.0], [1e-44, 0, 0], [2e30, 1e30, -1e29],
                                     [3e38, -3e38, 1.0], [0.0, 2.0 ** -61, -2.0 ** -62],
                                     [2.0 ** 61, 0, 0]])
def test_device_path_equals_the_host_path(monkeypatch, projection, special):
    """Plain batches are packed on the device; batches with tiny or huge rows are
    rescaled on the host: the same lookups as the host path, to the bit, and finite."""
    env = ENVS[projection]
    d = batch(special)
    packed = []
    real = DR.pack_directions
    monkeypatch.setattr(DR, "pack_directions", lambda *a: packed.append(r := real(*a)) or r)
    got = E.sample(env, d)
    assert packed == [special is None]              # flagged exactly when a row is special
    monkeypatch.undo()
    calls = host_only(monkeypatch)
    want = E.sample(env, d)
    assert calls == [1]
    assert np.isfinite(got).all() and np.array_equal(got, want)


@pytest.mark.parametrize("special, message", [
    ([0.0, 0.0, 0.0], "directions: zero-length direction at index 5; a direction must be non-zero"),
    ([-0.0, 0.0, -0.0], "directions: zero-length direction at index 5; a direction must be non-zero"),
    ([np.nan, 1.0, 0.0], "directions: expected finite values, got NaN or infinity"),
    ([1.0, np.inf, 0.0], "directions: expected finite values, got NaN or infinity"),
    ([1.0, 0.0, -np.inf], "directions: expected finite values, got NaN or infinity"),
])
def test_device_path_refuses_as_the_host(special, message):
    with pytest.raises(InputError) as info:
        E.sample(ENV, batch(special))
    assert str(info.value) == message


def test_boundaries_are_the_hosts():
    """The flag's bit tests are the host's bounds: 2^-60 and 2^60 themselves are kept as
    they are (not flagged), the floats just outside are flagged."""
    lo, hi = np.float32(DR.DIRECTION_MIN), np.float32(DR.DIRECTION_MAX)
    rt = D.resolve(None)
    pack = ("-DCLTEX_CHANNELS=3", "-DCLTEX_STORAGE=0")
    for row, flagged in [([lo, 0, 0], False), ([0, -hi, 0], False), ([0, 0, np.nextafter(lo, 0)], True),
                         ([np.nextafter(hi, np.inf), 0, 0], True), ([1, 1, 1], False)]:
        d = batch(row)
        buf = device.scratch(rt).take(d.nbytes)
        try:
            assert DR.pack_directions(rt, d, buf, pack) is (not flagged), row
        finally:
            device.scratch(rt).give(buf)


def test_non_contiguous_and_other_types_take_the_host_path(monkeypatch):
    d = batch()
    want = E.sample(ENV, d)
    calls = []
    monkeypatch.setattr(DR, "pack_directions", lambda *a: calls.append(1))
    wide = np.zeros((M, 4), np.float32)
    wide[:, :3] = d
    assert np.array_equal(E.sample(ENV, wide[:, :3]), want)
    assert np.allclose(E.sample(ENV, d.astype(np.float64)), want, atol=1e-6)
    assert calls == []
