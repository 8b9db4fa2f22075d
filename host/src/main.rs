//! `phitrace`: render built-in scenes with the host devices of the paper.

use clap::{Args, Parser, Subcommand};
use phitrace::build::{build, BuildStats, KernelSettings, TriangleArithmetic};
use phitrace::device::{Device, DeviceSpec};
use phitrace::output::{check_writable, write_image, write_text};
use phitrace::render::{
    plan_controllers, render_full, CoprocessorOptions, Pin, Progress, RenderOptions, RenderStats, TileOrder,
};
use phitrace::scene::Scene;
use phitrace::scene_file::{self, CameraSpec, EnvironmentSpec, RenderSpec, SceneSpec};
use phitrace_shared::arena::{decode, encode, section_table};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(name = "phitrace", version, about = "Hybrid host + coprocessor path tracer")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene to a linear EXR (or an sRGB PNG preview).
    Render(RenderArgs),
    /// List what a scene holds: triangles, lights, textures, arena bytes per section.
    Info(InfoArgs),
    /// Write a scene as glTF 2.0 binary, with its environment map and a scene file beside it.
    Export(ExportArgs),
    /// The coprocessor side of the offload runtime (started by the host).
    #[command(hide = true)]
    Coprocessor(CoprocessorArgs),
    /// Reproduce the paper's Tables 1 to 4 on this machine: CSV, Markdown, plots and summary.md.
    Bench(BenchArgs),
}

#[derive(Args)]
struct BenchArgs {
    /// tiny (seconds, for tests), small (minutes on 2 cores) or paper (2048x2048, 256 spp, detail 1: hours).
    #[arg(long, default_value = "small")]
    scale: phitrace::paper::Scale,
    /// Directory for the CSVs, Markdown tables, plots and summary.md.
    #[arg(long, default_value = "target/paper")]
    out: PathBuf,
    /// Runs per point (default: the scale's).
    #[arg(long)]
    runs: Option<usize>,
    /// Leave out the memory table and the micro benchmarks.
    #[arg(long)]
    no_micro: bool,
    /// Internal: build SCENE:DETAIL in this process and print its memory figures.
    #[arg(long, hide = true, value_name = "SCENE:DETAIL")]
    memory_probe: Option<String>,
}

/// `phitrace bench`: the coprocessors are this executable.
fn run_bench(args: BenchArgs) -> Result<(), String> {
    if let Some(what) = args.memory_probe {
        println!("{}", phitrace::paper::memory_probe(&what).map_err(|e| e.to_string())?);
        return Ok(());
    }
    let opts = phitrace::paper::PaperOptions {
        scale: args.scale,
        out: args.out,
        program: None,
        runs: args.runs,
        skip_micro: args.no_micro,
    };
    let report = phitrace::paper::run(&opts).map_err(|e| e.to_string())?;
    for f in &report.files {
        println!("{}", f.display());
    }
    Ok(())
}

#[derive(Args)]
struct SceneArgs {
    /// The scene: builtin:NAME (cornell, tatra, bones, furnace, plane), a .glb, .gltf or .obj file,
    /// or a .toml scene file (docs/scene-files.md; the options below override it).
    scene: String,
    /// The glTF camera to use: its index, its name or its node's name.
    #[arg(long, value_name = "NAME|INDEX")]
    camera: Option<String>,
    /// Camera position, x,y,z.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_triple, allow_hyphen_values = true)]
    look_from: Option<glam::Vec3>,
    /// Point the camera looks at, x,y,z.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_triple, allow_hyphen_values = true)]
    look_at: Option<glam::Vec3>,
    /// Vertical field of view, degrees.
    #[arg(long, value_name = "DEG")]
    fov: Option<f32>,
    /// Environment map, .hdr or .exr (equirectangular).
    #[arg(long, value_name = "FILE")]
    env: Option<PathBuf>,
    /// Multiplier of the environment (map or colour).
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    env_strength: Option<f32>,
    /// Rotation of the environment map about +y, degrees.
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    env_rotate: Option<f32>,
    /// Constant environment colour, r,g,b (linear).
    #[arg(long, value_name = "R,G,B", value_parser = parse_triple, allow_hyphen_values = true)]
    env_color: Option<glam::Vec3>,
    /// Scale of the procedural meshes (1.0 = the paper's triangle counts).
    #[arg(long, default_value_t = 1.0)]
    detail: f32,
    /// Maximum number of bounces (scattering events after the camera ray).
    #[arg(long, default_value_t = 8)]
    bounces: u32,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "512x512", value_parser = parse_size)]
    res: (u32, u32),
    /// Seed of the per-pixel sample rotation.
    #[arg(long, default_value_t = 0)]
    seed: u32,
    /// The triangle test's arithmetic: fused multiply-adds where this CPU has them (auto), always
    /// (fused; emulated, several times slower, without them), or never (separate: the same images
    /// as on CPUs without fused multiply-add). Every CPU renders each to the same bits.
    #[arg(long, value_enum, default_value_t = TriangleArithmetic::Auto)]
    arithmetic: TriangleArithmetic,
}

