"""Dev scenes for the traced path's failure classes (issue 19), one .blend each:

    blender -b --factory-startup -P tools/blender/make_traced_scenes.py -- OUT_DIR/

  facing_mirror.blend   a wall mirror facing the camera, a chrome ball and a red box in
                        front of it: mirror rays come back toward the camera and meet the
                        backs of what stands before the mirror (class 1)
  thickness.blend       a sphere and a cylinder on a polished floor seen from low: rays
                        passing behind them must not count as hits (class 2)
  grazing_checker.blend a checker floor seen in a side mirror at a grazing angle (class 3)
  occluded_lobe.blend   a rough glossy floor with a bright area light's highlight beside a
                        box: part of the highlight's lobe lies behind the box (class 4)
  kettle.blend          a brushed-steel kettle (a squashed sphere and a spout) on a glossy
                        counter before a tiled wall (class 5)

Then `blender -b OUT_DIR/X.blend -P tools/blender/epbr_passes.py -- X/ --probe --mirror`
renders each one's channels with the mirror channel (docs/blender.md).
"""
import math
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from scene_kit import empty_cycles_scene, principled  # noqa: E402

out_dir = sys.argv[sys.argv.index("--") + 1]
os.makedirs(out_dir, exist_ok=True)


def reset():
    scene = empty_cycles_scene(128, 160, 120)
    world = bpy.data.worlds.new("sky")
    world.use_nodes = True
    nodes, links = world.node_tree.nodes, world.node_tree.links
    # A sky that varies with elevation and azimuth, so directions are told apart.
    coords = nodes.new("ShaderNodeTexCoord")
    xyz = nodes.new("ShaderNodeSeparateXYZ")
    links.new(coords.outputs["Generated"], xyz.inputs["Vector"])
    mix = nodes.new("ShaderNodeMixRGB")
    mix.blend_type = "ADD"
    mix.inputs["Fac"].default_value = 1.0
    for axis, slot, low, high in [("Z", "Color1", (0.9, 0.55, 0.3), (0.2, 0.4, 1.0)),
                                  ("X", "Color2", (0.0, 0.0, 0.0), (0.3, 0.25, 0.05))]:
        span = nodes.new("ShaderNodeMapRange")
        span.inputs["From Min"].default_value = -1.0
        links.new(xyz.outputs[axis], span.inputs["Value"])
        ramp = nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].color = (*low, 1.0)
        ramp.color_ramp.elements[1].color = (*high, 1.0)
        links.new(span.outputs["Result"], ramp.inputs["Fac"])
        links.new(ramp.outputs["Color"], mix.inputs[slot])
    links.new(mix.outputs["Color"], nodes["Background"].inputs["Color"])
    nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.world = world
    bpy.ops.object.light_add(type="SUN", rotation=(math.radians(40.0), 0.0, math.radians(-30.0)))
    sun = bpy.context.object
    sun.data.energy = 3.0
    sun.data.angle = math.radians(2.0)
    return scene


def checker(name, scale, roughness, light=(0.8, 0.8, 0.8), dark=(0.05, 0.05, 0.05)):
    m = principled(name, (0.5, 0.5, 0.5), roughness)
    nodes, links = m.node_tree.nodes, m.node_tree.links
    tex = nodes.new("ShaderNodeTexChecker")
    tex.inputs["Scale"].default_value = scale
    tex.inputs["Color1"].default_value = (*light, 1.0)
    tex.inputs["Color2"].default_value = (*dark, 1.0)
    links.new(tex.outputs["Color"], nodes["Principled BSDF"].inputs["Base Color"])
    return m


def add(kind, name, material, location, size=(1.0, 1.0, 1.0), **kw):
    if kind == "cube":
        kw["size"] = 1.0
    getattr(bpy.ops.mesh, f"primitive_{kind}_add")(location=location, **kw)
    o = bpy.context.object
    o.name = name
    o.scale = size
    bpy.ops.object.transform_apply(scale=True)
    if kind in ("uv_sphere", "cylinder"):
        bpy.ops.object.shade_smooth()
    o.data.materials.append(material)
    return o


def camera(scene, location, target, fov_deg):
    bpy.ops.object.camera_add(location=location)
    cam = bpy.context.object
    cam.rotation_euler = (target - cam.location).to_track_quat("-Z", "Y").to_euler()
    cam.data.angle = math.radians(fov_deg)
    scene.camera = cam


def save(name):
    bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out_dir, name))


from mathutils import Vector  # noqa: E402

