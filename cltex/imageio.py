"""Reading and writing images and arrays, atomically, through Pillow and NumPy.

Formats by extension (every array read comes back as float32):
  .png        8- or 16-bit, gray (H, W) or RGB(A) (H, W, 3|4); values in [0, 1] are scaled
              to the bit depth on write and back to [0, 1] on read
  .tif/.tiff  written as float32, one channel (Pillow's mode "F"), values as they are;
              read: float TIFFs as stored, 8- and 16-bit ones scaled to [0, 1]
  .npy        float32, values as they are (any numeric array is read, as float32)
  .exr        OpenEXR, float32 gray/RGB(A), linear (the ``openexr`` package, extra ``hdr``)
  .hdr        Radiance RGBE, float32 RGB, linear (OpenCV, extra ``hdr``)
  .jpg/.jpeg  8-bit, read only for inputs (lossy: not offered as an output)

Writes go to a temporary file in the target's folder and are renamed into place, so an
interrupted or failed write (a full disk, a file-size limit, Ctrl-C) never leaves a
half-written file or destroys an older one; the temporary file is removed. The file gets
the mode a new file of the process gets, 0o666 & ~umask (not mkstemp's 0o600). A write
that fails for the system's reasons (``OSError``: no space, read-only folder, permission)
raises ``WriteError`` (a ``CltexError`` and an ``OSError``) naming the file. With
``CLTEX_FSYNC=1`` in the environment the file and then its folder are fsynced, so a power
loss cannot leave the new name pointing at unwritten data (slower: off by default).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
from pathlib import Path

import numpy as np

from . import checks
from .errors import CltexError, InputError, WriteError
from .imageio_png import PNG_COMPRESS_LEVEL, PngStream, png_bytes

__all__ = ["HDR_EXTRA", "PNG_COMPRESS_LEVEL", "PngStream", "READ_FORMATS", "WRITE_FORMATS",
           "WriteError", "atomic_write", "check_output", "commit_check", "file_mode", "read_image",
           "read_levels", "temporaries", "to_unorm", "write_image"]

WRITE_FORMATS = (".png", ".tif", ".tiff", ".npy", ".exr", ".hdr")
HDR_EXTRA = "pip install 'cltex[hdr]'"
READ_FORMATS = WRITE_FORMATS + (".jpg", ".jpeg")


def _suffix(path: Path, allowed) -> str:
    ext = path.suffix.lower()
    if ext not in allowed:
        raise InputError(f"{path}: unsupported file type {ext or '(none)'!r}; "
                         f"expected one of {', '.join(allowed)}")
    return ext


def _write_error(path: Path, exc: OSError) -> WriteError:
    err = WriteError(f"{path}: cannot write ({exc.strerror or exc})")
    err.errno = exc.errno                 # (a filename would change how str() reads)
    return err


def _import_umask() -> int:
    mask = os.umask(0o022)          # the only portable way to read it is to set it
    os.umask(mask)
    return mask


_UMASK = _import_umask()


def file_mode() -> int:
    """The mode a new file of this process gets, 0o666 & ~umask: the umask read from
    /proc/self/status where there is one (so a later ``os.umask`` counts), else the one
    the process had when this module was imported."""
    mask = _UMASK
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    mask = int(line.split()[1], 8)
                    break
    except (OSError, ValueError):
        pass
    return 0o666 & ~mask


_COMMIT = threading.local()


@contextlib.contextmanager
def commit_check(check):
    """Within the block, every ``atomic_write`` of this thread calls ``check()`` after its
    temporary file is written and before renaming it into place: ``check`` raises to
    abandon the write (the temporary is removed, an older file is kept). ``cltex.bake``
    uses it so that a job still running when the batch is interrupted writes nothing."""
    before = getattr(_COMMIT, "check", None)
    _COMMIT.check = check
    try:
        yield
    finally:
        _COMMIT.check = before


def _output_folder(path: Path) -> Path:
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        what = "is a file, not a folder" if folder.exists() else "does not exist"
        raise InputError(f"{path}: output folder {folder} {what}")
    return folder


def check_output(path) -> Path:
    """``path`` if ``write_image`` can be asked to write it (a known extension, an existing
    folder): the checks it makes before writing, for a command to make before it spends
    time computing what it will write."""
    path = Path(path)
    _suffix(path, WRITE_FORMATS)
    _output_folder(path)
    return path


def _temp_name(path: Path) -> tuple:
    return f".{path.name}.", ".tmp" + path.suffix


def temporaries(*paths) -> list:
    """The temporary files ``atomic_write`` has beside each of ``paths`` (left there by a
    writer that was killed before its rename), for a batch to sweep at its next start.
    Each folder is listed once, however many of the paths it holds."""
    by_folder: dict = {}
    for path in map(Path, paths):
        by_folder.setdefault(path.parent, []).append(_temp_name(path))
    found = []
    for folder, names in by_folder.items():
        try:
            with os.scandir(folder) as it:
                found += [folder / e.name for e in it
                          if any(e.name.startswith(p) and e.name.endswith(x) and
                                 len(e.name) > len(p) + len(x) - 1 for p, x in names)
                          and e.is_file()]
        except OSError:
            pass
    return sorted(found)


def atomic_write(path, write) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, give it the mode
    ``file_mode()``, then rename it onto ``path``. On any failure the temporary file is
    removed and ``path`` is as it was; an ``OSError`` becomes a ``WriteError``."""
    path = Path(path)
    folder = _output_folder(path)
    try:
        prefix, suffix = _temp_name(path)
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
    except OSError as exc:
        raise _write_error(path, exc) from None
    tmp = Path(tmp)
    try:
        os.close(fd)
        os.chmod(tmp, file_mode())
        write(tmp)
        durable = os.environ.get("CLTEX_FSYNC", "0") not in ("", "0")
        if durable:                       # the bytes on disk before the name points at them
            _fsync(tmp)
        check = getattr(_COMMIT, "check", None)
        if check is not None:
            check()
        os.replace(tmp, path)
        if durable:                       # and the rename itself (the folder's entry)
            _fsync(folder)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, CltexError):
            raise _write_error(path, exc) from None
        raise
    return path


