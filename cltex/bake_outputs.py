"""What a batch job leaves on disk, for resuming a batch and running it on other machines:
manifests (``--skip-up-to-date``), the sweep of temporary files a killed writer left, and
path mapping from the client's paths to the workers' (``--path-map FROM=TO``).

Manifest: a small JSON file beside each output, ``.<output name>.cltex.json``, written
(atomically) after all of the job's files are; it holds a hash of the job's spec (every
key but ``resources``, which says where a job runs, not what it makes; paths as the batch
file's machine resolves them), of cltex's version and of the kernel sources. A job is up
to date when every one of its outputs exists and has a manifest with the hash the job has
now; a job is about to be baked again, its manifests are removed first, so a job stopped
half way (three of a cube's six faces written) is never taken as done. The hash covers the
paths of the files a job reads (meshes, images, scenes), not their contents: a mesh edited
in place is not noticed (delete the outputs, or bake without the flag).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
from pathlib import Path, PurePosixPath

from . import checks
from .bake_schema import Job
from .imageio import atomic_write, temporaries

__all__ = ["job_hash", "kernels_hash", "manifest_path", "map_job", "parse_path_map",
           "remove_manifests", "sweep_temporaries", "up_to_date", "write_manifests"]


@functools.lru_cache(maxsize=1)
def kernels_hash() -> str:
    """SHA-256 over the kernel sources (.cl and .h files: names and bytes)."""
    from .runtime import kernel_dir

    h = hashlib.sha256()
    for p in sorted(kernel_dir().iterdir()):
        if p.suffix in (".cl", ".h"):
            h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def job_hash(job: Job) -> str:
    """The hash a manifest stores: the job's spec (without ``resources``), its size, source
    and outputs, cltex's version and ``kernels_hash()``."""
    from . import __version__

    spec = dataclasses.asdict(job.spec)
    spec.pop("resources", None)
    what = {"spec": spec, "width": job.width, "height": job.height, "source": job.source,
            "outputs": [str(p) for p in job.outputs], "cltex": __version__,
            "kernels": kernels_hash()}
    return hashlib.sha256(json.dumps(what, sort_keys=True, default=str).encode()).hexdigest()


def manifest_path(output) -> Path:
    """Where the manifest of ``output`` lives: ``.<name>.cltex.json`` beside it."""
    output = Path(output)
    return output.with_name(f".{output.name}.cltex.json")


def up_to_date(job: Job, digest: str | None = None) -> bool:
    """Whether every output of ``job`` exists with a manifest holding ``digest`` (default:
    ``job_hash(job)``)."""
    digest = digest or job_hash(job)
    for out in job.outputs:
        try:
            if not out.is_file() or json.loads(manifest_path(out).read_text()).get("hash") != digest:
                return False
        except (OSError, ValueError, AttributeError):
            return False
    return True


def remove_manifests(job: Job) -> None:
    for out in job.outputs:
        try:
            manifest_path(out).unlink(missing_ok=True)
        except OSError:
            pass


def write_manifests(job: Job, digest: str) -> None:
    """A manifest beside each output of ``job`` (after all of them are written)."""
    from . import __version__

    text = json.dumps({"hash": digest, "job": job.name, "cltex": __version__,
                       "kernels": kernels_hash()}, indent=1) + "\n"
    for out in job.outputs:
        atomic_write(manifest_path(out), lambda tmp: tmp.write_text(text))


def sweep_temporaries(jobs) -> int:
    """Remove the temporary files a killed writer left beside the outputs (and manifests)
    of ``jobs``; returns how many. Two batches writing the same outputs at once are not
    supported (a temporary of the other one would be removed and its write retried)."""
    outs = [out for job in jobs for out in job.outputs]
    removed = 0
    for tmp in temporaries(*outs, *map(manifest_path, outs)):
        try:
            tmp.unlink()
            removed += 1
        except OSError:
            pass
    return removed


# --- path mapping --------------------------------------------------------------------------

def parse_path_map(items) -> tuple:
    """``--path-map FROM=TO`` values -> ((FROM, TO), ...), longest FROM first. FROM is a
    folder as this machine names it (absolute), TO the same folder as the workers name it."""
    pairs = []
    for item in items or ():
        src, sep, dst = str(item).partition("=")
        if not sep or not src or not dst or not os.path.isabs(src) or "=" in dst:
            raise checks.fail("--path-map", "FROM=TO with FROM an absolute folder on this "
                              "machine and TO the same folder on the workers", repr(item))
        pairs.append((src.rstrip("/") or "/", dst.rstrip("/") or "/"))
    return tuple(sorted(pairs, key=lambda p: -len(p[0])))


def _map(path: str, pairs) -> str:
    for src, dst in pairs:
        if path == src:
            return dst
        if path.startswith(src if src.endswith("/") else src + "/"):
            return str(PurePosixPath(dst) / path[len(src):].lstrip("/"))
    return path


def map_job(job: Job, pairs) -> Job:
    """``job`` with every path it reads or writes mapped by ``pairs`` (``parse_path_map``)."""
    if not pairs:
        return job
    s = job.spec
    spec = dataclasses.replace(
        s, output=_map(s.output, pairs),
        mesh=_map(s.mesh, pairs) if os.path.isabs(s.mesh) else s.mesh,
        image=_map(s.image, pairs) if s.image else "",
        scene=_map(s.scene, pairs) if s.scene else "")
    return dataclasses.replace(job, spec=spec,
                               outputs=tuple(Path(_map(str(p), pairs)) for p in job.outputs))
