//! Measuring: the [`Runner`] that renders each point `runs` times and keeps
//! the median, the three kinds of sweep it runs, the measured [`Sweep`]s
//! with their hybrid efficiency, and the scaling fit over them.
//!
//! It must not write files or format tables (that is `report.rs`), and it
//! renders only through the [`Session`], the spine every command of the
//! renderer goes through, so the figures are what a user gets. The
//! sweeps' shape (rows per configuration, one point per axis value) is
//! checked by `tests/paper.rs`; the slope by the unit tests below.

use super::configs::Config;
use super::error::PaperError;
use super::scale::ScaleParams;
use crate::build::KernelSettings;
use crate::builtin;
use crate::render::{CoprocessorOptions, Progress, RenderOptions};
use crate::session::Session;
use std::path::PathBuf;
use std::time::Instant;

/// What the sweep varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Tile side, Tables 1 and 4.
    Tile,
    /// Frame side, Table 2.
    Resolution,
    /// Samples per pixel, Table 3.
    Samples,
}

/// One measured point: the median, min and max of `runs` renders.
#[derive(Clone, Debug)]
pub struct Point {
    /// The paper's table number, 1 to 4.
    pub table: u32,
    /// The built-in scene rendered.
    pub scene: String,
    /// The configuration's label ([`Config::label`]).
    pub label: String,
    /// The configuration's device spec.
    pub spec: String,
    /// Where its controllers ran ([`Config::mapping`]).
    pub cores: String,
    /// Tile side, px.
    pub tile: u32,
    /// Frame side, px.
    pub res: u32,
    /// Samples per pixel.
    pub spp: u32,
    /// Render seconds: the median of the runs, then the fastest and slowest.
    pub median_s: f64,
    pub min_s: f64,
    pub max_s: f64,
    /// Renders behind the three times.
    pub runs: usize,
}

impl Point {
    /// The point's value on `axis`.
    fn x(&self, axis: Axis) -> u32 {
        match axis {
            Axis::Tile => self.tile,
            Axis::Resolution => self.res,
            Axis::Samples => self.spp,
        }
    }
}

/// One of the paper's tables as measured here.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The paper's table number, 1 to 4.
    pub table: u32,
    /// The built-in scene and its detail level and triangle count, for the title.
    pub scene: String,
    pub detail: f32,
    pub triangles: usize,
    /// What varies along the columns.
    pub axis: Axis,
    /// The values of the axis, in order.
    pub xs: Vec<u32>,
    /// The rows, paper configurations first, then reference rows.
    pub configs: Vec<Config>,
    /// One per configuration and axis value.
    pub points: Vec<Point>,
    /// Fixed sizes, e.g. `128x128 px, 8 spp`.
    pub fixed: String,
}

impl Sweep {
    /// The stem of the sweep's files: `table1` for `table1.csv`, `table1.md`, ...
    pub fn name(&self) -> String {
        format!("table{}", self.table)
    }

    /// The point of configuration `label` at axis value `x`, if measured.
    pub fn point(&self, label: &str, x: u32) -> Option<&Point> {
        self.points.iter().find(|p| p.label == label && p.x(self.axis) == x)
    }

    /// `(hybrid label, x, measured s, ideal s, efficiency)` for every hybrid
    /// whose parts were measured in this sweep. The ideal is the two parts
    /// working in parallel with no cost for sharing: `1/(1/T_host + 1/T_mic)`.
    /// The paper's OMP15MIC reaches about 0.93 of it.
    pub fn efficiency(&self) -> Vec<(String, u32, f64, f64, f64)> {
        let mut out = Vec::new();
        for c in &self.configs {
            let Some((host, mic)) = &c.parts else { continue };
            for &x in &self.xs {
                let (Some(t), Some(th), Some(tm)) = (self.point(&c.label, x), self.point(host, x), self.point(mic, x))
                else {
                    continue;
                };
                let ideal = 1.0 / (1.0 / th.median_s + 1.0 / tm.median_s);
                out.push((c.label.clone(), x, t.median_s, ideal, ideal / t.median_s));
            }
        }
        out
    }
}

/// The exponent of time against pixels x samples.
#[derive(Clone, Debug)]
pub struct Fit {
    /// The configuration fitted.
    pub label: String,
    /// `b` of `time ~ (pixels x samples)^b`: 1 is linear.
    pub exponent: f64,
    /// Points behind the fit.
    pub points: usize,
}

/// Runs, timing and the ETA over all sweeps.
pub(super) struct Runner {
    /// The `phitrace` executable the coprocessors and memory probes run.
    pub(super) program: PathBuf,
    /// Renders per point.
    pub(super) runs: usize,
    started: Instant,
    work_done: f64,
    work_total: f64,
}

