//! Owen-scrambled Sobol points with per-pixel seeds: the default sampler.
//!
//! After B. Burley, "Practical Hash-based Owen Scrambling" (JCGT 9(4),
//! 2020), as Blender Cycles' Sobol-Burley sampler does it:
//!
//! - A sample's dimensions come in sets of four (the camera's; two per
//!   bounce). Each set is a point of the first four Sobol dimensions, whose
//!   pairs (0, 1) and (2, 3) are well stratified in 2D (dimensions 0 and 1
//!   form a (0, 2)-sequence).
//! - Each set of each pixel shuffles the sample index by a nested uniform
//!   (Owen) scramble of its own seed, so that the sets of one sample are
//!   decorrelated (padding). A nested scramble keeps every prefix of 2^k
//!   indices a block of 2^k, so the first 2^k samples of a set are always a
//!   (t, k, 4)-net, and any sample count is a union of such nets.
//! - Each dimension of the point is Owen-scrambled with a seed of its own.
//!
//! Both scrambles are Laine and Karras' hash on the bit-reversed value, in
//! the form N. Vegdahl found to scramble better ("Building a Better LK
//! Hash", 2021), as Cycles uses: flipping each bit by a function of the
//! bits below it in reversed order, which is a nested uniform scramble of
//! the value. The Sobol point of a shuffled index is read in reversed form
//! from tables of 16 entries per four index bits (`NIBBLES`), so that the
//! whole computation is branch-free; the index has 24 bits (up to 2^24
//! samples; a render takes at most 2^20).
//!
//! A sample's numbers are a function of the pixel's seed, the sample index
//! and the dimension only. Tested below: the tables against the direction
//! numbers, the nets of the scrambled points in the first dimensions and
//! in bounce-dimension pairs, decorrelation across pixels and sets.

use crate::sobol::mix32;

/// Bits of the sample index that are shuffled: indices below 2^24.
pub const INDEX_BITS: u32 = 24;

/// The dimensions of one set.
pub const SET_DIMS: usize = 4;

/// The 32 direction numbers of a Sobol dimension of degree `s`, inner
/// coefficients `a` and initial numbers `m` (see `sobol::direction_numbers`,
/// of which this is the `const` form for the four dimensions used here).
const fn directions(s: usize, a: u32, m: &[u32]) -> [u32; 32] {
    let mut v = [0u32; 32];
    let mut i = 0;
    while i < s {
        v[i] = m[i] << (31 - i);
        i += 1;
    }
    while i < 32 {
        let mut x = v[i - s] ^ (v[i - s] >> s);
        let mut k = 1;
        while k < s {
            if (a >> (s - 1 - k)) & 1 != 0 {
                x ^= v[i - k];
            }
            k += 1;
        }
        v[i] = x;
        i += 1;
    }
    v
}

/// The direction numbers of Sobol dimensions 0 to 3: van der Corput, then
/// the first three rows of Joe and Kuo's `new-joe-kuo-6.21201`:
/// (s, a, m) = (1, 0, [1]), (2, 1, [1, 3]), (3, 1, [1, 3, 1]).
pub const DIRECTIONS: [[u32; 32]; SET_DIMS] = {
    let mut vdc = [0u32; 32];
    let mut i = 0;
    while i < 32 {
        vdc[i] = 1 << (31 - i);
        i += 1;
    }
    [vdc, directions(1, 0, &[1]), directions(2, 1, &[1, 3]), directions(3, 1, &[1, 3, 1])]
};

/// `NIBBLES[k][n][d]`: the bit-reversed Sobol point of dimension `d` whose
/// index has, at the bits that nibble `k` of the bit-reversed index holds
/// (bits `4k..4k + 4`), the value `n`: the XOR of the reversed direction
/// numbers of those index bits. The reversed point of a reversed index `r`
/// is the XOR over its nibbles.
const NIBBLES: [[[u32; SET_DIMS]; 16]; (INDEX_BITS / 4) as usize] = {
    let mut t = [[[0u32; SET_DIMS]; 16]; (INDEX_BITS / 4) as usize];
    // Bit j of the reversed index is index bit 31 - j.
    let mut k = 0;
    while k < (INDEX_BITS / 4) as usize {
        let mut n = 0;
        while n < 16 {
            let mut d = 0;
            while d < SET_DIMS {
                let mut x = 0u32;
                let mut b = 0;
                while b < 4 {
                    if n & (1 << b) != 0 {
                        // This nibble holds reversed bits 32 - 4(k + 1) + b.
                        let reversed_bit = 32 - 4 * (k + 1) + b;
                        x ^= DIRECTIONS[d][31 - reversed_bit].reverse_bits();
                    }
                    b += 1;
                }
                t[k][n][d] = x;
                d += 1;
            }
            n += 1;
        }
        k += 1;
    }
    t
};

