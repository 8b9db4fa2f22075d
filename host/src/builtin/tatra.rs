//! Benchmark 1 stand-in: a streamlined 1930s car (after the Tatra T87) on
//! textured rolling hills, lit only by a procedural HDR sky with a sun.
//!
//! The paper's scene is a 1.2 M triangle car model with textures and HDRI
//! lighting; this one matches its size at `detail` 1.0 (about 1.3 M
//! triangles, scaling linearly with `detail`), its two textured materials and
//! its environment-map-only lighting. Metres, y up, the car's nose along +x.

use std::f32::consts::{PI, TAU};

use glam::{Affine3A, Quat, Vec2, Vec3};

use super::mesh::{self, fbm, fbm2, spow, value_noise2};
use crate::scene::{Camera, Environment, Material, MaterialKind, Mesh, Scene, Texture, TextureData};

const PAINT: u32 = 0;
const CHROME: u32 = 1;
const GLASS: u32 = 2;
const INTERIOR: u32 = 3;
const TYRE: u32 = 4;
const GROUND: u32 = 5;

const GROUND_TEXTURE: u32 = 0;
const TYRE_TEXTURE: u32 = 1;
const SKY_TEXTURE: u32 = 2;

/// Half the body length, metres (the T87 is 4.74 m long).
const HALF_LENGTH: f32 = 2.37;
/// Axle positions (x), half tracks (z) and tyre outer radius, metres.
const AXLES: [f32; 2] = [1.45, -1.6];
const TRACK: [f32; 2] = [0.66, 0.6];
const WHEEL_RADIUS: f32 = 0.34;

/// Sun elevation and azimuth (atan2(z, x)), degrees: the centre of texel
/// (220, 39) of the 256 x 128 sky (about 34.5 and 130 degrees), so that the
/// brightest texel is centred on the disk at the low resolution too. Seen from
/// the camera the sun is to the left, so the car's shadow falls to the right.
pub const SUN_ELEVATION_DEG: f32 = 90.0 - 180.0 * 39.5 / 128.0;
pub const SUN_AZIMUTH_DEG: f32 = 360.0 * 220.5 / 256.0 - 180.0;
/// Sun angular radius, degrees.
pub const SUN_RADIUS_DEG: f32 = 0.75;

/// Unit vector towards the sun.
pub fn sun_direction() -> Vec3 {
    let (e, a) = (SUN_ELEVATION_DEG.to_radians(), SUN_AZIMUTH_DEG.to_radians());
    Vec3::new(e.cos() * a.cos(), e.sin(), e.cos() * a.sin())
}

/// The scene at `detail` (clamped to [1e-4, 4]; 1.0 is about 1.3 M triangles).
pub fn tatra(detail: f32) -> Scene {
    let detail = if detail.is_finite() { detail.clamp(1e-4, 4.0) } else { 1.0 };
    // Every surface is a 2D grid, so each side scales with sqrt(detail).
    let s = detail.sqrt();
    let res = |base: f32, min: u32| ((base * s).round() as u32).max(min);

    let mut meshes = Vec::with_capacity(24);
    car(&mut meshes, &res);
    meshes.push(ground(res(440.0, 24)));

    let ground_size = ((1024.0 * s).round() as u32).clamp(64, 2048);
    let sky_width = if detail >= 0.5 { 1024 } else { 256 };
    // In the order of the *_TEXTURE indices.
    let textures = vec![
        ground_texture(ground_size),
        tyre_texture(((64.0 * s).round() as u32).clamp(16, 128)),
        sky(sky_width, sky_width / 2),
    ];

    let materials = vec![
        Material {
            name: "paint".into(),
            kind: MaterialKind::Conductor,
            base_color: Vec3::new(0.62, 0.08, 0.06),
            roughness: 0.3,
            ..Default::default()
        },
        Material {
            name: "chrome".into(),
            kind: MaterialKind::Conductor,
            base_color: Vec3::new(0.9, 0.9, 0.88),
            roughness: 0.2,
            ..Default::default()
        },
        Material {
            name: "glass".into(),
            kind: MaterialKind::Dielectric,
            base_color: Vec3::new(0.92, 0.96, 0.95),
            roughness: 0.0,
            ior: 1.5,
            ..Default::default()
        },
        Material { name: "interior".into(), base_color: Vec3::new(0.03, 0.025, 0.02), ..Default::default() },
        Material {
            name: "tyre".into(),
            base_color: Vec3::ONE,
            base_color_texture: Some(TYRE_TEXTURE),
            ..Default::default()
        },
        Material {
            name: "ground".into(),
            base_color: Vec3::ONE,
            base_color_texture: Some(GROUND_TEXTURE),
            ..Default::default()
        },
    ];

    let position = Vec3::new(4.6, 1.6, 3.9);
    let look_at = Vec3::new(0.15, 0.62, 0.0);
    let camera = Camera::pinhole(position, look_at, 38.0);
    Scene {
        name: "tatra".into(),
        meshes,
        materials,
        textures,
        camera,
        environment: Environment::Map { texture: SKY_TEXTURE, strength: 1.0, rotation_deg: 0.0 },
        lights: Vec::new(),
    }
}

