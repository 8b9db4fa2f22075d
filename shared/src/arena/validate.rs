//! Validation of a decoded arena's contents: every index one section holds
//! into another, every count that two sections must agree on, every value
//! the kernel divides by, loops on or indexes with.
//!
//! [`validate`] runs the checks as numbered steps, one function each, and
//! stops at the first defect with its own [`ArenaError`] variant naming the
//! section, the element and the value. The order is part of the contract
//! (an arena with two defects reports the first), and so are the messages.
//! Nothing here may trust a value before it is checked, and nothing may
//! panic on any input: what passes must let the kernel render without
//! reading out of bounds or looping forever. The tests below damage one
//! field of a complete arena at a time and assert the error it gives.

use super::error::{invalid, oob, ArenaError};
use crate::layout::*;
use crate::sobol;

/// The deepest BVH the kernel walks: the CWBVH traversal stack of obvhs
/// holds 32 entries, and so does the kernel's.
pub const MAX_BVH_DEPTH: u32 = 32;

/// Check every cross-reference of a KernelGlobals.
pub fn validate(kg: &KernelGlobals<'_>) -> Result<(), ArenaError> {
    // 1. One camera, one integrator record, one environment record.
    check_singletons(kg)?;
    // 2. The camera: an image, a finite frame, a field of view, a lens.
    check_camera(&kg.camera[0])?;
    // 3. The integrator record against the Sobol tables, and its flags.
    check_integrator(kg)?;
    // 4. Triangles, their blocks, vertex data, materials and BVH order.
    check_geometry(kg)?;
    // 5. The BVH: traversal stays in bounds and terminates.
    check_bvh(kg.bvh_nodes, kg.triangle_count())?;
    // 6. Materials and the textures they and the texel sections hold.
    check_materials_and_textures(kg)?;
    // 7. Lights: kinds, targets, the selection CDF and the per-triangle map.
    check_lights(kg)?;
    // 8. The environment and its importance table.
    check_environment(kg)
}

/// Step 1: the sections that hold exactly one record.
fn check_singletons(kg: &KernelGlobals<'_>) -> Result<(), ArenaError> {
    use SectionId as S;
    for (section, found) in
        [(S::Camera, kg.camera.len()), (S::Integrator, kg.integrator.len()), (S::Environment, kg.environment.len())]
    {
        if found != 1 {
            return Err(ArenaError::WrongCount { section, found, expected: 1 });
        }
    }
    Ok(())
}

/// Step 2: the camera can make rays: a non-empty image, a finite frame,
/// a field of view in (0, 180) degrees and a well-formed lens.
fn check_camera(cam: &KCamera) -> Result<(), ArenaError> {
    use SectionId as S;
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
    Ok(())
}

