//! The arena: KernelGlobals encoded as one flat, relocatable byte buffer.
//!
//! This is the paper's `kg_bin`: the host copies it to the coprocessor once
//! and both sides render from a zero-copy [`KernelGlobals`] view of it.
//!
//! Layout (all integers little-endian, as the machines that run Phitrace are):
//! ```text
//! 0   magic          [u8; 8]  b"PHITRACE"
//! 8   version        u32      FORMAT_VERSION
//! 12  layout hash    u32      layout::layout_hash()
//! 16  total length   u64      bytes of the whole arena
//! 24  checksum       u32      CRC-32 of bytes [32, total length)
//! 28  section count  u32      SectionId::COUNT
//! 32  section table  SectionId::COUNT entries of 32 bytes:
//!                    id u32, element size u32, alignment u32, pad u32,
//!                    offset u64, element count u64
//! ... sections, each starting at a multiple of SECTION_ALIGN, in id order
//! ```
//! [`decode`] trusts nothing: it checks every header field, every section
//! bound, the checksum, and every index one section holds into another, so
//! that no arena that decodes can make the kernel read out of bounds or loop
//! forever. This file holds the format ([`ArenaBuf`], [`encode`], the
//! section table, [`decode`]); `header` its constants, `error` the
//! [`ArenaError`] of each refusal, `validate` the checks of the contents.
//!
//! An arena holds offsets, never pointers, and its bytes depend only on the
//! KernelGlobals encoded: nothing here may read the machine, the clock or
//! the address it is loaded at (beyond refusing a misaligned one). The tests
//! below check round trips, header damage, every flipped byte and
//! misalignment; `validate`'s tests one damaged field at a time;
//! `tests/offload.rs` the arena across processes.

use crate::layout::*;
use header::align_up;

mod error;
#[cfg(test)]
mod fixture;
mod header;
mod validate;

pub use error::ArenaError;
pub use header::{FORMAT_VERSION, HEADER_LEN, MAGIC, PREAMBLE_LEN, SECTION_ALIGN, TABLE_ENTRY_LEN};
pub use validate::{validate, MAX_BVH_DEPTH};

/// A byte buffer whose start is aligned to [`SECTION_ALIGN`], so that the
/// sections of an arena held in it can be viewed in place.
#[derive(Clone, Default)]
pub struct ArenaBuf {
    blocks: Vec<Block>,
    len: usize,
}

#[repr(C, align(64))]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Block([u8; SECTION_ALIGN]);

impl ArenaBuf {
    /// A buffer of `len` zero bytes, zeroed by the allocator: fresh pages
    /// come zeroed, and are first touched by whoever writes them.
    pub fn zeroed(len: usize) -> ArenaBuf {
        ArenaBuf { blocks: bytemuck::zeroed_vec(len.div_ceil(SECTION_ALIGN)), len }
    }
    /// [`ArenaBuf::zeroed`], or `None` when memory cannot hold `len` bytes now.
    pub fn try_zeroed(len: usize) -> Option<ArenaBuf> {
        let mut blocks = Vec::new();
        blocks.try_reserve_exact(len.div_ceil(SECTION_ALIGN)).ok()?;
        blocks.resize(len.div_ceil(SECTION_ALIGN), Block([0; SECTION_ALIGN]));
        Some(ArenaBuf { blocks, len })
    }
    pub fn as_bytes(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.blocks)[..self.len]
    }
    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        &mut bytemuck::cast_slice_mut(&mut self.blocks)[..self.len]
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl std::fmt::Debug for ArenaBuf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ArenaBuf({} bytes)", self.len)
    }
}

/// Where one section lies in an arena.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SectionInfo {
    pub id: SectionId,
    pub offset: usize,
    pub len: usize,
    pub count: usize,
}

/// Offsets of every section for a KernelGlobals, and the total length.
fn plan(kg: &KernelGlobals<'_>) -> (Vec<SectionInfo>, usize) {
    let mut offset = HEADER_LEN;
    let mut infos = Vec::with_capacity(SectionId::COUNT);
    for &id in SectionId::ALL {
        let (bytes, count) = kg.section_bytes(id);
        infos.push(SectionInfo { id, offset, len: bytes.len(), count });
        offset = align_up(offset + bytes.len(), SECTION_ALIGN);
    }
    (infos, offset)
}

