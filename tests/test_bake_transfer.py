"""High-to-low baking (cltex/bake_transfer.py, kernels/bake_transfer.cl, the ``high`` job
key): against the analytic surface of examples/make_highpoly.py (a sphere displaced by a
known height, with exact normals), the kernel against its float64 reference, misses,
cages, AO of a floor beside a wall, supersampling, and bad input."""

import importlib.util
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cltex import bake, bake_transfer as bt, mikktspace
from cltex.errors import InputError
from cltex.imageio import read_image
from cltex.mesh import Mesh, plane, uv_sphere
from cltex.raster_uv import uv_layout

pytest.importorskip("trimesh")

_spec = importlib.util.spec_from_file_location(
    "make_highpoly", Path(__file__).parents[1] / "examples" / "make_highpoly.py")
mh = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mh)


def displaced(segments):
    s = uv_sphere(1.0, segments, segments)
    d = s.vertices / np.linalg.norm(s.vertices, axis=1, keepdims=True)
    return Mesh(mh.surface(d), s.faces, normals=mh.normal(d), name=f"high{segments}")


LOW = uv_sphere(1.0, 48, 24)


def texel_hits(tr, w=256, h=128):
    lay = uv_layout(tr.low, w, h, margin=0)
    ch = lay.band(0, h, footprint=True)[1]
    sel = np.flatnonzero(lay.inside)
    return bt.cast(tr, ch["position"][sel], ch["normal"][sel], lay.faces(0, h)[sel],
                   ch["bary"][sel]), ch, sel


def angles(a, b):
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, 1), -1, 1)))


def write_obj(path, mesh, uv=True):
    import trimesh
    from trimesh.visual import TextureVisuals

    vis = TextureVisuals(uv=mesh.uv) if uv and mesh.uv is not None else None
    trimesh.Trimesh(mesh.vertices, mesh.faces, vertex_normals=mesh.normals, visual=vis,
                    process=False).export(path, include_normals=True)
    return path


@pytest.fixture(scope="module")
def high160():
    return displaced(160)


def test_kernel_matches_the_float64_reference(high160, runtime):
    """normal_rgb (float32 kernel) within 2e-6 of normal_rgb_reference, tangent and object
    space, a swizzle and DirectX green; faces out of range (the kernel checks them) read
    as misses."""
    tr = bt.transfer(high160, LOW)
    hits, _, _ = texel_hits(tr, 128, 64)
    m = np.eye(4)
    m[:3, :3] = [[0, -2, 0], [2, 0, 0], [0, 0, 2]]          # rotate 90 about z, scale 2
    for kw in ({}, {"space": "object", "object_matrix": m},
               {"swizzle": ("-y", "+x", "+z"), "green": "directx"},
               {"space": "object", "swizzle": ("+z", "-x", "+y")}):
        got = bt.normal_rgb(tr, hits, runtime=runtime, **kw)
        ref = bt.normal_rgb_reference(tr, hits, **kw)
        assert np.abs(got - ref).max() < 2e-6, kw
    bad = bt.SourceHits(face=hits.face.copy(), bary=hits.bary, t=hits.t,
                        low_face=hits.low_face.copy(), low_bary=hits.low_bary,
                        distance=hits.distance, origin=hits.origin, direction=hits.direction)
    bad.face[:3] = [len(high160.faces), 10 ** 9, -5]
    bad.low_face[3] = len(LOW.faces)
    got = bt.normal_rgb(tr, bad, runtime=runtime)
    np.testing.assert_array_equal(got[:4], np.tile([0.5, 0.5, 1.0], (4, 1)))


def test_object_normals_converge_to_the_analytic_surface(runtime):
    """Object-space normals at the hits against the surface's exact normal: the error is
    the high mesh's own (interpolated vertex normals between its vertices), falling as
    its edge squared: measured mean 0.51 / 0.13 degrees at 80 / 160 segments (ratio 3.9),
    p99 1.76 / 0.45. Bounds: mean ratio > 3, p99 at 160 < 0.6 degrees."""
    means = []
    for seg in (80, 160):
        tr = bt.transfer(displaced(seg), LOW)
        hits, _, _ = texel_hits(tr)
        assert hits.hit.all()
        p = bt.high_points(tr, hits)
        n = 2.0 * bt.normal_rgb(tr, hits, space="object", runtime=runtime) - 1.0
        a = angles(n.astype(np.float64), mh.normal(p / np.linalg.norm(p, axis=1)[:, None]))
        means.append(a.mean())
    assert means[0] / means[1] > 3
    assert np.percentile(a, 99) < 0.6