def _fsync(path: Path) -> None:
    """Flush a file's (or a folder's) data to the disk (``CLTEX_FSYNC=1``: power-loss safe)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def to_unorm(values: np.ndarray, bits: int) -> np.ndarray:
    """[0, 1] floats to unsigned integers of ``bits`` bits, rounded to nearest, clipped."""
    top = (1 << bits) - 1
    dtype = np.uint8 if bits == 8 else np.uint16
    v = np.asarray(values)
    out = np.empty(v.shape, dtype)
    flat, dst = v.reshape(-1), out.reshape(-1)
    step = 1 << 18       # float64 temporaries of 2 MB at a time, not of the whole image
    for i in range(0, flat.size, step):
        dst[i:i + step] = np.clip(np.rint(np.asarray(flat[i:i + step], np.float64) * top), 0, top)
    return out


def write_image(path, values, *, bits: int = 8, levels: bool = False) -> Path:
    """Write (H, W) or (H, W, C) ``values`` to ``path`` (format from the extension).

    PNG takes values in [0, 1] (clipped) and ``bits`` 8 or 16; TIFF and NPY keep floats.
    ``values`` may be a ``PngStream`` (its rows all added), written as it encoded them.
    ``levels``: ``values`` are a PNG's stored integer levels already (uint8 for 8 bits,
    uint16 for 16; ``to_unorm``'s output), written as they are.
    """
    path = Path(path)
    ext = _suffix(path, WRITE_FORMATS)
    if isinstance(values, PngStream):
        if ext != ".png":
            raise InputError(f"{path}: a PngStream is written as PNG only")
        data = values.data()
        return atomic_write(path, lambda tmp: tmp.write_bytes(data))
    arr = np.asarray(values)
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] not in (1, 3, 4)):
        raise checks.fail(str(path), "an (H, W) or (H, W, 1|3|4) image", f"shape {arr.shape}")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if levels:
        if ext != ".png":
            raise InputError(f"{path}: integer levels are written as PNG only")
        want = np.uint8 if bits == 8 else np.uint16
        if arr.dtype != want:
            raise checks.fail("values", f"{np.dtype(want).name} levels for {bits} bits", f"dtype {arr.dtype}")
    if ext == ".npy":
        return atomic_write(path, lambda tmp: np.save(tmp, np.asarray(arr, np.float32)))
    if ext == ".exr":
        return atomic_write(path, lambda tmp: _write_exr(tmp, np.asarray(arr, np.float32), path))
    if ext == ".hdr":
        return atomic_write(path, lambda tmp: _write_hdr(tmp, np.asarray(arr, np.float32), path))
    if ext in (".tif", ".tiff"):
        from PIL import Image      # here, not above: 8-bit PNGs need no Pillow (28 ms to import)

        if arr.ndim != 2:
            raise InputError(f"{path}: float TIFF output takes one channel, got shape {arr.shape}")
        data = _pil_bytes(Image.fromarray(np.ascontiguousarray(arr, np.float32), mode="F"),
                          format="TIFF")
        return atomic_write(path, lambda tmp: tmp.write_bytes(data))
    if bits not in (8, 16):
        raise checks.fail("bits", "8 or 16", repr(bits))
    q = arr if levels else to_unorm(arr, bits)
    if bits == 8 or q.ndim == 3:
        # our encoder: 16-bit colour (Pillow writes 16-bit PNGs in gray only), and 8-bit
        # images, 2-3x faster than Pillow's at the same zlib level (imageio_png.png_bytes)
        data = png_bytes(q)
    else:                     # uint16 (H, W) -> I;16
        from PIL import Image

        data = _pil_bytes(Image.fromarray(q), format="PNG", compress_level=PNG_COMPRESS_LEVEL)
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def _pil_bytes(img, **options) -> bytes:
    """The file Pillow encodes, in memory: written to disk by Python, whose writes raise on
    a short write (Pillow's own file writer ignores one: a full disk gave a truncated
    TIFF and no error)."""
    import io

    buf = io.BytesIO()
    img.save(buf, **options)
    return buf.getvalue()


_NATIVE_LOCK = threading.Lock()


@contextlib.contextmanager
def _native_output_dropped():
    """Drop what a native library prints to stdout and stderr inside the block (OpenEXR
    prints warnings and errors of a damaged file before it raises, which would break the
    CLI's one-line errors): sys.stdout and file descriptors 1 and 2 point at /dev/null.
    Output of other threads in that moment is dropped too; the block is short."""
    import io
    import sys

    with _NATIVE_LOCK:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (AttributeError, ValueError, OSError):
                pass
        saved, null = [], os.open(os.devnull, os.O_WRONLY)
        try:
            for fd in (1, 2):
                try:
                    saved.append((fd, os.dup(fd)))
                    os.dup2(null, fd)
                except OSError:
                    pass
            with contextlib.redirect_stdout(io.StringIO()):
                yield
        finally:
            for fd, copy in saved:
                os.dup2(copy, fd)
                os.close(copy)
            os.close(null)


def _openexr(path):
    try:
        import OpenEXR
    except ImportError:
        raise InputError(f"{path}: OpenEXR files need the openexr package: {HDR_EXTRA}") from None
    return OpenEXR


def _cv2(path):
    try:
        import cv2
    except ImportError:
        raise InputError(f"{path}: Radiance .hdr files need OpenCV: {HDR_EXTRA}") from None
    return cv2


def _write_exr(tmp: Path, arr: np.ndarray, path: Path) -> None:
    """OpenEXR writes the file itself; the binding raises RuntimeError when a write fails
    (a full disk: "Failed to write pixel data ... File too large.")."""
    OpenEXR = _openexr(path)
    name = "Y" if arr.ndim == 2 else {3: "RGB", 4: "RGBA"}[arr.shape[2]]
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    try:
        with _native_output_dropped(), OpenEXR.File(header, {name: np.ascontiguousarray(arr)}) as f:
            f.write(str(tmp))
    except RuntimeError as exc:
        why = str(exc).strip().splitlines()[0].replace(f' "{tmp}"', "")
        raise WriteError(f"{path}: cannot write (OpenEXR: {why})") from None


def _write_hdr(tmp: Path, arr: np.ndarray, path: Path) -> None:
    """OpenCV writes the file itself (its in-memory encoder goes through a temporary file
    of its own) and reports a failed write only as False, logging it on stderr."""
    cv2 = _cv2(path)
    rgb = np.repeat(arr[..., None], 3, -1) if arr.ndim == 2 else arr[..., :3]
    with _native_output_dropped():
        ok = cv2.imwrite(str(tmp), np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise WriteError(f"{path}: cannot write (OpenCV could not write the Radiance .hdr file)")


def _read_exr(path: Path) -> np.ndarray:
    OpenEXR = _openexr(path)
    try:
        with _native_output_dropped(), OpenEXR.File(str(path)) as f:
            ch = {k: v.pixels for k, v in f.channels().items()}
    except Exception as exc:  # the binding raises plain RuntimeError/Exception on bad files
        raise InputError(f"{path}: not a readable OpenEXR file ({exc})") from None
    for name in ("RGBA", "RGB", "Y"):
        if name in ch:
            return np.asarray(ch[name], np.float32)
    if all(c in ch for c in "RGB"):
        return np.stack([ch[c] for c in "RGB"], -1).astype(np.float32)
    raise InputError(f"{path}: expected RGB, RGBA or Y channels, found {', '.join(sorted(ch))}")


def _read_hdr(path: Path) -> np.ndarray:
    cv2 = _cv2(path)
    with _native_output_dropped():                 # OpenCV logs a bad file on stderr
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: not a readable Radiance .hdr file")
    return np.ascontiguousarray(img[..., ::-1], np.float32)


def _check_readable(path: Path) -> str:
    ext = _suffix(path, READ_FORMATS)
    if not path.is_file():
        raise InputError(f"{path}: {'a folder, not a file' if path.is_dir() else 'file not found'}")
    return ext


def _pil_array(path: Path) -> tuple[np.ndarray, str]:
    """(the stored values, their Pillow mode) of an image Pillow reads; modes other than L,
    LA, RGB, RGBA and the 16-bit, 32-bit and float ones are converted to RGB(A)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            img.load()
            mode = img.mode
            arr = np.asarray(img)
            deep = img.format == "PNG" and mode in ("RGB", "RGBA") and _png_depth(path) == 16
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"{path}: not a readable image ({exc})") from None
    if deep:    # Pillow reads 16-bit colour PNGs as 8-bit: their levels through OpenCV
        try:
            import cv2
        except ImportError:
            raise InputError(f"{path}: 16-bit colour PNGs need OpenCV: {HDR_EXTRA}") from None
        with _native_output_dropped():
            bgr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if bgr is None or bgr.dtype != np.uint16 or bgr.ndim != 3:
            raise InputError(f"{path}: not a readable 16-bit PNG")
        return np.ascontiguousarray(bgr[..., [2, 1, 0, 3][:bgr.shape[2]]]), "I;16"
    if mode not in ("L", "LA", "RGB", "RGBA", "F", "I", "I;16", "I;16B", "I;16L"):
        mode = "RGBA" if "A" in mode else "RGB"
        with Image.open(path) as img:
            arr = np.asarray(img.convert(mode))
    return arr, mode


