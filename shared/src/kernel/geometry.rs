//! Hit points: position, normals, texture coordinates, and robust ray spawning.

use super::bvh::Hit;
use crate::layout::KernelGlobals;
use glam::{Vec2, Vec3A, Vec4};

/// What the integrator needs to know about a surface hit.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    pub p: Vec3A,
    /// Unit geometric normal on the front (counter-clockwise) side.
    pub ng: Vec3A,
    /// Unit interpolated shading normal, on the same side as `ng`.
    pub ns: Vec3A,
    pub uv: Vec2,
    pub material: u32,
    /// Whether the ray arrived on the front side.
    pub front: bool,
    /// Triangle area, for light pdfs.
    pub area: f32,
}

/// Fill in the surface at `hit` for a ray with direction `d`. `hit.prim` must
/// come from traversal of the same KernelGlobals (validated indices).
#[inline(always)]
pub fn surface_point(kg: &KernelGlobals<'_>, hit: &Hit, d: Vec3A) -> SurfacePoint {
    let prim = hit.prim as usize;
    let tri = kg.triangle(prim);
    let tv = &kg.tri_verts[prim];
    let v0 = Vec3A::from_vec4(Vec4::from_array(tri.v0));
    let e1 = Vec3A::from_vec4(Vec4::from_array(tri.e1));
    let e2 = Vec3A::from_vec4(Vec4::from_array(tri.e2));
    let (u, v) = (hit.u, hit.v);
    let w = 1.0 - u - v;
    let p = v0 + u * e1 + v * e2;
    let cross = e1.cross(e2);
    let len = cross.length();
    let ng = if len > 0.0 { cross / len } else { Vec3A::Z };
    let n = |i: usize| Vec3A::from_array(kg.normals[tv.v[i] as usize]);
    let mut ns = (w * n(0) + u * n(1) + v * n(2)).normalize_or_zero();
    if ns == Vec3A::ZERO {
        ns = ng;
    } else if ns.dot(ng) < 0.0 {
        ns = -ns;
    }
    let t = |i: usize| Vec2::from_array(kg.uvs[tv.v[i] as usize]);
    let uv = w * t(0) + u * t(1) + v * t(2);
    SurfacePoint { p, ng, ns, uv, material: tv.material, front: ng.dot(d) < 0.0, area: 0.5 * len }
}

/// Move a ray origin off the surface along `n` (the side the new ray leaves
/// on), by a few ulps far from the origin and a fixed distance near it.
/// After Wächter and Binder, "A Fast and Robust Method for Avoiding
/// Self-Intersection", Ray Tracing Gems (2019), chapter 6.
#[inline]
pub fn offset_ray_origin(p: Vec3A, n: Vec3A) -> Vec3A {
    const ORIGIN: f32 = 1.0 / 32.0;
    const FLOAT_SCALE: f32 = 1.0 / 65536.0;
    const INT_SCALE: f32 = 256.0;
    // Both candidates are computed and one selected: which applies changes
    // from ray to ray, and a branch on it would be mispredicted often.
    let nudge = |p: f32, n: f32| -> f32 {
        let near = p + FLOAT_SCALE * n;
        let of = (INT_SCALE * n) as i32;
        let of = if p < 0.0 { -of } else { of };
        let far = f32::from_bits((p.to_bits() as i32).wrapping_add(of) as u32);
        if p.abs() < ORIGIN {
            near
        } else {
            far
        }
    };
    Vec3A::new(nudge(p.x, n.x), nudge(p.y, n.y), nudge(p.z, n.z))
}
