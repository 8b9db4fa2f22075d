//! One end of the host-coprocessor control channel: a `SOCK_SEQPACKET`
//! Unix socket carrying [`Frame`]s, payloads and file descriptors.
//!
//! Datagrams keep message boundaries; a peer that exits (or crashes) closes
//! its end, which the other side reads as end-of-file. Sends use
//! `MSG_NOSIGNAL`, so writing to a dead peer is an error, not a SIGPIPE.

use phitrace_shared::protocol::{Frame, FRAME_LEN, MAX_PAYLOAD};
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

/// A received message.
#[derive(Debug)]
pub struct Message {
    pub frame: Frame,
    pub payload: Vec<u8>,
    pub fds: Vec<OwnedFd>,
}

impl Message {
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

    pub fn send(&self, frame: &Frame, payload: &[u8], fds: &[BorrowedFd<'_>]) -> io::Result<()> {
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
        let sent = sendmsg(&self.fd, &iov, &mut control, SendFlags::NOSIGNAL)?;
        if sent != FRAME_LEN + payload.len() {
            return Err(io::Error::other(format!("short send: {sent} of {} bytes", FRAME_LEN + payload.len())));
        }
        Ok(())
    }

    /// Send a frame with an error text.
    pub fn send_text(&self, frame: &Frame, text: &str) -> io::Result<()> {
        self.send(frame, text.as_bytes(), &[])
    }

    /// The next message, or `None` when the peer has closed its end.
    pub fn recv(&self) -> io::Result<Option<Message>> {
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
        Ok(Some(Message { frame, payload: payload.to_vec(), fds }))
    }

    pub fn as_fd(&self) -> BorrowedFd<'_> {
        self.fd.as_fd()
    }
}
