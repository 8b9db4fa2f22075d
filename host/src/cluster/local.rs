//! A [`Transport`] between threads of one process: the ranks of a job
//! without MPI, for testing the protocol (`tests/cluster.rs`). Messages
//! between two ranks arrive in order, as MPI guarantees.

use super::Transport;
use crossbeam::channel::{unbounded, Receiver, Sender};

/// Both ends of the one-way link between two ranks.
type Link = (Sender<Vec<u8>>, Receiver<Vec<u8>>);

/// One rank's end of a job of threads.
pub struct LocalTransport {
    rank: usize,
    /// To each rank (index = destination).
    to: Vec<Sender<Vec<u8>>>,
    /// From each rank (index = source).
    from: Vec<Receiver<Vec<u8>>>,
}

impl LocalTransport {
    /// The ends of a job of `size` ranks, in rank order.
    pub fn job(size: usize) -> Vec<LocalTransport> {
        // links[src][dst]
        let links: Vec<Vec<Link>> = (0..size).map(|_| (0..size).map(|_| unbounded()).collect()).collect();
        (0..size)
            .map(|rank| LocalTransport {
                rank,
                to: (0..size).map(|dst| links[rank][dst].0.clone()).collect(),
                from: (0..size).map(|src| links[src][rank].1.clone()).collect(),
            })
            .collect()
    }
}

impl Transport for LocalTransport {
    fn rank(&self) -> usize {
        self.rank
    }
    fn size(&self) -> usize {
        self.to.len()
    }
    fn send(&self, to: usize, bytes: &[u8]) {
        // A rank that has ended takes nothing more; the protocol never sends to one.
        let _ = self.to[to].send(bytes.to_vec());
    }
    fn try_receive(&self) -> Option<(usize, Vec<u8>)> {
        self.from.iter().enumerate().find_map(|(r, rx)| rx.try_recv().ok().map(|m| (r, m)))
    }
    fn receive_from(&self, from: usize) -> Vec<u8> {
        // Only tests run ranks as threads: a rank gone is a failed test.
        self.from[from].recv().unwrap_or_else(|_| panic!("rank {from} ended while rank {} waited for it", self.rank))
    }
    fn broadcast(&self, bytes: &mut [u8]) {
        if self.rank == 0 {
            (1..self.size()).for_each(|r| self.send(r, bytes));
        } else {
            let got = self.receive_from(0);
            bytes.copy_from_slice(&got);
        }
    }
}
