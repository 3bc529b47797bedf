//! Pins on the Optics11 exports of `../shared/data/formats` (the MIT one
//! is also in `tests/data/`). Segment boundaries come from the header's
//! protocol; where another reader agrees it is named.
use super::*;
use crate::formats::test_support::{cuts_and_flips, load_format, repo_file};

fn curve(name: &str, bytes: &[u8]) -> Curve {
    match read(name, bytes, &ReadOptions::default()) {
        Ok(mut c) => c.remove(0),
        Err(e) => panic!("{e}"),
    }
}

fn kinds(c: &Curve) -> Vec<(SegmentKind, usize)> {
    c.segments.iter().map(|s| (s.kind, s.len())).collect()
}

use SegmentKind::{Approach, Pause, Retract};

#[test]
fn chiaro_v3_4_displacement_control_without_chiaro_device_check() {
    let name = "softmech_optics11_new_new.txt";
    let Some(b) = repo_file(&format!("tests/data/{name}")) else {
        panic!("tests/data/{name} missing")
    };
    assert!(detect(&b));
    let c = curve(name, &b);
    // Profile D[Z] 0, 10000, 10000, 0, 0 nm over 0.5, 2, 1, 2, 0.5 s at
    // 1 kHz: the 0.5 s baseline joins the approach, the 10 µm hold is a
    // pause, the unloading and the tail are the retract.
    assert_eq!(
        kinds(&c),
        [(Approach, 2500), (Pause, 1000), (Retract, 2682)]
    );
    let a = &c.segments[0];
    // First data row: 0.000000 -0.020499 0.000000 -60.290531 -1.539604.
    assert_eq!(a.time[0], 0.0);
    assert!((a.force[0] + 0.020499e-6).abs() < 1e-18);
    assert!((a.height_piezo[0] - 1.539604e-9).abs() < 1e-20);
    // The displacement ramp ends at ≈ 10 µm of piezo travel.
    assert!((a.height_piezo[2499] + 9.73095134e-6).abs() < 1e-15);
    let m = &c.meta;
    assert_eq!(m.spring_constant, Some(0.34));
    assert_eq!(m.instrument.as_deref(), Some("Chiaro"));
    assert_eq!(m.software.as_deref(), Some("Chiaro V3.4.1"));
    // The instrument's own fit: E[eff] (Pa) 13816.533.
    assert_eq!(m.modulus_reported, Some(13816.533));
    assert!(m.tip_radius.is_some_and(|r| (r - 22e-6).abs() < 1e-18));
}

#[test]
fn piuma_v3_4_old_matches_nanoprepare() {
    let Some(b) = load_format("nanoprepare_piuma_old.txt") else {
        return;
    };
    // afmformats and python-chiaro reject this Piuma file.
    assert!(detect(&b));
    let c = curve("old.txt", &b);
    // NanoPrepare cuts 500/2000/1000/2000/500 at the protocol nodes;
    // here the baseline joins the approach and the tail the retract.
    assert_eq!(
        kinds(&c),
        [(Approach, 2500), (Pause, 1000), (Retract, 2717)]
    );
    // NanoPrepare's approach segment ends on 1.21179e-07 N at 2.499 s.
    let a = &c.segments[0];
    assert!((a.force[2499] - 1.21179e-7).abs() < 1e-18);
    assert!((a.time[2499] - 2.499).abs() < 1e-12);
    // NanoPrepare: k 0.027, tip radius 30.5 µm, x 0.9 mm, y 0.1 mm.
    let m = &c.meta;
    assert_eq!(m.spring_constant, Some(0.027));
    assert!(m.tip_radius.is_some_and(|r| (r - 3.05e-5).abs() < 1e-18));
    assert!(m.position_x.is_some_and(|x| (x - 9e-4).abs() < 1e-15));
    assert_eq!(m.instrument.as_deref(), Some("Piuma"));
    assert_eq!(m.modulus_reported, Some(16715.981));
}

#[test]
fn piuma_v3_5_step_times() {
    let Some(b) = load_format("nanoprepare_piuma_new.txt") else {
        return;
    };
    let c = curve("new.txt", &b);
    // `Step absolute end times (s) 1.071,2.074,3.084` cut the steps
    // D[Z] 10000, 10000, 0 nm.
    assert_eq!(
        kinds(&c),
        [(Approach, 1071), (Pause, 1003), (Retract, 1155)]
    );
    assert!((c.segments[1].time[0] - 1.071).abs() < 1e-12);
    assert!((c.segments[2].time[0] - 2.074).abs() < 1e-12);
    assert_eq!(c.meta.spring_constant, Some(0.24));
    assert_eq!(c.meta.modulus_reported, Some(450.795));
}

