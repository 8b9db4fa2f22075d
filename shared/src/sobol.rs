//! Sobol quasi-Monte Carlo sampler with Cranley-Patterson rotation, as Blender
//! Cycles did it before its switch to scrambled tables.
//!
//! Every sample of a path is one coordinate of one Sobol point: the `index`-th
//! point (in natural order, see [`sobol`]) of dimension `dim`, where the
//! dimension layout is fixed by [`DIMS_BASE`], [`DIMS_PER_BOUNCE`] and the
//! per-bounce offsets below. Pixels decorrelate by a per-pixel, per-dimension
//! toroidal shift ([`dimension_shift`]): adding a pseudo-random `u32` modulo
//! 2^32 is a shift modulo 1 of the 32-bit fixed-point coordinate.
//!
//! # Direction numbers
//!
//! Dimension 0 is the van der Corput sequence ([`van_der_corput_directions`]).
//! Dimensions 1..21201 come from S. Joe and F. Y. Kuo, "Constructing Sobol
//! sequences with better two-dimensional projections", SIAM J. Sci. Comput.
//! 30 (2008), file `new-joe-kuo-6.21201` (BSD-style licence,
//! <https://web.maths.unsw.edu.au/~fkuo/sobol/>). The host reads that file
//! when it builds the arena, from the `sobol` crate (1.0.2) which embeds it,
//! expands each row with [`direction_numbers`] and stores the flat table:
//! 32 `u32` per dimension, dimension `d` at `[32 * d .. 32 * d + 32]`.

use core::fmt;

/// Bits per Sobol coordinate (and direction numbers per dimension).
pub const SOBOL_BITS: usize = 32;
/// Dimensions of the new-joe-kuo-6.21201 table: van der Corput plus 21200 rows.
pub const MAX_DIMENSIONS: u32 = 21201;

/// Dimensions used once per camera sample, before the first bounce.
pub const DIMS_BASE: u32 = 4;
/// Pixel filter offset, horizontal.
pub const FILTER_U: u32 = 0;
/// Pixel filter offset, vertical.
pub const FILTER_V: u32 = 1;
/// Thin-lens aperture position, first coordinate.
pub const LENS_U: u32 = 2;
/// Thin-lens aperture position, second coordinate.
pub const LENS_V: u32 = 3;

/// Dimensions used per bounce; bounce `b` (0-based) uses
/// `DIMS_BASE + DIMS_PER_BOUNCE * b + offset` for the offsets below.
pub const DIMS_PER_BOUNCE: u32 = 8;
/// BSDF direction sample, first coordinate.
pub const BSDF_U: u32 = 0;
/// BSDF direction sample, second coordinate.
pub const BSDF_V: u32 = 1;
/// BSDF lobe (component) selection.
pub const BSDF_LOBE: u32 = 2;
/// Light selection for next-event estimation.
pub const LIGHT_PICK: u32 = 3;
/// Point on the picked light, first coordinate.
pub const LIGHT_U: u32 = 4;
/// Point on the picked light, second coordinate.
pub const LIGHT_V: u32 = 5;
/// Stochastic transparency: whether an alpha-blended surface is there for
/// the first such surface of the bounce (later ones hash it with their count).
pub const TRANSPARENCY: u32 = 6;
/// Russian roulette path termination.
pub const TERMINATE: u32 = 7;

/// Most bounces the 21201-dimension table supports (2649).
pub const MAX_BOUNCES: u32 = max_bounces_for_dimensions(MAX_DIMENSIONS);

/// Dimensions a path of `max_bounces` bounces needs: `4 + 8 * max_bounces`
/// (saturating at `u32::MAX`).
pub const fn dimensions_for_bounces(max_bounces: u32) -> u32 {
    DIMS_BASE.saturating_add(DIMS_PER_BOUNCE.saturating_mul(max_bounces))
}

/// Most bounces a table of `dims` dimensions supports, `(dims - 4) / 8`: the
/// largest `b` with `dimensions_for_bounces(b) <= dims`. Returns 0 below 4
/// dimensions too, although then not even a bounce-free path fits.
pub const fn max_bounces_for_dimensions(dims: u32) -> u32 {
    dims.saturating_sub(DIMS_BASE) / DIMS_PER_BOUNCE
}

