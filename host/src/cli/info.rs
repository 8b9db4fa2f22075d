//! `phitrace info`: what a scene holds and what its arena is made of.

use super::scene::{kernel_settings, load_scene_report, SceneArgs};
use clap::Args;
use phitrace::build::{BvhBuilder, TriangleArithmetic};
use phitrace::session::Session;
use phitrace_shared::arena::section_table;

#[derive(Args)]
pub struct InfoArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
}

pub fn run(args: InfoArgs) -> Result<(), String> {
    let (loaded, _) = load_scene_report(&args.scene)?;
    let scene = loaded.scene;
    let settings = kernel_settings(&args.scene)?;
    let session = Session::new(&scene, &settings).map_err(|e| e.to_string())?;
    let (kg, stats) = (session.view(), &session.build);
    println!("scene      {}", scene.name);
    println!("meshes     {}", scene.meshes.len());
    println!("triangles  {}", stats.triangles);
    println!("materials  {}", scene.materials.len());
    println!("textures   {}", scene.textures.len());
    let punctual =
        if stats.punctual_lights > 0 { format!(", {} punctual", stats.punctual_lights) } else { String::new() };
    println!(
        "lights     {} ({} emissive triangles{}{punctual})",
        kg.lights.len(),
        stats.emissive_triangles,
        if kg.environment[0].light != u32::MAX { ", environment" } else { "" }
    );
    let how = match &stats.bvh_builder {
        BvhBuilder::Ploc => String::new(),
        BvhBuilder::MedianSplit { reason } => format!(" by median splits ({reason})"),
    };
    println!("BVH        {} nodes, built in {:.3} s{how}", stats.bvh_nodes, stats.bvh_seconds);
    if kg.integrator[0].scan_triangles != 0 {
        println!("traversal  every ray tests all {} triangle blocks (cheaper than the tree)", kg.triangle_blocks.len());
    }
    let arithmetic = if kg.integrator[0].fused_triangle_test != 0 {
        "fused multiply-adds"
    } else {
        "separate multiplications and additions"
    };
    let why = match (settings.arithmetic, phitrace_shared::kernel::Isa::best().has_fma()) {
        (TriangleArithmetic::Auto, true) => " (this CPU has fused multiply-add)",
        (TriangleArithmetic::Auto, false) => " (this CPU has no fused multiply-add)",
        _ => " (set by --arithmetic or the scene file)",
    };
    println!("arithmetic triangle tests with {arithmetic}{why}");
    println!("arena      {} bytes", session.arena().len());
    for s in section_table(session.arena()).map_err(|e| e.to_string())? {
        println!("  {:<20} {:>10} elements {:>12} bytes", s.id.name(), s.count, s.len);
    }
    if let Some(r) = &loaded.report {
        println!("imported   {} items", r.imported.len());
        for line in &r.imported {
            println!("  {line}");
        }
        println!("ignored    {} items", r.ignored.len());
        for line in &r.ignored {
            println!("  {line}");
        }
    }
    Ok(())
}
