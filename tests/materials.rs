//! glTF's metallic-roughness materials: per-texel metallic and roughness,
//! tangent-space normal maps (the file's tangents or MikkTSpace's), their
//! import and their bits on every device.

mod common;
use common::*;
use glam::{Quat, Vec2, Vec3, Vec4};
use phitrace::scene::{Camera, Environment, Material, MaterialKind, Mesh, Scene, Texture, TextureData};

const ALBEDO: f32 = 0.5;
const IRRADIANCE: f32 = 2.0;

/// A 1 x 1 linear texture.
fn texel(name: &str, rgba: [u8; 4]) -> Texture {
    Texture { name: name.into(), width: 1, height: 1, data: TextureData::Rgba8 { texels: vec![rgba], srgb: false } }
}

/// A 10 x 10 quad at the origin facing +y (u along +x, v along +z), turned
/// by `turn`, with tangents `tangents` (None: generated).
fn quad(turn: Quat, tangents: Option<Vec4>) -> Mesh {
    let corners =
        [Vec3::new(-5.0, 0.0, -5.0), Vec3::new(-5.0, 0.0, 5.0), Vec3::new(5.0, 0.0, 5.0), Vec3::new(5.0, 0.0, -5.0)];
    Mesh {
        name: "quad".into(),
        positions: corners.iter().map(|&p| turn * p).collect(),
        normals: Some(vec![turn * Vec3::Y; 4]),
        uvs: Some(corners.iter().map(|p| Vec2::new((p.x + 5.0) / 10.0, (p.z + 5.0) / 10.0)).collect()),
        tangents: tangents.map(|t| vec![t; 4]),
        indices: vec![[0, 1, 2], [0, 2, 3]],
        material: 0,
        ..Default::default()
    }
}

/// The quad seen from above under a directional light shining towards
/// `light_dir`, black sky, direct light only.
fn lit_quad(mesh: Mesh, material: Material, textures: Vec<Texture>, light_dir: Vec3) -> Scene {
    Scene {
        name: "lit quad".into(),
        meshes: vec![mesh],
        materials: vec![material],
        textures,
        camera: Camera::pinhole(Vec3::new(0.0, 3.0, 0.5), Vec3::ZERO, 30.0),
        environment: Environment::Color(Vec3::ZERO),
        lights: vec![common::sun(IRRADIANCE, light_dir)],
    }
}

fn diffuse(normal_texture: Option<u32>) -> Material {
    Material { base_color: Vec3::splat(ALBEDO), normal_texture, ..Default::default() }
}

/// The mean red value of an image rendered with one bounce.
fn mean_red(scene: &Scene) -> f64 {
    let film = render_scene(scene, &settings(16, 16, 1), &options("omp:2", 4, 16));
    common::mean_and_error(&film, 0).0
}

/// The decoded tangent-space normal of an 8-bit texel, as the kernel reads it.
fn decoded(c: [u8; 3]) -> Vec3 {
    Vec3::from_array(c.map(|v| 2.0 * (v as f32 / 255.0) - 1.0))
}

/// Cycles' bump correction of a diffuse lobe (Conty Estevez et al. 2019)
/// for a normal `n` bent from the smooth normal `smooth`, light from `l`:
/// 0 where `l` is on the other side of the smooth surface than `n` says,
/// else the GGX shadowing of a microsurface as rough as the bend.
fn bump_shadowing(smooth: Vec3, n: Vec3, l: Vec3) -> f64 {
    let (cos_si, cos_sn) = (smooth.dot(l) as f64, smooth.dot(n) as f64);
    if cos_si * cos_sn * n.dot(l) as f64 <= 0.0 {
        return 0.0;
    }
    let alpha2 = (0.125 * (1.0 / (cos_sn * cos_sn) - 1.0)).clamp(0.0, 1.0);
    1.0 / (1.0 + 0.5 * ((1.0 + alpha2 * (1.0 / (cos_si * cos_si) - 1.0)).sqrt() - 1.0))
}

