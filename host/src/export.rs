//! Export a [`Scene`] as glTF 2.0 binary (`.glb`), with a scene file beside
//! it that reproduces the scene exactly when imported.
//!
//! What goes where:
//! - `<stem>.glb`: one mesh (one primitive, one node, no transform) per
//!   [`Mesh`], in scene order, with POSITION, NORMAL, TEXCOORD_0,
//!   TEXCOORD_1 and COLOR_0 (where the mesh has them) and u32 indices, every float written as
//!   the scene's f32. Flat-shaded meshes (`normals: None`) get three
//!   vertices per triangle carrying the face normal, as the build makes them.
//!   Materials as pbrMetallicRoughness (conductor: metallic 1; principled: its metallic; otherwise
//!   0), the plain Lambertian and GGX conductor marked in `extras` so that they read back as such,
//!   emissiveFactor with KHR_materials_emissive_strength when the emission
//!   exceeds 1 (the strength a power of two, so factor * strength is exact),
//!   KHR_materials_transmission and KHR_materials_ior for glass, doubleSided
//!   for two-sided emission, alphaMode, alphaCutoff and the alpha factor, KHR_materials_volume
//!   for absorption, KHR_materials_clearcoat (its normal map too), _specular, _sheen and a principled surface's
//!   _transmission and _ior (their factors and textures); each slot's
//!   coordinate set, KHR_texture_transform and sampler. 8-bit textures as PNG in the BIN chunk. The
//!   camera (perspective, node transform) and punctual lights
//!   (KHR_lights_punctual).
//! - `<stem>-env.exr`: an environment map, lossless f32 RGBA (glTF has no
//!   float textures).
//! - `<stem>.toml`: a scene file (`docs/scene-files.md`) naming the glb and
//!   the environment (map, strength, rotation, or constant colour) and the
//!   camera's exact values (a node transform does not round-trip a camera
//!   bit for bit). Importing it renders the scene bit for bit as it was.

use crate::output::{write_bytes, write_image, OutputError};
use crate::scene::{
    unit_normal, Alpha, Environment, LightKind, MaterialKind, Mesh, Scene, TextureData, TextureMap, Wrap,
};
use glam::{Mat3, Quat, Vec2, Vec3, Vec4};
use phitrace_shared::kernel::camera::camera_frame;
use serde_json::{json, Map, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Clone, Debug, Default)]
pub struct ExportOptions {
    /// The render resolution recorded in the scene file and the camera's
    /// aspect ratio (1 when `None`).
    pub resolution: Option<(u32, u32)>,
    /// Recorded in the scene file's header comment, e.g. "builtin:cornell".
    pub source: Option<String>,
}

/// What was written, and what could not be expressed.
#[derive(Clone, Debug, Default)]
pub struct ExportReport {
    pub files: Vec<PathBuf>,
    /// Parts of the scene glTF cannot hold exactly, one line each.
    pub notes: Vec<String>,
}

#[derive(Debug, Error)]
pub enum ExportError {
    #[error("export: '{}' must end in .glb", .0.display())]
    NotGlb(PathBuf),
    #[error("export: cannot write '{}': {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("export: {0}")]
    Scene(String),
}

/// Write `scene` as `glb` plus its environment map and scene file.
pub fn export(scene: &Scene, glb: &Path, opts: &ExportOptions) -> Result<ExportReport, ExportError> {
    if !glb.extension().is_some_and(|e| e.eq_ignore_ascii_case("glb")) {
        return Err(ExportError::NotGlb(glb.to_path_buf()));
    }
    let stem = glb.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
    let dir = glb.parent().unwrap_or(Path::new(""));
    let mut report = ExportReport::default();

    // The environment map first: the scene file names it.
    let mut env_file = None;
    if let Environment::Map { texture, .. } = &scene.environment {
        let t = scene
            .textures
            .get(*texture as usize)
            .ok_or_else(|| ExportError::Scene(format!("the environment uses texture {texture}, which is missing")))?;
        let pixels: Vec<[f32; 4]> = match &t.data {
            TextureData::RgbaF32(p) => p.clone(),
            TextureData::Rgba8 { texels, srgb } => {
                report.notes.push(format!("environment texture '{}' is 8-bit; written as float", t.name));
                texels
                    .iter()
                    .map(|p| {
                        let d = |c: u8| {
                            if *srgb {
                                phitrace_shared::kernel::texture::srgb_to_linear(c)
                            } else {
                                c as f32 / 255.0
                            }
                        };
                        [d(p[0]), d(p[1]), d(p[2]), p[3] as f32 / 255.0]
                    })
                    .collect()
            }
        };
        if pixels.len() != t.width as usize * t.height as usize {
            return Err(ExportError::Scene(format!("texture '{}' has the wrong number of texels", t.name)));
        }
        let name = format!("{stem}-env.exr");
        let path = dir.join(&name);
        write_image(&path, t.width, t.height, &pixels).map_err(from_output)?;
        report.files.push(path);
        env_file = Some(name);
    }

    let bytes = glb_bytes(scene, opts, &mut report)?;
    write_bytes(glb, &bytes).map_err(from_output)?;
    report.files.insert(0, glb.to_path_buf());

    let toml_path = dir.join(format!("{stem}.toml"));
    let glb_name = glb.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    write_bytes(&toml_path, scene_file_text(scene, &glb_name, env_file.as_deref(), opts).as_bytes())
        .map_err(from_output)?;
    report.files.push(toml_path);
    Ok(report)
}

