//! glTF materials: pbrMetallicRoughness and its textures, the normal map,
//! emission, glass (KHR_materials_transmission, KHR_materials_ior), and the
//! images behind the textures (decoded once, sRGB for colour slots, linear
//! for data slots). What renders and how is in docs/materials.md.

use super::*;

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
        if f[3] < 1.0 || !matches!(mat.alpha_mode, Checked::Valid(json::material::AlphaMode::Opaque)) {
            self.report.ignore(format!("{label}: alpha (mode and factor) ignored, imported opaque"));
        }
        if let Some(t) = &pbr.base_color_texture {
            out.base_color_texture = self.texture(t.index.value(), t.tex_coord, &label, "baseColorTexture", true)?;
        }
        let metallic = pbr.metallic_factor.0.clamp(0.0, 1.0);
        out.roughness = pbr.roughness_factor.0.clamp(0.0, 1.0);
        out.metallic = metallic;
        if let Some(t) = &pbr.metallic_roughness_texture {
            out.metallic_roughness_texture =
                self.texture(t.index.value(), t.tex_coord, &label, "metallicRoughnessTexture", false)?;
        }
        let ext = mat.extensions.as_ref();
        let transmission = ext.and_then(|e| e.transmission.as_ref()).map_or(0.0, |t| t.transmission_factor.0);
        if ext.and_then(|e| e.transmission.as_ref()).is_some_and(|t| t.transmission_texture.is_some()) {
            self.report.ignore(format!("{label}: transmissionTexture ignored (the factor decides)"));
        }
        let ior = ext.and_then(|e| e.ior.as_ref()).map(|i| i.ior.0);
        out.ior = match ior {
            Some(i) if i >= 1.0 && i.is_finite() => i,
            Some(i) => {
                self.report.ignore(format!("{label}: ior {i} is not >= 1; 1.5 used"));
                1.5
            }
            None => 1.5,
        };
        // Any metalness, constant or per texel, is the principled surface;
        // none is the diffuse surface (still without its specular layer).
        // `phitrace export` marks the kinds glTF has no word for (the
        // built-in scenes' plain Lambertian and plain GGX metal), so that
        // they read back as they were.
        let exported = mat.extras.as_ref().and_then(|e| {
            let v = serde_json::from_str::<serde_json::Value>(e.get()).ok()?;
            Some(v.get(EXPORTED_KIND)?.as_str()?.to_string())
        });
        let plain = out.metallic_roughness_texture.is_none();
        out.kind = match exported.as_deref() {
            _ if transmission > 0.5 && metallic < 0.5 => MaterialKind::Dielectric,
            Some("conductor") if plain && metallic == 1.0 => MaterialKind::Conductor,
            Some("diffuse") if plain && metallic == 0.0 => MaterialKind::Diffuse,
            _ => MaterialKind::Principled,
        };
        let strength = ext.and_then(|e| e.emissive_strength.as_ref()).map_or(1.0, |s| s.emissive_strength.0);
        out.emission = Vec3::from_array(mat.emissive_factor.0) * strength;
        if let Some(t) = &mat.emissive_texture {
            out.emission_texture = self.texture(t.index.value(), t.tex_coord, &label, "emissiveTexture", true)?;
        }
        out.emission_two_sided = mat.double_sided;
        if let Some(n) = &mat.normal_texture {
            out.normal_texture = self.texture(n.index.value(), n.tex_coord, &label, "normalTexture", false)?;
            out.normal_scale = if n.scale.is_finite() { n.scale } else { 1.0 };
        }
        if mat.occlusion_texture.is_some() {
            // As Cycles: ambient occlusion is what the path tracer computes.
            self.report.import(format!("{label}: occlusionTexture not used (the renderer traces occlusion)"));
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
        self.report.import(format!("{label}: {what}"));
        let id = self.scene.materials.len() as u32;
        self.scene.materials.push(out);
        self.materials.insert(index, id);
        Ok(id)
    }

    /// The scene texture of glTF texture `t` for a material slot: colour
    /// data (`srgb`: base colour, emission) or linear data (metallic-roughness,
    /// normal maps: the image's bytes as they are). Each image is decoded once
    /// and imported once per kind.
    fn texture(
        &mut self,
        t: usize,
        tex_coord: u32,
        label: &str,
        slot: &str,
        srgb: bool,
    ) -> Result<Option<u32>, ImportError> {
        if tex_coord != 0 {
            self.report.ignore(format!("{label}: {slot} uses TEXCOORD_{tex_coord}; TEXCOORD_0 is used instead"));
        }
        let Some(image) = self.root.textures.get(t).map(|t| t.source.value()) else {
            return Err(self.err(format!("{label}: {slot}: texture {t} does not exist")));
        };
        if let Some(&id) = self.textures.get(&(image, srgb)) {
            return Ok(id);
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
        Ok(id)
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
