"""The bake jobs that cast rays (``cltex.bake_jobs`` hands them here): a job with ``high``
(normal, height, albedo, ao from the high-poly mesh, ``cltex.bake_transfer``) and an
``ao`` job, whose hemisphere rays meet the target itself when it has no ``high``. One
sample per texel is ``_transfer_pass``; ``supersample`` k averages k x k jittered passes
(``bake_jobs.sample_layouts``)."""

from __future__ import annotations

import numpy as np

from .bake_jobs import (Shared, caster_key, checkpoint, high_key, is_png, reading,
                        renormalized_rgb, sample_layouts, write_texture)
from .bake_schema import Job
from .bake_textures import device_lock, encode_levels, job_mesh, value_encoding

__all__ = ["bake_transfer_job", "transfer_of"]


def transfer_of(job: Job, mesh, shared: Shared):
    """(the job's ``bake_transfer.Transfer``, or None for an ``ao`` job without ``high``;
    the ``raycast.RayCaster`` its rays meet), shared by the jobs with the same meshes."""
    from dataclasses import replace

    from .bake_transfer import transfer
    from .raycast import RayCaster

    s = job.spec

    def make():
        if not s.high:
            return None, RayCaster(mesh.vertices, mesh.faces)
        high = shared.get(high_key(job), lambda: reading(
            "high", lambda: job_mesh(replace(s, mesh=s.high, uv_projection="keep"))))
        cage = reading("cage", lambda: job_mesh(replace(s, mesh=s.cage, uv_projection="keep"))) \
            if s.cage else None
        tr = transfer(high, mesh, extrusion=s.extrusion, max_ray_distance=s.max_ray_distance,
                      cage=cage)
        return tr, tr.caster

    return shared.get(caster_key(job), make)


def _transfer_values(job: Job, tr, caster, runtime):
    """(channels, background, values(hits, ch, sel) -> (n, C) float32) of a transfer job:
    what each texel's ray hit bakes into (module ``cltex.bake_transfer``). Device calls
    hold the runtime's lock (``device_lock``); the rays (AO's too) run outside it, so a
    batch's other jobs use the device meanwhile."""
    from . import bake_transfer as bt
    from .noise import noise_at
    from .raycast import ambient_occlusion
    from .render import material_albedo, noise_settings, transform_matrix
    from .runtime import resolve
    from .scene import MaterialSpec, ObjectSpec

    s, rt = job.spec, resolve(runtime)
    if s.kind == "normal":
        m = transform_matrix(ObjectSpec(translate=s.translate, rotate=s.rotate, scale=s.scale))
        flat = (0.5, 0.5, 1.0) if s.normal_space == "tangent" else (0.0, 0.0, 0.0)
        return 3, flat, lambda hits, ch, sel: bt.normal_rgb(
            tr, hits, space=s.normal_space, swizzle=s.swizzle, green=s.green,
            object_matrix=m, runtime=rt)
    if s.kind == "ao":
        def ao(hits, ch, sel):
            if tr is None:
                p, n = ch["position"][sel], ch["normal"][sel]
            else:
                p, n = bt.high_points(tr, hits), bt.high_normals(tr, hits)
            return ambient_occlusion(caster, p, n, s.rays, distance=s.ao_distance or None)[:, None]
        return 1, (1.0,), ao
    if s.kind == "height" and job.source == "high":
        return 1, (0.0,), lambda hits, ch, sel: hits.distance[:, None]
    if s.kind == "height":
        cfg = noise_settings(s.noise)

        def height(hits, ch, sel):
            with device_lock(rt):
                return noise_at(bt.high_points(tr, hits), cfg, runtime=rt)[:, None]
        return 1, (0.0,), height
    mat = MaterialSpec(albedo_noise=s.noise, albedo_colors=tuple(tuple(c) for c in s.colors))

    def albedo(hits, ch, sel):
        with device_lock(rt):
            return material_albedo(mat, bt.high_points(tr, hits).astype(np.float32), rt)
    return 3, (0.0, 0.0, 0.0), albedo


