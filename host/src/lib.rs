//! Phitrace host: scene import and built-in scenes, KernelGlobals building,
//! host devices and the film, image output.

pub mod build;
pub mod builtin;
pub mod device;
pub mod export;
pub mod import;
pub mod offload;
pub mod output;
pub mod paper;
pub mod render;
pub mod scene;
pub mod scene_file;
