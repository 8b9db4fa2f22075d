//! The questions the kernel asks of the scene's triangles: the closest hit
//! of a ray, whether a shadow ray is blocked, a ray and a shadow ray walked
//! in turns, two paths' rays and shadow rays walked in turns, and the scans
//! that replace the walk in scenes too small for the tree to cull.
//!
//! Every answer is exactly that of a single ray walked alone (or scanned):
//! walking in turns changes when the loads happen, never what is found.
//! Nothing here shades or keeps state between queries. Its tests check the
//! paired walks against single ones; `tests/kernel.rs` the public queries.

use super::node::NodeRay;
use super::sse2::Baseline;
use super::walk::{leaf, traverse, Walk, FRESH_STACK};
use super::{Any, Closest, Hit, Query, RayTests};
use crate::layout::{CwBvhNode, KTriangleBlock, KernelGlobals};
use glam::Vec3A;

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

/// Query `q` by scanning the scene's triangles: [`RayTests::scan_closest`]
/// or [`RayTests::scan_any`].
#[inline(always)]
fn scan<Q: Query>(q: Q, test: impl RayTests, kg: &KernelGlobals<'_>, o: Vec3A, d: Vec3A, tmax: f32) -> Q::Found {
    q.scan(test, kg.triangle_blocks, kg.triangle_count(), o, d, tmax)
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

/// [`intersect_closest`] with a chosen node test. It and [`occluded_with`]
/// stay two functions: written once over [`Query`], the x86-64-v3 one-path
/// loop took 0.7% more instructions on tatra and 0.85% on the Cornell box.
#[inline(always)]
pub(crate) fn intersect_closest_with(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    o: Vec3A,
    d: Vec3A,
    tmax: f32,
) -> Option<Hit> {
    if scanned(kg) {
        return scan(Closest, test, kg, o, d, tmax);
    }
    let mut best = None;
    let mut t_best = tmax;
    traverse(
        test,
        kg.bvh_nodes,
        &NodeRay::new(o, d),
        &mut t_best,
        leaf(Closest, test, kg.triangle_blocks, o, d, &mut best),
    );
    best
}

/// [`occluded`] with a chosen node test.
#[inline(always)]
pub(crate) fn occluded_with(test: impl RayTests, kg: &KernelGlobals<'_>, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
    if scanned(kg) {
        return scan(Any, test, kg, o, d, tmax);
    }
    let mut hit = false;
    let mut t_max = tmax;
    traverse(test, kg.bvh_nodes, &NodeRay::new(o, d), &mut t_max, leaf(Any, test, kg.triangle_blocks, o, d, &mut hit));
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
            scan(Closest, test, kg, o, d, f32::INFINITY),
            scan(Any, test, kg, shadow.origin, shadow.dir, shadow.tmax),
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
        let mut leaf_a = leaf(Closest, test, tris, o, d, &mut best);
        let mut leaf_b = leaf(Any, test, tris, shadow.origin, shadow.dir, &mut blocked);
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
    let blocked = shadow.is_some_and(|s| scan(Any, test, kg, s.origin, s.dir, s.tmax));
    (scan(Closest, test, kg, o, d, f32::INFINITY), blocked)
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
        let mut leaf_0 = leaf(Closest, test, tris, a.0, a.1, &mut best_a);
        let mut leaf_1 = leaf(Closest, test, tris, b.0, b.1, &mut best_b);
        let mut leaf_2 = leaf(Any, test, tris, sa.origin, sa.dir, &mut blocked_a);
        let mut leaf_3 = leaf(Any, test, tris, sb.origin, sb.dir, &mut blocked_b);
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
    use super::super::tests::{check_with_every_ray_tests, rays, reference_any, reference_closest, soup, SEPARATE};
    use super::*;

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
}
