//! Signals at several moments of a render and its image write, against the
//! real program: `SIGINT` and `SIGTERM` end it with status 128 + signal
//! and leave no file; a second signal ends it at once, leaving no file;
//! `SIGKILL`, which nothing can catch, leaves no file either (the image is
//! unnamed until complete). No coprocessor outlives the program.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A render big enough that both its sampling and its image write take a
/// while (1536x1536: a 36 MiB image to compress).
fn start(dir: &Path, device: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_phitrace"))
        .args(["render", "builtin:cornell", "--res", "1536x1536", "--samples", "1", "--bounces", "2"])
        .args(["--device", device, "--coprocessor-threads", "2", "-q", "-o"])
        .arg(dir.join("out.exr"))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn kill(pid: u32, signal: &str) {
    assert!(Command::new("kill").args([signal, &pid.to_string()]).status().unwrap().success());
}

/// Wait until `pid` is writing its image: it holds an unnamed file in `dir`
/// (or, where the file system has none, a named temporary appears there).
fn wait_for_the_write(pid: u32, dir: &Path) {
    let deadline = Instant::now() + Duration::from_secs(60);
    let dir_text = dir.to_string_lossy().into_owned();
    loop {
        let unnamed = std::fs::read_dir(format!("/proc/{pid}/fd")).into_iter().flatten().flatten().any(|e| {
            std::fs::read_link(e.path())
                .is_ok_and(|l| l.to_string_lossy().starts_with(&dir_text) && l.to_string_lossy().ends_with("(deleted)"))
        });
        let named =
            std::fs::read_dir(dir).unwrap().flatten().any(|e| e.file_name().to_string_lossy().ends_with(".partial"));
        if unnamed || named {
            return;
        }
        assert!(Instant::now() < deadline, "the render never started writing");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Processes whose parent is `pid`.
fn children(pid: u32) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|p| {
            let stat = std::fs::read_to_string(format!("/proc/{p}/stat")).unwrap_or_default();
            stat.rsplit(')').next().and_then(|r| r.split_whitespace().nth(1)) == Some(&pid.to_string())
        })
        .collect()
}

/// Wait for `child` and check that it ended with `code` (`None`: killed),
/// that `dir` is empty and that its coprocessors are gone.
fn check_end(mut child: Child, dir: &Path, code: Option<i32>, cops: &[u32]) -> String {
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), code, "{err}");
    let left: Vec<_> = std::fs::read_dir(dir).unwrap().flatten().map(|e| e.file_name()).collect();
    assert!(left.is_empty(), "files left behind: {left:?}\n{err}");
    let deadline = Instant::now() + Duration::from_secs(5);
    while cops.iter().any(|c| Path::new(&format!("/proc/{c}")).exists()) {
        assert!(Instant::now() < deadline, "a coprocessor outlived the program: {cops:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
    err
}

#[test]
fn a_signal_while_sampling_stops_the_render_and_writes_nothing() {
    for (signal, code) in [("-INT", 130), ("-TERM", 143)] {
        let dir = tempfile::tempdir().unwrap();
        let child = start(dir.path(), "omp:1+mic");
        let pid = child.id();
        let deadline = Instant::now() + Duration::from_secs(30);
        let cops = loop {
            let c = children(pid);
            if !c.is_empty() {
                break c;
            }
            assert!(Instant::now() < deadline, "no coprocessor appeared");
            std::thread::sleep(Duration::from_millis(5));
        };
        std::thread::sleep(Duration::from_millis(300));
        kill(pid, signal);
        let err = check_end(child, dir.path(), Some(code), &cops);
        assert!(err.contains("stopping") && err.contains("nothing was written"), "{err}");
    }
}

#[test]
fn a_signal_while_writing_abandons_the_image() {
    for (signal, code) in [("-INT", Some(130)), ("-TERM", Some(143)), ("-KILL", None)] {
        let dir = tempfile::tempdir().unwrap();
        let child = start(dir.path(), "cpu:2");
        let pid = child.id();
        wait_for_the_write(pid, dir.path());
        kill(pid, signal);
        check_end(child, dir.path(), code, &[]);
    }
}

#[test]
fn a_second_signal_ends_at_once_and_a_kill_while_sampling_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let child = start(dir.path(), "cpu:2");
    std::thread::sleep(Duration::from_millis(300));
    kill(child.id(), "-INT");
    kill(child.id(), "-INT");
    check_end(child, dir.path(), Some(130), &[]);
    let child = start(dir.path(), "omp:1+mic");
    std::thread::sleep(Duration::from_millis(500));
    let cops = children(child.id());
    kill(child.id(), "-KILL");
    check_end(child, dir.path(), None, &cops);
}
