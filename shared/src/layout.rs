//! KernelGlobals: every array the kernel reads, as plain `#[repr(C)]` data.
//!
//! The section list below is the single source of truth (like Cycles'
//! `kernel/data_arrays.h`): the `sections!` macro turns it into the
//! [`SectionId`] enum, the borrowed [`KernelGlobals`] view the kernel reads,
//! and the owned [`KernelData`] the host builds. Every element type is `Pod`,
//! has no pointers (only `u32`/`u64` indices into other sections), and its
//! size is asserted at compile time, so both sides of the offload boundary
//! agree on the bytes.
//!
//! Conventions shared by all sections:
//! - every per-triangle array is in BVH primitive order: the CWBVH leaf
//!   primitive id is the triangle index (`prim_order` maps it back to the
//!   triangle's index in the imported scene);
//! - `NONE` (`u32::MAX`) marks an absent optional index;
//! - vectors are `[f32; 4]` with an unused `w` where alignment matters, as in
//!   Cycles' `float4`.

use bytemuck::{Pod, Zeroable};
pub use obvhs::cwbvh::node::CwBvhNode;

/// An absent optional index (texture, light).
pub const NONE: u32 = u32::MAX;

/// Thin-lens perspective camera and the image it covers.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct KCamera {
    pub position: [f32; 4],
    /// Unit vectors of the camera frame: `forward` looks into the scene,
    /// `right` is +x on the image, `up` is +y (the top row).
    pub forward: [f32; 4],
    pub right: [f32; 4],
    pub up: [f32; 4],
    /// tan(vertical field of view / 2).
    pub tan_half_fov_y: f32,
    /// Lens radius in scene units, 0 for a pinhole.
    pub lens_radius: f32,
    /// Distance from the lens to the plane in focus.
    pub focus_distance: f32,
    /// Image size in pixels (the full frame, not a tile).
    pub width: u32,
    pub height: u32,
    pub pad: [u32; 3],
}

/// Integrator settings.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct KIntegrator {
    /// Scattering events after the camera ray; 0 shows only what is seen directly.
    pub max_bounces: u32,
    /// First bounce at which Russian roulette may end a path.
    pub rr_start_bounce: u32,
    /// Seed of the per-pixel Cranley-Patterson rotation.
    pub seed: u32,
    /// Number of Sobol dimensions in `sobol_directions` (32 words each).
    pub sobol_dimensions: u32,
    /// Sum of the emitted power of all lights (selection normaliser), informative.
    pub total_light_power: f32,
    /// Leading points of every dimension tabulated in `sobol_points` (a
    /// power of two, or 0); later points are computed from the directions.
    pub sobol_points: u32,
    /// 1: rays test every triangle block instead of walking the BVH (a
    /// scene so small that the tree saves nothing, as the host's
    /// `build::traversal::scan_pays` decides); 0: the walk.
    pub scan_triangles: u32,
    /// 1: the triangle test's cross and dot products are fused
    /// multiply-adds (`kernel::bvh`, fastest where the CPU has the
    /// instruction); 0: separate multiplications and additions. Every CPU
    /// gives the same bits for either.
    pub fused_triangle_test: u32,
    /// Where a sample's random numbers come from: one of [`sampler_kind`].
    pub sampler: u32,
    /// Adaptive sampling: a pixel stops once its noise estimate is below
    /// this (relative to the square root of its brightness, as Cycles
    /// measures it); 0: every pixel takes every sample.
    pub adaptive_threshold: f32,
    /// Adaptive sampling: the samples every pixel takes before its first
    /// check, and between checks half as many (at least 1).
    pub adaptive_min_samples: u32,
    /// Surfaces of alpha-masked or blended materials a path or shadow ray
    /// may pass before it ends (the path) or counts as blocked (the shadow
    /// ray), as Cycles' "transparent" bounces.
    pub max_transparent_bounces: u32,
    /// 1: some material has `ALPHA_MASK` or `ALPHA_BLEND` (shadow rays
    /// that hit something look again for what lets light through); 0: none.
    pub alpha_surfaces: u32,
    /// The samples every pixel takes (the render's count; 0: not known).
    /// The default sampler places the subpixel positions of a count with
    /// a near-square factorization on a multi-jittered pattern made for
    /// it (`kernel::dims`, `crate::cmj`); adaptive renders ignore it.
    pub pixel_samples: u32,
    pub _pad: [u32; 2],
}

