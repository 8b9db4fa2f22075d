//! The kernel against analytic answers: scenes whose radiance is known.

mod common;
use common::*;
use phitrace::builtin;

/// White furnace: a diffuse sphere of albedo 1 under a uniform sky of
/// radiance 1 is invisible, every pixel's expectation is exactly 1. The
/// image mean must lie within 5 standard errors (plus 1e-3 for the fixed-point
/// rounding, far smaller) of 1, and no pixel may be far off.
#[test]
fn white_furnace_renders_one() {
    let film = render_scene(
        &builtin::furnace(),
        &settings(32, 32, 8),
        &options("cpu:2", 16, 16),
    );
    for c in 0..3 {
        let (mean, err) = mean_and_error(&film, c);
        eprintln!("furnace channel {c}: {mean} +- {err}");
        assert!(
            (mean - 1.0).abs() < 5.0 * err + 1e-3,
            "channel {c}: mean {mean} +- {err}"
        );
    }
    let worst = film
        .to_rgba()
        .iter()
        .map(|p| (p[1] - 1.0).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 0.5, "a pixel is {worst} away from 1");
}

/// A Lambertian plane of albedo 0.5 under a constant sky of radiance 1 has
/// radiance albedo * E / pi = 0.5, whatever the bounce count >= 1.
#[test]
fn lambertian_plane_matches_analytic_radiance() {
    for bounces in [1, 4] {
        let film = render_scene(
            &builtin::plane(),
            &settings(24, 24, bounces),
            &options("omp:2", 16, 24),
        );
        let (mean, err) = mean_and_error(&film, 0);
        eprintln!("plane {bounces}: {mean} +- {err}");
        assert!(
            (mean - 0.5).abs() < 5.0 * err + 1e-3,
            "{bounces} bounces: mean {mean} +- {err}"
        );
    }
}

/// Emission seen directly is exact: with no bounces the Cornell light is
/// (17, 12, 4) to the last bit where a pixel lies wholly on it, a fraction of
/// that on its edges, and black elsewhere.
#[test]
fn directly_seen_emission_is_exact() {
    let film = render_scene(
        &builtin::cornell(),
        &settings(64, 64, 0),
        &options("cpu:1", 4, 64),
    );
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
    let film = render_scene(
        &builtin::cornell(),
        &settings(32, 32, 4),
        &options("omp:2", 16, 32),
    );
    let px = film.to_rgba();
    assert!(px
        .iter()
        .all(|p| p.iter().all(|c| c.is_finite() && *c >= 0.0)));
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
    assert!(
        right[1] > 2.0 * right[0],
        "right wall should be green: {right:?}"
    );
}
