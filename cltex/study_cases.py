"""The Pareto studies of ``cltex.study`` (``TECHNIQUES``): every variant of a technique
timed (``study_results.run_tasks``) and measured against an independent float64
reference, with the references themselves. One CSV (variant, parameters, time_s, error,
error_unit, pareto: 1 on the front) and one chart (error against time, log-log, the
Pareto front marked and labelled) each.

  noise    fBm (lacunarity 2, gain 0.5, not normalised) at the N x N pixel centres of a
           window of 1/32 noise cell per pixel, through ``noise_at``; octaves 1..12 and
           fractional counts, float32 and float64 kernels, point-sampled (float64 points,
           and float32 points for the float32 kernel) and band-limited (``footprint`` =
           the pixel size, and the pixel size / sqrt 2: half an octave more). Error: RMS
           against the pixel means of the 16-octave float64 reference
           (``reference.fractal``) over s x s stratified subsamples per pixel: what the
           pixel should show, not the 16-octave value at its centre. The hash lattice
           (float32 kernel) against its own 16-octave reference, and the noise peers
           against theirs (``cltex.study_peers``).
  bump     ``perturb_normals`` on a sphere G-buffer, height d = A cos(6 pi u) sin^2(pi v),
           each scheme by height-array resolution (bilinear) by float32/float64, and the
           analytic derivative. Error: RMS angle (degrees) to the exact normal of the
           displaced sphere (1 + d) p, computed in float64 (poles excluded: |z| < 0.999).
           Peer: NumPy float32 central differences.
  envmap   a mirror sphere reflecting a checkered room cube map (5 x 5 checks per wall,
           not aligned with any power-of-two texel grid): nearest, bilinear, seamless,
           trilinear (lod_bias 0 and -1) and, in full runs, glossy-prefiltered levels, by
           cube size. Error: RMS linear RGB against the pixel means of the analytic room
           along the reflected rays of s x s subpixel rays (float64 ray-sphere hits),
           over the pixels whose subsamples all hit. Peer: GL on llvmpipe.
  envmap_latlong  cube -> H x 2H lat-long from host faces, ``to_latlong(from_faces(f))``:
           nearest, bilinear, seamless (one lookup per texel) and seamless with the
           default supersampling, by cube size. Error: RMS against the room's float64
           mean over s x s (u, v) subsamples per texel (``latlong_reference``). Peers:
           py360convert.c2e, GL.
  gbuffer  ``rasterize(supersample=k)`` of a uv sphere, shaded (uv checker x Lambert) and
           box-averaged (``downsample``), against the same at k_ref (16 or more). Error:
           RMS of the shaded value; time: ``rasterize`` alone.

``STUDIES`` maps each name to its function ``(sizes, runtime, bar_factory) -> (rows,
chart)``; ``bar_factory(name, total, rounds)`` gives a ``cltex.progress.Progress``.
"""

from __future__ import annotations

import time

import numpy as np

from . import bump as B
from . import envmap as E
from . import envmap_reference as ER
from . import mesh as M
from . import raster as RA
from . import reference as NR
from . import reflect as RF
from . import study_peers as SP
from .gbuffer import Camera, GBuffer, camera_rays, sphere_gbuffer, unit_sphere_hits
from .noise import Noise, noise_at
from .runtime import Runtime
from .study_results import Chart, Sizes, Task, dtypes, run_tasks

__all__ = ["BUMP_AMPLITUDE", "ENV_SQUARES", "NOISE_PIXEL", "NOISE_REF_OCTAVES", "STUDIES",
           "box_average", "bump_height", "checker_shade", "displaced_normal", "height_array",
           "latlong_reference",
           "mirror_sphere_reference", "noise_pixel_means", "noise_window"]


# Noise -------------------------------------------------------------------------------------
NOISE_PIXEL = 1.0 / 32          # noise cells per pixel: octave limit 1 + log2(16) = 5
NOISE_REF_OCTAVES = 16
_NOISE_ORIGIN = (0.37, 0.61)    # lower-left corner of the window (off the lattice)


