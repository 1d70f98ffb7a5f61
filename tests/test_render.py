"""The scene renderer: two-pass cube capture, skybox, and the default scene end to end."""

from dataclasses import replace

import numpy as np
import pytest

from cltex import envmap, raster
from cltex.camera import Camera, pixel_rays
from cltex.render import ENV_FROM_WORLD, _FACE_AXES, capture_cube, prepare, render_scene, shade_view
from cltex.render import band_rows as render_band_rows
from cltex.render_prepare import scene_mesh
from cltex.scene import (CameraSpec, EnvironmentSpec, LightSpec, MaterialSpec, NoiseSpec, ObjectSpec, Scene,
                         default_scene)


def small(scene, width=64):
    return replace(scene, camera=replace(scene.camera, width=width))


def test_cube_face_cameras_match_opengl_texel_directions():
    """Each face camera, as capture_cube builds it (up negated, image flipped), must look
    along exactly the OpenGL texel directions of that face (docs/conventions.md section 2)."""
    n = 8
    want = envmap.texel_directions("cube", n)  # (6, n, n, 3) in environment space
    world_from_env = ENV_FROM_WORLD.T
    for face, (fwd, up) in enumerate(_FACE_AXES):
        cam = Camera(eye=(0, 0, 0), target=tuple(world_from_env @ np.array(fwd, float)),
                     up=tuple(world_from_env @ -np.array(up, float)), fov=90.0)
        _, dirs = pixel_rays(cam, n, n)
        got = dirs[::-1] @ ENV_FROM_WORLD.T
        np.testing.assert_allclose(got, want[face], atol=1e-9, err_msg=f"face {face}")


def test_two_pass_cube_sees_the_other_objects():
    """Captured from the chrome sphere's centre, the cube map shows the orange sphere in
    its direction, the sky straight up and the floor straight down."""
    scene = default_scene()
    prep = prepare(scene)
    chrome = next(i for i, o in enumerate(scene.objects) if o.material == "chrome")
    orange = next(i for i, o in enumerate(scene.objects) if o.material == "orange")
    c = np.array(scene.objects[chrome].translate)
    cube = capture_cube(prep, c, 32, exclude=(chrome,))
    towards = np.array(scene.objects[orange].translate) - c
    look = lambda d: envmap.sample(cube, (np.asarray(d, float) @ ENV_FROM_WORLD.T)[None])[0]
    r, g, b = look(towards)
    assert r > 2 * b and r > g, f"orange sphere expected towards it, got {r, g, b}"
    up = look((0, 0, 1))
    assert up[2] > up[0], f"blue sky expected straight up, got {up}"
    # below, towards the light (the sphere's own shadow lies straight down and away)
    light = np.asarray(prep.lights[-1].vector, float)     # the sky's sun
    down = look((light[0], light[1], -abs(light[2])))
    assert abs(down[0] - down[2]) < 0.5 * max(down.max(), 1e-6), f"grey marble floor below, got {down}"


def test_default_scene_renders(runtime):
    img = render_scene(small(default_scene(), 96), runtime=runtime)
    assert img.shape == (96, 96, 3) and img.dtype == np.float32
    assert np.all(np.isfinite(img)) and img.min() >= 0 and img.max() <= 1
    top = img[:8].mean(axis=(0, 1))
    assert top[2] > top[0], "sky (bluish) at the top: the skybox"
    assert img.std() > 0.05, "not a flat image"


