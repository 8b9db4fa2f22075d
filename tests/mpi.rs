//! Distributed renders under a real `mpirun` (Open MPI), behind the `mpi`
//! feature: `cargo test --features mpi --test mpi`. Ranks run on this
//! machine, oversubscribed, talking over loopback and shared memory.
//! Determinism against one process, the arena each rank checked, a rank
//! killed mid-render, and the errors before rendering.
#![cfg(feature = "mpi")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_phitrace");

/// `mpirun` with one `-np N program` part per entry of `parts`, each with
/// `args`, and the environment every test run needs here: root allowed,
/// oversubscribed, TCP on loopback only, a marker the test can find its
/// processes by.
fn mpirun(parts: &[(usize, &Path)], args: &[&str], marker: &str) -> Command {
    let mut c = Command::new("timeout");
    c.args(["-k", "5", "180", "mpirun", "-x", "PHITRACE_TEST_MARKER"]);
    for (i, (np, program)) in parts.iter().enumerate() {
        if i > 0 {
            c.arg(":");
        }
        c.args(["-np", &np.to_string()]).arg(program).args(args);
    }
    c.env("PHITRACE_TEST_MARKER", marker)
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMPI_MCA_rmaps_base_oversubscribe", "1")
        .env("OMPI_MCA_btl_tcp_if_include", "lo")
        .env("OMPI_MCA_oob_tcp_if_include", "lo")
        .env("OMPI_MCA_btl_vader_single_copy_mechanism", "none")
        .stdin(Stdio::null());
    c
}

fn run(parts: &[(usize, &Path)], args: &[&str]) -> Output {
    mpirun(parts, args, "run").output().expect("mpirun runs (install openmpi-bin)")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn scene_args<'a>(out: &'a str, rest: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["render", "builtin:tatra", "--detail", "0.003", "--res", "48x32", "--samples", "4"];
    v.extend_from_slice(&["--bounces", "5", "--coprocessor-threads", "2", "--pin", "off", "-q", "-o", out]);
    v.extend_from_slice(rest);
    v
}

/// One process, no launcher: the reference image.
fn reference(dir: &Path) -> Vec<u8> {
    let out = dir.join("reference.exr");
    let o = Command::new(BIN).args(scene_args(out.to_str().unwrap(), &["--device", "cpu:1"])).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::read(out).unwrap()
}

/// `mpirun -np 1`, `-np 2` and `-np 3`, with cpu, omp, mic and mixed specs
/// per rank and several tile sizes: EXRs bit-identical to one process; every
/// unit rendered once (counted on rank 0), every rank's arena checksum
/// equal to rank 0's, every rank in `--stats`.
#[test]
fn every_rank_count_and_spec_gives_the_single_process_image() {
    let dir = tempfile::tempdir().unwrap();
    let reference = reference(dir.path());
    let bin = Path::new(BIN);
    let cases: [(usize, &str, Option<&str>, &str); 6] = [
        (1, "cpu:1", None, "16"),
        (2, "omp:1", None, "16"),
        (2, "mic", None, "8"),
        (2, "cpu:1", Some("1=mic"), "32"),
        (3, "cpu:1", Some("0=omp:1x2,2=omp:1+mic"), "8"),
        (3, "omp:1", Some("1=cpu:1"), "48"),
    ];
    for (np, device, map, tile) in cases {
        let out = dir.path().join(format!("np{np}-{device}-{tile}.exr"));
        let stats = dir.path().join(format!("np{np}-{device}-{tile}.json"));
        let mut rest = vec!["--device", device, "--tile", tile, "--stats", stats.to_str().unwrap()];
        if let Some(m) = map {
            rest.extend(["--device-map", m]);
        }
        let o = run(&[(np, bin)], &scene_args(out.to_str().unwrap(), &rest));
        assert!(o.status.success(), "np {np} {device} {map:?}: {}", stderr(&o));
        assert!(std::fs::read(&out).unwrap() == reference, "np {np} {device} {map:?} tile {tile}: the image differs");
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        assert_eq!(json["units_repeated"], 0);
        assert_eq!(json["samples"], 48 * 32 * 4);
        if np > 1 {
            let ranks = json["ranks"].as_array().unwrap();
            assert_eq!(ranks.len(), np, "np {np}: {json}");
            assert!(ranks.iter().all(|r| r["arena_checksum"] == ranks[0]["arena_checksum"]));
            let samples: u64 = ranks.iter().map(|r| r["samples"].as_u64().unwrap()).sum();
            assert_eq!(samples, 48 * 32 * 4);
        }
    }
}

