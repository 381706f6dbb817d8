#!/usr/bin/env python3
"""Write the glTF dev scenes of `epbr render` and their environments.

    pip install numpy openexr
    python3 tools/gltf/make_dev_scenes.py assets/gltf

Each scene is a folder with `scene.glb` (buffers and images inside) and `environment.exr`
(an equirect sky in the probe convention: world Y up, u = 0.5 + atan2(x, -z)/2pi,
v = acos(y)/pi). Ground truth comes from Blender: tools/blender/render_gltf.py.

- `gallery`: an open room (floor, back and left wall) under a sun and a point light: a
  glossy checker floor, a normal-mapped wall, a wall mirror, a chrome and a rough gold
  sphere, a clear and a frosted glass pane (5 mm thick boxes), an emissive panel.
- `vitrine`: a chrome kettle-like stack of spheres and a rough steel box inside a glass
  case (hollow box with 5 mm walls) on a glossy dark table, a point light above.
"""
import json
import math
import os
import struct
import sys
import zlib

import numpy as np
import OpenEXR
import Imath


def png(width, height, pixels):
    """8-bit RGB PNG from a list of rows of (r, g, b) bytes."""
    raw = b"".join(b"\x00" + bytes(c for px in row for c in px) for row in pixels)

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


class Gltf:
    def __init__(self):
        self.buf = bytearray()
        self.doc = {"asset": {"version": "2.0", "generator": "epbr tools/gltf/make_dev_scenes.py"},
                    "scene": 0, "scenes": [{"nodes": []}], "nodes": [], "meshes": [], "materials": [],
                    "accessors": [], "bufferViews": [], "buffers": [], "textures": [], "images": [],
                    "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}],
                    "cameras": [], "extensionsUsed": []}
        self.lights = []

    def view(self, data, target=None):
        while len(self.buf) % 4:
            self.buf.append(0)
        v = {"buffer": 0, "byteOffset": len(self.buf), "byteLength": len(data)}
        if target:
            v["target"] = target
        self.buf.extend(data)
        self.doc["bufferViews"].append(v)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, array, kind, target, component=5126):
        a = np.ascontiguousarray(array, dtype=np.float32 if component == 5126 else np.uint32)
        acc = {"bufferView": self.view(a.tobytes(), target), "componentType": component,
               "count": int(a.shape[0]), "type": kind}
        if kind == "VEC3" and component == 5126:
            acc["min"], acc["max"] = a.min(0).tolist(), a.max(0).tolist()
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def mesh(self, name, p, n, uv, idx, material):
        attrs = {"POSITION": self.accessor(p, "VEC3", 34962), "NORMAL": self.accessor(n, "VEC3", 34962),
                 "TEXCOORD_0": self.accessor(uv, "VEC2", 34962)}
        prim = {"attributes": attrs, "indices": self.accessor(np.array(idx).reshape(-1), "SCALAR", 34963, 5125),
                "material": material}
        self.doc["meshes"].append({"name": name, "primitives": [prim]})
        return len(self.doc["meshes"]) - 1

    def node(self, name, mesh=None, translation=None, rotation=None, scale=None, **extra):
        nd = {"name": name}
        if mesh is not None:
            nd["mesh"] = mesh
        for k, v in (("translation", translation), ("rotation", rotation), ("scale", scale)):
            if v is not None:
                nd[k] = list(v)
        nd.update(extra)
        self.doc["nodes"].append(nd)
        self.doc["scenes"][0]["nodes"].append(len(self.doc["nodes"]) - 1)
        return len(self.doc["nodes"]) - 1

    def texture(self, png_bytes):
        self.doc["images"].append({"bufferView": self.view(png_bytes), "mimeType": "image/png"})
        self.doc["textures"].append({"source": len(self.doc["images"]) - 1, "sampler": 0})
        return len(self.doc["textures"]) - 1

    def material(self, name, base=(1, 1, 1, 1), metallic=0.0, roughness=0.5, **extra):
        m = {"name": name, "pbrMetallicRoughness": {"baseColorFactor": list(base), "metallicFactor": metallic,
                                                    "roughnessFactor": roughness}}
        for k, v in extra.items():
            if k == "base_texture":
                m["pbrMetallicRoughness"]["baseColorTexture"] = {"index": v}
            elif k == "normal_texture":
                m["normalTexture"] = {"index": v[0], "scale": v[1]}
            elif k == "transmission":
                m.setdefault("extensions", {})["KHR_materials_transmission"] = {"transmissionFactor": v}
                self.use("KHR_materials_transmission")
            elif k == "emissive":
                m["emissiveFactor"] = list(v[0])
                m.setdefault("extensions", {})["KHR_materials_emissive_strength"] = {"emissiveStrength": v[1]}
                self.use("KHR_materials_emissive_strength")
            elif k == "double_sided":
                m["doubleSided"] = v
        self.doc["materials"].append(m)
        return len(self.doc["materials"]) - 1

    def use(self, ext):
        if ext not in self.doc["extensionsUsed"]:
            self.doc["extensionsUsed"].append(ext)

    def light(self, name, kind, intensity, color=(1, 1, 1), **node):
        self.use("KHR_lights_punctual")
        self.lights.append({"name": name, "type": kind, "intensity": intensity, "color": list(color)})
        return self.node(name, extensions={"KHR_lights_punctual": {"light": len(self.lights) - 1}}, **node)

    def camera(self, name, eye, target, yfov_deg, aspect):
        self.doc["cameras"].append({"type": "perspective", "perspective": {
            "yfov": math.radians(yfov_deg), "aspectRatio": aspect, "znear": 0.05, "zfar": 100.0}})
        return self.node(name, camera=len(self.doc["cameras"]) - 1, translation=eye,
                         rotation=look_rotation(np.array(eye, float), np.array(target, float)))

    def write(self, path):
        if self.lights:
            self.doc["extensions"] = {"KHR_lights_punctual": {"lights": self.lights}}
        for k in [k for k, v in self.doc.items() if v == []]:
            del self.doc[k]
        while len(self.buf) % 4:
            self.buf.append(0)
        self.doc["buffers"] = [{"byteLength": len(self.buf)}]
        js = json.dumps(self.doc, separators=(",", ":")).encode()
        js += b" " * (-len(js) % 4)
        body = (struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(self.buf), 0x004E4942)
                + bytes(self.buf))
        with open(path, "wb") as f:
            f.write(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)


