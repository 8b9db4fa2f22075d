//! Glass: the smooth dielectric interface (a delta lobe) and the rough one
//! (GGX reflection and refraction, its energy kept by the glass table of
//! [`crate::ggx_albedo`]).

// `!(x > 0.0)` is used on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::ggx::{alpha2, clamp_alpha, fresnel_dielectric, ggx_d_a2, ggx_s, ggx_visible_normal};
use super::{BsdfSample, MAX_ETA};
use crate::ggx_albedo;
use glam::{Vec2, Vec3};

/// How the interface splits light at cosine `cos` to its (micro)normal,
/// `eta` the IOR across it as [`fresnel_dielectric`] takes them:
/// `(p, reflected, transmitted)`, the probability of reflecting and what
/// multiplies the white interface's reflection and transmission once they
/// are valued with `p` as their Fresnel factor. A white `specular` (the
/// common case): the exact Fresnel `F`, and 1 and 1. Tinted, as Cycles'
/// Principled glass tints its reflection by Specular Tint: per channel
/// `F_c = F0 s_c + (1 - F0 s_c) w`, `F0` the reflectance at normal
/// incidence, `s` the tint and `w = (F - F0) / (1 - F0)` how far the exact
/// Fresnel has gone from `F0` towards 1 (total internal reflection: 1);
/// `p` the mean of `F_c`, reflection `F_c / p`, transmission `(1 - F_c) /
/// (1 - p)`.
#[inline(always)]
fn split(cos: f32, eta: f32, specular: Vec3) -> (f32, Vec3, Vec3) {
    let f = fresnel_dielectric(cos, eta);
    if specular == Vec3::ONE {
        return (f, Vec3::ONE, Vec3::ONE);
    }
    let f0 = ((eta - 1.0) / (eta + 1.0)).powi(2);
    let w = if f0 < 1.0 { ((f - f0) / (1.0 - f0)).clamp(0.0, 1.0) } else { 1.0 };
    let tinted = (f0 * specular.max(Vec3::ZERO)).min(Vec3::ONE);
    let fc = tinted + (Vec3::ONE - tinted) * w;
    let p = (fc.x + fc.y + fc.z) / 3.0;
    let reflected = if p > 0.0 { fc / p } else { Vec3::ZERO };
    let transmitted = if p < 1.0 { (Vec3::ONE - fc) / (1.0 - p) } else { Vec3::ZERO };
    (p, reflected, transmitted)
}

/// The rough dielectric's `(f cos, pdf)` for `wo`, `wi` on either side:
/// with `eta'` the IOR of `wi`'s side over `wo`'s, reflection `D G2 F /
/// (4 |wo.z|)`, refraction `|wo.h| |wi.h| D G2 (1 - F) tint / (|wo.z|
/// (wo.h + eta' wi.h)^2)` (radiance compressed by `1 / eta'^2`); densities
/// of the visible-normal sampling, times F or 1 - F. F is the exact Fresnel
/// where `specular` is white, else as [`split`] tints it.
#[inline(never)]
pub(super) fn rough_dielectric_eval(
    eta: f32,
    tint: Vec3,
    specular: Vec3,
    alpha: f32,
    wo: Vec3,
    wi: Vec3,
) -> (Vec3, f32) {
    let (fcos, pdf) = rough_dielectric_eval_single(eta, tint, specular, alpha, wo, wi);
    (fcos * glass_energy_scale(eta, alpha, wo), pdf)
}

/// `1 / E(mu_o)` of the rough glass lobe (its energy albedo from the
/// glass table), which makes it keep its energy as Cycles' multiscatter
/// GGX glass does.
#[inline]
pub(super) fn glass_energy_scale(eta: f32, alpha: f32, wo: Vec3) -> f32 {
    let eta = eta.clamp(1.0 / MAX_ETA, MAX_ETA);
    // The table's IOR is inside over outside, from 1 up.
    let (eta_table, inside) = if eta >= 1.0 { (eta, wo.z < 0.0) } else { (1.0 / eta, wo.z > 0.0) };
    1.0 / ggx_albedo::glass_albedo(wo.z.abs(), clamp_alpha(alpha).sqrt(), eta_table, inside).max(0.1)
}

