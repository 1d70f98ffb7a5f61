"""The fast paths of environment-map files (cltex/envmap.py, issue 12): 8- and 16-bit sRGB
files decoded through a table of levels straight into the planar data, 8-bit sRGB PNGs
encoded on the device (``envmap_device.encode_srgb8``), and ``from_faces`` in one copy.
Each is checked against the float path it replaces, to the bit."""

import numpy as np
import pytest
from PIL import Image

from cltex import device, imageio
from cltex import envmap as E
from cltex import envmap_device as D
from cltex import envmap_pack as P
from cltex import envmap_convert as C
from cltex.color import linear_to_srgb
from cltex.errors import InputError
from cltex.imageio import to_unorm

RNG = np.random.default_rng(12)


def host_codes(x):
    """The 8-bit code the host writes for linear ``x`` (save before the device encoder)."""
    with np.errstate(invalid="ignore"):
        return to_unorm(linear_to_srgb(x), 8)


def test_thresholds_are_the_host_rule(runtime):
    """t[k] is the least float32 of code k: its predecessor has code k - 1. The code is a
    non-decreasing step function of x over every float32 in [0, 1] (all 1.07e9 of them
    checked once, bench/RESULTS_envmap.md); here every 4099th bit pattern of [0, 1] and
    the neighbours of every threshold go through the kernel and the host rule."""
    t, lo = P.srgb8_tables()
    assert t[0] == -np.inf and t[256] == np.inf and np.all(np.diff(t) > 0)
    k = np.arange(1, 256)
    assert np.array_equal(host_codes(t[1:256]), k)
    assert np.array_equal(host_codes(np.nextafter(t[1:256], np.float32(-1))), k - 1)
    one = int(np.float32(1).view(np.int32))
    grid = np.arange(0, one + 1, 4099, dtype=np.int32).view(np.float32)
    near = np.concatenate([t[1:256], np.nextafter(t[1:256], np.float32(-1)),
                           np.nextafter(t[1:256], np.float32(2))])
    x = np.concatenate([grid, near]).astype(np.float32)
    assert np.array_equal(P.encode_srgb8(runtime, x, planar=False), host_codes(x))


def test_encoder_special_values(runtime):
    x = np.array([np.nan, -np.nan, np.inf, -np.inf, -0.0, 0.0, 1e-45, -1e-30, 1.0, 1.5, 3e38,
                  np.nextafter(np.float32(1), np.float32(0))], np.float32)
    assert np.array_equal(P.encode_srgb8(runtime, x, planar=False), host_codes(x))


@pytest.mark.parametrize("shape", [(1, 5, 7), (2, 3, 3), (3, 33, 66), (4, 1, 130), (3, 6, 4, 4)])
def test_encoder_planar_layout(runtime, shape):
    """Planar (C, ...) data comes back as (..., C) codes, values of any range."""
    data = (RNG.normal(size=shape) * 0.7 + 0.3).astype(np.float32)
    got = P.encode_srgb8(runtime, data)
    assert got.shape == shape[1:] + shape[:1] and got.dtype == np.uint8
    assert np.array_equal(got, host_codes(np.moveaxis(data, 0, -1)))


def test_encoder_empty(runtime):
    assert P.encode_srgb8(runtime, np.zeros((3, 0, 4), np.float32)).shape == (0, 4, 3)


@pytest.mark.parametrize("layout, env", [
    ("hcross", E.procedural("sky", 16)), ("vcross", E.procedural("room", 8)),
    ("strip", E.procedural("room", 8)), ("faces", E.procedural("sky", 8)),
    (None, E.convert(E.procedural("sky", 16), "latlong", 16)),
    (None, E.convert(E.procedural("room", 16), "angular", 20)),
])
def test_save_writes_the_host_bytes(tmp_path, monkeypatch, layout, env):
    """A PNG written through the device encoder has the bytes of the host path's."""
    name = "x_{face}.png" if layout == "faces" else "x.png"
    dev = E.save(env, tmp_path / ("dev_" + name), layout)
    monkeypatch.setattr(E, "_srgb8_codes", lambda env, runtime: None)
    host = E.save(env, tmp_path / ("host_" + name), layout)
    assert len(dev) == len(host) == (6 if layout == "faces" else 1)
    for a, b in zip(dev, host):
        assert a.read_bytes() == b.read_bytes()


