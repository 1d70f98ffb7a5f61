"""Batch files for ``cltex.bake``: the job table (``JobSpec``), the keys each kind reads
(``KEYS``), and ``load_batch``, which reads a file into checked ``Job`` objects. The file
format is described in ``cltex.bake``'s module docstring.

Types and unknown keys are checked by ``cltex.schema`` (the reader scene files use);
the values a type does not pin (ranges, names, file suffixes, the source a job bakes
from, output paths that two jobs share) are checked here. Every error is an
``InputError`` naming the file and the key path: ``batch.toml: jobs[3].size: ...``, or
``defaults.<key>`` where the value came from ``[defaults]``.
"""

from __future__ import annotations

import inspect
import math
import os
import typing
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from . import checks
from .bake_textures import ALBEDO_SOURCES
from .bake_transfer import NORMAL_SPACES, swizzle_codes
from .bump import DEFAULT_STRENGTH, GREENS, SCHEMES, WRAPS
from .envmap import FACE_NAMES
from .errors import InputError
from .noise import noise_image
from .raster_uv import MARGIN_TYPES
from .scene import MESH_SUFFIXES, PRIMITIVES, NoiseSpec, Vec3
from .schema import (check_key, confine, convert, error, load_toml, resolve_path, table,
                     write_roots)

__all__ = ["ALBEDO_SOURCES", "Batch", "ENVS", "ENV_LAYOUTS", "Job", "JobSpec", "KEYS",
           "KINDS", "MESH_SUFFIXES", "NORMAL_SOURCES", "SPACES", "load_batch"]

KINDS = ("albedo", "height", "normal", "ao", "noise", "envmap")
NORMAL_SOURCES = ("noise", "image", "high")
SPACES = ("position", "uv")
ENVS = ("sky", "room", "scene")
ENV_LAYOUTS = ("hcross", "vcross", "strip", "vstrip", "faces")

_EXTS = {"albedo": (".png", ".npy"), "height": (".tif", ".tiff", ".npy", ".png"),
         "normal": (".png", ".npy"), "ao": (".png", ".tif", ".tiff", ".npy"), "noise": (".png", ".tif", ".tiff", ".npy"),
         "envmap": (".png", ".npy")}
_DEFAULT_SIZE = {"albedo": 1024, "height": 1024, "normal": 1024, "ao": 1024, "noise": 512, "envmap": 256}


@dataclass(frozen=True)
class JobSpec:
    """One ``[[jobs]]`` table (``cltex.bake``'s module docstring says what each key means)."""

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
    margin_type: str = "extend"
    supersample: int = 1
    high: str = ""
    cage: str = ""
    extrusion: typing.Optional[float] = None
    max_ray_distance: typing.Optional[float] = None
    miss_mask: str = ""
    normal_space: str = "tangent"
    swizzle: typing.Tuple[str, str, str] = ("+x", "+y", "+z")
    rays: int = 64
    ao_distance: float = 0.0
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
    resources: typing.Any = ()                 # ((name, amount), ...): checked by _resources_of


_COMMON = {"kind", "output", "size", "bits", "resources"}
_MESH = {"mesh", "uv_projection", "translate", "rotate", "scale", "margin", "margin_type",
         "supersample"}
_HIGH = {"high", "cage", "extrusion", "max_ray_distance", "miss_mask"}  # high-to-low bakes
KEYS = {  # the keys each kind reads; a job that sets another one is an error
    "albedo": _COMMON | _MESH | _HIGH | {"source", "color", "colors", "noise", "space",
                                         "image"},
    "height": _COMMON | _MESH | _HIGH | {"noise", "space"},
    "normal": _COMMON | _MESH | _HIGH | {"source", "noise", "space", "image", "strength",
                                         "green", "scheme", "wrap", "normal_space",
                                         "swizzle"},
    "ao": _COMMON | _MESH | _HIGH | {"rays", "ao_distance"},
    "noise": _COMMON | {"noise", "extent"},
    "envmap": _COMMON | {"env", "scene", "center", "layout"},
}


def _stem(path: str) -> str:
    return Path(path).stem if path else "default"