/// Why a Joe-Kuo row cannot be expanded into direction numbers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SobolError {
    /// The polynomial degree `s` is 0 or above 32.
    Degree { s: u32 },
    /// The number of initial direction numbers differs from the degree.
    InitialCount { s: u32, len: usize },
    /// `a` has bits at or above bit `s - 1` (it holds the `s - 1` inner coefficients).
    Coefficients { s: u32, a: u32 },
    /// `m_k` (1-based `k`) is even or not below `2^k`.
    Initial { k: u32, m: u32 },
}

impl fmt::Display for SobolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Degree { s } => write!(f, "Sobol polynomial degree {s} is not in 1..=32"),
            Self::InitialCount { s, len } => {
                write!(f, "Sobol row of degree {s} has {len} initial direction numbers, expected {s}")
            }
            Self::Coefficients { s, a } => {
                write!(f, "Sobol row of degree {s} has coefficients {a:#x}, wider than {} bits", s - 1)
            }
            Self::Initial { k, m } => {
                write!(f, "Sobol initial direction number m_{k} = {m} is not odd and below 2^{k}")
            }
        }
    }
}

impl core::error::Error for SobolError {}

/// The 32 direction numbers of one Joe-Kuo row: degree `s`, inner polynomial
/// coefficients `a` (bit `s - 1 - k` is the coefficient of `x^(s - k)`), and
/// initial numbers `m = [m_1, .., m_s]`. Direction number `i` (0-based) is
/// column `i` of the 32x32 binary generator matrix, its bit 31 the top row.
///
/// Recurrence (Bratley-Fox, Joe-Kuo; Cycles' `sobol_generate_direction_vectors`):
/// `v_i = m_i << (32 - i)` for `i <= s`, then
/// `v_i = v_{i-s} ^ (v_{i-s} >> s) ^ XOR_k a_k v_{i-k}`.
pub fn direction_numbers(s: u32, a: u32, m: &[u32]) -> Result<[u32; SOBOL_BITS], SobolError> {
    if s == 0 || s > SOBOL_BITS as u32 {
        return Err(SobolError::Degree { s });
    }
    if m.len() != s as usize {
        return Err(SobolError::InitialCount { s, len: m.len() });
    }
    if u64::from(a) >> (s - 1) != 0 {
        return Err(SobolError::Coefficients { s, a });
    }
    let s = s as usize;
    let mut v = [0u32; SOBOL_BITS];
    for (i, (&mk, vi)) in m.iter().zip(&mut v).enumerate() {
        let k = i as u32 + 1;
        if mk % 2 == 0 || u64::from(mk) >> k != 0 {
            return Err(SobolError::Initial { k, m: mk });
        }
        *vi = mk << (32 - k);
    }
    for i in s..SOBOL_BITS {
        let mut x = v[i - s] ^ (v[i - s] >> s);
        for k in 1..s {
            if (a >> (s - 1 - k)) & 1 != 0 {
                x ^= v[i - k];
            }
        }
        v[i] = x;
    }
    Ok(v)
}

/// Direction numbers of dimension 0, the van der Corput sequence:
/// `v[i] = 1 << (31 - i)`, so point `n` is `n` bit-reversed.
pub fn van_der_corput_directions() -> [u32; SOBOL_BITS] {
    core::array::from_fn(|i| 1 << (31 - i))
}

/// The `index`-th point of dimension `dim` in natural (not Gray-code) order,
/// as a 32-bit fraction: the XOR of `directions[32 * dim + j]` over the set
/// bits `j` of `index`. `directions` is the flat table; the caller keeps `dim`
/// in range (the arena decoder checks the table length). An out-of-range
/// `dim` yields 0 (and fails a debug assertion).
#[inline]
pub fn sobol(directions: &[u32], index: u32, dim: u32) -> u32 {
    let base = (dim as usize).saturating_mul(SOBOL_BITS);
    let v = directions.get(base..).and_then(<[u32]>::first_chunk::<SOBOL_BITS>);
    debug_assert!(v.is_some(), "Sobol dimension {dim} is outside the table");
    let Some(v) = v else { return 0 };
    let mut bits = index;
    let mut x = 0;
    while bits != 0 {
        x ^= v[bits.trailing_zeros() as usize];
        bits &= bits - 1;
    }
    x
}

