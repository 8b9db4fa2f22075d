//! The sheen's fitted linearly transformed cosines (Zeltner, Burley and
//! Chiang, "Practical Multiple-Scattering Sheen Using Linearly Transformed
//! Cosines", 2022), the table Cycles' Principled BSDF renders its sheen
//! with: for `mu = cos(theta_o)` and the sheen roughness `r`, the
//! transform's `a` and `b` and the lobe's directional albedo (a volume of
//! fibres, multiple scattering included) on a 32 x 32 grid, `mu` and `r`
//! at `k / 31`. The numbers are the fit's (third-party data, Apache-2.0:
//! see the header of `sheen_ltc_table.in`); the lobe is
//! [`crate::bsdf::Bsdf::Principled`]'s top layer.

use crate::ggx_albedo::split;

/// Grid points per axis (the GGX tables', whose cells it shares).
pub const N: usize = crate::ggx_albedo::N;

/// `a`, then `b`, then the albedo: each `N x N`, row `i` at `r = i / 31`,
/// column `j` at `mu = j / 31`.
#[rustfmt::skip]
#[allow(clippy::approx_constant)]
static TABLE: [f32; 3 * N * N] = include!("sheen_ltc_table.in");

/// The sheen at `mu` and roughness `r` (both clamped to [0, 1], NaN as 0):
/// the transform's `(a, b)` and the albedo, each bilinear in its block.
#[inline]
pub fn lookup(mu: f32, r: f32) -> (f32, f32, f32) {
    let (i, fi) = split(r);
    let (j, fj) = split(mu);
    let block = |k: usize| {
        let at = |i: usize, j: usize| TABLE[k * N * N + i * N + j];
        let p = at(i, j) + (at(i, j + 1) - at(i, j)) * fj;
        let q = at(i + 1, j) + (at(i + 1, j + 1) - at(i + 1, j)) * fj;
        p + (q - p) * fi
    };
    (block(0), block(1), block(2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookups_hit_the_grid_and_stay_in_range() {
        // On grid points the lookup is the entry itself.
        for (i, j) in [(0, 0), (5, 17), (31, 31), (31, 0), (12, 31)] {
            let (a, b, albedo) = lookup(j as f32 / 31.0, i as f32 / 31.0);
            let entry = |k: usize| TABLE[k * N * N + i * N + j];
            assert!((a - entry(0)).abs() < 1e-6 && (b - entry(1)).abs() < 1e-6, "({i}, {j})");
            assert!((albedo - entry(2)).abs() < 1e-6, "({i}, {j})");
        }
        // Albedos are albedos; out-of-range and NaN inputs are clamped.
        assert!(TABLE[2 * N * N..].iter().all(|&x| (0.0..=1.0).contains(&x)));
        assert_eq!(lookup(f32::NAN, -3.0), lookup(0.0, 0.0));
        assert_eq!(lookup(7.0, 2.0), lookup(1.0, 1.0));
        // Rough sheen reflects more than smooth sheen, everywhere.
        for j in 0..N {
            let mu = j as f32 / 31.0;
            assert!(lookup(mu, 1.0).2 > lookup(mu, 0.1).2, "mu {mu}");
        }
    }
}
