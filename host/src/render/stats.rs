//! What a render reports: per controller (units, pixels, samples, busy
//! seconds, what its offload runtime copied, why it stopped) and for the
//! frame, and the live progress counters a display reads.

use crate::offload::Counters;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// What one controller did (a worker rank of a distributed render sends it
/// to rank 0 in its report).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DeviceStats {
    pub name: String,
    pub threads: u32,
    /// Logical CPUs the device's threads were pinned to (empty: not pinned).
    pub cores: Vec<usize>,
    /// Work units (tiles or pieces of tiles) completed.
    pub tiles: u64,
    pub pixels: u64,
    pub samples: u64,
    pub busy_seconds: f64,
    /// What a coprocessor's runtime copied and ran.
    pub offload: Option<Counters>,
    /// Why the device stopped early, if it did.
    pub failed: Option<String>,
}

#[derive(Clone, Debug, Default)]
pub struct RenderStats {
    pub seconds: f64,
    pub samples: u64,
    pub devices: Vec<DeviceStats>,
    pub pinned: bool,
    /// Work units of the frame, and how many were rendered more than once
    /// (never, unless something is wrong).
    pub units: usize,
    pub units_repeated: usize,
    /// Things the user should know (a coprocessor died and its work moved).
    pub warnings: Vec<String>,
}

impl RenderStats {
    pub fn msamples_per_second(&self) -> f64 {
        self.samples as f64 / self.seconds.max(1e-9) / 1e6
    }
}

/// Progress shared with a reporter: camera samples finished so far, in all
/// and per controller (in [`plan_controllers`] order), and the reporter's
/// way to stop the render.
#[derive(Debug, Default)]
pub struct Progress {
    pub samples_done: AtomicU64,
    pub per_device: Vec<AtomicU64>,
    /// Set by [`Progress::cancel`]: no more units are handed out, and the
    /// render ends with [`RenderError::Cancelled`](super::RenderError)
    /// once the units being rendered are done.
    pub cancelled: AtomicBool,
}

impl Progress {
    pub fn for_controllers(n: usize) -> Progress {
        Progress { per_device: (0..n).map(|_| AtomicU64::new(0)).collect(), ..Progress::default() }
    }

    /// Stop the render (from any thread).
    pub fn cancel(&self) {
        self.cancelled.store(true, Ordering::Relaxed);
    }

    pub(crate) fn add(&self, device: usize, samples: u64) {
        self.samples_done.fetch_add(samples, Ordering::Relaxed);
        if let Some(d) = self.per_device.get(device) {
            d.fetch_add(samples, Ordering::Relaxed);
        }
    }
}
