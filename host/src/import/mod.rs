//! Scene import: glTF 2.0 (`.gltf`, `.glb`), Wavefront OBJ + MTL (`.obj`) and
//! equirectangular environment maps (`.hdr`, `.exr`).
//!
//! Every importer produces the import-side [`Scene`] in its conventions:
//! y-up, right-handed, metres, linear Rec.709 RGB, counter-clockwise front
//! faces, and texture coordinates with (0, 0) at the first texel of the top
//! row (glTF's convention; OBJ's `vt` v coordinate is flipped, v' = 1 - v).
//! Meshes are emitted in world space: node transforms are baked in and a mesh
//! used by several glTF nodes is copied once per node.
//!
//! Untrusted input never panics and never allocates without a bound: buffer
//! and accessor ranges are checked before reading, image sizes are checked
//! from their headers before decoding (at most [`ImportOptions::max_texture_size`]
//! texels a side, at most [`ImportOptions::texture_memory_budget`] bytes of
//! decoded texels in all), and the number of emitted triangles is bounded by
//! [`ImportOptions::max_triangles`]. Files referenced by a scene (buffers,
//! images, MTL libraries) must lie inside the scene file's folder.
//!
//! What is not imported is listed, with the reason, in
//! [`ImportReport::ignored`]; nothing is dropped silently.

pub mod gltf;
pub mod image;
mod mtl;
mod obj;

use crate::scene::{Camera, Light, LightKind, Mesh, Scene, Texture};
use glam::Vec3;
use std::path::{Component, Path, PathBuf};
use thiserror::Error;

/// Largest texture (and environment map) side accepted by default, texels.
pub const MAX_TEXTURE_SIZE: u32 = 16384;
/// Default budget for decoded texels, bytes (4 GiB: one 16384 x 16384 float
/// map or sixteen 8-bit ones).
pub const TEXTURE_MEMORY_BUDGET: u64 = 4 << 30;
/// Default bound on the number of triangles a scene may produce after
/// instancing.
pub const MAX_TRIANGLES: u64 = 200_000_000;
/// Largest magnitude of a vertex coordinate accepted (1e18): beyond it,
/// the BVH's surface areas and the triangle test's products overflow `f32`.
pub const MAX_COORDINATE: f32 = 1e18;

/// Largest file read by default (4 GiB), whatever it is: a scene, a buffer,
/// a texture, an environment map. Checked from the file's size before
/// reading, and again while reading (a file may grow).
pub const MAX_FILE_BYTES: u64 = 4 << 30;

/// The report line of a model without a camera (its bounding box framed
/// instead); the command line prints the scene loader's line instead,
/// which says what to set and is left out where a camera is given.
pub const NO_CAMERA: &str = "no camera in file: framing the bounding box";

/// How to import a scene.
#[derive(Clone, Debug)]
pub struct ImportOptions {
    /// The glTF camera to use: its index in the file's `cameras` array, the
    /// camera's name, or the name of a node that carries a camera. `None`
    /// takes the first perspective camera met in the scene's node hierarchy
    /// (depth first, in file order). Ignored for OBJ (which has no cameras).
    pub camera: Option<String>,
    /// Largest accepted image width or height, texels; larger images are
    /// refused (from their header, before decoding).
    pub max_texture_size: u32,
    /// Budget for all decoded images together, bytes (4 per texel for 8-bit
    /// images, 16 per texel for float maps); an image that would exceed it is
    /// refused before decoding.
    pub texture_memory_budget: u64,
    /// Most triangles the scene may hold after instancing.
    pub max_triangles: u64,
    /// Largest file read, bytes; only regular files are read at all.
    pub max_file_bytes: u64,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            camera: None,
            max_texture_size: MAX_TEXTURE_SIZE,
            texture_memory_budget: TEXTURE_MEMORY_BUDGET,
            max_triangles: MAX_TRIANGLES,
            max_file_bytes: MAX_FILE_BYTES,
        }
    }
}

