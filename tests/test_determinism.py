"""Determinism: the same batch gives bit-identical files across runs and across 1 and 2
workers on the same device (and the same render twice gives the same image).

Every kernel writes each output element from its own work-item, with no atomics and no
reductions whose order depends on scheduling; the host side is NumPy. So scheduling, the
worker count and which thread runs a job cannot change a byte.
"""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import pytest

from cltex import bake

BATCH = textwrap.dedent("""
    [defaults]
    mesh = "sphere"
    margin = 4

    [[jobs]]
    kind = "albedo"
    size = [96, 48]
    noise = { pattern = "marble", octaves = 4, frequency = 2.0 }
    colors = [[0.1, 0.1, 0.2], [0.8, 0.7, 0.6]]
    output = "albedo.png"

    [[jobs]]
    kind = "normal"
    mesh = "torus"
    size = [96, 48]
    noise = { octaves = 3, frequency = 6.0 }
    strength = 0.03
    output = "normal.png"

    [[jobs]]
    kind = "height"
    size = [64, 32]
    noise = { octaves = 3, frequency = 5.0 }
    output = "height.tif"

    [[jobs]]
    kind = "noise"
    size = 64
    noise = { pattern = "ridged", octaves = 5, frequency = 0.5 }
    output = "ridged.png"

    [[jobs]]
    kind = "envmap"
    env = "scene"
    center = [0.0, 0.0, 0.75]
    size = 16
    layout = "hcross"
    output = "scene_cross.png"
""")


def _bake(folder: Path, workers: int, runtime) -> dict:
    folder.mkdir()
    (folder / "batch.toml").write_text(BATCH)
    report = bake.run_batch(folder / "batch.toml", jobs=workers, progress=False, runtime=runtime)
    assert report.exit_code == 0, report.format()
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.name != "batch.toml"}


def test_batch_files_are_bit_identical_across_runs_and_workers(tmp_path, runtime):
    one = _bake(tmp_path / "one", 1, runtime)
    two = _bake(tmp_path / "two", 2, runtime)
    again = _bake(tmp_path / "again", 2, runtime)
    assert sorted(one) == ["albedo.png", "height.tif", "normal.png", "ridged.png",
                           "scene_cross.png"]
    for name in one:
        assert one[name] == two[name], f"{name}: 1 and 2 workers differ"
        assert two[name] == again[name], f"{name}: two runs differ"


def test_render_is_bit_identical_across_runs(tmp_path, runtime):
    from cltex.render import render_scene
    from cltex.scene import default_scene, override

    scene = override(default_scene(), width=96)
    a = render_scene(scene, runtime=runtime)
    b = render_scene(scene, runtime=runtime)
    assert a.dtype == b.dtype and a.shape == b.shape
    assert (a == b).all()
