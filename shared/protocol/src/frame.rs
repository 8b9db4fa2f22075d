//! The wire frame: every message is one 64-byte [`Frame`], optionally
//! followed by a UTF-8 payload of `len` bytes, sent as one datagram.
//!
//! The frame is the encoding of the typed messages in `message.rs`; no
//! code outside this crate reads its `args` (tests build malformed frames
//! by hand to check that the coprocessor refuses them).

use bytemuck::{Pod, Zeroable};

/// Largest payload a message may carry (error texts).
pub const MAX_PAYLOAD: usize = 4096;
pub const FRAME_LEN: usize = 64;

/// Message kinds on the wire. Host to coprocessor: `ALLOC`, `UPDATE`,
/// `TRACE`, `FREE`, `PING`, `SHUTDOWN`. Coprocessor to host: `HELLO`,
/// `ALLOC_OK`, `UPDATE_OK`, `TRACE_DONE`, `FREE_OK`, `PONG`, `ERROR`,
/// `HEARTBEAT`.
/// The field layout of each is in `docs/offload-protocol.md`
/// and in the encoders of [`Command`](crate::Command) and
/// [`Reply`](crate::Reply).
pub mod kind {
    pub const HELLO: u32 = 1;
    pub const ALLOC: u32 = 2;
    pub const ALLOC_OK: u32 = 3;
    pub const UPDATE: u32 = 4;
    pub const UPDATE_OK: u32 = 5;
    pub const TRACE: u32 = 6;
    pub const TRACE_DONE: u32 = 7;
    pub const FREE: u32 = 8;
    pub const FREE_OK: u32 = 9;
    pub const PING: u32 = 10;
    pub const PONG: u32 = 11;
    pub const SHUTDOWN: u32 = 12;
    pub const ERROR: u32 = 13;
    pub const HEARTBEAT: u32 = 14;

    /// The name of a kind, for messages.
    pub fn name(kind: u32) -> String {
        let known = [
            "HELLO",
            "ALLOC",
            "ALLOC_OK",
            "UPDATE",
            "UPDATE_OK",
            "TRACE",
            "TRACE_DONE",
            "FREE",
            "FREE_OK",
            "PING",
            "PONG",
            "SHUTDOWN",
            "ERROR",
            "HEARTBEAT",
        ];
        match kind.checked_sub(1).and_then(|i| known.get(i as usize)) {
            Some(n) => n.to_string(),
            None => format!("kind {kind}"),
        }
    }
}

/// The fixed part of every message: little-endian, `#[repr(C)]`, 64 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Frame {
    pub kind: u32,
    /// Payload bytes following the frame.
    pub len: u32,
    /// Tile ticket, 0 when not about a tile.
    pub ticket: u64,
    pub args: [u64; 6],
}

const _: () = assert!(core::mem::size_of::<Frame>() == FRAME_LEN);

impl Frame {
    pub fn new(kind: u32, ticket: u64, args: &[u64]) -> Frame {
        let mut f = Frame { kind, len: 0, ticket, args: [0; 6] };
        f.args[..args.len()].copy_from_slice(args);
        f
    }

    pub fn to_bytes(&self) -> [u8; FRAME_LEN] {
        bytemuck::cast(*self)
    }

    /// Parse a received datagram: the frame and its payload.
    pub fn parse(bytes: &[u8]) -> Result<(Frame, &[u8]), String> {
        let Some(head) = bytes.get(..FRAME_LEN) else {
            return Err(format!("message of {} bytes is shorter than a {FRAME_LEN}-byte frame", bytes.len()));
        };
        let frame: Frame = bytemuck::pod_read_unaligned(head);
        let payload = &bytes[FRAME_LEN..];
        if frame.len as usize != payload.len() || payload.len() > MAX_PAYLOAD {
            return Err(format!("frame says {} payload bytes, message carries {}", frame.len, payload.len()));
        }
        Ok((frame, payload))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_bad_ones_are_refused() {
        let f = Frame::new(kind::TRACE, 7, &[1, 2, 3, 4, 0, 8]);
        let bytes = f.to_bytes();
        assert_eq!(Frame::parse(&bytes), Ok((f, &[][..])));
        assert!(Frame::parse(&bytes[..10]).is_err());
        let mut long = bytes.to_vec();
        long.push(0);
        assert!(Frame::parse(&long).is_err());
        assert_eq!(kind::name(kind::TRACE_DONE), "TRACE_DONE");
        assert_eq!(kind::name(0), "kind 0");
        assert_eq!(kind::name(99), "kind 99");
    }
}
