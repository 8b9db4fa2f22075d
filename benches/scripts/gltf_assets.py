"""glTF test assets written directly (no exporter in between), as third-party files are: alpha
masks and blends, vertex colours, a second coordinate set, KHR_texture_transform and samplers.
Used by `materials_fidelity.py`; each asset is a `.gltf` with its `.bin`, its PNGs and a scene
file (`.toml`) with the camera and a constant white sky.

    write_asset(name, folder) -> path of the .toml
"""
import json
import os
import struct
import zlib

import numpy as np


def write_png(path, rgba):
    """An 8-bit RGBA PNG of `rgba` (rows from the top)."""
    h, w, _ = rgba.shape
    raw = b"".join(b"\x00" + rgba[y].astype(np.uint8).tobytes() for y in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


class Doc:
    """A glTF document under construction: one buffer, its views and accessors."""

    def __init__(self, folder, name):
        self.folder, self.name = folder, name
        self.bin = bytearray()
        self.j = {"asset": {"version": "2.0"}, "buffers": [], "bufferViews": [], "accessors": [], "meshes": [],
                  "materials": [], "nodes": [], "images": [], "textures": [], "samplers": [], "extensionsUsed": []}

    def accessor(self, array, gltf_type, component=5126, normalized=False):
        a = np.ascontiguousarray(array)
        while len(self.bin) % 4:
            self.bin.append(0)
        self.j["bufferViews"].append({"buffer": 0, "byteOffset": len(self.bin), "byteLength": a.nbytes})
        self.bin += a.tobytes()
        acc = {"bufferView": len(self.j["bufferViews"]) - 1, "componentType": component, "count": len(a),
               "type": gltf_type}
        if normalized:
            acc["normalized"] = True
        if gltf_type == "VEC3" and component == 5126:
            acc["min"], acc["max"] = a.min(0).tolist(), a.max(0).tolist()
        self.j["accessors"].append(acc)
        return len(self.j["accessors"]) - 1

    def texture(self, image_name, rgba, sampler=None):
        write_png(os.path.join(self.folder, f"{self.name}.{image_name}.png"), rgba)
        self.j["images"].append({"uri": f"{self.name}.{image_name}.png"})
        tex = {"source": len(self.j["images"]) - 1}
        if sampler is not None:
            self.j["samplers"].append(sampler)
            tex["sampler"] = len(self.j["samplers"]) - 1
        self.j["textures"].append(tex)
        return len(self.j["textures"]) - 1

    def material(self, m):
        self.j["materials"].append(m)
        return len(self.j["materials"]) - 1

    def mesh(self, positions, normals, indices, material, uv0=None, uv1=None, colors=None):
        attrs = {"POSITION": self.accessor(np.float32(positions), "VEC3"),
                 "NORMAL": self.accessor(np.float32(normals), "VEC3")}
        if uv0 is not None:
            attrs["TEXCOORD_0"] = self.accessor(np.float32(uv0), "VEC2")
        if uv1 is not None:
            attrs["TEXCOORD_1"] = self.accessor(np.float32(uv1), "VEC2")
        if colors is not None:
            attrs["COLOR_0"] = self.accessor(np.uint8(np.round(np.clip(colors, 0, 1) * 255)), "VEC4", 5121, True)
        prim = {"attributes": attrs, "indices": self.accessor(np.uint32(indices).ravel(), "SCALAR", 5125),
                "material": material}
        self.j["meshes"].append({"primitives": [prim]})
        self.j["nodes"].append({"mesh": len(self.j["meshes"]) - 1})

    def write(self, cam_from, cam_at, fov):
        self.j["buffers"] = [{"uri": f"{self.name}.bin", "byteLength": len(self.bin)}]
        self.j["scenes"] = [{"nodes": list(range(len(self.j["nodes"])))}]
        self.j["scene"] = 0
        for k in [k for k, v in self.j.items() if v == []]:
            del self.j[k]
        with open(os.path.join(self.folder, f"{self.name}.bin"), "wb") as f:
            f.write(self.bin)
        with open(os.path.join(self.folder, f"{self.name}.gltf"), "w") as f:
            json.dump(self.j, f)
        toml = os.path.join(self.folder, f"{self.name}.toml")
        with open(toml, "w") as f:
            f.write(f'model = "{self.name}.gltf"\n[camera]\nlook_from = {list(cam_from)}\nlook_at = {list(cam_at)}\n')
            f.write(f'up = [0.0, 1.0, 0.0]\nfov = {fov}\n[environment]\ncolor = [1.0, 1.0, 1.0]\n')
        return toml


def grid(size, n, center=(0, 0, 0), axes=((1, 0, 0), (0, 0, -1))):
    """A square of `size` in the plane of `axes` (u, v) with n x n cells: positions, normals,
    indices (counter-clockwise about u x v), uvs over [0, 1]."""
    a, b = np.float64(axes[0]), np.float64(axes[1])
    normal = np.cross(a, b)
    s = np.linspace(0, 1, n + 1)
    u, v = np.meshgrid(s, s)
    p = np.float64(center) + size * ((u[..., None] - 0.5) * a + (v[..., None] - 0.5) * b)
    i = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    q = np.stack([i[:-1, :-1], i[:-1, 1:], i[1:, 1:], i[:-1, :-1], i[1:, 1:], i[1:, :-1]], -1).reshape(-1, 3)
    # glTF's v runs down the image: v = 0 at the far edge.
    uv = np.stack([u.ravel(), 1 - v.ravel()], -1)
    return p.reshape(-1, 3), np.tile(normal, (len(p.reshape(-1, 3)), 1)), q, uv


def ground(doc, size=12.0):
    g = doc.material({"name": "ground", "pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1],
                                                                  "metallicFactor": 0, "roughnessFactor": 1}})
    p, n, i, uv = grid(size, 1)
    doc.mesh(p, n, i, g, uv0=uv)


