//! Shared helpers of the integration tests.
#![allow(dead_code)]

pub mod gltf;

use phitrace::build::KernelSettings;
use phitrace::render::{CoprocessorOptions, DeviceSpec, Film, Pin, RenderOptions};
use phitrace::scene::Scene;
use phitrace::session::Session;

pub fn settings(width: u32, height: u32, max_bounces: u32) -> KernelSettings {
    KernelSettings { width, height, max_bounces, ..Default::default() }
}

pub fn options(device: &str, samples: u32, tile: u32) -> RenderOptions {
    RenderOptions {
        tile: (tile, tile),
        subtile: (8, 8),
        pin: Pin::Off,
        coprocessor: CoprocessorOptions { program: Some(env!("CARGO_BIN_EXE_phitrace").into()), ..Default::default() },
        ..RenderOptions::new(device.parse::<DeviceSpec>().unwrap(), samples)
    }
}

/// Build, encode, validate and render, as the CLI does.
pub fn render_scene(scene: &Scene, settings: &KernelSettings, opts: &RenderOptions) -> Film {
    Session::new(scene, settings).expect("scene builds").film(opts).expect("render succeeds")
}

/// Mean and standard error of the mean of one channel over all pixels.
pub fn mean_and_error(film: &Film, channel: usize) -> (f64, f64) {
    let v: Vec<f64> = film.to_rgba().iter().map(|p| p[channel] as f64).collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// A white directional light of irradiance `intensity` shining towards `direction`.
pub fn sun(intensity: f32, direction: glam::Vec3) -> phitrace::scene::Light {
    phitrace::scene::Light {
        name: "sun".into(),
        kind: phitrace::scene::LightKind::Directional,
        color: glam::Vec3::ONE,
        intensity,
        position: glam::Vec3::ZERO,
        direction,
    }
}
