"""Blender (bpy) side of the high-to-low bake benchmark: the maps of a high-poly mesh baked
onto a low-poly mesh's uv layout ("Selected to Active"), Cycles on the CPU, as cltex's
``high = ...`` bake jobs do (examples/highpoly.toml).

    /work/bpy-venv/bin/python bench/peers/blender_highpoly.py
        [--high examples/meshes/sphere_high.ply] [--low examples/meshes/sphere_low.obj]
        [--bakes tangent,object,ao] [--size 2048x2048] [--extrusion 0.06]
        [--max-ray-distance 0.12] [--ao-samples 16] [--ao-distance 10] [--samples 1]
        [--threads 2] [--margin 16] [--margin-type EXTEND|ADJACENT_FACES] [--repeat N]
        [--out DIR] [--tag SUFFIX] [--json FILE] [--no-save] [--float] [--check]

The meshes come from ``python examples/make_highpoly.py`` (a 204 160-triangle displaced
sphere with exact vertex normals, a 2 208-triangle uv sphere with uvs and smooth normals).

Import: ``bpy.ops.wm.obj_import`` (.obj) or ``bpy.ops.wm.ply_import`` (.ply, unmerged)
with forward_axis=Y, up_axis=Z, so Blender's coordinates are the file's (object matrix =
identity; object space = world space = file space). The OBJ importer's default (forward
-Z, up Y) leaves the vertex data as in the file too but puts a 90-degree rotation about X
on the object, so *world* space would differ from the file's; the PLY importer's default
is already Y/Z. Both keep the files' normals (OBJ ``vn``, PLY ``nx ny nz``) as custom
split normals, every face smooth (``--check`` measures the largest angle between
Blender's corner normals and the file's), and the low mesh's ``vt`` as the uv layer
"UVMap". Imported materials are replaced: the
high mesh gets none, the low mesh one per bake holding the target image (active node).

Bakes (``bpy.ops.object.bake`` with use_selected_to_active, the high mesh selected, the low
one active, cage_extrusion = --extrusion, max_ray_distance = --max-ray-distance (0 =
unlimited), no cage object):

  tangent  NORMAL, normal_space TANGENT, +X +Y +Z (OpenGL green, as cltex): the low mesh's
           MikkTSpace frame of its imported normals and uvs.
  object   NORMAL, normal_space OBJECT, +X +Y +Z.
  ao       AO, --ao-samples samples (one occlusion ray each, cosine-distributed), the
           world's AO distance --ao-distance (10 by default: unlimited for this unit
           scene).

The normal bakes use --samples (1: Cycles' bake kernel takes sample 0 at the texel centre,
no jitter, and a NORMAL pass traces no light, so one sample is the exact texel-centre
value). Each map is a WxH byte image, Non-Color, margin --margin of --margin-type, saved
as 8-bit PNG ``blender_hp_<bake><tag>.png`` in --out unless --no-save. --float bakes
into float images instead and writes ``blender_hp_<bake><tag>.npy`` ((H, W, 4) float32,
row 0 on top as in the PNG; the map's values, 0.5 n + 0.5 for normals): for comparisons
finer than 8 bits.

Printed/written: one JSON object (line prefixed ``BENCH``) with t_import (import bpy),
t_setup (factory settings, both OBJ imports, materials; t_obj the imports alone), per bake
the list of bake-call seconds (bpy.ops.object.bake alone) and the save seconds, t_total
(from this script's first line; the interpreter's start is not in it: time the whole
process from outside, as bench/highpoly_pair.py does).
"""

import time

T0 = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BAKES = {"tangent": ("NORMAL", "TANGENT"), "object": ("NORMAL", "OBJECT"), "ao": ("AO", None)}


