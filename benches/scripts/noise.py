#!/usr/bin/env python3
"""Noise at equal samples: Phitrace's samplers against Mitsuba 3's and Blender Cycles'.

For each scene and renderer: relative RMSE (RMS error over the mean) of renders at 8 to 1024
samples per pixel against that renderer's own converged image, written as a CSV and plotted
log-log (error against samples) as one PNG per scene.

Usage, from the repository root, in a Python environment with `mitsuba`, `bpy==5.0.1`,
`numpy` and `matplotlib` (see docs/benchmarks.md for the install line):

    cargo build --release
    python benches/scripts/noise.py --out docs/noise [--res 128] [--ref-spp 8192]
        [--scenes sphere,cornell] [--renderers phitrace,mitsuba,cycles] [--seeds 3] [--threads 2]
        [--detail 1]

Scenes: `sphere` (builtin:sphere, a 1M-triangle diffuse sphere of albedo 0.6 under a constant
white sky: the same mesh for every renderer, through `phitrace export`), `sphere-hdr` (that sphere
under tatra's 1024 x 512 sky map with its sun), `sphere-metal` (that sphere under the map as a
rough metal: glTF metallic 1, roughness 0.3; Mitsuba's GGX `roughconductor`) and `cornell`
(builtin:cornell, the same exported glTF for every renderer: Mitsuba's shapes from its meshes); any other built-in
scene (`tatra`: textures, glass and an HDR map; `tatra-2.6M`: tatra at twice the detail) for Phitrace
and Cycles (`--renderers phitrace,cycles`). Each renderer renders
8 bounces (Mitsuba `max_depth` 9, Cycles' Max Bounces 7), a box filter one pixel wide, no adaptive
sampling. The error at a count is the root of the mean squared error of `--seeds` renders (seeds 0,
1, ...) over the reference's mean; the reference has a seed of its own (`REF_SEED`), so that no
render shares samples with it; `rel_rmse_trimmed` is the same without each render's 0.1% of
pixels of the largest error (glass's caustics decide the plain one; plotted apart where a scene has
it). The CSV's rows of the scenes and renderers measured are replaced; the others stay.
"""
import argparse
import csv
import json
import os
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np

COUNTS = [8, 16, 32, 64, 100, 128, 256, 1024]
# The binary measured (`PHITRACE=path` to measure another build).
PHITRACE = os.environ.get("PHITRACE", os.path.join("target", "release", "phitrace"))

# The references' seed: a render at seed s < REF_SEED shares no samples with the reference (a
# low-discrepancy sequence at one seed is a prefix of the same sequence at more samples).
REF_SEED = 1000


def rel_rmse(img, ref):
    return float(np.sqrt(np.mean((img - ref) ** 2)) / np.mean(ref))


