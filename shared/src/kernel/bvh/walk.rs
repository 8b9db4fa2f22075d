//! One ray's walk through the CWBVH, resumable a node at a time ([`Walk`]),
//! so that independent rays can be walked in turns, and the leaf tests
//! that answer a closest-hit or an any-hit query on the blocks a walk
//! reaches.
//!
//! A walk reads the arena's nodes and nothing else; the node and block
//! tests come from the [`RayTests`] it is given, the triangles from the
//! leaf test. It must never read a stack slot it has not written, nor
//! grow past [`MAX_BVH_DEPTH`] (the arena's validation bounds the depth).
//! Its tests check a walk against testing every triangle; `query` checks
//! walks in turns against walks alone.

use super::node::NodeRay;
use super::{Query, RayTests};
use crate::arena::MAX_BVH_DEPTH;
use crate::layout::{CwBvhNode, KTriangleBlock, BLOCK_LANES};
use core::mem::MaybeUninit;
use glam::Vec3A;

/// One ray's walk through the BVH, resumable a node at a time, so that two
/// independent rays can be walked in turns (`trace_pair`).
///
/// A group is (first index, bits): node groups carry child bits in the top
/// byte and the parent's inner-child mask below; triangle groups carry
/// triangle bits. Each level pushes at most one group.
pub(super) struct Walk<'s> {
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
pub(super) type Stack = [MaybeUninit<(u32, u32)>; MAX_BVH_DEPTH as usize];

/// A stack to lend a walk.
pub(super) const FRESH_STACK: Stack = [const { MaybeUninit::uninit() }; MAX_BVH_DEPTH as usize];

impl<'s> Walk<'s> {
    #[inline(always)]
    pub(super) fn new(nodes: &[CwBvhNode], stack: &'s mut Stack) -> Walk<'s> {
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
    pub(super) fn step(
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
pub(super) fn traverse(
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

/// The leaf test of query `q`: the blocks of each leaf group reached, in
/// order, until the query is answered; what is found goes to `found`.
#[inline(always)]
pub(super) fn leaf<'a, Q: Query + 'a>(
    q: Q,
    test: impl RayTests + 'a,
    blocks: &'a [KTriangleBlock],
    o: Vec3A,
    d: Vec3A,
    found: &'a mut Q::Found,
) -> impl FnMut(u32, u32, &mut f32) -> bool + 'a {
    move |first, bits, tmax| {
        for_each_block(first, bits, |block, lanes| q.block(test, &blocks[block], block, o, d, lanes, tmax, found))
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{rays, reference_any, reference_closest, soup, SEPARATE};
    use super::super::triangle::intersect_triangle;
    use super::*;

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
