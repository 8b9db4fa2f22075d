//! Output files: linear RGBA f32 OpenEXR, an 8-bit sRGB PNG preview, and
//! text (the `--stats` JSON), each written through a [`Pending`] file
//! (`pending.rs`), so that a failed, interrupted or killed write never
//! leaves a partial file. Tested in `tests/cli.rs` and, with real signals
//! at several moments of a write, in `tests/signals.rs`.

mod pending;

pub use pending::{remove_pending, Pending};
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum OutputError {
    #[error("output '{0}': unknown image format (use .exr for linear float or .png for an sRGB preview)")]
    UnknownFormat(PathBuf),
    #[error("cannot write '{path}': {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("cannot encode '{path}': {message}")]
    Encode { path: PathBuf, message: String },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    Exr,
    Png,
}

impl ImageFormat {
    pub fn from_path(path: &Path) -> Result<ImageFormat, OutputError> {
        match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
            Some("exr") => Ok(ImageFormat::Exr),
            Some("png") => Ok(ImageFormat::Png),
            _ => Err(OutputError::UnknownFormat(path.to_path_buf())),
        }
    }
}

/// Check before rendering that `path` can be written: known format, and the
/// directory exists and accepts a file (probed by creating an unnamed
/// temporary there, which vanishes when closed).
pub fn check_writable(path: &Path) -> Result<ImageFormat, OutputError> {
    let format = ImageFormat::from_path(path)?;
    check_directory(path)?;
    Ok(format)
}

/// [`check_writable`] for a file of any format (the `--stats` JSON).
pub fn check_directory(path: &Path) -> Result<(), OutputError> {
    Pending::create(path).map(drop).map_err(|source| OutputError::Io { path: path.to_path_buf(), source })
}

/// Write `pixels` (linear RGBA, rows from the top) to `path` as EXR or PNG,
/// through a [`Pending`] file: it appears complete or not at all. The write
/// stops with an error once `cancel` reads true (a signal arrived).
pub fn write_image_until(
    path: &Path,
    width: u32,
    height: u32,
    pixels: &[[f32; 4]],
    cancel: &AtomicBool,
) -> Result<(), OutputError> {
    let format = ImageFormat::from_path(path)?;
    let io = |source| OutputError::Io { path: path.to_path_buf(), source };
    let pending = Pending::create(path).map_err(io)?;
    let out = Cancellable { inner: BufWriter::new(pending.file()), cancel };
    match format {
        ImageFormat::Exr => write_exr(out, path, width, height, pixels)?,
        ImageFormat::Png => write_png(out, path, width, height, pixels)?,
    }
    pending.persist().map_err(io)
}

/// [`write_image_until`] that nothing cancels.
pub fn write_image(path: &Path, width: u32, height: u32, pixels: &[[f32; 4]]) -> Result<(), OutputError> {
    write_image_until(path, width, height, pixels, &AtomicBool::new(false))
}

/// A writer that fails once `cancel` reads true, so that an interrupted
/// program stops writing (and the pending file is discarded).
struct Cancellable<'c, W> {
    inner: W,
    cancel: &'c AtomicBool,
}

impl<W: Write> Cancellable<'_, W> {
    fn check(&self) -> std::io::Result<()> {
        if self.cancel.load(Ordering::Relaxed) {
            // Not `ErrorKind::Interrupted`: `write_all` would retry that.
            return Err(std::io::Error::other("interrupted by a signal"));
        }
        Ok(())
    }
}

impl<W: Write> Write for Cancellable<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.check()?;
        self.inner.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.check()?;
        self.inner.flush()
    }
}

impl<W: Write + Seek> Seek for Cancellable<'_, W> {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.check()?;
        self.inner.seek(pos)
    }
}

fn write_exr(
    out: impl Write + Seek,
    path: &Path,
    width: u32,
    height: u32,
    pixels: &[[f32; 4]],
) -> Result<(), OutputError> {
    use exr::prelude::*;
    let w = width as usize;
    let layer = Layer::new(
        (w, height as usize),
        LayerAttributes::named("beauty"),
        Encoding::SMALL_LOSSLESS,
        SpecificChannels::rgba(|Vec2(x, y): Vec2<usize>| {
            let p = pixels[y * w + x];
            (p[0], p[1], p[2], p[3])
        }),
    );
    Image::from_layer(layer).write().non_parallel().to_buffered(out).map_err(|e| match e {
        exr::error::Error::Io(source) => OutputError::Io { path: path.to_path_buf(), source },
        other => OutputError::Encode { path: path.to_path_buf(), message: other.to_string() },
    })
}

/// Linear to 8-bit sRGB, clamped.
pub fn linear_to_srgb8(v: f32) -> u8 {
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    let s = if v <= 0.003_130_8 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0 + 0.5) as u8
}

fn write_png(out: impl Write, path: &Path, width: u32, height: u32, pixels: &[[f32; 4]]) -> Result<(), OutputError> {
    let enc = |e: png::EncodingError| match e {
        png::EncodingError::IoError(source) => OutputError::Io { path: path.to_path_buf(), source },
        e => OutputError::Encode { path: path.to_path_buf(), message: e.to_string() },
    };
    let mut encoder = png::Encoder::new(out, width, height);
    encoder.set_color(png::ColorType::Rgba);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    let mut writer = encoder.write_header().map_err(enc)?;
    let bytes: Vec<u8> = pixels
        .iter()
        .flat_map(|p| {
            [
                linear_to_srgb8(p[0]),
                linear_to_srgb8(p[1]),
                linear_to_srgb8(p[2]),
                (p[3].clamp(0.0, 1.0) * 255.0 + 0.5) as u8,
            ]
        })
        .collect();
    writer.write_image_data(&bytes).map_err(enc)?;
    writer.finish().map_err(enc)?;
    Ok(())
}

/// Read a linear RGBA EXR (the first layer): width, height, pixels.
pub fn read_exr(path: &Path) -> Result<(u32, u32, Vec<[f32; 4]>), OutputError> {
    use exr::prelude::*;
    let image = read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), vec![[0f32; 4]; res.width() * res.height()]),
        |(w, px): &mut (usize, Vec<[f32; 4]>), pos, (r, g, b, a): (f32, f32, f32, f32)| {
            px[pos.y() * *w + pos.x()] = [r, g, b, a]
        },
    )
    .map_err(|e| OutputError::Encode { path: path.to_path_buf(), message: e.to_string() })?;
    let size = image.layer_data.size;
    let (_, pixels) = image.layer_data.channel_data.pixels;
    Ok((size.width() as u32, size.height() as u32, pixels))
}

/// Write a text file (a JSON document) through a [`Pending`] file.
pub fn write_text(path: &Path, text: &str) -> Result<(), OutputError> {
    write_bytes(path, text.as_bytes())
}

/// Write `bytes` to `path` through a [`Pending`] file.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let io = |source| OutputError::Io { path: path.to_path_buf(), source };
    let pending = Pending::create(path).map_err(io)?;
    pending.file().write_all(bytes).map_err(io)?;
    pending.persist().map_err(io)
}