/// What an import did and did not take from the file.
#[derive(Clone, Debug, Default)]
pub struct ImportReport {
    /// One line per imported item (meshes, materials, textures, camera).
    pub imported: Vec<String>,
    /// One line per item not imported (or imported approximately), with the
    /// reason, e.g. "mesh 'x' primitive 2: mode LINES is not triangles".
    pub ignored: Vec<String>,
    /// KHR_lights_punctual lights found in the scene, in world space; they
    /// are also in [`Scene::lights`] (and listed in `imported`).
    pub lights: Vec<PunctualLight>,
    /// The imported camera's `aspectRatio` (width / height), where the file
    /// gives one. Informative: the image size decides the real aspect.
    pub camera_aspect_ratio: Option<f32>,
    /// True when the file had no usable camera and [`Scene::camera`] is a
    /// default one framing the bounding box.
    pub default_camera: bool,
}

impl ImportReport {
    pub(crate) fn ignore(&mut self, line: impl Into<String>) {
        self.ignored.push(line.into());
    }
    pub(crate) fn import(&mut self, line: impl Into<String>) {
        self.imported.push(line.into());
    }
}

/// A KHR_lights_punctual light, converted to world space.
#[derive(Clone, Debug, PartialEq)]
pub struct PunctualLight {
    pub name: String,
    pub kind: PunctualLightKind,
    /// Linear RGB colour (multiplies `intensity`).
    pub color: Vec3,
    /// Luminous intensity in candela (lm/sr) for point and spot lights,
    /// illuminance in lux (lm/m^2) for directional lights. glTF stores these
    /// units already, so the value is the file's.
    pub intensity: f32,
    /// World-space position (unused for directional lights), metres.
    pub position: Vec3,
    /// World-space unit direction the light points to (the node's -Z),
    /// for spot and directional lights.
    pub direction: Vec3,
    /// Distance beyond which the light has no effect, metres; `None` is
    /// infinite.
    pub range: Option<f32>,
}

impl PunctualLight {
    /// The scene's form of this light (the range is dropped: the renderer's
    /// lights follow the inverse-square law to any distance).
    pub fn to_scene_light(&self) -> Light {
        let kind = match self.kind {
            PunctualLightKind::Point => LightKind::Point,
            PunctualLightKind::Spot { inner_cone_angle, outer_cone_angle } => {
                LightKind::Spot { inner_cone_angle, outer_cone_angle }
            }
            PunctualLightKind::Directional => LightKind::Directional,
        };
        Light {
            name: self.name.clone(),
            kind,
            color: self.color,
            intensity: self.intensity,
            position: self.position,
            direction: self.direction,
        }
    }
}

/// The kind of a [`PunctualLight`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PunctualLightKind {
    Point,
    /// Cone angles from the spot direction, radians.
    Spot {
        inner_cone_angle: f32,
        outer_cone_angle: f32,
    },
    Directional,
}

