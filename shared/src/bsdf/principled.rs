//! glTF's metallic-roughness surface as Cycles' Principled BSDF layers it:
//! a metal, a dielectric specular layer over a diffuse base, a clear coat,
//! each GGX lobe compensated for multiple scattering, and a sheen over it
//! all (see [`super::Bsdf::Principled`]).

// `!(x > 0.0)` is used on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::ggx::{clamp_alpha, fresnel_dielectric, fresnel_schlick, ggx_lobe, ggx_sample};
use super::sheen::{sheen_at, SheenAt};
use super::{BsdfSample, Bump, Layers, COAT_ETA, MAX_ETA};
use crate::ggx_albedo;
use crate::sampling::{sample_cosine_hemisphere, Frame, ONE_MINUS_EPSILON};
use core::f32::consts::FRAC_1_PI;
use glam::{Vec2, Vec3};

/// The principled surface at one `wo`, as Cycles' Principled BSDF layers
/// it: its parameters clamped; each GGX lobe's multiple-scattering scale
/// `1 + F_ms (1 - E(mu_o)) / E(mu_o)` (Cycles' multiscatter GGX: the
/// single-scattering lobe scaled, from `wo` alone), `F_ms = F_ss E_avg /
/// (1 - F_ss (1 - E_avg))` with the Fresnel's hemispherical average `F_ss`;
/// the weight of each layer, what the layers above do not reflect towards
/// the viewer; and the probabilities of sampling the sheen, the coat's and
/// the base's GGX lobes (the rest goes to the diffuse base), their shares
/// of the energy at `wo`.
pub(super) struct PrincipledAt {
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
    /// The coat: weight (times what the sheen leaves it), alpha,
    /// multiple-scattering scale, and `(1 - coat A_coat(mu_o))` times what
    /// the sheen leaves: what reaches every layer below the coat.
    coat: f32,
    coat_alpha: f32,
    coat_scale: f32,
    below: f32,
    /// The frames of the coat's and the sheen's own normals, where they
    /// are not the surface's.
    coat_frame: Option<Frame>,
    sheen_frame: Option<Frame>,
    sheen: Option<SheenAt>,
    p_sheen: f32,
    p_coat: f32,
    p_glossy: f32,
}

/// `F_ms` of a lobe whose Fresnel averages `f_ss` over the hemisphere.
#[inline]
pub(super) fn multiple_fresnel(f_ss: Vec3, e_avg: f32) -> Vec3 {
    f_ss * e_avg / (Vec3::ONE - f_ss * (1.0 - e_avg))
}

/// The hemispherical average of the exact dielectric Fresnel of `eta`
/// above 1, in Cycles' fit.
#[inline]
pub(super) fn dielectric_fresnel_average(eta: f32) -> f32 {
    (eta - 1.0) / (4.08567 + 1.00071 * eta)
}

