//! `export`: a built-in scene written as glTF binary plus its scene file
//! renders, once imported, bit for bit as the built-in scene does.

mod common;

use common::{options, render_scene, settings};
use phitrace::export::{export, ExportOptions};
use phitrace::scene::Scene;
use phitrace::scene_file;

fn round_trip(name: &str, detail: f32) -> (Scene, Scene, tempfile::TempDir) {
    let builtin = phitrace::builtin::builtin(name, detail).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join(format!("{name}.glb"));
    let opts = ExportOptions { resolution: Some((32, 24)), source: Some(format!("builtin:{name}")) };
    let report = export(&builtin, &glb, &opts).expect("export succeeds");
    assert!(report.notes.is_empty(), "{:?}", report.notes);
    let toml = dir.path().join(format!("{name}.toml"));
    assert!(report.files.contains(&glb) && report.files.contains(&toml), "{:?}", report.files);
    let spec = scene_file::read(&toml).expect("the scene file parses");
    assert_eq!(spec.render.resolution, Some((32, 24)));
    let loaded = scene_file::load(&spec).expect("the exported scene imports");
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    (builtin, loaded.scene, dir)
}

fn assert_same_render(name: &str, a: &Scene, b: &Scene) {
    let s = settings(32, 24, 4);
    let opts = options("cpu:2", 4, 16);
    let fa = render_scene(a, &s, &opts);
    let fb = render_scene(b, &s, &opts);
    assert_eq!(fa.pixels.len(), fb.pixels.len());
    let differ = fa.pixels.iter().zip(&fb.pixels).filter(|(x, y)| x != y).count();
    assert_eq!(differ, 0, "{name}: {differ} of {} pixels differ", fa.pixels.len());
    // Not trivially black.
    assert!(fa.to_rgba().iter().any(|p| p[0] > 0.0), "{name} renders black");
}

#[test]
fn exported_cornell_renders_bit_identically() {
    let (builtin, imported, dir) = round_trip("cornell", 0.003);
    assert_eq!(builtin.triangle_count(), imported.triangle_count());
    assert!(!dir.path().join("cornell-env.exr").exists(), "a constant environment needs no map");
    assert_same_render("cornell", &builtin, &imported);
}

#[test]
fn exported_tatra_renders_bit_identically() {
    let (builtin, imported, dir) = round_trip("tatra", 0.003);
    assert_eq!(builtin.triangle_count(), imported.triangle_count());
    assert!(dir.path().join("tatra-env.exr").exists());
    assert_same_render("tatra", &builtin, &imported);
}

#[test]
fn exported_glb_imports_on_its_own() {
    // Without the scene file: geometry, materials and the camera from the glb.
    let builtin = phitrace::builtin::builtin("cornell", 1.0).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("box.glb");
    export(&builtin, &glb, &ExportOptions::default()).unwrap();
    let (scene, report) = phitrace::import::load(&glb, &Default::default()).unwrap();
    assert!(!report.default_camera);
    assert_eq!(report.camera_aspect_ratio, Some(1.0));
    assert_eq!(scene.triangle_count(), builtin.triangle_count());
    assert!((scene.camera.position - builtin.camera.position).length() < 1e-5);
    assert!((scene.camera.vfov_deg - builtin.camera.vfov_deg).abs() < 1e-3);
    let light = scene.materials.iter().find(|m| m.name == "light").unwrap();
    assert_eq!(light.emission, builtin.materials[3].emission);
    assert!(report.ignored.is_empty(), "{:?}", report.ignored);
}

#[test]
fn punctual_lights_round_trip_through_the_glb() {
    use glam::Vec3;
    use phitrace::scene::{Light, LightKind};
    let mut scene = phitrace::builtin::builtin("plane", 1.0).unwrap();
    scene.lights = vec![
        Light {
            name: "spot".into(),
            kind: LightKind::Spot { inner_cone_angle: 0.25, outer_cone_angle: 0.5 },
            color: Vec3::new(1.0, 0.5, 0.25),
            intensity: 30.0,
            position: Vec3::new(1.0, 3.0, -2.0),
            direction: Vec3::new(0.0, -1.0, 0.0),
        },
        Light {
            name: "sun".into(),
            kind: LightKind::Directional,
            color: Vec3::ONE,
            intensity: 2.0,
            position: Vec3::ZERO,
            direction: Vec3::new(0.6, -0.8, 0.0),
        },
    ];
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("lit.glb");
    export(&scene, &glb, &ExportOptions::default()).unwrap();
    let (back, _) = phitrace::import::load(&glb, &Default::default()).unwrap();
    assert_eq!(back.lights.len(), 2);
    for (a, b) in scene.lights.iter().zip(&back.lights) {
        assert_eq!(
            (&a.name, a.kind, a.color, a.intensity, a.position),
            (&b.name, b.kind, b.color, b.intensity, b.position)
        );
        assert!((a.direction.normalize() - b.direction).length() < 1e-6, "{} vs {}", a.direction, b.direction);
    }
}

