"""Blender (bpy) counterpart of today's `cltex render` default scene, lit by its sky:
the peer ../shared/peers/blender/blender_render.py with the world cltex's default sky now
is (cltex.envmap: SKY_ZENITH (0.03, 0.11, 0.42), SKY_HORIZON (0.28, 0.40, 0.62),
SKY_GROUND (0.10, 0.075, 0.05), a 3-degree sun disc of SUN_INTENSITY 450 x (1, 0.95, 0.85)
at SUN_DIRECTION, world (-0.5, -0.8, 0.9)) lighting everything (diffuse and glossy) and no
separate lamp: the sky's sun is the light, as cltex's extracted sun is. Cycles path-traces
its shadows and sky light; EEVEE uses its shadow maps and world probes.

    BPY_VENV/bin/python bench/peers/blender_lit_scene.py [--engine CYCLES|EEVEE]
        [--samples 64] [--size 1024] [--out FILE.png] [--json FILE] [--threads 2]

Materials, camera and objects as the shared peer (its docstring).
"""

import time

T0 = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def parse():
    p = argparse.ArgumentParser()
    p.add_argument("--engine", default="CYCLES", choices=("CYCLES", "EEVEE"))
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--size", type=int, default=1024)
    p.add_argument("--out", default="")
    p.add_argument("--json", default="")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--world-light", action="store_true")
    p.add_argument("--denoise", action="store_true")
    p.add_argument("--eevee-raytrace", action="store_true", help="EEVEE: screen-space ray tracing on")
    return p.parse_args()


def material(bpy, name):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    return mat, nt, nt.nodes["Principled BSDF"]


def noise(nt, scale, detail):
    geo = nt.nodes.new("ShaderNodeNewGeometry")
    n = nt.nodes.new("ShaderNodeTexNoise")
    n.noise_dimensions, n.noise_type, n.normalize = "3D", "FBM", True
    n.inputs["Scale"].default_value = scale
    n.inputs["Detail"].default_value = detail
    n.inputs["Roughness"].default_value = 0.5
    n.inputs["Lacunarity"].default_value = 2.0
    nt.links.new(geo.outputs["Position"], n.inputs["Vector"])
    return n


def mix(nt, fac_socket, a, b):
    m = nt.nodes.new("ShaderNodeMix")
    m.data_type, m.clamp_factor = "RGBA", True
    m.inputs[6].default_value = (*a, 1.0)
    m.inputs[7].default_value = (*b, 1.0)
    nt.links.new(fac_socket, m.inputs[0])
    return m.outputs[2]


def sphere(bpy, loc, r, mat):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=64, ring_count=32, radius=r, location=loc)
    bpy.ops.object.shade_smooth()
    bpy.context.active_object.data.materials.append(mat)


def world(bpy, scene, light_diffuse):
    from mathutils import Vector
    w = bpy.data.worlds.new("sky")
    scene.world = w
    w.use_nodes = True
    nt = w.node_tree
    bg = nt.nodes["Background"]
    tc = nt.nodes.new("ShaderNodeTexCoord")
    norm = nt.nodes.new("ShaderNodeVectorMath")
    norm.operation = "NORMALIZE"
    nt.links.new(tc.outputs["Generated"], norm.inputs[0])          # world direction
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(norm.outputs["Vector"], sep.inputs[0])
    # up = clip(z, 0, 1) ** 0.5 ; sky = horizon + (zenith - horizon) * up
    up = nt.nodes.new("ShaderNodeMath")
    up.operation, up.use_clamp = "POWER", False
    cl = nt.nodes.new("ShaderNodeClamp")
    nt.links.new(sep.outputs["Z"], cl.inputs["Value"])
    nt.links.new(cl.outputs[0], up.inputs[0])
    up.inputs[1].default_value = 0.5
    sky = mix(nt, up.outputs[0], (0.28, 0.40, 0.62), (0.03, 0.11, 0.42))
    # blend = clip(z * 20 + 0.5, 0, 1) ; rgb = ground * (1 - blend) + sky * blend
    bl = nt.nodes.new("ShaderNodeMath")
    bl.operation, bl.use_clamp = "MULTIPLY_ADD", True
    nt.links.new(sep.outputs["Z"], bl.inputs[0])
    bl.inputs[1].default_value, bl.inputs[2].default_value = 20.0, 0.5
    m2 = nt.nodes.new("ShaderNodeMix")
    m2.data_type, m2.clamp_factor = "RGBA", True
    m2.inputs[6].default_value = (0.10, 0.075, 0.05, 1.0)
    nt.links.new(bl.outputs[0], m2.inputs[0])
    nt.links.new(sky, m2.inputs[7])
    # sun disc: clip(3.5 - angle_deg, 0, 1) * 50 * (1, 0.95, 0.85)
    s = Vector((-0.5, -0.8, 0.9)).normalized()
    dot = nt.nodes.new("ShaderNodeVectorMath")
    dot.operation = "DOT_PRODUCT"
    nt.links.new(norm.outputs["Vector"], dot.inputs[0])
    dot.inputs[1].default_value = tuple(s)
    acos = nt.nodes.new("ShaderNodeMath")
    acos.operation = "ARCCOSINE"
    nt.links.new(dot.outputs["Value"], acos.inputs[0])
    disc = nt.nodes.new("ShaderNodeMath")
    disc.operation, disc.use_clamp = "MULTIPLY_ADD", True
    nt.links.new(acos.outputs[0], disc.inputs[0])
    disc.inputs[1].default_value = -180.0 / math.pi
    disc.inputs[2].default_value = 3.5
    sun = nt.nodes.new("ShaderNodeMix")
    sun.data_type, sun.blend_type, sun.clamp_factor = "RGBA", "ADD", True
    nt.links.new(disc.outputs[0], sun.inputs[0])
    nt.links.new(m2.outputs[2], sun.inputs[6])
    sun.inputs[7].default_value = (450.0, 427.5, 382.5, 1.0)
    nt.links.new(sun.outputs[2], bg.inputs["Color"])
    bg.inputs["Strength"].default_value = 1.0
    if not light_diffuse:
        w.cycles_visibility.diffuse = False         # sky shows in the camera and in reflections only


