//! The random numbers of one pixel sample: the Sobol point of the sample
//! index, a bounce's eight dimensions at a time, read from the arena's
//! points table (or computed past it) and shifted by the pixel's
//! Cranley-Patterson rotation ([`SampleDims`]); and the per-pixel cache of
//! those shifts ([`PixelShifts`]), filled on a bounce's first use.
//!
//! A sample's numbers are a function of the pixel, the sample index, the
//! dimension and the seed only: nothing here may depend on the thread, the
//! order of samples or which pixels share a cache. `crate::sobol` tests the
//! points and shifts; `tests/kernel.rs` renders with and without the points
//! table and compares the bits.

use crate::layout::KernelGlobals;
use crate::sobol;
use std::cell::Cell;

/// Random numbers of one pixel sample: dimension `d` of Sobol point `index`,
/// rotated by the pixel's hash, taken a bounce's dimensions at a time.
pub(super) struct SampleDims<'a> {
    directions: &'a [u32],
    /// The point's row of the arena's points table; empty past the table.
    row: &'a [u32],
    shifts: &'a PixelShifts,
    index: u32,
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

/// A pixel's Cranley-Patterson shifts: the camera's at once, a bounce's on
/// its first use, kept for all the pixel's samples (the shift depends on the
/// pixel and dimension only, so the values are exactly those of
/// `sobol::dimension_shift`).
pub(crate) struct PixelShifts {
    pixel_hash: Cell<u32>,
    camera: Cell<[u32; sobol::DIMS_BASE as usize]>,
    /// Bit `b` set when `bounces[b]` holds bounce `b`'s shifts.
    filled: Cell<u32>,
    bounces: [Cell<[u32; BOUNCE_DIMS]>; CACHED_BOUNCES],
}

impl PixelShifts {
    pub(crate) fn new(pixel_hash: u32) -> PixelShifts {
        let shifts = PixelShifts {
            pixel_hash: Cell::new(0),
            camera: Cell::new([0; sobol::DIMS_BASE as usize]),
            filled: Cell::new(0),
            bounces: [const { Cell::new([0; BOUNCE_DIMS]) }; CACHED_BOUNCES],
        };
        shifts.reset(pixel_hash);
        shifts
    }

    /// Make these the shifts of another pixel (no sample may still read
    /// the old ones).
    pub(super) fn reset(&self, pixel_hash: u32) {
        self.pixel_hash.set(pixel_hash);
        self.camera.set(std::array::from_fn(|d| sobol::dimension_shift(pixel_hash, d as u32)));
        self.filled.set(0);
    }

    /// The shifts of bounce `bounce`'s dimensions.
    #[inline(always)]
    fn bounce(&self, bounce: u32) -> [u32; BOUNCE_DIMS] {
        match self.bounces.get(bounce as usize) {
            Some(cached) if self.filled.get() & (1 << bounce) != 0 => cached.get(),
            _ => self.fill(bounce),
        }
    }

    /// [`PixelShifts::bounce`] on a bounce's first use in the pixel (or
    /// past the cache): the shifts computed, and cached where they fit.
    #[cold]
    #[inline(never)]
    fn fill(&self, bounce: u32) -> [u32; BOUNCE_DIMS] {
        let first = bounce_base(bounce);
        let shifts = std::array::from_fn(|i| sobol::dimension_shift(self.pixel_hash.get(), first + i as u32));
        if let Some(cached) = self.bounces.get(bounce as usize) {
            cached.set(shifts);
            self.filled.set(self.filled.get() | 1 << bounce);
        }
        shifts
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

    /// The camera's dimensions: subpixel position, then lens position.
    #[inline(always)]
    pub(super) fn camera(&self) -> [f32; sobol::DIMS_BASE as usize] {
        Self::unit(self.points(0), self.shifts.camera.get())
    }

    /// Bounce `bounce`'s dimensions (indexed by `sobol::BSDF_U` and the like).
    #[inline(always)]
    pub(super) fn bounce(&self, bounce: u32) -> [f32; BOUNCE_DIMS] {
        Self::unit(self.points(bounce_base(bounce)), self.shifts.bounce(bounce))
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
        SampleDims { directions: kg.sobol_directions, row, shifts, index }
    }
}
