"""Batch texture baking (``cltex bake batch.toml``): albedo, height, normal, noise and
environment textures over meshes and resolutions, written atomically, failures collected.

Batch file (TOML). Every key has a default; ``[defaults]`` takes any job key and gives it
to every job that does not set it (a ``noise`` table there is merged key by key with the
job's). Relative paths (outputs, mesh files, images, scenes) are taken relative to the
batch file's folder; output folders are created. ``jobs[0]`` is the first ``[[jobs]]``.
A job that sets a key its kind does not read is an error (in ``[defaults]`` it is not).

    kind          "albedo" | "height" | "normal" | "noise" | "envmap"
    output        file to write ("" -> "<mesh>_<kind>_<W>x<H>.<ext>"; envmap layout
                  "faces" takes a template with "{face}": posx, negx, ... negz)
    size          N (N x N) or [W, H]; 0: the kind's default (1024 for mesh bakes, 512 for
                  noise, the image's size for a normal map from an image, 256 per cube face)
    bits          PNG bits per channel: 8 | 16; 0: 16 for height and noise, 8 otherwise
    mesh          a primitive (sphere, icosphere, torus, plane, box, cylinder: as in scene
                  files) or a mesh file; translate, rotate (degrees), scale place it as a
                  scene object is placed, so world-space noise matches the scene's render
    uv_projection uvs for a mesh file without them: spherical | box | cylindrical
    margin        texels of dilation past the uv islands (Blender's default 16)
    source        albedo: constant | noise | image; normal: noise | image;
                  "" picks image if ``image`` is set, else noise if ``noise`` is (albedo:
                  else constant; normal: noise)
    color         constant albedo, linear RGB
    colors        noise albedo: linear RGB pair mixed by the noise (as scene materials)
    noise         a noise table as in scene files: pattern, octaves, frequency, ...
    space         where the noise is evaluated: "position" (world, seamless) | "uv"
    image         albedo: an sRGB image sampled at uv; normal: a height image
    strength      normal: world units of displacement per unit of height
    green         normal: "opengl" (+Y = +v) | "directx"
    scheme, wrap  normal from an image: the difference scheme and edge handling
    extent        noise: domain units across the image (``noise_image``)
    env           envmap: "sky" | "room" (procedural) | "scene" (captured from ``center``)
    scene         envmap "scene": a scene file ("" the built-in default scene)
    center        envmap "scene": the capture point, world space
    layout        envmap: hcross | vcross | strip | vstrip | faces

What each kind writes (texels outside the islands and their margin: albedo 0, height 0,
normal (0.5, 0.5, 1)):

* albedo   A(p) in linear RGB: ``color``; mix(colors[0], colors[1], t) with t the noise at
           the texel's world position (the scene renderer's formula, ``render._albedo``:
           t = (N + 1) / 2 for fbm, N otherwise, clipped to [0, 1]); or the ``image``
           sampled bilinearly (repeat) at uv, filtered in sRGB as the shading kernel does.
           PNG: sRGB-encoded; .npy: linear float32 (H, W, 3).
* height   h = N(p) as it is (.tif/.npy float32); PNG stores t as for albedo (16-bit).
* normal   n' = Blinn's perturbed normal of the analytic noise height on the uv G-buffer
           (``bump.perturb_normals``, scheme "analytic"), expressed in the texel's tangent
           frame (``tangent_space``): c = (n'.T, n'.B, n'.N), RGB = (c + 1) / 2, OpenGL
           green; or ``bump.normal_map`` of a height image (resampled bicubic if ``size``).
* noise    ``noise.noise_image`` of the pattern (no mesh), stored as height is.
* envmap   ``envmap.procedural`` sky or room, or ``render.capture_cube`` of a scene at
           ``center``, saved by ``envmap.save`` (PNG sRGB, .npy linear).

Execution (``run_batch``): jobs run in a thread pool (``DEFAULT_WORKERS``: two workers
measured faster than one on the 2-core PoCL machine). Host work (meshes,
rasterising, resampling, PNG encoding) overlaps across workers; calls into the device
hold one lock per runtime, because cached kernel objects are shared and
``clSetKernelArg`` on one kernel from two threads races (PoCL spreads each kernel over
every core anyway). Meshes and uv G-buffers are shared by the jobs that need them and
dropped after the last one. A failing job is recorded and the others go on.
"""

from __future__ import annotations

import inspect
import math
import os
import sys
import threading
import time
import tomllib
import typing
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from .bump import DEFAULT_STRENGTH
from .envmap import FACE_NAMES
from .errors import CltexError, InputError
from .noise import noise_image
from .scene import PRIMITIVES, NoiseSpec, Vec3, _convert, _fail, _table

