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

mod dielectric;
mod ggx;
mod principled;
mod sheen;
#[cfg(test)]
mod tests;

use crate::sampling::{sample_cosine_hemisphere, Frame};
use core::f32::consts::FRAC_1_PI;
#[cfg(test)]
pub(crate) use dielectric::rough_dielectric_single;
use dielectric::{dielectric_sample, rough_dielectric_eval, rough_dielectric_sample};
use ggx::{conductor_eval, conductor_sample};
pub use ggx::{fresnel_dielectric, ggx_d, smith_g1};
use glam::{Vec2, Vec3};
pub use principled::coat_albedo;
use principled::{principled_eval, principled_params, principled_sample, Lit, PrincipledAt};
pub use sheen::sheen_share;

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
    /// multiplies transmitted light only; `specular`, where it is not white,
    /// tints the reflectance at normal incidence as Cycles' Principled glass
    /// does with its Specular Tint (the reflectance rising to white at
    /// grazing angles; transmission takes the rest).
    Dielectric { eta: f32, tint: Vec3, specular: Vec3 },
    /// Rough dielectric interface (Walter, Marschner, Li and Torrance,
    /// "Microfacet Models for Refraction through Rough Surfaces", 2007):
    /// GGX reflection and refraction with the exact Fresnel of `eta` (as
    /// [`Bsdf::Dielectric`]: inside over outside, `tint` on transmitted
    /// light, `specular` on the reflectance, radiance compressed by `1 /
    /// eta'^2`), single scattering; `alpha` clamped as the conductor's.
    RoughDielectric { eta: f32, tint: Vec3, specular: Vec3, alpha: f32 },
    /// glTF's metallic-roughness surface as Cycles' Principled BSDF renders
    /// it (its layers beyond glTF's core model in [`Layers`]), one-sided
    /// like the conductor:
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
/// taking from the layers below what it reflects towards the viewer),
/// and over the coat a sheen (KHR_materials_sheen: Cycles' microfibre
/// sheen of colour `sheen`, Sheen Weight x Sheen Tint, and roughness
/// `sheen_roughness`, taking `max(sheen x its albedo)` from everything
/// below, as Cycles does). The coat has its own normal `coat_normal`
/// (unit, in the surface's frame; `z` where the coat has no normal map of
/// its own), and the sheen the normal between the two, by the coat's
/// weight, as Cycles' Principled BSDF has them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layers {
    pub specular: f32,
    pub tint: Vec3,
    pub coat: f32,
    pub coat_alpha: f32,
    pub sheen: Vec3,
    pub sheen_roughness: f32,
    pub coat_normal: Vec3,
}

impl Layers {
    /// glTF's core model: the full specular layer, white, no coat, no sheen.
    pub const NONE: Layers = Layers {
        specular: 1.0,
        tint: Vec3::ONE,
        coat: 0.0,
        coat_alpha: 0.0,
        sheen: Vec3::ZERO,
        sheen_roughness: 0.0,
        coat_normal: Vec3::Z,
    };
}

/// The IOR of the clear coat (Blender's default).
pub const COAT_ETA: f32 = 1.5;

/// The diffuse base's share of a principled surface's samples above which
/// a constant sky is sampled cosine-weighted, not from the BSDF (see
/// [`BsdfAt::sky_from_bsdf`]).
pub const SKY_COSINE_SHARE: f32 = 0.9;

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
            Bsdf::RoughDielectric { eta, tint, specular, alpha } => {
                rough_dielectric_eval(eta, tint, specular, alpha, wo, wi)
            }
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
            Bsdf::Dielectric { eta, tint, specular } => dielectric_sample(eta, tint, specular, wo, u_lobe),
            Bsdf::RoughDielectric { eta, tint, specular, alpha } => {
                rough_dielectric_sample(eta, tint, specular, alpha, wo, u, u_lobe)
            }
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

    /// The IOR a refraction through this surface crosses (of the `z < 0`
    /// side over the `z > 0` side, clamped as sampling clamps it), for the
    /// kinds that refract.
    #[inline]
    pub fn refraction_eta(&self) -> Option<f32> {
        match *self {
            Bsdf::Dielectric { eta, .. } | Bsdf::RoughDielectric { eta, .. } => Some(eta.clamp(1.0 / MAX_ETA, MAX_ETA)),
            _ => None,
        }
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
///
/// The frame's normal is the one of the glossy lobes, which Cycles turns
/// towards the viewer until the mirror direction clears the surface
/// ("valid specular reflection"); its diffuse lobes keep the normal map's
/// own normal, `diffuse` here (`z` where the two are one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bump {
    pub smooth: Vec3,
    pub diffuse: Vec3,
}

impl Bump {
    /// A normal map's correction where the glossy and the diffuse lobes
    /// share the frame's normal.
    pub fn new(smooth: Vec3) -> Bump {
        Bump { smooth, diffuse: Vec3::Z }
    }

