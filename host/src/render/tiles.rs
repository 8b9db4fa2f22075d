//! The order in which a frame's tiles enter the work queue: centre-out (as
//! Cycles does), scanline, or along a Hilbert curve. Tested below.

use phitrace_shared::tile::Tile;

/// The order in which tiles enter the queue.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum TileOrder {
    /// From the centre of the image outwards, as Cycles does.
    #[default]
    #[value(alias = "center-out", alias = "centre", alias = "center")]
    CentreOut,
    /// Rows from the top, left to right.
    Scanline,
    /// Along a Hilbert curve over the tile grid (neighbouring tiles close in time).
    Hilbert,
}

/// Position of grid cell (x, y) along a Hilbert curve covering a 2^k grid.
fn hilbert_index(n: u32, mut x: u32, mut y: u32) -> u64 {
    let mut d = 0u64;
    let mut s = n / 2;
    while s > 0 {
        let rx = u32::from(x & s > 0);
        let ry = u32::from(y & s > 0);
        d += s as u64 * s as u64 * ((3 * rx) ^ ry) as u64;
        if ry == 0 {
            if rx == 1 {
                x = n - 1 - x;
                y = n - 1 - y;
            }
            std::mem::swap(&mut x, &mut y);
        }
        s /= 2;
    }
    d
}

/// The frame's tiles in `order`.
pub fn ordered_tiles(frame: &Tile, tile: (u32, u32), order: TileOrder) -> Vec<Tile> {
    let mut tiles = frame.split(tile.0, tile.1);
    let (tw, th) = (tile.0.max(1), tile.1.max(1));
    match order {
        TileOrder::Scanline => {}
        TileOrder::CentreOut => {
            let (cx, cy) = (frame.w as f64 / 2.0, frame.h as f64 / 2.0);
            let dist = |t: &Tile| {
                let (x, y) = (t.x as f64 + t.w as f64 / 2.0 - cx, t.y as f64 + t.h as f64 / 2.0 - cy);
                x * x + y * y
            };
            tiles.sort_by(|a, b| dist(a).total_cmp(&dist(b)));
        }
        TileOrder::Hilbert => {
            let side = frame.w.div_ceil(tw).max(frame.h.div_ceil(th)).next_power_of_two();
            tiles.sort_by_key(|t| hilbert_index(side, t.x / tw, t.y / th));
        }
    }
    tiles
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hilbert_order_visits_neighbours() {
        let frame = Tile { x: 0, y: 0, w: 64, h: 64 };
        let tiles = ordered_tiles(&frame, (8, 8), TileOrder::Hilbert);
        assert_eq!(tiles.len(), 64);
        for pair in tiles.windows(2) {
            let d = pair[0].x.abs_diff(pair[1].x) + pair[0].y.abs_diff(pair[1].y);
            assert_eq!(d, 8, "{:?} -> {:?} are not neighbours", pair[0], pair[1]);
        }
        let centre = ordered_tiles(&frame, (8, 8), TileOrder::CentreOut);
        assert!(centre[0].x >= 24 && centre[0].x <= 32 && centre[0].y >= 24 && centre[0].y <= 32);
    }
}