/// Work of one render for the ETA: its samples plus a fixed cost for start-up.
/// A built-in scene prepared at `res`x`res` with `bounces`.
pub(super) fn session(scene: &str, detail: f32, res: u32, bounces: u32) -> Result<Session, PaperError> {
    let s = builtin::builtin(scene, detail).ok_or_else(|| PaperError::Scene(scene.into()))?;
    // The paper's sampler: the tables measure the paper's kernel.
    let sampler = crate::build::Sampler::SobolCp;
    let settings = KernelSettings { width: res, height: res, max_bounces: bounces, sampler, ..Default::default() };
    let mut session =
        Session::new(&s, &settings).map_err(|source| PaperError::Build { scene: scene.into(), detail, source })?;
    drop(s);
    session.release_build_memory();
    Ok(session)
}

fn work(res: u32, spp: u32) -> f64 {
    res as f64 * res as f64 * spp as f64 + 50_000.0
}

/// Seconds with three significant digits or so, as the tables and the progress lines show them.
pub(super) fn fmt_s(s: f64) -> String {
    if s >= 100.0 {
        format!("{s:.0}")
    } else if s >= 10.0 {
        format!("{s:.1}")
    } else if s >= 1.0 {
        format!("{s:.2}")
    } else {
        format!("{s:.3}")
    }
}

impl Runner {
    /// A runner for the sweeps of `p`: the tile sweeps over `configs`
    /// configurations, the resolution and samples sweeps over `small_rows`.
    /// The ETA counts the work of all of them from `started`.
    pub(super) fn new(
        program: PathBuf,
        runs: usize,
        started: Instant,
        p: &ScaleParams,
        configs: usize,
        small_rows: usize,
    ) -> Runner {
        let tile_work: f64 = p.tiles.len() as f64 * configs as f64 * work(p.res, p.spp);
        let res_work: f64 = p.resolutions.iter().map(|&r| work(r, p.spp)).sum::<f64>() * small_rows as f64;
        let spp_work: f64 = p.samples.iter().map(|&s| work(p.res, s)).sum::<f64>() * small_rows as f64;
        Runner {
            program,
            runs,
            started,
            work_done: 0.0,
            work_total: (2.0 * tile_work + res_work + spp_work) * runs as f64,
        }
    }

    /// A built-in scene prepared at `res`x`res`.
    pub(super) fn session(&self, scene: &str, detail: f32, res: u32, bounces: u32) -> Result<Session, PaperError> {
        session(scene, detail, res, bounces)
    }

    /// Render one point `self.runs` times; the median, min and max go into
    /// the table and a progress line with the ETA goes to stderr. `step` is
    /// the point's place in its sweep, for the progress line.
    #[allow(clippy::too_many_arguments)]
    fn measure(
        &mut self,
        table: u32,
        scene: &str,
        session: &Session,
        c: &Config,
        tile: u32,
        res: u32,
        spp: u32,
        step: (usize, usize),
    ) -> Result<Point, PaperError> {
        let mut opts = RenderOptions::new(c.spec.parse().expect("built-in spec"), spp);
        opts.tile = (tile, tile);
        opts.coprocessor = CoprocessorOptions {
            program: Some(self.program.clone()),
            cores: c.cop_cores,
            threads: None,
            ..Default::default()
        };
        let mut times = Vec::with_capacity(self.runs);
        for _ in 0..self.runs {
            let rendered = session.render(&opts, &Progress::default()).map_err(|source| PaperError::Render {
                table,
                label: c.label.clone(),
                spec: c.spec.clone(),
                tile,
                res,
                spp,
                source: Box::new(source),
            })?;
            times.push(rendered.stats.seconds);
            self.work_done += work(res, spp);
        }
        times.sort_by(f64::total_cmp);
        let p = Point {
            table,
            scene: scene.into(),
            label: c.label.clone(),
            spec: c.spec.clone(),
            cores: c.mapping.clone(),
            tile,
            res,
            spp,
            median_s: times[times.len() / 2],
            min_s: times[0],
            max_s: times[times.len() - 1],
            runs: times.len(),
        };
        let elapsed = self.started.elapsed().as_secs_f64();
        let eta = elapsed / self.work_done.max(1.0) * (self.work_total - self.work_done).max(0.0);
        eprintln!(
            "paper: table {table} ({scene}) {}/{}: {} tile {tile} {res}x{res} {spp} spp: {} s (min {}, max {}); elapsed {:.0} s, sweeps eta ~{:.0} s",
            step.0,
            step.1,
            c.label,
            fmt_s(p.median_s),
            fmt_s(p.min_s),
            fmt_s(p.max_s),
            elapsed,
            eta
        );
        Ok(p)
    }

