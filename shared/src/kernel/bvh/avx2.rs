//! The AVX2 and FMA [`RayTests`]: all eight children of a node in one
//! vector, the traversal bits built in the vector too, all eight triangles
//! of a block at once (fused multiply-adds for fused arenas), and the scans
//! of every block that keep each lane's nearest hit until one reduction at
//! the end. Compiled only for x86_64; the [`Avx2`] token that calls it
//! exists only once the CPU has reported AVX2 and FMA.
//!
//! Every test here must give the bits of the scalar definitions
//! (`node::child_hit_slots_scalar`, `triangle::intersect_triangle`): the
//! same operations per lane in the same order. The node test is checked
//! against the baseline here; the block tests and scans against the
//! lane-by-lane definition in `tests.rs`.

use super::node::{node_axes, planes, NodeRay};
use super::{Hit, RayTests};
use crate::layout::{CwBvhNode, KTriangleBlock, BLOCK_LANES};
use glam::Vec3A;

/// The AVX2 tests: all eight children of a node in one vector, and the
/// traversal bits built in the vector too (a variable shift per child and
/// an OR across lanes instead of a loop over the hit children); all eight
/// triangles of a block at once, with FMA's fused multiply-adds for fused
/// tests. A value of this type exists only on a CPU with AVX2 and FMA
/// ([`Avx2::detect`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx2 {
    fused: bool,
}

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
macro_rules! with_fused {
    ($token:expr, $f:ident($($arg:expr),*)) => {
        if $token.fused { $f::<true>($($arg),*) } else { $f::<false>($($arg),*) }
    };
}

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

/// `triangle::intersect_triangle` for the eight triangles of `block`: t, u, v and
/// the hit bits. The same operations per lane in the same order as there
/// (`triangle::cross` and `triangle::dot`, or with `FUSED`
/// `triangle::fused_cross` and `triangle::fused_dot`), so the same values and bits.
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
#[derive(Clone, Copy)]
struct RayV {
    o: [core::arch::x86_64::__m256; 3],
    d: [core::arch::x86_64::__m256; 3],
}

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
    // `cross` and `dot`: x = a.y b.z - a.z b.y (and so on), a . b = (x x' + y y') + z z';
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

/// [`RayTests::scan_closest`] with AVX2: each lane keeps the nearest hit of its
/// triangles (the first among equal distances, so the lowest block), and
/// one reduction at the end picks the nearest, lowest primitive among
/// equal distances: the same hit as the scan block by block.
///
/// Kept out of line (as is [`scan_any_avx2`]): inlined into the path loop,
/// the block loop's registers depend on the code around it, and an
/// unrelated change there once moved its accumulators to the stack and
/// cost a quarter of the frame's time; out of line it compiles the same
/// whatever the caller, for a few instructions of call per scan.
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

/// [`RayTests::scan_any`] with AVX2. Its block loop is not shared with
/// [`scan_closest_avx2`]: through one loop taking a closure, the closest
/// scan took 4.7% more instructions on the Cornell box.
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

/// `node::hit_mask` of the node test (`node::child_hit_slots_scalar`) with eight lanes: the same
/// operations per child in the same order (`vmaxps`/`vminps` and an
/// ordered less-or-equal compare, as `maxps`/`minps`/`cmpleps`), so the
/// same bits.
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

#[cfg(test)]
mod tests {
    use super::super::tests::{rays, soup, SEPARATE};
    use super::*;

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
}
