//! The offload wire protocol between the host and a coprocessor process.
//!
//! Every message is one [`Frame`] (64 bytes, fixed layout) optionally
//! followed by a UTF-8 payload of `len` bytes, sent as one datagram of a
//! `SOCK_SEQPACKET` Unix socket pair, so message boundaries are kept and a
//! peer that goes away is seen as end-of-file. File descriptors (the arena
//! and film segments) travel with the `ALLOC` message as `SCM_RIGHTS`.
//! `docs/offload-protocol.md` describes who sends what, when, and what is
//! visible after what.

use bytemuck::{Pod, Zeroable};

/// Largest payload a message may carry (error texts).
pub const MAX_PAYLOAD: usize = 4096;
pub const FRAME_LEN: usize = 64;

/// Message kinds. Host to coprocessor: `ALLOC`, `UPDATE`, `TRACE`, `FREE`,
/// `PING`, `SHUTDOWN`. Coprocessor to host: `HELLO`, `ALLOC_OK`,
/// `UPDATE_OK`, `TRACE_DONE`, `FREE_OK`, `PONG`, `ERROR`.
pub mod kind {
    /// cop -> host once at start: args = [threads, cores, pid].
    pub const HELLO: u32 = 1;
    /// host -> cop: args = [arena bytes, host checksum, film bytes, film width, film height]; fds = [arena, film].
    pub const ALLOC: u32 = 2;
    /// cop -> host: args = [checksum the coprocessor computed over its copy].
    pub const ALLOC_OK: u32 = 3;
    /// host -> cop: args = [section id, new checksum]; the host rewrote that section in place.
    pub const UPDATE: u32 = 4;
    /// cop -> host: args = [checksum after the update].
    pub const UPDATE_OK: u32 = 5;
    /// host -> cop: ticket; args = [x, y, w, h, start sample, end sample].
    pub const TRACE: u32 = 6;
    /// cop -> host: ticket; args = [busy nanoseconds].
    pub const TRACE_DONE: u32 = 7;
    /// host -> cop: release the arena and film (`free_if(1)`).
    pub const FREE: u32 = 8;
    pub const FREE_OK: u32 = 9;
    /// host -> cop: an empty round trip (latency measurements).
    pub const PING: u32 = 10;
    pub const PONG: u32 = 11;
    /// host -> cop: exit now.
    pub const SHUTDOWN: u32 = 12;
    /// cop -> host: ticket (0 when not about a tile), payload = message.
    pub const ERROR: u32 = 13;
}

/// The fixed part of every message.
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

/// A tile command's rectangle and sample range, checked against the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TraceCommand {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
    pub start: u32,
    pub end: u32,
}

impl TraceCommand {
    pub fn args(&self) -> [u64; 6] {
        [self.x, self.y, self.w, self.h, self.start, self.end].map(u64::from)
    }

    /// Decode and validate a `TRACE` frame against an image of `width x height`.
    pub fn from_frame(f: &Frame, width: u32, height: u32) -> Result<TraceCommand, String> {
        let a = f.args;
        if a.iter().any(|&v| v > u32::MAX as u64) {
            return Err(format!("tile command {} has a field beyond 32 bits", f.ticket));
        }
        let c = TraceCommand {
            x: a[0] as u32,
            y: a[1] as u32,
            w: a[2] as u32,
            h: a[3] as u32,
            start: a[4] as u32,
            end: a[5] as u32,
        };
        if c.w == 0 || c.h == 0 || c.x as u64 + c.w as u64 > width as u64 || c.y as u64 + c.h as u64 > height as u64 {
            return Err(format!("tile {}x{} at ({}, {}) lies outside the {width}x{height} image", c.w, c.h, c.x, c.y));
        }
        if c.start > c.end {
            return Err(format!("sample range {}..{} is reversed", c.start, c.end));
        }
        Ok(c)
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
        assert_eq!(TraceCommand::from_frame(&f, 8, 8).unwrap().w, 3);
        assert!(TraceCommand::from_frame(&f, 3, 8).unwrap_err().contains("outside"));
        assert!(TraceCommand::from_frame(&f, 4, 5).unwrap_err().contains("outside"));
        let reversed = Frame::new(kind::TRACE, 7, &[0, 0, 1, 1, 5, 2]);
        assert!(TraceCommand::from_frame(&reversed, 8, 8).unwrap_err().contains("reversed"));
        let huge = Frame::new(kind::TRACE, 7, &[u64::MAX, 0, 1, 1, 0, 1]);
        assert!(TraceCommand::from_frame(&huge, 8, 8).is_err());
    }
}
