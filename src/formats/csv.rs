//! Plain CSV/TSV force curves: one header row naming the columns, one row
//! per sample, optional `# key: value` metadata lines.
//!
//! Columns (SI units, names as in the header; others are ignored):
//! `time_s`, `height_measured_m` (alias `height_m`), `height_piezo_m`,
//! `deflection_m`, `deflection_V`, `force_N`, `tip_position_m`, `segment`
//! (`0`/`approach`, `1`/`retract`, `2`/`pause`), `segment_index` (an
//! integer: with a `segment` column, a new segment starts where either
//! changes, so two pauses in a row stay two segments). `nan` or an empty
//! field marks an unknown value; a column whose fields are all unknown
//! within a segment is left empty in that segment (as if it were not
//! there). Without a `segment` column the curve is split at its turning
//! point (minimum height).
//!
//! Metadata lines (`# spring_constant_N_per_m: 0.05`), before the header
//! row, accept the keys `spring_constant` (N/m), `sensitivity` (m/V),
//! `tip_radius` (m), `speed_approach` or `velocity` (m/s),
//! `speed_retract` (m/s), `sampling_rate` (Hz), `setpoint` (N),
//! `position_x`, `position_y` (m), `grid_column`, `grid_row`,
//! `instrument`, `software`, `date`, `modulus_reported` (Pa), with or
//! without a unit suffix (`_N_per_m`, `_m_per_V`, `_m`, `_m_per_s`, `_Hz`,
//! `_N`, `_Pa`), and per segment (counted from 0 in file order)
//! `segment_<i>_name`, `segment_<i>_modulation_frequency` (Hz) and
//! `segment_<i>_modulation_amplitude` (m): what `afmfit export` writes
//! ([`super::csv_export`]).
//!
//! The delimiter is a tab when the header has one, else a semicolon when it
//! has one and no comma, else a comma.

use super::{FormatError, ReadOptions};
use crate::curve::{Curve, Metadata, Modulation, Segment, SegmentKind};
use std::collections::BTreeMap;

/// Which column a header name maps to.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Column {
    Time,
    HeightMeasured,
    HeightPiezo,
    Deflection,
    DeflectionVolts,
    Force,
    TipPosition,
    Segment,
    SegmentIndex,
}

fn column_of(name: &str) -> Option<Column> {
    Some(match name.trim() {
        "time_s" => Column::Time,
        "height_measured_m" | "height_m" => Column::HeightMeasured,
        "height_piezo_m" => Column::HeightPiezo,
        "deflection_m" => Column::Deflection,
        "deflection_V" | "deflection_v" => Column::DeflectionVolts,
        "force_N" | "force_n" => Column::Force,
        "tip_position_m" => Column::TipPosition,
        "segment" => Column::Segment,
        "segment_index" => Column::SegmentIndex,
        _ => return None,
    })
}

fn parse_value(field: &str) -> Result<f64, String> {
    let t = field.trim();
    if t.is_empty() {
        return Ok(f64::NAN);
    }
    t.parse::<f64>()
        .map_err(|_| format!("{t:?} is not a number"))
}

/// Parsed data rows, column by column: `cols[slot]` holds the values of a
/// present column (see [`slot_of`]), `kinds` the segment of each row when
/// the file has a `segment` column (else it stays empty), `ids` its
/// `segment_index` when it has that column.
struct Table {
    cols: [Vec<f64>; 7],
    present: [bool; 7],
    kinds: Vec<SegmentKind>,
    ids: Vec<u64>,
    rows: usize,
}

impl Table {
    fn new(columns: &[Option<Column>], capacity: usize) -> Self {
        let mut present = [false; 7];
        for c in columns.iter().flatten() {
            if let Some(slot) = slot_of(*c) {
                present[slot] = true;
            }
        }
        let cols = std::array::from_fn(|i| {
            if present[i] {
                Vec::with_capacity(capacity)
            } else {
                Vec::new()
            }
        });
        Table {
            cols,
            present,
            kinds: Vec::new(),
            ids: Vec::new(),
            rows: 0,
        }
    }

    /// Appends one row given as a value per slot (NaN where unknown).
    fn push_row(&mut self, kind: Option<SegmentKind>, id: Option<u64>, values: [f64; 7]) {
        for (i, v) in values.into_iter().enumerate() {
            if self.present[i] {
                self.cols[i].push(v);
            }
        }
        self.kinds.extend(kind);
        self.ids.extend(id);
        self.rows += 1;
    }
}

