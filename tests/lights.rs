//! Punctual lights (glTF KHR_lights_punctual) against their analytic answers.
//!
//! A white Lambertian plane (albedo 1) under a black sky, lit by one delta
//! light: every sample of a pixel gives the same value (the light has one
//! direction, the BSDF-sampled bounce sees only black sky), so the film's
//! mean is exact up to its fixed point (2^-24) and f32 rounding.

mod common;

use common::{options, render_scene, settings};
use glam::Vec3;
use phitrace::scene::{Camera, Environment, Light, LightKind, Material, Scene};
use std::f32::consts::{FRAC_1_PI, PI};

/// The built-in 2000 m plane (y = 0, facing +y), white, black sky, camera `height` above
/// (`at`, 0) looking straight down with a narrow field of view.
fn plane_scene(lights: Vec<Light>, at: (f32, f32), height: f32) -> Scene {
    let mut scene = phitrace::builtin::plane();
    scene.name = "lit plane".into();
    scene.materials = vec![Material { name: "white".into(), base_color: Vec3::ONE, ..Default::default() }];
    scene.camera = Camera {
        position: Vec3::new(at.0, height, at.1),
        look_at: Vec3::new(at.0, 0.0, at.1),
        up: Vec3::Z,
        vfov_deg: 0.01,
        ..Default::default()
    };
    scene.environment = Environment::Color(Vec3::ZERO);
    scene.lights = lights;
    scene
}

/// Every pixel's RGB of a 4x4, 16 spp render.
fn render(scene: &Scene) -> Vec<[f32; 3]> {
    let film = render_scene(scene, &settings(4, 4, 3), &options("cpu:2", 16, 4));
    film.to_rgba().iter().map(|p| [p[0], p[1], p[2]]).collect()
}

fn light(kind: LightKind, intensity: f32, position: Vec3, direction: Vec3) -> Light {
    Light { name: "test".into(), kind, color: Vec3::ONE, intensity, position, direction }
}

/// The film's fixed point rounds each sample to 2^-24; f32 arithmetic adds a
/// few ulps.
const EXACT: f32 = 4.0 / (1 << 24) as f32;

#[test]
fn directional_light_of_one_lux_gives_one_over_pi() {
    let sun = light(LightKind::Directional, 1.0, Vec3::ZERO, -Vec3::Y);
    for p in render(&plane_scene(vec![sun], (0.0, 0.0), 1.0)) {
        for c in p {
            assert!((c - FRAC_1_PI).abs() <= EXACT, "{c} vs 1/pi = {FRAC_1_PI}");
        }
    }
    // Tilted by 60 degrees: E cos(60) / pi. The colour multiplies.
    let tilted = Light {
        color: Vec3::new(1.0, 0.5, 0.25),
        ..light(LightKind::Directional, 2.0, Vec3::ZERO, Vec3::new(60f32.to_radians().sin(), -0.5, 0.0))
    };
    for p in render(&plane_scene(vec![tilted], (3.0, -2.0), 1.0)) {
        for (c, k) in p.into_iter().zip([1.0, 0.5, 0.25]) {
            let want = 2.0 * k * 0.5 / PI;
            assert!((c - want).abs() <= 1e-5 * want + EXACT, "{c} vs {want}");
        }
    }
    // From below: the plane's front side sees nothing.
    let below = light(LightKind::Directional, 1.0, Vec3::ZERO, Vec3::Y);
    assert!(render(&plane_scene(vec![below], (0.0, 0.0), 1.0)).iter().all(|p| *p == [0.0; 3]));
}

#[test]
fn point_light_follows_the_inverse_square_law() {
    // Intensity 1 cd at height 2: irradiance 1/4 right below, radiance (1/4)/pi.
    let bulb = light(LightKind::Point, 1.0, Vec3::new(0.0, 2.0, 0.0), Vec3::ZERO);
    let want = 0.25 * FRAC_1_PI;
    for p in render(&plane_scene(vec![bulb.clone()], (0.0, 0.0), 1.0)) {
        for c in p {
            // The pixels cover a few micrometres around the foot point.
            assert!((c - want).abs() <= 1e-5 * want + EXACT, "{c} vs {want}");
        }
    }
    // Off to the side at distance r: I h / (h^2 + r^2)^(3/2) / pi.
    let (h, r) = (2.0f32, 1.5f32);
    let want = h / (h * h + r * r).powf(1.5) * FRAC_1_PI;
    for p in render(&plane_scene(vec![bulb], (r, 0.0), 1.0)) {
        assert!((p[0] - want).abs() <= 1e-4 * want, "{} vs {want}", p[0]);
    }
}

#[test]
fn spot_light_is_a_point_light_inside_its_inner_cone_and_dark_outside() {
    let pos = Vec3::new(0.0, 2.0, 0.0);
    let cone = LightKind::Spot { inner_cone_angle: 30f32.to_radians(), outer_cone_angle: 45f32.to_radians() };
    let spot = light(cone, 1.0, pos, -Vec3::Y);
    let bulb = light(LightKind::Point, 1.0, pos, Vec3::ZERO);
    // Inside the inner cone (straight below, and 20 degrees off the axis):
    // bit for bit the point light.
    for at in [(0.0, 0.0), (2.0 * 20f32.to_radians().tan(), 0.0)] {
        let s = render(&plane_scene(vec![spot.clone()], at, 1.0));
        assert_eq!(s, render(&plane_scene(vec![bulb.clone()], at, 1.0)), "at {at:?}");
        assert!(s[0][0] > 0.0);
    }
    // Outside the outer cone (50 and 70 degrees off the axis): black.
    for deg in [50f32, 70.0] {
        let at = (0.0, 2.0 * deg.to_radians().tan());
        assert!(render(&plane_scene(vec![spot.clone()], at, 1.0)).iter().all(|p| *p == [0.0; 3]), "{deg} deg");
    }
    // Between, glTF's falloff: t^2 with t linear in the cosine.
    let deg = 40f32;
    let at = (2.0 * deg.to_radians().tan(), 0.0);
    let (ci, co, c) = (30f32.to_radians().cos(), 45f32.to_radians().cos(), deg.to_radians().cos());
    let t = (c - co) / (ci - co);
    let point = render(&plane_scene(vec![bulb], at, 1.0))[0][0];
    let s = render(&plane_scene(vec![spot], at, 1.0))[0][0];
    assert!((s - t * t * point).abs() <= 1e-3 * point, "{s} vs {} (t = {t})", t * t * point);
}

