//! The messages between ranks, and their bytes: a tag byte, then fields in
//! little-endian order (integers), length-prefixed (lists and strings).
//! Decoding checks every length against the message, so a damaged message
//! is an error naming what was wrong, never a panic or a huge allocation.

use crate::render::{DeviceStats, Tile, Unit};
use phitrace_shared::film::PixelAccum;
use serde::{Deserialize, Serialize};

/// What a rank says of itself when the job starts.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Hello {
    /// The node's name, as MPI reports it.
    pub host: String,
    /// A checksum of the running executable: every rank must run the same binary.
    pub binary: u32,
    /// The arena format this binary reads.
    pub format_version: u32,
    /// The device spec this rank renders with (after `--device-map`), or
    /// why this rank cannot render (any error before the frame).
    pub device: Result<String, String>,
    /// The names of its controllers, in order.
    pub controllers: Vec<String>,
}

/// What a worker rank reports when its part of the frame is over.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub devices: Vec<DeviceStats>,
    /// Seconds from the start of the frame to the end of its last controller.
    pub seconds: f64,
    /// The checksum of the arena it rendered from, as it computed it.
    pub arena_checksum: u32,
    /// Bytes this rank sent and received during the frame (messages only).
    pub bytes_sent: u64,
    pub bytes_received: u64,
}

/// A message between ranks.
#[derive(Clone, Debug, PartialEq)]
pub enum Msg {
    /// Worker to owner, once at the start.
    Hello(Hello),
    /// Worker to owner: how a step went here.
    Status(Result<(), String>),
    /// Owner to workers: how a step went everywhere (the first failure).
    Verdict(Result<(), String>),
    /// Owner to workers: the frame's work units, in order.
    Units(Vec<Unit>),
    /// Worker to owner: it can take `want` more units.
    Request { want: u32 },
    /// Owner to worker: take these units; `remaining` are not handed out yet.
    Assign { units: Vec<u32>, remaining: u32 },
    /// Owner to worker: the frame is done, nothing more will come.
    Close,
    /// Owner to worker: stop (the render was stopped on the owner).
    Cancel,
    /// Worker to owner: the pixels of a finished unit, rendered by its controller `device`.
    Done { unit: u32, device: u16, pixels: Vec<PixelAccum> },
    /// Worker to owner: units it cannot render (its devices failed).
    Return(Vec<u32>),
    /// Worker to owner: its figures; it sends nothing after this.
    Report(Report),
}

/// A message that does not decode.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("a damaged message ({0})")]
pub struct WireError(pub String);

impl Msg {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer(Vec::new());
        match self {
            Msg::Hello(h) => {
                w.u8(1);
                w.str(&h.host);
                w.u32(h.binary);
                w.u32(h.format_version);
                w.result(&h.device.as_ref().map(String::as_str).map_err(String::as_str));
                w.u32(h.controllers.len() as u32);
                h.controllers.iter().for_each(|c| w.str(c));
            }
            Msg::Status(r) => {
                w.u8(2);
                w.result(&r.as_ref().map(|_| "").map_err(String::as_str));
            }
            Msg::Verdict(r) => {
                w.u8(3);
                w.result(&r.as_ref().map(|_| "").map_err(String::as_str));
            }
            Msg::Units(units) => {
                w.u8(4);
                w.u32(units.len() as u32);
                for u in units {
                    [u.tile.x, u.tile.y, u.tile.w, u.tile.h, u.start, u.end].iter().for_each(|&v| w.u32(v));
                }
            }
            Msg::Request { want } => {
                w.u8(5);
                w.u32(*want);
            }
            Msg::Assign { units, remaining } => {
                w.u8(6);
                w.u32(*remaining);
                w.u32s(units);
            }
            Msg::Close => w.u8(7),
            Msg::Cancel => w.u8(8),
            Msg::Done { unit, device, pixels } => {
                w.u8(9);
                w.u32(*unit);
                w.u32(u32::from(*device));
                w.u32(pixels.len() as u32);
                w.0.extend_from_slice(bytemuck::cast_slice(pixels));
            }
            Msg::Return(units) => {
                w.u8(10);
                w.u32s(units);
            }
            Msg::Report(r) => {
                w.u8(11);
                w.str(&serde_json::to_string(r).expect("a report is plain data"));
            }
        }
        w.0
    }

    pub fn decode(bytes: &[u8]) -> Result<Msg, WireError> {
        let mut r = Reader { bytes, at: 0 };
        let msg = match r.u8()? {
            1 => {
                let host = r.str()?;
                let binary = r.u32()?;
                let format_version = r.u32()?;
                let device = r.result()?;
                let n = r.count(4)?;
                let controllers = (0..n).map(|_| r.str()).collect::<Result<_, _>>()?;
                Msg::Hello(Hello { host, binary, format_version, device, controllers })
            }
            2 => Msg::Status(r.result()?.map(drop)),
            3 => Msg::Verdict(r.result()?.map(drop)),
            4 => {
                let n = r.count(24)?;
                let mut units = Vec::with_capacity(n);
                for _ in 0..n {
                    let v: [u32; 6] = [r.u32()?, r.u32()?, r.u32()?, r.u32()?, r.u32()?, r.u32()?];
                    units.push(Unit { tile: Tile { x: v[0], y: v[1], w: v[2], h: v[3] }, start: v[4], end: v[5] });
                }
                Msg::Units(units)
            }
            5 => Msg::Request { want: r.u32()? },
            6 => {
                let remaining = r.u32()?;
                Msg::Assign { units: r.u32s()?, remaining }
            }
            7 => Msg::Close,
            8 => Msg::Cancel,
            9 => {
                let unit = r.u32()?;
                let device = u16::try_from(r.u32()?).map_err(|_| WireError("a device index over 65535".into()))?;
                let n = r.count(std::mem::size_of::<PixelAccum>())?;
                let raw = r.take(n * std::mem::size_of::<PixelAccum>())?;
                Msg::Done { unit, device, pixels: bytemuck::pod_collect_to_vec(raw) }
            }
            10 => Msg::Return(r.u32s()?),
            11 => Msg::Report(serde_json::from_str(&r.str()?).map_err(|e| WireError(format!("a report: {e}")))?),
            t => return Err(WireError(format!("unknown message kind {t}"))),
        };
        if r.at != bytes.len() {
            return Err(WireError(format!("{} bytes after the message", bytes.len() - r.at)));
        }
        Ok(msg)
    }
}

