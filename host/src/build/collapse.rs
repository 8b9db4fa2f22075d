//! A binary tree collapsed to eight-wide compressed nodes by Ylitie et
//! al.'s cost-optimal conversion ("Efficient Incoherent Ray Traversal on
//! GPUs Through Compressed Wide BVHs", 2017): node for node the tree of
//! obvhs' `bvh2_to_cwbvh` (tested below), in a seventh of its memory and
//! on every core.
//!
//! obvhs keeps a 56-byte decision per binary node and slot count (seven a
//! node: 290 MB for 2.6 M triangles, all written before use) and runs both
//! of its passes on one thread; the collapse was 40% of the BVH build.
//! Here:
//!
//! 1. the cost pass (bottom up) hands each subtree's seven costs to its
//!    parent by value and keeps, per binary node, only its seven
//!    decisions, a byte each: 8 bytes a node;
//! 2. the node pass (top down) converts disjoint subtrees on separate
//!    threads into arrays of their own and stitches them in the order one
//!    thread would have written them (in that order a subtree's
//!    descendants, and its primitives, are contiguous);
//!
//! and below the parallel levels both passes keep explicit stacks, so a
//! degenerate binary tree thousands of levels deep cannot overflow a
//! thread's stack.

use glam::{vec3a, Vec3A};
use obvhs::bvh2::Bvh2;
use obvhs::cwbvh::node::CwBvhNode;
use obvhs::cwbvh::CwBvh;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

/// Most primitives in one eight-wide leaf (the compressed node's limit).
pub const MAX_LEAF_PRIMITIVES: u32 = 3;

/// The conversion's cost of a primitive, relative to a node (obvhs').
const PRIM_COST: f32 = 0.3;

/// Binary levels of the cost pass, and eight-wide levels of the node pass,
/// split into parallel tasks (up to 256 and 64 of them).
const PARALLEL_COST_LEVELS: u32 = 8;
const PARALLEL_NODE_LEVELS: u32 = 2;

/// A decision, one byte: how a subtree given `i + 1` child slots uses them.
/// Bits 0-2: the slots given to the left child, less one; 3-5: the same for
/// the right (`NO_SPLIT` where the subtree is not split); 6-7: the kind.
/// An internal node given one slot becomes an eight-wide node of its own
/// (`INTERNAL`, its children sharing eight slots) or a leaf; given more, it
/// may hand them on to its children (`DISTRIBUTE`).
type Choice = u8;
const LEAF: u8 = 0;
const INTERNAL: u8 = 1;
const DISTRIBUTE: u8 = 2;
const NO_SPLIT: u8 = 7;

fn choice(kind: u8, left: u8, right: u8) -> Choice {
    kind << 6 | right << 3 | left
}

fn kind(c: Choice) -> u8 {
    c >> 6
}

/// What a subtree hands its parent: its cost given 1 to 7 slots, and its
/// primitive count.
#[derive(Clone, Copy)]
struct Costs {
    cost: [f32; 7],
    primitives: u32,
}

/// Why a tree cannot be collapsed.
#[derive(Debug, PartialEq)]
pub enum CollapseError {
    /// A leaf with other than one primitive (the builds make one each).
    LeafSize(u32),
    /// Areas overflow single precision: no split has a finite cost.
    NonFinite,
}

impl std::fmt::Display for CollapseError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CollapseError::LeafSize(n) => write!(f, "a binary leaf holds {n} primitives, not 1"),
            CollapseError::NonFinite => write!(f, "the scene's bounding boxes have areas beyond single precision"),
        }
    }
}

/// The eight-wide tree of `bvh2` (leaves of one primitive each), children
/// ordered by the octant of the ray that visits them first.
pub fn collapse(bvh2: &Bvh2) -> Result<CwBvh, CollapseError> {
    if bvh2.nodes.is_empty() {
        return Ok(CwBvh::default());
    }
    let tree = Collapse { bvh2, choices: (0..bvh2.nodes.len()).map(|_| AtomicU64::new(0)).collect() };
    tree.costs_parallel(0, PARALLEL_COST_LEVELS)?;
    let part = tree.nodes_parallel(0, PARALLEL_NODE_LEVELS);
    Ok(CwBvh {
        nodes: part.nodes,
        primitive_indices: part.primitives,
        total_aabb: *bvh2.nodes[0].aabb(),
        exact_node_aabbs: None,
        uses_spatial_splits: bvh2.uses_spatial_splits,
    })
}

