//! Unit tests of the AFM Workshop reader: singles, maps, calibration,
//! detection, damaged input.

use super::*;
#[allow(unused_imports)]
use crate::formats::test_support::{
    approx, assert_detects_only, assert_force_matches_reference, cuts_and_flips, data_dir, load,
    repo_file,
};

fn placeholder() -> ReadOptions {
    ReadOptions {
        spring_constant: Some(20.0),
        sensitivity: Some(1e-8),
    }
}

const SINGLES: [(&str, usize); 4] = [
    ("fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv", 570),
    ("fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv", 1015),
    ("fmt-afm-workshop-fd_single_2021-01-15.csv", 3369),
    ("fmt-afm-workshop-fd_single_2021-10-22_14.16.csv", 1217),
];
const MAP: &str = "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip";

fn check_force(file: &str, curve: &Curve) {
    assert_force_matches_reference(file, curve);
}

#[test]
fn singles() {
    for (file, n) in SINGLES {
        let Some(bytes) = load(file) else { continue };
        assert!(detect(&bytes), "{file}");
        let curves = read(file, &bytes, &placeholder()).expect(file);
        assert_eq!(curves.len(), 1);
        let c = &curves[0];
        assert_eq!(c.segments.len(), 2);
        assert_eq!(c.segments[0].kind, SegmentKind::Approach);
        assert_eq!(c.segments[1].kind, SegmentKind::Retract);
        for s in &c.segments {
            assert_eq!(s.len(), n, "{file}");
            assert_eq!(s.force.len(), n);
            assert_eq!(s.height_measured.len(), n);
        }
        assert_eq!(c.meta.format.as_deref(), Some("afm-workshop"));
        assert_eq!(c.index, 0);
        check_force(file, c);
    }
}

#[test]
fn values_and_metadata() {
    let file = SINGLES[0].0;
    let Some(bytes) = load(file) else { return };
    let c = &read(file, &bytes, &placeholder()).expect("read")[0];
    // First row: 13843.5800,0.6861,14355.6800,1.2196
    let a = &c.segments[0];
    let r = &c.segments[1];
    assert!((a.height_measured[0] + 13843.58e-9).abs() < 1e-15);
    assert!((a.deflection_volts[0] - 0.6861).abs() < 1e-12);
    assert!((a.force[0] - 0.6861 * 1e-8 * 20.0).abs() < 1e-18);
    assert!((a.deflection[0] - 0.6861e-8).abs() < 1e-18);
    assert!((r.height_measured[0] + 14355.68e-9).abs() < 1e-15);
    assert!((r.force[0] - 1.2196 * 2e-7).abs() < 1e-18);
    assert_eq!(c.meta.spring_constant, Some(20.0));
    assert_eq!(c.meta.sensitivity, Some(1e-8));
    assert!(approx(c.meta.position_x, 25e-6));
    assert!(approx(c.meta.position_y, 25e-6));
    assert_eq!(c.meta.date.as_deref(), Some("2018-08-01 13:06:09"));
    assert_eq!(c.meta.software, None);

    let file = SINGLES[2].0;
    let Some(bytes) = load(file) else { return };
    let c = &read(file, &bytes, &placeholder()).expect("read")[0];
    assert_eq!(c.meta.software.as_deref(), Some("4.0.0.62"));
    assert_eq!(c.meta.date.as_deref(), Some("2021-01-15 13:11:45"));
    assert!(approx(c.meta.speed_approach, 500e-9));
    assert!(approx(c.meta.speed_retract, 500e-9));

    // Force file: values in nN, no calibration needed.
    let file = SINGLES[3].0;
    let Some(bytes) = load(file) else { return };
    let c = &read(file, &bytes, &ReadOptions::default()).expect("read")[0];
    assert!((c.segments[0].force[0] - 0.0531e-9).abs() < 1e-20);
    assert!((c.segments[1].height_measured[0] + 5345.0327e-9).abs() < 1e-15);
    assert_eq!(c.meta.spring_constant, None);
    assert_eq!(c.meta.date.as_deref(), Some("2020-10-22 14:16:20"));
    assert!(approx(c.meta.position_x, 0.5e-6));
}

