//! What every [`RayTests`] implementation must answer, checked for each
//! one this CPU runs: the block tests against the lane-by-lane
//! definition, zero determinants, and the scans; and the fixtures the
//! other files' tests share (a triangle soup with its tree, rays, the
//! one-triangle-at-a-time leaf tests).
//!
//! Fixtures only build data; they must not depend on the implementation
//! under test, or the tests would compare it with itself.

use super::sse2::Baseline;
use super::triangle::intersect_triangle;
use super::{Hit, RayTests};
use crate::layout::{CwBvhNode, KTriangle, KTriangleBlock, BLOCK_LANES};
use crate::sampling::XorShift64;
use glam::Vec3A;
use obvhs::{cwbvh::builder::build_cwbvh_from_tris, triangle::Triangle, BvhBuildParams};

/// Runs `$check` with the baseline tests and, where this CPU has AVX2
/// and FMA, with the AVX2 ones (`$what` names what goes unchecked
/// without them), for both triangle arithmetics.
macro_rules! check_with_every_ray_tests {
    ($check:ident, $what:literal) => {{
        for fused in [false, true] {
            $check($crate::kernel::bvh::Baseline { fused });
            #[cfg(target_arch = "x86_64")]
            match $crate::kernel::bvh::Avx2::detect(fused) {
                Some(avx2) => $check(avx2),
                None => eprintln!(concat!("no AVX2 and FMA on this CPU: the AVX2 ", $what, " are not checked")),
            }
        }
    }};
}
pub(super) use check_with_every_ray_tests;

/// The baseline tests with separate multiplications and additions.
pub(super) const SEPARATE: Baseline = Baseline { fused: false };

/// A point in [lo, hi)^3.
pub(super) fn point(rng: &mut XorShift64, lo: f32, hi: f32) -> Vec3A {
    Vec3A::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * (hi - lo) + Vec3A::splat(lo)
}

/// A soup of small triangles in [-1, 1]^3, a few big ones across it and
/// some axis-aligned ones (flat boxes), in BVH primitive order.
pub(super) fn soup() -> (Vec<CwBvhNode>, Vec<KTriangle>) {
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
pub(super) fn reference_closest<'a>(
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
pub(super) fn reference_any<'a>(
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
            if intersect_triangle(&tris[prim as usize], tris[prim as usize].normal(), o, d, *tmax, fused).is_some() {
                *hit = true;
                return true;
            }
        }
        false
    }
}

pub(super) fn rays(n: usize) -> Vec<(Vec3A, Vec3A)> {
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
