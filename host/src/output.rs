//! Image output: linear RGBA f32 OpenEXR, and an 8-bit sRGB PNG preview.
//!
//! Files are written to a temporary name beside the target and renamed into
//! place, so a failed or interrupted write never leaves a partial image.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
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
/// directory exists and accepts a file (probed by creating and removing the
/// temporary file the real write will use).
pub fn check_writable(path: &Path) -> Result<ImageFormat, OutputError> {
    let format = ImageFormat::from_path(path)?;
    let tmp = temp_path(path);
    File::create(&tmp).map_err(|source| OutputError::Io { path: path.to_path_buf(), source })?;
    let _ = std::fs::remove_file(&tmp);
    Ok(format)
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

/// Write `pixels` (linear RGBA, rows from the top) to `path` as EXR or PNG.
pub fn write_image(path: &Path, width: u32, height: u32, pixels: &[[f32; 4]]) -> Result<(), OutputError> {
    let format = ImageFormat::from_path(path)?;
    let tmp = temp_path(path);
    let result = match format {
        ImageFormat::Exr => write_exr(&tmp, width, height, pixels),
        ImageFormat::Png => write_png(&tmp, width, height, pixels),
    }
    .map_err(|e| match e {
        OutputError::Io { source, .. } => OutputError::Io { path: path.to_path_buf(), source },
        OutputError::Encode { message, .. } => OutputError::Encode { path: path.to_path_buf(), message },
        other => other,
    })
    .and_then(|()| std::fs::rename(&tmp, path).map_err(|source| OutputError::Io { path: path.to_path_buf(), source }));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn write_exr(path: &Path, width: u32, height: u32, pixels: &[[f32; 4]]) -> Result<(), OutputError> {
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
    Image::from_layer(layer).write().non_parallel().to_file(path).map_err(|e| match e {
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

fn write_png(path: &Path, width: u32, height: u32, pixels: &[[f32; 4]]) -> Result<(), OutputError> {
    let io = |source| OutputError::Io { path: path.to_path_buf(), source };
    let enc = |e: png::EncodingError| OutputError::Encode { path: path.to_path_buf(), message: e.to_string() };
    let file = File::create(path).map_err(io)?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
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

/// Write a small JSON document (already formatted) atomically.
pub fn write_text(path: &Path, text: &str) -> Result<(), OutputError> {
    let tmp = temp_path(path);
    let io = |source| OutputError::Io { path: path.to_path_buf(), source };
    let result = File::create(&tmp)
        .and_then(|mut f| f.write_all(text.as_bytes()))
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(io);
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
