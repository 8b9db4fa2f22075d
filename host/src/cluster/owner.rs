//! Rank 0's side of a distributed frame: its own controllers render from
//! the frame's queue on their threads, while this thread serves the other
//! ranks from the same queue: it answers their requests for units, merges
//! the pixels they send into the film, takes back units they cannot render,
//! and collects their reports. Requests that find the queue empty wait
//! (units may still come back from a failed device) until the frame is done.

use super::wire::{Hello, Msg, Report};
use super::{ClusterError, Transport};
use crate::render::{ControllerPlan, DeviceStats, Frame, Progress, RenderOptions, Rendered, Unit};
use crate::summary::RankSummary;
use phitrace_shared::arena::checksum;
use phitrace_shared::KernelGlobals;
use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long a stopped render waits for the other ranks to report.
const CANCEL_GRACE: Duration = Duration::from_millis(500);

/// What rank 0 knows of another rank during the frame.
#[derive(Default)]
struct Peer {
    /// Its controllers' first index among all the frame's devices.
    first_device: usize,
    devices: usize,
    /// Units it asked for and has not been given yet.
    wants: Option<u32>,
    /// Units given to it and not yet done or returned.
    held: HashSet<usize>,
    cancelled: bool,
    report: Option<Report>,
    bytes_sent: u64,
    bytes_received: u64,
}

/// Render the frame of `kg` with rank 0's controllers `plans` and every
/// other rank; return it with each rank's figures.
#[allow(clippy::too_many_arguments)]
pub(super) fn render<T: Transport>(
    t: &T,
    hellos: &[Hello],
    kg: &KernelGlobals<'_>,
    arena: &[u8],
    opts: &RenderOptions,
    plans: Vec<ControllerPlan>,
    units: Vec<Unit>,
    progress: &Progress,
) -> Result<(Rendered, Vec<RankSummary>), ClusterError> {
    let mut peers: Vec<Peer> = Vec::new();
    let mut next_device = 0;
    for h in hellos {
        peers.push(Peer { first_device: next_device, devices: h.controllers.len(), ..Peer::default() });
        next_device += h.controllers.len();
    }
    let frame = Frame::owned(kg, plans, units, t.size() - 1, progress)?;
    let start = Instant::now();
    let local_done = AtomicBool::new(false);
    let mut devices = std::thread::scope(|scope| -> Result<_, ClusterError> {
        let local = scope.spawn(|| {
            let results = frame.run(kg, arena, opts, progress);
            local_done.store(true, Ordering::Release);
            results
        });
        let served = serve(t, &frame, &mut peers, &local_done, progress);
        if served.is_err() {
            // Stop rank 0's own devices before returning the error.
            progress.cancel();
        }
        let local = local.join().expect("rank 0's controllers panicked");
        served.map(|()| local)
    })?;
    let seconds = start.elapsed().as_secs_f64();
    let sent = peers.iter().map(|p| p.bytes_sent).sum();
    let received = peers.iter().map(|p| p.bytes_received).sum();
    let mut ranks = vec![rank_summary(0, &hellos[0], &devices, seconds, checksum(arena), sent, received)];
    for (r, peer) in peers.iter_mut().enumerate().skip(1) {
        let report = peer.report.take().unwrap_or_default();
        let (sent, received) = (report.bytes_sent, report.bytes_received);
        ranks.push(rank_summary(r, &hellos[r], &report.devices, report.seconds, report.arena_checksum, sent, received));
        // Listed after rank 0's, named with their rank.
        devices.extend(report.devices.into_iter().map(|d| DeviceStats { name: format!("rank{r}:{}", d.name), ..d }));
    }
    let rendered = frame.finish(devices, seconds, progress)?;
    Ok((rendered, ranks))
}

