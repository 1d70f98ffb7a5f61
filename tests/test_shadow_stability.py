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
from cltex.shadow_reference import (area_visibility, disagreement, light_rays, penumbra_band,
                                    ray_visibility)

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
    # the sky's extracted sun (a second light with a map of its own) stays in the sky
    env = dataclasses.replace(base.environment, sun="off")
    return dataclasses.replace(base, camera=dataclasses.replace(base.camera, width=WIDTH, height=WIDTH),
                               lights=(light,), environment=env)


def _render(scene):
    prep = render.prepare_meshes(scene)
    aux = {}
    render.render_scene(scene, prepared=prep, aux=aux)
    return prep, aux


CONTACT = 1.5       # "next to a contact": floor within 1.5 sphere radii of a contact point


class _Reference:
    """The ray-cast reference of one light over the 160 x 160 view: receivers are the
    pixels that show an object facing the light (G-buffer normal . L > 0)."""

    def __init__(self, scene, soft_deg=0.0):
        prep, aux = _render(scene)
        mesh = render.scene_mesh(prep).mesh
        gb = aux["gbuffer"]
        objects = np.asarray(gb.mask) > 0.5
        pos = np.asarray(gb.position, np.float64)
        l = scene.lights[0]
        light = Light(l.kind, l.vector, l.color)
        self.hard = np.zeros(objects.shape, bool)
        self.hard[objects] = ray_visibility(mesh.vertices, mesh.faces, pos[objects], light)
        D = np.zeros(pos.shape)
        D[objects] = light_rays(pos[objects], light)[0]
        self.receivers = objects & (np.einsum("hwc,hwc->hw", np.asarray(gb.normal, np.float64), D) > 0)
        floor = [i for i, o in enumerate(scene.objects) if o.mesh == "plane"]
        self.floor = self.receivers & np.isin(aux["object"], floor)
        # distance to the nearest contact point, in sphere radii
        self.to_contact = np.full(objects.shape, np.inf)
        for i, o in enumerate(scene.objects):
            if o.mesh == "sphere":
                v = prep.meshes[i].vertices
                low = v[np.argmin(v[:, 2])]
                radius = (v[:, 0].max() - v[:, 0].min()) / 2
                self.to_contact = np.minimum(self.to_contact, np.linalg.norm(pos - low, axis=-1) / radius)
        self.contact = self.floor & (self.to_contact < CONTACT)
        self.band = penumbra_band(self.hard, BAND, self.receivers)
        self.soft = None
        if soft_deg:
            self.soft = np.zeros(objects.shape)
            self.soft[self.receivers] = area_visibility(mesh.vertices, mesh.faces, pos[self.receivers],
                                                        light, soft_deg, samples=64)

    def compare(self, scene, on="receivers", band=True):
        _, aux = _render(scene)
        vis = np.asarray(aux["shadow"][..., 0], np.float64)
        return vis, disagreement(vis, self.hard, getattr(self, on), self.band if band else None)


@pytest.fixture(scope="module")
def default_light():
    return _Reference(_scene())


@pytest.mark.parametrize("filter", ["pcf", "hard", "pcss"])
def test_the_defaults_agree_with_the_reference_at_the_default_light(default_light, filter):
    """Issue 15's bar, at the default light (44 degrees up): under 1% of receiver pixels
    wrong outside the band (measured: 0 of 21142 for each filter), and no acne on the
    floor (no floor pixel lit in the reference below 0.5 in the map)."""
    sc = _scene(filter=filter)
    _, d = default_light.compare(sc)
    assert d["wrong_frac"] < 0.01, d
    _, fl = default_light.compare(sc, on="floor")
    assert fl["acne"] == 0, fl


