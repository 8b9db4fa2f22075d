//! Surfaces that are partly there (glTF alpha `MASK` and `BLEND`), texture
//! lookups (a second coordinate set, KHR_texture_transform, samplers) and
//! vertex colours: what the importer reads, and what renders, for paths and
//! for shadow rays, on every device.

mod common;

use common::gltf::{png_rgba, Buf};
use common::{options, render_scene, settings};
use glam::{Vec2, Vec3, Vec4};
use phitrace::scene::{
    Alpha, Camera, Environment, Material, MaterialKind, Mesh, Scene, Texture, TextureData, TextureMap, Wrap,
};

const ALBEDO: f32 = 0.5;
const IRRADIANCE: f32 = 2.0;

/// A square of side `2 s` at height `y` facing +y, u along +x and v along
/// +z over [0, 1] (u = 0.5 on the plane x = 0).
fn square(y: f32, s: f32, material: u32) -> Mesh {
    let corners = [Vec3::new(-s, y, -s), Vec3::new(-s, y, s), Vec3::new(s, y, s), Vec3::new(s, y, -s)];
    Mesh {
        name: format!("square at {y}"),
        positions: corners.to_vec(),
        normals: Some(vec![Vec3::Y; 4]),
        uvs: Some(corners.iter().map(|p| Vec2::new((p.x + s) / (2.0 * s), (p.z + s) / (2.0 * s))).collect()),
        indices: vec![[0, 1, 2], [0, 2, 3]],
        material,
        ..Default::default()
    }
}

/// A texture of `w` x `h` linear texels.
fn texture(name: &str, w: u32, h: u32, texels: Vec<[u8; 4]>) -> Texture {
    Texture { name: name.into(), width: w, height: h, data: TextureData::Rgba8 { texels, srgb: false } }
}

/// A black surface that is partly there, as `alpha` says, with alpha
/// factor `factor` and a base colour texture `texture`.
fn partial(alpha: Alpha, factor: f32, texture: Option<u32>) -> Material {
    Material {
        name: "partial".into(),
        base_color: Vec3::ZERO,
        alpha,
        alpha_factor: factor,
        base_color_texture: texture,
        maps: phitrace::scene::TextureMaps {
            base_color: TextureMap { nearest: true, ..Default::default() },
            ..Default::default()
        },
        ..Default::default()
    }
}

/// Looking straight down at the origin from height `h`, +x to the right.
fn camera_above(h: f32) -> Camera {
    Camera { up: Vec3::NEG_Z, ..Camera::pinhole(Vec3::new(0.0, h, 0.0), Vec3::ZERO, 40.0) }
}

/// A black surface over a white sky, seen from above: the image is the sky
/// where the surface is not there.
fn over_the_sky(material: Material, textures: Vec<Texture>) -> Scene {
    Scene {
        name: "over the sky".into(),
        meshes: vec![square(0.0, 10.0, 0)],
        materials: vec![material],
        textures,
        camera: camera_above(2.0),
        environment: Environment::Color(Vec3::ONE),
        lights: vec![],
    }
}

/// A diffuse ground lit from straight above by a directional light, seen
/// from below a black occluder (material 1) at height 1 that shades it.
fn shaded_ground(occluder: Material, textures: Vec<Texture>) -> Scene {
    Scene {
        name: "shaded ground".into(),
        meshes: vec![square(0.0, 10.0, 0), square(1.0, 10.0, 1)],
        materials: vec![Material { base_color: Vec3::splat(ALBEDO), ..Default::default() }, occluder],
        textures,
        camera: camera_above(0.5),
        environment: Environment::Color(Vec3::ZERO),
        lights: vec![common::sun(IRRADIANCE, Vec3::NEG_Y)],
    }
}

/// The red channel of every pixel, rows from the top.
fn red(scene: &Scene, size: u32, bounces: u32, samples: u32) -> Vec<f32> {
    let film = render_scene(scene, &settings(size, size, bounces), &options("omp:2", samples, 16));
    film.to_rgba().iter().map(|p| p[0]).collect()
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64
}

/// A masked surface is all there at or above its cutoff and not at all
/// below it, for camera rays (with and without bounces left) and for
/// shadow rays: the images are exact.
#[test]
fn a_mask_is_all_or_nothing_at_its_cutoff() {
    let lit = ALBEDO * IRRADIANCE / std::f32::consts::PI;
    for (cutoff, there) in [(0.3, true), (0.5, false), (0.4, true)] {
        let m = partial(Alpha::Mask { cutoff }, 0.4, None);
        for bounces in [0, 2] {
            let sky = red(&over_the_sky(m.clone(), vec![]), 8, bounces, 4);
            let want = if there { 0.0 } else { 1.0 };
            assert!(sky.iter().all(|&v| v == want), "cutoff {cutoff}, {bounces} bounces: {sky:?}");
        }
        let ground = red(&shaded_ground(m, vec![]), 8, 1, 4);
        let want = if there { 0.0 } else { lit };
        assert!(ground.iter().all(|&v| (v - want).abs() <= 1e-6 * lit), "cutoff {cutoff}: {ground:?}");
    }
}

