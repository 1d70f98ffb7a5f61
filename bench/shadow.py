"""Issue 15's shadow study: the shadow maps against the float64 ray-cast reference.

Every figure renders the default scene (two spheres on a 120 x 120 floor) with one
directional light of the default light's azimuth (``environment.sun = "off"``: the sky's
extracted sun, a second shadow-casting light since the IBL merge, is left in the sky), through ``cltex.render.render_scene``
with ``aux``: ``aux["shadow"][..., 0]`` is the map's visibility per pixel, compared with
``cltex.shadow_reference`` at the G-buffer's positions (``aux["gbuffer"].position``).
Receivers: the pixels that show an object facing the light (G-buffer normal . L > 0: a
pixel turned away gets no light, whatever its shadow says). Wrong pixels: the map's lit (>= 0.5) differs
from the reference's, outside the penumbra band (``penumbra_band``, ``--band`` pixels
round the reference's boundaries).

1. docs/study_shadow.png: wrong receiver pixels (%) and penumbra error (mean |map - area
   reference| over the band of the soft reference, for a sun of ``--light-size``
   degrees) against render time, per filter x map size, with the Pareto fronts.
   Time: the whole ``render_scene`` call from the scene, a fresh ``prepare_meshes`` each
   call (kernels built, a warm-up call first), median of ``--repeat``; the map's own
   build where render_scene's ``timings`` reports it (``timings["shadows"]``).
2. docs/study_shadow_stability.png: acne (receiver pixels lit in the reference that the
   map shadows, % of the lit ones outside a 1 px band) and peter-panning (floor pixels
   within ``CONTACT`` sphere radii of a contact point, shadowed in the reference and lit
   by the map, % of those) over bias parameter (the other two 0) x light elevation,
   2 degrees to overhead; and the defaults at each elevation.
3. docs/study_shadow_aliasing.png: wrong pixels against map size at grazing light.
4. docs/study_shadow_views.png: reference, map and their disagreement, default light and
   grazing light, to look at.

0. the reference's own speed (points/s), first call and repeated; render_scene's first
   call after import (a fresh process per run) with shadows off and the default PCF.

    python bench/shadow.py [--quick] [--width 512] [--out docs] [--json rows.json]
                           [--only reference one_off pareto stability aliasing]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from cltex import render, scene as S
from cltex.shade import Light
from cltex.shadow_reference import (area_visibility, disagreement, light_rays, penumbra_band,
                                    ray_visibility)
from cltex.study_charts import figure
from cltex.study_results import pareto_front

DEFAULT = S.LightSpec().vector
AZIMUTH = math.atan2(DEFAULT[1], DEFAULT[0])
ELEVATION = math.degrees(math.atan2(DEFAULT[2], math.hypot(DEFAULT[0], DEFAULT[1])))
FILTERS = ("hard", "pcf", "pcss")
CONTACT = 1.5       # "near the contact": floor within 1.5 sphere radii of a contact point


def light_vector(elevation_deg: float) -> tuple:
    e = math.radians(elevation_deg)
    return (math.cos(e) * math.cos(AZIMUTH), math.cos(e) * math.sin(AZIMUTH), math.sin(e))


POINT_LIGHT = (0.3, -1.2, 2.6)      # the point-light study's light: above, between the spheres


def shadow_scene(width: int, elevation: float | None = None, point=None, **shadow) -> S.Scene:
    """The default scene at width x width with its one light at ``elevation`` degrees
    (None: the default light) and ``shadow`` settings (``cltex.scene.ShadowSpec``), and
    ``environment.sun = "off"``."""
    base = S.default_scene()
    cam = dataclasses.replace(base.camera, width=width, height=width)
    # the sky's extracted sun (a second light, casting a map of its own) off: the study
    # varies the scene light's map alone; its sky light stays (IBL)
    base = dataclasses.replace(base, environment=dataclasses.replace(base.environment, sun="off"))
    light = S.LightSpec()
    if elevation is not None:
        light = dataclasses.replace(light, vector=light_vector(elevation))
    if point is not None:                  # a point light at ``point`` (its cube map)
        light = dataclasses.replace(light, kind="point", vector=tuple(point), color=(6.0, 6.0, 6.0))
    if shadow:
        light = dataclasses.replace(light, shadow=dataclasses.replace(S.ShadowSpec(), **shadow))
    return dataclasses.replace(base, camera=cam, lights=(light,))


def render_map(scene: S.Scene):
    """(visibility (H, W) float, seconds of the render_scene call, its timings dict, aux)."""
    prep = render.prepare_meshes(scene)
    aux, timings = {}, {}
    t0 = time.perf_counter()
    render.render_scene(scene, prepared=prep, aux=aux, timings=timings)
    dt = time.perf_counter() - t0
    # the maps' sizes (texels), main view's and mirror captures', from the prepared cache
    timings["map_sizes"] = sorted({(m.width, m.height) for k, v in prep.cache.items()
                                   if isinstance(k, tuple) and k and k[0] == "shadows"
                                   for m in v if m is not None})
    return np.asarray(aux["shadow"][..., 0], np.float64), dt, timings, aux


@dataclasses.dataclass
class View:
    """The reference of one light over one camera view."""

    hard: np.ndarray          # (H, W) bool, ray_visibility (False off the objects)
    receivers: np.ndarray     # (H, W) bool: objects facing the light
    objects: np.ndarray       # (H, W) bool: every pixel that shows an object
    floor: np.ndarray         # (H, W) bool
    contact: np.ndarray       # (H, W) bool: floor within a sphere radius of a contact point
    band: np.ndarray          # (H, W) bool, penumbra_band(hard, --band)
    band1: np.ndarray         # (H, W) bool, penumbra_band(hard, 1)
    position: np.ndarray      # (H, W, 3) float64
    seconds: float            # ray_visibility's
    soft: np.ndarray | None = None
    soft_seconds: float = 0.0


def reference_view(scene: S.Scene, aux: dict, band_px: float) -> View:
    prep = render.prepare_meshes(scene)
    mesh = render.scene_mesh(prep).mesh
    gb = aux["gbuffer"]
    objects = np.asarray(gb.mask) > 0.5
    pos = np.asarray(gb.position, np.float64)
    l = scene.lights[0]
    light = Light(l.kind, l.vector, l.color)
    t0 = time.perf_counter()
    hard = np.zeros(objects.shape, bool)
    hard[objects] = ray_visibility(mesh.vertices, mesh.faces, pos[objects], light)
    dt = time.perf_counter() - t0
    D = np.zeros(pos.shape)
    D[objects] = light_rays(pos[objects], light)[0]
    rec = objects & (np.einsum("hwc,hwc->hw", np.asarray(gb.normal, np.float64), D) > 0)
    obj = np.asarray(aux["object"])
    floor_ids = [i for i, o in enumerate(scene.objects) if o.mesh == "plane"]
    floor = rec & np.isin(obj, floor_ids)
    contact = np.zeros(rec.shape, bool)
    for i, o in enumerate(scene.objects):
        if o.mesh in ("sphere", "icosphere"):
            m = prep.meshes[i]
            low = m.vertices[np.argmin(m.vertices[:, 2])]
            radius = float(np.max(m.vertices[:, 0]) - np.min(m.vertices[:, 0])) / 2
            contact |= floor & (np.linalg.norm(pos - low, axis=-1) < CONTACT * radius)
    return View(hard, rec, objects, floor, contact, penumbra_band(hard, band_px, rec),
                penumbra_band(hard, 1.0, rec), pos, dt)


def soft_reference(view: View, scene: S.Scene, size_deg: float, samples: int) -> None:
    prep = render.prepare_meshes(scene)
    mesh = render.scene_mesh(prep).mesh
    l = scene.lights[0]
    t0 = time.perf_counter()
    soft = np.zeros(view.objects.shape)
    soft[view.objects] = area_visibility(mesh.vertices, mesh.faces, view.position[view.objects],
                                           Light(l.kind, l.vector, l.color), size_deg, samples)
    view.soft, view.soft_seconds = soft, time.perf_counter() - t0


def penumbra_error(vis: np.ndarray, view: View) -> float:
    """Mean |map - soft reference| over the receivers within 2 px of the soft
    reference's penumbra (its partial pixels and lit / shadowed edges)."""
    band = penumbra_band(view.soft, 2.0, view.receivers)
    return float(np.abs(vis - view.soft)[band].mean()) if band.any() else 0.0


