//! The kernel against analytic answers: scenes whose radiance is known.

mod common;
use common::*;
use glam::Vec3;
use phitrace::build::{KernelSettings, Sampler};
use phitrace::builtin;

/// White furnace: a diffuse sphere of albedo 1 under a uniform sky of
/// radiance 1 is invisible, every pixel's expectation is exactly 1. The
/// image mean must lie within 5 standard errors (plus 1e-3 for the fixed-point
/// rounding, far smaller) of 1, and no pixel may be far off.
#[test]
fn white_furnace_renders_one() {
    let film = render_scene(&builtin::furnace(), &settings(32, 32, 8), &options("cpu:2", 16, 16));
    for c in 0..3 {
        let (mean, err) = mean_and_error(&film, c);
        eprintln!("furnace channel {c}: {mean} +- {err}");
        assert!((mean - 1.0).abs() < 5.0 * err + 1e-3, "channel {c}: mean {mean} +- {err}");
    }
    let worst = film.to_rgba().iter().map(|p| (p[1] - 1.0).abs()).fold(0.0f32, f32::max);
    assert!(worst < 0.5, "a pixel is {worst} away from 1");
}

/// A Lambertian plane of albedo 0.5 under a constant sky of radiance 1 has
/// radiance albedo * E / pi = 0.5, whatever the bounce count >= 1.
#[test]
fn lambertian_plane_matches_analytic_radiance() {
    for bounces in [1, 4] {
        let film = render_scene(&builtin::plane(), &settings(24, 24, bounces), &options("omp:2", 16, 24));
        let (mean, err) = mean_and_error(&film, 0);
        eprintln!("plane {bounces}: {mean} +- {err}");
        assert!((mean - 0.5).abs() < 5.0 * err + 1e-3, "{bounces} bounces: mean {mean} +- {err}");
    }
}

/// A constant sky is sampled from a surface cosine-weighted about its
/// normal: on the unoccluded Lambertian plane the light sample and the BSDF
/// sample then have one density, each carries half of `albedo * E / pi`,
/// and every sample of every pixel is 0.5 up to rounding (one sample a
/// pixel, with the camera and rays of the plane test). The paper's sampler
/// samples the whole sphere uniformly: its pixels scatter.
#[test]
fn a_constant_sky_is_sampled_with_the_cosine() {
    use phitrace::build::{KernelSettings, Sampler};
    let worst = |sampler| {
        let s = KernelSettings { sampler, ..settings(24, 24, 4) };
        let film = render_scene(&builtin::plane(), &s, &options("cpu:1", 1, 24));
        film.to_rgba().iter().map(|p| (p[0] - 0.5).abs()).fold(0.0f32, f32::max)
    };
    let (cosine, uniform) = (worst(Sampler::SobolOwen), worst(Sampler::SobolCp));
    eprintln!("largest pixel error at 1 spp: cosine {cosine}, uniform {uniform}");
    assert!(cosine < 1e-4, "a pixel of the cosine-sampled plane is {cosine} from 0.5");
    assert!(uniform > 0.05, "the uniformly sampled plane is exact too ({uniform}): the test sees nothing");
}

/// On a surface that is not all but diffuse, a constant sky's light sample
/// comes from the BSDF, and the sky that a BSDF ray meets is weighed with
/// the BSDF's density: the principled plane under a constant sky (a rough
/// metal, a clear-coated red, and a grey dielectric whose glossy share
/// grows towards the horizon, so that its pixels take both kinds of light
/// sample) renders the mean of the paper's sampler, which samples the whole
/// sphere uniformly, within five standard errors. A weight that missed the
/// BSDF's density (the cosine's instead) would be off by far more.
#[test]
fn a_constant_sky_drawn_from_the_bsdf_is_unbiased() {
    use phitrace::scene::MaterialKind;
    let surfaces = [
        ("rough metal", 1.0, 0.3, 0.0, Vec3::new(0.9, 0.6, 0.5)),
        ("coated", 0.0, 0.6, 1.0, Vec3::new(0.7, 0.1, 0.05)),
        ("grey dielectric", 0.0, 0.5, 0.0, Vec3::splat(0.5)),
    ];
    for (name, metallic, roughness, coat, base_color) in surfaces {
        let mut scene = builtin::plane();
        let m = &mut scene.materials[0];
        (m.kind, m.metallic, m.roughness, m.base_color, m.ior) =
            (MaterialKind::Principled, metallic, roughness, base_color, 1.5);
        (m.coat, m.coat_roughness) = (coat, 0.05);
        let mean = |sampler| {
            let s = KernelSettings { sampler, ..settings(32, 32, 1) };
            let film = render_scene(&scene, &s, &options("cpu:2", 64, 32));
            mean_and_error(&film, 0)
        };
        let ((owen, e1), (cp, e2)) = (mean(Sampler::SobolOwen), mean(Sampler::SobolCp));
        let bound = 5.0 * (e1 * e1 + e2 * e2).sqrt() + 1e-3;
        eprintln!("{name}: the default {owen} +- {e1}, the paper's sampler {cp} +- {e2}");
        assert!((owen - cp).abs() < bound, "{name}: {owen} against {cp} (bound {bound})");
    }
}

