//! Rendering a frame with every device of a spec at once: the scheduler,
//! the film and the device controllers, one room each.
//!
//! The frame is cut into work units (a tile and a sample range) kept in one
//! shared queue ([`schedule`], [`queue`]). Every controller (each `cpu`
//! thread, each `omp` group, each coprocessor's host controller: one file
//! each under [`device`]) takes the next unit when it is free, so all
//! devices work on different tiles at the same time. The last units are
//! cut finer, by samples or pixels, so that when the queue runs dry every
//! device is still busy with a small piece instead of waiting for one big
//! tile (no idle tail). Units a failed coprocessor had in flight go back to
//! the queue for the other devices.
//!
//! Every pixel value depends only on the scene, the settings, the pixel and
//! the sample range, and the film sums in fixed point, so the image is the
//! same bits for every spec, tile size, split and failure (tested in
//! `tests/devices.rs`, `tests/hybrid.rs`, `tests/faults.rs`).

pub mod device;
mod film;
mod frame;
mod options;
mod plan;
mod queue;
mod schedule;
mod stats;
mod tiles;

pub use device::mic::MIC_QUEUE_DEPTH;
pub use device::omp::{adaptive_subtiles, SUBTILES_PER_THREAD};
pub use device::render_tile;
pub use device::spec::{Device, DeviceSpec, DeviceSpecError};
pub use film::Film;
pub(crate) use frame::{frame_units, render_decoded, Frame};
pub use frame::{local_controllers, machine_cores, render, render_full, Rendered};
pub use options::{RenderError, RenderOptions};
pub use phitrace_shared::tile::Tile;
pub use plan::{plan_controllers, ControllerKind, ControllerPlan, CoprocessorOptions, Pin, PlanError};
pub use schedule::{pass_ranges, plan_units, Unit, MIN_SPLIT_PIXELS, TAIL_SHARE};
pub use stats::{DeviceStats, Progress, RenderStats};
pub use tiles::{ordered_tiles, TileOrder};
