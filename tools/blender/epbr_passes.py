"""Render a Blender scene's ePBR channels with Cycles, for `epbr composite`.

    blender -b scene.blend -P tools/blender/epbr_passes.py -- OUT/ [--probe] [--mirror] [--samples N]
                                                          [--probe-width W] [--resolution W H]

Writes into OUT/:
  channels.exr      one multilayer EXR: Normal, Depth (planar z), DiffCol, DiffDir, DiffInd,
                    Emit, Env and the AOVs basecolor, roughness, metallic, transmission (wired
                    to each material's Principled BSDF inputs, linked or constant), plus
                    Combined (the reference image: epbr never reads it as an input)
  camera.json       the scene camera: fov_y_deg, camera_to_world, normal_space "world",
                    depth "z", irradiance "shaded" (Blender's conventions, so epbr does
                    not guess them)
  report.json       what was mapped, what could not be, the render times
With --mirror, channels.exr also holds a view layer 'epbr_mirror' whose GlossDir + GlossInd
is the mirror channel A_mr (the radiance along each pixel's mirror direction): in that layer
every Principled BSDF is a perfect mirror for camera rays only (roughness 0, metallic 1,
base colour 1, transmission 0, clearcoat 0; a Light Path "Is Camera Ray" times the view
layer's attribute epbr_mirror), so what the mirror rays meet keeps its own materials.
With --probe also the radiance probe epbr uses for mirror rays that leave the screen:
  environment.exr, environment_distance.exr, environment.json
                    an equirectangular panorama rendered at the camera position (Combined
                    and Position); its frame (position, to_world) is measured from the
                    Position pass, not assumed from Blender's panorama convention; area
                    lights have negative distances (thin surfaces, hit only from the front).

Cycles' diffuse is DiffCol × (DiffDir + DiffInd) and, for the Principled BSDF, DiffCol =
basecolor × (1 − metallic) × (1 − transmission): epbr takes basecolor as albedo and
DiffDir + DiffInd as irradiance, so its (1 − T)(1 − M)·A·E is Cycles' diffuse.
"""

import argparse
import glob
import json
import math
import os
import sys
import time

import bpy
import numpy as np
from mathutils import Matrix, Vector

AOVS = [("basecolor", "COLOR", "Base Color"), ("roughness", "VALUE", "Roughness"),
        ("metallic", "VALUE", "Metallic"), ("transmission", "VALUE", "Transmission")]
# Blender 4 renamed the Principled inputs.
INPUT_ALIASES = {"Transmission": ["Transmission", "Transmission Weight"], "Base Color": ["Base Color"],
                 "Roughness": ["Roughness"], "Metallic": ["Metallic"]}
ESCAPED = 1e9


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    p = argparse.ArgumentParser(prog="blender -b scene.blend -P epbr_passes.py --")
    p.add_argument("out", help="output folder (created)")
    p.add_argument("--probe", action="store_true", help="also render the radiance probe")
    p.add_argument("--mirror", action="store_true", help="also render the mirror channel (view layer epbr_mirror)")
    p.add_argument("--samples", type=int, help="Cycles samples (default: the scene's)")
    p.add_argument("--probe-width", type=int, default=512, help="probe width, height = width/2")
    p.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"), help="override the resolution")
    return p.parse_args(argv)


def principled_input(node, name):
    for alias in INPUT_ALIASES[name]:
        if alias in node.inputs:
            return node.inputs[alias]
    return None


def wire_aovs(material, report):
    """Add AOV outputs fed by the material's single Principled BSDF; report otherwise."""
    if not material.use_nodes or material.node_tree is None:
        report["unmapped"].append({"material": material.name, "why": "no node tree"})
        return
    nodes, links = material.node_tree.nodes, material.node_tree.links
    bsdfs = [n for n in nodes if n.type == "BSDF_PRINCIPLED"]
    others = [n for n in nodes if n.type.startswith("BSDF_") and n.type != "BSDF_PRINCIPLED"]
    if len(bsdfs) != 1 or others:
        why = f"{len(bsdfs)} Principled BSDF(s) and {len(others)} other BSDF(s): needs exactly one Principled BSDF"
        report["unmapped"].append({"material": material.name, "why": why})
        return
    bsdf = bsdfs[0]
    for aov_name, kind, input_name in AOVS:
        socket = principled_input(bsdf, input_name)
        if socket is None:
            report["unmapped"].append({"material": material.name, "why": f"no {input_name} input"})
            continue
        out = nodes.new("ShaderNodeOutputAOV")
        # The node's AOV name shares the RNA identifier "name" with the node's own name;
        # Cycles matches the AOV by the node name, which is what setting it here does.
        out.name = aov_name
        out.label = f"epbr {aov_name}"
        target = out.inputs["Color" if kind == "COLOR" else "Value"]
        if socket.is_linked:
            links.new(socket.links[0].from_socket, target)
            how = "linked"
        else:
            v = socket.default_value
            if kind == "COLOR":
                target.default_value = (v[0], v[1], v[2], 1.0)
            else:
                target.default_value = float(v)
            how = "constant"
        report["mapped"].setdefault(material.name, {})[aov_name] = how


