"""Meshes: primitives and their uvs, smooth normals, tangents (exact on a plane, mirrored
islands, degenerate uv triangles), loading files through trimesh, and the errors."""

import numpy as np
import pytest

from cltex import mesh as M
from cltex.errors import InputError
from cltex.gbuffer import sphere_frame

PRIMITIVES = {
    "uv_sphere": lambda: M.uv_sphere(segments=32, rings=16),
    "ico_sphere": lambda: M.ico_sphere(subdivisions=2),
    "torus": lambda: M.torus(),
    "box": lambda: M.box((1.0, 2.0, 0.5)),
    "cylinder": lambda: M.cylinder(),
    "plane": lambda: M.plane(),
}


def _signed_volume(m):
    t = m.vertices[m.faces]
    return np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_primitives_are_well_formed(name):
    m = PRIMITIVES[name]()
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64
    assert m.uv is not None and np.isfinite(m.uv).all()
    assert np.all(m.uv >= 0) and np.all(m.uv[:, 1] <= 1)
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1, atol=1e-12)
    # the vertex normals agree with the faces' winding (outwards)
    assert np.all(np.einsum("fj,fkj->fk", m.face_normals, m.normals[m.faces]) > 0)
    tg = m.tangents
    assert not tg.degenerate.any() and not tg.mirrored.any()
    if name != "plane":
        assert _signed_volume(m) > 0  # closed and oriented outwards


def test_uv_sphere_uses_the_gbuffer_parametrisation():
    m = M.uv_sphere(radius=2.0, segments=16, rings=8)
    p, pu, pv = sphere_frame(m.uv[:, 0], m.uv[:, 1])
    np.testing.assert_allclose(m.vertices, 2 * p, atol=1e-12)
    # per-vertex tangents approximate 2 * the analytic ones away from the poles
    tg = m.tangents
    f = m.faces
    ok = np.abs(p[f][..., 2]) < 0.8
    a, b = tg.p_u[ok], 2 * pu[f][ok]
    cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    assert np.all(cos > 0.99)
    np.testing.assert_allclose(np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1), rtol=0.15)


def test_ico_sphere_and_projections():
    m = M.ico_sphere(subdivisions=3)
    assert len(m.faces) == 20 * 4 ** 3
    np.testing.assert_allclose(np.linalg.norm(m.vertices, axis=1), 1, atol=1e-12)
    # spherical uv: v from the height, u continuous across the seam (no mirrored faces)
    np.testing.assert_allclose(m.uv[:, 1], np.arccos(-m.vertices[:, 2]) / np.pi, atol=1e-12)
    assert not m.tangents.mirrored.any() and not m.tangents.degenerate.any()
    span = np.ptp(m.uv[m.faces][..., 0], axis=1)
    assert span.max() <= 0.2 + 1e-12  # the five triangles around a pole
    with pytest.raises(InputError, match="projection"):
        M.with_uv(m, "planar")


def test_plane_tangents_exact():
    # dyadic sizes: every step is exact in floating point, so the tangents are too
    m = M.plane(size=(2.0, 4.0), segments=(4, 2), center=(1.0, 0.0, 0.5))
    tg = m.tangents
    np.testing.assert_array_equal(tg.p_u, np.broadcast_to([2.0, 0, 0], tg.p_u.shape))
    np.testing.assert_array_equal(tg.p_v, np.broadcast_to([0, 4.0, 0], tg.p_v.shape))
    # an affine uv map u = (x + y) / 2, v = y: dp/du = (2, 0, 0), dp/dv = (-1, 1, 0)
    uv = np.stack([(m.vertices[:, 0] + m.vertices[:, 1]) / 2, m.vertices[:, 1]], -1)
    tg = M.Mesh(m.vertices, m.faces, uv).tangents
    np.testing.assert_allclose(tg.p_u.reshape(-1, 3), np.broadcast_to([2.0, 0, 0], (48, 3)), atol=1e-12)
    np.testing.assert_allclose(tg.p_v.reshape(-1, 3), np.broadcast_to([-1.0, 1, 0], (48, 3)), atol=1e-12)


def test_mirrored_island_keeps_its_handedness():
    """The right half of a strip maps x -> u mirrored, sharing the mirror-line vertices
    (same uv on both sides). Each side keeps its own frame: p_u = +-x, never averaged to 0."""
    x = np.array([0.0, 1.0, 2.0])
    v = np.array([[a, b, 0.0] for b in (0.0, 1.0) for a in x])  # 0 1 2 / 3 4 5
    uv = np.array([[a if a <= 1 else 2 - a, b] for b in (0.0, 1.0) for a in x])
    f = np.array([[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]])
    tg = M.Mesh(v, f, uv).tangents
    assert tg.mirrored.tolist() == [False, False, True, True]
    np.testing.assert_allclose(tg.p_u[:2].reshape(-1, 3), np.broadcast_to([1.0, 0, 0], (6, 3)))
    np.testing.assert_allclose(tg.p_u[2:].reshape(-1, 3), np.broadcast_to([-1.0, 0, 0], (6, 3)))
    np.testing.assert_allclose(tg.p_v.reshape(-1, 3), np.broadcast_to([0, 1.0, 0], (12, 3)))
    hand = np.sign(np.einsum("fkj,fkj->fk", np.cross(tg.p_u, tg.p_v), np.broadcast_to([0, 0, 1.0], (4, 3, 3))))
    assert hand.tolist() == [[1] * 3, [1] * 3, [-1] * 3, [-1] * 3]


