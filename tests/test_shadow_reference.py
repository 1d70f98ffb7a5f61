"""cltex.shadow_reference against closed forms: the ellipse a sphere casts under a
directional light, the disc and sphere shadows of a point light, the penumbra of an
extended light, a brute-force cast, and what it decides about the surface a point lies on.

Tessellation: a mesh sphere inscribed in the radius-r sphere lies between its inradius
r_in (the least distance of a face plane from the centre, computed from the mesh) and r,
so its shadow boundary lies between the boundaries of those two exact spheres; points in
that annulus are left out (and nothing else is)."""

import math

import numpy as np
import pytest

from cltex import mesh as meshes
from cltex.errors import InputError
from cltex.shade import Light
from cltex.shadow_reference import (area_visibility, disagreement, light_rays, penumbra_band,
                                    ray_visibility, scene_scale)


def _sphere(r, centre, segments=192, rings=96):
    m = meshes.uv_sphere(radius=r, segments=segments, rings=rings)
    v = m.vertices + np.asarray(centre, np.float64)
    t = v[m.faces]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    r_in = float(np.min(np.abs(np.einsum("ij,ij->i", n, t[:, 0] - centre))))
    assert r * (1 - 2.0 / segments ** 2 * 10) < r_in < r    # ~ 1 - cos(pi / rings) deep
    return v, m.faces, r_in


def _floor(size=40.0, z=0.0):
    p = meshes.plane(size=(size, size))
    return p.vertices + [0, 0, z], p.faces


def _join(*parts):
    vs, fs, k = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + k)
        k += len(v)
    return np.concatenate(vs), np.concatenate(fs)


def _sun(elevation, azimuth=30.0):
    e, a = math.radians(elevation), math.radians(azimuth)
    return Light("directional", (math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)))


R, H = 0.5, 1.2     # the occluding sphere's radius and its centre's height


@pytest.mark.parametrize("elevation", [15.0, 40.0, 75.0, 90.0])
def test_a_sphere_casts_the_ellipse_of_the_closed_form(elevation):
    """Light at elevation e, ground direction g, across it b: the floor point (a g + b)
    is shadowed iff b^2 + (a sin e + h cos e)^2 < r^2, an ellipse centred h / tan e away
    from the light with semi-axes r (across) and r / sin e (along)."""
    sv, sf, r_in = _sphere(R, (0.0, 0.0, H))
    v, f = _join((sv, sf), _floor())
    light = _sun(elevation)
    e = math.radians(elevation)
    g = np.array([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0])
    across = np.array([-g[1], g[0], 0.0])
    rng = np.random.default_rng(1)
    centre = -H / math.tan(e) if elevation < 90 else 0.0
    a = centre + rng.uniform(-1.6, 1.6, 4000) * R / math.sin(e)
    b = rng.uniform(-1.6, 1.6, 4000) * R
    pts = a[:, None] * g + b[:, None] * across
    q = np.sqrt(b ** 2 + (a * math.sin(e) + H * math.cos(e)) ** 2)
    inside = ((a - centre) * math.sin(e) / R) ** 2 + (b / R) ** 2 < 1   # the ellipse, as written
    np.testing.assert_array_equal(inside[(q < r_in) | (q > R)], (q < R)[(q < r_in) | (q > R)])
    sure = (q < r_in) | (q > R)
    assert sure.mean() > 0.99 and (q < r_in).sum() > 1000
    vis = ray_visibility(v, f, pts, light)
    np.testing.assert_array_equal(vis[sure], q[sure] > R)


def test_grazing_light_leaves_the_floor_lit_even_in_float32_and_far_away():
    """At 2 degrees the ray from a floor point runs 30 units before it rises 1; float32
    positions 60 units out lie up to 4e-6 off the plane, on either side: the floor is not
    its own occluder (the reference decides what acne is), the sphere still is."""
    sv, sf, r_in = _sphere(R, (0.0, 0.0, H))
    v, f = _join((sv, sf), _floor(size=200.0))
    light = _sun(2.0, azimuth=-90.0)            # from -y, towards the light along -y
    rng = np.random.default_rng(2)
    e = math.radians(2.0)
    # half anywhere 60 units round, half over the long shadow (centre y = h / tan e = 34)
    far = np.c_[np.r_[rng.uniform(-60, 60, 1500), rng.uniform(-0.6, 0.6, 1500)],
                np.r_[rng.uniform(-60, 60, 1500), rng.uniform(16, 52, 1500)], np.zeros(3000)]
    far = far.astype(np.float32)
    jitter = np.nextafter(far[:, 2], np.float32(rng.choice([-1, 1], 3000)))
    pts = np.c_[far[:, :2], jitter].astype(np.float64)
    a, b = -pts[:, 1], pts[:, 0]              # along (towards the light) and across
    q = np.sqrt(b ** 2 + (a * math.sin(e) + H * math.cos(e)) ** 2)
    ahead = a * math.cos(e) - H * math.sin(e) < 0   # the sphere lies towards the light
    shadow = (q < r_in) & ahead
    lit = (q > R) | ~ahead
    vis = ray_visibility(v, f, pts, light)
    assert vis[lit].all() and not vis[shadow].any() and shadow.sum() > 500