/// The samplers (`KIntegrator::sampler`).
pub mod sampler_kind {
    /// The paper's: Sobol points shared by all pixels, each pixel's shifted
    /// by a Cranley-Patterson rotation (`crate::sobol`).
    pub const SOBOL_CP: u32 = 0;
    /// Owen-scrambled Sobol with per-pixel seeds, dimensions in padded sets
    /// of four (`crate::owen`): the default.
    pub const SOBOL_OWEN: u32 = 1;
}

/// Triangle geometry for intersection: first vertex and two edges.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct KTriangle {
    pub v0: [f32; 4],
    pub e1: [f32; 4],
    pub e2: [f32; 4],
}

impl KTriangle {
    /// The unnormalised geometric normal e1 x e2, as the arena stores it
    /// for the triangle test (each component one rounded product
    /// difference, computed the same way on every machine).
    pub fn normal(&self) -> [f32; 3] {
        let (a, b) = (self.e1, self.e2);
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    }
}

/// Intersection geometry of eight consecutive triangles (BVH order): lane
/// `i` of block `b` is triangle `8 b + i`, one array of eight per
/// coordinate (`v0[0]` holds the x of the eight first vertices), so that
/// the kernel tests the triangles of a leaf with one vector per quantity.
/// Lanes past the last triangle are zero and never referenced.
#[repr(C, align(32))]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct KTriangleBlock {
    pub v0: [[f32; BLOCK_LANES]; 3],
    pub e1: [[f32; BLOCK_LANES]; 3],
    pub e2: [[f32; BLOCK_LANES]; 3],
    /// [`KTriangle::normal`] of each lane: the triangle test's plane.
    pub n: [[f32; BLOCK_LANES]; 3],
}

/// Triangles per [`KTriangleBlock`] (one AVX2 vector of `f32`).
pub const BLOCK_LANES: usize = 8;

impl KTriangleBlock {
    /// The triangle in `lane`.
    #[inline(always)]
    pub fn lane(&self, lane: usize) -> KTriangle {
        let get = |c: &[[f32; BLOCK_LANES]; 3]| [c[0][lane], c[1][lane], c[2][lane], 0.0];
        KTriangle { v0: get(&self.v0), e1: get(&self.e1), e2: get(&self.e2) }
    }

    /// The stored normal of the triangle in `lane`.
    #[inline(always)]
    pub fn normal(&self, lane: usize) -> [f32; 3] {
        [self.n[0][lane], self.n[1][lane], self.n[2][lane]]
    }

    /// Put `t` in `lane`, with its normal.
    pub fn set_lane(&mut self, lane: usize, t: &KTriangle) {
        let n = t.normal();
        for (axis, &n) in n.iter().enumerate() {
            self.v0[axis][lane] = t.v0[axis];
            self.e1[axis][lane] = t.e1[axis];
            self.e2[axis][lane] = t.e2[axis];
            self.n[axis][lane] = n;
        }
    }

    /// `tris` packed into blocks, the last one padded with zero lanes.
    pub fn pack(tris: &[KTriangle]) -> Vec<KTriangleBlock> {
        let mut blocks = vec![KTriangleBlock::default(); tris.len().div_ceil(BLOCK_LANES)];
        for (i, t) in tris.iter().enumerate() {
            blocks[i / BLOCK_LANES].set_lane(i % BLOCK_LANES, t);
        }
        blocks
    }
}

/// Triangle shading data: vertex indices (into `normals` and `uvs`) and material.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct KTriVerts {
    pub v: [u32; 3],
    pub material: u32,
}

/// Material kinds (`KMaterial::kind`).
pub mod material_kind {
    pub const DIFFUSE: u32 = 0;
    pub const CONDUCTOR: u32 = 1;
    pub const DIELECTRIC: u32 = 2;
    /// glTF's metallic-roughness model as Cycles' Principled BSDF renders
    /// it: a GGX dielectric specular layer over a diffuse base, mixed with
    /// a GGX conductor by `metallic` (`crate::bsdf::Bsdf::Principled`).
    pub const PRINCIPLED: u32 = 3;
    pub const COUNT: u32 = 4;
}