// ---------------------------------------------------------------------------
// The car body: a deformed superellipsoid.

/// Catmull-Rom interpolation through `(x, y)` knots sorted by x, clamped.
fn spline(knots: &[(f32, f32)], x: f32) -> f32 {
    let n = knots.len();
    if x <= knots[0].0 {
        return knots[0].1;
    }
    if x >= knots[n - 1].0 {
        return knots[n - 1].1;
    }
    let k = knots.partition_point(|k| k.0 <= x).clamp(1, n - 1) - 1;
    let (x0, y0) = knots[k];
    let (x1, y1) = knots[k + 1];
    let t = (x - x0) / (x1 - x0);
    let h = x1 - x0;
    let slope = |i: usize| {
        let (a, b) = (knots[i.saturating_sub(1)], knots[(i + 1).min(n - 1)]);
        (b.1 - a.1) / (b.0 - a.0)
    };
    let (m0, m1) = (slope(k) * h, slope(k + 1) * h);
    let (t2, t3) = (t * t, t * t * t);
    (2.0 * t3 - 3.0 * t2 + 1.0) * y0 + (t3 - 2.0 * t2 + t) * m0 + (-2.0 * t3 + 3.0 * t2) * y1 + (t3 - t2) * m1
}

/// Height of the widest line (the belt), metres.
fn belt(x: f32) -> f32 {
    spline(&[(-2.4, 0.7), (-1.2, 0.64), (1.0, 0.62), (2.4, 0.56)], x)
}

/// Roof line before end rounding: hood, windscreen, roof, long fastback.
fn roof(x: f32) -> f32 {
    spline(
        &[
            (-2.4, 0.95),
            (-1.8, 1.02),
            (-1.0, 1.3),
            (-0.35, 1.5),
            (0.3, 1.52),
            (0.95, 1.13),
            (1.5, 0.98),
            (2.0, 0.92),
            (2.4, 0.85),
        ],
        x,
    )
}

/// Floor height, metres.
fn floor(x: f32) -> f32 {
    spline(&[(-2.4, 0.4), (-1.9, 0.26), (1.9, 0.26), (2.4, 0.38)], x)
}

/// Half width at the belt, metres.
fn half_width(x: f32) -> f32 {
    spline(&[(-2.4, 0.62), (-1.7, 0.82), (-0.6, 0.84), (1.0, 0.84), (1.8, 0.8), (2.4, 0.62)], x)
}

/// Axial superellipse: the end rounding factor at axial coordinate `a` in
/// [-1, 1], in side view (`plan` false) or in plan view (boxier at the tail).
fn end_round(a: f32, plan: bool) -> f32 {
    let n = match (a > 0.0, plan) {
        (true, _) => 2.6,
        (false, false) => 2.1,
        (false, true) => 3.5,
    };
    (1.0 - a.abs().powf(n)).max(0.0).powf(1.0 / n)
}

/// Cross-section exponent: rounder above the belt than below.
fn section_exponent(upper: bool) -> f32 {
    if upper {
        2.3
    } else {
        3.2
    }
}

/// Height of the body's top centre line at x.
fn top(x: f32) -> f32 {
    let r = end_round(x / HALF_LENGTH, false);
    belt(x) + r * (roof(x) - belt(x))
}

/// Smooth maximum of `a` and `b` with blend width `k`.
fn smax(a: f32, b: f32, k: f32) -> f32 {
    0.5 * (a + b + ((a - b) * (a - b) + k * k).sqrt())
}

/// Lifts the body's underside into wheel arches (a tunnel across the car
/// above each axle, seen from the side as an arch over the wheel).
fn arches(x: f32, y: f32) -> f32 {
    let mut out = y;
    for (axle, radius, crown) in [(AXLES[0], 0.42, 0.75), (AXLES[1], 0.42, 0.6)] {
        let dx = (x - axle).abs();
        let centre = crown - radius;
        let arch = if dx < radius { centre + (radius * radius - dx * dx).sqrt() } else { centre - 6.0 * (dx - radius) };
        out = smax(out, arch, 0.03);
    }
    out
}

/// The body surface at (u around the section from the top, v from tail to nose).
fn body_point(u: f32, v: f32) -> Vec3 {
    let a = -(PI * v).cos();
    let (r, rw) = (end_round(a, false), end_round(a, true));
    let x = a * HALF_LENGTH;
    let (s, c) = (TAU * u).sin_cos();
    let n = section_exponent(c > 0.0);
    let (cy, cz) = (spow(c, 2.0 / n), spow(s, 2.0 / n));
    let yc = belt(x);
    let y = if cy > 0.0 { yc + cy * r * (roof(x) - yc) } else { yc + cy * r * (yc - floor(x)) };
    Vec3::new(x, arches(x, y), cz * rw * half_width(x))
}

