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
//! error naming the file and line. Materials come from the `mtllib`
//! libraries (`mtl`).
//!
//! Reading is three named steps (`load`): the logical lines of the file
//! (`Lines`: continuations joined, comments cut), each statement parsed
//! into vertex data, faces and grouping (`Parsed::statement`), and the
//! meshes built with their materials (`build_scene`, the MTL side in
//! `mtl`). Import must not guess: a malformed statement is an error naming
//! the file and line, and what is skipped is reported. The tests below
//! check index resolution; `tests/import.rs` imports real files, their
//! errors and their reports.

use super::image::Limits;
use super::mtl::{convert_material, parse_mtl, Mtl};
use super::{Folder, ImportError, ImportOptions, ImportReport, TriangleBudget};
use crate::scene::{Mesh, Scene};
use glam::{Vec2, Vec3};
use std::collections::HashMap;
use std::io::{BufRead, Read};
use std::path::{Path, PathBuf};

/// Longest line read (1 MiB, continuations included): no real OBJ comes
/// close, and an endless line must not take all memory.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// Most corners one face may have: its fan of slivers costs the BVH build
/// time quadratic in their number (`build::bvh`), so the bound keeps that
/// below a second.
pub const MAX_FACE_CORNERS: usize = 4096;

/// Corner of a face: indices into v, vt, vn (0-based).
type Corner = (u32, Option<u32>, Option<u32>);

/// A mesh being built: the corners its faces use (each distinct
/// (v, vt, vn) triple once) and its triangles over them.
struct Builder {
    name: String,
    material: String,
    corners: Vec<Corner>,
    lookup: HashMap<Corner, u32>,
    tris: Vec<[u32; 3]>,
}

pub(crate) fn load(path: &Path, opts: &ImportOptions, report: &mut ImportReport) -> Result<Scene, ImportError> {
    // 1. Open the file; libraries and textures are resolved in its folder.
    let file = super::open_input(path, opts.max_file_bytes)?;
    let folder = Folder::of(path)?.with_limits(opts);
    let mut lines = Lines::new(std::io::BufReader::new(file));
    let mut budget = TriangleBudget::new(opts);
    let mut parsed = Parsed::default();

    // 2. Read the statements, one logical line at a time.
    while let Some((line_no, line)) = lines.next(path)? {
        let at = At { path, line: line_no };
        parsed.statement(&line, &at, &folder, &mut budget, report)?;
    }

    // 3. Say what was ignored, then build the meshes and their materials.
    parsed.report_ignored(report);
    let scene = build_scene(parsed, &folder, opts, report)?;
    report.import(format!(
        "{} meshes, {} materials, {} textures",
        scene.meshes.len(),
        scene.materials.len(),
        scene.textures.len()
    ));
    report.default_camera = true;
    Ok(scene)
}

/// The logical lines of an OBJ file: a line ending in `\` continues on the
/// next, comments (`#` to the end) are cut, blank lines skipped. Numbered
/// by the last physical line they take.
struct Lines<R> {
    reader: R,
    line_no: usize,
    raw: Vec<u8>,
    pending: String,
    /// The end of the file was reached while a continued line was pending.
    done: bool,
}

impl<R: BufRead> Lines<R> {
    fn new(reader: R) -> Lines<R> {
        Lines { reader, line_no: 0, raw: Vec::new(), pending: String::new(), done: false }
    }

