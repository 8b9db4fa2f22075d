//! The ray-triangle test that defines every hit: Möller-Trumbore in the
//! form with the plane stored, in the arena's two arithmetics (separate
//! multiplications and additions, or fused multiply-adds), and the block
//! tests that apply it to the lanes of a [`KTriangleBlock`] one at a time.
//!
//! This is the reference: the vector block tests (`sse2`, `avx2`) do the
//! same operations per lane in the same order, so they find the same
//! values and the same hits. It must stay branch-free per triangle and must
//! not reorder an operation, or the vector forms stop agreeing with it. Its
//! own tests check it on a known triangle; `tests.rs` checks every block
//! test against it.

use crate::fused::mul_add;
use crate::layout::{KTriangle, KTriangleBlock};
use glam::{Vec3A, Vec4};

/// Möller-Trumbore, two-sided, in the form with the triangle's plane
/// stored (`n` = e1 x e2, as in Embree): with s = v0 - o and r = d x s,
/// the determinant is d . n, the barycentrics (e2 . r) / -(d . n) and
/// (e1 . r) / (d . n), the distance (s . n) / (d . n): five dot products and
/// one cross product per ray and triangle (Möller and Trumbore's form takes
/// two cross products). Hits have t in (0, tmax).
///
/// Every quantity is computed and the tests combined without branches
/// (whether a ray passes a triangle's edges changes from test to test and
/// would defeat the branch predictor). The sign tests are on the bits, as
/// the vector forms do them with integer compares (off the multiply
/// pipes): u and v need a clear sign bit (-0 fails), t a positive one
/// (+0 fails); u <= 1 follows from v >= 0 and u + v <= 1, and a NaN
/// anywhere fails u + v <= 1 or t < tmax. A zero determinant (the ray in
/// the plane's direction, or a triangle without area) needs no test of its
/// own: 1 / det is then infinite, so u and v are each infinite or NaN, and
/// no such pair has clear sign bits and a sum of at most 1. With `fused` the cross and dot
/// products are fused multiply-adds ([`fused_cross`], [`fused_dot`]);
/// otherwise one rounding per product and per sum ([`cross`], [`dot`]).
#[inline(always)]
pub(super) fn intersect_triangle(
    tri: &KTriangle,
    n: [f32; 3],
    o: Vec3A,
    d: Vec3A,
    tmax: f32,
    fused: bool,
) -> Option<(f32, f32, f32)> {
    let v0 = Vec3A::from_vec4(Vec4::from_array(tri.v0));
    let e1 = Vec3A::from_vec4(Vec4::from_array(tri.e1));
    let e2 = Vec3A::from_vec4(Vec4::from_array(tri.e2));
    let n = Vec3A::from_array(n);
    let cross = if fused { fused_cross } else { cross };
    let dot = if fused { fused_dot } else { dot };
    let s = v0 - o;
    let det = dot(d, n);
    let r = cross(d, s);
    let inv = 1.0 / det;
    let u = dot(e2, r) * -inv;
    let v = dot(e1, r) * inv;
    let t = dot(s, n) * inv;
    let signs_ok = ((u.to_bits() | v.to_bits()) as i32) >= 0;
    let t_ok = ((t.to_bits() as i32) > 0) & (t < tmax);
    (signs_ok & (u + v <= 1.0) & t_ok).then_some((t, u, v))
}

/// a x b with one rounding per product and per difference:
/// x = a.y b.z - a.z b.y, and so on.
#[inline(always)]
fn cross(a: Vec3A, b: Vec3A) -> Vec3A {
    Vec3A::new(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x)
}

/// a . b as (x x' + y y') + z z'.
#[inline(always)]
fn dot(a: Vec3A, b: Vec3A) -> f32 {
    (a.x * b.x + a.y * b.y) + a.z * b.z
}

/// a x b with each component one multiplication and one fused
/// multiply-subtract: x = a.y b.z - (a.z b.y), and so on.
#[inline(always)]
fn fused_cross(a: Vec3A, b: Vec3A) -> Vec3A {
    Vec3A::new(mul_add(a.y, b.z, -(a.z * b.y)), mul_add(a.z, b.x, -(a.x * b.z)), mul_add(a.x, b.y, -(a.y * b.x)))
}

/// a . b as z z' + (y y' + x x'), one multiplication and two fused
/// multiply-adds.
#[inline(always)]
fn fused_dot(a: Vec3A, b: Vec3A) -> f32 {
    mul_add(a.z, b.z, mul_add(a.y, b.y, a.x * b.x))
}

/// The block tests one lane at a time, in order ([`intersect_triangle`]):
/// the baseline off x86_64, and for fused tests. Without `ANY`,
/// [`RayTests::closest_in_block`](super::RayTests::closest_in_block): the
/// nearest hit, `tmax` shrinking at each; with `ANY`, the first hit, for
/// [`RayTests::any_in_block`](super::RayTests::any_in_block).
#[inline(always)]
pub(super) fn in_block_lanes<const ANY: bool>(
    block: &KTriangleBlock,
    o: Vec3A,
    d: Vec3A,
    mut lanes: u32,
    mut tmax: f32,
    fused: bool,
) -> Option<(u32, f32, f32, f32)> {
    let mut best = None;
    while lanes != 0 {
        let lane = lanes.trailing_zeros();
        lanes &= lanes - 1;
        let l = lane as usize;
        if let Some((t, u, v)) = intersect_triangle(&block.lane(l), block.normal(l), o, d, tmax, fused) {
            if ANY {
                return Some((lane, t, u, v));
            }
            tmax = t;
            best = Some((lane, t, u, v));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The triangle test's distances and barycentrics on a known triangle,
    /// from both sides, and its misses, in both arithmetics.
    #[test]
    fn triangle_test_finds_distance_and_barycentrics() {
        for fused in [false, true] {
            check_known_triangle(|tri, o, d, tmax| intersect_triangle(tri, tri.normal(), o, d, tmax, fused));
        }
    }

    fn check_known_triangle(intersect_triangle: impl Fn(&KTriangle, Vec3A, Vec3A, f32) -> Option<(f32, f32, f32)>) {
        let tri = KTriangle { v0: [1.0, 2.0, 3.0, 0.0], e1: [2.0, 0.0, 0.0, 0.0], e2: [0.0, 4.0, 0.0, 0.0] };
        let at = |u: f32, v: f32| Vec3A::new(1.0 + 2.0 * u, 2.0 + 4.0 * v, 3.0);
        for (u, v) in [(0.25, 0.5), (0.1, 0.1), (0.7, 0.2)] {
            for (side, dir) in [(-2.0, Vec3A::Z), (5.0, -Vec3A::Z)] {
                let o = at(u, v) + Vec3A::new(0.0, 0.0, side);
                let (t, hu, hv) = intersect_triangle(&tri, o, dir, f32::INFINITY).expect("hit");
                assert!(
                    (t - side.abs()).abs() < 1e-6 && (hu - u).abs() < 1e-6 && (hv - v).abs() < 1e-6,
                    "{t} {hu} {hv}"
                );
                assert!(intersect_triangle(&tri, o, dir, side.abs() * 0.99).is_none());
                assert!(intersect_triangle(&tri, o, -dir, f32::INFINITY).is_none());
            }
        }
        for (u, v) in [(-0.1, 0.5), (0.5, -0.1), (0.6, 0.5)] {
            assert!(intersect_triangle(&tri, at(u, v) - Vec3A::Z, Vec3A::Z, f32::INFINITY).is_none(), "{u} {v}");
        }
    }
}
