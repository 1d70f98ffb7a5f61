"""One job of a batch (``cltex.bake``): ``bake_job`` computes its texture and writes its
files, one baker per kind; meshes and uv G-buffers that several jobs use are made once
(``Shared``).

A job can be told to stop (``stop_check``: the batch was interrupted): it checks at its
stages (``checkpoint``: after the mesh and G-buffer, before encoding a file) and
``imageio`` checks again before renaming a written file into place, so a job stopped
while it runs writes nothing. An error about a file the job reads names the job key
(``mesh: /m/x.obj: no such file``).
"""

from __future__ import annotations

import contextlib
import threading
from collections import Counter
from pathlib import Path

import numpy as np

from .bake_schema import Job
from .bake_textures import (albedo_texture, device_lock, encode_levels, height_texture,
                            job_mesh, normal_texture, value_encoding)
from .errors import CltexError, InputError
from .imageio import commit_check
from .noise import noise_image

__all__ = ["Shared", "Stopped", "bake_job", "checkpoint", "job_keys", "one_line", "stop_check"]


class Stopped(Exception):
    """Raised inside a job told to stop (``stop_check``) at its next stage or write."""


_STOP = threading.local()           # this thread's stop check (``stop_check``)


@contextlib.contextmanager
def stop_check(check):
    """Run the block (one job) with ``check``, a function that raises ``Stopped`` once the
    job must stop, called at the job's stages (``checkpoint``) and before each file it
    writes is renamed into place (``imageio.commit_check``)."""
    _STOP.check = check
    try:
        with commit_check(check):
            yield
    finally:
        _STOP.check = None


def checkpoint() -> None:
    """Between a job's stages: this thread's stop check, if any (``stop_check``)."""
    check = getattr(_STOP, "check", None)
    if check is not None:
        check()


def one_line(exc: BaseException) -> str:
    """The first line of an error's message; its type in front unless it is a cltex error."""
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    if isinstance(exc, CltexError):
        return msg or type(exc).__name__
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


class Shared:
    """Values (meshes, uv G-buffers) computed once and shared by the jobs that need them;
    dropped when the last such job is done. A failure is shared too (it is the same)."""

    def __init__(self, uses: Counter):
        self.uses = uses
        self.values: dict = {}
        self.keylocks: dict = {}
        self.lock = threading.Lock()

    def get(self, key, make):
        with self.lock:
            klock = self.keylocks.setdefault(key, threading.Lock())
        with klock:
            with self.lock:
                if key in self.values:
                    ok, value = self.values[key]
                    if ok:
                        return value
                    raise value
            try:
                value = make()
            except Exception as exc:
                with self.lock:
                    if self.uses[key] > 1:
                        self.values[key] = (False, exc)
                raise
            with self.lock:
                if self.uses[key] > 0:
                    self.values[key] = (True, value)
            return value

    def done(self, key):
        with self.lock:
            self.uses[key] -= 1
            if self.uses[key] <= 0:
                self.values.pop(key, None)
                self.keylocks.pop(key, None)


def _mesh_key(job: Job):
    s = job.spec
    return ("mesh", s.mesh, s.uv_projection, s.translate, s.rotate, s.scale)


def _gbuffer_key(job: Job):
    return ("uv", _mesh_key(job), job.width, job.height, job.spec.margin)


def job_keys(job: Job):
    """The keys of the shared values (mesh, uv G-buffer) a job uses."""
    return (_mesh_key(job), _gbuffer_key(job)) if job.uses_mesh else ()


def _write(path: Path, values, bits: int):
    from .imageio import write_image

    checkpoint()                          # an interrupted batch does not encode the file
    _make_folder(path)
    return write_image(path, values, bits=bits)


def _make_folder(path: Path) -> None:
    from .imageio import WriteError

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(f"{path.parent}: cannot create the output folder "
                         f"({exc.strerror or exc})") from None


def _reading(key: str, read):
    """``read()``, its input errors prefixed with the job key that named the file."""
    try:
        return read()
    except (InputError, OSError) as exc:
        raise InputError(f"{key}: {one_line(exc)}") from None


def bake_job(job: Job, *, runtime=None, shared: Shared | None = None) -> tuple:
    """Run one job and write its files; returns its notes (warnings). Raises on failure.
    ``shared`` holds the meshes and uv layouts (``raster_uv.UVLayout``) that several jobs
    of a batch use; mesh bakes run band by band over the layout (``_banded``)."""
    s = job.spec
    shared = shared or Shared(Counter(job_keys(job)))
    layout, notes = None, []
    if job.uses_mesh:
        mesh = shared.get(_mesh_key(job), lambda: _reading("mesh", lambda: job_mesh(s)))
        layout = shared.get(_gbuffer_key(job), lambda: _layout(mesh, job, runtime))
        if layout.overlap_texels:
            notes.append(f"{layout.overlap_texels} texels covered by overlapping uv islands")
        checkpoint()
    _BAKERS[s.kind](job, layout, runtime)
    return tuple(notes)


# peak bytes per texel of a mesh bake beyond its output: the layout's maps (9), the
# visibility scan's temporaries of a band, the band's G-buffer (spread over the image)
BAKE_BYTES_PER_TEXEL = 64


def _layout(mesh, job: Job, runtime):
    from . import device
    from .raster_uv import uv_layout
    from .runtime import resolve

    w, h = job.width, job.height
    if mesh.uv is None:
        raise InputError(f"{mesh.name}: uv_gbuffer needs uvs (use mesh.with_uv first)")
    device.check_memory(resolve(runtime), "size", f"a {w} x {h} bake",
                        BAKE_BYTES_PER_TEXEL * w * h, 0)
    return uv_layout(mesh, w, h, margin=job.spec.margin)


