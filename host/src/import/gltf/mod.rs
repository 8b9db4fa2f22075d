//! glTF 2.0 import (`.gltf` with external or `data:` buffers and images,
//! `.glb`).
//!
//! The JSON is parsed by `gltf-json`; everything after that works on the JSON
//! directly, with every index and byte range checked here (the `gltf`
//! crate's wrapper types unwrap on some invalid input, and its validation
//! refuses files that merely require an extension it does not know).
//!
//! Conventions (glTF's, which are the scene's): y-up, metres, CCW front
//! faces, uv (0, 0) = the first texel of the top row. Node transforms are
//! `parent * child`; a mesh used by several nodes is emitted once per node,
//! in world space; a node whose world matrix mirrors (negative determinant)
//! has its triangles' winding reversed, as the spec asks.
//!
//! Materials are read in `material.rs` (docs/materials.md says what
//! renders). doubleSided makes emission two-sided. Missing normals are computed smooth and area-weighted
//! over shared indices (the spec asks for flat normals; smooth is this
//! project's choice). A primitive with an index beyond its vertex count is
//! dropped with a report line; accessors reaching outside their buffer view
//! or buffer are an error.

mod accessor;
mod camera;
mod material;

use super::image::{decode_ldr, sniff, Limits, Rgba8Image};
use super::{
    smooth_normals, Folder, ImportError, ImportOptions, ImportReport, PunctualLight, PunctualLightKind, TriangleBudget,
};
use crate::scene::{unit_normal, Camera, Material, MaterialKind, Mesh, Scene};
use glam::{Mat3, Mat4, Quat, Vec2, Vec3, Vec4};
use gltf::json;
use json::validation::Checked;
use std::collections::HashMap;
use std::io::Read;
use std::path::Path;
use std::rc::Rc;

/// Extensions whose data this importer reads.
const SUPPORTED: &[&str] = &[
    "KHR_materials_clearcoat",
    "KHR_materials_emissive_strength",
    "KHR_materials_ior",
    "KHR_materials_sheen",
    "KHR_materials_specular",
    "KHR_materials_transmission",
    "KHR_materials_volume",
    "KHR_mesh_quantization",
    "KHR_texture_transform",
];
/// Extensions without which the geometry cannot be read.
const UNREADABLE: &[(&str, &str)] = &[
    ("KHR_draco_mesh_compression", "Draco-compressed geometry cannot be decoded"),
    ("EXT_meshopt_compression", "meshopt-compressed buffers cannot be decoded"),
];
/// Deepest node hierarchy accepted (deeper is taken for a cycle).
/// The key of a material's `extras` under which `phitrace export` names a
/// material kind glTF has no word for.
pub const EXPORTED_KIND: &str = "phitrace_material";

const MAX_DEPTH: usize = 256;
/// Most node visits (a node reachable by many paths counts once per path).
const MAX_NODE_VISITS: usize = 1 << 22;
/// Most elements of a sparse accessor without a buffer view (its base is
/// zeros, so no buffer bounds it).
const MAX_SPARSE_ONLY: u64 = 1 << 24;

pub(crate) fn load(path: &Path, opts: &ImportOptions, report: &mut ImportReport) -> Result<Scene, ImportError> {
    let bytes = super::read_input(path, opts.max_file_bytes)?;
    let (json_bytes, bin) = if bytes.starts_with(b"glTF") {
        let (j, b) = split_glb(&bytes, path)?;
        (j, b)
    } else {
        (&bytes[..], None)
    };
    let root =
        json::Root::from_slice(json_bytes).map_err(|e| ImportError::malformed(path, format!("glTF JSON: {e}")))?;
    check_extensions(&root, path, report)?;
    let folder = Folder::of(path)?.with_limits(opts);
    let buffers = load_buffers(&root, path, &folder, bin)?;
    let mut ctx = Ctx {
        path,
        root: &root,
        folder,
        buffers,
        limits: Limits::new(opts),
        triangles: TriangleBudget::new(opts),
        report,
        scene: Scene::default(),
        prims: HashMap::new(),
        mesh_uses: HashMap::new(),
        materials: HashMap::new(),
        images: HashMap::new(),
        textures: HashMap::new(),
        cameras: Vec::new(),
        visits: 0,
    };
    ctx.traverse_scene()?;
    ctx.report_unused();
    let camera = ctx.pick_camera(opts)?;
    let mut scene = std::mem::take(&mut ctx.scene);
    match camera {
        Some((cam, aspect)) => {
            scene.camera = camera::aim(cam, &scene.meshes);
            report.camera_aspect_ratio = aspect;
        }
        None => report.default_camera = true,
    }
    if let Some(s) = scene_of(&root).and_then(|s| root.scenes.get(s)) {
        if let Some(n) = &s.name {
            scene.name = n.clone();
        }
    }
    Ok(scene)
}

