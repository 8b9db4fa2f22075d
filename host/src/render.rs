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
use crate::offload::{Coprocessor, CoprocessorConfig, Counters, OffloadError, Ticket};
use phitrace_shared::arena::decode;
use phitrace_shared::film::PixelAccum;
use phitrace_shared::kernel::path_trace;
use phitrace_shared::{ArenaError, KernelGlobals};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Barrier, Mutex};
use std::time::Instant;
use thiserror::Error;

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
                out.push(Tile { x, y, w: tw.min(self.x + self.w - x), h: th.min(self.y + self.h - y) });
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
        Film { width, height, pixels: vec![PixelAccum::default(); width as usize * height as usize] }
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

    /// Mean radiance per pixel, linear RGBA f32, rows from the top.
    pub fn to_rgba(&self) -> Vec<[f32; 4]> {
        self.pixels.iter().map(PixelAccum::mean).collect()
    }
}

/// How coprocessors are started for `mic` devices.
#[derive(Clone, Debug, Default)]
pub struct CoprocessorOptions {
    /// The `phitrace` executable to start; default: this executable.
    pub program: Option<PathBuf>,
    /// Cores given to each coprocessor; default: the machine's cores shared out.
    pub cores: Option<usize>,
    /// Threads of each coprocessor; default: 4 per core, as on the Xeon Phi.
    pub threads: Option<usize>,
}

/// Tiles each coprocessor controller keeps in flight, so the coprocessor
/// never waits for the host between tiles.
pub const MIC_QUEUE_DEPTH: usize = 3;

#[derive(Debug, Error)]
pub enum RenderError {
    #[error("the arena does not decode: {0}")]
    Arena(#[from] ArenaError),
    #[error(transparent)]
    Offload(#[from] OffloadError),
}

/// How a frame is cut up and scheduled.
#[derive(Clone, Debug)]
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
    pub coprocessor: CoprocessorOptions,
}

impl RenderOptions {
    /// Defaults for everything but the device and the sample count.
    pub fn new(device: DeviceSpec, samples: u32) -> RenderOptions {
        RenderOptions {
            device,
            samples,
            tile: (64, 64),
            subtile: (32, 32),
            passes: 1,
            pin: true,
            coprocessor: CoprocessorOptions::default(),
        }
    }
}

/// What one controller (a `cpu` thread or an `omp` group) did.
#[derive(Clone, Debug, Default)]
pub struct DeviceStats {
    pub name: String,
    /// Logical CPUs the device's threads were pinned to (empty: not pinned).
    pub cores: Vec<usize>,
    /// What a coprocessor's runtime copied and ran.
    pub offload: Option<Counters>,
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
    (0..passes).map(|p| (samples * p / passes, samples * (p + 1) / passes)).collect()
}

/// Render the whole frame of `arena` with the device in `opts`. The host
/// renders from a decoded view of the arena; a `mic` device copies the
/// arena to its coprocessors once and renders every tile there.
pub fn render(arena: &[u8], opts: &RenderOptions, progress: &Progress) -> Result<(Film, RenderStats), RenderError> {
    let kg = decode(arena)?;
    if let DeviceSpec::Mic { count } = opts.device {
        return render_mic(arena, &kg, count, opts, progress);
    }
    Ok(render_host(&kg, opts, progress))
}

/// Share `cores` out among `count` coprocessors, `per` each (default: all
/// of them evenly, at least one each).
pub fn coprocessor_cores(cores: &[usize], count: usize, per: Option<usize>) -> Vec<Vec<usize>> {
    if cores.is_empty() {
        return vec![Vec::new(); count];
    }
    let per = per.unwrap_or((cores.len() / count.max(1)).max(1)).max(1);
    (0..count).map(|k| (0..per).map(|i| cores[(k * per + i) % cores.len()]).collect()).collect()
}

fn render_mic(
    arena: &[u8],
    kg: &KernelGlobals<'_>,
    count: u32,
    opts: &RenderOptions,
    progress: &Progress,
) -> Result<(Film, RenderStats), RenderError> {
    let cam = &kg.camera[0];
    let frame = Tile { x: 0, y: 0, w: cam.width, h: cam.height };
    let tiles = frame.split(opts.tile.0, opts.tile.1);
    let items: Vec<(Tile, u32, u32)> = pass_ranges(opts.samples, opts.passes)
        .into_iter()
        .flat_map(|(s0, s1)| tiles.iter().map(move |t| (*t, s0, s1)))
        .collect();
    let all_cores: Vec<usize> = if opts.pin {
        core_affinity::get_core_ids().unwrap_or_default().iter().map(|c| c.id).collect()
    } else {
        Vec::new()
    };
    let assignment = coprocessor_cores(&all_cores, count as usize, opts.coprocessor.cores);
    let film = Mutex::new(Film::new(cam.width, cam.height));
    let next = AtomicUsize::new(0);
    let start = Instant::now();
    let results: Vec<Result<DeviceStats, OffloadError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = assignment
            .iter()
            .enumerate()
            .map(|(k, cores)| {
                let ncores = cores.len().max(opts.coprocessor.cores.unwrap_or(1));
                let config = CoprocessorConfig {
                    program: opts.coprocessor.program.clone().unwrap_or_else(|| CoprocessorConfig::default().program),
                    cores: cores.clone(),
                    threads: opts.coprocessor.threads.unwrap_or(4 * ncores),
                    name: format!("mic{k}"),
                };
                let (items, next, film) = (&items, &next, &film);
                scope.spawn(move || mic_controller(&config, arena, items, next, film, progress))
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("coprocessor controller panicked")).collect()
    });
    let mut devices = Vec::new();
    for r in results {
        devices.push(r?);
    }
    let seconds = start.elapsed().as_secs_f64();
    let film = film.into_inner().unwrap();
    let samples = film.pixels.len() as u64 * opts.samples as u64;
    Ok((film, RenderStats { seconds, samples, devices, pinned: !all_cores.is_empty() }))
}

