"""The NumPy rasteriser against independent paths: trimesh's ray casting through the same
pixel centres, the analytic sphere and plane G-buffers, finite differences for the
footprint; degenerate input; the uv-space G-buffer, its margin and overlap report."""

import math

import numpy as np
import pytest

from cltex import mesh as M
from cltex.errors import InputError
from cltex.gbuffer import Camera, plane_gbuffer, sphere_gbuffer
from cltex.raster import OrthoCamera, downsample, pixel_rays, rasterize, uv_gbuffer

trimesh = pytest.importorskip("trimesh")
from trimesh.ray.ray_triangle import ray_triangle_id  # noqa: E402


class _BoxTree:
    """The two members of an rtree index that trimesh's ray_triangle uses, brute force
    over triangle AABBs (rtree is not installed; trimesh's intersection code is unchanged)."""

    def __init__(self, triangles):
        self.lo, self.hi = triangles.min(1), triangles.max(1)
        self.bounds = np.concatenate([self.lo.min(0), self.hi.max(0)])

    def intersection(self, b):
        ok = np.all(self.lo <= b[3:], 1) & np.all(self.hi >= b[:3], 1)
        return np.flatnonzero(ok)


def trimesh_cast(mesh, camera, w, h):
    """First hits of trimesh.ray.ray_triangle (pure NumPy, no embree) through the pixel
    centres: (hit (H, W) bool, position (H, W, 3), triangle (H, W))."""
    o, d = pixel_rays(camera, w, h)
    tri = mesh.vertices[mesh.faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    it, ir, loc = ray_triangle_id(tri, o.reshape(-1, 3), d.reshape(-1, 3), tree=_BoxTree(tri),
                                  multiple_hits=False, triangles_normal=fn)
    hit = np.zeros(w * h, bool)
    pos = np.zeros((w * h, 3))
    tid = np.full(w * h, -1)
    hit[ir], pos[ir], tid[ir] = True, loc, it
    return hit.reshape(h, w), pos.reshape(h, w, 3), tid.reshape(h, w)


def _band(mask):
    """Pixels whose 3 x 3 neighbourhood holds both hits and misses (straddle a silhouette)."""
    p = np.pad(mask, 1, mode="edge")
    h, w = mask.shape
    nb = np.stack([p[i:i + h, j:j + w] for i in range(3) for j in range(3)])
    return nb.any(0) & ~nb.all(0)


def _write_obj(path, mesh):
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in mesh.vertices]
    lines += [f"vt {u:.17g} {v:.17g}" for u, v in mesh.uv]
    lines += [f"vn {x:.17g} {y:.17g} {z:.17g}" for x, y, z in mesh.normals]
    lines += ["f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in f) for f in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


def _rot(ax, ay, az):
    cx, sx, cy, sy, cz, sz = (math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay),
                              math.cos(az), math.sin(az))
    r = (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
         @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
         @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))
    m = np.eye(4)
    m[:3, :3] = r
    return m


CAM = Camera(eye=(0.7, -3.1, 1.4), target=(0.05, 0.02, -0.03), fov=45.0)
SCENES = {
    "uv_sphere": lambda tmp: (M.uv_sphere(segments=24, rings=12), CAM),
    "torus": lambda tmp: (M.torus(major_segments=32, minor_segments=12).transformed(_rot(0.9, 0.2, 0.3)), CAM),
    "box": lambda tmp: (M.box((1.2, 0.8, 1.0)).transformed(_rot(0.4, 0.7, 0.2)), CAM),
    "box_ortho": lambda tmp: (M.box((1.2, 0.8, 1.0)).transformed(_rot(0.4, 0.7, 0.2)),
                              OrthoCamera(eye=(2.0, -2.5, 1.5), target=(0, 0, 0), height=2.2)),
    "obj_file": lambda tmp: (_obj_mesh(tmp), CAM),
}


