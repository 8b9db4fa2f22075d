//! Closest-hit and any-hit traversal of the obvhs CWBVH stored in the arena.
//!
//! The nodes are obvhs' compressed wide BVH8 nodes (Ylitie et al., "Efficient
//! Incoherent Ray Traversal on GPUs Through Compressed Wide BVHs", HPG 2017),
//! read in place. The traversal loop and the node test are Phitrace's own,
//! written for one ray on a CPU core:
//!
//! - the node test widens the quantised child planes to floats (SSE2
//!   integer unpacks, one `cvtdq2ps` per four children; with AVX2 one
//!   `vpmovzxbd` and one conversion per eight), takes the nearer and
//!   farther of each axis' two plane distances (a minimum and a maximum,
//!   no branch on the ray's octant), and turns the hit mask into
//!   traversal bits (one step per child hit with SSE2, a variable shift
//!   per lane and an OR across lanes with AVX2);
//! - the traversal keeps node groups and leaf triangles as in the paper's
//!   stack-based loop, with the leaf test passed in as a closure, so that
//!   shadow rays stop at their first hit. The loop is a resumable `Walk`,
//!   so that two independent rays can be walked in turns (`trace_pair`).
//!
//! Triangles are stored in BVH primitive order, so a leaf's primitive id is
//! the triangle index, eight to a [`KTriangleBlock`]. The triangles a node's
//! hit leaves hold (up to 24 from the node's first one) are tested a block
//! at a time: all eight lanes in one go (one AVX2 vector, or two SSE2
//! vectors for the baseline), the hit bits masked by the leaves' and the
//! nearest picked by a minimum across lanes (no branch per triangle, the
//! branch predictor's worst case in the kernel). Arena validation bounds the tree
//! depth by [`MAX_BVH_DEPTH`], the size of the traversal stack.
//!
//! A scene so small that its tree culls nothing (the host decides when it
//! builds the arena, by a surface area heuristic, and records it there) is
//! not walked: every ray tests all its blocks (`scan_closest`, `scan_any`).
//!
//! The triangle test's cross and dot products are fused multiply-adds or
//! separate operations as the arena says (`fused_triangle_test`); the
//! baseline, which has no fused instruction, tests a fused arena's blocks
//! lane by lane through the exact emulation of [`crate::fused`].

use crate::arena::MAX_BVH_DEPTH;
use crate::fused::mul_add;
use crate::layout::{CwBvhNode, KTriangle, KTriangleBlock, KernelGlobals, BLOCK_LANES};
use core::mem::MaybeUninit;
use glam::{Vec3A, Vec4};

/// A ray-triangle intersection: distance and barycentrics of v1 and v2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub prim: u32,
    pub u: f32,
    pub v: f32,
}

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
fn intersect_triangle(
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

/// `1 / x`, kept finite for zero and tiny components (as obvhs does), so
/// that the slab test never multiplies infinity by zero.
#[inline(always)]
fn safe_inverse(x: f32) -> f32 {
    if x.abs() <= f32::EPSILON {
        x.signum() / f32::EPSILON
    } else {
        1.0 / x
    }
}

/// What the node test needs of a ray, computed once per ray.
#[derive(Clone, Copy, Debug)]
pub(crate) struct NodeRay {
    origin: Vec3A,
    inv_dir: Vec3A,
    /// The ray octant, inverted, in every byte (obvhs' `oct_inv4`): child
    /// slots are stored so that `slot ^ oct` visits children near to far.
    oct_inv4: u32,
}

impl NodeRay {
    #[inline(always)]
    fn new(origin: Vec3A, dir: Vec3A) -> NodeRay {
        let neg = [dir.x < 0.0, dir.y < 0.0, dir.z < 0.0];
        let oct_inv4 = (if neg[0] { 0 } else { 0x0404_0404 })
            | (if neg[1] { 0 } else { 0x0202_0202 })
            | (if neg[2] { 0 } else { 0x0101_0101 });
        NodeRay { origin, inv_dir: Vec3A::new(safe_inverse(dir.x), safe_inverse(dir.y), safe_inverse(dir.z)), oct_inv4 }
    }
}

/// Per axis: `t = q * scale + offset` maps a quantised plane `q` of the node
/// to the ray distance at which the ray crosses it.
#[inline(always)]
fn node_axes(node: &CwBvhNode, ray: &NodeRay) -> ([f32; 3], [f32; 3]) {
    let extent = |e: u8| f32::from_bits(u32::from(e) << 23);
    let p = Vec3A::from(node.p);
    let scale = Vec3A::new(extent(node.e[0]), extent(node.e[1]), extent(node.e[2])) * ray.inv_dir;
    let offset = (p - ray.origin) * ray.inv_dir;
    (scale.to_array(), offset.to_array())
}

/// The quantised min and max planes of each axis, eight bytes each (child
/// slot `i` in byte `i`). Which of the two a ray meets first is found per
/// child by a minimum and a maximum of the two distances (the slab test),
/// not from the ray's octant: rays of different octants follow one another
/// too often for a branch, and a direction component of -0 has a negative
/// inverse but no sign for an octant test to see.
#[inline(always)]
fn planes(node: &CwBvhNode) -> [(u64, u64); 3] {
    let pair = |lo: &[u8; 8], hi: &[u8; 8]| (u64::from_le_bytes(*lo), u64::from_le_bytes(*hi));
    [
        pair(&node.child_min_x, &node.child_max_x),
        pair(&node.child_min_y, &node.child_max_y),
        pair(&node.child_min_z, &node.child_max_z),
    ]
}

/// Bit `i` set when the ray meets child slot `i`'s box within `[0, tmax]`.
/// Empty slots may report a hit; their traversal bits are zero.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn child_hit_slots(node: &CwBvhNode, ray: &NodeRay, tmax: f32) -> u32 {
    use core::arch::x86_64::*;
    let (scale, offset) = node_axes(node, ray);
    let planes = planes(node);
    // SAFETY: SSE2 is part of the x86_64 baseline, so every x86_64 CPU runs
    // these instructions; none of them reads or writes memory.
    unsafe {
        // Eight quantised planes, widened to two vectors of four floats.
        let widen = |q: u64| {
            let zero = _mm_setzero_si128();
            let words = _mm_unpacklo_epi8(_mm_cvtsi64_si128(q as i64), zero);
            (_mm_cvtepi32_ps(_mm_unpacklo_epi16(words, zero)), _mm_cvtepi32_ps(_mm_unpackhi_epi16(words, zero)))
        };
        let mut t_near = [_mm_setzero_ps(); 2];
        let mut t_far = [_mm_set1_ps(tmax); 2];
        for axis in 0..3 {
            let s = _mm_set1_ps(scale[axis]);
            let o = _mm_set1_ps(offset[axis]);
            let (lo, hi) = (widen(planes[axis].0), widen(planes[axis].1));
            for half in 0..2 {
                let (q_lo, q_hi) = if half == 0 { (lo.0, hi.0) } else { (lo.1, hi.1) };
                let t_lo = _mm_add_ps(_mm_mul_ps(q_lo, s), o);
                let t_hi = _mm_add_ps(_mm_mul_ps(q_hi, s), o);
                t_near[half] = _mm_max_ps(t_near[half], _mm_min_ps(t_lo, t_hi));
                t_far[half] = _mm_min_ps(t_far[half], _mm_max_ps(t_lo, t_hi));
            }
        }
        let lo = _mm_movemask_ps(_mm_cmple_ps(t_near[0], t_far[0])) as u32;
        let hi = _mm_movemask_ps(_mm_cmple_ps(t_near[1], t_far[1])) as u32;
        lo | (hi << 4)
    }
}

/// The same test one child at a time: the reference for the SIMD version
/// and the path on other targets. Same operations in the same order, so
/// the two agree bit for bit.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline(always)]
fn child_hit_slots_scalar(node: &CwBvhNode, ray: &NodeRay, tmax: f32) -> u32 {
    let (scale, offset) = node_axes(node, ray);
    let planes = planes(node);
    // `maxps`/`minps` semantics: the second operand unless the first is
    // greater (smaller), so NaN and signed zeros go as in the vectors.
    let max = |a: f32, b: f32| if a > b { a } else { b };
    let min = |a: f32, b: f32| if a < b { a } else { b };
    let mut slots = 0;
    for child in 0..8 {
        let mut t_near = 0.0f32;
        let mut t_far = tmax;
        for axis in 0..3 {
            let byte = |q: u64| f32::from(q.to_le_bytes()[child]);
            let t_lo = byte(planes[axis].0) * scale[axis] + offset[axis];
            let t_hi = byte(planes[axis].1) * scale[axis] + offset[axis];
            t_near = max(t_near, min(t_lo, t_hi));
            t_far = min(t_far, max(t_lo, t_hi));
        }
        slots |= u32::from(t_near <= t_far) << child;
    }
    slots
}

