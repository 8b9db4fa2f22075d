//! The directional albedo of the white single-scattering GGX lobe, for the
//! energy the principled surface's metal loses to single scattering
//! (Kulla and Conty, "Revisiting Physically Based Shading at Imageworks",
//! 2017): `E(mu, r)` for `mu = cos(theta_o)` and roughness `r = sqrt(alpha)`
//! on a 32 x 32 grid (`mu` and `r` at `k / 31`), then its cosine-weighted
//! average `E_avg(r)` over the hemisphere, 32 entries.
//!
//! The same for the principled surface's dielectric specular layer (the
//! lobe with the exact dielectric Fresnel, seen from outside), for
//! `ETAS` IORs from 1 to 3: the base below it gets what the layer does not
//! reflect, `(1 - E(mu_o)) (1 - E(mu_i)) / (1 - E_avg)` (reciprocal, and a
//! white base under any layer loses no energy).
//!
//! The same for the rough glass lobe (reflection and refraction together,
//! as energy), from either side, on a 16 x 16 grid: its lobe is scaled by
//! `1 / E(mu_o)` to keep its energy.
//!
//! The tables are data, so host and coprocessor read the same numbers;
//! they are checked against a fresh integration by the tests below, which
//! also print them (`GGX_TABLE_OUT=shared/src/ggx_albedo_table.in
//! GGX_DIELECTRIC_OUT=shared/src/ggx_dielectric_table.in cargo test
//! --release -p phitrace-shared print_the_table -- --ignored`, and
//! `GGX_GLASS_OUT=shared/src/ggx_glass_table.in ... print_the_glass_table`).

/// Grid points per axis.
pub const N: usize = 32;

/// `E(mu, r)` at `mu = j / 31`, `r = i / 31`, row `i`, column `j` (the
/// first column at `mu = 1e-4`), then `E_avg(r)` at `r = i / 31`.
#[rustfmt::skip]
static TABLE: [f32; N * N + N] = include!("ggx_albedo_table.in");

/// IORs of the dielectric table: `1 + 2 k / (ETAS - 1)`.
pub const ETAS: usize = 8;

/// The dielectric layer's `E(mu, r)` at IOR index `k`, row `i`, column
/// `j` (as [`TABLE`]'s), `k` major; then `E_avg(r)` per IOR.
#[rustfmt::skip]
static DIELECTRIC: [f32; ETAS * (N * N + N)] = include!("ggx_dielectric_table.in");

/// Grid points per axis of the glass table.
pub const GLASS_N: usize = 16;

/// The rough glass lobe's energy albedo (what it reflects plus what it
/// refracts, counted as energy: the refracted radiance times eta'^2) as
/// single scattering gives it, `E(mu, r)` at `mu = j / 15`, `r = i / 15`,
/// for the `ETAS` IORs (inside over outside) from 1 to 3, seen from outside
/// (block `2 k`) and from inside (block `2 k + 1`); `k` major. The lobe is
/// scaled by `1 / E(mu_o)` so that it keeps its energy, as Cycles'
/// multiscatter GGX glass does.
#[rustfmt::skip]
static GLASS: [f32; ETAS * 2 * GLASS_N * GLASS_N] = include!("ggx_glass_table.in");

/// Trilinear lookup of the glass lobe's `E(mu, r)` for IOR `eta` (inside
/// over outside, clamped to [1, 3]), seen from inside or outside.
#[inline]
pub fn glass_albedo(mu: f32, r: f32, eta: f32, inside: bool) -> f32 {
    let (k, fk) = eta_cell(eta);
    let cell = |x: f32| {
        let t = if x > 0.0 { x.min(1.0) } else { 0.0 } * (GLASS_N - 1) as f32;
        let i = (t as usize).min(GLASS_N - 2);
        (i, t - i as f32)
    };
    let (i, fi) = cell(r);
    let (j, fj) = cell(mu);
    let side = usize::from(inside);
    trilinear(|k, i, j| GLASS[((2 * k + side) * GLASS_N + i) * GLASS_N + j], (k, fk), (i, fi), (j, fj))
}

/// `at` interpolated at cell `k`, `i`, `j` plus the fractions, `j` first.
#[inline(always)]
fn trilinear(at: impl Fn(usize, usize, usize) -> f32, k: (usize, f32), i: (usize, f32), j: (usize, f32)) -> f32 {
    let ((k, fk), (i, fi), (j, fj)) = (k, i, j);
    let plane = |k: usize| {
        let a = at(k, i, j) + (at(k, i, j + 1) - at(k, i, j)) * fj;
        let b = at(k, i + 1, j) + (at(k, i + 1, j + 1) - at(k, i + 1, j)) * fj;
        a + (b - a) * fi
    };
    let (p, q) = (plane(k), plane(k + 1));
    p + (q - p) * fk
}

/// The IOR's cell in the dielectric table (clamped to [1, 3]) and the
/// fraction into it.
#[inline]
fn eta_cell(eta: f32) -> (usize, f32) {
    let t = if eta > 1.0 { (eta - 1.0).min(2.0) } else { 0.0 } * 0.5 * (ETAS - 1) as f32;
    let k = (t as usize).min(ETAS - 2);
    (k, t - k as f32)
}

