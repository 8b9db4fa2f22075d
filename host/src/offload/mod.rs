//! The offload runtime: a coprocessor process with the arena resident in
//! shared memory, driven with the semantics of the paper's `#pragma offload`.
//!
//! | paper | here |
//! |---|---|
//! | `mic_alloc_kg`: `in(kg_bin:length(n) alloc_if(1) free_if(0))` | [`Coprocessor::alloc_kg`]: copy the arena into a fresh segment once |
//! | `in(...)` of one part | [`Coprocessor::update`]: copy one section again |
//! | `mic_path_trace`: `nocopy(kg_bin alloc_if(0) free_if(0))`, `signal` | [`Coprocessor::path_trace`]: a tile against the resident arena, asynchronous |
//! | `wait` | [`Coprocessor::wait`] |
//! | `mic_free_kg`: `free_if(1)` | [`Coprocessor::free_kg`] |
//!
//! Segments are anonymous memfds ([`segment`]) handed to the child over the
//! control socket (`SCM_RIGHTS`): nothing is named in `/dev/shm`, nothing
//! outlives the two processes. The messages are the typed ones of
//! `phitrace-protocol`; `docs/offload-protocol.md` describes the protocol.
//! Tested against the real process in `tests/offload.rs` and `tests/faults.rs`.

mod link;
mod process;
mod segment;
mod watchdog;

pub use watchdog::Watchdog;

use memmap2::{MmapMut, MmapRaw};
use phitrace_protocol::{Channel, Command, Frame, Received, Reply};
use phitrace_shared::arena::{seal, section_table};
use phitrace_shared::film::PixelAccum;
use phitrace_shared::tile::Tile;
use phitrace_shared::SectionId;
use std::collections::HashMap;
use std::fs::File;
use std::os::fd::AsFd;
use std::path::PathBuf;
use std::process::Child;
use std::time::{Duration, Instant};
use thiserror::Error;
use watchdog::Liveness;

/// How to start a coprocessor.
#[derive(Clone, Debug)]
pub struct CoprocessorConfig {
    /// The `phitrace` executable (its hidden `coprocessor` subcommand is the device side).
    pub program: PathBuf,
    /// Logical CPUs the coprocessor's threads are pinned to; empty: not pinned.
    pub cores: Vec<usize>,
    /// Render threads (the paper's Xeon Phi runs 4 per core).
    pub threads: usize,
    /// Name used in messages, e.g. `mic0`.
    pub name: String,
    /// When the coprocessor counts as hung (`None`: never; it may then
    /// keep a waiting host waiting for as long as it stays stopped).
    pub watchdog: Option<Watchdog>,
}

impl Default for CoprocessorConfig {
    fn default() -> Self {
        CoprocessorConfig {
            program: std::env::current_exe().unwrap_or_else(|_| PathBuf::from("phitrace")),
            cores: Vec::new(),
            threads: 4,
            name: "mic0".into(),
            watchdog: Some(Watchdog::default()),
        }
    }
}

#[derive(Debug, Error)]
pub enum OffloadError {
    #[error("{name}: cannot start the coprocessor '{program}': {source}")]
    Spawn { name: String, program: String, source: std::io::Error },
    #[error("{name}: {what}")]
    Protocol { name: String, what: String },
    #[error("{name}: the coprocessor process died{during} ({status})")]
    Died { name: String, during: String, status: String },
    #[error("{name}: the coprocessor stopped answering{during}: {reason}; it was killed")]
    Hung { name: String, during: String, reason: String },
    #[error("{name}: the coprocessor refused {what}: {message}")]
    Refused { name: String, what: String, message: String },
    #[error("{name}: no arena is allocated (call alloc_kg first, or it was freed)")]
    NotAllocated { name: String },
    #[error("{name}: {pending} tiles are still in flight; wait for them before {what}")]
    Busy { name: String, pending: usize, what: &'static str },
    #[error("{name}: update of section {section}: {what}")]
    Update { name: String, section: SectionId, what: String },
    #[error("{name}: shared memory: {source}")]
    Memory { name: String, source: std::io::Error },
}

/// What the runtime copied and ran: the proof of alloc / nocopy semantics.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Counters {
    /// Bytes copied into coprocessor segments by `alloc_kg`.
    pub alloc_bytes: u64,
    /// Bytes copied by `update`.
    pub update_bytes: u64,
    /// Tiles run against the resident arena (no copy).
    pub tiles_no_copy: u64,
    /// Seconds spent copying (alloc and update).
    pub transfer_seconds: f64,
    /// Seconds the coprocessor spent rendering, as it reports.
    pub busy_seconds: f64,
}

/// An asynchronous tile in flight.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Ticket(u64);