/// A normal map that tilts every normal by 30 degrees towards the tangent
/// renders like the quad itself tilted by 30 degrees times Cycles' bump
/// correction, and like the Lambertian formula for the decoded normal
/// times that correction.
#[test]
fn a_normal_map_shades_like_the_tilted_surface() {
    let tilt = 30f32.to_radians();
    // Tangent-space normal (sin, 0, cos), encoded in 8 bits.
    let c = [(tilt.sin() + 1.0) / 2.0, 0.5, (tilt.cos() + 1.0) / 2.0].map(|v| (v * 255.0).round() as u8);
    let map = texel("tilt", [c[0], c[1], c[2], 255]);
    // The tangent is +x: the shading normal tilts from +y towards +x,
    // as the quad turned by -30 degrees about z.
    let turned = Quat::from_rotation_z(-tilt);
    for light_from in [Vec3::new(tilt.sin(), tilt.cos(), 0.0), Vec3::new(-0.6, 0.8, 0.0), Vec3::new(0.3, 0.9, 0.3)] {
        let light_from = light_from.normalize();
        let mapped = mean_red(&lit_quad(
            quad(Quat::IDENTITY, Some(Vec4::new(1.0, 0.0, 0.0, 1.0))),
            diffuse(Some(0)),
            vec![map.clone()],
            -light_from,
        ));
        let tilted = mean_red(&lit_quad(quad(turned, None), diffuse(None), vec![], -light_from));
        let m = decoded(c);
        let n = (Vec3::X * m.x + Vec3::Z * -m.y + Vec3::Y * m.z).normalize();
        let g = bump_shadowing(Vec3::Y, n, light_from);
        assert!(g > 0.5 && g <= 1.0, "{g}");
        let expected = (ALBEDO * IRRADIANCE / std::f32::consts::PI * n.dot(light_from).max(0.0)) as f64 * g;
        assert!((mapped - expected).abs() <= 1e-4 * expected, "light from {light_from}: {mapped}, formula {expected}");
        assert!(
            (mapped - tilted * g).abs() <= 0.01 * tilted,
            "light from {light_from}: mapped {mapped}, tilted quad {tilted} x {g}"
        );
    }
    // Without the map the quad is lit by the cosine of the light's angle.
    let flat = mean_red(&lit_quad(quad(Quat::IDENTITY, None), diffuse(None), vec![], -Vec3::Y));
    assert!((flat - (ALBEDO * IRRADIANCE / std::f32::consts::PI) as f64).abs() < 1e-5, "{flat}");
}

/// Where the normal map tilts the normals so far from the viewer that the
/// mirror direction would go below the surface, the glossy lobes' normal
/// is turned towards the viewer (Cycles' valid specular reflection), but
/// the diffuse base keeps the map's own: a Lambertian quad and a
/// principled one without specular layer, their normals tilted 60 degrees
/// away from the camera, shade by the Lambertian formula for the map's
/// normal times the bump correction.
#[test]
fn the_diffuse_base_keeps_the_normal_maps_normal() {
    let tilt = 60f32.to_radians();
    let c = [(tilt.sin() + 1.0) / 2.0, 0.5, (tilt.cos() + 1.0) / 2.0].map(|v| (v * 255.0).round() as u8);
    let map = texel("tilt", [c[0], c[1], c[2], 255]);
    let m = decoded(c);
    let n = (Vec3::X * m.x + Vec3::Z * -m.y + Vec3::Y * m.z).normalize();
    // The camera looks down from (0, 3, 0.5): the mirror direction about n
    // lies below the quad.
    let wo = Vec3::new(0.0, 3.0, 0.5).normalize();
    assert!((2.0 * n.dot(wo) * n - wo).y < -0.3);
    let principled = Material { kind: MaterialKind::Principled, specular: 0.0, roughness: 0.5, ..diffuse(Some(0)) };
    for material in [diffuse(Some(0)), principled] {
        for light_from in [Vec3::new(0.8, 0.6, 0.0), Vec3::new(0.3, 0.9, 0.3), Vec3::new(-0.2, 0.9, -0.3)] {
            let light_from = light_from.normalize();
            let scene = lit_quad(
                quad(Quat::IDENTITY, Some(Vec4::new(1.0, 0.0, 0.0, 1.0))),
                material.clone(),
                vec![map.clone()],
                -light_from,
            );
            let mapped = mean_red(&scene);
            let g = bump_shadowing(Vec3::Y, n, light_from);
            let expected = (ALBEDO * IRRADIANCE / std::f32::consts::PI * n.dot(light_from).max(0.0)) as f64 * g;
            assert!(expected > 0.01, "{expected}");
            assert!(
                (mapped - expected).abs() <= 1e-4 * expected,
                "{:?}, light from {light_from}: {mapped}, formula {expected}",
                material.kind
            );
        }
    }
}

