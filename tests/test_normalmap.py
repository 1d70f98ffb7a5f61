"""Tangent-space normal maps in the scene renderer (cltex/normalmap.py, kernels/normalmap.cl):
the kernel against its float64 reference at the renderer's own faces and barycentrics, a
flat map against no map, a map baked with mikktspace.from_world read back as baked, a
``cltex bake`` noise normal map rendered as the bump it was baked from, the DirectX green,
and bad input."""

import numpy as np
import pytest

import cli
from cltex import imageio, mesh as meshes, mikktspace, normalmap, raster, render_material
from cltex.camera import Camera
from cltex.errors import InputError
from cltex.render import prepare, render_scene, scene_mesh, shade_view
from cltex.render_prepare import object_mesh
from cltex.scene import (NORMAL_GREENS, CameraSpec, EnvironmentSpec, LightSpec, MaterialSpec,
                         NoiseSpec, ObjectSpec, Scene, load_scene)
from cltex.bump_height import GREENS

# float32 kernel vs float64 reference: the same inputs (faces, barycentrics, uv), so only
# the float32 frame sum, tap fractions and normalisation differ (measured 3.3e-5 worst on a
# random 64 x 48 map, whose texels change by up to 1 per texel; 6.7e-6 at the renderer's pixels)
KERNEL_TOL = 1e-4


def _scene(mats, width=64, objects=None):
    """One light, a constant ambient, no environment light; object 0 a plain sphere
    (material "p"), object 1 a sphere in material "m" (its faces are not the scene mesh's
    first: the face offset is exercised)."""
    objs = objects or (ObjectSpec(mesh="sphere", material="p", translate=(-1.0, 0, 0), scale=0.6),
                       ObjectSpec(mesh="sphere", material="m", translate=(0.35, 0, 0.1), scale=0.8))
    return Scene(camera=CameraSpec(eye=(0.3, -3.6, 1.1), target=(0.2, 0, 0), fov=38, width=width),
                 environment=EnvironmentSpec(size=16, lighting="none", sun="off"),
                 lights=(LightSpec(),), materials={"p": MaterialSpec(), **mats}, objects=objs)


def _view(scene, runtime):
    c = scene.camera
    aux = {}
    img = shade_view(prepare(scene), Camera(c.eye, c.target, c.up, c.fov), c.width, c.width,
                     runtime=runtime, aux=aux)
    return img, aux


def _random_map(path, h=48, w=64, seed=1):
    img = np.random.default_rng(seed).random((h, w, 3)).astype(np.float32)
    img[..., 2] = 0.5 + 0.5 * img[..., 2]          # c.z >= 0: a plausible map
    np.save(path, img)
    return img


def test_options_have_one_home():
    assert NORMAL_GREENS == GREENS
    assert (normalmap.FILTER, normalmap.WRAP) == (render_material.IMAGE_FILTER,
                                                  render_material.IMAGE_WRAP) == ("bilinear", "repeat")


def test_kernel_matches_float64_reference_at_the_renderers_pixels(runtime, tmp_path):
    """The renderer's normals of the normal-mapped object against normalmap.perturb_reference
    (bump.sample of each channel, then mikktspace.to_world on frames_at of the float64
    corner_frames) at the face, barycentrics and uv a footprint rasterisation of the same
    view gives: within KERNEL_TOL."""
    img = _random_map(tmp_path / "n.npy")
    for green, strength in (("opengl", 1.0), ("directx", 0.6)):
        scene = _scene({"m": MaterialSpec(normal_image=str(tmp_path / "n.npy"), normal_green=green,
                                          normal_strength=strength)})
        _, aux = _view(scene, runtime)
        prep = prepare(scene)
        sm = scene_mesh(prep)
        c = scene.camera
        gb, hits = raster.rasterize(sm.mesh, Camera(c.eye, c.target, c.up, c.fov), c.width,
                                    footprint=True, runtime=runtime)
        tri = hits.triangle.ravel()
        obj = aux["object"].ravel()
        pix = np.flatnonzero((obj == 1) & (tri >= 0))
        pix = pix[sm.face_object[tri[pix]] == 1]
        assert len(pix) > 500
        first = np.searchsorted(sm.face_object, 1)
        view = gb.view_dir.reshape(-1, 3)[pix]
        want = normalmap.perturb_reference(prep.meshes[1], tri[pix] - first,
                                           hits.bary.reshape(-1, 3)[pix],
                                           gb.uv.reshape(-1, 2)[pix], img,
                                           strength=strength, green=green, view=view)
        got = aux["normals"].reshape(-1, 3)[pix]
        err = np.abs(got - want).max()
        assert err < KERNEL_TOL, f"{green}: {err}"
        # some faced away from the viewer and were bent (the bump pass's face_viewer rule)
        unbent = normalmap.perturb_reference(prep.meshes[1], tri[pix] - first,
                                             hits.bary.reshape(-1, 3)[pix],
                                             gb.uv.reshape(-1, 2)[pix], img,
                                             strength=strength, green=green)
        away = np.sum(unbent * view, 1) < 0
        assert away.sum() > 5 and np.all(np.sum(want * view, 1) > 0)
        # and the map did something: far from the interpolated normal
        assert np.abs(got - gb.normal.reshape(-1, 3)[pix]).max() > 0.3