def _banded(layout, runtime, channels: int, dtype, texture, *, halo: int = 0,
            png: bool = False):
    """The (H, W[, channels]) ``dtype`` texture of ``layout``, band by band: ``texture(gb)``
    of each band's G-buffer (``UVLayout.band``, ``halo`` more rows each side for texture
    functions that read neighbours: the bump kernel's fallback reads +-1 rows) cropped
    to the band's rows. ``png``: the bands are PNG levels, encoded as they come on a
    thread of their own (``imageio.PngStream``, returned in place of the array). Checks
    for a stop between bands."""
    from .imageio import PngStream
    from .raster_uv import band_rows

    w, h = layout.width, layout.height
    if png:
        out = PngStream(w, h, channels, dtype)
    else:
        out = np.empty((h, w) + ((channels,) if channels > 1 else ()), dtype)
    step = band_rows(w)
    for r0 in range(0, h, step):
        checkpoint()
        r1 = min(h, r0 + step)
        lo, hi = max(0, r0 - halo), min(h, r1 + halo)
        tex = texture(layout.band(lo, hi, runtime=runtime)[0])[r0 - lo:r1 - lo]
        if png:
            out.add(np.ascontiguousarray(tex))
        else:
            out[r0:r1] = tex
    return out


def _is_png(job: Job) -> bool:
    return job.outputs[0].suffix.lower() == ".png"


def _png_dtype(bits: int):
    return np.uint8 if bits == 8 else np.uint16


def _bake_albedo(job: Job, layout, runtime):
    s = job.spec
    image = _reading("image", lambda: _read_image(s.image)) if job.source == "image" else None
    png, bits = _is_png(job), s.bits or 8

    def texture(gb):
        lin = albedo_texture(gb, source=job.source, color=s.color, colors=s.colors,
                             noise=s.noise, space=s.space, image=image, runtime=runtime)
        return encode_levels(lin, bits, srgb=True, runtime=runtime) if png else lin

    tex = _banded(layout, runtime, 3, _png_dtype(bits) if png else np.float32, texture,
                  png=png)
    _write(job.outputs[0], tex, bits if png else 8)


def _bake_height(job: Job, layout, runtime):
    from .imageio import to_unorm

    s = job.spec
    png, bits = _is_png(job), s.bits or 16

    def texture(gb):
        h = height_texture(gb, s.noise, space=s.space, runtime=runtime)
        return to_unorm(value_encoding(h, s.noise.pattern), bits) if png else h

    tex = _banded(layout, runtime, 1, _png_dtype(bits) if png else np.float32, texture,
                  png=png)
    _write(job.outputs[0], tex, bits)


def _bake_normal(job: Job, layout, runtime):
    s = job.spec
    png, bits = _is_png(job), s.bits or 8
    if job.source == "noise":
        def texture(gb):
            rgb = normal_texture(gb, s.noise, strength=s.strength, space=s.space,
                                 green=s.green, runtime=runtime)
            return encode_levels(rgb, bits, runtime=runtime) if png else rgb

        rgb = _banded(layout, runtime, 3, _png_dtype(bits) if png else np.float32,
                      texture, halo=1, png=png)
        _write(job.outputs[0], rgb, bits)
    else:
        _write(job.outputs[0], _normal_from_image(job, runtime), bits)


def _bake_noise(job: Job, gb, runtime):
    from .render import noise_settings

    s = job.spec
    with device_lock(runtime):
        v = noise_image(noise_settings(s.noise), job.width, job.height, extent=s.extent,
                        runtime=runtime)
    _write(job.outputs[0], value_encoding(v, s.noise.pattern) if _is_png(job) else v,
           s.bits or 16)


def _read_image(path):
    from .imageio import read_image

    return read_image(path)


def _normal_from_image(job: Job, runtime) -> np.ndarray:
    from .bump import load_height, normal_map, sample

    s = job.spec
    height = _reading("image", lambda: load_height(s.image))
    if job.width and (job.width, job.height) != (height.shape[1], height.shape[0]):
        u = (np.arange(job.width) + 0.5) / job.width
        v = 1 - (np.arange(job.height) + 0.5) / job.height
        uu, vv = np.meshgrid(u, v)
        height = sample(height, uu, vv, filter="bicubic", wrap=s.wrap).astype(np.float32)
    with device_lock(runtime):
        rgb = normal_map(height, scheme=s.scheme, strength=s.strength, wrap=s.wrap,
                         green=s.green, runtime=runtime)
    return np.ascontiguousarray(rgb)


def _bake_envmap(job: Job, gb, runtime):
    from . import envmap

    s = job.spec
    if s.env == "scene":
        from .render import capture_cube, prepare
        from .scene import default_scene, load_scene

        scene = _reading("scene", lambda: load_scene(s.scene)) if s.scene else default_scene()
        prep = prepare(scene)
        with device_lock(runtime):
            env = capture_cube(prep, s.center, job.width, runtime=runtime)
    else:
        env = envmap.procedural(s.env, job.width)
    checkpoint()
    for p in job.outputs:
        _make_folder(p)
    envmap.save(env, s.output, s.layout, bits=s.bits or 8)


_BAKERS = {"albedo": _bake_albedo, "height": _bake_height, "normal": _bake_normal,
           "noise": _bake_noise, "envmap": _bake_envmap}