fn from_output(e: OutputError) -> ExportError {
    match e {
        OutputError::Io { path, source } => ExportError::Io { path, source },
        other => ExportError::Scene(other.to_string()),
    }
}

/// An f32 written so that parsing it as f64 and rounding to f32 gives the
/// same bits back (the f64 shortest form of the f32's exact value); 0 for
/// a value that is not finite.
fn num(x: f32) -> String {
    let s = format!("{:?}", x as f64);
    if x.is_finite() {
        s
    } else {
        "0.0".into()
    }
}

fn vec3(v: Vec3) -> String {
    format!("[{}, {}, {}]", num(v.x), num(v.y), num(v.z))
}

/// [`num`] as a JSON number: the f32's exact value as an f64.
/// A material slot an extension writes: its texture, its lookup, its JSON key.
type Slot<'a> = (Option<u32>, &'a TextureMap, &'static str);

fn jnum(x: f32) -> Value {
    Value::from(if x.is_finite() { x as f64 } else { 0.0 })
}

fn jvec3(v: Vec3) -> Value {
    json!([jnum(v.x), jnum(v.y), jnum(v.z)])
}

/// A TOML string literal.
fn toml_str(s: &str) -> String {
    toml::Value::String(s.into()).to_string()
}

fn scene_file_text(scene: &Scene, glb: &str, env: Option<&str>, opts: &ExportOptions) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Written by `phitrace export`{}: importing this file reproduces the scene exactly.",
        opts.source.as_deref().map(|s| format!(" from {s}")).unwrap_or_default()
    );
    let _ = writeln!(t, "# Format: docs/scene-files.md");
    let _ = writeln!(t, "model = {}\n", toml_str(glb));
    let c = &scene.camera;
    let _ = writeln!(t, "[camera]");
    let _ = writeln!(t, "look_from = {}", vec3(c.position));
    let _ = writeln!(t, "look_at = {}", vec3(c.look_at));
    let _ = writeln!(t, "up = {}", vec3(c.up));
    let _ = writeln!(t, "fov = {}", num(c.vfov_deg));
    let _ = writeln!(t, "aperture = {}", num(c.aperture_radius));
    if c.focus_distance.is_finite() && c.focus_distance > 0.0 {
        let _ = writeln!(t, "focus_distance = {}", num(c.focus_distance));
    }
    let _ = writeln!(t, "\n[environment]");
    match (&scene.environment, env) {
        (&Environment::Map { strength, rotation_deg, .. }, Some(file)) => {
            let _ = writeln!(t, "file = {}", toml_str(file));
            let _ = writeln!(t, "strength = {}", num(strength));
            let _ = writeln!(t, "rotation = {}", num(rotation_deg));
        }
        (Environment::Color(col), _) => {
            let _ = writeln!(t, "color = {}", vec3(*col));
        }
        _ => {}
    }
    if let Some((w, h)) = opts.resolution {
        let _ = writeln!(t, "\n[render]\nresolution = [{w}, {h}]");
    }
    t
}

