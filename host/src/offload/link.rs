//! The message traffic of a [`Coprocessor`]: sending commands, receiving
//! replies (heartbeats taken in on the way, the watchdog asked between
//! messages), collecting tile completions that arrive out of turn, and
//! noticing that the coprocessor died or stopped answering.

use super::{Coprocessor, OffloadError};
use phitrace_protocol::{kind, Command, Frame, Received, Reply, RUN_PIXELS};
use std::process::Child;
use std::time::{Duration, Instant};

impl Coprocessor {
    /// The coprocessor counts as hung: kill it, reap it, and say why.
    pub(super) fn hung(&mut self, during: String, reason: String) -> OffloadError {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.resident = None;
        self.in_flight.clear();
        self.dead = Some(format!("hung: {reason}"));
        OffloadError::Hung { name: self.name.clone(), during, reason }
    }

    /// The expected time of one run of pixels on one of the coprocessor's
    /// threads, at the rate its completed tiles showed (`None` before any).
    pub(super) fn expected_run(&self) -> Option<Duration> {
        let busy = self.counters.busy_seconds;
        if self.completed_samples == 0 || busy <= 0.0 {
            return None;
        }
        let per_thread = self.completed_samples as f64 / busy / self.threads.max(1) as f64;
        let spp = self.in_flight.values().map(|&(_, n)| n).max().unwrap_or(0);
        Some(Duration::from_secs_f64(RUN_PIXELS as f64 * spp as f64 / per_thread))
    }

    /// Note that the child has gone, reap it, and describe how it ended.
    pub(super) fn died(&mut self, during: String) -> OffloadError {
        // It may take a moment between the socket closing and the exit.
        let status = match self.child.as_mut() {
            Some(c) => super::process::reap(c, Duration::from_secs(2)),
            None => "already reaped".into(),
        };
        self.child = None;
        self.resident = None;
        self.dead = Some(status.clone());
        OffloadError::Died { name: self.name.clone(), during, status }
    }

    /// Alive and with nothing in flight: what the arena calls need, since
    /// tiles in flight read the arena they would replace.
    pub(super) fn check_idle(&self, what: &'static str) -> Result<(), OffloadError> {
        self.check_alive()?;
        if !self.in_flight.is_empty() {
            return Err(OffloadError::Busy { name: self.name.clone(), pending: self.in_flight.len(), what });
        }
        Ok(())
    }

    pub(super) fn check_alive(&self) -> Result<(), OffloadError> {
        match &self.dead {
            Some(status) => {
                Err(OffloadError::Died { name: self.name.clone(), during: String::new(), status: status.clone() })
            }
            None => Ok(()),
        }
    }

    /// The next reply, noticing within the channel's read timeout that the
    /// child died.
    pub(super) fn recv_reply(&mut self, limit: Duration, during: &str) -> Result<Reply, OffloadError> {
        let received = self.recv_message(limit, during)?;
        received.reply().map_err(|e| self.protocol(format!("while {during}: {e}")))
    }

    /// The next message as received; heartbeats are taken in here, and the
    /// watchdog is asked between messages.
    pub(super) fn recv_message(&mut self, limit: Duration, during: &str) -> Result<Received, OffloadError> {
        let deadline = Instant::now() + limit;
        loop {
            match self.channel.recv() {
                Ok(Some(m)) if m.frame.kind == kind::HEARTBEAT => {
                    if let Ok(Reply::Heartbeat { pixels }) = m.reply() {
                        self.liveness.heartbeat(pixels, Instant::now());
                    }
                }
                Ok(Some(m)) => {
                    self.liveness.heard(Instant::now());
                    return Ok(m);
                }
                Ok(None) => return Err(self.died(format!(" while {during}"))),
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                    if let Some(Ok(Some(_))) = self.child.as_mut().map(Child::try_wait) {
                        return Err(self.died(format!(" while {during}")));
                    }
                    if let Some(dog) = self.watchdog {
                        let busy = !self.in_flight.is_empty();
                        if let Some(reason) = self.liveness.hung(Instant::now(), &dog, busy, self.expected_run()) {
                            return Err(self.hung(format!(" while {during}"), reason));
                        }
                    }
                    if Instant::now() > deadline {
                        return Err(
                            self.protocol(format!("no answer after {:.0} s while {during}", limit.as_secs_f64()))
                        );
                    }
                }
                // A peer that dies with our messages unread resets the connection.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => {
                    return Err(self.died(format!(" while {during}")));
                }
                Err(e) => return Err(self.protocol(format!("reading from the coprocessor: {e}"))),
            }
        }
    }

    pub(super) fn send(
        &mut self,
        command: &Command,
        fds: &[std::os::fd::BorrowedFd<'_>],
        during: &str,
    ) -> Result<(), OffloadError> {
        self.send_frame(&command.encode(), fds, during)
    }

    pub(super) fn send_frame(
        &mut self,
        frame: &Frame,
        fds: &[std::os::fd::BorrowedFd<'_>],
        during: &str,
    ) -> Result<(), OffloadError> {
        match self.channel.send_frame(frame, &[], fds) {
            Ok(()) => Ok(()),
            Err(e)
                if e.kind() == std::io::ErrorKind::BrokenPipe
                    || e.raw_os_error() == Some(rustix::io::Errno::CONNRESET.raw_os_error()) =>
            {
                Err(self.died(format!(" while {during}")))
            }
            Err(e) => Err(self.protocol(format!("sending to the coprocessor: {e}"))),
        }
    }

    /// Wait for the reply to a synchronous command, collecting tile
    /// completions that arrive first; an `ERROR` not about a tile is the
    /// command's refusal.
    pub(super) fn reply_to(&mut self, what: &str) -> Result<Reply, OffloadError> {
        loop {
            match self.recv_reply(Duration::from_secs(600), what)? {
                Reply::TraceDone { ticket, busy_nanos } => self.complete(ticket, Ok(busy_nanos)),
                Reply::Error { ticket, message, .. } if ticket != 0 => self.complete(ticket, Err(message)),
                Reply::Error { message, .. } => {
                    return Err(OffloadError::Refused { name: self.name.clone(), what: what.into(), message })
                }
                reply => return Ok(reply),
            }
        }
    }

    /// Note how tile `ticket` ended: its busy nanoseconds, or why it failed.
    pub(super) fn complete(&mut self, ticket: u64, outcome: Result<u64, String>) {
        if let Ok(nanos) = outcome {
            self.counters.busy_seconds += nanos as f64 * 1e-9;
            if let Some(&(tile, samples)) = self.in_flight.get(&ticket) {
                self.completed_samples += tile.pixels() * samples as u64;
            }
        }
        self.finished.insert(ticket, outcome.map(|_| ()));
    }

    /// The reply `what` expects, or a protocol error naming what came instead.
    pub(super) fn expect<T>(
        &self,
        reply: Reply,
        what: &str,
        pick: impl FnOnce(&Reply) -> Option<T>,
    ) -> Result<T, OffloadError> {
        pick(&reply).ok_or_else(|| self.protocol(format!("unexpected reply {reply:?} to {what}")))
    }
}
