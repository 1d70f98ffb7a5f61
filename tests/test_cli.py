"""The command line, run in-process through cli.main(argv)."""

import re

import numpy as np
import pytest
from PIL import Image

import cli
from cltex import imageio


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_noise_png_8_and_16_bit(tmp_path, capsys):
    p8, p16 = tmp_path / "a.png", tmp_path / "b.png"
    assert run(capsys, "noise", "-o", str(p8), "--size", "64")[0] == 0
    assert run(capsys, "noise", "-o", str(p16), "--size", "64", "--bits", "16")[0] == 0
    a8 = np.asarray(Image.open(p8))
    a16 = np.asarray(Image.open(p16))
    assert a8.shape == (64, 64) and a8.dtype == np.uint8
    assert a16.max() > 255, "16-bit PNG should use the full range"
    # the two encodings of the same values agree within half an 8-bit step
    assert np.abs(a8 / 255.0 - a16 / 65535.0).max() <= 0.5 / 255 + 1e-6


def test_noise_npy_matches_api(tmp_path, capsys):
    import cltex

    out = tmp_path / "n.npy"
    assert run(capsys, "noise", "-o", str(out), "--size", "48", "--octaves", "3", "--seed", "7")[0] == 0
    expected = cltex.noise_image(cltex.Noise(octaves=3, seed=7), 48)
    np.testing.assert_array_equal(np.load(out), expected)


def test_noise_lattice_flag_matches_api(tmp_path, capsys):
    """--lattice hash gives the API's hash-lattice image, and differs from the table's."""
    import cltex

    out = tmp_path / "h.npy"
    assert run(capsys, "noise", "-o", str(out), "--size", "40", "--octaves", "3", "--lattice", "hash")[0] == 0
    expected = cltex.noise_image(cltex.Noise(octaves=3, lattice="hash"), 40)
    np.testing.assert_array_equal(np.load(out), expected)
    assert np.abs(expected - cltex.noise_image(cltex.Noise(octaves=3), 40)).max() > 0.1


def test_noise_float_tiff(tmp_path, capsys):
    out = tmp_path / "n.tif"
    assert run(capsys, "noise", "-o", str(out), "--size", "32", "--pattern", "ridged")[0] == 0
    arr = imageio.read_image(out)
    assert arr.dtype == np.float32 and arr.shape == (32, 32)
    assert 0.0 <= arr.min() and arr.max() <= 1.0


def test_tileable_image_wraps(tmp_path, capsys):
    out = tmp_path / "t.npy"
    assert run(capsys, "noise", "-o", str(out), "--size", "128", "--tileable", "--octaves", "5")[0] == 0
    img = np.load(out)
    inner = np.abs(np.diff(img, axis=1)).max()
    wrap = np.abs(img[:, 0] - img[:, -1]).max()
    assert wrap <= inner * 1.05, f"seam step {wrap} exceeds the largest inner step {inner}"
    inner_rows = np.abs(np.diff(img, axis=0)).max()
    assert np.abs(img[0] - img[-1]).max() <= inner_rows * 1.05


def test_palette_gives_rgb(tmp_path, capsys):
    out = tmp_path / "m.png"
    assert run(capsys, "noise", "-o", str(out), "--size", "32", "--pattern", "marble", "--palette", "marble")[0] == 0
    assert np.asarray(Image.open(out)).shape == (32, 32, 3)


@pytest.mark.parametrize("argv, needle", [
    (["noise", "--octaves", "40"], "octaves"),
    (["noise", "--lacunarity", "0"], "lacunarity"),
    (["noise", "--size", "0"], "width"),
    (["noise", "--lacunarity", "1.5", "--period", "4"], "period"),
    (["noise", "--tileable", "--frequency", "0.3"], "--tileable"),
    (["noise", "-o", "out.bmp"], "unsupported file type"),
    (["noise", "-o", "/no/such/folder/x.png"], "does not exist"),
    (["noise", "--range", "1", "0"], "--range"),
    (["--device", "no-such-device", "devices"], "no-such-device"),
])
def test_bad_input_is_one_line_error(tmp_path, capsys, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, *argv)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cltex: error:"), err
    assert needle in lines[0]
    assert "Traceback" not in err


