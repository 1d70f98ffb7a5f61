"""Faults from outside the program, each in a subprocess of the real command line:
Ctrl-C and SIGTERM during ``cltex bake``, a full disk (a file-size limit, RLIMIT_FSIZE,
smaller than the file: the write fails after some bytes are on disk), a read-only output
folder, and the mode of the files written (the umask)."""

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CLI = str(ROOT / "cli.py")
OLD = b"old bytes, not an image"

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals and rlimits")


def env():
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}


def cltex(*argv, preexec=None, timeout=120):
    """``python cli.py ARGV`` in a subprocess: (exit status, stdout, stderr)."""
    r = subprocess.run([sys.executable, CLI, *argv], env=env(), capture_output=True,
                       text=True, timeout=timeout, preexec_fn=preexec)
    return r.returncode, r.stdout, r.stderr


def leftovers(folder: Path, expected) -> list:
    """Files in ``folder`` other than ``expected`` (temporaries are hidden dot files)."""
    return sorted(p.name for p in folder.iterdir() if p.name not in expected)


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cltex: error: "), err
    assert "Traceback" not in err
    return lines[0]


# --- Ctrl-C and SIGTERM during a bake ------------------------------------------------

SLOW_BATCH = """
    [defaults]
    kind = "noise"
    size = 1024
    noise = { octaves = 12 }
""" + "".join(f'[[jobs]]\noutput = "n{i}.png"\n' for i in range(8))


def _default_sigint():
    # A background job of a non-interactive shell inherits SIGINT ignored (POSIX), and
    # Python keeps it so; a terminal's Ctrl-C reaches a process whose SIGINT is default.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("sig, status, workers", [
    (signal.SIGINT, 130, "2"), (signal.SIGINT, 130, "1"), (signal.SIGTERM, 143, "2")])
def test_interrupted_bake_stops_reports_and_leaves_no_partial_file(tmp_path, sig, status,
                                                                    workers):
    """Sent after the first job reports, the signal stops the batch within a job's time:
    exit 130 (143 for SIGTERM), the report of what finished on stderr, every file there is
    whole (decodes to 1024 x 1024) and no temporary file is left."""
    from cltex.imageio import read_image

    batch = tmp_path / "b.toml"
    batch.write_text(textwrap.dedent(SLOW_BATCH))
    proc = subprocess.Popen([sys.executable, CLI, "bake", str(batch), "-j", workers], env=env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    head = []
    for line in proc.stderr:                     # the per-job lines are on stderr
        head.append(line)
        if "[1/8] ok" in line:
            break
    sent = time.perf_counter()
    proc.send_signal(sig)
    out, rest = proc.communicate(timeout=60)
    waited = time.perf_counter() - sent
    err = "".join(head) + rest
    assert proc.returncode == status, err
    assert "Traceback" not in err and out == ""
    summary = [ln for ln in err.splitlines() if ln.startswith(f"{batch}: interrupted: ")]
    assert len(summary) == 1, err
    done = re.findall(r"^done: jobs\[(\d)\]", err, re.M)
    m = re.search(r"interrupted: (\d) not done .* (\d) baked, 0 skipped, 0 failed", summary[0])
    assert m and int(m[1]) + int(m[2]) == 8 and int(m[2]) == len(done), summary[0]
    assert 1 <= len(done) < 8, "the signal must arrive while jobs are left"
    files = {p.name for p in tmp_path.iterdir()} - {"b.toml"}
    assert files == {f"n{i}.png" for i in map(int, done)}, "only finished jobs' files, no temporary"
    for name in files:
        assert read_image(tmp_path / name).shape == (1024, 1024)
    assert waited < 20, f"stopping took {waited:.1f} s"


@pytest.fixture
def python_sigint():
    """Python's own Ctrl-C handler for the test, whatever this process inherited (a test run
    started in the background, `cmd &` or some CI runners, inherits SIGINT ignored)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def test_jobs_running_at_the_interrupt_write_nothing(tmp_path, monkeypatch, python_sigint):
    """In-process, two workers, the noise of each job replaced: the first sends SIGINT to
    the main thread and returns once the batch has stopped (its job goes on to encode and
    write); the second then writes a file itself through ``imageio.write_image``. No file
    appears (the first job stops before encoding, the second before the rename), no
    temporary is left, the third job never starts, and ``run_batch`` raises
    ``BatchInterrupted`` with every job reported "interrupted"."""
    import threading

    from cltex import bake, bake_jobs, imageio

    batch = tmp_path / "b.toml"
    batch.write_text("".join(f'[[jobs]]\nkind = "noise"\nsize = 8\noutput = "n{i}.npy"\n'
                             for i in range(3)))
    signalled, lock, calls, encoded = threading.Event(), threading.Lock(), [], []
    real_write = imageio.write_image

    def noise_image(*args, **kwargs):
        with lock:
            calls.append(len(calls))
            first = len(calls) == 1
        if first:
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
            signalled.set()
            time.sleep(0.3)
        else:
            signalled.wait(5)
            time.sleep(0.3)
            real_write(tmp_path / "direct.npy", np.zeros((8, 8), np.float32))
        return np.zeros((8, 8), np.float32)

    def write_image(path, *args, **kwargs):
        encoded.append(Path(path).name)
        return real_write(path, *args, **kwargs)

    monkeypatch.setattr(bake_jobs, "noise_image", noise_image)
    monkeypatch.setattr(imageio, "write_image", write_image)
    with pytest.raises(bake.BatchInterrupted) as exc:
        bake.run_batch(batch, jobs=2, progress=False)
    report = exc.value.report
    assert [r.status for r in report.results] == ["interrupted"] * 3
    assert report.exit_code == 130 and "interrupted: 3 not done" in report.summary()
    assert len(calls) == 2 and encoded == [], encoded
    assert leftovers(tmp_path, {"b.toml"}) == []


# --- a full disk ----------------------------------------------------------------------

# The same command once without a limit (kernels built, modules imported), then under
# RLIMIT_FSIZE with SIGXFSZ ignored, so that a write past the limit fails with EFBIG.
LIMITED = textwrap.dedent("""
    import resource, signal, sys
    import cli
    limit, warm, out, argv = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4:]
    cli.main([warm if a == "OUT" else a for a in argv])
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    print("limited", flush=True)
    sys.exit(cli.main([out if a == "OUT" else a for a in argv]))
