//! Where a kernel call's samples go (`RowFilm`): the film of a fixed render,
//! or a round of adaptive sampling (`super::adaptive::Round`).

use crate::film::PixelAccum;

/// Where the samples of a row go: a fixed render's film (every pixel of
/// the row takes every sample, into its own sum) or a round of adaptive
/// sampling (`adaptive::Round`: the pixels still going, each sample into
/// its group).
pub(crate) trait RowFilm {
    /// The pixels of the row.
    fn pixels(&self) -> u32;
    /// Whether pixel `i` of the row takes this call's samples.
    fn takes(&self, i: u32) -> bool;
    /// Sample `sample` of pixel `i` gave radiance `rgb`.
    fn add(&mut self, i: u32, sample: u32, rgb: [f32; 3]);
}

impl RowFilm for [PixelAccum] {
    #[inline(always)]
    fn pixels(&self) -> u32 {
        self.len() as u32
    }

    #[inline(always)]
    fn takes(&self, _: u32) -> bool {
        true
    }

    #[inline(always)]
    fn add(&mut self, i: u32, _: u32, rgb: [f32; 3]) {
        self[i as usize].add_sample(rgb);
    }
}
