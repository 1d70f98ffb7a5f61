"""cltex.raycast against an independent float64 brute force and against closed forms.

Brute force: every ray against every triangle, the 3 x 3 system O + t D = p0 + u e1 + v e2
solved by numpy.linalg.solve in float64 (not Moller and Trumbore), the least t > 0 with
u, v >= 0, u + v <= 1. The numpy backend is float64 too and must match it to the float32
rounding of its results; Embree works in float32 (module docstring): t and the hit position within 1e-5 of
the scene's diagonal, barycentrics within 1e-4 away from grazing incidence, and a ray
whose reference hit is within 1e-4 (barycentric) of an edge may name the face beside it
or, on a silhouette edge, miss.

Ambient occlusion, closed forms for the cosine-weighted visible fraction of a point's
hemisphere:
  (a) the bottom of an open hemispherical bowl of radius R sees the opening's rim at 45
      degrees from its normal: sin^2(45) = 1/2 (the mesh's rim is a polygon inscribed in
      the circle, so the exact value for the mesh lies in [sin^2(a_in), 1/2] with
      tan(a_in) = cos(pi / segments));
  (b) a point on a floor at distance d from a wall of height H and infinite length: the
      wall's view factor, by the two-dimensional (crossed-string) form for an infinitely
      long surface, F = (sin(phi_2) - sin(phi_1)) / 2 with phi measured from the floor's
      normal in the cross-section: the wall spans phi from atan(d / H) to 90 degrees, so
      F = (1 - d / sqrt(d^2 + H^2)) / 2 and the visible fraction is 1 - F. The test wall
      is 2L long; the part beyond |y| > L would add at most d H^2 / (3 pi L^3) to F
      (2e-7 at L = 100).
Tolerance: the stratified estimator's variance is at most the binomial p (1 - p) / N (one
ray per stratum), so M replicas' mean is within 4 sqrt(p (1 - p) / (N M)) of the exact
value (a 4-sigma bound), and the error must shrink as N grows."""

import math

import numpy as np
import pytest

from cltex import mesh as meshes
from cltex import raycast
from cltex.errors import InputError
from cltex.raycast import Hits, RayCaster, ambient_occlusion

BACKENDS = ["numpy", pytest.param("embree", marks=pytest.mark.skipif(
    not raycast.embree_available(), reason="embreex is not installed"))]


def _embree():
    pytest.importorskip("embreex")


# --- meshes ------------------------------------------------------------------------

def _blob(subdivisions=3, seed=3):
    """A displaced icosphere (not convex) and a box through it: a small mixed mesh."""
    s = meshes.ico_sphere(radius=1.0, subdivisions=subdivisions)
    rng = np.random.default_rng(seed)
    v = s.vertices * rng.uniform(0.8, 1.2, (len(s.vertices), 1))
    b = meshes.box(size=(0.6, 2.6, 0.5), center=(0.3, 0.0, 0.2))
    return np.concatenate([v, b.vertices]), np.concatenate([s.faces, b.faces + len(v)])


def bowl_mesh(radius=1.0, segments=64, rings=24):
    """The lower half of a sphere of ``radius`` centred at (0, 0, R): the bottom at the
    origin, the rim (a circle of radius R at height R) open."""
    th = np.linspace(0, np.pi / 2, rings + 1)[1:]
    ph = np.arange(segments) * 2 * np.pi / segments
    T, P = np.meshgrid(th, ph, indexing="ij")
    ring = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), 1 - np.cos(T)], -1) * radius
    v = np.concatenate([[[0.0, 0.0, 0.0]], ring.reshape(-1, 3)])
    idx = 1 + np.arange(rings * segments).reshape(rings, segments)
    nxt = np.roll(idx, -1, axis=1)
    fan = np.stack([np.zeros(segments, int), idx[0], nxt[0]], 1)
    quads = [np.stack([idx[:-1], idx[1:], nxt[1:]], -1).reshape(-1, 3),
             np.stack([idx[:-1], nxt[1:], nxt[:-1]], -1).reshape(-1, 3)]
    return v, np.concatenate([fan] + quads)