#[test]
fn punctual_lights_are_picked_by_power() {
    // Two point lights of powers 4 pi and 16 pi, each giving irradiance 1/4
    // right below: picked with probabilities 0.2 and 0.8, so single samples
    // differ, but the mean is the sum, (1/4 + 1/4) / pi.
    let low = light(LightKind::Point, 1.0, Vec3::new(0.0, 2.0, 0.0), Vec3::ZERO);
    let high = light(LightKind::Point, 4.0, Vec3::new(0.0, 4.0, 0.0), Vec3::ZERO);
    let want = 0.5 * FRAC_1_PI;
    let scene = plane_scene(vec![low, high], (0.0, 0.0), 1.0);
    let film = render_scene(&scene, &settings(8, 8, 2), &options("cpu:2", 256, 8));
    let (mean, err) = common::mean_and_error(&film, 0);
    assert!((mean - want as f64).abs() <= 5.0 * err + 1e-4, "{mean} +- {err} vs {want}");
}

#[test]
fn bad_lights_are_refused_by_the_build() {
    use phitrace::build::{build, BuildError};
    let bad = [
        light(LightKind::Point, f32::NAN, Vec3::ONE, Vec3::ZERO),
        light(LightKind::Point, -1.0, Vec3::ONE, Vec3::ZERO),
        light(LightKind::Point, 1.0, Vec3::splat(f32::INFINITY), Vec3::ZERO),
        light(LightKind::Directional, 1.0, Vec3::ZERO, Vec3::ZERO),
        light(LightKind::Spot { inner_cone_angle: 0.5, outer_cone_angle: 0.2 }, 1.0, Vec3::ONE, -Vec3::Y),
    ];
    for l in bad {
        let scene = plane_scene(vec![l.clone()], (0.0, 0.0), 1.0);
        let e = build(&scene, &settings(4, 4, 2)).err();
        assert!(matches!(e, Some(BuildError::Light { .. })), "{l:?}: {e:?}");
    }
}

/// Triangles of a textured emitter are picked by the texture's power over
/// each one: two quads of one emissive material, one over the black half
/// of its texture, one over the white half. Every emissive triangle stays
/// a light (a floor of a thousandth of the texture's mean).
#[test]
fn textured_emitters_are_picked_by_their_texels() {
    use glam::Vec2;
    use phitrace::scene::{Mesh, Texture, TextureData};
    let mut scene = plane_scene(vec![], (0.0, 0.0), 5.0);
    scene.materials.push(Material {
        name: "screen".into(),
        emission: Vec3::ONE,
        emission_texture: Some(0),
        ..Default::default()
    });
    scene.textures = vec![Texture {
        name: "half".into(),
        width: 4,
        height: 1,
        data: TextureData::Rgba8 {
            texels: vec![[0, 0, 0, 255], [0, 0, 0, 255], [255, 255, 255, 255], [255, 255, 255, 255]],
            srgb: false,
        },
    }];
    let quad = |x: f32, u: f32| Mesh {
        name: format!("quad at u {u}"),
        positions: vec![
            Vec3::new(x, 2.0, 0.0),
            Vec3::new(x + 1.0, 2.0, 0.0),
            Vec3::new(x + 1.0, 2.0, 1.0),
            Vec3::new(x, 2.0, 1.0),
        ],
        uvs: Some(vec![Vec2::new(u, 0.5), Vec2::new(u + 0.1, 0.5), Vec2::new(u + 0.1, 0.5), Vec2::new(u, 0.5)]),
        indices: vec![[0, 2, 1], [0, 3, 2]],
        material: 1,
        ..Default::default()
    };
    // (u from 0.2 to 0.3 lies between the centres of two black texels.)
    scene.meshes.push(quad(-2.0, 0.2));
    scene.meshes.push(quad(1.0, 0.7));
    let (kd, stats) = phitrace::build::build(&scene, &settings(8, 8, 2)).unwrap();
    assert_eq!(stats.emissive_triangles, 4, "every emissive triangle is a light");
    let pmf: Vec<f32> = kd.light_cdf.windows(2).map(|w| w[1] - w[0]).collect();
    // The lights in BVH order: tell them apart by their triangle's x.
    let kg = kd.view();
    let x = |l: usize| kg.triangle(kg.lights[l].index as usize).v0[0];
    let (dark, bright): (Vec<usize>, Vec<usize>) = (0..4).partition(|&l| x(l) < 0.0);
    let (d, b): (f32, f32) = (dark.iter().map(|&l| pmf[l]).sum(), bright.iter().map(|&l| pmf[l]).sum());
    assert!(b > 0.99 && d > 0.0 && d < 0.01, "dark quads {d}, bright quads {b}");
}
