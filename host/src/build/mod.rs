//! Scene -> KernelGlobals: triangles and their BVH (obvhs CWBVH), materials,
//! textures, light selection and environment importance tables, the Sobol
//! table. The one place import-side data becomes kernel data, in dependency
//! order: geometry, BVH (which fixes the triangle order), lights (which refer
//! to triangles in that order), environment, punctual lights, camera and
//! integrator. [`traversal`] decides whether rays scan the triangles or walk
//! the tree; [`sobol_table`] supplies the direction numbers.
//!
//! Bad input is refused here with a [`BuildError`], never passed on for the
//! arena's `decode` to refuse. Tested through the images: `tests/kernel.rs`
//! (analytic scenes), `tests/lights.rs`, `tests/import.rs`, `tests/golden.rs`.

use crate::scene::{unit_normal, Camera, Environment, Light, LightKind, Scene, TextureData, TextureMap, Wrap};
pub use bvh::{bvh_params, BvhBuilder, CAREFUL_BVH_TRIANGLES};
use environment::{build_env_table, EnvTable};
use glam::{Vec3, Vec3A};
use obvhs::triangle::Triangle;
use phitrace_shared::kernel::camera::camera_frame;
use phitrace_shared::kernel::texture::{eval_texture, srgb_to_linear, TexCoords};
use phitrace_shared::kernel::Isa;
use phitrace_shared::layout::*;
use phitrace_shared::sampling::{build_cdf, sin_cos_turns};
use phitrace_shared::sobol as qmc;
use rayon::prelude::*;
use std::collections::HashMap;
use std::f32::consts::TAU;
use std::time::Instant;
use thiserror::Error;
use traversal::scan_pays;

pub mod bvh;
mod collapse;
mod environment;
mod material;
pub mod sobol_table;
pub mod tangents;
pub mod traversal;

/// The mean luminance of emission texture `tex` over the texture
/// coordinates of triangle `tv`, from 16 points spread over it (the
/// kernel's own lookups), for picking textured emitters by their power:
/// a triangle over a dark part of the texture is picked seldom. Never
/// below a thousandth of the texture's `mean`, so that every triangle that
/// can emit stays a light (its emission seen by BSDF rays is weighed
/// against light sampling).
fn emission_over_triangle(kd: &KernelData, tv: &KTriVerts, tex: u32, mean: f32) -> f32 {
    let kg = kd.view();
    const N: usize = 4;
    let mut sum = 0.0;
    for a in 0..N {
        for b in 0..N {
            // Stratified points on the triangle (the square folded onto it).
            let (mut u, mut v) = ((a as f32 + 0.5) / N as f32, (b as f32 + 0.5) / N as f32);
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            let c = eval_texture(&kg, tex, &TexCoords::at(&kg, tv, u, v));
            sum += luminance(c.truncate());
        }
    }
    (sum / (N * N) as f32).max(1e-3 * mean)
}

/// Settings that go into the arena along with the scene.
#[derive(Clone, Copy, Debug)]
pub struct KernelSettings {
    pub width: u32,
    pub height: u32,
    pub max_bounces: u32,
    pub seed: u32,
    /// Bounce from which Russian roulette may end a path.
    pub rr_start_bounce: u32,
    /// How the triangle test multiplies and adds (part of what an image's
    /// bits depend on).
    pub arithmetic: TriangleArithmetic,
    /// Where a sample's random numbers come from.
    pub sampler: Sampler,
    /// Adaptive sampling: the noise threshold at which a pixel stops (0:
    /// off), and the samples it takes before its first check (0: chosen
    /// from the threshold, see [`adaptive_min_samples`]).
    pub adaptive_threshold: f32,
    pub adaptive_min_samples: u32,
    /// Alpha surfaces a path or shadow ray may pass (Cycles' transparent
    /// bounces; Blender's default is 8).
    pub max_transparent_bounces: u32,
    /// The samples every pixel takes (0: not known): the default sampler
    /// makes the subpixel positions of some counts for the count
    /// (`KIntegrator::pixel_samples`). A render of another count is as
    /// correct, its positions only less even.
    pub pixel_samples: u32,
}

