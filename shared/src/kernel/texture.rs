//! Texture lookups: bilinear filtering of byte (RGBA8) and float (RGBA f32)
//! images, repeat wrapping, sRGB decoding.

use crate::layout::{texture_format, KernelGlobals};
use glam::{Vec2, Vec4};

/// sRGB-encoded byte to linear, from a table: entry `i` is the sRGB
/// transfer function (IEC 61966-2-1) of `i / 255`, computed in f64 and
/// rounded once to f32. Kept as literals rather than computed with `powf`
/// so that images do not depend on the system's libm.
#[inline]
pub fn srgb_to_linear(c: u8) -> f32 {
    SRGB_TO_LINEAR[c as usize]
}

#[rustfmt::skip]
#[allow(clippy::excessive_precision)]
const SRGB_TO_LINEAR: [f32; 256] = [
    0.0, 0.000303527, 0.000607054, 0.000910581, 0.001214108, 0.001517635, 0.001821162, 0.0021246888,
    0.002428216, 0.0027317428, 0.00303527, 0.0033465358, 0.0036765074, 0.004024717, 0.004391442, 0.0047769533,
    0.0051815165, 0.0056053917, 0.006048833, 0.0065120906, 0.00699541, 0.007499032, 0.008023193, 0.008568126,
    0.009134059, 0.009721218, 0.010329823, 0.010960094, 0.011612245, 0.012286488, 0.0129830325, 0.013702083,
    0.014443844, 0.015208514, 0.015996294, 0.016807375, 0.017641954, 0.01850022, 0.019382361, 0.020288562,
    0.02121901, 0.022173885, 0.023153367, 0.024157632, 0.02518686, 0.026241222, 0.027320892, 0.02842604,
    0.029556835, 0.030713445, 0.031896032, 0.033104766, 0.034339808, 0.035601314, 0.03688945, 0.038204372,
    0.039546236, 0.0409152, 0.04231141, 0.04373503, 0.045186203, 0.046665087, 0.048171826, 0.049706567,
    0.051269457, 0.052860647, 0.054480277, 0.05612849, 0.05780543, 0.059511237, 0.061246052, 0.063010015,
    0.064803265, 0.06662594, 0.06847817, 0.070360094, 0.07227185, 0.07421357, 0.07618538, 0.07818742,
    0.08021982, 0.08228271, 0.08437621, 0.08650046, 0.08865558, 0.09084171, 0.093058966, 0.09530747,
    0.09758735, 0.099898726, 0.10224173, 0.104616486, 0.107023105, 0.10946171, 0.11193243, 0.114435375,
    0.116970666, 0.11953843, 0.122138776, 0.12477182, 0.12743768, 0.13013647, 0.13286832, 0.13563333,
    0.13843161, 0.14126329, 0.14412847, 0.14702727, 0.14995979, 0.15292615, 0.15592647, 0.15896083,
    0.16202937, 0.1651322, 0.1682694, 0.17144111, 0.1746474, 0.17788842, 0.18116425, 0.18447499,
    0.18782078, 0.19120169, 0.19461784, 0.19806932, 0.20155625, 0.20507874, 0.20863687, 0.21223076,
    0.2158605, 0.2195262, 0.22322796, 0.22696587, 0.23074006, 0.23455058, 0.23839757, 0.24228112,
    0.24620132, 0.25015828, 0.2541521, 0.25818285, 0.26225066, 0.2663556, 0.2704978, 0.2746773,
    0.27889428, 0.28314874, 0.28744084, 0.29177064, 0.29613826, 0.30054379, 0.3049873, 0.30946892,
    0.31398872, 0.31854677, 0.3231432, 0.3277781, 0.33245152, 0.33716363, 0.34191442, 0.34670407,
    0.3515326, 0.35640013, 0.3613068, 0.3662526, 0.3712377, 0.37626213, 0.38132602, 0.38642943,
    0.39157248, 0.39675522, 0.40197778, 0.4072402, 0.4125426, 0.41788507, 0.42326766, 0.4286905,
    0.43415365, 0.43965718, 0.4452012, 0.4507858, 0.45641103, 0.462077, 0.4677838, 0.47353148,
    0.47932017, 0.48514995, 0.49102086, 0.49693298, 0.5028865, 0.50888133, 0.5149177, 0.52099556,
    0.5271151, 0.5332764, 0.5394795, 0.54572445, 0.55201143, 0.5583404, 0.5647115, 0.57112485,
    0.57758045, 0.58407843, 0.59061885, 0.59720176, 0.60382736, 0.61049557, 0.6172066, 0.6239604,
    0.63075715, 0.63759685, 0.6444797, 0.65140563, 0.65837485, 0.6653873, 0.67244315, 0.6795425,
    0.6866853, 0.69387174, 0.7011019, 0.70837575, 0.7156935, 0.7230551, 0.73046076, 0.7379104,
    0.7454042, 0.7529422, 0.7605245, 0.76815116, 0.7758222, 0.7835378, 0.7912979, 0.7991027,
    0.80695224, 0.8148466, 0.82278574, 0.8307699, 0.838799, 0.8468732, 0.8549926, 0.8631572,
    0.8713671, 0.8796224, 0.8879231, 0.8962694, 0.9046612, 0.91309863, 0.92158186, 0.9301109,
    0.9386857, 0.9473065, 0.9559733, 0.9646863, 0.9734453, 0.9822506, 0.9911021, 1.0,
];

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

#[cfg(test)]
mod tests {
    use super::*;

    /// The table is the transfer function to within rounding: every entry
    /// is the f32 nearest to the f64 value (half an ulp, and a little for
    /// f64's own `powf`).
    #[test]
    fn srgb_table_is_the_transfer_function() {
        for i in 0..=255u8 {
            let c = f64::from(i) / 255.0;
            let exact = if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) };
            let got = f64::from(srgb_to_linear(i));
            let ulp = f64::from(f32::EPSILON) * exact.max(f64::from(f32::MIN_POSITIVE));
            assert!((got - exact).abs() <= 0.5 * ulp * 1.0001, "entry {i}: {got} against {exact}");
        }
        assert_eq!(srgb_to_linear(0), 0.0);
        assert_eq!(srgb_to_linear(255), 1.0);
    }
}
