//! Reader for JPK Instruments force archives: `.jpk-force` (single curves,
//! including creep-compliance and stress-relaxation curves with pause
//! segments), `.jpk-force-map`, `.jpk-qi-data` and `.jpk-qi-series`.
//!
//! This module owns everything JPK-specific, from the bytes of the archive
//! to [`Curve`]s in SI units:
//!
//! - the ZIP container layout, derived from entry paths alone (archives may
//!   lack directory entries): the "single" hierarchy `segments/<s>/…` and the
//!   "indexed" hierarchy `index/<N>/segments/<s>/…`, with numeric (not
//!   lexical) ordering of `N` and `s`;
//! - a Java `.properties` parser (`Props`), hand-written for speed: one
//!   pass over the bytes, no regular expressions, no per-line allocation;
//!   each file is parsed once and the top-level and shared headers are shared
//!   by every curve of the archive;
//! - the property merging of a (curve, segment): index header, segment
//!   header, `shared-data/header.properties` substitution for keys ending in
//!   `.*` (`channel.X.lcd-info.*=N`, `force-segment-header.force-segment-header-info.*=N`),
//!   top-level header last, NaN-valued keys dropped;
//! - the big-endian channel decoding (`signedshort` … `signedlong`, and
//!   `float-data` channels, which are IEEE `f32` already in the base unit)
//!   and the conversion chain that walks `base-calibration-slot` from the
//!   target slot (`force`, `nominal`, `calibrated`) down to the base slot;
//! - the metadata (spring constant, sensitivity, speeds, rate, set point,
//!   position, grid index, instrument, software, date).
//!
//! User calibration from [`ReadOptions`] replaces the file's spring constant
//! (`vDeflection` slot `force`) and sensitivity (slot `distance`) inside the
//! conversion chain, so forces are recomputed with the user's values.

use std::collections::BTreeMap;
use std::io::{Cursor, Read};

use rayon::prelude::*;
use zip::ZipArchive;

use super::{FormatError, ReadOptions};
use crate::curve::{Curve, Metadata, Segment, SegmentKind};

/// Channel giving the force column (slot `force`, N).
const FORCE_CHANNEL: &str = "vDeflection";
/// Channels accepted for `height_measured` (slot `nominal`, m).
const MEASURED_CHANNELS: [&str; 3] = [
    "strainGaugeHeight",
    "capacitiveSensorHeight",
    "measuredHeight",
];
/// Channels accepted for `height_piezo` (slot `calibrated`, m).
const PIEZO_CHANNELS: [&str; 2] = ["height", "head-height"];
/// Prefixes of the series/map keys (`<type>.header.position.x`, …).
const TYPES: [&str; 4] = [
    "force-scan-map",
    "force-scan-series",
    "quantitative-imaging-map",
    "quantitative-imaging-series",
];
/// Largest `.properties` entry accepted, in bytes.
const MAX_PROPERTIES_BYTES: u64 = 64 << 20;
/// Most affine steps of a channel (encoder plus conversion slots).
const MAX_STEPS: usize = 16;
/// Archives with at least this many curves are decoded in parallel.
const PARALLEL_MIN_CURVES: usize = 8;
/// Upper bound of the deflate expansion ratio, used to cap pre-allocation.
const MAX_DEFLATE_RATIO: u64 = 1032;

/// Reads every curve of a JPK archive (.jpk-force, .jpk-force-map, .jpk-qi-data, .jpk-qi-series).
///
/// `name` labels the curves ([`Curve::source`]) and the errors, and its
/// suffix sets [`Metadata::format`]. Each curve has one [`Segment`] per
/// archive segment in acquisition order, with `time` (s, from curve start),
/// `height_measured` (m), `height_piezo` (m) and `force` (N); other columns
/// are empty. Curves are numbered 0.. in the numeric order of `index/<N>/`.
///
/// # Errors
///
/// [`FormatError::Malformed`] for a truncated or corrupted archive, missing
/// segments or channels, unsupported encodings and inconsistent lengths;
/// [`FormatError::MissingMetadata`] when the spring constant or the
/// sensitivity is neither in the file nor in `opts`.
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    read_each(name, bytes, opts, |c| c)?.into_iter().collect()
}

/// Reads every curve of a JPK archive like [`read`] and hands each to `f`
/// as soon as it is decoded, as its own result (a damaged curve of a map
/// is an `Err` for that curve alone), returning what `f` returns, in curve
/// order.
///
/// Archives of eight curves or more are decoded in parallel (rayon, one
/// zip reader per worker) and `f` runs on the worker that decoded the
/// curve, so a force map is decoded and, say, fitted in one pass, holding
/// only the curves in flight rather than the whole map (a 256 × 256 map of
/// 1,000-point segments is about 4 GB of samples).
///
/// # Errors
///
/// [`FormatError::Malformed`] when the archive as a whole cannot be read
/// (not a zip, no curve, unreadable shared headers); errors of single
/// curves go to `f`.
pub fn read_each<T, F>(
    name: &str,
    bytes: &[u8],
    opts: &ReadOptions,
    f: F,
) -> Result<Vec<T>, FormatError>
where
    T: Send,
    F: Fn(Result<Curve, FormatError>) -> T + Sync,
{
    let zip = ZipArchive::new(Cursor::new(bytes)).map_err(|e| {
        FormatError::malformed(
            name,
            format!("the file looks truncated, or is not a JPK archive (its zip directory cannot be read: {e})"),
        )
    })?;
    let layout = Layout::scan(&zip, name)?;
    let mut arc = Archive {
        zip,
        name,
        scratch: Vec::new(),
    };

    let top = match layout.top {
        Some(i) => arc.props(i, "header.properties")?,
        None => Props::default(),
    };
    let shared = match layout.shared {
        Some(i) => Some(arc.props(i, "shared-data/header.properties")?),
        None => None,
    };
    let format = format_name(name, top.get("type"));
    let grid = Grid::from_top(&top);
    let file = FileCtx {
        opts,
        top: &top,
        shared: shared.as_ref(),
        grid: grid.as_ref(),
        indexed: layout.indexed,
    };
    let finish = |index: usize, result: Result<Curve, FormatError>| {
        f(result.map(|mut curve| {
            curve.source = name.to_string();
            curve.index = index;
            curve.meta.format = Some(format.clone());
            curve
        }))
    };

    let jobs: Vec<(u64, &CurveNode)> = layout.curves.iter().map(|(n, c)| (*n, c)).collect();
    if jobs.is_empty() {
        return Err(FormatError::malformed(
            name,
            "the archive holds no force curve",
        ));
    }
    let results: Vec<T> = if jobs.len() >= PARALLEL_MIN_CURVES {
        // Maps: curves are independent; each worker has its own reader.
        let zip = &arc.zip;
        jobs.par_iter()
            .enumerate()
            .map_init(
                || Archive {
                    zip: zip.clone(),
                    name,
                    scratch: Vec::new(),
                },
                |arc, (index, &(number, node))| finish(index, file.curve(arc, number, node)),
            )
            .collect()
    } else {
        jobs.iter()
            .enumerate()
            .map(|(index, &(number, node))| finish(index, file.curve(&mut arc, number, node)))
            .collect()
    };
    Ok(results)
}

/// What every curve of a file shares.
struct FileCtx<'a> {
    opts: &'a ReadOptions,
    top: &'a Props,
    shared: Option<&'a Props>,
    grid: Option<&'a Grid>,
    indexed: bool,
}

impl FileCtx<'_> {
    /// Reads curve `index/<number>/` (or the single curve).
    fn curve(
        &self,
        arc: &mut Archive<'_>,
        number: u64,
        node: &CurveNode,
    ) -> Result<Curve, FormatError> {
        let index_props = match (self.indexed, node.header) {
            (true, Some(i)) => Some(arc.props(i, &format!("index/{number}/header.properties"))?),
            (true, None) => Some(Props::default()),
            (false, _) => None,
        };
        let ctx = if self.indexed {
            format!("curve index/{number}")
        } else {
            "curve".to_string()
        };
        let layers = Layers {
            top: self.top,
            shared: self.shared,
            index: index_props.as_ref(),
        };
        read_curve(arc, &layers, node, self.opts, &ctx, self.grid)
    }
}

// ---------------------------------------------------------------------------
// Container layout
// ---------------------------------------------------------------------------

/// Entries of one segment: its header and its channels by name (sorted).
#[derive(Debug, Default)]
struct SegNode {
    header: Option<usize>,
    channels: BTreeMap<String, usize>,
}

/// Entries of one curve: its index header (indexed hierarchy) and segments.
#[derive(Debug, Default)]
struct CurveNode {
    header: Option<usize>,
    segments: BTreeMap<u64, SegNode>,
}