#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn child_hit_slots(node: &CwBvhNode, ray: &NodeRay, tmax: f32) -> u32 {
    child_hit_slots_scalar(node, ray, tmax)
}

/// The traversal bits of the children whose slots are in `slots`: for an
/// inner child one bit at `24 + (slot ^ octant)` (its visiting priority), for
/// a leaf its triangles' bits below 24 (obvhs' `child_meta` encoding).
#[inline(always)]
fn hit_mask(node: &CwBvhNode, ray: &NodeRay, mut slots: u32) -> u32 {
    let meta8 = u64::from_le_bytes(node.child_meta);
    // Inner children have meta 001x_xxxx with x in 24..32: bits 3 and 4 both set.
    let is_inner8 = (meta8 & (meta8 << 1)) & 0x1010_1010_1010_1010;
    let inner_mask8 = (is_inner8 >> 4) * 0xff;
    let oct_inv8 = u64::from(ray.oct_inv4) | (u64::from(ray.oct_inv4) << 32);
    let bit_index8 = (meta8 ^ (oct_inv8 & inner_mask8)) & 0x1f1f_1f1f_1f1f_1f1f;
    let child_bits8 = (meta8 >> 5) & 0x0707_0707_0707_0707;
    let mut mask = 0;
    while slots != 0 {
        let shift = 8 * slots.trailing_zeros();
        slots &= slots - 1;
        let bits = ((child_bits8 >> shift) & 0xff) as u32;
        let index = ((bit_index8 >> shift) & 0xff) as u32;
        mask |= bits << index;
    }
    mask
}

/// How a ray is tested against a node (the child slots it meets, turned
/// into traversal bits, [`hit_mask`]) and against the triangles of a block.
/// Every implementation gives the same answers and bits for the same
/// triangle arithmetic ([`RayTests::fused`]); the kernel is instantiated
/// once per implementation.
pub(crate) trait RayTests: Copy {
    /// Whether the triangle tests use fused multiply-adds (the arena's
    /// `fused_triangle_test`, [`intersect_triangle`]); what the tests
    /// compare against.
    #[cfg_attr(not(test), allow(dead_code))]
    fn fused(self) -> bool;

    fn node_mask(self, node: &CwBvhNode, ray: &NodeRay, tmax: f32) -> u32;

    /// The nearest of the triangles in `lanes` (bits) of `block` that
    /// o + t d hits for t in (0, tmax): (lane, t, u, v), the lowest lane
    /// among equal distances, as testing the lanes in order and shrinking
    /// `tmax` at each hit would find.
    fn closest_in_block(
        self,
        block: &KTriangleBlock,
        o: Vec3A,
        d: Vec3A,
        lanes: u32,
        tmax: f32,
    ) -> Option<(u32, f32, f32, f32)>;

    /// Whether o + t d hits any triangle in `lanes` of `block` for t in (0, tmax).
    fn any_in_block(self, block: &KTriangleBlock, o: Vec3A, d: Vec3A, lanes: u32, tmax: f32) -> bool;

    /// The closest hit among the `count` triangles of `blocks`, all
    /// tested: the nearest, and among equal distances the lowest
    /// primitive, as testing the blocks in order finds.
    #[inline(always)]
    fn scan_closest(self, blocks: &[KTriangleBlock], count: usize, o: Vec3A, d: Vec3A, tmax: f32) -> Option<Hit> {
        let (mut best, mut t_best) = (None, tmax);
        for (b, block) in blocks.iter().enumerate() {
            if let Some((lane, t, u, v)) = self.closest_in_block(block, o, d, block_lanes(count, b), t_best) {
                t_best = t;
                best = Some(Hit { t, prim: (b * BLOCK_LANES) as u32 + lane, u, v });
            }
        }
        best
    }

    /// Whether any of the `count` triangles of `blocks` blocks the ray,
    /// block by block until one does.
    #[inline(always)]
    fn scan_any(self, blocks: &[KTriangleBlock], count: usize, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
        blocks.iter().enumerate().any(|(b, block)| self.any_in_block(block, o, d, block_lanes(count, b), tmax))
    }
}

/// The baseline tests: SSE2 on x86_64 (four children, or four triangles of
/// a block, per vector), scalar elsewhere. SSE2 has no fused multiply-add:
/// fused triangle tests go one lane at a time through [`mul_add`] (the
/// hardware instruction where the build targets one, an exact emulation
/// otherwise, several times slower).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Baseline {
    pub(crate) fused: bool,
}

impl RayTests for Baseline {
    #[inline(always)]
    fn fused(self) -> bool {
        self.fused
    }

    #[inline(always)]
    fn node_mask(self, node: &CwBvhNode, ray: &NodeRay, tmax: f32) -> u32 {
        hit_mask(node, ray, child_hit_slots(node, ray, tmax))
    }

    #[inline(always)]
    fn closest_in_block(
        self,
        block: &KTriangleBlock,
        o: Vec3A,
        d: Vec3A,
        lanes: u32,
        tmax: f32,
    ) -> Option<(u32, f32, f32, f32)> {
        #[cfg(target_arch = "x86_64")]
        if !self.fused {
            return closest_in_block_sse2(block, o, d, lanes, tmax);
        }
        closest_in_block_lanes(block, o, d, lanes, tmax, self.fused)
    }

    #[inline(always)]
    fn any_in_block(self, block: &KTriangleBlock, o: Vec3A, d: Vec3A, lanes: u32, tmax: f32) -> bool {
        #[cfg(target_arch = "x86_64")]
        if !self.fused {
            return block_hits_sse2(block, o, d, lanes, tmax).3 & lanes != 0;
        }
        any_in_block_lanes(block, o, d, lanes, tmax, self.fused)
    }
}

/// [`RayTests::closest_in_block`] one lane at a time, in order
/// ([`intersect_triangle`]): the baseline off x86_64, and for fused tests.
#[inline(always)]
fn closest_in_block_lanes(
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
            tmax = t;
            best = Some((lane, t, u, v));
        }
    }
    best
}

/// [`RayTests::any_in_block`] one lane at a time.
#[inline(always)]
fn any_in_block_lanes(block: &KTriangleBlock, o: Vec3A, d: Vec3A, mut lanes: u32, tmax: f32, fused: bool) -> bool {
    while lanes != 0 {
        let lane = lanes.trailing_zeros();
        lanes &= lanes - 1;
        let l = lane as usize;
        if intersect_triangle(&block.lane(l), block.normal(l), o, d, tmax, fused).is_some() {
            return true;
        }
    }
    false
}

/// [`intersect_triangle`] for the eight triangles of `block` with SSE2,
/// four lanes per vector: t, u, v (lanes 0-3 in the first vector of each
/// pair) and the hit bits. The operations of [`block_hits_avx2`] in the
/// same order, so the same values and bits.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn block_hits_sse2(
    block: &KTriangleBlock,
    o: Vec3A,
    d: Vec3A,
    lanes: u32,
    tmax: f32,
) -> ([core::arch::x86_64::__m128; 2], [core::arch::x86_64::__m128; 2], [core::arch::x86_64::__m128; 2], u32) {
    use core::arch::x86_64::*;
    // SAFETY: SSE2 is part of the x86_64 baseline, so every x86_64 CPU runs
    // these instructions; none of them reads or writes memory.
    unsafe {
        type V = [__m128; 3];
        let splat = |v: Vec3A| -> V { [_mm_set1_ps(v.x), _mm_set1_ps(v.y), _mm_set1_ps(v.z)] };
        let (o, d) = (splat(o), splat(d));
        let (sign, zero, one, far) = (_mm_set1_ps(-0.0), _mm_setzero_ps(), _mm_set1_ps(1.0), _mm_set1_ps(tmax));
        let half = |h: usize| {
            let load = |c: &[[f32; BLOCK_LANES]; 3]| -> V { c.map(|row| bytemuck::cast::<_, [__m128; 2]>(row)[h]) };
            let cross = |a: V, b: V| -> V {
                [
                    _mm_sub_ps(_mm_mul_ps(a[1], b[2]), _mm_mul_ps(a[2], b[1])),
                    _mm_sub_ps(_mm_mul_ps(a[2], b[0]), _mm_mul_ps(a[0], b[2])),
                    _mm_sub_ps(_mm_mul_ps(a[0], b[1]), _mm_mul_ps(a[1], b[0])),
                ]
            };
            let dot = |a: V, b: V| {
                _mm_add_ps(_mm_add_ps(_mm_mul_ps(a[0], b[0]), _mm_mul_ps(a[1], b[1])), _mm_mul_ps(a[2], b[2]))
            };
            let (v0, e1, e2, n) = (load(&block.v0), load(&block.e1), load(&block.e2), load(&block.n));
            let s = [_mm_sub_ps(v0[0], o[0]), _mm_sub_ps(v0[1], o[1]), _mm_sub_ps(v0[2], o[2])];
            let det = dot(d, n);
            let r = cross(d, s);
            let inv = _mm_div_ps(one, det);
            let u = _mm_mul_ps(dot(e2, r), _mm_xor_ps(inv, sign));
            let v = _mm_mul_ps(dot(e1, r), inv);
            let t = _mm_mul_ps(dot(s, n), inv);
            let bits = _mm_castps_si128;
            let signs_ok = _mm_cmpgt_epi32(_mm_or_si128(bits(u), bits(v)), _mm_set1_epi32(-1));
            let t_pos = _mm_cmpgt_epi32(bits(t), _mm_setzero_si128());
            let ints = _mm_castsi128_ps(_mm_and_si128(signs_ok, t_pos));
            let floats = _mm_and_ps(_mm_cmple_ps(_mm_add_ps(u, v), one), _mm_cmplt_ps(t, far));
            let inside = _mm_and_ps(ints, floats);
            (t, u, v, _mm_movemask_ps(inside) as u32)
        };
        let none = (zero, zero, zero, 0);
        let lo = if lanes & 0x0f != 0 { half(0) } else { none };
        let hi = if lanes & 0xf0 != 0 { half(1) } else { none };
        ([lo.0, hi.0], [lo.1, hi.1], [lo.2, hi.2], lo.3 | hi.3 << 4)
    }
}

