//! Scene import: glTF, OBJ, environment maps, and hostile input. Every scene
//! is written by the test itself into a temporary folder.

mod common;

use common::gltf::{glb, png_rgba, Buf};
use glam::{Vec2, Vec3};
use phitrace::import::{self, ImportError, ImportOptions, PunctualLightKind};
use phitrace::scene::{MaterialKind, Scene, TextureData};
use std::fmt::Write as _;
use std::path::Path;

// ---------------------------------------------------------------- helpers

fn load(p: &Path) -> (Scene, import::ImportReport) {
    import::load(p, &ImportOptions::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn load_err(p: &Path) -> ImportError {
    match import::load(p, &ImportOptions::default()) {
        Ok(_) => panic!("{} imported, an error was expected", p.display()),
        Err(e) => e,
    }
}

fn close(a: Vec3, b: Vec3, eps: f32) -> bool {
    (a - b).abs().max_element() <= eps
}

/// A 2 x 2 RGBA PNG whose top-left texel (row 0, column 0) is red, the rest
/// blue.
fn marked_png() -> Vec<u8> {
    png_rgba(2, 2, &[[255, 0, 0, 255], [0, 0, 255, 255], [0, 0, 255, 255], [0, 0, 255, 255]])
}

fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// A PNG whose header claims `w` x `h` texels, with no image data.
fn lying_png(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 6, 0, 0, 0]);
    out.extend_from_slice(&13u32.to_be_bytes());
    out.extend_from_slice(&ihdr);
    out.extend_from_slice(&crc32(&ihdr).to_be_bytes());
    out
}

const TRI: [[f32; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// One triangle mesh (mesh 0) in a buffer.
fn tri_buf(normals: bool) -> Buf {
    let mut b = Buf::default();
    b.vec3(&TRI);
    if normals {
        b.vec3(&[[0.0, 0.0, 1.0]; 3]);
    }
    b
}

const TRI_MESH: &str = r#""meshes":[{"name":"Tri","primitives":[{"attributes":{"POSITION":0}}]}]"#;

// ------------------------------------------------------------ correctness

#[test]
fn gltf_node_hierarchy_applies_parent_times_child() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(false);
    // Parent: T(1,0,0) R(90 deg about z) S(2); child: matrix T(0,0,3).
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let rest = format!(
        r#"{TRI_MESH},"nodes":[
        {{"name":"parent","translation":[1,0,0],"rotation":[0,0,{s},{s}],"scale":[2,2,2],"children":[1]}},
        {{"name":"child","matrix":[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,3,1],"mesh":0}}],
        "scenes":[{{"nodes":[0]}}],"scene":0"#
    );
    let p = b.write(dir.path(), "h", &rest);
    let (scene, _) = load(&p);
    assert_eq!(scene.meshes.len(), 1);
    let got = &scene.meshes[0].positions;
    let want = [Vec3::new(1.0, 2.0, 6.0), Vec3::new(-1.0, 0.0, 6.0), Vec3::new(1.0, 0.0, 8.0)];
    for (g, w) in got.iter().zip(want) {
        assert!(close(*g, w, 1e-5), "{g} != {w}");
    }
    phitrace::build::build(&scene, &Default::default()).unwrap();
}

#[test]
fn gltf_instanced_mesh_gives_one_copy_per_node() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(true);
    let rest = r#""meshes":[{"name":"Tri","primitives":[{"attributes":{"POSITION":0,"NORMAL":1}}]}],
        "nodes":[{"translation":[5,0,0],"mesh":0},{"translation":[-5,0,0],"mesh":0}],
        "scenes":[{"nodes":[0,1]}]"#;
    let p = b.write(dir.path(), "inst", rest);
    let (scene, _) = load(&p);
    assert_eq!(scene.meshes.len(), 2);
    assert_eq!(scene.triangle_count(), 2);
    for (m, dx) in scene.meshes.iter().zip([5.0, -5.0]) {
        for (g, t) in m.positions.iter().zip(TRI) {
            assert!(close(*g, Vec3::from_array(t) + Vec3::new(dx, 0.0, 0.0), 0.0));
        }
        assert_eq!(m.normals.as_ref().unwrap()[0], Vec3::Z);
    }
    assert_eq!(scene.meshes[0].material, scene.meshes[1].material);
}

/// A unit quad in z = 0 whose top-left corner (0, 1, 0) has uv (0, 0), CCW
/// seen from +z.
const QUAD: [[f32; 3]; 4] = [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]];
const QUAD_UV: [[f32; 2]; 4] = [[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]];

fn check_marked_quad(scene: &Scene) {
    assert_eq!(scene.meshes.len(), 1);
    let m = &scene.meshes[0];
    let uvs = m.uvs.as_ref().expect("uvs");
    let corner = m.positions.iter().position(|p| *p == Vec3::new(0.0, 1.0, 0.0)).unwrap();
    assert_eq!(uvs[corner], Vec2::ZERO);
    let bottom_right = m.positions.iter().position(|p| *p == Vec3::new(1.0, 0.0, 0.0)).unwrap();
    assert_eq!(uvs[bottom_right], Vec2::ONE);
    let mat = &scene.materials[m.material as usize];
    let tex = &scene.textures[mat.base_color_texture.unwrap() as usize];
    assert_eq!((tex.width, tex.height), (2, 2));
    match &tex.data {
        TextureData::Rgba8 { texels, srgb } => {
            assert!(*srgb);
            assert_eq!(texels[0], [255, 0, 0, 255]);
            assert_eq!(texels[1], [0, 0, 255, 255]);
        }
        _ => panic!("8-bit texture expected"),
    }
    // The front is +z: the normals point there.
    for n in m.normals.as_ref().unwrap() {
        assert!(close(*n, Vec3::Z, 1e-6));
    }
}

