//! Adaptive sampling: each pixel's decision comes from its own samples, so
//! the image keeps its bits across devices and tile sizes, a stopped pixel
//! holds exactly the samples a fixed render of its count would, and smooth
//! areas stop early.

mod common;
use common::*;
use phitrace::build::KernelSettings;
use phitrace::output::read_exr;
use phitrace::render::{Progress, RenderError};
use phitrace::session::Session;
use std::collections::BTreeSet;

const SAMPLES: u32 = 64;

fn adaptive_settings(w: u32, h: u32) -> KernelSettings {
    KernelSettings { adaptive_threshold: 0.05, adaptive_min_samples: 16, ..settings(w, h, 4) }
}

#[test]
fn adaptive_images_are_identical_across_devices_and_tiles() {
    let scene = phitrace::builtin::cornell();
    let s = adaptive_settings(40, 30);
    let reference = render_scene(&scene, &s, &options("cpu:1", SAMPLES, 16));
    let counts: BTreeSet<u64> = reference.pixels.iter().map(|p| p.samples).collect();
    assert!(counts.len() > 2, "pixels stop at different counts: {counts:?}");
    for device in ["omp:2", "mic", "omp:1+mic", "cpu:1+mic:2"] {
        for tile in [8, 16, 64] {
            let mut opts = options(device, SAMPLES, tile);
            opts.coprocessor.threads = Some(2);
            let film = render_scene(&scene, &s, &opts);
            let differing = film.pixels.iter().zip(&reference.pixels).filter(|(a, b)| a != b).count();
            assert_eq!(differing, 0, "{device} tile {tile}: {differing} pixels differ");
        }
    }
}

/// A pixel that stopped after `n` samples holds the bits a fixed render of
/// `n` samples gives it: stopping changes how many samples, never which.
#[test]
fn a_stopped_pixel_holds_the_first_samples_of_a_fixed_render() {
    let scene = phitrace::builtin::cornell();
    let s = adaptive_settings(32, 24);
    let adaptive = render_scene(&scene, &s, &options("omp:2", SAMPLES, 16));
    let counts: BTreeSet<u64> = adaptive.pixels.iter().map(|p| p.samples).collect();
    // Rounds: 16 samples, then 4 at a time; a pixel stops after two passed
    // tests, so never before 20.
    assert!(counts.iter().all(|&n| (20..=SAMPLES as u64).contains(&n) && n % 4 == 0), "{counts:?}");
    let fixed_settings = KernelSettings { adaptive_threshold: 0.0, ..s };
    let session = Session::new(&scene, &fixed_settings).unwrap();
    for &n in &counts {
        let fixed = session.film(&options("omp:2", n as u32, 16)).unwrap();
        for (i, (a, f)) in adaptive.pixels.iter().zip(&fixed.pixels).enumerate() {
            if a.samples == n {
                assert_eq!(a, f, "pixel {i}, stopped at {n} samples");
            }
        }
    }
}

/// On the Cornell box the light (constant emission, no noise) stops at the
/// earliest chance, and the noisy walls take more samples than it.
#[test]
fn smooth_areas_take_fewer_samples() {
    let scene = phitrace::builtin::cornell();
    let (w, h) = (32, 32);
    let session = Session::new(&scene, &adaptive_settings(w, h)).unwrap();
    let r = session.render(&options("omp:2", SAMPLES, 16), &Progress::for_controllers(1)).unwrap();
    let film = &r.film;
    let lit: Vec<u64> =
        film.to_rgba().iter().zip(&film.pixels).filter(|(c, _)| c[0] > 5.0).map(|(_, p)| p.samples).collect();
    assert!(!lit.is_empty(), "the light is in view");
    // Inside the light, pixels stop after two rounds (its edge pixels are
    // part wall, and noisy).
    let early = lit.iter().filter(|&&n| n == 20).count();
    assert!(early * 2 > lit.len(), "light pixels stop after two rounds: {lit:?}");
    let total = film.samples();
    let mean = total as f64 / (w * h) as f64;
    assert!(mean > 20.0 && mean < SAMPLES as f64, "mean samples per pixel {mean}");
    // The stats count the samples taken, not those planned.
    assert_eq!(r.stats.samples, total);
    assert_eq!(r.stats.devices.iter().map(|d| d.samples).sum::<u64>(), total);
}

#[test]
fn adaptive_sampling_refuses_progressive_passes() {
    let session = Session::new(&phitrace::builtin::cornell(), &adaptive_settings(16, 16)).unwrap();
    let mut opts = options("omp:2", SAMPLES, 16);
    opts.passes = 4;
    let e = session.film(&opts).unwrap_err();
    assert!(matches!(e, RenderError::AdaptivePasses { passes: 4 }), "{e}");
}

#[test]
fn the_cli_writes_the_sample_counts() {
    let dir = tempfile::tempdir().unwrap();
    let (image, map) = (dir.path().join("a.exr"), dir.path().join("counts.exr"));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_phitrace"))
        .args(["render", "builtin:cornell", "--res", "24x24", "--samples", "64", "--bounces", "4"])
        .args(["--device", "omp:2"])
        .args(["--adaptive", "0.05", "--adaptive-min-samples", "16", "-o"])
        .arg(&image)
        .arg("--sample-map")
        .arg(&map)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("adaptive 0.05") && stderr.contains("taken per pixel"), "summary: {stderr}");
    let (w, h, counts) = read_exr(&map).unwrap();
    assert_eq!((w, h), (24, 24));
    // The map is the film's counts, exactly.
    let session = Session::new(&phitrace::builtin::cornell(), &adaptive_settings(24, 24)).unwrap();
    let film = session.film(&options("omp:2", 64, 16)).unwrap();
    for (c, p) in counts.iter().zip(&film.pixels) {
        assert_eq!(c[0] as u64, p.samples);
    }
}
