//! Benchmark 2 stand-in: a standing human skeleton, densely tessellated like
//! an iso-surface extracted from CT images, under a soft sky and one area light.
//!
//! The paper's scene is 7.7 M triangles of bones from CT data, untextured;
//! this one is about 7.85 M triangles at `detail` 1.0 (scaling linearly),
//! spread evenly over some 330 bones (tubes with bulging ends, superellipsoid
//! blobs, rings) whose surfaces carry fine value-noise bumps. Metres, y up,
//! the skeleton 1.72 m tall facing +z, standing on the floor at y = 0.

use std::f32::consts::{PI, TAU};

use glam::{Quat, Vec2, Vec3};

use super::mesh::{self, spow, value_noise};
use crate::scene::{Camera, Environment, Material, Mesh, Scene};

const BONE: u32 = 0;
const FLOOR: u32 = 1;
const LIGHT: u32 = 2;

/// Triangles at detail 1.0 (the paper's 7.7 M plus a margin for rounding).
const TARGET_TRIANGLES: f64 = 7.85e6;

/// The scene at `detail` (clamped to [1e-4, 4]; 1.0 is about 7.85 M triangles).
pub fn bones(detail: f32) -> Scene {
    let parts = skeleton();
    let h = edge_length(&parts, clamp_detail(detail));

    let mut meshes = Vec::with_capacity(GROUPS.len() + 2);
    for (g, name) in GROUPS.iter().enumerate() {
        let members: Vec<&Part> = parts.iter().filter(|p| p.group == g).collect();
        let built = mesh::par_map(members.len(), |i| members[i].build(h));
        let (nv, nt) = built.iter().fold((0, 0), |(v, t), m| (v + m.positions.len(), t + m.indices.len()));
        let mut group = Mesh {
            name: format!("bones/{name}"),
            positions: Vec::with_capacity(nv),
            normals: Some(Vec::with_capacity(nv)),
            uvs: None,
            indices: Vec::with_capacity(nt),
            material: BONE,
            ..Default::default()
        };
        for m in built {
            mesh::append(&mut group, &m);
        }
        meshes.push(group);
    }

    // A 6 m square floor: big enough to fill the view below the skeleton, small
    // enough that the sky (whose sampling weight grows with the scene's
    // bounding sphere) does not starve the area light of light samples.
    let mut floor = mesh::quad(Vec3::new(-3.0, 0.0, -3.0), Vec3::new(0.0, 0.0, 6.0), Vec3::new(6.0, 0.0, 0.0), FLOOR);
    floor.name = "floor".into();
    meshes.push(floor);

    // A 1.2 m square light above and in front, facing the pelvis.
    let centre = Vec3::new(0.6, 2.5, 1.6);
    let n = (Vec3::new(0.0, 1.0, 0.0) - centre).normalize();
    let a = n.cross(Vec3::Y).normalize() * 1.2;
    let b = n.cross(a);
    let mut light = mesh::quad(centre - 0.5 * (a + b), a, b, LIGHT);
    light.name = "light".into();
    meshes.push(light);

    let materials = vec![
        Material { name: "bone".into(), base_color: Vec3::new(0.85, 0.8, 0.7), roughness: 1.0, ..Default::default() },
        Material { name: "floor".into(), base_color: Vec3::splat(0.06), roughness: 1.0, ..Default::default() },
        Material {
            name: "light".into(),
            base_color: Vec3::splat(0.8),
            emission: Vec3::new(15.0, 14.0, 12.6),
            emission_two_sided: false,
            ..Default::default()
        },
    ];

    let position = Vec3::new(1.15, 1.2, 2.95);
    let look_at = Vec3::new(0.0, 0.88, 0.0);
    Scene {
        name: "bones".into(),
        meshes,
        materials,
        textures: Vec::new(),
        camera: Camera::pinhole(position, look_at, 38.0),
        environment: Environment::Color(Vec3::new(0.34, 0.38, 0.46)),
        lights: Vec::new(),
    }
}

/// The triangle count [`bones`] builds at `detail`, computed without building:
/// the bones plus the floor's and the light's two each.
pub fn planned_triangles(detail: f32) -> usize {
    let parts = skeleton();
    let h = edge_length(&parts, clamp_detail(detail));
    parts.iter().map(|p| p.triangles(h)).sum::<usize>() + 4
}

fn clamp_detail(detail: f32) -> f32 {
    if detail.is_finite() {
        detail.clamp(1e-4, 4.0)
    } else {
        1.0
    }
}

