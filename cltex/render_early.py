"""The main view's visibility started before the runtime exists (``cltex.render``'s
``render_scene``): in a forked child where this process can fork (``cltex.forked``: its
own interpreter and GIL, beside this one's imports, environment and launches), else on
the render's worker thread.

The child draws the main view's visibility and hands it back with the scene mesh it was
drawn from (``ForkedView.result``), then the mirrors' six-view capture canvases
(``ForkedView.capture``); then, once this process has made the environment and knows its
lights, the host half of all their shadow maps (``render_light.shadow_depths``: the fit
and the depth map, NumPy only), which ``render_light.shadow_maps`` uploads. A child that
dies is replaced by the same work here.
"""

from __future__ import annotations

import threading

from . import forked, render_light
from .render_prepare import adopt_scene_mesh, scene_mesh

__all__ = ["ForkedView", "start_main_view"]


def _child_work(prep, camera, width: int, height: int, visibility, captures):
    """In the forked child: the main view's canvas and the scene mesh (posted), the
    mirrors' capture canvases (posted), then the shadow depths of them all for the lights
    the parent sends (None: no maps wanted)."""
    canvas = visibility(prep, [camera], width, height)
    sm = scene_mesh(prep)
    forked.post((canvas, sm))
    cubes = {i: visibility(prep, list(cams), size, size, exclude)
             for i, cams, size, exclude in captures}
    forked.post(cubes)
    lights = forked.receive()
    if lights is None:
        return None
    prep.lights, prep.sun = lights
    forked.post(render_light.shadow_depths(prep, sm, canvas))   # the main view's first
    return {i: render_light.shadow_depths(prep, sm, c) for i, c in cubes.items()}


class ForkedView:
    """The main view's visibility, the mirrors' capture canvases and all their lights'
    shadow depths, from a forked child: ``result()`` as a Future's (the child's scene mesh
    kept as the prepared scene's if it has none yet), ``shadow_depths()`` for
    ``render_light.shadow_maps(host=)``, ``capture(i)`` a mirror's (canvas, depths)."""

    def __init__(self, prep, job, camera, width: int, height: int, visibility):
        self.prep, self.job = prep, job
        self._args = (camera, width, height, visibility)
        self._lock = threading.Lock()
        self._canvas = None
        self._sent = None

    def result(self):
        with self._lock:
            if self._canvas is None:
                try:
                    canvas, sm = self.job.part(0)
                    adopt_scene_mesh(self.prep, sm)
                except forked.ChildDied:            # drawn here instead
                    camera, w, h, visibility = self._args
                    canvas = visibility(self.prep, [camera], w, h)
                self._canvas = canvas
            return self._canvas

    def _send_lights(self) -> bool:
        """Hand the child the prepared scene's lights as they are now (its environment
        made), once."""
        self.result()
        with self._lock:
            if self._sent is None:
                self._sent = self.job.send((self.prep.lights, self.prep.sun))
            return self._sent

    def shadow_depths(self):
        """The child's ``render_light.shadow_depths`` of the main view, or None (then
        ``shadow_maps`` draws them)."""
        if not self._send_lights():
            return None
        try:
            return self.job.part(2)
        except forked.ChildDied:
            return None

    def capture(self, i: int):
        """(capture canvas, its shadow depths) of mirror ``i`` as the child drew them, or
        (None, None): ``render.capture_cube`` then draws them itself."""
        self.result()
        try:
            canvas = self.job.part(1).get(i)
        except forked.ChildDied:
            return None, None
        if canvas is None or not self._send_lights():
            return canvas, None
        try:
            return canvas, self.job.result().get(i)
        except forked.ChildDied:
            return canvas, None

    def close(self) -> None:
        self.job.close()


def start_main_view(prep, camera, w: int, h: int, pool, visibility, captures=()):
    """``visibility(prep, [camera], w, h)`` (``render._visibility``) started at once: a
    ``ForkedView`` where this process can fork (``forked.can_fork``: the ``cltex``
    command, before its OpenCL runtime starts threads), which also draws ``captures``
    ((mirror, its six cameras, face size, exclude) each), else a Future on ``pool``'s
    thread."""
    faces = sum(len(m.faces) for m in prep.meshes)    # the scene mesh comes back too
    px = w * h + sum(6 * size * size for _, _, size, _ in captures)
    maps = 4 * render_light.CHILD_TEXELS * (len(prep.scene.lights) + 1) * (1 + len(captures))
    job = forked.submit(_child_work, prep, camera, w, h, visibility, tuple(captures),
                        shared_bytes=64 * px + 1024 * faces + maps + (4 << 20))  # (address space)
    if job is not None:
        return ForkedView(prep, job, camera, w, h, visibility)
    return pool.submit(visibility, prep, [camera], w, h)
