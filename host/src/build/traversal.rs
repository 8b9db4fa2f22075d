//! Whether rays scan every triangle block instead of walking the tree: the
//! surface area heuristic the build step runs once per arena, recorded in
//! the integrator settings (`KIntegrator::scan_triangles`) so that the host
//! and the coprocessor trace alike.
//!
//! This is an estimate of cost, never of correctness: either answer gives
//! the same image (the kernel's scans and walks find the same hits, tested
//! in `phitrace_shared::kernel::bvh`). It reads the tree and the triangle
//! count only and must not look at the kernel's code paths or the CPU. Its
//! tests below check the two ends: a box that the tree cannot cull and a
//! spread that it culls well, plus the size limit and broken trees.

use glam::Vec3A;
use phitrace_shared::layout::{CwBvhNode, BLOCK_LANES};

/// The cost of a walk's visit to a node (its node test, the choice of the
/// next node, the stack) in block tests, for [`scan_pays`]. Calibrated on
/// the instruction counts of small scenes (docs/benchmarks.md).
pub const NODE_COST: f32 = 2.0;

/// Whether testing every ray against all `triangles` (in blocks of
/// eight) is expected to cost no more than walking the tree `nodes`: the
/// surface area heuristic's estimate of the walk (a child is reached with
/// the probability that its box is hit given its parent's is, the ratio of
/// their areas) against the scan's fixed count of block tests. Only small
/// scenes can pass: a tree over so few triangles culls almost nothing (the
/// Cornell box's 32 triangles fill 4 blocks, and its walls span the boxes
/// of all 3 nodes of its tree), and then the walk's node tests, stack and
/// dependent loads are pure overhead.
pub fn scan_pays(nodes: &[CwBvhNode], triangles: usize) -> bool {
    let blocks = triangles.div_ceil(BLOCK_LANES);
    // Past this many blocks the scan is not considered.
    const MAX_BLOCKS: usize = 16;
    if blocks > MAX_BLOCKS {
        return false;
    }
    let Some(root) = nodes.first() else { return true };
    let area = |lo: Vec3A, hi: Vec3A| {
        let e = (hi - lo).max(Vec3A::ZERO);
        e.x * e.y + e.y * e.z + e.z * e.x
    };
    let child_box = |node: &CwBvhNode, slot: usize| {
        let extent = |axis: usize| f32::from_bits(u32::from(node.e[axis]) << 23);
        let q = |planes: [&[u8; 8]; 3]| {
            Vec3A::new(f32::from(planes[0][slot]), f32::from(planes[1][slot]), f32::from(planes[2][slot]))
        };
        let scale = Vec3A::new(extent(0), extent(1), extent(2));
        let p = Vec3A::from(node.p);
        (
            p + q([&node.child_min_x, &node.child_min_y, &node.child_min_z]) * scale,
            p + q([&node.child_max_x, &node.child_max_y, &node.child_max_z]) * scale,
        )
    };
    // The root's box: all its children's.
    let (mut lo, mut hi) = (Vec3A::INFINITY, Vec3A::NEG_INFINITY);
    for slot in (0..8).filter(|&slot| root.child_meta[slot] != 0) {
        let (l, h) = child_box(root, slot);
        (lo, hi) = (lo.min(l), hi.max(h));
    }
    // Each node's share of the walk's expected cost: (node, its box's
    // area, the probability that the walk reaches it), depth first. A tree
    // visits each node once; more visits mean the nodes are not a tree.
    let mut cost = 0.0;
    let mut pending = vec![(0usize, area(lo, hi), 1.0f32)];
    let mut visits = 0;
    while let Some((index, outer, reach)) = pending.pop() {
        visits += 1;
        let Some(node) = nodes.get(index).filter(|_| visits <= nodes.len()) else { return false };
        cost += reach * NODE_COST;
        let mut miss_block = [1.0f32; MAX_BLOCKS];
        for slot in 0..8 {
            let meta = node.child_meta[slot];
            if meta == 0 {
                continue;
            }
            let (l, h) = child_box(node, slot);
            let hit = if outer > 0.0 { (area(l, h) / outer).clamp(0.0, 1.0) } else { 1.0 };
            if meta & 0x18 == 0x18 {
                let rank = u32::from(meta & 0x1f).saturating_sub(24);
                let below = u32::from(node.imask) & ((1u32 << rank) - 1);
                pending.push((node.child_base_idx as usize + below.count_ones() as usize, area(l, h), reach * hit));
            } else {
                let first = node.primitive_base_idx as usize + usize::from(meta & 0x1f);
                for tri in first..first + (meta >> 5).count_ones() as usize {
                    if let Some(miss) = miss_block.get_mut(tri / BLOCK_LANES) {
                        *miss *= 1.0 - hit;
                    }
                }
            }
        }
        cost += reach * miss_block.iter().map(|miss| 1.0 - miss).sum::<f32>();
    }
    blocks as f32 <= cost
}

