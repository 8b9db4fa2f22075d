//! Primitive mesh builders for the procedural built-in scenes.
//!
//! Every builder returns a [`Mesh`] in metres, centred on the origin in a
//! canonical orientation (axes of revolution along +y) and with counter-clockwise
//! winding seen from outside; place it with [`transform`]. Closed shapes are
//! watertight in position; [`sphere_grid`], [`torus_grid`], [`tube`] and
//! [`icosphere`] are also welded (one vertex per surface point, no uvs), which
//! suits displacement and area-weighted normals.
//!
//! Parametric convention shared by the builders: for a surface `P(u, v)` the
//! quad `(u, v) .. (u + du, v + dv)` is split into triangles whose normal is
//! along `dP/du x dP/dv`, so a parametrisation must make that cross product
//! point outward.

use std::collections::HashMap;
use std::f32::consts::{PI, TAU};

use glam::{Affine3A, Mat3, Vec2, Vec3, Vec3A};

use crate::scene::Mesh;

fn mesh(name: &str, material: u32) -> Mesh {
    Mesh { name: name.to_string(), material, ..Mesh::default() }
}

/// Triangles of a `nu x nv` quad grid whose vertex `(i, j)` is `base + i + j * row`.
fn push_quads(indices: &mut Vec<[u32; 3]>, base: u32, nu: u32, nv: u32, row: u32) {
    for j in 0..nv {
        for i in 0..nu {
            let a = base + i + j * row;
            let b = a + 1;
            let c = a + row;
            let d = c + 1;
            indices.push([a, b, d]);
            indices.push([a, d, c]);
        }
    }
}

/// A point of a surface of revolution's profile: radius and height, outward
/// normal in the (radial, y) plane, and the texture v of that profile point.
#[derive(Clone, Copy)]
struct ProfilePoint {
    r: f32,
    y: f32,
    n: Vec2,
    v: f32,
}

/// Revolves `profile` (listed from bottom to top) around +y with `segments`
/// columns, duplicating the seam for the uvs. Profile points with `r == 0` are
/// poles (one vertex per segment so each triangle gets its own u); a profile
/// step between two coincident points is a crease and produces no triangles.
fn lathe(name: &str, profile: &[ProfilePoint], segments: u32, material: u32) -> Mesh {
    let segments = segments.max(3);
    let cols = segments + 1;
    let mut m = mesh(name, material);
    let n = profile.len() * cols as usize;
    m.positions.reserve(n);
    let mut normals = Vec::with_capacity(n);
    let mut uvs = Vec::with_capacity(n);
    for p in profile {
        for i in 0..cols {
            let pole = p.r == 0.0;
            let u = if pole {
                // The last pole column is unused; keep its u in range.
                ((i as f32 + 0.5) / segments as f32).min(1.0)
            } else {
                i as f32 / segments as f32
            };
            // Azimuth runs so that dP/du x dP/dv points outward (see module doc).
            let (s, c) = (TAU * u).sin_cos();
            let dir = Vec3::new(c, 0.0, -s);
            m.positions.push(dir * p.r + Vec3::Y * p.y);
            normals.push((dir * p.n.x + Vec3::Y * p.n.y).normalize());
            uvs.push(Vec2::new(u, 1.0 - p.v));
        }
    }
    for (k, w) in profile.windows(2).enumerate() {
        let (lo, hi) = (w[0], w[1]);
        if lo.r == hi.r && lo.y == hi.y {
            continue;
        }
        let base = k as u32 * cols;
        for i in 0..segments {
            let a = base + i;
            let (b, c) = (a + 1, a + cols);
            let d = c + 1;
            if lo.r == 0.0 {
                m.indices.push([a, d, c]);
            } else if hi.r == 0.0 {
                m.indices.push([a, b, c]);
            } else {
                m.indices.push([a, b, d]);
                m.indices.push([a, d, c]);
            }
        }
    }
    m.normals = Some(normals);
    m.uvs = Some(uvs);
    m
}

/// A UV sphere of `radius` with `segments` columns and `rings` rows
/// (`2 * segments * (rings - 1)` triangles); uv u around +y, v = 0 at the top.
pub fn uv_sphere(radius: f32, segments: u32, rings: u32, material: u32) -> Mesh {
    let rings = rings.max(2);
    let profile: Vec<ProfilePoint> = (0..=rings)
        .map(|j| {
            let v = j as f32 / rings as f32;
            let (s, c) = (PI * v).sin_cos();
            let r = if j == 0 || j == rings { 0.0 } else { s };
            ProfilePoint { r: radius * r, y: -radius * c, n: Vec2::new(r, -c), v }
        })
        .collect();
    lathe("sphere", &profile, segments, material)
}

/// A geodesic sphere of `radius`: an icosahedron subdivided `subdivisions`
/// times (`20 * 4^subdivisions` triangles). Welded, so it has no uvs.
pub fn icosphere(radius: f32, subdivisions: u32, material: u32) -> Mesh {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut pos: Vec<Vec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
    .collect();
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions.min(10) {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::with_capacity(tris.len() * 3 / 2);
        let mut next = Vec::with_capacity(tris.len() * 4);
        let mut midpoint = |a: u32, b: u32, pos: &mut Vec<Vec3>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                pos.push((pos[a as usize] + pos[b as usize]).normalize());
                pos.len() as u32 - 1
            })
        };
        for &[a, b, c] in &tris {
            let ab = midpoint(a, b, &mut pos);
            let bc = midpoint(b, c, &mut pos);
            let ca = midpoint(c, a, &mut pos);
            next.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        tris = next;
    }
    let mut m = mesh("icosphere", material);
    m.positions = pos.iter().map(|&p| p * radius).collect();
    m.normals = Some(pos);
    m.indices = tris;
    m
}

