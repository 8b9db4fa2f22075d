//! The coprocessor process: attach to the arena the host hands over, keep it
//! resident, and render tiles against it with many threads, each taking
//! runs of eight pixels of a row from an atomic counter (`schedule(dynamic,
//! 8)`, a run ending with its row), so that the kernel's lanes stay full.
//!
//! The loop is single-threaded over commands; a tile is rendered by the
//! whole pool (this thread included) before the next command is read, so
//! commands complete in order.

use memmap2::{Mmap, MmapOptions, MmapRaw};
use phitrace_protocol::{Channel, Command, Received, Reply, HEARTBEAT_INTERVAL, MAX_THREADS, RUN_PIXELS};
use phitrace_shared::arena::{checksum, decode, view_validated};
use phitrace_shared::film::PixelAccum;
use phitrace_shared::kernel::path_trace_row;
use phitrace_shared::tile::Tile;
use std::fs::File;
use std::os::fd::OwnedFd;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;

/// How the coprocessor is set up by its host.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Logical CPUs to pin the render threads to (round robin); empty: no pinning.
    pub cores: Vec<usize>,
    /// Render threads, this thread included.
    pub threads: usize,
    /// A misbehaviour to show, for the host's fault tests; `None` in use.
    pub fault: Option<Fault>,
}

/// The ways a coprocessor can be told to misbehave, so that the tests can
/// check how the host copes with a faulty device it cannot otherwise make.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// Report every tile done with one pixel's sample count off by one, as
    /// a coprocessor that scribbles over its film would.
    CorruptFilm,
}

/// The arena as this process sees it: a read-only mapping of the host's segment.
struct Resident {
    map: Mmap,
    _file: File,
}

/// The film segment: the host reads the pixels of a tile after its `TRACE_DONE`.
struct FilmSegment {
    map: MmapRaw,
    width: u32,
    height: u32,
}

/// Pixels a thread takes at once (a run of a tile row).
const RUN: usize = RUN_PIXELS;

/// One tile being rendered by the pool: samples `start..end` of `tile`.
struct Job {
    arena: Arc<Resident>,
    film: Arc<FilmSegment>,
    tile: Tile,
    start: u32,
    end: u32,
    next: AtomicUsize,
    /// Pixels written so far; the tile is done when all are.
    written: AtomicUsize,
    done: Mutex<bool>,
    all_written: Condvar,
}

impl Job {
    /// Take runs of pixels until none are left, writing each into the film
    /// segment and counting them in `finished` (what heartbeats report).
    fn work(&self, finished: &AtomicU64) {
        let Ok(kg) = view_validated(&self.arena.map) else { return };
        let c = self.tile;
        let (w, n) = (c.w as usize, c.w as usize * c.h as usize);
        let runs_per_row = w.div_ceil(RUN);
        let base = self.film.map.as_mut_ptr() as *mut PixelAccum;
        loop {
            let i = self.next.fetch_add(1, Ordering::Relaxed);
            if i >= runs_per_row * c.h as usize {
                break;
            }
            let (col, row) = ((i % runs_per_row) * RUN, i / runs_per_row);
            let len = RUN.min(w - col);
            let (x, y) = (c.x + col as u32, c.y + row as u32);
            let mut accs = [PixelAccum::default(); RUN];
            path_trace_row(&kg, x, y, self.start, self.end, &mut accs[..len]);
            let index = y as usize * self.film.width as usize + x as usize;
            for (k, acc) in accs[..len].iter().enumerate() {
                // SAFETY: the tile lies inside the film's width x height
                // (checked before the job was posted), the run inside the
                // tile's row, and the segment holds exactly width * height
                // pixels (checked at ALLOC), so the write is in bounds and
                // aligned (the mapping is page-aligned, pixels are 32 bytes).
                // Each run is taken by exactly one thread through the atomic
                // counter, and the host reads this tile only after
                // TRACE_DONE, which is sent after every thread has finished.
                unsafe { base.add(index + k).write(*acc) };
            }
            finished.fetch_add(len as u64, Ordering::Relaxed);
            // Release: the writes above are visible to whoever sees the count.
            if self.written.fetch_add(len, Ordering::AcqRel) + len == n {
                *self.done.lock().unwrap() = true;
                self.all_written.notify_all();
            }
        }
    }