#[test]
fn missing_calibration() {
    for file in [SINGLES[0].0, SINGLES[2].0, MAP] {
        let Some(bytes) = load(file) else { continue };
        let only_k = ReadOptions {
            spring_constant: Some(20.0),
            sensitivity: None,
        };
        let only_s = ReadOptions {
            spring_constant: None,
            sensitivity: Some(1e-8),
        };
        for (opts, what, flag) in [
            (
                ReadOptions::default(),
                "spring constant",
                "--spring-constant",
            ),
            (only_s, "spring constant", "--spring-constant"),
            (only_k, "sensitivity", "--sensitivity"),
        ] {
            match read(file, &bytes, &opts) {
                Err(FormatError::MissingMetadata {
                    what: w, flag: f, ..
                }) => {
                    assert_eq!(w, what, "{file}");
                    assert_eq!(f, flag);
                }
                other => panic!("{file}: expected MissingMetadata, got {other:?}"),
            }
        }
    }
}

#[test]
fn file_calibration_is_used_unless_default() {
    let text = "Force-Distance Curve\r\nLight Lever Gain, mV/nm:\t2.0\r\n\
                Force Constant, nN/nm:\t0.5\r\n\r\n\
                Extend Z-Sense(nm),Extend T-B(V),Retract Z-Sense(nm),Retract T-B(V)\r\n\
                1,2,3,4\r\n5,6,,\r\n";
    let c = &read("x.csv", text.as_bytes(), &ReadOptions::default()).expect("read")[0];
    assert_eq!(c.meta.spring_constant, Some(0.5));
    assert!(approx(c.meta.sensitivity, 0.5e-6));
    assert_eq!(c.segments[0].len(), 2);
    assert_eq!(c.segments[1].len(), 1);
    assert!((c.segments[0].force[0] - 2.0 * 0.5e-6 * 0.5).abs() < 1e-18);
    // Override wins.
    let c = &read("x.csv", text.as_bytes(), &placeholder()).expect("read")[0];
    assert_eq!(c.meta.spring_constant, Some(20.0));
    assert!((c.segments[1].force[0] - 4.0 * 1e-8 * 20.0).abs() < 1e-18);
}

#[test]
fn map() {
    let Some(bytes) = load(MAP) else { return };
    assert!(detect(&bytes));
    let curves = read(MAP, &bytes, &placeholder()).expect("map");
    assert_eq!(curves.len(), 16);
    for (i, c) in curves.iter().enumerate() {
        assert_eq!(c.index, i);
        assert_eq!(c.source, MAP);
        assert_eq!(c.meta.format.as_deref(), Some("afm-workshop-map"));
        assert_eq!(c.segments.len(), 2);
        assert_eq!(c.segments[0].len(), 391);
        assert_eq!(c.segments[1].len(), 391);
        // Points run row-major over a 4x4 grid.
        let i = i as u32;
        assert_eq!(c.meta.grid_index, Some((i % 4, i / 4)), "curve {i}");
    }
    assert!(approx(curves[5].meta.position_x, 7.333333333333333e-6));
    assert!(approx(curves[5].meta.position_y, 8.333333333333332e-6));
    assert_eq!(curves[0].meta.date.as_deref(), Some("2018-08-01 13:07:00"));
    // Forces vs nanite's preprocessed output for every curve.
    for c in &curves {
        check_force(MAP, c);
    }
}

#[test]
fn detect_rejects_other_formats() {
    assert_detects_only(detect, "fmt-afm-workshop");
}

#[test]
fn corrupt_inputs_never_panic() {
    let mut inputs = Vec::new();
    for file in [SINGLES[0].0, SINGLES[1].0, MAP] {
        if let Some(b) = load(file) {
            inputs.push(b);
        }
    }
    for bytes in &inputs {
        cuts_and_flips(bytes, 300, 200, 0x9E37_79B9_7F4A_7C15, |b, _| {
            let _ = detect(b);
            let _ = read("corrupt", b, &placeholder());
        });
    }
    // Truncated map members are Malformed, not panics.
    if let Some(b) = inputs.last() {
        assert!(read("cut.zip", &b[..b.len() / 2], &placeholder()).is_err());
    }
    for junk in [
        &b""[..],
        b"Force-Distance Curve",
        b"PK\x03\x04",
        b"\xff\xfe\x00",
    ] {
        assert!(read("junk", junk, &placeholder()).is_err());
    }
}