/// Where everything is in the archive (entry indices).
#[derive(Debug)]
struct Layout {
    top: Option<usize>,
    shared: Option<usize>,
    indexed: bool,
    curves: BTreeMap<u64, CurveNode>,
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
    fn scan<R: Read + std::io::Seek>(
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

/// The open archive plus the file name for errors.
struct Archive<'a> {
    zip: ZipArchive<Cursor<&'a [u8]>>,
    name: &'a str,
    /// Decompressed bytes of the last entry read (reused: one allocation
    /// per worker rather than one per entry).
    scratch: Vec<u8>,
}

impl Archive<'_> {
    /// Decompresses entry `index` into [`Archive::scratch`], reading at
    /// most `limit + 1` bytes (so that the caller can tell an over-long
    /// entry).
    fn read_entry(&mut self, index: usize, limit: u64, what: &str) -> Result<&[u8], FormatError> {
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
    fn props(&mut self, index: usize, what: &str) -> Result<Props, FormatError> {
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

/// The `format` metadata: from the suffix of `name`, else from `type`.
fn format_name(name: &str, kind: Option<&str>) -> String {
    let lower = name.to_ascii_lowercase();
    for suffix in ["jpk-force-map", "jpk-qi-data", "jpk-qi-series", "jpk-force"] {
        if lower.ends_with(&format!(".{suffix}")) {
            return suffix.to_string();
        }
    }
    match kind.map(str::trim) {
        Some("force-scan-map") => "jpk-force-map",
        Some("quantitative-imaging-map") => "jpk-qi-data",
        Some("quantitative-imaging-series") => "jpk-qi-series",
        _ => "jpk-force",
    }
    .to_string()
}

// ---------------------------------------------------------------------------
// Java .properties
// ---------------------------------------------------------------------------

/// One key/value pair: byte ranges into [`Props::text`].
#[derive(Debug, Clone, Copy)]
struct Entry {
    key: (usize, usize),
    value: (usize, usize),
}

/// A parsed Java `.properties` file: unescaped keys and values in one
/// string, entries sorted by key (last definition wins), looked up by
/// binary search.
#[derive(Debug, Default)]
struct Props {
    text: String,
    entries: Vec<Entry>,
}

fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\x0c')
}

fn is_eol(b: u8) -> bool {
    b == b'\n' || b == b'\r'
}

/// First index at or after `i` that is not blank.
fn skip_ws(src: &[u8], i: usize) -> usize {
    i + src
        .get(i..)
        .map_or(0, |s| s.iter().take_while(|&&b| is_ws(b)).count())
}

/// Index of the line terminator at or after `i` (or the end of input).
fn line_end(src: &[u8], i: usize) -> usize {
    src.get(i..)
        .and_then(|s| s.iter().position(|&b| is_eol(b)))
        .map_or(src.len(), |p| i + p)
}

/// Index just past the line terminator at `i` (`\n`, `\r` or `\r\n`).
fn skip_eol(src: &[u8], i: usize) -> usize {
    match src.get(i) {
        Some(b'\r') if src.get(i + 1) == Some(&b'\n') => i + 2,
        Some(b'\r' | b'\n') => i + 1,
        _ => i,
    }
}

/// True when a natural line ends in an odd number of backslashes.
fn continues(line: &[u8]) -> bool {
    line.iter().rev().take_while(|&&b| b == b'\\').count() % 2 == 1
}

/// The next logical line (continuations joined, leading blanks removed),
/// skipping blank and comment lines; `None` at the end of input.
fn next_logical_line<'s>(
    src: &'s [u8],
    pos: &mut usize,
    joined: &'s mut Vec<u8>,
) -> Option<&'s [u8]> {
    loop {
        let start = skip_ws(src, *pos);
        let first = *src.get(start)?;
        let end = line_end(src, start);
        *pos = skip_eol(src, end);
        if is_eol(first) || first == b'#' || first == b'!' {
            continue;
        }
        let natural = src.get(start..end).unwrap_or_default();
        if !continues(natural) {
            return Some(natural);
        }
        joined.clear();
        let mut piece = natural;
        loop {
            joined.extend_from_slice(
                piece
                    .get(..piece.len().saturating_sub(1))
                    .unwrap_or_default(),
            );
            let next = skip_ws(src, *pos);
            if next >= src.len() {
                return Some(&**joined);
            }
            let next_end = line_end(src, next);
            *pos = skip_eol(src, next_end);
            piece = src.get(next..next_end).unwrap_or_default();
            if !continues(piece) {
                joined.extend_from_slice(piece);
                return Some(&**joined);
            }
        }
    }
}

fn hex4(digits: Option<&[u8]>) -> Option<u32> {
    let digits = digits?;
    let mut v = 0u32;
    for &d in digits {
        v = v * 16 + char::from(d).to_digit(16)?;
    }
    Some(v)
}

/// Appends `src` to `out`, resolving Java escapes (`\t \n \r \f \uXXXX`,
/// `\x` → `x`); bytes are ISO-8859-1.
fn unescape(src: &[u8], out: &mut String) {
    let mut i = 0;
    while let Some(rest) = src.get(i..).filter(|r| !r.is_empty()) {
        // Plain ASCII runs are copied whole.
        let run = rest
            .iter()
            .take_while(|&&b| b != b'\\' && b.is_ascii())
            .count();
        if run > 0 {
            if let Some(Ok(plain)) = rest.get(..run).map(std::str::from_utf8) {
                out.push_str(plain);
            }
            i += run;
            continue;
        }
        let Some(&c) = rest.first() else {
            break;
        };
        i += 1;
        if c != b'\\' {
            out.push(char::from(c));
            continue;
        }
        let Some(&e) = src.get(i) else {
            break;
        };
        i += 1;
        match e {
            b't' => out.push('\t'),
            b'n' => out.push('\n'),
            b'r' => out.push('\r'),
            b'f' => out.push('\x0c'),
            b'u' => match hex4(src.get(i..i + 4)) {
                Some(hi) => {
                    i += 4;
                    if (0xD800..0xDC00).contains(&hi)
                        && src.get(i) == Some(&b'\\')
                        && src.get(i + 1) == Some(&b'u')
                    {
                        if let Some(lo) =
                            hex4(src.get(i + 2..i + 6)).filter(|lo| (0xDC00..0xE000).contains(lo))
                        {
                            i += 6;
                            let cp = 0x10000 + ((hi - 0xD800) << 10) + (lo - 0xDC00);
                            out.push(char::from_u32(cp).unwrap_or('\u{FFFD}'));
                            continue;
                        }
                    }
                    out.push(char::from_u32(hi).unwrap_or('\u{FFFD}'));
                }
                None => out.push('u'),
            },
            other => out.push(char::from(other)),
        }
    }
}

impl Props {
    /// Parses the bytes of a `.properties` file (ISO-8859-1, Java syntax).
    fn parse(src: &[u8]) -> Props {
        let mut props = Props {
            text: String::with_capacity(src.len()),
            entries: Vec::with_capacity(src.len() / 48),
        };
        let mut joined = Vec::new();
        let mut pos = 0;
        while let Some(line) = next_logical_line(src, &mut pos, &mut joined) {
            props.push_line(line);
        }
        props.finish();
        props
    }

    /// Splits a logical line into key and value (Java rules) and stores them.
    fn push_line(&mut self, line: &[u8]) {
        let mut key_len = line.len();
        let mut value_start = line.len();
        let mut has_sep = false;
        let mut backslash = false;
        for (i, &c) in line.iter().enumerate() {
            if !backslash && (c == b'=' || c == b':') {
                key_len = i;
                value_start = i + 1;
                has_sep = true;
                break;
            }
            if !backslash && is_ws(c) {
                key_len = i;
                value_start = i + 1;
                break;
            }
            backslash = c == b'\\' && !backslash;
        }
        while let Some(&c) = line.get(value_start) {
            if is_ws(c) {
                value_start += 1;
            } else if !has_sep && (c == b'=' || c == b':') {
                has_sep = true;
                value_start += 1;
            } else {
                break;
            }
        }
        let k0 = self.text.len();
        unescape(line.get(..key_len).unwrap_or_default(), &mut self.text);
        let k1 = self.text.len();
        unescape(line.get(value_start..).unwrap_or_default(), &mut self.text);
        let v1 = self.text.len();
        self.entries.push(Entry {
            key: (k0, k1),
            value: (k1, v1),
        });
    }

    /// Sorts the entries by key, keeping the last definition of a key.
    fn finish(&mut self) {
        let text = &self.text;
        let slice = |r: (usize, usize)| text.get(r.0..r.1).unwrap_or_default();
        self.entries.sort_by(|a, b| slice(a.key).cmp(slice(b.key)));
        let mut kept: Vec<Entry> = Vec::with_capacity(self.entries.len());
        for e in self.entries.drain(..) {
            match kept.last_mut() {
                Some(last) if slice(last.key) == slice(e.key) => *last = e,
                _ => kept.push(e),
            }
        }
        self.entries = kept;
    }

    fn slice(&self, r: (usize, usize)) -> &str {
        self.text.get(r.0..r.1).unwrap_or_default()
    }

    /// The value of `key`, as written (not NaN-filtered).
    fn get(&self, key: &str) -> Option<&str> {
        let i = self
            .entries
            .binary_search_by(|e| self.slice(e.key).cmp(key))
            .ok()?;
        self.entries.get(i).map(|e| self.slice(e.value))
    }

    /// The value of the key made of `parts` concatenated (no allocation).
    fn get_parts(&self, parts: &[&str]) -> Option<&str> {
        let i = self
            .entries
            .binary_search_by(|e| cmp_parts(self.slice(e.key).as_bytes(), parts))
            .ok()?;
        self.entries.get(i).map(|e| self.slice(e.value))
    }

    /// All pairs, sorted by key.
    fn iter(&self) -> impl Iterator<Item = (&str, &str)> {
        self.entries
            .iter()
            .map(move |e| (self.slice(e.key), self.slice(e.value)))
    }
}