def _obj_mesh(tmp):
    path = tmp / "ico.obj"
    _write_obj(path, M.ico_sphere(subdivisions=2).transformed(_rot(0.3, 0.1, 0.5)))
    return M.load_mesh(path)


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_matches_trimesh_ray_casting(scene, tmp_path):
    mesh, cam = SCENES[scene](tmp_path)
    w, h = 72, 56
    gb, hits = rasterize(mesh, cam, w, h)
    ref_hit, ref_pos, ref_tri = trimesh_cast(mesh, cam, w, h)
    mask = gb.mask > 0
    assert 0.1 < mask.mean() < 0.9
    # same hit or miss, except at pixels that straddle a silhouette edge
    band = _band(mask) | _band(ref_hit)
    assert np.array_equal(mask[~band], ref_hit[~band])
    assert np.sum(mask != ref_hit) <= 0.02 * w * h
    # positions within 1e-4 of the scene size wherever both hit (away from silhouettes)
    both = mask & ref_hit & ~band
    err = np.linalg.norm(gb.position - ref_pos, axis=-1)[both]
    assert err.max() < 1e-4 * mesh.scale
    # same triangle away from edges: a mismatch must sit on an edge (a barycentric ~ 0)
    diff = both & (hits.triangle != ref_tri)
    assert np.all(hits.bary[diff].min(-1) < 1e-4)
    assert diff.sum() <= 0.01 * both.sum()
    # depth is eye-space z, view_dir unit towards the eye, misses hold zeros
    eye, fwd, _, _ = cam.basis()
    np.testing.assert_allclose(gb.depth[mask], ((gb.position - eye) @ fwd)[mask], atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(gb.view_dir[mask], axis=-1), 1, atol=1e-5)
    assert np.all(gb.position[~mask] == 0) and np.all(hits.triangle[~mask] == -1)


def test_sphere_normals_match_analytic():
    """Rasterised 256 x 128 uv sphere vs the ray-sphere G-buffer: normals within 0.75
    degree everywhere both hit (the worst is a grazing silhouette pixel), median < 0.02."""
    gb, _ = rasterize(M.uv_sphere(segments=256, rings=128), Camera(), 160)
    ref = sphere_gbuffer(160)
    both = (gb.mask > 0) & (ref.mask > 0)
    assert np.sum(gb.mask != ref.mask) <= 8
    cos = np.clip(np.sum(gb.normal * ref.normal, -1), -1, 1)
    ang = np.degrees(np.arccos(cos))[both]
    assert ang.max() < 0.75 and np.median(ang) < 0.02
    # tangents follow the same parametrisation (relative error away from the poles)
    far = both & (np.abs(ref.position[..., 2]) < 0.9)
    rel = np.linalg.norm(gb.p_u - ref.p_u, axis=-1)[far] / np.linalg.norm(ref.p_u, axis=-1)[far]
    assert np.median(rel) < 1e-3 and rel.max() < 2e-2


def test_perspective_correct_uv_at_grazing_angle():
    """Two triangles seen at ~8 degrees: uv equals the analytic plane within 2e-6
    (affine screen-space interpolation would be off by ~0.1)."""
    cam = Camera(eye=(0.5, -0.8, 0.15), target=(0.5, 0.5, 0.0), fov=50.0)
    gb, hits = rasterize(M.plane(center=(0.5, 0.5, 0.0)), cam, 96, 64)
    ref = plane_gbuffer(96, 64, cam)
    inner = (ref.mask > 0) & ~_band(ref.mask > 0)
    assert np.array_equal(gb.mask[inner], ref.mask[inner])
    assert np.abs(gb.uv - ref.uv)[inner].max() < 2e-6
    np.testing.assert_allclose(gb.depth[inner], ref.depth[inner], rtol=1e-6)
    np.testing.assert_allclose(gb.p_u[inner], ref.p_u[inner], atol=1e-6)
    # footprint: the derivative matches a central difference (+-1e-3 pixel) of the
    # analytic ray-plane uv at each pixel centre
    eye, fwd, right, up = cam.basis()
    t = math.tan(math.radians(cam.fov) / 2)

    def uv_at(x, y):
        d = (fwd + ((x / 96) * 2 - 1)[..., None] * t * 96 / 64 * right
             + (1 - (y / 64) * 2)[..., None] * t * up)
        return (eye + (-eye[2] / d[..., 2])[..., None] * d)[..., :2]

    y, x = np.mgrid[0:64, 0:96] + 0.5
    e = 1e-3
    dx = (uv_at(x + e, y) - uv_at(x - e, y)) / (2 * e)
    dy = (uv_at(x, y + e) - uv_at(x, y - e)) / (2 * e)
    assert np.abs(hits.duv_dx - dx)[inner].max() < 1e-5 * np.abs(dx[inner]).max()
    assert np.abs(hits.duv_dy - dy)[inner].max() < 1e-5 * np.abs(dy[inner]).max()
    # dp/dx of the plane p = (u, v, 0) is (du/dx, dv/dx, 0)
    np.testing.assert_allclose(hits.dp_dx[inner][:, :2], hits.duv_dx[inner], atol=1e-7)


