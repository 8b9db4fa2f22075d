//! Primary rays: box-filtered pixel positions and a thin lens.

use crate::layout::KCamera;
use crate::sampling::sample_concentric_disk;
use glam::{Vec2, Vec3, Vec3A, Vec4};

/// The camera ray through pixel (x, y) at subpixel offset `filter` in [0,1)^2
/// and lens sample `lens` in [0,1)^2. Pixel (0, 0) is the top-left one.
#[inline]
pub fn camera_ray(cam: &KCamera, x: u32, y: u32, filter: Vec2, lens: Vec2) -> (Vec3A, Vec3A) {
    let (w, h) = (cam.width as f32, cam.height as f32);
    let px = (x as f32 + filter.x) / w;
    let py = (y as f32 + filter.y) / h;
    let tan_y = cam.tan_half_fov_y;
    let sx = (2.0 * px - 1.0) * tan_y * (w / h);
    let sy = (1.0 - 2.0 * py) * tan_y;
    let forward = Vec3A::from_vec4(Vec4::from_array(cam.forward));
    let right = Vec3A::from_vec4(Vec4::from_array(cam.right));
    let up = Vec3A::from_vec4(Vec4::from_array(cam.up));
    let origin = Vec3A::from_vec4(Vec4::from_array(cam.position));
    let dir = (forward + sx * right + sy * up).normalize();
    if cam.lens_radius <= 0.0 {
        return (origin, dir);
    }
    // Thin lens: every ray through the focus point of this pixel direction.
    let focus = origin + dir * cam.focus_distance / dir.dot(forward);
    let d = sample_concentric_disk(lens) * cam.lens_radius;
    let lens_origin = origin + d.x * right + d.y * up;
    (lens_origin, (focus - lens_origin).normalize())
}

/// The camera frame from position, target and up hint (all finite, target
/// distinct from position, up not parallel to the view direction).
pub fn camera_frame(position: Vec3, look_at: Vec3, up: Vec3) -> (Vec3, Vec3, Vec3) {
    let forward = (look_at - position).normalize();
    let right = forward.cross(up).normalize();
    let up = right.cross(forward);
    (forward, right, up)
}