/// The JSON chunk and the optional BIN chunk of a `.glb`, every length
/// checked against the file.
fn split_glb<'a>(bytes: &'a [u8], path: &Path) -> Result<(&'a [u8], Option<&'a [u8]>), ImportError> {
    let bad = |m: String| ImportError::malformed(path, format!("GLB: {m}"));
    let u32_at =
        |at: usize| -> Option<u32> { bytes.get(at..at + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])) };
    let version = u32_at(4).ok_or_else(|| bad("truncated header".into()))?;
    let length = u32_at(8).ok_or_else(|| bad("truncated header".into()))? as usize;
    if version != 2 {
        return Err(bad(format!("version {version} is not 2")));
    }
    if length > bytes.len() {
        return Err(bad(format!("header says {length} bytes, the file has {}", bytes.len())));
    }
    if length < 12 {
        return Err(bad(format!("header length {length} is too small")));
    }
    let bytes = &bytes[..length];
    let mut at = 12;
    let mut json = None;
    let mut bin = None;
    let mut chunk = 0;
    while at < bytes.len() {
        let (Some(len), Some(ty)) = (u32_at(at), u32_at(at + 4)) else {
            return Err(bad(format!("chunk {chunk}: truncated chunk header")));
        };
        let len = len as usize;
        let start = at + 8;
        if start > bytes.len() || len > bytes.len() - start {
            return Err(bad(format!(
                "chunk {chunk} claims {len} bytes, but only {} remain",
                bytes.len().saturating_sub(start)
            )));
        }
        let data = &bytes[start..start + len];
        match &ty.to_le_bytes() {
            b"JSON" if chunk == 0 => json = Some(data),
            b"BIN\0" if chunk == 1 => bin = Some(data),
            _ if chunk == 0 => return Err(bad("the first chunk is not JSON".into())),
            _ => {} // Unknown chunks are skipped, as the spec asks.
        }
        at = start + len;
        chunk += 1;
    }
    let json = json.ok_or_else(|| bad("no JSON chunk".into()))?;
    Ok((json, bin))
}

/// Report unsupported extensions; refuse those that make the data unreadable.
fn check_extensions(root: &json::Root, path: &Path, report: &mut ImportReport) -> Result<(), ImportError> {
    for ext in &root.extensions_required {
        if let Some((_, why)) = UNREADABLE.iter().find(|(n, _)| n == ext) {
            return Err(ImportError::UnsupportedExtension { path: path.to_path_buf(), extension: ext.clone(), why });
        }
    }
    let mut seen: Vec<&String> = Vec::new();
    for ext in root.extensions_used.iter().chain(&root.extensions_required) {
        if seen.contains(&ext) || SUPPORTED.contains(&ext.as_str()) {
            continue;
        }
        seen.push(ext);
        let required = root.extensions_required.contains(ext);
        if ext == "KHR_lights_punctual" {
            continue; // Reported per light.
        }
        if required {
            report.ignore(format!(
                "extension {ext}: required but not supported; imported without it (the result may differ)"
            ));
        } else {
            report.ignore(format!("extension {ext}: not supported, ignored"));
        }
    }
    Ok(())
}

