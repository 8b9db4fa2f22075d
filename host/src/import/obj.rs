//! Wavefront OBJ + MTL import.
//!
//! Geometry: `v` (a fourth weight is ignored), `vt` (v flipped to the glTF
//! convention, v' = 1 - v, so that (0, 0) is the first texel of the top
//! row), `vn`, `f` with 1-based or negative (relative) indices, polygons
//! triangulated as fans from their first corner, `o` / `g` (one [`Mesh`] per
//! (object/group, material) pair), `usemtl`, `mtllib`. Faces without `vn`
//! get smooth area-weighted normals computed over the faces that share their
//! `v` within the mesh. Lines, points, curves and surfaces are ignored (with
//! a report line); a face index of 0 or beyond the vertices read so far is an
//! error naming the file and line.
//!
//! Materials (MTL): `Kd` base colour (and `map_Kd`, sRGB, multiplying it),
//! `Ke` emission (and `map_Ke`; a `map_Ke` without `Ke` emits 1), `Ns` gives
//! roughness = sqrt(2 / (Ns + 2)), `Pr` (PBR extension) overrides it, `Pm` >=
//! 0.5 makes a conductor with `Kd` as F0, and `illum` 4, 6, 7 or 9 or a
//! transparency over one half (`d` < 0.5, or `Tr` > 0.5 where `d` is absent)
//! makes glass: a dielectric with index `Ni` (1.5 when absent or < 1).
//!
//! Note on `Ns`: sqrt(2 / (Ns + 2)) is the Beckmann alpha equivalent to a
//! Phong exponent; as issue 3 specifies, it is stored as the perceptual
//! roughness, so the kernel's GGX alpha (its square) is 2 / (Ns + 2).

