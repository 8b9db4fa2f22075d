//! One camera path as a state machine ([`Path`]: `start`, `advance` after
//! each trace, `finish`): emission with multiple importance sampling,
//! next-event estimation whose shadow ray is traced with the next ray, the
//! BSDF sample and Russian roulette; and the path's side of the lanes (its
//! ray and throughput kept in a lane of the lane state, the gather of a
//! bounce the lane code shades, with the light cache it reads).
//!
//! A path's value must not depend on how it was traced or shaded: alone,
//! two at a time or in the lanes, it adds the same terms in the same order.
//! Nothing here loops over samples or pixels (the integrator does).
//! It is a part of the integrator module because it compiles into the
//! integrator's loops: as a sibling module (`kernel/path.rs`) the same code
//! made the one-path loop 1.4% more instructions on tatra (more register
//! spills in the x86-64-v3 entry); here the entries compile as before.
//! `tests/kernel.rs` checks the values against analytic scenes and the
//! one-path and lane loops against each other, bit for bit.

use crate::bsdf::{coat_albedo, sheen_share, Bsdf, BsdfAt, Bump, Layers};
use crate::kernel::alpha::{self, has_alpha};
use crate::kernel::bvh::{intersect_closest_with, occluded_with, trace_pair, Hit, RayTests, ShadowQuery};
use crate::kernel::camera::camera_ray;
use crate::kernel::dims::SampleDims;
use crate::kernel::geometry::{hit_geometry, offset_ray_origin, surface_point, vertex_color, SurfacePoint};
use crate::kernel::lanes::{self, DiffuseBounces, DiffuseHits, Lanes3};
use crate::kernel::light::{
    emission, env_axis, env_pmf, env_radiance_and_pdf, sample_light_with_sky, triangle_light_pdf,
};
use crate::kernel::texture::{eval_texture, TexCoords};
use crate::layout::{light_kind, material_flags, material_kind, sampler_kind, KMaterial, KernelGlobals, NONE};
use crate::sampling::{exp_neg, is_black, power_heuristic, CdfSampler, Frame};
use crate::sobol;
use glam::{Vec2, Vec3, Vec3A};

/// The closest hit of a ray and whether its shadow ray (if any) is
/// blocked, the two walked in turns.
#[inline(always)]
pub(super) fn trace_ray(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    o: Vec3A,
    d: Vec3A,
    shadow: Option<&ShadowQuery>,
) -> (Option<Hit>, bool) {
    match shadow {
        None => (intersect_closest_with(test, kg, o, d, f32::INFINITY), false),
        Some(shadow) => trace_pair(test, kg, o, d, shadow),
    }
}

/// Lane `lane` of a vector quantity of the lanes.
#[inline(always)]
fn lane_vec(a: &Lanes3, lane: usize) -> Vec3A {
    Vec3A::new(a[0][lane], a[1][lane], a[2][lane])
}

/// The shadow ray that lane `lane` of `state` holds, if any.
#[inline(always)]
fn lane_shadow(state: &DiffuseBounces, lane: usize) -> Option<ShadowQuery> {
    (state.shadow[lane] != 0).then(|| ShadowQuery {
        origin: lane_vec(&state.shadow_origin, lane),
        dir: lane_vec(&state.shadow_dir, lane),
        tmax: state.shadow_tmax[lane],
    })
}

/// The lanes of the integrator's lane loop: the hits gathered for the lane code
/// and the state of the paths in the lanes.
#[derive(Default)]
pub(super) struct LaneBuffers {
    pub(super) hits: DiffuseHits,
    pub(super) state: DiffuseBounces,
}

/// What the lane loop reads once per call for its gathers: the
/// light table's sampler and the lights picked so far.
pub(super) struct LaneContext<'a> {
    /// `None` for a scene without lights (a table of fewer than 2 entries).
    light_pick: Option<CdfSampler<'a>>,
    /// Lights by index modulo [`LIGHT_CACHE`], with the index + 1 (0: none).
    light_keys: [u32; LIGHT_CACHE],
    lights: [Option<LaneLight>; LIGHT_CACHE],
}

/// Entries of [`LaneContext`]'s light cache.
const LIGHT_CACHE: usize = 8;

/// An emissive triangle as the lane code samples it.
#[derive(Clone, Copy, Debug)]
struct LaneLight {
    v0: [f32; 3],
    e1: [f32; 3],
    e2: [f32; 3],
    /// Not black.
    emission: [f32; 3],
    /// All bits set where the material emits on both sides.
    two_sided: u32,
}