/// The light sample of a constant sky from a surface of axis `n` follows
/// the cosine about `n` (chi-square over bins of equal cosine-weighted
/// solid angle), and its density is what a ray that meets the sky from
/// there is weighed with (`env_pdf` with the same axis), to the bit.
#[test]
fn constant_sky_light_samples_follow_the_cosine() {
    use glam::{Vec2, Vec3A};
    use phitrace_shared::kernel::light::{env_axis, env_pdf, sample_light};
    let scene = builtin::plane();
    let (kd, _) = phitrace::build::build(&scene, &settings(8, 8, 1)).unwrap();
    let arena = phitrace_shared::encode(&kd.view());
    let kg = phitrace_shared::decode(arena.as_bytes()).unwrap();
    let mut rng = phitrace_shared::sampling::XorShift64(0x2545_f491_4f6c_dd1d);
    let mut uniform = || rng.next_f32();
    for n in [Vec3A::Z, Vec3A::new(0.6, 0.0, 0.8), Vec3A::new(-0.48, -0.6, -0.64)] {
        let axis = env_axis(&kg, n, false);
        assert_eq!(axis, n);
        assert_eq!(env_axis(&kg, n, true), Vec3A::ZERO, "a surface that transmits samples the sphere");
        // Bins: 8 of cos^2 (equal cosine-weighted mass) times 8 of azimuth.
        let (t, b) = (n.any_orthonormal_vector(), n.cross(n.any_orthonormal_vector()));
        let mut counts = [0u32; 64];
        let draws = 64_000;
        for _ in 0..draws {
            let (u_pick, u) = (uniform(), Vec2::new(uniform(), uniform()));
            let ls = sample_light(&kg, Vec3A::ZERO, axis, u_pick, u).expect("a sky sample");
            let cos = ls.wi.dot(n);
            assert!(cos >= 0.0, "sample {} below the surface", ls.wi);
            assert_eq!(ls.pdf.to_bits(), env_pdf(&kg, ls.wi, axis).to_bits(), "density of {}", ls.wi);
            assert!((ls.pdf - cos / std::f32::consts::PI).abs() < 1e-5, "{} against {}", ls.pdf, cos);
            let phi = ls.wi.dot(b).atan2(ls.wi.dot(t)) / std::f32::consts::TAU + 0.5;
            let (i, j) = (((cos * cos * 8.0) as usize).min(7), ((phi * 8.0) as usize).min(7));
            counts[i * 8 + j] += 1;
        }
        let expected = draws as f64 / 64.0;
        let chi2: f64 = counts.iter().map(|&c| (c as f64 - expected).powi(2) / expected).sum();
        // 63 degrees of freedom: the 0.999 quantile is about 103.4.
        assert!(chi2 < 103.4, "axis {n}: chi-square {chi2} over 64 bins");
    }
}

/// Emission seen directly is exact: with no bounces the Cornell light is
/// (17, 12, 4) to the last bit where a pixel lies wholly on it, a fraction of
/// that on its edges, and black elsewhere.
#[test]
fn directly_seen_emission_is_exact() {
    let film = render_scene(&builtin::cornell(), &settings(64, 64, 0), &options("cpu:1", 4, 64));
    let mut full = 0;
    for p in film.to_rgba() {
        let c = p[0] / 17.0;
        assert!((0.0..=1.0).contains(&c), "{p:?}");
        assert!(
            (p[1] - 12.0 * c).abs() < 1e-5 && (p[2] - 4.0 * c).abs() < 1e-5,
            "{p:?} is not a multiple of the light"
        );
        if p[..3] == [17.0, 12.0, 4.0] {
            full += 1;
        }
    }
    // The light covers about 130 x 105 mm at 8 m: roughly 10 x 6 pixels here.
    assert!(full >= 20, "only {full} pixels see the light fully");
}

