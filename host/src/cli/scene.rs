//! Which scene a command renders: the scene argument (a built-in name, a
//! model file or a scene file), the command-line options that override a
//! scene file, and the kernel settings they give. Tested through the CLI in
//! `tests/cli.rs` and `tests/import.rs`.

use super::{given_on_command_line, parse_bytes, parse_size, parse_triple};
use clap::Args;
use phitrace::build::{KernelSettings, Sampler, TriangleArithmetic};
use phitrace::import::ImportOptions;
use phitrace::scene::Scene;
use phitrace::scene_file::{self, CameraSpec, EnvironmentSpec, RenderSpec, SceneSpec};
use std::path::PathBuf;

#[derive(Args)]
pub struct SceneArgs {
    /// The scene: builtin:NAME (cornell, tatra, bones, sphere, furnace, plane), a .glb, .gltf or .obj file,
    /// or a .toml scene file (docs/scene-files.md; the options below override it).
    pub scene: String,
    /// The glTF camera to use: its index, its name or its node's name.
    #[arg(long, value_name = "NAME|INDEX")]
    pub camera: Option<String>,
    /// Camera position, x,y,z.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_triple, allow_hyphen_values = true)]
    pub look_from: Option<glam::Vec3>,
    /// Point the camera looks at, x,y,z.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_triple, allow_hyphen_values = true)]
    pub look_at: Option<glam::Vec3>,
    /// Vertical field of view, degrees.
    #[arg(long, value_name = "DEG")]
    pub fov: Option<f32>,
    /// Environment map, .hdr or .exr (equirectangular).
    #[arg(long, value_name = "FILE")]
    pub env: Option<PathBuf>,
    /// Multiplier of the environment (map or colour).
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    pub env_strength: Option<f32>,
    /// Rotation of the environment map about +y, degrees.
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    pub env_rotate: Option<f32>,
    /// Constant environment colour, r,g,b (linear).
    #[arg(long, value_name = "R,G,B", value_parser = parse_triple, allow_hyphen_values = true)]
    pub env_color: Option<glam::Vec3>,
    /// Scale of the procedural meshes (1.0 = the paper's triangle counts).
    #[arg(long, default_value_t = 1.0)]
    pub detail: f32,
    /// Maximum number of bounces (scattering events after the camera ray).
    #[arg(long, default_value_t = 8)]
    pub bounces: u32,
    /// Alpha-masked or blended surfaces a path or shadow ray may pass (as Cycles' transparent
    /// bounces); a path ends there and a shadow ray counts as blocked.
    #[arg(long, default_value_t = 8)]
    pub transparent_bounces: u32,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "512x512", value_parser = parse_size)]
    pub res: (u32, u32),
    /// Seed of the per-pixel sample rotation.
    #[arg(long, default_value_t = 0)]
    pub seed: u32,
    /// The triangle test's arithmetic: fused multiply-adds where this CPU has them (auto), always
    /// (fused; emulated, several times slower, without them), or never (separate: the same images
    /// as on CPUs without fused multiply-add). Every CPU renders each to the same bits.
    #[arg(long, value_enum, default_value_t = TriangleArithmetic::Auto)]
    pub arithmetic: TriangleArithmetic,
    /// Where the samples' random numbers come from: sobol-owen (Owen-scrambled Sobol, per-pixel
    /// seeds; the default) or sobol-cp (the paper's: Sobol shifted per pixel, the images of earlier
    /// versions).
    #[arg(long, value_enum, default_value_t = Sampler::SobolOwen)]
    pub sampler: Sampler,
    /// Adaptive sampling: each pixel stops once its own noise estimate falls below THRESHOLD (0.01 is
    /// a good start; 0: off); --samples is then the most a pixel takes.
    #[arg(long, value_name = "THRESHOLD", default_value_t = 0.0)]
    pub adaptive: f32,
    /// Adaptive sampling: samples every pixel takes before its first check (default: 16 / THRESHOLD^0.3).
    #[arg(long, value_name = "N")]
    pub adaptive_min_samples: Option<u32>,
    /// Largest file read (scene, buffers, textures, environment), e.g. 512M or 8G; only regular
    /// files are read at all.
    #[arg(long, value_name = "SIZE", default_value = "4G", value_parser = parse_bytes)]
    pub max_file_size: u64,
}

/// Largest frame accepted: 2^28 pixels (about 12 GiB of film and output).
pub const MAX_PIXELS: u64 = 1 << 28;

