//! The `mic` device (the paper's `MIC`): a host controller thread per
//! coprocessor process, which it starts, gives the arena once
//! (`alloc_kg`), and keeps several units in flight on, so the coprocessor
//! never waits for the host. A coprocessor that fails hands its units back
//! to the queue. Tested against the real process in `tests/offload.rs`,
//! `tests/hybrid.rs` and `tests/faults.rs`.

use super::{stats_for, Ctx};
use crate::offload::{Coprocessor, CoprocessorConfig, OffloadError, Ticket};
use crate::render::plan::{ControllerPlan, CoprocessorOptions};
use crate::render::stats::DeviceStats;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};

/// Tiles each coprocessor controller keeps in flight, so the coprocessor
/// never waits for the host between tiles.
pub const MIC_QUEUE_DEPTH: usize = 3;

/// A coprocessor's controller: start it, copy the arena once, then keep
/// [`MIC_QUEUE_DEPTH`] units in flight. If the coprocessor fails, its units
/// in flight go back to the queue and the device stops.
pub(in crate::render) fn controller(ctx: &Ctx<'_, '_>, plan: &ControllerPlan, cop: &CoprocessorOptions) -> DeviceStats {
    let config = CoprocessorConfig {
        program: cop.program.clone().unwrap_or_else(|| CoprocessorConfig::default().program),
        cores: plan.cores.clone(),
        threads: plan.threads as usize,
        name: plan.name.clone(),
        watchdog: cop.watchdog,
    };
    let mut st = stats_for(plan);
    let mut in_flight: VecDeque<(Ticket, usize)> = VecDeque::new();
    let mut cop_slot: Option<Coprocessor> = None;
    let result = (|| -> Result<(), OffloadError> {
        let cop = cop_slot.insert(Coprocessor::spawn(&config)?);
        cop.alloc_kg(ctx.arena)?;
        let collect = |cop: &mut Coprocessor, st: &mut DeviceStats, (ticket, i): (Ticket, usize)| {
            cop.wait(ticket).map(|px| ctx.finish(st, i, &px))
        };
        let exhausted = AtomicBool::new(false);
        loop {
            // Near the end, hold one unit at a time: a unit queued behind
            // others on the coprocessor would keep idle devices waiting.
            let controllers = ctx.queue.live.load(Ordering::Relaxed).max(1);
            let depth = if ctx.queue.remaining() >= 2 * controllers * MIC_QUEUE_DEPTH { MIC_QUEUE_DEPTH } else { 1 };
            while in_flight.len() < depth && !exhausted.load(Ordering::Relaxed) {
                // Only wait for work when nothing of ours is in flight.
                let taken = if in_flight.is_empty() { ctx.queue.take() } else { ctx.queue.try_take() };
                let Some(i) = taken else {
                    if in_flight.is_empty() {
                        exhausted.store(true, Ordering::Relaxed);
                    }
                    break;
                };
                let unit = ctx.queue.units[i];
                // A unit overlapping one in flight (the same tile, other samples) waits for it.
                while let Some(pos) = in_flight.iter().position(|&(_, j)| ctx.queue.units[j].tile.overlaps(&unit.tile))
                {
                    let (t, j) = in_flight.remove(pos).unwrap();
                    if let Err(e) = collect(cop, &mut st, (t, j)) {
                        in_flight.push_back((t, j));
                        ctx.queue.give_back([i]);
                        return Err(e);
                    }
                }
                match cop.path_trace(unit.tile, unit.start, unit.end) {
                    Ok(t) => in_flight.push_back((t, i)),
                    Err(e) => {
                        ctx.queue.give_back([i]);
                        return Err(e);
                    }
                }
            }
            let Some(oldest) = in_flight.pop_front() else {
                if exhausted.load(Ordering::Relaxed) {
                    break;
                }
                continue;
            };
            if let Err(e) = collect(cop, &mut st, oldest) {
                in_flight.push_front(oldest);
                return Err(e);
            }
        }
        cop.free_kg()
    })();
    if let Err(e) = result {
        // Everything this device still held goes back to the others.
        ctx.queue.give_back(in_flight.drain(..).map(|(_, i)| i));
        st.failed = Some(e.to_string());
    }
    if let Some(cop) = &cop_slot {
        let counters = cop.counters();
        st.busy_seconds = counters.busy_seconds;
        st.offload = Some(counters);
    }
    ctx.queue.live.fetch_sub(1, Ordering::AcqRel);
    st
}