def test_mirror_reflects_the_environment_exactly(tmp_path):
    """A perfect mirror (reflectivity 1, no diffuse) sphere alone: each pixel equals the
    environment along the reflected view ray, r = 2 (n . v) n - v from the G-buffer,
    looked up in float64 (seamless bilinear, the float64 reference) and sRGB-encoded. The
    environment is a file holding a random cube (no symmetry, so a mirrored or rotated
    reflection reads other texels: a reflection mirrored in x, or r = 2 (n . v) n + v,
    errs by 0.11 at the median); measured error median 2.1e-7, 99th percentile 1.7e-6,
    max 4.8e-6 (float32 directions and interpolation); the skybox 3.7e-7."""
    rng = np.random.default_rng(21)
    cube = envmap.EnvMap("cube", (0.05 + 0.9 * rng.random((3, 6, 32, 32))).astype(np.float32))
    path = tmp_path / "random_cube.npy"
    envmap.save(cube, path, "hcross")
    scene = Scene(camera=CameraSpec(eye=(0, -4, 0), target=(0, 0, 0), up=(0, 0, 1), fov=30, width=48),
                  environment=EnvironmentSpec(kind="file", file=str(path)),
                  materials={"m": MaterialSpec(albedo=(0, 0, 0), specular=0.0, reflectivity=1.0)},
                  objects=(ObjectSpec(mesh="sphere", material="m"),))
    aux = {}
    img = render_scene(scene, aux=aux)
    gb = aux["gbuffer"]
    hit = gb.mask > 0.5
    assert hit.mean() > 0.3
    n, v = gb.normal[hit].astype(float), gb.view_dir[hit].astype(float)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    r = 2 * np.einsum("ij,ij->i", n, v)[:, None] * n - v
    from cltex import envmap_reference
    from cltex.shade import srgb_encode
    expected = envmap_reference.sample_cube(cube.data, r @ ENV_FROM_WORLD.T, "seamless")
    err = np.abs(img[hit] - srgb_encode(expected))
    assert np.median(err) < 1e-6 and np.percentile(err, 99) < 1e-5 and err.max() < 2e-5, \
        (np.median(err), np.percentile(err, 99), err.max())
    # the sky behind the sphere is the environment along the camera rays
    _, rays = pixel_rays(Camera(eye=(0, -4, 0), target=(0, 0, 0), up=(0, 0, 1), fov=30), 48, 48)
    sky = envmap_reference.sample_cube(cube.data, rays[~hit] @ ENV_FROM_WORLD.T, "seamless")
    assert np.abs(img[~hit] - srgb_encode(sky)).max() < 2e-6


def test_capture_canvas_matches_face_by_face(runtime):
    """The six faces shaded as one canvas equal each face rendered on its own."""
    from cltex.render import _cube_cameras
    scene = default_scene()
    prep = prepare(scene)
    chrome = next(i for i, o in enumerate(scene.objects) if o.material == "chrome")
    c = np.array(scene.objects[chrome].translate)
    cube = capture_cube(prep, c, 24, exclude=(chrome,), runtime=runtime)
    maps = next(v for k, v in prep.cache.items() if k[0] == "shadows")   # fitted to the canvas
    assert any(m is not None for m in maps)
    for face, cam in enumerate(_cube_cameras(c)):
        img = shade_view(prep, cam, 24, 24, exclude=(chrome,), runtime=runtime,
                         shadows=maps)[::-1]
        np.testing.assert_allclose(np.moveaxis(cube.data[:, face], 0, -1), img, atol=1e-5,
                                   err_msg=f"face {face}")


def test_capture_is_cached_for_a_static_scene(runtime):
    scene = small(default_scene(), 32)
    prep = prepare(scene)
    render_scene(scene, prepared=prep, runtime=runtime)
    cubes = [v for k, v in prep.cache.items() if k[0] == "cube"]
    assert len(cubes) == 1
    moved = replace(scene, camera=replace(scene.camera, eye=(0.5, -5.0, 2.0)))
    render_scene(moved, prepared=prep, runtime=runtime)  # another view, same scene
    assert [v for k, v in prep.cache.items() if k[0] == "cube"] == cubes
    prep.objects[0] = replace(prep.objects[0], translate=(-1.0, 0.0, 0.75))
    render_scene(scene, prepared=prep, runtime=runtime)  # a changed object: captured again
    assert len([k for k in prep.cache if k[0] == "cube"]) == 2


def test_backface_culling_of_closed_objects_is_exact():
    """Seen from outside, a closed object's back faces never win the z-test: culling them
    leaves every pixel's triangle as it was."""
    from cltex.render import _cull_faces
    scene = default_scene()
    prep = prepare(scene)
    sm = scene_mesh(prep)
    cam = Camera(eye=scene.camera.eye, target=scene.camera.target, up=scene.camera.up,
                 fov=scene.camera.fov)
    near = raster.near_distance(sm.mesh)
    cull = _cull_faces(sm, np.asarray(cam.eye, float), near)
    closed = sm.closed[sm.face_object]  # the spheres, not the floor plane
    np.testing.assert_array_equal(cull, closed)  # the eye is outside every closed object
    culled = raster.visibility(sm.mesh, [cam], 160, 160, cull_backfaces=cull)
    full = raster.visibility(sm.mesh, [cam], 160, 160)
    # ... and the spheres' back halves are gone
    assert len(np.unique(culled.face)) < 0.6 * len(sm.mesh.faces)
    np.testing.assert_array_equal(culled.pixel_faces(), full.pixel_faces())
    # an eye inside an object's bounding box culls nothing of it
    inside = _cull_faces(sm, np.asarray(scene.objects[0].translate, float), near)
    assert not inside[sm.face_object == 0].any()