def test_save_checks_before_encoding(tmp_path):
    env = E.procedural("sky", 4)
    with pytest.raises(InputError, match="layout: expected one of hcross"):
        E.save(env, tmp_path / "a.png", "diagonal")
    with pytest.raises(InputError, match="a template with"):
        E.save(env, tmp_path / "a.png", "faces")


def _files(tmp_path):
    """(path, layout) pairs of 8- and 16-bit files of every mode the table path reads."""
    out = []
    cross = (RNG.random((12, 16, 3)) * 255).astype(np.uint8)
    Image.fromarray(cross).save(tmp_path / "cross.png")
    out.append((tmp_path / "cross.png", None))
    Image.fromarray(cross).save(tmp_path / "cross.jpg", quality=90)
    out.append((tmp_path / "cross.jpg", None))
    Image.fromarray(cross).convert("P").save(tmp_path / "pal.png")
    out.append((tmp_path / "pal.png", "hcross"))
    imageio.write_image(tmp_path / "v16.png", RNG.random((16, 12, 3)), bits=16)
    out.append((tmp_path / "v16.png", "vcross"))
    imageio.write_image(tmp_path / "g16.png", RNG.random((6, 12)), bits=16)
    out.append((tmp_path / "g16.png", None))
    Image.fromarray((RNG.random((8, 8, 4)) * 255).astype(np.uint8)).save(tmp_path / "ball.png")
    out.append((tmp_path / "ball.png", "mirrorball"))
    Image.fromarray((RNG.random((8, 8, 2)) * 255).astype(np.uint8), "LA").save(tmp_path / "la.png")
    out.append((tmp_path / "la.png", "angular"))
    Image.fromarray((RNG.random((4, 24)) * 255).astype(np.uint8)).save(tmp_path / "strip.png")
    out.append((tmp_path / "strip.png", None))
    return out


def test_load_through_levels_is_the_float_path(tmp_path, monkeypatch):
    """envmap.load of an sRGB 8/16-bit file through the table of levels gives the data of
    the float path (read_image, then srgb_to_linear in float64, then float32), to the bit."""
    files = _files(tmp_path)
    fast = [E.load(p, lay) for p, lay in files]
    monkeypatch.setattr(imageio, "read_levels", lambda path: None)
    for (p, lay), a in zip(files, fast):
        b = E.load(p, lay)
        assert (a.projection, a.latlong_axes) == (b.projection, b.latlong_axes), p
        assert a.data.dtype == np.float32 and a.data.flags.c_contiguous
        assert np.array_equal(a.data, b.data), p


def test_load_faces_template_through_levels(tmp_path, monkeypatch):
    for name in E.FACE_NAMES:
        Image.fromarray((RNG.random((4, 4, 3)) * 255).astype(np.uint8)).save(tmp_path / f"{name}.png")
    fast = E.load(str(tmp_path / "{face}.png"))
    monkeypatch.setattr(imageio, "read_levels", lambda path: None)
    assert np.array_equal(fast.data, E.load(str(tmp_path / "{face}.png")).data)


def test_load_levels_errors_as_before(tmp_path):
    Image.fromarray(np.zeros((5, 7, 3), np.uint8)).save(tmp_path / "odd.png")
    with pytest.raises(InputError, match="cannot tell the layout of a 7x5 image"):
        E.load(tmp_path / "odd.png")
    with pytest.raises(InputError, match="a hcross image needs width:height = 4:3"):
        E.load(tmp_path / "odd.png", "hcross")
    with pytest.raises(InputError, match="a lat-long image needs width = 2 x height"):
        E.load(tmp_path / "odd.png", "latlong")
    with pytest.raises(InputError, match="six face files"):
        E.load(tmp_path / "odd.png", "faces")