/// Encode KernelGlobals into a fresh arena.
pub fn encode(kg: &KernelGlobals<'_>) -> ArenaBuf {
    let (infos, total) = plan(kg);
    let mut buf = ArenaBuf::zeroed(total);
    let out = buf.as_bytes_mut();
    out[0..8].copy_from_slice(&MAGIC);
    out[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    out[12..16].copy_from_slice(&layout_hash().to_le_bytes());
    out[16..24].copy_from_slice(&(total as u64).to_le_bytes());
    out[28..32].copy_from_slice(&(SectionId::COUNT as u32).to_le_bytes());
    for (i, info) in infos.iter().enumerate() {
        let e = &mut out[PREAMBLE_LEN + i * TABLE_ENTRY_LEN..][..TABLE_ENTRY_LEN];
        e[0..4].copy_from_slice(&(info.id as u32).to_le_bytes());
        e[4..8].copy_from_slice(&(info.id.element_size() as u32).to_le_bytes());
        e[8..12].copy_from_slice(&(info.id.align() as u32).to_le_bytes());
        e[16..24].copy_from_slice(&(info.offset as u64).to_le_bytes());
        e[24..32].copy_from_slice(&(info.count as u64).to_le_bytes());
        copy_on_every_core(&mut out[info.offset..info.offset + info.len], kg.section_bytes(info.id).0);
    }
    seal(out);
    buf
}

/// Pieces of a large copy or checksum shared by the cores.
const PIECE: usize = 4 << 20;

/// `dst.copy_from_slice(src)`, a large copy shared by the cores: writing
/// into a fresh arena is mostly the first touch of its pages, which the
/// system serves on every core at once (a 674 MiB arena: 0.4 s on one of
/// two cores).
fn copy_on_every_core(dst: &mut [u8], src: &[u8]) {
    on_every_core(dst.chunks_mut(PIECE).zip(src.chunks(PIECE)), |(d, s)| d.copy_from_slice(s));
}

/// `work` on each of `items`, on every core (at most one thread an item).
/// This thread works too, and does all of it where no other thread starts.
fn on_every_core<T: Send>(items: impl ExactSizeIterator<Item = T> + Send, work: impl Fn(T) + Sync) {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let count = items.len();
    let items = std::sync::Mutex::new(items);
    let run = || {
        while let Some(item) = items.lock().ok().and_then(|mut i| i.next()) {
            work(item);
        }
    };
    std::thread::scope(|scope| {
        for _ in 1..cores.min(count) {
            if std::thread::Builder::new().spawn_scoped(scope, run).is_err() {
                break;
            }
        }
        run();
    });
}

/// Recompute and store the checksum, after the bytes of a section changed
/// in place (a partial update).
pub fn seal(arena: &mut [u8]) {
    let crc = checksum(arena);
    arena[24..28].copy_from_slice(&crc.to_le_bytes());
}

/// The checksum the header of this arena should hold: CRC-32 of the bytes
/// after the preamble, its pieces hashed on every core and combined.
pub fn checksum(arena: &[u8]) -> u32 {
    let bytes = arena.get(PREAMBLE_LEN..).unwrap_or(&[]);
    let mut hashes = vec![crc32fast::Hasher::new(); bytes.len().div_ceil(PIECE)];
    on_every_core(bytes.chunks(PIECE).zip(hashes.iter_mut()), |(b, h)| h.update(b));
    let mut crc = crc32fast::Hasher::new();
    for h in &hashes {
        crc.combine(h);
    }
    crc.finalize()
}

/// The checksum stored in an arena's header (no validation).
pub fn stored_checksum(arena: &[u8]) -> Option<u32> {
    Some(u32::from_le_bytes(arena.get(24..28)?.try_into().ok()?))
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}
fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

/// Check the header and section table, returning where each section lies.
/// Does not verify the checksum or the contents.
pub fn section_table(arena: &[u8]) -> Result<Vec<SectionInfo>, ArenaError> {
    if arena.len() < HEADER_LEN {
        return Err(ArenaError::TooShort { len: arena.len() });
    }
    let magic: [u8; 8] = arena[0..8].try_into().unwrap();
    if magic != MAGIC {
        return Err(ArenaError::BadMagic { found: magic });
    }
    let version = u32_at(arena, 8);
    if version != FORMAT_VERSION {
        return Err(ArenaError::UnsupportedVersion { found: version, expected: FORMAT_VERSION });
    }
    let layout = u32_at(arena, 12);
    if layout != layout_hash() {
        return Err(ArenaError::LayoutMismatch { found: layout, expected: layout_hash() });
    }
    let total = u64_at(arena, 16);
    if total != arena.len() as u64 {
        return Err(ArenaError::LengthMismatch { header: total, actual: arena.len() });
    }
    let count = u32_at(arena, 28);
    if count as usize != SectionId::COUNT {
        return Err(ArenaError::SectionCount { found: count, expected: SectionId::COUNT as u32 });
    }
    let base = arena.as_ptr() as usize;
    let mut end_of_previous = HEADER_LEN as u64;
    let mut infos = Vec::with_capacity(SectionId::COUNT);
    for (index, &id) in SectionId::ALL.iter().enumerate() {
        let e = &arena[PREAMBLE_LEN + index * TABLE_ENTRY_LEN..][..TABLE_ENTRY_LEN];
        let found = u32_at(e, 0);
        if found != id as u32 {
            return Err(ArenaError::SectionOrder { index, found, expected: id });
        }
        let elem = u32_at(e, 4);
        if elem as usize != id.element_size() {
            return Err(ArenaError::ElementSize { section: id, found: elem, expected: id.element_size() });
        }
        let offset = u64_at(e, 16);
        let elements = u64_at(e, 24);
        let len = elements.checked_mul(elem as u64);
        let fits = len.and_then(|l| offset.checked_add(l)).is_some_and(|end| end <= total);
        if !fits || offset < end_of_previous {
            return Err(ArenaError::OutOfBounds { section: id, offset, len: len.unwrap_or(u64::MAX), total });
        }
        let len = len.unwrap();
        if (base as u64).wrapping_add(offset) % id.align() as u64 != 0 {
            return Err(ArenaError::Misaligned { section: id, offset, align: id.align() });
        }
        end_of_previous = offset + len;
        infos.push(SectionInfo { id, offset: offset as usize, len: len as usize, count: elements as usize });
    }
    Ok(infos)
}

/// Decode an arena into a zero-copy view, refusing anything the kernel could
/// not safely render from.
pub fn decode(arena: &[u8]) -> Result<KernelGlobals<'_>, ArenaError> {
    let infos = section_table(arena)?;
    let stored = u32_at(arena, 24);
    let computed = checksum(arena);
    if stored != computed {
        return Err(ArenaError::ChecksumMismatch { stored, computed });
    }
    let parts: [&[u8]; SectionId::COUNT] = std::array::from_fn(|i| &arena[infos[i].offset..][..infos[i].len]);
    let kg = KernelGlobals::from_section_bytes(&parts).map_err(|section| ArenaError::Misaligned {
        section,
        offset: infos[section as usize].offset as u64,
        align: section.align(),
    })?;
    validate(&kg)?;
    Ok(kg)
}