KINDS = ("albedo", "height", "normal", "noise", "envmap")
ALBEDO_SOURCES = ("constant", "noise", "image")
NORMAL_SOURCES = ("noise", "image")
SPACES = ("position", "uv")
ENVS = ("sky", "room", "scene")
ENV_LAYOUTS = ("hcross", "vcross", "strip", "vstrip", "faces")
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
# Measured on the 2-core machine (PoCL CPU device, warm kernels, other work running: load
# 2-3.7), 4 runs each, 1 vs 2 workers, median (best): examples/bake.toml 2.63 (2.38) vs
# 1.77 (1.71) s and, under heavier load, 1.90 (1.85) vs 2.04 (1.27) s; six mixed noise
# albedo / normal / noise jobs 3.84 (3.66) vs 3.01 (2.26) s; four host-only constant
# albedo jobs 4.74 (4.14) vs 2.90 (2.69) s. Two workers win when a core is free and are
# about even when the machine is busy, so they are the default.
DEFAULT_WORKERS = min(2, os.cpu_count() or 1)
MAX_WORKERS = 16
FLAT_NORMAL = (0.5, 0.5, 1.0)

_EXTS = {"albedo": (".png", ".npy"), "height": (".tif", ".tiff", ".npy", ".png"),
         "normal": (".png", ".npy"), "noise": (".png", ".tif", ".tiff", ".npy"),
         "envmap": (".png", ".npy")}
_DEFAULT_SIZE = {"albedo": 1024, "height": 1024, "normal": 1024, "noise": 512, "envmap": 256}


@dataclass(frozen=True)
class JobSpec:
    """One ``[[jobs]]`` table (the module docstring says what each key means)."""

    kind: str = "albedo"
    output: str = ""
    size: typing.Any = 0                       # int or [W, H]: checked by _size_of
    bits: int = 0
    mesh: str = "sphere"
    uv_projection: str = "spherical"
    translate: Vec3 = (0.0, 0.0, 0.0)
    rotate: Vec3 = (0.0, 0.0, 0.0)
    scale: typing.Union[float, Vec3] = 1.0
    margin: int = 16
    source: str = ""
    color: Vec3 = (0.8, 0.8, 0.8)
    colors: typing.Tuple[Vec3, Vec3] = ((0.2, 0.2, 0.2), (0.9, 0.9, 0.9))
    noise: NoiseSpec = NoiseSpec()
    space: str = "position"
    image: str = ""
    strength: float = DEFAULT_STRENGTH
    green: str = "opengl"
    scheme: str = "central"
    wrap: str = "repeat"
    extent: float = inspect.signature(noise_image).parameters["extent"].default
    env: str = "sky"
    scene: str = ""
    center: Vec3 = (0.0, 0.0, 0.75)
    layout: str = "hcross"


_COMMON = {"kind", "output", "size", "bits"}
_MESH = {"mesh", "uv_projection", "translate", "rotate", "scale", "margin"}
KEYS = {  # the keys each kind reads; a job that sets another one is an error
    "albedo": _COMMON | _MESH | {"source", "color", "colors", "noise", "space", "image"},
    "height": _COMMON | _MESH | {"noise", "space"},
    "normal": _COMMON | _MESH | {"source", "noise", "space", "image", "strength", "green",
                                 "scheme", "wrap"},
    "noise": _COMMON | {"noise", "extent"},
    "envmap": _COMMON | {"env", "scene", "center", "layout"},
}


@dataclass(frozen=True)
class Job:
    """A checked job: its spec (paths resolved), its texture size and its output files."""

    index: int
    spec: JobSpec
    width: int
    height: int
    outputs: tuple
    source: str = ""            # albedo / normal: the resolved source

    @property
    def name(self) -> str:
        return f"jobs[{self.index}]"

    @property
    def uses_mesh(self) -> bool:
        return self.spec.kind in ("albedo", "height") or (
            self.spec.kind == "normal" and self.source == "noise")

    def describe(self) -> str:
        s = self.spec
        what = {"albedo": f"albedo ({self.source}) of {_stem(s.mesh)}",
                "height": f"height of {_stem(s.mesh)}",
                "normal": (f"normal map of {_stem(s.mesh)}" if self.source == "noise"
                           else f"normal map of {_stem(s.image)}"),
                "noise": f"noise ({s.noise.pattern})",
                "envmap": f"envmap ({s.env}, {s.layout})"}[s.kind]
        size = (f"{self.width}x{self.height}" if self.width else "image size") \
            if s.kind != "envmap" else f"{self.width} per face"
        return f"{self.name} {what} {size} -> {s.output}"


@dataclass(frozen=True)
class Batch:
    source: str
    jobs: tuple


