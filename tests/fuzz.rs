//! Mutation fuzzing of every importer, bounded so that it runs in the test
//! suite: seeds the project makes itself (exported built-in scenes as glTF
//! binaries and scene files, an OBJ with its MTL, a Radiance HDR and an
//! OpenEXR environment), each mutated many times with a seeded generator
//! (bit flips, interesting bytes and numbers, deleted, repeated and cut
//! ranges), every mutant imported and, where it imports, built into an
//! arena and rendered at 4x4. No mutant may panic, and each must finish
//! within a stated time (a hang is a failure too). A failing input is
//! written to `target/fuzz-failures/` and named in the message; inputs that
//! once failed live in `tests/data/fuzz/` and are replayed first.
//!
//! `PHITRACE_FUZZ_CASES` sets the mutants per seed (default 300: about six
//! thousand inputs in all); `PHITRACE_FUZZ_SEED` the generator's seed.

mod common;
use common::*;
use phitrace::import::{self, ImportOptions};
use phitrace::session::Session;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Longest a single input may take (import, build and a 4x4 render).
const CASE_LIMIT: Duration = Duration::from_secs(10);

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// One mutation of `input`: binary edits anywhere, and number edits for text.
fn mutate(input: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        let n = b.len();
        match rng.below(8) {
            0 if n > 0 => {
                let i = rng.below(n);
                b[i] ^= 1 << rng.below(8);
            }
            1 if n > 0 => {
                let i = rng.below(n);
                b[i] = [0x00, 0xff, 0x7f, 0x80, b'0', b'-', b'/', b'"'][rng.below(8)];
            }
            2 if n > 4 => {
                let i = rng.below(n - 4);
                let v: u32 = [0, 1, u32::MAX, 0x7fff_ffff, 0x8000_0000, 65536, 1 << 30][rng.below(7)];
                b[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
            3 if n > 1 => {
                let (i, len) = (rng.below(n), 1 + rng.below(64.min(n)));
                b.drain(i..(i + len).min(n));
            }
            4 if n > 1 => {
                let (i, len) = (rng.below(n), 1 + rng.below(256.min(n)));
                let piece = b[i..(i + len).min(n)].to_vec();
                let at = rng.below(n);
                b.splice(at..at, piece);
            }
            5 if n > 1 => b.truncate(rng.below(n)),
            6 => {
                // A number in text replaced by an extreme one.
                let digits: Vec<usize> = (0..n).filter(|&i| b[i].is_ascii_digit()).collect();
                if let Some(&i) = digits.get(rng.below(digits.len())) {
                    let mut end = i;
                    while end < b.len() && (b[end].is_ascii_digit() || b[end] == b'.') {
                        end += 1;
                    }
                    let v = ["99999999999", "-1", "0", "nan", "inf", "1e38", "-2147483649", "4294967296"][rng.below(8)];
                    b.splice(i..end, v.bytes());
                }
            }
            _ => {
                let i = rng.below(n + 1);
                b.insert(i, rng.next() as u8);
            }
        }
    }
    b
}

/// How far inputs got: imported, and rendered.
static IMPORTED: AtomicUsize = AtomicUsize::new(0);
static RENDERED: AtomicUsize = AtomicUsize::new(0);

/// A glTF binary with its JSON chunk mutated and the chunk lengths made
/// right again, so that the mutant gets past the container into the glTF
/// reader; other inputs as [`mutate`] does.
fn mutate_glb(glb: &[u8], rng: &mut Rng) -> Vec<u8> {
    let len = |at: usize| u32::from_le_bytes(glb[at..at + 4].try_into().unwrap()) as usize;
    let json_len = len(12);
    let (json, rest) = (&glb[20..20 + json_len], &glb[20 + json_len..]);
    let mut json = mutate(json, rng);
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    let mut out = glb[..12].to_vec();
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    out.extend_from_slice(rest);
    let total = out.len() as u32;
    out[8..12].copy_from_slice(&total.to_le_bytes());
    out
}

/// Import `path` (a model, scene file or environment map) as a user's
/// render would, and where that works, build and render it tiny.
fn exercise(path: &Path) {
    let opts = ImportOptions {
        max_triangles: 2_000_000,
        texture_memory_budget: 256 << 20,
        max_texture_size: 4096,
        max_file_bytes: 64 << 20,
        ..Default::default()
    };
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let scene = match ext {
        "hdr" | "exr" => {
            if import::load_environment_with(path, &opts).is_ok() {
                IMPORTED.fetch_add(1, Ordering::Relaxed);
            }
            return;
        }
        "toml" => {
            let Ok(spec) = phitrace::scene_file::read(path) else { return };
            match phitrace::scene_file::load_with(&spec, &opts) {
                Ok(loaded) => loaded.scene,
                Err(_) => return,
            }
        }
        _ => match import::load(path, &opts) {
            Ok((scene, _)) => scene,
            Err(_) => return,
        },
    };
    IMPORTED.fetch_add(1, Ordering::Relaxed);
    if let Ok(session) = Session::new(&scene, &settings(4, 4, 2)) {
        if session.film(&options("cpu:1", 1, 4)).is_ok() {
            RENDERED.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The seeds: files the project writes, in `dir`, and the name each mutant
/// takes (beside its seed's companions, so that references resolve).
fn seeds(dir: &Path) -> Vec<PathBuf> {
    use phitrace::export::{export, ExportOptions};
    let opts = ExportOptions { resolution: Some((8, 8)), source: None };
    export(&phitrace::builtin::cornell(), &dir.join("cornell.glb"), &opts).unwrap();
    export(&phitrace::builtin::tatra::tatra(0.0005), &dir.join("tatra.glb"), &opts).unwrap();
    std::fs::write(dir.join("box.mtl"), "newmtl red\nKd 0.8 0.1 0.1\nKe 0 0 0\nnewmtl lamp\nKd 0 0 0\nKe 5 5 5\n")
        .unwrap();
    std::fs::write(
        dir.join("box.obj"),
        "mtllib box.mtl\no box\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
         vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 -1\nvn 0 0 1\nusemtl red\nf 1/1/1 2/2/1 3/3/1 4/4/1\n\
         f 5/1/2 6/2/2 7/3/2\nf -1 -2 -3\nusemtl lamp\nf 1 2 6 5\ng side\nf 2//1 3//1 7//1 6//1\n",
    )
    .unwrap();
    let mut hdr = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 4 +X 8\n".to_vec();
    for i in 0..32u8 {
        hdr.extend_from_slice(&[100 + i, 120, 140, 129]);
    }
    std::fs::write(dir.join("sky.hdr"), hdr).unwrap();
    ["cornell.glb", "tatra.glb", "cornell.toml", "tatra-env.exr", "box.obj", "box.mtl", "sky.hdr"]
        .iter()
        .map(|n| dir.join(n))
        .collect()
}

/// Where a mutant of `seed` is written: a file that references resolve
/// beside; a mutated MTL is read through its OBJ.
fn target(seed: &Path) -> (PathBuf, PathBuf) {
    let name = seed.file_name().unwrap().to_string_lossy().into_owned();
    match name.as_str() {
        "box.mtl" => (seed.to_path_buf(), seed.with_file_name("box.obj")),
        "tatra-env.exr" => (seed.with_file_name("mutant.exr"), seed.with_file_name("mutant.exr")),
        _ => {
            let ext = seed.extension().unwrap().to_string_lossy().into_owned();
            let p = seed.with_file_name(format!("mutant.{ext}"));
            (p.clone(), p)
        }
    }
}

/// Run one input; a panic or an overlong case is a failure, with the input saved.
fn check(path: &Path, bytes: &[u8], label: &str) {
    let started = Instant::now();
    let outcome = catch_unwind(AssertUnwindSafe(|| exercise(path)));
    let took = started.elapsed();
    if outcome.is_err() || took > CASE_LIMIT {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("fuzz-failures");
        std::fs::create_dir_all(&dir).unwrap();
        let saved = dir.join(format!("{label}-{}", path.file_name().unwrap().to_string_lossy()));
        std::fs::write(&saved, bytes).unwrap();
        let what = if outcome.is_err() { "panicked".to_string() } else { format!("took {took:?}") };
        panic!("{label}: {} {what}; the input is in {}", path.display(), saved.display());
    }
}

#[test]
fn mutated_inputs_never_panic_or_hang() {
    let cases: usize = std::env::var("PHITRACE_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(300);
    let seed: u64 = std::env::var("PHITRACE_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(0x5eed);
    let dir = tempfile::tempdir().unwrap();
    let seeds = seeds(dir.path());
    // Inputs that once failed, first.
    let known = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz");
    for entry in std::fs::read_dir(&known).into_iter().flatten().flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(ext) = Path::new(&name).extension().map(|e| e.to_string_lossy().into_owned()) else { continue };
        let bytes = std::fs::read(entry.path()).unwrap();
        let at = dir.path().join(format!("known.{ext}"));
        std::fs::write(&at, &bytes).unwrap();
        check(&at, &bytes, &format!("known {name}"));
    }
    let mut rng = Rng(seed.wrapping_mul(2).wrapping_add(1));
    let mut total = 0;
    for s in &seeds {
        let original = std::fs::read(s).unwrap();
        let seed_started = Instant::now();
        let (write_to, run) = target(s);
        for case in 0..cases {
            let glb = s.extension().is_some_and(|e| e == "glb");
            let bytes =
                if glb && rng.below(4) != 0 { mutate_glb(&original, &mut rng) } else { mutate(&original, &mut rng) };
            std::fs::write(&write_to, &bytes).unwrap();
            check(&run, &bytes, &format!("seed {seed} {} case {case}", s.file_name().unwrap().to_string_lossy()));
            total += 1;
        }
        std::fs::write(s, &original).unwrap();
        eprintln!(
            "{}: {cases} mutants in {:.1} s",
            s.file_name().unwrap().to_string_lossy(),
            seed_started.elapsed().as_secs_f64()
        );
    }
    let (imported, rendered) = (IMPORTED.load(Ordering::Relaxed), RENDERED.load(Ordering::Relaxed));
    eprintln!("{total} mutated inputs, no panic, no hang: {imported} imported, {rendered} rendered");
    assert!(imported * 10 > total && rendered * 20 > total, "too few mutants get far: the fuzzing tests little");
}
