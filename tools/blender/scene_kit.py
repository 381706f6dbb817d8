"""What the scene-building scripts share (`make_fixture.py`, `make_pane_shadow_scene.py`,
`make_traced_scenes.py`): one Principled BSDF material from constants. Each script puts
this folder on `sys.path` before importing it (Blender runs a script with `-P`, not as a
package)."""

import bpy


def principled(name, base, roughness, metallic=0.0, transmission=0.0, emission=None, ior=None):
    """A material with one Principled BSDF: base colour, roughness, metallic, transmission,
    an optional emission (strength 4) and IOR (Blender's default where None)."""
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    b = m.node_tree.nodes["Principled BSDF"]
    b.inputs["Base Color"].default_value = (*base, 1.0)
    b.inputs["Roughness"].default_value = roughness
    b.inputs["Metallic"].default_value = metallic
    b.inputs["Transmission"].default_value = transmission
    if emission is not None:
        b.inputs["Emission"].default_value = (*emission, 1.0)
        b.inputs["Emission Strength"].default_value = 4.0
    if ior is not None:
        b.inputs["IOR"].default_value = ior
    return m


def empty_cycles_scene(samples, width, height):
    """Factory settings with nothing in them, rendered by Cycles on the CPU."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.render.resolution_x, scene.render.resolution_y = width, height
    return scene