/// Outward unit normal of the body surface at (u, v), by finite differences.
fn body_normal(u: f32, v: f32) -> Vec3 {
    let e = 1e-3;
    let du = body_point(u + e, v) - body_point(u - e, v);
    let dv = body_point(u, v + e) - body_point(u, v - e);
    du.cross(dv).normalize()
}

/// The engine cover's louvred panels either side of the fin, as a test on a
/// point of the body.
fn is_louvre(p: Vec3) -> bool {
    let z = p.z.abs();
    (-1.75..-1.05).contains(&p.x) && (0.07..0.42).contains(&z) && p.y > top(p.x) - 0.2
}

/// Side windows and the three-pane windscreen, as a test on a point of the
/// body (pillars are the gaps between the panes).
fn is_window(p: Vec3) -> bool {
    let (x, y, z) = (p.x, p.y, p.z.abs());
    if y < 1.0 {
        return false;
    }
    // Windscreen: the forward slope of the cabin below the roof header.
    if (0.36..0.98).contains(&x) && z < 0.49 {
        return !(0.16..0.2).contains(&z);
    }
    // Side windows between the A pillar and the fin's root, split by the B pillar.
    let side = z > 0.55 && y > 1.02 && y < top(x) - 0.1;
    side && (-1.0..0.62).contains(&x) && !(-0.12..-0.04).contains(&x)
}

/// Appends the car's meshes: body, windows, fin, wheels, bumpers, lights.
fn car(meshes: &mut Vec<Mesh>, res: &impl Fn(f32, u32) -> u32) {
    let body = mesh::sphere_grid(res(640.0, 24), res(512.0, 16), PAINT, body_point);
    let (windows, rest) = mesh::partition(&body, |c| is_window((c[0] + c[1] + c[2]) / 3.0));
    drop(body);
    let (vents, mut paint) = mesh::partition(&rest, |c| is_louvre((c[0] + c[1] + c[2]) / 3.0));
    drop(rest);
    paint.name = "body".into();
    let mut glass = mesh::shell(&windows, 0.002, 0.008, GLASS);
    glass.name = "windows".into();
    let mut interior = windows;
    interior.name = "interior".into();
    interior.material = INTERIOR;
    mesh::append(&mut interior, &vents);
    drop(vents);
    meshes.extend([paint, interior, glass]);

    // Louvre slats across the dark engine-cover panels, lying on the body.
    let mut slats = Mesh { name: "louvres".into(), material: PAINT, ..Default::default() };
    for k in 0..8 {
        let x = -1.1 - 0.085 * k as f32;
        let v = (-x / HALF_LENGTH).acos() / PI;
        for mirror in [false, true] {
            // From near the fin (u ~ 0) outward along the section (u ~ 1/4 is +z).
            let slat = mesh::tube(
                res(12.0, 4),
                res(64.0, 6),
                PAINT,
                |t| {
                    let mut u = 0.02 + 0.13 * t;
                    let mut p = body_point(u, v);
                    // March u until the slat spans the panel (z from 0.07 to 0.42).
                    for _ in 0..2 {
                        let want = 0.07 + 0.35 * t;
                        u *= want / p.z.abs().max(1e-3);
                        p = body_point(u, v);
                    }
                    let u = if mirror { 1.0 - u } else { u };
                    body_point(u, v) + body_normal(u, v) * 0.004
                },
                |_| 0.011,
            );
            mesh::append(&mut slats, &slat);
        }
    }
    meshes.push(slats);

    // Dorsal fin along the fastback's centre line, rooted 8 cm inside the body.
    let (x0, x1) = (-2.33, -0.5);
    let fin = mesh::sphere_grid(res(256.0, 8), res(96.0, 8), PAINT, |u, v| {
        let a = -(PI * v).cos();
        let r = (1.0 - a.abs().powf(2.4)).max(0.0).powf(1.0 / 2.4);
        let x = x0 + (x1 - x0) * 0.5 * (a + 1.0);
        let rise = ((x1 - x) / (x1 - x0)).clamp(0.0, 1.0);
        let height = 0.3 * rise.powf(0.8);
        let (bottom, tip) = (top(x) - 0.08, top(x) + height);
        let (s, c) = (TAU * u).sin_cos();
        let (cy, cz) = (spow(c, 2.0 / 2.5), spow(s, 2.0 / 2.5));
        let mid = 0.5 * (bottom + tip);
        Vec3::new(x, mid + cy * r * 0.5 * (tip - bottom), cz * r * 0.03)
    });
    meshes.push(Mesh { name: "fin".into(), ..fin });

    // Wheels: balloon tyres (tori), painted discs and chrome hub caps.
    let (tyre_minor, tyre_major) = (0.095, WHEEL_RADIUS - 0.095);
    let tyre = {
        let mut t = mesh::torus(tyre_major, tyre_minor, res(192.0, 12), res(48.0, 6), TYRE);
        mesh::scale_uvs(&mut t, Vec2::new(40.0, 1.0));
        t
    };
    let disc = mesh::cylinder(tyre_major + 0.01, 0.055, res(96.0, 8), PAINT);
    let cap = mesh::uv_sphere(0.15, res(96.0, 8), res(32.0, 4), CHROME);
    let mut tyres = Mesh { name: "tyres".into(), material: TYRE, ..Default::default() };
    let mut discs = Mesh { name: "wheel discs".into(), material: PAINT, ..Default::default() };
    let mut caps = Mesh { name: "hub caps".into(), material: CHROME, ..Default::default() };
    for (x, track) in AXLES.into_iter().zip(TRACK) {
        for side in [-1.0f32, 1.0] {
            let centre = Vec3::new(x, WHEEL_RADIUS - 0.006, side * track);
            let axle = Affine3A::from_rotation_translation(Quat::from_rotation_x(PI / 2.0), centre);
            mesh::append(&mut tyres, &mesh::transform(tyre.clone(), axle));
            mesh::append(&mut discs, &mesh::transform(disc.clone(), axle));
            let hub = Affine3A::from_translation(centre + Vec3::Z * side * 0.05)
                * Affine3A::from_scale(Vec3::new(1.0, 1.0, 0.3));
            mesh::append(&mut caps, &mesh::transform(cap.clone(), hub));
        }
    }
    meshes.extend([tyres, discs, caps]);

    // Chrome bumpers hugging the nose and the tail at bumper height.
    let mut bumpers = Mesh { name: "bumpers".into(), material: CHROME, ..Default::default() };
    for (height, v_start) in [(0.45f32, 0.8f32), (0.5, 0.2)] {
        let path = outline(height, v_start, 0.025);
        let b = mesh::tube(res(48.0, 6), res(256.0, 12), CHROME, |t| path.at(t), |_| 0.028);
        mesh::append(&mut bumpers, &b);
    }
    meshes.push(bumpers);

    // Three headlights (the T87's centre lamp and two in the wings): glass
    // lenses half sunk into the body, each in a chrome ring.
    let mut lenses = Mesh { name: "headlights".into(), material: GLASS, ..Default::default() };
    let mut rims = Mesh { name: "headlight rims".into(), material: CHROME, ..Default::default() };
    let lens = mesh::uv_sphere(0.085, res(64.0, 8), res(32.0, 4), GLASS);
    let rim = mesh::torus(0.085, 0.012, res(96.0, 8), res(16.0, 4), CHROME);
    for (u, v) in [(0.0f32, 0.93f32), (0.21, 0.9), (0.79, 0.9)] {
        let p = body_point(u, v);
        let n = body_normal(u, v);
        let orient = Quat::from_rotation_arc(Vec3::Y, n);
        let lamp = Affine3A::from_rotation_translation(orient, p) * Affine3A::from_scale(Vec3::new(1.0, 0.45, 1.0));
        mesh::append(&mut lenses, &mesh::transform(lens.clone(), lamp));
        mesh::append(&mut rims, &mesh::transform(rim.clone(), Affine3A::from_rotation_translation(orient, p)));
    }
    meshes.extend([lenses, rims]);
}