    /// Block until every pixel of the tile has been written.
    fn wait_written(&self) {
        let n = self.tile.pixels() as usize;
        if self.written.load(Ordering::Acquire) == n {
            return;
        }
        let mut done = self.done.lock().unwrap();
        while !*done {
            done = self.all_written.wait(done).unwrap();
        }
    }
}

/// What the pool's threads watch: the job of the latest tile and whether
/// to exit.
#[derive(Default)]
struct Slot {
    /// Counts the jobs posted; a thread works on each generation once.
    generation: u64,
    /// The tile being rendered; `None` once it is complete.
    job: Option<Arc<Job>>,
    exit: bool,
}

/// Persistent render threads, woken per tile.
struct Pool {
    slot: Mutex<Slot>,
    wake: Condvar,
    /// Pixels finished since the process started.
    finished: AtomicU64,
    /// Tells the heartbeat thread to stop.
    stop: AtomicBool,
}

impl Pool {
    fn worker(&self, core: Option<usize>) {
        if let Some(id) = core {
            core_affinity::set_for_current(core_affinity::CoreId { id });
        }
        let mut seen = 0u64;
        loop {
            let job = {
                let mut slot = self.slot.lock().unwrap();
                while slot.generation == seen && !slot.exit {
                    slot = self.wake.wait(slot).unwrap();
                }
                if slot.exit {
                    return;
                }
                seen = slot.generation;
                slot.job.clone()
            };
            if let Some(job) = job {
                job.work(&self.finished);
            }
        }
    }
}

/// Serve commands on `channel` until the host says `SHUTDOWN` or goes away.
pub fn serve(channel: Channel, config: ServerConfig) -> Result<(), String> {
    // Die with the host, whatever happens to it.
    let _ = rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::KILL));
    let threads = config.threads;
    let refuse = |message: String| {
        let _ = channel.send_reply(&Reply::Error { ticket: 0, refused: 0, message: message.clone() });
        Err(message)
    };
    if threads == 0 || threads > MAX_THREADS {
        return refuse(format!("{threads} render threads asked for; a coprocessor runs 1 to {MAX_THREADS}"));
    }
    if let Some(&core) = config.cores.first() {
        core_affinity::set_for_current(core_affinity::CoreId { id: core });
    }
    let pool = Pool {
        slot: Mutex::new(Slot::default()),
        wake: Condvar::new(),
        finished: AtomicU64::new(0),
        stop: AtomicBool::new(false),
    };
    std::thread::scope(|scope| {
        // 1. The render threads; one that cannot start is reported, not a panic.
        let mut started = Ok(());
        for t in 1..threads {
            let core = (!config.cores.is_empty()).then(|| config.cores[t % config.cores.len()]);
            let pool = &pool;
            if let Err(e) = std::thread::Builder::new().spawn_scoped(scope, move || pool.worker(core)) {
                started = Err(format!("cannot start render thread {} of {threads}: {e}", t + 1));
                break;
            }
        }
        // 2. The heartbeat, then HELLO and the commands.
        let result = started
            .and_then(|()| {
                std::thread::Builder::new()
                    .spawn_scoped(scope, || heartbeat(&channel, &pool))
                    .map(drop)
                    .map_err(|e| format!("cannot start the heartbeat thread: {e}"))
            })
            .or_else(refuse)
            .and_then(|()| {
                let hello =
                    Reply::Hello { threads: threads as u32, cores: config.cores.len() as u32, pid: std::process::id() };
                channel.send_reply(&hello).map_err(|e| format!("cannot greet the host: {e}"))
            })
            .and_then(|()| command_loop(&channel, &pool, config.fault));
        // 3. Every thread ends with the command loop.
        pool.stop.store(true, Ordering::Relaxed);
        let mut slot = pool.slot.lock().unwrap();
        slot.exit = true;
        pool.wake.notify_all();
        drop(slot);
        result
    })
}

