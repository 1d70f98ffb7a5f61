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

__all__ = ["BAKE_BYTES_PER_TEXEL", "Shared", "Stopped", "bake_job", "caster_key", "checkpoint",
           "high_key", "is_png", "jitter", "job_keys", "one_line", "reading", "renormalized_rgb",
           "sample_layouts", "stop_check", "write_texture"]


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
    return ("uv", _mesh_key(job), job.width, job.height, job.spec.margin, job.spec.margin_type)


def high_key(job: Job):
    s = job.spec
    return ("mesh", s.high, s.uv_projection, s.translate, s.rotate, s.scale)


def caster_key(job: Job):
    """The ray caster a job casts against: its transfer (high, cage, reach), or for an
    ``ao`` job without ``high`` the target mesh itself."""
    s = job.spec
    return ("caster", _mesh_key(job), s.high, s.cage, s.extrusion, s.max_ray_distance)


def job_keys(job: Job):
    """The keys of the shared values (meshes, uv G-buffer, ray caster) a job uses."""
    if not job.uses_mesh:
        return ()
    keys = (_mesh_key(job), _gbuffer_key(job))
    if job.spec.high:
        keys += (high_key(job),)
    if job.spec.high or job.spec.kind == "ao":
        keys += (caster_key(job),)
    return keys


def write_texture(path: Path, values, bits: int):
    from .imageio import write_image

    checkpoint()                          # an interrupted batch does not encode the file
    _make_folder(path)
    levels = isinstance(values, np.ndarray) and values.dtype.kind in "ui"  # PNG levels
    return write_image(path, values, bits=bits, levels=levels)


def _make_folder(path: Path) -> None:
    from .imageio import WriteError

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(f"{path.parent}: cannot create the output folder "
                         f"({exc.strerror or exc})") from None


def reading(key: str, read):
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
        mesh = shared.get(_mesh_key(job), lambda: reading("mesh", lambda: job_mesh(s)))
        layout = shared.get(_gbuffer_key(job), lambda: _layout(mesh, job, runtime))
        if layout.overlap_texels:
            notes.append(f"{layout.overlap_texels} texels covered by overlapping uv islands")
        checkpoint()
    if layout is not None and (s.high or s.kind == "ao"):
        from .bake_transfer_jobs import bake_transfer_job
        notes += bake_transfer_job(job, mesh, layout, runtime, shared)
    else:
        _BAKERS[s.kind](job, layout, runtime)
    return tuple(notes)


# peak bytes per texel of a mesh bake beyond its output: the layout's maps (9), the
# visibility scan's temporaries of a band, the band's G-buffer (spread over the image)
BAKE_BYTES_PER_TEXEL = 64


def _layout(mesh, job: Job, runtime, shift=(0.0, 0.0)):
    """The job's ``UVLayout``; ``shift`` (texels, x right, y down) samples every texel at
    its centre + shift: the mesh's uvs moved by (-shift_x / W, +shift_y / H)."""
    from dataclasses import replace

    from . import device
    from .raster_uv import uv_layout
    from .runtime import resolve

    w, h = job.width, job.height
    if mesh.uv is None:
        raise InputError(f"{mesh.name}: uv_gbuffer needs uvs (use mesh.with_uv first)")
    device.check_memory(resolve(runtime), "size", f"a {w} x {h} bake",
                        BAKE_BYTES_PER_TEXEL * w * h, 0)
    if shift != (0.0, 0.0):
        mesh = replace(mesh, uv=mesh.uv + np.array([-shift[0] / w, shift[1] / h]))
    return uv_layout(mesh, w, h, margin=job.spec.margin, margin_type=job.spec.margin_type)


def jitter(k: int, seed: int = 0) -> np.ndarray:
    """(k k, 2) sample offsets in texels from the texel centre, x right and y down: one
    uniformly random point in each cell of a k x k grid over the texel (stratified
    jitter, deterministic per ``seed``); k = 1: the centre."""
    if k <= 1:
        return np.zeros((1, 2))
    rng = np.random.default_rng(seed)
    a, b = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    cells = np.stack([a.reshape(-1), b.reshape(-1)], -1)
    return (cells + rng.random(cells.shape)) / k - 0.5


def sample_layouts(job: Job, layout, runtime):
    """The layouts of the job's samples: ``layout`` itself for one sample per texel, else
    one per ``jitter`` offset (made one at a time: a layout is about 9 bytes a texel)."""
    k = job.spec.supersample
    if k <= 1:
        yield layout, (0.0, 0.0)
        return
    for dx, dy in jitter(k):
        checkpoint()
        yield _layout(layout.mesh, job, runtime, (float(dx), float(dy))), (dx, dy)


def _unshifted(gb, shift, w, h):
    """A band G-buffer of a shifted layout with its uvs moved back to the mesh's own."""
    from dataclasses import replace

    if shift == (0.0, 0.0):
        return gb
    uv = gb.uv + np.array([shift[0] / w, -shift[1] / h], np.float32)
    return replace(gb, uv=uv)


