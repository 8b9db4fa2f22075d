//! Lights for next-event estimation: emissive triangles, the environment
//! (a constant colour, or an equirectangular map importance-sampled from a
//! piecewise-constant 2D table) and punctual lights (point, spot,
//! directional; glTF KHR_lights_punctual), picked by a power-proportional CDF.
//!
//! A constant environment is sampled from a surface cosine-weighted about
//! its normal (`env_axis`): on a diffuse surface that is the BSDF's own
//! density, where a uniform sphere sends half its samples below the
//! surface. The density then depends on the surface as well as the
//! direction, so a BSDF ray that meets the sky is weighed with the axis of
//! the bounce it left. Surfaces that transmit, and the paper's sampler
//! (whose images keep their bits), sample the whole sphere uniformly.
//!
//! On a surface that is not all but diffuse (a metal, a coat, a glossy
//! layer seen at a grazing angle: `bsdf::BsdfAt::sky_from_bsdf`; a
//! Lambertian surface keeps the cosine), the cosine misses the lobes that hold
//! the light, and the path draws a constant sky's direction from the BSDF
//! itself instead (`sample_light_with_sky`). The light sample and the BSDF
//! sample then have one density (times the light pick's), and a BSDF ray
//! that meets the sky is weighed with it (`Path::prev_sky_bsdf`).
//!
//! Punctual lights are deltas: sampling one gives its only direction with a
//! discrete probability (the selection pmf), no BSDF-sampled ray can hit one,
//! so next-event estimation gives them MIS weight 1. Units: one candela is one
//! W/sr, one lux one W/m^2 (see [`crate::layout::KLight`]).

use super::alpha::{coverage, has_alpha, presence};
use super::geometry::vertex_color;
use super::texture::{eval_texture, TexCoords};
use crate::layout::{light_kind, material_flags, sampler_kind, KernelGlobals, NONE};
use crate::sampling::{
    acos, atan2, is_black, sample_cdf, sample_cosine_hemisphere, sample_uniform_sphere, sample_uniform_triangle,
    sin_cos_turns, uniform_sphere_pdf, Frame,
};
use glam::{Vec2, Vec3, Vec3A, Vec4};
use std::f32::consts::{FRAC_1_PI, PI};

/// A sampled direction towards a light.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    pub wi: Vec3A,
    /// Distance to the sampled point; infinite for the environment.
    pub dist: f32,
    pub radiance: Vec3,
    /// Solid-angle density, including the probability of picking the light;
    /// for a delta light, the probability of picking it.
    pub pdf: f32,
    /// A punctual light: `radiance` is the irradiance it gives at normal
    /// incidence and the sample takes MIS weight 1.
    pub delta: bool,
    /// A constant sky's direction drawn from the surface's BSDF (see
    /// [`sample_light`]): the BSDF's `f cos` there and its density.
    pub bsdf: Option<(Vec3, f32)>,
}

/// glTF's spot falloff (the KHR_lights_punctual reference implementation):
/// with `t` linear in the cosine of the angle to the axis, 0 at the outer
/// cone and 1 at the inner one, the intensity is scaled by `t^2`; exactly 1
/// inside the inner cone, exactly 0 outside the outer one (a step when the
/// two cones are equal).
#[inline]
pub fn spot_falloff(cos_angle: f32, cos_inner: f32, cos_outer: f32) -> f32 {
    if cos_angle >= cos_inner {
        1.0
    } else if cos_angle <= cos_outer {
        0.0
    } else {
        let t = ((cos_angle - cos_outer) / (cos_inner - cos_outer)).clamp(0.0, 1.0);
        t * t
    }
}

/// Radiance emitted by material `m` at texture coordinates `tc`, seen from the
/// front side or not.
#[inline]
pub fn emission(kg: &KernelGlobals<'_>, m: u32, tc: &TexCoords, front: bool) -> Vec3 {
    let mat = &kg.materials[m as usize];
    let e = Vec3::from_slice(&mat.emission[..3]);
    if is_black(e) || (!front && mat.flags & material_flags::EMISSION_TWO_SIDED == 0) {
        return Vec3::ZERO;
    }
    if mat.emission_texture == NONE {
        e
    } else {
        e * eval_texture(kg, mat.emission_texture, tc).truncate()
    }
}