/// [`RayTests::closest_in_block`] with SSE2: the eight tests four at a
/// time, then the nearest hit among `lanes` by a minimum across lanes;
/// the lowest lane among equal distances, as the lane-by-lane loop keeps.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn closest_in_block_sse2(
    block: &KTriangleBlock,
    o: Vec3A,
    d: Vec3A,
    lanes: u32,
    tmax: f32,
) -> Option<(u32, f32, f32, f32)> {
    use core::arch::x86_64::*;
    // SAFETY: as in `block_hits_sse2`, baseline instructions only, no memory access.
    unsafe {
        let (t, u, v, hits) = block_hits_sse2(block, o, d, lanes, tmax);
        let hits = hits & lanes;
        if hits == 0 {
            return None;
        }
        // The distances of the lanes in `hits`, infinity elsewhere.
        let hits_v = _mm_set1_epi32(hits as i32);
        let t_hits = |h: usize, bits: __m128i| {
            let keep = _mm_castsi128_ps(_mm_cmpeq_epi32(_mm_and_si128(hits_v, bits), bits));
            _mm_or_ps(_mm_and_ps(keep, t[h]), _mm_andnot_ps(keep, _mm_set1_ps(f32::INFINITY)))
        };
        let (t_lo, t_hi) = (t_hits(0, _mm_setr_epi32(1, 2, 4, 8)), t_hits(1, _mm_setr_epi32(16, 32, 64, 128)));
        let m = _mm_min_ps(t_lo, t_hi);
        let m = _mm_min_ps(m, _mm_shuffle_ps::<0b01_00_11_10>(m, m));
        let m = _mm_min_ps(m, _mm_shuffle_ps::<0b10_11_00_01>(m, m));
        let nearest =
            (_mm_movemask_ps(_mm_cmpeq_ps(t_lo, m)) | _mm_movemask_ps(_mm_cmpeq_ps(t_hi, m)) << 4) as u32 & hits;
        let lane = nearest.trailing_zeros() as usize;
        let pick = |x: [__m128; 2]| bytemuck::cast::<_, [f32; 8]>(x)[lane];
        Some((lane as u32, pick(t), pick(u), pick(v)))
    }
}

/// The AVX2 tests: all eight children of a node in one vector, and the
/// traversal bits built in the vector too (a variable shift per child and
/// an OR across lanes instead of a loop over the hit children); all eight
/// triangles of a block at once, with FMA's fused multiply-adds for fused
/// tests. A value of this type exists only on a CPU with AVX2 and FMA
/// ([`Avx2::detect`]).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx2 {
    fused: bool,
}

#[cfg(target_arch = "x86_64")]
impl Avx2 {
    /// The token for triangle tests `fused` or not, when this CPU runs
    /// AVX2 and FMA.
    pub(crate) fn detect(fused: bool) -> Option<Avx2> {
        let has = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
        has.then_some(Avx2 { fused })
    }
}

/// Calls `$f::<true>` or `$f::<false>` as the token's triangle tests are
/// fused or not.
#[cfg(target_arch = "x86_64")]
macro_rules! with_fused {
    ($token:expr, $f:ident($($arg:expr),*)) => {
        if $token.fused { $f::<true>($($arg),*) } else { $f::<false>($($arg),*) }
    };
}

#[cfg(target_arch = "x86_64")]
impl RayTests for Avx2 {
    #[inline(always)]
    fn fused(self) -> bool {
        self.fused
    }

    #[inline(always)]
    fn node_mask(self, node: &CwBvhNode, ray: &NodeRay, tmax: f32) -> u32 {
        // SAFETY: an `Avx2` value is only made by `Avx2::detect`, after the
        // CPU reported AVX2 and FMA, the features the function needs.
        unsafe { node_mask_avx2(node, ray, tmax) }
    }

    #[inline(always)]
    fn closest_in_block(
        self,
        block: &KTriangleBlock,
        o: Vec3A,
        d: Vec3A,
        lanes: u32,
        tmax: f32,
    ) -> Option<(u32, f32, f32, f32)> {
        // SAFETY: as above, the CPU has AVX2 and FMA.
        unsafe { with_fused!(self, closest_in_block_avx2(block, o, d, lanes, tmax)) }
    }

    #[inline(always)]
    fn any_in_block(self, block: &KTriangleBlock, o: Vec3A, d: Vec3A, lanes: u32, tmax: f32) -> bool {
        // SAFETY: as above, the CPU has AVX2 and FMA.
        unsafe { with_fused!(self, block_hits_avx2(block, o, d, tmax)).3 & lanes != 0 }
    }

    #[inline(always)]
    fn scan_closest(self, blocks: &[KTriangleBlock], count: usize, o: Vec3A, d: Vec3A, tmax: f32) -> Option<Hit> {
        // SAFETY: as above, the CPU has AVX2 and FMA.
        unsafe { with_fused!(self, scan_closest_avx2(blocks, count, o, d, tmax)) }
    }

    #[inline(always)]
    fn scan_any(self, blocks: &[KTriangleBlock], count: usize, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
        // SAFETY: as above, the CPU has AVX2 and FMA.
        unsafe { with_fused!(self, scan_any_avx2(blocks, count, o, d, tmax)) }
    }
}

/// [`intersect_triangle`] for the eight triangles of `block`: t, u, v and
/// the hit bits. The same operations per lane in the same order as there
/// ([`cross`] and [`dot`], or with `FUSED` [`fused_cross`]
/// and [`fused_dot`]), so the same values and bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn block_hits_avx2<const FUSED: bool>(
    block: &KTriangleBlock,
    o: Vec3A,
    d: Vec3A,
    tmax: f32,
) -> (core::arch::x86_64::__m256, core::arch::x86_64::__m256, core::arch::x86_64::__m256, u32) {
    use core::arch::x86_64::*;
    let (t, u, v, inside) = block_test_avx2::<FUSED>(block, &RayV::new(o, d), _mm256_set1_ps(tmax));
    (t, u, v, _mm256_movemask_ps(inside) as u32)
}

/// A ray's origin and direction in every lane.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct RayV {
    o: [core::arch::x86_64::__m256; 3],
    d: [core::arch::x86_64::__m256; 3],
}

#[cfg(target_arch = "x86_64")]
impl RayV {
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn new(o: Vec3A, d: Vec3A) -> RayV {
        use core::arch::x86_64::*;
        let splat = |v: Vec3A| [_mm256_set1_ps(v.x), _mm256_set1_ps(v.y), _mm256_set1_ps(v.z)];
        RayV { o: splat(o), d: splat(d) }
    }
}