struct Collapse<'a> {
    bvh2: &'a Bvh2,
    /// Per binary node, its seven decisions (byte `i`: given `i + 1`
    /// slots). Each written by one task, read after all have joined.
    choices: Vec<AtomicU64>,
}

/// Up to eight items (an eight-wide node's children), kept on the stack.
#[derive(Clone, Copy, Default)]
struct Eight<T> {
    items: [T; 8],
    len: usize,
}

impl<T: Copy> Eight<T> {
    fn push(&mut self, item: T) {
        self.items[self.len] = item;
        self.len += 1;
    }

    fn as_slice(&self) -> &[T] {
        &self.items[..self.len]
    }
}

/// A subtree's eight-wide nodes (its root first) and primitives, indices
/// counted from the subtree's own start.
struct Part {
    nodes: Vec<CwBvhNode>,
    primitives: Vec<u32>,
}

impl Collapse<'_> {
    fn is_leaf(&self, n: usize) -> bool {
        self.bvh2.nodes[n].is_leaf()
    }

    fn first_child(&self, n: usize) -> usize {
        self.bvh2.nodes[n].first_index as usize
    }

    /// Decision `i` of binary node `n` (a leaf is a leaf however many
    /// slots it is given).
    fn choice(&self, n: usize, i: usize) -> Choice {
        if self.is_leaf(n) {
            return choice(LEAF, 0, 0);
        }
        (self.choices[n].load(Ordering::Relaxed) >> (8 * i)) as u8
    }

    /// A leaf's costs.
    fn leaf_costs(&self, n: usize) -> Result<Costs, CollapseError> {
        let node = &self.bvh2.nodes[n];
        if node.prim_count != 1 {
            return Err(CollapseError::LeafSize(node.prim_count));
        }
        let cost = node.aabb().half_area() * node.prim_count as f32 * PRIM_COST;
        Ok(Costs { cost: [cost; 7], primitives: node.prim_count })
    }

    /// Internal node `n`'s costs from its children's, its decisions
    /// recorded.
    fn internal_costs(&self, n: usize, l: &Costs, r: &Costs) -> Result<Costs, CollapseError> {
        let half_area = self.bvh2.nodes[n].aabb().half_area();
        let primitives = l.primitives + r.primitives;
        let mut cost = [0.0f32; 7];
        let mut choices = [0u8; 7];
        // One slot: a leaf, or a node whose eight slots the children share.
        let cost_leaf =
            if primitives <= MAX_LEAF_PRIMITIVES { primitives as f32 * half_area * PRIM_COST } else { f32::INFINITY };
        let (mut best, mut left) = (f32::INFINITY, NO_SPLIT);
        for k in 0..7 {
            let c = l.cost[k] + r.cost[6 - k];
            if c < best {
                (best, left) = (c, k as u8);
            }
        }
        let right = if left == NO_SPLIT { NO_SPLIT } else { 6 - left };
        let cost_internal = best + half_area;
        if cost_leaf < cost_internal {
            (cost[0], choices[0]) = (cost_leaf, choice(LEAF, left, right));
        } else if left == NO_SPLIT {
            return Err(CollapseError::NonFinite);
        } else {
            (cost[0], choices[0]) = (cost_internal, choice(INTERNAL, left, right));
        }
        // Two to seven slots: as with one less, or shared by the children.
        for i in 1..7 {
            let (mut best, mut left) = (cost[i - 1], NO_SPLIT);
            for k in 0..i {
                let c = l.cost[k] + r.cost[i - k - 1];
                if c < best {
                    (best, left) = (c, k as u8);
                }
            }
            (cost[i], choices[i]) = if left == NO_SPLIT {
                (cost[i - 1], choices[i - 1])
            } else {
                (best, choice(DISTRIBUTE, left, i as u8 - left - 1))
            };
        }
        let packed = choices.iter().rev().fold(0u64, |p, &c| p << 8 | c as u64);
        self.choices[n].store(packed, Ordering::Relaxed);
        Ok(Costs { cost, primitives })
    }

    /// The cost pass over the subtree of `n`, its top `levels` levels in
    /// parallel.
    fn costs_parallel(&self, n: usize, levels: u32) -> Result<Costs, CollapseError> {
        if levels == 0 || self.is_leaf(n) {
            return self.costs_serial(n);
        }
        let first = self.first_child(n);
        let (l, r) =
            rayon::join(|| self.costs_parallel(first, levels - 1), || self.costs_parallel(first + 1, levels - 1));
        self.internal_costs(n, &l?, &r?)
    }

    /// The cost pass over the subtree of `n`, post-order with a stack.
    fn costs_serial(&self, n: usize) -> Result<Costs, CollapseError> {
        let mut todo = vec![(n, false)];
        let mut done: Vec<Costs> = Vec::new();
        while let Some((n, children_done)) = todo.pop() {
            if self.is_leaf(n) {
                done.push(self.leaf_costs(n)?);
            } else if children_done {
                let (r, l) = (done.pop(), done.pop());
                let (Some(l), Some(r)) = (l, r) else { unreachable!("two results per internal node") };
                done.push(self.internal_costs(n, &l, &r)?);
            } else {
                let first = self.first_child(n);
                todo.extend([(n, true), (first + 1, false), (first, false)]);
            }
        }
        Ok(done.pop().expect("one result for the subtree"))
    }

    /// The binary nodes that become the children of the eight-wide node
    /// made from `n` given `i + 1` slots.
    fn children(&self, n: usize, i: usize, out: &mut Eight<usize>) {
        if self.is_leaf(n) {
            out.push(n);
            return;
        }
        let c = self.choice(n, i);
        let first = self.first_child(n);
        for (child, slots) in [(first, c & 7), (first + 1, c >> 3 & 7)] {
            if kind(self.choice(child, slots as usize)) == DISTRIBUTE {
                self.children(child, slots as usize, out);
            } else {
                out.push(child);
            }
        }
    }

    /// The children in the slots of their octants: slot `s` holds the
    /// child whose centre lies furthest along the diagonal of octant `s`
    /// (greedy assignment, cheapest first; among equal costs the first
    /// child, then the first slot).
    fn order_children(&self, n: usize, children: &[usize]) -> [Option<usize>; 8] {
        let centre = |m: usize| self.bvh2.nodes[m].aabb().center();
        let p = centre(n);
        // Pair (child c, slot s) at 8 c + s; f32::MAX where there is no
        // child, and once the child or the slot is taken: never picked.
        let mut cost = [f32::MAX; 64];
        for (costs, &child) in cost.chunks_exact_mut(8).zip(children) {
            let v = centre(child) - p;
            for (s, cost) in costs.iter_mut().enumerate() {
                let sign = |bit: usize| if s & bit != 0 { -1.0 } else { 1.0 };
                *cost = vec3a(sign(0b100), sign(0b010), sign(0b001)).dot(v);
            }
        }
        let mut slots = [None; 8];
        for _ in children {
            // The cheapest pair, the first of equals: a minimum without
            // branches (NaN is never below it), then its first position.
            let cheapest = cost.iter().fold(f32::MAX, |m, &c| if c < m { c } else { m });
            if cheapest == f32::MAX {
                break;
            }
            let Some(pair) = cost.iter().position(|&c| c == cheapest) else { break };
            let (c, s) = (pair / 8, pair % 8);
            slots[s] = Some(children[c]);
            cost[8 * c..8 * c + 8].fill(f32::MAX);
            for row in cost.chunks_exact_mut(8) {
                row[s] = f32::MAX;
            }
        }
        assert_eq!(slots.iter().flatten().count(), children.len(), "eight slots for at most eight children");
        slots
    }

    /// The primitives of the subtree of `n`, left to right.
    fn push_primitives(&self, n: usize, out: &mut Vec<u32>) -> u32 {
        let node = &self.bvh2.nodes[n];
        if node.is_leaf() {
            out.push(self.bvh2.primitive_indices[node.first_index as usize]);
            return node.prim_count;
        }
        self.push_primitives(node.first_index as usize, out) + self.push_primitives(node.first_index as usize + 1, out)
    }

    /// Fills eight-wide node `n8` of `part` from binary node `n2`: appends
    /// its block of internal children to `part.nodes` and its leaves'
    /// primitives to `part.primitives`, and returns its internal children
    /// (their node indices, their binary nodes) in slot order.
    fn fill_node(&self, n8: usize, n2: usize, part: &mut Part) -> Eight<(usize, usize)> {
        let aabb = self.bvh2.nodes[n2].aabb();
        let mut node = CwBvhNode { p: aabb.min.into(), ..Default::default() };
        // The children's boxes quantized in steps of a power of two.
        let e = ((aabb.max - aabb.min).max(Vec3A::splat(1e-20)) * (1.0 / 255.0)).log2().ceil().exp2();
        let rcp_e = 1.0 / e;
        node.e = e.to_array().map(|c| (c.to_bits() >> 23) as u8);
        let mut children = Eight::default();
        self.children(n2, 0, &mut children);
        let slots = self.order_children(n2, children.as_slice());
        node.primitive_base_idx = part.primitives.len() as u32;
        node.child_base_idx = part.nodes.len() as u32;
        let mut internal = Eight::default();
        let mut primitives = 0u32;
        for (i, child) in slots.iter().enumerate() {
            let Some(child) = *child else { continue };
            let b = self.bvh2.nodes[child].aabb();
            let lo = ((b.min - aabb.min) * rcp_e).floor().clamp(Vec3A::ZERO, Vec3A::splat(255.0));
            let hi = ((b.max - aabb.min) * rcp_e).ceil().clamp(Vec3A::ZERO, Vec3A::splat(255.0));
            (node.child_min_x[i], node.child_min_y[i], node.child_min_z[i]) = (lo.x as u8, lo.y as u8, lo.z as u8);
            (node.child_max_x[i], node.child_max_y[i], node.child_max_z[i]) = (hi.x as u8, hi.y as u8, hi.z as u8);
            if kind(self.choice(child, 0)) == INTERNAL {
                node.imask |= 1 << i;
                node.child_meta[i] = (24 + i as u8) | 0b0010_0000;
                internal.push((node.child_base_idx as usize + internal.len, child));
            } else {
                // A leaf: its offset, and its count in unary in the top bits.
                let count = self.push_primitives(child, &mut part.primitives);
                node.child_meta[i] = primitives as u8 | [0, 0b0010_0000, 0b0110_0000, 0b1110_0000][count as usize];
                primitives += count;
            }
        }
        part.nodes.resize(part.nodes.len() + internal.len, CwBvhNode::default());
        part.nodes[n8] = node;
        internal
    }

    /// The subtree of binary node `n` as a part of its own, its top
    /// `levels` eight-wide levels in parallel.
    fn nodes_parallel(&self, n: usize, levels: u32) -> Part {
        if levels == 0 {
            return self.nodes_serial(n);
        }
        let mut part = Part { nodes: vec![CwBvhNode::default()], primitives: Vec::new() };
        let internal = self.fill_node(0, n, &mut part);
        let parts: Vec<Part> =
            internal.as_slice().par_iter().map(|&(_, child)| self.nodes_parallel(child, levels - 1)).collect();
        for (&(n8, _), sub) in internal.as_slice().iter().zip(parts) {
            // The sub-part's root goes to its slot in the block; the rest
            // follows what is there, as one thread would have placed it.
            let (node_offset, primitive_offset) = (part.nodes.len() as u32 - 1, part.primitives.len() as u32);
            let shift = |mut node: CwBvhNode| {
                node.child_base_idx += node_offset;
                node.primitive_base_idx += primitive_offset;
                node
            };
            part.nodes[n8] = shift(sub.nodes[0]);
            part.nodes.extend(sub.nodes[1..].iter().map(|&node| shift(node)));
            part.primitives.extend_from_slice(&sub.primitives);
        }
        part
    }

    /// The subtree of binary node `n` as a part of its own, depth first
    /// with a stack.
    fn nodes_serial(&self, n: usize) -> Part {
        let mut part = Part { nodes: vec![CwBvhNode::default()], primitives: Vec::new() };
        let mut todo = vec![(0, n)];
        while let Some((n8, n2)) = todo.pop() {
            let internal = self.fill_node(n8, n2, &mut part);
            todo.extend(internal.as_slice().iter().rev());
        }
        part
    }
}