/// Most points per dimension the arena's points table holds.
pub const MAX_TABLE_POINTS: u32 = 256;
/// Most words the points table may take (1 MiB): long paths get fewer points.
pub const MAX_TABLE_WORDS: u32 = 1 << 18;

/// How many leading points of each of `dims` dimensions the arena tabulates:
/// the largest power of two up to [`MAX_TABLE_POINTS`] that keeps the table
/// within [`MAX_TABLE_WORDS`] (0 when not even one row fits).
pub const fn table_points(dims: u32) -> u32 {
    let mut points = MAX_TABLE_POINTS;
    while points > 0 && (points as u64) * (dims as u64) > MAX_TABLE_WORDS as u64 {
        points /= 2;
    }
    points
}

/// The first `points` Sobol points of every dimension of `directions`,
/// point-major (`table[index * dims + dim] == sobol(directions, index, dim)`),
/// so that one sample's dimensions lie together. Each row is the row of
/// `index` with its lowest set bit cleared, XOR that bit's direction numbers.
pub fn points_table(directions: &[u32], points: u32) -> Vec<u32> {
    let dims = directions.len() / SOBOL_BITS;
    let mut table = vec![0u32; points as usize * dims];
    for index in 1..points as usize {
        let (parent, bit) = (index & (index - 1), index.trailing_zeros() as usize);
        for dim in 0..dims {
            table[index * dims + dim] = table[parent * dims + dim] ^ directions[dim * SOBOL_BITS + bit];
        }
    }
    table
}

/// Bijective 32-bit integer finalizer (Wellons' "lowbias32"; full avalanche,
/// lower bias than murmur3's fmix32).
#[inline(always)]
pub(crate) const fn mix32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^ (x >> 16)
}

/// Per-pixel hash of pixel `(x, y)` and a render `seed`; the key of that
/// pixel's Cranley-Patterson rotation.
#[inline]
pub fn pixel_hash(x: u32, y: u32, seed: u32) -> u32 {
    mix32(x ^ mix32(y ^ mix32(seed)))
}

/// Cranley-Patterson shift of dimension `dim` for the pixel with hash
/// `pixel_hash`. Distinct dimensions of one pixel get distinct shifts.
#[inline]
pub fn dimension_shift(pixel_hash: u32, dim: u32) -> u32 {
    mix32(pixel_hash ^ mix32(dim ^ 0x9e37_79b9))
}

/// Sample `index` of dimension `dim` for a pixel, as a 32-bit fraction:
/// the Sobol point shifted modulo 1 by [`dimension_shift`].
#[inline]
pub fn sample_u32(directions: &[u32], pixel_hash: u32, index: u32, dim: u32) -> u32 {
    sobol(directions, index, dim).wrapping_add(dimension_shift(pixel_hash, dim))
}

