"""MikkTSpace tangents (cltex/mikktspace.py) against Blender's own (bpy 5.0.1,
MeshLoop.tangent / bitangent_sign, which call MikkTSpace; the fixture
tests/data/mikktspace_blender.npz comes from bench/peers/blender_mikktspace.py), and the
properties every frame has."""

from pathlib import Path

import numpy as np
import pytest

from cltex import mikktspace
from cltex.errors import InputError
from cltex.mesh import plane, uv_sphere

FIXTURE = np.load(Path(__file__).parent / "data" / "mikktspace_blender.npz")


@pytest.mark.parametrize("name", ["sphere", "torus", "mirrored", "degenerate_uv"])
def test_against_blender(name):
    """Every loop's tangent within 1e-5 of Blender's (measured <= 3.2e-6: Blender's float32),
    every bitangent sign equal: a UV sphere (poles, the seam), a torus, mirrored uvs
    (sign -1 on the mirrored half), a triangle of zero uv area (the reference's default
    (1, 0, 0) for it, its neighbours untouched)."""
    g = lambda k: FIXTURE[f"{name}_{k}"]          # noqa: E731
    t, s = mikktspace.corner_tangents(g("co")[g("vidx")], g("nrm"), g("uv"))
    assert np.abs(t - g("tan")).max() < 1e-5
    np.testing.assert_array_equal(s, g("sign"))
    if name == "mirrored":
        assert (s < 0).sum() > 50 and (s > 0).sum() > 50


def test_frames_are_orthonormal_and_follow_the_uvs():
    """On cltex's own sphere: unit tangents perpendicular to the normals; on a plane (u
    along +x, v along +y): tangent +x, sign +1, so bitangent = sign (n x t) = +y, the
    direction of increasing v (glTF's and Blender's convention)."""
    m = uv_sphere(1.0, 32, 16)
    f = mikktspace.mesh_corner_tangents(m)
    n = m.normals[m.faces]
    assert np.abs(np.linalg.norm(f[..., :3], axis=-1) - 1).max() < 1e-12
    assert np.abs(np.sum(f[..., :3] * n, -1)).max() < 1e-9
    p = plane((2.0, 2.0), segments=(3, 3))
    fp = mikktspace.mesh_corner_tangents(p)
    np.testing.assert_allclose(fp[..., :3].reshape(-1, 3), np.tile([1.0, 0, 0], (fp[..., 0].size, 1)), atol=1e-12)
    assert np.all(fp[..., 3] == 1)
    b = fp[..., 3:] * np.cross(p.normals[p.faces], fp[..., :3])
    np.testing.assert_allclose(b.reshape(-1, 3), np.tile([0, 1.0, 0], (b[..., 0].size, 1)), atol=1e-12)


def test_position_degenerate_triangle_takes_a_neighbours_tangent():
    """A triangle with two corners at one point contributes nothing, and its corners take
    the tangent of another corner at the same welded vertex."""
    g = lambda k: FIXTURE[f"torus_{k}"]           # noqa: E731
    pos, nrm, uv = g("co")[g("vidx")].astype(np.float64), g("nrm"), g("uv")
    t0, _ = mikktspace.corner_tangents(pos, nrm, uv)
    extra = np.arange(3)                           # a sliver on corners 0, 0, 1 of triangle 0
    pos2 = np.vstack([pos, pos[[0, 0, 1]]])
    nrm2, uv2 = np.vstack([nrm, nrm[[0, 0, 1]]]), np.vstack([uv, uv[[0, 0, 1]]])
    t, _ = mikktspace.corner_tangents(pos2, nrm2, uv2)
    np.testing.assert_allclose(t[:len(pos)], t0, atol=1e-12)          # the others unchanged
    np.testing.assert_allclose(t[len(pos):], t0[[0, 0, 1]], atol=1e-12)
    assert len(extra) == 3


def test_bad_input():
    with pytest.raises(InputError, match="positions, normals, uvs"):
        mikktspace.corner_tangents(np.zeros((4, 3)), np.zeros((4, 3)), np.zeros((4, 2)))
    with pytest.raises(InputError, match="uvs"):
        mikktspace.corner_tangents(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)))
    m = uv_sphere(1.0, 8, 4)
    from dataclasses import replace
    with pytest.raises(InputError, match="uv"):
        mikktspace.mesh_corner_tangents(replace(m, uv=None))


def test_welding_by_vertex_index_is_the_same():
    """corner_tangents(vertex=) (the weld over mesh vertices) equals the weld over
    corners, bit for bit, on a torus and on a mesh with duplicated vertices (two copies of
    each vertex: the exact-equality weld must still join them)."""
    from cltex.mesh import Mesh, torus

    for m in (torus(1.0, 0.4, 24, 12), None):
        if m is None:
            s = uv_sphere(1.0, 16, 8)
            v = np.concatenate([s.vertices, s.vertices])
            f = s.faces.copy()
            f[::2] += len(s.vertices)                  # every other face on the copies
            m = Mesh(v, f, uv=np.concatenate([s.uv, s.uv]),
                     normals=np.concatenate([s.normals, s.normals]))
        c = m.faces.reshape(-1)
        a = mikktspace.corner_tangents(m.vertices[c], m.normals[c], m.uv[c])
        b = mikktspace.corner_tangents(m.vertices[c], m.normals[c], m.uv[c], vertex=c)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