/// Compares `key` with the concatenation of `parts`, part by part.
fn cmp_parts(key: &[u8], parts: &[&str]) -> std::cmp::Ordering {
    use std::cmp::Ordering;
    let mut rest = key;
    for part in parts {
        let part = part.as_bytes();
        let n = rest.len().min(part.len());
        let (head, tail) = rest.split_at(n);
        match head.cmp(part.get(..n).unwrap_or_default()) {
            Ordering::Equal if n < part.len() => return Ordering::Less,
            Ordering::Equal => rest = tail,
            other => return other,
        }
    }
    if rest.is_empty() {
        Ordering::Equal
    } else {
        Ordering::Greater
    }
}

/// A value as a number; NaN (and non-numbers) are `None`.
fn parse_f64(s: &str) -> Option<f64> {
    s.trim().parse::<f64>().ok().filter(|v| !v.is_nan())
}

/// True when a value parses as a float NaN (such keys count as absent).
fn is_nan_value(s: &str) -> bool {
    let t = s.trim();
    t.len() <= 4 && t.parse::<f64>().is_ok_and(f64::is_nan)
}

// ---------------------------------------------------------------------------
// Merged properties of a (curve, segment)
// ---------------------------------------------------------------------------

/// Property files shared by every segment of a curve.
struct Layers<'a> {
    top: &'a Props,
    shared: Option<&'a Props>,
    /// `index/N/header.properties` (indexed hierarchy only; for the single
    /// hierarchy the top-level header plays this role).
    index: Option<&'a Props>,
}

/// The merged view of one (curve, segment), without copying: lookups go
/// top-level header → shared-data substitution → segment header → index
/// header, and NaN values count as absent.
struct View<'a> {
    top: &'a Props,
    shared: Option<&'a Props>,
    seg: &'a Props,
    index: Option<&'a Props>,
    /// `(head, mediator, value)` of every `head.mediator.*=value` key,
    /// longest head first.
    mediators: Vec<(&'a str, &'a str, &'a str)>,
}

impl<'a> View<'a> {
    fn new(layers: &Layers<'a>, seg: &'a Props) -> View<'a> {
        let mut mediators: Vec<(&'a str, &'a str, &'a str)> = Vec::new();
        if layers.shared.is_some() {
            for props in layers.index.into_iter().chain(std::iter::once(seg)) {
                for (key, value) in props.iter() {
                    let Some(stem) = key.strip_suffix(".*") else {
                        continue;
                    };
                    let Some((head, mediator)) = stem.rsplit_once('.') else {
                        continue;
                    };
                    let value = value.trim();
                    match mediators
                        .iter_mut()
                        .find(|m| m.0 == head && m.1 == mediator)
                    {
                        Some(m) => m.2 = value,
                        None => mediators.push((head, mediator, value)),
                    }
                }
            }
            mediators.sort_by_key(|m| std::cmp::Reverse(m.0.len()));
        }
        View {
            top: layers.top,
            shared: layers.shared,
            seg,
            index: layers.index,
            mediators,
        }
    }

    fn raw(&self, key: &str) -> Option<&'a str> {
        if let Some(v) = self.top.get(key) {
            return Some(v);
        }
        if let Some(shared) = self.shared {
            for &(head, mediator, value) in &self.mediators {
                let Some(rest) = key.strip_prefix(head).and_then(|r| r.strip_prefix('.')) else {
                    continue;
                };
                if let Some(v) = shared.get_parts(&[mediator, ".", value, ".", rest]) {
                    return Some(v);
                }
            }
        }
        self.seg
            .get(key)
            .or_else(|| self.index.and_then(|p| p.get(key)))
    }

    /// The merged value of `key` (NaN values count as absent).
    fn get(&self, key: &str) -> Option<&'a str> {
        self.raw(key).filter(|v| !is_nan_value(v))
    }

    /// The merged value of `key` as a number.
    fn get_f64(&self, key: &str) -> Option<f64> {
        self.raw(key).and_then(parse_f64)
    }

    /// First non-empty `<type>.<suffix>` over the known series/map types.
    fn typed(&self, suffix: &str) -> Option<&'a str> {
        TYPES
            .iter()
            .filter_map(|t| self.get(&format!("{t}.{suffix}")))
            .map(str::trim)
            .find(|v| !v.is_empty())
    }

    fn typed_f64(&self, suffix: &str) -> Option<f64> {
        TYPES
            .iter()
            .find_map(|t| self.get_f64(&format!("{t}.{suffix}")))
    }
}

// ---------------------------------------------------------------------------
// Channel decoding and conversion
// ---------------------------------------------------------------------------

/// Raw sample encodings (all big-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Enc {
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Enc {
    fn size(self) -> usize {
        match self {
            Enc::I16 | Enc::U16 => 2,
            Enc::I32 | Enc::U32 | Enc::F32 => 4,
            Enc::I64 | Enc::U64 | Enc::F64 => 8,
        }
    }
}

/// The affine steps `v = m·v + o` from raw value to target unit, in order
/// of application (encoder first).
#[derive(Debug, Clone, Copy)]
struct Steps {
    steps: [(f64, f64); MAX_STEPS],
    len: usize,
}

impl Steps {
    fn new() -> Steps {
        Steps {
            steps: [(1.0, 0.0); MAX_STEPS],
            len: 0,
        }
    }

    fn as_slice(&self) -> &[(f64, f64)] {
        self.steps.get(..self.len).unwrap_or_default()
    }

    fn push(&mut self, m: f64, o: f64) -> bool {
        match self.steps.get_mut(self.len) {
            Some(slot) => {
                *slot = (m, o);
                self.len += 1;
                true
            }
            None => false,
        }
    }

    #[inline]
    fn apply(&self, raw: f64) -> f64 {
        self.as_slice().iter().fold(raw, |v, &(m, o)| v * m + o)
    }
}

/// Decodes big-endian samples and converts each through `steps`.
fn decode(data: &[u8], enc: Enc, steps: &Steps) -> Vec<f64> {
    fn go<const N: usize>(data: &[u8], steps: &Steps, f: impl Fn([u8; N]) -> f64) -> Vec<f64> {
        data.chunks_exact(N)
            .map(|c| steps.apply(f(c.try_into().unwrap_or([0; N]))))
            .collect()
    }
    match enc {
        Enc::I16 => go(data, steps, |b| f64::from(i16::from_be_bytes(b))),
        Enc::U16 => go(data, steps, |b| f64::from(u16::from_be_bytes(b))),
        Enc::I32 => go(data, steps, |b| f64::from(i32::from_be_bytes(b))),
        Enc::U32 => go(data, steps, |b| f64::from(u32::from_be_bytes(b))),
        Enc::I64 => go(data, steps, |b| i64::from_be_bytes(b) as f64),
        Enc::U64 => go(data, steps, |b| u64::from_be_bytes(b) as f64),
        Enc::F32 => go(data, steps, |b| f64::from(f32::from_be_bytes(b))),
        Enc::F64 => go(data, steps, f64::from_be_bytes),
    }
}

/// Context for error messages and overrides while converting a channel.
struct Conv<'v, 'a> {
    view: &'v View<'a>,
    name: &'v str,
    ctx: &'v str,
    opts: &'v ReadOptions,
}

impl Conv<'_, '_> {
    fn bad(&self, ch: &str, reason: impl std::fmt::Display) -> FormatError {
        FormatError::malformed(self.name, format!("{}: channel {ch}: {reason}", self.ctx))
    }

    /// `channel.<ch>.data.<suffix>`, else `channel.<ch>.<suffix>` (the shared
    /// `lcd-info.N.*` keys map to the latter).
    fn channel_key(&self, ch: &str, suffix: &str) -> Option<&str> {
        self.view
            .get(&format!("channel.{ch}.data.{suffix}"))
            .or_else(|| self.view.get(&format!("channel.{ch}.{suffix}")))
    }

    /// Raw encoding and encoder scaling of channel `ch`.
    fn encoder(&self, ch: &str) -> Result<(Enc, Option<(f64, f64)>), FormatError> {
        let scaling = |s: &Self| -> Option<(f64, f64)> {
            let m = s
                .channel_key(ch, "encoder.scaling.multiplier")
                .and_then(parse_f64)?;
            let o = s
                .channel_key(ch, "encoder.scaling.offset")
                .and_then(parse_f64)?;
            Some((m, o))
        };
        let float = |enc: Enc| -> Result<(Enc, Option<(f64, f64)>), FormatError> {
            Ok((enc, scaling(self)))
        };
        match self.channel_key(ch, "encoder.type").map(str::trim) {
            Some(t) => {
                let enc = match t {
                    "signedshort" => Enc::I16,
                    "unsignedshort" => Enc::U16,
                    "signedinteger" => Enc::I32,
                    "unsignedinteger" => Enc::U32,
                    "signedlong" => Enc::I64,
                    "unsignedlong" => Enc::U64,
                    "float" | "signedfloat" | "float-data" => return float(Enc::F32),
                    "double" | "signeddouble" | "double-data" => return float(Enc::F64),
                    other => {
                        return Err(self.bad(ch, format!("unsupported encoder type {other:?}")))
                    }
                };
                match scaling(self) {
                    Some(s) => Ok((enc, Some(s))),
                    None => Err(self.bad(ch, "encoder scaling multiplier/offset missing")),
                }
            }
            None => match self.channel_key(ch, "type").map(str::trim) {
                Some("float-data" | "float") => float(Enc::F32),
                Some("double-data" | "double") => float(Enc::F64),
                Some(other) => Err(self.bad(ch, format!("no encoder for data type {other:?}"))),
                None => Err(self.bad(ch, "no encoder type")),
            },
        }
    }

