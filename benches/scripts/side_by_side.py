#!/usr/bin/env python3
"""The speed suite side by side: Phitrace against Mitsuba 3 and Blender Cycles on one machine.

For each scene, --rounds interleaved rounds (the renderers' order rotates from round to round),
each renderer on --threads threads at the scene's size and sample count, seed = the round:

- Msamples/s of sampling time: Phitrace's own figure (after preparation); Mitsuba's second
  `mi.render` of the round (the first compiles its kernels); Cycles' render call at N samples
  less its render call at 1 sample (both synchronise the scene and build the BVH), over N - 1
  samples a pixel;
- preparation seconds: Phitrace's import + BVH + arena; Mitsuba's `load_dict` (mesh loading and
  its BVH); Cycles' render call at 1 sample less one sample's share of the sampling time (its
  scene update: synchronisation, BVH, light tables);
- noise at equal samples: relative RMSE (RMS error over the image mean) of one render, estimated
  from the rounds' renders with different seeds: for two independent renders a and b of the same
  sample count, mean((a - b)^2) / 2 is the variance of one, which is its squared RMSE against the
  converged image for an unbiased renderer. Each renderer's noise is thereby its own, against its
  own converged image; the images' agreement with each other is what `materials_fidelity.py`
  and `noise.py` measure. Beside it, the same without the 0.1% of pixels of highest variance:
  glass makes rare caustic paths (tatra's car) that otherwise decide the whole figure;
- speed at equal noise: Phitrace's median Msamples/s over its variance per sample (the trimmed
  noise squared times the sample count), over the same for the peer: how much faster Phitrace
  reaches the peer's noise.

It prints one Markdown table (docs/benchmarks.md holds the latest). Usage, from the repository
root, in the environment of `benches/scripts/noise.py` (Mitsuba's LLVM variant needs
`apt-get install -y libllvm19`):

    cargo build --release
    python benches/scripts/side_by_side.py [--rounds 3] [--threads 2] [--scenes a,b] [--quick]

Scenes (Phitrace's own, exported to glTF for the peers; no downloads):
- `cornell`: builtin:cornell, 256x256, 64 spp (Mitsuba: its meshes as PLY shapes);
- `sphere`: builtin:sphere, the 1,003,520-triangle displaced sphere, diffuse 0.6, constant white
  sky, 512x512, 32 spp;
- `sphere-hdr`: that sphere under tatra's 256 x 128 HDR sky map (the map's orientation is Blender's; Mitsuba's
  `envmap` is turned to it);
- `sphere-metal`: that sphere as a rough metal (glTF metallic 1, roughness 0.3, Mitsuba's GGX
  `roughconductor` of alpha 0.09 with the base colour as its reflectance) under the map;
- `tatra`, `tatra-2.6M`: builtin:tatra at detail 1 and 2 (1.35 M and 2.69 M triangles: textures,
  an HDR sky, glass), as the exported glTF, 512x512, 32 spp (Phitrace and Cycles);
- `textured`, `coated`: the PBR assets of `materials_fidelity.py` (a normal map and a
  metallic-roughness texture; a clear coat and a tinted specular layer), 480x288, 64 spp
  (Phitrace and Cycles).
"""
import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from noise import (CYCLES_SCRIPT, METAL, PHITRACE, glb_to_ply, glb_with_material, mitsuba_metal, mitsuba_sensor,
                   mitsuba_shapes, read_exr, read_toml, tatra_sky, trimmed_mean)


# name: (source, width, height, spp, peers)
SCENES = {
    "cornell": ("cornell", 256, 256, 64, ("mitsuba", "cycles")),
    "sphere": ("sphere", 512, 512, 32, ("mitsuba", "cycles")),
    "sphere-hdr": ("sphere", 512, 512, 32, ("mitsuba", "cycles")),
    "sphere-metal": ("sphere", 512, 512, 32, ("mitsuba", "cycles")),
    "tatra": ("tatra", 512, 512, 32, ("cycles",)),
    "tatra-2.6M": ("tatra", 512, 512, 32, ("cycles",)),
    "textured": ("asset", 480, 288, 64, ("cycles",)),
    "coated": ("asset", 480, 288, 64, ("cycles",)),
}


def run(cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True)