def test_failed_write_keeps_old_file(tmp_path, capsys, monkeypatch):
    """A write that fails half-way (half the PNG's bytes are on disk, then ENOSPC) leaves
    the old file as it was and no temporary file: one line, exit status 1."""
    import errno
    import pathlib

    out = tmp_path / "keep.png"
    out.write_bytes(b"old contents")
    written = []

    def half_write(self, data):
        with open(self, "wb") as f:
            f.write(data[:len(data) // 2])
        written.append(len(data) // 2)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pathlib.Path, "write_bytes", half_write)
    code, out_text, err = run(capsys, "noise", "-o", str(out), "--size", "16")
    assert written and written[0] > 0, "the write must fail after some bytes are on disk"
    assert code == 1 and out_text == ""
    assert err == f"cltex: error: {out}: cannot write (No space left on device)\n"
    assert out.read_bytes() == b"old contents"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.png"], "temporary file left behind"


def test_devices_lists_the_chosen_device(capsys):
    code, out, _ = run(capsys, "devices")
    assert code == 0
    assert any(line.startswith("*") for line in out.splitlines())


def test_bump_renders_a_lit_sphere(tmp_path, capsys):
    out = tmp_path / "b.png"
    assert run(capsys, "bump", "-o", str(out), "--size", "64")[0] == 0
    rgb = np.asarray(Image.open(out)).astype(float)
    assert rgb.shape == (64, 64, 3)
    centre, corner = rgb[32, 32], rgb[2, 2]
    assert centre.sum() > corner.sum() + 100, "the sphere should be brighter than the background"
    assert centre[0] > centre[2], "orange: more red than blue"


def test_normalmap_flat_height_is_flat_blue(tmp_path, capsys):
    src, out = tmp_path / "h.npy", tmp_path / "n.png"
    np.save(src, np.full((16, 16), 0.5, np.float32))
    assert run(capsys, "normalmap", str(src), "-o", str(out))[0] == 0
    rgb = np.asarray(Image.open(out)).astype(int)
    # flat = (0, 0, 1) -> (128, 128, 255) in 8 bits (conventions.md section 3), within 1 step
    assert np.abs(rgb - [128, 128, 255]).max() <= 1


def test_normalmap_green_flip(tmp_path, capsys):
    src = tmp_path / "ramp.npy"
    np.save(src, np.tile(np.linspace(0, 1, 32, dtype=np.float32)[:, None], (1, 32)))
    outs = []
    for green in ("opengl", "directx"):
        out = tmp_path / f"{green}.npy"
        assert run(capsys, "normalmap", str(src), "-o", str(out), "--green", green,
                   "--wrap", "clamp", "--strength", "0.05")[0] == 0
        outs.append(np.load(out))
    inner = (slice(2, -2), slice(2, -2))
    np.testing.assert_allclose(outs[0][inner][..., 1], 1 - outs[1][inner][..., 1], atol=1e-6)
    np.testing.assert_allclose(outs[0][inner][..., 0], outs[1][inner][..., 0], atol=1e-6)


def test_envmap_convert_round_trip(tmp_path, capsys):
    import cltex.envmap as envmap

    src = tmp_path / "sky.npy"
    np.save(src, envmap.to_layout(envmap.procedural("sky", 32, sun_intensity=50.0), "hcross"))
    ll = tmp_path / "sky_ll.npy"
    back = tmp_path / "sky_cross.npy"
    assert run(capsys, "envmap", "convert", str(src), str(ll), "--to", "latlong", "--size", "64")[0] == 0
    assert np.load(ll).shape[:2] == (64, 128)
    assert run(capsys, "envmap", "convert", str(ll), str(back), "--to", "cross", "--size", "32")[0] == 0
    a, b = np.load(src), np.load(back)
    assert a.shape == b.shape
    # smooth sky: the round trip through a 64-row lat-long keeps colours within 0.05 on average
    assert np.abs(a - b).mean() < 0.05


# hcross cells (row, column) of +X, -X, +Y, -Y, +Z, -Z, as cltex.envmap documents them;
# written out here so that a swap in the library's own table cannot cancel itself out
HCROSS_CELLS = [(1, 2), (1, 0), (0, 1), (2, 1), (1, 1), (1, 3)]


def _face_error(got, directions):
    """Per texel, the largest channel error of ``got`` against the room's radiance."""
    import cltex.envmap as envmap

    want = envmap.room_radiance(directions.reshape(-1, 3)).reshape(got.shape)
    return np.abs(got - want).max(-1)


def test_envmap_convert_keeps_each_face_in_its_direction(tmp_path, capsys):
    """The checkered room has one tint per wall, a function of direction
    (``envmap.room_radiance``). A cross built here from the documented cells goes to a
    lat-long, to six face files and to a cross; every face (every lat-long region of a
    face's directions) must match the room at its own texels' directions
    (``envmap.texel_directions``). Bound: median error < 1e-3 and at least 55% of texels
    within 0.05 per face (measured: medians <= 8e-5, 61-78% within 0.05: the rest are
    checker edges blurred by the 64-row lat-long); a face swapped with another (or
    mirrored) gives a median over 0.4 and a third of its texels within 0.05."""
    import cltex.envmap as envmap

    n = 32
    faces = envmap.procedural("room", n).faces()
    cross = np.zeros((3 * n, 4 * n, 3), np.float32)
    for f, (r, c) in enumerate(HCROSS_CELLS):
        cross[r * n:(r + 1) * n, c * n:(c + 1) * n] = faces[f]
    np.save(tmp_path / "room.npy", cross)

    def check(err, what):
        assert np.median(err) < 1e-3 and (err < 0.05).mean() > 0.55, \
            (what, float(np.median(err)), float((err < 0.05).mean()))

    assert run(capsys, "envmap", "convert", str(tmp_path / "room.npy"), str(tmp_path / "ll.npy"),
               "--to", "latlong", "--size", "64")[0] == 0
    d = envmap.texel_directions("latlong", 64)
    err = _face_error(np.load(tmp_path / "ll.npy"), d)
    axis = np.argmax(np.abs(d), -1)
    negative = np.take_along_axis(d, axis[..., None], -1)[..., 0] < 0
    for f in range(6):
        check(err[2 * axis + negative == f], f"lat-long region of face {f}")
    cube_dirs = envmap.texel_directions("cube", n)
    assert run(capsys, "envmap", "convert", str(tmp_path / "ll.npy"),
               str(tmp_path / "e_{face}.npy"), "--to", "cube", "--size", str(n))[0] == 0
    for f, name in enumerate(("posx", "negx", "posy", "negy", "posz", "negz")):
        check(_face_error(np.load(tmp_path / f"e_{name}.npy"), cube_dirs[f]), f"face file {name}")
    assert run(capsys, "envmap", "convert", str(tmp_path / "ll.npy"), str(tmp_path / "x.npy"),
               "--to", "cross", "--size", str(n))[0] == 0
    back = np.load(tmp_path / "x.npy")
    for f, (r, c) in enumerate(HCROSS_CELLS):
        check(_face_error(back[r * n:(r + 1) * n, c * n:(c + 1) * n], cube_dirs[f]),
              f"cross cell of face {f}")


def test_envmap_convert_half_storage(tmp_path, capsys):
    import cltex.envmap as envmap

    src = tmp_path / "sky.npy"
    np.save(src, envmap.to_layout(envmap.procedural("sky", 32, sun_intensity=50.0), "hcross"))
    full, half = tmp_path / "f.npy", tmp_path / "h.npy"
    assert run(capsys, "envmap", "convert", str(src), str(full), "--to", "latlong", "--size", "32")[0] == 0
    assert run(capsys, "envmap", "convert", str(src), str(half), "--to", "latlong", "--size", "32",
               "--storage", "half")[0] == 0
    a, b = np.load(full), np.load(half)
    assert 0 < np.abs(a - b).max() and np.all(np.abs(a - b) <= 2.0 ** -11 * np.abs(a) + 1e-5)
    # a lat-long input has no half storage: a one-line error, nothing written
    code, _, err = run(capsys, "envmap", "convert", str(full), str(tmp_path / "x.npy"), "--to", "cube",
                       "--size", "8", "--storage", "half")
    assert code == 1 and "storage: 'half' is for cube maps" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.npy").exists()


def test_envmap_convert_bad_input(tmp_path, capsys):
    src = tmp_path / "odd.npy"
    np.save(src, np.zeros((10, 17, 3), np.float32))
    code, _, err = run(capsys, "envmap", "convert", str(src), str(tmp_path / "o.npy"),
                       "--to", "latlong", "--size", "8", "--layout", "hcross")
    assert code == 1 and err.startswith("cltex: error:") and len(err.strip().splitlines()) == 1


def test_render_default_scene_with_gbuffer(tmp_path, capsys):
    out, gbdir = tmp_path / "r.png", tmp_path / "gb"
    gbdir.mkdir()
    code, text, _ = run(capsys, "render", "-o", str(out), "--size", "48", "--gbuffer", str(gbdir), "--timings")
    assert code == 0 and "gbuffer" in text
    assert np.asarray(Image.open(out)).shape == (48, 48, 3)
    names = sorted(p.stem for p in gbdir.iterdir())
    assert {"normal", "bumped_normal", "depth", "uv", "mask"} <= set(names)


def test_render_scene_file_error_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[objects]]\nmesh = 'sphere'\nsize = 3\n")
    code, _, err = run(capsys, "render", str(bad), "-o", str(tmp_path / "x.png"))
    assert code == 1 and "objects[0].size: unknown key" in err and len(err.strip().splitlines()) == 1


def test_bake_batch_reports_failures_and_exit_code(tmp_path, capsys):
    batch = tmp_path / "batch.toml"
    batch.write_text(
        '[[jobs]]\nkind = "noise"\nsize = 32\noutput = "n.png"\n'
        '[[jobs]]\nkind = "albedo"\nmesh = "missing.obj"\nsize = 32\noutput = "a.png"\n')
    code, out, err = run(capsys, "bake", str(batch), "--no-progress")
    assert code == 1, out + err
    assert (tmp_path / "n.png").is_file() and not (tmp_path / "a.png").exists()
    assert "missing.obj" in out
    code, out, _ = run(capsys, "bake", str(batch), "--dry-run", "--no-progress")
    assert code == 0 and "n.png" in out


def test_bake_bad_batch_is_one_line(tmp_path, capsys):
    batch = tmp_path / "batch.toml"
    batch.write_text('[[jobs]]\nkind = "noise"\nsize = "big"\n')
    code, _, err = run(capsys, "bake", str(batch))
    assert code == 1 and "jobs[0].size" in err and len(err.strip().splitlines()) == 1


def test_version(capsys):
    import cltex

    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"cltex {cltex.__version__}"


def test_noise_png_maps_the_pattern_range_through_the_colour_rule(tmp_path, capsys):
    """The PNG of ``cltex noise`` is ``color.noise_to_unit`` of the values, for fbm
    (signed: (v + 1) / 2) and ridged (as it is), and over an explicit --range."""
    import cltex
    from cltex.color import noise_to_unit

    for pattern, extra, value_range in (("fbm", [], None), ("ridged", [], None),
                                        ("ridged", ["--range", "0.2", "0.6"], (0.2, 0.6))):
        out = tmp_path / f"{pattern}.png"
        code, _, _ = run(capsys, "noise", "-o", str(out), "--size", "32", "--bits", "16",
                         "--pattern", pattern, *extra)
        assert code == 0
        values = cltex.noise_image(cltex.Noise(pattern=pattern), 32)
        want = np.rint(noise_to_unit(values, pattern, value_range).astype(np.float64) * 65535)
        assert np.array_equal(np.asarray(Image.open(out)).astype(np.float64), want)


def test_render_gbuffer_must_be_a_folder(tmp_path, capsys):
    code, _, err = run(capsys, "render", "-o", str(tmp_path / "r.png"), "--size", "16",
                       "--gbuffer", str(tmp_path / "nowhere"))
    assert code == 1 and "--gbuffer: expected a folder" in err


# --- conventions: streams, exit statuses, --quiet, where files may write ----------------------

def test_help_documents_the_exit_statuses(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert exc.value.code == 0
    statuses = re.findall(r"^  (\d+) +(\S.*)$", out[out.index("exit status:"):], re.M)
    assert [s for s, _ in statuses] == ["0", "1", "2", "130"]
    assert "failed" in statuses[1][1] and "usage" in statuses[2][1] and "Ctrl-C" in statuses[3][1]


@pytest.mark.parametrize("argv, status", [
    (["noise", "-o", "n.npy", "--size", "4"], 0),
    (["noise", "-o", "n.npy", "--size", "0"], 1),                # a value the API refuses
    (["noise", "--size", "four"], 2),                            # argparse: wrong type
    (["noise", "--no-such-flag"], 2),
    (["paint"], 2),
    ([], 2),
])
def test_exit_statuses(tmp_path, capsys, monkeypatch, argv, status):
    monkeypatch.chdir(tmp_path)
    try:
        code = cli.main(argv)
    except SystemExit as exc:                                    # argparse exits itself
        code = exc.code
    out, err = capsys.readouterr()
    assert code == status, err
    if status:
        assert out == "" and "Traceback" not in err
        assert err.startswith("cltex: error:" if status == 1 else "usage: cltex")


@pytest.mark.parametrize("argv, progress", [
    (["devices"], False),
    (["noise", "-o", "{d}/n.npy", "--size", "8"], False),
    (["bump", "-o", "{d}/b.png", "--size", "8"], False),
    (["normalmap", "{d}/n.npy", "-o", "{d}/nm.png"], False),
    (["envmap", "convert", "{d}/nm.png", "{d}/e.npy", "--to", "latlong", "--size", "4",
      "--layout", "sphere"], False),
    (["render", "-o", "{d}/r.png", "--size", "8"], False),
    (["bake", "{d}/b.toml"], True),
    (["study", "-o", "{d}/st", "--quick", "--only", "noise"], True),
])
def test_results_on_stdout_progress_on_stderr(tmp_path, capsys, argv, progress):
    """Each command's result is on stdout (the file it wrote, bake's summary); only the
    long-running ones (bake, study) write progress, on stderr."""
    np.save(tmp_path / "n.npy", np.zeros((8, 8), np.float32))
    imageio.write_image(tmp_path / "nm.png", np.full((8, 8, 3), 0.5))
    (tmp_path / "b.toml").write_text('[[jobs]]\nkind = "noise"\nsize = 8\noutput = "x.npy"\n')
    code, out, err = run(capsys, *[a.replace("{d}", str(tmp_path)) for a in argv])
    assert code == 0, err
    assert out.strip() and ("wrote" in out or "baked" in out or argv == ["devices"]), out
    assert bool(err) == progress, err
    if progress:
        assert all(line.startswith(("cltex bake: [", "study ")) for line in err.splitlines()), err


BATCH_OK_AND_FAILING = ('[[jobs]]\nkind = "noise"\nsize = 8\noutput = "n.npy"\n'
                        '[[jobs]]\nkind = "albedo"\nmesh = "missing.obj"\nsize = 8\n'
                        'output = "a.png"\n')


def test_bake_quiet_prints_only_errors(tmp_path, capsys):
    """--quiet: no per-job lines and no summary; a failed job is one line on stderr that
    names the job, the key and the file; a batch that goes well prints nothing."""
    batch = tmp_path / "b.toml"
    batch.write_text(BATCH_OK_AND_FAILING)
    code, out, err = run(capsys, "bake", str(batch), "--quiet")
    assert code == 1 and out == ""
    assert err.splitlines() == [
        f"cltex: error: jobs[1] albedo (constant) of missing 8x8 -> {tmp_path / 'a.png'}: "
        f"mesh: {tmp_path / 'missing.obj'}: no such file"]
    code, out, err = run(capsys, "bake", str(batch))            # the default: both
    assert code == 1 and len(err.splitlines()) == 2 and err.count("cltex bake: [") == 2
    assert "] failed  jobs[1]" in err and "missing.obj: no such file" in err
    lines = out.splitlines()
    assert len(lines) == 2 and lines[0].startswith("failed: jobs[1] albedo")
    assert lines[1].startswith(f"{batch}: 1 baked, 0 skipped, 1 failed in ")
    batch.write_text('[[jobs]]\nkind = "noise"\nsize = 8\noutput = "n.npy"\n')
    assert run(capsys, "bake", str(batch), "--quiet") == (0, "", "")


def test_bake_allow_path(tmp_path, capsys):
    (tmp_path / "jobs").mkdir()
    (tmp_path / "out").mkdir()
    batch = tmp_path / "jobs" / "b.toml"
    batch.write_text('[[jobs]]\nkind = "noise"\nsize = 8\noutput = "../out/n.npy"\n')
    code, out, err = run(capsys, "bake", str(batch))
    assert code == 1 and out == "" and len(err.splitlines()) == 1
    assert err.startswith(f"cltex: error: {batch}: jobs[0].output: writes ") and "--allow-path" in err
    code, out, err = run(capsys, "bake", str(batch), "--allow-path", str(tmp_path / "x"),
                         "--allow-path", str(tmp_path / "out"), "--quiet")
    assert code == 0 and np.load(tmp_path / "out" / "n.npy").shape == (8, 8)


def test_render_scene_output_stays_in_the_scene_folder(tmp_path, capsys, monkeypatch):
    """A scene file's output.path is relative to the scene file and confined to its
    folder (or an --allow-path one); -o on the command line is the user's own choice."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scenes").mkdir()
    scene = tmp_path / "scenes" / "s.toml"
    scene.write_text('[camera]\nwidth = 8\n[output]\npath = "r.png"\n')
    assert run(capsys, "render", str(scene))[0] == 0
    assert (tmp_path / "scenes" / "r.png").is_file() and not (tmp_path / "r.png").exists()
    scene.write_text('[camera]\nwidth = 8\n[output]\npath = "/etc/cltex-render.png"\n')
    code, out, err = run(capsys, "render", str(scene))
    assert code == 1 and out == "" and len(err.splitlines()) == 1
    assert err.startswith(f"cltex: error: {scene}: output.path: writes /etc/cltex-render.png")
    assert run(capsys, "render", str(scene), "-o", str(tmp_path / "mine.png"))[0] == 0
    scene.write_text('[camera]\nwidth = 8\n[output]\npath = "../r2.png"\n')
    assert run(capsys, "render", str(scene), "--allow-path", str(tmp_path))[0] == 0
    assert (tmp_path / "mine.png").is_file() and (tmp_path / "r2.png").is_file()