    /// The conversion steps from the base slot to `target`, in order of
    /// application.
    fn chain(&self, ch: &str, target: &str, steps: &mut Steps) -> Result<(), FormatError> {
        let conv = format!("channel.{ch}.conversion-set");
        let base = self
            .view
            .get(&format!("{conv}.conversions.base"))
            .map(str::trim)
            .ok_or_else(|| self.bad(ch, "no conversion-set.conversions.base"))?;
        let mut collected: Vec<(f64, f64)> = Vec::new();
        let mut slot = target.to_string();
        while slot != base {
            if collected.len() >= MAX_STEPS - 1 {
                return Err(self.bad(
                    ch,
                    format!("conversion chain to slot {target:?} too long or cyclic"),
                ));
            }
            let overridden = match (ch, slot.as_str()) {
                (FORCE_CHANNEL, "force") => self.opts.spring_constant.map(|k| (k, "distance")),
                (FORCE_CHANNEL, "distance") => self.opts.sensitivity.map(|s| (s, "volts")),
                _ => None,
            };
            let next = match overridden {
                Some((m, next)) => {
                    collected.push((m, 0.0));
                    next.to_string()
                }
                None => {
                    let key = |what: &str| format!("{conv}.conversion.{slot}.{what}");
                    let m = self
                        .view
                        .get_f64(&key("scaling.multiplier"))
                        .ok_or_else(|| {
                            self.bad(
                                ch,
                                format!("conversion slot {slot:?} has no scaling multiplier"),
                            )
                        })?;
                    let o = self.view.get_f64(&key("scaling.offset")).ok_or_else(|| {
                        self.bad(
                            ch,
                            format!("conversion slot {slot:?} has no scaling offset"),
                        )
                    })?;
                    collected.push((m, o));
                    self.view
                        .get(&key("base-calibration-slot"))
                        .map(|s| s.trim().to_string())
                        .ok_or_else(|| {
                            self.bad(
                                ch,
                                format!("conversion slot {slot:?} has no base-calibration-slot"),
                            )
                        })?
                }
            };
            slot = next;
        }
        for &(m, o) in collected.iter().rev() {
            if !steps.push(m, o) {
                return Err(self.bad(ch, "conversion chain too long"));
            }
        }
        Ok(())
    }

    /// Decodes channel `ch` (archive entry `entry`) into slot `target`,
    /// expecting the channel's `num-points` samples, else `segment_points`
    /// (else as many as the entry holds).
    fn column(
        &self,
        arc: &mut Archive<'_>,
        ch: &str,
        entry: usize,
        target: &str,
        segment_points: Option<usize>,
    ) -> Result<Vec<f64>, FormatError> {
        let (enc, scaling) = self.encoder(ch)?;
        let mut steps = Steps::new();
        if let Some((m, o)) = scaling {
            steps.push(m, o);
        }
        self.chain(ch, target, &mut steps)?;
        let points = match self.channel_key(ch, "num-points") {
            Some(v) => {
                Some(count(v).ok_or_else(|| self.bad(ch, format!("invalid num-points {v:?}")))?)
            }
            None => segment_points,
        };
        let what = format!("{}: channel {ch}", self.ctx);
        let data = match points {
            Some(n) => {
                let bytes = n
                    .checked_mul(enc.size())
                    .ok_or_else(|| self.bad(ch, format!("num-points {n} too large")))?;
                let data = arc.read_entry(entry, bytes as u64, &what)?;
                if data.len() != bytes {
                    let found = if data.len() > bytes {
                        "more".to_string()
                    } else {
                        format!("{} bytes", data.len())
                    };
                    return Err(self.bad(
                        ch,
                        format!("expected {n} samples ({bytes} bytes), found {found}"),
                    ));
                }
                data
            }
            None => {
                let data = arc.read_entry(entry, u64::MAX - 1, &what)?;
                if data.len() % enc.size() != 0 {
                    return Err(self.bad(
                        ch,
                        format!(
                            "{} bytes is not a whole number of {}-byte samples",
                            data.len(),
                            enc.size()
                        ),
                    ));
                }
                data
            }
        };
        Ok(decode(data, enc, &steps))
    }
}

/// A sample count from a property value (`2000`, `2000.0`).
fn count(v: &str) -> Option<usize> {
    let x = parse_f64(v)?;
    if x >= 0.0 && x.fract() == 0.0 && x < 9.0e15 {
        Some(x as usize)
    } else {
        None
    }
}

// ---------------------------------------------------------------------------
// Segments and curves
// ---------------------------------------------------------------------------

/// Per-segment facts the curve metadata needs.
#[derive(Debug, Clone)]
struct SegInfo {
    kind: SegmentKind,
    /// Actual duration in s.
    duration: f64,
    /// Number of samples.
    points: usize,
    /// Planned duration (`settings.segment-settings.duration`) in s.
    planned_duration: Option<f64>,
    z_start: Option<f64>,
    z_end: Option<f64>,
    setpoint_volts: Option<f64>,
    time_stamp: Option<String>,
    spring_constant: Option<f64>,
    sensitivity: Option<f64>,
}

/// `linspace(t0, t0 + duration, n, endpoint=False)` as numpy computes it.
fn time_column(t0: f64, duration: f64, n: usize) -> Vec<f64> {
    let stop = t0 + duration;
    let step = (stop - t0) / n as f64;
    (0..n).map(|i| i as f64 * step + t0).collect()
}

fn read_segment(
    arc: &mut Archive<'_>,
    view: &View<'_>,
    node: &SegNode,
    opts: &ReadOptions,
    t0: f64,
    ctx: &str,
) -> Result<(Segment, SegInfo), FormatError> {
    let name = arc.name;
    let bad = |reason: String| FormatError::malformed(name, format!("{ctx}: {reason}"));
    let style = view
        .get("force-segment-header.settings.style")
        .or_else(|| view.get("force-segment-header.settings.segment-settings.style"))
        .map(str::trim);
    let kind = match style {
        Some("extend") => SegmentKind::Approach,
        Some("retract") => SegmentKind::Retract,
        Some("pause") => SegmentKind::Pause,
        // Microrheology protocols oscillate the tip about a held position
        // between approach and retract: a held segment for the fitting
        // (the approach and the retract are as in any curve). Its
        // frequency and amplitude are not kept yet (the data model has no
        // named segments).
        Some("modulation") => SegmentKind::Pause,
        Some(other) => return Err(bad(format!("unknown segment style {other:?}"))),
        None => return Err(bad("no force-segment-header.settings.style".into())),
    };
    let planned_duration = view.get_f64("force-segment-header.settings.segment-settings.duration");
    let duration = view
        .get_f64("force-segment-header.duration")
        .or(planned_duration)
        .ok_or_else(|| bad("no force-segment-header.duration".into()))?;
    if !duration.is_finite() {
        return Err(bad(format!("non-finite duration {duration}")));
    }
    let segment_points = match view.get("force-segment-header.num-points") {
        Some(v) => Some(count(v).ok_or_else(|| bad(format!("invalid num-points {v:?}")))?),
        None => None,
    };
    let sensitivity = opts.sensitivity.or_else(|| {
        view.get_f64("channel.vDeflection.conversion-set.conversion.distance.scaling.multiplier")
    });
    let spring_constant = opts.spring_constant.or_else(|| {
        view.get_f64("channel.vDeflection.conversion-set.conversion.force.scaling.multiplier")
    });

    let conv = Conv {
        view,
        name,
        ctx,
        opts,
    };
    let mut seg = Segment::new(kind);
    match node.channels.get(FORCE_CHANNEL) {
        Some(&entry) => {
            if sensitivity.is_none() {
                return Err(missing(name, "sensitivity", "--sensitivity"));
            }
            if spring_constant.is_none() {
                return Err(missing(name, "spring constant", "--spring-constant"));
            }
            seg.force = conv.column(arc, FORCE_CHANNEL, entry, "force", segment_points)?;
        }
        None if segment_points == Some(0) => {}
        None => return Err(bad(format!("no {FORCE_CHANNEL} channel"))),
    }
    let first_of = |names: &[&str]| {
        node.channels
            .iter()
            .find(|(ch, _)| names.contains(&ch.as_str()))
            .map(|(ch, &i)| (ch.clone(), i))
    };
    if let Some((ch, entry)) = first_of(&MEASURED_CHANNELS) {
        seg.height_measured = conv.column(arc, &ch, entry, "nominal", segment_points)?;
    }
    if let Some((ch, entry)) = first_of(&PIEZO_CHANNELS) {
        seg.height_piezo = conv.column(arc, &ch, entry, "calibrated", segment_points)?;
    }
    if seg.height_measured.is_empty() && seg.height_piezo.is_empty() && segment_points != Some(0) {
        return Err(bad(format!(
            "no height channel (one of {} or {})",
            MEASURED_CHANNELS.join(", "),
            PIEZO_CHANNELS.join(", ")
        )));
    }
    let n = segment_points.unwrap_or(seg.force.len());
    for (what, col) in [
        ("force (vDeflection)", &seg.force),
        ("height (measured)", &seg.height_measured),
        ("height (piezo)", &seg.height_piezo),
    ] {
        if !col.is_empty() && col.len() != n {
            return Err(bad(format!(
                "inconsistent lengths: {what} has {} samples, the segment {n}",
                col.len()
            )));
        }
    }
    seg.time = time_column(t0, duration, n);
    let info = SegInfo {
        kind,
        duration,
        points: n,
        planned_duration,
        z_start: view.get_f64("force-segment-header.settings.segment-settings.z-start"),
        z_end: view.get_f64("force-segment-header.settings.segment-settings.z-end"),
        setpoint_volts: view.get_f64("force-segment-header.settings.segment-settings.setpoint"),
        time_stamp: view
            .get("force-segment-header.time-stamp")
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty()),
        spring_constant,
        sensitivity,
    };
    Ok((seg, info))
}

