"""Batch baking: baked textures match the direct render, margins, failures, resume, dry run
and batch-file errors that name the key path."""

import sys
import textwrap
import types

import numpy as np
import pytest

from cltex import bake, mikktspace, raster
from cltex.bump import NoiseHeight, angle_deg, load_height, normal_map, perturb_normals, sample
from cltex.errors import InputError
from cltex.gbuffer import Camera
from cltex.imageio import read_image, write_image
from cltex.render import material_albedo, noise_settings, object_mesh
from cltex.scene import MaterialSpec, NoiseSpec, ObjectSpec
from cltex.shade import Light, shade

# The comparison view: the unit uv sphere (the scene renderer's tessellation) seen from the
# side. 320 x 320 on purpose: shade() takes an albedo array of the G-buffer's own shape as
# per-pixel values and any other shape as a texture sampled at uv.
VIEW = Camera(eye=(0.0, -3.2, 1.0), target=(0.0, 0.0, 0.0), fov=40.0)
ORANGE = ((0.50, 0.10, 0.005), (0.85, 0.28, 0.02))


def batch(tmp_path, text, name="batch.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


@pytest.fixture(scope="module")
def sphere_view(sphere_view_hits):
    return sphere_view_hits[:2]


@pytest.fixture(scope="module")
def sphere_view_hits():
    """(G-buffer, inner mask, mesh, raster.MeshHits) of the comparison view."""
    mesh = object_mesh(ObjectSpec(mesh="sphere"))
    gb, hits = raster.rasterize(mesh, VIEW, 320, 320)
    hit = gb.mask > 0.5
    u, z = gb.uv[..., 0], gb.position[..., 2]
    # away from the u = 0/1 seam (two texels of 1024) and the poles (|z| < 0.9)
    inner = hit & (np.abs(z) < 0.9) & (np.minimum(u, 1 - u) > 2 / 1024)
    return gb, inner, mesh, hits


def mikk_decode(mesh, hits, c):
    """Tangent-space values c (H, W, 3) at the view's pixels read on the MikkTSpace frame
    of the face and barycentrics each pixel shows (as glTF, Blender and the renderer read)."""
    f = np.maximum(hits.triangle.reshape(-1), 0)
    T, s, N = mikktspace.frames_at(mikktspace.corner_frames(mesh), f, hits.bary.reshape(-1, 3))
    return mikktspace.to_world(c.reshape(-1, 3), T, s, N).reshape(c.shape)


def _sample_rgb(tex, gb):
    return np.stack([sample(tex[..., c], gb.uv[..., 0], gb.uv[..., 1]) for c in range(3)], -1)


def test_baked_albedo_rendered_matches_direct_render(tmp_path, sphere_view, runtime):
    """Bound: mean |baked - direct| < 0.002 and max < 0.01 in sRGB output units (measured
    0.0006 and 0.003: bilinear filtering plus 8-bit sRGB quantisation)."""
    path = batch(tmp_path, """
        [[jobs]]
        kind = "albedo"
        mesh = "sphere"
        size = [1024, 512]
        noise = { octaves = 4, frequency = 3.0 }
        colors = [[0.50, 0.10, 0.005], [0.85, 0.28, 0.02]]
        output = "albedo.png"
    """)
    report = bake.run_batch(path, progress=False, runtime=runtime)
    assert report.exit_code == 0, report.format()
    tex = read_image(tmp_path / "albedo.png")
    assert tex.shape == (512, 1024, 3)
    gb, inner = sphere_view
    hit = gb.mask > 0.5
    mat = MaterialSpec(albedo_noise=NoiseSpec(octaves=4, frequency=3.0), albedo_colors=ORANGE)
    direct = np.zeros(gb.shape + (3,), np.float32)
    direct[hit] = material_albedo(mat, gb.position[hit], runtime)   # the noise at the world position
    lights = (Light(),)
    textured = shade(gb, gb.normal, albedo=tex, lights=lights, runtime=runtime)
    reference = shade(gb, gb.normal, albedo=direct, lights=lights, runtime=runtime)
    diff = np.abs(textured - reference)[inner]
    assert reference[inner].std() > 0.02, "the pattern must vary for the test to mean much"
    assert diff.mean() < 0.002 and diff.max() < 0.01, (diff.mean(), diff.max())
    # the bound catches a misregistered texture: shifted by 16 texels it fails
    shifted = shade(gb, gb.normal, albedo=np.roll(tex, 16, axis=1), lights=lights, runtime=runtime)
    assert np.abs(shifted - reference)[inner].mean() > 2 * 0.002


def test_baked_normal_map_decodes_to_the_direct_bump(tmp_path, sphere_view_hits, runtime):
    """Bound: decoded at the view's uv on its MikkTSpace frame, the map is within 0.5 degrees
    (mean) and 1.5 degrees (99th percentile) of the directly bumped normals (measured 0.17
    and 0.41; the bump itself tilts them ~9.5 degrees; OpenGL green read as DirectX: ~12)."""
    path = batch(tmp_path, """
        [[jobs]]
        kind = "normal"
        size = [1024, 512]
        noise = { octaves = 3, frequency = 4.0 }
        strength = 0.05
        output = "normal.png"
    """)
    report = bake.run_batch(path, progress=False, runtime=runtime)
    assert report.exit_code == 0, report.format()
    rgb = read_image(tmp_path / "normal.png")
    gb, inner, mesh, hits = sphere_view_hits
    c = 2 * _sample_rgb(rgb, gb) - 1
    decoded = mikk_decode(mesh, hits, c)
    height = NoiseHeight(noise_settings(NoiseSpec(octaves=3, frequency=4.0)))
    direct = perturb_normals(gb, height, strength=0.05, scheme="analytic", runtime=runtime)
    err = angle_deg(decoded, direct)[inner]
    assert angle_deg(gb.normal, direct)[inner].mean() > 5, "the bump must be visible"
    assert err.mean() < 0.5 and np.percentile(err, 99) < 1.5, (err.mean(), np.percentile(err, 99))
    wrong = mikk_decode(mesh, hits, c * np.array([1.0, -1.0, 1.0]))
    assert angle_deg(wrong, direct)[inner].mean() > 5


def test_mikktspace_normal_texture_matches_the_float64_frame(runtime):
    """normal_texture with the mesh's faces and barycentrics (what ``cltex bake`` writes):
    the kernel's RGB within 1e-6 of mikktspace.from_world of the same bumped normals (float64)
    on a torus's uv layout; texels off the islands flat."""
    from cltex.raster_uv import uv_layout

    mesh = object_mesh(ObjectSpec(mesh="torus"))
    lay = uv_layout(mesh, 128, 64, margin=2)
    gb, ch = lay.band(0, 64, footprint=True)
    faces = lay.faces(0, 64)
    noise = NoiseSpec(octaves=3, frequency=4.0)
    rgb = bake.normal_texture(gb, noise, strength=0.05, mikk=(mesh, faces, ch["bary"]),
                              runtime=runtime).reshape(-1, 3)
    n = perturb_normals(gb, NoiseHeight(noise_settings(noise)), strength=0.05,
                        scheme="analytic", runtime=runtime)
    hit = (gb.mask > 0.5).reshape(-1)
    T, s, N = mikktspace.frames_at(mikktspace.corner_frames(mesh), np.maximum(faces, 0),
                                   ch["bary"])
    ref = 0.5 * (mikktspace.from_world(np.asarray(n, np.float64).reshape(-1, 3), T, s, N) + 1)
    assert np.abs(rgb[hit] - ref[hit]).max() < 1e-6
    assert np.all(rgb[~hit] == [0.5, 0.5, 1.0])


def test_tangent_space_round_trip_and_plane_frame():
    gb, _ = raster.uv_gbuffer(object_mesh(ObjectSpec(mesh="torus")), 64, 32, margin=2)
    rng = np.random.default_rng(1)
    n = np.asarray(gb.normal, np.float64) + 0.5 * rng.normal(size=gb.normal.shape)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    hit = gb.mask > 0.5
    for green in ("opengl", "directx"):
        back = bake.from_tangent_space(gb, bake.tangent_space(gb, n, green=green), green=green)
        assert angle_deg(back, n)[hit].max() < 1e-4
    plane, _ = raster.uv_gbuffer(object_mesh(ObjectSpec(mesh="plane")), 8, 8, margin=0)
    e = np.eye(3)
    assert np.allclose(bake.tangent_space(plane, np.broadcast_to(e[0], (8, 8, 3)))[4, 4], e[0])
    assert np.allclose(bake.tangent_space(plane, np.broadcast_to(e[1], (8, 8, 3)))[4, 4], e[1])
    assert np.allclose(bake.tangent_space(plane, np.broadcast_to(e[1], (8, 8, 3)),
                                          green="directx")[4, 4], -e[1])


def _dilate(mask, steps):
    out = mask.copy()
    for _ in range(steps):
        pad = np.pad(out, 1)
        out = np.max([pad[1 + di:1 + di + mask.shape[0], 1 + dj:1 + dj + mask.shape[1]]
                      for di in (-1, 0, 1) for dj in (-1, 0, 1)], axis=0)
    return out


@pytest.mark.parametrize("margin", [0, 3])
def test_margin_texels_are_filled(tmp_path, margin):
    path = batch(tmp_path, f"""
        [[jobs]]
        kind = "albedo"
        mesh = "cylinder"
        size = 256
        margin = {margin}
        color = [0.8, 0.2, 0.1]
        output = "cyl.png"
    """)
    assert bake.run_batch(path, progress=False).exit_code == 0
    img = read_image(tmp_path / "cyl.png")
    _, hits = raster.uv_gbuffer(object_mesh(ObjectSpec(mesh="cylinder")), 256, 256, margin=0)
    filled = img.max(-1) > 0
    want = _dilate(hits.inside, margin)
    assert np.array_equal(filled, want)
    ring = want & ~hits.inside
    assert ring.sum() > 1000 if margin else not ring.any()
    assert np.allclose(img[filled], img[filled][0], atol=1 / 255), "margin texels get the colour"


def test_failed_job_does_not_stop_the_others(tmp_path, capsys):
    path = batch(tmp_path, """
        [defaults]
        size = 64
        [[jobs]]
        kind = "albedo"
        output = "a.png"
        [[jobs]]
        kind = "albedo"
        mesh = "models/missing.obj"
        output = "b.png"
        [[jobs]]
        kind = "noise"
        output = "c.png"
    """)
    report = bake.run_batch(path, jobs=2, progress=True)
    assert report.exit_code == 1
    assert [r.status for r in report.results] == ["ok", "failed", "ok"]
    assert (tmp_path / "a.png").is_file() and (tmp_path / "c.png").is_file()
    assert not (tmp_path / "b.png").exists()
    lines = report.failure_lines()
    assert len(lines) == 1 and "\n" not in lines[0]
    assert lines[0].startswith("jobs[1]") and "missing.obj" in lines[0] and "no such file" in lines[0]
    assert "1 failed" in report.format() and lines[0] in report.format()
    err = capsys.readouterr().err
    assert err.count("cltex bake: [") == 3 and "failed" in err


def test_progress_bar_keeps_failures_on_screen(tmp_path, monkeypatch):
    """With tqdm installed (a stand-in here) the bar counts every job and writes the lines
    of failed jobs above itself; finished jobs that went well get no line."""
    calls = []

    class Bar:
        def __init__(self, total, desc, unit, file):
            calls.append(("bar", total, desc, unit))

        def write(self, text, file=None):
            calls.append(("write", text))

        def update(self, n):
            calls.append(("update", n))

        def set_postfix_str(self, text, refresh=True):
            calls.append(("postfix", text))

        def close(self):
            calls.append(("close",))

    monkeypatch.setitem(sys.modules, "tqdm", types.SimpleNamespace(tqdm=Bar))
    path = batch(tmp_path, """
        [[jobs]]
        kind = "noise"
        size = 16
        output = "n.png"
        [[jobs]]
        mesh = "missing.obj"
        size = 16
        output = "a.png"
    """)
    report = bake.run_batch(path, jobs=1, progress=True)
    assert [r.status for r in report.results] == ["ok", "failed"]
    assert calls[0] == ("bar", 2, "cltex bake", "job") and calls[-1] == ("close",)
    writes = [c[1] for c in calls if c[0] == "write"]
    assert len(writes) == 1 and writes[0].startswith("failed") and "missing.obj" in writes[0]
    assert calls.count(("update", 1)) == 2


def test_skip_existing_resumes(tmp_path):
    path = batch(tmp_path, """
        [[jobs]]
        kind = "noise"
        size = 32
        output = "n.png"
        [[jobs]]
        kind = "envmap"
        size = 8
        output = "sky.png"
    """)
    (tmp_path / "n.png").write_bytes(b"already baked")
    report = bake.run_batch(path, skip_existing=True, progress=False)
    assert [r.status for r in report.results] == ["skipped", "ok"]
    assert (tmp_path / "n.png").read_bytes() == b"already baked"
    assert read_image(tmp_path / "sky.png").shape == (24, 32, 3)
    again = bake.run_batch(path, skip_existing=True, progress=False)
    assert [r.status for r in again.results] == ["skipped", "skipped"] and again.exit_code == 0


def test_dry_run_writes_nothing(tmp_path):
    path = batch(tmp_path, """
        [[jobs]]
        kind = "albedo"
        output = "out/a.png"
        [[jobs]]
        kind = "envmap"
        layout = "faces"
        output = "out/env_{face}.png"
    """)
    report = bake.run_batch(path, dry_run=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["batch.toml"]
    assert [r.status for r in report.results] == ["planned", "planned"]
    text = report.format()
    assert "jobs[0] albedo (constant) of sphere 1024x1024" in text
    assert "env_{face}.png" in text and "nothing written" in text
    assert report.results[1].job.outputs[0].name == "env_posx.png"


def test_defaults_merge_and_paths(tmp_path):
    path = batch(tmp_path, """
        [defaults]
        noise = { frequency = 5.0 }
        size = [256, 128]
        [[jobs]]
        kind = "height"
        noise = { octaves = 2 }
        [[jobs]]
        kind = "normal"
        mesh = "torus"
        margin = 4
        [[jobs]]
        kind = "albedo"
        mesh = "meshes/thing.obj"
    """)
    jobs = bake.load_batch(path).jobs
    assert jobs[0].spec.noise.frequency == 5.0 and jobs[0].spec.noise.octaves == 2
    assert jobs[1].spec.noise.octaves == NoiseSpec().octaves
    assert jobs[0].outputs == (tmp_path / "sphere_height_256x128.tif",)
    assert jobs[1].outputs == (tmp_path / "torus_normal_256x128.png",)
    assert jobs[2].spec.mesh == str(tmp_path / "meshes" / "thing.obj")
    assert jobs[2].source == "noise", "a noise table (from [defaults]) picks the noise source"
    assert bake.JobSpec().strength == bake.DEFAULT_STRENGTH


def test_two_workers_write_what_one_writes(tmp_path, runtime):
    text = """
        [defaults]
        noise = { octaves = 3, frequency = 6.0 }
        [[jobs]]
        kind = "albedo"
        size = [128, 64]
        [[jobs]]
        kind = "normal"
        mesh = "torus"
        size = [128, 64]
        [[jobs]]
        kind = "height"
        mesh = "box"
        size = [96, 64]
        output = "box.npy"
        [[jobs]]
        kind = "noise"
        size = 64
        [[jobs]]
        kind = "albedo"
        mesh = "torus"
        size = [128, 64]
    """
    outs = []
    for n in (1, 2):
        folder = tmp_path / f"w{n}"
        folder.mkdir()
        report = bake.run_batch(batch(folder, text), jobs=n, progress=False, runtime=runtime)
        assert report.exit_code == 0 and report.workers == n, report.format()
        outs.append({p.name: p.read_bytes() for p in folder.iterdir() if p.suffix != ".toml"})
    assert len(outs[0]) == 5 and outs[0] == outs[1]


def test_normal_map_from_height_image(tmp_path, runtime):
    rng = np.random.default_rng(3)
    h = rng.random((48, 64)).astype(np.float32)
    write_image(tmp_path / "h.png", h, bits=16)
    path = batch(tmp_path, """
        [[jobs]]
        kind = "normal"
        image = "h.png"
        strength = 0.004
        [[jobs]]
        kind = "normal"
        image = "h.png"
        size = [32, 24]
        output = "small.png"
    """)
    assert bake.run_batch(path, progress=False, runtime=runtime).exit_code == 0
    got = read_image(tmp_path / "h_normal.png")
    want = normal_map(load_height(tmp_path / "h.png"), strength=0.004, runtime=runtime)
    assert np.abs(got - want).max() <= 0.51 / 255
    assert read_image(tmp_path / "small.png").shape == (24, 32, 3)


def test_envmap_jobs(tmp_path, runtime):
    """The room's six face files hold the room's radiance at their own texel directions
    (sRGB 8-bit PNG: within half a step plus rounding of the decoded linear value); the
    scene capture's vcross holds ``render.capture_cube`` exactly, each face in the cell
    cltex.envmap documents (-Z below -Y, turned 180 degrees), the unused cells 0."""
    from cltex import envmap
    from cltex.color import linear_to_srgb
    from cltex.render import capture_cube, prepare
    from cltex.scene import default_scene

    path = batch(tmp_path, """
        [[jobs]]
        kind = "envmap"
        env = "room"
        size = 8
        layout = "faces"
        output = "room_{face}.png"
        [[jobs]]
        kind = "envmap"
        env = "scene"
        size = 8
        layout = "vcross"
        output = "scene.npy"
    """)
    report = bake.run_batch(path, progress=False, runtime=runtime)
    assert report.exit_code == 0, report.format()
    dirs = envmap.texel_directions("cube", 8)
    for f, face in enumerate(("posx", "negx", "posy", "negy", "posz", "negz")):
        want = linear_to_srgb(envmap.room_radiance(dirs[f].reshape(-1, 3))).reshape(8, 8, 3)
        got = read_image(tmp_path / f"room_{face}.png")
        assert np.abs(got - want).max() <= 0.5 / 255 + 1e-6, face
    cross = np.load(tmp_path / "scene.npy")
    faces = capture_cube(prepare(default_scene()), (0.0, 0.0, 0.75), 8, runtime=runtime).faces()
    assert cross.shape == (32, 24, 3) and faces.std() > 0.01
    cells = [(1, 2), (1, 0), (0, 1), (2, 1), (1, 1), (3, 1)]     # +X -X +Y -Y +Z -Z
    unused = np.ones((4, 3), bool)
    for f, (r, c) in enumerate(cells):
        want = faces[f][::-1, ::-1] if f == 5 else faces[f]
        np.testing.assert_array_equal(cross[8 * r:8 * r + 8, 8 * c:8 * c + 8], want)
        unused[r, c] = False
    for r, c in zip(*np.nonzero(unused)):
        assert not cross[8 * r:8 * r + 8, 8 * c:8 * c + 8].any()


def test_overlapping_uv_islands_are_reported(tmp_path):
    (tmp_path / "two.obj").write_text(textwrap.dedent("""
        v 0 0 0
        v 1 0 0
        v 0 1 0
        v 0 0 1
        v 1 0 1
        v 0 1 1
        vt 0.1 0.1
        vt 0.9 0.1
        vt 0.1 0.9
        f 1/1 2/2 3/3
        f 4/1 5/2 6/3
    """))
    path = batch(tmp_path, """
        [[jobs]]
        mesh = "two.obj"
        size = 32
        output = "two.png"
    """)
    report = bake.run_batch(path, progress=False)
    assert report.exit_code == 0, report.format()
    assert any("overlapping uv islands" in n for n in report.results[0].notes)


@pytest.mark.parametrize("text, needle", [
    ('[[jobs]]\nsise = 3\n', "jobs[0].sise: unknown key"),
    ('[[jobs]]\n[[jobs]]\nsize = "big"\n', "jobs[1].size: expected N or [width, height]"),
    ('[[jobs]]\nsize = [1, 2, 3]\n', "jobs[0].size: expected N or [width, height], got 3 values"),
    ('[[jobs]]\nsize = [64, 1.5]\n', "jobs[0].size[1]: expected a whole number"),
    ('[[jobs]]\nsize = 99999\n', "jobs[0].size: expected 1..16384"),
    ('[defaults]\nmargin = "wide"\n[[jobs]]\n', "defaults.margin: expected an integer"),
    ('[defaults]\nmargin = -1\n[[jobs]]\n', "defaults.margin: expected 0..4096"),
    ('[[jobs]]\nkind = "paint"\n', "jobs[0].kind: expected one of albedo, height"),
    ('[[jobs]]\nnoise = { octaves = "x" }\n', "jobs[0].noise.octaves: expected a number"),
    ('[[jobs]]\nnoise = { octaves = 99 }\n', "jobs[0].noise.octaves: expected a number <= 32"),
    ('[[jobs]]\nnoise = { pattern = "plaid" }\n', "jobs[0].noise.pattern: expected one of"),
    ('[[jobs]]\nnoise = { freq = 2 }\n', "jobs[0].noise.freq: unknown key"),
    ('[[jobs]]\noutput = "a.jpg"\n', "jobs[0].output: expected a .png / .npy file"),
    ('[[jobs]]\nkind = "noise"\nmesh = "torus"\n', "jobs[0].mesh: not used by kind 'noise'"),
    ('[[jobs]]\nmesh = "teapot"\n', "jobs[0].mesh: expected a primitive"),
    ('[[jobs]]\noutput = "a.png"\n[[jobs]]\noutput = "a.png"\n', "jobs[1].output: writes"),
    ('[[jobs]]\nsource = "image"\n', "jobs[0].image: source \"image\" needs an image file"),
    ('[[jobs]]\nkind = "height"\nsource = "noise"\n', "jobs[0].source: not used by kind 'height'"),
    ('[[jobs]]\nbits = 12\n', "jobs[0].bits: expected 8 or 16"),
    ('[[jobs]]\ncolor = [1, 2]\n', "jobs[0].color: expected 3 values"),
    ('[[jobs]]\ncolors = [[1, 1, 1], [0, -1, 0]]\n', "jobs[0].colors[1]: expected linear RGB >= 0"),
    ('[[jobs]]\nkind = "envmap"\nlayout = "faces"\noutput = "e.png"\n',
     "jobs[0].output: layout \"faces\" needs an output template with {face}"),
    ('[[jobs]]\nkind = "envmap"\noutput = "e_{face}.png"\n',
     "jobs[0].output: a {face} template needs layout \"faces\""),
    ('[[jobs]]\nkind = "envmap"\nsize = [8, 4]\n', "jobs[0].size: expected one cube face size"),
    ('[[jobs]]\nkind = "envmap"\nenv = "moon"\n', "jobs[0].env: expected one of sky, room, scene"),
    ('[[jobs]]\nkind = "normal"\ngreen = "purple"\n', "jobs[0].green: expected one of opengl"),
    ('[defaults]\nkind = "noise"\n[[jobs]]\nspace = "uv"\n', "jobs[0].space: not used by kind 'noise'"),
    ('[job]\n', "job: unknown key; expected [defaults] or [[jobs]]"),
    ('[defaults]\nsize = 8\n', "jobs: expected one or more [[jobs]] tables"),
    ('[[jobs]\n', "not valid TOML"),
])
def test_bad_batch_files_name_the_key_path(tmp_path, text, needle):
    path = batch(tmp_path, text)
    with pytest.raises(InputError) as exc:
        bake.run_batch(path, dry_run=True)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: ") and needle in msg, msg
    assert "\n" not in msg


def test_bad_arguments():
    with pytest.raises(InputError, match="batch file not found"):
        bake.run_batch("/nonexistent/batch.toml")
    with pytest.raises(InputError, match="jobs: expected a worker count"):
        bake.run_jobs(bake.Batch("x", ()), jobs=0)


# --- where a batch file may write ------------------------------------------------------------

@pytest.fixture
def farm(tmp_path):
    """A batch folder ``jobs/`` with a folder outside it, ``elsewhere/``, a symlink out
    (``jobs/out -> ../elsewhere``) and one that stays in (``jobs/in -> sub``)."""
    (tmp_path / "jobs" / "sub").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "jobs" / "out").symlink_to(tmp_path / "elsewhere")
    (tmp_path / "jobs" / "in").symlink_to("sub")
    return tmp_path


NOISE_JOB = '[[jobs]]\nkind = "noise"\nsize = 8\noutput = "first.npy"\n'


@pytest.mark.parametrize("job, target", [
    ('output = "/etc/x.npy"', "/etc/x.npy"),
    ('output = "../../x.npy"', "../../x.npy"),
    ('output = "sub/../../elsewhere/x.npy"', "elsewhere/x.npy"),
    ('output = "out/x.npy"', "a symlink to"),
    ('output = "link.npy"', "a symlink to"),
    ('kind = "envmap"\nlayout = "faces"\noutput = "sub/e_{face}.png"', "e_negz.png (a symlink"),
])
def test_batch_writes_only_in_its_folder(farm, job, target):
    """An output outside the batch file's folder (absolute, "..", or through a symlink in
    any component, the file itself included) is refused at its key path before any job
    runs: the valid first job writes nothing either."""
    (farm / "jobs" / "link.npy").symlink_to(farm / "elsewhere" / "x.npy")
    (farm / "jobs" / "sub" / "e_negz.png").symlink_to(farm / "elsewhere" / "e.png")
    if "{face}" not in job:
        job = 'kind = "noise"\nsize = 8\n' + job
    path = batch(farm / "jobs", NOISE_JOB + "[[jobs]]\n" + job + "\n")
    with pytest.raises(InputError) as exc:
        bake.run_batch(path, progress=False)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: jobs[1].output: writes ") and target in msg, msg
    assert "outside the folders this file may write in" in msg and "--allow-path" in msg
    assert not (farm / "jobs" / "first.npy").exists()
    assert sorted(p.name for p in (farm / "elsewhere").iterdir()) == []


def test_allowed_folders_and_symlinks_that_stay_inside(farm, runtime):
    """``allow`` (the CLI's --allow-path) adds a folder; a symlink that resolves inside
    is fine; inputs are read from anywhere (an image outside every allowed folder)."""
    write_image(farm / "elsewhere" / "h.png", np.random.default_rng(0).random((8, 8)), bits=16)
    path = batch(farm / "jobs", NOISE_JOB + """
        [[jobs]]
        kind = "noise"
        size = 8
        output = "in/b.npy"
        [[jobs]]
        kind = "normal"
        image = "../elsewhere/h.png"
        output = "out/n.png"
    """)
    with pytest.raises(InputError, match=r"jobs\[2\]\.output: writes .*out/n.png"):
        bake.load_batch(path)
    report = bake.run_batch(path, progress=False, runtime=runtime, allow=(farm / "elsewhere",))
    assert report.exit_code == 0, report.format()
    assert (farm / "jobs" / "sub" / "b.npy").is_file() and (farm / "elsewhere" / "n.png").is_file()
    with pytest.raises(InputError, match=r"allow\[0\]: expected a folder path"):
        bake.load_batch(path, allow=("",))
