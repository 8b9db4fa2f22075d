//! Built-in scenes, so that a render needs no files.
//!
//! - `cornell`: the Cornell box from the published Cornell measurements.
//! - `tatra`: stands in for the paper's Benchmark 1 (1.2 M triangles,
//!   textures, HDRI lighting).
//! - `bones`: stands in for Benchmark 2 (7.7 M triangles, no textures).
//! - `sphere`: a displaced sphere of about a million triangles under a
//!   constant sky, the big-mesh scene of the speed and noise suites.
//! - `furnace`, `plane`: analytic test scenes.
//!
//! `detail` scales the procedural meshes (1.0 = the paper's triangle counts).

pub mod bones;
pub mod mesh;
pub mod tatra;

use crate::scene::{Camera, Environment, Material, Mesh, Scene};
use glam::Vec3;

/// Names accepted by [`builtin`].
pub const NAMES: &[&str] = &["cornell", "tatra", "bones", "sphere", "furnace", "plane"];

/// The built-in scene `name` at `detail`, or `None` for an unknown name.
pub fn builtin(name: &str, detail: f32) -> Option<Scene> {
    match name {
        "cornell" => Some(cornell()),
        "tatra" => Some(tatra::tatra(detail)),
        "bones" => Some(bones::bones(detail)),
        "sphere" => Some(sphere(detail)),
        "furnace" => Some(furnace()),
        "plane" => Some(plane()),
        _ => None,
    }
}

/// Quads (4 corners, in the order the Cornell data lists them) to a flat mesh.
fn quads(name: &str, material: u32, corners: &[[f32; 3]]) -> Mesh {
    let positions: Vec<Vec3> = corners.iter().map(|&c| Vec3::from_array(c) * 0.01).collect();
    let indices = (0..corners.len() as u32 / 4)
        .flat_map(|q| [[4 * q, 4 * q + 1, 4 * q + 2], [4 * q, 4 * q + 2, 4 * q + 3]])
        .collect();
    Mesh { name: name.into(), positions, indices, material, ..Default::default() }
}

/// The Cornell box (<https://www.graphics.cornell.edu/online/box/data.html>):
/// geometry in millimetres scaled by 0.01, Lambertian materials, a one-sided
/// 130 x 105 mm ceiling light lowered to y = 548.3 mm, black world.
pub fn cornell() -> Scene {
    let diffuse = |name: &str, rgb: [f32; 3]| Material {
        name: name.into(),
        base_color: Vec3::from_array(rgb),
        ..Default::default()
    };
    let materials = vec![
        diffuse("white", [0.725, 0.71, 0.68]),
        diffuse("red", [0.63, 0.065, 0.05]),
        diffuse("green", [0.14, 0.45, 0.091]),
        Material {
            name: "light".into(),
            base_color: Vec3::splat(0.78),
            emission: Vec3::new(17.0, 12.0, 4.0),
            ..Default::default()
        },
    ];
    let (white, red, green, light) = (0, 1, 2, 3);
    let meshes = vec![
        quads("floor", white, &[[552.8, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 559.2], [549.6, 0.0, 559.2]]),
        quads("ceiling", white, &[[556.0, 548.8, 0.0], [556.0, 548.8, 559.2], [0.0, 548.8, 559.2], [0.0, 548.8, 0.0]]),
        quads(
            "back wall",
            white,
            &[[549.6, 0.0, 559.2], [0.0, 0.0, 559.2], [0.0, 548.8, 559.2], [556.0, 548.8, 559.2]],
        ),
        quads("right wall", green, &[[0.0, 0.0, 559.2], [0.0, 0.0, 0.0], [0.0, 548.8, 0.0], [0.0, 548.8, 559.2]]),
        quads("left wall", red, &[[552.8, 0.0, 0.0], [549.6, 0.0, 559.2], [556.0, 548.8, 559.2], [556.0, 548.8, 0.0]]),
        quads(
            "light",
            light,
            &[[343.0, 548.3, 227.0], [343.0, 548.3, 332.0], [213.0, 548.3, 332.0], [213.0, 548.3, 227.0]],
        ),
        quads(
            "short block",
            white,
            &[
                [130.0, 165.0, 65.0],
                [82.0, 165.0, 225.0],
                [240.0, 165.0, 272.0],
                [290.0, 165.0, 114.0],
                [290.0, 0.0, 114.0],
                [290.0, 165.0, 114.0],
                [240.0, 165.0, 272.0],
                [240.0, 0.0, 272.0],
                [130.0, 0.0, 65.0],
                [130.0, 165.0, 65.0],
                [290.0, 165.0, 114.0],
                [290.0, 0.0, 114.0],
                [82.0, 0.0, 225.0],
                [82.0, 165.0, 225.0],
                [130.0, 165.0, 65.0],
                [130.0, 0.0, 65.0],
                [240.0, 0.0, 272.0],
                [240.0, 165.0, 272.0],
                [82.0, 165.0, 225.0],
                [82.0, 0.0, 225.0],
            ],
        ),
        quads(
            "tall block",
            white,
            &[
                [423.0, 330.0, 247.0],
                [265.0, 330.0, 296.0],
                [314.0, 330.0, 456.0],
                [472.0, 330.0, 406.0],
                [423.0, 0.0, 247.0],
                [423.0, 330.0, 247.0],
                [472.0, 330.0, 406.0],
                [472.0, 0.0, 406.0],
                [472.0, 0.0, 406.0],
                [472.0, 330.0, 406.0],
                [314.0, 330.0, 456.0],
                [314.0, 0.0, 456.0],
                [314.0, 0.0, 456.0],
                [314.0, 330.0, 456.0],
                [265.0, 330.0, 296.0],
                [265.0, 0.0, 296.0],
                [265.0, 0.0, 296.0],
                [265.0, 330.0, 296.0],
                [423.0, 330.0, 247.0],
                [423.0, 0.0, 247.0],
            ],
        ),
    ];
    let camera = Camera::pinhole(Vec3::new(2.78, 2.73, -8.0), Vec3::new(2.78, 2.73, 0.0), 39.3077);
    Scene {
        name: "cornell".into(),
        meshes,
        materials,
        textures: vec![],
        camera,
        environment: Environment::Color(Vec3::ZERO),
        lights: Vec::new(),
    }
}

