//! Rendering one frame: plan the controllers, cut the frame into units,
//! run every controller on its own thread against the shared queue, and
//! collect the film and the figures. A unit is rendered exactly once
//! unless a device fails, in which case its units go back to the queue
//! for the others (`tests/faults.rs`).

use super::device::{self, Ctx};
use super::film::{Film, Output};
use super::options::{RenderError, RenderOptions};
use super::plan::{plan_controllers, ControllerKind};
use super::queue::WorkQueue;
use super::schedule::plan_units;
use super::stats::{DeviceStats, Progress, RenderStats};
use phitrace_shared::arena::decode;
use phitrace_shared::tile::Tile;
use phitrace_shared::KernelGlobals;
use std::sync::atomic::Ordering;
use std::sync::Mutex;
use std::time::Instant;

/// A finished render: the film, per-pixel owners for a tile map, and figures.
pub struct Rendered {
    pub film: Film,
    /// Index into `stats.devices` of the controller that rendered the
    /// largest piece of each pixel.
    pub owner: Vec<u16>,
    pub stats: RenderStats,
}

/// Render the whole frame of `arena` with the devices in `opts`. Host
/// devices render from a decoded view of the arena; `mic` devices copy the
/// arena to their coprocessors once.
pub fn render(arena: &[u8], opts: &RenderOptions, progress: &Progress) -> Result<(Film, RenderStats), RenderError> {
    render_full(arena, opts, progress).map(|r| (r.film, r.stats))
}

/// [`render`], also returning who rendered each pixel.
pub fn render_full(arena: &[u8], opts: &RenderOptions, progress: &Progress) -> Result<Rendered, RenderError> {
    let kg = decode(arena)?;
    render_decoded(arena, &kg, opts, progress)
}

/// [`render_full`] of an arena that `kg` is the decoded (fully validated)
/// view of.
pub(crate) fn render_decoded(
    arena: &[u8],
    kg: &KernelGlobals<'_>,
    opts: &RenderOptions,
    progress: &Progress,
) -> Result<Rendered, RenderError> {
    let cam = &kg.camera[0];
    let machine: Vec<usize> = core_affinity::get_core_ids().unwrap_or_default().iter().map(|c| c.id).collect();
    let plans = plan_controllers(&opts.device, opts.pin, &opts.coprocessor, &machine)?;
    let frame = Tile { x: 0, y: 0, w: cam.width, h: cam.height };
    let adaptive = kg.integrator[0].adaptive_threshold > 0.0;
    if adaptive && opts.passes > 1 {
        return Err(RenderError::AdaptivePasses { passes: opts.passes });
    }
    let queue = WorkQueue::new(plan_units(&frame, opts, plans.len(), adaptive), plans.len(), &progress.cancelled);
    let output = Mutex::new(
        Output::new(cam.width, cam.height).map_err(|bytes| RenderError::OutOfMemory { what: "the film", bytes })?,
    );
    let start = Instant::now();
    let results: Vec<DeviceStats> = std::thread::scope(|scope| {
        let handles: Vec<_> = plans
            .iter()
            .enumerate()
            .map(|(d, plan)| {
                let ctx = Ctx { device: d, kg, arena, queue: &queue, output: &output, progress };
                scope.spawn(move || match plan.kind {
                    ControllerKind::Cpu => device::cpu::controller(&ctx, plan),
                    ControllerKind::Omp => device::omp::controller(&ctx, plan, opts.subtile),
                    ControllerKind::Mic => device::mic::controller(&ctx, plan, &opts.coprocessor),
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("render controller panicked")).collect()
    });
    let seconds = start.elapsed().as_secs_f64();
    let missing = queue.units.len().saturating_sub(queue.completed.load(Ordering::Acquire));
    if missing > 0 && progress.cancelled.load(Ordering::Relaxed) {
        return Err(RenderError::Cancelled { missing, total: queue.units.len() });
    }
    if missing > 0 {
        let reasons: Vec<String> = results.iter().filter_map(|d| d.failed.clone()).collect();
        return Err(RenderError::AllDevicesFailed { missing, total: queue.units.len(), reasons: reasons.join("; ") });
    }
    let warnings = results
        .iter()
        .filter_map(|d| {
            d.failed.as_ref().map(|f| format!("{f}; its unfinished work was rendered by the other devices"))
        })
        .collect();
    let Output { film, owner } = output.into_inner().unwrap();
    let stats = RenderStats {
        seconds,
        samples: film.samples(),
        pinned: plans.iter().any(|p| !p.cores.is_empty()),
        units: queue.units.len(),
        units_repeated: queue.times_done.iter().filter(|t| t.load(Ordering::Relaxed) != 1).count(),
        devices: results,
        warnings,
    };
    Ok(Rendered { film, owner: owner.into_iter().map(|o| o.0).collect(), stats })
}