@dataclass(frozen=True)
class Job:
    """A checked job: its spec (paths resolved), its texture size and its output files.

    index   : int              its place in the file (``jobs[index]``)
    width, height : int        texels (0 for a normal map at its height image's size;
                               for an envmap both are the cube face size)
    outputs : tuple[Path]      the files it writes (six for an envmap "{face}" template)
    source  : str              albedo / normal: the resolved source; height with ``high``:
                               "high" (the displacement) or "noise" (at the ray's hit);
                               "" otherwise
    """

    index: int
    spec: JobSpec
    width: int
    height: int
    outputs: tuple
    source: str = ""

    @property
    def name(self) -> str:
        return f"jobs[{self.index}]"

    @property
    def uses_mesh(self) -> bool:
        """Whether the job bakes over a mesh's uv G-buffer."""
        return self.spec.kind in ("albedo", "height", "ao") or (
            self.spec.kind == "normal" and self.source != "image")

    def describe(self) -> str:
        """One line: ``jobs[i] <what> <size> -> <output>``."""
        s = self.spec
        what = {"albedo": f"albedo ({self.source}) of {_stem(s.mesh)}",
                "height": f"height of {_stem(s.mesh)}",
                "normal": (f"normal map of {_stem(s.image)}" if self.source == "image"
                           else f"normal map of {_stem(s.mesh)}"),
                "ao": f"ambient occlusion of {_stem(s.mesh)} ({s.rays} rays)",
                "noise": f"noise ({s.noise.pattern})",
                "envmap": f"envmap ({s.env}, {s.layout})"}[s.kind]
        size = (f"{self.width}x{self.height}" if self.width else "image size") \
            if s.kind != "envmap" else f"{self.width} per face"
        if s.kind != "envmap" and s.high:
            what += f" from {_stem(s.high)}"
        return f"{self.name} {what} {size} -> {s.output}"


@dataclass(frozen=True)
class Batch:
    """A checked batch file: ``source`` its path, ``jobs`` its ``Job`` objects in order."""

    source: str
    jobs: tuple


# --- types and keys ---------------------------------------------------------------------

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
            raise error(src, p, f"expected a whole number of texels, got {v!r}")
        return v

    if isinstance(value, list):
        if len(value) != 2:
            raise error(src, path, f"expected N or [width, height], got {len(value)} values")
        w, h = (whole(f"{path}[{k}]", v) for k, v in enumerate(value))
        if not (1 <= w <= 16384 and 1 <= h <= 16384):
            raise error(src, path, f"expected 1..16384 texels per side, got {w} x {h}")
        return w, h
    if isinstance(value, bool) or not isinstance(value, int):
        raise error(src, path, f"expected N or [width, height] in texels, got {value!r}")
    if not 0 <= value <= 16384:
        raise error(src, path, f"expected 1..16384 texels (0: the kind's default), got {value}")
    return value, value


def _resources_of(src, path, value) -> tuple:
    """``resources``: a table of worker resources a job needs on a cluster, name -> amount
    (``{ GPU = 1 }``; Dask's abstract resources) -> ((name, amount), ...) sorted."""
    if not isinstance(value, dict):
        raise error(src, path, f"expected a table of resource amounts ({{ GPU = 1 }}), got {value!r}")
    out = []
    for name, amount in value.items():
        if isinstance(amount, bool) or not isinstance(amount, (int, float)) \
                or not 0 < amount < math.inf:
            raise error(src, f"{path}.{name}", f"expected a positive amount, got {amount!r}")
        out.append((name, float(amount)))
    return tuple(sorted(out))


def _read_table(src, path, data) -> dict:
    """A [defaults] or [[jobs]] table: key -> converted value (types checked)."""
    if not isinstance(data, dict):
        raise error(src, path, f"expected a table, got {data!r}")
    known = {f.name for f in fields(JobSpec)}
    out = {}
    for key, value in data.items():
        where = f"{path}.{key}"
        check_key(src, where, key, known)
        if key == "size":
            _size_of(src, where, value)
            out[key] = value
        elif key == "resources":
            out[key] = _resources_of(src, where, value)
        elif key == "noise":
            if not isinstance(value, dict):
                raise error(src, where, f"expected a table, got {value!r}")
            out[key] = dict(value)
            table(src, where, NoiseSpec, value)      # types and keys checked here
        else:
            out[key] = convert(src, where, _hints()[key], value)
    return out


