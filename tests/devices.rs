//! The determinism contract of the host devices: the value of a pixel depends
//! only on the scene, the settings, the pixel and the sample range, so every
//! device, thread count, tile size and pass split gives the same bits.

mod common;
use common::*;
use phitrace::builtin;
use phitrace::render::Film;

fn assert_same(reference: &Film, other: &Film, what: &str) {
    assert_eq!(reference.pixels.len(), other.pixels.len());
    let differing = reference.pixels.iter().zip(&other.pixels).filter(|(a, b)| a != b).count();
    assert_eq!(differing, 0, "{what}: {differing} pixels differ from the reference");
}

fn check_all_splits(scene: &phitrace::scene::Scene, w: u32, h: u32, samples: u32, bounces: u32) {
    let s = settings(w, h, bounces);
    let reference = render_scene(scene, &s, &options("cpu:1", samples, w.max(h)));
    assert!(
        reference.pixels.iter().all(|p| p.samples == samples as u64),
        "every pixel rendered exactly once per sample"
    );
    assert!(reference.pixels.iter().any(|p| p.rgb != [0; 3]), "the reference is not black");
    for device in ["cpu:1", "cpu:2", "omp:2", "omp:1x2", "omp:3x2"] {
        for tile in [16, 64, w.max(h)] {
            let film = render_scene(scene, &s, &options(device, samples, tile));
            assert_same(&reference, &film, &format!("{device} tile {tile}"));
        }
    }
    for passes in [2, 4] {
        let mut opts = options("omp:2", samples, 16);
        opts.passes = passes;
        assert_same(&reference, &render_scene(scene, &s, &opts), &format!("{passes} passes"));
    }
}

#[test]
fn cornell_is_identical_for_every_device_tile_and_pass_split() {
    check_all_splits(&builtin::cornell(), 40, 30, 8, 8);
}

#[test]
fn textured_hdri_glass_scene_is_identical_for_every_split() {
    let scene = builtin::tatra::tatra(0.003);
    assert!(!scene.textures.is_empty());
    check_all_splits(&scene, 40, 28, 4, 6);
}

#[test]
fn seed_changes_the_noise_but_not_the_mean() {
    let scene = builtin::furnace();
    let mut s = settings(16, 16, 4);
    let a = render_scene(&scene, &s, &options("cpu:2", 8, 16));
    s.seed = 7;
    let b = render_scene(&scene, &s, &options("cpu:2", 8, 16));
    assert_ne!(a.pixels, b.pixels);
    let (ma, ea) = mean_and_error(&a, 1);
    let (mb, eb) = mean_and_error(&b, 1);
    assert!((ma - mb).abs() < 5.0 * (ea * ea + eb * eb).sqrt() + 1e-3);
}

/// The coprocessor's dynamic pixel loop gives the host's pixels, for any
/// thread count (its threads oversubscribe the 2 cores here on purpose).
#[test]
fn coprocessor_tile_loop_matches_the_host() {
    use phitrace::offload::{Coprocessor, CoprocessorConfig};
    let session = phitrace::session::Session::new(&builtin::cornell(), &settings(24, 20, 4)).unwrap();
    let kg = session.view();
    let tile = phitrace::render::Tile { x: 3, y: 2, w: 17, h: 13 };
    let host = phitrace::render::render_tile(&kg, &tile, 0, 6);
    for threads in [1, 3, 16] {
        let config = CoprocessorConfig {
            program: env!("CARGO_BIN_EXE_phitrace").into(),
            cores: vec![],
            threads,
            name: "mic0".into(),
            ..Default::default()
        };
        let mut cop = Coprocessor::spawn(&config).unwrap();
        cop.alloc_kg(session.arena()).unwrap();
        let ticket = cop.path_trace(tile, 0, 6).unwrap();
        assert_eq!(cop.wait(ticket).unwrap(), host, "{threads} coprocessor threads");
    }
}
