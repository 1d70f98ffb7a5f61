"""The "adjacent_faces" bake margin (cltex.raster_margin through raster_uv.uv_layout): a
margin texel past a seam continues the surface across it, against float64 references
built from the meshes' own geometry; open borders and the default "extend" unchanged."""

import numpy as np
import pytest

from cltex import mesh as meshes
from cltex.bake_textures import albedo_texture, encode_levels
from cltex.errors import InputError
from cltex.raster_margin import MAX_STEPS
from cltex.raster_uv import MARGIN_TYPES, uv_layout
from cltex.scene import NoiseSpec

W, H, MARGIN = 192, 128, 12      # box atlas cells of 64 x 64 texels
SHRINK = 0.6                     # islands scaled about their centres: >= 25 texels apart
POS_TOL = 1e-4                   # float32 attribute kernel, positions of size <= 0.5


def shrunk_box(drop=()):
    """The box primitive with each face's island scaled by SHRINK about its centre (room
    for a 12-texel margin between islands); ``drop``: face groups (0..5) left out."""
    b = meshes.box()
    uv = b.uv.copy()
    for g in range(6):
        s = slice(4 * g, 4 * g + 4)
        c = uv[s].mean(0)
        uv[s] = c + (uv[s] - c) * SHRINK
    keep = [f for f in range(12) if f // 2 not in drop]
    return meshes.Mesh(b.vertices, b.faces[keep], uv, b.normals, "box")


def seam_sphere():
    """uv sphere (16 x 8) with its uvs in [0.1, 0.9]: the u = 0/1 seam has room for a
    margin inside the image."""
    s = meshes.uv_sphere(segments=16, rings=8)
    return meshes.Mesh(s.vertices, s.faces, s.uv * 0.8 + 0.1, s.normals, "sphere")


def layouts(mesh, w=W, h=H, margin=MARGIN, **kw):
    return {t: uv_layout(mesh, w, h, margin=margin, margin_type=t, **kw) for t in MARGIN_TYPES}


def positions(lay):
    return lay.band(0, lay.height)[0].position.reshape(-1, 3).astype(np.float64)


def landed(lay):
    """Margin texels that resolve themselves (they landed across a seam)."""
    idx = np.arange(lay.width * lay.height)
    return (lay.src == idx) & ~lay.inside


def box_side_bands(mesh, w, h, margin):
    """Per texel of the margin bands beside an island side (not its corner squares), in
    float64 from the box's own uvs: (texel, face group, texel distance d outside the side,
    the expected position: the side's point beside the texel, moved d texels onto the
    next face, i.e. along minus the group's outward normal)."""
    out = []
    i, j = np.divmod(np.arange(w * h), w)
    x, y = j + 0.5, i + 0.5
    for g in range(6):
        vs = np.arange(4 * g, 4 * g + 4)
        px = mesh.uv[vs, 0] * w
        py = (1 - mesh.uv[vs, 1]) * h
        x0, x1, y0, y1 = px.min(), px.max(), py.min(), py.max()
        cx, cy = np.clip(x, x0, x1), np.clip(y, y0, y1)
        dx, dy = x - cx, y - cy
        side = ((dx != 0) ^ (dy != 0)) & (np.maximum(abs(dx), abs(dy)) <= margin)
        d = np.abs(dx + dy)[side]
        # position at the clamped uv: bilinear over the island's corners (a square face)
        s = (cx[side] - x0) / (x1 - x0)
        t = (cy[side] - y0) / (y1 - y0)
        P = mesh.vertices[vs]
        corner = lambda qx, qy: P[np.argmin(abs(px - qx) + abs(py - qy))]   # noqa: E731
        p00, p10, p01 = corner(x0, y0), corner(x1, y0), corner(x0, y1)
        edge = p00 + s[:, None] * (p10 - p00) + t[:, None] * (p01 - p00)
        wpp = np.linalg.norm(p10 - p00) / (x1 - x0)          # world units per texel
        normal = mesh.normals[vs[0]]
        out.append((np.flatnonzero(side), np.full(side.sum(), g), d,
                    edge - normal * (d * wpp)[:, None]))
    return [np.concatenate(c) for c in zip(*out)]


def test_box_margin_continues_onto_the_adjacent_face():
    mesh = shrunk_box()
    lays = layouts(mesh)
    tex, group, d, want = box_side_bands(mesh, W, H, MARGIN)
    assert tex.size > 6 * 4 * 30 * 8               # the bands are there
    for t, lay in lays.items():
        got = positions(lay)[tex]
        err = np.linalg.norm(got - want, axis=1)
        face = lay.faces(0, H)[tex]
        if t == "adjacent_faces":
            assert landed(lay)[tex].all()
            assert err.max() < POS_TOL, err.max()
            # on the face across the seam: another island, its plane holds the point
            assert np.all(face // 2 != group)
            n = mesh.face_normals[face]
            on_plane = np.einsum("ni,ni->n", got - mesh.vertices[mesh.faces[face, 0]], n)
            assert np.abs(on_plane).max() < POS_TOL
            # outward in uv is onward across the edge: distance from the island's own plane
            own = mesh.normals[4 * group]
            off_plane = -np.einsum("ni,ni->n", got - mesh.vertices[4 * group], own)
            wpp = 1.0 / (SHRINK * (1 - 2 * 0.02) / 3 * W)
            assert np.abs(off_plane - d * wpp).max() < POS_TOL
        else:
            # extend: the island's own edge texels (on its own plane), so the reference fails
            assert np.all(face // 2 == group)
            assert np.mean(err > 0.5 / 64) > 0.9


def sphere_reference(mesh, x, y, w, h):
    """Float64 position of the mesh at pixel points (x, y): barycentric interpolation in
    the face containing each point (brute force), NaN where none does."""
    uvc = mesh.uv[mesh.faces]
    sx, sy = uvc[..., 0] * w, (1 - uvc[..., 1]) * h
    out = np.full((len(x), 3), np.nan)
    for f in range(len(mesh.faces)):
        (ax, bx, cx), (ay, by, cy) = sx[f], sy[f]
        den = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
        if den == 0:
            continue
        l0 = ((by - cy) * (x - cx) + (cx - bx) * (y - cy)) / den
        l1 = ((cy - ay) * (x - cx) + (ax - cx) * (y - cy)) / den
        l2 = 1 - l0 - l1
        inside = (l0 >= -1e-12) & (l1 >= -1e-12) & (l2 >= -1e-12)
        P = mesh.vertices[mesh.faces[f]]
        out[inside] = (l0[:, None] * P[0] + l1[:, None] * P[1] + l2[:, None] * P[2])[inside]
    return out


def test_sphere_margin_continues_across_the_u_seam():
    mesh = seam_sphere()
    w, h, margin = 160, 96, 8
    lays = layouts(mesh, w, h, margin)
    i, j = np.divmod(np.arange(w * h), w)
    x, y = j + 0.5, i + 0.5
    # left of the u = 0 seam, below and above the pole rings' rows
    ring = 0.8 * h / 8
    sel = (x < 0.1 * w) & (x > 0.1 * w - margin) & (y > 0.1 * h + ring) & (y < 0.9 * h - ring)
    tex = np.flatnonzero(sel)
    d = 0.1 * w - x[tex]
    # the same distance inside the other end of the seam, at the same height
    want = sphere_reference(mesh, 0.9 * w - d, y[tex], w, h)
    assert not np.isnan(want).any()
    for t, lay in lays.items():
        got = positions(lay)[tex]
        err = np.linalg.norm(got - want, axis=1)
        az = np.arctan2(got[:, 1], got[:, 0])
        if t == "adjacent_faces":
            assert landed(lay)[tex].all()
            assert err.max() < POS_TOL, err.max()
            # past the seam (azimuth 0): negative azimuth, growing with the distance
            assert np.all(az < 0)
            order = np.lexsort((d, y[tex]))
            same_row = np.diff(y[tex][order]) == 0
            assert np.all(np.diff(az[order])[same_row] < 0)
        else:
            assert np.all(az >= -1e-6)               # extend stays on the seam's own side
            assert err.max() > 0.1


def test_baked_margin_equals_the_other_island_at_the_corresponding_point(runtime):
    """A world-position noise albedo baked on the adjacent_faces layout: each side-band
    margin texel's 8-bit levels equal the bake inside the other island, bilinear at the
    point the margin texel's position has there (uv from the face's float64 barycentrics),
    within 1.5 levels (rounding and the bilinear error of a smooth noise)."""
    mesh = shrunk_box()
    noise = NoiseSpec(pattern="fbm", octaves=2, frequency=3.0)
    tex, group, d, want = box_side_bands(mesh, W, H, MARGIN)
    keep = d >= 1.5                    # the mapped point has island texels all around
    tex, want = tex[keep], want[keep]
    errs = {}
    for t, lay in layouts(mesh).items():
        gb = lay.band(0, H)[0]
        lv = encode_levels(albedo_texture(gb, source="noise", noise=noise, runtime=runtime),
                           8, srgb=True, runtime=runtime).reshape(H * W, 3).astype(float)
        inside = lay.inside
        # the expected point's uv on the face across (the one the float64 reference names)
        face = np.array([np.argmin(np.abs(np.einsum(
            "fi,fi->f", p - mesh.vertices[mesh.faces[:, 0]], mesh.face_normals))
            + 1e9 * (np.arange(len(mesh.faces)) // 2 == g)) for p, g in zip(want, group[keep])])
        V = mesh.vertices[mesh.faces[face]]
        T = np.stack([V[:, 1] - V[:, 0], V[:, 2] - V[:, 0]], -1)          # (n, 3, 2)
        bc = np.array([np.linalg.lstsq(Ti, pi - v0, rcond=None)[0]
                       for Ti, pi, v0 in zip(T, want, V[:, 0])])
        uv = mesh.uv[mesh.faces[face]]
        q = uv[:, 0] + bc[:, :1] * (uv[:, 1] - uv[:, 0]) + bc[:, 1:] * (uv[:, 2] - uv[:, 0])
        fx, fy = q[:, 0] * W - 0.5, (1 - q[:, 1]) * H - 0.5
        j0, i0 = np.floor(fx).astype(int), np.floor(fy).astype(int)
        ax, ay = (fx - j0)[:, None], (fy - i0)[:, None]
        nb = [(i0 + di) * W + (j0 + dj) for di in (0, 1) for dj in (0, 1)]
        cell = np.all([inside[k] for k in nb], 0)       # island texels all around
        assert cell.sum() > 1000
        c = [lv[k][cell] for k in nb]
        ax, ay = ax[cell], ay[cell]
        bil = (c[0] * (1 - ax) * (1 - ay) + c[1] * ax * (1 - ay) + c[2] * (1 - ax) * ay
               + c[3] * ax * ay)
        errs[t] = np.abs(lv[tex][cell] - bil)
    # 1 level of rounding plus the bilinear error of this smooth noise (a cell spans about
    # 4 levels: half a level of curvature at most); extend is off by the noise's variation
    e = errs["adjacent_faces"]
    assert e.max() <= 1.5 and np.median(e) <= 0.5, (e.max(), np.median(e))
    assert np.median(errs["extend"]) > 4.0                  # the check can fail


def test_box_margin_matches_blender_adjacent_faces():
    """Blender 5.0's ADJACENT_FACES bake of the world position on the same box
    (tests/data/margin_blender.npz, bench/peers/blender_margin.py): Blender takes the value
    bilinear from its baked image at its mapped point, so it departs from the exact
    continuation where that sample reaches past the other island's edge (up to 0.9 texel
    for texels within 1.5 texels of the seam, 0.19 beyond); cltex resolves the exact point.
    Side-band texels: within 1 texel of Blender, within 0.25 beyond 1.5 texels from the
    seam, most within 0.01 texel; extend is more than a texel off for most of them."""
    from pathlib import Path

    bl = np.load(Path(__file__).parent / "data" / "margin_blender.npz")["adjacent"]
    bl = bl.reshape(-1, 3).astype(np.float64)
    mesh = shrunk_box()
    tex, group, d, want = box_side_bands(mesh, W, H, MARGIN)
    wpp = 1.0 / (SHRINK * (1 - 2 * 0.02) / 3 * W)           # world units per texel
    lays = layouts(mesh)
    err = {t: np.linalg.norm(positions(lay)[tex] - bl[tex], axis=1) / wpp
           for t, lay in lays.items()}
    e = err["adjacent_faces"]
    assert e.max() < 1.0 and e[d > 1.5].max() < 0.25, (e.max(), e[d > 1.5].max())
    assert np.mean(e < 0.01) > 0.75
    assert np.mean(err["extend"] > 1.0) > 0.75
    inside = lays["adjacent_faces"].inside
    assert np.abs(positions(lays["adjacent_faces"])[inside] - bl[inside]).max() < 1e-3


def test_open_borders_fall_back_to_extend():
    """A plane (every island edge open) is extend bit for bit; a box without its +z face:
    the margins across the hole's edges are extend, the others land as on the closed box."""
    lays = layouts(meshes.plane(segments=(3, 2)), 80, 60, 6)
    a, b = lays["extend"], lays["adjacent_faces"]
    assert np.array_equal(a.src, b.src) and np.array_equal(a.frame.winner, b.frame.winner)
    assert np.array_equal(positions(a), positions(b))
    full = layouts(shrunk_box())
    holed = layouts(shrunk_box(drop=(2,)))
    renum = lambda f: np.where(f >= 6, f - 2, f)              # noqa: E731  faces 4, 5 gone
    check_fallback(full, holed, lambda src, to: to // 2 == 2, renum, dropped=(2,))


def check_fallback(full, cut, crosses, renum, dropped=()):
    """Margin texels of ``full``'s adjacent layout that landed from face ``src`` into face
    ``to`` with ``crosses(src, to)`` are extend in ``cut``'s (bit for bit); the others
    (whose source face's group is not ``dropped``) land there in the same face at the
    same position."""
    fa = full["adjacent_faces"]
    to = fa.faces(0, H)
    src = full["extend"].faces(0, H)
    lost = crosses(src, to)
    kept = (src >= 0) & ~np.isin(src // 2, dropped)
    across = landed(fa) & lost
    others = landed(fa) & ~lost & kept
    assert across.sum() > 2 * 30 * 8 and others.sum() > across.sum()   # >= 2 sides
    cx, ca = cut["extend"], cut["adjacent_faces"]
    assert not landed(ca)[across].any()
    assert np.array_equal(ca.src[across], cx.src[across])
    assert np.array_equal(positions(ca)[across], positions(cx)[across])
    assert landed(ca)[others].all()
    assert np.array_equal(ca.faces(0, H)[others], renum(to[others]))
    assert np.abs(positions(ca)[others] - positions(fa)[others]).max() < POS_TOL


def test_non_manifold_edges_fall_back_to_extend():
    """A fin on the box edge between its +x and +y faces (groups 0 and 1; the fin's uvs
    are one point, so it has no texels): three faces on that edge, no twin, so the margins
    across it are extend; the rest land as on the closed box."""
    b = shrunk_box()
    fin_v = np.array([[0.5, 0.5, -0.5], [0.5, 0.5, 0.5], [1.0, 1.0, 0.0]])
    v = np.concatenate([b.vertices, fin_v])
    uv = np.concatenate([b.uv, np.zeros((3, 2))])
    n = len(b.vertices)
    faces = np.concatenate([b.faces, [[n, n + 1, n + 2]]])
    fin = meshes.Mesh(v, faces, uv, np.concatenate([b.normals, [[0.7, 0.7, 0]] * 3]), "fin")
    full, cut = layouts(b), layouts(fin)
    def crosses(src, to):
        return np.isin(src // 2, (0, 1)) & np.isin(to // 2, (0, 1)) & (src // 2 != to // 2)

    check_fallback(full, cut, crosses, lambda f: f)


def test_default_is_extend_bit_for_bit():
    """uv_layout's integer maps as main computed them before margin_type existed (sha256
    of src, frame.winner, overlap), and the default's G-buffer is "extend"'s."""
    import hashlib

    s = meshes.uv_sphere(segments=16, rings=8)
    cases = {"box": (meshes.box(), 256, 171, 16, "6f8be79238f7ac0d"),
             "sphere": (meshes.Mesh(s.vertices, s.faces, s.uv * 0.8 + 0.1, s.normals, "s"),
                        97, 64, 5, "13244c7d570e44fa")}
    for name, (m, w, h, margin, want) in cases.items():
        lay = uv_layout(m, w, h, margin=margin)
        dig = hashlib.sha256()
        for a in (lay.src, lay.frame.winner, lay.overlap):
            dig.update(np.ascontiguousarray(a).tobytes())
        assert dig.hexdigest()[:16] == want, name
        ext = uv_layout(m, w, h, margin=margin, margin_type="extend")
        assert np.array_equal(positions(lay), positions(ext))
        assert lay.margin_type == "extend"


def test_adjacent_layout_state_and_bands():
    """9 bytes a texel of whole-image maps either way; a few raster triangles per chain;
    visibility in bands of a few rows gives the same maps."""
    mesh = shrunk_box()
    lay = uv_layout(mesh, W, H, margin=MARGIN, margin_type="adjacent_faces")
    assert lay.src.nbytes + lay.frame.winner.nbytes + lay.overlap.nbytes == 9 * W * H
    extra = lay.frame.tri_q.shape[1] - len(mesh.faces)
    assert 0 < extra <= 3 ** MAX_STEPS * 3 * len(mesh.faces)
    small = uv_layout(mesh, W, H, margin=MARGIN, margin_type="adjacent_faces",
                      band_texels=5 * W)
    assert np.array_equal(small.src, lay.src)
    assert np.array_equal(small.frame.winner, lay.frame.winner)
    top = small.band(0, 40)[0].position
    assert np.array_equal(top, lay.band(0, H)[0].position[:40])


def test_margin_type_is_checked():
    with pytest.raises(InputError, match="margin_type"):
        uv_layout(meshes.plane(), 8, 8, margin_type="adjacent")