    /// Tables 1 and 4: every configuration at every tile size, on `scene`.
    pub(super) fn tile_sweep(
        &mut self,
        table: u32,
        scene: &str,
        detail: f32,
        p: &ScaleParams,
        configs: &[Config],
    ) -> Result<Sweep, PaperError> {
        eprintln!("paper: table {table}: {scene} detail {detail}, building");
        let session = self.session(scene, detail, p.res, p.bounces)?;
        let triangles = session.build.triangles;
        let mut points = Vec::new();
        let total = configs.len() * p.tiles.len();
        for c in configs {
            for &t in &p.tiles {
                let step = (points.len() + 1, total);
                points.push(self.measure(table, scene, &session, c, t, p.res, p.spp, step)?);
            }
        }
        Ok(Sweep {
            table,
            scene: scene.into(),
            detail,
            triangles,
            axis: Axis::Tile,
            xs: p.tiles.clone(),
            configs: configs.to_vec(),
            points,
            fixed: format!("{r}x{r} px, {} spp, {} bounces", p.spp, p.bounces, r = p.res),
        })
    }

    /// Table 2: `rows` at every resolution, at the fixed tile size, on
    /// tatra. `tatra` is the arena at the full resolution (`p.res`), which
    /// the other resolutions are built beside.
    pub(super) fn resolution_sweep(
        &mut self,
        p: &ScaleParams,
        rows: &[Config],
        tatra: &Session,
        triangles: usize,
    ) -> Result<Sweep, PaperError> {
        let mut points = Vec::new();
        let total = rows.len() * p.resolutions.len();
        for &r in &p.resolutions {
            let other;
            let session = if r == p.res {
                tatra
            } else {
                other = self.session("tatra", p.tatra_detail, r, p.bounces)?;
                &other
            };
            for c in rows {
                let step = (points.len() + 1, total);
                points.push(self.measure(2, "tatra", session, c, p.fixed_tile, r, p.spp, step)?);
            }
        }
        Ok(Sweep {
            table: 2,
            scene: "tatra".into(),
            detail: p.tatra_detail,
            triangles,
            axis: Axis::Resolution,
            xs: p.resolutions.clone(),
            configs: rows.to_vec(),
            points,
            fixed: format!("tile {t}x{t}, {} spp, {} bounces", p.spp, p.bounces, t = p.fixed_tile),
        })
    }

    /// Table 3: `rows` at every sample count, at the fixed tile size and
    /// the full resolution, on the tatra arena `tatra`.
    pub(super) fn samples_sweep(
        &mut self,
        p: &ScaleParams,
        rows: &[Config],
        tatra: &Session,
        triangles: usize,
    ) -> Result<Sweep, PaperError> {
        let mut points = Vec::new();
        let total = rows.len() * p.samples.len();
        for c in rows {
            for &s in &p.samples {
                let step = (points.len() + 1, total);
                points.push(self.measure(3, "tatra", tatra, c, p.fixed_tile, p.res, s, step)?);
            }
        }
        Ok(Sweep {
            table: 3,
            scene: "tatra".into(),
            detail: p.tatra_detail,
            triangles,
            axis: Axis::Samples,
            xs: p.samples.clone(),
            configs: rows.to_vec(),
            points,
            fixed: format!("tile {t}x{t}, {r}x{r} px, {} bounces", p.bounces, t = p.fixed_tile, r = p.res),
        })
    }
}

/// Least-squares slope of ln(time) against ln(pixels x samples), per
/// configuration, over the points of Tables 2 and 3 together.
pub fn fit_scaling(sweeps: &[&Sweep], configs: &[Config]) -> Vec<Fit> {
    let mut out = Vec::new();
    for c in configs {
        let xy: Vec<(f64, f64)> = sweeps
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| p.label == c.label && p.median_s > 0.0)
            .map(|p| ((p.res as f64 * p.res as f64 * p.spp as f64).ln(), p.median_s.ln()))
            .collect();
        if let Some(exponent) = slope(&xy) {
            out.push(Fit { label: c.label.clone(), exponent, points: xy.len() });
        }
    }
    out
}

/// The least-squares slope of `y` against `x`.
pub fn slope(xy: &[(f64, f64)]) -> Option<f64> {
    let n = xy.len() as f64;
    if xy.len() < 2 {
        return None;
    }
    let (mx, my) = (xy.iter().map(|p| p.0).sum::<f64>() / n, xy.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = xy.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

#[cfg(test)]
mod tests {
    use super::slope;

    #[test]
    fn slope_of_a_line_and_of_too_few_points() {
        let line: Vec<(f64, f64)> = (0..5).map(|i| (i as f64, 0.75 * i as f64 + 2.0)).collect();
        assert!((slope(&line).unwrap() - 0.75).abs() < 1e-12);
        assert_eq!(slope(&line[..1]), None);
        // All at one x: no slope rather than a division by zero.
        assert_eq!(slope(&[(1.0, 1.0), (1.0, 2.0)]), None);
    }
}
