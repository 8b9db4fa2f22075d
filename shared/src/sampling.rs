//! Sampling helpers for the path-tracing kernel: orthonormal frames, warps
//! from the unit square to disks, hemispheres, spheres and triangles, the
//! multiple-importance-sampling power heuristic and tabulated 1D CDFs.
//!
//! Conventions: every random input `u` is expected in `[0, 1)` per component
//! (values of exactly 1 are tolerated and stay finite). Densities are with
//! respect to solid angle (sphere / hemisphere) or area (disk), in 1/sr or
//! 1/area. Directions are unit `Vec3`s.

// `!(x > 0.0)` is used on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use core::f32::consts::{FRAC_1_PI, FRAC_PI_2, FRAC_PI_4};
use glam::{Vec2, Vec3};

/// The largest `f32` strictly below 1 (`0x3f7f_ffff`).
pub const ONE_MINUS_EPSILON: f32 = 1.0 - f32::EPSILON / 2.0;

/// A small xorshift64 stream (Marsaglia, 2003) of `f32` in `[0, 1)`. Not
/// used by the kernel, which is quasi-Monte Carlo, but by tests and
/// benchmarks that need reproducible pseudo-random rays. The seed must be
/// nonzero.
#[derive(Clone, Debug)]
pub struct XorShift64(pub u64);

impl XorShift64 {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// Right-handed orthonormal basis: `t` (tangent), `b` (bitangent) and `n`
/// (normal, the local `z` axis), with `t × b = n`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    pub t: Vec3,
    pub b: Vec3,
    pub n: Vec3,
}

impl Frame {
    /// Branchless frame around the unit normal `n` (Duff, Burgess, Christensen,
    /// Hery, Kensler, Liani, Villemin 2017, "Building an orthonormal basis,
    /// revisited", JCGT 6(1)). Stable everywhere including `n = (0, 0, -1)`;
    /// `n` must be unit length (the result is orthonormal only if it is).
    #[inline]
    pub fn from_normal(n: Vec3) -> Frame {
        let sign = 1.0f32.copysign(n.z);
        let a = -1.0 / (sign + n.z);
        let b = n.x * n.y * a;
        Frame {
            t: Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
            b: Vec3::new(b, sign + n.y * n.y * a, -n.y),
            n,
        }
    }

    /// World-space vector to this frame's local coordinates (`z` along `n`).
    #[inline]
    pub fn to_local(&self, v: Vec3) -> Vec3 {
        Vec3::new(v.dot(self.t), v.dot(self.b), v.dot(self.n))
    }

    /// Local coordinates (`z` along `n`) back to world space.
    #[inline]
    pub fn to_world(&self, v: Vec3) -> Vec3 {
        self.t * v.x + self.b * v.y + self.n * v.z
    }
}

/// `sin x` and `cos x` for `|x| <= π/4`, from their Taylor series up to
/// `x^9` and `x^10` (truncation below 2e-9 there, under half an ulp of the
/// result). The kernel computes its own sines so that an image does not
/// depend on the system's libm, which picks different code on different
/// CPUs; it is also shorter than a general `sin_cos`.
#[inline]
pub fn sin_cos_quarter(x: f32) -> (f32, f32) {
    let x2 = x * x;
    let s = x * (1.0 + x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (1.0 / 362_880.0)))));
    let c =
        1.0 + x2 * (-0.5 + x2 * (1.0 / 24.0 + x2 * (-1.0 / 720.0 + x2 * (1.0 / 40_320.0 + x2 * (-1.0 / 3_628_800.0)))));
    (s, c)
}