def leaves(folder):
    """Leaf cards cut out by an alpha mask (MASK, cutoff 0.5) over a ground."""
    doc = Doc(folder, "leaves")
    ground(doc)
    k = 128
    y, x = (np.mgrid[0:k, 0:k] + 0.5) / k
    leaf = ((x - 0.5) / 0.42) ** 2 + ((y - 0.5) / 0.3) ** 2 < 1.0
    holes = (np.sin(40 * x) * np.sin(40 * y) > 0.6)
    rgba = np.zeros((k, k, 4))
    rgba[..., 0], rgba[..., 1], rgba[..., 2] = 40 + 60 * x, 140 + 60 * y, 30
    rgba[..., 3] = np.where(leaf & ~holes, 230, 25)
    t = doc.texture("leaf", rgba)
    m = doc.material({"name": "leaf", "alphaMode": "MASK", "alphaCutoff": 0.5, "doubleSided": True,
                      "pbrMetallicRoughness": {"baseColorTexture": {"index": t}, "metallicFactor": 0,
                                               "roughnessFactor": 0.7}})
    for c, (ax, az) in zip([(-1.2, 0.9, 0.3), (0.0, 1.3, -0.2), (1.1, 0.8, 0.4), (0.4, 0.5, 1.0)],
                           [(0.3, 0.9), (-0.5, 0.7), (0.8, 0.6), (0.0, 1.0)]):
        a = np.float64([np.cos(ax), 0, np.sin(ax)])
        b = np.float64([0, np.cos(az), -np.sin(az)])
        p, n, i, uv = grid(1.6, 1, c, (a, b))
        doc.mesh(p, n, i, m, uv0=uv)
    return doc.write((0.0, 2.4, 4.5), (0.0, 0.6, 0.0), 40)


