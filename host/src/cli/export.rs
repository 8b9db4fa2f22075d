//! `phitrace export`: a scene as glTF 2.0 binary, with its environment map
//! and a scene file beside it (`phitrace::export`).

use super::parse_size;
use clap::Args;
use phitrace::scene_file::{self, SceneSpec};
use std::path::PathBuf;

#[derive(Args)]
pub struct ExportArgs {
    /// The scene to write: builtin:NAME, or any scene `render` accepts.
    pub scene: String,
    /// Output .glb; the environment map goes to <stem>-env.exr and a scene file to <stem>.toml beside it.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Scale of the procedural meshes of a built-in scene.
    #[arg(long, default_value_t = 1.0)]
    pub detail: f32,
    /// Render resolution recorded in the scene file and the camera's aspect ratio, WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size)]
    pub res: Option<(u32, u32)>,
}

pub fn run(args: ExportArgs) -> Result<(), String> {
    if !(args.detail.is_finite() && args.detail > 0.0 && args.detail <= 4.0) {
        return Err(format!("--detail {} must be in (0, 4]", args.detail));
    }
    let spec = if scene_file::is_scene_file(&args.scene) {
        scene_file::read(std::path::Path::new(&args.scene))?
    } else {
        SceneSpec { model: Some(args.scene.clone()), detail: Some(args.detail), ..Default::default() }
    };
    let loaded = scene_file::load(&spec).map_err(|e| format!("scene '{}': {e}", args.scene))?;
    for line in loaded.report.iter().flat_map(|r| &r.ignored) {
        eprintln!("warning: {line}");
    }
    let opts = phitrace::export::ExportOptions {
        resolution: args.res.or(spec.render.resolution),
        source: Some(args.scene.clone()),
    };
    let report = phitrace::export::export(&loaded.scene, &args.output, &opts).map_err(|e| e.to_string())?;
    for n in &report.notes {
        eprintln!("warning: {n}");
    }
    for f in &report.files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
