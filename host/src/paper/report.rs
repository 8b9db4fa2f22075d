//! What a run wrote: the [`Report`] of everything measured, each sweep's
//! CSV and Markdown table, and `summary.md` over all of it.
//!
//! Text only, from values already measured: this file must not measure,
//! and it must not draw (`plots.rs` does, in builds with the `plots`
//! feature); it only links the plots where the report says they were
//! drawn. The CSV columns are [`CSV_HEADER`], which `tests/paper.rs` parses
//! back along with the Markdown rows; the summary without plots is tested
//! below.

use super::error::{write_file, PaperError};
use super::machine::Machine;
use super::micro::{MemoryRow, MicroRow};
use super::runner::{fmt_s, Axis, Fit, Sweep};
use super::scale::Scale;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Everything a run measured, and the files it wrote.
#[derive(Clone, Debug)]
pub struct Report {
    /// The scale run and the machine it ran on.
    pub scale: Scale,
    pub machine: Machine,
    /// Tables 1 to 4, in order.
    pub sweeps: Vec<Sweep>,
    /// The scaling exponent per configuration of Tables 2 and 3.
    pub fits: Vec<Fit>,
    /// Empty when the run skipped the memory table and micro benchmarks.
    pub memory: Vec<MemoryRow>,
    pub micro: Vec<MicroRow>,
    /// Every file written, in the order written; summary.md last.
    pub files: Vec<PathBuf>,
    /// Whether the PNG and SVG plots were drawn: false in a build without the
    /// `plots` feature, and then summary.md says so instead of linking them.
    pub plots_drawn: bool,
    /// Wall time of the whole run.
    pub seconds: f64,
}

/// Why a run has no plots, in summary.md and on stderr.
pub(super) const NO_PLOTS: &str =
    "Plots were not drawn because this binary was built without the `plots` feature (on by default).";

/// A CSV field, quoted where it holds a comma, quote or newline (RFC 4180).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The CSV header of every sweep.
pub const CSV_HEADER: &str = "table,scene,config,spec,cores,tile,resolution,spp,median_s,min_s,max_s,runs";

/// One sweep's points as CSV, one row per point, [`CSV_HEADER`] first.
fn sweep_csv(s: &Sweep) -> String {
    let mut out = format!("{CSV_HEADER}\n");
    for p in &s.points {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{t}x{t},{r}x{r},{},{:.6},{:.6},{:.6},{}",
            p.table,
            csv_field(&p.scene),
            csv_field(&p.label),
            csv_field(&p.spec),
            csv_field(&p.cores),
            p.spp,
            p.median_s,
            p.min_s,
            p.max_s,
            p.runs,
            t = p.tile,
            r = p.res,
        );
    }
    out
}

/// A column heading: `64x64` for sides, the plain count for samples.
fn axis_name(a: Axis, x: u32) -> String {
    match a {
        Axis::Tile | Axis::Resolution => format!("{x}x{x}"),
        Axis::Samples => x.to_string(),
    }
}

/// The heading of a sweep's table, as in summary.md and the sweep's Markdown file.
fn sweep_title(s: &Sweep) -> String {
    let what = match s.axis {
        Axis::Tile => "time against tile size",
        Axis::Resolution => "time against resolution",
        Axis::Samples => "time against samples per pixel",
    };
    format!("Table {}: {}, {} ({} triangles, detail {}), {}", s.table, what, s.scene, s.triangles, s.detail, s.fixed)
}

/// The table laid out like the paper's: a row per configuration, a column per axis value.
pub fn sweep_markdown(s: &Sweep, runs: usize) -> String {
    let mut out = format!("### {}\n\nSeconds, median of {runs} run(s).", sweep_title(s));
    if s.axis == Axis::Tile {
        out.push_str(" Tile 16x16 stands in for the paper's 32x32; the last column is the full frame.");
    }
    out.push_str("\n\n| configuration | spec |");
    for &x in &s.xs {
        let _ = write!(out, " {} |", axis_name(s.axis, x));
    }
    out.push_str("\n|---|---|");
    out.push_str(&"---|".repeat(s.xs.len()));
    out.push('\n');
    for c in &s.configs {
        let spec = match c.cop_cores {
            Some(k) => format!("`{}` (coprocessor on {k} core(s))", c.spec),
            None => format!("`{}`", c.spec),
        };
        let _ = write!(out, "| {} | {spec} |", c.label);
        for &x in &s.xs {
            match s.point(&c.label, x) {
                Some(p) => {
                    let _ = write!(out, " {} |", fmt_s(p.median_s));
                }
                None => out.push_str(" - |"),
            }
        }
        out.push('\n');
    }
    let eff = s.efficiency();
    if !eff.is_empty() {
        let _ = write!(
            out,
            "\nHybrid efficiency: ideal `1/(1/T_host + 1/T_mic)` from the single-device rows of this table, over the measured time.\n\n| hybrid | parts |"
        );
        for &x in &s.xs {
            let _ = write!(out, " {} |", axis_name(s.axis, x));
        }
        out.push_str("\n|---|---|");
        out.push_str(&"---|".repeat(s.xs.len()));
        out.push('\n');
        for c in &s.configs {
            let Some((h, m)) = &c.parts else { continue };
            let _ = write!(out, "| {} | {h} + {m} |", c.label);
            for &x in &s.xs {
                match eff.iter().find(|e| e.0 == c.label && e.1 == x) {
                    Some(e) => {
                        let _ = write!(out, " {:.2} |", e.4);
                    }
                    None => out.push_str(" - |"),
                }
            }
            out.push('\n');
        }
    }
    out
}

