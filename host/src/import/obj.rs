//! stub
use super::{ImportError, ImportOptions, ImportReport};
use crate::scene::Scene;
use std::path::Path;

pub(crate) fn load(path: &Path, _opts: &ImportOptions, _report: &mut ImportReport) -> Result<Scene, ImportError> {
    Err(ImportError::UnknownFormat { path: path.to_path_buf() })
}
