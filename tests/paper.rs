//! The paper-reproduction runner at `--scale tiny`: every configuration
//! ran, and every output file exists and parses. No timing is asserted.
//! With `--no-default-features`, the same runs must have no plot files and
//! a summary.md that says why.

use phitrace::paper::{configurations, run, PaperOptions, Scale, CSV_HEADER};
use std::path::{Path, PathBuf};

/// Whether this build draws plots; without the feature the runs are checked
/// to have none and to say why.
const PLOTS: bool = cfg!(feature = "plots");

fn machine() -> Vec<usize> {
    core_affinity::get_core_ids().map(|c| c.iter().map(|c| c.id).collect()).unwrap_or_else(|| vec![0])
}

/// The CSV's data rows, split into fields (the runner writes no quoted fields here).
fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(CSV_HEADER), "{}", path.display());
    lines
        .map(|l| {
            assert!(!l.contains('"'), "{l}");
            let f: Vec<String> = l.split(',').map(str::to_string).collect();
            assert_eq!(f.len(), 12, "{l}");
            for n in &f[8..11] {
                let v: f64 = n.parse().unwrap_or_else(|e| panic!("{n}: {e}"));
                assert!(v.is_finite() && v >= 0.0, "{l}");
            }
            f
        })
        .collect()
}

fn check_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::Cursor::new(bytes)).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert!(info.width >= 100 && info.height >= 100, "{}", path.display());
    // Something was drawn: not a single colour.
    assert!(buf.iter().any(|&b| b != buf[0]), "{} is blank", path.display());
}

fn check_svg(path: &Path) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(text.trim_start().starts_with("<svg"), "{}", path.display());
    assert!(text.trim_end().ends_with("</svg>"), "{}", path.display());
}

/// Every file of a tiny run in `dir`.
fn check_outputs(dir: &Path) {
    let configs = configurations(&machine());
    let p = Scale::Tiny.params();
    let paper_rows = ["CPU16", "OMP16", "MIC", "OMP15MIC"];
    for (table, labels, points) in [
        (1, configs.iter().map(|c| c.label.as_str()).collect::<Vec<_>>(), p.tiles.len()),
        (4, configs.iter().map(|c| c.label.as_str()).collect(), p.tiles.len()),
        (2, paper_rows.to_vec(), p.resolutions.len()),
        (3, paper_rows.to_vec(), p.samples.len()),
    ] {
        let rows = csv_rows(&dir.join(format!("table{table}.csv")));
        assert_eq!(rows.len(), labels.len() * points, "table {table}");
        for l in &labels {
            assert_eq!(rows.iter().filter(|r| r[2] == *l).count(), points, "table {table}: {l}");
        }
        assert!(rows.iter().all(|r| r[0] == table.to_string()));
        let md = std::fs::read_to_string(dir.join(format!("table{table}.md"))).unwrap();
        for l in &labels {
            let row = md.lines().find(|line| line.starts_with(&format!("| {l} |"))).unwrap_or_else(|| panic!("{l}"));
            // Label, spec and one cell per point.
            assert_eq!(row.matches('|').count(), points + 3, "{row}");
        }
        let mut plots = vec![format!("table{table}")];
        if table == 1 || table == 4 {
            assert!(md.contains("Hybrid efficiency"), "table {table}");
            plots.push(format!("table{table}-efficiency"));
        }
        for stem in plots.iter().filter(|_| PLOTS) {
            check_png(&dir.join(format!("{stem}.png")));
            check_svg(&dir.join(format!("{stem}.svg")));
        }
    }
    let summary = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    for needle in ["table1.csv", "## Scaling", "## Memory", "## Micro benchmarks", "alloc_kg", "round trip"] {
        assert!(summary.contains(needle), "summary.md lacks {needle}");
    }
    if PLOTS {
        assert!(summary.contains("table4.png"), "summary.md lacks table4.png");
    } else {
        check_no_plots(dir, &summary);
    }
}

/// A build without the `plots` feature: no plot files, no links to any,
/// and summary.md says why.
fn check_no_plots(dir: &Path, summary: &str) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        assert!(ext != "png" && ext != "svg", "{} written without the plots feature", path.display());
    }
    assert!(!summary.contains(".png") && !summary.contains(".svg"), "summary.md links plots");
    assert_eq!(summary.matches("without the `plots` feature").count(), 1, "summary.md does not say why");
}

#[test]
fn tiny_scale_through_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let opts = PaperOptions {
        scale: Scale::Tiny,
        out: out.clone(),
        program: Some(PathBuf::from(env!("CARGO_BIN_EXE_phitrace"))),
        runs: None,
        skip_micro: false,
    };
    let report = run(&opts).unwrap();
    assert_eq!(report.sweeps.len(), 4);
    assert!(report.sweeps.iter().all(|s| !s.points.is_empty()));
    assert!(!report.fits.is_empty() && !report.memory.is_empty() && report.micro.len() >= 4);
    assert!(report.files.iter().all(|f| f.is_file()), "{:?}", report.files);
    check_outputs(&out);
}

#[test]
fn tiny_scale_through_the_cli() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_phitrace"))
        .args(["bench", "--scale", "tiny", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    check_outputs(&out);
}

#[test]
fn an_output_dir_that_cannot_be_created_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_phitrace"))
        .args(["bench", "--scale", "tiny", "--out"])
        .arg(file.join("sub"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot create the output directory"), "{err}");
    let bad =
        std::process::Command::new(env!("CARGO_BIN_EXE_phitrace")).args(["bench", "--scale", "huge"]).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("tiny, small, paper"));
}
