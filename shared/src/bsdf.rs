//! BSDFs of the path-tracing kernel, evaluated and sampled in the LOCAL
//! shading frame: `z` is the shading normal (see [`crate::sampling::Frame`]).
//!
//! Directions are unit vectors pointing away from the surface: `wo` towards
//! the viewer (the previous path vertex), `wi` towards the light (the next
//! vertex). Paths are traced from the camera and carry radiance (pbrt-v4's
//! `TransportMode::Radiance`).
//!
//! Diffuse and conductor lobes reflect only on the `z > 0` side: they need
//! `wo.z > 0` and `wi.z > 0` (the kernel flips the frame of two-sided
//! surfaces so that `wo.z > 0`). The dielectric is two-sided: its `z > 0` side
//! is "outside".
//!
//! Every value returned is finite; degenerate inputs give zero (`eval`) or
//! `None` (`sample`).

// `!(x > 0.0)` is used on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::ggx_albedo;
use crate::sampling::{sample_cosine_hemisphere, sin_cos_turns};
use core::f32::consts::FRAC_1_PI;
use glam::{Vec2, Vec3};

/// Smallest GGX `alpha` used: smaller values (and NaN) are raised to this,
/// for numerical stability (the conductor is never a delta lobe).
pub const MIN_ALPHA: f32 = 1e-3;
/// Largest GGX `alpha` used (roughness 1); larger values are lowered to it.
pub const MAX_ALPHA: f32 = 1.0;
/// The dielectric's `eta` is clamped to `[1 / MAX_ETA, MAX_ETA]`, which keeps
/// the `1 / η'²` radiance factor finite.
pub const MAX_ETA: f32 = 1e3;

/// A BSDF with its parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bsdf {
    /// Lambertian reflection `albedo / π` (albedo in `[0, 1]` per channel).
    Diffuse { albedo: Vec3 },
    /// GGX (Trowbridge-Reitz) microfacet conductor: height-correlated Smith
    /// masking-shadowing, Schlick Fresnel with `f0` = base colour (RGB, in
    /// `[0, 1]`). `alpha` = roughness² (the caller squares), clamped to
    /// `[MIN_ALPHA, MAX_ALPHA]` here.
    Conductor { f0: Vec3, alpha: f32 },
    /// Smooth (delta) dielectric interface: `eta` = IOR of the `z < 0` side
    /// ("inside") over the IOR of the `z > 0` side ("outside"), finite and
    /// `> 0` (else no sample), clamped to `[1 / MAX_ETA, MAX_ETA]`; `tint`
    /// multiplies transmitted light only.
    Dielectric { eta: f32, tint: Vec3 },
    /// Rough dielectric interface (Walter, Marschner, Li and Torrance,
    /// "Microfacet Models for Refraction through Rough Surfaces", 2007):
    /// GGX reflection and refraction with the exact Fresnel of `eta` (as
    /// [`Bsdf::Dielectric`]: inside over outside, `tint` on transmitted
    /// light, radiance compressed by `1 / eta'^2`), single scattering;
    /// `alpha` clamped as the conductor's.
    RoughDielectric { eta: f32, tint: Vec3, alpha: f32 },
    /// glTF's metallic-roughness surface as Cycles' Principled BSDF renders
    /// it (without its extra layers), one-sided like the conductor:
    /// `metallic * conductor(base) + (1 - metallic) * (specular + diffuse)`.
    /// The conductor is [`Bsdf::Conductor`] with `f0 = base`; the specular
    /// layer the same GGX lobe with the exact dielectric Fresnel of `eta`
    /// (white); both GGX lobes scaled for multiple scattering as Cycles'
    /// multiscatter GGX does, by `1 + F_ms (1 - E(cos o)) / E(cos o)`; the
    /// diffuse base `base / pi` weighted by `1 - A(cos o)`, `A` the
    /// compensated layer's albedo towards the viewer (Cycles' layering: a
    /// white base under any layer loses no energy, and like Cycles' the
    /// surface is not reciprocal). `E` and `A` come from the tables of
    /// [`crate::ggx_albedo`]. Both GGX lobes share `alpha`, clamped as the
    /// conductor's; `metallic` is clamped to [0, 1] and `eta` to
    /// [1, MAX_ETA].
    Principled { base: Vec3, metallic: f32, alpha: f32, eta: f32, layers: Layers },
}

/// The principled surface's layers beyond glTF's core model, as Cycles'
/// Principled BSDF has them: the specular layer's strength and tint (glTF
/// KHR_materials_specular; Blender's Specular IOR Level is half the
/// strength: `F0 = F0(eta) x specular`, the tint multiplying it) and a
/// clear coat over everything (KHR_materials_clearcoat: a white GGX
/// dielectric layer of IOR 1.5 and its own `alpha`, of weight `coat`,
/// taking from the layers below what it reflects towards the viewer).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layers {
    pub specular: f32,
    pub tint: Vec3,
    pub coat: f32,
    pub coat_alpha: f32,
}

impl Layers {
    /// glTF's core model: the full specular layer, white, no coat.
    pub const NONE: Layers = Layers { specular: 1.0, tint: Vec3::ONE, coat: 0.0, coat_alpha: 0.0 };
}

/// The IOR of the clear coat (Blender's default).
pub const COAT_ETA: f32 = 1.5;

/// A sampled incident direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BsdfSample {
    /// Sampled direction (unit, local frame, pointing away from the surface).
    pub wi: Vec3,
    /// Path throughput factor `f(wo, wi) |cos θi| / pdf`.
    pub weight: Vec3,
    /// Solid-angle density of `wi` (1/sr), or for `delta` samples the
    /// discrete probability of the chosen lobe. Always `> 0`.
    pub pdf: f32,
    /// `wi` came from a delta lobe: `eval` gives zero there, skip MIS.
    pub delta: bool,
}

impl Bsdf {
    /// `(f(wo, wi) |cos θi|, pdf)`: the cosine-weighted BSDF value and the
    /// solid-angle density (1/sr) with which [`Bsdf::sample`] picks `wi`.
    /// Delta lobes give `(0, 0)`, as do directions outside a lobe's support.
    /// Inlined: the diffuse case is a few instructions, less than the call
    /// (the conductor's stays a call).
    #[inline(always)]
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
        match *self {
            Bsdf::Diffuse { albedo } => {
                if wo.z > 0.0 && wi.z > 0.0 {
                    let pdf = wi.z * FRAC_1_PI;
                    (albedo * pdf, pdf)
                } else {
                    (Vec3::ZERO, 0.0)
                }
            }
            Bsdf::Conductor { f0, alpha } => conductor_eval(f0, alpha, wo, wi),
            Bsdf::Dielectric { .. } => (Vec3::ZERO, 0.0),
            Bsdf::RoughDielectric { eta, tint, alpha } => rough_dielectric_eval(eta, tint, alpha, wo, wi),
            Bsdf::Principled { base, metallic, alpha, eta, layers } => {
                principled_eval(base, metallic, alpha, eta, &layers, wo, wi)
            }
        }
    }

    /// Samples `wi` for `wo`. `u`: 2D sample in `[0, 1)²` for the direction;
    /// `u_lobe`: 1D sample in `[0, 1)` for the reflect-vs-refract choice (only
    /// the dielectric uses it). `None` when no direction results (`wo` on the
    /// wrong side or grazing, the sample leaves the lobe's support).
    #[inline(always)]
    pub fn sample(&self, wo: Vec3, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
        match *self {
            Bsdf::Diffuse { albedo } => {
                if !(wo.z > 0.0) {
                    return None;
                }
                let wi = sample_cosine_hemisphere(u);
                if !(wi.z > 0.0) {
                    return None;
                }
                Some(BsdfSample { wi, weight: albedo, pdf: wi.z * FRAC_1_PI, delta: false })
            }
            Bsdf::Conductor { f0, alpha } => conductor_sample(f0, alpha, wo, u),
            Bsdf::Dielectric { eta, tint } => dielectric_sample(eta, tint, wo, u_lobe),
            Bsdf::RoughDielectric { eta, tint, alpha } => rough_dielectric_sample(eta, tint, alpha, wo, u, u_lobe),
            Bsdf::Principled { base, metallic, alpha, eta, layers } => {
                principled_sample(base, metallic, alpha, eta, &layers, wo, u, u_lobe)
            }
        }
    }

    /// Whether every direction [`Bsdf::sample`] returns is a delta sample
    /// (then [`Bsdf::eval`] is always zero and light sampling is useless).
    #[inline]
    pub fn is_delta(&self) -> bool {
        matches!(self, Bsdf::Dielectric { .. })
    }
}

/// Unpolarised Fresnel reflectance of a smooth dielectric interface.
/// `cos_i`: cosine of the incident angle to the normal of the "outside"
/// (`z > 0`) side, negative when arriving from inside; `eta`: IOR inside /
/// IOR outside (`> 0`). Returns 1 under total internal reflection.
#[inline]
pub fn fresnel_dielectric(cos_i: f32, eta: f32) -> f32 {
    let (cos_i, eta) = if cos_i < 0.0 { (-cos_i, 1.0 / eta) } else { (cos_i, eta) };
    let cos_i = cos_i.min(1.0);
    let sin2_t = (1.0 - cos_i * cos_i).max(0.0) / (eta * eta);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let r_parl = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    0.5 * (r_parl * r_parl + r_perp * r_perp)
}

/// GGX (Trowbridge-Reitz) normal distribution `D(h)` for the unit microfacet
/// normal `h` (local frame), in 1/sr: `α² / (π ((h.x² + h.y²) + α² h.z²)²)`,
/// 0 for `h.z <= 0`. `alpha` is clamped to `[MIN_ALPHA, MAX_ALPHA]`.
#[inline]
pub fn ggx_d(h: Vec3, alpha: f32) -> f32 {
    ggx_d_a2(h, alpha2(alpha))
}

