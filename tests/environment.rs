//! Environment maps: Radiance HDR (flat and run-length encoded) and
//! OpenEXR, read with rows from the top, and their bad input. Every file
//! is written by the test itself into a temporary folder.

use phitrace::import::{self, ImportError};
use phitrace::scene::TextureData;
use std::path::Path;

/// Radiance's float -> RGBE.
fn rgbe(c: [f32; 3]) -> [u8; 4] {
    let m = c[0].max(c[1]).max(c[2]);
    if m < 1e-32 {
        return [0; 4];
    }
    let e = m.log2().floor() as i32 + 1;
    let scale = 256.0 / 2f32.powi(e);
    [(c[0] * scale) as u8, (c[1] * scale) as u8, (c[2] * scale) as u8, (e + 128) as u8]
}

fn env_pixels(w: usize, h: usize) -> Vec<[f32; 3]> {
    (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            [0.01 + x as f32 * 0.37, 1.0 + y as f32 * 2.5, if x < 4 { 7.0 } else { 0.05 }]
        })
        .collect()
}

/// Write an .hdr, flat or with new-style run-length scanlines.
fn write_hdr(path: &Path, w: usize, h: usize, px: &[[f32; 3]], rle: bool) {
    let mut out = format!("#?RADIANCE\nFORMAT=32-bit_rle_rgbe\nEXPOSURE=1.0\n\n-Y {h} +X {w}\n").into_bytes();
    for y in 0..h {
        let row: Vec<[u8; 4]> = px[y * w..(y + 1) * w].iter().map(|&c| rgbe(c)).collect();
        if !rle {
            row.iter().for_each(|p| out.extend_from_slice(p));
            continue;
        }
        out.extend_from_slice(&[2, 2, (w >> 8) as u8, (w & 255) as u8]);
        for c in 0..4 {
            let vals: Vec<u8> = row.iter().map(|p| p[c]).collect();
            let mut x = 0;
            while x < w {
                // A run where at least 3 equal values start, else a literal.
                let mut run = 1;
                while x + run < w && run < 127 && vals[x + run] == vals[x] {
                    run += 1;
                }
                if run >= 3 {
                    out.extend_from_slice(&[128 + run as u8, vals[x]]);
                    x += run;
                } else {
                    let mut n = 1;
                    while x + n < w && n < 128 {
                        if x + n + 2 < w && vals[x + n] == vals[x + n + 1] && vals[x + n] == vals[x + n + 2] {
                            break;
                        }
                        n += 1;
                    }
                    out.push(n as u8);
                    out.extend_from_slice(&vals[x..x + n]);
                    x += n;
                }
            }
        }
    }
    std::fs::write(path, out).unwrap();
}

fn check_env(path: &Path, w: usize, h: usize, px: &[[f32; 3]], rel: f32) {
    let t = import::load_environment(path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((t.width as usize, t.height as usize), (w, h));
    let TextureData::RgbaF32(texels) = &t.data else { panic!("float texels expected") };
    for (i, (g, want)) in texels.iter().zip(px).enumerate() {
        let m = want[0].max(want[1]).max(want[2]);
        for c in 0..3 {
            assert!((g[c] - want[c]).abs() <= rel * m, "texel {i} channel {c}: {} vs {}", g[c], want[c]);
        }
        assert_eq!(g[3], 1.0);
    }
}

#[test]
fn hdr_round_trip_flat_and_rle() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (16, 5);
    let px = env_pixels(w, h);
    for rle in [false, true] {
        let p = dir.path().join(format!("env{rle}.hdr"));
        write_hdr(&p, w, h, &px, rle);
        // RGBE keeps 8 bits of mantissa for the largest channel.
        check_env(&p, w, h, &px, 1.0 / 128.0);
    }
    // A truncated file is an error naming the file and the row.
    let p = dir.path().join("envtrue.hdr");
    let bytes = std::fs::read(&p).unwrap();
    let cut = dir.path().join("cut.hdr");
    std::fs::write(&cut, &bytes[..bytes.len() - 20]).unwrap();
    let e = import::load_environment(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.hdr") && e.contains("truncated"), "{e}");
    // A header claiming a huge size is refused before allocating.
    let huge = dir.path().join("huge.hdr");
    std::fs::write(&huge, "#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 100000 +X 100000\n").unwrap();
    let e = import::load_environment(&huge).unwrap_err();
    assert!(matches!(e, ImportError::ImageTooLarge { width: 100000, height: 100000, .. }), "{e}");
    assert!(e.to_string().contains("100000 x 100000"));
}

#[test]
fn exr_environment_reads_rows_from_the_top() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (8, 4);
    let px = env_pixels(w, h);
    let p = dir.path().join("env.exr");
    let px2 = px.clone();
    exr::prelude::write_rgba_file(&p, w, h, move |x, y| {
        let c = px2[y * w + x];
        (c[0], c[1], c[2], 1.0f32)
    })
    .unwrap();
    check_env(&p, w, h, &px, 1e-6);
    // An RGB-only file (no alpha) too.
    let p = dir.path().join("rgb.exr");
    let px3 = px.clone();
    exr::prelude::write_rgb_file(&p, w, h, move |x, y| {
        let c = px3[y * w + x];
        (c[0], c[1], c[2])
    })
    .unwrap();
    check_env(&p, w, h, &px, 1e-6);
    let bad = dir.path().join("bad.exr");
    std::fs::write(&bad, b"v/1\x01\x02\x00\x00garbage").unwrap();
    let e = import::load_environment(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.exr"), "{e}");
}