def wall_mesh(d, H, L=100.0):
    """A floor (z = 0, x in [-L, d]) and a wall (x = d, z in [0, H]), both 2L long in y."""
    v = np.array([[-L, -L, 0], [d, -L, 0], [d, L, 0], [-L, L, 0],
                  [d, -L, 0], [d, L, 0], [d, L, H], [d, -L, H]], np.float64)
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    return v, f


def wall_visible(d, H):
    """The closed form (b): the visible fraction of a floor point at d from the wall."""
    return 1 - 0.5 * (1 - d / math.sqrt(d * d + H * H))


# --- the reference -----------------------------------------------------------------

def _brute(v, f, o, d, tmax=None):
    """(face, t, bary) of the nearest hit by solving every ray-triangle system (float64)."""
    tri = v[f].astype(np.float64)
    n = len(o)
    face = np.full(n, -1)
    t_best = np.full(n, np.inf) if tmax is None else np.asarray(tmax, np.float64).copy()
    bary = np.zeros((n, 3))
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    for a in range(0, n, 64):
        oc, dc = o[a:a + 64], d[a:a + 64]
        M = np.stack([-np.broadcast_to(dc[:, None], (len(oc), len(f), 3)),
                      np.broadcast_to(e1, (len(oc), len(f), 3)),
                      np.broadcast_to(e2, (len(oc), len(f), 3))], -1)
        det = np.linalg.det(M)
        sing = np.abs(det) < 1e-14
        M[sing] = np.eye(3)
        rhs = oc[:, None] - tri[None, :, 0]
        x = np.linalg.solve(M, rhs[..., None])[..., 0]
        t, u, w = x[..., 0], x[..., 1], x[..., 2]
        ok = ~sing & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0) & (t < t_best[a:a + 64, None])
        t = np.where(ok, t, np.inf)
        j = np.argmin(t, 1)
        tj = t[np.arange(len(oc)), j]
        hit = np.isfinite(tj)
        idx = a + np.flatnonzero(hit)
        face[idx], t_best[idx] = j[hit], tj[hit]
        uj, wj = u[np.arange(len(oc)), j][hit], w[np.arange(len(oc)), j][hit]
        bary[idx] = np.stack([1 - uj - wj, uj, wj], 1)
    t_best[face < 0] = np.inf
    return face, t_best, bary


def _random_rays(n, seed=0, reach=3.0):
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o *= reach / np.linalg.norm(o, axis=1, keepdims=True)
    d = rng.uniform(-1.2, 1.2, (n, 3)) - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def _edge_margin(bary):
    return bary.min(1)


@pytest.fixture(scope="module")
def blob():
    v, f = _blob()
    o, d = _random_rays(1500)
    return v, f, o, d, _brute(v, f, o, d)


# --- first_hit and occluded -------------------------------------------------------------

@pytest.mark.parametrize("backend", BACKENDS)
def test_first_hit_matches_brute_force(blob, backend):
    v, f, o, d, (face, t, bary) = blob
    c = RayCaster(v, f, backend=backend)
    assert c.backend == backend
    h = c.first_hit(o, d)
    assert h.face.dtype == np.int32 and h.bary.dtype == np.float32 and h.t.dtype == np.float32
    hit = face >= 0
    assert 0.3 < hit.mean() < 0.9                       # the rays do both
    assert np.isinf(h.t[~h.hit]).all() and (h.bary[~h.hit] == 0).all()
    np.testing.assert_allclose(h.bary[h.hit].sum(1), 1, atol=1e-6)
    scale = c.scale
    if backend == "numpy":
        assert (h.face == face).all()
        # float64 inside, float32 out: the rounding of the result (2^-24 relative)
        assert (np.abs(h.t[hit] - t[hit]) <= 1e-9 * scale + 1.2e-7 * t[hit]).all()
        np.testing.assert_allclose(h.bary[hit], bary[hit], atol=2e-7)
        return
    near_edge = np.zeros(len(o), bool)
    near_edge[hit] = _edge_margin(bary[hit]) < 1e-4
    assert (h.hit == hit)[~near_edge].all()
    same = hit & h.hit & (h.face == face)
    assert ((h.face == face) | near_edge).all() and same.sum() > 0.99 * hit.sum()
    both = hit & h.hit
    np.testing.assert_allclose(h.t[both], t[both], rtol=0, atol=1e-5 * scale)
    tri = v[f]
    pos = lambda ff, bb: np.einsum("ij,ijk->ik", bb, tri[ff])   # noqa: E731
    err = np.linalg.norm(pos(h.face[both], h.bary[both]) - pos(face[both], bary[both]), axis=1)
    assert err.max() <= 1e-5 * scale
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    steep = same & (np.abs(np.einsum("ij,ij->i", n[np.maximum(face, 0)], d)) > 0.1)
    np.testing.assert_allclose(h.bary[steep], bary[steep], atol=1e-4)