impl<'a> LaneContext<'a> {
    pub(super) fn new(kg: &KernelGlobals<'a>) -> LaneContext<'a> {
        LaneContext {
            light_pick: CdfSampler::new(kg.light_cdf),
            light_keys: [0; LIGHT_CACHE],
            lights: [None; LIGHT_CACHE],
        }
    }

    /// The light that `sample_light` picks with `u_pick` and the probability
    /// of picking it, where the lane code samples it: an emissive triangle
    /// whose material has no emission texture. `None` otherwise (the bounce
    /// goes through the one-path code).
    #[inline(always)]
    fn pick_light(&mut self, kg: &KernelGlobals<'_>, u_pick: f32) -> Option<(LaneLight, f32)> {
        if kg.lights.is_empty() {
            return None;
        }
        let (index, pmf, _) = self.light_pick.map_or((0, 0.0, 0.0), |s| s.sample(u_pick));
        let slot = index % LIGHT_CACHE;
        if self.light_keys[slot] != index as u32 + 1 {
            self.light_keys[slot] = index as u32 + 1;
            self.lights[slot] = Self::lane_light(kg, index);
        }
        self.lights[slot].map(|light| (light, pmf))
    }

    /// Light `index` as the lane code needs it, if it samples that light.
    #[cold]
    fn lane_light(kg: &KernelGlobals<'_>, index: usize) -> Option<LaneLight> {
        let light = kg.lights.get(index)?;
        if light.kind != light_kind::TRIANGLE {
            return None;
        }
        let prim = light.index as usize;
        let mat = &kg.materials[kg.tri_verts[prim].material as usize];
        let emission = Vec3::from_slice(&mat.emission[..3]);
        if mat.emission_texture != NONE || is_black(emission) {
            return None;
        }
        let tri = kg.triangle(prim);
        let xyz = |v: [f32; 4]| [v[0], v[1], v[2]];
        Some(LaneLight {
            v0: xyz(tri.v0),
            e1: xyz(tri.e1),
            e2: xyz(tri.e2),
            emission: emission.to_array(),
            two_sided: if mat.flags & material_flags::EMISSION_TWO_SIDED != 0 { !0 } else { 0 },
        })
    }
}

/// A material the lane code shades: diffuse, without emission, normal map
/// or alpha (a base colour texture is looked up when the bounce is gathered).
#[inline(always)]
pub(super) fn lane_material(m: &KMaterial) -> bool {
    m.kind == material_kind::DIFFUSE
        && m.normal_texture == NONE
        && !has_alpha(m)
        && is_black(Vec3::from_slice(&m.emission[..3]))
}

/// What reaches the end of shadow ray `q` of light `light`: all of it
/// where nothing is in the way, what the alpha surfaces let through where
/// something is (nothing in a scene without them).
#[inline(always)]
fn shadow_light(test: impl RayTests, kg: &KernelGlobals<'_>, q: &ShadowQuery, light: Vec3, blocked: bool) -> Vec3 {
    if !blocked {
        return light;
    }
    if kg.integrator[0].alpha_surfaces == 0 {
        return Vec3::ZERO;
    }
    light * alpha::shadow_transmission(test, kg, q)
}

/// The weight a pick of [`principled`] carries into the path.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Pick {
    /// The part picked, with its probability already out of its weight.
    Whole,
    /// A part of a glass part: what the layers above it leave it towards
    /// the viewer (known once the frame is): a sheen of colour `sheen` and
    /// roughness `sheen_roughness` (black: none), a coat of weight `coat`
    /// and GGX `coat_alpha` (0: none); times `scale`, its share of the pick
    /// out again.
    Under { sheen: Vec3, sheen_roughness: f32, coat: f32, coat_alpha: f32, scale: f32 },
}

impl Pick {
    /// The weight at `mu_o`, `wo`'s `|cos|` to the shading normal.
    #[inline(never)]
    fn weight(&self, mu_o: f32) -> f32 {
        let Pick::Under { sheen, sheen_roughness, coat, coat_alpha, scale } = *self else {
            return 1.0;
        };
        let mut w = scale;
        if sheen != Vec3::ZERO {
            w *= 1.0 - sheen_share(sheen, sheen_roughness, mu_o);
        }
        if coat > 0.0 {
            w *= 1.0 - coat * coat_albedo(mu_o, coat_alpha);
        }
        w
    }
}

/// The principled BSDF of `mat` at texture coordinates `tc`, its metallic
/// and roughness scaled by the texel of its metallic-roughness texture
/// (glTF: B metallic, G roughness; alpha is roughness squared), whether it
/// is its glass, and the weight of the pick. A transmissive surface is
/// glass with probability `t = transmission (x the texture's R) x (1 -
/// metallic)`, Cycles' weight of its Principled glass, picked by `u_lobe`
/// (which is then stretched back over [0, 1) for the part picked): glass of
/// the surface's IOR and roughness tinting each passage by the square root
/// of the base colour and its reflectance by the specular tint, as Cycles';
/// otherwise the rest of the surface, whose
/// metal then has the share `metallic / (1 - t)` (the metal's and the
/// dielectric's weights over what is not glass). The sheen and the clear
/// coat cover the glass too, as Cycles': sheen + `(1 - S)` (coat `c` +
/// `(1 - c A)` glass), `S` and `A` what the sheen and the coat take towards
/// the viewer; the glass part is the sheen alone with probability `S(mu)`, else
/// the coat alone with probability `c A(mu)` (`mu`: `wo`'s cosine to the
/// smooth shading normal; each at most 0.9), else the glass, each weighted
/// back (about 1), so that a path goes through the glass as often as the
/// layers let it. Picking one part per hit, for the light sample and the
/// next direction alike, renders the mixture without bias.
#[inline(never)]
fn principled(
    kg: &KernelGlobals<'_>,
    mat: &KMaterial,
    base: Vec3,
    tc: &TexCoords,
    mu: f32,
    u_lobe: &mut f32,
) -> (Bsdf, bool, Pick) {
    let (mut metallic, mut alpha) = (mat.metallic, mat.alpha);
    if mat.metallic_roughness_texture != NONE {
        let t = eval_texture(kg, mat.metallic_roughness_texture, tc);
        metallic *= t.z;
        alpha *= t.y * t.y;
    }
    // The layers' textures (glTF: the coat's R and G, the sheen's RGB and A).
    let (mut coat, mut coat_alpha) = (mat.coat, mat.coat_alpha);
    if mat.coat_texture != NONE {
        coat *= eval_texture(kg, mat.coat_texture, tc).x;
    }
    if mat.coat_roughness_texture != NONE {
        let g = eval_texture(kg, mat.coat_roughness_texture, tc).y;
        coat_alpha *= g * g;
    }
    let (mut sheen, mut sheen_roughness) = (Vec3::from_array(mat.sheen_color), mat.sheen_roughness);
    if mat.sheen_color_texture != NONE {
        sheen *= eval_texture(kg, mat.sheen_color_texture, tc).truncate();
    }
    if mat.sheen_roughness_texture != NONE {
        sheen_roughness *= eval_texture(kg, mat.sheen_roughness_texture, tc).w;
    }
    let mut layers = Layers {
        specular: mat.specular,
        tint: Vec3::from_array(mat.specular_tint),
        coat,
        coat_alpha,
        sheen,
        sheen_roughness,
        coat_normal: Vec3::Z,
    };
    // The specular tint's texture (glTF: RGB), which the glass part takes too.
    if mat.specular_tint_texture != NONE {
        layers.tint *= eval_texture(kg, mat.specular_tint_texture, tc).truncate();
    }
    if mat.transmission > 0.0 {
        let mut t = mat.transmission;
        if mat.transmission_texture != NONE {
            t *= eval_texture(kg, mat.transmission_texture, tc).x;
        }
        let t = t.clamp(0.0, 1.0) * (1.0 - metallic.clamp(0.0, 1.0));
        if *u_lobe < t {
            *u_lobe /= t;
            return glass_part(mat, base, alpha, &layers, mu, u_lobe);
        }
        if t > 0.0 {
            *u_lobe = (*u_lobe - t) / (1.0 - t);
            metallic /= 1.0 - t;
        }
    }
    // The specular layer's strength texture (glTF: A).
    if mat.specular_texture != NONE {
        layers.specular *= eval_texture(kg, mat.specular_texture, tc).w;
    }
    (Bsdf::Principled { base, metallic, alpha, eta: mat.ior, layers }, false, Pick::Whole)
}

