//! Image decoding for import: PNG and JPEG textures (8-bit RGBA), Radiance
//! `.hdr` and OpenEXR environment maps (linear float RGBA).
//!
//! All decoders return texels in rows from the top (row 0 = the first row in
//! the file, the top of the picture). Sizes are checked from the header,
//! against [`Limits`], before any texel buffer is allocated.

use super::{ImportError, ImportOptions};
use crate::scene::{Texture, TextureData};
use std::io::Cursor;
use std::path::Path;

/// Size limits for decoded images: the largest side and the bytes of texels
/// still available to the import.
#[derive(Clone, Debug)]
pub struct Limits {
    pub max_size: u32,
    pub budget: u64,
    pub left: u64,
}

impl Limits {
    pub fn new(opts: &ImportOptions) -> Self {
        Limits { max_size: opts.max_texture_size, budget: opts.texture_memory_budget, left: opts.texture_memory_budget }
    }

    /// Check a `width` x `height` image of `bytes_per_texel` against the
    /// limits and, if it fits, take its bytes from the budget.
    pub fn claim(
        &mut self,
        width: u64,
        height: u64,
        bytes_per_texel: u64,
        path: &Path,
        what: &str,
    ) -> Result<(), ImportError> {
        if width == 0 || height == 0 {
            return Err(ImportError::malformed(path, format!("{what} has zero size ({width} x {height})")));
        }
        if width > self.max_size as u64 || height > self.max_size as u64 {
            return Err(ImportError::ImageTooLarge {
                path: path.to_path_buf(),
                what: what.to_string(),
                width,
                height,
                max: self.max_size,
            });
        }
        let needed = width * height * bytes_per_texel;
        if needed > self.left {
            return Err(ImportError::MemoryBudget {
                path: path.to_path_buf(),
                what: what.to_string(),
                needed,
                left: self.left,
                budget: self.budget,
            });
        }
        self.left -= needed;
        Ok(())
    }
}

/// An 8-bit RGBA image, rows from the top.
#[derive(Clone, Debug)]
pub struct Rgba8Image {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<[u8; 4]>,
}

impl Rgba8Image {
    /// As a scene texture; `srgb` marks colour data (base colour, emission).
    pub fn into_texture(self, name: String, srgb: bool) -> Texture {
        Texture { name, width: self.width, height: self.height, data: TextureData::Rgba8 { texels: self.texels, srgb } }
    }

    /// Mean of channel `c` (0 = R .. 3 = A) in [0, 1].
    pub fn channel_mean(&self, c: usize) -> f32 {
        if self.texels.is_empty() {
            return 0.0;
        }
        let sum: u64 = self.texels.iter().map(|t| t[c] as u64).sum();
        (sum as f64 / (255.0 * self.texels.len() as f64)) as f32
    }
}

/// The image formats recognised by their first bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Png,
    Jpeg,
}

/// Recognise PNG and JPEG by their signatures.
pub fn sniff(bytes: &[u8]) -> Option<Format> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        Some(Format::Png)
    } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Some(Format::Jpeg)
    } else {
        None
    }
}

/// Decode a PNG or JPEG image (recognised by signature) to 8-bit RGBA.
/// `path` and `what` name the image in errors (`path` is the file holding
/// it, `what` says which image, e.g. "image 2 'albedo'").
pub fn decode_ldr(bytes: &[u8], path: &Path, what: &str, limits: &mut Limits) -> Result<Rgba8Image, ImportError> {
    match sniff(bytes) {
        Some(Format::Png) => decode_png(bytes, path, what, limits),
        Some(Format::Jpeg) => decode_jpeg(bytes, path, what, limits),
        None => Err(ImportError::malformed(path, format!("{what}: not a PNG or JPEG image"))),
    }
}