/// Trilinear lookup of the dielectric layer's `E(mu, r)` for IOR `eta`.
#[inline]
pub fn dielectric_albedo(mu: f32, r: f32, eta: f32) -> f32 {
    let (k, fk) = eta_cell(eta);
    let (i, fi) = split(r);
    let (j, fj) = split(mu);
    trilinear(|k, i, j| DIELECTRIC[k * N * N + i * N + j], (k, fk), (i, fi), (j, fj))
}

/// Bilinear lookup of the dielectric layer's `E_avg(r)` for IOR `eta`.
#[inline]
pub fn dielectric_average(r: f32, eta: f32) -> f32 {
    let (k, fk) = eta_cell(eta);
    let (i, fi) = split(r);
    let avg = &DIELECTRIC[ETAS * N * N..];
    let line = |k: usize| avg[k * N + i] + (avg[k * N + i + 1] - avg[k * N + i]) * fi;
    let (p, q) = (line(k), line(k + 1));
    p + (q - p) * fk
}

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

/// The cell of `x` in [0, 1] (clamped; NaN as 0) on a grid of `N` points
/// at `k / (N - 1)`, and the fraction into it (also the sheen table's).
#[inline]
pub(crate) fn split(x: f32) -> (usize, f32) {
    let t = if x > 0.0 { x.min(1.0) } else { 0.0 } * (N - 1) as f32;
    let i = (t as usize).min(N - 2);
    (i, t - i as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bsdf::{fresnel_dielectric, Bsdf, MIN_ALPHA};
    use glam::{Vec2, Vec3};

    /// `E(mu, r)` by visible-normal sampling on an `n` x `n` stratified grid
    /// offset by `shift`: the mean of the conductor's weight for F = 1. The
    /// samples lost below the horizon lie in a band of the cap's height as
    /// thin as alpha^2 / (1 + alpha^2), so `n` must be in the hundreds
    /// (a 128 grid is off by 8e-3 at r = 0.3, a 512 grid by about 2e-4).
    fn integrate(mu: f32, r: f32, n: usize, shift: f32) -> f64 {
        integrate_layer(mu, r, None, n, shift)
    }

    /// The same for the lobe with the dielectric Fresnel of `eta` (None:
    /// white).
    fn integrate_layer(mu: f32, r: f32, eta: Option<f32>, n: usize, shift: f32) -> f64 {
        let mu = mu.max(1e-4);
        let wo = Vec3::new((1.0 - mu * mu).max(0.0).sqrt(), 0.0, mu);
        let bsdf = Bsdf::Conductor { f0: Vec3::ONE, alpha: (r * r).max(MIN_ALPHA) };
        let mut sum = 0.0;
        for a in 0..n {
            for b in 0..n {
                let u = Vec2::new((a as f32 + shift) / n as f32, (b as f32 + shift) / n as f32);
                if let Some(s) = bsdf.sample(wo, u, 0.5) {
                    let fresnel = eta.map_or(1.0, |eta| fresnel_dielectric(wo.dot((wo + s.wi).normalize()), eta));
                    sum += (s.weight.x * fresnel) as f64;
                }
            }
        }
        sum / (n * n) as f64
    }

    fn average_of(r: f32, n: usize, shift: f32) -> f64 {
        // 2 * integral of E(mu) mu dmu by the midpoint rule on 64 panels.
        (0..64).map(|k| (k as f64 + 0.5) / 64.0).map(|mu| 2.0 * integrate(mu as f32, r, n, shift) * mu / 64.0).sum()
    }

    /// The cosine-weighted average of a row's linear interpolant, as the
    /// lookup gives it.
    fn row_average(row: &[f64]) -> f64 {
        let e = |mu: f64| {
            let t = mu * (N - 1) as f64;
            let j = (t as usize).min(N - 2);
            row[j] + (row[j + 1] - row[j]) * (t - j as f64)
        };
        (0..4096).map(|k| (k as f64 + 0.5) / 4096.0).map(|mu| 2.0 * e(mu) * mu / 4096.0).sum()
    }

    #[test]
    fn the_dielectric_table_is_the_integral() {
        for k in [0, 2, 5] {
            let eta = 1.0 + 2.0 * k as f32 / (ETAS - 1) as f32;
            for i in (0..N).step_by(7) {
                let r = i as f32 / 31.0;
                for j in (0..N).step_by(7) {
                    let mu = j as f32 / 31.0;
                    let e = integrate_layer(mu, r, Some(eta), 256, 0.37);
                    let got = dielectric_albedo(mu, r, eta) as f64;
                    assert!((got - e).abs() < 3e-3, "E({mu}, {r}, {eta}) = {got} against {e}");
                }
            }
        }
        // A smooth layer of IOR 1.5 reflects what Fresnel says, to the
        // interpolation between the table's IORs (1.29 and 1.57).
        for mu in [0.2f32, 0.5, 1.0] {
            let (e, f) = (dielectric_albedo(mu, 0.0, 1.5), fresnel_dielectric(mu, 1.5));
            assert!((e - f).abs() < 0.03 * f, "mu {mu}: {e} against Fresnel {f}");
        }
        assert!(dielectric_average(0.5, 1.0) < 1e-4, "IOR 1 reflects nothing");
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

    /// The glass lobe's energy albedo by sampling it (single scattering) on
    /// an `n` x `n` stratified grid, the lobe choice stratified too.
    fn integrate_glass(mu: f32, r: f32, eta: f32, inside: bool, n: usize) -> f64 {
        // IOR 1 is no interface (its half vector degenerates): all gets through.
        if eta <= 1.0 {
            return 1.0;
        }
        // The first column stands for the grazing end, where sampling degenerates.
        let mu = mu.max(0.02);
        let z = if inside { -mu } else { mu };
        let wo = Vec3::new((1.0 - mu * mu).max(0.0).sqrt(), 0.0, z);
        let alpha = (r * r).max(MIN_ALPHA);
        let mut sum = 0.0;
        for a in 0..n {
            for b in 0..n {
                let u = Vec2::new((a as f32 + 0.5) / n as f32, (b as f32 + 0.5) / n as f32);
                let u_lobe = ((a * 7 + b * 13) % n) as f32 / n as f32 + 0.5 / n as f32;
                if let Some(s) = crate::bsdf::rough_dielectric_single(eta, alpha, wo, u, u_lobe) {
                    let through = s.wi.z * wo.z < 0.0;
                    let etap = if !through {
                        1.0
                    } else if inside {
                        1.0 / eta
                    } else {
                        eta
                    };
                    sum += (s.weight.x * etap * etap) as f64;
                }
            }
        }
        sum / (n * n) as f64
    }

    #[test]
    fn the_glass_table_is_the_integral() {
        for k in [0, 3, 6] {
            let eta = 1.0 + 2.0 * k as f32 / (ETAS - 1) as f32;
            for inside in [false, true] {
                for i in (0..GLASS_N).step_by(5) {
                    let r = i as f32 / 15.0;
                    for j in (2..GLASS_N).step_by(5) {
                        let mu = j as f32 / 15.0;
                        let e = integrate_glass(mu, r, eta, inside, 128);
                        let got = glass_albedo(mu, r, eta, inside) as f64;
                        assert!((got - e).abs() < 5e-3, "E({mu}, {r}, {eta}, inside {inside}) = {got} against {e}");
                    }
                }
            }
        }
        // Smooth glass keeps everything; rough glass loses some.
        assert!(glass_albedo(0.8, 0.0, 1.5, false) > 0.99 && glass_albedo(0.8, 1.0, 1.5, false) < 0.95);
    }

    #[test]
    #[ignore = "prints the glass table's source"]
    fn print_the_glass_table() {
        let mut out = String::from("[\n");
        for k in 0..ETAS {
            let eta = 1.0 + 2.0 * k as f32 / (ETAS - 1) as f32;
            for inside in [false, true] {
                for i in 0..GLASS_N {
                    let row: Vec<String> = (0..GLASS_N)
                        .map(|j| format!("{:.6}", integrate_glass(j as f32 / 15.0, i as f32 / 15.0, eta, inside, 256)))
                        .collect();
                    out += &format!("    {},\n", row.join(", "));
                }
            }
        }
        std::fs::write(std::env::var("GGX_GLASS_OUT").unwrap_or("ggx_glass_table.in".into()), out + "]\n").unwrap();
    }

    #[test]
    #[ignore = "prints the tables' source"]
    fn print_the_table() {
        let grid = |eta: Option<f32>| -> Vec<Vec<f64>> {
            (0..N)
                .map(|i| (0..N).map(|j| integrate_layer(j as f32 / 31.0, i as f32 / 31.0, eta, 512, 0.5)).collect())
                .collect()
        };
        let source = |blocks: &[Vec<Vec<f64>>]| {
            let mut out = String::from("[\n");
            for rows in blocks {
                for row in rows {
                    let row: Vec<String> = row.iter().map(|e| format!("{e:.6}")).collect();
                    out += &format!("    {},\n", row.join(", "));
                }
            }
            // E_avg of each row's linear interpolant, which is what the
            // lookup gives: then the compensation adds exactly what it lacks.
            for rows in blocks {
                let avg: Vec<String> = rows.iter().map(|row| format!("{:.6}", row_average(row))).collect();
                out += &format!("    {},\n", avg.join(", "));
            }
            out + "]\n"
        };
        let white = grid(None);
        std::fs::write(std::env::var("GGX_TABLE_OUT").unwrap_or("ggx_albedo_table.in".into()), source(&[white]))
            .unwrap();
        let layers: Vec<_> = (0..ETAS).map(|k| grid(Some(1.0 + 2.0 * k as f32 / (ETAS - 1) as f32))).collect();
        let out = std::env::var("GGX_DIELECTRIC_OUT").unwrap_or("ggx_dielectric_table.in".into());
        std::fs::write(out, source(&layers)).unwrap();
    }
}
