"""cltex: a texture-mapping engine whose per-pixel work runs as OpenCL kernels.

    >>> import cltex
    >>> img = cltex.noise_image(cltex.Noise(pattern="marble", octaves=6), 256)
    >>> img.shape
    (256, 256)
"""

from .errors import CltexError, DeviceError, InputError, KernelBuildError, WriteError
from .noise import Noise, band_limited_octaves, noise_at, noise_image
from .runtime import Runtime, default_runtime, list_devices

__version__ = "0.1.0"

__all__ = [
    "CltexError", "DeviceError", "InputError", "KernelBuildError", "WriteError",
    "Noise", "band_limited_octaves", "noise_at", "noise_image",
    "Runtime", "default_runtime", "list_devices",
]
