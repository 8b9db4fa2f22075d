//! Alpha: surfaces that are only partly there (glTF `MASK` and `BLEND`, as
//! Blender's importer feeds them to the Principled BSDF's alpha and Cycles
//! renders it). A surface's coverage is its alpha factor x its base colour
//! texture's alpha x its vertex colour's alpha. A masked surface is there
//! where its coverage reaches the cutoff; a blended one is there with
//! probability its coverage for a path (stochastic transparency) and lets
//! 1 - coverage of a shadow ray's light through (Cycles' transparent
//! shadows). A path passes a surface that is not there without a bounce,
//! up to `max_transparent_bounces` surfaces; a shadow ray that meets more
//! counts as blocked, as in Cycles.
//!
//! Nothing here runs for a scene without alpha materials
//! (`KIntegrator::alpha_surfaces` is 0), so such scenes keep their bits.

use super::bvh::{intersect_closest_with, Hit, RayTests, ShadowQuery};
use super::geometry::{offset_ray_origin, vertex_color};
use super::texture::{eval_texture, TexCoords};
use crate::layout::{material_flags, KMaterial, KernelGlobals, NONE};
use crate::sobol::mix32;
use glam::{Vec3A, Vec4};

/// Whether `mat` is masked or blended.
#[inline(always)]
pub fn has_alpha(mat: &KMaterial) -> bool {
    mat.flags & (material_flags::ALPHA_MASK | material_flags::ALPHA_BLEND) != 0
}

/// The coverage of `mat` at a point with texture coordinates `tc` and
/// vertex colour `color`: alpha factor x texture alpha x vertex alpha.
#[inline]
pub fn coverage(kg: &KernelGlobals<'_>, mat: &KMaterial, tc: &TexCoords, color: Vec4) -> f32 {
    let mut a = mat.base_color[3] * color.w;
    if mat.base_color_texture != NONE {
        a *= eval_texture(kg, mat.base_color_texture, tc).w;
    }
    a
}

/// How much of the surface of alpha material `mat` is there for a ray,
/// given its coverage: 1 or 0 for a mask, the coverage for a blend.
#[inline]
pub fn presence(mat: &KMaterial, coverage: f32) -> f32 {
    if mat.flags & material_flags::ALPHA_MASK != 0 {
        if coverage >= mat.alpha_cutoff {
            1.0
        } else {
            0.0
        }
    } else {
        coverage.clamp(0.0, 1.0)
    }
}

/// Whether a path meets the surface of alpha material `mat` (rather than
/// passing it), with `r` uniform in [0, 1).
#[inline]
pub fn meets(mat: &KMaterial, coverage: f32, r: f32) -> bool {
    r < presence(mat, coverage)
}

/// A uniform number in [0, 1) from a sample's number `u` and a count: `u`
/// itself for count 0, a hash of the two otherwise (each count its own
/// decision).
#[inline]
pub fn decision(u: f32, count: u32) -> f32 {
    if count == 0 {
        return u;
    }
    let h = mix32(u.to_bits() ^ mix32(count.wrapping_mul(0x9e37_79b9)));
    (h >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// The fraction of a shadow ray's light that gets through, given that the
/// ray hits something (the any-hit query said blocked): the surfaces along
/// it are found in order, an opaque one stops all light, a masked one all
/// or none, a blended one lets 1 - coverage through. More than
/// `max_transparent_bounces` surfaces block the ray.
#[inline(never)]
pub(crate) fn shadow_transmission(test: impl RayTests, kg: &KernelGlobals<'_>, q: &ShadowQuery) -> f32 {
    if kg.integrator[0].alpha_surfaces == 0 {
        return 0.0;
    }
    let (mut o, mut tmax) = (q.origin, q.tmax);
    let mut light = 1.0f32;
    for _ in 0..=kg.integrator[0].max_transparent_bounces {
        let Some(hit) = intersect_closest_with(test, kg, o, q.dir, tmax) else {
            return light;
        };
        let pass = pass_fraction(kg, &hit);
        light *= pass;
        if light <= 0.0 {
            return 0.0;
        }
        let ng = Vec3A::from_array(
            kg.triangle_blocks[hit.prim as usize / crate::layout::BLOCK_LANES]
                .normal(hit.prim as usize % crate::layout::BLOCK_LANES),
        );
        let side = if ng.dot(q.dir) > 0.0 { ng } else { -ng };
        let p = o + hit.t * q.dir;
        let next = offset_ray_origin(p, side.normalize_or_zero());
        tmax -= (next - o).dot(q.dir);
        o = next;
        if tmax.is_nan() || tmax <= 0.0 {
            return light;
        }
    }
    0.0
}

/// The fraction of light that passes the surface at `hit`: 0 for an
/// opaque material.
#[inline]
fn pass_fraction(kg: &KernelGlobals<'_>, hit: &Hit) -> f32 {
    let tv = &kg.tri_verts[hit.prim as usize];
    let mat = &kg.materials[tv.material as usize];
    if !has_alpha(mat) {
        return 0.0;
    }
    let tc = TexCoords::at(kg, tv, hit.u, hit.v);
    1.0 - presence(mat, coverage(kg, mat, &tc, vertex_color(kg, tv, hit.u, hit.v)))
}
