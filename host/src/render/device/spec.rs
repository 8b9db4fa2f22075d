//! Device specs: which devices render, with how many threads.
//!
//! A spec is one or more parts joined with `+`; every part's controllers
//! take tiles from one shared queue at the same time.
//!
//! - `cpu:N`: N threads, each renders whole tiles (Cycles' original device).
//! - `omp:N`: one controller renders one tile at a time, its sub-tiles taken
//!   dynamically by N threads (`schedule(dynamic, 1)`).
//! - `omp:NxM`: M such controllers at once (the paper's OMP8CPU2 is `omp:8x2`).
//! - `mic`, `mic:K`: every tile it takes on one of K coprocessor processes,
//!   each driven by its own host controller thread (the paper's MIC column).
//!
//! So the paper's OMP15MIC is `omp:15+mic` and OMP8CPU2MIC is `omp:8x2+mic`.
//! The paper's names `CPU<n>`, `OMP<n>`, `OMP<n>CPU<m>`, `MIC`, `OMP<n>MIC`
//! and `OMP<n>CPU<m>MIC` are aliases.

use std::fmt;
use thiserror::Error;

/// Most threads one spec may ask for (oversubscription beyond this is a typo).
pub const MAX_THREADS: u32 = 4096;
/// Most coprocessor processes one spec may ask for.
pub const MAX_COPROCESSORS: u32 = 64;

/// One part of a spec.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Device {
    Cpu { threads: u32 },
    Omp { threads: u32, controllers: u32 },
    Mic { count: u32 },
}

/// A whole device spec: its parts, in the order given.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeviceSpec {
    pub parts: Vec<Device>,
}

#[derive(Debug, Error, PartialEq, Eq)]
pub enum DeviceSpecError {
    #[error(
        "device spec '{0}' is not understood; expected parts cpu:N, omp:N, omp:NxM, mic or mic:K joined with '+' \
         (or the paper's names CPU16, OMP16, OMP8CPU2, MIC, OMP15MIC, OMP8CPU2MIC)"
    )]
    Syntax(String),
    #[error("device spec '{0}': thread, controller and coprocessor counts must be at least 1")]
    Zero(String),
    #[error("device spec '{spec}' asks for {threads} threads; at most {MAX_THREADS} are allowed")]
    TooMany { spec: String, threads: u64 },
    #[error("device spec '{spec}' asks for {count} coprocessors; at most {MAX_COPROCESSORS} are allowed")]
    TooManyCoprocessors { spec: String, count: u32 },
}

impl Device {
    /// Host threads that render (a coprocessor's controller thread only waits).
    pub fn host_threads(&self) -> u32 {
        match *self {
            Device::Cpu { threads } => threads,
            Device::Omp { threads, controllers } => threads * controllers,
            Device::Mic { .. } => 0,
        }
    }

    fn paper_name(&self) -> String {
        match *self {
            Device::Cpu { threads } => format!("CPU{threads}"),
            Device::Omp { threads, controllers: 1 } => format!("OMP{threads}"),
            Device::Omp { threads, controllers } => format!("OMP{threads}CPU{controllers}"),
            Device::Mic { count: 1 } => "MIC".into(),
            Device::Mic { count } => format!("MIC{count}"),
        }
    }
}

impl fmt::Display for Device {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Device::Cpu { threads } => write!(f, "cpu:{threads}"),
            Device::Omp { threads, controllers: 1 } => write!(f, "omp:{threads}"),
            Device::Omp { threads, controllers } => write!(f, "omp:{threads}x{controllers}"),
            Device::Mic { count: 1 } => write!(f, "mic"),
            Device::Mic { count } => write!(f, "mic:{count}"),
        }
    }
}

impl DeviceSpec {
    pub fn single(device: Device) -> DeviceSpec {
        DeviceSpec { parts: vec![device] }
    }

    /// Host threads rendering, over all parts.
    pub fn threads(&self) -> u32 {
        self.parts.iter().map(Device::host_threads).sum()
    }

