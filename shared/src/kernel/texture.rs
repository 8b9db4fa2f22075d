//! Texture lookups: byte (RGBA8) and float (RGBA f32) images, bilinear or
//! nearest, repeated, clamped or mirrored, through an optional affine
//! transform of either coordinate set (glTF samplers and
//! KHR_texture_transform); sRGB decoding.

use crate::layout::{texture_format, texture_sampling, KTexture, KTriVerts, KernelGlobals};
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

/// The texture coordinates of a surface point, set 0 and set 1 (zero
/// where the scene has no set 1).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TexCoords(pub [Vec2; 2]);

impl TexCoords {
    /// Set 0 only (set 1 zero).
    #[inline(always)]
    pub fn set0(uv: Vec2) -> TexCoords {
        TexCoords([uv, Vec2::ZERO])
    }

    /// Both sets interpolated over triangle `tv` with barycentric weights
    /// `w = 1 - u - v`, `u` and `v`.
    #[inline(always)]
    pub fn at(kg: &KernelGlobals<'_>, tv: &KTriVerts, u: f32, v: f32) -> TexCoords {
        let w = 1.0 - u - v;
        let t = |i: usize| Vec2::from_array(kg.uvs[tv.v[i] as usize]);
        let uv0 = w * t(0) + u * t(1) + v * t(2);
        let uv1 = match (kg.uvs1.get(tv.v[0] as usize), kg.uvs1.get(tv.v[1] as usize), kg.uvs1.get(tv.v[2] as usize)) {
            (Some(a), Some(b), Some(c)) => {
                w * Vec2::from_array(*a) + u * Vec2::from_array(*b) + v * Vec2::from_array(*c)
            }
            _ => Vec2::ZERO,
        };
        TexCoords([uv0, uv1])
    }
}

/// Linear RGBA of texture `tex` at the surface's coordinates `tc`: the
/// texture's coordinate set, through its transform, wrapped and filtered as
/// its `sampling` says. `tex` must be a valid index, which the arena
/// decoder guarantees for every index stored in the arena. Always inlined,
/// as is the sky's lookup (`light::env_lookup`), so that it runs in the
/// kernel's instruction set: out of line it is compiled for the baseline.
#[inline(always)]
pub fn eval_texture(kg: &KernelGlobals<'_>, tex: u32, tc: &TexCoords) -> Vec4 {
    let Some(t) = kg.textures.get(tex as usize) else {
        return Vec4::ONE;
    };
    let s = t.sampling;
    let mut uv = tc.0[usize::from(s & texture_sampling::UV_SET_1 != 0)];
    if s & texture_sampling::TRANSFORM != 0 {
        let m = &t.transform;
        uv = Vec2::new(m[0] * uv.x + m[1] * uv.y + m[2], m[3] * uv.x + m[4] * uv.y + m[5]);
    }
    lookup(kg, t, uv)
}

/// The continuous texel coordinate of `c` (in [0, 1] over the image) for
/// `n` texels and wrap mode `wrap`: texel centres at half-integers.
#[inline(always)]
fn texel_coord(c: f32, n: i64, wrap: u32) -> f32 {
    match wrap {
        texture_sampling::CLAMP => c.clamp(0.0, 1.0) * n as f32 - 0.5,
        texture_sampling::MIRROR => {
            let m = c - 2.0 * (0.5 * c).floor();
            (if m > 1.0 { 2.0 - m } else { m }) * n as f32 - 0.5
        }
        _ => (c - c.floor()) * n as f32 - 0.5,
    }
}

/// Texel index `i` of `n` wrapped: around for `REPEAT`, to the edge
/// otherwise (a mirrored coordinate is in [0, 1], so its neighbours past
/// the edge are the edge texels mirrored). A repeated coordinate's two
/// texels are at most one image away (`texel_coord` puts it in [-0.5,
/// n - 0.5]), so an addition or a subtraction wraps them, not a 64-bit
/// division per texel; the division stays for any other index.
#[inline(always)]
fn texel_index(i: i64, n: i64, wrap: u32) -> i64 {
    if wrap != texture_sampling::REPEAT {
        return i.clamp(0, n - 1);
    }
    let j = if i < 0 {
        i + n
    } else if i >= n {
        i - n
    } else {
        i
    };
    if (0..n).contains(&j) {
        j
    } else {
        i.rem_euclid(n)
    }
}