fn missing(name: &str, what: &str, flag: &str) -> FormatError {
    FormatError::MissingMetadata {
        path: name.to_string(),
        what: what.to_string(),
        flag: flag.to_string(),
    }
}

/// Map grid from the top-level header: `<type>.position-pattern.grid.*`.
#[derive(Debug, Clone, Copy)]
struct Grid {
    ilength: u64,
    jlength: u64,
    back_and_forth: bool,
    /// `(xcenter, ycenter, ulength, vlength)` in m, for the position fallback.
    geometry: Option<(f64, f64, f64, f64)>,
}

impl Grid {
    fn from_top(top: &Props) -> Option<Grid> {
        TYPES.iter().find_map(|&t| {
            let f = |k: &str| {
                top.get_parts(&[t, ".position-pattern.", k])
                    .and_then(parse_f64)
            };
            let shape = |k: &str| {
                f(k).filter(|v| *v >= 1.0 && v.fract() == 0.0 && *v <= f64::from(u32::MAX))
                    .map(|v| v as u64)
            };
            let ilength = shape("grid.ilength")?;
            let jlength = shape("grid.jlength")?;
            let back_and_forth = top
                .get_parts(&[t, ".position-pattern.back-and-forth"])
                .is_some_and(|v| v.trim() == "true");
            let geometry = match (
                f("grid.xcenter"),
                f("grid.ycenter"),
                f("grid.ulength"),
                f("grid.vlength"),
            ) {
                (Some(x), Some(y), Some(u), Some(v)) => Some((x, y, u, v)),
                _ => None,
            };
            Some(Grid {
                ilength,
                jlength,
                back_and_forth,
                geometry,
            })
        })
    }

    /// Grid (column, row) of a curve, from its position index (row-major,
    /// odd rows reversed when scanning back and forth), else from its
    /// position (nearest pixel centre).
    fn index(
        &self,
        position_index: Option<f64>,
        x: Option<f64>,
        y: Option<f64>,
    ) -> Option<(u32, u32)> {
        if let Some(p) = position_index.filter(|p| *p >= 0.0 && p.fract() == 0.0 && *p < 9.0e15) {
            let p = p as u64;
            let row = p / self.ilength;
            let mut col = p % self.ilength;
            if self.back_and_forth && row % 2 == 1 {
                col = self.ilength - 1 - col;
            }
            if row < self.jlength {
                return Some((u32::try_from(col).ok()?, u32::try_from(row).ok()?));
            }
        }
        let (xc, yc, ul, vl) = self.geometry?;
        let nearest = |pos: f64, center: f64, size: f64, n: u64| -> Option<u32> {
            let step = size / n as f64;
            let f = ((pos - (center - size / 2.0)) / step - 0.5).round();
            if !f.is_finite() {
                return None;
            }
            u32::try_from(f.clamp(0.0, (n - 1) as f64) as u64).ok()
        };
        Some((
            nearest(x?, xc, ul, self.ilength)?,
            nearest(y?, yc, vl, self.jlength)?,
        ))
    }
}