def test_read_levels(tmp_path):
    q = (RNG.random((5, 6, 3)) * 255).astype(np.uint8)
    Image.fromarray(q).save(tmp_path / "a.png")
    levels, top = imageio.read_levels(tmp_path / "a.png")
    assert top == 255 and np.array_equal(levels, q)
    np.testing.assert_array_equal(levels.astype(np.float32) / 255.0, imageio.read_image(tmp_path / "a.png"))
    imageio.write_image(tmp_path / "b.png", RNG.random((4, 4)), bits=16)
    levels, top = imageio.read_levels(tmp_path / "b.png")
    assert top == 65535 and levels.dtype == np.uint16
    np.testing.assert_array_equal(levels.astype(np.float32) / 65535.0, imageio.read_image(tmp_path / "b.png"))
    np.save(tmp_path / "c.npy", np.zeros((2, 2)))
    assert imageio.read_levels(tmp_path / "c.npy") is None
    with pytest.raises(InputError, match="file not found"):
        imageio.read_levels(tmp_path / "missing.png")


def test_write_levels(tmp_path):
    q = (RNG.random((5, 6, 3)) * 255).astype(np.uint8)
    path = imageio.write_image(tmp_path / "a.png", q, levels=True)
    assert np.array_equal(np.asarray(Image.open(path)), q)
    with pytest.raises(InputError, match="values: expected uint8 levels for 8 bits"):
        imageio.write_image(tmp_path / "b.png", q.astype(np.float32), levels=True)
    with pytest.raises(InputError, match="integer levels are written as PNG only"):
        imageio.write_image(tmp_path / "b.npy", q, levels=True)


@pytest.mark.parametrize("faces", [
    RNG.random((6, 5, 5, 3)), RNG.random((6, 4, 4)).astype(np.float32),
    (RNG.random((6, 3, 3, 2)) * 100).astype(np.uint8), list(RNG.random((6, 2, 2, 4))),
])
def test_from_faces_one_copy(faces):
    """One copy into page-aligned planar float32: the old stack-and-transpose result."""
    env = E.from_faces(faces)
    arr = np.asarray(faces)
    want = np.moveaxis(arr if arr.ndim == 4 else arr[..., None], -1, 0).astype(np.float32)
    assert env.data.flags.c_contiguous and env.data.dtype == np.float32
    assert env.data.ctypes.data % device.PAGE == 0
    assert np.array_equal(env.data, want)
    assert not np.shares_memory(env.data, arr)


def test_from_faces_overflowing_float32():
    """float64 values past float32's range are refused as the constructor refused them."""
    faces = np.ones((6, 2, 2, 3))
    faces[2, 1, 1, 0] = 1e39
    with pytest.raises(InputError, match="^data: expected a non-empty array of finite values$"):
        E.from_faces(faces)
    with pytest.raises(InputError, match="^data: expected a non-empty array of finite values$"):
        E.from_faces(np.zeros((6, 0, 0, 3)))


def test_header_hint_is_what_load_gives(tmp_path):
    """convert_file's device-ahead thread prepares for the map the header announces: the
    projection, channels and size that load then gives."""
    for path, layout in _files(tmp_path):
        if path.suffix == ".jpg":
            continue
        env = E.load(path, layout)
        assert E._header(path, layout) == (env.projection, env.channels, env.size), path
    assert E._header(tmp_path / "missing.png", None) is None
    assert E._header(str(tmp_path / "{face}.png"), None) is None


def test_prepare_convert_builds_what_convert_uses(tmp_path):
    """prepare_convert loads every program the conversion and the PNG encoding then use
    (a runtime of its own, so nothing was built before), and makes nothing for arguments
    convert refuses."""
    from cltex.runtime import Runtime

    rt = Runtime()
    C.prepare_convert(rt, "cube", 3, 8, "latlong", 8, encode=True)
    built = set(rt._programs)
    env = E.EnvMap("cube", RNG.random((3, 6, 8, 8), dtype=np.float32))
    out = E.convert(env, "latlong", 8, runtime=rt)
    P.encode_srgb8(rt, out.data)
    assert set(rt._programs) == built
    rt2 = Runtime()
    C.prepare_convert(rt2, "cube", 3, 8, "latlong", -1)
    C.prepare_convert(rt2, "cube", 3, 8, "latlong", 8, filter="bogus")
    assert not rt2._programs


