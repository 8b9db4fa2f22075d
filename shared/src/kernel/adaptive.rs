//! Adaptive sampling: a pixel stops taking samples once its own estimate of
//! its noise is below the render's threshold (`KIntegrator::
//! adaptive_threshold`).
//!
//! The samples go in rounds: the first `adaptive_min_samples`, then rounds
//! of a quarter of that (at least [`GROUPS`]). Each round is cut into
//! [`GROUPS`] parts, each summed into its own group; the spread of the
//! groups' means estimates the standard error of the pixel's mean. After
//! each round the pixel is tested:
//!
//! `sum over r, g, b of the standard error / (0.0001 + sqrt(sum of the mean's r, g, b))`
//!
//! below the threshold times `sqrt(n / first)` passes, `n` the samples
//! taken, `first` the first round's. At the first test this is Cycles'
//! test (whose estimate comes from two halves); the tolerance then grows
//! with the square root of the samples, so that a pixel's count grows in
//! proportion to its noise. That is the count that gives the image its
//! least squared error for the samples spent (for pixels of per-sample
//! deviation `s_i`, the sum of `s_i^2 / n_i` at a fixed sum of `n_i` is
//! least at `n_i` proportional to `s_i`). A fixed tolerance stops a pixel
//! at a count proportional to `s_i^2`, which leaves exactly the squared
//! error of fixed sampling at the same samples: measured at equal time, it
//! lost to fixed sampling by up to 1.3x on the sphere and the Cornell box.
//!
//! A pixel stops when it passes two tests in a
//! row: on the Cornell box at 0.02, stopping at the first pass left
//! relative RMSE 0.043 at 190 samples a pixel (fixed sampling: 0.034),
//! two passes 0.029 at 224 (fixed: 0.031); and at 0.05 (one pass), two
//! halves left 0.081 at 52 samples (fixed: 0.086), four groups 0.058 at
//! 57 (both with the fixed tolerance). Every quantity is the pixel's own
//! fixed-point sums, so the decision, and the pixel's value, depend only
//! on the pixel's samples: the same bits for every device, tile size and
//! thread count. It applies to calls that take a pixel's samples from 0
//! (the host plans whole-pixel units when the render is adaptive); a call
//! for a later range renders it as it is. Tested in `tests/adaptive.rs`
//! (bits across devices and tiles, fewer samples where the image is
//! smooth).

use super::row_film::RowFilm;
use crate::film::{PixelAccum, FIXED_SCALE};
use crate::layout::KernelGlobals;

/// Pixels whose rounds go together (one kernel call per round); their
/// state is on the stack.
const CHUNK: usize = 64;

/// The groups each round is cut into: the spread of their means measures
/// the pixel's noise (with `GROUPS - 1` degrees of freedom: two halves
/// would leave one pixel in four with an estimate under a third of its
/// noise, four groups one in twenty).
const GROUPS: usize = 4;

/// Whether a call for samples `start..end` of a row renders adaptively:
/// the render asks for it, and the call takes the pixels' samples from 0,
/// enough of them for two rounds of groups.
#[inline]
pub(super) fn applies(kg: &KernelGlobals<'_>, start: u32, end: u32) -> bool {
    kg.integrator[0].adaptive_threshold > 0.0 && start == 0 && end >= 2 * GROUPS as u32
}

/// Render samples `0..end` of the pixels `accs` of a row adaptively:
/// `render(offset, from, to, round)` renders samples `from..to` of the
/// pixels of `round` that still take samples, `offset` pixels into the row,
/// each sample into its group. One call per round renders every pixel of a
/// chunk still going, so that the kernel's lanes stay full.
#[inline(always)]
pub(super) fn row(
    kg: &KernelGlobals<'_>,
    end: u32,
    accs: &mut [PixelAccum],
    mut render: impl FnMut(u32, u32, u32, &mut Round<'_>),
) {
    let integ = &kg.integrator[0];
    let g = GROUPS as u32;
    let first = integ.adaptive_min_samples.max(g).min(end);
    let step = (first / 4).max(g);
    for (c, chunk) in accs.chunks_mut(CHUNK).enumerate() {
        let mut state = [Pixel::default(); CHUNK];
        let state = &mut state[..chunk.len()];
        let mut from = 0;
        while from < end {
            // This round's range; each group takes a contiguous part of it.
            let to = if from == 0 { first } else { (from + step).min(end) };
            let mut bounds = [0; GROUPS + 1];
            for (k, b) in bounds.iter_mut().enumerate() {
                *b = from + (to - from) * k as u32 / g;
            }
            render((c * CHUNK) as u32, from, to, &mut Round { pixels: state, bounds });
            // Stop the pixels that are converged.
            if to < end {
                for s in state.iter_mut().filter(|s| !s.done) {
                    let passed = converged(&s.groups, integ.adaptive_threshold, first);
                    s.done = passed && s.passed;
                    s.passed = passed;
                }
            }
            if state.iter().all(|s| s.done) {
                break;
            }
            from = to;
        }
        for (acc, s) in chunk.iter_mut().zip(state.iter()) {
            for group in &s.groups {
                acc.merge(group);
            }
        }
    }
}

/// One round of adaptive sampling over a chunk of a row: the pixels still
/// going take the round's samples, sample `s` into the group whose part
/// of the round (`bounds[k]..bounds[k + 1]`) holds it.
pub(super) struct Round<'a> {
    pixels: &'a mut [Pixel],
    bounds: [u32; GROUPS + 1],
}

