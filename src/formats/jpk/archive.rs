//! The open JPK archive: decompressing its entries and parsing its
//! `.properties` files, with bounded allocation.

use std::io::{Cursor, Read};

use zip::ZipArchive;

use super::properties::Props;
use crate::formats::FormatError;

/// Largest `.properties` entry accepted, in bytes.
const MAX_PROPERTIES_BYTES: u64 = 64 << 20;
/// Upper bound of the deflate expansion ratio, used to cap pre-allocation.
const MAX_DEFLATE_RATIO: u64 = 1032;

/// The open archive plus the file name for errors.
pub(super) struct Archive<'a> {
    pub(super) zip: ZipArchive<Cursor<&'a [u8]>>,
    pub(super) name: &'a str,
    /// Decompressed bytes of the last entry read (reused: one allocation
    /// per worker rather than one per entry).
    pub(super) scratch: Vec<u8>,
}

impl Archive<'_> {
    /// Decompresses entry `index` into [`Archive::scratch`], reading at
    /// most `limit + 1` bytes (so that the caller can tell an over-long
    /// entry).
    pub(super) fn read_entry(
        &mut self,
        index: usize,
        limit: u64,
        what: &str,
    ) -> Result<&[u8], FormatError> {
        let name = self.name;
        let file = self
            .zip
            .by_index(index)
            .map_err(|e| FormatError::malformed(name, format!("{what}: cannot open entry: {e}")))?;
        // Pre-allocate no more than the entry can really hold.
        let cap = file.size().min(limit.saturating_add(1)).min(
            file.compressed_size()
                .saturating_mul(MAX_DEFLATE_RATIO)
                .saturating_add(64),
        );
        self.scratch.clear();
        self.scratch.reserve(usize::try_from(cap).unwrap_or(0));
        file.take(limit.saturating_add(1))
            .read_to_end(&mut self.scratch)
            .map_err(|e| FormatError::malformed(name, format!("{what}: corrupted entry: {e}")))?;
        Ok(&self.scratch)
    }

    /// Reads and parses a `.properties` entry.
    pub(super) fn props(&mut self, index: usize, what: &str) -> Result<Props, FormatError> {
        let name = self.name;
        let bytes = self.read_entry(index, MAX_PROPERTIES_BYTES, what)?;
        if bytes.len() as u64 > MAX_PROPERTIES_BYTES {
            return Err(FormatError::malformed(
                name,
                format!("{what}: larger than {MAX_PROPERTIES_BYTES} bytes"),
            ));
        }
        Ok(Props::parse(bytes))
    }
}