def test_degenerate_uv_triangles_flagged():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    uv = np.array([[0, 0], [1, 0], [0, 1], [0.5, 0.5]])  # face 1: collinear uvs
    m = M.Mesh(v, [[0, 1, 2], [1, 3, 2]], uv)
    tg = m.tangents
    assert tg.degenerate.tolist() == [False, True]
    assert np.isfinite(tg.p_u).all() and np.isfinite(tg.p_v).all()
    # its corners borrow the vertex frames of the good face; vertex 3 has none: a unit frame
    np.testing.assert_allclose(tg.p_u[1, [0, 2]], [[1, 0, 0], [1, 0, 0]])
    np.testing.assert_allclose(np.linalg.norm(tg.p_u[1, 1]), 1)
    np.testing.assert_allclose(np.cross(tg.p_u[1, 1], tg.p_v[1, 1]), [0, 0, 1], atol=1e-12)
    # without uvs every face is degenerate and gets the frame around the normal
    assert M.Mesh(v, [[0, 1, 2]]).tangents.degenerate.all()


def test_smooth_normals_are_area_weighted():
    # a vertex shared by a big face in z = 0 and a small face in x = 0
    v = np.array([[0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0, -1], [0, 1, 0]], float)
    m = M.Mesh(v, [[0, 1, 2], [0, 3, 4]])
    n = 16 * np.array([0, 0, 1.0]) + 1 * np.array([1.0, 0, 0])  # weights 2 x area
    np.testing.assert_allclose(m.normals[0], n / np.linalg.norm(n))


def test_transformed_mirror_keeps_outward_faces():
    mirror = np.diag([-1.0, 1, 1, 1])
    m = M.box().transformed(mirror)
    assert _signed_volume(m) > 0
    assert np.all(np.einsum("fj,fkj->fk", m.face_normals, m.normals[m.faces]) > 0)


def test_mesh_errors():
    v = np.zeros((3, 3))
    with pytest.raises(InputError, match="empty mesh"):
        M.Mesh(np.zeros((0, 3)), np.zeros((0, 3), int), name="e.obj")
    with pytest.raises(InputError, match="finite"):
        M.Mesh(np.array([[0, 0, 0], [1, np.nan, 0], [0, 1, 0]]), [[0, 1, 2]])
    with pytest.raises(InputError, match="out of range"):
        M.Mesh(v, [[0, 1, 3]])
    with pytest.raises(InputError, match="faces"):
        M.Mesh(v, [[0.0, 1.0, 2.0]])
    with pytest.raises(InputError, match="uv"):
        M.Mesh(v, [[0, 1, 2]], uv=np.zeros((2, 2)))
    with pytest.raises(InputError, match="segments"):
        M.torus(major_segments=2)
    with pytest.raises(InputError, match=r"rings: expected an integer, got 2\.5"):
        M.uv_sphere(rings=2.5)
    with pytest.raises(InputError, match=r"subdivisions: expected an integer 0\.\.8, got 9"):
        M.ico_sphere(subdivisions=9)


def test_face_cross_and_scale_are_computed_once():
    """``face_cross`` is public (raster culls with it), read-only and cached like ``scale``;
    the primitives are still importable from cltex.mesh."""
    from cltex import mesh_primitives

    m = M.box()
    fc = m.face_cross
    assert fc is m.face_cross and not fc.flags.writeable
    t = m.vertices[m.faces]
    np.testing.assert_array_equal(fc, np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]))
    np.testing.assert_allclose(m.areas, 0.5 * np.linalg.norm(fc, axis=1))
    assert m.scale == pytest.approx(np.sqrt(3)) and "scale" in vars(m)
    assert M.uv_sphere is mesh_primitives.uv_sphere and M.cylinder is mesh_primitives.cylinder


# ----------------------------------------------------------------------------- loading

trimesh = pytest.importorskip("trimesh")


