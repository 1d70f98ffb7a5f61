"""Results NumPy can use at full speed (issue 12, item 4): every public API function that
returns arrays gives them C-contiguous, in the documented shape and dtype, not a strided
view of planar or padded storage (whose first NumPy operation can cost several times the
kernel: ``bump.normal_map``'s view did, 3.5x). Each case calls the function on small
inputs and checks every array it returns: its flags, shape and dtype as the docstring
says. EnvMap results are checked on their ``data`` (planar (C, 6, N, N) or (C, H, W) by
definition); ``EnvMap.faces()`` and ``image()`` are documented views of it (see
``test_envmap_views_are_documented_and_fast``).

A failure in a module this file's author does not own is marked xfail with the module
named, for its owner to fix (strict: it fails once fixed, so the mark goes with the fix).
"""

import time

import numpy as np
import pytest

from cltex import bake_textures, bump, envmap, noise, reflect, shade
from cltex import gbuffer as G
from cltex.camera import Camera
from cltex.runtime import resolve

RNG = np.random.default_rng(12)
W, H = 24, 16


def _gb():
    return G.sphere_gbuffer(W, H)


def _uv_gb():
    from cltex import raster
    from cltex.render import object_mesh
    from cltex.scene import ObjectSpec

    return raster.uv_gbuffer(object_mesh(ObjectSpec(mesh="torus")), 32, 16, margin=1)[0]


def _cube(n=8, c=3):
    return envmap.from_faces(RNG.random((6, n, n, c), dtype=np.float32))


def _dirs(*shape):
    return RNG.normal(size=shape + (3,))


def _scene():
    from dataclasses import replace

    from cltex.scene import default_scene

    s = default_scene()
    return replace(s, camera=replace(s.camera, width=32))


def _render(**kw):
    from cltex.render import render_scene

    return render_scene(_scene(), **kw)


def _shade_view():
    from cltex.render import prepare, shade_view

    prep = prepare(_scene())
    cam = _scene().camera
    return shade_view(prep, Camera(eye=cam.eye, target=cam.target, up=cam.up, fov=cam.fov),
                      20, 12)


def _aux_images():
    aux = {}
    _render(aux=aux)
    from cltex.render import gbuffer_images

    return gbuffer_images(aux)


def _capture():
    from cltex.render import capture_cube, prepare

    return capture_cube(prepare(_scene()), (0.0, 0.0, 0.0), 8)


F32, F64 = np.float32, np.float64

