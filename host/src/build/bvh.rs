//! The BVH of a scene's triangles, with a bound on the work whatever the
//! input: obvhs' PLOC build (a binary tree by locally-ordered clustering,
//! improved by reinsertion, collapsed to eight-wide nodes by Ylitie et al.'s
//! cost-optimal conversion in [`super::collapse`]), or, for input that PLOC
//! handles badly, a top-down median-split build collapsed the same way.
//!
//! PLOC merges, in each pass, the pairs of clusters that are each other's
//! cheapest partner. Where many triangles have the same bounding box
//! (coincident copies) or boxes nested in one another (the long slivers of
//! a huge polygon's fan, a pile of overlapping triangles), partners tie,
//! few pairs agree per pass, and the passes, each over every cluster left,
//! become as many as the triangles: quadratic time (20,000 identical faces
//! took 27 s) and a tree as deep as a list (deeper than the kernel's
//! traversal stack, so the arena is refused). So, before building:
//!
//! - the overlap of the triangles' boxes, their summed half areas over the
//!   scene box's, is at most [`MAX_OVERLAP`] (real scenes: below a hundred;
//!   n overlapping triangles: about n), and
//! - no more than [`MAX_COINCIDENT`] triangles share one bounding box
//!   (counted in a fixed-size hash table: O(n), a few megabytes);
//!
//! otherwise, and whenever a PLOC tree is deeper than the traversal stack
//! (a smaller cluster of copies), the median-split build is used: O(n log n)
//! time, depth at most log2(n) + 1 binary levels. Inputs that pass the
//! checks keep exactly the PLOC tree (and so their images' bits). The
//! remaining quadratic case is a cluster of k nested triangles inside an
//! otherwise ordinary scene, which costs O(k^2) on top: the importers
//! bound polygons (OBJ: 4096 corners), which is where such clusters come
//! from. Tested in `tests/import.rs` (degenerate OBJ files build and render).

use super::collapse::{collapse, CollapseError};
use obvhs::aabb::Aabb;
use obvhs::bvh2::node::Bvh2Node;
use obvhs::bvh2::reinsertion::ReinsertionOptimizer;
use obvhs::bvh2::Bvh2;
use obvhs::cwbvh::CwBvh;
use obvhs::ploc::PlocBuilder;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;
use phitrace_shared::arena::MAX_BVH_DEPTH;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU32, Ordering};

/// Largest overlap (summed triangle box half areas over the scene box's)
/// given to PLOC.
pub const MAX_OVERLAP: f64 = 1024.0;

/// Most triangles sharing one bounding box given to PLOC.
pub const MAX_COINCIDENT: u32 = 1000;

/// Scenes of at most this many triangles get obvhs' slow preset: see
/// [`bvh_params`].
pub const CAREFUL_BVH_TRIANGLES: usize = 1 << 17;

/// Which build made a scene's tree, and why.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum BvhBuilder {
    /// PLOC (obvhs), for every ordinary scene.
    #[default]
    Ploc,
    /// The median-split build, for input PLOC handles badly.
    MedianSplit { reason: String },
}

/// The build for `triangles` triangles. Small scenes get obvhs' slow
/// preset without its pre-splits (which would list a triangle in several
/// leaves; the arena wants each once): a wider PLOC search and more
/// reinsertion, about 1.7x the medium build's time, which below
/// [`CAREFUL_BVH_TRIANGLES`] is tens of milliseconds, for a tree the kernel
/// walks faster (the Cornell box about 10%, 70k-triangle scenes about 1%).
/// Larger scenes keep the medium preset: for tatra (1.35 M triangles) the
/// careful build takes 1.6 s instead of 1.0 s and renders 2% faster, which
/// pays only at high sample counts.
pub fn bvh_params(triangles: usize) -> BvhBuildParams {
    if triangles <= CAREFUL_BVH_TRIANGLES {
        BvhBuildParams { pre_split: false, ..BvhBuildParams::slow_build() }
    } else {
        BvhBuildParams::medium_build()
    }
}

/// The eight-wide BVH of `tris` and the build that made it, or why there
/// is none (boxes whose areas overflow single precision).
pub fn build_bvh(tris: &[Triangle]) -> Result<(CwBvh, BvhBuilder), CollapseError> {
    // 1. Input PLOC would handle badly goes to the median split at once.
    if let Some(reason) = degenerate(tris) {
        return Ok((median_split(tris)?, BvhBuilder::MedianSplit { reason }));
    }
    // 2. PLOC and reinsertion (obvhs), as every ordinary scene has it.
    let bvh2 = ploc_tree(tris);
    let cw = collapse(&bvh2)?;
    drop(bvh2);
    // 3. A tree too deep for the traversal stack is built again.
    let depth = depth(&cw);
    if depth > MAX_BVH_DEPTH {
        let reason = format!("the clustered tree was {depth} levels deep (triangles with coincident or nested boxes)");
        return Ok((median_split(tris)?, BvhBuilder::MedianSplit { reason }));
    }
    Ok((cw, BvhBuilder::Ploc))
}