/// One coprocessor's controller: start it, copy the arena once, then keep
/// [`MIC_QUEUE_DEPTH`] tiles in flight until the work runs out.
fn mic_controller(
    config: &CoprocessorConfig,
    arena: &[u8],
    items: &[(Tile, u32, u32)],
    next: &AtomicUsize,
    film: &Mutex<Film>,
    progress: &Progress,
) -> Result<DeviceStats, OffloadError> {
    let mut cop = Coprocessor::spawn(config)?;
    cop.alloc_kg(arena)?;
    let mut st = DeviceStats {
        name: config.name.clone(),
        threads: cop.threads() as u32,
        cores: config.cores.clone(),
        ..Default::default()
    };
    let mut in_flight: VecDeque<(Ticket, usize)> = VecDeque::new();
    let collect =
        |cop: &mut Coprocessor, st: &mut DeviceStats, (ticket, i): (Ticket, usize)| -> Result<(), OffloadError> {
            let (tile, s0, s1) = items[i];
            let px = cop.wait(ticket)?;
            film.lock().unwrap().merge_tile(&tile, &px);
            let samples = tile.pixels() * (s1 - s0) as u64;
            st.tiles += 1;
            st.pixels += tile.pixels();
            st.samples += samples;
            progress.samples_done.fetch_add(samples, Ordering::Relaxed);
            Ok(())
        };
    loop {
        while in_flight.len() < MIC_QUEUE_DEPTH {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(&(tile, s0, s1)) = items.get(i) else { break };
            // The same tile of a later pass waits for the earlier one.
            while in_flight.iter().any(|&(_, j)| tiles_overlap(&items[j].0, &tile)) {
                let oldest = in_flight.pop_front().unwrap();
                collect(&mut cop, &mut st, oldest)?;
            }
            in_flight.push_back((cop.path_trace(tile, s0, s1)?, i));
        }
        let Some(oldest) = in_flight.pop_front() else { break };
        collect(&mut cop, &mut st, oldest)?;
    }
    cop.free_kg()?;
    let counters = cop.counters();
    st.busy_seconds = counters.busy_seconds;
    st.offload = Some(counters);
    Ok(st)
}

