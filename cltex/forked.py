"""A NumPy-only call in a forked child process, beside the caller's own Python.

The renderer's visibility phase is ~2000 NumPy calls; on a thread it waits for the GIL
behind the main thread's Python (pyopencl's import, the environment, the launches) and
took 2-3x its own time there. A child forked before any other thread exists has its own
interpreter and lock, and the parent's memory as it was (copy on write, nothing to send).

    job = forked.submit(fn, *args)      # None where this process cannot fork safely
    value = job.result()                # fn(*args), as the child computed it

The result comes back pickled (protocol 5): its arrays' bytes through an anonymous shared
mapping, each at a page boundary (the parent's arrays are views of it, zero-copy for an
OpenCL CPU device, read-only where the child's were), the rest through a pipe. An
exception in the child is raised by ``result``; a child that dies without a result (a
signal, a value that does not pickle) makes ``result`` run ``fn`` itself, here.

Forking is safe only with one thread (a lock another thread held would stay held in
the child): ``submit`` forks on Linux when /proc/self/task lists this thread alone (the
``cltex`` command before its OpenCL runtime exists; not a pytest worker, not an embedding
program with threads), and never when ``CLTEX_FORK=0``.
"""

from __future__ import annotations

import mmap
import os
import pickle
import signal
import struct
import sys
import threading

__all__ = ["submit", "can_fork", "Job"]

PAGE = mmap.PAGESIZE
_HEADER = struct.Struct("<q")


def can_fork() -> bool:
    """Whether ``submit`` forks here: Linux, this thread the process's only one, and the
    environment does not set CLTEX_FORK=0."""
    if os.environ.get("CLTEX_FORK", "1").strip() == "0":
        return False
    if not sys.platform.startswith("linux") or not hasattr(os, "fork"):
        return False
    try:
        return len(os.listdir("/proc/self/task")) == 1
    except OSError:
        return False


def submit(fn, *args, shared_bytes: int = 64 << 20):
    """``fn(*args)`` started in a forked child: a ``Job``, or None where ``can_fork`` is
    false. ``shared_bytes``: the shared mapping for the result's arrays (address space
    only until written; a result whose arrays need more comes through the pipe)."""
    if not can_fork():
        return None
    shm = mmap.mmap(-1, max(int(shared_bytes), PAGE), flags=mmap.MAP_SHARED)
    r, w = os.pipe()
    try:
        pid = os.fork()
    except OSError:
        os.close(r)
        os.close(w)
        shm.close()
        return None
    if pid == 0:                                    # the child: never returns
        os.close(r)
        _child(fn, args, shm, w)
    os.close(w)
    return Job(fn, args, pid, r, shm)


def _child(fn, args, shm, fd) -> None:
    code = 0
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        try:
            msg = _pack(("ok", fn(*args)), shm)
        except BaseException as exc:                # the caller raises it
            msg = _pack(("error", exc), shm)
        view = memoryview(_HEADER.pack(len(msg)) + msg)
        while len(view):
            view = view[os.write(fd, view):]
    except BaseException:
        code = 1                                    # no result: the parent runs fn itself
    finally:
        os._exit(code)


def _pack(value, shm) -> bytes:
    """Pickle ``value``: its out-of-band buffers copied into ``shm`` at page boundaries
    (their (offset, length, read-only) after the pickle), in-band if they do not fit."""
    bufs = []
    data = pickle.dumps(value, protocol=5, buffer_callback=bufs.append)
    places, off = [], 0
    raws = [b.raw() for b in bufs]
    if sum(-(-r.nbytes // PAGE) * PAGE for r in raws) > len(shm):
        return pickle.dumps((pickle.dumps(value, protocol=5), None), protocol=5)
    for raw in raws:
        shm[off:off + raw.nbytes] = raw
        places.append((off, raw.nbytes, raw.readonly))
        off += -(-raw.nbytes // PAGE) * PAGE
    return pickle.dumps((data, places), protocol=5)


class Job:
    """A forked ``fn(*args)``: ``result()`` (any thread, once or many times) waits for it;
    ``close()`` ends a child whose result is not wanted (the caller's error path)."""

    def __init__(self, fn, args, pid: int, fd: int, shm):
        self._fn, self._args, self._pid, self._fd, self._shm = fn, args, pid, fd, shm
        self._lock = threading.Lock()
        self._done = None                           # (ok, value) once read

    def result(self):
        with self._lock:
            if self._done is None:
                self._done = self._read()
        ok, value = self._done
        if not ok:
            raise value
        return value

    def _read(self):
        try:
            head = _read_exact(self._fd, _HEADER.size)
            msg = _read_exact(self._fd, _HEADER.unpack(head)[0]) if head else b""
        finally:
            os.close(self._fd)
            self._reap()
        if not msg:                                 # the child died: compute it here
            return True, self._fn(*self._args)
        data, places = pickle.loads(msg)
        if places is None:
            kind, value = pickle.loads(data)
        else:
            whole = memoryview(self._shm)
            bufs = [whole[o:o + n].toreadonly() if ro else whole[o:o + n]
                    for o, n, ro in places]
            kind, value = pickle.loads(data, buffers=bufs)
        return kind == "ok", value

    def _reap(self) -> None:
        if self._pid:
            try:
                os.waitpid(self._pid, 0)
            except ChildProcessError:
                pass
            self._pid = 0

    def close(self) -> None:
        """End the child now if its result was not read (it is killed and reaped)."""
        with self._lock:
            if self._done is not None or not self._pid:
                return
            try:
                os.kill(self._pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.close(self._fd)
            self._reap()
            self._done = (False, RuntimeError("forked job closed before its result was read"))


def _read_exact(fd: int, n: int) -> bytes:
    parts, got = [], 0
    while got < n:
        chunk = os.read(fd, min(n - got, 1 << 20))
        if not chunk:
            return b""                              # EOF: no (whole) message
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)
