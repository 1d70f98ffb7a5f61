"""Blender's own MikkTSpace tangents (bpy: MeshLoop.tangent and bitangent_sign after
Mesh.calc_tangents()) for the meshes tests/test_mikktspace.py checks cltex.mikktspace
against: a UV sphere (16 x 8), a torus (12 x 8), a grid whose left half's uvs are
mirrored, and a torus with one triangle's uvs collapsed to a point (zero uv area).

    /work/bpy-venv/bin/python bench/peers/blender_mikktspace.py tests/data/mikktspace_blender.npz

Blender 5.0.1 (pip install bpy; Python 3.11). Per mesh: vertex positions (co), each loop's
vertex (vidx), uv, normal, tangent and bitangent sign, float32 as Blender holds them.
"""
import sys

import bpy, bmesh, numpy as np, sys
bpy.ops.wm.read_factory_settings(use_empty=True)
out = {}
def dump(name, obj):
    me = obj.data
    me.calc_tangents()
    nl = len(me.loops)
    tri = []
    for p in me.polygons:
        assert p.loop_total == 3
    co = np.array([v.co[:] for v in me.vertices])
    vidx = np.array([l.vertex_index for l in me.loops])
    uv = np.array([me.uv_layers.active.data[i].uv[:] for i in range(nl)])
    nrm = np.array([l.normal[:] for l in me.loops])
    tan = np.array([l.tangent[:] for l in me.loops])
    sign = np.array([l.bitangent_sign for l in me.loops])
    out[name] = dict(co=co, vidx=vidx, uv=uv, nrm=nrm, tan=tan, sign=sign)
bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8)
o = bpy.context.active_object
bpy.ops.object.shade_smooth()
bpy.ops.object.modifier_add(type='TRIANGULATE'); bpy.ops.object.modifier_apply(modifier="Triangulate")
dump("sphere", o)
bpy.ops.mesh.primitive_torus_add(major_segments=12, minor_segments=8)
o = bpy.context.active_object
bpy.ops.object.shade_smooth()
bpy.ops.object.modifier_add(type='TRIANGULATE'); bpy.ops.object.modifier_apply(modifier="Triangulate")
dump("torus", o)
# mirrored uvs: a grid whose left half's u is mirrored (orientation flips there)
bpy.ops.mesh.primitive_grid_add(x_subdivisions=8, y_subdivisions=6, size=2.0)
o = bpy.context.active_object
me = o.data
for l in me.loops:
    uvd = me.uv_layers.active.data[l.index]
    u, v = uvd.uv
    uvd.uv = (abs(u - 0.5) + 0.5, v)
bpy.ops.object.modifier_add(type='TRIANGULATE'); bpy.ops.object.modifier_apply(modifier="Triangulate")
dump("mirrored", o)
# a triangle with zero uv area (its three uvs collapsed) in the torus
bpy.ops.mesh.primitive_torus_add(major_segments=12, minor_segments=8, location=(0, 0, 3))
o = bpy.context.active_object
bpy.ops.object.shade_smooth()
bpy.ops.object.modifier_add(type='TRIANGULATE'); bpy.ops.object.modifier_apply(modifier="Triangulate")
me = o.data
p = me.polygons[40]
u0 = me.uv_layers.active.data[p.loop_start].uv[:]
for i in range(p.loop_start, p.loop_start + 3):
    me.uv_layers.active.data[i].uv = u0
dump("degenerate_uv", o)
np.savez_compressed(sys.argv[1], **{f"{k}_{kk}": vv for k, v in out.items() for kk, vv in v.items()})
print("wrote", sys.argv[1], {k: len(v["vidx"]) for k, v in out.items()})