/// The data rows of a plain numeric table, scanned once byte by byte: each
/// numeric field parsed straight from the bytes (fast-float2) into its
/// column, no split, trim and re-scan per field and no row buffer (that
/// was most of an end-to-end batch run on the synthetic set). Fields of
/// ignored columns are skipped unparsed (but must be ASCII, unquoted). `None` at
/// anything else (the general loop then reads the file and names the
/// problem). Needs each column at most once in the header.
fn fast_rows(body: &[u8], sep: u8, columns: &[Option<Column>]) -> Option<Table> {
    let blank = |b: u8| b == b' ' || (b == b'\t' && sep != b'\t') || b == b'\r';
    let mut table = Table::new(columns, body.len() / 64);
    let n = body.len();
    let mut i = 0;
    while i < n {
        while i < n && blank(body[i]) {
            i += 1;
        }
        if i < n && body[i] == b'\n' {
            i += 1;
            continue;
        }
        if i < n && body[i] == b'#' {
            let line_end = body[i..]
                .iter()
                .position(|&b| b == b'\n')
                .map_or(n, |k| i + k + 1);
            std::str::from_utf8(&body[i..line_end]).ok()?;
            i = line_end;
            continue;
        }
        if i >= n {
            break;
        }
        let mut kind = None;
        let mut id = None;
        for (j, col) in columns.iter().enumerate() {
            while i < n && blank(body[i]) {
                i += 1;
            }
            let end_of_field = |k: usize| k >= n || body[k] == sep || body[k] == b'\n';
            match col {
                Some(Column::Segment | Column::SegmentIndex) | None => {
                    let start = i;
                    while !end_of_field(i) {
                        if !body[i].is_ascii() || body[i] == b'"' {
                            return None;
                        }
                        i += 1;
                    }
                    let field = || std::str::from_utf8(&body[start..i]).ok();
                    match col {
                        Some(Column::Segment) => kind = Some(parse_segment(field()?).ok()?),
                        Some(Column::SegmentIndex) => id = Some(parse_index(field()?).ok()?),
                        _ => {}
                    }
                }
                Some(c) => {
                    let v = if end_of_field(i) {
                        f64::NAN
                    } else {
                        let (v, used) = fast_float2::parse_partial::<f64, _>(&body[i..]).ok()?;
                        i += used;
                        while i < n && blank(body[i]) {
                            i += 1;
                        }
                        v
                    };
                    table.cols[slot_of(*c)?].push(v);
                }
            }
            let last = j + 1 == columns.len();
            if last {
                if i < n && body[i] != b'\n' {
                    return None;
                }
                i += 1;
            } else if i < n && body[i] == sep {
                i += 1;
            } else {
                return None;
            }
        }
        table.kinds.extend(kind);
        table.ids.extend(id);
        table.rows += 1;
    }
    Some(table)
}