#[derive(Args)]
struct RenderArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// Samples per pixel.
    #[arg(long, default_value_t = 64)]
    samples: u32,
    /// Devices: cpu:N, omp:N, omp:NxM, mic, mic:K, joined with '+' (e.g. omp:15+mic), or the paper's
    /// names (CPU16, OMP16, OMP8CPU2, MIC, OMP15MIC, OMP8CPU2MIC). Default: omp with every core.
    #[arg(long)]
    device: Option<String>,
    /// Tile size, N or WxH.
    #[arg(long, default_value = "64", value_parser = parse_size)]
    tile: (u32, u32),
    /// Sub-tile size of omp devices, N or WxH.
    #[arg(long, default_value = "32", value_parser = parse_size)]
    subtile: (u32, u32),
    /// Order of tiles in the queue: centre-out, scanline or hilbert.
    #[arg(long, default_value = "centre-out")]
    tile_order: TileOrder,
    /// Render the samples in this many passes over the frame.
    #[arg(long, default_value_t = 1)]
    passes: u32,
    /// Pin threads to cores: auto (when there are enough cores), on (refuse a spec that does not fit), off.
    #[arg(long, default_value = "auto")]
    pin: Pin,
    /// Keep the last tiles whole instead of cutting them finer (lets devices idle at the end).
    #[arg(long)]
    no_balance: bool,
    /// Cores given to each coprocessor of a mic device (default: the cores host threads leave, shared out).
    #[arg(long)]
    coprocessor_cores: Option<usize>,
    /// Threads of each coprocessor (default: 4 per core, as on the Xeon Phi).
    #[arg(long)]
    coprocessor_threads: Option<usize>,
    /// Output image: .exr (linear RGBA f32) or .png (8-bit sRGB).
    #[arg(short, long, default_value = "phitrace.exr")]
    output: PathBuf,
    /// Write timings and per-device figures as JSON.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Write a PNG of the image coloured by the device that rendered each pixel.
    #[arg(long)]
    tile_map: Option<PathBuf>,
    /// No progress bar and no summary.
    #[arg(short, long)]
    quiet: bool,
}

#[derive(Args)]
struct CoprocessorArgs {
    /// Render threads.
    #[arg(long, default_value_t = 4)]
    threads: usize,
    /// Logical CPUs to pin to, comma separated.
    #[arg(long, value_delimiter = ',')]
    cores: Vec<usize>,
}

/// The coprocessor process: its control socket is standard input.
fn run_coprocessor(args: CoprocessorArgs) -> Result<(), String> {
    use std::os::fd::AsFd;
    let fd =
        std::io::stdin().as_fd().try_clone_to_owned().map_err(|e| format!("coprocessor: no control socket: {e}"))?;
    let channel = phitrace_coprocessor::channel::Channel::from_fd(fd);
    phitrace_coprocessor::serve(
        channel,
        phitrace_coprocessor::ServerConfig { cores: args.cores, threads: args.threads },
    )
    .map_err(|e| format!("coprocessor: {e}"))
}

#[derive(Args)]
struct InfoArgs {
    #[command(flatten)]
    scene: SceneArgs,
}

/// `N` or `WxH`, each at least 1.
fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let parse = |v: &str| -> Result<u32, String> {
        match v.trim().parse::<u32>() {
            Ok(0) => Err(format!("'{s}': sizes must be at least 1")),
            Ok(n) => Ok(n),
            Err(_) => Err(format!("'{s}' is not a size (use N or WIDTHxHEIGHT)")),
        }
    };
    match s.split_once(['x', 'X']) {
        Some((w, h)) => Ok((parse(w)?, parse(h)?)),
        None => parse(s).map(|n| (n, n)),
    }
}

