//! Correlated multi-jittered points for a known sample count (A. Kensler,
//! "Correlated Multi-Jittered Sampling", Pixar technical memo 13-01, 2013):
//! the default sampler's subpixel positions when a render's count `n` has a
//! near-square factorization `columns x rows` ([`grid`]).
//!
//! The `n` points of a pixel fill every cell of the `columns x rows` grid
//! once, and every one of the `n` columns and `n` rows of width `1 / n`
//! once: a jittered grid and a Latin hypercube at the same time, for
//! counts that are not powers of two (100, 200, 500). The prefix of a
//! Sobol sequence at such a count is a union of nets of unequal sizes
//! (100 = 64 + 32 + 4), whose light-edge pixels were 11% noisier on the
//! Cornell box than this pattern's. The points' order is shuffled, so any
//! sample is uniform in the pixel, and every quantity is an integer until
//! the last step: the same bits on every CPU.
//!
//! Kensler's permutation hash and jitter hash are used as published; the
//! points are formed in 32-bit fixed point from them.

/// The largest count whose grid the kernel looks for (the samples a pixel
/// can accumulate; the arena's validation refuses more).
pub const MAX_COUNT: u32 = 1 << 20;

/// The grid of a count: `(columns, rows)`, `columns x rows = n`, the most
/// nearly square factorization with `rows <= 4 columns`; `None` where the
/// sequence's points serve better or as well: powers of two that are not
/// squares (2, 8, 32, 128, ...: their Sobol prefix is a (0, m, 2)-net,
/// 7.6% less noisy than the 8 x 16 pattern at 128 on the Cornell box),
/// counts without such a factorization (primes, 2 x prime, ...) and 1.
pub fn grid(n: u32) -> Option<(u32, u32)> {
    if n < 2 || (n.is_power_of_two() && n.trailing_zeros() % 2 == 1) {
        return None;
    }
    let mut columns = n.isqrt();
    while n % columns != 0 {
        columns -= 1;
    }
    let rows = n / columns;
    (rows <= 4 * columns).then_some((columns, rows))
}

/// Kensler's permutation of `0..len` (len >= 1) of seed `p`: the image
/// of `i < len`. Cycle-walks a hash of the next power of two's range.
pub fn permute(mut i: u32, len: u32, p: u32) -> u32 {
    // The mask of the next power of two at or above `len`.
    let w = if len <= 1 { 0 } else { u32::MAX >> (len - 1).leading_zeros() };
    loop {
        i ^= p;
        i = i.wrapping_mul(0xe170_893d);
        i ^= p >> 16;
        i ^= (i & w) >> 4;
        i ^= p >> 8;
        i = i.wrapping_mul(0x0929_eb3f);
        i ^= p >> 23;
        i ^= (i & w) >> 1;
        i = i.wrapping_mul(1 | p >> 27);
        i = i.wrapping_mul(0x6935_fa69);
        i ^= (i & w) >> 11;
        i = i.wrapping_mul(0x74dc_b303);
        i ^= (i & w) >> 2;
        i = i.wrapping_mul(0x9e50_1cc3);
        i ^= (i & w) >> 2;
        i = i.wrapping_mul(0xc860_a3df);
        i &= w;
        i ^= i >> 5;
        if i < len {
            return (i.wrapping_add(p)) % len;
        }
    }
}

/// Kensler's jitter hash: 32 random bits of `i` and `seed`.
fn jitter(mut i: u32, seed: u32) -> u32 {
    i ^= seed;
    i ^= i >> 17;
    i ^= i >> 10;
    i = i.wrapping_mul(0xb365_34e5);
    i ^= i >> 12;
    i ^= i >> 21;
    i = i.wrapping_mul(0x93fc_4795);
    i ^= 0xdf6e_307f;
    i ^= i >> 17;
    i.wrapping_mul(1 | seed >> 18)
}