def _transfer_pass(job: Job, lay, tr, runtime, channels, background, values):
    """One sample per texel of a transfer bake over layout ``lay``: ((H W, C) float32
    values, (H W,) bool island texels whose ray missed). Rays are cast from the texels
    that have a surface point of their own: the islands', and with ``adjacent_faces`` the
    margin texels that resolve the surface across a seam; every other margin texel and
    every miss is filled as the margin is (``bake_transfer.fill``)."""
    from .bake_transfer import cast, fill
    from .raster_uv import band_rows

    w, h = lay.width, lay.height
    keep = lay.src >= 0
    # texels with a point of their own: the islands', and the margin texels that landed
    # across a seam (adjacent_faces); the others copy one of those and are filled below
    cast_on = lay.src == np.arange(w * h, dtype=np.int32)
    out = np.empty((h * w, channels), np.float32)
    out[:] = background
    valid = np.zeros(h * w, bool)
    missed = np.zeros(h * w, bool)
    step = band_rows(w)
    for r0 in range(0, h, step):
        checkpoint()
        r1 = min(h, r0 + step)
        sel = np.flatnonzero(cast_on[r0 * w:r1 * w])
        if not sel.size:
            continue
        ch = lay.band(r0, r1, footprint=True, runtime=runtime)[1]
        faces = lay.faces(r0, r1)[sel]
        if tr is None:
            ok, hits = np.ones(sel.size, bool), None
        else:
            hits = cast(tr, ch["position"][sel], ch["normal"][sel], faces, ch["bary"][sel])
            ok = hits.hit
        idx = r0 * w + sel
        out[idx] = values(hits, ch, sel)     # device work takes the runtime's lock itself
        valid[idx] = ok
        missed[idx] = ~ok & lay.inside[idx]
    fill(out.reshape(h, w, channels), valid.reshape(h, w), job.spec.margin, keep.reshape(h, w))
    out[~keep] = background
    return out, missed


def bake_transfer_job(job: Job, mesh, layout, runtime, shared: Shared) -> list:
    """A bake that casts rays: from the target's texels onto ``high`` (normal, height,
    albedo, ao), or an ``ao`` job's hemisphere rays against the target itself. Returns
    its notes (the texels whose ray missed, a PNG height's scale)."""
    from .imageio import to_unorm

    s = job.spec
    tr, caster = transfer_of(job, mesh, shared)
    channels, background, values = _transfer_values(job, tr, caster, runtime)
    acc, missed, n = None, None, 0
    for lay, shift in sample_layouts(job, layout, runtime):
        v, m = _transfer_pass(job, lay, tr, runtime, channels, background, values)
        acc = v if acc is None else acc + v
        missed = m if missed is None else missed | m
        n += 1
    acc /= n
    w, h = layout.width, layout.height
    notes = []
    if tr is not None:
        count = int(np.count_nonzero(missed))
        if count:
            reach = "unlimited" if not np.isfinite(tr.max_distance) else f"{tr.max_distance:.4g}"
            notes.append(f"{count} of {int(np.count_nonzero(layout.inside))} texels: no "
                         f"{'high-poly surface'} within the ray's reach ({reach}), filled "
                         "by the margin")
        if s.miss_mask:
            write_texture(job.outputs[1], missed.reshape(h, w).astype(np.float32), 8)
    img = acc.reshape(h, w, channels) if channels > 1 else acc.reshape(h, w)
    if s.kind == "normal" and n > 1:
        img = renormalized_rgb(img)
    bits = s.bits or (16 if s.kind == "height" else 8)
    if is_png(job):
        if s.kind == "normal":
            img = encode_levels(img, bits, runtime=runtime)
        elif s.kind == "albedo":
            img = encode_levels(img, bits, srgb=True, runtime=runtime)
        elif s.kind == "ao":
            img = to_unorm(img, bits)
        elif job.source == "noise":
            img = to_unorm(value_encoding(img, s.noise.pattern), bits)
        else:
            r = float(np.abs(img).max()) or 1.0
            notes.append(f"height PNG: d = (level / {2 ** bits - 1} - 0.5) x {2 * r:.6g} "
                         "world units")
            img = to_unorm(0.5 + img / (2 * r), bits)
    write_texture(job.outputs[0], img, bits)
    return notes
