//! One frame rendered by every rank of an MPI job (`--features mpi`;
//! docs/cluster.md describes the protocol).
//!
//! Rank 0 owns the frame: it imports the scene, builds the arena once and
//! broadcasts its bytes; every rank checks the checksum and decodes the
//! arena in full before rendering. Rank 0 then keeps the frame's queue of
//! work units (the same units and tail split as on one machine, planned for
//! the controllers of every rank) and serves other ranks from it while its
//! own devices render ([`owner`]). A worker rank renders with its own
//! device spec (host threads and coprocessors, as on one machine) the units
//! it is assigned, asking for more before it runs dry, and sends each
//! finished unit's pixels back ([`worker`]). Pixels are fixed-point sums,
//! so the image is the same bits whoever rendered what.
//!
//! The ranks talk through a [`Transport`]: MPI in a real job ([`mpi`],
//! behind the feature), or threads of one process ([`local`]) for the tests
//! of the protocol, which need no MPI.

pub mod device_map;
pub mod local;
#[cfg(feature = "mpi")]
pub mod mpi;
mod owner;
pub mod wire;
mod worker;

use crate::render::{frame_units, local_controllers, RenderError, RenderOptions, Rendered};
use crate::session::Session;
use crate::summary::RankSummary;
use device_map::DeviceMap;
use phitrace_shared::arena::{checksum, decode, view_validated, FORMAT_VERSION};
use phitrace_shared::ArenaBuf;
use thiserror::Error;
use wire::{Hello, Msg, WireError};

/// How ranks exchange messages. Every call is made from one thread.
pub trait Transport {
    fn rank(&self) -> usize;
    fn size(&self) -> usize;
    /// Send `bytes` to rank `to`; messages between two ranks arrive in order.
    fn send(&self, to: usize, bytes: &[u8]);
    /// A message that has arrived from any rank, with its sender, if there is one.
    fn try_receive(&self) -> Option<(usize, Vec<u8>)>;
    /// The next message from rank `from`, waiting for it.
    fn receive_from(&self, from: usize) -> Vec<u8>;
    /// Rank 0's `bytes` into every rank's `bytes` (of the same length).
    fn broadcast(&self, bytes: &mut [u8]);
}

#[derive(Debug, Error)]
pub enum ClusterError {
    /// The job cannot go on; rank 0 says why (to every rank).
    #[error("{0}")]
    Job(String),
    /// Rank 0 ended the job (a worker's view; rank 0 says why).
    #[error("rank 0 ended the job: {0}")]
    Ended(String),
    /// This rank cannot go on, and the others do not know: the job must be aborted.
    #[error("{0}")]
    Local(String),
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error("a message from rank {rank}: {source}")]
    Wire { rank: usize, source: WireError },
    #[error("rank {rank} sent {what} where it should not")]
    Unexpected { rank: usize, what: &'static str },
}

impl ClusterError {
    /// Whether rank 0 reports this error for the job, so that a worker need
    /// not repeat it.
    pub fn told_by_rank_0(&self) -> bool {
        matches!(self, ClusterError::Ended(_))
    }

    /// Whether the other ranks may still be waiting for this one: the job
    /// must then be aborted, not ended.
    pub fn needs_abort(&self) -> bool {
        matches!(self, ClusterError::Local(_) | ClusterError::Wire { .. } | ClusterError::Unexpected { .. })
    }
}

/// A rank of the job, after every rank said hello and rank 0 found them
/// able to render together.
pub struct Cluster<'t, T: Transport> {
    t: &'t T,
    /// Every rank's hello, in rank order (rank 0 only; others hold their own).
    hellos: Vec<Hello>,
}

/// How many ranks an MPI launcher started this process among, from its
/// environment (Open MPI, MPICH and PMIx set these); `None` outside a launcher.
pub fn launcher_size() -> Option<u32> {
    ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE"].iter().find_map(|v| std::env::var(v).ok()?.trim().parse().ok())
}

/// A checksum of the running executable, so that ranks can tell they run the same build.
pub fn binary_checksum() -> Result<u32, String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot find the running executable: {e}"))?;
    let bytes = std::fs::read(&exe).map_err(|e| format!("cannot read '{}': {e}", exe.display()))?;
    Ok(crc32fast::hash(&bytes))
}