def veil(folder):
    """A blended veil (BLEND: a texture's alpha ramp x a factor) in front of a ground whose colour
    comes from its vertex colours (COLOR_0)."""
    doc = Doc(folder, "veil")
    n = 24
    p, nrm, i, uv = grid(12.0, n)
    f = p[:, [0, 2]] / 6.0
    colors = np.stack([0.5 + 0.5 * np.sin(3 * f[:, 0]), 0.5 + 0.5 * np.cos(2 * f[:, 1]), 0.6 + 0 * f[:, 0],
                       np.ones(len(p))], -1)
    g = doc.material({"name": "painted", "pbrMetallicRoughness": {"metallicFactor": 0, "roughnessFactor": 1}})
    doc.mesh(p, nrm, i, g, uv0=uv, colors=colors)
    k = 64
    x = (np.arange(k) + 0.5) / k
    rgba = np.zeros((k, k, 4))
    rgba[..., 0], rgba[..., 1], rgba[..., 2] = 230, 60, 50
    rgba[..., 3] = 255 * (0.15 + 0.85 * x)[None, :]
    t = doc.texture("ramp", rgba)
    m = doc.material({"name": "veil", "alphaMode": "BLEND", "doubleSided": True,
                      "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 0.8], "baseColorTexture": {"index": t},
                                               "metallicFactor": 0, "roughnessFactor": 0.5}})
    p, nrm, i, uv = grid(2.4, 1, (0.0, 1.2, 0.0), ((1, 0, 0), (0, 1, 0)))
    doc.mesh(p, nrm, i, m, uv0=uv)
    return doc.write((0.6, 1.8, 4.0), (0.0, 0.8, 0.0), 45)