/// Largest frame accepted: 2^28 pixels (about 12 GiB of film and output).
const MAX_PIXELS: u64 = 1 << 28;

/// `x,y,z`: three finite numbers.
fn parse_triple(s: &str) -> Result<glam::Vec3, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let bad = || format!("'{s}' is not three numbers x,y,z");
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut v = [0.0f32; 3];
    for (out, p) in v.iter_mut().zip(&parts) {
        *out = p.parse::<f32>().map_err(|_| bad())?;
        if !out.is_finite() {
            return Err(format!("'{s}': {p} is not a finite number"));
        }
    }
    Ok(glam::Vec3::from_array(v))
}

/// Whether option `id` of the running subcommand was given on the command
/// line rather than defaulted (clap's value source), so that a scene file's
/// setting is overridden only by an explicit option.
fn given_on_command_line(id: &str) -> bool {
    use clap::{parser::ValueSource, CommandFactory};
    let Ok(m) = Cli::command().try_get_matches_from(std::env::args_os()) else {
        return true;
    };
    m.subcommand()
        .is_none_or(|(_, sub)| sub.try_get_raw(id).is_err() || sub.value_source(id) == Some(ValueSource::CommandLine))
}

/// The scene file (if `args.scene` is one) with the command-line options on top.
fn scene_spec(args: &SceneArgs) -> Result<SceneSpec, String> {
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
            seed: given("seed", true).then_some(args.seed),
            arithmetic: given("arithmetic", true).then_some(args.arithmetic),
            ..Default::default()
        },
    };
    let spec = base.overridden_by(cli);
    spec.validate().map_err(|e| format!("scene '{}': {e}", args.scene))?;
    Ok(spec)
}

