//! The importance table of an environment map: the piecewise-constant
//! density by which next-event estimation picks a direction on the map
//! (`light::sample_light`), and weighs a BSDF ray that meets the map
//! against it (`light::env_pdf`).
//!
//! The default table ([`EnvTable::Compensated`]) follows the map as the
//! kernel reconstructs it and leaves to BSDF sampling what BSDF sampling
//! does well:
//!
//! - **Finer cells than texels.** The kernel filters the map bilinearly
//!   between texel centres, so a small bright sun spills into its
//!   neighbours' cells, falling off linearly. The table's cells are 1/k of
//!   a texel on each axis (k = 4, 2 or 1: the finest whose table has at most
//!   [`MAX_CELLS`] cells) and each weighs the mean of the reconstructed map
//!   over it, in closed form. Radiance over density within a cell is then
//!   at most 2 (k >= 2; 4 at k = 1) times the cell's mean along an edge of
//!   the spill: no fireflies, and few samples spent where the map is dark.
//! - **MIS compensation** (Karlik et al. 2019, as pbrt-v4's image lights
//!   do): the map's mean radiance is subtracted from every cell (floored at
//!   0). Light sampling then spends its samples on what is brighter than
//!   the average, the sun; the smooth rest of the sky is found by BSDF
//!   sampling, which the power heuristic then weighs fully there. Every
//!   surface that samples lights also samples its BSDF over every direction
//!   the light could come from, so the sum stays unbiased. A constant map
//!   (nothing above its mean) keeps the uncompensated table.
//!
//! Measured on tatra's 1024 x 512 sky (a sun of 28 texels holding 71% of
//! the power) over the 1M-triangle sphere, 256x256, 32 spp, relative RMSE
//! of one render: diffuse 0.071 with the old table, 0.033 with this one
//! (Blender Cycles 5.0: 0.066); a rough metal 0.77, 0.25 (Cycles: 0.53).
//! [`EnvTable::Peak`], the old table, is kept for the paper's sampler,
//! whose images keep their bits.

use super::{luminance, KernelData};
use glam::Vec3;
use phitrace_shared::kernel::texture::srgb_to_linear;
use phitrace_shared::layout::texture_format;
use phitrace_shared::sampling::{build_cdf, sin_cos_turns};

/// Most cells a table is refined to (the map's own size where it is
/// larger): 8 Mi cells, 32 MiB of CDF. A 1024 x 512 map gets k = 4.
pub const MAX_CELLS: usize = 1 << 23;

/// Which importance table an environment map gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EnvTable {
    /// Cells of 1/k of a texel weighing the mean of the reconstructed map,
    /// less the map's mean: see the module's documentation.
    Compensated,
    /// One cell per texel, weighing the largest luminance of its 3 x 3
    /// neighbourhood (so that a bright texel's spill into its neighbours'
    /// cells is sampled, at the cost of sending them the bright texel's
    /// share of samples: on a 256 x 128 sky, a 3-texel sun with 71% of the
    /// power takes 95% of the samples, most of them in its dim neighbours).
    /// The paper's sampler keeps it, and so its images' bits.
    Peak,
}

impl EnvTable {
    /// Cells per texel on each axis of the table of a `w` x `h` map.
    pub fn refinement(self, w: usize, h: usize) -> usize {
        match self {
            EnvTable::Peak => 1,
            EnvTable::Compensated => [4, 2].into_iter().find(|k| k * k * w * h <= MAX_CELLS).unwrap_or(1),
        }
    }
}

/// Fill `kd`'s importance table for texture `texture`, a `w` x `h` map, and
/// return its size: `refinement(w, h)` times the map's on each axis. Every
/// cell's weight is multiplied by sin(theta) at its centre, its row's solid
/// angle.
pub fn build_env_table(kd: &mut KernelData, texture: usize, w: usize, h: usize, table: EnvTable) -> (u32, u32) {
    let lum = luminances(kd, texture, w * h);
    let k = table.refinement(w, h);
    let (tw, th) = (k * w, k * h);
    let sin_theta: Vec<f32> = (0..th).map(|y| sin_cos_turns(0.5 * (y as f32 + 0.5) / th as f32).0).collect();
    let mut cells: Vec<f32> = match table {
        EnvTable::Peak => (0..w * h).map(|i| peak(&lum, w, h, i % w, i / w)).collect(),
        EnvTable::Compensated => {
            let cols: Vec<Taps> = (0..tw).map(|x| taps(x, k, w, true)).collect();
            let mut cells = Vec::with_capacity(tw * th);
            for y in 0..th {
                let rows = taps(y, k, h, false);
                for c in &cols {
                    let line =
                        |&(row, wy): &(usize, f32)| wy * c.iter().map(|&(x, wx)| wx * lum[row * w + x]).sum::<f32>();
                    cells.push(rows.iter().map(line).sum());
                }
            }
            compensate(&mut cells, tw, &sin_theta);
            cells
        }
    };
    for (row, &s) in cells.chunks_exact_mut(tw).zip(&sin_theta) {
        row.iter_mut().for_each(|c| *c *= s);
    }
    let mut row_weights = Vec::with_capacity(th);
    let mut conditional = Vec::with_capacity(th * (tw + 1));
    for row in cells.chunks_exact(tw) {
        let (cdf, total) = build_cdf(row);
        conditional.extend_from_slice(&cdf);
        row_weights.push(total);
    }
    kd.env_marginal_cdf = build_cdf(&row_weights).0;
    kd.env_conditional_cdf = conditional;
    (tw as u32, th as u32)
}

