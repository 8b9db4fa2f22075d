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
//! Kensler's permutation hash and jitter hash are used as published (but
//! for the permutation's offset, see [`Permutation`]); the points are
//! formed in 32-bit fixed point from them, eight at a time ([`BATCH`]).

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

/// One step of Kensler's cycle walk: his permutation hash of `i` within
/// the range of mask `w` (the next power of two's), for seed `p`.
#[inline(always)]
fn hash(mut i: u32, w: u32, p: u32) -> u32 {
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
    i ^ (i >> 5)
}

/// Kensler's permutation of `0..len` (`len >= 1`) for seed `p`: the image
/// of `i < len` is `(j + p mod len) mod len`, `j` the first value of the
/// walk `i, hash(i), hash(hash(i)), ...` after `i` that is below `len`.
/// (Kensler adds `p` in 32-bit arithmetic before the modulo, which maps two
/// values to one where the sum wraps, for `p` within `len` of 2^32.)
/// `p mod len` is worked out once, so that applying it takes no division.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Permutation {
    len: u32,
    /// The mask of the next power of two at or above `len`.
    w: u32,
    p: u32,
    p_mod: u32,
}

impl Permutation {
    fn new(len: u32, p: u32) -> Permutation {
        assert!(len >= 1, "a permutation of nothing");
        let w = if len <= 1 { 0 } else { u32::MAX >> (len - 1).leading_zeros() };
        Permutation { len, w, p, p_mod: p % len }
    }

    /// The image of `i < len`.
    #[inline(always)]
    #[cfg(test)]
    fn apply(&self, mut i: u32) -> u32 {
        loop {
            i = hash(i, self.w, self.p);
            if i < self.len {
                return self.offset(i);
            }
        }
    }

    /// The images of the lanes of `i` that are `active` (all bits set;
    /// each below `len`; the others' are 0), walked side by side: every
    /// lane takes each step, and keeps the first value below `len` it
    /// meets, until all have one. Conditions are masks (all bits or none),
    /// so that every step is a vector instruction.
    #[inline(always)]
    fn apply_lanes(&self, mut i: [u32; BATCH], active: [u32; BATCH]) -> [u32; BATCH] {
        let mut pending = active;
        let mut found = [0; BATCH];
        loop {
            for l in 0..BATCH {
                i[l] = hash(i[l], self.w, self.p);
                let take = mask(i[l] < self.len) & pending[l];
                found[l] = (i[l] & take) | (found[l] & !take);
                pending[l] &= !take;
            }
            if pending.iter().fold(0, |a, &p| a | p) == 0 {
                break;
            }
        }
        core::array::from_fn(|l| self.offset(found[l]) & active[l])
    }

    /// `(j + p mod len) mod len` for `j < len`: the sum is below `2 len`.
    #[inline(always)]
    fn offset(&self, j: u32) -> u32 {
        let a = j + self.p_mod;
        a - (self.len & mask(a >= self.len))
    }
}

/// All bits where `c` holds, none where it does not.
#[inline(always)]
fn mask(c: bool) -> u32 {
    0u32.wrapping_sub(u32::from(c))
}

/// `floor(q)` for `0 <= q < 2^32`, through a signed 32-bit conversion
/// (one vector instruction for four lanes with SSE2 or AVX, where an
/// unsigned one takes scalar code): `q - 2^31` truncated, less one where
/// truncation rounded a negative value up, and 2^31 added back.
#[inline(always)]
fn floor_u32(q: f64) -> u32 {
    let h = q - 2147483648.0;
    let k = h as i32;
    let k = k - i32::from(f64::from(k) > h);
    (k as u32) ^ 0x8000_0000
}

/// Kensler's jitter hash: 32 random bits of `i` and `seed`.
#[inline(always)]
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

/// Points a [`Pattern`] makes at once: consecutive samples, side by side,
/// so that the compiler turns each step into one vector instruction
/// (eight 32-bit lanes of AVX2). One point at a time spent most of its
/// time waiting on the permutations' chains of multiplications.
pub const BATCH: usize = 8;