MIRROR_LAYER = "epbr_mirror"
# Principled inputs a camera ray's mirror sets, and to what: F0 = 1 everywhere, no lobe width.
MIRROR_INPUTS = [("Base Color", (1.0, 1.0, 1.0, 1.0)), ("Metallic", 1.0), ("Roughness", 0.0),
                 ("Transmission", 0.0), ("Clearcoat", 0.0)]


def wire_mirror(material, report):
    """Make the material's Principled BSDF a perfect mirror for camera rays in the view
    layer epbr_mirror only (its attribute epbr_mirror is 1 there, 0 elsewhere)."""
    if material.name not in report["mapped"]:
        return
    nodes, links = material.node_tree.nodes, material.node_tree.links
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    path = nodes.new("ShaderNodeLightPath")
    layer = nodes.new("ShaderNodeAttribute")
    layer.attribute_type = "VIEW_LAYER"
    layer.attribute_name = MIRROR_LAYER
    on = nodes.new("ShaderNodeMath")
    on.operation = "MULTIPLY"
    links.new(path.outputs["Is Camera Ray"], on.inputs[0])
    links.new(layer.outputs["Fac"], on.inputs[1])
    for name, target in MIRROR_INPUTS:
        socket = principled_input(bsdf, name) if name in INPUT_ALIASES else bsdf.inputs.get(name)
        if socket is None:
            continue
        source = socket.links[0].from_socket if socket.is_linked else None
        if isinstance(target, tuple):
            mix = nodes.new("ShaderNodeMixRGB")
            mix.blend_type = "MIX"
            links.new(on.outputs[0], mix.inputs["Fac"])
            if source is not None:
                links.new(source, mix.inputs["Color1"])
            else:
                mix.inputs["Color1"].default_value = socket.default_value
            mix.inputs["Color2"].default_value = target
            links.new(mix.outputs["Color"], socket)
        else:
            # original + on * (target - original), as two math nodes.
            delta = nodes.new("ShaderNodeMath")
            delta.operation = "SUBTRACT"
            delta.inputs[0].default_value = target
            if source is not None:
                links.new(source, delta.inputs[1])
            else:
                delta.inputs[1].default_value = socket.default_value
            mix = nodes.new("ShaderNodeMath")
            mix.operation = "MULTIPLY_ADD"
            links.new(delta.outputs[0], mix.inputs[0])
            links.new(on.outputs[0], mix.inputs[1])
            if source is not None:
                links.new(source, mix.inputs[2])
            else:
                mix.inputs[2].default_value = socket.default_value
            links.new(mix.outputs[0], socket)
    report.setdefault("mirror_wired", []).append(material.name)


def add_mirror_layer(scene):
    """The view layer epbr_mirror: its glossy passes are the mirror channel."""
    layer = scene.view_layers.new(MIRROR_LAYER)
    for p in [a for a in dir(layer) if a.startswith("use_pass_")]:
        setattr(layer, p, p in ("use_pass_combined", "use_pass_glossy_direct", "use_pass_glossy_indirect",
                                "use_pass_glossy_color"))
    layer[MIRROR_LAYER] = 1.0


