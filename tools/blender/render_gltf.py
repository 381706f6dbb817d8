"""Ground truth for `epbr render`: a glTF scene imported by Blender's own importer and
rendered by Cycles, with the passes that split its light.

    blender -b --factory-startup -P tools/blender/render_gltf.py -- \
        scene.glb environment.exr out.exr [WIDTH HEIGHT [SAMPLES]]

Writes a multilayer EXR: Combined (the beauty) and DiffDir, DiffInd, DiffCol, GlossDir,
GlossInd, TransDir, TransInd, Emit, Env. Lights take their power from the file as the
glTF units say (sun strength = lux, angle 0; point and spot power = 4*pi*cd, radius 0);
the world is the equirect EXR through a Mapping node turned -90 degrees about Z (Blender's
equirect u is the probe convention's u + 0.25, with glTF's Y up as Blender's Z).
"""
import json
import math
import struct
import sys

import numpy

numpy.bool = bool  # Debian's numpy 1.24 and Blender 3.4's glTF importer.
import bpy  # noqa: E402

argv = sys.argv[sys.argv.index("--") + 1:]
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
for p in ("diffuse_direct", "diffuse_indirect", "diffuse_color", "glossy_direct", "glossy_indirect",
          "transmission_direct", "transmission_indirect", "emit", "environment"):
    setattr(layer, f"use_pass_{p}", True)
scene.render.image_settings.file_format = "OPEN_EXR_MULTILAYER"
scene.render.image_settings.color_depth = "32"
scene.render.image_settings.exr_codec = "ZIP"
scene.render.filepath = out
bpy.ops.render.render(write_still=True)
