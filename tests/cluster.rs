//! The distributed render's protocol (host/src/cluster), with ranks as
//! threads of this process (no MPI needed): the same bits as one process
//! for every mix of rank counts, device specs and tile sizes, every unit
//! exactly once, a rank whose devices all fail, and the errors rank 0
//! reports before rendering. `tests/mpi.rs` runs the same under `mpirun`.

mod common;
use common::*;
use phitrace::cluster::device_map::DeviceMap;
use phitrace::cluster::local::LocalTransport;
use phitrace::cluster::wire::Hello;
use phitrace::cluster::{hello, Cluster, ClusterError};
use phitrace::render::{Film, Progress, RenderOptions};
use phitrace::session::Session;
use phitrace::summary::RankSummary;

/// What rank 0 returns: the film, the number of units rendered other than
/// once, each rank's figures; or rank 0's error and every worker's.
type Outcome = Result<Frame, (String, Vec<String>)>;
type Frame = (Film, usize, Vec<RankSummary>);

/// Render `session` with one thread per entry of `specs` (rank i renders
/// with `specs[i]`); `tweak` may change a rank's hello before it is sent.
fn distributed(
    session: &Session,
    specs: &[RenderOptions],
    map: Option<&str>,
    tweak: impl Fn(usize, &mut Hello) + Sync,
) -> Outcome {
    distributed_stopped(session, specs, map, tweak, false)
}