def test_bump_on_the_object_box_equals_the_whole_frame(runtime):
    """The bump pass runs on the bounding box of the object's pixels: the same normals as
    on the whole frame with the object's mask (the screen-space fallback at the poles
    reads neighbours, which outside the box are never the object's)."""
    from cltex.bump import NoiseHeight, perturb_normals
    from cltex.render import _visibility, noise_settings
    from cltex.render_object import _bumped_normals
    scene = default_scene()
    prep = prepare(scene)
    orange = next(i for i, o in enumerate(scene.objects) if o.material == "orange")
    # look at the orange's pole, where the uv frame degenerates
    cam = Camera(eye=(-1.05, -0.6, 3.2), target=(-1.05, 0.0, 0.75), fov=30.0)
    canvas = _visibility(prep, [cam], 96, 80)
    pix = dict(canvas.lists)[orange]
    mat = prep.materials[orange]
    mesh = scene_mesh(prep).mesh
    got = _bumped_normals(prep, mat, mesh, canvas, orange, pix, runtime)
    gb, _ = raster.rasterize(mesh, cam, 96, 80, runtime=runtime)
    sel = (canvas.obj == orange).reshape(80, 96)
    full = perturb_normals(replace(gb, mask=sel.astype(np.float32)),
                           NoiseHeight(noise_settings(mat.bump_noise)), scheme="analytic",
                           strength=mat.bump_strength, face_viewer=True, runtime=runtime)
    np.testing.assert_allclose(got, full[sel], atol=1e-6)


def test_capture_size_follows_what_the_frame_shows():
    """The mirror's cube is no larger than its disc on screen can show (N ~ 0.36 D, a power
    of two), so it doubles with the output height, and stays within [16, the env size]."""
    from cltex.render import capture_size, object_mesh

    s = default_scene()
    cam = Camera(s.camera.eye, s.camera.target, s.camera.up, s.camera.fov)
    chrome = next(o for o in s.objects if o.material == "chrome")
    m = object_mesh(chrome)
    sizes = [capture_size(m, cam, h, 4096) for h in (256, 512, 1024, 2048)]
    assert sizes == [sizes[0] * 2 ** k for k in range(4)]
    assert capture_size(m, cam, 8192, 256) == 256 and capture_size(m, cam, 8, 256) == 16


# ------------------------------------------------- albedo_image and bump_image, baked vs live

_TEX = (1024, 512)   # the baked textures: 2 x 1 like the sphere's uv layout


def _sphere_scene(mat, width=160):
    obj = ObjectSpec(mesh="sphere", material="m", scale=0.9)
    # one light and a constant ambient, no environment light: the lighting these tests
    # derive their tolerances from
    return Scene(camera=CameraSpec(eye=(0.3, -3.2, 1.1), target=(0, 0, 0), fov=38, width=width),
                 environment=EnvironmentSpec(size=16, lighting="none", sun="off"),
                 lights=(LightSpec(),), materials={"m": mat}, objects=(obj,))


def _linear_view(scene, runtime):
    """Linear RGB (H, W, 3) and the aux channels of the scene's camera view."""
    c = scene.camera
    aux = {}
    img = shade_view(prepare(scene), Camera(c.eye, c.target, c.up, c.fov), c.width, c.width,
                     runtime=runtime, aux=aux)
    return img, aux


def _baked_uv_gbuffer(scene):
    """The uv G-buffer of the scene's sphere as rendered (world space), texel positions
    hit everywhere (the margin fills the gaps at the poles)."""
    from cltex.render import object_mesh
    gb, _ = raster.uv_gbuffer(object_mesh(scene.objects[0]), *_TEX, margin=4)
    return gb, gb.mask > 0.5