/// The processes (ranks and coprocessors) whose environment holds `marker`,
/// zombies aside.
fn processes_with(marker: &str) -> Vec<u32> {
    let needle = format!("PHITRACE_TEST_MARKER={marker}");
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        let status = std::fs::read_to_string(entry.path().join("status")).unwrap_or_default();
        if status.lines().any(|l| l.starts_with("State:") && l.contains('Z')) {
            continue;
        }
        let env = std::fs::read(entry.path().join("environ")).unwrap_or_default();
        if env.split(|&b| b == 0).any(|v| v == needle.as_bytes()) {
            found.push(pid);
        }
    }
    found
}

fn rank_of(pid: u32) -> Option<String> {
    let env = std::fs::read(format!("/proc/{pid}/environ")).ok()?;
    let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    if !cmd.split(|&b| b == 0).any(|a| a == b"render") {
        return None;
    }
    env.split(|&b| b == 0)
        .find_map(|v| v.strip_prefix(b"OMPI_COMM_WORLD_RANK=").map(|r| String::from_utf8_lossy(r).into_owned()))
}

/// A rank killed mid-render (SIGKILL) ends the job: rank 0 says why, no
/// output file is left, and no rank or coprocessor process survives.
#[test]
fn a_rank_killed_mid_render_ends_the_job_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed.exr");
    let marker = format!("kill-{}", std::process::id());
    let args = [
        "render",
        "builtin:cornell",
        "--res",
        "256x256",
        "--samples",
        "4096",
        "--device",
        "mic",
        "--coprocessor-threads",
        "2",
        "-q",
        "-o",
        out.to_str().unwrap(),
    ];
    let child = mpirun(&[(2, Path::new(BIN))], &args, &marker).stderr(Stdio::piped()).spawn().unwrap();
    // Wait until rank 1 renders (its coprocessor is up), then kill it.
    let started = Instant::now();
    let victim = loop {
        let ps = processes_with(&marker);
        let rank1 = ps.iter().copied().find(|&p| rank_of(p).as_deref() == Some("1"));
        if let Some(p) = rank1.filter(|_| ps.len() >= 4) {
            break p;
        }
        assert!(started.elapsed() < Duration::from_secs(60), "the ranks did not start: {ps:?}");
        std::thread::sleep(Duration::from_millis(100));
    };
    std::thread::sleep(Duration::from_millis(500));
    assert!(Command::new("kill").args(["-KILL", &victim.to_string()]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(!o.status.success());
    assert_ne!(o.status.code(), Some(124), "mpirun hung: {err}");
    assert!(err.contains("rank 0: stopped by SIGTERM"), "{err}");
    assert!(!out.exists(), "an output was written");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "a file was left behind");
    let deadline = Instant::now() + Duration::from_secs(10);
    while !processes_with(&marker).is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(processes_with(&marker), Vec::<u32>::new(), "processes survived the job");
}

/// Bad jobs are clear errors on rank 0 before any rendering, with no output.
#[test]
fn bad_jobs_are_refused_before_rendering() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bad.exr");
    let o = out.to_str().unwrap();
    let bin = Path::new(BIN);
    let refused = |parts: &[(usize, &Path)], rest: &[&str], message: &str| {
        let r = run(parts, &scene_args(o, rest));
        let err = stderr(&r);
        assert!(!r.status.success(), "{rest:?} succeeded");
        assert!(err.contains(message), "{rest:?}: {err}");
        assert_eq!(err.matches("phitrace: error").count(), 1, "one rank reports it: {err}");
        assert!(!out.exists());
    };
    refused(&[(2, bin)], &["--device-map", "node-x=cpu:1"], "--device-map names host 'node-x' not in this job");
    refused(&[(2, bin)], &["--device-map", "1=gpu:3"], "--device-map rank 1:");
    refused(&[(2, bin)], &["--device-map", "5=cpu:1"], "--device-map names rank 5 not in this job");
    refused(&[(3, bin)], &["--tile", "64", "--no-balance"], "3 ranks for a frame of 1 work units");
    // Another build on rank 1: the same binary with a byte appended.
    let other: PathBuf = dir.path().join("phitrace-other");
    let mut bytes = std::fs::read(BIN).unwrap();
    bytes.push(0);
    std::fs::write(&other, bytes).unwrap();
    std::fs::set_permissions(&other, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    refused(&[(1, bin), (1, &other)], &[], "rank 1 (");
    refused(&[(1, bin), (1, &other)], &[], "runs another phitrace binary than rank 0");
}