/// Accumulates the BIN chunk and the JSON arrays that index it.
#[derive(Default)]
struct Bin {
    data: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    /// Append `bytes` 4-byte aligned as a buffer view; its index.
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while self.data.len() % 4 != 0 {
            self.data.push(0);
        }
        let mut view = json!({"buffer": 0, "byteOffset": self.data.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            view["target"] = t.into();
        }
        self.data.extend_from_slice(bytes);
        self.views.push(view);
        self.views.len() - 1
    }

    fn floats(&mut self, values: &[f32], dims: usize, minmax: bool) -> usize {
        let view = self.view(bytemuck::cast_slice(values), Some(34962));
        let ty = match dims {
            2 => "VEC2",
            3 => "VEC3",
            _ => "VEC4",
        };
        let mut accessor = json!({"bufferView": view, "componentType": 5126, "count": values.len() / dims, "type": ty});
        if minmax {
            let mut lo = vec![f32::INFINITY; dims];
            let mut hi = vec![f32::NEG_INFINITY; dims];
            for v in values.chunks_exact(dims) {
                for i in 0..dims {
                    lo[i] = lo[i].min(v[i]);
                    hi[i] = hi[i].max(v[i]);
                }
            }
            accessor["min"] = lo.iter().map(|&x| jnum(x)).collect();
            accessor["max"] = hi.iter().map(|&x| jnum(x)).collect();
        }
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    fn indices(&mut self, values: &[u32]) -> usize {
        let view = self.view(bytemuck::cast_slice(values), Some(34963));
        self.accessors
            .push(json!({"bufferView": view, "componentType": 5125, "count": values.len(), "type": "SCALAR"}));
        self.accessors.len() - 1
    }
}

/// One mesh's vertex streams as written.
struct Streams {
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    uvs: Option<Vec<Vec2>>,
    uvs1: Option<Vec<Vec2>>,
    colors: Option<Vec<Vec4>>,
    indices: Vec<u32>,
}

/// One mesh's vertex streams: shared vertices as they are, or three per
/// triangle with the face normal for a flat mesh.
fn mesh_streams(mesh: &Mesh) -> Streams {
    match &mesh.normals {
        Some(n) => Streams {
            positions: mesh.positions.clone(),
            normals: n.iter().map(|&v| unit_normal(v)).collect(),
            uvs: mesh.uvs.clone(),
            uvs1: mesh.uvs1.clone(),
            colors: mesh.colors.clone(),
            indices: mesh.indices.iter().flatten().copied().collect(),
        },
        None => {
            let corners = || mesh.indices.iter().flatten().map(|&i| i as usize);
            let per_corner = |a: &Option<Vec<Vec2>>| a.as_ref().map(|a| corners().map(|i| a[i]).collect());
            let mut normals = Vec::with_capacity(3 * mesh.indices.len());
            for idx in &mesh.indices {
                let [a, b, c] = idx.map(|i| mesh.positions[i as usize]);
                // Exactly as the build computes a flat triangle's normal.
                normals.extend([unit_normal((b - a).cross(c - a)); 3]);
            }
            Streams {
                positions: corners().map(|i| mesh.positions[i]).collect(),
                normals,
                uvs: per_corner(&mesh.uvs),
                uvs1: per_corner(&mesh.uvs1),
                colors: mesh.colors.as_ref().map(|c| corners().map(|i| c[i]).collect()),
                indices: (0..3 * mesh.indices.len() as u32).collect(),
            }
        }
    }
}

/// glTF's texture info for a slot: the texture, its coordinate set and
/// its transform as KHR_texture_transform's offset, rotation and scale
/// (the matrix T x R x S taken apart; it reads back within rounding).
fn texture_info(index: usize, map: &TextureMap, ext_used: &mut Vec<&'static str>) -> Value {
    let mut info = json!({"index": index});
    if map.set != 0 {
        info["texCoord"] = map.set.into();
    }
    if let Some(t) = map.transform {
        let rotation = (-t[3]).atan2(t[0]);
        let (sin, cos) = rotation.sin_cos();
        let sx = if cos.abs() > sin.abs() { t[0] / cos } else { -t[3] / sin };
        let sy = if cos.abs() > sin.abs() { t[4] / cos } else { t[1] / sin };
        info["extensions"] = json!({"KHR_texture_transform": {
            "offset": [jnum(t[2]), jnum(t[5])],
            "rotation": jnum(rotation),
            "scale": [jnum(sx), jnum(sy)],
        }});
        if !ext_used.contains(&"KHR_texture_transform") {
            ext_used.push("KHR_texture_transform");
        }
    }
    info
}

/// glTF's sampler for a slot's wrap modes and filter.
fn sampler_json(map: &TextureMap) -> Value {
    let wrap = |w: Wrap| match w {
        Wrap::Repeat => 10497,
        Wrap::Clamp => 33071,
        Wrap::Mirror => 33648,
    };
    let filter = if map.nearest { 9728 } else { 9729 };
    json!({"wrapS": wrap(map.wrap[0]), "wrapT": wrap(map.wrap[1]), "magFilter": filter, "minFilter": filter})
}

fn png_bytes(width: u32, height: u32, texels: &[[u8; 4]]) -> Result<Vec<u8>, ExportError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| ExportError::Scene(format!("PNG: {e}")))?;
        w.write_image_data(bytemuck::cast_slice(texels)).map_err(|e| ExportError::Scene(format!("PNG: {e}")))?;
        w.finish().map_err(|e| ExportError::Scene(format!("PNG: {e}")))?;
    }
    Ok(out)
}