/// Target edge length (metres) that makes the bones `TARGET_TRIANGLES * detail`
/// triangles: start from the surface area and correct for the rounding.
fn edge_length(parts: &[Part], detail: f32) -> f32 {
    let target = TARGET_TRIANGLES * detail as f64;
    let area: f64 = parts.iter().map(|p| p.area() as f64).sum();
    let mut h = (2.0 * area / target).sqrt() as f32;
    for _ in 0..6 {
        let n: usize = parts.iter().map(|p| p.triangles(h)).sum();
        h *= (n as f64 / target).sqrt() as f32;
    }
    h
}

// ---------------------------------------------------------------------------
// Parts.

const GROUPS: [&str; 6] = ["skull", "spine", "thorax", "pelvis", "arms", "legs"];
const SKULL: usize = 0;
const SPINE: usize = 1;
const THORAX: usize = 2;
const PELVIS: usize = 3;
const ARMS: usize = 4;
const LEGS: usize = 5;

/// A uniform Catmull-Rom curve through control points.
#[derive(Clone)]
struct Spline(Vec<Vec3>);

impl Spline {
    fn at(&self, t: f32) -> Vec3 {
        let p = &self.0;
        let n = p.len() - 1;
        let x = t.clamp(0.0, 1.0) * n as f32;
        let k = (x as usize).min(n - 1);
        let f = x - k as f32;
        let (p0, p1, p2) = (p[k.saturating_sub(1)], p[k], p[k + 1]);
        let p3 = p[(k + 2).min(n)];
        let (f2, f3) = (f * f, f * f * f);
        0.5 * ((2.0 * p1)
            + (p2 - p0) * f
            + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * f2
            + (3.0 * p1 - p0 - 3.0 * p2 + p3) * f3)
    }

    /// Length of the control polygon (close to the curve's for smooth paths).
    fn length(&self) -> f32 {
        self.0.windows(2).map(|w| w[0].distance(w[1])).sum()
    }
}

enum Shape {
    /// A long bone or process: a tube of radius `r` bulging to `r0`/`r1`
    /// (the epiphyses) at its ends, with round caps.
    Tube { path: Spline, r: f32, r0: f32, r1: f32 },
    /// A superellipsoid with half axes `radii` (exponent 2 is an ellipsoid,
    /// larger is boxier), rotated by `rot` about `centre`.
    /// `bend` cups it: local z grows by `bend * x^2` (the iliac wings).
    Blob { centre: Vec3, radii: Vec3, rot: Quat, exponent: f32, bend: f32 },
    /// An elliptical ring of tube radius `minor` (a vertebral arch, the
    /// pelvic ring) in the local xz plane.
    Ring { centre: Vec3, rot: Quat, major: Vec2, minor: f32 },
}

struct Part {
    group: usize,
    shape: Shape,
    /// Amplitude of the surface bumps, metres.
    bump: f32,
    /// Gaussian dents (centre, radius, depth): eye sockets and the like.
    dents: Vec<(Vec3, f32, f32)>,
}

/// Perimeter of an ellipse (Ramanujan).
fn ellipse_perimeter(a: f32, b: f32) -> f32 {
    PI * (3.0 * (a + b) - ((3.0 * a + b) * (a + 3.0 * b)).sqrt())
}

impl Part {
    fn new(group: usize, shape: Shape) -> Part {
        let size = match &shape {
            Shape::Tube { r, .. } => *r,
            Shape::Blob { radii, .. } => radii.min_element(),
            Shape::Ring { minor, .. } => *minor,
        };
        Part { group, shape, bump: (0.12 * size).min(0.0007), dents: Vec::new() }
    }

    /// Approximate surface area, m^2.
    fn area(&self) -> f32 {
        match &self.shape {
            Shape::Tube { path, r, r0, r1 } => TAU * r.max(0.5 * (r0 + r1)) * path.length() + TAU * (r0 * r0 + r1 * r1),
            Shape::Blob { radii: d, .. } => {
                let p = 1.6;
                let m = ((d.x * d.y).powf(p) + (d.x * d.z).powf(p) + (d.y * d.z).powf(p)) / 3.0;
                4.0 * PI * m.powf(1.0 / p)
            }
            Shape::Ring { major, minor, .. } => ellipse_perimeter(major.x, major.y) * TAU * minor,
        }
    }