def _png_depth(path: Path) -> int:
    """The bit depth in a PNG's IHDR (byte 24 of the file)."""
    with open(path, "rb") as f:
        head = f.read(25)
    return head[24] if len(head) == 25 else 0


_LEVEL_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff")


def read_levels(path) -> tuple[np.ndarray, int] | None:
    """The stored integer levels of an 8- or 16-bit image (PNG, JPEG, TIFF) and their full
    scale, (uint8 array, 255) or (uint16 array, 65535), shaped as ``read_image`` returns
    (H, W[, C]): ``read_image`` gives exactly ``levels.astype(np.float32) / scale``. None
    for the other files (float TIFF, 32-bit integer images, NPY, EXR, HDR): read those with
    ``read_image``. For decoders that map each level through a table (an sRGB decode of a
    byte is one of 256 values) instead of one float pass per pixel. Same errors as
    ``read_image``."""
    path = Path(path)
    if _check_readable(path) not in _LEVEL_SUFFIXES:
        return None
    arr, mode = _pil_array(path)
    if mode.startswith("I;16"):
        levels, top = arr.astype(np.uint16, copy=False), 65535
    elif mode in ("F", "I"):
        return None
    else:
        levels, top = arr, 255
    if levels.ndim not in (2, 3):
        raise InputError(f"{path}: expected a 2D image, got an array of shape {levels.shape}")
    return levels, top