/// A dielectric GGX layer of IOR `eta` and roughness `r` seen from `mu_o`:
/// its multiple-scattering scale and its albedo (both per channel for a
/// tinted `F0`: the Fresnel `f0t + (1 - f0t) w`, `w` the exact Fresnel's
/// rise from `f0` to 1).
#[inline]
#[allow(clippy::too_many_arguments)]
pub(super) fn dielectric_layer(
    mu_o: f32,
    r: f32,
    e_o: f32,
    e_avg: f32,
    eta: f32,
    f0: f32,
    f0_tint: Vec3,
) -> (Vec3, Vec3) {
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

/// The clear coat (a white GGX dielectric of IOR [`COAT_ETA`] and
/// `coat_alpha`, already clamped) seen from `mu_o`: its multiple-scattering
/// scale and its albedo (at most 1).
#[inline]
fn coat_layer(mu_o: f32, coat_alpha: f32) -> (f32, f32) {
    let (f0, rc) = (fresnel_dielectric(1.0, COAT_ETA), coat_alpha.sqrt());
    let (e_c, e_c_avg) = (ggx_albedo::albedo(mu_o, rc).max(1e-3), ggx_albedo::average(rc));
    let (scale, albedo) = dielectric_layer(mu_o, rc, e_c, e_c_avg, COAT_ETA, f0, Vec3::splat(f0));
    (scale.x, albedo.x.min(1.0))
}

/// What a clear coat of GGX `coat_alpha` reflects towards the viewer at
/// `mu_o` (`|cos|` to the surface's normal): the share of the light it
/// takes from the layers below, glass included.
#[inline(never)]
pub fn coat_albedo(mu_o: f32, coat_alpha: f32) -> f32 {
    coat_layer(mu_o.clamp(0.0, 1.0), clamp_alpha(coat_alpha)).1
}

/// [`PrincipledAt`] of these parameters. Most surfaces have neither a
/// sheen nor a coat normal of their own; they take a build of the code
/// without either (the other costs them several percent of their speed).
#[inline]
pub(super) fn principled_params(
    base: Vec3,
    metallic: f32,
    alpha: f32,
    eta: f32,
    layers: &Layers,
    wo: Vec3,
) -> PrincipledAt {
    if layers.sheen.max_element() > 0.0 || layers.coat_normal != Vec3::Z {
        layered_params::<true>(base, metallic, alpha, eta, layers, wo)
    } else {
        layered_params::<false>(base, metallic, alpha, eta, layers, wo)
    }
}

/// [`principled_params`], with (`EXTRA`) or without the sheen and the
/// coat's own normal.
#[inline(never)]
fn layered_params<const EXTRA: bool>(
    base: Vec3,
    metallic: f32,
    alpha: f32,
    eta: f32,
    layers: &Layers,
    wo: Vec3,
) -> PrincipledAt {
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
    // The coat over everything, in the frame of its own normal if it has one.
    let mut coat = layers.coat.clamp(0.0, 1.0);
    let coat_alpha = clamp_alpha(layers.coat_alpha);
    let bent = EXTRA && layers.coat_normal != Vec3::Z && coat > 0.0;
    let coat_frame = bent.then(|| Frame::from_normal(layers.coat_normal));
    let wo_c = coat_frame.map_or(wo, |f| f.to_local(wo));
    if !(wo_c.z > 0.0) {
        coat = 0.0;
    }
    let (coat_scale, coat_albedo) = if coat > 0.0 { coat_layer(wo_c.z, coat_alpha) } else { (0.0, 0.0) };
    // The sheen over the coat, its normal between the surface's and the coat's.
    let sheen_frame = if bent && layers.sheen.max_element() > 0.0 {
        let n = Vec3::Z.lerp(layers.coat_normal, layers.coat.clamp(0.0, 1.0)).normalize_or_zero();
        (n != Vec3::ZERO).then(|| Frame::from_normal(n))
    } else {
        None
    };
    let sheen = if EXTRA && layers.sheen.max_element() > 0.0 {
        sheen_at(layers.sheen, layers.sheen_roughness, sheen_frame.map_or(wo, |f| f.to_local(wo)))
    } else {
        None
    };
    let (coat, below, sheened) = match &sheen {
        Some(s) => {
            let above = (1.0 - s.albedo.max_element()).clamp(0.0, 1.0);
            (coat * above, (1.0 - coat * coat_albedo).clamp(0.0, 1.0) * above, s.albedo.element_sum() / 3.0)
        }
        None => (coat, (1.0 - coat * coat_albedo).clamp(0.0, 1.0), 0.0),
    };
    let metal = (e_single * metal_scale * fresnel_schlick(base, wo.z)).element_sum() / 3.0;
    let glossy = below * (m * metal + (1.0 - m) * layer.element_sum().min(3.0) / 3.0);
    let diffuse = below * (1.0 - m) * through_o * base.element_sum() * (1.0 / 3.0);
    let coated = coat * coat_albedo;
    let total = coated + glossy + diffuse + sheened;
    let (p_sheen, p_coat, p_glossy) =
        if total > 0.0 { (sheened / total, coated / total, glossy / total) } else { (0.0, 0.0, 1.0) };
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
        coat_frame,
        sheen_frame,
        sheen,
        p_sheen,
        p_coat,
        p_glossy,
    }
}

/// What a normal map's bump correction leaves of the principled surface's
/// lobes at one `wi` (all of them where there is no normal map): whether
/// the lobes of the frame's normal count (`upper`), the sheen's shadowing,
/// the diffuse base's cosine to its own normal (0 below it; its density
/// follows it) and its shadowing (0 where no light comes).
#[derive(Clone, Copy)]
pub(super) struct Lit {
    pub(super) upper: bool,
    pub(super) shadowing: f32,
    pub(super) diffuse_cos: f32,
    pub(super) diffuse: f32,
}

impl Lit {
    /// The lobes at `wi` without a normal map (`wi.z > 0`), or with `bump`.
    #[inline]
    pub(super) fn at(wi: Vec3, bump: Option<&Bump>) -> Lit {
        match bump {
            None => Lit { upper: true, shadowing: 1.0, diffuse_cos: wi.z, diffuse: 1.0 },
            Some(b) => {
                let (valid, shadowing) = b.at(wi);
                let (diffuse_cos, diffuse) = b.diffuse_at(wi);
                Lit { upper: valid && wi.z > 0.0, shadowing, diffuse_cos, diffuse }
            }
        }
    }
}

