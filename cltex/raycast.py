"""Host-side ray casting for the bakes: nearest hits, any-hit occlusion, ambient occlusion.

The high-to-low bake prepares its source G-buffer here (the design card: NumPy prepares
every G-buffer, the per-texel work after it runs in kernels): ``RayCaster.first_hit``
finds, for each texel's ray from the low mesh (or its cage), the high mesh's face, its
barycentrics and the distance; ``ambient_occlusion`` is what the AO map stores.

Backends (``RayCaster(..., backend=)``):

    "embree"  Intel Embree through embreex (``pip install embreex``; the ``bake`` extra),
              in float32: the vertices, origins and directions are rounded to float32 and
              Embree's robust (watertight) triangle test runs in float32, so t and the
              barycentrics carry a relative error of about 1e-6 of the scene (a few float32
              ulps; tests/test_raycast.py bounds it against a float64 brute force), and a
              ray within about that of an edge may name either face beside it. Rays are
              split over ``THREADS`` threads (embreex's ``run`` releases the GIL).
    "numpy"   the float64 bounding-volume hierarchy of ``cltex.shadow_reference`` (Morton
              order, breadth-first for a chunk of rays at once) with a nearest-hit pass of
              its own: every candidate triangle of a ray is tested (Moller and Trumbore),
              the least t > 0 wins, ties to the lower face index. Slower (bench/raycast.py
              measures both), for where embreex is missing.
    "auto"    embree where embreex imports, else numpy.

Both: a ray is O + t D for t in (0, tmax) (D unit, so t is a distance); a ray that starts
on a triangle may report that triangle at t ~ 0 (its rounding decides): a caller that
means to leave a surface moves the origin off it, as ``ambient_occlusion`` does.

Ambient occlusion (``ambient_occlusion``): the fraction of a point's cosine-weighted
hemisphere about its unit normal n that escapes, within ``distance`` if given. N rays per
point, stratified: an a x b grid of jittered cells on the unit square (a b = N, a the
largest divisor of N not above sqrt(N): 8 x 8 for 64, 1 x N for a prime), mapped to the
disc by Shirley and Chiu's concentric map and lifted to the hemisphere (Malley's method,
z = sqrt(1 - r^2)). One stratum per ray makes its variance at most a binomial's,
p (1 - p) / N; the jitter comes from ``numpy.random.default_rng(seed)``, drawn in point
order, so a point's rays depend on the seed and its row only.

Self-intersection rule (scale-relative, as in ``cltex.shadow_reference``): the rays of
point p leave from p + offset * scale * n, scale the diagonal of the mesh's bounding box
(``RayCaster.scale``), and everything they meet for t in (0, distance) occludes. With n
the normal of p's own face, that face's plane lies offset * scale behind every origin and
no hemisphere ray can reach it (nor a neighbour across a convex edge); across a concave
edge the neighbour is a real occluder. The default offset 1e-5 is about 170 float32 ulps
of a point at distance ``scale`` from the origin (2^-24 scale = 6e-8 scale): a float32
position (a G-buffer's, or ``first_hit``'s) and Embree's float32 test stay on the right
side of it, and at a contact it treats as unoccluded only the 1e-5 scale next to it. A
shading normal tilted from its face's normal by an angle g lets the rays within g of the
tangent plane meet the point's own surface beside it: occluded (the usual terminator).

Memory: rays are cast in blocks of at most ``RAY_BLOCK``; ``ambient_occlusion`` makes the
rays of ``RAY_BLOCK // N`` points at a time (a 2048 x 2048 texture at 64 rays is 2.7e8
rays, never held at once).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .checks import array, choice, fail, integer, number
from .shadow_reference import CHUNK, Scene, concentric, moller_trumbore, onb, scene_scale

__all__ = ["RayCaster", "Hits", "ambient_occlusion", "embree_available", "DEFAULT_OFFSET",
           "RAY_BLOCK", "THREADS"]

DEFAULT_OFFSET = 1e-5
RAY_BLOCK = 1 << 18          # rays cast together (about 12 MB of float32 origins + directions)
THREADS = max(1, min(2, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                     else (os.cpu_count() or 1)))
REACH = (1 / 64, 1 / 8, 1)    # the numpy backend's passes, x scale (``RayCaster._reaches``)
UNIT_TOL = 1e-3              # |1 - |D|| accepted as a unit direction


def embree_available() -> bool:
    """Whether embreex imports (the ``bake`` extra)."""
    try:
        import embreex.mesh_construction  # noqa: F401
        import embreex.rtcore_scene  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass(frozen=True, eq=False)
class Hits:
    """Nearest hits of n rays: ``face`` (n,) int32, -1 on a miss; ``bary`` (n, 3) float32,
    the weights of the face's corners (sum 1; zeros on a miss); ``t`` (n,) float32, the
    distance along the ray (inf on a miss)."""

    face: np.ndarray
    bary: np.ndarray
    t: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """(n,) bool: the rays that hit a face."""
        return self.face >= 0


def _unit_rows(name, value, like=None):
    a = array(name, value, ndim=2, last=3, kinds="fiu")
    if like is not None and a.shape != like:
        raise fail(name, f"shape {like}", f"shape {a.shape}")
    if len(a):
        err = float(np.abs(np.linalg.norm(a.astype(np.float64), axis=1) - 1).max())
        if err > UNIT_TOL:
            raise fail(name, "unit vectors", f"a length off 1 by {err:.3g}")
    return a


def _tmax(tmax, n):
    if tmax is None:
        return np.full(n, np.inf)
    if np.ndim(tmax) == 0:
        if isinstance(tmax, (bool, np.bool_, str, bytes)):
            raise fail("tmax", "a number >= 0, or None", repr(tmax))
        t = float(tmax)
        if not t >= 0:
            raise fail("tmax", "a number >= 0 (inf allowed), or None", repr(tmax))
        return np.full(n, t)
    t = array("tmax", tmax, ndim=1, kinds="fiu", finite=False)
    if len(t) != n:
        raise fail("tmax", f"shape ({n},) (one per ray)", f"shape {t.shape}")
    t = t.astype(np.float64)
    if len(t) and not (t >= 0).all():
        raise fail("tmax", "values >= 0 (inf allowed)", "NaN or a negative value")
    return t


class RayCaster:
    """Rays against one triangle mesh: ``vertices`` (V, 3), ``faces`` (F, 3) vertex
    indices. ``backend``: "auto", "embree" or "numpy" (module docstring); ``backend``
    then names the one in use, ``scale`` the diagonal of the mesh's bounding box."""

    def __init__(self, vertices, faces, *, backend="auto"):
        v = array("vertices", vertices, ndim=2, last=3, kinds="fiu", min_size=3).astype(np.float64)
        f = array("faces", faces, ndim=2, last=3, kinds="iu", min_size=3)
        if f.min() < 0 or f.max() >= len(v):
            raise fail("faces", f"vertex indices in 0..{len(v) - 1}", f"{f.min()}..{f.max()}")
        choice("backend", backend, ("auto", "embree", "numpy"))
        if backend == "embree" and not embree_available():
            raise fail("backend", '"numpy" or "auto" (embreex is not installed: pip install '
                       'embreex, or cltex[bake])', repr(backend))
        self.backend = "numpy" if backend == "numpy" or not embree_available() else "embree"
        self.scale = scene_scale(v[np.unique(f)])
        if self.backend == "embree":
            from embreex.mesh_construction import TriangleMesh
            from embreex.rtcore_scene import EmbreeScene

            self._scene = EmbreeScene()
            TriangleMesh(self._scene, np.ascontiguousarray(v, np.float32),
                         np.ascontiguousarray(f, np.int32))
            # the first run commits (builds) the scene: here, once, not in a thread
            self._scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32),
                            dists=np.zeros(1, np.float32), query="OCCLUDED")
        else:
            self._scene = Scene(v, f.astype(np.int64))

    # --- public, checked -------------------------------------------------------------

    def _rays(self, origins, directions, tmax):
        o = array("origins", origins, ndim=2, last=3, kinds="fiu")
        d = _unit_rows("directions", directions, like=o.shape)
        return o, d, _tmax(tmax, len(o))

    def first_hit(self, origins, directions, tmax=None) -> Hits:
        """The nearest face each ray O + t D meets for t in (0, tmax): ``origins`` and
        ``directions`` (n, 3), directions unit; ``tmax`` (n,), a number, or None (inf)."""
        return self._first_hit(*self._rays(origins, directions, tmax))

    def occluded(self, origins, directions, tmax=None) -> np.ndarray:
        """(n,) bool: the ray O + t D meets a face for some t in (0, tmax)."""
        return self._occluded(*self._rays(origins, directions, tmax))

    # --- unchecked ---------------------------------------------------------------------

    def _blocks(self, n, work):
        """Runs ``work(a, b)`` over blocks of at most RAY_BLOCK rays, on THREADS threads
        for Embree (its queries run without the GIL), in order otherwise."""
        spans = [(a, min(a + RAY_BLOCK, n)) for a in range(0, n, RAY_BLOCK)]
        if self.backend == "embree" and THREADS > 1 and n > 4096:
            per = -(-n // THREADS)
            spans = [(a, min(a + min(per, RAY_BLOCK), n)) for a in range(0, n, min(per, RAY_BLOCK))]
            with ThreadPoolExecutor(THREADS, thread_name_prefix="cltex-ray") as pool:
                list(pool.map(lambda s: work(*s), spans))
        else:
            for a, b in spans:
                work(a, b)

    def _first_hit(self, o, d, tmax) -> Hits:
        n = len(o)
        face = np.full(n, -1, np.int32)
        bary = np.zeros((n, 3), np.float32)
        t = np.full(n, np.inf, np.float32)
        live = tmax > 0

        def work(a, b):
            sel = a + np.flatnonzero(live[a:b])
            if len(sel):
                if self.backend == "embree":
                    fa, u, v, ta = self._embree_first(o[sel], d[sel], tmax[sel])
                else:
                    fa, u, v, ta = self._numpy_first(o[sel], d[sel], tmax[sel])
                face[sel], t[sel] = fa, np.where(fa >= 0, ta, np.inf)
                bary[sel] = np.where((fa >= 0)[:, None], np.stack([1 - u - v, u, v], 1), 0)

        self._blocks(n, work)
        return Hits(face, bary, t)

    def _occluded(self, o, d, tmax) -> np.ndarray:
        n = len(o)
        out = np.zeros(n, bool)
        live = tmax > 0

        def work(a, b):
            sel = a + np.flatnonzero(live[a:b])
            if not len(sel):
                return
            if self.backend == "embree":
                ids = self._scene.run(np.ascontiguousarray(o[sel], np.float32),
                                      np.ascontiguousarray(d[sel], np.float32),
                                      dists=tmax[sel].astype(np.float32), query="OCCLUDED")
                out[sel] = ids >= 0
            else:
                out[sel] = self._numpy_occluded(o[sel], d[sel], tmax[sel])

        self._blocks(n, work)
        return out

    def _embree_first(self, o, d, tmax):
        r = self._scene.run(np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32),
                            dists=tmax.astype(np.float32), output=1)
        return r["primID"], r["u"], r["v"], r["tfar"]

    def _reaches(self):
        """The numpy backend's passes: a breadth-first walk cannot stop at a ray's first
        hit, so it walks each ray out to REACH[0] x scale first, then farther only for
        the rays still without an answer (the far side of a mesh costs only those)."""
        return [r * self.scale for r in REACH] + [np.inf]

    def _numpy_occluded(self, o, d, tmax):
        o, d = o.astype(np.float64), d.astype(np.float64)
        out = np.zeros(len(o), bool)
        todo = np.arange(len(o))
        for reach in self._reaches():
            hit = self._scene.occluded(o[todo], d[todo], np.minimum(tmax[todo], reach), 0.0)
            out[todo[hit]] = True
            todo = todo[~hit & (tmax[todo] > reach)]
            if not len(todo):
                break
        return out

    def _numpy_first(self, o, d, tmax):
        """float64 nearest hit over the scene's hierarchies (``_reaches`` passes, CHUNK
        rays at a time); a later part is searched only nearer than the best hit so far."""
        o, d = o.astype(np.float64), d.astype(np.float64)
        best = tmax.astype(np.float64).copy()
        face = np.full(len(o), -1, np.int32)
        uu, vv = np.zeros(len(o)), np.zeros(len(o))
        todo = np.arange(len(o))
        for reach in self._reaches():
            for a in range(0, len(todo), CHUNK):
                idx = todo[a:a + CHUNK]
                bound = np.minimum(tmax[idx], reach)
                for part, faces in zip(self._scene.parts, self._scene.faces):
                    oc, dc = o[idx], d[idx]
                    ray, node = part.candidates(oc, dc, bound)
                    ok, u, v, t, _ = moller_trumbore(oc[ray], dc[ray], part.p0[node],
                                                     part.e1[node], part.e2[node])
                    good = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < bound[ray])
                    ray, u, v, t = ray[good], u[good], v[good], t[good]
                    if not len(ray):
                        continue
                    f = faces[part.order[node[good]]]
                    first = np.lexsort((f, t, ray))        # per ray: least t, then least face
                    rs = ray[first]
                    first = first[np.r_[True, rs[1:] != rs[:-1]]]
                    r = idx[ray[first]]
                    bound[ray[first]] = t[first]
                    best[r], face[r], uu[r], vv[r] = t[first], f[first], u[first], v[first]
            todo = todo[(face[todo] < 0) & (tmax[todo] > reach)]
            if not len(todo):
                break
        return face, uu, vv, best


