//! The path-tracing kernel: one pixel, a range of samples, everything read
//! from a [`KernelGlobals`](crate::layout::KernelGlobals) view. The host's devices and the coprocessor call
//! the same [`path_trace`], so both sides have every feature.
//!
//! Submodules follow Cycles' kernel layout: `camera` (primary rays), `bvh`
//! (CWBVH traversal over arena nodes), `geometry` (hit points and shading
//! frames), `texture` (byte and float images), `light` (next-event sampling
//! of triangles and the environment), `integrator` (the path loop).

pub mod bvh;
pub mod camera;
mod dims;
pub mod geometry;
pub mod integrator;
mod isa;
mod lanes;
pub mod light;
pub mod texture;

pub use integrator::{count_hits, path_trace, path_trace_isa, path_trace_row, path_trace_row_shading, Shading};
pub use isa::Isa;
