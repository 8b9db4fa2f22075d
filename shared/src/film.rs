//! Per-pixel accumulation in fixed point.
//!
//! Each sample's radiance is rounded to a multiple of 2^-24 and added as an
//! integer. Integer addition is associative, so the sum of a pixel's samples
//! is the same bits whatever order, split into passes, or spread over devices
//! they were rendered in: the determinism contract holds by construction.
//! The rounding (6e-8 absolute per sample) is far below the noise of any
//! render; samples are clamped to [`MAX_SAMPLE_VALUE`] so 2^19 samples of the
//! largest value still fit, and the sum saturates rather than wraps.

use bytemuck::{Pod, Zeroable};

/// Fixed-point scale: one unit of radiance is 2^24.
pub const FIXED_SCALE: f32 = 16_777_216.0;
/// Largest radiance one sample may contribute per channel (2^20).
pub const MAX_SAMPLE_VALUE: f32 = 1_048_576.0;

/// Sum of a pixel's samples: RGB in fixed point and the number of samples.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct PixelAccum {
    pub rgb: [u64; 3],
    pub samples: u64,
}

/// One sample's radiance as a fixed-point integer. NaN, infinities and
/// negative values (which a correct kernel never makes) contribute zero.
#[inline]
pub fn quantize(v: f32) -> u64 {
    // Computed for every value and kept by a selection, not a branch: black
    // samples are common and come at random. The clamp maps NaN to the
    // maximum, and a kept value is at most 2^44 + 0.5, exact through `i64`
    // (whose conversion is shorter than the one to `u64`).
    let clamped = if v < MAX_SAMPLE_VALUE { v } else { MAX_SAMPLE_VALUE };
    let q = (clamped * FIXED_SCALE + 0.5) as i64 as u64;
    if v > 0.0 && v <= f32::MAX {
        q
    } else {
        0
    }
}

impl PixelAccum {
    #[inline]
    pub fn add_sample(&mut self, rgb: [f32; 3]) {
        for (acc, v) in self.rgb.iter_mut().zip(rgb) {
            *acc = acc.saturating_add(quantize(v));
        }
        self.samples += 1;
    }

    /// Merge another accumulation of the same pixel (other samples).
    #[inline]
    pub fn merge(&mut self, other: &PixelAccum) {
        for (a, b) in self.rgb.iter_mut().zip(other.rgb) {
            *a = a.saturating_add(b);
        }
        self.samples += other.samples;
    }

    /// The pixel's mean radiance, alpha 1 (0 when no sample was taken).
    pub fn mean(&self) -> [f32; 4] {
        if self.samples == 0 {
            return [0.0; 4];
        }
        let scale = 1.0 / (FIXED_SCALE as f64 * self.samples as f64);
        let c = |v: u64| (v as f64 * scale) as f32;
        [c(self.rgb[0]), c(self.rgb[1]), c(self.rgb[2]), 1.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_values_round_trip() {
        let mut p = PixelAccum::default();
        for _ in 0..7 {
            p.add_sample([17.0, 12.0, 4.0]);
        }
        assert_eq!(p.mean(), [17.0, 12.0, 4.0, 1.0]);
    }

    #[test]
    fn order_and_split_do_not_change_bits() {
        let values: Vec<[f32; 3]> =
            (0..100).map(|i| [(i as f32 * 0.37).sin().abs() * 3.1, i as f32 * 1e-3, 1.0 / (1.0 + i as f32)]).collect();
        let mut forward = PixelAccum::default();
        values.iter().for_each(|v| forward.add_sample(*v));
        let mut backward = PixelAccum::default();
        values.iter().rev().for_each(|v| backward.add_sample(*v));
        let (mut a, mut b) = (PixelAccum::default(), PixelAccum::default());
        values[..37].iter().for_each(|v| a.add_sample(*v));
        values[37..].iter().for_each(|v| b.add_sample(*v));
        b.merge(&a);
        assert_eq!(forward, backward);
        assert_eq!(forward, b);
    }

    #[test]
    fn non_finite_samples_contribute_nothing() {
        let mut p = PixelAccum::default();
        p.add_sample([f32::NAN, f32::INFINITY, -1.0]);
        p.add_sample([1.0, 1.0, 1.0]);
        assert_eq!(p.mean(), [0.5, 0.5, 0.5, 1.0]);
        assert_eq!(quantize(1e30), quantize(MAX_SAMPLE_VALUE));
        for v in [f32::NAN, -f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1.0, -0.0, 0.0, -1e30, -f32::MIN_POSITIVE] {
            assert_eq!(quantize(v), 0, "{v}");
        }
        // Against the definition: round(min(v, max) * 2^24) for positive, finite v.
        for v in
            [f32::MIN_POSITIVE, 1e-9, 0.3, 1.0, 17.0, 1234.5678, MAX_SAMPLE_VALUE * 0.999, MAX_SAMPLE_VALUE, f32::MAX]
        {
            let want = (f64::from(v.min(MAX_SAMPLE_VALUE)) * f64::from(FIXED_SCALE)).round() as u64;
            assert_eq!(quantize(v), want, "{v}");
        }
    }
}