/// The binary tree of `tris` by PLOC, improved by reinsertion, with the
/// parameters of [`bvh_params`].
pub(super) fn ploc_tree(tris: &[Triangle]) -> Bvh2 {
    let params = bvh_params(tris.len());
    let indices = (0..tris.len() as u32).collect();
    let mut bvh2 = PlocBuilder::with_capacity(tris.len()).build(
        params.ploc_search_distance,
        tris,
        indices,
        params.sort_precision,
        params.search_depth_threshold,
    );
    ReinsertionOptimizer::default().run(&mut bvh2, params.reinsertion_batch_ratio, None);
    bvh2
}

/// Why `tris` should not go to PLOC, if it should not. On every core: the
/// counts are atomic, and chunks of a fixed size are summed in order, so
/// the answer does not depend on the threads.
fn degenerate(tris: &[Triangle]) -> Option<String> {
    // Counts of triangles per bounding box, by a hash of the box's bits.
    let buckets = (tris.len() / 4).next_power_of_two().clamp(1 << 16, 1 << 24);
    let counts: Vec<AtomicU32> = (0..buckets).map(|_| AtomicU32::new(0)).collect();
    let chunks: Vec<(Aabb, f64, u32)> = tris
        .par_chunks(1 << 16)
        .map(|chunk| {
            let (mut scene, mut summed, mut most) = (Aabb::empty(), 0.0f64, 0u32);
            for b in chunk.iter().map(Triangle::aabb) {
                scene = scene.union(&b);
                summed += b.half_area() as f64;
                let bits = [b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z].map(f32::to_bits);
                let hash =
                    bits.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &v| (h ^ v as u64).wrapping_mul(0x100_0000_01b3));
                let c = counts[(hash >> 40) as usize & (buckets - 1)].fetch_add(1, Ordering::Relaxed) + 1;
                most = most.max(c);
            }
            (scene, summed, most)
        })
        .collect();
    let (mut scene, mut summed, mut most) = (Aabb::empty(), 0.0f64, 0u32);
    for (s, sum, m) in chunks {
        (scene, summed, most) = (scene.union(&s), summed + sum, most.max(m));
    }
    let overlap = summed / (scene.half_area() as f64).max(f64::MIN_POSITIVE);
    if overlap > MAX_OVERLAP {
        return Some(format!("the triangles' boxes overlap {overlap:.0}-fold"));
    }
    (most > MAX_COINCIDENT).then(|| format!("up to {most} triangles share one bounding box"))
}

/// The depth of an eight-wide tree (children follow their parents).
fn depth(cw: &CwBvh) -> u32 {
    let mut depth = vec![0u32; cw.nodes.len()];
    let mut deepest = 0;
    if let Some(d) = depth.first_mut() {
        *d = 1;
    }
    for (i, n) in cw.nodes.iter().enumerate() {
        deepest = deepest.max(depth[i]);
        let (base, child) = (n.child_base_idx as usize, depth[i] + 1);
        for d in depth.iter_mut().skip(base).take(n.imask.count_ones() as usize) {
            *d = (*d).max(child);
        }
    }
    deepest
}