/// [`block_hits_avx2`] with the ray in vectors and a distance limit per
/// lane: t, u, v and the lanes hit (all bits set).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn block_test_avx2<const FUSED: bool>(
    block: &KTriangleBlock,
    ray: &RayV,
    tmax: core::arch::x86_64::__m256,
) -> (core::arch::x86_64::__m256, core::arch::x86_64::__m256, core::arch::x86_64::__m256, core::arch::x86_64::__m256) {
    use core::arch::x86_64::*;
    type V = [__m256; 3];
    let load = |c: &[[f32; 8]; 3]| -> V { c.map(bytemuck::cast::<[f32; 8], __m256>) };
    let mul = |a, b| _mm256_mul_ps(a, b);
    let sub = |a, b| _mm256_sub_ps(a, b);
    let add = |a, b| _mm256_add_ps(a, b);
    // [`cross`] and [`dot`]: x = a.y b.z - a.z b.y (and so on), a . b = (x x' + y y') + z z';
    // fused: x = fms(a.y, b.z, a.z b.y), a . b = fma(z, z', fma(y, y', x x')).
    let fms = |a, b, c| _mm256_fmsub_ps(a, b, c);
    let fma = |a, b, c| _mm256_fmadd_ps(a, b, c);
    let diff = |a, b, c, d| if FUSED { fms(a, b, mul(c, d)) } else { sub(mul(a, b), mul(c, d)) };
    let cross = |a: V, b: V| -> V {
        [diff(a[1], b[2], a[2], b[1]), diff(a[2], b[0], a[0], b[2]), diff(a[0], b[1], a[1], b[0])]
    };
    let dot = |a: V, b: V| {
        if FUSED {
            fma(a[2], b[2], fma(a[1], b[1], mul(a[0], b[0])))
        } else {
            add(add(mul(a[0], b[0]), mul(a[1], b[1])), mul(a[2], b[2]))
        }
    };
    let (v0, e1, e2, n) = (load(&block.v0), load(&block.e1), load(&block.e2), load(&block.n));
    let (o, d) = (ray.o, ray.d);
    let s = [sub(v0[0], o[0]), sub(v0[1], o[1]), sub(v0[2], o[2])];
    let det = dot(d, n);
    let r = cross(d, s);
    let inv = _mm256_div_ps(_mm256_set1_ps(1.0), det);
    let sign = _mm256_set1_ps(-0.0);
    let u = mul(dot(e2, r), _mm256_xor_ps(inv, sign));
    let v = mul(dot(e1, r), inv);
    let t = mul(dot(s, n), inv);
    // The sign tests on the bits, with integer compares (see `intersect_triangle`).
    let bits = _mm256_castps_si256;
    let signs_ok = _mm256_cmpgt_epi32(_mm256_or_si256(bits(u), bits(v)), _mm256_set1_epi32(-1));
    let t_pos = _mm256_cmpgt_epi32(bits(t), _mm256_setzero_si256());
    let ints = _mm256_castsi256_ps(_mm256_and_si256(signs_ok, t_pos));
    let floats = _mm256_and_ps(
        _mm256_cmp_ps::<_CMP_LE_OQ>(add(u, v), _mm256_set1_ps(1.0)),
        _mm256_cmp_ps::<_CMP_LT_OQ>(t, tmax),
    );
    (t, u, v, _mm256_and_ps(ints, floats))
}

/// The blocks of `count` triangles split into those with all eight lanes
/// in use and the last one, partly filled, with its lanes in use (all bits
/// set): the full blocks are tested without a lane mask.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn split_blocks(
    blocks: &[KTriangleBlock],
    count: usize,
) -> (&[KTriangleBlock], Option<(&KTriangleBlock, core::arch::x86_64::__m256)>) {
    use core::arch::x86_64::*;
    let (full, rest) = (count / BLOCK_LANES, count % BLOCK_LANES);
    let (head, tail) = blocks.split_at(full.min(blocks.len()));
    let lanes = _mm256_cmpgt_epi32(_mm256_set1_epi32(rest as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
    (head, tail.first().filter(|_| rest != 0).map(|last| (last, _mm256_castsi256_ps(lanes))))
}

/// [`scan_closest`] with AVX2: each lane keeps the nearest hit of its
/// triangles (the first among equal distances, so the lowest block), and
/// one reduction at the end picks the nearest, lowest primitive among
/// equal distances: the same hit as the scan block by block.
///
/// Kept out of line (as is [`scan_any_avx2`]): inlined into the path loop,
/// the block loop's registers depend on the code around it, and an
/// unrelated change there once moved its accumulators to the stack and
/// cost a quarter of the frame's time; out of line it compiles the same
/// whatever the caller, for a few instructions of call per scan.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline(never)]
fn scan_closest_avx2<const FUSED: bool>(
    blocks: &[KTriangleBlock],
    count: usize,
    o: Vec3A,
    d: Vec3A,
    tmax: f32,
) -> Option<Hit> {
    use core::arch::x86_64::*;
    let ray = RayV::new(o, d);
    let (mut best_t, mut best_u, mut best_v) = (_mm256_set1_ps(tmax), _mm256_setzero_ps(), _mm256_setzero_ps());
    let (mut best_block, mut index) = (_mm256_set1_epi32(-1), _mm256_setzero_si256());
    let mut take = |block: &KTriangleBlock, lanes: Option<__m256>| {
        let (t, u, v, inside) = block_test_avx2::<FUSED>(block, &ray, best_t);
        let take = lanes.map_or(inside, |lanes| _mm256_and_ps(inside, lanes));
        best_t = _mm256_blendv_ps(best_t, t, take);
        best_u = _mm256_blendv_ps(best_u, u, take);
        best_v = _mm256_blendv_ps(best_v, v, take);
        best_block = _mm256_blendv_epi8(best_block, index, _mm256_castps_si256(take));
        index = _mm256_add_epi32(index, _mm256_set1_epi32(1));
    };
    let (full, last) = split_blocks(blocks, count);
    for block in full {
        take(block, None);
    }
    if let Some((block, lanes)) = last {
        take(block, Some(lanes));
    }
    if _mm256_movemask_epi8(_mm256_cmpgt_epi32(best_block, _mm256_set1_epi32(-1))) == 0 {
        return None;
    }
    // The nearest distance: a lane that found nothing holds tmax, beyond
    // every hit. The lanes at that distance are nearly always one; among
    // several, the lowest primitive.
    let m = _mm256_min_ps(best_t, _mm256_permute2f128_ps::<1>(best_t, best_t));
    let m = _mm256_min_ps(m, _mm256_permute_ps::<0b01_00_11_10>(m));
    let m = _mm256_min_ps(m, _mm256_permute_ps::<0b10_11_00_01>(m));
    let nearest = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(best_t, m)) as u32;
    // Lanes picked by permutes (a store and loads of single lanes would wait
    // for the store: the loads cannot take their value from it).
    let block_of = |lane: u32| {
        _mm256_cvtsi256_si32(_mm256_permutevar8x32_epi32(best_block, _mm256_set1_epi32(lane as i32))) as u32
    };
    let prim_of = |lane: u32| block_of(lane) * BLOCK_LANES as u32 + lane;
    let lane = if nearest.is_power_of_two() {
        nearest.trailing_zeros()
    } else {
        (0..BLOCK_LANES as u32).filter(|&l| nearest & 1 << l != 0).min_by_key(|&l| prim_of(l)).unwrap_or(0)
    };
    let index = _mm256_set1_epi32(lane as i32);
    let pick = |x: __m256| _mm256_cvtss_f32(_mm256_permutevar8x32_ps(x, index));
    Some(Hit { t: pick(best_t), prim: prim_of(lane), u: pick(best_u), v: pick(best_v) })
}

/// [`scan_any`] with AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline(never)]
fn scan_any_avx2<const FUSED: bool>(blocks: &[KTriangleBlock], count: usize, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
    use core::arch::x86_64::*;
    let (ray, far) = (RayV::new(o, d), _mm256_set1_ps(tmax));
    let (full, last) = split_blocks(blocks, count);
    full.iter().any(|block| _mm256_movemask_ps(block_test_avx2::<FUSED>(block, &ray, far).3) != 0)
        || last.is_some_and(|(block, lanes)| {
            _mm256_movemask_ps(_mm256_and_ps(block_test_avx2::<FUSED>(block, &ray, far).3, lanes)) != 0
        })
}

/// [`RayTests::closest_in_block`] with AVX2: the eight tests at once, then
/// the nearest hit among `lanes` by a minimum across lanes; the lowest
/// lane among equal distances, as the lane-by-lane loop keeps.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn closest_in_block_avx2<const FUSED: bool>(
    block: &KTriangleBlock,
    o: Vec3A,
    d: Vec3A,
    lanes: u32,
    tmax: f32,
) -> Option<(u32, f32, f32, f32)> {
    use core::arch::x86_64::*;
    let (t, u, v, hits) = block_hits_avx2::<FUSED>(block, o, d, tmax);
    let hits = hits & lanes;
    if hits == 0 {
        return None;
    }
    let lane_bits = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
    let in_hits = _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32(hits as i32), lane_bits), lane_bits);
    let t_hits = _mm256_blendv_ps(_mm256_set1_ps(f32::INFINITY), t, _mm256_castsi256_ps(in_hits));
    let m = _mm256_min_ps(t_hits, _mm256_permute2f128_ps::<1>(t_hits, t_hits));
    let m = _mm256_min_ps(m, _mm256_permute_ps::<0b01_00_11_10>(m));
    let m = _mm256_min_ps(m, _mm256_permute_ps::<0b10_11_00_01>(m));
    let nearest = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(t_hits, m)) as u32 & hits;
    let lane = nearest.trailing_zeros();
    let index = _mm256_set1_epi32(lane as i32);
    let pick = |x: __m256| _mm256_cvtss_f32(_mm256_permutevar8x32_ps(x, index));
    Some((lane, pick(t), pick(u), pick(v)))
}

