//! Eight paths shaded at once: the bounce of a path that hit a diffuse,
//! non-emitting surface and picked an emissive triangle for
//! next-event estimation, the common case of interior scenes, computed for
//! eight paths in one instruction stream.
//!
//! The integrator gathers each such path's hit and random numbers into
//! lane `i` of a [`DiffuseHits`] (one array of eight per quantity), and
//! [`shade_diffuse`] computes all lanes in one loop that the compiler
//! vectorizes (AVX2: one 256-bit vector per quantity; SSE2: two). The
//! path's ray and throughput stay in lane `i` of a [`DiffuseBounces`] from
//! one lane bounce to the next: the integrator traces the rays from there
//! and copies them into the path only where a bounce goes through the
//! one-path code (and into the lane where a path comes from it). Every
//! other hit goes through the one-path code.
//!
//! A lane's arithmetic is the one-path code's, operation for operation, so
//! that a path's value does not depend on how it was shaded: glam's `Vec3A`
//! (SSE) operations are written as the same `f32` operations on `Vec3`
//! (dot products `(x x' + y y') + z z'`, cross products in glam's order,
//! `normalize` a division by the length, `normalize_or_zero` a product
//! with the reciprocal length), and the sampling functions are the very
//! ones the one-path code calls. Nothing is skipped where a lane's path
//! ends: every quantity is computed, and the flags say which apply, so the
//! loop has no branches that keep it from being vectorized.

use super::geometry::{FLOAT_SCALE, INT_SCALE, ORIGIN};
use crate::sampling;
use crate::sobol;
use core::f32::consts::{FRAC_1_PI, FRAC_PI_4};

/// Paths shaded at once (one AVX2 vector of `f32`).
pub(crate) const LANES: usize = 8;

/// One quantity of every lane.
pub(crate) type Lanes = [f32; LANES];

/// One vector quantity of every lane: `[x, y, z]`, each an array of lanes.
pub(crate) type Lanes3 = [Lanes; 3];

/// The dimensions of a bounce that [`shade_diffuse`] reads (the light
/// pick is made before, by the one-path code's table search).
pub(crate) const LANE_DIMS: [u32; 5] = [sobol::BSDF_U, sobol::BSDF_V, sobol::LIGHT_U, sobol::LIGHT_V, sobol::TERMINATE];

/// One condition of every lane: all bits set where it holds, none where
/// it does not (the form that vector comparisons give and selects take).
pub(crate) type Mask = [u32; LANES];

/// The dimensions of one bounce.
const BOUNCE_DIMS: usize = sobol::DIMS_PER_BOUNCE as usize;

/// What shading needs of a path that hit a diffuse surface, besides its
/// state in [`DiffuseBounces`]: the hit, its bounce's random numbers and
/// the light it picked.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct DiffuseHits {
    /// The hit point, the triangle's stored normal e1 x e2 and the
    /// interpolation of its vertex normals, as
    /// [`hit_geometry`](super::geometry::hit_geometry) gives them.
    pub p: Lanes3,
    pub n: Lanes3,
    pub ns: Lanes3,
    /// The base colour (times its texture at the hit).
    pub albedo: Lanes3,
    /// The bounce's random numbers in [0, 1), shifted as
    /// `SampleDims::bounce` shifts them (indexed by `sobol::BSDF_U` and the
    /// like; only the dimensions in [`LANE_DIMS`] are read).
    pub dims: [Lanes; BOUNCE_DIMS],
    /// Whether Russian roulette applies after this bounce.
    pub roulette: Mask,
    /// The picked light triangle, its probability and emitted radiance (not
    /// black), and whether it emits on both sides.
    pub light_v0: Lanes3,
    pub light_e1: Lanes3,
    pub light_e2: Lanes3,
    pub light_pmf: Lanes,
    pub light_emission: Lanes3,
    pub light_two_sided: Mask,
}