/// `sin` and `cos` of `2π t` (`t` in turns). The reduction is exact: `4t`
/// splits into the nearest whole quarter turn `k` and a remainder in
/// `[-1/2, 1/2]` quarter turns, both without rounding.
#[inline]
pub fn sin_cos_turns(t: f32) -> (f32, f32) {
    let q = 4.0 * t;
    let k = q.round();
    let (s, c) = sin_cos_quarter((q - k) * FRAC_PI_2);
    match (k as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// `atan z` for `|z| <= tan(π/8)`, from its Taylor series up to `z^15`
/// (truncation below 2e-8 there).
#[inline]
fn atan_eighth(z: f32) -> f32 {
    let z2 = z * z;
    let p = 1.0 / 13.0 + z2 * (-1.0 / 15.0);
    let p = 1.0 / 9.0 + z2 * (-1.0 / 11.0 + z2 * p);
    let p = 1.0 / 5.0 + z2 * (-1.0 / 7.0 + z2 * p);
    z * (1.0 + z2 * (-1.0 / 3.0 + z2 * p))
}

/// `atan2(y, x)` in `(-π, π]`, without the system's libm (see
/// [`sin_cos_quarter`]): the ratio of the smaller to the larger magnitude
/// is in `[0, 1]`, and above `tan(π/8)` is moved below it by
/// `atan r = π/4 + atan((r - 1) / (r + 1))`. `(0, 0)` gives 0.
#[inline(always)]
pub fn atan2(y: f32, x: f32) -> f32 {
    const TAN_PI_8: f32 = 0.414_213_57;
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ay > ax { (ax, ay) } else { (ay, ax) };
    if hi == 0.0 {
        return 0.0;
    }
    let r = lo / hi;
    let mut a = if r > TAN_PI_8 { FRAC_PI_4 + atan_eighth((r - 1.0) / (r + 1.0)) } else { atan_eighth(r) };
    if ay > ax {
        a = FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = core::f32::consts::PI - a;
    }
    if y < 0.0 {
        -a
    } else {
        a
    }
}

/// `acos x` for `x` in `[-1, 1]` (clamped), as `atan2(sqrt(1 - x^2), x)`
/// with `1 - x^2` formed as `(1 - x)(1 + x)`, which keeps it accurate near
/// the poles.
#[inline(always)]
pub fn acos(x: f32) -> f32 {
    let x = x.clamp(-1.0, 1.0);
    atan2(((1.0 - x) * (1.0 + x)).sqrt(), x)
}

/// `e^x` for `x <= 0` from IEEE additions and multiplications only (no
/// libm, so every machine gives the same bits): `x = k ln 2 + r` with
/// `|r| <= ln 2 / 2`, a degree-7 Taylor polynomial of `e^r` (relative error
/// below 3e-7), scaled by `2^k` through the exponent bits. 0 below -87
/// (where `e^x` leaves the normal floats), 1 for `x >= 0`, NaN gives 0.
#[inline]
pub fn exp_neg(x: f32) -> f32 {
    if x.is_nan() || x < -87.0 {
        return 0.0;
    }
    if x >= 0.0 {
        return 1.0;
    }
    let k = (x * std::f32::consts::LOG2_E - 0.5).ceil();
    // ln 2 in two parts, so that k ln 2 is exact to f32 precision.
    let r = (x - k * 0.693_145_75) - k * 1.428_606_8e-6;
    let mut p = 1.0 / 5040.0;
    for c in [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = p * r + c;
    }
    p * f32::from_bits(((k as i32 + 127) as u32) << 23)
}

/// Uniform point on the unit disk by the concentric (Shirley-Chiu 1997)
/// mapping, which keeps strata compact. Density `1/π` per unit area.
#[inline]
pub fn sample_concentric_disk(u: Vec2) -> Vec2 {
    let o = 2.0 * u - Vec2::ONE;
    if o.x == 0.0 && o.y == 0.0 {
        return Vec2::ZERO;
    }
    // Where |x| > |y|: θ = π/4 (y/x), within [-π/4, π/4]. Elsewhere
    // θ = π/2 - a with a = π/4 (x/y): cos θ = sin a, sin θ = cos a. Both
    // cases share one division, one sine and cosine. Which one applies is
    // a coin toss that a branch would mispredict, and LLVM turns scalar
    // float selections (even `select_unpredictable`) into branches here,
    // so the two orders are picked by an integer mask (`ordered`).
    let wide = mask_if_greater(o.x.abs(), o.y.abs());
    let (r, across) = ordered(wide, o.x, o.y);
    let (s, c) = sin_cos_quarter(FRAC_PI_4 * (across / r));
    let (x, y) = ordered(wide, r * c, r * s);
    Vec2::new(x, y)
}

/// All ones when `a > b`, for non-negative, non-NaN `a` and `b` (whose bit
/// patterns order as the values do), else zero: the sign of the difference
/// of the bit patterns, not a comparison that the compiler could branch on.
#[inline(always)]
pub(crate) fn mask_if_greater(a: f32, b: f32) -> u32 {
    ((b.to_bits() as i32).wrapping_sub(a.to_bits() as i32) >> 31) as u32
}

/// `(x, y)` where `mask` is all ones, `(y, x)` where it is zero, by bit
/// operations.
#[inline(always)]
pub(crate) fn ordered(mask: u32, x: f32, y: f32) -> (f32, f32) {
    let (x, y) = (x.to_bits(), y.to_bits());
    let swap = (x ^ y) & !mask;
    (f32::from_bits(x ^ swap), f32::from_bits(y ^ swap))
}

/// Cosine-weighted direction on the `z >= 0` hemisphere (concentric disk
/// point lifted to the hemisphere, Malley's method). Density
/// [`cosine_hemisphere_pdf`]`(z)`. `z` is 0 only on the disk's rim (`u` on
/// the square's border).
#[inline]
pub fn sample_cosine_hemisphere(u: Vec2) -> Vec3 {
    let d = sample_concentric_disk(u);
    let z = (1.0 - d.length_squared()).max(0.0).sqrt();
    Vec3::new(d.x, d.y, z)
}

/// Solid-angle density of [`sample_cosine_hemisphere`]: `max(cos θ, 0) / π`.
#[inline]
pub fn cosine_hemisphere_pdf(cos_theta: f32) -> f32 {
    cos_theta.max(0.0) * FRAC_1_PI
}

/// Uniform direction on the unit sphere (`z = 1 - 2 u.x`, `φ = 2π u.y`).
/// Density [`uniform_sphere_pdf`].
#[inline]
pub fn sample_uniform_sphere(u: Vec2) -> Vec3 {
    let z = 1.0 - 2.0 * u.x;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (s, c) = sin_cos_turns(u.y);
    Vec3::new(r * c, r * s, z)
}

/// Solid-angle density of [`sample_uniform_sphere`]: `1 / (4π)`.
#[inline]
pub fn uniform_sphere_pdf() -> f32 {
    0.25 * FRAC_1_PI
}

/// Uniform barycentrics `(b1, b2)` on a triangle, `b0 = 1 - b1 - b2`, for the
/// point `b0 p0 + b1 p1 + b2 p2`; density `1 / area`. Uses the low-distortion
/// map of Heitz 2019, "A low-distortion map between triangle and square"
/// (each half of the square maps linearly to half of the triangle; no sqrt).
/// `b1, b2 >= 0` and `b1 + b2 <= max(u.x, u.y)`.
#[inline]
pub fn sample_uniform_triangle(u: Vec2) -> (f32, f32) {
    // Above the diagonal b1 = x / 2 and b2 = y - b1, below it b2 = y / 2
    // and b1 = x - b2. Above it x - y / 2 < x / 2 and y - x / 2 > y / 2,
    // below it the reverse (rounding keeps the order, and on the diagonal
    // both are equal), so each coordinate is the larger of its two forms:
    // no branch on which half `u` is in, a coin toss.
    // (`a > b ? a : b` is one `maxss`; `f32::max` adds NaN handling that
    // these never need.)
    let larger = |a: f32, b: f32| if a > b { a } else { b };
    let (half_x, half_y) = (0.5 * u.x, 0.5 * u.y);
    (larger(half_x, u.x - half_y), larger(half_y, u.y - half_x))
}

/// Power heuristic (β = 2) weight of strategy `f` when combined with `g`:
/// `(nf f_pdf)² / ((nf f_pdf)² + (ng g_pdf)²)`, always in `[0, 1]`, never
/// NaN. Returns 1 when `ng g_pdf` is 0 (or not positive / NaN), 1 when
/// `nf f_pdf` is infinite, 0 when `nf f_pdf` is 0 (or NaN) and `g` is not.
/// Evaluated as `1 / (1 + (g/f)²)`, so it does not overflow or underflow.
#[inline]
pub fn power_heuristic(nf: f32, f_pdf: f32, ng: f32, g_pdf: f32) -> f32 {
    let f = nf * f_pdf;
    let g = ng * g_pdf;
    if !(g > 0.0) || f == f32::INFINITY {
        return 1.0;
    }
    if !(f > 0.0) {
        return 0.0;
    }
    let r = g / f;
    1.0 / (1.0 + r * r)
}

/// `v == Vec3::ZERO` (every component +0 or -0; NaN is not zero) without
/// a compare and branch per component: the bits of the three components
/// with the sign shifted out.
#[inline(always)]
pub fn is_black(v: Vec3) -> bool {
    (v.x.to_bits() | v.y.to_bits() | v.z.to_bits()) << 1 == 0
}

/// Samples a tabulated piecewise-constant distribution.
///
/// `cdf` holds `n + 1` non-decreasing values with `cdf[0] == 0` and
/// `cdf[n] == 1` (as [`build_cdf`] makes). Returns `(i, pmf, u_remapped)`:
/// the bin `i` in `[0, n-1]` with `cdf[i] <= u < cdf[i+1]`, its probability
/// `pmf = cdf[i+1] - cdf[i]`, and `u` rescaled to `[0, 1)` within the bin (a
/// fresh uniform sample for reuse).
///
/// Zero-width bins are never returned. `u` is clamped to `[0, cdf[n])`: `u <= 0`
/// gives the first bin of nonzero width, `u >= 1` the last one, NaN counts as
/// 0. Never panics: with fewer than 2 entries, or a last entry that is not
/// positive and finite, the result has `pmf == 0` (callers treat it as "no
/// sample"). Binary search, `O(log n)`, no allocation.
#[inline]
pub fn sample_cdf(cdf: &[f32], u: f32) -> (usize, f32, f32) {
    match CdfSampler::new(cdf) {
        Some(sampler) => sampler.sample(u),
        None => (0, 0.0, 0.0),
    }
}

/// [`sample_cdf`] for many draws from one table: what depends on the
/// table alone taken once.
#[derive(Clone, Copy, Debug)]
pub struct CdfSampler<'a> {
    cdf: &'a [f32],
    /// Largest float strictly below the last entry (0 when that is not
    /// positive and finite), so that a clamped `u` is always below it.
    u_max: f32,
}

impl<'a> CdfSampler<'a> {
    /// `None` for a table of fewer than 2 entries.
    #[inline]
    pub fn new(cdf: &'a [f32]) -> Option<CdfSampler<'a>> {
        let top = *cdf.get(1..)?.last()?;
        let u_max = if top > 0.0 && top.is_finite() { f32::from_bits(top.to_bits() - 1) } else { 0.0 };
        Some(CdfSampler { cdf, u_max })
    }

    /// [`sample_cdf`]`(cdf, u)`.
    #[inline]
    pub fn sample(&self, u: f32) -> (usize, f32, f32) {
        let (cdf, n) = (self.cdf, self.cdf.len() - 1);
        // `f32::max` returns the other operand for NaN: NaN maps to 0.
        let u = u.max(0.0).min(self.u_max);
        // Count of cdf[1..n] entries <= u: the bin whose [cdf[i], cdf[i+1])
        // contains u, skipping zero-width bins. Always in [0, n-1].
        let i = cdf[1..n].partition_point(|&c| c <= u);
        let lo = cdf[i];
        let pmf = cdf[i + 1] - lo;
        if pmf > 0.0 {
            let r = ((u - lo) / pmf).clamp(0.0, ONE_MINUS_EPSILON);
            (i, pmf, r)
        } else {
            (i, 0.0, 0.0)
        }
    }
}

/// Builds the CDF of `weights` for [`sample_cdf`]: `n + 1` entries,
/// `cdf[0] = 0`, `cdf[n] = 1` exactly, non-decreasing, and equal consecutive
/// entries for zero weights. Negative, NaN and infinite weights count as 0.
/// If every weight is 0 the CDF is uniform (`cdf[i] = i / n`). Returns the
/// CDF and the total of the valid weights (summed in `f64`, then rounded to
/// `f32`; 0 for the uniform fallback). Empty `weights` give `[0.0]` and 0.
pub fn build_cdf(weights: &[f32]) -> (Vec<f32>, f32) {
    let n = weights.len();
    let clean = |w: f32| {
        if w.is_finite() && w > 0.0 {
            w as f64
        } else {
            0.0
        }
    };
    let mut cdf = Vec::with_capacity(n + 1);
    cdf.push(0.0f32);
    let total: f64 = weights.iter().map(|&w| clean(w)).sum();
    if total > 0.0 {
        let mut acc = 0.0f64;
        for &w in weights {
            acc += clean(w);
            cdf.push((acc / total) as f32);
        }
    } else {
        for i in 1..=n {
            cdf.push((i as f64 / n as f64) as f32);
        }
    }
    if n > 0 {
        cdf[n] = 1.0;
    }
    (cdf, total as f32)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use core::f32::consts::PI;

    /// `exp_neg` is `e^x` to 3e-7 relative over its range, 1 at 0 and 0
    /// far below.
    #[test]
    fn exp_neg_is_the_exponential() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -87.0 * i as f32 / 200_000.0;
            let exact = f64::from(x).exp();
            let rel = (f64::from(exp_neg(x)) - exact).abs() / exact;
            worst = worst.max(rel);
        }
        assert!(worst < 3e-7, "worst relative error {worst}");
        assert_eq!(exp_neg(0.0), 1.0);
        assert_eq!(exp_neg(3.0), 1.0);
        assert_eq!(exp_neg(-100.0), 0.0);
        assert_eq!(exp_neg(f32::NAN), 0.0);
    }

    /// PCG32 (O'Neill 2014, XSH RR), for deterministic tests.
    pub(crate) struct Pcg32 {
        state: u64,
        inc: u64,
    }

    impl Pcg32 {
        pub(crate) fn new(seed: u64, seq: u64) -> Self {
            let mut r = Pcg32 { state: 0, inc: (seq << 1) | 1 };
            r.next_u32();
            r.state = r.state.wrapping_add(seed);
            r.next_u32();
            r
        }

        pub(crate) fn next_u32(&mut self) -> u32 {
            let old = self.state;
            self.state = old.wrapping_mul(6364136223846793005).wrapping_add(self.inc);
            let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
            xorshifted.rotate_right((old >> 59) as u32)
        }

        /// Uniform in [0, 1) with 24 random bits.
        pub(crate) fn next_f32(&mut self) -> f32 {
            (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
        }

        pub(crate) fn next_vec2(&mut self) -> Vec2 {
            let x = self.next_f32();
            Vec2::new(x, self.next_f32())
        }
    }

    /// ln Γ(x), x > 0 (Lanczos, Numerical Recipes `gammln`, |ε| < 2e-10).
    fn ln_gamma(x: f64) -> f64 {
        const COF: [f64; 6] = [
            76.180_091_729_471_46,
            -86.505_320_329_416_77,
            24.014_098_240_830_91,
            -1.231_739_572_450_155,
            0.001_208_650_973_866_179,
            -0.000_005_395_239_384_953,
        ];
        let mut y = x;
        let tmp = x + 5.5;
        let tmp = tmp - (x + 0.5) * tmp.ln();
        let mut ser = 1.000_000_000_190_015;
        for c in COF {
            y += 1.0;
            ser += c / y;
        }
        -tmp + (2.506_628_274_631_000_5 * ser / x).ln()
    }

    /// Regularised upper incomplete gamma Q(a, x) = Γ(a, x) / Γ(a):
    /// series for x < a + 1, Lentz continued fraction otherwise (NR `gammq`).
    pub(crate) fn gamma_q(a: f64, x: f64) -> f64 {
        assert!(a > 0.0 && x >= 0.0, "gamma_q({a}, {x})");
        if x == 0.0 {
            return 1.0;
        }
        let gln = ln_gamma(a);
        let prefactor = (-x + a * x.ln() - gln).exp();
        if x < a + 1.0 {
            let mut ap = a;
            let mut del = 1.0 / a;
            let mut sum = del;
            for _ in 0..10_000 {
                ap += 1.0;
                del *= x / ap;
                sum += del;
                if del.abs() < sum.abs() * 1e-15 {
                    break;
                }
            }
            (1.0 - sum * prefactor).max(0.0)
        } else {
            const FPMIN: f64 = 1e-300;
            let mut b = x + 1.0 - a;
            let mut c = 1.0 / FPMIN;
            let mut d = 1.0 / b;
            let mut h = d;
            for i in 1..10_000 {
                let an = -(i as f64) * (i as f64 - a);
                b += 2.0;
                d = an * d + b;
                if d.abs() < FPMIN {
                    d = FPMIN;
                }
                c = b + an / c;
                if c.abs() < FPMIN {
                    c = FPMIN;
                }
                d = 1.0 / d;
                let del = d * c;
                h *= del;
                if (del - 1.0).abs() < 1e-15 {
                    break;
                }
            }
            (prefactor * h).clamp(0.0, 1.0)
        }
    }

    /// Outcome of [`chi2_test`].
    #[derive(Debug)]
    pub(crate) struct Chi2 {
        pub(crate) chi2: f64,
        pub(crate) dof: usize,
        pub(crate) p_value: f64,
    }

    /// Pearson chi-square test of observed against expected counts (both
    /// summing to the sample count), Mitsuba style: cells with expected count
    /// below `min_expected` are pooled (in increasing order of expectation)
    /// until the pool reaches it; cells with zero expectation must hold at
    /// most `1e-5` of the samples. dof = cells - 1; p = Q(dof/2, chi2/2).
    pub(crate) fn chi2_test(obs: &[f64], exp: &[f64], min_expected: f64) -> Result<Chi2, String> {
        assert_eq!(obs.len(), exp.len());
        let total: f64 = obs.iter().sum();
        let mut order: Vec<usize> = (0..obs.len()).collect();
        order.sort_by(|&a, &b| exp[a].total_cmp(&exp[b]));
        let (mut pool_obs, mut pool_exp) = (0.0, 0.0);
        let mut chi2 = 0.0;
        let mut cells = 0usize;
        for i in order {
            let (o, e) = (obs[i], exp[i]);
            if !(e > 0.0) {
                if o > 1e-5 * total {
                    return Err(format!("{o} samples in cell {i} of zero expected count"));
                }
            } else if e < min_expected || (pool_exp > 0.0 && pool_exp < min_expected) {
                pool_obs += o;
                pool_exp += e;
            } else {
                chi2 += (o - e) * (o - e) / e;
                cells += 1;
            }
        }
        if pool_exp > 0.0 {
            chi2 += (pool_obs - pool_exp) * (pool_obs - pool_exp) / pool_exp;
            cells += 1;
        }
        if cells < 2 {
            return Err(format!("only {cells} cell(s) after pooling"));
        }
        let dof = cells - 1;
        let p_value = gamma_q(0.5 * dof as f64, 0.5 * chi2);
        Ok(Chi2 { chi2, dof, p_value })
    }

    /// Chi-square tests in this module (Bonferroni correction).
    const CHI2_TESTS: f64 = 5.0;
    const SIGNIFICANCE: f64 = 0.01;
    const N: usize = 1_000_000;

    fn check_chi2(name: &str, obs: &[f64], exp: &[f64]) {
        let r = chi2_test(obs, exp, 5.0).unwrap_or_else(|e| panic!("{name}: {e}"));
        println!("chi2 {name}: chi2 = {:.1}, dof = {}, p = {:.4}", r.chi2, r.dof, r.p_value);
        assert!(
            r.p_value >= SIGNIFICANCE / CHI2_TESTS,
            "{name}: p = {} < {} (chi2 {}, dof {})",
            r.p_value,
            SIGNIFICANCE / CHI2_TESTS,
            r.chi2,
            r.dof
        );
    }

    /// The kernel's sines agree with f64 `sin`/`cos` to a few ulps over the
    /// whole range each accepts, and turn by turn past it.
    #[test]
    fn own_sines_match_libm() {
        let worst = |f: &dyn Fn(f32) -> ((f32, f32), (f64, f64)), lo: f32, hi: f32| {
            let n = 200_000;
            (0..=n)
                .map(|i| {
                    let x = lo + (hi - lo) * i as f32 / n as f32;
                    let ((s, c), (es, ec)) = f(x);
                    (f64::from(s) - es).abs().max((f64::from(c) - ec).abs())
                })
                .fold(0.0f64, f64::max)
        };
        let quarter = worst(
            &|x| (sin_cos_quarter(x), (f64::from(x).sin(), f64::from(x).cos())),
            -core::f32::consts::FRAC_PI_4,
            core::f32::consts::FRAC_PI_4,
        );
        assert!(quarter < 2.5e-7, "sin_cos_quarter off by {quarter}");
        let turns = worst(
            &|t| {
                let a = 2.0 * core::f64::consts::PI * f64::from(t);
                (sin_cos_turns(t), (a.sin(), a.cos()))
            },
            -1.0,
            2.0,
        );
        assert!(turns < 2.5e-7, "sin_cos_turns off by {turns}");
        // Quarter turns land exactly on the axes.
        assert_eq!(sin_cos_turns(0.0), (0.0, 1.0));
        assert_eq!(sin_cos_turns(0.25), (1.0, -0.0));
        assert_eq!(sin_cos_turns(0.5), (-0.0, -1.0));
        assert_eq!(sin_cos_turns(0.75), (-1.0, 0.0));
    }

    #[test]
    fn own_atan2_and_acos_match_libm() {
        let n = 2000;
        let mut worst = 0.0f64;
        for i in 0..n {
            // Points on a circle, and on the axes and diagonals exactly.
            let a = 2.0 * core::f64::consts::PI * i as f64 / n as f64;
            let (y, x) = (a.sin() as f32, a.cos() as f32);
            for (y, x) in [(y, x), (3.0 * y, 3.0 * x), (y * 1e-3, x * 1e-3)] {
                worst = worst.max((f64::from(atan2(y, x)) - f64::from(y).atan2(f64::from(x))).abs());
            }
        }
        assert!(worst < 4e-7, "atan2 off by {worst}");
        assert_eq!(atan2(0.0, 0.0), 0.0);
        assert_eq!(atan2(0.0, 1.0), 0.0);
        assert!((atan2(1.0, 0.0) - FRAC_PI_2).abs() < 1e-7);
        assert!((atan2(0.0, -1.0) - PI).abs() < 1e-7);
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -1.0 + 2.0 * i as f32 / 200_000.0;
            worst = worst.max((f64::from(acos(x)) - f64::from(x).acos()).abs());
        }
        for x in [1.0f32, 1.0 - f32::EPSILON / 2.0, -1.0, -1.0 + f32::EPSILON] {
            worst = worst.max((f64::from(acos(x)) - f64::from(x).acos()).abs());
        }
        assert!(worst < 4e-7, "acos off by {worst}");
    }

    #[test]
    fn gamma_q_known_values() {
        // Q(1, x) = exp(-x); Q(1/2, x) = erfc(sqrt(x)).
        for x in [0.1, 1.0, 3.0, 10.0] {
            assert!((gamma_q(1.0, x) - (-x).exp()).abs() < 1e-9);
        }
        assert!((gamma_q(0.5, 1.0) - 0.157_299_207_050_285_1).abs() < 1e-9);
        // chi-square critical values: dof 10 at p 0.05 is 18.307; dof 400 at p 0.01 is 468.72.
        assert!((gamma_q(5.0, 18.307 / 2.0) - 0.05).abs() < 1e-4);
        assert!((gamma_q(200.0, 468.72 / 2.0) - 0.01).abs() < 2e-4);
    }

    #[test]
    fn frame_orthonormal() {
        let mut rng = Pcg32::new(1, 1);
        let mut normals = vec![
            Vec3::Z,
            Vec3::NEG_Z,
            Vec3::X,
            Vec3::NEG_X,
            Vec3::Y,
            Vec3::NEG_Y,
            Vec3::new(-0.0, 0.0, -1.0),
            Vec3::new(0.0, -0.0, -1.0),
        ];
        for e in [1e-3f32, 1e-4, 1e-6, 1e-8, 1e-20] {
            normals.push(Vec3::new(e, 0.0, -1.0).normalize());
            normals.push(Vec3::new(0.0, -e, -1.0).normalize());
            normals.push(Vec3::new(e, e, -1.0).normalize());
            normals.push(Vec3::new(e, e, 1.0).normalize());
            normals.push(Vec3::new(1.0, 0.0, e).normalize());
            normals.push(Vec3::new(1.0, 0.0, -e).normalize());
        }
        for _ in 0..100_000 {
            normals.push(sample_uniform_sphere(rng.next_vec2()));
        }
        for n in normals {
            let f = Frame::from_normal(n);
            let eps = 1e-5;
            assert!(f.n == n);
            assert!((f.t.length() - 1.0).abs() < eps, "{n:?} {f:?}");
            assert!((f.b.length() - 1.0).abs() < eps, "{n:?} {f:?}");
            assert!(f.t.dot(f.b).abs() < eps, "{n:?} {f:?}");
            assert!(f.t.dot(n).abs() < eps, "{n:?} {f:?}");
            assert!(f.b.dot(n).abs() < eps, "{n:?} {f:?}");
            assert!((f.t.cross(f.b) - n).length() < 2.0 * eps, "handedness {n:?} {f:?}");
            assert!((f.to_local(n) - Vec3::Z).length() < eps);
            let v = sample_uniform_sphere(rng.next_vec2());
            assert!((f.to_world(f.to_local(v)) - v).length() < 2.0 * eps);
            assert!((f.to_local(f.to_world(v)) - v).length() < 2.0 * eps);
        }
    }

    #[test]
    fn cosine_hemisphere_distribution() {
        const NC: usize = 20;
        const NP: usize = 40;
        let mut rng = Pcg32::new(2, 7);
        let mut obs = vec![0.0; NC * NP];
        for _ in 0..N {
            let w = sample_cosine_hemisphere(rng.next_vec2());
            assert!(w.z >= 0.0 && (w.length() - 1.0).abs() < 1e-5, "{w:?}");
            let c = ((w.z * NC as f32) as usize).min(NC - 1);
            let phi = w.y.atan2(w.x).rem_euclid(2.0 * PI);
            let p = ((phi / (2.0 * PI) * NP as f32) as usize).min(NP - 1);
            obs[c * NP + p] += 1.0;
        }
        // The marginal of cos θ has density 2 cos θ on [0, 1]; φ is uniform.
        let mut exp = vec![0.0; NC * NP];
        for c in 0..NC {
            let (c0, c1) = (c as f64 / NC as f64, (c + 1) as f64 / NC as f64);
            for p in 0..NP {
                exp[c * NP + p] = N as f64 * (c1 * c1 - c0 * c0) / NP as f64;
            }
        }
        check_chi2("cosine hemisphere", &obs, &exp);
        assert!((cosine_hemisphere_pdf(1.0) - FRAC_1_PI).abs() < 1e-7);
        assert_eq!(cosine_hemisphere_pdf(-0.5), 0.0);
    }

    #[test]
    fn uniform_sphere_distribution() {
        const NC: usize = 20;
        const NP: usize = 40;
        let mut rng = Pcg32::new(3, 7);
        let mut obs = vec![0.0; NC * NP];
        for _ in 0..N {
            let w = sample_uniform_sphere(rng.next_vec2());
            assert!((w.length() - 1.0).abs() < 1e-5, "{w:?}");
            let c = (((w.z + 1.0) * 0.5 * NC as f32) as usize).min(NC - 1);
            let phi = w.y.atan2(w.x).rem_euclid(2.0 * PI);
            let p = ((phi / (2.0 * PI) * NP as f32) as usize).min(NP - 1);
            obs[c * NP + p] += 1.0;
        }
        let exp = vec![N as f64 / (NC * NP) as f64; NC * NP];
        check_chi2("uniform sphere", &obs, &exp);
        assert!((uniform_sphere_pdf() * 4.0 * PI - 1.0).abs() < 1e-6);
    }

    #[test]
    fn concentric_disk_distribution() {
        const NR: usize = 10;
        const NP: usize = 32;
        let mut rng = Pcg32::new(4, 7);
        let mut obs = vec![0.0; NR * NP];
        for _ in 0..N {
            let d = sample_concentric_disk(rng.next_vec2());
            let r2 = d.length_squared();
            assert!(r2 <= 1.0 + 1e-6);
            // Equal-area cells: uniform in r² and in φ.
            let r = ((r2 * NR as f32) as usize).min(NR - 1);
            let phi = d.y.atan2(d.x).rem_euclid(2.0 * PI);
            let p = ((phi / (2.0 * PI) * NP as f32) as usize).min(NP - 1);
            obs[r * NP + p] += 1.0;
        }
        let exp = vec![N as f64 / (NR * NP) as f64; NR * NP];
        check_chi2("concentric disk", &obs, &exp);
        assert_eq!(sample_concentric_disk(Vec2::splat(0.5)), Vec2::ZERO);
        for u in [Vec2::ZERO, Vec2::ONE, Vec2::new(0.0, 1.0), Vec2::new(1.0, 0.5)] {
            let d = sample_concentric_disk(u);
            assert!(d.is_finite() && (d.length() - 1.0).abs() < 1e-6, "{u:?} {d:?}");
        }
    }

    #[test]
    fn triangle_distribution() {
        // Split the barycentric triangle into K² congruent sub-triangles of
        // equal area: cell (i, j, up/down) with i = floor(K b1), j = floor(K b2).
        const K: usize = 16;
        let mut rng = Pcg32::new(5, 7);
        let mut obs = vec![0.0; K * K * 2];
        for _ in 0..N {
            let (b1, b2) = sample_uniform_triangle(rng.next_vec2());
            assert!(b1 >= 0.0 && b2 >= 0.0 && b1 + b2 <= 1.0, "{b1} {b2}");
            let (x, y) = (b1 as f64 * K as f64, b2 as f64 * K as f64);
            let (i, j) = ((x as usize).min(K - 1), (y as usize).min(K - 1));
            let down = (x - i as f64) + (y - j as f64) >= 1.0;
            obs[(i * K + j) * 2 + down as usize] += 1.0;
        }
        let mut exp = vec![0.0; K * K * 2];
        for i in 0..K {
            for j in 0..K {
                // Up triangles exist for i + j <= K - 1, down ones for i + j <= K - 2.
                if i + j < K {
                    exp[(i * K + j) * 2] = N as f64 / (K * K) as f64;
                }
                if i + j + 1 < K {
                    exp[(i * K + j) * 2 + 1] = N as f64 / (K * K) as f64;
                }
            }
        }
        check_chi2("triangle", &obs, &exp);
        assert_eq!(sample_uniform_triangle(Vec2::ZERO), (0.0, 0.0));
        let (b1, b2) = sample_uniform_triangle(Vec2::splat(ONE_MINUS_EPSILON));
        assert!(b1 + b2 <= 1.0);
    }

    /// The branch-free disk and triangle maps give the bits of their
    /// two-case definitions, on random points and on the lines where the
    /// cases meet (diagonals, axes, the square's border).
    #[test]
    fn is_black_is_equality_with_zero() {
        let values = [0.0, -0.0, 1.0, -1.0, f32::MIN_POSITIVE, -1e-45, f32::INFINITY, f32::NAN, -f32::NAN];
        let mut black = 0;
        for &x in &values {
            for &y in &values {
                for &z in &values {
                    let v = Vec3::new(x, y, z);
                    assert_eq!(is_black(v), v == Vec3::ZERO, "{v}");
                    black += is_black(v) as u32;
                }
            }
        }
        assert_eq!(black, 8);
    }

    #[test]
    fn branch_free_maps_match_their_cases() {
        let disk = |u: Vec2| {
            let o = 2.0 * u - Vec2::ONE;
            if o.x == 0.0 && o.y == 0.0 {
                Vec2::ZERO
            } else if o.x.abs() > o.y.abs() {
                let (s, c) = sin_cos_quarter(FRAC_PI_4 * (o.y / o.x));
                Vec2::new(o.x * c, o.x * s)
            } else {
                let (s, c) = sin_cos_quarter(FRAC_PI_4 * (o.x / o.y));
                Vec2::new(o.y * s, o.y * c)
            }
        };
        let triangle = |u: Vec2| {
            if u.y > u.x {
                let b1 = 0.5 * u.x;
                (b1, u.y - b1)
            } else {
                let b2 = 0.5 * u.y;
                (u.x - b2, b2)
            }
        };
        let mut rng = Pcg32::new(8, 3);
        let mut points: Vec<Vec2> = (0..100_000).map(|_| rng.next_vec2()).collect();
        for i in 0..=64 {
            let a = i as f32 / 64.0;
            let a = a.min(ONE_MINUS_EPSILON);
            points.extend([Vec2::splat(a), Vec2::new(a, 1.0 - a), Vec2::new(a, 0.5), Vec2::new(0.5, a)]);
            points.extend([Vec2::new(a, 0.0), Vec2::new(0.0, a), Vec2::new(a, ONE_MINUS_EPSILON)]);
        }
        let bits = |v: Vec2| (v.x.to_bits(), v.y.to_bits());
        for u in points {
            assert_eq!(bits(sample_concentric_disk(u)), bits(disk(u)), "disk at {u:?}");
            let (b1, b2) = sample_uniform_triangle(u);
            assert_eq!(bits(Vec2::new(b1, b2)), bits(Vec2::from(triangle(u))), "triangle at {u:?}");
        }
    }

    #[test]
    fn power_heuristic_edges() {
        assert_eq!(power_heuristic(1.0, 1.0, 1.0, 1.0), 0.5);
        assert!((power_heuristic(1.0, 2.0, 1.0, 1.0) - 0.8).abs() < 1e-6);
        assert_eq!(power_heuristic(1.0, 0.0, 1.0, 0.0), 1.0);
        assert_eq!(power_heuristic(1.0, 3.0, 1.0, 0.0), 1.0);
        assert_eq!(power_heuristic(1.0, 0.0, 1.0, 3.0), 0.0);
        assert_eq!(power_heuristic(1.0, f32::INFINITY, 1.0, 3.0), 1.0);
        assert_eq!(power_heuristic(1.0, f32::INFINITY, 1.0, f32::INFINITY), 1.0);
        assert_eq!(power_heuristic(1.0, 3.0, 1.0, f32::INFINITY), 0.0);
        assert_eq!(power_heuristic(1.0, f32::NAN, 1.0, 3.0), 0.0);
        assert_eq!(power_heuristic(1.0, 3.0, 1.0, f32::NAN), 1.0);
        // No overflow or underflow at extreme magnitudes.
        assert_eq!(power_heuristic(1.0, 1e30, 1.0, 1e30), 0.5);
        assert_eq!(power_heuristic(1.0, 1e-30, 1.0, 1e-30), 0.5);
        assert_eq!(power_heuristic(1.0, f32::MAX, 1.0, 1e-30), 1.0);
        let mut rng = Pcg32::new(6, 1);
        for _ in 0..10_000 {
            let (a, b) = (rng.next_f32() * 10.0, rng.next_f32() * 10.0);
            let (na, nb) = (1.0 + rng.next_f32() * 4.0, 1.0 + rng.next_f32() * 4.0);
            let s = power_heuristic(na, a, nb, b) + power_heuristic(nb, b, na, a);
            assert!((s - 1.0).abs() < 1e-5 || a == 0.0 && b == 0.0, "{a} {b} {s}");
        }
    }

    #[test]
    fn build_cdf_properties() {
        let (cdf, total) = build_cdf(&[1.0, 0.0, 3.0, -2.0, f32::NAN, f32::INFINITY, 4.0]);
        assert_eq!(total, 8.0);
        assert_eq!(cdf, vec![0.0, 0.125, 0.125, 0.5, 0.5, 0.5, 0.5, 1.0]);
        let (cdf, total) = build_cdf(&[0.0, -1.0, 0.0, 0.0]);
        assert_eq!(total, 0.0);
        assert_eq!(cdf, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        let (cdf, total) = build_cdf(&[]);
        assert_eq!((cdf, total), (vec![0.0], 0.0));
        let (cdf, _) = build_cdf(&[f32::MAX, f32::MAX, f32::MAX]);
        assert!(cdf.iter().all(|c| c.is_finite()) && cdf[3] == 1.0);
        assert!((cdf[1] - 1.0 / 3.0).abs() < 1e-7);
    }

    #[test]
    fn sample_cdf_distribution() {
        // 64 weights, about a third of them zero, spanning 3 decades.
        let mut rng = Pcg32::new(7, 3);
        let weights: Vec<f32> = (0..64)
            .map(|i| if i == 0 || i == 63 || rng.next_f32() < 0.33 { 0.0 } else { 10f32.powf(3.0 * rng.next_f32()) })
            .collect();
        let (cdf, total) = build_cdf(&weights);
        let mut obs = vec![0.0; weights.len()];
        let mut remap_low = vec![0.0; weights.len()];
        for _ in 0..N {
            let (i, pmf, r) = sample_cdf(&cdf, rng.next_f32());
            assert!(weights[i] > 0.0, "zero-weight bin {i} chosen");
            assert!((pmf - weights[i] / total).abs() <= 1e-6, "{pmf} {}", weights[i] / total);
            assert!((0.0..1.0).contains(&r));
            obs[i] += 1.0;
            if r < 0.5 {
                remap_low[i] += 1.0;
            }
        }
        let exp: Vec<f64> = weights.iter().map(|&w| N as f64 * w as f64 / total as f64).collect();
        check_chi2("sample_cdf", &obs, &exp);
        // The remapped sample is uniform within each bin: half of it below 0.5 (5 sigma).
        for i in 0..weights.len() {
            if obs[i] > 100.0 {
                let sigma = (0.25 * obs[i]).sqrt();
                assert!((remap_low[i] - 0.5 * obs[i]).abs() < 5.0 * sigma, "bin {i}");
            }
        }
    }

    #[test]
    fn sample_cdf_edges() {
        // Weights 0, 2, 0, 0, 1, 1, 0: cdf 0, 0, .5, .5, .5, .75, 1, 1.
        let (cdf, _) = build_cdf(&[0.0, 2.0, 0.0, 0.0, 1.0, 1.0, 0.0]);
        assert_eq!(cdf, vec![0.0, 0.0, 0.5, 0.5, 0.5, 0.75, 1.0, 1.0]);
        let first = (1, 0.5, 0.0);
        assert_eq!(sample_cdf(&cdf, 0.0), first);
        assert_eq!(sample_cdf(&cdf, -1.0), first);
        assert_eq!(sample_cdf(&cdf, f32::NEG_INFINITY), first);
        assert_eq!(sample_cdf(&cdf, f32::NAN), first);
        assert_eq!(sample_cdf(&cdf, 0.25), (1, 0.5, 0.5));
        // On a boundary: the bin that starts there (zero-width ones skipped).
        assert_eq!(sample_cdf(&cdf, 0.5), (4, 0.25, 0.0));
        assert_eq!(sample_cdf(&cdf, 0.75), (5, 0.25, 0.0));
        for u in [ONE_MINUS_EPSILON, 1.0, 2.0, f32::INFINITY] {
            let (i, pmf, r) = sample_cdf(&cdf, u);
            assert_eq!((i, pmf), (5, 0.25), "u = {u}");
            assert!(r < 1.0 && r > 0.999, "u = {u}: {r}");
        }
        // Degenerate tables do not panic.
        assert_eq!(sample_cdf(&[], 0.5), (0, 0.0, 0.0));
        assert_eq!(sample_cdf(&[0.0], 0.5), (0, 0.0, 0.0));
        assert_eq!(sample_cdf(&[0.0, 0.0], 0.5).1, 0.0);
        assert_eq!(sample_cdf(&[0.0, f32::NAN], 0.5).1, 0.0);
        let _ = sample_cdf(&[0.0, f32::NAN, 1.0], 0.5);
        let _ = sample_cdf(&[0.0, 0.7, 0.2, 1.0], 0.5);
        // One bin, and the uniform fallback.
        assert_eq!(sample_cdf(&[0.0, 1.0], 0.3), (0, 1.0, 0.3));
        let (cdf, _) = build_cdf(&[0.0; 4]);
        let (i, pmf, r) = sample_cdf(&cdf, 0.6);
        assert_eq!((i, pmf), (2, 0.25));
        assert!((r - 0.4).abs() < 1e-6);
        // Every representable u near 1 stays in the last nonzero bin.
        let (cdf, _) = build_cdf(&[1.0, 1.0, 0.0]);
        let mut u = ONE_MINUS_EPSILON;
        for _ in 0..1000 {
            assert_eq!(sample_cdf(&cdf, u).0, 1);
            u = f32::from_bits(u.to_bits() - 1);
        }
    }
}
