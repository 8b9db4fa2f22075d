//! The device controllers: one file per kind of controller (`cpu`, `omp`,
//! `mic`), and what they share: the context of the frame (the kernel's
//! view, the queue, the film, progress), the host's kernel call for a tile
//! and thread pinning. A new kind of device is one new file here that
//! takes units from the queue and merges pixels into the film.

pub(super) mod cpu;
pub(super) mod mic;
pub(super) mod omp;
pub mod spec;

use super::film::Output;
use super::plan::ControllerPlan;
use super::queue::WorkQueue;
use super::stats::{DeviceStats, Progress};
use phitrace_shared::film::PixelAccum;
use phitrace_shared::kernel::path_trace_row;
use phitrace_shared::tile::Tile;
use phitrace_shared::KernelGlobals;
use std::sync::Mutex;

/// Render a tile's pixels for samples `start..end`, in scanline order, a
/// row at a time (the kernel keeps its lanes full across a row's pixels).
pub fn render_tile(kg: &KernelGlobals<'_>, tile: &Tile, start: u32, end: u32) -> Vec<PixelAccum> {
    let mut out = vec![PixelAccum::default(); tile.pixels() as usize];
    for (dy, row) in out.chunks_mut(tile.w.max(1) as usize).enumerate() {
        path_trace_row(kg, tile.x, tile.y + dy as u32, start, end, row);
    }
    out
}

/// What every controller shares.
pub(super) struct Ctx<'a, 'k> {
    /// Index of this controller in the plan (and in the stats).
    pub(super) device: usize,
    pub(super) kg: &'a KernelGlobals<'k>,
    /// The arena's bytes, for devices that copy it (coprocessors).
    pub(super) arena: &'a [u8],
    pub(super) queue: &'a WorkQueue<'a>,
    pub(super) output: &'a Mutex<Output>,
    pub(super) progress: &'a Progress,
}

impl Ctx<'_, '_> {
    pub(super) fn finish(&self, st: &mut DeviceStats, i: usize, px: &[PixelAccum]) {
        let unit = &self.queue.units[i];
        self.output.lock().unwrap().merge(self.device, i, unit, &unit.tile, px);
        self.queue.complete(i, self.device);
        st.tiles += 1;
        st.pixels += unit.tile.pixels();
        st.samples += px.iter().map(|p| p.samples).sum::<u64>();
        self.progress.add(self.device, unit.samples());
    }
}

pub(super) fn stats_for(plan: &ControllerPlan) -> DeviceStats {
    DeviceStats { name: plan.name.clone(), threads: plan.threads, cores: plan.cores.clone(), ..Default::default() }
}

pub(super) fn pin_to(cores: &[usize], i: usize) {
    if let Some(&id) = cores.get(i) {
        core_affinity::set_for_current(core_affinity::CoreId { id });
    }
}