fn glb_bytes(scene: &Scene, opts: &ExportOptions, report: &mut ExportReport) -> Result<Vec<u8>, ExportError> {
    let mut bin = Bin::default();
    let mut ext_used: Vec<&str> = Vec::new();
    let use_ext = |e: &'static str, list: &mut Vec<&'static str>| {
        if !list.contains(&e) {
            list.push(e);
        }
    };

    // Textures: one glTF image per 8-bit scene texture used by a material,
    // one glTF texture per image and sampler, one sampler per lookup.
    let mut images = Vec::new();
    let mut image_of = vec![None; scene.textures.len()];
    let mut textures = Vec::new();
    let mut texture_of = std::collections::HashMap::new();
    let mut samplers: Vec<Value> = Vec::new();
    let mut texture_ref = |t: Option<u32>,
                           map: &TextureMap,
                           slot: &str,
                           material: &str,
                           report: &mut ExportReport|
     -> Result<Option<usize>, ExportError> {
        let Some(t) = t else { return Ok(None) };
        let tex = scene
            .textures
            .get(t as usize)
            .ok_or_else(|| ExportError::Scene(format!("material '{material}' uses missing texture {t}")))?;
        let sampler = sampler_json(map);
        let sampler = match samplers.iter().position(|s| *s == sampler) {
            Some(i) => i,
            None => {
                samplers.push(sampler);
                samplers.len() - 1
            }
        };
        if let Some(&i) = texture_of.get(&(t, sampler)) {
            return Ok(Some(i));
        }
        if let Some(image) = image_of[t as usize] {
            textures.push(json!({"source": image, "sampler": sampler}));
            texture_of.insert((t, sampler), textures.len() - 1);
            return Ok(Some(textures.len() - 1));
        }
        let TextureData::Rgba8 { texels, srgb } = &tex.data else {
            report.notes.push(format!(
                "material '{material}': {slot} '{}' is a float texture, which glTF cannot hold; left out",
                tex.name
            ));
            return Ok(None);
        };
        // glTF's colour slots hold sRGB images, its data slots linear ones.
        let colour = matches!(slot, "baseColorTexture" | "emissiveTexture" | "specularColorTexture");
        if colour && !srgb {
            report.notes.push(format!(
                "material '{material}': {slot} '{}' is linear 8-bit; glTF colour textures are sRGB, so it reads back brighter",
                tex.name
            ));
        } else if !colour && *srgb {
            report.notes.push(format!(
                "material '{material}': {slot} '{}' is sRGB 8-bit; glTF reads this slot as linear data",
                tex.name
            ));
        }
        let png = png_bytes(tex.width, tex.height, texels)?;
        let view = bin.view(&png, None);
        images.push(json!({"name": tex.name, "mimeType": "image/png", "bufferView": view}));
        image_of[t as usize] = Some(images.len() - 1);
        textures.push(json!({"source": images.len() - 1, "sampler": sampler}));
        texture_of.insert((t, sampler), textures.len() - 1);
        Ok(Some(textures.len() - 1))
    };

    let mut materials = Vec::new();
    for m in &scene.materials {
        let metallic = match m.kind {
            MaterialKind::Conductor => 1.0,
            MaterialKind::Principled => m.metallic,
            _ => 0.0,
        };
        // Glass tints each passage by the square root of glTF's colour.
        let base = if m.kind == MaterialKind::Dielectric { m.base_color * m.base_color } else { m.base_color };
        let mut pbr = json!({
            "baseColorFactor": [
                jnum(base.x),
                jnum(base.y),
                jnum(base.z),
                if m.alpha == Alpha::Opaque { 1.0.into() } else { jnum(m.alpha_factor) },
            ],
            "metallicFactor": jnum(metallic),
            // Smooth glass is roughness 0 in glTF.
            "roughnessFactor": jnum(if m.kind == MaterialKind::Dielectric && !m.rough_transmission { 0.0 } else { m.roughness }),
        });
        let maps = &m.maps;
        if let Some(i) = texture_ref(m.base_color_texture, &maps.base_color, "baseColorTexture", &m.name, report)? {
            pbr["baseColorTexture"] = texture_info(i, &maps.base_color, &mut ext_used);
        }
        let (t, map) = (m.metallic_roughness_texture, &maps.metallic_roughness);
        if let Some(i) = texture_ref(t, map, "metallicRoughnessTexture", &m.name, report)? {
            pbr["metallicRoughnessTexture"] = texture_info(i, map, &mut ext_used);
        }
        let mut material = json!({"name": m.name, "pbrMetallicRoughness": pbr});
        match m.alpha {
            Alpha::Opaque => {}
            Alpha::Mask { cutoff } => {
                material["alphaMode"] = "MASK".into();
                material["alphaCutoff"] = jnum(cutoff);
            }
            Alpha::Blend => material["alphaMode"] = "BLEND".into(),
        }
        // Glass whose texture tints each passage fully reads back as this
        // glass, not as Cycles' (which tints by the texture's square root).
        let marked = match m.kind {
            MaterialKind::Conductor | MaterialKind::Diffuse => true,
            MaterialKind::Dielectric => m.base_color_texture.is_some(),
            MaterialKind::Principled => false,
        };
        if marked {
            material["extras"] = json!({ crate::import::gltf::EXPORTED_KIND: m.kind.name() });
        }
        if let Some(i) = texture_ref(m.normal_texture, &maps.normal, "normalTexture", &m.name, report)? {
            let mut info = texture_info(i, &maps.normal, &mut ext_used);
            info["scale"] = jnum(m.normal_scale);
            material["normalTexture"] = info;
        }
        let mut exts = Map::new();
        let peak = m.emission.max_element();
        if peak > 0.0 && m.emission.is_finite() {
            // A power-of-two strength keeps factor * strength exact.
            let strength = if peak > 1.0 { 2f32.powi(peak.log2().ceil() as i32) } else { 1.0 };
            let strength = if m.emission.max_element() / strength > 1.0 { strength * 2.0 } else { strength };
            material["emissiveFactor"] = jvec3(m.emission / strength);
            if strength > 1.0 {
                exts.insert("KHR_materials_emissive_strength".into(), json!({"emissiveStrength": jnum(strength)}));
                use_ext("KHR_materials_emissive_strength", &mut ext_used);
            }
        }
        if let Some(i) = texture_ref(m.emission_texture, &maps.emission, "emissiveTexture", &m.name, report)? {
            material["emissiveTexture"] = texture_info(i, &maps.emission, &mut ext_used);
        }
        if m.kind == MaterialKind::Dielectric {
            exts.insert("KHR_materials_transmission".into(), json!({"transmissionFactor": 1.0}));
            use_ext("KHR_materials_transmission", &mut ext_used);
        }
        if m.kind == MaterialKind::Dielectric || (m.kind == MaterialKind::Principled && m.ior != 1.5) {
            exts.insert("KHR_materials_ior".into(), json!({"ior": jnum(m.ior)}));
            use_ext("KHR_materials_ior", &mut ext_used);
        }
        if m.emission_two_sided {
            material["doubleSided"] = true.into();
        }
        // The principled surface's layers: each extension's factors and its two textures.
        let principled = m.kind == MaterialKind::Principled;
        let specular_textures = m.specular_texture.is_some() || m.specular_tint_texture.is_some();
        let layers: [(bool, &str, Value, &[Slot]); 4] = [
            (
                principled && m.coat > 0.0,
                "KHR_materials_clearcoat",
                json!({"clearcoatFactor": jnum(m.coat), "clearcoatRoughnessFactor": jnum(m.coat_roughness)}),
                &[
                    (m.coat_texture, &maps.coat, "clearcoatTexture"),
                    (m.coat_roughness_texture, &maps.coat_roughness, "clearcoatRoughnessTexture"),
                ],
            ),
            (
                principled && (m.specular != 1.0 || m.specular_tint != Vec3::ONE || specular_textures),
                "KHR_materials_specular",
                json!({"specularFactor": jnum(m.specular), "specularColorFactor": jvec3(m.specular_tint)}),
                &[
                    (m.specular_texture, &maps.specular, "specularTexture"),
                    (m.specular_tint_texture, &maps.specular_tint, "specularColorTexture"),
                ],
            ),
            (
                principled && m.sheen_color != Vec3::ZERO,
                "KHR_materials_sheen",
                json!({"sheenColorFactor": jvec3(m.sheen_color), "sheenRoughnessFactor": jnum(m.sheen_roughness)}),
                &[
                    (m.sheen_color_texture, &maps.sheen_color, "sheenColorTexture"),
                    (m.sheen_roughness_texture, &maps.sheen_roughness, "sheenRoughnessTexture"),
                ],
            ),
            (
                principled && m.transmission > 0.0,
                "KHR_materials_transmission",
                json!({"transmissionFactor": jnum(m.transmission)}),
                &[(m.transmission_texture, &maps.transmission, "transmissionTexture")],
            ),
        ];
        for (used, name, mut ext, slots) in layers {
            if !used {
                continue;
            }
            for &(t, map, key) in slots {
                if let Some(i) = texture_ref(t, map, key, &m.name, report)? {
                    ext[key] = texture_info(i, map, &mut ext_used);
                }
            }
            exts.insert(name.into(), ext);
            use_ext(name, &mut ext_used);
        }
        if let Some(coat) = exts.get_mut("KHR_materials_clearcoat") {
            let (t, map) = (m.coat_normal_texture, &maps.coat_normal);
            if let Some(i) = texture_ref(t, map, "clearcoatNormalTexture", &m.name, report)? {
                let mut info = texture_info(i, map, &mut ext_used);
                info["scale"] = jnum(m.coat_normal_scale);
                coat["clearcoatNormalTexture"] = info;
            }
        }
        let peak = m.absorption.max_element();
        if peak > 0.0 && m.absorption.is_finite() {
            // (1 - colour) / distance, as the importer reads it back (within rounding).
            let distance = 1.0 / peak;
            let color = Vec3::ONE - m.absorption * distance;
            exts.insert(
                "KHR_materials_volume".into(),
                json!({"thicknessFactor": 1.0, "attenuationDistance": jnum(distance), "attenuationColor": jvec3(color)}),
            );
            use_ext("KHR_materials_volume", &mut ext_used);
        }
        if !exts.is_empty() {
            material["extensions"] = exts.into();
        }
        materials.push(material);
    }

    // Meshes, one node each, in scene order (the importer keeps it, so the
    // triangles and the BVH come out the same).
    let mut meshes = Vec::new();
    let mut nodes = Vec::new();
    for mesh in &scene.meshes {
        if mesh.indices.is_empty() || mesh.positions.is_empty() {
            report.notes.push(format!("mesh '{}' is empty; left out", mesh.name));
            continue;
        }
        if mesh.material as usize >= scene.materials.len() {
            return Err(ExportError::Scene(format!("mesh '{}' uses missing material {}", mesh.name, mesh.material)));
        }
        if mesh.indices.iter().flatten().any(|&i| i as usize >= mesh.positions.len()) {
            return Err(ExportError::Scene(format!("mesh '{}' has an index beyond its vertices", mesh.name)));
        }
        let streams = mesh_streams(mesh);
        let pa = bin.floats(bytemuck::cast_slice(&streams.positions), 3, true);
        let na = bin.floats(bytemuck::cast_slice(&streams.normals), 3, false);
        let mut attributes = json!({"POSITION": pa, "NORMAL": na});
        if let Some(uv) = &streams.uvs {
            attributes["TEXCOORD_0"] = bin.floats(bytemuck::cast_slice(uv), 2, false).into();
        }
        if let Some(uv) = &streams.uvs1 {
            attributes["TEXCOORD_1"] = bin.floats(bytemuck::cast_slice(uv), 2, false).into();
        }
        if let Some(c) = &streams.colors {
            attributes["COLOR_0"] = bin.floats(bytemuck::cast_slice(c), 4, false).into();
        }
        let indices = bin.indices(&streams.indices);
        let primitive = json!({"attributes": attributes, "indices": indices, "material": mesh.material, "mode": 4});
        meshes.push(json!({"name": mesh.name, "primitives": [primitive]}));
        nodes.push(json!({"name": mesh.name, "mesh": meshes.len() - 1}));
    }

    // The camera: looks down its node's -z with +y up.
    let c = &scene.camera;
    let (forward, right, up) = camera_frame(c.position, c.look_at, c.up);
    let rotation = Quat::from_mat3(&Mat3::from_cols(right, up, -forward)).normalize();
    let aspect = opts.resolution.map_or(1.0, |(w, h)| w as f32 / h as f32);
    let cameras = json!([{
        "name": "camera",
        "type": "perspective",
        "perspective": {"yfov": jnum(c.vfov_deg.to_radians()), "aspectRatio": jnum(aspect), "znear": 0.001},
    }]);
    let quat = |q: Quat| json!([jnum(q.x), jnum(q.y), jnum(q.z), jnum(q.w)]);
    nodes.push(json!({"name": "camera", "camera": 0, "translation": jvec3(c.position), "rotation": quat(rotation)}));
    if c.aperture_radius > 0.0 {
        report
            .notes
            .push("the camera's aperture and focus distance are in the scene file only (glTF has no thin lens)".into());
    }

    // Punctual lights.
    let mut lights = Vec::new();
    for l in &scene.lights {
        let mut light = json!({"name": l.name, "color": jvec3(l.color), "intensity": jnum(l.intensity)});
        light["type"] = match l.kind {
            LightKind::Point => "point".into(),
            LightKind::Directional => "directional".into(),
            LightKind::Spot { inner_cone_angle, outer_cone_angle } => {
                light["spot"] =
                    json!({"innerConeAngle": jnum(inner_cone_angle), "outerConeAngle": jnum(outer_cone_angle)});
                "spot".into()
            }
        };
        lights.push(light);
        let d = l.direction.normalize_or_zero();
        let rot = if d == Vec3::ZERO { Quat::IDENTITY } else { Quat::from_rotation_arc(-Vec3::Z, d) };
        nodes.push(json!({
            "name": l.name,
            "translation": jvec3(l.position),
            "rotation": quat(rot),
            "extensions": {"KHR_lights_punctual": {"light": lights.len() - 1}},
        }));
    }
    if !lights.is_empty() {
        use_ext("KHR_lights_punctual", &mut ext_used);
    }

    while bin.data.len() % 4 != 0 {
        bin.data.push(0);
    }
    let mut doc = json!({"asset": {"version": "2.0", "generator": "phitrace export"}});
    if !ext_used.is_empty() {
        doc["extensionsUsed"] = ext_used.into();
    }
    doc["scene"] = 0.into();
    doc["scenes"] = json!([{"name": scene.name, "nodes": (0..nodes.len()).collect::<Vec<_>>()}]);
    doc["nodes"] = nodes.into();
    doc["meshes"] = meshes.into();
    if !materials.is_empty() {
        doc["materials"] = materials.into();
    }
    if !textures.is_empty() {
        doc["samplers"] = samplers.into();
        doc["textures"] = textures.into();
        doc["images"] = images.into();
    }
    doc["cameras"] = cameras;
    if !lights.is_empty() {
        doc["extensions"] = json!({"KHR_lights_punctual": {"lights": lights}});
    }
    if !bin.data.is_empty() {
        doc["buffers"] = json!([{"byteLength": bin.data.len()}]);
        doc["bufferViews"] = bin.views.into();
        doc["accessors"] = bin.accessors.into();
    }
    let json = doc.to_string();
    let mut json = json.into_bytes();
    while json.len() % 4 != 0 {
        json.push(b' ');
    }

    let total = 12 + 8 + json.len() + if bin.data.is_empty() { 0 } else { 8 + bin.data.len() };
    let total = u32::try_from(total)
        .map_err(|_| ExportError::Scene("the scene is larger than a .glb can hold (4 GiB)".into()))?;
    let mut out = Vec::with_capacity(total as usize);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&total.to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    if !bin.data.is_empty() {
        out.extend_from_slice(&(bin.data.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin.data);
    }
    Ok(out)
}
