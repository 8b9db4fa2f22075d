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
//!
//! # Parts
//!
//! | file | job |
//! |---|---|
//! | `error.rs` | [`PaperError`] |
//! | `scale.rs` | [`Scale`] and the sizes of every sweep at each |
//! | `machine.rs` | what the machine is, and the `/proc` memory probes |
//! | `configs.rs` | the configurations above and where their controllers run |
//! | `runner.rs` | rendering each point, the sweeps, the hybrid efficiency, the scaling fit |
//! | `micro.rs` | memory against triangle count and the micro benchmarks |
//! | `report.rs` | [`Report`], the CSV and Markdown of each sweep, `summary.md` |
//! | `plots.rs` | PNG and SVG plots (only with the `plots` feature) |
//!
//! Imports go one way: each file uses only files above it in this table,
//! this file uses them all, and none uses this file.
//!
//! # Plots
//!
//! The plots are drawn only in a build with the `plots` cargo feature (on
//! by default): plotters and the embedded font are compiled only with it,
//! so an embedder of the renderer built with `default-features = false`
//! carries neither. Without it a run writes every CSV, Markdown table and
//! `summary.md`, leaves the plot links out of `summary.md` and says there
//! and on stderr, once, why there are no plots.
//!
//! This module measures the renderer through its public entry points and
//! must not be needed to render: the renderer never calls it, only
//! `phitrace bench` and the benches do. `tests/paper.rs` runs the tiny
//! scale through the library and through the CLI and parses every file (and
//! checks, in a build without `plots`, that there are no plots and that
//! summary.md says why); the summary writer, the configurations, the fit
//! and the date have unit tests beside them.

mod configs;
mod error;
mod machine;
mod micro;
#[cfg(feature = "plots")]
mod plots;
mod report;
mod runner;
mod scale;

pub use configs::{configurations, Config, Role};
pub use error::PaperError;
pub use machine::Machine;
pub use micro::{memory_probe, ray_throughput, MemoryRow, MicroRow, RayRate};
pub use report::{summary_markdown, sweep_markdown, Report, CSV_HEADER};
pub use runner::{fit_scaling, slope, Axis, Fit, Point, Sweep};
pub use scale::{tile_sizes, Scale, ScaleParams};

use crate::offload::CoprocessorConfig;
use runner::Runner;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Whether this build draws plots (the `plots` cargo feature).
const PLOTS: bool = cfg!(feature = "plots");

/// The rows of Tables 2 and 3, as in the paper: each device alone, and the
/// hybrid of the host's threads and the coprocessor.
const SMALL_ROWS: [&str; 4] = ["CPU16", "OMP16", "MIC", "OMP15MIC"];

/// How to run.
#[derive(Clone, Debug, Default)]
pub struct PaperOptions {
    /// The sizes of the sweeps.
    pub scale: Scale,
    /// The directory of every file written; made if missing.
    pub out: PathBuf,
    /// The `phitrace` executable coprocessors run; default: this executable.
    pub program: Option<PathBuf>,
    /// Runs per point instead of the scale's.
    pub runs: Option<usize>,
    /// Leave out the memory table and the micro benchmarks.
    pub skip_micro: bool,
}