/// An axis-aligned box with half extents `half`: 24 vertices with per-face
/// normals, 12 triangles, each face mapped to the whole [0, 1]^2 uv square.
pub fn cuboid(half: Vec3, material: u32) -> Mesh {
    let mut m = mesh("box", material);
    let mut normals = Vec::with_capacity(24);
    let mut uvs = Vec::with_capacity(24);
    for axis in 0..3 {
        for sign in [1.0f32, -1.0] {
            let n = Vec3::AXES[axis] * sign;
            // (t, b, n) right-handed, so t x b = n gives CCW seen from outside.
            let t = Vec3::AXES[(axis + 1) % 3] * sign;
            let b = n.cross(t);
            let base = m.positions.len() as u32;
            for (s, r) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                m.positions.push((n + t * s + b * r) * half);
                normals.push(n);
                uvs.push(Vec2::new(0.5 + 0.5 * s, 0.5 - 0.5 * r));
            }
            m.indices.push([base, base + 1, base + 2]);
            m.indices.push([base, base + 2, base + 3]);
        }
    }
    m.normals = Some(normals);
    m.uvs = Some(uvs);
    m
}

/// A closed cylinder along y from `-half_height` to `half_height`, with flat
/// caps (sharp edges, `4 * segments` triangles).
pub fn cylinder(radius: f32, half_height: f32, segments: u32, material: u32) -> Mesh {
    let (h, r) = (half_height, radius);
    let down = Vec2::new(0.0, -1.0);
    let side = Vec2::new(1.0, 0.0);
    let up = Vec2::new(0.0, 1.0);
    let p = |r, y, n, v| ProfilePoint { r, y, n, v };
    let profile = [
        p(0.0, -h, down, 0.0),
        p(r, -h, down, 0.25),
        p(r, -h, side, 0.25),
        p(r, h, side, 0.75),
        p(r, h, up, 0.75),
        p(0.0, h, up, 1.0),
    ];
    lathe("cylinder", &profile, segments, material)
}

/// A capsule along y: a cylinder of `radius` from `-half_length` to
/// `half_length` closed by hemispheres; `rings` rows per hemisphere.
pub fn capsule(radius: f32, half_length: f32, segments: u32, rings: u32, material: u32) -> Mesh {
    let rings = rings.max(1);
    let total = 2.0 * half_length + PI * radius;
    let mut profile = Vec::with_capacity(2 * rings as usize + 2);
    for (centre, start) in [(-half_length, -PI / 2.0), (half_length, 0.0)] {
        for j in 0..=rings {
            let a = start + PI / 2.0 * j as f32 / rings as f32;
            let (s, c) = a.sin_cos();
            let r = if a.abs() >= PI / 2.0 - 1e-6 { 0.0 } else { c };
            let y = centre + radius * s;
            profile.push(ProfilePoint {
                r: radius * r,
                y,
                n: Vec2::new(r, s),
                v: (y + half_length + radius * 0.5 * PI) / total,
            });
        }
    }
    lathe("capsule", &profile, segments, material)
}

/// A torus around +y: ring radius `major`, tube radius `minor`
/// (`2 * major_segments * minor_segments` triangles); uv u along the ring,
/// v around the tube.
pub fn torus(major: f32, minor: f32, major_segments: u32, minor_segments: u32, material: u32) -> Mesh {
    let (nu, nv) = (major_segments.max(3), minor_segments.max(3));
    let n = ((nu + 1) * (nv + 1)) as usize;
    let mut m = mesh("torus", material);
    m.positions.reserve(n);
    let mut normals = Vec::with_capacity(n);
    let mut uvs = Vec::with_capacity(n);
    for j in 0..=nv {
        let v = j as f32 / nv as f32;
        let (st, ct) = (TAU * v).sin_cos();
        for i in 0..=nu {
            let u = i as f32 / nu as f32;
            let (sp, cp) = (TAU * u).sin_cos();
            let radial = Vec3::new(cp, 0.0, -sp);
            let normal = radial * ct + Vec3::Y * st;
            m.positions.push(radial * major + normal * minor);
            normals.push(normal);
            uvs.push(Vec2::new(u, v));
        }
    }
    push_quads(&mut m.indices, 0, nu, nv, nu + 1);
    m.normals = Some(normals);
    m.uvs = Some(uvs);
    m
}

/// A heightfield of `nx x nz` cells covering `size` (x, z) centred on the
/// origin, with y = `height(x, z)`: `2 * nx * nz` triangles facing +y.
/// Normals by central differences of `height` at the cell spacing; uvs span
/// [0, 1] over the grid (see [`scale_uvs`]), u along +x, v along +z.
pub fn grid(nx: u32, nz: u32, size: Vec2, material: u32, height: impl Fn(f32, f32) -> f32) -> Mesh {
    let (nx, nz) = (nx.max(1), nz.max(1));
    let (cols, rows) = (nx + 1, nz + 1);
    let step = size / Vec2::new(nx as f32, nz as f32);
    let origin = -0.5 * size;
    // Heights with a one-cell border, so every vertex has both neighbours.
    let bw = (cols + 2) as usize;
    let mut h = Vec::with_capacity(bw * (rows + 2) as usize);
    for j in -1..=rows as i32 {
        for i in -1..=cols as i32 {
            h.push(height(origin.x + i as f32 * step.x, origin.y + j as f32 * step.y));
        }
    }
    let n = (cols * rows) as usize;
    let mut m = mesh("grid", material);
    m.positions.reserve(n);
    let mut normals = Vec::with_capacity(n);
    let mut uvs = Vec::with_capacity(n);
    for j in 0..rows as usize {
        for i in 0..cols as usize {
            let at = |di: isize, dj: isize| h[(j as isize + 1 + dj) as usize * bw + (i as isize + 1 + di) as usize];
            let dx = (at(1, 0) - at(-1, 0)) / (2.0 * step.x);
            let dz = (at(0, 1) - at(0, -1)) / (2.0 * step.y);
            let x = origin.x + i as f32 * step.x;
            let z = origin.y + j as f32 * step.y;
            m.positions.push(Vec3::new(x, at(0, 0), z));
            normals.push(Vec3::new(-dx, 1.0, -dz).normalize());
            uvs.push(Vec2::new(i as f32 / nx as f32, j as f32 / nz as f32));
        }
    }
    m.indices.reserve(2 * (nx * nz) as usize);
    for j in 0..nz {
        for i in 0..nx {
            let a = i + j * cols;
            let (b, c) = (a + 1, a + cols);
            let d = c + 1;
            // Edges +z then +x+z: (+z) x (+x) = +y, so these face up.
            m.indices.push([a, c, d]);
            m.indices.push([a, d, b]);
        }
    }
    m.normals = Some(normals);
    m.uvs = Some(uvs);
    m
}

