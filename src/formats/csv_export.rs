//! Writing a [`Curve`] as the plain CSV that [`super::csv`] reads back
//! (`afmfit export`): any curve a reader opens becomes a file `afmfit fit`
//! takes, and two readers can be compared through it.
//!
//! The file, in this order:
//!
//! - `# key: value` metadata lines, each only when known: `source` (the
//!   original file) and `curve_index`, `source_format` (the reader that
//!   opened it), `spring_constant_N_per_m`, `sensitivity_m_per_V`,
//!   `tip_radius_m`, `speed_approach_m_per_s`, `speed_retract_m_per_s`,
//!   `sampling_rate_Hz`, `setpoint_N`, `position_x_m`, `position_y_m`,
//!   `grid_column`, `grid_row`, `instrument`, `software`, `date`,
//!   `modulus_reported_Pa`; then per named segment `segment_<i>_name`,
//!   `segment_<i>_modulation_frequency_Hz` and
//!   `segment_<i>_modulation_amplitude_m` (`i` counts the written
//!   segments from 0);
//! - a header row of the SI columns some segment has (`time_s`,
//!   `height_measured_m`, `height_piezo_m`, `deflection_m`,
//!   `deflection_V`, `force_N`, `tip_position_m`), then `segment` (the
//!   kind: `approach`, `retract`, `pause`) and `segment_index`;
//! - one row per sample, segments in order.
//!
//! Numbers are written in Rust's shortest round-trip form (`{:e}`:
//! `1.5000000000000002e-8`), so reading the file back gives every sample
//! bit for bit. A column a segment does not have, and a NaN, is an empty
//! field; segments without samples are not written. The CSV reader
//! leaves a column of a segment empty when all its fields are, so the
//! columns a segment has come back as they were.

use crate::curve::{Curve, Segment};
use std::io::{self, Write};

/// A column of a segment.
type ColumnOf = fn(&Segment) -> &Vec<f64>;

/// The SI columns in file order: header name and the column of a segment.
const COLUMNS: [(&str, ColumnOf); 7] = [
    ("time_s", |s| &s.time),
    ("height_measured_m", |s| &s.height_measured),
    ("height_piezo_m", |s| &s.height_piezo),
    ("deflection_m", |s| &s.deflection),
    ("deflection_V", |s| &s.deflection_volts),
    ("force_N", |s| &s.force),
    ("tip_position_m", |s| &s.tip_position),
];

/// Writes `curve` as CSV to `w` (see the module documentation for the
/// layout). The caller buffers `w`.
///
/// ```
/// use afmfit::formats::{csv, csv_export, ReadOptions};
/// let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 1);
/// let mut bytes = Vec::new();
/// csv_export::write_curve(&mut bytes, &curve)?;
/// let back = csv::read("c.csv", &bytes, &ReadOptions::default()).unwrap().remove(0);
/// assert_eq!(back.segments[0].force, curve.segments[0].force);
/// # Ok::<(), std::io::Error>(())
/// ```
///
/// # Errors
///
/// The I/O error of `w`.
pub fn write_curve<W: Write>(w: &mut W, curve: &Curve) -> io::Result<()> {
    let segments: Vec<&Segment> = curve.segments.iter().filter(|s| !s.is_empty()).collect();
    write_metadata(w, curve, &segments)?;
    let columns: Vec<&(&str, ColumnOf)> = COLUMNS
        .iter()
        .filter(|(_, col)| segments.iter().any(|s| !col(s).is_empty()))
        .collect();
    for (name, _) in &columns {
        write!(w, "{name},")?;
    }
    writeln!(w, "segment,segment_index")?;
    for (i, s) in segments.iter().enumerate() {
        let kind = s.kind.to_string();
        for row in 0..s.len() {
            for (_, col) in &columns {
                if let Some(v) = col(s).get(row).filter(|v| !v.is_nan()) {
                    write!(w, "{v:e}")?;
                }
                w.write_all(b",")?;
            }
            writeln!(w, "{kind},{i}")?;
        }
    }
    Ok(())
}

