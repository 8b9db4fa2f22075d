//! glTF materials: pbrMetallicRoughness and its textures, the normal map,
//! emission, glass (KHR_materials_transmission, KHR_materials_ior), and the
//! images behind the textures (decoded once, sRGB for colour slots, linear
//! for data slots). What renders and how is in docs/materials.md.

use super::*;
use crate::scene::{Alpha, TextureMap, Wrap};

impl Ctx<'_> {
    /// The scene material for glTF material `index` (None = the glTF
    /// default material: white, metallic 1, roughness 1).
    pub(super) fn material(&mut self, index: Option<usize>) -> Result<u32, ImportError> {
        if let Some(&m) = self.materials.get(&index) {
            return Ok(m);
        }
        let root = self.root;
        let default = json::Material::default();
        let (mat, label) = match index {
            Some(i) => {
                let m = root.materials.get(i).ok_or_else(|| self.err(format!("material {i} does not exist")))?;
                let label = match &m.name {
                    Some(n) => format!("material '{n}'"),
                    None => format!("material {i}"),
                };
                (m, label)
            }
            None => {
                self.report.ignore(
                    "primitives without a material: the glTF default material (white, metallic 1, roughness 1)",
                );
                (&default, "default material".to_string())
            }
        };
        let pbr = &mat.pbr_metallic_roughness;
        let f = pbr.base_color_factor.0;
        let mut out = Material {
            name: mat.name.clone().unwrap_or_else(|| index.map_or("default".into(), |i| format!("material {i}"))),
            base_color: Vec3::new(f[0], f[1], f[2]),
            ..Default::default()
        };
        use json::material::AlphaMode;
        out.alpha_factor = f[3];
        out.alpha = match mat.alpha_mode {
            Checked::Valid(AlphaMode::Opaque) => Alpha::Opaque,
            Checked::Valid(AlphaMode::Mask) => {
                let cutoff = mat.alpha_cutoff.map_or(0.5, |c| c.0);
                if !cutoff.is_finite() {
                    return Err(self.err(format!("{label}: alphaCutoff {cutoff} is not a number")));
                }
                Alpha::Mask { cutoff }
            }
            Checked::Valid(AlphaMode::Blend) => Alpha::Blend,
            Checked::Invalid => {
                self.report.ignore(format!("{label}: unknown alphaMode, imported opaque"));
                Alpha::Opaque
            }
        };
        if let Some(t) = &pbr.base_color_texture {
            let transform = t.extensions.as_ref().and_then(|e| e.texture_transform.clone());
            (out.base_color_texture, out.maps.base_color) =
                self.texture(t.index.value(), t.tex_coord, transform, &label, "baseColorTexture", true)?;
        }
        let metallic = pbr.metallic_factor.0.clamp(0.0, 1.0);
        out.roughness = pbr.roughness_factor.0.clamp(0.0, 1.0);
        out.metallic = metallic;
        if let Some(t) = &pbr.metallic_roughness_texture {
            let transform = t.extensions.as_ref().and_then(|e| e.texture_transform.clone());
            (out.metallic_roughness_texture, out.maps.metallic_roughness) =
                self.texture(t.index.value(), t.tex_coord, transform, &label, "metallicRoughnessTexture", false)?;
        }
        let ext = mat.extensions.as_ref();
        let transmission_ext = ext.and_then(|e| e.transmission.as_ref());
        let transmission = transmission_ext.map_or(0.0, |t| t.transmission_factor.0.clamp(0.0, 1.0));
        let transmission_texture = transmission_ext.and_then(|t| t.transmission_texture.as_ref());
        let ior = ext.and_then(|e| e.ior.as_ref()).map(|i| i.ior.0);
        out.ior = match ior {
            Some(i) if i >= 1.0 && i.is_finite() => i,
            Some(i) => {
                self.report.ignore(format!("{label}: ior {i} is not >= 1; 1.5 used"));
                1.5
            }
            None => 1.5,
        };
        // Glass all over (full transmission, no metal, nothing per texel)
        // is the glass kind; everything else is the principled surface,
        // partly glass where it transmits. `phitrace export` marks the
        // kinds glTF has no word for (the built-in scenes' plain
        // Lambertian, plain GGX metal and glass that its texture tints
        // fully), so that they read back as they were.
        let exported = mat.extras.as_ref().and_then(|e| {
            let v = serde_json::from_str::<serde_json::Value>(e.get()).ok()?;
            Some(v.get(EXPORTED_KIND)?.as_str()?.to_string())
        });
        let plain = out.metallic_roughness_texture.is_none();
        let clear_glass = transmission == 1.0
            && metallic == 0.0
            && plain
            && transmission_texture.is_none()
            && out.base_color_texture.is_none();
        out.kind = match exported.as_deref() {
            Some("dielectric") if transmission > 0.0 => MaterialKind::Dielectric,
            _ if clear_glass => MaterialKind::Dielectric,
            Some("conductor") if plain && metallic == 1.0 => MaterialKind::Conductor,
            Some("diffuse") if plain && metallic == 0.0 => MaterialKind::Diffuse,
            _ => MaterialKind::Principled,
        };
        if out.kind == MaterialKind::Principled && transmission > 0.0 {
            // As Cycles' Principled BSDF: glass of weight transmission x (1 - metallic).
            out.transmission = transmission;
            if let Some(t) = transmission_texture {
                let transform = t.extensions.as_ref().and_then(|e| e.texture_transform.clone());
                (out.transmission_texture, out.maps.transmission) =
                    self.texture(t.index.value(), t.tex_coord, transform, &label, "transmissionTexture", false)?;
            }
            self.report.import(format!("{label}: transmission {transmission} (glass over the rest of the surface)"));
        }
        if let Some(v) = ext.and_then(|e| e.volume.as_ref()) {
            // As Blender maps it onto a Volume Absorption node (density
            // 1 / distance, colour c), whose coefficient is (1 - c) x density.
            let (d, c) = (v.attenuation_distance.0, Vec3::from_array(v.attenuation_color.0));
            if v.thickness_factor.0 > 0.0 && d > 0.0 && d.is_finite() && c.is_finite() {
                out.absorption = (Vec3::ONE - c).max(Vec3::ZERO) / d;
                self.report.import(format!("{label}: volume absorption {} per metre", out.absorption));
            }
            if v.thickness_texture.is_some() {
                self.report.import(format!("{label}: thicknessTexture not used (paths measure the thickness)"));
            }
        }
        if let Some(sp) = ext.and_then(|e| e.specular.as_ref()) {
            // As Blender maps it: Specular IOR Level = factor / 2, Specular Tint = the colour.
            out.specular = sp.specular_factor.0;
            out.specular_tint = Vec3::from_array(sp.specular_color_factor.0);
            if !(out.specular.is_finite() && out.specular_tint.is_finite()) {
                return Err(self.err(format!("{label}: KHR_materials_specular has non-finite factors")));
            }
            self.report.import(format!("{label}: specular {}, tint {}", out.specular, out.specular_tint));
            if let Some(t) = &sp.specular_texture {
                let transform = t.extensions.as_ref().and_then(|e| e.texture_transform.clone());
                (out.specular_texture, out.maps.specular) =
                    self.texture(t.index.value(), t.tex_coord, transform, &label, "specularTexture", false)?;
            }
            if let Some(t) = &sp.specular_color_texture {
                let transform = t.extensions.as_ref().and_then(|e| e.texture_transform.clone());
                (out.specular_tint_texture, out.maps.specular_tint) =
                    self.texture(t.index.value(), t.tex_coord, transform, &label, "specularColorTexture", true)?;
            }
        }
        if let Some(v) = ext.and_then(|e| e.others.get("KHR_materials_clearcoat")) {
            self.clearcoat(&mut out, v, &label)?;
        }
        if let Some(v) = ext.and_then(|e| e.others.get("KHR_materials_sheen")) {
            self.sheen(&mut out, v, &label)?;
        }
        let strength = ext.and_then(|e| e.emissive_strength.as_ref()).map_or(1.0, |s| s.emissive_strength.0);
        out.emission = Vec3::from_array(mat.emissive_factor.0) * strength;
        if let Some(t) = &mat.emissive_texture {
            let transform = t.extensions.as_ref().and_then(|e| e.texture_transform.clone());
            (out.emission_texture, out.maps.emission) =
                self.texture(t.index.value(), t.tex_coord, transform, &label, "emissiveTexture", true)?;
        }
        out.emission_two_sided = mat.double_sided;
        if let Some(n) = &mat.normal_texture {
            (out.normal_texture, out.maps.normal, out.normal_scale) = self.normal_map(n, &label, "normalTexture")?;
        }
        if mat.occlusion_texture.is_some() {
            // As Cycles: ambient occlusion is what the path tracer computes.
            self.report.import(format!("{label}: occlusionTexture not used (the renderer traces occlusion)"));
        }
        let layered = out.coat > 0.0 || out.sheen_color != Vec3::ZERO;
        let tinted = out.specular_tint != Vec3::ONE || out.specular_tint_texture.is_some();
        if out.kind == MaterialKind::Dielectric && (layered || tinted) && exported.as_deref() != Some("dielectric") {
            // Glass under a clear coat or a sheen, or whose reflection the
            // specular tint colours: the principled surface, glass all over.
            (out.kind, out.transmission) = (MaterialKind::Principled, 1.0);
        }
        if out.kind == MaterialKind::Dielectric {
            // As Cycles' Principled glass: the roughness roughens the interface.
            out.rough_transmission = out.roughness > 0.0;
            // Cycles tints each passage through the surface by the square
            // root of the base colour, so that a closed object shows it once.
            out.base_color = out.base_color.max(Vec3::ZERO).map(f32::sqrt);
        }
        if out.kind != MaterialKind::Principled
            && (out.coat > 0.0
                || out.specular != 1.0
                || out.specular_tint != Vec3::ONE
                || out.sheen_color != Vec3::ZERO)
        {
            self.report.ignore(format!(
                "{label}: the clear coat, specular and sheen factors of a {} are not rendered",
                out.kind.name()
            ));
        }
        let mut what = out.kind.name().to_string();
        if out.kind == MaterialKind::Principled {
            what += &format!(" (metallic {}, roughness {})", out.metallic, out.roughness);
        }
        if out.metallic_roughness_texture.is_some() {
            what += ", metallic-roughness texture";
        }
        if out.normal_texture.is_some() {
            what += ", normal map";
        }
        if out.coat_normal_texture.is_some() {
            what += ", the coat's own normal map";
        }
        match out.alpha {
            Alpha::Opaque => {}
            Alpha::Mask { cutoff } => what += &format!(", alpha mask (cutoff {cutoff})"),
            Alpha::Blend => what += ", alpha blend",
        }
        self.report.import(format!("{label}: {what}"));
        let id = self.scene.materials.len() as u32;
        self.scene.materials.push(out);
        self.materials.insert(index, id);
        Ok(id)
    }

    /// KHR_materials_clearcoat onto `out`, as Blender's importer maps it
    /// (the coat's roughness 0.03 where the file gives neither factor nor
    /// texture; the weight texture's R and the roughness texture's G
    /// multiply the factors); its normal map is reported as not used.
    fn clearcoat(&mut self, out: &mut Material, v: &serde_json::Value, label: &str) -> Result<(), ImportError> {
        #[derive(serde::Deserialize)]
        #[serde(rename_all = "camelCase")]
        struct Clearcoat {
            #[serde(default)]
            clearcoat_factor: f32,
            clearcoat_roughness_factor: Option<f32>,
            clearcoat_texture: Option<serde_json::Value>,
            clearcoat_roughness_texture: Option<serde_json::Value>,
            clearcoat_normal_texture: Option<serde_json::Value>,
        }
        let c: Clearcoat = serde_json::from_value(v.clone())
            .map_err(|e| self.err(format!("{label}: KHR_materials_clearcoat is not readable: {e}")))?;
        let roughness =
            c.clearcoat_roughness_factor.unwrap_or(if c.clearcoat_roughness_texture.is_some() { 0.0 } else { 0.03 });
        if !(c.clearcoat_factor.is_finite() && roughness.is_finite()) {
            return Err(self.err(format!("{label}: KHR_materials_clearcoat has non-finite factors")));
        }
        out.coat = c.clearcoat_factor;
        out.coat_roughness = roughness;
        if out.coat > 0.0 {
            self.report.import(format!("{label}: clear coat {} (roughness {roughness})", out.coat));
        }
        if let Some(t) = &c.clearcoat_texture {
            (out.coat_texture, out.maps.coat) = self.extension_texture(t, label, "clearcoatTexture", false)?;
        }
        if let Some(t) = &c.clearcoat_roughness_texture {
            (out.coat_roughness_texture, out.maps.coat_roughness) =
                self.extension_texture(t, label, "clearcoatRoughnessTexture", false)?;
        }
        if let Some(t) = &c.clearcoat_normal_texture {
            let slot = "clearcoatNormalTexture";
            let n: json::material::NormalTexture = serde_json::from_value(t.clone())
                .map_err(|e| self.err(format!("{label}: {slot} is not readable: {e}")))?;
            (out.coat_normal_texture, out.maps.coat_normal, out.coat_normal_scale) =
                self.normal_map(&n, label, slot)?;
        }
        Ok(())
    }

    /// A tangent-space normal map: its texture (linear), lookup and scale.
    fn normal_map(
        &mut self,
        n: &json::material::NormalTexture,
        label: &str,
        slot: &str,
    ) -> Result<(Option<u32>, TextureMap, f32), ImportError> {
        // gltf-json types no transform for a normal map: read it from the raw extension.
        let transform = match n.extensions.as_ref().and_then(|e| e.others.get("KHR_texture_transform")) {
            Some(v) => Some(
                serde_json::from_value(v.clone())
                    .map_err(|e| self.err(format!("{label}: {slot}: KHR_texture_transform is not readable: {e}")))?,
            ),
            None => None,
        };
        let (texture, map) = self.texture(n.index.value(), n.tex_coord, transform, label, slot, false)?;
        Ok((texture, map, if n.scale.is_finite() { n.scale } else { 1.0 }))
    }

    /// KHR_materials_sheen onto `out`, as Blender's importer maps it (Sheen
    /// Weight 1, Sheen Tint the colour factor x the colour texture's RGB,
    /// Sheen Roughness the roughness factor x the roughness texture's A;
    /// both factors 0 by default).
    fn sheen(&mut self, out: &mut Material, v: &serde_json::Value, label: &str) -> Result<(), ImportError> {
        #[derive(serde::Deserialize)]
        #[serde(rename_all = "camelCase")]
        struct Sheen {
            #[serde(default)]
            sheen_color_factor: [f32; 3],
            #[serde(default)]
            sheen_roughness_factor: f32,
            sheen_color_texture: Option<serde_json::Value>,
            sheen_roughness_texture: Option<serde_json::Value>,
        }
        let s: Sheen = serde_json::from_value(v.clone())
            .map_err(|e| self.err(format!("{label}: KHR_materials_sheen is not readable: {e}")))?;
        let color = Vec3::from_array(s.sheen_color_factor);
        if !(color.is_finite() && s.sheen_roughness_factor.is_finite()) {
            return Err(self.err(format!("{label}: KHR_materials_sheen has non-finite factors")));
        }
        (out.sheen_color, out.sheen_roughness) = (color, s.sheen_roughness_factor);
        self.report.import(format!("{label}: sheen {color} (roughness {})", out.sheen_roughness));
        if let Some(t) = &s.sheen_color_texture {
            (out.sheen_color_texture, out.maps.sheen_color) =
                self.extension_texture(t, label, "sheenColorTexture", true)?;
        }
        if let Some(t) = &s.sheen_roughness_texture {
            (out.sheen_roughness_texture, out.maps.sheen_roughness) =
                self.extension_texture(t, label, "sheenRoughnessTexture", false)?;
        }
        Ok(())
    }

    /// [`Ctx::texture`] for the texture info `t` of an extension the glTF
    /// types leave untyped (its JSON read here).
    fn extension_texture(
        &mut self,
        t: &serde_json::Value,
        label: &str,
        slot: &str,
        srgb: bool,
    ) -> Result<(Option<u32>, TextureMap), ImportError> {
        let info: json::texture::Info =
            serde_json::from_value(t.clone()).map_err(|e| self.err(format!("{label}: {slot} is not readable: {e}")))?;
        let transform = info.extensions.as_ref().and_then(|e| e.texture_transform.clone());
        self.texture(info.index.value(), info.tex_coord, transform, label, slot, srgb)
    }

    /// The scene texture of glTF texture `t` for a material slot, and how
    /// the slot looks it up: colour data (`srgb`: base colour, emission) or
    /// linear data (metallic-roughness, normal maps: the image's bytes as
    /// they are). Each image is decoded once and imported once per kind.
    fn texture(
        &mut self,
        t: usize,
        tex_coord: u32,
        transform: Option<json::extensions::texture::TextureTransform>,
        label: &str,
        slot: &str,
        srgb: bool,
    ) -> Result<(Option<u32>, TextureMap), ImportError> {
        let Some(image) = self.root.textures.get(t).map(|t| t.source.value()) else {
            return Err(self.err(format!("{label}: {slot}: texture {t} does not exist")));
        };
        let map = self.texture_map(t, tex_coord, transform.as_ref(), label, slot)?;
        if let Some(&id) = self.textures.get(&(image, srgb)) {
            return Ok((id, map));
        }
        let id = match self.texture_image(t, label, slot)? {
            Some(img) => {
                let name = self.image_name(image);
                let id = self.scene.textures.len() as u32;
                let kind = if srgb { "sRGB" } else { "linear" };
                self.report.import(format!("texture '{name}': {} x {}, {kind}", img.width, img.height));
                // The decoded image now lives in the scene.
                self.images.remove(&image);
                let img = Rc::try_unwrap(img).unwrap_or_else(|rc| (*rc).clone());
                self.scene.textures.push(img.into_texture(name, srgb));
                Some(id)
            }
            None => None,
        };
        self.textures.insert((image, srgb), id);
        Ok((id, map))
    }

    /// How a slot looks up glTF texture `t`: its coordinate set (the
    /// transform's `texCoord` first), KHR_texture_transform as the matrix
    /// T x R x S of the extension, the sampler's wrap modes and filter (as
    /// Blender's importer: nearest where the filters that are given are
    /// nearest, mipmaps ignored).
    fn texture_map(
        &mut self,
        t: usize,
        tex_coord: u32,
        transform: Option<&json::extensions::texture::TextureTransform>,
        label: &str,
        slot: &str,
    ) -> Result<TextureMap, ImportError> {
        let mut map = TextureMap::default();
        let set = transform.and_then(|x| x.tex_coord).unwrap_or(tex_coord);
        map.set = match set {
            0 | 1 => set,
            n => {
                self.report.ignore(format!("{label}: {slot} uses TEXCOORD_{n}; TEXCOORD_0 is used instead"));
                0
            }
        };
        if let Some(x) = transform {
            let (o, r, s) = (x.offset.0, x.rotation.0, x.scale.0);
            if !(o.iter().chain(&s).all(|c| c.is_finite()) && r.is_finite()) {
                return Err(self.err(format!("{label}: {slot}: KHR_texture_transform has non-finite values")));
            }
            let (sin, cos) = (r.sin(), r.cos());
            map.transform = Some([cos * s[0], sin * s[1], o[0], -sin * s[0], cos * s[1], o[1]]);
            self.report.import(format!(
                "{label}: {slot}: texture transform (offset {} {}, rotation {r} rad, scale {} {})",
                o[0], o[1], s[0], s[1]
            ));
        }
        let sampler = self.root.textures.get(t).and_then(|t| t.sampler).and_then(|s| self.root.samplers.get(s.value()));
        if let Some(s) = sampler {
            use json::texture::{MagFilter, MinFilter, WrappingMode};
            let wrap = |w: &Checked<WrappingMode>| match w {
                Checked::Valid(WrappingMode::ClampToEdge) => Wrap::Clamp,
                Checked::Valid(WrappingMode::MirroredRepeat) => Wrap::Mirror,
                _ => Wrap::Repeat,
            };
            map.wrap = [wrap(&s.wrap_s), wrap(&s.wrap_t)];
            use MinFilter::{Nearest, NearestMipmapLinear, NearestMipmapNearest};
            let min =
                s.min_filter.map(|f| matches!(f, Checked::Valid(Nearest | NearestMipmapNearest | NearestMipmapLinear)));
            let mag = s.mag_filter.map(|f| matches!(f, Checked::Valid(MagFilter::Nearest)));
            map.nearest = matches!((min, mag), (Some(true), Some(true)) | (Some(true), None) | (None, Some(true)));
        }
        Ok(map)
    }

    /// The name of image `image` for reports.
    fn image_name(&self, image: usize) -> String {
        self.root
            .images
            .get(image)
            .and_then(|i| i.name.clone().or_else(|| i.uri.clone().filter(|u| !u.starts_with("data:"))))
            .unwrap_or_else(|| format!("image {image}"))
    }

    /// The decoded image of glTF texture `t`; `None` (reported) where it is
    /// in a format that cannot be decoded.
    fn texture_image(&mut self, t: usize, label: &str, slot: &str) -> Result<Option<Rc<Rgba8Image>>, ImportError> {
        let root = self.root;
        let tex =
            root.textures.get(t).ok_or_else(|| self.err(format!("{label}: {slot}: texture {t} does not exist")))?;
        let i = tex.source.value();
        if let Some(c) = self.images.get(&i) {
            return Ok(c.clone());
        }
        if let Some(&Some(id)) = self.textures.get(&(i, true)).or_else(|| self.textures.get(&(i, false))) {
            // Already moved into the scene (the texels are the same for either kind): reuse it.
            if let Some(crate::scene::Texture {
                width,
                height,
                data: crate::scene::TextureData::Rgba8 { texels, .. },
                ..
            }) = self.scene.textures.get(id as usize)
            {
                return Ok(Some(Rc::new(Rgba8Image { width: *width, height: *height, texels: texels.clone() })));
            }
        }
        let img = root.images.get(i).ok_or_else(|| self.err(format!("{label}: {slot}: image {i} does not exist")))?;
        let what = match &img.name {
            Some(n) => format!("image {i} '{n}'"),
            None => format!("image {i}"),
        };
        let (bytes, origin): (Vec<u8>, std::path::PathBuf) = match (&img.buffer_view, &img.uri) {
            (Some(v), _) => {
                let len = root.buffer_views.get(v.value()).map_or(0, |v| v.byte_length.0);
                if len == 0 {
                    return Err(self.err(format!("{what}: empty buffer view")));
                }
                let (b, _) = self.view_range(v.value(), 0, 1, len as usize, true, &what)?;
                (b[..len as usize].to_vec(), self.path.to_path_buf())
            }
            (None, Some(uri)) => {
                let origin = if uri.starts_with("data:") {
                    self.path.to_path_buf()
                } else {
                    self.folder.resolve(&percent_decode(uri))?
                };
                (read_uri(uri, self.path, &self.folder, None, &what)?, origin)
            }
            (None, None) => return Err(self.err(format!("{what}: neither bufferView nor uri"))),
        };
        if sniff(&bytes).is_none() {
            let mime = img.mime_type.as_ref().map_or("unknown type", |m| m.0.as_str());
            self.report.ignore(format!("{label}: {slot}: {what} ({mime}) is not PNG or JPEG, ignored"));
            self.images.insert(i, None);
            return Ok(None);
        }
        let decoded = Rc::new(decode_ldr(&bytes, &origin, &what, &mut self.limits)?);
        self.images.insert(i, Some(decoded.clone()));
        Ok(Some(decoded))
    }
}
