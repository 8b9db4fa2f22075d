//! Phitrace host: scene import and built-in scenes, KernelGlobals building,
//! the devices and their scheduler, the offload client, image output, and
//! the session that wires them into one render, and one frame across the
//! ranks of an MPI job.

pub mod build;
pub mod builtin;
pub mod cluster;
pub mod export;
pub mod heap;
pub mod import;
pub mod offload;
pub mod output;
pub mod paper;
pub mod render;
pub mod scene;
pub mod scene_file;
pub mod session;
pub mod summary;
