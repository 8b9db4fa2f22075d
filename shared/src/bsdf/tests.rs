//! The BSDFs' tests: chi-square tests of sampling against evaluation,
//! energy, reciprocity, closed forms and degenerate inputs.

use super::*;
use crate::sampling::tests::{chi2_test, Pcg32};
use crate::sampling::{sample_uniform_sphere, ONE_MINUS_EPSILON};
use core::f32::consts::PI;

/// Chi-square tests in this module (Bonferroni correction): Diffuse,
/// Conductor at alpha 0.05, 0.3 and 0.8, Principled at three (metallic,
/// alpha) pairs and with a coat and a tinted specular layer, each at
/// three incident angles; rough glass from outside at three angles and
/// from inside at two; the diffuse lobe and a principled surface with a
/// diffuse normal of their own at three angles; the split lobe pick of a
/// sheened, a tilted-coat and a bent-normal principled surface at three
/// angles.
const CHI2_TESTS: f64 = 44.0;
const SIGNIFICANCE: f64 = 0.01;
const CHI2_SAMPLES: usize = 1_000_000;
const COS_BINS: usize = 20;
const PHI_BINS: usize = 40;

fn dir(theta_deg: f32, phi: f32) -> Vec3 {
    let t = theta_deg.to_radians();
    Vec3::new(t.sin() * phi.cos(), t.sin() * phi.sin(), t.cos())
}

/// Normal, 45° and grazing 80° incidence, azimuths off the axes.
fn test_wos() -> [(f32, Vec3); 3] {
    [(0.0, Vec3::Z), (45.0, dir(45.0, 0.3)), (80.0, dir(80.0, 2.0))]
}

fn bin_of(w: Vec3) -> usize {
    let c = (((w.z.clamp(-1.0, 1.0) + 1.0) * 0.5 * COS_BINS as f32) as usize).min(COS_BINS - 1);
    let phi = w.y.atan2(w.x).rem_euclid(2.0 * PI);
    let p = ((phi / (2.0 * PI) * PHI_BINS as f32) as usize).min(PHI_BINS - 1);
    c * PHI_BINS + p
}

const GL_X: [f64; 4] =
    [-0.861_136_311_594_052_6, -0.339_981_043_584_856_3, 0.339_981_043_584_856_3, 0.861_136_311_594_052_6];
const GL_W: [f64; 4] =
    [0.347_854_845_137_453_8, 0.652_145_154_862_546_1, 0.652_145_154_862_546_1, 0.347_854_845_137_453_8];

/// 4x4 Gauss-Legendre rule on [x0, x1] x [y0, y1].
fn gl2(f: &impl Fn(f64, f64) -> f64, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    let (hx, hy) = (0.5 * (x1 - x0), 0.5 * (y1 - y0));
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let mut s = 0.0;
    for i in 0..4 {
        for j in 0..4 {
            s += GL_W[i] * GL_W[j] * f(cx + hx * GL_X[i], cy + hy * GL_X[j]);
        }
    }
    s * hx * hy
}

/// Adaptive quadrature: split into quadrants until they agree with the
/// parent to 1e-6 relative (or depth runs out).
fn adapt(f: &impl Fn(f64, f64) -> f64, r: [f64; 4], whole: f64, depth: u32) -> f64 {
    let [x0, x1, y0, y1] = r;
    let (xm, ym) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let quads = [[x0, xm, y0, ym], [xm, x1, y0, ym], [x0, xm, ym, y1], [xm, x1, ym, y1]];
    let parts = quads.map(|q| gl2(f, q[0], q[1], q[2], q[3]));
    let sum: f64 = parts.iter().sum();
    if depth == 0 || (sum - whole).abs() <= 1e-6 * sum.abs() + 1e-13 {
        return sum;
    }
    (0..4).map(|k| adapt(f, quads[k], parts[k], depth - 1)).sum()
}

/// Probability of each (cos θ, φ) bin under the density `density`: ∫ pdf sinθ dθ dφ.
fn expected_probabilities(density: &impl Fn(Vec3) -> f32) -> Vec<f64> {
    let pdf = |theta: f64, phi: f64| {
        let (st, ct) = theta.sin_cos();
        let w = Vec3::new((st * phi.cos()) as f32, (st * phi.sin()) as f32, ct as f32);
        density(w) as f64 * st
    };
    let mut p = vec![0.0; COS_BINS * PHI_BINS];
    for c in 0..COS_BINS {
        let c0 = -1.0 + 2.0 * c as f64 / COS_BINS as f64;
        let c1 = -1.0 + 2.0 * (c + 1) as f64 / COS_BINS as f64;
        let (t0, t1) = (c1.acos(), c0.acos());
        for k in 0..PHI_BINS {
            let p0 = 2.0 * std::f64::consts::PI * k as f64 / PHI_BINS as f64;
            let p1 = 2.0 * std::f64::consts::PI * (k + 1) as f64 / PHI_BINS as f64;
            // Start from a 2x2 split so narrow lobes are not missed.
            let (tm, pm) = (0.5 * (t0 + t1), 0.5 * (p0 + p1));
            let mut s = 0.0;
            for r in [[t0, tm, p0, pm], [tm, t1, p0, pm], [t0, tm, pm, p1], [tm, t1, pm, p1]] {
                s += adapt(&pdf, r, gl2(&pdf, r[0], r[1], r[2], r[3]), 10);
            }
            p[c * PHI_BINS + k] = s;
        }
    }
    p
}

/// Histogram of sampled directions against integrated pdf; the last cell
/// holds failed samples (expected: the pdf's mass outside the support).
fn chi2_bsdf(name: &str, bsdf: Bsdf, wo: Vec3, seed: u64) -> f64 {
    chi2_sampler(name, |u, ul| bsdf.sample(wo, u, ul).map(|s| s.wi), |w| bsdf.eval(wo, w).1, seed)
}