def trimmed_mean(values):
    """The mean of `values` without its largest 0.1% (at least one)."""
    return float(np.sort(values)[: values.size - max(1, values.size // 1000)].mean())


def rel_rmse_of(imgs, ref):
    """The root of the mean squared error of several renders, over the reference's mean, and the
    same without each render's 0.1% of pixels of the largest squared error (at least one: the rare
    bright paths of caustics, which decide a plain RMSE on scenes with glass)."""
    plain, trimmed = [], []
    for img in imgs:
        sq = np.mean((img - ref) ** 2, axis=-1).ravel()
        plain.append(sq.mean())
        trimmed.append(trimmed_mean(sq))
    mean = np.mean(ref)
    return float(np.sqrt(np.mean(plain)) / mean), float(np.sqrt(np.mean(trimmed)) / mean)


def read_exr(path):
    """RGB of a float EXR as a float64 array (through Mitsuba's loader)."""
    import mitsuba as mi

    bmp = mi.Bitmap(path).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False)
    return np.array(bmp, dtype=np.float64)


def read_toml(path):
    import tomllib

    with open(path, "rb") as f:
        return tomllib.load(f)


class Phitrace:
    name = "phitrace"
    samplers = ["sobol-owen", "sobol-cp"]

    def __init__(self, scene, work, a):
        self.scene, self.work, self.a = f"builtin:{source_of(scene)[0]}", work, a
        self.detail = a.detail * source_of(scene)[1]
        if scene in MAPPED:
            self.scene = os.path.join(work, f"{scene}.toml")

    def render(self, sampler, spp, seed):
        out = os.path.join(self.work, f"p-{sampler}-{spp}.exr")
        cmd = [PHITRACE, "render", self.scene, "--res", f"{self.a.res}x{self.a.res}", "--samples", str(spp)]
        cmd += ["--bounces", "8", "--sampler", sampler, "--seed", str(seed), "--device", f"cpu:{self.a.threads}"]
        cmd += ["-q", "-o", out]
        if self.scene.startswith("builtin:"):
            cmd += ["--detail", str(self.detail)]
        subprocess.run(cmd, check=True)
        return read_exr(out), spp


class Mitsuba:
    name = "mitsuba"
    samplers = ["independent", "stratified", "multijitter", "ldsampler", "orthogonal"]

    def __init__(self, scene, work, a):
        import drjit as dr
        import mitsuba as mi

        mi.set_variant("llvm_ad_rgb")
        dr.set_thread_count(a.threads)
        self.mi, self.scene, self.a = mi, scene, a
        self.export = read_toml(os.path.join(work, f"{scene}.toml"))
        self.camera = self.export["camera"]
        if scene == "cornell":
            self.shapes = mitsuba_shapes(os.path.join(work, f"{scene}.glb"))
        else:
            self.ply = os.path.join(work, f"{scene}.ply")
            glb_to_ply(os.path.join(work, f"{scene}.glb"), self.ply)

    def render(self, sampler, spp, seed):
        mi = self.mi
        film = {"type": "hdrfilm", "width": self.a.res, "height": self.a.res, "rfilter": {"type": "box"}}
        sampler_dict = {"type": sampler, "sample_count": spp}
        if self.scene == "cornell":
            d = {"type": "scene", "integrator": {"type": "path", "max_depth": 9}}
            d["sensor"] = mitsuba_sensor(mi, self.camera, film, sampler_dict)
            d.update(self.shapes)
        else:
            c = self.camera
            d = {
                "type": "scene",
                "integrator": {"type": "path", "max_depth": 9},
                "sensor": mitsuba_sensor(mi, c, film, sampler_dict),
                "sky": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
                "mesh": {"type": "ply", "filename": self.ply, "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.6}}},
            }
            if self.scene == "sphere-metal":
                d["mesh"]["bsdf"] = mitsuba_metal()
            if self.scene in MAPPED:
                # The map in Blender's orientation (see side_by_side.py): a quarter turn about y.
                turn = mi.ScalarTransform4f([[0, 0, 1, 0], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]])
                d["sky"] = {"type": "envmap", "filename": self.export["environment"]["file"], "to_world": turn}
        s = mi.load_dict(d)
        taken = s.sensors()[0].sampler().sample_count()
        return np.array(mi.render(s, spp=taken, seed=seed), dtype=np.float64), taken


def mitsuba_sensor(mi, camera, film, sampler):
    """Mitsuba's perspective camera for an exported scene file's `[camera]` table."""
    c = camera
    return {
        "type": "perspective",
        "fov": c["fov"],
        "fov_axis": "y",
        "to_world": mi.ScalarTransform4f().look_at(origin=c["look_from"], target=c["look_at"], up=c["up"]),
        "film": film,
        "sampler": sampler,
    }


class Cycles:
    name = "cycles"
    samplers = ["TABULATED_SOBOL", "BLUE_NOISE"]

    def __init__(self, scene, work, a):
        self.glb = os.path.join(work, f"{scene}.glb")
        self.export = read_toml(os.path.join(work, f"{scene}.toml"))
        self.work, self.a = work, a

    def render(self, sampler, spp, seed):
        out = os.path.join(self.work, f"c-{sampler}-{spp}.exr")
        c, env = self.export["camera"], self.export["environment"]
        if "file" in env:
            # An equirectangular map in Blender's orientation, as Phitrace reads it.
            assert env.get("rotation", 0.0) == 0.0, "rotated maps are not passed to Cycles"
            sky = f"file:{env.get('strength', 1.0)}:{os.path.join(self.work, env['file'])}"
        else:
            sky = ",".join(map(str, env["color"]))
        args = [self.glb, out, str(self.a.res), str(spp), sampler, str(self.a.threads)]
        args += [",".join(map(str, v)) for v in (c["look_from"], c["look_at"])] + [sky, str(c["fov"]), str(seed)]
        subprocess.run([sys.executable, "-c", CYCLES_SCRIPT, *args], check=True, stdout=subprocess.DEVNULL)
        return read_exr(out), spp


# Run in a child process: bpy keeps state between renders. Arguments: glb, out, res (N or WxH), spp,
# pattern, threads, look_from, look_at, sky (r,g,b or file:strength:path), fov, and optionally seed
# and "timed": render once at 1 sample and then at spp, printing each render call's seconds.
# Filter Glossy is off (Blender's default 1.0 widens glossy lobes after a diffuse bounce: a bias).
# Max Bounces 7: Cycles counts the bounces after the first scattering event (its 0 is direct light
# alone), so its 7 is Phitrace's 8 (and Mitsuba's max_depth 9): the same paths.
CYCLES_SCRIPT = r"""
import math, sys, time, bpy
from mathutils import Vector
glb, out, res, spp, pattern, threads, frm, at, sky, fov = sys.argv[1:11]
seed = int(sys.argv[11]) if len(sys.argv) > 11 else 0
timed = sys.argv[12:13] == ["timed"]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=glb)
sc = bpy.context.scene
v = lambda s: Vector([float(x) for x in s.split(",")])
to_bl = lambda p: Vector((p.x, -p.z, p.y))
cam_d = bpy.data.cameras.new("cam"); cam_d.sensor_fit = "VERTICAL"; cam_d.angle_y = math.radians(float(fov))
cam = bpy.data.objects.new("cam", cam_d); sc.collection.objects.link(cam)
p, t = to_bl(v(frm)), to_bl(v(at))
cam.location = p; cam.rotation_euler = (t - p).to_track_quat("-Z", "Y").to_euler(); sc.camera = cam
w = bpy.data.worlds.new("w"); sc.world = w; w.use_nodes = True
bg = w.node_tree.nodes["Background"]
if sky.startswith("file:"):
    _, strength, path = sky.split(":", 2)
    env = w.node_tree.nodes.new("ShaderNodeTexEnvironment")
    env.image = bpy.data.images.load(path); env.interpolation = "Linear"
    w.node_tree.links.new(env.outputs["Color"], bg.inputs["Color"])
    bg.inputs["Strength"].default_value = float(strength)
else:
    bg.inputs["Color"].default_value = (*v(sky), 1.0)
sc.render.engine = "CYCLES"; c = sc.cycles
c.device = "CPU"; c.samples = int(spp); c.use_adaptive_sampling = False; c.use_denoising = False
c.sampling_pattern = pattern; c.seed = seed
c.max_bounces = c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = 7
c.blur_glossy = 0.0; c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
c.pixel_filter_type = "BOX"; c.filter_width = 1.0
w, _, h = res.partition("x")
sc.render.resolution_x, sc.render.resolution_y = int(w), int(h or w); sc.render.resolution_percentage = 100
sc.render.threads_mode = "FIXED"; sc.render.threads = int(threads)
sc.view_settings.view_transform = "Standard"
sc.render.image_settings.file_format = "OPEN_EXR"; sc.render.image_settings.color_depth = "32"
sc.render.filepath = out
if timed:
    c.samples = 1; t0 = time.perf_counter(); bpy.ops.render.render(write_still=False)
    print("render seconds 1", time.perf_counter() - t0); c.samples = int(spp)
t0 = time.perf_counter(); bpy.ops.render.render(write_still=True)
print("render seconds", spp, time.perf_counter() - t0)
"""


def glb_primitives(glb):
    """Every primitive of a binary glTF whose nodes carry no transforms (as `phitrace export` writes
    them): (positions, normals, u32 indices, material) each, in the file's order."""
    b = open(glb, "rb").read()
    n = struct.unpack_from("<I", b, 12)[0]
    doc, binary = json.loads(b[20 : 20 + n]), b[20 + n + 8 :]
    meshes = [node for node in doc["nodes"] if "mesh" in node]
    assert all(k in ("mesh", "name") for node in meshes for k in node), "node transforms are not read"

    def accessor(i, dtype, comps):
        a = doc["accessors"][i]
        view = doc["bufferViews"][a["bufferView"]]
        at = view.get("byteOffset", 0) + a.get("byteOffset", 0)
        return np.frombuffer(binary, dtype=dtype, count=a["count"] * comps, offset=at).reshape(a["count"], comps)

    for mesh in doc["meshes"]:
        for prim in mesh["primitives"]:
            pos = accessor(prim["attributes"]["POSITION"], np.float32, 3)
            nrm = accessor(prim["attributes"]["NORMAL"], np.float32, 3)
            idx = accessor(prim["indices"], np.uint32, 1).reshape(-1, 3)
            yield pos, nrm, idx, doc["materials"][prim.get("material", 0)]


def write_ply(ply, pos, nrm, idx):
    """A triangle mesh with vertex normals as a binary PLY."""
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(pos)}\n" + "".join(f"property float {c}\n" for c in ("x", "y", "z", "nx", "ny", "nz"))
        + f"element face {len(idx)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    faces = np.zeros(len(idx), dtype=[("n", "u1"), ("i", "<i4", 3)])
    faces["n"], faces["i"] = 3, idx
    with open(ply, "wb") as f:
        f.write(header.encode())
        f.write(np.hstack([pos, nrm]).astype("<f4").tobytes())
        f.write(faces.tobytes())


def glb_to_ply(glb, ply):
    """The first mesh of a binary glTF (positions, normals, u32 indices) as a binary PLY."""
    pos, nrm, idx, _ = next(glb_primitives(glb))
    write_ply(ply, pos, nrm, idx)


def mitsuba_shapes(glb):
    """The diffuse and emissive surfaces of an exported glTF (Phitrace's Cornell box) as Mitsuba
    shapes: one PLY per primitive beside the file, a `diffuse` BSDF of its base colour, and an
    `area` emitter of emissive factor x strength where it emits (one-sided, as in the file)."""
    shapes = {}
    for i, (pos, nrm, idx, m) in enumerate(glb_primitives(glb)):
        ply = glb.replace(".glb", f".{i}.ply")
        write_ply(ply, pos, nrm, idx)
        colour = m.get("pbrMetallicRoughness", {}).get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])[:3]
        shape = {"type": "ply", "filename": ply, "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": colour}}}
        strength = m.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
        emission = [c * strength for c in m.get("emissiveFactor", [0.0, 0.0, 0.0])]
        if max(emission) > 0.0:
            shape["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": emission}}
        shapes[f"shape{i}"] = shape
    return shapes