#[test]
fn gltf_uvs_and_texture_rows_are_the_right_way_up() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("marked.png"), marked_png()).unwrap();
    let mut b = Buf::default();
    b.vec3(&QUAD);
    b.vec2(&QUAD_UV);
    b.indices(&[0, 1, 2, 0, 2, 3]);
    let rest = r#""meshes":[{"name":"Quad","primitives":[{"attributes":{"POSITION":0,"TEXCOORD_0":1},"indices":2,"material":0}]}],
        "materials":[{"name":"marked","pbrMetallicRoughness":{"baseColorTexture":{"index":0},"metallicFactor":0}}],
        "textures":[{"source":0}],"images":[{"uri":"marked.png"}],
        "nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]"#;
    let p = b.write(dir.path(), "quad", rest);
    let (scene, _) = load(&p);
    check_marked_quad(&scene);
    phitrace::build::build(&scene, &Default::default()).unwrap();

    // The same from a .glb with the image in the BIN chunk.
    let mut b = Buf::default();
    b.vec3(&QUAD);
    b.vec2(&QUAD_UV);
    b.indices(&[0, 1, 2, 0, 2, 3]);
    let img = b.view(&marked_png());
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"byteLength":{}}}],"bufferViews":[{}],"accessors":[{}],
        "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0,"TEXCOORD_0":1}},"indices":2,"material":0}}]}}],
        "materials":[{{"pbrMetallicRoughness":{{"baseColorTexture":{{"index":0}},"metallicFactor":0}}}}],
        "textures":[{{"source":0}}],"images":[{{"bufferView":{img},"mimeType":"image/png"}}],
        "nodes":[{{"mesh":0}}],"scenes":[{{"nodes":[0]}}]}}"#,
        b.data.len(),
        b.views.join(","),
        b.accessors.join(",")
    );
    let p = dir.path().join("quad.glb");
    std::fs::write(&p, glb(&json, &b.data)).unwrap();
    let (scene, _) = load(&p);
    check_marked_quad(&scene);
}

#[test]
fn obj_uvs_are_flipped_to_the_gltf_convention() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("marked.png"), marked_png()).unwrap();
    std::fs::write(dir.path().join("quad.mtl"), "newmtl marked\nKd 1 1 1\nmap_Kd -s 1 1 1 marked.png\n").unwrap();
    // OBJ's vt has v up: the top-left corner is vt 0 1.
    let obj = "mtllib quad.mtl\nv 0 1 0\nv 0 0 0\nv 1 0 0\nv 1 1 0\n\
               vt 0 1\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\n\
               usemtl marked\nf 1/1/1 2/2/1 3/3/1 4/4/1\n";
    let p = dir.path().join("quad.obj");
    std::fs::write(&p, obj).unwrap();
    let (scene, _) = load(&p);
    check_marked_quad(&scene);
    assert_eq!(scene.meshes[0].indices.len(), 2);
}

#[test]
fn missing_normals_are_computed_unit_and_on_the_ccw_side() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(false);
    let rest = format!(r#"{TRI_MESH},"nodes":[{{"mesh":0}}],"scenes":[{{"nodes":[0]}}]"#);
    let p = b.write(dir.path(), "n", &rest);
    let (scene, report) = load(&p);
    let want = Vec3::ONE.normalize(); // CCW (1,0,0),(0,1,0),(0,0,1) faces +(1,1,1).
    for n in scene.meshes[0].normals.as_ref().unwrap() {
        assert!((n.length() - 1.0).abs() < 1e-6);
        assert!(close(*n, want, 1e-6), "{n}");
    }
    assert!(report.imported.iter().any(|l| l.contains("normals")));

    // A mirrored node keeps the front: winding reversed, normal mirrored.
    let rest = format!(r#"{TRI_MESH},"nodes":[{{"mesh":0,"scale":[-1,1,1]}}],"scenes":[{{"nodes":[0]}}]"#);
    let p = b.write(dir.path(), "mirror", &rest);
    let (scene, _) = load(&p);
    let m = &scene.meshes[0];
    let [a, b2, c] = m.indices[0].map(|i| m.positions[i as usize]);
    let face = (b2 - a).cross(c - a).normalize();
    let n = m.normals.as_ref().unwrap()[0];
    assert!(close(face, n, 1e-6), "{face} vs {n}");

    // OBJ without vn: smooth normals over shared v.
    let obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n";
    let p = dir.path().join("n.obj");
    std::fs::write(&p, obj).unwrap();
    let (scene, _) = load(&p);
    for n in scene.meshes[0].normals.as_ref().unwrap() {
        assert!(close(*n, Vec3::Z, 1e-6));
    }
}

#[test]
fn emissive_strength_multiplies_the_factor() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(false);
    let rest = r#""meshes":[{"primitives":[{"attributes":{"POSITION":0},"material":0}]}],
        "materials":[{"name":"lamp","emissiveFactor":[1,0.5,0.25],"doubleSided":true,
            "extensions":{"KHR_materials_emissive_strength":{"emissiveStrength":4}}}],
        "extensionsUsed":["KHR_materials_emissive_strength"],
        "nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]"#;
    let p = b.write(dir.path(), "e", rest);
    let (scene, _) = load(&p);
    let m = &scene.materials[0];
    assert_eq!(m.emission, Vec3::new(4.0, 2.0, 1.0));
    assert!(m.emission_two_sided);
    // No material factors given: glTF defaults are metallic 1, roughness 1.
    assert_eq!((m.kind, m.metallic, m.roughness), (MaterialKind::Principled, 1.0, 1.0));
}