/// The `# key: value` lines of the curve and its named segments.
fn write_metadata<W: Write>(w: &mut W, curve: &Curve, segments: &[&Segment]) -> io::Result<()> {
    let m = &curve.meta;
    let text = |s: &str| s.replace(['\r', '\n'], " ");
    writeln!(w, "# source: {}", text(&curve.source))?;
    writeln!(w, "# curve_index: {}", curve.index)?;
    if let Some(f) = &m.format {
        writeln!(w, "# source_format: {}", text(f))?;
    }
    let numbers = [
        ("spring_constant_N_per_m", m.spring_constant),
        ("sensitivity_m_per_V", m.sensitivity),
        ("tip_radius_m", m.tip_radius),
        ("speed_approach_m_per_s", m.speed_approach),
        ("speed_retract_m_per_s", m.speed_retract),
        ("sampling_rate_Hz", m.sampling_rate),
        ("setpoint_N", m.setpoint),
        ("position_x_m", m.position_x),
        ("position_y_m", m.position_y),
    ];
    for (key, v) in numbers {
        if let Some(v) = v.filter(|v| !v.is_nan()) {
            writeln!(w, "# {key}: {v:e}")?;
        }
    }
    if let Some((column, row)) = m.grid_index {
        writeln!(w, "# grid_column: {column}")?;
        writeln!(w, "# grid_row: {row}")?;
    }
    for (key, v) in [
        ("instrument", &m.instrument),
        ("software", &m.software),
        ("date", &m.date),
    ] {
        if let Some(v) = v {
            writeln!(w, "# {key}: {}", text(v))?;
        }
    }
    if let Some(e) = m.modulus_reported.filter(|v| !v.is_nan()) {
        writeln!(w, "# modulus_reported_Pa: {e:e}")?;
    }
    for (i, s) in segments.iter().enumerate() {
        if let Some(name) = &s.name {
            writeln!(w, "# segment_{i}_name: {}", text(name))?;
        }
        if let Some(md) = s.modulation {
            writeln!(
                w,
                "# segment_{i}_modulation_frequency_Hz: {:e}",
                md.frequency
            )?;
            if let Some(a) = md.amplitude {
                writeln!(w, "# segment_{i}_modulation_amplitude_m: {a:e}")?;
            }
        }
    }
    Ok(())
}

