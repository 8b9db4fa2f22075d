//! Device specs: which host devices render, with how many threads.
//!
//! - `cpu:N`: N threads, each renders whole tiles (Cycles' original device).
//! - `omp:N`: one controller renders one tile at a time, its sub-tiles taken
//!   dynamically by N threads (`schedule(dynamic, 1)`).
//! - `omp:NxM`: M such controllers at once (the paper's OMP8CPU2 is `omp:8x2`).
//! - `mic`, `mic:K`: every tile on K coprocessor processes, each driven by
//!   its own host controller thread (the paper's MIC column).
//!
//! The paper's names `CPU<n>`, `OMP<n>`, `OMP<n>CPU<m>` and `MIC` are aliases.

use std::fmt;
use thiserror::Error;

/// Most threads one spec may ask for (oversubscription beyond this is a typo).
pub const MAX_THREADS: u32 = 4096;
/// Most coprocessor processes one spec may ask for.
pub const MAX_COPROCESSORS: u32 = 64;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeviceSpec {
    Cpu { threads: u32 },
    Omp { threads: u32, controllers: u32 },
    Mic { count: u32 },
}

#[derive(Debug, Error, PartialEq, Eq)]
pub enum DeviceSpecError {
    #[error("device spec '{0}' is not understood; expected cpu:N, omp:N, omp:NxM, mic or mic:K (or CPU16, OMP16, OMP8CPU2, MIC)")]
    Syntax(String),
    #[error("device spec '{0}': thread and controller counts must be at least 1")]
    Zero(String),
    #[error("device spec '{spec}' asks for {threads} threads; at most {MAX_THREADS} are allowed")]
    TooMany { spec: String, threads: u64 },
    #[error("device spec '{spec}' asks for {count} coprocessors; at most {MAX_COPROCESSORS} are allowed")]
    TooManyCoprocessors { spec: String, count: u32 },
    #[error("device spec '{0}': combining devices with '+' (hybrid rendering) is not available yet")]
    Unavailable(String),
}

impl DeviceSpec {
    /// Host threads rendering (a coprocessor's controller thread only waits).
    pub fn threads(&self) -> u32 {
        match *self {
            DeviceSpec::Cpu { threads } => threads,
            DeviceSpec::Omp { threads, controllers } => threads * controllers,
            DeviceSpec::Mic { .. } => 0,
        }
    }

    /// The paper's name of this configuration, e.g. `OMP8CPU2`.
    pub fn paper_name(&self) -> String {
        match *self {
            DeviceSpec::Cpu { threads } => format!("CPU{threads}"),
            DeviceSpec::Omp { threads, controllers: 1 } => format!("OMP{threads}"),
            DeviceSpec::Omp { threads, controllers } => format!("OMP{threads}CPU{controllers}"),
            DeviceSpec::Mic { count: 1 } => "MIC".into(),
            DeviceSpec::Mic { count } => format!("MIC{count}"),
        }
    }
}

impl fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DeviceSpec::Cpu { threads } => write!(f, "cpu:{threads}"),
            DeviceSpec::Omp { threads, controllers: 1 } => write!(f, "omp:{threads}"),
            DeviceSpec::Omp { threads, controllers } => write!(f, "omp:{threads}x{controllers}"),
            DeviceSpec::Mic { count: 1 } => write!(f, "mic"),
            DeviceSpec::Mic { count } => write!(f, "mic:{count}"),
        }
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

