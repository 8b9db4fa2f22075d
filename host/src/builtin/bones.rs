//! stub
use crate::scene::Scene;

pub fn bones(_detail: f32) -> Scene {
    Scene::default()
}