#[cfg(test)]
mod tests {
    use super::super::bvh::ploc_tree;
    use super::*;
    use obvhs::aabb::Aabb;
    use obvhs::bvh2::node::Bvh2Node;
    use obvhs::cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh;
    use obvhs::triangle::Triangle;

    fn random_triangles(n: usize, seed: u64) -> Vec<Triangle> {
        let mut state = seed;
        let mut next = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        (0..n)
            .map(|_| {
                let c = vec3a(next(), next(), next()) * 100.0;
                let mut corner = || c + vec3a(next(), next(), next()) * 2.0;
                Triangle { v0: corner(), v1: corner(), v2: corner() }
            })
            .collect()
    }

    #[test]
    fn the_same_tree_as_obvhs() {
        for (n, seed) in [(1, 1), (2, 2), (3, 3), (9, 4), (100, 5), (5_000, 6), (60_000, 7)] {
            let bvh2 = ploc_tree(&random_triangles(n, seed));
            let ours = collapse(&bvh2).unwrap();
            let theirs = bvh2_to_cwbvh(&bvh2, MAX_LEAF_PRIMITIVES, true, false);
            assert_eq!(ours.nodes.len(), theirs.nodes.len(), "{n} triangles");
            assert!(ours.nodes == theirs.nodes, "{n} triangles: nodes differ");
            assert_eq!(ours.primitive_indices, theirs.primitive_indices, "{n} triangles");
            assert_eq!(ours.total_aabb, theirs.total_aabb);
        }
    }