/// The glass part of a principled hit (see [`principled`]): the sheen
/// alone, the coat alone or the glass, picked by `u_lobe` (stretched back
/// over [0, 1) for the part picked).
#[inline(never)]
fn glass_part(
    mat: &KMaterial,
    base: Vec3,
    alpha: f32,
    layers: &Layers,
    mu: f32,
    u_lobe: &mut f32,
) -> (Bsdf, bool, Pick) {
    let (sheen, coat) = (layers.sheen.max(Vec3::ZERO), layers.coat.clamp(0.0, 1.0));
    let mut pick = Pick::Whole;
    if sheen != Vec3::ZERO || coat > 0.0 {
        // A layer alone: no specular layer, a black base.
        let alone = Layers { specular: 0.0, tint: Vec3::ONE, coat: 0.0, sheen: Vec3::ZERO, ..*layers };
        let surface = |layers| Bsdf::Principled { base: Vec3::ZERO, metallic: 0.0, alpha, eta: 1.0, layers };
        let (p_sheen, p_coat) = (
            sheen_share(sheen, layers.sheen_roughness, mu).min(0.9),
            (coat * coat_albedo(mu, layers.coat_alpha)).min(0.9),
        );
        // The part's weight: what the layers above it leave (none: black, 0), times `scale`.
        let under = |sheen: Vec3, coat: f32, scale: f32| Pick::Under {
            sheen,
            sheen_roughness: layers.sheen_roughness,
            coat,
            coat_alpha: layers.coat_alpha,
            scale,
        };
        if *u_lobe < p_sheen {
            *u_lobe /= p_sheen;
            return (surface(Layers { sheen, ..alone }), false, under(Vec3::ZERO, 0.0, 1.0 / p_sheen));
        }
        *u_lobe = (*u_lobe - p_sheen) / (1.0 - p_sheen);
        if *u_lobe < p_coat {
            *u_lobe /= p_coat;
            return (
                surface(Layers { coat: 1.0, ..alone }),
                false,
                under(sheen, 0.0, coat / (p_coat * (1.0 - p_sheen))),
            );
        }
        *u_lobe = (*u_lobe - p_coat) / (1.0 - p_coat);
        pick = under(sheen, coat, 1.0 / ((1.0 - p_sheen) * (1.0 - p_coat)));
    }
    // Cycles' Principled glass: each passage tinted by the square root of
    // the base colour, the reflectance by the specular tint.
    let (tint, specular) = (base.max(Vec3::ZERO).map(f32::sqrt), layers.tint.max(Vec3::ZERO));
    let glass = if alpha > 0.0 {
        Bsdf::RoughDielectric { eta: mat.ior, tint, specular, alpha }
    } else {
        Bsdf::Dielectric { eta: mat.ior, tint, specular }
    };
    (glass, true, pick)
}