def build(bpy, args):
    from mathutils import Vector
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    r = scene.render
    r.resolution_x = r.resolution_y = args.size
    r.resolution_percentage = 100
    r.threads_mode, r.threads = "FIXED", args.threads
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGB"
    r.image_settings.color_depth = "8"
    if args.engine == "CYCLES":
        r.engine = "CYCLES"
        c = scene.cycles
        c.device = "CPU"
        c.samples = args.samples
        c.use_adaptive_sampling = False
        c.use_denoising = args.denoise
    else:
        r.engine = "BLENDER_EEVEE"
        scene.eevee.taa_render_samples = args.samples
        scene.eevee.use_raytracing = args.eevee_raytrace

    # camera
    eye, target = Vector((0.0, -5.2, 1.9)), Vector((0.0, 0.0, 0.55))
    bpy.ops.object.camera_add(location=eye)
    cam = bpy.context.active_object
    cam.rotation_euler = (target - eye).to_track_quat("-Z", "Y").to_euler()
    cam.data.sensor_fit = "VERTICAL"
    cam.data.angle = math.radians(38.0)
    scene.camera = cam

    # orange
    mat, nt, bsdf = material(bpy, "orange")
    n = noise(nt, 3.0, 3.0)
    nt.links.new(mix(nt, n.outputs["Factor"], (0.50, 0.10, 0.005), (0.85, 0.28, 0.02)),
                 bsdf.inputs["Base Color"])
    nb = noise(nt, 22.0, 3.0)
    bump = nt.nodes.new("ShaderNodeBump")
    bump.inputs["Distance"].default_value = 0.012 / 0.491
    nt.links.new(nb.outputs["Factor"], bump.inputs["Height"])
    nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    bsdf.inputs["Roughness"].default_value = 0.47
    sphere(bpy, (-1.05, 0.0, 0.75), 0.75, mat)

    # chrome
    mat, nt, bsdf = material(bpy, "chrome")
    bsdf.inputs["Base Color"].default_value = (0.95, 0.95, 0.95, 1.0)
    bsdf.inputs["Metallic"].default_value = 1.0
    bsdf.inputs["Roughness"].default_value = 0.0
    sphere(bpy, (1.05, 0.2, 0.75), 0.75, mat)

    # marble floor
    mat, nt, bsdf = material(bpy, "marble")
    geo = nt.nodes.new("ShaderNodeNewGeometry")
    wave = nt.nodes.new("ShaderNodeTexWave")
    wave.wave_type, wave.bands_direction, wave.wave_profile = "BANDS", "X", "SIN"
    wave.inputs["Scale"].default_value = 0.11
    wave.inputs["Distortion"].default_value = 8.0
    wave.inputs["Detail"].default_value = 5.0
    wave.inputs["Detail Scale"].default_value = 6.4
    nt.links.new(geo.outputs["Position"], wave.inputs["Vector"])
    nt.links.new(mix(nt, wave.outputs["Fac"], (0.10, 0.11, 0.15), (0.75, 0.74, 0.70)),
                 bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.36
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(0.0, 40.0, 0.0))
    floor = bpy.context.active_object
    floor.scale = (120.0, 120.0, 1.0)
    floor.data.materials.append(mat)

    world(bpy, scene, True)          # the sky lights everything: no lamp
    return scene


def main():
    args = parse()
    out = args.out or os.path.join(HERE, "out", f"blender_lit_{args.engine.lower()}_{args.samples}.png")
    t = time.perf_counter()
    import bpy
    t_import = time.perf_counter() - t
    t = time.perf_counter()
    scene = build(bpy, args)
    t_setup = time.perf_counter() - t
    t = time.perf_counter()
    bpy.ops.render.render(write_still=False)
    t_render = time.perf_counter() - t
    t = time.perf_counter()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    bpy.data.images["Render Result"].save_render(out, scene=scene)
    t_save = time.perf_counter() - t
    res = {"tool": "blender", "version": bpy.app.version_string, "engine": args.engine,
           "samples": args.samples, "size": args.size, "world_light": args.world_light, "eevee_raytrace": args.eevee_raytrace,
           "t_import": t_import, "t_setup": t_setup, "t_render": t_render, "t_save": t_save,
           "t_total": time.perf_counter() - T0, "out": out}
    line = json.dumps(res)
    print("BENCH " + line)
    if args.json:
        with open(args.json, "a") as f:
            f.write(line + "\n")


main()