fn decode_png(bytes: &[u8], path: &Path, what: &str, limits: &mut Limits) -> Result<Rgba8Image, ImportError> {
    let bad = |e: png::DecodingError| ImportError::malformed(path, format!("{what}: PNG: {e}"));
    // The decoder's own limit covers its internal buffers (rows, metadata).
    let mut decoder = png::Decoder::new_with_limits(Cursor::new(bytes), png::Limits { bytes: 64 << 20 });
    let (w, h) = {
        let info = decoder.read_header_info().map_err(bad)?;
        (info.width, info.height)
    };
    limits.claim(w as u64, h as u64, 4, path, what)?;
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder.read_info().map_err(bad)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| ImportError::malformed(path, format!("{what}: PNG: size overflows")))?;
    // The output is at most 4 bytes per texel after normalize_to_color8.
    if size as u64 > 4 * w as u64 * h as u64 {
        return Err(ImportError::malformed(path, format!("{what}: PNG: unexpected output size")));
    }
    let mut buf = vec![0u8; size];
    let out = reader.next_frame(&mut buf).map_err(bad)?;
    let (ow, oh) = (out.width as usize, out.height as usize);
    let n = ow * oh;
    let line = out.line_size;
    let channels = match out.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => {
            return Err(ImportError::malformed(path, format!("{what}: PNG: palette not expanded")))
        }
    };
    if out.bit_depth != png::BitDepth::Eight || line < ow * channels || line * oh > buf.len() {
        return Err(ImportError::malformed(path, format!("{what}: PNG: unexpected decoded layout")));
    }
    let mut texels = Vec::with_capacity(n);
    for y in 0..oh {
        let row = &buf[y * line..y * line + ow * channels];
        texels.extend(row.chunks_exact(channels).map(|p| match channels {
            1 => [p[0], p[0], p[0], 255],
            2 => [p[0], p[0], p[0], p[1]],
            3 => [p[0], p[1], p[2], 255],
            _ => [p[0], p[1], p[2], p[3]],
        }));
    }
    Ok(Rgba8Image { width: ow as u32, height: oh as u32, texels })
}

fn decode_jpeg(bytes: &[u8], path: &Path, what: &str, limits: &mut Limits) -> Result<Rgba8Image, ImportError> {
    use zune_jpeg::zune_core::colorspace::ColorSpace;
    use zune_jpeg::zune_core::options::DecoderOptions;
    let bad = |e: zune_jpeg::errors::DecodeErrors| ImportError::malformed(path, format!("{what}: JPEG: {e:?}"));
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGBA)
        .set_max_width(limits.max_size as usize)
        .set_max_height(limits.max_size as usize);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(bytes, options);
    // The size check below runs on the header; but an image over the decoder's
    // own maximum is refused by decode_headers, so check it first by hand.
    if let Some((w, h)) = jpeg_frame_size(bytes) {
        limits.claim(w as u64, h as u64, 4, path, what)?;
    } else {
        decoder.decode_headers().map_err(bad)?;
        let (w, h) = decoder
            .dimensions()
            .ok_or_else(|| ImportError::malformed(path, format!("{what}: JPEG: no frame header")))?;
        limits.claim(w as u64, h as u64, 4, path, what)?;
    }
    let raw = decoder.decode().map_err(bad)?;
    let (w, h) =
        decoder.dimensions().ok_or_else(|| ImportError::malformed(path, format!("{what}: JPEG: no frame header")))?;
    // Greyscale images come out as one channel whatever was asked for.
    let n = w * h;
    let channels = if n > 0 && raw.len() % n == 0 { raw.len() / n } else { 0 };
    if !(1..=4).contains(&channels) {
        return Err(ImportError::malformed(
            path,
            format!("{what}: JPEG: {} bytes decoded for {w} x {h} texels", raw.len()),
        ));
    }
    Ok(Rgba8Image {
        width: w as u32,
        height: h as u32,
        texels: raw
            .chunks_exact(channels)
            .map(|p| match channels {
                1 => [p[0], p[0], p[0], 255],
                2 => [p[0], p[0], p[0], p[1]],
                3 => [p[0], p[1], p[2], 255],
                _ => [p[0], p[1], p[2], p[3]],
            })
            .collect(),
    })
}

/// The frame size from a JPEG's SOFn marker, found by walking the marker
/// segments; `None` where the walk does not find one.
fn jpeg_frame_size(bytes: &[u8]) -> Option<(u16, u16)> {
    let mut i = 2;
    while i + 4 <= bytes.len() {
        if bytes[i] != 0xFF {
            return None;
        }
        let marker = bytes[i + 1];
        if marker == 0xFF {
            i += 1;
            continue;
        }
        let len = u16::from_be_bytes([bytes[i + 2], bytes[i + 3]]) as usize;
        let is_sof = matches!(marker, 0xC0..=0xCF) && !matches!(marker, 0xC4 | 0xC8 | 0xCC);
        if is_sof {
            let s = bytes.get(i + 4..i + 9)?;
            let h = u16::from_be_bytes([s[1], s[2]]);
            let w = u16::from_be_bytes([s[3], s[4]]);
            return Some((w, h));
        }
        if marker == 0xDA || len < 2 {
            return None;
        }
        i += 2 + len;
    }
    None
}