/// A polyline parametrised by normalised arc length.
struct Polyline {
    points: Vec<Vec3>,
    arc: Vec<f32>,
}

impl Polyline {
    fn new(points: Vec<Vec3>) -> Polyline {
        let mut arc = Vec::with_capacity(points.len());
        arc.push(0.0);
        for w in points.windows(2) {
            arc.push(arc[arc.len() - 1] + w[0].distance(w[1]));
        }
        Polyline { points, arc }
    }

    fn at(&self, t: f32) -> Vec3 {
        let s = t.clamp(0.0, 1.0) * self.arc[self.arc.len() - 1];
        let k = self.arc.partition_point(|&a| a <= s).clamp(1, self.points.len() - 1);
        let f = (s - self.arc[k - 1]) / (self.arc[k] - self.arc[k - 1]).max(1e-9);
        self.points[k - 1].lerp(self.points[k], f.clamp(0.0, 1.0))
    }
}

/// The body's plan outline at `height` from body parameter `v_start` on the
/// -z side around the nose (or tail) to `v_start` on the +z side, pushed
/// `offset` metres outward: the centre line of a bumper.
fn outline(height: f32, v_start: f32, offset: f32) -> Polyline {
    const N: usize = 96;
    let bisect = |mut a: f32, mut b: f32, below: &dyn Fn(f32) -> bool| {
        for _ in 0..32 {
            let m = 0.5 * (a + b);
            if below(m) {
                a = m;
            } else {
                b = m;
            }
        }
        0.5 * (a + b)
    };
    // Where the underside rises through `height` (the end of the outline).
    let end = if v_start > 0.5 { 1.0 } else { 0.0 };
    let v_tip = bisect(v_start, end, &|v| body_point(0.5, v).y < height);
    let mut points = Vec::with_capacity(2 * N + 1);
    for k in 0..=2 * N {
        let (side, f) = if k <= N { (-1.0, k as f32 / N as f32) } else { (1.0, (2 * N - k) as f32 / N as f32) };
        // Cluster samples towards the tip, where the outline turns fastest.
        let v = v_start + (v_tip - v_start) * (0.5 * PI * f).sin();
        // The section angle on the +z side (u in [1/4, 1/2]) that reaches `height`.
        let u = bisect(0.25, 0.5, &|u| body_point(u, v).y > height);
        let u = if side > 0.0 { u } else { 1.0 - u };
        let p = body_point(u, v);
        let n = body_normal(u, v);
        let n = Vec3::new(n.x, 0.0, n.z).normalize_or(Vec3::X);
        points.push(Vec3::new(p.x, height, p.z) + n * offset);
    }
    Polyline::new(points)
}

