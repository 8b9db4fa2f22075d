//! Starting a coprocessor process and reaping it: the command line, the
//! control socket as its standard input, and what it must not inherit (any
//! other descriptor of the host, the terminal's `SIGINT`).

use super::{CoprocessorConfig, OffloadError};
use phitrace_protocol::Channel;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// Start the coprocessor of `config`; its end of the channel is its standard input.
pub(super) fn start(config: &CoprocessorConfig) -> Result<(Child, Channel), OffloadError> {
    let name = config.name.clone();
    let (channel, theirs) = Channel::pair().map_err(|source| OffloadError::Memory { name: name.clone(), source })?;
    let cores: Vec<String> = config.cores.iter().map(|c| c.to_string()).collect();
    let mut cmd = std::process::Command::new(&config.program);
    cmd.arg("coprocessor").arg("--threads").arg(config.threads.to_string());
    if !cores.is_empty() {
        cmd.arg("--cores").arg(cores.join(","));
    }
    // The child's end of the control socket is its standard input; it
    // inherits no other descriptor of this process.
    cmd.stdin(Stdio::from(theirs)).stdout(Stdio::null()).stderr(Stdio::inherit());
    // A terminal's Ctrl-C goes to the whole process group; the host
    // decides when its coprocessors end, so they ignore it.
    // SAFETY: the closure runs in the forked child before exec and only
    // makes raw system calls (close_range, getrlimit, fcntl, signal),
    // which are async-signal-safe; it allocates nothing and touches no
    // lock.
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(&mut cmd, || {
            close_on_exec_from(3);
            libc::signal(libc::SIGINT, libc::SIG_IGN);
            Ok(())
        });
    }
    let child = cmd.spawn().map_err(|source| OffloadError::Spawn {
        name,
        program: config.program.display().to_string(),
        source,
    })?;
    Ok((child, channel))
}

/// Wait up to `grace` for `child` to exit, then kill it; always reap it.
/// How it ended.
pub(super) fn reap(child: &mut Child, grace: Duration) -> String {
    let deadline = Instant::now() + grace;
    loop {
        match child.try_wait() {
            Ok(Some(s)) => return s.to_string(),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(2)),
            Ok(None) => {
                let _ = child.kill();
                return child.wait().map(|s| s.to_string()).unwrap_or_else(|e| e.to_string());
            }
            Err(e) => return e.to_string(),
        }
    }
}

/// Mark every descriptor from `first` on close-on-exec, so that a child
/// starts with its standard streams only. Called between fork and exec:
/// raw system calls only (async-signal-safe), no allocation.
fn close_on_exec_from(first: u32) {
    // SAFETY: close_range takes plain integers; with CLOSE_RANGE_CLOEXEC it
    // only sets a flag on descriptors that exist.
    let done = unsafe { libc::syscall(libc::SYS_close_range, first, u32::MAX, libc::CLOSE_RANGE_CLOEXEC) } == 0;
    if done {
        return;
    }
    // Kernels before 5.11: every descriptor below the limit, one by one.
    let mut limit = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes the struct it is given.
    let max = if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } == 0 {
        limit.rlim_cur.min(1 << 20) as i32
    } else {
        1024
    };
    for fd in first as i32..max {
        // SAFETY: F_SETFD on a descriptor that may not exist fails with
        // EBADF and changes nothing.
        unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) };
    }
}
