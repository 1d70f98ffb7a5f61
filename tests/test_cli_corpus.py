"""The command line's corpus of wrong input, as a table: every subcommand and flag with a
wrong value, and every kind of input file broken in each way that happens (missing, empty,
a folder, under a file, wrong format under the right extension, truncated PNG / JPEG /
TIFF / EXR / HDR / NPY, meshes without faces or with NaN vertices or indices out of range,
a cross of the wrong aspect, TOML with wrong types, unknown keys and bad nesting).

Each row runs ``cli.main(argv)`` in-process and checks the contract: exit status 1 (2 for
argparse's usage errors), nothing on stdout, one line on stderr naming the file or flag
and the field, no traceback (an exception escaping ``main`` fails the row), no output
file created, and the output that existed (pre-created with known bytes) untouched.

In ``argv`` and file texts: ``{bad}`` is the folder of broken inputs (``bad_inputs``),
``{out}`` the row's output file (``out.png``; ``{out.npy}`` for another extension), ``{dir}``
the row's own folder (holding the output; a batch or scene text of the row is written
there as ``b.toml`` / ``s.toml``).
"""

import os

import numpy as np
import pytest

import cli

OLD = b"existing output: must survive"


def _png(w, h, channels=3) -> bytes:
    from PIL import Image
    import io

    buf = io.BytesIO()
    Image.fromarray(np.full((h, w, channels), 128, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def _encoded(ext: str) -> bytes:
    """A small valid file of the format (to truncate)."""
    import io

    from PIL import Image

    arr = (np.arange(32 * 16 * 3) % 251).astype(np.uint8).reshape(16, 32, 3)
    if ext in (".png", ".jpg", ".tif"):
        buf = io.BytesIO()
        Image.fromarray(arr).save(buf, format={".png": "PNG", ".jpg": "JPEG", ".tif": "TIFF"}[ext])
        return buf.getvalue()
    if ext == ".npy":
        buf = io.BytesIO()
        np.save(buf, arr.astype(np.float32))
        return buf.getvalue()
    if ext == ".hdr":
        # Radiance RGBE, flat (uncompressed) scanlines: header, resolution, then 4 bytes a texel
        head = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 16 +X 32\n"
        return head + bytes([128, 64, 32, 129]) * (32 * 16)
    if ext == ".exr":
        OpenEXR = pytest.importorskip("OpenEXR")
        import tempfile

        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "a.exr")
            header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
            with OpenEXR.File(header, {"RGB": arr.astype(np.float32)}) as f:
                f.write(p)
            return open(p, "rb").read()
    raise ValueError(ext)


CUBE_OBJ = "".join(f"v {x} {y} {z}\n" for x in (0, 1) for y in (0, 1) for z in (0, 1))
MESHES = {
    "noface.obj": CUBE_OBJ,                                         # vertices, no faces
    "nan.obj": CUBE_OBJ.replace("v 1 1 1", "v nan 1 1") + "f 1 2 4\nf 5 6 8\nf 2 4 8\n",
    "badindex.obj": CUBE_OBJ + "f 1 2 4\nf 1 2 99\n",               # a face past the vertices
    "text.ply": "this is not a ply file\n",
    "empty.obj": "",
}


@pytest.fixture(scope="module")
def bad_inputs(tmp_path_factory):
    bad = tmp_path_factory.mktemp("bad")
    for name in ("empty.png", "empty.npy", "empty.toml", "empty.tif", "empty.exr", "empty.hdr"):
        (bad / name).write_bytes(b"")
    for name in ("folder.png", "folder.npy", "folder.toml", "folder.obj"):
        (bad / name).mkdir()
    (bad / "plain").write_bytes(b"a file, not a folder")
    for name in ("noperm.png", "noperm.npy", "noperm.toml", "noperm.obj"):
        (bad / name).write_bytes(b"")
        (bad / name).chmod(0)
    for ext in (".png", ".jpg", ".tif", ".npy", ".exr", ".hdr"):
        (bad / f"text{ext}").write_bytes(b"just some text, not an image\n" * 4)
        if ext != ".exr" or _has("OpenEXR"):
            data = _encoded(ext)
            (bad / f"trunc{ext}").write_bytes(data[:len(data) // 2])
    (bad / "garbage.toml").write_bytes(b"\xff\xfe\x00 not utf-8")
    np.save(bad / "nan.npy", np.full((8, 8), np.nan, np.float32))
    np.save(bad / "strings.npy", np.array([["a", "b"], ["c", "d"]]))
    np.save(bad / "cube3d.npy", np.zeros((2, 2, 2, 2), np.float32))
    np.save(bad / "odd_cross.npy", np.zeros((10, 17, 3), np.float32))
    np.save(bad / "five_by_three.npy", np.zeros((30, 50, 3), np.float32))
    (bad / "square.png").write_bytes(_png(8, 8))
    (bad / "face_posx.png").write_bytes(_png(8, 8))              # the other five are missing
    for name, text in MESHES.items():
        (bad / name).write_text(text)
    return bad


def _has(module: str) -> bool:
    try:
        __import__(module)
        return True
    except ImportError:
        return False


ROOT_READS_ANYTHING = ("running as root, whom a mode-000 file does not stop from reading; "
                       "the rows with a path under a file (plain/x.png) fail for root too")


def R(argv, needles=(), status=1, text=None, id=None, needs=None):
    """One row: ``argv`` (a string, split on spaces), the strings the error must contain,
    the exit status, a batch or scene ``text`` written into the row's folder. ``needs``: a
    module the row needs, or "non-root" (a mode-000 file)."""
    if needs == "non-root":
        marks = [pytest.mark.skipif(os.geteuid() == 0, reason=ROOT_READS_ANYTHING)]
    else:
        marks = [pytest.mark.skipif(not _has(needs), reason=f"needs {needs}")] if needs else []
    return pytest.param(argv.split(), tuple(needles), status, text,
                        id=id or argv.replace("{bad}/", "").replace("{out}", "OUT"), marks=marks)


# --- flags with a wrong value ---------------------------------------------------------------
FLAGS = [
    R("--device no-such-device devices", ["no-such-device"]),
    R("--device", ["argument --device: expected one argument"], 2),
    R("paint", ["invalid choice: 'paint'"], 2),
    R("noise -o {out} --size 0", ["width"]),
    R("noise -o {out} --size 99999", ["width", "99999"]),
    R("noise -o {out} --size x", ["argument --size: invalid int value"], 2),
    R("noise -o {out} --height 0", ["height"]),
    R("noise -o {out} --pattern plaid", ["argument --pattern: invalid choice"], 2),
    R("noise -o {out} --octaves 40", ["octaves"]),
    R("noise -o {out} --octaves nan", ["octaves"]),
    R("noise -o {out} --lacunarity 0", ["lacunarity"]),
    R("noise -o {out} --gain inf", ["gain"]),
    R("noise -o {out} --frequency -1", ["frequency"]),
    R("noise -o {out} --offset 1 2", ["argument --offset: expected 3 arguments"], 2),
    R("noise -o {out} --offset nan 0 0", ["offset"]),
    R("noise -o {out} --seed 1.5", ["argument --seed: invalid int value"], 2),
    R("noise -o {out} --period -3", ["period"]),
    R("noise -o {out} --tileable --frequency 0.3", ["--tileable"]),
    R("noise -o {out} --ridge-offset nan", ["ridge_offset"]),
    R("noise -o {out} --pattern marble --pattern-frequency inf", ["pattern_frequency"]),
    R("noise -o {out} --pattern wood --distortion nan", ["distortion"]),
    R("noise -o {out} --extent 0", ["extent"]),
    R("noise -o {out} --center nan 0", ["center"]),
    R("noise -o {out} --zoom 0", ["zoom"]),
    R("noise -o {out} --rotation inf", ["rotation"]),
    R("noise -o {out} --z nan", ["z"]),
    R("noise -o {out} --bits 12", ["argument --bits: invalid choice"], 2),
    R("noise -o {out} --range 1 0", ["--range"]),
    R("noise -o {out} --palette plaid", ["argument --palette: invalid choice"], 2),
    R("noise -o {out} --dtype float16", ["argument --dtype: invalid choice"], 2),
    R("noise -o {dir}/n.bmp", ["n.bmp", "unsupported file type"]),
    R("noise -o {dir}/nowhere/n.png", ["nowhere", "does not exist"]),
    R("noise -o {bad}/plain/n.png", ["plain is a file, not a folder"]),
    R("noise -o {dir}", ["unsupported file type"]),
    R("bump -o {out} --size 0", ["width"]),
    R("bump -o {out} --amplitude nan", ["amplitude"]),
    R("bump -o {out} --frequency 0", ["frequency"]),
    R("bump -o {out} --octaves 99", ["octaves"]),
    R("bump -o {out} --seed x", ["argument --seed: invalid int value"], 2),
    R("bump -o {out} --light 0 0 0", ["light"]),
    R("bump -o {out} --ks -1", ["ks"]),
    R("bump -o {out} --shininess nan", ["shininess"]),
    R("bump -o {out} --bits 3", ["argument --bits: invalid choice"], 2),
    R("bump -o {dir}/b.jpg", ["b.jpg", "unsupported file type"]),
    R("bump -o {out} --no-such", ["unrecognized arguments: --no-such"], 2),
    R("normalmap {bad}/square.png -o {out} --scheme magic", ["argument --scheme: invalid choice"], 2),
    R("normalmap {bad}/square.png -o {out} --strength nan", ["strength"]),
    R("normalmap {bad}/square.png -o {out} --wrap around", ["argument --wrap: invalid choice"], 2),
    R("normalmap {bad}/square.png -o {out} --green red", ["argument --green: invalid choice"], 2),
    R("normalmap {bad}/square.png -o {out} --bits 1", ["argument --bits: invalid choice"], 2),
    R("normalmap {bad}/square.png -o {dir}/n.tif", ["n.tif", ".png or .npy"]),
    R("normalmap -o {out}", ["the following arguments are required: input"], 2),
    R("envmap convert {bad}/five_by_three.npy {out} --to fisheye --size 8",
      ["argument --to: invalid choice"], 2),
    R("envmap convert {bad}/odd_cross.npy {out} --to latlong",
      ["the following arguments are required: --size"], 2,
      id="envmap convert without --size"),
    R("envmap convert {bad}/square.png {out} --to latlong --size 0 --layout sphere", ["size"]),
    R("envmap convert {bad}/square.png {out} --to latlong --size 99999 --layout sphere", ["size"]),
    R("envmap convert {bad}/square.png {out} --to latlong --size 8 --layout tetra",
      ["argument --layout: invalid choice"], 2),
    R("envmap convert {bad}/square.png {out} --to latlong --size 8 --latlong-axes x_up",
      ["argument --latlong-axes: invalid choice"], 2),
    R("envmap convert {bad}/square.png {out} --to latlong --size 8 --out-latlong-axes x_up",
      ["argument --out-latlong-axes: invalid choice"], 2),
    R("envmap convert {bad}/square.png {out} --to latlong --size 8 --filter sinc",
      ["argument --filter: invalid choice"], 2),
    R("envmap convert {bad}/square.png {out} --to latlong --size 8 --layout sphere "
      "--supersample 0", ["supersample"]),
    R("envmap convert {bad}/square.png {out} --to latlong --size 8 --layout sphere "
      "--supersample 999", ["supersample"]),
    R("envmap convert {bad}/square.png {out} --to latlong --size 8 --storage int8",
      ["argument --storage: invalid choice"], 2),
    R("envmap convert {bad}/square.png {out} --to latlong --size 8 --layout sphere "
      "--storage half", ["storage"]),
    R("envmap convert {bad}/square.png {dir}/e.bmp --to latlong --size 8 --layout sphere",
      ["e.bmp", "unsupported file type"]),
    R("envmap", ["the following arguments are required: ACTION"], 2),
    R("render -o {out} --size 0", ["camera.width"]),
    R("render -o {out} --size 2.5", ["argument --size: invalid int value"], 2),
    R("render -o {out} --supersample 0", ["output.supersample"]),
    R("render -o {out} --supersample 99", ["output.supersample"]),
    R("render -o {out} --gbuffer {dir}/nowhere", ["--gbuffer", "nowhere"]),
    R("render -o {out} --gbuffer {bad}/plain", ["--gbuffer", "plain"]),
    R("render -o {dir}/r.gif", ["r.gif", "unsupported file type"]),
    R("bake {bad}/empty.toml -j 0", ["jobs", "worker count"]),
    R("bake {bad}/empty.toml -j 99", ["jobs", "worker count"]),
    R("bake {bad}/empty.toml -j two", ["argument -j/--jobs: invalid int value"], 2),
    R("bake {dir}/b.toml --allow-path", ["argument --allow-path: expected one argument"], 2),
    R("bake", ["the following arguments are required: batch"], 2),
    R("study -o {dir}/st --only everything", ["everything"]),
    R("study -o {dir}/st --quick=yes", ["argument --quick: ignored explicit argument"], 2),
    R("study -o {dir}/st --no-progress=1", ["argument --no-progress: ignored explicit"], 2),
    R("devices extra", ["unrecognized arguments: extra"], 2),
    R("--version=3", ["argument --version: ignored explicit argument"], 2),
    R("noise -o {out} --normalize yes", ["unrecognized arguments: yes"], 2),
    R("noise -o {out} --band-limit=no", ["argument --band-limit/--no-band-limit: ignored explicit"], 2),
    R("noise -o {out} --tileable=1", ["argument --tileable: ignored explicit"], 2),
    R("bump -o {out} --bump=0", ["argument --bump/--no-bump: ignored explicit"], 2),
    R("normalmap {bad}/square.png -o {out} --invert-x=1", ["argument --invert-x: ignored"], 2),
    R("normalmap {bad}/square.png -o {out} --invert-y=1", ["argument --invert-y: ignored"], 2),
    R("render -o {out} --timings=yes", ["argument --timings: ignored explicit"], 2),
    R("render {dir}/s.toml --allow-path", ["argument --allow-path: expected one argument"], 2),
    R("bake {dir}/b.toml --skip-existing=1", ["argument --skip-existing: ignored"], 2),
    R("bake {dir}/b.toml --dry-run=1", ["argument --dry-run: ignored"], 2),
    R("bake {dir}/b.toml --no-progress=1", ["argument --no-progress: ignored"], 2),
    R("bake {dir}/b.toml --quiet=1", ["argument -q/--quiet: ignored"], 2),
    R("bake {dir}/b.toml --allow-path=", ["allow[0]: expected a folder path"],
      text='[[jobs]]\nkind = "noise"\nsize = 4\noutput = "out.npy"\n'),
    R("study -o {bad}/plain --quick --only noise", ["plain"]),
]

# --- input files broken in each way ---------------------------------------------------------
IMAGES = ["missing.png", "empty.png", "folder.png", "plain/x.png", "noperm.png", "noperm.npy",
          "text.png", "trunc.png",
          "text.jpg", "trunc.jpg", "empty.tif", "text.tif", "trunc.tif", "empty.npy",
          "folder.npy", "text.npy", "trunc.npy", "nan.npy", "strings.npy", "cube3d.npy",
          "empty.exr", "text.exr", "trunc.exr", "empty.hdr", "text.hdr", "trunc.hdr"]
_NEEDS = {"exr": "OpenEXR", "hdr": "cv2"}


def _needs(name):
    return "non-root" if name.startswith("noperm") else _NEEDS.get(name.rsplit(".", 1)[-1])


INPUTS = [R(f"normalmap {{bad}}/{name} -o {{out}}", [name], needs=_needs(name))
          for name in IMAGES] + [
    R(f"envmap convert {{bad}}/{name} {{out.npy}} --to latlong --size 8", [name],
      needs=_needs(name)) for name in IMAGES if name not in ("nan.npy", "strings.npy")] + [
    R("envmap convert {bad}/odd_cross.npy {out.npy} --to latlong --size 8 --layout hcross",
      ["odd_cross.npy", "hcross", "10"]),
    R("envmap convert {bad}/five_by_three.npy {out.npy} --to latlong --size 8",
      ["five_by_three.npy", "cannot tell the layout"]),
    R("envmap convert {bad}/square.png {out.npy} --to latlong --size 8 --layout latlong",
      ["square.png", "width = 2 x height"]),
    R("envmap convert {bad}/face_{face}.png {out.npy} --to latlong --size 8",
      ["face_negx.png", "file not found"]),
]

# scene files: broken files, then broken contents ({bad} files they point at, wrong types,
# unknown keys, bad nesting, values out of range)
SCENE = "[camera]\nwidth = 8\n"
SCENES = [
    R("render {bad}/missing.toml -o {out}", ["missing.toml", "scene file not found"]),
    R("render {bad}/folder.toml -o {out}", ["folder.toml"]),
    R("render {bad}/garbage.toml -o {out}", ["garbage.toml", "not valid TOML"]),
    R("render {bad}/plain/s.toml -o {out}", ["plain/s.toml", "not found"]),
    R("render {bad}/noperm.toml -o {out}", ["noperm.toml"], needs="non-root"),
] + [R("render {dir}/s.toml -o {out}", [f"s.toml: {field}"], id=f"scene {field}",
       text=text + ("" if "[camera]" in text else SCENE))
     for field, text in [
         ("camera.width: expected an integer", '[camera]\nwidth = "big"\n'),
         ("camera.zoom: unknown key", "[camera]\nzoom = 2\n"),
         ("camera.fov: expected degrees", "[camera]\nfov = 200\n"),
         ("color: unknown key", 'color = "red"\n'),
         ("environment: expected a table", "environment = 3\n"),
         ("lights: expected an array", "[lights]\nkind = 'point'\n"),
         ("lights[0]: expected a table", "lights = [1]\n"),
         ("lights[0].vector: expected 3 values", "[[lights]]\nvector = [1, 2]\n"),
         ("objects[0].scale: expected a number or 3 numbers", "[[objects]]\nscale = 'big'\n"),
         ("objects[0].material: no material 'gold'", "[[objects]]\nmaterial = 'gold'\n"),
         ("materials.red: expected a table", "[materials]\nred = 1\n"),
         ("materials.red.albedo_noise.octaves: expected a number",
          "[materials.red]\nalbedo_noise = { octaves = 'many' }\n"),
         ("materials.red.reflectivity: expected 0..1", "[materials.red]\nreflectivity = 2\n"),
         ("output.supersample: expected 1..8", "[output]\nsupersample = 0\n"),
         ("environment.size: expected 4..4096", "[environment]\nsize = 2\n"),
     ]] + [
    R("render {dir}/s.toml -o {out}", [f"s.toml: {field}: {{bad}}/{name}: "],
      text=text.format(name=name) + SCENE,
      id=f"scene {field} {name}", needs=_needs(name))
    for field, text, names in [
        ("environment.file", '[environment]\nkind = "file"\nfile = "{{bad}}/{name}"\n',
         ["trunc.png", "text.hdr", "five_by_three.npy", "folder.png", "missing.png"]),
        ("objects[0].mesh", '[[objects]]\nmesh = "{{bad}}/{name}"\n',
         ["noface.obj", "nan.obj", "badindex.obj", "text.ply", "empty.obj", "folder.obj",
          "missing.obj", "plain/m.obj"]),
        ("materials.m.albedo_image", '[materials.m]\nalbedo_image = "{{bad}}/{name}"\n'
                                     '[[objects]]\nmaterial = "m"\n', ["trunc.jpg", "text.png"]),
        ("materials.m.bump_image", '[materials.m]\nbump_image = "{{bad}}/{name}"\n'
                                   '[[objects]]\nmaterial = "m"\n', ["trunc.tif", "nan.npy"]),
    ] for name in names]

# batch files: as scenes, and a job whose input file is broken fails that job (--quiet: the
# failure is the one line on stderr)
JOB = '[[jobs]]\nkind = "albedo"\nsize = 8\noutput = "out.png"\n'
BATCHES = [
    R("bake {bad}/missing.toml", ["missing.toml", "batch file not found"]),
    R("bake {bad}/folder.toml", ["folder.toml"]),
    R("bake {bad}/garbage.toml", ["garbage.toml", "not valid TOML"]),
    R("bake {bad}/plain/b.toml", ["plain/b.toml", "not found"]),
    R("bake {bad}/noperm.toml", ["noperm.toml"], needs="non-root"),
    R("bake {bad}/empty.toml", ["empty.toml", "jobs: expected one or more [[jobs]] tables"]),
] + [R("bake {dir}/b.toml", [f"b.toml: {field}"], text=text, id=f"batch {field}")
     for field, text in [
         ("jobs[0].size: expected N or [width, height]", JOB.replace("8", '"big"')),
         ("jobs[0].colour: unknown key", JOB + "colour = [1, 0, 0]\n"),
         ("jobs[0].margin: expected 0..4096", JOB + "margin = -2\n"),
         ("jobs: expected one or more [[jobs]] tables", "jobs = 3\n"),
         ("jobs: expected one or more [[jobs]] tables", '[jobs]\nkind = "noise"\n'),
         ("jobs[0]: expected a table", "jobs = [1]\n"),
         ("jobs[0].noise: expected a table", JOB + "noise = 3\n"),
         ("jobs[0].noise.octaves: expected a number", JOB + "[jobs.noise]\noctaves = 'x'\n"),
         ("defaults.size: expected N or [width, height]", '[defaults]\nsize = [1]\n' + JOB),
         ("defaults: expected a table", "defaults = 2\n" + JOB),
         ("jobs[0].output: writes /etc/out.png", JOB.replace('"out.png"', '"/etc/out.png"')),
     ]] + [
    R("bake {dir}/b.toml --quiet", ["jobs[0]", f"{field}: ", name],
      text=JOB + text.format(name=name), id=f"batch job {field} {name}", needs=_needs(name))
    for field, text, names in [
        ("mesh", 'mesh = "{{bad}}/{name}"\n', ["noface.obj", "nan.obj", "badindex.obj",
                                               "text.ply", "empty.obj", "folder.obj",
                                               "missing.obj", "plain/m.obj", "noperm.obj"]),
        ("image", 'image = "{{bad}}/{name}"\n', ["trunc.png", "text.jpg", "folder.png",
                                                 "nan.npy", "missing.png"]),
    ] for name in names] + [
    R("bake {dir}/b.toml --quiet", ["jobs[0]", "image: ", name], id=f"batch normal image {name}",
      text=f'[[jobs]]\nkind = "normal"\nimage = "{{bad}}/{name}"\noutput = "out.png"\n')
    for name in ("trunc.tif", "empty.npy", "cube3d.npy")] + [
    R("bake {dir}/b.toml --quiet", ["jobs[0]", "scene: ", "garbage.toml"], id="batch envmap scene",
      text='[[jobs]]\nkind = "envmap"\nenv = "scene"\nscene = "{bad}/garbage.toml"\n'
           'size = 4\noutput = "out.png"\n')]


@pytest.mark.parametrize("argv, needles, status, text", FLAGS + INPUTS + SCENES + BATCHES)
def test_wrong_input(bad_inputs, tmp_path, capsys, argv, needles, status, text):
    folder = tmp_path / "row"
    folder.mkdir()
    outs = {"out.png": folder / "out.png", "out.npy": folder / "out.npy"}
    for p in outs.values():
        p.write_bytes(OLD)

    def fill(s: str) -> str:
        s = s.replace("{bad}", str(bad_inputs)).replace("{dir}", str(folder))
        return s.replace("{out.npy}", str(outs["out.npy"])).replace("{out}", str(outs["out.png"]))

    if text is not None:
        (folder / ("s.toml" if argv[0] == "render" else "b.toml")).write_text(fill(text))
    before = {p.name for p in folder.iterdir()}
    try:
        code = cli.main([fill(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    assert code == status, err
    assert out == "" and "Traceback" not in err
    lines = err.strip().splitlines()
    if status == 1:
        assert len(lines) == 1 and lines[0].startswith("cltex: error: "), err
    else:
        assert lines[0].startswith("usage: cltex") and "error: " in lines[-1], err
    for needle in needles:
        assert fill(needle) in lines[-1], lines[-1]
    assert {p.name for p in folder.iterdir()} == before, "a file was created"
    for p in outs.values():
        assert p.read_bytes() == OLD, f"{p.name} was touched"