/// World direction to map direction (undo the rotation about +y).
#[inline]
fn to_map(kg: &KernelGlobals<'_>, d: Vec3A) -> Vec3A {
    let env = &kg.environment[0];
    let (c, s) = (env.rotation_cos, env.rotation_sin);
    Vec3A::new(c * d.x - s * d.z, d.y, s * d.x + c * d.z)
}

#[inline]
fn from_map(kg: &KernelGlobals<'_>, d: Vec3A) -> Vec3A {
    let env = &kg.environment[0];
    let (c, s) = (env.rotation_cos, env.rotation_sin);
    Vec3A::new(c * d.x + s * d.z, d.y, -s * d.x + c * d.z)
}

/// Texture coordinates (u right, t down the rows) of a unit map direction,
/// Blender's equirectangular convention: u = 0.5 + atan2(z, x) / 2pi,
/// t = acos(y) / pi (row 0 looks straight up).
#[inline(always)]
fn equirect_uv(d: Vec3A) -> Vec2 {
    Vec2::new(0.5 + atan2(d.z, d.x) * (0.5 / PI), acos(d.y) * (1.0 / PI))
}

/// The axis about which next-event estimation from a surface samples a
/// constant environment: the surface's normal `n` (unit, on the viewer's
/// side), or zero (the whole sphere, uniformly) where the surface
/// `transmits` and for the paper's sampler. See the module's documentation.
#[inline(always)]
pub fn env_axis(kg: &KernelGlobals<'_>, n: Vec3A, transmits: bool) -> Vec3A {
    if transmits || kg.integrator[0].sampler == sampler_kind::SOBOL_CP {
        Vec3A::ZERO
    } else {
        n
    }
}

/// Solid-angle density of sampling a constant environment towards unit
/// direction `d` about `axis` (see [`env_axis`]).
#[inline(always)]
fn constant_env_pdf(d: Vec3A, axis: Vec3A) -> f32 {
    if axis == Vec3A::ZERO {
        uniform_sphere_pdf()
    } else {
        axis.dot(d).max(0.0) * FRAC_1_PI
    }
}

/// Radiance arriving from the environment along unit direction `d`.
#[inline]
pub fn env_radiance(kg: &KernelGlobals<'_>, d: Vec3A) -> Vec3 {
    env_lookup(kg, d, Vec3A::ZERO, false).0
}

/// The environment along unit direction `d`: its radiance, and (where
/// `with_pdf`, else 0) the solid-angle density of sampling it towards `d`
/// from a surface of axis `axis` ([`env_axis`]; a map's density does not
/// depend on it), without the light selection probability. The map's
/// coordinates are worked out once for both, so that a light sample and a
/// ray that meets the sky find them to the bit alike.
#[inline(always)]
fn env_lookup(kg: &KernelGlobals<'_>, d: Vec3A, axis: Vec3A, with_pdf: bool) -> (Vec3, f32) {
    let env = &kg.environment[0];
    let color = Vec3::from_slice(&env.color[..3]);
    if env.texture == NONE {
        return (color, if with_pdf { constant_env_pdf(d, axis) } else { 0.0 });
    }
    let md = to_map(kg, d);
    let uv = equirect_uv(md);
    let radiance = color * eval_texture(kg, env.texture, &TexCoords::set0(uv)).truncate();
    (radiance, if with_pdf { env_table_pdf(kg, md, uv) } else { 0.0 })
}

/// Solid-angle density of sampling the environment towards `d` from a
/// surface of axis `axis`, excluding the light selection probability.
#[inline]
fn env_direction_pdf(kg: &KernelGlobals<'_>, d: Vec3A, axis: Vec3A) -> f32 {
    if kg.environment[0].texture == NONE {
        return constant_env_pdf(d, axis);
    }
    let md = to_map(kg, d);
    env_table_pdf(kg, md, equirect_uv(md))
}

/// [`env_direction_pdf`] of a map direction `md` whose coordinates are `uv`.
#[inline(always)]
fn env_table_pdf(kg: &KernelGlobals<'_>, md: Vec3A, uv: Vec2) -> f32 {
    let env = &kg.environment[0];
    let (w, h) = (env.table_width as usize, env.table_height as usize);
    let sin_theta = (1.0 - md.y * md.y).max(0.0).sqrt();
    if sin_theta <= 0.0 {
        return 0.0;
    }
    let col = ((uv.x - uv.x.floor()) * w as f32).min(w as f32 - 1.0) as usize;
    let row = (uv.y * h as f32).min(h as f32 - 1.0) as usize;
    let marginal = kg.env_marginal_cdf[row + 1] - kg.env_marginal_cdf[row];
    let cond = &kg.env_conditional_cdf[row * (w + 1)..];
    let conditional = cond[col + 1] - cond[col];
    marginal * h as f32 * conditional * w as f32 / (2.0 * PI * PI * sin_theta)
}