/// Material flags (`KMaterial::flags`).
pub mod material_flags {
    /// Emission leaves both sides of the surface, not only the front.
    pub const EMISSION_TWO_SIDED: u32 = 1;
    /// glTF `MASK`: the surface is there where its coverage (base colour
    /// alpha x texture alpha x vertex colour alpha) is at least
    /// `alpha_cutoff`, and not at all elsewhere.
    pub const ALPHA_MASK: u32 = 2;
    /// glTF `BLEND`: the surface is there with probability its coverage
    /// (stochastic transparency); shadow rays are attenuated by 1 - coverage.
    pub const ALPHA_BLEND: u32 = 4;
    /// `DIELECTRIC`: rough glass, a GGX interface of `alpha`
    /// (`crate::bsdf::Bsdf::RoughDielectric`); without it, smooth glass.
    pub const ROUGH: u32 = 8;
    /// Every flag a material may carry.
    pub const ALL: u32 = EMISSION_TWO_SIDED | ALPHA_MASK | ALPHA_BLEND | ROUGH;
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct KMaterial {
    /// Linear RGB base colour (albedo, conductor F0, or glass tint); `w`
    /// is the alpha factor (`ALPHA_MASK`, `ALPHA_BLEND`).
    pub base_color: [f32; 4],
    /// Emitted radiance, linear RGB.
    pub emission: [f32; 4],
    pub kind: u32,
    /// Index into `textures` or `NONE`.
    pub base_color_texture: u32,
    /// Index into `textures` or `NONE`.
    pub emission_texture: u32,
    pub flags: u32,
    /// GGX alpha (perceptual roughness squared).
    pub alpha: f32,
    /// Index of refraction (inside / outside).
    pub ior: f32,
    /// Metalness in [0, 1] (`PRINCIPLED` only).
    pub metallic: f32,
    /// Index into `textures` (linear) or `NONE`: its G channel multiplies
    /// the perceptual roughness, its B channel `metallic` (`PRINCIPLED`).
    pub metallic_roughness_texture: u32,
    /// Index into `textures` (linear) or `NONE`: a tangent-space normal map
    /// (any kind); the meshes using it have `tangents`.
    pub normal_texture: u32,
    /// The normal map's scale of its X and Y (glTF `normalTexture.scale`).
    pub normal_scale: f32,
    /// `ALPHA_MASK`: the least coverage at which the surface is there.
    pub alpha_cutoff: f32,
    /// Absorption coefficient (per unit distance, per channel) of the
    /// inside of a closed mesh: a path segment that reaches the back of
    /// this material's surface is attenuated by exp(-absorption x length)
    /// (glTF KHR_materials_volume as Blender maps it). Zero: none.
    pub absorption: [f32; 3],
    /// `PRINCIPLED`: the specular layer's strength (glTF `specularFactor`:
    /// F0 is F0(ior) times it, 1 by default) and tint (`specularColorFactor`).
    pub specular: f32,
    pub specular_tint: [f32; 3],
    /// `PRINCIPLED`: the clear coat's weight (0: none) and GGX alpha.
    pub coat: f32,
    pub coat_alpha: f32,
    /// Indices into `textures` (linear, except the sRGB tint) or `NONE`
    /// (`PRINCIPLED`): the coat's weight (R) and roughness (G), the
    /// specular strength (A) and tint (RGB), multiplying the factors above.
    pub coat_texture: u32,
    pub coat_roughness_texture: u32,
    pub specular_texture: u32,
    pub specular_tint_texture: u32,
    /// `PRINCIPLED`: the sheen's colour (Cycles' Sheen Weight x Sheen
    /// Tint, linear; black: none) and roughness (glTF
    /// KHR_materials_sheen's factors), and their textures' indices or
    /// `NONE`: the colour's RGB (sRGB) and the roughness's A (linear),
    /// multiplying the factors.
    pub sheen_color: [f32; 3],
    pub sheen_roughness: f32,
    pub sheen_color_texture: u32,
    pub sheen_roughness_texture: u32,
    /// `PRINCIPLED`: the share of glass in [0, 1] (glTF
    /// KHR_materials_transmission, Cycles' Transmission Weight; 0: none)
    /// and its texture's index or `NONE` (R, linear, multiplying it).
    pub transmission: f32,
    pub transmission_texture: u32,
    /// `PRINCIPLED`: the clear coat's own tangent-space normal map (an
    /// index into `textures`, linear, or `NONE`: the coat takes the
    /// surface's normal; the meshes using it have `tangents`) and the
    /// scale of its X and Y.
    pub coat_normal_texture: u32,
    pub coat_normal_scale: f32,
    pub _pad: [u32; 2],
}

/// Texture formats (`KTexture::format`).
pub mod texture_format {
    /// 8-bit RGBA in `byte_texels`, colour channels sRGB-encoded.
    pub const RGBA8_SRGB: u32 = 0;
    /// 8-bit RGBA in `byte_texels`, linear.
    pub const RGBA8_LINEAR: u32 = 1;
    /// f32 RGBA in `float_texels`, linear.
    pub const RGBA32F: u32 = 2;
    pub const COUNT: u32 = 3;
}

/// How a texture is looked up (`KTexture::sampling`): the wrap mode of u
/// (bits 0-1) and of v (bits 2-3), the filter, the texture coordinate set
/// and whether `KTexture::transform` applies.
pub mod texture_sampling {
    /// Coordinates repeat (glTF `REPEAT`).
    pub const REPEAT: u32 = 0;
    /// Coordinates clamp to the edge texels (glTF `CLAMP_TO_EDGE`).
    pub const CLAMP: u32 = 1;
    /// Coordinates repeat mirrored every other period (glTF `MIRRORED_REPEAT`).
    pub const MIRROR: u32 = 2;
    /// The wrap mode of u is `sampling & WRAP_MASK`, of v `(sampling >> WRAP_V_SHIFT) & WRAP_MASK`.
    pub const WRAP_MASK: u32 = 3;
    pub const WRAP_V_SHIFT: u32 = 2;
    /// The nearest texel instead of bilinear filtering.
    pub const NEAREST: u32 = 1 << 4;
    /// Texture coordinate set 1 (`uvs1`) instead of set 0 (`uvs`).
    pub const UV_SET_1: u32 = 1 << 5;
    /// The coordinates go through `transform` first.
    pub const TRANSFORM: u32 = 1 << 6;
    /// Every bit that may be set (wrap modes above `MIRROR` are refused apart).
    pub const ALL: u32 = WRAP_MASK | (WRAP_MASK << WRAP_V_SHIFT) | NEAREST | UV_SET_1 | TRANSFORM;
}

/// One texture: a `width x height` block of texels starting at `offset` in
/// `byte_texels` or `float_texels` (rows from the top, v = 0 is row 0), and
/// how it is looked up. Several entries may share texels (one image used
/// with different coordinate sets or transforms).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct KTexture {
    pub offset: u64,
    pub width: u32,
    pub height: u32,
    pub format: u32,
    /// Bits of [`texture_sampling`].
    pub sampling: u32,
    /// With `TRANSFORM`: the coordinates (u, v) become
    /// (t0 u + t1 v + t2, t3 u + t4 v + t5) (glTF KHR_texture_transform).
    pub transform: [f32; 6],
}