/// The scene file (if `args.scene` is one) with the command-line options on top.
pub fn scene_spec(args: &SceneArgs) -> Result<SceneSpec, String> {
    let file = scene_file::is_scene_file(&args.scene);
    let base = if file {
        scene_file::read(std::path::Path::new(&args.scene))?
    } else {
        SceneSpec { model: Some(args.scene.clone()), ..Default::default() }
    };
    let detail_given = !file && args.scene.starts_with("builtin:") || given_on_command_line("detail");
    if detail_given && !(args.detail.is_finite() && args.detail > 0.0 && args.detail <= 4.0) {
        return Err(format!("--detail {} must be in (0, 4]", args.detail));
    }
    if args.env.is_some() && args.env_color.is_some() {
        return Err("--env and --env-color both set the environment; give one".into());
    }
    let checks = [("--fov", args.fov), ("--env-strength", args.env_strength), ("--env-rotate", args.env_rotate)];
    for (name, v) in checks {
        if v.is_some_and(|v| !v.is_finite()) {
            return Err(format!("{name} {} is not a finite number", v.unwrap_or_default()));
        }
    }
    if let Some(f) = args.fov {
        if !(f > 0.0 && f < 180.0) {
            return Err(format!("--fov {f} must be in (0, 180) degrees"));
        }
    }
    if let Some(s) = args.env_strength {
        if s < 0.0 {
            return Err(format!("--env-strength {s} must be >= 0"));
        }
    }
    if let Some(c) = args.env_color {
        if c.min_element() < 0.0 {
            return Err(format!("--env-color {c} must not be negative"));
        }
    }
    let given = |id: &str, ok: bool| ok && (!file || given_on_command_line(id));
    let cli = SceneSpec {
        model: None,
        detail: detail_given.then_some(args.detail),
        camera: CameraSpec {
            select: args.camera.clone(),
            look_from: args.look_from,
            look_at: args.look_at,
            fov_deg: args.fov,
            ..Default::default()
        },
        environment: EnvironmentSpec {
            file: args.env.clone(),
            color: args.env_color,
            strength: args.env_strength,
            rotation_deg: args.env_rotate,
        },
        render: RenderSpec {
            resolution: given("res", true).then_some(args.res),
            bounces: given("bounces", true).then_some(args.bounces),
            transparent_bounces: given("transparent-bounces", true).then_some(args.transparent_bounces),
            seed: given("seed", true).then_some(args.seed),
            arithmetic: given("arithmetic", true).then_some(args.arithmetic),
            sampler: given("sampler", true).then_some(args.sampler),
            adaptive: given("adaptive", true).then_some(args.adaptive),
            adaptive_min_samples: args.adaptive_min_samples,
            ..Default::default()
        },
    };
    let spec = base.overridden_by(cli);
    spec.validate().map_err(|e| format!("scene '{}': {e}", args.scene))?;
    Ok(spec)
}

/// Load the scene with what the importer reported; warnings (things not
/// imported, a default camera) go to stderr.
pub fn load_scene_report(args: &SceneArgs) -> Result<(scene_file::Loaded, SceneSpec), String> {
    let spec = scene_spec(args)?;
    let limits = ImportOptions { max_file_bytes: args.max_file_size, ..Default::default() };
    let loaded = scene_file::load_with(&spec, &limits).map_err(|e| format!("scene '{}': {e}", args.scene))?;
    if let Some(r) = &loaded.report {
        // The scene loader's own line about a missing camera (with what to
        // set, and only where no camera is given) replaces the importer's.
        for line in r.ignored.iter().filter(|l| *l != phitrace::import::NO_CAMERA) {
            eprintln!("warning: {line}");
        }
    }
    for w in &loaded.warnings {
        eprintln!("warning: {w}");
    }
    Ok((loaded, spec))
}

/// Render settings from a scene file's `[render]` table that belong to
/// `RenderArgs` (samples, tile): `None` where the file does not set them.
/// The command line's `--samples` and `--tile` should win over these.
#[derive(Clone, Copy, Debug, Default)]
pub struct SceneFileSettings {
    pub samples: Option<u32>,
    pub tile: Option<(u32, u32)>,
}

/// Load the scene (built-in, glTF, OBJ or a scene file), with the scene file's samples and tile.
pub fn load_scene_file(args: &SceneArgs) -> Result<(Scene, SceneFileSettings), String> {
    let (loaded, spec) = load_scene_report(args)?;
    Ok((loaded.scene, SceneFileSettings { samples: spec.render.samples, tile: spec.render.tile }))
}

/// Image size, bounces and seed: the command line's when given there, else
/// the scene file's, else the defaults.
pub fn kernel_settings(args: &SceneArgs) -> Result<KernelSettings, String> {
    let render = if scene_file::is_scene_file(&args.scene) { scene_spec(args)?.render } else { RenderSpec::default() };
    let (w, h) = render.resolution.unwrap_or(args.res);
    let adaptive = render.adaptive.unwrap_or(args.adaptive);
    if !(adaptive.is_finite() && adaptive >= 0.0) {
        return Err(format!("--adaptive {adaptive} must be a threshold of at least 0 (0: off)"));
    }
    let pixels = w as u64 * h as u64;
    if pixels > MAX_PIXELS {
        let gib = pixels as f64 * 48.0 / (1u64 << 30) as f64;
        return Err(format!(
            "resolution {w}x{h} is too large: its film and image need {gib:.0} GiB (at most {MAX_PIXELS} pixels)"
        ));
    }
    Ok(KernelSettings {
        width: w,
        height: h,
        max_bounces: render.bounces.unwrap_or(args.bounces),
        max_transparent_bounces: render.transparent_bounces.unwrap_or(args.transparent_bounces),
        seed: render.seed.unwrap_or(args.seed),
        arithmetic: render.arithmetic.unwrap_or(args.arithmetic),
        sampler: render.sampler.unwrap_or(args.sampler),
        adaptive_threshold: adaptive,
        adaptive_min_samples: render.adaptive_min_samples.or(args.adaptive_min_samples).unwrap_or(0),
        ..Default::default()
    })
}
