"""A NumPy-only call in a forked child process, beside the caller's own Python.

The renderer's visibility phase is ~2000 NumPy calls; on a thread it waits for the GIL
behind the main thread's Python (pyopencl's import, the environment, the launches) and
took 2-3x its own time there. A child forked before any other thread exists has its own
interpreter and lock, and the parent's memory as it was (copy on write, nothing to send).

    job = forked.submit(fn, *args)      # None where this process cannot fork safely
    first = job.part(0)                 # what fn posted first (forked.post), if it posts
    job.send(more)                      # fn's forked.receive() returns it
    value = job.result()                # what fn returned

Values come back pickled (protocol 5): their arrays' bytes through an anonymous shared
mapping, each at a page boundary (the parent's arrays are views of it, zero-copy for an
OpenCL CPU device, read-only where the child's were), the rest through a pipe. An
exception in the child is raised by ``result`` (and by a ``part`` it was never posted);
a child that dies without answering (a signal, a value that does not pickle) raises
``ChildDied``, and the caller computes the value itself.

Forking is safe only with one thread (a lock another thread held would stay held in
the child): ``submit`` forks on Linux when /proc/self/task lists this thread alone (the
``cltex`` command before its OpenCL runtime exists; not a pytest worker, not an embedding
program with threads), and never when ``CLTEX_FORK=0``.
"""

from __future__ import annotations

import mmap
import os
import pickle
import platform
import signal
import struct
import sys
import threading

__all__ = ["submit", "can_fork", "post", "receive", "Job", "ChildDied"]

PAGE = mmap.PAGESIZE
MAX_SHARED_BYTES = 8 << 30        # the shared mapping's address space at most (more: the pipe)
# Linux's MAP_NORESERVE (address space, no commit charge), which Python's mmap lacks; its
# value differs by architecture, so only where it is known
_NORESERVE = getattr(mmap, "MAP_NORESERVE", 0x4000 if sys.platform.startswith("linux")
                     and platform.machine() in ("x86_64", "aarch64", "i686") else 0)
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


class ChildDied(RuntimeError):
    """The forked child ended without the value asked for."""


def submit(fn, *args, shared_bytes: int = 64 << 20):
    """``fn(*args)`` started in a forked child: a ``Job``, or None where ``can_fork`` is
    false. ``shared_bytes``: the shared mapping for the arrays of the values it posts and
    returns (address space only until written; beyond it they come through the pipe)."""
    if not can_fork():
        return None
    size = max(min(int(shared_bytes), MAX_SHARED_BYTES), PAGE)
    try:
        shm = mmap.mmap(-1, size, flags=mmap.MAP_SHARED | _NORESERVE)
    except (OSError, ValueError, OverflowError):     # no such mapping here: no fork
        return None
    up_r, up_w = os.pipe()          # child -> parent: posted values, then the result
    down_r, down_w = os.pipe()      # parent -> child: what job.send() sends
    try:
        pid = os.fork()
    except OSError:
        for fd in (up_r, up_w, down_r, down_w):
            os.close(fd)
        shm.close()
        return None
    if pid == 0:                                    # the child: never returns
        os.close(up_r)
        os.close(down_w)
        _child(fn, args, _Link(shm, up_w, down_r))
    os.close(up_w)
    os.close(down_r)
    return Job(pid, up_r, down_w, shm)