def test_tangent_map_reads_back_as_the_high_normal(high160, runtime):
    """The tangent-space value, read as glTF / Blender / cltex's renderer read a map
    (mikktspace.to_world on the target's frame at the texel), is the high normal: within
    1e-4 degrees in float (measured 1.3e-5)."""
    tr = bt.transfer(high160, LOW)
    hits, _, _ = texel_hits(tr)
    c = 2.0 * bt.normal_rgb(tr, hits, runtime=runtime).astype(np.float64) - 1.0
    T, s, N = mikktspace.frames_at(mikktspace.corner_frames(LOW), hits.low_face, hits.low_bary)
    assert angles(mikktspace.to_world(c, T, s, N), bt.high_normals(tr, hits)).max() < 1e-4


def _distance_along(p, n):
    """float64 truth: s with |p + s n| = 1 + h(dir), the analytic surface along the ray
    through p (bisection on [-0.08, 0.08]: the surface lies within 0.05 of the sphere)."""
    lo, hi = np.full(len(p), -0.08), np.full(len(p), 0.08)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        q = p + mid[:, None] * n
        r = np.linalg.norm(q, axis=1)
        f = r - (1 + mh.height(q / r[:, None]))
        lo, hi = np.where(f < 0, mid, lo), np.where(f < 0, hi, mid)
    return 0.5 * (lo + hi)


def test_displacement_is_the_signed_distance_to_the_surface(high160):
    """hits.distance against the float64 distance along the same ray to the analytic
    surface: within 1.5e-3 world units (the 160-segment mesh's chord error, measured max
    1.2e-3 for the radius); positive outside the target."""
    tr = bt.transfer(high160, LOW)
    hits, ch, sel = texel_hits(tr)
    p = ch["position"][sel].astype(np.float64)
    n = -hits.direction.astype(np.float64)
    truth = _distance_along(p, n)
    assert np.abs(hits.distance - truth).max() < 1.5e-3
    assert (hits.distance > 0).mean() > 0.3 and (hits.distance < 0).mean() > 0.3


def test_cage_rays_and_wrong_cage(high160):
    """A cage (the target grown by 8%) casts from its point towards the target's: on a
    sphere those rays are radial, as the extrusion's are, so the hits agree (within
    1e-3 in distance); a cage with another triangle count is an error."""
    tr = bt.transfer(high160, LOW)
    grown = Mesh(LOW.vertices * 1.08, LOW.faces, uv=LOW.uv, normals=LOW.normals, name="cage")
    tc = bt.transfer(high160, LOW, cage=grown, max_ray_distance=0.2)
    a, _, _ = texel_hits(tr)
    b, _, _ = texel_hits(tc)
    assert b.hit.all()
    assert np.abs(a.distance - b.distance).max() < 1e-3
    with pytest.raises(InputError, match="cage.*2208"):
        bt.transfer(high160, LOW, cage=uv_sphere(1.1, 20, 10))


def test_no_overlap_is_an_error(high160):
    far = Mesh(high160.vertices + 10, high160.faces, name="far.obj")
    with pytest.raises(InputError, match="far.obj: does not overlap"):
        bt.transfer(far, LOW)


@pytest.mark.parametrize("kw", [{"extrusion": 1e30}, {"max_ray_distance": 1e12}])
def test_reach_beyond_float32_is_an_error(high160, kw):
    """An extrusion or ray length past 1000 x the meshes' size would put float32 ray
    origins at infinity: refused with the key named."""
    with pytest.raises(InputError, match=f"{next(iter(kw))}: expected at most 1000 x"):
        bt.transfer(high160, LOW, **kw)


def batch(tmp_path, text):
    path = tmp_path / "b.toml"
    path.write_text(textwrap.dedent(text))
    return path


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    d = tmp_path_factory.mktemp("meshes")
    high, low = mh.meshes(high_segments=120, low_segments=32)
    high.export(d / "high.obj", include_normals=True)
    low.export(d / "low.obj", include_normals=True)
    return d


