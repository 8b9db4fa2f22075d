//! A worker rank's side of a distributed frame: its controllers render on
//! their threads from a fed queue, while this thread keeps the queue topped
//! up from rank 0 (a request always in flight while units run low, so no
//! controller waits for a round trip), sends each finished unit's pixels,
//! returns the units its devices could not render, and finally reports.

use super::wire::{Msg, Report};
use super::{ClusterError, Transport};
use crate::render::MIC_QUEUE_DEPTH;
use crate::render::{ControllerKind, ControllerPlan, Frame, Progress, RenderOptions, Unit};
use phitrace_shared::arena::checksum;
use phitrace_shared::KernelGlobals;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Render this rank's part of the frame: the units rank 0 assigns, out of
/// the frame's list `units`, with the controllers `plans`.
pub(super) fn render<T: Transport>(
    t: &T,
    kg: &KernelGlobals<'_>,
    arena: &[u8],
    opts: &RenderOptions,
    plans: Vec<ControllerPlan>,
    units: Vec<Unit>,
    progress: &Progress,
) -> Result<(), ClusterError> {
    // Units to hold beyond those being rendered: one per controller, and a
    // coprocessor's queue depth.
    let want: usize = plans.iter().map(|p| if p.kind == ControllerKind::Mic { MIC_QUEUE_DEPTH } else { 1 }).sum();
    let frame = Frame::fed(plans, units, progress);
    let start = Instant::now();
    let local_done = AtomicBool::new(false);
    let mut report = Report { arena_checksum: checksum(arena), ..Report::default() };
    let (devices, seconds) = std::thread::scope(|scope| -> Result<_, ClusterError> {
        let local = scope.spawn(|| {
            let results = frame.run(kg, arena, opts, progress);
            local_done.store(true, Ordering::Release);
            (results, start.elapsed().as_secs_f64())
        });
        let fed = feed(t, &frame, want, &local_done, progress, &mut report);
        if fed.is_err() {
            progress.cancel();
        }
        let local = local.join().expect("the rank's controllers panicked");
        fed.map(|()| local)
    })?;
    report.seconds = seconds;
    report.devices = devices;
    let bytes = Msg::Report(report).encode();
    t.send(0, &bytes);
    Ok(())
}

/// Keep the queue fed and the pixels flowing until the controllers are done.
fn feed<T: Transport>(
    t: &T,
    frame: &Frame<'_>,
    want: usize,
    local_done: &AtomicBool,
    progress: &Progress,
    report: &mut Report,
) -> Result<(), ClusterError> {
    let queue = &frame.queue;
    let send = |msg: &Msg, report: &mut Report| {
        let bytes = msg.encode();
        report.bytes_sent += bytes.len() as u64;
        t.send(0, &bytes);
    };
    let mut asked = false;
    let mut closed = false;
    loop {
        let mut busy = false;
        // Read before the finished units: once it is true, every unit
        // completed here is in the list taken next.
        let done = local_done.load(Ordering::Acquire);
        for (i, device) in queue.take_finished() {
            busy = true;
            let pixels = frame.output.lock().unwrap().take_staged(i, &queue.units[i]);
            send(&Msg::Done { unit: i as u32, device: device as u16, pixels }, report);
        }
        let able = queue.live.load(Ordering::Acquire) > 0 && !progress.cancelled.load(Ordering::Relaxed);
        if !able || done {
            // Nobody here can render what is waiting: it goes back to rank 0.
            let waiting = queue.drain_waiting();
            if !waiting.is_empty() {
                send(&Msg::Return(waiting.into_iter().map(|i| i as u32).collect()), report);
            }
        }
        if !asked && !closed && able && !done && queue.waiting() < want {
            asked = true;
            send(&Msg::Request { want: (want - queue.waiting()) as u32 }, report);
        }
        while let Some((from, bytes)) = t.try_receive() {
            busy = true;
            report.bytes_received += bytes.len() as u64;
            let msg = Msg::decode(&bytes).map_err(|source| ClusterError::Wire { rank: from, source })?;
            match (from, msg) {
                (0, Msg::Assign { units, remaining }) => {
                    if units.iter().any(|&i| i as usize >= queue.units.len()) {
                        return Err(ClusterError::Unexpected { rank: 0, what: "an unknown unit" });
                    }
                    asked = false;
                    let units: Vec<usize> = units.into_iter().map(|i| i as usize).collect();
                    queue.assign(&units, remaining as usize);
                }
                (0, Msg::Close) => {
                    (asked, closed) = (false, true);
                    queue.close();
                }
                (0, Msg::Cancel) => progress.cancel(),
                (rank, _) => return Err(ClusterError::Unexpected { rank, what: "a message a worker does not take" }),
            }
        }
        // Done: the controllers have finished, their pixels are sent and
        // what was left went back. Units rank 0 assigns after this (an answer
        // crossing the report) it takes back itself when the report arrives.
        if done && queue.waiting() == 0 {
            return Ok(());
        }
        if !busy {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}