/// The data rows by the general loop: the csv crate's reader for quoted
/// fields, else split lines and fields of the text. Names the row and
/// column of the first field that is not a number.
fn general_rows(
    name: &str,
    bytes: &[u8],
    reader: Option<&mut ::csv::Reader<&[u8]>>,
    delimiter: u8,
    columns: &[Option<Column>],
) -> Result<Table, FormatError> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| FormatError::malformed(name, format!("not UTF-8 text ({e})")))?;
    let mut table = Table::new(columns, 0);
    let n_fields = columns.len();
    let mut parse_row = |fields: &mut dyn Iterator<Item = &str>,
                         row: usize|
     -> Result<(), FormatError> {
        let mut values = [f64::NAN; 7];
        let mut kind = None;
        let mut id = None;
        let mut count = 0usize;
        for (field, col) in fields.zip(columns) {
            count += 1;
            let Some(col) = col else { continue };
            let in_row = |e: String| FormatError::malformed(name, format!("row {row}: {e}"));
            let slot = match col {
                Column::Segment => {
                    kind = Some(parse_segment(field).map_err(in_row)?);
                    continue;
                }
                Column::SegmentIndex => {
                    id = Some(parse_index(field).map_err(in_row)?);
                    continue;
                }
                c => match slot_of(*c) {
                    Some(slot) => slot,
                    None => continue,
                },
            };
            values[slot] = parse_value(field).map_err(|e| {
                FormatError::malformed(name, format!("row {row}, column {col:?}: {e}"))
            })?;
        }
        if count != n_fields {
            return Err(FormatError::malformed(
                name,
                format!("row {row}: found {count} fields, expected {n_fields} as in the header"),
            ));
        }
        table.push_row(kind, id, values);
        Ok(())
    };
    if let Some(reader) = reader {
        // Quoted fields: the csv crate's full reader.
        let mut record = ::csv::StringRecord::new();
        let mut row = 2usize;
        loop {
            match reader.read_record(&mut record) {
                Ok(true) => {}
                Ok(false) => break,
                Err(e) => return Err(FormatError::malformed(name, format!("row {row}: {e}"))),
            }
            parse_row(&mut record.iter(), row)?;
            row += 1;
        }
    } else {
        // Plain numeric tables the byte scanner did not take: split lines
        // and fields of the validated text.
        let mut row = 1usize;
        let mut header_seen = false;
        let sep = delimiter as char;
        for line in text.lines() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            if !header_seen {
                header_seen = true;
                continue;
            }
            row += 1;
            parse_row(&mut line.split(sep).map(str::trim), row)?;
        }
    }
    Ok(table)
}

/// Slot of a numeric column in a parsed row (`None` for the segment
/// columns).
fn slot_of(c: Column) -> Option<usize> {
    Some(match c {
        Column::Time => 0,
        Column::HeightMeasured => 1,
        Column::HeightPiezo => 2,
        Column::Deflection => 3,
        Column::DeflectionVolts => 4,
        Column::Force => 5,
        Column::TipPosition => 6,
        Column::Segment | Column::SegmentIndex => return None,
    })
}

fn parse_index(field: &str) -> Result<u64, String> {
    let t = field.trim();
    t.parse::<u64>()
        .map_err(|_| format!("segment_index {t:?} is not a whole number"))
}

fn parse_segment(field: &str) -> Result<SegmentKind, String> {
    match field.trim().to_ascii_lowercase().as_str() {
        "0" | "0.0" | "approach" | "extend" => Ok(SegmentKind::Approach),
        "1" | "1.0" | "retract" => Ok(SegmentKind::Retract),
        "2" | "2.0" | "pause" => Ok(SegmentKind::Pause),
        other => Err(format!(
            "segment {other:?} is not 0/approach, 1/retract or 2/pause"
        )),
    }
}

/// What the `# key: value` lines say: the curve's metadata, its grid
/// cell, and the names and modulations of segments by index.
#[derive(Default)]
struct Notes {
    meta: Metadata,
    grid: (Option<u32>, Option<u32>),
    segments: BTreeMap<usize, SegmentNote>,
}

#[derive(Default)]
struct SegmentNote {
    name: Option<String>,
    frequency: Option<f64>,
    amplitude: Option<f64>,
}

/// Applies one `# key: value` line to the notes.
fn apply_meta(notes: &mut Notes, key: &str, value: &str) {
    let key = key.trim().to_ascii_lowercase().replace([' ', '-'], "_");
    let v = value.trim();
    let num = v.parse::<f64>().ok().filter(|x| x.is_finite());
    let base = [
        "_n_per_m", "_m_per_v", "_m_per_s", "_hz", "_pa", "_m", "_n", "_s",
    ]
    .iter()
    .find_map(|suffix| key.strip_suffix(suffix))
    .unwrap_or(&key);
    if let Some((index, field)) = base
        .strip_prefix("segment_")
        .and_then(|rest| rest.split_once('_'))
        .and_then(|(i, field)| Some((i.parse::<usize>().ok()?, field)))
    {
        let note = notes.segments.entry(index).or_default();
        match field {
            "name" => note.name = Some(v.to_string()).filter(|v| !v.is_empty()),
            "modulation_frequency" => note.frequency = num,
            "modulation_amplitude" => note.amplitude = num,
            _ => {}
        }
        return;
    }
    let cell = v.parse::<u32>().ok();
    let meta = &mut notes.meta;
    match base {
        "spring_constant" | "k" => meta.spring_constant = num,
        "sensitivity" => meta.sensitivity = num,
        "tip_radius" | "radius" => meta.tip_radius = num,
        "speed_approach" | "velocity" | "approach_speed" => meta.speed_approach = num,
        "speed_retract" | "retract_speed" => meta.speed_retract = num,
        "sampling_rate" | "rate" => meta.sampling_rate = num,
        "setpoint" => meta.setpoint = num,
        "instrument" => meta.instrument = Some(v.to_string()),
        "software" => meta.software = Some(v.to_string()),
        "date" => meta.date = Some(v.to_string()),
        "position_x" => meta.position_x = num,
        "position_y" => meta.position_y = num,
        "grid_column" => notes.grid.0 = cell,
        "grid_row" => notes.grid.1 = cell,
        "modulus_reported" => meta.modulus_reported = num,
        _ => {}
    }
}

