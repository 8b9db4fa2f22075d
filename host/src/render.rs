//! Host devices: tiles, sub-tiles, the film, and the `cpu` and `omp`
//! schedulers of the paper.
//!
//! The image of `width x height` pixels is cut into tiles; an `omp`
//! controller cuts its tile into sub-tiles. Work is taken dynamically from
//! atomic counters (a fixed tile list: the cheapest queue there is). Every
//! pixel value depends only on the scene, the settings, the pixel and the
//! sample range, and the film sums in fixed point, so the image is the same
//! bits for every device, thread count, tile size and pass split.

use crate::device::DeviceSpec;
use phitrace_shared::film::PixelAccum;
use phitrace_shared::kernel::path_trace;
use phitrace_shared::KernelGlobals;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Barrier, Mutex};
use std::time::Instant;

/// A rectangle of pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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
                out.push(Tile {
                    x,
                    y,
                    w: tw.min(self.x + self.w - x),
                    h: th.min(self.y + self.h - y),
                });
            }
        }
        out
    }
}

/// The image being rendered: a fixed-point sum per pixel.
#[derive(Clone, Debug)]
pub struct Film {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<PixelAccum>,
}

impl Film {
    pub fn new(width: u32, height: u32) -> Film {
        Film {
            width,
            height,
            pixels: vec![PixelAccum::default(); width as usize * height as usize],
        }
    }

    /// Add a rendered tile (its pixels in scanline order).
    pub fn merge_tile(&mut self, tile: &Tile, pixels: &[PixelAccum]) {
        for (row, src) in pixels.chunks_exact(tile.w as usize).enumerate() {
            let start = (tile.y as usize + row) * self.width as usize + tile.x as usize;
            for (dst, s) in self.pixels[start..start + tile.w as usize]
                .iter_mut()
                .zip(src)
            {
                dst.merge(s);
            }
        }
    }

    /// Mean radiance per pixel, linear RGBA f32, rows from the top.
    pub fn to_rgba(&self) -> Vec<[f32; 4]> {
        self.pixels.iter().map(PixelAccum::mean).collect()
    }
}

/// How a frame is cut up and scheduled.
#[derive(Clone, Copy, Debug)]
pub struct RenderOptions {
    pub device: DeviceSpec,
    pub samples: u32,
    /// Tile size `xt x yt`.
    pub tile: (u32, u32),
    /// Sub-tile size `xo x yo` for `omp` devices.
    pub subtile: (u32, u32),
    /// Render the samples in this many passes over the whole frame.
    pub passes: u32,
    /// Pin threads to cores when there are enough cores.
    pub pin: bool,
}

/// What one controller (a `cpu` thread or an `omp` group) did.
#[derive(Clone, Debug, Default)]
pub struct DeviceStats {
    pub name: String,
    pub threads: u32,
    pub tiles: u64,
    pub pixels: u64,
    pub samples: u64,
    pub busy_seconds: f64,
}

#[derive(Clone, Debug, Default)]
pub struct RenderStats {
    pub seconds: f64,
    pub samples: u64,
    pub devices: Vec<DeviceStats>,
    pub pinned: bool,
}

impl RenderStats {
    pub fn msamples_per_second(&self) -> f64 {
        self.samples as f64 / self.seconds.max(1e-9) / 1e6
    }
}

/// Progress shared with a reporter: camera samples finished so far.
#[derive(Debug, Default)]
pub struct Progress {
    pub samples_done: AtomicU64,
}

/// Render a tile's pixels for samples `start..end`, in scanline order.
pub fn render_tile(kg: &KernelGlobals<'_>, tile: &Tile, start: u32, end: u32) -> Vec<PixelAccum> {
    let mut out = vec![PixelAccum::default(); tile.pixels() as usize];
    for (i, acc) in out.iter_mut().enumerate() {
        let (dx, dy) = (i as u32 % tile.w, i as u32 / tile.w);
        path_trace(kg, tile.x + dx, tile.y + dy, start, end, acc);
    }
    out
}

/// Sample ranges of `passes` passes over `samples` samples.
pub fn pass_ranges(samples: u32, passes: u32) -> Vec<(u32, u32)> {
    let passes = passes.clamp(1, samples.max(1));
    (0..passes)
        .map(|p| (samples * p / passes, samples * (p + 1) / passes))
        .collect()
}