/// Alpha modes, absorption, the layers' factors and textures, each slot's
/// coordinate set, transform and sampler, the second coordinate set and vertex colours go through the glb and back:
/// the same values (the transform within rounding) and, without the
/// transform, the same image bits.
#[test]
fn alpha_texture_lookups_and_vertex_colours_round_trip() {
    use glam::{Vec2, Vec4};
    use phitrace::scene::{Alpha, Texture, TextureData, TextureMap, Wrap};
    let mut scene = phitrace::builtin::builtin("plane", 1.0).unwrap();
    let texels = (0..16u8).map(|i| [16 * i, 200, 255 - 16 * i, if i % 3 == 0 { 40 } else { 255 }]).collect();
    scene.textures.push(Texture {
        name: "cutout".into(),
        width: 4,
        height: 4,
        data: TextureData::Rgba8 { texels, srgb: true },
    });
    let bumps = (0..4u8).map(|i| [100 + 20 * i, 140 - 10 * i, 240, 255]).collect();
    scene.textures.push(Texture {
        name: "bumps".into(),
        width: 2,
        height: 2,
        data: TextureData::Rgba8 { texels: bumps, srgb: false },
    });
    let m = &mut scene.materials[0];
    m.kind = phitrace::scene::MaterialKind::Principled;
    m.base_color_texture = Some(0);
    m.alpha = Alpha::Mask { cutoff: 0.375 };
    m.absorption = glam::Vec3::new(0.5, 2.0, 0.0);
    (m.coat, m.coat_roughness, m.specular, m.specular_tint) = (0.75, 0.125, 0.5, glam::Vec3::new(1.0, 0.5, 0.25));
    (m.sheen_color, m.sheen_roughness, m.sheen_color_texture) = (glam::Vec3::new(0.5, 0.25, 1.0), 0.375, Some(0));
    m.maps.sheen_color = TextureMap { set: 1, ..Default::default() };
    (m.transmission, m.ior) = (0.25, 1.375);
    (m.coat_normal_texture, m.coat_normal_scale) = (Some(1), 0.625);
    m.alpha_factor = 0.75;
    m.maps.base_color = TextureMap { set: 1, wrap: [Wrap::Mirror, Wrap::Clamp], nearest: true, ..Default::default() };
    let plane = &mut scene.meshes[0];
    plane.uvs = Some(vec![Vec2::ZERO, Vec2::X, Vec2::ONE, Vec2::Y]);
    plane.uvs1 = Some(vec![Vec2::new(-1.0, 0.5), Vec2::new(3.0, 0.25), Vec2::new(2.0, 1.5), Vec2::new(0.0, -2.0)]);
    plane.colors = Some(vec![Vec4::new(1.0, 0.5, 0.25, 1.0), Vec4::ONE, Vec4::new(0.5, 0.5, 1.0, 0.5), Vec4::ONE]);
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("cutout.glb");
    let back = |scene: &Scene| {
        export(scene, &glb, &ExportOptions::default()).unwrap();
        let (mut back, report) = phitrace::import::load(&glb, &Default::default()).unwrap();
        // All of it is read back and rendered.
        assert!(report.ignored.is_empty(), "{:?}", report.ignored);
        back.camera = scene.camera;
        back.environment = scene.environment.clone();
        back
    };
    let imported = back(&scene);
    let (a, b) = (&scene.materials[0], &imported.materials[0]);
    assert_eq!((a.alpha, a.alpha_factor, a.maps), (b.alpha, b.alpha_factor, b.maps));
    assert!((a.absorption - b.absorption).abs().max_element() < 1e-6, "{} {}", a.absorption, b.absorption);
    assert_eq!(
        (a.coat, a.coat_roughness, a.specular, a.specular_tint),
        (b.coat, b.coat_roughness, b.specular, b.specular_tint)
    );
    assert_eq!(
        (a.sheen_color, a.sheen_roughness, a.sheen_color_texture),
        (b.sheen_color, b.sheen_roughness, b.sheen_color_texture)
    );
    assert_eq!((a.kind, a.transmission, a.ior), (b.kind, b.transmission, b.ior));
    assert_eq!(b.coat_normal_scale, 0.625);
    assert!(b.coat_normal_texture.is_some());
    let (a, b) = (&scene.meshes[0], &imported.meshes[0]);
    assert_eq!((&a.uvs1, &a.colors), (&b.uvs1, &b.colors));
    let s = settings(24, 16, 3);
    let opts = options("cpu:2", 4, 16);
    let (fa, fb) = (render_scene(&scene, &s, &opts), render_scene(&imported, &s, &opts));
    assert!(fa.pixels == fb.pixels, "the imported scene renders other bits");
    // A transform comes back as offset, rotation and scale.
    let t = [0.5f32.cos() * 2.0, 0.5f32.sin() * 0.5, 0.25, -(0.5f32.sin()) * 2.0, 0.5f32.cos() * 0.5, -0.5];
    scene.materials[0].maps.base_color.transform = Some(t);
    let got = back(&scene).materials[0].maps.base_color.transform.expect("a transform");
    assert!(got.iter().zip(t).all(|(g, w)| (g - w).abs() < 1e-6), "{got:?} against {t:?}");
}
