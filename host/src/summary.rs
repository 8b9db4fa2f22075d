//! The figures of a finished render, for people and for programs: one
//! [`Summary`] (the scene, the arena, the settings, the frame and every
//! device), written as text for the terminal ([`Summary::text`]) and as JSON
//! for `--stats` (serde). Tested by `tests/cli.rs`, which reads the JSON back.

use crate::render::{RenderOptions, Rendered};
use crate::session::Session;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// What one device did, as reported.
#[derive(Clone, Debug, Serialize)]
pub struct DeviceSummary {
    pub name: String,
    pub threads: u32,
    pub cores: Vec<usize>,
    pub units: u64,
    pub pixels: u64,
    pub samples: u64,
    pub busy_seconds: f64,
    pub idle_seconds: f64,
    pub msamples_per_second: f64,
    /// The device's part of the frame's samples, 0 to 1.
    pub share: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alloc_bytes: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub update_bytes: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tiles_no_copy: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub transfer_seconds: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
}

/// What one rank of a distributed render did (`docs/cluster.md`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct RankSummary {
    pub rank: usize,
    pub host: String,
    /// Its device spec.
    pub device: String,
    /// Its controllers (listed in `devices` of the summary, in rank order).
    pub devices: usize,
    pub units: u64,
    pub pixels: u64,
    pub samples: u64,
    /// Its controllers' mean busy seconds, and the rest of the frame's time.
    pub busy_seconds: f64,
    pub idle_seconds: f64,
    pub msamples_per_second: f64,
    /// The checksum of the arena it rendered from (every rank's equals rank 0's).
    pub arena_checksum: u32,
    /// Bytes of messages it sent and received during the frame.
    pub bytes_sent: u64,
    pub bytes_received: u64,
}

/// A finished render's figures.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub scene: String,
    pub triangles: usize,
    pub width: u32,
    pub height: u32,
    pub samples_per_pixel: u32,
    pub sampler: String,
    /// Adaptive sampling's noise threshold (0: every pixel takes every sample).
    pub adaptive_threshold: f32,
    /// Samples taken per pixel, on average.
    pub mean_samples_per_pixel: f64,
    pub bounces: u32,
    pub device: String,
    pub paper_name: String,
    pub pinned: bool,
    pub tile: [u32; 2],
    pub subtile: [u32; 2],
    /// Import, build and arena encoding: from the file to the arena.
    pub prepare_seconds: f64,
    /// Reading the scene file (or generating a built-in scene).
    pub import_seconds: f64,
    pub bvh_seconds: f64,
    pub build_seconds: f64,
    pub arena_bytes: usize,
    pub encode_seconds: f64,
    pub render_seconds: f64,
    pub samples: u64,
    pub units: usize,
    pub units_repeated: usize,
    pub msamples_per_second: f64,
    pub output: String,
    pub warnings: Vec<String>,
    pub devices: Vec<DeviceSummary>,
    /// Every rank of a distributed render (empty on one machine).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub ranks: Vec<RankSummary>,
}