/// A texture whose left half has alpha 0 and right half alpha 1, masked:
/// exactly the left half of the sky shows through and exactly the left
/// half of the ground is lit (the two columns at the boundary aside).
#[test]
fn a_masked_texture_lets_through_exactly_its_clear_part() {
    let halves = texture("halves", 2, 1, vec![[0, 0, 0, 0], [0, 0, 0, 255]]);
    let m = partial(Alpha::Mask { cutoff: 0.5 }, 1.0, Some(0));
    let n = 16usize;
    let lit = ALBEDO * IRRADIANCE / std::f32::consts::PI;
    let sky = red(&over_the_sky(m.clone(), vec![halves.clone()]), n as u32, 2, 4);
    let ground = red(&shaded_ground(m, vec![halves]), n as u32, 1, 4);
    for (image, clear) in [(&sky, 1.0), (&ground, lit)] {
        for (i, &v) in image.iter().enumerate() {
            let x = i % n;
            let want = if x < n / 2 { clear } else { 0.0 };
            if x + 1 != n / 2 && x != n / 2 {
                assert!((v - want).abs() <= 1e-6, "pixel ({x}, {}): {v}, expected {want}", i / n);
            }
        }
        let clear_part = mean(image) / clear as f64;
        assert!((clear_part - 0.5).abs() < 1.0 / n as f64, "{clear_part} of the light passes");
    }
}

/// A blended surface of coverage a is there for a fraction a of the paths
/// (the sky's mean is 1 - a within its statistical error) and lets 1 - a
/// of a shadow ray's light through (exactly); the vertex colour's alpha
/// multiplies the coverage.
#[test]
fn a_blend_lets_through_one_minus_its_coverage() {
    let lit = ALBEDO * IRRADIANCE / std::f32::consts::PI;
    for (factor, vertex_alpha) in [(0.3f32, 1.0f32), (0.6, 0.5)] {
        let a = factor * vertex_alpha;
        let m = partial(Alpha::Blend, factor, None);
        let mut sky = over_the_sky(m.clone(), vec![]);
        sky.meshes[0].colors = Some(vec![Vec4::new(1.0, 1.0, 1.0, vertex_alpha); 4]);
        for bounces in [0, 2] {
            let (size, samples) = (32, 16);
            let image = red(&sky, size, bounces, samples);
            // Each sample is 0 or 1: a Bernoulli variable of mean 1 - a.
            let sigma = ((a * (1.0 - a)) as f64 / (size * size * samples) as f64).sqrt();
            let m = mean(&image);
            assert!((m - (1.0 - a) as f64).abs() < 5.0 * sigma, "coverage {a}, {bounces} bounces: mean {m}");
        }
        let mut ground = shaded_ground(m, vec![]);
        ground.meshes[1].colors = Some(vec![Vec4::new(1.0, 1.0, 1.0, vertex_alpha); 4]);
        ground.meshes[0].colors = Some(vec![Vec4::ONE; 4]);
        let image = red(&ground, 8, 1, 4);
        let want = lit * (1.0 - a);
        assert!(image.iter().all(|&v| (v - want).abs() <= 1e-5 * lit), "coverage {a}: {image:?}, expected {want}");
    }
    // More surfaces than the transparent bounces allow block the light.
    let mut stack = shaded_ground(partial(Alpha::Blend, 0.0, None), vec![]);
    for k in 1..4 {
        stack.meshes.push(square(1.0 + 0.1 * k as f32, 10.0, 1));
    }
    let through = |limit: u32| {
        let s = phitrace::build::KernelSettings { max_transparent_bounces: limit, ..settings(4, 4, 1) };
        let film = render_scene(&stack, &s, &options("cpu:1", 2, 16));
        film.to_rgba()[0][0]
    };
    assert!((through(8) - lit).abs() <= 1e-5 * lit, "four clear surfaces pass: {}", through(8));
    assert_eq!(through(3), 0.0, "four surfaces and three transparent bounces");
}

/// The vertex colour multiplies the base colour (and the lit ground's
/// radiance) channel by channel.
#[test]
fn vertex_colours_multiply_the_base_colour() {
    let mut scene = shaded_ground(partial(Alpha::Blend, 0.0, None), vec![]);
    let c = Vec4::new(0.5, 0.25, 1.0, 1.0);
    scene.meshes[0].colors = Some(vec![c; 4]);
    let film = render_scene(&scene, &settings(8, 8, 1), &options("cpu:2", 4, 16));
    let lit = ALBEDO * IRRADIANCE / std::f32::consts::PI;
    for p in film.to_rgba() {
        for k in 0..3 {
            assert!((p[k] - lit * c[k]).abs() <= 1e-5 * lit, "channel {k}: {}, expected {}", p[k], lit * c[k]);
        }
    }
}