struct Writer(Vec<u8>);

impl Writer {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.0.extend_from_slice(s.as_bytes());
    }
    fn u32s(&mut self, v: &[u32]) {
        self.u32(v.len() as u32);
        v.iter().for_each(|&x| self.u32(x));
    }
    fn result(&mut self, r: &Result<&str, &str>) {
        match r {
            Ok(s) => {
                self.u8(0);
                self.str(s);
            }
            Err(e) => {
                self.u8(1);
                self.str(e);
            }
        }
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], WireError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or_else(|| WireError(format!("it ends {} bytes early", self.at + n - self.bytes.len())))?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, WireError> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("four bytes")))
    }
    /// A count of items of at least `item` bytes each, checked against what is left.
    fn count(&mut self, item: usize) -> Result<usize, WireError> {
        let n = self.u32()? as usize;
        if n.saturating_mul(item) > self.bytes.len() - self.at {
            return Err(WireError(format!("a count of {n} that the message cannot hold")));
        }
        Ok(n)
    }
    fn str(&mut self) -> Result<String, WireError> {
        let n = self.count(1)?;
        String::from_utf8(self.take(n)?.to_vec()).map_err(|_| WireError("text that is not UTF-8".into()))
    }
    fn u32s(&mut self) -> Result<Vec<u32>, WireError> {
        let n = self.count(4)?;
        (0..n).map(|_| self.u32()).collect()
    }
    fn result(&mut self) -> Result<Result<String, String>, WireError> {
        match self.u8()? {
            0 => Ok(Ok(self.str()?)),
            1 => Ok(Err(self.str()?)),
            t => Err(WireError(format!("a result marked {t}"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn every_kind() -> Vec<Msg> {
        let hello = Hello {
            host: "node2".into(),
            binary: 0xdead_beef,
            format_version: 7,
            device: Ok("omp:2+mic".into()),
            controllers: vec!["omp:2".into(), "mic0".into()],
        };
        let report = Report {
            devices: vec![DeviceStats {
                name: "mic0".into(),
                threads: 8,
                cores: vec![1],
                tiles: 3,
                pixels: 100,
                samples: 400,
                busy_seconds: 0.5,
                offload: Some(crate::offload::Counters {
                    alloc_bytes: 1,
                    update_bytes: 2,
                    tiles_no_copy: 3,
                    transfer_seconds: 0.25,
                    busy_seconds: 0.5,
                }),
                failed: Some("a reason".into()),
            }],
            seconds: 1.5,
            arena_checksum: 42,
            bytes_sent: 9,
            bytes_received: 10,
        };
        let unit = Unit { tile: Tile { x: 1, y: 2, w: 3, h: 4 }, start: 5, end: 6 };
        let px = PixelAccum { rgb: [1, 2, 3], samples: 4 };
        vec![
            Msg::Hello(hello.clone()),
            Msg::Hello(Hello { device: Err("bad spec".into()), ..hello }),
            Msg::Status(Ok(())),
            Msg::Status(Err("no".into())),
            Msg::Verdict(Err("rank 2: no".into())),
            Msg::Units(vec![unit, unit]),
            Msg::Request { want: 3 },
            Msg::Assign { units: vec![4, 5], remaining: 9 },
            Msg::Close,
            Msg::Cancel,
            Msg::Done { unit: 7, device: 1, pixels: vec![px; 12] },
            Msg::Return(vec![1]),
            Msg::Report(report),
        ]
    }

    #[test]
    fn every_message_comes_back_as_sent() {
        for m in every_kind() {
            assert_eq!(Msg::decode(&m.encode()), Ok(m.clone()), "{m:?}");
        }
    }

    /// Every cut and every appended byte is refused with an error.
    #[test]
    fn damaged_messages_are_errors() {
        for m in every_kind() {
            let bytes = m.encode();
            for cut in 0..bytes.len() {
                assert!(Msg::decode(&bytes[..cut]).is_err(), "{m:?} cut at {cut}");
            }
            let mut longer = bytes.clone();
            longer.push(0);
            assert!(Msg::decode(&longer).unwrap_err().0.contains("after the message"));
        }
        assert!(Msg::decode(&[99]).unwrap_err().0.contains("unknown message kind 99"));
        // A count far larger than the message: refused before any allocation.
        let mut huge = vec![9];
        huge.extend_from_slice(&[0; 8]);
        huge.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(Msg::decode(&huge).unwrap_err().0.contains("cannot hold"));
    }
}