/// Why an import failed. Every message names the file and the problem.
#[derive(Debug, Error)]
pub enum ImportError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: '{reference}' not found (looked for {})", file.display(), resolved.display())]
    NotFound {
        /// The scene (or MTL) file that refers to the missing file.
        file: PathBuf,
        /// The reference as written in the file.
        reference: String,
        resolved: PathBuf,
    },
    #[error("{}: '{reference}' lies outside the scene folder {}", file.display(), folder.display())]
    PathEscapes { file: PathBuf, reference: String, folder: PathBuf },
    #[error("{}: unknown file type (scenes: .gltf, .glb, .obj; environment maps: .hdr, .exr)", path.display())]
    UnknownFormat { path: PathBuf },
    #[error("{}: {message}", path.display())]
    Malformed { path: PathBuf, message: String },
    #[error("{}: {what} is {width} x {height} texels; at most {max} x {max} are supported", path.display())]
    ImageTooLarge { path: PathBuf, what: String, width: u64, height: u64, max: u32 },
    #[error("{}: {what} needs {needed} bytes of texels, which exceeds the texture memory budget ({left} of {budget} bytes left)", path.display())]
    MemoryBudget { path: PathBuf, what: String, needed: u64, left: u64, budget: u64 },
    #[error("{}: the scene has more than {max} triangles (the import limit)", path.display())]
    TooManyTriangles { path: PathBuf, max: u64 },
    #[error("{}: mesh '{mesh}': vertex {vertex} has a non-finite position", path.display())]
    NonFinite { path: PathBuf, mesh: String, vertex: usize },
    #[error("{}: mesh '{mesh}': vertex {vertex} has a coordinate of {value:e}, beyond the {max:e} the renderer supports", path.display(), max = MAX_COORDINATE)]
    CoordinateTooLarge { path: PathBuf, mesh: String, vertex: usize, value: f32 },
    #[error("{}: required extension {extension} is not supported ({why})", path.display())]
    UnsupportedExtension { path: PathBuf, extension: String, why: &'static str },
    #[error("{}: camera '{wanted}' not found; the file has {available}", path.display())]
    CameraNotFound { path: PathBuf, wanted: String, available: String },
    #[error("{}: not a regular file (it is {kind}); only files are read", path.display())]
    NotAFile { path: PathBuf, kind: &'static str },
    #[error("{}: {size} bytes is more than the {limit} bytes a file may have (the import limit)", path.display())]
    FileTooLarge { path: PathBuf, size: u64, limit: u64 },
}

impl ImportError {
    pub(crate) fn malformed(path: &Path, message: impl Into<String>) -> Self {
        ImportError::Malformed { path: path.to_path_buf(), message: message.into() }
    }
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        ImportError::Io { path: path.to_path_buf(), source }
    }
}

/// Open `path` for reading if it is a regular file (links followed) of at
/// most `limit` bytes: never a device, a pipe, a socket or a directory,
/// which could be endless or block.
pub fn open_input(path: &Path, limit: u64) -> Result<std::fs::File, ImportError> {
    use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
    // Non-blocking, so that opening a pipe cannot wait for a writer; a
    // regular file reads the same either way.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| ImportError::io(path, e))?;
    let meta = file.metadata().map_err(|e| ImportError::io(path, e))?;
    let t = meta.file_type();
    let kind = if t.is_file() {
        None
    } else if t.is_dir() {
        Some("a directory")
    } else if t.is_char_device() {
        Some("a character device")
    } else if t.is_block_device() {
        Some("a block device")
    } else if t.is_fifo() {
        Some("a pipe")
    } else if t.is_socket() {
        Some("a socket")
    } else {
        Some("not a file")
    };
    if let Some(kind) = kind {
        return Err(ImportError::NotAFile { path: path.to_path_buf(), kind });
    }
    if meta.len() > limit {
        return Err(ImportError::FileTooLarge { path: path.to_path_buf(), size: meta.len(), limit });
    }
    Ok(file)
}

/// The bytes of `path`, through [`open_input`]'s checks; a file that grows
/// past `limit` while it is read is refused too.
pub fn read_input(path: &Path, limit: u64) -> Result<Vec<u8>, ImportError> {
    use std::io::Read;
    let file = open_input(path, limit)?;
    let mut bytes = Vec::new();
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes).map_err(|e| ImportError::io(path, e))?;
    if bytes.len() as u64 > limit {
        return Err(ImportError::FileTooLarge { path: path.to_path_buf(), size: bytes.len() as u64, limit });
    }
    Ok(bytes)
}

/// Import the scene at `path`, by extension: `.gltf` / `.glb` (glTF 2.0) or
/// `.obj` (with its MTL libraries). Returns the scene and what was and was not
/// imported. Without a camera in the file, [`Scene::camera`] frames the
/// bounding box from +z (see [`frame_bounding_box`]).
pub fn load(path: &Path, opts: &ImportOptions) -> Result<(Scene, ImportReport), ImportError> {
    let ext = extension(path);
    let mut report = ImportReport::default();
    let mut scene = match ext.as_str() {
        "gltf" | "glb" => gltf::load(path, opts, &mut report)?,
        "obj" => obj::load(path, opts, &mut report)?,
        _ => return Err(ImportError::UnknownFormat { path: path.to_path_buf() }),
    };
    if scene.name.is_empty() {
        scene.name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    }
    scene.lights.extend(report.lights.iter().map(PunctualLight::to_scene_light));
    finish(path, &mut scene, &mut report)?;
    Ok((scene, report))
}