/// A 32-bit fraction as an `f32` in `[0, 1)`: the top 24 bits, exactly.
#[inline]
pub fn to_unit(u: u32) -> f32 {
    (u >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// [`sample_u32`] as an `f32` in `[0, 1)`.
#[inline]
pub fn sample(directions: &[u32], pixel_hash: u32, index: u32, dim: u32) -> f32 {
    to_unit(sample_u32(directions, pixel_hash, index, dim))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::sobol::params::JoeKuoD6;

    /// Flat table of the first `dims` dimensions, rows from the 1000-dimension
    /// Joe-Kuo file (a prefix of the 21201 one).
    fn table(dims: usize) -> Vec<u32> {
        let params = JoeKuoD6::standard();
        let mut t = van_der_corput_directions().to_vec();
        for row in &params.dim_params[..dims - 1] {
            t.extend(direction_numbers(row.m.len() as u32, row.a, &row.m).unwrap());
        }
        t
    }

    fn frac(u: u32) -> f64 {
        f64::from(u) / 4_294_967_296.0
    }

    #[test]
    fn dimension_0_is_van_der_corput() {
        let t = table(1);
        for i in 0..1024u32 {
            assert_eq!(sobol(&t, i, 0), i.reverse_bits());
        }
    }

    #[test]
    fn published_direction_numbers() {
        let t = table(3);
        let d1 = [0x8000_0000, 0xc000_0000, 0xa000_0000, 0xf000_0000, 0x8800_0000, 0xcc00_0000];
        let d2 = [0x8000_0000, 0xc000_0000, 0x6000_0000, 0x9000_0000, 0xe800_0000, 0x5c00_0000];
        assert_eq!(t[32..38], d1);
        assert_eq!(t[64..70], d2);
    }

    #[test]
    fn first_points_natural_order() {
        let t = table(3);
        let expected = [
            [0.0, 0.5, 0.25, 0.75, 0.125, 0.625, 0.375, 0.875],
            [0.0, 0.5, 0.75, 0.25, 0.625, 0.125, 0.375, 0.875],
            [0.0, 0.5, 0.75, 0.25, 0.375, 0.875, 0.625, 0.125],
        ];
        for (dim, points) in expected.iter().enumerate() {
            for (i, &p) in points.iter().enumerate() {
                assert_eq!(frac(sobol(&t, i as u32, dim as u32)), p, "dim {dim} point {i}");
            }
        }
    }

    /// The crate's iterator walks Gray-code order: its point `i` is our
    /// natural-order point `i ^ (i >> 1)`.
    #[test]
    fn matches_sobol_crate_in_gray_code_order() {
        const DIMS: usize = 8;
        let t = table(DIMS);
        let seq = ::sobol::Sobol::<u32>::new(DIMS, &JoeKuoD6::minimal());
        for (i, point) in (0..4096u32).zip(seq) {
            for (dim, &p) in point.iter().enumerate() {
                assert_eq!(sobol(&t, i ^ (i >> 1), dim as u32), p, "point {i} dim {dim}");
            }
        }
    }

    /// Dimensions (0, 1) form a (0, 2)-sequence: every prefix of 2^m points is
    /// a (0, m, 2)-net, one point in each 2^-k x 2^-(m-k) box.
    #[test]
    fn dims_0_1_are_0_m_2_nets() {
        let t = table(2);
        for m in 1..=12u32 {
            for k in 0..=m {
                let mut hit = vec![false; 1 << m];
                for i in 0..1u32 << m {
                    let x = sobol(&t, i, 0).checked_shr(32 - k).unwrap_or(0);
                    let y = sobol(&t, i, 1).checked_shr(32 - (m - k)).unwrap_or(0);
                    let cell = ((x << (m - k)) | y) as usize;
                    assert!(!hit[cell], "m {m} k {k}: box {cell} holds two points");
                    hit[cell] = true;
                }
            }
        }
    }

    /// Least-squares slope of `log2 rms error` against `log2 N`, N = 2^6..2^16,
    /// of `estimate(rep, n)` over `REPS` repetitions.
    fn error_slope(mut estimate: impl FnMut(u32, u32) -> f64) -> f64 {
        const REPS: u32 = 64;
        // ∫∫ 1 / (1 + x + y) dx dy over the unit square = 3 ln 3 - 4 ln 2.
        let exact = 3.0 * 3f64.ln() - 4.0 * 2f64.ln();
        let pts: Vec<(f64, f64)> = (6..=16)
            .map(|log_n| {
                let mse =
                    (0..REPS).map(|rep| (estimate(rep, 1 << log_n) - exact).powi(2)).sum::<f64>() / f64::from(REPS);
                (f64::from(log_n), 0.5 * mse.log2())
            })
            .collect();
        let n = pts.len() as f64;
        let (mx, my) = pts.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
        let sxy: f64 = pts.iter().map(|(x, y)| (x - mx) * (y - my)).sum();
        let sxx: f64 = pts.iter().map(|(x, _)| (x - mx).powi(2)).sum();
        sxy / sxx
    }

    fn integrand(x: f32, y: f32) -> f64 {
        1.0 / (1.0 + f64::from(x) + f64::from(y))
    }

    /// Randomly shifted Sobol points converge at about N^-1 log N on this
    /// smooth integrand, pseudo-random ones at N^-1/2. With 64 repetitions the
    /// QMC slope came out between -0.92 and -0.96 for a dozen different render
    /// seeds (the log factor keeps it above -1; it is -0.96 for the seed used
    /// here) and the pseudo-random one within a few hundredths of -0.5. So
    /// -0.85 and -0.65 leave margins of 0.07 and 0.15 yet still tell the two
    /// rates apart. Everything is seeded: the test is deterministic.
    #[test]
    fn qmc_converges_faster_than_random() {
        let t = table(2);
        let qmc = error_slope(|rep, n| {
            let hash = pixel_hash(rep, 7, 1234);
            (0..n).map(|i| integrand(sample(&t, hash, i, 0), sample(&t, hash, i, 1))).sum::<f64>() / f64::from(n)
        });
        let random = error_slope(|rep, n| {
            // xorshift32 stream per repetition and size (seed must be nonzero).
            let mut state = mix32(rep.wrapping_mul(977).wrapping_add(n)) | 1;
            let mut next = || {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                to_unit(state)
            };
            (0..n).map(|_| integrand(next(), next())).sum::<f64>() / f64::from(n)
        });
        assert!(qmc < -0.85, "QMC error slope {qmc}");
        assert!(random > -0.65, "pseudo-random error slope {random}");
    }

    #[test]
    fn rejects_bad_rows() {
        assert_eq!(direction_numbers(0, 0, &[]), Err(SobolError::Degree { s: 0 }));
        assert_eq!(direction_numbers(33, 0, &[1; 33]), Err(SobolError::Degree { s: 33 }));
        assert_eq!(direction_numbers(2, 1, &[1]), Err(SobolError::InitialCount { s: 2, len: 1 }));
        assert_eq!(direction_numbers(2, 2, &[1, 3]), Err(SobolError::Coefficients { s: 2, a: 2 }));
        assert_eq!(direction_numbers(2, 1, &[1, 2]), Err(SobolError::Initial { k: 2, m: 2 }));
        assert_eq!(direction_numbers(2, 1, &[1, 5]), Err(SobolError::Initial { k: 2, m: 5 }));
        assert_eq!(direction_numbers(1, 0, &[3]), Err(SobolError::Initial { k: 1, m: 3 }));
        // Degree 32 is accepted: all 32 numbers are initial ones.
        let m: Vec<u32> = (1..=32).map(|k| (1u64 << (k - 1)) as u32 | 1).collect();
        let v = direction_numbers(32, 0, &m).unwrap();
        assert_eq!(v[31], m[31]);
        assert!(!SobolError::Initial { k: 2, m: 2 }.to_string().is_empty());
    }

    #[test]
    fn points_table_holds_the_points() {
        let t = table(76);
        let points = points_table(&t, 256);
        assert_eq!(points.len(), 256 * 76);
        for index in 0..256u32 {
            for dim in 0..76u32 {
                assert_eq!(
                    points[(index * 76 + dim) as usize],
                    sobol(&t, index, dim),
                    "point {index}, dimension {dim}"
                );
            }
        }
        assert!(points_table(&t, 0).is_empty());
        assert_eq!(points_table(&t, 1), vec![0; 76]);
    }

    #[test]
    fn table_size_is_bounded() {
        assert_eq!(table_points(dimensions_for_bounces(8)), 256);
        assert_eq!(table_points(1024), 256);
        assert_eq!(table_points(1025), 128);
        assert_eq!(table_points(MAX_DIMENSIONS), 8);
        assert_eq!(table_points(MAX_TABLE_WORDS + 1), 0);
        for dims in [1, 76, 1000, 5000, MAX_DIMENSIONS] {
            let p = table_points(dims);
            assert!(p.is_power_of_two() && p * dims <= MAX_TABLE_WORDS, "{dims} dimensions: {p} points");
        }
    }

    #[test]
    fn dimension_layout() {
        assert_eq!(MAX_BOUNCES, 2649);
        assert_eq!(dimensions_for_bounces(8), 68);
        assert!(dimensions_for_bounces(MAX_BOUNCES) <= MAX_DIMENSIONS);
        assert!(dimensions_for_bounces(MAX_BOUNCES + 1) > MAX_DIMENSIONS);
        assert_eq!(dimensions_for_bounces(u32::MAX), u32::MAX);
        assert_eq!(max_bounces_for_dimensions(68), 8);
        assert_eq!(max_bounces_for_dimensions(75), 8);
        assert_eq!(max_bounces_for_dimensions(76), 9);
        assert_eq!(max_bounces_for_dimensions(3), 0);
    }
}