def parse():
    p = argparse.ArgumentParser()
    p.add_argument("--high", default=os.path.join(ROOT, "examples", "meshes", "sphere_high.ply"))
    p.add_argument("--low", default=os.path.join(ROOT, "examples", "meshes", "sphere_low.obj"))
    p.add_argument("--bakes", default="tangent", help="comma list of tangent, object, ao")
    p.add_argument("--size", default="2048x2048", help="WxH of the baked images")
    p.add_argument("--extrusion", type=float, default=0.06, help="cage_extrusion")
    p.add_argument("--max-ray-distance", type=float, default=0.12, help="0 = unlimited")
    p.add_argument("--samples", type=int, default=1, help="samples of the normal bakes")
    p.add_argument("--ao-samples", type=int, default=16)
    p.add_argument("--ao-distance", type=float, default=10.0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--margin", type=int, default=16)
    p.add_argument("--margin-type", default="EXTEND", choices=("EXTEND", "ADJACENT_FACES"))
    p.add_argument("--repeat", type=int, default=1, help="bake calls per bake (interleaved)")
    p.add_argument("--out", default=os.path.join(ROOT, "bench", "out"))
    p.add_argument("--tag", default="")
    p.add_argument("--json", default="", help="append the JSON line to this file")
    p.add_argument("--no-save", action="store_true")
    p.add_argument("--float", action="store_true", help="float images, saved as .npy")
    p.add_argument("--check", action="store_true",
                   help="also compare the imported corner normals with the files' vn")
    a = p.parse_args(sys.argv[1:] if "--" not in sys.argv else sys.argv[sys.argv.index("--") + 1:])
    a.bakes = [b for b in a.bakes.split(",") if b]
    for b in a.bakes:
        if b not in BAKES:
            p.error(f"--bakes: {b!r} is not one of {', '.join(BAKES)}")
    a.size = tuple(int(x) for x in a.size.split("x"))
    return a


def import_obj(path):
    import bpy
    if not os.path.isfile(path):
        raise SystemExit(f"{path}: no such file (python examples/make_highpoly.py writes it)")
    before = set(bpy.data.objects)
    if path.lower().endswith(".ply"):
        bpy.ops.wm.ply_import(filepath=path, forward_axis="Y", up_axis="Z", merge_verts=False)
    else:
        bpy.ops.wm.obj_import(filepath=path, forward_axis="Y", up_axis="Z")
    new = [o for o in bpy.data.objects if o not in before]
    if len(new) != 1 or new[0].type != "MESH":
        raise SystemExit(f"{path}: expected one mesh object, got {[o.name for o in new]}")
    return new[0]


def bake_material(name, size, float_buffer=False):
    """A material whose active node is a Non-Color byte image of ``size``: the target."""
    import bpy
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True                                # deprecated in 5.x, still needed
    nt = mat.node_tree
    for node in list(nt.nodes):
        nt.nodes.remove(node)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    sh = nt.nodes.new("ShaderNodeBsdfDiffuse")
    nt.links.new(sh.outputs[0], out.inputs["Surface"])
    img = bpy.data.images.new(name, size[0], size[1], alpha=False, float_buffer=float_buffer)
    img.colorspace_settings.name = "Non-Color"
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    for node in nt.nodes:
        node.select = False
    tex.select = True
    nt.nodes.active = tex
    return mat, img


def ply_normals(path):
    """Per vertex, a binary little-endian PLY's nx ny nz (float vertex properties only)."""
    import numpy as np
    with open(path, "rb") as f:
        head = []
        while not head or head[-1] != "end_header":
            head.append(f.readline().decode("ascii").strip())
        count, props, seen = 0, [], False
        for line in head:
            w = line.split()
            if w[:2] == ["element", "vertex"]:
                count, seen = int(w[2]), True
            elif w[:1] == ["element"]:
                seen = False
            elif seen and w[:1] == ["property"]:
                if w[1] != "float" or "binary_little_endian" not in " ".join(head):
                    raise SystemExit(f"{path}: --check reads float32 little-endian vertices only")
                props.append(w[2])
        v = np.frombuffer(f.read(4 * count * len(props)), "<f4").reshape(count, len(props))
    return v[:, [props.index("nx"), props.index("ny"), props.index("nz")]].astype(np.float64)


def file_normals(path, obj):
    """Per face corner of ``obj``, the file's normal: OBJ's vn of each corner (v/vt/vn or
    v//vn), or a PLY's vertex normal of the corner's vertex (imported unmerged)."""
    import numpy as np
    if path.lower().endswith(".ply"):
        vidx = np.empty(len(obj.data.loops), np.int32)
        obj.data.loops.foreach_get("vertex_index", vidx)
        return ply_normals(path)[vidx]
    vn, idx = [], []
    with open(path) as f:
        for line in f:
            if line.startswith("vn "):
                vn.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                idx.extend(int(c.split("/")[2]) - 1 for c in line.split()[1:])
    return np.asarray(vn)[np.asarray(idx)]


def check_normals(obj, path):
    """Largest angle (degrees) between Blender's corner normals and the file's."""
    import numpy as np
    me = obj.data
    got = np.empty(len(me.loops) * 3, np.float32)
    me.corner_normals.foreach_get("vector", got)
    got = got.reshape(-1, 3).astype(np.float64)
    want = file_normals(path, obj)
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    if len(want) != len(got):
        return {"corners": len(got), "file_corners": len(want)}
    cos = np.clip(np.sum(got * want, 1) / np.linalg.norm(got, axis=1), -1, 1)
    return {"corners": len(got), "max_deg": float(np.degrees(np.arccos(cos.min())))}


def main():
    args = parse()
    t = time.perf_counter()
    import bpy
    t_import = time.perf_counter() - t

    t = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.render.threads_mode = "FIXED"
    scene.render.threads = args.threads
    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")
    scene.world.light_settings.distance = args.ao_distance
    bake = scene.render.bake
    bake.target = "IMAGE_TEXTURES"
    bake.normal_r, bake.normal_g, bake.normal_b = "POS_X", "POS_Y", "POS_Z"

    t1 = time.perf_counter()
    high = import_obj(args.high)
    low = import_obj(args.low)
    t_obj = time.perf_counter() - t1
    if not low.data.uv_layers:
        raise SystemExit(f"{args.low}: the low mesh has no uv layer after import")
    high.data.materials.clear()
    low.data.materials.clear()
    made = {b: bake_material(f"hp_{b}", args.size, args.float) for b in args.bakes}
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    high.select_set(True)
    low.select_set(True)
    bpy.context.view_layer.objects.active = low
    t_setup = time.perf_counter() - t

    res = {"tool": "blender", "version": bpy.app.version_string, "tag": args.tag,
           "threads": args.threads, "samples": args.samples, "ao_samples": args.ao_samples,
           "ao_distance": args.ao_distance, "extrusion": args.extrusion,
           "max_ray_distance": args.max_ray_distance, "margin": args.margin,
           "margin_type": args.margin_type, "size": list(args.size),
           "high_triangles": len(high.data.polygons), "low_triangles": len(low.data.polygons),
           "uv_layer": low.data.uv_layers.active.name,
           "matrix_identity": all(abs(high.matrix_world[i][j] - (i == j)) < 1e-12
                                  and abs(low.matrix_world[i][j] - (i == j)) < 1e-12
                                  for i in range(4) for j in range(4)),
           "t_import": t_import, "t_setup": t_setup, "t_obj": t_obj,
           "bake": {b: [] for b in args.bakes}, "save": {}}
    if args.check:
        res["normals"] = {"high": check_normals(high, args.high),
                          "low": check_normals(low, args.low)}
    for _ in range(args.repeat):
        for b in args.bakes:
            mat, img = made[b]
            low.data.materials.clear()
            low.data.materials.append(mat)
            kind, space = BAKES[b]
            scene.cycles.samples = args.ao_samples if kind == "AO" else args.samples
            kw = {"normal_space": space} if space else {}
            t = time.perf_counter()
            r = bpy.ops.object.bake(type=kind, use_selected_to_active=True,
                                    cage_extrusion=args.extrusion,
                                    max_ray_distance=args.max_ray_distance,
                                    margin=args.margin, margin_type=args.margin_type,
                                    use_clear=True, width=args.size[0], height=args.size[1],
                                    normal_r="POS_X", normal_g="POS_Y", normal_b="POS_Z", **kw)
            res["bake"][b].append(time.perf_counter() - t)
            if r != {"FINISHED"}:
                raise SystemExit(f"bake {b}: {r}")
    if not args.no_save:
        os.makedirs(args.out, exist_ok=True)
        for b in args.bakes:
            mat, img = made[b]
            t = time.perf_counter()
            name = os.path.join(args.out, f"blender_hp_{b}{args.tag}")
            if args.float:
                import numpy as np
                px = np.empty(args.size[0] * args.size[1] * 4, np.float32)
                img.pixels.foreach_get(px)
                np.save(name + ".npy", px.reshape(args.size[1], args.size[0], 4)[::-1])
            else:
                img.filepath_raw = name + ".png"
                img.file_format = "PNG"
                img.save()
            res["save"][b] = time.perf_counter() - t
    res["t_total"] = time.perf_counter() - T0
    line = json.dumps(res)
    print("BENCH " + line)
    if args.json:
        with open(args.json, "a") as f:
            f.write(line + "\n")


main()