/// Smith masking `G1(w) = 1 / (1 + Λ(w))` of the GGX distribution for the
/// unit direction `w` (local frame; either side, uses `|w.z|`), without the
/// back-facing microfacet test. `alpha` is clamped to `[MIN_ALPHA, MAX_ALPHA]`.
#[inline]
pub fn smith_g1(w: Vec3, alpha: f32) -> f32 {
    let z = w.z.abs();
    2.0 * z / (z + ggx_s(w, alpha2(alpha))).max(f32::MIN_POSITIVE)
}

/// `alpha` clamped to `[MIN_ALPHA, MAX_ALPHA]`; NaN gives `MIN_ALPHA`.
#[inline]
fn clamp_alpha(alpha: f32) -> f32 {
    if alpha > MIN_ALPHA {
        alpha.min(MAX_ALPHA)
    } else {
        MIN_ALPHA
    }
}

#[inline]
fn alpha2(alpha: f32) -> f32 {
    let a = clamp_alpha(alpha);
    a * a
}

#[inline]
fn ggx_d_a2(h: Vec3, a2: f32) -> f32 {
    let t = h.x * h.x + h.y * h.y + a2 * h.z * h.z;
    if h.z > 0.0 {
        a2 * FRAC_1_PI / (t * t)
    } else {
        0.0
    }
}

/// `sqrt(z² + α² (x² + y²))`, so that `Λ(w) = (s / |z| - 1) / 2`.
#[inline]
fn ggx_s(w: Vec3, a2: f32) -> f32 {
    (w.z * w.z + a2 * (w.x * w.x + w.y * w.y)).sqrt()
}

#[inline]
fn fresnel_schlick(f0: Vec3, cos: f32) -> Vec3 {
    let m = (1.0 - cos).clamp(0.0, 1.0);
    let m2 = m * m;
    f0 + (Vec3::ONE - f0) * (m2 * m2 * m)
}

/// Unit half vector of two unit directions with `wo.z + wi.z > 0`, and
/// `wo·h = wi·h = |wo + wi| / 2` (symmetric in its arguments).
#[inline]
fn half_vector(wo: Vec3, wi: Vec3) -> (Vec3, f32) {
    let s = wo + wi;
    let len = s.length();
    (s / len, (0.5 * len).min(1.0))
}

// GGX conductor in closed form. With s = sqrt(z² + α²(x² + y²)):
//   G1(wo) = 2 zo / (zo + so),  G2 = 2 zo zi / (so zi + si zo),
//   f cos θi = D F G2 / (4 zo)           = D F zi / (2 (so zi + si zo)),
//   pdf      = G1(wo) D / (4 zo)         = D / (2 (zo + so)),
//   weight   = F G2 / G1(wo)             = F zi (zo + so) / (so zi + si zo).

#[inline(never)]
fn conductor_eval(f0: Vec3, alpha: f32, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
    if !(wo.z > 0.0 && wi.z > 0.0) {
        return (Vec3::ZERO, 0.0);
    }
    let a2 = alpha2(alpha);
    let (h, cos_oh) = half_vector(wo, wi);
    let d = ggx_d_a2(h, a2);
    let (so, si) = (ggx_s(wo, a2), ggx_s(wi, a2));
    let f = fresnel_schlick(f0, cos_oh);
    let fcos = f * (d * wi.z / (2.0 * (so * wi.z + si * wo.z)));
    let pdf = d / (2.0 * (wo.z + so));
    (fcos, pdf)
}

/// Visible-normal sampling by spherical caps (Dupuy & Benyoub 2023, "Sampling
/// visible GGX normals with spherical caps"), then mirror reflection.
#[inline]
fn conductor_sample(f0: Vec3, alpha: f32, wo: Vec3, u: Vec2) -> Option<BsdfSample> {
    let (wi, g) = ggx_sample(alpha, wo, u)?;
    if !(g.pdf > 0.0 && g.pdf.is_finite()) {
        return None;
    }
    let weight = fresnel_schlick(f0, g.cos_oh) * (wi.z * (wo.z + g.so) / (g.so * wi.z + g.si * wo.z));
    Some(BsdfSample { wi, weight, pdf: g.pdf, delta: false })
}

/// The GGX reflection lobe at a pair of directions, without its Fresnel
/// factor: `fcos = D G2 wi.z / (4 wo.z wi.z)`, the visible-normal density
/// `pdf`, `wo . h`, and `s = sqrt(z^2 + alpha^2 (x^2 + y^2))` of both.
#[derive(Clone, Copy)]
struct GgxLobe {
    fcos: f32,
    pdf: f32,
    cos_oh: f32,
    so: f32,
    si: f32,
}

/// [`GgxLobe`] for `wo.z, wi.z > 0` (the closed forms above).
#[inline]
fn ggx_lobe(alpha: f32, wo: Vec3, wi: Vec3) -> GgxLobe {
    let a2 = alpha2(alpha);
    let (h, cos_oh) = half_vector(wo, wi);
    let d = ggx_d_a2(h, a2);
    let (so, si) = (ggx_s(wo, a2), ggx_s(wi, a2));
    GgxLobe { fcos: d * wi.z / (2.0 * (so * wi.z + si * wo.z)), pdf: d / (2.0 * (wo.z + so)), cos_oh, so, si }
}

/// A reflected direction from a visible GGX normal, and its lobe (re-derived
/// from `wi` exactly as the evaluation does, so that the pdf and weight are
/// those of the returned direction).
#[inline]
fn ggx_sample(alpha: f32, wo: Vec3, u: Vec2) -> Option<(Vec3, GgxLobe)> {
    if !(wo.z > 0.0) {
        return None;
    }
    let m = ggx_visible_normal(alpha, wo, u);
    let wi = 2.0 * wo.dot(m) * m - wo;
    if !(wi.z > 0.0) {
        return None;
    }
    Some((wi, ggx_lobe(alpha, wo, wi)))
}

/// A visible GGX normal for `wo` (`wo.z > 0`), by spherical caps.
#[inline]
fn ggx_visible_normal(alpha: f32, wo: Vec3, u: Vec2) -> Vec3 {
    let a = clamp_alpha(alpha);
    // Stretch wo to the alpha = 1 configuration.
    let v = Vec3::new(wo.x * a, wo.y * a, wo.z).normalize();
    // Uniform point on the spherical cap z in (-v.z, 1], plus v: a visible normal.
    let z = (1.0 - u.y) * (1.0 + v.z) - v.z;
    let sin_theta = (1.0 - z * z).clamp(0.0, 1.0).sqrt();
    let (s, c) = sin_cos_turns(u.x);
    let hs = Vec3::new(sin_theta * c + v.x, sin_theta * s + v.y, z + v.z);
    // Unstretch.
    Vec3::new(hs.x * a, hs.y * a, hs.z).normalize_or_zero()
}

/// The rough dielectric's `(f cos, pdf)` for `wo`, `wi` on either side:
/// with `eta'` the IOR of `wi`'s side over `wo`'s, reflection `D G2 F /
/// (4 |wo.z|)`, refraction `|wo.h| |wi.h| D G2 (1 - F) tint / (|wo.z|
/// (wo.h + eta' wi.h)^2)` (radiance compressed by `1 / eta'^2`); densities
/// of the visible-normal sampling, times F or 1 - F.
#[inline(never)]
fn rough_dielectric_eval(eta: f32, tint: Vec3, alpha: f32, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
    let (fcos, pdf) = rough_dielectric_eval_single(eta, tint, alpha, wo, wi);
    (fcos * glass_energy_scale(eta, alpha, wo), pdf)
}

/// `1 / E(mu_o)` of the rough glass lobe (its energy albedo from the
/// glass table), which makes it keep its energy as Cycles' multiscatter
/// GGX glass does.
#[inline]
fn glass_energy_scale(eta: f32, alpha: f32, wo: Vec3) -> f32 {
    let eta = eta.clamp(1.0 / MAX_ETA, MAX_ETA);
    // The table's IOR is inside over outside, from 1 up.
    let (eta_table, inside) = if eta >= 1.0 { (eta, wo.z < 0.0) } else { (1.0 / eta, wo.z > 0.0) };
    1.0 / ggx_albedo::glass_albedo(wo.z.abs(), clamp_alpha(alpha).sqrt(), eta_table, inside).max(0.1)
}

/// The rough glass lobe without its energy compensation.
#[inline]
fn rough_dielectric_eval_single(eta: f32, tint: Vec3, alpha: f32, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
    if wo.z == 0.0 || wi.z == 0.0 || !(eta > 0.0 && eta.is_finite()) {
        return (Vec3::ZERO, 0.0);
    }
    let eta = eta.clamp(1.0 / MAX_ETA, MAX_ETA);
    let a2 = alpha2(alpha);
    let reflect = wo.z * wi.z > 0.0;
    let etap = if reflect {
        1.0
    } else if wo.z > 0.0 {
        eta
    } else {
        1.0 / eta
    };
    let mut h = if reflect { wo + wi } else { wo + wi * etap };
    if h.length_squared() == 0.0 {
        return (Vec3::ZERO, 0.0);
    }
    h = h.normalize();
    if h.z < 0.0 {
        h = -h;
    }
    let (cos_oh, cos_ih) = (wo.dot(h), wi.dot(h));
    // Microfacets seen from the wrong side give nothing.
    if cos_oh * wo.z <= 0.0 || cos_ih * wi.z <= 0.0 {
        return (Vec3::ZERO, 0.0);
    }
    let d = ggx_d_a2(h, a2);
    let (so, si) = (ggx_s(wo, a2), ggx_s(wi, a2));
    let (zo, zi) = (wo.z.abs(), wi.z.abs());
    let g2 = 2.0 * zo * zi / (so * zi + si * zo);
    let g1 = 2.0 * zo / (zo + so);
    let f = fresnel_dielectric(cos_oh, eta);
    let visible = g1 * d * cos_oh.abs() / zo;
    if reflect {
        let fcos = d * g2 * f / (4.0 * zo);
        return (Vec3::splat(fcos), visible * f / (4.0 * cos_oh.abs()));
    }
    let denom = cos_oh + etap * cos_ih;
    let denom2 = denom * denom;
    if !(denom2 > 0.0) {
        return (Vec3::ZERO, 0.0);
    }
    let jacobian = etap * etap * cos_ih.abs() / denom2;
    let fcos = cos_oh.abs() * cos_ih.abs() * d * g2 * (1.0 - f) / (zo * denom2);
    (tint * fcos, visible * (1.0 - f) * jacobian)
}