/// The pattern of one pixel: its grid and the permutations and jitter
/// seeds of its seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pattern {
    columns: u32,
    rows: u32,
    /// The order of the samples, and one offset per column and per row.
    samples: Permutation,
    column_offsets: Permutation,
    row_offsets: Permutation,
    jitter_seeds: [u32; 2],
}

impl Pattern {
    /// The pattern of grid `(columns, rows)` ([`grid`]) for seed `seed`;
    /// at most [`MAX_COUNT`] cells (the points' divisions are exact up to it).
    pub fn new((columns, rows): (u32, u32), seed: u32) -> Pattern {
        assert!(u64::from(columns) * u64::from(rows) <= u64::from(MAX_COUNT), "a grid of {columns} x {rows}");
        Pattern {
            columns,
            rows,
            samples: Permutation::new(columns * rows, seed.wrapping_mul(0x5163_3e2d)),
            column_offsets: Permutation::new(columns, seed.wrapping_mul(0xa511_e9b3)),
            row_offsets: Permutation::new(rows, seed.wrapping_mul(0x63d8_3595)),
            jitter_seeds: [seed.wrapping_mul(0xa399_d265), seed.wrapping_mul(0x711a_d6a5)],
        }
    }

    /// The samples the pattern places: `columns x rows`.
    #[inline(always)]
    pub fn count(&self) -> u32 {
        self.columns * self.rows
    }

    /// Points `first..first + BATCH` as two 32-bit fractions of [0, 1)
    /// each; those at or past [`Pattern::count`] are zero.
    ///
    /// Point `s`: the shuffled sample `t` is in column `t mod columns` and
    /// row `t / columns` of the grid; its x is `(column + (offset of its
    /// row + jitter) / rows) / columns`, its y likewise, in 32-bit fixed
    /// point. The two divisions are done in f64, exactly: `t` is below
    /// 2^20, and the fixed-point numerator `stratum 2^32 + jitter` below
    /// 2^52, so both are exact in f64; a correctly rounded quotient of
    /// integers below 2^32 (`q + r / d`, `r < d <= 2^20`) is within 2^-21
    /// of it, and `q + 1` is at least 2^-20 away, so the truncation gives
    /// `q`.
    #[inline(always)]
    pub fn points(&self, first: u32) -> [[u32; 2]; BATCH] {
        let (columns, rows, n) = (self.columns, self.rows, self.count());
        let index: [u32; BATCH] = core::array::from_fn(|l| first.wrapping_add(l as u32));
        let active = index.map(|s| mask(s < n && s >= first));
        let t = self.samples.apply_lanes(index, active);
        let row = t.map(|t| floor_u32(f64::from(t) / f64::from(columns)));
        let column: [u32; BATCH] = core::array::from_fn(|l| t[l] - row[l] * columns);
        // The columns' and the rows' offsets are one permutation each (the
        // correlated form): the pattern is a Latin hypercube as well.
        let x_offset = self.row_offsets.apply_lanes(row, active);
        let y_offset = self.column_offsets.apply_lanes(column, active);
        let fixed = |stratum: u32, j: u32| floor_u32((f64::from(stratum) * 4294967296.0 + f64::from(j)) / f64::from(n));
        core::array::from_fn(|l| {
            let [jx, jy] = self.jitter_seeds.map(|seed| jitter(t[l], seed));
            let point = [fixed(column[l] * rows + x_offset[l], jx), fixed(row[l] * columns + y_offset[l], jy)];
            point.map(|c| c & active[l])
        })
    }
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