/// The rough glass lobe without its energy compensation.
#[inline]
pub(super) fn rough_dielectric_eval_single(
    eta: f32,
    tint: Vec3,
    specular: Vec3,
    alpha: f32,
    wo: Vec3,
    wi: Vec3,
) -> (Vec3, f32) {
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
    let (f, reflected, transmitted) = split(cos_oh, eta, specular);
    let visible = g1 * d * cos_oh.abs() / zo;
    if reflect {
        let fcos = d * g2 * f / (4.0 * zo);
        return (reflected * fcos, visible * f / (4.0 * cos_oh.abs()));
    }
    let denom = cos_oh + etap * cos_ih;
    let denom2 = denom * denom;
    if !(denom2 > 0.0) {
        return (Vec3::ZERO, 0.0);
    }
    let jacobian = etap * etap * cos_ih.abs() / denom2;
    let fcos = cos_oh.abs() * cos_ih.abs() * d * g2 * (1.0 - f) / (zo * denom2);
    (tint * transmitted * fcos, visible * (1.0 - f) * jacobian)
}

/// A direction from the rough dielectric: a visible normal for `wo` (on
/// its side), then reflection with probability F or refraction through it.
#[inline(never)]
pub(super) fn rough_dielectric_sample(
    eta: f32,
    tint: Vec3,
    specular: Vec3,
    alpha: f32,
    wo: Vec3,
    u: Vec2,
    u_lobe: f32,
) -> Option<BsdfSample> {
    let mut s = rough_dielectric_sample_with(eta, tint, specular, alpha, wo, u, u_lobe)?;
    s.weight *= glass_energy_scale(eta, alpha, wo);
    Some(s)
}

/// A sample of the white rough glass lobe without its energy compensation
/// (for the glass table).
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) fn rough_dielectric_single(eta: f32, alpha: f32, wo: Vec3, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
    rough_dielectric_sample_with(eta, Vec3::ONE, Vec3::ONE, alpha, wo, u, u_lobe)
}

#[inline]
pub(super) fn rough_dielectric_sample_with(
    eta: f32,
    tint: Vec3,
    specular: Vec3,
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
    let f = split(cos_om, etap, specular).0;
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
    let (fcos, pdf) = rough_dielectric_eval_single(eta, tint, specular, alpha, wo, wi);
    if !(pdf > 0.0 && pdf.is_finite()) || fcos == Vec3::ZERO {
        return None;
    }
    Some(BsdfSample { wi, weight: fcos / pdf, pdf, delta: false })
}

/// Smooth dielectric (pbrt-v4 `DielectricBxDF`, specular case). Reflection
/// with probability F (exact Fresnel), weight 1; refraction with probability
/// `1 - F`, weight `tint / η'²`, where `η'` = IOR of `wi`'s side over IOR of
/// `wo`'s side (`eta` if `wo.z > 0`, `1 / eta` otherwise): radiance is
/// compressed into the denser medium (radiance transport, `L / η²` is
/// invariant along a refracted ray). A tinted `specular` splits the light
/// as [`split`] does: the weights then carry its factors.
#[inline]
pub(super) fn dielectric_sample(eta: f32, tint: Vec3, specular: Vec3, wo: Vec3, u_lobe: f32) -> Option<BsdfSample> {
    if !(wo.z.abs() > 0.0 && eta > 0.0 && eta.is_finite()) {
        return None;
    }
    let eta = eta.clamp(1.0 / MAX_ETA, MAX_ETA);
    let (r, reflected, transmitted) = split(wo.z, eta, specular);
    let r = r.clamp(0.0, 1.0);
    let t = 1.0 - r;
    // NaN or negative u_lobe acts as 0, so reflection is chosen only with r > 0.
    if u_lobe.max(0.0) < r || !(t > 0.0) {
        return Some(BsdfSample { wi: Vec3::new(-wo.x, -wo.y, wo.z), weight: reflected, pdf: r, delta: true });
    }
    let (etap, cos_i) = if wo.z > 0.0 { (eta, wo.z) } else { (1.0 / eta, -wo.z) };
    let inv_etap = 1.0 / etap;
    let sin2_t = (1.0 - cos_i * cos_i).max(0.0) * (inv_etap * inv_etap);
    if !(sin2_t < 1.0) {
        return None;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let wi = Vec3::new(-wo.x * inv_etap, -wo.y * inv_etap, -cos_t.copysign(wo.z));
    Some(BsdfSample { wi, weight: tint * transmitted * (inv_etap * inv_etap), pdf: t, delta: true })
}
