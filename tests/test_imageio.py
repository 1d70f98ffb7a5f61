"""Image I/O round trips and errors."""

import numpy as np
import pytest

from cltex import imageio
from cltex.errors import InputError


@pytest.mark.parametrize("bits", [8, 16])
def test_png_gray_round_trip(tmp_path, bits):
    ramp = np.linspace(0, 1, 256, dtype=np.float32)[None, :].repeat(4, axis=0)
    path = imageio.write_image(tmp_path / "r.png", ramp, bits=bits)
    back = imageio.read_image(path)
    step = 1.0 / ((1 << bits) - 1)
    assert np.abs(back - ramp).max() <= 0.5 * step + 1e-7


def test_png16_rgb_written_by_our_encoder_decodes(tmp_path):
    import zlib

    rgb = np.random.default_rng(0).random((5, 7, 3)).astype(np.float32)
    path = imageio.write_image(tmp_path / "c.png", rgb, bits=16)
    data = path.read_bytes()
    idat = data[data.index(b"IDAT") + 4: data.index(b"IEND") - 8]
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(5, -1)[:, 1:]
    decoded = raw.copy().view(">u2").reshape(5, 7, 3) / 65535.0
    assert np.abs(decoded - rgb).max() <= 0.5 / 65535 + 1e-7


def test_npy_and_tiff_keep_floats(tmp_path):
    a = np.random.default_rng(1).normal(size=(9, 11)).astype(np.float32)
    for name in ("a.npy", "a.tif"):
        np.testing.assert_array_equal(imageio.read_image(imageio.write_image(tmp_path / name, a)), a)


def test_errors_name_the_file(tmp_path):
    with pytest.raises(InputError, match="missing.png"):
        imageio.read_image(tmp_path / "missing.png")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    with pytest.raises(InputError, match="bad.png"):
        imageio.read_image(bad)
    nan = tmp_path / "nan.npy"
    np.save(nan, np.array([[np.nan]], np.float32))
    with pytest.raises(InputError, match="NaN"):
        imageio.read_image(nan)
    with pytest.raises(InputError, match="shape"):
        imageio.write_image(tmp_path / "x.png", np.zeros((2, 2, 2)))


@pytest.mark.parametrize("ext, rel_tol", [(".exr", 0.0), (".hdr", 1 / 128)])
def test_hdr_round_trip(tmp_path, ext, rel_tol):
    """Linear float RGB beyond 1 survives: EXR exactly (float32 channels), Radiance RGBE to
    its 8-bit shared-exponent mantissa (relative 1/128 of the largest channel)."""
    pytest.importorskip("OpenEXR" if ext == ".exr" else "cv2")
    rgb = (np.random.default_rng(2).random((6, 10, 3)) * 40).astype(np.float32)
    back = imageio.read_image(imageio.write_image(tmp_path / f"sky{ext}", rgb))
    assert back.shape == rgb.shape
    assert np.all(np.abs(back - rgb) <= rel_tol * rgb.max(axis=-1, keepdims=True) + 1e-6)


def test_hdr_environment_loads_linear(tmp_path):
    """An .exr lat-long environment is read as linear radiance (no sRGB decode)."""
    pytest.importorskip("OpenEXR")
    import cltex.envmap as envmap

    ll = np.full((16, 32, 3), 7.5, np.float32)
    imageio.write_image(tmp_path / "env.exr", ll)
    env = envmap.load(tmp_path / "env.exr", "latlong")
    assert np.allclose(envmap.sample(env, np.array([[0.0, 1.0, 0.0]])), 7.5)


def test_bad_exr_names_the_file(tmp_path):
    pytest.importorskip("OpenEXR")
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an exr")
    with pytest.raises(InputError, match="bad.exr"):
        imageio.read_image(bad)


def test_atomic_write_failing_half_way_keeps_the_old_file(tmp_path):
    """``write`` puts half its bytes on disk and raises: the old file is as it was, no
    temporary is left, and the OSError becomes a one-line WriteError naming the file."""
    import errno

    path = tmp_path / "a.npy"
    path.write_bytes(b"old")

    def write(tmp):
        with open(tmp, "wb") as f:
            f.write(b"x" * 1000)
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(imageio.WriteError) as exc:
        imageio.atomic_write(path, write)
    assert str(exc.value) == f"{path}: cannot write (No space left on device)"
    assert isinstance(exc.value, OSError) and exc.value.errno == errno.ENOSPC
    assert path.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["a.npy"]


def test_output_checks_before_work(tmp_path):
    with pytest.raises(InputError, match="unsupported file type '.bmp'"):
        imageio.check_output(tmp_path / "x.bmp")
    with pytest.raises(InputError, match="output folder .* does not exist"):
        imageio.check_output(tmp_path / "no" / "x.png")
    (tmp_path / "f").write_bytes(b"")
    with pytest.raises(InputError, match="output folder .* is a file, not a folder"):
        imageio.check_output(tmp_path / "f" / "x.png")
    assert imageio.check_output(tmp_path / "x.png") == tmp_path / "x.png"


@pytest.mark.parametrize("shape,dtype", [((37, 23, 3), np.uint8), ((30, 17), np.uint8),
                                         ((21, 9, 4), np.uint8), ((19, 11), np.uint16)])
def test_png_stream_in_uneven_bands_reads_back_exactly(tmp_path, shape, dtype):
    from cltex.imageio import PngStream, read_levels

    rng = np.random.default_rng(len(shape))
    q = rng.integers(0, np.iinfo(dtype).max + 1, shape, dtype=dtype)
    q[:5] = q[0]                                   # repeated rows: Up-filtered zeros
    s = PngStream(shape[1], shape[0], shape[2] if len(shape) == 3 else 1, dtype)
    for r0, r1 in [(0, 1), (1, 8), (8, 8), (8, 15), (15, shape[0])]:
        s.add(q[r0:r1])
    imageio.write_image(tmp_path / "s.png", s)
    imageio.write_image(tmp_path / "w.png", q, bits=8 * q.dtype.itemsize, levels=True)
    for name in ("s.png", "w.png"):
        got, top = read_levels(tmp_path / name)
        assert top == np.iinfo(dtype).max and np.array_equal(got, q), name
    s = PngStream(shape[1], shape[0], shape[2] if len(shape) == 3 else 1, dtype)
    s.add(q[:3])
    with pytest.raises(InputError, match="rows"):
        s.data()                                   # rows missing: no file
    with pytest.raises(InputError, match="rows"):
        PngStream(4, 4).add(np.zeros((2, 5, 3), np.uint8))
