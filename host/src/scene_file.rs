//! Scene files (`.toml`): a model, its environment, camera overrides and
//! render settings in one file, and the overrides the command line layers
//! on top. The format is documented in `docs/scene-files.md`.
//!
//! ```toml
//! model = "car.glb"                  # relative to this file, or builtin:NAME
//! [camera]
//! look_from = [0.0, 1.5, 6.0]
//! fov = 35.0
//! [environment]
//! file = "sky.exr"
//! strength = 1.5
//! [render]
//! resolution = [1280, 720]
//! ```
//!
//! [`SceneSpec`] is what both the file and the command line describe;
//! [`SceneSpec::overridden_by`] merges them (the command line wins) and
//! [`load`] turns the result into a [`Scene`].

use crate::build::{Sampler, TriangleArithmetic};
use crate::builtin;
use crate::import::{self, frame_bounding_box, ImportOptions, ImportReport};
use crate::scene::{Environment, Scene};
use glam::Vec3;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Everything a scene file (or the command line) can say about a scene.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneSpec {
    /// `builtin:NAME`, or a `.glb`, `.gltf` or `.obj` path (already resolved
    /// against the scene file's folder).
    pub model: Option<String>,
    /// Scale of the procedural meshes of a built-in scene.
    pub detail: Option<f32>,
    pub camera: CameraSpec,
    pub environment: EnvironmentSpec,
    pub render: RenderSpec,
}

/// Camera choice and overrides; unset fields keep the model's camera.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraSpec {
    /// A glTF camera: index in the file's `cameras`, camera name or node name.
    pub select: Option<String>,
    pub look_from: Option<Vec3>,
    pub look_at: Option<Vec3>,
    pub up: Option<Vec3>,
    /// Vertical field of view, degrees.
    pub fov_deg: Option<f32>,
    /// Lens radius, scene units (0 is a pinhole).
    pub aperture: Option<f32>,
    pub focus_distance: Option<f32>,
}

/// The environment: a map file or a constant colour, its strength and
/// rotation; unset fields keep the model's environment.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EnvironmentSpec {
    /// `.hdr` or `.exr` equirectangular map (resolved against the scene file's folder).
    pub file: Option<PathBuf>,
    pub color: Option<Vec3>,
    /// Multiplies the map (or the colour).
    pub strength: Option<f32>,
    /// Rotation of the map about +y, degrees.
    pub rotation_deg: Option<f32>,
}

/// Render settings of a scene file. `resolution`, `bounces`,
/// `transparent_bounces`, `seed` and `arithmetic` go into the kernel settings; `samples` and `tile` are for
/// the renderer.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RenderSpec {
    pub resolution: Option<(u32, u32)>,
    pub samples: Option<u32>,
    pub bounces: Option<u32>,
    pub transparent_bounces: Option<u32>,
    pub seed: Option<u32>,
    pub tile: Option<(u32, u32)>,
    pub arithmetic: Option<TriangleArithmetic>,
    pub sampler: Option<Sampler>,
    pub adaptive: Option<f32>,
    pub adaptive_min_samples: Option<u32>,
}

impl SceneSpec {
    /// `self` with every field that `top` sets replaced by `top`'s.
    pub fn overridden_by(self, top: SceneSpec) -> SceneSpec {
        let (c, t) = (self.camera, top.camera);
        let (e, te) = (self.environment, top.environment);
        let (r, tr) = (self.render, top.render);
        // A colour on top replaces a map below and the other way round.
        let (file, color) =
            if te.file.is_some() || te.color.is_some() { (te.file, te.color) } else { (e.file, e.color) };
        SceneSpec {
            model: top.model.or(self.model),
            detail: top.detail.or(self.detail),
            camera: CameraSpec {
                select: t.select.or(c.select),
                look_from: t.look_from.or(c.look_from),
                look_at: t.look_at.or(c.look_at),
                up: t.up.or(c.up),
                fov_deg: t.fov_deg.or(c.fov_deg),
                aperture: t.aperture.or(c.aperture),
                focus_distance: t.focus_distance.or(c.focus_distance),
            },
            environment: EnvironmentSpec {
                file,
                color,
                strength: te.strength.or(e.strength),
                rotation_deg: te.rotation_deg.or(e.rotation_deg),
            },
            render: RenderSpec {
                resolution: tr.resolution.or(r.resolution),
                samples: tr.samples.or(r.samples),
                bounces: tr.bounces.or(r.bounces),
                transparent_bounces: tr.transparent_bounces.or(r.transparent_bounces),
                seed: tr.seed.or(r.seed),
                tile: tr.tile.or(r.tile),
                arithmetic: tr.arithmetic.or(r.arithmetic),
                sampler: tr.sampler.or(r.sampler),
                adaptive: tr.adaptive.or(r.adaptive),
                adaptive_min_samples: tr.adaptive_min_samples.or(r.adaptive_min_samples),
            },
        }
    }

