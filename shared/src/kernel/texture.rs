//! Texture lookups: bilinear filtering of byte (RGBA8) and float (RGBA f32)
//! images, repeat wrapping, sRGB decoding.

use crate::layout::{texture_format, KernelGlobals};
use glam::{Vec2, Vec4};
use std::sync::OnceLock;

/// sRGB-encoded byte to linear, via a 256-entry table.
#[inline]
pub fn srgb_to_linear(c: u8) -> f32 {
    static TABLE: OnceLock<[f32; 256]> = OnceLock::new();
    TABLE.get_or_init(|| {
        std::array::from_fn(|i| {
            let c = i as f32 / 255.0;
            if c <= 0.04045 {
                c / 12.92
            } else {
                ((c + 0.055) / 1.055).powf(2.4)
            }
        })
    })[c as usize]
}

/// How texture coordinates outside [0, 1) are mapped in v.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum WrapV {
    Repeat,
    /// Clamp to the first and last row (equirectangular maps).
    Clamp,
}

/// Linear RGBA of texture `tex` at `uv` (u to the right, v down the rows),
/// bilinearly filtered, wrapping in u. `tex` must be a valid index, which
/// the arena decoder guarantees for every index stored in the arena.
#[inline]
pub fn eval_texture(kg: &KernelGlobals<'_>, tex: u32, uv: Vec2, wrap_v: WrapV) -> Vec4 {
    let Some(t) = kg.textures.get(tex as usize) else {
        return Vec4::ONE;
    };
    let (w, h) = (t.width as i64, t.height as i64);
    // Texel centres sit at half-integers; NaN maps to 0 through the casts.
    let x = (uv.x - uv.x.floor()) * w as f32 - 0.5;
    let y = match wrap_v {
        WrapV::Repeat => (uv.y - uv.y.floor()) * h as f32 - 0.5,
        WrapV::Clamp => uv.y.clamp(0.0, 1.0) * h as f32 - 0.5,
    };
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let col = |i: i64| i.rem_euclid(w);
    let row = |i: i64| match wrap_v {
        WrapV::Repeat => i.rem_euclid(h),
        WrapV::Clamp => i.clamp(0, h - 1),
    };
    let (c0, c1, r0, r1) = (col(x0), col(x0 + 1), row(y0), row(y0 + 1));
    let fetch = |c: i64, r: i64| -> Vec4 {
        let i = t.offset as usize + (r * w + c) as usize;
        match t.format {
            texture_format::RGBA32F => kg.float_texels.get(i).map_or(Vec4::ZERO, |p| Vec4::from_array(*p)),
            f => kg.byte_texels.get(i).map_or(Vec4::ZERO, |p| {
                if f == texture_format::RGBA8_SRGB {
                    Vec4::new(srgb_to_linear(p[0]), srgb_to_linear(p[1]), srgb_to_linear(p[2]), p[3] as f32 / 255.0)
                } else {
                    Vec4::new(p[0] as f32, p[1] as f32, p[2] as f32, p[3] as f32) / 255.0
                }
            }),
        }
    };
    let top = fetch(c0, r0).lerp(fetch(c1, r0), fx);
    let bottom = fetch(c0, r1).lerp(fetch(c1, r1), fx);
    top.lerp(bottom, fy)
}
