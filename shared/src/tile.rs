//! Rectangles of pixels: the unit of work every device is handed, and what
//! the offload protocol's `TRACE` command carries. Pure data: no threads,
//! no I/O. Tested below and by the scheduler's coverage tests
//! (`host/src/render/scheduler.rs`).

/// A rectangle of pixels: columns `x..x + w`, rows `y..y + h`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Tile {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
}

impl Tile {
    pub fn pixels(&self) -> u64 {
        self.w as u64 * self.h as u64
    }

    /// Cut this rectangle into pieces of at most `tw x th`, in scanline order.
    pub fn split(&self, tw: u32, th: u32) -> Vec<Tile> {
        let (tw, th) = (tw.max(1), th.max(1));
        let mut out = Vec::with_capacity((self.w.div_ceil(tw) * self.h.div_ceil(th)) as usize);
        for y in (self.y..self.y + self.h).step_by(th as usize) {
            for x in (self.x..self.x + self.w).step_by(tw as usize) {
                out.push(Tile { x, y, w: tw.min(self.x + self.w - x), h: th.min(self.y + self.h - y) });
            }
        }
        out
    }

    /// Whether the two rectangles share a pixel.
    pub fn overlaps(&self, b: &Tile) -> bool {
        self.x < b.x + b.w && b.x < self.x + self.w && self.y < b.y + b.h && b.y < self.y + self.h
    }

    /// Whether the rectangle is non-empty and lies inside a `width x height`
    /// image (computed without overflow for any field values).
    pub fn inside(&self, width: u32, height: u32) -> bool {
        self.w > 0
            && self.h > 0
            && self.x as u64 + self.w as u64 <= width as u64
            && self.y as u64 + self.h as u64 <= height as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_covers_every_pixel_once() {
        let frame = Tile { x: 0, y: 0, w: 37, h: 23 };
        for (tw, th) in [(1, 1), (8, 8), (16, 5), (37, 23), (64, 64)] {
            let mut count = vec![0u8; 37 * 23];
            for t in frame.split(tw, th) {
                assert!(t.w <= tw && t.h <= th && t.w > 0 && t.h > 0);
                for y in t.y..t.y + t.h {
                    for x in t.x..t.x + t.w {
                        count[(y * 37 + x) as usize] += 1;
                    }
                }
            }
            assert!(count.iter().all(|&c| c == 1), "tile {tw}x{th}");
        }
    }

    #[test]
    fn inside_and_overlaps() {
        let t = Tile { x: 4, y: 4, w: 4, h: 4 };
        assert!(t.inside(8, 8) && !t.inside(7, 8) && !t.inside(8, 7));
        assert!(!Tile { w: 0, ..t }.inside(8, 8));
        assert!(!Tile { x: u32::MAX, y: 0, w: 2, h: 1 }.inside(u32::MAX, 1));
        assert!(t.overlaps(&Tile { x: 7, y: 7, w: 1, h: 1 }));
        assert!(!t.overlaps(&Tile { x: 8, y: 4, w: 1, h: 1 }));
    }
}
