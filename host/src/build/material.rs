//! Materials and their textures' lookups in kernel form: each material slot
//! names an arena texture that carries the slot's coordinate set,
//! transform, wrap modes and filter (`KTexture::sampling`). A scene
//! texture's plain lookup (set 0, repeat, bilinear) is its own entry, at
//! its own index; every other lookup is an entry appended after the scene's
//! textures, sharing the texels (one per distinct lookup).

use super::BuildError;
use crate::scene::{Alpha, Material, MaterialKind, Scene, TextureMap, Wrap};
use glam::Vec3;
use phitrace_shared::layout::*;
use std::collections::HashMap;

/// The arena textures made so far for lookups other than the plain one.
#[derive(Default)]
pub(super) struct TextureEntries {
    made: HashMap<(u32, u32, [u32; 6]), u32>,
}

impl TextureEntries {
    /// The arena texture of scene texture `t` (already in `kd.textures`)
    /// looked up as `map`.
    pub(super) fn entry(&mut self, kd: &mut KernelData, t: u32, map: &TextureMap) -> u32 {
        let (sampling, transform) = sampling(map);
        if sampling == 0 {
            return t;
        }
        *self.made.entry((t, sampling, transform.map(f32::to_bits))).or_insert_with(|| {
            let id = kd.textures.len() as u32;
            kd.textures.push(KTexture { sampling, transform, ..kd.textures[t as usize] });
            id
        })
    }
}

/// `map` as `KTexture::sampling` bits and transform.
fn sampling(map: &TextureMap) -> (u32, [f32; 6]) {
    let wrap = |w: Wrap| match w {
        Wrap::Repeat => texture_sampling::REPEAT,
        Wrap::Clamp => texture_sampling::CLAMP,
        Wrap::Mirror => texture_sampling::MIRROR,
    };
    let mut s = wrap(map.wrap[0]) | wrap(map.wrap[1]) << texture_sampling::WRAP_V_SHIFT;
    if map.nearest {
        s |= texture_sampling::NEAREST;
    }
    if map.set == 1 {
        s |= texture_sampling::UV_SET_1;
    }
    let transform = match map.transform {
        Some(t) if t.iter().all(|c| c.is_finite()) && t != [1.0, 0.0, 0.0, 0.0, 1.0, 0.0] => {
            s |= texture_sampling::TRANSFORM;
            t
        }
        _ => [0.0; 6],
    };
    (s, transform)
}

/// Whether a slot of some material reads texture coordinate set 1.
pub(super) fn uses_set_1(scene: &Scene) -> bool {
    scene.materials.iter().any(|m| {
        [
            (m.base_color_texture, m.maps.base_color),
            (m.metallic_roughness_texture, m.maps.metallic_roughness),
            (m.normal_texture, m.maps.normal),
            (m.emission_texture, m.maps.emission),
            (m.coat_texture, m.maps.coat),
            (m.coat_roughness_texture, m.maps.coat_roughness),
            (m.specular_texture, m.maps.specular),
            (m.specular_tint_texture, m.maps.specular_tint),
            (m.sheen_color_texture, m.maps.sheen_color),
            (m.sheen_roughness_texture, m.maps.sheen_roughness),
            (m.transmission_texture, m.maps.transmission),
            (m.coat_normal_texture, m.maps.coat_normal),
        ]
        .iter()
        .any(|(t, map)| t.is_some() && map.set == 1)
    })
}

