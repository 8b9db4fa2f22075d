//! The speed suite: `cargo bench --bench render`.
//!
//! Per scene, all made by the project itself (no downloads): triangles,
//! preparation time (BVH, arena encoding and decoding: `Session::new`),
//! Msamples/s (camera samples per second, whole paths, 256x256, 64 spp, 8
//! bounces, `cpu:2`), and closest-hit and shadow Mrays/s of coherent camera
//! rays (one thread). The scenes:
//!
//! - `cornell`: the Cornell box, an area light (the lane path's scene);
//! - `sphere`: a 1,003,520-triangle displaced diffuse sphere under a
//!   constant sky; `sphere-hdr` the same under tatra's HDR sky map;
//!   `sphere-metal` a rough GGX metal under that map; `sphere-pbr` the
//!   principled surface with a clear coat and a sheen under it;
//! - `tatra`: textures, an HDR sky, glass (1.3 M triangles); `tatra-2.6M`
//!   the same at detail 2;
//! - `bones`: the paper's 7.7 M-triangle scene.
//!
//! Each figure is the median of several runs. Pass `--quick` (after `--`)
//! for one run of each at a smaller size and detail.

use glam::Vec3;
use phitrace::build::KernelSettings;
use phitrace::builtin;
use phitrace::render::{Progress, RenderOptions};
use phitrace::scene::{Environment, Material, MaterialKind, Scene};
use phitrace::session::Session;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// `scene` under tatra's HDR sky map.
fn under_the_sky(mut scene: Scene) -> Scene {
    let tatra = builtin::builtin("tatra", 1e-4).unwrap();
    let Environment::Map { texture, strength, rotation_deg } = tatra.environment else {
        unreachable!("tatra is lit by a map")
    };
    scene.textures.push(tatra.textures[texture as usize].clone());
    let texture = scene.textures.len() as u32 - 1;
    scene.environment = Environment::Map { texture, strength, rotation_deg };
    scene
}

/// `scene` with every material replaced by `material`.
fn dressed(mut scene: Scene, material: Material) -> Scene {
    for m in &mut scene.materials {
        *m = Material { name: m.name.clone(), ..material.clone() };
    }
    scene
}

fn suite(quick: bool) -> Vec<(&'static str, Scene)> {
    let d = if quick { 0.05 } else { 1.0 };
    let sphere = || builtin::builtin("sphere", d).unwrap();
    let metal = Material {
        kind: MaterialKind::Conductor,
        base_color: Vec3::new(0.95, 0.64, 0.54),
        roughness: 0.3,
        ..Default::default()
    };
    let pbr = Material {
        kind: MaterialKind::Principled,
        base_color: Vec3::new(0.7, 0.3, 0.2),
        metallic: 0.3,
        roughness: 0.4,
        coat: 0.5,
        coat_roughness: 0.1,
        sheen_color: Vec3::splat(0.5),
        sheen_roughness: 0.5,
        ..Default::default()
    };
    vec![
        ("cornell", builtin::builtin("cornell", 1.0).unwrap()),
        ("sphere", sphere()),
        ("sphere-hdr", under_the_sky(sphere())),
        ("sphere-metal", dressed(under_the_sky(sphere()), metal)),
        ("sphere-pbr", dressed(under_the_sky(sphere()), pbr)),
        ("tatra", builtin::builtin("tatra", d).unwrap()),
        ("tatra-2.6M", builtin::builtin("tatra", 2.0 * d).unwrap()),
        ("bones", builtin::builtin("bones", d).unwrap()),
    ]
}

fn main() {
    // As the program does: the preparation's buffers reuse freed pages.
    phitrace::heap::reuse_freed_pages();
    let quick = std::env::args().any(|a| a == "--quick");
    let (res, spp, runs) = if quick { (128, 16, 1) } else { (256, 64, 3) };
    let cores = core_affinity::get_core_ids().map_or(0, |c| c.len());
    println!(
        "machine: {cores} logical CPUs; {res}x{res}, {spp} spp, 8 bounces, cpu:2; rays: one thread, {:?} kernel",
        phitrace_shared::kernel::Isa::best()
    );
    println!("| scene | triangles | prepare s (BVH s) | arena MiB | Msamples/s (median, min, max) | coherent Mrays/s closest, shadow |");
    println!("|---|---|---|---|---|---|");
    for (name, scene) in suite(quick) {
        let settings = KernelSettings { width: res, height: res, max_bounces: 8, ..Default::default() };
        let t0 = Instant::now();
        let mut session = Session::new(&scene, &settings).unwrap();
        drop(scene);
        session.release_build_memory();
        let prepare_s = t0.elapsed().as_secs_f64();
        let opts =
            RenderOptions { tile: (32, 32), subtile: (16, 16), ..RenderOptions::new("cpu:2".parse().unwrap(), spp) };
        let runs = if name == "bones" { 1 } else { runs };
        let rates: Vec<f64> = (0..runs)
            .map(|_| session.render(&opts, &Progress::default()).unwrap().stats.msamples_per_second())
            .collect();
        let n = if quick { 200_000 } else { 1_000_000 };
        let [coherent, _] = phitrace::paper::ray_throughput(&session.view(), n, runs);
        println!(
            "| {name} | {} | {prepare_s:.2} ({:.2}) | {:.1} | {:.3} ({:.3}, {:.3}) | {:.2}, {:.2} |",
            session.build.triangles,
            session.build.bvh_seconds,
            session.arena().len() as f64 / 1048576.0,
            median(rates.clone()),
            rates.iter().cloned().fold(f64::MAX, f64::min),
            rates.iter().cloned().fold(0.0, f64::max),
            coherent.closest,
            coherent.shadow,
        );
    }
}
