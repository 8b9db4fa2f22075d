//! The frame's work units and the tail split: every tile of every sample
//! pass, in tile order, with the last units cut finer (by pixels, then by
//! samples) so that no device idles while another finishes a big unit.
//! Tested below: every (pixel, sample) lies in exactly one unit, for every
//! order, tile size, pass count and controller count.

use super::options::RenderOptions;
use super::tiles::ordered_tiles;
use phitrace_shared::tile::Tile;

/// Each of the last units holds at most 1/(`TAIL_SHARE` x controllers) of
/// the frame. 16 left one device of `omp:1+mic` idle for up to 1/32 of the
/// frame at the end (efficiency 0.96 at tiles 32 to 128); 64 keeps that
/// below 1%, at a per-unit cost (a kernel call per pixel, a round trip per
/// coprocessor unit) that stays far below a unit's work.
pub const TAIL_SHARE: u64 = 64;

/// Tail units are split by pixels while the pieces keep at least this many
/// pixels (16x16), then by samples.
pub const MIN_SPLIT_PIXELS: u64 = 256;

/// One piece of work: samples `start..end` of the pixels of `tile`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Unit {
    pub tile: Tile,
    pub start: u32,
    pub end: u32,
}

impl Unit {
    pub fn samples(&self) -> u64 {
        self.tile.pixels() * (self.end - self.start) as u64
    }

    /// Four smaller units covering this one: by pixels (quarters) while each
    /// quarter keeps at least [`MIN_SPLIT_PIXELS`], else by samples when
    /// there are at least four and `whole_pixels` is false, else by pixels;
    /// `None` when it cannot shrink.
    /// Pixel quarters come first because they do not overlap (a coprocessor
    /// keeps several in flight only when they do not) and keep each pixel's
    /// samples in one kernel call (its per-pixel set-up is paid once).
    fn quarter(&self, whole_pixels: bool) -> Option<[Unit; 4]> {
        let t = self.tile;
        let n = self.end - self.start;
        let by_pixels = t.w >= 2 && t.h >= 2 && u64::from(t.w / 2) * u64::from(t.h / 2) >= MIN_SPLIT_PIXELS;
        if !by_pixels && n >= 4 && !whole_pixels {
            let r: [u32; 5] = std::array::from_fn(|i| self.start + n * i as u32 / 4);
            return Some(std::array::from_fn(|i| Unit { tile: self.tile, start: r[i], end: r[i + 1] }));
        }
        if t.w < 2 || t.h < 2 {
            return None;
        }
        let (hw, hh) = (t.w / 2, t.h / 2);
        let q = [
            Tile { x: t.x, y: t.y, w: hw, h: hh },
            Tile { x: t.x + hw, y: t.y, w: t.w - hw, h: hh },
            Tile { x: t.x, y: t.y + hh, w: hw, h: t.h - hh },
            Tile { x: t.x + hw, y: t.y + hh, w: t.w - hw, h: t.h - hh },
        ];
        Some(q.map(|tile| Unit { tile, ..*self }))
    }
}

/// Sample ranges of `passes` passes over `samples` samples.
pub fn pass_ranges(samples: u32, passes: u32) -> Vec<(u32, u32)> {
    let passes = passes.clamp(1, samples.max(1));
    (0..passes).map(|p| (samples * p / passes, samples * (p + 1) / passes)).collect()
}

/// The work units of a frame for `slots` controllers: every tile of every
/// pass in tile order; with `balance_tail`, the last `4 * slots` units are
/// quartered (by pixels, then samples: see `Unit::quarter`) until each holds at most
/// 1/([`TAIL_SHARE`] * slots) of the frame's samples: at the end a device
/// idles for at most one such unit while another finishes. With
/// `whole_pixels` (adaptive sampling, which decides from a pixel's samples
/// taken in one call) no unit holds only part of a pixel's samples.
pub fn plan_units(frame: &Tile, opts: &RenderOptions, slots: usize, whole_pixels: bool) -> Vec<Unit> {
    let tiles = ordered_tiles(frame, opts.tile, opts.tile_order);
    let mut units: Vec<Unit> = pass_ranges(opts.samples, opts.passes)
        .into_iter()
        .flat_map(|(start, end)| tiles.iter().map(move |&tile| Unit { tile, start, end }))
        .collect();
    if !opts.balance_tail || slots <= 1 && units.len() > 1 {
        return units;
    }
    let tail = 4 * slots;
    for _ in 0..8 {
        let cut = units.len().saturating_sub(tail);
        if units.len() >= 4 * slots
            && units[cut..].iter().all(|u| u.samples() * TAIL_SHARE * slots as u64 <= total(&units))
        {
            break;
        }
        let mut finer = Vec::with_capacity(tail * 4);
        let mut changed = false;
        for u in &units[cut..] {
            match u.quarter(whole_pixels) {
                Some(q) => {
                    finer.extend(q);
                    changed = true;
                }
                None => finer.push(*u),
            }
        }
        units.truncate(cut);
        units.extend(finer);
        if !changed {
            break;
        }
    }
    units
}