/// The kernel form of material `m`, its textures' lookups added to `kd`.
pub(super) fn kernel_material(
    scene: &Scene,
    m: &Material,
    kd: &mut KernelData,
    entries: &mut TextureEntries,
) -> Result<KMaterial, BuildError> {
    let mut slot = |t: Option<u32>, map: &TextureMap| -> Result<u32, BuildError> {
        let Some(t) = t else { return Ok(NONE) };
        if t as usize >= scene.textures.len() {
            return Err(BuildError::TextureIndex { material: m.name.clone(), texture: t, count: scene.textures.len() });
        }
        if map.set > 1 {
            return Err(BuildError::TextureSet { material: m.name.clone(), set: map.set });
        }
        Ok(entries.entry(kd, t, map))
    };
    let base_color_texture = slot(m.base_color_texture, &m.maps.base_color)?;
    let emission_texture = slot(m.emission_texture, &m.maps.emission)?;
    let metallic_roughness_texture = slot(m.metallic_roughness_texture, &m.maps.metallic_roughness)?;
    let normal_texture = slot(m.normal_texture, &m.maps.normal)?;
    let coat_texture = slot(m.coat_texture, &m.maps.coat)?;
    let coat_roughness_texture = slot(m.coat_roughness_texture, &m.maps.coat_roughness)?;
    let specular_texture = slot(m.specular_texture, &m.maps.specular)?;
    let specular_tint_texture = slot(m.specular_tint_texture, &m.maps.specular_tint)?;
    let sheen_color_texture = slot(m.sheen_color_texture, &m.maps.sheen_color)?;
    let sheen_roughness_texture = slot(m.sheen_roughness_texture, &m.maps.sheen_roughness)?;
    let transmission_texture = slot(m.transmission_texture, &m.maps.transmission)?;
    let coat_normal_texture = slot(m.coat_normal_texture, &m.maps.coat_normal)?;
    let kind = match m.kind {
        MaterialKind::Diffuse => material_kind::DIFFUSE,
        MaterialKind::Conductor => material_kind::CONDUCTOR,
        MaterialKind::Dielectric => material_kind::DIELECTRIC,
        MaterialKind::Principled => material_kind::PRINCIPLED,
    };
    let roughness = if m.roughness.is_finite() { m.roughness.clamp(0.0, 1.0) } else { 0.5 };
    let ior = if m.ior.is_finite() && m.ior > 0.0 { m.ior } else { 1.5 };
    let sanitize = |c: Vec3| {
        if c.is_finite() {
            c.max(Vec3::ZERO)
        } else {
            Vec3::ZERO
        }
    };
    let mut flags = if m.emission_two_sided { material_flags::EMISSION_TWO_SIDED } else { 0 };
    if m.kind == MaterialKind::Dielectric && m.rough_transmission && roughness > 0.0 {
        flags |= material_flags::ROUGH;
    }
    let (mut alpha_factor, mut alpha_cutoff) = (1.0, 0.0);
    match m.alpha {
        Alpha::Opaque => {}
        Alpha::Mask { cutoff } => {
            flags |= material_flags::ALPHA_MASK;
            alpha_cutoff = if cutoff.is_finite() { cutoff } else { 0.5 };
        }
        Alpha::Blend => flags |= material_flags::ALPHA_BLEND,
    }
    if flags & (material_flags::ALPHA_MASK | material_flags::ALPHA_BLEND) != 0 {
        alpha_factor = if m.alpha_factor.is_finite() { m.alpha_factor.clamp(0.0, 1.0) } else { 1.0 };
    }
    Ok(KMaterial {
        base_color: sanitize(m.base_color).extend(alpha_factor).to_array(),
        emission: sanitize(m.emission).extend(0.0).to_array(),
        kind,
        base_color_texture,
        emission_texture,
        flags,
        alpha: roughness * roughness,
        ior,
        metallic: if m.metallic.is_finite() { m.metallic.clamp(0.0, 1.0) } else { 0.0 },
        metallic_roughness_texture,
        normal_texture,
        normal_scale: if m.normal_scale.is_finite() { m.normal_scale } else { 1.0 },
        alpha_cutoff,
        absorption: if m.absorption.is_finite() { m.absorption.max(Vec3::ZERO).to_array() } else { [0.0; 3] },
        specular: if m.specular.is_finite() { m.specular.clamp(0.0, 2.0) } else { 1.0 },
        specular_tint: if m.specular_tint.is_finite() {
            m.specular_tint.clamp(Vec3::ZERO, Vec3::ONE)
        } else {
            Vec3::ONE
        }
        .to_array(),
        coat: if m.coat.is_finite() { m.coat.clamp(0.0, 1.0) } else { 0.0 },
        coat_alpha: if m.coat_roughness.is_finite() { m.coat_roughness.clamp(0.0, 1.0).powi(2) } else { 0.0009 },
        coat_texture,
        coat_roughness_texture,
        specular_texture,
        specular_tint_texture,
        sheen_color: sanitize(m.sheen_color).to_array(),
        sheen_roughness: if m.sheen_roughness.is_finite() { m.sheen_roughness.clamp(0.0, 1.0) } else { 0.0 },
        sheen_color_texture,
        sheen_roughness_texture,
        transmission: if m.kind == MaterialKind::Principled && m.transmission.is_finite() {
            m.transmission.clamp(0.0, 1.0)
        } else {
            0.0
        },
        transmission_texture,
        coat_normal_texture,
        coat_normal_scale: if m.coat_normal_scale.is_finite() { m.coat_normal_scale } else { 1.0 },
        _pad: [0; 2],
    })
}