@dataclass(frozen=True)
class JobResult:
    """The outcome of one job. status: "ok", "failed", "skipped" (outputs existed) or
    "planned" (dry run); error: one line for a failure; notes: warnings (uv overlaps)."""

    job: Job
    status: str
    seconds: float = 0.0
    error: str = ""
    notes: tuple = ()

    def line(self) -> str:
        extra = f": {self.error}" if self.error else ""
        note = "".join(f" [{n}]" for n in self.notes)
        secs = f" ({self.seconds:.2f} s)" if self.status in ("ok", "failed") else ""
        return f"{self.status:7s} {self.job.describe()}{secs}{extra}{note}"


@dataclass(frozen=True)
class BatchReport:
    """What ``run_batch`` did.

    source  : str                the batch file
    results : tuple[JobResult]   one per job, in file order
    workers : int                threads used (0 for a dry run)
    seconds : float              wall time of the whole batch
    """

    source: str
    results: tuple
    workers: int
    seconds: float

    def _with(self, status):
        return tuple(r for r in self.results if r.status == status)

    @property
    def ok(self) -> tuple:
        return self._with("ok")

    @property
    def failed(self) -> tuple:
        return self._with("failed")

    @property
    def skipped(self) -> tuple:
        return self._with("skipped")

    @property
    def planned(self) -> tuple:
        return self._with("planned")

    @property
    def exit_code(self) -> int:
        """0 when no job failed, 1 otherwise (the CLI's exit status)."""
        return 1 if self.failed else 0

    def failure_lines(self) -> list:
        """One line per failed job: ``jobs[i] <what> -> <output>: <error>``."""
        return [f"{r.job.describe()}: {r.error}" for r in self.failed]

    def summary(self) -> str:
        if self.planned:
            return (f"{self.source}: {len(self.planned)} jobs planned, {len(self.skipped)} "
                    f"would be skipped (dry run: nothing written)")
        return (f"{self.source}: {len(self.ok)} baked, {len(self.skipped)} skipped, "
                f"{len(self.failed)} failed in {self.seconds:.2f} s ({self.workers} "
                f"worker{'s' if self.workers != 1 else ''})")

    def format(self) -> str:
        """The text the CLI prints: a dry run lists every job; a run lists its failures."""
        if self.workers == 0:                      # a dry run
            body = [r.line() for r in self.results]
        else:
            body = [f"failed: {line}" for line in self.failure_lines()]
        return "\n".join(body + [self.summary()])


# --- reading a batch file -----------------------------------------------------------

_HINTS = None


def _hints():
    global _HINTS
    if _HINTS is None:
        _HINTS = typing.get_type_hints(JobSpec)
    return _HINTS


def _size_of(src, path, value):
    """``size``: a whole number N or [W, H] -> (W, H); (0, 0) is the kind's default."""
    def whole(p, v):
        if isinstance(v, bool) or not isinstance(v, int):
            _fail(src, p, f"expected a whole number of texels, got {v!r}")
        return v

    if isinstance(value, list):
        if len(value) != 2:
            _fail(src, path, f"expected N or [width, height], got {len(value)} values")
        w, h = (whole(f"{path}[{k}]", v) for k, v in enumerate(value))
        if not (1 <= w <= 16384 and 1 <= h <= 16384):
            _fail(src, path, f"expected 1..16384 texels per side, got {w} x {h}")
        return w, h
    if isinstance(value, bool) or not isinstance(value, int):
        _fail(src, path, f"expected N or [width, height] in texels, got {value!r}")
    if not 0 <= value <= 16384:
        _fail(src, path, f"expected 1..16384 texels (0: the kind's default), got {value}")
    return value, value


def _read_table(src, path, data) -> dict:
    """A [defaults] or [[jobs]] table: key -> converted value (types checked)."""
    if not isinstance(data, dict):
        _fail(src, path, f"expected a table, got {data!r}")
    known = {f.name for f in fields(JobSpec)}
    out = {}
    for key, value in data.items():
        where = f"{path}.{key}"
        if key not in known:
            _fail(src, where, f"unknown key; expected one of {', '.join(sorted(known))}")
        if key == "size":
            _size_of(src, where, value)
            out[key] = value
        elif key == "noise":
            if not isinstance(value, dict):
                _fail(src, where, f"expected a table, got {value!r}")
            out[key] = dict(value)
            _table(src, where, NoiseSpec, value)      # types and keys checked here
        else:
            out[key] = _convert(src, where, _hints()[key], value)
    return out