# --- 0. the reference's own speed -------------------------------------------------------

def reference_speed(args, rows: list) -> None:
    """ray_visibility and area_visibility on the default scene's receivers at --width:
    host arrays in, host arrays out (the hierarchy is built inside every call); the first
    call in this process, then the median of --repeat more."""
    sc = shadow_scene(args.width)
    aux: dict = {}
    render.render_scene(sc, aux=aux)
    prep = render.prepare_meshes(sc)
    mesh = render.scene_mesh(prep).mesh
    rec = np.asarray(aux["gbuffer"].mask) > 0.5
    pts = np.asarray(aux["gbuffer"].position)[rec]
    l = sc.lights[0]
    light = Light(l.kind, l.vector, l.color)
    for name, call, reps in (
            ("ray_visibility", lambda: ray_visibility(mesh.vertices, mesh.faces, pts, light), args.repeat),
            (f"area_visibility x{args.samples}", lambda: area_visibility(
                mesh.vertices, mesh.faces, pts, light, args.light_size, args.samples), 1)):
        t0 = time.perf_counter()
        call()
        first = time.perf_counter() - t0
        again = []
        for _ in range(reps):
            t0 = time.perf_counter()
            call()
            again.append(time.perf_counter() - t0)
        rep = statistics.median(again)
        rows.append(dict(study="reference", call=name, points=len(pts), triangles=len(mesh.faces),
                         first_s=first, repeated_s=rep, points_per_s=len(pts) / rep))
        print(f"{name}: {len(pts)} points, {len(mesh.faces)} triangles: first call {first:.2f} s, "
              f"repeated {rep:.2f} s (median of {reps}): {len(pts) / rep:.3g} points/s", flush=True)