#[cfg(test)]
mod tests {
    use super::*;
    use obvhs::triangle::Triangle;
    use phitrace_shared::sampling::XorShift64;

    /// A point in [lo, hi)^3.
    fn point(rng: &mut XorShift64, lo: f32, hi: f32) -> Vec3A {
        Vec3A::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * (hi - lo) + Vec3A::splat(lo)
    }

    /// A box of four walls around the origin: every child box spans the
    /// scene, so a walk culls nothing and the scan pays; a spread of small
    /// triangles far apart is culled well by its tree, so it does not.
    #[test]
    fn scan_pays_only_where_the_tree_culls_nothing() {
        let build = |tris: &[Triangle]| super::super::bvh::build_bvh(tris).unwrap().0;
        let quad = |a: [f32; 3], b: [f32; 3], c: [f32; 3], d: [f32; 3]| {
            [
                Triangle { v0: a.into(), v1: b.into(), v2: c.into() },
                Triangle { v0: a.into(), v1: c.into(), v2: d.into() },
            ]
        };
        let mut walls = Vec::new();
        walls.extend(quad([-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [1.0, -1.0, 1.0], [-1.0, -1.0, 1.0]));
        walls.extend(quad([-1.0, 1.0, -1.0], [1.0, 1.0, -1.0], [1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]));
        walls.extend(quad([-1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, 1.0, 1.0], [-1.0, -1.0, 1.0]));
        walls.extend(quad([1.0, -1.0, -1.0], [1.0, 1.0, -1.0], [1.0, 1.0, 1.0], [1.0, -1.0, 1.0]));
        let cw = build(&walls);
        assert!(scan_pays(&cw.nodes, walls.len()));
        let mut rng = XorShift64(7);
        let spread: Vec<Triangle> = (0..40)
            .map(|_| {
                let c = point(&mut rng, -10.0, 10.0);
                let (a, b) = (c + Vec3A::new(0.1, 0.0, 0.0), c + Vec3A::new(0.0, 0.1, 0.05));
                Triangle { v0: c, v1: a, v2: b }
            })
            .collect();
        let cw = build(&spread);
        assert!(cw.nodes.len() > 1 && !scan_pays(&cw.nodes, spread.len()));
        // Past the size limit nothing is scanned; without a tree, nothing is walked.
        assert!(!scan_pays(&[], 17 * BLOCK_LANES) && scan_pays(&[], 0));
        // Nodes that are not a tree (a child that is its own parent, a child
        // past the array) end the estimate: walked.
        let mut cyclic = build(&walls).nodes;
        cyclic.truncate(1);
        let root = &mut cyclic[0];
        (root.child_meta[0], root.imask, root.child_base_idx) = (0b0011_1000, 1, 0);
        assert!(!scan_pays(&cyclic, walls.len()));
        cyclic[0].child_base_idx = 5;
        assert!(!scan_pays(&cyclic, walls.len()));
    }
}