/// Load an equirectangular environment map, `.hdr` (Radiance RGBE) or `.exr`
/// (the first layer with RGB(A) channels), as linear float RGBA rows from the
/// top (row 0 looks straight up; see [`crate::scene::Environment::Map`]).
/// The default size limits of [`ImportOptions`] apply.
pub fn load_environment(path: &Path) -> Result<Texture, ImportError> {
    load_environment_with(path, &ImportOptions::default())
}

/// [`load_environment`] with the size limits of `opts`.
pub fn load_environment_with(path: &Path, opts: &ImportOptions) -> Result<Texture, ImportError> {
    let mut limits = image::Limits::new(opts);
    match extension(path).as_str() {
        "hdr" | "pic" => {
            let bytes = read_input(path, opts.max_file_bytes)?;
            image::decode_hdr(&bytes, path, &mut limits)
        }
        "exr" => {
            open_input(path, opts.max_file_bytes)?;
            image::read_exr(path, &mut limits)
        }
        _ => Err(ImportError::UnknownFormat { path: path.to_path_buf() }),
    }
}

fn extension(path: &Path) -> String {
    path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default()
}

/// Checks and fixes shared by all importers: non-finite positions are an
/// error naming the mesh, empty meshes are dropped with a report line, and a
/// scene without a camera gets one framing its bounding box.
fn finish(path: &Path, scene: &mut Scene, report: &mut ImportReport) -> Result<(), ImportError> {
    for mesh in &scene.meshes {
        if let Some(v) = mesh.positions.iter().position(|p| !p.is_finite()) {
            return Err(ImportError::NonFinite { path: path.to_path_buf(), mesh: mesh.name.clone(), vertex: v });
        }
        if let Some(v) = mesh.positions.iter().position(|p| p.abs().max_element() > MAX_COORDINATE) {
            let value = mesh.positions[v].abs().max_element();
            let (path, mesh) = (path.to_path_buf(), mesh.name.clone());
            return Err(ImportError::CoordinateTooLarge { path, mesh, vertex: v, value });
        }
    }
    let before = scene.meshes.len();
    scene.meshes.retain(|m| {
        let keep = !m.indices.is_empty() && !m.positions.is_empty();
        if !keep {
            report.ignore(format!("mesh '{}': empty (no triangles), skipped", m.name));
        }
        keep
    });
    if scene.meshes.len() != before {
        // Keep the report's mesh count honest.
        report.import(format!("{} meshes after dropping empty ones", scene.meshes.len()));
    }
    if report.default_camera {
        scene.camera = frame_bounding_box(&scene.meshes, 40.0);
        report.ignore(NO_CAMERA);
    }
    Ok(())
}

