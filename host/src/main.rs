//! `phitrace`: the command line. This file holds the command definitions
//! and the dispatch; each subcommand lives in `cli/`.

mod cli;

use clap::{Parser, Subcommand};
use cli::{bench, coprocessor, export, info, render};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "phitrace", version, about = "Hybrid host + coprocessor path tracer")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene to a linear EXR (or an sRGB PNG preview).
    Render(Box<render::RenderArgs>),
    /// List what a scene holds: triangles, lights, textures, arena bytes per section.
    Info(info::InfoArgs),
    /// Write a scene as glTF 2.0 binary, with its environment map and a scene file beside it.
    Export(export::ExportArgs),
    /// The coprocessor side of the offload runtime (started by the host).
    #[command(hide = true)]
    Coprocessor(coprocessor::CoprocessorArgs),
    /// Reproduce the paper's Tables 1 to 4 on this machine: CSV, Markdown, plots and summary.md.
    Bench(bench::BenchArgs),
}

/// `phitrace render`: one rank of an MPI job when a launcher started several
/// (and the `mpi` feature is built in), else a render in this process.
fn render_command(args: render::RenderArgs) -> Result<(), String> {
    #[cfg(feature = "mpi")]
    if let Some(t) = phitrace::cluster::mpi::MpiTransport::init()? {
        return cli::distributed::run(args, &t);
    }
    render::run(args)
}

fn main() -> ExitCode {
    phitrace::heap::reuse_freed_pages();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(args) => render_command(*args),
        Command::Info(args) => info::run(args),
        Command::Export(args) => export::run(args),
        Command::Coprocessor(args) => coprocessor::run(args),
        Command::Bench(args) => bench::run(args),
    };
    match (result, cli::signals::received()) {
        (Ok(()), _) => ExitCode::SUCCESS,
        (Err(_), Some(signal)) => {
            eprintln!("phitrace: stopped by {}; nothing was written", cli::signals::name(signal));
            ExitCode::from(128 + signal as u8)
        }
        (Err(e), None) => {
            // An empty message: another process (rank 0 of an MPI job) reports the error.
            if !e.is_empty() {
                eprintln!("phitrace: error: {e}");
            }
            ExitCode::FAILURE
        }
    }
}