def test_kernel_matches_reference_on_mirrored_uvs(runtime):
    """perturb against perturb_reference at random points of a plane whose uvs are
    mirrored in u (bitangent sign -1 everywhere) and of a uv sphere; uv None: interpolated
    from the mesh's."""
    rng = np.random.default_rng(3)
    img = rng.random((33, 17, 3)).astype(np.float32)
    p = meshes.plane(segments=(4, 3))
    mirrored = meshes.Mesh(p.vertices, p.faces, p.uv * [-1, 1] + [1, 0], p.normals, "mirrored")
    assert np.all(mikktspace.corner_frames(mirrored)[..., 6] == -1)
    for m in (mirrored, meshes.uv_sphere(segments=24, rings=12)):
        faces = rng.integers(0, len(m.faces), 4000)
        bary = rng.dirichlet((1, 1, 1), 4000)
        got = normalmap.perturb(m, faces, bary, None, img, strength=1.3, runtime=runtime)
        want = normalmap.perturb_reference(m, faces, bary, None, img, strength=1.3)
        assert np.abs(got - want).max() < KERNEL_TOL, m.name
        np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1, atol=1e-6)


def test_flat_map_renders_as_no_map(runtime, tmp_path):
    """A flat map (0.5, 0.5, 1) as a 16-bit PNG (32768 / 65535: c.xy = 1.5e-5) and as a
    .npy (exactly flat): the sRGB render within one 8-bit level of the render without a
    map. (An 8-bit PNG's 128 / 255 reads as c.xy = 1/255, a 0.3 degree tilt, as in glTF
    and Blender: up to 3 levels on a highlight, so it is not the flat map here.)"""
    imageio.write_image(tmp_path / "flat.png", np.full((4, 4, 3), (0.5, 0.5, 1.0), np.float32),
                        bits=16)
    np.save(tmp_path / "flat.npy", np.full((4, 4, 3), (0.5, 0.5, 1.0), np.float32))
    base = render_scene(_scene({"m": MaterialSpec()}, 96), runtime=runtime)
    for name in ("flat.png", "flat.npy"):
        img = render_scene(_scene({"m": MaterialSpec(normal_image=str(tmp_path / name))}, 96),
                           runtime=runtime)
        diff = np.abs(np.round(img * 255) - np.round(base * 255)).max()
        assert diff <= 1, f"{name}: {diff} levels"


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))


