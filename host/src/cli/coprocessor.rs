//! The hidden `phitrace coprocessor` subcommand: the device side of the
//! offload runtime, started by the host with its control socket as
//! standard input (`phitrace_coprocessor::serve`).

use clap::Args;
use phitrace_coprocessor::{Fault, ServerConfig};

#[derive(Args)]
pub struct CoprocessorArgs {
    /// Render threads.
    #[arg(long, default_value_t = 4)]
    pub threads: usize,
    /// Logical CPUs to pin to, comma separated.
    #[arg(long, value_delimiter = ',')]
    pub cores: Vec<usize>,
    /// Misbehave as a faulty device would, for the host's fault tests: corrupt-film.
    #[arg(long, hide = true, value_name = "FAULT")]
    pub inject_fault: Option<String>,
}

/// The coprocessor process: its control socket is standard input.
pub fn run(args: CoprocessorArgs) -> Result<(), String> {
    use std::os::fd::AsFd;
    let fd =
        std::io::stdin().as_fd().try_clone_to_owned().map_err(|e| format!("coprocessor: no control socket: {e}"))?;
    let channel = phitrace_protocol::Channel::from_fd(fd);
    let fault = match args.inject_fault.as_deref() {
        None => None,
        Some("corrupt-film") => Some(Fault::CorruptFilm),
        Some(other) => return Err(format!("coprocessor: unknown fault '{other}' (known: corrupt-film)")),
    };
    phitrace_coprocessor::serve(channel, ServerConfig { cores: args.cores, threads: args.threads, fault })
        .map_err(|e| format!("coprocessor: {e}"))
}
