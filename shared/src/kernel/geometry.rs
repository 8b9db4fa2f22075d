//! Hit points: position, normals, texture coordinates, and robust ray spawning.

use super::bvh::Hit;
use super::texture::TexCoords;
use crate::layout::{KTriVerts, KernelGlobals, BLOCK_LANES};
use glam::{Vec3A, Vec4};

/// What the integrator needs to know about a surface hit.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    pub p: Vec3A,
    /// Unit geometric normal on the front (counter-clockwise) side.
    pub ng: Vec3A,
    /// Unit interpolated shading normal, on the same side as `ng`.
    pub ns: Vec3A,
    /// Texture coordinates of both sets.
    pub tc: TexCoords,
    /// The interpolated vertex colour (RGBA; white without `colors`).
    pub color: Vec4,
    pub material: u32,
    /// Whether the ray arrived on the front side.
    pub front: bool,
    /// Triangle area, for light pdfs.
    pub area: f32,
}

/// The hit point v0 + u e1 + v e2, the triangle's normal e1 x e2 as the
/// arena stores it (unnormalised) and the vertex normals interpolated
/// (unnormalised) with weights 1 - u - v, u and v. `hit.prim` must come from
/// traversal of the same KernelGlobals (validated indices).
#[inline(always)]
pub fn hit_geometry(kg: &KernelGlobals<'_>, hit: &Hit) -> (Vec3A, Vec3A, Vec3A) {
    let prim = hit.prim as usize;
    let block = &kg.triangle_blocks[prim / BLOCK_LANES];
    let lane = prim % BLOCK_LANES;
    let tri = block.lane(lane);
    let tv = &kg.tri_verts[prim];
    let v0 = Vec3A::from_vec4(Vec4::from_array(tri.v0));
    let e1 = Vec3A::from_vec4(Vec4::from_array(tri.e1));
    let e2 = Vec3A::from_vec4(Vec4::from_array(tri.e2));
    let (u, v) = (hit.u, hit.v);
    let w = 1.0 - u - v;
    let n = |i: usize| Vec3A::from_array(kg.normals[tv.v[i] as usize]);
    (v0 + u * e1 + v * e2, Vec3A::from_array(block.normal(lane)), w * n(0) + u * n(1) + v * n(2))
}

/// Fill in the surface at `hit` for a ray with direction `d`. `hit.prim` must
/// come from traversal of the same KernelGlobals (validated indices).
#[inline(always)]
pub fn surface_point(kg: &KernelGlobals<'_>, hit: &Hit, d: Vec3A) -> SurfacePoint {
    let tv = &kg.tri_verts[hit.prim as usize];
    let (u, v) = (hit.u, hit.v);
    let (p, cross, ns) = hit_geometry(kg, hit);
    let len = cross.length();
    let ng = if len > 0.0 { cross / len } else { Vec3A::Z };
    let mut ns = ns.normalize_or_zero();
    if ns == Vec3A::ZERO {
        ns = ng;
    } else if ns.dot(ng) < 0.0 {
        ns = -ns;
    }
    let tc = TexCoords::at(kg, tv, u, v);
    let color = vertex_color(kg, tv, u, v);
    SurfacePoint { p, ng, ns, tc, color, material: tv.material, front: ng.dot(d) < 0.0, area: 0.5 * len }
}

/// The vertex colour of triangle `tv` interpolated with weights
/// `1 - u - v`, `u`, `v`; white where the scene has no vertex colours.
#[inline(always)]
pub fn vertex_color(kg: &KernelGlobals<'_>, tv: &KTriVerts, u: f32, v: f32) -> Vec4 {
    match (kg.colors.get(tv.v[0] as usize), kg.colors.get(tv.v[1] as usize), kg.colors.get(tv.v[2] as usize)) {
        (Some(a), Some(b), Some(c)) => {
            (1.0 - u - v) * Vec4::from_array(*a) + u * Vec4::from_array(*b) + v * Vec4::from_array(*c)
        }
        _ => Vec4::ONE,
    }
}