/// The Cornell box at a few samples: plausible energy, no NaN, the red and
/// green walls on the correct sides.
#[test]
fn cornell_box_has_red_left_and_green_right() {
    let film = render_scene(&builtin::cornell(), &settings(32, 32, 4), &options("omp:2", 16, 32));
    let px = film.to_rgba();
    assert!(px.iter().all(|p| p.iter().all(|c| c.is_finite() && *c >= 0.0)));
    let avg = |x0: usize, x1: usize| {
        let mut s = [0.0f32; 3];
        for y in 8..24 {
            for x in x0..x1 {
                for c in 0..3 {
                    s[c] += px[y * 32 + x][c];
                }
            }
        }
        s
    };
    let (left, right) = (avg(0, 3), avg(29, 32));
    assert!(left[0] > 2.0 * left[1], "left wall should be red: {left:?}");
    assert!(right[1] > 2.0 * right[0], "right wall should be green: {right:?}");
}

/// Importance sampling of an environment map is unbiased: a Lambertian plane
/// under a map with a bright sun and a graded sky renders albedo * E / pi,
/// with E the irradiance from the kernel's own map lookup integrated by
/// quadrature (independent of the sampling tables). Also with the map
/// rotated, and with both tables: the default sampler's, which sends light
/// samples to the sun and leaves the sky to BSDF sampling, and the paper
/// sampler's, which sends many to the sun's dim neighbours.
#[test]
fn environment_map_lighting_matches_quadrature() {
    use glam::{Vec3, Vec3A};
    use phitrace::scene::{Environment, Texture, TextureData};
    use std::f32::consts::PI;
    let (w, h) = (64u32, 32u32);
    let mut texels = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let up = 1.0 - (y as f32 + 0.5) / h as f32;
            let sun = (x == 40 || x == 41) && (y == 8 || y == 9);
            let v = if sun { 200.0 } else { 0.2 + up };
            texels.push([v, 0.8 * v, 0.6 * v, 1.0]);
        }
    }
    use phitrace::build::Sampler;
    let mut errors = Vec::new();
    for (rotation_deg, sampler) in [(0.0f32, Sampler::SobolOwen), (70.0, Sampler::SobolOwen), (0.0, Sampler::SobolCp)] {
        let mut scene = builtin::plane();
        scene.textures.push(Texture {
            name: "sky".into(),
            width: w,
            height: h,
            data: TextureData::RgbaF32(texels.clone()),
        });
        scene.environment = Environment::Map { texture: 0, strength: 1.5, rotation_deg };
        let s = phitrace::build::KernelSettings { sampler, ..settings(24, 24, 1) };
        let (kd, _) = phitrace::build::build(&scene, &s).unwrap();
        let arena = phitrace_shared::encode(&kd.view());
        let kg = phitrace_shared::decode(arena.as_bytes()).unwrap();
        // Irradiance on the upward plane, by midpoint quadrature over the sphere.
        // Also: the share of light samples that go where the map is brighter
        // than 10 (the sun and its bilinear spill; the sky is at most 1.8).
        let (nu, nv) = (1024, 512);
        let (mut e, mut sun_share) = (Vec3::ZERO, 0.0f32);
        for j in 0..nv {
            let theta = PI * (j as f32 + 0.5) / nv as f32;
            for i in 0..nu {
                let phi = 2.0 * PI * (i as f32 + 0.5) / nu as f32;
                let d = Vec3A::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin());
                let l = phitrace_shared::kernel::light::env_radiance(&kg, d);
                // What a ray that meets the sky reads at once: the same bits.
                let pdf = phitrace_shared::kernel::light::env_pdf(&kg, d, Vec3A::ZERO);
                let both = phitrace_shared::kernel::light::env_radiance_and_pdf(&kg, d, Vec3A::ZERO, true);
                assert!(both.0 == l && both.1.to_bits() == pdf.to_bits(), "{d}: {both:?}, {l} and {pdf}");
                assert_eq!(phitrace_shared::kernel::light::env_radiance_and_pdf(&kg, d, Vec3A::ZERO, false), (l, 0.0));
                let solid_angle = theta.sin() * (PI / nv as f32) * (2.0 * PI / nu as f32);
                if j < nv / 2 {
                    e += l * theta.cos() * solid_angle;
                }
                if l.x > 10.0 {
                    sun_share += phitrace_shared::kernel::light::env_pdf(&kg, d, Vec3A::ZERO) * solid_angle;
                }
            }
        }
        eprintln!("{sampler:?}: {sun_share} of the light samples go to the sun");
        if sampler == Sampler::SobolOwen {
            assert!(sun_share > 0.95, "{sun_share}");
        } else {
            assert!(sun_share < 0.5, "{sun_share}");
        }
        let expected = 0.5 * e / PI;
        let film = render_scene(&scene, &s, &options("cpu:2", 64, 24));
        errors.push(mean_and_error(&film, 0).1);
        for c in 0..3 {
            let (mean, err) = mean_and_error(&film, c);
            eprintln!("{sampler:?}, rotation {rotation_deg}: channel {c}: {mean} +- {err}, expected {}", expected[c]);
            assert!((mean - expected[c] as f64).abs() < 5.0 * err + 2e-3 * expected[c] as f64, "channel {c}");
        }
    }
    // The default table's error is well below the paper's (about 2.5x here).
    assert!(errors[0] < 0.6 * errors[2], "{errors:?}");
}