    #[test]
    fn equal_costs_pick_children_and_slots_as_obvhs_does() {
        // Small triangles at the corners of nested cubes, each twice: the
        // children's centres lie symmetrically, so many assignments tie.
        let mut tris = Vec::new();
        for scale in [1.0, 2.0, 4.0, 8.0] {
            for corner in 0..8 {
                let bit = |b: usize| if corner & b != 0 { scale } else { -scale };
                let c = vec3a(bit(4), bit(2), bit(1));
                let t = Triangle { v0: c, v1: c + vec3a(0.01, 0.0, 0.0), v2: c + vec3a(0.0, 0.01, 0.0) };
                tris.extend([t, t]);
            }
        }
        let bvh2 = ploc_tree(&tris);
        let ours = collapse(&bvh2).unwrap();
        let theirs = bvh2_to_cwbvh(&bvh2, MAX_LEAF_PRIMITIVES, true, false);
        assert!(ours.nodes == theirs.nodes, "nodes differ");
        assert_eq!(ours.primitive_indices, theirs.primitive_indices);
    }

    /// A binary tree `n` levels deep: at each level a leaf and the rest.
    fn list_tree(n: usize) -> Bvh2 {
        let tris = random_triangles(n, 8);
        let mut nodes = vec![Bvh2Node::default(); 2 * n - 1];
        let mut rest = Aabb::empty();
        for j in (0..n).rev() {
            let leaf = Bvh2Node { aabb: tris[j].aabb(), prim_count: 1, first_index: j as u32, ..Default::default() };
            rest = rest.union(&leaf.aabb);
            if j == n - 1 {
                nodes[2 * j] = leaf;
            } else {
                nodes[2 * j + 1] = leaf;
                nodes[2 * j] =
                    Bvh2Node { aabb: rest, prim_count: 0, first_index: 2 * j as u32 + 1, ..Default::default() };
            }
        }
        Bvh2 { nodes, primitive_indices: (0..n as u32).collect(), ..Default::default() }
    }