fn tiles_overlap(a: &Tile, b: &Tile) -> bool {
    a.x < b.x + b.w && b.x < a.x + a.w && a.y < b.y + b.h && b.y < a.y + a.h
}

/// Render with the host's own threads (`cpu` and `omp` devices).
fn render_host(kg: &KernelGlobals<'_>, opts: &RenderOptions, progress: &Progress) -> (Film, RenderStats) {
    let cam = &kg.camera[0];
    let frame = Tile { x: 0, y: 0, w: cam.width, h: cam.height };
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
                                cores: if pinned { vec![cores[t as usize].id] } else { Vec::new() },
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
                                progress.samples_done.fetch_add(tile.pixels() * (s1 - s0) as u64, Ordering::Relaxed);
                            }
                            st
                        })
                    })
                    .collect();
                workers.into_iter().map(|w| w.join().expect("render thread panicked")).collect()
            }),
            DeviceSpec::Mic { .. } => unreachable!("mic devices are rendered by render_mic"),
            DeviceSpec::Omp { threads, controllers } => std::thread::scope(|scope| {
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
                                                core_affinity::set_for_current(cores[(g * threads + t) as usize]);
                                            }
                                            ctx.run(t, kg, tiles, next, film, opts.subtile, (s0, s1), progress)
                                        })
                                    })
                                    .collect();
                                let busy: Vec<f64> =
                                    members.into_iter().map(|m| m.join().expect("render thread panicked")).collect();
                                let (tiles_done, pixels) = *ctx.done.lock().unwrap();
                                DeviceStats {
                                    name: format!("omp{g}"),
                                    threads,
                                    cores: if pinned {
                                        (0..threads).map(|t| cores[(g * threads + t) as usize].id).collect()
                                    } else {
                                        Vec::new()
                                    },
                                    offload: None,
                                    tiles: tiles_done,
                                    pixels,
                                    samples: pixels * (s1 - s0) as u64,
                                    busy_seconds: busy.iter().sum::<f64>() / threads as f64,
                                }
                            })
                        })
                    })
                    .collect();
                groups.into_iter().map(|g| g.join().expect("render controller panicked")).collect()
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
    (film, RenderStats { seconds, samples, devices, pinned })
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
        subtile: (u32, u32),
        (s0, s1): (u32, u32),
        progress: &Progress,
    ) -> f64 {
        let mut busy = 0.0;
        loop {
            // Member 0 is the controller: it takes the next tile for the group.
            if t == 0 {
                self.subtile.store(0, Ordering::Relaxed);
                self.tile.store(next.fetch_add(1, Ordering::Relaxed), Ordering::Relaxed);
            }
            self.barrier.wait();
            let Some(tile) = tiles.get(self.tile.load(Ordering::Relaxed)) else {
                break;
            };
            let subtiles = tile.split(subtile.0, subtile.1);
            loop {
                let i = self.subtile.fetch_add(1, Ordering::Relaxed);
                let Some(sub) = subtiles.get(i) else { break };
                let t0 = Instant::now();
                let px = render_tile(kg, sub, s0, s1);
                film.lock().unwrap().merge_tile(sub, &px);
                busy += t0.elapsed().as_secs_f64();
                progress.samples_done.fetch_add(sub.pixels() * (s1 - s0) as u64, Ordering::Relaxed);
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
    fn pass_ranges_partition_the_samples() {
        assert_eq!(pass_ranges(10, 4), vec![(0, 2), (2, 5), (5, 7), (7, 10)]);
        assert_eq!(pass_ranges(3, 8), vec![(0, 1), (1, 2), (2, 3)]);
        assert_eq!(pass_ranges(5, 0), vec![(0, 5)]);
    }
}