/// A clear glass sphere under a uniform white sky is invisible too: smooth
/// refraction and reflection lose no energy, so every pixel's expectation is
/// 1 (up to paths longer than the bounce limit, which 64 bounces make
/// negligible here).
///
/// And almost every sample is 1: inside the glass a path's throughput is
/// `1 / 1.5^2` (refraction compresses radiance), which Russian roulette
/// takes out again, so no path is ended there. Only paths that a refraction
/// at the silhouette sends to the wrong side of a triangle are lost: at
/// most 1 in 50 pixels is off 1 by more than the film's rounding. The
/// paper's sampler keeps the roulette of before (throughput alone), which
/// ends paths inside the glass after the third bounce: there more than
/// twice as many pixels are off (the renders are deterministic).
#[test]
fn glass_furnace_renders_one() {
    let mut scene = builtin::furnace();
    scene.materials[0].kind = phitrace::scene::MaterialKind::Dielectric;
    scene.materials[0].ior = 1.5;
    let off = |film: &phitrace::render::Film| {
        let pixels = film.to_rgba();
        pixels.iter().filter(|p| (p[0] - 1.0).abs() > 1e-3).count() as f64 / pixels.len() as f64
    };
    let film = render_scene(&scene, &settings(24, 24, 64), &options("cpu:2", 32, 24));
    let (mean, err) = mean_and_error(&film, 0);
    let default_off = off(&film);
    eprintln!("glass furnace: {mean} +- {err}, pixels off {default_off}");
    assert!((mean - 1.0).abs() < 5.0 * err + 2e-3, "mean {mean} +- {err}");
    assert!(default_off <= 0.02, "{default_off} of the pixels are off 1");
    let paper = KernelSettings { sampler: Sampler::SobolCp, ..settings(24, 24, 64) };
    let film = render_scene(&scene, &paper, &options("cpu:2", 32, 24));
    let (mean, err) = mean_and_error(&film, 0);
    eprintln!("glass furnace, the paper's sampler: {mean} +- {err}, pixels off {}", off(&film));
    assert!((mean - 1.0).abs() < 5.0 * err + 2e-3, "mean {mean} +- {err}");
    assert!(off(&film) > 2.0 * default_off, "{} of the pixels are off 1 under the paper's roulette", off(&film));
}

/// Glass under a clear coat or a white sheen keeps the energy too: a
/// sphere of clear glass under a rough white coat, and one under a white
/// sheen (the principled surface, glass all over), in the white furnace
/// render 1 within the noise of their picks between a layer alone and the
/// glass under it.
#[test]
fn layered_glass_furnace_renders_one() {
    for (coat, sheen) in [(1.0, 0.0), (0.0, 1.0)] {
        let mut scene = builtin::furnace();
        let m = &mut scene.materials[0];
        (m.kind, m.ior, m.transmission, m.roughness) = (phitrace::scene::MaterialKind::Principled, 1.5, 1.0, 0.0);
        (m.base_color, m.coat, m.coat_roughness) = (glam::Vec3::ONE, coat, 0.4);
        (m.sheen_color, m.sheen_roughness) = (glam::Vec3::splat(sheen), 0.5);
        let film = render_scene(&scene, &settings(24, 24, 64), &options("cpu:2", 32, 24));
        let (mean, err) = mean_and_error(&film, 0);
        eprintln!("glass furnace, coat {coat}, sheen {sheen}: {mean} +- {err}");
        assert!((mean - 1.0).abs() < 5.0 * err + 3e-3, "coat {coat}, sheen {sheen}: mean {mean} +- {err}");
    }
}