/// Reads one curve from CSV/TSV bytes. `name` labels the curve and errors.
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    read_scanning(name, bytes, opts, true)
}

/// [`read`]; `fast` allows the byte scanner for plain numeric rows.
fn read_scanning(
    name: &str,
    bytes: &[u8],
    opts: &ReadOptions,
    fast: bool,
) -> Result<Vec<Curve>, FormatError> {
    // Only the lines up to the header need to be text here: the byte
    // scanner checks the rest as it goes, and the general loop below
    // validates the whole file.
    let not_text =
        |e: std::str::Utf8Error| FormatError::malformed(name, format!("not UTF-8 text ({e})"));
    let mut notes = Notes::default();
    let mut header_line = None;
    let mut line_start = 0;
    while line_start < bytes.len() {
        let line_end = bytes[line_start..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |k| line_start + k);
        let line = std::str::from_utf8(&bytes[line_start..line_end]).map_err(not_text)?;
        let t = line.trim();
        if let Some(rest) = t.strip_prefix('#') {
            if let Some((k, v)) = rest.split_once(':') {
                apply_meta(&mut notes, k, v);
            }
        } else if !t.is_empty() {
            header_line = Some((t, line_end));
            break;
        }
        line_start = line_end + 1;
    }
    let (header_line, header_end) =
        header_line.ok_or_else(|| FormatError::malformed(name, "no header row (file is empty)"))?;
    let delimiter = if header_line.contains('\t') {
        b'\t'
    } else if header_line.contains(';') && !header_line.contains(',') {
        b';'
    } else {
        b','
    };
    // The csv crate's reader only for quoted fields (building it costs
    // more than splitting a small file); the byte scanner stops at any
    // quote in the body, and the general loop then takes this reader.
    let csv_reader = || {
        ::csv::ReaderBuilder::new()
            .delimiter(delimiter)
            .comment(Some(b'#'))
            .flexible(false)
            .trim(::csv::Trim::All)
            .from_reader(bytes)
    };
    let mut reader = header_line.contains('"').then(csv_reader);
    let columns: Vec<Option<Column>> = match reader.as_mut() {
        Some(r) => {
            let headers = r
                .headers()
                .map_err(|e| FormatError::malformed(name, format!("bad header row: {e}")))?
                .clone();
            headers.iter().map(column_of).collect()
        }
        None => header_line
            .split(delimiter as char)
            .map(column_of)
            .collect(),
    };
    let has = |c: Column| columns.contains(&Some(c));
    if !(has(Column::Force) || has(Column::Deflection) || has(Column::DeflectionVolts)) {
        return Err(FormatError::malformed(
            name,
            "no force column: expected force_N, deflection_m or deflection_V in the header",
        ));
    }
    if !(has(Column::TipPosition) || has(Column::HeightMeasured) || has(Column::HeightPiezo)) {
        return Err(FormatError::malformed(
            name,
            "no position column: expected tip_position_m, height_measured_m or height_piezo_m in the header",
        ));
    }

    // Each column at most once: the byte scanner pushes a value per field,
    // the general loop keeps the last of repeated columns.
    let unique = columns
        .iter()
        .flatten()
        .enumerate()
        .all(|(i, c)| !columns.iter().flatten().skip(i + 1).any(|d| d == c));
    let scanned = if fast && unique && reader.is_none() {
        fast_rows(
            bytes.get(header_end + 1..).unwrap_or_default(),
            delimiter,
            &columns,
        )
    } else {
        None
    };
    let table = match scanned {
        Some(table) => table,
        None => {
            if reader.is_none() && bytes.contains(&b'"') {
                reader = Some(csv_reader());
            }
            general_rows(name, bytes, reader.as_mut(), delimiter, &columns)?
        }
    };
    if table.rows == 0 {
        return Err(FormatError::malformed(name, "header but no data rows"));
    }

    // The runs of rows of one kind, (kind, first row): from the segment
    // column, or without one approach up to the turning point (minimum
    // height or tip position) and retract after it.
    let runs: Vec<(SegmentKind, usize)> = if has(Column::Segment) {
        let mut runs: Vec<(SegmentKind, usize)> = Vec::new();
        let mut last_id = None;
        for (i, &k) in table.kinds.iter().enumerate() {
            let id = table.ids.get(i).copied();
            if runs.last().map(|r| r.0) != Some(k) || id != last_id {
                runs.push((k, i));
            }
            last_id = id;
        }
        runs
    } else {
        let slot = if has(Column::TipPosition) {
            6
        } else if has(Column::HeightMeasured) {
            1
        } else {
            2
        };
        let turn = table.cols[slot]
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i)
            .unwrap_or(table.rows - 1);
        let mut runs = vec![(SegmentKind::Approach, 0)];
        if turn + 1 < table.rows {
            runs.push((SegmentKind::Retract, turn + 1));
        }
        runs
    };

    // One segment per run, its rows copied out of the table's columns
    // (exact-size vectors; moving the columns out measured 5 % slower).
    let mut segments: Vec<Segment> = Vec::with_capacity(runs.len());
    for (r, &(kind, start)) in runs.iter().enumerate() {
        let end = runs.get(r + 1).map_or(table.rows, |next| next.1);
        let mut seg = Segment::new(kind);
        let cols: [&mut Vec<f64>; 7] = [
            &mut seg.time,
            &mut seg.height_measured,
            &mut seg.height_piezo,
            &mut seg.deflection,
            &mut seg.deflection_volts,
            &mut seg.force,
            &mut seg.tip_position,
        ];
        for (slot, col) in cols.into_iter().enumerate() {
            if !table.present[slot] {
                continue;
            }
            let values = &table.cols[slot][start..end];
            if !values.iter().all(|v| v.is_nan()) {
                *col = values.to_vec();
            }
        }
        if let Some(note) = notes.segments.remove(&r) {
            seg.name = note.name;
            seg.modulation = note.frequency.map(|frequency| Modulation {
                frequency,
                amplitude: note.amplitude,
            });
        }
        segments.push(seg);
    }
    let mut meta = notes.meta;
    meta.format = Some("csv".into());
    if let (Some(column), Some(row)) = notes.grid {
        meta.grid_index = Some((column, row));
    }
    if let Some(k) = opts.spring_constant {
        meta.spring_constant = Some(k);
    }
    if let Some(s) = opts.sensitivity {
        meta.sensitivity = Some(s);
    }
    Ok(vec![Curve {
        source: name.to_string(),
        index: 0,
        segments,
        meta,
    }])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_columns_segments_and_metadata() {
        let text = "# spring_constant_N_per_m: 0.05\n# tip radius: 2.5e-6\n\
                    time_s,tip_position_m,force_N,segment,extra\n\
                    0,1e-6,0,0,x\n0.1,0,nan,approach,y\n0.2,0.5e-6,1e-9,1,z\n";
        let curves = read("t.csv", text.as_bytes(), &ReadOptions::default()).expect("reads");
        let c = &curves[0];
        assert_eq!(c.meta.spring_constant, Some(0.05));
        assert_eq!(c.meta.tip_radius, Some(2.5e-6));
        assert_eq!(c.segments.len(), 2);
        assert_eq!(c.segments[0].kind, SegmentKind::Approach);
        assert_eq!(c.segments[0].len(), 2);
        assert!(c.segments[0].force[1].is_nan());
        assert_eq!(c.segments[1].tip_position, vec![0.5e-6]);
        assert!(c.segments[0].height_measured.is_empty());
    }

    #[test]
    fn tsv_without_segment_splits_at_turning_point() {
        let text = "height_m\tforce_N\n3\t0\n2\t0\n1\t1\n2\t0\n";
        let c = &read("t.tsv", text.as_bytes(), &ReadOptions::default()).expect("reads")[0];
        assert_eq!(c.segments.len(), 2);
        assert_eq!(c.segments[0].height_measured, vec![3.0, 2.0, 1.0]);
    }

    #[test]
    fn quoted_fields_take_the_general_reader() {
        let text = "\"tip_position_m\",\"force_N\"\n\"1e-6\",0\n0,\"1e-9\"\n";
        let c = &read("q.csv", text.as_bytes(), &ReadOptions::default()).expect("reads")[0];
        let n: usize = c.segments.iter().map(|s| s.len()).sum();
        assert_eq!(n, 2);
        assert_eq!(c.segments[0].tip_position[0], 1e-6);
        let e = read(
            "q.csv",
            b"\"tip_position_m\",\"force_N\"\n\"1\"\n",
            &ReadOptions::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("row 2"), "{e}");
    }

    #[test]
    fn byte_scanner_reads_like_the_general_loop() {
        let texts = [
            "# spring_constant: 0.1\ntime_s,force_N,tip_position_m,segment\n0,1e-9,2e-7,0\n0.5, 2.5e-9 ,1e-7,approach\n1,nan,,1\n",
            "time_s\tforce_N\ttip_position_m\r\n0\t1.5e-10\t3e-7\r\n1\t-2e-10\t1e-7\r\n# note\n2\t4e-10\t2e-7",
            "force_N;tip_position_m;other\n1e-9;3e-7;x\n+2e-9;1E-7;y\n\n3e-9;2e-7;z\n",
        ];
        let opts = ReadOptions::default();
        for text in texts {
            let a = read_scanning("t.csv", text.as_bytes(), &opts, true).unwrap();
            let b = read_scanning("t.csv", text.as_bytes(), &opts, false).unwrap();
            let dump = |c: &[Curve]| format!("{:?}", c[0].segments);
            assert_eq!(dump(&a), dump(&b), "{text}");
            assert!(!a[0].segments.is_empty());
        }
        // Rows the scanner does not take fall back and keep their errors.
        let bad = "force_N,tip_position_m\n1e-9,3e-7\n2e-9x,1e-7\n";
        let e = read("t.csv", bad.as_bytes(), &opts)
            .unwrap_err()
            .to_string();
        assert!(e.contains("row 3") && e.contains("not a number"), "{e}");
    }

    #[test]
    fn quotes_repeats_and_bytes_the_scanner_leaves_to_the_general_loop() {
        let opts = ReadOptions::default();
        // A quoted field under a plain header: the csv crate's reader.
        let c = &read(
            "q.csv",
            b"tip_position_m,force_N,note\n1e-6,0,\"a,b\"\n0,1e-9,x\n",
            &opts,
        )
        .expect("reads")[0];
        assert_eq!(c.segments[0].tip_position, vec![1e-6, 0.0]);
        assert_eq!(c.segments[0].force, vec![0.0, 1e-9]);
        // A repeated column: the last one counts, as in the general loop.
        let c = &read(
            "r.csv",
            b"tip_position_m,force_N,force_N\n1e-6,1,2\n",
            &opts,
        )
        .expect("reads")[0];
        assert_eq!(c.segments[0].force, vec![2.0]);
        // Not UTF-8 in an ignored column is still an error.
        let e = read("u.csv", b"tip_position_m,force_N,x\n1e-6,0,\xff\n", &opts).unwrap_err();
        assert!(e.to_string().contains("UTF-8"), "{e}");
        // A row missing its newline at the end of the file still counts.
        let c = &read("n.csv", b"tip_position_m,force_N\n1e-6,0\n0,1e-9", &opts).expect("reads")[0];
        assert_eq!(c.segments[0].len(), 2);
    }

    #[test]
    fn errors_name_the_problem() {
        let e = read("x.csv", b"", &ReadOptions::default()).unwrap_err();
        assert!(e.to_string().contains("x.csv") && e.to_string().contains("header"));
        let e = read("x.csv", b"time_s,force_N\n0,1\n", &ReadOptions::default()).unwrap_err();
        assert!(e.to_string().contains("position column"), "{e}");
        let e = read(
            "x.csv",
            b"tip_position_m,force_N\n0,abc\n",
            &ReadOptions::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("row 2"), "{e}");
        let e = read(
            "x.csv",
            b"tip_position_m,force_N\n0\n",
            &ReadOptions::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("row 2"), "{e}");
    }
}
