//! Wavefront MTL libraries: reading them (`parse_mtl`, later definitions
//! win) and turning a material as written into a scene material
//! (`convert_material`), its textures loaded once per file.
//!
//! Read: `Kd` base colour (and `map_Kd`, sRGB, multiplying it), `Ke`
//! emission (and `map_Ke`; a `map_Ke` without `Ke` emits 1), `Ns` gives
//! roughness = sqrt(2 / (Ns + 2)), `Pr` (PBR extension) overrides it, `Pm` >=
//! 0.5 makes a conductor with `Kd` as F0, and `illum` 4, 6, 7 or 9 or a
//! transparency over one half (`d` < 0.5, or `Tr` > 0.5 where `d` is absent)
//! makes glass: a dielectric with index `Ni` (1.5 when absent or < 1).
//!
//! Note on `Ns`: sqrt(2 / (Ns + 2)) is the Beckmann alpha equivalent to a
//! Phong exponent; as issue 3 specifies, it is stored as the perceptual
//! roughness, so the kernel's GGX alpha (its square) is 2 / (Ns + 2).
//!
//! A value that is not a number, a colour that is not RGB, or a statement
//! before any `newmtl` is an error naming the file and line; statements not
//! read are counted in the report, never silently dropped. The tests below
//! check the skipping of map options; `tests/import.rs` the materials of
//! real files.

use super::image::{decode_ldr, Limits};
use super::{Folder, ImportError, ImportReport};
use crate::scene::{Material, MaterialKind, Scene};
use glam::Vec3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// One MTL material as written.
#[derive(Clone, Debug, Default)]
pub(super) struct Mtl {
    kd: Option<Vec3>,
    ke: Option<Vec3>,
    map_kd: Option<String>,
    map_ke: Option<String>,
    ns: Option<f32>,
    pr: Option<f32>,
    pm: Option<f32>,
    ni: Option<f32>,
    d: Option<f32>,
    tr: Option<f32>,
    illum: Option<i32>,
    /// The MTL file it came from (for messages).
    file: PathBuf,
}

/// Read an MTL library into `mtls` (later definitions win).
pub(super) fn parse_mtl(
    file: &Path,
    max_file_bytes: u64,
    mtls: &mut HashMap<String, Mtl>,
    report: &mut ImportReport,
) -> Result<(), ImportError> {
    let text = super::read_input(file, max_file_bytes)?;
    let text = String::from_utf8_lossy(&text);
    let mut current: Option<String> = None;
    let mut unknown = 0usize;
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let at = |m: String| ImportError::malformed(file, format!("line {}: {m}", n + 1));
        let (key, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
        let rest = rest.trim();
        if key == "newmtl" {
            mtls.insert(rest.to_string(), Mtl { file: file.to_path_buf(), ..Default::default() });
            current = Some(rest.to_string());
            continue;
        }
        let Some(m) = current.as_ref().and_then(|c| mtls.get_mut(c)) else {
            return Err(at(format!("'{key}' before any newmtl")));
        };
        let nums = || -> Result<Vec<f32>, ImportError> {
            rest.split_whitespace()
                .map(str::parse::<f32>)
                .collect::<Result<Vec<f32>, _>>()
                .map_err(|_| at(format!("'{key}' expects numbers, found '{rest}'")))
        };
        let one = || -> Result<f32, ImportError> {
            nums()?.first().copied().ok_or_else(|| at(format!("'{key}' expects a number")))
        };
        let rgb = || -> Result<Vec3, ImportError> {
            if rest.starts_with("spectral") || rest.starts_with("xyz") {
                return Err(at(format!("'{key} {rest}': only RGB colours are supported")));
            }
            let f = nums()?;
            match f.len() {
                0 => Err(at(format!("'{key}' expects a colour"))),
                1 | 2 => Ok(Vec3::splat(f[0])),
                _ => Ok(Vec3::new(f[0], f[1], f[2])),
            }
        };
        match key {
            "Kd" => m.kd = Some(rgb()?),
            "Ke" => m.ke = Some(rgb()?),
            "Ns" => m.ns = Some(one()?),
            "Pr" => m.pr = Some(one()?),
            "Pm" => m.pm = Some(one()?),
            "Ni" => m.ni = Some(one()?),
            "d" => {
                // "d -halo 0.5" is read as 0.5.
                let r = rest.trim_start_matches("-halo").trim();
                m.d = Some(
                    r.split_whitespace()
                        .next()
                        .and_then(|s| s.parse().ok())
                        .ok_or_else(|| at(format!("'d' expects a number, found '{rest}'")))?,
                );
            }
            "Tr" => m.tr = Some(one()?),
            "illum" => {
                m.illum = Some(rest.parse().map_err(|_| at(format!("'illum' expects an integer, found '{rest}'")))?)
            }
            "map_Kd" => m.map_kd = map_file(rest),
            "map_Ke" => m.map_ke = map_file(rest),
            _ => unknown += 1,
        }
    }
    if unknown > 0 {
        report.ignore(format!(
            "{}: {unknown} statements not used (only Kd, Ke, Ns, Pr, Pm, Ni, d, Tr, illum, map_Kd, map_Ke are read)",
            file.display()
        ));
    }
    Ok(())
}