/// The clear coat's own normal map bends the coat alone: a coat over a
/// black base without specular layer, its normal map tilting the coat's
/// normals by 30 degrees, renders like the quad tilted by 30 degrees with
/// a plain coat (within 2%: the points seen and their view directions
/// differ a little); with the coat's weight 0 the map changes no bit.
#[test]
fn a_coat_normal_map_tilts_the_coat() {
    let tilt = 30f32.to_radians();
    let c = [(tilt.sin() + 1.0) / 2.0, 0.5, (tilt.cos() + 1.0) / 2.0].map(|v| (v * 255.0).round() as u8);
    let map = texel("tilt", [c[0], c[1], c[2], 255]);
    let coat = |coat_normal_texture: Option<u32>, coat: f32| Material {
        kind: MaterialKind::Principled,
        base_color: Vec3::ZERO,
        roughness: 0.5,
        specular: 0.0,
        coat,
        coat_roughness: 0.5,
        coat_normal_texture,
        coat_normal_scale: 1.0,
        ..Default::default()
    };
    let tangent = Some(Vec4::new(1.0, 0.0, 0.0, 1.0));
    let turned = Quat::from_rotation_z(-tilt);
    for light_from in [Vec3::new(tilt.sin(), tilt.cos(), 0.0), Vec3::new(0.6, 0.7, 0.3)] {
        let light_from = light_from.normalize();
        let mapped =
            mean_red(&lit_quad(quad(Quat::IDENTITY, tangent), coat(Some(0), 1.0), vec![map.clone()], -light_from));
        let tilted = mean_red(&lit_quad(quad(turned, None), coat(None, 1.0), vec![], -light_from));
        let flat = mean_red(&lit_quad(quad(Quat::IDENTITY, tangent), coat(None, 1.0), vec![], -light_from));
        assert!(
            tilted > 0.0 && (mapped - tilted).abs() <= 0.02 * tilted,
            "light from {light_from}: {mapped}, {tilted}"
        );
        assert!(
            (mapped - flat).abs() > 0.1 * flat,
            "light from {light_from}: the map changes little: {mapped}, {flat}"
        );
    }
    let frame = |m: Material, textures: Vec<Texture>| {
        let scene = lit_quad(quad(Quat::IDENTITY, tangent), m, textures, -Vec3::Y);
        render_scene(&scene, &settings(16, 16, 1), &options("omp:2", 4, 16)).pixels
    };
    let uncoated = Material { base_color: Vec3::splat(0.4), ..coat(Some(0), 0.0) };
    let plain = Material { coat_normal_texture: None, ..uncoated.clone() };
    assert!(frame(uncoated, vec![map.clone()]) == frame(plain, vec![map]), "an absent coat's map changed bits");
}