def quat_from_matrix(m):
    t = m[0, 0] + m[1, 1] + m[2, 2]
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        return [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    i = int(np.argmax([m[0, 0], m[1, 1], m[2, 2]]))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
    q = [0.0] * 4
    q[i] = 0.25 * s
    q[j] = (m[j, i] + m[i, j]) / s
    q[k] = (m[k, i] + m[i, k]) / s
    q[3] = (m[k, j] - m[j, k]) / s
    return q


def look_rotation(eye, target):
    """Rotation taking -Z to the direction eye -> target with +Y up."""
    f = target - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, [0, 1, 0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return quat_from_matrix(np.stack([r, u, -f], 1))


def axis_quat(axis, deg):
    a = np.array(axis, float) / np.linalg.norm(axis)
    h = math.radians(deg) / 2
    return (a * math.sin(h)).tolist() + [math.cos(h)]


def box(size, uv_scale=1.0):
    """An axis-aligned box centred at 0 with 24 vertices (flat faces)."""
    sx, sy, sz = (s / 2 for s in size)
    p, n, uv, idx = [], [], [], []
    for axis in range(3):
        for sign in (1, -1):
            normal = np.zeros(3)
            normal[axis] = sign
            u_axis = np.zeros(3)
            u_axis[(axis + 1) % 3] = 1
            v_axis = np.cross(normal, u_axis)
            half = np.array([sx, sy, sz])
            base = len(p)
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p.append(normal * half + u_axis * half * a + v_axis * half * b)
                n.append(normal)
                uv.append([(a + 1) / 2 * uv_scale, (b + 1) / 2 * uv_scale])
            idx += [base, base + 1, base + 2, base, base + 2, base + 3]
    return np.array(p), np.array(n), np.array(uv), idx


def plane(w, h, uv_scale=1.0):
    """A w x h quad in XY facing +Z."""
    p = np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0], [-w / 2, h / 2, 0]])
    n = np.tile([0, 0, 1.0], (4, 1))
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]]) * uv_scale
    return p, n, uv, [0, 1, 2, 0, 2, 3]


def sphere(r, seg=48, rings=24):
    p, n, uv, idx = [], [], [], []
    for j in range(rings + 1):
        th = math.pi * j / rings
        for i in range(seg + 1):
            ph = 2 * math.pi * i / seg
            d = np.array([math.sin(th) * math.cos(ph), math.cos(th), math.sin(th) * math.sin(ph)])
            p.append(d * r)
            n.append(d)
            uv.append([i / seg, j / rings])
    for j in range(rings):
        for i in range(seg):
            a, b = j * (seg + 1) + i, (j + 1) * (seg + 1) + i
            idx += [a, a + 1, b, a + 1, b + 1, b]
    return np.array(p), np.array(n), np.array(uv), idx


