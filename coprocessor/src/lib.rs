//! The coprocessor side of Phitrace: a process that keeps the host's arena
//! resident and runs the body of the paper's `mic_path_trace` against it,
//! the pixels of a tile taken dynamically, in runs of eight of a row, from
//! an atomic counter by its threads (OpenMP's `schedule(dynamic, 8)`).
//!
//! [`server`] is the process: its command loop and thread pool. It speaks
//! the offload protocol of `phitrace-protocol` and depends on that,
//! `phitrace-shared` and OS crates only, never on host code.

pub mod server;

pub use server::{serve, Fault, ServerConfig};