    /// Check every value: finite numbers, non-negative strength, colour,
    /// aperture, a field of view in (0, 180), sizes of at least 1.
    pub fn validate(&self) -> Result<(), String> {
        let c = &self.camera;
        for (name, v) in [("look_from", c.look_from), ("look_at", c.look_at), ("up", c.up)] {
            if let Some(v) = v {
                if !v.is_finite() {
                    return Err(format!("camera {name} {v} is not finite"));
                }
            }
        }
        if let Some(f) = c.fov_deg {
            if !(f > 0.0 && f < 180.0) {
                return Err(format!("camera field of view {f} must be in (0, 180) degrees"));
            }
        }
        if let Some(a) = c.aperture {
            if !(a.is_finite() && a >= 0.0) {
                return Err(format!("camera aperture {a} must be finite and >= 0"));
            }
        }
        if let Some(f) = c.focus_distance {
            if !(f.is_finite() && f > 0.0) {
                return Err(format!("camera focus distance {f} must be finite and > 0"));
            }
        }
        if let (Some(from), Some(at)) = (c.look_from, c.look_at) {
            if from == at {
                return Err(format!("the camera looks from {from} at the same point"));
            }
        }
        let e = &self.environment;
        if let Some(s) = e.strength {
            if !(s.is_finite() && s >= 0.0) {
                return Err(format!("environment strength {s} must be finite and >= 0"));
            }
        }
        if let Some(r) = e.rotation_deg {
            if !r.is_finite() {
                return Err(format!("environment rotation {r} is not finite"));
            }
        }
        if let Some(col) = e.color {
            if !(col.is_finite() && col.min_element() >= 0.0) {
                return Err(format!("environment colour {col} must be finite and >= 0"));
            }
        }
        if let Some(d) = self.detail {
            if !(d.is_finite() && d > 0.0 && d <= 4.0) {
                return Err(format!("detail {d} must be in (0, 4]"));
            }
        }
        let r = &self.render;
        for (name, size) in [("resolution", r.resolution), ("tile", r.tile)] {
            if let Some((w, h)) = size {
                if w == 0 || h == 0 {
                    return Err(format!("render {name} {w}x{h}: sizes must be at least 1"));
                }
            }
        }
        if r.samples == Some(0) {
            return Err("render samples must be at least 1".into());
        }
        Ok(())
    }
}