@pytest.mark.parametrize("kind", ["directional", "point"])
def test_a_convex_mesh_shadows_itself_exactly_where_its_faces_turn_away(kind):
    """Seen from a point on face f of a closed convex mesh, a ray towards the light
    leaves the solid iff n_f . L > 0, and hits the far side otherwise: the point's own
    triangle is never its occluder, at float32 rounding of positions 5 units out."""
    m = meshes.ico_sphere(radius=1.0, subdivisions=4)
    centre = np.array([5.0, 3.0, 2.0])
    v = m.vertices + centre
    t = v[m.faces]
    pts = t.mean(1).astype(np.float32).astype(np.float64)
    light = Light(kind, (0.3, -0.5, 0.8) if kind == "directional" else (9.0, -4.0, 7.0))
    D, _ = light_rays(pts, light)
    n = m.face_normals
    cos = np.einsum("ij,ij->i", n, D)
    sure = np.abs(cos) > 1e-6
    vis = ray_visibility(v, m.faces, pts, light)
    np.testing.assert_array_equal(vis[sure], cos[sure] > 0)
    assert 0.3 < vis.mean() < 0.7


def test_a_point_light_casts_the_disc_of_similar_triangles():
    """A disc of radius a at height d under a point light at l (height h_l): its shadow
    on z = 0 is the disc of radius a h_l / (h_l - d) centred at
    l_xy + (c_xy - l_xy) h_l / (h_l - d). The disc is a 720-gon (inradius a cos(pi/720))."""
    a, d, n = 0.6, 1.0, 720
    ang = 2 * np.pi * np.arange(n) / n
    c = np.array([0.4, -0.2, d])
    disc_v = np.concatenate([[c], c + a * np.c_[np.cos(ang), np.sin(ang), np.zeros(n)]])
    k = np.arange(n)
    disc_f = np.c_[np.zeros(n, int), 1 + k, 1 + (k + 1) % n]
    v, f = _join((disc_v, disc_f), _floor())
    lpos = np.array([1.5, 0.7, 3.0])
    light = Light("point", tuple(lpos))
    s = lpos[2] / (lpos[2] - d)
    centre = lpos[:2] + (c[:2] - lpos[:2]) * s
    rng = np.random.default_rng(3)
    xy = centre + rng.uniform(-1.6, 1.6, (4000, 2)) * a * s
    rho = np.linalg.norm(xy - centre, axis=1)
    inner, outer = a * s * math.cos(math.pi / n), a * s
    sure = (rho < inner) | (rho > outer)
    vis = ray_visibility(v, f, np.c_[xy, np.zeros(4000)], light)
    np.testing.assert_array_equal(vis[sure], rho[sure] > outer)
    assert (rho < inner).sum() > 1000


def test_a_point_light_sees_only_what_lies_between_it_and_the_point():
    """The shadow of a sphere from a point light: the segment from p to the light comes
    within r of the centre (a conic on the floor). A sphere above the light, or below the
    floor, is past one end of the segment and casts nothing."""
    sv, sf, r_in = _sphere(R, (0.0, 0.0, H))
    above, _, _ = _sphere(R, (0.0, 0.0, 5.0))
    below, _, _ = _sphere(R, (0.0, 0.0, -2.0))
    v, f = _join((sv, sf), (above, sf), (below, sf), _floor())
    lpos = np.array([0.8, 0.3, 3.5])
    light = Light("point", tuple(lpos))
    rng = np.random.default_rng(4)
    pts = np.c_[rng.uniform(-3, 2, 4000), rng.uniform(-2, 2, 4000), np.zeros(4000)]
    c = np.array([0.0, 0.0, H])
    seg = lpos - pts
    t = np.clip(np.einsum("ij,ij->i", c - pts, seg) / np.einsum("ij,ij->i", seg, seg), 0, 1)
    dist = np.linalg.norm(pts + t[:, None] * seg - c, axis=1)
    sure = (dist < r_in) | (dist > R)
    vis = ray_visibility(v, f, pts, light)
    np.testing.assert_array_equal(vis[sure], dist[sure] > R)
    assert (dist < r_in).sum() > 300


