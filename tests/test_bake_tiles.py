"""Banded baking equals whole-image baking: the uv layout scanned band by band and the
frontier margin dilation (``cltex.raster_uv``) against one whole-image scan and the dense
dilation they replace (bit for bit), and a batch baked in bands of a few rows against the
same batch in one band (bit for bit, every mesh kind and output). The device's float32
tangent space and 8-bit levels against their float64 NumPy references."""

import textwrap

import numpy as np
import pytest

from cltex import bake, mesh as meshes, raster_uv
from cltex.bake_textures import FLAT_NORMAL, encode_levels, normal_texture, tangent_space
from cltex.bump import NoiseHeight, perturb_normals
from cltex.color import linear_to_srgb
from cltex.imageio import read_levels, read_image, to_unorm
from cltex.raster import uv_gbuffer
from cltex.raster_scan import scan
from cltex.render import noise_settings, object_mesh
from cltex.scene import NoiseSpec, ObjectSpec


def dense_dilate(src, steps):
    """The dilation as uv_gbuffer did it before bands: ``steps`` dense passes of the 8
    shifts (edges, then corners) over the whole (H, W) map."""
    h, w = src.shape
    shifts = [(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)]
    for _ in range(steps):
        pad = np.pad(src, 1, constant_values=-1)
        out, todo = src.copy(), src < 0
        for di, dj in shifts:
            nb = pad[1 + di:1 + di + h, 1 + dj:1 + dj + w]
            take = todo & (nb >= 0)
            out[take] = nb[take]
            todo &= ~take
        src = out
    return src


def overlapping_mesh():
    """Two copies of a plane's uv layout, one shifted by a quarter: overlapping islands
    (the lowest face index must win where they overlap)."""
    p = meshes.plane()
    uv2 = p.uv * 0.6 + 0.25
    return meshes.Mesh(np.concatenate([p.vertices, p.vertices + [0, 0, 1]]),
                       np.concatenate([p.faces, p.faces + len(p.vertices)]),
                       uv=np.concatenate([p.uv * 0.6, uv2]))


MESHES = {"sphere": lambda: object_mesh(ObjectSpec(mesh="sphere")),
          "torus": lambda: object_mesh(ObjectSpec(mesh="torus")),
          "box": lambda: object_mesh(ObjectSpec(mesh="box")),
          "overlap": overlapping_mesh}


@pytest.mark.parametrize("name", sorted(MESHES))
@pytest.mark.parametrize("size,margin", [((97, 61), 5), ((128, 64), 16)])
def test_banded_layout_equals_one_scan(name, size, margin):
    mesh = MESHES[name]()
    w, h = size
    uvc = mesh.uv[mesh.faces]
    win, cover = scan(uvc[..., 0] * w, (1 - uvc[..., 1]) * h, w, h, count=True)
    want = dense_dilate(np.where(win >= 0, np.arange(w * h), -1).reshape(h, w), margin)
    for texels in (w * 3 + 7, w, 10 ** 9):            # bands of 3, 1 and all rows
        lay = raster_uv.uv_layout(mesh, w, h, margin=margin, band_texels=texels)
        assert np.array_equal(lay.frame.winner, win), texels
        assert np.array_equal(lay.overlap, cover >= 2)
        assert np.array_equal(lay.src.reshape(h, w), want)
    if name == "overlap":
        assert lay.overlap_texels > 100
    assert (want >= 0).sum() > (win >= 0).sum() or (win >= 0).all()


@pytest.mark.parametrize("steps", [0, 1, 2, 7, 40])
def test_frontier_dilation_equals_dense(steps):
    rng = np.random.default_rng(steps)
    for shape, p in [((40, 57), 0.01), ((33, 20), 0.2), ((16, 16), 0.0), ((9, 31), 1.0)]:
        src = np.where(rng.random(shape) < p, rng.integers(0, 10 ** 6, shape), -1)
        got = raster_uv.dilate(src.ravel(), shape[1], shape[0], steps).reshape(shape)
        assert np.array_equal(got, dense_dilate(src, steps)), (shape, p)


def test_band_equals_whole_gbuffer():
    mesh = object_mesh(ObjectSpec(mesh="torus"))
    whole, hits = uv_gbuffer(mesh, 96, 48, margin=6)
    lay = raster_uv.uv_layout(mesh, 96, 48, margin=6)
    for r0, r1 in [(0, 5), (5, 30), (30, 48), (47, 48)]:
        gb, _ = lay.band(r0, r1)
        tri = lay.faces(r0, r1)
        for k in ("position", "normal", "p_u", "p_v", "uv", "mask", "view_dir"):
            assert np.array_equal(getattr(gb, k), getattr(whole, k)[r0:r1]), (k, r0, r1)
        assert np.array_equal(tri.reshape(r1 - r0, 96), hits.triangle[r0:r1])