def test_convert_file_with_the_thread_ahead(tmp_path, monkeypatch):
    """The same files with and without the device-ahead thread; a bad input still fails
    with its own message."""
    env = E.procedural("sky", 16)
    src = E.save(env, tmp_path / "cross.png")[0]
    a = E.convert_file(src, tmp_path / "a.png", "latlong", 16)[0]
    monkeypatch.setattr(E, "_device_ahead", lambda *args, **kw: None)
    b = E.convert_file(src, tmp_path / "b.png", "latlong", 16)[0]
    assert a.read_bytes() == b.read_bytes()
    monkeypatch.undo()
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    with pytest.raises(InputError, match="bad.png: not a readable image"):
        E.convert_file(tmp_path / "bad.png", tmp_path / "c.png", "latlong", 16)


@pytest.mark.parametrize("c", [1, 2, 3, 4])
def test_faces_packed_on_the_device(runtime, c):
    """One (6, N, N, C) float32 array of 1 MB or more, with a runtime made, is made planar
    on the device: the host path's data to the bit, the cube's unpadded device copy
    (``planar_cube``); no padded cube until a lookup needs one (then ``pad_cube``'s); the conversions
    and lookups the host path's."""
    import pyopencl as cl
    from cltex.envmap_maps import from_faces as host_from_faces
    from cltex.envmap_tables import pad_cube

    n = int(np.ceil(np.sqrt(P.FACES_ON_DEVICE_MIN / (24 * c)))) + 1
    faces = RNG.random((6, n, n, c), dtype=np.float32)
    env, want = E.from_faces(faces), host_from_faces(faces)
    assert np.array_equal(env.data, want.data) and env.data.ctypes.data % device.PAGE == 0
    assert not np.shares_memory(env.data, faces)
    cache = device.cache(runtime)
    assert cache.get(env.data, P.CUBE_KIND + "float32") is None
    # a CPU device reads the array itself, uncached (a cached buffer would hold the array,
    # keeping its memory from the recycling pool); other devices cache one copy
    assert (cache.get(env.data, P.PLANAR_KIND) is None) == P.zero_copy(runtime)
    planar = P.planar_cube(runtime, env)
    copy = np.empty_like(want.data)
    cl.enqueue_copy(runtime.queue, copy, planar)
    assert np.array_equal(copy, want.data)
    for _ in range(3):              # direct kernel, table build, table (planar + edges)
        assert np.array_equal(E.to_latlong(env, 32).data, E.to_latlong(want, 32).data)
    dirs = RNG.normal(size=(100, 3))
    assert np.array_equal(E.sample(env, dirs), E.sample(want, dirs))
    buf = cache.get(env.data, P.CUBE_KIND + "float32")            # made for the lookups
    padded = np.empty((c, 6, n + 2, n + 2), np.float32)
    cl.enqueue_copy(runtime.queue, padded, buf)
    assert np.array_equal(padded, pad_cube(want.data))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_faces_on_the_device_refuse_as_the_host(bad):
    faces = RNG.random((6, 256, 256, 3), dtype=np.float32)
    faces[4, 255, 3, 2] = bad
    with pytest.raises(InputError) as info:
        E.from_faces(faces)
    assert str(info.value) == "faces[+Z]: contains NaN or infinite values"


def test_faces_on_the_device_only_where_it_pays(monkeypatch):
    """Lists, other types, small or non-contiguous arrays, and a process without a
    runtime take the host path."""
    calls = []
    monkeypatch.setattr(E, "faces_on_device", lambda rt, f: calls.append(1))
    big = RNG.random((6, 256, 256, 3), dtype=np.float32)
    for faces in (list(big), big.astype(np.float64), big[:, :64, :64]):
        E.from_faces(faces)
    assert calls == []
    rt = D.resolve(None)
    assert P.faces_on_device(rt, np.ascontiguousarray(big[:, ::2, ::2])) is not None
    assert P.faces_on_device(rt, big[:, ::2, ::2]) is None         # not C-contiguous
    assert P.faces_on_device(rt, big[:, :, :255]) is None          # not square
    monkeypatch.setattr(E, "_runtime_made", lambda: None)
    assert np.array_equal(E.from_faces(big).data, np.moveaxis(big, -1, 0))
    assert calls == []