/// Every instruction set the kernel is compiled for gives the same bits:
/// the baseline and the x86-64-v3 kernel on a scene with textures, an HDR
/// environment and glass, and on the Cornell box (area light, MIS), for
/// both triangle arithmetics (fused multiply-adds, emulated on the
/// baseline; separate multiplications and additions).
#[test]
fn every_instruction_set_gives_the_same_bits() {
    use phitrace_shared::arena::{decode, encode};
    use phitrace_shared::film::PixelAccum;
    use phitrace_shared::kernel::{path_trace_isa, Isa};
    let isas = supported_isas();
    if isas.len() < 2 {
        eprintln!("this CPU runs only the baseline kernel: nothing to compare");
    }
    // A coated half metal under a constant sky draws the sky's light samples from its BSDF.
    let mut glossy = builtin::plane();
    let m = &mut glossy.materials[0];
    (m.kind, m.metallic, m.roughness, m.coat, m.coat_roughness) =
        (phitrace::scene::MaterialKind::Principled, 0.5, 0.4, 1.0, 0.1);
    let scenes = [builtin::tatra::tatra(0.003), builtin::cornell(), glossy];
    let builds = scenes.iter().map(|scene| phitrace::build::build(scene, &settings(24, 24, 8)).unwrap().0);
    // Both triangle arithmetics, whichever the host would pick here.
    let arenas = builds.flat_map(|kd| {
        [0, 1].map(|fused| {
            let mut kd = kd.clone();
            kd.integrator[0].fused_triangle_test = fused;
            encode(&kd.view())
        })
    });
    let mut images_of_each_arithmetic = Vec::new();
    for arena in arenas.collect::<Vec<_>>() {
        let kg = decode(arena.as_bytes()).unwrap();
        let image = |isa: Isa| -> Vec<PixelAccum> {
            (0..24 * 24)
                .map(|i| {
                    let mut acc = PixelAccum::default();
                    path_trace_isa(isa, &kg, i % 24, i / 24, 3, 11, &mut acc);
                    acc
                })
                .collect()
        };
        let reference = image(Isa::Baseline);
        assert!(reference.iter().any(|a| a.rgb != [0; 3]), "the image is black");
        for &isa in &isas[1..] {
            let other = image(isa);
            let differ = reference.iter().zip(&other).filter(|(a, b)| a != b).count();
            assert_eq!(differ, 0, "{isa:?}: {differ} pixels differ from the baseline kernel");
        }
        images_of_each_arithmetic.push(reference);
    }
    // The arithmetic is a real choice: fused and separate products round
    // differently, and some pixels of tatra and the Cornell box show it (the
    // plane's two triangles need not).
    for pair in images_of_each_arithmetic.chunks_exact(2).take(2) {
        assert!(pair[0] != pair[1], "the fused and separate triangle tests render the same bits");
    }
}

/// The Cornell box is scanned (every ray tests all its triangle blocks) and
/// tatra walked, as the host's surface area estimate decides; forcing the
/// walk on the Cornell box finds the same hits: the same image, but for
/// rays through an edge shared by two triangles at exactly the same
/// distance (the scan takes the lower triangle, the walk the first it
/// visits), of which there may be a few.
#[test]
fn scanning_and_walking_find_the_same_hits() {
    use phitrace_shared::arena::{decode, encode};
    use phitrace_shared::film::PixelAccum;
    use phitrace_shared::kernel::path_trace;
    let (tatra, _) = phitrace::build::build(&builtin::tatra::tatra(0.003), &settings(8, 8, 8)).unwrap();
    assert_eq!(tatra.integrator[0].scan_triangles, 0, "tatra is walked");
    let (scanned, _) = phitrace::build::build(&builtin::cornell(), &settings(32, 32, 8)).unwrap();
    assert_eq!(scanned.integrator[0].scan_triangles, 1, "the Cornell box is scanned");
    let mut walked = scanned.clone();
    walked.integrator[0].scan_triangles = 0;
    let image = |kd: &phitrace_shared::layout::KernelData| -> Vec<PixelAccum> {
        let arena = encode(&kd.view());
        let kg = decode(arena.as_bytes()).unwrap();
        (0..32 * 32)
            .map(|i| {
                let mut acc = PixelAccum::default();
                path_trace(&kg, i % 32, i / 32, 0, 16, &mut acc);
                acc
            })
            .collect()
    };
    let (a, b) = (image(&scanned), image(&walked));
    assert!(a.iter().filter(|p| p.rgb != [0; 3]).count() > 900, "the image is mostly black");
    let differ = a.iter().zip(&b).filter(|(a, b)| a != b).count();
    eprintln!("{differ} of {} pixels differ", a.len());
    assert!(differ <= a.len() / 100, "{differ} pixels differ between the scan and the walk");
}