def load_batch(path) -> Batch:
    """Read and check a batch file: every job's keys, types, values and output paths.

    Files the jobs read (meshes, images, scenes) are not opened here: a missing one fails
    that job when it runs, not the batch. Errors are ``InputError`` naming the file, the
    key path (``jobs[3].size``) and what was expected."""
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise InputError(f"{path}: batch file not found")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    for key in data:
        if key not in ("defaults", "jobs"):
            _fail(src, key, "unknown key; expected [defaults] or [[jobs]]")
    defaults = _read_table(src, "defaults", data.get("defaults", {}))
    tables = data.get("jobs", [])
    if not isinstance(tables, list) or not tables:
        _fail(src, "jobs", "expected one or more [[jobs]] tables")
    folder = path.parent
    jobs, seen = [], {}
    for i, table in enumerate(tables):
        given = _read_table(src, f"jobs[{i}]", table)
        job = _check_job(src, folder, i, defaults, given)
        for out in job.outputs:
            key = os.path.normcase(os.path.abspath(out))
            if key in seen:
                _fail(src, f"jobs[{i}].output", f"writes {out}, as jobs[{seen[key]}] does")
            seen[key] = i
        jobs.append(job)
    return Batch(src, tuple(jobs))


def _check_job(src, folder: Path, i: int, defaults: dict, given: dict) -> Job:
    from . import bump

    where = lambda key: f"defaults.{key}" if key in defaults and key not in given \
        else f"jobs[{i}].{key}"
    merged = {**defaults, **given}
    if "noise" in defaults and "noise" in given:
        merged["noise"] = {**defaults["noise"], **given["noise"]}
    kind = merged.get("kind", JobSpec.kind)
    if kind not in KINDS:
        _fail(src, where("kind"), f"expected one of {', '.join(KINDS)}, got {kind!r}")
    for key in given:
        if key not in KEYS[kind]:
            _fail(src, f"jobs[{i}].{key}", f"not used by kind {kind!r} (its keys: "
                                          f"{', '.join(sorted(KEYS[kind]))})")
    values = {k: v for k, v in merged.items() if k in KEYS[kind]}
    if "noise" in values:
        values["noise"] = _table(src, where("noise"), NoiseSpec, values["noise"])
    size = values.pop("size", 0)
    spec = JobSpec(**values)
    w, h = _size_of(src, where("size"), size)

    def choice(key, allowed):
        value = getattr(spec, key)
        if value not in allowed:
            _fail(src, where(key), f"expected one of {', '.join(allowed)}, got {value!r}")

    def fix(p: str) -> str:
        return str(folder / p) if p and not Path(p).is_absolute() else p

    if spec.bits not in (0, 8, 16):
        _fail(src, where("bits"), f"expected 8 or 16 (0: the kind's default), got {spec.bits}")
    try:                                          # the noise settings, checked by Noise itself
        _noise(spec.noise)
    except InputError as exc:
        msg = str(exc)
        known = msg.split(":")[0] in {f.name for f in fields(NoiseSpec)}
        raise InputError(f"{src}: {where('noise')}{'.' if known else ': '}{msg}") from None
    source = ""
    if kind in ("albedo", "height", "normal"):
        if spec.mesh not in PRIMITIVES and not spec.mesh.lower().endswith(MESH_SUFFIXES):
            _fail(src, where("mesh"), f"expected a primitive ({', '.join(PRIMITIVES)}) or a "
                                      f"mesh file ({', '.join(MESH_SUFFIXES)}), got {spec.mesh!r}")
        choice("uv_projection", ("spherical", "box", "cylindrical"))
        choice("space", SPACES)
        if spec.margin < 0 or spec.margin > 4096:
            _fail(src, where("margin"), f"expected 0..4096 texels, got {spec.margin}")
        if spec.mesh not in PRIMITIVES:
            spec = replace(spec, mesh=fix(spec.mesh))
        if np.any(np.asarray(spec.scale, np.float64) == 0):
            _fail(src, where("scale"), f"expected non-zero scale factors, got {spec.scale!r}")
    if kind in ("albedo", "normal"):
        allowed = ALBEDO_SOURCES if kind == "albedo" else NORMAL_SOURCES
        source = spec.source or ("image" if spec.image else
                                 "noise" if "noise" in merged or kind == "normal" else "constant")
        if source not in allowed:
            _fail(src, where("source"), f"expected one of {', '.join(allowed)}, got {source!r}")
        if source == "image" and not spec.image:
            _fail(src, where("image"), f"source \"image\" needs an image file")
        spec = replace(spec, image=fix(spec.image))
    if kind == "albedo":
        named = [(where("color"), spec.color)] + [(f"{where('colors')}[{j}]", c)
                                                  for j, c in enumerate(spec.colors)]
        for key, c in named:
            if min(c) < 0:
                _fail(src, key, f"expected linear RGB >= 0, got {list(c)}")
    if kind == "normal":
        choice("green", bump.GREENS)
        choice("scheme", bump.SCHEMES[:-1])
        choice("wrap", bump.WRAPS)
        if not math.isfinite(spec.strength):
            _fail(src, where("strength"), f"expected a finite number, got {spec.strength}")
    if kind == "noise" and not spec.extent > 0:
        _fail(src, where("extent"), f"expected a positive size, got {spec.extent}")
    if kind == "envmap":
        choice("env", ENVS)
        choice("layout", ENV_LAYOUTS)
        if isinstance(size, list):
            _fail(src, where("size"), f"expected one cube face size N, got {size!r}")
        if w and not 4 <= w <= 4096:
            _fail(src, where("size"), f"expected 4..4096 texels per face, got {w}")
        spec = replace(spec, scene=fix(spec.scene))
    if not w:
        w = h = 0 if kind == "normal" and source == "image" else _DEFAULT_SIZE[kind]
    out = spec.output or _default_output(spec, kind, source, w, h)
    ext = Path(out).suffix.lower()
    if ext not in _EXTS[kind]:
        _fail(src, where("output"), f"expected a {' / '.join(_EXTS[kind])} file for kind "
                                    f"{kind!r}, got {out!r}")
    if kind == "envmap" and (spec.layout == "faces") != ("{face}" in out):
        _fail(src, where("output" if spec.output else "layout"),
              "layout \"faces\" needs an output template with {face}, other layouts one file"
              if spec.layout == "faces" else f"a {{face}} template needs layout \"faces\", got {out!r}")
    out = fix(out)
    outputs = tuple(Path(out.replace("{face}", f)) for f in FACE_NAMES) if "{face}" in out \
        else (Path(out),)
    return Job(i, replace(spec, output=out), w, h, outputs, source)