def test_batch_bakes_every_kind_from_high(tmp_path, meshes, runtime):
    """A batch of the five transfer kinds: each written, the tangent map reads back (8-bit
    PNG decoded on the target's frames) within 0.6 degrees of the float bake (8-bit
    quantisation: 0.22 degrees per level at most), the displacement .npy spanning the
    relief's +-0.05 (between 0.03 and 0.06 at its largest), AO of this gentle relief in [0.5, 1] with mean in (0.9, 1) (16
    rays: a texel's value moves in steps of 1/16)."""
    path = batch(tmp_path, f"""
        [defaults]
        mesh = "{meshes / 'low.obj'}"
        high = "{meshes / 'high.obj'}"
        size = [256, 128]
        [[jobs]]
        kind = "normal"
        output = "t.png"
        [[jobs]]
        kind = "normal"
        output = "t.npy"
        [[jobs]]
        kind = "normal"
        normal_space = "object"
        output = "o.png"
        [[jobs]]
        kind = "height"
        output = "d.npy"
        [[jobs]]
        kind = "ao"
        rays = 16
        output = "ao.png"
        [[jobs]]
        kind = "albedo"
        noise = {{ pattern = "marble" }}
        output = "a.png"
    """)
    report = bake.run_batch(path, progress=False, runtime=runtime)
    assert report.exit_code == 0, report.format()
    t8 = read_image(tmp_path / "t.png")
    tf = np.load(tmp_path / "t.npy")
    a = angles((2 * t8 - 1).reshape(-1, 3).astype(np.float64),
               (2 * tf - 1).reshape(-1, 3).astype(np.float64))
    assert a.max() < 0.6
    ao = read_image(tmp_path / "ao.png")
    assert 0.5 <= ao.min() and ao.max() <= 1.0 and 0.9 < ao.mean() < 1.0
    d = np.load(tmp_path / "d.npy")
    assert np.abs(d).max() < 0.06 and np.abs(d).max() > 0.03
    o = read_image(tmp_path / "o.png")
    assert o.std() > 0.1


def test_misses_are_reported_masked_and_filled(tmp_path, runtime):
    """A high patch over the left half of a target plane: the right half's rays miss,
    the note counts them (exactly the texels right of the patch's edge), the mask marks
    them and the margin fills up to ``margin`` texels past the patch's edge."""
    low = plane((2.0, 1.0), segments=(4, 2))
    high = plane((1.0, 1.0), segments=(2, 2), center=(-0.5, 0.0, 0.01))
    write_obj(tmp_path / "low.obj", low)
    write_obj(tmp_path / "high.obj", high)
    path = batch(tmp_path, """
        [[jobs]]
        kind = "height"
        mesh = "low.obj"
        high = "high.obj"
        extrusion = 0.05
        size = [64, 32]
        margin = 4
        miss_mask = "miss.png"
        output = "d.npy"
    """)
    report = bake.run_batch(path, progress=False, runtime=runtime)
    assert report.exit_code == 0, report.format()
    note = " ".join(report.results[0].notes)
    assert "1024 of 2048 texels" in note
    miss = read_image(tmp_path / "miss.png")
    assert miss[:, 32:].min() == 1 and miss[:, :32].max() == 0
    d = np.load(tmp_path / "d.npy")
    np.testing.assert_allclose(d[:, :36], 0.01, atol=1e-6)      # 4 texels of margin
    assert np.all(d[:, 36:] == 0)