/// A parallelogram at `corner` spanned by `edge_u` and `edge_v`; its front
/// (CCW) side faces `edge_u x edge_v`. Two triangles, uv (0, 0) at `corner`.
pub fn quad(corner: Vec3, edge_u: Vec3, edge_v: Vec3, material: u32) -> Mesh {
    let n = edge_u.cross(edge_v).normalize();
    let mut m = mesh("quad", material);
    m.positions = vec![corner, corner + edge_u, corner + edge_u + edge_v, corner + edge_v];
    m.normals = Some(vec![n; 4]);
    m.uvs = Some(vec![Vec2::ZERO, Vec2::X, Vec2::ONE, Vec2::Y]);
    m.indices = vec![[0, 1, 2], [0, 2, 3]];
    m
}

/// A welded sphere-topology surface: `f(u, v)` for u in [0, 1) around (periodic)
/// and v in [0, 1] from the south pole (v = 0) to the north pole (v = 1); the
/// poles are `f(0, 0)` and `f(0, 1)`. `2 * segments * (rings - 1)` triangles,
/// area-weighted normals, no uvs. `dP/du x dP/dv` must point outward.
pub fn sphere_grid(segments: u32, rings: u32, material: u32, f: impl Fn(f32, f32) -> Vec3) -> Mesh {
    let (segments, rings) = (segments.max(3), rings.max(2));
    let mut positions = Vec::with_capacity(sphere_grid_vertices(segments, rings));
    positions.push(f(0.0, 0.0));
    for j in 1..rings {
        let v = j as f32 / rings as f32;
        for i in 0..segments {
            positions.push(f(i as f32 / segments as f32, v));
        }
    }
    positions.push(f(0.0, 1.0));
    sphere_grid_from_positions(positions, segments, rings, material)
}

/// Vertex count of a [`sphere_grid`].
pub fn sphere_grid_vertices(segments: u32, rings: u32) -> usize {
    (segments.max(3) * (rings.max(2) - 1) + 2) as usize
}

/// Triangle count of a [`sphere_grid`] (and of a [`tube`]).
pub fn sphere_grid_triangles(segments: u32, rings: u32) -> usize {
    2 * (segments.max(3) * (rings.max(2) - 1)) as usize
}

/// Connects positions laid out as [`sphere_grid`] lays them out.
fn sphere_grid_from_positions(positions: Vec<Vec3>, segments: u32, rings: u32, material: u32) -> Mesh {
    let s = segments;
    let north = positions.len() as u32 - 1;
    let mut indices = Vec::with_capacity(sphere_grid_triangles(segments, rings));
    let ring = |j: u32, i: u32| 1 + (j - 1) * s + i % s;
    for i in 0..s {
        indices.push([0, ring(1, i + 1), ring(1, i)]);
    }
    for j in 1..rings - 1 {
        for i in 0..s {
            let (a, b) = (ring(j, i), ring(j, i + 1));
            let (c, d) = (ring(j + 1, i), ring(j + 1, i + 1));
            indices.push([a, b, d]);
            indices.push([a, d, c]);
        }
    }
    for i in 0..s {
        indices.push([ring(rings - 1, i), ring(rings - 1, i + 1), north]);
    }
    let mut m = mesh("sphere_grid", material);
    m.positions = positions;
    m.indices = indices;
    smooth_normals(&mut m);
    m
}

/// A welded torus-topology surface: `f(u, v)` periodic in both u and v over
/// [0, 1); `2 * nu * nv` triangles, area-weighted normals, no uvs.
/// `dP/du x dP/dv` must point outward.
pub fn torus_grid(nu: u32, nv: u32, material: u32, f: impl Fn(f32, f32) -> Vec3) -> Mesh {
    let (nu, nv) = (nu.max(3), nv.max(3));
    let mut m = mesh("torus_grid", material);
    m.positions.reserve((nu * nv) as usize);
    for j in 0..nv {
        for i in 0..nu {
            m.positions.push(f(i as f32 / nu as f32, j as f32 / nv as f32));
        }
    }
    m.indices.reserve(2 * (nu * nv) as usize);
    for j in 0..nv {
        for i in 0..nu {
            let at = |i: u32, j: u32| i % nu + (j % nv) * nu;
            let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
            m.indices.push([a, b, d]);
            m.indices.push([a, d, c]);
        }
    }
    smooth_normals(&mut m);
    m
}