/// A shading normal `n` for the viewer at `wo` (unit, `ng . wo > 0`) turned
/// towards the geometric normal `ng`, just enough that the mirror
/// reflection of `wo` leaves above the surface (at least as high as
/// `min(0.9 ng . wo, 0.01)`), as Cycles does for normal maps; `n` itself
/// where it does already. Without it, a normal map that tilts normals
/// away from a grazing viewer sends the glossy lobes below the surface,
/// where the path ends: black spots.
#[inline(never)]
fn valid_reflection(ng: Vec3A, wo: Vec3A, n: Vec3A) -> Vec3A {
    let iz = ng.dot(wo);
    let threshold = (0.9 * iz).min(0.01);
    let r = 2.0 * n.dot(wo) * n - wo;
    if iz.is_nan() || iz <= 0.0 || ng.dot(r) >= threshold {
        return n;
    }
    // In the frame of ng (z) and the part of n across it (x), the normal
    // (nx, nz) whose reflection of wo has height `threshold`.
    let x = (n - ng * n.dot(ng)).normalize_or_zero();
    if x == Vec3A::ZERO {
        return n;
    }
    let ix = wo.dot(x);
    let a = ix * ix + iz * iz;
    let b = 2.0 * (a + iz * threshold);
    let c = (threshold + iz) * (threshold + iz);
    let root = (b * b - 4.0 * a * c).max(0.0).sqrt();
    let nz2 = 0.25 * if ix < 0.0 { b + root } else { b - root } / a;
    let (nx, nz) = ((1.0 - nz2).max(0.0).sqrt(), nz2.max(0.0).sqrt());
    (x * nx + ng * nz).normalize_or_zero()
}

/// The shading normal `ns` (unit, on the front side) bent by the
/// tangent-space normal map `texture` (the surface's, or its coat's) at the
/// hit: glTF's frame of the interpolated normal, the interpolated tangent
/// made orthogonal to it, and the
/// bitangent `cross(n, t) * w`; the texel's X and Y scaled by
/// `scale`. Where the frame or the result degenerates, `ns`.
#[inline(never)]
fn normal_mapped(kg: &KernelGlobals<'_>, texture: u32, scale: f32, hit: &Hit, ns: Vec3A, tc: &TexCoords) -> Vec3A {
    let tv = &kg.tri_verts[hit.prim as usize];
    let (Some(t0), Some(t1), Some(t2)) =
        (kg.tangents.get(tv.v[0] as usize), kg.tangents.get(tv.v[1] as usize), kg.tangents.get(tv.v[2] as usize))
    else {
        return ns;
    };
    let (u, v) = (hit.u, hit.v);
    let w = 1.0 - u - v;
    let t = |k: usize| w * t0[k] + u * t1[k] + v * t2[k];
    let tangent = Vec3A::new(t(0), t(1), t(2));
    let tangent = (tangent - ns * ns.dot(tangent)).normalize_or_zero();
    if tangent == Vec3A::ZERO {
        return ns;
    }
    let sign = if t(3) < 0.0 { -1.0 } else { 1.0 };
    let bitangent = ns.cross(tangent) * sign;
    let texel = eval_texture(kg, texture, tc);
    let m = Vec3A::new((2.0 * texel.x - 1.0) * scale, (2.0 * texel.y - 1.0) * scale, 2.0 * texel.z - 1.0);
    let n = (tangent * m.x + bitangent * m.y + ns * m.z).normalize_or_zero();
    if n == Vec3A::ZERO {
        ns
    } else {
        n
    }
}

#[inline]
fn max_component(v: Vec3) -> f32 {
    v.x.max(v.y).max(v.z)
}

/// One camera path between bounces: the ray to trace next and what the
/// path has gathered.
pub(super) struct Path {
    pub(super) o: Vec3A,
    pub(super) d: Vec3A,
    radiance: Vec3,
    throughput: Vec3,
    /// The product of `eta'^2` over the path's refractions: the factor by
    /// which refraction compressed its radiance (1 outside glass, 2.25
    /// inside glass of IOR 1.5 entered from air), which Russian roulette
    /// takes out again, as pbrt-v4 does, so that a path is not ended for
    /// being inside glass. Such a path is not shaded in the lanes. Always 1
    /// for the paper's sampler, which keeps the roulette of its saved images.
    eta_scale: f32,
    /// Density of the direction that led here, for MIS; delta scattering
    /// (and the camera) gives full weight to what is hit.
    prev_pdf: f32,
    prev_delta: bool,
    /// The axis about which the bounce that led here sampled a constant
    /// environment (`light::env_axis`), for the sky's density in MIS.
    prev_axis: Vec3A,
    /// The bounce that led here drew a constant sky's light sample from its
    /// BSDF: the sky's density is the light pick's times `prev_pdf`.
    prev_sky_bsdf: bool,
    bounce: u32,
    /// Alpha surfaces passed: along the whole path, and since the last bounce.
    transparent: u32,
    passed: u32,
    /// The last bounce's shadow ray and what it brings if unblocked: traced
    /// together with the next ray (the two are independent), added before
    /// anything that ray finds, so the sum keeps its order.
    pub(super) pending: Option<(ShadowQuery, Vec3)>,
    /// In the lane loop: the ray (`o`, `d`), `throughput`,
    /// `prev_pdf` (with `prev_delta` false) and the pending shadow ray are
    /// not these fields but the slot's lane of the loop's
    /// [`DiffuseBounces`], where the last (lane) bounce left them.
    in_lanes: bool,
}

impl Path {
    #[inline(always)]
    pub(super) fn start(kg: &KernelGlobals<'_>, dims: &SampleDims<'_>, x: u32, y: u32) -> Path {
        let c = dims.camera();
        let pair = |d: u32| Vec2::new(c[d as usize], c[d as usize + 1]);
        let (o, d) = camera_ray(&kg.camera[0], x, y, pair(sobol::FILTER_U), pair(sobol::LENS_U));
        Path {
            o,
            d,
            radiance: Vec3::ZERO,
            throughput: Vec3::ONE,
            eta_scale: 1.0,
            prev_pdf: 0.0,
            prev_delta: true,
            prev_axis: Vec3A::ZERO,
            prev_sky_bsdf: false,
            bounce: 0,
            transparent: 0,
            passed: 0,
            pending: None,
            in_lanes: false,
        }
    }