    /// Point `s` of the pattern, one at a time, with the integer divisions
    /// of the definition: what the batches must give.
    fn reference_point(s: u32, (columns, rows): (u32, u32), seed: u32) -> [u32; 2] {
        let n = columns * rows;
        let permute = |mut i: u32, len: u32, p: u32| {
            let w = if len <= 1 { 0 } else { u32::MAX >> (len - 1).leading_zeros() };
            loop {
                i = hash(i, w, p);
                if i < len {
                    return (i + p % len) % len;
                }
            }
        };
        let t = permute(s, n, seed.wrapping_mul(0x5163_3e2d));
        let (col, row) = (t % columns, t / columns);
        let sx = permute(col, columns, seed.wrapping_mul(0xa511_e9b3));
        let sy = permute(row, rows, seed.wrapping_mul(0x63d8_3595));
        let (jx, jy) = (jitter(t, seed.wrapping_mul(0xa399_d265)), jitter(t, seed.wrapping_mul(0x711a_d6a5)));
        let fixed = |stratum: u32, j: u32| (((u64::from(stratum) << 32) | u64::from(j)) / u64::from(n)) as u32;
        [fixed(col * rows + sy, jx), fixed(row * columns + sx, jy)]
    }

    /// Point `s` of the pattern of `grid` and `seed`, from its batch.
    fn point(s: u32, grid: (u32, u32), seed: u32) -> [u32; 2] {
        let first = s - s % BATCH as u32;
        Pattern::new(grid, seed).points(first)[(s - first) as usize]
    }

    /// The batches give the definition's points, to the bit, for grids
    /// from 1 x 2 to 1,024 x 1,024 and seeds from 0 to `u32::MAX`; past the
    /// count they are zero.
    #[test]
    fn batches_are_the_definition() {
        let grids =
            [(1, 2), (2, 3), (3, 6), (4, 4), (7, 9), (8, 8), (10, 10), (10, 20), (20, 25), (31, 33), (1024, 1024)];
        for g in grids {
            let n = g.0 * g.1;
            for seed in [0, 1, 77, 0x8000_0001, 0xdead_beef, u32::MAX] {
                let pattern = Pattern::new(g, seed);
                // Every point of small patterns; the first and last thousands of large ones.
                let firsts = (0..n.min(2048)).chain(n.saturating_sub(2048)..n).step_by(BATCH);
                for first in firsts.map(|s| s - s % BATCH as u32) {
                    let batch = pattern.points(first);
                    for (l, got) in batch.iter().enumerate() {
                        let s = first + l as u32;
                        let want = if s < n { reference_point(s, g, seed) } else { [0, 0] };
                        assert_eq!(*got, want, "grid {g:?} seed {seed:#x} sample {s}");
                    }
                }
            }
        }
        // A batch that would run past u32::MAX holds nothing.
        assert_eq!(Pattern::new((2, 2), 5).points(u32::MAX - 3), [[0, 0]; BATCH]);
    }

    /// `floor_u32` is the floor over its whole range: at and around every
    /// power of two, 2^31 and 2^32 - 1, and fractions between.
    #[test]
    fn floor_u32_is_the_floor() {
        let mut qs = vec![0.0, 0.25, 0.5, 0.999, 1.0, 4294967295.0, 4294967295.5, 4294967295.999];
        for e in 0..32 {
            let p = f64::from(1u32 << e);
            qs.extend([p - 0.5, p - 1e-6, p, p + 1e-6, p + 0.5]);
        }
        for q in qs.into_iter().filter(|q| (0.0..4294967296.0).contains(q)) {
            assert_eq!(floor_u32(q), q.floor() as u32, "{q}");
        }
    }

    /// The permutation and its lanes are bijections of `0..len` and agree.
    #[test]
    fn permutations_are_bijections() {
        for len in [1, 2, 3, 7, 10, 16, 100, 210, 1000] {
            for seed in [0, 1, 0xdead_beef, 0x1234_5678, u32::MAX] {
                let perm = Permutation::new(len, seed);
                let mut seen = vec![false; len as usize];
                for first in (0..len).step_by(BATCH) {
                    let index = core::array::from_fn(|l| first + l as u32);
                    let lanes = perm.apply_lanes(index, index.map(|i| mask(i < len)));
                    for (i, j) in index.into_iter().zip(lanes).filter(|&(i, _)| i < len) {
                        assert_eq!(j, perm.apply(i), "len {len} seed {seed:#x}: lane of {i}");
                        assert!(j < len && !seen[j as usize], "len {len} seed {seed:#x}: {i} -> {j}");
                        seen[j as usize] = true;
                    }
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