/// Light kinds (`KLight::kind`).
pub mod light_kind {
    /// An emissive triangle, `index` into `triangles`.
    pub const TRIANGLE: u32 = 0;
    /// The environment (the `environment` section).
    pub const ENVIRONMENT: u32 = 1;
    /// A point light at `position` radiating `intensity` (W/sr) uniformly.
    pub const POINT: u32 = 2;
    /// A spot light: a point light whose intensity falls off from `cos_inner`
    /// to `cos_outer` about `direction`.
    pub const SPOT: u32 = 3;
    /// A directional light: irradiance `intensity` (W/m^2) on a surface
    /// facing it, arriving along `direction`.
    pub const DIRECTIONAL: u32 = 4;
    pub const COUNT: u32 = 5;

    /// Point, spot and directional lights: a delta in position or direction,
    /// sampled by next-event estimation only (no ray ever hits one).
    #[inline]
    pub const fn is_punctual(kind: u32) -> bool {
        matches!(kind, POINT | SPOT | DIRECTIONAL)
    }
}

/// One light for next-event estimation; lights are picked by `light_cdf`.
///
/// Punctual lights follow glTF's KHR_lights_punctual with one candela taken
/// as one W/sr and one lux as one W/m^2 of the renderer's radiance units: a
/// point light of intensity I lights a surface at distance d facing it with
/// irradiance I / d^2, a directional light of intensity E with irradiance E.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct KLight {
    pub kind: u32,
    /// `TRIANGLE`: triangle index (BVH order); every other kind: 0.
    pub index: u32,
    /// Probability of picking this light (the width of its `light_cdf` bin).
    pub pmf: f32,
    /// `SPOT`: cosine of the outer cone angle (no light outside it).
    pub cos_outer: f32,
    /// `POINT`, `SPOT`: world-space position.
    pub position: [f32; 3],
    /// `SPOT`: cosine of the inner cone angle (full intensity inside it);
    /// `cos_inner >= cos_outer`.
    pub cos_inner: f32,
    /// `SPOT`, `DIRECTIONAL`: unit world-space direction the light travels in.
    pub direction: [f32; 3],
    pub pad0: u32,
    /// Punctual lights: linear RGB colour times intensity, W/sr for `POINT`
    /// and `SPOT`, W/m^2 for `DIRECTIONAL`.
    pub intensity: [f32; 3],
    pub pad1: u32,
}

