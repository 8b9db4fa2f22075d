//! The offload protocol between the host and a coprocessor process, in one
//! place: the typed messages ([`Command`] from host to coprocessor,
//! [`Reply`] back), their 64-byte wire frames ([`frame`]), and the control
//! channel that carries them with the shared segments' descriptors
//! ([`Channel`]).
//!
//! The host's client (`host/src/offload`) and the coprocessor's server
//! (`coprocessor/src/server.rs`) both depend on this crate and on nothing of
//! each other. Who sends what, when, and what is visible after what is in
//! `docs/offload-protocol.md`. Round trips and refusals of every message are
//! tested below and, against the real process, in `tests/offload.rs`.

pub mod channel;
pub mod frame;
pub mod message;

pub use channel::{Channel, Received};
pub use frame::{kind, Frame, FRAME_LEN, MAX_PAYLOAD};
pub use message::{Command, DecodeError, Reply, HEARTBEAT_INTERVAL, MAX_THREADS, RUN_PIXELS};
