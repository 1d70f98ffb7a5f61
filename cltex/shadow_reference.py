"""float64 ray-cast visibility: the ground truth the shadow maps are measured against.

Slow and obvious next to a shadow map, but exact for the triangles given: a point is lit
by a light when the segment from it towards the light hits no triangle (Moller and
Trumbore 1997, "Fast, minimum storage ray-triangle intersection", in float64).

    directional light: the ray p + t L, t in (0, inf), L = ``light.vector`` (unit, towards
                       the light)
    point light:       the segment p + t (c - p) / |c - p|, t in (0, |c - p|), c its position

Self-intersection. The points lie on the mesh (a G-buffer's positions, in float32), so the
ray leaves the point's own triangle at t ~ 0, on the wrong side by its rounding error. A
hit is the point's own surface, not an occluder, when it lies within ``offset`` x the
scene scale (the diagonal of the vertices' bounding box) of the point *measured
perpendicular to the hit triangle's plane*: t |n . D| <= offset scale. A t threshold would
grow as 1 / sin(elevation) under grazing light, exactly where acne is judged; the
perpendicular distance does not. Default 1e-6: the default scene (scale 170) excludes
hits within 1.7e-4 world units, 50x the float32 rounding of a position 60 units away
(3.6e-6), and treats as lit only the floor within 0.016 units (2 pixels at 512 x 512) of
a sphere's contact point, which the sphere itself hides from the camera. Everything
farther is an occluder, so a shadow map that darkens a lit point is acne by this
reference's decision, not by a bias it shares. On a closed convex mesh a point on face f
is lit exactly where n_f . L > 0 (tests/test_shadow_reference.py).

Soft shadows (``area_visibility``): the fraction of the light's solid angle seen from the
point, by stratified sampling of the cone it subtends (a disc of uniform radiance):
directional of angular diameter ``size`` degrees, or a sphere of radius ``size`` around
a point light (its disc facing the point; rays end on the sphere's near side).

Speed: a bounding-volume hierarchy built in NumPy (triangles sorted along a Morton curve,
leaves of ``LEAF`` triangles, ``BRANCH`` children per node), traversed breadth first for
all rays of a chunk at once (pairs of ray and node), ``CHUNK`` rays at a time so memory
stays bounded; the floor's big triangles have a hierarchy of their own. An extended light
walks it once per point with the cone of its samples (bounding spheres), then tests every
sample ray against only the triangles found: a point whose cone meets nothing is lit
without a ray. On the default scene (18050 triangles) at 512 x 512, one core: about 1e5
points/s for ``ray_visibility``, 1.4e4 points/s (64 rays each) for ``area_visibility``
(bench/shadow.py measures it).
"""

from __future__ import annotations

import math

import numpy as np

from .checks import array, fail, integer, number

__all__ = ["ray_visibility", "area_visibility", "penumbra_band", "disagreement", "light_rays",
           "scene_scale", "Hierarchy", "Scene", "moller_trumbore", "onb", "concentric",
           "LEAF", "BRANCH", "CHUNK", "DEFAULT_OFFSET"]

LEAF = 2           # triangles per leaf (2, 4, 8, 16: 98k, 90k, 61k, 38k points/s on the default scene)
BRANCH = 4          # children per inner node
CHUNK = 16384       # rays traversed together
DEFAULT_OFFSET = 1e-6


# --- input -----------------------------------------------------------------------

def _mesh(vertices, faces):
    v = array("vertices", vertices, ndim=2, last=3, kinds="fiu", min_size=3).astype(np.float64)
    f = array("faces", faces, ndim=2, last=3, kinds="iu", min_size=3)
    if f.min() < 0 or f.max() >= len(v):
        raise fail("faces", f"vertex indices in 0..{len(v) - 1}", f"{f.min()}..{f.max()}")
    return v, f.astype(np.int64)


def _points(points):
    return array("points", points, ndim=2, last=3, kinds="fiu").astype(np.float64)


def _light(light):
    from .shade import Light

    if not isinstance(light, Light):
        raise fail("light", "a cltex.shade.Light", type(light).__name__)
    return light.kind, np.asarray(light.vector, np.float64)


def scene_scale(vertices) -> float:
    """The diagonal of the vertices' bounding box: what ``offset`` is relative to."""
    v = np.asarray(vertices, np.float64)
    return float(np.linalg.norm(v.max(0) - v.min(0))) or 1.0