def test_near_plane_clipping():
    """A 40 x 40 floor passing under and behind the eye: clipped, and every pixel below
    the horizon hits the analytic ray-plane point."""
    cam = Camera(eye=(0.3, -0.2, 0.5), target=(0.3, 3.0, 0.2), fov=70.0)
    gb, _ = rasterize(M.plane(size=40.0, segments=3), cam, 64, 48)
    o, d = pixel_rays(cam, 64, 48)
    t = -o[..., 2] / d[..., 2]
    p = o + t[..., None] * d
    ref = (t > 0) & (np.abs(p[..., 0]) < 20) & (np.abs(p[..., 1]) < 20)
    band = _band(ref)
    assert np.array_equal(gb.mask[~band] > 0, ref[~band])
    ok = ref & ~band
    assert np.abs(gb.position - p)[ok].max() < 1e-4 * 40
    assert gb.mask[-1].all()  # the bottom row sees the floor right under the camera


def test_watertight_shared_edges():
    """Pixel centres exactly on the diagonals of a grid of quads: every pixel is covered
    exactly once (the tie rule), in camera view and in uv space."""
    plane = M.plane(segments=(8, 8), center=(0.5, 0.5, 0.0))
    cam = OrthoCamera(eye=(0.5, 0.5, 2.0), target=(0.5, 0.5, 0.0), up=(0, 1, 0), height=1.0)
    gb, hits = rasterize(plane, cam, 64)
    assert gb.mask.all()
    c = (np.arange(64) + 0.5) / 64
    np.testing.assert_allclose(gb.uv[..., 0], np.broadcast_to(c[None], (64, 64)), atol=1e-6)
    np.testing.assert_allclose(gb.uv[..., 1], np.broadcast_to(1 - c[:, None], (64, 64)), atol=1e-6)
    ugb, uh = uv_gbuffer(plane, 64, margin=0)
    assert uh.inside.all() and uh.overlap_texels == 0
    np.testing.assert_array_equal(uh.triangle, hits.triangle)


# A mesh in screen space whose edges run exactly through pixel centres: a grid of quads
# (cells 1 to 8 pixels wide and 1 to 4 high) over a 32 x 16 image, each quad cut along one
# of its diagonals (alternating, so 4 or 8 triangles meet at the inner vertices), every
# second triangle wound the other way; 4 x 4 cells have diagonals through pixel centres.
TIE_W, TIE_H = 32, 16
TIE_XS = [2.5, 5.5, 9.5, 13.5, 14.5, 18.5, 26.5]
TIE_YS = [1.5, 5.5, 6.5, 10.5, 13.5]


def _tie_triangles():
    tris = []
    for r, (y0, y1) in enumerate(zip(TIE_YS, TIE_YS[1:])):
        for c, (x0, x1) in enumerate(zip(TIE_XS, TIE_XS[1:])):
            a, b, cc, d = (x0, y0), (x1, y0), (x1, y1), (x0, y1)
            pair = [(a, b, cc), (a, cc, d)] if (r + c) % 2 else [(a, b, d), (b, cc, d)]
            tris += [t if (len(tris) + k) % 2 else t[::-1] for k, t in enumerate(pair)]
    return np.array(tris)                              # (T, 3, 2) screen x, y