/// Load the scene with what the importer reported; warnings (things not
/// imported, a default camera) go to stderr.
fn load_scene_report(args: &SceneArgs) -> Result<(scene_file::Loaded, SceneSpec), String> {
    let spec = scene_spec(args)?;
    let loaded = scene_file::load(&spec).map_err(|e| format!("scene '{}': {e}", args.scene))?;
    if let Some(r) = &loaded.report {
        for line in &r.ignored {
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
struct SceneFileSettings {
    samples: Option<u32>,
    tile: Option<(u32, u32)>,
}

/// Load the scene (built-in, glTF, OBJ or a scene file), with the scene file's samples and tile.
fn load_scene_file(args: &SceneArgs) -> Result<(Scene, SceneFileSettings), String> {
    let (loaded, spec) = load_scene_report(args)?;
    Ok((loaded.scene, SceneFileSettings { samples: spec.render.samples, tile: spec.render.tile }))
}

/// Image size, bounces and seed: the command line's when given there, else
/// the scene file's, else the defaults.
fn kernel_settings(args: &SceneArgs) -> Result<KernelSettings, String> {
    let render = if scene_file::is_scene_file(&args.scene) { scene_spec(args)?.render } else { RenderSpec::default() };
    let (w, h) = render.resolution.unwrap_or(args.res);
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
        seed: render.seed.unwrap_or(args.seed),
        arithmetic: render.arithmetic.unwrap_or(args.arithmetic),
        ..Default::default()
    })
}

#[derive(Args)]
struct ExportArgs {
    /// The scene to write: builtin:NAME, or any scene `render` accepts.
    scene: String,
    /// Output .glb; the environment map goes to <stem>-env.exr and a scene file to <stem>.toml beside it.
    #[arg(short, long)]
    output: PathBuf,
    /// Scale of the procedural meshes of a built-in scene.
    #[arg(long, default_value_t = 1.0)]
    detail: f32,
    /// Render resolution recorded in the scene file and the camera's aspect ratio, WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size)]
    res: Option<(u32, u32)>,
}

fn run_export(args: ExportArgs) -> Result<(), String> {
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

fn run_render(args: RenderArgs) -> Result<(), String> {
    check_samples(args.samples)?;
    let machine: Vec<usize> = core_affinity::get_core_ids().unwrap_or_default().iter().map(|c| c.id).collect();
    let device: DeviceSpec = match &args.device {
        Some(s) => s.parse().map_err(|e| format!("{e}"))?,
        None => DeviceSpec::single(Device::Omp { threads: machine.len().max(1) as u32, controllers: 1 }),
    };
    let settings = kernel_settings(&args.scene)?;
    check_writable(&args.output).map_err(|e| e.to_string())?;
    for path in [&args.stats, &args.tile_map].into_iter().flatten() {
        check_writable_text(path)?;
    }
    if let Some(map) = &args.tile_map {
        if phitrace::output::ImageFormat::from_path(map).ok() != Some(phitrace::output::ImageFormat::Png) {
            return Err(format!("--tile-map '{}': the tile map is a PNG image", map.display()));
        }
    }
    // A scene file may set samples and tile size; the command line wins.
    let (scene, file) = load_scene_file(&args.scene)?;
    let samples = if given_on_command_line("samples") { args.samples } else { file.samples.unwrap_or(args.samples) };
    let tile = if given_on_command_line("tile") { args.tile } else { file.tile.unwrap_or(args.tile) };
    check_samples(samples)?;
    let opts = RenderOptions {
        device: device.clone(),
        samples,
        tile,
        subtile: args.subtile,
        passes: args.passes,
        tile_order: args.tile_order,
        pin: args.pin,
        coprocessor: CoprocessorOptions {
            program: None,
            cores: args.coprocessor_cores,
            threads: args.coprocessor_threads,
        },
        balance_tail: !args.no_balance,
    };
    let plans = plan_controllers(&opts.device, opts.pin, &opts.coprocessor, &machine).map_err(|e| e.to_string())?;
    let (kd, build_stats) = build(&scene, &settings).map_err(|e| format!("scene '{}': {e}", scene.name))?;
    let encode_start = Instant::now();
    let arena = encode(&kd.view());
    drop(kd);
    decode(arena.as_bytes()).map_err(|e| format!("internal error: the arena just built does not decode: {e}"))?;
    let encode_seconds = encode_start.elapsed().as_secs_f64();
    if !args.quiet {
        let list: Vec<String> = plans
            .iter()
            .map(|p| {
                let cores = if p.cores.is_empty() { "not pinned".to_string() } else { format!("cores {:?}", p.cores) };
                format!("{} ({} threads, {cores})", p.name, p.threads)
            })
            .collect();
        eprintln!("{device} ({}): {}", device.paper_name(), list.join(", "));
    }

    let progress = Progress::for_controllers(plans.len());
    let total = settings.width as u64 * settings.height as u64 * samples as u64;
    let bars = (!args.quiet).then(|| {
        let multi = indicatif::MultiProgress::new();
        let style = |t: &str| indicatif::ProgressStyle::with_template(t).unwrap().progress_chars("=> ");
        let all = multi.add(indicatif::ProgressBar::new(total));
        all.set_style(style("{elapsed_precise} [{bar:40}] {percent:>3}% all devices, eta {eta}"));
        let per: Vec<_> = plans
            .iter()
            .map(|p| {
                let b = multi.add(indicatif::ProgressBar::new(total));
                b.set_style(style("         [{bar:40}] {percent:>3}% {msg}"));
                b.set_message(p.name.clone());
                b
            })
            .collect();
        (multi, all, per)
    });
    let done = std::sync::atomic::AtomicBool::new(false);
    let result = std::thread::scope(|s| {
        if let Some((_, all, per)) = &bars {
            let (progress, done) = (&progress, &done);
            s.spawn(move || {
                while !done.load(Ordering::Relaxed) {
                    all.set_position(progress.samples_done.load(Ordering::Relaxed));
                    for (b, d) in per.iter().zip(&progress.per_device) {
                        b.set_position(d.load(Ordering::Relaxed));
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
            });
        }
        let result = render_full(arena.as_bytes(), &opts, &progress);
        done.store(true, Ordering::Relaxed);
        result
    });
    if let Some((multi, _, _)) = &bars {
        let _ = multi.clear();
    }
    let rendered = result.map_err(|e| e.to_string())?;
    for w in &rendered.stats.warnings {
        eprintln!("phitrace: warning: {w}");
    }
    let film = &rendered.film;
    write_image(&args.output, film.width, film.height, &film.to_rgba()).map_err(|e| e.to_string())?;
    if let Some(map) = &args.tile_map {
        let pixels: Vec<[f32; 4]> = rendered.owner.iter().map(|&o| device_colour(o)).collect();
        write_image(map, film.width, film.height, &pixels).map_err(|e| e.to_string())?;
    }
    let summary = Summary {
        scene: &scene,
        args: &args,
        settings: &settings,
        opts: &opts,
        device: &device,
        build: build_stats,
        arena_bytes: arena.len(),
        encode_seconds,
        render: &rendered.stats,
    };
    if !args.quiet {
        eprint!("{}", summary.text());
    }
    if let Some(path) = &args.stats {
        write_text(path, &summary.json()).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// A distinct linear colour per device index, for tile maps.
fn device_colour(device: u16) -> [f32; 4] {
    const PALETTE: [[f32; 3]; 8] = [
        [0.9, 0.1, 0.1],
        [0.1, 0.6, 0.1],
        [0.1, 0.2, 0.9],
        [0.9, 0.7, 0.05],
        [0.6, 0.1, 0.7],
        [0.05, 0.7, 0.7],
        [0.9, 0.35, 0.05],
        [0.5, 0.5, 0.5],
    ];
    if device == u16::MAX {
        return [0.0, 0.0, 0.0, 1.0];
    }
    let c = PALETTE[device as usize % PALETTE.len()];
    // Cycle brightness for specs with more devices than colours.
    let k = 1.0 / (1 + device as usize / PALETTE.len()) as f32;
    [c[0] * k, c[1] * k, c[2] * k, 1.0]
}

fn check_samples(samples: u32) -> Result<(), String> {
    if samples == 0 {
        return Err("--samples must be at least 1".into());
    }
    if samples > 1 << 20 {
        return Err(format!("--samples {samples} is more than the {} a pixel can accumulate", 1 << 20));
    }
    Ok(())
}

fn check_writable_text(path: &std::path::Path) -> Result<(), String> {
    let probe = path.with_file_name(format!(
        ".{}.probe-{}",
        path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default(),
        std::process::id()
    ));
    std::fs::File::create(&probe).map_err(|e| format!("cannot write '{}': {e}", path.display()))?;
    let _ = std::fs::remove_file(probe);
    Ok(())
}

struct Summary<'a> {
    scene: &'a Scene,
    args: &'a RenderArgs,
    settings: &'a phitrace::build::KernelSettings,
    opts: &'a RenderOptions,
    device: &'a DeviceSpec,
    build: BuildStats,
    arena_bytes: usize,
    encode_seconds: f64,
    render: &'a RenderStats,
}

impl Summary<'_> {
    fn text(&self) -> String {
        let r = self.render;
        let mut s = format!(
            "{}: {} triangles, BVH {:.3} s, arena {:.1} MiB (encoded in {:.3} s)\n{} ({}{}): {}x{}, {} spp, {} bounces, {} work units in {:.3} s, {:.3} Msamples/s -> {}\n",
            self.scene.name,
            self.build.triangles,
            self.build.bvh_seconds,
            self.arena_bytes as f64 / (1 << 20) as f64,
            self.encode_seconds,
            self.device,
            self.device.paper_name(),
            if r.pinned { ", pinned" } else { "" },
            self.settings.width,
            self.settings.height,
            self.opts.samples,
            self.settings.max_bounces,
            r.units,
            r.seconds,
            r.msamples_per_second(),
            self.args.output.display()
        );
        for d in &r.devices {
            s += &format!(
                "  {:<6} {:>3} threads {:>6} units {:>10} pixels {:>6.1}% of samples, busy {:.3} s, idle {:.3} s, {:.3} Msamples/s\n",
                d.name,
                d.threads,
                d.tiles,
                d.pixels,
                100.0 * d.samples as f64 / r.samples.max(1) as f64,
                d.busy_seconds,
                (r.seconds - d.busy_seconds).max(0.0),
                d.samples as f64 / d.busy_seconds.max(1e-9) / 1e6,
            );
            if let Some(o) = &d.offload {
                s += &format!(
                    "         offload: {:.1} MiB copied by alloc_kg, {} bytes by update, {} tiles with no copy, transfer {:.3} s\n",
                    o.alloc_bytes as f64 / (1 << 20) as f64,
                    o.update_bytes,
                    o.tiles_no_copy,
                    o.transfer_seconds
                );
            }
            if let Some(f) = &d.failed {
                s += &format!("         failed: {f}\n");
            }
        }
        s
    }

    fn json(&self) -> String {
        let r = self.render;
        let esc = |t: &str| t.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n");
        let devices: Vec<String> = r
            .devices
            .iter()
            .map(|d| {
                let offload = match &d.offload {
                    Some(o) => format!(
                        ", \"alloc_bytes\": {}, \"update_bytes\": {}, \"tiles_no_copy\": {}, \"transfer_seconds\": {:.6}",
                        o.alloc_bytes, o.update_bytes, o.tiles_no_copy, o.transfer_seconds
                    ),
                    None => String::new(),
                };
                let failed = d.failed.as_ref().map(|f| format!(", \"failed\": \"{}\"", esc(f))).unwrap_or_default();
                format!(
                    "    {{\"name\": \"{}\", \"threads\": {}, \"cores\": {:?}, \"units\": {}, \"pixels\": {}, \"samples\": {}, \"busy_seconds\": {:.6}, \"idle_seconds\": {:.6}, \"msamples_per_second\": {:.6}, \"share\": {:.6}{offload}{failed}}}",
                    d.name,
                    d.threads,
                    d.cores,
                    d.tiles,
                    d.pixels,
                    d.samples,
                    d.busy_seconds,
                    (r.seconds - d.busy_seconds).max(0.0),
                    d.samples as f64 / d.busy_seconds.max(1e-9) / 1e6,
                    d.samples as f64 / r.samples.max(1) as f64
                )
            })
            .collect();
        let warnings: Vec<String> = r.warnings.iter().map(|w| format!("\"{}\"", esc(w))).collect();
        format!(
            "{{\n  \"scene\": \"{}\",\n  \"triangles\": {},\n  \"width\": {},\n  \"height\": {},\n  \"samples_per_pixel\": {},\n  \"bounces\": {},\n  \"device\": \"{}\",\n  \"paper_name\": \"{}\",\n  \"tile\": [{}, {}],\n  \"subtile\": [{}, {}],\n  \"bvh_seconds\": {:.6},\n  \"build_seconds\": {:.6},\n  \"arena_bytes\": {},\n  \"encode_seconds\": {:.6},\n  \"render_seconds\": {:.6},\n  \"samples\": {},\n  \"units\": {},\n  \"units_repeated\": {},\n  \"msamples_per_second\": {:.6},\n  \"warnings\": [{}],\n  \"devices\": [\n{}\n  ]\n}}\n",
            esc(&self.scene.name),
            self.build.triangles,
            self.settings.width,
            self.settings.height,
            self.opts.samples,
            self.settings.max_bounces,
            self.device,
            self.device.paper_name(),
            self.opts.tile.0,
            self.opts.tile.1,
            self.args.subtile.0,
            self.args.subtile.1,
            self.build.bvh_seconds,
            self.build.total_seconds,
            self.arena_bytes,
            self.encode_seconds,
            r.seconds,
            r.samples,
            r.units,
            r.units_repeated,
            r.msamples_per_second(),
            warnings.join(", "),
            devices.join(",\n")
        )
    }
}

fn run_info(args: InfoArgs) -> Result<(), String> {
    let (loaded, _) = load_scene_report(&args.scene)?;
    let scene = loaded.scene;
    let settings = kernel_settings(&args.scene)?;
    let (kd, stats) = build(&scene, &settings).map_err(|e| format!("scene '{}': {e}", scene.name))?;
    let arena = encode(&kd.view());
    println!("scene      {}", scene.name);
    println!("meshes     {}", scene.meshes.len());
    println!("triangles  {}", stats.triangles);
    println!("materials  {}", scene.materials.len());
    println!("textures   {}", scene.textures.len());
    let punctual =
        if stats.punctual_lights > 0 { format!(", {} punctual", stats.punctual_lights) } else { String::new() };
    println!(
        "lights     {} ({} emissive triangles{}{punctual})",
        kd.lights.len(),
        stats.emissive_triangles,
        if kd.environment[0].light != u32::MAX { ", environment" } else { "" }
    );
    println!("BVH        {} nodes, built in {:.3} s", stats.bvh_nodes, stats.bvh_seconds);
    if kd.integrator[0].scan_triangles != 0 {
        println!("traversal  every ray tests all {} triangle blocks (cheaper than the tree)", kd.triangle_blocks.len());
    }
    let arithmetic = if kd.integrator[0].fused_triangle_test != 0 {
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
    println!("arena      {} bytes", arena.len());
    for s in section_table(arena.as_bytes()).map_err(|e| e.to_string())? {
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(args) => run_render(args),
        Command::Info(args) => run_info(args),
        Command::Export(args) => run_export(args),
        Command::Coprocessor(args) => run_coprocessor(args),
        Command::Bench(args) => run_bench(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("phitrace: error: {e}");
            ExitCode::FAILURE
        }
    }
}