_ONE_OFF = """
import dataclasses, sys, time
from cltex import render, scene as S
base = S.default_scene()
light = dataclasses.replace(S.LightSpec(), shadow=dataclasses.replace(S.ShadowSpec(), filter=sys.argv[1]))
sc = dataclasses.replace(base, camera=dataclasses.replace(base.camera, width=int(sys.argv[2]),
                         height=int(sys.argv[2])), lights=(light,),
                         environment=dataclasses.replace(base.environment, sun="off"))
t0 = time.perf_counter()
render.render_scene(sc)
print(time.perf_counter() - t0)
"""


def one_off(args, rows: list) -> None:
    """render_scene's first call after import, in a fresh process per run (the kernel
    binaries cached on disk from earlier runs, as on a user's second day), shadows off
    and the default PCF, alternated, ``--repeat`` runs each."""
    import subprocess

    got = {"off": [], "pcf": []}
    for _ in range(args.repeat):
        for flt in got:
            out = subprocess.run([sys.executable, "-c", _ONE_OFF, flt, str(args.width)],
                                 capture_output=True, text=True, check=True)
            got[flt].append(float(out.stdout.split()[-1]))
    for flt, ts in got.items():
        rows.append(dict(study="one_off", filter=flt, first_call_s=statistics.median(ts), runs=ts))
        print(f"one-off render_scene {args.width}^2, shadows {flt}: first call after import "
              f"{statistics.median(ts):.2f} s (median of {len(ts)}: {', '.join(f'{t:.2f}' for t in ts)})",
              flush=True)


# --- 1. error against time ------------------------------------------------------------