def test_load_obj_keeps_uvs_and_normals(tmp_path):
    src = M.uv_sphere(segments=12, rings=6)
    path = tmp_path / "s.obj"
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in src.vertices]
    lines += [f"vt {u:.17g} {v:.17g}" for u, v in src.uv]
    lines += [f"vn {x:.17g} {y:.17g} {z:.17g}" for x, y, z in src.normals]
    lines += ["f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in f) for f in src.faces]
    path.write_text("\n".join(lines) + "\n")
    m = M.load_mesh(path)
    assert m.name == str(path) and len(m.faces) == len(src.faces)
    # compare per corner (trimesh may reorder vertices)
    np.testing.assert_allclose(m.vertices[m.faces], src.vertices[src.faces], atol=1e-12)
    np.testing.assert_allclose(m.uv[m.faces], src.uv[src.faces], atol=1e-12)
    np.testing.assert_allclose(m.normals[m.faces], src.normals[src.faces], atol=1e-12)


@pytest.mark.parametrize("ext", ["ply", "stl", "off"])
def test_load_other_formats_generate_what_is_missing(tmp_path, ext):
    src = M.ico_sphere(subdivisions=2)
    path = tmp_path / f"s.{ext}"
    trimesh.Trimesh(src.vertices, src.faces, process=False).export(path)
    m = M.load_mesh(path, uv_projection="cylindrical")
    np.testing.assert_allclose(np.linalg.norm(m.vertices, axis=1), 1, atol=1e-6)
    assert len(m.faces) == len(src.faces) and m.uv is not None
    # smooth normals even from an STL (every triangle stored separately): ~ the position
    cos = np.sum(m.normals * m.vertices, 1) / np.linalg.norm(m.vertices, axis=1)
    assert cos.min() > 0.98


def test_load_glb_scene_flattens_node_transforms(tmp_path):
    scene = trimesh.Scene()
    box = M.box()
    t1 = trimesh.transformations.translation_matrix([3.0, 0, 0])
    t2 = trimesh.transformations.scale_matrix(2.0) @ trimesh.transformations.translation_matrix([0, 5.0, 0])
    scene.add_geometry(trimesh.Trimesh(box.vertices, box.faces, process=False), node_name="a", transform=t1)
    scene.add_geometry(trimesh.Trimesh(box.vertices, box.faces, process=False), node_name="b", transform=t2)
    path = tmp_path / "scene.glb"
    scene.export(path)
    m = M.load_mesh(path, uv_projection="box")
    assert len(m.faces) == 24
    lo, hi = m.bounds
    np.testing.assert_allclose(lo, [-1.0, -0.5, -1.0], atol=1e-6)
    np.testing.assert_allclose(hi, [3.5, 11.0, 1.0], atol=1e-6)
    assert _signed_volume(m) > 0


def test_load_errors_name_the_file(tmp_path):
    cases = {
        "missing.obj": None,
        "text.obj": "hello world\nthis is not a mesh\n",
        "text.ply": "hello\n",
        "empty.stl": "",
        "notes.txt": "hello",
        "nan.obj": "v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n",
        "range.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n",
        "points.obj": "v 0 0 0\nv 1 0 0\n",
    }
    for name, text in cases.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        with pytest.raises(InputError) as exc:
            M.load_mesh(path)
        msg = str(exc.value)
        assert msg.startswith(str(path)) and "\n" not in msg, msg
    with pytest.raises(InputError, match="projection"):
        M.load_mesh(tmp_path / "text.obj", uv_projection="planar")


def test_tangents_carried_through_a_uniform_scale_and_a_concatenation():
    """A mesh placed by a positive uniform scale and a translation from one whose frame was
    computed, and a concatenation, derive their tangent frames (Mesh.tangents) instead of
    accumulating again: the frame computed from scratch to 1e-12 relative, the same
    degenerate, mirrored and fallback flags, fallback corners' frames still unit. A rotation
    or a non-uniform scale computes it afresh."""
    base = M.uv_sphere(24, 12)
    base.tangents
    m = np.eye(4)
    m[:3, :3] *= 0.6
    m[:3, 3] = (1.0, -2.0, 0.5)
    placed = base.transformed(m)
    assert placed.__dict__.get("_tangent_source", (None,))[0] == "scaled"
    stretched = base.transformed(np.diag([1.0, 2.0, 1.0, 1.0]))
    assert "_tangent_source" not in stretched.__dict__
    floor = M.plane()
    both = M.concatenate([placed, stretched, floor])
    fresh = M.tangents(M.Mesh(both.vertices, both.faces, both.uv, both.normals))
    got = both.tangents
    for key in ("p_u", "p_v"):
        a, b = getattr(got, key), getattr(fresh, key)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    for key in ("degenerate", "mirrored", "fallback"):
        assert np.array_equal(getattr(got, key), getattr(fresh, key))
    fb = got.fallback
    if fb.any():
        assert np.allclose(np.linalg.norm(got.p_u[fb], axis=-1), 1.0)


def test_fallback_frames_stay_unit_when_carried():
    """Without uvs every corner has the fallback frame: carried through a uniform scale it
    stays the unit frame around the normal, as a fresh computation gives it."""
    plain = M.Mesh(M.uv_sphere(16, 8).vertices, M.uv_sphere(16, 8).faces)
    t = plain.tangents
    assert t.fallback.all()
    m = np.eye(4)
    m[:3, :3] *= 3.0
    placed = plain.transformed(m)
    fresh = M.tangents(M.Mesh(placed.vertices, placed.faces, None, placed.normals))
    np.testing.assert_allclose(placed.tangents.p_u, fresh.p_u, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(placed.tangents.p_v, axis=-1), 1.0)