/// Render the whole frame with the host device in `opts`.
pub fn render(
    kg: &KernelGlobals<'_>,
    opts: &RenderOptions,
    progress: &Progress,
) -> (Film, RenderStats) {
    let cam = &kg.camera[0];
    let frame = Tile {
        x: 0,
        y: 0,
        w: cam.width,
        h: cam.height,
    };
    let tiles = frame.split(opts.tile.0, opts.tile.1);
    let cores = core_affinity::get_core_ids().unwrap_or_default();
    let pinned = opts.pin && cores.len() >= opts.device.threads() as usize;
    let film = Mutex::new(Film::new(cam.width, cam.height));
    let start = Instant::now();
    let mut devices = Vec::new();
    for (s0, s1) in pass_ranges(opts.samples, opts.passes) {
        let next = AtomicUsize::new(0);
        let pass_stats: Vec<DeviceStats> = match opts.device {
            DeviceSpec::Cpu { threads } => std::thread::scope(|scope| {
                let workers: Vec<_> = (0..threads)
                    .map(|t| {
                        let (tiles, next, film, cores) = (&tiles, &next, &film, &cores);
                        scope.spawn(move || {
                            if pinned {
                                core_affinity::set_for_current(cores[t as usize]);
                            }
                            let mut st = DeviceStats {
                                name: format!("cpu{t}"),
                                threads: 1,
                                ..Default::default()
                            };
                            loop {
                                let i = next.fetch_add(1, Ordering::Relaxed);
                                let Some(tile) = tiles.get(i) else { break };
                                let t0 = Instant::now();
                                let px = render_tile(kg, tile, s0, s1);
                                film.lock().unwrap().merge_tile(tile, &px);
                                st.busy_seconds += t0.elapsed().as_secs_f64();
                                st.tiles += 1;
                                st.pixels += tile.pixels();
                                st.samples += tile.pixels() * (s1 - s0) as u64;
                                progress
                                    .samples_done
                                    .fetch_add(tile.pixels() * (s1 - s0) as u64, Ordering::Relaxed);
                            }
                            st
                        })
                    })
                    .collect();
                workers
                    .into_iter()
                    .map(|w| w.join().expect("render thread panicked"))
                    .collect()
            }),
            DeviceSpec::Omp {
                threads,
                controllers,
            } => std::thread::scope(|scope| {
                let groups: Vec<_> = (0..controllers)
                    .map(|g| {
                        let ctx = OmpGroup::new(threads);
                        let (tiles, next, film, cores) = (&tiles, &next, &film, &cores);
                        scope.spawn(move || {
                            std::thread::scope(|inner| {
                                let ctx = &ctx;
                                let members: Vec<_> = (0..threads)
                                    .map(|t| {
                                        inner.spawn(move || {
                                            if pinned {
                                                core_affinity::set_for_current(
                                                    cores[(g * threads + t) as usize],
                                                );
                                            }
                                            ctx.run(
                                                t,
                                                kg,
                                                tiles,
                                                next,
                                                film,
                                                opts,
                                                (s0, s1),
                                                progress,
                                            )
                                        })
                                    })
                                    .collect();
                                let busy: Vec<f64> = members
                                    .into_iter()
                                    .map(|m| m.join().expect("render thread panicked"))
                                    .collect();
                                let (tiles_done, pixels) = *ctx.done.lock().unwrap();
                                DeviceStats {
                                    name: format!("omp{g}"),
                                    threads,
                                    tiles: tiles_done,
                                    pixels,
                                    samples: pixels * (s1 - s0) as u64,
                                    busy_seconds: busy.iter().sum::<f64>() / threads as f64,
                                }
                            })
                        })
                    })
                    .collect();
                groups
                    .into_iter()
                    .map(|g| g.join().expect("render controller panicked"))
                    .collect()
            }),
        };
        if devices.is_empty() {
            devices = pass_stats;
        } else {
            for (d, p) in devices.iter_mut().zip(pass_stats) {
                d.tiles += p.tiles;
                d.pixels += p.pixels;
                d.samples += p.samples;
                d.busy_seconds += p.busy_seconds;
            }
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let film = film.into_inner().unwrap();
    let samples = film.pixels.len() as u64 * opts.samples as u64;
    (
        film,
        RenderStats {
            seconds,
            samples,
            devices,
            pinned,
        },
    )
}

/// One `omp` controller: its threads render one tile at a time, taking the
/// tile's sub-tiles dynamically, one at a time, with a barrier between tiles
/// (the end of the paper's `#pragma omp parallel for`).
struct OmpGroup {
    barrier: Barrier,
    tile: AtomicUsize,
    subtile: AtomicUsize,
    /// Tiles and pixels finished by this controller.
    done: Mutex<(u64, u64)>,
}

impl OmpGroup {
    fn new(threads: u32) -> OmpGroup {
        OmpGroup {
            barrier: Barrier::new(threads as usize),
            tile: AtomicUsize::new(0),
            subtile: AtomicUsize::new(0),
            done: Mutex::new((0, 0)),
        }
    }

    /// The loop of member `t`; returns its busy seconds.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &self,
        t: u32,
        kg: &KernelGlobals<'_>,
        tiles: &[Tile],
        next: &AtomicUsize,
        film: &Mutex<Film>,
        opts: &RenderOptions,
        (s0, s1): (u32, u32),
        progress: &Progress,
    ) -> f64 {
        let mut busy = 0.0;
        loop {
            // Member 0 is the controller: it takes the next tile for the group.
            if t == 0 {
                self.subtile.store(0, Ordering::Relaxed);
                self.tile
                    .store(next.fetch_add(1, Ordering::Relaxed), Ordering::Relaxed);
            }
            self.barrier.wait();
            let Some(tile) = tiles.get(self.tile.load(Ordering::Relaxed)) else {
                break;
            };
            let subtiles = tile.split(opts.subtile.0, opts.subtile.1);
            loop {
                let i = self.subtile.fetch_add(1, Ordering::Relaxed);
                let Some(sub) = subtiles.get(i) else { break };
                let t0 = Instant::now();
                let px = render_tile(kg, sub, s0, s1);
                film.lock().unwrap().merge_tile(sub, &px);
                busy += t0.elapsed().as_secs_f64();
                progress
                    .samples_done
                    .fetch_add(sub.pixels() * (s1 - s0) as u64, Ordering::Relaxed);
            }
            if t == 0 {
                let mut d = self.done.lock().unwrap();
                d.0 += 1;
                d.1 += tile.pixels();
            }
            // Everyone is done with this tile before the controller moves on.
            self.barrier.wait();
        }
        busy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_covers_every_pixel_once() {
        let frame = Tile {
            x: 0,
            y: 0,
            w: 37,
            h: 23,
        };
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
    fn pass_ranges_partition_the_samples() {
        assert_eq!(pass_ranges(10, 4), vec![(0, 2), (2, 5), (5, 7), (7, 10)]);
        assert_eq!(pass_ranges(3, 8), vec![(0, 1), (1, 2), (2, 3)]);
        assert_eq!(pass_ranges(5, 0), vec![(0, 5)]);
    }
}
