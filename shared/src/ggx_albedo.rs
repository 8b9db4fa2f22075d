//! The directional albedo of the white single-scattering GGX lobe, for the
//! energy the principled surface's metal loses to single scattering
//! (Kulla and Conty, "Revisiting Physically Based Shading at Imageworks",
//! 2017): `E(mu, r)` for `mu = cos(theta_o)` and roughness `r = sqrt(alpha)`
//! on a 32 x 32 grid (`mu` and `r` at `k / 31`), then its cosine-weighted
//! average `E_avg(r)` over the hemisphere, 32 entries.
//!
//! The table is data, so host and coprocessor read the same numbers; it is
//! checked against a fresh integration by the test below, which also
//! prints it (`cargo test -p phitrace-shared ggx_albedo -- --ignored
//! --nocapture`).

/// Grid points per axis.
pub const N: usize = 32;

/// `E(mu, r)` at `mu = j / 31`, `r = i / 31`, row `i`, column `j` (the
/// first column at `mu = 1e-4`), then `E_avg(r)` at `r = i / 31`.
#[rustfmt::skip]
static TABLE: [f32; N * N + N] = include!("ggx_albedo_table.in");

/// Bilinear lookup of `E(mu, r)`.
#[inline]
pub fn albedo(mu: f32, r: f32) -> f32 {
    let (i, fi) = split(r);
    let (j, fj) = split(mu);
    let at = |i: usize, j: usize| TABLE[i * N + j];
    let a = at(i, j) + (at(i, j + 1) - at(i, j)) * fj;
    let b = at(i + 1, j) + (at(i + 1, j + 1) - at(i + 1, j)) * fj;
    a + (b - a) * fi
}

/// Linear lookup of `E_avg(r)`.
#[inline]
pub fn average(r: f32) -> f32 {
    let (i, f) = split(r);
    let avg = &TABLE[N * N..];
    avg[i] + (avg[i + 1] - avg[i]) * f
}

/// The cell of `x` in [0, 1] (clamped; NaN as 0) and the fraction into it.
#[inline]
fn split(x: f32) -> (usize, f32) {
    let t = if x > 0.0 { x.min(1.0) } else { 0.0 } * (N - 1) as f32;
    let i = (t as usize).min(N - 2);
    (i, t - i as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bsdf::{Bsdf, MIN_ALPHA};
    use glam::{Vec2, Vec3};

    /// `E(mu, r)` by visible-normal sampling on an `n` x `n` stratified grid
    /// offset by `shift`: the mean of the conductor's weight for F = 1. The
    /// samples lost below the horizon lie in a band of the cap's height as
    /// thin as alpha^2 / (1 + alpha^2), so `n` must be in the hundreds
    /// (a 128 grid is off by 8e-3 at r = 0.3, a 512 grid by about 2e-4).
    fn integrate(mu: f32, r: f32, n: usize, shift: f32) -> f64 {
        let mu = mu.max(1e-4);
        let wo = Vec3::new((1.0 - mu * mu).max(0.0).sqrt(), 0.0, mu);
        let bsdf = Bsdf::Conductor { f0: Vec3::ONE, alpha: (r * r).max(MIN_ALPHA) };
        let mut sum = 0.0;
        for a in 0..n {
            for b in 0..n {
                let u = Vec2::new((a as f32 + shift) / n as f32, (b as f32 + shift) / n as f32);
                if let Some(s) = bsdf.sample(wo, u, 0.5) {
                    sum += s.weight.x as f64;
                }
            }
        }
        sum / (n * n) as f64
    }

    fn average_of(r: f32, n: usize, shift: f32) -> f64 {
        // 2 * integral of E(mu) mu dmu by the midpoint rule on 64 panels.
        (0..64).map(|k| (k as f64 + 0.5) / 64.0).map(|mu| 2.0 * integrate(mu as f32, r, n, shift) * mu / 64.0).sum()
    }

    #[test]
    fn the_table_is_the_integral() {
        for i in (0..N).step_by(6) {
            let r = i as f32 / 31.0;
            for j in (0..N).step_by(6) {
                let mu = j as f32 / 31.0;
                let e = integrate(mu, r, 512, 0.37);
                assert!((albedo(mu, r) as f64 - e).abs() < 1e-3, "E({mu}, {r}) = {} against {e}", albedo(mu, r));
            }
        }
        for r in [0.0, 0.29, 0.71] {
            let avg = average_of(r, 256, 0.37);
            assert!((average(r) as f64 - avg).abs() < 2e-3, "E_avg({r}) = {} against {avg}", average(r));
        }
        // Smooth surfaces keep nearly everything; rough ones lose a lot.
        assert!(albedo(1.0, 0.0) > 0.99 && albedo(1.0, 1.0) < 0.4);
        assert!(average(0.0) > 0.98 && average(1.0) < average(0.5));
    }

    #[test]
    #[ignore = "prints the table's source"]
    fn print_the_table() {
        let rows: Vec<Vec<f64>> =
            (0..N).map(|i| (0..N).map(|j| integrate(j as f32 / 31.0, i as f32 / 31.0, 512, 0.5)).collect()).collect();
        // E_avg of the linear interpolant of each row, which is what the
        // lookup gives: then the compensation adds exactly what it lacks.
        let avg = rows.iter().map(|row| {
            let e = |mu: f64| {
                let t = mu * (N - 1) as f64;
                let j = (t as usize).min(N - 2);
                row[j] + (row[j + 1] - row[j]) * (t - j as f64)
            };
            (0..4096).map(|k| (k as f64 + 0.5) / 4096.0).map(|mu| 2.0 * e(mu) * mu / 4096.0).sum::<f64>()
        });
        let mut out = String::from("[\n");
        for row in &rows {
            let row: Vec<String> = row.iter().map(|e| format!("{e:.6}")).collect();
            out += &format!("    {},\n", row.join(", "));
        }
        let avg: Vec<String> = avg.map(|a| format!("{a:.6}")).collect();
        out += &format!("    {},\n]\n", avg.join(", "));
        std::fs::write(std::env::var("GGX_TABLE_OUT").unwrap_or("ggx_albedo_table.in".into()), out).unwrap();
    }
}