def _brute(v, f, O, D, tmax):
    t = v[f]
    hit = np.zeros(len(O), bool)
    for p0, p1, p2 in t:
        e1, e2 = p1 - p0, p2 - p0
        pv = np.cross(D, e2)
        det = pv @ e1
        s = O - p0
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.einsum("ij,ij->i", s, pv) / det
            q = np.cross(s, e1)
            w = np.einsum("ij,ij->i", D, q) / det
            tt = q @ e2 / det
        hit |= (u >= 0) & (w >= 0) & (u + w <= 1) & (tt > 1e-9) & (tt < tmax)
    return hit


def test_the_hierarchy_finds_what_testing_every_triangle_finds():
    """A soup of 300 random triangles (sizes from 0.01 to 1.5 units, so leaves of very
    different size share a tree) and 3000 random points: ray_visibility equals a plain
    loop over all triangles, for both light kinds; so does area_visibility's walk of
    the cones (bounding spheres, not boxes) with a zero-size light."""
    rng = np.random.default_rng(5)
    c = rng.uniform(-3, 3, (300, 1, 3))
    size = np.exp(rng.uniform(math.log(0.01), math.log(1.5), (300, 1, 1)))
    tri = c + size * rng.normal(size=(300, 3, 3))
    v, f = tri.reshape(-1, 3), np.arange(900).reshape(-1, 3)
    pts = rng.uniform(-4, 4, (3000, 3))
    for light in (Light("directional", (0.2, 0.4, 0.9)), Light("point", (0.5, -1.0, 2.0))):
        D, tmax = light_rays(pts, light)
        want = ~_brute(v, f, pts, D, tmax)
        got = ray_visibility(v, f, pts, light, offset=0.0)
        assert (want != got).sum() <= 2     # rays that graze an edge to within rounding
        assert 0.2 < got.mean() < 0.95
        # the cone walk of area_visibility, with a cone of one ray, finds the same hits
        cone = area_visibility(v, f, pts, light, 0.0, samples=1, offset=0.0)
        np.testing.assert_array_equal(cone == 1, got)


# --- soft shadows ---------------------------------------------------------------------