/// A pattern on the ground, for the coordinate-set and transform tests.
fn patterned_ground(map: TextureMap) -> Scene {
    let texels = (0..16u8).map(|i| [16 * i, 255 - 16 * i, (37 * u16::from(i) % 255) as u8, 255]).collect();
    let mut scene = shaded_ground(partial(Alpha::Blend, 0.0, None), vec![texture("pattern", 4, 4, texels)]);
    scene.materials[0].base_color = Vec3::ONE;
    scene.materials[0].base_color_texture = Some(0);
    scene.materials[0].maps.base_color = map;
    scene.camera = Camera { up: Vec3::NEG_Z, ..Camera::pinhole(Vec3::new(0.2, 3.0, 0.1), Vec3::ZERO, 60.0) };
    scene.meshes.truncate(1);
    scene
}

fn film_bits(scene: &Scene, device: &str, tile: u32) -> Vec<[u64; 4]> {
    let mut opts = options(device, 4, tile);
    opts.coprocessor.threads = Some(2);
    render_scene(scene, &settings(24, 16, 2), &opts).pixels.iter().map(|p| bytemuck::cast(*p)).collect()
}

/// A texture read through coordinate set 1 renders the bits it renders
/// through set 0 with the same coordinates; a transform that halves
/// coordinates twice as large renders the same bits too (both exact in
/// floating point); a transform that shifts them does not.
#[test]
fn coordinate_sets_and_transforms_pick_the_texels() {
    let plain = patterned_ground(TextureMap::default());
    let reference = film_bits(&plain, "cpu:2", 16);
    let mut set1 = patterned_ground(TextureMap { set: 1, ..Default::default() });
    let ground = &mut set1.meshes[0];
    ground.uvs1 = ground.uvs.clone();
    ground.uvs = Some(vec![Vec2::new(0.9, 0.1); 4]);
    assert_eq!(film_bits(&set1, "cpu:2", 16), reference, "set 1");
    let half = [0.5, 0.0, 0.0, 0.0, 0.5, 0.0];
    let mut scaled = patterned_ground(TextureMap { transform: Some(half), ..Default::default() });
    for uv in scaled.meshes[0].uvs.as_mut().unwrap() {
        *uv *= 2.0;
    }
    assert_eq!(film_bits(&scaled, "cpu:2", 16), reference, "scaled coordinates, halved by the transform");
    let shifted =
        patterned_ground(TextureMap { transform: Some([1.0, 0.0, 0.25, 0.0, 1.0, 0.0]), ..Default::default() });
    assert_ne!(film_bits(&shifted, "cpu:2", 16), reference, "a shift moves the pattern");
}

