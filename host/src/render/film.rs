//! The film: the frame's fixed-point pixel sums, and which controller
//! rendered each pixel (for tile maps). Units merge in any order to the
//! same bits (`phitrace_shared::film`). Tested by every bit-identity test
//! of devices and splits (`tests/devices.rs`, `tests/hybrid.rs`).

use super::schedule::Unit;
use phitrace_shared::film::PixelAccum;
use phitrace_shared::tile::Tile;
use std::collections::HashMap;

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
        merge_rows(&mut self.pixels, self.width as usize, tile.x as usize, tile.y as usize, tile.w as usize, pixels);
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

/// The film and, per pixel, which controller gave it the most samples in
/// one unit. A worker rank of a distributed render keeps no film: each
/// unit's pixels are *staged* apart until they are sent to the frame's owner.
pub(crate) struct Output {
    pub(crate) film: Film,
    pub(crate) owner: Vec<(u16, u32)>,
    staged: Option<HashMap<usize, Vec<PixelAccum>>>,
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
        Ok(Output { film, owner, staged: None })
    }

    /// No film: every unit's pixels kept apart until [`Output::take_staged`].
    pub(crate) fn staged() -> Output {
        Output { film: Film::new(0, 0), owner: Vec::new(), staged: Some(HashMap::new()) }
    }

    /// Merge the pixels of `part` (all of unit `i`'s tile, or a piece of it)
    /// rendered by controller `device`.
    pub(crate) fn merge(&mut self, device: usize, i: usize, unit: &Unit, part: &Tile, px: &[PixelAccum]) {
        if let Some(staged) = &mut self.staged {
            let t = unit.tile;
            let buf = staged.entry(i).or_insert_with(|| vec![PixelAccum::default(); t.pixels() as usize]);
            merge_rows(buf, t.w as usize, (part.x - t.x) as usize, (part.y - t.y) as usize, part.w as usize, px);
            return;
        }
        self.film.merge_tile(part, px);
        let n = unit.end - unit.start;
        let w = self.film.width as usize;
        for y in part.y..part.y + part.h {
            let row = y as usize * w;
            for o in &mut self.owner[row + part.x as usize..row + (part.x + part.w) as usize] {
                if n > o.1 || (n == o.1 && (device as u16) < o.0) {
                    *o = (device as u16, n);
                }
            }
        }
    }

    /// The staged pixels of unit `i`, now removed (all zero if none were merged).
    pub(crate) fn take_staged(&mut self, i: usize, unit: &Unit) -> Vec<PixelAccum> {
        let staged = self.staged.as_mut().and_then(|s| s.remove(&i));
        staged.unwrap_or_else(|| vec![PixelAccum::default(); unit.tile.pixels() as usize])
    }
}

/// Merge `px` (rows of `w` pixels) into `dst` (rows of `dst_w`) at `(x, y)`.
fn merge_rows(dst: &mut [PixelAccum], dst_w: usize, x: usize, y: usize, w: usize, px: &[PixelAccum]) {
    for (row, src) in px.chunks_exact(w.max(1)).enumerate() {
        let start = (y + row) * dst_w + x;
        for (d, s) in dst[start..start + w].iter_mut().zip(src) {
            d.merge(s);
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