impl Summary {
    pub fn new(session: &Session, opts: &RenderOptions, rendered: &Rendered, output: &Path) -> Summary {
        let r = &rendered.stats;
        let devices = r
            .devices
            .iter()
            .map(|d| DeviceSummary {
                name: d.name.clone(),
                threads: d.threads,
                cores: d.cores.clone(),
                units: d.tiles,
                pixels: d.pixels,
                samples: d.samples,
                busy_seconds: d.busy_seconds,
                idle_seconds: (r.seconds - d.busy_seconds).max(0.0),
                msamples_per_second: d.samples as f64 / d.busy_seconds.max(1e-9) / 1e6,
                share: d.samples as f64 / r.samples.max(1) as f64,
                alloc_bytes: d.offload.map(|o| o.alloc_bytes),
                update_bytes: d.offload.map(|o| o.update_bytes),
                tiles_no_copy: d.offload.map(|o| o.tiles_no_copy),
                transfer_seconds: d.offload.map(|o| o.transfer_seconds),
                failed: d.failed.clone(),
            })
            .collect();
        Summary {
            scene: session.scene_name.clone(),
            triangles: session.build.triangles,
            width: session.settings.width,
            height: session.settings.height,
            samples_per_pixel: opts.samples,
            sampler: session.settings.sampler.name().to_string(),
            adaptive_threshold: session.settings.adaptive_threshold,
            mean_samples_per_pixel: r.samples as f64
                / (session.settings.width as f64 * session.settings.height as f64).max(1.0),
            bounces: session.settings.max_bounces,
            device: opts.device.to_string(),
            paper_name: opts.device.paper_name(),
            pinned: r.pinned,
            tile: [opts.tile.0, opts.tile.1],
            subtile: [opts.subtile.0, opts.subtile.1],
            prepare_seconds: session.prepare_seconds(),
            import_seconds: session.import_seconds,
            bvh_seconds: session.build.bvh_seconds,
            build_seconds: session.build.total_seconds,
            arena_bytes: session.arena().len(),
            encode_seconds: session.encode_seconds,
            render_seconds: r.seconds,
            samples: r.samples,
            units: r.units,
            units_repeated: r.units_repeated,
            msamples_per_second: r.msamples_per_second(),
            output: output.display().to_string(),
            warnings: r.warnings.clone(),
            devices,
            ranks: Vec::new(),
        }
    }

    /// The summary as JSON (what `--stats` writes).
    pub fn json(&self) -> String {
        let mut text = serde_json::to_string_pretty(self).expect("a summary is plain data");
        text.push('\n');
        text
    }

    /// The summary as the lines printed after a render.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{}: {} triangles, prepared in {:.3} s (import {:.3} s, BVH {:.3} s, arena {:.1} MiB encoded in {:.3} s)",
            self.scene,
            self.triangles,
            self.prepare_seconds,
            self.import_seconds,
            self.bvh_seconds,
            self.arena_bytes as f64 / (1 << 20) as f64,
            self.encode_seconds,
        );
        let spp = match self.adaptive_threshold > 0.0 {
            true => format!(
                "{} spp {} (adaptive {}: {:.1} taken per pixel)",
                self.samples_per_pixel, self.sampler, self.adaptive_threshold, self.mean_samples_per_pixel
            ),
            false => format!("{} spp {}", self.samples_per_pixel, self.sampler),
        };
        let _ = writeln!(
            s,
            "{} ({}{}): {}x{}, {spp}, {} bounces, {} work units in {:.3} s, {:.3} Msamples/s -> {}",
            self.device,
            self.paper_name,
            if self.pinned { ", pinned" } else { "" },
            self.width,
            self.height,
            self.bounces,
            self.units,
            self.render_seconds,
            self.msamples_per_second,
            self.output
        );
        for r in &self.ranks {
            let _ = writeln!(
                s,
                "  rank {} ({}): {} {:>6} units {:>10} pixels, busy {:.3} s, idle {:.3} s, {:.3} Msamples/s, sent {:.1} MiB, arena {:08x}",
                r.rank,
                r.host,
                r.device,
                r.units,
                r.pixels,
                r.busy_seconds,
                r.idle_seconds,
                r.msamples_per_second,
                r.bytes_sent as f64 / (1 << 20) as f64,
                r.arena_checksum,
            );
        }
        for d in &self.devices {
            let _ = writeln!(
                s,
                "  {:<6} {:>3} threads {:>6} units {:>10} pixels {:>6.1}% of samples, busy {:.3} s, idle {:.3} s, {:.3} Msamples/s",
                d.name,
                d.threads,
                d.units,
                d.pixels,
                100.0 * d.share,
                d.busy_seconds,
                d.idle_seconds,
                d.msamples_per_second,
            );
            if let (Some(alloc), Some(update), Some(tiles), Some(transfer)) =
                (d.alloc_bytes, d.update_bytes, d.tiles_no_copy, d.transfer_seconds)
            {
                let _ = writeln!(
                    s,
                    "         offload: {:.1} MiB copied by alloc_kg, {update} bytes by update, {tiles} tiles with no copy, transfer {transfer:.3} s",
                    alloc as f64 / (1 << 20) as f64,
                );
            }
            if let Some(f) = &d.failed {
                let _ = writeln!(s, "         failed: {f}");
            }
        }
        s
    }
}