impl PrincipledAt {
    /// `(f cos, pdf)` at `wi`, the lobes as `lit` leaves them (Cycles
    /// applies the bump shadowing to its diffuse closures, the sheen among
    /// them). The density is the whole mixture's, also where a lobe's
    /// value is cut.
    #[inline]
    pub(super) fn value(&self, wo: Vec3, wi: Vec3, lit: Lit) -> (Vec3, f32) {
        let m = self.metallic;
        let (glossy, mut pdf) = if wi.z > 0.0 {
            let g = ggx_lobe(self.alpha, wo, wi);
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
            ((metal + specular) * if lit.upper { g.fcos } else { 0.0 }, self.p_glossy * g.pdf)
        } else {
            (Vec3::ZERO, 0.0)
        };
        let diffuse = self.base * ((1.0 - m) * self.through_o * lit.diffuse_cos * FRAC_1_PI * lit.diffuse);
        let mut fcos = (glossy + diffuse) * self.below;
        let p_diffuse = 1.0 - self.p_glossy - self.p_coat - self.p_sheen;
        pdf += p_diffuse * lit.diffuse_cos * FRAC_1_PI;
        if self.coat > 0.0 {
            let (wo_c, wi_c) = self.coat_frame.map_or((wo, wi), |f| (f.to_local(wo), f.to_local(wi)));
            if wi_c.z > 0.0 {
                let c = ggx_lobe(self.coat_alpha, wo_c, wi_c);
                if lit.upper {
                    let f = fresnel_dielectric(c.cos_oh, COAT_ETA) * self.coat_scale * self.coat;
                    fcos += Vec3::splat(f * c.fcos);
                }
                pdf += self.p_coat * c.pdf;
            }
        }
        if let Some(s) = &self.sheen {
            let d = s.density(self.sheen_frame.map_or(wi, |f| f.to_local(wi)));
            if lit.upper {
                fcos += s.albedo * (d * lit.shadowing);
            }
            pdf += self.p_sheen * d;
        }
        (fcos, pdf)
    }
}

#[inline(never)]
pub(super) fn principled_eval(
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
    principled_params(base, metallic, alpha, eta, layers, wo).value(wo, wi, Lit::at(wi, None))
}

#[inline(never)]
#[allow(clippy::too_many_arguments)]
pub(super) fn principled_sample(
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
    /// The share of the mixture's samples that go to the diffuse base.
    #[inline(always)]
    pub(super) fn diffuse_share(&self) -> f32 {
        1.0 - self.p_glossy - self.p_coat - self.p_sheen
    }

    /// [`PrincipledAt::sample`] with the lobe picked by `u.x` itself, which
    /// is then stretched over the lobe's share, so that each lobe's points
    /// keep the 2D stratification of `u` (a lobe number of their own picks
    /// a random subset of them for each lobe). The same density.
    #[inline]
    pub(super) fn sample_split(&self, wo: Vec3, u: Vec2, bump: Option<&Bump>) -> Option<BsdfSample> {
        let edges = [self.p_sheen, self.p_sheen + self.p_coat, self.p_sheen + self.p_coat + self.p_glossy];
        let lo = edges.iter().copied().filter(|&e| e <= u.x).fold(0.0f32, f32::max);
        let hi = edges.iter().copied().filter(|&e| e > u.x).fold(1.0f32, f32::min);
        let x = ((u.x - lo) / (hi - lo)).min(ONE_MINUS_EPSILON);
        self.sample(wo, Vec2::new(x, u.y), u.x, bump)
    }

    /// A direction from the sheen, the coat's or the base's GGX lobe or the
    /// cosine lobe, picked by `u_lobe`, and its weight under the mixture's density
    /// (with the bump correction of `bump`, if any).
    #[inline(never)]
    pub(super) fn sample(&self, wo: Vec3, u: Vec2, u_lobe: f32, bump: Option<&Bump>) -> Option<BsdfSample> {
        // A diffuse base with a normal of its own reaches below the frame's.
        let bent = bump.filter(|b| b.diffuse != Vec3::Z);
        // NaN or negative u_lobe picks the GGX lobes (where they have any share).
        let wi = if let (Some(s), true) = (&self.sheen, u_lobe < self.p_sheen) {
            let wi = s.sample(u);
            self.sheen_frame.map_or(wi, |f| f.to_world(wi))
        } else if u_lobe < self.p_sheen + self.p_coat {
            match &self.coat_frame {
                Some(f) => f.to_world(ggx_sample(self.coat_alpha, f.to_local(wo), u)?.0),
                None => ggx_sample(self.coat_alpha, wo, u)?.0,
            }
        } else if !(u_lobe >= self.p_sheen + self.p_coat + self.p_glossy) {
            ggx_sample(self.alpha, wo, u)?.0
        } else if let Some(b) = bent {
            Frame::from_normal(b.diffuse).to_world(sample_cosine_hemisphere(u))
        } else {
            sample_cosine_hemisphere(u)
        };
        if !(wi.z > 0.0 || bent.is_some()) {
            return None;
        }
        let lit = Lit::at(wi, bump);
        let (fcos, pdf) = self.value(wo, wi, lit);
        let valid = lit.upper || lit.diffuse > 0.0;
        if !(valid && pdf > 0.0 && pdf.is_finite()) || (bump.is_some() && fcos == Vec3::ZERO) {
            return None;
        }
        Some(BsdfSample { wi, weight: fcos / pdf, pdf, delta: false })
    }
}
