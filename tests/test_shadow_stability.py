"""The shadow maps' thresholds that the study found (bench/shadow.py, bench/RESULTS_shadow.md),
pinned on the default scene's geometry at a small resolution against the float64 ray cast
(cltex.shadow_reference) at the G-buffer's own positions.

Wrong pixels: receivers (pixels that show an object) where the map's lit (visibility >=
0.5) differs from the reference's, outside the penumbra band (``BAND`` pixels round the
reference's lit / shadowed boundaries). Acne: reference-lit pixels the map shadows."""

import dataclasses
import math

import numpy as np
import pytest

from cltex import render, scene as S
from cltex.shade import Light
from cltex.shadow_reference import area_visibility, disagreement, penumbra_band, ray_visibility

WIDTH = 160
BAND = 1.5          # pixels at 160 x 160 (the study's 2 px at 512 is 0.6 px here)
DEFAULT = S.LightSpec().vector
AZIMUTH = math.atan2(DEFAULT[1], DEFAULT[0])


def _scene(elevation=None, **shadow):
    base = S.default_scene()
    light = S.LightSpec()
    if elevation is not None:
        e = math.radians(elevation)
        light = dataclasses.replace(light, vector=(math.cos(e) * math.cos(AZIMUTH),
                                                   math.cos(e) * math.sin(AZIMUTH), math.sin(e)))
    if shadow:
        light = dataclasses.replace(light, shadow=dataclasses.replace(light.shadow, **shadow))
    return dataclasses.replace(base, camera=dataclasses.replace(base.camera, width=WIDTH, height=WIDTH),
                               lights=(light,))


def _render(scene):
    prep = render.prepare_meshes(scene)
    aux = {}
    render.render_scene(scene, prepared=prep, aux=aux)
    return prep, aux


class _Reference:
    def __init__(self, scene, soft_deg=0.0):
        prep, aux = _render(scene)
        mesh = render.scene_mesh(prep).mesh
        gb = aux["gbuffer"]
        self.receivers = np.asarray(gb.mask) > 0.5
        pos = np.asarray(gb.position, np.float64)[self.receivers]
        l = scene.lights[0]
        light = Light(l.kind, l.vector, l.color)
        self.hard = np.zeros(self.receivers.shape, bool)
        self.hard[self.receivers] = ray_visibility(mesh.vertices, mesh.faces, pos, light)
        floor = [i for i, o in enumerate(scene.objects) if o.mesh == "plane"]
        self.floor = self.receivers & np.isin(aux["object"], floor)
        self.band = penumbra_band(self.hard, BAND, self.receivers)
        self.soft = None
        if soft_deg:
            self.soft = np.zeros(self.receivers.shape)
            self.soft[self.receivers] = area_visibility(mesh.vertices, mesh.faces, pos, light,
                                                        soft_deg, samples=64)

    def compare(self, scene, on="receivers"):
        _, aux = _render(scene)
        vis = np.asarray(aux["shadow"][..., 0], np.float64)
        return vis, disagreement(vis, self.hard, getattr(self, on), self.band)


@pytest.fixture(scope="module")
def default_light():
    return _Reference(_scene())


def test_pcf_at_the_defaults_agrees_with_the_reference(default_light):
    """Issue 15's bar: under 1% of receiver pixels wrong outside the band, and no acne
    on the floor (no floor pixel lit in the reference below 0.5 in the map)."""
    sc = _scene(filter="pcf")
    _, d = default_light.compare(sc)
    assert d["wrong_frac"] < 0.01, d
    _, fl = default_light.compare(sc, on="floor")
    assert fl["acne"] == 0, fl