/// The world seen by rays leaving the scene.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct KEnvironment {
    /// Constant radiance when `texture` is `NONE`, else the map's multiplier.
    pub color: [f32; 4],
    /// Equirectangular map, index into `textures`, or `NONE`.
    pub texture: u32,
    /// Index into `lights`, or `NONE` when the environment is black.
    pub light: u32,
    /// Rotation about +y applied to the map: cos and sin of the angle.
    pub rotation_cos: f32,
    pub rotation_sin: f32,
    /// Size of the importance table (`env_marginal_cdf` has `height + 1`
    /// entries, `env_conditional_cdf` `height * (width + 1)`): the map's
    /// size times 1, 2 or 4 (cells of a quarter, a half or a whole texel);
    /// 0 when constant.
    pub table_width: u32,
    pub table_height: u32,
    pub pad: [u32; 2],
}

const _: () = {
    assert!(core::mem::size_of::<KCamera>() == 96);
    assert!(core::mem::size_of::<KIntegrator>() == 64);
    assert!(core::mem::size_of::<KTriangle>() == 48);
    assert!(core::mem::size_of::<KTriangleBlock>() == 384);
    assert!(core::mem::size_of::<KTriVerts>() == 16);
    assert!(core::mem::size_of::<KMaterial>() == 176);
    assert!(core::mem::size_of::<KTexture>() == 48);
    assert!(core::mem::size_of::<KLight>() == 64);
    assert!(core::mem::size_of::<KEnvironment>() == 48);
    assert!(core::mem::size_of::<CwBvhNode>() == 80);
};

