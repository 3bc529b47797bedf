//! The ZIP container layout of a JPK archive, from entry paths alone: which
//! entries are the headers, and which belong to which curve and segment.

use std::collections::BTreeMap;
use std::io::Read;

use zip::ZipArchive;

use crate::formats::FormatError;

/// Entries of one segment: its header and its channels by name (sorted).
#[derive(Debug, Default)]
pub(super) struct SegNode {
    pub(super) header: Option<usize>,
    pub(super) channels: BTreeMap<String, usize>,
}

/// Entries of one curve: its index header (indexed hierarchy) and segments.
#[derive(Debug, Default)]
pub(super) struct CurveNode {
    pub(super) header: Option<usize>,
    pub(super) segments: BTreeMap<u64, SegNode>,
}

/// Where everything is in the archive (entry indices).
#[derive(Debug)]
pub(super) struct Layout {
    pub(super) top: Option<usize>,
    pub(super) shared: Option<usize>,
    pub(super) indexed: bool,
    pub(super) curves: BTreeMap<u64, CurveNode>,
}

/// A numeric path component (`0`, `0042`, `109`).
fn number(s: &str) -> Option<u64> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let trimmed = s.trim_start_matches('0');
    if trimmed.is_empty() {
        Some(0)
    } else {
        trimmed.parse().ok()
    }
}

/// Files the reader uses inside `…/segments/<s>/`.
fn add_segment_entry(seg: &mut SegNode, rest: &[&str], i: usize) {
    match rest {
        ["segment-header.properties"] => seg.header = Some(i),
        ["channels", file] => {
            if let Some(ch) = file.strip_suffix(".dat") {
                if !ch.is_empty() {
                    seg.channels.entry(ch.to_string()).or_insert(i);
                }
            }
        }
        _ => {}
    }
}

impl Layout {
    pub(super) fn scan<R: Read + std::io::Seek>(
        zip: &ZipArchive<R>,
        name: &str,
    ) -> Result<Layout, FormatError> {
        let mut top = None;
        let mut shared = None;
        let mut indexed: BTreeMap<u64, CurveNode> = BTreeMap::new();
        let mut single = CurveNode::default();
        for i in 0..zip.len() {
            let Some(path) = zip.name_for_index(i) else {
                continue;
            };
            if path.ends_with('/') {
                continue;
            }
            let parts: Vec<&str> = path.split('/').collect();
            match parts.as_slice() {
                ["header.properties"] => top = Some(i),
                ["shared-data", "header.properties"] => shared = Some(i),
                ["index", n, "header.properties"] => {
                    if let Some(n) = number(n) {
                        indexed.entry(n).or_default().header = Some(i);
                    }
                }
                ["index", n, "segments", s, rest @ ..] => {
                    if let (Some(n), Some(s)) = (number(n), number(s)) {
                        let seg = indexed.entry(n).or_default().segments.entry(s).or_default();
                        add_segment_entry(seg, rest, i);
                    }
                }
                ["segments", s, rest @ ..] => {
                    if let Some(s) = number(s) {
                        add_segment_entry(single.segments.entry(s).or_default(), rest, i);
                    }
                }
                _ => {}
            }
        }
        let (is_indexed, curves) = if !indexed.is_empty() {
            (true, indexed)
        } else if !single.segments.is_empty() {
            (false, BTreeMap::from([(0, single)]))
        } else {
            return Err(FormatError::malformed(
                name,
                "no force curve in the archive: neither `segments/<s>/` nor `index/<N>/` entries",
            ));
        };
        Ok(Layout {
            top,
            shared,
            indexed: is_indexed,
            curves,
        })
    }
}