def _top_left_owners(tris, w, h):
    """The triangles owning each pixel centre by the top-left rule (D3D's, y down),
    written out in exact integers (coordinates doubled): a centre on an edge belongs to the
    triangle if the edge is a top edge (horizontal, the triangle below it) or a left edge
    (the triangle to its right), strictly inside otherwise. Returns (H, W) lists."""
    t2 = np.rint(tris * 2).astype(np.int64)
    owners = [[[] for _ in range(w)] for _ in range(h)]
    cross = lambda o, a, b: (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    for k, tri in enumerate(t2.tolist()):
        for i in range(h):
            for j in range(w):
                pt, ok = (2 * j + 1, 2 * i + 1), True
                for e in range(3):
                    p, q, r = tri[e], tri[(e + 1) % 3], tri[(e + 2) % 3]
                    side, want = cross(p, q, pt), cross(p, q, r)
                    if side == 0:
                        up, lo = (p, q) if p[1] < q[1] else (q, p)
                        top_left = r[1] > p[1] if p[1] == q[1] else cross(up, lo, r) < 0
                        ok &= top_left
                    else:
                        ok &= (side > 0) == (want > 0)
                if ok:
                    owners[i][j].append(k)
    return owners


def test_tie_rule_on_edges_through_pixel_centres():
    """Shared edges through pixel centres, horizontal, vertical and diagonal, and vertices
    on them: every pixel centre of the grid's half-open rectangle [x0, x1) x [y0, y1) is
    covered exactly once (no gap, no double coverage: the per-pixel count of covering
    triangles is 1), none outside it, and the winner is the triangle that owns the centre
    by the top-left rule; in both scans (bounding box, spans) and in uv space."""
    from cltex.raster_scan import scan
    tris = _tie_triangles()
    owners = _top_left_owners(tris, TIE_W, TIE_H)
    count = np.array([[len(o) for o in row] for row in owners])
    want = np.array([[o[0] if o else -1 for o in row] for row in owners])
    cx, cy = np.meshgrid(np.arange(TIE_W) + 0.5, np.arange(TIE_H) + 0.5)
    half_open = (cx >= TIE_XS[0]) & (cx < TIE_XS[-1]) & (cy >= TIE_YS[0]) & (cy < TIE_YS[-1])
    np.testing.assert_array_equal(count, half_open)     # the rule itself: one owner each
    on_edge = np.isin(cx, TIE_XS) | np.isin(cy, TIE_YS)
    assert (half_open & on_edge).sum() > 100            # many centres on shared edges
    for span_width in (1, 10 ** 9):
        winner, cover = scan(tris[..., 0], tris[..., 1], TIE_W, TIE_H, count=True,
                             span_width=span_width)
        np.testing.assert_array_equal(cover.reshape(TIE_H, TIE_W), count)
        np.testing.assert_array_equal(winner.reshape(TIE_H, TIE_W), want)
    # the same triangles as a mesh laid out in uv (x = u W, y = (1 - v) H, exact here)
    uv = np.stack([tris[..., 0] / TIE_W, 1 - tris[..., 1] / TIE_H], -1).reshape(-1, 2)
    verts = np.concatenate([uv, np.zeros((len(uv), 1))], 1)
    mesh = M.Mesh(verts, np.arange(len(uv)).reshape(-1, 3), uv, None, "ties")
    _, uh = uv_gbuffer(mesh, TIE_W, TIE_H, margin=0)
    np.testing.assert_array_equal(uh.triangle, want)
    np.testing.assert_array_equal(uh.inside, half_open)
    assert uh.overlap_texels == 0


def test_camera_inside_closed_mesh():
    """Documented result: the inside of the sphere fills the view, normals point away."""
    cam = Camera(eye=(0.1, 0.0, 0.05), target=(0.0, 1.0, 0.0), fov=90.0)
    gb, _ = rasterize(M.uv_sphere(segments=48, rings=24), cam, 48)
    assert gb.mask.all()
    r = np.linalg.norm(gb.position, axis=-1)
    assert np.all(np.abs(r - 1) < 0.01) and np.all(gb.depth > 0)
    assert np.all(np.sum(gb.normal * gb.view_dir, -1) < 0)


def test_zero_area_triangles_and_misses():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 0.5, 0], [2, 2, 0]], float)
    f = np.array([[0, 1, 2], [0, 3, 4], [1, 1, 2]])  # the last two have zero area
    mesh = M.Mesh(v, f, v[:, :2].copy(), None, "flat")
    cam = Camera(eye=(0.3, 0.3, 2.0), target=(0.3, 0.3, 0.0), up=(0, 1, 0))
    gb, hits = rasterize(mesh, cam, 40)
    assert gb.mask.any() and set(np.unique(hits.triangle)) <= {-1, 0}
    assert mesh.tangents.degenerate.tolist() == [False, True, True]
    # a mesh entirely behind the camera renders empty (mask 0 everywhere), not an error
    gb, _ = rasterize(mesh, Camera(eye=(0.3, 0.3, 2.0), target=(0.3, 0.3, 4.0), up=(0, 1, 0)), 16)
    assert not gb.mask.any()


def test_bad_arguments():
    mesh = M.box()
    with pytest.raises(InputError, match="supersample"):
        rasterize(mesh, Camera(), 16, supersample=0)
    with pytest.raises(InputError, match="camera"):
        rasterize(mesh, "camera", 16)
    with pytest.raises(InputError, match="near"):
        rasterize(mesh, Camera(), 16, near=-1.0)
    with pytest.raises(InputError, match="mesh"):
        rasterize(np.zeros((3, 3)), Camera(), 16)
    with pytest.raises(InputError, match="camera.height"):
        rasterize(mesh, OrthoCamera(height=0.0), 16)


