//! The measurements beside the tables: memory against triangle count (each
//! row a fresh `phitrace bench --memory-probe` process) and the micro
//! benchmarks, each against a reference measured in the same run: kernel
//! samples per core, BVH rays ([`ray_throughput`], also used by
//! `benches/render.rs`), the arena transfer and the offload round trip.
//!
//! It must not write files (the rows go into the report) and must not keep
//! anything between rows that would let one row's memory count in the
//! next: that is why the memory rows run in their own processes.
//! `tests/paper.rs` checks that a tiny run has the memory rows and at
//! least four micro rows, with the alloc_kg and round-trip ones in summary.md.

use super::error::PaperError;
use super::machine::status_kib;
use super::runner::{session, Runner};
use super::scale::ScaleParams;
use crate::offload::{Coprocessor, CoprocessorConfig};
use crate::render::{Progress, RenderOptions, Tile};
use crate::session::Session;
use glam::{Vec2, Vec3A};
use phitrace_protocol::{Channel, Frame};
use phitrace_shared::kernel::camera::camera_ray;
use phitrace_shared::kernel::{count_hits, Isa};
use phitrace_shared::sampling::XorShift64;
use phitrace_shared::KernelGlobals;
use std::time::Instant;

/// Arena size and build memory of one scene at one detail level.
#[derive(Clone, Debug)]
pub struct MemoryRow {
    /// The built-in scene and its detail level.
    pub scene: String,
    pub detail: f32,
    pub triangles: usize,
    /// Bytes of the encoded arena, all sections.
    pub arena_bytes: usize,
    /// Peak resident memory of building and encoding over the RSS before (VmHWM), when readable.
    pub build_peak_bytes: Option<u64>,
    /// Seconds to build and encode.
    pub build_seconds: f64,
}

/// A micro benchmark and its reference, measured in the same run, so that
/// the ratio holds on any machine even where the figures do not.
#[derive(Clone, Debug)]
pub struct MicroRow {
    /// What was measured.
    pub name: String,
    /// The measured figure, in `unit`.
    pub figure: f64,
    pub unit: String,
    /// The reference and its figure, in the same unit.
    pub reference_name: String,
    pub reference: f64,
}

/// Build and encode `SCENE:DETAIL` in this (fresh) process and report one
/// line: `triangles arena_bytes rss_before_kib hwm_kib seconds`. `phitrace
/// bench --memory-probe SCENE:DETAIL` runs it, so that the peak resident
/// memory is the build's alone, not memory an earlier build left mapped.
pub fn memory_probe(what: &str) -> Result<String, PaperError> {
    let bad = || PaperError::Micro { what: "memory probe".into(), why: format!("'{what}' is not SCENE:DETAIL") };
    let (scene, detail) = what.split_once(':').ok_or_else(bad)?;
    let detail: f32 = detail.parse().map_err(|_| bad())?;
    // 5 resets the peak (VmHWM) to the current RSS, so the peak read below is this build's.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
    let before = status_kib("VmRSS:").unwrap_or(0);
    let t = Instant::now();
    let prepared = session(scene, detail, 64, 8)?;
    let seconds = t.elapsed().as_secs_f64();
    let hwm = status_kib("VmHWM:").unwrap_or(0);
    Ok(format!("{} {} {before} {hwm} {seconds:.4}", prepared.build.triangles, prepared.arena().len()))
}

/// One memory row per detail level of the scale, each probed in a fresh
/// process of `runner.program`; where the probe fails, the arena size alone,
/// built in this process.
pub(super) fn memory_rows(runner: &Runner, p: &ScaleParams) -> Result<Vec<MemoryRow>, PaperError> {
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
        let prepared = runner.session(scene, detail, 64, p.bounces)?;
        let (arena, triangles) = (prepared.arena(), prepared.build.triangles);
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

/// The median of at least one value (the upper one of an even count).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The box of the triangles' first vertices: where the incoherent rays start.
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
    /// Which rays: `coherent camera rays` or `incoherent random rays`.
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

/// The micro benchmarks: kernel, BVH, arena transfer and offload round
/// trip, each with its reference, `runner.runs` (at least 3) runs each.
/// `tatra` is Table 1's arena, `machine_cores` the cores of the machine.
pub(super) fn micro_rows(
    runner: &Runner,
    p: &ScaleParams,
    tatra_session: &Session,
    machine_cores: usize,
) -> Result<Vec<MicroRow>, PaperError> {
    let err = |what: &str| {
        let what = what.to_string();
        move |e: &dyn std::fmt::Display| PaperError::Micro { what: what.clone(), why: e.to_string() }
    };
    let mut rows = Vec::new();
    let reps = runner.runs.max(3);

    // Kernel: cornell, one thread, against every core's share with all cores.
    let tatra = tatra_session.arena();
    let cornell = runner.session("cornell", 1.0, p.micro_res, 8)?;
    let rate = |spec: &str| -> Result<f64, PaperError> {
        let opts = RenderOptions { tile: (32, 32), ..RenderOptions::new(spec.parse().expect("spec"), p.micro_spp) };
        let mut v = Vec::new();
        for _ in 0..reps {
            let r = cornell.render(&opts, &Progress::default()).map_err(|e| err("kernel")(&e))?;
            v.push(r.stats.msamples_per_second());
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
    let kg = tatra_session.view();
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
        ..Default::default()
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
