//! Fused multiply-add, `a * b + c` rounded once, on every CPU.
//!
//! The triangle test of an arena built with fused arithmetic
//! ([`crate::layout::KIntegrator::fused_triangle_test`]) computes its cross
//! and dot products with fused multiply-adds: fewer operations and shorter
//! dependency chains on CPUs that have the instruction (x86-64-v3, every
//! aarch64 CPU). IEEE 754 defines the fused result exactly, so the
//! hardware instruction and [`mul_add_soft`] below give the same bits, and
//! an image stays the same whichever CPU renders which tile.

/// `a * b + c` with a single rounding: the hardware instruction where the
/// build targets one, [`mul_add_soft`] elsewhere.
#[inline(always)]
pub fn mul_add(a: f32, b: f32, c: f32) -> f32 {
    #[cfg(any(target_feature = "fma", target_arch = "aarch64"))]
    return a.mul_add(b, c);
    #[cfg(not(any(target_feature = "fma", target_arch = "aarch64")))]
    return mul_add_soft(a, b, c);
}

/// `a * b + c` with a single rounding, in double precision: the product of
/// two `f32` is exact in `f64` (24 + 24 significant bits, exponents well in
/// range); the sum is rounded to odd (an inexact sum whose last bit is even
/// moves one unit toward the exact value, which the TwoSum error term
/// gives), and rounding a round-to-odd value with at least two more bits
/// than the target rounds as the exact value would (Boldo and Melquiond,
/// "Emulation of FMA and correctly rounded sums: proved algorithms using
/// rounding to odd", IEEE Transactions on Computers, 2008). Infinities and
/// NaN pass through the plain operations.
#[inline]
pub fn mul_add_soft(a: f32, b: f32, c: f32) -> f32 {
    let p = f64::from(a) * f64::from(b);
    let c = f64::from(c);
    let s = p + c;
    if !s.is_finite() {
        return s as f32;
    }
    // TwoSum (Knuth): s + err == p + c exactly.
    let c_part = s - p;
    let err = (p - (s - c_part)) + (c - c_part);
    let bits = s.to_bits();
    // A nonzero exact sum is a multiple of 2^-298 and so never rounds to
    // zero: `s` has the sign of the exact value whenever `err` is nonzero.
    let odd = if err != 0.0 && bits & 1 == 0 {
        f64::from_bits(if (err > 0.0) == (s > 0.0) { bits + 1 } else { bits - 1 })
    } else {
        s
    };
    odd as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Same value, or both NaN (the NaN an operation returns is not
    /// specified across forms of the instruction).
    fn same(x: f32, y: f32) -> bool {
        x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan())
    }

    /// A deterministic spread of `f32` bit patterns: every exponent,
    /// subnormals, zeros, infinities and NaN included.
    fn bit_patterns(n: usize, seed: u64) -> impl Iterator<Item = f32> {
        let mut state = seed;
        (0..n).map(move |_| {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            f32::from_bits((state >> 32) as u32)
        })
    }

    /// Inputs where rounding `a * b + c` twice (to `f64`, then to `f32`)
    /// differs from rounding once, found by search and checked against the
    /// hardware instruction: the sum lands on the midpoint of two `f32` in
    /// `f64`, so the second rounding breaks a tie the exact value does not
    /// have.
    const DOUBLE_ROUNDING_CASES: [(u32, u32, u32, u32); 3] = [
        // (a, b, c, fused result)
        (0x3fea_0000, 0x3f8b_5da0, 0x23a3_7cb5, 0x3ffe_c729),
        (0x3fad_3e00, 0x3f90_6000, 0x24f0_ea13, 0x3fc3_67af),
        (0x3ff8_0000, 0x3fc0_2650, 0xa496_df96, 0x403a_251d),
    ];

    #[test]
    fn known_double_rounding_cases() {
        for (a, b, c, want) in DOUBLE_ROUNDING_CASES {
            let (a, b, c) = (f32::from_bits(a), f32::from_bits(b), f32::from_bits(c));
            let twice = (f64::from(a) * f64::from(b) + f64::from(c)) as f32;
            assert_ne!(twice.to_bits(), want, "not a double-rounding case: {a:e} {b:e} {c:e}");
            assert_eq!(mul_add_soft(a, b, c).to_bits(), want, "{a:e} * {b:e} + {c:e}");
            assert_eq!(mul_add(a, b, c).to_bits(), want, "{a:e} * {b:e} + {c:e}");
        }
    }

    #[test]
    fn special_values() {
        let (inf, nan) = (f32::INFINITY, f32::NAN);
        assert!(same(mul_add_soft(inf, 0.0, 1.0), nan));
        assert!(same(mul_add_soft(inf, 1.0, -inf), nan));
        assert!(same(mul_add_soft(nan, 1.0, 1.0), nan));
        assert_eq!(mul_add_soft(inf, 2.0, 1.0), inf);
        assert_eq!(mul_add_soft(-1.0, 0.0, -0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(mul_add_soft(-1.0, 0.0, 0.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(mul_add_soft(3.0, 2.0, -6.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(mul_add_soft(f32::MAX, 2.0, -f32::MAX), f32::MAX);
        assert_eq!(mul_add_soft(f32::MAX, 2.0, 0.0), inf);
        // The smallest subnormal from a product that `f32` alone would flush.
        let tiny = f32::from_bits(1);
        assert_eq!(mul_add_soft(f32::MIN_POSITIVE, 2f32.powi(-23), 0.0), tiny);
        assert_eq!(mul_add_soft(f32::MIN_POSITIVE, 2f32.powi(-24), tiny), f32::from_bits(2));
    }

    /// Against the CPU's own instruction, where it has one: random bit
    /// patterns, near-cancellations (`c` about `-a * b`, where the rounding
    /// error matters most), and sums of very different magnitudes.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn matches_the_hardware_instruction() {
        if !std::arch::is_x86_feature_detected!("fma") {
            return;
        }
        #[target_feature(enable = "fma")]
        fn hardware(a: f32, b: f32, c: f32) -> f32 {
            use core::arch::x86_64::*;
            _mm_cvtss_f32(_mm_fmadd_ss(_mm_set_ss(a), _mm_set_ss(b), _mm_set_ss(c)))
        }
        let check = |a: f32, b: f32, c: f32| {
            // SAFETY: the CPU reported FMA just above.
            let want = unsafe { hardware(a, b, c) };
            assert!(same(mul_add_soft(a, b, c), want), "{a:e} * {b:e} + {c:e}: {want:e}");
        };
        let mut values = bit_patterns(3_000_000, 7);
        while let (Some(a), Some(b), Some(c)) = (values.next(), values.next(), values.next()) {
            check(a, b, c);
            let near = -(a * b);
            check(a, b, f32::from_bits(near.to_bits() ^ (c.to_bits() & 0xff)));
            check(a, b, c * 1e-30);
        }
        for (a, b, c, _) in DOUBLE_ROUNDING_CASES {
            check(f32::from_bits(a), f32::from_bits(b), f32::from_bits(c));
        }
    }
}