use super::image::{decode_ldr, Limits};
use super::{Folder, ImportError, ImportOptions, ImportReport, TriangleBudget};
use crate::scene::{Material, MaterialKind, Mesh, Scene};
use glam::{Vec2, Vec3};
use std::collections::HashMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// One MTL material as written.
#[derive(Clone, Debug, Default)]
struct Mtl {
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

/// Corner of a face: indices into v, vt, vn (0-based).
type Corner = (u32, Option<u32>, Option<u32>);

struct Builder {
    name: String,
    material: String,
    corners: Vec<Corner>,
    lookup: HashMap<Corner, u32>,
    tris: Vec<[u32; 3]>,
}

pub(crate) fn load(path: &Path, opts: &ImportOptions, report: &mut ImportReport) -> Result<Scene, ImportError> {
    let file = std::fs::File::open(path).map_err(|e| ImportError::io(path, e))?;
    let folder = Folder::of(path)?;
    let mut reader = std::io::BufReader::new(file);
    let mut budget = TriangleBudget::new(opts);
    let mut v: Vec<Vec3> = Vec::new();
    let mut vt: Vec<Vec2> = Vec::new();
    let mut vn: Vec<Vec3> = Vec::new();
    let mut mtls: HashMap<String, Mtl> = HashMap::new();
    let mut builders: Vec<Builder> = Vec::new();
    let mut by_key: HashMap<(String, String), usize> = HashMap::new();
    let mut object = String::new();
    let mut group = String::new();
    let mut material = String::new();
    let mut ignored: HashMap<&'static str, usize> = HashMap::new();
    let mut line_no = 0usize;
    let mut raw = Vec::new();
    let mut pending = String::new();
    loop {
        raw.clear();
        let n = reader.read_until(b'\n', &mut raw).map_err(|e| ImportError::io(path, e))?;
        if n == 0 && pending.is_empty() {
            break;
        }
        line_no += 1;
        let text = String::from_utf8_lossy(&raw);
        let text = text.trim_end_matches(['\n', '\r']);
        // Line continuation.
        if let Some(t) = text.strip_suffix('\\') {
            pending.push_str(t);
            pending.push(' ');
            if n != 0 {
                continue;
            }
        } else {
            pending.push_str(text);
        }
        let line = std::mem::take(&mut pending);
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            if n == 0 {
                break;
            }
            continue;
        }
        let at = |m: String| ImportError::malformed(path, format!("line {line_no}: {m}"));
        let (key, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
        let rest = rest.trim();
        let floats = |min: usize| -> Result<Vec<f32>, ImportError> {
            let f: Result<Vec<f32>, _> = rest.split_whitespace().map(str::parse::<f32>).collect();
            let f = f.map_err(|_| at(format!("'{key}' expects numbers, found '{rest}'")))?;
            if f.len() < min {
                return Err(at(format!("'{key}' expects at least {min} numbers")));
            }
            Ok(f)
        };
        match key {
            "v" => {
                let f = floats(3)?;
                v.push(Vec3::new(f[0], f[1], f[2]));
            }
            "vt" => {
                let f = floats(1)?;
                let tv = f.get(1).copied().unwrap_or(0.0);
                vt.push(Vec2::new(f[0], 1.0 - tv));
            }
            "vn" => {
                let f = floats(3)?;
                vn.push(Vec3::new(f[0], f[1], f[2]));
            }
            "f" | "fo" => {
                let mut corners = Vec::new();
                for tok in rest.split_whitespace() {
                    let mut parts = tok.split('/');
                    let idx = |s: Option<&str>, len: usize, what: &str| -> Result<Option<u32>, ImportError> {
                        match s {
                            None | Some("") => Ok(None),
                            Some(s) => {
                                let i: i64 = s.parse().map_err(|_| at(format!("bad face index '{tok}'")))?;
                                resolve_index(i, len)
                                    .map(Some)
                                    .ok_or_else(|| at(format!(
                                        "face {what} index {i} is out of range ({len} {what}s read so far; indices start at 1)"
                                    )))
                            }
                        }
                    };
                    let pi = idx(parts.next(), v.len(), "v")?
                        .ok_or_else(|| at(format!("face corner '{tok}' has no vertex index")))?;
                    let ti = idx(parts.next(), vt.len(), "vt")?;
                    let ni = idx(parts.next(), vn.len(), "vn")?;
                    corners.push((pi, ti, ni));
                }
                if corners.len() < 3 {
                    *ignored.entry("faces with fewer than 3 corners").or_default() += 1;
                    continue;
                }
                budget.take(corners.len() - 2, path)?;
                let k = (
                    match (object.is_empty(), group.is_empty()) {
                        (true, true) => String::new(),
                        (false, true) => object.clone(),
                        (true, false) => group.clone(),
                        (false, false) => format!("{object}/{group}"),
                    },
                    material.clone(),
                );
                let b = match by_key.get(&k) {
                    Some(&b) => b,
                    None => {
                        let base = if k.0.is_empty() {
                            path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "obj".into())
                        } else {
                            k.0.clone()
                        };
                        let name = if k.1.is_empty() { base } else { format!("{base} [{}]", k.1) };
                        builders.push(Builder {
                            name,
                            material: k.1.clone(),
                            corners: Vec::new(),
                            lookup: HashMap::new(),
                            tris: Vec::new(),
                        });
                        by_key.insert(k, builders.len() - 1);
                        builders.len() - 1
                    }
                };
                let b = &mut builders[b];
                let ids: Vec<u32> = corners
                    .iter()
                    .map(|c| {
                        *b.lookup.entry(*c).or_insert_with(|| {
                            b.corners.push(*c);
                            (b.corners.len() - 1) as u32
                        })
                    })
                    .collect();
                for i in 1..ids.len() - 1 {
                    b.tris.push([ids[0], ids[i], ids[i + 1]]);
                }
            }
            "o" => object = rest.to_string(),
            "g" => group = rest.split_whitespace().collect::<Vec<_>>().join(" "),
            "usemtl" => material = rest.to_string(),
            "mtllib" => {
                // A file name may hold spaces: try the whole rest first.
                let names: Vec<String> = if folder.resolve(rest).is_ok() {
                    vec![rest.to_string()]
                } else {
                    rest.split_whitespace().map(str::to_string).collect()
                };
                for name in names {
                    let name = name.replace('\\', "/");
                    let file = folder.resolve(&name)?;
                    parse_mtl(&file, &mut mtls, report)?;
                }
            }
            "s" | "vp" | "cstype" | "deg" | "bmat" | "step" | "parm" | "trim" | "hole" | "scrv" | "sp" | "end"
            | "con" | "mg" | "lod" | "bevel" | "c_interp" | "d_interp" | "usemap" | "maplib" | "shadow_obj"
            | "trace_obj" | "ctech" | "stech" => {
                if !matches!(key, "s") {
                    *ignored.entry("free-form and display statements").or_default() += 1;
                }
            }
            "l" => *ignored.entry("lines (l)").or_default() += 1,
            "p" => *ignored.entry("points (p)").or_default() += 1,
            "curv" | "curv2" | "surf" => *ignored.entry("curves and surfaces").or_default() += 1,
            _ => *ignored.entry("unknown statements").or_default() += 1,
        }
        if n == 0 {
            break;
        }
    }
    let mut names: Vec<_> = ignored.into_iter().collect();
    names.sort();
    for (what, n) in names {
        report.ignore(format!("{n} {what} ignored"));
    }