def _banded(layout, runtime, channels: int, dtype, texture, *, halo: int = 0,
            png: bool = False, faces: bool = False):
    """The (H, W[, channels]) ``dtype`` texture of ``layout``, band by band: ``texture(gb)``
    of each band's G-buffer (``UVLayout.band``, ``halo`` more rows each side for texture
    functions that read neighbours: the bump kernel's fallback reads +-1 rows) cropped
    to the band's rows. ``png``: the bands are PNG levels, encoded as they come on a
    thread of their own (``imageio.PngStream``, returned in place of the array). ``faces``:
    ``texture(gb, faces, bary)`` also gets each texel's face and barycentrics. Checks for a
    stop between bands."""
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
        gb, ch = layout.band(lo, hi, footprint=faces, runtime=runtime)
        tex = (texture(gb, layout.faces(lo, hi), ch["bary"]) if faces
               else texture(gb))[r0 - lo:r1 - lo]
        if png:
            out.add(np.ascontiguousarray(tex))
        else:
            out[r0:r1] = tex
    return out


def _sampled(job: Job, layout, runtime, channels: int, value, encode, bits: int, *,
             halo: int = 0, unit: bool = False, faces: bool = False):
    """A mesh bake's texture: ``value(gb)`` (float32 per band G-buffer) encoded by
    ``encode`` (or None: kept as float32), band by band. With ``supersample`` k > 1 the
    mean of the k x k jittered samples (``jitter``), decoded normals (``unit``: values
    (c + 1) / 2 of unit vectors) renormalised before encoding."""
    png = encode is not None
    if job.spec.supersample <= 1:
        tex = (lambda *a: encode(value(*a))) if png else value
        return _banded(layout, runtime, channels, _png_dtype(bits) if png else np.float32,
                       tex, halo=halo, png=png, faces=faces)
    acc = None
    for lay, shift in sample_layouts(job, layout, runtime):
        v = _banded(lay, runtime, channels, np.float32,
                    lambda gb, *a: value(_unshifted(gb, shift, lay.width, lay.height), *a),
                    halo=halo, faces=faces)
        acc = v if acc is None else acc + v
    acc /= job.spec.supersample ** 2
    if unit:
        acc = renormalized_rgb(acc)
    return encode(acc) if png else acc


def renormalized_rgb(rgb) -> np.ndarray:
    """A mean of normal-map texels (c + 1) / 2 back to unit vectors c, as (c + 1) / 2
    float32: how k x k samples of a normal map combine (zero means stay (0.5, 0.5, 0.5))."""
    from .mikktspace import unit

    return (0.5 * (unit(2.0 * np.asarray(rgb, np.float64) - 1.0) + 1.0)).astype(np.float32)


def is_png(job: Job) -> bool:
    return job.outputs[0].suffix.lower() == ".png"


def _png_dtype(bits: int):
    return np.uint8 if bits == 8 else np.uint16


def _bake_albedo(job: Job, layout, runtime):
    s = job.spec
    image = reading("image", lambda: _read_image(s.image)) if job.source == "image" else None
    bits = s.bits or 8

    def value(gb):
        return albedo_texture(gb, source=job.source, color=s.color, colors=s.colors,
                              noise=s.noise, space=s.space, image=image, runtime=runtime)

    encode = (lambda v: encode_levels(v, bits, srgb=True, runtime=runtime)) \
        if is_png(job) else None
    write_texture(job.outputs[0], _sampled(job, layout, runtime, 3, value, encode, bits), bits)


def _bake_height(job: Job, layout, runtime):
    from .imageio import to_unorm

    s = job.spec
    bits = s.bits or 16

    def value(gb):
        return height_texture(gb, s.noise, space=s.space, runtime=runtime)

    encode = (lambda v: to_unorm(value_encoding(v, s.noise.pattern), bits)) \
        if is_png(job) else None
    write_texture(job.outputs[0], _sampled(job, layout, runtime, 1, value, encode, bits), bits)


def _bake_normal(job: Job, layout, runtime):
    s = job.spec
    bits = s.bits or 8
    if job.source == "noise":
        mesh = layout.mesh                  # the frames: the mesh's own uvs (unshifted)

        def value(gb, faces, bary):
            return normal_texture(gb, s.noise, strength=s.strength, space=s.space,
                                  green=s.green, mikk=(mesh, faces, bary), runtime=runtime)

        encode = (lambda v: encode_levels(v, bits, runtime=runtime)) if is_png(job) else None
        write_texture(job.outputs[0], _sampled(job, layout, runtime, 3, value, encode, bits,
                                               halo=1, unit=True, faces=True), bits)
    else:
        write_texture(job.outputs[0], _normal_from_image(job, runtime), bits)


def _bake_noise(job: Job, gb, runtime):
    from .render import noise_settings

    s = job.spec
    with device_lock(runtime):
        v = noise_image(noise_settings(s.noise), job.width, job.height, extent=s.extent,
                        runtime=runtime)
    write_texture(job.outputs[0], value_encoding(v, s.noise.pattern) if is_png(job) else v,
           s.bits or 16)


def _read_image(path):
    from .imageio import read_image

    return read_image(path)


def _normal_from_image(job: Job, runtime) -> np.ndarray:
    from .bump import load_height, normal_map, sample

    s = job.spec
    height = reading("image", lambda: load_height(s.image))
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

        scene = reading("scene", lambda: load_scene(s.scene)) if s.scene else default_scene()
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
