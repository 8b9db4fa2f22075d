//! Hybrid rendering with the real coprocessor: every mix of devices and
//! every tile size gives the same bits, every pixel sample exactly once.

mod common;
use common::*;
use phitrace::render::{Progress, Unit};
use phitrace::session::Session;

/// The determinism contract across device mixes and tile sizes, on a scene
/// with textures, an HDR environment and glass.
#[test]
fn every_spec_and_tile_size_gives_identical_images() {
    let scene = phitrace::builtin::tatra::tatra(0.003);
    assert!(!scene.textures.is_empty());
    assert!(matches!(scene.environment, phitrace::scene::Environment::Map { .. }));
    assert!(scene.materials.iter().any(|m| m.kind == phitrace::scene::MaterialKind::Dielectric));
    // Four samples: the subpixel positions from the count's pattern (2 x 2).
    let (w, h, spp) = (48, 32, 4);
    let s = phitrace::build::KernelSettings { pixel_samples: spp, ..settings(w, h, 5) };
    let reference = render_scene(&scene, &s, &options("cpu:1", spp, 16));
    assert!(reference.pixels.iter().all(|p| p.samples == spp as u64));
    for device in ["omp:2", "cpu:2", "mic", "omp:1+mic", "cpu:1+mic", "omp:1x2+mic:2"] {
        for tile in [16, 64, 256, w.max(h)] {
            let mut opts = options(device, spp, tile);
            opts.coprocessor.threads = Some(2);
            let film = render_scene(&scene, &s, &opts);
            let differing = film.pixels.iter().zip(&reference.pixels).filter(|(a, b)| a != b).count();
            assert_eq!(differing, 0, "{device} tile {tile}: {differing} pixels differ");
        }
    }
}

/// Each unit is completed exactly once, the units cover every pixel sample
/// once, and every device of a hybrid takes part.
#[test]
fn every_pixel_sample_is_rendered_exactly_once() {
    let session = Session::new(&phitrace::builtin::cornell(), &settings(40, 30, 3)).unwrap();
    let mut opts = options("cpu:1+omp:1x2+mic", 8, 16);
    opts.coprocessor.threads = Some(2);
    let progress = Progress::for_controllers(4);
    let r = session.render(&opts, &progress).unwrap();
    assert_eq!(r.stats.units_repeated, 0);
    assert_eq!(r.stats.devices.len(), 4);
    let done: u64 = r.stats.devices.iter().map(|d| d.samples).sum();
    assert_eq!(done, 40 * 30 * 8, "samples rendered over all devices");
    assert_eq!(progress.samples_done.load(std::sync::atomic::Ordering::Relaxed), 40 * 30 * 8);
    assert!(r.film.pixels.iter().all(|p| p.samples == 8));
    assert!(r.owner.iter().all(|&o| (o as usize) < 4));
    // The plan the scheduler used covers every (pixel, sample) once.
    let frame = phitrace::render::Tile { x: 0, y: 0, w: 40, h: 30 };
    let units: Vec<Unit> = phitrace::render::plan_units(&frame, &opts, 4, false);
    let mut count = vec![0u8; 40 * 30 * 8];
    for u in &units {
        for y in u.tile.y..u.tile.y + u.tile.h {
            for x in u.tile.x..u.tile.x + u.tile.w {
                for s in u.start..u.end {
                    count[((y * 40 + x) * 8 + s) as usize] += 1;
                }
            }
        }
    }
    assert!(count.iter().all(|&c| c == 1));
}

/// Big tiles (four tiles for more controllers than that) are cut finer at
/// the end, so every controller gets work.
#[test]
fn big_tiles_keep_every_device_busy() {
    let session = Session::new(&phitrace::builtin::cornell(), &settings(64, 64, 3)).unwrap();
    let opts = options("cpu:2+omp:1x2", 16, 32);
    let r = session.render(&opts, &Progress::default()).unwrap();
    assert!(r.stats.units >= 16, "{} units", r.stats.units);
    assert!(r.stats.devices.iter().all(|d| d.tiles > 0), "{:?}", r.stats.devices);
}
