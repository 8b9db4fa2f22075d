//! One end of the host-coprocessor control channel: a `SOCK_SEQPACKET`
//! Unix socket carrying one message per datagram, with file descriptors
//! (`SCM_RIGHTS`) where a message hands over segments.
//!
//! Datagrams keep message boundaries; a peer that exits (or crashes)
//! closes its end, which the other side reads as end-of-file. Sends use
//! `MSG_NOSIGNAL`, so writing to a dead peer is an error, not a SIGPIPE.
//! Received descriptors are close-on-exec.

use crate::frame::{Frame, FRAME_LEN, MAX_PAYLOAD};
use crate::message::{Command, DecodeError, Reply};
use rustix::net::{
    recvmsg, sendmsg, socketpair, AddressFamily, RecvAncillaryBuffer, RecvAncillaryMessage, RecvFlags,
    SendAncillaryBuffer, SendAncillaryMessage, SendFlags, SocketFlags, SocketType,
};
use std::io::{self, IoSlice, IoSliceMut};
use std::mem::MaybeUninit;
use std::os::fd::{AsFd, BorrowedFd, OwnedFd};
use std::time::Duration;

/// Most descriptors one message may carry.
pub const MAX_FDS: usize = 4;

/// A received datagram: its frame, payload and descriptors, decoded on
/// demand as the message the receiver expects.
#[derive(Debug)]
pub struct Received {
    pub frame: Frame,
    pub payload: Vec<u8>,
    pub fds: Vec<OwnedFd>,
}

impl Received {
    pub fn command(&self) -> Result<Command, DecodeError> {
        Command::decode(&self.frame, &self.payload)
    }

    pub fn reply(&self) -> Result<Reply, DecodeError> {
        Reply::decode(&self.frame, &self.payload)
    }

    /// The payload as text (an `ERROR`'s message).
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.payload).into_owned()
    }
}

#[derive(Debug)]
pub struct Channel {
    fd: OwnedFd,
}

impl Channel {
    /// A connected pair: this process's end and the end to hand to the peer.
    /// Both are close-on-exec; hand the peer's end over explicitly (e.g. as
    /// its standard input).
    pub fn pair() -> io::Result<(Channel, OwnedFd)> {
        let (a, b) = socketpair(AddressFamily::UNIX, SocketType::SEQPACKET, SocketFlags::CLOEXEC, None)?;
        Ok((Channel { fd: a }, b))
    }

    pub fn from_fd(fd: OwnedFd) -> Channel {
        Channel { fd }
    }

    /// Give up waiting for a message after `timeout` (None: wait forever).
    pub fn set_read_timeout(&self, timeout: Option<Duration>) -> io::Result<()> {
        rustix::net::sockopt::set_socket_timeout(&self.fd, rustix::net::sockopt::Timeout::Recv, timeout)?;
        Ok(())
    }

    pub fn send_command(&self, command: &Command, fds: &[BorrowedFd<'_>]) -> io::Result<()> {
        self.send_frame(&command.encode(), &[], fds)
    }

    pub fn send_reply(&self, reply: &Reply) -> io::Result<()> {
        let (frame, payload) = reply.encode();
        self.send_frame(&frame, payload, &[])
    }

    /// Send `reply` unless the socket's buffer is full (the peer is not
    /// reading); whether it was sent. For heartbeats, which only matter
    /// while the peer listens, and must never block their sender.
    pub fn try_send_reply(&self, reply: &Reply) -> io::Result<bool> {
        let (frame, payload) = reply.encode();
        match self.send_with(&frame, payload, &[], SendFlags::NOSIGNAL | SendFlags::DONTWAIT) {
            Ok(()) => Ok(true),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(false),
            Err(e) => Err(e),
        }
    }

    /// Send a frame as it is: the typed senders above use it; tests send
    /// malformed frames with it.
    pub fn send_frame(&self, frame: &Frame, payload: &[u8], fds: &[BorrowedFd<'_>]) -> io::Result<()> {
        self.send_with(frame, payload, fds, SendFlags::NOSIGNAL)
    }

    fn send_with(&self, frame: &Frame, payload: &[u8], fds: &[BorrowedFd<'_>], flags: SendFlags) -> io::Result<()> {
        let payload = &payload[..payload.len().min(MAX_PAYLOAD)];
        let mut frame = *frame;
        frame.len = payload.len() as u32;
        let head = frame.to_bytes();
        let iov = [IoSlice::new(&head), IoSlice::new(payload)];
        let mut space = [MaybeUninit::uninit(); rustix::cmsg_space!(ScmRights(MAX_FDS))];
        let mut control = SendAncillaryBuffer::new(&mut space);
        if !fds.is_empty() && !control.push(SendAncillaryMessage::ScmRights(&fds[..fds.len().min(MAX_FDS)])) {
            return Err(io::Error::other("too many descriptors for one message"));
        }
        let sent = sendmsg(&self.fd, &iov, &mut control, flags)?;
        if sent != FRAME_LEN + payload.len() {
            return Err(io::Error::other(format!("short send: {sent} of {} bytes", FRAME_LEN + payload.len())));
        }
        Ok(())
    }

    /// The next message, or `None` when the peer has closed its end.
    pub fn recv(&self) -> io::Result<Option<Received>> {
        let mut buf = vec![0u8; FRAME_LEN + MAX_PAYLOAD + 1];
        let mut space = [MaybeUninit::uninit(); rustix::cmsg_space!(ScmRights(MAX_FDS))];
        let mut control = RecvAncillaryBuffer::new(&mut space);
        let got = loop {
            let mut iov = [IoSliceMut::new(&mut buf)];
            match recvmsg(&self.fd, &mut iov, &mut control, RecvFlags::CMSG_CLOEXEC) {
                Ok(r) => break r,
                Err(rustix::io::Errno::INTR) => continue,
                Err(e) => return Err(e.into()),
            }
        };
        let mut fds = Vec::new();
        for msg in control.drain() {
            if let RecvAncillaryMessage::ScmRights(rights) = msg {
                fds.extend(rights);
            }
        }
        if got.bytes == 0 {
            return Ok(None);
        }
        let (frame, payload) = Frame::parse(&buf[..got.bytes]).map_err(io::Error::other)?;
        Ok(Some(Received { frame, payload: payload.to_vec(), fds }))
    }

    pub fn as_fd(&self) -> BorrowedFd<'_> {
        self.fd.as_fd()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use phitrace_shared::tile::Tile;

    #[test]
    fn typed_messages_cross_the_socket() {
        let (ours, theirs) = Channel::pair().unwrap();
        let theirs = Channel::from_fd(theirs);
        let trace = Command::Trace { ticket: 3, tile: Tile { x: 0, y: 1, w: 2, h: 3 }, start: 0, end: 4 };
        ours.send_command(&trace, &[]).unwrap();
        assert_eq!(theirs.recv().unwrap().unwrap().command(), Ok(trace));
        let error = Reply::Error { ticket: 3, refused: crate::kind::TRACE, message: "no".into() };
        theirs.send_reply(&error).unwrap();
        let got = ours.recv().unwrap().unwrap();
        assert_eq!((got.reply(), got.text()), (Ok(error), "no".to_string()));
        drop(theirs);
        assert!(ours.recv().unwrap().is_none(), "a closed peer reads as end-of-file");
    }
}
