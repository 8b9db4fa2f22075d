//! The PNG and SVG plots of a sweep: time against the axis on log scales,
//! and for the tile sweeps the hybrid efficiency, drawn with plotters; text
//! in an embedded DejaVu Sans (host/assets, 760 KB) so that no system font
//! is needed.
//!
//! Compiled only with the `plots` cargo feature (on by default), so that
//! plotters and the font stay out of a renderer embedder's build; nothing
//! else in the crate may depend on this file. It draws from a measured
//! [`Sweep`] and must not measure. `tests/paper.rs` decodes every PNG of a
//! tiny run, checks that something was drawn, and checks that every SVG is
//! one `<svg>` element.

use super::error::{write_file, PaperError};
use super::runner::{Axis, Sweep};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Draw a sweep's plots into `dir`: `<name>.png` and `<name>.svg`, and for a
/// tile sweep `<name>-efficiency.png` and `.svg`. Returns the files in that order.
pub(super) fn write_sweep(dir: &Path, s: &Sweep) -> Result<Vec<PathBuf>, PaperError> {
    let name = s.name();
    let mut files = Vec::new();
    let x_label = match s.axis {
        Axis::Tile => "tile side (px)",
        Axis::Resolution => "frame side (px)",
        Axis::Samples => "samples per pixel",
    };
    let series: Vec<(String, Vec<(f64, f64)>)> = s
        .configs
        .iter()
        .map(|c| {
            let pts = s.xs.iter().filter_map(|&x| s.point(&c.label, x).map(|p| (x as f64, p.median_s))).collect();
            (c.label.clone(), pts)
        })
        .collect();
    let title = format!("Table {}: {} ({})", s.table, s.scene, s.fixed);
    files.extend(write(
        &dir.join(&name),
        &Plot { title: &title, x_label, y_label: "time (s)", series: &series, log_y: true },
    )?);
    if s.axis == Axis::Tile {
        let eff = s.efficiency();
        let series: Vec<(String, Vec<(f64, f64)>)> = s
            .configs
            .iter()
            .filter(|c| c.parts.is_some())
            .map(|c| {
                let pts = eff.iter().filter(|e| e.0 == c.label).map(|e| (e.1 as f64, e.4)).collect();
                (c.label.clone(), pts)
            })
            .collect();
        let title = format!("Table {}: hybrid efficiency, {} ({})", s.table, s.scene, s.fixed);
        files.extend(write(
            &dir.join(format!("{name}-efficiency")),
            &Plot { title: &title, x_label, y_label: "ideal / measured", series: &series, log_y: false },
        )?);
    }
    Ok(files)
}

/// DejaVu Sans (its licence: host/assets/LICENSE-DejaVu.txt), registered as
/// plotters' `sans-serif` so that drawing needs no font on the machine.
static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Register [`FONT`] once per process; plotters keeps a global font table.
fn register() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One chart: the title, axis labels, one named series of `(x, y)` per
/// configuration, and whether the y axis is logarithmic (times) or linear
/// (efficiencies, which sit near 1).
struct Plot<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    series: &'a [(String, Vec<(f64, f64)>)],
    log_y: bool,
}

/// Pixels of the PNG; the SVG has the same user units.
const SIZE: (u32, u32) = (900, 600);

/// A tick label with no more digits than it needs: `1`, `0.25`, `0.01`, `2048`.
fn fmt_tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 100.0 || (v.fract() == 0.0 && v.abs() >= 1.0) {
        format!("{v:.0}")
    } else {
        let s = format!("{:.1$}", v, (2 - v.abs().log10().floor() as i32).max(1) as usize);
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Draw the chart of `p` on `root` over x range `x` (log scale, a tick at
/// every measured x) and the y coordinate `y`.
fn chart<DB: DrawingBackend, Y>(
    root: &DrawingArea<DB, Shift>,
    p: &Plot<'_>,
    x: (f64, f64),
    x_ticks: Vec<f64>,
    y: Y,
) -> Result<(), String>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let mut c = ChartBuilder::on(root)
        .caption(p.title, ("sans-serif", 20))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d((x.0..x.1).log_scale().with_key_points(x_ticks), y)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc(p.x_label)
        .y_desc(p.y_label)
        .x_label_formatter(&|v| fmt_tick(*v))
        .y_label_formatter(&|v| fmt_tick(*v))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    for (i, (name, pts)) in p.series.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        let style = ShapeStyle { color: colour, filled: true, stroke_width: 2 };
        c.draw_series(LineSeries::new(pts.iter().copied(), style))
            .map_err(e)?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        c.draw_series(pts.iter().map(|&(x, y)| Circle::new((x, y), 3, style))).map_err(e)?;
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

/// Fit the axes to the data, log or linear y, and draw; an empty plot
/// still gets axes, so that a missing series shows as missing.
fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, p: &Plot<'_>) -> Result<(), String> {
    let all: Vec<(f64, f64)> = p.series.iter().flat_map(|s| s.1.iter().copied()).collect();
    let (mut x0, mut x1) = all.iter().fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q.0), b.max(q.0)));
    if all.is_empty() {
        (x0, x1) = (1.0, 10.0);
    }
    let (x0, x1) = (x0 / 1.15, x1 * 1.15);
    let mut x_ticks: Vec<f64> = all.iter().map(|q| q.0).collect();
    x_ticks.sort_by(f64::total_cmp);
    x_ticks.dedup();
    if p.log_y {
        let (y0, y1) =
            all.iter().filter(|q| q.1 > 0.0).fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q.1), b.max(q.1)));
        let (y0, y1) = if y0 > y1 { (0.01, 1.0) } else { (y0 / 1.5, y1 * 2.5) };
        // 1, 2 and 5 times the powers of ten in range.
        let y_ticks: Vec<f64> = (y0.log10().floor() as i32..=y1.log10().ceil() as i32)
            .flat_map(|e| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(e)))
            .filter(|&v| v >= y0 && v <= y1)
            .collect();
        chart(root, p, (x0, x1), x_ticks, (y0..y1).log_scale().with_key_points(y_ticks))
    } else {
        let y1 = all.iter().fold(1.0f64, |a, q| a.max(q.1)) * 1.25;
        chart(root, p, (x0, x1), x_ticks, 0.0..y1)
    }
}

/// Write `<stem>.svg` and `<stem>.png`; the PNG is encoded with the `png`
/// crate the renderer already links (plotters is built without its image encoder).
fn write(stem: &Path, p: &Plot<'_>) -> Result<Vec<PathBuf>, PaperError> {
    register();
    let svg_path = stem.with_extension("svg");
    let png_path = stem.with_extension("png");
    let fail = |path: &Path| {
        let path = path.to_path_buf();
        move |what: String| PaperError::Plot { path: path.clone(), what }
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        draw(&root, p).map_err(fail(&svg_path))?;
    }
    write_file(&svg_path, svg.as_bytes())?;
    let mut rgb = vec![0u8; SIZE.0 as usize * SIZE.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
        draw(&root, p).map_err(fail(&png_path))?;
    }
    let mut png_bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png_bytes, SIZE.0, SIZE.1);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| fail(&png_path)(e.to_string()))?;
        w.write_image_data(&rgb).map_err(|e| fail(&png_path)(e.to_string()))?;
    }
    write_file(&png_path, &png_bytes)?;
    Ok(vec![png_path, svg_path])
}