# Class 1: the mirror faces the camera.
scene = reset()
add("cube", "floor", principled("floor", (0.45, 0.45, 0.45), 0.6), (0, 0, -0.01), (8, 8, 0.02))
add("cube", "mirror", principled("mirror", (0.95, 0.95, 0.95), 0.0, 1.0), (0, 1.5, 1.0), (3.0, 0.04, 2.0))
add("uv_sphere", "chrome ball", principled("chrome", (0.9, 0.9, 0.9), 0.05, 1.0), (-0.45, 0.5, 0.4),
    (0.4, 0.4, 0.4), segments=48, ring_count=24)
add("cube", "red box", principled("red", (0.7, 0.08, 0.06), 0.5), (0.55, 0.3, 0.3), (0.5, 0.5, 0.6))
# What the mirror mostly shows: a wall behind the camera.
add("cube", "wall behind", checker("blue checker", 6.0, 0.8, (0.7, 0.7, 0.75), (0.05, 0.1, 0.4)), (0, -5.0, 1.5),
    (8.0, 0.1, 3.0))
camera(scene, Vector((1.1, -2.6, 1.2)), Vector((-0.2, 1.5, 0.6)), 50.0)
save("facing_mirror.blend")

# Class 2: rays passing behind round objects on a polished floor.
scene = reset()
add("cube", "floor", principled("polished floor", (0.1, 0.1, 0.12), 0.02, 0.0), (0, 0, -0.01), (10, 10, 0.02))
add("uv_sphere", "sphere", principled("yellow", (0.8, 0.6, 0.1), 0.4), (-0.6, 0.6, 0.5), (0.5, 0.5, 0.5),
    segments=48, ring_count=24)
add("cylinder", "cylinder", principled("blue", (0.1, 0.25, 0.7), 0.35), (0.7, 1.3, 0.6), (0.3, 0.3, 0.6),
    vertices=48)
add("cube", "back wall", checker("wall", 8.0, 0.8), (0, 5.0, 2.0), (10, 0.1, 4.0))
camera(scene, Vector((0.0, -3.0, 0.55)), Vector((0.0, 1.0, 0.45)), 50.0)
save("thickness.blend")

# Class 3: a checker floor in a side mirror at a grazing angle.
scene = reset()
add("cube", "floor", checker("checker floor", 12.0, 0.7), (0, 0, -0.01), (8, 8, 0.02))
add("cube", "side mirror", principled("mirror", (0.95, 0.95, 0.95), 0.0, 1.0), (1.2, 1.5, 0.6), (0.04, 4.0, 1.2))
add("cube", "green box", principled("green", (0.1, 0.6, 0.15), 0.5), (-0.5, 1.2, 0.25), (0.5, 0.5, 0.5))
camera(scene, Vector((-0.6, -2.5, 0.9)), Vector((0.6, 1.5, 0.4)), 50.0)
save("grazing_checker.blend")

# Class 4: a rough glossy floor's highlight beside a box that hides part of its lobe.
scene = reset()
add("cube", "floor", principled("glossy floor", (0.3, 0.3, 0.32), 0.25), (0, 0, -0.01), (8, 8, 0.02))
add("cube", "box", principled("grey box", (0.5, 0.5, 0.5), 0.6), (0.35, 0.9, 0.4), (0.6, 0.6, 0.8))
add("cube", "back wall", principled("wall", (0.6, 0.55, 0.5), 0.8), (0, 3.5, 1.5), (8, 0.1, 3.0))
bpy.ops.object.light_add(type="AREA", location=(-0.1, 2.2, 1.4), rotation=(math.radians(-70.0), 0.0, 0.0))
lamp = bpy.context.object
lamp.data.energy = 250.0
lamp.data.size = 0.3
camera(scene, Vector((0.0, -2.2, 0.8)), Vector((0.0, 1.2, 0.1)), 50.0)
save("occluded_lobe.blend")

# Class 5: curved brushed metal on a glossy counter.
scene = reset()
add("cube", "counter", principled("glossy counter", (0.25, 0.22, 0.2), 0.15), (0, 0, -0.01), (6, 6, 0.02))
add("cube", "tiled wall", checker("tiles", 10.0, 0.3, (0.8, 0.8, 0.75), (0.3, 0.45, 0.5)), (0, 1.5, 1.5),
    (6, 0.1, 3.0))
add("uv_sphere", "kettle", principled("brushed steel", (0.75, 0.75, 0.77), 0.3, 1.0), (0.0, 0.4, 0.35),
    (0.45, 0.45, 0.35), segments=48, ring_count=24)
add("cylinder", "spout", principled("brushed steel", (0.75, 0.75, 0.77), 0.3, 1.0), (0.5, 0.4, 0.45),
    (0.06, 0.06, 0.2), vertices=24, rotation=(0.0, math.radians(50.0), 0.0))
camera(scene, Vector((0.6, -2.0, 0.9)), Vector((0.0, 0.5, 0.3)), 45.0)
save("kettle.blend")