def prepare(name, work, a):
    """Write the scene's files; returns Phitrace's input, the peers' glTF and its scene spec."""
    source = SCENES[name][0]
    detail = {"tatra-2.6M": 2.0, "tatra": 1.0}.get(name, 1.0) * a.detail
    if source == "asset":
        from gltf_assets import ASSETS, write_asset
        from materials_fidelity import BUILD_SCRIPT

        if name in ASSETS:
            toml = write_asset(name, work)
            return toml, toml.replace(".toml", ".gltf"), read_toml(toml)
        glb = os.path.join(work, f"{name}.glb")
        subprocess.run([sys.executable, "-c", BUILD_SCRIPT, name, glb], check=True, stdout=subprocess.DEVNULL)
        toml = glb.replace(".glb", ".toml")
        return toml, glb, read_toml(toml)
    if source == "tatra":
        # Phitrace reads the exported glTF, as the peers do (its import is part of preparation).
        sub = os.path.join(work, name)
        os.makedirs(sub, exist_ok=True)
        run([PHITRACE, "export", "builtin:tatra", "-o", os.path.join(sub, "tatra.glb"), "--detail", str(detail)])
        toml = os.path.join(sub, "tatra.toml")
        return toml, os.path.join(sub, "tatra.glb"), read_toml(toml)
    glb = os.path.join(work, f"{source}.glb")
    if not os.path.exists(glb):
        run([PHITRACE, "export", f"builtin:{source}", "-o", glb, "--detail", str(detail)])
    spec = read_toml(glb.replace(".glb", ".toml"))
    if name in ("cornell", "sphere"):
        return f"builtin:{source}", glb, spec
    # The sphere under tatra's 256 x 128 sky map, as `cargo bench --bench render` has it.
    sky = tatra_sky(work, 0.01)
    model = glb
    if name == "sphere-metal":
        model = os.path.join(work, "sphere-metal.glb")
        glb_with_material(glb, model, METAL)
    spec = dict(spec, model=os.path.basename(model), environment={"file": sky, "strength": 1.0, "rotation": 0.0})
    toml = os.path.join(work, f"{name}.toml")
    with open(toml, "w") as f:
        c = spec["camera"]
        f.write(f'model = "{spec["model"]}"\n[camera]\n')
        for k in ("look_from", "look_at", "up"):
            f.write(f"{k} = {list(c[k])}\n")
        f.write(f'fov = {c["fov"]}\n[environment]\nfile = "{sky}"\nstrength = 1.0\n')
    return toml, model, spec


class Phitrace:
    name = "Phitrace"

    def __init__(self, name, inputs, work, a):
        self.scene, self.work, self.a = inputs[0], work, a
        _, self.w, self.h, self.spp, _ = SCENES[name]

    def render(self, seed):
        out = os.path.join(self.work, f"phitrace-{seed}.exr")
        cmd = [PHITRACE, "render", self.scene, "--res", f"{self.w}x{self.h}", "--samples", str(self.spp)]
        cmd += ["--bounces", "8", "--seed", str(seed), "--device", f"cpu:{self.a.threads}", "-o", out]
        if self.scene.startswith("builtin:"):
            cmd += ["--detail", str(self.a.detail)]
        text = run(cmd).stderr
        rate = float(re.search(r"([0-9.]+) Msamples/s ->", text).group(1))
        prep = float(re.search(r"prepared in ([0-9.]+) s", text).group(1))
        return rate, prep, read_exr(out)


class Mitsuba:
    name = "Mitsuba"

    def __init__(self, name, inputs, work, a):
        import drjit as dr
        import mitsuba as mi

        mi.set_variant("llvm_ad_rgb")
        dr.set_thread_count(a.threads)
        self.mi, self.name_, self.a = mi, name, a
        _, self.w, self.h, self.spp, _ = SCENES[name]
        self.spec = inputs[2]
        if name == "cornell":
            self.shapes = mitsuba_shapes(inputs[1])
        else:
            self.ply = os.path.join(work, "sphere.ply")
            if not os.path.exists(self.ply):
                glb_to_ply(inputs[1], self.ply)

    def scene_dict(self):
        mi = self.mi
        film = {"type": "hdrfilm", "width": self.w, "height": self.h, "rfilter": {"type": "box"}}
        sampler = {"type": "independent", "sample_count": self.spp}
        integrator = {"type": "path", "max_depth": 9}
        c = self.spec["camera"]
        if self.name_ == "cornell":
            return {"type": "scene", "integrator": integrator, "sensor": mitsuba_sensor(mi, c, film, sampler), **self.shapes}
        bsdf = {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.6}}
        if self.name_ == "sphere-metal":
            bsdf = mitsuba_metal()
        if self.name_ == "sphere":
            sky = {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}}
        else:
            # The map in Blender's equirectangular frame (u = 0.5 + atan2(z, x) / 2 pi), as Phitrace and
            # Cycles read it: Mitsuba's envmap turned a quarter about y. Checked: at 64x64, 16 spp, the
            # image means agree within 0.2% and 8x8-pixel block means within 1.3% (noise).
            turn = mi.ScalarTransform4f([[0, 0, 1, 0], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]])
            sky = {"type": "envmap", "filename": self.spec["environment"]["file"], "to_world": turn}
        return {
            "type": "scene",
            "integrator": integrator,
            "sensor": mitsuba_sensor(mi, c, film, sampler),
            "sky": sky,
            "mesh": {"type": "ply", "filename": self.ply, "bsdf": bsdf},
        }

    def render(self, seed):
        mi = self.mi
        t = time.perf_counter()
        scene = mi.load_dict(self.scene_dict())
        prep = time.perf_counter() - t
        img = mi.render(scene, spp=self.spp, seed=seed)
        np.array(img)
        t = time.perf_counter()
        img = np.array(mi.render(scene, spp=self.spp, seed=seed), dtype=np.float64)
        seconds = time.perf_counter() - t
        return self.w * self.h * self.spp / seconds / 1e6, prep, img[..., :3]