def tiles(folder):
    """A tiled floor: a checker texture through KHR_texture_transform (offset, rotation, scale) on
    the second coordinate set, nearest filtering, mirrored in u and clamped in v."""
    doc = Doc(folder, "tiles")
    k = 16
    y, x = np.mgrid[0:k, 0:k]
    rgba = np.zeros((k, k, 4))
    checker = ((x // 4 + y // 4) % 2).astype(float)
    rgba[..., 0] = 40 + 200 * checker
    rgba[..., 1] = 60 + 120 * (x / k)
    rgba[..., 2] = 200 - 150 * checker
    rgba[..., 3] = 255
    t = doc.texture("checker", rgba, {"magFilter": 9728, "minFilter": 9728, "wrapS": 33648, "wrapT": 33071})
    info = {"index": t, "texCoord": 0, "extensions": {"KHR_texture_transform": {
        "offset": [0.2, -0.1], "rotation": 0.4, "scale": [3.0, 2.0], "texCoord": 1}}}
    doc.j["extensionsUsed"].append("KHR_texture_transform")
    m = doc.material({"name": "tiles", "pbrMetallicRoughness": {"baseColorTexture": info, "metallicFactor": 0,
                                                                 "roughnessFactor": 1}})
    p, nrm, i, uv = grid(8.0, 1)
    doc.mesh(p, nrm, i, m, uv0=np.full_like(uv, 0.37), uv1=uv * 0.5 + 0.1)
    s, sn, si, suv = grid(1.2, 1, (0.0, 0.6, 0.0), ((1, 0, 0), (0, 1, 0)))
    doc.mesh(s, sn, si, m, uv0=suv, uv1=suv)
    return doc.write((0.0, 2.5, 4.0), (0.0, 0.3, 0.0), 45)


def sphere(radius, center, nu=96, nv=48):
    """A UV sphere: positions, normals, indices (counter-clockwise from outside)."""
    th, ph = np.meshgrid(np.linspace(0, np.pi, nv + 1), np.linspace(0, 2 * np.pi, nu + 1), indexing="ij")
    n = np.stack([np.sin(th) * np.cos(ph), np.cos(th), -np.sin(th) * np.sin(ph)], -1).reshape(-1, 3)
    i = np.arange((nv + 1) * (nu + 1)).reshape(nv + 1, nu + 1)
    q = np.stack([i[:-1, :-1], i[1:, :-1], i[1:, 1:], i[:-1, :-1], i[1:, 1:], i[:-1, 1:]], -1).reshape(-1, 3)
    return np.float64(center) + radius * n, n, q


def amber(folder):
    """A glass sphere that absorbs inside (KHR_materials_transmission, KHR_materials_volume: amber
    over half its radius) on a ground."""
    doc = Doc(folder, "amber")
    ground(doc)
    m = doc.material({"name": "amber", "pbrMetallicRoughness": {"metallicFactor": 0, "roughnessFactor": 0},
                      "extensions": {"KHR_materials_transmission": {"transmissionFactor": 1},
                                     "KHR_materials_volume": {"thicknessFactor": 1.0, "attenuationDistance": 0.5,
                                                              "attenuationColor": [0.9, 0.55, 0.2]}}})
    doc.j["extensionsUsed"] += ["KHR_materials_transmission", "KHR_materials_volume"]
    p, n, i = sphere(0.8, (0.0, 0.8, 0.0))
    doc.mesh(p, n, i, m)
    return doc.write((0.0, 1.6, 4.0), (0.0, 0.6, 0.0), 35)


def coated(folder):
    """Three spheres on a ground: a rough red base under a glossy clear coat
    (KHR_materials_clearcoat), a weaker, tinted specular layer (KHR_materials_specular), a rough
    metal under half a coat."""
    doc = Doc(folder, "coated")
    ground(doc)
    doc.j["extensionsUsed"] += ["KHR_materials_clearcoat", "KHR_materials_specular"]
    for k, (pbr, ext) in enumerate([
        ({"baseColorFactor": [0.7, 0.08, 0.05, 1], "metallicFactor": 0, "roughnessFactor": 0.6},
         {"KHR_materials_clearcoat": {"clearcoatFactor": 1.0, "clearcoatRoughnessFactor": 0.05}}),
        ({"baseColorFactor": [0.1, 0.3, 0.6, 1], "metallicFactor": 0, "roughnessFactor": 0.3},
         {"KHR_materials_specular": {"specularFactor": 0.4, "specularColorFactor": [1.0, 0.6, 0.3]}}),
        ({"baseColorFactor": [0.9, 0.7, 0.3, 1], "metallicFactor": 1, "roughnessFactor": 0.5},
         {"KHR_materials_clearcoat": {"clearcoatFactor": 0.5, "clearcoatRoughnessFactor": 0.1}}),
    ]):
        m = doc.material({"name": f"coated{k}", "pbrMetallicRoughness": pbr, "extensions": ext})
        p, n, i = sphere(0.8, (2.0 * (k - 1), 0.8, 0.0))
        doc.mesh(p, n, i, m)
    return doc.write((0.0, 2.0, 6.5), (0.0, 0.6, 0.0), 35)


def frosted(folder):
    """Two spheres of rough glass (KHR_materials_transmission with roughness 0.15 and 0.5) on a
    ground."""
    doc = Doc(folder, "frosted")
    ground(doc)
    doc.j["extensionsUsed"] += ["KHR_materials_transmission"]
    for k, r in enumerate([0.15, 0.5]):
        m = doc.material({"name": f"frosted{k}", "pbrMetallicRoughness": {
            "baseColorFactor": [0.95, 0.95, 1.0, 1], "metallicFactor": 0, "roughnessFactor": r},
            "extensions": {"KHR_materials_transmission": {"transmissionFactor": 1}}})
        p, n, i = sphere(0.8, (2.0 * k - 1.0, 0.8, 0.0))
        doc.mesh(p, n, i, m)
    return doc.write((0.0, 1.8, 5.0), (0.0, 0.6, 0.0), 35)


def varnish(folder):
    """Two spheres of glass under layers on a ground (KHR_materials_transmission with
    KHR_materials_clearcoat and KHR_materials_sheen): clear glass under a rough coat, and tinted
    rough glass half under a smooth coat and under a blue sheen."""
    doc = Doc(folder, "varnish")
    ground(doc)
    doc.j["extensionsUsed"] += ["KHR_materials_transmission", "KHR_materials_clearcoat", "KHR_materials_sheen"]
    for k, (color, r, coat, coat_r, sheen) in enumerate([((1.0, 1.0, 1.0), 0.0, 1.0, 0.3, None),
                                                         ((0.9, 0.6, 0.3), 0.2, 0.5, 0.0, [0.3, 0.5, 1.0])]):
        ext = {"KHR_materials_transmission": {"transmissionFactor": 1},
               "KHR_materials_clearcoat": {"clearcoatFactor": coat, "clearcoatRoughnessFactor": coat_r}}
        if sheen:
            ext["KHR_materials_sheen"] = {"sheenColorFactor": sheen, "sheenRoughnessFactor": 0.5}
        m = doc.material({"name": f"varnish{k}", "pbrMetallicRoughness": {
            "baseColorFactor": [*color, 1], "metallicFactor": 0, "roughnessFactor": r}, "extensions": ext})
        p, n, i = sphere(0.8, (2.0 * k - 1.0, 0.8, 0.0))
        doc.mesh(p, n, i, m)
    return doc.write((0.0, 1.8, 5.0), (0.0, 0.6, 0.0), 35)


def velvet(folder):
    """Three spheres of cloth on a ground (KHR_materials_sheen): a white sheen of roughness 0.3 over
    a dark red base, a tinted rough sheen over a coated blue base (the sheen above the coat), a
    strong sheen of roughness 0.6 over a black base."""
    doc = Doc(folder, "velvet")
    ground(doc)
    doc.j["extensionsUsed"] += ["KHR_materials_sheen", "KHR_materials_clearcoat"]
    for k, (pbr, ext) in enumerate([
        ({"baseColorFactor": [0.3, 0.02, 0.03, 1], "metallicFactor": 0, "roughnessFactor": 0.8},
         {"KHR_materials_sheen": {"sheenColorFactor": [1.0, 1.0, 1.0], "sheenRoughnessFactor": 0.3}}),
        ({"baseColorFactor": [0.05, 0.1, 0.4, 1], "metallicFactor": 0, "roughnessFactor": 0.5},
         {"KHR_materials_sheen": {"sheenColorFactor": [1.0, 0.7, 0.3], "sheenRoughnessFactor": 0.8},
          "KHR_materials_clearcoat": {"clearcoatFactor": 0.5, "clearcoatRoughnessFactor": 0.2}}),
        ({"baseColorFactor": [0.0, 0.0, 0.0, 1], "metallicFactor": 0, "roughnessFactor": 1.0},
         {"KHR_materials_sheen": {"sheenColorFactor": [0.6, 0.8, 1.0], "sheenRoughnessFactor": 0.6}}),
    ]):
        m = doc.material({"name": f"velvet{k}", "pbrMetallicRoughness": pbr, "extensions": ext})
        p, n, i = sphere(0.8, (2.0 * (k - 1), 0.8, 0.0))
        doc.mesh(p, n, i, m)
    return doc.write((0.0, 2.0, 6.5), (0.0, 0.6, 0.0), 35)


def haze(folder):
    """Three spheres partly of glass on a ground (KHR_materials_transmission below 1, or with metal):
    half smooth glass over a pale diffuse base, a rough gold half metal and half glass, 80% rough
    tinted glass."""
    doc = Doc(folder, "haze")
    ground(doc)
    doc.j["extensionsUsed"] += ["KHR_materials_transmission"]
    for k, (pbr, t) in enumerate([
        ({"baseColorFactor": [0.9, 0.9, 0.9, 1], "metallicFactor": 0, "roughnessFactor": 0}, 0.5),
        ({"baseColorFactor": [0.9, 0.7, 0.3, 1], "metallicFactor": 0.5, "roughnessFactor": 0.3}, 1.0),
        ({"baseColorFactor": [0.2, 0.6, 0.9, 1], "metallicFactor": 0, "roughnessFactor": 0.2}, 0.8),
    ]):
        m = doc.material({"name": f"haze{k}", "pbrMetallicRoughness": pbr,
                          "extensions": {"KHR_materials_transmission": {"transmissionFactor": t}}})
        p, n, i = sphere(0.8, (2.0 * (k - 1), 0.8, 0.0))
        doc.mesh(p, n, i, m)
    return doc.write((0.0, 2.0, 6.5), (0.0, 0.6, 0.0), 35)


def lustre(folder):
    """Three spheres of glass whose reflection the specular colour tints (KHR_materials_transmission,
    KHR_materials_specular, KHR_materials_ior) on a ground: smooth glass of IOR 2 reflecting red,
    rough glass of IOR 1.8 reflecting blue, and half rough glass of IOR 1.6 over a pale base
    reflecting orange."""
    doc = Doc(folder, "lustre")
    ground(doc)
    doc.j["extensionsUsed"] += ["KHR_materials_transmission", "KHR_materials_specular", "KHR_materials_ior"]
    for k, (color, r, t, ior, tint) in enumerate([((1.0, 1.0, 1.0), 0.0, 1.0, 2.0, [1.0, 0.3, 0.05]),
                                                  ((0.9, 0.95, 1.0), 0.3, 1.0, 1.8, [0.1, 0.5, 1.0]),
                                                  ((0.8, 0.8, 0.8), 0.2, 0.5, 1.6, [1.0, 0.6, 0.2])]):
        ext = {"KHR_materials_transmission": {"transmissionFactor": t}, "KHR_materials_ior": {"ior": ior},
               "KHR_materials_specular": {"specularColorFactor": tint}}
        m = doc.material({"name": f"lustre{k}", "pbrMetallicRoughness": {
            "baseColorFactor": [*color, 1], "metallicFactor": 0, "roughnessFactor": r}, "extensions": ext})
        p, n, i = sphere(0.8, (2.0 * (k - 1), 0.8, 0.0))
        doc.mesh(p, n, i, m)
    return doc.write((0.0, 2.0, 6.5), (0.0, 0.6, 0.0), 35)


def peel(folder):
    """Two coated upright panels on a ground, reflecting the horizon (KHR_materials_clearcoat's
    clearcoatNormalTexture): a glossy coat over a rough dark red base, the coat's own normal map an
    egg-box of bumps up to about 20 degrees, the base flat; on the second panel the coat at half
    weight under a blue sheen."""
    doc = Doc(folder, "peel")
    ground(doc)
    k = 64
    y, x = (np.mgrid[0:k, 0:k] + 0.5) / k
    f = 2 * np.pi * 4
    dx, dy = 0.35 * np.cos(f * x) * np.sin(f * y), 0.35 * np.sin(f * x) * np.cos(f * y)
    n = np.stack([-dx, dy, np.ones_like(dx)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    rgba = np.concatenate([np.round((n + 1) / 2 * 255), np.full((k, k, 1), 255)], -1)
    t = doc.texture("bumps", rgba)
    doc.j["extensionsUsed"] += ["KHR_materials_clearcoat", "KHR_materials_sheen"]
    for j, ext in enumerate([
        {"KHR_materials_clearcoat": {"clearcoatFactor": 1.0, "clearcoatRoughnessFactor": 0.05,
                                     "clearcoatNormalTexture": {"index": t, "scale": 1.0}}},
        {"KHR_materials_clearcoat": {"clearcoatFactor": 0.5, "clearcoatRoughnessFactor": 0.1,
                                     "clearcoatNormalTexture": {"index": t, "scale": 0.8}},
         "KHR_materials_sheen": {"sheenColorFactor": [0.3, 0.5, 1.0], "sheenRoughnessFactor": 0.5}},
    ]):
        m = doc.material({"name": f"peel{j}", "pbrMetallicRoughness": {
            "baseColorFactor": [0.1, 0.02, 0.02, 1], "metallicFactor": 0, "roughnessFactor": 0.6}, "extensions": ext})
        lean = 0.0
        up = (0.0, np.cos(lean), -np.sin(lean))
        p, nrm, i, uv = grid(1.8, 8, (2.1 * j - 1.05, 0.85, 0.0), ((1, 0, 0), up))
        doc.mesh(p, nrm, i, m, uv0=uv)
    return doc.write((0.0, 1.6, 4.5), (0.0, 0.7, 0.0), 40)


ASSETS = {"leaves": leaves, "veil": veil, "tiles": tiles, "amber": amber, "coated": coated, "frosted": frosted,
          "velvet": velvet, "haze": haze, "peel": peel, "varnish": varnish, "lustre": lustre}


def write_asset(name, folder):
    return ASSETS[name](folder)