/// Move a ray origin off the surface along `n` (the side the new ray leaves
/// on), by a few ulps far from the origin and a fixed distance near it.
/// After Wächter and Binder, "A Fast and Robust Method for Avoiding
/// Self-Intersection", Ray Tracing Gems (2019), chapter 6. `n` is a unit
/// normal (components in [-1, 1], or NaN); on x86_64 the three axes go in
/// one SSE2 vector, with the values of the per-axis definition
/// (`offset_ray_origin_scalar`, which a test compares bit for bit).
#[inline]
pub fn offset_ray_origin(p: Vec3A, n: Vec3A) -> Vec3A {
    #[cfg(target_arch = "x86_64")]
    {
        use core::arch::x86_64::*;
        // SAFETY: SSE2 is part of the x86_64 baseline, so every x86_64 CPU
        // runs these instructions; none of them reads or writes memory.
        unsafe {
            let (p, n) = (__m128::from(p), __m128::from(n));
            let near = _mm_add_ps(p, _mm_mul_ps(_mm_set1_ps(FLOAT_SCALE), n));
            // `as i32` truncates toward zero, as `cvttps2dq` does for values
            // in range (these are within +-256); NaN converts to 0.
            let scaled = _mm_mul_ps(_mm_set1_ps(INT_SCALE), n);
            let of = _mm_cvttps_epi32(_mm_and_ps(scaled, _mm_cmpord_ps(scaled, scaled)));
            // Negated where p < 0: (of ^ m) - m with m all ones there.
            let m = _mm_castps_si128(_mm_cmplt_ps(p, _mm_setzero_ps()));
            let of = _mm_sub_epi32(_mm_xor_si128(of, m), m);
            let far = _mm_castsi128_ps(_mm_add_epi32(_mm_castps_si128(p), of));
            let is_near = _mm_cmplt_ps(_mm_andnot_ps(_mm_set1_ps(-0.0), p), _mm_set1_ps(ORIGIN));
            Vec3A::from(_mm_or_ps(_mm_and_ps(is_near, near), _mm_andnot_ps(is_near, far)))
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    offset_ray_origin_scalar(p, n)
}

pub(crate) const ORIGIN: f32 = 1.0 / 32.0;
pub(crate) const FLOAT_SCALE: f32 = 1.0 / 65536.0;
pub(crate) const INT_SCALE: f32 = 256.0;

/// [`offset_ray_origin`] one axis at a time: the definition.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline]
fn offset_ray_origin_scalar(p: Vec3A, n: Vec3A) -> Vec3A {
    Vec3A::new(nudge(p.x, n.x), nudge(p.y, n.y), nudge(p.z, n.z))
}

/// One axis of [`offset_ray_origin`]. Both candidates are computed and one
/// selected: which applies changes from ray to ray, and a branch on it
/// would be mispredicted often.
#[inline(always)]
pub(crate) fn nudge(p: f32, n: f32) -> f32 {
    let near = p + FLOAT_SCALE * n;
    let of = (INT_SCALE * n) as i32;
    let of = if p < 0.0 { -of } else { of };
    let far = f32::from_bits((p.to_bits() as i32).wrapping_add(of) as u32);
    if p.abs() < ORIGIN {
        near
    } else {
        far
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::XorShift64;

    /// The vector form against the definition, bit for bit: random points
    /// at every scale and sign, unit normals, and the special values.
    #[test]
    fn offset_matches_its_definition() {
        let mut rng = XorShift64(99);
        let special = [0.0, -0.0, ORIGIN, -ORIGIN, 1.0, -1.0, f32::MIN_POSITIVE, 1e-30, f32::NAN, -f32::NAN];
        let mut checked = 0;
        for i in 0..100_000 {
            let mut coord = || {
                let scale = 2f32.powi((rng.next_f32() * 40.0) as i32 - 20);
                (rng.next_f32() * 2.0 - 1.0) * scale
            };
            let mut p = Vec3A::new(coord(), coord(), coord());
            let mut n =
                Vec3A::new(rng.next_f32() - 0.5, rng.next_f32() - 0.5, rng.next_f32() - 0.5).normalize_or(Vec3A::Y);
            if i % 10 == 0 {
                p.x = special[i / 10 % special.len()];
                n.y = special[i / 100 % special.len()].clamp(-1.0, 1.0);
                n.z = if i % 20 == 0 { f32::NAN } else { -0.0 };
            }
            let (got, want) = (offset_ray_origin(p, n), offset_ray_origin_scalar(p, n));
            let bits = |v: Vec3A| v.to_array().map(f32::to_bits);
            assert_eq!(bits(got), bits(want), "p {p} n {n}");
            checked += (got != p) as u32;
        }
        assert!(checked > 99_000, "{checked} origins moved");
    }
}