def camera_json(scene, cam_object):
    cam = cam_object.data
    if cam.type != "PERSP":
        sys.exit(f"epbr_passes: camera '{cam_object.name}' is {cam.type}; epbr needs a perspective camera")
    if abs(cam.shift_x) > 1e-6 or abs(cam.shift_y) > 1e-6:
        sys.exit("epbr_passes: lens shift is not supported (the principal point must be the image centre)")
    if scene.render.pixel_aspect_x != scene.render.pixel_aspect_y:
        sys.exit("epbr_passes: non-square pixels are not supported")
    # view_frame() honours the sensor fit and the aspect ratio: corners at z = -d.
    frame = cam.view_frame(scene=scene)
    half_h = max(abs(v.y) for v in frame)
    d = abs(frame[0].z)
    fov_y = 2.0 * math.degrees(math.atan2(half_h, d))
    m = cam_object.matrix_world.copy()
    loc, rot, _scale = m.decompose()
    m = Matrix.Translation(loc) @ rot.to_matrix().to_4x4()
    w, h = render_size(scene)
    return {"width": w, "height": h, "fov_y_deg": fov_y, "camera_to_world": [list(r) for r in m],
            "normal_space": "world", "depth": "z",
            # DiffDir + DiffInd is the BSDF's own diffuse response: no diffuse model on top.
            "irradiance": "shaded"}


def render_size(scene):
    p = scene.render.resolution_percentage / 100.0
    return int(scene.render.resolution_x * p), int(scene.render.resolution_y * p)


def set_common(scene, args):
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    # Channels averaged over the pixel's area (box filter), as epbr's shared scenes.
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 1.0
    scene.cycles.use_denoising = False
    if args.samples:
        scene.cycles.samples = args.samples
    if args.resolution:
        scene.render.resolution_x, scene.render.resolution_y = args.resolution
        scene.render.resolution_percentage = 100


def is_transmissive(material):
    if not material.use_nodes or material.node_tree is None:
        return False
    for n in material.node_tree.nodes:
        if n.type == "BSDF_PRINCIPLED":
            socket = principled_input(n, "Transmission")
            if socket is not None and (socket.is_linked or socket.default_value > 0.0):
                return True
        if n.type in ("BSDF_GLASS", "BSDF_REFRACTION", "BSDF_TRANSPARENT"):
            return True
    return False


def add_background_layer(scene, view_layer, transmissive):
    """A view layer 'epbr_background' whose camera rays do not see the transmissive
    objects: its Combined is A_bg, the radiance behind transparent surfaces. They stay in
    the scene for every other ray (Cycles' indirect-only collections), so what lies behind
    a pane keeps the pane's shadow and its reflections of the room, as the beauty has them."""
    glass = [o for o in scene.objects if o.type == "MESH" and any(
        s.material is not None and s.material.name in transmissive for s in o.material_slots)]
    if not glass:
        return []
    hidden = bpy.data.collections.new("epbr transmissive")
    scene.collection.children.link(hidden)
    for o in glass:
        for c in list(o.users_collection):
            c.objects.unlink(o)
        hidden.objects.link(o)
    layer = scene.view_layers.new("epbr_background")
    for p in [a for a in dir(layer) if a.startswith("use_pass_")]:
        setattr(layer, p, p == "use_pass_combined")
    layer.layer_collection.children[hidden.name].indirect_only = True
    return [o.name for o in glass]


def render_main(scene, view_layer, out, transmissive):
    for p in ["use_pass_combined", "use_pass_normal", "use_pass_z", "use_pass_diffuse_color",
              "use_pass_diffuse_direct", "use_pass_diffuse_indirect", "use_pass_emit", "use_pass_environment"]:
        setattr(view_layer, p, True)
    existing = {a.name for a in view_layer.aovs}
    for name, kind, _ in AOVS:
        if name not in existing:
            aov = view_layer.aovs.add()
            aov.name = name
            aov.type = kind
    add_background_layer(scene, view_layer, transmissive)
    scene.render.use_single_layer = False
    s = scene.render.image_settings
    s.file_format = "OPEN_EXR_MULTILAYER"
    s.color_depth = "32"
    s.exr_codec = "ZIP"
    scene.render.use_compositing = False
    scene.render.filepath = os.path.join(out, "channels.exr")
    scene.render.use_file_extension = False
    t = time.time()
    bpy.ops.render.render(write_still=True)
    return time.time() - t


def read_exr_rgb(path):
    """Pixels of a single-layer EXR, top row first, as (h, w, 3) float32."""
    img = bpy.data.images.load(path, check_existing=False)
    img.colorspace_settings.name = "Non-Color"
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    return px.reshape(h, w, 4)[::-1, :, :3].copy()