    /// Grid resolution (around, along) for edges of about `h` metres.
    fn resolution(&self, h: f32) -> (u32, u32) {
        let n = |len: f32, min: u32| ((len / h).round() as u32).max(min);
        match &self.shape {
            Shape::Tube { path, r, r0, r1 } => {
                let around = TAU * r.max(*r0).max(*r1);
                (n(around, 6), n(path.length() + 0.5 * PI * (r0 + r1), 4))
            }
            Shape::Blob { radii: d, .. } => {
                let meridian = 0.5 * ellipse_perimeter(d.x.max(d.z), d.y);
                (n(ellipse_perimeter(d.x, d.z), 6), n(meridian, 4))
            }
            Shape::Ring { major, minor, .. } => (n(ellipse_perimeter(major.x, major.y), 6), n(TAU * minor, 4)),
        }
    }

    fn triangles(&self, h: f32) -> usize {
        let (a, b) = self.resolution(h);
        match self.shape {
            Shape::Ring { .. } => 2 * (a * b) as usize,
            _ => mesh::sphere_grid_triangles(a, b),
        }
    }

    /// The bumpy, welded mesh of this part at edge length `h`.
    fn build(&self, h: f32) -> Mesh {
        let (a, b) = self.resolution(h);
        let mut m = match &self.shape {
            Shape::Tube { path, r, r0, r1 } => {
                let (r, r0, r1) = (*r, *r0, *r1);
                // Epiphyses: Gaussian bulges over the last ~12 % at each end.
                let radius = |t: f32| {
                    let e = 0.12;
                    r + (r0 - r) * (-(t / e).powi(2)).exp() + (r1 - r) * (-((1.0 - t) / e).powi(2)).exp()
                };
                mesh::tube(a, b, BONE, |t| path.at(t), radius)
            }
            Shape::Blob { centre, radii, rot, exponent, bend } => {
                let e = 2.0 / exponent;
                mesh::sphere_grid(a, b, BONE, |u, v| {
                    let (st, ct) = (PI * v).sin_cos();
                    let (sp, cp) = (TAU * u).sin_cos();
                    let rho = spow(st, e);
                    let mut local = Vec3::new(rho * spow(cp, e), -spow(ct, e), -rho * spow(sp, e)) * *radii;
                    local.z += bend * local.x * local.x;
                    *centre + *rot * local
                })
            }
            Shape::Ring { centre, rot, major, minor } => mesh::torus_grid(a, b, BONE, |u, v| {
                let (sp, cp) = (TAU * u).sin_cos();
                let (st, ct) = (TAU * v).sin_cos();
                let ring = Vec3::new(major.x * cp, 0.0, -major.y * sp);
                let out = Vec3::new(major.y * cp, 0.0, -major.x * sp).normalize();
                *centre + *rot * (ring + (out * ct + Vec3::Y * st) * *minor)
            }),
        };
        // CT-like bumps: octaves of value noise (wavelength, share of the
        // amplitude, seed), each only where the tessellation resolves it
        // (wavelength over about twice the edge length).
        let octaves = [(0.02f32, 0.7f32, 11u32), (0.006, 0.3, 17), (0.002, 0.12, 29)];
        let weights = octaves.map(|(l, w, _)| w * (l / (2.0 * h) - 0.5).clamp(0.0, 1.0));
        let bump = self.bump;
        let dents = &self.dents;
        if weights.iter().any(|&w| w > 0.0) || !dents.is_empty() {
            mesh::displace(&mut m, |p| {
                let mut d = 0.0;
                for ((l, _, seed), w) in octaves.iter().zip(weights) {
                    if w > 0.0 {
                        d += w * bump * value_noise(p / *l, *seed, 0);
                    }
                }
                for &(c, r, depth) in dents {
                    d -= depth * (-(p - c).length_squared() / (r * r)).exp();
                }
                d
            });
        }
        m
    }
}

fn tube(group: usize, points: &[Vec3], r: f32, r0: f32, r1: f32) -> Part {
    Part::new(group, Shape::Tube { path: Spline(points.to_vec()), r, r0, r1 })
}

fn blob(group: usize, centre: Vec3, radii: Vec3, rot: Quat, exponent: f32) -> Part {
    Part::new(group, Shape::Blob { centre, radii, rot, exponent, bend: 0.0 })
}

fn ball(group: usize, centre: Vec3, r: f32) -> Part {
    blob(group, centre, Vec3::splat(r), Quat::IDENTITY, 2.0)
}

fn v(x: f32, y: f32, z: f32) -> Vec3 {
    Vec3::new(x, y, z)
}

/// Every bone, in a fixed order.
fn skeleton() -> Vec<Part> {
    let mut parts = Vec::with_capacity(400);
    skull(&mut parts);
    let thoracic = spine(&mut parts);
    thorax(&mut parts, &thoracic);
    pelvis(&mut parts);
    for side in [-1.0f32, 1.0] {
        arm(&mut parts, side);
        leg(&mut parts, side);
    }
    parts
}

