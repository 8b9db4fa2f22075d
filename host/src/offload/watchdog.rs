//! Deciding that a coprocessor has stopped answering. A device that stops
//! (a card that no longer responds, a process stopped by a signal or stuck
//! in a lock or a page fault) is as real a failure as one that dies, and
//! the scheduler treats it the same way once it is declared hung.
//!
//! Two signs, from the heartbeats every coprocessor sends every
//! [`HEARTBEAT_INTERVAL`](phitrace_protocol::HEARTBEAT_INTERVAL) with the
//! pixels it has finished:
//! - **silence**: no message at all for [`Watchdog::silence`] (default 10 s,
//!   100 heartbeats): the whole process is stopped;
//! - **stall**: tiles in flight, heartbeats arriving, but no pixel finished
//!   for the longer of [`Watchdog::stall_floor`] (default 3x the silence)
//!   and [`Watchdog::stall_margin`] (default 20) times the time one thread
//!   takes for one run of pixels at the rate the device has shown: its
//!   render threads are stuck while the heartbeat thread is not.
//!
//! A slow but live coprocessor (a throttled one, a big tile) keeps sending
//! heartbeats and finishing pixels, so neither sign shows. Tested below on
//! the decisions and in `tests/faults.rs` with `SIGSTOP` on the real process.

use std::time::{Duration, Instant};

/// When a coprocessor is declared hung.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Watchdog {
    /// Longest time without any message (heartbeats included).
    pub silence: Duration,
    /// Shortest time without a finished pixel, while tiles are in flight.
    pub stall_floor: Duration,
    /// Multiple of one run's expected time allowed without a finished pixel.
    pub stall_margin: f64,
}

impl Watchdog {
    /// A watchdog declaring a coprocessor hung after `silence` without a
    /// message (and 3x that without progress).
    pub fn new(silence: Duration) -> Watchdog {
        Watchdog { silence, stall_floor: silence * 3, stall_margin: 20.0 }
    }
}

impl Default for Watchdog {
    fn default() -> Watchdog {
        Watchdog::new(Duration::from_secs(10))
    }
}

/// What the host has heard from one coprocessor.
#[derive(Clone, Copy, Debug)]
pub(super) struct Liveness {
    last_heard: Instant,
    /// Pixels the coprocessor reported finished, and when that last grew
    /// (or when work was last handed to an idle coprocessor).
    pixels: u64,
    last_progress: Instant,
}

impl Liveness {
    pub(super) fn new(now: Instant) -> Liveness {
        Liveness { last_heard: now, pixels: 0, last_progress: now }
    }

    /// Any message arrived.
    pub(super) fn heard(&mut self, now: Instant) {
        self.last_heard = now;
    }

    /// A heartbeat reported `pixels` finished so far.
    pub(super) fn heartbeat(&mut self, pixels: u64, now: Instant) {
        self.last_heard = now;
        if pixels > self.pixels {
            self.pixels = pixels;
            self.last_progress = now;
        }
    }

    /// Work was handed to a coprocessor that had none: the stall clock
    /// starts now, not when it last finished something.
    pub(super) fn started_work(&mut self, now: Instant) {
        self.last_progress = now;
    }

    /// Why the coprocessor counts as hung at `now`, or `None`. `busy`: tiles
    /// are in flight; `run`: the expected time of one run of pixels, once
    /// the device has shown a rate.
    pub(super) fn hung(&self, now: Instant, dog: &Watchdog, busy: bool, run: Option<Duration>) -> Option<String> {
        let silent = now.saturating_duration_since(self.last_heard);
        if silent > dog.silence {
            return Some(format!(
                "no message for {:.1} s (watchdog {:.1} s)",
                silent.as_secs_f64(),
                dog.silence.as_secs_f64()
            ));
        }
        let limit = run.map_or(dog.stall_floor, |r| dog.stall_floor.max(r.mul_f64(dog.stall_margin)));
        let stalled = now.saturating_duration_since(self.last_progress);
        if busy && stalled > limit {
            return Some(format!(
                "heartbeats but no pixel finished for {:.1} s (watchdog {:.1} s)",
                stalled.as_secs_f64(),
                limit.as_secs_f64()
            ));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(start: Instant, seconds: f64) -> Instant {
        start + Duration::from_secs_f64(seconds)
    }

    #[test]
    fn silence_and_stalls_are_hung_progress_is_not() {
        let t0 = Instant::now();
        let dog = Watchdog::new(Duration::from_secs(1));
        let mut live = Liveness::new(t0);
        assert_eq!(live.hung(at(t0, 0.9), &dog, true, None), None);
        let silent = live.hung(at(t0, 1.2), &dog, true, None).unwrap();
        assert!(silent.contains("no message for 1.2 s"), "{silent}");
        // Heartbeats without progress: hung after the stall floor (3 s) while busy only.
        for i in 1..=35 {
            live.heartbeat(0, at(t0, i as f64 * 0.1));
        }
        assert_eq!(live.hung(at(t0, 3.5), &dog, false, None), None, "an idle coprocessor is not stalled");
        let stalled = live.hung(at(t0, 3.5), &dog, true, None).unwrap();
        assert!(stalled.contains("no pixel finished for 3.5 s"), "{stalled}");
        // A measured rate lengthens the limit for slow runs: 20 x 0.5 s.
        assert_eq!(live.hung(at(t0, 3.5), &dog, true, Some(Duration::from_millis(500))), None);
        // Slow but live: a pixel now and then resets the stall clock.
        let mut slow = Liveness::new(t0);
        for i in 1..=100 {
            slow.heartbeat(i / 20, at(t0, i as f64 * 0.1));
        }
        assert_eq!(slow.hung(at(t0, 10.05), &dog, true, None), None);
        // Work handed to an idle coprocessor starts the stall clock afresh.
        let mut idle = Liveness::new(t0);
        idle.heartbeat(0, at(t0, 9.9));
        idle.started_work(at(t0, 9.9));
        assert_eq!(idle.hung(at(t0, 10.0), &dog, true, None), None);
    }
}
