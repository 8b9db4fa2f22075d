//! The coprocessor side of Phitrace: the many-thread kernel loop that runs a
//! tile against a resident KernelGlobals.
//!
//! This is the body of the paper's `mic_path_trace`: every pixel of the tile
//! is taken dynamically, one at a time, from an atomic counter by `threads`
//! threads (OpenMP's `schedule(dynamic, 1)`). The process that attaches to
//! the shared arena and speaks the offload protocol builds on this; it
//! depends on `phitrace-shared` only and never on host code.

pub mod channel;
pub mod server;

pub use server::{serve, ServerConfig};

use phitrace_shared::film::PixelAccum;
use phitrace_shared::kernel::path_trace;
use phitrace_shared::KernelGlobals;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A tile of the image: origin and size in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TileRect {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
}

/// Render samples `start..end` of every pixel of `tile` with `threads`
/// threads taking pixels one at a time; pixels in scanline order. The
/// result is the same bits for any thread count.
pub fn path_trace_tile(
    kg: &KernelGlobals<'_>,
    tile: TileRect,
    start: u32,
    end: u32,
    threads: usize,
) -> Vec<PixelAccum> {
    let n = tile.w as usize * tile.h as usize;
    let next = AtomicUsize::new(0);
    let work = || {
        let mut done = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= n {
                break done;
            }
            let (dx, dy) = ((i % tile.w as usize) as u32, (i / tile.w as usize) as u32);
            let mut acc = PixelAccum::default();
            path_trace(kg, tile.x + dx, tile.y + dy, start, end, &mut acc);
            done.push((i, acc));
        }
    };
    let mut out = vec![PixelAccum::default(); n];
    std::thread::scope(|s| {
        let workers: Vec<_> = (1..threads.max(1)).map(|_| s.spawn(work)).collect();
        let mine = work();
        for (i, acc) in workers.into_iter().flat_map(|w| w.join().expect("coprocessor thread panicked")).chain(mine) {
            out[i] = acc;
        }
    });
    out
}