/// [`chi2_bsdf`] of a sampler and the density it claims.
fn chi2_sampler(
    name: &str,
    sample: impl Fn(Vec2, f32) -> Option<Vec3>,
    density: impl Fn(Vec3) -> f32,
    seed: u64,
) -> f64 {
    let nb = COS_BINS * PHI_BINS;
    let mut obs = vec![0.0; nb + 1];
    let mut rng = Pcg32::new(seed, 0x5eed);
    for _ in 0..CHI2_SAMPLES {
        let u = rng.next_vec2();
        let ul = rng.next_f32();
        match sample(u, ul) {
            Some(wi) => obs[bin_of(wi)] += 1.0,
            None => obs[nb] += 1.0,
        }
    }
    let probs = expected_probabilities(&density);
    let total: f64 = probs.iter().sum();
    assert!(total <= 1.0 + 1e-4, "{name}: pdf integrates to {total}");
    let mut exp: Vec<f64> = probs.iter().map(|p| p * CHI2_SAMPLES as f64).collect();
    exp.push((1.0 - total).max(0.0) * CHI2_SAMPLES as f64);
    let r = chi2_test(&obs, &exp, 5.0).unwrap_or_else(|e| panic!("{name}: {e}"));
    println!(
        "chi2 {name}: chi2 = {:.1}, dof = {}, p = {:.4} (pdf mass {:.6}, failed {})",
        r.chi2, r.dof, r.p_value, total, obs[nb]
    );
    assert!(
        r.p_value >= SIGNIFICANCE / CHI2_TESTS,
        "{name}: p = {} < {} (chi2 {}, dof {})",
        r.p_value,
        SIGNIFICANCE / CHI2_TESTS,
        r.chi2,
        r.dof
    );
    r.p_value
}

/// [`chi2_sampler`] of a sampler of `seen` against the density of its
/// evaluation where the value is not zero (a bent normal leaves some
/// directions with a density but no light).
fn chi2_seen(name: &str, seen: &BsdfAt, sample: impl Fn(Vec2, f32) -> Option<Vec3>, seed: u64) -> f64 {
    let density = |w: Vec3| match seen.eval(w) {
        (f, pdf) if f != Vec3::ZERO => pdf,
        _ => 0.0,
    };
    chi2_sampler(name, sample, density, seed)
}

/// A normal map's correction whose diffuse normal is not the frame's: the
/// frame's normal turned towards the viewer for the glossy lobes, the
/// map's own normal tilted away.
fn bent_bump() -> Bump {
    Bump { smooth: Vec3::new(0.3, 0.1, 0.95).normalize(), diffuse: Vec3::new(0.7, -0.2, 0.6).normalize() }
}

/// With a diffuse normal of its own, the diffuse lobe and the principled
/// surface sample the density they evaluate, below the frame's horizon
/// too; a sample exists exactly where the evaluation is not zero (light
/// from the wrong side of the smooth surface is none).
#[test]
fn chi2_bent_diffuse_normal() {
    let bump = bent_bump();
    let bsdfs = [
        ("diffuse", Bsdf::Diffuse { albedo: Vec3::new(0.8, 0.5, 0.2) }),
        (
            "principled",
            Bsdf::Principled { base: Vec3::new(0.8, 0.5, 0.2), metallic: 0.3, alpha: 0.3, eta: 1.5, layers: LAYERED },
        ),
    ];
    for (k, (name, bsdf)) in bsdfs.into_iter().enumerate() {
        for (j, (deg, wo)) in test_wos().into_iter().enumerate() {
            let seen = bsdf.at(wo, Some(bump));
            let seed = 1200 + 10 * k as u64 + j as u64;
            let name = format!("{name}, bent diffuse normal, {deg}°");
            chi2_seen(&name, &seen, |u, ul| seen.sample(u, ul).map(|s| s.wi), seed);
        }
    }
}

#[test]
fn chi2_diffuse() {
    let bsdf = Bsdf::Diffuse { albedo: Vec3::new(0.8, 0.5, 0.2) };
    chi2_at_test_wos("diffuse", bsdf, 100);
}

fn chi2_conductor(alpha: f32, seed: u64) {
    let bsdf = Bsdf::Conductor { f0: Vec3::new(0.9, 0.6, 0.3), alpha };
    chi2_at_test_wos(&format!("conductor alpha {alpha}"), bsdf, seed);
}

#[test]
fn chi2_conductor_alpha_005() {
    chi2_conductor(0.05, 200);
}

#[test]
fn chi2_conductor_alpha_03() {
    chi2_conductor(0.3, 300);
}

#[test]
fn chi2_conductor_alpha_08() {
    chi2_conductor(0.8, 400);
}

fn chi2_principled(metallic: f32, alpha: f32, seed: u64) {
    let bsdf = Bsdf::Principled { base: Vec3::new(0.8, 0.5, 0.2), metallic, alpha, eta: 1.5, layers: Layers::NONE };
    chi2_at_test_wos(&format!("principled metallic {metallic} alpha {alpha}"), bsdf, seed);
}

#[test]
fn chi2_principled_dielectric_smooth() {
    chi2_principled(0.0, 0.05, 500);
}

#[test]
fn chi2_principled_half_metal() {
    chi2_principled(0.5, 0.3, 600);
}

#[test]
fn chi2_principled_rough() {
    chi2_principled(0.2, 0.8, 700);
}

/// A glossy coat over a rough, tinted, weaker specular layer.
const LAYERED: Layers =
    Layers { specular: 0.6, tint: Vec3::new(1.0, 0.6, 0.3), coat: 0.8, coat_alpha: 0.02, ..Layers::NONE };

/// A tinted sheen over all of that.
const SHEENED: Layers = Layers { sheen: Vec3::new(0.9, 0.7, 0.5), sheen_roughness: 0.5, ..LAYERED };

#[test]
fn chi2_principled_coated() {
    let bsdf =
        Bsdf::Principled { base: Vec3::new(0.8, 0.5, 0.2), metallic: 0.3, alpha: 0.5, eta: 1.5, layers: LAYERED };
    chi2_at_test_wos("coated principled", bsdf, 800);
}

#[test]
fn chi2_principled_sheened() {
    let bsdf =
        Bsdf::Principled { base: Vec3::new(0.8, 0.5, 0.2), metallic: 0.3, alpha: 0.5, eta: 1.5, layers: SHEENED };
    chi2_at_test_wos("sheened principled", bsdf, 850);
    // Sheen alone (a black base, no specular layer): the lobe's own sampling.
    let layers = Layers { specular: 0.0, sheen: Vec3::ONE, sheen_roughness: 0.8, ..Layers::NONE };
    let bsdf = Bsdf::Principled { base: Vec3::ZERO, metallic: 0.0, alpha: 0.5, eta: 1.5, layers };
    chi2_at_test_wos("sheen alone", bsdf, 870);
}