/// A closed tube along `path(t)`, t in [0, 1], with radius `radius(t)` and
/// hemispherical end caps, like a bent capsule: welded, `segments` around,
/// `rings` rows from end to end (caps included), area-weighted normals, no uvs.
/// The cross-sections follow a rotation-minimising frame.
pub fn tube(segments: u32, rings: u32, material: u32, path: impl Fn(f32) -> Vec3, radius: impl Fn(f32) -> f32) -> Mesh {
    let (segments, rings) = (segments.max(3), rings.max(2));
    // Sample the centre line finely to measure it and to carry the frame.
    const SAMPLES: usize = 64;
    let pts: Vec<Vec3> = (0..=SAMPLES).map(|k| path(k as f32 / SAMPLES as f32)).collect();
    let mut arc = Vec::with_capacity(SAMPLES + 1);
    arc.push(0.0f32);
    for k in 0..SAMPLES {
        arc.push(arc[k] + pts[k].distance(pts[k + 1]));
    }
    let length = arc[SAMPLES].max(1e-9);
    let tangent = |t: f32| {
        let e = 1e-3;
        (path((t + e).min(1.0)) - path((t - e).max(0.0))).normalize_or(Vec3::Y)
    };
    let (r0, r1) = (radius(0.0), radius(1.0));
    let cap0 = 0.5 * PI * r0;
    let cap1 = 0.5 * PI * r1;
    let total = cap0 + length + cap1;

    let mut positions = Vec::with_capacity(sphere_grid_vertices(segments, rings));
    positions.push(path(0.0) - tangent(0.0) * r0);
    let mut normal = tangent(0.0).any_orthonormal_vector();
    for j in 1..rings {
        let s = total * j as f32 / rings as f32;
        // Ring centre, axis and radius at arc position s.
        let (centre, t, r) = if s <= cap0 {
            let a = s / cap0.max(1e-9) * 0.5 * PI;
            let t = tangent(0.0);
            (path(0.0) - t * (r0 * a.cos()), t, r0 * a.sin())
        } else if s >= cap0 + length {
            let a = (total - s) / cap1.max(1e-9) * 0.5 * PI;
            let t = tangent(1.0);
            (path(1.0) + t * (r1 * a.cos()), t, r1 * a.sin())
        } else {
            let target = s - cap0;
            let k = arc.partition_point(|&a| a <= target).clamp(1, SAMPLES);
            let f = (target - arc[k - 1]) / (arc[k] - arc[k - 1]).max(1e-12);
            let tp = (k as f32 - 1.0 + f) / SAMPLES as f32;
            (path(tp), tangent(tp), radius(tp))
        };
        // Rotation-minimising frame by projection; b = t x n keeps the winding outward.
        normal = (normal - t * t.dot(normal)).normalize_or(t.any_orthonormal_vector());
        let b = t.cross(normal);
        for i in 0..segments {
            let (sn, cs) = (TAU * i as f32 / segments as f32).sin_cos();
            positions.push(centre + (normal * cs + b * sn) * r);
        }
    }
    positions.push(path(1.0) + tangent(1.0) * r1);
    let mut m = sphere_grid_from_positions(positions, segments, rings, material);
    m.name = "tube".into();
    m
}

/// Recomputes per-vertex normals as the area-weighted sum of the face normals
/// (degenerate vertices get +y).
pub fn smooth_normals(mesh: &mut Mesh) {
    let mut acc = vec![Vec3A::ZERO; mesh.positions.len()];
    for &[a, b, c] in &mesh.indices {
        let (pa, pb, pc) = (
            Vec3A::from(mesh.positions[a as usize]),
            Vec3A::from(mesh.positions[b as usize]),
            Vec3A::from(mesh.positions[c as usize]),
        );
        let n = (pb - pa).cross(pc - pa);
        acc[a as usize] += n;
        acc[b as usize] += n;
        acc[c as usize] += n;
    }
    mesh.normals = Some(acc.into_iter().map(|n| Vec3::from(n.normalize_or(Vec3A::Y))).collect());
}

/// Moves every vertex along its normal by `offset(p)` metres and recomputes
/// the normals. Computes normals first if the mesh has none.
pub fn displace(mesh: &mut Mesh, offset: impl Fn(Vec3) -> f32) {
    if mesh.normals.is_none() {
        smooth_normals(mesh);
    }
    if let Some(normals) = &mesh.normals {
        for (p, n) in mesh.positions.iter_mut().zip(normals) {
            *p += *n * offset(*p);
        }
    }
    smooth_normals(mesh);
}

/// Applies `xf` to a mesh: points by the affine map, normals by the inverse
/// transpose of its linear part (re-normalised); a mirroring transform
/// (negative determinant) also flips the winding so fronts stay outside.
pub fn transform(mut mesh: Mesh, xf: Affine3A) -> Mesh {
    for p in &mut mesh.positions {
        *p = xf.transform_point3(*p);
    }
    let linear = Mat3::from(xf.matrix3);
    if let Some(normals) = &mut mesh.normals {
        let nm = linear.inverse().transpose();
        for n in normals {
            *n = (nm * *n).normalize_or(Vec3::Y);
        }
    }
    if linear.determinant() < 0.0 {
        for t in &mut mesh.indices {
            t.swap(1, 2);
        }
    }
    mesh
}

/// Multiplies every uv by `scale` (a texture repeated `scale` times; the
/// kernel wraps uvs outside [0, 1]).
pub fn scale_uvs(mesh: &mut Mesh, scale: Vec2) {
    if let Some(uvs) = &mut mesh.uvs {
        for uv in uvs {
            *uv *= scale;
        }
    }
}

/// Appends `other` to `into` (keeping `into`'s name and material). Normals and
/// uvs are kept only if both meshes have them.
pub fn append(into: &mut Mesh, other: &Mesh) {
    let base = into.positions.len() as u32;
    let empty = into.positions.is_empty();
    into.positions.extend_from_slice(&other.positions);
    into.indices.extend(other.indices.iter().map(|t| t.map(|i| i + base)));
    if empty {
        into.normals.clone_from(&other.normals);
        into.uvs.clone_from(&other.uvs);
        return;
    }
    match (&mut into.normals, &other.normals) {
        (Some(a), Some(b)) => a.extend_from_slice(b),
        _ => into.normals = None,
    }
    match (&mut into.uvs, &other.uvs) {
        (Some(a), Some(b)) => a.extend_from_slice(b),
        _ => into.uvs = None,
    }
}

/// Splits a mesh into the triangles for which `pick(corners)` holds and the
/// rest, each with its vertices compacted: `(picked, rest)`.
pub fn partition(mesh: &Mesh, pick: impl Fn([Vec3; 3]) -> bool) -> (Mesh, Mesh) {
    let mut out = [empty_like(mesh), empty_like(mesh)];
    let mut remap = [vec![u32::MAX; mesh.positions.len()], vec![u32::MAX; mesh.positions.len()]];
    for tri in &mesh.indices {
        let corners = tri.map(|i| mesh.positions[i as usize]);
        let side = usize::from(!pick(corners));
        let (m, map) = (&mut out[side], &mut remap[side]);
        let t = tri.map(|i| {
            let i = i as usize;
            if map[i] == u32::MAX {
                map[i] = m.positions.len() as u32;
                m.positions.push(mesh.positions[i]);
                if let (Some(dst), Some(src)) = (&mut m.normals, &mesh.normals) {
                    dst.push(src[i]);
                }
                if let (Some(dst), Some(src)) = (&mut m.uvs, &mesh.uvs) {
                    dst.push(src[i]);
                }
                if let (Some(dst), Some(src)) = (&mut m.tangents, &mesh.tangents) {
                    dst.push(src[i]);
                }
            }
            map[i]
        });
        m.indices.push(t);
    }
    let [picked, rest] = out;
    (picked, rest)
}

