//! The [`Transport`] of a real job: MPI (Open MPI through the `mpi`
//! crate). Every call is made from the thread that initialized MPI
//! (`MPI_THREAD_FUNNELED`); the renderer's threads never call MPI. Waits
//! poll with short sleeps instead of spinning inside MPI, so that a rank
//! waiting for rank 0 leaves its cores to the renderer.

use super::{launcher_size, Transport};
use mpi::environment::Universe;
use mpi::point_to_point::{Destination, MatchedReceiveVec, Source};
use mpi::topology::{Communicator, SimpleCommunicator};
use mpi::traits::Root;
use mpi::Threading;
use std::time::Duration;

/// Every message of the protocol carries this tag.
const TAG: i32 = 7;

/// This process's rank in `MPI_COMM_WORLD`.
pub struct MpiTransport {
    world: SimpleCommunicator,
    // Dropped last: finalizes MPI.
    _universe: Universe,
}

impl MpiTransport {
    /// Initialize MPI if this process was started by a launcher with other
    /// ranks; `None` when it runs alone (no launcher, or `-np 1`).
    pub fn init() -> Result<Option<MpiTransport>, String> {
        let launched = launcher_size();
        if launched.is_none_or(|n| n <= 1) {
            return Ok(None);
        }
        let (universe, _) = mpi::initialize_with_threading(Threading::Funneled)
            .ok_or_else(|| "MPI was initialized twice".to_string())?;
        let world = universe.world();
        if world.size() == 1 {
            return Err(format!(
                "the launcher started {} ranks but this MPI library sees only 1: phitrace was built against another MPI than the one of this mpirun",
                launched.unwrap_or(0)
            ));
        }
        // A panicking rank would leave the others waiting for it forever.
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            previous(info);
            SimpleCommunicator::world().abort(101);
        }));
        Ok(Some(MpiTransport { world, _universe: universe }))
    }

    /// The node's name, as MPI reports it.
    pub fn host(&self) -> String {
        mpi::environment::processor_name().unwrap_or_else(|_| "unknown".into()).trim_end_matches('\0').to_string()
    }

    /// End the whole job at once (this rank failed where others wait for it).
    pub fn abort(&self, code: i32) -> ! {
        self.world.abort(code)
    }

    /// Wait for every rank (before MPI is finalized).
    pub fn barrier(&self) {
        mpi::collective::CommunicatorCollectives::barrier(&self.world);
    }
}

impl Transport for MpiTransport {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }
    fn size(&self) -> usize {
        self.world.size() as usize
    }
    fn send(&self, to: usize, bytes: &[u8]) {
        self.world.process_at_rank(to as i32).send_with_tag(bytes, TAG);
    }
    fn try_receive(&self) -> Option<(usize, Vec<u8>)> {
        let probed = self.world.any_process().immediate_matched_probe_with_tag(TAG)?;
        let (bytes, status) = probed.matched_receive_vec::<u8>();
        Some((status.source_rank() as usize, bytes))
    }
    fn receive_from(&self, from: usize) -> Vec<u8> {
        let source = self.world.process_at_rank(from as i32);
        let mut pause = Duration::from_micros(50);
        loop {
            if let Some(probed) = source.immediate_matched_probe_with_tag(TAG) {
                return probed.matched_receive_vec::<u8>().0;
            }
            std::thread::sleep(pause);
            pause = (pause * 2).min(Duration::from_millis(5));
        }
    }
    fn broadcast(&self, bytes: &mut [u8]) {
        self.world.process_at_rank(0).broadcast_into(bytes);
    }
}
