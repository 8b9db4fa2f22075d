//! The paper-reproduction benchmark runner: the sweeps of the paper's
//! Tables 1 to 4 on this machine, with CSV, Markdown and plots, plus the
//! scaling fit, memory against triangle count and micro benchmarks.
//!
//! Entry points: `cargo bench --bench paper -- --scale S --out DIR` and
//! `phitrace bench --scale S --out DIR`; both call [`run`].
//!
//! # Configurations
//!
//! The paper's node has 16 cores and a separate Xeon Phi card. Here the
//! coprocessor is a process on the same machine, so the paper's
//! configurations are mapped onto the machine's `n` logical CPUs
//! ([`configurations`]):
//!
//! | paper | here | 16 cores | 2 cores |
//! |---|---|---|---|
//! | CPU16 | `cpu:n` | `cpu:16` | `cpu:2` |
//! | OMP16 | `omp:n` | `omp:16` | `omp:2` |
//! | OMP8CPU2 | `omp:(n/2)x2` | `omp:8x2` | `omp:1x2` |
//! | MIC | `mic` on the whole machine | `mic` (16 cores) | `mic` (2 cores) |
//! | OMP15MIC | `omp:(n-1)+mic`, the coprocessor on the core left | `omp:15+mic` | `omp:1+mic` |
//! | OMP8CPU2MIC | `n >= 16`: `omp:(n/2)x2+mic` (the coprocessor shares the cores, as the paper's card is extra); `3 <= n < 16`: `omp:((n-1)/2)x2+mic`, the coprocessor on the cores left; `n <= 2`: `cpu:1+mic` | `omp:8x2+mic` | `cpu:1+mic` |
//!
//! For the hybrid efficiency, each hybrid's host part alone (`omp:15`,
//! `cpu:1`, ...) and the coprocessor alone on the cores it gets in the hybrid
//! (`MIC@k`) are added to the tile sweeps as reference rows, unless a paper
//! configuration already is that device.

use crate::build::{build, BuildError, KernelSettings};
use crate::builtin;
use crate::offload::{Coprocessor, CoprocessorConfig};
use crate::render::{plan_controllers, render, CoprocessorOptions, Pin, Progress, RenderError, RenderOptions, Tile};
use crate::render::{Device, DeviceSpec};
use glam::{Vec2, Vec3A};
use phitrace_protocol::Channel;
use phitrace_protocol::Frame;
use phitrace_shared::kernel::camera::camera_ray;
use phitrace_shared::kernel::{count_hits, Isa};
use phitrace_shared::sampling::XorShift64;
use phitrace_shared::{decode, encode, ArenaBuf, KernelGlobals};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;
use thiserror::Error;

/// How big the sweeps are.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Scale {
    /// Seconds in total: for the test suite.
    Tiny,
    /// Minutes on 2 cores (the default).
    #[default]
    Small,
    /// The paper's sizes: 2048x2048, 256 spp, detail 1 (hours).
    Paper,
}

impl std::str::FromStr for Scale {
    type Err = String;
    fn from_str(s: &str) -> Result<Scale, String> {
        match s {
            "tiny" => Ok(Scale::Tiny),
            "small" => Ok(Scale::Small),
            "paper" => Ok(Scale::Paper),
            _ => Err(format!("scale '{s}' is not one of tiny, small, paper")),
        }
    }
}

impl std::fmt::Display for Scale {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Scale::Tiny => "tiny",
            Scale::Small => "small",
            Scale::Paper => "paper",
        })
    }
}

/// The sizes of every sweep at one scale.
#[derive(Clone, Debug)]
pub struct ScaleParams {
    /// Frame side of Tables 1, 3 and 4 (the paper: 2048).
    pub res: u32,
    /// Samples per pixel of Tables 1, 2 and 4 (the paper: 256).
    pub spp: u32,
    pub tatra_detail: f32,
    pub bones_detail: f32,
    pub bounces: u32,
    /// Runs per point (median, min and max are recorded).
    pub runs: usize,
    /// Tile sides of Tables 1 and 4.
    pub tiles: Vec<u32>,
    /// Frame sides of Table 2 (the paper: 256 to 2048, `res/8` to `res`).
    pub resolutions: Vec<u32>,
    /// Samples of Table 3 (the paper: 32 to 1024, `spp/8` to `4 spp`).
    pub samples: Vec<u32>,
    /// Tile side of Tables 2 and 3 (the paper: 512, `res/4`).
    pub fixed_tile: u32,
    /// Detail levels of the memory table.
    pub memory_details: Vec<(&'static str, f32)>,
    /// Cornell frame side and samples of the kernel micro benchmark.
    pub micro_res: u32,
    pub micro_spp: u32,
    /// Rays per BVH micro benchmark, round trips of the offload one.
    pub micro_rays: usize,
    pub micro_round_trips: usize,
}

/// Tile sides from 16 (the scaled stand-in for the paper's 32x32) in
/// powers of two below `res`, then the full frame.
pub fn tile_sizes(res: u32) -> Vec<u32> {
    let mut v: Vec<u32> = std::iter::successors(Some(16u32), |t| Some(t * 2)).take_while(|&t| t < res).collect();
    v.push(res);
    v
}

impl Scale {
    pub fn params(self) -> ScaleParams {
        match self {
            Scale::Tiny => ScaleParams {
                res: 32,
                spp: 2,
                tatra_detail: 0.002,
                bones_detail: 0.002,
                bounces: 4,
                runs: 1,
                tiles: tile_sizes(32),
                resolutions: vec![16, 32],
                samples: vec![1, 2],
                fixed_tile: 16,
                memory_details: vec![("tatra", 0.001), ("tatra", 0.002), ("bones", 0.001), ("bones", 0.002)],
                micro_res: 16,
                micro_spp: 2,
                micro_rays: 2_000,
                micro_round_trips: 200,
            },
            Scale::Small => ScaleParams {
                res: 256,
                spp: 16,
                tatra_detail: 0.1,
                bones_detail: 0.05,
                bounces: 8,
                runs: 3,
                tiles: tile_sizes(256),
                resolutions: vec![32, 64, 128, 256],
                samples: vec![2, 4, 8, 16, 32, 64],
                fixed_tile: 64,
                memory_details: vec![
                    ("tatra", 0.025),
                    ("tatra", 0.05),
                    ("tatra", 0.1),
                    ("bones", 0.0125),
                    ("bones", 0.025),
                    ("bones", 0.05),
                ],
                micro_res: 64,
                micro_spp: 16,
                micro_rays: 200_000,
                micro_round_trips: 5_000,
            },
            Scale::Paper => ScaleParams {
                res: 2048,
                spp: 256,
                tatra_detail: 1.0,
                bones_detail: 1.0,
                bounces: 8,
                runs: 3,
                tiles: tile_sizes(2048),
                resolutions: vec![256, 512, 1024, 2048],
                samples: vec![32, 64, 128, 256, 512, 1024],
                fixed_tile: 512,
                memory_details: vec![
                    ("tatra", 0.1),
                    ("tatra", 0.3),
                    ("tatra", 1.0),
                    ("bones", 0.1),
                    ("bones", 0.3),
                    ("bones", 1.0),
                ],
                micro_res: 256,
                micro_spp: 64,
                micro_rays: 1_000_000,
                micro_round_trips: 20_000,
            },
        }
    }
}

/// What a configuration is for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Role {
    /// One of the paper's rows.
    Paper,
    /// A single-device reference row for the hybrid efficiency.
    Reference,
}