/// The buffers' bytes: the GLB BIN chunk, `data:` URIs, or files inside the
/// scene folder; each at least its `byteLength`, cut to it.
fn load_buffers(
    root: &json::Root,
    path: &Path,
    folder: &Folder,
    bin: Option<&[u8]>,
) -> Result<Vec<Vec<u8>>, ImportError> {
    let mut out = Vec::with_capacity(root.buffers.len());
    for (i, b) in root.buffers.iter().enumerate() {
        let what = match &b.name {
            Some(n) => format!("buffer {i} '{n}'"),
            None => format!("buffer {i}"),
        };
        let need = b.byte_length.0;
        let data = match &b.uri {
            None => {
                let bin = bin.ok_or_else(|| {
                    ImportError::malformed(path, format!("{what} has no URI and there is no GLB BIN chunk"))
                })?;
                if (bin.len() as u64) < need {
                    return Err(ImportError::malformed(
                        path,
                        format!("{what}: byteLength {need} exceeds the BIN chunk ({} bytes)", bin.len()),
                    ));
                }
                bin[..need as usize].to_vec()
            }
            Some(uri) => {
                let data = read_uri(uri, path, folder, Some(need), &what)?;
                if (data.len() as u64) < need {
                    return Err(ImportError::malformed(
                        path,
                        format!("{what}: byteLength {need}, but '{}' holds {} bytes", short(uri), data.len()),
                    ));
                }
                data
            }
        };
        out.push(data);
    }
    Ok(out)
}

/// A URI for messages: data URIs cut short.
fn short(uri: &str) -> String {
    if uri.len() > 48 {
        format!("{}...", &uri[..uri.char_indices().nth(40).map_or(uri.len(), |(i, _)| i)])
    } else {
        uri.to_string()
    }
}

/// The bytes behind a URI: a `data:` URI, or a relative (percent-encoded)
/// path inside the scene folder. `limit` bounds what is read from a file.
fn read_uri(uri: &str, path: &Path, folder: &Folder, limit: Option<u64>, what: &str) -> Result<Vec<u8>, ImportError> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let Some((head, data)) = rest.split_once(',') else {
            return Err(ImportError::malformed(path, format!("{what}: malformed data URI")));
        };
        return if head.ends_with(";base64") {
            base64_decode(data)
                .ok_or_else(|| ImportError::malformed(path, format!("{what}: invalid base64 in data URI")))
        } else {
            Ok(percent_decode(data).into_bytes())
        };
    }
    if let Some(colon) = uri.find(':') {
        let scheme = &uri[..colon];
        if scheme.len() > 1
            && !scheme.contains('/')
            && scheme.chars().all(|c| c.is_ascii_alphanumeric() || "+.-".contains(c))
        {
            return Err(ImportError::malformed(
                path,
                format!("{what}: URI scheme '{scheme}:' is not supported (only relative paths and data: URIs)"),
            ));
        }
    }
    let reference = percent_decode(uri);
    let file = folder.resolve(&reference)?;
    let f = super::open_input(&file, folder.max_file_bytes)?;
    let mut data = Vec::new();
    match limit {
        Some(n) => f.take(n).read_to_end(&mut data),
        None => (&f).read_to_end(&mut data),
    }
    .map_err(|e| ImportError::io(&file, e))?;
    Ok(data)
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            let hex = std::str::from_utf8(&b[i + 1..i + 3]).ok();
            if let Some(v) = hex.and_then(|h| u8::from_str_radix(h, 16).ok()) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Standard base64 (RFC 4648), padding optional, whitespace skipped.
fn base64_decode(s: &str) -> Option<Vec<u8>> {
    let mut out = Vec::with_capacity(s.len() / 4 * 3 + 3);
    let mut acc = 0u32;
    let mut bits = 0;
    let mut ended = false;
    for c in s.bytes() {
        let v = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            b'=' => {
                ended = true;
                continue;
            }
            b' ' | b'\n' | b'\r' | b'\t' => continue,
            _ => return None,
        };
        if ended {
            return None;
        }
        acc = (acc << 6) | v as u32;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    Some(out)
}

fn scene_of(root: &json::Root) -> Option<usize> {
    match &root.scene {
        Some(s) => Some(s.value()),
        None if !root.scenes.is_empty() => Some(0),
        None => None,
    }
}

/// A primitive converted once, in its mesh's local space.
struct LocalPrim {
    name: String,
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    uvs: Option<Vec<Vec2>>,
    uvs1: Option<Vec<Vec2>>,
    colors: Option<Vec<Vec4>>,
    tangents: Option<Vec<Vec4>>,
    indices: Vec<[u32; 3]>,
    material: u32,
}

