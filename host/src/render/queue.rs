//! The shared work queue every controller takes units from: a fixed unit
//! list handed out in order by an atomic counter, plus the units a failed
//! device gave back. It counts how often each unit was completed (exactly
//! once, or the image is wrong), which the render reports and the fault
//! tests (`tests/faults.rs`) assert.

use super::schedule::Unit;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Duration;

/// The shared queue: a fixed unit list taken in order from an atomic
/// counter, plus units given back by a device that failed; it hands out
/// nothing once `cancelled` is set.
pub(crate) struct WorkQueue<'c> {
    pub(crate) units: Vec<Unit>,
    pub(crate) next: AtomicUsize,
    pub(crate) retry: Mutex<Vec<usize>>,
    pub(crate) completed: AtomicUsize,
    /// How often each unit was completed (exactly once, or the image is wrong).
    pub(crate) times_done: Vec<AtomicU32>,
    /// Controllers still able to take work.
    pub(crate) live: AtomicUsize,
    pub(crate) cancelled: &'c AtomicBool,
}

impl<'c> WorkQueue<'c> {
    pub(crate) fn new(units: Vec<Unit>, controllers: usize, cancelled: &'c AtomicBool) -> WorkQueue<'c> {
        let times_done = units.iter().map(|_| AtomicU32::new(0)).collect();
        WorkQueue {
            units,
            next: AtomicUsize::new(0),
            retry: Mutex::new(Vec::new()),
            completed: AtomicUsize::new(0),
            times_done,
            live: AtomicUsize::new(controllers),
            cancelled,
        }
    }

    pub(crate) fn try_take(&self) -> Option<usize> {
        if self.cancelled.load(Ordering::Relaxed) {
            return None;
        }
        if let Some(i) = self.retry.lock().unwrap().pop() {
            return Some(i);
        }
        let i = self.next.fetch_add(1, Ordering::Relaxed);
        (i < self.units.len()).then_some(i)
    }

    /// The next unit, waiting while other devices still hold units that
    /// might come back; `None` when the frame is done (or nobody is left).
    pub(crate) fn take(&self) -> Option<usize> {
        loop {
            if let Some(i) = self.try_take() {
                return Some(i);
            }
            if self.completed.load(Ordering::Acquire) >= self.units.len()
                || self.live.load(Ordering::Acquire) == 0
                || self.cancelled.load(Ordering::Relaxed)
            {
                return None;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }

    pub(crate) fn complete(&self, i: usize) {
        self.times_done[i].fetch_add(1, Ordering::Relaxed);
        self.completed.fetch_add(1, Ordering::Release);
    }

    /// Units not taken by anyone yet (a hint: others may be taking them now).
    pub(crate) fn remaining(&self) -> usize {
        self.units.len().saturating_sub(self.next.load(Ordering::Relaxed)) + self.retry.lock().unwrap().len()
    }

    pub(crate) fn give_back(&self, units: impl IntoIterator<Item = usize>) {
        self.retry.lock().unwrap().extend(units);
    }
}