/// [`hit_mask`] of [`child_hit_slots`] with eight lanes: the same
/// operations per child in the same order (`vmaxps`/`vminps` and an
/// ordered less-or-equal compare, as `maxps`/`minps`/`cmpleps`), so the
/// same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn node_mask_avx2(node: &CwBvhNode, ray: &NodeRay, tmax: f32) -> u32 {
    use core::arch::x86_64::*;
    let (scale, offset) = node_axes(node, ray);
    let planes = planes(node);
    // Eight bytes, zero-extended to eight 32-bit lanes.
    let widen = |q: u64| _mm256_cvtepu8_epi32(_mm_cvtsi64_si128(q as i64));
    let mut t_near = _mm256_setzero_ps();
    let mut t_far = _mm256_set1_ps(tmax);
    for axis in 0..3 {
        let s = _mm256_set1_ps(scale[axis]);
        let o = _mm256_set1_ps(offset[axis]);
        let t_lo = _mm256_add_ps(_mm256_mul_ps(_mm256_cvtepi32_ps(widen(planes[axis].0)), s), o);
        let t_hi = _mm256_add_ps(_mm256_mul_ps(_mm256_cvtepi32_ps(widen(planes[axis].1)), s), o);
        t_near = _mm256_max_ps(t_near, _mm256_min_ps(t_lo, t_hi));
        t_far = _mm256_min_ps(t_far, _mm256_max_ps(t_lo, t_hi));
    }
    let hit = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LE_OS>(t_near, t_far));
    // `hit_mask` per lane: inner children (meta bits 3 and 4 set) put one
    // bit at (meta ^ octant) & 31, leaves their triangle bits (meta >> 5)
    // at meta & 31.
    let meta = widen(u64::from_le_bytes(node.child_meta));
    let inner_tag = _mm256_set1_epi32(0x18);
    let inner = _mm256_cmpeq_epi32(_mm256_and_si256(meta, inner_tag), inner_tag);
    let octant = _mm256_set1_epi32((ray.oct_inv4 & 0xff) as i32);
    let index = _mm256_and_si256(_mm256_xor_si256(meta, _mm256_and_si256(octant, inner)), _mm256_set1_epi32(0x1f));
    let bits = _mm256_and_si256(_mm256_sllv_epi32(_mm256_srli_epi32::<5>(meta), index), hit);
    let half = _mm_or_si128(_mm256_castsi256_si128(bits), _mm256_extracti128_si256::<1>(bits));
    let quarter = _mm_or_si128(half, _mm_shuffle_epi32::<0b01_00_11_10>(half));
    let one = _mm_or_si128(quarter, _mm_shuffle_epi32::<0b10_11_00_01>(quarter));
    _mm_cvtsi128_si32(one) as u32
}

/// One ray's walk through the BVH, resumable a node at a time, so that two
/// independent rays can be walked in turns (`trace_pair`).
///
/// A group is (first index, bits): node groups carry child bits in the top
/// byte and the parent's inner-child mask below; triangle groups carry
/// triangle bits. Each level pushes at most one group.
struct Walk<'s> {
    stack: &'s mut Stack,
    depth: usize,
    nodes_group: (u32, u32),
    tris_group: (u32, u32),
}

/// A walk's stack of node groups. Slots below the walk's depth hold pushed
/// groups; the others are never read, so a stack starts uninitialised
/// (clearing it for every ray was about 8% of the instructions of tracing
/// single rays) and lives outside the walk, so that putting walks in an
/// array does not copy it.
type Stack = [MaybeUninit<(u32, u32)>; MAX_BVH_DEPTH as usize];

/// A stack to lend a walk.
const FRESH_STACK: Stack = [const { MaybeUninit::uninit() }; MAX_BVH_DEPTH as usize];

impl<'s> Walk<'s> {
    #[inline(always)]
    fn new(nodes: &[CwBvhNode], stack: &'s mut Stack) -> Walk<'s> {
        Walk {
            stack,
            depth: 0,
            // The root is child bit 31 of a virtual group at index 0.
            nodes_group: (0, if nodes.is_empty() { 0 } else { 0x8000_0000 }),
            tris_group: (0, 0),
        }
    }

    /// Test the triangles of the leaves reached so far (calling
    /// `leaf(first, bits, tmax)`, which may shrink `tmax`), then the
    /// nearest node left. Returns false when the walk is over: nothing left, or `leaf`
    /// returned true (an any-hit query is answered). A walk that is over
    /// stays over, so walks taken in turns need no flags of their own.
    #[inline(always)]
    fn step(
        &mut self,
        test: impl RayTests,
        nodes: &[CwBvhNode],
        ray: &NodeRay,
        tmax: &mut f32,
        leaf: &mut impl FnMut(u32, u32, &mut f32) -> bool,
    ) -> bool {
        let (first, bits) = self.tris_group;
        if bits != 0 {
            self.tris_group.1 = 0;
            if leaf(first, bits, tmax) {
                // Answered: nothing is left, so later steps do nothing.
                (self.nodes_group.1, self.depth) = (0, 0);
                return false;
            }
        }
        if self.nodes_group.1 & 0xff00_0000 == 0 {
            if self.depth == 0 {
                return false;
            }
            self.depth -= 1;
            // SAFETY: every slot below `depth` has been written: `depth`
            // grows only by the push below, one at a time, right after the
            // slot it covers was written (a slot out of range is never
            // written, and indexing it here panics before any read).
            self.nodes_group = unsafe { self.stack[self.depth].assume_init() };
        }
        // The nearest remaining child of the group.
        let bits = self.nodes_group.1;
        let bit = 31 - bits.leading_zeros();
        self.nodes_group.1 &= !(1 << bit);
        // Push the group if children remain. Written unconditionally into
        // the free slot and kept by the count: whether children remain is
        // a coin toss that a branch mispredicts.
        if let Some(free) = self.stack.get_mut(self.depth) {
            free.write(self.nodes_group);
        }
        self.depth += usize::from(self.nodes_group.1 & 0xff00_0000 != 0);
        let slot = (bit - 24) ^ (ray.oct_inv4 & 0xff);
        let index = self.nodes_group.0 + (bits & !(u32::MAX << slot)).count_ones();
        let node = &nodes[index as usize];
        let mask = test.node_mask(node, ray, *tmax);
        self.nodes_group = (node.child_base_idx, (mask & 0xff00_0000) | u32::from(node.imask));
        self.tris_group = (node.primitive_base_idx, mask & 0x00ff_ffff);
        true
    }
}

/// Walk the BVH for `ray`, calling `leaf(first, bits, tmax)` for the
/// triangles (bits over `first..first + 24`) of the leaves of each node the
/// ray reaches within `tmax` (which `leaf` may shrink); stops early when
/// `leaf` returns true.
#[inline(always)]
fn traverse(
    test: impl RayTests,
    nodes: &[CwBvhNode],
    ray: &NodeRay,
    tmax: &mut f32,
    mut leaf: impl FnMut(u32, u32, &mut f32) -> bool,
) {
    let mut stack = FRESH_STACK;
    let mut walk = Walk::new(nodes, &mut stack);
    while walk.step(test, nodes, ray, tmax, &mut leaf) {}
}

/// Calls `f(block, lanes)` for each triangle block that holds triangles of
/// a group (bits over `first..first + 24`), in order, until `f` returns
/// true; returns whether it did.
#[inline(always)]
fn for_each_block(first: u32, bits: u32, mut f: impl FnMut(usize, u32) -> bool) -> bool {
    const LANES: u32 = BLOCK_LANES as u32;
    let mut rest = u64::from(bits) << (first % LANES);
    let mut block = (first / LANES) as usize;
    while rest != 0 {
        let skip = rest.trailing_zeros() / LANES;
        block += skip as usize;
        rest >>= skip * LANES;
        if f(block, (rest & 0xff) as u32) {
            return true;
        }
        rest >>= LANES;
        block += 1;
    }
    false
}

/// The closest-hit leaf test: keeps the nearest hit in `best`.
#[inline(always)]
fn closest_leaf<'a>(
    test: impl RayTests + 'a,
    blocks: &'a [KTriangleBlock],
    o: Vec3A,
    d: Vec3A,
    best: &'a mut Option<Hit>,
) -> impl FnMut(u32, u32, &mut f32) -> bool + 'a {
    move |first, bits, tmax| {
        for_each_block(first, bits, |block, lanes| {
            if let Some((lane, t, u, v)) = test.closest_in_block(&blocks[block], o, d, lanes, *tmax) {
                *tmax = t;
                *best = Some(Hit { t, prim: (block * BLOCK_LANES) as u32 + lane, u, v });
            }
            false
        })
    }
}