def pareto_study(args, rows: list) -> View:
    """Errors per variant once (renders are deterministic), then the timings round-robin:
    ``--repeat`` rounds, each timing every variant once (so the shared machine's load
    falls on all of them alike), after one warm-up round; the median per variant."""
    sizes = (256, 1024, 4096) if args.quick else (256, 512, 1024, 2048, 4096)
    off = shadow_scene(args.width, filter="off")
    _, _, _, aux = render_map(off)
    view = reference_view(off, aux, args.band)
    soft_reference(view, off, args.light_size, args.samples)
    n = view.objects.sum()
    print(f"reference: {n} object pixels ({view.receivers.sum()} facing the light), ray_visibility "
          f"{view.seconds:.2f} s ({n / view.seconds:.3g} points/s), area_visibility x{args.samples} "
          f"{view.soft_seconds:.2f} s ({n / view.soft_seconds:.3g} points/s)", flush=True)
    variants = [("off", 0, off)]
    for flt in FILTERS:
        for size in (0,) + sizes:            # 0: sized by the scene (the default)
            extra = {"light_size": args.light_size} if flt == "pcss" else {}
            variants.append((flt, size, shadow_scene(args.width, filter=flt, size=size, **extra)))
    times = {k: [] for k in range(len(variants))}
    shadow_s = {k: [] for k in range(len(variants))}
    for r in range(args.repeat + 1):
        for k, (_, _, sc) in enumerate(variants):
            _, t, timings, _ = render_map(sc)
            if r:                                   # round 0 is the warm-up
                times[k].append(t)
                shadow_s[k].append(timings.get("shadows"))
    for k, (flt, size, sc) in enumerate(variants):
        t = statistics.median(times[k])
        ts = shadow_s[k]
        t_shadow = statistics.median(ts) if all(x is not None for x in ts) else None
        row = dict(study="pareto", filter=flt, size=size, time_s=t, shadow_s=t_shadow,
                   times=times[k])
        if flt == "off":
            row.update(ref_points=int(n), ray_s=view.seconds, area_s=view.soft_seconds)
            print(f"off: render {t:.3f} s", flush=True)
        else:
            vis, _, timings, _ = render_map(sc)
            row["map_sizes"] = timings["map_sizes"]
            d = disagreement(vis, view.hard, view.receivers, view.band)
            a = disagreement(vis, view.hard, view.receivers, None)
            pe = penumbra_error(vis, view)
            row.update(wrong_frac=d["wrong_frac"], wrong=d["wrong"], acne=d["acne"], leak=d["leak"],
                       wrong_all_frac=a["wrong_frac"], wrong_all=a["wrong"], penumbra_error=pe)
            print(f"{flt:5s} {size or 'auto':>5}: maps {timings['map_sizes']}, render {t:.3f} s"
                  + (f" (maps' build {t_shadow:.3f} s)" if t_shadow is not None else "")
                  + f", wrong outside the band {d['wrong']} ({d['acne']} acne, {d['leak']} leak)"
                  f", wrong with it {100 * a['wrong_frac']:.3f}%, penumbra error {pe:.4f}", flush=True)
        rows.append(row)
    return view


FLOOR_PCT = 1e-4    # charts on a log axis draw 0% here


def pareto_chart(path: Path, rows: list, args) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 5.8), dpi=100)
    axes = fig.subplots(1, 2)
    data = [r for r in rows if r["study"] == "pareto" and r["filter"] != "off"]
    t_off = next(r["time_s"] for r in rows if r["study"] == "pareto" and r["filter"] == "off")
    outside = max(r["wrong"] for r in data)
    for ax, key, label in ((axes[0], "wrong_all_frac", "wrong receiver pixels, band included (%)"),
                           (axes[1], "penumbra_error", f"penumbra error vs a {args.light_size:g} deg sun "
                                                       "(mean |v - v_ref| over its band)")):
        scale = 100.0 if key == "wrong_all_frac" else 1.0
        for flt, marker in zip(FILTERS, "os^"):
            sel = [r for r in data if r["filter"] == flt and r["size"]]
            line, = ax.plot([r["time_s"] for r in sel], [max(scale * r[key], FLOOR_PCT) for r in sel],
                            marker=marker, label=flt)
            auto = [r for r in data if r["filter"] == flt and not r["size"]]
            ax.plot([r["time_s"] for r in auto], [max(scale * r[key], FLOOR_PCT) for r in auto],
                    marker="*", ms=14, ls="none", color=line.get_color(), mec="k",
                    label=f"{flt}, sized by the scene (default)")
            for r in sel + auto:
                size = r["size"] or "auto " + "/".join(str(max(s)) for s in r["map_sizes"])
                ax.annotate(str(size), (r["time_s"], max(scale * r[key], FLOOR_PCT)), fontsize=7,
                            xytext=(3, 3), textcoords="offset points")
        t = np.array([r["time_s"] for r in data])
        e = np.array([max(scale * r[key], FLOOR_PCT) for r in data])
        front = pareto_front(t, e)
        ax.step(t[front], e[front], where="post", color="k", lw=1, ls="--", label="Pareto front")
        ax.axvline(t_off, color="grey", lw=0.8, ls=":", label=f"shadows off ({t_off:.2f} s)")
        ax.set_xlabel("render_scene, whole call from the scene, repeated (median, s)")
        ax.set_ylabel(label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    axes[0].set_title(f"outside the {args.band:g} px band: at most {outside} wrong pixel(s) for "
                      "every variant", fontsize=9)
    fig.suptitle(f"Shadow maps vs the float64 ray cast: default scene {args.width}^2; labels: map "
                 "size (texels a side)")
    fig.tight_layout()
    fig.savefig(path)


# --- 2. stability --------------------------------------------------------------------

def stability_study(args, rows: list) -> None:
    elevations = (2, 5, 15, 45, 90) if args.quick else (2, 3, 5, 8, 12, 20, 35, 60, 90)
    values = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)
    axes = [a for a in ("slope_bias", "normal_offset", "bias") if a in
            {f.name for f in dataclasses.fields(S.ShadowSpec)}]
    for e in elevations:
        off = shadow_scene(args.stab_width, e, filter="off")
        _, _, _, aux = render_map(off)
        view = reference_view(off, aux, 1.0)
        for flt in ("hard", "pcf"):      # the default settings, for the tests to pin
            vis, _, _, _ = render_map(shadow_scene(args.stab_width, e, filter=flt))
            d = disagreement(vis, view.hard, view.receivers, view.band)
            fl = disagreement(vis, view.hard, view.floor, view.band1)
            ct = disagreement(vis, view.hard, view.contact, None)
            rows.append(dict(study="defaults", elevation=e, filter=flt, wrong_frac=d["wrong_frac"],
                             acne=d["acne"], leak=d["leak"], floor_acne=fl["acne"],
                             floor_acne_frac=fl["acne_frac"], panning_frac=ct["leak_frac"]))
            print(f"elevation {e:4.1f} defaults {flt}: wrong {100 * d['wrong_frac']:.3f}% "
                  f"({d['acne']} acne, {d['leak']} leak), floor acne {fl['acne']}, "
                  f"contact leak {100 * ct['leak_frac']:.1f}%", flush=True)
        for axis in axes:
            for v in values:
                others = {a: 0.0 for a in axes if a != axis}
                sc = shadow_scene(args.stab_width, e, filter=args.stab_filter, size=args.stab_size,
                                  **{axis: v}, **others)
                vis, t, timings, _ = render_map(sc)
                rc = disagreement(vis, view.hard, view.receivers, view.band1)
                fl = disagreement(vis, view.hard, view.floor, view.band1)
                ct = disagreement(vis, view.hard, view.contact, None)
                rows.append(dict(study="stability", elevation=e, axis=axis, value=v,
                                 acne_frac=rc["acne_frac"], acne=rc["acne"], lit=rc["lit"],
                                 floor_acne=fl["acne"], floor_acne_frac=fl["acne_frac"],
                                 panning_frac=ct["leak_frac"], panning=ct["leak"],
                                 contact_shadowed=ct["shadowed"]))
            print(f"elevation {e:4.1f}: {axis} " + ", ".join(
                f"{r['value']}: acne {100 * r['acne_frac']:.2f}% pp {100 * r['panning_frac']:.1f}%"
                for r in rows[-len(values):]), flush=True)


