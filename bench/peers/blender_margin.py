"""Blender 5.0 bakes of a mesh's world position (EMIT pass, float, Non-Color) with margin
EXTEND and ADJACENT_FACES, for cltex's adjacent_faces margin to be compared against.

    /work/bpy-venv/bin/python blender_margin.py IN.npz OUT.npz
IN: vertices (V,3), faces (F,3), uv (V,2), width, height, margin (``python
bench/margin.py --blender-input IN.npz`` writes tests/test_margin.py's shrunk box, 192 x 128,
margin 12). Vertices are welded by position so Blender's mesh edges join the faces across
uv seams. OUT: extend, adjacent (H, W, 3) float32 rows top-down (row 0 = v 1, as cltex),
emission = position: tests/data/margin_blender.npz."""
import sys
import numpy as np
import bpy

src, dst = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:3]
d = np.load(src)
V, F, UV = d["vertices"], d["faces"], d["uv"]
W, H, M = int(d["width"]), int(d["height"]), int(d["margin"])
pos, weld = np.unique(np.round(V, 9), axis=0, return_inverse=True)
weld = weld.reshape(-1)
bpy.ops.wm.read_factory_settings(use_empty=True)
sc = bpy.context.scene
sc.render.engine = "CYCLES"
sc.cycles.device = "CPU"
sc.cycles.samples = 1
sc.cycles.use_denoising = False
sc.render.threads_mode = "FIXED"
sc.render.threads = 2
me = bpy.data.meshes.new("m")
me.from_pydata(pos.tolist(), [], weld[F].tolist())
me.update()
uvl = me.uv_layers.new(name="UVMap")
loops = np.array([l.vertex_index for l in me.loops])
# per loop uv: the cltex vertex of that corner
corner_uv = UV[F].reshape(-1, 2)           # loops follow face order, 3 per triangle
assert np.array_equal(loops, weld[F].reshape(-1))
uvl.data.foreach_set("uv", corner_uv.astype(np.float32).ravel())
ob = bpy.data.objects.new("m", me)
sc.collection.objects.link(ob)
bpy.context.view_layer.objects.active = ob
ob.select_set(True)
mat = bpy.data.materials.new("p")
mat.use_nodes = True
nt = mat.node_tree
for n in list(nt.nodes):
    nt.nodes.remove(n)
out = nt.nodes.new("ShaderNodeOutputMaterial")
geo = nt.nodes.new("ShaderNodeNewGeometry")
em = nt.nodes.new("ShaderNodeEmission")
nt.links.new(geo.outputs["Position"], em.inputs["Color"])
nt.links.new(em.outputs[0], out.inputs["Surface"])
img = bpy.data.images.new("t", W, H, alpha=False, float_buffer=True)
img.colorspace_settings.name = "Non-Color"
tex = nt.nodes.new("ShaderNodeTexImage")
tex.image = img
nt.nodes.active = tex
me.materials.append(mat)
res = {}
for mt in ("EXTEND", "ADJACENT_FACES"):
    r = bpy.ops.object.bake(type="EMIT", margin=M, margin_type=mt, use_clear=True)
    assert r == {"FINISHED"}, r
    px = np.array(img.pixels[:], np.float32).reshape(H, W, 4)[::-1, :, :3]
    res[mt.split("_")[0].lower()] = px.copy()
np.savez_compressed(dst, extend=res["extend"], adjacent=res["adjacent"])
print("ok", bpy.app.version_string)
