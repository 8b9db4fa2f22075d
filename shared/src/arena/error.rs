//! Why an arena was refused: one [`ArenaError`] variant per check, each
//! naming the section, the element and the value, so that a refusal can be
//! read without a debugger.
//!
//! A variant's meaning must not change once an arena check returns it: the
//! tests of `mod.rs` and `validate.rs`, and the host's, assert on specific
//! variants.

use super::header::HEADER_LEN;
use crate::layout::SectionId;
use thiserror::Error;

/// Why an arena was refused. Each variant names the section and the value.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ArenaError {
    #[error("arena is {len} bytes, shorter than its {HEADER_LEN}-byte header")]
    TooShort { len: usize },
    #[error("arena has a bad magic number {found:02x?} (expected \"PHITRACE\")")]
    BadMagic { found: [u8; 8] },
    #[error("arena format version {found} is not supported (this build reads version {expected})")]
    UnsupportedVersion { found: u32, expected: u32 },
    #[error("arena layout hash {found:#010x} differs from this build's {expected:#010x}: host and coprocessor were built from different sources")]
    LayoutMismatch { found: u32, expected: u32 },
    #[error("arena header says {header} bytes but {actual} bytes were given (truncated or padded copy)")]
    LengthMismatch { header: u64, actual: usize },
    #[error("arena checksum mismatch: header says {stored:#010x}, bytes give {computed:#010x}")]
    ChecksumMismatch { stored: u32, computed: u32 },
    #[error("arena has {found} sections, expected {expected}")]
    SectionCount { found: u32, expected: u32 },
    #[error("section table entry {index} holds id {found}, expected {expected}")]
    SectionOrder { index: usize, found: u32, expected: SectionId },
    #[error("section {section}: element size {found} bytes, expected {expected}")]
    ElementSize { section: SectionId, found: u32, expected: usize },
    #[error("section {section}: offset {offset} is not aligned to {align} bytes")]
    Misaligned { section: SectionId, offset: u64, align: usize },
    #[error("section {section}: bytes [{offset}, {offset}+{len}) exceed the arena's {total} bytes or overlap the previous section")]
    OutOfBounds { section: SectionId, offset: u64, len: u64, total: u64 },
    #[error("section {section}: {found} elements, expected {expected}")]
    WrongCount { section: SectionId, found: usize, expected: usize },
    #[error("section {section}[{element}].{field} = {value} is out of range (must be < {limit})")]
    IndexOutOfRange { section: SectionId, element: usize, field: &'static str, value: u64, limit: u64 },
    #[error("section {section}[{element}]: {what}")]
    Invalid { section: SectionId, element: usize, what: &'static str },
}

/// Shorthand for the common "index out of range" error.
pub(super) fn oob(section: SectionId, element: usize, field: &'static str, value: u64, limit: usize) -> ArenaError {
    ArenaError::IndexOutOfRange { section, element, field, value, limit: limit as u64 }
}

/// Shorthand for a value that breaks a rule of its section.
pub(super) fn invalid(section: SectionId, element: usize, what: &'static str) -> ArenaError {
    ArenaError::Invalid { section, element, what }
}
