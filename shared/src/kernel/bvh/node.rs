//! What the node test needs: a ray's inverse direction and octant
//! ([`NodeRay`], computed once per ray), a node's child planes as ray
//! distances, the scalar node test (one child at a time) and the turning
//! of hit child slots into traversal bits.
//!
//! The vector node tests (`sse2`, `avx2`) are built from these pieces and
//! must do the scalar test's operations in its order, so that all agree
//! bit for bit; nothing here reads triangles or keeps traversal state.
//! `sse2` and `avx2` test their node tests against the scalar one.

use crate::layout::CwBvhNode;
use glam::Vec3A;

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
    pub(super) origin: Vec3A,
    pub(super) inv_dir: Vec3A,
    /// The ray octant, inverted, in every byte (obvhs' `oct_inv4`): child
    /// slots are stored so that `slot ^ oct` visits children near to far.
    pub(super) oct_inv4: u32,
}

impl NodeRay {
    #[inline(always)]
    pub(super) fn new(origin: Vec3A, dir: Vec3A) -> NodeRay {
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
pub(super) fn node_axes(node: &CwBvhNode, ray: &NodeRay) -> ([f32; 3], [f32; 3]) {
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
pub(super) fn planes(node: &CwBvhNode) -> [(u64, u64); 3] {
    let pair = |lo: &[u8; 8], hi: &[u8; 8]| (u64::from_le_bytes(*lo), u64::from_le_bytes(*hi));
    [
        pair(&node.child_min_x, &node.child_max_x),
        pair(&node.child_min_y, &node.child_max_y),
        pair(&node.child_min_z, &node.child_max_z),
    ]
}

/// The same test one child at a time: the reference for the SIMD version
/// and the path on other targets. Same operations in the same order, so
/// the two agree bit for bit.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline(always)]
pub(super) fn child_hit_slots_scalar(node: &CwBvhNode, ray: &NodeRay, tmax: f32) -> u32 {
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

/// The traversal bits of the children whose slots are in `slots`: for an
/// inner child one bit at `24 + (slot ^ octant)` (its visiting priority), for
/// a leaf its triangles' bits below 24 (obvhs' `child_meta` encoding).
#[inline(always)]
pub(super) fn hit_mask(node: &CwBvhNode, ray: &NodeRay, mut slots: u32) -> u32 {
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