/// Run every sweep, write the files into `opts.out` and return what was measured.
pub fn run(opts: &PaperOptions) -> Result<Report, PaperError> {
    let started = Instant::now();

    // 1. Make the output directory, read the machine, map the paper's configurations onto it.
    create_out_dir(&opts.out)?;
    let p = opts.scale.params();
    let machine_cores: Vec<usize> =
        core_affinity::get_core_ids().map(|c| c.iter().map(|c| c.id).collect()).unwrap_or_else(|| vec![0]);
    let machine = Machine::detect(machine_cores.len());
    let configs = configurations(&machine_cores);
    announce(opts.scale, &machine, &configs);
    let small_rows: Vec<Config> = configs.iter().filter(|c| SMALL_ROWS.contains(&c.label.as_str())).cloned().collect();
    let runs = opts.runs.unwrap_or(p.runs).max(1);
    let program = opts.program.clone().unwrap_or_else(|| CoprocessorConfig::default().program);
    let mut runner = Runner::new(program, runs, started, &p, configs.len(), small_rows.len());
    let mut files = Vec::new();

    // 2. Tables 1 and 4: every configuration at every tile size.
    let mut sweeps = Vec::new();
    for (table, scene, detail) in [(1, "tatra", p.tatra_detail), (4, "bones", p.bones_detail)] {
        let sweep = runner.tile_sweep(table, scene, detail, &p, &configs)?;
        files.extend(write_sweep(&opts.out, &sweep, runs)?);
        sweeps.push(sweep);
    }

    // 3. Table 2: resolution at a fixed tile size, on Table 1's scene.
    let tatra = runner.session("tatra", p.tatra_detail, p.res, p.bounces)?;
    let tatra_triangles = tatra.build.triangles;
    let sweep2 = runner.resolution_sweep(&p, &small_rows, &tatra, tatra_triangles)?;
    files.extend(write_sweep(&opts.out, &sweep2, runs)?);

    // 4. Table 3: samples per pixel at a fixed tile size and resolution.
    let sweep3 = runner.samples_sweep(&p, &small_rows, &tatra, tatra_triangles)?;
    files.extend(write_sweep(&opts.out, &sweep3, runs)?);

    // 5. The scaling exponent over Tables 2 and 3; the tables in the paper's order.
    let fits = fit_scaling(&[&sweep2, &sweep3], &small_rows);
    sweeps.insert(1, sweep2);
    sweeps.insert(2, sweep3);

    // 6. Memory against triangle count and the micro benchmarks, unless skipped.
    let (memory, micro) = if opts.skip_micro {
        (Vec::new(), Vec::new())
    } else {
        eprintln!("paper: memory against triangle count");
        let memory = micro::memory_rows(&runner, &p)?;
        eprintln!("paper: micro benchmarks");
        let micro = micro::micro_rows(&runner, &p, &tatra, machine_cores.len())?;
        (memory, micro)
    };
    drop(tatra);

    // 7. summary.md over all of it.
    let mut report = Report {
        scale: opts.scale,
        machine,
        sweeps,
        fits,
        memory,
        micro,
        files,
        plots_drawn: PLOTS,
        seconds: started.elapsed().as_secs_f64(),
    };
    let summary = opts.out.join("summary.md");
    error::write_file(&summary, summary_markdown(&report, runs).as_bytes())?;
    eprintln!("paper: done in {:.0} s; summary in {}", report.seconds, summary.display());
    report.files.push(summary);
    Ok(report)
}

/// Make `out`, and refuse a path that exists as something else, before
/// any render: a run at `--scale paper` should not fail hours in.
fn create_out_dir(out: &Path) -> Result<(), PaperError> {
    std::fs::create_dir_all(out).map_err(|source| PaperError::OutputDir { path: out.to_path_buf(), source })?;
    if !out.is_dir() {
        return Err(PaperError::OutputDir {
            path: out.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotADirectory, "not a directory"),
        });
    }
    Ok(())
}

/// The scale, the machine and every configuration's mapping on stderr, so
/// that a log of the run says what ran where; and, in a build without
/// plots, why there will be none.
fn announce(scale: Scale, machine: &Machine, configs: &[Config]) {
    eprintln!(
        "paper: scale {scale}, {} logical CPUs ({}), {}",
        machine.logical_cpus,
        machine.cpu_model.as_deref().unwrap_or("model unknown"),
        machine.date
    );
    for c in configs {
        let cop = c.cop_cores.map_or(String::new(), |k| format!(" (coprocessor on {k} core(s))"));
        eprintln!("paper:   {:<24} = {}{cop}: {}", c.label, c.spec, c.mapping);
    }
    if !PLOTS {
        eprintln!("paper: {}", report::NO_PLOTS);
    }
}

/// Write a sweep's CSV and Markdown, then its plots where this build draws them.
fn write_sweep(dir: &Path, s: &Sweep, runs: usize) -> Result<Vec<PathBuf>, PaperError> {
    let files = report::write_sweep(dir, s, runs)?;
    #[cfg(feature = "plots")]
    let files = [files, plots::write_sweep(dir, s)?].concat();
    Ok(files)
}
