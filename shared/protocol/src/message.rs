//! The typed messages of the offload protocol and their encoding in
//! [`Frame`]s. Every field has a name here; only [`Command::encode`],
//! [`Command::decode`], [`Reply::encode`] and [`Reply::decode`] know which
//! frame word holds it (the table in `docs/offload-protocol.md`).
//!
//! Decoding trusts nothing: an unknown kind, a field wider than its type, a
//! reversed sample range or a section id that does not exist is a
//! [`DecodeError`] naming the problem, which the coprocessor sends back as
//! an `ERROR` reply instead of obeying.

use crate::frame::{kind, Frame};
use phitrace_shared::tile::Tile;
use phitrace_shared::SectionId;
use std::time::Duration;
use thiserror::Error;

/// How often a coprocessor says it is alive ([`Reply::Heartbeat`]), from
/// `HELLO` until it exits, whatever it is doing: a host that hears nothing
/// for many of these knows the process is stopped or stuck.
pub const HEARTBEAT_INTERVAL: Duration = Duration::from_millis(100);

/// Most render threads one coprocessor runs (the paper's card has 244);
/// more is a typo, and every thread costs a stack. Both sides refuse more.
pub const MAX_THREADS: usize = 1024;

/// Pixels a coprocessor thread takes at once: a run of a tile row (fewer at
/// the row's end), whose samples share the kernel's eight lanes; the unit
/// of a heartbeat's progress.
pub const RUN_PIXELS: usize = 8;

/// Host to coprocessor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// Make this arena resident (`mic_alloc_kg`); the message carries two
    /// descriptors, the arena segment then the film segment.
    Alloc { arena_len: u64, checksum: u32, film_len: u64, width: u32, height: u32 },
    /// The host rewrote `section` in place; validate the whole arena again.
    Update { section: SectionId, checksum: u32 },
    /// Render samples `start..end` of `tile` into the film (`mic_path_trace`).
    Trace { ticket: u64, tile: Tile, start: u32, end: u32 },
    /// Unmap and close both segments (`mic_free_kg`).
    Free,
    /// An empty round trip.
    Ping,
    /// Exit now.
    Shutdown,
}

/// Coprocessor to host.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Reply {
    /// Sent once, when the render threads are up.
    Hello {
        threads: u32,
        cores: u32,
        pid: u32,
    },
    /// The arena decoded and validated; the checksum of the coprocessor's copy.
    AllocOk {
        checksum: u32,
    },
    /// The updated arena validated again; its checksum.
    UpdateOk {
        checksum: u32,
    },
    /// Every pixel of tile `ticket` is in the film.
    TraceDone {
        ticket: u64,
        busy_nanos: u64,
    },
    FreeOk,
    Pong,
    /// A command was refused (`ticket` 0 when it was not about a tile;
    /// `refused` 0 when the coprocessor could not start).
    Error {
        ticket: u64,
        refused: u32,
        message: String,
    },
    /// Sent every [`HEARTBEAT_INTERVAL`] by a thread of its own: the
    /// coprocessor is alive, and has finished `pixels` pixels of tiles since
    /// it started (runs of a row; the count only grows).
    Heartbeat {
        pixels: u64,
    },
}

/// Why a frame is not a valid message.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum DecodeError {
    #[error("unknown command kind {0}")]
    UnknownCommand(u32),
    #[error("unknown reply kind {0}")]
    UnknownReply(u32),
    #[error("{what} {value} of a {message} message does not fit in 32 bits")]
    TooWide { message: &'static str, what: &'static str, value: u64 },
    #[error("sample range {start}..{end} is reversed")]
    ReversedSamples { start: u32, end: u32 },
    #[error("section {0} does not exist")]
    UnknownSection(u32),
    #[error("a {0} message carries no payload")]
    UnexpectedPayload(&'static str),
}

fn narrow(message: &'static str, what: &'static str, value: u64) -> Result<u32, DecodeError> {
    u32::try_from(value).map_err(|_| DecodeError::TooWide { message, what, value })
}