/// Declares the sections once and derives everything that lists them.
macro_rules! sections {
    ($( $(#[$doc:meta])* $id:ident = $num:literal, $field:ident: $ty:ty; )*) => {
        /// The sections of an arena, in the order they are stored.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum SectionId { $( $(#[$doc])* $id = $num, )* }

        impl SectionId {
            pub const ALL: &'static [SectionId] = &[$(SectionId::$id),*];
            pub const COUNT: usize = Self::ALL.len();

            /// The section's field name in KernelGlobals, e.g. `"camera"`.
            pub fn name(self) -> &'static str {
                match self { $(SectionId::$id => stringify!($field),)* }
            }

            /// Size in bytes of one element.
            pub fn element_size(self) -> usize {
                match self { $(SectionId::$id => core::mem::size_of::<$ty>(),)* }
            }

            /// Required alignment in bytes of the section's start.
            pub fn align(self) -> usize {
                match self { $(SectionId::$id => core::mem::align_of::<$ty>(),)* }
            }

            pub fn from_u32(v: u32) -> Option<SectionId> {
                match v { $($num => Some(SectionId::$id),)* _ => None }
            }

            /// Parse a section name as printed by [`SectionId::name`].
            pub fn from_name(name: &str) -> Option<SectionId> {
                Self::ALL.iter().copied().find(|s| s.name() == name)
            }
        }

        impl core::fmt::Display for SectionId {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.name())
            }
        }

        /// The kernel's read-only view of a scene: borrowed slices, usually
        /// straight out of an arena (see [`crate::arena::decode`]).
        #[derive(Clone, Copy, Debug)]
        pub struct KernelGlobals<'a> { $( $(#[$doc])* pub $field: &'a [$ty], )* }

        /// The owned form of [`KernelGlobals`], built by the host.
        #[derive(Clone, Debug, Default)]
        pub struct KernelData { $( $(#[$doc])* pub $field: Vec<$ty>, )* }

        impl KernelData {
            pub fn view(&self) -> KernelGlobals<'_> {
                KernelGlobals { $( $field: &self.$field, )* }
            }
        }

        impl<'a> KernelGlobals<'a> {
            /// The raw bytes and element count of one section.
            pub fn section_bytes(&self, id: SectionId) -> (&'a [u8], usize) {
                match id { $(SectionId::$id => (bytemuck::cast_slice(self.$field), self.$field.len()),)* }
            }

            /// Build a view from one byte slice per section (in [`SectionId::ALL`]
            /// order). Fails with the section whose bytes are misaligned or
            /// not a whole number of elements.
            pub(crate) fn from_section_bytes(parts: &[&'a [u8]; SectionId::COUNT]) -> Result<Self, SectionId> {
                let mut i = 0usize;
                $(
                    let $field: &'a [$ty] = bytemuck::try_cast_slice(parts[i]).map_err(|_| SectionId::$id)?;
                    i += 1;
                )*
                let _ = i;
                Ok(KernelGlobals { $($field,)* })
            }
        }
    };
}

sections! {
    /// Exactly one camera.
    Camera = 0, camera: KCamera;
    /// Exactly one set of integrator settings.
    Integrator = 1, integrator: KIntegrator;
    /// obvhs compressed wide BVH (CWBVH) nodes, root first.
    BvhNodes = 2, bvh_nodes: CwBvhNode;
    /// For each triangle slot (BVH order), the triangle's index in the imported scene.
    PrimOrder = 3, prim_order: u32;
    /// Intersection geometry, eight triangles per block.
    TriangleBlocks = 4, triangle_blocks: KTriangleBlock;
    /// Shading indices and material per triangle.
    TriVerts = 5, tri_verts: KTriVerts;
    /// Per-vertex unit shading normals.
    Normals = 6, normals: [f32; 3];
    /// Per-vertex texture coordinates.
    Uvs = 7, uvs: [f32; 2];
    Materials = 8, materials: KMaterial;
    Textures = 9, textures: KTexture;
    /// RGBA8 texels of all byte textures.
    ByteTexels = 10, byte_texels: [u8; 4];
    /// RGBA f32 texels of all float textures.
    FloatTexels = 11, float_texels: [f32; 4];
    Lights = 12, lights: KLight;
    /// Light selection CDF: `lights.len() + 1` entries from 0 to 1 (empty without lights).
    LightCdf = 13, light_cdf: f32;
    /// For each triangle, its index in `lights` or `NONE` (empty without emissive triangles).
    TriLights = 14, tri_lights: u32;
    /// Exactly one environment.
    Environment = 15, environment: KEnvironment;
    /// Row CDF of the environment importance table.
    EnvMarginalCdf = 16, env_marginal_cdf: f32;
    /// Per-row column CDFs of the environment importance table.
    EnvConditionalCdf = 17, env_conditional_cdf: f32;
    /// Sobol direction numbers, 32 per dimension.
    SobolDirections = 18, sobol_directions: u32;
    /// The first `sobol_points` Sobol points of every dimension, point-major
    /// (a cache of what the directions give, checked on decode).
    SobolPoints = 19, sobol_points: u32;
    /// Per-vertex tangents (xyz) and bitangent signs (w), as glTF's
    /// `TANGENT`: as many as `normals` where a material has a normal map,
    /// else empty.
    Tangents = 20, tangents: [f32; 4];
    /// Per-vertex linear RGBA colours (glTF `COLOR_0`), multiplying the
    /// base colour and its alpha: as many as `normals` where a mesh has
    /// them (white for the others), else empty.
    Colors = 21, colors: [f32; 4];
    /// Per-vertex texture coordinates of set 1 (glTF `TEXCOORD_1`): as many
    /// as `normals` where a texture uses `UV_SET_1`, else empty.
    Uvs1 = 22, uvs1: [f32; 2];
}

impl KernelGlobals<'_> {
    /// The number of triangles (slots in BVH order).
    #[inline]
    pub fn triangle_count(&self) -> usize {
        self.tri_verts.len()
    }

    /// The intersection geometry of triangle `prim` (BVH order).
    #[inline(always)]
    pub fn triangle(&self, prim: usize) -> KTriangle {
        self.triangle_blocks[prim / BLOCK_LANES].lane(prim % BLOCK_LANES)
    }
}

/// A hash of the layout (section list, element sizes and alignments), stored
/// in the arena header so that two builds that disagree on the bytes refuse
/// each other's arenas.
pub fn layout_hash() -> u32 {
    let mut h = crc32fast::Hasher::new();
    for &s in SectionId::ALL {
        h.update(s.name().as_bytes());
        h.update(&(s as u32).to_le_bytes());
        h.update(&(s.element_size() as u32).to_le_bytes());
        h.update(&(s.align() as u32).to_le_bytes());
    }
    h.finalize()
}
