//! The hidden `phitrace coprocessor` subcommand: the device side of the
//! offload runtime, started by the host with its control socket as
//! standard input (`phitrace_coprocessor::serve`).

use clap::Args;

#[derive(Args)]
pub struct CoprocessorArgs {
    /// Render threads.
    #[arg(long, default_value_t = 4)]
    pub threads: usize,
    /// Logical CPUs to pin to, comma separated.
    #[arg(long, value_delimiter = ',')]
    pub cores: Vec<usize>,
}

/// The coprocessor process: its control socket is standard input.
pub fn run(args: CoprocessorArgs) -> Result<(), String> {
    use std::os::fd::AsFd;
    let fd =
        std::io::stdin().as_fd().try_clone_to_owned().map_err(|e| format!("coprocessor: no control socket: {e}"))?;
    let channel = phitrace_protocol::Channel::from_fd(fd);
    phitrace_coprocessor::serve(
        channel,
        phitrace_coprocessor::ServerConfig { cores: args.cores, threads: args.threads },
    )
    .map_err(|e| format!("coprocessor: {e}"))
}