/// A binary tree by median splits (on the longest axis of the centroids'
/// bounds; by index order where the centroids coincide), one triangle per
/// leaf, collapsed to eight-wide nodes like the PLOC tree.
fn median_split(tris: &[Triangle]) -> Result<CwBvh, CollapseError> {
    let boxes: Vec<Aabb> = tris.iter().map(Triangle::aabb).collect();
    let centres: Vec<[f32; 3]> = boxes.iter().map(|b| b.center().to_array()).collect();
    let mut order: Vec<u32> = (0..tris.len() as u32).collect();
    let mut nodes = vec![Bvh2Node::default(); (2 * tris.len()).saturating_sub(1).max(1)];
    let mut next = 1;
    // (node, first, end) ranges of `order`, children always after parents.
    let mut work = vec![(0usize, 0usize, tris.len())];
    while let Some((node, first, end)) = work.pop() {
        let range = &mut order[first..end];
        let bounds = range.iter().fold(Aabb::empty(), |a, &i| a.union(&boxes[i as usize]));
        if end - first == 1 {
            nodes[node] = Bvh2Node { aabb: bounds, prim_count: 1, first_index: first as u32, ..Default::default() };
            continue;
        }
        let (lo, hi) = range.iter().fold(([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]), |(lo, hi), &i| {
            let c = centres[i as usize];
            (std::array::from_fn(|k| lo[k].min(c[k])), std::array::from_fn(|k| hi[k].max(c[k])))
        });
        let axis = (0..3).max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b]))).unwrap_or(0);
        let mid = range.len() / 2;
        if hi[axis] > lo[axis] {
            range.select_nth_unstable_by(mid, |&a, &b| {
                centres[a as usize][axis].total_cmp(&centres[b as usize][axis]).then(a.cmp(&b))
            });
        }
        nodes[node] = Bvh2Node { aabb: bounds, prim_count: 0, first_index: next as u32, ..Default::default() };
        work.push((next, first, first + mid));
        work.push((next + 1, first + mid, end));
        next += 2;
    }
    let bvh2 = Bvh2 { nodes, primitive_indices: order, children_are_ordered_after_parents: true, ..Default::default() };
    collapse(&bvh2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3A;

    fn tri(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> Triangle {
        Triangle { v0: Vec3A::from(a), v1: Vec3A::from(b), v2: Vec3A::from(c) }
    }

    /// Every triangle in exactly one leaf, within the traversal stack.
    fn check(cw: &CwBvh, n: usize) {
        let mut seen = cw.primitive_indices.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..n as u32).collect::<Vec<_>>());
        assert!(depth(cw) <= MAX_BVH_DEPTH, "depth {}", depth(cw));
    }

    #[test]
    fn coincident_and_nested_triangles_get_a_shallow_tree() {
        let same: Vec<Triangle> = (0..20_000).map(|_| tri([0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])).collect();
        let (cw, builder) = build_bvh(&same).unwrap();
        assert!(matches!(&builder, BvhBuilder::MedianSplit { reason } if reason.contains("overlap")), "{builder:?}");
        check(&cw, same.len());
        // A fan of slivers from one corner of a circle.
        let n = 20_000;
        let p = |i: usize| {
            let a = std::f32::consts::TAU * i as f32 / n as f32;
            [a.cos(), a.sin(), 0.0]
        };
        let fan: Vec<Triangle> = (1..n - 1).map(|i| tri(p(0), p(i), p(i + 1))).collect();
        let (cw, builder) = build_bvh(&fan).unwrap();
        assert!(matches!(builder, BvhBuilder::MedianSplit { .. }), "{builder:?}");
        check(&cw, fan.len());
    }

    #[test]
    fn a_cluster_of_copies_in_an_ordinary_scene_is_caught() {
        // A grid of small triangles, with one of them copied 1,500 times.
        let mut tris: Vec<Triangle> = (0..10_000)
            .map(|i| {
                let (x, y) = ((i % 100) as f32, (i / 100) as f32);
                tri([x, y, 0.0], [x + 0.9, y, 0.0], [x, y + 0.9, 0.0])
            })
            .collect();
        tris.extend((0..1_500).map(|_| tri([5.0, 5.0, 0.0], [5.9, 5.0, 0.0], [5.0, 5.9, 0.0])));
        let (cw, builder) = build_bvh(&tris).unwrap();
        assert!(matches!(&builder, BvhBuilder::MedianSplit { reason } if reason.contains("share")), "{builder:?}");
        check(&cw, tris.len());
        // Without the copies it is an ordinary scene, built by PLOC.
        tris.truncate(10_000);
        let (cw, builder) = build_bvh(&tris).unwrap();
        assert_eq!(builder, BvhBuilder::Ploc);
        check(&cw, tris.len());
    }

    #[test]
    fn a_few_copies_too_deep_for_ploc_are_built_again() {
        let mut tris: Vec<Triangle> = (0..2_000)
            .map(|i| {
                let (x, y) = ((i % 50) as f32, (i / 50) as f32);
                tri([x, y, 0.0], [x + 0.9, y, 0.0], [x, y + 0.9, 0.0])
            })
            .collect();
        tris.extend((0..300).map(|_| tri([5.0, 5.0, 0.0], [5.9, 5.0, 0.0], [5.0, 5.9, 0.0])));
        let (cw, builder) = build_bvh(&tris).unwrap();
        assert!(
            matches!(&builder, BvhBuilder::MedianSplit { reason } if reason.contains("levels deep")),
            "{builder:?}"
        );
        check(&cw, tris.len());
    }
}
