"""Shared fixtures: one OpenCL runtime for the whole session.

The device is the library's own choice, so the tests run where a user's code would:
``CLTEX_DEVICE`` (a name substring or "platform:device"), then ``PYOPENCL_CTX``, then the
first CPU device (PoCL on a plain machine). The chosen device is printed in pytest's header.
"""

import pytest

from cltex.runtime import default_runtime


def pytest_report_header(config):
    try:
        rt = default_runtime()
    except Exception as exc:  # no OpenCL at all: let the tests report it
        return f"cltex device: none ({exc})"
    fp64 = "fp64" if rt.fp64 else "no fp64"
    return f"cltex device: {rt.device.name.strip()} ({rt.device.platform.name.strip()}; {fp64})"


@pytest.fixture(scope="session")
def runtime():
    """The process-wide Runtime (the one ``runtime=None`` resolves to): programs built by
    one test are reused by the next."""
    return default_runtime()


@pytest.fixture(scope="session")
def fp64(runtime):
    """Skip unless the device has cl_khr_fp64 (the float64 kernel variant needs it)."""
    if not runtime.fp64:
        pytest.skip(f"{runtime.device.name.strip()} lacks cl_khr_fp64: no float64 kernel variant")
    return True