/// A camera met in the hierarchy.
struct CameraUse {
    camera: usize,
    node: usize,
    world: Mat4,
}

struct Ctx<'a> {
    path: &'a Path,
    root: &'a json::Root,
    folder: Folder,
    buffers: Vec<Vec<u8>>,
    limits: Limits,
    triangles: TriangleBudget,
    report: &'a mut ImportReport,
    scene: Scene,
    /// (mesh, primitive) -> the converted primitive, or None where dropped.
    prims: HashMap<(usize, usize), Option<Rc<LocalPrim>>>,
    /// How many instances of each mesh were emitted so far.
    mesh_uses: HashMap<usize, usize>,
    /// glTF material (None = the default material) -> scene material.
    materials: HashMap<Option<usize>, u32>,
    /// Decoded images (None where the image was not decodable and reported).
    images: HashMap<usize, Option<Rc<Rgba8Image>>>,
    /// (glTF image, sRGB) -> scene texture: colour data (sRGB) or linear
    /// data (metallic-roughness, normal maps).
    textures: HashMap<(usize, bool), Option<u32>>,
    cameras: Vec<CameraUse>,
    visits: usize,
}

fn mode_name(m: json::mesh::Mode) -> &'static str {
    use json::mesh::Mode::*;
    match m {
        Points => "POINTS",
        Lines => "LINES",
        LineLoop => "LINE_LOOP",
        LineStrip => "LINE_STRIP",
        Triangles => "TRIANGLES",
        TriangleStrip => "TRIANGLE_STRIP",
        TriangleFan => "TRIANGLE_FAN",
    }
}

impl<'a> Ctx<'a> {
    fn err(&self, m: String) -> ImportError {
        ImportError::malformed(self.path, m)
    }

    fn traverse_scene(&mut self) -> Result<(), ImportError> {
        let roots: Vec<usize> = match scene_of(self.root) {
            Some(s) => {
                let scene = self.root.scenes.get(s).ok_or_else(|| self.err(format!("scene {s} does not exist")))?;
                if self.root.scenes.len() > 1 {
                    self.report
                        .ignore(format!("{} other scenes: only scene {s} is imported", self.root.scenes.len() - 1));
                }
                scene.nodes.iter().map(|n| n.value()).collect()
            }
            None => {
                // No scenes: every node that is nobody's child.
                let mut child = vec![false; self.root.nodes.len()];
                for n in &self.root.nodes {
                    for c in n.children.iter().flatten() {
                        if let Some(f) = child.get_mut(c.value()) {
                            *f = true;
                        }
                    }
                }
                if !self.root.nodes.is_empty() {
                    self.report.ignore("no scene in file: importing every root node");
                }
                (0..self.root.nodes.len()).filter(|&i| !child[i]).collect()
            }
        };
        let mut path = Vec::new();
        for n in roots {
            self.visit(n, Mat4::IDENTITY, &mut path)?;
        }
        if !self.root.animations.is_empty() {
            self.report
                .ignore(format!("{} animations: not supported, the rest pose is imported", self.root.animations.len()));
        }
        Ok(())
    }

    fn node_label(&self, i: usize) -> String {
        match self.root.nodes.get(i).and_then(|n| n.name.as_deref()) {
            Some(n) => format!("node {i} '{n}'"),
            None => format!("node {i}"),
        }
    }