# --- the hierarchy ---------------------------------------------------------------

def _morton(q):
    """Interleaved bits of three 10-bit integer columns (Karras 2012's expandBits)."""
    q = q.astype(np.uint64)
    out = np.zeros(len(q), np.uint64)
    for bit in range(10):
        for axis in range(3):
            out |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return out


class Hierarchy:
    """Triangles in Morton order, padded to whole leaves (the last one repeated: a
    duplicate changes no any-hit answer), and per level the boxes of groups of BRANCH
    nodes, levels[0] the leaves' boxes, levels[-1] the single root. Each level is padded
    to a whole number of parents with empty boxes past ``counts[level]``, never entered.
    ``order[k]``: the row of ``tri`` that slot k holds (cltex.raycast's nearest hit)."""

    def __init__(self, tri, scale):
        cent = tri.mean(1)
        lo, hi = cent.min(0), cent.max(0)
        q = np.clip((cent - lo) / np.maximum(hi - lo, 1e-300) * 1023, 0, 1023).astype(np.int64)
        order = np.argsort(_morton(q), kind="stable")
        nleaf = -(-len(tri) // LEAF)
        order = np.concatenate([order, np.full(nleaf * LEAF - len(order), order[-1])])
        self.order = order
        t = tri[order]
        self.p0 = t[:, 0]
        self.e1 = t[:, 1] - t[:, 0]
        self.e2 = t[:, 2] - t[:, 0]
        # |e1 x e2|: the perpendicular distance of a hit is t |det| / this
        cross = np.cross(self.e1, self.e2)
        self.area2 = np.linalg.norm(cross, axis=1)
        self.normal = cross / np.where(self.area2 > 0, self.area2, 1.0)[:, None]
        self.centre = t.mean(1)                                   # bounding spheres
        self.radius = np.linalg.norm(t - self.centre[:, None], axis=2).max(1)
        pad = 1e-9 * scale   # boxes a hair larger than their triangles: no slab test misses
        box_lo = t.min(1).reshape(nleaf, LEAF, 3).min(1) - pad
        box_hi = t.max(1).reshape(nleaf, LEAF, 3).max(1) + pad
        self.levels, self.counts = [], []
        while True:
            n = len(box_lo)
            self.counts.append(n)
            m = -(-n // BRANCH) * BRANCH if n > 1 else 1
            box_lo = np.concatenate([box_lo, np.full((m - n, 3), np.inf)])
            box_hi = np.concatenate([box_hi, np.full((m - n, 3), -np.inf)])
            self.levels.append((box_lo, box_hi))
            if m == 1:
                break
            box_lo = box_lo.reshape(-1, BRANCH, 3).min(1)
            box_hi = box_hi.reshape(-1, BRANCH, 3).max(1)

    def cone_pairs(self, P, W, sin_a, reach, tau):
        """(point, triangle) index pairs that a ray of the cone from P[i] around the unit
        W[i] of half-angle asin(sin_a[i]) (up to distance reach[i]) may hit: nodes by their
        boxes' bounding spheres, triangles by theirs. A triangle whose plane passes within
        ``tau`` of P[i] while the whole cone lies on one side of it (|n . W| > sin_a)
        is left out: every hit on it would be the point's own surface (t |n . D| <= tau)."""
        cos_a = np.sqrt(1 - sin_a * sin_a)
        pt = np.arange(len(P))
        node = np.zeros(len(P), np.int64)
        for level in range(len(self.levels) - 1, -1, -1):
            lo, hi = self.levels[level]
            real = node < self.counts[level]
            pt, node = pt[real], node[real]
            keep = _cone_meets_sphere(P[pt], W[pt], sin_a[pt], cos_a[pt], reach[pt],
                                      (lo[node] + hi[node]) / 2,
                                      np.linalg.norm(hi[node] - lo[node], axis=1) / 2)
            pt, node = pt[keep], node[keep]
            k = BRANCH if level > 0 else LEAF
            pt = np.repeat(pt, k)
            node = (node[:, None] * k + np.arange(k)).ravel()
        keep = _cone_meets_sphere(P[pt], W[pt], sin_a[pt], cos_a[pt], reach[pt],
                                  self.centre[node], self.radius[node])
        pt, node = pt[keep], node[keep]
        n = self.normal[node]
        own = ((np.abs(np.einsum("ij,ij->i", n, P[pt] - self.p0[node])) <= tau)
               & (np.abs(np.einsum("ij,ij->i", n, W[pt])) > sin_a[pt]))
        pt, node = pt[~own], node[~own]
        order = np.unique(pt * len(self.p0) + node)     # duplicates of the padding, once
        return order // len(self.p0), order % len(self.p0)

    def occluded(self, O, D, tmax, tau):
        """(n,) bool: the ray O + t D (D unit) hits a triangle at t in (0, tmax) whose
        plane is more than ``tau`` from O (t |n . D| > tau)."""
        out = np.zeros(len(O), bool)
        for a in range(0, len(O), CHUNK):
            b = min(a + CHUNK, len(O))
            out[a:b] = self._occluded(O[a:b], D[a:b], tmax[a:b], tau)
        return out

    def _occluded(self, O, D, tmax, tau):
        ray, node = self.candidates(O, D, tmax)
        hit = _moller_trumbore(O[ray], D[ray], self.p0[node], self.e1[node], self.e2[node],
                               self.area2[node], tmax[ray], tau)
        out = np.zeros(len(O), bool)
        out[ray[hit]] = True
        return out

    def candidates(self, O, D, tmax):
        """(ray, slot) index pairs: the triangles in the leaves whose boxes the ray
        O[ray] + t D[ray] enters at a t in [0, tmax[ray]] (one chunk of rays: callers
        bound len(O), as ``occluded`` does with CHUNK)."""
        n = len(O)
        with np.errstate(divide="ignore"):
            inv = 1.0 / np.where(D == 0.0, 1e-300, D)
        ray = np.arange(n)
        node = np.zeros(n, np.int64)
        for level in range(len(self.levels) - 1, -1, -1):
            lo, hi = self.levels[level]
            o, iv = O[ray], inv[ray]
            with np.errstate(invalid="ignore"):   # an empty box: inf - inf
                t1 = (lo[node] - o) * iv
                t2 = (hi[node] - o) * iv
            lo_t, hi_t = np.minimum(t1, t2), np.maximum(t1, t2)
            # per column, not .max(1): NumPy's reductions over a 3-long axis cost 2x
            near = np.maximum(np.maximum(lo_t[:, 0], lo_t[:, 1]), lo_t[:, 2])
            far = np.minimum(np.minimum(hi_t[:, 0], hi_t[:, 1]), hi_t[:, 2])
            keep = (near <= far) & (far >= 0.0) & (near <= tmax[ray]) & (node < self.counts[level])
            ray, node = ray[keep], node[keep]
            k = BRANCH if level > 0 else LEAF
            ray = np.repeat(ray, k)
            node = (node[:, None] * k + np.arange(k)).ravel()
        return ray, node


def _cone_meets_sphere(p, w, sin_a, cos_a, reach, c, rho):
    """(m,) bool, conservative: the cone from p around unit w of half-angle a, cut at
    distance ``reach``, may meet the ball (c, rho): p inside it, or the angle between w
    and c - p at most a + asin(rho / |c - p|), and the ball within reach."""
    v = c - p
    d = np.linalg.norm(v, axis=1)
    inside = d <= rho
    sd = np.where(inside, 1.0, d)
    sin_b = np.minimum(rho / sd, 1.0)
    cos_b = np.sqrt(1 - sin_b * sin_b)
    # angle <= a + b as cosines: a <= 45 and b <= 90 degrees, so a + b < 180 (acos monotone)
    cos_ab = cos_a * cos_b - sin_a * sin_b
    cos_v = np.einsum("ij,ij->i", v, w) / sd
    return inside | ((cos_v >= cos_ab - 1e-12) & (d - rho <= reach))


def moller_trumbore(o, d, p0, e1, e2):
    """(ok, u, v, t, det), each (m,): ray o + t d against the plane of triangle (p0,
    p0 + e1, p0 + e2) (float64); ``ok`` where the ray is not parallel to it, and there
    o + t d = (1 - u - v) p0' + u p1' + v p2' (the corners p0, p0 + e1, p0 + e2)."""
    pvec = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    ok = np.abs(det) > 1e-300
    inv = 1.0 / np.where(ok, det, 1.0)
    s = o - p0
    u = np.einsum("ij,ij->i", s, pvec) * inv
    qvec = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, qvec) * inv
    t = np.einsum("ij,ij->i", e2, qvec) * inv
    return ok, u, v, t, det


def _moller_trumbore(o, d, p0, e1, e2, area2, tmax, tau):
    """(m,) bool: ray o + t d crosses triangle (p0, p0 + e1, p0 + e2) at a t in (0, tmax)
    with perpendicular distance t |det| / area2 > tau (float64, edges inclusive)."""
    ok, u, v, t, det = moller_trumbore(o, d, p0, e1, e2)
    return (ok & (u >= 0.0) & (v >= 0.0) & (u + v <= 1.0) & (t > 0.0) & (t < tmax)
            & (t * np.abs(det) > tau * area2))


class Scene:
    """The triangles as two hierarchies: the big ones (box diagonal over 1/32 of the
    scene: a floor of two triangles) and the rest. A big triangle in a leaf with small
    ones makes that leaf's box, and its ancestors', as big as the floor, so every ray
    would walk down to it; apart, the small triangles' boxes stay tight. ``faces[i]``:
    the rows of ``f`` that ``parts[i]`` holds (its ``order`` indexes these)."""

    def __init__(self, v, f):
        self.scale = scene_scale(v[np.unique(f)])
        tri = v[f]
        big = np.linalg.norm(tri.max(1) - tri.min(1), axis=1) > self.scale / 32
        sels = [sel for sel in (big, ~big) if sel.any()]
        self.parts = [Hierarchy(tri[sel], self.scale) for sel in sels]
        self.faces = [np.flatnonzero(sel) for sel in sels]

    def occluded(self, O, D, tmax, tau):
        out = self.parts[0].occluded(O, D, tmax, tau)
        for part in self.parts[1:]:
            rest = np.flatnonzero(~out)
            out[rest] = part.occluded(O[rest], D[rest], tmax[rest], tau)
        return out


def _hierarchy(v, f):
    s = Scene(v, f)
    return s, s.scale


# --- visibility --------------------------------------------------------------------

def light_rays(points, light):
    """(D (N, 3) unit directions towards the light, tmax (N,)) of each point: directional
    ``light.vector`` to infinity; point towards its position, up to its distance (a point
    at the light's position gets tmax 0: lit)."""
    pts = _points(points)
    kind, vec = _light(light)
    if kind == "directional":
        return np.broadcast_to(vec, pts.shape).copy(), np.full(len(pts), np.inf)
    d = vec - pts
    dist = np.linalg.norm(d, axis=1)
    safe = np.where(dist > 0, dist, 1.0)[:, None]
    return d / safe, dist


def ray_visibility(vertices, faces, points, light, *, offset: float = DEFAULT_OFFSET) -> np.ndarray:
    """(N,) bool: True where the segment from ``points[i]`` towards ``light`` (a
    ``cltex.shade.Light``) hits no triangle. ``offset``: hits within offset x scene scale
    of the point, perpendicular to the hit triangle, are its own surface (module docstring)."""
    v, f = _mesh(vertices, faces)
    pts = _points(points)
    off = number("offset", offset, 0.0, 1.0)
    D, tmax = light_rays(pts, light)
    bvh, scale = _hierarchy(v, f)
    return ~bvh.occluded(pts, D, tmax, off * scale)


def onb(w):
    """Two unit vectors completing each unit row of ``w`` to a right-handed basis
    (Duff et al. 2017, "Building an orthonormal basis, revisited")."""
    sign = np.where(w[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + w[:, 2])
    b = w[:, 0] * w[:, 1] * a
    t = np.stack([1 + sign * w[:, 0] ** 2 * a, sign * b, -sign * w[:, 0]], 1)
    s = np.stack([b, sign + w[:, 1] ** 2 * a, -w[:, 1]], 1)
    return t, s


def concentric(u1, u2):
    """Shirley and Chiu's concentric map of the unit square onto the unit disc: (r, phi)."""
    a, b = 2 * u1 - 1, 2 * u2 - 1
    first = np.abs(a) > np.abs(b)
    r = np.where(first, a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(first, (np.pi / 4) * (b / a), np.pi / 2 - (np.pi / 4) * (a / b))
    phi = np.where((a == 0) & (b == 0), 0.0, phi)
    return np.abs(r), np.where(r < 0, phi + np.pi, phi)


def area_visibility(vertices, faces, points, light, size, samples: int = 64, seed: int = 0,
                    *, offset: float = DEFAULT_OFFSET) -> np.ndarray:
    """(N,) float64 in [0, 1]: the fraction of an extended light seen from each point.

    directional: a disc of angular diameter ``size`` degrees around ``light.vector``;
    point: a sphere of radius ``size`` (world units) at the light's position, seen as the
    cone of half-angle asin(size / d) (points inside it see all of it: 1).
    Directions are uniform in solid angle over the cone, stratified: m x m jittered
    strata of the square (m = ceil(sqrt(samples)), so m^2 rays per point; 64 = 8 x 8)
    through the concentric map, cos(theta) = 1 - r^2 (1 - cos(alpha)); jitter from
    ``numpy.random.default_rng(seed)``. size 0 is ``ray_visibility`` as 0.0 / 1.0."""
    v, f = _mesh(vertices, faces)
    pts = _points(points)
    kind, vec = _light(light)
    size = number("size", size, 0.0, 90.0 if kind == "directional" else None)
    m = math.ceil(math.sqrt(integer("samples", samples, 1, 4096)))
    rng = np.random.default_rng(integer("seed", seed, 0))
    off = number("offset", offset, 0.0, 1.0)
    bvh, scale = _hierarchy(v, f)
    tau = off * scale
    n_s = m * m
    cell = np.stack(np.meshgrid(np.arange(m), np.arange(m), indexing="ij"), -1).reshape(-1, 2)
    out = np.empty(len(pts))
    block = max(1, 4 * CHUNK // n_s)
    for a in range(0, len(pts), block):
        p = pts[a:a + block]
        k = len(p)
        if kind == "directional":
            w = np.ascontiguousarray(np.broadcast_to(vec, p.shape))
            sin_a = np.full(k, math.sin(math.radians(size) / 2))
            dist = np.full(k, np.inf)
        else:
            w = vec - p
            dist = np.linalg.norm(w, axis=1)
            w = w / np.where(dist > 0, dist, 1.0)[:, None]
            sin_a = np.minimum(size / np.where(dist > 0, dist, 1.0), 1.0)
        cos_a = np.sqrt(1 - sin_a * sin_a)
        jit = rng.random((k, n_s, 2))
        r, phi = concentric((cell[None, :, 0] + jit[..., 0]) / m, (cell[None, :, 1] + jit[..., 1]) / m)
        cos_t = 1 - r * r * (1 - cos_a)[:, None]
        sin_t = np.sqrt(np.maximum(1 - cos_t * cos_t, 0))
        t, s = onb(w)
        D = (cos_t[..., None] * w[:, None] + (sin_t * np.cos(phi))[..., None] * t[:, None]
             + (sin_t * np.sin(phi))[..., None] * s[:, None])
        if kind == "directional":
            tmax = np.full((k, n_s), np.inf)
        else:   # the near side of the light's sphere along each ray
            d = dist[:, None]
            tmax = np.maximum(d * cos_t - np.sqrt(np.maximum(size * size - (d * sin_t) ** 2, 0)), 0)
        blocked = np.zeros((k, n_s), bool)
        for part in bvh.parts:
            # the triangles each point's cone may meet, then every sample ray against those
            pt, tri = part.cone_pairs(p, w, sin_a, dist, tau)
            step = max(1, 4 * CHUNK // n_s)
            for c in range(0, len(pt), step):
                ps = np.repeat(pt[c:c + step], n_s)
                ss = np.tile(np.arange(n_s), len(pt[c:c + step]))
                tr = np.repeat(tri[c:c + step], n_s)
                hit = _moller_trumbore(p[ps], D[ps, ss], part.p0[tr], part.e1[tr], part.e2[tr],
                                       part.area2[tr], tmax[ps, ss], tau)
                blocked[ps[hit], ss[hit]] = True
        vis = 1.0 - blocked.mean(1)
        out[a:a + k] = np.where(dist <= size, 1.0, vis)   # inside the light: all of it
    return out


# --- the band around the reference's shadow boundaries ------------------------------

def _disc(radius):
    r = int(math.floor(radius))
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
    keep = dy * dy + dx * dx <= radius * radius
    return dy[keep], dx[keep]


def penumbra_band(visible, radius_px: float, mask=None) -> np.ndarray:
    """(H, W) bool: the pixels within ``radius_px`` (Euclidean, in pixels) of a lit /
    shadowed boundary of the reference ``visible`` (H, W): a bool image (True lit), or a
    float one in [0, 1] where 1 is lit, 0 shadowed and anything between is penumbra. The
    boundary: the penumbra pixels, and both pixels of each lit / shadowed pair of
    4-neighbours;
    ``mask`` (H, W) bool, if given, says which pixels are receivers: neighbours outside
    it make no boundary, and the band is returned inside it only."""
    vis = array("visible", visible, ndim=2, kinds="fiub")
    radius = number("radius_px", radius_px, 0.0, 4096.0)
    H, W = vis.shape
    if mask is None:
        mask = np.ones((H, W), bool)
    else:
        mask = array("mask", mask, ndim=2, kinds="b")
        if mask.shape != vis.shape:
            raise fail("mask", f"shape {vis.shape}", f"shape {mask.shape}")
    if vis.dtype.kind == "b":
        state = vis.astype(np.int8)
    else:
        v = vis.astype(np.float64)
        if v.size and (v.min() < 0 or v.max() > 1):
            raise fail("visible", "values in [0, 1]", f"{v.min():g}..{v.max():g}")
        state = np.where(v >= 1.0, 1, np.where(v <= 0.0, 0, 2)).astype(np.int8)
    edge = (state == 2) & mask
    for a, b, ma, mb in ((state[:, 1:], state[:, :-1], mask[:, 1:], mask[:, :-1]),
                         (state[1:], state[:-1], mask[1:], mask[:-1])):
        diff = (a != b) & (a != 2) & (b != 2) & ma & mb   # lit next to shadowed
        if a.shape[1] < W:
            edge[:, 1:] |= diff
            edge[:, :-1] |= diff
        else:
            edge[1:] |= diff
            edge[:-1] |= diff
    band = edge.copy()
    ys, xs = np.nonzero(edge)
    if len(ys):
        for dy, dx in zip(*_disc(radius)):
            y, x = ys + dy, xs + dx
            ok = (y >= 0) & (y < H) & (x >= 0) & (x < W)
            band[y[ok], x[ok]] = True
    return band & mask


def disagreement(shadow, reference, receivers, band=None) -> dict:
    """Where a shadow map's visibility ``shadow`` (H, W) float (1 lit, 0 shadowed; lit
    means >= 0.5) disagrees with the reference (H, W) (bool, or float thresholded at
    0.5), over the ``receivers`` (H, W) bool outside ``band`` (H, W) bool (or none).
    Returns counts: ``pixels`` (receivers outside the band), ``wrong``, ``acne``
    (reference lit, map shadowed), ``leak`` (reference shadowed, map lit: where it is
    next to a contact, peter-panning), ``lit`` and ``shadowed`` (the reference's), and
    the fractions ``wrong_frac`` (of pixels), ``acne_frac`` (of lit), ``leak_frac``
    (of shadowed)."""
    vis = array("shadow", shadow, ndim=2, kinds="fiub")
    ref = array("reference", reference, ndim=2, kinds="fiub")
    rec = array("receivers", receivers, ndim=2, kinds="b")
    for name, a in (("reference", ref), ("receivers", rec)) + ((("band", band),) if band is not None else ()):
        if np.shape(a) != vis.shape:
            raise fail(name, f"shape {vis.shape} (the shadow's)", f"shape {np.shape(a)}")
    sel = rec & ~np.asarray(band, bool) if band is not None else rec
    lit_ref = ref if ref.dtype.kind == "b" else ref >= 0.5
    lit_map = vis if vis.dtype.kind == "b" else vis >= 0.5
    acne = int((sel & lit_ref & ~lit_map).sum())
    leak = int((sel & ~lit_ref & lit_map).sum())
    n, lit = int(sel.sum()), int((sel & lit_ref).sum())
    return {"pixels": n, "wrong": acne + leak, "acne": acne, "leak": leak, "lit": lit,
            "shadowed": n - lit, "wrong_frac": (acne + leak) / max(n, 1),
            "acne_frac": acne / max(lit, 1), "leak_frac": leak / max(n - lit, 1)}