def write_exr(path, pixels):
    """Write (h, w, 3) float32 pixels, top row first, as a float EXR."""
    h, w, _ = pixels.shape
    img = bpy.data.images.new(os.path.basename(path), w, h, alpha=False, float_buffer=True)
    img.colorspace_settings.name = "Non-Color"
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[:, :, :3] = pixels
    img.pixels.foreach_set(rgba[::-1].ravel())
    img.filepath_raw = path
    img.file_format = "OPEN_EXR"
    img.save()
    bpy.data.images.remove(img)


def equirect_dir(u, v):
    """epbr's equirect convention (reference::probe::equirect_dir): v = 0 is +Y, u = 0.5 is -Z."""
    phi = (u - 0.5) * 2.0 * np.pi
    theta = v * np.pi
    return np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], axis=-1)


def light_distances(scene, origin, dirs, distance, hit):
    """Where a probe ray meets a camera-visible area light before any surface, its distance
    to the light (rectangle, square, disk or ellipse in the light's local XY plane), and a
    mask of those texels: a light is a plane with nothing behind its front, which the
    distance map marks with a negative distance (a thin surface, hit only from the front)."""
    count = 0
    thin = np.zeros(distance.shape, dtype=bool)
    for o in scene.objects:
        if o.type != "LIGHT" or o.data.type != "AREA" or not o.visible_glossy:
            continue
        m = np.array(o.matrix_world, dtype=np.float64)
        center, ax, ay = m[:3, 3], m[:3, 0], m[:3, 1]
        normal = np.cross(ax, ay)
        normal /= np.linalg.norm(normal)
        light = o.data
        sx = light.size
        sy = light.size_y if light.shape in ("RECTANGLE", "ELLIPSE") else light.size
        denom = dirs @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((center - origin) @ normal) / denom
        p = origin + dirs * t[..., None] - center
        a = (p @ ax) / (ax @ ax) / (sx / 2.0)
        b = (p @ ay) / (ay @ ay) / (sy / 2.0)
        inside = (a * a + b * b <= 1.0) if light.shape in ("DISK", "ELLIPSE") else ((np.abs(a) <= 1) & (np.abs(b) <= 1))
        nearer = np.isfinite(t) & (t > 0) & inside & (~hit | (t < distance))
        distance = np.where(nearer, t, distance)
        hit = hit | nearer
        thin = (thin & ~nearer) | nearer
        count += int(nearer.sum())
    return distance, hit, thin, count