/// Every feature of this file in one scene, with a coated (its coat's own
/// normal map), sheened, partly transmissive principled surface under a weaker, tinted specular layer
/// and a pane of rough glass:
/// the same bits on every device and tile size.
#[test]
fn alpha_and_texture_lookups_render_the_same_bits_on_every_device() {
    let cutout =
        texture("cutout", 3, 3, (0..9u8).map(|i| [200, 30 * i, 90, if i % 2 == 0 { 255 } else { 40 }]).collect());
    let mut scene = patterned_ground(TextureMap {
        set: 1,
        transform: Some([1.5, 0.3, 0.1, -0.2, 0.8, 0.05]),
        wrap: [Wrap::Mirror, Wrap::Clamp],
        nearest: false,
    });
    scene.textures.push(cutout);
    let ground = &mut scene.meshes[0];
    ground.uvs1 = Some(vec![Vec2::new(-0.5, 0.0), Vec2::new(0.2, 1.4), Vec2::new(1.3, 1.1), Vec2::new(1.0, -0.3)]);
    ground.colors = Some(vec![
        Vec4::new(1.0, 0.5, 0.5, 1.0),
        Vec4::ONE,
        Vec4::new(0.2, 0.9, 0.4, 0.5),
        Vec4::new(0.6, 0.6, 1.0, 0.8),
    ]);
    scene.materials[0].alpha = Alpha::Blend;
    scene.materials[0].alpha_factor = 0.9;
    let leaves = Material {
        base_color: Vec3::new(0.3, 0.7, 0.2),
        base_color_texture: Some(1),
        alpha: Alpha::Mask { cutoff: 0.5 },
        maps: phitrace::scene::TextureMaps {
            base_color: TextureMap { wrap: [Wrap::Repeat, Wrap::Mirror], nearest: true, ..Default::default() },
            ..Default::default()
        },
        ..Default::default()
    };
    scene.materials.push(leaves);
    let mut canopy = square(1.0, 10.0, 1);
    canopy.uvs = Some(canopy.uvs.unwrap().iter().map(|uv| *uv * 7.0).collect());
    scene.meshes.push(canopy);
    scene.materials.push(Material {
        kind: MaterialKind::Principled,
        base_color: Vec3::new(0.6, 0.2, 0.1),
        metallic: 0.3,
        roughness: 0.6,
        specular: 0.5,
        specular_tint: Vec3::new(1.0, 0.7, 0.4),
        coat: 0.8,
        coat_roughness: 0.1,
        sheen_color: Vec3::new(0.9, 0.6, 0.8),
        sheen_roughness: 0.4,
        transmission: 0.5,
        coat_normal_texture: Some(1),
        coat_normal_scale: 0.7,
        ..Default::default()
    });
    scene.meshes.push(square(-0.5, 10.0, 2));
    scene.materials.push(Material {
        kind: MaterialKind::Dielectric,
        base_color: Vec3::new(0.9, 0.95, 1.0),
        roughness: 0.4,
        rough_transmission: true,
        ..Default::default()
    });
    scene.meshes.push(square(0.6, 0.8, 3));
    scene.camera = Camera::pinhole(Vec3::new(0.5, 2.0, 2.5), Vec3::new(0.0, 0.5, 0.0), 60.0);
    scene.environment = Environment::Color(Vec3::new(0.4, 0.5, 0.7));
    let reference = film_bits(&scene, "cpu:1", 16);
    let values: Vec<f64> = reference.iter().map(|p| p[0] as f64).collect();
    assert!(values.iter().any(|&v| v > 0.0), "not black");
    for device in ["omp:2", "mic", "omp:1+mic"] {
        for tile in [8, 32] {
            let differing = film_bits(&scene, device, tile).iter().zip(&reference).filter(|(a, b)| a != b).count();
            assert_eq!(differing, 0, "{device} tile {tile}: {differing} pixels differ");
        }
    }
}