// ---------------------------------------------------------------------------
// Ground and textures.

/// Linear to sRGB-encoded 8-bit.
fn srgb8(c: f32) -> u8 {
    let c = c.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0 + 0.5) as u8
}

fn rgba8(c: Vec3) -> [u8; 4] {
    [srgb8(c.x), srgb8(c.y), srgb8(c.z), 255]
}

/// Ground height: flat under the car, gentle hills further out, metres.
fn ground_height(x: f32, z: f32) -> f32 {
    let r = (x * x + z * z).sqrt();
    let w = ((r - 7.0) / 50.0).clamp(0.0, 1.0);
    let w = w * w * (3.0 - 2.0 * w);
    let p = Vec3::new(x / 45.0, z / 45.0, 0.3);
    w * (9.0 * fbm(p, 4, 11, 0) + 2.0)
}

/// A 300 x 300 m heightfield with the meadow texture repeated every 4 m.
fn ground(n: u32) -> Mesh {
    let size = 300.0;
    let mut g = mesh::grid(n, n, Vec2::splat(size), GROUND, ground_height);
    mesh::scale_uvs(&mut g, Vec2::splat(size / 4.0));
    g.name = "ground".into();
    g
}

/// Tileable meadow: grass of varied tone, bare earth and pebbles (sRGB).
fn ground_texture(size: u32) -> Texture {
    let period = 8;
    let grass_dark = Vec3::new(0.035, 0.07, 0.015);
    let grass_light = Vec3::new(0.12, 0.17, 0.04);
    let dry = Vec3::new(0.2, 0.19, 0.08);
    let earth = Vec3::new(0.13, 0.09, 0.055);
    let pebble = Vec3::new(0.3, 0.28, 0.25);
    let texel = |k: usize| {
        let (i, j) = (k as u32 % size, k as u32 / size);
        let q = Vec2::new(i as f32, j as f32) / size as f32 * period as f32;
        let per = |scale: f32| (period as f32 * scale) as i32;
        // Grass: patchy tone, tufts and single blades (streaked along v).
        let tone = 0.5 + 0.5 * fbm2(q * 2.0, 5, 1, per(2.0));
        let tuft = 0.5 + 0.5 * fbm2(q * 24.0, 3, 2, per(24.0));
        let streak = Vec2::new(q.x * 160.0, q.y * 40.0);
        let blade = 0.5 + 0.5 * value_noise2(streak, 3, per(40.0));
        let mut c = grass_dark.lerp(grass_light, tone * (0.5 + 0.7 * tuft)).lerp(dry, 0.4 * blade * tone);
        c *= 0.55 + 0.6 * blade * tuft + 0.25 * tuft;
        // Bare earth with grit and pebbles, soft-edged, with tufts left in it.
        let bare = fbm2(q + Vec2::splat(0.37), 5, 3, period);
        let bare = ((bare - 0.28 + 0.1 * tuft) / 0.08).clamp(0.0, 1.0);
        if bare > 0.0 {
            let grit = 0.5 + 0.5 * fbm2(q * 64.0, 2, 4, per(64.0));
            let mut e = earth * (0.6 + 0.8 * grit);
            let stone = value_noise2(q * 20.0, 5, per(20.0));
            if stone > 0.5 {
                let lit = 0.75 + 0.5 * value_noise2(q * 80.0, 6, per(80.0));
                e = e.lerp(pebble * lit, ((stone - 0.5) * 10.0).min(1.0));
            }
            c = c.lerp(e, bare);
        }
        rgba8(c)
    };
    let texels = mesh::par_map((size * size) as usize, texel);
    Texture { name: "meadow".into(), width: size, height: size, data: TextureData::Rgba8 { texels, srgb: true } }
}