def _stem(path: str) -> str:
    return Path(path).stem if path else "default"


def _default_output(spec: JobSpec, kind: str, source: str, w: int, h: int) -> str:
    ext = ".tif" if kind == "height" else ".png"
    if kind == "noise":
        return f"noise_{spec.noise.pattern}_{w}x{h}{ext}"
    if kind == "envmap":
        name = _stem(spec.scene) if spec.env == "scene" else spec.env
        face = "_{face}" if spec.layout == "faces" else ""
        return f"env_{name}_{w}{face}{ext}"
    base = _stem(spec.image) if kind == "normal" and source == "image" else _stem(spec.mesh)
    return f"{base}_{kind}{f'_{w}x{h}' if w else ''}{ext}"


def _noise(spec: NoiseSpec):
    from .render import _noise as scene_noise

    return scene_noise(spec)


# --- texture functions (arrays in, arrays out) -----------------------------------------

def job_mesh(spec: JobSpec):
    """The job's mesh, placed in world space as a scene object with the same keys."""
    from . import mesh as meshes
    from .render import object_mesh, transform_matrix
    from .scene import ObjectSpec

    obj = ObjectSpec(mesh=spec.mesh, translate=spec.translate, rotate=spec.rotate,
                     scale=spec.scale)
    if spec.mesh in PRIMITIVES:
        return object_mesh(obj)
    return meshes.load_mesh(spec.mesh, spec.uv_projection).transformed(transform_matrix(obj))


def _points(gbuffer, hit, space):
    return gbuffer.position[hit] if space == "position" else gbuffer.uv[hit]


def albedo_texture(gbuffer, *, source="constant", color=(0.8, 0.8, 0.8),
                   colors=((0.2, 0.2, 0.2), (0.9, 0.9, 0.9)), noise=None, space="position",
                   image=None, runtime=None) -> np.ndarray:
    """Linear RGB albedo per texel of a uv G-buffer: (H, W, 3) float32, 0 where mask is 0.

    source "constant": ``color``; "noise": ``render._albedo`` of a material with
    ``albedo_noise=noise`` (a ``scene.NoiseSpec``) and ``albedo_colors=colors``, at the
    world position (``space="position"``) or at uv; "image": ``image`` ((h, w[, C]) sRGB
    values in [0, 1]) sampled bilinearly with repeat at the texel's uv, filtered in sRGB
    and then decoded (as the shading kernel samples an sRGB texture)."""
    from .bump import sample
    from .render import _albedo
    from .runtime import resolve
    from .scene import MaterialSpec
    from .shade import srgb_decode

    hit = gbuffer.mask > 0.5
    out = np.zeros(gbuffer.shape + (3,), np.float32)
    if not hit.any():
        return out
    if source == "constant":
        out[hit] = np.asarray(color, np.float32)
    elif source == "noise":
        mat = MaterialSpec(albedo_noise=noise if noise is not None else NoiseSpec(),
                           albedo_colors=tuple(tuple(c) for c in colors))
        pts = _points(gbuffer, hit, space)
        with device_lock(runtime):
            out[hit] = _albedo(mat, pts, resolve(runtime))
    elif source == "image":
        img = np.asarray(image, np.float32)
        img = img[..., None] if img.ndim == 2 else img[..., :3]
        uv = gbuffer.uv[hit].astype(np.float64)
        rgb = np.stack([sample(img[..., min(c, img.shape[2] - 1)], uv[:, 0], uv[:, 1])
                        for c in range(3)], -1)
        out[hit] = srgb_decode(rgb)
    else:
        raise InputError(f"source: expected one of {', '.join(ALBEDO_SOURCES)}, got {source!r}")
    return out


