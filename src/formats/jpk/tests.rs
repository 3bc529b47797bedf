//! Unit tests of the JPK reader: the `.properties` syntax, pins on shipped
//! and shared files, calibration overrides, damaged and edited archives.

use super::channels::Conv;
use super::properties::cmp_parts;
use super::view::{Layers, View};
use super::*;
use crate::curve::{Segment, SegmentKind};
use std::io::Read;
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
    // Segment 1 is a plain pause; 2-7 are the modulations, named, with
    // the frequency (Hz) and amplitude (m) of
    // `force-segment-header-info.<n>.settings.segment-settings.frequency`
    // / `.amplitude` in shared-data/header.properties (the same values
    // as `force-scan-map.settings.force-settings.segment.<n>.frequency`
    // in the top header; pyfmreader files them as `modulation` segments
    // but keeps neither number). Point counts as pyfmreader reports them
    // (reference.json).
    let expected: [(f64, usize); 6] = [
        (300.0, 2000),
        (3.0, 2000),
        (100.0, 4000),
        (30.0, 4000),
        (1.0, 1000),
        (10.0, 4000),
    ];
    for c in &curves {
        assert_eq!(c.segments.len(), 9);
        assert_eq!(c.segments[1].name, None);
        assert_eq!(c.segments[1].modulation, None);
        for (s, (frequency, points)) in c.segments[2..8].iter().zip(expected) {
            assert_eq!(s.name.as_deref(), Some("modulation"));
            assert_eq!(s.len(), points);
            let m = s.modulation.expect("modulation parameters");
            assert_eq!(m.frequency, frequency);
            assert_eq!(m.amplitude, Some(1.5000000000000002e-8));
        }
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