/// Texture `t` at `uv` (u to the right, v down the rows), after any
/// transform. NaN coordinates map to texel 0 through the casts.
#[inline(always)]
fn lookup(kg: &KernelGlobals<'_>, t: &KTexture, uv: Vec2) -> Vec4 {
    let (w, h) = (t.width as i64, t.height as i64);
    let s = t.sampling;
    let (wrap_u, wrap_v) =
        (s & texture_sampling::WRAP_MASK, (s >> texture_sampling::WRAP_V_SHIFT) & texture_sampling::WRAP_MASK);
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
    let x = texel_coord(uv.x, w, wrap_u);
    let y = texel_coord(uv.y, h, wrap_v);
    if s & texture_sampling::NEAREST != 0 {
        let (c, r) = ((x + 0.5).floor() as i64, (y + 0.5).floor() as i64);
        return fetch(texel_index(c, w, wrap_u), texel_index(r, h, wrap_v));
    }
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let (c0, c1) = (texel_index(x0, w, wrap_u), texel_index(x0 + 1, w, wrap_u));
    let (r0, r1) = (texel_index(y0, h, wrap_v), texel_index(y0 + 1, h, wrap_v));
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

    /// A 4 x 2 linear byte texture whose texels are all different, looked
    /// up with `sampling` and `transform`.
    fn lookup_with(sampling: u32, transform: [f32; 6], tc: TexCoords) -> Vec4 {
        let kd = crate::layout::KernelData {
            byte_texels: (0..8u8).map(|i| [10 * i, 100 + i, 200 - i, 255 - 20 * i]).collect(),
            textures: vec![KTexture {
                offset: 0,
                width: 4,
                height: 2,
                format: texture_format::RGBA8_LINEAR,
                sampling,
                transform,
            }],
            ..Default::default()
        };
        eval_texture(&kd.view(), 0, &tc)
    }

    fn at(u: f32, v: f32) -> TexCoords {
        TexCoords::set0(Vec2::new(u, v))
    }

    /// Texel `i` of the test texture as the lookup decodes it.
    fn texel(i: u8) -> Vec4 {
        Vec4::new((10 * i) as f32, (100 + i) as f32, (200 - i) as f32, (255 - 20 * i) as f32) / 255.0
    }

    /// Repeat, clamp and mirror each map coordinates outside [0, 1] as
    /// glTF's samplers do, in u and in v independently; nearest filtering
    /// gives the texel the point falls in.
    #[test]
    fn wrap_modes_and_nearest_filtering() {
        use texture_sampling::*;
        let v_shift = |w: u32| w << WRAP_V_SHIFT;
        let none = [0.0; 6];
        let pairs = [
            (REPEAT, (1.3, 0.7), (0.3, 0.7)),
            (REPEAT, (-0.2, 0.7), (0.8, 0.7)),
            (CLAMP, (1.7, 0.7), (1.0, 0.7)),
            (CLAMP, (-3.0, 0.3), (0.0, 0.3)),
            (MIRROR, (1.2, 0.6), (0.8, 0.6)),
            (MIRROR, (-0.3, 0.6), (0.3, 0.6)),
            (MIRROR, (2.4, 0.6), (0.4, 0.6)),
        ];
        for (wrap, (u, v), (u_in, v_in)) in pairs {
            for nearest in [0, NEAREST] {
                let got = lookup_with(wrap | nearest, none, at(u, v));
                let want = lookup_with(wrap | nearest, none, at(u_in, v_in));
                assert!((got - want).abs().max_element() < 1e-5, "u wrap {wrap}: {u} gives {got}, {u_in} {want}");
                let got = lookup_with(v_shift(wrap) | nearest, none, at(v, u));
                let want = lookup_with(v_shift(wrap) | nearest, none, at(v_in, u_in));
                assert!((got - want).abs().max_element() < 1e-5, "v wrap {wrap}: {u} gives {got}, {u_in} {want}");
            }
        }
        // Nearest: the texel the point is in, exactly; bilinear at a texel
        // centre gives that texel too.
        assert_eq!(lookup_with(NEAREST, none, at(0.3, 0.2)), texel(1));
        assert_eq!(lookup_with(NEAREST, none, at(0.99, 0.9)), texel(7));
        assert_eq!(lookup_with(0, none, at(0.375, 0.75)), texel(5));
        // Bilinear between two texels: their mean; clamped at the edge: the edge texel.
        let mid = lookup_with(0, none, at(0.25, 0.25));
        assert!((mid - 0.5 * (texel(0) + texel(1))).abs().max_element() < 1e-6, "{mid}");
        assert_eq!(lookup_with(CLAMP, none, at(0.0, 0.25)), texel(0));
        // Repeat wraps across the edge: between the last and the first texel.
        let seam = lookup_with(0, none, at(0.0, 0.25));
        assert!((seam - 0.5 * (texel(3) + texel(0))).abs().max_element() < 1e-6, "{seam}");
    }

    /// Repeated texel indices wrap as the Euclidean remainder does, near
    /// the image (one addition) and far from it (the division).
    #[test]
    fn repeated_indices_wrap_as_the_remainder() {
        for n in [1, 2, 3, 7, 256] {
            for i in (-3 * n - 2..=3 * n + 2).chain([i64::MIN + 1, i64::MAX]) {
                assert_eq!(texel_index(i, n, texture_sampling::REPEAT), i.rem_euclid(n), "{i} of {n}");
            }
        }
    }

    /// The transform maps the coordinates before the lookup, and set 1
    /// reads the second coordinates.
    #[test]
    fn transforms_and_coordinate_sets() {
        use texture_sampling::*;
        let m = [0.5, -0.25, 0.125, 0.75, 2.0, -0.375];
        for (u, v) in [(0.1, 0.2), (0.7, 0.9), (-0.4, 1.3)] {
            let got = lookup_with(TRANSFORM, m, at(u, v));
            let want = lookup_with(0, [0.0; 6], at(m[0] * u + m[1] * v + m[2], m[3] * u + m[4] * v + m[5]));
            assert_eq!(got, want, "at ({u}, {v})");
        }
        // Without the flag the transform is not applied.
        assert_eq!(lookup_with(0, m, at(0.1, 0.2)), lookup_with(0, [0.0; 6], at(0.1, 0.2)));
        let two = TexCoords([Vec2::new(0.1, 0.2), Vec2::new(0.6, 0.8)]);
        assert_eq!(lookup_with(UV_SET_1, [0.0; 6], two), lookup_with(0, [0.0; 6], at(0.6, 0.8)));
        assert_eq!(lookup_with(0, [0.0; 6], two), lookup_with(0, [0.0; 6], at(0.1, 0.2)));
    }
}
