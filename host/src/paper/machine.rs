//! The machine a run measured, for the head of `summary.md`, and the
//! `/proc` probes of this process's resident memory.
//!
//! Reading only: every probe that fails (no `/proc`, another OS) gives
//! `None` or leaves its part out, and must never fail a run, since the
//! figures describe the measurements rather than take part in them. The
//! date conversion is tested below; the rest through the summary of
//! `tests/paper.rs`.

/// The machine the sweeps ran on.
#[derive(Clone, Debug)]
pub struct Machine {
    /// Logical CPUs the configurations were mapped onto.
    pub logical_cpus: usize,
    /// The first `model name` of `/proc/cpuinfo`; VMs often report none.
    pub cpu_model: Option<String>,
    /// The OS, its distribution and kernel, as far as they are readable.
    pub os: String,
    /// UTC, `YYYY-MM-DD HH:MM UTC`.
    pub date: String,
}

impl Machine {
    /// What this machine is, for a run over `logical_cpus` CPUs (the caller
    /// counts them: this file does not decide which cores a run uses).
    pub fn detect(logical_cpus: usize) -> Machine {
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        });
        let pretty = std::fs::read_to_string("/etc/os-release").ok().and_then(|s| {
            s.lines().find_map(|l| l.strip_prefix("PRETTY_NAME=")).map(|v| v.trim_matches('"').to_string())
        });
        let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").ok().map(|s| s.trim().to_string());
        let mut os = std::env::consts::OS.to_string();
        if let Some(p) = pretty {
            os = format!("{os}, {p}");
        }
        if let Some(k) = kernel {
            os = format!("{os}, kernel {k}");
        }
        Machine { logical_cpus, cpu_model, os, date: utc_now() }
    }
}

/// The current time as `YYYY-MM-DD HH:MM UTC`, without a date crate for one line.
fn utc_now() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64;
    utc(secs)
}

/// Seconds since 1970-01-01 00:00 UTC as `YYYY-MM-DD HH:MM UTC`.
fn utc(secs: i64) -> String {
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02} UTC", rem / 3600, rem % 3600 / 60)
}

/// A `kB` field of `/proc/self/status` (`VmRSS:`, `VmHWM:`), in KiB.
pub(super) fn status_kib(key: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(key))?;
    line[key.len()..].trim().trim_end_matches("kB").trim().parse().ok()
}

#[cfg(test)]
mod tests {
    use super::utc;

    #[test]
    fn dates_across_leap_days_and_centuries() {
        assert_eq!(utc(0), "1970-01-01 00:00 UTC");
        assert_eq!(utc(951_782_400), "2000-02-29 00:00 UTC");
        assert_eq!(utc(951_868_799), "2000-02-29 23:59 UTC");
        assert_eq!(utc(1_709_164_800 + 3_600 * 13 + 60 * 7), "2024-02-29 13:07 UTC");
        assert_eq!(utc(-1), "1969-12-31 23:59 UTC");
    }
}