    let mut scene = Scene::default();
    let mut limits = Limits::new(opts);
    let mut materials: HashMap<String, u32> = HashMap::new();
    let mut textures: HashMap<PathBuf, u32> = HashMap::new();
    for b in builders {
        let material = match materials.get(&b.material) {
            Some(&m) => m,
            None => {
                let m = convert_material(
                    &b.material,
                    mtls.get(&b.material),
                    &folder,
                    &mut scene,
                    &mut limits,
                    &mut textures,
                    report,
                )?;
                materials.insert(b.material.clone(), m);
                m
            }
        };
        scene.meshes.push(build_mesh(b, &v, &vt, &vn, material, report));
    }
    report.import(format!(
        "{} meshes, {} materials, {} textures",
        scene.meshes.len(),
        scene.materials.len(),
        scene.textures.len()
    ));
    report.default_camera = true;
    Ok(scene)
}

/// 1-based (or negative, relative to the end) OBJ index to 0-based.
fn resolve_index(i: i64, len: usize) -> Option<u32> {
    let r = if i > 0 {
        i - 1
    } else if i < 0 {
        len as i64 + i
    } else {
        return None;
    };
    (r >= 0 && (r as usize) < len && r <= u32::MAX as i64).then_some(r as u32)
}

fn build_mesh(b: Builder, v: &[Vec3], vt: &[Vec2], vn: &[Vec3], material: u32, report: &mut ImportReport) -> Mesh {
    let positions: Vec<Vec3> = b.corners.iter().map(|c| v[c.0 as usize]).collect();
    let uvs = b
        .corners
        .iter()
        .any(|c| c.1.is_some())
        .then(|| b.corners.iter().map(|c| c.1.map_or(Vec2::ZERO, |t| vt[t as usize])).collect());
    let all_normals = b.corners.iter().all(|c| c.2.is_some());
    let normals = if all_normals {
        b.corners.iter().map(|c| vn[c.2.unwrap_or(0) as usize].normalize_or(Vec3::Y)).collect()
    } else {
        // Smooth normals welded by `v` index.
        let mut acc: HashMap<u32, Vec3> = HashMap::new();
        for t in &b.tris {
            let [p0, p1, p2] = t.map(|i| positions[i as usize]);
            let f = (p1 - p0).cross(p2 - p0);
            if f.is_finite() {
                for &i in t {
                    *acc.entry(b.corners[i as usize].0).or_insert(Vec3::ZERO) += f;
                }
            }
        }
        report.import(format!("mesh '{}': missing normals computed smooth", b.name));
        b.corners
            .iter()
            .map(|c| match c.2 {
                Some(n) => vn[n as usize].normalize_or(Vec3::Y),
                None => acc.get(&c.0).copied().unwrap_or(Vec3::ZERO).normalize_or(Vec3::Y),
            })
            .collect()
    };
    Mesh { name: b.name, positions, normals: Some(normals), uvs, indices: b.tris, material }
}

/// Read an MTL library into `mtls` (later definitions win).
fn parse_mtl(file: &Path, mtls: &mut HashMap<String, Mtl>, report: &mut ImportReport) -> Result<(), ImportError> {
    let text = std::fs::read(file).map_err(|e| ImportError::io(file, e))?;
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

fn convert_material(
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
        let bytes = std::fs::read(&file).map_err(|e| ImportError::io(&file, e))?;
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
    out.kind = if m.pm.is_some_and(|p| p >= 0.5) {
        MaterialKind::Conductor
    } else if glass {
        MaterialKind::Dielectric
    } else {
        MaterialKind::Diffuse
    };
    if out.kind == MaterialKind::Dielectric && m.ni.is_none() {
        report.ignore(format!("material '{name}': glass without Ni, ior 1.5 used"));
    }
    let kind = match out.kind {
        MaterialKind::Diffuse => "diffuse",
        MaterialKind::Conductor => "conductor",
        MaterialKind::Dielectric => "dielectric",
    };
    report.import(format!("material '{name}': {kind}"));
    scene.materials.push(out);
    Ok(id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_resolve_one_based_and_relative() {
        assert_eq!(resolve_index(1, 3), Some(0));
        assert_eq!(resolve_index(3, 3), Some(2));
        assert_eq!(resolve_index(4, 3), None);
        assert_eq!(resolve_index(0, 3), None);
        assert_eq!(resolve_index(-1, 3), Some(2));
        assert_eq!(resolve_index(-3, 3), Some(0));
        assert_eq!(resolve_index(-4, 3), None);
    }

    #[test]
    fn map_options_are_skipped() {
        assert_eq!(map_file("a.png").as_deref(), Some("a.png"));
        assert_eq!(map_file("-s 1 1 1 -bm 0.5 my tex.png").as_deref(), Some("my tex.png"));
        assert_eq!(map_file("-o 0.5 dir\\t.png").as_deref(), Some("dir/t.png"));
        assert_eq!(map_file("-clamp on"), None);
    }
}