    fn visit(&mut self, index: usize, parent: Mat4, path: &mut Vec<usize>) -> Result<(), ImportError> {
        let root = self.root;
        let node = root.nodes.get(index).ok_or_else(|| self.err(format!("node {index} does not exist")))?;
        if path.contains(&index) {
            return Err(
                self.err(format!("{} is its own ancestor (a cycle in the node hierarchy)", self.node_label(index)))
            );
        }
        if path.len() >= MAX_DEPTH {
            return Err(self.err(format!("the node hierarchy is deeper than {MAX_DEPTH}")));
        }
        self.visits += 1;
        if self.visits > MAX_NODE_VISITS {
            return Err(self.err(format!("more than {MAX_NODE_VISITS} node instances (nodes shared by many parents)")));
        }
        let local = match node.matrix {
            Some(m) => Mat4::from_cols_array(&m),
            None => {
                let t = Vec3::from_array(node.translation.unwrap_or([0.0; 3]));
                let r = node.rotation.map_or([0.0, 0.0, 0.0, 1.0], |q| q.0);
                let s = Vec3::from_array(node.scale.unwrap_or([1.0; 3]));
                let q = Quat::from_array(r);
                let q = if q.length_squared() > 0.0 { q.normalize() } else { Quat::IDENTITY };
                Mat4::from_scale_rotation_translation(s, q, t)
            }
        };
        let world = parent * local;
        if !world.is_finite() {
            return Err(self.err(format!("{}: non-finite transform", self.node_label(index))));
        }
        if let Some(c) = node.camera {
            self.cameras.push(CameraUse { camera: c.value(), node: index, world });
        }
        if let Some(l) = node.extensions.as_ref().and_then(|e| e.khr_lights_punctual.as_ref()) {
            self.light(l.light.value(), index, world);
        }
        if let Some(m) = node.mesh {
            if node.skin.is_some() {
                self.report.ignore(format!(
                    "{}: skin ignored, the mesh is imported unskinned at the node's transform",
                    self.node_label(index)
                ));
            }
            self.instance(m.value(), world)?;
        }
        path.push(index);
        for c in node.children.iter().flatten() {
            self.visit(c.value(), world, path)?;
        }
        path.pop();
        Ok(())
    }

    fn light(&mut self, light: usize, node: usize, world: Mat4) {
        let Some(l) = self
            .root
            .extensions
            .as_ref()
            .and_then(|e| e.khr_lights_punctual.as_ref())
            .and_then(|k| k.lights.get(light))
        else {
            self.report.ignore(format!("{}: light {light} does not exist", self.node_label(node)));
            return;
        };
        use json::extensions::scene::khr_lights_punctual::Type;
        let kind = match l.type_ {
            Checked::Valid(Type::Point) => PunctualLightKind::Point,
            Checked::Valid(Type::Directional) => PunctualLightKind::Directional,
            Checked::Valid(Type::Spot) => {
                let (inner, outer) = l
                    .spot
                    .as_ref()
                    .map_or((0.0, std::f32::consts::FRAC_PI_4), |s| (s.inner_cone_angle, s.outer_cone_angle));
                PunctualLightKind::Spot { inner_cone_angle: inner, outer_cone_angle: outer }
            }
            Checked::Invalid => {
                self.report.ignore(format!("{}: light {light} has an invalid type", self.node_label(node)));
                return;
            }
        };
        let name = l.name.clone().unwrap_or_else(|| format!("light {light}"));
        let p = PunctualLight {
            name: name.clone(),
            kind,
            color: Vec3::from_array(l.color),
            intensity: l.intensity,
            position: world.transform_point3(Vec3::ZERO),
            direction: world.transform_vector3(-Vec3::Z).normalize_or_zero(),
            range: l.range,
        };
        let (what, unit) = match kind {
            PunctualLightKind::Point => ("point".to_string(), "cd"),
            PunctualLightKind::Spot { inner_cone_angle, outer_cone_angle } => (
                format!("spot, cone {:.1}..{:.1} deg", inner_cone_angle.to_degrees(), outer_cone_angle.to_degrees()),
                "cd",
            ),
            PunctualLightKind::Directional => ("directional".to_string(), "lux"),
        };
        self.report.import(format!(
            "light '{name}' ({what}, {} {unit}, colour {:?}, at {:?} towards {:?})",
            p.intensity,
            p.color.to_array(),
            p.position.to_array(),
            p.direction.to_array()
        ));
        if let Some(range) = p.range {
            self.report.ignore(format!(
                "light '{name}': range {range} m ignored, the light follows the inverse-square law to any distance"
            ));
        }
        self.report.lights.push(p);
    }