    /// The closest hit of the ray and whether the pending shadow ray (if
    /// any) is blocked, the two walked in turns.
    #[inline(always)]
    fn trace(&self, test: impl RayTests, kg: &KernelGlobals<'_>) -> (Option<Hit>, bool) {
        trace_ray(test, kg, self.o, self.d, self.pending.as_ref().map(|p| &p.0))
    }

    /// Trace and advance the path until it ends.
    #[inline(always)]
    pub(super) fn run_alone(&mut self, test: impl RayTests, kg: &KernelGlobals<'_>, dims: &SampleDims<'_>) {
        loop {
            let (hit, blocked) = self.trace(test, kg);
            if !self.advance(test, kg, dims, hit, blocked) {
                return;
            }
        }
    }

    /// The path was traced (`hit` for its ray, `blocked` for its pending
    /// shadow ray): gather what was found and pick the next ray. False
    /// when the path has ended.
    #[inline(always)]
    pub(super) fn advance(
        &mut self,
        test: impl RayTests,
        kg: &KernelGlobals<'_>,
        dims: &SampleDims<'_>,
        hit: Option<Hit>,
        blocked: bool,
    ) -> bool {
        self.settle_shadow(test, kg, blocked);
        self.advance_hit(kg, dims, hit)
    }

    /// The ray to trace next and the pending shadow ray: the fields, or
    /// lane `lane` of `state` where the path is in the lanes.
    #[inline(always)]
    pub(super) fn ray(&self, state: &DiffuseBounces, lane: usize) -> (Vec3A, Vec3A, Option<ShadowQuery>) {
        if self.in_lanes {
            (lane_vec(&state.o, lane), lane_vec(&state.d, lane), lane_shadow(state, lane))
        } else {
            (self.o, self.d, self.pending.as_ref().map(|p| p.0))
        }
    }

    /// [`Path::settle_shadow`] for a path that may be in the lanes.
    #[inline(always)]
    pub(super) fn settle_shadow_in(
        &mut self,
        test: impl RayTests,
        kg: &KernelGlobals<'_>,
        state: &DiffuseBounces,
        lane: usize,
        blocked: bool,
    ) {
        if !self.in_lanes {
            return self.settle_shadow(test, kg, blocked);
        }
        if let Some(q) = lane_shadow(state, lane) {
            self.radiance += shadow_light(test, kg, &q, lane_vec(&state.shadow_light, lane).into(), blocked);
        }
    }

    /// A path in the lanes (its shadow ray settled) takes its ray,
    /// throughput and density from lane `lane` of `state` into its fields,
    /// for the one-path code.
    #[inline(always)]
    pub(super) fn leave_lanes(&mut self, kg: &KernelGlobals<'_>, state: &DiffuseBounces, lane: usize) {
        if !self.in_lanes {
            return;
        }
        self.o = lane_vec(&state.o, lane);
        self.d = lane_vec(&state.d, lane);
        self.throughput = lane_vec(&state.throughput, lane).into();
        self.prev_pdf = state.pdf[lane];
        self.prev_delta = false;
        self.prev_axis = env_axis(kg, lane_vec(&state.axis, lane), false);
        self.prev_sky_bsdf = false;
        self.in_lanes = false;
    }

    /// The pending shadow ray was traced: add what it brings unless it is
    /// `blocked`.
    #[inline(always)]
    fn settle_shadow(&mut self, test: impl RayTests, kg: &KernelGlobals<'_>, blocked: bool) {
        if let Some((q, light)) = self.pending.take() {
            self.radiance += shadow_light(test, kg, &q, light, blocked);
        }
    }

    /// Whether the path meets the surface at `sp` of alpha material `mat`
    /// rather than passing it. The bounce's transparency dimension decides
    /// for its first such surface, hashed with the count for the later
    /// ones; past the last bounce (which has no dimensions) a hash of the
    /// camera's first dimension and the bounce.
    #[inline(never)]
    fn meets(&self, kg: &KernelGlobals<'_>, dims: &SampleDims<'_>, mat: &KMaterial, sp: &SurfacePoint) -> bool {
        let r = if self.bounce < kg.integrator[0].max_bounces {
            alpha::decision(dims.bounce(self.bounce)[sobol::TRANSPARENCY as usize], self.passed)
        } else {
            alpha::decision(dims.camera()[sobol::FILTER_U as usize], 1 + self.bounce + self.passed)
        };
        alpha::meets(mat, alpha::coverage(kg, mat, &sp.tc, sp.color), r)
    }

    /// The path passes the surface at `sp` (not there for it): on along the
    /// same ray, no bounce taken. False once it has passed
    /// `max_transparent_bounces` surfaces.
    #[inline(never)]
    fn pass(&mut self, kg: &KernelGlobals<'_>, sp: &SurfacePoint) -> bool {
        if self.transparent >= kg.integrator[0].max_transparent_bounces {
            return false;
        }
        self.transparent += 1;
        self.passed += 1;
        self.o = offset_ray_origin(sp.p, if sp.front { -sp.ng } else { sp.ng });
        true
    }