#[test]
fn chiaro_2020_layout_without_device_line() {
    let Some(b) = load_format("nanoprepare_10_wv_pc_PEGFN_S-1_X-1_Y-1_I-1.txt") else {
        return;
    };
    assert!(detect(&b));
    let c = curve("2020.txt", &b);
    // `Piezo Indentation Sweep Settings` D[Z] 0, 10000, 10000, 0, 0.
    assert_eq!(
        kinds(&c),
        [(Approach, 2500), (Pause, 1000), (Retract, 2816)]
    );
    assert_eq!(c.meta.instrument, None);
    assert_eq!(c.meta.spring_constant, Some(0.032));
    assert_eq!(c.meta.modulus_reported, Some(26567.836));
}

#[test]
fn dma_oscillations_are_their_own_segments() {
    let Some(b) = load_format("cellmechdma_sample1_dma_S-1_X-1_Y-1_I-1.txt") else {
        return;
    };
    let c = curve("dma.txt", &b);
    // CellMechLab's dma reader: 35798 samples, oscillation windows
    // starting 8.178, 20.233, 27.240, 30.256 s and ending 18.230,
    // 25.239, 28.244, 30.760 s; the load reaches 1 µm depth by
    // SMDuration 3.1 s + loading 0.1 s.
    let n: usize = c.segments.iter().map(Segment::len).sum();
    assert_eq!(n, 35798);
    let k = kinds(&c);
    assert_eq!(k.len(), 10);
    assert_eq!(k[0], (Approach, 3200));
    assert!(k[1..9].iter().all(|(kind, _)| *kind == Pause));
    assert_eq!(k[9].0, Retract);
    for (seg, start) in [
        (2, 8.178),
        (4, 20.233),
        (6, 27.240),
        (8, 30.256),
        (9, 30.760),
    ] {
        assert!(
            (c.segments[seg].time[0] - start).abs() < 1e-9,
            "segment {seg}"
        );
    }
    // Named: a relaxation before each oscillation. Each oscillation has
    // the Freq (Hz) and Amp (nm) of its `Profile:` line (`Time 5.100 Freq
    // 0.500 Periods 5.000 Amp 200.000 Relaxation 2.000`, …; CellMechLab's
    // dma reader parses the same four lines). Physical checks on the
    // samples: each window lasts Periods / Freq (10.05 s = 5 / 0.5 Hz,
    // 5.01 s = 5 / 1 Hz, …), and half the 1-99 % range of the
    // indentation, piezo − cantilever, in the windows is 201.7, 202.0,
    // 205.5 and 207.4 nm: the 200 nm Amp is the indentation amplitude.
    let expected = [0.5, 1.0, 5.0, 10.0];
    for (w, frequency) in expected.iter().enumerate() {
        let relax = &c.segments[1 + 2 * w];
        let osc = &c.segments[2 + 2 * w];
        assert_eq!(relax.name.as_deref(), Some("relaxation"));
        assert_eq!(relax.modulation, None);
        assert_eq!(osc.name.as_deref(), Some("oscillation"));
        let m = osc.modulation.expect("oscillation parameters");
        assert_eq!(m.frequency, *frequency);
        assert_eq!(m.amplitude, Some(200.0 * 1e-9));
        let duration = osc.time[osc.len() - 1] - osc.time[0];
        assert!(
            (duration * frequency - 5.0).abs() < 0.06,
            "window {w}: {duration} s"
        );
        let mut ind: Vec<f64> = osc.tip_position.iter().map(|t| -t).collect();
        ind.sort_by(f64::total_cmp);
        let n = ind.len();
        let half_range = (ind[n * 99 / 100] - ind[n / 100]) / 2.0;
        assert!(
            (half_range / 200e-9 - 1.0).abs() < 0.05,
            "window {w}: amplitude {half_range} m"
        );
    }
    assert_eq!(c.segments[0].name, None);
    assert_eq!(c.segments[9].name, None);
    assert_eq!(c.meta.spring_constant, Some(3.6));
    assert_eq!(c.meta.modulus_reported, Some(1011699.784));
}

#[test]
fn corrupt_piuma_exports_never_panic() {
    let name = "softmech_optics11_new_new.txt";
    let Some(b) = repo_file(&format!("tests/data/{name}")) else {
        return;
    };
    cuts_and_flips(&b, 80, 80, 41, |bytes, _| {
        match read("bad.txt", bytes, &ReadOptions::default()) {
            Ok(c) => assert!(!c.is_empty()),
            Err(FormatError::Malformed { path, .. })
            | Err(FormatError::MissingMetadata { path, .. }) => assert_eq!(path, "bad.txt"),
            Err(e) => panic!("{e}"),
        }
    });
}
