//! `SIGINT` and `SIGTERM` during a render: the first stops it cleanly (no
//! more work units are handed out, an image being written is abandoned,
//! nothing is left on disk, the exit status is 128 + the signal); a second
//! one ends the program at once, after removing any named temporary being
//! written (unnamed ones vanish with the process). The coprocessors ignore
//! `SIGINT` (a terminal sends it to the whole process group): the host ends
//! them. Tested with real signals at several moments in `tests/signals.rs`.

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::Signals;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

/// Set by the first signal: whoever does long work checks it.
pub static STOP: AtomicBool = AtomicBool::new(false);
/// The first signal received, 0 before any.
static RECEIVED: AtomicI32 = AtomicI32::new(0);
/// The rank of an MPI job this process is, once it is one (-1 before).
static RANK: AtomicI32 = AtomicI32::new(-1);

/// This process is rank `rank` of an MPI job: a signal ends it at once.
/// `mpirun` signals every rank when one fails or the job is stopped, and
/// a rank that waited for the others could wait for one that is gone
/// (coprocessors end with their host, pending outputs are removed).
#[cfg_attr(not(feature = "mpi"), allow(dead_code))]
pub fn exit_at_once_as_rank(rank: usize) {
    RANK.store(rank as i32, Ordering::SeqCst);
}

/// Start the thread that takes the signals.
pub fn install() -> Result<(), String> {
    let mut signals = Signals::new([SIGINT, SIGTERM]).map_err(|e| format!("cannot handle signals: {e}"))?;
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            for signal in signals.forever() {
                let rank = RANK.load(Ordering::SeqCst);
                if rank >= 0 {
                    phitrace::output::remove_pending();
                    eprintln!(
                        "phitrace: rank {rank}: stopped by {} (mpirun stops every rank when one fails or the job is \
                         stopped); nothing was written",
                        name(signal)
                    );
                    std::process::exit(128 + signal);
                }
                if RECEIVED.compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst).is_ok() {
                    STOP.store(true, Ordering::SeqCst);
                    eprintln!("phitrace: {}: stopping; send it again to stop at once", name(signal));
                } else {
                    phitrace::output::remove_pending();
                    std::process::exit(128 + signal);
                }
            }
        })
        .map(drop)
        .map_err(|e| format!("cannot handle signals: {e}"))
}

/// The signal that stopped the program, if one did.
pub fn received() -> Option<i32> {
    Some(RECEIVED.load(Ordering::SeqCst)).filter(|&s| s != 0)
}

pub fn name(signal: i32) -> &'static str {
    match signal {
        SIGINT => "SIGINT",
        SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}
