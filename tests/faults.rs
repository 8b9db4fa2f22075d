//! Coprocessor faults during a render, against the real process: killed
//! mid-render, its work moves to the other devices and the image is the
//! same bits; a spec whose only device dies fails cleanly.
//!
//! These tests kill child processes of the test process, so they live in a
//! test binary of their own and run one at a time.

mod common;
use common::*;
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
    let parent = child.id();
    let deadline = Instant::now() + Duration::from_secs(30);
    let cop = loop {
        let found = std::fs::read_dir("/proc")
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
            .find(|pid| {
                let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
                stat.rsplit(')').next().and_then(|r| r.split_whitespace().nth(1)) == Some(&parent.to_string())
            });
        if let Some(pid) = found {
            break pid;
        }
        assert!(Instant::now() < deadline, "no coprocessor appeared");
        std::thread::sleep(Duration::from_millis(5));
    };
    std::thread::sleep(Duration::from_millis(300));
    assert!(std::process::Command::new("kill").args(["-9", &cop.to_string()]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("every device failed") && err.contains("mic0"), "{err}");
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(left.is_empty(), "files left behind: {left:?}");
}
