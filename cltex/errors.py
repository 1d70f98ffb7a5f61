"""The errors cltex raises on purpose.

Every one of them carries a one-line message that names what was wrong (the
argument, file or field) and what was expected; the CLI prints that line and
exits non-zero, without a traceback.
"""


class CltexError(Exception):
    """Base class: an error whose message is meant for the user as it is."""


class InputError(CltexError, ValueError):
    """Bad input at the API boundary: a shape, dtype, range or file that does not fit."""


class DeviceError(CltexError, RuntimeError):
    """No usable OpenCL platform or device, or a device that lacks a needed feature."""


class WriteError(CltexError, OSError):
    """An output file could not be written (no space, a file-size limit, a read-only or
    unwritable folder): the message names the file and the system's reason."""


class KernelBuildError(CltexError, RuntimeError):
    """An OpenCL program failed to build; the message names the .cl file, `log` holds the build log."""

    def __init__(self, message: str, log: str = ""):
        super().__init__(message)
        self.log = log