/// A camera with vertical field of view `vfov_deg` that frames the bounding
/// sphere of `meshes`, looking down -z from a point slightly above the centre
/// (+z is the front of a glTF asset), y up. An empty scene gets
/// [`Camera::default`].
pub fn frame_bounding_box(meshes: &[Mesh], vfov_deg: f32) -> Camera {
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for p in meshes.iter().flat_map(|m| m.positions.iter()) {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    if !(lo.cmple(hi).all() && lo.is_finite() && hi.is_finite()) {
        return Camera { vfov_deg, ..Camera::default() };
    }
    let centre = 0.5 * (lo + hi);
    let radius = (0.5 * (hi - lo).length()).max(1e-3);
    let distance = 1.1 * radius / (0.5 * vfov_deg.to_radians()).sin();
    let dir = Vec3::new(0.0, 0.25, 1.0).normalize();
    Camera::pinhole(centre + distance * dir, centre, vfov_deg)
}

/// Smooth per-vertex normals: the area-weighted mean of the faces around each
/// vertex (faces share a vertex only through its index), unit length and on
/// the counter-clockwise (front) side. Vertices of degenerate faces only get
/// +y.
pub(crate) fn smooth_normals(positions: &[Vec3], indices: &[[u32; 3]]) -> Vec<Vec3> {
    let mut n = vec![Vec3::ZERO; positions.len()];
    for t in indices {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        // |cross| is twice the area: weighting by area.
        let f = (b - a).cross(c - a);
        if f.is_finite() {
            for &i in t {
                n[i as usize] += f;
            }
        }
    }
    n.into_iter()
        .map(|v| {
            let u = v.normalize_or_zero();
            if u == Vec3::ZERO {
                Vec3::Y
            } else {
                u
            }
        })
        .collect()
}

/// The scene file's folder and the rule that referenced files stay in it.
pub(crate) struct Folder {
    /// The file that refers to others (scene or MTL), for messages.
    pub file: PathBuf,
    /// Its folder, canonical.
    pub dir: PathBuf,
    /// Largest file it may refer to ([`ImportOptions::max_file_bytes`]).
    pub max_file_bytes: u64,
}

impl Folder {
    pub(crate) fn of(file: &Path) -> Result<Folder, ImportError> {
        let parent = match file.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let dir = parent.canonicalize().map_err(|e| ImportError::io(parent, e))?;
        Ok(Folder { file: file.to_path_buf(), dir, max_file_bytes: MAX_FILE_BYTES })
    }

    /// The folder of `file` with the file size limit of `opts`.
    pub(crate) fn with_limits(mut self, opts: &ImportOptions) -> Folder {
        self.max_file_bytes = opts.max_file_bytes;
        self
    }

    /// The same folder rule, messages naming `file`.
    pub(crate) fn for_file(&self, file: &Path) -> Folder {
        Folder { file: file.to_path_buf(), dir: self.dir.clone(), max_file_bytes: self.max_file_bytes }
    }

    /// Resolve `reference` (relative to the folder, or absolute) to an
    /// existing file inside the folder.
    pub(crate) fn resolve(&self, reference: &str) -> Result<PathBuf, ImportError> {
        let escapes = || ImportError::PathEscapes {
            file: self.file.clone(),
            reference: reference.to_string(),
            folder: self.dir.clone(),
        };
        let joined = self.dir.join(reference);
        // Lexical check first, so that a missing file outside the folder is
        // reported as outside.
        let mut lexical = PathBuf::new();
        for c in joined.components() {
            match c {
                Component::ParentDir => {
                    if !lexical.pop() {
                        return Err(escapes());
                    }
                }
                Component::CurDir => {}
                c => lexical.push(c),
            }
        }
        if !lexical.starts_with(&self.dir) {
            return Err(escapes());
        }
        let canonical = match joined.canonicalize() {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(ImportError::NotFound {
                    file: self.file.clone(),
                    reference: reference.to_string(),
                    resolved: lexical,
                })
            }
            Err(e) => return Err(ImportError::io(&joined, e)),
        };
        if !canonical.starts_with(&self.dir) {
            return Err(escapes());
        }
        if !canonical.is_file() {
            return Err(ImportError::malformed(&self.file, format!("'{reference}' is not a file")));
        }
        Ok(canonical)
    }
}

/// Counts triangles against [`ImportOptions::max_triangles`].
pub(crate) struct TriangleBudget {
    pub left: u64,
    pub max: u64,
}

impl TriangleBudget {
    pub(crate) fn new(opts: &ImportOptions) -> Self {
        TriangleBudget { left: opts.max_triangles, max: opts.max_triangles }
    }
    pub(crate) fn take(&mut self, n: usize, path: &Path) -> Result<(), ImportError> {
        match self.left.checked_sub(n as u64) {
            Some(l) => {
                self.left = l;
                Ok(())
            }
            None => Err(ImportError::TooManyTriangles { path: path.to_path_buf(), max: self.max }),
        }
    }
}