#[test]
fn gltf_camera_yfov_aspect_and_node_transform() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(false);
    // Camera 0 at (0,1,5) looking down -z; camera 1 turned 90 deg about +y
    // (looking down -x) at (3,0,0).
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let rest = format!(
        r#"{TRI_MESH},
        "cameras":[{{"name":"front","type":"perspective","perspective":{{"yfov":0.5,"aspectRatio":1.5,"znear":0.1}}}},
                   {{"name":"side","type":"perspective","perspective":{{"yfov":1.0,"znear":0.1}}}}],
        "nodes":[{{"mesh":0}},{{"name":"camnode","camera":0,"translation":[0,1,5]}},
                 {{"camera":1,"translation":[3,0,0],"rotation":[0,{s},0,{s}]}}],
        "scenes":[{{"nodes":[0,1,2]}}]"#
    );
    let p = b.write(dir.path(), "cam", &rest);
    let (scene, report) = load(&p);
    let c = scene.camera;
    assert!(close(c.position, Vec3::new(0.0, 1.0, 5.0), 1e-6));
    assert!(close((c.look_at - c.position).normalize(), -Vec3::Z, 1e-6));
    assert!(close(c.up, Vec3::Y, 1e-6));
    assert!((c.vfov_deg - 0.5f32.to_degrees()).abs() < 1e-4);
    assert_eq!(report.camera_aspect_ratio, Some(1.5));
    assert!(!report.default_camera);

    for pick in ["side", "1"] {
        let opts = ImportOptions { camera: Some(pick.into()), ..Default::default() };
        let (scene, _) = import::load(&p, &opts).unwrap();
        let c = scene.camera;
        assert!(close(c.position, Vec3::new(3.0, 0.0, 0.0), 1e-6));
        assert!(close((c.look_at - c.position).normalize(), -Vec3::X, 1e-6));
        assert!((c.vfov_deg - 1.0f32.to_degrees()).abs() < 1e-4);
    }
    let opts = ImportOptions { camera: Some("camnode".into()), ..Default::default() };
    let (scene, _) = import::load(&p, &opts).unwrap();
    assert!(close(scene.camera.position, Vec3::new(0.0, 1.0, 5.0), 1e-6));
    let opts = ImportOptions { camera: Some("nope".into()), ..Default::default() };
    let e = import::load(&p, &opts).unwrap_err().to_string();
    assert!(e.contains("cam.gltf") && e.contains("nope"), "{e}");
}

#[test]
fn no_camera_frames_the_bounding_box() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(false);
    let rest = format!(r#"{TRI_MESH},"nodes":[{{"mesh":0}}],"scenes":[{{"nodes":[0]}}]"#);
    let p = b.write(dir.path(), "nocam", &rest);
    let (scene, report) = load(&p);
    assert!(report.default_camera);
    assert!(report.ignored.iter().any(|l| l == "no camera in file: framing the bounding box"));
    assert!(close(scene.camera.look_at, Vec3::splat(0.5), 1e-6));
    phitrace::build::build(&scene, &Default::default()).unwrap();
}

