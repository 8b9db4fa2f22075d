//! Hybrid scheduling: `cargo bench --bench hybrid`.
//!
//! - Efficiency: `omp:H+mic` (H host threads, the coprocessor on the cores
//!   left) against the ideal `1 / (1/T_host + 1/T_cop)` from the single-device
//!   times of the same run, at every tile size. The paper's OMP15MIC reaches
//!   about 0.93 of its ideal.
//! - Tile-size sensitivity: for each spec, the slowest tile size from 16x16
//!   to the full frame against the fastest (the paper's OMP16 is 14x).
//!
//! Each point is the fastest of 7 runs. The runs are interleaved: every
//! round renders every spec at every tile size once, so that a slow spell of
//! the machine hits all points alike instead of one spec's five runs.
//! `--quick` (after `--`) renders a smaller frame in one round.

use phitrace::build::KernelSettings;
use phitrace::builtin;
use phitrace::render::{CoprocessorOptions, Progress, RenderOptions};
use phitrace::session::Session;

/// The fastest of the runs: on a shared virtual machine, interference only
/// ever adds time, so the minimum is the steadiest estimate.
fn fastest(v: Vec<f64>) -> f64 {
    v.into_iter().fold(f64::INFINITY, f64::min)
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let (res, spp, runs) = if quick { (96, 8, 1) } else { (192, 32, 7) };
    let cores = core_affinity::get_core_ids().map_or(1, |c| c.len()).max(1);
    let host = cores.saturating_sub(1).max(1);
    println!("machine: {cores} logical CPUs; cornell {res}x{res}, {spp} spp, 8 bounces; fastest of {runs}");
    let session =
        Session::new(&builtin::cornell(), &KernelSettings { width: res, height: res, ..Default::default() }).unwrap();
    let program = std::path::PathBuf::from(env!("CARGO_BIN_EXE_phitrace"));
    let render_once = |spec: &str, tile: u32| -> f64 {
        let mut opts = RenderOptions::new(spec.parse().unwrap(), spp);
        opts.tile = (tile, tile);
        opts.coprocessor = CoprocessorOptions {
            program: Some(program.clone()),
            cores: Some(cores - host),
            threads: None,
            ..Default::default()
        };
        session.render(&opts, &Progress::default()).unwrap().stats.seconds
    };
    let tiles = [16, 32, 64, 128, res];
    let host_spec = format!("omp:{host}");
    let hybrid_spec = format!("omp:{host}+mic");
    let specs = [
        host_spec.clone(),
        format!("cpu:{cores}"),
        format!("omp:{cores}"),
        "mic".into(),
        hybrid_spec.clone(),
        format!("cpu:{host}+mic"),
    ];
    // times[spec][tile]: the fastest over the rounds.
    let mut times = vec![vec![f64::INFINITY; tiles.len()]; specs.len()];
    for round in 0..runs {
        eprintln!("round {} of {runs}", round + 1);
        for (ti, &t) in tiles.iter().enumerate() {
            for (si, spec) in specs.iter().enumerate() {
                times[si][ti] = fastest(vec![times[si][ti], render_once(spec, t)]);
            }
        }
    }
    let of = |spec: &str| &times[specs.iter().position(|s| s == spec).unwrap()];
    println!("\nhybrid efficiency ({hybrid_spec}; the coprocessor on {} core(s), 4 threads each):", cores - host);
    println!("| tile | {host_spec} s | mic s | {hybrid_spec} s | ideal s | efficiency |");
    println!("|---|---|---|---|---|---|");
    for (ti, &t) in tiles.iter().enumerate() {
        let (th, tc, tx) = (of(&host_spec)[ti], of("mic")[ti], of(&hybrid_spec)[ti]);
        let ideal = 1.0 / (1.0 / th + 1.0 / tc);
        println!("| {t} | {th:.3} | {tc:.3} | {tx:.3} | {ideal:.3} | {:.3} |", ideal / tx);
    }
    // The machine's own scaling loss, for scale: all host cores against one.
    let all = format!("cpu:{cores}");
    println!("\nfor scale, {all} against {cores} x {host_spec} (the host's own scaling on this machine):");
    let list: Vec<String> = tiles
        .iter()
        .enumerate()
        .map(|(ti, _)| format!("{:.3}", of(&host_spec)[ti] / cores as f64 / of(&all)[ti]))
        .collect();
    println!("{}", list.join(", "));
    println!("\ntile-size sensitivity (slowest / fastest over tiles {tiles:?}):");
    println!("| spec | times s | slowest / fastest |");
    println!("|---|---|---|");
    for (spec, row) in specs.iter().zip(&times).skip(1) {
        let (lo, hi) = row.iter().fold((f64::MAX, 0.0f64), |(lo, hi), &t| (lo.min(t), hi.max(t)));
        let list: Vec<String> = row.iter().map(|t| format!("{t:.3}")).collect();
        println!("| {spec} | {} | {:.2} |", list.join(", "), hi / lo);
    }
}