/// The split lobe pick (`BsdfAt::sample_split`: the lobe picked by `u.x`,
/// which is then stretched over the lobe's share) samples the density the
/// mixture evaluates, as the pick by a lobe number of its own does, and
/// its weight and density are the evaluation's at the direction.
#[test]
fn chi2_principled_split_pick() {
    let base = Vec3::new(0.8, 0.5, 0.2);
    let bent = Bsdf::Principled { base, metallic: 0.3, alpha: 0.3, eta: 1.5, layers: LAYERED };
    let sheened = Bsdf::Principled { base, metallic: 0.3, alpha: 0.5, eta: 1.5, layers: SHEENED };
    let cases =
        [("sheened", sheened, None), ("tilted coat", tilted_coat(), None), ("bent normal", bent, Some(bent_bump()))];
    for (k, (name, bsdf, bump)) in cases.into_iter().enumerate() {
        for (j, (deg, wo)) in test_wos().into_iter().enumerate() {
            let seen = bsdf.at(wo, bump);
            let seed = 1300 + 10 * k as u64 + j as u64;
            chi2_seen(&format!("{name}, split pick, {deg}°"), &seen, |u, _| seen.sample_split(u).map(|s| s.wi), seed);
            let mut rng = Pcg32::new(seed, 0x5971);
            for _ in 0..1000 {
                let Some(s) = seen.sample_split(rng.next_vec2()) else { continue };
                let (f, pdf) = seen.eval(s.wi);
                assert!((s.pdf - pdf).abs() <= 1e-4 * pdf, "{name} {deg}°: density {} against {pdf}", s.pdf);
                let expected = f / pdf;
                assert!(
                    (s.weight - expected).abs().max_element() <= 1e-4 * expected.max_element().max(1.0),
                    "{name} {deg}°: weight {} against {expected}",
                    s.weight
                );
            }
        }
    }
}

/// The coat's own normal (tilted from the surface's), with the sheen
/// between the two.
fn tilted_coat() -> Bsdf {
    let layers = Layers { coat_normal: Vec3::new(0.3, -0.2, 1.0).normalize(), ..SHEENED };
    Bsdf::Principled { base: Vec3::new(0.8, 0.5, 0.2), metallic: 0.3, alpha: 0.5, eta: 1.5, layers }
}

#[test]
fn chi2_principled_tilted_coat() {
    chi2_at_test_wos("tilted coat", tilted_coat(), 880);
}

/// The sheen's lobe integrates to 1 over the hemisphere for every angle
/// and roughness of the table (a transformed cosine does), so that the
/// layer reflects exactly its colour x the table's albedo.
#[test]
fn sheen_lobe_is_normalized() {
    use super::sheen::sheen_at;
    for r in [0.05f32, 0.2, 0.5, 0.8, 1.0] {
        for deg in [0.0f32, 30.0, 60.0, 80.0] {
            let Some(s) = sheen_at(Vec3::ONE, r, dir(deg, 0.7)) else {
                // Only where the fit itself has no lobe.
                let (a, _, albedo) = crate::sheen_ltc::lookup(dir(deg, 0.7).z, r);
                assert!(
                    a.abs() < 1e-5 || albedo < 1e-5,
                    "roughness {r} at {deg}°: no sheen, but a {a}, albedo {albedo}"
                );
                continue;
            };
            // Midpoint rule in (cos theta, phi).
            let (n, m) = (400, 400);
            let mut sum = 0.0f64;
            for i in 0..n {
                let z = (i as f32 + 0.5) / n as f32;
                let sin = (1.0 - z * z).sqrt();
                for j in 0..m {
                    let phi = (j as f32 + 0.5) / m as f32 * core::f32::consts::TAU;
                    sum += s.density(Vec3::new(sin * phi.cos(), sin * phi.sin(), z)) as f64;
                }
            }
            let integral = sum * core::f64::consts::TAU / (n * m) as f64;
            assert!((integral - 1.0).abs() < 5e-3, "roughness {r} at {deg}°: {integral}");
        }
    }
    // Black, and roughness 0 (which the fit leaves empty), are no sheen.
    assert!(sheen_at(Vec3::ZERO, 0.5, Vec3::Z).is_none());
    assert!(sheen_at(Vec3::ONE, 0.0, dir(40.0, 0.0)).is_none());
}

/// [`chi2_bsdf`] at each of [`test_wos`], seeds from `seed` on.
fn chi2_at_test_wos(name: &str, bsdf: Bsdf, seed: u64) {
    for (k, (deg, wo)) in test_wos().into_iter().enumerate() {
        chi2_bsdf(&format!("{name} wo {deg}°"), bsdf, wo, seed + k as u64);
    }
}

fn rough_glass(alpha: f32) -> Bsdf {
    Bsdf::RoughDielectric { eta: 1.5, tint: Vec3::new(1.0, 0.8, 0.6), specular: Vec3::ONE, alpha }
}

/// Rough glass whose reflectance the specular tint colours.
fn tinted_rough_glass(alpha: f32) -> Bsdf {
    Bsdf::RoughDielectric { eta: 1.5, tint: Vec3::new(1.0, 0.8, 0.6), specular: Vec3::new(0.2, 1.0, 2.5), alpha }
}

#[test]
fn chi2_rough_dielectric() {
    chi2_at_test_wos("rough glass alpha 0.3", rough_glass(0.3), 900);
    // From inside: below the critical angle, and past it (total internal reflection).
    for (k, deg) in [20.0f32, 50.0].into_iter().enumerate() {
        let wo = -dir(deg, 1.1);
        chi2_bsdf(&format!("rough glass alpha 0.2 from inside {deg}°"), rough_glass(0.2), wo, 950 + k as u64);
    }
    chi2_at_test_wos("tinted rough glass alpha 0.3", tinted_rough_glass(0.3), 960);
    chi2_bsdf("tinted rough glass alpha 0.2 from inside 20°", tinted_rough_glass(0.2), -dir(20.0, 1.1), 990);
}

