//! glTF cameras: the one the options name, or the first perspective one
//! met in the node hierarchy, aimed at the geometry.

use super::*;

impl Ctx<'_> {
    fn camera_label(&self, c: usize) -> String {
        match self.root.cameras.get(c).and_then(|c| c.name.as_deref()) {
            Some(n) => format!("camera {c} '{n}'"),
            None => format!("camera {c}"),
        }
    }

    /// The camera `opts.camera` names, or the first perspective one met;
    /// with the `aspectRatio` the file gives.
    pub(super) fn pick_camera(&mut self, opts: &ImportOptions) -> Result<Option<(Camera, Option<f32>)>, ImportError> {
        let root = self.root;
        let chosen = match &opts.camera {
            Some(want) => {
                let by_index = want.parse::<usize>().ok();
                let found = self.cameras.iter().position(|u| {
                    Some(u.camera) == by_index
                        || root.cameras.get(u.camera).and_then(|c| c.name.as_deref()) == Some(want)
                        || root.nodes.get(u.node).and_then(|n| n.name.as_deref()) == Some(want)
                });
                match found {
                    Some(f) => Some(f),
                    None => {
                        let mut names: Vec<String> = self.cameras.iter().map(|u| self.camera_label(u.camera)).collect();
                        names.dedup();
                        return Err(ImportError::CameraNotFound {
                            path: self.path.to_path_buf(),
                            wanted: want.clone(),
                            available: if names.is_empty() {
                                "no cameras in its scene".into()
                            } else {
                                names.join(", ")
                            },
                        });
                    }
                }
            }
            None => self.cameras.iter().position(|u| {
                root.cameras.get(u.camera).is_some_and(|c| {
                    matches!(c.type_, Checked::Valid(json::camera::Type::Perspective)) && c.perspective.is_some()
                })
            }),
        };
        for u in &self.cameras {
            if let Some(c) = root.cameras.get(u.camera) {
                if !matches!(c.type_, Checked::Valid(json::camera::Type::Perspective)) || c.perspective.is_none() {
                    self.report
                        .ignore(format!("{}: only perspective cameras are supported", self.camera_label(u.camera)));
                }
            }
        }
        let Some(f) = chosen else { return Ok(None) };
        let u = &self.cameras[f];
        let label = self.camera_label(u.camera);
        let c = root.cameras.get(u.camera).ok_or_else(|| self.err(format!("{label} does not exist")))?;
        let Some(p) =
            c.perspective.as_ref().filter(|_| matches!(c.type_, Checked::Valid(json::camera::Type::Perspective)))
        else {
            self.report.ignore(format!("{label} is not a perspective camera: framing the bounding box"));
            return Ok(None);
        };
        let vfov = p.yfov.to_degrees();
        if !(vfov > 0.0 && vfov < 180.0) {
            return Err(self.err(format!("{label}: yfov {} rad is not in (0, pi)", p.yfov)));
        }
        let position = u.world.transform_point3(Vec3::ZERO);
        let forward = u.world.transform_vector3(-Vec3::Z).normalize_or_zero();
        let up = u.world.transform_vector3(Vec3::Y).normalize_or_zero();
        if forward == Vec3::ZERO || up == Vec3::ZERO || forward.cross(up).length_squared() < 1e-12 {
            return Err(self.err(format!("{label}: degenerate camera transform")));
        }
        let others = self.cameras.len() - 1;
        self.report.import(format!(
            "{label} at {:?}, vertical fov {vfov:.3} deg{}",
            position.to_array(),
            if others > 0 { format!(" ({others} other camera instances not used)") } else { String::new() }
        ));
        Ok(Some((
            Camera {
                position,
                look_at: position + forward,
                up,
                vfov_deg: vfov,
                aperture_radius: 0.0,
                focus_distance: 1.0,
            },
            p.aspect_ratio,
        )))
    }
}

/// Put the camera's target (and focus distance) at the depth of the
/// geometry's centre along its view direction, keeping the direction.
pub(super) fn aim(mut cam: Camera, meshes: &[Mesh]) -> Camera {
    let forward = (cam.look_at - cam.position).normalize_or_zero();
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for p in meshes.iter().flat_map(|m| m.positions.iter()) {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let depth = (0.5 * (lo + hi) - cam.position).dot(forward);
    if depth.is_finite() && depth > 1e-6 {
        cam.look_at = cam.position + forward * depth;
        cam.focus_distance = depth;
    }
    cam
}
