"""Cube storage on the device (cltex/envmap_device.py): the device-side padding against
``pad_cube`` (bit for bit), the half-float packing against NumPy's float16 (round to
nearest even), half-storage lookups against the float64 reference within the half
format's error bound, the cached footprint tables of conversions, and the device copies'
cache (``release``, and entries that go with their environment)."""

import numpy as np
import pyopencl as cl
import pytest

from cltex import device
from cltex import envmap as E
from cltex import envmap_device as D
from cltex import envmap_pack as P
from cltex import envmap_directions as DR
from cltex import envmap_convert as C
from cltex import envmap_reference as R
from cltex.errors import InputError
from cltex.runtime import Runtime, resolve

RNG = np.random.default_rng(11)
HALF_EPS = 2.0 ** -11          # relative rounding error of a half float (round to nearest)
HALF_MIN = 2.0 ** -14          # the smallest normal half; smaller magnitudes are stored as 0


def read_padded(buf, c, n):
    out = np.empty((c, 6, n + 2, n + 2), np.float32)
    cl.enqueue_copy(resolve(None).queue, out, buf)
    return out


def read_words(buf, c, n):
    out = np.empty(((c + 1) // 2, 6, n + 2, n + 2), np.uint32)
    cl.enqueue_copy(resolve(None).queue, out, buf)
    return out


def as_half(words):
    return ((words & 0xFFFF).astype(np.uint16).view(np.float16),
            (words >> 16).astype(np.uint16).view(np.float16))


def numpy_half(x):
    """The packing's rule in NumPy: clamp to +-65504, flush |x| < 2^-14 to 0, then RNE."""
    x = np.clip(np.asarray(x, np.float32), -65504, 65504)
    return np.where(np.abs(x) < HALF_MIN, np.float32(0), x).astype(np.float16)


@pytest.mark.parametrize("c", [1, 2, 3, 4])
@pytest.mark.parametrize("n", [1, 2, 3, 17])
def test_device_padding_is_pad_cube_bit_for_bit(c, n):
    data = RNG.random((c, 6, n, n), dtype=np.float32) * 4 - 1
    got = read_padded(P.device_cube(resolve(None), data, "float32"), c, n)
    assert np.array_equal(got, E.pad_cube(data))


@pytest.mark.parametrize("c", [1, 2, 3, 4])
@pytest.mark.parametrize("n", [1, 4, 9])
def test_half_packing_is_numpy_float16_of_the_padded_cube(c, n):
    data = (RNG.random((c, 6, n, n), dtype=np.float32) * 8 - 4).astype(np.float32)
    lo, hi = as_half(read_words(P.device_cube(resolve(None), data, "half"), c, n))
    want = numpy_half(E.pad_cube(data))
    for ch in range(c):
        got = (lo if ch % 2 == 0 else hi)[ch // 2]
        assert np.array_equal(got, want[ch]), f"channel {ch}"
    if c % 2:
        # the last word's high half is the last channel of the right neighbour (the ring
        # included: column N - 1 pairs with the neighbouring face's texel)
        assert np.array_equal(hi[-1][:, :, :-1], want[c - 1][:, :, 1:])


def test_half_packing_rounds_to_nearest_even_clamps_and_flushes():
    specials = np.array([1.0, 1 + 2 ** -11, 1 + 3 * 2 ** -11, 65504, 65519, 1e6, -1e6,
                         HALF_MIN, HALF_MIN * 0.99, 1e-7, -3.5, 0.0, 0.1, 1 / 3], np.float32)
    n = 4
    data = np.zeros((1, 6, n, n), np.float32)
    data.reshape(-1)[:specials.size] = specials
    lo, _ = as_half(read_words(P.device_cube(resolve(None), data, "half"), 1, n))
    got = lo[0][:, 1:-1, 1:-1].reshape(-1)[:specials.size]
    assert np.array_equal(got, numpy_half(specials))
    assert got[1] == 1.0 and got[2] == np.float16(1 + 2 ** -9)      # ties to even
    assert got[4] == 65504 and got[5] == 65504 and got[6] == -65504  # clamped, not inf
    assert got[8] == 0 and got[9] == 0 and got[7] == HALF_MIN        # flushed below 2^-14


def edge_heavy_directions(m):
    """Random directions, half of them pushed close to face edges and corners."""
    d = RNG.normal(size=(m, 3))
    k = m // 2
    a = np.abs(d[:k])
    big = np.argsort(a, axis=1)
    # make the second-largest component nearly as large as the largest: near an edge
    rows = np.arange(k)
    d[rows, big[:, 1]] = np.sign(d[rows, big[:, 1]]) * a[rows, big[:, 2]] * (1 - RNG.random(k) * 1e-2)
    return d


@pytest.mark.parametrize("filter", ["nearest", "bilinear", "seamless"])
@pytest.mark.parametrize("c", [1, 3, 4])
def test_half_lookups_within_the_half_bound_of_the_float64_reference(filter, c):
    n = 24
    data = (0.05 + RNG.random((c, 6, n, n))).astype(np.float32) * 3   # positive radiance
    env = E.EnvMap("cube", data)
    dirs = edge_heavy_directions(20000)
    ref = R.sample_cube(data.astype(np.float64), dirs, filter)
    got = E.sample(env, dirs, filter, storage="half")
    # each tap is within 2^-11 of itself (relative) and the filter is a convex
    # combination of positive taps; 4e-6 covers float32 arithmetic and the
    # nearest filter's texel choice is the float32 storage's
    assert np.all(np.abs(got - ref) <= (HALF_EPS + 4e-6) * ref + 1e-6)
    f32 = E.sample(env, dirs, filter)
    assert np.abs(got - f32).max() > 0          # it is a different storage


def test_half_conversion_matches_float32_within_the_bound():
    cube = E.procedural("sky", 64)
    a = E.to_latlong(cube, 64).data
    b = E.to_latlong(cube, 64, storage="half").data
    assert np.all(np.abs(b - a) <= (HALF_EPS + 4e-6) * np.abs(a) + 1e-6)


def test_half_values_are_stored_exactly():
    """Radiance already in half precision (an OpenEXR half image, an 8-bit decode below
    1) loses nothing: nearest lookups equal the float32 storage's bit for bit."""
    n = 16
    data = (RNG.random((3, 6, n, n)) * 4 + HALF_MIN).astype(np.float16).astype(np.float32)
    env = E.EnvMap("cube", data)
    dirs = RNG.normal(size=(5000, 3))
    assert np.array_equal(E.sample(env, dirs, "nearest", storage="half"), E.sample(env, dirs, "nearest"))


def test_storage_bad_input():
    cube = E.procedural("sky", 8)
    with pytest.raises(InputError, match="storage: expected one of float32, half, got 'int8'"):
        E.sample(cube, [[0, 0, 1]], storage="int8")
    pano = E.to_latlong(cube, 8)
    with pytest.raises(InputError, match="storage: 'half' is for cube maps"):
        E.sample(pano, [[0, 0, 1]], storage="half")
    with pytest.raises(InputError, match="storage: 'half' is for cube maps"):
        E.to_cube(pano, 8, storage="half")


@pytest.mark.parametrize("storage", ["float32", "half"])
@pytest.mark.parametrize("n,to,size,axes", [(20, "latlong", 24, "y_up"), (20, "latlong", 17, "z_up"),
                                            (20, "latlong", 9, "y_up_mirrored"), (20, "cube", 11, "y_up"),
                                            (1, "latlong", 2, "y_up"), (2, "cube", 1, "z_up")])
def test_cached_geometry_conversion_is_the_direct_kernel_bit_for_bit(monkeypatch, storage, n, to,
                                                                     size, axes):
    """``convert`` with k = 1 and the seamless filter takes the direct kernel on its first
    use of a grid, fills a per-texel footprint table on the second
    (``envmap_remap_build``) and reads it afterwards (``envmap_remap``); all results are
    the direct kernel's, to the bit."""
    rt = Runtime()            # a runtime of its own: no footprint table yet
    env = E.EnvMap("cube", RNG.random((3, 6, n, n), dtype=np.float32))
    assert C.remappable(env, to, 1, "seamless", size)
    direct = np.empty((3,) + ((6, size, size) if to == "cube" else (size, 2 * size)), np.float32)
    buf = rt.empty(direct.nbytes)
    C.enqueue_resample(rt, env, to, size, 1, "seamless", storage, axes, buf)
    cl.enqueue_copy(rt.queue, direct, buf)

    kernels = []
    direct_kernel = C.enqueue_resample
    monkeypatch.setattr(C, "enqueue_resample",
                        lambda *a, **kw: kernels.append("direct") or direct_kernel(*a, **kw))
    zeroth = E.convert(env, to, size, supersample=1, storage=storage, latlong_axes=axes,
                       runtime=rt).data
    assert kernels == ["direct"] and C.remap_table(rt, n, to, size, axes, storage) is None

    def no_direct(*args, **kw):
        raise AssertionError("convert took the direct kernel")
    monkeypatch.setattr(C, "enqueue_resample", no_direct)
    first = E.convert(env, to, size, supersample=1, storage=storage, latlong_axes=axes,
                      runtime=rt).data                       # the second call builds one
    table = C.remap_table(rt, n, to, size, axes, storage)
    assert table is not None
    if storage == "float32":                  # texels whose footprint is on the ring
        total = 6 * size * size if to == "cube" else 2 * size * size
        assert table[4] <= total and (n < 20 or to == "cube" or table[4] > 0)
    second = E.convert(env, to, size, supersample=1, storage=storage, latlong_axes=axes,
                       runtime=rt).data
    assert C.remap_table(rt, n, to, size, axes, storage) is table
    assert np.array_equal(zeroth, direct) and np.array_equal(first, direct)
    assert np.array_equal(second, direct)
    if storage == "float32" and to == "latlong":       # and the float64 reference
        dirs = E.texel_directions("latlong", size, axes).reshape(-1, 3)
        want = R.sample_cube(env.data.astype(np.float64), dirs, "seamless")
        assert np.abs(second.reshape(3, -1).T - want).max() < 1e-5


def test_large_grids_take_the_direct_kernel():
    env = E.procedural("sky", 8)
    assert C.remappable(env, "latlong", 1, "seamless", 2048)          # 4096 x 2048: 96 MiB
    assert not C.remappable(env, "latlong", 1, "seamless", 4096)      # 32 M texels
    assert not C.remappable(env, "latlong", 2, "seamless", 64)        # supersampled
    assert not C.remappable(env, "latlong", 1, "bilinear", 64)


def test_release_drops_every_device_copy_of_an_environment():
    rt = resolve(None)
    cache = device.cache(rt)
    env = E.EnvMap("cube", RNG.random((3, 6, 8, 8), dtype=np.float32))
    other = E.procedural("sky", 8)
    dirs = RNG.normal(size=(50, 3))
    want = E.sample(env, dirs)
    E.sample(env, dirs, storage="half")
    E.sample_lod(env, dirs, np.full(len(dirs), 0.05))
    E.sample(other, dirs)
    kinds = (P.CUBE_KIND + "float32", P.CUBE_KIND + "half", D.LEVELS_KIND)
    owned = lambda: [k for k in kinds if cache.get(env.data, k) is not None]
    levels = cache.get(env.data, D.LEVELS_KIND)
    last = levels[-1].data                 # the pyramid is keyed on the last level
    assert len(owned()) == 3 and cache.get(last, D.PYRAMID_KIND) is not None
    E.release(env)
    assert owned() == [] and cache.get(last, D.PYRAMID_KIND) is None
    assert cache.get(other.data, P.CUBE_KIND + "float32") is not None   # others stay
    assert np.array_equal(E.sample(env, dirs), want)                    # and it uploads again


def test_device_copies_go_with_their_environment():
    """The cache holds the arrays weakly: an environment that dies takes its device
    copies (padded cube, mip levels, pyramid) with it; one that lives keeps them."""
    import gc

    rt = Runtime()
    cache = device.cache(rt)
    dirs = RNG.normal(size=(50, 3))
    keep = E.EnvMap("cube", RNG.random((3, 6, 8, 8), dtype=np.float32))
    env = E.EnvMap("cube", RNG.random((3, 6, 8, 8), dtype=np.float32))
    for e in (keep, env):
        E.sample(e, dirs, runtime=rt)
        E.sample_lod(e, dirs, 0.05, runtime=rt)
    assert len(cache) == 6                 # per cube: padded cube, mip levels, pyramid
    before = E.sample(keep, dirs, runtime=rt)
    del env, e
    gc.collect()
    assert len(cache) == 3
    assert cache.get(keep.data, P.CUBE_KIND + "float32") is not None
    assert np.array_equal(E.sample(keep, dirs, runtime=rt), before)


def test_large_direction_sets_take_the_mapped_path_with_the_same_lookups():
    """From ``MAPPED_MIN`` directions on, ``sample`` writes them into a pooled device
    buffer instead of a host array: the same lookups, bit for bit, the same checks."""
    env = E.procedural("sky", 16)
    m = DR.MAPPED_MIN + 123
    dirs = RNG.normal(size=(m, 3))
    whole = E.sample(env, dirs)
    parts = [E.sample(env, dirs[k:k + 1000]) for k in range(0, m, 1000)]
    assert np.array_equal(whole, np.concatenate(parts))
    bad = dirs.copy()
    bad[m - 1] = np.nan
    with pytest.raises(InputError, match="directions: expected finite values"):
        E.sample(env, bad)
    bad[m - 1] = 0
    with pytest.raises(InputError, match=f"directions: zero-length direction at index {m - 1}"):
        E.sample(env, bad)
    assert np.array_equal(E.sample(env, dirs), whole)      # the pool still works
