//! The shared segments of the offload runtime: anonymous memfds (nothing
//! named in `/dev/shm`, gone with the last descriptor and mapping), created
//! and mapped by the host and handed to the coprocessor with `ALLOC`.
//!
//! Each segment is mode 0600 and sealed as soon as it is mapped:
//! - both against growing and shrinking (`F_SEAL_GROW`, `F_SEAL_SHRINK`),
//!   so that no process can truncate a mapping under another (which would
//!   be `SIGBUS` on the next read);
//! - the arena also against writes by anyone but the host's own mapping
//!   (`F_SEAL_FUTURE_WRITE`): `write(2)` and new writable mappings fail,
//!   also through `/proc/PID/fd`, while the host keeps the mapping it made
//!   before sealing for `alloc_kg`'s copy and `update`'s in-place rewrite
//!   of one section (`F_SEAL_WRITE` would forbid those, and every update
//!   would have to copy the whole arena again);
//! - then `F_SEAL_SEAL`, so the seals stay.
//!
//! The film is not sealed against writes: the coprocessor writes it. A
//! coprocessor that writes it wrongly is caught by the host's check of each
//! tile's sample counts (`Coprocessor::wait`). Tested in `tests/offload.rs`.

use memmap2::{MmapMut, MmapOptions, MmapRaw};
use rustix::fs::{fcntl_add_seals, MemfdFlags, Mode, SealFlags};
use std::fs::File;
use std::io;

fn memfd(name: &str, len: u64) -> io::Result<File> {
    let fd = rustix::fs::memfd_create(name, MemfdFlags::CLOEXEC | MemfdFlags::ALLOW_SEALING)?;
    rustix::fs::fchmod(&fd, Mode::RUSR | Mode::WUSR)?;
    let file = File::from(fd);
    file.set_len(len)?;
    Ok(file)
}

/// A fresh arena segment of `len` bytes, mapped for writing with its pages
/// faulted in up front (`populate`), so that the copy into it runs at
/// memory speed and its cost is counted as transfer time; sealed.
pub(super) fn arena(len: u64) -> io::Result<(File, MmapMut)> {
    let file = memfd("phitrace-arena", len)?;
    // SAFETY: the memfd was created just now and is shared only with the
    // coprocessor, which maps it after ALLOC and reads it only while the
    // host does not write (writes happen before ALLOC, and in `update`,
    // which requires that no tile is in flight); the seals below keep its
    // size, so the mapping stays backed.
    let map = unsafe { MmapOptions::new().populate().map_mut(&file) }?;
    fcntl_add_seals(&file, SealFlags::GROW | SealFlags::SHRINK | SealFlags::FUTURE_WRITE)?;
    fcntl_add_seals(&file, SealFlags::SEAL)?;
    Ok((file, map))
}

/// A fresh film segment of `len` bytes, mapped raw: the coprocessor writes
/// it, and the host reads a tile's pixels only after that tile's
/// `TRACE_DONE`; sealed against resizing.
pub(super) fn film(len: u64) -> io::Result<(File, MmapRaw)> {
    let file = memfd("phitrace-film", len)?;
    fcntl_add_seals(&file, SealFlags::GROW | SealFlags::SHRINK | SealFlags::SEAL)?;
    let map = MmapOptions::new().map_raw(&file)?;
    Ok((file, map))
}