def stability_chart(path: Path, rows: list, args) -> None:
    from matplotlib.figure import Figure

    data = [r for r in rows if r["study"] == "stability"]
    axes_names = list(dict.fromkeys(r["axis"] for r in data))
    elevations = sorted({r["elevation"] for r in data})
    values = sorted({r["value"] for r in data})
    fig = Figure(figsize=(5.2 * len(axes_names), 8), dpi=100)
    grid = fig.subplots(2, len(axes_names), squeeze=False)
    for j, axis in enumerate(axes_names):
        for i, (key, title) in enumerate((("acne_frac", "acne: lit receivers shadowed (%)"),
                                          ("panning_frac", "peter-panning: contact shadow lit (%)"))):
            img = np.full((len(elevations), len(values)), np.nan)
            for r in data:
                if r["axis"] == axis:
                    img[elevations.index(r["elevation"]), values.index(r["value"])] = 100 * r[key]
            ax = grid[i, j]
            im = ax.imshow(img, origin="lower", aspect="auto", cmap="magma", vmin=0,
                           vmax=max(np.nanmax(img), 1.0))
            for (a, b), val in np.ndenumerate(img):
                ax.text(b, a, f"{val:.1f}" if val < 10 else f"{val:.0f}", ha="center",
                        va="center", fontsize=7, color="w" if val < 0.6 * np.nanmax(img) else "k")
            ax.set_xticks(range(len(values)), [f"{v:g}" for v in values])
            ax.set_yticks(range(len(elevations)), [f"{e:g}" for e in elevations])
            ax.set_xlabel(f"{axis} (others 0)")
            ax.set_ylabel("light elevation (deg)")
            ax.set_title(title, fontsize=9)
            fig.colorbar(im, ax=ax, fraction=0.046)
    size = f"{args.stab_size} texels" if args.stab_size else "sized by the scene"
    fig.suptitle(f"Shadow-map stability: filter {args.stab_filter}, map {size}, "
                 f"default scene {args.stab_width}^2 against the ray cast")
    fig.tight_layout()
    fig.savefig(path)