/// The importer reads alpha modes, cutoffs and factors, both coordinate
/// sets, COLOR_0 (normalized bytes), KHR_texture_transform (with its
/// texCoord, on the normal map too), samplers, KHR_materials_volume,
/// _clearcoat, _specular, _sheen and _transmission as Blender's importer does; a COLOR_0 of integers that are not normalized
/// is refused.
#[test]
fn gltf_alpha_coordinates_colours_and_samplers_are_imported() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("t.png"), png_rgba(2, 2, &[[255, 255, 255, 0]; 4])).unwrap();
    let build = |name: &str, color_type: &str| {
        let mut b = Buf::default();
        let quad = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
        b.vec3(&quad);
        b.vec3(&[[0.0, 0.0, 1.0]; 4]);
        b.vec2(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
        b.vec2(&[[0.5, 0.5], [0.25, 0.5], [0.25, 0.75], [0.5, 0.75]]);
        b.indices(&[0, 1, 2, 0, 2, 3]);
        let v = b.view(&[255, 0, 51, 255, 0, 255, 0, 102, 0, 0, 255, 0, 255, 255, 255, 255]);
        b.accessors.push(format!(r#"{{"bufferView":{v},"componentType":5121,{color_type}"count":4,"type":"VEC4"}}"#));
        let rest = r#""meshes":[{"primitives":[
                {"attributes":{"POSITION":0,"NORMAL":1,"TEXCOORD_0":2,"TEXCOORD_1":3,"COLOR_0":5},"indices":4,"material":0},
                {"attributes":{"POSITION":0,"NORMAL":1,"TEXCOORD_0":2},"indices":4,"material":1},
                {"attributes":{"POSITION":0,"NORMAL":1},"indices":4,"material":2},
                {"attributes":{"POSITION":0,"NORMAL":1,"TEXCOORD_0":2},"indices":4,"material":3}]}],
            "materials":[
                {"name":"leaf","alphaMode":"MASK","alphaCutoff":0.3,
                 "extensions":{"KHR_materials_clearcoat":{"clearcoatFactor":0.7,"clearcoatTexture":{"index":0},
                        "clearcoatRoughnessTexture":{"index":1,"texCoord":1},"clearcoatNormalTexture":{"index":0,"scale":0.5}},
                    "KHR_materials_specular":{"specularFactor":0.5,"specularColorFactor":[1,0.5,0.25],
                        "specularTexture":{"index":0},"specularColorTexture":{"index":1}},
                    "KHR_materials_sheen":{"sheenColorFactor":[0.5,0.25,1],"sheenRoughnessFactor":0.75,
                        "sheenColorTexture":{"index":0},"sheenRoughnessTexture":{"index":1,"texCoord":1}}},
                 "pbrMetallicRoughness":{"baseColorFactor":[1,1,1,0.8],"baseColorTexture":{"index":0,
                    "extensions":{"KHR_texture_transform":{"offset":[0.5,0.25],"rotation":0.3,"scale":[2,3],"texCoord":1}}}},
                 "normalTexture":{"index":1,"texCoord":1,
                    "extensions":{"KHR_texture_transform":{"scale":[4,4]}}}},
                {"name":"glass","alphaMode":"BLEND","pbrMetallicRoughness":{"baseColorFactor":[1,1,1,0.25]},
                 "extensions":{"KHR_materials_volume":{"thicknessFactor":1,"attenuationDistance":0.5,"attenuationColor":[0.5,1,0.25]}}},
                {"name":"frost","pbrMetallicRoughness":{"metallicFactor":0,"roughnessFactor":0.4},
                 "extensions":{"KHR_materials_transmission":{"transmissionFactor":1}}},
                {"name":"haze","pbrMetallicRoughness":{"metallicFactor":0.2,"roughnessFactor":0.3},
                 "extensions":{"KHR_materials_transmission":{"transmissionFactor":0.6,"transmissionTexture":{"index":0}},
                    "KHR_materials_ior":{"ior":1.4}}}],
            "samplers":[{"wrapS":33071,"wrapT":33648,"magFilter":9728,"minFilter":9984},{"minFilter":9987}],
            "textures":[{"source":0,"sampler":0},{"source":0,"sampler":1}],"images":[{"uri":"t.png"}],
            "extensionsUsed":["KHR_texture_transform","KHR_materials_volume","KHR_materials_clearcoat","KHR_materials_specular","KHR_materials_sheen","KHR_materials_transmission","KHR_materials_ior"],
            "nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]"#;
        b.write(dir.path(), name, rest)
    };
    let (scene, report) = phitrace::import::load(&build("ok", r#""normalized":true,"#), &Default::default())
        .unwrap_or_else(|e| panic!("{e}"));
    let leaf = &scene.materials[0];
    assert_eq!(leaf.alpha, Alpha::Mask { cutoff: 0.3 });
    assert_eq!(leaf.alpha_factor, 0.8);
    // Blender's defaults: the coat's roughness 0.03 where the file gives none
    // (0 where a roughness texture is given without a factor, as glTF's default.)
    assert_eq!((leaf.coat, leaf.coat_roughness, leaf.specular), (0.7, 0.0, 0.5));
    assert_eq!(leaf.specular_tint, Vec3::new(1.0, 0.5, 0.25));
    // The layers' textures: data linear, the tint sRGB, each with its lookup.
    let srgb = |t: Option<u32>| match &scene.textures[t.expect("a texture") as usize].data {
        TextureData::Rgba8 { srgb, .. } => *srgb,
        _ => panic!("8-bit"),
    };
    assert!(!srgb(leaf.coat_texture) && !srgb(leaf.coat_roughness_texture) && !srgb(leaf.specular_texture));
    assert!(srgb(leaf.specular_tint_texture));
    assert_eq!((leaf.maps.coat_roughness.set, leaf.maps.coat.set), (1, 0));
    assert!(!srgb(leaf.coat_normal_texture) && leaf.coat_normal_scale == 0.5);
    // The sheen: the colour and its texture (sRGB), the roughness and its texture (linear, A).
    assert_eq!((leaf.sheen_color, leaf.sheen_roughness), (Vec3::new(0.5, 0.25, 1.0), 0.75));
    assert!(srgb(leaf.sheen_color_texture) && !srgb(leaf.sheen_roughness_texture));
    assert_eq!((leaf.maps.sheen_color.set, leaf.maps.sheen_roughness.set), (0, 1));
    let map = leaf.maps.base_color;
    assert_eq!((map.set, map.wrap, map.nearest), (1, [Wrap::Clamp, Wrap::Mirror], true));
    let (s, c) = 0.3f32.sin_cos();
    let t = map.transform.expect("a transform");
    let want = [c * 2.0, s * 3.0, 0.5, -s * 2.0, c * 3.0, 0.25];
    assert!(t.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6), "{t:?} against {want:?}");
    let normal = leaf.maps.normal;
    assert_eq!(normal.transform, Some([4.0, 0.0, 0.0, 0.0, 4.0, 0.0]));
    assert_eq!((normal.set, normal.wrap, normal.nearest), (1, [Wrap::Repeat; 2], false));
    assert_eq!(scene.materials[1].alpha, Alpha::Blend);
    assert_eq!(scene.materials[1].alpha_factor, 0.25);
    // Blender's Volume Absorption: (1 - colour) / distance.
    assert_eq!(scene.materials[1].absorption, Vec3::new(1.0, 0.0, 1.5));
    assert_eq!(leaf.absorption, Vec3::ZERO);
    // Glass with a roughness is rough glass.
    let frost = &scene.materials[2];
    assert_eq!((frost.kind, frost.rough_transmission, frost.roughness), (MaterialKind::Dielectric, true, 0.4));
    // Partial or textured transmission is the principled surface, partly glass.
    let haze = &scene.materials[3];
    assert_eq!((haze.kind, haze.transmission, haze.metallic, haze.ior), (MaterialKind::Principled, 0.6, 0.2, 1.4));
    assert!(!srgb(haze.transmission_texture));
    assert!(report.ignored.iter().all(|l| !l.contains("transmission")), "{:?}", report.ignored);
    let mesh = &scene.meshes[0];
    assert_eq!(mesh.uvs1.as_ref().unwrap()[1], Vec2::new(0.25, 0.5));
    let colors = mesh.colors.as_ref().expect("COLOR_0 read");
    assert_eq!(colors[0], Vec4::new(1.0, 0.0, 51.0 / 255.0, 1.0));
    assert_eq!(colors[1], Vec4::new(0.0, 1.0, 0.0, 0.4));
    assert!(scene.meshes[1].colors.is_none() && scene.meshes[1].uvs1.is_none());
    assert!(report.ignored.iter().all(|l| !l.contains("alpha") && !l.contains("TEXCOORD")), "{:?}", report.ignored);
    assert!(report.imported.iter().any(|l| l.contains("alpha mask (cutoff 0.3)")), "{:?}", report.imported);
    // Built and decoded: the arena has the second set and the colours.
    let session = phitrace::session::Session::new(&scene, &settings(8, 8, 2)).expect("builds");
    let kg = session.view();
    assert_eq!((kg.uvs1.len(), kg.colors.len()), (kg.normals.len(), kg.normals.len()));
    let Err(e) = phitrace::import::load(&build("integers", ""), &Default::default()) else {
        panic!("a COLOR_0 of plain integers imported");
    };
    let e = e.to_string();
    assert!(e.contains("COLOR_0") && e.contains("normalized"), "{e}");
    // A clear-coat extension that is not what glTF says is an error naming it.
    let text = std::fs::read_to_string(dir.path().join("ok.gltf")).unwrap();
    let bad = text.replacen(r#""clearcoatFactor":0.7"#, r#""clearcoatFactor":"thick""#, 1);
    std::fs::write(dir.path().join("bad.gltf"), bad).unwrap();
    std::fs::copy(dir.path().join("ok.bin"), dir.path().join("bad.bin")).unwrap();
    let bad = std::fs::read_to_string(dir.path().join("bad.gltf")).unwrap().replace("ok.bin", "bad.bin");
    std::fs::write(dir.path().join("bad.gltf"), bad).unwrap();
    let Err(e) = phitrace::import::load(&dir.path().join("bad.gltf"), &Default::default()) else {
        panic!("a malformed clear coat imported");
    };
    let e = e.to_string();
    assert!(e.contains("KHR_materials_clearcoat") && e.contains("leaf"), "{e}");
    // So is a sheen extension.
    let bad = text
        .replacen(r#""sheenRoughnessFactor":0.75"#, r#""sheenRoughnessFactor":[1]"#, 1)
        .replace("ok.bin", "bad.bin");
    std::fs::write(dir.path().join("bad.gltf"), bad).unwrap();
    let Err(e) = phitrace::import::load(&dir.path().join("bad.gltf"), &Default::default()) else {
        panic!("a malformed sheen imported");
    };
    let e = e.to_string();
    assert!(e.contains("KHR_materials_sheen") && e.contains("leaf"), "{e}");
}

/// A transmissive principled surface is glass on `transmission x (1 -
/// metallic)` of its hits (x the texture's R): a quad of IOR 1 (its glass
/// lets the sky below through unbent, tinted by the square root of the
/// base colour) under a black ceiling that hides the sky above (so the
/// rest of the surface, metal or diffuse, shows nothing) shows t x tint
/// of the sky, within 5 standard errors of the binomial picks.
#[test]
fn transmission_is_glass_on_its_share_of_the_surface() {
    let v = 128u8;
    let t_texel = f32::from(v) / 255.0;
    let cases = [
        (0.5, 0.0, None, 0.5),
        (0.3, 0.0, None, 0.3),
        (1.0, 0.5, None, 0.5),
        (0.8, 0.25, None, 0.6),
        (1.0, 0.0, Some(0), t_texel),
    ];
    for (transmission, metallic, texture, t) in cases {
        let m = Material {
            kind: MaterialKind::Principled,
            base_color: Vec3::splat(0.25),
            roughness: 0.0,
            ior: 1.0,
            metallic,
            transmission,
            transmission_texture: texture,
            maps: phitrace::scene::TextureMaps {
                transmission: TextureMap { nearest: true, ..Default::default() },
                ..Default::default()
            },
            ..Default::default()
        };
        let mut scene = over_the_sky(m, vec![texture_of_value(v)]);
        scene.materials.push(Material { base_color: Vec3::ZERO, ..Default::default() });
        scene.meshes.push(square(3.0, 1000.0, 1));
        let (size, samples) = (8, 64);
        let sky = red(&scene, size, 2, samples);
        let n = (size * size * samples) as f64;
        let tint = 0.5;
        let want = t as f64 * tint;
        let sigma = tint * (t as f64 * (1.0 - t as f64) / n).sqrt();
        let got = mean(&sky);
        assert!(
            (got - want).abs() <= 5.0 * sigma + 1e-4,
            "transmission {transmission}, metallic {metallic}: {got}, expected {want}"
        );
        // Each sample is all glass or none of it.
        assert!(sky.iter().all(|&x| x <= tint as f32 * 1.0001), "{sky:?}");
    }
}

/// A sheen and a clear coat cover glass too, as Cycles' Principled BSDF
/// layers them: a quad of clear glass (IOR 1.5) under a smooth coat and a
/// white sheen, over a black ground that hides the sky below, seen at 60
/// degrees, reflects `S + (1 - S) (A + (1 - A) F)` of the sky (what the
/// sheen `S` and the coat `A` take towards the viewer, the glass's Fresnel
/// `F`; `S` or `A` 0 without that layer), within 5 standard errors of the
/// picks.
#[test]
fn a_sheen_and_a_clear_coat_cover_glass() {
    let glass = |coat: f32, sheen: f32| Material {
        kind: MaterialKind::Principled,
        base_color: Vec3::ONE,
        roughness: 0.0,
        ior: 1.5,
        transmission: 1.0,
        coat,
        coat_roughness: 0.0,
        sheen_color: Vec3::splat(sheen),
        sheen_roughness: 0.5,
        ..Default::default()
    };
    let cos = 60f32.to_radians().cos();
    let f = phitrace_shared::bsdf::fresnel_dielectric(cos, 1.5) as f64;
    let a = phitrace_shared::bsdf::coat_albedo(cos, 0.0) as f64;
    let s = phitrace_shared::bsdf::sheen_share(Vec3::ONE, 0.5, cos) as f64;
    assert!(a > 0.8 * f && a < 1.2 * f, "a smooth coat's albedo {a} is not its Fresnel {f}");
    assert!(s > 0.05 && s < 0.5, "a white sheen's share {s}");
    let coated = a + (1.0 - a) * f;
    for (coat, sheen, want) in
        [(0.0, 0.0, f), (1.0, 0.0, coated), (0.0, 1.0, s + (1.0 - s) * f), (1.0, 1.0, s + (1.0 - s) * coated)]
    {
        let mut scene = over_the_sky(glass(coat, sheen), vec![]);
        scene.materials.push(Material { base_color: Vec3::ZERO, ..Default::default() });
        scene.meshes.push(square(-1.0, 1000.0, 1));
        let from = Vec3::new(0.0, cos, 60f32.to_radians().sin());
        scene.camera = Camera::pinhole(from, Vec3::ZERO, 1.0);
        let (size, samples) = (8, 256);
        let sky = red(&scene, size, 2, samples);
        let got = mean(&sky);
        eprintln!("coat {coat}, sheen {sheen}: {got}, expected {want}");
        // A sample brings 0, or at most 2 (a part picked with its weight).
        let sigma = 2.0 * (want / 2.0 * (1.0 - want / 2.0) / (size * size * samples) as f64).sqrt();
        assert!((got - want).abs() <= 5.0 * sigma + 1e-3, "coat {coat}, sheen {sheen}: {got}, expected {want}");
    }
}

/// A 1 x 1 linear texture of value `v` in every channel.
fn texture_of_value(v: u8) -> Texture {
    texture("value", 1, 1, vec![[v, v, v, v]])
}

/// A closed cube that is not there (a mask no texel passes) but absorbs
/// inside (KHR_materials_volume): a ray through it keeps exp(-sigma L) of
/// the sky, L its length inside, channel by channel.
#[test]
fn volume_absorption_attenuates_by_the_length_inside() {
    let sigma = Vec3::new(0.2, 0.7, 1.5);
    let m = Material { absorption: sigma, ..partial(Alpha::Mask { cutoff: 0.5 }, 0.0, None) };
    let mut scene = over_the_sky(m, vec![]);
    let corners: Vec<Vec3> = (0..8)
        .map(|i| {
            Vec3::new(
                if i & 1 == 0 { -1.0 } else { 1.0 },
                if i & 2 == 0 { -1.0 } else { 1.0 },
                if i & 4 == 0 { -1.0 } else { 1.0 },
            )
        })
        .collect();
    // Counter-clockwise seen from outside.
    let faces = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let indices = faces.iter().flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]]).collect();
    scene.meshes = vec![Mesh { name: "cube".into(), positions: corners, indices, material: 0, ..Default::default() }];
    scene.camera = Camera::pinhole(Vec3::new(0.0, 0.0, 6.0), Vec3::ZERO, 4.0);
    let film = render_scene(&scene, &settings(8, 8, 2), &options("cpu:2", 4, 16));
    // Every pixel looks through the front and back faces (z = 1, z = -1)
    // at most 2.9 degrees off the axis: L from 2 to 2 / cos(2.9 degrees).
    let longest = 2.0 / 2.9f32.to_radians().cos();
    for p in film.to_rgba() {
        for k in 0..3 {
            let (hi, lo) = ((-2.0 * sigma[k]).exp(), (-longest * sigma[k]).exp());
            assert!(p[k] <= hi * 1.000_01 && p[k] >= lo * 0.999_99, "channel {k}: {}, expected {lo} to {hi}", p[k]);
        }
    }
}