    /// Coprocessor processes, over all parts.
    pub fn coprocessors(&self) -> u32 {
        self.parts.iter().map(|d| if let Device::Mic { count } = d { *count } else { 0 }).sum()
    }

    /// The paper's name of this configuration, e.g. `OMP8CPU2MIC`.
    pub fn paper_name(&self) -> String {
        self.parts.iter().map(Device::paper_name).collect()
    }
}

impl fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, d) in self.parts.iter().enumerate() {
            if i > 0 {
                f.write_str("+")?;
            }
            write!(f, "{d}")?;
        }
        Ok(())
    }
}

fn number(s: &str, spec: &str) -> Result<u32, DeviceSpecError> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return Err(DeviceSpecError::Syntax(spec.into()));
    }
    let n: u64 = s.parse().map_err(|_| DeviceSpecError::TooMany { spec: spec.into(), threads: u64::MAX })?;
    if n == 0 {
        return Err(DeviceSpecError::Zero(spec.into()));
    }
    if n > MAX_THREADS as u64 {
        return Err(DeviceSpecError::TooMany { spec: spec.into(), threads: n });
    }
    Ok(n as u32)
}

/// Split a paper alias (`OMP8CPU2MIC`) into the parts it names.
fn paper_parts(lower: &str) -> Option<Vec<String>> {
    let mut rest = lower;
    let mut parts = Vec::new();
    while !rest.is_empty() {
        let digits = |s: &str| s.bytes().take_while(u8::is_ascii_digit).count();
        if let Some(r) = rest.strip_prefix("omp") {
            let n = digits(r);
            let (threads, r) = r.split_at(n);
            if let Some(r2) = r.strip_prefix("cpu") {
                let m = digits(r2);
                let (controllers, r3) = r2.split_at(m);
                parts.push(format!("omp:{threads}x{controllers}"));
                rest = r3;
            } else {
                parts.push(format!("omp:{threads}"));
                rest = r;
            }
        } else if let Some(r) = rest.strip_prefix("cpu") {
            let n = digits(r);
            parts.push(format!("cpu:{}", &r[..n]));
            rest = &r[n..];
        } else if let Some(r) = rest.strip_prefix("mic") {
            let n = digits(r);
            parts.push(if n == 0 { "mic".into() } else { format!("mic:{}", &r[..n]) });
            rest = &r[n..];
        } else {
            return None;
        }
    }
    Some(parts)
}

fn parse_part(part: &str, spec: &str) -> Result<Device, DeviceSpecError> {
    if part == "mic" {
        Ok(Device::Mic { count: 1 })
    } else if let Some(k) = part.strip_prefix("mic:") {
        let count = number(k, spec)?;
        if count > MAX_COPROCESSORS {
            return Err(DeviceSpecError::TooManyCoprocessors { spec: spec.into(), count });
        }
        Ok(Device::Mic { count })
    } else if let Some(n) = part.strip_prefix("cpu:") {
        Ok(Device::Cpu { threads: number(n, spec)? })
    } else if let Some(rest) = part.strip_prefix("omp:") {
        match rest.split_once('x') {
            Some((n, m)) => Ok(Device::Omp { threads: number(n, spec)?, controllers: number(m, spec)? }),
            None => Ok(Device::Omp { threads: number(rest, spec)?, controllers: 1 }),
        }
    } else {
        Err(DeviceSpecError::Syntax(spec.into()))
    }
}

