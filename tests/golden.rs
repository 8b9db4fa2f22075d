//! Every built-in scene's image against a saved hash list: the bits of the
//! film (the fixed-point sums, so every bit of every pixel counts) for each
//! scene, in both triangle arithmetics (the only setting whose default
//! depends on the CPU). The list was made from the code before the host's
//! restructuring; it holds for the paper's sampler (`sobol-cp`), whose
//! images never change. Regenerate only on purpose, with
//! `PHITRACE_BLESS=1 cargo test --test golden`.

mod common;
use common::*;
use phitrace::build::TriangleArithmetic;
use phitrace::builtin;
use std::fmt::Write as _;

const HASHES: &str = "tests/data/builtin-image-hashes.txt";

/// (scene, detail, width, height, samples, bounces, seed): small, but every
/// scene with its textures, lights and environment.
const CASES: &[(&str, f32, u32, u32, u32, u32, u32)] = &[
    ("cornell", 1.0, 64, 48, 32, 8, 0),
    ("cornell", 1.0, 40, 30, 8, 3, 5),
    ("tatra", 0.01, 48, 36, 16, 8, 0),
    ("bones", 0.005, 48, 36, 8, 8, 0),
    ("furnace", 1.0, 32, 32, 8, 8, 0),
    ("plane", 1.0, 32, 32, 8, 4, 0),
];

/// FNV-1a, 64 bits.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

fn current_hashes() -> String {
    let mut out = String::new();
    for &(name, detail, w, h, spp, bounces, seed) in CASES {
        let scene = builtin::builtin(name, detail).expect("built-in scene");
        for (label, arithmetic) in [("separate", TriangleArithmetic::Separate), ("fused", TriangleArithmetic::Fused)] {
            let settings = phitrace::build::KernelSettings {
                arithmetic,
                seed,
                sampler: phitrace::build::Sampler::SobolCp,
                ..settings(w, h, bounces)
            };
            let film = render_scene(&scene, &settings, &options("cpu:2", spp, 16));
            let hash = fnv1a(bytemuck::cast_slice(&film.pixels));
            let _ = writeln!(
                out,
                "{name} detail {detail} {w}x{h} {spp} spp {bounces} bounces seed {seed} {label}: {hash:016x}"
            );
        }
    }
    out
}

#[test]
fn builtin_scenes_keep_their_bits() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(HASHES);
    let now = current_hashes();
    if std::env::var_os("PHITRACE_BLESS").is_some() {
        std::fs::write(&path, &now).expect("write the hash list");
        return;
    }
    let saved = std::fs::read_to_string(&path).expect("the saved hash list");
    let differ: Vec<String> = saved
        .lines()
        .zip(now.lines())
        .filter(|(a, b)| a != b)
        .map(|(a, b)| format!("saved   {a}\nnow     {b}"))
        .collect();
    assert_eq!(saved.lines().count(), now.lines().count(), "the cases changed:\n{now}");
    assert!(differ.is_empty(), "images changed:\n{}", differ.join("\n"));
}