/// Serve the other ranks until the frame is done and every rank has reported.
fn serve<T: Transport>(
    t: &T,
    frame: &Frame<'_>,
    peers: &mut [Peer],
    local_done: &AtomicBool,
    progress: &Progress,
) -> Result<(), ClusterError> {
    let queue = &frame.queue;
    let slots: usize = peers.iter().map(|p| p.devices).sum();
    let mut cancelled_at: Option<Instant> = None;
    loop {
        let mut busy = false;
        while let Some((from, bytes)) = t.try_receive() {
            busy = true;
            let peer = &mut peers[from];
            peer.bytes_received += bytes.len() as u64;
            match Msg::decode(&bytes).map_err(|source| ClusterError::Wire { rank: from, source })? {
                Msg::Request { want } => peer.wants = Some(want.max(1)),
                Msg::Done { unit, device, pixels } => {
                    let i = unit as usize;
                    let u =
                        *queue.units.get(i).ok_or(ClusterError::Unexpected { rank: from, what: "an unknown unit" })?;
                    if !peer.held.remove(&i) {
                        return Err(ClusterError::Unexpected { rank: from, what: "pixels of a unit it did not hold" });
                    }
                    if pixels.len() as u64 != u.tile.pixels() || usize::from(device) >= peer.devices {
                        return Err(ClusterError::Unexpected { rank: from, what: "pixels that do not fit its unit" });
                    }
                    let d = peer.first_device + usize::from(device);
                    frame.output.lock().unwrap().merge(d, i, &u, &u.tile, &pixels);
                    queue.complete(i, d);
                    progress.add(d, u.samples());
                }
                Msg::Return(units) => {
                    if !units.iter().all(|&i| peer.held.remove(&(i as usize))) {
                        return Err(ClusterError::Unexpected { rank: from, what: "a unit it did not hold" });
                    }
                    queue.give_back(units.into_iter().map(|i| i as usize));
                }
                Msg::Report(report) => {
                    peer.report = Some(report);
                    peer.wants = None;
                    // Units assigned while the report was on its way.
                    queue.give_back(peer.held.drain());
                    queue.live.fetch_sub(1, Ordering::AcqRel);
                }
                _ => return Err(ClusterError::Unexpected { rank: from, what: "a message only rank 0 sends" }),
            }
        }
        let cancelled = progress.cancelled.load(Ordering::Relaxed);
        let frame_done = queue.completed.load(Ordering::Acquire) >= queue.units.len();
        for (r, peer) in peers.iter_mut().enumerate().skip(1) {
            if cancelled && !peer.cancelled && peer.report.is_none() {
                peer.cancelled = true;
                peer.bytes_sent += send(t, r, &Msg::Cancel);
            }
            let Some(want) = peer.wants else { continue };
            if frame_done || cancelled {
                peer.wants = None;
                peer.bytes_sent += send(t, r, &Msg::Close);
                continue;
            }
            // Near the end, one unit per request: a unit waiting on one rank
            // would keep another idle.
            let want = if queue.remaining() < 2 * slots { 1 } else { want as usize };
            let units: Vec<u32> = std::iter::from_fn(|| queue.try_take()).take(want).map(|i| i as u32).collect();
            if !units.is_empty() {
                busy = true;
                peer.held.extend(units.iter().map(|&i| i as usize));
                peer.wants = None;
                let remaining = queue.remaining() as u32;
                peer.bytes_sent += send(t, r, &Msg::Assign { units, remaining });
            }
        }
        if local_done.load(Ordering::Acquire) && peers.iter().skip(1).all(|p| p.report.is_some()) {
            return Ok(());
        }
        // A stopped render waits a little for the others' reports, not for
        // a rank that died (which is often why the render was stopped).
        if cancelled && cancelled_at.get_or_insert_with(Instant::now).elapsed() > CANCEL_GRACE {
            let silent: Vec<String> =
                (1..peers.len()).filter(|&r| peers[r].report.is_none()).map(|r| r.to_string()).collect();
            return Err(ClusterError::Job(format!(
                "the render was stopped, and rank(s) {} did not answer within {:.1} s",
                silent.join(", "),
                CANCEL_GRACE.as_secs_f64()
            )));
        }
        if !busy {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

fn send<T: Transport>(t: &T, to: usize, msg: &Msg) -> u64 {
    let bytes = msg.encode();
    t.send(to, &bytes);
    bytes.len() as u64
}

fn rank_summary(
    rank: usize,
    hello: &Hello,
    devices: &[DeviceStats],
    seconds: f64,
    arena_checksum: u32,
    bytes_sent: u64,
    bytes_received: u64,
) -> RankSummary {
    let samples: u64 = devices.iter().map(|d| d.samples).sum();
    let busy = devices.iter().map(|d| d.busy_seconds).sum::<f64>() / devices.len().max(1) as f64;
    RankSummary {
        rank,
        host: hello.host.clone(),
        device: hello.device.clone().unwrap_or_default(),
        devices: devices.len(),
        units: devices.iter().map(|d| d.tiles).sum(),
        pixels: devices.iter().map(|d| d.pixels).sum(),
        samples,
        busy_seconds: busy,
        idle_seconds: (seconds - busy).max(0.0),
        msamples_per_second: samples as f64 / seconds.max(1e-9) / 1e6,
        arena_checksum,
        bytes_sent,
        bytes_received,
    }
}
