//! The import-side scene: owned, pointer-rich, easy to build and edit.
//!
//! Everything here is turned into KernelGlobals by [`crate::build`]; the kernel
//! never sees these types. Units: metres for geometry, linear Rec.709 RGB for
//! colours and radiance (W sr^-1 m^-2 up to an arbitrary scale), degrees for
//! angles. The world is y-up, right-handed (glTF's convention).

use glam::{Vec2, Vec3, Vec4};

/// A whole scene ready to be built into KernelGlobals.
#[derive(Clone, Debug, Default)]
pub struct Scene {
    pub name: String,
    pub meshes: Vec<Mesh>,
    pub materials: Vec<Material>,
    pub textures: Vec<Texture>,
    pub camera: Camera,
    pub environment: Environment,
    /// Punctual lights (besides emissive surfaces and the environment).
    pub lights: Vec<Light>,
}

/// A punctual light in glTF's KHR_lights_punctual terms. Photometric units
/// map onto the renderer's radiance units one to one: a candela is one W/sr,
/// a lux one W/m^2 (so a point light of intensity I at distance d gives
/// irradiance I / d^2 on a surface facing it).
#[derive(Clone, Debug, PartialEq)]
pub struct Light {
    pub name: String,
    pub kind: LightKind,
    /// Linear RGB colour, multiplies `intensity`.
    pub color: Vec3,
    /// Candela (lm/sr) for point and spot lights, lux (lm/m^2) for directional ones.
    pub intensity: f32,
    /// World-space position, metres (unused for directional lights).
    pub position: Vec3,
    /// World-space direction the light points to (spot and directional;
    /// normalised when built).
    pub direction: Vec3,
}

/// The kind of a [`Light`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LightKind {
    Point,
    /// Cone half-angles from the spot direction, radians: full intensity
    /// inside `inner_cone_angle`, none outside `outer_cone_angle`, glTF's
    /// falloff between (see `phitrace_shared::kernel::light::spot_falloff`).
    Spot {
        inner_cone_angle: f32,
        outer_cone_angle: f32,
    },
    Directional,
}

/// A world-space triangle mesh with one material.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub name: String,
    pub positions: Vec<Vec3>,
    /// Per-vertex shading normals; `None` means flat shading from the face normal.
    pub normals: Option<Vec<Vec3>>,
    /// Per-vertex texture coordinates, (0, 0) = the first texel of the first row.
    pub uvs: Option<Vec<Vec2>>,
    /// Per-vertex tangents (xyz, unit) and bitangent signs (w, +1 or -1),
    /// glTF's `TANGENT`; where a normal-mapped mesh has none, the build
    /// generates MikkTSpace tangents.
    pub tangents: Option<Vec<Vec4>>,
    /// Per-vertex texture coordinates of the second set (glTF `TEXCOORD_1`).
    pub uvs1: Option<Vec<Vec2>>,
    /// Per-vertex linear RGBA colours (glTF `COLOR_0`): they multiply the
    /// base colour and its alpha.
    pub colors: Option<Vec<Vec4>>,
    /// Counter-clockwise triangles (the front side is where the winding is CCW).
    pub indices: Vec<[u32; 3]>,
    /// Index into [`Scene::materials`].
    pub material: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MaterialKind {
    /// Lambertian reflection.
    #[default]
    Diffuse,
    /// GGX rough metal; `base_color` is the normal-incidence reflectance.
    Conductor,
    /// Smooth glass with index of refraction `ior`; `base_color` tints transmission.
    Dielectric,
    /// glTF's metallic-roughness model: a GGX dielectric specular layer
    /// (Fresnel of `ior`) over a diffuse base, mixed with a GGX conductor
    /// by `metallic`.
    Principled,
}

impl MaterialKind {
    /// The kind's name in reports.
    pub fn name(self) -> &'static str {
        match self {
            MaterialKind::Diffuse => "diffuse",
            MaterialKind::Conductor => "conductor",
            MaterialKind::Dielectric => "dielectric",
            MaterialKind::Principled => "principled",
        }
    }
}