impl RowFilm for Round<'_> {
    #[inline(always)]
    fn pixels(&self) -> u32 {
        self.pixels.len() as u32
    }

    #[inline(always)]
    fn takes(&self, i: u32) -> bool {
        !self.pixels[i as usize].done
    }

    #[inline(always)]
    fn add(&mut self, i: u32, sample: u32, rgb: [f32; 3]) {
        let k = (1..GROUPS).take_while(|&k| sample >= self.bounds[k]).count();
        self.pixels[i as usize].groups[k].add_sample(rgb);
    }
}

/// A pixel's adaptive state: the sums of its groups' samples, whether it
/// passed the last test, and whether it stopped.
#[derive(Clone, Copy, Default)]
struct Pixel {
    groups: [PixelAccum; GROUPS],
    passed: bool,
    done: bool,
}

/// Whether a pixel whose samples are summed in `groups` has its noise below
/// `threshold` times the square root of its samples over `first`: the
/// standard error of its mean, estimated from the spread of the groups'
/// means and summed over r, g and b, divided by the square root of its
/// summed mean (the form of Cycles' test, which takes its estimate from
/// two halves). See the module's documentation for the growing tolerance.
fn converged(groups: &[PixelAccum; GROUPS], threshold: f32, first: u32) -> bool {
    let n: u64 = groups.iter().map(|p| p.samples).sum();
    if groups.iter().any(|p| p.samples == 0) {
        return false;
    }
    let scale = 1.0 / FIXED_SCALE as f64;
    let (mut error, mut intensity) = (0.0, 0.0);
    for c in 0..3 {
        let mean = groups.iter().map(|p| p.rgb[c] as f64).sum::<f64>() * scale / n as f64;
        let spread: f64 = groups
            .iter()
            .map(|p| {
                let d = p.rgb[c] as f64 * scale / p.samples as f64 - mean;
                p.samples as f64 * d * d
            })
            .sum();
        error += (spread / ((GROUPS - 1) as f64 * n as f64)).sqrt();
        intensity += mean;
    }
    let tolerance = threshold as f64 * (n as f64 / first.max(1) as f64).sqrt();
    error / (1e-4 + intensity.sqrt()) < tolerance
}

#[cfg(test)]
mod tests {
    use super::*;

    fn group(values: &[f32]) -> PixelAccum {
        let mut p = PixelAccum::default();
        for &v in values {
            p.add_sample([v; 3]);
        }
        p
    }

    /// Groups whose means are 0.4, 0.6, 0.4, 0.6, of 2 samples each (mean
    /// 0.5, spread 8 x 0.01, variance of the mean 0.08 / (3 x 8), per
    /// channel), and the test's error for them.
    fn apart() -> ([PixelAccum; GROUPS], f64) {
        let groups = [group(&[0.4, 0.4]), group(&[0.6, 0.6]), group(&[0.4, 0.4]), group(&[0.6, 0.6])];
        (groups, 3.0 * (0.08f64 / 24.0).sqrt() / (1e-4 + 1.5f64.sqrt()))
    }

    #[test]
    fn the_test_measures_the_spread_of_the_groups() {
        // Groups that agree: converged at any threshold.
        let same = [group(&[0.5, 0.5]), group(&[0.5, 0.5]), group(&[0.5, 0.5]), group(&[0.5, 0.5])];
        assert!(converged(&same, 1e-6, 8));
        let (apart, error) = apart();
        assert!(converged(&apart, (error * 1.01) as f32, 8) && !converged(&apart, (error * 0.99) as f32, 8));
        let empty = [group(&[]), group(&[0.5]), group(&[0.5]), group(&[0.5])];
        assert!(!converged(&empty, 1.0, 3), "a group with no samples, no decision");
    }

    /// The tolerance grows with the square root of the samples taken over
    /// the first round's: the same spread at four times the first round's
    /// samples passes at half the threshold.
    #[test]
    fn the_tolerance_grows_with_the_samples() {
        let (apart, error) = apart();
        let (pass, fail) = ((error * 0.51) as f32, (error * 0.49) as f32);
        assert!(converged(&apart, pass, 2) && !converged(&apart, fail, 2), "8 samples, first round 2");
        assert!(!converged(&apart, pass, 8), "8 samples, first round 8: the plain threshold");
    }
}