# (name, call, [(shape, dtype) of each array returned, in order]); shape or dtype None: not
# checked; the list None: any number of arrays
CASES = [
    # cltex.noise
    ("noise.noise_at", lambda: noise.noise_at(RNG.random((50, 3), dtype=F32)), [((50,), F32)]),
    ("noise.noise_at gradient",
     lambda: noise.noise_at(RNG.random((50, 3), dtype=F32), gradient=True),
     [((50,), F32), ((50, 3), F32)]),
    ("noise.noise_at float64 points", lambda: noise.noise_at(RNG.random((50, 2))), [((50,), F32)]),
    ("noise.noise_image", lambda: noise.noise_image(width=W, height=H), [((H, W), F32)]),
    ("noise.noise_image gradient", lambda: noise.noise_image(width=W, height=H, gradient=True),
     [((H, W), F32), ((H, W, 2), F32)]),
    # cltex.bump
    ("bump.normal_map", lambda: bump.normal_map(RNG.random((H, W))), [((H, W, 3), F32)]),
    ("bump.perturb_normals", lambda: bump.perturb_normals(_gb(), RNG.random((H, W))),
     [((H, W, 3), F32)]),
    # cltex.shade
    ("shade.shade", lambda: shade.shade(_gb(), _gb().normal), [((H, W, 3), F32)]),
    ("shade.render", lambda: shade.render(_gb(), RNG.random((H, W))), [((H, W, 3), F32)]),
    ("shade.render_bump_sphere", lambda: shade.render_bump_sphere(W, H), [((H, W, 3), F32)]),
    # cltex.reflect
    ("reflect.reflect_shade", lambda: reflect.reflect_shade(_gb(), None, _cube()),
     [((H, W, 3), F32)]),
    ("reflect.skybox", lambda: reflect.skybox(_cube(), _dirs(H, W)), [((H, W, 3), F32)]),
    ("reflect.render_demo", lambda: reflect.render_demo(W, H, 8), [((2 * H, W, 3), F32)]),
    # cltex.render
    ("render.render_scene", _render, [(None, F32)]),
    ("render.shade_view", _shade_view, [((12, 20, 3), F32)]),
    ("render.gbuffer_images", lambda: list(_aux_images().values()), None),
    ("render.capture_cube", lambda: _capture().data, [((3, 6, 8, 8), F32)]),
    # cltex.bake_textures
    ("bake_textures.albedo_texture", lambda: bake_textures.albedo_texture(_uv_gb()),
     [((16, 32, 3), F32)]),
    ("bake_textures.height_texture", lambda: bake_textures.height_texture(_uv_gb()),
     [((16, 32), F32)]),
    ("bake_textures.normal_texture", lambda: bake_textures.normal_texture(_uv_gb()),
     [((16, 32, 3), F32)]),
    ("bake_textures.tangent_space",
     lambda: bake_textures.tangent_space(_uv_gb(), _uv_gb().normal), [((16, 32, 3), F64)]),
    ("bake_textures.from_tangent_space",
     lambda: bake_textures.from_tangent_space(_uv_gb(), np.tile([0.0, 0.0, 1.0], (16, 32, 1))),
     [((16, 32, 3), None)]),
    # cltex.envmap
    ("envmap.sample cube", lambda: envmap.sample(_cube(), _dirs(5, 7)), [((5, 7, 3), F32)]),
    ("envmap.sample cube, mapped path",
     lambda: envmap.sample(_cube(), _dirs(70000).astype(F32)), [((70000, 3), F32)]),
    ("envmap.sample latlong float64",
     lambda: envmap.sample(envmap.procedural("sky", 8, "latlong"), _dirs(9), dtype=F64),
     [((9, 3), F64)]),
    ("envmap.sample_lod", lambda: envmap.sample_lod(_cube(), _dirs(11), 0.05), [((11, 3), F32)]),
    ("envmap.sample_lod return_lod",
     lambda: envmap.sample_lod(_cube(), _dirs(11), 0.05, return_lod=True),
     [((11, 3), F32), ((11,), F32)]),
    ("envmap.lod", lambda: envmap.lod(_cube(), _dirs(11), 0.05), [((11,), None)]),
    ("envmap.to_latlong", lambda: envmap.to_latlong(_cube(), 8).data, [((3, 8, 16), F32)]),
    ("envmap.to_cube", lambda: envmap.to_cube(envmap.procedural("sky", 8, "latlong"), 4).data,
     [((3, 6, 4, 4), F32)]),
    ("envmap.convert sphere", lambda: envmap.convert(_cube(), "sphere", 8).data,
     [((3, 8, 8), F32)]),
    ("envmap.from_faces", lambda: _cube().data, [((3, 6, 8, 8), F32)]),
    ("envmap.from_faces on the device",
     lambda: envmap.from_faces(RNG.random((6, 256, 256, 3), dtype=F32)).data,
     [((3, 6, 256, 256), F32)]),
    ("envmap.from_image", lambda: envmap.from_image(RNG.random((8, 16, 3)), "latlong").data,
     [((3, 8, 16), F32)]),
    ("envmap.from_layout", lambda: envmap.from_layout(RNG.random((24, 32, 3)), "hcross").data,
     [((3, 6, 8, 8), F32)]),
    ("envmap.procedural", lambda: envmap.procedural("room", 4).data, [((3, 6, 4, 4), F32)]),
    ("envmap.mip_pyramid", lambda: [lv.data for lv in envmap.mip_pyramid(_cube())],
     [((3, 6, 8 >> k, 8 >> k), F32) for k in range(4)]),
    ("envmap.glossy_pyramid", lambda: [lv.data for lv in envmap.glossy_pyramid(_cube())],
     [((3, 6, 8 >> k, 8 >> k), F32) for k in range(4)]),
    ("envmap.to_layout", lambda: envmap.to_layout(_cube(), "hcross"), [((24, 32, 3), F32)]),
    ("envmap.layout_image", lambda: envmap.layout_image(_cube().faces(), "vstrip"),
     [((48, 8, 3), F32)]),
    ("envmap.texel_directions cube", lambda: envmap.texel_directions("cube", 4),
     [((6, 4, 4, 3), None)]),
    ("envmap.texel_directions latlong", lambda: envmap.texel_directions("latlong", 4),
     [((4, 8, 3), None)]),
    ("envmap.sky_radiance", lambda: envmap.sky_radiance(_dirs(13)), [((13, 3), None)]),
    ("envmap.room_radiance", lambda: envmap.room_radiance(_dirs(13)), [((13, 3), None)]),
    ("envmap.pad_cube", lambda: envmap.pad_cube(_cube().data), [((3, 6, 10, 10), F32)]),
    ("envmap.planar_directions", lambda: envmap.planar_directions(_dirs(13)), [((3, 13), F32)]),
    ("envmap.validated_directions", lambda: envmap.validated_directions(_dirs(13)),
     [((13, 3), F32)]),
    ("envmap.encode_srgb8",
     lambda: envmap.encode_srgb8(resolve(None), _cube().data),
     [((6, 8, 8, 3), np.uint8)]),
]

