//! The path-tracing kernel: one pixel, a range of samples, everything read
//! from a [`KernelGlobals`](crate::layout::KernelGlobals) view. The host's devices and the coprocessor call
//! the same [`path_trace`], so both sides have every feature.
//!
//! Submodules follow Cycles' kernel layout: `camera` (primary rays), `bvh`
//! (CWBVH traversal over arena nodes, one part per file), `geometry` (hit
//! points and shading frames), `texture` (byte and float images), `light`
//! (next-event sampling of triangles and the environment), `dims` (a
//! sample's Sobol dimensions), `lanes` (eight diffuse bounces shaded at
//! once), `integrator` (the sample loops, and in `integrator::path` the
//! path state), `isa` (the instruction sets it is compiled for).
//!
//! The kernel reads the view and writes only the accumulators it is given:
//! no allocation per sample, no state between calls, nothing that depends
//! on the thread, the tile or the instruction set. `tests/kernel.rs` checks
//! it against analytic answers and every instruction set and way of
//! shading against the others, bit for bit; `tests/golden.rs` every
//! built-in scene's image.

mod adaptive;
pub mod alpha;
pub mod bvh;
pub mod camera;
mod dims;
pub mod geometry;
pub mod integrator;
mod isa;
mod lanes;
pub mod light;
mod row_film;
pub mod texture;

pub use integrator::{count_hits, path_trace, path_trace_isa, path_trace_row, path_trace_row_shading, Shading};
pub use isa::Isa;