/// Rough glass: sampling matches evaluation on both sides at every
/// roughness; what it reflects plus what it transmits (radiance scaled
/// back by eta'^2) is the light that arrives within 3% (the energy
/// compensation of the glass table; tinted by a specular tint, 5%), from
/// outside and from inside;
/// smooth enough, it refracts as Snell says.
#[test]
fn rough_dielectric_samples_evaluates_and_keeps_energy() {
    let mut rng = Pcg32::new(41, 3);
    for (alpha, bsdf) in
        [0.01, 0.1, 0.4, 1.0].into_iter().flat_map(|a| [(a, rough_glass(a)), (a, tinted_rough_glass(a))])
    {
        for _ in 0..30 {
            let mut wo = random_upper(&mut rng);
            if rng.next_f32() < 0.5 {
                wo = -wo;
            }
            if wo.z.abs() < 0.05 {
                continue;
            }
            for _ in 0..300 {
                let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) else {
                    continue;
                };
                assert!(!s.delta && (s.wi.length() - 1.0).abs() < 1e-4, "{s:?}");
                let (f, pdf) = bsdf.eval(wo, s.wi);
                assert!(rel_close(s.pdf, pdf, 2e-3), "alpha {alpha} {wo} {s:?}: eval pdf {pdf}");
                for c in 0..3 {
                    assert!(rel_close(s.weight[c], f[c] / pdf, 2e-3), "alpha {alpha} {wo} {s:?}: {f} / {pdf}");
                }
            }
        }
    }
    // A specular tint moves light between reflection and transmission,
    // channel by channel, and nearly keeps the sum.
    let tinted = |alpha| Bsdf::RoughDielectric { eta: 1.5, tint: Vec3::ONE, specular: Vec3::new(0.0, 0.5, 3.0), alpha };
    for (bsdf, channel) in [0.01f32, 0.2, 0.8].into_iter().flat_map(|a| {
        let white = Bsdf::RoughDielectric { eta: 1.5, tint: Vec3::ONE, specular: Vec3::ONE, alpha: a };
        [(white, 0), (tinted(a), 0), (tinted(a), 2)]
    }) {
        for (deg, inside) in [(0.0f32, false), (45.0, false), (75.0, false), (30.0, true)] {
            let wo = if inside { -dir(deg, 0.3) } else { dir(deg, 0.3) };
            let (n, mut sum) = (200_000, 0.0f64);
            for _ in 0..n {
                if let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) {
                    let transmitted = s.wi.z * wo.z < 0.0;
                    let etap: f64 = if !transmitted {
                        1.0
                    } else if wo.z > 0.0 {
                        1.5
                    } else {
                        1.0 / 1.5
                    };
                    sum += s.weight[channel] as f64 * etap * etap;
                }
            }
            let mean = sum / n as f64;
            // The tinted lobe keeps the white one's compensation (as
            // Cycles' does), which its share of reflection moves off by up
            // to 4.5% at roughness 0.9.
            let bound = if let Bsdf::RoughDielectric { specular: Vec3::ONE, .. } = bsdf { 0.03 } else { 0.05 };
            assert!((mean - 1.0).abs() < bound, "{bsdf:?} wo {deg}° inside {inside} channel {channel}: {mean}");
        }
    }
    // Nearly smooth, light from straight above goes on straight down.
    let s = rough_glass(1e-3).sample(Vec3::Z, Vec2::new(0.3, 0.5), 0.9).expect("a sample");
    assert!(s.wi.z < -0.9999, "{s:?}");
}

/// The layers: a white coated surface keeps its energy (the coat takes
/// what it reflects from the layers below); no specular layer leaves
/// the white base all of it; a tinted specular layer keeps less, and
/// the coat alone over a black base reflects what its albedo says; so
/// does a sheen, which over white keeps the energy too.
#[test]
fn layers_keep_or_take_energy_as_they_should() {
    const N: usize = 100_000;
    let mut rng = Pcg32::new(31, 9);
    let mut mean_of = |bsdf: Bsdf, wo: Vec3| {
        let mut sum = Vec3::ZERO.as_dvec3();
        for _ in 0..N {
            if let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) {
                sum += s.weight.as_dvec3();
            }
        }
        sum / N as f64
    };
    let white = |layers| Bsdf::Principled { base: Vec3::ONE, metallic: 0.0, alpha: 0.3, eta: 1.5, layers };
    let coated = Layers { coat: 1.0, coat_alpha: 0.01, ..Layers::NONE };
    let bare = Layers { specular: 0.0, ..Layers::NONE };
    let tinted = Layers { tint: Vec3::new(1.0, 0.2, 0.2), specular: 2.0, ..Layers::NONE };
    for deg in [0.0, 40.0, 75.0] {
        let wo = dir(deg, 0.4);
        let m = mean_of(white(coated), wo);
        assert!((m - 1.0).abs().max_element() < 0.01, "coated white at {deg}°: {m}");
        let m = mean_of(white(bare), wo);
        assert!((m - 1.0).abs().max_element() < 1e-4, "no specular layer at {deg}°: {m}");
        let m = mean_of(white(tinted), wo);
        assert!(m.x > 0.99 && m.y < m.x - 0.01 && (m.y - m.z).abs() < 0.01, "tinted at {deg}°: {m}");
        let black = Bsdf::Principled { base: Vec3::ZERO, metallic: 0.0, alpha: 0.3, eta: 1.0, layers: coated };
        let m = mean_of(black, wo);
        let f0 = fresnel_dielectric(1.0, COAT_ETA) as f64;
        assert!(m.x >= 0.9 * f0 && m.x < 0.5, "the coat alone at {deg}°: {m}");
        // A white sheen takes from the white base what it reflects: the
        // sum is 1; over black, it reflects the table's albedo.
        for r in [0.3, 1.0] {
            let sheen = Layers { specular: 0.0, sheen: Vec3::ONE, sheen_roughness: r, ..Layers::NONE };
            let m = mean_of(white(sheen), wo);
            assert!((m - 1.0).abs().max_element() < 0.01, "white sheen {r} over white at {deg}°: {m}");
            let black = Bsdf::Principled { base: Vec3::ZERO, metallic: 0.0, alpha: 0.3, eta: 1.5, layers: sheen };
            let m = mean_of(black, wo);
            let albedo = crate::sheen_ltc::lookup(wo.z, r).2 as f64;
            assert!((m - albedo).abs().max_element() < 0.01 * albedo + 1e-3, "sheen {r} at {deg}°: {m}, {albedo}");
        }
    }
}

fn rel_close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * a.abs().max(b.abs()) + 1e-30
}

fn random_upper(rng: &mut Pcg32) -> Vec3 {
    let w = sample_uniform_sphere(rng.next_vec2());
    Vec3::new(w.x, w.y, w.z.abs())
}

fn reflective_bsdfs() -> Vec<Bsdf> {
    let mut v = vec![Bsdf::Diffuse { albedo: Vec3::new(0.8, 0.5, 0.2) }];
    for alpha in [0.0, 0.01, 0.05, 0.3, 0.8, 1.0] {
        v.push(Bsdf::Conductor { f0: Vec3::new(0.95, 0.64, 0.54), alpha });
        for metallic in [0.0, 0.4, 1.0] {
            v.push(Bsdf::Principled {
                base: Vec3::new(0.8, 0.5, 0.2),
                metallic,
                alpha,
                eta: 1.5,
                layers: Layers::NONE,
            });
        }
    }
    v.push(Bsdf::Principled {
        base: Vec3::new(0.8, 0.5, 0.2),
        metallic: 0.3,
        alpha: 0.3,
        eta: 2.4,
        layers: Layers::NONE,
    });
    v.push(Bsdf::Principled { base: Vec3::ZERO, metallic: 0.0, alpha: 0.3, eta: 1.5, layers: Layers::NONE });
    v.push(Bsdf::Principled { base: Vec3::new(0.8, 0.5, 0.2), metallic: 0.3, alpha: 0.5, eta: 1.5, layers: LAYERED });
    v.push(Bsdf::Principled { base: Vec3::new(0.8, 0.5, 0.2), metallic: 0.3, alpha: 0.5, eta: 1.5, layers: SHEENED });
    v.push(tilted_coat());
    v.push(Bsdf::Principled {
        base: Vec3::new(0.3, 0.5, 0.9),
        metallic: 0.0,
        alpha: 0.05,
        eta: 1.5,
        layers: Layers { specular: 0.0, coat: 0.5, coat_alpha: 0.3, ..Layers::NONE },
    });
    v
}