impl Default for KernelSettings {
    fn default() -> Self {
        KernelSettings {
            width: 512,
            height: 512,
            max_bounces: 8,
            seed: 0,
            rr_start_bounce: 3,
            arithmetic: TriangleArithmetic::Auto,
            sampler: Sampler::default(),
            adaptive_threshold: 0.0,
            adaptive_min_samples: 0,
            max_transparent_bounces: 8,
            pixel_samples: 0,
        }
    }
}

/// The samplers (`KIntegrator::sampler`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Sampler {
    /// Owen-scrambled Sobol with per-pixel seeds, in padded sets of four
    /// dimensions (as Cycles' Sobol-Burley): the default.
    #[default]
    SobolOwen,
    /// The paper's: Sobol points shared by every pixel, each pixel's shifted
    /// by a Cranley-Patterson rotation. Its images keep their bits from
    /// version to version (`tests/golden.rs`), so it also keeps the sky's
    /// importance table of before (`EnvTable::Peak`).
    SobolCp,
}

impl Sampler {
    /// The name on the command line and in scene files.
    pub fn name(self) -> &'static str {
        match self {
            Sampler::SobolOwen => "sobol-owen",
            Sampler::SobolCp => "sobol-cp",
        }
    }
}

/// The samples a pixel takes before adaptive sampling first checks it, for
/// a threshold `t`: 16 / t^0.3, so that a tighter threshold waits longer
/// before it trusts a pixel's own estimate of its noise (64 at 0.01, 32 at
/// 0.1, 16 at 1), from 4 to 1024.
pub fn adaptive_min_samples(t: f32) -> u32 {
    (16.0 / (t.max(1e-6) as f64).powf(0.3)).round().clamp(4.0, 1024.0) as u32
}

/// The triangle test's arithmetic (`KIntegrator::fused_triangle_test`).
/// Every CPU renders either to the same bits; `Fused` is fast where the CPU
/// has fused multiply-add and emulated, several times slower, where not.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum TriangleArithmetic {
    /// Fused where this CPU has the instruction, separate otherwise.
    #[default]
    Auto,
    /// Fused multiply-adds.
    Fused,
    /// Separate multiplications and additions: the images of CPUs without
    /// fused multiply-add, on any CPU.
    Separate,
}

impl TriangleArithmetic {
    /// Whether the arena's triangle tests are fused.
    pub fn fused(self) -> bool {
        match self {
            TriangleArithmetic::Auto => Isa::best().has_fma(),
            TriangleArithmetic::Fused => true,
            TriangleArithmetic::Separate => false,
        }
    }
}