#[derive(Clone, Debug)]
pub struct Material {
    pub name: String,
    pub kind: MaterialKind,
    pub base_color: Vec3,
    /// Index into [`Scene::textures`]; multiplies `base_color`.
    pub base_color_texture: Option<u32>,
    /// Perceptual roughness in [0, 1]; the GGX alpha is its square.
    pub roughness: f32,
    pub ior: f32,
    /// Emitted radiance; zero for surfaces that do not emit.
    pub emission: Vec3,
    /// Index into [`Scene::textures`]; multiplies `emission`.
    pub emission_texture: Option<u32>,
    /// Emit from both sides; otherwise only from the front (CCW) side.
    pub emission_two_sided: bool,
    /// Metalness in [0, 1] (`Principled`).
    pub metallic: f32,
    /// Index into [`Scene::textures`] (linear): G scales `roughness`, B
    /// `metallic` (`Principled`).
    pub metallic_roughness_texture: Option<u32>,
    /// Index into [`Scene::textures`] (linear): a tangent-space normal map.
    pub normal_texture: Option<u32>,
    /// Scale of the normal map's X and Y.
    pub normal_scale: f32,
    /// How much of the surface is there (glTF `alphaMode`).
    pub alpha: Alpha,
    /// Multiplies the base colour texture's alpha (glTF `baseColorFactor`'s fourth component).
    pub alpha_factor: f32,
    /// How each slot's texture is looked up.
    pub maps: TextureMaps,
    /// Absorption coefficient per metre of the inside of a closed mesh of
    /// this material (glTF KHR_materials_volume); zero for none.
    pub absorption: Vec3,
    /// `Principled`: the specular layer's strength (F0 = F0(ior) x it) and
    /// tint (glTF KHR_materials_specular's factors).
    pub specular: f32,
    pub specular_tint: Vec3,
    /// `Principled`: a clear coat of this weight (0: none) and perceptual
    /// roughness (glTF KHR_materials_clearcoat's factors).
    pub coat: f32,
    pub coat_roughness: f32,
    /// Indices into [`Scene::textures`] multiplying the factors above
    /// (`Principled`; glTF's clearcoatTexture R, clearcoatRoughnessTexture
    /// G, specularTexture A, specularColorTexture RGB in sRGB).
    pub coat_texture: Option<u32>,
    pub coat_roughness_texture: Option<u32>,
    pub specular_texture: Option<u32>,
    pub specular_tint_texture: Option<u32>,
    /// `Principled`: a sheen of this colour (black: none; Cycles' Sheen
    /// Weight x Sheen Tint) and roughness (glTF KHR_materials_sheen's
    /// factors), and the textures multiplying them (sheenColorTexture RGB
    /// in sRGB, sheenRoughnessTexture A).
    pub sheen_color: Vec3,
    pub sheen_roughness: f32,
    pub sheen_color_texture: Option<u32>,
    pub sheen_roughness_texture: Option<u32>,
    /// `Principled`: the share of glass (glTF KHR_materials_transmission's
    /// factor, Cycles' Transmission Weight; 0: none), and the texture whose
    /// R multiplies it. The glass takes `transmission x (1 - metallic)` of
    /// the surface, of its IOR and roughness, tinting each passage by the
    /// square root of the base colour.
    pub transmission: f32,
    pub transmission_texture: Option<u32>,
    /// `Principled`: the clear coat's own tangent-space normal map (glTF
    /// clearcoatNormalTexture, linear; none: the coat takes the surface's
    /// normal) and its scale.
    pub coat_normal_texture: Option<u32>,
    pub coat_normal_scale: f32,
    /// `Dielectric`: rough glass of `roughness` (glTF transmission with a
    /// roughness above 0); otherwise the glass is smooth.
    pub rough_transmission: bool,
}

/// How much of a surface is there: its coverage is the alpha factor x the
/// base colour texture's alpha x the vertex colour's alpha.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Alpha {
    /// All of it, whatever the coverage.
    #[default]
    Opaque,
    /// All of it where the coverage is at least `cutoff`, none elsewhere.
    Mask { cutoff: f32 },
    /// The coverage (stochastic transparency for paths, attenuation for shadow rays).
    Blend,
}

/// The texture lookup of each material slot.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TextureMaps {
    pub base_color: TextureMap,
    pub metallic_roughness: TextureMap,
    pub normal: TextureMap,
    pub emission: TextureMap,
    pub coat: TextureMap,
    pub coat_roughness: TextureMap,
    pub specular: TextureMap,
    pub specular_tint: TextureMap,
    pub sheen_color: TextureMap,
    pub sheen_roughness: TextureMap,
    pub transmission: TextureMap,
    pub coat_normal: TextureMap,
}

/// How a slot's texture is looked up: which texture coordinates, through
/// which transform, wrapped and filtered how (glTF's texture info, its
/// KHR_texture_transform and the texture's sampler).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TextureMap {
    /// Texture coordinate set: 0 (`Mesh::uvs`) or 1 (`Mesh::uvs1`).
    pub set: u32,
    /// (u, v) becomes (t0 u + t1 v + t2, t3 u + t4 v + t5); `None` is the identity.
    pub transform: Option<[f32; 6]>,
    /// Wrap modes of u and v.
    pub wrap: [Wrap; 2],
    /// The nearest texel instead of bilinear filtering.
    pub nearest: bool,
}