# Failures in modules this file's author does not own: (case name, reason naming the module)
NOT_OURS: dict = {}   # every module's results are C-contiguous now


def _arrays(result):
    if isinstance(result, np.ndarray):
        return [result]
    if isinstance(result, (tuple, list)):
        return [a for r in result for a in _arrays(r)]
    raise AssertionError(f"not an array result: {type(result).__name__}")


@pytest.mark.parametrize("name, call, want", [
    pytest.param(*c, id=c[0], marks=[pytest.mark.xfail(reason=NOT_OURS[c[0]], strict=True)]
                 if c[0] in NOT_OURS else []) for c in CASES])
def test_results_are_c_contiguous_in_the_documented_shape(name, call, want):
    got = _arrays(call())
    want = [(None, None)] * len(got) if want is None else want     # None: any number, shape
    assert len(got) == len(want), f"{name}: {len(got)} arrays, expected {len(want)}"
    for k, (arr, (shape, dtype)) in enumerate(zip(got, want)):
        assert arr.flags.c_contiguous, f"{name}[{k}]: strides {arr.strides} for shape {arr.shape}"
        if shape is not None:
            assert arr.shape == shape, f"{name}[{k}]: shape {arr.shape}, expected {shape}"
        if dtype is not None:
            assert arr.dtype == dtype, f"{name}[{k}]: dtype {arr.dtype}, expected {dtype}"


def test_a_strided_view_fails_the_check():
    """The check itself: the old layout of ``envmap.sample`` (planar (C, M) transposed) and
    of ``bump.normal_map`` (an (H, W, 3) view of planar storage) are refused."""
    planar = np.zeros((3, 10), np.float32)
    with pytest.raises(AssertionError, match="strides"):
        test_results_are_c_contiguous_in_the_documented_shape("view", lambda: planar.T, [((10, 3), F32)])
    with pytest.raises(AssertionError, match="strides"):
        test_results_are_c_contiguous_in_the_documented_shape(
            "view", lambda: np.moveaxis(np.zeros((3, 4, 5), F32), 0, -1), [((4, 5, 3), F32)])


def _fastest_ms(calls, rounds=9):
    """The fastest of ``rounds`` runs of each call, the calls alternating (so a burst of load
    from the machine's other tenants hits all of them)."""
    best = [np.inf] * len(calls)
    for _ in range(rounds):
        for k, call in enumerate(calls):
            t = time.perf_counter()
            call()
            best[k] = min(best[k], time.perf_counter() - t)
    return [1e3 * b for b in best]


def test_envmap_views_are_documented_and_fast():
    """``EnvMap.faces()`` and ``image()`` are views of the planar data (no copy), and say so;
    NumPy follows their memory order, so the first operation on one costs no more than on
    a C-contiguous copy (1.5x allowed; or no more than 1.5x the conversion that made the
    map: 1024 x 512 RGB here)."""
    for method in (envmap.EnvMap.faces, envmap.EnvMap.image):
        assert "view" in method.__doc__
    src = envmap.from_faces(RNG.random((6, 256, 256, 3), dtype=F32))
    img = envmap.to_latlong(src, 512).image()
    assert img.shape == (512, 1024, 3) and not np.shares_memory(img, src.data)
    copy = np.ascontiguousarray(img)
    assert np.array_equal(2 * img - 1, 2 * copy - 1)
    view_op, copy_op, convert = _fastest_ms([lambda: 2 * img - 1, lambda: 2 * copy - 1,
                                             lambda: envmap.to_latlong(src, 512)])
    assert view_op <= 1.5 * max(copy_op, convert), (view_op, copy_op, convert)


def test_planar_results_are_the_same_values_without_the_interleave():
    """``planar=True`` (the renderer's and the bake's call) returns the (H, W, C) view of
    the (C, H, W) planes: equal to the C-contiguous result, bit for bit."""
    from cltex import bump, reflect, shade
    from cltex.gbuffer import sphere_gbuffer

    gb = sphere_gbuffer(24, 16)
    h = np.random.default_rng(3).random((16, 16)).astype(np.float32)
    env = envmap.procedural("sky", 8)
    calls = [lambda **k: bump.perturb_normals(gb, h, **k),
             lambda **k: shade.shade(gb, gb.normal, **k),
             lambda **k: reflect.reflect_shade(gb, None, env, **k)]
    for call in calls:
        pix, pla = call(), call(planar=True)
        assert pix.flags.c_contiguous and not pla.flags.c_contiguous
        assert np.moveaxis(pla, -1, 0).flags.c_contiguous
        np.testing.assert_array_equal(pix, pla)
