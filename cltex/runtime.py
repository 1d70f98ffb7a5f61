"""The OpenCL runtime: one object owns the context, the queue and the built programs.

Device choice, first match wins:
  1. the ``device`` argument (``"pocl"``, ``"0:1"`` platform:device, or a name substring),
  2. the ``CLTEX_DEVICE`` environment variable (same forms),
  3. ``PYOPENCL_CTX`` (pyopencl's own variable, same forms as pyopencl takes),
  4. the first CPU device of any platform (Mesa's rusticl and Clover last: measured 4-30x
     slower), then any device at all.

Programs are built once per (context, source, options) and cached on the runtime;
kernel objects are fetched once per program. ``#include "x.h"`` lines naming our own
headers are expanded before the build, so editing a header changes the source text
that every cache (ours and PoCL's binary cache) keys on.

On PoCL, kernels run through PoCL's generic work-group function (one per kernel, for any
local size and offset) unless the environment already sets
``POCL_WORK_GROUP_SPECIALIZATION``: by default PoCL compiles one more function per
(kernel, local size, offset) combination at its first launch, and a launch of exactly
``n`` items here is two combinations (the multiple of the group size and the tail at an
offset). The generic function is compiled anyway, for the program binary that
``_save_binary`` caches. Measured 2026-12-16 on the 2-core PoCL 3.0 CPU device: a first
``cltex render`` of the default scene 27.3 s -> 12.5 s; steady-state CPU time of renders,
noise, bump, envmap and conversion calls within -2% .. +5% of the specialised ones,
renders bit-identical (``_pocl_generic_workgroups``).

Making a program's binary compiles every kernel in it to machine code (PoCL: ~0.1-0.3 s a
kernel on a first run), so a file whose kernels serve different callers guards them by
group (``#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_<GROUP>)``) and its callers
build with ``entry_options(group)``: only the kernels they launch (without it, all).
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
import threading
import weakref
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import DeviceError, KernelBuildError
from .runtime_build import Prebuild, _log_build, _pocl_generic_workgroups, _program_binary, _quiet_builds

INSTALL_POCL_HINT = (
    "no OpenCL platform found: install a CPU driver with "
    "`pip install pocl-binary-distribution` (or `pip install 'cltex[pocl]'`, "
    "or Debian's `apt-get install pocl-opencl-icd`)"
)

_INCLUDE = re.compile(r'^\s*#\s*include\s+"([A-Za-z0-9_.]+)"\s*$', re.MULTILINE)


def entry_options(*groups: str) -> tuple[str, ...]:
    """Build options that keep only the kernels of ``groups`` in a program of a
    kernels/*.cl file that guards its kernels by group (the module docstring): e.g.
    ``entry_options("sample")`` -> ("-DCLTEX_ENTRY", "-DCLTEX_ENTRY_SAMPLE")."""
    return ("-DCLTEX_ENTRY",) + tuple(f"-DCLTEX_ENTRY_{g.upper()}" for g in groups)


def kernel_dir() -> Path:
    """The folder holding the .cl and .h files: the installed ``cltex.kernels`` package,
    or ``kernels/`` beside the package in a source checkout."""
    try:
        path = Path(str(resources.files("cltex.kernels")))
        if (path / "noise.cl").is_file():
            return path
    except (ModuleNotFoundError, TypeError):
        pass
    return Path(__file__).resolve().parent.parent / "kernels"


def load_source(name: str, _seen: frozenset[str] = frozenset()) -> str:
    """Return kernel file ``name`` with our ``#include "..."`` lines expanded in place.

    Each header is included at most once (headers also carry ``#pragma once``-style guards).
    """
    path = kernel_dir() / name
    if not path.is_file():
        raise KernelBuildError(f"{path}: kernel file not found")
    text = path.read_text()
    seen = set(_seen) | {name}

    def expand(match: re.Match) -> str:
        header = match.group(1)
        if header in seen:
            return f"/* {header} already included */"
        seen.add(header)
        body = load_source(header, frozenset(seen))
        return f"/* begin {header} */\n{body}\n/* end {header} */"

    return _INCLUDE.sub(expand, text)


