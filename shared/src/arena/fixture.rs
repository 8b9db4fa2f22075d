//! The arena the tests damage: a small but complete KernelGlobals, every
//! section non-empty (a textured quad light over a floor, an environment
//! map, punctual lights). Test code only; it must stay one that decodes, so
//! that each test's single edit is what gets refused.

use crate::layout::*;
use crate::sobol;
use obvhs::{cwbvh::builder::build_cwbvh_from_tris, triangle::Triangle, BvhBuildParams};

/// A small but complete KernelGlobals: a textured quad light over a floor,
/// an environment map, every section non-empty.
pub(super) fn fixture() -> KernelData {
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
    // Every texture slot empty; the first material's base colour textured.
    let untextured = KMaterial {
        base_color_texture: NONE,
        emission_texture: NONE,
        metallic_roughness_texture: NONE,
        normal_texture: NONE,
        coat_texture: NONE,
        coat_roughness_texture: NONE,
        specular_texture: NONE,
        specular_tint_texture: NONE,
        sheen_color_texture: NONE,
        sheen_roughness_texture: NONE,
        transmission_texture: NONE,
        coat_normal_texture: NONE,
        ior: 1.5,
        ..Default::default()
    };
    kd.materials = vec![
        KMaterial { base_color: [0.5; 4], base_color_texture: 0, ..untextured },
        KMaterial { emission: [4.0, 4.0, 4.0, 0.0], ..untextured },
    ];
    kd.textures = vec![
        KTexture { offset: 0, width: 2, height: 2, format: texture_format::RGBA8_SRGB, ..Default::default() },
        KTexture {
            offset: 0,
            width: 4,
            height: 2,
            format: texture_format::RGBA32F,
            sampling: texture_sampling::CLAMP << texture_sampling::WRAP_V_SHIFT,
            ..Default::default()
        },
    ];
    kd.byte_texels = vec![[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255], [255, 255, 255, 255]];
    kd.float_texels = vec![[1.0; 4]; 8];
    kd.tri_lights = vec![NONE; 4];
    for (slot, &orig) in kd.prim_order.iter().enumerate() {
        if orig >= 2 {
            kd.tri_lights[slot] = kd.lights.len() as u32;
            kd.lights.push(KLight { kind: light_kind::TRIANGLE, index: slot as u32, pmf: 0.25, ..Default::default() });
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
        ..Default::default()
    }];
    kd.sobol_directions = (0..dims * 32).map(|i| 1 << (31 - i % 32)).collect();
    kd.sobol_points = sobol::points_table(&kd.sobol_directions, 4);
    kd
}