#[test]
fn sample_matches_eval() {
    let mut rng = Pcg32::new(11, 2);
    for bsdf in reflective_bsdfs() {
        let mut wos: Vec<Vec3> = test_wos().iter().map(|x| x.1).collect();
        wos.push(dir(89.0, 1.0));
        for _ in 0..20 {
            wos.push(random_upper(&mut rng));
        }
        for wo in wos {
            for _ in 0..2_000 {
                let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) else {
                    continue;
                };
                assert!(!s.delta && s.wi.z > 0.0 && (s.wi.length() - 1.0).abs() < 1e-4);
                assert!(s.weight.is_finite() && s.pdf.is_finite() && s.pdf > 0.0);
                let (f, pdf) = bsdf.eval(wo, s.wi);
                assert!(rel_close(s.pdf, pdf, 1e-3), "{bsdf:?} {wo} {s:?}: eval pdf {pdf}");
                let w = f / pdf;
                for c in 0..3 {
                    assert!(rel_close(s.weight[c], w[c], 1e-3), "{bsdf:?} {wo} {s:?}: eval {f} / {pdf}");
                }
            }
        }
    }
}

/// Samples of `bsdf` seen from `wo` with `bump`: each matches the
/// evaluation at its direction, and none brings light from below the
/// smooth surface; `check(sample, f cos)` for the rest.
fn bumped_samples(bsdf: Bsdf, wo: Vec3, bump: Bump, rng: &mut Pcg32, mut check: impl FnMut(&BsdfSample, Vec3)) {
    let seen = bsdf.at(wo, Some(bump));
    for _ in 0..200 {
        let Some(s) = seen.sample(rng.next_vec2(), rng.next_f32()) else {
            continue;
        };
        let (f, pdf) = seen.eval(s.wi);
        assert!(rel_close(s.pdf, pdf, 1e-3) && f.min_element() >= 0.0, "{bsdf:?} {s:?}");
        for c in 0..3 {
            assert!(rel_close(s.weight[c], f[c] / pdf, 1e-3), "{bsdf:?} {wo} {s:?}: {f} / {pdf}");
        }
        assert!(bump.smooth.dot(s.wi) >= 0.0, "light from below the smooth surface");
        check(&s, f);
    }
}

/// With the bump correction, sampling still matches evaluation, light
/// from the other side of the smooth surface is none, and the diffuse
/// shadowing lies in [0, 1] and is 1 for an unbent normal.
#[test]
fn bumped_sampling_matches_bumped_evaluation() {
    let mut rng = Pcg32::new(21, 6);
    for bsdf in reflective_bsdfs() {
        for _ in 0..40 {
            let mut smooth = random_upper(&mut rng);
            smooth.z = smooth.z.max(0.3);
            let bump = Bump::new(smooth.normalize());
            let wo = random_upper(&mut rng);
            bumped_samples(bsdf, wo, bump, &mut rng, |s, f| {
                let (plain, _) = bsdf.eval(wo, s.wi);
                assert!((f - plain).max_element() <= 1e-6 * plain.max_element().max(1.0), "{f} above {plain}");
            });
        }
    }
    // A diffuse normal of its own: the same, and the diffuse lobe is
    // Lambert's about that normal times the shadowing of its bend.
    for bsdf in reflective_bsdfs() {
        for _ in 0..40 {
            let mut smooth = random_upper(&mut rng);
            smooth.z = smooth.z.max(0.3);
            let smooth = smooth.normalize();
            let diffuse = (smooth + 0.5 * random_upper(&mut rng)).normalize();
            let wo = random_upper(&mut rng);
            bumped_samples(bsdf, wo, Bump { smooth, diffuse }, &mut rng, |s, f| {
                if let Bsdf::Diffuse { albedo } = bsdf {
                    let (cos_si, cos_sn) = (smooth.dot(s.wi), smooth.dot(diffuse));
                    let a2 = (0.125 * (1.0 / (cos_sn * cos_sn) - 1.0)).clamp(0.0, 1.0);
                    let g = 1.0 / (1.0 + 0.5 * ((1.0 + a2 * (1.0 / (cos_si * cos_si) - 1.0)).sqrt() - 1.0));
                    let lambert = albedo * (diffuse.dot(s.wi) / PI * g);
                    assert!((f - lambert).abs().max_element() <= 1e-5, "{f} against {lambert}");
                }
            });
        }
    }
    let flat = Bump::new(Vec3::Z);
    for _ in 0..1000 {
        let (wo, wi) = (random_upper(&mut rng), random_upper(&mut rng));
        let b = Bsdf::Diffuse { albedo: Vec3::ONE };
        assert_eq!(b.at(wo, Some(flat)).eval(wi), b.eval(wo, wi));
    }
}

#[test]
fn conductor_matches_textbook_formula() {
    // f = D F G2 / (4 cos θo cos θi), Λ(w) = (-1 + sqrt(1 + α² tan² θ)) / 2,
    // G2 = 1 / (1 + Λo + Λi), pdf = G1(wo) D (wo·h) / cos θo / (4 wo·h), in f64.
    let mut rng = Pcg32::new(17, 8);
    let f0 = Vec3::new(0.95, 0.64, 0.54);
    for alpha in [0.01f32, 0.05, 0.3, 0.8, 1.0] {
        let bsdf = Bsdf::Conductor { f0, alpha };
        let a2 = (alpha as f64).powi(2);
        for _ in 0..5_000 {
            let (wo, wi) = (random_upper(&mut rng), random_upper(&mut rng));
            if wo.z < 1e-3 || wi.z < 1e-3 {
                continue;
            }
            let (o, i) = (wo.as_dvec3(), wi.as_dvec3());
            let h = (o + i).normalize();
            let tan2_h = (1.0 - h.z * h.z) / (h.z * h.z);
            let d = 1.0 / (std::f64::consts::PI * a2 * h.z.powi(4) * (1.0 + tan2_h / a2).powi(2));
            let lambda = |w: glam::DVec3| {
                let tan2 = (1.0 - w.z * w.z) / (w.z * w.z);
                0.5 * (-1.0 + (1.0 + a2 * tan2).sqrt())
            };
            let g2 = 1.0 / (1.0 + lambda(o) + lambda(i));
            let g1 = 1.0 / (1.0 + lambda(o));
            let schlick = (1.0 - o.dot(h)).powi(5);
            let pdf = g1 * d / (4.0 * o.z);
            let (fcos, p) = bsdf.eval(wo, wi);
            assert!(rel_close(p, pdf as f32, 1e-4), "{alpha} {wo} {wi}: {p} {pdf}");
            for c in 0..3 {
                let fr = f0[c] as f64 + (1.0 - f0[c] as f64) * schlick;
                let expect = d * fr * g2 / (4.0 * o.z * i.z) * i.z;
                assert!(rel_close(fcos[c], expect as f32, 1e-4), "{alpha} {wo} {wi}");
            }
        }
    }
}