/// The state of the paths in the lanes. Before [`shade_diffuse`], `d` and
/// `throughput` are those of the ray that made the hit; after it, the
/// next ray where the path goes on, and the shadow ray with what it brings
/// where the light sample counts.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct DiffuseBounces {
    /// The path goes on with ray (`o`, `d`), `throughput` and MIS `pdf`.
    pub live: Mask,
    pub o: Lanes3,
    pub d: Lanes3,
    pub throughput: Lanes3,
    pub pdf: Lanes,
    /// The shading frame's normal (on the viewer's side), the axis of the
    /// bounce for a constant environment's density (`light::env_axis`).
    pub axis: Lanes3,
    /// The light sample counts: its shadow ray and what it adds if the ray
    /// is not blocked (set whether or not the path goes on).
    pub shadow: Mask,
    pub shadow_origin: Lanes3,
    pub shadow_dir: Lanes3,
    pub shadow_tmax: Lanes,
    pub shadow_light: Lanes3,
}

/// One `f32` per lane. Every operation is a loop over the lanes with one
/// IEEE operation each, which the compiler turns into one vector
/// instruction (two on SSE2).
#[derive(Clone, Copy, Debug)]
struct F(Lanes);

/// A [`Mask`] with its operations.
#[derive(Clone, Copy, Debug)]
struct M(Mask);

/// A vector per lane, one [`F`] per axis.
#[derive(Clone, Copy, Debug)]
struct V3 {
    x: F,
    y: F,
    z: F,
}

#[inline(always)]
fn lanes<T>(f: impl FnMut(usize) -> T) -> [T; LANES] {
    std::array::from_fn(f)
}

/// [`lanes`] by a loop, for the closures that call the scalar sampling
/// functions: for those `std::array::from_fn`'s inner function is left out
/// of line, compiled for the baseline and called from the kernel's
/// x86-64-v3 loop (2% of the Cornell box's instructions).
#[inline(always)]
fn lanes_inline<T: Copy + Default>(mut f: impl FnMut(usize) -> T) -> [T; LANES] {
    let mut out = [T::default(); LANES];
    for (i, o) in out.iter_mut().enumerate() {
        *o = f(i);
    }
    out
}

impl F {
    #[inline(always)]
    fn splat(x: f32) -> F {
        F([x; LANES])
    }

    #[inline(always)]
    fn map(self, f: impl Fn(f32) -> f32) -> F {
        F(lanes(|i| f(self.0[i])))
    }

    #[inline(always)]
    fn zip(self, o: F, f: impl Fn(f32, f32) -> f32) -> F {
        F(lanes(|i| f(self.0[i], o.0[i])))
    }

    #[inline(always)]
    fn test(self, o: F, f: impl Fn(f32, f32) -> bool) -> M {
        M(lanes(|i| if f(self.0[i], o.0[i]) { !0 } else { 0 }))
    }

    #[inline(always)]
    fn bits(self) -> [u32; LANES] {
        lanes(|i| self.0[i].to_bits())
    }

    #[inline(always)]
    fn from_bits(b: [u32; LANES]) -> F {
        F(lanes(|i| f32::from_bits(b[i])))
    }

    #[inline(always)]
    fn sqrt(self) -> F {
        self.map(f32::sqrt)
    }

    #[inline(always)]
    fn abs(self) -> F {
        self.map(f32::abs)
    }

    /// `f32::max` per lane (NaN gives the other operand).
    #[inline(always)]
    fn max(self, o: F) -> F {
        self.zip(o, f32::max)
    }

    #[inline(always)]
    fn min(self, o: F) -> F {
        self.zip(o, f32::min)
    }

    #[inline(always)]
    fn lt(self, o: F) -> M {
        self.test(o, |a, b| a < b)
    }

    #[inline(always)]
    fn gt(self, o: F) -> M {
        self.test(o, |a, b| a > b)
    }

    #[inline(always)]
    fn le(self, o: F) -> M {
        self.test(o, |a, b| a <= b)
    }

    #[inline(always)]
    fn ge(self, o: F) -> M {
        self.test(o, |a, b| a >= b)
    }

    #[inline(always)]
    fn eq(self, o: F) -> M {
        self.test(o, |a, b| a == b)
    }

    #[inline(always)]
    fn is_nan(self) -> M {
        self.test(self, |a, b| a != b)
    }

