//! Zip containers of per-curve text files (AFM Workshop maps, Chiaro
//! exports): the members with a given suffix, in sorted order, each
//! decompressed up to a cap that guards against zip bombs.

use super::FormatError;
use std::io::Read;

/// Largest member decompressed, bytes.
pub const MAX_MEMBER: u64 = 256 << 20;

fn names<R: Read + std::io::Seek>(zip: &zip::ZipArchive<R>, suffix: &str) -> Vec<String> {
    let mut names: Vec<String> = zip
        .file_names()
        .filter(|n| n.to_ascii_lowercase().ends_with(suffix))
        .map(str::to_string)
        .collect();
    names.sort();
    names
}

/// Every member of the archive `bytes` (file `name`) ending in `suffix`,
/// sorted by name: (member name, its bytes). Errors name the archive and
/// the member.
pub fn members(
    name: &str,
    bytes: &[u8],
    suffix: &str,
) -> Result<Vec<(String, Vec<u8>)>, FormatError> {
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| FormatError::malformed(name, format!("not a readable zip archive ({e})")))?;
    let names = names(&zip, suffix);
    if names.is_empty() {
        return Err(FormatError::malformed(
            name,
            format!("zip archive holds no {suffix} file"),
        ));
    }
    let mut out = Vec::with_capacity(names.len());
    for member in names {
        let label = format!("{name}/{member}");
        let file = zip
            .by_name(&member)
            .map_err(|e| FormatError::malformed(&label, format!("cannot open member ({e})")))?;
        let mut buf = Vec::new();
        file.take(MAX_MEMBER).read_to_end(&mut buf).map_err(|e| {
            FormatError::malformed(&label, format!("cannot decompress member ({e})"))
        })?;
        out.push((member, buf));
    }
    Ok(out)
}

/// The first `limit` bytes of the first member (sorted) ending in
/// `suffix`, for content sniffing; `None` when there is none.
pub fn first_head(bytes: &[u8], suffix: &str, limit: u64) -> Option<Vec<u8>> {
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).ok()?;
    let first = names(&zip, suffix).into_iter().next()?;
    let file = zip.by_name(&first).ok()?;
    let mut head = Vec::new();
    file.take(limit).read_to_end(&mut head).ok()?;
    Some(head)
}

/// One curve per member ending in `suffix`, parsed by `parse(label,
/// bytes)` (label = `archive/member`), numbered in member order, with the
/// archive as their source.
pub fn curves(
    name: &str,
    bytes: &[u8],
    suffix: &str,
    parse: impl Fn(&str, &[u8]) -> Result<crate::curve::Curve, FormatError>,
) -> Result<Vec<crate::curve::Curve>, FormatError> {
    members(name, bytes, suffix)?
        .iter()
        .enumerate()
        .map(|(i, (member, buf))| {
            let mut curve = parse(&format!("{name}/{member}"), buf)?;
            curve.source = name.to_string();
            curve.index = i;
            Ok(curve)
        })
        .collect()
}