fn skull(parts: &mut Vec<Part>) {
    // Cranium with eye sockets and the nasal opening pressed in.
    let mut cranium = blob(SKULL, v(0.0, 1.62, -0.01), v(0.07, 0.08, 0.092), Quat::IDENTITY, 2.0);
    cranium.dents = vec![(v(0.03, 1.598, 0.086), 0.017, 0.016), (v(-0.03, 1.598, 0.086), 0.017, 0.016)];
    parts.push(cranium);
    let mut face = blob(SKULL, v(0.0, 1.548, 0.042), v(0.042, 0.032, 0.042), Quat::IDENTITY, 2.3);
    face.dents = vec![(v(0.0, 1.568, 0.085), 0.011, 0.011)];
    parts.push(face);
    for s in [-1.0f32, 1.0] {
        // Cheekbones.
        parts.push(tube(
            SKULL,
            &[v(s * 0.047, 1.57, 0.062), v(s * 0.061, 1.568, 0.035), v(s * 0.063, 1.566, 0.012)],
            0.0055,
            0.007,
            0.005,
        ));
    }
    // Mandible: from one jaw joint round the chin to the other.
    let jaw: Vec<Vec3> = [
        (-0.055, 1.563, -0.016),
        (-0.051, 1.505, -0.008),
        (-0.04, 1.49, 0.04),
        (0.0, 1.484, 0.078),
        (0.04, 1.49, 0.04),
        (0.051, 1.505, -0.008),
        (0.055, 1.563, -0.016),
    ]
    .iter()
    .map(|&(x, y, z)| v(x, y, z))
    .collect();
    parts.push(tube(SKULL, &jaw, 0.0075, 0.01, 0.01));
    // Teeth: two arcs of 14 on the upper jaw and the mandible.
    for (y, z, r) in [(1.52, 0.03, 0.038), (1.5, 0.028, 0.036)] {
        for k in 0..14 {
            let a = (k as f32 - 6.5) / 6.5 * 1.2;
            let c = v(r * a.sin(), y, z + 1.25 * r * a.cos());
            parts.push(blob(SKULL, c, v(0.0035, 0.006, 0.004), Quat::from_rotation_y(a), 2.4));
        }
    }
}

/// Point and unit tangent of the spine's centre line at s in [0, 1] (from the
/// bottom of L5 to the top of C1).
fn spine_line(s: f32) -> (Vec3, Vec3) {
    let path = Spline(
        [
            (0.995, 0.0),
            (1.08, 0.022),
            (1.17, 0.012),
            (1.25, -0.012),
            (1.33, -0.03),
            (1.41, -0.018),
            (1.46, 0.002),
            (1.515, 0.008),
        ]
        .iter()
        .map(|&(y, z)| v(0.0, y, z))
        .collect(),
    );
    let e = 1e-3;
    let t = (path.at((s + e).min(1.0)) - path.at((s - e).max(0.0))).normalize();
    (path.at(s), t)
}

/// The 24 vertebrae; returns the centre of each thoracic body (T1 first).
fn spine(parts: &mut Vec<Part>) -> Vec<Vec3> {
    // (count, body half axes x/y/z, spinous length, spinous drop, transverse length)
    let kinds = [
        (5, v(0.024, 0.011, 0.017), 0.03, 0.006, 0.034),
        (12, v(0.016, 0.008, 0.013), 0.03, 0.024, 0.026),
        (7, v(0.011, 0.0045, 0.008), 0.016, 0.004, 0.014),
    ];
    let heights = [0.03f32, 0.023, 0.0127];
    let total: f32 = kinds.iter().zip(heights).map(|(k, h)| k.0 as f32 * h).sum();
    let mut thoracic = Vec::with_capacity(12);
    let mut along = 0.0;
    for (kind, (count, d, spin_len, spin_drop, trans_len)) in kinds.into_iter().enumerate() {
        for i in 0..count {
            let s = (along + 0.5 * heights[kind]) / total;
            along += heights[kind];
            let (c, t) = spine_line(s);
            if kind == 1 {
                thoracic.push(c);
            }
            let forward = Vec3::new(0.0, -t.z, t.y).normalize();
            let back = -forward;
            let rot = Quat::from_rotation_arc(Vec3::Y, t);
            parts.push(blob(SPINE, c, d, rot, 2.8));
            // The arch behind the body, with spinous and transverse processes.
            let (arch_x, arch_z, minor) = (0.75 * d.x, 0.55 * d.z, (0.35 * d.y).max(0.0025));
            let arch = c + back * (d.z + arch_z);
            parts.push(Part::new(SPINE, Shape::Ring { centre: arch, rot, major: Vec2::new(arch_x, arch_z), minor }));
            let root = arch + back * arch_z;
            let c7 = kind == 2 && i == 0;
            let len = if c7 { 0.03 } else { spin_len };
            let tip = root + back * len - t * spin_drop;
            let r = 0.22 * d.x.max(0.011);
            parts.push(tube(SPINE, &[root, root.lerp(tip, 0.5) - t * 0.15 * spin_drop, tip], r, r, 1.3 * r));
            for side in [-1.0f32, 1.0] {
                let from = arch + Vec3::X * side * arch_x * 0.8;
                let to = from + Vec3::X * side * trans_len + back * 0.008;
                parts.push(tube(SPINE, &[from, to], 0.75 * r, 0.75 * r, r));
            }
        }
    }
    thoracic
}