    /// Whether light from `wi` counts for the lobes of the frame's normal,
    /// and the diffuse shadowing there.
    #[inline]
    pub(super) fn at(&self, wi: Vec3) -> (bool, f32) {
        Self::term(self.smooth.dot(wi), self.smooth.z, wi.z)
    }

    /// The diffuse lobes' cosine to their own normal at `wi` (what their
    /// density follows; 0 below it), and the shadowing there (0 where no
    /// light comes).
    #[inline]
    pub(super) fn diffuse_at(&self, wi: Vec3) -> (f32, f32) {
        if self.diffuse == Vec3::Z {
            if !(wi.z > 0.0) {
                return (0.0, 0.0);
            }
            let (valid, shadowing) = self.at(wi);
            return (wi.z, if valid { shadowing } else { 0.0 });
        }
        let cos = self.diffuse.dot(wi);
        if !(cos > 0.0) {
            return (0.0, 0.0);
        }
        let (valid, shadowing) = Self::term(self.smooth.dot(wi), self.smooth.dot(self.diffuse), cos);
        (cos, if valid { shadowing } else { 0.0 })
    }

    /// Cycles' term from the cosines of the smooth normal to `wi` and to the
    /// lobe's normal, and of the lobe's normal to `wi`.
    #[inline]
    fn term(cos_si: f32, cos_sn: f32, cos_ni: f32) -> (bool, f32) {
        if cos_si * cos_sn * cos_ni < 0.0 {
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
                Some(p) if wi.z > 0.0 => p.value(self.wo, wi, Lit::at(wi, None)),
                _ => self.bsdf.eval(self.wo, wi),
            };
        };
        self.eval_bumped(bump, wi)
    }

    #[inline(never)]
    fn eval_bumped(&self, bump: &Bump, wi: Vec3) -> (Vec3, f32) {
        match (&self.principled, self.bsdf) {
            (Some(p), _) if wi.z > 0.0 || bump.diffuse != Vec3::Z => p.value(self.wo, wi, Lit::at(wi, Some(bump))),
            (_, Bsdf::Diffuse { albedo }) if self.wo.z > 0.0 => {
                let (cos, shadowing) = bump.diffuse_at(wi);
                let pdf = cos * FRAC_1_PI;
                (albedo * pdf * shadowing, pdf)
            }
            _ => {
                let (fcos, pdf) = self.bsdf.eval(self.wo, wi);
                (if bump.at(wi).0 { fcos } else { Vec3::ZERO }, pdf)
            }
        }
    }

    /// [`Bsdf::sample`], with the bump correction: the same directions and
    /// densities (a diffuse lobe's about its own normal), the weights
    /// corrected (`None` where no light would come).
    #[inline(always)]
    pub fn sample(&self, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
        if let Some(p) = &self.principled {
            return p.sample(self.wo, u, u_lobe, self.bump.as_ref());
        }
        match (&self.bump, self.bsdf) {
            (Some(bump), Bsdf::Diffuse { .. }) if bump.diffuse != Vec3::Z && self.wo.z > 0.0 => {
                let wi = Frame::from_normal(bump.diffuse).to_world(sample_cosine_hemisphere(u));
                let (fcos, pdf) = self.eval_bumped(bump, wi);
                (pdf > 0.0 && fcos != Vec3::ZERO).then(|| BsdfSample { wi, weight: fcos / pdf, pdf, delta: false })
            }
            (Some(bump), _) => match self.bsdf.sample(self.wo, u, u_lobe)? {
                s if s.delta => Some(s),
                s => self.rebump(bump, s),
            },
            (None, _) => self.bsdf.sample(self.wo, u, u_lobe),
        }
    }

    /// Whether a constant sky's light samples are drawn from this BSDF
    /// ([`BsdfAt::sample_split`]) rather than cosine-weighted about the
    /// shading normal: the cosine serves a surface that is all but diffuse
    /// better (it weighs the diffuse base exactly), the BSDF every other.
    /// Measured on the principled assets under a constant sky: where over
    /// [`SKY_COSINE_SHARE`] of the mixture's samples go to the diffuse base,
    /// the cosine.
    #[inline(always)]
    pub fn sky_from_bsdf(&self) -> bool {
        self.principled.as_ref().is_none_or(|p| p.diffuse_share() <= SKY_COSINE_SHARE)
    }

    /// [`BsdfAt::sample`] with the principled surface's lobe picked by
    /// `u.x` itself (`PrincipledAt::sample_split`), for a light sample of a
    /// constant sky; the other kinds (not glass) as they are.
    #[inline(always)]
    pub fn sample_split(&self, u: Vec2) -> Option<BsdfSample> {
        match &self.principled {
            Some(p) => p.sample_split(self.wo, u, self.bump.as_ref()),
            None => self.sample(u, 0.5),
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
