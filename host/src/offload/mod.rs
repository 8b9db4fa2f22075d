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

mod segment;
mod watchdog;

pub use watchdog::Watchdog;

use memmap2::{MmapMut, MmapRaw};
use phitrace_protocol::{kind, Channel, Command, Frame, Received, Reply, RUN_PIXELS};
use phitrace_shared::arena::{seal, section_table};
use phitrace_shared::film::PixelAccum;
use phitrace_shared::tile::Tile;
use phitrace_shared::SectionId;
use std::collections::HashMap;
use std::fs::File;
use std::os::fd::AsFd;
use std::path::PathBuf;
use std::process::{Child, Stdio};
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
#[derive(Clone, Copy, Debug, Default, PartialEq)]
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
        let (channel, theirs) =
            Channel::pair().map_err(|source| OffloadError::Memory { name: name.clone(), source })?;
        let cores: Vec<String> = config.cores.iter().map(|c| c.to_string()).collect();
        let mut cmd = std::process::Command::new(&config.program);
        cmd.arg("coprocessor").arg("--threads").arg(config.threads.max(1).to_string());
        if !cores.is_empty() {
            cmd.arg("--cores").arg(cores.join(","));
        }
        // The child's end of the control socket is its standard input; it
        // inherits no other descriptor of this process.
        cmd.stdin(Stdio::from(theirs)).stdout(Stdio::null()).stderr(Stdio::inherit());
        // A terminal's Ctrl-C goes to the whole process group; the host
        // decides when its coprocessors end, so they ignore it.
        // SAFETY: the closure runs in the forked child before exec and only
        // makes raw system calls (close_range, getrlimit, fcntl, signal),
        // which are async-signal-safe; it allocates nothing and touches no
        // lock.
        unsafe {
            std::os::unix::process::CommandExt::pre_exec(&mut cmd, || {
                close_on_exec_from(3);
                libc::signal(libc::SIGINT, libc::SIG_IGN);
                Ok(())
            });
        }
        let child = cmd.spawn().map_err(|source| OffloadError::Spawn {
            name: name.clone(),
            program: config.program.display().to_string(),
            source,
        })?;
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

    /// The coprocessor counts as hung: kill it, reap it, and say why.
    fn hung(&mut self, during: String, reason: String) -> OffloadError {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.resident = None;
        self.in_flight.clear();
        self.dead = Some(format!("hung: {reason}"));
        OffloadError::Hung { name: self.name.clone(), during, reason }
    }

    /// The expected time of one run of pixels on one of the coprocessor's
    /// threads, at the rate its completed tiles showed (`None` before any).
    fn expected_run(&self) -> Option<Duration> {
        let busy = self.counters.busy_seconds;
        if self.completed_samples == 0 || busy <= 0.0 {
            return None;
        }
        let per_thread = self.completed_samples as f64 / busy / self.threads.max(1) as f64;
        let spp = self.in_flight.values().map(|&(_, n)| n).max().unwrap_or(0);
        Some(Duration::from_secs_f64(RUN_PIXELS as f64 * spp as f64 / per_thread))
    }

    /// Note that the child has gone, reap it, and describe how it ended.
    fn died(&mut self, during: String) -> OffloadError {
        let status = match self.child.as_mut() {
            Some(c) => {
                // It may take a moment between the socket closing and the exit.
                let deadline = Instant::now() + Duration::from_secs(2);
                loop {
                    match c.try_wait() {
                        Ok(Some(s)) => break s.to_string(),
                        Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
                        Ok(None) => {
                            let _ = c.kill();
                            break c.wait().map(|s| s.to_string()).unwrap_or_else(|e| e.to_string());
                        }
                        Err(e) => break e.to_string(),
                    }
                }
            }
            None => "already reaped".into(),
        };
        self.child = None;
        self.resident = None;
        self.dead = Some(status.clone());
        OffloadError::Died { name: self.name.clone(), during, status }
    }

    /// Alive and with nothing in flight: what the arena calls need, since
    /// tiles in flight read the arena they would replace.
    fn check_idle(&self, what: &'static str) -> Result<(), OffloadError> {
        self.check_alive()?;
        if !self.in_flight.is_empty() {
            return Err(OffloadError::Busy { name: self.name.clone(), pending: self.in_flight.len(), what });
        }
        Ok(())
    }

    fn check_alive(&self) -> Result<(), OffloadError> {
        match &self.dead {
            Some(status) => {
                Err(OffloadError::Died { name: self.name.clone(), during: String::new(), status: status.clone() })
            }
            None => Ok(()),
        }
    }

    /// The next reply, noticing within the channel's read timeout that the
    /// child died.
    fn recv_reply(&mut self, limit: Duration, during: &str) -> Result<Reply, OffloadError> {
        let received = self.recv_message(limit, during)?;
        received.reply().map_err(|e| self.protocol(format!("while {during}: {e}")))
    }

    /// The next message as received; heartbeats are taken in here, and the
    /// watchdog is asked between messages.
    fn recv_message(&mut self, limit: Duration, during: &str) -> Result<Received, OffloadError> {
        let deadline = Instant::now() + limit;
        loop {
            match self.channel.recv() {
                Ok(Some(m)) if m.frame.kind == kind::HEARTBEAT => {
                    if let Ok(Reply::Heartbeat { pixels }) = m.reply() {
                        self.liveness.heartbeat(pixels, Instant::now());
                    }
                }
                Ok(Some(m)) => {
                    self.liveness.heard(Instant::now());
                    return Ok(m);
                }
                Ok(None) => return Err(self.died(format!(" while {during}"))),
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                    if let Some(Ok(Some(_))) = self.child.as_mut().map(Child::try_wait) {
                        return Err(self.died(format!(" while {during}")));
                    }
                    if let Some(dog) = self.watchdog {
                        let busy = !self.in_flight.is_empty();
                        if let Some(reason) = self.liveness.hung(Instant::now(), &dog, busy, self.expected_run()) {
                            return Err(self.hung(format!(" while {during}"), reason));
                        }
                    }
                    if Instant::now() > deadline {
                        return Err(
                            self.protocol(format!("no answer after {:.0} s while {during}", limit.as_secs_f64()))
                        );
                    }
                }
                // A peer that dies with our messages unread resets the connection.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => {
                    return Err(self.died(format!(" while {during}")));
                }
                Err(e) => return Err(self.protocol(format!("reading from the coprocessor: {e}"))),
            }
        }
    }

    fn send(
        &mut self,
        command: &Command,
        fds: &[std::os::fd::BorrowedFd<'_>],
        during: &str,
    ) -> Result<(), OffloadError> {
        self.send_frame(&command.encode(), fds, during)
    }

    fn send_frame(
        &mut self,
        frame: &Frame,
        fds: &[std::os::fd::BorrowedFd<'_>],
        during: &str,
    ) -> Result<(), OffloadError> {
        match self.channel.send_frame(frame, &[], fds) {
            Ok(()) => Ok(()),
            Err(e)
                if e.kind() == std::io::ErrorKind::BrokenPipe
                    || e.raw_os_error() == Some(rustix::io::Errno::CONNRESET.raw_os_error()) =>
            {
                Err(self.died(format!(" while {during}")))
            }
            Err(e) => Err(self.protocol(format!("sending to the coprocessor: {e}"))),
        }
    }

    /// Wait for the reply to a synchronous command, collecting tile
    /// completions that arrive first; an `ERROR` not about a tile is the
    /// command's refusal.
    fn reply_to(&mut self, what: &str) -> Result<Reply, OffloadError> {
        loop {
            match self.recv_reply(Duration::from_secs(600), what)? {
                Reply::TraceDone { ticket, busy_nanos } => self.complete(ticket, Ok(busy_nanos)),
                Reply::Error { ticket, message, .. } if ticket != 0 => self.complete(ticket, Err(message)),
                Reply::Error { message, .. } => {
                    return Err(OffloadError::Refused { name: self.name.clone(), what: what.into(), message })
                }
                reply => return Ok(reply),
            }
        }
    }

    /// Note how tile `ticket` ended: its busy nanoseconds, or why it failed.
    fn complete(&mut self, ticket: u64, outcome: Result<u64, String>) {
        if let Ok(nanos) = outcome {
            self.counters.busy_seconds += nanos as f64 * 1e-9;
            if let Some(&(tile, samples)) = self.in_flight.get(&ticket) {
                self.completed_samples += tile.pixels() * samples as u64;
            }
        }
        self.finished.insert(ticket, outcome.map(|_| ()));
    }

    /// The reply `what` expects, or a protocol error naming what came instead.
    fn expect<T>(&self, reply: Reply, what: &str, pick: impl FnOnce(&Reply) -> Option<T>) -> Result<T, OffloadError> {
        pick(&reply).ok_or_else(|| self.protocol(format!("unexpected reply {reply:?} to {what}")))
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
        // tile's samples; anything else means the film was overwritten.
        if let Some(i) = out.iter().position(|p| p.samples != samples as u64) {
            let (x, y) = (tile.x + i as u32 % tile.w, tile.y + i as u32 / tile.w);
            let message = format!(
                "tile {}: pixel ({x}, {y}) holds {} samples instead of {samples}: the film segment was overwritten",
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
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            match child.try_wait() {
                Ok(Some(_)) => return,
                Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(2)),
                _ => break,
            }
        }
        let _ = child.kill();
        let _ = child.wait();
    }
}

/// Mark every descriptor from `first` on close-on-exec, so that a child
/// starts with its standard streams only. Called between fork and exec:
/// raw system calls only (async-signal-safe), no allocation.
fn close_on_exec_from(first: u32) {
    // SAFETY: close_range takes plain integers; with CLOSE_RANGE_CLOEXEC it
    // only sets a flag on descriptors that exist.
    let done = unsafe { libc::syscall(libc::SYS_close_range, first, u32::MAX, libc::CLOSE_RANGE_CLOEXEC) } == 0;
    if done {
        return;
    }
    // Kernels before 5.11: every descriptor below the limit, one by one.
    let mut limit = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes the struct it is given.
    let max = if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } == 0 {
        limit.rlim_cur.min(1 << 20) as i32
    } else {
        1024
    };
    for fd in first as i32..max {
        // SAFETY: F_SETFD on a descriptor that may not exist fails with
        // EBADF and changes nothing.
        unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) };
    }
}
