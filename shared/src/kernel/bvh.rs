//! Closest-hit and any-hit traversal of the obvhs CWBVH stored in the arena.
//!
//! The node arrays are read in place; obvhs' `traverse!` macro needs only a
//! value with a `nodes` field. Triangles are stored in BVH primitive order,
//! so a leaf's primitive id is the triangle index.

use crate::layout::{KTriangle, KernelGlobals};
use glam::{UVec2, Vec3A, Vec4};
use obvhs::cwbvh::{node::CwBvhNode, Traversal};
use obvhs::ray::Ray;
use obvhs::traverse;

/// A ray-triangle intersection: distance and barycentrics of v1 and v2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub prim: u32,
    pub u: f32,
    pub v: f32,
}

struct Nodes<'a> {
    nodes: &'a [CwBvhNode],
}

/// Möller-Trumbore, two-sided; hits with t in (0, tmax).
#[inline(always)]
fn intersect_triangle(tri: &KTriangle, o: Vec3A, d: Vec3A, tmax: f32) -> Option<(f32, f32, f32)> {
    let v0 = Vec3A::from_vec4(Vec4::from_array(tri.v0));
    let e1 = Vec3A::from_vec4(Vec4::from_array(tri.e1));
    let e2 = Vec3A::from_vec4(Vec4::from_array(tri.e2));
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-20 {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - v0;
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(q) * inv;
    (t > 0.0 && t < tmax).then_some((t, u, v))
}

/// The closest hit along o + t d for t in (0, tmax).
#[inline]
pub fn intersect_closest(kg: &KernelGlobals<'_>, o: Vec3A, d: Vec3A, tmax: f32) -> Option<Hit> {
    if kg.bvh_nodes.is_empty() {
        return None;
    }
    let bvh = Nodes { nodes: kg.bvh_nodes };
    let mut ray = Ray::new(o, d, 0.0, tmax);
    let mut state = Traversal::default();
    state.reinit(ray.direction);
    let mut node: &CwBvhNode;
    let mut best = None;
    traverse!(bvh, node, state, node.intersect_ray(&ray, state.oct_inv4), {
        let prim = state.primitive_id;
        if let Some(tri) = kg.triangles.get(prim as usize) {
            if let Some((t, u, v)) = intersect_triangle(tri, o, d, ray.tmax) {
                ray.tmax = t;
                best = Some(Hit { t, prim, u, v });
            }
        }
    });
    best
}

/// Whether anything blocks o + t d for t in (0, tmax).
#[inline]
pub fn occluded(kg: &KernelGlobals<'_>, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
    if kg.bvh_nodes.is_empty() {
        return false;
    }
    let bvh = Nodes { nodes: kg.bvh_nodes };
    let ray = Ray::new(o, d, 0.0, tmax);
    let mut state = Traversal::default();
    state.reinit(ray.direction);
    let mut node: &CwBvhNode;
    let mut hit = false;
    'traversal: {
        traverse!(bvh, node, state, node.intersect_ray(&ray, state.oct_inv4), {
            let prim = state.primitive_id as usize;
            if let Some(tri) = kg.triangles.get(prim) {
                if intersect_triangle(tri, o, d, tmax).is_some() {
                    hit = true;
                    break 'traversal;
                }
            }
        });
    }
    hit
}