def load_batch(path, *, allow=()) -> Batch:
    """Read and check a batch file: every job's keys, types, values and output paths.

    Outputs must lie in the batch file's folder or below, or in one of the folders
    ``allow`` (paths; the CLI's ``--allow-path``), after every symlink is resolved:
    ``output = "/etc/x.png"``, ``"../x.png"`` or a path through a symlink that leads
    out is an error at ``jobs[i].output`` (``schema.confine``). Files the jobs read
    (meshes, images, scenes) may be anywhere and are not opened here: a missing one fails
    that job when it runs, not the batch. Errors are ``InputError`` naming the file, the
    key path (``jobs[3].size``) and what was expected."""
    path = Path(path)
    src = str(path)
    roots = write_roots(path.parent, allow)
    data = load_toml(path, "batch")
    for key in data:
        if key not in ("defaults", "jobs"):
            raise error(src, key, "unknown key; expected [defaults] or [[jobs]]")
    defaults = _read_table(src, "defaults", data.get("defaults", {}))
    tables = data.get("jobs", [])
    if not isinstance(tables, list) or not tables:
        raise error(src, "jobs", "expected one or more [[jobs]] tables")
    jobs, seen = [], {}
    for i, raw in enumerate(tables):
        given = _read_table(src, f"jobs[{i}]", raw)
        site = _Site(src, path.parent, i, defaults, given)
        job = _check_job(site)
        for out in job.outputs:
            confine(src, site.where("output"), str(out), roots)
            key = os.path.normcase(os.path.abspath(out))
            if key in seen:
                raise error(src, f"jobs[{i}].output", f"writes {out}, as jobs[{seen[key]}] does")
            seen[key] = i
        jobs.append(job)
    return Batch(src, tuple(jobs))


# --- values -------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Site:
    """Where a job's values come from: the file, its folder, the job's index, and which
    keys its own table sets (a key it does not set is reported at ``defaults.<key>``)."""

    src: str
    folder: Path
    index: int
    defaults: dict
    given: dict

    def where(self, key: str) -> str:
        if key in self.defaults and key not in self.given:
            return f"defaults.{key}"
        return f"jobs[{self.index}].{key}"

    def error(self, key: str, message: str) -> InputError:
        return error(self.src, self.where(key), message)

    def choice(self, key: str, value, allowed) -> None:
        checks.choice(f"{self.src}: {self.where(key)}", value, allowed)

    def path(self, p: str) -> str:
        return resolve_path(self.folder, p)


def _check_job(site: _Site) -> Job:
    defaults, given = site.defaults, site.given
    merged = {**defaults, **given}
    if "noise" in defaults and "noise" in given:
        merged["noise"] = {**defaults["noise"], **given["noise"]}
    kind = merged.get("kind", JobSpec.kind)
    site.choice("kind", kind, KINDS)
    for key in given:
        if key not in KEYS[kind]:
            raise error(site.src, f"jobs[{site.index}].{key}",
                        f"not used by kind {kind!r} (its keys: {', '.join(sorted(KEYS[kind]))})")
    values = {k: v for k, v in merged.items() if k in KEYS[kind]}
    if "noise" in values:
        values["noise"] = table(site.src, site.where("noise"), NoiseSpec, values["noise"])
    size = values.pop("size", 0)
    spec = JobSpec(**values)
    w, h = _size_of(site.src, site.where("size"), size)
    _check_common(site, spec)
    source = ""
    if kind in ("albedo", "height", "normal", "ao"):
        spec = _check_mesh(site, spec)
    if kind in ("albedo", "normal"):
        spec, source = _check_source(site, spec, kind, "noise" in merged)
    if kind == "height" and spec.high:
        source = "noise" if "noise" in merged else "high"
    if kind == "albedo" and spec.high and source != "noise":
        raise site.error("high", "an albedo from a high-poly mesh is its noise at the ray's "
                                 f"hit (source \"noise\"), got source {source!r}")
    spec = _check_kind(site, spec, kind, size, w)
    if not w:
        w = h = 0 if kind == "normal" and source == "image" else _DEFAULT_SIZE[kind]
    spec, outputs = _outputs(site, spec, kind, source, w, h)
    return Job(site.index, spec, w, h, outputs, source)


