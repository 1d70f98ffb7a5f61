"""The property corpus (tests/test_properties.py) on the Oclgrind simulator, whose memory
checker reports every out-of-bounds read or write a kernel makes: no input the host
accepts may make a kernel address outside a buffer. Marked slow (minutes): run it with
``python -m pytest -m slow``; it needs the Debian package ``oclgrind``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_property_corpus_makes_no_invalid_access_under_oclgrind(tmp_path):
    if shutil.which("oclgrind") is None:
        pytest.skip("oclgrind is not installed (Debian package oclgrind)")
    log = tmp_path / "oclgrind.log"
    env = dict(os.environ, CLTEX_DEVICE="Oclgrind", CLTEX_CACHE_DIR=str(tmp_path / "cache"),
               CLTEX_HYPOTHESIS="oclgrind")
    run = subprocess.run(
        ["oclgrind", "--log", str(log), "--max-errors", "20", sys.executable, "-m", "pytest",
         str(ROOT / "tests" / "test_properties.py"), "-p", "no:cacheprovider", "-x"],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=3600)
    text = log.read_text() if log.exists() else ""
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    assert "passed" in run.stdout
    bad = [ln for ln in text.splitlines() if "Invalid" in ln or "out-of-bounds" in ln.lower()]
    assert not bad, "\n".join(bad[:20])
