"""Ground truth for `epbr render`: a glTF scene imported by Blender's own importer and
rendered by Cycles, with the passes that split its light.

    blender -b --factory-startup -P tools/blender/render_gltf.py -- \
        scene.glb environment.exr out.exr [WIDTH HEIGHT [SAMPLES]]

Writes a half-float multilayer EXR with the layers Combined (the beauty), DiffDir,
DiffInd and DiffCol (Cycles' diffuse is DiffCol x (DiffDir + DiffInd), the light E is
scored against); with --all-passes also GlossDir, GlossInd, TransDir, TransInd, Emit, Env. Lights take their power from the file as the
glTF units say (sun strength = lux, angle 0; point and spot power = 4*pi*cd, radius 0);
the world is the equirect EXR through a Mapping node turned -90 degrees about Z (Blender's
equirect u is the probe convention's u + 0.25, with glTF's Y up as Blender's Z).
"""
import glob
import json
import math
import os
import struct
import sys

import numpy

numpy.bool = bool  # Debian's numpy 1.24 and Blender 3.4's glTF importer.
import bpy  # noqa: E402

argv = sys.argv[sys.argv.index("--") + 1:]
all_passes = "--all-passes" in argv
argv = [a for a in argv if a != "--all-passes"]
glb, env, out = argv[:3]
width, height = (int(argv[3]), int(argv[4])) if len(argv) >= 5 else (320, 240)
samples = int(argv[5]) if len(argv) >= 6 else 512

with open(glb, "rb") as f:
    data = f.read()
length = struct.unpack_from("<I", data, 12)[0]
doc = json.loads(data[20:20 + length])
lights = doc.get("extensions", {}).get("KHR_lights_punctual", {}).get("lights", [])

bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=glb)
scene = bpy.context.scene

# Light power from the file, by the glTF light each imported light object carries.
light_nodes = [n for n in doc.get("nodes", []) if "KHR_lights_punctual" in n.get("extensions", {})]
by_node = {n.get("name"): lights[n["extensions"]["KHR_lights_punctual"]["light"]] for n in light_nodes}
for obj in [o for o in scene.objects if o.type == "LIGHT"]:
    spec = by_node.get(obj.name) or by_node.get(obj.name.split(".")[0])
    if spec is None and obj.parent is not None:
        spec = by_node.get(obj.parent.name)
    if spec is None:
        raise SystemExit(f"light object {obj.name}: no glTF light found for it")
    light = obj.data
    light.color = spec.get("color", [1, 1, 1])
    intensity = spec.get("intensity", 1.0)
    if spec["type"] == "directional":
        light.energy = intensity
        light.angle = 0.0
    else:
        light.energy = 4 * math.pi * intensity
        light.shadow_soft_size = 0.0
        if spec["type"] == "spot":
            cone = spec.get("spot", {})
            outer = cone.get("outerConeAngle", math.pi / 4)
            inner = cone.get("innerConeAngle", 0.0)
            light.spot_size = 2 * outer
            light.spot_blend = (outer - inner) / outer if outer > 0 else 0.0

world = bpy.data.worlds.new("environment")
scene.world = world
world.use_nodes = True
nodes, links = world.node_tree.nodes, world.node_tree.links
nodes.clear()
coords = nodes.new("ShaderNodeTexCoord")
mapping = nodes.new("ShaderNodeMapping")
mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(-90.0))
texture = nodes.new("ShaderNodeTexEnvironment")
texture.image = bpy.data.images.load(env)
texture.interpolation = "Linear"
background = nodes.new("ShaderNodeBackground")
output = nodes.new("ShaderNodeOutputWorld")
links.new(coords.outputs["Generated"], mapping.inputs["Vector"])
links.new(mapping.outputs["Vector"], texture.inputs["Vector"])
links.new(texture.outputs["Color"], background.inputs["Color"])
links.new(background.outputs["Background"], output.inputs["Surface"])

cameras = [o for o in scene.objects if o.type == "CAMERA"]
if not cameras:
    raise SystemExit(f"{glb}: no camera")
scene.camera = cameras[0]
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = samples
scene.cycles.use_adaptive_sampling = False
scene.cycles.use_denoising = False
scene.cycles.sample_clamp_direct = 0.0
scene.cycles.sample_clamp_indirect = 0.0
scene.cycles.max_bounces = 16
scene.cycles.transmission_bounces = 16
scene.cycles.glossy_bounces = 16
scene.render.resolution_x, scene.render.resolution_y = width, height
scene.render.resolution_percentage = 100
scene.render.film_transparent = False
scene.view_settings.view_transform = "Standard"
layer = scene.view_layers[0]
passes = ["diffuse_direct", "diffuse_indirect", "diffuse_color"]
if all_passes:
    passes += ["glossy_direct", "glossy_indirect", "transmission_direct", "transmission_indirect", "emit", "environment"]
for p in passes:
    setattr(layer, f"use_pass_{p}", True)
# A File Output node writes the chosen passes as one half-float multilayer EXR.
scene.use_nodes = True
tree = scene.node_tree
tree.nodes.clear()
render_layers = tree.nodes.new("CompositorNodeRLayers")
composite = tree.nodes.new("CompositorNodeComposite")
tree.links.new(render_layers.outputs["Image"], composite.inputs["Image"])
file_output = tree.nodes.new("CompositorNodeOutputFile")
file_output.format.file_format = "OPEN_EXR_MULTILAYER"
file_output.format.color_depth = "16"
file_output.format.exr_codec = "ZIP"
stem = os.path.splitext(os.path.abspath(out))[0] + "_frame"
file_output.base_path = stem
file_output.layer_slots.clear()
names = {"Image": "Combined", "DiffDir": "DiffDir", "DiffInd": "DiffInd", "DiffCol": "DiffCol", "GlossDir": "GlossDir",
         "GlossInd": "GlossInd", "TransDir": "TransDir", "TransInd": "TransInd", "Emit": "Emit", "Env": "Env"}
for socket, name in names.items():
    if socket in render_layers.outputs and render_layers.outputs[socket].enabled:
        file_output.layer_slots.new(name)
        tree.links.new(render_layers.outputs[socket], file_output.inputs[name])
bpy.ops.render.render(write_still=False)
written = sorted(glob.glob(stem + "*.exr"))
if not written:
    raise SystemExit(f"{out}: Cycles wrote nothing")
os.replace(written[-1], out)
print(f"wrote {out}")
