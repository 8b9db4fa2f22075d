//! Offload runtime costs: `cargo bench --bench offload`.
//!
//! - `alloc_kg` of the `tatra` arena against a plain copy of the same bytes
//!   into freshly allocated memory (first-touch page faults included), in
//!   the same run: the copy step alone and the whole call (which also has
//!   the coprocessor validate the arena);
//! - round trip of an empty `path_trace` (a 1x1 tile, no samples) against a
//!   bare ping-pong between two processes over the same kind of socket;
//! - `mic` against `omp` on the same cores for `tatra` at 256x256, 16 spp.
//!
//! `--quick` (after `--`) uses smaller sizes and fewer repetitions.

use phitrace::build::KernelSettings;
use phitrace::builtin;
use phitrace::offload::{Coprocessor, CoprocessorConfig};
use phitrace::render::{CoprocessorOptions, Progress, RenderOptions, Tile};
use phitrace::session::Session;
use phitrace_protocol::{Channel, Frame};
use std::time::Instant;

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// The child side of the bare ping-pong: echo every datagram on stdin.
fn echo() {
    use std::os::fd::AsFd;
    let ch = Channel::from_fd(std::io::stdin().as_fd().try_clone_to_owned().unwrap());
    while let Ok(Some(m)) = ch.recv() {
        if ch.send_frame(&m.frame, &[], &[]).is_err() {
            break;
        }
    }
}

fn main() {
    if std::env::var_os("PHITRACE_BENCH_ECHO").is_some() {
        return echo();
    }
    let quick = std::env::args().any(|a| a == "--quick");
    let program = std::path::PathBuf::from(env!("CARGO_BIN_EXE_phitrace"));
    let cores: Vec<usize> = core_affinity::get_core_ids().unwrap_or_default().iter().map(|c| c.id).collect();
    println!("machine: {} logical CPUs", cores.len());

    // Arena transfer.
    let (res, detail) = if quick { (128, 0.2) } else { (256, 1.0) };
    let session =
        Session::new(&builtin::tatra::tatra(detail), &KernelSettings { width: res, height: res, ..Default::default() })
            .unwrap();
    let bytes = session.arena();
    let runs = if quick { 2 } else { 5 };
    let mut cop = Coprocessor::spawn(&CoprocessorConfig {
        program: program.clone(),
        cores: cores.clone(),
        threads: 2,
        name: "mic0".into(),
        ..Default::default()
    })
    .unwrap();
    let (mut memcpy_s, mut copy_s, mut alloc_s) = (vec![], vec![], vec![]);
    for _ in 0..runs {
        let t = Instant::now();
        let mut fresh: Vec<u8> = Vec::with_capacity(bytes.len());
        fresh.extend_from_slice(bytes);
        std::hint::black_box(&fresh);
        memcpy_s.push(t.elapsed().as_secs_f64());
        drop(fresh);
        let before = cop.counters().transfer_seconds;
        let t = Instant::now();
        cop.alloc_kg(bytes).unwrap();
        alloc_s.push(t.elapsed().as_secs_f64());
        copy_s.push(cop.counters().transfer_seconds - before);
    }
    let mb = bytes.len() as f64 / 1e6;
    println!(
        "  first alloc_kg (fresh segments): copy step {:.2} GB/s, whole call {:.2} GB/s; memcpy {:.2} GB/s",
        mb / copy_s[0] / 1e3,
        mb / alloc_s[0] / 1e3,
        mb / memcpy_s[0] / 1e3
    );
    let (m, c, a) = (percentile(&mut memcpy_s, 0.5), percentile(&mut copy_s, 0.5), percentile(&mut alloc_s, 0.5));
    println!("arena: {:.1} MB (tatra detail {detail})", mb);
    println!("  memcpy into fresh memory: {:.2} GB/s", mb / m / 1e3);
    println!("  alloc_kg copy step (map + populate + copy): {:.2} GB/s, ratio to memcpy {:.2}", mb / c / 1e3, m / c);
    println!("  alloc_kg whole call (with the coprocessor's validation): {:.2} GB/s, ratio {:.2}", mb / a / 1e3, m / a);

    // Round trips.
    let n = if quick { 2_000 } else { 20_000 };
    let mut trace_us = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        let ticket = cop.path_trace(Tile { x: 0, y: 0, w: 1, h: 1 }, 0, 0).unwrap();
        cop.wait(ticket).unwrap();
        trace_us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    drop(cop);
    let (ours, theirs) = Channel::pair().unwrap();
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .env("PHITRACE_BENCH_ECHO", "1")
        .stdin(std::process::Stdio::from(theirs))
        .spawn()
        .unwrap();
    let mut bare_us = Vec::with_capacity(n);
    let frame = Frame::new(1, 0, &[]);
    for _ in 0..n {
        let t = Instant::now();
        ours.send_frame(&frame, &[], &[]).unwrap();
        ours.recv().unwrap().unwrap();
        bare_us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    drop(ours);
    let _ = child.wait();
    let (t50, t99) = (percentile(&mut trace_us, 0.5), percentile(&mut trace_us, 0.99));
    let (b50, b99) = (percentile(&mut bare_us, 0.5), percentile(&mut bare_us, 0.99));
    println!("round trip, {n} each: empty path_trace median {t50:.1} us (p99 {t99:.1}); bare ping-pong median {b50:.1} us (p99 {b99:.1}); ratio {:.2}", t50 / b50);

    // mic against omp on the same cores.
    let spp = if quick { 4 } else { 16 };
    let mut opts = RenderOptions::new(format!("omp:{}", cores.len().max(1)).parse().unwrap(), spp);
    opts.coprocessor = CoprocessorOptions { program: Some(program), ..Default::default() };
    let time = |opts: &RenderOptions| session.render(opts, &Progress::default()).unwrap().stats.seconds;
    let mut omp_s = vec![];
    let mut mic_s = vec![];
    for _ in 0..runs.min(3) {
        opts.device = format!("omp:{}", cores.len().max(1)).parse().unwrap();
        omp_s.push(time(&opts));
        opts.device = "mic".parse().unwrap();
        mic_s.push(time(&opts));
    }
    let (o, mi) = (percentile(&mut omp_s, 0.5), percentile(&mut mic_s, 0.5));
    println!("tatra {res}x{res} {spp} spp: omp {o:.3} s, mic {mi:.3} s (start, alloc_kg and free included): overhead {:+.1}%", (mi / o - 1.0) * 100.0);
}