/// How texture coordinates outside [0, 1] are mapped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Wrap {
    #[default]
    Repeat,
    /// To the edge texels.
    Clamp,
    /// Repeated, every other period mirrored.
    Mirror,
}

impl Material {
    /// Whether a normal map bends this material's normals (the surface's or its coat's).
    pub fn has_normal_map(&self) -> bool {
        self.normal_texture.is_some() || self.coat_normal_texture.is_some()
    }
}

impl Default for Material {
    fn default() -> Self {
        Material {
            name: String::new(),
            kind: MaterialKind::Diffuse,
            base_color: Vec3::splat(0.8),
            base_color_texture: None,
            roughness: 0.5,
            ior: 1.5,
            emission: Vec3::ZERO,
            emission_texture: None,
            emission_two_sided: false,
            metallic: 0.0,
            metallic_roughness_texture: None,
            normal_texture: None,
            normal_scale: 1.0,
            alpha: Alpha::Opaque,
            alpha_factor: 1.0,
            maps: TextureMaps::default(),
            absorption: Vec3::ZERO,
            specular: 1.0,
            specular_tint: Vec3::ONE,
            coat: 0.0,
            coat_roughness: 0.03,
            coat_texture: None,
            coat_roughness_texture: None,
            specular_texture: None,
            specular_tint_texture: None,
            sheen_color: Vec3::ZERO,
            sheen_roughness: 0.0,
            sheen_color_texture: None,
            sheen_roughness_texture: None,
            transmission: 0.0,
            transmission_texture: None,
            coat_normal_texture: None,
            coat_normal_scale: 1.0,
            rough_transmission: false,
        }
    }
}

#[derive(Clone, Debug)]
pub struct Texture {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub data: TextureData,
}

/// Texels in rows from the top row down (row 0 is v = 0 in texture space).
#[derive(Clone, Debug)]
pub enum TextureData {
    /// 8-bit RGBA; `srgb` says whether the colour channels are sRGB-encoded.
    Rgba8 { texels: Vec<[u8; 4]>, srgb: bool },
    /// Linear float RGBA (HDR images).
    RgbaF32(Vec<[f32; 4]>),
}

/// A thin-lens perspective camera.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub position: Vec3,
    pub look_at: Vec3,
    pub up: Vec3,
    /// Vertical field of view, degrees.
    pub vfov_deg: f32,
    /// Lens radius in scene units; 0 is a pinhole.
    pub aperture_radius: f32,
    /// Distance to the plane in focus; ignored for a pinhole.
    pub focus_distance: f32,
}

impl Camera {
    /// A pinhole camera at `position` looking at `look_at`, +y up (the
    /// focus distance, unused by a pinhole, is the distance to `look_at`).
    pub fn pinhole(position: Vec3, look_at: Vec3, vfov_deg: f32) -> Camera {
        Camera {
            position,
            look_at,
            up: Vec3::Y,
            vfov_deg,
            aperture_radius: 0.0,
            focus_distance: position.distance(look_at),
        }
    }
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            position: Vec3::new(0.0, 0.0, 5.0),
            look_at: Vec3::ZERO,
            up: Vec3::Y,
            vfov_deg: 40.0,
            aperture_radius: 0.0,
            focus_distance: 5.0,
        }
    }
}

/// What a ray that leaves the scene sees.
#[derive(Clone, Debug)]
pub enum Environment {
    /// Constant radiance from every direction.
    Color(Vec3),
    /// An equirectangular map in Blender's orientation: for a unit direction
    /// (x, y, z), u = 0.5 + atan2(z, x) / 2pi and v = 1 - acos(y) / pi, with
    /// u = 0 the left column and v = 1 the top row (row 0 of the texels, which
    /// looks straight up). Scaled by `strength`, rotated about +y.
    Map { texture: u32, strength: f32, rotation_deg: f32 },
}

impl Default for Environment {
    fn default() -> Self {
        Environment::Color(Vec3::ZERO)
    }
}

/// `n` as a unit vector, or zero: `n` itself when it already has unit
/// length within f32 rounding (|n|^2 within 1e-5 of 1), else
/// `n.normalize_or_zero()`. Unlike `normalize`, this is idempotent, so a
/// normal normalised here, written out and read back is normalised again to
/// the same bits (importers and the build both use it).
pub fn unit_normal(n: Vec3) -> Vec3 {
    if (n.length_squared() - 1.0).abs() <= 1e-5 {
        n
    } else {
        n.normalize_or_zero()
    }
}

impl Scene {
    pub fn triangle_count(&self) -> usize {
        self.meshes.iter().map(|m| m.indices.len()).sum()
    }
}