/// Decode a Radiance RGBE (`.hdr`) image: flat, old-style run-length and
/// new-style (per-channel) run-length scanlines, resolution strings
/// `-Y h +X w` (the standard, rows from the top) and `+Y h`, `-X w` (flipped
/// on read). `EXPOSURE` is ignored, as most readers do; `FORMAT` must be
/// `32-bit_rle_rgbe` (or absent). Values are (m + 0.5) * 2^(e - 136), as
/// Radiance decodes them; e = 0 is black.
pub fn decode_hdr(bytes: &[u8], path: &Path, limits: &mut Limits) -> Result<Texture, ImportError> {
    let bad = |m: String| ImportError::malformed(path, format!("Radiance HDR: {m}"));
    // Header: lines up to an empty line, then the resolution line.
    let mut pos = 0usize;
    let next_line = |pos: &mut usize| -> Option<&[u8]> {
        let rest = bytes.get(*pos..)?;
        let end = rest.iter().take(4096).position(|&b| b == b'\n')?;
        *pos += end + 1;
        Some(&rest[..end])
    };
    let first = next_line(&mut pos).ok_or_else(|| bad("no header".into()))?;
    if !first.starts_with(b"#?") {
        return Err(bad("missing '#?RADIANCE' signature".into()));
    }
    loop {
        let line = next_line(&mut pos).ok_or_else(|| bad("truncated header".into()))?;
        if line.is_empty() {
            break;
        }
        if let Some(f) = line.strip_prefix(b"FORMAT=") {
            let f = String::from_utf8_lossy(f);
            if f.trim() != "32-bit_rle_rgbe" {
                return Err(bad(format!("FORMAT={} is not supported", f.trim())));
            }
        }
    }
    let res = next_line(&mut pos).ok_or_else(|| bad("no resolution line".into()))?;
    let res = String::from_utf8_lossy(res);
    let parts: Vec<&str> = res.split_whitespace().collect();
    let (flip_y, flip_x, height, width) = match parts.as_slice() {
        [ya, h, xa, w] if (*ya == "-Y" || *ya == "+Y") && (*xa == "+X" || *xa == "-X") => {
            let h: u64 = h.parse().map_err(|_| bad(format!("bad resolution '{res}'")))?;
            let w: u64 = w.parse().map_err(|_| bad(format!("bad resolution '{res}'")))?;
            (*ya == "+Y", *xa == "-X", h, w)
        }
        _ => return Err(bad(format!("resolution '{res}' is not supported (expected '-Y h +X w')"))),
    };
    limits.claim(width, height, 16, path, "environment map")?;
    let (w, h) = (width as usize, height as usize);
    let data = &bytes[pos..];
    let mut at = 0usize;
    let mut texels = Vec::with_capacity(w * h);
    let mut scan = vec![[0u8; 4]; w];
    for y in 0..h {
        read_rgbe_scanline(data, &mut at, &mut scan).map_err(|m| bad(format!("row {y} of {h}: {m}")))?;
        texels.extend(scan.iter().map(|&p| rgbe_to_rgba(p)));
    }
    if flip_y {
        let rows: Vec<&[[f32; 4]]> = texels.chunks_exact(w).rev().collect();
        texels = rows.concat();
    }
    if flip_x {
        for row in texels.chunks_exact_mut(w) {
            row.reverse();
        }
    }
    Ok(Texture {
        name: path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        width: width as u32,
        height: height as u32,
        data: TextureData::RgbaF32(texels),
    })
}

fn rgbe_to_rgba(p: [u8; 4]) -> [f32; 4] {
    if p[3] == 0 {
        return [0.0, 0.0, 0.0, 1.0];
    }
    let f = 2f32.powi(p[3] as i32 - 136);
    [(p[0] as f32 + 0.5) * f, (p[1] as f32 + 0.5) * f, (p[2] as f32 + 0.5) * f, 1.0]
}

