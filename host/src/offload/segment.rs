//! The shared segments of the offload runtime: anonymous memfds (nothing
//! named in `/dev/shm`, gone with the last descriptor and mapping), mapped
//! by the host and handed to the coprocessor with `ALLOC`.
//!
//! The only module of the client that maps memory; its users read the film
//! through the rules in `docs/offload-protocol.md` (a tile only after its
//! `TRACE_DONE`).

use memmap2::{MmapMut, MmapOptions, MmapRaw};
use std::fs::File;
use std::io;

fn memfd(name: &str, len: u64) -> io::Result<File> {
    let fd = rustix::fs::memfd_create(name, rustix::fs::MemfdFlags::CLOEXEC)?;
    let file = File::from(fd);
    file.set_len(len)?;
    Ok(file)
}

/// A fresh arena segment of `len` bytes, mapped for writing with its pages
/// faulted in up front (`populate`), so that the copy into it runs at
/// memory speed and its cost is counted as transfer time.
pub(super) fn arena(len: u64) -> io::Result<(File, MmapMut)> {
    let file = memfd("phitrace-arena", len)?;
    // SAFETY: the memfd was created just now and is shared only with the
    // coprocessor, which maps it after ALLOC and reads it only while the
    // host does not write (writes happen before ALLOC, and in `update`,
    // which requires that no tile is in flight).
    let map = unsafe { MmapOptions::new().populate().map_mut(&file) }?;
    Ok((file, map))
}

/// A fresh film segment of `len` bytes, mapped raw: the coprocessor writes
/// it, and the host reads a tile's pixels only after that tile's
/// `TRACE_DONE`.
pub(super) fn film(len: u64) -> io::Result<(File, MmapRaw)> {
    let file = memfd("phitrace-film", len)?;
    let map = MmapOptions::new().map_raw(&file)?;
    Ok((file, map))
}