fn read_curve(
    arc: &mut Archive<'_>,
    layers: &Layers<'_>,
    node: &CurveNode,
    opts: &ReadOptions,
    ctx: &str,
    grid: Option<&Grid>,
) -> Result<Curve, FormatError> {
    let name = arc.name;
    let mut segments = Vec::new();
    let mut infos: Vec<SegInfo> = Vec::new();
    let mut meta = Metadata::default();
    let mut position_index = None;
    let mut t0 = 0.0;
    for s in 0u64.. {
        let Some(seg_node) = node.segments.get(&s) else {
            break;
        };
        let seg_ctx = format!("{ctx}, segment {s}");
        let header = seg_node.header.ok_or_else(|| {
            FormatError::malformed(name, format!("{seg_ctx}: no segment-header.properties"))
        })?;
        let seg_props = arc.props(header, &format!("{seg_ctx}: segment-header.properties"))?;
        let view = View::new(layers, &seg_props);
        if s == 0 {
            meta.position_x = view.typed_f64("header.position.x");
            meta.position_y = view.typed_f64("header.position.y");
            meta.instrument = view.typed("description.instrument").map(str::to_string);
            meta.software = view
                .typed("description.source-software")
                .map(str::to_string);
            position_index = view.typed_f64("header.position-index");
        }
        let (seg, info) = read_segment(arc, &view, seg_node, opts, t0, &seg_ctx)?;
        t0 += info.duration;
        segments.push(seg);
        infos.push(info);
    }
    if segments.is_empty() {
        return Err(FormatError::malformed(name, format!("{ctx}: no segment 0")));
    }
    let appr = infos.iter().find(|i| i.kind == SegmentKind::Approach);
    let retr = infos.iter().find(|i| i.kind == SegmentKind::Retract);
    let main = appr.or(infos.first());
    meta.spring_constant = main.and_then(|i| i.spring_constant);
    meta.sensitivity = main.and_then(|i| i.sensitivity);
    let speed = |i: &SegInfo| {
        let d = i.planned_duration.unwrap_or(i.duration);
        let v = (i.z_start? - i.z_end?).abs() / d;
        (v.is_finite() && d > 0.0).then_some(v)
    };
    meta.speed_approach = appr.and_then(speed);
    meta.speed_retract = retr.and_then(speed);
    meta.sampling_rate = appr.and_then(|i| {
        let r = i.points as f64 / i.duration;
        (r.is_finite() && i.duration > 0.0).then_some(r)
    });
    meta.setpoint =
        appr.and_then(|i| Some(i.setpoint_volts? * meta.spring_constant? * meta.sensitivity?));
    meta.date = main.and_then(|i| i.time_stamp.clone());
    meta.grid_index = grid.and_then(|g| g.index(position_index, meta.position_x, meta.position_y));
    Ok(Curve {
        source: String::new(),
        index: 0,
        segments,
        meta,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A file shipped in the repository's `tests/data/`.
    fn data_file(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data")
            .join(name)
    }

    /// A file of the shared real-data set, or `None` (test skipped).
    fn real_file(name: &str) -> Option<PathBuf> {
        let found = crate::formats::test_support::data_dir()
            .map(|d| d.join(name))
            .filter(|p| p.exists());
        if found.is_none() {
            crate::testing::skip(
                "jpk unit tests",
                &format!("shared data file {name:?} not found"),
            );
        }
        found
    }

    fn load(path: &std::path::Path, opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
        let bytes = std::fs::read(path).expect("readable test file");
        read(&path.display().to_string(), &bytes, opts)
    }

    fn load_ok(path: &std::path::Path) -> Vec<Curve> {
        load(path, &ReadOptions::default()).expect("file loads")
    }

    #[track_caller]
    fn close(actual: f64, expected: f64, rtol: f64) {
        assert!(
            (actual - expected).abs() <= rtol * expected.abs(),
            "{actual:e} != {expected:e} (rtol {rtol:e}, rel. err {:e})",
            ((actual - expected) / expected).abs()
        );
    }

    fn seg(c: &Curve, kind: SegmentKind) -> &Segment {
        c.segment(kind).expect("segment present")
    }

    fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len() as f64
    }

    #[test]
    fn properties_syntax() {
        let src = b"# comment\n! other\n  a = 1\nb:2\r\nc 3\r\nt=2016-03-31 17\\:51\\:14.543 +0200\n\
                    long=one \\\n    two\nmu=\\u00B5m\nempty=\n dup=1\ndup=2\nlatin=\xb5\nesc\\=key=v\\tx\n";
        let p = Props::parse(src);
        assert_eq!(p.get("a"), Some("1"));
        assert_eq!(p.get("b"), Some("2"));
        assert_eq!(p.get("c"), Some("3"));
        assert_eq!(p.get("t"), Some("2016-03-31 17:51:14.543 +0200"));
        assert_eq!(p.get("long"), Some("one two"));
        assert_eq!(p.get("mu"), Some("\u{b5}m"));
        assert_eq!(p.get("empty"), Some(""));
        assert_eq!(p.get("dup"), Some("2"));
        assert_eq!(p.get("latin"), Some("\u{b5}"));
        assert_eq!(p.get("esc=key"), Some("v\tx"));
        assert_eq!(p.get_parts(&["d", "up"]), Some("2"));
        assert_eq!(p.get_parts(&["", "lo", "ng"]), Some("one two"));
        assert_eq!(p.get_parts(&["du", "pp"]), None);
        assert_eq!(p.get_parts(&["d"]), None);
        for (key, parts) in [
            ("abc", ["ab", "c"]),
            ("abd", ["ab", "c"]),
            ("ab", ["ab", "c"]),
            ("abcd", ["ab", "c"]),
        ] {
            let joined = parts.concat();
            assert_eq!(
                cmp_parts(key.as_bytes(), &parts),
                key.cmp(joined.as_str()),
                "{key}"
            );
        }
        assert_eq!(p.get("# comment"), None);
        assert_eq!(p.get("missing"), None);
    }

    #[test]
    fn spot3_pins() {
        let curves = load_ok(&data_file("fmt-jpk-fd_spot3-0192.jpk-force"));
        assert_eq!(curves.len(), 1);
        let c = &curves[0];
        assert_eq!(c.index, 0);
        assert_eq!(c.segments.len(), 2);
        let (a, r) = (seg(c, SegmentKind::Approach), seg(c, SegmentKind::Retract));
        assert_eq!(c.segments[0].kind, SegmentKind::Approach);
        assert_eq!(c.segments[1].kind, SegmentKind::Retract);
        close(a.force[0], -5.145579192349918e-10, 1e-12);
        close(a.height_piezo[0], 2.878322343068329e-05, 1e-12);
        close(a.height_measured[0], 2.2815672438768612e-05, 1e-12);
        let k = c.meta.spring_constant.expect("k");
        close(k, 0.043493666407368466, 1e-12);
        close(
            c.meta.sensitivity.expect("sens"),
            7.000143623002982e-8,
            1e-12,
        );
        // Tip position (nanite): height (measured) + force / k.
        close(
            a.height_measured[0] + a.force[0] / k,
            2.2803841798545836e-05,
            1e-12,
        );
        // Time: per-segment linspace, the retract starts at the approach duration.
        assert_eq!(a.time.len(), 2000);
        assert_eq!(r.time.len(), 2000);
        assert_eq!(a.time[0], 0.0);
        assert_eq!(r.time[0], 0.9999999999999998);
        close(a.time[100], 0.05, 1e-12);
        for s in [a, r] {
            assert_eq!(s.force.len(), s.time.len());
            assert_eq!(s.height_measured.len(), s.time.len());
            assert_eq!(s.height_piezo.len(), s.time.len());
            assert!(s.deflection.is_empty() && s.tip_position.is_empty());
        }
        // Values after the nanite .tab round trip ("{:.8g}").
        close(a.force[100], -4.853736717639109e-10, 1e-7);
        close(a.height_measured[100], 2.256791903750211e-05, 1e-7);
        // z range = ptp(height (piezo)).
        let all = c
            .segments
            .iter()
            .flat_map(|s| s.height_piezo.iter().copied());
        let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(v), h.max(v))
        });
        close(hi - lo, 4.280850000996709e-06, 1e-6);
        // Metadata.
        let m = &c.meta;
        close(m.sampling_rate.expect("rate"), 2000.0, 1e-12);
        close(m.speed_approach.expect("speed"), 5e-6, 1e-12);
        close(m.speed_retract.expect("speed"), 5e-6, 1e-12);
        close(m.setpoint.expect("setpoint"), 4.0e-9, 1e-9);
        close(m.position_x.expect("x"), -1.6666666666666667e-05, 1e-15);
        close(m.position_y.expect("y"), -1.6666666666666667e-05, 1e-15);
        assert_eq!(m.grid_index, None);
        assert_eq!(m.instrument.as_deref(), Some("A0042-CellHesion"));
        assert_eq!(m.software.as_deref(), Some("4.0.43"));
        assert_eq!(m.date.as_deref(), Some("2016-03-31 17:51:14.543 +0200"));
        assert_eq!(m.format.as_deref(), Some("jpk-force"));
        assert!(c.source.ends_with("fmt-jpk-fd_spot3-0192.jpk-force"));
    }

    #[test]
    fn spot3_raw_slots() {
        // The worked example: volts and nominal slots of `height`.
        let bytes = std::fs::read(data_file("fmt-jpk-fd_spot3-0192.jpk-force")).expect("file");
        let zip = ZipArchive::new(Cursor::new(bytes.as_slice())).expect("zip");
        let layout = Layout::scan(&zip, "spot3").expect("layout");
        let mut arc = Archive {
            zip,
            name: "spot3",
            scratch: Vec::new(),
        };
        let top = arc
            .props(layout.top.expect("top"), "top")
            .expect("top props");
        let node = &layout.curves[&0].segments[&0];
        let seg_props = arc
            .props(node.header.expect("header"), "seg")
            .expect("seg props");
        let layers = Layers {
            top: &top,
            shared: None,
            index: None,
        };
        let view = View::new(&layers, &seg_props);
        let opts = ReadOptions::default();
        let conv = Conv {
            view: &view,
            name: "spot3",
            ctx: "segment 0",
            opts: &opts,
        };
        let entry = node.channels["height"];
        let volts = conv
            .column(&mut arc, "height", entry, "volts", Some(2000))
            .expect("volts");
        close(volts[0], 50.4257202265844, 1e-12);
        let nominal = conv
            .column(&mut arc, "height", entry, "nominal", Some(2000))
            .expect("nominal");
        close(nominal[0], 4.9574279773415606e-05, 1e-12);
    }

    #[test]
    fn spot3_override_rescales_force() {
        let path = data_file("fmt-jpk-fd_spot3-0192.jpk-force");
        let base = load_ok(&path);
        let opts = ReadOptions {
            spring_constant: Some(0.1),
            sensitivity: Some(5e-8),
        };
        let over = load(&path, &opts).expect("loads");
        let (f0, f1) = (base[0].segments[0].force[0], over[0].segments[0].force[0]);
        close(
            f1,
            f0 / 0.043493666407368466 / 7.000143623002982e-8 * 0.1 * 5e-8,
            1e-12,
        );
        assert_eq!(over[0].meta.spring_constant, Some(0.1));
        assert_eq!(over[0].meta.sensitivity, Some(5e-8));
        assert_eq!(
            over[0].segments[0].height_piezo,
            base[0].segments[0].height_piezo
        );
    }

    #[test]
    fn map0d_pins() {
        let Some(path) = real_file("fmt-jpk-fd_map0d_extracted.jpk-force-map") else {
            return;
        };
        let curves = load_ok(&path);
        assert_eq!(curves.len(), 1);
        let a = seg(&curves[0], SegmentKind::Approach);
        close(a.force[0], -4.742686262385487e-10, 1e-12);
        close(a.height_measured[0], 7.055429689714916e-05, 1e-12);
        assert_eq!(curves[0].meta.format.as_deref(), Some("jpk-force-map"));
    }

    #[test]
    fn map2x2_pins() {
        let Some(path) = real_file("fmt-jpk-fd_map2x2_extracted.jpk-force-map") else {
            return;
        };
        let curves = load_ok(&path);
        assert_eq!(curves.len(), 4);
        assert_eq!(
            curves.iter().map(|c| c.index).collect::<Vec<_>>(),
            [0, 1, 2, 3]
        );
        let grid: Vec<_> = curves
            .iter()
            .map(|c| c.meta.grid_index.expect("grid"))
            .collect();
        assert_eq!(grid, [(0, 0), (9, 0), (9, 9), (0, 9)]);
        let c = &curves[2];
        let a = seg(c, SegmentKind::Approach);
        close(a.force[0], -5.854019294383471e-10, 1e-12);
        close(a.height_measured[0], 1.001727719556085e-4, 1e-12);
        // afmformats' curve "duration" (sum of the segment durations) = the
        // end of the retract time axis; the approach lasted 0.8114713216957606 s.
        let r = seg(c, SegmentKind::Retract);
        assert_eq!(r.time[0], 0.8114713216957606);
        let n = r.time.len();
        let step = (r.time[n - 1] - r.time[0]) / (n - 1) as f64;
        close(r.time[0] + n as f64 * step, 1.6089775561097257, 1e-12);
        assert_eq!(
            c.meta.instrument.as_deref(),
            Some("JPK00758-CellHesion-200")
        );
        assert_eq!(c.meta.software.as_deref(), Some("4.3.11"));
        // Force scales with the spring constant on override.
        for k in [0.01, 0.5] {
            let opts = ReadOptions {
                spring_constant: Some(k),
                sensitivity: None,
            };
            let over = load(&path, &opts).expect("loads");
            for (o, b) in over.iter().zip(&curves) {
                let kb = b.meta.spring_constant.expect("k");
                for (so, sb) in o.segments.iter().zip(&b.segments) {
                    for (fo, fb) in so.force.iter().zip(&sb.force).step_by(97) {
                        close(*fo, fb / kb * k, 1e-12);
                    }
                }
                assert_eq!(o.meta.spring_constant, Some(k));
            }
        }
    }

    #[test]
    fn qi_data_pins() {
        let Some(path) = real_file("fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data") else {
            return;
        };
        let curves = load_ok(&path);
        assert_eq!(curves.len(), 4);
        let a = seg(&curves[0], SegmentKind::Approach);
        close(a.force[0], -1.269014596090597e-10, 1e-12);
        close(a.height_measured[0], 4.716154783699957e-06, 1e-12);
        let grid: Vec<_> = curves
            .iter()
            .map(|c| c.meta.grid_index.expect("grid"))
            .collect();
        assert_eq!(grid, [(0, 0), (1, 0), (2, 0), (3, 0)]);
        for c in &curves {
            assert_eq!(c.meta.instrument.as_deref(), Some("JPK01496-H-18-0132"));
            assert_eq!(c.meta.software.as_deref(), Some("6.1.157"));
            assert_eq!(c.meta.format.as_deref(), Some("jpk-qi-data"));
        }
    }

    #[test]
    fn single_modified_2023_overrides() {
        let Some(path) = real_file("fmt-jpk-fd_single-modified_2023.jpk-force") else {
            return;
        };
        match load(&path, &ReadOptions::default()) {
            Err(FormatError::MissingMetadata { what, flag, .. }) => {
                assert_eq!(what, "spring constant");
                assert_eq!(flag, "--spring-constant");
            }
            other => panic!("expected missing spring constant, got {other:?}"),
        }
        let k12 = ReadOptions {
            spring_constant: Some(12.0),
            sensitivity: None,
        };
        let curves = load(&path, &k12).expect("loads with k");
        let f0 = curves[0].segments[0].force[0];
        assert!((f0 - -5.261711536426128e-07).abs() <= 1e-12, "{f0:e}");
        assert_eq!(curves[0].meta.spring_constant, Some(12.0));
        let both = ReadOptions {
            spring_constant: Some(10.0),
            sensitivity: Some(0.05),
        };
        let curves = load(&path, &both).expect("loads with k and sens");
        close(curves[0].segments[0].force[0], -0.2454449015321114, 1e-12);
        assert_eq!(curves[0].meta.sensitivity, Some(0.05));
    }

    #[test]
    fn calibration_file_misses_sensitivity() {
        let Some(path) = real_file("fmt-jpk-cl_calibration_force-save-2015-02-04.jpk-force") else {
            return;
        };
        match load(&path, &ReadOptions::default()) {
            Err(FormatError::MissingMetadata { what, flag, .. }) => {
                assert_eq!(what, "sensitivity");
                assert_eq!(flag, "--sensitivity");
            }
            other => panic!("expected missing sensitivity, got {other:?}"),
        }
    }

    #[test]
    fn creep_compliance_pause() {
        for file in [
            "fmt-jpk-cc_pr14-brain-2021.06.30.jpk-force",
            "fmt-jpk-cc_pr14-polymergel-2021.06.30.jpk-force",
        ] {
            let Some(path) = real_file(file) else {
                continue;
            };
            let curves = load_ok(&path);
            let c = &curves[0];
            let kinds: Vec<_> = c.segments.iter().map(|s| s.kind).collect();
            assert_eq!(
                kinds,
                [
                    SegmentKind::Approach,
                    SegmentKind::Pause,
                    SegmentKind::Retract
                ]
            );
            // duration intermediate = start of retract − start of pause.
            let d = c.segments[2].time[0] - c.segments[1].time[0];
            close(d, 3.0, 1e-12);
            assert!(!c.segments[1].force.is_empty());
        }
    }

    #[test]
    fn stress_relaxation_means() {
        let Some(path) = real_file("fmt-jpk-sr_cell1-0008.jpk-force") else {
            return;
        };
        let curves = load_ok(&path);
        let c = &curves[0];
        let kinds: Vec<_> = c.segments.iter().map(|s| s.kind).collect();
        use SegmentKind::{Approach, Pause, Retract};
        assert_eq!(kinds, [Pause, Approach, Pause, Retract]);
        let force = [
            -1.1667527118459774e-07,
            1.2185861117864535e-08,
            2.3613889957445826e-08,
            -1.4864363676098427e-07,
        ];
        let time = [0.498046875, 1.499755859375, 16.998046875, 32.47607421875];
        for (s, (f, t)) in c.segments.iter().zip(force.iter().zip(time)) {
            close(mean(&s.force), *f, 1e-12);
            close(mean(&s.time), t, 1e-12);
        }
    }

    /// A force map whose curves have `modulation` segments (pyfmreader's
    /// test file, MIT): every curve reads, approach first, retract last,
    /// the modulation segments held between them, and the approach fits.
    #[test]
    fn modulation_segments_are_held_segments() {
        let file = "pyfmreader_map-data-2021.11.05-17.37.44.432.jpk-force-map";
        let Some(bytes) = crate::formats::test_support::load_format(file) else {
            return;
        };
        let curves = read(file, &bytes, &ReadOptions::default()).expect("the map reads");
        assert_eq!(curves.len(), 16);
        for c in &curves {
            let kinds: Vec<SegmentKind> = c.segments.iter().map(|s| s.kind).collect();
            assert_eq!(kinds.first(), Some(&SegmentKind::Approach), "{kinds:?}");
            assert_eq!(kinds.last(), Some(&SegmentKind::Retract), "{kinds:?}");
            assert!(kinds.len() > 2, "{kinds:?}");
            assert!(kinds[1..kinds.len() - 1]
                .iter()
                .all(|k| *k == SegmentKind::Pause));
        }
        let opts = crate::pipeline::PipelineOptions::default();
        let r = crate::pipeline::run_curve(&curves[0], &opts);
        assert!(r[0].is_ok(), "{}: {}", r[0].status, r[0].reason);
    }

    #[test]
    fn every_shared_file_loads_or_errors() {
        let Some(dir) = crate::formats::test_support::data_dir() else {
            return;
        };
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).expect("dir") {
            let path = entry.expect("entry").path();
            let name = path.display().to_string();
            if !name.contains(".jpk-") {
                continue;
            }
            n += 1;
            match load(&path, &ReadOptions::default()) {
                Ok(curves) => {
                    assert!(!curves.is_empty());
                    for c in &curves {
                        for s in &c.segments {
                            let len = s.time.len();
                            assert_eq!(s.force.len(), len, "{name}");
                            assert!(s.height_measured.is_empty() || s.height_measured.len() == len);
                            assert!(s.height_piezo.is_empty() || s.height_piezo.len() == len);
                        }
                    }
                    eprintln!(
                        "{name}: {} curves, {} segments",
                        curves.len(),
                        curves[0].segments.len()
                    );
                }
                Err(e) => eprintln!("{name}: error {e}"),
            }
        }
        assert!(n > 0);
    }

    #[test]
    fn corrupted_input_never_panics() {
        let bytes = std::fs::read(data_file("fmt-jpk-fd_spot3-0192.jpk-force")).expect("file");
        let opts = ReadOptions::default();
        // Every truncation loses the end-of-central-directory record.
        for len in (0..bytes.len()).step_by(29) {
            assert!(
                read("t.jpk-force", &bytes[..len], &opts).is_err(),
                "length {len}"
            );
        }
        // Flipped bits anywhere, densely in the central directory at the end.
        let tail = bytes.len().saturating_sub(256);
        let positions = (0..tail).step_by(41).chain(tail..bytes.len());
        let mut flipped = bytes.clone();
        for pos in positions {
            let mask = if pos % 2 == 0 { 0xff } else { 0x01 };
            flipped[pos] ^= mask;
            let _ = read("t.jpk-force", &flipped, &opts);
            flipped[pos] ^= mask;
        }
        let _ = read("t.jpk-force", b"", &opts);
        let _ = read("t.jpk-force", b"PK\x05\x06", &opts);
    }

    /// The entries of spot3, without directory entries.
    fn spot3_entries() -> Vec<(String, Vec<u8>)> {
        let src = std::fs::read(data_file("fmt-jpk-fd_spot3-0192.jpk-force")).expect("file");
        let mut zin = ZipArchive::new(Cursor::new(src.as_slice())).expect("zip");
        let mut files = Vec::new();
        for i in 0..zin.len() {
            let mut f = zin.by_index(i).expect("entry");
            let mut data = Vec::new();
            f.read_to_end(&mut data).expect("read");
            if !f.name().ends_with('/') {
                files.push((f.name().to_string(), data));
            }
        }
        files
    }

    /// A fresh (deflated) zip of `files`.
    fn zip_of(files: &[(String, Vec<u8>)]) -> Vec<u8> {
        use std::io::Write;
        let mut out = Cursor::new(Vec::new());
        let mut w = zip::ZipWriter::new(&mut out);
        for (name, data) in files {
            w.start_file(name.as_str(), zip::write::SimpleFileOptions::default())
                .expect("start");
            w.write_all(data).expect("write");
        }
        w.finish().expect("finish");
        out.into_inner()
    }

    #[test]
    fn no_directory_entries_needed() {
        let files = spot3_entries();
        let bytes = zip_of(&files);
        let curves = read("x.jpk-force", &bytes, &ReadOptions::default()).expect("loads");
        let orig = load_ok(&data_file("fmt-jpk-fd_spot3-0192.jpk-force"));
        assert_eq!(curves[0].segments, orig[0].segments);
        assert_eq!(curves[0].meta, orig[0].meta);
    }

    #[test]
    fn synthetic_map_parallel_matches_single() {
        // A 4×3 back-and-forth map of 12 copies of spot3 (enough curves for
        // the parallel path), numbered 100.. with a gap, plus one broken copy.
        let files = spot3_entries();
        let top = files
            .iter()
            .find(|(n, _)| n == "header.properties")
            .map(|(_, d)| String::from_utf8_lossy(d).into_owned())
            .expect("top header");
        let build = |broken: Option<u64>| {
            let mut out = vec![(
                "header.properties".to_string(),
                "type=force-scan-map\nforce-scan-map.position-pattern.grid.ilength=4\n\
                     force-scan-map.position-pattern.grid.jlength=3\n\
                     force-scan-map.position-pattern.back-and-forth=true\n"
                    .as_bytes()
                    .to_vec(),
            )];
            for i in 0..12u64 {
                let n = 100 + i + u64::from(i >= 6);
                let header = top.replace("position-index=0", &format!("position-index={i}"));
                out.push((format!("index/{n}/header.properties"), header.into_bytes()));
                for (name, data) in &files {
                    if let Some(rest) = name.strip_prefix("segments/") {
                        if broken == Some(i) && rest.ends_with("vDeflection.dat") {
                            continue;
                        }
                        out.push((format!("index/{n}/segments/{rest}"), data.clone()));
                    }
                }
            }
            zip_of(&out)
        };
        let single = load_ok(&data_file("fmt-jpk-fd_spot3-0192.jpk-force"));
        let curves = read("m.jpk-force-map", &build(None), &ReadOptions::default()).expect("map");
        assert!(curves.len() >= PARALLEL_MIN_CURVES);
        assert_eq!(curves.len(), 12);
        let grid: Vec<_> = curves
            .iter()
            .map(|c| c.meta.grid_index.expect("grid"))
            .collect();
        assert_eq!(grid[..5], [(0, 0), (1, 0), (2, 0), (3, 0), (3, 1)]);
        assert_eq!(grid[11], (3, 2));
        for (i, c) in curves.iter().enumerate() {
            assert_eq!(c.index, i);
            assert_eq!(c.segments, single[0].segments);
            assert_eq!(c.meta.format.as_deref(), Some("jpk-force-map"));
        }
        // The first failing curve (in file order) is the one reported.
        for broken in [3u64, 9] {
            match read(
                "m.jpk-force-map",
                &build(Some(broken)),
                &ReadOptions::default(),
            ) {
                Err(FormatError::Malformed { reason, .. }) => {
                    let n = 100 + broken + u64::from(broken >= 6);
                    assert!(reason.contains(&format!("index/{n},")), "{reason}");
                }
                other => panic!("expected Malformed, got {other:?}"),
            }
        }
    }

    #[test]
    fn edited_archives_fail_with_reason() {
        let files = spot3_entries();
        let props_edits: [(&str, &str, &str); 7] = [
            (
                "num-points=2000",
                "num-points=99999999999999999999",
                "invalid num-points",
            ),
            ("num-points=2000", "num-points=-3", "invalid num-points"),
            (
                "num-points=2000",
                "num-points=1999",
                "expected 1999 samples",
            ),
            (
                "encoder.type=signedshort",
                "encoder.type=bogus",
                "unsupported encoder type",
            ),
            (
                "conversion.nominal.base-calibration-slot=volts",
                "conversion.nominal.base-calibration-slot=calibrated",
                "too long or cyclic",
            ),
            (
                "duration=0.9999999999999998",
                "duration=Infinity",
                "non-finite duration",
            ),
            (
                "settings.style=extend",
                "settings.style=sideways",
                "unknown segment style",
            ),
        ];
        for (from, to, reason) in props_edits {
            let edited: Vec<_> = files
                .iter()
                .map(|(name, data)| {
                    let data = if name.ends_with(".properties") {
                        String::from_utf8_lossy(data).replace(from, to).into_bytes()
                    } else {
                        data.clone()
                    };
                    (name.clone(), data)
                })
                .collect();
            let r = read(
                "edited.jpk-force",
                &zip_of(&edited),
                &ReadOptions::default(),
            );
            match r {
                Err(FormatError::Malformed { reason: got, .. }) => {
                    assert!(got.contains(reason), "{to}: {got}")
                }
                other => panic!("{to}: expected Malformed, got {other:?}"),
            }
        }
        // A missing force channel, a short height channel, no segments.
        let cases: [(&str, &str); 3] = [
            (
                "segments/1/channels/vDeflection.dat",
                "no vDeflection channel",
            ),
            ("segments/0/channels/height.dat", "expected 2000 samples"),
            ("segments/", "no force curve"),
        ];
        for (victim, reason) in cases {
            let edited: Vec<_> = files
                .iter()
                .filter_map(|(name, data)| {
                    if (victim.ends_with('/') && name.starts_with(victim))
                        || (name == victim && victim.contains("vDeflection"))
                    {
                        None
                    } else if name == victim {
                        Some((name.clone(), data[..data.len() - 2].to_vec()))
                    } else {
                        Some((name.clone(), data.clone()))
                    }
                })
                .collect();
            match read(
                "edited.jpk-force",
                &zip_of(&edited),
                &ReadOptions::default(),
            ) {
                Err(FormatError::Malformed { reason: got, .. }) => {
                    assert!(got.contains(reason), "{victim}: {got}")
                }
                other => panic!("{victim}: expected Malformed, got {other:?}"),
            }
        }
    }

    #[test]
    fn float_data_channel() {
        // `smoothedMeasuredHeight` is `float-data`: big-endian f32 in the
        // base unit (m), then the `nominal` slot (offset 1.5e-5 m).
        let Some(path) = real_file("fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series") else {
            return;
        };
        let bytes = std::fs::read(path).expect("file");
        let zip = ZipArchive::new(Cursor::new(bytes.as_slice())).expect("zip");
        let layout = Layout::scan(&zip, "qi").expect("layout");
        let mut arc = Archive {
            zip,
            name: "qi",
            scratch: Vec::new(),
        };
        let top = arc.props(layout.top.expect("top"), "top").expect("top");
        let shared = arc
            .props(layout.shared.expect("shared"), "shared")
            .expect("shared");
        let node = &layout.curves[&0].segments[&0];
        let seg_props = arc.props(node.header.expect("header"), "seg").expect("seg");
        let layers = Layers {
            top: &top,
            shared: Some(&shared),
            index: None,
        };
        let view = View::new(&layers, &seg_props);
        let opts = ReadOptions::default();
        let conv = Conv {
            view: &view,
            name: "qi",
            ctx: "segment 0",
            opts: &opts,
        };
        let smoothed = conv
            .column(
                &mut arc,
                "smoothedMeasuredHeight",
                node.channels["smoothedMeasuredHeight"],
                "nominal",
                None,
            )
            .expect("float channel");
        let measured = conv
            .column(
                &mut arc,
                "measuredHeight",
                node.channels["measuredHeight"],
                "nominal",
                None,
            )
            .expect("int channel");
        assert_eq!(smoothed.len(), 1000);
        assert_eq!(smoothed[0], f64::from(-1.216_958_6e-5_f32) + 1.5e-5);
        assert!((smoothed[0] - measured[0]).abs() < 1e-8);
        // The qi-series picks head-height (sorted before height) for the
        // piezo height and capacitiveSensorHeight for the measured height.
        let curves = read("qi.jpk-qi-series", &bytes, &opts).expect("loads");
        assert_eq!(curves[0].meta.format.as_deref(), Some("jpk-qi-series"));
        assert_eq!(curves[0].meta.grid_index, None);
    }

    /// Timing on the largest shared JPK file (run with `--ignored --nocapture`).
    #[test]
    #[ignore]
    fn read_speed() {
        let Some(dir) = crate::formats::test_support::data_dir() else {
            return;
        };
        let largest = std::fs::read_dir(&dir)
            .expect("dir")
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.display().to_string().contains(".jpk-"))
            .max_by_key(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0))
            .expect("a JPK file");
        let bytes = std::fs::read(&largest).expect("file");
        let opts = ReadOptions::default();
        let reps = 200;
        let t = std::time::Instant::now();
        let mut samples = 0;
        for _ in 0..reps {
            let curves = read("bench.jpk-force-map", &bytes, &opts).expect("loads");
            samples += curves
                .iter()
                .flat_map(|c| &c.segments)
                .map(|s| s.len())
                .sum::<usize>();
        }
        let secs = t.elapsed().as_secs_f64();
        let mb = bytes.len() as f64 * reps as f64 / 1e6;
        eprintln!(
            "{}: {:.1} MB/s of file, {:.2} ms per read, {:.0} Msamples/s",
            largest.display(),
            mb / secs,
            secs / reps as f64 * 1e3,
            samples as f64 / secs / 1e6
        );
        // The .properties parser alone, over every header of the file.
        let mut zip = ZipArchive::new(Cursor::new(bytes.as_slice())).expect("zip");
        let mut texts = Vec::new();
        for i in 0..zip.len() {
            let mut f = zip.by_index(i).expect("entry");
            if f.name().ends_with(".properties") {
                let mut t = Vec::new();
                f.read_to_end(&mut t).expect("read");
                texts.push(t);
            }
        }
        let total: usize = texts.iter().map(Vec::len).sum();
        let t = std::time::Instant::now();
        let mut keys = 0;
        for _ in 0..reps {
            keys += texts
                .iter()
                .map(|b| Props::parse(b).entries.len())
                .sum::<usize>();
        }
        let secs = t.elapsed().as_secs_f64();
        eprintln!(
            "properties: {:.0} MB/s ({} keys per pass, {} bytes)",
            total as f64 * reps as f64 / 1e6 / secs,
            keys / reps,
            total
        );
    }
}