/// A direction from the rough dielectric: a visible normal for `wo` (on
/// its side), then reflection with probability F or refraction through it.
#[inline(never)]
fn rough_dielectric_sample(eta: f32, tint: Vec3, alpha: f32, wo: Vec3, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
    let mut s = rough_dielectric_sample_with(eta, tint, alpha, wo, u, u_lobe)?;
    s.weight *= glass_energy_scale(eta, alpha, wo);
    Some(s)
}

/// A sample of the white rough glass lobe without its energy compensation
/// (for the glass table).
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) fn rough_dielectric_single(eta: f32, alpha: f32, wo: Vec3, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
    rough_dielectric_sample_with(eta, Vec3::ONE, alpha, wo, u, u_lobe)
}

#[inline]
fn rough_dielectric_sample_with(
    eta: f32,
    tint: Vec3,
    alpha: f32,
    wo: Vec3,
    u: Vec2,
    u_lobe: f32,
) -> Option<BsdfSample> {
    if wo.z == 0.0 || !(eta > 0.0 && eta.is_finite()) {
        return None;
    }
    let eta_c = eta.clamp(1.0 / MAX_ETA, MAX_ETA);
    let side = if wo.z > 0.0 { 1.0 } else { -1.0 };
    let wo_up = wo * side;
    let m = ggx_visible_normal(alpha, wo_up, u);
    let cos_om = wo_up.dot(m);
    if !(cos_om > 0.0) {
        return None;
    }
    // IOR of the other side over this side's.
    let etap = if wo.z > 0.0 { eta_c } else { 1.0 / eta_c };
    let f = fresnel_dielectric(cos_om, etap);
    // A reflection must stay on wo's side, a refraction cross to the other
    // (else the evaluation would read it as the other lobe).
    let wi_up = if u_lobe.max(0.0) < f {
        let r = 2.0 * cos_om * m - wo_up;
        if !(r.z > 0.0) {
            return None;
        }
        r
    } else {
        let inv = 1.0 / etap;
        let sin2_t = (1.0 - cos_om * cos_om).max(0.0) * inv * inv;
        if sin2_t >= 1.0 {
            return None;
        }
        let cos_t = (1.0 - sin2_t).sqrt();
        let t = (-wo_up * inv + m * (cos_om * inv - cos_t)).normalize();
        if !(t.z < 0.0) {
            return None;
        }
        t
    };
    let wi = wi_up * side;
    let (fcos, pdf) = rough_dielectric_eval_single(eta, tint, alpha, wo, wi);
    if !(pdf > 0.0 && pdf.is_finite()) || fcos == Vec3::ZERO {
        return None;
    }
    Some(BsdfSample { wi, weight: fcos / pdf, pdf, delta: false })
}

/// The principled surface at one `wo`, as Cycles' Principled BSDF layers
/// it: its parameters clamped; each GGX lobe's multiple-scattering scale
/// `1 + F_ms (1 - E(mu_o)) / E(mu_o)` (Cycles' multiscatter GGX: the
/// single-scattering lobe scaled, from `wo` alone), `F_ms = F_ss E_avg /
/// (1 - F_ss (1 - E_avg))` with the Fresnel's hemispherical average `F_ss`;
/// the weight of each layer, what the layers above do not reflect towards
/// the viewer; and the probabilities of sampling the coat's and the base's
/// GGX lobes (the rest goes to the diffuse base), their shares of the
/// energy at `wo`.
struct PrincipledAt {
    base: Vec3,
    metallic: f32,
    alpha: f32,
    /// The specular layer: its IOR (after the strength), `F0` x tint, `F0`.
    eta: f32,
    f0_tint: Vec3,
    f0: f32,
    /// The metal's and the specular layer's multiple-scattering scales.
    metal_scale: Vec3,
    specular_scale: Vec3,
    /// `1 - max A(mu_o)`: what the specular layer leaves the base.
    through_o: f32,
    /// The coat: weight, alpha, multiple-scattering scale, and `1 - coat
    /// A_coat(mu_o)`: what it leaves every layer below.
    coat: f32,
    coat_alpha: f32,
    coat_scale: f32,
    below: f32,
    p_coat: f32,
    p_glossy: f32,
}

/// `F_ms` of a lobe whose Fresnel averages `f_ss` over the hemisphere.
#[inline]
fn multiple_fresnel(f_ss: Vec3, e_avg: f32) -> Vec3 {
    f_ss * e_avg / (Vec3::ONE - f_ss * (1.0 - e_avg))
}

/// The hemispherical average of the exact dielectric Fresnel of `eta`
/// above 1, in Cycles' fit.
#[inline]
fn dielectric_fresnel_average(eta: f32) -> f32 {
    (eta - 1.0) / (4.08567 + 1.00071 * eta)
}

/// A dielectric GGX layer of IOR `eta` and roughness `r` seen from `mu_o`:
/// its multiple-scattering scale and its albedo (both per channel for a
/// tinted `F0`: the Fresnel `f0t + (1 - f0t) w`, `w` the exact Fresnel's
/// rise from `f0` to 1).
#[inline]
#[allow(clippy::too_many_arguments)]
fn dielectric_layer(mu_o: f32, r: f32, e_o: f32, e_avg: f32, eta: f32, f0: f32, f0_tint: Vec3) -> (Vec3, Vec3) {
    let missing = (1.0 - e_o) / e_o;
    let rise = |avg: f32| if f0 < 1.0 { ((avg - f0) / (1.0 - f0)).clamp(0.0, 1.0) } else { 1.0 };
    let f_ss = f0_tint + (Vec3::ONE - f0_tint) * rise(dielectric_fresnel_average(eta));
    let scale = Vec3::ONE + multiple_fresnel(f_ss, e_avg) * missing;
    // The exact Fresnel's albedo, and the albedo of its rise alone.
    let e_f = ggx_albedo::dielectric_albedo(mu_o, r, eta);
    let e_rise = if f0 < 1.0 { ((e_f - f0 * e_o) / (1.0 - f0)).max(0.0) } else { e_o };
    let albedo = (f0_tint * e_o + (Vec3::ONE - f0_tint) * e_rise) * scale;
    (scale, albedo)
}

#[inline]
fn principled_params(base: Vec3, metallic: f32, alpha: f32, eta: f32, layers: &Layers, wo: Vec3) -> PrincipledAt {
    let base = base.clamp(Vec3::ZERO, Vec3::ONE);
    let m = if metallic > 0.0 { metallic.min(1.0) } else { 0.0 };
    let eta = if eta > 1.0 { eta.min(MAX_ETA) } else { 1.0 };
    let r = clamp_alpha(alpha).sqrt();
    // The specular strength moves the IOR (F0 = F0(eta) x strength), as
    // Cycles' Specular IOR Level does; the tint multiplies F0.
    let (eta, tint) = if layers.specular == 1.0 && layers.tint == Vec3::ONE {
        (eta, Vec3::ONE)
    } else {
        let root = (fresnel_dielectric(1.0, eta) * layers.specular.clamp(0.0, 2.0)).sqrt().min(0.999);
        ((1.0 + root) / (1.0 - root), layers.tint.clamp(Vec3::ZERO, Vec3::ONE))
    };
    let f0 = fresnel_dielectric(1.0, eta);
    let f0_tint = tint * f0;
    let e_single = ggx_albedo::albedo(wo.z, r);
    let e_o = e_single.max(1e-3);
    let e_avg = ggx_albedo::average(r);
    let missing = (1.0 - e_o) / e_o;
    // The metal: Schlick's average F0 + (1 - F0) / 21.
    let metal_ss = base + (Vec3::ONE - base) * (1.0 / 21.0);
    let metal_scale = Vec3::ONE + multiple_fresnel(metal_ss, e_avg) * missing;
    let (specular_scale, layer) =
        if eta > 1.0 { dielectric_layer(wo.z, r, e_o, e_avg, eta, f0, f0_tint) } else { (Vec3::ZERO, Vec3::ZERO) };
    let through_o = (1.0 - layer.max_element()).clamp(0.0, 1.0);
    // The coat over everything.
    let coat = layers.coat.clamp(0.0, 1.0);
    let coat_alpha = clamp_alpha(layers.coat_alpha);
    let (coat_scale, coat_albedo) = if coat > 0.0 {
        let (f0, rc) = (fresnel_dielectric(1.0, COAT_ETA), coat_alpha.sqrt());
        let (e_c, e_c_avg) = (ggx_albedo::albedo(wo.z, rc).max(1e-3), ggx_albedo::average(rc));
        let (scale, albedo) = dielectric_layer(wo.z, rc, e_c, e_c_avg, COAT_ETA, f0, Vec3::splat(f0));
        (scale.x, albedo.x.min(1.0))
    } else {
        (0.0, 0.0)
    };
    let below = (1.0 - coat * coat_albedo).clamp(0.0, 1.0);
    let metal = (e_single * metal_scale * fresnel_schlick(base, wo.z)).element_sum() / 3.0;
    let glossy = below * (m * metal + (1.0 - m) * layer.element_sum().min(3.0) / 3.0);
    let diffuse = below * (1.0 - m) * through_o * base.element_sum() * (1.0 / 3.0);
    let coated = coat * coat_albedo;
    let total = coated + glossy + diffuse;
    let (p_coat, p_glossy) = if total > 0.0 { (coated / total, glossy / total) } else { (0.0, 1.0) };
    PrincipledAt {
        base,
        metallic: m,
        alpha,
        eta,
        f0_tint,
        f0,
        metal_scale,
        specular_scale,
        through_o,
        coat,
        coat_alpha,
        coat_scale,
        below,
        p_coat,
        p_glossy,
    }
}