# --- 3. aliasing ----------------------------------------------------------------------

def aliasing_study(args, rows: list) -> dict:
    sizes = (256, 1024, 4096) if args.quick else (256, 512, 1024, 2048, 4096)
    views = {}
    for e in args.grazing:
        off = shadow_scene(args.width, e, filter="off")
        _, _, _, aux = render_map(off)
        view = reference_view(off, aux, args.band)
        views[e] = view
        for flt in ("hard", "pcf"):
            for size in sizes:
                vis, t, _, _ = render_map(shadow_scene(args.width, e, filter=flt, size=size))
                d = disagreement(vis, view.hard, view.receivers, view.band)
                a = disagreement(vis, view.hard, view.receivers, None)
                rows.append(dict(study="aliasing", elevation=e, filter=flt, size=size,
                                 wrong_frac=d["wrong_frac"], acne=d["acne"], leak=d["leak"],
                                 wrong_all_frac=a["wrong_frac"], wrong_all=a["wrong"]))
                print(f"grazing {e} deg {flt} {size}: wrong {100 * d['wrong_frac']:.3f}% "
                      f"({d['acne']} acne, {d['leak']} leak) outside the band, "
                      f"{100 * a['wrong_frac']:.3f}% with it", flush=True)
    return views


def point_study(args, rows: list) -> None:
    """A point light's depth cube (POINT_LIGHT) against the ray cast: wrong receiver
    pixels outside the band and with it, per filter and face size (0: sized by the
    scene), against the render_scene call's time (median of --repeat)."""
    off = shadow_scene(args.width, point=POINT_LIGHT, filter="off")
    _, _, _, aux = render_map(off)
    view = reference_view(off, aux, args.band)
    for flt in ("hard", "pcf", "pcss"):
        for size in (0, 128, 256, 512, 1024):
            sc = shadow_scene(args.width, point=POINT_LIGHT, filter=flt, size=size)
            times = []
            for _ in range(max(args.repeat // 2, 1)):
                vis, t, tm, _ = render_map(sc)
                times.append(t)
            d = disagreement(vis, view.hard, view.receivers, view.band)
            a = disagreement(vis, view.hard, view.receivers, None)
            rows.append(dict(study="point", filter=flt, size=size, seconds=float(np.median(times)),
                             maps=tm["map_sizes"], wrong=d["wrong"], wrong_frac=d["wrong_frac"],
                             wrong_all_frac=a["wrong_frac"], receivers=int(view.receivers.sum())))
            print(f"point {flt} {size or 'auto'} {tm['map_sizes']}: wrong {d['wrong']} "
                  f"({100 * d['wrong_frac']:.3f}%) outside the band, {100 * a['wrong_frac']:.3f}% "
                  f"with it, {np.median(times):.3f} s", flush=True)


def point_chart(path: Path, rows: list, args) -> None:
    fig, ax = figure(7, 5)
    data = [r for r in rows if r["study"] == "point"]
    for flt, mk in (("hard", "o"), ("pcf", "s"), ("pcss", "^")):
        rs = sorted([r for r in data if r["filter"] == flt], key=lambda r: r["seconds"])
        ax.plot([r["seconds"] for r in rs], [100 * r["wrong_all_frac"] for r in rs], mk + "-",
                label=f"{flt} (band included)")
        for r in rs:
            ax.annotate(str(r["size"] or "auto"), (r["seconds"], 100 * r["wrong_all_frac"]),
                        fontsize=7, xytext=(3, 3), textcoords="offset points")
    worst = max((r["wrong"] for r in data), default=0)
    ax.set_title(f"point light {POINT_LIGHT}: depth cube vs the float64 ray cast, {args.width}^2\n"
                 f"outside the {args.band:g} px band: at most {worst} wrong pixel(s) for every variant",
                 fontsize=9)
    ax.set_xlabel("render_scene, whole call from the scene, repeated (median, s)")
    ax.set_ylabel("wrong receiver pixels, band included (%)")
    ax.set_xscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def aliasing_chart(path: Path, rows: list, args) -> None:
    fig, ax = figure(7, 5)
    data = [r for r in rows if r["study"] == "aliasing"]
    from matplotlib import rcParams
    colours = rcParams["axes.prop_cycle"].by_key()["color"]
    k = 0
    for e in args.grazing:
        for flt, marker in (("hard", "o"), ("pcf", "s")):
            sel = [r for r in data if r["elevation"] == e and r["filter"] == flt]
            c = colours[k % len(colours)]
            k += 1
            ax.plot([r["size"] for r in sel], [max(100 * r["wrong_frac"], FLOOR_PCT) for r in sel],
                    ls="-", marker=marker, color=c, label=f"{flt}, {e:g} deg: outside the band")
            ax.plot([r["size"] for r in sel], [max(100 * r["wrong_all_frac"], FLOOR_PCT) for r in sel], ls="--",
                    marker=marker, color=c, mfc="none", label=f"{flt}, {e:g} deg: all receivers")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("shadow map size (texels per side)")
    ax.set_ylabel(f"wrong receiver pixels (%): outside a {args.band} px band / all")
    ax.set_title(f"Aliasing at grazing light, default scene {args.width}^2 (0 drawn at {FLOOR_PCT:g}%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def views_chart(path: Path, panels: list) -> None:
    """Rows of (title, View, map visibility): the reference, the map (spheres drawn at
    70% so that they stand out from the floor; objects turned from the light dark grey),
    their disagreement over the receivers (red: acne, blue: leak, mid grey: band)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4 * len(panels)), dpi=100)
    grid = fig.subplots(len(panels), 3, squeeze=False)
    for k, (title, v, vis) in enumerate(panels):
        rec, band, ref = v.receivers, v.band, v.hard
        tint = np.where(v.floor, 1.0, 0.7) * rec + 0.25 * (v.objects & ~rec)
        diff = np.where(rec, 0.85, 0.0) + 0.25 * (v.objects & ~rec)
        diff = np.repeat(diff[..., None], 3, -1)
        diff[band & rec] = 0.6
        diff[rec & ~band & ref & (vis < 0.5)] = (1, 0, 0)
        diff[rec & ~band & ~ref & (vis >= 0.5)] = (0, 0.3, 1)
        for ax, img, name in zip(grid[k], (np.where(rec, ref * tint, tint), np.where(rec, vis * tint, tint), diff),
                                 ("ray-cast reference", "shadow map", "red acne / blue leak / grey band")):
            ax.imshow(img, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
            ax.set_title(f"{title}: {name}", fontsize=9)
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--width", type=int, default=512)
    ap.add_argument("--band", type=float, default=2.0, help="penumbra band radius (pixels)")
    ap.add_argument("--light-size", type=float, default=2.0, help="pcss sun diameter (degrees)")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--stab-width", type=int, default=256)
    ap.add_argument("--stab-size", type=int, default=0, help="map size (0: the default)")
    ap.add_argument("--stab-filter", default="hard")
    ap.add_argument("--grazing", type=float, nargs="+", default=[2.0, 5.0])
    ap.add_argument("--only", choices=("reference", "one_off", "pareto", "stability", "aliasing",
                                       "point"),
                    nargs="+", default=["reference", "one_off", "pareto", "stability", "aliasing",
                                        "point"])
    ap.add_argument("--out", default="docs")
    ap.add_argument("--json", default="", help="also write every row here")
    args = ap.parse_args(argv)
    out = Path(args.out)
    rows: list = []
    panels = []
    if "reference" in args.only:
        reference_speed(args, rows)
    if "one_off" in args.only:
        one_off(args, rows)
    if "pareto" in args.only:
        view = pareto_study(args, rows)
        pareto_chart(out / "study_shadow.png", rows, args)
        vis, _, _, _ = render_map(shadow_scene(args.width))
        panels.append((f"default light ({ELEVATION:.0f} deg), defaults", view, vis))
    if "stability" in args.only:
        stability_study(args, rows)
        stability_chart(out / "study_shadow_stability.png", rows, args)
    if "aliasing" in args.only:
        views = aliasing_study(args, rows)
        aliasing_chart(out / "study_shadow_aliasing.png", rows, args)
        e = args.grazing[0]
        vis, _, _, _ = render_map(shadow_scene(args.width, e))
        v = views[e]
        panels.append((f"grazing ({e:g} deg), defaults", v, vis))
    if "point" in args.only:
        point_study(args, rows)
        point_chart(out / "study_shadow_point.png", rows, args)
    if panels:
        views_chart(out / "study_shadow_views.png", panels)
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
