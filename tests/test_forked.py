"""cltex.forked: a NumPy-only call in a forked child. The checks run in a fresh
interpreter (a subprocess with one thread: a pytest worker has threads, where ``submit``
must not fork), which prints what it found as JSON."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cltex import forked

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forks on Linux only")


def run(code: str, env=None) -> dict:
    script = "import json, os, sys\nsys.path.insert(0, %r)\n" % str(ROOT) + textwrap.dedent(code)
    e = dict(os.environ, OPENBLAS_NUM_THREADS="1", **(env or {}))
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=e,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_no_fork_beside_other_threads():
    """This pytest process has threads (xdist's, pyopencl's): ``submit`` declines."""
    import threading

    t = threading.Thread(target=lambda: None)
    t.start()
    try:
        ev = threading.Event()
        t2 = threading.Thread(target=ev.wait)
        t2.start()
        assert not forked.can_fork() and forked.submit(len, [1]) is None
    finally:
        ev.set()
        t2.join()
        t.join()


def test_arrays_come_back_equal_aligned_and_read_only_where_they_were():
    got = run("""
        import numpy as np
        from cltex import forked
        def make(n):
            a = np.arange(n, dtype=np.int32) * 3
            b = np.linspace(0, 1, 7)
            b.setflags(write=False)
            return {"a": a, "b": b, "pair": (a[::2].copy(), "text")}
        job = forked.submit(make, 100003)
        assert job is not None
        r = job.result()
        again = job.result()             # a second call: the same objects
        ref = make(100003)
        print(json.dumps({
            "equal": bool(np.array_equal(r["a"], ref["a"]) and np.array_equal(r["b"], ref["b"])
                          and np.array_equal(r["pair"][0], ref["pair"][0])),
            "text": r["pair"][1], "same": again is r,
            "aligned": r["a"].ctypes.data % 4096 == 0,
            "writeable": [bool(r["a"].flags.writeable), bool(r["b"].flags.writeable)],
            "dtype": str(r["a"].dtype)}))
    """)
    assert got == {"equal": True, "text": "text", "same": True, "aligned": True,
                   "writeable": [True, False], "dtype": "int32"}


def test_child_errors_are_raised_and_a_dead_child_says_so():
    got = run("""
        import os, signal
        from cltex import forked
        def fail():
            raise ValueError("from the child")
        def die():
            os.kill(os.getpid(), signal.SIGKILL)
        try:
            forked.submit(fail).result()
            err = None
        except ValueError as exc:
            err = str(exc)
        try:
            forked.submit(die).result()
            died = False
        except forked.ChildDied:
            died = True
        big = forked.submit(lambda: bytes(3 << 20), shared_bytes=4096).result()   # through the pipe
        print(json.dumps({"err": err, "died": died, "big": len(big)}))
    """)
    assert got == {"err": "from the child", "died": True, "big": 3 << 20}


def test_posted_parts_then_what_the_parent_sends():
    """A child posts values (forked.post) and waits for the parent's (forked.receive):
    the parent reads part 0, sends, then gets the result computed from what it sent;
    a part never posted raises ChildDied; outside a child post and receive do nothing."""
    got = run("""
        import numpy as np
        from cltex import forked
        def work(n):
            a = np.arange(n, dtype=np.float64)
            forked.post(a)
            k = forked.receive()
            return a * k, forked.receive()
        job = forked.submit(work, 5000)
        first = job.part(0)
        ok = job.send(3.0) and job.send(None)
        times, end = job.result()
        try:
            job.part(1)
            missing = False
        except forked.ChildDied:
            missing = True
        forked.post("nothing")
        print(json.dumps({"first": float(first.sum()), "times": float(times.sum()), "ok": ok,
                          "end": end, "missing": missing, "here": forked.receive()}))
    """)
    s = 4999 * 5000 / 2
    assert got == {"first": s, "times": 3 * s, "ok": True, "end": None, "missing": True,
                   "here": None}


def test_close_ends_an_unread_child_and_cltex_fork_0_declines():
    got = run("""
        import os, time
        from cltex import forked
        job = forked.submit(time.sleep, 60)
        pid = job._pid
        t = time.perf_counter()
        job.close()
        try:
            os.kill(pid, 0)
            alive = True
        except ProcessLookupError:
            alive = False
        try:
            job.result()
            raised = False
        except RuntimeError:
            raised = True
        print(json.dumps({"alive": alive, "raised": raised, "fast": time.perf_counter() - t < 5,
                          "declined": forked.submit(len, [1]) is None}))
    """, env={"CLTEX_FORK": "1"})
    assert got["alive"] is False and got["raised"] and got["fast"]
    assert got["declined"] is False
    off = run("""
        from cltex import forked
        print(json.dumps({"declined": forked.submit(len, [1]) is None}))
    """, env={"CLTEX_FORK": "0"})
    assert off == {"declined": True}


def test_cltex_render_forks_its_main_view_and_gets_the_threaded_image(tmp_path):
    """``cltex render`` (one thread when its main view starts) computes that view's
    visibility, the mirror's capture canvas and their lights' shadow depths in a forked
    child; the image is bit-identical to the threaded path's (CLTEX_FORK=0)."""
    from PIL import Image

    out = {}
    for fork in ("1", "0"):
        path = tmp_path / f"r{fork}.png"
        got = run("""
            import cli
            from cltex import forked
            from cltex import render_light
            jobs, submit = [], forked.submit
            forked.submit = lambda *a, **k: jobs.append(submit(*a, **k)) or jobs[-1]
            hosts, maps = [], render_light.shadow_maps
            def spy(*a, host=None, **k):
                hosts.append(host is not None and all(d is not None for _, d in host))
                return maps(*a, host=host, **k)
            render_light.shadow_maps = spy
            rc = cli.main(['render', '--size', '96', '-o', %r])
            print(json.dumps({"rc": rc, "forked": [j is not None for j in jobs],
                              "child_depths": sum(hosts)}))
        """ % str(path), env={"CLTEX_FORK": fork})
        # the main view's and the mirror's capture's maps from the child's depths
        assert got == {"rc": 0, "forked": [fork == "1"], "child_depths": 2 * (fork == "1")}
        out[fork] = np.asarray(Image.open(path))
    np.testing.assert_array_equal(out["1"], out["0"])


def test_an_impossible_shared_mapping_declines_instead_of_failing():
    """A shared mapping the system refuses (here: more address space than a 64-bit
    process has) makes ``submit`` return None (the caller works on a thread), not raise."""
    got = run("""
        from cltex import forked
        forked.MAX_SHARED_BYTES = 1 << 62
        print(json.dumps({"declined": forked.submit(len, [1], shared_bytes=1 << 62) is None}))
    """)
    assert got == {"declined": True}
