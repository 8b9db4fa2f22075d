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
//! depth by [`MAX_BVH_DEPTH`](crate::arena::MAX_BVH_DEPTH), the size of the traversal stack.
//!
//! A scene so small that its tree culls nothing (the host decides when it
//! builds the arena, by a surface area heuristic, and records it there) is
//! not walked: every ray tests all its blocks (`scan_closest`, `scan_any`).
//!
//! The triangle test's cross and dot products are fused multiply-adds or
//! separate operations as the arena says (`fused_triangle_test`); the
//! baseline, which has no fused instruction, tests a fused arena's blocks
//! lane by lane through the exact emulation of [`crate::fused`].
//!
//! One part per file: `triangle` (the reference triangle test, its two
//! arithmetics, the lane-by-lane block tests), `node` (what a node test
//! needs of a ray and of a node, the scalar node test), `sse2` (the
//! baseline [`RayTests`]), `avx2` (the AVX2 and FMA ones), `walk` (the
//! resumable walk and the leaf tests), `query` (the questions the kernel
//! asks: closest hit, occlusion, rays in pairs and fours, scans). This file
//! holds what they share: [`Hit`] and the [`RayTests`] interface.
//!
//! Nothing here shades, samples or allocates: a query reads the arena's
//! nodes and blocks and answers with a hit or a bit. Every implementation
//! of [`RayTests`] must give the same answers, to the bit, as the
//! lane-by-lane definition (`tests.rs`, for every implementation this CPU
//! runs); each file's tests check its own part, and `tests/kernel.rs`
//! renders with every instruction set and compares the bits.

#[cfg(target_arch = "x86_64")]
mod avx2;
mod node;
mod query;
mod sse2;
#[cfg(test)]
mod tests;
mod triangle;
mod walk;

#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::Avx2;
pub(crate) use node::NodeRay;
pub(crate) use query::{fused, intersect_closest_with, occluded_with, scanned, trace_pair, trace_two, ShadowQuery};
pub use query::{intersect_closest, occluded};
pub(crate) use sse2::Baseline;

use crate::layout::{CwBvhNode, KTriangleBlock, BLOCK_LANES};
use glam::Vec3A;

/// A ray-triangle intersection: distance and barycentrics of v1 and v2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub prim: u32,
    pub u: f32,
    pub v: f32,
}

/// How a ray is tested against a node (the child slots it meets, turned
/// into traversal bits, `node::hit_mask`) and against the triangles of a block.
/// Every implementation gives the same answers and bits for the same
/// triangle arithmetic ([`RayTests::fused`]); the kernel is instantiated
/// once per implementation.
pub(crate) trait RayTests: Copy {
    /// Whether the triangle tests use fused multiply-adds (the arena's
    /// `fused_triangle_test`, `triangle::intersect_triangle`); what the tests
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
    /// block by block until one does. Not written once with `scan_closest`
    /// over [`Query::block`]: that cost the baseline kernel 28% more instructions
    /// on the Cornell box (50% with fused arithmetic).
    #[inline(always)]
    fn scan_any(self, blocks: &[KTriangleBlock], count: usize, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
        blocks.iter().enumerate().any(|(b, block)| self.any_in_block(block, o, d, block_lanes(count, b), tmax))
    }
}

/// What a ray asks of the triangles it reaches: the nearest hit
/// ([`Closest`]) or whether there is any ([`Any`], answered by the first).
/// The leaf tests are written once over it; the two queries differ only in
/// what a block test keeps and whether it ends the search.
pub(crate) trait Query: Copy {
    /// What the query keeps: the nearest hit so far, or whether one was found.
    type Found: Copy;

    /// Test `lanes` of `block` (block `index` of the scene) for t in (0,
    /// `tmax`) and keep what is found in `found` (a nearer hit shrinks
    /// `tmax`). True when the query is answered, so the search stops.
    #[allow(clippy::too_many_arguments)]
    fn block(
        self,
        test: impl RayTests,
        block: &KTriangleBlock,
        index: usize,
        o: Vec3A,
        d: Vec3A,
        lanes: u32,
        tmax: &mut f32,
        found: &mut Self::Found,
    ) -> bool;

    /// The query over all `count` triangles of `blocks`, scanned:
    /// [`RayTests::scan_closest`] or [`RayTests::scan_any`].
    fn scan(
        self,
        test: impl RayTests,
        blocks: &[KTriangleBlock],
        count: usize,
        o: Vec3A,
        d: Vec3A,
        tmax: f32,
    ) -> Self::Found;
}

/// The closest hit: every block reached is tested, and the nearest hit
/// kept, the lowest lane among equal distances.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Closest;

/// Whether anything blocks the ray: the search stops at the first hit.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Any;

impl Query for Closest {
    type Found = Option<Hit>;

    #[inline(always)]
    fn scan(
        self,
        test: impl RayTests,
        blocks: &[KTriangleBlock],
        count: usize,
        o: Vec3A,
        d: Vec3A,
        tmax: f32,
    ) -> Option<Hit> {
        test.scan_closest(blocks, count, o, d, tmax)
    }

    #[inline(always)]
    fn block(
        self,
        test: impl RayTests,
        block: &KTriangleBlock,
        index: usize,
        o: Vec3A,
        d: Vec3A,
        lanes: u32,
        tmax: &mut f32,
        found: &mut Option<Hit>,
    ) -> bool {
        if let Some((lane, t, u, v)) = test.closest_in_block(block, o, d, lanes, *tmax) {
            *tmax = t;
            *found = Some(Hit { t, prim: (index * BLOCK_LANES) as u32 + lane, u, v });
        }
        false
    }
}

impl Query for Any {
    type Found = bool;

    #[inline(always)]
    fn scan(self, test: impl RayTests, blocks: &[KTriangleBlock], count: usize, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
        test.scan_any(blocks, count, o, d, tmax)
    }

    #[inline(always)]
    fn block(
        self,
        test: impl RayTests,
        block: &KTriangleBlock,
        _index: usize,
        o: Vec3A,
        d: Vec3A,
        lanes: u32,
        tmax: &mut f32,
        found: &mut bool,
    ) -> bool {
        *found = test.any_in_block(block, o, d, lanes, *tmax);
        *found
    }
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