def test_map_baked_with_from_world_reads_back_as_baked(runtime, tmp_path):
    """Property: a known normal field n(p) (the sphere's normal tilted by a smooth
    world-space wave, up to 25 degrees) baked into a 512 x 256 map with
    mikktspace.from_world at each texel's face and barycentrics (raster.uv_gbuffer), then
    rendered: the shading normals reproduce n at the pixels' positions within 0.1 degrees
    (bilinear filtering of a smooth field; measured 0.031 worst, 0.006 mean), away from
    the uv seam (2 texels), the poles (v within 0.04 of 0 or 1, where the uv frame
    degenerates) and where n . V < 0.05 (bent towards the viewer there, as a bump is)."""
    obj = ObjectSpec(mesh="sphere", material="m", translate=(0.35, 0, 0.1), scale=0.8)
    centre, radius = np.array(obj.translate), 0.8

    def field(p):
        q = (p - centre) / radius
        wave = np.stack([np.sin(5 * q[:, 1]), np.cos(4 * q[:, 2]), np.sin(3 * q[:, 0])], -1)
        n = q + 0.35 * wave
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    m = object_mesh(obj)
    W, H = 512, 256
    gb, hits = raster.uv_gbuffer(m, W, H, margin=4, runtime=runtime)
    tri = hits.triangle.ravel()
    ok = tri >= 0
    c = np.tile([0.0, 0.0, 1.0], (W * H, 1))
    T, s, N = mikktspace.frames_at(mikktspace.corner_frames(m), tri[ok], hits.bary.reshape(-1, 3)[ok])
    c[ok] = mikktspace.from_world(field(gb.position.reshape(-1, 3)[ok].astype(np.float64)), T, s, N)
    np.save(tmp_path / "baked.npy", ((c + 1) / 2).reshape(H, W, 3).astype(np.float32))
    objs = (ObjectSpec(mesh="sphere", material="p", translate=(-1.0, 0, 0), scale=0.6), obj)
    scene = _scene({"m": MaterialSpec(normal_image=str(tmp_path / "baked.npy"))}, 160, objs)
    _, aux = _view(scene, runtime)
    uv = aux["gbuffer"].uv.reshape(-1, 2)
    sel = ((aux["object"].ravel() == 1) & (uv[:, 0] > 2 / W) & (uv[:, 0] < 1 - 2 / W)
           & (uv[:, 1] > 0.04) & (uv[:, 1] < 0.96))
    field_v = np.sum(field(aux["gbuffer"].position.reshape(-1, 3).astype(np.float64))
                     * aux["gbuffer"].view_dir.reshape(-1, 3), 1)
    sel &= field_v > 0.05
    assert sel.sum() > 5000
    want = field(aux["gbuffer"].position.reshape(-1, 3)[sel].astype(np.float64))
    got = aux["normals"].reshape(-1, 3)[sel].astype(np.float64)
    err = _angle_deg(got, want)
    assert err.max() < 0.1, f"max {err.max():.3f} deg, mean {err.mean():.4f}"
    tilt = _angle_deg(want, aux["gbuffer"].normal.reshape(-1, 3)[sel])
    assert tilt.max() > 15, "the field should be far from the interpolated normal"


def test_directx_green_flips_the_bitangent_component(runtime, tmp_path):
    """green = "directx" reads the map as OpenGL reads it with G -> 1 - G: in the frame
    (mikktspace.from_world of the result) the bitangent component flips sign, the others
    stay; through the scene key as through the API."""
    img = _random_map(tmp_path / "n.npy")
    flipped = img.copy()
    flipped[..., 1] = 1 - flipped[..., 1]
    np.save(tmp_path / "f.npy", flipped)
    m = meshes.uv_sphere(segments=24, rings=12)
    rng = np.random.default_rng(5)
    faces, bary = rng.integers(0, len(m.faces), 3000), rng.dirichlet((1, 1, 1), 3000)
    dx = normalmap.perturb(m, faces, bary, None, img, green="directx", runtime=runtime)
    gl = normalmap.perturb(m, faces, bary, None, img, green="opengl", runtime=runtime)
    gl_f = normalmap.perturb(m, faces, bary, None, flipped, green="opengl", runtime=runtime)
    assert np.abs(dx - gl_f).max() < 1e-5
    frame = mikktspace.frames_at(mikktspace.corner_frames(m), faces, bary)
    c_dx = mikktspace.from_world(dx.astype(np.float64), *frame)
    c_gl = mikktspace.from_world(gl.astype(np.float64), *frame)
    np.testing.assert_allclose(c_dx, c_gl * [1, -1, 1], atol=5e-5)
    assert np.abs(c_gl[:, 1]).max() > 0.3
    # the scene key
    views = {}
    for key, name, green in (("dx", "n.npy", "directx"), ("gl_f", "f.npy", "opengl")):
        s = _scene({"m": MaterialSpec(normal_image=str(tmp_path / name), normal_green=green)}, 48)
        views[key] = _view(s, runtime)[1]["normals"]
    np.testing.assert_allclose(views["dx"], views["gl_f"], atol=1e-5)


def _write_scene(tmp_path, material: str, mesh: str = "sphere") -> str:
    p = tmp_path / "scene.toml"
    p.write_text(f'[materials.m]\n{material}\n[[objects]]\nmesh = "{mesh}"\nmaterial = "m"\n'
                 '[camera]\nwidth = 16\n[environment]\nsize = 16\n[output]\npath = "out.png"\n')
    return str(p)