def render_probe(scene, view_layer, cam_object, out, width, report):
    """The panorama at the camera position; its frame measured from the Position pass."""
    height = max(width // 2, 1)
    pano = bpy.data.cameras.new("epbr probe")
    pano.type = "PANO"
    if hasattr(pano, "panorama_type"):
        pano.panorama_type = "EQUIRECTANGULAR"
    else:
        pano.cycles.panorama_type = "EQUIRECTANGULAR"
    pano.clip_start = cam_object.data.clip_start
    pano.clip_end = cam_object.data.clip_end
    probe_object = bpy.data.objects.new("epbr probe", pano)
    probe_object.location = cam_object.matrix_world.to_translation()
    scene.collection.objects.link(probe_object)
    saved = {"camera": scene.camera, "res": (scene.render.resolution_x, scene.render.resolution_y,
                                             scene.render.resolution_percentage)}
    scene.camera = probe_object
    # Only the main layer: the background and mirror layers are not probe inputs.
    saved["single"] = scene.render.use_single_layer
    scene.render.use_single_layer = True
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = width, height, 100
    # Lights show up in the probe as mirror rays see them: camera visibility = glossy.
    lights = []
    for o in scene.objects:
        if o.type == "LIGHT" and o.visible_camera != o.visible_glossy:
            lights.append((o, o.visible_camera))
            o.visible_camera = o.visible_glossy
    report["probe_lights_made_visible"] = [o.name for o, _ in lights]
    view_layer.use_pass_position = True
    scene.use_nodes = True
    scene.render.use_compositing = True
    tree = scene.node_tree
    for n in list(tree.nodes):
        tree.nodes.remove(n)
    layers = tree.nodes.new("CompositorNodeRLayers")
    layers.layer = view_layer.name
    file_out = tree.nodes.new("CompositorNodeOutputFile")
    tmp = os.path.join(out, ".probe_tmp")
    file_out.base_path = tmp
    file_out.format.file_format = "OPEN_EXR"
    file_out.format.color_depth = "32"
    file_out.file_slots.clear()
    file_out.file_slots.new("radiance")
    file_out.file_slots.new("position")
    tree.links.new(layers.outputs["Image"], file_out.inputs["radiance"])
    tree.links.new(layers.outputs["Position"], file_out.inputs["position"])
    t = time.time()
    bpy.ops.render.render(write_still=False)
    seconds = time.time() - t
    radiance = read_exr_rgb(glob.glob(os.path.join(tmp, "radiance*"))[0])
    position = read_exr_rgb(glob.glob(os.path.join(tmp, "position*"))[0])
    for f in glob.glob(os.path.join(tmp, "*")):
        os.remove(f)
    os.rmdir(tmp)
    for o, v in lights:
        o.visible_camera = v
    scene.camera = saved["camera"]
    scene.render.use_single_layer = saved["single"]
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = saved["res"]

    origin = np.array(probe_object.location, dtype=np.float64)
    offset = position.astype(np.float64) - origin
    distance = np.linalg.norm(offset, axis=-1)
    # Position is 0 where nothing is hit: those texels escape.
    hit = (np.abs(position).sum(axis=-1) > 0) & (distance > 1e-6)
    if hit.sum() < 3:
        sys.exit("epbr_passes: the probe hit fewer than 3 surfaces; cannot measure its frame")
    v, u = np.meshgrid((np.arange(height) + 0.5) / height, (np.arange(width) + 0.5) / width, indexing="ij")
    local = equirect_dir(u, v)[hit]
    world = offset[hit] / distance[hit][:, None]
    # Kabsch: the rotation R (local → world) minimizing Σ |R·local − world|².
    uu, _, vt = np.linalg.svd(world.T @ local)
    d = np.sign(np.linalg.det(uu @ vt))
    rot = uu @ np.diag([1.0, 1.0, d]) @ vt
    residual = np.degrees(np.arccos(np.clip(np.sum((local @ rot.T) * world, axis=-1), -1.0, 1.0)))
    report["probe"] = {"width": width, "height": height, "seconds": seconds,
                       "hit_texels": int(hit.sum()), "frame_residual_deg_p50": float(np.median(residual)),
                       "frame_residual_deg_p99": float(np.percentile(residual, 99))}
    # Lights write no Position: their distance is measured against their own shape.
    dirs = equirect_dir(u, v) @ rot.T
    distance, hit, thin, light_texels = light_distances(scene, origin, dirs, distance, hit)
    report["probe"]["light_texels"] = light_texels
    dist = np.where(hit, np.where(thin, -distance, distance), ESCAPED).astype(np.float32)
    write_exr(os.path.join(out, "environment.exr"), radiance)
    write_exr(os.path.join(out, "environment_distance.exr"), np.repeat(dist[:, :, None], 3, axis=2))
    with open(os.path.join(out, "environment.json"), "w") as f:
        json.dump({"projection": "equirect", "position": origin.tolist(), "to_world": rot.tolist()}, f, indent=1)
    bpy.data.objects.remove(probe_object)
    return seconds


def main():
    args = parse_args()
    os.makedirs(args.out, exist_ok=True)
    scene = bpy.context.scene
    if scene.camera is None:
        sys.exit("epbr_passes: the scene has no camera")
    view_layer = bpy.context.view_layer
    set_common(scene, args)
    report = {"blender": bpy.app.version_string, "view_layer": view_layer.name, "samples": scene.cycles.samples,
              "mapped": {}, "unmapped": []}
    for m in bpy.data.materials:
        wire_aovs(m, report)
    # Before the mirror wiring, which links every Transmission input.
    transmissive = {m.name for m in bpy.data.materials if is_transmissive(m)}
    if args.mirror:
        for m in bpy.data.materials:
            wire_mirror(m, report)
        add_mirror_layer(scene)
    for u in report["unmapped"]:
        print(f"epbr_passes: cannot map material '{u['material']}': {u['why']}")
    with open(os.path.join(args.out, "camera.json"), "w") as f:
        json.dump(camera_json(scene, scene.camera), f, indent=1)
    report["seconds_main"] = render_main(scene, view_layer, args.out, transmissive)
    if args.probe:
        report["seconds_probe"] = render_probe(scene, view_layer, scene.camera, args.out, args.probe_width, report)
    with open(os.path.join(args.out, "report.json"), "w") as f:
        json.dump(report, f, indent=1)
    print(f"epbr_passes: wrote {args.out} ({report['seconds_main']:.1f} s)")


main()
