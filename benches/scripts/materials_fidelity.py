#!/usr/bin/env python3
"""Fidelity of glTF PBR materials against Blender Cycles.

Builds test assets with Blender as a library (Principled BSDFs exported by Blender's glTF
exporter), renders each in Cycles from the .glb as Blender's importer reads it (the reference, at
--ref-spp, and at --spp) and in Phitrace, and prints per asset: the ratio of the image means, and
the relative RMSE at --spp against Cycles' converged image for Phitrace and for Cycles itself.

Usage, from the repository root, in the environment of `benches/scripts/noise.py`:

    cargo build --release
    python benches/scripts/materials_fidelity.py [--res 160x96] [--spp 64] [--ref-spp 2048]
        [--assets spheres,textured] [--keep DIR]
    python benches/scripts/materials_fidelity.py --speed --res 480x288 --assets textured,coated

Assets:
- `spheres`: a row of five spheres, metallic x roughness (0, 0.2), (0, 0.6), (1, 0.2), (1, 0.6),
  (0.5, 0.4), on a diffuse ground, under a constant sky.
- `textured`: a plane whose metallic and roughness come from one texture (Blender's Separate Color
  node, exported as glTF's metallicRoughnessTexture) and whose normals from a normal map
  (exported as normalTexture), under a constant sky.
- `leaves`, `veil`, `tiles`, `amber`, `coated`, `frosted`, `velvet`, `haze`, `peel`, `varnish`,
  `lustre`: glTF files written directly, as third-party assets are
  (`gltf_assets.py`): leaf cards cut out by an alpha mask; a blended veil over a ground coloured
  by its vertex colours; a floor textured through KHR_texture_transform on the second
  coordinate set with a nearest, mirrored and clamped sampler; a glass sphere that absorbs
  inside (KHR_materials_volume); spheres with a clear coat and a tinted, weaker specular layer
  (KHR_materials_clearcoat, KHR_materials_specular); spheres of rough glass; spheres of cloth
  (KHR_materials_sheen, one under a clear coat); spheres partly of glass (transmission below 1,
  or with metal); panels whose clear coat has its own normal map; glass under a clear coat and a
  sheen; glass whose reflection a specular colour tints (KHR_materials_specular).
"""
import argparse
import os
import re
import subprocess
import sys
import tempfile

import numpy as np

from gltf_assets import ASSETS, write_asset
from noise import CYCLES_SCRIPT, PHITRACE, read_exr, rel_rmse

BUILD_SCRIPT = r"""
import math, sys, bpy, numpy as np
asset, out = sys.argv[1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
sc = bpy.context.scene

def principled(name, color, metallic, roughness):
    m = bpy.data.materials.new(name); m.use_nodes = True
    b = m.node_tree.nodes["Principled BSDF"]
    b.inputs["Base Color"].default_value = (*color, 1.0)
    b.inputs["Metallic"].default_value = metallic
    b.inputs["Roughness"].default_value = roughness
    return m, b

def add(obj, mat):
    obj.data.materials.append(mat)

ground, _ = principled("ground", (0.5, 0.5, 0.5), 0.0, 0.5)
if asset == "spheres":
    bpy.ops.mesh.primitive_plane_add(size=20, location=(0, 0, 0)); add(bpy.context.object, ground)
    for k, (m, r, c) in enumerate([(0, 0.2, (0.8, 0.2, 0.1)), (0, 0.6, (0.2, 0.5, 0.8)), (1, 0.2, (0.95, 0.64, 0.54)),
                                   (1, 0.6, (0.9, 0.9, 0.9)), (0.5, 0.4, (0.9, 0.7, 0.2))]):
        bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=0.9, location=(2.0 * (k - 2), 0, 0.9))
        bpy.ops.object.shade_smooth()
        add(bpy.context.object, principled(f"m{m}r{r}", c, m, r)[0])
    cam_from, cam_at, fov = (0, -9, 4), (0, 0, 0.7), 32
else:
    bpy.ops.mesh.primitive_plane_add(size=4, location=(0, 0, 0))
    plane = bpy.context.object
    mat, b = principled("textured", (0.8, 0.8, 0.8), 0.0, 0.5)
    nt = mat.node_tree
    n = 256
    y, x = np.mgrid[0:n, 0:n] / n
    # Metallic in B (stripes), roughness in G (a ramp), as glTF packs them.
    mr = np.zeros((n, n, 4), np.float32); mr[..., 3] = 1
    mr[..., 1] = 0.15 + 0.8 * x
    mr[..., 2] = (np.floor(y * 4) % 2).astype(np.float32)
    # A normal map of bumps: the gradient of a height field.
    h = 0.5 * np.sin(2 * np.pi * 4 * x) * np.sin(2 * np.pi * 4 * y)
    gx, gy = np.gradient(h, 1.0 / n)
    nm = np.stack([-gx * 0.05, -gy * 0.05, np.ones_like(h)], -1)
    nm /= np.linalg.norm(nm, axis=-1, keepdims=True)
    nrm = np.concatenate([(nm + 1) / 2, np.ones((n, n, 1))], -1).astype(np.float32)
    for name, data in (("mr", mr), ("normal", nrm)):
        img = bpy.data.images.new(name, n, n, alpha=True, float_buffer=False)
        img.colorspace_settings.name = "Non-Color"
        img.pixels.foreach_set(np.flipud(data).ravel())
        img.filepath_raw = f"{out}.{name}.png"; img.file_format = "PNG"; img.save()
    tex_mr = nt.nodes.new("ShaderNodeTexImage"); tex_mr.image = bpy.data.images["mr"]
    sep = nt.nodes.new("ShaderNodeSeparateColor")
    nt.links.new(tex_mr.outputs["Color"], sep.inputs["Color"])
    nt.links.new(sep.outputs["Green"], b.inputs["Roughness"])
    nt.links.new(sep.outputs["Blue"], b.inputs["Metallic"])
    tex_n = nt.nodes.new("ShaderNodeTexImage"); tex_n.image = bpy.data.images["normal"]
    nmap = nt.nodes.new("ShaderNodeNormalMap")
    nt.links.new(tex_n.outputs["Color"], nmap.inputs["Color"])
    nt.links.new(nmap.outputs["Normal"], b.inputs["Normal"])
    add(plane, mat)
    cam_from, cam_at, fov = (0, -4.5, 3.5), (0, 0, 0), 40
bpy.ops.export_scene.gltf(filepath=out, export_format="GLB", export_cameras=False, export_lights=False)
# Camera and sky in glTF's frame (y up): Blender (x, y, z) -> (x, z, -y).
yup = lambda v: (v[0], v[2], -v[1])
with open(out.replace(".glb", ".toml"), "w") as f:
    f.write(f'model = "{out.split("/")[-1]}"\n[camera]\nlook_from = {list(yup(cam_from))}\nlook_at = {list(yup(cam_at))}\n')
    f.write(f'up = [0.0, 1.0, 0.0]\nfov = {fov}\n[environment]\ncolor = [1.0, 1.0, 1.0]\n')
"""