def _fraction_exact(p, light_dir_or_pos, alpha_or_radius, kind, occ_c, occ_r, n=240):
    """The fraction of the light seen from p past the exact sphere (occ_c, occ_r): the
    midpoint rule over the light's cone, uniform in solid angle (u = r^2 in n rings,
    2n angles): directions blocked iff the ray meets the sphere before the light."""
    if kind == "directional":
        w = np.asarray(light_dir_or_pos, float)
        cos_a = math.cos(alpha_or_radius)
        far = np.inf
    else:
        w = np.asarray(light_dir_or_pos, float) - p
        far = np.linalg.norm(w)
        w = w / far
        cos_a = math.sqrt(1 - (alpha_or_radius / far) ** 2)
    u = (np.arange(n) + 0.5) / n
    phi = (np.arange(2 * n) + 0.5) / (2 * n) * 2 * np.pi
    cos_t = 1 - u[:, None] * (1 - cos_a) + 0 * phi
    sin_t = np.sqrt(1 - cos_t ** 2)
    t1 = np.cross(w, [1.0, 0, 0] if abs(w[0]) < 0.9 else [0, 1.0, 0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(w, t1)
    D = (cos_t[..., None] * w + (sin_t * np.cos(phi))[..., None] * t1
         + (sin_t * np.sin(phi))[..., None] * t2).reshape(-1, 3)
    oc = np.asarray(occ_c) - p
    tc = D @ oc
    miss2 = oc @ oc - tc ** 2
    t_hit = tc - np.sqrt(np.maximum(occ_r ** 2 - miss2, 0))
    if kind == "directional":
        t_end = np.inf
    else:
        lc = np.asarray(light_dir_or_pos) - p
        tl = D @ lc
        t_end = tl - np.sqrt(np.maximum(alpha_or_radius ** 2 - (lc @ lc - tl ** 2), 0))
    blocked = (miss2 < occ_r ** 2) & (t_hit > 0) & (t_hit < t_end)
    return 1 - blocked.mean()


def _radius_where(f, lo, hi):
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return (lo + hi) / 2


def test_the_sun_penumbra_has_the_closed_form_width_and_profile():
    """Overhead sun of angular diameter 4 degrees (alpha = 2), sphere r = 0.5 at height
    h = 1.2: a floor point at distance rho sees the sphere's disc (angular radius
    gamma = asin(r / D), D^2 = rho^2 + h^2) at beta = atan(rho / h) from the sun's centre:
    umbra where gamma - beta >= alpha, fully lit where beta - gamma >= alpha. The width
    between is h tan(4 degrees) to first order (d(beta - gamma)/d rho = 1 / h at rho = r).
    The sampled profile (64 stratified rays) is 0 in the umbra, 1 outside, and within the
    sampling error of the exact fraction (midpoint rule, 240 x 480) in between."""
    sv, sf, r_in = _sphere(R, (0.0, 0.0, H))
    v, f = _join((sv, sf), _floor())
    alpha = math.radians(2.0)
    excess = lambda rho: math.atan(rho / H) - math.asin(R / math.hypot(rho, H))
    rho_in = _radius_where(lambda x: excess(x) + alpha, 0.0, 2 * R)
    rho_out = _radius_where(lambda x: excess(x) - alpha, 0.0, 2 * R)
    assert rho_out - rho_in == pytest.approx(H * math.tan(math.radians(4.0)), rel=0.02)
    rho = np.linspace(0.0, 0.8, 161)
    pts = np.c_[rho * 0.6, rho * 0.8, np.zeros_like(rho)]
    got = area_visibility(v, f, pts, Light("directional", (0, 0, 1)), 4.0, samples=64)
    exact = np.array([_fraction_exact(p, (0, 0, 1), alpha, "directional", (0, 0, H), R)
                      for p in pts])
    margin = (R - r_in) * 3   # the tessellated silhouette, on the floor
    assert np.all(got[rho < rho_in - margin] == 0) and got[0] == 0
    assert np.all(got[rho > rho_out + margin] == 1)
    mid = (rho > rho_in + 0.01) & (rho < rho_out - 0.01)
    assert mid.sum() > 10 and np.all((got[mid] > 0) & (got[mid] < 1))
    err = np.abs(got - exact)
    assert err.max() < 0.12 and err[mid].mean() < 0.04


def test_a_sphere_light_penumbra_from_a_point_light():
    """A spherical light of radius 0.3 at height 3.2 over the same sphere: fully lit where
    the angular discs part (beta >= alpha + gamma), umbra where the occluder's disc
    covers the light's (gamma - beta >= alpha); the sampled fraction is within sampling
    error of the exact one, 0 exactly under the centre and 1 far away."""
    sv, sf, r_in = _sphere(R, (0.0, 0.0, H))
    v, f = _join((sv, sf), _floor())
    lpos, size = np.array([0.0, 0.0, 3.2]), 0.3
    light = Light("point", tuple(lpos))
    rho = np.linspace(0.0, 1.2, 121)
    pts = np.c_[rho, np.zeros_like(rho), np.zeros_like(rho)]
    got = area_visibility(v, f, pts, light, size, samples=64, seed=3)
    exact = np.array([_fraction_exact(p, lpos, size, "point", (0, 0, H), R) for p in pts])
    assert got[0] == 0 and exact[0] == 0
    assert got[-1] == 1 and exact[-1] == 1
    err = np.abs(got - exact)
    part = (exact > 0) & (exact < 1)
    assert part.sum() > 10 and err.max() < 0.12 and err[part].mean() < 0.04
    # a zero-size light is the hard shadow
    np.testing.assert_array_equal(area_visibility(v, f, pts, light, 0.0) == 1,
                                  ray_visibility(v, f, pts, light))


def test_area_visibility_is_reproducible_and_seeded():
    sv, sf, _ = _sphere(R, (0.0, 0.0, H), 48, 24)
    v, f = _join((sv, sf), _floor())
    pts = np.c_[np.linspace(0.3, 0.7, 30), np.zeros(30), np.zeros(30)]
    light = Light("directional", (0, 0, 1))
    a = area_visibility(v, f, pts, light, 8.0, seed=7)
    np.testing.assert_array_equal(a, area_visibility(v, f, pts, light, 8.0, seed=7))
    assert not np.array_equal(a, area_visibility(v, f, pts, light, 8.0, seed=8))


# --- the band --------------------------------------------------------------------------

def test_the_penumbra_band_is_the_boundary_dilated_by_a_disc():
    vis = np.ones((40, 50), bool)
    vis[:, :20] = False                    # boundary between columns 19 and 20
    band = penumbra_band(vis, 3)
    cols = np.flatnonzero(band.any(0))
    assert cols.tolist() == list(range(16, 24)) and band[:, 16:24].all()
    spot = np.ones((41, 41))
    spot[20, 20] = 0.5                     # one penumbra pixel: a disc of radius 2.5 round it
    band = penumbra_band(spot, 2.5)
    yy, xx = np.mgrid[:41, :41]
    np.testing.assert_array_equal(band, (yy - 20) ** 2 + (xx - 20) ** 2 <= 6.25)
    mask = np.ones((40, 50), bool)
    mask[:, :20] = False                   # the shadowed side is not a receiver: no boundary
    assert not penumbra_band(vis, 3, mask).any()
    assert penumbra_band(vis, 0).sum() == 80


# --- bad input -------------------------------------------------------------------------

@pytest.mark.parametrize("call, field", [
    (lambda v, f, p, l: ray_visibility(v, f, p[:, :2], l), "points"),
    (lambda v, f, p, l: ray_visibility(v, f + 100, p, l), "faces"),
    (lambda v, f, p, l: ray_visibility(v[:, :2], f, p, l), "vertices"),
    (lambda v, f, p, l: ray_visibility(v, f, p, (0, 0, 1)), "light"),
    (lambda v, f, p, l: ray_visibility(v, f, p * np.nan, l), "points"),
    (lambda v, f, p, l: ray_visibility(v, f, p, l, offset=-1), "offset"),
    (lambda v, f, p, l: area_visibility(v, f, p, l, -1.0), "size"),
    (lambda v, f, p, l: area_visibility(v, f, p, l, 100.0), "size"),
    (lambda v, f, p, l: area_visibility(v, f, p, l, 1.0, samples=0), "samples"),
    (lambda v, f, p, l: area_visibility(v, f, p, l, 1.0, seed=-2), "seed"),
    (lambda v, f, p, l: penumbra_band(np.ones((4, 4)) * 2, 1), "visible"),
    (lambda v, f, p, l: penumbra_band(np.ones(4), 1), "visible"),
    (lambda v, f, p, l: penumbra_band(np.ones((4, 4)), -1), "radius_px"),
    (lambda v, f, p, l: penumbra_band(np.ones((4, 4)), 1, np.ones((3, 4), bool)), "mask"),
])
def test_bad_input_is_one_line_naming_the_field(call, field):
    v, f = _floor()
    with pytest.raises(InputError) as err:
        call(v, f, np.zeros((3, 3)), Light("directional", (0, 0, 1)))
    msg = str(err.value)
    assert msg.startswith(field + ":") and "\n" not in msg


def test_scene_scale_is_the_bounding_box_diagonal():
    v, _ = _floor(size=3.0)
    assert scene_scale(v) == pytest.approx(math.hypot(3.0, 3.0))


def test_disagreement_counts_acne_and_leaks_outside_the_band():
    ref = np.zeros((10, 10), bool)
    ref[:, 5:] = True
    shadow = ref.astype(np.float32)
    shadow[0, 7] = 0.2          # acne
    shadow[1, 2] = 0.9          # leak
    shadow[5, 5] = 0.0          # acne, but in the band
    rec = np.ones((10, 10), bool)
    rec[9] = False              # not a receiver
    shadow[9, 0] = 1.0
    band = penumbra_band(ref, 0.5, rec)
    d = disagreement(shadow, ref, rec, band)
    assert (d["acne"], d["leak"], d["wrong"], d["pixels"]) == (1, 1, 2, 9 * 8)
    assert d["acne_frac"] == pytest.approx(1 / 36) and d["wrong_frac"] == pytest.approx(2 / 72)
    assert disagreement(ref.astype(float), ref, rec)["wrong"] == 0
    with pytest.raises(InputError, match="^band:"):
        disagreement(shadow, ref, rec, band[:5])