@pytest.mark.parametrize("backend", BACKENDS)
def test_tmax_and_occluded(blob, backend):
    v, f, o, d, (face, t, _) = blob
    c = RayCaster(v, f, backend=backend)
    rng = np.random.default_rng(5)
    hit = face >= 0
    tmax = np.where(hit, t * rng.uniform(0.5, 1.5, len(t)), rng.uniform(0, 6, len(t)))
    want = hit & (t < tmax)
    clear = ~hit | (np.abs(tmax - t) > 1e-4 * c.scale)  # float32 cannot split closer ones
    h = c.first_hit(o, d, tmax)
    occ = c.occluded(o, d, tmax)
    assert (h.hit == want)[clear].all() and (occ == want)[clear].all()
    assert (h.t[h.hit] < tmax[h.hit]).all()
    # scalar tmax and None; tmax 0 never hits
    assert (c.occluded(o, d, 2.0) == (hit & (t < 2.0)))[np.abs(t - 2.0) > 1e-4].all()
    assert (c.occluded(o, d) == hit).all() and not c.occluded(o, d, 0.0).any()
    assert not c.first_hit(o, d, np.zeros(len(o))).hit.any()


def test_backends_agree():
    _embree()
    v, f = _blob(subdivisions=4, seed=8)
    o, d = _random_rays(20000, seed=9)
    ce = RayCaster(v, f, backend="embree")
    a, b = ce.first_hit(o, d), RayCaster(v, f, backend="numpy").first_hit(o, d)
    assert (a.face == b.face).mean() > 0.999
    both = a.hit & b.hit
    assert np.abs(a.t[both] - b.t[both]).max() < 1e-5 * ce.scale
    assert (ce.occluded(o, d) == b.hit).mean() > 0.999


def test_embree_threads_change_nothing(monkeypatch):
    _embree()
    v, f = _blob()
    o, d = _random_rays(30000, seed=2)
    c = RayCaster(v, f, backend="embree")
    monkeypatch.setattr(raycast, "THREADS", 1)
    one = c.first_hit(o, d)
    monkeypatch.setattr(raycast, "THREADS", 2)
    monkeypatch.setattr(raycast, "RAY_BLOCK", 4096)      # many blocks over the threads
    two = c.first_hit(o, d)
    assert (one.face == two.face).all() and (one.t == two.t).all() and (one.bary == two.bary).all()


@pytest.mark.parametrize("backend", BACKENDS)
def test_rays_starting_on_a_surface(backend):
    """Rays from the centres of a convex mesh's faces: outwards they meet nothing; inwards
    from an origin 1e-5 scale inside, the far side at the brute force's distance; from the
    surface itself, either that or the own face at t ~ 0 (module docstring)."""
    s = meshes.ico_sphere(radius=1.0, subdivisions=2)
    v, f = s.vertices, s.faces
    c = RayCaster(v, f, backend=backend)
    tri = v[f]
    p = tri.mean(1)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    eps = 1e-5 * c.scale
    assert not c.occluded(p + eps * n, n).any() and not c.first_hit(p + eps * n, n).hit.any()
    rng = np.random.default_rng(0)
    d = -n + 0.5 * np.cross(n, rng.normal(size=n.shape))   # inwards, tilted
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    face, t, _ = _brute(v, f, p - eps * n, d)
    h = c.first_hit(p - eps * n, d)
    assert (h.face == face).all() and (h.face != np.arange(len(f))).all()
    np.testing.assert_allclose(h.t, t, atol=1e-5 * c.scale)
    h0 = c.first_hit(p, d)
    own = h0.face == np.arange(len(f))
    assert (h0.t[own] < 1e-5 * c.scale).all()
    assert (h0.face[~own] == face[~own]).all()


