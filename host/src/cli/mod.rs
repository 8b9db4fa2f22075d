//! The command line: one file per subcommand, plus the scene arguments and
//! value parsers they share. Each subcommand turns its arguments into the
//! library's types and calls the library (the render goes through
//! `phitrace::session::Session`); nothing here renders by itself.

pub mod bench;
pub mod coprocessor;
#[cfg(feature = "mpi")]
pub mod distributed;
pub mod export;
pub mod info;
pub mod progress;
pub mod render;
pub mod scene;
pub mod signals;

/// `N` or `WxH`, each at least 1.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let parse = |v: &str| -> Result<u32, String> {
        match v.trim().parse::<u32>() {
            Ok(0) => Err(format!("'{s}': sizes must be at least 1")),
            Ok(n) => Ok(n),
            Err(_) => Err(format!("'{s}' is not a size (use N or WIDTHxHEIGHT)")),
        }
    };
    match s.split_once(['x', 'X']) {
        Some((w, h)) => Ok((parse(w)?, parse(h)?)),
        None => parse(s).map(|n| (n, n)),
    }
}

/// `x,y,z`: three finite numbers.
pub fn parse_triple(s: &str) -> Result<glam::Vec3, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let bad = || format!("'{s}' is not three numbers x,y,z");
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut v = [0.0f32; 3];
    for (out, p) in v.iter_mut().zip(&parts) {
        *out = p.parse::<f32>().map_err(|_| bad())?;
        if !out.is_finite() {
            return Err(format!("'{s}': {p} is not a finite number"));
        }
    }
    Ok(glam::Vec3::from_array(v))
}

/// Whether option `id` of the running subcommand was given on the command
/// line rather than defaulted (clap's value source), so that a scene file's
/// setting is overridden only by an explicit option.
pub fn given_on_command_line(id: &str) -> bool {
    use clap::{parser::ValueSource, CommandFactory};
    let Ok(m) = crate::Cli::command().try_get_matches_from(std::env::args_os()) else {
        return true;
    };
    m.subcommand()
        .is_none_or(|(_, sub)| sub.try_get_raw(id).is_err() || sub.value_source(id) == Some(ValueSource::CommandLine))
}

/// A size in bytes: `N`, or `N` with K, M, G or T (powers of 1024).
pub fn parse_bytes(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let (digits, unit) = match t.find(|c: char| !c.is_ascii_digit()) {
        Some(i) => t.split_at(i),
        None => (t, ""),
    };
    let shift = match unit.to_ascii_uppercase().trim_end_matches("IB").trim_end_matches('B') {
        "" => 0,
        "K" => 10,
        "M" => 20,
        "G" => 30,
        "T" => 40,
        _ => return Err(format!("'{s}' is not a size (use N, or N with K, M, G or T)")),
    };
    let n: u64 = digits.parse().map_err(|_| format!("'{s}' is not a size (use N, or N with K, M, G or T)"))?;
    n.checked_mul(1 << shift).filter(|&b| b > 0).ok_or_else(|| format!("'{s}': the size must be from 1 byte to 16 EiB"))
}