/// One device configuration of the sweeps.
#[derive(Clone, Debug)]
pub struct Config {
    /// The paper's name (`OMP15MIC`), or a reference row's (`MIC@1 (mic part)`).
    pub label: String,
    /// The device spec as `--device` takes it.
    pub spec: String,
    /// Cores given to each coprocessor (`None`: the cores the host threads leave).
    pub cop_cores: Option<usize>,
    /// The controllers, their threads and cores on this machine.
    pub mapping: String,
    pub role: Role,
    /// For a hybrid: the labels of its host part alone and its coprocessor alone.
    pub parts: Option<(String, String)>,
}

fn ranges(cores: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < cores.len() {
        let mut j = i;
        while j + 1 < cores.len() && cores[j + 1] == cores[j] + 1 {
            j += 1;
        }
        out.push(if j == i { cores[i].to_string() } else { format!("{}-{}", cores[i], cores[j]) });
        i = j + 1;
    }
    out.join(" ")
}

/// Controllers of `spec` on `machine` as one line without commas, e.g.
/// `omp0 1 thr on cpu 0; mic0 4 thr on cpu 1`.
fn mapping(spec: &DeviceSpec, cop_cores: Option<usize>, machine: &[usize]) -> (String, Vec<usize>) {
    let cop = CoprocessorOptions { program: None, cores: cop_cores, threads: None };
    match plan_controllers(spec, Pin::Auto, &cop, machine) {
        Ok(plans) => {
            let mic_cores = plans.iter().filter(|p| p.name.starts_with("mic")).map(|p| p.cores.len()).collect();
            let text = plans
                .iter()
                .map(|p| {
                    let on = if p.cores.is_empty() {
                        "unpinned".to_string()
                    } else {
                        format!("on cpu {}", ranges(&p.cores))
                    };
                    format!("{} {} thr {on}", p.name, p.threads)
                })
                .collect::<Vec<_>>()
                .join("; ");
            (text, mic_cores)
        }
        Err(e) => (format!("not plannable: {e}").replace(',', ";"), Vec::new()),
    }
}

/// The paper's configurations on a machine with these logical CPUs, then the
/// reference rows their hybrids need (see the module documentation).
pub fn configurations(machine: &[usize]) -> Vec<Config> {
    let n = machine.len().max(1);
    let half = (n / 2).max(1);
    let host15 = n.saturating_sub(1).max(1);
    let hybrid2 = if n >= 16 {
        format!("omp:{}x2+mic", n / 2)
    } else if n >= 3 {
        format!("omp:{}x2+mic", (n - 1) / 2)
    } else {
        "cpu:1+mic".to_string()
    };
    let paper = [
        ("CPU16", format!("cpu:{n}")),
        ("OMP16", format!("omp:{n}")),
        ("OMP8CPU2", format!("omp:{half}x2")),
        ("MIC", "mic".to_string()),
        ("OMP15MIC", format!("omp:{host15}+mic")),
        ("OMP8CPU2MIC", hybrid2),
    ];
    let mut configs: Vec<Config> = paper
        .iter()
        .map(|(label, spec)| {
            let parsed: DeviceSpec = spec.parse().expect("built-in spec");
            Config {
                label: label.to_string(),
                spec: spec.clone(),
                cop_cores: None,
                mapping: mapping(&parsed, None, machine).0,
                role: Role::Paper,
                parts: None,
            }
        })
        .collect();
    let mut refs: Vec<Config> = Vec::new();
    for i in 0..configs.len() {
        let parsed: DeviceSpec = configs[i].spec.parse().expect("built-in spec");
        if parsed.coprocessors() == 0 || parsed.threads() == 0 {
            continue;
        }
        let host =
            DeviceSpec { parts: parsed.parts.iter().filter(|d| !matches!(d, Device::Mic { .. })).cloned().collect() };
        let host_spec = host.to_string();
        let (_, mic_cores) = mapping(&parsed, None, machine);
        let k =
            mic_cores.first().copied().filter(|&k| k > 0).unwrap_or(n.saturating_sub(host.threads() as usize).max(1));
        let find = |all: &[Config], refs: &[Config], spec: &str, cores: Option<usize>| {
            all.iter().chain(refs).find(|c| c.spec == spec && c.cop_cores == cores).map(|c| c.label.clone())
        };
        let host_label = match find(&configs, &refs, &host_spec, None) {
            Some(l) => l,
            None => {
                let label = format!("{} (host part)", host.paper_name());
                refs.push(Config {
                    label: label.clone(),
                    mapping: mapping(&host, None, machine).0,
                    spec: host_spec,
                    cop_cores: None,
                    role: Role::Reference,
                    parts: None,
                });
                label
            }
        };
        let mic_label = match find(&configs, &refs, "mic", Some(k)) {
            Some(l) => l,
            None => {
                let label = format!("MIC@{k} (mic part)");
                let mic: DeviceSpec = "mic".parse().expect("built-in spec");
                refs.push(Config {
                    label: label.clone(),
                    spec: "mic".into(),
                    cop_cores: Some(k),
                    mapping: mapping(&mic, Some(k), machine).0,
                    role: Role::Reference,
                    parts: None,
                });
                label
            }
        };
        configs[i].parts = Some((host_label, mic_label));
    }
    configs.extend(refs);
    configs
}

/// The machine the sweeps ran on.
#[derive(Clone, Debug)]
pub struct Machine {
    pub logical_cpus: usize,
    pub cpu_model: Option<String>,
    pub os: String,
    /// UTC, `YYYY-MM-DD HH:MM`.
    pub date: String,
}

fn utc_now() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02} UTC", rem / 3600, rem % 3600 / 60)
}

impl Machine {
    pub fn detect(logical_cpus: usize) -> Machine {
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        });
        let pretty = std::fs::read_to_string("/etc/os-release").ok().and_then(|s| {
            s.lines().find_map(|l| l.strip_prefix("PRETTY_NAME=")).map(|v| v.trim_matches('"').to_string())
        });
        let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").ok().map(|s| s.trim().to_string());
        let mut os = std::env::consts::OS.to_string();
        if let Some(p) = pretty {
            os = format!("{os}, {p}");
        }
        if let Some(k) = kernel {
            os = format!("{os}, kernel {k}");
        }
        Machine { logical_cpus, cpu_model, os, date: utc_now() }
    }
}

