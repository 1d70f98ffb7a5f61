"""Rendering a scene: mesh G-buffer (NumPy) -> bump, albedo, shading, reflection (kernels).

Pipeline for one view (``shade_view``):
  1. visibility (``_visibility``, NumPy, ``raster.visibility``): every object rasterised
     into one canvas, the triangle and object per pixel; back faces of closed primitives
     are culled when the eye is outside them (they never win the z-test);
  2. attributes (``raster.attributes_on_device``, kernels/gbuffer.cl): per object and band,
     one launch that writes its G-buffer and the device planes the shading kernels read;
  3. per object (``render_object.shade_object``; ``render_material`` says what its
     material means per pixel): normals,
     bumped by ``bump.perturb_normals`` where the material has a bump image or noise (on
     the bounding box of the object's pixels), or read from its tangent-space normal map
     on the object's MikkTSpace frame (``normalmap.perturb``, at each pixel's face and
     barycentrics); albedo from its image at uv, its noise at
     the world position, or its constant; the lights' shadow lookups, Lambert +
     Blinn-Phong in linear light, the environment's glossy light, then (1 - reflectivity)
     of that plus the environment along r = 2 (n . v) n - v (mirror), all on the device
     G-buffer for opaque materials; refracted and reflected with Schlick's Fresnel for
     glass (``ior`` > 0, ``reflect.reflect_shade``);
     The material keys of a scene file ([materials.NAME]: albedo, albedo_noise,
     albedo_colors, albedo_image, bump_noise, bump_image, bump_strength, normal_image,
     ...) mean what ``cltex.render_material``'s docstring says;
  4. the environment along the camera ray where nothing was hit (skybox), misses only;
  5. resolve supersampling, encode sRGB (IEC 61966-2-1).

Mirror-like objects (reflectivity >= 0.5) are shaded with the lecture's two-pass method:
the rest of the scene is first rendered from the object's centre into a cube map with six
90-degree cameras (``capture_cube``: the six views share one canvas, one attribute launch
per object and one launch per shading pass, and shadow maps fitted to them), so the other
objects appear in its reflection; the distant environment is used for everything else. No
inter-reflection beyond that one bounce: the method's known limits (see README). What renders of one prepared
scene share (the concatenated scene mesh with its tangents and device tables, the
captured cube maps, the materials' images) is kept in ``Prepared.cache``.

World space is right-handed with +Z up; environment maps use OpenGL's +Y up, so
directions are mapped with ``ENV_FROM_WORLD`` (world +Z -> environment +Y).
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import dataclass

import numpy as np

from . import checks, device, envmap, raster, render_light
from .camera import Camera, OrthoCamera, ray_directions
from .errors import InputError
from .render_material import material_albedo, noise_settings
from .render_object import shade_object
from .render_early import ForkedView, start_main_view
from .render_output import BandOutput, gbuffer_images
from .render_prepare import (CLOSED_PRIMITIVES, DEFAULT_MATERIAL, ENV_FROM_WORLD, MIRROR_THRESHOLD,
                             Prepared,
                             SceneMesh, environment, environment_standin, object_mesh, prepare,
                             prepare_meshes, programs, scene_mesh, shade_build_options,
                             transform_matrix)
from .scene import Scene

__all__ = ["ENV_FROM_WORLD", "MIRROR_THRESHOLD", "DEFAULT_MATERIAL", "CLOSED_PRIMITIVES",
           "Prepared", "noise_settings", "material_albedo", "transform_matrix", "object_mesh",
           "environment", "prepare", "prepare_meshes", "scene_mesh", "SceneMesh", "shade_view",
           "capture_size", "capture_cube", "render_scene", "gbuffer_images", "band_rows",
           "BAND_PIXELS", "MAX_BANDS"]

BYTES_PER_PIXEL = 96       # peak memory of a render per (supersampled) pixel, bands (67 at 4096^2, 63 at 8192^2)
BAND_PIXELS = 1 << 18      # canvas pixels shaded per band by render_scene (fewer fresh pages)
MAX_BANDS = 64             # ... unless a frame needs more: then larger bands
SHADE_THREADS = 2          # bands of the main view shaded at a time, up to ...
EARLY_PIXELS = 1 << 22     # frames up to this many pixels start their visibility at once
THREADED_PIXELS = 1 << 22  # ... this many canvas pixels; above, one (a band in flight costs
                           # ~600 bytes a band pixel: 4096^2 peaks at 65 B/px with two, 56 one)

# OpenGL cube faces as (forward, up) in environment space (docs/conventions.md section 2):
# texel (s, t) of face +X looks along (1, -(2t - 1), -(2s - 1)), so s runs along -Z and
# t (down the image) along -Y.
_FACE_AXES = (
    ((1, 0, 0), (0, 1, 0)), ((-1, 0, 0), (0, 1, 0)),
    ((0, 1, 0), (0, 0, -1)), ((0, -1, 0), (0, 0, 1)),
    ((0, 0, 1), (0, 1, 0)), ((0, 0, -1), (0, 1, 0)),
)




@dataclass(frozen=True, eq=False)
class _Captures:
    """The mirrors' captured cube maps while another thread makes them (``_render_main``):
    ``get(i, default)`` as a dict's, waiting for the captures when ``i`` is one of
    ``keys`` (a band shades its other objects first: ``_shade``)."""

    keys: frozenset
    future: object

    def get(self, i, default=None):
        return self.future.result().get(i, default) if i in self.keys else default


def _cull_faces(sm: SceneMesh, eye, near: float):
    """(F,) bool: the faces whose back faces may be culled seen from ``eye``, those of
    closed objects whose bounding box (grown by ``near``) the eye is outside of (False
    if there are none)."""
    cull = sm.closed_outside(eye, near)
    return cull[sm.face_object] if cull.any() else False


@dataclass(frozen=True, eq=False)
class _Canvas:
    """The visibility phase of one or more views with one eye (``_visibility``), stacked
    into one canvas one row apart (``raster.visibility``), so that one attribute launch
    and one launch per shading pass serve them all.

    frame : raster.Frame or None (no objects kept)    obj : (H W,) int32 object or -1
    lists : [(object, its canvas pixels, sorted int32)]  rows : first canvas row per view
    """

    cameras: tuple
    width: int
    height: int
    frame: object
    obj: np.ndarray
    lists: list
    rows: np.ndarray
    seconds: float


def _visibility(prep: Prepared, cameras, width: int, height: int, exclude=()) -> _Canvas:
    """NumPy only (no OpenCL): may run beside the shading of another canvas. Back faces
    of closed primitives are culled when the eye is outside them (they never win the
    z-test there)."""
    t0 = time.perf_counter()
    drop = set(exclude)
    keep = [i for i in range(len(prep.objects)) if i not in drop]
    if not keep:
        return _Canvas(tuple(cameras), width, height, None, None, [],
                       np.arange(len(cameras)) * height, time.perf_counter() - t0)
    sm = scene_mesh(prep)
    keep_obj = np.zeros(len(sm.closed), bool)
    keep_obj[keep] = True
    faces = np.flatnonzero(keep_obj[sm.face_object])
    cull = False
    if not isinstance(cameras[0], OrthoCamera):
        eye = np.asarray(cameras[0].eye, np.float64)
        cull = _cull_faces(sm, eye, raster.near_distance(sm.mesh))
    frame = raster.visibility(sm.mesh, cameras, width, height, faces=faces, cull_backfaces=cull)
    # object per raster triangle, -1 appended: a miss (winner -1) reads it
    tri_obj = np.append(sm.face_object[frame.face].astype(np.int32), np.int32(-1))
    obj = tri_obj.take(frame.winner)
    lists = [(i, np.flatnonzero(obj == i).astype(np.int32)) for i in keep]
    return _Canvas(tuple(cameras), width, height, frame, obj,
                   [(i, p) for i, p in lists if len(p)], frame.rows, time.perf_counter() - t0)


def _skybox(prep: Prepared, canvas: _Canvas, out, runtime, r0: int = 0, r1=None) -> None:
    """The environment along the camera rays of the canvas pixels nothing hit in canvas
    rows [r0, r1) (default all), into ``out`` ((r1 - r0) W, 3)."""
    W, height, obj = canvas.width, canvas.height, canvas.obj
    r1 = _canvas_rows(canvas) if r1 is None else r1
    miss, dirs = [], []
    for cam, r in zip(canvas.cameras, canvas.rows):
        a, b = max(int(r), r0), min(int(r) + height, r1)    # the view's rows in the band
        if a >= b:
            continue
        seg = slice(a * W, b * W)
        local = np.flatnonzero(obj[seg] < 0) if obj is not None else np.arange((b - a) * W)
        miss.append(local + (a - r0) * W)
        # environment-space directions, float32, not normalised (the lookup needs neither)
        dirs.append(ray_directions(cam, W, height, pixels=local + (a - int(r)) * W,
                                   frame=ENV_FROM_WORLD, normalize=False, dtype=np.float32))
    miss = np.concatenate(miss) if miss else np.zeros(0, np.int64)
    if len(miss):
        out[miss] = envmap.sample(prep.env, np.concatenate(dirs), "seamless", runtime=runtime)[:, :3]


def _canvas_rows(canvas: _Canvas) -> int:
    """The number of canvas rows (the views' heights plus the gaps between them)."""
    if canvas.frame is not None:
        return canvas.frame.height
    return int(canvas.rows[-1]) + canvas.height if len(canvas.rows) else 0


def band_rows(width: int, supersample: int = 1, pixels: int | None = None) -> int:
    """Rows of a ``width``-pixel canvas shaded per band: about ``pixels`` (default
    ``BAND_PIXELS``) canvas pixels, a multiple of ``supersample`` (a band resolves to
    whole output rows), at least one output row."""
    k = max(int(supersample), 1)
    px = BAND_PIXELS if pixels is None else int(pixels)
    return max(px // max(int(width), 1) // k, 1) * k


def _shade(prep: Prepared, canvas: _Canvas, *, cubes=None, runtime=None, timings=None,
           aux: dict | None = None, rows_per_band: int | None = None, sink=None,
           shadows=None) -> list:
    """Linear RGB of ``canvas``, band by band of ``rows_per_band`` canvas rows (default:
    one band): attributes, then per object bump, albedo, shading and reflection, then the
    skybox where nothing was hit. Every pass is per pixel (the bump pass sees its
    neighbours: ``_bumped_normals``), so bands give the image the whole canvas would.

    ``sink``: if given, ``sink(r0, r1, rgb)`` receives each band's ((r1 - r0) W, 3)
    float32 linear RGB of canvas rows [r0, r1) (a view starts at canvas row 0: one view)
    and nothing is returned; else (height, width, 3) per camera of the canvas."""
    clock = time.perf_counter
    if prep.env is not None:
        render_light.environment_lighting(prep)   # done once per environment
    frame, obj, lists, rows = canvas.frame, canvas.obj, canvas.lists, canvas.rows
    W, height = canvas.width, canvas.height
    total = _canvas_rows(canvas)
    step = total if rows_per_band is None else max(int(rows_per_band), 1)
    mesh = scene_mesh(prep).mesh if frame is not None else None
    # the pixels' width only when a noise albedo will read it
    want_fp = any(prep.materials[i].albedo_noise is not None and not prep.materials[i].albedo_image
                  for i, _ in lists)
    whole = None if sink is not None else np.zeros((total * W, 3), np.float32)

    def one_band(r0):
        r1 = min(r0 + step, total)
        lo, hi = r0 * W, r1 * W
        t0 = clock()
        # int32 bounds: a Python int would make NumPy cast each int32 list to int64
        a, b = np.int32(lo), np.int32(min(hi, 2 ** 31 - 1))     # (the lists are int32)
        band = [(i, p[np.searchsorted(p, a):np.searchsorted(p, b)]) for i, p in lists]
        band = [(i, p) for i, p in band if len(p)]
        if isinstance(cubes, _Captures) and not cubes.future.done():
            # the objects whose captured cube is still being made go last
            band.sort(key=lambda ip: ip[0] in cubes.keys)
        # each object's G-buffer resolved with its device copy (one launch per object,
        # one wait for them all)
        subs = raster.attributes_on_device_all(
            mesh, frame, [(pix, (1, len(pix))) for _, pix in band],
            footprint="width" if want_fp else False, runtime=runtime)
        out = np.zeros(((r1 - r0) * W, 3), np.float32) if whole is None else whole[lo:hi]
        t1 = clock()
        normals_of = {}            # kept for aux only: a band's arrays go when it ends
        for (i, pix), (sub, ch) in zip(band, subs):
            n_i, out[pix - lo], v_i = shade_object(prep, canvas, i, pix, sub, ch, mesh,
                                                   cubes, runtime, shadows, timings)
            if aux is not None:
                normals_of[i] = (n_i, v_i)
        del subs
        if prep.scene.environment.background:
            _skybox(prep, canvas, out, runtime, r0, r1)
        if sink is not None:
            sink(r0, r1, out)
        return normals_of, t1 - t0, clock() - t1

    starts = list(range(0, max(total, 1), step))
    if sink is not None and len(starts) > 1 and SHADE_THREADS > 1 and total * W <= THREADED_PIXELS:
        # two bands at a time: one band's NumPy (which releases the GIL) beside the other's
        # kernels; bands write disjoint rows, the runtime serialises its launches
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(SHADE_THREADS, thread_name_prefix="cltex-band") as pool:
            done = list(pool.map(one_band, starts))
    else:
        done = [one_band(r0) for r0 in starts]
    t_attr = sum(d[1] for d in done)
    t_shade = sum(d[2] for d in done)
    if aux is not None:
        if frame is None:
            raise InputError("aux: the view has no objects to show G-buffer channels of")
        gb = raster.to_gbuffer(raster.attributes(mesh, frame, runtime=runtime), (frame.height, W))
        normals = np.array(gb.normal).reshape(-1, 3)
        vis = np.ones((normals.shape[0], len(prep.lights)), np.float32)
        for i, pix in lists:
            parts = [d[0][i] for d in done if i in d[0]]
            normals[pix] = np.concatenate([p[0] for p in parts])
            if parts[0][1] is not None:
                vis[pix] = np.concatenate([p[1] for p in parts])
        aux.update(gbuffer=gb, normals=normals.reshape(gb.shape + (3,)),
                   object=obj.reshape(gb.shape), shadow=vis.reshape(gb.shape + (len(prep.lights),)))
    if timings is not None:
        timings["gbuffer"] = timings.get("gbuffer", 0.0) + canvas.seconds + t_attr
        timings["shading"] = timings.get("shading", 0.0) + t_shade
    if sink is not None:
        return []
    return [whole[int(r) * W:(int(r) + height) * W].reshape(height, W, 3) for r in rows]


def _supersample(k) -> int:
    return checks.integer("supersample", k, 1, raster.MAX_SUPERSAMPLE)


def shade_view(prep: Prepared, camera, width: int, height: int, *, exclude=(), cubes=None,
               supersample: int = 1, runtime=None, timings=None, aux: dict | None = None,
               shadows=None) -> np.ndarray:
    """Linear RGB (height, width, 3) of the prepared scene seen by ``camera``, without the
    objects whose indices are in ``exclude``; ``cubes`` maps an object index to the cube
    map its reflections use (default: the scene's environment). ``aux``, if a dict, receives
    the G-buffer, the shading normals (H, W, 3) and the object id per pixel."""
    k = _supersample(supersample)
    canvas = _visibility(prep, [camera], width * k, height * k, exclude)
    out = _shade(prep, canvas, cubes=cubes, runtime=runtime, timings=timings, aux=aux,
                 shadows=shadows)[0]
    return raster.downsample(out, k) if k > 1 else out


def _cube_cameras(center):
    """The six 90-degree face cameras of an OpenGL cube map at ``center``.

    ``Camera`` builds right = forward x up, the mirror image of a cube face's s axis, so each
    face is rendered with the face's up negated and then flipped vertically."""
    world_from_env = ENV_FROM_WORLD.T
    cams = []
    for fwd, up in _FACE_AXES:
        f = world_from_env @ np.asarray(fwd, np.float64)
        u = world_from_env @ -np.asarray(up, np.float64)
        cams.append(Camera(eye=tuple(center), target=tuple(center + f), up=tuple(u), fov=90.0))
    return cams


def capture_size(mesh, camera: Camera, height: int, limit: int) -> int:
    """Cube face size for a mirror's capture: no larger than the frame can show.

    A convex mirror of on-screen diameter D pixels shows the whole sphere of directions
    over its disc, pi (D/2)^2 pixels for 4 pi steradians; a cube of face N has 6 N^2
    texels, so texels match pixels at N = sqrt(pi / 24) D = 0.36 D. Rounded to a power of
    two, between 16 and ``limit`` (the environment's face size)."""
    eye, fwd, _, _ = camera.basis()
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(mesh.vertices - centre, axis=1).max())
    dist = max(float((centre - eye) @ fwd), radius * 1.01)
    diameter = 2 * radius / (dist * camera.half_height()) * height / 2
    n = 2 ** round(math.log2(max(0.36 * diameter, 1.0)))
    return int(min(max(n, 16), max(limit, 16)))


def capture_cube(prep: Prepared, center, size: int, *, exclude=(), runtime=None,
                 timings=None, drawn=(None, None)) -> envmap.EnvMap:
    """The first pass of the two-pass method: the scene (minus ``exclude``) and its
    environment rendered from ``center`` into an OpenGL cube map with six 90-degree views
    (``_cube_cameras``), shaded together as one canvas. Kept in ``prep.cache``: a static
    scene is captured once however many views are rendered of it. Shadows: the lights'
    maps fitted to the six views (``render_light.shadow_maps``). ``drawn``: (canvas,
    shadow depths) of these views made elsewhere (``render_early.ForkedView.capture``),
    either None where not."""
    center = np.asarray(center, np.float64)
    key = ("cube", tuple(center.tolist()), int(size), tuple(sorted(set(exclude))),
           tuple(prep.objects), tuple(prep.materials), tuple(id(m) for m in prep.meshes),
           id(prep.env), prep.lights, prep.scene.environment,
           tuple(l.shadow for l in prep.scene.lights))
    cube = prep.cache.get(key)
    if cube is None:
        canvas, host = drawn
        if canvas is None:
            canvas, host = _visibility(prep, _cube_cameras(center), size, size, exclude), None
        maps = render_light.shadow_maps(prep, scene_mesh(prep), canvas, runtime=runtime,
                                        timings=timings, host=host)
        faces = _shade(prep, canvas, runtime=runtime, timings=timings, shadows=maps)
        cube = envmap.from_faces(np.stack([img[::-1] for img in faces]))
        prep.cache[key] = cube
    return cube


def _mirror_captures(prep: Prepared, scene: Scene, camera, h: int) -> list:
    """(object, its capture's six cameras, face size, exclude) per mirror of the scene
    (reflectivity >= MIRROR_THRESHOLD, with other objects to reflect)."""
    if len(prep.objects) < 2:
        return []
    return [(i, tuple(_cube_cameras(np.asarray(prep.objects[i].translate, np.float64))),
             capture_size(prep.meshes[i], camera, h, scene.environment.size), (i,))
            for i, mat in enumerate(prep.materials) if mat.reflectivity >= MIRROR_THRESHOLD]


def render_scene(scene: Scene, *, runtime=None, timings: dict | None = None,
                 prepared: Prepared | None = None, aux: dict | None = None,
                 band_pixels: int | None = None, rows=None, levels: bool = False) -> np.ndarray:
    """The scene's camera view: (H, W, 3) float32 sRGB in [0, 1], or with ``levels`` its
    8-bit PNG levels, (H, W, 3) uint8 (``imageio.to_unorm(image, 8)``, made on the device).
    ``aux``: see shade_view (at the supersampled resolution). ``rows``: if given,
    ``rows(r0, r1, image[r0:r1])`` receives each run of finished output rows, top to
    bottom, while the rest is still being rendered (``render_output.BandOutput``;
    ``cltex render`` encodes its PNG there, from levels).

    The main view is shaded in horizontal bands of about ``band_pixels`` supersampled
    pixels (default ``BAND_PIXELS``, or 1 / ``MAX_BANDS`` of the frame if that is more;
    ``band_rows``), each resolved and sRGB-encoded into
    the output as it is done: the per-pixel buffers (G-buffer channels, normals, colours)
    are a band's, not a frame's, and the image is the same (``_shade``).

    Pipelined: the programs the render runs start compiling at once, one thread per core
    (``Runtime.prebuild``: a first run only; later runs load cached binaries), and one
    worker thread runs the main view's NumPy visibility phase; builds and NumPy release
    the GIL for most of their time, so they overlap the environment's creation on the
    main thread; the mirrors' cube captures then run beside the main view's bands."""
    from concurrent.futures import ThreadPoolExecutor

    from .runtime import resolve

    cam = scene.camera
    camera = Camera(eye=cam.eye, target=cam.target, up=cam.up, fov=cam.fov)
    k = _supersample(scene.output.supersample)
    w, h = cam.width * k, (cam.height or cam.width) * k
    prep = prepared or prepare_meshes(scene)
    # no cyclic garbage collection while rendering: the render makes no reference cycles,
    # and a full collection walks every object of numpy, pyopencl and cltex (~30 ms a
    # render); reference counting frees everything as before
    collect = gc.isenabled()
    gc.disable()
    try:
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="cltex-render") as pool:
            # a frame of up to EARLY_PIXELS starts its visibility (NumPy only, ~20 bytes a
            # pixel) before the runtime exists, beside pyopencl's import and the context;
            # a larger one after the memory check below
            plans = _mirror_captures(prep, scene, camera, h)
            main = (start_main_view(prep, camera, w, h, pool, _visibility, plans)
                    if w * h <= EARLY_PIXELS else None)
            rt = resolve(runtime)
            device.check_memory(rt, "camera.width", f"a {w} x {h} render (supersampled)",
                                BYTES_PER_PIXEL * w * h, 16 * w * h)
            # every program the render runs, compiled in parallel beside the work below on
            # a first run (a file environment's lookups are compiled where used: not known
            # until read)
            builds = rt.prebuild(programs(prep, rt, prep.env or environment_standin(scene)))
            out = device.aligned_empty((h // k, w // k, 3),               # written in place
                                       np.uint8 if levels else np.float32)
            # bands of BAND_PIXELS, or larger where a frame would need more than MAX_BANDS
            # of them (fixed costs per band: 8192^2 in 256 bands took 104 s, in 64 46 s)
            band = band_rows(w, k, band_pixels if band_pixels is not None
                             else max(BAND_PIXELS, w * h // MAX_BANDS))
            try:
                _render_main(prep, scene, camera, w, h, pool, rt, timings, aux,
                             BandOutput(out, w, k, rt, shade_build_options(prep), rows,
                                        scene.camera.exposure), band, main, plans)
            finally:
                builds.cancel()        # the ones not started (an error, or a wrong guess)
                if isinstance(main, ForkedView):
                    main.close()       # a child whose answers an error left unread
    finally:
        if collect:
            gc.enable()
    return out


def _render_main(prep, scene, camera, w, h, pool, rt, timings, aux, sink, rows, main, plans):
    """render_scene's main view into ``sink`` band by band (``rows`` canvas rows each):
    its visibility on ``pool``'s worker (``main``, if already submitted: a Future or a
    ``ForkedView``), the environment here, then the mirrors' cube captures (``plans``,
    ``_mirror_captures``) on a thread of their own beside the main view's bands (a
    mirror's pixels wait for its cube)."""
    if main is None:
        main = pool.submit(_visibility, prep, [camera], w, h)
    if prep.env is None:
        prep.env = environment(scene, runtime=rt)
    render_light.environment_lighting(prep, timings, rt)   # its sun (a light), irradiance
    # the lights' shadow maps, fitted to what the main view sees: on the worker after the
    # main view's visibility, beside the mirrors' captures and the bands
    def fitted_maps():
        canvas = main.result()              # first: a forked child's scene mesh is kept
        # a forked child draws the maps' depths (given the lights the environment made)
        host = main.shadow_depths() if isinstance(main, ForkedView) else None
        return render_light.shadow_maps(prep, scene_mesh(prep), canvas, runtime=rt,
                                        timings=timings, host=host)

    maps = pool.submit(fitted_maps)
    mirrors = [i for i, _, _, _ in plans]

    def captures():
        cubes = {}
        for i, _, size, exclude in plans:
            drawn = main.capture(i) if isinstance(main, ForkedView) else (None, None)
            cubes[i] = capture_cube(prep, prep.objects[i].translate, size, exclude=exclude,
                                    runtime=rt, timings=timings, drawn=drawn)
        return cubes

    if not mirrors:
        _shade(prep, main.result(), runtime=rt, timings=timings, aux=aux, rows_per_band=rows,
               sink=sink, shadows=maps)
        return
    from concurrent.futures import ThreadPoolExecutor

    # the captures on a thread of their own, beside the main view's bands, which shade
    # the objects that need no capture first (render 0.95-0.98x, paired rounds)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="cltex-capture") as side:
        cubes = _Captures(frozenset(mirrors), side.submit(captures))
        _shade(prep, main.result(), cubes=cubes, runtime=rt, timings=timings, aux=aux,
               rows_per_band=rows, sink=sink, shadows=maps)
        cubes.future.result()          # its error, had no band asked for a cube