@pytest.mark.parametrize("elevation", [2.0, 10.0])
def test_at_grazing_light_the_defaults_put_a_false_shadow_next_to_the_contacts(elevation):
    """Where the defaults fail: from 2 to 20 degrees, PCF with the default bias and a
    normal offset of one texel shadows a few lit floor pixels just in front of each
    sphere's contact (the caster meets the receiver, and the offset point lands under
    the sphere's rim). Measured at 160 x 160: 9 pixels at 2 degrees (7 of them within
    0.6 sphere radii of a contact point, 2 at 2.0 and 2.1), 13 at 10 (all within 0.52),
    of about 14000 lit floor pixels; pinned: at most 40 (0.3%), most within 0.6 radii of
    a contact and none past 2.5, and under 0.5% of receivers wrong."""
    ref = _Reference(_scene(elevation))
    vis, fl = ref.compare(_scene(elevation, filter="pcf"), on="floor")
    assert fl["acne"] <= 40, fl
    far = ref.to_contact[ref.floor & ~ref.band & ref.hard & (vis < 0.5)]
    assert far.max(initial=0) < 2.5 and np.mean(far < 0.6) >= 0.7, np.round(far, 2)
    _, d = ref.compare(_scene(elevation, filter="pcf"))
    assert d["wrong_frac"] < 0.005, d


def test_without_bias_the_spheres_have_acne_and_the_floor_none():
    """All three biases 0 at 45 degrees: the spheres' lit faces shadow themselves (the
    moire of Williams' map; measured 15.2% of lit receivers at 160 x 160, 14-16% at
    256 x 256 at every elevation from 5 to 60 degrees); the floor is never drawn into
    the map (a plane casts on nothing it can see), so it has none."""
    ref = _Reference(_scene(45.0))
    sc = _scene(45.0, filter="hard", bias=0.0, slope_bias=0.0, normal_offset=0.0)
    _, d = ref.compare(sc)
    assert d["acne_frac"] > 0.05, d
    _, fl = ref.compare(sc, on="floor")
    assert fl["acne"] == 0, fl


def test_a_large_slope_bias_at_grazing_light_detaches_the_contact_shadow():
    """Peter-panning: at 5 degrees a slope bias of 8 texels (tan of the incidence angle,
    capped at 10) lights the shadow next to the contacts (measured: all of it); with the
    default settings that shadow is kept (under 10% lit; measured: none of its 85
    pixels at 160 x 160)."""
    ref = _Reference(_scene(5.0))
    _, bad = ref.compare(_scene(5.0, filter="hard", bias=0.0, slope_bias=8.0, normal_offset=0.0),
                         on="contact", band=False)
    assert bad["shadowed"] > 20 and bad["leak_frac"] > 0.5, bad
    _, good = ref.compare(_scene(5.0, filter="hard"), on="contact", band=False)
    assert good["leak_frac"] < 0.1, good


def test_shadows_off_leave_everything_lit():
    _, aux = _render(_scene(filter="off"))
    assert aux["shadow"].shape == (WIDTH, WIDTH, 1) and np.all(aux["shadow"] == 1)


def test_pcss_follows_the_penumbra_of_a_2_degree_sun():
    """PCSS against the exact fraction of a 2-degree sun (area_visibility, 64 stratified
    rays) over the band of its penumbra (2 px round its partial pixels): measured at
    160 x 160 0.057 mean |v - v_ref| (hard 0.062, PCF 0.073); pinned: under 0.075 and
    below PCF's. (At 512 x 512 and 1024 texels: 0.055 against PCF's 0.071,
    bench/RESULTS_shadow.md.)"""
    ref = _Reference(_scene(), soft_deg=2.0)
    band = penumbra_band(ref.soft, 2.0, ref.receivers)
    err = {}
    for flt in ("pcf", "pcss"):
        _, aux = _render(_scene(filter=flt, light_size=2.0))
        err[flt] = float(np.abs(aux["shadow"][..., 0] - ref.soft)[band].mean())
    assert band.sum() > 500
    assert err["pcss"] < 0.075 and err["pcss"] < err["pcf"], err