/// Ribs, sternum, clavicles and shoulder blades; `thoracic` are T1..T12.
fn thorax(parts: &mut Vec<Part>, thoracic: &[Vec3]) {
    let half_width = [0.055, 0.075, 0.09, 0.103, 0.113, 0.12, 0.124, 0.126, 0.124, 0.119, 0.11, 0.096];
    let depth = [0.045, 0.06, 0.072, 0.082, 0.09, 0.096, 0.1, 0.102, 0.1, 0.096, 0.088, 0.075];
    for (i, &c) in thoracic.iter().enumerate() {
        let (a, b) = (half_width[i], depth[i]);
        let end = match i {
            0..=6 => 2.6,
            7..=9 => 2.35,
            _ => 1.75,
        };
        let start = 0.45f32;
        let drop = 0.05 + 0.004 * i as f32;
        let zc = c.z - 0.035 + b;
        for side in [-1.0f32, 1.0] {
            let mut points = Vec::with_capacity(14);
            points.push(c + v(side * 0.014, 0.002, -0.006));
            for k in 0..=12 {
                let f = k as f32 / 12.0;
                let psi = start + (end - start) * f;
                points.push(v(side * a * psi.sin(), c.y - drop * f.powf(1.3), zc - b * psi.cos()));
            }
            let r = if i == 0 { 0.0045 } else { 0.0055 };
            parts.push(tube(THORAX, &points, r, 1.2 * r, 0.9 * r));
        }
    }
    // Sternum: manubrium, body, xiphoid, leaning forward at the bottom.
    let front = thoracic[3].z - 0.035 + 2.0 * depth[3] - 0.012;
    parts.push(blob(THORAX, v(0.0, 1.405, front - 0.022), v(0.026, 0.022, 0.007), Quat::from_rotation_x(-0.3), 2.4));
    parts.push(blob(THORAX, v(0.0, 1.32, front), v(0.016, 0.064, 0.007), Quat::from_rotation_x(-0.3), 2.6));
    parts.push(blob(THORAX, v(0.0, 1.245, front + 0.02), v(0.008, 0.015, 0.004), Quat::from_rotation_x(-0.3), 2.0));
    for s in [-1.0f32, 1.0] {
        let clavicle = [
            v(s * 0.02, 1.425, front - 0.02),
            v(s * 0.07, 1.435, front - 0.03),
            v(s * 0.12, 1.442, 0.02),
            v(s * 0.165, 1.448, -0.012),
        ];
        parts.push(tube(THORAX, &clavicle, 0.006, 0.009, 0.008));
        // Shoulder blade: a thin plate wrapped round the back, its spine and socket.
        let rot = Quat::from_rotation_y(-s * 0.5) * Quat::from_rotation_z(s * 0.15);
        parts.push(blob(THORAX, v(s * 0.1, 1.35, -0.09), v(0.05, 0.075, 0.007), rot, 2.2));
        parts.push(tube(
            THORAX,
            &[v(s * 0.065, 1.395, -0.105), v(s * 0.12, 1.415, -0.085), v(s * 0.168, 1.44, -0.04)],
            0.004,
            0.004,
            0.007,
        ));
        parts.push(ball(THORAX, v(s * 0.158, 1.418, -0.03), 0.013));
    }
}