    /// [`Path::advance`] once the shadow ray is settled.
    #[inline(always)]
    pub(super) fn advance_hit(&mut self, kg: &KernelGlobals<'_>, dims: &SampleDims<'_>, hit: Option<Hit>) -> bool {
        let integ = &kg.integrator[0];
        let d = self.d;
        // The environment where nothing is hit.
        let Some(hit) = hit else {
            let (le, pdf) = if self.prev_sky_bsdf {
                (env_radiance_and_pdf(kg, d, self.prev_axis, false).0, env_pmf(kg) * self.prev_pdf)
            } else {
                env_radiance_and_pdf(kg, d, self.prev_axis, !self.prev_delta)
            };
            if !is_black(le) {
                let w = if self.prev_delta { 1.0 } else { power_heuristic(1.0, self.prev_pdf, 1.0, pdf) };
                self.radiance += self.throughput * le * w;
            }
            return false;
        };
        let sp = surface_point(kg, &hit, d);
        let mat = &kg.materials[sp.material as usize];
        if !sp.front && mat.absorption != [0.0; 3] {
            // The segment ran inside the material's volume.
            self.throughput *= Vec3::from_array(mat.absorption.map(|a| exp_neg(-a * hit.t)));
        }
        if has_alpha(mat) && !self.meets(kg, dims, mat, &sp) {
            return self.pass(kg, &sp);
        }

        // Emission seen by this ray, weighted against light sampling.
        let le = emission(kg, sp.material, &sp.tc, sp.front);
        if !is_black(le) {
            let w = if self.prev_delta {
                1.0
            } else {
                let cos_light = sp.ng.dot(d);
                power_heuristic(1.0, self.prev_pdf, 1.0, triangle_light_pdf(kg, hit.prim, sp.area, hit.t, cos_light))
            };
            self.radiance += self.throughput * le * w;
        }
        if self.bounce >= integ.max_bounces {
            return false;
        }
        let u = dims.bounce(self.bounce);
        let pair = |d: u32| Vec2::new(u[d as usize], u[d as usize + 1]);

        // Build the BSDF in a shading frame on the side the ray came from
        // (glass keeps the outside frame and sees which side from wo).
        let mut color = Vec3::from_slice(&mat.base_color[..3]);
        if mat.base_color_texture != NONE {
            color *= eval_texture(kg, mat.base_color_texture, &sp.tc).truncate();
        }
        if !kg.colors.is_empty() {
            color *= sp.color.truncate();
        }
        let wo = -d;
        let mut u_lobe = u[sobol::BSDF_LOBE as usize];
        let (bsdf, glass, pick) = match mat.kind {
            material_kind::DIELECTRIC if mat.flags & material_flags::ROUGH != 0 => {
                let glass = Bsdf::RoughDielectric { eta: mat.ior, tint: color, specular: Vec3::ONE, alpha: mat.alpha };
                (glass, true, Pick::Whole)
            }
            material_kind::DIELECTRIC => {
                (Bsdf::Dielectric { eta: mat.ior, tint: color, specular: Vec3::ONE }, true, Pick::Whole)
            }
            material_kind::CONDUCTOR => (Bsdf::Conductor { f0: color, alpha: mat.alpha }, false, Pick::Whole),
            material_kind::PRINCIPLED => principled(kg, mat, color, &sp.tc, sp.ns.dot(wo).abs(), &mut u_lobe),
            _ => (Bsdf::Diffuse { albedo: color }, false, Pick::Whole),
        };
        let ng = if glass || sp.front { sp.ng } else { -sp.ng };
        // A normal map's normal, where the glossy lobes' is turned from it
        // (Cycles' valid specular reflection), stays the diffuse lobes'.
        let mut diffuse_normal = None;
        let ns = if mat.normal_texture == NONE {
            if ng.dot(sp.ns) < 0.0 {
                -sp.ns
            } else {
                sp.ns
            }
        } else {
            let mapped = normal_mapped(kg, mat.normal_texture, mat.normal_scale, &hit, sp.ns, &sp.tc);
            let mapped = if ng.dot(mapped) < 0.0 { -mapped } else { mapped };
            if glass {
                mapped
            } else {
                let valid = valid_reflection(ng, wo, mapped);
                if valid != mapped {
                    diffuse_normal = Some(mapped);
                }
                valid
            }
        };
        // A shading normal bent away from the viewer gives no usable frame.
        let n = if ns.dot(wo).signum() == ng.dot(wo).signum() { ns } else { ng };
        let frame = Frame::from_normal(n.into());
        let wo_local = frame.to_local(wo.into());
        if pick != Pick::Whole {
            self.throughput *= pick.weight(wo_local.z.abs());
        }
        // A normal map's bent normal takes Cycles' bump correction against
        // the smooth normal (the same side as the bent one).
        let bump = (mat.normal_texture != NONE && !glass).then(|| {
            let smooth = if ng.dot(sp.ns) < 0.0 { -sp.ns } else { sp.ns };
            let diffuse = diffuse_normal.map_or(Vec3::Z, |d| frame.to_local(d.into()).normalize());
            Bump { smooth: frame.to_local(smooth.into()), diffuse }
        });
        // A coat with a normal map of its own: that normal, made valid for
        // reflection as the surface's is, in the surface's frame.
        // (By value: a borrow of `bsdf` would keep it in memory for the rest of the bounce.)
        let bsdf = match bsdf {
            Bsdf::Principled { base, metallic, alpha, eta, mut layers } if mat.coat_normal_texture != NONE => {
                let cn = normal_mapped(kg, mat.coat_normal_texture, mat.coat_normal_scale, &hit, sp.ns, &sp.tc);
                let cn = valid_reflection(ng, wo, if ng.dot(cn) < 0.0 { -cn } else { cn });
                let local = frame.to_local(cn.into());
                if local.z > 0.0 {
                    layers.coat_normal = local.normalize();
                }
                Bsdf::Principled { base, metallic, alpha, eta, layers }
            }
            other => other,
        };
        // The principled surface and bent normals are worked out once for
        // both uses; the plain kinds evaluate as they are.
        let seen = (bump.is_some() || matches!(bsdf, Bsdf::Principled { .. })).then(|| bsdf.at(wo_local, bump));

        // Sample direct light (next-event estimation), weighted against BSDF
        // sampling; its shadow ray is traced with the next ray.
        let axis = env_axis(kg, n, glass);
        // A constant sky is drawn from the BSDF itself where the cosine
        // about the normal misses its lobes (see `light`); a Lambertian
        // surface, normal-mapped or not, keeps the cosine.
        let sky_bsdf = axis != Vec3A::ZERO
            && kg.environment[0].texture == NONE
            && !matches!(bsdf, Bsdf::Diffuse { .. })
            && seen.as_ref().is_none_or(BsdfAt::sky_from_bsdf);
        if !bsdf.is_delta() {
            let u_pick = u[sobol::LIGHT_PICK as usize];
            let draw = |u: Vec2| {
                let s = match &seen {
                    Some(seen) => seen.sample_split(u),
                    None => bsdf.sample(wo_local, u, 0.5),
                }?;
                Some((Vec3A::from(frame.to_world(s.wi)), s.weight * s.pdf, s.pdf))
            };
            if let Some(ls) =
                sample_light_with_sky(kg, sp.p, axis, u_pick, pair(sobol::LIGHT_U), sky_bsdf.then_some(draw))
            {
                let same_side = ls.wi.dot(ng) > 0.0;
                let (f, bsdf_pdf) = match (ls.bsdf, &seen) {
                    (Some(parts), _) => parts,
                    (None, Some(seen)) => seen.eval(frame.to_local(ls.wi.into())),
                    (None, None) => bsdf.eval(wo_local, frame.to_local(ls.wi.into())),
                };
                if same_side && !is_black(f) {
                    let origin = offset_ray_origin(sp.p, ng);
                    let tmax = if ls.dist.is_finite() { ls.dist * (1.0 - 1e-4) } else { f32::INFINITY };
                    // A delta light cannot be hit by a BSDF ray: full weight.
                    let w = if ls.delta { 1.0 } else { power_heuristic(1.0, ls.pdf, 1.0, bsdf_pdf) };
                    let light = self.throughput * f * ls.radiance * (w / ls.pdf);
                    self.pending = Some((ShadowQuery { origin, dir: ls.wi, tmax }, light));
                }
            }
        }

        // Sample the BSDF for the next direction.
        let u_bsdf = pair(sobol::BSDF_U);
        let sampled = match &seen {
            Some(seen) => seen.sample(u_bsdf, u_lobe),
            None => bsdf.sample(wo_local, u_bsdf, u_lobe),
        };
        let Some(bs) = sampled else {
            return false;
        };
        let wi = Vec3A::from(frame.to_world(bs.wi));
        // Reflection must leave on the viewer's side of the true surface,
        // transmission on the other: anything else leaks light.
        let leaves_front = wi.dot(ng) > 0.0;
        // (Every direction of a surface that is not glass is a reflection,
        // a diffuse lobe's about its own normal too.)
        let reflects = !glass || bs.wi.z * wo_local.z > 0.0;
        if leaves_front != (reflects == (wo.dot(ng) > 0.0)) || is_black(bs.weight) {
            return false;
        }
        self.throughput *= bs.weight;
        let paper = integ.sampler == sampler_kind::SOBOL_CP;
        if let Some(eta) = bsdf.refraction_eta().filter(|_| !reflects && !paper) {
            let etap = if wo_local.z > 0.0 { eta } else { 1.0 / eta };
            self.eta_scale *= etap * etap;
            // Back outside it is 1, not 1 up to rounding: the lanes'
            // roulette, without it, then decides the same.
            if (self.eta_scale - 1.0).abs() < 1e-3 {
                self.eta_scale = 1.0;
            }
        }
        self.prev_pdf = bs.pdf;
        self.prev_delta = bs.delta;
        self.prev_axis = axis;
        self.prev_sky_bsdf = sky_bsdf;
        self.bounce += 1;
        self.passed = 0;

        // Possibly end the path with Russian roulette.
        if self.bounce > integ.rr_start_bounce {
            let q = (max_component(self.throughput) * self.eta_scale).min(1.0);
            if q.is_nan() || q <= 0.0 || u[sobol::TERMINATE as usize] >= q {
                return false;
            }
            self.throughput /= q;
        }
        self.o = offset_ray_origin(sp.p, if leaves_front { ng } else { -ng });
        self.d = wi;
        true
    }