/// This rank's hello: its host, binary and arena format, and the options it
/// renders with (its device spec and controllers), or why it cannot render.
pub fn hello(host: &str, binary: u32, ready: Result<&RenderOptions, String>) -> Hello {
    let planned = ready.and_then(|opts| {
        let plans = local_controllers(opts).map_err(|e| format!("--device {}: {e}", opts.device))?;
        Ok((opts.device.to_string(), plans.into_iter().map(|p| p.name).collect()))
    });
    let (device, controllers) = match planned {
        Ok((spec, names)) => (Ok(spec), names),
        Err(e) => (Err(e), Vec::new()),
    };
    Hello { host: host.to_string(), binary, format_version: FORMAT_VERSION, device, controllers }
}

impl<'t, T: Transport> Cluster<'t, T> {
    /// Say hello: rank 0 collects every rank's and checks that they run the
    /// same binary and arena format, that each has a valid device spec, and
    /// that `--device-map` names only ranks and hosts of the job.
    pub fn join(t: &'t T, mine: Hello, map: Option<&DeviceMap>) -> Result<Cluster<'t, T>, ClusterError> {
        if t.rank() != 0 {
            t.send(0, &Msg::Hello(mine.clone()).encode());
            expect_verdict(t)?;
            return Ok(Cluster { t, hellos: vec![mine] });
        }
        let mut hellos = vec![mine];
        for r in 1..t.size() {
            match receive(t, r)? {
                Msg::Hello(h) => hellos.push(h),
                _ => return Err(ClusterError::Unexpected { rank: r, what: "another message than its hello" }),
            }
        }
        let verdict = check_hellos(&hellos, map);
        broadcast_verdict(t, &verdict);
        verdict.map_err(ClusterError::Job)?;
        Ok(Cluster { t, hellos })
    }

    pub fn rank(&self) -> usize {
        self.t.rank()
    }

    /// Every rank's controllers, named with their rank and host, in the
    /// order the summary and the progress display list them (rank 0 only).
    pub fn device_names(&self) -> Vec<String> {
        let mut names = Vec::new();
        for (r, h) in self.hellos.iter().enumerate() {
            names.extend(h.controllers.iter().map(|c| format!("rank {r} ({}): {c}", h.host)));
        }
        names
    }

    /// Render the frame: rank 0 shares the arena of `session` (its own, and
    /// only it has one), every rank renders with `opts` (its own device
    /// spec), and rank 0 returns the finished frame and each rank's
    /// figures; other ranks return `None`.
    pub fn render(
        &self,
        opts: &RenderOptions,
        session: Option<&Session>,
        progress: &crate::render::Progress,
    ) -> Result<Option<(Rendered, Vec<RankSummary>)>, ClusterError> {
        let t = self.t;
        if t.rank() != 0 {
            return self.work(opts, progress).map(|()| None);
        }
        let session = session.ok_or_else(|| ClusterError::Local("rank 0 has no scene to render".into()))?;
        share_arena(t, session.arena())?;
        let kg = session.view();
        let slots: usize = self.hellos.iter().map(|h| h.controllers.len()).sum();
        let planned = local_controllers(opts).and_then(|plans| Ok((plans, frame_units(&kg, opts, slots)?)));
        let planned = planned.map_err(|e| e.to_string()).and_then(|(plans, units)| {
            if units.len() < t.size() {
                return Err(format!(
                    "{} ranks for a frame of {} work units: use at most {} ranks, or smaller tiles",
                    t.size(),
                    units.len(),
                    units.len()
                ));
            }
            Ok((plans, units))
        });
        broadcast_verdict(t, &planned.as_ref().map(drop).map_err(Clone::clone));
        let (plans, units) = planned.map_err(ClusterError::Job)?;
        let msg = Msg::Units(units.clone()).encode();
        (1..t.size()).for_each(|r| t.send(r, &msg));
        let (rendered, ranks) = owner::render(t, &self.hellos, &kg, session.arena(), opts, plans, units, progress)?;
        Ok(Some((rendered, ranks)))
    }

    /// A worker's part: receive and check the arena and the units, then
    /// render what rank 0 assigns.
    fn work(&self, opts: &RenderOptions, progress: &crate::render::Progress) -> Result<(), ClusterError> {
        let t = self.t;
        let arena = receive_arena(t)?;
        let kg = view_validated(arena.as_bytes()).map_err(|e| ClusterError::Local(e.to_string()))?;
        expect_verdict(t)?;
        let units = match receive(t, 0)? {
            Msg::Units(units) => units,
            _ => return Err(ClusterError::Unexpected { rank: 0, what: "another message than the units" }),
        };
        let plans = local_controllers(opts).map_err(|e| ClusterError::Local(e.to_string()))?;
        worker::render(t, &kg, arena.as_bytes(), opts, plans, units, progress)
    }
}

fn check_hellos(hellos: &[Hello], map: Option<&DeviceMap>) -> Result<(), String> {
    let first = &hellos[0];
    for (r, h) in hellos.iter().enumerate().skip(1) {
        if h.binary != first.binary {
            return Err(format!(
                "rank {r} ({}) runs another phitrace binary than rank 0 ({}): checksums {:08x} and {:08x}; install the same build on every node",
                h.host, first.host, h.binary, first.binary
            ));
        }
        if h.format_version != first.format_version {
            return Err(format!(
                "rank {r} ({}) reads arena format {}, rank 0 ({}) writes format {}",
                h.host, h.format_version, first.host, first.format_version
            ));
        }
    }
    for (r, h) in hellos.iter().enumerate() {
        if let Err(e) = &h.device {
            return Err(format!("rank {r} ({}): {e}", h.host));
        }
    }
    if let Some(map) = map {
        map.check_against(&hellos.iter().map(|h| h.host.clone()).collect::<Vec<_>>())?;
    }
    Ok(())
}

fn receive<T: Transport>(t: &T, from: usize) -> Result<Msg, ClusterError> {
    Msg::decode(&t.receive_from(from)).map_err(|source| ClusterError::Wire { rank: from, source })
}

/// Rank 0: tell every other rank how a step went.
fn broadcast_verdict<T: Transport>(t: &T, verdict: &Result<(), String>) {
    let msg = Msg::Verdict(verdict.clone()).encode();
    (1..t.size()).for_each(|r| t.send(r, &msg));
}

/// A worker: wait for rank 0's verdict on a step.
fn expect_verdict<T: Transport>(t: &T) -> Result<(), ClusterError> {
    match receive(t, 0)? {
        Msg::Verdict(v) => v.map_err(ClusterError::Ended),
        _ => Err(ClusterError::Unexpected { rank: 0, what: "another message than a verdict" }),
    }
}

/// The arena is broadcast in pieces of at most this many bytes: MPI counts
/// are 32-bit, and rank 0 copies one piece at a time into a buffer of this size.
pub const BROADCAST_CHUNK: usize = 64 << 20;

/// Rank 0: broadcast the arena (its length and checksum first), then
/// collect every rank's word on its copy.
fn share_arena<T: Transport>(t: &T, arena: &[u8]) -> Result<(), ClusterError> {
    let mut header = [0u8; 12];
    header[..8].copy_from_slice(&(arena.len() as u64).to_le_bytes());
    header[8..].copy_from_slice(&checksum(arena).to_le_bytes());
    t.broadcast(&mut header);
    let mut chunk = vec![0u8; BROADCAST_CHUNK.min(arena.len())];
    for piece in arena.chunks(BROADCAST_CHUNK) {
        chunk[..piece.len()].copy_from_slice(piece);
        t.broadcast(&mut chunk[..piece.len()]);
    }
    let mut verdict = Ok(());
    for r in 1..t.size() {
        match receive(t, r)? {
            Msg::Status(Err(e)) if verdict.is_ok() => verdict = Err(format!("rank {r}: {e}")),
            Msg::Status(_) => {}
            _ => return Err(ClusterError::Unexpected { rank: r, what: "another message than its arena check" }),
        }
    }
    broadcast_verdict(t, &verdict);
    verdict.map_err(ClusterError::Job)
}

/// A worker: receive the arena, check it (length, checksum, a full decode)
/// and tell rank 0 how that went.
fn receive_arena<T: Transport>(t: &T) -> Result<ArenaBuf, ClusterError> {
    let mut header = [0u8; 12];
    t.broadcast(&mut header);
    let len = u64::from_le_bytes(header[..8].try_into().expect("eight bytes"));
    let sent = u32::from_le_bytes(header[8..].try_into().expect("four bytes"));
    let mut arena = usize::try_from(len)
        .ok()
        .and_then(ArenaBuf::try_zeroed)
        .ok_or_else(|| ClusterError::Local(format!("cannot allocate the {len}-byte arena rank 0 sends")))?;
    for piece in arena.as_bytes_mut().chunks_mut(BROADCAST_CHUNK) {
        t.broadcast(piece);
    }
    let got = checksum(arena.as_bytes());
    let status = if got != sent {
        Err(format!("its copy of the arena has checksum {got:08x}, rank 0 sent {sent:08x}"))
    } else {
        decode(arena.as_bytes()).map(drop).map_err(|e| format!("its copy of the arena does not decode: {e}"))
    };
    t.send(0, &Msg::Status(status).encode());
    expect_verdict(t)?;
    Ok(arena)
}
