//! Asylum Research force curves stored as Igor Pro binary waves (`.ibw`).
//!
//! Implemented from the public format description (WaveMetrics, Igor
//! Technical Note 003, "Igor Binary Format"); only version 5 files are
//! read, in either byte order (the order is the one in which the leading
//! `version` field reads 5).
//!
//! Layout: a 64-byte `BinHeader5` (version, checksum and the sizes of the
//! sections below), a 320-byte `WaveHeader5` (point count, number type,
//! dimension sizes, …), the wave data (`wfmSize` − 320 bytes, first
//! dimension fastest), then in order the formula, the wave note, the
//! extended data units, the extended units of each of the four dimensions,
//! the dimension labels of each dimension and the string indices. The
//! 16-bit sum over both headers must be zero.
//!
//! Asylum writes one 2-D wave per curve: rows are samples, columns are
//! channels named by the labels of dimension 1 (32 bytes each; the first
//! label is the dimension's own name and is skipped). Columns used:
//!
//! | label | becomes |
//! |---|---|
//! | `Raw`, `Height` | `height_piezo` = −value (m) |
//! | `ZSnsr`, `ZSensor` | `height_measured` = −value (m) |
//! | `Defl`, `Deflection` | `deflection` (m) and `force` = deflection·k (N) |
//!
//! The wave note holds `key:value` lines separated by CR; read are
//! `SpringConstant` (N/m), `InvOLS` (m/V), `NumPtsPerSec` (Hz, also gives
//! `time` = i / rate), `TriggerPoint` (set point in N, only when
//! `TriggerChannel` is `Force`), `ApproachVelocity` / `RetractVelocity`
//! (m/s), `MicroscopeModel`, `Version`, `Date` and `Time` (12-hour times
//! such as `6:18:49 PM` are written as `18:18:49`). A repeated key keeps
//! its last value.
//!
//! Unlike afmformats, which puts every sample in segment 0, the curve is
//! split at its turning point: the approach runs up to and including the
//! sample where the (negated) measured height is smallest, i.e. where the
//! tip is deepest, and the retract holds the rest (piezo height is used
//! when there is no `ZSnsr` column). User calibration wins over the note:
//! a [`ReadOptions::sensitivity`] rescales the deflection by
//! sensitivity / `InvOLS` and a [`ReadOptions::spring_constant`] is used
//! for the force (afmformats refuses such overrides for this format).
//!
//! Checked: version 5, header checksum, section sizes within the file, a
//! real (not complex or text) number type, a 2-D wave whose point count
//! matches its dimensions, a deflection column and a height column. A
//! missing spring constant is [`FormatError::MissingMetadata`].

use super::{FormatError, ReadOptions};
use crate::curve::{Curve, Metadata, Segment, SegmentKind};

/// Size of `BinHeader5`.
const BIN_HEADER: usize = 64;
/// Size of `WaveHeader5`.
const WAVE_HEADER: usize = 320;
/// Both headers together (the checksummed part).
const HEADERS: usize = BIN_HEADER + WAVE_HEADER;
/// Largest wave note read (bytes).
const MAX_NOTE: usize = 16 << 20;
/// Largest sample count accepted.
const MAX_POINTS: usize = 1 << 28;

/// True when `bytes` starts with a version-5 Igor binary wave header (either
/// byte order) whose checksum is valid.
pub fn detect(bytes: &[u8]) -> bool {
    header(bytes).is_some()
}

/// Byte order and the checksummed header bytes.
fn header(bytes: &[u8]) -> Option<Reader<'_>> {
    let head = bytes.get(..HEADERS)?;
    let little = match head.get(..2)? {
        [5, 0] => true,
        [0, 5] => false,
        _ => return None,
    };
    let r = Reader { bytes, little };
    let sum = (0..HEADERS / 2)
        .map(|i| r.u16(2 * i).unwrap_or(0))
        .fold(0u16, u16::wrapping_add);
    (sum == 0).then_some(r)
}

/// Endian-aware checked access to the file.
#[derive(Clone, Copy)]
struct Reader<'a> {
    bytes: &'a [u8],
    little: bool,
}

