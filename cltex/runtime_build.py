"""Helpers of ``cltex.runtime``'s program builds: the binary fetch without the GIL, the
build log (``CLTEX_BUILD_LOG``), PoCL's generic work-group functions, the filter for
pyopencl's build-log warning."""

from __future__ import annotations

import os
import warnings


# pyopencl warns "Non-empty compiler output encountered" (CompilerWarning) after every build
# whose log is not empty, e.g. PoCL's vectoriser remarks; cltex keeps each log in
# Runtime.build_logs instead. That one nag is filtered process-wide (a warnings.catch_warnings
# per build is not thread-safe, and parallel builds need that); with PYOPENCL_COMPILER_OUTPUT=1
# pyopencl shows the logs themselves, which stay unfiltered.
def _quiet_builds() -> None:
    import pyopencl as cl     # called by the first Runtime: importing cltex stays lazy

    warnings.filterwarnings("ignore", message="Non-empty compiler output encountered",
                            category=cl.CompilerWarning)


# Fetching a program's binary makes PoCL compile a generic work-group function for each of
# its kernels: seconds on a first run, as long as the build itself or longer. pyopencl's
# ``Program.binaries`` holds the GIL all that time (its ``build`` releases it), which
# stalls every other Python thread (a render's NumPy work beside ``Runtime.prebuild``), so
# the binary is fetched through ctypes, which releases the GIL for the call.
_CL_PROGRAM_NUM_DEVICES, _CL_PROGRAM_BINARY_SIZES, _CL_PROGRAM_BINARIES = 0x1162, 0x1165, 0x1166
_cl_get_program_info = None


def _opencl_function():
    """clGetProgramInfo of the OpenCL library pyopencl loaded (found in /proc/self/maps),
    or None where that cannot be found (then ``Program.binaries`` serves)."""
    global _cl_get_program_info
    if _cl_get_program_info is None:
        import ctypes

        fn = False
        try:
            with open("/proc/self/maps") as maps:
                paths = {ln.split()[-1] for ln in maps if "libOpenCL" in ln and "/" in ln}
            for path in sorted(paths):
                if os.path.basename(path).startswith("libOpenCL"):
                    fn = ctypes.CDLL(path).clGetProgramInfo
                    fn.restype = ctypes.c_int32
                    fn.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_size_t,
                                   ctypes.c_void_p, ctypes.c_void_p]
                    break
        except (OSError, AttributeError):
            fn = False
        _cl_get_program_info = fn
    return _cl_get_program_info or None


def _program_binary(prg) -> bytes:
    """The binary of a program built for one device, fetched without holding the GIL."""
    import ctypes

    fn = _opencl_function()
    if fn is None:
        return prg.binaries[0]
    handle = ctypes.c_void_p(prg.int_ptr)
    count, size = ctypes.c_uint32(), ctypes.c_size_t()
    if (fn(handle, _CL_PROGRAM_NUM_DEVICES, ctypes.sizeof(count), ctypes.byref(count), None)
            or count.value != 1
            or fn(handle, _CL_PROGRAM_BINARY_SIZES, ctypes.sizeof(size), ctypes.byref(size), None)):
        return prg.binaries[0]
    if not size.value:
        return b""
    data = ctypes.create_string_buffer(size.value)
    pointers = (ctypes.c_void_p * 1)(ctypes.cast(data, ctypes.c_void_p))
    if fn(handle, _CL_PROGRAM_BINARIES, ctypes.sizeof(pointers), pointers, None):
        return prg.binaries[0]
    return data.raw


def _log_build(filename: str, options, how: str, seconds: float) -> None:
    """With ``CLTEX_BUILD_LOG`` naming a file, one tab-separated line per program build is
    appended to it: pid, seconds, "source" or "binary", file, options, and the pytest test
    that asked (``PYTEST_CURRENT_TEST``, which subprocesses inherit). For counting which
    programs a run or a test suite builds and where the build time goes."""
    path = os.environ.get("CLTEX_BUILD_LOG")
    if not path:
        return
    line = "\t".join([str(os.getpid()), f"{seconds:.3f}", how, filename, " ".join(options),
                      os.environ.get("PYTEST_CURRENT_TEST", "")]) + "\n"
    try:   # one write of one short line, O_APPEND: lines of concurrent writers stay whole
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line.encode())
        finally:
            os.close(fd)
    except OSError:
        pass


def _pocl_generic_workgroups(device) -> None:
    """On PoCL, ``POCL_WORK_GROUP_SPECIALIZATION=0`` unless the environment sets it: every
    launch then runs the generic work-group function that building the program's binary
    compiled, instead of compiling a specialised one per local size and offset at the first
    launch of each (see the module docstring). PoCL reads the variable at each launch, so
    setting it before this runtime's first launch is enough; ``=1`` in the environment
    restores PoCL's default."""
    try:
        platform = device.platform.name
    except Exception:       # pragma: no cover - a driver without the query
        return
    if "portable computing language" in platform.lower() or "pocl" in platform.lower():
        os.environ.setdefault("POCL_WORK_GROUP_SPECIALIZATION", "0")


class Prebuild:
    """The builds ``Runtime.prebuild`` started: ``wait()`` for them, ``cancel()`` those not
    yet started."""

    def __init__(self, futures):
        self.futures = futures

    def wait(self) -> None:
        for fut in self.futures:
            if not fut.cancelled():
                fut.result()

    def cancel(self) -> None:
        for fut in self.futures:
            fut.cancel()