/// Tyre rubber, `size` x `size`, one tread block across u and the whole tube
/// around v (v = 0 and 1 on the tread, 1/2 against the rim), with a whitewall.
fn tyre_texture(size: u32) -> Texture {
    let mut texels = Vec::with_capacity((size * size) as usize);
    for j in 0..size {
        let v = (j as f32 + 0.5) / size as f32;
        let around = (v - 0.5).abs() * 2.0; // 1 on the tread, 0 at the rim
        for i in 0..size {
            let u = (i as f32 + 0.5) / size as f32;
            let grain = 0.9 + 0.2 * value_noise2(Vec2::new(u, v) * 16.0, 9, 16);
            let mut c = Vec3::splat(0.035 * grain);
            if around > 0.8 {
                // Tread: blocks separated by grooves across and along.
                let groove = (u - 0.5).abs() < 0.12 || ((around - 0.9).abs() < 0.02);
                if groove {
                    c = Vec3::splat(0.012);
                }
            } else if (0.3..0.38).contains(&around) {
                c = Vec3::new(0.45, 0.44, 0.42) * grain;
            }
            texels.push(rgba8(c));
        }
    }
    Texture { name: "tyre".into(), width: size, height: size, data: TextureData::Rgba8 { texels, srgb: true } }
}

/// Sky radiance without the sun disk for a unit direction.
fn sky_radiance(d: Vec3) -> Vec3 {
    let zenith = Vec3::new(0.05, 0.14, 0.5);
    let horizon = Vec3::new(0.8, 0.86, 0.95);
    let below = Vec3::new(0.1, 0.09, 0.075);
    let e = d.y.clamp(-1.0, 1.0).asin();
    let up = (e.max(0.0) / (0.5 * PI)).powf(0.45);
    let sky = horizon.lerp(zenith, up);
    // Forward scattering around the sun.
    let cos_sun = d.dot(sun_direction()).clamp(-1.0, 1.0);
    let glow = Vec3::new(1.0, 0.85, 0.65) * (0.6 * (-(cos_sun.acos()) / 0.12).exp() + 0.05 * (1.0 + cos_sun).powi(2));
    let sky = sky + glow * up.max(0.05);
    // The ground below the horizon, blended over half a degree.
    let t = ((e + 0.01) / 0.01).clamp(0.0, 1.0);
    below.lerp(sky, t)
}

/// Sun radiance (about 3e4 times the mean sky radiance).
const SUN_RADIANCE: Vec3 = Vec3::new(2.0e4, 1.85e4, 1.7e4);

/// Unit direction of the env-map texel centre `(col, row)`, row 0 the top (+y).
pub fn texel_direction(col: u32, row: u32, width: u32, height: u32) -> Vec3 {
    let u = (col as f32 + 0.5) / width as f32;
    let v = 1.0 - (row as f32 + 0.5) / height as f32;
    let phi = TAU * (u - 0.5);
    let theta = PI * (1.0 - v);
    Vec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin())
}