def test_one_ray_generator():
    """gbuffer.camera_rays, raster.pixel_rays and the renderer's float32 skybox rays are
    one generator (cltex.camera.ray_directions): the old names give the same arrays, the
    float32 subset in another frame points the same way."""
    from cltex import camera, gbuffer, raster
    assert gbuffer.Camera is camera.Camera and raster.OrthoCamera is camera.OrthoCamera
    assert raster.pixel_rays is camera.pixel_rays and gbuffer.camera_rays is camera.camera_rays
    o, d = pixel_rays(CAM, 33, 17)
    d2, eye = gbuffer.camera_rays(CAM, 33, 17)
    np.testing.assert_array_equal(d, d2)
    np.testing.assert_array_equal(o, np.broadcast_to(eye, o.shape))
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1, atol=1e-15)
    frame = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    pix = np.array([0, 5, 33 * 17 - 1, 200])
    d32 = camera.ray_directions(CAM, 33, 17, pixels=pix, frame=frame, normalize=False,
                                dtype=np.float32)
    assert d32.dtype == np.float32 and d32.shape == (4, 3)
    want = d.reshape(-1, 3)[pix] @ frame.T
    got = d32 / np.linalg.norm(d32, axis=-1, keepdims=True)
    np.testing.assert_allclose(got, want, atol=1e-6)
    ortho = OrthoCamera(eye=(2.0, -2.5, 1.5), target=(0, 0, 0), height=2.2)
    o, d = pixel_rays(ortho, 8, 6)
    _, fwd, right, up = ortho.basis()
    np.testing.assert_array_equal(d, np.broadcast_to(fwd, d.shape))
    np.testing.assert_allclose((o[0, 1] - o[0, 0]) @ right, 2.2 / 6, rtol=1e-12)
    np.testing.assert_allclose((o[0, 0] - o[1, 0]) @ up, 2.2 / 6, rtol=1e-12)


def test_visibility_checks_its_views():
    from cltex import raster
    mesh = M.box()
    with pytest.raises(InputError, match="cameras: expected one eye"):
        raster.visibility(mesh, [Camera(), Camera(eye=(0, -3, 1))], 8)
    with pytest.raises(InputError, match="cameras: expected at least one camera"):
        raster.visibility(mesh, [], 8)
    with pytest.raises(InputError, match="cull_backfaces: expected 12 flags"):
        raster.visibility(mesh, [Camera()], 8, cull_backfaces=np.ones(3, bool))
    with pytest.raises(InputError, match="width: expected an integer 1..16384"):
        raster.visibility(mesh, [Camera()], 0)
    # a per-face cull mask culls those faces only
    cam = Camera(eye=(0.3, -3.0, 1.0))
    some = np.zeros(len(mesh.faces), bool)
    some[:6] = True
    faces = lambda f: set(np.unique(f.face).tolist())
    full, part, every = (raster.visibility(mesh, [cam], 24, cull_backfaces=c)
                         for c in (False, some, True))
    assert faces(every) < faces(part) < faces(full)
    assert faces(part) == faces(every) | (faces(full) - set(range(6)))


def test_supersample_and_downsample():
    gb, _ = rasterize(M.uv_sphere(), Camera(), 32, 24, supersample=3)
    assert gb.shape == (72, 96)
    cov = downsample(gb.mask, 3)
    assert cov.shape == (24, 32) and cov.min() == 0 and cov.max() == 1
    # each pixel's coverage is the fraction of its 3 x 3 subpixel rays that hit the mesh
    # (trimesh's ray casting through the fine pixel centres): measured equal to 2e-8
    hit, _, _ = trimesh_cast(M.uv_sphere(), Camera(), 96, 72)
    frac = hit.reshape(24, 3, 32, 3).mean(axis=(1, 3))
    assert np.abs(cov - frac).max() < 1e-6
    assert ((cov > 0) & (cov < 1)).sum() >= 20          # the rim is fractional
    ref = sphere_gbuffer(32, 24).mask
    assert np.all((cov == ref) | _band(ref > 0))        # ... and only the rim


# ---------------------------------------------------------------------------- uv space

