//! `phitrace bench`: the paper's Tables 1 to 4 on this machine
//! (`phitrace::paper`); the coprocessors are this executable.

use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct BenchArgs {
    /// tiny (seconds, for tests), small (minutes on 2 cores) or paper (2048x2048, 256 spp, detail 1: hours).
    #[arg(long, default_value = "small")]
    pub scale: phitrace::paper::Scale,
    /// Directory for the CSVs, Markdown tables, plots and summary.md.
    #[arg(long, default_value = "target/paper")]
    pub out: PathBuf,
    /// Runs per point (default: the scale's).
    #[arg(long)]
    pub runs: Option<usize>,
    /// Leave out the memory table and the micro benchmarks.
    #[arg(long)]
    pub no_micro: bool,
    /// Internal: build SCENE:DETAIL in this process and print its memory figures.
    #[arg(long, hide = true, value_name = "SCENE:DETAIL")]
    pub memory_probe: Option<String>,
}

/// `phitrace bench`: the coprocessors are this executable.
pub fn run(args: BenchArgs) -> Result<(), String> {
    if let Some(what) = args.memory_probe {
        println!("{}", phitrace::paper::memory_probe(&what).map_err(|e| e.to_string())?);
        return Ok(());
    }
    let opts = phitrace::paper::PaperOptions {
        scale: args.scale,
        out: args.out,
        program: None,
        runs: args.runs,
        skip_micro: args.no_micro,
    };
    let report = phitrace::paper::run(&opts).map_err(|e| e.to_string())?;
    for f in &report.files {
        println!("{}", f.display());
    }
    Ok(())
}