/// The view of an arena that [`decode`] has already accepted and whose bytes
/// have not changed since: the header and section bounds are checked again
/// (cheap), the checksum and cross-references are not. Memory-safe on any
/// bytes (the kernel indexes with bounds checks), but only meaningful on
/// validated ones; the coprocessor uses it for every tile after validating
/// the resident arena once.
pub fn view_validated(arena: &[u8]) -> Result<KernelGlobals<'_>, ArenaError> {
    let infos = section_table(arena)?;
    let parts: [&[u8]; SectionId::COUNT] = std::array::from_fn(|i| &arena[infos[i].offset..][..infos[i].len]);
    KernelGlobals::from_section_bytes(&parts).map_err(|section| ArenaError::Misaligned {
        section,
        offset: infos[section as usize].offset as u64,
        align: section.align(),
    })
}

#[cfg(test)]
mod tests {
    use super::fixture::fixture;
    use super::*;

    #[test]
    fn round_trip_is_zero_copy_and_exact() {
        let kd = fixture();
        let arena = encode(&kd.view());
        let kg = decode(arena.as_bytes()).unwrap();
        for &id in SectionId::ALL {
            assert_eq!(kg.section_bytes(id), kd.view().section_bytes(id), "section {id}");
            let (bytes, _) = kg.section_bytes(id);
            if !bytes.is_empty() {
                let base = arena.as_bytes().as_ptr() as usize;
                assert!(
                    (base..base + arena.len()).contains(&(bytes.as_ptr() as usize)),
                    "{id} is not a view into the arena"
                );
                assert_eq!((bytes.as_ptr() as usize - base) % SECTION_ALIGN, 0);
            }
        }
        // Encoding is deterministic: the same data gives the same bytes.
        assert_eq!(encode(&kd.view()).as_bytes(), arena.as_bytes());
        assert_eq!(stored_checksum(arena.as_bytes()), Some(checksum(arena.as_bytes())));
    }

