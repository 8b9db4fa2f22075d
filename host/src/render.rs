//! Rendering a frame: tiles, the film, and the scheduler that drives every
//! device of a spec at once.
//!
//! The frame is cut into work units (a tile and a sample range) kept in one
//! shared queue. Every controller (each `cpu` thread, each `omp` group, each
//! coprocessor's host controller) takes the next unit when it is free, so
//! all devices work on different tiles at the same time. The last units are
//! cut finer, by samples or pixels, so that when the queue runs dry every
//! device is still busy with a small piece instead of waiting for one big
//! tile (no idle tail). Units a failed coprocessor had in flight go back to
//! the queue for the other devices.
//!
//! Every pixel value depends only on the scene, the settings, the pixel and
//! the sample range, and the film sums in fixed point, so the image is the
//! same bits for every spec, tile size, split and failure.

use crate::device::{Device, DeviceSpec};
use crate::offload::{Coprocessor, CoprocessorConfig, Counters, OffloadError, Ticket};
use phitrace_shared::arena::decode;
use phitrace_shared::film::PixelAccum;
use phitrace_shared::kernel::path_trace_row;
use phitrace_shared::{ArenaError, KernelGlobals};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Barrier, Mutex};
use std::time::{Duration, Instant};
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

    /// Whether the two rectangles share a pixel.
    pub fn overlaps(&self, b: &Tile) -> bool {
        self.x < b.x + b.w && b.x < self.x + self.w && self.y < b.y + b.h && b.y < self.y + self.h
    }
}

/// The order in which tiles enter the queue.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TileOrder {
    /// From the centre of the image outwards, as Cycles does.
    #[default]
    CentreOut,
    /// Rows from the top, left to right.
    Scanline,
    /// Along a Hilbert curve over the tile grid (neighbouring tiles close in time).
    Hilbert,
}

impl std::str::FromStr for TileOrder {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "centre" | "center" | "centre-out" | "center-out" => Ok(TileOrder::CentreOut),
            "scanline" => Ok(TileOrder::Scanline),
            "hilbert" => Ok(TileOrder::Hilbert),
            _ => Err(format!("tile order '{s}' is not one of centre-out, scanline, hilbert")),
        }
    }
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
    /// Cores given to each coprocessor; default: the cores the host threads leave, shared out.
    pub cores: Option<usize>,
    /// Threads of each coprocessor; default: 4 per core, as on the Xeon Phi.
    pub threads: Option<usize>,
}

/// Whether threads are pinned to cores.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Pin {
    /// Pin when the machine has a core for every host thread and coprocessor.
    #[default]
    Auto,
    /// Pin, and refuse a spec that needs more cores than the machine has.
    On,
    Off,
}

impl std::str::FromStr for Pin {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Pin::Auto),
            "on" | "yes" => Ok(Pin::On),
            "off" | "no" => Ok(Pin::Off),
            _ => Err(format!("pinning '{s}' is not one of auto, on, off")),
        }
    }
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
    #[error("device spec '{spec}' needs {needed} cores to pin every host thread and coprocessor, but this machine has {available} (use --pin auto or off to share cores)")]
    NotEnoughCores { spec: String, needed: usize, available: usize },
    #[error("every device failed, {missing} of {total} work units were not rendered: {reasons}")]
    AllDevicesFailed { missing: usize, total: usize, reasons: String },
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
    pub tile_order: TileOrder,
    pub pin: Pin,
    pub coprocessor: CoprocessorOptions,
    /// Cut the last units finer so that no device idles at the end.
    pub balance_tail: bool,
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
            tile_order: TileOrder::default(),
            pin: Pin::Auto,
            coprocessor: CoprocessorOptions::default(),
            balance_tail: true,
        }
    }
}

/// What kind of controller a device is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerKind {
    Cpu,
    Omp,
    Mic,
}

/// One controller of the schedule, with its threads and cores.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ControllerPlan {
    pub name: String,
    pub kind: ControllerKind,
    pub threads: u32,
    /// Logical CPUs its threads are pinned to (empty: not pinned).
    pub cores: Vec<usize>,
}