/// Read one scanline of `scan.len()` RGBE pixels at `data[*at..]`.
fn read_rgbe_scanline(data: &[u8], at: &mut usize, scan: &mut [[u8; 4]]) -> Result<(), String> {
    let w = scan.len();
    let truncated = || "truncated".to_string();
    let head = data.get(*at..*at + 4).ok_or_else(truncated)?;
    let new_rle = (8..=0x7fff).contains(&w) && head[0] == 2 && head[1] == 2 && head[2] & 0x80 == 0;
    if new_rle {
        let len = ((head[2] as usize) << 8) | head[3] as usize;
        if len != w {
            return Err(format!("run-length scanline of {len} pixels, {w} expected"));
        }
        *at += 4;
        for c in 0..4 {
            let mut x = 0;
            while x < w {
                let count = *data.get(*at).ok_or_else(truncated)? as usize;
                *at += 1;
                if count > 128 {
                    let n = count - 128;
                    if x + n > w {
                        return Err("run overruns the scanline".into());
                    }
                    let v = *data.get(*at).ok_or_else(truncated)?;
                    *at += 1;
                    for p in &mut scan[x..x + n] {
                        p[c] = v;
                    }
                    x += n;
                } else {
                    if count == 0 || x + count > w {
                        return Err("bad literal run length".into());
                    }
                    let src = data.get(*at..*at + count).ok_or_else(truncated)?;
                    *at += count;
                    for (p, &v) in scan[x..x + count].iter_mut().zip(src) {
                        p[c] = v;
                    }
                    x += count;
                }
            }
        }
        return Ok(());
    }
    // Flat pixels, with old-style runs: (1, 1, 1, n) repeats the previous
    // pixel n << shift times, consecutive run pixels shifting by 8 more.
    let mut x = 0;
    let mut shift = 0u32;
    while x < w {
        let p = data.get(*at..*at + 4).ok_or_else(truncated)?;
        *at += 4;
        let p = [p[0], p[1], p[2], p[3]];
        if p[0] == 1 && p[1] == 1 && p[2] == 1 {
            if x == 0 || shift > 16 {
                return Err("bad old-style run".into());
            }
            let n = (p[3] as usize) << shift;
            if x + n > w {
                return Err("run overruns the scanline".into());
            }
            let prev = scan[x - 1];
            scan[x..x + n].fill(prev);
            x += n;
            shift += 8;
        } else {
            scan[x] = p;
            x += 1;
            shift = 0;
        }
    }
    Ok(())
}