def test_ao_of_a_floor_beside_a_wall(tmp_path, runtime):
    """AO of a floor texel at distance x from a wall of height H (long in y): the
    unoccluded cosine-weighted fraction is 1 - (1 - x / sqrt(x^2 + H^2)) / 2 for an
    infinitely long wall; the wall here is 20 x longer than H, and texels are taken near its
    middle. Within 4 sigma of 256 rays' binomial error plus 0.01 (the wall's finite length)."""
    floor = plane((1.0, 1.0), segments=(1, 1), center=(0.5, 0.0, 0.0))   # x in [0, 1]
    wv = np.array([[0, -10, 0], [0, 10, 0], [0, 10, 0.5], [0, -10, 0.5]], float)
    wall = Mesh(wv, np.array([[0, 1, 2], [0, 2, 3]]), name="wall")
    both = Mesh(np.concatenate([floor.vertices, wv]),
                np.concatenate([floor.faces, wall.faces + len(floor.vertices)]), name="both")
    write_obj(tmp_path / "floor.obj", floor)
    write_obj(tmp_path / "both.obj", both, uv=False)
    path = batch(tmp_path, """
        [[jobs]]
        kind = "ao"
        mesh = "floor.obj"
        high = "both.obj"
        extrusion = 0.01
        rays = 256
        size = 32
        output = "ao.npy"
    """)
    report = bake.run_batch(path, progress=False, runtime=runtime)
    assert report.exit_code == 0, report.format()
    ao = np.load(tmp_path / "ao.npy")
    x = (np.arange(32) + 0.5) / 32
    truth = 1 - (1 - x / np.sqrt(x * x + 0.25)) / 2
    got = ao[12:20].mean(0)                       # rows near y = 0
    sigma = np.sqrt(truth * (1 - truth) / (256 * 8))
    assert np.all(np.abs(got - truth) < 4 * sigma + 0.01), np.abs(got - truth).max()


def test_supersampling(tmp_path, meshes, runtime):
    """k x k jittered samples: a constant albedo stays exact; a tangent map's supersampled
    texels are unit vectors and differ from the centre sample by at most a few degrees
    (the surface's variation across a texel), more than 0 somewhere; offsets are one per
    cell of a k x k grid."""
    off = bake.jitter(3)
    cells = np.floor((off + 0.5) * 3)
    assert sorted(map(tuple, cells)) == [(a, b) for a in range(3) for b in range(3)]
    path = batch(tmp_path, f"""
        [defaults]
        mesh = "{meshes / 'low.obj'}"
        size = [128, 64]
        [[jobs]]
        kind = "albedo"
        color = [0.25, 0.5, 0.75]
        supersample = 3
        output = "c.npy"
        [[jobs]]
        kind = "normal"
        high = "{meshes / 'high.obj'}"
        output = "n1.npy"
        [[jobs]]
        kind = "normal"
        high = "{meshes / 'high.obj'}"
        supersample = 3
        output = "n3.npy"
    """)
    report = bake.run_batch(path, progress=False, runtime=runtime)
    assert report.exit_code == 0, report.format()
    c = np.load(tmp_path / "c.npy")
    inside = c.sum(-1) > 0
    np.testing.assert_allclose(c[inside], np.tile([0.25, 0.5, 0.75], (inside.sum(), 1)), atol=1e-6)
    n1 = 2 * np.load(tmp_path / "n1.npy").reshape(-1, 3).astype(np.float64) - 1
    n3 = 2 * np.load(tmp_path / "n3.npy").reshape(-1, 3).astype(np.float64) - 1
    assert np.abs(np.linalg.norm(n3, axis=1) - 1).max() < 1e-5
    a = angles(n1, n3)
    assert 0 < a.max() < 10


@pytest.mark.parametrize("text, needle", [
    ('high = "x.obj"\nkind = "albedo"\ncolor = [1, 1, 1]', 'source \\"noise\\"'),
    ('kind = "normal"\ncage = "c.obj"', "cage: used by a high-to-low bake only"),
    ('kind = "normal"\nhigh = "x.obj"\nextrusion = -1.0', "extrusion: expected a distance"),
    ('kind = "normal"\nhigh = "x.obj"\nswizzle = ["+x", "+x", "+z"]', "each of x, y, z once"),
    ('kind = "normal"\nhigh = "x.obj"\nnormal_space = "world"', "normal_space"),
    ('kind = "normal"\nnormal_space = "object"', "object-space map is baked from a high"),
    ('kind = "ao"\nrays = 0', "rays: expected 1..4096"),
    ('kind = "normal"\nhigh = "x.obj"\nmiss_mask = "m.jpg"', "miss_mask: expected a .png"),
    ('kind = "normal"\nhigh = "x.txt"', "high: expected a mesh file"),
])
def test_bad_jobs_name_the_key(tmp_path, text, needle):
    path = batch(tmp_path, "[[jobs]]\n" + text + "\n")
    with pytest.raises(InputError, match=needle):
        bake.load_batch(path)