/// The any-hit leaf test: stops at the first hit and records it in `hit`.
#[inline(always)]
fn any_leaf<'a>(
    test: impl RayTests + 'a,
    blocks: &'a [KTriangleBlock],
    o: Vec3A,
    d: Vec3A,
    hit: &'a mut bool,
) -> impl FnMut(u32, u32, &mut f32) -> bool + 'a {
    move |first, bits, tmax| {
        *hit = for_each_block(first, bits, |block, lanes| test.any_in_block(&blocks[block], o, d, lanes, *tmax));
        *hit
    }
}

/// Whether the kernel scans the scene's blocks instead of walking its tree
/// (set by the host when it builds the arena; the same for every device,
/// since it is in the arena).
#[inline(always)]
pub(crate) fn scanned(kg: &KernelGlobals<'_>) -> bool {
    kg.integrator[0].scan_triangles != 0
}

/// Whether the arena's triangle tests use fused multiply-adds.
#[inline(always)]
pub(crate) fn fused(kg: &KernelGlobals<'_>) -> bool {
    kg.integrator[0].fused_triangle_test != 0
}

/// The lanes of block `block` that hold one of the `count` triangles (the
/// last block's others are padding, never tested).
#[inline(always)]
fn block_lanes(count: usize, block: usize) -> u32 {
    match count.saturating_sub(block * BLOCK_LANES) {
        rest if rest >= BLOCK_LANES => 0xff,
        rest => (1u32 << rest) - 1,
    }
}

/// [`RayTests::scan_closest`] over the scene's triangles.
#[inline(always)]
fn scan_closest(test: impl RayTests, kg: &KernelGlobals<'_>, o: Vec3A, d: Vec3A, tmax: f32) -> Option<Hit> {
    test.scan_closest(kg.triangle_blocks, kg.triangle_count(), o, d, tmax)
}

/// [`RayTests::scan_any`] over the scene's triangles.
#[inline(always)]
fn scan_any(test: impl RayTests, kg: &KernelGlobals<'_>, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
    test.scan_any(kg.triangle_blocks, kg.triangle_count(), o, d, tmax)
}

/// The closest hit along o + t d for t in (0, tmax).
#[inline]
pub fn intersect_closest(kg: &KernelGlobals<'_>, o: Vec3A, d: Vec3A, tmax: f32) -> Option<Hit> {
    intersect_closest_with(Baseline { fused: fused(kg) }, kg, o, d, tmax)
}

/// Whether anything blocks o + t d for t in (0, tmax).
#[inline]
pub fn occluded(kg: &KernelGlobals<'_>, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
    occluded_with(Baseline { fused: fused(kg) }, kg, o, d, tmax)
}

/// [`intersect_closest`] with a chosen node test.
#[inline(always)]
pub(crate) fn intersect_closest_with(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    o: Vec3A,
    d: Vec3A,
    tmax: f32,
) -> Option<Hit> {
    if scanned(kg) {
        return scan_closest(test, kg, o, d, tmax);
    }
    let mut best = None;
    let mut t_best = tmax;
    traverse(
        test,
        kg.bvh_nodes,
        &NodeRay::new(o, d),
        &mut t_best,
        closest_leaf(test, kg.triangle_blocks, o, d, &mut best),
    );
    best
}

/// [`occluded`] with a chosen node test.
#[inline(always)]
pub(crate) fn occluded_with(test: impl RayTests, kg: &KernelGlobals<'_>, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
    if scanned(kg) {
        return scan_any(test, kg, o, d, tmax);
    }
    let mut hit = false;
    let mut t_max = tmax;
    traverse(test, kg.bvh_nodes, &NodeRay::new(o, d), &mut t_max, any_leaf(test, kg.triangle_blocks, o, d, &mut hit));
    hit
}

/// A shadow ray: origin, direction and the distance to the light.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ShadowQuery {
    pub origin: Vec3A,
    pub dir: Vec3A,
    pub tmax: f32,
}

/// The closest hit of one ray and whether a second, independent ray is
/// blocked: [`intersect_closest_with`] and [`occluded_with`] with the two
/// walks taken in turns, a node each, so that the core overlaps their
/// dependent loads instead of waiting on one ray's chain at a time. The
/// answers are exactly those of the two calls.
#[inline(always)]
pub(crate) fn trace_pair(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    o: Vec3A,
    d: Vec3A,
    shadow: &ShadowQuery,
) -> (Option<Hit>, bool) {
    if scanned(kg) {
        return (
            scan_closest(test, kg, o, d, f32::INFINITY),
            scan_any(test, kg, shadow.origin, shadow.dir, shadow.tmax),
        );
    }
    walk_pair(test, kg.bvh_nodes, kg.triangle_blocks, o, d, shadow)
}

#[inline(always)]
fn walk_pair(
    test: impl RayTests,
    nodes: &[CwBvhNode],
    tris: &[KTriangleBlock],
    o: Vec3A,
    d: Vec3A,
    shadow: &ShadowQuery,
) -> (Option<Hit>, bool) {
    let (ray_a, ray_b) = (NodeRay::new(o, d), NodeRay::new(shadow.origin, shadow.dir));
    let (mut best, mut blocked) = (None, false);
    let (mut t_a, mut t_b) = (f32::INFINITY, shadow.tmax);
    {
        let mut leaf_a = closest_leaf(test, tris, o, d, &mut best);
        let mut leaf_b = any_leaf(test, tris, shadow.origin, shadow.dir, &mut blocked);
        let mut stacks = [FRESH_STACK; 2];
        let [stack_a, stack_b] = &mut stacks;
        let (mut walk_a, mut walk_b) = (Walk::new(nodes, stack_a), Walk::new(nodes, stack_b));
        loop {
            let live_a = walk_a.step(test, nodes, &ray_a, &mut t_a, &mut leaf_a);
            let live_b = walk_b.step(test, nodes, &ray_b, &mut t_b, &mut leaf_b);
            if !(live_a | live_b) {
                break;
            }
        }
    }
    (best, blocked)
}

/// A ray to trace to its closest hit, and the shadow ray that goes with it.
pub(crate) type RayAndShadow<'a> = (Vec3A, Vec3A, Option<&'a ShadowQuery>);

/// The closest hit of a ray and whether its shadow ray is blocked, both
/// by scanning.
#[inline(always)]
fn scan_ray_and_shadow(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    (o, d, shadow): RayAndShadow<'_>,
) -> (Option<Hit>, bool) {
    let blocked = shadow.is_some_and(|s| scan_any(test, kg, s.origin, s.dir, s.tmax));
    (scan_closest(test, kg, o, d, f32::INFINITY), blocked)
}