/// Point `s` (below `columns x rows`) of the pattern of seed `seed`, as
/// two 32-bit fractions of [0, 1).
pub fn point(s: u32, (columns, rows): (u32, u32), seed: u32) -> [u32; 2] {
    let n = columns * rows;
    let s = permute(s, n, seed.wrapping_mul(0x5163_3e2d));
    let (col, row) = (s % columns, s / columns);
    // The columns' and the rows' offsets are one permutation each (the
    // correlated form): the pattern is a Latin hypercube as well.
    let sx = permute(col, columns, seed.wrapping_mul(0xa511_e9b3));
    let sy = permute(row, rows, seed.wrapping_mul(0x63d8_3595));
    let (jx, jy) = (jitter(s, seed.wrapping_mul(0xa399_d265)), jitter(s, seed.wrapping_mul(0x711a_d6a5)));
    // x = (col + (sy + jx) / rows) / columns, y = (row + (sx + jy) / columns) / rows,
    // in 32-bit fixed point: below 2^32, since col rows + sy < n.
    let fixed = |stratum: u32, j: u32| (((u64::from(stratum) << 32) | u64::from(j)) / u64::from(n)) as u32;
    [fixed(col * rows + sy, jx), fixed(row * columns + sx, jy)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_is_the_most_square_factorization() {
        assert_eq!(grid(100), Some((10, 10)));
        assert_eq!(grid(200), Some((10, 20)));
        assert_eq!(grid(500), Some((20, 25)));
        assert_eq!(grid(64), Some((8, 8)));
        assert_eq!(grid(16), Some((4, 4)));
        assert_eq!(grid(24), Some((4, 6)));
        assert_eq!(grid(12), Some((3, 4)));
        for n in [0, 1, 2, 8, 32, 128, 512, 101, 997, 2 * 101, 3 * 41] {
            assert_eq!(grid(n), None, "{n}");
        }
    }

    #[test]
    fn permute_is_a_permutation() {
        for len in [1, 2, 3, 7, 10, 16, 100, 210, 1000] {
            for seed in [0, 1, 0xdead_beef, 0x1234_5678] {
                let mut seen = vec![false; len as usize];
                for i in 0..len {
                    let j = permute(i, len, seed);
                    assert!(j < len && !seen[j as usize], "len {len} seed {seed:#x}: {i} -> {j}");
                    seen[j as usize] = true;
                }
            }
        }
    }

    /// Every cell of the grid and every one of the `n` columns and rows of
    /// width `1 / n` holds exactly one point, for every seed.
    #[test]
    fn the_pattern_is_a_jittered_grid_and_a_latin_hypercube() {
        for n in [4, 12, 16, 36, 100, 200, 500] {
            let (columns, rows) = grid(n).expect("a grid");
            for seed in [0, 7, 0x9e37_79b9] {
                let (mut cells, mut xs, mut ys) = (vec![0; n as usize], vec![0; n as usize], vec![0; n as usize]);
                for s in 0..n {
                    let [x, y] = point(s, (columns, rows), seed);
                    let (fx, fy) = (x as u64, y as u64);
                    let cell = ((fy * rows as u64) >> 32) * columns as u64 + ((fx * columns as u64) >> 32);
                    cells[cell as usize] += 1;
                    xs[((fx * n as u64) >> 32) as usize] += 1;
                    ys[((fy * n as u64) >> 32) as usize] += 1;
                }
                for (what, counts) in [("cell", &cells), ("column", &xs), ("row", &ys)] {
                    assert!(
                        counts.iter().all(|&c| c == 1),
                        "n {n} seed {seed}: a {what} without one point: {counts:?}"
                    );
                }
            }
        }
    }

    /// Two pixels' patterns are independent: the points of one seed and of
    /// the next are uncorrelated in x (a sample correlation near 0).
    #[test]
    fn pixels_patterns_are_decorrelated() {
        let g = grid(100).expect("a grid");
        let unit = |v: u32| v as f64 / 4294967296.0 - 0.5;
        let (mut sum, mut count) = (0.0, 0.0);
        for seed in 0..200u32 {
            for s in 0..100 {
                let (a, b) = (point(s, g, seed)[0], point(s, g, seed + 1)[0]);
                sum += unit(a) * unit(b);
                count += 1.0;
            }
        }
        // Uncorrelated uniform points: mean 0, deviation 1/12 / sqrt(20,000) = 0.0006.
        let r = sum / count / (1.0 / 12.0);
        assert!(r.abs() < 0.03, "correlation {r}");
    }
}