def checker(size, cells, c0, c1):
    return [[c0 if ((i * cells // size) + (j * cells // size)) % 2 == 0 else c1 for i in range(size)] for j in range(size)]


def bumps(size, cells):
    """A tangent-space normal map of round bumps."""
    rows = []
    for j in range(size):
        row = []
        for i in range(size):
            x = (i + 0.5) / size * cells % 1 - 0.5
            y = (j + 0.5) / size * cells % 1 - 0.5
            dx, dy = -math.sin(2 * math.pi * x) * 0.6, -math.sin(2 * math.pi * y) * 0.6
            l = math.sqrt(dx * dx + dy * dy + 1)
            row.append((int((dx / l * 0.5 + 0.5) * 255), int((-dy / l * 0.5 + 0.5) * 255), int((1 / l * 0.5 + 0.5) * 255)))
        rows.append(row)
    return rows


def sky(width, height, sun_dir=None):
    """An overcast-to-blue gradient over a darker ground, in the probe convention."""
    img = np.zeros((height, width, 3), np.float32)
    for j in range(height):
        y = math.cos(math.pi * (j + 0.5) / height)
        if y >= 0:
            t = y ** 0.5
            img[j, :] = (1 - t) * np.array([0.9, 0.95, 1.0]) + t * np.array([0.25, 0.45, 0.9])
        else:
            img[j, :] = np.array([0.25, 0.22, 0.2]) * (1 + y * 0.5)
    # A soft bright patch (not a sun disc: the sun is a separate punctual light).
    for j in range(height):
        for i in range(width):
            u, v = (i + 0.5) / width, (j + 0.5) / height
            ph, th = (u - 0.5) * 2 * math.pi, v * math.pi
            d = np.array([math.sin(th) * math.sin(ph), math.cos(th), -math.sin(th) * math.cos(ph)])
            c = d @ np.array([0.5, 0.6, -0.62]) / np.linalg.norm([0.5, 0.6, -0.62])
            img[j, i] += np.array([1.0, 0.9, 0.7]) * 1.5 * max(c, 0) ** 8
    return img


def write_exr(path, img):
    h, w, _ = img.shape
    header = OpenEXR.Header(w, h)
    header["channels"] = {c: Imath.Channel(Imath.PixelType(Imath.PixelType.FLOAT)) for c in "RGB"}
    out = OpenEXR.OutputFile(path, header)
    out.writePixels({c: img[:, :, k].astype(np.float32).tobytes() for k, c in enumerate("RGB")})
    out.close()


def gallery(out):
    g = Gltf()
    floor_tex = g.texture(png(128, 128, checker(128, 8, (200, 200, 200), (40, 40, 45))))
    wall_normal = g.texture(png(128, 128, bumps(128, 8)))
    floor = g.material("glossy checker floor", roughness=0.25, base_texture=floor_tex)
    wall = g.material("bumpy plaster", base=(0.75, 0.7, 0.62, 1), roughness=0.7, normal_texture=(wall_normal, 1.0))
    side = g.material("painted wall", base=(0.5, 0.6, 0.55, 1), roughness=0.8)
    mirror = g.material("mirror", base=(0.95, 0.95, 0.95, 1), metallic=1.0, roughness=0.0)
    chrome = g.material("chrome", base=(0.9, 0.9, 0.9, 1), metallic=1.0, roughness=0.05)
    gold = g.material("rough gold", base=(1.0, 0.78, 0.34, 1), metallic=1.0, roughness=0.4)
    glass = g.material("clear glass", roughness=0.0, transmission=1.0)
    frosted = g.material("frosted glass", roughness=0.35, transmission=1.0)
    panel = g.material("emissive panel", base=(0.1, 0.1, 0.1, 1), emissive=((1.0, 0.85, 0.7), 4.0))
    g.node("floor", g.mesh("floor", *box((6, 0.1, 6), 3.0), floor), translation=(0, -0.05, 0))
    g.node("back wall", g.mesh("back wall", *box((6, 3, 0.1), 3.0), wall), translation=(0, 1.5, -2.55))
    g.node("left wall", g.mesh("left wall", *box((0.1, 3, 6)), side), translation=(-3.05, 1.5, 0))
    g.node("mirror", g.mesh("mirror", *box((0.02, 1.6, 1.4)), mirror), translation=(-2.99, 1.3, -0.6))
    g.node("chrome sphere", g.mesh("chrome sphere", *sphere(0.45), chrome), translation=(-0.9, 0.45, -0.6))
    g.node("gold sphere", g.mesh("gold sphere", *sphere(0.4), gold), translation=(0.9, 0.4, -1.2))
    g.node("clear pane", g.mesh("clear pane", *box((1.0, 1.2, 0.005)), glass), translation=(0.2, 0.6, 0.7),
           rotation=axis_quat((0, 1, 0), 20))
    g.node("frosted pane", g.mesh("frosted pane", *box((0.8, 1.0, 0.005)), frosted), translation=(1.6, 0.5, 0.1),
           rotation=axis_quat((0, 1, 0), -30))
    g.node("panel", g.mesh("panel", *box((0.8, 0.5, 0.04)), panel), translation=(1.4, 2.1, -2.48))
    g.light("sun", "directional", 2.5, (1.0, 0.96, 0.9), rotation=look_rotation(np.zeros(3), np.array([-0.45, -0.75, -0.5])))
    g.light("bulb", "point", 6.0, (1.0, 0.9, 0.8), translation=(1.0, 2.4, 1.5))
    g.camera("main camera", (0.3, 1.5, 4.6), (-0.3, 0.75, -0.6), 50, 4 / 3)
    os.makedirs(out, exist_ok=True)
    g.write(os.path.join(out, "scene.glb"))
    write_exr(os.path.join(out, "environment.exr"), sky(256, 128))


def vitrine(out):
    g = Gltf()
    table = g.material("dark lacquer", base=(0.05, 0.05, 0.06, 1), roughness=0.12)
    floor = g.material("oak", base=(0.45, 0.3, 0.18, 1), roughness=0.6)
    wall = g.material("plaster", base=(0.7, 0.7, 0.68, 1), roughness=0.9)
    chrome = g.material("chrome", base=(0.92, 0.92, 0.92, 1), metallic=1.0, roughness=0.03)
    steel = g.material("brushed steel", base=(0.6, 0.6, 0.62, 1), metallic=1.0, roughness=0.3)
    glass = g.material("case glass", roughness=0.0, transmission=1.0, double_sided=True)
    g.node("floor", g.mesh("floor", *box((8, 0.1, 8)), floor), translation=(0, -0.05, 0))
    g.node("wall", g.mesh("wall", *box((8, 4, 0.1)), wall), translation=(0, 2, -2.5))
    g.node("table", g.mesh("table", *box((2.4, 0.8, 1.2)), table), translation=(0, 0.4, -0.8))
    g.node("chrome ball", g.mesh("chrome ball", *sphere(0.22), chrome), translation=(-0.3, 1.02, -0.8))
    g.node("chrome top", g.mesh("chrome top", *sphere(0.12), chrome), translation=(-0.3, 1.34, -0.8))
    g.node("steel box", g.mesh("steel box", *box((0.3, 0.3, 0.3)), steel), translation=(0.35, 0.95, -0.75),
           rotation=axis_quat((0, 1, 0), 35))
    # The case: five 5 mm walls (no floor) around the objects.
    cx, cy, cz, w, h, d, t = 0.0, 1.2, -0.8, 1.4, 0.8, 0.8, 0.005
    for name, size, pos in (("front", (w, h, t), (cx, cy, cz + d / 2)), ("back", (w, h, t), (cx, cy, cz - d / 2)),
                            ("left", (t, h, d), (cx - w / 2, cy, cz)), ("right", (t, h, d), (cx + w / 2, cy, cz)),
                            ("top", (w, t, d), (cx, cy + h / 2, cz))):
        g.node(f"case {name}", g.mesh(f"case {name}", *box(size), glass), translation=pos)
    g.light("lamp", "point", 12.0, (1.0, 0.92, 0.8), translation=(0.8, 2.8, 0.6))
    g.light("sun", "directional", 1.0, (1.0, 0.97, 0.92), rotation=look_rotation(np.zeros(3), np.array([0.4, -0.8, -0.45])))
    g.camera("main camera", (1.2, 1.7, 2.6), (0.0, 1.0, -0.8), 40, 4 / 3)
    os.makedirs(out, exist_ok=True)
    g.write(os.path.join(out, "scene.glb"))
    write_exr(os.path.join(out, "environment.exr"), sky(256, 128) * 0.5)


if __name__ == "__main__":
    root = sys.argv[1] if len(sys.argv) > 1 else "assets/gltf"
    gallery(os.path.join(root, "gallery"))
    vitrine(os.path.join(root, "vitrine"))