@pytest.mark.parametrize("material, message", [
    ('normal_image = "n.png"\nnormal_green = "up"', "materials.m.normal_green: expected opengl or directx, got 'up'"),
    ('normal_image = "n.png"\nnormal_strength = -1.0', "materials.m.normal_strength: expected 0..100, got -1.0"),
    ('normal_image = "n.png"\nnormal_strength = nan', "materials.m.normal_strength: expected a finite number, got nan"),
    ('normal_image = "n.png"\nbump_noise = {}', r"materials.m.normal_image: expected a normal map or a bump \(bump_noise\), not both"),
    ('normal_image = "n.png"\nbump_image = "n.png"', r"materials.m.normal_image: expected a normal map or a bump \(bump_image\), not both"),
    ('normal_image = "none.png"', "materials.m.normal_image: no such file .*none.png"),
])
def test_bad_scene_keys(tmp_path, material, message):
    imageio.write_image(tmp_path / "n.png", np.full((4, 4, 3), 0.5, np.float32))
    path = _write_scene(tmp_path, material)
    with pytest.raises(InputError, match=message) as exc:
        prepare(load_scene(path))
    assert str(exc.value).startswith(path) and "\n" not in str(exc.value)


def test_mesh_without_uvs(tmp_path, monkeypatch):
    """A normal-mapped object whose mesh has no uvs: one line naming the scene file, the
    material's key and the object. (A mesh file without uvs gets projected ones from
    mesh.load_mesh, so the object's mesh is replaced by one without.)"""
    from cltex import render_prepare

    imageio.write_image(tmp_path / "n.png", np.full((4, 4, 3), 0.5, np.float32))
    (tmp_path / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    path = _write_scene(tmp_path, 'normal_image = "n.png"', "tri.obj")
    bare = meshes.Mesh(np.eye(3), np.array([[0, 1, 2]]), None, None, "tri")
    monkeypatch.setattr(render_prepare, "object_mesh", lambda obj: bare)
    with pytest.raises(InputError) as exc:
        prepare(load_scene(path))
    msg = str(exc.value)
    assert msg == (f"{path}: materials.m.normal_image: expected a mesh with uvs (a tangent-space "
                   f"normal map), objects[0].mesh {tmp_path / 'tri.obj'} has none"), msg


@pytest.mark.parametrize("make, message", [
    (lambda p: imageio.write_image(p / "n.png", np.full((4, 4), 0.5, np.float32)),
     r"n.png: expected an RGB normal map \(3 channels\), got a gray image"),
    (lambda p: np.save(p / "n.npy", np.full((4, 4, 3), 1.5, np.float32)),
     r"n.npy: expected values in \[0, 1\] \(a normal map's \(c \+ 1\) / 2\), got values in \[1.5, 1.5\]"),
    (lambda p: np.save(p / "n.npy", np.full((4, 4, 2), 0.5, np.float32)),
     r"n.npy: expected an RGB normal map \(3 channels\), got 2 channels"),
])
def test_bad_map_files_through_the_cli(tmp_path, capsys, make, message):
    """A map file the renderer cannot read as a normal map: the CLI prints one line that
    names the scene file, the key and the file, exits 1, and writes no image."""
    make(tmp_path)
    name = "n.png" if (tmp_path / "n.png").exists() else "n.npy"
    path = _write_scene(tmp_path, f'normal_image = "{name}"')
    code = cli.main(["render", path])
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1, err
    assert f"{path}: materials.m.normal_image: " in err
    import re
    assert re.search(message, err), err
    assert not (tmp_path / "out.png").exists()


def test_api_input_checks_and_no_fetch_outside_buffers(runtime):
    """perturb refuses faces out of range, mismatched lengths, maps outside [0, 1] and
    negative strengths; uvs far outside [0, 1] (a float32 texel coordinate past int range)
    still give unit normals (every tap is clamped into the map)."""
    m = meshes.uv_sphere(segments=8, rings=4)
    img = np.full((4, 4, 3), 0.5, np.float32)
    b = np.full((2, 3), 1 / 3)
    with pytest.raises(InputError, match="faces: expected face indices in"):
        normalmap.perturb(m, [0, len(m.faces)], b, None, img, runtime=runtime)
    with pytest.raises(InputError, match="bary: expected 2 rows"):
        normalmap.perturb(m, [0, 1], b[:1], None, img, runtime=runtime)
    with pytest.raises(InputError, match="image: expected values in"):
        normalmap.perturb(m, [0, 1], b, None, img - 1, runtime=runtime)
    frozen = np.full((4, 4, 3), 0.5, np.float32)
    frozen[0, 0, 0] = np.nan
    frozen.setflags(write=False)               # read-only: uploaded once, still checked
    with pytest.raises(InputError, match="image: expected finite values"):
        normalmap.perturb(m, [0, 1], b, None, frozen, runtime=runtime)
    with pytest.raises(InputError, match="image: expected at most 16384 texels a side"):
        normalmap.perturb(m, [0, 1], b, None, np.zeros((1, 16385, 3), np.float32), runtime=runtime)
    with pytest.raises(InputError, match="strength: expected a number >= 0"):
        normalmap.perturb(m, [0, 1], b, None, img, strength=-1, runtime=runtime)
    with pytest.raises(InputError, match="green: expected one of opengl, directx"):
        normalmap.perturb(m, [0, 1], b, None, img, green="up", runtime=runtime)
    uv = np.array([[1e12, -3e11], [-1e30, 1e30]])
    rnd = np.random.default_rng(0).random((5, 7, 3)).astype(np.float32)
    got = normalmap.perturb(m, [0, 1], b, uv, rnd, runtime=runtime)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1, atol=1e-6)