/// Laine and Karras' hash in Vegdahl's form, on a bit-reversed value: each
/// bit is flipped by a function of the bits below it (a nested uniform
/// scramble of the unreversed value).
#[inline(always)]
pub fn scramble_reversed(mut x: u32, seed: u32) -> u32 {
    x ^= x.wrapping_mul(0x3d20_adea);
    x = x.wrapping_add(seed);
    x = x.wrapping_mul((seed >> 16) | 1);
    x ^= x.wrapping_mul(0x0552_6c56);
    x ^= x.wrapping_mul(0x53a2_2864);
    x
}

/// A nested uniform scramble of `x` with `seed`.
#[inline]
pub fn nested_uniform_scramble(x: u32, seed: u32) -> u32 {
    scramble_reversed(x.reverse_bits(), seed).reverse_bits()
}

/// The seed of one pixel for a render's `seed`.
#[inline]
pub fn pixel_seed(x: u32, y: u32, seed: u32) -> u32 {
    mix32(x.wrapping_mul(0x9e37_79b9) ^ mix32(y ^ mix32(seed ^ 0x2545_f491)))
}

/// The seeds of dimension set `set` of a pixel: the index shuffle's, then
/// one per dimension.
#[inline]
pub fn set_seeds(pixel_seed: u32, set: u32) -> [u32; 1 + SET_DIMS] {
    let base = mix32(pixel_seed ^ mix32(set.wrapping_add(0x68e3_1da4)));
    std::array::from_fn(|i| mix32(base.wrapping_add((i as u32).wrapping_mul(0x85eb_ca6b))))
}

/// The reversed index of sample `index`, shuffled with `seed`, to the
/// [`INDEX_BITS`] that the tables cover.
#[inline(always)]
fn shuffled(reversed_index: u32, seed: u32) -> u32 {
    scramble_reversed(reversed_index, seed) & !((1u32 << (32 - INDEX_BITS)) - 1)
}

/// The bit-reversed Sobol point (dimensions 0 to 3) of a reversed index.
#[inline(always)]
fn reversed_point(r: u32) -> [u32; SET_DIMS] {
    let mut p = [0u32; SET_DIMS];
    for (k, table) in NIBBLES.iter().enumerate() {
        let n = (r >> (32 - 4 * (k as u32 + 1))) & 15;
        let row = &table[n as usize];
        for d in 0..SET_DIMS {
            p[d] ^= row[d];
        }
    }
    p
}

/// Sample `index` of a dimension set with `seeds` ([`set_seeds`]), as four
/// 32-bit fractions. `reversed_index` is `index.reverse_bits()`, shared by
/// the sets of one sample.
#[inline(always)]
pub fn sample_set(reversed_index: u32, seeds: &[u32; 1 + SET_DIMS]) -> [u32; SET_DIMS] {
    let p = reversed_point(shuffled(reversed_index, seeds[0]));
    std::array::from_fn(|d| scramble_reversed(p[d], seeds[1 + d]).reverse_bits())
}

/// A bounce's seeds: the index shuffles of its two sets, then the eight
/// dimensions' scrambles, in the order [`sample_bounce`] reads them.
pub type BounceSeeds = [u32; 2 + 2 * SET_DIMS];

/// The seeds of bounce `bounce` of a pixel: its sets are `1 + 2 bounce`
/// and `2 + 2 bounce` (set 0 is the camera's).
#[inline]
pub fn bounce_seeds(pixel_seed: u32, bounce: u32) -> BounceSeeds {
    let (a, b) = (set_seeds(pixel_seed, 1 + 2 * bounce), set_seeds(pixel_seed, 2 + 2 * bounce));
    let mut s = [0u32; 2 + 2 * SET_DIMS];
    s[0] = a[0];
    s[1] = b[0];
    s[2..2 + SET_DIMS].copy_from_slice(&a[1..]);
    s[2 + SET_DIMS..].copy_from_slice(&b[1..]);
    s
}