/// What the sweep varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    Tile,
    Resolution,
    Samples,
}

/// One measured point: the median, min and max of `runs` renders.
#[derive(Clone, Debug)]
pub struct Point {
    pub table: u32,
    pub scene: String,
    pub label: String,
    pub spec: String,
    pub cores: String,
    pub tile: u32,
    pub res: u32,
    pub spp: u32,
    pub median_s: f64,
    pub min_s: f64,
    pub max_s: f64,
    pub runs: usize,
}

impl Point {
    fn x(&self, axis: Axis) -> u32 {
        match axis {
            Axis::Tile => self.tile,
            Axis::Resolution => self.res,
            Axis::Samples => self.spp,
        }
    }
}

/// One of the paper's tables as measured here.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub table: u32,
    pub scene: String,
    pub detail: f32,
    pub triangles: usize,
    pub axis: Axis,
    /// The values of the axis, in order.
    pub xs: Vec<u32>,
    pub configs: Vec<Config>,
    pub points: Vec<Point>,
    /// Fixed sizes, e.g. `128x128 px, 8 spp`.
    pub fixed: String,
}

impl Sweep {
    pub fn name(&self) -> String {
        format!("table{}", self.table)
    }

    pub fn point(&self, label: &str, x: u32) -> Option<&Point> {
        self.points.iter().find(|p| p.label == label && p.x(self.axis) == x)
    }

    /// `(hybrid label, x, measured s, ideal s, efficiency)` for every hybrid
    /// whose parts were measured in this sweep.
    pub fn efficiency(&self) -> Vec<(String, u32, f64, f64, f64)> {
        let mut out = Vec::new();
        for c in &self.configs {
            let Some((host, mic)) = &c.parts else { continue };
            for &x in &self.xs {
                let (Some(t), Some(th), Some(tm)) = (self.point(&c.label, x), self.point(host, x), self.point(mic, x))
                else {
                    continue;
                };
                let ideal = 1.0 / (1.0 / th.median_s + 1.0 / tm.median_s);
                out.push((c.label.clone(), x, t.median_s, ideal, ideal / t.median_s));
            }
        }
        out
    }
}

/// Arena size and build memory of one scene at one detail level.
#[derive(Clone, Debug)]
pub struct MemoryRow {
    pub scene: String,
    pub detail: f32,
    pub triangles: usize,
    pub arena_bytes: usize,
    /// Peak resident memory of building and encoding over the RSS before (VmHWM), when readable.
    pub build_peak_bytes: Option<u64>,
    pub build_seconds: f64,
}

/// A micro benchmark and its reference, measured in the same run.
#[derive(Clone, Debug)]
pub struct MicroRow {
    pub name: String,
    pub figure: f64,
    pub unit: String,
    pub reference_name: String,
    pub reference: f64,
}

/// The exponent of time against pixels x samples.
#[derive(Clone, Debug)]
pub struct Fit {
    pub label: String,
    pub exponent: f64,
    pub points: usize,
}

/// Everything a run measured, and the files it wrote.
#[derive(Clone, Debug)]
pub struct Report {
    pub scale: Scale,
    pub machine: Machine,
    pub sweeps: Vec<Sweep>,
    pub fits: Vec<Fit>,
    pub memory: Vec<MemoryRow>,
    pub micro: Vec<MicroRow>,
    pub files: Vec<PathBuf>,
    pub seconds: f64,
}

/// How to run.
#[derive(Clone, Debug, Default)]
pub struct PaperOptions {
    pub scale: Scale,
    pub out: PathBuf,
    /// The `phitrace` executable coprocessors run; default: this executable.
    pub program: Option<PathBuf>,
    /// Runs per point instead of the scale's.
    pub runs: Option<usize>,
    /// Leave out the memory table and the micro benchmarks.
    pub skip_micro: bool,
}

#[derive(Debug, Error)]
pub enum PaperError {
    #[error("cannot create the output directory '{path}': {source}")]
    OutputDir { path: PathBuf, source: std::io::Error },
    #[error("cannot write '{path}': {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("building {scene} (detail {detail}): {source}")]
    Build { scene: String, detail: f32, source: BuildError },
    #[error("table {table}, {label} ({spec}), tile {tile}, {res}x{res} px, {spp} spp: {source}")]
    Render { table: u32, label: String, spec: String, tile: u32, res: u32, spp: u32, source: Box<RenderError> },
    #[error("plot '{path}': {what}")]
    Plot { path: PathBuf, what: String },
    #[error("micro benchmark {what}: {why}")]
    Micro { what: String, why: String },
    #[error("no built-in scene '{0}'")]
    Scene(String),
}

/// Runs, timing and the ETA over all sweeps.
struct Runner {
    program: PathBuf,
    runs: usize,
    started: Instant,
    work_done: f64,
    work_total: f64,
}

/// Work of one render for the ETA: its samples plus a fixed cost for start-up.
fn work(res: u32, spp: u32) -> f64 {
    res as f64 * res as f64 * spp as f64 + 50_000.0
}

fn fmt_s(s: f64) -> String {
    if s >= 100.0 {
        format!("{s:.0}")
    } else if s >= 10.0 {
        format!("{s:.1}")
    } else if s >= 1.0 {
        format!("{s:.2}")
    } else {
        format!("{s:.3}")
    }
}

impl Runner {
    fn arena(&self, scene: &str, detail: f32, res: u32, bounces: u32) -> Result<(ArenaBuf, usize), PaperError> {
        let s = builtin::builtin(scene, detail).ok_or_else(|| PaperError::Scene(scene.into()))?;
        let settings = KernelSettings { width: res, height: res, max_bounces: bounces, ..Default::default() };
        let (kd, stats) =
            build(&s, &settings).map_err(|source| PaperError::Build { scene: scene.into(), detail, source })?;
        Ok((encode(&kd.view()), stats.triangles))
    }