def test_prebuild_list_is_what_a_normal_mapped_render_builds(tmp_path, monkeypatch):
    """``render_prepare.programs`` names the normal map's two programs (the footprint
    attribute launch and kernels/normalmap.cl): a fresh runtime with the prebuild off
    builds exactly the listed set."""
    from cltex.render_prepare import environment_standin, prepare_meshes, programs
    from cltex.runtime import Prebuild, Runtime

    _random_map(tmp_path / "n.npy")
    scene = _scene({"m": MaterialSpec(normal_image=str(tmp_path / "n.npy"))}, 32)
    monkeypatch.setattr(Runtime, "prebuild", lambda self, progs, workers=1: Prebuild([]))
    rt = Runtime()
    prep = prepare_meshes(scene)
    want = programs(prep, rt, environment_standin(scene))
    render_scene(scene, runtime=rt, prepared=prep)
    assert set(rt._programs) == set(want)
    assert (normalmap.KERNEL_FILE, ()) in want


def test_sixteen_bit_png_is_read_as_non_colour_data(tmp_path):
    """A 16-bit PNG's levels scaled by 65535, no sRGB decoding: a level's value is k / 65535."""
    vals = np.array([[[0.2, 0.5, 0.9], [0.7, 0.3, 1.0]]], np.float32)
    imageio.write_image(tmp_path / "n.png", vals, bits=16)
    got = render_material.load_normal_image(tmp_path / "n.png")
    levels = imageio.to_unorm(vals, 16)
    assert levels.dtype == np.uint16
    np.testing.assert_allclose(got, levels / 65535, atol=1e-7)
    assert np.abs(got - vals).max() < 1e-5         # not 8 bits (Pillow's own read: 2e-3 off)
    assert not got.flags.writeable
    from cltex import device
    assert device.read_only(got)         # cached by identity: checked and uploaded once


def test_bands_give_the_whole_frame_image(runtime, tmp_path):
    """Normal-mapped normals are per pixel: a render in bands of 5 rows (two at a time on
    threads) is bit-identical to one band of the whole frame."""
    _random_map(tmp_path / "n.npy")
    scene = _scene({"m": MaterialSpec(normal_image=str(tmp_path / "n.npy"))}, 48)
    whole = render_scene(scene, runtime=runtime, band_pixels=48 * 48)
    banded = render_scene(scene, runtime=runtime, band_pixels=5 * 48)
    np.testing.assert_array_equal(banded, whole)


