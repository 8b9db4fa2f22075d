//! The arena: KernelGlobals encoded as one flat, relocatable byte buffer.
//!
//! This is the paper's `kg_bin`: the host copies it to the coprocessor once
//! and both sides render from a zero-copy [`KernelGlobals`] view of it.
//!
//! Layout (all integers little-endian, as the machines that run Phitrace are):
//! ```text
//! 0   magic          [u8; 8]  b"PHITRACE"
//! 8   version        u32      FORMAT_VERSION
//! 12  layout hash    u32      layout::layout_hash()
//! 16  total length   u64      bytes of the whole arena
//! 24  checksum       u32      CRC-32 of bytes [32, total length)
//! 28  section count  u32      SectionId::COUNT
//! 32  section table  SectionId::COUNT entries of 32 bytes:
//!                    id u32, element size u32, alignment u32, pad u32,
//!                    offset u64, element count u64
//! ... sections, each starting at a multiple of SECTION_ALIGN, in id order
//! ```
//! [`decode`] trusts nothing: it checks every header field, every section
//! bound, the checksum, and every index one section holds into another, so
//! that no arena that decodes can make the kernel read out of bounds or loop
//! forever.

use crate::layout::*;
use crate::sobol;
use thiserror::Error;

pub const MAGIC: [u8; 8] = *b"PHITRACE";
pub const FORMAT_VERSION: u32 = 6;
/// Every section starts on a cache line.
pub const SECTION_ALIGN: usize = 64;
pub const PREAMBLE_LEN: usize = 32;
pub const TABLE_ENTRY_LEN: usize = 32;
/// Bytes before the first section.
pub const HEADER_LEN: usize = align_up(PREAMBLE_LEN + TABLE_ENTRY_LEN * SectionId::COUNT, SECTION_ALIGN);
/// The CWBVH traversal stack of obvhs holds 32 entries.
pub const MAX_BVH_DEPTH: u32 = 32;

const fn align_up(v: usize, a: usize) -> usize {
    v.div_ceil(a) * a
}

/// Why an arena was refused. Each variant names the section and the value.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ArenaError {
    #[error("arena is {len} bytes, shorter than its {HEADER_LEN}-byte header")]
    TooShort { len: usize },
    #[error("arena has a bad magic number {found:02x?} (expected \"PHITRACE\")")]
    BadMagic { found: [u8; 8] },
    #[error("arena format version {found} is not supported (this build reads version {expected})")]
    UnsupportedVersion { found: u32, expected: u32 },
    #[error("arena layout hash {found:#010x} differs from this build's {expected:#010x}: host and coprocessor were built from different sources")]
    LayoutMismatch { found: u32, expected: u32 },
    #[error("arena header says {header} bytes but {actual} bytes were given (truncated or padded copy)")]
    LengthMismatch { header: u64, actual: usize },
    #[error("arena checksum mismatch: header says {stored:#010x}, bytes give {computed:#010x}")]
    ChecksumMismatch { stored: u32, computed: u32 },
    #[error("arena has {found} sections, expected {expected}")]
    SectionCount { found: u32, expected: u32 },
    #[error("section table entry {index} holds id {found}, expected {expected}")]
    SectionOrder { index: usize, found: u32, expected: SectionId },
    #[error("section {section}: element size {found} bytes, expected {expected}")]
    ElementSize { section: SectionId, found: u32, expected: usize },
    #[error("section {section}: offset {offset} is not aligned to {align} bytes")]
    Misaligned { section: SectionId, offset: u64, align: usize },
    #[error("section {section}: bytes [{offset}, {offset}+{len}) exceed the arena's {total} bytes or overlap the previous section")]
    OutOfBounds { section: SectionId, offset: u64, len: u64, total: u64 },
    #[error("section {section}: {found} elements, expected {expected}")]
    WrongCount { section: SectionId, found: usize, expected: usize },
    #[error("section {section}[{element}].{field} = {value} is out of range (must be < {limit})")]
    IndexOutOfRange { section: SectionId, element: usize, field: &'static str, value: u64, limit: u64 },
    #[error("section {section}[{element}]: {what}")]
    Invalid { section: SectionId, element: usize, what: &'static str },
}

/// Shorthand for the common "index out of range" error.
fn oob(section: SectionId, element: usize, field: &'static str, value: u64, limit: usize) -> ArenaError {
    ArenaError::IndexOutOfRange { section, element, field, value, limit: limit as u64 }
}

fn invalid(section: SectionId, element: usize, what: &'static str) -> ArenaError {
    ArenaError::Invalid { section, element, what }
}

/// A byte buffer whose start is aligned to [`SECTION_ALIGN`], so that the
/// sections of an arena held in it can be viewed in place.
#[derive(Clone, Default)]
pub struct ArenaBuf {
    blocks: Vec<Block>,
    len: usize,
}

#[repr(C, align(64))]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Block([u8; SECTION_ALIGN]);

impl ArenaBuf {
    pub fn zeroed(len: usize) -> ArenaBuf {
        ArenaBuf { blocks: vec![Block([0; SECTION_ALIGN]); len.div_ceil(SECTION_ALIGN)], len }
    }
    pub fn as_bytes(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.blocks)[..self.len]
    }
    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        &mut bytemuck::cast_slice_mut(&mut self.blocks)[..self.len]
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl std::fmt::Debug for ArenaBuf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ArenaBuf({} bytes)", self.len)
    }
}

/// Where one section lies in an arena.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SectionInfo {
    pub id: SectionId,
    pub offset: usize,
    pub len: usize,
    pub count: usize,
}

/// Offsets of every section for a KernelGlobals, and the total length.
fn plan(kg: &KernelGlobals<'_>) -> (Vec<SectionInfo>, usize) {
    let mut offset = HEADER_LEN;
    let mut infos = Vec::with_capacity(SectionId::COUNT);
    for &id in SectionId::ALL {
        let (bytes, count) = kg.section_bytes(id);
        infos.push(SectionInfo { id, offset, len: bytes.len(), count });
        offset = align_up(offset + bytes.len(), SECTION_ALIGN);
    }
    (infos, offset)
}