@dataclass(frozen=True)
class DeviceInfo:
    platform_index: int
    device_index: int
    platform: str
    name: str
    kind: str
    version: str
    compute_units: int
    fp64: bool

    def __str__(self) -> str:
        fp64 = "fp64" if self.fp64 else "no fp64"
        return (f"{self.platform_index}:{self.device_index}  [{self.kind}] {self.name} "
                f"({self.platform}; {self.version}; {self.compute_units} compute units; {fp64})")


def _platforms():
    import pyopencl as cl

    try:
        platforms = cl.get_platforms()
    except cl.Error as exc:  # PLATFORM_NOT_FOUND_KHR when no ICD is installed
        raise DeviceError(INSTALL_POCL_HINT) from exc
    if not platforms:
        raise DeviceError(INSTALL_POCL_HINT)
    return platforms


def _kind(device_type: int) -> str:
    import pyopencl as cl

    for bit, name in ((cl.device_type.CPU, "cpu"), (cl.device_type.GPU, "gpu"),
                      (cl.device_type.ACCELERATOR, "accelerator")):
        if device_type & bit:
            return name
    return "other"


def list_devices() -> list[DeviceInfo]:
    """Every OpenCL device of every platform, as ``DeviceInfo`` records."""
    import pyopencl as cl

    infos = []
    for pi, platform in enumerate(_platforms()):
        try:
            devices = platform.get_devices()
        except cl.Error:
            continue
        for di, dev in enumerate(devices):
            infos.append(DeviceInfo(
                pi, di, platform.name.strip(), dev.name.strip(),
                _kind(dev.type), dev.version.strip(),
                dev.max_compute_units, "cl_khr_fp64" in dev.extensions))
    return infos


def _pick_device(spec: str | None):
    """Resolve a device spec (see module docstring) to a pyopencl Device."""
    import pyopencl as cl

    platforms = _platforms()
    pairs = [(pi, di, dev) for pi, p in enumerate(platforms)
             for di, dev in enumerate(_safe_devices(p))]
    if not pairs:
        raise DeviceError(INSTALL_POCL_HINT)
    if spec:
        spec = spec.strip()
        m = re.fullmatch(r"(\d+)(?::(\d+))?", spec)
        if m:
            pi, di = int(m.group(1)), int(m.group(2) or 0)
            for p, d, dev in pairs:
                if (p, d) == (pi, di):
                    return dev
            raise DeviceError(f"device {spec!r}: no such platform:device; `cltex devices` lists them")
        low = spec.lower()
        for _, _, dev in pairs:
            if low in dev.name.lower() or low in dev.platform.name.lower():
                return dev
        raise DeviceError(f"device {spec!r}: no device or platform name contains it; "
                          "`cltex devices` lists them")
    kinds = cl.device_type.CPU | cl.device_type.GPU | cl.device_type.ACCELERATOR
    # a plain CPU device first: a simulator such as Oclgrind claims every type at once;
    # among CPU devices, Mesa's (rusticl, Clover: 4-30x slower on every kernel measured,
    # bench/RESULTS_devices.md) only when no other is present
    ranked = sorted(pairs, key=lambda pair: is_mesa(pair[2]))
    for want in (lambda t: t & kinds == cl.device_type.CPU, lambda t: t & cl.device_type.CPU):
        for _, _, dev in ranked:
            if want(dev.type):
                return dev
    return pairs[0][2]


def is_mesa(device) -> bool:
    """Whether ``device`` is driven by Mesa (rusticl or Clover): measured 4-30x slower on
    every cltex kernel than the other CPU implementations (bench/RESULTS_devices.md)."""
    name = f"{device.platform.name} {device.platform.vendor} {device.platform.version}"
    return any(m in name for m in ("rusticl", "Clover", "Mesa"))


def _safe_devices(platform):
    import pyopencl as cl

    try:
        return platform.get_devices()
    except cl.Error:
        return []


_instances = weakref.WeakSet()