/// The file name of a `map_*` statement, its options skipped.
fn map_file(rest: &str) -> Option<String> {
    let toks: Vec<&str> = rest.split_whitespace().collect();
    let mut i = 0;
    while i < toks.len() && toks[i].starts_with('-') {
        let args = match toks[i] {
            "-blendu" | "-blendv" | "-bm" | "-boost" | "-cc" | "-clamp" | "-imfchan" | "-texres" | "-type" => 1,
            "-mm" => 2,
            "-o" | "-s" | "-t" => {
                // One to three numbers.
                let mut k = 0;
                while k < 3 && toks.get(i + 1 + k).is_some_and(|t| t.parse::<f32>().is_ok()) {
                    k += 1;
                }
                k
            }
            _ => 0,
        };
        i += 1 + args;
    }
    (i < toks.len()).then(|| toks[i..].join(" ").replace('\\', "/"))
}

pub(super) fn convert_material(
    name: &str,
    mtl: Option<&Mtl>,
    folder: &Folder,
    scene: &mut Scene,
    limits: &mut Limits,
    textures: &mut HashMap<PathBuf, u32>,
    report: &mut ImportReport,
) -> Result<u32, ImportError> {
    let id = scene.materials.len() as u32;
    let Some(m) = mtl else {
        if name.is_empty() {
            report.import("faces without usemtl: default diffuse material");
        } else {
            report.ignore(format!("material '{name}' is not defined in any mtllib: default diffuse used"));
        }
        scene.materials.push(Material {
            name: if name.is_empty() { "default".into() } else { name.into() },
            ..Default::default()
        });
        return Ok(id);
    };
    let folder = folder.for_file(&m.file);
    let mut texture = |reference: &str, scene: &mut Scene| -> Result<u32, ImportError> {
        let file = folder.resolve(reference)?;
        if let Some(&t) = textures.get(&file) {
            return Ok(t);
        }
        let bytes = super::read_input(&file, folder.max_file_bytes)?;
        let img = decode_ldr(&bytes, &file, "image", limits)?;
        let t = scene.textures.len() as u32;
        report.import(format!("texture '{reference}': {} x {}, sRGB", img.width, img.height));
        scene.textures.push(img.into_texture(reference.to_string(), true));
        textures.insert(file, t);
        Ok(t)
    };
    let mut out = Material { name: name.to_string(), ..Default::default() };
    if let Some(kd) = m.kd {
        out.base_color = kd;
    }
    if let Some(t) = &m.map_kd {
        out.base_color_texture = Some(texture(t, scene)?);
    }
    out.emission = m.ke.unwrap_or(if m.map_ke.is_some() { Vec3::ONE } else { Vec3::ZERO });
    if let Some(t) = &m.map_ke {
        out.emission_texture = Some(texture(t, scene)?);
    }
    if let Some(ns) = m.ns {
        out.roughness = (2.0 / (ns.max(0.0) + 2.0)).sqrt();
    }
    if let Some(pr) = m.pr {
        out.roughness = pr;
    }
    out.roughness = out.roughness.clamp(0.0, 1.0);
    out.ior = match m.ni {
        Some(ni) if ni >= 1.0 && ni.is_finite() => ni,
        _ => 1.5,
    };
    let dissolve = m.d.or(m.tr.map(|t| 1.0 - t)).unwrap_or(1.0);
    let glass = matches!(m.illum, Some(4 | 6 | 7 | 9)) || dissolve < 0.5;
    // The PBR extension's Pm and Pr describe glTF's model: the principled
    // surface (as glTF's materials); classic Kd/Ks/Ns materials stay
    // Lambertian.
    let metallic = m.pm.map_or(0.0, |p| if p.is_finite() { p.clamp(0.0, 1.0) } else { 0.0 });
    out.metallic = metallic;
    out.kind = if (m.pm.is_some() || m.pr.is_some()) && !(glass && metallic < 0.5) {
        MaterialKind::Principled
    } else if glass {
        MaterialKind::Dielectric
    } else {
        MaterialKind::Diffuse
    };
    if out.kind == MaterialKind::Dielectric && m.ni.is_none() {
        report.ignore(format!("material '{name}': glass without Ni, ior 1.5 used"));
    }
    report.import(format!("material '{name}': {}", out.kind.name()));
    scene.materials.push(out);
    Ok(id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_options_are_skipped() {
        assert_eq!(map_file("a.png").as_deref(), Some("a.png"));
        assert_eq!(map_file("-s 1 1 1 -bm 0.5 my tex.png").as_deref(), Some("my tex.png"));
        assert_eq!(map_file("-o 0.5 dir\\t.png").as_deref(), Some("dir/t.png"));
        assert_eq!(map_file("-clamp on"), None);
    }
}
