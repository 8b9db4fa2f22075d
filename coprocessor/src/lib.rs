//! The coprocessor side of Phitrace: a process that keeps the host's arena
//! resident and runs the body of the paper's `mic_path_trace` against it,
//! the pixels of a tile taken dynamically, in runs of eight of a row, from
//! an atomic counter by its threads (OpenMP's `schedule(dynamic, 8)`).
//!
//! `channel` is the control socket both sides use; `server` is the process.
//! It depends on `phitrace-shared` and OS crates only, never on host code.

pub mod channel;
pub mod server;

pub use server::{serve, ServerConfig};