/// Read the first layer of an OpenEXR file that has R, G and B (A optional,
/// default 1) channels, as linear f32 RGBA rows from the top of the data
/// window. The header's size is checked against `limits` before reading.
pub fn read_exr(path: &Path, limits: &mut Limits) -> Result<Texture, ImportError> {
    use exr::prelude::*;
    let map_err = |e: exr::error::Error| match e {
        exr::error::Error::Io(source) => ImportError::io(path, source),
        e => ImportError::malformed(path, format!("OpenEXR: {e}")),
    };
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(map_err)?;
    let layer = meta
        .headers
        .iter()
        .find(|h| {
            let has = |n: &str| h.channels.list.iter().any(|c| c.name.eq_case_insensitive(n));
            has("R") && has("G") && has("B") && !h.deep
        })
        .ok_or_else(|| ImportError::malformed(path, "OpenEXR: no layer with R, G, B channels"))?;
    let size = layer.layer_size;
    limits.claim(size.0 as u64, size.1 as u64, 16, path, "environment map")?;
    let row = size.0.max(1);
    let image = read_first_rgba_layer_from_file(
        path,
        |resolution, _| vec![[0.0f32, 0.0, 0.0, 1.0]; resolution.width() * resolution.height()],
        move |pixels: &mut Vec<[f32; 4]>, pos, (r, g, b, a): (f32, f32, f32, f32)| {
            // The layer size was checked against the header above.
            if let Some(p) = pixels.get_mut(pos.y() * row + pos.x()) {
                *p = [r, g, b, a];
            }
        },
    )
    .map_err(map_err)?;
    let layer = image.layer_data;
    let (w, h) = (layer.size.width(), layer.size.height());
    if (w, h) != (size.0, size.1) || layer.channel_data.pixels.len() != w * h {
        return Err(ImportError::malformed(path, "OpenEXR: the layer read differs from its header"));
    }
    Ok(Texture {
        name: path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        width: w as u32,
        height: h as u32,
        data: TextureData::RgbaF32(layer.channel_data.pixels),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgbe_decodes_as_radiance_does() {
        assert_eq!(rgbe_to_rgba([0, 0, 0, 0]), [0.0, 0.0, 0.0, 1.0]);
        // 128 * 2^(129 - 136) = 1, plus half a step.
        let v = rgbe_to_rgba([128, 64, 0, 129]);
        assert_eq!(v, [128.5 / 128.0, 64.5 / 128.0, 0.5 / 128.0, 1.0]);
    }

    #[test]
    fn scanlines_reject_overruns_and_truncation() {
        let mut scan = vec![[0u8; 4]; 8];
        // New-style header, then a run longer than the line.
        let data = [2, 2, 0, 8, 128 + 9, 7];
        assert!(read_rgbe_scanline(&data, &mut 0, &mut scan).is_err());
        let data = [2, 2, 0, 8, 128 + 8];
        assert!(read_rgbe_scanline(&data, &mut 0, &mut scan).is_err());
        // Flat, with an old-style run of the previous pixel.
        let mut scan = vec![[0u8; 4]; 4];
        let data = [9, 8, 7, 130, 1, 1, 1, 3];
        read_rgbe_scanline(&data, &mut 0, &mut scan).unwrap();
        assert!(scan.iter().all(|p| *p == [9, 8, 7, 130]));
        let data = [1, 1, 1, 3];
        assert!(read_rgbe_scanline(&data, &mut 0, &mut scan).is_err());
    }

    #[test]
    fn jpeg_frame_size_walks_markers() {
        let mut j = vec![0xFF, 0xD8, 0xFF, 0xE0, 0, 4, 0, 0];
        j.extend_from_slice(&[0xFF, 0xC0, 0, 11, 8, 0x01, 0x00, 0x02, 0x00, 3]);
        assert_eq!(jpeg_frame_size(&j), Some((512, 256)));
        assert_eq!(jpeg_frame_size(&j[..12]), None);
    }

    #[test]
    fn limits_check_size_then_budget() {
        let mut l = Limits { max_size: 16, budget: 1000, left: 1000 };
        let p = Path::new("x.png");
        assert!(matches!(l.claim(17, 1, 4, p, "i"), Err(ImportError::ImageTooLarge { .. })));
        l.claim(10, 10, 4, p, "i").unwrap();
        assert_eq!(l.left, 600);
        assert!(matches!(l.claim(16, 16, 4, p, "i"), Err(ImportError::MemoryBudget { .. })));
        assert!(l.claim(0, 4, 4, p, "i").is_err());
    }

    /// A hand-made baseline JPEG: one 8 x 8 grey block (DC 0 -> 128).
    fn grey_jpeg() -> Vec<u8> {
        let mut j = vec![0xFF, 0xD8];
        // DQT: table 0, all ones.
        j.extend_from_slice(&[0xFF, 0xDB, 0, 67, 0]);
        j.extend_from_slice(&[1; 64]);
        // SOF0: 8 bit, 8 x 8, one component (id 1, 1x1, table 0).
        j.extend_from_slice(&[0xFF, 0xC0, 0, 11, 8, 0, 8, 0, 8, 1, 1, 0x11, 0]);
        // DHT: DC table 0 and AC table 0, one code of length 1 for symbol 0.
        for class in [0x00, 0x10] {
            j.extend_from_slice(&[0xFF, 0xC4, 0, 20, class, 1]);
            j.extend_from_slice(&[0; 15]);
            j.push(0);
        }
        // SOS, then DC category 0 ('0') and EOB ('0'), padded with ones.
        j.extend_from_slice(&[0xFF, 0xDA, 0, 8, 1, 1, 0x00, 0, 63, 0]);
        j.extend_from_slice(&[0x3F, 0xFF, 0xD9]);
        j
    }

    #[test]
    fn jpeg_decodes_to_rgba() {
        let mut l = Limits { max_size: 16, budget: 1 << 20, left: 1 << 20 };
        let img = decode_ldr(&grey_jpeg(), Path::new("g.jpg"), "image", &mut l).unwrap();
        assert_eq!((img.width, img.height), (8, 8));
        for t in &img.texels {
            assert!(t[0].abs_diff(128) <= 1 && t[0] == t[1] && t[1] == t[2], "{t:?}");
            assert_eq!(t[3], 255);
        }
        assert_eq!(l.left, (1 << 20) - 256);
        // Over the size limit: refused from the frame header.
        l.max_size = 4;
        assert!(matches!(
            decode_ldr(&grey_jpeg(), Path::new("g.jpg"), "image", &mut l),
            Err(ImportError::ImageTooLarge { width: 8, .. })
        ));
    }
}