fn pelvis(parts: &mut Vec<Part>) {
    parts.push(blob(PELVIS, v(0.0, 0.955, -0.045), v(0.045, 0.055, 0.018), Quat::from_rotation_x(-0.45), 2.3));
    parts.push(tube(PELVIS, &[v(0.0, 0.905, -0.07), v(0.0, 0.88, -0.06), v(0.0, 0.865, -0.045)], 0.005, 0.006, 0.003));
    for s in [-1.0f32, 1.0] {
        // Iliac wing, flaring forward and out, with a rim along its crest.
        let rot = Quat::from_rotation_y(-s * 0.75) * Quat::from_rotation_z(-s * 0.25);
        let mut wing = blob(PELVIS, v(s * 0.1, 1.0, -0.005), v(0.072, 0.058, 0.011), rot, 2.2);
        if let Shape::Blob { bend, .. } = &mut wing.shape {
            *bend = 9.0;
        }
        parts.push(wing);
        let crest: Vec<Vec3> = (0..=8)
            .map(|k| {
                let a = -1.3 + 2.6 * k as f32 / 8.0;
                v(s * 0.1, 1.0, -0.005) + rot * v(0.07 * a.sin() * s, 0.056 * a.cos(), 0.0)
            })
            .collect();
        parts.push(tube(PELVIS, &crest, 0.006, 0.006, 0.006));
        // Socket of the hip, and the ring of pubis and ischium below it.
        parts.push(blob(PELVIS, v(s * 0.085, 0.925, 0.02), v(0.026, 0.03, 0.026), Quat::IDENTITY, 2.0));
        let axis = v(s * 0.85, 0.0, 0.55).normalize();
        parts.push(Part::new(
            PELVIS,
            Shape::Ring {
                centre: v(s * 0.058, 0.875, 0.035),
                rot: Quat::from_rotation_arc(Vec3::Y, axis),
                major: Vec2::new(0.03, 0.024),
                minor: 0.0085,
            },
        ));
    }
    parts.push(tube(PELVIS, &[v(-0.022, 0.884, 0.056), v(0.022, 0.884, 0.056)], 0.008, 0.009, 0.009));
}

fn arm(parts: &mut Vec<Part>, s: f32) {
    parts.push(ball(ARMS, v(s * 0.176, 1.422, -0.018), 0.022));
    parts.push(tube(
        ARMS,
        &[v(s * 0.178, 1.42, -0.02), v(s * 0.19, 1.3, -0.026), v(s * 0.2, 1.135, -0.03)],
        0.011,
        0.02,
        0.022,
    ));
    // Forearm: ulna (olecranon at the elbow) and radius, to the wrist.
    parts.push(tube(
        ARMS,
        &[v(s * 0.19, 1.13, -0.042), v(s * 0.195, 1.0, -0.02), v(s * 0.2, 0.878, 0.0)],
        0.006,
        0.012,
        0.008,
    ));
    parts.push(tube(
        ARMS,
        &[v(s * 0.217, 1.12, -0.025), v(s * 0.222, 1.0, -0.004), v(s * 0.222, 0.878, 0.012)],
        0.006,
        0.009,
        0.013,
    ));
    // Hand, hanging with the palm towards the thigh: carpals, then five rays.
    for row in 0..2 {
        for col in 0..4 {
            let c = v(s * (0.21 + 0.003 * row as f32), 0.862 - 0.014 * row as f32, -0.011 + 0.009 * col as f32);
            parts.push(ball(ARMS, c, 0.0058));
        }
    }
    // Five rays, metacarpal then phalanges, curling towards the palm.
    let curl = v(-s, 0.0, 0.0);
    for k in 0..5 {
        let (mut p, mut dir, lengths, mut r): (Vec3, Vec3, &[f32], f32) = if k == 0 {
            let dir = v(-s * 0.2, -0.8, 0.55).normalize();
            (v(s * 0.205, 0.846, 0.022), dir, &[0.04, 0.032, 0.025], 0.0055)
        } else {
            let z = 0.017 - 0.0095 * (k - 1) as f32;
            let dir = v(0.0, -1.0, -0.06 * (k as f32 - 2.5)).normalize();
            let palm = 0.062 - 0.004 * k as f32;
            (v(s * 0.212, 0.84, z), dir, &[palm, 0.04, 0.025, 0.018], 0.0045)
        };
        for &len in lengths {
            let q = p + dir * len;
            parts.push(tube(ARMS, &[p + dir * 0.003, q - dir * 0.003], r, 1.25 * r, 1.15 * r));
            p = q;
            dir = (dir + curl * 0.12).normalize();
            r *= 0.85;
        }
    }
}