def test_uv_gbuffer_islands_and_margin():
    mesh = M.cylinder(segments=32)
    g0, h0 = uv_gbuffer(mesh, 128, margin=0)
    g, h = uv_gbuffer(mesh, 128, margin=6)
    inside = h0.inside
    # texel centres: the uv channel is the texel's own uv inside islands
    j, i = np.meshgrid(np.arange(128), np.arange(128))
    np.testing.assert_allclose(g.uv[inside, 0], ((j + 0.5) / 128)[inside], atol=1e-6)
    np.testing.assert_allclose(g.uv[inside, 1], (1 - (i + 0.5) / 128)[inside], atol=1e-6)
    # the side island (v in [0, 1/2]) is covered, the gap between the cap discs is not
    assert inside[70:127].all() and not inside[2, 64]
    # the margin does not change texels inside islands
    for name in ("position", "normal", "p_u", "p_v", "uv"):
        np.testing.assert_array_equal(getattr(g, name)[inside], getattr(g0, name)[inside])
    np.testing.assert_array_equal(h.inside, inside)
    # the margin covers exactly the texels within Chebyshev distance 6 of an island
    near = inside.copy()
    for _ in range(6):
        p = np.pad(near, 1)
        near = np.any([p[a:a + 128, b:b + 128] for a in range(3) for b in range(3)], 0)
    np.testing.assert_array_equal(g.mask > 0, near)
    assert not near.all()
    # margin texels copy an island texel: every margin position is one of the island's
    def rows(a):
        return {tuple(r) for r in a.reshape(-1, a.shape[-1]).tolist()}
    for name in ("position", "normal", "uv"):
        arr = getattr(g, name)
        assert rows(arr[near & ~inside]) <= rows(arr[inside])
    # plane p = (u, v, 0): dp/dx is one texel of p_u, dp/dy minus one texel of p_v
    pg, ph = uv_gbuffer(M.plane(center=(0.5, 0.5, 0.0)), 32, margin=0)
    np.testing.assert_allclose(ph.dp_dx, np.broadcast_to([1 / 32, 0, 0], (32, 32, 3)), atol=1e-7)
    np.testing.assert_allclose(ph.duv_dy, np.broadcast_to([0, -1 / 32], (32, 32, 2)), atol=1e-7)


def test_uv_margin_on_a_non_square_texture():
    """A 64 x 24 texture with three islands (one clipped by the texture's corner): the
    margin covers exactly the texels within Chebyshev distance ``margin`` of an island
    (brute force over all island texels), and a margin texel at distance d copies an
    island texel at distance exactly d (a path of d dilation steps ends no nearer), whose
    triangle it reports; a distance-1 texel with an island texel beside it (not only
    diagonally) copies that one (edge neighbours first)."""
    w, h, margin = 64, 24, 5
    uv = np.array([[0.10, 0.40], [0.30, 0.45], [0.18, 0.80],      # a slanted triangle
                   [0.55, 0.20], [0.75, 0.20], [0.75, 0.42],      # a right triangle
                   [0.90, 0.03], [1.00, 0.03], [1.00, 0.30]])     # at the corner (1, 0)
    verts = np.concatenate([uv * [2.0, 1.0], np.zeros((9, 1))], 1)
    mesh = M.Mesh(verts, np.arange(9).reshape(3, 3), uv, None, "islands")
    g, hits = uv_gbuffer(mesh, w, h, margin=margin)
    inside = hits.inside
    assert inside.sum() > 60 and not inside.all()
    ii, jj = np.nonzero(inside)
    rows, cols = np.mgrid[0:h, 0:w]
    cheb = np.maximum(np.abs(rows[..., None] - ii), np.abs(cols[..., None] - jj))  # (h, w, K)
    dist = cheb.min(-1)
    np.testing.assert_array_equal(g.mask > 0, dist <= margin)
    # the margin reaches exactly ``margin`` texels in both axes (rows and columns)
    for axis in (0, 1):
        span = lambda a: np.flatnonzero(a.any(axis=1 - axis))
        got, isl = span(g.mask > 0), span(inside)
        assert got.min() == max(isl.min() - margin, 0)
        assert got.max() == min(isl.max() + margin, (h, w)[axis] - 1)
    band = (dist > 0) & (dist <= margin)
    src_j = np.floor(g.uv[..., 0] * w).astype(int)
    src_i = np.floor((1 - g.uv[..., 1]) * h).astype(int)
    bi, bj = np.nonzero(band)
    si, sj = src_i[band], src_j[band]
    assert inside[si, sj].all()
    np.testing.assert_array_equal(np.maximum(np.abs(bi - si), np.abs(bj - sj)), dist[band])
    np.testing.assert_array_equal(hits.triangle[band], hits.triangle[si, sj])
    pad = np.pad(inside, 1)
    side = pad[:-2, 1:-1] | pad[2:, 1:-1] | pad[1:-1, :-2] | pad[1:-1, 2:]
    one = band & (dist == 1) & side
    assert one.sum() > 20
    assert np.all(np.abs(bi - si)[one[band]] + np.abs(bj - sj)[one[band]] == 1)


