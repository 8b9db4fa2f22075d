//! Kernel and BVH throughput: `cargo bench --bench render`.
//!
//! - Msamples/s (camera samples per second, whole paths) for `cornell` and
//!   `tatra` at 256x256, 64 spp, 8 bounces, 2 threads (`omp:2` and `cpu:2`);
//! - BVH build time and Mrays/s (closest hit and shadow, coherent camera rays
//!   and incoherent random rays) on the `tatra` mesh, one thread.
//!
//! Each figure is the median of several runs. Pass `--quick` (after `--`)
//! for one run of each at a smaller size.

use phitrace::build::KernelSettings;
use phitrace::builtin;
use phitrace::render::{Progress, RenderOptions};
use phitrace::session::Session;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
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
        let session = Session::new(&scene, &settings).unwrap();
        let prepare_s = t0.elapsed().as_secs_f64();
        let kg = session.view();
        println!(
            "{name}: {} triangles, build {:.3} s (BVH {:.3} s), arena {:.1} MiB, prepared in {prepare_s:.3} s",
            session.build.triangles,
            session.build.total_seconds,
            session.build.bvh_seconds,
            session.arena().len() as f64 / 1048576.0
        );
        for device in ["omp:2", "cpu:2"] {
            let opts =
                RenderOptions { tile: (32, 32), subtile: (16, 16), ..RenderOptions::new(device.parse().unwrap(), spp) };
            let rates: Vec<f64> = (0..runs)
                .map(|_| session.render(&opts, &Progress::default()).unwrap().stats.msamples_per_second())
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
        for r in phitrace::paper::ray_throughput(&kg, n, runs) {
            println!(
                "  rays {}: closest hit {:.2} Mrays/s, shadow {:.2} Mrays/s (1 thread, {:?} kernel)",
                r.label,
                r.closest,
                r.shadow,
                phitrace_shared::kernel::Isa::best()
            );
        }
    }
}