struct Resident {
    arena: MmapMut,
    _arena_file: File,
    film: MmapRaw,
    _film_file: File,
    width: u32,
}

/// A running coprocessor process.
pub struct Coprocessor {
    name: String,
    child: Option<Child>,
    channel: Channel,
    resident: Option<Resident>,
    next_ticket: u64,
    /// Tiles in flight and the samples per pixel of each.
    in_flight: HashMap<u64, (Tile, u32)>,
    finished: HashMap<u64, Result<(), String>>,
    counters: Counters,
    /// Pixel samples of the tiles completed (with `counters.busy_seconds`,
    /// the rate the watchdog expects).
    completed_samples: u64,
    threads: usize,
    dead: Option<String>,
    watchdog: Option<Watchdog>,
    liveness: Liveness,
}

impl Coprocessor {
    /// Start the coprocessor process and wait until it is ready.
    pub fn spawn(config: &CoprocessorConfig) -> Result<Coprocessor, OffloadError> {
        let name = config.name.clone();
        let (child, channel) = process::start(config)?;
        // Reads wake every 100 ms to check that the child is still alive.
        channel
            .set_read_timeout(Some(Duration::from_millis(100)))
            .map_err(|source| OffloadError::Memory { name: name.clone(), source })?;
        let mut cop = Coprocessor {
            name,
            child: Some(child),
            channel,
            resident: None,
            next_ticket: 1,
            in_flight: HashMap::new(),
            finished: HashMap::new(),
            counters: Counters::default(),
            completed_samples: 0,
            threads: config.threads,
            dead: None,
            watchdog: config.watchdog,
            liveness: Liveness::new(Instant::now()),
        };
        match cop.recv_reply(Duration::from_secs(20), "starting")? {
            Reply::Hello { threads, .. } => cop.threads = threads as usize,
            Reply::Error { message, .. } => {
                return Err(OffloadError::Refused { name: cop.name.clone(), what: "to start".into(), message })
            }
            other => return Err(cop.protocol(format!("expected HELLO, got {other:?}"))),
        }
        Ok(cop)
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// The coprocessor's process id.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Whether an arena is resident (between `alloc_kg` and `free_kg`).
    pub fn is_allocated(&self) -> bool {
        self.resident.is_some()
    }

    /// Tiles submitted and not yet collected with [`wait`](Self::wait).
    pub fn pending(&self) -> usize {
        self.in_flight.len()
    }

    fn protocol(&self, what: String) -> OffloadError {
        OffloadError::Protocol { name: self.name.clone(), what }
    }

    /// Copy `arena` into a fresh shared segment and make it resident: the
    /// coprocessor validates it (checksum and every cross-reference) and
    /// answers with the checksum of its copy, which is returned. An arena
    /// already resident is freed first.
    pub fn alloc_kg(&mut self, arena: &[u8]) -> Result<u32, OffloadError> {
        self.check_idle("allocating")?;
        // An arena already resident is released on the coprocessor; its
        // segments are reused when the sizes match (their pages are already
        // faulted in, so the copy runs at memory speed).
        let previous = self.resident.take();
        if previous.is_some() {
            self.send(&Command::Free, &[], "freeing the previous arena")?;
            let reply = self.reply_to("freeing the previous arena")?;
            self.expect(reply, "FREE", |r| matches!(r, Reply::FreeOk).then_some(()))?;
        }
        let infos =
            section_table(arena).map_err(|e| self.protocol(format!("the arena to allocate is malformed: {e}")))?;
        let camera = infos[SectionId::Camera as usize];
        let cam: phitrace_shared::layout::KCamera = match arena.get(camera.offset..camera.offset + camera.len) {
            Some(b) if camera.count == 1 => bytemuck::pod_read_unaligned(b),
            _ => return Err(self.protocol("the arena to allocate has no camera".into())),
        };
        let film_bytes = cam.width as u64 * cam.height as u64 * std::mem::size_of::<PixelAccum>() as u64;
        let who = self.name.clone();
        let mem = |source| OffloadError::Memory { name: who.clone(), source };
        // Transfer time: mapping (the page faults of a fresh segment, taken
        // up front by `populate`) and the copy.
        let started = Instant::now();
        let (arena_file, mut map, film_file, film) = match previous {
            Some(p) if p.arena.len() == arena.len() && p.film.len() as u64 == film_bytes => {
                (p._arena_file, p.arena, p._film_file, p.film)
            }
            _ => {
                let (arena_file, map) = segment::arena(arena.len() as u64).map_err(mem)?;
                let (film_file, film) = segment::film(film_bytes).map_err(mem)?;
                (arena_file, map, film_file, film)
            }
        };
        // The coprocessor holds no mapping of a reused segment now (FREE_OK).
        map.copy_from_slice(arena);
        let seconds = started.elapsed().as_secs_f64();
        let crc = phitrace_shared::arena::stored_checksum(arena).unwrap_or(0);
        let alloc = Command::Alloc {
            arena_len: arena.len() as u64,
            checksum: crc,
            film_len: film_bytes,
            width: cam.width,
            height: cam.height,
        };
        self.send(&alloc, &[arena_file.as_fd(), film_file.as_fd()], "allocating the arena")?;
        let reply = self.reply_to("the arena")?;
        let checksum = self.expect(reply, "ALLOC", |r| match *r {
            Reply::AllocOk { checksum } => Some(checksum),
            _ => None,
        })?;
        self.counters.alloc_bytes += arena.len() as u64;
        self.counters.transfer_seconds += seconds;
        self.resident =
            Some(Resident { arena: map, _arena_file: arena_file, film, _film_file: film_file, width: cam.width });
        Ok(checksum)
    }

    /// Replace the bytes of one section of the resident arena (same length),
    /// copying only that section; the coprocessor validates the whole arena
    /// again and returns its new checksum.
    pub fn update(&mut self, section: SectionId, bytes: &[u8]) -> Result<u32, OffloadError> {
        self.check_idle("updating")?;
        let name = self.name.clone();
        let Some(res) = self.resident.as_mut() else {
            return Err(OffloadError::NotAllocated { name });
        };
        let infos = section_table(&res.arena).map_err(|e| OffloadError::Update {
            name: name.clone(),
            section,
            what: e.to_string(),
        })?;
        let info = infos[section as usize];
        if info.len != bytes.len() {
            return Err(OffloadError::Update {
                name,
                section,
                what: format!(
                    "{} bytes given for a section of {} bytes; a change of size needs alloc_kg",
                    bytes.len(),
                    info.len
                ),
            });
        }
        let started = Instant::now();
        res.arena[info.offset..info.offset + info.len].copy_from_slice(bytes);
        seal(&mut res.arena);
        let crc = phitrace_shared::arena::stored_checksum(&res.arena).unwrap_or(0);
        self.counters.transfer_seconds += started.elapsed().as_secs_f64();
        self.counters.update_bytes += bytes.len() as u64;
        self.send(&Command::Update { section, checksum: crc }, &[], "updating")?;
        let what = format!("the update of section {section}");
        let checksum = self.reply_to(&what).and_then(|reply| {
            self.expect(reply, &what, |r| match *r {
                Reply::UpdateOk { checksum } => Some(checksum),
                _ => None,
            })
        });
        match checksum {
            Ok(c) => Ok(c),
            Err(e) => {
                // The coprocessor dropped the arena it could not validate.
                self.resident = None;
                Err(e)
            }
        }
    }

    /// Submit samples `start..end` of `tile` and return at once (`signal`).
    pub fn path_trace(&mut self, tile: Tile, start: u32, end: u32) -> Result<Ticket, OffloadError> {
        self.check_alive()?;
        if self.resident.is_none() {
            return Err(OffloadError::NotAllocated { name: self.name.clone() });
        }
        if let Some((other, _)) = self.in_flight.values().find(|(t, _)| t.overlaps(&tile)) {
            return Err(self.protocol(format!("tile {tile:?} overlaps tile {other:?}, which is still in flight")));
        }
        let t = self.next_ticket;
        self.next_ticket += 1;
        self.send(&Command::Trace { ticket: t, tile, start, end }, &[], &format!("submitting tile {t}"))?;
        if self.in_flight.is_empty() {
            self.liveness.started_work(Instant::now());
        }
        self.in_flight.insert(t, (tile, end - start));
        self.counters.tiles_no_copy += 1;
        Ok(Ticket(t))
    }

    /// Wait for a tile and return its pixels (scanline order), read straight
    /// from the shared film segment.
    pub fn wait(&mut self, ticket: Ticket) -> Result<Vec<PixelAccum>, OffloadError> {
        let Some(&(tile, samples)) = self.in_flight.get(&ticket.0) else {
            return Err(self.protocol(format!("ticket {} is not in flight", ticket.0)));
        };
        while !self.finished.contains_key(&ticket.0) {
            self.check_alive()?;
            let during = format!(" tile {} ({}x{} at {}, {})", ticket.0, tile.w, tile.h, tile.x, tile.y);
            let reply = match self.recv_reply(Duration::from_secs(24 * 3600), &format!("rendering{during}")) {
                Ok(r) => r,
                Err(e) => {
                    self.in_flight.clear();
                    return Err(e);
                }
            };
            match reply {
                Reply::TraceDone { ticket, busy_nanos } => self.complete(ticket, Ok(busy_nanos)),
                Reply::Error { ticket, message, .. } if ticket != 0 => self.complete(ticket, Err(message)),
                other => {
                    return Err(self.protocol(format!("unexpected reply {other:?} while waiting for tile {}", ticket.0)))
                }
            }
        }
        self.in_flight.remove(&ticket.0);
        if let Err(message) = self.finished.remove(&ticket.0).unwrap() {
            return Err(OffloadError::Refused { name: self.name.clone(), what: format!("tile {}", ticket.0), message });
        }
        let res = self.resident.as_ref().ok_or_else(|| OffloadError::NotAllocated { name: self.name.clone() })?;
        let mut out = Vec::with_capacity(tile.pixels() as usize);
        let base = res.film.as_ptr() as *const PixelAccum;
        for row in tile.y..tile.y + tile.h {
            let start = row as usize * res.width as usize + tile.x as usize;
            // SAFETY: the tile was accepted by the coprocessor, so it lies in
            // the width x height film the segment holds, and the segment is
            // sealed against shrinking, so every page of the mapping stays
            // backed; the coprocessor wrote these pixels before sending
            // TRACE_DONE, which we have received, and writes no pixel of this
            // tile again (no other tile in flight overlaps it). Any bit
            // pattern is a valid `PixelAccum`.
            out.extend_from_slice(unsafe { std::slice::from_raw_parts(base.add(start), tile.w as usize) });
        }
        // A coprocessor writes each pixel of a tile once, with exactly the
        // tile's samples (adaptive sampling: at least one and at most those);
        // anything else means the film was overwritten.
        let samples = samples as u64;
        let wrong = |p: &PixelAccum| match adaptive(&res.arena) {
            true => p.samples == 0 || p.samples > samples,
            false => p.samples != samples,
        };
        if let Some(i) = out.iter().position(wrong) {
            let (x, y) = (tile.x + i as u32 % tile.w, tile.y + i as u32 / tile.w);
            let expected = if adaptive(&res.arena) { format!("1 to {samples}") } else { samples.to_string() };
            let message = format!(
                "tile {}: pixel ({x}, {y}) holds {} samples instead of {expected}: the film segment was overwritten",
                ticket.0, out[i].samples
            );
            self.dead = Some(message.clone());
            return Err(self.protocol(message));
        }
        Ok(out)
    }

    /// Release the arena and film segments on both sides (`free_if(1)`).
    pub fn free_kg(&mut self) -> Result<(), OffloadError> {
        self.check_idle("freeing")?;
        if self.resident.is_none() {
            return Err(OffloadError::NotAllocated { name: self.name.clone() });
        }
        self.send(&Command::Free, &[], "freeing")?;
        let reply = self.reply_to("freeing")?;
        self.expect(reply, "FREE", |r| matches!(r, Reply::FreeOk).then_some(()))?;
        self.resident = None;
        Ok(())
    }

    /// One empty round trip (for latency measurements).
    pub fn ping(&mut self) -> Result<(), OffloadError> {
        self.check_alive()?;
        self.send(&Command::Ping, &[], "pinging")?;
        let reply = self.reply_to("pinging")?;
        self.expect(reply, "PING", |r| matches!(r, Reply::Pong).then_some(()))
    }

    /// Send an arbitrary frame and return the reply as received: for tests
    /// of how the coprocessor treats malformed commands.
    #[doc(hidden)]
    pub fn raw_command(&mut self, frame: &Frame) -> Result<Received, OffloadError> {
        self.send_frame(frame, &[], "sending a raw command")?;
        self.recv_message(Duration::from_secs(60), "waiting for a raw reply")
    }
}

impl Drop for Coprocessor {
    /// Stop the process on every path: ask it to exit, then kill it if it
    /// does not, and always reap it.
    fn drop(&mut self) {
        let Some(mut child) = self.child.take() else { return };
        self.resident = None;
        let _ = self.channel.send_command(&Command::Shutdown, &[]);
        process::reap(&mut child, Duration::from_secs(2));
    }
}

/// Whether the render of `arena` samples adaptively (its integrator's
/// threshold is positive).
fn adaptive(arena: &[u8]) -> bool {
    let Ok(infos) = section_table(arena) else { return false };
    let info = infos[SectionId::Integrator as usize];
    match arena.get(info.offset..info.offset + info.len) {
        Some(b) if info.count == 1 => {
            bytemuck::pod_read_unaligned::<phitrace_shared::layout::KIntegrator>(b).adaptive_threshold > 0.0
        }
        _ => false,
    }
}