def test_albedo_image_equals_the_noise_it_was_baked_from(tmp_path, runtime):
    """A noise albedo baked onto the sphere's uv layout (8-bit sRGB PNG) and rendered as
    ``albedo_image`` gives the render of the noise material itself, within what 8-bit
    quantisation and bilinear filtering allow.

    Tolerance: quantisation moves a texel by at most 0.5 / 255 in sRGB, i.e. by
    q = 0.5 / 255 x (the sRGB decode's slope at the texture's brightest value) ~ 0.0045 in
    linear albedo; bilinear filtering of the 1024 x 512 texture adds 2.5e-4 here (measured
    with a float texture), allowed 1e-3. Measured together: 0.0031 at most. The shaded
    difference is the albedo's times the irradiance (ambient + the light's colour, <= 1.38):
    measured 0.0037 at most in linear RGB. Grazing pixels (n . v <= 0.2) are left out: the
    live noise is band-limited to the pixel footprint there, the texture is not mip-mapped."""
    from cltex.color import linear_to_srgb
    from cltex.imageio import write_image
    from cltex.render import material_albedo
    from cltex.render_material import image_albedo, load_albedo_image

    mat = MaterialSpec(albedo_noise=NoiseSpec(octaves=3, frequency=2.0, seed=3),
                       albedo_colors=((0.1, 0.3, 0.6), (0.9, 0.7, 0.2)))
    scene = _sphere_scene(mat)
    ugb, hit = _baked_uv_gbuffer(scene)
    assert hit.all()
    albedo = material_albedo(mat, ugb.position.reshape(-1, 3), runtime).reshape(ugb.shape + (3,))
    png = tmp_path / "albedo.png"
    write_image(png, linear_to_srgb(albedo), bits=8)
    live, aux = _linear_view(scene, runtime)
    baked, _ = _linear_view(_sphere_scene(MaterialSpec(albedo_image=str(png))), runtime)
    gb = aux["gbuffer"]
    sel = (gb.mask > 0.5) & (np.sum(gb.normal * gb.view_dir, -1) > 0.2)
    assert sel.sum() > 10000
    top = float(linear_to_srgb(albedo).max())
    q = 0.5 / 255 * 2.4 / 1.055 * ((top + 0.055) / 1.055) ** 1.4
    tol = q + 1e-3
    # the albedo itself, at the render's pixels: the image at uv against the noise at p
    got = image_albedo(load_albedo_image(png), gb.uv[sel])
    want = material_albedo(mat, gb.position[sel], runtime)
    assert np.abs(got - want).max() <= tol, (np.abs(got - want).max(), tol)
    # the shaded pixels
    irradiance = 0.03 + max(scene.lights[0].color)
    err = np.abs(baked - live)[sel]
    assert err.max() <= tol * irradiance, (err.max(), tol * irradiance)
    # the key is read: a constant albedo renders far from it
    flat, _ = _linear_view(_sphere_scene(MaterialSpec(albedo=(0.5, 0.5, 0.5))), runtime)
    assert np.abs(flat - baked)[sel].mean() > 5 * tol * irradiance


@pytest.mark.parametrize("fmt", ["tif", "png16"])
def test_bump_image_equals_the_noise_height_it_was_baked_from(fmt, tmp_path, runtime):
    """A noise height baked onto the sphere's uv layout and used as ``bump_image`` bends
    the normals as the ``bump_noise`` of that noise does (analytic gradient).

    A float TIFF is read as stored; a 16-bit PNG holds (h + 1) / 2 in [0, 1], so it takes
    twice the strength. The image's derivatives are central differences of the bilinear
    1024 x 512 texture: measured 0.06 degrees median, 0.3 degrees at the 99th percentile
    and 0.71 at most from the analytic normals (allowed 0.2, 0.6 and 1.5), against the
    bump's own 3.9 degrees median (the bump is there). Grazing pixels are left out."""
    from cltex.bump import angle_deg
    from cltex.imageio import write_image
    from cltex.noise import noise_at
    from cltex.render import noise_settings

    bump = NoiseSpec(octaves=2, frequency=3.0, seed=5)
    mat = MaterialSpec(bump_noise=bump, bump_strength=0.03)
    scene = _sphere_scene(mat)
    ugb, hit = _baked_uv_gbuffer(scene)
    h = noise_at(ugb.position.reshape(-1, 3), noise_settings(bump), runtime=runtime)
    h = np.asarray(h, np.float32).reshape(ugb.shape)
    path = tmp_path / f"height.{fmt[:3]}"
    if fmt == "tif":
        write_image(path, h)
        strength = mat.bump_strength
    else:
        write_image(path, (h + 1) / 2, bits=16)
        strength = 2 * mat.bump_strength
    _, live = _linear_view(scene, runtime)
    image = MaterialSpec(bump_image=str(path), bump_strength=strength)
    _, baked = _linear_view(_sphere_scene(image), runtime)
    gb = live["gbuffer"]
    sel = (gb.mask > 0.5) & (np.sum(gb.normal * gb.view_dir, -1) > 0.2)
    ang = angle_deg(live["normals"][sel], baked["normals"][sel])
    assert np.median(ang) < 0.2 and np.percentile(ang, 99) < 0.6 and ang.max() < 1.5, (
        np.median(ang), np.percentile(ang, 99), ang.max())
    assert np.median(angle_deg(live["normals"][sel], gb.normal[sel])) > 2.0