impl Reader<'_> {
    fn array<const N: usize>(&self, at: usize) -> Option<[u8; N]> {
        let end = at.checked_add(N)?;
        let mut a: [u8; N] = self.bytes.get(at..end)?.try_into().ok()?;
        if !self.little {
            a.reverse();
        }
        Some(a)
    }
    fn u16(&self, at: usize) -> Option<u16> {
        self.array(at).map(u16::from_le_bytes)
    }
    fn i16(&self, at: usize) -> Option<i16> {
        self.array(at).map(i16::from_le_bytes)
    }
    fn i32(&self, at: usize) -> Option<i32> {
        self.array(at).map(i32::from_le_bytes)
    }
    /// A non-negative 32-bit size or count.
    fn size(&self, at: usize) -> Option<usize> {
        usize::try_from(self.i32(at)?).ok()
    }
    /// One sample of number type `code` at `at`.
    fn sample(&self, code: i16, at: usize) -> Option<f64> {
        Some(match code {
            2 => f64::from(f32::from_le_bytes(self.array(at)?)),
            4 => f64::from_le_bytes(self.array(at)?),
            8 => f64::from(i8::from_le_bytes(self.array(at)?)),
            0x48 => f64::from(u8::from_le_bytes(self.array(at)?)),
            0x10 => f64::from(i16::from_le_bytes(self.array(at)?)),
            0x50 => f64::from(u16::from_le_bytes(self.array(at)?)),
            0x20 => f64::from(i32::from_le_bytes(self.array(at)?)),
            0x60 => f64::from(u32::from_le_bytes(self.array(at)?)),
            0x80 => i64::from_le_bytes(self.array(at)?) as f64,
            0xC0 => u64::from_le_bytes(self.array(at)?) as f64,
            _ => return None,
        })
    }
}

/// Bytes per sample of a real number type, `None` for complex, text or
/// unknown types.
fn sample_size(code: i16) -> Option<usize> {
    match code {
        8 | 0x48 => Some(1),
        0x10 | 0x50 => Some(2),
        2 | 0x20 | 0x60 => Some(4),
        4 | 0x80 | 0xC0 => Some(8),
        _ => None,
    }
}