def _check_common(site: _Site, spec: JobSpec) -> None:
    """``bits``, and the noise settings (checked by ``Noise`` itself)."""
    from .render import noise_settings

    if spec.bits not in (0, 8, 16):
        raise site.error("bits", f"expected 8 or 16 (0: the kind's default), got {spec.bits}")
    try:
        noise_settings(spec.noise)
    except InputError as exc:
        msg = str(exc)
        known = msg.split(":")[0] in {f.name for f in fields(NoiseSpec)}
        raise InputError(f"{site.src}: {site.where('noise')}{'.' if known else ': '}{msg}") \
            from None


def _check_mesh(site: _Site, spec: JobSpec) -> JobSpec:
    """The keys of a bake over a mesh; a mesh file's path resolved."""
    if spec.mesh not in PRIMITIVES and not spec.mesh.lower().endswith(MESH_SUFFIXES):
        raise site.error("mesh", f"expected a primitive ({', '.join(PRIMITIVES)}) or a mesh "
                                 f"file ({', '.join(MESH_SUFFIXES)}), got {spec.mesh!r}")
    site.choice("uv_projection", spec.uv_projection, ("spherical", "box", "cylindrical"))
    site.choice("space", spec.space, SPACES)
    if spec.margin < 0 or spec.margin > 4096:
        raise site.error("margin", f"expected 0..4096 texels, got {spec.margin}")
    if spec.mesh not in PRIMITIVES:
        spec = replace(spec, mesh=site.path(spec.mesh))
    if np.any(np.asarray(spec.scale, np.float64) == 0):
        raise site.error("scale", f"expected non-zero scale factors, got {spec.scale!r}")
    site.choice("margin_type", spec.margin_type, MARGIN_TYPES)
    if not 1 <= spec.supersample <= 8:
        raise site.error("supersample", f"expected 1..8 (k x k samples per texel), "
                                        f"got {spec.supersample}")
    return _check_high(site, spec)


def _check_high(site: _Site, spec: JobSpec) -> JobSpec:
    """The keys of a high-to-low bake (``high`` set); errors for them without it."""
    if not spec.high:
        for key in ("cage", "extrusion", "max_ray_distance", "miss_mask"):
            if key in site.given:
                raise site.error(key, "used by a high-to-low bake only (set high)")
        return replace(spec, cage="", extrusion=None, max_ray_distance=None, miss_mask="")
    for key in ("high", "cage"):
        value = getattr(spec, key)
        if value and not (key == "high" and value in PRIMITIVES) \
                and not value.lower().endswith(MESH_SUFFIXES):
            raise site.error(key, f"expected a mesh file ({', '.join(MESH_SUFFIXES)})"
                             + (f" or a primitive ({', '.join(PRIMITIVES)})"
                                if key == "high" else "") + f", got {value!r}")
    for key in ("extrusion", "max_ray_distance"):
        v = getattr(spec, key)
        if v is not None and not (0 <= v < math.inf):
            raise site.error(key, f"expected a distance >= 0 in world units, got {v}")
    if spec.miss_mask and Path(spec.miss_mask).suffix.lower() != ".png":
        raise site.error("miss_mask", f"expected a .png file, got {spec.miss_mask!r}")
    fix = lambda p: p if p in PRIMITIVES or not p else site.path(p)  # noqa: E731
    if "uv_projection" not in site.given and "uv_projection" not in site.defaults:
        spec = replace(spec, uv_projection="none")   # a target's uvs are the bake's layout
    return replace(spec, high=fix(spec.high), cage=fix(spec.cage),
                   miss_mask=site.path(spec.miss_mask))


def _check_source(site: _Site, spec: JobSpec, kind: str, has_noise: bool):
    """An albedo's or normal map's source: the ``source`` key, else image if ``image`` is
    set, else noise if a noise table is (always for a normal map), else constant."""
    allowed = ALBEDO_SOURCES if kind == "albedo" else NORMAL_SOURCES
    source = spec.source or ("image" if spec.image else
                             "high" if kind == "normal" and spec.high else
                             "noise" if has_noise or kind == "normal" else "constant")
    site.choice("source", source, allowed)
    if source == "image" and not spec.image:
        raise site.error("image", "source \"image\" needs an image file")
    if source == "high" and not spec.high:
        raise site.error("high", "source \"high\" needs a high-poly mesh to bake from")
    if source == "image" and spec.high:
        raise site.error("high", "a normal map from an image does not read a high-poly mesh")
    if kind == "normal" and spec.normal_space != "tangent" and source != "high":
        raise site.error("normal_space", "an object-space map is baked from a high-poly "
                                         "mesh (set high)")
    return replace(spec, image=site.path(spec.image)), source