def height_texture(gbuffer, noise=None, *, space="position", runtime=None) -> np.ndarray:
    """The noise value h = N(p) per texel of a uv G-buffer: (H, W) float32, 0 off the mask.
    ``noise``: a ``scene.NoiseSpec``; p the world position or the uv (``space``)."""
    from .noise import noise_at
    from .runtime import resolve

    hit = gbuffer.mask > 0.5
    out = np.zeros(gbuffer.shape, np.float32)
    if hit.any():
        with device_lock(runtime):
            out[hit] = noise_at(_points(gbuffer, hit, space), _noise(noise or NoiseSpec()),
                                runtime=resolve(runtime))
    return out


def tangent_frame(gbuffer):
    """Per texel the orthonormal frame (T, B, N), each (H, W, 3) float64:
    T = normalize(p_u - (p_u . N) N), B = sigma N x T with sigma = sign((p_u x p_v) . N)
    (-1 on mirrored uv islands), so B points along p_v. Where p_u vanishes T is any unit
    vector perpendicular to N."""
    N = np.asarray(gbuffer.normal, np.float64)
    pu = np.asarray(gbuffer.p_u, np.float64)
    pv = np.asarray(gbuffer.p_v, np.float64)
    T = pu - np.sum(pu * N, -1, keepdims=True) * N
    ln = np.linalg.norm(T, axis=-1, keepdims=True)
    alt = np.where(np.abs(N[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    alt = alt - np.sum(alt * N, -1, keepdims=True) * N
    alt /= np.maximum(np.linalg.norm(alt, axis=-1, keepdims=True), 1e-300)
    T = np.where(ln > 1e-12, T / np.maximum(ln, 1e-300), alt)
    sigma = np.where(np.sum(np.cross(pu, pv) * N, -1, keepdims=True) < 0, -1.0, 1.0)
    B = sigma * np.cross(N, T)
    return T, B, N


def tangent_space(gbuffer, normals, *, green: str = "opengl") -> np.ndarray:
    """World-space unit ``normals`` (H, W, 3) to tangent space on ``gbuffer``'s frame
    (``tangent_frame``): c = (n.T, s n.B, n.N), s = 1 for OpenGL green, -1 for DirectX.
    Inverse: ``from_tangent_space``. (H, W, 3) float64 in [-1, 1]."""
    T, B, N = tangent_frame(gbuffer)
    n = np.asarray(normals, np.float64)
    s = -1.0 if green == "directx" else 1.0
    return np.stack([np.sum(n * T, -1), s * np.sum(n * B, -1), np.sum(n * N, -1)], -1)


def from_tangent_space(gbuffer, tangent, *, green: str = "opengl") -> np.ndarray:
    """Tangent-space vectors (H, W, 3) (e.g. 2 RGB - 1 of a normal map) back to world space
    on ``gbuffer``'s frame, normalised: the inverse of ``tangent_space``."""
    T, B, N = tangent_frame(gbuffer)
    c = np.asarray(tangent, np.float64)
    s = -1.0 if green == "directx" else 1.0
    n = c[..., :1] * T + s * c[..., 1:2] * B + c[..., 2:3] * N
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)


def normal_texture(gbuffer, noise=None, *, strength: float = 0.01, space="position",
                   green: str = "opengl", runtime=None) -> np.ndarray:
    """Tangent-space normal map of a noise height over a uv G-buffer: (H, W, 3) float32 RGB
    in [0, 1], (0.5, 0.5, 1) off the mask. n' = ``bump.perturb_normals`` with
    ``NoiseHeight(noise, space)`` (analytic derivatives, strength in world units per unit of
    height), RGB = (``tangent_space``(n') + 1) / 2."""
    from .bump import NoiseHeight, perturb_normals
    from .runtime import resolve

    hit = gbuffer.mask > 0.5
    out = np.broadcast_to(np.asarray(FLAT_NORMAL, np.float32), gbuffer.shape + (3,)).copy()
    if not hit.any():
        return out
    height = NoiseHeight(_noise(noise or NoiseSpec()), space=space)
    with device_lock(runtime):
        n = perturb_normals(gbuffer, height, strength=strength, scheme="analytic",
                            runtime=resolve(runtime))
    c = tangent_space(gbuffer, n, green=green)
    out[hit] = (0.5 * (c[hit] + 1.0)).astype(np.float32)
    return out


def value_encoding(values, pattern: str) -> np.ndarray:
    """A noise value as stored in a PNG: t = (v + 1) / 2 for fbm (range (-1, 1)), v for the
    other patterns (in [0, 1]), clipped to [0, 1] (``render._albedo``'s t)."""
    v = np.asarray(values, np.float64)
    return np.clip((v + 1) / 2 if pattern == "fbm" else v, 0, 1)


# --- running jobs ------------------------------------------------------------------

_LOCKS: dict = {}
_LOCKS_GUARD = threading.Lock()


def device_lock(runtime=None) -> threading.RLock:
    """The lock that serialises device calls of the bake workers on one runtime (kernel
    objects are cached and shared: two threads setting arguments of one kernel race)."""
    from .runtime import resolve

    rt = resolve(runtime)
    with _LOCKS_GUARD:
        lock = _LOCKS.get(id(rt))
        if lock is None or lock[0]() is not rt:
            import weakref
            lock = _LOCKS[id(rt)] = (weakref.ref(rt), threading.RLock())
        return lock[1]


class _Shared:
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


def _keys(job: Job):
    return (_mesh_key(job), _gbuffer_key(job)) if job.uses_mesh else ()


def _write(path: Path, values, bits: int):
    from .imageio import write_image

    path.parent.mkdir(parents=True, exist_ok=True)
    return write_image(path, values, bits=bits)


def bake_job(job: Job, *, runtime=None, shared: _Shared | None = None) -> tuple:
    """Run one job and write its files; returns its notes (warnings). Raises on failure."""
    from .raster import uv_gbuffer

    s = job.spec
    shared = shared or _Shared(Counter(_keys(job)))
    out = job.outputs[0]
    png = out.suffix.lower() == ".png"
    notes = []
    if job.uses_mesh:
        mesh = shared.get(_mesh_key(job), lambda: job_mesh(s))
        gb, hits = shared.get(_gbuffer_key(job),
                              lambda: uv_gbuffer(mesh, job.width, job.height, margin=s.margin))
        if hits.overlap_texels:
            notes.append(f"{hits.overlap_texels} texels covered by overlapping uv islands")
    if s.kind == "albedo":
        image = _read_image(s.image) if job.source == "image" else None
        lin = albedo_texture(gb, source=job.source, color=s.color, colors=s.colors,
                             noise=s.noise, space=s.space, image=image, runtime=runtime)
        if png:
            from .shade import srgb_encode
            _write(out, srgb_encode(lin), s.bits or 8)
        else:
            _write(out, lin, 8)
    elif s.kind == "height":
        h = height_texture(gb, s.noise, space=s.space, runtime=runtime)
        _write(out, value_encoding(h, s.noise.pattern) if png else h, s.bits or 16)
    elif s.kind == "normal":
        if job.source == "noise":
            rgb = normal_texture(gb, s.noise, strength=s.strength, space=s.space,
                                 green=s.green, runtime=runtime)
        else:
            rgb = _normal_from_image(job, runtime)
        _write(out, rgb, s.bits or 8)
    elif s.kind == "noise":
        with device_lock(runtime):
            v = noise_image(_noise(s.noise), job.width, job.height, extent=s.extent,
                            runtime=runtime)
        _write(out, value_encoding(v, s.noise.pattern) if png else v, s.bits or 16)
    elif s.kind == "envmap":
        _bake_envmap(job, runtime)
    return tuple(notes)


def _read_image(path):
    from .imageio import read_image

    return read_image(path)


def _normal_from_image(job: Job, runtime) -> np.ndarray:
    from .bump import load_height, normal_map, sample

    s = job.spec
    height = load_height(s.image)
    if job.width and (job.width, job.height) != (height.shape[1], height.shape[0]):
        u = (np.arange(job.width) + 0.5) / job.width
        v = 1 - (np.arange(job.height) + 0.5) / job.height
        uu, vv = np.meshgrid(u, v)
        height = sample(height, uu, vv, filter="bicubic", wrap=s.wrap).astype(np.float32)
    with device_lock(runtime):
        rgb = normal_map(height, scheme=s.scheme, strength=s.strength, wrap=s.wrap,
                         green=s.green, runtime=runtime)
    return np.ascontiguousarray(rgb)


def _bake_envmap(job: Job, runtime):
    from . import envmap

    s = job.spec
    if s.env == "scene":
        from .render import capture_cube, prepare
        from .scene import default_scene, load_scene

        scene = load_scene(s.scene) if s.scene else default_scene()
        prep = prepare(scene)
        with device_lock(runtime):
            env = capture_cube(prep, s.center, job.width, runtime=runtime)
    else:
        env = envmap.procedural(s.env, job.width)
    for p in job.outputs:
        p.parent.mkdir(parents=True, exist_ok=True)
    envmap.save(env, s.output, s.layout, bits=s.bits or 8)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    if isinstance(exc, CltexError):
        return msg or type(exc).__name__
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


class _Progress:
    """tqdm when it is installed, else one line per finished job on stderr."""

    def __init__(self, total: int, enabled: bool):
        self.enabled, self.total, self.done = enabled, total, 0
        self.bar = None
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(total=total, unit="job", file=sys.stderr, desc="cltex bake")

    def update(self, result: JobResult):
        self.done += 1
        if not self.enabled:
            return
        if self.bar is not None:
            if result.status == "failed" or result.notes:
                self.bar.write(result.line(), file=sys.stderr)
            self.bar.update(1)
        else:
            print(f"cltex bake: [{self.done}/{self.total}] {result.line()}", file=sys.stderr,
                  flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def run_jobs(batch: Batch, *, skip_existing: bool = False, dry_run: bool = False,
             jobs: int | None = None, progress: bool = True, runtime=None) -> BatchReport:
    """Run a loaded batch (see ``run_batch``)."""
    start = time.perf_counter()
    workers = DEFAULT_WORKERS if jobs is None else jobs
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
        raise InputError(f"jobs: expected a worker count 1..{MAX_WORKERS}, got {jobs!r}")
    results: dict = {}
    todo = []
    for job in batch.jobs:
        if skip_existing and all(p.is_file() for p in job.outputs):
            results[job.index] = JobResult(job, "skipped")
        elif dry_run:
            results[job.index] = JobResult(job, "planned")
        else:
            todo.append(job)
    if dry_run:
        return BatchReport(batch.source, tuple(results[j.index] for j in batch.jobs), 0,
                           time.perf_counter() - start)
    shared = _Shared(Counter(k for job in todo for k in _keys(job)))
    bar = _Progress(len(batch.jobs), progress)
    for r in results.values():
        bar.update(r)
    workers = max(1, min(workers, len(todo)))

    def run(job: Job) -> JobResult:
        t0 = time.perf_counter()
        try:
            notes = bake_job(job, runtime=runtime, shared=shared)
            return JobResult(job, "ok", time.perf_counter() - t0, notes=notes)
        except Exception as exc:                  # one job's failure never stops the batch
            return JobResult(job, "failed", time.perf_counter() - t0, _one_line(exc))
        finally:
            for key in _keys(job):
                shared.done(key)

    try:
        if workers == 1:
            for job in todo:
                r = run(job)
                results[job.index] = r
                bar.update(r)
        else:
            with ThreadPoolExecutor(workers, thread_name_prefix="cltex-bake") as pool:
                futures = [pool.submit(run, job) for job in todo]
                try:
                    for fut in as_completed(futures):
                        r = fut.result()
                        results[r.job.index] = r
                        bar.update(r)
                except BaseException:
                    for fut in futures:
                        fut.cancel()
                    raise
    finally:
        bar.close()
    return BatchReport(batch.source, tuple(results[j.index] for j in batch.jobs), workers,
                       time.perf_counter() - start)


def run_batch(path, *, skip_existing: bool = False, dry_run: bool = False,
              jobs: int | None = None, progress: bool = True, runtime=None) -> BatchReport:
    """Bake every job of the batch file at ``path``.

    skip_existing : bool   skip a job whose output files all exist (resume a batch)
    dry_run : bool         check the file and list the jobs; nothing is computed or written
    jobs : int or None     worker threads (None: ``DEFAULT_WORKERS``)
    progress : bool        a progress bar on stderr (tqdm if installed, else a line per job)
    runtime                a ``Runtime``, a device spec or None (the default runtime)

    A bad batch file raises ``InputError`` (file, key path, what was expected) before any
    job runs; a failing job is reported in the returned ``BatchReport`` (``failed``,
    ``failure_lines()``, ``exit_code`` 1) and the other jobs still run.
    """
    return run_jobs(load_batch(path), skip_existing=skip_existing, dry_run=dry_run, jobs=jobs,
                    progress=progress, runtime=runtime)