def test_hits_is_frozen():
    h = Hits(np.array([0, -1], np.int32), np.zeros((2, 3), np.float32), np.zeros(2, np.float32))
    assert h.hit.tolist() == [True, False]
    with pytest.raises(AttributeError):
        h.face = None


# --- ambient occlusion ----------------------------------------------------------------

def _replicas(backend, v, f, p, n, rays, m, seed=0, **kw):
    c = RayCaster(v, f, backend=backend)
    ao = ambient_occlusion(c, np.tile(p, (m, 1)), np.tile(n, (m, 1)), rays, seed=seed, **kw)
    assert ao.dtype == np.float32 and ao.shape == (m,)
    assert np.allclose(ao * rays, np.round(ao * rays), atol=1e-3)    # a count of N rays
    return ao.astype(np.float64)


@pytest.mark.parametrize("backend", BACKENDS)
def test_ao_bowl_bottom_sees_half(backend):
    v, f = bowl_mesh(segments=64, rings=24)
    lo, hi = math.sin(math.atan(math.cos(math.pi / 64))) ** 2, 0.5
    rms = {}
    for rays, m in ((16, 256), (1024, 64)):
        ao = _replicas(backend, v, f, [0, 0, 0], [0, 0, 1], rays, m)
        sigma = math.sqrt(0.25 / (rays * m))
        assert lo - 4 * sigma <= ao.mean() <= hi + 4 * sigma, (rays, ao.mean())
        rms[rays] = math.sqrt(np.mean((ao - 0.5) ** 2))
        assert rms[rays] <= 1.5 * math.sqrt(0.25 / rays)    # at most a binomial's spread
    assert rms[1024] < rms[16] / 5


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("d,H", [(1.0, 1.5), (0.4, 2.0), (3.0, 0.5)])
def test_ao_floor_beside_a_wall(backend, d, H):
    v, f = wall_mesh(d, H)
    p = wall_visible(d, H)
    ao = _replicas(backend, v, f, [0, 0, 0], [0, 0, 1], 256, 64)
    assert abs(ao.mean() - p) <= 4 * math.sqrt(p * (1 - p) / (256 * 64)) + 1e-6, (ao.mean(), p)


