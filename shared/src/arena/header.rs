//! The arena's header constants: the magic number, the format version, the
//! fixed lengths of the preamble and the section table, the alignment of
//! every section. The byte layout they describe is in the module doc of
//! [`crate::arena`].
//!
//! Changing any of them changes the format: the version must change with
//! it, so that an arena of another layout is refused, never misread. The
//! arena's tests check the header's damage and its alignment.

use crate::layout::SectionId;

pub const MAGIC: [u8; 8] = *b"PHITRACE";
pub const FORMAT_VERSION: u32 = 9;
/// Every section starts on a cache line.
pub const SECTION_ALIGN: usize = 64;
pub const PREAMBLE_LEN: usize = 32;
pub const TABLE_ENTRY_LEN: usize = 32;
/// Bytes before the first section.
pub const HEADER_LEN: usize = align_up(PREAMBLE_LEN + TABLE_ENTRY_LEN * SectionId::COUNT, SECTION_ALIGN);

pub(super) const fn align_up(v: usize, a: usize) -> usize {
    v.div_ceil(a) * a
}