/// The arena's table of the first Sobol points only caches what the
/// direction numbers give: an arena without it renders the same bits,
/// for samples inside the table, past it and across its end.
#[test]
fn sobol_points_table_gives_the_same_bits() {
    use phitrace_shared::arena::{decode, encode};
    use phitrace_shared::film::PixelAccum;
    use phitrace_shared::kernel::path_trace;
    let scene = builtin::tatra::tatra(0.003);
    let (with_table, _) = phitrace::build::build(&scene, &settings(16, 16, 8)).unwrap();
    let points = with_table.integrator[0].sobol_points;
    assert!(points >= 64, "{points} tabulated points");
    let mut without = with_table.clone();
    without.integrator[0].sobol_points = 0;
    without.sobol_points.clear();
    let (a, b) = (encode(&with_table.view()), encode(&without.view()));
    let (kg_a, kg_b) = (decode(a.as_bytes()).unwrap(), decode(b.as_bytes()).unwrap());
    for (start, end) in [(0, 6), (points - 3, points + 3), (points + 40, points + 44)] {
        let image = |kg| -> Vec<PixelAccum> {
            (0..16 * 16)
                .map(|i| {
                    let mut acc = PixelAccum::default();
                    path_trace(kg, i % 16, i / 16, start, end, &mut acc);
                    acc
                })
                .collect()
        };
        let reference = image(&kg_b);
        assert!(reference.iter().any(|a| a.rgb != [0; 3]), "the image is black");
        assert_eq!(image(&kg_a), reference, "samples {start}..{end}");
    }
}

/// The ray-counting entry used for throughput figures answers as the
/// public queries do, in every instruction set.
#[test]
fn ray_counts_agree_across_instruction_sets() {
    use glam::Vec3A;
    use phitrace_shared::arena::{decode, encode};
    use phitrace_shared::kernel::bvh::{intersect_closest, occluded};
    use phitrace_shared::kernel::count_hits;
    use phitrace_shared::sampling::XorShift64;
    let (kd, _) = phitrace::build::build(&builtin::tatra::tatra(0.003), &settings(16, 16, 2)).unwrap();
    let arena = encode(&kd.view());
    let kg = decode(arena.as_bytes()).unwrap();
    let mut rng = XorShift64(7);
    let mut unit = || rng.next_f32() * 2.0 - 1.0;
    let rays: Vec<(Vec3A, Vec3A)> = (0..4000)
        .map(|_| {
            let o = Vec3A::new(unit() * 4.0, unit() + 1.5, unit() * 4.0);
            (o, Vec3A::new(unit(), unit(), unit()).normalize_or(Vec3A::Y))
        })
        .collect();
    let closest = rays.iter().filter(|(o, d)| intersect_closest(&kg, *o, *d, f32::INFINITY).is_some()).count();
    let blocked = rays.iter().filter(|(o, d)| occluded(&kg, *o, *d, 3.0)).count();
    assert!(closest > 400 && closest < 3600, "{closest} of 4000 rays hit");
    assert!(blocked > 100 && blocked < closest, "{blocked} of 4000 rays blocked");
    for isa in supported_isas() {
        assert_eq!(count_hits(isa, &kg, &rays, None), closest, "{isa:?}");
        assert_eq!(count_hits(isa, &kg, &rays, Some(3.0)), blocked, "{isa:?}");
    }
}

/// Samples are traced two at a time, their rays walked together, and a
/// slot whose path ends takes the next sample; a sample's value must not
/// depend on its partners. One call for samples 0..9 equals nine calls of
/// one sample each, and a call starting at an odd sample (other partners)
/// equals them too.
#[test]
fn a_sample_does_not_depend_on_its_partner() {
    use phitrace_shared::arena::{decode, encode};
    use phitrace_shared::film::PixelAccum;
    use phitrace_shared::kernel::path_trace;
    for scene in [builtin::tatra::tatra(0.003), builtin::cornell()] {
        let (kd, _) = phitrace::build::build(&scene, &settings(12, 12, 8)).unwrap();
        let arena = encode(&kd.view());
        let kg = decode(arena.as_bytes()).unwrap();
        let mut nonzero = 0;
        for i in 0..12 * 12 {
            let (x, y) = (i % 12, i / 12);
            let mut together = PixelAccum::default();
            path_trace(&kg, x, y, 0, 9, &mut together);
            let mut alone = PixelAccum::default();
            for s in 0..9 {
                path_trace(&kg, x, y, s, s + 1, &mut alone);
            }
            let mut shifted = PixelAccum::default();
            path_trace(&kg, x, y, 0, 1, &mut shifted);
            path_trace(&kg, x, y, 1, 9, &mut shifted);
            assert_eq!(together, alone, "pixel ({x}, {y})");
            assert_eq!(shifted, alone, "pixel ({x}, {y})");
            nonzero += (alone.rgb != [0; 3]) as u32;
        }
        assert!(nonzero > 100, "{nonzero} lit pixels");
    }
}