""")


def limited(limit: int, warm: Path, out: Path, *argv):
    """``cli.main(argv)`` under a file-size limit of ``limit`` bytes, "OUT" in ``argv``
    standing for ``out``; first once without the limit, "OUT" standing for ``warm``.
    Returns (exit status, stdout after the first run, stderr after it)."""
    r = subprocess.run([sys.executable, "-c", LIMITED, str(limit), str(warm), str(out), *argv],
                       env=env(), capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 or "limited" in r.stdout, r.stderr
    out_text = r.stdout.split("limited\n", 1)[-1]
    return r.returncode, out_text, r.stderr


def test_full_disk_during_render_is_one_line_and_keeps_the_old_file(tmp_path):
    out, warm = tmp_path / "out" / "r.png", tmp_path / "warm.png"
    out.parent.mkdir()
    out.write_bytes(OLD)
    code, stdout, err = limited(2000, warm, out, "render", "-o", "OUT", "--size", "48")
    assert warm.stat().st_size > 4000, "the file must be larger than the limit"
    assert code == 1 and stdout == "", (stdout, err)
    assert one_error_line(err) == f"cltex: error: {out}: cannot write (File too large)"
    assert out.read_bytes() == OLD and leftovers(out.parent, {"r.png"}) == []


@pytest.mark.parametrize("ext", [".png", ".tif", ".npy", ".exr", ".hdr"])
def test_full_disk_in_each_format(tmp_path, ext):
    """Every output format fails the same way when the disk fills after some bytes: one
    line, the old file kept, no temporary (Pillow's TIFF writer ignored the short write
    and a truncated TIFF was renamed into place; OpenEXR raised RuntimeError; OpenCV
    logged on stderr)."""
    pytest.importorskip({".exr": "OpenEXR", ".hdr": "cv2"}.get(ext, "numpy"))
    out, warm = tmp_path / "out" / f"n{ext}", tmp_path / f"warm{ext}"
    out.parent.mkdir()
    out.write_bytes(OLD)
    code, stdout, err = limited(1000, warm, out, "noise", "-o", "OUT", "--size", "64")
    assert warm.stat().st_size > 2000, "the file must be larger than the limit"
    assert code == 1 and stdout == "", (stdout, err)
    assert one_error_line(err).startswith(f"cltex: error: {out}: cannot write ("), err
    assert out.read_bytes() == OLD and leftovers(out.parent, {out.name}) == []


def test_full_disk_during_bake_fails_the_job_in_one_line(tmp_path):
    folder = tmp_path / "batch"
    folder.mkdir()
    (folder / "b.toml").write_text('[[jobs]]\nkind = "noise"\nsize = 64\noutput = "n.png"\n'
                                   '[[jobs]]\nkind = "noise"\nsize = 4\noutput = "tiny.npy"\n')
    (folder / "n.png").write_bytes(OLD)
    warm = tmp_path / "warm"
    warm.mkdir()
    (warm / "b.toml").write_text((folder / "b.toml").read_text())
    code, stdout, err = limited(1000, warm / "b.toml", folder / "b.toml", "bake", "--quiet",
                                "-j", "1", "OUT")
    assert (warm / "n.png").stat().st_size > 2000
    assert code == 1 and stdout == "", (stdout, err)
    line = one_error_line(err)
    assert line.startswith("cltex: error: jobs[0] noise (fbm) 64x64") and \
        line.endswith(f"{folder / 'n.png'}: cannot write (File too large)"), line
    assert (folder / "n.png").read_bytes() == OLD
    assert np.load(folder / "tiny.npy").shape == (4, 4), "the other job still ran"
    assert leftovers(folder, {"b.toml", "n.png", "tiny.npy"}) == []


# --- a read-only output folder ------------------------------------------------------------

@pytest.fixture
def readonly_folder(tmp_path):
    """A folder holding ``old.png`` (OLD) in which no file can be created: mode 0o555, or,
    for root (whom modes do not stop), a read-only tmpfs."""
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() != 0:
        (folder / "old.png").write_bytes(OLD)
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
        return
    mount = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(folder)],
                           capture_output=True, text=True)
    if mount.returncode:
        pytest.skip("running as root, whom a mode-0555 folder does not stop, and mounting a "
                    f"read-only tmpfs failed: {mount.stderr.strip()}")
    try:
        (folder / "old.png").write_bytes(OLD)
        subprocess.run(["mount", "-o", "remount,ro", str(folder)], check=True)
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def test_read_only_output_folder_is_one_line(readonly_folder):
    out = readonly_folder / "old.png"
    code, stdout, err = cltex("noise", "-o", str(out), "--size", "8")
    assert code == 1 and stdout == ""
    line = one_error_line(err)
    assert line.startswith(f"cltex: error: {out}: cannot write (") and \
        re.search(r"Read-only file system|Permission denied", line), line
    assert out.read_bytes() == OLD and leftovers(readonly_folder, {"old.png"}) == []
    batch = readonly_folder.parent / "b.toml"          # a bake allowed to write there
    batch.write_text(f'[[jobs]]\nkind = "noise"\nsize = 8\noutput = "{out}"\n'
                     f'[[jobs]]\nkind = "noise"\nsize = 8\noutput = "{readonly_folder}/sub/n.png"\n')
    code, stdout, err = cltex("bake", str(batch), "--quiet", "--allow-path", str(readonly_folder))
    lines = err.strip().splitlines()
    assert code == 1 and stdout == "" and len(lines) == 2 and "Traceback" not in err, err
    why = r" \((Read-only file system|Permission denied)\)"
    assert re.fullmatch(rf"cltex: error: jobs\[0\] .* -> {out}: {out}: cannot write{why}",
                        lines[0]), lines[0]
    assert re.fullmatch(rf"cltex: error: jobs\[1\] .*: {readonly_folder}/sub: cannot create "
                        rf"the output folder{why}", lines[1]), lines[1]
    assert out.read_bytes() == OLD and leftovers(readonly_folder, {"old.png"}) == []


# --- file modes ------------------------------------------------------------------------------

@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_outputs_get_the_mode_the_umask_gives(tmp_path, umask):
    """Every output is 0o666 & ~umask, as a file the shell creates (mkstemp's 0o600 does
    not survive the rename): 0o644 under umask 022, 0o600 under 077."""
    batch = tmp_path / "b.toml"
    batch.write_text('[[jobs]]\nkind = "noise"\nsize = 8\noutput = "n.tif"\n'
                     '[[jobs]]\nkind = "envmap"\nsize = 4\nlayout = "faces"\n'
                     'output = "env/e_{face}.png"\n')
    code, _, err = cltex("bake", str(batch), "--quiet", preexec=lambda: os.umask(umask))
    assert code == 0, err
    code, _, err = cltex("noise", "-o", str(tmp_path / "n.png"), "--size", "8",
                         preexec=lambda: os.umask(umask))
    assert code == 0, err
    files = [p for p in tmp_path.rglob("*") if p.is_file() and p.name != "b.toml"]
    assert len(files) == 8
    assert {oct(p.stat().st_mode & 0o777) for p in files} == {oct(0o666 & ~umask)}


# --- the console script's exit ----------------------------------------------------------

def test_console_exit_flushes_runs_exit_handlers_and_keeps_the_status(tmp_path):
    """cli.run exits without the interpreter's teardown (os._exit), after the exit
    handlers and the flush of both streams: a piped stdout gets every line, an atexit
    handler registered before still runs, and the status is main's (0, then 1 with one
    error line)."""
    from cltex.imageio import read_image

    marker = tmp_path / "atexit.txt"
    code = textwrap.dedent(f"""
        import atexit, sys
        atexit.register(lambda: open({str(marker)!r}, "w").write("ran"))
        sys.argv = ["cltex"] + sys.argv[1:]
        sys.path.insert(0, {str(ROOT)!r})
        import cli
        cli.run()
    """)
    out = tmp_path / "r.png"
    r = subprocess.run([sys.executable, "-c", code, "render", "--size", "24", "-o", str(out)],
                       env=env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"wrote {out}") and r.stdout.endswith("\n")
    assert marker.read_text() == "ran"
    assert read_image(out).shape[:2] == (24, 24)
    marker.unlink()
    r = subprocess.run([sys.executable, "-c", code, "render", str(tmp_path / "missing.toml")],
                       env=env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and r.stdout == ""
    one_error_line(r.stderr)
    assert marker.read_text() == "ran"