/// The equirectangular HDR sky (Blender's orientation, row 0 = up), with the
/// sun disk anti-aliased by supersampling the texels it touches.
fn sky(width: u32, height: u32) -> Texture {
    let sun = sun_direction();
    let cos_r = SUN_RADIUS_DEG.to_radians().cos();
    // Texels whose centre is within this angle of the sun may overlap the disk.
    let texel = TAU / width as f32;
    let near = (SUN_RADIUS_DEG.to_radians() + 1.5 * texel).cos();
    let mut texels = Vec::with_capacity((width * height) as usize);
    for row in 0..height {
        for col in 0..width {
            let d = texel_direction(col, row, width, height);
            let mut c = sky_radiance(d);
            if d.dot(sun) > near {
                const SS: u32 = 8;
                let mut inside = 0;
                for sj in 0..SS {
                    for si in 0..SS {
                        let u = (col as f32 + (si as f32 + 0.5) / SS as f32) / width as f32;
                        let v = 1.0 - (row as f32 + (sj as f32 + 0.5) / SS as f32) / height as f32;
                        let (phi, theta) = (TAU * (u - 0.5), PI * (1.0 - v));
                        let s = Vec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin());
                        inside += u32::from(s.dot(sun) >= cos_r);
                    }
                }
                c += SUN_RADIANCE * (inside as f32 / (SS * SS) as f32);
            }
            texels.push([c.x, c.y, c.z, 1.0]);
        }
    }
    Texture { name: "sky".into(), width, height, data: TextureData::RgbaF32(texels) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::builtin::mesh::tests::{assert_watertight, check_scene, project};

    /// The car's meshes (everything but the ground).
    fn car_meshes(s: &Scene) -> Vec<&Mesh> {
        s.meshes.iter().filter(|m| m.material != GROUND).collect()
    }

    #[test]
    fn full_detail_matches_the_benchmark_size() {
        let s = tatra(1.0);
        let n = s.triangle_count();
        assert!((1_200_000..=1_400_000).contains(&n), "{n} triangles at detail 1");
        assert_eq!(s.name, "tatra");
        check_scene(&s);
        // Textures: a 1024^2 sRGB ground, a tyre texture, a 2:1 HDR sky.
        assert_eq!((s.textures[0].width, s.textures[0].height), (1024, 1024));
        assert!(matches!(s.textures[0].data, TextureData::Rgba8 { srgb: true, .. }));
        assert_eq!((s.textures[2].width, s.textures[2].height), (1024, 512));
        assert!(matches!(s.textures[2].data, TextureData::RgbaF32(_)));
        // Lit by the sky map only: nothing emits.
        assert!(s.materials.iter().all(|m| m.emission == Vec3::ZERO));
        let Environment::Map { texture, strength, rotation_deg } = s.environment else {
            panic!("expected an environment map");
        };
        assert_eq!((texture, strength, rotation_deg), (SKY_TEXTURE, 1.0, 0.0));
        let kinds = |k| s.materials.iter().filter(|m| m.kind == k).count();
        assert!(kinds(MaterialKind::Dielectric) >= 1 && kinds(MaterialKind::Conductor) >= 2);
        assert!(s.materials.iter().all(|m| m.kind != MaterialKind::Dielectric || m.ior == 1.5));
    }

    #[test]
    fn triangle_count_scales_with_detail() {
        // Extrapolated linearly, lower details land on the full-size count.
        for d in [0.1f32, 0.25, 2.0] {
            let per_unit = tatra(d).triangle_count() as f64 / d as f64;
            assert!((1.2e6..1.45e6).contains(&per_unit), "detail {d}: {per_unit} triangles per unit detail");
        }
        let tiny = tatra(0.01);
        check_scene(&tiny);
        let n = tiny.triangle_count();
        assert!((3_000..40_000).contains(&n), "{n} triangles at detail 0.01");
        assert!(tiny.textures[0].width >= 64 && tiny.textures[2].width == 256);
        // Out-of-range detail is clamped, not trusted.
        assert_eq!(tatra(-5.0).triangle_count(), tatra(1e-4).triangle_count());
        assert!(tatra(1e-4).triangle_count() > 1000);
    }

    #[test]
    fn generation_is_deterministic() {
        let (a, b) = (tatra(0.02), tatra(0.02));
        assert_eq!(a.meshes.len(), b.meshes.len());
        for (x, y) in a.meshes.iter().zip(&b.meshes) {
            assert_eq!(x.positions, y.positions);
            assert_eq!(x.indices, y.indices);
        }
        let texels = |s: &Scene| match &s.textures[0].data {
            TextureData::Rgba8 { texels, .. } => texels.clone(),
            TextureData::RgbaF32(_) => unreachable!(),
        };
        assert_eq!(texels(&a), texels(&b));
    }

    #[test]
    fn body_and_glass_are_closed_and_outward() {
        let body = mesh::sphere_grid(160, 128, PAINT, body_point);
        assert_watertight(&body);
        let v = mesh::signed_volume(&body);
        // A 4.7 x 1.7 x 1.3 m streamliner: a bit over half its bounding box.
        assert!((4.0..7.5).contains(&v), "body volume {v} m^3");
        let (lo, hi) = mesh::bounds([&body]);
        assert!((hi.x - lo.x - 2.0 * HALF_LENGTH).abs() < 0.01);
        assert!((1.5..1.8).contains(&(hi.z - lo.z)) && (1.45..1.6).contains(&hi.y), "{lo} {hi}");
        let (windows, _) = mesh::partition(&body, |c| is_window((c[0] + c[1] + c[2]) / 3.0));
        let glass = mesh::shell(&windows, 0.002, 0.008, GLASS);
        assert_watertight(&glass);
        assert!(mesh::signed_volume(&glass) > 0.0);
    }

    #[test]
    fn camera_frames_the_car_on_the_ground() {
        let s = tatra(0.05);
        let (lo, hi) = mesh::bounds(car_meshes(&s));
        let centre = 0.5 * (lo + hi);
        let ndc = project(&s.camera, centre, 16.0 / 9.0).expect("car behind the camera");
        assert!(ndc.abs().max_element() < 0.3, "car centre at {ndc}");
        // The whole car is in a 3:2 frame, and fills a good part of it.
        let mut extent = Vec2::ZERO;
        for k in 0..8 {
            let corner = Vec3::select(glam::BVec3::new(k & 1 != 0, k & 2 != 0, k & 4 != 0), hi, lo);
            let p = project(&s.camera, corner, 1.5).expect("corner behind the camera");
            assert!(p.abs().max_element() < 1.0, "corner {corner} at {p}");
            extent = extent.max(p.abs());
        }
        assert!(extent.x > 0.4, "car too small in frame: {extent}");
        // Eye height, pinhole, and the car stands on the ground.
        assert!((1.2..2.0).contains(&s.camera.position.y) && s.camera.aperture_radius == 0.0);
        assert!((35.0..=40.0).contains(&s.camera.vfov_deg));
        assert!(lo.y.abs() < 0.01 && ground_height(0.0, 0.0) == 0.0, "car bottom at {}", lo.y);
        // The whole scene: 300 m of ground, gentle hills.
        let (glo, ghi) = mesh::bounds(&s.meshes);
        assert!((ghi.x - glo.x - 300.0).abs() < 0.5 && (ghi.z - glo.z - 300.0).abs() < 0.5);
        assert!(glo.y > -15.0 && ghi.y < 20.0, "ground heights {glo} .. {ghi}");
    }

    /// Solid angle of the env-map texel in `row` of a `width x height` map.
    fn texel_solid_angle(row: u32, width: u32, height: u32) -> f64 {
        let theta = std::f64::consts::PI * (row as f64 + 0.5) / height as f64;
        (std::f64::consts::TAU / width as f64) * (std::f64::consts::PI / height as f64) * theta.sin()
    }

    #[test]
    fn brightest_sky_texel_is_the_sun() {
        for width in [256u32, 1024] {
            let sky = sky(width, width / 2);
            let TextureData::RgbaF32(texels) = &sky.data else { panic!("sky is not HDR") };
            let lum = |c: &[f32; 4]| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
            let (k, _) = texels.iter().enumerate().max_by(|a, b| lum(a.1).total_cmp(&lum(b.1))).unwrap();
            let d = texel_direction(k as u32 % width, k as u32 / width, width, width / 2);
            // Back through the documented mapping: u = 0.5 + atan2(z, x) / 2pi,
            // v = 1 - acos(y) / pi, row 0 = v = 1 (the top).
            let u = 0.5 + d.z.atan2(d.x) / TAU;
            let v = 1.0 - d.y.acos() / PI;
            assert!((u * width as f32 - 0.5 - (k as u32 % width) as f32).abs() < 1e-2);
            assert!(((1.0 - v) * (width / 2) as f32 - 0.5 - (k as u32 / width) as f32).abs() < 1e-2);
            let angle = d.dot(sun_direction()).clamp(-1.0, 1.0).acos().to_degrees();
            assert!(angle < 1.0, "{width}: brightest texel {angle} degrees from the sun");
            let e = d.y.asin().to_degrees();
            assert!((30.0..40.0).contains(&e), "sun elevation {e}");
        }
    }

    #[test]
    fn sun_dominates_and_sky_is_blue() {
        let (w, h) = (1024u32, 512u32);
        let map = sky(w, h);
        let TextureData::RgbaF32(texels) = &map.data else { panic!("sky is not HDR") };
        let sun = sun_direction();
        let cos_r = (SUN_RADIUS_DEG.to_radians() * 2.0).cos();
        // Irradiance on a horizontal plane from the sun texels and from the rest.
        let (mut e_sun, mut e_sky, mut sky_mean, mut sky_omega) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for (k, c) in texels.iter().enumerate() {
            let (col, row) = (k as u32 % w, k as u32 / w);
            let d = texel_direction(col, row, w, h);
            let omega = texel_solid_angle(row, w, h);
            let l = (0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]) as f64;
            let e = l * omega * d.y.max(0.0) as f64;
            if d.dot(sun) > cos_r {
                e_sun += e;
            } else if d.y > 0.0 {
                e_sky += e;
                sky_mean += l * omega;
                sky_omega += omega;
            }
        }
        let ratio = e_sun / e_sky;
        assert!((2.0..10.0).contains(&ratio), "sun / sky irradiance {ratio}");
        let sky_mean = sky_mean / sky_omega;
        let sun_l = 0.2126 * SUN_RADIANCE.x + 0.7152 * SUN_RADIANCE.y + 0.0722 * SUN_RADIANCE.z;
        let contrast = sun_l as f64 / sky_mean;
        assert!((2e4..5e4).contains(&contrast), "sun / sky radiance {contrast}");
        // The sun's energy survives the rasterisation: integral over the disk.
        let disk = PI * SUN_RADIUS_DEG.to_radians().powi(2);
        let expected = sun_l as f64 * disk as f64 * sun.y as f64;
        assert!((e_sun / expected - 1.0).abs() < 0.1, "sun irradiance {e_sun} vs {expected}");
        // Blue zenith, bright horizon, dim ground.
        let zenith = sky_radiance(Vec3::Y);
        let horizon = sky_radiance(Vec3::new(-1.0, 0.02, 0.0).normalize());
        let ground = sky_radiance(Vec3::new(-1.0, -0.3, 0.0).normalize());
        assert!(zenith.z > 2.0 * zenith.x && horizon.x > 2.0 * zenith.x);
        assert!(ground.max_element() < 0.25 * horizon.min_element());
    }

    #[test]
    #[ignore = "timing report; run with --ignored --nocapture"]
    fn report_full_detail_timing() {
        let t = std::time::Instant::now();
        let s = tatra(1.0);
        let dt = t.elapsed();
        eprintln!("tatra(1.0): {} triangles, {} meshes, {dt:?}", s.triangle_count(), s.meshes.len());
        for m in &s.meshes {
            eprintln!("  {:<16} {:>8} triangles {:>8} vertices", m.name, m.indices.len(), m.positions.len());
        }
    }
}