    /// Put the bounce at `hit` into lane `lane` of the buffers' hits where
    /// the lane code shades it (see [`lanes`](super::lanes)), and the
    /// path's ray direction and throughput into its state there unless the
    /// path is in the lanes already: a diffuse surface without emission
    /// (its base colour texture looked up here), a bounce below the limit,
    /// and an emissive triangle without emission texture picked for
    /// next-event estimation. False, with nothing written, for every other
    /// bounce.
    #[inline(always)]
    pub(super) fn gather_diffuse(
        &self,
        kg: &KernelGlobals<'_>,
        ctx: &mut LaneContext<'_>,
        dims: &SampleDims<'_>,
        hit: &Hit,
        buffers: &mut LaneBuffers,
        lane: usize,
    ) -> bool {
        let integ = &kg.integrator[0];
        // Inside glass the roulette weighs the refractions' compression,
        // which the lanes do not carry: such a path stays here.
        if self.bounce >= integ.max_bounces || self.eta_scale != 1.0 {
            return false;
        }
        let prim = hit.prim as usize;
        let tv = &kg.tri_verts[prim];
        let mat = &kg.materials[tv.material as usize];
        if !lane_material(mat) {
            return false;
        }
        let units = dims.bounce(self.bounce);
        let Some((light, pmf)) = ctx.pick_light(kg, units[sobol::LIGHT_PICK as usize]) else {
            return false;
        };

        let (hits, state) = (&mut buffers.hits, &mut buffers.state);
        let put = |a: &mut Lanes3, v: [f32; 3]| {
            for (c, x) in a.iter_mut().zip(v) {
                c[lane] = x;
            }
        };
        let (p, n, ns) = hit_geometry(kg, hit);
        put(&mut hits.p, p.to_array());
        put(&mut hits.n, n.to_array());
        put(&mut hits.ns, ns.to_array());
        // The albedo as `advance_hit` forms it: the texture at the hit's
        // coordinates (interpolated as `surface_point` does) times the colour.
        let mut color = Vec3::from_slice(&mat.base_color[..3]);
        if mat.base_color_texture != NONE {
            color *= eval_texture(kg, mat.base_color_texture, &TexCoords::at(kg, tv, hit.u, hit.v)).truncate();
        }
        if !kg.colors.is_empty() {
            color *= vertex_color(kg, tv, hit.u, hit.v).truncate();
        }
        put(&mut hits.albedo, color.to_array());
        if !self.in_lanes {
            put(&mut state.d, self.d.to_array());
            put(&mut state.throughput, self.throughput.to_array());
        }
        for k in lanes::LANE_DIMS.map(|k| k as usize) {
            hits.dims[k][lane] = units[k];
        }
        hits.roulette[lane] = if self.bounce + 1 > integ.rr_start_bounce { !0 } else { 0 };
        put(&mut hits.light_v0, light.v0);
        put(&mut hits.light_e1, light.e1);
        put(&mut hits.light_e2, light.e2);
        hits.light_pmf[lane] = pmf;
        put(&mut hits.light_emission, light.emission);
        hits.light_two_sided[lane] = light.two_sided;
        true
    }