    #[allow(clippy::too_many_arguments)]
    fn measure(
        &mut self,
        table: u32,
        scene: &str,
        arena: &[u8],
        c: &Config,
        tile: u32,
        res: u32,
        spp: u32,
        step: (usize, usize),
    ) -> Result<Point, PaperError> {
        let mut opts = RenderOptions::new(c.spec.parse().expect("built-in spec"), spp);
        opts.tile = (tile, tile);
        opts.coprocessor =
            CoprocessorOptions { program: Some(self.program.clone()), cores: c.cop_cores, threads: None };
        let mut times = Vec::with_capacity(self.runs);
        for _ in 0..self.runs {
            let (_, stats) = render(arena, &opts, &Progress::default()).map_err(|source| PaperError::Render {
                table,
                label: c.label.clone(),
                spec: c.spec.clone(),
                tile,
                res,
                spp,
                source: Box::new(source),
            })?;
            times.push(stats.seconds);
            self.work_done += work(res, spp);
        }
        times.sort_by(f64::total_cmp);
        let p = Point {
            table,
            scene: scene.into(),
            label: c.label.clone(),
            spec: c.spec.clone(),
            cores: c.mapping.clone(),
            tile,
            res,
            spp,
            median_s: times[times.len() / 2],
            min_s: times[0],
            max_s: times[times.len() - 1],
            runs: times.len(),
        };
        let elapsed = self.started.elapsed().as_secs_f64();
        let eta = elapsed / self.work_done.max(1.0) * (self.work_total - self.work_done).max(0.0);
        eprintln!(
            "paper: table {table} ({scene}) {}/{}: {} tile {tile} {res}x{res} {spp} spp: {} s (min {}, max {}); elapsed {:.0} s, sweeps eta ~{:.0} s",
            step.0,
            step.1,
            c.label,
            fmt_s(p.median_s),
            fmt_s(p.min_s),
            fmt_s(p.max_s),
            elapsed,
            eta
        );
        Ok(p)
    }
}

/// Run every sweep, write the files into `opts.out` and return what was measured.
pub fn run(opts: &PaperOptions) -> Result<Report, PaperError> {
    let started = Instant::now();
    std::fs::create_dir_all(&opts.out).map_err(|source| PaperError::OutputDir { path: opts.out.clone(), source })?;
    if !opts.out.is_dir() {
        return Err(PaperError::OutputDir {
            path: opts.out.clone(),
            source: std::io::Error::new(std::io::ErrorKind::NotADirectory, "not a directory"),
        });
    }
    let p = opts.scale.params();
    let machine_cores: Vec<usize> =
        core_affinity::get_core_ids().map(|c| c.iter().map(|c| c.id).collect()).unwrap_or_else(|| vec![0]);
    let machine = Machine::detect(machine_cores.len());
    let configs = configurations(&machine_cores);
    eprintln!(
        "paper: scale {}, {} logical CPUs ({}), {}",
        opts.scale,
        machine.logical_cpus,
        machine.cpu_model.as_deref().unwrap_or("model unknown"),
        machine.date
    );
    for c in &configs {
        let cop = c.cop_cores.map_or(String::new(), |k| format!(" (coprocessor on {k} core(s))"));
        eprintln!("paper:   {:<24} = {}{cop}: {}", c.label, c.spec, c.mapping);
    }
    let small_rows: Vec<Config> =
        configs.iter().filter(|c| ["CPU16", "OMP16", "MIC", "OMP15MIC"].contains(&c.label.as_str())).cloned().collect();
    let runs = opts.runs.unwrap_or(p.runs).max(1);
    let tile_work: f64 = p.tiles.len() as f64 * configs.len() as f64 * work(p.res, p.spp);
    let res_work: f64 = p.resolutions.iter().map(|&r| work(r, p.spp)).sum::<f64>() * small_rows.len() as f64;
    let spp_work: f64 = p.samples.iter().map(|&s| work(p.res, s)).sum::<f64>() * small_rows.len() as f64;
    let mut runner = Runner {
        program: opts.program.clone().unwrap_or_else(|| CoprocessorConfig::default().program),
        runs,
        started,
        work_done: 0.0,
        work_total: (2.0 * tile_work + res_work + spp_work) * runs as f64,
    };
    let mut files = Vec::new();
    let mut sweeps = Vec::new();
    let bounces = p.bounces;

    // Tables 1 and 4: every configuration at every tile size.
    for (table, scene, detail) in [(1, "tatra", p.tatra_detail), (4, "bones", p.bones_detail)] {
        eprintln!("paper: table {table}: {scene} detail {detail}, building");
        let (arena, triangles) = runner.arena(scene, detail, p.res, bounces)?;
        let mut points = Vec::new();
        let total = configs.len() * p.tiles.len();
        for c in &configs {
            for &t in &p.tiles {
                let step = (points.len() + 1, total);
                points.push(runner.measure(table, scene, arena.as_bytes(), c, t, p.res, p.spp, step)?);
            }
        }
        let sweep = Sweep {
            table,
            scene: scene.into(),
            detail,
            triangles,
            axis: Axis::Tile,
            xs: p.tiles.clone(),
            configs: configs.clone(),
            points,
            fixed: format!("{r}x{r} px, {} spp, {bounces} bounces", p.spp, r = p.res),
        };
        files.extend(write_sweep(&opts.out, &sweep, runs)?);
        sweeps.push(sweep);
    }

    // Table 2: resolution at a fixed tile size; Table 3: samples.
    let (t1_arena, t1_triangles) = runner.arena("tatra", p.tatra_detail, p.res, bounces)?;
    let mut points = Vec::new();
    let total = small_rows.len() * p.resolutions.len();
    for &r in &p.resolutions {
        let (arena, _) =
            if r == p.res { (t1_arena.clone(), 0) } else { runner.arena("tatra", p.tatra_detail, r, bounces)? };
        for c in &small_rows {
            let step = (points.len() + 1, total);
            points.push(runner.measure(2, "tatra", arena.as_bytes(), c, p.fixed_tile, r, p.spp, step)?);
        }
    }
    let sweep2 = Sweep {
        table: 2,
        scene: "tatra".into(),
        detail: p.tatra_detail,
        triangles: t1_triangles,
        axis: Axis::Resolution,
        xs: p.resolutions.clone(),
        configs: small_rows.clone(),
        points,
        fixed: format!("tile {t}x{t}, {} spp, {bounces} bounces", p.spp, t = p.fixed_tile),
    };
    files.extend(write_sweep(&opts.out, &sweep2, runs)?);
    let mut points = Vec::new();
    let total = small_rows.len() * p.samples.len();
    for c in &small_rows {
        for &s in &p.samples {
            let step = (points.len() + 1, total);
            points.push(runner.measure(3, "tatra", t1_arena.as_bytes(), c, p.fixed_tile, p.res, s, step)?);
        }
    }
    let sweep3 = Sweep {
        table: 3,
        scene: "tatra".into(),
        detail: p.tatra_detail,
        triangles: t1_triangles,
        axis: Axis::Samples,
        xs: p.samples.clone(),
        configs: small_rows.clone(),
        points,
        fixed: format!("tile {t}x{t}, {r}x{r} px, {bounces} bounces", t = p.fixed_tile, r = p.res),
    };
    files.extend(write_sweep(&opts.out, &sweep3, runs)?);
    let fits = fit_scaling(&[&sweep2, &sweep3], &small_rows);
    sweeps.insert(1, sweep2);
    sweeps.insert(2, sweep3);

    let (memory, micro) = if opts.skip_micro {
        (Vec::new(), Vec::new())
    } else {
        eprintln!("paper: memory against triangle count");
        let memory = memory_rows(&runner, &p)?;
        eprintln!("paper: micro benchmarks");
        let micro = micro_rows(&runner, &p, t1_arena.as_bytes(), machine_cores.len())?;
        (memory, micro)
    };
    drop(t1_arena);
    let mut report = Report {
        scale: opts.scale,
        machine,
        sweeps,
        fits,
        memory,
        micro,
        files,
        seconds: started.elapsed().as_secs_f64(),
    };
    let summary = opts.out.join("summary.md");
    write_file(&summary, summary_markdown(&report, runs).as_bytes())?;
    report.files.push(summary);
    eprintln!("paper: done in {:.0} s; summary in {}", report.seconds, opts.out.join("summary.md").display());
    Ok(report)
}