/// [`distributed`], with rank 0's render stopped before it starts when `stop` is set.
fn distributed_stopped(
    session: &Session,
    specs: &[RenderOptions],
    map: Option<&str>,
    tweak: impl Fn(usize, &mut Hello) + Sync,
    stop: bool,
) -> Outcome {
    let ends = LocalTransport::job(specs.len());
    let map: Option<DeviceMap> = map.map(|m| m.parse().unwrap());
    let results: Vec<Result<Option<Frame>, ClusterError>> = std::thread::scope(|s| {
        let handles: Vec<_> = ends
            .iter()
            .zip(specs)
            .enumerate()
            .map(|(rank, (t, opts))| {
                let (map, tweak) = (map.as_ref(), &tweak);
                s.spawn(move || {
                    let mut mine = hello(&format!("node{}", rank / 2 + 1), 1234, Ok(opts));
                    tweak(rank, &mut mine);
                    let cluster = Cluster::join(t, mine, map)?;
                    let progress = Progress::for_controllers(if rank == 0 { cluster.device_names().len() } else { 0 });
                    if stop && rank == 0 {
                        progress.cancel();
                    }
                    let out = cluster.render(opts, (rank == 0).then_some(session), &progress)?;
                    Ok(out.map(|(r, ranks)| (r.film, r.stats.units_repeated, ranks)))
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut results = results.into_iter();
    let first = results.next().unwrap();
    let others: Vec<String> = results.filter_map(|r| r.err().map(|e| e.to_string())).collect();
    match first {
        Ok(Some(out)) => {
            assert!(others.is_empty(), "rank 0 succeeded, others failed: {others:?}");
            Ok(out)
        }
        Ok(None) => panic!("rank 0 returned no frame"),
        Err(e) => Err((e.to_string(), others)),
    }
}

fn with_mic(device: &str, tile: u32) -> RenderOptions {
    let mut opts = options(device, 4, tile);
    opts.coprocessor.threads = Some(2);
    opts
}

/// The determinism contract across ranks, on a scene with textures, an HDR
/// environment and glass: 1, 2 and 3 ranks, cpu, omp, mic and mixed specs,
/// several tile sizes, the same bits as one process; every unit once, and
/// every rank's arena has rank 0's checksum.
#[test]
fn every_rank_count_spec_and_tile_size_gives_identical_images() {
    let scene = phitrace::builtin::tatra::tatra(0.003);
    let session = Session::new(&scene, &settings(48, 32, 5)).unwrap();
    let reference = session.film(&options("cpu:1", 4, 16)).unwrap();
    let mixes: [&[&str]; 5] = [
        &["cpu:1"],
        &["omp:1", "cpu:1"],
        &["mic", "omp:1x2"],
        &["cpu:1", "mic", "omp:1"],
        &["omp:1+mic", "cpu:1", "cpu:2"],
    ];
    for mix in mixes {
        for tile in [8, 16, 48] {
            let specs: Vec<RenderOptions> = mix.iter().map(|d| with_mic(d, tile)).collect();
            let (film, repeated, ranks) = distributed(&session, &specs, None, |_, _| ()).unwrap();
            let differing = film.pixels.iter().zip(&reference.pixels).filter(|(a, b)| a != b).count();
            assert_eq!(differing, 0, "{mix:?} tile {tile}: {differing} pixels differ");
            assert_eq!(repeated, 0, "{mix:?} tile {tile}");
            assert_eq!(ranks.len(), mix.len());
            let samples: u64 = ranks.iter().map(|r| r.samples).sum();
            assert_eq!(samples, 48 * 32 * 4, "{mix:?} tile {tile}: samples over all ranks");
            assert!(ranks.iter().all(|r| r.arena_checksum == ranks[0].arena_checksum));
        }
    }
}

/// A rank whose only device cannot start gives its units back; the other
/// ranks render the frame to the same bits, and the summary says so.
#[test]
fn a_rank_whose_devices_fail_gives_its_units_to_the_others() {
    let session = Session::new(&phitrace::builtin::cornell(), &settings(40, 30, 3)).unwrap();
    let reference = session.film(&options("cpu:1", 4, 8)).unwrap();
    let mut broken = with_mic("mic", 8);
    broken.coprocessor.program = Some("/nonexistent/phitrace-coprocessor".into());
    let specs = [with_mic("cpu:1", 8), broken, with_mic("omp:1", 8)];
    let (film, repeated, ranks) = distributed(&session, &specs, None, |_, _| ()).unwrap();
    assert_eq!(film.pixels, reference.pixels);
    assert_eq!(repeated, 0);
    assert_eq!(ranks[1].samples, 0, "the broken rank rendered nothing");
    assert!(ranks[0].samples > 0 && ranks[2].samples > 0);
}

/// Errors found before rendering end every rank, with rank 0 naming the
/// rank and the problem.
#[test]
fn bad_jobs_are_refused_before_rendering() {
    let session = Session::new(&phitrace::builtin::cornell(), &settings(32, 32, 2)).unwrap();
    let two = [options("cpu:1", 2, 16), options("cpu:1", 2, 16)];
    let refused = |specs: &[RenderOptions], map: Option<&str>, tweak: &(dyn Fn(usize, &mut Hello) + Sync)| {
        let (e, others) = distributed(&session, specs, map, tweak).unwrap_err();
        assert_eq!(others.len(), specs.len() - 1, "every worker fails too");
        assert!(others.iter().all(|o| o.starts_with("rank 0 ended the job")), "{others:?}");
        e
    };
    let e = refused(&two, None, &|r, h| h.binary += r as u32);
    assert!(e.contains("rank 1 (node1) runs another phitrace binary than rank 0"), "{e}");
    let e = refused(&two, None, &|r, h| h.format_version += r as u32);
    assert!(e.contains("reads arena format"), "{e}");
    let e = refused(&two, Some("node7=cpu:1"), &|_, _| ());
    assert_eq!(e, "--device-map names host 'node7' not in this job (2 ranks on node1)");
    let e = refused(&two, None, &|r, h| {
        if r == 1 {
            h.device = Err("--device gpu:1: unknown device".into());
        }
    });
    assert_eq!(e, "rank 1 (node1): --device gpu:1: unknown device");
    // One 32x32 tile with no tail split: one unit for three ranks.
    let mut whole = options("cpu:1", 2, 32);
    whole.balance_tail = false;
    let e = refused(&[whole.clone(), whole.clone(), whole], None, &|_, _| ());
    assert_eq!(e, "3 ranks for a frame of 1 work units: use at most 1 ranks, or smaller tiles");
}

/// A render stopped on rank 0 stops every rank: the workers are told, give
/// back what they hold and report; rank 0 says how much was not rendered.
#[test]
fn a_render_stopped_on_rank_0_stops_every_rank() {
    let session = Session::new(&phitrace::builtin::cornell(), &settings(32, 32, 2)).unwrap();
    let specs = [options("cpu:1", 2, 8), options("cpu:1", 2, 8), options("omp:1", 2, 8)];
    let (e, others) = distributed_stopped(&session, &specs, None, |_, _| (), true).unwrap_err();
    assert!(e.starts_with("the render was stopped with "), "{e}");
    assert_eq!(others, Vec::<String>::new(), "the workers end without an error of their own");
}