def noise_window(n: int, pixel: float = NOISE_PIXEL, sub: int = 1) -> np.ndarray:
    """(n n sub^2, 2) float64 points of an n x n pixel window (row 0 on top, y up): the
    pixel centres for sub = 1, else sub x sub stratified subsamples per pixel, grouped by
    pixel (pixel-major, subsamples last)."""
    j = np.arange(n)
    cx = _NOISE_ORIGIN[0] + (j + 0.5) * pixel
    cy = _NOISE_ORIGIN[1] + (n - 0.5 - j) * pixel
    off = ((np.arange(sub) + 0.5) / sub - 0.5) * pixel
    X = cx[None, :, None, None] + off[None, None, None, :]
    Y = cy[:, None, None, None] + off[None, None, :, None]
    X, Y = np.broadcast_arrays(X, Y)
    return np.stack([X, Y], -1).reshape(-1, 2)


def noise_pixel_means(n: int, sub: int, pixel: float = NOISE_PIXEL,
                      octaves: int = NOISE_REF_OCTAVES, lattice: str = "perlin",
                      fn=None) -> np.ndarray:
    """(n n,) float64 pixel means of the un-normalised fBm reference (``lattice``'s, or
    ``fn((M, 2) float64 points) -> (M,)`` when given) over sub x sub subsamples,
    computed in blocks of rows to bound memory."""
    if fn is None:
        fn = lambda p: NR.fractal(p, octaves=octaves, normalize=False, lattice=lattice)
    pts = noise_window(n, pixel, sub).reshape(n, n * sub * sub, 2)
    out = np.empty((n, n))
    rows = max(1, (1 << 18) // (n * sub * sub))
    for r in range(0, n, rows):
        block = pts[r:r + rows].reshape(-1, 2)
        v = fn(block)
        out[r:r + rows] = v.reshape(-1, n, sub * sub).mean(-1)
    return out.reshape(-1)


# (series kind, label tag, footprint in pixels or None, points' dtype): point sampling of
# float64 points (split into cell + fraction on the host) and of float32 points (formed
# on the device); the footprint band limit (octaves under 2 pixels faded out); the same
# with the footprint shrunk by sqrt 2, i.e. the limit half an octave higher
_NOISE_KINDS = (("point-sampled", "", None, np.float64),
                ("point-sampled, float32 points", " p32", None, np.float32),
                ("band-limited (footprint)", " band", 1.0, np.float64),
                ("band-limited (footprint / sqrt 2)", " band/sqrt2", 2 ** -0.5, np.float64))


# the hash lattice (FastNoise2-style primes, cltex.reference's "hash"): float32 kernel,
# these kinds of _NOISE_KINDS
_HASH_KINDS = ("", " p32", " band/sqrt2")


def _noise(sizes: Sizes, rt: Runtime, bar_factory):
    n, s = sizes.noise_pixels, sizes.noise_sub
    points = {np.float64: noise_window(n)}
    points[np.float32] = points[np.float64].astype(np.float32)
    foot = np.full(n * n, NOISE_PIXEL)
    tasks = []
    for octaves in sorted(sizes.noise_octaves):
        for lattice in ("perlin", "hash"):
            for dt in dtypes(rt) if lattice == "perlin" else (np.float32,):
                for kind, tag, scale, pdt in _NOISE_KINDS:
                    if dt is np.float64 and pdt is np.float32:
                        continue        # float32 points: a float32-kernel path
                    if lattice == "hash" and tag not in _HASH_KINDS:
                        continue
                    noise = Noise(octaves=float(octaves), normalize=False, lattice=lattice)
                    kw = {"footprint": foot * scale} if scale else {}
                    run = (lambda noise=noise, dt=dt, kw=kw, pts=points[pdt]:
                           noise_at(pts, noise, dtype=dt, runtime=rt, **kw))
                    ltag = " hash" if lattice == "hash" else ""
                    group = np.dtype(dt).name + (" hash lattice" if ltag else "")
                    tasks.append(Task(
                        f"{octaves:g} oct {_short(dt)}{ltag}{tag}", (group, kind),
                        {"octaves": octaves, "dtype": np.dtype(dt).name, "lattice": lattice,
                         "points": np.dtype(pdt).name,
                         "footprint": f"{scale:.4g} pixel" if scale else "none",
                         "pixels": f"{n}x{n}", "cells_per_pixel": NOISE_PIXEL}, run, None))
    means = lambda fn: noise_pixel_means(n, s, fn=fn)
    peers, notes = SP.noise_tasks(points[np.float32], sizes.noise_octaves, means, n,
                                  NOISE_REF_OCTAVES)
    bar = bar_factory("noise", len(tasks) + len(peers), sizes.repeats)
    bar.note(f"reference: {NOISE_REF_OCTAVES}-octave float64 fBm, {s}x{s} subsamples "
             f"per pixel of {n}x{n}")
    refs = {lat: noise_pixel_means(n, s, lattice=lat) for lat in ("perlin", "hash")}
    notes = [f"cltex {lat} lattice: RMS of its pixel means {_rms(r):.3g}"
             for lat, r in refs.items()] + notes
    for t in tasks:
        t.error = lambda out, ref=refs[t.params["lattice"]]: _rms(out - ref)
        t.params["ref"] = f"{NOISE_REF_OCTAVES} oct f64 pixel mean {s}x{s}"
    rows = run_tasks(tasks + peers, "RMS (fBm units)", sizes, bar)
    bar.close()
    chart = Chart(f"fBm at 1/32 cell per pixel ({n}x{n}): error at the pixel scale",
                   "time per call (noise_at; peers: gen_from_coords, genFromCoords), s",
                   f"RMS vs {NOISE_REF_OCTAVES}-octave float64 pixel means (each lattice's "
                   "own)", notes=tuple(notes))
    return rows, chart


# Bump ----------------------------------------------------------------------------------------
BUMP_AMPLITUDE = 0.002


bump_height = B.sphere_test_height
displaced_normal = B.displaced_sphere_normal


def height_array(f, width: int) -> np.ndarray:
    """The height at the texel centres of a (width/2, width) array, read-only float32 (so
    ``perturb_normals`` uploads it once)."""
    h = width // 2
    u = (np.arange(width) + 0.5) / width
    v = 1 - (np.arange(h) + 0.5) / h
    tex = np.ascontiguousarray(f(np.broadcast_to(u[None], (h, width)),
                                 np.broadcast_to(v[:, None], (h, width)))[0], np.float32)
    tex.setflags(write=False)
    return tex


def _bump_error(exact, mask):
    return lambda n: _rms(B.angle_deg(np.asarray(n)[mask], exact[mask]))


def _bump(sizes: Sizes, rt: Runtime, bar_factory):
    A = BUMP_AMPLITUDE
    f = bump_height(A)
    gb = sphere_gbuffer(sizes.bump_pixels, sizes.bump_pixels)
    exact = displaced_normal(gb.uv, f)
    mask = (gb.mask > 0.5) & (np.abs(gb.position[..., 2]) < 0.999) & np.all(np.isfinite(exact), -1)
    err = _bump_error(exact, mask)
    tasks = []
    textures = {w: height_array(f, w) for w in sizes.bump_widths}
    for scheme in B.SCHEMES[:-1]:
        for w, tex in textures.items():
            for dt in dtypes(rt):
                run = (lambda tex=tex, scheme=scheme, dt=dt: B.perturb_normals(
                    gb, tex, strength=1.0, scheme=scheme, dtype=dt, runtime=rt))
                tasks.append(Task(f"{scheme} {w}x{w // 2} {_short(dt)}",
                                   (scheme, np.dtype(dt).name),
                                   {"scheme": scheme, "height": f"{w}x{w // 2}",
                                    "filter": "bilinear", "dtype": np.dtype(dt).name, "A": A},
                                   run, err))
    src = B.UVHeight(f)
    for dt in dtypes(rt):
        run = lambda dt=dt: B.perturb_normals(gb, src, strength=1.0, scheme="analytic",
                                              dtype=dt, runtime=rt)
        tasks.append(Task(f"analytic {_short(dt)}", ("analytic", np.dtype(dt).name),
                           {"scheme": "analytic", "height": "UVHeight (host, float64)",
                            "dtype": np.dtype(dt).name, "A": A}, run, err))
    peers, notes = SP.bump_tasks(gb, textures, err)
    bar = bar_factory("bump", len(tasks) + len(peers), sizes.repeats)
    rows = run_tasks(tasks + peers, "deg (RMS)", sizes, bar)
    bar.close()
    n = sizes.bump_pixels
    chart = Chart(f"bump: d = {A:g} cos(6 pi u) sin^2(pi v) on a {n}x{n} sphere G-buffer",
                   "time per call (perturb_normals; NumPy peer), s",
                   "RMS angle to the exact displaced normal, degrees", notes=tuple(notes))
    return rows, chart


# Environment ---------------------------------------------------------------------------------
ENV_SQUARES = 5


def mirror_sphere_reference(pixels: int, sub: int, camera: Camera = Camera(),
                            squares: int = ENV_SQUARES):
    """((P, P, 3) float64 pixel means, (P, P) bool) of the checkered room
    (``envmap.room_radiance``, infinitely distant) seen in the unit mirror sphere at the
    origin: sub x sub subpixel rays per pixel (the centres of a P sub grid), float64 ray-
    sphere hits, r = d - 2 (d.n) n. The mask keeps the pixels whose subsamples all hit."""
    d, eye = camera_rays(camera, pixels * sub, pixels * sub)
    hit, n = unit_sphere_hits(d, eye)
    r = d - 2 * np.sum(d * n, -1, keepdims=True) * n
    col = E.room_radiance(np.where(hit[..., None], r, 1.0).reshape(-1, 3), squares)
    col = col.reshape(pixels, sub, pixels, sub, 3).mean(axis=(1, 3))
    full = hit.reshape(pixels, sub, pixels, sub).all(axis=(1, 3))
    return col, full


def _envmap(sizes: Sizes, rt: Runtime, bar_factory):
    P, s = sizes.env_pixels, sizes.env_sub
    gb = sphere_gbuffer(P, P)
    tasks, cubes = [], {}
    for N in sizes.env_sizes:
        cube = E.procedural("room", N, squares=ENV_SQUARES)
        cubes[N] = cube.faces()
        variants = [("nearest", {"filter": "nearest"}), ("bilinear", {"filter": "bilinear"}),
                    ("seamless", {"filter": "seamless"}),
                    ("seamless half", {"filter": "seamless", "storage": "half"}),
                    ("trilinear", {"filter": "seamless", "mip": True}),
                    ("trilinear bias -1", {"filter": "seamless", "mip": True, "lod_bias": -1.0})]
        for name, kw in variants:
            run = lambda cube=cube, kw=kw: RF.reflect_shade(gb, None, cube, runtime=rt, **kw)
            tasks.append(Task(f"{name} {N}", (name, ""), {"method": name, "cube": N, **kw},
                               run, None, block=N))
        if N <= sizes.env_prefiltered_max:
            tasks.append(Task(f"prefiltered {N}", ("glossy prefiltered", ""),
                               {"method": "trilinear, glossy_pyramid levels", "cube": N},
                               None, None, block=N))
            tasks[-1].run = _prefiltered_run(gb, cube, rt, tasks[-1].params)
    ref, full = mirror_sphere_reference(P, s)
    err = lambda out: _rms(np.asarray(out, np.float64)[full] - ref[full])
    peers, notes = SP.envmap_tasks(gb, cubes, err)
    bar = bar_factory("envmap", len(tasks) + len(peers), sizes.repeats * len(sizes.env_sizes))
    bar.note(f"reference: {s}x{s} float64 subpixel rays per pixel of {P}x{P}")
    for t in tasks:
        t.error = err
    rows = run_tasks(tasks + peers, "RMS linear RGB", sizes, bar)
    bar.close()
    chart = Chart(f"mirror sphere in a {ENV_SQUARES}x{ENV_SQUARES}-check room, {P}x{P} "
                   "(label: method, cube face size)",
                   "time per call (reflect_shade; GL: upload, draw, finish, read back), s",
                   f"RMS vs {s}x{s}-supersampled float64 pixel means", notes=tuple(notes))
    return rows, chart


def _prefiltered_run(gb, cube, rt, params):
    """A run() that builds the glossy pyramid on first use (its one-off cost goes in the
    parameters as build_s, not in the lookup time)."""
    state = {}

    def run():
        if "levels" not in state:
            t0 = time.perf_counter()
            state["levels"] = E.glossy_pyramid(cube)
            params["build_s"] = round(time.perf_counter() - t0, 4)
        return RF.reflect_shade(gb, None, cube, levels=state["levels"], runtime=rt)
    return run


def latlong_reference(height: int, sub: int, squares: int = ENV_SQUARES,
                      endpoints: bool = False) -> np.ndarray:
    """(H, 2H, 3) float64: the checkered room's (``envmap.room_radiance``) mean over sub x
    sub stratified (u, v) subsamples of each texel of an H x 2H lat-long ("y_up"), texel
    (i, j) centred at ((j + 1/2) / W, (i + 1/2) / H); ``endpoints``: at (j / (W - 1),
    i / (H - 1)) instead (py360convert's grid: linspace(-pi, pi, W) and (pi/2, -pi/2, H))."""
    W, off = 2 * height, (np.arange(sub) + 0.5) / sub - 0.5
    cu, cv = ((np.arange(W) / (W - 1), np.arange(height) / (height - 1)) if endpoints else
              ((np.arange(W) + 0.5) / W, (np.arange(height) + 0.5) / height))
    out = np.empty((height, W, 3))
    u = (cu[:, None] + off[None] / W).reshape(-1)
    for i in range(height):
        v = cv[i] + off / height
        U, V = np.meshgrid(u, v)                       # (sub, W sub)
        col = E.room_radiance(ER.latlong_direction(U, V), squares)
        out[i] = col.reshape(sub, W, sub, 3).mean(axis=(0, 2))
    return out


def _envmap_latlong(sizes: Sizes, rt: Runtime, bar_factory):
    H, s = sizes.env_pixels, sizes.env_sub
    tasks, cubes = [], {}
    for N in sizes.env_sizes:
        faces = np.ascontiguousarray(E.procedural("room", N, squares=ENV_SQUARES).faces())
        faces.setflags(write=False)
        cubes[N] = faces
        for name, f, k in (("nearest", "nearest", 1), ("bilinear", "bilinear", 1),
                           ("seamless", "seamless", 1), ("seamless auto-k", "seamless", None)):
            run = (lambda faces=faces, f=f, k=k: E.to_latlong(
                E.from_faces(faces), H, filter=f, supersample=k, runtime=rt).image())
            tasks.append(Task(f"{name} {N}", (name, ""), {"filter": f, "cube": N,
                                                          "supersample": k or "auto"},
                              run, None, block=N))
    bar_total = len(tasks)
    ref = latlong_reference(H, s)
    err = lambda out: _rms(np.asarray(out, np.float64) - ref)
    peers, notes = SP.latlong_tasks(cubes, H, err)
    bar = bar_factory("envmap_latlong", bar_total + len(peers),
                      sizes.repeats * len(sizes.env_sizes))
    for t in tasks:
        t.error = err
    rows = run_tasks(tasks + peers, "RMS linear RGB", sizes, bar)
    bar.close()
    own = [t for t in peers if t.label.startswith("py360 bilinear")]
    if own:                                 # how much of its error is its grid's
        ref_own = latlong_reference(H, s, endpoints=True)
        notes.append(f"{own[-1].label}: RMS {err(own[-1].run()):.3g} vs texel centres, "
                     f"{_rms(np.asarray(own[-1].run(), np.float64) - ref_own):.3g} vs the "
                     "room on its own grid (texel j at -pi + 2 pi j / (W - 1))")
    chart = Chart(f"cube -> {H}x{2 * H} lat-long of a {ENV_SQUARES}x{ENV_SQUARES}-check room "
                  "from host faces (label: method, cube face size)",
                  "time per call (to_latlong(from_faces(faces)); py360convert.c2e; GL), s",
                  f"RMS vs {s}x{s}-subsampled float64 texel means", notes=tuple(notes))
    return rows, chart


# Mesh G-buffer -----------------------------------------------------------------------------
_LIGHT = np.array([0.4, -0.7, 0.6]) / np.linalg.norm([0.4, -0.7, 0.6])


def checker_shade(gb: GBuffer) -> np.ndarray:
    """(H, W) float64: mask (0.2 + 0.8 checker(24 u, 12 v)) max(n.l, 0), one fixed light."""
    uv = gb.uv.astype(np.float64)
    chk = (np.floor(uv[..., 0] * 24) + np.floor(uv[..., 1] * 12)) % 2
    lam = np.clip(gb.normal.astype(np.float64) @ _LIGHT, 0, 1)
    return gb.mask * (0.2 + 0.8 * chk) * lam


def box_average(image, k: int) -> np.ndarray:
    """(k H, k W) -> (H, W) mean of each k x k block (``raster.downsample`` for any k)."""
    a = np.asarray(image, np.float64)
    h, w = a.shape[0] // k, a.shape[1] // k
    return a.reshape(h, k, w, k).mean(axis=(1, 3))


def _gbuffer(sizes: Sizes, rt: Runtime, bar_factory):
    mesh = M.uv_sphere(segments=48, rings=24)
    W, kref = sizes.mesh_pixels, sizes.mesh_kref
    tasks = []
    for k in sizes.mesh_ks:
        run = lambda k=k: RA.rasterize(mesh, Camera(), W, W, supersample=k)
        tasks.append(Task(f"k={k}", ("rasterize", ""), {"supersample": k, "pixels": f"{W}x{W}",
                                                           "mesh": "uv_sphere(48, 24)"}, run, None))
    bar = bar_factory("gbuffer", len(tasks), sizes.repeats)
    bar.note(f"reference: rasterize supersample={kref}")
    # the k_ref x k_ref grid of every pixel is the pixel-centre grid of W k_ref pixels (so k_ref
    # may pass rasterize's supersample limit of 16); box-averaged here
    gb_ref, _ = RA.rasterize(mesh, Camera(), W * kref, W * kref)
    ref = box_average(checker_shade(gb_ref), kref)
    for t in tasks:
        k = t.params["supersample"]
        t.error = lambda out, k=k: _rms(RA.downsample(checker_shade(out[0]), k) - ref)
        t.params["ref"] = f"supersample={kref}"
    rows = run_tasks(tasks, "RMS shade", sizes, bar)
    bar.close()
    chart = Chart(f"rasterised uv sphere, {W}x{W}, shaded and box-averaged "
                   f"(label: supersampling k)", "time per rasterize call, s",
                   f"RMS shade vs supersample={kref}")
    return rows, chart


def _rms(a) -> float:
    a = np.asarray(a, np.float64)
    return float(np.sqrt(np.mean(a * a)))


def _short(dtype) -> str:
    return "f64" if np.dtype(dtype) == np.float64 else "f32"


STUDIES = {"noise": _noise, "bump": _bump, "envmap": _envmap,
           "envmap_latlong": _envmap_latlong, "gbuffer": _gbuffer}