impl PrincipledAt {
    /// `(f cos, pdf)` at `wi` (both above the surface), the diffuse base
    /// scaled by `shadowing` (the bump correction, 1 without a normal map).
    #[inline]
    fn value(&self, wo: Vec3, wi: Vec3, shadowing: f32) -> (Vec3, f32) {
        let g = ggx_lobe(self.alpha, wo, wi);
        let m = self.metallic;
        let metal = fresnel_schlick(self.base, g.cos_oh) * self.metal_scale * m;
        let specular = if self.eta > 1.0 {
            let rise = if self.f0 < 1.0 {
                ((fresnel_dielectric(g.cos_oh, self.eta) - self.f0) / (1.0 - self.f0)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            (self.f0_tint + (Vec3::ONE - self.f0_tint) * rise) * self.specular_scale * (1.0 - m)
        } else {
            Vec3::ZERO
        };
        let diffuse = self.base * ((1.0 - m) * self.through_o * wi.z * FRAC_1_PI * shadowing);
        let mut fcos = ((metal + specular) * g.fcos + diffuse) * self.below;
        let mut pdf = self.p_glossy * g.pdf + (1.0 - self.p_glossy - self.p_coat) * wi.z * FRAC_1_PI;
        if self.coat > 0.0 {
            let c = ggx_lobe(self.coat_alpha, wo, wi);
            let f = fresnel_dielectric(c.cos_oh, COAT_ETA) * self.coat_scale * self.coat;
            fcos += Vec3::splat(f * c.fcos);
            pdf += self.p_coat * c.pdf;
        }
        (fcos, pdf)
    }
}

#[inline(never)]
fn principled_eval(
    base: Vec3,
    metallic: f32,
    alpha: f32,
    eta: f32,
    layers: &Layers,
    wo: Vec3,
    wi: Vec3,
) -> (Vec3, f32) {
    if !(wo.z > 0.0 && wi.z > 0.0) {
        return (Vec3::ZERO, 0.0);
    }
    principled_params(base, metallic, alpha, eta, layers, wo).value(wo, wi, 1.0)
}

#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn principled_sample(
    base: Vec3,
    metallic: f32,
    alpha: f32,
    eta: f32,
    layers: &Layers,
    wo: Vec3,
    u: Vec2,
    u_lobe: f32,
) -> Option<BsdfSample> {
    if !(wo.z > 0.0) {
        return None;
    }
    principled_params(base, metallic, alpha, eta, layers, wo).sample(wo, u, u_lobe, None)
}

impl PrincipledAt {
    /// A direction from the coat's or the base's GGX lobe or the cosine
    /// lobe, picked by `u_lobe`, and its weight under the mixture's density
    /// (with the bump correction of `bump`, if any).
    #[inline(never)]
    fn sample(&self, wo: Vec3, u: Vec2, u_lobe: f32, bump: Option<&Bump>) -> Option<BsdfSample> {
        // NaN or negative u_lobe picks the GGX lobes (where they have any share).
        let wi = if u_lobe < self.p_coat {
            ggx_sample(self.coat_alpha, wo, u)?.0
        } else if !(u_lobe >= self.p_coat + self.p_glossy) {
            ggx_sample(self.alpha, wo, u)?.0
        } else {
            sample_cosine_hemisphere(u)
        };
        if !(wi.z > 0.0) {
            return None;
        }
        let (valid, shadowing) = bump.map_or((true, 1.0), |b| b.at(wi));
        let (fcos, pdf) = self.value(wo, wi, shadowing);
        if !(valid && pdf > 0.0 && pdf.is_finite()) || (bump.is_some() && fcos == Vec3::ZERO) {
            return None;
        }
        Some(BsdfSample { wi, weight: fcos / pdf, pdf, delta: false })
    }
}

/// Cycles' bump correction for a shading normal that a normal map bent
/// away from the surface's smooth normal (Conty Estevez, Lecocq and Stein,
/// "A Microfacet-Based Shadowing Function to Solve the Bump Terminator
/// Problem", Ray Tracing Gems, 2019): `smooth` is the smooth normal in the
/// frame of the bent one (`z`). Light from the other side of the smooth
/// surface than the bent normal says is none; a diffuse lobe is shadowed
/// as by a GGX microsurface as rough as the bend, which keeps the bumps
/// from lighting up past the terminator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bump {
    pub smooth: Vec3,
}

impl Bump {
    /// Whether light from `wi` counts, and the diffuse shadowing there.
    #[inline]
    fn at(&self, wi: Vec3) -> (bool, f32) {
        let (cos_si, cos_sn) = (self.smooth.dot(wi), self.smooth.z);
        if cos_si * cos_sn * wi.z < 0.0 {
            return (false, 0.0);
        }
        let (cos_i, cos_d) = (cos_si.abs(), cos_sn.abs());
        if cos_d >= 1.0 || cos_i >= 1.0 {
            return (true, 1.0);
        }
        if cos_i < 1e-6 {
            return (true, 0.0);
        }
        let alpha2 = (0.125 * (1.0 / (cos_d * cos_d) - 1.0)).clamp(0.0, 1.0);
        (true, 1.0 / (1.0 + 0.5 * ((1.0 + alpha2 * (1.0 / (cos_i * cos_i) - 1.0)).sqrt() - 1.0)))
    }
}

/// A BSDF seen from one `wo`, with the bump correction of a normal map (if
/// any): what depends on `wo` alone (the principled surface's layer
/// weights and sampling probabilities) is worked out once, for the light
/// sample's evaluation and the next direction's sample.
pub struct BsdfAt {
    bsdf: Bsdf,
    wo: Vec3,
    principled: Option<PrincipledAt>,
    bump: Option<Bump>,
}

impl Bsdf {
    /// This BSDF seen from `wo`, bump-corrected by `bump`.
    #[inline(always)]
    pub fn at(&self, wo: Vec3, bump: Option<Bump>) -> BsdfAt {
        let principled = match *self {
            Bsdf::Principled { base, metallic, alpha, eta, layers } if wo.z > 0.0 => {
                Some(principled_params(base, metallic, alpha, eta, &layers, wo))
            }
            _ => None,
        };
        BsdfAt { bsdf: *self, wo, principled, bump }
    }
}

impl BsdfAt {
    /// [`Bsdf::eval`] at `wi`, with the bump correction.
    #[inline(always)]
    pub fn eval(&self, wi: Vec3) -> (Vec3, f32) {
        let Some(bump) = &self.bump else {
            return match &self.principled {
                Some(p) if wi.z > 0.0 => p.value(self.wo, wi, 1.0),
                _ => self.bsdf.eval(self.wo, wi),
            };
        };
        self.eval_bumped(bump, wi)
    }

    #[inline(never)]
    fn eval_bumped(&self, bump: &Bump, wi: Vec3) -> (Vec3, f32) {
        let (valid, shadowing) = bump.at(wi);
        let (fcos, pdf) = match (&self.principled, self.bsdf) {
            (Some(p), _) if wi.z > 0.0 => p.value(self.wo, wi, shadowing),
            (_, Bsdf::Diffuse { .. }) => {
                let (f, pdf) = self.bsdf.eval(self.wo, wi);
                (f * shadowing, pdf)
            }
            _ => self.bsdf.eval(self.wo, wi),
        };
        (if valid { fcos } else { Vec3::ZERO }, pdf)
    }

    /// [`Bsdf::sample`], with the bump correction: the same directions and
    /// densities, the weights corrected (`None` where no light would come).
    #[inline(always)]
    pub fn sample(&self, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
        if let Some(p) = &self.principled {
            return p.sample(self.wo, u, u_lobe, self.bump.as_ref());
        }
        let s = self.bsdf.sample(self.wo, u, u_lobe)?;
        match &self.bump {
            Some(bump) if !s.delta => self.rebump(bump, s),
            _ => Some(s),
        }
    }

    #[inline(never)]
    fn rebump(&self, bump: &Bump, mut s: BsdfSample) -> Option<BsdfSample> {
        let (fcos, pdf) = self.eval_bumped(bump, s.wi);
        if !(pdf > 0.0 && pdf.is_finite()) || fcos == Vec3::ZERO {
            return None;
        }
        s.weight = fcos / pdf;
        Some(s)
    }
}