/// A bounce's eight dimensions (its two sets, one after the other), as
/// 32-bit fractions. Written as loops over the eight lanes, each step one
/// operation per lane, so that the scrambles, reversals and table XORs run
/// as vector instructions.
#[inline(always)]
pub fn sample_bounce(reversed_index: u32, seeds: &BounceSeeds) -> [u32; 2 * SET_DIMS] {
    let (ra, rb) = (shuffled(reversed_index, seeds[0]), shuffled(reversed_index, seeds[1]));
    let mut points = [0u32; 2 * SET_DIMS];
    for (k, table) in NIBBLES.iter().enumerate() {
        let shift = 32 - 4 * (k as u32 + 1);
        let (a, b) = (&table[((ra >> shift) & 15) as usize], &table[((rb >> shift) & 15) as usize]);
        for d in 0..SET_DIMS {
            points[d] ^= a[d];
            points[SET_DIMS + d] ^= b[d];
        }
    }
    let mut out = [0u32; 2 * SET_DIMS];
    for i in 0..2 * SET_DIMS {
        out[i] = scramble_reversed(points[i], seeds[2 + i]).reverse_bits();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unscrambled Sobol point of `index` by the definition.
    fn sobol4(index: u32) -> [u32; SET_DIMS] {
        std::array::from_fn(|d| (0..32).filter(|&j| index >> j & 1 != 0).fold(0, |x, j| x ^ DIRECTIONS[d][j]))
    }

    #[test]
    fn directions_are_joe_kuo() {
        use ::sobol::params::JoeKuoD6;
        let params = JoeKuoD6::standard();
        for (d, directions) in DIRECTIONS.iter().enumerate().skip(1) {
            let row = &params.dim_params[d - 1];
            let v = crate::sobol::direction_numbers(row.m.len() as u32, row.a, &row.m).unwrap();
            assert_eq!(&v, directions, "dimension {d}");
        }
        assert_eq!(crate::sobol::van_der_corput_directions(), DIRECTIONS[0]);
    }

    #[test]
    fn tables_give_the_sobol_points() {
        let mut rng = crate::sampling::XorShift64(7);
        for _ in 0..10_000 {
            let index = rng.next_u64() as u32 & ((1 << INDEX_BITS) - 1);
            let p = reversed_point(index.reverse_bits());
            assert_eq!(p.map(u32::reverse_bits), sobol4(index), "index {index}");
        }
    }

    #[test]
    fn the_scramble_is_nested_uniform() {
        // A bijection that keeps every dyadic interval together: values
        // agreeing in their top k bits map to values agreeing in their top k.
        let seed = 0x1234_5678;
        let mut rng = crate::sampling::XorShift64(3);
        for _ in 0..10_000 {
            let (x, y) = (rng.next_u64() as u32, rng.next_u64() as u32);
            let k = (x ^ y).leading_zeros();
            let (sx, sy) = (nested_uniform_scramble(x, seed), nested_uniform_scramble(y, seed));
            assert!((sx ^ sy).leading_zeros() >= k.min(31), "{x:08x} {y:08x}");
            assert_eq!((sx ^ sy).leading_zeros(), k, "the first differing bit stays the first");
        }
    }

    /// Whether the points, as pairs of dimensions (a, b), fill every
    /// elementary interval of volume 2^-m exactly once.
    fn is_net(points: &[[u32; SET_DIMS]], a: usize, b: usize, m: u32) -> bool {
        (0..=m).all(|k| {
            let mut hit = vec![false; 1 << m];
            points.iter().all(|p| {
                let x = p[a].checked_shr(32 - k).unwrap_or(0);
                let y = p[b].checked_shr(32 - (m - k)).unwrap_or(0);
                let cell = ((x << (m - k)) | y) as usize;
                !std::mem::replace(&mut hit[cell], true)
            })
        })
    }

    /// The scrambled points of one set keep the Sobol points' nets: every
    /// prefix of 2^m samples is a (0, m, 2)-net in dimensions (0, 1), for
    /// every pixel seed; dimensions (2, 3) are stratified in each alone.
    #[test]
    fn scrambled_prefixes_are_nets() {
        for pixel in 0..8 {
            let seeds = set_seeds(pixel_seed(pixel, 3 * pixel, 11), 5);
            for m in 0..=10u32 {
                let points: Vec<_> = (0..1u32 << m).map(|i| sample_set(i.reverse_bits(), &seeds)).collect();
                assert!(is_net(&points, 0, 1, m), "pixel {pixel}, 2^{m} samples, dimensions 0 and 1");
                for d in 0..SET_DIMS {
                    // Each dimension alone: one point in each 2^-m interval.
                    let mut cells: Vec<u32> = points.iter().map(|p| p[d].checked_shr(32 - m).unwrap_or(0)).collect();
                    cells.sort_unstable();
                    cells.dedup();
                    assert_eq!(cells.len(), 1 << m, "pixel {pixel}, dimension {d}, 2^{m}");
                }
            }
        }
    }

    /// A bounce's two sets pair well where it matters: (BSDF u, v) and
    /// (light u, v) are each nets; a sample count that is no power of two
    /// is a union of nets (64 + 32 + 4), so 100 samples put one to three
    /// in each of 64 cells, never none.
    #[test]
    fn bounce_pairs_are_nets_at_any_count() {
        let p = pixel_seed(17, 4, 0);
        let (a, b) = (set_seeds(p, 1), set_seeds(p, 2));
        let seeds = bounce_seeds(p, 0);
        let points: Vec<[u32; 8]> = (0..256u32).map(|i| sample_bounce(i.reverse_bits(), &seeds)).collect();
        let bsdf: Vec<[u32; 4]> = points.iter().map(|s| [s[0], s[1], 0, 0]).collect();
        let light: Vec<[u32; 4]> = points.iter().map(|s| [s[4], s[5], 0, 0]).collect();
        assert!(is_net(&bsdf, 0, 1, 8) && is_net(&light, 0, 1, 8));
        // The first 100: nets of 64, 32 and 4: each of 64 cells holds 1 to 3.
        let mut count = vec![0u32; 64];
        for s in &points[..100] {
            count[((s[0] >> 29) << 3 | s[1] >> 29) as usize] += 1;
        }
        assert!(count.iter().all(|&c| (1..=3).contains(&c)), "{count:?}");
        // The two sets of a bounce are `sample_set`'s.
        assert_eq!(points[9][..4], sample_set(9u32.reverse_bits(), &a));
        assert_eq!(points[9][4..], sample_set(9u32.reverse_bits(), &b));
    }

    /// Different pixels and different sets are decorrelated: the sample
    /// correlation of a dimension between neighbouring pixels, and between
    /// a bounce's BSDF direction and the next bounce's, is that of
    /// independent numbers (|r| < 4 / sqrt(n)).
    #[test]
    fn pixels_and_sets_are_decorrelated() {
        let n = 4096u32;
        let unit = |u: u32| u as f64 / 4_294_967_296.0 - 0.5;
        let corr = |xs: &[f64], ys: &[f64]| {
            let (sxy, sxx, syy) =
                xs.iter().zip(ys).fold((0.0, 0.0, 0.0), |(a, b, c), (x, y)| (a + x * y, b + x * x, c + y * y));
            sxy / (sxx * syy).sqrt()
        };
        let bound = 4.0 / (n as f64).sqrt();
        for (p, q) in [((0, 0), (1, 0)), ((5, 9), (5, 10)), ((100, 3), (101, 4))] {
            let (a, b) = (set_seeds(pixel_seed(p.0, p.1, 0), 1), set_seeds(pixel_seed(q.0, q.1, 0), 1));
            let xs: Vec<f64> = (0..n).map(|i| unit(sample_set(i.reverse_bits(), &a)[0])).collect();
            let ys: Vec<f64> = (0..n).map(|i| unit(sample_set(i.reverse_bits(), &b)[0])).collect();
            assert!(corr(&xs, &ys).abs() < bound, "pixels {p:?} {q:?}: r = {}", corr(&xs, &ys));
        }
        let s = pixel_seed(3, 3, 0);
        for (set_a, set_b) in [(1, 3), (1, 2), (0, 1)] {
            let (a, b) = (set_seeds(s, set_a), set_seeds(s, set_b));
            for d in 0..2 {
                let xs: Vec<f64> = (0..n).map(|i| unit(sample_set(i.reverse_bits(), &a)[d])).collect();
                let ys: Vec<f64> = (0..n).map(|i| unit(sample_set(i.reverse_bits(), &b)[d])).collect();
                assert!(corr(&xs, &ys).abs() < bound, "sets {set_a}, {set_b}, dimension {d}");
            }
        }
    }

    #[test]
    fn samples_are_a_function_of_their_arguments() {
        let seeds = set_seeds(pixel_seed(8, 9, 1), 7);
        let first = sample_set(1234u32.reverse_bits(), &seeds);
        assert_eq!(sample_set(1234u32.reverse_bits(), &seeds), first);
        assert_ne!(sample_set(1234u32.reverse_bits(), &set_seeds(pixel_seed(8, 9, 2), 7)), first, "the render seed");
        assert_ne!(sample_set(1235u32.reverse_bits(), &seeds), first);
    }
}