/// The file name of curve `index` of `source` among `count` curves:
/// the source's file name, `_`, the index zero-padded to the width of the
/// last one, `.csv` (`FV.spm_0042.csv`, `Force.spm_0.csv`).
///
/// ```
/// assert_eq!(afmfit::formats::csv_export::file_name("a/FV.spm", 42, 1024), "FV.spm_0042.csv");
/// ```
pub fn file_name(source: &str, index: usize, count: usize) -> String {
    let base = std::path::Path::new(source)
        .file_name()
        .map_or_else(|| source.to_string(), |n| n.to_string_lossy().into_owned());
    let width = count.saturating_sub(1).max(1).to_string().len();
    format!("{base}_{index:0width$}.csv")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::curve::Metadata;
    use crate::formats::{csv, read_bytes, ReadOptions};
    use std::path::PathBuf;

    /// The curve as the CSV reader reads its export.
    fn round_trip(curve: &Curve) -> Curve {
        let mut bytes = Vec::new();
        write_curve(&mut bytes, curve).unwrap();
        let mut back = csv::read("export.csv", &bytes, &ReadOptions::default())
            .unwrap_or_else(|e| panic!("{}: {e}", curve.name()));
        assert_eq!(back.len(), 1);
        back.remove(0)
    }

    /// Same bits, or both NaN.
    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    /// Asserts that `back` holds every non-empty segment of `curve` sample
    /// for sample (a column of NaNs only comes back empty), with its kind,
    /// name and modulation, and the same metadata but the format.
    fn assert_same(curve: &Curve, back: &Curve) {
        let name = curve.name();
        let segments: Vec<&Segment> = curve.segments.iter().filter(|s| !s.is_empty()).collect();
        assert_eq!(segments.len(), back.segments.len(), "{name}: segments");
        for (i, (a, b)) in segments.iter().zip(&back.segments).enumerate() {
            assert_eq!(
                (a.kind, &a.name, a.modulation),
                (b.kind, &b.name, b.modulation),
                "{name} segment {i}"
            );
            for (column, col) in COLUMNS {
                let (x, y) = (col(a), col(b));
                if x.iter().all(|v| v.is_nan()) {
                    assert!(y.is_empty(), "{name} segment {i} {column}");
                    continue;
                }
                assert_eq!(x.len(), y.len(), "{name} segment {i} {column}");
                if let Some(k) = (0..x.len()).find(|&k| !same(x[k], y[k])) {
                    panic!("{name} segment {i} {column}[{k}]: {} vs {}", x[k], y[k]);
                }
            }
        }
        let expected = Metadata {
            format: Some("csv".into()),
            ..curve.meta.clone()
        };
        assert_eq!(back.meta, expected, "{name}: metadata");
    }

    /// The files of `dir` that are instrument files (not the notes).
    fn files_in(dir: &std::path::Path) -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| {
                let n = p.file_name().unwrap().to_string_lossy().to_string();
                !(n.ends_with(".md") || n == "reference.json")
            })
            .collect();
        v.sort();
        v
    }

    /// Round trip of every curve of every shared format file (issue 17),
    /// of the shipped tests/data and examples/data, bit for bit; maps of
    /// more than 2,000 curves every 64th curve (the PeakForce capture's
    /// 65,536). The shipped `spot3_approach_force_cfo.txt` is a nanite
    /// reference table, not a curve file, and is refused by every reader.
    #[test]
    fn every_file_round_trips_through_the_export() {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let mut files = files_in(&root.join("tests/data"));
        files.extend(files_in(&root.join("examples/data")));
        let shared = root.join("../shared/data/formats");
        if shared.is_dir() {
            files.extend(files_in(&shared));
        } else {
            crate::testing::skip(
                "every_file_round_trips_through_the_export",
                &format!("{} not found (shared files not checked)", shared.display()),
            );
        }
        let mut checked = 0;
        for path in files {
            let name = path.display().to_string();
            if name.ends_with("spot3_approach_force_cfo.txt") {
                continue;
            }
            let bytes = std::fs::read(&path).unwrap();
            let curves = read_bytes(&name, &bytes, &ReadOptions::default())
                .unwrap_or_else(|e| panic!("{e}"));
            let step = if curves.len() > 2000 { 64 } else { 1 };
            for c in curves.iter().step_by(step) {
                assert_same(c, &round_trip(c));
            }
            checked += 1;
        }
        assert!(checked >= 10, "{checked} files");
    }

    /// Named segments and every metadata field survive, and the fit of the
    /// read-back curve is the fit of the original.
    #[test]
    fn metadata_names_and_fits_survive() {
        let mut c = crate::synth::synthesize(&crate::synth::SynthParams::default(), 2);
        c.meta = Metadata {
            spring_constant: Some(0.05),
            sensitivity: Some(3.8481407868505814e-8),
            tip_radius: Some(2.5e-6),
            speed_approach: Some(5e-6),
            speed_retract: Some(4e-6),
            sampling_rate: Some(2000.0),
            setpoint: Some(1e-9),
            position_x: Some(-9.70412779931881e-6),
            position_y: Some(1.0 / 3.0),
            grid_index: Some((3, 17)),
            instrument: Some("JPK00758-CellHesion-200".into()),
            software: Some("NanoScope 9.20 (0x09200000)".into()),
            date: Some("2021-11-05 17:37:32.633 +0100".into()),
            format: Some("jpk".into()),
            modulus_reported: Some(1011699.784),
        };
        let mut pause = Segment::new(crate::curve::SegmentKind::Pause);
        pause.name = Some("modulation".into());
        pause.modulation = Some(crate::curve::Modulation {
            frequency: 300.0,
            amplitude: Some(1.5000000000000002e-8),
        });
        pause.force = vec![1e-9, f64::NAN, 2e-9];
        pause.height_measured = vec![0.0, -0.0, 5e-324];
        pause.time = vec![f64::NAN; 3];
        let mut hold = pause.clone();
        hold.name = Some("hold".into());
        hold.modulation = None;
        let retract = c.segments.pop().unwrap();
        c.segments.extend([
            pause,
            hold,
            Segment::new(crate::curve::SegmentKind::Pause),
            retract,
        ]);
        let back = round_trip(&c);
        assert_same(&c, &back);
        assert_eq!(back.segments.len(), 4);
        let opts = crate::pipeline::PipelineOptions::default();
        let rows = |c: &Curve| {
            crate::pipeline::run_curve(c, &opts)
                .into_iter()
                .map(|r| {
                    let mut row = crate::fit::FitRow::from(r);
                    row.fit_time_s = 0.0;
                    format!("{row:?}")
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(rows(&c), rows(&back));
    }

    #[test]
    fn file_names_pad_the_index() {
        assert_eq!(file_name("dir/Force.spm", 0, 1), "Force.spm_0.csv");
        assert_eq!(
            file_name("x.jpk-force-map", 7, 16),
            "x.jpk-force-map_07.csv"
        );
        assert_eq!(file_name("map", 65535, 65536), "map_65535.csv");
    }
}