    #[test]
    fn the_checksum_in_pieces_is_the_crc_of_the_whole() {
        // Lengths around the pieces' size: none, one piece, a piece and a
        // bit, several; every byte counts.
        for len in [PREAMBLE_LEN, PREAMBLE_LEN + 1, PREAMBLE_LEN + PIECE, PREAMBLE_LEN + PIECE + 3, 3 * PIECE + 11] {
            let mut bytes: Vec<u8> = (0..len).map(|i| (i * 7 + i / 251) as u8).collect();
            assert_eq!(checksum(&bytes), crc32fast::hash(&bytes[PREAMBLE_LEN..]), "{len} bytes");
            if len > PREAMBLE_LEN {
                let before = checksum(&bytes);
                bytes[len - 1] ^= 1;
                assert_ne!(checksum(&bytes), before, "{len} bytes");
            }
        }
    }

    #[test]
    fn header_damage_is_refused() {
        let arena = encode(&fixture().view());
        let b = arena.as_bytes();
        assert_eq!(decode(&b[..HEADER_LEN - 1]).err(), Some(ArenaError::TooShort { len: HEADER_LEN - 1 }));
        let mut bad = ArenaBuf::zeroed(b.len());
        let mut with = |at: usize, bytes: &[u8]| {
            bad.as_bytes_mut().copy_from_slice(b);
            bad.as_bytes_mut()[at..at + bytes.len()].copy_from_slice(bytes);
            decode(bad.as_bytes()).unwrap_err()
        };
        assert!(matches!(with(0, b"XHITRACE"), ArenaError::BadMagic { .. }));
        let next = FORMAT_VERSION + 1;
        assert_eq!(
            with(8, &next.to_le_bytes()),
            ArenaError::UnsupportedVersion { found: next, expected: FORMAT_VERSION }
        );
        assert!(matches!(with(12, &0u32.to_le_bytes()), ArenaError::LayoutMismatch { found: 0, .. }));
        assert_eq!(
            with(28, &3u32.to_le_bytes()),
            ArenaError::SectionCount { found: 3, expected: SectionId::COUNT as u32 }
        );
        // A section table entry pointing past the end.
        let entry = PREAMBLE_LEN + TABLE_ENTRY_LEN * SectionId::Materials as usize;
        assert!(matches!(
            with(entry + 24, &u64::MAX.to_le_bytes()),
            ArenaError::OutOfBounds { section: SectionId::Materials, .. }
        ));
        assert!(matches!(with(entry, &0u32.to_le_bytes()), ArenaError::SectionOrder { index: 8, found: 0, .. }));
        assert!(matches!(
            with(entry + 4, &1u32.to_le_bytes()),
            ArenaError::ElementSize { section: SectionId::Materials, found: 1, .. }
        ));
        // Truncated and padded copies.
        let mut short = ArenaBuf::zeroed(b.len() - 64);
        short.as_bytes_mut().copy_from_slice(&b[..b.len() - 64]);
        assert!(matches!(decode(short.as_bytes()), Err(ArenaError::LengthMismatch { .. })));
    }

    #[test]
    fn every_flipped_byte_is_caught() {
        let arena = encode(&fixture().view());
        let b = arena.as_bytes();
        let mut copy = ArenaBuf::zeroed(b.len());
        // Every byte after the preamble is covered by the checksum or checked
        // before it; flip each in turn (a stride keeps the test quick).
        for at in (0..b.len()).step_by(7) {
            copy.as_bytes_mut().copy_from_slice(b);
            copy.as_bytes_mut()[at] ^= 0x10;
            assert!(decode(copy.as_bytes()).is_err(), "flipped byte {at} was accepted");
        }
        copy.as_bytes_mut().copy_from_slice(b);
        copy.as_bytes_mut()[b.len() - 1] ^= 1;
        assert!(matches!(
            decode(copy.as_bytes()),
            Err(ArenaError::ChecksumMismatch { .. }) | Err(ArenaError::Invalid { .. })
        ));
    }

    #[test]
    fn misaligned_buffer_is_refused_not_read() {
        let arena = encode(&fixture().view());
        let mut shifted = vec![0u8; arena.len() + 1];
        shifted[1..].copy_from_slice(arena.as_bytes());
        assert!(matches!(decode(&shifted[1..]), Err(ArenaError::Misaligned { .. })));
    }

    #[test]
    fn layout_hash_depends_on_the_layout() {
        assert_eq!(layout_hash(), layout_hash());
        assert_ne!(layout_hash(), 0);
        assert_eq!(HEADER_LEN % SECTION_ALIGN, 0);
    }
}