/// Say every [`HEARTBEAT_INTERVAL`] that this process is alive and how far
/// it got, until the command loop ends or the host is gone.
fn heartbeat(channel: &Channel, pool: &Pool) {
    while !pool.stop.load(Ordering::Relaxed) {
        std::thread::sleep(HEARTBEAT_INTERVAL);
        let pixels = pool.finished.load(Ordering::Relaxed);
        if channel.try_send_reply(&Reply::Heartbeat { pixels }).is_err() {
            return;
        }
    }
}

fn command_loop(channel: &Channel, pool: &Pool, fault: Option<Fault>) -> Result<(), String> {
    let mut arena: Option<Arc<Resident>> = None;
    let mut film: Option<Arc<FilmSegment>> = None;
    loop {
        let msg = match channel.recv() {
            Ok(Some(m)) => m,
            Ok(None) => return Ok(()),
            Err(e) => return Err(format!("reading a command: {e}")),
        };
        let (ticket, refused) = (msg.frame.ticket, msg.frame.kind);
        let reply = match msg.command() {
            Err(e) => Err(e.to_string()),
            Ok(Command::Alloc { arena_len, checksum: _, film_len, width, height }) => {
                arena = None;
                film = None;
                alloc(msg, arena_len, film_len, width, height).map(|(a, fl, crc)| {
                    arena = Some(Arc::new(a));
                    film = Some(Arc::new(fl));
                    Reply::AllocOk { checksum: crc }
                })
            }
            Ok(Command::Update { .. }) => match arena.take() {
                None => Err("UPDATE before ALLOC: no arena is resident".to_string()),
                // The host rewrote a section in place while no tile was in
                // flight; validate everything again before rendering from it.
                Some(a) => match decode(&a.map) {
                    Ok(_) => {
                        let crc = checksum(&a.map);
                        arena = Some(a);
                        Ok(Reply::UpdateOk { checksum: crc })
                    }
                    Err(e) => Err(format!("updated arena refused: {e}")),
                },
            },
            Ok(Command::Trace { ticket, tile, start, end }) => {
                trace(pool, &arena, &film, ticket, tile, start, end, fault)
            }
            Ok(Command::Free) => {
                // A pool thread that woke late may still hold the last job
                // for a moment; unmap only when nobody does.
                if let Some(a) = arena.take() {
                    release(a);
                }
                if let Some(f) = film.take() {
                    release(f);
                }
                Ok(Reply::FreeOk)
            }
            Ok(Command::Ping) => Ok(Reply::Pong),
            Ok(Command::Shutdown) => return Ok(()),
        };
        let reply = reply.unwrap_or_else(|message| Reply::Error { ticket, refused, message });
        if let Err(e) = channel.send_reply(&reply) {
            return Err(format!("replying to the host: {e}"));
        }
    }
}

/// Drop the last reference to a segment, waiting for pool threads that are
/// still leaving the previous job.
fn release<T>(mut segment: Arc<T>) {
    loop {
        match Arc::try_unwrap(segment) {
            Ok(inner) => return drop(inner),
            Err(shared) => {
                segment = shared;
                std::thread::yield_now();
            }
        }
    }
}