def tatra_sky(work, detail):
    """Tatra's HDR sky map with its sun, exported once into `work/sky`: 1024 x 512 from detail 0.5,
    256 x 128 below. Returns the map's path."""
    sky = os.path.join(work, "sky", "tatra-env.exr")
    if not os.path.exists(sky):
        os.makedirs(os.path.dirname(sky), exist_ok=True)
        export = [PHITRACE, "export", "builtin:tatra", "-o", os.path.join(os.path.dirname(sky), "tatra.glb")]
        subprocess.run(export + ["--detail", str(detail)], check=True, stdout=subprocess.DEVNULL)
    return sky


# The scenes of the exported sphere under tatra's sky map: diffuse, and as a rough metal.
MAPPED = ("sphere-hdr", "sphere-metal")


def source_of(scene):
    """The built-in scene a scene of this script is made from, and the scale of its detail:
    `tatra-2.6M` is tatra at twice the detail (2.7M triangles at --detail 1)."""
    if scene in MAPPED:
        return "sphere", 1.0
    if scene == "tatra-2.6M":
        return "tatra", 2.0
    return scene, 1.0

# The metal of `sphere-metal` (glTF), and Mitsuba's GGX conductor of it (alpha = roughness^2).
METAL = {"baseColorFactor": [0.95, 0.64, 0.54, 1.0], "metallicFactor": 1.0, "roughnessFactor": 0.3}