/// Same name, material and attribute set as `m`, no vertices.
fn empty_like(m: &Mesh) -> Mesh {
    Mesh {
        name: m.name.clone(),
        positions: Vec::new(),
        normals: m.normals.as_ref().map(|_| Vec::new()),
        uvs: m.uvs.as_ref().map(|_| Vec::new()),
        tangents: m.tangents.as_ref().map(|_| Vec::new()),
        material: m.material,
        ..Default::default()
    }
}

/// A closed slab made from a welded surface patch with normals: the patch
/// offset by `outer` along its normals (original winding), the patch offset by
/// `inner` (reversed winding), and walls along the patch's boundary edges.
/// With `inner < outer` the slab is `outer - inner` thick and faces outward.
pub fn shell(patch: &Mesh, inner: f32, outer: f32, material: u32) -> Mesh {
    let n = patch.positions.len();
    let fallback;
    let normals = match &patch.normals {
        Some(normals) => normals,
        None => {
            let mut p = patch.clone();
            smooth_normals(&mut p);
            fallback = p.normals.unwrap_or_default();
            &fallback
        }
    };
    let mut m = mesh("shell", material);
    m.positions.reserve(2 * n);
    m.positions.extend(patch.positions.iter().zip(normals).map(|(p, q)| *p + *q * outer));
    m.positions.extend(patch.positions.iter().zip(normals).map(|(p, q)| *p + *q * inner));
    let n = n as u32;
    m.indices.reserve(2 * patch.indices.len());
    for &[a, b, c] in &patch.indices {
        m.indices.push([a, b, c]);
        m.indices.push([a + n, c + n, b + n]);
    }
    // A directed edge used once with no reverse twin lies on the boundary.
    let mut edges: HashMap<(u32, u32), i32> = HashMap::with_capacity(patch.indices.len() * 3);
    for &[a, b, c] in &patch.indices {
        for (x, y) in [(a, b), (b, c), (c, a)] {
            *edges.entry((x.min(y), x.max(y))).or_insert(0) += if x < y { 1 } else { -1 };
        }
    }
    let mut boundary: Vec<(u32, u32)> =
        edges.into_iter().filter(|&(_, c)| c != 0).map(|((x, y), c)| if c > 0 { (x, y) } else { (y, x) }).collect();
    boundary.sort_unstable();
    for (a, b) in boundary {
        // The patch lies left of a -> b seen from outside; the wall faces right.
        m.indices.push([a, a + n, b + n]);
        m.indices.push([a, b + n, b]);
    }
    smooth_normals(&mut m);
    m
}

/// Signed volume enclosed by a closed mesh (divergence theorem); positive when
/// the triangles wind counter-clockwise seen from outside.
pub fn signed_volume(mesh: &Mesh) -> f64 {
    mesh.indices
        .iter()
        .map(|&[a, b, c]| {
            let p = |i: u32| mesh.positions[i as usize].as_dvec3();
            p(a).dot(p(b).cross(p(c))) / 6.0
        })
        .sum()
}