def test_target_without_uvs_and_no_overlap_write_nothing(tmp_path, meshes, capsys):
    """A target file without uvs (no projection asked for) and a high mesh far from the
    target: one-line errors naming the file, nothing written (CLI exit 1)."""
    import cli

    s = uv_sphere(1.0, 16, 8)
    write_obj(tmp_path / "nouv.obj", s, uv=False)
    far = Mesh(s.vertices + 50, s.faces, name="far")
    write_obj(tmp_path / "far.obj", far, uv=False)
    batch(tmp_path, f"""
        [[jobs]]
        kind = "normal"
        mesh = "nouv.obj"
        high = "{meshes / 'high.obj'}"
        size = 32
        output = "a.png"
        [[jobs]]
        kind = "normal"
        mesh = "{meshes / 'low.obj'}"
        high = "far.obj"
        size = 32
        output = "b.png"
    """)
    assert cli.main(["bake", str(tmp_path / "b.toml")]) == 1
    err = capsys.readouterr().err
    assert "nouv.obj: no texture coordinates" in err
    assert "far.obj: does not overlap" in err
    assert "Traceback" not in err
    assert not (tmp_path / "a.png").exists() and not (tmp_path / "b.png").exists()


def test_ao_without_high_is_the_target_against_itself(tmp_path, runtime):
    """An ``ao`` job without ``high`` casts against the target: a convex mesh (the sphere
    primitive) occludes almost none of its own hemisphere rays: all but a ray about the
    smooth normal that points below its facet's plane re-enters the polyhedron, so >= 99%
    of texels are exactly 1 and none below 0.9; the torus's inner ring is darker than
    its outer one (it faces the ring across the hole)."""
    path = batch(tmp_path, """
        [[jobs]]
        kind = "ao"
        mesh = "sphere"
        rays = 16
        size = [64, 32]
        output = "s.npy"
        [[jobs]]
        kind = "ao"
        mesh = "torus"
        rays = 64
        size = [64, 32]
        output = "t.npy"
    """)
    report = bake.run_batch(path, progress=False, runtime=runtime)
    assert report.exit_code == 0, report.format()
    s = np.load(tmp_path / "s.npy")
    assert (s == 1.0).mean() >= 0.99 and s.min() >= 0.9
    t = np.load(tmp_path / "t.npy")
    # the torus's v runs around the tube: v = 0.5 is the inner equator, 0 / 1 the outer
    inner, outer = t[14:18].mean(), np.concatenate([t[:2], t[-2:]]).mean()
    assert inner < outer - 0.1, (inner, outer)


def test_adjacent_faces_margin_casts_across_the_seam(tmp_path, runtime):
    """With ``margin_type = "adjacent_faces"`` a margin texel that lands across a seam
    casts a ray of its own: on a box baked from the same box, such texels hold the
    adjacent face's axis-aligned object normal where extend repeats their own island's
    (some texels differ; every margin texel's normal is still one of the six axes)."""
    path = batch(tmp_path, """
        [defaults]
        kind = "normal"
        mesh = "box"
        high = "box"
        normal_space = "object"
        extrusion = 0.05
        size = [96, 64]
        margin = 4
        [[jobs]]
        output = "e.npy"
        [[jobs]]
        margin_type = "adjacent_faces"
        output = "a.npy"
    """)
    report = bake.run_batch(path, progress=False, runtime=runtime)
    assert report.exit_code == 0, report.format()
    e, a = (2 * np.load(tmp_path / f) - 1 for f in ("e.npy", "a.npy"))
    lay = uv_layout(bake.job_mesh(bake.load_batch(path).jobs[0].spec), 96, 64, margin=4)
    margin = ((lay.src >= 0) & ~lay.inside).reshape(64, 96)
    diff = np.abs(e - a).max(-1) > 0.5
    assert diff[margin].sum() > 20 and not diff[~margin].any()
    m = a[margin]
    assert np.all(np.abs(np.abs(m).max(-1) - 1) < 1e-3)