/// A sphere of radius 1 displaced by fractal noise (up to about 12% of its
/// radius), diffuse of albedo 0.6, under a constant white sky: 1,003,520
/// triangles at `detail` 1 (1024 segments by 491 rings), fewer as `detail`
/// shrinks (in proportion). Every bounce sees the sky, so its noise is the
/// environment's and the diffuse surface's, with no light source to find.
pub fn sphere(detail: f32) -> Scene {
    let k = detail.clamp(1e-4, 4.0).sqrt();
    let (segments, rings) = (((1024.0 * k) as u32).max(16), ((490.0 * k) as u32).max(8) + 1);
    let surface = mesh::sphere_grid(segments, rings, 0, |u, v| {
        let (phi, theta) = (u * std::f32::consts::TAU, v * std::f32::consts::PI);
        let dir = Vec3::new(theta.sin() * phi.cos(), -theta.cos(), -theta.sin() * phi.sin());
        dir * (1.0 + 0.12 * mesh::fbm(dir * 4.0, 6, 17, 0))
    });
    let material = Material { name: "diffuse".into(), base_color: Vec3::splat(0.6), ..Default::default() };
    let camera = Camera {
        position: Vec3::new(0.0, 1.2, 3.4),
        look_at: Vec3::new(0.0, 0.0, 0.0),
        vfov_deg: 40.0,
        ..Default::default()
    };
    Scene {
        name: "sphere".into(),
        meshes: vec![surface],
        materials: vec![material],
        textures: vec![],
        camera,
        environment: Environment::Color(Vec3::ONE),
        lights: Vec::new(),
    }
}

/// White furnace: a diffuse sphere of albedo 1 under a uniform white sky.
/// Every pixel's expected value is exactly 1.
pub fn furnace() -> Scene {
    let sphere = mesh::uv_sphere(1.0, 64, 32, 0);
    let material = Material { name: "white".into(), base_color: Vec3::ONE, ..Default::default() };
    let camera =
        Camera { position: Vec3::new(0.0, 0.0, 4.0), look_at: Vec3::ZERO, vfov_deg: 40.0, ..Default::default() };
    Scene {
        name: "furnace".into(),
        meshes: vec![sphere],
        materials: vec![material],
        textures: vec![],
        camera,
        environment: Environment::Color(Vec3::ONE),
        lights: Vec::new(),
    }
}

/// A large Lambertian plane of albedo 0.5 under a constant sky of radiance 1,
/// seen from above: the analytic radiance of the plane is 0.5.
pub fn plane() -> Scene {
    let s = 1000.0;
    let plane = Mesh {
        name: "plane".into(),
        positions: vec![Vec3::new(-s, 0.0, -s), Vec3::new(-s, 0.0, s), Vec3::new(s, 0.0, s), Vec3::new(s, 0.0, -s)],
        normals: Some(vec![Vec3::Y; 4]),
        indices: vec![[0, 1, 2], [0, 2, 3]],
        material: 0,
        ..Default::default()
    };
    let material = Material { name: "grey".into(), base_color: Vec3::splat(0.5), ..Default::default() };
    let camera = Camera {
        position: Vec3::new(0.0, 1.0, 0.0),
        look_at: Vec3::new(0.0, 0.0, 0.5),
        vfov_deg: 30.0,
        ..Default::default()
    };
    Scene {
        name: "plane".into(),
        meshes: vec![plane],
        materials: vec![material],
        textures: vec![],
        camera,
        environment: Environment::Color(Vec3::ONE),
        lights: Vec::new(),
    }
}
