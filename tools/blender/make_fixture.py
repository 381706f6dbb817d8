"""Build the small Blender scene behind tests/fixtures/blender (and save it as a .blend).

    blender -b --factory-startup -P tools/blender/make_fixture.py -- OUT.blend

A glossy floor (roughness 0.3, a checker texture on its base colour: a linked input), a
metallic sphere (roughness 0.2), a thin glass pane (transmission 1, roughness 0.1) before a
red box, an emissive strip, an area light and a blue-grey world. Every material is one
Principled BSDF, so every channel maps; one extra material (a mix of two BSDFs) is
assigned to nothing and exercises the script's report of what it cannot map.
"""

import math
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from scene_kit import principled  # noqa: E402


def main():
    out = sys.argv[sys.argv.index("--") + 1] if "--" in sys.argv else "fixture.blend"
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"

    floor_mat = principled("floor", (0.6, 0.6, 0.6), 0.3)
    nodes, links = floor_mat.node_tree.nodes, floor_mat.node_tree.links
    checker = nodes.new("ShaderNodeTexChecker")
    checker.inputs["Scale"].default_value = 6.0
    checker.inputs["Color1"].default_value = (0.7, 0.7, 0.65, 1.0)
    checker.inputs["Color2"].default_value = (0.25, 0.3, 0.35, 1.0)
    links.new(checker.outputs["Color"], nodes["Principled BSDF"].inputs["Base Color"])

    bpy.ops.mesh.primitive_plane_add(size=8, location=(0, 0, 0))
    bpy.context.object.data.materials.append(floor_mat)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.5, location=(-0.9, 0.6, 0.5), segments=48, ring_count=24)
    bpy.ops.object.shade_smooth()
    bpy.context.object.data.materials.append(principled("chrome", (0.9, 0.75, 0.5), 0.2, metallic=1.0))
    bpy.ops.mesh.primitive_cube_add(size=0.6, location=(0.8, 1.2, 0.3))
    bpy.context.object.data.materials.append(principled("red", (0.7, 0.08, 0.05), 0.5))
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(0.7, 0.3, 0.5), rotation=(math.radians(90), 0, 0))
    bpy.context.object.data.materials.append(principled("glass", (0.95, 0.97, 0.95), 0.1, transmission=1.0))
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 2.2, 0.05), scale=(1.2, 0.05, 0.05))
    bpy.context.object.data.materials.append(principled("strip", (0.1, 0.1, 0.1), 0.5, emission=(1.0, 0.6, 0.3)))

    # A material the script cannot map (two BSDFs mixed), on no object.
    mixed = bpy.data.materials.new("mixed")
    mixed.use_nodes = True
    mnodes = mixed.node_tree.nodes
    mix = mnodes.new("ShaderNodeMixShader")
    glossy = mnodes.new("ShaderNodeBsdfGlossy")
    mixed.node_tree.links.new(mnodes["Principled BSDF"].outputs[0], mix.inputs[1])
    mixed.node_tree.links.new(glossy.outputs[0], mix.inputs[2])
    mixed.node_tree.links.new(mix.outputs[0], mnodes["Material Output"].inputs["Surface"])
    mixed.use_fake_user = True

    light = bpy.data.lights.new("area", "AREA")
    light.energy = 150.0
    light.size = 0.8
    light_object = bpy.data.objects.new("area", light)
    light_object.location = (1.5, -0.5, 2.5)
    light_object.rotation_euler = (math.radians(20), math.radians(30), 0)
    scene.collection.objects.link(light_object)

    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.35, 0.45, 0.6, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.world = world

    cam = bpy.data.cameras.new("camera")
    cam.lens = 30.0
    cam_object = bpy.data.objects.new("camera", cam)
    cam_object.location = (0.0, -3.2, 1.6)
    cam_object.rotation_euler = (math.radians(68), 0, 0)
    scene.collection.objects.link(cam_object)
    scene.camera = cam_object

    scene.render.resolution_x = 64
    scene.render.resolution_y = 48
    scene.render.resolution_percentage = 100
    bpy.ops.wm.save_as_mainfile(filepath=out)
    print(f"saved {out}")


main()