/// Two rays with their shadow rays (of two independent paths) walked in
/// turns, a node of each live walk per round: up to four chains of
/// dependent loads for the core to overlap. The answers are exactly those
/// of [`intersect_closest_with`] and [`occluded_with`] for each ray.
/// `scan` is [`scanned`]`(kg)`, which the caller reads once.
#[inline(always)]
pub(crate) fn trace_two(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    scan: bool,
    a: RayAndShadow<'_>,
    b: RayAndShadow<'_>,
) -> ((Option<Hit>, bool), (Option<Hit>, bool)) {
    if scan {
        return (scan_ray_and_shadow(test, kg, a), scan_ray_and_shadow(test, kg, b));
    }
    let (nodes, tris) = (kg.bvh_nodes, kg.triangle_blocks);
    // A missing shadow ray is a walk that is over before it starts.
    let none = ShadowQuery { origin: a.0, dir: a.1, tmax: 0.0 };
    let (sa, sb) = (a.2.unwrap_or(&none), b.2.unwrap_or(&none));
    let rays = [
        NodeRay::new(a.0, a.1),
        NodeRay::new(b.0, b.1),
        NodeRay::new(sa.origin, sa.dir),
        NodeRay::new(sb.origin, sb.dir),
    ];
    let mut tmax = [f32::INFINITY, f32::INFINITY, sa.tmax, sb.tmax];
    let (mut best_a, mut best_b, mut blocked_a, mut blocked_b) = (None, None, false, false);
    {
        let mut leaf_0 = closest_leaf(test, tris, a.0, a.1, &mut best_a);
        let mut leaf_1 = closest_leaf(test, tris, b.0, b.1, &mut best_b);
        let mut leaf_2 = any_leaf(test, tris, sa.origin, sa.dir, &mut blocked_a);
        let mut leaf_3 = any_leaf(test, tris, sb.origin, sb.dir, &mut blocked_b);
        let shadow_nodes = |shadow: Option<&ShadowQuery>| if shadow.is_some() { nodes } else { &[] };
        let mut stacks = [FRESH_STACK; 4];
        let [s0, s1, s2, s3] = &mut stacks;
        let mut walks = [
            Walk::new(nodes, s0),
            Walk::new(nodes, s1),
            Walk::new(shadow_nodes(a.2), s2),
            Walk::new(shadow_nodes(b.2), s3),
        ];
        loop {
            let live_0 = walks[0].step(test, nodes, &rays[0], &mut tmax[0], &mut leaf_0);
            let live_1 = walks[1].step(test, nodes, &rays[1], &mut tmax[1], &mut leaf_1);
            let live_2 = walks[2].step(test, nodes, &rays[2], &mut tmax[2], &mut leaf_2);
            let live_3 = walks[3].step(test, nodes, &rays[3], &mut tmax[3], &mut leaf_3);
            if !(live_0 | live_1 | live_2 | live_3) {
                break;
            }
        }
    }
    ((best_a, blocked_a), (best_b, blocked_b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::XorShift64;
    use obvhs::{cwbvh::builder::build_cwbvh_from_tris, triangle::Triangle, BvhBuildParams};

    /// Runs `$check` with the baseline tests and, where this CPU has AVX2
    /// and FMA, with the AVX2 ones (`$what` names what goes unchecked
    /// without them), for both triangle arithmetics.
    macro_rules! check_with_every_ray_tests {
        ($check:ident, $what:literal) => {{
            for fused in [false, true] {
                $check(Baseline { fused });
                #[cfg(target_arch = "x86_64")]
                match Avx2::detect(fused) {
                    Some(avx2) => $check(avx2),
                    None => eprintln!(concat!("no AVX2 and FMA on this CPU: the AVX2 ", $what, " are not checked")),
                }
            }
        }};
    }

    /// The baseline tests with separate multiplications and additions.
    const SEPARATE: Baseline = Baseline { fused: false };

    /// A point in [lo, hi)^3.
    fn point(rng: &mut XorShift64, lo: f32, hi: f32) -> Vec3A {
        Vec3A::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * (hi - lo) + Vec3A::splat(lo)
    }

    /// A soup of small triangles in [-1, 1]^3, a few big ones across it and
    /// some axis-aligned ones (flat boxes), in BVH primitive order.
    fn soup() -> (Vec<CwBvhNode>, Vec<KTriangle>) {
        let mut rng = XorShift64(0x9e37_79b9_7f4a_7c15);
        let mut tris = Vec::new();
        for i in 0..3000 {
            let size = if i % 500 == 0 { 1.5 } else { 0.08 };
            let v0 = point(&mut rng, -1.0, 1.0);
            let (mut v1, mut v2) = (v0 + point(&mut rng, -size, size), v0 + point(&mut rng, -size, size));
            if i % 7 == 0 {
                (v1.y, v2.y) = (v0.y, v0.y);
            }
            tris.push(Triangle { v0, v1, v2 });
        }
        let cw = build_cwbvh_from_tris(&tris, BvhBuildParams::medium_build(), &mut Default::default());
        let ktris = cw
            .primitive_indices
            .iter()
            .map(|&i| {
                let t = &tris[i as usize];
                let w = |v: Vec3A| v.extend(0.0).to_array();
                KTriangle { v0: w(t.v0), e1: w(t.v1 - t.v0), e2: w(t.v2 - t.v0) }
            })
            .collect();
        (cw.nodes, ktris)
    }

    /// The closest-hit leaf test one triangle at a time, in order: the
    /// definition that the block tests must match.
    fn reference_closest<'a>(
        tris: &'a [KTriangle],
        o: Vec3A,
        d: Vec3A,
        fused: bool,
        best: &'a mut Option<Hit>,
    ) -> impl FnMut(u32, u32, &mut f32) -> bool + 'a {
        move |first, mut bits, tmax| {
            while bits != 0 {
                let prim = first + bits.trailing_zeros();
                bits &= bits - 1;
                if let Some((t, u, v)) =
                    intersect_triangle(&tris[prim as usize], tris[prim as usize].normal(), o, d, *tmax, fused)
                {
                    *tmax = t;
                    *best = Some(Hit { t, prim, u, v });
                }
            }
            false
        }
    }

    /// The any-hit leaf test one triangle at a time; counts the tests.
    fn reference_any<'a>(
        tris: &'a [KTriangle],
        o: Vec3A,
        d: Vec3A,
        fused: bool,
        hit: &'a mut bool,
        tests: &'a mut usize,
    ) -> impl FnMut(u32, u32, &mut f32) -> bool + 'a {
        move |first, mut bits, tmax| {
            while bits != 0 {
                let prim = first + bits.trailing_zeros();
                bits &= bits - 1;
                *tests += 1;
                if intersect_triangle(&tris[prim as usize], tris[prim as usize].normal(), o, d, *tmax, fused).is_some()
                {
                    *hit = true;
                    return true;
                }
            }
            false
        }
    }

    fn rays(n: usize) -> Vec<(Vec3A, Vec3A)> {
        let mut rng = XorShift64(12345);
        (0..n)
            .map(|i| {
                let o = point(&mut rng, -1.5, 1.5);
                let mut d = point(&mut rng, -1.0, 1.0).normalize_or(Vec3A::X);
                // Axis-parallel and zero direction components too, of
                // either sign (-0 has a negative inverse).
                let zero = if i % 2 == 0 { 0.0 } else { -0.0 };
                match i % 5 {
                    0 => d = Vec3A::new(d.x, zero, d.z).normalize_or(Vec3A::Z),
                    1 => d = Vec3A::new(zero, -zero, d.z.signum()),
                    _ => {}
                }
                (o, d)
            })
            .collect()
    }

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

    #[test]
    fn simd_node_test_agrees_with_scalar() {
        let (nodes, _) = soup();
        for (o, d) in rays(300) {
            let ray = NodeRay::new(o, d);
            for node in &nodes {
                for tmax in [f32::INFINITY, 0.5, 1e-3] {
                    assert_eq!(child_hit_slots(node, &ray, tmax), child_hit_slots_scalar(node, &ray, tmax));
                }
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_node_test_agrees_with_baseline() {
        let Some(avx2) = Avx2::detect(false) else {
            eprintln!("no AVX2 and FMA on this CPU: nothing to compare");
            return;
        };
        let (nodes, _) = soup();
        let mut nonzero = 0;
        for (o, d) in rays(300) {
            let ray = NodeRay::new(o, d);
            for node in &nodes {
                for tmax in [f32::INFINITY, 0.5, 1e-3] {
                    let mask = SEPARATE.node_mask(node, &ray, tmax);
                    assert_eq!(avx2.node_mask(node, &ray, tmax), mask);
                    nonzero += (mask != 0) as u32;
                }
            }
        }
        // Both inner children and leaves are hit often enough to matter.
        assert!(nonzero > 1000, "{nonzero} nonzero masks");
    }

    /// Both block tests against the lane-by-lane definition, on every block
    /// of the soup, for several lane sets and ranges, and on a block whose
    /// lanes hold copies of one triangle (equal distances: the lowest lane).
    fn check_block_tests(test: impl RayTests) {
        let (_, mut tris) = soup();
        let copy = KTriangle { v0: [0.0, 0.0, 0.5, 0.0], e1: [1.0, 0.0, 0.0, 0.0], e2: [0.0, 1.0, 0.0, 0.0] };
        tris.truncate(tris.len() / 8 * 8);
        tris.extend([copy; 8]);
        let blocks = KTriangleBlock::pack(&tris);
        let mut hits = [0u32; 8];
        for (o, d) in rays(200).into_iter().chain([(Vec3A::new(0.2, 0.2, -1.0), Vec3A::Z)]) {
            for (b, block) in blocks.iter().enumerate() {
                for lanes in [0xff, 0x5a, 0xa5, 0x0f, 0xf0, 0x3c, 0x01, 0x80, 0x00] {
                    for tmax in [f32::INFINITY, 0.8, 1e-3] {
                        let mut want = None;
                        let fused = test.fused();
                        reference_closest(&tris, o, d, fused, &mut want)((b * 8) as u32, lanes, &mut { tmax });
                        let want = want.map(|h| (h.prim - (b * 8) as u32, h.t, h.u, h.v));
                        assert_eq!(test.closest_in_block(block, o, d, lanes, tmax), want, "block {b} lanes {lanes:#x}");
                        assert_eq!(test.any_in_block(block, o, d, lanes, tmax), want.is_some());
                        if let Some((lane, ..)) = want {
                            hits[lane as usize] += 1;
                        }
                    }
                }
            }
        }
        // Every lane wins sometimes; the copies resolve to their lowest lane.
        assert!(hits.iter().all(|&n| n >= 5) && hits.iter().sum::<u32>() > 300, "hits per lane {hits:?}");
        let o = Vec3A::new(0.2, 0.2, -1.0);
        let last = blocks.last().unwrap();
        assert_eq!(test.closest_in_block(last, o, Vec3A::Z, 0xf6, f32::INFINITY).map(|h| h.0), Some(1));
    }

    #[test]
    fn block_tests_answer_as_lane_by_lane() {
        check_with_every_ray_tests!(check_block_tests, "block tests");
    }

    /// A zero determinant misses with no test of its own (a ray in the
    /// triangle's plane, a triangle whose vertices lie on a line), and a
    /// tiny one is an ordinary hit (a triangle of 1e-12 on a side, whose
    /// determinant is about 1e-24), in the reference and in every block test.
    fn check_zero_determinants(test: impl RayTests) {
        let flat = KTriangle { v0: [1.0, 2.0, 3.0, 0.0], e1: [2.0, 0.0, 0.0, 0.0], e2: [0.0, 4.0, 0.0, 0.0] };
        let line = KTriangle { v0: [1.0, 2.0, 3.0, 0.0], e1: [2.0, 0.0, 0.0, 0.0], e2: [4.0, 0.0, 0.0, 0.0] };
        let tiny = KTriangle { v0: [0.0, 0.0, 3.0, 0.0], e1: [1e-12, 0.0, 0.0, 0.0], e2: [0.0, 1e-12, 0.0, 0.0] };
        let blocks = KTriangleBlock::pack(&[flat, line, tiny]);
        let (all, fused) = (0b111, test.fused());
        let misses = [
            (0, Vec3A::new(0.0, 2.5, 3.0), Vec3A::X),
            (0, Vec3A::new(1.5, 1.0, 3.0), Vec3A::new(0.6, 0.8, 0.0)),
            (1, Vec3A::new(2.0, 2.0, 5.0), -Vec3A::Z),
            (1, Vec3A::new(2.0, 2.0, 1.0), Vec3A::Z),
        ];
        for (lane, o, d) in misses {
            let tri = [flat, line][lane];
            assert_eq!(intersect_triangle(&tri, tri.normal(), o, d, f32::INFINITY, fused), None, "{o} {d}");
            assert_eq!(test.closest_in_block(&blocks[0], o, d, 1 << lane, f32::INFINITY), None, "{o} {d}");
            assert!(!test.any_in_block(&blocks[0], o, d, 1 << lane, f32::INFINITY), "{o} {d}");
        }
        let o = Vec3A::new(2.5e-13, 2.5e-13, 5.0);
        let (t, u, v) = intersect_triangle(&tiny, tiny.normal(), o, -Vec3A::Z, f32::INFINITY, fused).expect("a hit");
        assert!(tiny.normal()[2].abs() < 1e-20 && t == 2.0 && (u - 0.25).abs() < 1e-3 && (v - 0.25).abs() < 1e-3);
        assert_eq!(test.closest_in_block(&blocks[0], o, -Vec3A::Z, all, f32::INFINITY), Some((2, t, u, v)));
        assert!(test.any_in_block(&blocks[0], o, -Vec3A::Z, all, f32::INFINITY));
    }

    #[test]
    fn zero_determinants_miss_and_tiny_ones_hit() {
        check_with_every_ray_tests!(check_zero_determinants, "block tests");
    }

    /// Walks in turns with `test` and the block tests against the baseline
    /// node test walked alone with triangles tested one at a time.
    fn check_paired_walks(test: impl RayTests) {
        let (nodes, tris) = soup();
        let blocks = KTriangleBlock::pack(&tris);
        let rays = rays(2000);
        let (mut hits, mut blocked) = (0, 0);
        for pair in rays.chunks_exact(2) {
            let ((o, d), (so, sd)) = (pair[0], pair[1]);
            for range in [0.3, 2.0, f32::INFINITY] {
                let shadow = ShadowQuery { origin: so, dir: sd, tmax: range };
                let mut best = None;
                traverse(
                    SEPARATE,
                    &nodes,
                    &NodeRay::new(o, d),
                    &mut { f32::INFINITY },
                    reference_closest(&tris, o, d, test.fused(), &mut best),
                );
                let (mut any, mut tests) = (false, 0);
                let ray = NodeRay::new(so, sd);
                let reference = reference_any(&tris, so, sd, test.fused(), &mut any, &mut tests);
                traverse(SEPARATE, &nodes, &ray, &mut { range }, reference);
                assert_eq!(walk_pair(test, &nodes, &blocks, o, d, &shadow), (best, any), "rays {o} {d}, {so} {sd}");
                hits += best.is_some() as u32;
                blocked += any as u32;
            }
        }
        assert!(hits > 300 && blocked > 300, "{hits} hits, {blocked} blocked");
    }

    #[test]
    fn paired_walks_answer_as_single_ones() {
        check_with_every_ray_tests!(check_paired_walks, "walks");
    }

    /// The scans against their definition: the nearest hit among all
    /// triangles, the lowest primitive among equal distances (copies of one
    /// triangle in two blocks), padding lanes never tested (the last block's
    /// spare lanes hold a triangle every ray below hits).
    fn check_scans(test: impl RayTests) {
        let (_, mut tris) = soup();
        let copy = KTriangle { v0: [-0.5, -0.5, 0.5, 0.0], e1: [1.0, 0.0, 0.0, 0.0], e2: [0.0, 1.0, 0.0, 0.0] };
        // Copies at 3 and 4 (block 0) and 9 (block 1, lane 1: a lower lane
        // than the nearest, lowest primitive's), and past the range.
        tris.truncate(28);
        tris.splice(3..3, [copy; 2]);
        tris.insert(9, copy);
        tris.push(copy);
        let count = tris.len();
        assert_eq!(count % 8, 0);
        let mut blocks = KTriangleBlock::pack(&tris);
        let wall = KTriangle { v0: [-9.0, -9.0, -0.5, 0.0], e1: [30.0, 0.0, 0.0, 0.0], e2: [0.0, 30.0, 0.0, 0.0] };
        let spare = count - 3;
        blocks.last_mut().unwrap().set_lane(BLOCK_LANES - 3, &wall);
        let straight = (0..50).map(|i| (Vec3A::new(-0.4 + 0.016 * i as f32, 0.1, -2.0), Vec3A::Z));
        let (mut hits, mut copies) = (0, 0);
        for (o, d) in rays(2000).into_iter().chain(straight) {
            for tmax in [f32::INFINITY, 1.0, 1e-3] {
                let want = tris[..spare]
                    .iter()
                    .enumerate()
                    .filter_map(|(i, t)| {
                        intersect_triangle(t, t.normal(), o, d, tmax, test.fused()).map(|(t, u, v)| Hit {
                            t,
                            prim: i as u32,
                            u,
                            v,
                        })
                    })
                    .min_by(|a, b| a.t.total_cmp(&b.t).then(a.prim.cmp(&b.prim)));
                assert_eq!(test.scan_closest(&blocks, spare, o, d, tmax), want, "ray {o} {d} tmax {tmax}");
                assert_eq!(test.scan_any(&blocks, spare, o, d, tmax), want.is_some(), "ray {o} {d} tmax {tmax}");
                hits += want.is_some() as u32;
                copies += want.is_some_and(|h| h.prim == 3) as u32;
            }
        }
        assert!(hits > 250 && copies >= 40, "{hits} hits, {copies} on the first copy");
    }

    #[test]
    fn scans_find_the_nearest_lowest_triangle() {
        check_with_every_ray_tests!(check_scans, "scans");
    }

    #[test]
    fn traversal_finds_what_brute_force_finds() {
        let (nodes, tris) = soup();
        let (mut hits, mut blocked) = (0, 0);
        for (o, d) in rays(4000) {
            let ray = NodeRay::new(o, d);
            // Closest hit: the same triangle at the same distance, to the bit.
            let brute = tris
                .iter()
                .enumerate()
                .filter_map(|(i, t)| {
                    intersect_triangle(t, t.normal(), o, d, f32::INFINITY, false).map(|h| (h.0, i as u32))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let mut found = None;
            traverse(SEPARATE, &nodes, &ray, &mut { f32::INFINITY }, reference_closest(&tris, o, d, false, &mut found));
            assert_eq!(found.map(|f| f.t.to_bits()), brute.map(|b| b.0.to_bits()), "ray {o} {d}");
            hits += found.is_some() as u32;
            // Any hit within a shorter range: stops early, same answer.
            let range = 0.7;
            let brute_blocked = tris.iter().any(|t| intersect_triangle(t, t.normal(), o, d, range, false).is_some());
            let (mut any, mut tests) = (false, 0);
            traverse(SEPARATE, &nodes, &ray, &mut { range }, reference_any(&tris, o, d, false, &mut any, &mut tests));
            assert_eq!(any, brute_blocked, "shadow ray {o} {d}");
            blocked += any as u32;
            assert!(tests < tris.len() / 4, "{tests} triangle tests for one shadow ray");
        }
        // The soup is dense enough that both answers occur often.
        eprintln!("{hits} hits, {blocked} blocked");
        assert!(hits > 500 && hits < 3500, "{hits} of 4000 rays hit");
        assert!(blocked > 300 && blocked < 3500, "{blocked} of 4000 rays blocked");
    }
}
