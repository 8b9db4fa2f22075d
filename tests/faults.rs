//! Coprocessor faults during a render, against the real process: killed
//! mid-render, its work moves to the other devices and the image is the
//! same bits; a spec whose only device dies fails cleanly.
//!
//! These tests kill child processes of the test process, so they live in a
//! test binary of their own and run one at a time.

mod common;
use common::*;
use phitrace::offload::{Coprocessor, CoprocessorConfig, Watchdog};
use phitrace::render::Progress;
use phitrace::session::Session;
use std::sync::atomic::Ordering;
use std::sync::Mutex;
use std::time::{Duration, Instant};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Process ids of this process's coprocessor children.
fn coprocessors() -> Vec<u32> {
    let me = std::process::id();
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
            let ppid =
                stat.rsplit(')').next().and_then(|r| r.split_whitespace().nth(1)).and_then(|p| p.parse::<u32>().ok());
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            ppid == Some(me) && String::from_utf8_lossy(&cmd).contains("coprocessor")
        })
        .collect()
}

/// Kill the coprocessor once its device has rendered something.
fn kill_when_working(progress: &Progress, device: usize) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while progress.per_device[device].load(Ordering::Relaxed) == 0 {
        assert!(Instant::now() < deadline, "the coprocessor never started working");
        std::thread::sleep(Duration::from_millis(2));
    }
    let pids = coprocessors();
    assert_eq!(pids.len(), 1, "{pids:?}");
    assert!(std::process::Command::new("kill").args(["-9", &pids[0].to_string()]).status().unwrap().success());
}

#[test]
fn work_of_a_killed_coprocessor_is_rendered_by_the_others() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let session = Session::new(&phitrace::builtin::cornell(), &settings(96, 64, 6)).unwrap();
    let reference = session.render(&options("cpu:2", 32, 16), &Progress::default()).unwrap();
    let mut opts = options("omp:1+mic", 32, 16);
    opts.coprocessor.threads = Some(2);
    let progress = Progress::for_controllers(2);
    let r = std::thread::scope(|s| {
        let render = s.spawn(|| session.render(&opts, &progress));
        kill_when_working(&progress, 1);
        render.join().unwrap()
    })
    .expect("the render completes on the remaining device");
    assert_eq!(r.stats.warnings.len(), 1, "{:?}", r.stats.warnings);
    assert!(r.stats.warnings[0].contains("mic0") && r.stats.warnings[0].contains("died"), "{}", r.stats.warnings[0]);
    assert!(r.stats.devices[1].failed.is_some());
    assert_eq!(r.stats.units_repeated, 0);
    assert!(r.film.pixels == reference.film.pixels, "the image differs from a render without the fault");
    assert!(coprocessors().is_empty(), "a coprocessor was left behind");
}