#[test]
fn gltf_and_obj_of_the_same_scene_agree() {
    let dir = tempfile::tempdir().unwrap();
    let quad = [[-1.0, 0.0, -1.0], [-1.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 0.0, -1.0]];
    let tri = [[0.0, 1.0, 0.0], [0.5, 1.0, 0.0], [0.0, 1.5, 0.25]];
    let lamp = [[0.0, 2.0, 0.0], [0.0, 2.0, 1.0], [1.0, 2.0, 0.0]];
    let mut b = Buf::default();
    let q = b.vec3(&quad);
    let qi = b.indices(&[0, 1, 2, 0, 2, 3]);
    let t = b.vec3(&tri);
    let l = b.vec3(&lamp);
    let rest = format!(
        r#""meshes":[{{"name":"floor","primitives":[{{"attributes":{{"POSITION":{q}}},"indices":{qi},"material":0}}]}},
                    {{"name":"gem","primitives":[{{"attributes":{{"POSITION":{t}}},"material":1}},{{"attributes":{{"POSITION":{t}}},"material":2}}]}},
                    {{"name":"lamp","primitives":[{{"attributes":{{"POSITION":{l}}},"material":3}}]}}],
        "materials":[
            {{"name":"paint","pbrMetallicRoughness":{{"baseColorFactor":[0.8,0.2,0.1,1],"metallicFactor":0,"roughnessFactor":0.3}}}},
            {{"name":"gold","pbrMetallicRoughness":{{"baseColorFactor":[1,0.8,0.3,1],"metallicFactor":1,"roughnessFactor":0.2}}}},
            {{"name":"glass","pbrMetallicRoughness":{{"baseColorFactor":[1,1,1,1],"metallicFactor":0,"roughnessFactor":0}},
              "extensions":{{"KHR_materials_transmission":{{"transmissionFactor":1}},"KHR_materials_ior":{{"ior":1.45}}}}}},
            {{"name":"light","pbrMetallicRoughness":{{"baseColorFactor":[0.5,0.5,0.5,1],"metallicFactor":0,"roughnessFactor":1}},
              "emissiveFactor":[1,0.5,1],"extensions":{{"KHR_materials_emissive_strength":{{"emissiveStrength":2}}}}}}],
        "extensionsUsed":["KHR_materials_transmission","KHR_materials_ior","KHR_materials_emissive_strength"],
        "nodes":[{{"mesh":0}},{{"mesh":1}},{{"mesh":2}}],"scenes":[{{"nodes":[0,1,2]}}]"#
    );
    let pg = b.write(dir.path(), "same", &rest);
    let mut obj = String::from("mtllib same.mtl\n");
    for v in quad.iter().chain(&tri).chain(&lamp) {
        writeln!(obj, "v {} {} {}", v[0], v[1], v[2]).unwrap();
    }
    obj += "o floor\nusemtl paint\nf 1 2 3 4\n";
    obj += "o gem\nusemtl gold\nf 5 6 7\nusemtl glass\nf -6 -5 -4\n";
    obj += "o lamp\nusemtl light\nf 8 9 10\n";
    std::fs::write(dir.path().join("same.obj"), obj).unwrap();
    std::fs::write(
        dir.path().join("same.mtl"),
        "newmtl paint\nKd 0.8 0.2 0.1\nPr 0.3\n\
         newmtl gold\nKd 1 0.8 0.3\nPm 1\nPr 0.2\n\
         newmtl glass\nKd 1 1 1\nillum 7\nNi 1.45\nPr 0\n\
         newmtl light\nKd 0.5 0.5 0.5\nKe 2 1 2\nPr 1\n",
    )
    .unwrap();
    let (g, _) = load(&pg);
    let (o, _) = load(&dir.path().join("same.obj"));
    let tris = |s: &Scene| -> Vec<([Vec3; 3], String)> {
        s.meshes
            .iter()
            .flat_map(|m| {
                m.indices
                    .iter()
                    .map(move |t| (t.map(|i| m.positions[i as usize]), s.materials[m.material as usize].name.clone()))
            })
            .collect()
    };
    let (tg, to) = (tris(&g), tris(&o));
    assert_eq!(tg.len(), 5);
    assert_eq!(tg.len(), to.len());
    for ((a, ma), (b, mb)) in tg.iter().zip(&to) {
        assert_eq!(ma, mb);
        for k in 0..3 {
            assert!(close(a[k], b[k], 1e-6), "{:?} vs {:?}", a, b);
        }
    }
    assert_eq!(g.materials.len(), o.materials.len());
    for (a, b) in g.materials.iter().zip(&o.materials) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.kind, b.kind, "{}", a.name);
        assert!(close(a.base_color, b.base_color, 1e-6), "{}", a.name);
        assert!((a.roughness - b.roughness).abs() < 1e-6, "{}", a.name);
        assert!((a.ior - b.ior).abs() < 1e-6, "{}", a.name);
        assert!(close(a.emission, b.emission, 1e-6), "{}", a.name);
        assert_eq!(a.emission_two_sided, b.emission_two_sided);
        assert_eq!(a.metallic, b.metallic, "{}", a.name);
    }
    let kinds: Vec<_> = g.materials.iter().map(|m| m.kind).collect();
    assert_eq!(
        kinds,
        [MaterialKind::Principled, MaterialKind::Principled, MaterialKind::Dielectric, MaterialKind::Principled]
    );
    // Rendered with the same camera and sky, the two give the same image:
    // geometry agrees to 1e-6, so every pixel must agree to 1e-3 of the
    // image's peak (in practice the films are identical).
    let render = |mut s: Scene| {
        s.camera = phitrace::scene::Camera {
            position: Vec3::new(0.3, 2.5, 3.0),
            look_at: Vec3::new(0.2, 0.8, 0.0),
            ..Default::default()
        };
        s.environment = phitrace::scene::Environment::Color(Vec3::splat(0.3));
        let settings = phitrace::build::KernelSettings { width: 24, height: 24, max_bounces: 4, ..Default::default() };
        let opts = phitrace::render::RenderOptions::new("cpu:2".parse().unwrap(), 16);
        phitrace::session::Session::new(&s, &settings).unwrap().film(&opts).unwrap().to_rgba()
    };
    let (ig, io) = (render(g), render(o));
    let peak = ig.iter().flat_map(|p| p[..3].iter().copied()).fold(0.0f32, f32::max);
    assert!(peak > 0.0);
    let worst = ig.iter().zip(&io).flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs())).fold(0.0f32, f32::max);
    assert!(worst <= 1e-3 * peak, "glTF and OBJ renders differ by {worst} (peak {peak})");
}

#[test]
fn obj_ns_maps_to_roughness_and_negative_indices_work() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("m.mtl"), "newmtl a\nNs 98\nd 0.2\nNi 1.33\n").unwrap();
    let p = dir.path().join("m.obj");
    std::fs::write(&p, "mtllib m.mtl\ng one\nusemtl a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\ng two\nf 1 2 3\nl 1 2\n")
        .unwrap();
    let (scene, report) = load(&p);
    assert_eq!(scene.meshes.len(), 2);
    let m = &scene.materials[0];
    assert!((m.roughness - (2.0f32 / 100.0).sqrt()).abs() < 1e-6);
    assert_eq!(m.kind, MaterialKind::Dielectric);
    assert!((m.ior - 1.33).abs() < 1e-6);
    assert!(report.ignored.iter().any(|l| l.contains("lines")));
}