def test_image_keys_take_precedence_and_name_their_file(tmp_path, runtime):
    """An image key wins over the noise of the same material (the bake's rule for
    ``source = ""``); a missing image fails naming the file."""
    from cltex.errors import InputError
    from cltex.imageio import write_image
    from cltex.render import material_albedo

    png = tmp_path / "red.png"
    write_image(png, np.broadcast_to(np.array([1.0, 0.0, 0.0]), (4, 8, 3)))
    mat = MaterialSpec(albedo_noise=NoiseSpec(), albedo_image=str(png))
    pts = np.zeros((5, 3), np.float32)
    uv = np.full((5, 2), 0.3, np.float32)
    np.testing.assert_array_equal(material_albedo(mat, pts, runtime, uv=uv),
                                  np.broadcast_to(np.float32([1, 0, 0]), (5, 3)))
    with pytest.raises(InputError, match="uv"):
        material_albedo(mat, pts, runtime)
    missing = _sphere_scene(MaterialSpec(bump_image=str(tmp_path / "none.png")), width=16)
    with pytest.raises(InputError, match="materials.m.bump_image: no such file .*none.png"):
        render_scene(missing, runtime=runtime)


@pytest.mark.parametrize("variant", ["default", "glass_point_light"])
def test_prebuild_list_is_what_a_render_builds(variant, monkeypatch):
    """``render_prepare.programs`` (what render_scene compiles ahead, in parallel with its
    own work, on a first run) names exactly the programs the render then uses: a fresh
    runtime with the prebuild switched off builds that same set (from the binary cache)."""
    from cltex.render_prepare import environment_standin, programs, prepare_meshes
    from cltex.runtime import Prebuild, Runtime
    from cltex.shade import Light

    scene = default_scene()
    if variant != "default":
        mats = dict(scene.materials)
        mats["chrome"] = replace(mats["chrome"], ior=1.5)
        scene = replace(scene, materials=mats)
    monkeypatch.setattr(Runtime, "prebuild", lambda self, progs, workers=1: Prebuild([]))
    rt = Runtime()
    prep = prepare_meshes(scene)
    if variant != "default":     # a point light: another shade program
        prep.lights = prep.lights + (Light("point", (0.0, -2.0, 3.0), (2.0, 2.0, 2.0)),)
    want = programs(prep, rt, environment_standin(scene))
    render_scene(scene, runtime=rt, prepared=prep)
    assert len(want) == len(set(want))
    assert set(rt._programs) == set(want)


@pytest.mark.parametrize("supersample", [1, 2])
def test_bands_give_the_whole_frame_image(runtime, supersample):
    """The main view shaded in bands (render_scene's band_pixels) is bit-identical to one
    band of the whole frame: every pass is per pixel (the bump pass's box grows by its
    one-pixel stencil, which the screen-space fallback of degenerate uv frames reads; the
    default scene's spheres have none). Bands of one output row and of 7 rows cut through
    both spheres and the floor's band-limited marble; with noise whose octave count
    depended on the batch's finest pixel (before the fix) both differed on the floor."""
    scene = replace(small(default_scene(), 80), output=replace(default_scene().output,
                                                              supersample=supersample))
    w = 80 * supersample
    assert render_band_rows(w, supersample, w * w) == w        # one band
    whole = render_scene(scene, runtime=runtime, band_pixels=w * w)
    for px in (w, 7 * w):
        rows = render_band_rows(w, supersample, px)
        assert rows % supersample == 0 and 0 < rows < w
        banded = render_scene(scene, runtime=runtime, band_pixels=px)
        np.testing.assert_array_equal(banded, whole, err_msg=f"bands of {rows} rows")



