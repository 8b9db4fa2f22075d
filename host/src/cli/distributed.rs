//! `phitrace render` as one rank of an MPI job (`--features mpi`): every
//! rank checks its arguments and device spec, rank 0 also loads the scene
//! and builds the arena, then all of them say hello ([`Cluster::join`]) so
//! that any rank's error ends every rank before rendering. Rank 0 shows the
//! progress of every rank's devices and writes the outputs. An error only
//! this rank knows (the others wait for it) aborts the whole job.

use super::progress::ProgressDisplay;
use super::render::{check_args, frame_samples, load, write_outputs, RenderArgs};
use super::signals;
use phitrace::cluster::device_map::DeviceMap;
use phitrace::cluster::mpi::MpiTransport;
use phitrace::cluster::{binary_checksum, hello, Cluster, ClusterError, Transport};
use phitrace::render::{Progress, RenderOptions};
use phitrace::session::Session;

pub fn run(args: RenderArgs, t: &MpiTransport) -> Result<(), String> {
    signals::install()?;
    signals::exit_at_once_as_rank(t.rank());
    match run_rank(args, t) {
        Ok(()) => {
            t.barrier();
            Ok(())
        }
        Err(e) if e.needs_abort() => {
            eprintln!("phitrace: error: rank {}: {e}; ending the job", t.rank());
            t.abort(1)
        }
        Err(e) if e.told_by_rank_0() => {
            // Rank 0 reports it and fails the job: this rank ends quietly,
            // so that mpirun does not stop rank 0 before it has said why.
            t.barrier();
            Ok(())
        }
        Err(e) => {
            // Said before the barrier: once a rank exits non-zero, mpirun stops the others.
            eprintln!("phitrace: error: {e}");
            t.barrier();
            Err(String::new())
        }
    }
}

fn run_rank(args: RenderArgs, t: &MpiTransport) -> Result<(), ClusterError> {
    let rank = t.rank();
    let host = t.host();
    let ready = prepare(&args, rank, &host);
    let binary = binary_checksum().map_err(ClusterError::Local)?;
    let mine = hello(&host, binary, ready.as_ref().map(|(opts, _, _)| opts).map_err(Clone::clone));
    let map = ready.as_ref().ok().and_then(|(_, _, map)| map.clone());
    let cluster = Cluster::join(t, mine, map.as_ref())?;
    let (opts, session, _) = ready.map_err(ClusterError::Local)?;
    if rank != 0 {
        cluster.render(&opts, None, &Progress::default())?;
        return Ok(());
    }
    let session = session.expect("rank 0 loads the scene");
    let names = cluster.device_names();
    if !args.quiet {
        eprintln!("{} ranks, {} devices: {}", t.size(), names.len(), names.join(", "));
    }
    let display = ProgressDisplay::new(!args.quiet, frame_samples(&session, &opts), &names);
    let rendered = display.run(&signals::STOP, |progress| cluster.render(&opts, Some(&session), progress))?;
    let (rendered, ranks) = rendered.expect("rank 0 has the frame");
    write_outputs(&args, &session, &opts, &rendered, ranks).map_err(ClusterError::Job)
}

/// This rank's options (its `--device-map` entry, else `--device`) and, on
/// rank 0, the session; or why this rank cannot render.
fn prepare(
    args: &RenderArgs,
    rank: usize,
    host: &str,
) -> Result<(RenderOptions, Option<Session>, Option<DeviceMap>), String> {
    let map = args.device_map.as_deref().map(str::parse::<DeviceMap>).transpose()?;
    let device = map.as_ref().and_then(|m| m.spec_for(rank, host)).cloned();
    let checked = check_args(args, device, rank == 0)?;
    if rank != 0 {
        return Ok((checked.opts, None, map));
    }
    let (session, opts) = load(args, checked)?;
    Ok((opts, Some(session), map))
}