/// Reads the single curve of an Asylum Research `.ibw` force file.
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    let bad = |reason: String| FormatError::malformed(name, reason);
    if bytes.len() < HEADERS {
        return Err(bad(format!(
            "{} bytes; an Igor binary wave has at least {HEADERS} bytes of header",
            bytes.len()
        )));
    }
    let r = header(bytes).ok_or_else(|| {
        bad("not a version-5 Igor binary wave (bad version field or header checksum)".into())
    })?;
    let field = |at: usize, what: &str| {
        r.size(at)
            .ok_or_else(|| bad(format!("negative or unreadable {what} in the header")))
    };

    // BinHeader5.
    let wfm_size = field(4, "wave size")?;
    let formula_size = field(8, "formula size")?;
    let note_size = field(12, "note size")?;
    let data_units_size = field(16, "data units size")?;
    let mut dim_units_size = [0usize; 4];
    let mut dim_labels_size = [0usize; 4];
    for i in 0..4 {
        dim_units_size[i] = field(20 + 4 * i, "dimension units size")?;
        dim_labels_size[i] = field(36 + 4 * i, "dimension labels size")?;
    }

    // WaveHeader5.
    let wh = BIN_HEADER;
    let npnts = field(wh + 12, "point count")?;
    let code = r
        .i16(wh + 16)
        .ok_or_else(|| bad("unreadable number type".into()))?;
    let mut dims = [0usize; 4];
    for (i, d) in dims.iter_mut().enumerate() {
        *d = field(wh + 68 + 4 * i, "dimension size")?;
    }
    let elem = sample_size(code).ok_or_else(|| {
        bad(format!(
            "number type {code:#x} is not a real numeric type (complex or text waves are not force curves)"
        ))
    })?;
    if npnts > MAX_POINTS {
        return Err(bad(format!(
            "{npnts} points exceed the limit of {MAX_POINTS}"
        )));
    }
    let (rows, cols) = (dims[0], dims[1]);
    if rows == 0 || cols == 0 || dims[2] > 1 || dims[3] > 1 {
        return Err(bad(format!(
            "wave dimensions {dims:?}; expected a 2-D wave (samples × channels)"
        )));
    }
    if rows.checked_mul(cols) != Some(npnts) {
        return Err(bad(format!(
            "point count {npnts} does not match dimensions {rows} × {cols}"
        )));
    }
    let data_bytes = npnts
        .checked_mul(elem)
        .ok_or_else(|| bad("data size overflows".into()))?;
    if wfm_size < WAVE_HEADER || wfm_size - WAVE_HEADER < data_bytes {
        return Err(bad(format!(
            "wave size {wfm_size} is too small for {npnts} samples of {elem} bytes"
        )));
    }

    // Section offsets, each checked against the file length.
    let mut offset = BIN_HEADER;
    let mut section = |len: usize, what: &str| -> Result<(usize, usize), FormatError> {
        let start = offset;
        let end = start
            .checked_add(len)
            .filter(|&e| e <= bytes.len())
            .ok_or_else(|| {
                bad(format!(
                    "{what} ({len} bytes at {start}) runs past the end of the file ({} bytes)",
                    bytes.len()
                ))
            })?;
        offset = end;
        Ok((start, end))
    };
    let (wave_start, _) = section(wfm_size, "wave header and data")?;
    section(formula_size, "formula")?;
    if note_size > MAX_NOTE {
        return Err(bad(format!(
            "wave note of {note_size} bytes exceeds the limit"
        )));
    }
    let (note_start, note_end) = section(note_size, "wave note")?;
    section(data_units_size, "data units")?;
    for (i, &len) in dim_units_size.iter().enumerate() {
        section(len, &format!("units of dimension {i}"))?;
    }
    let mut labels_range = (0, 0);
    for (i, &len) in dim_labels_size.iter().enumerate() {
        let range = section(len, &format!("labels of dimension {i}"))?;
        if i == 1 {
            labels_range = range;
        }
    }

    // Column labels (dimension 1), first entry is the dimension name.
    let label_bytes = &bytes[labels_range.0..labels_range.1];
    if label_bytes.is_empty() || !label_bytes.len().is_multiple_of(cols + 1) {
        return Err(bad(format!(
            "{} bytes of column labels for {cols} columns; expected a name and one label per column",
            label_bytes.len()
        )));
    }
    let width = label_bytes.len() / (cols + 1);
    let labels: Vec<String> = label_bytes
        .chunks(width)
        .skip(1)
        .map(|c| {
            let end = c.iter().position(|&b| b == 0).unwrap_or(c.len());
            String::from_utf8_lossy(&c[..end]).trim().to_string()
        })
        .collect();

    let data_start = wave_start + WAVE_HEADER;
    let column = |j: usize| -> Result<Vec<f64>, FormatError> {
        (0..rows)
            .map(|i| {
                let at = data_start + (j * rows + i) * elem;
                r.sample(code, at)
                    .ok_or_else(|| bad(format!("sample {i} of column {j} unreadable")))
            })
            .collect()
    };
    let find = |names: &[&str]| {
        labels
            .iter()
            .position(|l| names.iter().any(|n| l.eq_ignore_ascii_case(n)))
    };
    let piezo_col = find(&["Raw", "Height"]);
    let measured_col = find(&["ZSnsr", "ZSensor"]);
    let defl_col = find(&["Defl", "Deflection"]).ok_or_else(|| {
        bad(format!(
            "no deflection column (Defl/Deflection) among labels {labels:?}"
        ))
    })?;
    if piezo_col.is_none() && measured_col.is_none() {
        return Err(bad(format!(
            "no height column (Raw/Height/ZSnsr/ZSensor) among labels {labels:?}"
        )));
    }
    let negated = |c: Option<usize>| -> Result<Vec<f64>, FormatError> {
        match c {
            Some(j) => Ok(column(j)?.into_iter().map(|v| -v).collect()),
            None => Ok(Vec::new()),
        }
    };
    let height_piezo = negated(piezo_col)?;
    let height_measured = negated(measured_col)?;
    let mut deflection = column(defl_col)?;

    // Wave note.
    let note = Note::parse(&bytes[note_start..note_end]);
    let invols = note.number("InvOLS");
    let sensitivity =
        match (opts.sensitivity, invols) {
            (Some(user), Some(file)) if file != 0.0 => {
                for d in &mut deflection {
                    *d *= user / file;
                }
                Some(user)
            }
            (Some(_), _) => return Err(bad(
                "cannot apply the given sensitivity: the wave note has no usable InvOLS to undo"
                    .into(),
            )),
            (None, file) => file,
        };
    let Some(k) = opts
        .spring_constant
        .or_else(|| note.number("SpringConstant"))
    else {
        return Err(FormatError::MissingMetadata {
            path: name.to_string(),
            what: "spring constant".into(),
            flag: "--spring-constant".into(),
        });
    };
    let force: Vec<f64> = deflection.iter().map(|d| d * k).collect();
    let rate = note.number("NumPtsPerSec").filter(|&v| v > 0.0);
    let time: Vec<f64> = match rate {
        Some(rate) => (0..rows).map(|i| i as f64 / rate).collect(),
        None => Vec::new(),
    };
    let setpoint = note
        .text("TriggerChannel")
        .filter(|c| c.eq_ignore_ascii_case("Force"))
        .and_then(|_| note.number("TriggerPoint"));
    let date = match (note.text("Date"), note.text("Time")) {
        (Some(d), Some(t)) => Some(format!("{d} {}", clock24(t))),
        (Some(d), None) => Some(d.to_string()),
        (None, Some(t)) => Some(clock24(t)),
        (None, None) => None,
    };

    // Split at the turning point (deepest tip position).
    let depth = if height_measured.is_empty() {
        &height_piezo
    } else {
        &height_measured
    };
    let turn = depth
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, _)| i)
        .ok_or_else(|| bad("height column holds no finite value".into()))?;
    let cut = |v: &[f64], retract: bool| -> Vec<f64> {
        match (v.is_empty(), retract) {
            (true, _) => Vec::new(),
            (false, false) => v[..=turn].to_vec(),
            (false, true) => v[turn + 1..].to_vec(),
        }
    };
    let make = |kind: SegmentKind, retract: bool| {
        let mut s = Segment::new(kind);
        s.time = cut(&time, retract);
        s.height_measured = cut(&height_measured, retract);
        s.height_piezo = cut(&height_piezo, retract);
        s.deflection = cut(&deflection, retract);
        s.force = cut(&force, retract);
        s
    };
    let mut segments = vec![make(SegmentKind::Approach, false)];
    let retract = make(SegmentKind::Retract, true);
    if !retract.is_empty() {
        segments.push(retract);
    }

    let meta = Metadata {
        spring_constant: Some(k),
        sensitivity,
        speed_approach: note.number("ApproachVelocity").map(f64::abs),
        speed_retract: note.number("RetractVelocity").map(f64::abs),
        sampling_rate: rate,
        setpoint,
        instrument: note.text("MicroscopeModel").map(str::to_string),
        software: note.text("Version").map(|v| format!("Asylum Research {v}")),
        date,
        format: Some("igor-ibw".into()),
        ..Metadata::default()
    };
    Ok(vec![Curve {
        source: name.to_string(),
        index: 0,
        segments,
        meta,
    }])
}