def _check_kind(site: _Site, spec: JobSpec, kind: str, size, w: int) -> JobSpec:
    """The keys only one kind reads."""
    if kind == "albedo":
        named = [(site.where("color"), spec.color)] + [
            (f"{site.where('colors')}[{j}]", c) for j, c in enumerate(spec.colors)]
        for where, c in named:
            if min(c) < 0:
                raise error(site.src, where, f"expected linear RGB >= 0, got {list(c)}")
    if kind == "normal":
        site.choice("green", spec.green, GREENS)
        site.choice("scheme", spec.scheme, SCHEMES[:-1])
        site.choice("wrap", spec.wrap, WRAPS)
        if not math.isfinite(spec.strength):
            raise site.error("strength", f"expected a finite number, got {spec.strength}")
    if kind == "normal":
        site.choice("normal_space", spec.normal_space, NORMAL_SPACES)
        try:
            swizzle_codes(spec.swizzle, spec.green)
        except InputError as exc:
            raise site.error("swizzle", str(exc).split(": ", 1)[-1]) from None
    if kind == "ao":
        if not 1 <= spec.rays <= 4096:
            raise site.error("rays", f"expected 1..4096 rays per texel, got {spec.rays}")
        if not 0 <= spec.ao_distance < math.inf:
            raise site.error("ao_distance", f"expected a distance >= 0 (0: unlimited), "
                                            f"got {spec.ao_distance}")
    if kind == "noise" and not spec.extent > 0:
        raise site.error("extent", f"expected a positive size, got {spec.extent}")
    if kind == "envmap":
        site.choice("env", spec.env, ENVS)
        site.choice("layout", spec.layout, ENV_LAYOUTS)
        if isinstance(size, list):
            raise site.error("size", f"expected one cube face size N, got {size!r}")
        if w and not 4 <= w <= 4096:
            raise site.error("size", f"expected 4..4096 texels per face, got {w}")
        spec = replace(spec, scene=site.path(spec.scene))
    return spec


def _outputs(site: _Site, spec: JobSpec, kind: str, source: str, w: int, h: int):
    """(spec with its output path resolved, the output files)."""
    out = spec.output or _default_output(spec, kind, source, w, h)
    ext = Path(out).suffix.lower()
    if ext not in _EXTS[kind]:
        raise site.error("output", f"expected a {' / '.join(_EXTS[kind])} file for kind "
                                   f"{kind!r}, got {out!r}")
    if kind == "envmap" and (spec.layout == "faces") != ("{face}" in out):
        raise site.error(
            "output" if spec.output else "layout",
            "layout \"faces\" needs an output template with {face}, other layouts one file"
            if spec.layout == "faces" else f"a {{face}} template needs layout \"faces\", got {out!r}")
    out = site.path(out)
    outputs = tuple(Path(out.replace("{face}", f)) for f in FACE_NAMES) if "{face}" in out \
        else (Path(out),)
    if kind != "envmap" and spec.miss_mask:
        outputs += (Path(spec.miss_mask),)
    return replace(spec, output=out), outputs


def _default_output(spec: JobSpec, kind: str, source: str, w: int, h: int) -> str:
    ext = ".tif" if kind == "height" else ".png"
    if spec.high and kind != "noise" and kind != "envmap":
        kind = f"{kind}_from_{_stem(spec.high)}"
    if kind == "noise":
        return f"noise_{spec.noise.pattern}_{w}x{h}{ext}"
    if kind == "envmap":
        name = _stem(spec.scene) if spec.env == "scene" else spec.env
        face = "_{face}" if spec.layout == "faces" else ""
        return f"env_{name}_{w}{face}{ext}"
    base = _stem(spec.image) if kind == "normal" and source == "image" else _stem(spec.mesh)
    return f"{base}_{kind}{f'_{w}x{h}' if w else ''}{ext}"