class Cycles:
    name = "Cycles"

    def __init__(self, name, inputs, work, a):
        self.glb, self.spec, self.work, self.a = inputs[1], inputs[2], work, a
        _, self.w, self.h, self.spp, _ = SCENES[name]

    def render(self, seed):
        out = os.path.join(self.work, f"cycles-{seed}.exr")
        c, env = self.spec["camera"], self.spec["environment"]
        if "file" in env:
            path = env["file"] if os.path.isabs(env["file"]) else os.path.join(os.path.dirname(self.glb), env["file"])
            sky = f"file:{env.get('strength', 1.0)}:{path}"
        else:
            sky = ",".join(map(str, env["color"]))
        args = [self.glb, out, f"{self.w}x{self.h}", str(self.spp), "TABULATED_SOBOL", str(self.a.threads)]
        args += [",".join(map(str, c[k])) for k in ("look_from", "look_at")] + [sky, str(c["fov"]), str(seed), "timed"]
        text = run([sys.executable, "-c", CYCLES_SCRIPT, *args]).stdout
        one = float(re.search(r"render seconds 1 ([0-9.]+)", text).group(1))
        full = float(re.search(rf"render seconds {self.spp} ([0-9.]+)", text).group(1))
        per_sample = (full - one) / (self.spp - 1)
        return self.w * self.h / per_sample / 1e6, one - per_sample, read_exr(out)


def noise(images):
    """Relative RMSE of one render, from independent renders of the same scene and sample count;
    and the same without the 0.1% of pixels whose variance is highest (robust to the rare caustic
    paths through glass, which otherwise make the whole figure)."""
    pairs = [(a, b) for i, a in enumerate(images) for b in images[i + 1 :]]
    mean = np.mean([img.mean() for img in images])
    variance = np.mean([np.mean((a - b) ** 2, axis=-1) / 2 for a, b in pairs], axis=0).ravel()
    return float(np.sqrt(variance.mean()) / mean), float(np.sqrt(trimmed_mean(variance)) / mean)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (at least 2, for the noise)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--renderers", default="phitrace,mitsuba,cycles")
    ap.add_argument("--detail", type=float, default=1.0, help="scale of the generated meshes")
    ap.add_argument("--quick", action="store_true", help="a check of the script: detail 0.05, 2 rounds")
    ap.add_argument("--keep", help="keep the scenes and images in this folder")
    a = ap.parse_args()
    if a.quick:
        a.detail, a.rounds = 0.05, 2
    assert a.rounds >= 2, "the noise estimate needs two renders at least"
    wanted = a.renderers.split(",")
    print(f"{a.rounds} interleaved rounds, {a.threads} threads each; Msamples/s per round; noise: relative RMSE "
          "of one render (without the noisiest 0.1% of pixels); prepare: seconds, median", flush=True)
    print("| scene | spp | renderer | Msamples/s | Phitrace / it | noise | Phitrace / it at equal noise | prepare s |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        work = a.keep or tmp
        os.makedirs(work, exist_ok=True)
        for name in a.scenes.split(","):
            _, w, h, spp, peers = SCENES[name]
            inputs = prepare(name, work, a)
            kinds = [k for k in (Phitrace, Mitsuba, Cycles) if k.name.lower() in wanted]
            kinds = [k for k in kinds if k is Phitrace or k.name.lower() in peers]
            renderers = []
            for k in kinds:
                sub = os.path.join(work, name, k.name.lower())
                os.makedirs(sub, exist_ok=True)
                renderers.append(k(name, inputs, sub, a))
            results = {r.name: [] for r in renderers}
            for rnd in range(a.rounds):
                for r in renderers[rnd % len(renderers) :] + renderers[: rnd % len(renderers)]:
                    results[r.name].append(r.render(rnd))
            ours = [rate for rate, _, _ in results["Phitrace"]]
            # Efficiency: samples per second over the variance of one sample (the trimmed noise
            # squared times the sample count), so that its ratio is the speed at equal noise.
            efficiency = {}
            for r in renderers:
                rates = [rate for rate, _, _ in results[r.name]]
                ratio = "" if r.name == "Phitrace" else " / ".join(f"{p / q:.2f}" for p, q in zip(ours, rates))
                prep = float(np.median([p for _, p, _ in results[r.name]]))
                e, trimmed = noise([img for _, _, img in results[r.name]])
                efficiency[r.name] = float(np.median(rates)) / (trimmed**2 * spp)
                equal = "" if r.name == "Phitrace" else f"{efficiency['Phitrace'] / efficiency[r.name]:.2f}"
                rates_text = " / ".join(f"{q:.3f}" for q in rates)
                print(f"| {name} {w}x{h} | {spp} | {r.name} | {rates_text} | {ratio} | {e:.4f} ({trimmed:.4f}) | "
                      f"{equal} | {prep:.2f} |", flush=True)
            if not a.keep:
                shutil.rmtree(os.path.join(work, name), ignore_errors=True)


if __name__ == "__main__":
    main()