impl std::str::FromStr for DeviceSpec {
    type Err = DeviceSpecError;

    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let s = spec.trim();
        let lower = s.to_ascii_lowercase();
        let mut parts = Vec::new();
        for raw in lower.split('+') {
            let raw = raw.trim();
            if raw.contains(':') || raw == "mic" {
                parts.push(parse_part(raw, s)?);
            } else {
                let Some(named) = paper_parts(raw).filter(|p| !p.is_empty()) else {
                    return Err(DeviceSpecError::Syntax(s.into()));
                };
                for p in named {
                    parts.push(parse_part(&p, s)?);
                }
            }
        }
        let spec = DeviceSpec { parts };
        if spec.threads() as u64 > MAX_THREADS as u64 {
            return Err(DeviceSpecError::TooMany { spec: s.into(), threads: spec.threads() as u64 });
        }
        if spec.coprocessors() > MAX_COPROCESSORS {
            return Err(DeviceSpecError::TooManyCoprocessors { spec: s.into(), count: spec.coprocessors() });
        }
        Ok(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Result<DeviceSpec, DeviceSpecError> {
        s.parse()
    }

    #[test]
    fn parses_specs_and_paper_aliases() {
        let one = |d| Ok(DeviceSpec::single(d));
        assert_eq!(p("cpu:2"), one(Device::Cpu { threads: 2 }));
        assert_eq!(p("omp:16"), one(Device::Omp { threads: 16, controllers: 1 }));
        assert_eq!(p("omp:8x2"), one(Device::Omp { threads: 8, controllers: 2 }));
        assert_eq!(p("CPU16"), one(Device::Cpu { threads: 16 }));
        assert_eq!(p("OMP16"), one(Device::Omp { threads: 16, controllers: 1 }));
        assert_eq!(p("OMP8CPU2"), one(Device::Omp { threads: 8, controllers: 2 }));
        assert_eq!(p("mic"), one(Device::Mic { count: 1 }));
        assert_eq!(p("MIC"), one(Device::Mic { count: 1 }));
        assert_eq!(p("mic:2"), one(Device::Mic { count: 2 }));
        let hybrid = p("omp:8x2+mic:2").unwrap();
        assert_eq!(hybrid.parts, vec![Device::Omp { threads: 8, controllers: 2 }, Device::Mic { count: 2 }]);
        assert_eq!(hybrid.to_string(), "omp:8x2+mic:2");
        assert_eq!(hybrid.paper_name(), "OMP8CPU2MIC2");
        assert_eq!((hybrid.threads(), hybrid.coprocessors()), (16, 2));
        assert_eq!(p("OMP15MIC"), p("omp:15+mic"));
        assert_eq!(p("OMP8CPU2MIC"), p("omp:8x2+mic"));
        assert_eq!(p("omp:15+mic").unwrap().paper_name(), "OMP15MIC");
        assert_eq!(p("cpu:2+mic").unwrap().paper_name(), "CPU2MIC");
        assert_eq!(p(" cpu:1 + mic ").unwrap().to_string(), "cpu:1+mic");
    }

    #[test]
    fn rejects_bad_specs_with_the_reason() {
        let e = |s: &str| p(s).unwrap_err();
        assert_eq!(e("gpu:1"), DeviceSpecError::Syntax("gpu:1".into()));
        assert_eq!(e("cpu:"), DeviceSpecError::Syntax("cpu:".into()));
        assert_eq!(e("cpu:-1"), DeviceSpecError::Syntax("cpu:-1".into()));
        assert_eq!(e("omp:2+"), DeviceSpecError::Syntax("omp:2+".into()));
        assert_eq!(e("omp:0"), DeviceSpecError::Zero("omp:0".into()));
        assert_eq!(e("omp:2x0"), DeviceSpecError::Zero("omp:2x0".into()));
        assert_eq!(e("mic:0"), DeviceSpecError::Zero("mic:0".into()));
        assert!(matches!(e("cpu:99999999999999999999"), DeviceSpecError::TooMany { .. }));
        assert!(matches!(e("omp:100x100"), DeviceSpecError::TooMany { threads: 10000, .. }));
        assert!(matches!(e("mic:40+mic:40"), DeviceSpecError::TooManyCoprocessors { count: 80, .. }));
        assert_eq!(e("OMPXMIC"), DeviceSpecError::Syntax("OMPXMIC".into()));
    }
}