/// The bitangent is cross(n, t) * w: the map's Y tilts the normal towards
/// -z for w = +1 and towards +z for w = -1. The generated tangents put the
/// map's +Y up the image (along -v, as Blender and Cycles read glTF's
/// maps): for this quad (v along +z) those of w = +1.
#[test]
fn the_tangent_sign_and_generated_tangents_orient_the_map() {
    let c = [128u8, 170, 235];
    let map = texel("towards the bitangent", [c[0], c[1], c[2], 255]);
    let light_from = Vec3::new(0.0, 1.0, 1.0).normalize();
    let render = |t: Option<Vec4>| {
        mean_red(&lit_quad(quad(Quat::IDENTITY, t), diffuse(Some(0)), vec![map.clone()], -light_from))
    };
    let (plus, minus, generated) =
        (render(Some(Vec4::new(1.0, 0.0, 0.0, 1.0))), render(Some(Vec4::new(1.0, 0.0, 0.0, -1.0))), render(None));
    let m = decoded(c);
    let lambert = |b: Vec3| {
        let n = (Vec3::X * m.x + b * m.y + Vec3::Y * m.z).normalize();
        let g = bump_shadowing(Vec3::Y, n, light_from);
        (ALBEDO * IRRADIANCE / std::f32::consts::PI * n.dot(light_from).max(0.0)) as f64 * g
    };
    assert!((plus - lambert(Vec3::NEG_Z)).abs() < 1e-4 * lambert(Vec3::NEG_Z), "w = +1: {plus}");
    assert!((minus - lambert(Vec3::Z)).abs() < 1e-4 * lambert(Vec3::Z), "w = -1: {minus}");
    assert!(minus > 1.5 * plus);
    assert_eq!(generated, plus, "MikkTSpace's tangent for v along +z");
}

/// A PBR scene (per-texel metallic and roughness, a normal map, generated
/// tangents, a wall of rough glass over a dielectric whose reflection the
/// specular tint colours, a sky for indirect light) keeps its bits on every
/// device and tile size.
#[test]
fn pbr_materials_render_the_same_bits_on_every_device() {
    let mut rough_metal = texel("metallic-roughness", [0, 0, 0, 255]);
    rough_metal.width = 2;
    rough_metal.height = 2;
    rough_metal.data = TextureData::Rgba8 {
        texels: vec![[0, 40, 255, 255], [0, 200, 0, 255], [0, 120, 128, 255], [0, 255, 255, 255]],
        srgb: false,
    };
    let bumps = Texture {
        name: "bumps".into(),
        width: 2,
        height: 2,
        data: TextureData::Rgba8 {
            texels: vec![[160, 128, 230, 255], [100, 150, 230, 255], [128, 128, 255, 255], [128, 90, 220, 255]],
            srgb: false,
        },
    };
    let material = Material {
        kind: MaterialKind::Principled,
        base_color: Vec3::new(0.9, 0.6, 0.3),
        metallic: 1.0,
        roughness: 0.8,
        metallic_roughness_texture: Some(0),
        normal_texture: Some(1),
        normal_scale: 0.7,
        ..Default::default()
    };
    let mut scene =
        lit_quad(quad(Quat::IDENTITY, None), material, vec![rough_metal, bumps], Vec3::new(0.3, -1.0, 0.2).normalize());
    // A second, tilted quad so that paths bounce between surfaces: partly
    // tinted glass.
    let mut wall = quad(Quat::from_rotation_x(1.2), None);
    wall.positions.iter_mut().for_each(|p| *p += Vec3::new(0.0, 0.0, -2.0));
    let glass = scene.materials.len();
    wall.material = glass as u32;
    scene.materials.push(Material {
        kind: MaterialKind::Principled,
        base_color: Vec3::new(0.8, 0.9, 1.0),
        roughness: 0.3,
        transmission: 0.6,
        ior: 1.8,
        specular_tint: Vec3::new(1.0, 0.3, 0.1),
        ..Default::default()
    });
    scene.meshes.push(wall);
    scene.environment = Environment::Color(Vec3::new(0.4, 0.5, 0.6));
    let s = settings(32, 24, 4);
    let reference = render_scene(&scene, &s, &options("cpu:1", 8, 16));
    assert!(reference.to_rgba().iter().any(|p| p[0] > 0.0));
    // The tinted glass is in the image: white, it renders other pixels.
    let mut white = scene.clone();
    white.materials[glass].specular_tint = Vec3::ONE;
    assert!(render_scene(&white, &s, &options("cpu:1", 8, 16)).pixels != reference.pixels);
    for device in ["omp:2", "mic", "omp:1+mic"] {
        for tile in [8, 32] {
            let mut opts = options(device, 8, tile);
            opts.coprocessor.threads = Some(2);
            let film = render_scene(&scene, &s, &opts);
            let differing = film.pixels.iter().zip(&reference.pixels).filter(|(a, b)| a != b).count();
            assert_eq!(differing, 0, "{device} tile {tile}: {differing} pixels differ");
        }
    }
}