#[test]
fn punctual_lights_are_reported_with_their_units() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(false);
    let rest = format!(
        r#"{TRI_MESH},"extensionsUsed":["KHR_lights_punctual"],
        "extensions":{{"KHR_lights_punctual":{{"lights":[
            {{"name":"bulb","type":"point","intensity":20,"color":[1,0.5,0.5]}},
            {{"name":"sun","type":"directional","intensity":3}},
            {{"name":"spot","type":"spot","intensity":5,"spot":{{"innerConeAngle":0.1,"outerConeAngle":0.5}}}}]}}}},
        "nodes":[{{"mesh":0}},{{"translation":[0,3,0],"extensions":{{"KHR_lights_punctual":{{"light":0}}}}}},
                 {{"extensions":{{"KHR_lights_punctual":{{"light":1}}}}}},
                 {{"translation":[1,2,3],"extensions":{{"KHR_lights_punctual":{{"light":2}}}}}}],
        "scenes":[{{"nodes":[0,1,2,3]}}]"#
    );
    let p = b.write(dir.path(), "lights", &rest);
    let (scene, report) = load(&p);
    assert_eq!(report.lights.len(), 3);
    assert_eq!(scene.lights.len(), 3);
    assert_eq!(scene.lights[0].intensity, 20.0);
    assert!(
        matches!(scene.lights[2].kind, phitrace::scene::LightKind::Spot { inner_cone_angle, .. } if inner_cone_angle == 0.1)
    );
    let bulb = &report.lights[0];
    assert_eq!(bulb.kind, PunctualLightKind::Point);
    assert_eq!(bulb.intensity, 20.0);
    assert_eq!(bulb.position, Vec3::new(0.0, 3.0, 0.0));
    assert_eq!(report.lights[1].kind, PunctualLightKind::Directional);
    assert_eq!(report.lights[1].direction, -Vec3::Z);
    assert!(matches!(
        report.lights[2].kind,
        PunctualLightKind::Spot { outer_cone_angle, .. } if outer_cone_angle == 0.5
    ));
    assert!(report.imported.iter().any(|l| l.contains("'bulb'") && l.contains("20 cd")));
    assert!(report.imported.iter().any(|l| l.contains("'sun'") && l.contains("3 lux")));
    assert!(!report.ignored.iter().any(|l| l.contains("light")), "{:?}", report.ignored);
}

// ------------------------------------------------------------ bad input

#[test]
fn glb_with_a_lying_chunk_length_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(false);
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"byteLength":{}}}],"bufferViews":[{}],"accessors":[{}],{TRI_MESH},"nodes":[{{"mesh":0}}],"scenes":[{{"nodes":[0]}}]}}"#,
        b.data.len(),
        b.views.join(","),
        b.accessors.join(",")
    );
    let good = glb(&json, &b.data);
    let p = dir.path().join("ok.glb");
    std::fs::write(&p, &good).unwrap();
    assert_eq!(load(&p).0.triangle_count(), 1);
    // The BIN chunk claims far more than there is.
    let mut bad = good.clone();
    let bin_at = 12 + 8 + u32::from_le_bytes(bad[12..16].try_into().unwrap()) as usize;
    bad[bin_at..bin_at + 4].copy_from_slice(&0x7fff_fff0u32.to_le_bytes());
    let p = dir.path().join("lying.glb");
    std::fs::write(&p, &bad).unwrap();
    let e = load_err(&p).to_string();
    assert!(e.contains("lying.glb") && e.contains("claims"), "{e}");
    // The JSON chunk too, the header length, and a header shorter than 12.
    let mut bad = good.clone();
    bad[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    std::fs::write(&p, &bad).unwrap();
    assert!(load_err(&p).to_string().contains("claims"));
    let mut bad = good.clone();
    bad[8..12].copy_from_slice(&5u32.to_le_bytes());
    std::fs::write(&p, &bad).unwrap();
    load_err(&p);
    std::fs::write(&p, &good[..good.len() - 7]).unwrap();
    load_err(&p);
    std::fs::write(&p, b"glTF\x02\x00").unwrap();
    load_err(&p);
}

#[test]
fn accessors_out_of_range_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = format!(r#"{TRI_MESH},"nodes":[{{"mesh":0}}],"scenes":[{{"nodes":[0]}}]"#);
    let cases = [
        // count beyond the view
        (r#"{"bufferView":0,"componentType":5126,"count":4,"type":"VEC3"}"#, r#"{"buffer":0,"byteLength":36}"#),
        // byteOffset beyond the view
        (
            r#"{"bufferView":0,"byteOffset":8,"componentType":5126,"count":3,"type":"VEC3"}"#,
            r#"{"buffer":0,"byteLength":36}"#,
        ),
        // stride beyond the view
        (
            r#"{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"}"#,
            r#"{"buffer":0,"byteLength":36,"byteStride":16}"#,
        ),
        // view beyond the buffer
        (
            r#"{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"}"#,
            r#"{"buffer":0,"byteOffset":4,"byteLength":36}"#,
        ),
        // huge count (overflow)
        (
            r#"{"bufferView":0,"componentType":5126,"count":18446744073709551615,"type":"VEC3"}"#,
            r#"{"buffer":0,"byteLength":36}"#,
        ),
        // a view that does not exist
        (r#"{"bufferView":7,"componentType":5126,"count":3,"type":"VEC3"}"#, r#"{"buffer":0,"byteLength":36}"#),
    ];
    std::fs::write(dir.path().join("b.bin"), TRI.concat().iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())
        .unwrap();
    for (i, (acc, view)) in cases.iter().enumerate() {
        let doc = format!(
            r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"uri":"b.bin","byteLength":36}}],"bufferViews":[{view}],"accessors":[{acc}],{mesh}}}"#
        );
        let p = dir.path().join(format!("acc{i}.gltf"));
        std::fs::write(&p, doc).unwrap();
        let e = load_err(&p).to_string();
        assert!(e.contains(&format!("acc{i}.gltf")) && e.contains("accessor 0"), "case {i}: {e}");
    }
    // A buffer whose file is shorter than its byteLength.
    let doc = format!(
        r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"uri":"b.bin","byteLength":400}}],"bufferViews":[],"accessors":[],{mesh}}}"#
    );
    let p = dir.path().join("short.gltf");
    std::fs::write(&p, doc).unwrap();
    let e = load_err(&p).to_string();
    assert!(e.contains("byteLength 400"), "{e}");
}

#[test]
fn index_beyond_the_vertex_count_drops_the_primitive() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = tri_buf(false);
    b.indices(&[0, 1, 3]);
    let rest = r#""meshes":[{"name":"Bad","primitives":[{"attributes":{"POSITION":0},"indices":1},{"attributes":{"POSITION":0}}]}],
        "nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]"#;
    let p = b.write(dir.path(), "idx", rest);
    let (scene, report) = load(&p);
    assert_eq!(scene.meshes.len(), 1);
    assert!(
        report.ignored.iter().any(|l| l.contains("mesh 'Bad' primitive 0") && l.contains("index 3")),
        "{:?}",
        report.ignored
    );
}