#[test]
fn white_furnace() {
    const N: usize = 100_000;
    let mut rng = Pcg32::new(12, 3);
    for alpha in [0.05, 0.3, 0.8] {
        let bsdf = Bsdf::Conductor { f0: Vec3::ONE, alpha };
        for deg in [0.0, 30.0, 45.0, 60.0, 80.0] {
            let wo = dir(deg, 0.7);
            let (mut sum, mut sum2, mut max) = (0.0f64, 0.0f64, 0.0f32);
            for _ in 0..N {
                if let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) {
                    let w = s.weight.x;
                    assert!(s.weight.y == w && s.weight.z == w);
                    sum += w as f64;
                    sum2 += (w * w) as f64;
                    max = max.max(w);
                }
            }
            let mean = sum / N as f64;
            let sigma = ((sum2 / N as f64 - mean * mean).max(0.0) / N as f64).sqrt();
            println!("furnace conductor alpha {alpha} wo {deg}°: mean weight {mean:.5} ± {sigma:.5}");
            // G2/G1 <= 1 for every sample, so the bound is exact up to rounding.
            assert!(max <= 1.0 + 1e-5, "alpha {alpha} wo {deg}: max weight {max}");
            assert!(mean <= 1.0 + 4.0 * sigma + 1e-6);
            if alpha == 0.05 {
                assert!(mean >= 0.95, "alpha {alpha} wo {deg}: {mean}");
            }
        }
    }
    // The principled surface over a white base keeps its energy at
    // every roughness and angle: the base gets what the dielectric
    // layer does not reflect, the metal its multiple-scattering lobe,
    // both from 32 x 32 tables (within 0.6% of 1).
    for (metallic, alpha) in
        [(0.0, 0.05), (0.0, 0.3), (0.0, 0.8), (0.5, 0.3), (1.0, 0.05), (1.0, 0.3), (1.0, 0.8), (1.0, 1.0)]
    {
        let bsdf = Bsdf::Principled { base: Vec3::ONE, metallic, alpha, eta: 1.5, layers: Layers::NONE };
        for deg in [0.0, 30.0, 60.0, 80.0] {
            let wo = dir(deg, 0.7);
            let (mut sum, mut sum2) = (0.0f64, 0.0f64);
            for _ in 0..N {
                if let Some(s) = bsdf.sample(wo, rng.next_vec2(), rng.next_f32()) {
                    let w = s.weight.x as f64;
                    sum += w;
                    sum2 += w * w;
                }
            }
            let mean = sum / N as f64;
            let sigma = ((sum2 / N as f64 - mean * mean).max(0.0) / N as f64).sqrt();
            println!("furnace principled metallic {metallic} alpha {alpha} wo {deg}°: {mean:.5} ± {sigma:.5}");
            assert!((mean - 1.0).abs() <= 4.0 * sigma + 6e-3, "metallic {metallic} alpha {alpha} wo {deg}: {mean}");
        }
    }
    let white = Bsdf::Diffuse { albedo: Vec3::ONE };
    for _ in 0..N {
        let wo = random_upper(&mut rng);
        if let Some(s) = white.sample(wo, rng.next_vec2(), rng.next_f32()) {
            assert_eq!(s.weight, Vec3::ONE);
        }
    }
}

/// Reciprocity of the diffuse and the conductor. The principled surface
/// weighs its base and its multiple scattering by the viewer's direction,
/// as Cycles' Principled BSDF does, and is not reciprocal.
#[test]
fn reciprocity() {
    let mut rng = Pcg32::new(13, 4);
    for bsdf in reflective_bsdfs().into_iter().filter(|b| !matches!(b, Bsdf::Principled { .. })) {
        for _ in 0..20_000 {
            let (wo, wi) = (random_upper(&mut rng), random_upper(&mut rng));
            if wo.z <= 1e-4 || wi.z <= 1e-4 {
                continue;
            }
            let a = bsdf.eval(wo, wi).0 / wi.z;
            let b = bsdf.eval(wi, wo).0 / wo.z;
            assert!(a.is_finite() && a.min_element() >= 0.0);
            for c in 0..3 {
                assert!(rel_close(a[c], b[c], 1e-5), "{bsdf:?} {wo} {wi}: {a} {b}");
            }
        }
    }
}