#[derive(Debug, Error)]
pub enum BuildError {
    #[error("mesh '{mesh}': triangle {triangle} uses vertex {index}, but the mesh has {vertices} vertices")]
    VertexIndex { mesh: String, triangle: usize, index: u32, vertices: usize },
    #[error("mesh '{mesh}': {what} has {found} entries for {vertices} vertices")]
    AttributeCount { mesh: String, what: &'static str, found: usize, vertices: usize },
    #[error("mesh '{mesh}': vertex {vertex} has a non-finite position")]
    NonFinite { mesh: String, vertex: usize },
    #[error("mesh '{mesh}' uses material {material}, but the scene has {count} materials")]
    MaterialIndex { mesh: String, material: u32, count: usize },
    #[error("material '{material}' uses texture {texture}, but the scene has {count} textures")]
    TextureIndex { material: String, texture: u32, count: usize },
    #[error("material '{material}' uses texture coordinate set {set}; sets 0 and 1 exist")]
    TextureSet { material: String, set: u32 },
    #[error("texture '{name}': {width}x{height} texels expected, {found} given")]
    TextureSize { name: String, width: u32, height: u32, found: usize },
    #[error("the scene has {0} triangles; at most {max} are supported", max = u32::MAX - 1)]
    TooManyTriangles(usize),
    #[error("camera: {0}")]
    Camera(&'static str),
    #[error("environment: {0}")]
    Environment(String),
    #[error("light '{name}': {what}")]
    Light { name: String, what: String },
    #[error("BVH: {0}")]
    Bvh(String),
    #[error(transparent)]
    Sobol(#[from] sobol_table::SobolTableError),
}

/// What building took, for the render summary and `info`.
#[derive(Clone, Debug, Default)]
pub struct BuildStats {
    pub triangles: usize,
    pub emissive_triangles: usize,
    /// Punctual lights (point, spot, directional) that carry light.
    pub punctual_lights: usize,
    pub bvh_nodes: usize,
    pub bvh_seconds: f64,
    /// Which build made the tree (PLOC, or the median split for input it
    /// handles badly).
    pub bvh_builder: BvhBuilder,
    pub total_seconds: f64,
}

fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

/// Build the KernelGlobals of `scene` rendered with `settings`.
pub fn build(scene: &Scene, settings: &KernelSettings) -> Result<(KernelData, BuildStats), BuildError> {
    let start = Instant::now();
    let mut kd = KernelData::default();
    let mut stats = BuildStats::default();

    // Materials and textures first: geometry refers to materials.
    let texture_average = build_textures(scene, &mut kd)?;
    let mut entries = material::TextureEntries::default();
    for m in &scene.materials {
        let k = material::kernel_material(scene, m, &mut kd, &mut entries)?;
        kd.materials.push(k);
    }

    // Geometry, in scene order: the corners (for the BVH, and the kernel's
    // triangles made from them in BVH order) and the shading data.
    let mut verts: Vec<KTriVerts> = Vec::with_capacity(scene.triangle_count());
    let mut bvh_tris: Vec<Triangle> = Vec::with_capacity(scene.triangle_count());
    // With a normal map anywhere, every vertex has a tangent.
    // With a second coordinate set or vertex colours anywhere, every vertex has them.
    let extras = VertexExtras {
        tangents: scene.materials.iter().any(crate::scene::Material::has_normal_map),
        uvs1: material::uses_set_1(scene),
        colors: scene.meshes.iter().any(|m| m.colors.is_some()),
    };
    for mesh in &scene.meshes {
        add_mesh(scene, mesh, extras, &mut kd, &mut verts, &mut bvh_tris)?;
    }
    if verts.len() >= u32::MAX as usize {
        return Err(BuildError::TooManyTriangles(verts.len()));
    }
    stats.triangles = verts.len();

    // The BVH fixes the triangle order: every per-triangle array follows it.
    let mut order = Vec::new();
    if !bvh_tris.is_empty() {
        let bvh_start = Instant::now();
        let (cw, builder) = bvh::build_bvh(&bvh_tris).map_err(|e| BuildError::Bvh(e.to_string()))?;
        stats.bvh_seconds = bvh_start.elapsed().as_secs_f64();
        stats.bvh_builder = builder;
        if cw.primitive_indices.len() != verts.len() {
            return Err(BuildError::Bvh(format!(
                "{} leaf references for {} triangles",
                cw.primitive_indices.len(),
                verts.len()
            )));
        }
        kd.tri_verts = cw.primitive_indices.par_iter().map(|&i| verts[i as usize]).collect();
        order = cw.primitive_indices;
        kd.bvh_nodes = cw.nodes;
        stats.bvh_nodes = kd.bvh_nodes.len();
    }
    drop(verts);
    let ordered = |i: usize| kernel_triangle(&bvh_tris[order[i] as usize]);

    // Lights: emissive triangles and the environment, picked by power.
    let mut weights = Vec::new();
    kd.tri_lights = Vec::new();
    for i in 0..order.len() {
        let tv = &kd.tri_verts[i];
        let m = &kd.materials[tv.material as usize];
        let mut e = luminance(Vec3::from_slice(&m.emission[..3]));
        if e.is_nan() || e <= 0.0 {
            continue;
        }
        if m.emission_texture != NONE {
            e *= emission_over_triangle(&kd, tv, m.emission_texture, texture_average[m.emission_texture as usize]);
        }
        let t = ordered(i);
        let area = 0.5 * Vec3::from_slice(&t.e1[..3]).cross(Vec3::from_slice(&t.e2[..3])).length();
        let sides = if m.flags & material_flags::EMISSION_TWO_SIDED != 0 { 2.0 } else { 1.0 };
        let power = std::f32::consts::PI * area * e * sides;
        if power > 0.0 && power.is_finite() {
            if kd.tri_lights.is_empty() {
                kd.tri_lights = vec![NONE; order.len()];
            }
            kd.tri_lights[i] = kd.lights.len() as u32;
            kd.lights.push(KLight { kind: light_kind::TRIANGLE, index: i as u32, ..Default::default() });
            weights.push(power);
        }
    }
    stats.emissive_triangles = kd.lights.len();
    let radius = scene_radius(bvh_tris.iter().map(kernel_triangle));
    // Packed on every core: the gather from scene order is a cache miss a
    // triangle on big scenes.
    kd.triangle_blocks = vec![KTriangleBlock::default(); order.len().div_ceil(BLOCK_LANES)];
    kd.triangle_blocks.par_iter_mut().enumerate().for_each(|(b, block)| {
        for (lane, i) in (b * BLOCK_LANES..order.len()).take(BLOCK_LANES).enumerate() {
            block.set_lane(lane, &ordered(i));
        }
    });
    kd.prim_order = order;
    drop(bvh_tris);
    let env_power = build_environment(scene, &mut kd, &mut entries, &texture_average, radius, settings.sampler)?;
    if env_power > 0.0 {
        kd.environment[0].light = kd.lights.len() as u32;
        kd.lights.push(KLight { kind: light_kind::ENVIRONMENT, index: 0, ..Default::default() });
        weights.push(env_power);
    }
    for light in &scene.lights {
        if let Some((k, power)) = punctual_light(light, radius)? {
            kd.lights.push(k);
            weights.push(power);
            stats.punctual_lights += 1;
        }
    }
    let total_power: f32 = weights.iter().sum();
    if !weights.is_empty() {
        let (cdf, _) = build_cdf(&weights);
        for (i, l) in kd.lights.iter_mut().enumerate() {
            l.pmf = cdf[i + 1] - cdf[i];
        }
        kd.light_cdf = cdf;
    }

    kd.camera = vec![build_camera(&scene.camera, settings)?];
    let directions = sobol_table::directions_for_bounces(settings.max_bounces)?;
    let dims = (directions.len() / qmc::SOBOL_BITS) as u32;
    let points = qmc::table_points(dims);
    kd.integrator = vec![KIntegrator {
        max_bounces: settings.max_bounces,
        rr_start_bounce: settings.rr_start_bounce,
        seed: settings.seed,
        sobol_dimensions: dims,
        total_light_power: total_power,
        sobol_points: points,
        scan_triangles: u32::from(scan_pays(&kd.bvh_nodes, kd.tri_verts.len())),
        fused_triangle_test: u32::from(settings.arithmetic.fused()),
        sampler: match settings.sampler {
            Sampler::SobolOwen => sampler_kind::SOBOL_OWEN,
            Sampler::SobolCp => sampler_kind::SOBOL_CP,
        },
        adaptive_threshold: settings.adaptive_threshold,
        adaptive_min_samples: match settings.adaptive_min_samples {
            0 => adaptive_min_samples(settings.adaptive_threshold),
            n => n,
        },
        max_transparent_bounces: settings.max_transparent_bounces,
        alpha_surfaces: u32::from(
            kd.materials.iter().any(|m| m.flags & (material_flags::ALPHA_MASK | material_flags::ALPHA_BLEND) != 0),
        ),
        pixel_samples: settings.pixel_samples,
        _pad: [0; 2],
    }];
    kd.sobol_points = qmc::points_table(&directions, points);
    kd.sobol_directions = directions;
    stats.total_seconds = start.elapsed().as_secs_f64();
    Ok((kd, stats))
}

/// A punctual light's kernel form and its power for light selection, or
/// `None` when it carries no light (black or zero intensity, a spot whose
/// outer cone is empty). Power: 4 pi I for a point light, the outer cone's
/// solid angle 2 pi (1 - cos outer) times I for a spot, pi r^2 E for a
/// directional light over the scene's bounding sphere of radius r
/// (luminance of colour times intensity in each case).
fn punctual_light(l: &Light, radius: f32) -> Result<Option<(KLight, f32)>, BuildError> {
    let err = |what: String| BuildError::Light { name: l.name.clone(), what };
    if !(l.color.is_finite() && l.color.min_element() >= 0.0) {
        return Err(err(format!("colour {} must be finite and non-negative", l.color)));
    }
    if !(l.intensity.is_finite() && l.intensity >= 0.0) {
        return Err(err(format!("intensity {} must be finite and non-negative", l.intensity)));
    }
    if !l.position.is_finite() {
        return Err(err(format!("position {} is not finite", l.position)));
    }
    let mut k =
        KLight { position: l.position.to_array(), intensity: (l.color * l.intensity).to_array(), ..Default::default() };
    let directed = !matches!(l.kind, LightKind::Point);
    if directed {
        let d = l.direction.normalize_or_zero();
        if !(d.is_finite() && d != Vec3::ZERO) {
            return Err(err(format!("direction {} is zero or not finite", l.direction)));
        }
        k.direction = d.to_array();
    }
    let i = luminance(l.color * l.intensity);
    let pi = std::f32::consts::PI;
    let power = match l.kind {
        LightKind::Point => {
            k.kind = light_kind::POINT;
            4.0 * pi * i
        }
        LightKind::Spot { inner_cone_angle: inner, outer_cone_angle: outer } => {
            if !(inner.is_finite() && outer.is_finite() && inner >= 0.0 && inner <= outer && outer <= pi) {
                return Err(err(format!(
                    "spot cone angles {inner} (inner) and {outer} (outer) radians must satisfy 0 <= inner <= outer <= pi"
                )));
            }
            k.kind = light_kind::SPOT;
            k.cos_inner = sin_cos_turns(inner / TAU).1;
            k.cos_outer = sin_cos_turns(outer / TAU).1.min(k.cos_inner);
            2.0 * pi * (1.0 - k.cos_outer) * i
        }
        LightKind::Directional => {
            k.kind = light_kind::DIRECTIONAL;
            pi * radius * radius * i
        }
    };
    Ok((power > 0.0 && power.is_finite()).then_some((k, power)))
}

/// The per-vertex sections beyond normals and set-0 coordinates that the
/// scene needs (every vertex has them where any does).
#[derive(Clone, Copy)]
struct VertexExtras {
    tangents: bool,
    uvs1: bool,
    colors: bool,
}

/// Append one mesh's triangles and per-vertex data.
fn add_mesh(
    scene: &Scene,
    mesh: &crate::scene::Mesh,
    extras: VertexExtras,
    kd: &mut KernelData,
    verts: &mut Vec<KTriVerts>,
    bvh_tris: &mut Vec<Triangle>,
) -> Result<(), BuildError> {
    let nv = mesh.positions.len();
    if mesh.material as usize >= scene.materials.len() {
        return Err(BuildError::MaterialIndex {
            mesh: mesh.name.clone(),
            material: mesh.material,
            count: scene.materials.len(),
        });
    }
    if let Some(v) = mesh.positions.par_iter().position_first(|p| !p.is_finite()) {
        return Err(BuildError::NonFinite { mesh: mesh.name.clone(), vertex: v });
    }
    let attributes = [
        ("normals", mesh.normals.as_ref().map(Vec::len)),
        ("uvs", mesh.uvs.as_ref().map(Vec::len)),
        ("tangents", mesh.tangents.as_ref().map(Vec::len)),
        ("uvs1", mesh.uvs1.as_ref().map(Vec::len)),
        ("colors", mesh.colors.as_ref().map(Vec::len)),
    ];
    for (what, found) in attributes {
        if let Some(found) = found.filter(|&n| n != nv) {
            return Err(BuildError::AttributeCount { mesh: mesh.name.clone(), what, found, vertices: nv });
        }
    }
    let out_of_range = |idx: &[u32; 3]| idx.iter().copied().find(|&i| i as usize >= nv);
    if let Some(t) = mesh.indices.par_iter().position_first(|idx| out_of_range(idx).is_some()) {
        let index = out_of_range(&mesh.indices[t]).unwrap_or_default();
        return Err(BuildError::VertexIndex { mesh: mesh.name.clone(), triangle: t, index, vertices: nv });
    }
    // The tangent of each corner: the mesh's, else MikkTSpace's where its
    // material has a normal map, else none (zero; never read).
    let with_tangents = extras.tangents;
    let normal_mapped = scene.materials[mesh.material as usize].has_normal_map();
    // The second coordinate set (zero where absent) and the vertex colours
    // (white where absent, finite and non-negative).
    let uv1 = |i: u32| mesh.uvs1.as_ref().map_or([0.0; 2], |uv| uv[i as usize].to_array());
    let color = |i: u32| {
        mesh.colors.as_ref().map_or([1.0; 4], |c| {
            let c = c[i as usize];
            if c.is_finite() {
                c.max(glam::Vec4::ZERO).to_array()
            } else {
                [1.0; 4]
            }
        })
    };
    let generated = (with_tangents && normal_mapped && mesh.tangents.is_none()).then(|| tangents::mikktspace(mesh));
    let corner_tangent = |t: usize, k: usize| -> [f32; 4] {
        match (&generated, &mesh.tangents) {
            (Some(g), _) => g[t][k].to_array(),
            (None, Some(ts)) if normal_mapped => ts[mesh.indices[t][k] as usize].to_array(),
            _ => [0.0; 4],
        }
    };
    // Without shading normals each triangle gets its own three vertices
    // carrying the face normal (flat shading).
    let flat = mesh.normals.is_none();
    let base = kd.normals.len() as u32;
    let mut vertex_tangent = vec![None; if flat { 0 } else { nv }];
    let mut split: HashMap<(u32, [u32; 4]), u32> = HashMap::new();
    if !flat {
        let normals = mesh.normals.as_ref().unwrap();
        kd.normals.par_extend(normals.par_iter().map(|&n| unit_normal(n).to_array()));
        match &mesh.uvs {
            Some(uv) => kd.uvs.extend(uv.iter().map(|t| t.to_array())),
            None => kd.uvs.extend(std::iter::repeat_n([0.0; 2], nv)),
        }
        if with_tangents {
            kd.tangents.extend(std::iter::repeat_n([0.0; 4], nv));
        }
        if extras.uvs1 {
            kd.uvs1.extend((0..nv as u32).map(uv1));
        }
        if extras.colors {
            kd.colors.extend((0..nv as u32).map(color));
        }
    }
    let corners = |idx: &[u32; 3]| {
        let [a, b, c] = idx.map(|i| Vec3A::from(mesh.positions[i as usize]));
        Triangle { v0: a, v1: b, v2: c }
    };
    if !flat && !with_tangents {
        // Each triangle its own: on every core.
        verts.par_extend(
            mesh.indices.par_iter().map(|idx| KTriVerts { v: idx.map(|i| base + i), material: mesh.material }),
        );
        bvh_tris.par_extend(mesh.indices.par_iter().map(corners));
        return Ok(());
    }
    for (t, idx) in mesh.indices.iter().enumerate() {
        let [a, b, c] = idx.map(|i| mesh.positions[i as usize]);
        let (e1, e2) = (b - a, c - a);
        let v = if flat {
            let n = unit_normal(e1.cross(e2));
            let first = kd.normals.len() as u32;
            for (k, &i) in idx.iter().enumerate() {
                kd.normals.push(n.to_array());
                kd.uvs.push(mesh.uvs.as_ref().map_or([0.0; 2], |uv| uv[i as usize].to_array()));
                if with_tangents {
                    kd.tangents.push(corner_tangent(t, k));
                }
                if extras.uvs1 {
                    kd.uvs1.push(uv1(i));
                }
                if extras.colors {
                    kd.colors.push(color(i));
                }
            }
            [first, first + 1, first + 2]
        } else {
            // With tangents: a vertex whose corners got different tangents
            // (a seam of the texture layout) is split, one copy per tangent.
            std::array::from_fn(|k| {
                let (i, tangent) = (idx[k], corner_tangent(t, k));
                match vertex_tangent[i as usize] {
                    None => {
                        vertex_tangent[i as usize] = Some(tangent);
                        kd.tangents[(base + i) as usize] = tangent;
                        base + i
                    }
                    Some(first) if first == tangent => base + i,
                    Some(_) => *split.entry((i, tangent.map(f32::to_bits))).or_insert_with(|| {
                        let copy = kd.normals.len() as u32;
                        kd.normals.push(kd.normals[(base + i) as usize]);
                        kd.uvs.push(kd.uvs[(base + i) as usize]);
                        kd.tangents.push(tangent);
                        if extras.uvs1 {
                            kd.uvs1.push(kd.uvs1[(base + i) as usize]);
                        }
                        if extras.colors {
                            kd.colors.push(kd.colors[(base + i) as usize]);
                        }
                        copy
                    }),
                }
            })
        };
        verts.push(KTriVerts { v, material: mesh.material });
        bvh_tris.push(corners(idx));
    }
    Ok(())
}

/// Copy textures into the texel sections; returns each texture's mean luminance.
fn build_textures(scene: &Scene, kd: &mut KernelData) -> Result<Vec<f32>, BuildError> {
    let mut averages = Vec::with_capacity(scene.textures.len());
    for t in &scene.textures {
        let n = t.width as usize * t.height as usize;
        let found = match &t.data {
            TextureData::Rgba8 { texels, .. } => texels.len(),
            TextureData::RgbaF32(texels) => texels.len(),
        };
        if found != n || n == 0 {
            return Err(BuildError::TextureSize { name: t.name.clone(), width: t.width, height: t.height, found });
        }
        let (offset, format, avg) = match &t.data {
            TextureData::Rgba8 { texels, srgb } => {
                let offset = kd.byte_texels.len() as u64;
                kd.byte_texels.extend_from_slice(texels);
                let decode = |c: u8| {
                    if *srgb {
                        srgb_to_linear(c)
                    } else {
                        c as f32 / 255.0
                    }
                };
                let sum: f64 =
                    texels.iter().map(|p| luminance(Vec3::new(decode(p[0]), decode(p[1]), decode(p[2]))) as f64).sum();
                let format = if *srgb { texture_format::RGBA8_SRGB } else { texture_format::RGBA8_LINEAR };
                (offset, format, (sum / n as f64) as f32)
            }
            TextureData::RgbaF32(texels) => {
                let offset = kd.float_texels.len() as u64;
                kd.float_texels.extend(texels.iter().map(|p| p.map(|c| if c.is_finite() { c.max(0.0) } else { 0.0 })));
                let sum: f64 = kd.float_texels[offset as usize..]
                    .iter()
                    .map(|p| luminance(Vec3::new(p[0], p[1], p[2])) as f64)
                    .sum();
                (offset, texture_format::RGBA32F, (sum / n as f64) as f32)
            }
        };
        kd.textures.push(KTexture {
            offset,
            width: t.width,
            height: t.height,
            format,
            sampling: 0,
            transform: [0.0; 6],
        });
        averages.push(avg);
    }
    Ok(averages)
}

/// The kernel's form of a triangle: a corner and the edges from it to the
/// other two.
fn kernel_triangle(t: &Triangle) -> KTriangle {
    let (a, b, c) = (Vec3::from(t.v0), Vec3::from(t.v1), Vec3::from(t.v2));
    KTriangle { v0: a.extend(0.0).to_array(), e1: (b - a).extend(0.0).to_array(), e2: (c - a).extend(0.0).to_array() }
}

/// Radius of a sphere around the geometry, for the environment's power.
fn scene_radius(tris: impl Iterator<Item = KTriangle>) -> f32 {
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for t in tris {
        let v0 = Vec3::from_slice(&t.v0[..3]);
        for p in [v0, v0 + Vec3::from_slice(&t.e1[..3]), v0 + Vec3::from_slice(&t.e2[..3])] {
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    if lo.x > hi.x {
        1.0
    } else {
        (0.5 * (hi - lo).length()).max(1e-3)
    }
}

/// Fill the environment section and its importance table; returns its power
/// estimate for light selection (0 for a black world).
fn build_environment(
    scene: &Scene,
    kd: &mut KernelData,
    entries: &mut material::TextureEntries,
    averages: &[f32],
    radius: f32,
    sampler: Sampler,
) -> Result<f32, BuildError> {
    let mut env = KEnvironment { texture: NONE, light: NONE, rotation_cos: 1.0, ..Default::default() };
    // Power of a distant emitter of mean luminance L seen by a sphere of radius r.
    let power = |l: f32| std::f32::consts::PI * l * 4.0 * std::f32::consts::PI * radius * radius;
    let p = match &scene.environment {
        Environment::Color(c) => {
            if !c.is_finite() || c.min_element() < 0.0 {
                return Err(BuildError::Environment(format!("colour {c} must be finite and non-negative")));
            }
            env.color = c.extend(0.0).to_array();
            power(luminance(*c))
        }
        &Environment::Map { texture, strength, rotation_deg } => {
            let Some(t) = scene.textures.get(texture as usize) else {
                return Err(BuildError::Environment(format!(
                    "map uses texture {texture}, but the scene has {}",
                    scene.textures.len()
                )));
            };
            if !(strength.is_finite() && strength >= 0.0 && rotation_deg.is_finite()) {
                return Err(BuildError::Environment(format!(
                    "strength {strength} and rotation {rotation_deg} must be finite, strength >= 0"
                )));
            }
            let (s, c) = sin_cos_turns(rotation_deg / 360.0);
            env.color = [strength, strength, strength, 0.0];
            // Around in longitude, clamped at the poles.
            let map = TextureMap { wrap: [Wrap::Repeat, Wrap::Clamp], ..Default::default() };
            env.texture = entries.entry(kd, texture, &map);
            env.rotation_cos = c;
            env.rotation_sin = s;
            let table = match sampler {
                Sampler::SobolCp => EnvTable::Peak,
                Sampler::SobolOwen => EnvTable::Compensated,
            };
            (env.table_width, env.table_height) =
                build_env_table(kd, texture as usize, t.width as usize, t.height as usize, table);
            power(strength * averages[texture as usize])
        }
    };
    kd.environment = vec![env];
    Ok(if p.is_finite() { p } else { 0.0 })
}

fn build_camera(cam: &Camera, s: &KernelSettings) -> Result<KCamera, BuildError> {
    if s.width == 0 || s.height == 0 {
        return Err(BuildError::Camera("image width and height must be non-zero"));
    }
    if !(cam.position.is_finite() && cam.look_at.is_finite() && cam.up.is_finite()) {
        return Err(BuildError::Camera("position, target and up must be finite"));
    }
    let view = cam.look_at - cam.position;
    if view.length_squared() == 0.0 {
        return Err(BuildError::Camera("the camera looks at its own position"));
    }
    if view.normalize().cross(cam.up.normalize_or_zero()).length_squared() < 1e-12 {
        return Err(BuildError::Camera("the up vector is parallel to the view direction"));
    }
    if !(cam.vfov_deg > 0.0 && cam.vfov_deg < 180.0) {
        return Err(BuildError::Camera("the vertical field of view must be in (0, 180) degrees"));
    }
    if !(cam.aperture_radius >= 0.0 && cam.aperture_radius.is_finite()) {
        return Err(BuildError::Camera("the aperture radius must be finite and >= 0"));
    }
    let focus =
        if cam.focus_distance.is_finite() && cam.focus_distance > 0.0 { cam.focus_distance } else { view.length() };
    let (forward, right, up) = camera_frame(cam.position, cam.look_at, cam.up);
    Ok(KCamera {
        position: cam.position.extend(0.0).to_array(),
        forward: forward.extend(0.0).to_array(),
        right: right.extend(0.0).to_array(),
        up: up.extend(0.0).to_array(),
        tan_half_fov_y: {
            let (s, c) = sin_cos_turns(cam.vfov_deg / 720.0);
            s / c
        },
        lens_radius: cam.aperture_radius,
        focus_distance: focus,
        width: s.width,
        height: s.height,
        pad: [0; 3],
    })
}
