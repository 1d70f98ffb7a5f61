"""The ``cltex`` command line: one subcommand per job, each a thin call into the library.

    cltex devices                      list OpenCL platforms and devices
    cltex noise -o noise.png           bake a noise pattern to an image
    cltex bump -o sphere.png           shade the lecture's orange-peel sphere
    cltex normalmap height.png -o n.png   bake a tangent-space normal map
    cltex envmap convert IN OUT --to latlong --size 512   resample an environment map
    cltex render [scene.toml] -o render.png   render a scene (default: the built-in one)
    cltex bake batch.toml              bake textures for many meshes and sizes
    cltex bake batch.toml --cluster local:4   ... on a Dask cluster (or --scheduler ADDR)
    cltex worker tcp://host:8786       a Dask worker for cltex bake, on this machine's device
    cltex study -o study/ [--quick]    speed against accuracy of every method variant
    cltex --version                    the version (``cltex.__version__``)

Flags are the API's parameter names with dashes; their defaults are read from the API
(``cltex.noise.defaults()`` and the signature of ``noise_image``), never typed here.
Results ("wrote ...", bake's report) go to stdout, progress and errors to stderr. Expected
errors print one line, ``cltex: error: ...``; the exit statuses are ``EXIT_STATUSES``.
"""

from __future__ import annotations

import os
import sys

if "numpy" not in sys.modules:
    # a process that starts here (the console script): NumPy's OpenBLAS would start one
    # thread per core that spins between the few small products cltex asks of it, beside
    # PoCL's own threads (~0.1 s of CPU a render on 2 cores); a user's setting stays
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import gc
import inspect
import signal
import time

import numpy as np

from cltex import checks

PALETTES = {
    # value in [0, 1] -> RGB, piecewise linear between the stops (linear-light values)
    "gray": None,
    "marble": [(0.0, (0.22, 0.24, 0.30)), (0.35, (0.62, 0.62, 0.64)), (0.7, (0.90, 0.89, 0.86)),
               (1.0, (0.98, 0.97, 0.95))],
    "wood": [(0.0, (0.33, 0.17, 0.07)), (0.55, (0.58, 0.35, 0.16)), (1.0, (0.76, 0.55, 0.30))],
    "terrain": [(0.0, (0.05, 0.15, 0.45)), (0.45, (0.15, 0.45, 0.75)), (0.5, (0.85, 0.80, 0.55)),
                (0.6, (0.20, 0.50, 0.18)), (0.8, (0.40, 0.33, 0.25)), (1.0, (0.97, 0.97, 0.97))],
}


EXIT_STATUSES = """exit status:
  0    success
  1    an input or a job failed: one line per error on stderr, naming the file and field
  2    usage: an unknown command or flag, or a flag value of the wrong type
  130  interrupted (Ctrl-C; 143: SIGTERM): finished files are whole, no partial or
       temporary file is left"""


def _apply_palette(values: np.ndarray, name: str) -> np.ndarray:
    stops = PALETTES[name]
    if stops is None:
        return values
    xs = np.array([s[0] for s in stops])
    cols = np.array([s[1] for s in stops])
    return np.stack([np.interp(values, xs, cols[:, c]) for c in range(3)], axis=-1)


def _pattern_defaults(field: str) -> str:
    from cltex.noise import PATTERN_DEFAULTS

    return ", ".join(f"{k} {v[field]:g}" for k, v in PATTERN_DEFAULTS.items())


