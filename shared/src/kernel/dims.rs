//! The random numbers of one pixel sample, a bounce's eight dimensions at a
//! time ([`SampleDims`]), from the render's sampler:
//!
//! - Owen-scrambled Sobol (`crate::owen`, the default): the camera's four
//!   dimensions are one set of four, a bounce's eight two sets, each with
//!   its own index shuffle and scrambles; in a render that is not adaptive
//!   and whose count has a near-square factorization, the subpixel
//!   position comes from that count's multi-jittered pattern instead
//!   (`crate::cmj`; samples past the count keep the sequence's);
//! - the paper's Sobol with a Cranley-Patterson rotation per pixel
//!   (`crate::sobol`): the point read from the arena's points table (or
//!   computed past it) and shifted.
//!
//! [`PixelShifts`] keeps a pixel's per-dimension constants (the rotation's
//! shifts, or the scrambles' seeds), the camera's at once and a bounce's on
//! its first use. A sample's numbers are a function of the pixel, the
//! sample index, the dimension and the seed only: nothing here may depend
//! on the thread, the order of samples or which pixels share a cache.
//! `crate::sobol` and `crate::owen` test the points; `tests/kernel.rs`
//! renders with and without the points table and compares the bits, and
//! `tests/golden.rs` keeps the paper's sampler's images.

use crate::layout::{sampler_kind, KernelGlobals};
use crate::{cmj, owen, sobol};
use std::cell::Cell;

/// Random numbers of one pixel sample, taken a bounce's dimensions at a time.
pub(super) struct SampleDims<'a> {
    directions: &'a [u32],
    /// The point's row of the arena's points table; empty past the table
    /// (the paper's sampler).
    row: &'a [u32],
    shifts: &'a PixelShifts,
    index: u32,
    /// `index` bit-reversed (the Owen sampler's index shuffles start there).
    reversed: u32,
}

/// Bounces whose Cranley-Patterson shifts are cached per pixel.
const CACHED_BOUNCES: usize = 15;

/// The dimensions of one bounce.
pub(super) const BOUNCE_DIMS: usize = sobol::DIMS_PER_BOUNCE as usize;

/// The first dimension of bounce `bounce`.
#[inline(always)]
fn bounce_base(bounce: u32) -> u32 {
    sobol::DIMS_BASE + sobol::DIMS_PER_BOUNCE * bounce
}

/// One set of the Owen sampler's seeds: the index shuffle's, then one per
/// dimension.
type SetSeeds = [u32; 1 + owen::SET_DIMS];

/// A pixel's per-dimension constants, kept for all its samples: the
/// camera's at once, a bounce's on its first use. For the paper's sampler
/// they are the Cranley-Patterson shifts (exactly `sobol::dimension_shift`),
/// for the Owen sampler the seeds of the camera's set and of a bounce's two
/// sets (exactly `owen::set_seeds`).
pub(crate) struct PixelShifts {
    sampler: Cell<u32>,
    pixel_hash: Cell<u32>,
    camera: Cell<[u32; sobol::DIMS_BASE as usize]>,
    camera_seeds: Cell<SetSeeds>,
    /// The pixel's pattern of subpixel positions (of `cmj::grid` of the
    /// render's count; the Owen sampler, renders that are not adaptive),
    /// and its last batch of points with the first sample's index (samples
    /// start in order, so each batch is made once).
    pattern: Cell<Option<cmj::Pattern>>,
    batch: Cell<(u32, [[u32; 2]; cmj::BATCH])>,
    /// Bit `b` set when `bounces[b]` holds bounce `b`'s constants.
    filled: Cell<u32>,
    bounces: [Cell<BounceConstants>; CACHED_BOUNCES],
}

/// A bounce's constants: the paper's sampler's eight shifts (the first
/// eight words), or the Owen sampler's seeds (`owen::BounceSeeds`).
type BounceConstants = owen::BounceSeeds;

const _: () = assert!(BOUNCE_DIMS <= 2 + 2 * owen::SET_DIMS);

impl PixelShifts {
    /// The constants of pixel `(x, y)` for the render of `kg`.
    pub(crate) fn new(kg: &KernelGlobals<'_>, x: u32, y: u32) -> PixelShifts {
        let shifts = PixelShifts {
            sampler: Cell::new(0),
            pixel_hash: Cell::new(0),
            camera: Cell::new([0; sobol::DIMS_BASE as usize]),
            camera_seeds: Cell::new([0; 1 + owen::SET_DIMS]),
            pattern: Cell::new(None),
            batch: Cell::new((u32::MAX, [[0; 2]; cmj::BATCH])),
            filled: Cell::new(0),
            bounces: [const { Cell::new([0; 2 + 2 * owen::SET_DIMS]) }; CACHED_BOUNCES],
        };
        shifts.reset(kg, x, y);
        shifts
    }

    /// Make these the constants of pixel `(x, y)` (no sample may still read
    /// the old ones).
    pub(super) fn reset(&self, kg: &KernelGlobals<'_>, x: u32, y: u32) {
        let integ = &kg.integrator[0];
        self.sampler.set(integ.sampler);
        self.filled.set(0);
        self.pattern.set(None);
        self.batch.set((u32::MAX, [[0; 2]; cmj::BATCH]));
        if integ.sampler == sampler_kind::SOBOL_OWEN {
            let seed = owen::pixel_seed(x, y, integ.seed);
            let seeds = owen::set_seeds(seed, 0);
            self.pixel_hash.set(seed);
            self.camera_seeds.set(seeds);
            // Adaptive pixels stop early: they keep the sequence, whose
            // every prefix of 2^k samples is a net.
            let fixed = integ.adaptive_threshold <= 0.0;
            self.pattern.set(cmj::grid(integ.pixel_samples).filter(|_| fixed).map(|g| cmj::Pattern::new(g, seeds[1])));
        } else {
            let hash = sobol::pixel_hash(x, y, integ.seed);
            self.pixel_hash.set(hash);
            self.camera.set(std::array::from_fn(|d| sobol::dimension_shift(hash, d as u32)));
        }
    }