    /// The lane code shaded the path's bounce (gathered by
    /// [`Path::gather_diffuse`]) into lane `lane` of `state`: where the
    /// path goes on, it stays there (in the lanes); where it has ended, its
    /// shadow ray (if any) is taken out for [`Path::finish`] and the answer
    /// is false.
    #[inline(always)]
    pub(super) fn stay_in_lanes(&mut self, state: &DiffuseBounces, lane: usize) -> bool {
        if state.live[lane] == 0 {
            self.in_lanes = false;
            self.pending = lane_shadow(state, lane).map(|query| (query, lane_vec(&state.shadow_light, lane).into()));
            return false;
        }
        self.in_lanes = true;
        self.bounce += 1;
        self.passed = 0;
        true
    }

    /// The path's radiance once it has ended: a shadow ray still pending
    /// (the path ended after sampling a light) is traced alone.
    #[inline(always)]
    pub(super) fn finish(self, test: impl RayTests, kg: &KernelGlobals<'_>) -> Vec3 {
        let mut radiance = self.radiance;
        if let Some((shadow, light)) = self.pending {
            let blocked = occluded_with(test, kg, shadow.origin, shadow.dir, shadow.tmax);
            radiance += shadow_light(test, kg, &shadow, light, blocked);
        }
        radiance
    }
}

#[cfg(test)]
mod tests {
    use super::valid_reflection;
    use crate::sampling::{sample_uniform_sphere, XorShift64};
    use glam::{Vec2, Vec3A};

    /// Where the mirror reflection about a bent normal would leave below
    /// the surface, the normal turns towards the geometric one until it
    /// leaves at the threshold height; elsewhere it stays.
    #[test]
    fn bent_normals_are_turned_until_the_reflection_clears_the_surface() {
        let mut rng = XorShift64(0x1234_5678_9abc_def0);
        let mut unit = || Vec3A::from(sample_uniform_sphere(Vec2::new(rng.next_f32(), rng.next_f32())));
        let ng = Vec3A::Z;
        let (mut turned, mut kept) = (0, 0);
        for _ in 0..100_000 {
            let (mut wo, mut n) = (unit(), unit());
            wo.z = wo.z.abs().max(1e-3);
            n.z = n.z.abs().max(0.05);
            let (wo, n) = (wo.normalize(), n.normalize());
            let t = (0.9 * wo.z).min(0.01);
            let m = valid_reflection(ng, wo, n);
            assert!((m.length() - 1.0).abs() < 1e-4, "{m}");
            let r = 2.0 * m.dot(wo) * m - wo;
            if (2.0 * n.dot(wo) * n - wo).z >= t {
                assert_eq!(m, n);
                kept += 1;
            } else {
                assert!((r.z - t).abs() < 2e-3, "wo {wo} n {n}: reflection height {} for threshold {t}", r.z);
                assert!(m.z >= n.z - 1e-6, "turned towards ng");
                turned += 1;
            }
        }
        assert!(turned > 1000 && kept > 1000, "{turned} turned, {kept} kept");
    }
}
