//! The `cpu` device (Cycles' original CPU device, the paper's `CPUn`):
//! each thread takes whole units from the queue, one at a time.

use super::{pin_to, render_tile, stats_for, Ctx};
use crate::render::plan::ControllerPlan;
use crate::render::stats::DeviceStats;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// A `cpu` thread: whole units, one at a time.
pub(in crate::render) fn controller(ctx: &Ctx<'_, '_>, plan: &ControllerPlan) -> DeviceStats {
    pin_to(&plan.cores, 0);
    let mut st = stats_for(plan);
    while let Some(i) = ctx.queue.take() {
        let u = ctx.queue.units[i];
        let t0 = Instant::now();
        let px = render_tile(ctx.kg, &u.tile, u.start, u.end);
        st.busy_seconds += t0.elapsed().as_secs_f64();
        ctx.finish(&mut st, i, &px);
    }
    ctx.queue.live.fetch_sub(1, Ordering::AcqRel);
    st
}