def test_uv_overlap_detected():
    assert uv_gbuffer(M.box(), 64)[1].overlap_texels == 0
    assert uv_gbuffer(M.with_uv(M.box(), "box"), 64)[1].overlap_texels == 0
    # a cylindrical projection folds the torus's inner half onto its outer half
    _, h = uv_gbuffer(M.with_uv(M.torus(), "cylindrical"), 64)
    assert h.overlap_texels > 0.9 * 64 * 64 and h.overlap.sum() == h.overlap_texels
    # two overlapping planes: the common quarter is reported
    a = M.plane(size=0.5, center=(0.25, 0.25, 0.0))
    b = M.Mesh(a.vertices + [0, 0, 1], a.faces, a.uv * 0.5 + 0.25, a.normals, "b")
    _, h = uv_gbuffer(M.concatenate([M.Mesh(a.vertices, a.faces, a.uv * 0.5, a.normals), b]), 64)
    assert h.overlap_texels == 16 * 16


def test_uv_gbuffer_errors():
    with pytest.raises(InputError, match="margin"):
        uv_gbuffer(M.box(), 16, margin=-1)
    with pytest.raises(InputError, match="needs uvs"):
        uv_gbuffer(M.Mesh(M.box().vertices, M.box().faces, None, None, "nouv"), 16)


# ------------------------------------------------------- the two phases, kernel vs NumPy

def _frame(mesh, cam, w, h, **kw):
    from cltex import raster
    return raster.visibility(mesh, [cam], w, h, **kw)


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_attribute_kernel_matches_float64_reference(scene, tmp_path, runtime):
    """kernels/gbuffer.cl (float32) against the float64 NumPy attribute phase at every
    pixel: measured errors ~1e-6 relative; tolerances 10-50x that."""
    from cltex import raster
    from cltex.raster_attributes import resolve_reference
    mesh, cam = SCENES[scene](tmp_path)
    frame = _frame(mesh, cam, 72, 56)
    items = frame.items()
    got = raster.attributes(mesh, frame, items, footprint=True, runtime=runtime)
    ref = resolve_reference(mesh, frame, items)
    s = mesh.scale
    tol = {"position": 1e-5 * s, "normal": 1e-5, "p_u": 2e-5 * s, "p_v": 2e-5 * s, "uv": 1e-5,
           "view_dir": 1e-5, "mask": 0, "bary": 5e-5, "face_normal": 1e-6,
           "duv_dx": 2e-5, "duv_dy": 2e-5, "dp_dx": 2e-5 * s, "dp_dy": 2e-5 * s}
    for name, t in tol.items():
        err = np.abs(got[name] - ref[name]).max()
        assert err <= t, (name, err)
    np.testing.assert_allclose(got["depth"], ref["depth"], rtol=1e-5, atol=1e-7)


def test_uv_space_kernel_matches_reference(runtime):
    from cltex import raster
    from cltex.raster_attributes import resolve_reference
    from cltex.raster_uv import uv_layout
    mesh = M.torus(major_segments=24, minor_segments=12)
    frame = uv_layout(mesh, 64, 64, margin=0).frame
    items = frame.items()
    got = raster.attributes(mesh, frame, items, footprint=True, runtime=runtime)
    ref = resolve_reference(mesh, frame, items)
    for name in ("position", "normal", "uv", "bary", "duv_dx", "dp_dy"):
        assert np.abs(got[name] - ref[name]).max() < 2e-5, name
    np.testing.assert_array_equal(got["view_dir"], got["normal"])
    assert not got["depth"].any()


def test_span_scan_equals_bounding_box_scan():
    """Wide triangles are scanned by row spans: the same pixels as testing every pixel of
    the bounding box, bit for bit, including nearly horizontal and vertical edges (whose
    first guess is wrong and found again by bisection) and pixel centres on edges."""
    from cltex.raster_scan import scan
    rng = np.random.default_rng(7)
    w = h = 48
    tris = [rng.uniform(-10, 58, (40, 3, 2)),                         # big, overlapping
            np.array([[[0, 0.5], [48, 0.5 + 1e-9], [0, 40]],           # nearly horizontal
                      [[3.5, 0], [3.5 + 1e-12, 48], [40, 20]],         # nearly vertical
                      [[0.5, 0.5], [40.5, 0.5], [0.5, 40.5]],          # edges through centres
                      [[40.5, 0.5], [40.5, 40.5], [0.5, 40.5]]])]      # ... and its neighbour
    sx = np.concatenate([t[..., 0] for t in tris])
    sy = np.concatenate([t[..., 1] for t in tris])
    depth = rng.uniform(-1, 1, (len(sx), 3)) * [0.01, 0.01, 1]
    # every triangle through the bounding-box test, then every one through row spans
    box, cov_box = scan(sx, sy, w, h, depth=depth, count=True, span_width=10 ** 9)
    span, cov_span = scan(sx, sy, w, h, depth=depth, count=True, span_width=1)
    np.testing.assert_array_equal(box, span)
    np.testing.assert_array_equal(cov_box, cov_span)
    # the two right triangles of the square share their diagonal: covered exactly once
    sq = slice(len(sx) - 2, len(sx))
    _, cover = scan(sx[sq], sy[sq], w, h, count=True)
    assert cover.reshape(h, w)[:40, :40].max() == 1 and cover.reshape(h, w)[:40, :40].min() == 1