def mitsuba_metal():
    colour = METAL["baseColorFactor"][:3]
    return {"type": "roughconductor", "distribution": "ggx", "alpha": METAL["roughnessFactor"] ** 2,
            "material": "none", "specular_reflectance": {"type": "rgb", "value": colour}}


def glb_with_material(src, dst, pbr):
    """A copy of a binary glTF whose every material has the metallic-roughness factors `pbr`."""
    b = open(src, "rb").read()
    n = struct.unpack_from("<I", b, 12)[0]
    doc, rest = json.loads(b[20 : 20 + n]), b[20 + n :]
    for m in doc.get("materials", []):
        m["pbrMetallicRoughness"] = dict(pbr)
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    head = struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(text) + len(rest)) + struct.pack("<II", len(text), 0x4E4F534A)
    with open(dst, "wb") as f:
        f.write(head + text + rest)


def sky_hdr(work, scene):
    """Point `scene.toml` (the exported sphere) at tatra's 1024 x 512 sky map; `sphere-metal`'s
    sphere becomes the metal."""
    sky = tatra_sky(work, 0.5)
    toml = os.path.join(work, f"{scene}.toml")
    if scene == "sphere-metal":
        glb = os.path.join(work, f"{scene}.glb")
        glb_with_material(glb, glb, METAL)
    text = open(toml).read().split("[environment]")[0]
    with open(toml, "w") as f:
        f.write(text + f'[environment]\nfile = "{sky}"\nstrength = 1.0\n')


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="docs/noise")
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--ref-spp", type=int, default=8192)
    ap.add_argument("--scenes", default="sphere,cornell")
    ap.add_argument("--renderers", default="phitrace,mitsuba,cycles")
    ap.add_argument("--seeds", type=int, default=3, help="renders per sample count, seeds 0, 1, ...")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--detail", type=float, default=1.0, help="scale of the procedural meshes (tatra, bones)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    rows = []
    for scene in a.scenes.split(","):
        with tempfile.TemporaryDirectory() as work:
            glb = os.path.join(work, f"{scene}.glb")
            source, scale = source_of(scene)
            export = [PHITRACE, "export", f"builtin:{source}", "-o", glb, "--detail", str(a.detail * scale)]
            subprocess.run(export, check=True, stdout=subprocess.DEVNULL)
            if scene in MAPPED:
                sky_hdr(work, scene)
            for kind in (Phitrace, Mitsuba, Cycles):
                if kind.name not in a.renderers.split(","):
                    continue
                r = kind(scene, work, a)
                t = time.perf_counter()
                # The converged image: the renderer's first sampler at --ref-spp.
                ref, _ = r.render(r.samplers[0], a.ref_spp, REF_SEED)
                print(f"{scene} {r.name} reference {a.ref_spp} spp: {time.perf_counter() - t:.0f} s", flush=True)
                for sampler in r.samplers:
                    for spp in COUNTS:
                        renders = [r.render(sampler, spp, seed) for seed in range(a.seeds)]
                        taken = renders[0][1]
                        e, trimmed = rel_rmse_of([img for img, _ in renders], ref)
                        rows.append((scene, r.name, sampler, spp, taken, e, trimmed))
                        print(f"{scene} {r.name} {sampler} {taken} spp: relative RMSE {e:.5f} ({trimmed:.5f})", flush=True)
    # The rows of the scenes and renderers not measured now stay.
    path = os.path.join(a.out, "noise.csv")
    measured = {(s, r) for s in a.scenes.split(",") for r in a.renderers.split(",")}
    if os.path.exists(path):
        with open(path, newline="") as f:
            kept = [r for r in list(csv.reader(f))[1:] if (r[0], r[1]) not in measured]
        trimmed = lambda r: float(r[6]) if len(r) > 6 and r[6] else ""
        rows = [(r[0], r[1], r[2], int(r[3]), int(r[4]), float(r[5]), trimmed(r)) for r in kept] + rows
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["scene", "renderer", "sampler", "spp_asked", "spp_taken", "rel_rmse", "rel_rmse_trimmed"])
        w.writerows(rows)
    plot(rows, a.out)


def plot(rows, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = [(scene, 5, "") for scene in sorted({r[0] for r in rows})]
    # A scene whose rows all have the trimmed error (glass: its caustics decide the plain one) gets
    # a second plot of it.
    figures += [(s, 6, "-trimmed") for s, _, _ in figures if all(r[6] != "" for r in rows if r[0] == s)]
    for scene, column, suffix in figures:
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for renderer, sampler in sorted({(r[1], r[2]) for r in rows if r[0] == scene}):
            pts = sorted((r[4], r[column]) for r in rows if r[:3] == (scene, renderer, sampler))
            style = "-o" if renderer == "phitrace" else "--." if renderer == "mitsuba" else ":s"
            ax.loglog(*zip(*pts), style, label=f"{renderer} {sampler}", markersize=4)
        ax.set_xlabel("samples per pixel")
        ax.set_ylabel("relative RMSE" + (", without the noisiest 0.1% of pixels" if suffix else ""))
        ax.set_title(f"{scene}: error against samples")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"noise-{scene}{suffix}.png"), dpi=110)
        plt.close(fig)


if __name__ == "__main__":
    main()
