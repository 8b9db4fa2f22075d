//! `phitrace render`: a scene rendered with a device spec into a linear EXR
//! (or a PNG preview), with a progress display, a summary and `--stats`.

use super::progress::ProgressDisplay;
use super::scene::{kernel_settings, load_scene_file, SceneArgs};
use super::{given_on_command_line, parse_size, signals};
use clap::Args;
use phitrace::offload::Watchdog;
use phitrace::output::{check_directory, check_writable, write_text, ImageFormat};
use phitrace::render::{plan_controllers, CoprocessorOptions, Device, DeviceSpec, Pin, RenderOptions, TileOrder};
use phitrace::session::Session;
use phitrace::summary::Summary;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args)]
pub struct RenderArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Samples per pixel.
    #[arg(long, default_value_t = 64)]
    pub samples: u32,
    /// Devices: cpu:N, omp:N, omp:NxM, mic, mic:K, joined with '+' (e.g. omp:15+mic), or the paper's
    /// names (CPU16, OMP16, OMP8CPU2, MIC, OMP15MIC, OMP8CPU2MIC). Default: omp with every core.
    #[arg(long)]
    pub device: Option<String>,
    /// Tile size, N or WxH.
    #[arg(long, default_value = "64", value_parser = parse_size)]
    pub tile: (u32, u32),
    /// Sub-tile size of omp devices, N or WxH.
    #[arg(long, default_value = "32", value_parser = parse_size)]
    pub subtile: (u32, u32),
    /// Order of tiles in the queue: centre-out, scanline or hilbert.
    #[arg(long, default_value = "centre-out")]
    pub tile_order: TileOrder,
    /// Render the samples in this many passes over the frame (1 to the sample count).
    #[arg(long, default_value_t = 1)]
    pub passes: u32,
    /// Pin threads to cores: auto (when there are enough cores), on (refuse a spec that does not fit), off.
    #[arg(long, default_value = "auto")]
    pub pin: Pin,
    /// Keep the last tiles whole instead of cutting them finer (lets devices idle at the end).
    #[arg(long)]
    pub no_balance: bool,
    /// Cores given to each coprocessor of a mic device (default: the cores host threads leave, shared out).
    #[arg(long)]
    pub coprocessor_cores: Option<usize>,
    /// Threads of each coprocessor, 1 to 1024 (default: 4 per core, as on the Xeon Phi).
    #[arg(long)]
    pub coprocessor_threads: Option<usize>,
    /// Seconds without a message from a coprocessor (3x that without a finished pixel) before it
    /// is declared hung, killed, and its work given to the other devices; 0: never.
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS", allow_hyphen_values = true)]
    pub watchdog: f64,
    /// Output image: .exr (linear RGBA f32) or .png (8-bit sRGB).
    #[arg(short, long, default_value = "phitrace.exr")]
    pub output: PathBuf,
    /// Write timings and per-device figures as JSON.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// Write a PNG of the image coloured by the device that rendered each pixel.
    #[arg(long)]
    pub tile_map: Option<PathBuf>,
    /// Write each pixel's sample count (with --adaptive, how many it took): .exr the counts,
    /// .png grey levels with the largest count white.
    #[arg(long, value_name = "PATH")]
    pub sample_map: Option<PathBuf>,
    /// No progress bar and no summary.
    #[arg(short, long)]
    pub quiet: bool,
}