/// The probability with which [`sample_light`] picks the environment.
#[inline(always)]
pub fn env_pmf(kg: &KernelGlobals<'_>) -> f32 {
    kg.lights.get(kg.environment[0].light as usize).map_or(0.0, |l| l.pmf)
}

/// Density with which [`sample_light`] picks direction `d` on the
/// environment from a surface of axis `axis` ([`env_axis`]).
#[inline]
pub fn env_pdf(kg: &KernelGlobals<'_>, d: Vec3A, axis: Vec3A) -> f32 {
    let env = &kg.environment[0];
    match kg.lights.get(env.light as usize) {
        Some(l) => l.pmf * env_direction_pdf(kg, d, axis),
        None => 0.0,
    }
}

/// [`env_radiance`] and (where `with_pdf`, else 0) [`env_pdf`] of one
/// direction `d`, the map's coordinates worked out once.
#[inline(always)]
pub fn env_radiance_and_pdf(kg: &KernelGlobals<'_>, d: Vec3A, axis: Vec3A, with_pdf: bool) -> (Vec3, f32) {
    let pmf = if with_pdf { env_pmf(kg) } else { 0.0 };
    let (radiance, pdf) = env_lookup(kg, d, axis, pmf > 0.0);
    (radiance, if pmf > 0.0 { pmf * pdf } else { 0.0 })
}

/// Density with which [`sample_light`] picks the point at distance `dist`
/// along a ray that hit emissive triangle `prim` with cosine `cos_light`.
#[inline]
pub fn triangle_light_pdf(kg: &KernelGlobals<'_>, prim: u32, area: f32, dist: f32, cos_light: f32) -> f32 {
    let Some(&light) = kg.tri_lights.get(prim as usize) else {
        return 0.0;
    };
    match kg.lights.get(light as usize) {
        Some(l) if area > 0.0 && cos_light != 0.0 => l.pmf * dist * dist / (area * cos_light.abs()),
        _ => 0.0,
    }
}

/// Pick a light with `u_pick` and a point or direction on it with `u`, as
/// seen from `p` on a surface of axis `axis` ([`env_axis`]). `None` when nothing can be sampled or the sample carries no
/// light (back side of a one-sided emitter, degenerate geometry).
#[inline(always)]
pub fn sample_light(kg: &KernelGlobals<'_>, p: Vec3A, axis: Vec3A, u_pick: f32, u: Vec2) -> Option<LightSample> {
    sample_light_with_sky(kg, p, axis, u_pick, u, None::<fn(Vec2) -> Option<(Vec3A, Vec3, f32)>>)
}