    /// `f32::is_finite`: neither infinite nor NaN.
    #[inline(always)]
    fn is_finite(self) -> M {
        self.abs().lt(F::splat(f32::INFINITY))
    }

    /// `1.0f32.copysign(self)` per lane.
    #[inline(always)]
    fn sign(self) -> F {
        self.map(|x| 1.0f32.copysign(x))
    }
}

macro_rules! lane_op {
    ($op:ident, $f:ident, $sym:tt) => {
        impl std::ops::$op for F {
            type Output = F;
            #[inline(always)]
            fn $f(self, o: F) -> F {
                self.zip(o, |a, b| a $sym b)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl std::ops::Neg for F {
    type Output = F;
    #[inline(always)]
    fn neg(self) -> F {
        self.map(|x| -x)
    }
}

impl M {
    /// `a` where the condition holds, `b` elsewhere.
    #[inline(always)]
    fn select(self, a: F, b: F) -> F {
        let (a, b) = (a.bits(), b.bits());
        F::from_bits(lanes(|i| (a[i] & self.0[i]) | (b[i] & !self.0[i])))
    }

    #[inline(always)]
    fn select3(self, a: V3, b: V3) -> V3 {
        V3 { x: self.select(a.x, b.x), y: self.select(a.y, b.y), z: self.select(a.z, b.z) }
    }
}

macro_rules! mask_op {
    ($op:ident, $f:ident, $sym:tt) => {
        impl std::ops::$op for M {
            type Output = M;
            #[inline(always)]
            fn $f(self, o: M) -> M {
                M(lanes(|i| self.0[i] $sym o.0[i]))
            }
        }
    };
}
mask_op!(BitAnd, bitand, &);
mask_op!(BitOr, bitor, |);

impl std::ops::Not for M {
    type Output = M;
    #[inline(always)]
    fn not(self) -> M {
        M(lanes(|i| !self.0[i]))
    }
}

impl V3 {
    #[inline(always)]
    fn load(a: &Lanes3) -> V3 {
        V3 { x: F(a[0]), y: F(a[1]), z: F(a[2]) }
    }

    #[inline(always)]
    fn store(self, a: &mut Lanes3) {
        *a = [self.x.0, self.y.0, self.z.0];
    }

    #[inline(always)]
    fn splat(x: f32, y: f32, z: f32) -> V3 {
        V3 { x: F::splat(x), y: F::splat(y), z: F::splat(z) }
    }

    #[inline(always)]
    fn add(self, o: V3) -> V3 {
        V3 { x: self.x + o.x, y: self.y + o.y, z: self.z + o.z }
    }

    #[inline(always)]
    fn sub(self, o: V3) -> V3 {
        V3 { x: self.x - o.x, y: self.y - o.y, z: self.z - o.z }
    }

    /// Component by component.
    #[inline(always)]
    fn mul(self, o: V3) -> V3 {
        V3 { x: self.x * o.x, y: self.y * o.y, z: self.z * o.z }
    }

    /// `s * self` (glam's `f32 * Vec3`: each component times `s`).
    #[inline(always)]
    fn scale(self, s: F) -> V3 {
        V3 { x: self.x * s, y: self.y * s, z: self.z * s }
    }

    /// `self / s`, a division per component.
    #[inline(always)]
    fn div(self, s: F) -> V3 {
        V3 { x: self.x / s, y: self.y / s, z: self.z / s }
    }

    #[inline(always)]
    fn neg(self) -> V3 {
        V3 { x: -self.x, y: -self.y, z: -self.z }
    }

    /// `(x x' + y y') + z z'`, as glam sums.
    #[inline(always)]
    fn dot(self, o: V3) -> F {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    /// glam's cross product (each product pair in its order).
    #[inline(always)]
    fn cross(self, o: V3) -> V3 {
        V3 { x: self.y * o.z - o.y * self.z, y: self.z * o.x - o.z * self.x, z: self.x * o.y - o.x * self.y }
    }

    #[inline(always)]
    fn length(self) -> F {
        self.dot(self).sqrt()
    }

    /// `is_black` per lane: every component +0 or -0.
    #[inline(always)]
    fn is_black(self) -> M {
        let (x, y, z) = (self.x.bits(), self.y.bits(), self.z.bits());
        M(lanes(|i| if (x[i] | y[i] | z[i]) << 1 == 0 { !0 } else { 0 }))
    }
}

/// `Frame` per lane: tangent, bitangent, normal.
#[derive(Clone, Copy)]
struct LaneFrame {
    t: V3,
    b: V3,
    n: V3,
}

impl LaneFrame {
    /// `Frame::from_normal`, operation for operation.
    #[inline(always)]
    fn from_normal(n: V3) -> LaneFrame {
        let sign = n.z.sign();
        let a = F::splat(-1.0) / (sign + n.z);
        let b = n.x * n.y * a;
        LaneFrame {
            t: V3 { x: F::splat(1.0) + sign * n.x * n.x * a, y: sign * b, z: -sign * n.x },
            b: V3 { x: b, y: sign + n.y * n.y * a, z: -n.y },
            n,
        }
    }

    #[inline(always)]
    fn to_local(self, v: V3) -> V3 {
        V3 { x: v.dot(self.t), y: v.dot(self.b), z: v.dot(self.n) }
    }

    /// `t * v.x + b * v.y + n * v.z`.
    #[inline(always)]
    fn to_world(self, v: V3) -> V3 {
        self.t.scale(v.x).add(self.b.scale(v.y)).add(self.n.scale(v.z))
    }
}

/// `sampling::sin_cos_quarter` per lane.
#[inline(always)]
fn sin_cos_quarter(x: F) -> (F, F) {
    let sc: [(f32, f32); LANES] = lanes_inline(|i| sampling::sin_cos_quarter(x.0[i]));
    (F(lanes(|i| sc[i].0)), F(lanes(|i| sc[i].1)))
}

/// `sampling::sample_cosine_hemisphere` per lane.
#[inline(always)]
fn sample_cosine_hemisphere(ux: F, uy: F) -> V3 {
    let (one, two) = (F::splat(1.0), F::splat(2.0));
    let (ox, oy) = (two * ux - one, two * uy - one);
    let (ax, ay) = (ox.abs().bits(), oy.abs().bits());
    let wide: [u32; LANES] = lanes_inline(|i| sampling::mask_if_greater(f32::from_bits(ax[i]), f32::from_bits(ay[i])));
    let order = |x: F, y: F| {
        let pairs: [(f32, f32); LANES] = lanes_inline(|i| sampling::ordered(wide[i], x.0[i], y.0[i]));
        (F(lanes(|i| pairs[i].0)), F(lanes(|i| pairs[i].1)))
    };
    let (r, across) = order(ox, oy);
    let (s, c) = sin_cos_quarter(F::splat(FRAC_PI_4) * (across / r));
    let (x, y) = order(r * c, r * s);
    let zero = F::splat(0.0);
    let center = ox.eq(zero) & oy.eq(zero);
    let (x, y) = (center.select(zero, x), center.select(zero, y));
    let z = (one - (x * x + y * y)).max(zero).sqrt();
    V3 { x, y, z }
}

/// `sampling::power_heuristic(1.0, f, 1.0, g)` per lane.
#[inline(always)]
fn power_heuristic(f: F, g: F) -> F {
    let (zero, one) = (F::splat(0.0), F::splat(1.0));
    let (f, g) = (one * f, one * g);
    let full = !g.gt(zero) | f.eq(F::splat(f32::INFINITY));
    let none = !f.gt(zero);
    let r = g / f;
    full.select(one, none.select(zero, one / (one + r * r)))
}

/// `geometry::offset_ray_origin` per lane (its per-axis definition).
#[inline(always)]
fn offset_ray_origin(p: V3, n: V3) -> V3 {
    V3 { x: nudge(p.x, n.x), y: nudge(p.y, n.y), z: nudge(p.z, n.z) }
}

/// `geometry::nudge` per lane.
#[inline(always)]
fn nudge(p: F, n: F) -> F {
    let near = p + F::splat(FLOAT_SCALE) * n;
    // `as i32` on each lane, but for the saturation of values beyond 2^30
    // (never reached: `n` is a unit normal), written so that it needs no
    // range checks: NaN is 0, as `as` makes it, and the rest is clamped
    // into the range first.
    let scaled = F::splat(INT_SCALE) * n;
    let limit = F::splat(1073741824.0);
    let scaled = scaled.is_nan().select(F::splat(0.0), scaled).max(-limit).min(limit);
    // SAFETY: every lane is finite and within +-2^30, so it truncates to a
    // representable `i32`.
    let of: [i32; LANES] = lanes(|i| unsafe { scaled.0[i].to_int_unchecked::<i32>() });
    let negative = p.lt(F::splat(0.0));
    let pb = p.bits();
    let far = F::from_bits(lanes(|i| {
        let of = if negative.0[i] != 0 { of[i].wrapping_neg() } else { of[i] };
        (pb[i] as i32).wrapping_add(of) as u32
    }));
    p.abs().lt(F::splat(ORIGIN)).select(near, far)
}

/// Shade every lane of `h`, whose ray directions and throughputs are those
/// in `out`: `Path::advance` of the one-path code for a diffuse hit, with
/// its early returns as conditions; the next rays into `out`. Lanes that
/// hold no gathered path give values that the caller ignores.
#[inline(always)]
pub(crate) fn shade_diffuse(h: &DiffuseHits, out: &mut DiffuseBounces) {
    let (zero, one) = (F::splat(0.0), F::splat(1.0));
    let (d, throughput) = (V3::load(&out.d), V3::load(&out.throughput));
    // The surface point (`surface_point`).
    let (p, cross) = (V3::load(&h.p), V3::load(&h.n));
    let len = cross.length();
    let ng = len.gt(zero).select3(cross.div(len), V3::splat(0.0, 0.0, 1.0));
    let ns = V3::load(&h.ns);
    let rcp = one / ns.length();
    let ns = (rcp.is_finite() & rcp.gt(zero)).select3(ns.scale(rcp), V3::splat(0.0, 0.0, 0.0));
    let degenerate = ns.x.eq(zero) & ns.y.eq(zero) & ns.z.eq(zero);
    let ns = degenerate.select3(ng, ns.dot(ng).lt(zero).select3(ns.neg(), ns));
    let front = ng.dot(d).lt(zero);

    // The shading frame on the side the ray came from.
    let wo = d.neg();
    let ng = front.select3(ng, ng.neg());
    let ns = ng.dot(ns).lt(zero).select3(ns.neg(), ns);
    let (a, b) = (ns.dot(wo), ng.dot(wo));
    let (ab, bb) = (a.bits(), b.bits());
    let same_sign = !a.is_nan() & !b.is_nan() & M(lanes(|i| if (ab[i] ^ bb[i]) >> 31 == 0 { !0 } else { 0 }));
    let normal = same_sign.select3(ns, ng);
    normal.store(&mut out.axis);
    let frame = LaneFrame::from_normal(normal);
    let wo_local = frame.to_local(wo);
    let albedo = V3::load(&h.albedo);
    let dim = |k: u32| F(h.dims[k as usize]);

    // The light sample (`sample_light` for a triangle).
    let (lu, lv) = (dim(sobol::LIGHT_U), dim(sobol::LIGHT_V));
    let (half_u, half_v) = (F::splat(0.5) * lu, F::splat(0.5) * lv);
    let larger = |a: F, b: F| a.gt(b).select(a, b);
    let (b1, b2) = (larger(half_u, lu - half_v), larger(half_v, lv - half_u));
    let (le1, le2) = (V3::load(&h.light_e1), V3::load(&h.light_e2));
    let q = V3::load(&h.light_v0).add(le1.scale(b1)).add(le2.scale(b2));
    let lcross = le1.cross(le2);
    let area = F::splat(0.5) * lcross.length();
    let to_light = q.sub(p);
    let dist2 = to_light.dot(to_light);
    let dist = dist2.sqrt();
    let wi = to_light.div(dist);
    let cos_light = -lcross.div(lcross.length()).dot(wi);
    let lit = cos_light.gt(zero) | M(h.light_two_sided);
    let radiance = lit.select3(V3::load(&h.light_emission), V3::splat(0.0, 0.0, 0.0));
    let sampled = !(area.le(zero) | dist2.le(zero)) & !(radiance.is_black() | cos_light.eq(zero));
    let light_pdf = F(h.light_pmf) * dist2 / (area * cos_light.abs());

    // Its contribution (`Bsdf::eval` of the diffuse lobe) and shadow ray.
    let same_side = wi.dot(ng).gt(zero);
    let wi_local = frame.to_local(wi);
    let upper = wo_local.z.gt(zero) & wi_local.z.gt(zero);
    let bsdf_pdf = upper.select(wi_local.z * F::splat(FRAC_1_PI), zero);
    let f = upper.select3(albedo.scale(bsdf_pdf), V3::splat(0.0, 0.0, 0.0));
    out.shadow = (sampled & same_side & !f.is_black()).0;
    offset_ray_origin(p, ng).store(&mut out.shadow_origin);
    wi.store(&mut out.shadow_dir);
    out.shadow_tmax = dist.is_finite().select(dist * F::splat(1.0 - 1e-4), F::splat(f32::INFINITY)).0;
    let mis = power_heuristic(light_pdf, bsdf_pdf);
    throughput.mul(f).mul(radiance).scale(mis / light_pdf).store(&mut out.shadow_light);

    // The next direction (`Bsdf::sample` of the diffuse lobe).
    let bs_wi = sample_cosine_hemisphere(dim(sobol::BSDF_U), dim(sobol::BSDF_V));
    let sampled = wo_local.z.gt(zero) & bs_wi.z.gt(zero);
    let wi = frame.to_world(bs_wi);
    let leaves_front = wi.dot(ng).gt(zero);
    let reflects = (bs_wi.z * wo_local.z).gt(zero);
    let towards = wo.dot(ng).gt(zero);
    // `leaves_front == (reflects == towards)`, on all-or-nothing masks.
    let consistent = !(M(lanes(|i| leaves_front.0[i] ^ !(reflects.0[i] ^ towards.0[i]))));
    let live = sampled & consistent & !albedo.is_black();
    let throughput = throughput.mul(albedo);
    let t = throughput;
    let q = t.x.max(t.y).max(t.z).min(one);
    let survives = !(q.is_nan() | q.le(zero) | dim(sobol::TERMINATE).ge(q));
    let roulette = M(h.roulette);
    out.live = (live & (!roulette | survives)).0;
    roulette.select3(throughput.div(q), throughput).store(&mut out.throughput);
    out.pdf = (bs_wi.z * F::splat(FRAC_1_PI)).0;
    offset_ray_origin(p, leaves_front.select3(ng, ng.neg())).store(&mut out.o);
    wi.store(&mut out.d);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::geometry::nudge;
    use crate::sampling::Frame;
    use crate::sampling::XorShift64;
    use glam::{Vec2, Vec3};

    /// Lane functions against the scalar ones, bit for bit, on `n` inputs
    /// drawn by `input` (eight at a time, one per lane).
    fn check<I: Copy + std::fmt::Debug, O: PartialEq + std::fmt::Debug>(
        n: usize,
        mut input: impl FnMut(usize) -> I,
        lane: impl Fn([I; LANES]) -> [O; LANES],
        scalar: impl Fn(I) -> O,
    ) {
        for round in 0..n / LANES {
            let inputs: [I; LANES] = lanes(|i| input(round * LANES + i));
            let got = lane(inputs);
            for (i, got) in got.into_iter().enumerate() {
                assert_eq!(got, scalar(inputs[i]), "input {:?}", inputs[i]);
            }
        }
    }

    fn bits3(v: Vec3) -> [u32; 3] {
        v.to_array().map(f32::to_bits)
    }

    fn v3(vs: &[Vec3; LANES]) -> V3 {
        V3 { x: F(lanes(|i| vs[i].x)), y: F(lanes(|i| vs[i].y)), z: F(lanes(|i| vs[i].z)) }
    }

    fn unv3(v: V3) -> [[u32; 3]; LANES] {
        lanes(|i| bits3(Vec3::new(v.x.0[i], v.y.0[i], v.z.0[i])))
    }

    const SPECIAL: [f32; 10] = [0.0, -0.0, 1.0, -1.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, 1e-40, 3e38, 0.5];

    #[test]
    fn nudge_matches_the_definition() {
        let mut rng = XorShift64(5);
        check(
            80_000,
            |k| {
                let scale = 2f32.powi((rng.next_f32() * 40.0) as i32 - 20);
                let p = (rng.next_f32() * 2.0 - 1.0) * scale;
                let n = if k % 16 == 0 {
                    SPECIAL[k / 16 % SPECIAL.len()].clamp(-1.0, 1.0)
                } else {
                    rng.next_f32() * 2.0 - 1.0
                };
                let p = if k % 16 == 8 { SPECIAL[k / 16 % SPECIAL.len()] } else { p };
                (p, if k % 64 == 0 { f32::NAN } else { n })
            },
            |x| {
                let (p, n) = (F(lanes(|i| x[i].0)), F(lanes(|i| x[i].1)));
                super::nudge(p, n).bits()
            },
            |(p, n)| nudge(p, n).to_bits(),
        );
    }

    #[test]
    fn power_heuristic_matches_the_scalar_one() {
        let mut rng = XorShift64(6);
        check(
            40_000,
            |k| {
                let mut pick = |j: usize| {
                    if (k >> j) % 4 == 0 {
                        SPECIAL[(k >> (j + 2)) % SPECIAL.len()]
                    } else {
                        rng.next_f32() * 10.0
                    }
                };
                (pick(0), pick(5))
            },
            |x| power_heuristic(F(lanes(|i| x[i].0)), F(lanes(|i| x[i].1))).bits(),
            |(f, g)| sampling::power_heuristic(1.0, f, 1.0, g).to_bits(),
        );
    }

    #[test]
    fn cosine_sampling_matches_the_scalar_one() {
        let mut rng = XorShift64(7);
        let edges = [0.0, 0.5, 0.25, 0.75, 1.0 - f32::EPSILON / 2.0];
        check(
            80_000,
            |k| {
                let ux = if k % 7 == 0 { edges[k / 7 % edges.len()] } else { rng.next_f32() };
                let uy = if k % 5 == 0 { edges[k / 5 % edges.len()] } else { rng.next_f32() };
                Vec2::new(ux, uy)
            },
            |u| unv3(sample_cosine_hemisphere(F(lanes(|i| u[i].x)), F(lanes(|i| u[i].y)))),
            |u| bits3(sampling::sample_cosine_hemisphere(u)),
        );
    }

    #[test]
    fn frames_match_the_scalar_ones() {
        let mut rng = XorShift64(8);
        let poles = [Vec3::Z, -Vec3::Z, Vec3::X, Vec3::new(0.0, 0.0, -0.0), Vec3::new(1e-20, 0.0, -1.0)];
        check(
            40_000,
            |k| {
                let n =
                    Vec3::new(rng.next_f32() - 0.5, rng.next_f32() - 0.5, rng.next_f32() - 0.5).normalize_or(Vec3::Y);
                let n = if k % 9 == 0 { poles[k / 9 % poles.len()] } else { n };
                let v = Vec3::new(rng.next_f32() - 0.5, rng.next_f32() - 0.5, rng.next_f32() - 0.5);
                (n, v)
            },
            |x| {
                let frame = LaneFrame::from_normal(v3(&lanes(|i| x[i].0)));
                let v = v3(&lanes(|i| x[i].1));
                let (local, world) = (unv3(frame.to_local(v)), unv3(frame.to_world(v)));
                lanes(|i| (local[i], world[i]))
            },
            |(n, v)| {
                let frame = Frame::from_normal(n);
                (bits3(frame.to_local(v)), bits3(frame.to_world(v)))
            },
        );
    }
}