/// The `key:value` lines of a wave note.
struct Note {
    entries: Vec<(String, String)>,
}

impl Note {
    fn parse(bytes: &[u8]) -> Self {
        let text = String::from_utf8_lossy(bytes);
        let entries = text
            .split(['\r', '\n'])
            .filter_map(|line| {
                let (k, v) = line.split_once(':')?;
                Some((k.trim().to_string(), v.trim().to_string()))
            })
            .collect();
        Note { entries }
    }

    /// The last value of `key`, if not empty.
    fn text(&self, key: &str) -> Option<&str> {
        self.entries
            .iter()
            .rev()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
            .filter(|v| !v.is_empty())
    }

    /// The last value of `key` as a finite number.
    fn number(&self, key: &str) -> Option<f64> {
        self.text(key)?
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
    }
}

/// `6:18:49 PM` → `18:18:49`; anything else unchanged.
fn clock24(t: &str) -> String {
    let upper = t.trim().to_ascii_uppercase();
    let (clock, pm) = if let Some(c) = upper.strip_suffix("PM") {
        (c.trim(), true)
    } else if let Some(c) = upper.strip_suffix("AM") {
        (c.trim(), false)
    } else {
        return t.trim().to_string();
    };
    let Some((h, rest)) = clock.split_once(':') else {
        return t.trim().to_string();
    };
    match h.parse::<u32>() {
        Ok(h) if (1..=12).contains(&h) => {
            let h24 = match (h, pm) {
                (12, false) => 0,
                (12, true) => 12,
                (h, true) => h + 12,
                (h, false) => h,
            };
            format!("{h24:02}:{rest}")
        }
        _ => t.trim().to_string(),
    }
}

#[cfg(test)]
mod tests;
