//! Unit tests of the Chiaro reader: the example file, reference values,
//! overrides, detection, damaged input.

use super::*;
#[allow(unused_imports)]
use crate::formats::test_support::{
    approx, assert_detects_only, cuts_and_flips, data_dir, load, repo_file,
};

const FILE: &str = "fmt-chiaro-txt_AEBP1_Indentation_002.zip";
const MEMBER: &str = "fmt-chiaro-txt_AEBP1_Indentation_002.txt";

/// The `.txt` inside the shared zip.
fn member(zip_bytes: &[u8]) -> Vec<u8> {
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(zip_bytes)).expect("zip");
    use std::io::Read;
    let mut f = zip.by_name(MEMBER).expect("member");
    let mut buf = Vec::new();
    f.read_to_end(&mut buf).expect("read member");
    buf
}

#[test]
fn reads_the_example() {
    let Some(bytes) = load(FILE) else { return };
    assert!(detect(&bytes));
    let curves = read(FILE, &bytes, &ReadOptions::default()).expect("read");
    assert_eq!(curves.len(), 1);
    let c = &curves[0];
    assert_eq!(c.source, FILE);
    assert_eq!(c.segments.len(), 2);
    let (a, r) = (&c.segments[0], &c.segments[1]);
    assert_eq!(a.kind, SegmentKind::Approach);
    assert_eq!(r.kind, SegmentKind::Retract);
    assert_eq!(a.len(), 12664);
    assert_eq!(r.len(), 1163);
    for s in [a, r] {
        let n = s.len();
        for col in [
            &s.time,
            &s.force,
            &s.deflection,
            &s.height_piezo,
            &s.tip_position,
        ] {
            assert_eq!(col.len(), n);
        }
    }
    // 0.000000 -0.000308 0.000000 -16.214418 64.971622 -0.003091
    assert_eq!(a.time[0], 0.0);
    assert!((a.force[0] + 0.000308e-6).abs() < 1e-20);
    assert!((a.deflection[0] + 16.214418e-9).abs() < 1e-20);
    assert!((a.height_piezo[0] + 64.971622e-9).abs() < 1e-20);
    assert!((a.tip_position[0] - (-64.971622e-9 - 16.214418e-9)).abs() < 1e-20);
    // The maximum load (0.049240 uN) ends the approach.
    assert!((a.force[12663] - 0.049240e-6).abs() < 1e-18);
    assert!(a.force.iter().chain(&r.force).all(|&f| f <= a.force[12663]));
    assert!((r.time[1162] - 13.826).abs() < 1e-12);
    let m = &c.meta;
    assert!(approx(m.spring_constant, 0.019));
    assert!(approx(m.setpoint, 0.05e-6));
    assert!(approx(m.speed_approach, 7e-6));
    assert!(approx(m.speed_retract, 7e-6));
    assert!(approx(m.tip_radius, 27.5e-6));
    assert!(approx(m.position_x, 5314.32e-6));
    assert!(approx(m.position_y, 5500.88e-6));
    assert!(m.sampling_rate.is_some_and(|r| (r - 1000.0).abs() < 1e-6));
    assert_eq!(m.grid_index, Some((0, 0)));
    assert_eq!(m.instrument.as_deref(), Some("Chiaro"));
    assert_eq!(m.software.as_deref(), Some("Chiaro V3.5.0"));
    assert_eq!(m.date.as_deref(), Some("12/05/2025 11:20:38"));
    assert_eq!(m.format.as_deref(), Some("chiaro-txt"));
    assert_eq!(m.sensitivity, None);

    // The bare .txt reads the same.
    let txt = member(&bytes);
    assert!(detect(&txt));
    let plain = read(MEMBER, &txt, &ReadOptions::default()).expect("txt");
    assert_eq!(plain[0].segments, c.segments);
}

#[test]
fn force_and_tip_match_reference() {
    let Some(dir) = data_dir() else { return };
    let Some(bytes) = load(FILE) else { return };
    let c = &read(FILE, &bytes, &ReadOptions::default()).expect("read")[0];
    let path = dir
        .join("../reference/preprocessed")
        .join(format!("{FILE}_{MEMBER}_000.csv"));
    let Ok(text) = std::fs::read_to_string(&path) else {
        crate::testing::skip(
            "chiaro reference",
            &format!("no reference {}", path.display()),
        );
        return;
    };
    let rows: Vec<(f64, f64)> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut it = l.split(',').skip(1);
            Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
        })
        .collect();
    let force: Vec<f64> = c.segments.iter().flat_map(|s| s.force.clone()).collect();
    let tip: Vec<f64> = c
        .segments
        .iter()
        .flat_map(|s| s.tip_position.clone())
        .collect();
    assert_eq!(force.len(), rows.len());
    let f_off = force[0] - rows[0].1;
    let x_off = tip[0] - rows[0].0;
    for (i, ((f, x), (rx, rf))) in force.iter().zip(&tip).zip(&rows).enumerate() {
        assert!((f - f_off - rf).abs() <= 1e-15, "force {i}: {f} vs {rf}");
        assert!((x - x_off - rx).abs() <= 1e-14, "tip {i}: {x} vs {rx}");
    }
}

#[test]
fn spring_constant_override_and_missing() {
    let Some(bytes) = load(FILE) else { return };
    let txt = member(&bytes);
    let base = &read(MEMBER, &txt, &ReadOptions::default()).expect("read")[0];
    let opts = ReadOptions {
        spring_constant: Some(0.038),
        sensitivity: None,
    };
    let c = &read(MEMBER, &txt, &opts).expect("read")[0];
    assert_eq!(c.meta.spring_constant, Some(0.038));
    let (f0, f1) = (base.segments[0].force[5000], c.segments[0].force[5000]);
    assert!((f1 - 2.0 * f0).abs() <= 1e-12 * f0.abs());
    assert_eq!(c.segments[0].tip_position, base.segments[0].tip_position);

    let text = String::from_utf8_lossy(&txt).replace("k (N/m)\t0.019", "kk\t0.019");
    match read(MEMBER, text.as_bytes(), &ReadOptions::default()) {
        Err(FormatError::MissingMetadata { what, flag, .. }) => {
            assert_eq!(what, "spring constant");
            assert_eq!(flag, "--spring-constant");
        }
        other => panic!("expected MissingMetadata, got {other:?}"),
    }
}

#[test]
fn detect_rejects_other_formats() {
    assert_detects_only(detect, "fmt-chiaro-txt");
}

#[test]
fn corrupt_inputs_never_panic() {
    let Some(zipped) = load(FILE) else { return };
    let txt = member(&zipped);
    for bytes in [&txt, &zipped] {
        cuts_and_flips(bytes, 300, 60, 0x0DDB_1A5E_5BAD_5EED, |b, _| {
            let _ = detect(b);
            let _ = read("corrupt", b, &ReadOptions::default());
        });
    }
    // Header only, no data; cut before the data header.
    assert!(read("cut", &txt[..1000], &ReadOptions::default()).is_err());
    assert!(read(
        "x",
        b"Device:\tChiaro\nTime (s)\tLoad (uN)\n",
        &ReadOptions::default()
    )
    .is_err());
}