#[test]
fn support_and_degenerate_inputs() {
    let mut rng = Pcg32::new(14, 5);
    let mut bsdfs = reflective_bsdfs();
    for eta in [1.5, 1e-30, 0.7, 1e30] {
        bsdfs.push(Bsdf::Dielectric { eta, tint: Vec3::ONE, specular: Vec3::ONE });
        bsdfs.push(Bsdf::Dielectric { eta, tint: Vec3::ONE, specular: Vec3::new(0.5, 0.0, 4.0) });
    }
    for alpha in [f32::NAN, -1.0, 1e30] {
        bsdfs.push(Bsdf::Conductor { f0: Vec3::splat(0.5), alpha });
    }
    let edge_u = [0.0, 0.5, ONE_MINUS_EPSILON, 1.0];
    for bsdf in bsdfs {
        // Lower hemisphere and grazing: no reflection for one-sided lobes.
        for _ in 0..1000 {
            let w = random_upper(&mut rng);
            let below = Vec3::new(w.x, w.y, -w.z);
            if !bsdf.is_delta() {
                assert_eq!(bsdf.eval(below, w), (Vec3::ZERO, 0.0));
                assert_eq!(bsdf.eval(w, below), (Vec3::ZERO, 0.0));
                assert!(bsdf.sample(below, rng.next_vec2(), 0.5).is_none());
            }
        }
        let flat = Vec3::new(0.6, 0.8, 0.0);
        assert!(bsdf.sample(flat, Vec2::splat(0.3), 0.3).is_none(), "{bsdf:?}");
        assert!(bsdf.sample(Vec3::NAN, Vec2::splat(0.3), 0.3).is_none(), "{bsdf:?}");
        for wo in [Vec3::Z, dir(89.99, 0.0), Vec3::new(1.0, 0.0, 1e-7).normalize(), Vec3::new(0.0, 1.0, 1e-30)] {
            for &ux in &edge_u {
                for &uy in &edge_u {
                    for ul in [0.0, ONE_MINUS_EPSILON, 1.0, f32::NAN] {
                        let (f, pdf) = bsdf.eval(wo, dir(30.0, ux * 6.0));
                        assert!(f.is_finite() && pdf.is_finite());
                        if let Some(s) = bsdf.sample(wo, Vec2::new(ux, uy), ul) {
                            assert!(s.wi.is_finite() && s.weight.is_finite(), "{bsdf:?} {s:?}");
                            assert!(s.pdf.is_finite() && s.pdf > 0.0, "{bsdf:?} {s:?}");
                        }
                    }
                }
            }
        }
    }
    assert!(ggx_d(Vec3::NEG_Z, 0.3) == 0.0 && ggx_d(Vec3::Z, 0.0).is_finite());
    // Out-of-range roughness behaves as the clamped value.
    let (wo, wi) = (dir(30.0, 0.1), dir(31.0, 0.1 + PI));
    let eval = |alpha| Bsdf::Conductor { f0: Vec3::ONE, alpha }.eval(wo, wi);
    assert_eq!(eval(0.0), eval(MIN_ALPHA));
    assert_eq!(eval(f32::NAN), eval(MIN_ALPHA));
    assert_eq!(eval(7.0), eval(MAX_ALPHA));
    assert_eq!(smith_g1(Vec3::Z, 0.5), 1.0);
    assert_eq!(smith_g1(Vec3::X, 0.5), 0.0);
}

#[test]
fn ggx_d_normalised() {
    // ∫ D(h) cos θh dω = 1 and ∫ D_wo(h) dω = ∫ G1 max(0, wo·h) D / wo.z dω = 1.
    for alpha in [0.05f32, 0.3, 0.8] {
        let wo = dir(60.0, 0.4);
        let f = |theta: f64, phi: f64| {
            let (st, ct) = theta.sin_cos();
            let h = Vec3::new((st * phi.cos()) as f32, (st * phi.sin()) as f32, ct as f32);
            let d = ggx_d(h, alpha) as f64;
            let vis = smith_g1(wo, alpha) as f64 * wo.dot(h).max(0.0) as f64 / wo.z as f64;
            (d * ct * st, d * vis * st)
        };
        let tau = 2.0 * std::f64::consts::PI;
        let r = [0.0, std::f64::consts::FRAC_PI_2, 0.0, tau];
        let proj = adapt(&|t, p| f(t, p).0, r, gl2(&|t, p| f(t, p).0, r[0], r[1], r[2], r[3]), 12);
        let vis = adapt(&|t, p| f(t, p).1, r, gl2(&|t, p| f(t, p).1, r[0], r[1], r[2], r[3]), 12);
        assert!((proj - 1.0).abs() < 1e-3, "alpha {alpha}: ∫D cos = {proj}");
        assert!((vis - 1.0).abs() < 1e-3, "alpha {alpha}: ∫D_wo = {vis}");
    }
}

#[test]
fn dielectric_fresnel() {
    assert!((fresnel_dielectric(1.0, 1.5) - 0.04).abs() < 1e-6);
    assert!((fresnel_dielectric(-1.0, 1.5) - 0.04).abs() < 1e-6);
    assert_eq!(fresnel_dielectric(0.0, 1.5), 1.0);
    assert_eq!(fresnel_dielectric(0.7, 1.0), 0.0);
    // Against an f64 reference (outside incidence is well conditioned).
    let reference = |cos_i: f64, eta: f64| {
        let cos_t = (1.0 - (1.0 - cos_i * cos_i) / (eta * eta)).sqrt();
        let rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
        let rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
        0.5 * (rs * rs + rp * rp)
    };
    let mut rng = Pcg32::new(15, 6);
    for _ in 0..10_000 {
        let cos_i = rng.next_f32();
        for eta in [1.1f32, 1.5, 2.4] {
            let a = fresnel_dielectric(cos_i, eta);
            assert!((a as f64 - reference(cos_i as f64, eta as f64)).abs() < 1e-6, "{cos_i}");
            assert!((0.0..=1.0).contains(&a));
        }
        // Same reflectance on both sides of the interface for corresponding
        // angles. Inside incidence near the critical angle is ill-conditioned
        // (d cos_out / d cos_in = eta² cos_in / cos_out), hence cos_i >= 0.05.
        if cos_i >= 0.05 {
            let c = cos_i as f64;
            let cos_t = (1.0 - (1.0 - c * c) / 2.25).sqrt() as f32;
            let (a, b) = (fresnel_dielectric(cos_i, 1.5), fresnel_dielectric(-cos_t, 1.5));
            assert!((a - b).abs() < 1e-5, "{cos_i}: {a} {b}");
        }
    }
    // Total internal reflection beyond the critical angle asin(1/1.5) ≈ 41.8°.
    assert_eq!(fresnel_dielectric(-(42.0f32.to_radians().cos()), 1.5), 1.0);
    assert!(fresnel_dielectric(-(41.0f32.to_radians().cos()), 1.5) < 1.0);
}