BATCH = """
    [defaults]
    size = [75, 44]
    margin = 3
    noise = { octaves = 3, frequency = 4.0 }
    [[jobs]]
    kind = "albedo"
    output = "a.png"
    colors = [[0.5, 0.1, 0.005], [0.85, 0.28, 0.02]]
    [[jobs]]
    kind = "albedo"
    mesh = "box"
    bits = 16
    output = "a16.png"
    [[jobs]]
    kind = "albedo"
    mesh = "torus"
    output = "a.npy"
    [[jobs]]
    kind = "normal"
    mesh = "torus"
    strength = 0.05
    output = "n.png"
    [[jobs]]
    kind = "normal"
    green = "directx"
    output = "n.npy"
    [[jobs]]
    kind = "height"
    output = "h.png"
    [[jobs]]
    kind = "height"
    mesh = "box"
    output = "h.tif"
"""


def test_batch_in_bands_equals_one_band(tmp_path, monkeypatch):
    outs = {}
    for texels in (10 ** 9, 75 * 2 + 1):               # one band; bands of 2 rows
        monkeypatch.setattr(raster_uv, "BAND_TEXELS", texels)
        d = tmp_path / str(texels)
        d.mkdir()
        (d / "b.toml").write_text(textwrap.dedent(BATCH))
        assert bake.run_batch(d / "b.toml", progress=False, jobs=1).exit_code == 0
        outs[texels] = d
    for f in sorted(outs[10 ** 9].iterdir()):
        if f.suffix == ".toml":
            continue
        g = outs[75 * 2 + 1] / f.name
        if f.suffix == ".png":
            assert np.array_equal(read_levels(f)[0], read_levels(g)[0]), f.name
        else:
            assert np.array_equal(read_image(f), read_image(g)), f.name


@pytest.mark.parametrize("mesh", ["sphere", "torus", "box"])
def test_device_tangent_space_matches_float64(mesh):
    gb, _ = uv_gbuffer(object_mesh(ObjectSpec(mesh=mesh)), 160, 80, margin=4)
    noise = NoiseSpec(octaves=3, frequency=8.0)
    n = perturb_normals(gb, NoiseHeight(noise_settings(noise)), strength=0.03, scheme="analytic")
    hit = gb.mask > 0.5
    for green in ("opengl", "directx"):
        got = normal_texture(gb, noise, strength=0.03, green=green)
        c = tangent_space(gb, n, green=green)
        want = np.broadcast_to(np.asarray(FLAT_NORMAL), c.shape).copy()
        want[hit] = 0.5 * (c[hit] + 1)
        assert np.abs(got - want).max() < 1e-6               # float32 of unit vectors
        assert np.array_equal(got[~hit], want[~hit])
        assert np.abs(got[hit] - 0.5).max() > 0.05, "the bump must show"


def test_levels_match_the_float64_rule():
    rng = np.random.default_rng(3)
    x = (rng.random((300, 200, 3)) * 1.2 - 0.1).astype(np.float32)
    x[0, :4, 0] = [0.0, 1.0, 0.0031308, 0.5]
    # the rounding is exact (to_unorm's of the float32 value): ties and their neighbours
    halves = ((np.arange(255) + 0.5) / 255).astype(np.float32)
    near = np.concatenate([halves, np.nextafter(halves, 0), np.nextafter(halves, 1),
                           np.float32([0.5, np.nan, -0.0, 1e-45])])
    assert np.array_equal(encode_levels(near), np.nan_to_num(to_unorm(np.nan_to_num(near), 8)))
    assert np.array_equal(encode_levels(x), to_unorm(x, 8))
    # sRGB-encoded: the curve in float32 against float64 (a level off only where 255 f(x)
    # lies within float32 rounding of a half)
    want = to_unorm(linear_to_srgb(x), 8)
    got = encode_levels(x, srgb=True)
    assert got.dtype == np.uint8 and got.shape == x.shape
    d = np.abs(got.astype(int) - want)
    assert d.max() <= 1 and np.count_nonzero(d) <= 1e-4 * d.size, (d.max(), np.count_nonzero(d))
    assert np.array_equal(encode_levels(x, 16, srgb=True), to_unorm(linear_to_srgb(x), 16))