def _noise_parser(sub) -> None:
    from cltex.noise import LATTICES, PATTERNS, defaults, noise_image

    d = defaults()
    img = {k: v.default for k, v in inspect.signature(noise_image).parameters.items()}
    p = sub.add_parser("noise", help="bake a noise pattern (fbm, turbulence, ridged, marble, wood) to an image",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("-o", "--output", default="noise.png",
                   help="output file: .png (8/16-bit), .tif (float32) or .npy (float32)")
    p.add_argument("--size", type=int, default=img["width"], help="image width and height in pixels")
    p.add_argument("--height", type=int, default=None, help="image height, if not square")
    p.add_argument("--pattern", choices=PATTERNS, default=d["pattern"])
    p.add_argument("--octaves", type=float, default=d["octaves"], help="0 to 32; fractions blend the last octave")
    p.add_argument("--lacunarity", type=float, default=d["lacunarity"])
    p.add_argument("--gain", type=float, default=d["gain"])
    p.add_argument("--frequency", type=float, default=d["frequency"], help="noise cells per domain unit")
    p.add_argument("--offset", type=float, nargs=3, default=d["offset"], metavar=("X", "Y", "Z"))
    p.add_argument("--seed", type=int, default=d["seed"], help="0 is Perlin's permutation")
    p.add_argument("--lattice", choices=LATTICES, default=d["lattice"],
                   help="gradient lattice: Perlin's permutation table, or the hash lattice "
                        "(FastNoise2's primes: faster, the same statistics, other values)")
    p.add_argument("--period", type=int, default=d["period"], help="lattice cells after which the noise repeats")
    p.add_argument("--tileable", action="store_true",
                   help="set the period to the image's extent in cells, so the image tiles")
    p.add_argument("--normalize", action=argparse.BooleanOptionalAction, default=d["normalize"])
    p.add_argument("--ridge-offset", type=float, default=d["ridge_offset"])
    p.add_argument("--pattern-frequency", type=float, default=d["pattern_frequency"],
                   help=f"marble stripes / wood rings per noise unit (default: {_pattern_defaults('pattern_frequency')})")
    p.add_argument("--distortion", type=float, default=d["distortion"],
                   help=f"marble/wood turbulence amplitude (default: {_pattern_defaults('distortion')})")
    p.add_argument("--extent", type=float, default=img["extent"], help="domain units across the image at zoom 1")
    p.add_argument("--center", type=float, nargs=2, default=img["center"], metavar=("X", "Y"),
                   help="domain point at the image centre (default: extent/2, extent/2)")
    p.add_argument("--zoom", type=float, default=img["zoom"])
    p.add_argument("--rotation", type=float, default=img["rotation"], help="degrees, counter-clockwise")
    p.add_argument("--z", type=float, default=img["z"], help="evaluate 3D noise on the plane z (default: 2D noise)")
    p.add_argument("--band-limit", action=argparse.BooleanOptionalAction, default=img["band_limit"],
                   help="drop octaves finer than two pixels")
    p.add_argument("--bits", type=int, choices=(8, 16), default=8, help="PNG bit depth")
    p.add_argument("--range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="values mapped to black and white in PNG output "
                        "(default: -1 1 for normalised fbm, 0 1 otherwise)")
    p.add_argument("--palette", choices=sorted(PALETTES), default="gray", help="colour ramp for PNG output")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32", help="device precision")
    p.set_defaults(func=cmd_noise)


def _tileable_period(args) -> int:
    """--tileable: the period that makes the image tile, its extent in noise cells."""
    if not args.tileable:
        return args.period
    cells = args.extent * args.frequency / args.zoom
    if abs(cells - round(cells)) > 1e-9 or round(cells) < 1:
        raise checks.fail("--tileable", "a whole number of noise cells across the image "
                                        "(extent * frequency / zoom)", f"{cells:g}")
    return int(round(cells))


def _png_values(values, pattern: str, value_range, palette: str):
    """Noise values as a PNG shows them: --range (default ``color.noise_range``) mapped
    to [0, 1] (``color.noise_to_unit``), then through the palette."""
    from cltex.color import noise_to_unit

    if value_range is not None and not value_range[1] > value_range[0]:
        raise checks.fail("--range", "LO < HI", f"{value_range[0]} {value_range[1]}")
    return _apply_palette(noise_to_unit(values, pattern, value_range), palette)


def cmd_noise(args) -> int:
    from cltex.imageio import check_output, write_image
    from cltex.noise import Noise, noise_image

    check_output(args.output)
    noise = Noise(pattern=args.pattern, octaves=args.octaves, lacunarity=args.lacunarity,
                  gain=args.gain, frequency=args.frequency, offset=tuple(args.offset),
                  seed=args.seed, lattice=args.lattice, period=_tileable_period(args),
                  normalize=args.normalize,
                  ridge_offset=args.ridge_offset, pattern_frequency=args.pattern_frequency,
                  distortion=args.distortion)
    start = time.perf_counter()
    values = noise_image(noise, args.size, args.height, extent=args.extent, center=args.center,
                         zoom=args.zoom, rotation=args.rotation, z=args.z,
                         band_limit=args.band_limit, dtype=np.dtype(args.dtype),
                         runtime=args.device)
    if args.output.lower().endswith(".png"):
        values = _png_values(values, noise.pattern, args.range, args.palette)
    path = write_image(args.output, values, bits=args.bits)
    h, w = values.shape[:2]
    print(f"wrote {path} ({w}x{h}, {noise.pattern}, {noise.octaves:g} octaves) "
          f"in {time.perf_counter() - start:.2f} s")
    return 0


def _defaults(func) -> dict:
    return {k: v.default for k, v in inspect.signature(func).parameters.items()}


def _bump_parser(sub) -> None:
    from cltex.shade import render_bump_sphere

    d = _defaults(render_bump_sphere)
    p = sub.add_parser("bump", help="shade the orange-peel sphere: bump mapping from a noise height",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("-o", "--output", default="bump.png", help="output image (.png)")
    p.add_argument("--size", type=int, default=d["width"], help="image width and height")
    p.add_argument("--amplitude", type=float, default=d["amplitude"], help="bump height, world units")
    p.add_argument("--frequency", type=float, default=d["frequency"], help="noise cells per unit")
    p.add_argument("--octaves", type=float, default=d["octaves"])
    p.add_argument("--seed", type=int, default=d["seed"])
    p.add_argument("--bump", action=argparse.BooleanOptionalAction, default=d["bump"],
                   help="--no-bump renders the smooth sphere, for comparison")
    p.add_argument("--light", type=float, nargs=3, default=d["light"], metavar=("X", "Y", "Z"),
                   help="direction towards the light")
    p.add_argument("--ks", type=float, default=d["ks"], help="specular weight")
    p.add_argument("--shininess", type=float, default=d["shininess"])
    p.add_argument("--bits", type=int, choices=(8, 16), default=8)
    p.set_defaults(func=cmd_bump)


def cmd_bump(args) -> int:
    from cltex.imageio import check_output, write_image
    from cltex.shade import render_bump_sphere

    start = time.perf_counter()
    check_output(args.output)
    rgb = render_bump_sphere(args.size, amplitude=args.amplitude, frequency=args.frequency,
                             octaves=args.octaves, seed=args.seed, bump=args.bump,
                             light=tuple(args.light), ks=args.ks, shininess=args.shininess,
                             runtime=args.device)
    path = write_image(args.output, rgb, bits=args.bits)
    print(f"wrote {path} ({args.size}x{args.size}) in {time.perf_counter() - start:.2f} s")
    return 0


def _normalmap_parser(sub) -> None:
    from cltex.bump import GREENS, SCHEMES, WRAPS, normal_map

    d = _defaults(normal_map)
    p = sub.add_parser("normalmap", help="bake a tangent-space normal map from a height image",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("input", help="height image: grayscale PNG (8/16-bit), .tif or .npy")
    p.add_argument("-o", "--output", default="normal.png", help=".png (8/16-bit), .npy or .tif")
    p.add_argument("--scheme", choices=[s for s in SCHEMES if s != "analytic"], default=d["scheme"],
                   help="derivative filter")
    p.add_argument("--strength", type=float, default=d["strength"],
                   help="height scale: world units per unit of height over a texture 1 unit across "
                        "(GIMP's per-texel scale k is k / width)")
    p.add_argument("--wrap", choices=WRAPS, default=d["wrap"], help="edge handling")
    p.add_argument("--green", choices=GREENS, default=d["green"], help="+Y up (OpenGL) or down (DirectX)")
    p.add_argument("--invert-x", action="store_true", default=d["invert_x"])
    p.add_argument("--invert-y", action="store_true", default=d["invert_y"])
    p.add_argument("--bits", type=int, choices=(8, 16), default=8)
    p.set_defaults(func=cmd_normalmap)


def cmd_normalmap(args) -> int:
    from cltex.bump import normal_map_file

    start = time.perf_counter()
    path = normal_map_file(args.input, args.output, bits=args.bits, scheme=args.scheme,
                           strength=args.strength, wrap=args.wrap, green=args.green,
                           invert_x=args.invert_x, invert_y=args.invert_y, runtime=args.device)
    print(f"wrote {path} in {time.perf_counter() - start:.2f} s")
    return 0


def _envmap_parser(sub) -> None:
    from cltex.envmap import CONVERT_TARGETS, FILTERS, LATLONG_AXES, LAYOUTS, STORAGES, convert_file

    d = _defaults(convert_file)
    env = sub.add_parser("envmap", help="environment maps: convert between cube, cross, strip, "
                                        "lat-long, sphere-map and angular-map layouts")
    esub = env.add_subparsers(dest="envmap_command", required=True, metavar="ACTION")
    p = esub.add_parser("convert", help="resample an environment map into another layout",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("input", help="image (.png/.jpg sRGB, .npy/.tif linear), or a '{face}' template "
                                 "naming six face files (px, nx, py, ny, pz, nz)")
    p.add_argument("output", help="output image; with --to cube a '{face}' template writes six files")
    p.add_argument("--to", required=True, choices=CONVERT_TARGETS)
    p.add_argument("--size", type=int, required=True,
                   help="face size (cube layouts), height (lat-long) or diameter (sphere, angular)")
    p.add_argument("--layout", choices=LAYOUTS, default=d["layout"], help="input layout (default: guessed)")
    p.add_argument("--latlong-axes", choices=LATLONG_AXES, default=d["latlong_axes"],
                   help="lat-long convention of the input (y_up: +Y up, +Z at the centre)")
    p.add_argument("--out-latlong-axes", choices=LATLONG_AXES, default=d["out_latlong_axes"],
                   help="lat-long convention of the output (default: as the input)")
    p.add_argument("--filter", choices=FILTERS, default=d["filter"])
    p.add_argument("--supersample", type=int, default=d["supersample"],
                   help="k x k samples per output texel (default: from the size change)")
    p.add_argument("--storage", choices=STORAGES, default=d["storage"],
                   help="a cube input's texels on the device: half floats read faster "
                        "(relative error at most 4.9e-4; magnitudes under 6.1e-5 become 0, "
                        "over 65504 are clamped)")
    p.set_defaults(func=cmd_envmap_convert)


def cmd_envmap_convert(args) -> int:
    from cltex.envmap import convert_file

    start = time.perf_counter()
    paths = convert_file(args.input, args.output, args.to, args.size, layout=args.layout,
                         latlong_axes=args.latlong_axes, out_latlong_axes=args.out_latlong_axes,
                         filter=args.filter, supersample=args.supersample, storage=args.storage,
                         runtime=args.device)
    names = ", ".join(str(p) for p in paths[:2]) + (f" (+{len(paths) - 2} more)" if len(paths) > 2 else "")
    print(f"wrote {names} in {time.perf_counter() - start:.2f} s")
    return 0


def _render_parser(sub) -> None:
    p = sub.add_parser("render", help="render a scene file, or the built-in default scene "
                                      "(bumped orange, chrome sphere, marble floor, sky)")
    p.add_argument("scene", nargs="?", default=None, help="scene .toml (default: the built-in scene)")
    p.add_argument("-o", "--output", default=None,
                   help="output image (default: the scene's output.path, which must lie in the "
                        "scene file's folder or an --allow-path folder)")
    p.add_argument("--size", type=int, default=None, help="override camera.width (height scales along)")
    p.add_argument("--supersample", type=int, default=None, help="override output.supersample")
    p.add_argument("--gbuffer", default=None, metavar="DIR",
                   help="also write the G-buffer channels and the bumped normals as PNGs into DIR")
    p.add_argument("--timings", action="store_true", help="print where the time went")
    _allow_path_flag(p, "the scene file's output.path")
    p.set_defaults(func=cmd_render)


def _allow_path_flag(p, what: str) -> None:
    p.add_argument("--allow-path", action="append", default=[], metavar="DIR",
                   help=f"a folder {what} may also write in (repeatable; by default only "
                        "the file's own folder and below)")


def cmd_render(args) -> int:
    from pathlib import Path

    from cltex.imageio import check_output, write_image
    from cltex.render import gbuffer_images, render_scene
    from cltex.errors import InputError
    from cltex.scene import at_input_key, default_scene, load_scene, output_path, override

    start = time.perf_counter()
    scene = load_scene(args.scene) if args.scene else default_scene()
    out = check_output(args.output or output_path(scene, args.allow_path))
    if args.gbuffer and not Path(args.gbuffer).is_dir():
        raise checks.fail("--gbuffer", "a folder", repr(args.gbuffer))
    scene = override(scene, width=args.size, supersample=args.supersample)
    timings, aux = {}, ({} if args.gbuffer else None)
    # a PNG is encoded as the bands finish (its rows' levels compressed on a thread of
    # their own, beside the shading of the bands below), not after the whole frame
    # (8-bit levels from the kernel: no rounding pass on the host)
    stream, rows = None, None
    if out.suffix.lower() == ".png":
        from cltex.imageio import PngStream

        cam = scene.camera
        stream = PngStream(cam.width, cam.height or cam.width, 3)
        rows = lambda r0, r1, img: stream.add(img)   # noqa: E731
    try:
        rgb = render_scene(scene, runtime=args.device, timings=timings, aux=aux, rows=rows,
                           levels=stream is not None)
    except InputError as exc:                     # a file the scene reads: name its key
        raise at_input_key(scene, exc) from None
    t_encode = time.perf_counter()
    path = write_image(out, rgb if stream is None else stream)
    timings["encode"] = time.perf_counter() - t_encode   # what is left of it after the render
    if aux is not None:
        for name, img in gbuffer_images(aux).items():
            write_image(Path(args.gbuffer) / f"{name}.png", img)
    h, w = rgb.shape[:2]
    print(f"wrote {path} ({w}x{h}) in {time.perf_counter() - start:.2f} s")
    if args.timings:
        print("  " + ", ".join(f"{k} {v:.3f} s" for k, v in timings.items()))
    return 0


def _bake_parser(sub) -> None:
    from cltex.bake import DEFAULT_WORKERS

    p = sub.add_parser("bake", help="run a batch of texture bakes (albedo, height, normal, noise, "
                                    "envmap jobs) from a TOML file; see examples/bake.toml")
    p.add_argument("batch", help="batch .toml file")
    p.add_argument("--skip-existing", action="store_true", help="skip jobs whose outputs all exist (resume)")
    p.add_argument("--dry-run", action="store_true", help="list the jobs, write nothing")
    p.add_argument("-j", "--jobs", type=int, default=None, help=f"worker threads (default: {DEFAULT_WORKERS})")
    p.add_argument("--no-progress", action="store_true", help="no progress bar / per-job lines")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="print only errors (failed jobs, on stderr): no per-job lines, no summary")
    _allow_path_flag(p, "the batch")
    flag = p.add_argument
    flag("--skip-up-to-date", action="store_true", help="skip jobs whose manifests match their "
         "spec, cltex version and kernels; write manifests beside the outputs")
    flag("--retries", type=int, default=0, metavar="K",
         help="run a job failed for a transient reason (OSError, a lost device) up to K more times")
    flag("--fsync", action="store_true", help="fsync each file and its folder (power-loss safe)")
    where = p.add_mutually_exclusive_group().add_argument
    where("--cluster", metavar="local:N", help="run on a Dask cluster of N processes here")
    where("--scheduler", metavar="ADDRESS", help="run on a Dask cluster (tcp://host:8786)")
    where("--scheduler-file", metavar="FILE", help="... whose scheduler file is FILE")
    flag("--path-map", action="append", default=[], metavar="FROM=TO",
         help="on a cluster: the workers see this machine's folder FROM as TO (repeatable)")
    p.set_defaults(func=cmd_bake)


def _worker_parser(sub) -> None:
    p = sub.add_parser("worker", help="a Dask worker for `cltex bake --scheduler`, one per device")
    p.add_argument("scheduler", help="the scheduler's address, tcp://host:8786")
    p.add_argument("--device", default=argparse.SUPPRESS, help="its OpenCL device (as cltex --device)")
    p.add_argument("--resources", action="append", default=[], metavar="NAME=N",
                   help="resources this worker offers to jobs that ask for them (GPU=1)")
    p.add_argument("--nthreads", type=int, default=1, help="jobs at once (default 1)")
    p.add_argument("--name", default=None, help="the worker's name (default: its address)")
    p.set_defaults(func=cmd_worker)


def cmd_worker(args) -> int:
    from cltex.bake_cluster import serve_worker

    return serve_worker(args.scheduler, device=args.device, resources=args.resources,
                        nthreads=args.nthreads, name=args.name)


def cmd_bake(args) -> int:
    import os

    from cltex.bake import BatchInterrupted, run_batch

    if args.fsync:
        os.environ["CLTEX_FSYNC"] = "1"           # read by every write, here and on workers
    try:
        report = run_batch(args.batch, skip_existing=args.skip_existing, dry_run=args.dry_run,
                           jobs=args.jobs, progress=not (args.no_progress or args.quiet),
                           runtime=args.device, allow=tuple(args.allow_path),
                           skip_up_to_date=args.skip_up_to_date, retries=args.retries,
                           cluster=args.cluster or args.scheduler,
                           scheduler_file=args.scheduler_file, path_map=tuple(args.path_map))
    except BatchInterrupted as exc:
        print(f"cltex: interrupted\n{exc.report.format()}", file=sys.stderr)
        raise
    if args.quiet and not args.dry_run:
        for line in report.failure_lines():
            print(f"cltex: error: {line}", file=sys.stderr)
    else:
        print(report.format())
    return report.exit_code


def _study_parser(sub) -> None:
    from cltex.study import ALL

    p = sub.add_parser("study", help="time every variant of each technique, measure its error against "
                                     "a float64 reference, write CSVs and error-against-time charts")
    p.add_argument("-o", "--output", default="study", help="output folder (created if needed)")
    p.add_argument("--quick", action="store_true", help="smaller work: the whole study in under a minute")
    p.add_argument("--only", nargs="+", default=None, metavar="NAME",
                   help=f"techniques and stability maps to run ({', '.join(ALL)})")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_study)


def cmd_study(args) -> int:
    from cltex.study import run_study

    start = time.perf_counter()
    paths = run_study(args.output, quick=args.quick, techniques=args.only,
                      progress=not args.no_progress, runtime=args.device)
    print(f"wrote {len(paths)} files to {args.output}/ in {time.perf_counter() - start:.1f} s")
    return 0


def cmd_devices(args) -> int:
    from cltex.runtime import Runtime, list_devices

    chosen = Runtime(args.device).device
    for info in list_devices():
        mark = "*" if info.name == chosen.name.strip() and info.platform == chosen.platform.name.strip() else " "
        print(f"{mark} {info}")
    print("(* = the device cltex uses; choose with --device or CLTEX_DEVICE)")
    return 0


# The subcommands whose arguments need their module's defaults (imported when built)
_SUBCOMMANDS = {"noise": _noise_parser, "bump": _bump_parser, "normalmap": _normalmap_parser,
                "envmap": _envmap_parser, "render": _render_parser, "bake": _bake_parser,
                "worker": _worker_parser, "study": _study_parser}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole parser; with ``command`` (a subcommand's name) only that subcommand gets
    its arguments, the others are listed by name: building one imports its module for the
    defaults (noise, bump, bake, study: about 0.1 s of start-up together), which a command
    line naming another never needs. ``main`` passes the command its argv names."""
    import cltex

    parser = argparse.ArgumentParser(prog="cltex", description="OpenCL texturing engine: noise, bump and environment mapping",
                                     epilog=EXIT_STATUSES,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"cltex {cltex.__version__}")
    parser.add_argument("--device", default=None,
                        help="OpenCL device: 'platform:device' index, or part of a device or platform name "
                             "(default: $CLTEX_DEVICE, $PYOPENCL_CTX, then the first CPU device)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    dev = sub.add_parser("devices", help="list OpenCL platforms and devices")
    dev.set_defaults(func=cmd_devices)
    for name, build in _SUBCOMMANDS.items():
        if command is None or command == name:
            build(sub)
        else:
            sub.add_parser(name)
    return parser


def _command_word(argv) -> str | None:
    """The subcommand ``argv`` names when nothing before it but ``--device X`` can change
    what argparse does (no help, version, abbreviated or unknown option), else None."""
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--device":
            i += 2
        elif arg.startswith("--device="):
            i += 1
        elif arg.startswith("-"):
            return None
        else:
            return arg if arg in _SUBCOMMANDS else None
    return None


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is (as Ctrl-C is), so that it cleans up alike."""


def _terminate(signum, frame):
    raise Terminated()


def _interrupt_status(exc: BaseException) -> int:
    terminated = isinstance(exc, Terminated) or isinstance(exc.__cause__, Terminated)
    return 128 + (signal.SIGTERM if terminated else signal.SIGINT)


def main(argv=None) -> int:
    from cltex.errors import CltexError

    parser = build_parser(_command_word(sys.argv[1:] if argv is None else argv))
    args = parser.parse_args(argv)
    old_term = None
    if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:   # an ignored SIGTERM stays so
        try:
            old_term = signal.signal(signal.SIGTERM, _terminate)
        except ValueError:                        # not the main thread: leave signals alone
            pass
    try:
        return args.func(args)
    except CltexError as exc:
        print(f"cltex: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:                        # the system's: no space, permission, ...
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"cltex: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        if not hasattr(exc, "report"):            # bake printed its report already
            print("cltex: interrupted", file=sys.stderr)
        return _interrupt_status(exc)
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        _drain_queues()


def run() -> None:
    """The console script ``cltex``: ``main`` in a process tuned for one job (``_tune_malloc``,
    a 2 ms GIL switch interval), which exits without the interpreter's teardown (``_exit``). A Dask worker (``cltex
    worker``), which runs job after job for as long as it lives, keeps malloc's defaults
    (freed memory goes back to the system) and exits the usual way."""
    if _command_word(sys.argv[1:]) == "worker":
        sys.exit(main())
    _tune_malloc()
    gc.freeze()                       # what the imports made is never garbage: not scanned
    # a job's threads hand the GIL on every 2 ms, not 5: a NumPy thread waiting behind the
    # main thread's Python (imports, launches) gets it back sooner (render 0.967x, 20
    # paired rounds)
    sys.setswitchinterval(0.002)
    _exit(main())


def _tune_malloc() -> None:
    """glibc's malloc gives back and re-maps every freed block of >= 128 kB to 32 MB, so
    each pass's NumPy arrays and OpenCL buffers fault fresh zeroed pages (~90k page
    faults, ~0.25 s of system CPU a 1024^2 render); a one-job process keeps them for
    reuse: blocks below 32 MB from the heap, freed memory kept, one arena for all threads.
    Peak memory is what the job needs at once, as before. Elsewhere (not glibc): nothing."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return
    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD, M_ARENA_MAX = -1, -3, -8
    for option, value in ((M_MMAP_THRESHOLD, 32 << 20), (M_TRIM_THRESHOLD, 1 << 30),
                          (M_ARENA_MAX, 1)):
        mallopt(option, value)


def _exit(status: int) -> None:
    """Exit with ``status`` as ``sys.exit`` would, but where no other thread would be
    joined, without tearing the interpreter down (freeing every module's objects and
    the OpenCL context: ~40 ms a command): the queues are drained (``main``), the exit
    handlers run and the standard streams flushed first."""
    import threading

    others = [t for t in threading.enumerate()
              if t is not threading.main_thread() and not t.daemon]
    if others:
        sys.exit(status)
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):            # a closed pipe: nothing more to say
            if status == 0:
                status = 1
    os._exit(status)


def _drain_queues() -> None:
    """Before the process exits: no kernel may still be writing into host arrays the
    interpreter is about to free (an interrupt or error between a launch and its read-back;
    ``cltex.runtime.finish_all``). Only where cltex's runtime was loaded at all."""
    rt = sys.modules.get("cltex.runtime")
    if rt is not None:
        rt.finish_all()


if __name__ == "__main__":
    run()