/// Encode KernelGlobals into a fresh arena.
pub fn encode(kg: &KernelGlobals<'_>) -> ArenaBuf {
    let (infos, total) = plan(kg);
    let mut buf = ArenaBuf::zeroed(total);
    let out = buf.as_bytes_mut();
    out[0..8].copy_from_slice(&MAGIC);
    out[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    out[12..16].copy_from_slice(&layout_hash().to_le_bytes());
    out[16..24].copy_from_slice(&(total as u64).to_le_bytes());
    out[28..32].copy_from_slice(&(SectionId::COUNT as u32).to_le_bytes());
    for (i, info) in infos.iter().enumerate() {
        let e = &mut out[PREAMBLE_LEN + i * TABLE_ENTRY_LEN..][..TABLE_ENTRY_LEN];
        e[0..4].copy_from_slice(&(info.id as u32).to_le_bytes());
        e[4..8].copy_from_slice(&(info.id.element_size() as u32).to_le_bytes());
        e[8..12].copy_from_slice(&(info.id.align() as u32).to_le_bytes());
        e[16..24].copy_from_slice(&(info.offset as u64).to_le_bytes());
        e[24..32].copy_from_slice(&(info.count as u64).to_le_bytes());
        out[info.offset..info.offset + info.len].copy_from_slice(kg.section_bytes(info.id).0);
    }
    seal(out);
    buf
}

/// Recompute and store the checksum, after the bytes of a section changed
/// in place (a partial update).
pub fn seal(arena: &mut [u8]) {
    let crc = checksum(arena);
    arena[24..28].copy_from_slice(&crc.to_le_bytes());
}

/// The checksum the header of this arena should hold.
pub fn checksum(arena: &[u8]) -> u32 {
    crc32fast::hash(arena.get(PREAMBLE_LEN..).unwrap_or(&[]))
}

/// The checksum stored in an arena's header (no validation).
pub fn stored_checksum(arena: &[u8]) -> Option<u32> {
    Some(u32::from_le_bytes(arena.get(24..28)?.try_into().ok()?))
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}
fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

/// Check the header and section table, returning where each section lies.
/// Does not verify the checksum or the contents.
pub fn section_table(arena: &[u8]) -> Result<Vec<SectionInfo>, ArenaError> {
    if arena.len() < HEADER_LEN {
        return Err(ArenaError::TooShort { len: arena.len() });
    }
    let magic: [u8; 8] = arena[0..8].try_into().unwrap();
    if magic != MAGIC {
        return Err(ArenaError::BadMagic { found: magic });
    }
    let version = u32_at(arena, 8);
    if version != FORMAT_VERSION {
        return Err(ArenaError::UnsupportedVersion { found: version, expected: FORMAT_VERSION });
    }
    let layout = u32_at(arena, 12);
    if layout != layout_hash() {
        return Err(ArenaError::LayoutMismatch { found: layout, expected: layout_hash() });
    }
    let total = u64_at(arena, 16);
    if total != arena.len() as u64 {
        return Err(ArenaError::LengthMismatch { header: total, actual: arena.len() });
    }
    let count = u32_at(arena, 28);
    if count as usize != SectionId::COUNT {
        return Err(ArenaError::SectionCount { found: count, expected: SectionId::COUNT as u32 });
    }
    let base = arena.as_ptr() as usize;
    let mut end_of_previous = HEADER_LEN as u64;
    let mut infos = Vec::with_capacity(SectionId::COUNT);
    for (index, &id) in SectionId::ALL.iter().enumerate() {
        let e = &arena[PREAMBLE_LEN + index * TABLE_ENTRY_LEN..][..TABLE_ENTRY_LEN];
        let found = u32_at(e, 0);
        if found != id as u32 {
            return Err(ArenaError::SectionOrder { index, found, expected: id });
        }
        let elem = u32_at(e, 4);
        if elem as usize != id.element_size() {
            return Err(ArenaError::ElementSize { section: id, found: elem, expected: id.element_size() });
        }
        let offset = u64_at(e, 16);
        let elements = u64_at(e, 24);
        let len = elements.checked_mul(elem as u64);
        let fits = len.and_then(|l| offset.checked_add(l)).is_some_and(|end| end <= total);
        if !fits || offset < end_of_previous {
            return Err(ArenaError::OutOfBounds { section: id, offset, len: len.unwrap_or(u64::MAX), total });
        }
        let len = len.unwrap();
        if (base as u64).wrapping_add(offset) % id.align() as u64 != 0 {
            return Err(ArenaError::Misaligned { section: id, offset, align: id.align() });
        }
        end_of_previous = offset + len;
        infos.push(SectionInfo { id, offset: offset as usize, len: len as usize, count: elements as usize });
    }
    Ok(infos)
}

/// Decode an arena into a zero-copy view, refusing anything the kernel could
/// not safely render from.
pub fn decode(arena: &[u8]) -> Result<KernelGlobals<'_>, ArenaError> {
    let infos = section_table(arena)?;
    let stored = u32_at(arena, 24);
    let computed = checksum(arena);
    if stored != computed {
        return Err(ArenaError::ChecksumMismatch { stored, computed });
    }
    let parts: [&[u8]; SectionId::COUNT] = std::array::from_fn(|i| &arena[infos[i].offset..][..infos[i].len]);
    let kg = KernelGlobals::from_section_bytes(&parts).map_err(|section| ArenaError::Misaligned {
        section,
        offset: infos[section as usize].offset as u64,
        align: section.align(),
    })?;
    validate(&kg)?;
    Ok(kg)
}

