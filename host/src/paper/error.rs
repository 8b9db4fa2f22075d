//! The one error type of the paper runner, and the file write that maps a
//! failed write into it.
//!
//! Every other file of the runner returns [`PaperError`], so it sits at the
//! bottom of the module's imports and must import nothing from them. The
//! messages are what `phitrace bench` prints; `tests/paper.rs` checks the
//! one for an output directory that cannot be made.

use crate::render::RenderError;
use crate::session::SessionError;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// What stopped a run. Each variant names the file, scene or table point it
/// was working on, so that a failure hours into `--scale paper` says where.
#[derive(Debug, Error)]
pub enum PaperError {
    #[error("cannot create the output directory '{path}': {source}")]
    OutputDir { path: PathBuf, source: std::io::Error },
    #[error("cannot write '{path}': {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("building {scene} (detail {detail}): {source}")]
    Build { scene: String, detail: f32, source: SessionError },
    #[error("table {table}, {label} ({spec}), tile {tile}, {res}x{res} px, {spp} spp: {source}")]
    Render { table: u32, label: String, spec: String, tile: u32, res: u32, spp: u32, source: Box<RenderError> },
    /// Drawing or encoding a plot; only a build with the `plots` feature draws any.
    #[error("plot '{path}': {what}")]
    Plot { path: PathBuf, what: String },
    #[error("micro benchmark {what}: {why}")]
    Micro { what: String, why: String },
    #[error("no built-in scene '{0}'")]
    Scene(String),
}

/// Write one output file, naming it in the error.
pub(super) fn write_file(path: &Path, bytes: &[u8]) -> Result<(), PaperError> {
    crate::output::write_bytes(path, bytes).map_err(|e| match e {
        crate::output::OutputError::Io { path, source } => PaperError::Write { path, source },
        other => PaperError::Write { path: path.to_path_buf(), source: std::io::Error::other(other.to_string()) },
    })
}
