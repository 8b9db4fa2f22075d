//! The film: the frame's fixed-point pixel sums, and which controller
//! rendered each pixel (for tile maps). Units merge in any order to the
//! same bits (`phitrace_shared::film`). Tested by every bit-identity test
//! of devices and splits (`tests/devices.rs`, `tests/hybrid.rs`).

use super::schedule::Unit;
use phitrace_shared::film::PixelAccum;
use phitrace_shared::tile::Tile;

/// The image being rendered: a fixed-point sum per pixel.
#[derive(Clone, Debug)]
pub struct Film {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<PixelAccum>,
}

impl Film {
    pub fn new(width: u32, height: u32) -> Film {
        Film { width, height, pixels: vec![PixelAccum::default(); width as usize * height as usize] }
    }

    /// [`Film::new`], or the bytes it needed when memory cannot hold it.
    pub fn try_new(width: u32, height: u32) -> Result<Film, u64> {
        Ok(Film { width, height, pixels: zeroed(width as usize * height as usize)? })
    }

    /// Add a rendered tile (its pixels in scanline order).
    pub fn merge_tile(&mut self, tile: &Tile, pixels: &[PixelAccum]) {
        for (row, src) in pixels.chunks_exact(tile.w as usize).enumerate() {
            let start = (tile.y as usize + row) * self.width as usize + tile.x as usize;
            for (dst, s) in self.pixels[start..start + tile.w as usize].iter_mut().zip(src) {
                dst.merge(s);
            }
        }
    }

    /// Samples taken, over all pixels (with adaptive sampling, fewer than
    /// pixels x samples per pixel).
    pub fn samples(&self) -> u64 {
        self.pixels.iter().map(|p| p.samples).sum()
    }

    /// Mean radiance per pixel, linear RGBA f32, rows from the top.
    pub fn to_rgba(&self) -> Vec<[f32; 4]> {
        self.pixels.iter().map(PixelAccum::mean).collect()
    }
}

/// The film and, per pixel, which controller gave it the most samples in one unit.
pub(crate) struct Output {
    pub(crate) film: Film,
    pub(crate) owner: Vec<(u16, u32)>,
}

impl Output {
    /// An empty film with no owners, or the bytes it needed when memory
    /// cannot hold it.
    pub(crate) fn new(width: u32, height: u32) -> Result<Output, u64> {
        let film = Film::try_new(width, height)?;
        let mut owner = Vec::new();
        let n = width as usize * height as usize;
        owner.try_reserve_exact(n).map_err(|_| (n * std::mem::size_of::<(u16, u32)>()) as u64)?;
        owner.resize(n, (u16::MAX, 0));
        Ok(Output { film, owner })
    }

    pub(crate) fn merge(&mut self, device: usize, unit: &Unit, px: &[PixelAccum]) {
        self.film.merge_tile(&unit.tile, px);
        let n = unit.end - unit.start;
        let w = self.film.width as usize;
        for y in unit.tile.y..unit.tile.y + unit.tile.h {
            let row = y as usize * w;
            for o in &mut self.owner[row + unit.tile.x as usize..row + (unit.tile.x + unit.tile.w) as usize] {
                if n > o.1 || (n == o.1 && (device as u16) < o.0) {
                    *o = (device as u16, n);
                }
            }
        }
    }
}

/// `n` default values, or the bytes they needed when memory cannot hold them.
fn zeroed<T: Default + Clone>(n: usize) -> Result<Vec<T>, u64> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| n as u64 * std::mem::size_of::<T>() as u64)?;
    v.resize(n, T::default());
    Ok(v)
}