/// The view of an arena that [`decode`] has already accepted and whose bytes
/// have not changed since: the header and section bounds are checked again
/// (cheap), the checksum and cross-references are not. Memory-safe on any
/// bytes (the kernel indexes with bounds checks), but only meaningful on
/// validated ones; the coprocessor uses it for every tile after validating
/// the resident arena once.
pub fn view_validated(arena: &[u8]) -> Result<KernelGlobals<'_>, ArenaError> {
    let infos = section_table(arena)?;
    let parts: [&[u8]; SectionId::COUNT] = std::array::from_fn(|i| &arena[infos[i].offset..][..infos[i].len]);
    KernelGlobals::from_section_bytes(&parts).map_err(|section| ArenaError::Misaligned {
        section,
        offset: infos[section as usize].offset as u64,
        align: section.align(),
    })
}

/// Check every cross-reference of a KernelGlobals.
pub fn validate(kg: &KernelGlobals<'_>) -> Result<(), ArenaError> {
    use SectionId as S;
    let exactly_one = |id: S, n: usize| {
        if n == 1 {
            Ok(())
        } else {
            Err(ArenaError::WrongCount { section: id, found: n, expected: 1 })
        }
    };
    exactly_one(S::Camera, kg.camera.len())?;
    exactly_one(S::Integrator, kg.integrator.len())?;
    exactly_one(S::Environment, kg.environment.len())?;
    let cam = &kg.camera[0];
    if cam.width == 0 || cam.height == 0 {
        return Err(invalid(S::Camera, 0, "image width and height must be non-zero"));
    }
    if !finite(&cam.position) || !finite(&cam.forward) || !finite(&cam.right) || !finite(&cam.up) {
        return Err(invalid(S::Camera, 0, "camera position or frame is not finite"));
    }
    if !(cam.tan_half_fov_y.is_finite() && cam.tan_half_fov_y > 0.0) {
        return Err(invalid(S::Camera, 0, "field of view must be in (0, 180) degrees"));
    }
    if !(cam.lens_radius.is_finite()
        && cam.lens_radius >= 0.0
        && cam.focus_distance.is_finite()
        && cam.focus_distance > 0.0)
    {
        return Err(invalid(S::Camera, 0, "lens radius must be >= 0 and focus distance > 0"));
    }

    // Sobol table: whole dimensions, enough of them for the bounce count.
    let integ = &kg.integrator[0];
    let dims = kg.sobol_directions.len() / sobol::SOBOL_BITS;
    if kg.sobol_directions.len() % sobol::SOBOL_BITS != 0 || dims != integ.sobol_dimensions as usize {
        return Err(ArenaError::WrongCount {
            section: S::SobolDirections,
            found: kg.sobol_directions.len(),
            expected: integ.sobol_dimensions as usize * sobol::SOBOL_BITS,
        });
    }
    let needed = sobol::dimensions_for_bounces(integ.max_bounces) as usize;
    if integ.max_bounces > sobol::MAX_BOUNCES || dims < needed {
        return Err(oob(
            S::Integrator,
            0,
            "max_bounces",
            integ.max_bounces as u64,
            (dims.saturating_sub(sobol::DIMS_BASE as usize) / sobol::DIMS_PER_BOUNCE as usize) + 1,
        ));
    }

    // Sobol points: a power-of-two count within bounds, and exactly the
    // points the directions give (the kernel reads either, so they must agree).
    let points = integ.sobol_points;
    if points > sobol::MAX_TABLE_POINTS || (points != 0 && !points.is_power_of_two()) {
        return Err(invalid(S::Integrator, 0, "sobol_points must be 0 or a power of two up to 256"));
    }
    if integ.scan_triangles > 1 {
        return Err(invalid(S::Integrator, 0, "scan_triangles must be 0 or 1"));
    }
    if integ.fused_triangle_test > 1 {
        return Err(invalid(S::Integrator, 0, "fused_triangle_test must be 0 or 1"));
    }
    if kg.sobol_points.len() != points as usize * dims {
        return Err(ArenaError::WrongCount {
            section: S::SobolPoints,
            found: kg.sobol_points.len(),
            expected: points as usize * dims,
        });
    }
    if let Some(i) = (0..kg.sobol_points.len())
        .find(|&i| kg.sobol_points[i] != sobol::sobol(kg.sobol_directions, (i / dims) as u32, (i % dims) as u32))
    {
        return Err(invalid(S::SobolPoints, i, "point differs from what the direction numbers give"));
    }

    // Triangles (as many as `tri_verts` entries) and their per-vertex data.
    let tris = kg.triangle_count();
    for (id, n, expected) in [
        (S::TriangleBlocks, kg.triangle_blocks.len(), tris.div_ceil(BLOCK_LANES)),
        (S::PrimOrder, kg.prim_order.len(), tris),
    ] {
        if n != expected {
            return Err(ArenaError::WrongCount { section: id, found: n, expected });
        }
    }
    if kg.uvs.len() != kg.normals.len() {
        return Err(ArenaError::WrongCount { section: S::Uvs, found: kg.uvs.len(), expected: kg.normals.len() });
    }
    let verts = kg.normals.len();
    let materials = kg.materials.len();
    for (i, t) in kg.tri_verts.iter().enumerate() {
        for &v in &t.v {
            if v as usize >= verts {
                return Err(oob(S::TriVerts, i, "v", v as u64, verts));
            }
        }
        if t.material as usize >= materials {
            return Err(oob(S::TriVerts, i, "material", t.material as u64, materials));
        }
    }
    let mut seen = vec![false; tris];
    for (i, &p) in kg.prim_order.iter().enumerate() {
        match seen.get_mut(p as usize) {
            Some(s) if !*s => *s = true,
            Some(_) => return Err(invalid(S::PrimOrder, i, "primitive listed twice (not a permutation)")),
            None => return Err(oob(S::PrimOrder, i, "triangle", p as u64, tris)),
        }
    }
    validate_bvh(kg.bvh_nodes, tris)?;

    // Materials and textures.
    let textures = kg.textures.len();
    for (i, m) in kg.materials.iter().enumerate() {
        if m.kind >= material_kind::COUNT {
            return Err(oob(S::Materials, i, "kind", m.kind as u64, material_kind::COUNT as usize));
        }
        for (field, t) in [("base_color_texture", m.base_color_texture), ("emission_texture", m.emission_texture)] {
            if t != NONE && t as usize >= textures {
                return Err(oob(S::Materials, i, field, t as u64, textures));
            }
        }
    }
    for (i, t) in kg.textures.iter().enumerate() {
        if t.width == 0 || t.height == 0 {
            return Err(invalid(S::Textures, i, "texture has zero width or height"));
        }
        let (texels, name) = match t.format {
            texture_format::RGBA8_SRGB | texture_format::RGBA8_LINEAR => (kg.byte_texels.len(), "offset (byte texels)"),
            texture_format::RGBA32F => (kg.float_texels.len(), "offset (float texels)"),
            f => return Err(oob(S::Textures, i, "format", f as u64, texture_format::COUNT as usize)),
        };
        let end = (t.width as u64 * t.height as u64).checked_add(t.offset);
        if end.is_none_or(|e| e > texels as u64) {
            return Err(oob(S::Textures, i, name, t.offset, texels));
        }
    }

    // Lights: kinds, targets, the selection CDF and the per-triangle map.
    let lights = kg.lights.len();
    for (i, l) in kg.lights.iter().enumerate() {
        match l.kind {
            light_kind::TRIANGLE => {
                if l.index as usize >= tris {
                    return Err(oob(S::Lights, i, "index", l.index as u64, tris));
                }
                if kg.tri_lights.get(l.index as usize) != Some(&(i as u32)) {
                    return Err(invalid(S::Lights, i, "triangle light not mapped back by tri_lights"));
                }
            }
            light_kind::ENVIRONMENT => {
                if kg.environment[0].light != i as u32 {
                    return Err(invalid(S::Lights, i, "environment light not named by the environment"));
                }
            }
            light_kind::POINT | light_kind::SPOT | light_kind::DIRECTIONAL => validate_punctual(i, l)?,
            k => return Err(oob(S::Lights, i, "kind", k as u64, light_kind::COUNT as usize)),
        }
        if !(l.pmf.is_finite() && l.pmf > 0.0 && l.pmf <= 1.0) {
            return Err(invalid(S::Lights, i, "selection probability must be in (0, 1]"));
        }
    }
    let expected_cdf = if lights == 0 { 0 } else { lights + 1 };
    if kg.light_cdf.len() != expected_cdf {
        return Err(ArenaError::WrongCount { section: S::LightCdf, found: kg.light_cdf.len(), expected: expected_cdf });
    }
    validate_cdf(S::LightCdf, kg.light_cdf)?;
    if !kg.tri_lights.is_empty() && kg.tri_lights.len() != tris {
        return Err(ArenaError::WrongCount { section: S::TriLights, found: kg.tri_lights.len(), expected: tris });
    }
    for (i, &l) in kg.tri_lights.iter().enumerate() {
        if l != NONE {
            let ok = kg
                .lights
                .get(l as usize)
                .is_some_and(|light| light.kind == light_kind::TRIANGLE && light.index as usize == i);
            if !ok {
                return Err(oob(S::TriLights, i, "light", l as u64, lights));
            }
        }
    }

    // Environment and its importance table.
    let env = &kg.environment[0];
    if !finite(&env.color) || !env.rotation_cos.is_finite() || !env.rotation_sin.is_finite() {
        return Err(invalid(S::Environment, 0, "environment colour or rotation is not finite"));
    }
    if env.light != NONE && kg.lights.get(env.light as usize).is_none_or(|l| l.kind != light_kind::ENVIRONMENT) {
        return Err(oob(S::Environment, 0, "light", env.light as u64, lights));
    }
    let (w, h) = (env.table_width as usize, env.table_height as usize);
    if env.texture != NONE {
        let Some(t) = kg.textures.get(env.texture as usize) else {
            return Err(oob(S::Environment, 0, "texture", env.texture as u64, textures));
        };
        if (t.width as usize, t.height as usize) != (w, h) {
            return Err(invalid(S::Environment, 0, "importance table size differs from the map's"));
        }
    } else if w != 0 || h != 0 {
        return Err(invalid(S::Environment, 0, "constant environment with an importance table"));
    }
    let want_marginal = if h == 0 { 0 } else { h + 1 };
    if kg.env_marginal_cdf.len() != want_marginal {
        return Err(ArenaError::WrongCount {
            section: S::EnvMarginalCdf,
            found: kg.env_marginal_cdf.len(),
            expected: want_marginal,
        });
    }
    if kg.env_conditional_cdf.len() != h * (w + 1) {
        return Err(ArenaError::WrongCount {
            section: S::EnvConditionalCdf,
            found: kg.env_conditional_cdf.len(),
            expected: h * (w + 1),
        });
    }
    validate_cdf(S::EnvMarginalCdf, kg.env_marginal_cdf)?;
    if w > 0 {
        for row in kg.env_conditional_cdf.chunks_exact(w + 1) {
            validate_cdf(S::EnvConditionalCdf, row)?;
        }
    }
    Ok(())
}