/// [`sample_light`], where a constant sky's direction comes from the
/// surface's BSDF if `sky_bsdf` is given: `sky_bsdf(u)` is its sample (the
/// direction, `f cos` and the density), and the light sample's density the
/// pick's times the BSDF's (see the module's documentation).
#[inline(always)]
pub fn sample_light_with_sky(
    kg: &KernelGlobals<'_>,
    p: Vec3A,
    axis: Vec3A,
    u_pick: f32,
    u: Vec2,
    sky_bsdf: Option<impl FnOnce(Vec2) -> Option<(Vec3A, Vec3, f32)>>,
) -> Option<LightSample> {
    if kg.lights.is_empty() {
        return None;
    }
    let (index, pmf, _) = sample_cdf(kg.light_cdf, u_pick);
    let light = kg.lights.get(index)?;
    match light.kind {
        light_kind::TRIANGLE => {
            let prim = light.index as usize;
            let tri = kg.triangle(prim);
            let v0 = Vec3A::from_vec4(Vec4::from_array(tri.v0));
            let e1 = Vec3A::from_vec4(Vec4::from_array(tri.e1));
            let e2 = Vec3A::from_vec4(Vec4::from_array(tri.e2));
            let (b1, b2) = sample_uniform_triangle(u);
            let q = v0 + b1 * e1 + b2 * e2;
            let cross = e1.cross(e2);
            let area = 0.5 * cross.length();
            let to_light = q - p;
            let dist2 = to_light.length_squared();
            if area <= 0.0 || dist2 <= 0.0 {
                return None;
            }
            let dist = dist2.sqrt();
            let wi = to_light / dist;
            let cos_light = -cross.normalize().dot(wi);
            let tv = &kg.tri_verts[prim];
            let tc = TexCoords::at(kg, tv, b1, b2);
            let mut radiance = emission(kg, tv.material, &tc, cos_light > 0.0);
            let mat = &kg.materials[tv.material as usize];
            if has_alpha(mat) {
                // What a path would see of a partly present emitter.
                radiance *= presence(mat, coverage(kg, mat, &tc, vertex_color(kg, tv, b1, b2)));
            }
            if is_black(radiance) || cos_light == 0.0 {
                return None;
            }
            let pdf = pmf * dist2 / (area * cos_light.abs());
            Some(LightSample { wi, dist, radiance, pdf, delta: false, bsdf: None })
        }
        light_kind::POINT | light_kind::SPOT => {
            let to_light = Vec3A::from_array(light.position) - p;
            let dist2 = to_light.length_squared();
            if dist2.is_nan() || dist2 <= 0.0 || pmf <= 0.0 {
                return None;
            }
            let dist = dist2.sqrt();
            let wi = to_light / dist;
            let mut intensity = Vec3::from_array(light.intensity);
            if light.kind == light_kind::SPOT {
                let cos_angle = -Vec3A::from_array(light.direction).dot(wi);
                intensity *= spot_falloff(cos_angle, light.cos_inner, light.cos_outer);
            }
            let radiance = intensity / dist2;
            if is_black(radiance) || !radiance.is_finite() {
                return None;
            }
            Some(LightSample { wi, dist, radiance, pdf: pmf, delta: true, bsdf: None })
        }
        light_kind::DIRECTIONAL => {
            let radiance = Vec3::from_array(light.intensity);
            if is_black(radiance) || pmf <= 0.0 {
                return None;
            }
            let wi = -Vec3A::from_array(light.direction);
            Some(LightSample { wi, dist: f32::INFINITY, radiance, pdf: pmf, delta: true, bsdf: None })
        }
        _ => {
            let env = &kg.environment[0];
            if let (true, Some(sample)) = (env.texture == NONE, sky_bsdf) {
                let (wi, fcos, pdf) = sample(u)?;
                // The radiance as a ray that meets the sky there finds it.
                let radiance = env_lookup(kg, wi, axis, false).0;
                if pdf.is_nan() || pdf <= 0.0 || pmf <= 0.0 || is_black(radiance) {
                    return None;
                }
                let bsdf = Some((fcos, pdf));
                return Some(LightSample { wi, dist: f32::INFINITY, radiance, pdf: pmf * pdf, delta: false, bsdf });
            }
            let wi = if env.texture == NONE && axis == Vec3A::ZERO {
                Vec3A::from(sample_uniform_sphere(u))
            } else if env.texture == NONE {
                Vec3A::from(Frame::from_normal(axis.into()).to_world(sample_cosine_hemisphere(u)))
            } else {
                let (w, h) = (env.table_width as usize, env.table_height as usize);
                let (row, _, v_in) = sample_cdf(kg.env_marginal_cdf, u.y);
                let (col, _, u_in) = sample_cdf(&kg.env_conditional_cdf[row * (w + 1)..(row + 1) * (w + 1)], u.x);
                let tu = (col as f32 + u_in) / w as f32;
                let tv = (row as f32 + v_in) / h as f32;
                let (sin_t, cos_t) = sin_cos_turns(0.5 * tv);
                let (sin_p, cos_p) = sin_cos_turns(tu - 0.5);
                from_map(kg, Vec3A::new(sin_t * cos_p, cos_t, sin_t * sin_p))
            };
            // The density and the radiance at `wi` as a ray that meets the sky there finds them.
            let (radiance, pdf) = env_lookup(kg, wi, axis, true);
            if pdf.is_nan() || pdf <= 0.0 {
                return None;
            }
            Some(LightSample { wi, dist: f32::INFINITY, radiance, pdf: pmf * pdf, delta: false, bsdf: None })
        }
    }
}
