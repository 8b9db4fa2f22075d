#!/usr/bin/env python3
"""Adaptive sampling against fixed sampling at equal wall time.

For each scene and threshold: an adaptive render (`--adaptive T`, at most --max-spp samples a
pixel), then a fixed render whose sample count is chosen to take the same render time (from the
fixed rate measured just before), both against a converged reference (Phitrace, `sobol-owen`,
--ref-spp). Adaptive and fixed renders alternate, `--rounds` times; the table gives each one's
median render time, its relative RMSE (RMS error over the mean, linear) and its RMSE in display
space (sRGB-encoded values clamped to [0, 1], the noise as the eye sees it, which is what the
Cycles-form test evens out).

Usage, from the repository root, with `numpy` and `mitsuba` (for reading EXR):

    cargo build --release
    python benches/scripts/adaptive.py [--res 128] [--scenes cornell,sphere]
        [--thresholds 0.05,0.02,0.01] [--ref-spp 8192] [--rounds 2]
"""
import argparse
import json
import os
import statistics
import subprocess
import tempfile

import numpy as np

from noise import PHITRACE, REF_SEED, read_exr, rel_rmse


def srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def display_rmse(img, ref):
    return float(np.sqrt(np.mean((srgb(img) - srgb(ref)) ** 2)))


def render(work, scene, res, spp, extra, threads):
    out, stats = os.path.join(work, "img.exr"), os.path.join(work, "stats.json")
    cmd = [PHITRACE, "render", f"builtin:{scene}", "--res", f"{res}x{res}", "--samples", str(spp), "--bounces", "8"]
    cmd += ["--device", f"cpu:{threads}", "-q", "-o", out, "--stats", stats, *extra]
    subprocess.run(cmd, check=True)
    with open(stats) as f:
        s = json.load(f)
    return read_exr(out), s["render_seconds"], s["mean_samples_per_pixel"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--scenes", default="cornell,sphere")
    ap.add_argument("--thresholds", default="0.05,0.02,0.01")
    ap.add_argument("--max-spp", type=int, default=1024)
    ap.add_argument("--ref-spp", type=int, default=8192)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    print("| scene | threshold | adaptive: spp taken, seconds, rel. RMSE, sRGB RMSE | fixed: spp, seconds, rel. RMSE, sRGB RMSE | ratios |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as work:
        for scene in a.scenes.split(","):
            # A seed of its own: the renders at seed 0 share no samples with it.
            ref, _, _ = render(work, scene, a.res, a.ref_spp, ["--seed", str(REF_SEED)], a.threads)
            for t in map(float, a.thresholds.split(",")):
                adaptive, fixed = [], []
                for _ in range(a.rounds):
                    img, secs, taken = render(work, scene, a.res, a.max_spp, ["--adaptive", str(t)], a.threads)
                    adaptive.append((secs, taken, rel_rmse(img, ref), display_rmse(img, ref)))
                    # The fixed rate, measured now, sets the count that takes the same time.
                    _, probe, _ = render(work, scene, a.res, max(1, round(taken)), [], a.threads)
                    spp = max(1, round(taken * secs / probe))
                    img, secs, _ = render(work, scene, a.res, spp, [], a.threads)
                    fixed.append((secs, spp, rel_rmse(img, ref), display_rmse(img, ref)))
                ta, na, ea, da = (statistics.median(x[i] for x in adaptive) for i in range(4))
                tf, nf, ef, df = (statistics.median(x[i] for x in fixed) for i in range(4))
                row = f"| {scene} | {t} | {na:.0f}, {ta:.2f} s, {ea:.4f}, {da:.4f} | {nf:.0f}, {tf:.2f} s, {ef:.4f}, {df:.4f} "
                print(row + f"| {ea / ef:.2f}, {da / df:.2f} |", flush=True)


if __name__ == "__main__":
    main()
