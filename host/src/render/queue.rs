//! The shared work queue every controller takes units from: a fixed unit
//! list handed out in order by an atomic counter, plus the units a failed
//! device gave back. It counts how often each unit was completed (exactly
//! once, or the image is wrong), which the render reports and the fault
//! tests (`tests/faults.rs`) assert.
//!
//! In a distributed render ([`crate::cluster`]) the frame's owner (rank 0)
//! keeps the whole list as here, and serves other ranks from it too; a
//! worker rank's queue is *fed*: it hands out only the units the owner
//! assigned it, and lists the units it completed so that their pixels can
//! be sent back.

use super::schedule::Unit;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Duration;

/// The shared queue: a fixed unit list taken in order from an atomic
/// counter, plus units given back by a device that failed (or, when fed,
/// assigned by the owner); it hands out nothing once `cancelled` is set.
pub(crate) struct WorkQueue<'c> {
    pub(crate) units: Vec<Unit>,
    next: AtomicUsize,
    pending: Mutex<VecDeque<usize>>,
    pub(crate) completed: AtomicUsize,
    /// How often each unit was completed (exactly once, or the image is wrong).
    pub(crate) times_done: Vec<AtomicU32>,
    /// Controllers still able to take work (on the owner of a distributed
    /// frame, the other ranks count as one each).
    pub(crate) live: AtomicUsize,
    pub(crate) cancelled: &'c AtomicBool,
    feed: Option<Feed>,
}

/// A fed queue's link to the frame's owner.
#[derive(Default)]
struct Feed {
    /// The owner will assign nothing more: the frame is done.
    closed: AtomicBool,
    /// Units the owner had not handed out yet, as it last said.
    owner_remaining: AtomicUsize,
    /// Units completed here whose pixels have not been sent yet, and the
    /// controller that rendered each.
    finished: Mutex<Vec<(usize, usize)>>,
}

impl<'c> WorkQueue<'c> {
    pub(crate) fn new(units: Vec<Unit>, controllers: usize, cancelled: &'c AtomicBool) -> WorkQueue<'c> {
        let times_done = units.iter().map(|_| AtomicU32::new(0)).collect();
        WorkQueue {
            units,
            next: AtomicUsize::new(0),
            pending: Mutex::new(VecDeque::new()),
            completed: AtomicUsize::new(0),
            times_done,
            live: AtomicUsize::new(controllers),
            cancelled,
            feed: None,
        }
    }

    /// A queue over the frame's `units` that hands out only what
    /// [`WorkQueue::assign`] gives it.
    pub(crate) fn fed(units: Vec<Unit>, controllers: usize, cancelled: &'c AtomicBool) -> WorkQueue<'c> {
        let queue = WorkQueue { feed: Some(Feed::default()), ..WorkQueue::new(units, controllers, cancelled) };
        queue.next.store(queue.units.len(), Ordering::Relaxed);
        queue
    }

    pub(crate) fn try_take(&self) -> Option<usize> {
        if self.cancelled.load(Ordering::Relaxed) {
            return None;
        }
        if let Some(i) = self.pending.lock().unwrap().pop_front() {
            return Some(i);
        }
        if self.next.load(Ordering::Relaxed) >= self.units.len() {
            return None;
        }
        let i = self.next.fetch_add(1, Ordering::Relaxed);
        (i < self.units.len()).then_some(i)
    }

    /// The next unit, waiting while other devices still hold units that
    /// might come back (or, when fed, until the owner closes the frame);
    /// `None` when the frame is done (or nobody is left).
    pub(crate) fn take(&self) -> Option<usize> {
        loop {
            if let Some(i) = self.try_take() {
                return Some(i);
            }
            let done = match &self.feed {
                None => self.completed.load(Ordering::Acquire) >= self.units.len(),
                Some(feed) => feed.closed.load(Ordering::Acquire),
            };
            if done || self.live.load(Ordering::Acquire) == 0 || self.cancelled.load(Ordering::Relaxed) {
                return None;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }

    /// Unit `i` is done, by controller `device`.
    pub(crate) fn complete(&self, i: usize, device: usize) {
        self.times_done[i].fetch_add(1, Ordering::Relaxed);
        self.completed.fetch_add(1, Ordering::Release);
        if let Some(feed) = &self.feed {
            feed.finished.lock().unwrap().push((i, device));
        }
    }

    /// Units not taken by anyone yet (a hint: others may be taking them now).
    pub(crate) fn remaining(&self) -> usize {
        let owner = self.feed.as_ref().map_or(0, |f| f.owner_remaining.load(Ordering::Relaxed));
        self.units.len().saturating_sub(self.next.load(Ordering::Relaxed)) + self.pending.lock().unwrap().len() + owner
    }

    pub(crate) fn give_back(&self, units: impl IntoIterator<Item = usize>) {
        self.pending.lock().unwrap().extend(units);
    }

    /// Units waiting here for a controller.
    pub(crate) fn waiting(&self) -> usize {
        self.pending.lock().unwrap().len()
    }

    /// Take every waiting unit back out (a fed queue whose controllers
    /// have all failed returns them to the owner).
    pub(crate) fn drain_waiting(&self) -> Vec<usize> {
        self.pending.lock().unwrap().drain(..).collect()
    }

    /// A fed queue: the owner assigned `units`, and had `remaining` more
    /// not handed out yet.
    pub(crate) fn assign(&self, units: &[usize], remaining: usize) {
        if let Some(feed) = &self.feed {
            feed.owner_remaining.store(remaining, Ordering::Relaxed);
        }
        self.give_back(units.iter().copied());
    }

    /// A fed queue: the owner closed the frame; controllers stop once the
    /// units they have are done.
    pub(crate) fn close(&self) {
        if let Some(feed) = &self.feed {
            feed.closed.store(true, Ordering::Release);
        }
    }

    /// A fed queue: the units completed since the last call, each with its controller.
    pub(crate) fn take_finished(&self) -> Vec<(usize, usize)> {
        self.feed.as_ref().map_or_else(Vec::new, |f| std::mem::take(&mut *f.finished.lock().unwrap()))
    }
}