// ------------------------------------------------------------ the file

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    model: Option<String>,
    detail: Option<f32>,
    camera: Option<FileCamera>,
    environment: Option<FileEnvironment>,
    render: Option<FileRender>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum NameOrIndex {
    Index(u32),
    Name(String),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileCamera {
    select: Option<NameOrIndex>,
    look_from: Option<[f32; 3]>,
    look_at: Option<[f32; 3]>,
    up: Option<[f32; 3]>,
    fov: Option<f32>,
    aperture: Option<f32>,
    focus_distance: Option<f32>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileEnvironment {
    file: Option<String>,
    color: Option<[f32; 3]>,
    strength: Option<f32>,
    rotation: Option<f32>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Size {
    Square(u32),
    Rect([u32; 2]),
}

impl Size {
    fn pair(&self) -> (u32, u32) {
        match *self {
            Size::Square(n) => (n, n),
            Size::Rect([w, h]) => (w, h),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRender {
    resolution: Option<[u32; 2]>,
    samples: Option<u32>,
    bounces: Option<u32>,
    transparent_bounces: Option<u32>,
    seed: Option<u32>,
    tile: Option<Size>,
    arithmetic: Option<String>,
    sampler: Option<String>,
    adaptive: Option<f32>,
    adaptive_min_samples: Option<u32>,
}

/// Largest scene file read: scene files are a few hundred bytes.
pub const MAX_SCENE_FILE_BYTES: u64 = 1 << 20;

/// Read a scene file: paths in it are resolved against its folder. Unknown
/// keys, wrong types and bad values are errors naming the file and the key.
pub fn read(path: &Path) -> Result<SceneSpec, String> {
    let bytes = crate::import::read_input(path, MAX_SCENE_FILE_BYTES).map_err(|e| e.to_string())?;
    let text = String::from_utf8(bytes).map_err(|_| format!("{}: not UTF-8 text", path.display()))?;
    parse(&text, path.parent().unwrap_or(Path::new(""))).map_err(|e| format!("{}: {e}", path.display()))
}

/// Parse scene-file text; relative paths are taken from `folder`.
pub fn parse(text: &str, folder: &Path) -> Result<SceneSpec, String> {
    let f: File = toml::from_str(text).map_err(|e| e.to_string().trim_end().to_string())?;
    let resolve = |p: &str| -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            folder.join(p)
        }
    };
    let mut spec = SceneSpec {
        model: f.model.map(|m| if m.starts_with("builtin:") { m } else { resolve(&m).to_string_lossy().into_owned() }),
        detail: f.detail,
        ..Default::default()
    };
    if let Some(c) = f.camera {
        spec.camera = CameraSpec {
            select: c.select.map(|s| match s {
                NameOrIndex::Index(i) => i.to_string(),
                NameOrIndex::Name(n) => n,
            }),
            look_from: c.look_from.map(Vec3::from_array),
            look_at: c.look_at.map(Vec3::from_array),
            up: c.up.map(Vec3::from_array),
            fov_deg: c.fov,
            aperture: c.aperture,
            focus_distance: c.focus_distance,
        };
    }
    if let Some(e) = f.environment {
        if e.file.is_some() && e.color.is_some() {
            return Err("[environment] has both a file and a color; give one".into());
        }
        spec.environment = EnvironmentSpec {
            file: e.file.as_deref().map(resolve),
            color: e.color.map(Vec3::from_array),
            strength: e.strength,
            rotation_deg: e.rotation,
        };
    }
    if let Some(r) = f.render {
        // The names `--arithmetic` takes.
        let arithmetic = match r.arithmetic.as_deref().map(|a| clap::ValueEnum::from_str(a, false)) {
            None => None,
            Some(Ok(a)) => Some(a),
            Some(Err(_)) => {
                let other = r.arithmetic.unwrap_or_default();
                return Err(format!("[render] arithmetic '{other}' must be \"auto\", \"fused\" or \"separate\""));
            }
        };
        let sampler = match r.sampler.as_deref().map(|a| clap::ValueEnum::from_str(a, false)) {
            None => None,
            Some(Ok(s)) => Some(s),
            Some(Err(_)) => {
                let other = r.sampler.unwrap_or_default();
                return Err(format!("[render] sampler '{other}' must be \"sobol-owen\" or \"sobol-cp\""));
            }
        };
        spec.render = RenderSpec {
            resolution: r.resolution.map(|[w, h]| (w, h)),
            samples: r.samples,
            bounces: r.bounces,
            transparent_bounces: r.transparent_bounces,
            seed: r.seed,
            tile: r.tile.as_ref().map(Size::pair),
            arithmetic,
            sampler,
            adaptive: r.adaptive,
            adaptive_min_samples: r.adaptive_min_samples,
        };
    }
    spec.validate()?;
    Ok(spec)
}

// ------------------------------------------------------------ loading

/// A scene made from a [`SceneSpec`], with what the import reported and any
/// warnings about how the spec was applied.
#[derive(Debug)]
pub struct Loaded {
    pub scene: Scene,
    /// The importer's report (`None` for built-in scenes).
    pub report: Option<ImportReport>,
    /// Notes for the user, e.g. that the camera frames the bounding box.
    pub warnings: Vec<String>,
}

/// True for the file names [`load`] reads as scene files.
pub fn is_scene_file(path: &str) -> bool {
    Path::new(path).extension().is_some_and(|e| e.eq_ignore_ascii_case("toml"))
}

/// Load the model of `spec` and apply its environment and camera, with the
/// import's default limits.
pub fn load(spec: &SceneSpec) -> Result<Loaded, String> {
    load_with(spec, &ImportOptions::default())
}

/// [`load`] with the limits of `limits` (its camera choice is the spec's).
pub fn load_with(spec: &SceneSpec, limits: &ImportOptions) -> Result<Loaded, String> {
    spec.validate()?;
    let Some(model) = spec.model.as_deref() else {
        return Err("no model: give a scene file with `model = ...`, builtin:NAME or a .glb/.gltf/.obj file".into());
    };
    let mut warnings = Vec::new();
    let (mut scene, report) = match model.strip_prefix("builtin:") {
        Some(name) => {
            if spec.camera.select.is_some() {
                return Err(format!("builtin:{name} has one camera; a camera name or index does not apply"));
            }
            let scene = builtin::builtin(name, spec.detail.unwrap_or(1.0)).ok_or_else(|| {
                format!("unknown built-in scene '{name}'; the built-in scenes are {}", builtin::NAMES.join(", "))
            })?;
            (scene, None)
        }
        None => {
            if spec.detail.is_some() {
                warnings.push(format!("detail applies to built-in scenes only; ignored for {model}"));
            }
            let opts = ImportOptions { camera: spec.camera.select.clone(), ..limits.clone() };
            let (scene, report) = import::load(Path::new(model), &opts).map_err(|e| e.to_string())?;
            (scene, Some(report))
        }
    };
    apply_environment(&mut scene, &spec.environment, limits)?;
    let c = &spec.camera;
    let default_camera = report.as_ref().is_some_and(|r| r.default_camera);
    let placed = c.look_from.is_some() || c.look_at.is_some();
    if default_camera {
        if let Some(fov) = c.fov_deg {
            scene.camera = frame_bounding_box(&scene.meshes, fov);
        }
        if !placed {
            warnings.push(format!(
                "{model} has no camera: framing its bounding box from +z (set --look-from/--look-at/--fov or [camera])"
            ));
        }
    }
    let cam = &mut scene.camera;
    let moved = placed && c.focus_distance.is_none();
    if let Some(p) = c.look_from {
        cam.position = p;
    }
    if let Some(p) = c.look_at {
        cam.look_at = p;
    }
    if let Some(u) = c.up {
        cam.up = u;
    }
    if let Some(f) = c.fov_deg {
        cam.vfov_deg = f;
    }
    if let Some(a) = c.aperture {
        cam.aperture_radius = a;
    }
    if let Some(f) = c.focus_distance {
        cam.focus_distance = f;
    } else if moved {
        cam.focus_distance = cam.position.distance(cam.look_at);
    }
    Ok(Loaded { scene, report, warnings })
}

fn apply_environment(scene: &mut Scene, e: &EnvironmentSpec, limits: &ImportOptions) -> Result<(), String> {
    if let Some(path) = &e.file {
        let texture = import::load_environment_with(path, limits).map_err(|e| e.to_string())?;
        scene.textures.push(texture);
        scene.environment = Environment::Map {
            texture: scene.textures.len() as u32 - 1,
            strength: e.strength.unwrap_or(1.0),
            rotation_deg: e.rotation_deg.unwrap_or(0.0),
        };
        return Ok(());
    }
    if let Some(c) = e.color {
        scene.environment = Environment::Color(match e.strength {
            Some(s) => c * s,
            None => c,
        });
        return Ok(());
    }
    match &mut scene.environment {
        Environment::Map { strength, rotation_deg, .. } => {
            if let Some(s) = e.strength {
                *strength = s;
            }
            if let Some(r) = e.rotation_deg {
                *rotation_deg = r;
            }
        }
        Environment::Color(c) => {
            if let Some(s) = e.strength {
                *c *= s;
            }
            if e.rotation_deg.is_some() {
                return Err("the environment is a constant colour: a rotation does not apply".into());
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_are_named() {
        let e = parse("model = \"a.glb\"\nmodle = 1\n", Path::new("")).unwrap_err();
        assert!(e.contains("modle"), "{e}");
        let e = parse("[camera]\nfov_deg = 30.0\n", Path::new("")).unwrap_err();
        assert!(e.contains("fov_deg"), "{e}");
        let e = parse("[environment]\nstrength = -1.0\n", Path::new("")).unwrap_err();
        assert!(e.contains("strength"), "{e}");
    }

    #[test]
    fn paths_are_relative_to_the_file_and_the_command_line_wins() {
        let s = parse(
            "model = \"m.glb\"\n[environment]\nfile = \"sky.exr\"\n[render]\nresolution = [64, 32]\nsamples = 8\ntile = 16\n",
            Path::new("/scenes"),
        )
        .unwrap();
        assert_eq!(s.model.as_deref(), Some("/scenes/m.glb"));
        assert_eq!(s.environment.file.as_deref(), Some(Path::new("/scenes/sky.exr")));
        assert_eq!(s.render.tile, Some((16, 16)));
        let top = SceneSpec {
            environment: EnvironmentSpec { color: Some(Vec3::ONE), ..Default::default() },
            render: RenderSpec { samples: Some(2), ..Default::default() },
            ..Default::default()
        };
        let m = s.overridden_by(top);
        assert_eq!((m.environment.file, m.environment.color), (None, Some(Vec3::ONE)));
        assert_eq!((m.render.samples, m.render.resolution), (Some(2), Some((64, 32))));
    }
}