fn total(units: &[Unit]) -> u64 {
    units.iter().map(Unit::samples).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::tiles::TileOrder;

    #[test]
    fn pass_ranges_partition_the_samples() {
        assert_eq!(pass_ranges(10, 4), vec![(0, 2), (2, 5), (5, 7), (7, 10)]);
        assert_eq!(pass_ranges(3, 8), vec![(0, 1), (1, 2), (2, 3)]);
        assert_eq!(pass_ranges(5, 0), vec![(0, 5)]);
    }

    /// The last units are small enough that no device idles long at the end,
    /// and where tiles allow they are pixel pieces with all the samples:
    /// they do not overlap, so a coprocessor can hold several at once.
    #[test]
    fn tail_units_are_small_pixel_pieces() {
        let frame = Tile { x: 0, y: 0, w: 192, h: 192 };
        let slots = 2;
        for tile in [16, 64, 128, 192] {
            let mut opts = RenderOptions::new("cpu:1".parse().unwrap(), 32);
            opts.tile = (tile, tile);
            let units = plan_units(&frame, &opts, slots, false);
            let total: u64 = units.iter().map(Unit::samples).sum();
            let tail = &units[units.len() - 4 * slots..];
            for u in tail {
                assert!(u.samples() * TAIL_SHARE * slots as u64 <= total, "tile {tile}: {u:?} is too big");
            }
            if tile == 64 || tile == 128 {
                for (i, a) in tail.iter().enumerate() {
                    assert_eq!((a.start, a.end), (0, 32), "tile {tile}: {a:?} is split by samples");
                    assert!(a.tile.pixels() >= MIN_SPLIT_PIXELS, "tile {tile}: {a:?} is smaller than needed");
                    assert!(tail[i + 1..].iter().all(|b| !a.tile.overlaps(&b.tile)), "tile {tile}: tail units overlap");
                }
            }
        }
    }

    /// Every (pixel, sample) of the frame is in exactly one unit, for every
    /// tile order, tile size and controller count.
    #[test]
    fn units_cover_every_pixel_sample_once() {
        let frame = Tile { x: 0, y: 0, w: 45, h: 30 };
        for order in [TileOrder::CentreOut, TileOrder::Scanline, TileOrder::Hilbert] {
            for (tile, samples, passes, slots) in
                [(16, 8, 1, 3), (64, 3, 1, 16), (1024, 2, 2, 5), (7, 1, 1, 2), (45, 9, 3, 1)]
            {
                let mut opts = RenderOptions::new("cpu:1".parse().unwrap(), samples);
                (opts.tile, opts.passes, opts.tile_order) = ((tile, tile), passes, order);
                let units = plan_units(&frame, &opts, slots, false);
                let mut count = vec![0u32; (45 * 30 * samples) as usize];
                for u in &units {
                    for y in u.tile.y..u.tile.y + u.tile.h {
                        for x in u.tile.x..u.tile.x + u.tile.w {
                            for s in u.start..u.end {
                                count[((y * 45 + x) * samples + s) as usize] += 1;
                            }
                        }
                    }
                }
                assert!(count.iter().all(|&c| c == 1), "{order:?} tile {tile} spp {samples} slots {slots}");
                if slots > 1 {
                    assert!(
                        units.len() >= 4 * slots || units.iter().all(|u| u.quarter(false).is_none()),
                        "tail not cut"
                    );
                }
            }
        }
    }

    #[test]
    fn big_tiles_are_cut_so_no_core_idles() {
        // The paper's CPU16 with 1024x1024 tiles on 2048x2048: 4 tiles for 16 threads.
        let frame = Tile { x: 0, y: 0, w: 2048, h: 2048 };
        let opts = RenderOptions { tile: (1024, 1024), ..RenderOptions::new("cpu:16".parse().unwrap(), 256) };
        let units = plan_units(&frame, &opts, 16, false);
        assert!(units.len() >= 64, "{} units", units.len());
        let biggest = units.iter().map(Unit::samples).max().unwrap();
        assert!(biggest * 16 <= total(&units), "a unit holds more than 1/16 of the frame");
    }

    /// Adaptive renders get units of whole pixels (every sample of each),
    /// still cut finer at the tail.
    #[test]
    fn whole_pixel_units_keep_every_sample_together() {
        let frame = Tile { x: 0, y: 0, w: 40, h: 24 };
        for tile in [8, 16, 64] {
            let opts = RenderOptions { tile: (tile, tile), ..RenderOptions::new("cpu:2".parse().unwrap(), 64) };
            let units = plan_units(&frame, &opts, 2, true);
            assert!(units.iter().all(|u| (u.start, u.end) == (0, 64)), "tile {tile}: a unit splits samples");
            let pixels: u64 = units.iter().map(|u| u.tile.pixels()).sum();
            assert_eq!(pixels, 40 * 24, "tile {tile}");
            let finer = plan_units(&frame, &opts, 2, false);
            assert!(finer.iter().any(|u| u.end - u.start < 64), "tile {tile}: the test needs a sample split to avoid");
        }
    }
}