def test_capture_beside_the_bands_gives_the_capture_first_image(runtime):
    """render_scene makes the mirror's cube capture on a thread of its own while the main
    view's bands shade the other objects (the mirror's pixels wait for the cube): the
    image is bit-identical to a render whose capture was made before it (kept in the
    prepared scene's cache, so the bands never wait), bands of 5 rows on two threads."""
    from cltex.render_prepare import prepare_meshes

    scene = small(default_scene(), 64)
    concurrent = render_scene(scene, runtime=runtime, band_pixels=64 * 5)
    prep = prepare_meshes(scene)
    first = render_scene(scene, runtime=runtime, prepared=prep, band_pixels=64 * 64)
    assert any(k[0] == "cube" for k in prep.cache)            # the capture was kept
    again = render_scene(scene, runtime=runtime, prepared=prep, band_pixels=64 * 5)
    np.testing.assert_array_equal(concurrent, first)
    np.testing.assert_array_equal(again, first)


def test_a_failing_capture_fails_the_render(runtime, monkeypatch):
    """An error in the capture thread reaches render_scene's caller (the bands that wait
    for the cube re-raise it), not a half-shaded image."""
    import cltex.render as render_mod

    def broken(*args, **kwargs):
        raise RuntimeError("capture failed")

    monkeypatch.setattr(render_mod, "capture_cube", broken)
    with pytest.raises(RuntimeError, match="capture failed"):
        render_scene(small(default_scene(), 32), runtime=runtime)


def test_rows_callback_gets_every_output_row_once_in_order(runtime):
    """render_scene's ``rows`` (cltex render encodes its PNG there) receives runs of
    finished output rows top to bottom, together the whole image, each run's values as
    the returned image has them: bands of 3 output rows at supersample 2 on two threads
    (the bands may finish out of order; BandOutput hands a run on once all above it are)."""
    scene = replace(small(default_scene(), 40), output=replace(default_scene().output,
                                                              supersample=2))
    got = []
    img = render_scene(scene, runtime=runtime, band_pixels=80 * 6,
                       rows=lambda r0, r1, a: got.append((r0, r1, np.array(a))))
    assert [g[0] for g in got] == [0] + [g[1] for g in got[:-1]] and got[-1][1] == 40
    for r0, r1, a in got:
        np.testing.assert_array_equal(a, img[r0:r1])


def test_levels_are_the_png_levels_of_the_image(runtime):
    """render_scene(levels=True) (cltex render's PNG path: levels from the kernel, no host
    pass) gives exactly imageio.to_unorm(image, 8) of the float image, rows included."""
    from cltex.imageio import to_unorm

    scene = small(default_scene(), 48)
    img = render_scene(scene, runtime=runtime)
    got = []
    lv = render_scene(scene, runtime=runtime, levels=True, band_pixels=48 * 8,
                      rows=lambda r0, r1, a: got.append(np.array(a)))
    assert lv.dtype == np.uint8 and lv.shape == img.shape
    np.testing.assert_array_equal(lv, to_unorm(img, 8))
    np.testing.assert_array_equal(np.concatenate(got), lv)


def test_kernel_gbuffer_checks_shapes_not_values():
    """GBuffer.from_kernel (the renderer's G-buffers from the attribute kernel) keeps the
    constructor's shape and layout checks; only the NaN scan is left to the constructor."""
    from cltex.errors import InputError
    from cltex.gbuffer import GBuffer

    z3, z2, z1 = np.zeros((2, 3, 3)), np.zeros((2, 3, 2)), np.zeros((2, 3))
    ch = dict(position=z3, normal=z3, p_u=z3, p_v=z3, uv=z2, depth=z1, mask=z1, view_dir=z3)
    g = GBuffer.from_kernel(**ch)
    assert g.shape == (2, 3) and g.uv.dtype == np.float32 and not g.uv.flags.writeable
    with pytest.raises(InputError, match="uv: expected shape"):
        GBuffer.from_kernel(**{**ch, "uv": z3})
    with pytest.raises(InputError, match="finite"):
        GBuffer(**{**ch, "depth": np.full((2, 3), np.nan)})