/// A coat weight texture of value v under a factor of 1 renders the bits
/// of a factor v without texture; the same for the coat's roughness, the
/// specular strength and tint, the sheen's colour and roughness, and the
/// share of glass.
#[test]
fn the_layers_textures_multiply_their_factors() {
    let v = 128u8;
    let x = f32::from(v) / 255.0;
    // Nearest lookups, so that a texel reads back exactly (bilinear
    // filtering of equal texels rounds).
    let exact = TextureMap { nearest: true, ..Default::default() };
    let plain = Material {
        kind: MaterialKind::Principled,
        base_color: Vec3::new(0.5, 0.3, 0.2),
        roughness: 0.5,
        coat: 1.0,
        coat_roughness: 0.4,
        sheen_color: Vec3::ONE,
        sheen_roughness: 1.0,
        maps: phitrace::scene::TextureMaps {
            coat: exact,
            coat_roughness: exact,
            specular: exact,
            specular_tint: exact,
            sheen_color: exact,
            sheen_roughness: exact,
            transmission: exact,
            ..Default::default()
        },
        ..Default::default()
    };
    let render = |m: Material, textures: Vec<Texture>| {
        let mut scene = shaded_ground(partial(Alpha::Blend, 0.0, None), textures);
        scene.materials[0] = m;
        scene.meshes.truncate(1);
        scene.environment = Environment::Color(Vec3::splat(0.5));
        let film = render_scene(&scene, &settings(8, 8, 2), &options("cpu:2", 4, 16));
        film.pixels.iter().map(|p| bytemuck::cast::<_, [u64; 4]>(*p)).collect::<Vec<_>>()
    };
    let data = texture("value", 1, 1, vec![[v, v, v, v]]);
    let tint = Texture { data: TextureData::Rgba8 { texels: vec![[255, v, v, 255]], srgb: false }, ..data.clone() };
    let cases = [
        (Material { coat_texture: Some(0), ..plain.clone() }, Material { coat: x, ..plain.clone() }),
        (Material { specular_texture: Some(0), ..plain.clone() }, Material { specular: x, ..plain.clone() }),
        (
            Material { specular_tint_texture: Some(0), ..plain.clone() },
            Material { specular_tint: Vec3::new(1.0, x, x), ..plain.clone() },
        ),
        (
            Material { sheen_color_texture: Some(0), ..plain.clone() },
            Material { sheen_color: Vec3::new(1.0, x, x), ..plain.clone() },
        ),
        (
            Material { sheen_roughness_texture: Some(0), ..plain.clone() },
            Material { sheen_roughness: x, ..plain.clone() },
        ),
        (
            Material { transmission: 1.0, transmission_texture: Some(0), ..plain.clone() },
            Material { transmission: x, ..plain.clone() },
        ),
    ];
    for (k, (textured, factor)) in cases.into_iter().enumerate() {
        let t = if k == 2 || k == 3 { tint.clone() } else { data.clone() };
        let (a, b) = (render(textured, vec![t]), render(factor, vec![]));
        assert!(a == b, "case {k}: the texture and the factor differ");
        assert!(a != render(plain.clone(), vec![]), "case {k}: the texture changes nothing");
    }
    // The roughness texture's G multiplies the roughness: alpha x G^2.
    let rough = render(Material { coat_roughness_texture: Some(0), ..plain.clone() }, vec![data]);
    assert!(rough != render(plain, vec![]), "the roughness texture changes nothing");
}
