"""A dev scene for the background view layer: a clear glass pane (5 mm) standing on a
grey floor under a low sun from the camera's side, so that the pane's shadow lies on the
floor seen through it, with a red box behind the pane.

    blender -b --factory-startup -P tools/blender/make_pane_shadow_scene.py -- OUT.blend

Then `blender -b OUT.blend -P tools/blender/epbr_passes.py -- DIR/ --samples N` renders
its channels (docs/blender.md).
"""
import math
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from scene_kit import empty_cycles_scene, principled  # noqa: E402

out = sys.argv[sys.argv.index("--") + 1]
scene = empty_cycles_scene(128, 320, 240)


def box(name, size, location, material):
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=location)
    o = bpy.context.object
    o.name = name
    o.scale = size
    bpy.ops.object.transform_apply(scale=True)
    o.data.materials.append(material)
    return o


box("floor", (8.0, 8.0, 0.02), (0.0, 0.0, -0.01), principled("floor", (0.5, 0.5, 0.5), 0.7, ior=1.5))
box("pane", (2.0, 0.005, 1.4), (0.0, 0.0, 0.7), principled("glass", (1.0, 1.0, 1.0), 0.0, transmission=1.0, ior=1.5))
box("red box", (0.4, 0.4, 0.4), (0.5, 1.6, 0.2), principled("red", (0.7, 0.1, 0.08), 0.5, ior=1.5))

# A sun from the camera's side, 35° up: the pane's shadow falls on the floor behind it.
bpy.ops.object.light_add(type="SUN", rotation=(math.radians(55.0), 0.0, math.radians(20.0)))
sun = bpy.context.object
sun.data.energy = 3.0
sun.data.angle = 0.0

world = bpy.data.worlds.new("sky")
world.use_nodes = True
world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.35, 0.45, 0.6, 1.0)
world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
scene.world = world

bpy.ops.object.camera_add(location=(0.0, -4.5, 1.3))
cam = bpy.context.object
direction = bpy.data.objects["pane"].location - cam.location
direction.z -= 0.4
cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
cam.data.angle = math.radians(50.0)
scene.camera = cam
bpy.ops.wm.save_as_mainfile(filepath=out)