impl std::str::FromStr for DeviceSpec {
    type Err = DeviceSpecError;

    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let s = spec.trim();
        let lower = s.to_ascii_lowercase();
        if lower.contains('+') {
            return Err(DeviceSpecError::Unavailable(s.into()));
        }
        let parsed = if lower == "mic" {
            DeviceSpec::Mic { count: 1 }
        } else if let Some(k) = lower.strip_prefix("mic:") {
            let count = number(k, s)?;
            if count > MAX_COPROCESSORS {
                return Err(DeviceSpecError::TooManyCoprocessors { spec: s.into(), count });
            }
            DeviceSpec::Mic { count }
        } else if let Some(n) = lower.strip_prefix("cpu:") {
            DeviceSpec::Cpu { threads: number(n, s)? }
        } else if let Some(rest) = lower.strip_prefix("omp:") {
            match rest.split_once('x') {
                Some((n, m)) => DeviceSpec::Omp { threads: number(n, s)?, controllers: number(m, s)? },
                None => DeviceSpec::Omp { threads: number(rest, s)?, controllers: 1 },
            }
        } else if let Some(rest) = lower.strip_prefix("omp") {
            // Paper aliases: OMP16, OMP8CPU2.
            match rest.split_once("cpu") {
                Some((n, m)) => DeviceSpec::Omp { threads: number(n, s)?, controllers: number(m, s)? },
                None => DeviceSpec::Omp { threads: number(rest, s)?, controllers: 1 },
            }
        } else if let Some(n) = lower.strip_prefix("cpu") {
            DeviceSpec::Cpu { threads: number(n, s)? }
        } else {
            return Err(DeviceSpecError::Syntax(s.into()));
        };
        if parsed.threads() as u64 > MAX_THREADS as u64 {
            return Err(DeviceSpecError::TooMany { spec: s.into(), threads: parsed.threads() as u64 });
        }
        Ok(parsed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_specs_and_paper_aliases() {
        let p = |s: &str| s.parse::<DeviceSpec>();
        assert_eq!(p("cpu:2"), Ok(DeviceSpec::Cpu { threads: 2 }));
        assert_eq!(p("omp:16"), Ok(DeviceSpec::Omp { threads: 16, controllers: 1 }));
        assert_eq!(p("omp:8x2"), Ok(DeviceSpec::Omp { threads: 8, controllers: 2 }));
        assert_eq!(p("CPU16"), Ok(DeviceSpec::Cpu { threads: 16 }));
        assert_eq!(p("OMP16"), Ok(DeviceSpec::Omp { threads: 16, controllers: 1 }));
        assert_eq!(p("OMP8CPU2"), Ok(DeviceSpec::Omp { threads: 8, controllers: 2 }));
        assert_eq!(p("omp:8x2").unwrap().paper_name(), "OMP8CPU2");
        assert_eq!(p("omp:8x2").unwrap().to_string(), "omp:8x2");
        assert_eq!(p("mic"), Ok(DeviceSpec::Mic { count: 1 }));
        assert_eq!(p("MIC"), Ok(DeviceSpec::Mic { count: 1 }));
        assert_eq!(p("mic:2"), Ok(DeviceSpec::Mic { count: 2 }));
        assert_eq!(p("mic:2").unwrap().to_string(), "mic:2");
    }

    #[test]
    fn rejects_bad_specs_with_the_reason() {
        let p = |s: &str| s.parse::<DeviceSpec>().unwrap_err();
        assert_eq!(p("gpu:1"), DeviceSpecError::Syntax("gpu:1".into()));
        assert_eq!(p("cpu:"), DeviceSpecError::Syntax("cpu:".into()));
        assert_eq!(p("cpu:-1"), DeviceSpecError::Syntax("cpu:-1".into()));
        assert_eq!(p("omp:0"), DeviceSpecError::Zero("omp:0".into()));
        assert_eq!(p("omp:2x0"), DeviceSpecError::Zero("omp:2x0".into()));
        assert!(matches!(p("cpu:99999999999999999999"), DeviceSpecError::TooMany { .. }));
        assert!(matches!(p("omp:100x100"), DeviceSpecError::TooMany { threads: 10000, .. }));
        assert_eq!(p("omp:1+mic"), DeviceSpecError::Unavailable("omp:1+mic".into()));
        assert_eq!(p("mic:0"), DeviceSpecError::Zero("mic:0".into()));
    }
}