impl Command {
    /// The kind this command is sent as.
    pub fn kind(&self) -> u32 {
        match self {
            Command::Alloc { .. } => kind::ALLOC,
            Command::Update { .. } => kind::UPDATE,
            Command::Trace { .. } => kind::TRACE,
            Command::Free => kind::FREE,
            Command::Ping => kind::PING,
            Command::Shutdown => kind::SHUTDOWN,
        }
    }

    pub fn encode(&self) -> Frame {
        match *self {
            Command::Alloc { arena_len, checksum, film_len, width, height } => {
                Frame::new(kind::ALLOC, 0, &[arena_len, checksum.into(), film_len, width.into(), height.into()])
            }
            Command::Update { section, checksum } => Frame::new(kind::UPDATE, 0, &[section as u64, checksum.into()]),
            Command::Trace { ticket, tile, start, end } => {
                Frame::new(kind::TRACE, ticket, &[tile.x, tile.y, tile.w, tile.h, start, end].map(u64::from))
            }
            Command::Free => Frame::new(kind::FREE, 0, &[]),
            Command::Ping => Frame::new(kind::PING, 0, &[]),
            Command::Shutdown => Frame::new(kind::SHUTDOWN, 0, &[]),
        }
    }

    /// The command a received frame holds. The tile's place in the image is
    /// checked by the receiver, which knows the image's size.
    pub fn decode(f: &Frame, payload: &[u8]) -> Result<Command, DecodeError> {
        let a = f.args;
        let name = match f.kind {
            kind::ALLOC => "ALLOC",
            kind::UPDATE => "UPDATE",
            kind::TRACE => "TRACE",
            kind::FREE => "FREE",
            kind::PING => "PING",
            kind::SHUTDOWN => "SHUTDOWN",
            k => return Err(DecodeError::UnknownCommand(k)),
        };
        if !payload.is_empty() {
            return Err(DecodeError::UnexpectedPayload(name));
        }
        Ok(match f.kind {
            kind::ALLOC => Command::Alloc {
                arena_len: a[0],
                checksum: narrow(name, "checksum", a[1])?,
                film_len: a[2],
                width: narrow(name, "film width", a[3])?,
                height: narrow(name, "film height", a[4])?,
            },
            kind::UPDATE => {
                let id = narrow(name, "section", a[0])?;
                Command::Update {
                    section: SectionId::from_u32(id).ok_or(DecodeError::UnknownSection(id))?,
                    checksum: narrow(name, "checksum", a[1])?,
                }
            }
            kind::TRACE => {
                let field = |what, v| narrow(name, what, v);
                let tile =
                    Tile { x: field("x", a[0])?, y: field("y", a[1])?, w: field("w", a[2])?, h: field("h", a[3])? };
                let (start, end) = (field("start sample", a[4])?, field("end sample", a[5])?);
                if start > end {
                    return Err(DecodeError::ReversedSamples { start, end });
                }
                Command::Trace { ticket: f.ticket, tile, start, end }
            }
            kind::FREE => Command::Free,
            kind::PING => Command::Ping,
            _ => Command::Shutdown,
        })
    }
}

impl Reply {
    /// The frame and the payload (the text of an `ERROR`).
    pub fn encode(&self) -> (Frame, &[u8]) {
        match self {
            Reply::Hello { threads, cores, pid } => {
                (Frame::new(kind::HELLO, 0, &[(*threads).into(), (*cores).into(), (*pid).into()]), &[])
            }
            Reply::AllocOk { checksum } => (Frame::new(kind::ALLOC_OK, 0, &[(*checksum).into()]), &[]),
            Reply::UpdateOk { checksum } => (Frame::new(kind::UPDATE_OK, 0, &[(*checksum).into()]), &[]),
            Reply::TraceDone { ticket, busy_nanos } => (Frame::new(kind::TRACE_DONE, *ticket, &[*busy_nanos]), &[]),
            Reply::FreeOk => (Frame::new(kind::FREE_OK, 0, &[]), &[]),
            Reply::Pong => (Frame::new(kind::PONG, 0, &[]), &[]),
            Reply::Error { ticket, refused, message } => {
                (Frame::new(kind::ERROR, *ticket, &[(*refused).into()]), message.as_bytes())
            }
            Reply::Heartbeat { pixels } => (Frame::new(kind::HEARTBEAT, 0, &[*pixels]), &[]),
        }
    }