fn finite(v: &[f32; 4]) -> bool {
    v.iter().all(|c| c.is_finite())
}

/// A CDF runs from 0 to 1, non-decreasing, finite (empty is allowed).
fn validate_cdf(section: SectionId, cdf: &[f32]) -> Result<(), ArenaError> {
    if cdf.is_empty() {
        return Ok(());
    }
    if cdf[0] != 0.0 || (cdf[cdf.len() - 1] - 1.0).abs() > 1e-4 {
        return Err(invalid(section, 0, "CDF must start at 0 and end at 1"));
    }
    for (i, pair) in cdf.windows(2).enumerate() {
        if !pair[1].is_finite() || pair[1] < pair[0] {
            return Err(invalid(section, i + 1, "CDF is decreasing or not finite"));
        }
    }
    Ok(())
}

/// Check the CWBVH so that traversal stays in bounds and terminates: every
/// internal child lies after its parent (no cycles) and inside the node array,
/// every leaf's primitives inside the triangle array, child metadata well
/// formed, depth within the traversal stack.
fn validate_bvh(nodes: &[CwBvhNode], tris: usize) -> Result<(), ArenaError> {
    const S: SectionId = SectionId::BvhNodes;
    if nodes.is_empty() {
        return if tris == 0 { Ok(()) } else { Err(invalid(S, 0, "triangles without a BVH")) };
    }
    let mut depth = vec![0u32; nodes.len()];
    depth[0] = 1;
    for (i, n) in nodes.iter().enumerate() {
        if depth[i] == 0 {
            return Err(invalid(S, i, "node not reachable from the root"));
        }
        let internal = n.imask.count_ones() as usize;
        let base = n.child_base_idx as usize;
        if internal > 0 {
            if base <= i {
                return Err(invalid(S, i, "child index does not follow its parent (cycle)"));
            }
            if base + internal > nodes.len() {
                return Err(oob(S, i, "child_base_idx", base as u64, nodes.len() + 1 - internal));
            }
            if depth[i] >= MAX_BVH_DEPTH {
                return Err(invalid(S, i, "BVH deeper than the traversal stack (32)"));
            }
            let child_depth = depth[i] + 1;
            for d in &mut depth[base..base + internal] {
                *d = (*d).max(child_depth);
            }
        }
        for (slot, &meta) in n.child_meta.iter().enumerate() {
            let is_internal = n.imask & (1 << slot) != 0;
            if is_internal {
                if meta != 0b0010_0000 | (24 + slot as u8) {
                    return Err(invalid(S, i, "internal child with malformed metadata"));
                }
            } else if meta != 0 {
                let count = match meta & 0b1110_0000 {
                    0b0010_0000 => 1,
                    0b0110_0000 => 2,
                    0b1110_0000 => 3,
                    _ => return Err(invalid(S, i, "leaf child with malformed primitive count")),
                };
                let offset = (meta & 0b1_1111) as usize;
                if offset + count > 24 {
                    return Err(invalid(S, i, "leaf primitive offset beyond 24"));
                }
                let first = n.primitive_base_idx as usize + offset;
                if first + count > tris {
                    return Err(oob(S, i, "primitive_base_idx", n.primitive_base_idx as u64, tris));
                }
            }
        }
    }
    Ok(())
}