    /// The next statement and its line number; `None` at the end.
    fn next(&mut self, path: &Path) -> Result<Option<(usize, String)>, ImportError> {
        loop {
            if self.done {
                return Ok(None);
            }
            self.raw.clear();
            let mut limited = (&mut self.reader).take((MAX_LINE_BYTES - self.pending.len() + 1) as u64);
            let n = limited.read_until(b'\n', &mut self.raw).map_err(|e| ImportError::io(path, e))?;
            if self.pending.len() + self.raw.len() > MAX_LINE_BYTES {
                let line = self.line_no + 1;
                return Err(ImportError::malformed(path, format!("line {line} is longer than {MAX_LINE_BYTES} bytes")));
            }
            if n == 0 && self.pending.is_empty() {
                return Ok(None);
            }
            self.line_no += 1;
            let text = String::from_utf8_lossy(&self.raw);
            let text = text.trim_end_matches(['\n', '\r']);
            // Line continuation.
            if let Some(t) = text.strip_suffix('\\') {
                self.pending.push_str(t);
                self.pending.push(' ');
                if n != 0 {
                    continue;
                }
            } else {
                self.pending.push_str(text);
            }
            let line = std::mem::take(&mut self.pending);
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                if n == 0 {
                    return Ok(None);
                }
                continue;
            }
            self.done = n == 0;
            return Ok(Some((self.line_no, line.to_string())));
        }
    }
}

/// Where a statement is, for its errors.
struct At<'p> {
    path: &'p Path,
    line: usize,
}

impl At<'_> {
    fn error(&self, m: String) -> ImportError {
        ImportError::malformed(self.path, format!("line {}: {m}", self.line))
    }
}

/// The numbers of a `key` statement, at least `min` of them.
fn floats(key: &str, rest: &str, min: usize, at: &At<'_>) -> Result<Vec<f32>, ImportError> {
    let f: Result<Vec<f32>, _> = rest.split_whitespace().map(str::parse::<f32>).collect();
    let f = f.map_err(|_| at.error(format!("'{key}' expects numbers, found '{rest}'")))?;
    if f.len() < min {
        return Err(at.error(format!("'{key}' expects at least {min} numbers")));
    }
    Ok(f)
}

/// What the statements read so far have given: vertex data, the materials
/// of the libraries read, the meshes being built (one per (object/group,
/// material) pair), the current object, group and material, and counts of
/// the statements ignored.
#[derive(Default)]
struct Parsed {
    v: Vec<Vec3>,
    vt: Vec<Vec2>,
    vn: Vec<Vec3>,
    mtls: HashMap<String, Mtl>,
    builders: Vec<Builder>,
    by_key: HashMap<(String, String), usize>,
    object: String,
    group: String,
    material: String,
    ignored: HashMap<&'static str, usize>,
}

