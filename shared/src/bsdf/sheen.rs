//! The sheen, the principled surface's top layer, as Cycles' Principled
//! BSDF renders it: a volume of fibres over the surface, fitted by a
//! linearly transformed cosine (see [`crate::sheen_ltc`]). Seen from `wo`,
//! the lobe is the cosine lobe under the transform `M^-1 = [[a, 0, b],
//! [0, a, 0], [0, 0, 1]]` in the frame whose `x` axis is `wo`'s direction
//! across the surface; it integrates to 1, so it is its own sampling
//! density, and the layer's `f cos` is its colour x albedo x the lobe.

// `!(x > 0.0)` is used on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::sampling::sample_concentric_disk;
use crate::sheen_ltc;
use core::f32::consts::FRAC_1_PI;
use glam::{Vec2, Vec3};

/// The sheen layer at one `wo` (above the surface).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct SheenAt {
    a: f32,
    b: f32,
    /// `wo`'s direction across the surface (unit): the frame's `x` axis.
    tx: f32,
    ty: f32,
    /// The colour times the albedo towards `wo`: what the layer reflects.
    pub(super) albedo: Vec3,
}

/// The sheen of colour `color` (Cycles' Sheen Weight x Sheen Tint) and
/// roughness `roughness` (clamped to [1e-3, 1]) seen from `wo`; None where
/// it reflects nothing (black, or an angle and roughness the fit leaves
/// empty, as Cycles skips them).
#[inline]
pub(super) fn sheen_at(color: Vec3, roughness: f32, wo: Vec3) -> Option<SheenAt> {
    let color = color.max(Vec3::ZERO);
    if !(color.max_element() > 0.0 && wo.z > 0.0) {
        return None;
    }
    let r = if roughness > 1e-3 { roughness.min(1.0) } else { 1e-3 };
    let (a, b, albedo) = sheen_ltc::lookup(wo.z, r);
    if !(a.abs() >= 1e-5 && albedo >= 1e-5) {
        return None;
    }
    let across = Vec2::new(wo.x, wo.y);
    let len = across.length();
    let (tx, ty) = if len > 1e-7 { (across.x / len, across.y / len) } else { (1.0, 0.0) };
    Some(SheenAt { a, b, tx, ty, albedo: color * albedo })
}

/// What a sheen of colour `color` and roughness `roughness` takes from
/// the layers below towards a viewer at `mu_o` (`|cos|` to the surface's
/// normal): `max(colour x albedo)`, in [0, 1], as Cycles layers it.
#[inline(never)]
pub fn sheen_share(color: Vec3, roughness: f32, mu_o: f32) -> f32 {
    let mu = mu_o.clamp(0.0, 1.0);
    let wo = Vec3::new((1.0 - mu * mu).sqrt(), 0.0, mu);
    sheen_at(color, roughness, wo).map_or(0.0, |s| s.albedo.max_element().clamp(0.0, 1.0))
}

impl SheenAt {
    /// The lobe at `wi`, cosine included: its solid-angle density.
    #[inline]
    pub(super) fn density(&self, wi: Vec3) -> f32 {
        if !(wi.z > 0.0) {
            return 0.0;
        }
        let x = wi.x * self.tx + wi.y * self.ty;
        let y = wi.y * self.tx - wi.x * self.ty;
        let (a, b, z) = (self.a, self.b, wi.z);
        let len2 = (a * x + b * z) * (a * x + b * z) + (a * y) * (a * y) + z * z;
        let s = a / len2;
        FRAC_1_PI * z * s * s
    }

    /// A direction with [`SheenAt::density`]: a cosine-distributed one,
    /// transformed by `M`.
    #[inline]
    pub(super) fn sample(&self, u: Vec2) -> Vec3 {
        let d = sample_concentric_disk(u);
        let z = (1.0 - d.length_squared()).max(0.0).sqrt();
        let (x, y, z) = (d.x - z * self.b, d.y, z * self.a);
        Vec3::new(x * self.tx - y * self.ty, x * self.ty + y * self.tx, z).normalize_or_zero()
    }
}