#[test]
fn a_spec_whose_only_device_dies_fails_without_output() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.exr");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_phitrace"))
        .args(["render", "builtin:cornell", "--res", "96x96", "--samples", "256", "--device", "mic", "-q", "-o"])
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Find the render's coprocessor (a grandchild of this process) and kill it.
    let cop = grandchild(child.id());
    std::thread::sleep(Duration::from_millis(300));
    assert!(std::process::Command::new("kill").args(["-9", &cop.to_string()]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("every device failed") && err.contains("mic0"), "{err}");
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

/// Send `signal` to `pid` with kill(1).
fn signal(pid: u32, signal: &str) {
    assert!(std::process::Command::new("kill").args([signal, &pid.to_string()]).status().unwrap().success());
}

/// A coprocessor stopped mid-render (SIGSTOP: alive, but silent) is
/// declared hung by the watchdog, killed and reaped; the other device
/// renders its units and the image keeps its bits.
#[test]
fn a_stopped_coprocessor_is_declared_hung_and_its_work_moves() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let session = Session::new(&phitrace::builtin::cornell(), &settings(96, 64, 6)).unwrap();
    let reference = session.render(&options("cpu:2", 32, 16), &Progress::default()).unwrap();
    let mut opts = options("omp:1+mic", 32, 16);
    opts.coprocessor.threads = Some(2);
    opts.coprocessor.watchdog = Some(Watchdog::new(Duration::from_millis(700)));
    let progress = Progress::for_controllers(2);
    let started = Instant::now();
    let r = std::thread::scope(|s| {
        let render = s.spawn(|| session.render(&opts, &progress));
        let deadline = Instant::now() + Duration::from_secs(30);
        while progress.per_device[1].load(Ordering::Relaxed) == 0 {
            assert!(Instant::now() < deadline, "the coprocessor never started working");
            std::thread::sleep(Duration::from_millis(2));
        }
        let pids = coprocessors();
        assert_eq!(pids.len(), 1, "{pids:?}");
        signal(pids[0], "-STOP");
        render.join().unwrap()
    })
    .expect("the render completes on the remaining device");
    assert!(started.elapsed() < Duration::from_secs(20), "took {:?}", started.elapsed());
    assert_eq!(r.stats.warnings.len(), 1, "{:?}", r.stats.warnings);
    let w = &r.stats.warnings[0];
    assert!(w.contains("mic0") && w.contains("stopped answering") && w.contains("no message for"), "{w}");
    assert_eq!(r.stats.units_repeated, 0);
    assert!(r.film.pixels == reference.film.pixels, "the image differs from a render without the fault");
    assert!(coprocessors().is_empty(), "the stopped coprocessor was not killed and reaped");
}

/// With the coprocessor the only device, a stopped one fails the render
/// with a clear error, and no output is written.
#[test]
fn a_stopped_only_coprocessor_fails_the_render_without_output() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.exr");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_phitrace"))
        .args(["render", "builtin:cornell", "--res", "96x96", "--samples", "512", "--device", "mic"])
        .args(["--watchdog", "0.7", "-q", "-o"])
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let parent = child.id();
    let cop = grandchild(parent);
    std::thread::sleep(Duration::from_millis(300));
    signal(cop, "-STOP");
    let started = Instant::now();
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(started.elapsed() < Duration::from_secs(20), "took {:?}", started.elapsed());
    assert!(!status.success());
    assert!(err.contains("every device failed") && err.contains("stopped answering"), "{err}");
    assert!(!std::path::Path::new(&format!("/proc/{cop}")).exists(), "the coprocessor {cop} is still there");
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

/// A slow but live coprocessor (stopped and continued in turn, 250 ms
/// each, so that it runs at half speed with pauses shorter than the
/// watchdog's limit) is not declared hung: no warning, the same image.
/// The frame takes more samples until it lasts at least two such cycles
/// (an optimized build renders the first in about a second).
#[test]
fn a_throttled_coprocessor_is_not_declared_hung() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let session = Session::new(&phitrace::builtin::cornell(), &settings(128, 96, 6)).unwrap();
    for spp in [48, 192, 768] {
        let reference = session.render(&options("cpu:2", spp, 32), &Progress::default()).unwrap();
        let mut opts = options("mic", spp, 32);
        opts.coprocessor.threads = Some(2);
        opts.coprocessor.watchdog = Some(Watchdog::new(Duration::from_millis(700)));
        let progress = Progress::for_controllers(1);
        let done = std::sync::atomic::AtomicBool::new(false);
        let (r, cycles) = std::thread::scope(|s| {
            let render = s.spawn(|| {
                let r = session.render(&opts, &progress);
                done.store(true, Ordering::Relaxed);
                r
            });
            // Throttled from its start: a coprocessor reports progress by
            // whole units, which may all end together.
            let mut pid = None;
            while pid.is_none() && !done.load(Ordering::Relaxed) {
                pid = coprocessors().first().copied();
                std::thread::sleep(Duration::from_millis(1));
            }
            let mut cycles = 0;
            if let Some(pid) = pid {
                while !done.load(Ordering::Relaxed) {
                    signal(pid, "-STOP");
                    std::thread::sleep(Duration::from_millis(250));
                    signal(pid, "-CONT");
                    std::thread::sleep(Duration::from_millis(250));
                    cycles += 1;
                }
            }
            (render.join().unwrap(), cycles)
        });
        let r = r.expect("a throttled coprocessor finishes the frame");
        assert!(r.stats.warnings.is_empty(), "{:?}", r.stats.warnings);
        assert!(r.film.pixels == reference.film.pixels);
        if cycles >= 2 {
            return;
        }
    }
    panic!("even at 768 spp the render was throttled fewer than two times");
}