impl Parsed {
    /// One statement: vertex data, a face, a grouping or material
    /// statement, a library to read, or one of those ignored.
    fn statement(
        &mut self,
        line: &str,
        at: &At<'_>,
        folder: &Folder,
        budget: &mut TriangleBudget,
        report: &mut ImportReport,
    ) -> Result<(), ImportError> {
        let (key, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
        let rest = rest.trim();
        match key {
            "v" => {
                let f = floats(key, rest, 3, at)?;
                self.v.push(Vec3::new(f[0], f[1], f[2]));
            }
            "vt" => {
                let f = floats(key, rest, 1, at)?;
                let tv = f.get(1).copied().unwrap_or(0.0);
                self.vt.push(Vec2::new(f[0], 1.0 - tv));
            }
            "vn" => {
                let f = floats(key, rest, 3, at)?;
                self.vn.push(Vec3::new(f[0], f[1], f[2]));
            }
            "f" | "fo" => self.face(rest, at, budget)?,
            "o" => self.object = rest.to_string(),
            "g" => self.group = rest.split_whitespace().collect::<Vec<_>>().join(" "),
            "usemtl" => self.material = rest.to_string(),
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
                    parse_mtl(&file, folder.max_file_bytes, &mut self.mtls, report)?;
                }
            }
            "s" | "vp" | "cstype" | "deg" | "bmat" | "step" | "parm" | "trim" | "hole" | "scrv" | "sp" | "end"
            | "con" | "mg" | "lod" | "bevel" | "c_interp" | "d_interp" | "usemap" | "maplib" | "shadow_obj"
            | "trace_obj" | "ctech" | "stech" => {
                if !matches!(key, "s") {
                    self.ignore("free-form and display statements");
                }
            }
            "l" => self.ignore("lines (l)"),
            "p" => self.ignore("points (p)"),
            "curv" | "curv2" | "surf" => self.ignore("curves and surfaces"),
            _ => self.ignore("unknown statements"),
        }
        Ok(())
    }

    fn ignore(&mut self, what: &'static str) {
        *self.ignored.entry(what).or_default() += 1;
    }

    /// A face (`f` or `fo`): its corners resolved against the vertex data
    /// read so far, triangulated as a fan from its first corner into the
    /// current object/group and material's mesh.
    fn face(&mut self, rest: &str, at: &At<'_>, budget: &mut TriangleBudget) -> Result<(), ImportError> {
        let mut corners = Vec::new();
        for tok in rest.split_whitespace() {
            let mut parts = tok.split('/');
            let idx = |s: Option<&str>, len: usize, what: &str| -> Result<Option<u32>, ImportError> {
                match s {
                    None | Some("") => Ok(None),
                    Some(s) => {
                        let i: i64 = s.parse().map_err(|_| at.error(format!("bad face index '{tok}'")))?;
                        resolve_index(i, len).map(Some).ok_or_else(|| {
                            at.error(format!(
                                "face {what} index {i} is out of range ({len} {what}s read so far; indices start at 1)"
                            ))
                        })
                    }
                }
            };
            let pi = idx(parts.next(), self.v.len(), "v")?
                .ok_or_else(|| at.error(format!("face corner '{tok}' has no vertex index")))?;
            let ti = idx(parts.next(), self.vt.len(), "vt")?;
            let ni = idx(parts.next(), self.vn.len(), "vn")?;
            corners.push((pi, ti, ni));
            if corners.len() > MAX_FACE_CORNERS {
                return Err(at.error(format!("a face with more than {MAX_FACE_CORNERS} corners")));
            }
        }
        if corners.len() < 3 {
            self.ignore("faces with fewer than 3 corners");
            return Ok(());
        }
        budget.take(corners.len() - 2, at.path)?;
        let b = self.builder(at.path);
        let b = &mut self.builders[b];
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
        Ok(())
    }

    /// The index of the mesh of the current object/group and material,
    /// started on its first face (named after the file where the face has
    /// neither object nor group).
    fn builder(&mut self, path: &Path) -> usize {
        let k = (
            match (self.object.is_empty(), self.group.is_empty()) {
                (true, true) => String::new(),
                (false, true) => self.object.clone(),
                (true, false) => self.group.clone(),
                (false, false) => format!("{}/{}", self.object, self.group),
            },
            self.material.clone(),
        );
        if let Some(&b) = self.by_key.get(&k) {
            return b;
        }
        let base = if k.0.is_empty() {
            path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "obj".into())
        } else {
            k.0.clone()
        };
        let name = if k.1.is_empty() { base } else { format!("{base} [{}]", k.1) };
        self.builders.push(Builder {
            name,
            material: k.1.clone(),
            corners: Vec::new(),
            lookup: HashMap::new(),
            tris: Vec::new(),
        });
        self.by_key.insert(k, self.builders.len() - 1);
        self.builders.len() - 1
    }

    /// One report line per kind of statement ignored, in name order.
    fn report_ignored(&mut self, report: &mut ImportReport) {
        let mut names: Vec<_> = std::mem::take(&mut self.ignored).into_iter().collect();
        names.sort();
        for (what, n) in names {
            report.ignore(format!("{n} {what} ignored"));
        }
    }
}

/// The scene of the meshes built: each mesh's material converted on its
/// first use (textures loaded once per file).
fn build_scene(
    parsed: Parsed,
    folder: &Folder,
    opts: &ImportOptions,
    report: &mut ImportReport,
) -> Result<Scene, ImportError> {
    let Parsed { v, vt, vn, mtls, builders, .. } = parsed;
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
                    folder,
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
    Mesh { name: b.name, positions, normals: Some(normals), uvs, indices: b.tris, material, ..Default::default() }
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
}
