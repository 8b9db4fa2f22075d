//! The coprocessor side of Phitrace: a process that keeps the host's arena
//! resident and runs the body of the paper's `mic_path_trace` against it,
//! every pixel of a tile taken dynamically, one at a time, from an atomic
//! counter by its threads (OpenMP's `schedule(dynamic, 1)`).
//!
//! `channel` is the control socket both sides use; `server` is the process.
//! It depends on `phitrace-shared` and OS crates only, never on host code.

pub mod channel;
pub mod server;

pub use server::{serve, ServerConfig};