#[test]
fn texture_paths_must_stay_in_the_folder_and_exist() {
    let dir = tempfile::tempdir().unwrap();
    let inner = dir.path().join("scene");
    std::fs::create_dir(&inner).unwrap();
    std::fs::write(dir.path().join("secret.png"), marked_png()).unwrap();
    let b = tri_buf(false);
    for (name, uri) in [
        ("escape", "../secret.png"),
        ("absolute", dir.path().join("secret.png").to_str().unwrap()),
        ("missing", "nothere.png"),
        ("dotdot_missing", "../../nope/x.png"),
    ] {
        let rest = format!(
            r#""meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"material":0}}]}}],
            "materials":[{{"pbrMetallicRoughness":{{"baseColorTexture":{{"index":0}}}}}}],
            "textures":[{{"source":0}}],"images":[{{"uri":"{uri}"}}],
            "nodes":[{{"mesh":0}}],"scenes":[{{"nodes":[0]}}]"#
        );
        let p = b.write(&inner, name, &rest);
        let e = load_err(&p);
        let msg = e.to_string();
        assert!(msg.contains(&format!("{name}.gltf")), "{msg}");
        if name == "missing" {
            assert!(matches!(e, ImportError::NotFound { .. }), "{msg}");
            assert!(msg.contains("nothere.png"));
        } else {
            assert!(matches!(e, ImportError::PathEscapes { .. }), "{msg}");
        }
    }
    // The same rule for OBJ textures and MTL libraries.
    let p = inner.join("esc.obj");
    std::fs::write(inner.join("esc.mtl"), "newmtl a\nmap_Kd ../secret.png\n").unwrap();
    std::fs::write(&p, "mtllib esc.mtl\nusemtl a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    assert!(matches!(load_err(&p), ImportError::PathEscapes { .. }));
    std::fs::write(&p, "mtllib ../x.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    assert!(matches!(load_err(&p), ImportError::PathEscapes { .. }));
    std::fs::write(&p, "mtllib gone.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let e = load_err(&p);
    assert!(matches!(e, ImportError::NotFound { .. }) && e.to_string().contains("gone.mtl"));
}

#[test]
fn huge_image_header_is_refused_before_decoding() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("huge.png"), lying_png(100_000, 100_000)).unwrap();
    let b = tri_buf(false);
    let rest = r#""meshes":[{"primitives":[{"attributes":{"POSITION":0},"material":0}]}],
        "materials":[{"pbrMetallicRoughness":{"baseColorTexture":{"index":0}}}],
        "textures":[{"source":0}],"images":[{"uri":"huge.png"}],
        "nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]"#;
    let p = b.write(dir.path(), "huge", rest);
    let e = load_err(&p);
    assert!(matches!(e, ImportError::ImageTooLarge { width: 100_000, height: 100_000, .. }), "{e}");
    assert!(e.to_string().contains("huge.png") && e.to_string().contains("100000 x 100000"));
    // Within the size limit but over the memory budget.
    std::fs::write(dir.path().join("huge.png"), lying_png(16000, 16000)).unwrap();
    let opts = ImportOptions { texture_memory_budget: 1 << 20, ..Default::default() };
    let e = import::load(&p, &opts).unwrap_err();
    assert!(matches!(e, ImportError::MemoryBudget { .. }), "{e}");
    // A truncated PNG within the limits is an error, not a panic.
    std::fs::write(dir.path().join("huge.png"), lying_png(4, 4)).unwrap();
    let e = load_err(&p).to_string();
    assert!(e.contains("huge.png") && e.contains("PNG"), "{e}");
    // So is garbage in JPEG clothing.
    std::fs::write(dir.path().join("huge.png"), [0xFF, 0xD8, 0xFF, 0xE0, 0, 2, 1, 2, 3]).unwrap();
    let e = load_err(&p).to_string();
    assert!(e.contains("JPEG"), "{e}");
}

#[test]
fn nan_positions_are_an_error_naming_the_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = Buf::default();
    b.vec3(&[[0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    let rest = format!(r#"{TRI_MESH},"nodes":[{{"mesh":0}}],"scenes":[{{"nodes":[0]}}]"#);
    let p = b.write(dir.path(), "nan", &rest);
    let e = load_err(&p);
    assert!(matches!(e, ImportError::NonFinite { vertex: 1, .. }), "{e}");
    assert!(e.to_string().contains("'Tri'") && e.to_string().contains("nan.gltf"));
    let p = dir.path().join("nan.obj");
    std::fs::write(&p, "o Bad\nv 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let e = load_err(&p).to_string();
    assert!(e.contains("'Bad'") && e.contains("non-finite"), "{e}");
}

#[test]
fn empty_meshes_are_skipped_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = tri_buf(false);
    b.vec3(&[]);
    let rest = r#""meshes":[{"name":"Tri","primitives":[{"attributes":{"POSITION":0}}]},{"name":"Empty","primitives":[{"attributes":{"POSITION":1}}]}],
        "nodes":[{"mesh":0},{"mesh":1}],"scenes":[{"nodes":[0,1]}]"#;
    let p = b.write(dir.path(), "empty", rest);
    let (scene, report) = load(&p);
    assert_eq!(scene.meshes.len(), 1);
    assert!(report.ignored.iter().any(|l| l.contains("'Empty'") && l.contains("empty")));
}

#[test]
fn unknown_extensions_are_reported_draco_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(false);
    let rest = format!(
        r#"{TRI_MESH},"extensionsUsed":["EXT_unknown_thing","KHR_materials_iridescence"],"extensionsRequired":["EXT_unknown_thing"],
        "nodes":[{{"mesh":0}}],"scenes":[{{"nodes":[0]}}]"#
    );
    let p = b.write(dir.path(), "ext", &rest);
    let (scene, report) = load(&p);
    assert_eq!(scene.triangle_count(), 1);
    assert!(report.ignored.iter().any(|l| l.contains("EXT_unknown_thing") && l.contains("required")));
    assert!(report.ignored.iter().any(|l| l.contains("KHR_materials_iridescence")));
    let rest = format!(
        r#"{TRI_MESH},"extensionsUsed":["KHR_draco_mesh_compression"],"extensionsRequired":["KHR_draco_mesh_compression"],
        "nodes":[{{"mesh":0}}],"scenes":[{{"nodes":[0]}}]"#
    );
    let p = b.write(dir.path(), "draco", &rest);
    let e = load_err(&p);
    assert!(matches!(e, ImportError::UnsupportedExtension { .. }), "{e}");
    assert!(e.to_string().contains("draco.gltf"));
}

#[test]
fn other_primitive_modes_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(false);
    let rest = r#""meshes":[{"name":"x","primitives":[{"attributes":{"POSITION":0}},{"attributes":{"POSITION":0},"mode":1},{"attributes":{"POSITION":0},"mode":4}]}],
        "nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]"#;
    let p = b.write(dir.path(), "modes", rest);
    let (scene, report) = load(&p);
    assert_eq!(scene.meshes.len(), 2);
    assert!(report.ignored.iter().any(|l| l == "mesh 'x' primitive 1: mode LINES is not triangles"));
}

#[test]
fn malformed_gltf_json_and_hierarchies_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.gltf");
    for doc in [
        "{not json",
        r#"{"asset":{"version":"2.0"},"nodes":[{"children":[1]},{"children":[0]}],"scenes":[{"nodes":[0]}]}"#,
        r#"{"asset":{"version":"2.0"},"nodes":[{"mesh":3}],"scenes":[{"nodes":[0]}]}"#,
        r#"{"asset":{"version":"2.0"},"scenes":[{"nodes":[5]}]}"#,
        r#"{"asset":{"version":"2.0"},"buffers":[{"uri":"http://example.com/x.bin","byteLength":4}]}"#,
        r#"{"asset":{"version":"2.0"},"buffers":[{"uri":"data:application/octet-stream;base64,@@@","byteLength":4}]}"#,
    ] {
        std::fs::write(&p, doc).unwrap();
        let e = load_err(&p).to_string();
        assert!(e.contains("bad.gltf"), "{e}");
    }
    // A data: URI buffer works.
    let b = tri_buf(false);
    let b64 = base64(&b.data);
    let doc = b
        .gltf(&format!("data:application/octet-stream;base64,{b64}"), &format!(r#"{TRI_MESH},"nodes":[{{"mesh":0}}]"#));
    std::fs::write(&p, doc).unwrap();
    let (scene, report) = load(&p);
    assert_eq!(scene.triangle_count(), 1);
    assert!(report.ignored.iter().any(|l| l.contains("no scene")));
}

fn base64(data: &[u8]) -> String {
    const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let n = (c[0] as u32) << 16 | (*c.get(1).unwrap_or(&0) as u32) << 8 | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

#[test]
fn obj_face_indices_out_of_range_or_zero_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.obj");
    for (body, needle) in [
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "line 4"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "line 4"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 1 2\n", "line 4"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/2 2/1 3/1\n", "vt"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//1 2//1 3//1\n", "vn"),
        ("v 0 0\n", "line 1"),
        ("v 0 0 0\nf a b c\n", "line 2"),
    ] {
        std::fs::write(&p, body).unwrap();
        let e = load_err(&p).to_string();
        assert!(e.contains("bad.obj") && e.contains(needle), "{body:?}: {e}");
    }
}

#[test]
fn triangle_budget_bounds_instancing() {
    let dir = tempfile::tempdir().unwrap();
    let b = tri_buf(false);
    // Ten nodes share one mesh, each twice through two parents.
    let rest = format!(
        r#"{TRI_MESH},"nodes":[{{"children":[2,3,4,5,6]}},{{"children":[2,3,4,5,6]}},{{"mesh":0}},{{"mesh":0}},{{"mesh":0}},{{"mesh":0}},{{"mesh":0}}],
        "scenes":[{{"nodes":[0,1]}}]"#
    );
    let p = b.write(dir.path(), "many", &rest);
    assert_eq!(load(&p).0.triangle_count(), 10);
    let opts = ImportOptions { max_triangles: 9, ..Default::default() };
    let e = import::load(&p, &opts).unwrap_err();
    assert!(matches!(e, ImportError::TooManyTriangles { .. }), "{e}");
}

#[test]
fn unknown_file_types_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("scene.fbx");
    std::fs::write(&p, "x").unwrap();
    assert!(matches!(load_err(&p), ImportError::UnknownFormat { .. }));
    let e = import::load(&dir.path().join("absent.gltf"), &ImportOptions::default()).unwrap_err().to_string();
    assert!(e.contains("absent.gltf"), "{e}");
}

/// OBJ files that once took the BVH build minutes (coincident faces, a
/// huge polygon's fan of slivers) build in bounded time into a tree the
/// kernel can walk, and render; lines and polygons beyond the reader's
/// limits are errors naming them, and a file that is not one is refused
/// before it is read.
#[test]
fn degenerate_and_hostile_obj_files_are_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let same = dir.path().join("same.obj");
    std::fs::write(&same, format!("v 0 0 0\nv 1 0 0\nv 0 1 0\n{}", "f 1 2 3\n".repeat(20_000))).unwrap();
    let circle = |n: usize| -> String {
        let mut s: String = (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                format!("v {} {} 0\n", a.cos(), a.sin())
            })
            .collect();
        s += "f";
        for i in 1..=n {
            let _ = write!(s, " {i}");
        }
        s + "\n"
    };
    let ngon = dir.path().join("ngon.obj");
    std::fs::write(&ngon, circle(4096)).unwrap();
    for path in [&same, &ngon] {
        let (scene, _) = load(path);
        let session = phitrace::session::Session::new(
            &scene,
            &phitrace::build::KernelSettings { width: 8, height: 8, ..Default::default() },
        )
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            matches!(session.build.bvh_builder, phitrace::build::BvhBuilder::MedianSplit { .. }),
            "{}: {:?}",
            path.display(),
            session.build.bvh_builder
        );
        let opts = phitrace::render::RenderOptions::new("cpu:1".parse().unwrap(), 2);
        session.film(&opts).unwrap();
    }
    let big = dir.path().join("big.obj");
    std::fs::write(&big, circle(4097)).unwrap();
    let e = load_err(&big).to_string();
    assert!(e.contains("line 4098: a face with more than 4096 corners"), "{e}");
    let long = dir.path().join("long.obj");
    std::fs::write(&long, format!("v 0 0 0\nv {} 0 0\n", "1".repeat(2 << 20))).unwrap();
    let e = load_err(&long).to_string();
    assert!(e.contains("line 2 is longer than 1048576 bytes"), "{e}");
    let zero = dir.path().join("zero.obj");
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    let e = load_err(&zero).to_string();
    assert!(e.contains("not a regular file (it is a character device)"), "{e}");
}

