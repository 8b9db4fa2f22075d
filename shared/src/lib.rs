//! Phitrace kernel crate: everything both the host and the coprocessor link.
//!
//! KernelGlobals layout and the flat arena ([`layout`], [`arena`]), the Sobol
//! quasi-Monte Carlo samplers ([`sobol`]: the paper's, Cranley-Patterson
//! rotated; [`owen`]: Owen-scrambled, the default), BSDFs and sampling helpers
//! ([`bsdf`], [`sampling`]), the path-tracing kernel ([`kernel`]), the film's
//! fixed-point pixels ([`film`]) and the rectangles devices render ([`tile`]).
//! No threads, no processes, no files, no clocks: only data and math.

pub mod arena;
pub mod bsdf;
pub mod cmj;
pub mod layout;
pub mod owen;
pub mod sampling;
pub mod sheen_ltc;
pub mod sobol;

pub use arena::{decode, encode, ArenaBuf, ArenaError};
pub use layout::{KernelData, KernelGlobals, SectionId};
pub mod film;
pub mod fused;
pub mod ggx_albedo;
pub mod kernel;
pub mod tile;