pub fn run(args: RenderArgs) -> Result<(), String> {
    // 1. Check what can be checked before anything is loaded.
    signals::install()?;
    check_samples(args.samples)?;
    let machine: Vec<usize> = core_affinity::get_core_ids().unwrap_or_default().iter().map(|c| c.id).collect();
    let device: DeviceSpec = match &args.device {
        Some(s) => s.parse().map_err(|e| format!("{e}"))?,
        None => DeviceSpec::single(Device::Omp { threads: machine.len().max(1) as u32, controllers: 1 }),
    };
    let settings = kernel_settings(&args.scene)?;
    check_writable(&args.output).map_err(|e| e.to_string())?;
    for path in [&args.stats, &args.tile_map].into_iter().flatten() {
        check_directory(path).map_err(|e| e.to_string())?;
    }
    if let Some(map) = &args.sample_map {
        check_writable(map).map_err(|e| format!("--sample-map: {e}"))?;
    }
    if let Some(map) = &args.tile_map {
        if ImageFormat::from_path(map).ok() != Some(ImageFormat::Png) {
            return Err(format!("--tile-map '{}': the tile map is a PNG image", map.display()));
        }
    }

    // 2. The scene, and the render settings a scene file may set (the command line wins).
    let (scene, file) = load_scene_file(&args.scene)?;
    let samples = if given_on_command_line("samples") { args.samples } else { file.samples.unwrap_or(args.samples) };
    let tile = if given_on_command_line("tile") { args.tile } else { file.tile.unwrap_or(args.tile) };
    check_samples(samples)?;
    if args.passes == 0 || args.passes > samples {
        return Err(format!("--passes {} must be between 1 and the sample count ({samples})", args.passes));
    }
    if !(args.watchdog.is_finite() && args.watchdog >= 0.0 && args.watchdog <= 1e6) {
        return Err(format!("--watchdog {} must be 0 (off) or a number of seconds", args.watchdog));
    }
    let watchdog = (args.watchdog > 0.0).then(|| Watchdog::new(Duration::from_secs_f64(args.watchdog)));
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
            watchdog,
        },
        balance_tail: !args.no_balance,
    };
    let plans = plan_controllers(&opts.device, opts.pin, &opts.coprocessor, &machine).map_err(|e| e.to_string())?;
    check_memory(&settings, device.coprocessors())?;

    // 3. Build the arena.
    let session = Session::new(&scene, &settings).map_err(|e| e.to_string())?;
    drop(scene);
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

    // 4. Render, with a progress display on a terminal.
    let total = settings.width as u64 * settings.height as u64 * samples as u64;
    let display = ProgressDisplay::new(!args.quiet, total, &plans);
    let rendered =
        display.run(&signals::STOP, |progress| session.render(&opts, progress)).map_err(|e| e.to_string())?;
    for w in &rendered.stats.warnings {
        eprintln!("phitrace: warning: {w}");
    }

    // 5. The image, the tile map, the summary.
    rendered.write_image_until(&args.output, &signals::STOP).map_err(|e| e.to_string())?;
    if let Some(map) = &args.tile_map {
        rendered.write_tile_map(map).map_err(|e| e.to_string())?;
    }
    if let Some(map) = &args.sample_map {
        rendered.write_sample_map(map).map_err(|e| e.to_string())?;
    }
    let summary = Summary::new(&session, &opts, &rendered, &args.output);
    if !args.quiet {
        eprint!("{}", summary.text());
    }
    if let Some(path) = &args.stats {
        write_text(path, &summary.json()).map_err(|e| e.to_string())?;
    }
    Ok(())
}

pub fn check_samples(samples: u32) -> Result<(), String> {
    if samples == 0 {
        return Err("--samples must be at least 1".into());
    }
    if samples > 1 << 20 {
        return Err(format!("--samples {samples} is more than the {} a pixel can accumulate", 1 << 20));
    }
    Ok(())
}

/// Bytes a frame needs per pixel besides the scene: the film's sums (32),
/// which device rendered it (8) and the image handed to the writer (16).
const FRAME_BYTES_PER_PIXEL: u64 = 56;

/// Refuse a frame the machine's available memory cannot hold: its film,
/// image and every coprocessor's film segment (32 bytes a pixel each).
fn check_memory(settings: &phitrace::build::KernelSettings, coprocessors: u32) -> Result<(), String> {
    let pixels = settings.width as u64 * settings.height as u64;
    let needed = pixels * (FRAME_BYTES_PER_PIXEL + 32 * coprocessors as u64);
    let available = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        let line = m.lines().find(|l| l.starts_with("MemAvailable:"))?;
        line.split_whitespace().nth(1)?.parse::<u64>().ok().map(|kib| kib * 1024)
    });
    match available {
        Some(a) if needed > a => Err(format!(
            "resolution {}x{} needs {:.1} GiB for its film and image, but this machine has {:.1} GiB available",
            settings.width,
            settings.height,
            needed as f64 / (1u64 << 30) as f64,
            a as f64 / (1u64 << 30) as f64
        )),
        _ => Ok(()),
    }
}