    /// Bounce `bounce`'s constants.
    #[inline(always)]
    fn bounce(&self, bounce: u32) -> BounceConstants {
        match self.bounces.get(bounce as usize) {
            Some(cached) if self.filled.get() & (1 << bounce) != 0 => cached.get(),
            _ => self.fill(bounce),
        }
    }

    /// [`PixelShifts::bounce`] on a bounce's first use in the pixel (or
    /// past the cache): the constants computed, and cached where they fit.
    #[cold]
    #[inline(never)]
    fn fill(&self, bounce: u32) -> BounceConstants {
        let key = self.pixel_hash.get();
        let mut constants = [0; 2 + 2 * owen::SET_DIMS];
        if self.sampler.get() == sampler_kind::SOBOL_OWEN {
            constants = owen::bounce_seeds(key, bounce);
        } else {
            let first = bounce_base(bounce);
            for (i, c) in constants[..BOUNCE_DIMS].iter_mut().enumerate() {
                *c = sobol::dimension_shift(key, first + i as u32);
            }
        }
        if let Some(cached) = self.bounces.get(bounce as usize) {
            cached.set(constants);
            self.filled.set(self.filled.get() | 1 << bounce);
        }
        constants
    }

    /// Sample `s`'s subpixel position from the pixel's pattern, where it
    /// has one and places `s`.
    #[inline(always)]
    fn pattern_point(&self, s: u32) -> Option<[u32; 2]> {
        let pattern = self.pattern.get().filter(|p| s < p.count())?;
        let first = s - s % cmj::BATCH as u32;
        let (cached, mut points) = self.batch.get();
        if cached != first {
            points = pattern.points(first);
            self.batch.set((first, points));
        }
        Some(points[(s - first) as usize])
    }
}

impl SampleDims<'_> {
    /// The unshifted points of dimensions `first..first + N`: a slice of the
    /// table's row, or computed past it.
    #[inline(always)]
    fn points<const N: usize>(&self, first: u32) -> [u32; N] {
        let tabulated = self.row.get(first as usize..first as usize + N).and_then(|p| <[u32; N]>::try_from(p).ok());
        tabulated
            .unwrap_or_else(|| std::array::from_fn(|i| sobol::sobol(self.directions, self.index, first + i as u32)))
    }

    /// The shifted points in [0, 1), all lanes at once (integer additions
    /// and exact conversions: the values of one dimension at a time).
    #[inline(always)]
    fn unit<const N: usize>(points: [u32; N], shifts: [u32; N]) -> [f32; N] {
        let mut out = [0.0; N];
        for i in 0..N {
            out[i] = sobol::to_unit(points[i].wrapping_add(shifts[i]));
        }
        out
    }

    /// 32-bit fractions in [0, 1), lane by lane.
    #[inline(always)]
    fn unit_of<const N: usize>(points: [u32; N]) -> [f32; N] {
        let mut out = [0.0; N];
        for i in 0..N {
            out[i] = sobol::to_unit(points[i]);
        }
        out
    }

    /// The camera's dimensions: subpixel position, then lens position.
    #[inline(always)]
    pub(super) fn camera(&self) -> [f32; sobol::DIMS_BASE as usize] {
        if self.shifts.sampler.get() == sampler_kind::SOBOL_OWEN {
            let seeds = self.shifts.camera_seeds.get();
            let mut points = owen::sample_set(self.reversed, &seeds);
            if let Some(position) = self.shifts.pattern_point(self.index) {
                // The subpixel position from the count's own pattern.
                [points[0], points[1]] = position;
            }
            return Self::unit_of(points);
        }
        Self::unit(self.points(0), self.shifts.camera.get())
    }

    /// Bounce `bounce`'s dimensions (indexed by `sobol::BSDF_U` and the like).
    #[inline(always)]
    pub(super) fn bounce(&self, bounce: u32) -> [f32; BOUNCE_DIMS] {
        let c = self.shifts.bounce(bounce);
        if self.shifts.sampler.get() == sampler_kind::SOBOL_OWEN {
            return Self::unit_of(owen::sample_bounce(self.reversed, &c));
        }
        Self::unit(self.points(bounce_base(bounce)), c[..BOUNCE_DIMS].try_into().expect("eight shifts"))
    }
}

impl<'a> SampleDims<'a> {
    #[inline(always)]
    pub(super) fn new(kg: &KernelGlobals<'a>, index: u32, shifts: &'a PixelShifts) -> SampleDims<'a> {
        let integ = &kg.integrator[0];
        let width = integ.sobol_dimensions as usize;
        let row = if index < integ.sobol_points {
            kg.sobol_points.get(index as usize * width..(index as usize + 1) * width).unwrap_or_default()
        } else {
            &[]
        };
        SampleDims { directions: kg.sobol_directions, row, shifts, index, reversed: index.reverse_bits() }
    }
}
