//! Rendering one frame: plan the controllers, cut the frame into units,
//! run every controller on its own thread against the shared queue, and
//! collect the film and the figures. A unit is rendered exactly once
//! unless a device fails, in which case its units go back to the queue
//! for the others (`tests/faults.rs`).

use super::device::{self, Ctx};
use super::film::{Film, Output};
use super::options::{RenderError, RenderOptions};
use super::plan::{plan_controllers, ControllerKind, ControllerPlan};
use super::queue::WorkQueue;
use super::schedule::{plan_units, Unit};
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
    let plans = local_controllers(opts)?;
    let units = frame_units(kg, opts, plans.len())?;
    let frame = Frame::owned(kg, plans, units, 0, progress)?;
    let start = Instant::now();
    let results = frame.run(kg, arena, opts, progress);
    frame.finish(results, start.elapsed().as_secs_f64(), progress)
}

/// The logical CPUs of this machine.
pub fn machine_cores() -> Vec<usize> {
    core_affinity::get_core_ids().unwrap_or_default().iter().map(|c| c.id).collect()
}

/// The controllers of `opts.device` on this machine.
pub fn local_controllers(opts: &RenderOptions) -> Result<Vec<ControllerPlan>, RenderError> {
    Ok(plan_controllers(&opts.device, opts.pin, &opts.coprocessor, &machine_cores())?)
}

/// The work units of the frame of `kg` for `slots` controllers in all.
pub(crate) fn frame_units(
    kg: &KernelGlobals<'_>,
    opts: &RenderOptions,
    slots: usize,
) -> Result<Vec<Unit>, RenderError> {
    let cam = &kg.camera[0];
    let frame = Tile { x: 0, y: 0, w: cam.width, h: cam.height };
    let adaptive = kg.integrator[0].adaptive_threshold > 0.0;
    if adaptive && opts.passes > 1 {
        return Err(RenderError::AdaptivePasses { passes: opts.passes });
    }
    Ok(plan_units(&frame, opts, slots, adaptive))
}

/// One frame as this process renders it: its controllers, the queue they
/// take units from and where their pixels go. The frame's owner holds the
/// film; a worker rank of a distributed render holds a fed queue and
/// staged pixels ([`crate::cluster`]).
pub(crate) struct Frame<'a> {
    pub(crate) plans: Vec<ControllerPlan>,
    pub(crate) queue: WorkQueue<'a>,
    pub(crate) output: Mutex<Output>,
}

impl<'a> Frame<'a> {
    /// The whole frame of `kg`, owned here: `units` rendered by `plans` and
    /// by `others` more takers outside this process.
    pub(crate) fn owned(
        kg: &KernelGlobals<'_>,
        plans: Vec<ControllerPlan>,
        units: Vec<Unit>,
        others: usize,
        progress: &'a Progress,
    ) -> Result<Frame<'a>, RenderError> {
        let cam = &kg.camera[0];
        let output =
            Output::new(cam.width, cam.height).map_err(|bytes| RenderError::OutOfMemory { what: "the film", bytes })?;
        let queue = WorkQueue::new(units, plans.len() + others, &progress.cancelled);
        Ok(Frame { plans, queue, output: Mutex::new(output) })
    }

    /// A worker rank's part of a frame: `plans` render the units of the
    /// frame's list `units` that the owner assigns.
    pub(crate) fn fed(plans: Vec<ControllerPlan>, units: Vec<Unit>, progress: &'a Progress) -> Frame<'a> {
        let queue = WorkQueue::fed(units, plans.len(), &progress.cancelled);
        Frame { plans, queue, output: Mutex::new(Output::staged()) }
    }

    /// Run every controller on its own thread until the queue is done.
    pub(crate) fn run(
        &self,
        kg: &KernelGlobals<'_>,
        arena: &[u8],
        opts: &RenderOptions,
        progress: &Progress,
    ) -> Vec<DeviceStats> {
        std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .plans
                .iter()
                .enumerate()
                .map(|(d, plan)| {
                    let ctx = Ctx { device: d, kg, arena, queue: &self.queue, output: &self.output, progress };
                    scope.spawn(move || match plan.kind {
                        ControllerKind::Cpu => device::cpu::controller(&ctx, plan),
                        ControllerKind::Omp => device::omp::controller(&ctx, plan, opts.subtile),
                        ControllerKind::Mic => device::mic::controller(&ctx, plan, &opts.coprocessor),
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("render controller panicked")).collect()
        })
    }

    /// The finished frame from what its controllers (`results`, here and
    /// elsewhere) reported, or why it is not finished.
    pub(crate) fn finish(
        self,
        results: Vec<DeviceStats>,
        seconds: f64,
        progress: &Progress,
    ) -> Result<Rendered, RenderError> {
        let queue = &self.queue;
        let missing = queue.units.len().saturating_sub(queue.completed.load(Ordering::Acquire));
        if missing > 0 && progress.cancelled.load(Ordering::Relaxed) {
            return Err(RenderError::Cancelled { missing, total: queue.units.len() });
        }
        if missing > 0 {
            let reasons: Vec<String> = results.iter().filter_map(|d| d.failed.clone()).collect();
            return Err(RenderError::AllDevicesFailed {
                missing,
                total: queue.units.len(),
                reasons: reasons.join("; "),
            });
        }
        let warnings = results
            .iter()
            .filter_map(|d| {
                d.failed.as_ref().map(|f| format!("{f}; its unfinished work was rendered by the other devices"))
            })
            .collect();
        let units_repeated = queue.times_done.iter().filter(|t| t.load(Ordering::Relaxed) != 1).count();
        let units = queue.units.len();
        let Output { film, owner, .. } = self.output.into_inner().unwrap();
        let stats = RenderStats {
            seconds,
            samples: film.samples(),
            pinned: results.iter().any(|d| !d.cores.is_empty()),
            units,
            units_repeated,
            devices: results,
            warnings,
        };
        Ok(Rendered { film, owner: owner.into_iter().map(|o| o.0).collect(), stats })
    }
}
