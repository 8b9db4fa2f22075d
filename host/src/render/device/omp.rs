//! The `omp` device (the paper's `OMPn`): a group of threads renders one
//! unit at a time, its sub-tiles taken dynamically, one at a time
//! (OpenMP's `schedule(dynamic, 1)`), with a barrier at the end of each
//! unit. Sub-tiles shrink on small units so that the barrier costs little.

use super::{pin_to, render_tile, stats_for, Ctx};
use crate::render::plan::ControllerPlan;
use crate::render::stats::DeviceStats;
use phitrace_shared::tile::Tile;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Barrier, Mutex};
use std::time::Instant;

/// An `omp` group: member 0 takes a unit for the group; all members take
/// its sub-tiles dynamically, one at a time, with a barrier at the end of
/// the unit (the end of the paper's `#pragma omp parallel for`).
pub(in crate::render) fn controller(ctx: &Ctx<'_, '_>, plan: &ControllerPlan, subtile: (u32, u32)) -> DeviceStats {
    const DONE: usize = usize::MAX;
    let threads = plan.threads.max(1) as usize;
    let barrier = Barrier::new(threads);
    let current = AtomicUsize::new(DONE);
    let next_sub = AtomicUsize::new(0);
    // Samples the unit's sub-tiles took (fewer than planned where adaptive).
    let taken = AtomicU64::new(0);
    let stats = Mutex::new(stats_for(plan));
    let busy: Vec<f64> = std::thread::scope(|scope| {
        let members: Vec<_> = (0..threads)
            .map(|t| {
                let (barrier, current, next_sub, stats, taken) = (&barrier, &current, &next_sub, &stats, &taken);
                scope.spawn(move || {
                    pin_to(&plan.cores, t);
                    let mut busy = 0.0;
                    loop {
                        if t == 0 {
                            next_sub.store(0, Ordering::Relaxed);
                            current.store(ctx.queue.take().unwrap_or(DONE), Ordering::Relaxed);
                        }
                        barrier.wait();
                        let i = current.load(Ordering::Relaxed);
                        if i == DONE {
                            break;
                        }
                        let unit = ctx.queue.units[i];
                        let subs = adaptive_subtiles(&unit.tile, subtile, threads);
                        loop {
                            let s = next_sub.fetch_add(1, Ordering::Relaxed);
                            let Some(sub) = subs.get(s) else { break };
                            let t0 = Instant::now();
                            let px = render_tile(ctx.kg, sub, unit.start, unit.end);
                            busy += t0.elapsed().as_secs_f64();
                            ctx.output.lock().unwrap().merge(ctx.device, i, &unit, sub, &px);
                            taken.fetch_add(px.iter().map(|p| p.samples).sum(), Ordering::Relaxed);
                            ctx.progress.add(ctx.device, sub.pixels() * (unit.end - unit.start) as u64);
                        }
                        // Everyone is done with this unit before the controller moves on.
                        barrier.wait();
                        if t == 0 {
                            ctx.queue.complete(i, ctx.device);
                            let mut st = stats.lock().unwrap();
                            st.tiles += 1;
                            st.pixels += unit.tile.pixels();
                            st.samples += taken.swap(0, Ordering::Relaxed);
                        }
                    }
                    busy
                })
            })
            .collect();
        members.into_iter().map(|m| m.join().expect("render thread panicked")).collect()
    });
    ctx.queue.live.fetch_sub(1, Ordering::AcqRel);
    let mut st = stats.into_inner().unwrap();
    st.busy_seconds = busy.iter().sum::<f64>() / threads as f64;
    st
}

/// The sub-tiles of `tile`: `subtile` sized, or smaller when that gives
/// fewer than [`SUBTILES_PER_THREAD`] per thread (the threads wait for
/// each other at the end of every unit, for half a sub-tile on average; a
/// large tile keeps the requested size).
pub fn adaptive_subtiles(tile: &Tile, subtile: (u32, u32), threads: usize) -> Vec<Tile> {
    let (mut w, mut h) = (subtile.0.max(1), subtile.1.max(1));
    let want = SUBTILES_PER_THREAD * threads.max(1) as u64;
    let count = |w: u32, h: u32| tile.w.div_ceil(w) as u64 * tile.h.div_ceil(h) as u64;
    while count(w, h) < want && (w > 1 || h > 1) {
        if w >= h && w > 1 {
            w = w.div_ceil(2);
        } else {
            h = h.div_ceil(2);
        }
    }
    tile.split(w, h)
}

/// Sub-tiles an `omp` unit gives each thread at least. At 4 the default
/// render (`omp:2`, 64x64 tiles, 512x512, 64 spp) spent 5% of its thread
/// time waiting at the barrier; at 16 it spends 1.5% (2.23 against 2.35
/// Msamples/s). A sub-tile costs a film merge, microseconds against the
/// milliseconds of its samples.
pub const SUBTILES_PER_THREAD: u64 = 16;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_tiles_get_finer_subtiles() {
        let t = Tile { x: 0, y: 0, w: 16, h: 16 };
        assert!(adaptive_subtiles(&t, (32, 32), 2).len() as u64 >= 2 * SUBTILES_PER_THREAD);
        let t = Tile { x: 0, y: 0, w: 64, h: 64 };
        assert_eq!(adaptive_subtiles(&t, (32, 32), 2).len() as u64, 2 * SUBTILES_PER_THREAD);
        assert_eq!(adaptive_subtiles(&Tile { x: 0, y: 0, w: 256, h: 256 }, (32, 32), 2).len(), 64);
        let one = Tile { x: 3, y: 4, w: 1, h: 1 };
        assert_eq!(adaptive_subtiles(&one, (32, 32), 16), vec![one]);
    }
}
