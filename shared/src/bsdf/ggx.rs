//! The GGX microfacet distribution (Trowbridge-Reitz, Smith masking in
//! closed form, visible-normal sampling by spherical caps), the Fresnel
//! terms, and the conductor built from them.

// `!(x > 0.0)` is used on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::{BsdfSample, MAX_ALPHA, MIN_ALPHA};
use crate::sampling::sin_cos_turns;
use core::f32::consts::FRAC_1_PI;
use glam::{Vec2, Vec3};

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
pub(super) fn clamp_alpha(alpha: f32) -> f32 {
    if alpha > MIN_ALPHA {
        alpha.min(MAX_ALPHA)
    } else {
        MIN_ALPHA
    }
}

#[inline]
pub(super) fn alpha2(alpha: f32) -> f32 {
    let a = clamp_alpha(alpha);
    a * a
}

#[inline]
pub(super) fn ggx_d_a2(h: Vec3, a2: f32) -> f32 {
    let t = h.x * h.x + h.y * h.y + a2 * h.z * h.z;
    if h.z > 0.0 {
        a2 * FRAC_1_PI / (t * t)
    } else {
        0.0
    }
}

/// `sqrt(z² + α² (x² + y²))`, so that `Λ(w) = (s / |z| - 1) / 2`.
#[inline]
pub(super) fn ggx_s(w: Vec3, a2: f32) -> f32 {
    (w.z * w.z + a2 * (w.x * w.x + w.y * w.y)).sqrt()
}

#[inline]
pub(super) fn fresnel_schlick(f0: Vec3, cos: f32) -> Vec3 {
    let m = (1.0 - cos).clamp(0.0, 1.0);
    let m2 = m * m;
    f0 + (Vec3::ONE - f0) * (m2 * m2 * m)
}

/// Unit half vector of two unit directions with `wo.z + wi.z > 0`, and
/// `wo·h = wi·h = |wo + wi| / 2` (symmetric in its arguments).
#[inline]
pub(super) fn half_vector(wo: Vec3, wi: Vec3) -> (Vec3, f32) {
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
pub(super) fn conductor_eval(f0: Vec3, alpha: f32, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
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
pub(super) fn conductor_sample(f0: Vec3, alpha: f32, wo: Vec3, u: Vec2) -> Option<BsdfSample> {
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
pub(super) struct GgxLobe {
    pub(super) fcos: f32,
    pub(super) pdf: f32,
    pub(super) cos_oh: f32,
    pub(super) so: f32,
    pub(super) si: f32,
}

/// [`GgxLobe`] for `wo.z, wi.z > 0` (the closed forms above).
#[inline]
pub(super) fn ggx_lobe(alpha: f32, wo: Vec3, wi: Vec3) -> GgxLobe {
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
pub(super) fn ggx_sample(alpha: f32, wo: Vec3, u: Vec2) -> Option<(Vec3, GgxLobe)> {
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
pub(super) fn ggx_visible_normal(alpha: f32, wo: Vec3, u: Vec2) -> Vec3 {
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