def read_image(path, *, gray: bool = False) -> np.ndarray:
    """Read an image or array as float32 (H, W) or (H, W, C): integer images (PNG, JPEG,
    8- and 16-bit TIFF) scaled to [0, 1] by their bit depth, float TIFF, NPY, EXR and HDR
    as stored (linear). ``gray=True`` returns (H, W), the Rec. 709 luma of the stored RGB
    values (a one- or two-channel image: its first channel). Finite values only."""
    path = Path(path)
    ext = _check_readable(path)
    if ext == ".exr":
        arr = _read_exr(path)
    elif ext == ".hdr":
        arr = _read_hdr(path)
    elif ext == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (ValueError, EOFError, OSError) as exc:    # EOFError: an empty file
            msg = str(exc).strip().splitlines()
            raise InputError(f"{path}: not a NumPy array file "
                             f"({msg[0] if msg else type(exc).__name__})") from None
        if arr.dtype.kind not in "fiu":
            raise InputError(f"{path}: expected a numeric array, got dtype {arr.dtype}")
        arr = arr.astype(np.float32)
    else:
        arr, mode = _pil_array(path)
        if mode in ("I;16", "I;16B", "I;16L", "I"):
            arr = arr.astype(np.float32) / (65535.0 if arr.max(initial=0) > 255 or mode.startswith("I;16") else 255.0)
        elif mode == "F":
            arr = arr.astype(np.float32)
        else:
            arr = arr.astype(np.float32) / 255.0
    if gray and arr.ndim == 3:
        rgb = arr[:, :, :3] if arr.shape[2] >= 3 else arr[:, :, :1]
        arr = rgb @ np.array([0.2126, 0.7152, 0.0722], np.float32) if rgb.shape[2] == 3 else rgb[:, :, 0]
    if arr.ndim not in (2, 3):
        raise InputError(f"{path}: expected a 2D image, got an array of shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{path}: contains NaN or infinite values")
    return np.ascontiguousarray(arr, np.float32)