fn leg(parts: &mut Vec<Part>, s: f32) {
    // Femur: head in the hip socket, neck, greater trochanter, shaft, condyles.
    parts.push(ball(LEGS, v(s * 0.085, 0.905, 0.025), 0.023));
    let femur = [
        v(s * 0.09, 0.9, 0.024),
        v(s * 0.118, 0.872, 0.018),
        v(s * 0.122, 0.8, 0.02),
        v(s * 0.106, 0.66, 0.026),
        v(s * 0.09, 0.52, 0.015),
    ];
    parts.push(tube(LEGS, &femur, 0.0135, 0.016, 0.026));
    parts.push(blob(LEGS, v(s * 0.134, 0.884, 0.01), v(0.017, 0.026, 0.02), Quat::IDENTITY, 2.0));
    for dx in [-0.021f32, 0.021] {
        parts.push(blob(LEGS, v(s * 0.09 + dx, 0.497, 0.008), v(0.02, 0.022, 0.03), Quat::IDENTITY, 2.0));
    }
    parts.push(blob(LEGS, v(s * 0.09, 0.5, 0.05), v(0.02, 0.024, 0.01), Quat::IDENTITY, 2.0));
    // Tibia with its plateau, and the thin fibula beside it.
    parts.push(blob(LEGS, v(s * 0.09, 0.466, 0.01), v(0.037, 0.012, 0.028), Quat::IDENTITY, 2.6));
    parts.push(tube(
        LEGS,
        &[v(s * 0.09, 0.462, 0.012), v(s * 0.088, 0.3, 0.006), v(s * 0.086, 0.082, 0.0)],
        0.012,
        0.026,
        0.018,
    ));
    parts.push(tube(
        LEGS,
        &[v(s * 0.126, 0.452, -0.006), v(s * 0.123, 0.25, -0.009), v(s * 0.116, 0.07, -0.006)],
        0.0055,
        0.009,
        0.01,
    ));
    // Foot: talus, heel, the small tarsals, then five rays to the toes.
    parts.push(blob(LEGS, v(s * 0.088, 0.05, 0.0), v(0.02, 0.015, 0.028), Quat::IDENTITY, 2.2));
    parts.push(blob(LEGS, v(s * 0.092, 0.025, -0.032), v(0.02, 0.022, 0.042), Quat::from_rotation_x(0.25), 2.2));
    for k in 0..4 {
        parts.push(ball(LEGS, v(s * (0.072 + 0.012 * k as f32), 0.031 - 0.002 * k as f32, 0.04), 0.011));
    }
    for k in 0..5 {
        let x0 = s * (0.07 + 0.012 * k as f32);
        let x1 = s * (0.062 + 0.017 * k as f32);
        let z1 = 0.125 - 0.009 * k as f32;
        let r = if k == 0 { 0.0075 } else { 0.005 };
        let base = v(x0, 0.027, 0.054);
        let head = v(x1, 0.0085, z1);
        parts.push(tube(LEGS, &[base, head], r, 1.3 * r, 1.3 * r));
        let dir = (head - base).normalize();
        let dir = Vec3::new(dir.x, 0.0, dir.z).normalize();
        let mut p = head + dir * 0.004;
        let bones = if k == 0 { 2 } else { 3 };
        let mut len = if k == 0 { 0.03 } else { 0.022 - 0.002 * k as f32 };
        let mut rr = 0.85 * r;
        for _ in 0..bones {
            let q = p + dir * len;
            parts.push(tube(LEGS, &[p, q], rr, 1.2 * rr, 1.1 * rr));
            p = q + dir * 0.003;
            len *= 0.7;
            rr *= 0.85;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::builtin::mesh::tests::{assert_watertight, check_scene, project};
    use crate::scene::MaterialKind;

    fn bone_meshes(s: &Scene) -> Vec<&Mesh> {
        s.meshes.iter().filter(|m| m.material == BONE).collect()
    }

    #[test]
    fn planned_size_matches_the_benchmark_and_scales_linearly() {
        let full = planned_triangles(1.0);
        assert!((7_700_000..=8_000_000).contains(&full), "{full} triangles at detail 1");
        for d in [0.05f32, 0.1, 0.5] {
            let ratio = planned_triangles(d) as f64 / (full as f64 * d as f64);
            assert!((0.97..1.03).contains(&ratio), "detail {d}: ratio {ratio}");
        }
        assert_eq!(planned_triangles(-1.0), planned_triangles(1e-4));
    }

    #[test]
    fn low_detail_build_matches_the_plan_and_is_valid() {
        let s = bones(0.02);
        assert_eq!(s.name, "bones");
        assert_eq!(s.triangle_count(), planned_triangles(0.02));
        assert!(s.triangle_count() > 100_000);
        check_scene(&s);
        assert!(s.textures.is_empty());
        assert!(s.materials.iter().all(|m| m.base_color_texture.is_none() && m.emission_texture.is_none()));
        // Every bone group is a union of closed, outward-facing surfaces.
        for m in bone_meshes(&s) {
            assert!(m.uvs.is_none());
            assert_watertight(m);
            let v = mesh::signed_volume(m);
            assert!(v > 0.0, "{}: volume {v}", m.name);
        }
    }

    #[test]
    fn materials_and_lighting() {
        let s = bones(0.005);
        let bone = &s.materials[BONE as usize];
        assert_eq!(bone.kind, MaterialKind::Diffuse);
        assert_eq!(bone.base_color, Vec3::new(0.85, 0.8, 0.7));
        let floor = &s.materials[FLOOR as usize];
        assert!(floor.kind == MaterialKind::Diffuse && floor.base_color.max_element() < 0.15);
        // Exactly one emitter: a one-sided quad above and in front, facing the bones.
        let emitters: Vec<_> = s.materials.iter().enumerate().filter(|(_, m)| m.emission != Vec3::ZERO).collect();
        assert_eq!(emitters.len(), 1);
        let (li, light) = emitters[0];
        assert!(!light.emission_two_sided && (10.0..=20.0).contains(&light.emission.max_element()));
        let quads: Vec<_> = s.meshes.iter().filter(|m| m.material as usize == li).collect();
        assert_eq!(quads.len(), 1);
        assert_eq!(quads[0].indices.len(), 2);
        let (lo, hi) = mesh::bounds(bone_meshes(&s));
        let target = 0.5 * (lo + hi);
        let q = quads[0];
        let centre = q.positions.iter().sum::<Vec3>() / 4.0;
        assert!(centre.y > hi.y && centre.z > hi.z, "light at {centre}");
        for &[a, b, c] in &q.indices {
            let p = |i: u32| q.positions[i as usize];
            let face = (p(b) - p(a)).cross(p(c) - p(a));
            assert!(face.dot(target - centre) > 0.0, "light faces away");
        }
        let Environment::Color(sky) = s.environment else { panic!("expected a constant sky") };
        assert!(sky.min_element() >= 0.3 && sky.max_element() <= 0.6 && sky.z > sky.x);
    }

    #[test]
    fn camera_frames_the_skeleton_standing_on_the_floor() {
        let s = bones(0.01);
        let (lo, hi) = mesh::bounds(bone_meshes(&s));
        assert!((1.65..1.8).contains(&(hi.y - lo.y)) && hi.x - lo.x < 0.6 && hi.z - lo.z < 0.45, "{lo} .. {hi}");
        assert!((-0.001..0.006).contains(&lo.y), "feet at {}", lo.y);
        let c = s.camera;
        assert!(c.aperture_radius == 0.0 && (35.0..=40.0).contains(&c.vfov_deg));
        let ndc = project(&c, 0.5 * (lo + hi), 16.0 / 9.0).expect("skeleton behind the camera");
        assert!(ndc.abs().max_element() < 0.2, "centre at {ndc}");
        let mut top = 0.0f32;
        for k in 0..8 {
            let corner = Vec3::select(glam::BVec3::new(k & 1 != 0, k & 2 != 0, k & 4 != 0), hi, lo);
            let p = project(&c, corner, 1.0).expect("corner behind the camera");
            assert!(p.abs().max_element() < 0.95, "corner {corner} at {p}");
            top = top.max(p.y.abs());
        }
        assert!(top > 0.6, "skeleton too small in frame ({top})");
        // The floor lies under everything.
        let (flo, fhi) = mesh::bounds(s.meshes.iter().filter(|m| m.material == FLOOR));
        assert!(
            flo.y == 0.0 && fhi.y == 0.0 && flo.x < lo.x - 2.0 && fhi.z > hi.z + 2.0 && fhi.z > s.camera.position.z
        );
    }

    #[test]
    fn generation_is_deterministic() {
        let (a, b) = (bones(0.01), bones(0.01));
        for (x, y) in a.meshes.iter().zip(&b.meshes) {
            assert_eq!(x.positions, y.positions);
            assert_eq!(x.indices, y.indices);
        }
    }

    #[test]
    #[ignore = "full size, 7.85 M triangles, 0.25 GB; run with --ignored --nocapture"]
    fn full_detail_size_and_timing() {
        let t = std::time::Instant::now();
        let s = bones(1.0);
        let dt = t.elapsed();
        let n = s.triangle_count();
        eprintln!("bones(1.0): {n} triangles, {} meshes, {dt:?}", s.meshes.len());
        for m in &s.meshes {
            eprintln!("  {:<14} {:>8} triangles {:>8} vertices", m.name, m.indices.len(), m.positions.len());
        }
        assert!((7_700_000..=8_000_000).contains(&n));
        assert_eq!(n, planned_triangles(1.0));
        check_scene(&s);
    }
}