def read_camera(toml_path):
    import tomllib

    with open(toml_path, "rb") as f:
        return tomllib.load(f)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--res", default="160x96")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--ref-spp", type=int, default=2048)
    ap.add_argument("--assets", default="spheres,textured,leaves,veil,tiles,amber,coated,frosted,velvet,haze,peel,varnish,lustre")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--keep", help="keep the assets and images in this folder")
    ap.add_argument("--speed", action="store_true",
                    help="instead: Msamples/s of both at --res and --spp, three interleaved rounds "
                         "(Cycles' render call, Phitrace's sampling time)")
    a = ap.parse_args()
    w, h = map(int, a.res.split("x"))
    if a.speed:
        print("| asset | round | Phitrace Msamples/s | Cycles Msamples/s | ratio |")
        print("|---|---|---|---|---|")
    else:
        print("| asset | Phitrace mean / Cycles mean | Phitrace rel. RMSE | Cycles rel. RMSE | ratio |")
        print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        work = a.keep or tmp
        os.makedirs(work, exist_ok=True)
        for asset in a.assets.split(","):
            if asset in ASSETS:
                toml = write_asset(asset, work)
                glb = toml.replace(".toml", ".gltf")
            else:
                glb = os.path.join(work, f"{asset}.glb")
                subprocess.run([sys.executable, "-c", BUILD_SCRIPT, asset, glb], check=True, stdout=subprocess.DEVNULL)
                toml = glb.replace(".glb", ".toml")
            spec = read_camera(toml)
            cam, sky = spec["camera"], spec["environment"]["color"]

            def cycles(spp, tag, timed=False):
                out = os.path.join(work, f"{asset}-cycles-{tag}.exr")
                # Cycles renders square pixels of the image size given; the script takes one size.
                args = [glb, out, a.res, str(spp), "TABULATED_SOBOL", str(a.threads)]
                args += [",".join(map(str, v)) for v in (cam["look_from"], cam["look_at"], sky)] + [str(cam["fov"])]
                run = subprocess.run([sys.executable, "-c", CYCLES_SCRIPT, *args], check=True, capture_output=True,
                                     text=True)
                if timed:
                    seconds = float(re.search(rf"render seconds {spp} ([0-9.]+)", run.stdout).group(1))
                    return w * h * spp / seconds / 1e6
                return read_exr(out)

            def phitrace(spp, tag, timed=False):
                out = os.path.join(work, f"{asset}-phitrace-{tag}.exr")
                cmd = [PHITRACE, "render", toml, "--res", a.res, "--samples", str(spp)]
                cmd += ["--bounces", "8", "--device", f"cpu:{a.threads}", "-o", out]
                run = subprocess.run(cmd if timed else cmd + ["-q"], check=True, capture_output=True, text=True)
                if timed:
                    return float(re.search(r"([0-9.]+) Msamples/s ->", run.stdout + run.stderr).group(1))
                return read_exr(out)

            if a.speed:
                for r in range(3):
                    c, p = cycles(a.spp, "speed", timed=True), phitrace(a.spp, "speed", timed=True)
                    print(f"| {asset} | {r + 1} | {p:.3f} | {c:.3f} | {p / c:.2f} |", flush=True)
                continue

            ref = cycles(a.ref_spp, "ref")
            c, p = cycles(a.spp, "n"), phitrace(a.spp, "n")
            pr = phitrace(a.ref_spp, "ref")
            ep, ec = rel_rmse(p, ref), rel_rmse(c, ref)
            print(f"| {asset} | {pr.mean() / ref.mean():.4f} | {ep:.4f} | {ec:.4f} | {ep / ec:.2f} |", flush=True)


if __name__ == "__main__":
    main()