/// Step 3: the integrator record against the Sobol tables: whole
/// dimensions, enough of them for the bounce count; a points table of a
/// power-of-two count; the two flags 0 or 1; then the points themselves,
/// exactly those the directions give.
fn check_integrator(kg: &KernelGlobals<'_>) -> Result<(), ArenaError> {
    use SectionId as S;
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
    // The two flags.
    if integ.scan_triangles > 1 {
        return Err(invalid(S::Integrator, 0, "scan_triangles must be 0 or 1"));
    }
    if integ.fused_triangle_test > 1 {
        return Err(invalid(S::Integrator, 0, "fused_triangle_test must be 0 or 1"));
    }
    if integ.sampler > crate::layout::sampler_kind::SOBOL_OWEN {
        return Err(invalid(S::Integrator, 0, "unknown sampler"));
    }
    if integ.pixel_samples > crate::cmj::MAX_COUNT {
        return Err(invalid(S::Integrator, 0, "pixel_samples must be at most 2^20"));
    }
    if !(integ.adaptive_threshold.is_finite() && integ.adaptive_threshold >= 0.0) {
        return Err(invalid(S::Integrator, 0, "adaptive_threshold must be finite and not negative"));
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
    Ok(())
}

/// Step 4: one triangle block per eight triangles, one `prim_order` entry
/// per triangle (a permutation), vertex and material indices in range.
fn check_geometry(kg: &KernelGlobals<'_>) -> Result<(), ArenaError> {
    use SectionId as S;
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
    Ok(())
}

/// Step 6: material kinds and texture ids; texture sizes, formats and
/// texel ranges.
fn check_materials_and_textures(kg: &KernelGlobals<'_>) -> Result<(), ArenaError> {
    use SectionId as S;
    let textures = kg.textures.len();
    for (i, m) in kg.materials.iter().enumerate() {
        if m.kind >= material_kind::COUNT {
            return Err(oob(S::Materials, i, "kind", m.kind as u64, material_kind::COUNT as usize));
        }
        for (field, t) in [
            ("base_color_texture", m.base_color_texture),
            ("emission_texture", m.emission_texture),
            ("metallic_roughness_texture", m.metallic_roughness_texture),
            ("normal_texture", m.normal_texture),
            ("coat_texture", m.coat_texture),
            ("coat_roughness_texture", m.coat_roughness_texture),
            ("specular_texture", m.specular_texture),
            ("specular_tint_texture", m.specular_tint_texture),
            ("sheen_color_texture", m.sheen_color_texture),
            ("sheen_roughness_texture", m.sheen_roughness_texture),
            ("transmission_texture", m.transmission_texture),
            ("coat_normal_texture", m.coat_normal_texture),
        ] {
            if t != NONE && t as usize >= textures {
                return Err(oob(S::Materials, i, field, t as u64, textures));
            }
        }
        if !(0.0..=1.0).contains(&m.metallic) {
            return Err(invalid(S::Materials, i, "metallic outside [0, 1]"));
        }
        if !(0.0..=1.0).contains(&m.transmission) {
            return Err(invalid(S::Materials, i, "transmission outside [0, 1]"));
        }
        if !(m.normal_scale.is_finite() && m.coat_normal_scale.is_finite()) {
            return Err(invalid(S::Materials, i, "normal_scale or coat_normal_scale not finite"));
        }
        let layers = [m.specular, m.coat, m.coat_alpha, m.sheen_roughness].into_iter().chain(m.specular_tint);
        if !layers.chain(m.sheen_color).all(|x| x.is_finite() && x >= 0.0) {
            return Err(invalid(S::Materials, i, "specular, tint, coat or sheen negative or not finite"));
        }
        if !m.absorption.iter().all(|a| a.is_finite() && *a >= 0.0) {
            return Err(invalid(S::Materials, i, "absorption negative or not finite"));
        }
        if m.flags & !material_flags::ALL != 0 {
            return Err(invalid(S::Materials, i, "unknown flags"));
        }
        let alpha = m.flags & (material_flags::ALPHA_MASK | material_flags::ALPHA_BLEND);
        if alpha == material_flags::ALPHA_MASK | material_flags::ALPHA_BLEND {
            return Err(invalid(S::Materials, i, "both alpha mask and alpha blend"));
        }
        if alpha != 0 && !((0.0..=1.0).contains(&m.base_color[3]) && m.alpha_cutoff.is_finite()) {
            return Err(invalid(S::Materials, i, "alpha factor outside [0, 1] or cutoff not finite"));
        }
        // A normal map needs the tangents of the vertices it shades.
        if m.normal_texture != NONE && kg.tangents.len() != kg.normals.len() {
            return Err(ArenaError::WrongCount {
                section: S::Tangents,
                found: kg.tangents.len(),
                expected: kg.normals.len(),
            });
        }
    }
    if !kg.tangents.is_empty() && kg.tangents.len() != kg.normals.len() {
        return Err(ArenaError::WrongCount {
            section: S::Tangents,
            found: kg.tangents.len(),
            expected: kg.normals.len(),
        });
    }
    for (section, found) in [(S::Colors, kg.colors.len()), (S::Uvs1, kg.uvs1.len())] {
        if found != 0 && found != kg.normals.len() {
            return Err(ArenaError::WrongCount { section, found, expected: kg.normals.len() });
        }
    }
    for (i, t) in kg.textures.iter().enumerate() {
        if t.width == 0 || t.height == 0 {
            return Err(invalid(S::Textures, i, "texture has zero width or height"));
        }
        let s = t.sampling;
        let wraps =
            [s & texture_sampling::WRAP_MASK, (s >> texture_sampling::WRAP_V_SHIFT) & texture_sampling::WRAP_MASK];
        if s & !texture_sampling::ALL != 0 || wraps.iter().any(|&w| w > texture_sampling::MIRROR) {
            return Err(invalid(S::Textures, i, "unknown sampling bits"));
        }
        if s & texture_sampling::TRANSFORM != 0 && !t.transform.iter().all(|c| c.is_finite()) {
            return Err(invalid(S::Textures, i, "transform not finite"));
        }
        // Coordinate set 1 needs every vertex's.
        if s & texture_sampling::UV_SET_1 != 0 && kg.uvs1.len() != kg.normals.len() {
            return Err(ArenaError::WrongCount { section: S::Uvs1, found: kg.uvs1.len(), expected: kg.normals.len() });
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
    Ok(())
}

/// Step 7: each light's kind and target (triangle lights mapped back by
/// `tri_lights`, the environment light named by the environment, punctual
/// lights well formed), selection probabilities, the CDF, the map.
fn check_lights(kg: &KernelGlobals<'_>) -> Result<(), ArenaError> {
    use SectionId as S;
    let lights = kg.lights.len();
    let tris = kg.triangle_count();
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
            light_kind::POINT | light_kind::SPOT | light_kind::DIRECTIONAL => check_punctual(i, l)?,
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
    check_cdf(S::LightCdf, kg.light_cdf)?;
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
    Ok(())
}

/// Step 8: a finite colour and rotation, its light and map, and an
/// importance table of the map's size times 1, 2 or 4 whose rows are CDFs.
fn check_environment(kg: &KernelGlobals<'_>) -> Result<(), ArenaError> {
    use SectionId as S;
    let env = &kg.environment[0];
    let (lights, textures) = (kg.lights.len(), kg.textures.len());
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
        let (mw, mh) = (t.width as usize, t.height as usize);
        if ![1, 2, 4].iter().any(|&k| (k * mw, k * mh) == (w, h)) {
            return Err(invalid(S::Environment, 0, "importance table is not the map's size times 1, 2 or 4"));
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
    check_cdf(S::EnvMarginalCdf, kg.env_marginal_cdf)?;
    if w > 0 {
        for row in kg.env_conditional_cdf.chunks_exact(w + 1) {
            check_cdf(S::EnvConditionalCdf, row)?;
        }
    }
    Ok(())
}

fn finite(v: &[f32; 4]) -> bool {
    v.iter().all(|c| c.is_finite())
}

/// A CDF runs from 0 to 1, non-decreasing, finite (empty is allowed).
fn check_cdf(section: SectionId, cdf: &[f32]) -> Result<(), ArenaError> {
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

/// Step 5: check the CWBVH so that traversal stays in bounds and terminates: every
/// internal child lies after its parent (no cycles) and inside the node array,
/// every leaf's primitives inside the triangle array, child metadata well
/// formed, depth within the traversal stack.
fn check_bvh(nodes: &[CwBvhNode], tris: usize) -> Result<(), ArenaError> {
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
fn check_punctual(i: usize, l: &KLight) -> Result<(), ArenaError> {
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
    use super::super::fixture::fixture;
    use super::super::{decode, encode};
    use super::*;

    /// Encode, apply `edit` to the decoded-layout bytes of the owned data,
    /// re-encode, and decode: the error the edit causes.
    fn refuse(edit: impl FnOnce(&mut KernelData)) -> ArenaError {
        let mut kd = fixture();
        edit(&mut kd);
        decode(encode(&kd.view()).as_bytes()).expect_err("edited arena must be refused")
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
        oob(refuse(|kd| kd.materials[0].normal_texture = 2), S::Materials, "normal_texture");
        oob(refuse(|kd| kd.materials[1].metallic_roughness_texture = 5), S::Materials, "metallic_roughness_texture");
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
        // A table of k times the map's size (k = 2 decodes; k = 3 does not).
        let refined = |kd: &mut KernelData, k: u32| {
            let (w, h) = (4 * k, 2 * k);
            (kd.environment[0].table_width, kd.environment[0].table_height) = (w, h);
            kd.env_marginal_cdf = (0..=h).map(|i| i as f32 / h as f32).collect();
            kd.env_conditional_cdf = (0..h).flat_map(|_| (0..=w).map(move |i| i as f32 / w as f32)).collect();
        };
        let mut kd = fixture();
        refined(&mut kd, 2);
        decode(encode(&kd.view()).as_bytes()).expect("a table of twice the map's size decodes");
        match refuse(|kd| refined(kd, 3)) {
            ArenaError::Invalid { section: S::Environment, what, .. } => assert!(what.contains("times 1, 2 or 4")),
            e => panic!("{e:?}"),
        }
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
        // A normal map without tangents, and tangents of the wrong count.
        assert!(matches!(
            refuse(|kd| kd.materials[0].normal_texture = 0),
            ArenaError::WrongCount { section: S::Tangents, found: 0, expected: 8 }
        ));
        assert!(matches!(
            refuse(|kd| kd.tangents = vec![[1.0, 0.0, 0.0, 1.0]; 7]),
            ArenaError::WrongCount { section: S::Tangents, found: 7, expected: 8 }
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
            refuse(|kd| kd.integrator[0].pixel_samples = (1 << 20) + 1),
            ArenaError::Invalid { section: S::Integrator, what, .. } if what.contains("pixel_samples")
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

    /// Alpha flags, texture lookups, vertex colours and the second
    /// coordinate set: each malformed field is refused with its section.
    #[test]
    fn alpha_and_texture_lookups_are_checked() {
        use SectionId as S;
        let invalid = |e: ArenaError, s: S, text: &str| match e {
            ArenaError::Invalid { section, what, .. } => {
                assert!(section == s && what.contains(text), "got {section}: {what}")
            }
            other => panic!("expected {s} invalid ({text}), got {other}"),
        };
        invalid(refuse(|kd| kd.materials[0].flags = 64), S::Materials, "unknown flags");
        invalid(refuse(|kd| kd.materials[1].absorption[2] = -1.0), S::Materials, "absorption");
        invalid(refuse(|kd| kd.materials[0].coat = f32::NAN), S::Materials, "coat");
        invalid(refuse(|kd| kd.materials[0].specular_tint[1] = -0.5), S::Materials, "tint");
        invalid(refuse(|kd| kd.materials[0].sheen_color[0] = f32::INFINITY), S::Materials, "sheen");
        invalid(refuse(|kd| kd.materials[1].sheen_roughness = -0.1), S::Materials, "sheen");
        let oob = |e: ArenaError, field: &str| match e {
            ArenaError::IndexOutOfRange { section: S::Materials, field: f, .. } => assert_eq!(f, field),
            other => panic!("expected {field} out of bounds, got {other}"),
        };
        oob(refuse(|kd| kd.materials[0].sheen_color_texture = 9), "sheen_color_texture");
        oob(refuse(|kd| kd.materials[1].sheen_roughness_texture = 9), "sheen_roughness_texture");
        oob(refuse(|kd| kd.materials[0].transmission_texture = 9), "transmission_texture");
        oob(refuse(|kd| kd.materials[1].coat_normal_texture = 9), "coat_normal_texture");
        invalid(refuse(|kd| kd.materials[0].coat_normal_scale = f32::NAN), S::Materials, "coat_normal_scale");
        invalid(refuse(|kd| kd.materials[0].transmission = f32::NAN), S::Materials, "transmission");
        invalid(refuse(|kd| kd.materials[1].transmission = 1.5), S::Materials, "transmission");
        let both = material_flags::ALPHA_MASK | material_flags::ALPHA_BLEND;
        invalid(refuse(|kd| kd.materials[0].flags = both), S::Materials, "both alpha");
        invalid(
            refuse(|kd| {
                kd.materials[0].flags = material_flags::ALPHA_BLEND;
                kd.materials[0].base_color[3] = 1.5;
            }),
            S::Materials,
            "alpha factor",
        );
        invalid(
            refuse(|kd| {
                kd.materials[0].flags = material_flags::ALPHA_MASK;
                kd.materials[0].alpha_cutoff = f32::NAN;
            }),
            S::Materials,
            "cutoff",
        );
        invalid(refuse(|kd| kd.textures[0].sampling = 1 << 9), S::Textures, "sampling");
        invalid(refuse(|kd| kd.textures[0].sampling = 3), S::Textures, "sampling");
        invalid(
            refuse(|kd| {
                kd.textures[0].sampling = texture_sampling::TRANSFORM;
                kd.textures[0].transform[4] = f32::INFINITY;
            }),
            S::Textures,
            "transform",
        );
        let count = |e: ArenaError, s: S| match e {
            ArenaError::WrongCount { section, .. } => assert_eq!(section, s),
            other => panic!("expected a wrong count of {s}, got {other}"),
        };
        count(refuse(|kd| kd.textures[0].sampling = texture_sampling::UV_SET_1), S::Uvs1);
        count(refuse(|kd| kd.colors = vec![[1.0; 4]; kd.normals.len() + 1]), S::Colors);
        count(refuse(|kd| kd.uvs1 = vec![[0.0; 2]; 1]), S::Uvs1);
        // Well-formed, they decode.
        let mut kd = fixture();
        kd.materials[0].flags = material_flags::ALPHA_MASK;
        kd.materials[0].alpha_cutoff = 0.5;
        kd.textures[0].sampling = texture_sampling::UV_SET_1
            | texture_sampling::NEAREST
            | texture_sampling::MIRROR << texture_sampling::WRAP_V_SHIFT;
        kd.uvs1 = vec![[0.5; 2]; kd.normals.len()];
        kd.colors = vec![[1.0; 4]; kd.normals.len()];
        decode(encode(&kd.view()).as_bytes()).expect("a well-formed arena decodes");
    }
}