    pub fn decode(f: &Frame, payload: &[u8]) -> Result<Reply, DecodeError> {
        let a = f.args;
        let reply = match f.kind {
            kind::HELLO => Reply::Hello {
                threads: narrow("HELLO", "threads", a[0])?,
                cores: narrow("HELLO", "cores", a[1])?,
                pid: narrow("HELLO", "pid", a[2])?,
            },
            kind::ALLOC_OK => Reply::AllocOk { checksum: narrow("ALLOC_OK", "checksum", a[0])? },
            kind::UPDATE_OK => Reply::UpdateOk { checksum: narrow("UPDATE_OK", "checksum", a[0])? },
            kind::TRACE_DONE => Reply::TraceDone { ticket: f.ticket, busy_nanos: a[0] },
            kind::FREE_OK => Reply::FreeOk,
            kind::PONG => Reply::Pong,
            kind::HEARTBEAT => Reply::Heartbeat { pixels: a[0] },
            kind::ERROR => {
                return Ok(Reply::Error {
                    ticket: f.ticket,
                    refused: narrow("ERROR", "refused kind", a[0])?,
                    message: String::from_utf8_lossy(payload).into_owned(),
                })
            }
            k => return Err(DecodeError::UnknownReply(k)),
        };
        if !payload.is_empty() {
            return Err(DecodeError::UnexpectedPayload("reply"));
        }
        Ok(reply)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_round_trip() {
        let tile = Tile { x: 1, y: 2, w: 3, h: 4 };
        for c in [
            Command::Alloc { arena_len: 1 << 40, checksum: 0xdead_beef, film_len: 99, width: 640, height: 480 },
            Command::Update { section: SectionId::Camera, checksum: 7 },
            Command::Trace { ticket: 12, tile, start: 5, end: 9 },
            Command::Free,
            Command::Ping,
            Command::Shutdown,
        ] {
            let f = c.encode();
            assert_eq!(f.kind, c.kind());
            assert_eq!(Command::decode(&f, &[]), Ok(c));
        }
    }

    #[test]
    fn replies_round_trip() {
        for r in [
            Reply::Hello { threads: 8, cores: 2, pid: 4242 },
            Reply::AllocOk { checksum: u32::MAX },
            Reply::UpdateOk { checksum: 3 },
            Reply::TraceDone { ticket: 77, busy_nanos: 1 << 50 },
            Reply::FreeOk,
            Reply::Pong,
            Reply::Error { ticket: 5, refused: kind::TRACE, message: "no arena is resident".into() },
            Reply::Heartbeat { pixels: 123_456 },
        ] {
            let (f, payload) = r.encode();
            assert_eq!(Reply::decode(&f, payload), Ok(r.clone()));
        }
    }

    #[test]
    fn malformed_frames_are_refused_with_a_reason() {
        let refuse = |f: Frame| Command::decode(&f, &[]).unwrap_err().to_string();
        assert_eq!(refuse(Frame::new(99, 0, &[])), "unknown command kind 99");
        assert_eq!(refuse(Frame::new(kind::TRACE, 6, &[0, 0, 4, 4, 9, 3])), "sample range 9..3 is reversed");
        assert!(refuse(Frame::new(kind::TRACE, 7, &[u64::MAX, 0, 1, 1, 0, 1])).contains("x 18446744073709551615"));
        assert_eq!(refuse(Frame::new(kind::UPDATE, 0, &[400, 0])), "section 400 does not exist");
        assert!(refuse(Frame::new(kind::ALLOC, 0, &[1, 1 << 33, 0, 1, 1])).contains("checksum"));
        assert!(Command::decode(&Frame::new(kind::PING, 0, &[]), b"x").is_err());
        assert_eq!(Reply::decode(&Frame::new(kind::TRACE, 0, &[]), &[]), Err(DecodeError::UnknownReply(kind::TRACE)));
    }
}