/// Write a sweep's `<name>.csv` and `<name>.md` into `dir`.
pub(super) fn write_sweep(dir: &Path, s: &Sweep, runs: usize) -> Result<Vec<PathBuf>, PaperError> {
    let name = s.name();
    let csv = dir.join(format!("{name}.csv"));
    write_file(&csv, sweep_csv(s).as_bytes())?;
    let md = dir.join(format!("{name}.md"));
    write_file(&md, sweep_markdown(s, runs).as_bytes())?;
    Ok(vec![csv, md])
}

/// The last component of a path, for a link relative to the output directory.
fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(String::new, |f| f.to_string_lossy().into_owned())
}

/// `summary.md`: the machine, every table, the scaling fit, memory, micro
/// benchmarks and links, so that one file tells a reader what ran where.
/// Plots are linked and shown only where `r.plots_drawn`; otherwise one
/// line under the machine says why there are none.
pub fn summary_markdown(r: &Report, runs: usize) -> String {
    let m = &r.machine;
    let mut out = format!(
        "# Phitrace: the paper's tables, scale `{}`\n\n- date: {}\n- machine: {} logical CPUs, {}\n- OS: {}\n- runs per point: {runs} (median; min and max in the CSVs)\n- total time: {:.0} s\n\n",
        r.scale,
        m.date,
        m.logical_cpus,
        m.cpu_model.as_deref().unwrap_or("CPU model not readable"),
        m.os,
        r.seconds
    );
    if !r.plots_drawn {
        let _ = write!(out, "{NO_PLOTS}\n\n");
    }
    out.push_str("## Configurations\n\n| label | spec | controllers on this machine |\n|---|---|---|\n");
    if let Some(s) = r.sweeps.iter().find(|s| s.axis == Axis::Tile) {
        for c in &s.configs {
            let spec = match c.cop_cores {
                Some(k) => format!("`{}`, coprocessor on {k} core(s)", c.spec),
                None => format!("`{}`", c.spec),
            };
            let _ = writeln!(out, "| {} | {spec} | {} |", c.label, c.mapping);
        }
    }
    out.push_str("\n## Tables\n\n");
    for s in &r.sweeps {
        let n = s.name();
        let _ = write!(out, "{}\n\nFiles: [{n}.csv]({n}.csv), [{n}.md]({n}.md)", sweep_markdown(s, runs));
        if !r.plots_drawn {
            out.push_str("\n\n");
            continue;
        }
        let _ = write!(out, ", plot [{n}.png]({n}.png) / [{n}.svg]({n}.svg)");
        if s.axis == Axis::Tile {
            let _ = write!(
                out,
                ", efficiency [{n}-efficiency.png]({n}-efficiency.png) / [{n}-efficiency.svg]({n}-efficiency.svg)"
            );
        }
        let _ = write!(out, "\n\n![{n}]({n}.png)\n\n");
    }
    out.push_str("## Scaling\n\nExponent `b` of `time ~ (pixels x samples)^b`, least squares on logs over the points of Tables 2 and 3 (1 = linear; below 1: fixed costs such as coprocessor start-up and idle cores at small sizes weigh more).\n\n| configuration | exponent | points |\n|---|---|---|\n");
    for f in &r.fits {
        let _ = writeln!(out, "| {} | {:.3} | {} |", f.label, f.exponent, f.points);
    }
    if !r.memory.is_empty() {
        out.push_str("\n## Memory against triangle count\n\nArena bytes, and the peak resident memory of building and encoding (VmHWM) over the resident memory before, measured in a fresh `phitrace bench --memory-probe` process per row.\n\n| scene | detail | triangles | arena MiB | arena bytes / triangle | build peak MiB | build s |\n|---|---|---|---|---|---|---|\n");
        for row in &r.memory {
            let peak = row.build_peak_bytes.map_or("n/a".to_string(), |b| format!("{:.1}", b as f64 / 1048576.0));
            let _ = writeln!(
                out,
                "| {} | {} | {} | {:.1} | {:.0} | {peak} | {:.2} |",
                row.scene,
                row.detail,
                row.triangles,
                row.arena_bytes as f64 / 1048576.0,
                row.arena_bytes as f64 / row.triangles.max(1) as f64,
                row.build_seconds
            );
        }
    }
    if !r.micro.is_empty() {
        out.push_str("\n## Micro benchmarks\n\nEach with its reference, measured in the same run.\n\n| measurement | figure | reference | reference figure | ratio |\n|---|---|---|---|---|\n");
        for row in &r.micro {
            let _ = writeln!(
                out,
                "| {} | {:.3} {u} | {} | {:.3} {u} | {:.2} |",
                row.name,
                row.figure,
                row.reference_name,
                row.reference,
                row.figure / row.reference,
                u = row.unit
            );
        }
    }
    out.push_str("\n## Files\n\n");
    for f in &r.files {
        let n = file_name(f);
        let _ = writeln!(out, "- [{n}]({n})");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::{summary_markdown, Report, NO_PLOTS};
    use crate::paper::configs::{Config, Role};
    use crate::paper::machine::Machine;
    use crate::paper::runner::{Axis, Point, Sweep};
    use crate::paper::scale::Scale;
    use std::path::PathBuf;

    /// A report of one tile sweep with one point, with the files a run with
    /// or without plots writes for it.
    fn report(plots_drawn: bool) -> Report {
        let config = Config {
            label: "CPU16".into(),
            spec: "cpu:2".into(),
            cop_cores: None,
            mapping: "cpu0 2 thr on cpu 0-1".into(),
            role: Role::Paper,
            parts: None,
        };
        let point = Point {
            table: 1,
            scene: "tatra".into(),
            label: "CPU16".into(),
            spec: "cpu:2".into(),
            cores: config.mapping.clone(),
            tile: 16,
            res: 16,
            spp: 1,
            median_s: 0.5,
            min_s: 0.4,
            max_s: 0.6,
            runs: 3,
        };
        let sweep = Sweep {
            table: 1,
            scene: "tatra".into(),
            detail: 0.001,
            triangles: 100,
            axis: Axis::Tile,
            xs: vec![16],
            configs: vec![config],
            points: vec![point],
            fixed: "16x16 px, 1 spp, 4 bounces".into(),
        };
        let mut files: Vec<PathBuf> = ["out/table1.csv", "out/table1.md"].map(PathBuf::from).to_vec();
        if plots_drawn {
            files.extend(["out/table1.png", "out/table1.svg"].map(PathBuf::from));
        }
        Report {
            scale: Scale::Tiny,
            machine: Machine {
                logical_cpus: 2,
                cpu_model: None,
                os: "linux".into(),
                date: "2026-01-01 00:00 UTC".into(),
            },
            sweeps: vec![sweep],
            fits: Vec::new(),
            memory: Vec::new(),
            micro: Vec::new(),
            files,
            plots_drawn,
            seconds: 1.0,
        }
    }

    #[test]
    fn a_summary_without_plots_says_why_once_and_links_none() {
        let md = summary_markdown(&report(false), 3);
        assert!(NO_PLOTS.contains("built without the `plots` feature"));
        assert_eq!(md.matches(NO_PLOTS).count(), 1, "{md}");
        assert!(!md.contains(".png") && !md.contains(".svg"), "{md}");
        assert!(md.contains("Files: [table1.csv](table1.csv), [table1.md](table1.md)\n"), "{md}");
        assert!(md.contains("| CPU16 | `cpu:2` | 0.500 |"), "{md}");
    }

    #[test]
    fn a_summary_with_plots_links_and_shows_them() {
        let md = summary_markdown(&report(true), 3);
        assert!(!md.contains(NO_PLOTS), "{md}");
        for link in
            ["plot [table1.png](table1.png) / [table1.svg](table1.svg)", "![table1](table1.png)", "- [table1.svg]"]
        {
            assert!(md.contains(link), "{link}\n{md}");
        }
    }
}