def test_a_baked_noise_normal_map_renders_as_the_bump_it_was_baked_from(runtime, tmp_path, capsys):
    """The baker and the renderer on one MikkTSpace rule: ``cltex bake`` of a noise bump's
    tangent-space normal map (kind "normal", 1024 x 512 .npy) on the unit uv sphere, read
    by the renderer as ``normal_image``, gives the normals the renderer's own bump pass
    gives for the same noise and strength (bump_noise): within 0.6 degrees everywhere,
    0.12 median (measured 0.34 / 0.07; 0.11 / 0.02 with a 2048 x 1024 map: texel
    filtering, O(texel^2)), away from the poles (v within 0.07 of 0 or 1, where the bump
    pass falls back to screen-space differences). The bump tilts the normals by 5.5
    degrees median, 18 at most."""
    (tmp_path / "bake.toml").write_text(
        '[[jobs]]\nkind = "normal"\nmesh = "sphere"\nsize = [1024, 512]\nmargin = 8\n'
        'noise = { octaves = 3, frequency = 4.0 }\nstrength = 0.03\noutput = "n.npy"\n')
    assert cli.main(["bake", str(tmp_path / "bake.toml")]) == 0, capsys.readouterr().err
    noise = NoiseSpec(octaves=3, frequency=4.0)
    views = {}
    for key, mat in (("bump", MaterialSpec(bump_noise=noise, bump_strength=0.03)),
                     ("map", MaterialSpec(normal_image=str(tmp_path / "n.npy"))),
                     ("none", MaterialSpec())):
        scene = _scene({"m": mat}, 160, (ObjectSpec(mesh="sphere", material="m"),))
        views[key] = _view(scene, runtime)[1]
    uv = views["bump"]["gbuffer"].uv.reshape(-1, 2)
    sel = (views["bump"]["object"].ravel() == 0) & (uv[:, 1] > 0.07) & (uv[:, 1] < 0.93)
    n = {k: v["normals"].reshape(-1, 3)[sel].astype(np.float64) for k, v in views.items()}
    err = _angle_deg(n["map"], n["bump"])
    assert err.max() < 0.6 and np.median(err) < 0.12, (err.max(), np.median(err))
    tilt = _angle_deg(n["none"], n["bump"])
    assert np.median(tilt) > 4 and tilt.max() > 15


_OCLGRIND_SCRIPT = '''
import numpy as np
from cltex import mesh, normalmap
m = mesh.uv_sphere(segments=6, rings=3)
F = len(m.faces)
rng = np.random.default_rng(0)
faces = np.array([0, F - 1, 1, F - 2, 0, 3, 2, 1, 0, F - 1, 5, 4, 3, 2, 1, 0, 7], np.int32)
n = len(faces)
bary = rng.dirichlet((1, 1, 1), n)
uv = np.concatenate([[[1e30, -1e30], [-3e9, 4e9], [0, 0], [1, 1], [-0.5, 1.5]],
                     rng.normal(0, 100, (n - 5, 2))])
view = rng.normal(size=(n, 3))
view /= np.linalg.norm(view, axis=1, keepdims=True)
for img in (np.full((1, 1, 3), 0.5, np.float32), rng.random((3, 5, 3)).astype(np.float32)):
    for v in (None, view):
        out = normalmap.perturb(m, faces, bary, uv, img, view=v, strength=2.0, green="directx")
        assert np.all(np.isfinite(out)), out
print("passed")
'''


@pytest.mark.slow
def test_kernel_stays_inside_its_buffers_under_oclgrind(tmp_path):
    """kernels/normalmap.cl on the Oclgrind simulator, whose memory checker reports every
    out-of-bounds access: uvs far outside [0, 1] (past int range as texel coordinates),
    the first and last faces, a 1 x 1 map, with and without the viewer bend. (Without the
    taps' clamp the checker reports invalid reads here: checked by hand.)"""
    import os
    import shutil
    import subprocess
    import sys

    if shutil.which("oclgrind") is None:
        pytest.skip("oclgrind is not installed (Debian package oclgrind)")
    script, log = tmp_path / "run.py", tmp_path / "oclgrind.log"
    script.write_text(_OCLGRIND_SCRIPT)
    env = dict(os.environ, CLTEX_DEVICE="Oclgrind",
               CLTEX_CACHE_DIR=str(tmp_path / "cache"))
    run = subprocess.run(["oclgrind", "--log", str(log), "--max-errors", "20", sys.executable,
                          str(script)], env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=900)
    assert run.returncode == 0 and "passed" in run.stdout, (run.stdout + run.stderr)[-3000:]
    text = log.read_text() if log.exists() else ""
    assert "Invalid" not in text and "out-of-bounds" not in text.lower(), text[:3000]