/// The controllers of `spec` on a machine with `machine_cores`: host
/// threads get the first cores, coprocessors share the rest.
pub fn plan_controllers(
    spec: &DeviceSpec,
    pin: Pin,
    cop: &CoprocessorOptions,
    machine_cores: &[usize],
) -> Result<Vec<ControllerPlan>, RenderError> {
    let host = spec.threads() as usize;
    let mics = spec.coprocessors() as usize;
    let needed = host + mics * cop.cores.unwrap_or(1).max(1);
    let left = machine_cores.len().saturating_sub(host);
    let per = cop.cores.unwrap_or((left / mics.max(1)).max(1)).max(1);
    // Auto pins the host threads when they fit, and the coprocessors too
    // when cores are left for all of them.
    let pin_cops = match pin {
        Pin::Off => false,
        Pin::Auto | Pin::On => needed <= machine_cores.len(),
    };
    let pinned = match pin {
        Pin::Off => false,
        Pin::Auto => host <= machine_cores.len(),
        Pin::On if needed <= machine_cores.len() => true,
        Pin::On => {
            return Err(RenderError::NotEnoughCores { spec: spec.to_string(), needed, available: machine_cores.len() });
        }
    };
    let mut next_core = 0usize;
    let mut take = |n: usize, pinned: bool| -> Vec<usize> {
        if !pinned {
            return Vec::new();
        }
        let c = machine_cores[next_core..next_core + n].to_vec();
        next_core += n;
        c
    };
    let mut plans = Vec::new();
    let (mut cpu, mut omp) = (0, 0);
    for part in &spec.parts {
        match *part {
            Device::Cpu { threads } => {
                for _ in 0..threads {
                    plans.push(ControllerPlan {
                        name: format!("cpu{cpu}"),
                        kind: ControllerKind::Cpu,
                        threads: 1,
                        cores: take(1, pinned),
                    });
                    cpu += 1;
                }
            }
            Device::Omp { threads, controllers } => {
                for _ in 0..controllers {
                    let cores = take(threads as usize, pinned);
                    plans.push(ControllerPlan { name: format!("omp{omp}"), kind: ControllerKind::Omp, threads, cores });
                    omp += 1;
                }
            }
            Device::Mic { .. } => {}
        }
    }
    // Coprocessors share what the host threads left (at least one core each).
    let nominal = if pin_cops { per } else { cop.cores.unwrap_or((left / mics.max(1)).max(1)) };
    let mut mic = 0;
    for part in &spec.parts {
        if let Device::Mic { count } = *part {
            for _ in 0..count {
                // Fits when pinned: `needed` counted `per` cores for each coprocessor.
                let cores = take(per, pin_cops);
                let threads = cop.threads.unwrap_or(4 * nominal.max(1)) as u32;
                plans.push(ControllerPlan { name: format!("mic{mic}"), kind: ControllerKind::Mic, threads, cores });
                mic += 1;
            }
        }
    }
    Ok(plans)
}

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
    /// there are at least four, else by pixels; `None` when it cannot shrink.
    /// Pixel quarters come first because they do not overlap (a coprocessor
    /// keeps several in flight only when they do not) and keep each pixel's
    /// samples in one kernel call (its per-pixel set-up is paid once).
    fn quarter(&self) -> Option<[Unit; 4]> {
        let t = self.tile;
        let n = self.end - self.start;
        let by_pixels = t.w >= 2 && t.h >= 2 && u64::from(t.w / 2) * u64::from(t.h / 2) >= MIN_SPLIT_PIXELS;
        if !by_pixels && n >= 4 {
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
/// idles for at most one such unit while another finishes.
pub fn plan_units(frame: &Tile, opts: &RenderOptions, slots: usize) -> Vec<Unit> {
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
            match u.quarter() {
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

/// The shared queue: a fixed unit list taken in order from an atomic
/// counter, plus units given back by a device that failed.
struct WorkQueue {
    units: Vec<Unit>,
    next: AtomicUsize,
    retry: Mutex<Vec<usize>>,
    completed: AtomicUsize,
    /// How often each unit was completed (exactly once, or the image is wrong).
    times_done: Vec<AtomicU32>,
    /// Controllers still able to take work.
    live: AtomicUsize,
}

impl WorkQueue {
    fn new(units: Vec<Unit>, controllers: usize) -> WorkQueue {
        let times_done = units.iter().map(|_| AtomicU32::new(0)).collect();
        WorkQueue {
            units,
            next: AtomicUsize::new(0),
            retry: Mutex::new(Vec::new()),
            completed: AtomicUsize::new(0),
            times_done,
            live: AtomicUsize::new(controllers),
        }
    }

    fn try_take(&self) -> Option<usize> {
        if let Some(i) = self.retry.lock().unwrap().pop() {
            return Some(i);
        }
        let i = self.next.fetch_add(1, Ordering::Relaxed);
        (i < self.units.len()).then_some(i)
    }

    /// The next unit, waiting while other devices still hold units that
    /// might come back; `None` when the frame is done (or nobody is left).
    fn take(&self) -> Option<usize> {
        loop {
            if let Some(i) = self.try_take() {
                return Some(i);
            }
            if self.completed.load(Ordering::Acquire) >= self.units.len() || self.live.load(Ordering::Acquire) == 0 {
                return None;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }

    fn complete(&self, i: usize) {
        self.times_done[i].fetch_add(1, Ordering::Relaxed);
        self.completed.fetch_add(1, Ordering::Release);
    }

    /// Units not taken by anyone yet (a hint: others may be taking them now).
    fn remaining(&self) -> usize {
        self.units.len().saturating_sub(self.next.load(Ordering::Relaxed)) + self.retry.lock().unwrap().len()
    }

    fn give_back(&self, units: impl IntoIterator<Item = usize>) {
        self.retry.lock().unwrap().extend(units);
    }
}

/// What one controller did.
#[derive(Clone, Debug, Default)]
pub struct DeviceStats {
    pub name: String,
    pub threads: u32,
    /// Logical CPUs the device's threads were pinned to (empty: not pinned).
    pub cores: Vec<usize>,
    /// Work units (tiles or pieces of tiles) completed.
    pub tiles: u64,
    pub pixels: u64,
    pub samples: u64,
    pub busy_seconds: f64,
    /// What a coprocessor's runtime copied and ran.
    pub offload: Option<Counters>,
    /// Why the device stopped early, if it did.
    pub failed: Option<String>,
}

#[derive(Clone, Debug, Default)]
pub struct RenderStats {
    pub seconds: f64,
    pub samples: u64,
    pub devices: Vec<DeviceStats>,
    pub pinned: bool,
    /// Work units of the frame, and how many were rendered more than once
    /// (never, unless something is wrong).
    pub units: usize,
    pub units_repeated: usize,
    /// Things the user should know (a coprocessor died and its work moved).
    pub warnings: Vec<String>,
}

impl RenderStats {
    pub fn msamples_per_second(&self) -> f64 {
        self.samples as f64 / self.seconds.max(1e-9) / 1e6
    }
}

/// Progress shared with a reporter: camera samples finished so far, in all
/// and per controller (in [`plan_controllers`] order).
#[derive(Debug, Default)]
pub struct Progress {
    pub samples_done: AtomicU64,
    pub per_device: Vec<AtomicU64>,
}

impl Progress {
    pub fn for_controllers(n: usize) -> Progress {
        Progress { samples_done: AtomicU64::new(0), per_device: (0..n).map(|_| AtomicU64::new(0)).collect() }
    }

    fn add(&self, device: usize, samples: u64) {
        self.samples_done.fetch_add(samples, Ordering::Relaxed);
        if let Some(d) = self.per_device.get(device) {
            d.fetch_add(samples, Ordering::Relaxed);
        }
    }
}

/// Render a tile's pixels for samples `start..end`, in scanline order, a
/// row at a time (the kernel keeps its lanes full across a row's pixels).
pub fn render_tile(kg: &KernelGlobals<'_>, tile: &Tile, start: u32, end: u32) -> Vec<PixelAccum> {
    let mut out = vec![PixelAccum::default(); tile.pixels() as usize];
    for (dy, row) in out.chunks_mut(tile.w.max(1) as usize).enumerate() {
        path_trace_row(kg, tile.x, tile.y + dy as u32, start, end, row);
    }
    out
}

/// The film and, per pixel, which controller gave it the most samples in one unit.
struct Output {
    film: Film,
    owner: Vec<(u16, u32)>,
}

impl Output {
    fn merge(&mut self, device: usize, unit: &Unit, px: &[PixelAccum]) {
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

/// A finished render: the film, per-pixel owners for a tile map, and figures.
pub struct Rendered {
    pub film: Film,
    /// Index into `stats.devices` of the controller that rendered the
    /// largest piece of each pixel.
    pub owner: Vec<u16>,
    pub stats: RenderStats,
}

/// Render the whole frame of `arena` with the devices in `opts`. Host
/// devices render from a decoded view of the arena; `mic` devices copy the
/// arena to their coprocessors once.
pub fn render(arena: &[u8], opts: &RenderOptions, progress: &Progress) -> Result<(Film, RenderStats), RenderError> {
    render_full(arena, opts, progress).map(|r| (r.film, r.stats))
}

/// [`render`], also returning who rendered each pixel.
pub fn render_full(arena: &[u8], opts: &RenderOptions, progress: &Progress) -> Result<Rendered, RenderError> {
    let kg = decode(arena)?;
    let cam = &kg.camera[0];
    let machine: Vec<usize> = core_affinity::get_core_ids().unwrap_or_default().iter().map(|c| c.id).collect();
    let plans = plan_controllers(&opts.device, opts.pin, &opts.coprocessor, &machine)?;
    let frame = Tile { x: 0, y: 0, w: cam.width, h: cam.height };
    let queue = WorkQueue::new(plan_units(&frame, opts, plans.len()), plans.len());
    let npx = cam.width as usize * cam.height as usize;
    let output = Mutex::new(Output { film: Film::new(cam.width, cam.height), owner: vec![(u16::MAX, 0); npx] });
    let start = Instant::now();
    let results: Vec<DeviceStats> = std::thread::scope(|scope| {
        let handles: Vec<_> = plans
            .iter()
            .enumerate()
            .map(|(d, plan)| {
                let ctx = Ctx { device: d, kg: &kg, queue: &queue, output: &output, progress };
                scope.spawn(move || match plan.kind {
                    ControllerKind::Cpu => cpu_controller(&ctx, plan),
                    ControllerKind::Omp => omp_controller(&ctx, plan, opts.subtile),
                    ControllerKind::Mic => mic_controller(&ctx, plan, opts, arena),
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("render controller panicked")).collect()
    });
    let seconds = start.elapsed().as_secs_f64();
    let missing = queue.units.len().saturating_sub(queue.completed.load(Ordering::Acquire));
    if missing > 0 {
        let reasons: Vec<String> = results.iter().filter_map(|d| d.failed.clone()).collect();
        return Err(RenderError::AllDevicesFailed { missing, total: queue.units.len(), reasons: reasons.join("; ") });
    }
    let warnings = results
        .iter()
        .filter_map(|d| {
            d.failed.as_ref().map(|f| format!("{f}; its unfinished work was rendered by the other devices"))
        })
        .collect();
    let Output { film, owner } = output.into_inner().unwrap();
    let stats = RenderStats {
        seconds,
        samples: npx as u64 * opts.samples as u64,
        pinned: plans.iter().any(|p| !p.cores.is_empty()),
        units: queue.units.len(),
        units_repeated: queue.times_done.iter().filter(|t| t.load(Ordering::Relaxed) != 1).count(),
        devices: results,
        warnings,
    };
    Ok(Rendered { film, owner: owner.into_iter().map(|o| o.0).collect(), stats })
}

/// What every controller shares.
struct Ctx<'a, 'k> {
    device: usize,
    kg: &'a KernelGlobals<'k>,
    queue: &'a WorkQueue,
    output: &'a Mutex<Output>,
    progress: &'a Progress,
}

impl Ctx<'_, '_> {
    fn finish(&self, st: &mut DeviceStats, i: usize, px: &[PixelAccum]) {
        let unit = &self.queue.units[i];
        self.output.lock().unwrap().merge(self.device, unit, px);
        self.queue.complete(i);
        st.tiles += 1;
        st.pixels += unit.tile.pixels();
        st.samples += unit.samples();
        self.progress.add(self.device, unit.samples());
    }
}

fn stats_for(plan: &ControllerPlan) -> DeviceStats {
    DeviceStats { name: plan.name.clone(), threads: plan.threads, cores: plan.cores.clone(), ..Default::default() }
}

fn pin_to(cores: &[usize], i: usize) {
    if let Some(&id) = cores.get(i) {
        core_affinity::set_for_current(core_affinity::CoreId { id });
    }
}

/// A `cpu` thread: whole units, one at a time.
fn cpu_controller(ctx: &Ctx<'_, '_>, plan: &ControllerPlan) -> DeviceStats {
    pin_to(&plan.cores, 0);
    let mut st = stats_for(plan);
    while let Some(i) = ctx.queue.take() {
        let u = ctx.queue.units[i];
        let t0 = Instant::now();
        let px = render_tile(ctx.kg, &u.tile, u.start, u.end);
        st.busy_seconds += t0.elapsed().as_secs_f64();
        ctx.finish(&mut st, i, &px);
    }
    ctx.queue.live.fetch_sub(1, Ordering::AcqRel);
    st
}

/// An `omp` group: member 0 takes a unit for the group; all members take
/// its sub-tiles dynamically, one at a time, with a barrier at the end of
/// the unit (the end of the paper's `#pragma omp parallel for`).
fn omp_controller(ctx: &Ctx<'_, '_>, plan: &ControllerPlan, subtile: (u32, u32)) -> DeviceStats {
    const DONE: usize = usize::MAX;
    let threads = plan.threads.max(1) as usize;
    let barrier = Barrier::new(threads);
    let current = AtomicUsize::new(DONE);
    let next_sub = AtomicUsize::new(0);
    let stats = Mutex::new(stats_for(plan));
    let busy: Vec<f64> = std::thread::scope(|scope| {
        let members: Vec<_> = (0..threads)
            .map(|t| {
                let (barrier, current, next_sub, stats) = (&barrier, &current, &next_sub, &stats);
                scope.spawn(move || {
                    pin_to(&plan.cores, t);
                    let mut busy = 0.0;
                    loop {
                        if t == 0 {
                            next_sub.store(0, Ordering::Relaxed);
                            current.store(ctx.queue.take().unwrap_or(DONE), Ordering::Relaxed);
                        }
                        barrier.wait();
                        let i = current.load(Ordering::Relaxed);
                        if i == DONE {
                            break;
                        }
                        let unit = ctx.queue.units[i];
                        let subs = adaptive_subtiles(&unit.tile, subtile, threads);
                        loop {
                            let s = next_sub.fetch_add(1, Ordering::Relaxed);
                            let Some(sub) = subs.get(s) else { break };
                            let t0 = Instant::now();
                            let px = render_tile(ctx.kg, sub, unit.start, unit.end);
                            busy += t0.elapsed().as_secs_f64();
                            ctx.output.lock().unwrap().merge(ctx.device, &Unit { tile: *sub, ..unit }, &px);
                            ctx.progress.add(ctx.device, sub.pixels() * (unit.end - unit.start) as u64);
                        }
                        // Everyone is done with this unit before the controller moves on.
                        barrier.wait();
                        if t == 0 {
                            ctx.queue.complete(i);
                            let mut st = stats.lock().unwrap();
                            st.tiles += 1;
                            st.pixels += unit.tile.pixels();
                            st.samples += unit.samples();
                        }
                    }
                    busy
                })
            })
            .collect();
        members.into_iter().map(|m| m.join().expect("render thread panicked")).collect()
    });
    ctx.queue.live.fetch_sub(1, Ordering::AcqRel);
    let mut st = stats.into_inner().unwrap();
    st.busy_seconds = busy.iter().sum::<f64>() / threads as f64;
    st
}

/// The sub-tiles of `tile`: `subtile` sized, or smaller when that gives
/// fewer than [`SUBTILES_PER_THREAD`] per thread (the threads wait for
/// each other at the end of every unit, for half a sub-tile on average; a
/// large tile keeps the requested size).
pub fn adaptive_subtiles(tile: &Tile, subtile: (u32, u32), threads: usize) -> Vec<Tile> {
    let (mut w, mut h) = (subtile.0.max(1), subtile.1.max(1));
    let want = SUBTILES_PER_THREAD * threads.max(1) as u64;
    let count = |w: u32, h: u32| tile.w.div_ceil(w) as u64 * tile.h.div_ceil(h) as u64;
    while count(w, h) < want && (w > 1 || h > 1) {
        if w >= h && w > 1 {
            w = w.div_ceil(2);
        } else {
            h = h.div_ceil(2);
        }
    }
    tile.split(w, h)
}

/// Sub-tiles an `omp` unit gives each thread at least. At 4 the default
/// render (`omp:2`, 64x64 tiles, 512x512, 64 spp) spent 5% of its thread
/// time waiting at the barrier; at 16 it spends 1.5% (2.23 against 2.35
/// Msamples/s). A sub-tile costs a film merge, microseconds against the
/// milliseconds of its samples.
pub const SUBTILES_PER_THREAD: u64 = 16;

/// A coprocessor's controller: start it, copy the arena once, then keep
/// [`MIC_QUEUE_DEPTH`] units in flight. If the coprocessor fails, its units
/// in flight go back to the queue and the device stops.
fn mic_controller(ctx: &Ctx<'_, '_>, plan: &ControllerPlan, opts: &RenderOptions, arena: &[u8]) -> DeviceStats {
    let config = CoprocessorConfig {
        program: opts.coprocessor.program.clone().unwrap_or_else(|| CoprocessorConfig::default().program),
        cores: plan.cores.clone(),
        threads: plan.threads as usize,
        name: plan.name.clone(),
    };
    let mut st = stats_for(plan);
    let mut in_flight: VecDeque<(Ticket, usize)> = VecDeque::new();
    let mut cop_slot: Option<Coprocessor> = None;
    let result = (|| -> Result<(), OffloadError> {
        let cop = cop_slot.insert(Coprocessor::spawn(&config)?);
        cop.alloc_kg(arena)?;
        let collect = |cop: &mut Coprocessor, st: &mut DeviceStats, (ticket, i): (Ticket, usize)| {
            cop.wait(ticket).map(|px| ctx.finish(st, i, &px))
        };
        let exhausted = AtomicBool::new(false);
        loop {
            // Near the end, hold one unit at a time: a unit queued behind
            // others on the coprocessor would keep idle devices waiting.
            let controllers = ctx.queue.live.load(Ordering::Relaxed).max(1);
            let depth = if ctx.queue.remaining() >= 2 * controllers * MIC_QUEUE_DEPTH { MIC_QUEUE_DEPTH } else { 1 };
            while in_flight.len() < depth && !exhausted.load(Ordering::Relaxed) {
                // Only wait for work when nothing of ours is in flight.
                let taken = if in_flight.is_empty() { ctx.queue.take() } else { ctx.queue.try_take() };
                let Some(i) = taken else {
                    if in_flight.is_empty() {
                        exhausted.store(true, Ordering::Relaxed);
                    }
                    break;
                };
                let unit = ctx.queue.units[i];
                // A unit overlapping one in flight (the same tile, other samples) waits for it.
                while let Some(pos) = in_flight.iter().position(|&(_, j)| ctx.queue.units[j].tile.overlaps(&unit.tile))
                {
                    let (t, j) = in_flight.remove(pos).unwrap();
                    if let Err(e) = collect(cop, &mut st, (t, j)) {
                        in_flight.push_back((t, j));
                        ctx.queue.give_back([i]);
                        return Err(e);
                    }
                }
                match cop.path_trace(unit.tile, unit.start, unit.end) {
                    Ok(t) => in_flight.push_back((t, i)),
                    Err(e) => {
                        ctx.queue.give_back([i]);
                        return Err(e);
                    }
                }
            }
            let Some(oldest) = in_flight.pop_front() else {
                if exhausted.load(Ordering::Relaxed) {
                    break;
                }
                continue;
            };
            if let Err(e) = collect(cop, &mut st, oldest) {
                in_flight.push_front(oldest);
                return Err(e);
            }
        }
        cop.free_kg()
    })();
    if let Err(e) = result {
        // Everything this device still held goes back to the others.
        ctx.queue.give_back(in_flight.drain(..).map(|(_, i)| i));
        st.failed = Some(e.to_string());
    }
    if let Some(cop) = &cop_slot {
        let counters = cop.counters();
        st.busy_seconds = counters.busy_seconds;
        st.offload = Some(counters);
    }
    ctx.queue.live.fetch_sub(1, Ordering::AcqRel);
    st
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
            let units = plan_units(&frame, &opts, slots);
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
                let units = plan_units(&frame, &opts, slots);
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
                    assert!(units.len() >= 4 * slots || units.iter().all(|u| u.quarter().is_none()), "tail not cut");
                }
            }
        }
    }

    #[test]
    fn big_tiles_are_cut_so_no_core_idles() {
        // The paper's CPU16 with 1024x1024 tiles on 2048x2048: 4 tiles for 16 threads.
        let frame = Tile { x: 0, y: 0, w: 2048, h: 2048 };
        let opts = RenderOptions { tile: (1024, 1024), ..RenderOptions::new("cpu:16".parse().unwrap(), 256) };
        let units = plan_units(&frame, &opts, 16);
        assert!(units.len() >= 64, "{} units", units.len());
        let biggest = units.iter().map(Unit::samples).max().unwrap();
        assert!(biggest * 16 <= total(&units), "a unit holds more than 1/16 of the frame");
    }

    #[test]
    fn cores_are_assigned_explicitly() {
        let cop = CoprocessorOptions::default();
        let machine: Vec<usize> = (0..16).collect();
        let plans = plan_controllers(&"omp:15+mic".parse().unwrap(), Pin::Auto, &cop, &machine).unwrap();
        assert_eq!(plans.len(), 2);
        assert_eq!(plans[0].cores, (0..15).collect::<Vec<_>>());
        assert_eq!((plans[1].kind, plans[1].cores.clone(), plans[1].threads), (ControllerKind::Mic, vec![15], 4));
        let plans = plan_controllers(&"omp:8x2+mic".parse().unwrap(), Pin::Auto, &cop, &machine).unwrap();
        assert_eq!(plans.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(), ["omp0", "omp1", "mic0"]);
        assert_eq!(plans[1].cores, (8..16).collect::<Vec<_>>());
        assert!(plans[2].cores.is_empty(), "no core is left for the coprocessor: it is not pinned");
        let plans = plan_controllers(&"omp:8x2+mic".parse().unwrap(), Pin::Off, &cop, &machine).unwrap();
        assert!(plans.iter().all(|p| p.cores.is_empty()));
        let e = plan_controllers(&"cpu:17".parse().unwrap(), Pin::On, &cop, &machine).unwrap_err();
        assert!(
            e.to_string().contains("needs 17 cores to pin every host thread and coprocessor, but this machine has 16"),
            "{e}"
        );
        let e = plan_controllers(&"omp:8x2+mic".parse().unwrap(), Pin::On, &cop, &machine).unwrap_err();
        assert!(e.to_string().contains("needs 17 cores"), "{e}");
        let plans = plan_controllers(&"mic:2".parse().unwrap(), Pin::Auto, &cop, &machine).unwrap();
        assert_eq!((plans[0].cores.len(), plans[1].cores[0], plans[1].threads), (8, 8, 32));
    }

    #[test]
    fn small_tiles_get_finer_subtiles() {
        let t = Tile { x: 0, y: 0, w: 16, h: 16 };
        assert!(adaptive_subtiles(&t, (32, 32), 2).len() as u64 >= 2 * SUBTILES_PER_THREAD);
        let t = Tile { x: 0, y: 0, w: 64, h: 64 };
        assert_eq!(adaptive_subtiles(&t, (32, 32), 2).len() as u64, 2 * SUBTILES_PER_THREAD);
        assert_eq!(adaptive_subtiles(&Tile { x: 0, y: 0, w: 256, h: 256 }, (32, 32), 2).len(), 64);
        let one = Tile { x: 3, y: 4, w: 1, h: 1 };
        assert_eq!(adaptive_subtiles(&one, (32, 32), 16), vec![one]);
    }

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