/// Paths are shaded eight at a time where the bounce is a diffuse one that
/// the lane code covers, one at a time elsewhere: both ways give the same
/// bits, in every instruction set, on the Cornell box (nearly every bounce
/// in lanes), on the Cornell box with a texture on its walls (looked up
/// when a bounce is gathered), on the Cornell box with a metal and a glass
/// wall (paths going from the lanes to the one-path code and back, their
/// rays and throughputs copied each way), on the Cornell box under a
/// constant sky (paths that leave a lane bounce through the open front meet
/// the sky and weigh it with that bounce's normal), and on tatra (the
/// environment: one path at a time), for pixels one at a time and for rows (whose paths share the
/// lanes across pixels), and the lane code does run (a row of pixels with
/// one sample each is the lanes' hardest case: every slot a new pixel).
#[test]
fn shading_in_lanes_gives_the_same_bits() {
    use phitrace_shared::arena::{decode, encode};
    use phitrace_shared::film::PixelAccum;
    use phitrace_shared::kernel::{path_trace_row_shading, Isa, Shading};
    use phitrace_shared::layout::{material_kind, texture_format, KTexture};
    let isas = supported_isas();
    let (cornell, _) = phitrace::build::build(&builtin::cornell(), &settings(20, 20, 8)).unwrap();
    // A 2x2 sRGB texture on the white walls, with texture coordinates that
    // differ from vertex to vertex (the scene has none of its own).
    let mut textured = cornell.clone();
    textured.textures.push(KTexture {
        offset: 0,
        width: 2,
        height: 2,
        format: texture_format::RGBA8_SRGB,
        ..Default::default()
    });
    textured.byte_texels = vec![[250, 40, 40, 255], [40, 250, 40, 255], [40, 40, 250, 255], [200, 200, 200, 255]];
    for (i, uv) in textured.uvs.iter_mut().enumerate() {
        *uv = [(i as f32 * 0.37) % 1.0, (i as f32 * 0.61) % 1.0];
    }
    textured.materials[0].base_color_texture = 0;
    let mut mixed = cornell.clone();
    let (red, green) = (1, 2);
    assert_eq!(mixed.materials.len(), 4, "white, red, green and the light");
    mixed.materials[red].kind = material_kind::CONDUCTOR;
    mixed.materials[red].alpha = 0.05;
    mixed.materials[green].kind = material_kind::DIELECTRIC;
    mixed.materials[green].ior = 1.5;
    let mut sky_lit = builtin::cornell();
    sky_lit.environment = phitrace::scene::Environment::Color(glam::Vec3::splat(0.8));
    let (sky_lit, _) = phitrace::build::build(&sky_lit, &settings(20, 20, 8)).unwrap();
    let (tatra, _) = phitrace::build::build(&builtin::tatra::tatra(0.003), &settings(20, 20, 8)).unwrap();
    let mut images_of_cornell = Vec::new();
    for kd in [cornell, textured, mixed, sky_lit, tatra] {
        let arena = encode(&kd.view());
        let kg = decode(arena.as_bytes()).unwrap();
        for &isa in &isas {
            for (start, end) in [(5, 30), (7, 8), (0, 0)] {
                let pixels = |shading| -> Vec<PixelAccum> {
                    (0..20 * 20)
                        .map(|i| {
                            let mut acc = [PixelAccum::default()];
                            path_trace_row_shading(isa, shading, &kg, i % 20, i / 20, start, end, &mut acc);
                            acc[0]
                        })
                        .collect()
                };
                let rows = |shading| -> Vec<PixelAccum> {
                    let mut image = vec![PixelAccum::default(); 20 * 20];
                    for (y, row) in image.chunks_mut(20).enumerate() {
                        // Two spans per row, the second starting mid-row.
                        let (left, right) = row.split_at_mut(7);
                        path_trace_row_shading(isa, shading, &kg, 0, y as u32, start, end, left);
                        path_trace_row_shading(isa, shading, &kg, 7, y as u32, start, end, right);
                    }
                    image
                };
                let one = pixels(Shading::OnePath);
                let lit = one.iter().filter(|a| a.rgb != [0; 3]).count();
                if end > start {
                    assert!(lit > 20 * 20 / 2 / (end - start).min(4) as usize, "{lit} lit pixels");
                } else {
                    assert!(one.iter().all(|a| a.samples == 0));
                }
                for (name, other) in [
                    ("pixels", pixels(Shading::Lanes)),
                    ("rows", rows(Shading::Lanes)),
                    ("one-path rows", rows(Shading::OnePath)),
                ] {
                    let differ = other.iter().zip(&one).filter(|(a, b)| a != b).count();
                    assert_eq!(differ, 0, "{isa:?}, samples {start}..{end}, lanes over {name}: {differ} pixels differ");
                }
                if (start, end) == (5, 30) && isa == Isa::Baseline {
                    images_of_cornell.push(one);
                }
            }
        }
    }
    // The texture and the materials are seen: those boxes render differently.
    assert!(images_of_cornell[0] != images_of_cornell[1], "the texture changes nothing");
    assert!(images_of_cornell[0] != images_of_cornell[2], "the metal and the glass change nothing");
    assert!(images_of_cornell[0] != images_of_cornell[3], "the sky changes nothing");
}

