//! `phitrace render`: a scene rendered with a device spec into a linear EXR
//! (or a PNG preview), with a progress display, a summary and `--stats`.

use super::progress::ProgressDisplay;
use super::scene::{kernel_settings, load_scene_file, SceneArgs};
use super::{given_on_command_line, parse_size, signals};
use clap::Args;
use phitrace::build::KernelSettings;
use phitrace::cluster::device_map::DeviceMap;
use phitrace::offload::Watchdog;
use phitrace::output::{check_directory, check_writable, write_text, ImageFormat};
use phitrace::render::{
    local_controllers, machine_cores, ControllerPlan, CoprocessorOptions, Device, DeviceSpec, Pin, RenderOptions,
    Rendered, TileOrder,
};
use phitrace::session::Session;
use phitrace::summary::{RankSummary, Summary};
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
    /// Per-host or per-rank device specs of a distributed render, HOST=SPEC or RANK=SPEC joined
    /// with ',' (e.g. node1=omp:15+mic,node2=omp:16); ranks not named use --device.
    #[arg(long, value_name = "MAP")]
    pub device_map: Option<String>,
    /// No progress bar and no summary.
    #[arg(short, long)]
    pub quiet: bool,
}

/// Render in this process alone (an MPI job's ranks go to `cli::distributed`).
pub fn run(args: RenderArgs) -> Result<(), String> {
    #[cfg(not(feature = "mpi"))]
    if let Some(n) = phitrace::cluster::launcher_size().filter(|&n| n > 1) {
        return Err(format!(
            "started as one of {n} MPI ranks, but this phitrace was built without MPI: each rank would render \
             the whole frame; build it with `--features mpi` (see the README)"
        ));
    }
    signals::install()?;
    let map = args.device_map.as_deref().map(str::parse::<DeviceMap>).transpose()?;
    let host = rustix::system::uname().nodename().to_string_lossy().into_owned();
    let device = map.as_ref().and_then(|m| m.spec_for(0, &host)).cloned();
    let checked = check_args(&args, device, true)?;
    let plans = checked.plans.clone();
    let (session, opts) = load(&args, checked)?;
    if !args.quiet {
        let list: Vec<String> = plans
            .iter()
            .map(|p| {
                let cores = if p.cores.is_empty() { "not pinned".to_string() } else { format!("cores {:?}", p.cores) };
                format!("{} ({} threads, {cores})", p.name, p.threads)
            })
            .collect();
        eprintln!("{} ({}): {}", opts.device, opts.device.paper_name(), list.join(", "));
    }

    // Render, with a progress display on a terminal.
    let names: Vec<String> = plans.iter().map(|p| p.name.clone()).collect();
    let display = ProgressDisplay::new(!args.quiet, frame_samples(&session, &opts), &names);
    let rendered =
        display.run(&signals::STOP, |progress| session.render(&opts, progress)).map_err(|e| e.to_string())?;
    write_outputs(&args, &session, &opts, &rendered, Vec::new())
}

/// Camera samples of the whole frame (for the progress display).
pub fn frame_samples(session: &Session, opts: &RenderOptions) -> u64 {
    session.settings.width as u64 * session.settings.height as u64 * opts.samples as u64
}

/// What the command line asks, checked before anything is loaded.
pub struct Checked {
    pub opts: RenderOptions,
    pub settings: KernelSettings,
    /// The controllers of `opts.device` on this machine.
    pub plans: Vec<ControllerPlan>,
}

/// Check what can be checked before anything is loaded: the sample count,
/// the kernel settings, the device spec (`device` if given, else
/// `--device`, else omp on every core) and its controllers, and, where this
/// process writes them, that the output paths can be written.
pub fn check_args(args: &RenderArgs, device: Option<DeviceSpec>, writes: bool) -> Result<Checked, String> {
    check_samples(args.samples)?;
    let machine = machine_cores();
    let device: DeviceSpec = match (device, &args.device) {
        (Some(d), _) => d,
        (None, Some(s)) => s.parse().map_err(|e| format!("{e}"))?,
        (None, None) => DeviceSpec::single(Device::Omp { threads: machine.len().max(1) as u32, controllers: 1 }),
    };
    let settings = kernel_settings(&args.scene)?;
    if writes {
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
    }
    if !(args.watchdog.is_finite() && args.watchdog >= 0.0 && args.watchdog <= 1e6) {
        return Err(format!("--watchdog {} must be 0 (off) or a number of seconds", args.watchdog));
    }
    let watchdog = (args.watchdog > 0.0).then(|| Watchdog::new(Duration::from_secs_f64(args.watchdog)));
    let opts = RenderOptions {
        device,
        samples: args.samples,
        tile: args.tile,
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
    let plans = local_controllers(&opts).map_err(|e| e.to_string())?;
    Ok(Checked { opts, settings, plans })
}

/// Load the scene, take the render settings a scene file may set (the
/// command line wins), and build the arena.
pub fn load(args: &RenderArgs, checked: Checked) -> Result<(Session, RenderOptions), String> {
    let Checked { mut opts, settings, .. } = checked;
    let started = std::time::Instant::now();
    let (scene, file) = load_scene_file(&args.scene)?;
    let import_seconds = started.elapsed().as_secs_f64();
    if !given_on_command_line("samples") {
        opts.samples = file.samples.unwrap_or(opts.samples);
    }
    if !given_on_command_line("tile") {
        opts.tile = file.tile.unwrap_or(opts.tile);
    }
    check_samples(opts.samples)?;
    if opts.passes == 0 || opts.passes > opts.samples {
        return Err(format!("--passes {} must be between 1 and the sample count ({})", opts.passes, opts.samples));
    }
    check_memory(&settings, opts.device.coprocessors())?;
    let settings = KernelSettings { pixel_samples: opts.samples, ..settings };
    let mut session = Session::new(&scene, &settings).map_err(|e| e.to_string())?;
    drop(scene);
    session.release_build_memory();
    session.import_seconds = import_seconds;
    Ok((session, opts))
}

/// Write the image, the tile and sample maps, the summary and `--stats`.
pub fn write_outputs(
    args: &RenderArgs,
    session: &Session,
    opts: &RenderOptions,
    rendered: &Rendered,
    ranks: Vec<RankSummary>,
) -> Result<(), String> {
    for w in &rendered.stats.warnings {
        eprintln!("phitrace: warning: {w}");
    }
    rendered.write_image_until(&args.output, &signals::STOP).map_err(|e| e.to_string())?;
    if let Some(map) = &args.tile_map {
        rendered.write_tile_map(map).map_err(|e| e.to_string())?;
    }
    if let Some(map) = &args.sample_map {
        rendered.write_sample_map(map).map_err(|e| e.to_string())?;
    }
    let mut summary = Summary::new(session, opts, rendered, &args.output);
    summary.ranks = ranks;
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
fn check_memory(settings: &KernelSettings, coprocessors: u32) -> Result<(), String> {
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
