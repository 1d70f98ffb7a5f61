"""What shadows and image-based lighting cost a render: the default scene's render_scene
call (host to host: from the Scene, a fresh prepare each call, kernels already built,
repeated; the median of interleaved rounds) with each part switched off by its scene key.

    python bench/render_light.py [--size 1024] [--rounds 5]

Prints a markdown table (bench/RESULTS_render.md has the dated figures). Whole-process
figures against Blender for the same lit scene: bench/peers/blender_lit_scene.py.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

from cltex import render
from cltex.scene import LightSpec, ShadowSpec, default_scene


def variants(size: int) -> dict:
    sc = default_scene()
    sc = replace(sc, camera=replace(sc.camera, width=size))
    env = sc.environment
    off = ShadowSpec(filter="off")
    return {
        "shadows + IBL (default)": sc,
        "IBL, no shadows": replace(sc, environment=replace(env, sun_shadow=off)),
        "shadows, no IBL": replace(sc, environment=replace(env, lighting="none")),
        "neither (sun extracted)": replace(sc, environment=replace(env, lighting="none", sun_shadow=off)),
        "as before issue 15 (fixed light)": replace(
            sc, environment=replace(env, lighting="none", sun="off"),
            lights=(LightSpec(shadow=off),)),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    vs = variants(args.size)
    for v in vs.values():
        render.render_scene(v)                      # builds and warms every program
    times = {k: [] for k in vs}
    parts = {k: {} for k in vs}
    for _ in range(args.rounds):
        for k, v in vs.items():
            tm = {}
            t = time.perf_counter()
            render.render_scene(v, timings=tm)
            times[k].append(time.perf_counter() - t)
            for name, sec in tm.items():
                parts[k].setdefault(name, []).append(sec)
    base = statistics.median(times["as before issue 15 (fixed light)"])
    print(f"render_scene, default scene {args.size}^2, median of {args.rounds} interleaved rounds\n")
    print("| variant | s | x before | shadows s | lighting s |")
    print("|---|---:|---:|---:|---:|")
    for k in vs:
        m = statistics.median(times[k])
        sh = statistics.median(parts[k].get("shadows", [0.0]))
        li = statistics.median(parts[k].get("lighting", [0.0]))
        print(f"| {k} | {m:.3f} | {m / base:.2f} | {sh:.3f} | {li:.3f} |")


if __name__ == "__main__":
    main()
