//! Kernel and BVH throughput: `cargo bench --bench render`.
//!
//! - Msamples/s (camera samples per second, whole paths) for `cornell` and
//!   `tatra` at 256x256, 64 spp, 8 bounces, 2 threads (`omp:2` and `cpu:2`);
//! - BVH build time and Mrays/s (closest hit and shadow, coherent camera rays
//!   and incoherent random rays) on the `tatra` mesh, one thread.
//!
//! Each figure is the median of several runs. Pass `--quick` (after `--`)
//! for one run of each at a smaller size.

use glam::{Vec2, Vec3A};
use phitrace::build::{build, KernelSettings};
use phitrace::builtin;
use phitrace::render::{render, Progress, RenderOptions};
use phitrace_shared::kernel::bvh::{intersect_closest, occluded};
use phitrace_shared::kernel::camera::camera_ray;
use phitrace_shared::{decode, encode};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// A small xorshift generator for ray directions (bench only).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let (res, spp, runs) = if quick { (128, 16, 1) } else { (256, 64, 3) };
    let cores = core_affinity::get_core_ids().map_or(0, |c| c.len());
    println!("machine: {cores} logical CPUs; {res}x{res}, {spp} spp, 8 bounces");

    for (name, detail) in [("cornell", 1.0), ("tatra", 1.0)] {
        let scene = builtin::builtin(name, detail).unwrap();
        let settings = KernelSettings { width: res, height: res, max_bounces: 8, ..Default::default() };
        let t0 = Instant::now();
        let (kd, stats) = build(&scene, &settings).unwrap();
        let build_s = t0.elapsed().as_secs_f64();
        let arena = encode(&kd.view());
        let kg = decode(arena.as_bytes()).unwrap();
        println!(
            "{name}: {} triangles, build {build_s:.3} s (BVH {:.3} s), arena {:.1} MiB",
            stats.triangles,
            stats.bvh_seconds,
            arena.len() as f64 / 1048576.0
        );
        for device in ["omp:2", "cpu:2"] {
            let opts =
                RenderOptions { tile: (32, 32), subtile: (16, 16), ..RenderOptions::new(device.parse().unwrap(), spp) };
            let rates: Vec<f64> = (0..runs)
                .map(|_| render(arena.as_bytes(), &opts, &Progress::default()).unwrap().1.msamples_per_second())
                .collect();
            println!(
                "  {device}: {:.3} Msamples/s (median of {runs}, min {:.3}, max {:.3})",
                median(rates.clone()),
                rates.iter().cloned().fold(f64::MAX, f64::min),
                rates.iter().cloned().fold(0.0, f64::max)
            );
        }
        if name != "tatra" {
            continue;
        }

        // Ray throughput on the tatra mesh, one thread.
        let n = if quick { 200_000 } else { 1_000_000 };
        let cam = &kg.camera[0];
        let mut rng = Rng(0x9e3779b97f4a7c15);
        let coherent: Vec<(Vec3A, Vec3A)> = (0..n)
            .map(|i| {
                let (x, y) = ((i % 1000) as u32 * cam.width / 1000, (i / 1000 % 1000) as u32 * cam.height / 1000);
                camera_ray(cam, x, y, Vec2::splat(0.5), Vec2::ZERO)
            })
            .collect();
        let (lo, hi) = bounds(&kg);
        let incoherent: Vec<(Vec3A, Vec3A)> = (0..n)
            .map(|_| {
                let o = lo + (hi - lo) * Vec3A::new(rng.next(), rng.next(), rng.next());
                let d = Vec3A::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5).normalize_or(Vec3A::Y);
                (o, d)
            })
            .collect();
        for (label, rays) in [("coherent", &coherent), ("incoherent", &incoherent)] {
            let closest: Vec<f64> = (0..runs)
                .map(|_| {
                    let t = Instant::now();
                    let hits =
                        rays.iter().filter(|(o, d)| intersect_closest(&kg, *o, *d, f32::INFINITY).is_some()).count();
                    std::hint::black_box(hits);
                    n as f64 / t.elapsed().as_secs_f64() / 1e6
                })
                .collect();
            let shadow_len = 0.1 * (hi - lo).length();
            let shadow: Vec<f64> = (0..runs)
                .map(|_| {
                    let t = Instant::now();
                    let blocked = rays.iter().filter(|(o, d)| occluded(&kg, *o, *d, shadow_len)).count();
                    std::hint::black_box(blocked);
                    n as f64 / t.elapsed().as_secs_f64() / 1e6
                })
                .collect();
            println!(
                "  rays {label}: closest hit {:.2} Mrays/s, shadow {:.2} Mrays/s (1 thread)",
                median(closest),
                median(shadow)
            );
        }
    }
}

fn bounds(kg: &phitrace_shared::KernelGlobals<'_>) -> (Vec3A, Vec3A) {
    let mut lo = Vec3A::splat(f32::INFINITY);
    let mut hi = Vec3A::splat(f32::NEG_INFINITY);
    for t in kg.triangles {
        let v = Vec3A::from_slice(&t.v0[..3]);
        lo = lo.min(v);
        hi = hi.max(v);
    }
    (lo, hi)
}