/// The luminance of each of the first `n` texels of `texture`.
fn luminances(kd: &KernelData, texture: usize, n: usize) -> Vec<f32> {
    let tex = kd.textures[texture];
    let texel = |i: usize| -> f32 {
        let i = tex.offset as usize + i;
        match tex.format {
            texture_format::RGBA32F => luminance(Vec3::from_slice(&kd.float_texels[i][..3])),
            f => {
                let p = kd.byte_texels[i];
                let d = |c: u8| if f == texture_format::RGBA8_SRGB { srgb_to_linear(c) } else { c as f32 / 255.0 };
                luminance(Vec3::new(d(p[0]), d(p[1]), d(p[2])))
            }
        }
    };
    (0..n).map(texel).collect()
}

/// The largest luminance of texel (x, y)'s 3 x 3 neighbourhood (around in
/// longitude, clamped at the poles).
fn peak(lum: &[f32], w: usize, h: usize, x: usize, y: usize) -> f32 {
    let rows = [y.saturating_sub(1), y, (y + 1).min(h - 1)];
    let cols = [(x + w - 1) % w, x, (x + 1) % w];
    rows.iter().flat_map(|&r| cols.iter().map(move |&c| lum[r * w + c])).fold(0.0, f32::max)
}

/// Texels of an axis and their weights (a weight 0 where fewer count).
type Taps = [(usize, f32); 3];

/// The texels and weights whose sum is the mean, over cell `i` of `k` per
/// texel on an axis of `n` texels, of the linear interpolation between
/// texel centres (wrapping around, or clamped at the ends). A cell of
/// texel `t` lies on one side of its centre (k even), between `t` and one
/// neighbour; at k = 1 it straddles the centre, and the mean over the texel
/// is 1/8, 3/4, 1/8 of the texel and its two neighbours.
fn taps(i: usize, k: usize, n: usize, wrap: bool) -> Taps {
    let t = i / k;
    let prev = if t > 0 {
        t - 1
    } else if wrap {
        n - 1
    } else {
        0
    };
    let next = if t + 1 < n {
        t + 1
    } else if wrap {
        0
    } else {
        n - 1
    };
    if k == 1 {
        return [(prev, 0.125), (t, 0.75), (next, 0.125)];
    }
    // The cell's centre, in texels from the texel's left edge, and the
    // mean interpolation weight of the neighbour on that side.
    let centre = ((i % k) as f32 + 0.5) / k as f32;
    let neighbour = (centre - 0.5).abs();
    [(if centre < 0.5 { prev } else { next }, neighbour), (t, 1.0 - neighbour), (t, 0.0)]
}

/// Subtract the map's mean (over solid angle) from every cell, floored at
/// 0; unchanged where nothing is clearly above the mean (a constant map,
/// whose cells rounding would otherwise leave at 0 or a few ulps at random).
fn compensate(cells: &mut [f32], width: usize, sin_theta: &[f32]) {
    let (mut sum, mut area) = (0.0f64, 0.0f64);
    for (row, &s) in cells.chunks_exact(width).zip(sin_theta) {
        sum += row.iter().map(|&c| c as f64).sum::<f64>() * s as f64;
        area += width as f64 * s as f64;
    }
    let mean = (sum / area.max(f64::MIN_POSITIVE)) as f32;
    if cells.iter().fold(0.0f32, |a, &c| a.max(c)) > 1.001 * mean {
        cells.iter_mut().for_each(|c| *c = (*c - mean).max(0.0));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The taps' weights sum to 1, and the k cells of a texel average to
    /// the texel's own mean (the k = 1 weights).
    #[test]
    fn taps_are_the_interpolation_means() {
        for k in [1, 2, 4] {
            for i in 0..3 * k {
                let sum: f32 = taps(i, k, 3, true).iter().map(|t| t.1).sum();
                assert!((sum - 1.0).abs() < 1e-6, "k {k} cell {i}: {sum}");
            }
            let mut mean = [0.0f32; 3];
            for i in k..2 * k {
                for (t, w) in taps(i, k, 3, true) {
                    mean[t] += w / k as f32;
                }
            }
            assert_eq!(mean, [0.125, 0.75, 0.125], "k {k}");
        }
        // Clamped at the ends, wrapped around.
        assert_eq!(taps(0, 2, 4, false)[..2], [(0, 0.25), (0, 0.75)]);
        assert_eq!(taps(0, 2, 4, true)[..2], [(3, 0.25), (0, 0.75)]);
        assert_eq!(taps(7, 2, 4, true)[..2], [(0, 0.25), (3, 0.75)]);
    }

    /// The refinement stays within the cell budget.
    #[test]
    fn refinement_keeps_to_the_budget() {
        assert_eq!(EnvTable::Compensated.refinement(1024, 512), 4);
        assert_eq!(EnvTable::Compensated.refinement(2048, 1024), 2);
        assert_eq!(EnvTable::Compensated.refinement(4096, 2048), 1);
        assert_eq!(EnvTable::Compensated.refinement(8192, 4096), 1);
        assert_eq!(EnvTable::Peak.refinement(16, 8), 1);
    }

    /// Compensation removes the mean, keeps a constant map, and the mean
    /// is over solid angle (rows weighted by sin theta).
    #[test]
    fn compensation_subtracts_the_mean() {
        for value in [2.0f32, 0.1, 0.7] {
            let mut flat = vec![value; 12];
            compensate(&mut flat, 4, &[0.3, 1.0, 0.7]);
            assert_eq!(flat, vec![value; 12]);
        }
        // Rows of 1 (weight 1) and 4 (weight 0.5): mean (4 + 8) / 6 = 2.
        let mut cells = vec![1.0, 1.0, 1.0, 1.0, 4.0, 4.0, 4.0, 4.0];
        compensate(&mut cells, 4, &[1.0, 0.5]);
        assert_eq!(cells, vec![0.0, 0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 2.0]);
    }
}