/// Least-squares slope of ln(time) against ln(pixels x samples), per
/// configuration, over the points of Tables 2 and 3 together.
pub fn fit_scaling(sweeps: &[&Sweep], configs: &[Config]) -> Vec<Fit> {
    let mut out = Vec::new();
    for c in configs {
        let xy: Vec<(f64, f64)> = sweeps
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| p.label == c.label && p.median_s > 0.0)
            .map(|p| ((p.res as f64 * p.res as f64 * p.spp as f64).ln(), p.median_s.ln()))
            .collect();
        if let Some(exponent) = slope(&xy) {
            out.push(Fit { label: c.label.clone(), exponent, points: xy.len() });
        }
    }
    out
}

/// The least-squares slope of `y` against `x`.
pub fn slope(xy: &[(f64, f64)]) -> Option<f64> {
    let n = xy.len() as f64;
    if xy.len() < 2 {
        return None;
    }
    let (mx, my) = (xy.iter().map(|p| p.0).sum::<f64>() / n, xy.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = xy.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

fn status_kib(key: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(key))?;
    line[key.len()..].trim().trim_end_matches("kB").trim().parse().ok()
}

/// Build and encode `SCENE:DETAIL` in this (fresh) process and report one
/// line: `triangles arena_bytes rss_before_kib hwm_kib seconds`. `phitrace
/// bench --memory-probe SCENE:DETAIL` runs it, so that the peak resident
/// memory is the build's alone, not memory an earlier build left mapped.
pub fn memory_probe(what: &str) -> Result<String, PaperError> {
    let bad = || PaperError::Micro { what: "memory probe".into(), why: format!("'{what}' is not SCENE:DETAIL") };
    let (scene, detail) = what.split_once(':').ok_or_else(bad)?;
    let detail: f32 = detail.parse().map_err(|_| bad())?;
    let s = builtin::builtin(scene, detail).ok_or_else(|| PaperError::Scene(scene.into()))?;
    let _ = std::fs::write("/proc/self/clear_refs", "5");
    let before = status_kib("VmRSS:").unwrap_or(0);
    let t = Instant::now();
    let settings = KernelSettings { width: 64, height: 64, ..Default::default() };
    let (kd, stats) =
        build(&s, &settings).map_err(|source| PaperError::Build { scene: scene.into(), detail, source })?;
    let arena = encode(&kd.view());
    let seconds = t.elapsed().as_secs_f64();
    let hwm = status_kib("VmHWM:").unwrap_or(0);
    Ok(format!("{} {} {before} {hwm} {seconds:.4}", stats.triangles, arena.len()))
}

fn memory_rows(runner: &Runner, p: &ScaleParams) -> Result<Vec<MemoryRow>, PaperError> {
    let mut rows = Vec::new();
    for &(scene, detail) in &p.memory_details {
        let out = std::process::Command::new(&runner.program)
            .args(["bench", "--memory-probe", &format!("{scene}:{detail}")])
            .stderr(std::process::Stdio::inherit())
            .output();
        let fields: Vec<f64> = match &out {
            Ok(o) if o.status.success() => {
                String::from_utf8_lossy(&o.stdout).split_whitespace().filter_map(|f| f.parse().ok()).collect()
            }
            _ => Vec::new(),
        };
        if let [triangles, arena, before, hwm, seconds] = fields[..] {
            rows.push(MemoryRow {
                scene: scene.into(),
                detail,
                triangles: triangles as usize,
                arena_bytes: arena as usize,
                build_peak_bytes: (hwm > 0.0).then(|| (hwm - before).max(0.0) as u64 * 1024),
                build_seconds: seconds,
            });
            continue;
        }
        // No probe process: the arena size alone, built here.
        eprintln!("paper: memory probe of {scene}:{detail} failed ({out:?}); recording the arena size only");
        let t = Instant::now();
        let (arena, triangles) = runner.arena(scene, detail, 64, p.bounces)?;
        rows.push(MemoryRow {
            scene: scene.into(),
            detail,
            triangles,
            arena_bytes: arena.len(),
            build_peak_bytes: None,
            build_seconds: t.elapsed().as_secs_f64(),
        });
    }
    Ok(rows)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn scene_bounds(kg: &KernelGlobals<'_>) -> (Vec3A, Vec3A) {
    let mut lo = Vec3A::splat(f32::INFINITY);
    let mut hi = Vec3A::splat(f32::NEG_INFINITY);
    for t in (0..kg.triangle_count()).map(|i| kg.triangle(i)) {
        let v = Vec3A::from_slice(&t.v0[..3]);
        lo = lo.min(v);
        hi = hi.max(v);
    }
    (lo, hi)
}

/// Ray throughput of one kind of ray, one thread, median of the runs.
pub struct RayRate {
    pub label: &'static str,
    /// Closest-hit Mrays/s.
    pub closest: f64,
    /// Shadow (any-hit) Mrays/s, rays of a tenth of the scene diagonal.
    pub shadow: f64,
}

/// Closest-hit and shadow Mrays/s for `n` coherent camera rays (spread over
/// the image) and `n` incoherent random rays (origins in the scene box,
/// random directions), one thread, median of `runs`, traced by the
/// kernel's instruction set for this CPU ([`Isa::best`]).
pub fn ray_throughput(kg: &KernelGlobals<'_>, n: usize, runs: usize) -> [RayRate; 2] {
    let cam = &kg.camera[0];
    let side = (n as f64).sqrt().ceil() as usize;
    let coherent: Vec<(Vec3A, Vec3A)> = (0..n)
        .map(|i| {
            let (x, y) =
                ((i % side) as u32 * cam.width / side as u32, (i / side % side) as u32 * cam.height / side as u32);
            camera_ray(cam, x.min(cam.width - 1), y.min(cam.height - 1), Vec2::splat(0.5), Vec2::ZERO)
        })
        .collect();
    let (lo, hi) = scene_bounds(kg);
    let mut rng = XorShift64(0x9e37_79b9_7f4a_7c15);
    let incoherent: Vec<(Vec3A, Vec3A)> = (0..n)
        .map(|_| {
            let o = lo + (hi - lo) * Vec3A::new(rng.next_f32(), rng.next_f32(), rng.next_f32());
            let d = Vec3A::new(rng.next_f32() - 0.5, rng.next_f32() - 0.5, rng.next_f32() - 0.5).normalize_or(Vec3A::Y);
            (o, d)
        })
        .collect();
    let shadow_len = 0.1 * (hi - lo).length();
    let rate = |rays: &[(Vec3A, Vec3A)], shadow: bool| {
        median(
            (0..runs.max(1))
                .map(|_| {
                    let t = Instant::now();
                    let count = count_hits(Isa::best(), kg, rays, shadow.then_some(shadow_len));
                    std::hint::black_box(count);
                    n as f64 / t.elapsed().as_secs_f64() / 1e6
                })
                .collect(),
        )
    };
    [
        RayRate { label: "coherent camera rays", closest: rate(&coherent, false), shadow: rate(&coherent, true) },
        RayRate { label: "incoherent random rays", closest: rate(&incoherent, false), shadow: rate(&incoherent, true) },
    ]
}

fn micro_rows(
    runner: &Runner,
    p: &ScaleParams,
    tatra: &[u8],
    machine_cores: usize,
) -> Result<Vec<MicroRow>, PaperError> {
    let err = |what: &str| {
        let what = what.to_string();
        move |e: &dyn std::fmt::Display| PaperError::Micro { what: what.clone(), why: e.to_string() }
    };
    let mut rows = Vec::new();
    let reps = runner.runs.max(3);

    // Kernel: cornell, one thread, against every core's share with all cores.
    let (cornell, _) = runner.arena("cornell", 1.0, p.micro_res, 8)?;
    let rate = |spec: &str| -> Result<f64, PaperError> {
        let opts = RenderOptions { tile: (32, 32), ..RenderOptions::new(spec.parse().expect("spec"), p.micro_spp) };
        let mut v = Vec::new();
        for _ in 0..reps {
            let (_, st) = render(cornell.as_bytes(), &opts, &Progress::default()).map_err(|e| err("kernel")(&e))?;
            v.push(st.msamples_per_second());
        }
        Ok(median(v))
    };
    let one = rate("cpu:1")?;
    let all = rate(&format!("cpu:{machine_cores}"))? / machine_cores as f64;
    rows.push(MicroRow {
        name: format!("kernel, cornell {r}x{r} {} spp, cpu:1", p.micro_spp, r = p.micro_res),
        figure: one,
        unit: "Msamples/s per core".into(),
        reference_name: format!("cpu:{machine_cores}, per core"),
        reference: all,
    });

    // BVH: closest hit and shadow rays on the tatra mesh, one thread.
    let kg = decode(tatra).map_err(|e| err("bvh")(&e))?;
    for r in ray_throughput(&kg, p.micro_rays, reps) {
        rows.push(MicroRow {
            name: format!("BVH closest hit, {}, tatra, 1 thread", r.label),
            figure: r.closest,
            unit: "Mrays/s".into(),
            reference_name: "shadow (any hit, 10% of the diagonal), same rays".into(),
            reference: r.shadow,
        });
    }

    // Arena transfer: alloc_kg against a copy into a fresh Vec.
    let mut cop = Coprocessor::spawn(&CoprocessorConfig {
        program: runner.program.clone(),
        cores: (0..machine_cores).collect(),
        threads: 2,
        name: "mic0".into(),
    })
    .map_err(|e| err("alloc_kg")(&e))?;
    let (mut memcpy_s, mut alloc_s) = (Vec::new(), Vec::new());
    for _ in 0..reps {
        let t = Instant::now();
        let mut fresh: Vec<u8> = Vec::with_capacity(tatra.len());
        fresh.extend_from_slice(tatra);
        std::hint::black_box(&fresh);
        memcpy_s.push(t.elapsed().as_secs_f64());
        drop(fresh);
        let t = Instant::now();
        cop.alloc_kg(tatra).map_err(|e| err("alloc_kg")(&e))?;
        alloc_s.push(t.elapsed().as_secs_f64());
    }
    let gb = tatra.len() as f64 / 1e9;
    rows.push(MicroRow {
        name: format!("arena transfer, alloc_kg whole call, {:.1} MB tatra arena", tatra.len() as f64 / 1e6),
        figure: gb / median(alloc_s),
        unit: "GB/s".into(),
        reference_name: "memcpy into a fresh Vec".into(),
        reference: gb / median(memcpy_s),
    });

    // Offload round trip: an empty path_trace against a bare ping-pong.
    let trips = p.micro_round_trips;
    let mut trace_us = Vec::with_capacity(trips);
    for _ in 0..trips {
        let t = Instant::now();
        let ticket = cop.path_trace(Tile { x: 0, y: 0, w: 1, h: 1 }, 0, 0).map_err(|e| err("round trip")(&e))?;
        cop.wait(ticket).map_err(|e| err("round trip")(&e))?;
        trace_us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    drop(cop);
    let (ours, theirs) = Channel::pair().map_err(|e| err("ping-pong")(&e))?;
    let echo = std::thread::spawn(move || {
        let ch = Channel::from_fd(theirs);
        while let Ok(Some(m)) = ch.recv() {
            if ch.send_frame(&m.frame, &[], &[]).is_err() {
                break;
            }
        }
    });
    let frame = Frame::new(1, 0, &[]);
    let mut bare_us = Vec::with_capacity(trips);
    for _ in 0..trips {
        let t = Instant::now();
        ours.send_frame(&frame, &[], &[]).map_err(|e| err("ping-pong")(&e))?;
        ours.recv().map_err(|e| err("ping-pong")(&e))?;
        bare_us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    drop(ours);
    let _ = echo.join();
    rows.push(MicroRow {
        name: format!("offload round trip, empty path_trace (1x1 tile, 0 samples), median of {trips}"),
        figure: median(trace_us),
        unit: "us".into(),
        reference_name: "bare ping-pong over the same socket type, between two threads".into(),
        reference: median(bare_us),
    });
    Ok(rows)
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), PaperError> {
    std::fs::write(path, bytes).map_err(|source| PaperError::Write { path: path.to_path_buf(), source })
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The CSV header of every sweep.
pub const CSV_HEADER: &str = "table,scene,config,spec,cores,tile,resolution,spp,median_s,min_s,max_s,runs";

fn sweep_csv(s: &Sweep) -> String {
    let mut out = format!("{CSV_HEADER}\n");
    for p in &s.points {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{t}x{t},{r}x{r},{},{:.6},{:.6},{:.6},{}",
            p.table,
            csv_field(&p.scene),
            csv_field(&p.label),
            csv_field(&p.spec),
            csv_field(&p.cores),
            p.spp,
            p.median_s,
            p.min_s,
            p.max_s,
            p.runs,
            t = p.tile,
            r = p.res,
        );
    }
    out
}

fn axis_name(a: Axis, x: u32) -> String {
    match a {
        Axis::Tile | Axis::Resolution => format!("{x}x{x}"),
        Axis::Samples => x.to_string(),
    }
}

fn sweep_title(s: &Sweep) -> String {
    let what = match s.axis {
        Axis::Tile => "time against tile size",
        Axis::Resolution => "time against resolution",
        Axis::Samples => "time against samples per pixel",
    };
    format!("Table {}: {}, {} ({} triangles, detail {}), {}", s.table, what, s.scene, s.triangles, s.detail, s.fixed)
}

/// The table laid out like the paper's: a row per configuration, a column per axis value.
pub fn sweep_markdown(s: &Sweep, runs: usize) -> String {
    let mut out = format!("### {}\n\nSeconds, median of {runs} run(s).", sweep_title(s));
    if s.axis == Axis::Tile {
        out.push_str(" Tile 16x16 stands in for the paper's 32x32; the last column is the full frame.");
    }
    out.push_str("\n\n| configuration | spec |");
    for &x in &s.xs {
        let _ = write!(out, " {} |", axis_name(s.axis, x));
    }
    out.push_str("\n|---|---|");
    out.push_str(&"---|".repeat(s.xs.len()));
    out.push('\n');
    for c in &s.configs {
        let spec = match c.cop_cores {
            Some(k) => format!("`{}` (coprocessor on {k} core(s))", c.spec),
            None => format!("`{}`", c.spec),
        };
        let _ = write!(out, "| {} | {spec} |", c.label);
        for &x in &s.xs {
            match s.point(&c.label, x) {
                Some(p) => {
                    let _ = write!(out, " {} |", fmt_s(p.median_s));
                }
                None => out.push_str(" - |"),
            }
        }
        out.push('\n');
    }
    let eff = s.efficiency();
    if !eff.is_empty() {
        let _ = write!(
            out,
            "\nHybrid efficiency: ideal `1/(1/T_host + 1/T_mic)` from the single-device rows of this table, over the measured time.\n\n| hybrid | parts |"
        );
        for &x in &s.xs {
            let _ = write!(out, " {} |", axis_name(s.axis, x));
        }
        out.push_str("\n|---|---|");
        out.push_str(&"---|".repeat(s.xs.len()));
        out.push('\n');
        for c in &s.configs {
            let Some((h, m)) = &c.parts else { continue };
            let _ = write!(out, "| {} | {h} + {m} |", c.label);
            for &x in &s.xs {
                match eff.iter().find(|e| e.0 == c.label && e.1 == x) {
                    Some(e) => {
                        let _ = write!(out, " {:.2} |", e.4);
                    }
                    None => out.push_str(" - |"),
                }
            }
            out.push('\n');
        }
    }
    out
}

fn write_sweep(dir: &Path, s: &Sweep, runs: usize) -> Result<Vec<PathBuf>, PaperError> {
    let name = s.name();
    let mut files = Vec::new();
    let csv = dir.join(format!("{name}.csv"));
    write_file(&csv, sweep_csv(s).as_bytes())?;
    files.push(csv);
    let md = dir.join(format!("{name}.md"));
    write_file(&md, sweep_markdown(s, runs).as_bytes())?;
    files.push(md);
    let x_label = match s.axis {
        Axis::Tile => "tile side (px)",
        Axis::Resolution => "frame side (px)",
        Axis::Samples => "samples per pixel",
    };
    let series: Vec<(String, Vec<(f64, f64)>)> = s
        .configs
        .iter()
        .map(|c| {
            let pts = s.xs.iter().filter_map(|&x| s.point(&c.label, x).map(|p| (x as f64, p.median_s))).collect();
            (c.label.clone(), pts)
        })
        .collect();
    let title = format!("Table {}: {} ({})", s.table, s.scene, s.fixed);
    files.extend(plot::write(
        &dir.join(&name),
        &plot::Plot { title: &title, x_label, y_label: "time (s)", series: &series, log_y: true },
    )?);
    if s.axis == Axis::Tile {
        let eff = s.efficiency();
        let series: Vec<(String, Vec<(f64, f64)>)> = s
            .configs
            .iter()
            .filter(|c| c.parts.is_some())
            .map(|c| {
                let pts = eff.iter().filter(|e| e.0 == c.label).map(|e| (e.1 as f64, e.4)).collect();
                (c.label.clone(), pts)
            })
            .collect();
        let title = format!("Table {}: hybrid efficiency, {} ({})", s.table, s.scene, s.fixed);
        files.extend(plot::write(
            &dir.join(format!("{name}-efficiency")),
            &plot::Plot { title: &title, x_label, y_label: "ideal / measured", series: &series, log_y: false },
        )?);
    }
    Ok(files)
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(String::new, |f| f.to_string_lossy().into_owned())
}

/// `summary.md`: the machine, every table, the scaling fit, memory, micro benchmarks and links.
pub fn summary_markdown(r: &Report, runs: usize) -> String {
    let m = &r.machine;
    let mut out = format!(
        "# Phitrace: the paper's tables, scale `{}`\n\n- date: {}\n- machine: {} logical CPUs, {}\n- OS: {}\n- runs per point: {runs} (median; min and max in the CSVs)\n- total time: {:.0} s\n\n",
        r.scale,
        m.date,
        m.logical_cpus,
        m.cpu_model.as_deref().unwrap_or("CPU model not readable"),
        m.os,
        r.seconds
    );
    out.push_str("## Configurations\n\n| label | spec | controllers on this machine |\n|---|---|---|\n");
    if let Some(s) = r.sweeps.iter().find(|s| s.axis == Axis::Tile) {
        for c in &s.configs {
            let spec = match c.cop_cores {
                Some(k) => format!("`{}`, coprocessor on {k} core(s)", c.spec),
                None => format!("`{}`", c.spec),
            };
            let _ = writeln!(out, "| {} | {spec} | {} |", c.label, c.mapping);
        }
    }
    out.push_str("\n## Tables\n\n");
    for s in &r.sweeps {
        let n = s.name();
        let _ = write!(
            out,
            "{}\n\nFiles: [{n}.csv]({n}.csv), [{n}.md]({n}.md), plot [{n}.png]({n}.png) / [{n}.svg]({n}.svg)",
            sweep_markdown(s, runs)
        );
        if s.axis == Axis::Tile {
            let _ = write!(
                out,
                ", efficiency [{n}-efficiency.png]({n}-efficiency.png) / [{n}-efficiency.svg]({n}-efficiency.svg)"
            );
        }
        let _ = write!(out, "\n\n![{n}]({n}.png)\n\n");
    }
    out.push_str("## Scaling\n\nExponent `b` of `time ~ (pixels x samples)^b`, least squares on logs over the points of Tables 2 and 3 (1 = linear; below 1: fixed costs such as coprocessor start-up and idle cores at small sizes weigh more).\n\n| configuration | exponent | points |\n|---|---|---|\n");
    for f in &r.fits {
        let _ = writeln!(out, "| {} | {:.3} | {} |", f.label, f.exponent, f.points);
    }
    if !r.memory.is_empty() {
        out.push_str("\n## Memory against triangle count\n\nArena bytes, and the peak resident memory of building and encoding (VmHWM) over the resident memory before, measured in a fresh `phitrace bench --memory-probe` process per row.\n\n| scene | detail | triangles | arena MiB | arena bytes / triangle | build peak MiB | build s |\n|---|---|---|---|---|---|---|\n");
        for row in &r.memory {
            let peak = row.build_peak_bytes.map_or("n/a".to_string(), |b| format!("{:.1}", b as f64 / 1048576.0));
            let _ = writeln!(
                out,
                "| {} | {} | {} | {:.1} | {:.0} | {peak} | {:.2} |",
                row.scene,
                row.detail,
                row.triangles,
                row.arena_bytes as f64 / 1048576.0,
                row.arena_bytes as f64 / row.triangles.max(1) as f64,
                row.build_seconds
            );
        }
    }
    if !r.micro.is_empty() {
        out.push_str("\n## Micro benchmarks\n\nEach with its reference, measured in the same run.\n\n| measurement | figure | reference | reference figure | ratio |\n|---|---|---|---|---|\n");
        for row in &r.micro {
            let _ = writeln!(
                out,
                "| {} | {:.3} {u} | {} | {:.3} {u} | {:.2} |",
                row.name,
                row.figure,
                row.reference_name,
                row.reference,
                row.figure / row.reference,
                u = row.unit
            );
        }
    }
    out.push_str("\n## Files\n\n");
    for f in &r.files {
        let n = file_name(f);
        let _ = writeln!(out, "- [{n}]({n})");
    }
    out
}

mod plot {
    //! Log-log line plots as SVG and PNG with plotters; text in an embedded
    //! DejaVu Sans so that no system font is needed.
    use super::PaperError;
    use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
    use plotters::coord::Shift;
    use plotters::prelude::*;
    use std::path::{Path, PathBuf};

    static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

    fn register() {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
        });
    }

    pub struct Plot<'a> {
        pub title: &'a str,
        pub x_label: &'a str,
        pub y_label: &'a str,
        pub series: &'a [(String, Vec<(f64, f64)>)],
        pub log_y: bool,
    }

    const SIZE: (u32, u32) = (900, 600);

    fn fmt_tick(v: f64) -> String {
        if v == 0.0 {
            "0".into()
        } else if v.abs() >= 100.0 || (v.fract() == 0.0 && v.abs() >= 1.0) {
            format!("{v:.0}")
        } else {
            let s = format!("{:.1$}", v, (2 - v.abs().log10().floor() as i32).max(1) as usize);
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        }
    }

    fn chart<DB: DrawingBackend, Y>(
        root: &DrawingArea<DB, Shift>,
        p: &Plot<'_>,
        x: (f64, f64),
        x_ticks: Vec<f64>,
        y: Y,
    ) -> Result<(), String>
    where
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let mut c = ChartBuilder::on(root)
            .caption(p.title, ("sans-serif", 20))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d((x.0..x.1).log_scale().with_key_points(x_ticks), y)
            .map_err(e)?;
        c.configure_mesh()
            .x_desc(p.x_label)
            .y_desc(p.y_label)
            .x_label_formatter(&|v| fmt_tick(*v))
            .y_label_formatter(&|v| fmt_tick(*v))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(e)?;
        for (i, (name, pts)) in p.series.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            let style = ShapeStyle { color: colour, filled: true, stroke_width: 2 };
            c.draw_series(LineSeries::new(pts.iter().copied(), style))
                .map_err(e)?
                .label(name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            c.draw_series(pts.iter().map(|&(x, y)| Circle::new((x, y), 3, style))).map_err(e)?;
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
        Ok(())
    }

    fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, p: &Plot<'_>) -> Result<(), String> {
        let all: Vec<(f64, f64)> = p.series.iter().flat_map(|s| s.1.iter().copied()).collect();
        let (mut x0, mut x1) = all.iter().fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q.0), b.max(q.0)));
        if all.is_empty() {
            (x0, x1) = (1.0, 10.0);
        }
        let (x0, x1) = (x0 / 1.15, x1 * 1.15);
        let mut x_ticks: Vec<f64> = all.iter().map(|q| q.0).collect();
        x_ticks.sort_by(f64::total_cmp);
        x_ticks.dedup();
        if p.log_y {
            let (y0, y1) =
                all.iter().filter(|q| q.1 > 0.0).fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q.1), b.max(q.1)));
            let (y0, y1) = if y0 > y1 { (0.01, 1.0) } else { (y0 / 1.5, y1 * 2.5) };
            // 1, 2 and 5 times the powers of ten in range.
            let y_ticks: Vec<f64> = (y0.log10().floor() as i32..=y1.log10().ceil() as i32)
                .flat_map(|e| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(e)))
                .filter(|&v| v >= y0 && v <= y1)
                .collect();
            chart(root, p, (x0, x1), x_ticks, (y0..y1).log_scale().with_key_points(y_ticks))
        } else {
            let y1 = all.iter().fold(1.0f64, |a, q| a.max(q.1)) * 1.25;
            chart(root, p, (x0, x1), x_ticks, 0.0..y1)
        }
    }

    /// Write `<stem>.svg` and `<stem>.png`.
    pub fn write(stem: &Path, p: &Plot<'_>) -> Result<Vec<PathBuf>, PaperError> {
        register();
        let svg_path = stem.with_extension("svg");
        let png_path = stem.with_extension("png");
        let fail = |path: &Path| {
            let path = path.to_path_buf();
            move |what: String| PaperError::Plot { path: path.clone(), what }
        };
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
            draw(&root, p).map_err(fail(&svg_path))?;
        }
        super::write_file(&svg_path, svg.as_bytes())?;
        let mut rgb = vec![0u8; SIZE.0 as usize * SIZE.1 as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
            draw(&root, p).map_err(fail(&png_path))?;
        }
        let mut png_bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut png_bytes, SIZE.0, SIZE.1);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().map_err(|e| fail(&png_path)(e.to_string()))?;
            w.write_image_data(&rgb).map_err(|e| fail(&png_path)(e.to_string()))?;
        }
        super::write_file(&png_path, &png_bytes)?;
        Ok(vec![png_path, svg_path])
    }
}