class Runtime:
    """Owns one OpenCL context and in-order queue, and caches built programs and kernels.

    Parameters
    ----------
    device : str, optional
        Device spec (see the module docstring). ``None`` falls back to ``CLTEX_DEVICE``,
        then ``PYOPENCL_CTX``, then the first CPU device.
    """

    def __init__(self, device: str | None = None):
        import pyopencl as cl

        spec = device or os.environ.get("CLTEX_DEVICE") or os.environ.get("PYOPENCL_CTX")
        self.device = _pick_device(spec)
        if not _instances:
            _quiet_builds()
        _pocl_generic_workgroups(self.device)
        self.context = cl.Context([self.device])
        self.queue = cl.CommandQueue(self.context)
        self.fp64 = "cl_khr_fp64" in self.device.extensions
        self._programs: dict[tuple[str, tuple[str, ...]], object] = {}
        self._kernels: dict[tuple[str, tuple[str, ...], str], object] = {}
        self._cache: dict = {}
        self.build_logs: dict[tuple[str, tuple[str, ...]], str] = {}
        self._lock = threading.Lock()         # programs, kernels and ``cached``
        self._building: dict = {}             # (file, options) -> the lock of its build
        self.lock = threading.RLock()         # argument setting + enqueue (``device.enqueue``)
        _instances.add(self)

    @staticmethod
    def instances() -> list:
        """The runtimes alive in this process."""
        return list(_instances)

    def __repr__(self) -> str:
        return f"Runtime(device={self.device.name.strip()!r}, platform={self.device.platform.name.strip()!r})"

    def program(self, filename: str, options: tuple[str, ...] = ()):
        """The built program for ``kernels/filename`` with build ``options``, built once.
        Builds of different programs run in parallel (one lock per program, none held
        across the runtime while a build runs): see ``build``."""
        key = (filename, tuple(options))
        with self._lock:
            prg = self._programs.get(key)
            if prg is not None:
                return prg
            lock = self._building.setdefault(key, threading.Lock())
        with lock:
            with self._lock:
                prg = self._programs.get(key)
            if prg is None:
                prg = self._build(filename, options)
                with self._lock:
                    self._programs[key] = prg
                    self._building.pop(key, None)
            return prg

    def build(self, programs, workers: int | None = None) -> None:
        """Build ``programs`` ((filename, options) pairs) now, on ``workers`` threads
        (default: one per core). PoCL 3.0 compiles one program at a time per process
        (measured: two envmap.cl builds on two threads took 1.9 s of CPU and 3.0 s of
        wall against 2.3 s on one thread), so threads gain nothing there; other drivers
        may build in parallel."""
        programs = [(f, tuple(o)) for f, o in programs]
        with self._lock:
            todo = [p for p in dict.fromkeys(programs) if p not in self._programs]
        if not todo:
            return
        workers = workers or min(len(todo), os.cpu_count() or 1)
        if workers <= 1:
            for f, o in todo:
                self.program(f, o)
            return
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(workers, thread_name_prefix="cltex-build") as pool:
            for fut in [pool.submit(self.program, f, o) for f, o in todo]:
                fut.result()

    def prebuild(self, programs, workers: int = 1) -> "Prebuild":
        """Start building ``programs`` ((filename, options) pairs, in the order they will
        be needed) on ``workers`` background threads and return at once: on a first run
        their compiles overlap the caller's own work (NumPy, file reading), and a later
        ``program`` call for one of them waits for that build (or makes it, if no thread
        has started it yet). One thread by default: PoCL compiles one program at a time
        per process (see ``build``), and one thread finishes them in the order given. Says "compiling N OpenCL programs" once when any of
        them must compile from source. ``cancel()`` on the result drops the builds not yet
        started; build errors surface where the program is used, not here."""
        programs = [(f, tuple(o)) for f, o in programs]
        with self._lock:
            todo = [p for p in dict.fromkeys(programs) if p not in self._programs]
        if not todo:
            return Prebuild([])
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(max(1, min(len(todo), workers)),
                                  thread_name_prefix="cltex-prebuild")
        # the count of cold programs (each needs its expanded source hashed: ~1 ms a
        # program) is found on the pool's thread, before the first build, not the caller's
        futures = [pool.submit(self._announce_cold, todo)]
        futures += [pool.submit(self._prebuild_one, f, o) for f, o in todo]
        pool.shutdown(wait=False)
        return Prebuild(futures)

    def _announce_cold(self, todo) -> None:
        try:
            cold = [p for p in todo if not self._has_binary(*p)]
        except Exception:
            return
        if cold:
            _announce_compile(self, cold[0][0], len(cold))

    def _prebuild_one(self, filename, options) -> None:
        try:
            self.program(filename, options)
        except Exception:      # the caller's own program() call raises it, where it is used
            pass

    def _has_binary(self, filename: str, options: tuple[str, ...]) -> bool:
        """Whether the binary cache holds this program (then it needs no compile)."""
        try:
            path = self._binary_path(load_source(filename), list(options) + ["-cl-std=CL1.2"])
        except KernelBuildError:
            return False
        return path is not None and path.is_file()

    def _build(self, filename: str, options: tuple[str, ...]):
        import time

        t0 = time.perf_counter()
        prg, how = self._build_program(filename, options)
        _log_build(filename, options, how, time.perf_counter() - t0)
        return prg

    def _build_program(self, filename: str, options: tuple[str, ...]):
        """(program, "binary" or "source")."""
        import pyopencl as cl

        source = load_source(filename)
        build_options = list(options) + ["-cl-std=CL1.2"]
        cached = self._binary_path(source, build_options)
        prg = self._from_binary(cached, build_options)
        if prg is not None:
            return prg, "binary"
        _announce_compile(self, filename)
        try:
            prg = cl.Program(self.context, source).build(options=build_options)
        except cl.RuntimeError as exc:
            log = str(exc)
            lines = [ln.strip() for ln in log.splitlines() if ln.strip()]
            first = next((ln for ln in lines if "error" in ln.lower() and ":" in ln
                          and not ln.startswith(("clBuildProgram", "Build on"))), lines[-1] if lines else "")
            raise KernelBuildError(
                f"kernels/{filename}: build failed on {self.device.name.strip()} "
                f"with options {' '.join(options) or '(none)'}: {first.strip()}", log) from exc
        # a successful build's log (some drivers print vectoriser remarks) is kept in
        # build_logs; pyopencl's warning about it is filtered for this module (see below)
        self.build_logs[(filename, tuple(options))] = prg.get_build_info(
            self.device, cl.program_build_info.LOG) or ""
        self._save_binary(cached, prg)
        return prg, "source"

    # Program binaries: a warm PoCL still spends ~25 ms per clBuildProgram from source,
    # against ~4 ms from a binary, and a render builds a dozen programs. The key hashes the
    # expanded source, the options and the device and driver versions, so an edit to any
    # kernel or header, or another driver, builds from source again.
    def _binary_path(self, source: str, options) -> Path | None:
        folder = cache_dir()
        if folder is None:
            return None
        d = self.device
        ident = "\0".join([source, " ".join(options), d.name, d.version, d.driver_version,
                           d.platform.name, d.platform.version])
        return Path(folder) / (hashlib.sha256(ident.encode()).hexdigest() + ".bin")

    def _from_binary(self, path: Path | None, options):
        import pyopencl as cl

        if path is None or not path.is_file():
            return None
        try:
            return cl.Program(self.context, [self.device], [path.read_bytes()]).build(options=options)
        except (cl.Error, OSError, ValueError):
            return None   # stale or foreign binary: build from source instead

    def _save_binary(self, path: Path | None, prg) -> None:
        if path is None:
            return
        try:
            binary = _program_binary(prg)
            if not binary:
                return
            path.parent.mkdir(parents=True, exist_ok=True)
            # a unique temporary per writer (two processes, or two threads, that build the
            # same program at once), renamed into place: readers see a whole file or none
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem[:16], suffix=".tmp")
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(binary)
                os.replace(tmp, path)
            except BaseException:
                os.unlink(tmp)
                raise
        except OSError:
            pass   # a read-only or full cache folder only costs build time

    def kernel(self, filename: str, name: str, options: tuple[str, ...] = ()):
        """Kernel ``name`` of ``program(filename, options)``, fetched once and reused."""
        key = (filename, tuple(options), name)
        kern = self._kernels.get(key)
        if kern is None:
            prg = self.program(filename, options)      # built (or waited for) unlocked
            with self._lock:                           # one kernel object, whoever asks first
                kern = self._kernels.get(key)
                if kern is None:
                    kern = self._kernels[key] = getattr(prg, name)
        return kern

    def cached(self, key, make):
        """A value (typically a device buffer) kept for the life of this runtime's context:
        ``make()`` on first use of ``key``, the same object afterwards."""
        with self._lock:
            if key not in self._cache:
                self._cache[key] = make()
            return self._cache[key]

    def peek(self, key):
        """The value ``cached`` holds for ``key``, or None (nothing is made)."""
        with self._lock:
            return self._cache.get(key)

    def require_fp64(self, what: str) -> None:
        if not self.fp64:
            raise DeviceError(f"{what}: device {self.device.name.strip()!r} lacks cl_khr_fp64; "
                              "use dtype=float32 or another device")

    # Buffers -----------------------------------------------------------------
    def to_device(self, array: np.ndarray):
        import pyopencl as cl

        array = np.ascontiguousarray(array)
        mf = cl.mem_flags
        return cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=array)

    def empty(self, nbytes: int):
        import pyopencl as cl

        return cl.Buffer(self.context, cl.mem_flags.READ_WRITE, size=max(int(nbytes), 1))

    def from_device(self, buffer, shape, dtype) -> np.ndarray:
        import pyopencl as cl

        out = np.empty(shape, dtype=dtype)
        if out.size:
            cl.enqueue_copy(self.queue, out, buffer)
        return out


