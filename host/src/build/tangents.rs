//! Tangents for normal maps where a mesh has none: MikkTSpace, as glTF 2.0
//! requires ("When tangents are not specified, client implementations
//! SHOULD calculate tangents using default MikkTSpace algorithms"), and as
//! Blender computes them for its normal maps.

use crate::scene::Mesh;
use glam::{Vec3, Vec4};

/// The MikkTSpace tangent of every triangle corner of `mesh` (xyz unit,
/// w the bitangent sign), from its positions, shading normals (or face
/// normals where it has none) and texture coordinates (zero where it has
/// none: then every tangent is degenerate, and the kernel keeps the
/// interpolated normal). Corners MikkTSpace cannot give a frame get a zero
/// tangent.
pub fn mikktspace(mesh: &Mesh) -> Vec<[Vec4; 3]> {
    let mut g = Geometry { mesh, out: vec![[Vec4::ZERO; 3]; mesh.indices.len()] };
    // The generator has no failure of its own (its error type has no
    // variants); degenerate corners are left as they are.
    let _ = bevy_mikktspace::generate_tangents(&mut g);
    g.out
}

struct Geometry<'a> {
    mesh: &'a Mesh,
    out: Vec<[Vec4; 3]>,
}

impl Geometry<'_> {
    fn index(&self, face: usize, vert: usize) -> usize {
        self.mesh.indices[face][vert] as usize
    }
}

impl bevy_mikktspace::Geometry for Geometry<'_> {
    fn num_faces(&self) -> usize {
        self.mesh.indices.len()
    }

    fn num_vertices_of_face(&self, _face: usize) -> usize {
        3
    }

    fn position(&self, face: usize, vert: usize) -> [f32; 3] {
        self.mesh.positions[self.index(face, vert)].to_array()
    }

    fn normal(&self, face: usize, vert: usize) -> [f32; 3] {
        match &self.mesh.normals {
            Some(n) => n[self.index(face, vert)].to_array(),
            None => {
                let [a, b, c] = self.mesh.indices[face].map(|i| self.mesh.positions[i as usize]);
                (b - a).cross(c - a).normalize_or_zero().to_array()
            }
        }
    }

    fn tex_coord(&self, face: usize, vert: usize) -> [f32; 2] {
        // glTF's v runs down the image and a normal map's +Y up it: the
        // tangent frame is that of (u, -v), as Blender computes it for its
        // (u, 1 - v) coordinates.
        self.mesh.uvs.as_ref().map_or([0.0; 2], |uv| {
            let t = uv[self.index(face, vert)];
            [t.x, -t.y]
        })
    }

    fn set_tangent(&mut self, tangent: Option<bevy_mikktspace::TangentSpace>, face: usize, vert: usize) {
        if let Some(t) = tangent {
            let [x, y, z, w] = t.tangent_encoded();
            let xyz = Vec3::new(x, y, z);
            if xyz.is_finite() {
                self.out[face][vert] = xyz.normalize_or_zero().extend(w);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec2;

    /// A quad in the xy plane with u along +x: tangent +x; the bitangent
    /// points up the image, along -v: v along -y is the bitangent n x t =
    /// +y (sign +1), v along +y its opposite (sign -1).
    #[test]
    fn a_planar_quad_gets_its_texture_axes() {
        let quad = |v_sign: f32| Mesh {
            name: "quad".into(),
            positions: vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(1.0, 1.0, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
            ],
            normals: Some(vec![Vec3::Z; 4]),
            uvs: Some(vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, v_sign), Vec2::new(0.0, v_sign)]),
            indices: vec![[0, 1, 2], [0, 2, 3]],
            material: 0,
            ..Default::default()
        };
        for (v_sign, w) in [(1.0, -1.0), (-1.0, 1.0)] {
            for corner in mikktspace(&quad(v_sign)).iter().flatten() {
                assert!((corner.truncate() - Vec3::X).length() < 1e-5, "{corner}");
                assert_eq!(corner.w, w, "v along {v_sign} y");
            }
        }
    }
}