/// Axis-aligned bounds `(min, max)` of a set of meshes' positions.
pub fn bounds<'a>(meshes: impl IntoIterator<Item = &'a Mesh>) -> (Vec3, Vec3) {
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for m in meshes {
        for &p in &m.positions {
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    (lo, hi)
}

/// Sign-preserving power `sign(x) |x|^e`, for superellipses.
pub fn spow(x: f32, e: f32) -> f32 {
    x.signum() * x.abs().powf(e)
}

/// Integer hash to [0, 1) (a small avalanche mix; deterministic everywhere).
pub fn hash3(x: i32, y: i32, z: i32, seed: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f)
        ^ seed.wrapping_mul(0x9e37_79b9);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// 3D value noise in [-1, 1] with a smooth (quintic) fade, unit lattice spacing.
/// `period` > 0 wraps the lattice in x and y (for tileable textures).
pub fn value_noise(p: Vec3, seed: u32, period: i32) -> f32 {
    let f = p.floor();
    let t = p - f;
    let w = t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (ix, iy, iz) = (f.x as i32, f.y as i32, f.z as i32);
    let wrap = |i: i32| if period > 0 { i.rem_euclid(period) } else { i };
    let mut c = [0.0f32; 8];
    for (k, v) in c.iter_mut().enumerate() {
        let (dx, dy, dz) = ((k & 1) as i32, ((k >> 1) & 1) as i32, (k >> 2) as i32);
        *v = hash3(wrap(ix + dx), wrap(iy + dy), iz + dz, seed);
    }
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(c[0], c[1], w.x);
    let x10 = lerp(c[2], c[3], w.x);
    let x01 = lerp(c[4], c[5], w.x);
    let x11 = lerp(c[6], c[7], w.x);
    2.0 * lerp(lerp(x00, x10, w.y), lerp(x01, x11, w.y), w.z) - 1.0
}

/// Fractal sum of `octaves` of [`value_noise`], each twice the frequency and
/// half the amplitude of the last; roughly in [-1, 1].
pub fn fbm(p: Vec3, octaves: u32, seed: u32, period: i32) -> f32 {
    let (mut sum, mut amp, mut norm, mut q, mut per) = (0.0, 1.0, 0.0, p, period);
    for o in 0..octaves {
        sum += amp * value_noise(q, seed.wrapping_add(o * 1013), per);
        norm += amp;
        amp *= 0.5;
        q *= 2.0;
        per *= 2;
    }
    sum / norm
}

/// 2D value noise in [-1, 1] (cheaper than [`value_noise`] for textures);
/// `period` > 0 wraps the lattice in both axes.
pub fn value_noise2(p: Vec2, seed: u32, period: i32) -> f32 {
    let f = p.floor();
    let t = p - f;
    let w = t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (ix, iy) = (f.x as i32, f.y as i32);
    let wrap = |i: i32| if period > 0 { i.rem_euclid(period) } else { i };
    let (x0, x1, y0, y1) = (wrap(ix), wrap(ix + 1), wrap(iy), wrap(iy + 1));
    let h = |x, y| hash3(x, y, 0, seed);
    let a = h(x0, y0) + (h(x1, y0) - h(x0, y0)) * w.x;
    let b = h(x0, y1) + (h(x1, y1) - h(x0, y1)) * w.x;
    2.0 * (a + (b - a) * w.y) - 1.0
}

/// Fractal sum of [`value_noise2`] octaves (see [`fbm`]).
pub fn fbm2(p: Vec2, octaves: u32, seed: u32, period: i32) -> f32 {
    let (mut sum, mut amp, mut norm, mut q, mut per) = (0.0, 1.0, 0.0, p, period);
    for o in 0..octaves {
        sum += amp * value_noise2(q, seed.wrapping_add(o * 1013), per);
        norm += amp;
        amp *= 0.5;
        q *= 2.0;
        per *= 2;
    }
    sum / norm
}

/// `f(i)` for `i` in `0..n`, computed on all available cores (thread `k` of
/// `T` takes `i = k, k + T, ...`, which balances uneven items); the result
/// does not depend on the number of threads.
pub fn par_map<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).clamp(1, 16).min(n);
    if threads <= 1 {
        return (0..n).map(f).collect();
    }
    let f = &f;
    let mut out: Vec<Option<T>> = (0..n).map(|_| None).collect();
    std::thread::scope(|s| {
        let workers: Vec<_> =
            (0..threads).map(|k| s.spawn(move || (k..n).step_by(threads).map(f).collect::<Vec<T>>())).collect();
        for (k, w) in workers.into_iter().enumerate() {
            let results = w.join().expect("par_map worker panicked");
            for (j, r) in results.into_iter().enumerate() {
                out[k + j * threads] = Some(r);
            }
        }
    });
    out.into_iter().map(|r| r.expect("every item computed")).collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Shared checks for a builder's output: lengths, finiteness, unit normals.
    pub(crate) fn check_mesh(m: &Mesh) {
        let n = m.positions.len();
        assert!(n > 0 && !m.indices.is_empty(), "{}: empty", m.name);
        assert!(m.indices.iter().flatten().all(|&i| (i as usize) < n), "{}: index out of range", m.name);
        assert!(m.positions.iter().all(|p| p.is_finite()), "{}: NaN position", m.name);
        if let Some(normals) = &m.normals {
            assert_eq!(normals.len(), n, "{}: normals length", m.name);
            for q in normals {
                assert!((q.length() - 1.0).abs() < 1e-3, "{}: normal {q} not unit", m.name);
            }
        }
        if let Some(uvs) = &m.uvs {
            assert_eq!(uvs.len(), n, "{}: uvs length", m.name);
            assert!(uvs.iter().all(|t| t.is_finite()), "{}: NaN uv", m.name);
        }
    }

    /// Whole-scene checks: every mesh valid, material and texture indices in
    /// range, texel counts matching the sizes, a sane camera.
    pub(crate) fn check_scene(scene: &crate::scene::Scene) {
        use crate::scene::{Environment, TextureData};
        assert!(!scene.meshes.is_empty());
        for m in &scene.meshes {
            check_mesh(m);
            assert!((m.material as usize) < scene.materials.len(), "{}: material {}", m.name, m.material);
        }
        let ntex = scene.textures.len() as u32;
        for mat in &scene.materials {
            assert!(mat.base_color_texture.is_none_or(|t| t < ntex), "{}: texture", mat.name);
            assert!(mat.emission_texture.is_none_or(|t| t < ntex), "{}: texture", mat.name);
            assert!(mat.base_color.is_finite() && mat.emission.is_finite() && mat.emission.min_element() >= 0.0);
            assert!((0.0..=1.0).contains(&mat.roughness) && mat.ior >= 1.0);
        }
        for t in &scene.textures {
            let n = (t.width * t.height) as usize;
            assert!(t.width > 0 && t.height > 0);
            match &t.data {
                TextureData::Rgba8 { texels, .. } => {
                    assert_eq!(texels.len(), n, "{}: texel count", t.name)
                }
                TextureData::RgbaF32(texels) => {
                    assert_eq!(texels.len(), n, "{}: texel count", t.name);
                    assert!(texels.iter().flatten().all(|c| c.is_finite() && *c >= 0.0), "{}: bad texel", t.name);
                }
            }
        }
        if let Environment::Map { texture, .. } = scene.environment {
            assert!(texture < ntex);
        }
        let c = scene.camera;
        assert!(c.position.distance(c.look_at) > 1e-3 && c.vfov_deg > 1.0 && c.vfov_deg < 120.0);
    }

    /// Where `p` lands in the camera's image as normalised device coordinates
    /// in [-1, 1]^2 (x right, y up) for an image `aspect` wide, or `None` if
    /// it is behind the camera.
    pub(crate) fn project(camera: &crate::scene::Camera, p: Vec3, aspect: f32) -> Option<Vec2> {
        let f = (camera.look_at - camera.position).normalize();
        let r = f.cross(camera.up).normalize();
        let u = r.cross(f);
        let d = p - camera.position;
        let z = d.dot(f);
        let t = (0.5 * camera.vfov_deg.to_radians()).tan();
        (z > 0.0).then(|| Vec2::new(d.dot(r) / (z * t * aspect), d.dot(u) / (z * t)))
    }

    /// A closed convex mesh around `centre`: volume close to `expected`, and
    /// both shading and face normals point away from the centre.
    pub(crate) fn check_closed_convex(m: &Mesh, centre: Vec3, expected: f64, tol: f64) {
        check_mesh(m);
        let v = signed_volume(m);
        assert!(v > 0.0, "{}: negative volume {v}", m.name);
        assert!(((v - expected) / expected).abs() < tol, "{}: volume {v}, expected {expected}", m.name);
        if let Some(normals) = &m.normals {
            for (p, q) in m.positions.iter().zip(normals) {
                assert!(q.dot(*p - centre) > 0.0, "{}: normal {q} at {p} points inward", m.name);
            }
        }
        for &[a, b, c] in &m.indices {
            let (pa, pb, pc) = (m.positions[a as usize], m.positions[b as usize], m.positions[c as usize]);
            let face = (pb - pa).cross(pc - pa);
            let mid = (pa + pb + pc) / 3.0;
            assert!(face.dot(mid - centre) > 0.0, "{}: face at {mid} winds inward", m.name);
        }
    }

    /// Every undirected edge is used exactly twice, once in each direction.
    pub(crate) fn assert_watertight(m: &Mesh) {
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for &[a, b, c] in &m.indices {
            for (x, y) in [(a, b), (b, c), (c, a)] {
                *edges.entry((x, y)).or_insert(0) += 1;
            }
        }
        for (&(x, y), &k) in &edges {
            assert_eq!(k, 1, "{}: edge {x}->{y} used {k} times", m.name);
            assert_eq!(edges.get(&(y, x)), Some(&1), "{}: edge {x}->{y} has no twin", m.name);
        }
    }

    const SPHERE: f64 = 4.0 / 3.0 * std::f64::consts::PI;

    #[test]
    fn uv_sphere_is_closed_and_outward() {
        let r = 1.5;
        let m = uv_sphere(r, 64, 32, 3);
        assert_eq!(m.material, 3);
        assert_eq!(m.indices.len(), 2 * 64 * 31);
        check_closed_convex(&m, Vec3::ZERO, SPHERE * 3.375, 0.02);
        let uvs = m.uvs.as_ref().unwrap();
        assert!(uvs.iter().all(|t| (0.0..=1.0).contains(&t.x) && (0.0..=1.0).contains(&t.y)));
        // glTF convention: v = 0 at the top.
        let top = m.positions.iter().zip(uvs).max_by(|a, b| a.0.y.total_cmp(&b.0.y)).unwrap();
        assert_eq!(top.1.y, 0.0);
    }

    #[test]
    fn icosphere_is_closed_and_outward() {
        let m = icosphere(2.0, 4, 0);
        assert_eq!(m.indices.len(), 20 * 256);
        check_closed_convex(&m, Vec3::ZERO, SPHERE * 8.0, 0.02);
        assert_watertight(&m);
    }

    #[test]
    fn cuboid_is_closed_and_outward() {
        let half = Vec3::new(1.0, 2.0, 0.5);
        let m = cuboid(half, 1);
        assert_eq!((m.positions.len(), m.indices.len()), (24, 12));
        check_closed_convex(&m, Vec3::ZERO, 8.0, 1e-5);
        // Per-face normals: each normal is a coordinate axis.
        for q in m.normals.as_ref().unwrap() {
            assert!((q.abs().max_element() - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn cylinder_is_closed_and_outward() {
        let m = cylinder(0.5, 1.0, 128, 0);
        assert_eq!(m.indices.len(), 4 * 128);
        let expected = std::f64::consts::PI * 0.25 * 2.0;
        check_closed_convex(&m, Vec3::ZERO, expected, 0.02);
    }

    #[test]
    fn capsule_is_closed_and_outward() {
        let (r, h) = (0.3, 0.8);
        let m = capsule(r, h, 64, 16, 0);
        let expected = SPHERE * (r as f64).powi(3) + std::f64::consts::PI * (r as f64).powi(2) * 2.0 * h as f64;
        check_closed_convex(&m, Vec3::ZERO, expected, 0.02);
        let uvs = m.uvs.as_ref().unwrap();
        assert!(uvs.iter().all(|t| (-1e-6..=1.0 + 1e-6).contains(&t.y)));
    }

    #[test]
    fn torus_is_closed_and_outward() {
        let (big, small) = (1.0f32, 0.25f32);
        let m = torus(big, small, 96, 32, 0);
        assert_eq!(m.indices.len(), 2 * 96 * 32);
        check_mesh(&m);
        let expected = 2.0 * std::f64::consts::PI.powi(2) * big as f64 * (small as f64).powi(2);
        let v = signed_volume(&m);
        assert!(v > 0.0 && ((v - expected) / expected).abs() < 0.02, "volume {v}");
        // Outward from the tube's centre circle.
        for (p, q) in m.positions.iter().zip(m.normals.as_ref().unwrap()) {
            let c = Vec3::new(p.x, 0.0, p.z).normalize() * big;
            assert!((*p - c).normalize().dot(*q) > 0.999);
        }
    }

    #[test]
    fn welded_grids_are_watertight_and_outward() {
        let s = sphere_grid(48, 24, 0, |u, v| {
            let (st, ct) = (PI * v).sin_cos();
            let (sp, cp) = (TAU * u).sin_cos();
            Vec3::new(st * cp, -ct, -st * sp)
        });
        assert_eq!(s.indices.len(), sphere_grid_triangles(48, 24));
        assert_eq!(s.positions.len(), sphere_grid_vertices(48, 24));
        check_closed_convex(&s, Vec3::ZERO, SPHERE, 0.02);
        assert_watertight(&s);

        let t = torus_grid(64, 24, 0, |u, v| {
            let (sp, cp) = (TAU * u).sin_cos();
            let (st, ct) = (TAU * v).sin_cos();
            let radial = Vec3::new(cp, 0.0, -sp);
            radial * (1.0 + 0.3 * ct) + Vec3::Y * 0.3 * st
        });
        assert_watertight(&t);
        let expected = 2.0 * std::f64::consts::PI.powi(2) * 0.09;
        let v = signed_volume(&t);
        assert!(((v - expected) / expected).abs() < 0.02, "torus_grid volume {v}");
    }

    #[test]
    fn tube_is_a_bent_capsule() {
        // A straight tube is a capsule; a bent one keeps its volume.
        let (r, len) = (0.1f32, 1.0f32);
        let straight = tube(48, 64, 0, |t| Vec3::new(0.0, t * len, 0.0), |_| r);
        let expected = SPHERE * (r as f64).powi(3) + std::f64::consts::PI * (r as f64).powi(2) * len as f64;
        check_closed_convex(&straight, Vec3::new(0.0, 0.5, 0.0), expected, 0.02);
        assert_watertight(&straight);
        let bent = tube(48, 96, 0, |t| Vec3::new((t * 2.0).sin(), (t * 2.0).cos(), 0.2 * t) * 0.5, |_| r);
        check_mesh(&bent);
        assert_watertight(&bent);
        let arc = 0.5 * 4.04f64.sqrt();
        let expected = SPHERE * (r as f64).powi(3) + std::f64::consts::PI * (r as f64).powi(2) * arc;
        let v = signed_volume(&bent);
        assert!(((v - expected) / expected).abs() < 0.03, "bent tube volume {v} vs {expected}");
    }

    #[test]
    fn grid_faces_up_with_matching_normals() {
        let m = grid(40, 30, Vec2::new(4.0, 3.0), 2, |x, z| 0.2 * (x * 1.3).sin() * (z * 0.7).cos());
        assert_eq!(m.indices.len(), 2 * 40 * 30);
        assert_eq!(m.positions.len(), 41 * 31);
        check_mesh(&m);
        let normals = m.normals.as_ref().unwrap();
        for &[a, b, c] in &m.indices {
            let (pa, pb, pc) = (m.positions[a as usize], m.positions[b as usize], m.positions[c as usize]);
            let face = (pb - pa).cross(pc - pa).normalize();
            assert!(face.y > 0.0);
            assert!(face.dot(normals[a as usize]) > 0.95);
        }
        let (lo, hi) = bounds([&m]);
        assert!((lo.x + 2.0).abs() < 1e-5 && (hi.z - 1.5).abs() < 1e-5);
    }

    #[test]
    fn quad_faces_its_cross_product() {
        let m = quad(Vec3::ZERO, Vec3::X, Vec3::NEG_Z, 0);
        let [a, b, c] = m.indices[0];
        let face = (m.positions[b as usize] - m.positions[a as usize])
            .cross(m.positions[c as usize] - m.positions[a as usize]);
        assert!(face.normalize().dot(Vec3::Y) > 0.999);
        assert_eq!(m.normals.as_ref().unwrap()[0], Vec3::Y);
    }

    #[test]
    fn transform_keeps_outward_normals_and_volume() {
        let base = uv_sphere(1.0, 48, 24, 0);
        let v0 = signed_volume(&base);
        let xf = Affine3A::from_scale_rotation_translation(
            Vec3::new(2.0, 0.5, 1.0),
            glam::Quat::from_rotation_y(0.7),
            Vec3::new(1.0, 2.0, 3.0),
        );
        let m = transform(base.clone(), xf);
        check_mesh(&m);
        assert!(((signed_volume(&m) / v0) - 1.0).abs() < 1e-3);
        for (p, q) in m.positions.iter().zip(m.normals.as_ref().unwrap()) {
            assert!(q.dot(*p - Vec3::new(1.0, 2.0, 3.0)) > 0.0);
        }
        // A mirror flips the winding back so the volume stays positive.
        let mirrored = transform(base, Affine3A::from_scale(Vec3::new(-1.0, 1.0, 1.0)));
        assert!((signed_volume(&mirrored) / v0 - 1.0).abs() < 1e-4);
        for (p, q) in mirrored.positions.iter().zip(mirrored.normals.as_ref().unwrap()) {
            assert!(q.dot(*p) > 0.0);
        }
    }

    #[test]
    fn displace_partition_and_shell() {
        let mut s = icosphere(1.0, 3, 0);
        displace(&mut s, |_| 0.5);
        let v = signed_volume(&s);
        assert!((v / (SPHERE * 3.375) - 1.0).abs() < 0.05, "displaced volume {v}");
        let (cap, rest) = partition(&s, |c| c.iter().all(|p| p.y > 1.0));
        assert_eq!(cap.indices.len() + rest.indices.len(), s.indices.len());
        check_mesh(&cap);
        check_mesh(&rest);
        let slab = shell(&cap, -0.01, 0.01, 4);
        assert_eq!(slab.material, 4);
        check_mesh(&slab);
        assert_watertight(&slab);
        let area: f64 = cap
            .indices
            .iter()
            .map(|&[a, b, c]| {
                let p = |i: u32| cap.positions[i as usize].as_dvec3();
                0.5 * (p(b) - p(a)).cross(p(c) - p(a)).length()
            })
            .sum();
        let v = signed_volume(&slab);
        assert!((v / (area * 0.02) - 1.0).abs() < 0.05, "slab volume {v} vs {}", area * 0.02);
    }

    #[test]
    fn noise_is_deterministic_bounded_and_tileable() {
        let mut lo = f32::INFINITY;
        let mut hi = f32::NEG_INFINITY;
        for k in 0..2000 {
            let p = Vec3::new(k as f32 * 0.137, k as f32 * 0.071, k as f32 * 0.013);
            let n = fbm(p, 4, 7, 0);
            assert_eq!(n, fbm(p, 4, 7, 0));
            lo = lo.min(n);
            hi = hi.max(n);
            let q = Vec2::new(p.x % 8.0, p.y % 8.0);
            let a = value_noise(q.extend(0.5), 1, 8);
            let b = value_noise((q + Vec2::new(8.0, 8.0)).extend(0.5), 1, 8);
            assert!((a - b).abs() < 1e-4, "not periodic: {a} vs {b}");
        }
        assert!(lo >= -1.0 && hi <= 1.0 && hi - lo > 0.8, "range [{lo}, {hi}]");
    }
}