/// Map the arena and film segments handed over with `ALLOC` and validate the arena.
fn alloc(
    mut msg: Received,
    arena_len_announced: u64,
    film_len_announced: u64,
    width: u32,
    height: u32,
) -> Result<(Resident, FilmSegment, u32), String> {
    if msg.fds.len() != 2 {
        return Err(format!("ALLOC carries {} descriptors, expected 2 (arena, film)", msg.fds.len()));
    }
    let film_fd: OwnedFd = msg.fds.pop().unwrap();
    let arena_fd: OwnedFd = msg.fds.pop().unwrap();
    let (arena_file, film_file) = (File::from(arena_fd), File::from(film_fd));
    let size = |f: &File| f.metadata().map(|m| m.len()).map_err(|e| format!("cannot stat a segment: {e}"));
    let (arena_len, film_len) = (size(&arena_file)?, size(&film_file)?);
    if arena_len != arena_len_announced {
        return Err(format!("arena segment holds {arena_len} bytes, the host announced {arena_len_announced}"));
    }
    let pixels = u64::from(width) * u64::from(height);
    let want_film = pixels.checked_mul(std::mem::size_of::<PixelAccum>() as u64);
    if want_film != Some(film_len) || film_len != film_len_announced {
        return Err(format!("film segment of {film_len} bytes does not hold {width}x{height} pixels"));
    }
    // SAFETY: the arena segment is a memfd the host created for this arena
    // and writes only while no command of ours is running: before ALLOC and
    // between an UPDATE it sends and our reply (the host has no tile in
    // flight then, and we create no view of the bytes until we read the
    // UPDATE message). Nothing else holds the descriptor.
    let map =
        unsafe { MmapOptions::new().populate().map(&arena_file) }.map_err(|e| format!("cannot map the arena: {e}"))?;
    let film_map = MmapOptions::new().map_raw(&film_file).map_err(|e| format!("cannot map the film: {e}"))?;
    let kg = decode(&map).map_err(|e| format!("arena refused: {e}"))?;
    if kg.camera[0].width != width || kg.camera[0].height != height {
        return Err(format!(
            "film is {width}x{height} but the arena's camera renders {}x{}",
            kg.camera[0].width, kg.camera[0].height
        ));
    }
    let crc = checksum(&map);
    Ok((Resident { map, _file: arena_file }, FilmSegment { map: film_map, width, height }, crc))
}

#[allow(clippy::too_many_arguments)]
fn trace(
    pool: &Pool,
    arena: &Option<Arc<Resident>>,
    film: &Option<Arc<FilmSegment>>,
    ticket: u64,
    tile: Tile,
    start: u32,
    end: u32,
    fault: Option<Fault>,
) -> Result<Reply, String> {
    let (Some(arena), Some(film)) = (arena, film) else {
        return Err(format!("tile {ticket}: no arena is resident (TRACE before ALLOC or after FREE)"));
    };
    if !tile.inside(film.width, film.height) {
        let Tile { x, y, w, h } = tile;
        return Err(format!(
            "tile {ticket}: tile {w}x{h} at ({x}, {y}) lies outside the {}x{} image",
            film.width, film.height
        ));
    }
    let started = Instant::now();
    let job = Arc::new(Job {
        arena: arena.clone(),
        film: film.clone(),
        tile,
        start,
        end,
        next: AtomicUsize::new(0),
        written: AtomicUsize::new(0),
        done: Mutex::new(false),
        all_written: Condvar::new(),
    });
    {
        let mut slot = pool.slot.lock().unwrap();
        slot.generation += 1;
        slot.job = Some(job.clone());
        pool.wake.notify_all();
    }
    // Threads that wake after the last pixel was taken find nothing to do;
    // the tile is complete once every pixel is written.
    job.work(&pool.finished);
    job.wait_written();
    pool.slot.lock().unwrap().job = None;
    if fault == Some(Fault::CorruptFilm) {
        let first = tile.y as usize * film.width as usize + tile.x as usize;
        // SAFETY: the tile's first pixel lies in the film (checked above),
        // every pool thread is done with this tile, and the host reads it
        // only after the reply below.
        unsafe { (*(film.map.as_mut_ptr() as *mut PixelAccum).add(first)).samples += 1 };
    }
    Ok(Reply::TraceDone { ticket, busy_nanos: started.elapsed().as_nanos() as u64 })
}