    /// Emit every primitive of mesh `mesh` transformed by `world`.
    fn instance(&mut self, mesh: usize, world: Mat4) -> Result<(), ImportError> {
        let root = self.root;
        let m = root.meshes.get(mesh).ok_or_else(|| self.err(format!("mesh {mesh} does not exist")))?;
        let k = {
            let u = self.mesh_uses.entry(mesh).or_insert(0);
            *u += 1;
            *u
        };
        let normal_matrix = Mat3::from_mat4(world).inverse().transpose();
        let flip = world.determinant() < 0.0;
        for p in 0..m.primitives.len() {
            let prim = match self.prims.get(&(mesh, p)) {
                Some(c) => c.clone(),
                None => {
                    let c = self.convert_primitive(mesh, p)?.map(Rc::new);
                    self.prims.insert((mesh, p), c.clone());
                    c
                }
            };
            let Some(prim) = prim else { continue };
            self.triangles.take(prim.indices.len(), self.path)?;
            let name = if k > 1 { format!("{} (instance {k})", prim.name) } else { prim.name.clone() };
            // An identity transform copies the data as it is (no rounding,
            // and -0.0 stays -0.0), so that a scene written by `export`
            // reads back bit for bit.
            let identity = world == Mat4::IDENTITY;
            let normals = prim
                .normals
                .iter()
                .map(|&n| {
                    if identity {
                        return n;
                    }
                    let t = unit_normal(normal_matrix * n);
                    if t == Vec3::ZERO {
                        Vec3::Y
                    } else {
                        t
                    }
                })
                .collect();
            // Tangents turn with the surface; a mirroring transform flips
            // the bitangent's sign (cross(n, t) turns the other way).
            let tangents = prim.tangents.as_ref().map(|ts| {
                if identity {
                    return ts.clone();
                }
                let (linear, sign) = (Mat3::from_mat4(world), if flip { -1.0 } else { 1.0 });
                ts.iter().map(|t| (linear * t.truncate()).normalize_or_zero().extend(t.w * sign)).collect()
            });
            let positions = if identity {
                prim.positions.clone()
            } else {
                prim.positions.iter().map(|p| world.transform_point3(*p)).collect()
            };
            self.scene.meshes.push(Mesh {
                name,
                positions,
                normals: Some(normals),
                uvs: prim.uvs.clone(),
                uvs1: prim.uvs1.clone(),
                colors: prim.colors.clone(),
                tangents,
                indices: if flip {
                    prim.indices.iter().map(|t| [t[0], t[2], t[1]]).collect()
                } else {
                    prim.indices.clone()
                },
                material: prim.material,
            });
        }
        Ok(())
    }