/// A `w` x `h` RGBA PNG of `texels` (rows from the top).
/// A quad with a metallic-roughness texture, a normal map with a scale,
/// an occlusion texture and the file's tangents: the principled kind, both
/// maps linear and kept texel for texel, the tangents read; occlusion is
/// reported as not used, not as a warning.
#[test]
fn gltf_pbr_maps_and_tangents_are_imported() {
    let dir = tempfile::tempdir().unwrap();
    let mr = [[0, 64, 255, 255], [0, 200, 0, 255], [9, 9, 9, 255], [0, 255, 128, 255]];
    let normal = [[128, 128, 255, 255], [200, 128, 230, 255], [128, 60, 220, 255], [128, 128, 255, 255]];
    std::fs::write(dir.path().join("mr.png"), png_rgba(2, 2, &mr)).unwrap();
    std::fs::write(dir.path().join("normal.png"), png_rgba(2, 2, &normal)).unwrap();
    let build = |tangent: &str| {
        let mut b = Buf::default();
        b.vec3(&QUAD);
        b.vec3(&[[0.0, 0.0, 1.0]; 4]);
        b.vec2(&QUAD_UV);
        b.indices(&[0, 1, 2, 0, 2, 3]);
        match tangent {
            "VEC4" => b.floats(&[1.0, 0.0, 0.0, -1.0].repeat(4), "VEC4", 4),
            "VEC3" => b.floats(&[1.0, 0.0, 0.0].repeat(4), "VEC3", 3),
            _ => b.floats(&[1.0, 0.0, 0.0, 1.0].repeat(3), "VEC4", 4),
        };
        let rest = r#""meshes":[{"name":"Quad","primitives":[{"attributes":{"POSITION":0,"NORMAL":1,"TEXCOORD_0":2,"TANGENT":4},"indices":3,"material":0}]}],
            "materials":[{"name":"pbr","pbrMetallicRoughness":{"metallicFactor":0.8,"roughnessFactor":0.6,"metallicRoughnessTexture":{"index":0}},
                "normalTexture":{"index":1,"scale":0.5},"occlusionTexture":{"index":0}}],
            "textures":[{"source":0},{"source":1}],"images":[{"uri":"mr.png"},{"uri":"normal.png"}],
            "nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]"#;
        b.write(dir.path(), tangent, rest)
    };
    let (scene, report) = load(&build("VEC4"));
    let m = &scene.materials[0];
    assert_eq!(m.kind, MaterialKind::Principled);
    assert_eq!((m.metallic, m.roughness, m.normal_scale), (0.8, 0.6, 0.5));
    for (slot, texels) in [(m.metallic_roughness_texture, &mr), (m.normal_texture, &normal)] {
        let t = &scene.textures[slot.expect("texture imported") as usize];
        match &t.data {
            TextureData::Rgba8 { texels: got, srgb } => assert!(!srgb && got == texels, "{}", t.name),
            _ => panic!("8-bit texture expected"),
        }
    }
    let tangents = scene.meshes[0].tangents.as_ref().expect("tangents read");
    assert!(tangents.iter().all(|t| *t == glam::Vec4::new(1.0, 0.0, 0.0, -1.0)));
    assert!(
        report.ignored.iter().all(|l| !l.contains("occlusion") && !l.contains("normalTexture")),
        "{:?}",
        report.ignored
    );
    assert!(report.imported.iter().any(|l| l.contains("occlusionTexture not used")), "{:?}", report.imported);
    assert!(
        report.imported.iter().any(|l| l.contains("principled") && l.contains("normal map")),
        "{:?}",
        report.imported
    );
    phitrace::build::build(&scene, &Default::default()).unwrap();
    // A TANGENT of the wrong type or count is refused, naming it.
    let e = load_err(&build("VEC3")).to_string();
    assert!(e.contains("TANGENT") && e.contains("VEC3"), "{e}");
    let e = load_err(&build("short")).to_string();
    assert!(e.contains("TANGENT has 3 entries for 4 positions"), "{e}");
}
