"""The light a render shades with: its lights' shadow maps, fitted to the view.

``shadow_maps`` makes one map per light whose ``shadow.filter`` is not "off" and which has
a caster in view (``cltex.shadow_fit``), from the main view's visibility phase, kept in
the prepared scene's cache (keyed by the camera, the lights and the objects: a second
render of the same view reuses them, and so do its mirrors' captures). ``visibility``
gives the (N, L) visibility of shaded points, which ``shade.shade`` multiplies into each
light's term. ``specs`` pairs each of the prepared scene's lights with its ShadowSpec.
"""

from __future__ import annotations

import time

import numpy as np

from . import shadow, shadow_fit
from .scene import ShadowSpec

__all__ = ["specs", "shadow_maps", "visibility"]


def specs(prep) -> tuple:
    """The ShadowSpec of each of ``prep.lights`` (scene lights first, in order)."""
    given = tuple(l.shadow for l in prep.scene.lights)
    extra = len(prep.lights) - len(given)
    return given + (ShadowSpec(),) * max(extra, 0)


def shadow_maps(prep, sm, canvas, *, runtime=None, timings: dict | None = None) -> tuple:
    """(ShadowMap or None,) per light of ``prep`` (() when no light casts shadows: the
    shading then reads no visibility) for the views of ``canvas`` (a
    ``render._Canvas``: its cameras, frame and object per pixel; the main view, or a
    mirror's six capture views) of the scene mesh ``sm`` (``render_prepare.SceneMesh``:
    closed objects' faces turned from the light are culled)."""
    mesh, face_object = sm.mesh, sm.face_object
    t0 = time.perf_counter()
    want = specs(prep)
    if not any(s.filter != "off" for s in want):
        return ()
    if canvas.frame is None:
        return (None,) * len(prep.lights)
    key = ("shadows", canvas.cameras, canvas.width, canvas.height, prep.lights, want,
           tuple(prep.objects), tuple(id(m) for m in prep.meshes))
    got = prep.cache.get(key)
    if got is None:
        samples = shadow_fit.receiver_samples(mesh, canvas.frame, canvas.obj, canvas.cameras[0],
                                              canvas.height, runtime=runtime)
        maps = []
        for light, spec in zip(prep.lights, want):
            p = shadow_fit.plan(prep, face_object, light, spec, samples)
            maps.append(None if p is None else shadow.build(
                mesh, p.cameras, p.width, p.height, spec, faces=p.faces,
                cull=sm.closed[face_object], light_size=p.light_size, zmin=p.zmin, casters=p.casters, runtime=runtime))
        got = prep.cache[key] = tuple(maps)
    if timings is not None:
        timings["shadows"] = timings.get("shadows", 0.0) + time.perf_counter() - t0
    return got


def visibility(maps, positions, normals, *, runtime=None):
    """(N, L) float32 visibility of world ``positions`` with ``normals`` (N, 3) from each
    light's map (1 where a light has none: no caster in view), or None for ``maps`` ()
    (no light casts shadows)."""
    if not maps:
        return None
    out = np.ones((len(positions), len(maps)), np.float32)
    for l, m in enumerate(maps):
        if m is not None:
            out[:, l] = shadow.lookup(m, positions, normals, runtime=runtime)
    return out