    /// Convert a primitive to local space; `None` (with a report line) where
    /// it is not imported.
    fn convert_primitive(&mut self, mesh: usize, p: usize) -> Result<Option<LocalPrim>, ImportError> {
        let root = self.root;
        let m = &root.meshes[mesh];
        let prim = &m.primitives[p];
        let label = match &m.name {
            Some(n) => format!("mesh '{n}'"),
            None => format!("mesh {mesh}"),
        };
        let mesh_name = m.name.clone().unwrap_or_else(|| format!("mesh {mesh}"));
        let name = if m.primitives.len() > 1 { format!("{mesh_name} primitive {p}") } else { mesh_name };
        let what = format!("{label} primitive {p}");
        let mode = match prim.mode {
            Checked::Valid(m) => m,
            Checked::Invalid => {
                self.report.ignore(format!("{what}: invalid mode"));
                return Ok(None);
            }
        };
        use json::mesh::Mode;
        if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
            self.report.ignore(format!("{what}: mode {} is not triangles", mode_name(mode)));
            return Ok(None);
        }
        if prim.extensions.is_some() {
            // No primitive extension is read (Draco is refused up front).
        }
        if prim.targets.as_ref().is_some_and(|t| !t.is_empty()) {
            self.report.ignore(format!("{what}: morph targets ignored (the base shape is imported)"));
        }
        let mut position = None;
        let mut normal = None;
        let mut uv = None;
        let mut uv1 = None;
        let mut color = None;
        let mut tangent = None;
        for (sem, acc) in &prim.attributes {
            use json::mesh::Semantic;
            match sem {
                Checked::Valid(Semantic::Positions) => position = Some(acc.value()),
                Checked::Valid(Semantic::Normals) => normal = Some(acc.value()),
                Checked::Valid(Semantic::TexCoords(0)) => uv = Some(acc.value()),
                Checked::Valid(Semantic::TexCoords(1)) => uv1 = Some(acc.value()),
                Checked::Valid(Semantic::TexCoords(n)) => {
                    self.report.ignore(format!("{what}: TEXCOORD_{n} ignored (TEXCOORD_0 and _1 are used)"))
                }
                Checked::Valid(Semantic::Tangents) => tangent = Some(acc.value()),
                Checked::Valid(Semantic::Colors(0)) => color = Some(acc.value()),
                Checked::Valid(Semantic::Colors(n)) => {
                    self.report.ignore(format!("{what}: COLOR_{n} ignored (COLOR_0 is used, as in Blender)"))
                }
                Checked::Valid(_) => {}
                Checked::Invalid => self.report.ignore(format!("{what}: an attribute with an unknown name ignored")),
            }
        }
        let Some(position) = position else {
            self.report.ignore(format!("{what}: no POSITION attribute, skipped"));
            return Ok(None);
        };
        let (pos, _) = self.read_floats(position, &[3], &format!("{what} POSITION"))?;
        let positions: Vec<Vec3> = pos.chunks_exact(3).map(Vec3::from_slice).collect();
        let n = positions.len();
        let raw: Vec<u32> = match prim.indices {
            Some(i) => self.read_indices(i.value(), &format!("{what} indices"))?,
            None => (0..n as u32).collect(),
        };
        let mut indices: Vec<[u32; 3]> = match mode {
            Mode::Triangles => {
                if raw.len() % 3 != 0 {
                    self.report
                        .ignore(format!("{what}: {} trailing indices do not make a triangle, ignored", raw.len() % 3));
                }
                raw.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect()
            }
            Mode::TriangleStrip => (0..raw.len().saturating_sub(2))
                .map(|i| if i % 2 == 0 { [raw[i], raw[i + 1], raw[i + 2]] } else { [raw[i + 1], raw[i], raw[i + 2]] })
                .collect(),
            _ => (1..raw.len().saturating_sub(1)).map(|i| [raw[0], raw[i], raw[i + 1]]).collect(),
        };
        if let Some(bad) = indices.iter().flatten().find(|&&i| i as usize >= n) {
            self.report.ignore(format!("{what}: index {bad} is beyond the vertex count {n}; primitive dropped"));
            return Ok(None);
        }
        if mode != Mode::Triangles {
            self.report.import(format!("{what}: {} converted to triangles", mode_name(mode)));
        }
        // Drop nothing else: degenerate triangles are harmless.
        indices.shrink_to_fit();
        let normals = match normal {
            Some(a) => {
                let (v, _) = self.read_floats(a, &[3], &format!("{what} NORMAL"))?;
                if v.len() / 3 != n {
                    return Err(self.err(format!("{what}: NORMAL has {} entries for {n} positions", v.len() / 3)));
                }
                let v: Vec<Vec3> = v.chunks_exact(3).map(Vec3::from_slice).collect();
                if v.iter().any(|n| !n.is_finite() || n.length_squared() < 1e-12) {
                    self.report.ignore(format!(
                        "{what}: NORMAL has non-finite or zero normals; smooth normals computed instead"
                    ));
                    smooth_normals(&positions, &indices)
                } else {
                    v.into_iter().map(unit_normal).collect()
                }
            }
            None => {
                self.report.import(format!("{what}: no normals, smooth normals computed"));
                smooth_normals(&positions, &indices)
            }
        };
        let uvs = self.texcoords(uv, n, &what, 0)?;
        let uvs1 = self.texcoords(uv1, n, &what, 1)?;
        let colors = match color {
            Some(a) => Some(self.colors(a, n, &what)?),
            None => None,
        };
        let tangents = match tangent {
            Some(a) => {
                let (v, _) = self.read_floats(a, &[4], &format!("{what} TANGENT"))?;
                if v.len() / 4 != n {
                    return Err(self.err(format!("{what}: TANGENT has {} entries for {n} positions", v.len() / 4)));
                }
                if v.iter().any(|c| !c.is_finite()) {
                    return Err(self.err(format!("{what}: TANGENT has non-finite values")));
                }
                Some(
                    v.chunks_exact(4)
                        .map(|t| Vec4::new(t[0], t[1], t[2], if t[3] < 0.0 { -1.0 } else { 1.0 }))
                        .collect(),
                )
            }
            None => None,
        };
        let material = self.material(prim.material.map(|m| m.value()))?;
        Ok(Some(LocalPrim { name, positions, normals, uvs, uvs1, colors, tangents, indices, material }))
    }

    /// Texture coordinate set `set` of a primitive of `n` vertices from
    /// accessor `a`, if there is one.
    fn texcoords(&self, a: Option<usize>, n: usize, what: &str, set: u32) -> Result<Option<Vec<Vec2>>, ImportError> {
        let Some(a) = a else { return Ok(None) };
        let (v, _) = self.read_floats(a, &[2], &format!("{what} TEXCOORD_{set}"))?;
        if v.len() / 2 != n {
            return Err(self.err(format!("{what}: TEXCOORD_{set} has {} entries for {n} positions", v.len() / 2)));
        }
        Ok(Some(v.chunks_exact(2).map(Vec2::from_slice).collect()))
    }

    /// `COLOR_0` of a primitive of `n` vertices from accessor `a`: RGB or
    /// RGBA (alpha 1), float or normalized unsigned bytes or shorts, as
    /// glTF allows; linear, as glTF stores it.
    fn colors(&self, a: usize, n: usize, what: &str) -> Result<Vec<Vec4>, ImportError> {
        let label = format!("{what} COLOR_0 (accessor {a})");
        if let Some(acc) = self.root.accessors.get(a) {
            use json::accessor::ComponentType::{F32, U16, U8};
            let allowed = match acc.component_type {
                Checked::Valid(json::accessor::GenericComponentType(F32)) => true,
                Checked::Valid(json::accessor::GenericComponentType(U8 | U16)) => acc.normalized,
                _ => false,
            };
            if !allowed {
                return Err(self.err(format!("{label}: must be float or normalized unsigned byte or short")));
            }
        }
        let (v, d) = self.read_floats(a, &[3, 4], &format!("{what} COLOR_0"))?;
        if v.len() / d != n {
            return Err(self.err(format!("{what}: COLOR_0 has {} entries for {n} positions", v.len() / d)));
        }
        if v.iter().any(|c| !c.is_finite()) {
            return Err(self.err(format!("{what}: COLOR_0 has non-finite values")));
        }
        Ok(v.chunks_exact(d).map(|c| Vec4::new(c[0], c[1], c[2], if d == 4 { c[3] } else { 1.0 })).collect())
    }

    fn report_unused(&mut self) {
        if !self.root.skins.is_empty() {
            self.report.ignore(format!("{} skins: skinning is not supported", self.root.skins.len()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_and_percent_decoding() {
        assert_eq!(base64_decode("aGVsbG8=").unwrap(), b"hello");
        assert_eq!(base64_decode("aGVsbG8").unwrap(), b"hello");
        assert_eq!(base64_decode("AAEC\n/w==").unwrap(), [0, 1, 2, 255]);
        assert!(base64_decode("a@b").is_none());
        assert!(base64_decode("aG=Vs").is_none());
        assert_eq!(percent_decode("my%20file.png"), "my file.png");
        assert_eq!(percent_decode("100%"), "100%");
        assert_eq!(percent_decode("%zz%4"), "%zz%4");
    }

    #[test]
    fn glb_chunks_are_bounds_checked() {
        let p = Path::new("t.glb");
        let mut g = b"glTF".to_vec();
        g.extend_from_slice(&2u32.to_le_bytes());
        g.extend_from_slice(&28u32.to_le_bytes());
        g.extend_from_slice(&8u32.to_le_bytes());
        g.extend_from_slice(b"JSON");
        g.extend_from_slice(b"{}      ");
        let (j, b) = split_glb(&g, p).unwrap();
        assert_eq!(j, b"{}      ");
        assert!(b.is_none());
        let mut bad = g.clone();
        bad[12..16].copy_from_slice(&9u32.to_le_bytes());
        assert!(split_glb(&bad, p).is_err());
        let mut bad = g.clone();
        bad[8..12].copy_from_slice(&3u32.to_le_bytes());
        assert!(split_glb(&bad, p).is_err());
        assert!(split_glb(&g[..20], p).is_err());
    }
}