def test_chunks_do_not_change_the_result():
    """Small chunks split the candidates into many z-test batches and rows into pieces."""
    mesh, cam = M.torus(major_segments=40, minor_segments=16), CAM
    floor = M.plane(size=6.0, center=(0.0, 0.0, -0.4))
    scene = M.concatenate([mesh, floor])
    g0, h0 = rasterize(scene, cam, 80, 60)
    g1, h1 = rasterize(scene, cam, 80, 60, chunk=97)
    np.testing.assert_array_equal(h0.triangle, h1.triangle)
    np.testing.assert_array_equal(g0.position, g1.position)


def test_stacked_views_equal_separate_views(runtime):
    """Views stacked into one canvas (one attribute launch) give each view's G-buffer."""
    from cltex import raster
    mesh = M.uv_sphere(segments=32, rings=16)
    cams = [Camera(eye=(0.0, -3.0, 0.5)), Camera(eye=(0.0, -3.0, 0.5), target=(0.8, 0.0, 0.2))]
    frame = raster.visibility(mesh, cams, 40, 30)
    assert frame.height == 2 * 30 + 1 and not (frame.winner[30 * 40:31 * 40] >= 0).any()
    ch = raster.attributes(mesh, frame, runtime=runtime)
    for c, r in zip(cams, frame.rows):
        gb, _ = rasterize(mesh, c, 40, 30, runtime=runtime)
        for name in ("position", "normal", "uv", "p_u", "view_dir", "depth", "mask"):
            part = ch[name][r * 40:(r + 30) * 40].reshape(getattr(gb, name).shape)
            np.testing.assert_array_equal(part, getattr(gb, name), err_msg=name)


def test_footprint_channels_only_when_asked():
    mesh = M.uv_sphere(segments=24, rings=12)
    g0, h0 = rasterize(mesh, CAM, 48, 40)
    g1, h1 = rasterize(mesh, CAM, 48, 40, footprint=False)
    assert h1.bary is None and h1.duv_dx is None and h1.dp_dy is None
    np.testing.assert_array_equal(h0.triangle, h1.triangle)
    for name in ("position", "normal", "p_u", "p_v", "uv", "depth", "mask", "view_dir"):
        np.testing.assert_array_equal(getattr(g0, name), getattr(g1, name))


@pytest.mark.parametrize("footprint", [False, "width"])
def test_attributes_on_device_planes_equal_the_upload(runtime, footprint):
    """raster.attributes_on_device: the device G-buffer the attribute kernel writes in the
    same launch (GB_DEVICE) holds exactly what uploading its GBuffer gives (the planes of
    gbuffer_device, pad and degenerate-frame list included), and device_gbuffer returns it."""
    import pyopencl as cl

    from cltex import raster

    from cltex import gbuffer_device as gd
    from cltex.camera import Camera
    from cltex.mesh_primitives import uv_sphere

    mesh = uv_sphere(32, 16)
    frame = raster.visibility(mesh, [Camera(eye=(0.0, -3.0, 0.4), target=(0.0, 0.0, 0.0),
                                            up=(0.0, 0.0, 1.0), fov=40.0)], 64, 48)
    pix = np.flatnonzero(frame.winner >= 0).astype(np.int32)
    pix[::7] = -1                                          # misses among the items
    gb, ch = raster.attributes_on_device(mesh, frame, pix, (1, len(pix)), footprint=footprint,
                                         runtime=runtime)
    assert ("footprint" in ch) == (footprint == "width")
    dg = gd.device_gbuffer(runtime, gb)
    ref = gd._upload_gbuffer(runtime, gb, np.float32)
    count = dg.pad + gd.GPLANES * dg.npix
    got, want = np.empty(count, np.float32), np.empty(count, np.float32)
    cl.enqueue_copy(runtime.queue, got, dg.buf)
    cl.enqueue_copy(runtime.queue, want, ref.buf)
    assert (dg.pad, dg.npix, dg.nfix) == (ref.pad, ref.npix, ref.nfix)
    np.testing.assert_array_equal(got, want)
    assert gb.mask.sum() == len(pix) - len(pix[::7])