class _Link:
    """The child's end: messages up (their arrays placed in the shared mapping after the
    previous message's), messages down."""

    def __init__(self, shm, up: int, down: int):
        self.shm, self.up, self.down, self.used = shm, up, down, 0

    def send(self, kind: str, value) -> None:
        bufs = []
        data = pickle.dumps((kind, value), protocol=5, buffer_callback=bufs.append)
        raws = [b.raw() for b in bufs]
        need = sum(-(-r.nbytes // PAGE) * PAGE for r in raws)
        if self.used + need > len(self.shm):            # no room: in the pickle itself
            msg = pickle.dumps((pickle.dumps((kind, value), protocol=5), None), protocol=5)
        else:
            places = []
            for raw in raws:
                self.shm[self.used:self.used + raw.nbytes] = raw
                places.append((self.used, raw.nbytes, raw.readonly))
                self.used += -(-raw.nbytes // PAGE) * PAGE
            msg = pickle.dumps((data, places), protocol=5)
        _write_all(self.up, _HEADER.pack(len(msg)) + msg)

    def receive(self):
        head = _read_exact(self.down, _HEADER.size)
        if not head:
            return None
        msg = _read_exact(self.down, _HEADER.unpack(head)[0])
        return pickle.loads(msg) if msg else None


_LINK: _Link | None = None          # set in a forked child


def post(value) -> None:
    """In ``fn`` run by ``submit``: hand ``value`` to the parent now (``Job.part``); it
    must not change afterwards. Outside a forked child: nothing."""
    if _LINK is not None:
        _LINK.send("part", value)


def receive():
    """In ``fn`` run by ``submit``: the next value the parent sends (``Job.send``), or None
    once the parent sends no more. Outside a forked child: None."""
    return _LINK.receive() if _LINK is not None else None


def _child(fn, args, link: _Link) -> None:
    global _LINK
    code = 0
    try:
        _LINK = link
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        try:
            value = fn(*args)
        except BaseException as exc:                # the caller raises it
            link.send("error", exc)
        else:
            link.send("ok", value)
    except BaseException:
        code = 1                                    # no answer: the parent sees ChildDied
    finally:
        os._exit(code)


class Job:
    """A forked ``fn(*args)``: ``part(k)``, ``result()`` (any thread, as often as
    wanted) wait for its k-th posted value and for its result; ``send`` hands it a value;
    ``close()`` ends a child whose result is not wanted (the caller's error path)."""

    def __init__(self, pid: int, up: int, down: int, shm):
        self._pid, self._up, self._down, self._shm = pid, up, down, shm
        self._lock = threading.Lock()
        self._parts = []                            # posted values, in order
        self._end = None                            # ("ok" | "error" | "died", value)

    def part(self, k: int):
        with self._lock:
            while len(self._parts) <= k and self._end is None:
                self._read_one()
            if len(self._parts) > k:
                return self._parts[k]
        kind, value = self._end
        if kind == "error":
            raise value
        raise ChildDied(f"the forked child posted {len(self._parts)} values, not {k + 1}")

    def result(self):
        with self._lock:
            while self._end is None:
                self._read_one()
        kind, value = self._end
        if kind == "ok":
            return value
        if kind == "error":
            raise value
        raise ChildDied("the forked child ended without its result")

    def send(self, value) -> bool:
        """Hand ``value`` to the child's ``receive()``; False if it is gone."""
        msg = pickle.dumps(value, protocol=5)
        try:
            _write_all(self._down, _HEADER.pack(len(msg)) + msg)
        except OSError:
            return False
        return True

    def _read_one(self) -> None:
        head = _read_exact(self._up, _HEADER.size)
        msg = _read_exact(self._up, _HEADER.unpack(head)[0]) if head else b""
        if not msg:
            self._finish(("died", None))
            return
        data, places = pickle.loads(msg)
        if places is None:
            kind, value = pickle.loads(data)
        else:
            whole = memoryview(self._shm)
            bufs = [whole[o:o + n].toreadonly() if ro else whole[o:o + n]
                    for o, n, ro in places]
            kind, value = pickle.loads(data, buffers=bufs)
        if kind == "part":
            self._parts.append(value)
        else:
            self._finish((kind, value))

    def _finish(self, end) -> None:
        self._end = end
        for fd in (self._up, self._down):
            try:
                os.close(fd)
            except OSError:
                pass
        if self._pid:
            try:
                os.waitpid(self._pid, 0)
            except ChildProcessError:
                pass
            self._pid = 0

    def close(self) -> None:
        """End the child now if it has not answered (it is killed and reaped)."""
        with self._lock:
            if self._end is not None:
                return
            try:
                os.kill(self._pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self._finish(("died", None))


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while len(view):
        view = view[os.write(fd, view):]


def _read_exact(fd: int, n: int) -> bytes:
    parts, got = [], 0
    while got < n:
        chunk = os.read(fd, min(n - got, 1 << 20))
        if not chunk:
            return b""                              # EOF: no (whole) message
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)
