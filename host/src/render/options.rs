//! How a frame is cut up and scheduled ([`RenderOptions`]), and how a
//! render fails ([`RenderError`]).

use super::device::spec::DeviceSpec;
use super::plan::{CoprocessorOptions, Pin, PlanError};
use super::tiles::TileOrder;
use crate::offload::OffloadError;
use phitrace_shared::ArenaError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum RenderError {
    #[error("the arena does not decode: {0}")]
    Arena(#[from] ArenaError),
    #[error(transparent)]
    Offload(#[from] OffloadError),
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error("{what} needs {bytes} bytes, which this machine cannot allocate now")]
    OutOfMemory { what: &'static str, bytes: u64 },
    #[error("adaptive sampling takes each pixel's samples in one pass, not {passes}")]
    AdaptivePasses { passes: u32 },
    #[error("the render was stopped with {missing} of {total} work units not rendered")]
    Cancelled { missing: usize, total: usize },
    #[error("every device failed, {missing} of {total} work units were not rendered: {reasons}")]
    AllDevicesFailed { missing: usize, total: usize, reasons: String },
}

/// How a frame is cut up and scheduled.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    pub device: DeviceSpec,
    pub samples: u32,
    /// Tile size `xt x yt`.
    pub tile: (u32, u32),
    /// Sub-tile size `xo x yo` for `omp` devices.
    pub subtile: (u32, u32),
    /// Render the samples in this many passes over the whole frame.
    pub passes: u32,
    pub tile_order: TileOrder,
    pub pin: Pin,
    pub coprocessor: CoprocessorOptions,
    /// Cut the last units finer so that no device idles at the end.
    pub balance_tail: bool,
}

impl RenderOptions {
    /// Defaults for everything but the device and the sample count.
    pub fn new(device: DeviceSpec, samples: u32) -> RenderOptions {
        RenderOptions {
            device,
            samples,
            tile: (64, 64),
            subtile: (32, 32),
            passes: 1,
            tile_order: TileOrder::default(),
            pin: Pin::Auto,
            coprocessor: CoprocessorOptions::default(),
            balance_tail: true,
        }
    }
}