/// The kernel's instruction sets that this CPU runs, the baseline first.
fn supported_isas() -> Vec<phitrace_shared::kernel::Isa> {
    use phitrace_shared::kernel::Isa;
    let mut isas = vec![Isa::Baseline];
    #[cfg(target_arch = "x86_64")]
    isas.push(Isa::X86_64V3);
    isas.retain(|isa| isa.supported());
    isas
}

/// A render of a count with a near-square factorization places its
/// subpixel positions on the count's multi-jittered pattern, a Latin
/// hypercube: of `n` samples, the share left of a vertical edge through the
/// pixel is within `1 / n` of the edge's position. The sequence's points at
/// such counts (a union of nets of unequal sizes) are farther off.
#[test]
fn counts_with_a_pattern_stratify_the_subpixel_position() {
    use glam::Vec3;
    use phitrace::scene::{Camera, Environment, Material, Mesh, Scene};
    // One pixel looking down -z at an emitter of radiance 1 covering x > x0
    // at z = -1 (the pixel spans about 0.175 there), a black sky, no bounces.
    let scene = |x0: f32| {
        let mut scene = builtin::plane();
        scene.materials = vec![Material { name: "lamp".into(), emission: Vec3::ONE, ..Default::default() }];
        scene.meshes = vec![Mesh {
            name: "edge".into(),
            positions: vec![
                Vec3::new(x0, -10.0, -1.0),
                Vec3::new(10.0, -10.0, -1.0),
                Vec3::new(10.0, 10.0, -1.0),
                Vec3::new(x0, 10.0, -1.0),
            ],
            indices: vec![[0, 1, 2], [0, 2, 3]],
            material: 0,
            ..Default::default()
        }];
        scene.camera = Camera { up: Vec3::Y, ..Camera::pinhole(Vec3::ZERO, Vec3::new(0.0, 0.0, -1.0), 10.0) };
        scene.environment = Environment::Color(Vec3::ZERO);
        scene.lights = vec![];
        scene
    };
    let value = |scene: &Scene, n: u32, pattern: bool| {
        let s = KernelSettings { pixel_samples: if pattern { n } else { 0 }, ..settings(1, 1, 0) };
        render_scene(scene, &s, &options("cpu:1", n, 1)).to_rgba()[0][0] as f64
    };
    let mut sequence_worst: f64 = 0.0;
    for x0 in [-0.061, -0.023, 0.004, 0.037, 0.071] {
        let scene = scene(x0);
        // The covered share, from a count whose points are a net in x (4,096
        // strata): within 1 / 4,096.
        let share = value(&scene, 4096, false);
        assert!(share > 0.05 && share < 0.95, "edge at {x0}: share {share}");
        eprintln!("edge at {x0}: share {share:.4}");
        for n in [36, 100, 200, 500] {
            let off = (value(&scene, n, true) - share).abs() * n as f64;
            assert!(off <= 1.0 + n as f64 / 4096.0 + 1e-3, "edge at {x0}, {n} samples: {off} strata off");
            sequence_worst = sequence_worst.max((value(&scene, n, false) - share).abs() * n as f64);
        }
    }
    eprintln!("the sequence's points: up to {sequence_worst:.2} strata off");
    assert!(sequence_worst > 1.2, "the sequence's points are off by at most {sequence_worst} strata");
}
