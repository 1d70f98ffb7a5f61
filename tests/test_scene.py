"""Scene files: defaults, overrides and errors that name the file and the key path."""

import pytest

from cltex.errors import InputError
from cltex.scene import default_scene, load_scene


def write(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_default_scene_shows_the_three_techniques():
    s = default_scene()
    mats = [s.materials[o.material] for o in s.objects]
    assert any(m.bump_noise is not None for m in mats), "a bump-mapped object"
    assert any(m.reflectivity >= 0.5 for m in mats), "a mirror object"
    assert any(m.albedo_noise is not None and m.albedo_noise.pattern == "marble" for m in mats)
    assert s.environment.background, "the environment as the background"


def test_file_overrides_only_what_it_says(tmp_path):
    s = load_scene(write(tmp_path, '[camera]\nwidth = 200\n[materials.red]\nalbedo = [0.8, 0.1, 0.1]\n'))
    base = default_scene()
    assert s.camera.width == 200 and s.camera.fov == base.camera.fov
    assert s.objects == base.objects, "no [[objects]]: the default objects stay"
    assert "red" in s.materials and "orange" in s.materials


def test_objects_replace_the_defaults_and_paths_are_relative_to_the_file(tmp_path):
    (tmp_path / "models").mkdir()
    s = load_scene(write(tmp_path, '[[objects]]\nmesh = "models/bunny.obj"\nscale = [1, 2, 3]\n'))
    assert len(s.objects) == 1
    assert s.objects[0].mesh == str(tmp_path / "models" / "bunny.obj")
    assert s.objects[0].scale == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("text, needle", [
    ('[[objects]]\nmesh = "sphere"\nmateral = "x"\n', "objects[0].materal: unknown key"),
    ('[[objects]]\nscale = "big"\n', "objects[0].scale: expected a number or 3 numbers"),
    ('[camera]\nfov = 200\n', "camera.fov"),
    ('[camera]\neye = [1, 2]\n', "camera.eye: expected 3 values"),
    ('[camera]\nwidth = 1.5\n', "camera.width: expected an integer"),
    ('[[objects]]\nmaterial = "nope"\n', "objects[0].material: no material 'nope'"),
    ('[[objects]]\nmesh = "teapot"\n', "objects[0].mesh"),
    ('[environment]\nkind = "file"\n', "environment.file"),
    ('[materials.m]\nreflectivity = 2\n', "materials.m.reflectivity"),
    ('[materials.m]\nalbedo_noise = { pattern = "fbm", octaves = "x" }\n', "materials.m.albedo_noise.octaves"),
    ('[output]\nsupersample = 0\n', "output.supersample"),
    ('[camera\n', "not valid TOML"),
])
def test_errors_name_file_and_key(tmp_path, text, needle):
    path = write(tmp_path, text)
    with pytest.raises(InputError) as exc:
        load_scene(path)
    msg = str(exc.value)
    assert msg.startswith(str(path)) and needle in msg, msg
    assert "\n" not in msg


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_scene(tmp_path / "nope.toml")


def test_tomli_is_the_parser_where_tomllib_is_missing(tmp_path, monkeypatch):
    """Python 3.10 has no tomllib: the schema reader falls back to the tomli package (here
    a stand-in that records its calls), and scene files read the same. The parser is
    imported when a file is read (the built-in default scene reads none)."""
    import sys
    import types

    import cltex.schema as schema

    try:
        import tomllib
    except ModuleNotFoundError:          # Python 3.10: the real tomli is the parser
        assert schema._tomllib().__name__ == "tomli"
        assert load_scene(write(tmp_path, '[camera]\nwidth = 200\n')).camera.width == 200
        return
    calls = []
    tomli = types.ModuleType("tomli")
    tomli.TOMLDecodeError = tomllib.TOMLDecodeError
    tomli.loads = lambda text: calls.append(text) or tomllib.loads(text)
    path = write(tmp_path, '[camera]\nwidth = 200\n')
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "tomllib", None)      # import tomllib -> ModuleNotFoundError
        m.setitem(sys.modules, "tomli", tomli)
        assert schema._tomllib() is tomli
        assert load_scene(path).camera.width == 200 and len(calls) == 1
        with pytest.raises(InputError, match="not valid TOML"):
            load_scene(write(tmp_path, '[camera\n', "bad.toml"))
    assert schema._tomllib() is tomllib


def test_override_scales_the_camera_and_checks_the_scene():
    from dataclasses import replace

    from cltex.scene import CameraSpec, override

    base = default_scene()
    wide = replace(base, camera=CameraSpec(width=400, height=200))
    s = override(wide, width=100, supersample=2)
    assert (s.camera.width, s.camera.height, s.output.supersample) == (100, 50, 2)
    assert override(base, width=64).camera.height == 0, "height 0 (square) stays 0"
    assert override(base) == base
    with pytest.raises(InputError, match="output.supersample"):
        override(base, supersample=9)


def test_the_default_scene_imports_no_toml_parser():
    """The built-in default scene reads no file, so ``cltex render`` without a scene file
    does not import the TOML parser (start-up time)."""
    import subprocess
    import sys

    code = ("import sys, cltex.scene, cltex.render; cltex.scene.default_scene(); "
            "print('tomllib' in sys.modules or 'tomli' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
