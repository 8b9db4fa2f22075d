//! The offload runtime against the real coprocessor process: transfer
//! semantics, in-place results, partial updates, release, faults.

mod common;
use common::*;
use phitrace::build::build;
use phitrace::builtin;
use phitrace::offload::{Coprocessor, CoprocessorConfig, OffloadError};
use phitrace::render::{render_tile, Tile};
use phitrace_protocol::{kind, Frame};
use phitrace_shared::arena::{checksum, stored_checksum, ArenaBuf};
use phitrace_shared::{decode, encode, SectionId};
use std::time::{Duration, Instant};

fn config(name: &str, threads: usize) -> CoprocessorConfig {
    CoprocessorConfig {
        program: env!("CARGO_BIN_EXE_phitrace").into(),
        cores: vec![],
        threads,
        name: name.into(),
        ..Default::default()
    }
}

fn cornell_arena(w: u32, h: u32, bounces: u32) -> ArenaBuf {
    let (kd, _) = build(&builtin::cornell(), &settings(w, h, bounces)).unwrap();
    encode(&kd.view())
}

/// The Phitrace segments `pid` holds: memfds it has open or mapped.
fn segments_of(pid: u32) -> Vec<String> {
    let mut found: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|dir| {
            dir.filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
                .map(|l| l.to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    found.extend(std::fs::read_to_string(format!("/proc/{pid}/maps")).unwrap_or_default().lines().map(str::to_string));
    let mut names: Vec<String> = found
        .iter()
        .filter_map(|l| l.find("memfd:phitrace-").map(|i| l[i..].split_whitespace().next().unwrap_or("").to_string()))
        .collect();
    names.sort();
    names.dedup();
    names
}

fn is_running(pid: u32) -> bool {
    std::path::Path::new(&format!("/proc/{pid}")).exists()
}

#[test]
fn alloc_copies_once_and_tiles_run_without_copies() {
    let arena = cornell_arena(32, 24, 4);
    let mut cop = Coprocessor::spawn(&config("mic0", 3)).unwrap();
    let pid = cop.pid().unwrap();
    let crc = cop.alloc_kg(arena.as_bytes()).unwrap();
    assert_eq!(Some(crc), stored_checksum(arena.as_bytes()));
    assert_eq!(crc, checksum(arena.as_bytes()));

    // The coprocessor's segment holds the same bytes.
    let seg = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .filter_map(|e| e.ok())
        .find(|e| std::fs::read_link(e.path()).is_ok_and(|l| l.to_string_lossy().contains("phitrace-arena")))
        .expect("the coprocessor holds the arena segment");
    assert_eq!(std::fs::read(seg.path()).unwrap(), arena.as_bytes());

    let after_alloc = cop.counters();
    assert_eq!(after_alloc.alloc_bytes, arena.len() as u64);
    let kg = decode(arena.as_bytes()).unwrap();
    let tiles =
        [Tile { x: 0, y: 0, w: 16, h: 12 }, Tile { x: 16, y: 0, w: 16, h: 12 }, Tile { x: 5, y: 12, w: 20, h: 12 }];
    // Several tickets in flight at once; collect them out of order.
    let tickets: Vec<_> = tiles.iter().map(|t| cop.path_trace(*t, 0, 5).unwrap()).collect();
    assert_eq!(cop.pending(), 3);
    for (t, tile) in tickets.iter().zip(&tiles).rev() {
        assert_eq!(cop.wait(*t).unwrap(), render_tile(&kg, tile, 0, 5), "tile {tile:?}");
    }
    let c = cop.counters();
    assert_eq!((c.alloc_bytes, c.update_bytes, c.tiles_no_copy), (arena.len() as u64, 0, 3), "tiles copied nothing");
    assert!(c.transfer_seconds > 0.0 && c.busy_seconds > 0.0);
}

#[test]
fn update_copies_one_section_and_matches_a_full_upload() {
    let arena = cornell_arena(24, 24, 3);
    let mut cop = Coprocessor::spawn(&config("mic0", 2)).unwrap();
    cop.alloc_kg(arena.as_bytes()).unwrap();

    // Move the camera: build the arena a full upload would send.
    let mut scene = builtin::cornell();
    scene.camera.position.x += 0.7;
    scene.camera.look_at.x += 0.3;
    let (moved, _) = build(&scene, &settings(24, 24, 3)).unwrap();
    let moved_arena = encode(&moved.view());
    let camera_bytes: &[u8] = bytemuck::cast_slice(&moved.camera);
    let crc = cop.update(SectionId::Camera, camera_bytes).unwrap();
    assert_eq!(crc, checksum(moved_arena.as_bytes()), "the updated arena is the full upload's, byte for byte");
    assert_eq!(cop.counters().update_bytes, camera_bytes.len() as u64);
    assert_eq!(cop.counters().alloc_bytes, arena.len() as u64);

    let tile = Tile { x: 0, y: 0, w: 24, h: 24 };
    let t = cop.path_trace(tile, 0, 4).unwrap();
    let updated = cop.wait(t).unwrap();
    let mut fresh = Coprocessor::spawn(&config("mic1", 2)).unwrap();
    fresh.alloc_kg(moved_arena.as_bytes()).unwrap();
    let t = fresh.path_trace(tile, 0, 4).unwrap();
    assert_eq!(updated, fresh.wait(t).unwrap());
    assert_ne!(updated, render_tile(&decode(arena.as_bytes()).unwrap(), &tile, 0, 4), "the camera did move");

    // A section of another size, or an update with tiles in flight, is refused.
    let e = cop.update(SectionId::Camera, &camera_bytes[..10]).unwrap_err();
    assert!(matches!(e, OffloadError::Update { .. }), "{e}");
    let t = cop.path_trace(tile, 0, 1).unwrap();
    assert!(matches!(cop.update(SectionId::Camera, camera_bytes), Err(OffloadError::Busy { pending: 1, .. })));
    cop.wait(t).unwrap();
}

#[test]
fn free_releases_the_segments_on_both_sides() {
    let arena = cornell_arena(16, 16, 2);
    let mut cop = Coprocessor::spawn(&config("mic0", 2)).unwrap();
    let pid = cop.pid().unwrap();
    cop.alloc_kg(arena.as_bytes()).unwrap();
    assert_eq!(segments_of(pid), ["memfd:phitrace-arena", "memfd:phitrace-film"], "arena and film are resident");
    assert!(cop.is_allocated());
    cop.free_kg().unwrap();
    assert!(segments_of(pid).is_empty(), "coprocessor still holds {:?}", segments_of(pid));
    assert!(!cop.is_allocated());
    let shm: Vec<_> = std::fs::read_dir("/dev/shm")
        .map(|d| d.filter_map(|e| e.ok()).map(|e| e.file_name()).collect())
        .unwrap_or_default();
    assert!(shm.iter().all(|n| !n.to_string_lossy().contains("phitrace")), "{shm:?}");
    let e = cop.path_trace(Tile { x: 0, y: 0, w: 4, h: 4 }, 0, 1).unwrap_err();
    assert!(matches!(e, OffloadError::NotAllocated { .. }), "{e}");
    // Dropping the coprocessor stops and reaps its process.
    drop(cop);
    assert!(!is_running(pid), "coprocessor {pid} still exists after drop");
}

#[test]
fn corrupted_arenas_are_refused_and_never_rendered() {
    let arena = cornell_arena(16, 16, 2);
    let mut cop = Coprocessor::spawn(&config("mic0", 2)).unwrap();
    let mut bad = ArenaBuf::zeroed(arena.len());
    // A flipped byte in a section.
    bad.as_bytes_mut().copy_from_slice(arena.as_bytes());
    let at = arena.len() - 100;
    bad.as_bytes_mut()[at] ^= 0x40;
    let e = cop.alloc_kg(bad.as_bytes()).unwrap_err();
    assert!(e.to_string().contains("checksum mismatch"), "{e}");
    assert!(matches!(cop.path_trace(Tile { x: 0, y: 0, w: 2, h: 2 }, 0, 1), Err(OffloadError::NotAllocated { .. })));
    // A wrong format version.
    bad.as_bytes_mut().copy_from_slice(arena.as_bytes());
    let other = phitrace_shared::arena::FORMAT_VERSION + 1;
    bad.as_bytes_mut()[8..12].copy_from_slice(&other.to_le_bytes());
    let e = cop.alloc_kg(bad.as_bytes()).unwrap_err();
    assert!(e.to_string().contains(&format!("format version {other}")), "{e}");
    // A truncated copy never gets as far as the coprocessor.
    let e = cop.alloc_kg(&arena.as_bytes()[..arena.len() - 64]).unwrap_err();
    assert!(e.to_string().contains("truncated"), "{e}");
    // The coprocessor is still serving and takes a good arena.
    cop.alloc_kg(arena.as_bytes()).unwrap();
    let t = cop.path_trace(Tile { x: 0, y: 0, w: 16, h: 16 }, 0, 2).unwrap();
    assert_eq!(
        cop.wait(t).unwrap(),
        render_tile(&decode(arena.as_bytes()).unwrap(), &Tile { x: 0, y: 0, w: 16, h: 16 }, 0, 2)
    );
}

#[test]
fn malformed_commands_are_refused_not_obeyed() {
    let arena = cornell_arena(16, 16, 2);
    let mut cop = Coprocessor::spawn(&config("mic0", 2)).unwrap();
    let reply = cop.raw_command(&Frame::new(kind::TRACE, 9, &[0, 0, 4, 4, 0, 1])).unwrap();
    assert_eq!(reply.frame.kind, kind::ERROR);
    assert!(reply.text().contains("no arena is resident"), "{}", reply.text());
    cop.alloc_kg(arena.as_bytes()).unwrap();
    for (frame, message) in [
        (Frame::new(99, 0, &[]), "unknown command kind 99"),
        (Frame::new(kind::TRACE, 5, &[10, 10, 8, 8, 0, 1]), "outside the 16x16 image"),
        (Frame::new(kind::TRACE, 6, &[0, 0, 4, 4, 9, 3]), "sample range 9..3 is reversed"),
        (Frame::new(kind::TRACE, 7, &[0, 0, 0, 4, 0, 1]), "outside"),
        (Frame::new(kind::ALLOC, 0, &[1, 2, 3, 4, 5]), "ALLOC carries 0 descriptors"),
    ] {
        let reply = cop.raw_command(&frame).unwrap();
        assert_eq!(reply.frame.kind, kind::ERROR, "{message}");
        assert!(reply.text().contains(message), "expected '{message}', got '{}'", reply.text());
    }
    cop.ping().unwrap();
}

#[test]
fn a_killed_coprocessor_is_noticed_quickly_and_leaves_nothing() {
    let arena = cornell_arena(160, 120, 8);
    let mut cop = Coprocessor::spawn(&config("mic3", 2)).unwrap();
    let pid = cop.pid().unwrap();
    cop.alloc_kg(arena.as_bytes()).unwrap();
    // A tile long enough to be killed in the middle of it.
    let t = cop.path_trace(Tile { x: 0, y: 0, w: 160, h: 120 }, 0, 256).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let status = std::process::Command::new("kill").args(["-9", &pid.to_string()]).status().unwrap();
    assert!(status.success());
    let start = Instant::now();
    let e = cop.wait(t).unwrap_err();
    assert!(start.elapsed() < Duration::from_secs(5), "took {:?}", start.elapsed());
    let text = e.to_string();
    assert!(text.contains("mic3") && text.contains("died") && text.contains("tile 1"), "{text}");
    assert!(matches!(e, OffloadError::Died { .. }));
    // Reaped (no zombie), and the host let go of the segments.
    assert!(!is_running(pid), "coprocessor {pid} was not reaped");
    assert!(!cop.is_allocated());
    assert!(matches!(cop.path_trace(Tile { x: 0, y: 0, w: 1, h: 1 }, 0, 1), Err(OffloadError::Died { .. })));
}

#[test]
fn mic_devices_render_the_same_image_as_omp() {
    let scene = builtin::tatra::tatra(0.003);
    let s = settings(40, 28, 4);
    let reference = render_scene(&scene, &s, &options("omp:2", 4, 16));
    for (device, tile) in [("mic", 16), ("mic:2", 16), ("mic:2", 64)] {
        let mut opts = options(device, 4, tile);
        opts.coprocessor.threads = Some(3);
        opts.passes = 2;
        let film = render_scene(&scene, &s, &opts);
        assert!(film.pixels == reference.pixels, "{device} tile {tile} differs from omp:2");
    }
}

#[test]
fn a_missing_coprocessor_program_is_a_clear_error() {
    let cfg = CoprocessorConfig { program: "/nonexistent/phitrace".into(), ..config("mic0", 1) };
    let e = Coprocessor::spawn(&cfg).err().expect("spawn fails");
    assert!(e.to_string().contains("cannot start the coprocessor '/nonexistent/phitrace'"), "{e}");
}

/// The descriptor in `pid`'s table that refers to the segment `name`.
fn segment_fd(pid: u32, name: &str) -> std::path::PathBuf {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .filter_map(|e| e.ok())
        .find(|e| std::fs::read_link(e.path()).is_ok_and(|l| l.to_string_lossy().contains(name)))
        .map(|e| e.path())
        .unwrap_or_else(|| panic!("{pid} holds no {name}"))
}

/// This process's descriptor of the film segment that `pid` maps.
fn film_of(pid: u32) -> std::path::PathBuf {
    use std::os::unix::fs::MetadataExt;
    let maps = std::fs::read_to_string(format!("/proc/{pid}/maps")).unwrap();
    let inode: u64 = maps
        .lines()
        .find(|l| l.contains("memfd:phitrace-film"))
        .and_then(|l| l.split_whitespace().nth(4)?.parse().ok())
        .expect("the coprocessor maps a film");
    std::fs::read_dir("/proc/self/fd")
        .unwrap()
        .filter_map(|e| e.ok())
        .find(|e| std::fs::metadata(e.path()).is_ok_and(|m| m.ino() == inode))
        .map(|e| e.path())
        .expect("this process holds the film it gave")
}

/// The segments are private (mode 0600) and sealed: nobody can write the
/// arena but the host's own mapping, nor resize either segment (which
/// would be SIGBUS for whoever maps it), even through `/proc/PID/fd`.
#[test]
fn segments_are_private_and_sealed() {
    use std::io::Write;
    use std::os::unix::fs::PermissionsExt;
    let arena = cornell_arena(16, 16, 2);
    let mut cop = Coprocessor::spawn(&config("mic0", 2)).unwrap();
    let pid = cop.pid().unwrap();
    cop.alloc_kg(arena.as_bytes()).unwrap();
    // The coprocessor keeps the arena's descriptor and only a mapping of the
    // film; the film's descriptor is the host's (this process's) copy of
    // the segment the coprocessor maps.
    let arena_fd = segment_fd(pid, "phitrace-arena");
    let film_fd = film_of(pid);
    for fd in [&arena_fd, &film_fd] {
        let mode = std::fs::metadata(fd).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "{}", fd.display());
    }
    let open = |fd: &std::path::Path| std::fs::OpenOptions::new().read(true).write(true).open(fd).unwrap();
    let mut a = open(&arena_fd);
    let e = a.write_all(b"overwritten").unwrap_err();
    assert_eq!(e.raw_os_error(), Some(libc::EPERM), "a write to the arena: {e}");
    assert!(a.set_len(1).is_err() && a.set_len(arena.len() as u64 * 2).is_err(), "the arena resized");
    let writable = unsafe { memmap2::MmapMut::map_mut(&a) };
    assert!(writable.is_err(), "a writable mapping of the arena was made");
    let f = open(&film_fd);
    assert!(f.set_len(0).is_err(), "the film shrank");
    // Still serving, with the bytes it was given.
    assert_eq!(std::fs::read(&arena_fd).unwrap(), arena.as_bytes());
    let t = cop.path_trace(Tile { x: 0, y: 0, w: 16, h: 16 }, 0, 2).unwrap();
    let kg = decode(arena.as_bytes()).unwrap();
    assert_eq!(cop.wait(t).unwrap(), render_tile(&kg, &Tile { x: 0, y: 0, w: 16, h: 16 }, 0, 2));
}

/// The coprocessor starts with its standard streams only: a descriptor the
/// host was started with (one without close-on-exec) does not reach it.
#[test]
fn the_coprocessor_inherits_no_other_descriptor() {
    let file = tempfile::tempfile().unwrap();
    let fd = std::os::fd::AsRawFd::as_raw_fd(&file);
    // SAFETY: clears close-on-exec on a descriptor this test owns.
    assert_eq!(unsafe { libc::fcntl(fd, libc::F_SETFD, 0) }, 0);
    let cop = Coprocessor::spawn(&config("mic0", 2)).unwrap();
    let pid = cop.pid().unwrap();
    // Standard input is the control socket (which the coprocessor also
    // holds a copy of), output /dev/null, errors the host's stderr.
    let link = |f: &str| std::fs::read_link(format!("/proc/{pid}/fd/{f}")).unwrap();
    let streams = [link("0"), link("1"), link("2")];
    let held: Vec<_> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .map(|e| link(e.unwrap().file_name().to_str().unwrap()))
        .collect();
    assert!(held.iter().all(|l| streams.contains(l)), "the coprocessor holds more than its streams: {held:?}");
    assert!(held.len() <= 4, "{held:?}");
}
