//! The baseline [`RayTests`]: what every CPU of the target runs. On
//! x86_64 that is SSE2: four children of a node, or four triangles of a
//! block, per vector; elsewhere the scalar tests of `node` and `triangle`.
//! SSE2 has no fused multiply-add, so a fused arena's blocks go lane by
//! lane through the exact emulation (`triangle`'s lane tests).
//!
//! Every function here must give the scalar definition's bits: the same
//! operations per lane in the same order, `maxps`/`minps` semantics for
//! NaN and signed zeros. The node test is checked against the scalar one
//! here; the block tests against the lane-by-lane definition in `tests.rs`.

#[cfg(not(target_arch = "x86_64"))]
use super::node::child_hit_slots_scalar;
use super::node::{hit_mask, NodeRay};
#[cfg(target_arch = "x86_64")]
use super::node::{node_axes, planes};
use super::triangle::in_block_lanes;
use super::RayTests;
#[cfg(target_arch = "x86_64")]
use crate::layout::BLOCK_LANES;
use crate::layout::{CwBvhNode, KTriangleBlock};
use glam::Vec3A;

/// The baseline tests: SSE2 on x86_64 (four children, or four triangles of
/// a block, per vector), scalar elsewhere. SSE2 has no fused multiply-add:
/// fused triangle tests go one lane at a time through [`mul_add`](crate::fused::mul_add) (the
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
        in_block_lanes::<false>(block, o, d, lanes, tmax, self.fused)
    }

    #[inline(always)]
    fn any_in_block(self, block: &KTriangleBlock, o: Vec3A, d: Vec3A, lanes: u32, tmax: f32) -> bool {
        #[cfg(target_arch = "x86_64")]
        if !self.fused {
            return block_hits_sse2(block, o, d, lanes, tmax).3 & lanes != 0;
        }
        in_block_lanes::<true>(block, o, d, lanes, tmax, self.fused).is_some()
    }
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

#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn child_hit_slots(node: &CwBvhNode, ray: &NodeRay, tmax: f32) -> u32 {
    child_hit_slots_scalar(node, ray, tmax)
}

/// `triangle::intersect_triangle` for the eight triangles of `block` with SSE2,
/// four lanes per vector: t, u, v (lanes 0-3 in the first vector of each
/// pair) and the hit bits. The operations of `avx2::block_hits_avx2` in the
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

#[cfg(test)]
mod tests {
    use super::super::node::child_hit_slots_scalar;
    use super::super::tests::{rays, soup};
    use super::*;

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
}