/// The process id of the first child of `parent`, waiting for it to appear.
fn grandchild(parent: u32) -> u32 {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let found = std::fs::read_dir("/proc")
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
            .find(|pid| {
                let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
                stat.rsplit(')').next().and_then(|r| r.split_whitespace().nth(1)) == Some(&parent.to_string())
            });
        if let Some(pid) = found {
            return pid;
        }
        assert!(Instant::now() < deadline, "no coprocessor appeared");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A coprocessor whose film comes back wrong (a pixel with the wrong sample
/// count, as one that scribbles over its film would leave it) is caught by
/// the host's check of every tile: the device fails, the others render its
/// units, the image keeps its bits.
#[test]
fn a_coprocessor_that_corrupts_its_film_is_caught() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let faulty = dir.path().join("faulty-coprocessor");
    std::fs::write(
        &faulty,
        format!("#!/bin/sh\nexec {} \"$@\" --inject-fault corrupt-film\n", env!("CARGO_BIN_EXE_phitrace")),
    )
    .unwrap();
    std::fs::set_permissions(&faulty, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let session = Session::new(&phitrace::builtin::cornell(), &settings(64, 48, 4)).unwrap();
    let reference = session.render(&options("cpu:2", 8, 16), &Progress::default()).unwrap();
    let mut opts = options("omp:1+mic", 8, 16);
    opts.coprocessor.program = Some(faulty);
    opts.coprocessor.threads = Some(2);
    let r = session.render(&opts, &Progress::for_controllers(2)).unwrap();
    assert_eq!(r.stats.warnings.len(), 1, "{:?}", r.stats.warnings);
    assert!(r.stats.warnings[0].contains("film segment was overwritten"), "{}", r.stats.warnings[0]);
    assert!(r.film.pixels == reference.film.pixels);
    assert!(coprocessors().is_empty());
}

/// A coprocessor that cannot start its render threads says why, instead
/// of leaving the host waiting (its threads' stacks made impossibly large).
#[test]
fn a_coprocessor_that_cannot_start_its_threads_says_why() {
    let _one = ONE_AT_A_TIME.lock().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let starved = dir.path().join("starved-coprocessor");
    std::fs::write(
        &starved,
        format!("#!/bin/sh\nRUST_MIN_STACK=100000000000000 exec {} \"$@\"\n", env!("CARGO_BIN_EXE_phitrace")),
    )
    .unwrap();
    std::fs::set_permissions(&starved, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let config = CoprocessorConfig { program: starved, threads: 3, ..Default::default() };
    let started = Instant::now();
    let e = Coprocessor::spawn(&config).err().expect("the coprocessor cannot start");
    assert!(started.elapsed() < Duration::from_secs(10), "took {:?}", started.elapsed());
    let text = e.to_string();
    assert!(text.contains("refused to start") && text.contains("cannot start render thread 2 of 3"), "{text}");
    // Too many threads are refused by the coprocessor itself, whoever asks.
    let config =
        CoprocessorConfig { program: env!("CARGO_BIN_EXE_phitrace").into(), threads: 5000, ..Default::default() };
    let text = Coprocessor::spawn(&config).err().expect("refused").to_string();
    assert!(text.contains("5000 render threads asked for; a coprocessor runs 1 to 1024"), "{text}");
    assert!(coprocessors().is_empty());
}