@pytest.mark.parametrize("backend", BACKENDS)
def test_ao_distance_limit(backend):
    d, H = 1.0, 1.5
    v, f = wall_mesh(d, H)
    c = RayCaster(v, f, backend=backend)
    P, N = np.zeros((50, 3)), np.tile([0.0, 0, 1], (50, 1))
    assert (ambient_occlusion(c, P, N, 64, distance=0.95 * d) == 1).all()   # the wall is beyond
    full = ambient_occlusion(c, P, N, 64)
    assert (ambient_occlusion(c, P, N, 64, distance=1e4) == full).all()
    assert (ambient_occlusion(c, P, N, 64, distance=0) == full).all()
    mid = ambient_occlusion(c, P, N, 64, distance=1.5)
    assert (mid >= full).all() and mid.mean() > full.mean() and mid.mean() < 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_ao_convex_is_one_and_deterministic(backend):
    """On a closed convex mesh every ray from a face (its own normal) escapes: exactly 1,
    at face centres and at the corners, where the rays pass next to the neighbours."""
    s = meshes.ico_sphere(radius=2.0, subdivisions=3)
    c = RayCaster(s.vertices, s.faces, backend=backend)
    tri = s.vertices[s.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    pts = np.concatenate([tri.mean(1), tri[:, 0]]).astype(np.float32)   # float32 positions
    nn = np.concatenate([n, n])
    assert (ambient_occlusion(c, pts, nn, 16) == 1).all()
    # inside the sphere, facing inwards: everything is occluded
    assert (ambient_occlusion(c, tri.mean(1), -n, 16, offset=1e-4) == 0).all()
    v, f = wall_mesh(1.0, 1.5)
    cw = RayCaster(v, f, backend=backend)
    P, N = np.zeros((40, 3)), np.tile([0.0, 0, 1], (40, 1))
    a = ambient_occlusion(cw, P, N, 64, seed=4)
    assert (a == ambient_occlusion(cw, P, N, 64, seed=4)).all()
    assert (a != ambient_occlusion(cw, P, N, 64, seed=5)).any()
    # a point's rays depend on its row, not on how many points come with it
    assert (ambient_occlusion(cw, P[:7], N[:7], 64, seed=4) == a[:7]).all()


@pytest.mark.parametrize("backend", BACKENDS)
def test_blocks_change_nothing(monkeypatch, backend):
    """Rays cast in blocks of RAY_BLOCK, AO points RAY_BLOCK // N at a time: small blocks
    give the same answers (the jitter is drawn in point order, whatever the blocks)."""
    v, f = wall_mesh(1.0, 1.5)
    c = RayCaster(v, f, backend=backend)
    P, N = np.zeros((40, 3)), np.tile([0.0, 0, 1], (40, 1))
    o, d = _random_rays(3000, seed=4)
    whole, ao = c.first_hit(o, d), ambient_occlusion(c, P, N, 64, seed=2)
    monkeypatch.setattr(raycast, "RAY_BLOCK", 3 * 64 + 5)
    part = c.first_hit(o, d)
    assert (part.face == whole.face).all() and (part.t == whole.t).all()
    assert (ambient_occlusion(c, P, N, 64, seed=2) == ao).all()


def test_auto_without_embree(monkeypatch):
    monkeypatch.setattr(raycast, "embree_available", lambda: False)
    v, f = wall_mesh(1.0, 1.5)
    assert RayCaster(v, f).backend == "numpy"
    with pytest.raises(InputError, match="^backend: expected"):
        RayCaster(v, f, backend="embree")


def test_grid_is_n_strata():
    for n in (1, 2, 7, 8, 16, 60, 64, 97, 1024):
        a, b = raycast._grid(n)
        assert a * b == n and a <= b and a <= math.isqrt(n)


# --- bad input --------------------------------------------------------------------

def test_bad_input_names_the_argument():
    v, f = _blob(subdivisions=1)
    c = RayCaster(v, f, backend="numpy")
    o, d = _random_rays(4)
    cases = [
        (lambda: RayCaster(v[:, :2], f), "vertices"),
        (lambda: RayCaster(v, f + len(v)), "faces"),
        (lambda: RayCaster(v, f.astype(float)), "faces"),
        (lambda: RayCaster(np.where(v == v[0], np.nan, v), f), "vertices"),
        (lambda: RayCaster(v, f, backend="optix"), "backend"),
        (lambda: c.first_hit(o[:, :2], d), "origins"),
        (lambda: c.first_hit(o, d[:3]), "directions"),
        (lambda: c.first_hit(o, 2 * d), "directions"),
        (lambda: c.occluded(np.where(o == o[0, 0], np.inf, o), d), "origins"),
        (lambda: c.occluded(o, d, -1.0), "tmax"),
        (lambda: c.occluded(o, d, np.array([1.0, np.nan, 1, 1])), "tmax"),
        (lambda: c.occluded(o, d, np.ones(3)), "tmax"),
        (lambda: c.occluded(o, d, "far"), "tmax"),
        (lambda: ambient_occlusion(c, o, d, 0), "rays"),
        (lambda: ambient_occlusion(c, o, d, 2.5), "rays"),
        (lambda: ambient_occlusion(c, o, 3 * d, 4), "normals"),
        (lambda: ambient_occlusion(c, o, d[:2], 4), "normals"),
        (lambda: ambient_occlusion(c, o, d, 4, distance=-1), "distance"),
        (lambda: ambient_occlusion(c, o, d, 4, offset=-1), "offset"),
        (lambda: ambient_occlusion(c, o, d, 4, seed=-1), "seed"),
        (lambda: ambient_occlusion((v, f), o, d, 4), "caster"),
    ]
    for call, name in cases:
        with pytest.raises(InputError) as e:
            call()
        msg = str(e.value)
        assert msg.startswith(f"{name}: expected") and "\n" not in msg, msg
    # tmax inf is a number the caller may mean
    assert c.occluded(o, d, np.inf).shape == (4,)
    assert c.first_hit(np.zeros((0, 3)), np.zeros((0, 3))).face.shape == (0,)