_default: Runtime | None = None
_default_lock = threading.Lock()


def default_runtime() -> Runtime:
    """The process-wide runtime, created on first use from the environment."""
    global _default
    with _default_lock:
        if _default is None:
            _default = Runtime()
        return _default


def resolve(runtime: "Runtime | str | None") -> Runtime:
    """Accept a Runtime, a device spec string, or None (the default runtime)."""
    if isinstance(runtime, Runtime):
        return runtime
    if runtime is None:
        return default_runtime()
    return _runtime_for_spec(runtime)


_by_spec: dict[str, Runtime] = {}


def _runtime_for_spec(spec: str) -> Runtime:
    with _default_lock:
        rt = _by_spec.get(spec)
        if rt is None:
            rt = _by_spec[spec] = Runtime(spec)
        return rt


def finish_all() -> None:
    """Wait for every queue this process made (the default runtime's and each device
    spec's) to drain. For a program that stops on an exception or an interrupt between a
    launch and its read-back: a kernel still running would write into host memory that the
    interpreter frees as it exits. Creates no runtime; a queue that fails is skipped."""
    with _default_lock:
        runtimes = ([_default] if _default is not None else []) + list(_by_spec.values())
    for rt in runtimes:
        try:
            rt.queue.finish()
        except Exception:      # noqa: BLE001 - a lost device: nothing left to wait for
            pass


def cache_dir() -> str | None:
    """The folder of cached program binaries: ``CLTEX_CACHE_DIR`` ("0" or "off": none),
    else ``$XDG_CACHE_HOME/cltex`` or ``~/.cache/cltex``."""
    folder = os.environ.get("CLTEX_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "cltex")
    return None if folder in ("0", "off") else folder


# First-compile message --------------------------------------------------------------------
ANNOUNCE = None          # None: say it when stderr is a terminal; True / False: always / never
_announced = weakref.WeakSet()


def _announce_compile(rt: "Runtime", filename: str, count: int | None = None) -> None:
    """One line on stderr, once per runtime, when a program must compile from source (a
    first run: later runs load the cached binaries)."""
    import sys

    say = ANNOUNCE if ANNOUNCE is not None else getattr(sys.stderr, "isatty", lambda: False)()
    with _default_lock:
        if not say or rt in _announced:
            return
        _announced.add(rt)
    what = f"{count} OpenCL programs" if count else "OpenCL programs"
    print(f"cltex: compiling {what} for {rt.device.name.strip()}, first run only "
          f"(cached in {cache_dir() or 'no cache: CLTEX_CACHE_DIR=off'})", file=sys.stderr,
          flush=True)