#[test]
fn dielectric_sampling() {
    const N: usize = 100_000;
    let eta = 1.5;
    let tint = Vec3::new(0.9, 0.7, 0.5);
    let glass = Bsdf::Dielectric { eta, tint, specular: Vec3::ONE };
    assert!(glass.is_delta());
    assert!(!reflective_bsdfs().iter().any(|b| b.is_delta()));
    let mut rng = Pcg32::new(16, 7);
    // (angle from the normal of wo's side, wo outside?)
    for (deg, outside) in [(0.0, true), (60.0, true), (85.0, true), (20.0, false), (40.0, false)] {
        let mut wo = dir(deg, 1.1);
        if !outside {
            wo.z = -wo.z;
        }
        let f = fresnel_dielectric(wo.z, eta) as f64;
        let mut reflected = 0usize;
        for _ in 0..N {
            let s = glass.sample(wo, rng.next_vec2(), rng.next_f32()).expect("glass sample");
            assert!(s.delta && s.pdf > 0.0 && s.weight.is_finite());
            assert!((s.wi.length() - 1.0).abs() < 1e-5);
            if s.wi.z * wo.z > 0.0 {
                reflected += 1;
                assert_eq!(s.wi, Vec3::new(-wo.x, -wo.y, wo.z));
                assert_eq!(s.weight, Vec3::ONE);
                assert!((s.pdf as f64 - f).abs() < 1e-6);
            } else {
                // Snell: eta_i sin θi = eta_t sin θt, opposite side, opposite azimuth.
                let (eta_i, eta_t) = if outside { (1.0, eta) } else { (eta, 1.0) };
                let sin_i = (1.0 - wo.z * wo.z).max(0.0).sqrt();
                let sin_t = (1.0 - s.wi.z * s.wi.z).max(0.0).sqrt();
                assert!((eta_i * sin_i - eta_t * sin_t).abs() < 1e-5, "{wo} {s:?}");
                assert!(s.wi.z * wo.z < 0.0);
                assert!(s.wi.x * wo.x <= 0.0 && s.wi.y * wo.y <= 0.0);
                let etap: f32 = eta_t / eta_i;
                assert!((s.weight - tint / (etap * etap)).abs().max_element() < 1e-6);
                assert!((s.pdf as f64 - (1.0 - f)).abs() < 1e-6);
            }
            // Delta lobes are never "hit" by evaluation, not even at the sampled direction.
            assert_eq!(glass.eval(wo, s.wi), (Vec3::ZERO, 0.0));
            assert_eq!(glass.eval(s.wi, wo), (Vec3::ZERO, 0.0));
        }
        let sigma = (f * (1.0 - f) / N as f64).sqrt();
        let freq = reflected as f64 / N as f64;
        println!("dielectric wo {deg}° outside {outside}: F = {f:.5}, reflected {freq:.5} ± {sigma:.5}");
        assert!((freq - f).abs() <= 4.0 * sigma + 1e-9, "{deg} {outside}: {freq} vs {f}");
    }
    // Total internal reflection from inside at grazing angles always reflects.
    for deg in [42.0, 50.0, 70.0, 85.0, 89.9] {
        let mut wo = dir(deg, 0.2);
        wo.z = -wo.z;
        for ul in [0.0, 0.5, 0.999, ONE_MINUS_EPSILON, 1.0] {
            let s = glass.sample(wo, Vec2::ZERO, ul).expect("TIR sample");
            assert_eq!(s.wi, Vec3::new(-wo.x, -wo.y, wo.z));
            assert_eq!((s.weight, s.pdf, s.delta), (Vec3::ONE, 1.0, true));
        }
    }
    // eta = 1 passes straight through.
    let air = Bsdf::Dielectric { eta: 1.0, tint: Vec3::ONE, specular: Vec3::ONE };
    let wo = dir(30.0, 0.5);
    let s = air.sample(wo, Vec2::ZERO, 0.0).unwrap();
    assert!((s.wi + wo).length() < 1e-6 && s.weight == Vec3::ONE && s.pdf == 1.0);
    // Invalid eta gives no sample.
    for eta in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        assert!(Bsdf::Dielectric { eta, tint: Vec3::ONE, specular: Vec3::ONE }.sample(wo, Vec2::ZERO, 0.5).is_none());
    }
}

/// Smooth glass tinted by a specular tint, as Cycles' Principled glass: at
/// normal incidence it reflects F0 x tint (capped at 1) per channel and
/// transmits the rest, at grazing angles nearly everything reflects white;
/// the expected weights (radiance compression undone) are those fractions
/// within four standard errors, and a white tint keeps the exact Fresnel's
/// weights to the bit.
#[test]
fn tinted_dielectric_reflects_f0_times_the_tint() {
    const N: usize = 200_000;
    let (eta, specular) = (1.5f32, Vec3::new(0.0, 0.5, 30.0));
    let glass = Bsdf::Dielectric { eta, tint: Vec3::ONE, specular };
    let f0 = 0.04f64;
    let mut rng = Pcg32::new(17, 9);
    for (deg, outside) in [(0.0f32, true), (60.0, true), (88.0, true), (20.0, false)] {
        let wo = if outside { dir(deg, 0.7) } else { -dir(deg, 0.7) };
        // The tinted reflectance per channel, from the exact Fresnel.
        let f = fresnel_dielectric(wo.z, eta) as f64;
        let w = ((f - f0) / (1.0 - f0)).clamp(0.0, 1.0);
        let want = specular.to_array().map(|s| {
            let t = (f0 * s as f64).min(1.0);
            t + (1.0 - t) * w
        });
        let (mut reflected, mut transmitted) = ([0.0f64; 3], [0.0f64; 3]);
        let mut squares = [0.0f64; 3];
        for _ in 0..N {
            let s = glass.sample(wo, Vec2::ZERO, rng.next_f32()).expect("glass sample");
            let etap = if s.wi.z * wo.z > 0.0 {
                1.0
            } else if outside {
                eta as f64
            } else {
                1.0 / eta as f64
            };
            for c in 0..3 {
                let x = s.weight[c] as f64 * etap * etap;
                squares[c] += x * x;
                if s.wi.z * wo.z > 0.0 {
                    reflected[c] += x;
                } else {
                    transmitted[c] += x;
                }
            }
        }
        for c in 0..3 {
            let (r, t) = (reflected[c] / N as f64, transmitted[c] / N as f64);
            let sigma = (squares[c] / N as f64 / N as f64).sqrt();
            assert!((r - want[c]).abs() <= 4.0 * sigma + 1e-6, "{deg}° channel {c}: reflected {r}, want {}", want[c]);
            assert!((r + t - 1.0).abs() <= 4.0 * sigma + 1e-6, "{deg}° channel {c}: {r} + {t}");
        }
    }
    // Straight on: the red channel, tinted black, reflects nothing, the
    // blue one everything (F0 x 30 is capped at 1).
    let s = glass.sample(Vec3::Z, Vec2::ZERO, 0.0).unwrap();
    assert!(s.wi.z > 0.0 && s.weight.x == 0.0 && s.weight.z > 0.0, "{s:?}");
    let white = Bsdf::Dielectric { eta, tint: Vec3::new(0.9, 0.7, 0.5), specular: Vec3::ONE };
    for ul in [0.01, 0.5, 0.99] {
        let s = white.sample(dir(50.0, 0.1), Vec2::ZERO, ul).unwrap();
        let f = fresnel_dielectric(dir(50.0, 0.1).z, eta);
        if s.wi.z > 0.0 {
            assert_eq!((s.weight, s.pdf), (Vec3::ONE, f));
        } else {
            assert_eq!((s.weight, s.pdf), (Vec3::new(0.9, 0.7, 0.5) * ((1.0 / eta) * (1.0 / eta)), 1.0 - f));
        }
    }
}