def _grid(n: int) -> tuple[int, int]:
    """a x b = n with a the largest divisor of n not above sqrt(n)."""
    a = math.isqrt(n)
    while n % a:
        a -= 1
    return a, n // a


def ambient_occlusion(caster, points, normals, rays: int, *, distance=None,
                      offset: float = DEFAULT_OFFSET, seed: int = 0) -> np.ndarray:
    """(n,) float32 in [0, 1]: the fraction of ``rays`` cosine-weighted, stratified
    hemisphere rays about each unit normal that meet nothing within ``distance`` (world
    units; None or 0: unlimited), from ``points`` (n, 3) offset by ``offset`` x
    ``caster.scale`` along ``normals`` (n, 3) (the module docstring: sampling and the
    self-intersection rule). 1 is unoccluded. Deterministic for a given ``seed``."""
    if not isinstance(caster, RayCaster):
        raise fail("caster", "a cltex.raycast.RayCaster", type(caster).__name__)
    p = array("points", points, ndim=2, last=3, kinds="fiu").astype(np.float64)
    nrm = _unit_rows("normals", normals, like=p.shape).astype(np.float64)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    rays = integer("rays", rays, 1, 65536)
    if distance is None or (not isinstance(distance, (bool, np.bool_, str, bytes))
                            and np.ndim(distance) == 0 and distance == 0):
        reach = np.inf
    else:
        reach = number("distance", distance, 0.0, lo_open=True)
    off = number("offset", offset, 0.0, 1.0) * caster.scale
    rng = np.random.default_rng(integer("seed", seed, 0))
    a, b = _grid(rays)
    ci, cj = (g.ravel() for g in np.meshgrid(np.arange(a), np.arange(b), indexing="ij"))
    out = np.empty(len(p), np.float32)
    step = max(1, RAY_BLOCK // rays)
    for s in range(0, len(p), step):
        pc, nc = p[s:s + step], nrm[s:s + step]
        k = len(pc)
        jit = rng.random((k, rays, 2))
        r, phi = concentric((ci + jit[..., 0]) / a, (cj + jit[..., 1]) / b)
        z = np.sqrt(np.maximum(1 - r * r, 0))
        t, bt = onb(nc)
        d = ((r * np.cos(phi))[..., None] * t[:, None] + (r * np.sin(phi))[..., None] * bt[:, None]
             + z[..., None] * nc[:, None])
        o = np.broadcast_to((pc + off * nc)[:, None], d.shape)
        hit = caster._occluded(o.reshape(-1, 3), d.reshape(-1, 3), np.full(k * rays, reach))
        out[s:s + k] = 1 - hit.reshape(k, rays).mean(1)
    return out