    #[test]
    fn list_deep_binary_trees_collapse_without_recursion() {
        let bvh2 = list_tree(2_000);
        let ours = collapse(&bvh2).unwrap();
        let theirs = bvh2_to_cwbvh(&bvh2, MAX_LEAF_PRIMITIVES, true, false);
        assert!(ours.nodes == theirs.nodes && ours.primitive_indices == theirs.primitive_indices);
        // 300,000 levels: every pass keeps its own stack, not the thread's.
        let n = 300_000;
        let mut seen = collapse(&list_tree(n)).unwrap().primitive_indices;
        seen.sort_unstable();
        assert_eq!(seen, (0..n as u32).collect::<Vec<_>>());
    }

    #[test]
    fn leaves_of_several_primitives_and_huge_areas_are_refused() {
        let mut bvh2 = ploc_tree(&random_triangles(10, 9));
        let leaf = bvh2.nodes.iter().position(|n| n.is_leaf()).unwrap();
        bvh2.nodes[leaf].prim_count = 2;
        assert_eq!(collapse(&bvh2).unwrap_err(), CollapseError::LeafSize(2));
        let huge = random_triangles(10, 10)
            .into_iter()
            .map(|t| Triangle { v0: t.v0 * 1e30, v1: t.v1 * 1e30, v2: t.v2 * 1e30 })
            .collect::<Vec<_>>();
        assert_eq!(collapse(&ploc_tree(&huge)).unwrap_err(), CollapseError::NonFinite);
    }
}