/// Smooth dielectric (pbrt-v4 `DielectricBxDF`, specular case). Reflection
/// with probability F (exact Fresnel), weight 1; refraction with probability
/// `1 - F`, weight `tint / η'²`, where `η'` = IOR of `wi`'s side over IOR of
/// `wo`'s side (`eta` if `wo.z > 0`, `1 / eta` otherwise): radiance is
/// compressed into the denser medium (radiance transport, `L / η²` is
/// invariant along a refracted ray).
#[inline]
fn dielectric_sample(eta: f32, tint: Vec3, wo: Vec3, u_lobe: f32) -> Option<BsdfSample> {
    if !(wo.z.abs() > 0.0 && eta > 0.0 && eta.is_finite()) {
        return None;
    }
    let eta = eta.clamp(1.0 / MAX_ETA, MAX_ETA);
    let r = fresnel_dielectric(wo.z, eta).clamp(0.0, 1.0);
    let t = 1.0 - r;
    // NaN or negative u_lobe acts as 0, so reflection is chosen only with r > 0.
    if u_lobe.max(0.0) < r || !(t > 0.0) {
        return Some(BsdfSample { wi: Vec3::new(-wo.x, -wo.y, wo.z), weight: Vec3::ONE, pdf: r, delta: true });
    }
    let (etap, cos_i) = if wo.z > 0.0 { (eta, wo.z) } else { (1.0 / eta, -wo.z) };
    let inv_etap = 1.0 / etap;
    let sin2_t = (1.0 - cos_i * cos_i).max(0.0) * (inv_etap * inv_etap);
    if !(sin2_t < 1.0) {
        return None;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let wi = Vec3::new(-wo.x * inv_etap, -wo.y * inv_etap, -cos_t.copysign(wo.z));
    Some(BsdfSample { wi, weight: tint * (inv_etap * inv_etap), pdf: t, delta: true })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::tests::{chi2_test, Pcg32};
    use crate::sampling::{sample_uniform_sphere, ONE_MINUS_EPSILON};
    use core::f32::consts::PI;

    /// Chi-square tests in this module (Bonferroni correction): Diffuse,
    /// Conductor at alpha 0.05, 0.3 and 0.8, Principled at three (metallic,
    /// alpha) pairs and with a coat and a tinted specular layer, each at
    /// three incident angles; rough glass from outside at three angles and
    /// from inside at two.
    const CHI2_TESTS: f64 = 29.0;
    const SIGNIFICANCE: f64 = 0.01;
    const CHI2_SAMPLES: usize = 1_000_000;
    const COS_BINS: usize = 20;
    const PHI_BINS: usize = 40;

    fn dir(theta_deg: f32, phi: f32) -> Vec3 {
        let t = theta_deg.to_radians();
        Vec3::new(t.sin() * phi.cos(), t.sin() * phi.sin(), t.cos())
    }

    /// Normal, 45° and grazing 80° incidence, azimuths off the axes.
    fn test_wos() -> [(f32, Vec3); 3] {
        [(0.0, Vec3::Z), (45.0, dir(45.0, 0.3)), (80.0, dir(80.0, 2.0))]
    }

    fn bin_of(w: Vec3) -> usize {
        let c = (((w.z.clamp(-1.0, 1.0) + 1.0) * 0.5 * COS_BINS as f32) as usize).min(COS_BINS - 1);
        let phi = w.y.atan2(w.x).rem_euclid(2.0 * PI);
        let p = ((phi / (2.0 * PI) * PHI_BINS as f32) as usize).min(PHI_BINS - 1);
        c * PHI_BINS + p
    }

    const GL_X: [f64; 4] =
        [-0.861_136_311_594_052_6, -0.339_981_043_584_856_3, 0.339_981_043_584_856_3, 0.861_136_311_594_052_6];
    const GL_W: [f64; 4] =
        [0.347_854_845_137_453_8, 0.652_145_154_862_546_1, 0.652_145_154_862_546_1, 0.347_854_845_137_453_8];

    /// 4x4 Gauss-Legendre rule on [x0, x1] x [y0, y1].
    fn gl2(f: &impl Fn(f64, f64) -> f64, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
        let (hx, hy) = (0.5 * (x1 - x0), 0.5 * (y1 - y0));
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let mut s = 0.0;
        for i in 0..4 {
            for j in 0..4 {
                s += GL_W[i] * GL_W[j] * f(cx + hx * GL_X[i], cy + hy * GL_X[j]);
            }
        }
        s * hx * hy
    }

    /// Adaptive quadrature: split into quadrants until they agree with the
    /// parent to 1e-6 relative (or depth runs out).
    fn adapt(f: &impl Fn(f64, f64) -> f64, r: [f64; 4], whole: f64, depth: u32) -> f64 {
        let [x0, x1, y0, y1] = r;
        let (xm, ym) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let quads = [[x0, xm, y0, ym], [xm, x1, y0, ym], [x0, xm, ym, y1], [xm, x1, ym, y1]];
        let parts = quads.map(|q| gl2(f, q[0], q[1], q[2], q[3]));
        let sum: f64 = parts.iter().sum();
        if depth == 0 || (sum - whole).abs() <= 1e-6 * sum.abs() + 1e-13 {
            return sum;
        }
        (0..4).map(|k| adapt(f, quads[k], parts[k], depth - 1)).sum()
    }

    /// Probability of each (cos θ, φ) bin under `eval(wo, .).1`: ∫ pdf sinθ dθ dφ.
    fn expected_probabilities(bsdf: &Bsdf, wo: Vec3) -> Vec<f64> {
        let pdf = |theta: f64, phi: f64| {
            let (st, ct) = theta.sin_cos();
            let w = Vec3::new((st * phi.cos()) as f32, (st * phi.sin()) as f32, ct as f32);
            bsdf.eval(wo, w).1 as f64 * st
        };
        let mut p = vec![0.0; COS_BINS * PHI_BINS];
        for c in 0..COS_BINS {
            let c0 = -1.0 + 2.0 * c as f64 / COS_BINS as f64;
            let c1 = -1.0 + 2.0 * (c + 1) as f64 / COS_BINS as f64;
            let (t0, t1) = (c1.acos(), c0.acos());
            for k in 0..PHI_BINS {
                let p0 = 2.0 * std::f64::consts::PI * k as f64 / PHI_BINS as f64;
                let p1 = 2.0 * std::f64::consts::PI * (k + 1) as f64 / PHI_BINS as f64;
                // Start from a 2x2 split so narrow lobes are not missed.
                let (tm, pm) = (0.5 * (t0 + t1), 0.5 * (p0 + p1));
                let mut s = 0.0;
                for r in [[t0, tm, p0, pm], [tm, t1, p0, pm], [t0, tm, pm, p1], [tm, t1, pm, p1]] {
                    s += adapt(&pdf, r, gl2(&pdf, r[0], r[1], r[2], r[3]), 10);
                }
                p[c * PHI_BINS + k] = s;
            }
        }
        p
    }

    /// Histogram of sampled directions against integrated pdf; the last cell
    /// holds failed samples (expected: the pdf's mass outside the support).
    fn chi2_bsdf(name: &str, bsdf: Bsdf, wo: Vec3, seed: u64) -> f64 {
        let nb = COS_BINS * PHI_BINS;
        let mut obs = vec![0.0; nb + 1];
        let mut rng = Pcg32::new(seed, 0x5eed);
        for _ in 0..CHI2_SAMPLES {
            let u = rng.next_vec2();
            let ul = rng.next_f32();
            match bsdf.sample(wo, u, ul) {
                Some(s) => obs[bin_of(s.wi)] += 1.0,
                None => obs[nb] += 1.0,
            }
        }
        let probs = expected_probabilities(&bsdf, wo);
        let total: f64 = probs.iter().sum();
        assert!(total <= 1.0 + 1e-4, "{name}: pdf integrates to {total}");
        let mut exp: Vec<f64> = probs.iter().map(|p| p * CHI2_SAMPLES as f64).collect();
        exp.push((1.0 - total).max(0.0) * CHI2_SAMPLES as f64);
        let r = chi2_test(&obs, &exp, 5.0).unwrap_or_else(|e| panic!("{name}: {e}"));
        println!(
            "chi2 {name}: chi2 = {:.1}, dof = {}, p = {:.4} (pdf mass {:.6}, failed {})",
            r.chi2, r.dof, r.p_value, total, obs[nb]
        );
        assert!(
            r.p_value >= SIGNIFICANCE / CHI2_TESTS,
            "{name}: p = {} < {} (chi2 {}, dof {})",
            r.p_value,
            SIGNIFICANCE / CHI2_TESTS,
            r.chi2,
            r.dof
        );
        r.p_value
    }

    #[test]
    fn chi2_diffuse() {
        let bsdf = Bsdf::Diffuse { albedo: Vec3::new(0.8, 0.5, 0.2) };
        for (k, (deg, wo)) in test_wos().into_iter().enumerate() {
            chi2_bsdf(&format!("diffuse wo {deg}°"), bsdf, wo, 100 + k as u64);
        }
    }

    fn chi2_conductor(alpha: f32, seed: u64) {
        let bsdf = Bsdf::Conductor { f0: Vec3::new(0.9, 0.6, 0.3), alpha };
        for (k, (deg, wo)) in test_wos().into_iter().enumerate() {
            chi2_bsdf(&format!("conductor alpha {alpha} wo {deg}°"), bsdf, wo, seed + k as u64);
        }
    }

    #[test]
    fn chi2_conductor_alpha_005() {
        chi2_conductor(0.05, 200);
    }

    #[test]
    fn chi2_conductor_alpha_03() {
        chi2_conductor(0.3, 300);
    }

    #[test]
    fn chi2_conductor_alpha_08() {
        chi2_conductor(0.8, 400);
    }

    fn chi2_principled(metallic: f32, alpha: f32, seed: u64) {
        let bsdf = Bsdf::Principled { base: Vec3::new(0.8, 0.5, 0.2), metallic, alpha, eta: 1.5, layers: Layers::NONE };
        for (k, (deg, wo)) in test_wos().into_iter().enumerate() {
            chi2_bsdf(&format!("principled metallic {metallic} alpha {alpha} wo {deg}°"), bsdf, wo, seed + k as u64);
        }
    }

    #[test]
    fn chi2_principled_dielectric_smooth() {
        chi2_principled(0.0, 0.05, 500);
    }

    #[test]
    fn chi2_principled_half_metal() {
        chi2_principled(0.5, 0.3, 600);
    }

    #[test]
    fn chi2_principled_rough() {
        chi2_principled(0.2, 0.8, 700);
    }

    /// A glossy coat over a rough, tinted, weaker specular layer.
    const LAYERED: Layers = Layers { specular: 0.6, tint: Vec3::new(1.0, 0.6, 0.3), coat: 0.8, coat_alpha: 0.02 };

    #[test]
    fn chi2_principled_coated() {
        let bsdf =
            Bsdf::Principled { base: Vec3::new(0.8, 0.5, 0.2), metallic: 0.3, alpha: 0.5, eta: 1.5, layers: LAYERED };
        for (k, (deg, wo)) in test_wos().into_iter().enumerate() {
            chi2_bsdf(&format!("coated principled wo {deg}°"), bsdf, wo, 800 + k as u64);
        }
    }

    fn rough_glass(alpha: f32) -> Bsdf {
        Bsdf::RoughDielectric { eta: 1.5, tint: Vec3::new(1.0, 0.8, 0.6), alpha }
    }

    #[test]
    fn chi2_rough_dielectric() {
        for (k, (deg, wo)) in test_wos().into_iter().enumerate() {
            chi2_bsdf(&format!("rough glass alpha 0.3 wo {deg}°"), rough_glass(0.3), wo, 900 + k as u64);
        }
        // From inside: below the critical angle, and past it (total internal reflection).
        for (k, deg) in [20.0f32, 50.0].into_iter().enumerate() {
            let wo = -dir(deg, 1.1);
            chi2_bsdf(&format!("rough glass alpha 0.2 from inside {deg}°"), rough_glass(0.2), wo, 950 + k as u64);
        }
    }

    /// Rough glass: sampling matches evaluation on both sides at every
    /// roughness; what it reflects plus what it transmits (radiance scaled
    /// back by eta'^2) is the light that arrives within 3% (the energy
    /// compensation of the glass table), from outside and from inside;
    /// smooth enough, it refracts as Snell says.
    #[test]
    fn rough_dielectric_samples_evaluates_and_keeps_energy() {
        let mut rng = Pcg32::new(41, 3);
        for alpha in [0.01, 0.1, 0.4, 1.0] {
            let bsdf = rough_glass(alpha);
            for _ in 0..30 {
                let mut wo = random_upper(&mut rng);
                if rng.next_f32() < 0.5 {
                    wo = -wo;
                }
                if wo.z.abs() < 0.05 {
                    continue;
                }
                for _ in 0..300 {
                    let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) else {
                        continue;
                    };
                    assert!(!s.delta && (s.wi.length() - 1.0).abs() < 1e-4, "{s:?}");
                    let (f, pdf) = bsdf.eval(wo, s.wi);
                    assert!(rel_close(s.pdf, pdf, 2e-3), "alpha {alpha} {wo} {s:?}: eval pdf {pdf}");
                    for c in 0..3 {
                        assert!(rel_close(s.weight[c], f[c] / pdf, 2e-3), "alpha {alpha} {wo} {s:?}: {f} / {pdf}");
                    }
                }
            }
        }
        for alpha in [0.01f32, 0.2, 0.8] {
            let bsdf = Bsdf::RoughDielectric { eta: 1.5, tint: Vec3::ONE, alpha };
            for (deg, inside) in [(0.0f32, false), (45.0, false), (75.0, false), (30.0, true)] {
                let wo = if inside { -dir(deg, 0.3) } else { dir(deg, 0.3) };
                let (n, mut sum) = (200_000, 0.0f64);
                for _ in 0..n {
                    if let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) {
                        let transmitted = s.wi.z * wo.z < 0.0;
                        let etap: f64 = if !transmitted {
                            1.0
                        } else if wo.z > 0.0 {
                            1.5
                        } else {
                            1.0 / 1.5
                        };
                        sum += s.weight.x as f64 * etap * etap;
                    }
                }
                let mean = sum / n as f64;
                assert!((mean - 1.0).abs() < 0.03, "alpha {alpha} wo {deg}° inside {inside}: {mean}");
            }
        }
        // Nearly smooth, light from straight above goes on straight down.
        let s = rough_glass(1e-3).sample(Vec3::Z, Vec2::new(0.3, 0.5), 0.9).expect("a sample");
        assert!(s.wi.z < -0.9999, "{s:?}");
    }

    /// The layers: a white coated surface keeps its energy (the coat takes
    /// what it reflects from the layers below); no specular layer leaves
    /// the white base all of it; a tinted specular layer keeps less, and
    /// the coat alone over a black base reflects what its albedo says.
    #[test]
    fn layers_keep_or_take_energy_as_they_should() {
        const N: usize = 100_000;
        let mut rng = Pcg32::new(31, 9);
        let mut mean_of = |bsdf: Bsdf, wo: Vec3| {
            let mut sum = Vec3::ZERO.as_dvec3();
            for _ in 0..N {
                if let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) {
                    sum += s.weight.as_dvec3();
                }
            }
            sum / N as f64
        };
        let white = |layers| Bsdf::Principled { base: Vec3::ONE, metallic: 0.0, alpha: 0.3, eta: 1.5, layers };
        let coated = Layers { coat: 1.0, coat_alpha: 0.01, ..Layers::NONE };
        let bare = Layers { specular: 0.0, ..Layers::NONE };
        let tinted = Layers { tint: Vec3::new(1.0, 0.2, 0.2), specular: 2.0, ..Layers::NONE };
        for deg in [0.0, 40.0, 75.0] {
            let wo = dir(deg, 0.4);
            let m = mean_of(white(coated), wo);
            assert!((m - 1.0).abs().max_element() < 0.01, "coated white at {deg}°: {m}");
            let m = mean_of(white(bare), wo);
            assert!((m - 1.0).abs().max_element() < 1e-4, "no specular layer at {deg}°: {m}");
            let m = mean_of(white(tinted), wo);
            assert!(m.x > 0.99 && m.y < m.x - 0.01 && (m.y - m.z).abs() < 0.01, "tinted at {deg}°: {m}");
            let black = Bsdf::Principled { base: Vec3::ZERO, metallic: 0.0, alpha: 0.3, eta: 1.0, layers: coated };
            let m = mean_of(black, wo);
            let f0 = fresnel_dielectric(1.0, COAT_ETA) as f64;
            assert!(m.x >= 0.9 * f0 && m.x < 0.5, "the coat alone at {deg}°: {m}");
        }
    }

    fn rel_close(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() <= tol * a.abs().max(b.abs()) + 1e-30
    }

    fn random_upper(rng: &mut Pcg32) -> Vec3 {
        let w = sample_uniform_sphere(rng.next_vec2());
        Vec3::new(w.x, w.y, w.z.abs())
    }

    fn reflective_bsdfs() -> Vec<Bsdf> {
        let mut v = vec![Bsdf::Diffuse { albedo: Vec3::new(0.8, 0.5, 0.2) }];
        for alpha in [0.0, 0.01, 0.05, 0.3, 0.8, 1.0] {
            v.push(Bsdf::Conductor { f0: Vec3::new(0.95, 0.64, 0.54), alpha });
            for metallic in [0.0, 0.4, 1.0] {
                v.push(Bsdf::Principled {
                    base: Vec3::new(0.8, 0.5, 0.2),
                    metallic,
                    alpha,
                    eta: 1.5,
                    layers: Layers::NONE,
                });
            }
        }
        v.push(Bsdf::Principled {
            base: Vec3::new(0.8, 0.5, 0.2),
            metallic: 0.3,
            alpha: 0.3,
            eta: 2.4,
            layers: Layers::NONE,
        });
        v.push(Bsdf::Principled { base: Vec3::ZERO, metallic: 0.0, alpha: 0.3, eta: 1.5, layers: Layers::NONE });
        v.push(Bsdf::Principled {
            base: Vec3::new(0.8, 0.5, 0.2),
            metallic: 0.3,
            alpha: 0.5,
            eta: 1.5,
            layers: LAYERED,
        });
        v.push(Bsdf::Principled {
            base: Vec3::new(0.3, 0.5, 0.9),
            metallic: 0.0,
            alpha: 0.05,
            eta: 1.5,
            layers: Layers { specular: 0.0, coat: 0.5, coat_alpha: 0.3, ..Layers::NONE },
        });
        v
    }

    #[test]
    fn sample_matches_eval() {
        let mut rng = Pcg32::new(11, 2);
        for bsdf in reflective_bsdfs() {
            let mut wos: Vec<Vec3> = test_wos().iter().map(|x| x.1).collect();
            wos.push(dir(89.0, 1.0));
            for _ in 0..20 {
                wos.push(random_upper(&mut rng));
            }
            for wo in wos {
                for _ in 0..2_000 {
                    let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) else {
                        continue;
                    };
                    assert!(!s.delta && s.wi.z > 0.0 && (s.wi.length() - 1.0).abs() < 1e-4);
                    assert!(s.weight.is_finite() && s.pdf.is_finite() && s.pdf > 0.0);
                    let (f, pdf) = bsdf.eval(wo, s.wi);
                    assert!(rel_close(s.pdf, pdf, 1e-3), "{bsdf:?} {wo} {s:?}: eval pdf {pdf}");
                    let w = f / pdf;
                    for c in 0..3 {
                        assert!(rel_close(s.weight[c], w[c], 1e-3), "{bsdf:?} {wo} {s:?}: eval {f} / {pdf}");
                    }
                }
            }
        }
    }

    /// With the bump correction, sampling still matches evaluation, light
    /// from the other side of the smooth surface is none, and the diffuse
    /// shadowing lies in [0, 1] and is 1 for an unbent normal.
    #[test]
    fn bumped_sampling_matches_bumped_evaluation() {
        let mut rng = Pcg32::new(21, 6);
        for bsdf in reflective_bsdfs() {
            for _ in 0..40 {
                let mut smooth = random_upper(&mut rng);
                smooth.z = smooth.z.max(0.3);
                let bump = Bump { smooth: smooth.normalize() };
                let wo = random_upper(&mut rng);
                for _ in 0..200 {
                    let seen = bsdf.at(wo, Some(bump));
                    let Some(s) = seen.sample(rng.next_vec2(), rng.next_f32()) else {
                        continue;
                    };
                    let (f, pdf) = seen.eval(s.wi);
                    assert!(rel_close(s.pdf, pdf, 1e-3) && f.min_element() >= 0.0, "{bsdf:?} {s:?}");
                    for c in 0..3 {
                        assert!(rel_close(s.weight[c], f[c] / pdf, 1e-3), "{bsdf:?} {wo} {s:?}: {f} / {pdf}");
                    }
                    assert!(bump.smooth.dot(s.wi) >= 0.0, "light from below the smooth surface");
                    let (plain, _) = bsdf.eval(wo, s.wi);
                    assert!((f - plain).max_element() <= 1e-6 * plain.max_element().max(1.0), "{f} above {plain}");
                }
            }
        }
        let flat = Bump { smooth: Vec3::Z };
        for _ in 0..1000 {
            let (wo, wi) = (random_upper(&mut rng), random_upper(&mut rng));
            let b = Bsdf::Diffuse { albedo: Vec3::ONE };
            assert_eq!(b.at(wo, Some(flat)).eval(wi), b.eval(wo, wi));
        }
    }

    #[test]
    fn conductor_matches_textbook_formula() {
        // f = D F G2 / (4 cos θo cos θi), Λ(w) = (-1 + sqrt(1 + α² tan² θ)) / 2,
        // G2 = 1 / (1 + Λo + Λi), pdf = G1(wo) D (wo·h) / cos θo / (4 wo·h), in f64.
        let mut rng = Pcg32::new(17, 8);
        let f0 = Vec3::new(0.95, 0.64, 0.54);
        for alpha in [0.01f32, 0.05, 0.3, 0.8, 1.0] {
            let bsdf = Bsdf::Conductor { f0, alpha };
            let a2 = (alpha as f64).powi(2);
            for _ in 0..5_000 {
                let (wo, wi) = (random_upper(&mut rng), random_upper(&mut rng));
                if wo.z < 1e-3 || wi.z < 1e-3 {
                    continue;
                }
                let (o, i) = (wo.as_dvec3(), wi.as_dvec3());
                let h = (o + i).normalize();
                let tan2_h = (1.0 - h.z * h.z) / (h.z * h.z);
                let d = 1.0 / (std::f64::consts::PI * a2 * h.z.powi(4) * (1.0 + tan2_h / a2).powi(2));
                let lambda = |w: glam::DVec3| {
                    let tan2 = (1.0 - w.z * w.z) / (w.z * w.z);
                    0.5 * (-1.0 + (1.0 + a2 * tan2).sqrt())
                };
                let g2 = 1.0 / (1.0 + lambda(o) + lambda(i));
                let g1 = 1.0 / (1.0 + lambda(o));
                let schlick = (1.0 - o.dot(h)).powi(5);
                let pdf = g1 * d / (4.0 * o.z);
                let (fcos, p) = bsdf.eval(wo, wi);
                assert!(rel_close(p, pdf as f32, 1e-4), "{alpha} {wo} {wi}: {p} {pdf}");
                for c in 0..3 {
                    let fr = f0[c] as f64 + (1.0 - f0[c] as f64) * schlick;
                    let expect = d * fr * g2 / (4.0 * o.z * i.z) * i.z;
                    assert!(rel_close(fcos[c], expect as f32, 1e-4), "{alpha} {wo} {wi}");
                }
            }
        }
    }

    #[test]
    fn white_furnace() {
        const N: usize = 100_000;
        let mut rng = Pcg32::new(12, 3);
        for alpha in [0.05, 0.3, 0.8] {
            let bsdf = Bsdf::Conductor { f0: Vec3::ONE, alpha };
            for deg in [0.0, 30.0, 45.0, 60.0, 80.0] {
                let wo = dir(deg, 0.7);
                let (mut sum, mut sum2, mut max) = (0.0f64, 0.0f64, 0.0f32);
                for _ in 0..N {
                    if let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) {
                        let w = s.weight.x;
                        assert!(s.weight.y == w && s.weight.z == w);
                        sum += w as f64;
                        sum2 += (w * w) as f64;
                        max = max.max(w);
                    }
                }
                let mean = sum / N as f64;
                let sigma = ((sum2 / N as f64 - mean * mean).max(0.0) / N as f64).sqrt();
                println!("furnace conductor alpha {alpha} wo {deg}°: mean weight {mean:.5} ± {sigma:.5}");
                // G2/G1 <= 1 for every sample, so the bound is exact up to rounding.
                assert!(max <= 1.0 + 1e-5, "alpha {alpha} wo {deg}: max weight {max}");
                assert!(mean <= 1.0 + 4.0 * sigma + 1e-6);
                if alpha == 0.05 {
                    assert!(mean >= 0.95, "alpha {alpha} wo {deg}: {mean}");
                }
            }
        }
        // The principled surface over a white base keeps its energy at
        // every roughness and angle: the base gets what the dielectric
        // layer does not reflect, the metal its multiple-scattering lobe,
        // both from 32 x 32 tables (within 0.6% of 1).
        for (metallic, alpha) in
            [(0.0, 0.05), (0.0, 0.3), (0.0, 0.8), (0.5, 0.3), (1.0, 0.05), (1.0, 0.3), (1.0, 0.8), (1.0, 1.0)]
        {
            let bsdf = Bsdf::Principled { base: Vec3::ONE, metallic, alpha, eta: 1.5, layers: Layers::NONE };
            for deg in [0.0, 30.0, 60.0, 80.0] {
                let wo = dir(deg, 0.7);
                let (mut sum, mut sum2) = (0.0f64, 0.0f64);
                for _ in 0..N {
                    if let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) {
                        let w = s.weight.x as f64;
                        sum += w;
                        sum2 += w * w;
                    }
                }
                let mean = sum / N as f64;
                let sigma = ((sum2 / N as f64 - mean * mean).max(0.0) / N as f64).sqrt();
                println!("furnace principled metallic {metallic} alpha {alpha} wo {deg}°: {mean:.5} ± {sigma:.5}");
                assert!((mean - 1.0).abs() <= 4.0 * sigma + 6e-3, "metallic {metallic} alpha {alpha} wo {deg}: {mean}");
            }
        }
        let white = Bsdf::Diffuse { albedo: Vec3::ONE };
        for _ in 0..N {
            let wo = random_upper(&mut rng);
            if let Some(s) = white.sample(wo, rng.next_vec2(), rng.next_f32()) {
                assert_eq!(s.weight, Vec3::ONE);
            }
        }
    }

    /// Reciprocity of the diffuse and the conductor. The principled surface
    /// weighs its base and its multiple scattering by the viewer's direction,
    /// as Cycles' Principled BSDF does, and is not reciprocal.
    #[test]
    fn reciprocity() {
        let mut rng = Pcg32::new(13, 4);
        for bsdf in reflective_bsdfs().into_iter().filter(|b| !matches!(b, Bsdf::Principled { .. })) {
            for _ in 0..20_000 {
                let (wo, wi) = (random_upper(&mut rng), random_upper(&mut rng));
                if wo.z <= 1e-4 || wi.z <= 1e-4 {
                    continue;
                }
                let a = bsdf.eval(wo, wi).0 / wi.z;
                let b = bsdf.eval(wi, wo).0 / wo.z;
                assert!(a.is_finite() && a.min_element() >= 0.0);
                for c in 0..3 {
                    assert!(rel_close(a[c], b[c], 1e-5), "{bsdf:?} {wo} {wi}: {a} {b}");
                }
            }
        }
    }

    #[test]
    fn support_and_degenerate_inputs() {
        let mut rng = Pcg32::new(14, 5);
        let mut bsdfs = reflective_bsdfs();
        for eta in [1.5, 1e-30, 0.7, 1e30] {
            bsdfs.push(Bsdf::Dielectric { eta, tint: Vec3::ONE });
        }
        for alpha in [f32::NAN, -1.0, 1e30] {
            bsdfs.push(Bsdf::Conductor { f0: Vec3::splat(0.5), alpha });
        }
        let edge_u = [0.0, 0.5, ONE_MINUS_EPSILON, 1.0];
        for bsdf in bsdfs {
            // Lower hemisphere and grazing: no reflection for one-sided lobes.
            for _ in 0..1000 {
                let w = random_upper(&mut rng);
                let below = Vec3::new(w.x, w.y, -w.z);
                if !bsdf.is_delta() {
                    assert_eq!(bsdf.eval(below, w), (Vec3::ZERO, 0.0));
                    assert_eq!(bsdf.eval(w, below), (Vec3::ZERO, 0.0));
                    assert!(bsdf.sample(below, rng.next_vec2(), 0.5).is_none());
                }
            }
            let flat = Vec3::new(0.6, 0.8, 0.0);
            assert!(bsdf.sample(flat, Vec2::splat(0.3), 0.3).is_none(), "{bsdf:?}");
            assert!(bsdf.sample(Vec3::NAN, Vec2::splat(0.3), 0.3).is_none(), "{bsdf:?}");
            for wo in [Vec3::Z, dir(89.99, 0.0), Vec3::new(1.0, 0.0, 1e-7).normalize(), Vec3::new(0.0, 1.0, 1e-30)] {
                for &ux in &edge_u {
                    for &uy in &edge_u {
                        for ul in [0.0, ONE_MINUS_EPSILON, 1.0, f32::NAN] {
                            let (f, pdf) = bsdf.eval(wo, dir(30.0, ux * 6.0));
                            assert!(f.is_finite() && pdf.is_finite());
                            if let Some(s) = bsdf.sample(wo, Vec2::new(ux, uy), ul) {
                                assert!(s.wi.is_finite() && s.weight.is_finite(), "{bsdf:?} {s:?}");
                                assert!(s.pdf.is_finite() && s.pdf > 0.0, "{bsdf:?} {s:?}");
                            }
                        }
                    }
                }
            }
        }
        assert!(ggx_d(Vec3::NEG_Z, 0.3) == 0.0 && ggx_d(Vec3::Z, 0.0).is_finite());
        // Out-of-range roughness behaves as the clamped value.
        let (wo, wi) = (dir(30.0, 0.1), dir(31.0, 0.1 + PI));
        let eval = |alpha| Bsdf::Conductor { f0: Vec3::ONE, alpha }.eval(wo, wi);
        assert_eq!(eval(0.0), eval(MIN_ALPHA));
        assert_eq!(eval(f32::NAN), eval(MIN_ALPHA));
        assert_eq!(eval(7.0), eval(MAX_ALPHA));
        assert_eq!(smith_g1(Vec3::Z, 0.5), 1.0);
        assert_eq!(smith_g1(Vec3::X, 0.5), 0.0);
    }

    #[test]
    fn ggx_d_normalised() {
        // ∫ D(h) cos θh dω = 1 and ∫ D_wo(h) dω = ∫ G1 max(0, wo·h) D / wo.z dω = 1.
        for alpha in [0.05f32, 0.3, 0.8] {
            let wo = dir(60.0, 0.4);
            let f = |theta: f64, phi: f64| {
                let (st, ct) = theta.sin_cos();
                let h = Vec3::new((st * phi.cos()) as f32, (st * phi.sin()) as f32, ct as f32);
                let d = ggx_d(h, alpha) as f64;
                let vis = smith_g1(wo, alpha) as f64 * wo.dot(h).max(0.0) as f64 / wo.z as f64;
                (d * ct * st, d * vis * st)
            };
            let tau = 2.0 * std::f64::consts::PI;
            let r = [0.0, std::f64::consts::FRAC_PI_2, 0.0, tau];
            let proj = adapt(&|t, p| f(t, p).0, r, gl2(&|t, p| f(t, p).0, r[0], r[1], r[2], r[3]), 12);
            let vis = adapt(&|t, p| f(t, p).1, r, gl2(&|t, p| f(t, p).1, r[0], r[1], r[2], r[3]), 12);
            assert!((proj - 1.0).abs() < 1e-3, "alpha {alpha}: ∫D cos = {proj}");
            assert!((vis - 1.0).abs() < 1e-3, "alpha {alpha}: ∫D_wo = {vis}");
        }
    }

    #[test]
    fn dielectric_fresnel() {
        assert!((fresnel_dielectric(1.0, 1.5) - 0.04).abs() < 1e-6);
        assert!((fresnel_dielectric(-1.0, 1.5) - 0.04).abs() < 1e-6);
        assert_eq!(fresnel_dielectric(0.0, 1.5), 1.0);
        assert_eq!(fresnel_dielectric(0.7, 1.0), 0.0);
        // Against an f64 reference (outside incidence is well conditioned).
        let reference = |cos_i: f64, eta: f64| {
            let cos_t = (1.0 - (1.0 - cos_i * cos_i) / (eta * eta)).sqrt();
            let rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
            let rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
            0.5 * (rs * rs + rp * rp)
        };
        let mut rng = Pcg32::new(15, 6);
        for _ in 0..10_000 {
            let cos_i = rng.next_f32();
            for eta in [1.1f32, 1.5, 2.4] {
                let a = fresnel_dielectric(cos_i, eta);
                assert!((a as f64 - reference(cos_i as f64, eta as f64)).abs() < 1e-6, "{cos_i}");
                assert!((0.0..=1.0).contains(&a));
            }
            // Same reflectance on both sides of the interface for corresponding
            // angles. Inside incidence near the critical angle is ill-conditioned
            // (d cos_out / d cos_in = eta² cos_in / cos_out), hence cos_i >= 0.05.
            if cos_i >= 0.05 {
                let c = cos_i as f64;
                let cos_t = (1.0 - (1.0 - c * c) / 2.25).sqrt() as f32;
                let (a, b) = (fresnel_dielectric(cos_i, 1.5), fresnel_dielectric(-cos_t, 1.5));
                assert!((a - b).abs() < 1e-5, "{cos_i}: {a} {b}");
            }
        }
        // Total internal reflection beyond the critical angle asin(1/1.5) ≈ 41.8°.
        assert_eq!(fresnel_dielectric(-(42.0f32.to_radians().cos()), 1.5), 1.0);
        assert!(fresnel_dielectric(-(41.0f32.to_radians().cos()), 1.5) < 1.0);
    }

    #[test]
    fn dielectric_sampling() {
        const N: usize = 100_000;
        let eta = 1.5;
        let tint = Vec3::new(0.9, 0.7, 0.5);
        let glass = Bsdf::Dielectric { eta, tint };
        assert!(glass.is_delta());
        assert!(!reflective_bsdfs().iter().any(|b| b.is_delta()));
        let mut rng = Pcg32::new(16, 7);
        // (angle from the normal of wo's side, wo outside?)
        for (deg, outside) in [(0.0, true), (60.0, true), (85.0, true), (20.0, false), (40.0, false)] {
            let mut wo = dir(deg, 1.1);
            if !outside {
                wo.z = -wo.z;
            }
            let f = fresnel_dielectric(wo.z, eta) as f64;
            let mut reflected = 0usize;
            for _ in 0..N {
                let s = glass.sample(wo, rng.next_vec2(), rng.next_f32()).expect("glass sample");
                assert!(s.delta && s.pdf > 0.0 && s.weight.is_finite());
                assert!((s.wi.length() - 1.0).abs() < 1e-5);
                if s.wi.z * wo.z > 0.0 {
                    reflected += 1;
                    assert_eq!(s.wi, Vec3::new(-wo.x, -wo.y, wo.z));
                    assert_eq!(s.weight, Vec3::ONE);
                    assert!((s.pdf as f64 - f).abs() < 1e-6);
                } else {
                    // Snell: eta_i sin θi = eta_t sin θt, opposite side, opposite azimuth.
                    let (eta_i, eta_t) = if outside { (1.0, eta) } else { (eta, 1.0) };
                    let sin_i = (1.0 - wo.z * wo.z).max(0.0).sqrt();
                    let sin_t = (1.0 - s.wi.z * s.wi.z).max(0.0).sqrt();
                    assert!((eta_i * sin_i - eta_t * sin_t).abs() < 1e-5, "{wo} {s:?}");
                    assert!(s.wi.z * wo.z < 0.0);
                    assert!(s.wi.x * wo.x <= 0.0 && s.wi.y * wo.y <= 0.0);
                    let etap: f32 = eta_t / eta_i;
                    assert!((s.weight - tint / (etap * etap)).abs().max_element() < 1e-6);
                    assert!((s.pdf as f64 - (1.0 - f)).abs() < 1e-6);
                }
                // Delta lobes are never "hit" by evaluation, not even at the sampled direction.
                assert_eq!(glass.eval(wo, s.wi), (Vec3::ZERO, 0.0));
                assert_eq!(glass.eval(s.wi, wo), (Vec3::ZERO, 0.0));
            }
            let sigma = (f * (1.0 - f) / N as f64).sqrt();
            let freq = reflected as f64 / N as f64;
            println!("dielectric wo {deg}° outside {outside}: F = {f:.5}, reflected {freq:.5} ± {sigma:.5}");
            assert!((freq - f).abs() <= 4.0 * sigma + 1e-9, "{deg} {outside}: {freq} vs {f}");
        }
        // Total internal reflection from inside at grazing angles always reflects.
        for deg in [42.0, 50.0, 70.0, 85.0, 89.9] {
            let mut wo = dir(deg, 0.2);
            wo.z = -wo.z;
            for ul in [0.0, 0.5, 0.999, ONE_MINUS_EPSILON, 1.0] {
                let s = glass.sample(wo, Vec2::ZERO, ul).expect("TIR sample");
                assert_eq!(s.wi, Vec3::new(-wo.x, -wo.y, wo.z));
                assert_eq!((s.weight, s.pdf, s.delta), (Vec3::ONE, 1.0, true));
            }
        }
        // eta = 1 passes straight through.
        let air = Bsdf::Dielectric { eta: 1.0, tint: Vec3::ONE };
        let wo = dir(30.0, 0.5);
        let s = air.sample(wo, Vec2::ZERO, 0.0).unwrap();
        assert!((s.wi + wo).length() < 1e-6 && s.weight == Vec3::ONE && s.pdf == 1.0);
        // Invalid eta gives no sample.
        for eta in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert!(Bsdf::Dielectric { eta, tint: Vec3::ONE }.sample(wo, Vec2::ZERO, 0.5).is_none());
        }
    }
}