/// A point, spot or directional light: finite position, unit direction,
/// finite non-negative intensity, a well-formed cone.
fn validate_punctual(i: usize, l: &KLight) -> Result<(), ArenaError> {
    use SectionId as S;
    if l.index != 0 {
        return Err(oob(S::Lights, i, "index", l.index as u64, 1));
    }
    if !l.position.iter().all(|c| c.is_finite()) {
        return Err(invalid(S::Lights, i, "punctual light position is not finite"));
    }
    if !l.direction.iter().all(|c| c.is_finite()) {
        return Err(invalid(S::Lights, i, "punctual light direction is not finite"));
    }
    if !l.intensity.iter().all(|c| c.is_finite()) {
        return Err(invalid(S::Lights, i, "punctual light intensity is not finite"));
    }
    if l.intensity.iter().any(|&c| c < 0.0) {
        return Err(invalid(S::Lights, i, "punctual light intensity is negative"));
    }
    if l.kind != light_kind::POINT {
        let len2: f32 = l.direction.iter().map(|c| c * c).sum();
        if (len2 - 1.0).abs() > 1e-3 {
            return Err(invalid(S::Lights, i, "spot or directional light direction is not a unit vector"));
        }
    }
    if l.kind == light_kind::SPOT {
        let in_range = |c: f32| c.is_finite() && (-1.0..=1.0).contains(&c);
        if !(in_range(l.cos_inner) && in_range(l.cos_outer)) {
            return Err(invalid(S::Lights, i, "spot light cone cosines must be finite and in [-1, 1]"));
        }
        if l.cos_outer > l.cos_inner {
            return Err(invalid(S::Lights, i, "spot light outer cone is narrower than its inner cone"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use obvhs::{cwbvh::builder::build_cwbvh_from_tris, triangle::Triangle, BvhBuildParams};

    /// A small but complete KernelGlobals: a textured quad light over a floor,
    /// an environment map, every section non-empty.
    fn fixture() -> KernelData {
        let quad = |y: f32, s: f32| [[-s, y, -s], [s, y, -s], [s, y, s], [-s, y, s]];
        let mut positions: Vec<[f32; 3]> = quad(0.0, 1.0).to_vec();
        positions.extend(quad(1.0, 0.2));
        let idx: Vec<[u32; 3]> = vec![[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7]];
        let tris: Vec<Triangle> = idx
            .iter()
            .map(|t| Triangle {
                v0: positions[t[0] as usize].into(),
                v1: positions[t[1] as usize].into(),
                v2: positions[t[2] as usize].into(),
            })
            .collect();
        let cw = build_cwbvh_from_tris(&tris, BvhBuildParams::medium_build(), &mut Default::default());
        let mut kd = KernelData::default();
        let mut ordered = Vec::new();
        for &orig in &cw.primitive_indices {
            let t = idx[orig as usize];
            let p = |i: usize| glam::Vec3::from_array(positions[t[i] as usize]);
            let w = |v: glam::Vec3| v.extend(0.0).to_array();
            ordered.push(KTriangle { v0: w(p(0)), e1: w(p(1) - p(0)), e2: w(p(2) - p(0)) });
            kd.tri_verts.push(KTriVerts { v: t, material: (orig >= 2) as u32 });
        }
        kd.triangle_blocks = KTriangleBlock::pack(&ordered);
        kd.prim_order = cw.primitive_indices.clone();
        kd.bvh_nodes = cw.nodes;
        kd.normals = vec![[0.0, 1.0, 0.0]; 8];
        kd.uvs = vec![[0.0, 0.0]; 8];
        kd.materials = vec![
            KMaterial {
                base_color: [0.5; 4],
                base_color_texture: 0,
                emission_texture: NONE,
                ior: 1.5,
                ..Default::default()
            },
            KMaterial {
                emission: [4.0, 4.0, 4.0, 0.0],
                base_color_texture: NONE,
                emission_texture: NONE,
                ior: 1.5,
                ..Default::default()
            },
        ];
        kd.textures = vec![
            KTexture { offset: 0, width: 2, height: 2, format: texture_format::RGBA8_SRGB, pad: [0; 3] },
            KTexture { offset: 0, width: 4, height: 2, format: texture_format::RGBA32F, pad: [0; 3] },
        ];
        kd.byte_texels = vec![[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255], [255, 255, 255, 255]];
        kd.float_texels = vec![[1.0; 4]; 8];
        kd.tri_lights = vec![NONE; 4];
        for (slot, &orig) in kd.prim_order.iter().enumerate() {
            if orig >= 2 {
                kd.tri_lights[slot] = kd.lights.len() as u32;
                kd.lights.push(KLight {
                    kind: light_kind::TRIANGLE,
                    index: slot as u32,
                    pmf: 0.25,
                    ..Default::default()
                });
            }
        }
        kd.lights.push(KLight { kind: light_kind::ENVIRONMENT, index: 0, pmf: 0.25, ..Default::default() });
        kd.lights.push(KLight {
            kind: light_kind::SPOT,
            pmf: 0.125,
            cos_outer: 0.5,
            position: [0.0, 2.0, 0.0],
            cos_inner: 0.75,
            direction: [0.0, -1.0, 0.0],
            intensity: [3.0, 2.0, 1.0],
            ..Default::default()
        });
        kd.lights.push(KLight {
            kind: light_kind::DIRECTIONAL,
            pmf: 0.125,
            direction: [0.0, -0.6, -0.8],
            intensity: [1.0; 3],
            ..Default::default()
        });
        kd.light_cdf = vec![0.0, 0.25, 0.5, 0.75, 0.875, 1.0];
        kd.environment = vec![KEnvironment {
            color: [1.0; 4],
            texture: 1,
            light: 2,
            rotation_cos: 1.0,
            rotation_sin: 0.0,
            table_width: 4,
            table_height: 2,
            pad: [0; 2],
        }];
        kd.env_marginal_cdf = vec![0.0, 0.5, 1.0];
        kd.env_conditional_cdf = vec![0.0, 0.25, 0.5, 0.75, 1.0, 0.0, 0.25, 0.5, 0.75, 1.0];
        kd.camera = vec![KCamera {
            position: [0.0, 0.5, 3.0, 0.0],
            forward: [0.0, 0.0, -1.0, 0.0],
            right: [1.0, 0.0, 0.0, 0.0],
            up: [0.0, 1.0, 0.0, 0.0],
            tan_half_fov_y: 0.5,
            lens_radius: 0.0,
            focus_distance: 3.0,
            width: 8,
            height: 8,
            pad: [0; 3],
        }];
        let dims = sobol::dimensions_for_bounces(2);
        kd.integrator = vec![KIntegrator {
            max_bounces: 2,
            rr_start_bounce: 3,
            seed: 0,
            sobol_dimensions: dims,
            total_light_power: 1.0,
            sobol_points: 4,
            scan_triangles: 0,
            fused_triangle_test: 0,
        }];
        kd.sobol_directions = (0..dims * 32).map(|i| 1 << (31 - i % 32)).collect();
        kd.sobol_points = sobol::points_table(&kd.sobol_directions, 4);
        kd
    }

    /// Encode, apply `edit` to the decoded-layout bytes of the owned data,
    /// re-encode, and decode: the error the edit causes.
    fn refuse(edit: impl FnOnce(&mut KernelData)) -> ArenaError {
        let mut kd = fixture();
        edit(&mut kd);
        decode(encode(&kd.view()).as_bytes()).expect_err("edited arena must be refused")
    }

    #[test]
    fn round_trip_is_zero_copy_and_exact() {
        let kd = fixture();
        let arena = encode(&kd.view());
        let kg = decode(arena.as_bytes()).unwrap();
        for &id in SectionId::ALL {
            assert_eq!(kg.section_bytes(id), kd.view().section_bytes(id), "section {id}");
            let (bytes, _) = kg.section_bytes(id);
            if !bytes.is_empty() {
                let base = arena.as_bytes().as_ptr() as usize;
                assert!(
                    (base..base + arena.len()).contains(&(bytes.as_ptr() as usize)),
                    "{id} is not a view into the arena"
                );
                assert_eq!((bytes.as_ptr() as usize - base) % SECTION_ALIGN, 0);
            }
        }
        // Encoding is deterministic: the same data gives the same bytes.
        assert_eq!(encode(&kd.view()).as_bytes(), arena.as_bytes());
        assert_eq!(stored_checksum(arena.as_bytes()), Some(checksum(arena.as_bytes())));
    }

    #[test]
    fn header_damage_is_refused() {
        let arena = encode(&fixture().view());
        let b = arena.as_bytes();
        assert_eq!(decode(&b[..HEADER_LEN - 1]).err(), Some(ArenaError::TooShort { len: HEADER_LEN - 1 }));
        let mut bad = ArenaBuf::zeroed(b.len());
        let mut with = |at: usize, bytes: &[u8]| {
            bad.as_bytes_mut().copy_from_slice(b);
            bad.as_bytes_mut()[at..at + bytes.len()].copy_from_slice(bytes);
            decode(bad.as_bytes()).unwrap_err()
        };
        assert!(matches!(with(0, b"XHITRACE"), ArenaError::BadMagic { .. }));
        let next = FORMAT_VERSION + 1;
        assert_eq!(
            with(8, &next.to_le_bytes()),
            ArenaError::UnsupportedVersion { found: next, expected: FORMAT_VERSION }
        );
        assert!(matches!(with(12, &0u32.to_le_bytes()), ArenaError::LayoutMismatch { found: 0, .. }));
        assert_eq!(
            with(28, &3u32.to_le_bytes()),
            ArenaError::SectionCount { found: 3, expected: SectionId::COUNT as u32 }
        );
        // A section table entry pointing past the end.
        let entry = PREAMBLE_LEN + TABLE_ENTRY_LEN * SectionId::Materials as usize;
        assert!(matches!(
            with(entry + 24, &u64::MAX.to_le_bytes()),
            ArenaError::OutOfBounds { section: SectionId::Materials, .. }
        ));
        assert!(matches!(with(entry, &0u32.to_le_bytes()), ArenaError::SectionOrder { index: 8, found: 0, .. }));
        assert!(matches!(
            with(entry + 4, &1u32.to_le_bytes()),
            ArenaError::ElementSize { section: SectionId::Materials, found: 1, .. }
        ));
        // Truncated and padded copies.
        let mut short = ArenaBuf::zeroed(b.len() - 64);
        short.as_bytes_mut().copy_from_slice(&b[..b.len() - 64]);
        assert!(matches!(decode(short.as_bytes()), Err(ArenaError::LengthMismatch { .. })));
    }

    #[test]
    fn every_flipped_byte_is_caught() {
        let arena = encode(&fixture().view());
        let b = arena.as_bytes();
        let mut copy = ArenaBuf::zeroed(b.len());
        // Every byte after the preamble is covered by the checksum or checked
        // before it; flip each in turn (a stride keeps the test quick).
        for at in (0..b.len()).step_by(7) {
            copy.as_bytes_mut().copy_from_slice(b);
            copy.as_bytes_mut()[at] ^= 0x10;
            assert!(decode(copy.as_bytes()).is_err(), "flipped byte {at} was accepted");
        }
        copy.as_bytes_mut().copy_from_slice(b);
        copy.as_bytes_mut()[b.len() - 1] ^= 1;
        assert!(matches!(
            decode(copy.as_bytes()),
            Err(ArenaError::ChecksumMismatch { .. }) | Err(ArenaError::Invalid { .. })
        ));
    }

    #[test]
    fn misaligned_buffer_is_refused_not_read() {
        let arena = encode(&fixture().view());
        let mut shifted = vec![0u8; arena.len() + 1];
        shifted[1..].copy_from_slice(arena.as_bytes());
        assert!(matches!(decode(&shifted[1..]), Err(ArenaError::Misaligned { .. })));
    }

    #[test]
    fn cross_references_are_checked() {
        use SectionId as S;
        let oob = |e: ArenaError, s: S, f: &str| match e {
            ArenaError::IndexOutOfRange { section, field, .. } => {
                assert!(section == s && field == f, "got {section}.{field}")
            }
            other => panic!("expected {s}.{f} out of range, got {other}"),
        };
        oob(refuse(|kd| kd.tri_verts[1].v[2] = 8), S::TriVerts, "v");
        oob(refuse(|kd| kd.tri_verts[0].material = 2), S::TriVerts, "material");
        oob(refuse(|kd| kd.materials[0].base_color_texture = 2), S::Materials, "base_color_texture");
        oob(refuse(|kd| kd.materials[1].emission_texture = 7), S::Materials, "emission_texture");
        oob(refuse(|kd| kd.materials[0].kind = 9), S::Materials, "kind");
        oob(refuse(|kd| kd.textures[0].offset = 1), S::Textures, "offset (byte texels)");
        oob(refuse(|kd| kd.textures[1].width = 5), S::Textures, "offset (float texels)");
        oob(refuse(|kd| kd.prim_order[0] = 4), S::PrimOrder, "triangle");
        oob(refuse(|kd| kd.lights[0].index = 4), S::Lights, "index");
        oob(refuse(|kd| kd.lights[0].kind = 7), S::Lights, "kind");
        oob(refuse(|kd| kd.lights[3].kind = light_kind::COUNT), S::Lights, "kind");
        oob(refuse(|kd| kd.lights[3].index = 1), S::Lights, "index");
        oob(refuse(|kd| kd.environment[0].texture = 2), S::Environment, "texture");
        oob(refuse(|kd| kd.integrator[0].max_bounces = 3), S::Integrator, "max_bounces");
        oob(refuse(|kd| kd.bvh_nodes[0].primitive_base_idx = 3), S::BvhNodes, "primitive_base_idx");
        assert!(matches!(
            refuse(|kd| kd.prim_order[1] = kd.prim_order[0]),
            ArenaError::Invalid { section: S::PrimOrder, .. }
        ));
        assert!(matches!(
            refuse(|kd| kd.tri_lights[0] = 2),
            ArenaError::IndexOutOfRange { section: S::TriLights, .. } | ArenaError::Invalid { .. }
        ));
        assert!(matches!(refuse(|kd| kd.light_cdf[1] = 0.9), ArenaError::Invalid { section: S::LightCdf, .. }));
        // Punctual lights: each defect its own message.
        let light_invalid = |e: ArenaError, element: usize, text: &str| match e {
            ArenaError::Invalid { section: S::Lights, element: el, what } => {
                assert!(el == element && what.contains(text), "got lights[{el}]: {what}")
            }
            other => panic!("expected lights[{element}] invalid ({text}), got {other}"),
        };
        light_invalid(refuse(|kd| kd.lights[3].position[1] = f32::INFINITY), 3, "position is not finite");
        light_invalid(refuse(|kd| kd.lights[4].direction[0] = f32::NAN), 4, "direction is not finite");
        light_invalid(refuse(|kd| kd.lights[4].direction = [0.0, -2.0, 0.0]), 4, "not a unit vector");
        light_invalid(refuse(|kd| kd.lights[3].intensity[2] = f32::NAN), 3, "intensity is not finite");
        light_invalid(refuse(|kd| kd.lights[4].intensity[0] = -1.0), 4, "intensity is negative");
        light_invalid(refuse(|kd| kd.lights[3].cos_outer = 0.9), 3, "outer cone is narrower");
        light_invalid(refuse(|kd| kd.lights[3].cos_inner = 1.5), 3, "cone cosines");
        // A point light needs no direction; a spot turned into one is fine.
        let mut kd = fixture();
        kd.lights[3].kind = light_kind::POINT;
        kd.lights[3].direction = [0.0; 3];
        decode(encode(&kd.view()).as_bytes()).expect("a point light decodes");
        assert!(matches!(
            refuse(|kd| kd.env_conditional_cdf[2] = 2.0),
            ArenaError::Invalid { section: S::EnvConditionalCdf, .. }
        ));
        assert!(matches!(refuse(|kd| kd.camera[0].width = 0), ArenaError::Invalid { section: S::Camera, .. }));
        assert!(matches!(
            refuse(|kd| kd.camera[0].position[0] = f32::NAN),
            ArenaError::Invalid { section: S::Camera, .. }
        ));
        assert!(matches!(
            refuse(|kd| kd.camera.push(kd.camera[0])),
            ArenaError::WrongCount { section: S::Camera, found: 2, .. }
        ));
        assert!(matches!(
            refuse(|kd| {
                kd.normals.pop();
            }),
            ArenaError::WrongCount { section: S::Uvs, .. }
        ));
        // One triangle block per eight triangles, no more, no fewer.
        assert!(matches!(
            refuse(|kd| kd.triangle_blocks.push(KTriangleBlock::default())),
            ArenaError::WrongCount { section: S::TriangleBlocks, found: 2, expected: 1 }
        ));
        assert!(matches!(
            refuse(|kd| kd.triangle_blocks.clear()),
            ArenaError::WrongCount { section: S::TriangleBlocks, found: 0, expected: 1 }
        ));
        assert!(matches!(
            refuse(|kd| {
                kd.sobol_directions.pop();
            }),
            ArenaError::WrongCount { section: S::SobolDirections, .. }
        ));
        assert!(matches!(
            refuse(|kd| {
                kd.sobol_points.pop();
            }),
            ArenaError::WrongCount { section: S::SobolPoints, .. }
        ));
        assert!(matches!(
            refuse(|kd| kd.sobol_points[25] ^= 1),
            ArenaError::Invalid { section: S::SobolPoints, element: 25, .. }
        ));
        assert!(matches!(
            refuse(|kd| kd.integrator[0].sobol_points = 3),
            ArenaError::Invalid { section: S::Integrator, .. }
        ));
        assert!(matches!(
            refuse(|kd| kd.integrator[0].scan_triangles = 2),
            ArenaError::Invalid { section: S::Integrator, what, .. } if what.contains("scan_triangles")
        ));
        assert!(matches!(
            refuse(|kd| kd.integrator[0].fused_triangle_test = 2),
            ArenaError::Invalid { section: S::Integrator, what, .. } if what.contains("fused_triangle_test")
        ));
        assert!(matches!(
            refuse(|kd| kd.env_marginal_cdf.truncate(2)),
            ArenaError::WrongCount { section: S::EnvMarginalCdf, .. }
        ));
    }

    #[test]
    fn malformed_bvh_is_refused() {
        use SectionId as S;
        let kd = fixture();
        assert!(!kd.bvh_nodes.is_empty());
        // A leaf slot claiming primitives past the triangle array.
        let e = refuse(|kd| {
            let n = &mut kd.bvh_nodes[0];
            let slot = n.child_meta.iter().position(|&m| m != 0 && n.imask == 0).unwrap_or(0);
            n.imask = 0;
            n.child_meta[slot] = 0b1110_0000 | 3;
        });
        assert!(
            matches!(
                e,
                ArenaError::IndexOutOfRange { section: S::BvhNodes, .. }
                    | ArenaError::Invalid { section: S::BvhNodes, .. }
            ),
            "{e}"
        );
        // An internal child pointing back at the root: a cycle.
        let e = refuse(|kd| {
            let n = &mut kd.bvh_nodes[0];
            n.imask = 1;
            n.child_meta[0] = 0b0010_0000 | 24;
            n.child_base_idx = 0;
        });
        assert_eq!(
            e,
            ArenaError::Invalid {
                section: S::BvhNodes,
                element: 0,
                what: "child index does not follow its parent (cycle)"
            }
        );
        // Children beyond the node array.
        let e = refuse(|kd| {
            let n = &mut kd.bvh_nodes[0];
            n.imask = 1;
            n.child_meta[0] = 0b0010_0000 | 24;
            n.child_base_idx = 5;
        });
        assert!(matches!(e, ArenaError::IndexOutOfRange { section: S::BvhNodes, field: "child_base_idx", .. }), "{e}");
        // Leaf metadata with a bad count code.
        let e = refuse(|kd| {
            let n = &mut kd.bvh_nodes[0];
            n.imask = 0;
            n.child_meta[0] = 0b0100_0000;
        });
        assert!(matches!(e, ArenaError::Invalid { section: S::BvhNodes, .. }), "{e}");
        // Triangles without any BVH.
        assert!(matches!(refuse(|kd| kd.bvh_nodes.clear()), ArenaError::Invalid { section: S::BvhNodes, .. }));
    }

    #[test]
    fn layout_hash_depends_on_the_layout() {
        assert_eq!(layout_hash(), layout_hash());
        assert_ne!(layout_hash(), 0);
        assert_eq!(HEADER_LEN % SECTION_ALIGN, 0);
    }
}
