//! The paper's Tables 1 to 4 on this machine: `cargo bench --bench paper`.
//!
//! Options (after `--`): `--scale tiny|small|paper` (default `small`),
//! `--out DIR` (default `target/paper`), `--runs N`, `--no-micro`. Writes a
//! CSV, a Markdown table and PNG/SVG plots per table (the plots with the
//! default `plots` feature) and a `summary.md` (see `phitrace::paper`); the
//! coprocessors are the `phitrace` binary.

use clap::ValueEnum;
use phitrace::paper::{run, PaperOptions, Scale};
use std::path::PathBuf;

fn main() {
    let mut opts = PaperOptions {
        scale: Scale::Small,
        out: PathBuf::from("target/paper"),
        program: Some(PathBuf::from(env!("CARGO_BIN_EXE_phitrace"))),
        runs: None,
        skip_micro: false,
    };
    let mut args = std::env::args().skip(1);
    let fail = |msg: String| -> ! {
        eprintln!("paper: error: {msg}");
        std::process::exit(2)
    };
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| fail(format!("{a} needs a value")));
        match a.as_str() {
            "--scale" => {
                let v = value();
                opts.scale = Scale::from_str(&v, false)
                    .unwrap_or_else(|_| fail(format!("scale '{v}' is not one of tiny, small, paper")));
            }
            "--out" => opts.out = PathBuf::from(value()),
            "--runs" => opts.runs = Some(value().parse().unwrap_or_else(|e| fail(format!("--runs: {e}")))),
            "--no-micro" => opts.skip_micro = true,
            // cargo bench passes --bench to harness-less benches.
            "--bench" => {}
            _ => fail(format!(
                "unknown argument '{a}' (expected --scale tiny|small|paper, --out DIR, --runs N, --no-micro)"
            )),
        }
    }
    match run(&opts) {
        Ok(report) => {
            println!("{}", std::fs::read_to_string(opts.out.join("summary.md")).unwrap_or_default());
            println!(
                "paper: scale {} finished in {:.0} s; files in {}",
                opts.scale,
                report.seconds,
                opts.out.display()
            );
        }
        Err(e) => fail(e.to_string()),
    }
}
