//! Pins on the NanoScope example files. Files copied into `tests/data/`
//! (Apache-2.0 / MIT, see its SOURCES.md) run on a fresh clone; the large
//! ones are read from `../shared/data/formats/` and skip without it.
//! Each pinned value names its source: the independent reader in
//! `shared/data/formats/reference.json` that agrees, or the physical check.

use super::*;
use crate::formats::test_support::{cuts_and_flips, load_format, repo_file};

fn rel(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1e-300)
}

fn read_ok(name: &str, bytes: &[u8]) -> Vec<Curve> {
    match read(name, bytes, &ReadOptions::default()) {
        Ok(c) => c,
        Err(e) => panic!("{name}: {e}"),
    }
}

fn copied(file: &str) -> Vec<u8> {
    repo_file(&format!("tests/data/{file}")).unwrap_or_else(|| panic!("tests/data/{file} missing"))
}

/// (max − first) of the approach force: the rise from the baseline to the
/// turnaround, which a relative trigger fixes.
fn approach_rise(c: &Curve) -> f64 {
    let a = &c.segments[0];
    assert_eq!(a.kind, SegmentKind::Approach);
    let max = a.force.iter().copied().fold(f64::MIN, f64::max);
    max - a.force[0]
}

#[test]
fn single_ramp_force_spm() {
    let b = copied("nanoscopepy_Force.spm");
    let cs = read_ok("Force.spm", &b);
    assert_eq!(cs.len(), 1);
    let c = &cs[0];
    let m = &c.meta;
    // k: the two deflection sections say 10 and 13.8772; ForceDeflSens /
    // DeflSens = 219 / 21.9 = 10 N/m decides (module doc). pyfmreader and
    // nanoforce take the last section (13.8772).
    assert_eq!(m.spring_constant, Some(10.0));
    // pyfmreader: deflection sensitivity 2.19e-08 m/V, speed 4.8828096e-07 m/s.
    assert!(rel(m.sensitivity.unwrap_or(0.0), 2.19e-8, 1e-12));
    assert!(rel(m.speed_approach.unwrap_or(0.0), 4.8828096e-7, 1e-7));
    assert_eq!(c.segments.len(), 2);
    let (a, r) = (&c.segments[0], &c.segments[1]);
    assert_eq!(
        (a.kind, a.len(), r.kind, r.len()),
        (SegmentKind::Approach, 1024, SegmentKind::Retract, 1024)
    );
    // nanoforce reads the same stored integers in stored order with k =
    // 13.8772: its first approach force −8.2625716125e-08 N is our last
    // (the turnaround; the extend is stored backwards), scaled by 10/13.8772.
    assert!(rel(a.force[1023], -8.2625716125e-08 * 10.0 / 13.8772, 1e-9));
    // Its last stored sample (−996 LSB) is our first in time.
    assert!(rel(a.force[0], -996.0 * 0.000375 * 21.9e-9 * 10.0, 1e-12));
    // nanoforce's first retract force −8.3765381175e-08 (k 13.8772): the
    // retract is kept in stored order.
    assert!(rel(r.force[0], -8.3765381175e-08 * 10.0 / 13.8772, 1e-9));
    // pyfmreader: the synthesised ramp 50 nm in 1024 steps (its last
    // height 4.9951175871093747e-08 m is our first, far from the surface)
    // and its time axis (last 0.10230006894205695 s).
    assert!(rel(a.height_piezo[0], 4.9951175871093747e-08, 1e-9));
    assert_eq!(a.height_piezo[1023], 0.0);
    assert!(rel(a.time[1023], 0.10230006894205695, 1e-9));
    // Physics: a relative trigger of 0.1 V: the rise to the turnaround is
    // 0.1 V × 21.9 nm/V × 10 N/m = 21.9 nN (271 LSB = 0.1016 V: the
    // first sample carries a few LSB of noise).
    assert!(rel(approach_rise(c), 0.1 * 21.9e-9 * 10.0, 0.03));
    assert!(rel(m.setpoint.unwrap_or(0.0), 21.9e-9, 1e-9));
    assert_eq!(m.software.as_deref(), Some("NanoScope 8.15 (0x08150303)"));
    assert_eq!(m.instrument.as_deref(), Some("MultiMode 8"));
}

#[test]
fn sapphire_001_takes_k_of_the_deflection_section() {
    let b = copied("scifidatasets_BrukerReader_ForceCurve_Sapphire_TAP525.001");
    let cs = read_ok("Sapphire.001", &b);
    let c = &cs[0];
    // k of the deflection section (90), not the Height Sensor one
    // (0.0677954, which pyfmreader and nanoforce take).
    assert_eq!(c.meta.spring_constant, Some(90.0));
    // pyfmreader: sensitivity, speed, time axis (last 0.48544936134289546 s).
    assert!(rel(c.meta.sensitivity.unwrap_or(0.0), 7.276923e-08, 1e-12));
    assert!(rel(
        c.meta.speed_approach.unwrap_or(0.0),
        1.2335544000000003e-06,
        1e-9
    ));
    let a = &c.segments[0];
    assert_eq!((a.len(), c.segments[1].len()), (512, 512));
    assert!(rel(a.time[511], 0.48544936134289546, 1e-9));
    // SciFiReaders' raw first stored deflection 537 LSB is our turnaround.
    assert!(rel(
        a.force[511],
        537.0 * 0.000375 * 72.76923e-9 * 90.0,
        1e-12
    ));
    // Its raw z axis (Height Sensor) 2411 … 766 LSB: measured height, turned
    // so the base moves down on approach (2411 × 0.000375 V × 960.1708 nm/V).
    assert!(rel(
        a.height_measured[511],
        -2411.0 * 0.000375 * 960.1708e-9,
        1e-9
    ));
    assert!(a.height_measured[0] > a.height_measured[511]);
    // Physics: the 0.2061311 V relative trigger (pyfmreader's baseline-
    // corrected turnaround is 0.211125 V).
    assert!(rel(approach_rise(c), 0.2061311 * 72.76923e-9 * 90.0, 0.05));
}

#[test]
fn force_volume_fv_spm() {
    let Some(b) = load_format("nanoscopepy_FV.spm") else {
        return;
    };
    let cs = read_ok("FV.spm", &b);
    // magic-afm and pyfmreader: 1024 curves on a 32 × 32 grid, k 10 N/m,
    // sensitivity 2.2e-8 m/V, scan size 2.5 µm.
    assert_eq!(cs.len(), 1024);
    assert_eq!(cs[0].meta.grid_index, Some((0, 0)));
    assert_eq!(cs[1].meta.grid_index, Some((1, 0)));
    assert_eq!(cs[1023].meta.grid_index, Some((31, 31)));
    assert_eq!(cs[0].meta.spring_constant, Some(10.0));
    assert!(rel(cs[0].meta.sensitivity.unwrap_or(0.0), 2.2e-8, 1e-12));
    // Cell centres: X Offset 176 nm − 2.5 µm/2 + 2.5 µm/64.
    assert!(rel(
        cs[0].meta.position_x.unwrap_or(0.0),
        176e-9 - 1.25e-6 + 2.5e-6 / 64.0,
        1e-9
    ));
    assert!(rel(
        cs[1023].meta.position_y.unwrap_or(0.0),
        -488e-9 + 1.25e-6 - 2.5e-6 / 64.0,
        1e-9
    ));
    // The −32768 fill at the unrecorded far end of curve 0's extend (10
    // samples, observed) is dropped; curve 1023 has none.
    assert_eq!(cs[0].segments[0].len(), 1014);
    assert_eq!(cs[1023].segments[0].len(), 1024);
    assert!(cs.iter().all(|c| c.segments[0]
        .force
        .iter()
        .all(|f| *f > -32768.0 * 0.000375 * 22e-9 * 10.0 * 0.9)));
    // pyfmreader: time axis last 0.4859248248483932 s, ramp 80 nm (its last
    // height 7.992187330166016e-08 m is our first).
    let a = &cs[1023].segments[0];
    assert!(rel(a.time[1023], 0.4859248248483932, 1e-9));
    assert!(rel(a.height_piezo[0], 7.992187330166016e-08, 1e-9));
    // Physics: the 0.1 V relative trigger.
    assert!(rel(approach_rise(&cs[1023]), 0.1 * 22e-9 * 10.0, 0.05));
}

#[test]
fn force_volume_9_20_counts_times_256() {
    let Some(b) = load_format("pyfmreader_20200903_Egel2.0_00023.spm") else {
        return;
    };
    let cs = read_ok("Egel2.spm", &b);
    // magic-afm: 256 curves, 16 × 16; pyfmreader: k 0.1332, sensitivity
    // 2.739e-8, speed 4.069006164e-6 m/s, ramp 2 µm, time last 0.491040435152914 s.
    assert_eq!(cs.len(), 256);
    assert_eq!(cs[255].meta.grid_index, Some((15, 15)));
    let m = &cs[0].meta;
    assert_eq!(m.spring_constant, Some(0.1332));
    assert!(rel(m.sensitivity.unwrap_or(0.0), 2.739e-8, 1e-12));
    assert!(rel(m.speed_approach.unwrap_or(0.0), 4.069006164e-6, 1e-9));
    let a = &cs[0].segments[0];
    assert_eq!((a.len(), cs[0].segments[1].len()), (1024, 1024));
    assert!(rel(a.time[1023], 0.491040435152914, 1e-9));
    assert!(rel(a.height_piezo[0], 1.9980465574104493e-06, 1e-9));
    // Physics decides the ×256: the 1.2 V relative trigger is met only
    // after dividing the int32 words by 256 (readers that do not divide,
    // e.g. magic-afm, report a 8.5 µm deflection on a 2 µm ramp).
    let trig = 1.2 * 27.39e-9 * 0.1332;
    for c in [&cs[0], &cs[1], &cs[255]] {
        assert!(rel(approach_rise(c), trig, 0.05), "curve {}", c.index);
    }
    // Stored word 832768 (= 3253 × 256) at the turnaround of curve 0.
    assert!(rel(
        a.force[1023],
        832768.0 / 256.0 * 0.000375 * 27.39e-9 * 0.1332,
        1e-12
    ));
}

#[test]
fn peakforce_capture_has_its_own_grid() {
    let Some(b) = load_format("nanoscopepy_PeakForce.pfc") else {
        return;
    };
    let cs = read_ok("PeakForce.pfc", &b);
    // Data length 33554432 = 256 × 256 curves × 256 samples × 2 bytes: the
    // force/line grid, not the 512 × 512 image (magic-afm, pyfmreader and
    // SciFiReaders assume the image grid and fail on this file).
    assert_eq!(cs.len(), 65536);
    assert_eq!(cs[65535].meta.grid_index, Some((255, 255)));
    assert_eq!(cs[0].meta.spring_constant, Some(10.6));
    assert!(rel(cs[0].meta.sensitivity.unwrap_or(0.0), 18.35e-9, 1e-12));
    for c in [&cs[0], &cs[1], &cs[65535]] {
        let (a, r) = (&c.segments[0], &c.segments[1]);
        assert_eq!((a.len(), r.len()), (128, 128));
        // Physics: after the Sync Distance rotation the approach ends at
        // the deflection maximum of the period (the bottom of the drive).
        let max = a
            .force
            .iter()
            .chain(&r.force)
            .copied()
            .fold(f64::MIN, f64::max);
        assert_eq!(a.force[127], max, "curve {}", c.index);
        assert!(rel(a.height_piezo[127], -70e-9, 1e-12));
        // One 2 kHz period over 256 samples.
        assert!(rel(r.time[127], 255.0 / 512000.0, 1e-12));
    }
    // Stored raw values (observed): curve 0's peak is 1102 LSB.
    assert!(rel(
        cs[0].segments[0].force[127],
        1102.0 * 0.000375 * 18.35e-9 * 10.6,
        1e-12
    ));
}

#[test]
fn hold_ramp_forcehold_spm() {
    let b = copied("nanoscopepy_ForceHold.spm");
    let cs = read_ok("ForceHold.spm", &b);
    let c = &cs[0];
    // Data length 33808 = (4096 + 260 + 4096) × 4 bytes (Bytes/pixel says 2
    // for the deflection): extend, a 260-sample hold (`Hold Samples`), retract.
    let kinds: Vec<_> = c.segments.iter().map(|s| (s.kind, s.len())).collect();
    assert_eq!(
        kinds,
        [
            (SegmentKind::Approach, 4096),
            (SegmentKind::Pause, 260),
            (SegmentKind::Retract, 4096)
        ]
    );
    assert_eq!(c.meta.spring_constant, Some(0.01));
    let names: Vec<_> = c.segments.iter().map(|s| s.name.as_deref()).collect();
    assert_eq!(names, [None, Some("hold"), None]);
    let (a, h) = (&c.segments[0], &c.segments[1]);
    // Physics: the 1.585879 V relative trigger with plain counts (÷ 1).
    assert!(rel(approach_rise(c), 1.585879 * 63.05653e-9 * 0.01, 0.05));
    // The hold starts where the reversed extend ends (stored first word
    // 2099 LSB, hold's first 2108 LSB): evidence for the extend order.
    assert!(rel(
        a.force[4095],
        2099.0 * 0.000375 * 63.05653e-9 * 0.01,
        1e-12
    ));
    assert!(rel(
        h.force[0],
        2108.0 * 0.000375 * 63.05653e-9 * 0.01,
        1e-12
    ));
    // The Height Sensor (Bytes/pixel 4, 5.72205e-9 V/LSB) moves the base
    // down by the 500 nm ramp (17.64914 V × 28.33 nm/V) during the approach.
    let drop = a.height_measured[0] - a.height_measured[4095];
    assert!(rel(drop, 17.64914 * 28.33e-9, 0.05), "{drop}");
    // Hold time 0.1 s over 260 samples, after the 0.4915 s extend.
    assert!(rel(h.time[259] - h.time[0], 0.1 * 259.0 / 260.0, 1e-9));
}

#[test]
fn hold_sweep_forceholdsweep_spm() {
    let Some(b) = load_format("nanoscopepy_ForceHoldSweep.spm") else {
        return;
    };
    let cs = read_ok("ForceHoldSweep.spm", &b);
    let kinds: Vec<_> = cs[0].segments.iter().map(|s| (s.kind, s.len())).collect();
    // 6176 bytes = (512 + 520 + 512) × 4; its `Segment Samples` list is not
    // used (`Use Ramp Script: No`, and it does not fit the data).
    assert_eq!(
        kinds,
        [
            (SegmentKind::Approach, 512),
            (SegmentKind::Pause, 520),
            (SegmentKind::Retract, 512)
        ]
    );
    assert_eq!(cs[0].meta.spring_constant, Some(7.066));
    // Physics: the 0.02127277 V trigger (hard scale 6.25e-5 V/LSB).
    assert!(rel(
        approach_rise(&cs[0]),
        0.02127277 * 66.51697e-9 * 7.066,
        0.1
    ));
}

#[test]
fn ramp_script_segments_script_spm() {
    let b = copied("nanoscopepy_Script.spm");
    let cs = read_ok("Script.spm", &b);
    let c = &cs[0];
    use SegmentKind::{Approach, Pause, Retract};
    // `Segment Samples` 1041, 2083, 1250, 2083, 1250, 2083, 1041 (sum × 4
    // = Data length 43324); ramp sizes +8000, +200, −200, −5000 nm, holds
    // between.
    let kinds: Vec<_> = c.segments.iter().map(|s| (s.kind, s.len())).collect();
    assert_eq!(
        kinds,
        [
            (Approach, 1041),
            (Pause, 2083),
            (Approach, 1250),
            (Pause, 2083),
            (Retract, 1250),
            (Pause, 2083),
            (Retract, 1041)
        ]
    );
    // The script's holds (no Z ramp, no modulation frequency) are named.
    for (i, s) in c.segments.iter().enumerate() {
        let hold = s.kind == Pause;
        assert_eq!(s.name.as_deref(), hold.then_some("hold"), "segment {i}");
        assert_eq!(s.modulation, None);
    }
    // Segments are stored in time order: each starts where the last ended
    // (within 100 LSB of deflection = 1.1 pN·…; observed 681 → 726).
    for w in c.segments.windows(2) {
        let (end, start) = (w[0].force[w[0].len() - 1], w[1].force[0]);
        assert!(
            (end - start).abs() < 100.0 * 0.000375 * 29.184e-9 * 0.1,
            "{end} {start}"
        );
    }
    // Durations from `Segment Duration` (0.5 s, 5 s, 0.02 s, …).
    assert!(rel(c.segments[1].time[0], 0.5, 1e-12));
    assert!(rel(c.segments[2].time[0], 5.5, 1e-12));
    // The +200 nm ramp of segment 2 moves the measured base down 200 nm.
    let s = &c.segments[2];
    assert!(rel(
        s.height_measured[0] - s.height_measured[1249],
        200e-9,
        0.05
    ));
}

#[test]
fn ramp_script_with_modulations() {
    let Some(b) = load_format("nanoscopepy_ScriptModulation.spm") else {
        return;
    };
    let cs = read_ok("ScriptModulation.spm", &b);
    let kinds: Vec<_> = cs[0].segments.iter().map(|s| s.kind).collect();
    // 15 segments: a 135 nm approach, 13 holds and modulations (no Z ramp),
    // a −200 nm retract. k 2.82036 (= ForceDeflSens / DeflSens).
    assert_eq!(kinds.len(), 15);
    assert_eq!(kinds[0], SegmentKind::Approach);
    assert!(kinds[1..14].iter().all(|k| *k == SegmentKind::Pause));
    assert_eq!(kinds[14], SegmentKind::Retract);
    // Named by the header: `Segment Modulation Frequency` 0, 0, 5, 0, 10,
    // 0, 20, 0, 10, 0, 20, 0, 30, 0, 0 (Hz): a segment without a ramp is
    // a modulation where it is above 0, else a hold. The amplitudes are
    // given in pN and V (`200000 pN`, `0.2 V`, …), not a length: none kept.
    let c = &cs[0];
    let mut modulated = Vec::new();
    for (i, s) in c.segments.iter().enumerate() {
        match (i, s.name.as_deref()) {
            (0 | 14, name) => assert_eq!(name, None),
            (_, Some("modulation")) => {
                let m = s.modulation.expect("frequency");
                assert_eq!(m.amplitude, None);
                modulated.push((i, m.frequency));
            }
            (_, name) => {
                assert_eq!(name, Some("hold"), "segment {i}");
                assert_eq!(s.modulation, None);
            }
        }
    }
    assert_eq!(
        modulated,
        [
            (2, 5.0),
            (4, 10.0),
            (6, 20.0),
            (8, 10.0),
            (10, 20.0),
            (12, 30.0)
        ]
    );
    // Physics: the frequency is what the signal does. The deflection of
    // segment 2 (1024 samples at 3904 µs = 4.0 s) crosses its mean
    // 2 × 5 Hz × 4.0 s = 40 times.
    let seg = &c.segments[2];
    let mean = seg.deflection.iter().sum::<f64>() / seg.len() as f64;
    let crossings = seg
        .deflection
        .windows(2)
        .filter(|w| (w[0] - mean).signum() != (w[1] - mean).signum())
        .count();
    assert!((38..=42).contains(&crossings), "{crossings} crossings");
    assert_eq!(cs[0].meta.spring_constant, Some(2.82036));
    // `Segment Sample Period` 48 µs for the approach.
    assert!(rel(
        cs[0].meta.sampling_rate.unwrap_or(0.0),
        1.0 / 48e-6,
        1e-9
    ));
}

#[test]
fn user_calibration_overrides_the_file() {
    let b = copied("nanoscopepy_Force.spm");
    let opts = ReadOptions {
        spring_constant: Some(0.5),
        sensitivity: Some(50e-9),
    };
    let cs = read("Force.spm", &b, &opts).unwrap_or_default();
    let a = &cs[0].segments[0];
    assert_eq!(cs[0].meta.spring_constant, Some(0.5));
    assert!(rel(a.force[0], -996.0 * 0.000375 * 50e-9 * 0.5, 1e-12));
}

#[test]
fn suffixes_and_detection() {
    assert!(
        has_suffix("a/b.001") && has_suffix("X.SPM") && has_suffix("c.pfc") && has_suffix("c.999")
    );
    assert!(!has_suffix("c.txt") && !has_suffix("c.1") && !has_suffix("001"));
    assert!(detect(&copied("nanoscopepy_Force.spm")));
    assert!(!detect(b"\\*File list\r\n"));
    let e = read(
        "img.spm",
        b"\\*File list\r\n\\*File list end\r\n",
        &ReadOptions::default(),
    );
    assert!(
        matches!(e, Err(FormatError::Malformed { ref path, .. }) if path == "img.spm"),
        "{e:?}"
    );
}

#[test]
fn corrupt_input_gives_an_error_naming_the_file_or_curves() {
    for file in ["nanoscopepy_Force.spm", "nanoscopepy_Script.spm"] {
        let b = copied(file);
        cuts_and_flips(&b, 60, 200, 17, |bytes, _cut| {
            match read("corrupt.spm", bytes, &ReadOptions::default()) {
                Ok(cs) => assert!(cs.iter().all(|c| !c.segments.is_empty())),
                Err(FormatError::Malformed { path, .. })
                | Err(FormatError::MissingMetadata { path, .. }) => {
                    assert_eq!(path, "corrupt.spm")
                }
                Err(e) => panic!("unexpected error {e}"),
            }
        });
    }
}

#[test]
fn absurd_header_counts_are_errors_not_overflows() {
    let head = "\\*Force file list\r\n\\Version: 0x09300000\r\n\\*Ciao scan list\r\n\\Operating mode: Force\r\n\\@Sens. DeflSens: V 20 nm/V\r\n\\*Ciao force list\r\n\\Use Ramp Script: Yes\r\n\\Segment Samples: 999999999999999, 999999999999999, 999999999999999,\r\n\\*Ciao force image list\r\n\\Data offset: 200\r\n\\Data length: 16\r\n\\Bytes/pixel: 2\r\n\\Samps/line: 999999999999999 999999999999999\r\n\\Spring Constant: 1\r\n\\@4:Image Data: S [DeflectionError] \"Deflection Error\"\r\n\\@4:Z scale: V [Sens. DeflSens] (0.000375 V/LSB) 2.5 V\r\n\\*File list end\r\n\x1a";
    let mut b = head.as_bytes().to_vec();
    b.resize(216, 0);
    match read("absurd.spm", &b, &ReadOptions::default()) {
        Err(FormatError::Malformed { path, .. }) => assert_eq!(path, "absurd.spm"),
        other => panic!("expected Malformed, got {other:?}"),
    }
}

/// The decoder's fast path (kept samples as one range, columns as slice
/// passes) and its general path (a fill value in the middle) give the
/// same samples: a fill word written into the middle of the extend block
/// drops exactly that sample, and the ends' fill values only shorten it.
#[test]
fn a_fill_value_inside_a_segment_drops_that_sample_only() {
    let b = copied("nanoscopepy_Force.spm");
    let before = read_ok("Force.spm", &b);
    let h = Header::parse(&b);
    let channels: Vec<Channel> = h
        .sections_named("Ciao force image list")
        .filter_map(Channel::parse)
        .collect();
    let defl = choose_deflection(&h, &channels).expect("deflection channel");
    assert_eq!(defl.bytes_per_pixel, 2, "Force.spm stores 2-byte counts");
    let stored: usize = defl
        .section
        .list("Samps/line")
        .iter()
        .flatten()
        .map(|&v| v as usize)
        .sum();
    let width = defl.length / stored;
    assert!(width == 2 || width == 4, "{width} bytes per word");
    // Stored position 100 of the extend block, which runs backwards:
    // approach sample (n_ext − 1 − 100) in time order.
    let approach = &before[0].segments[0];
    let n = approach.len();
    let at = defl.offset + 100 * width;
    let mut patched = b.clone();
    let word: &[u8] = if width == 2 {
        &[0x00, 0x80]
    } else {
        &[0, 0x80, 0xff, 0xff]
    };
    patched[at..at + word.len()].copy_from_slice(word);
    let after = read_ok("Force.spm", &patched);
    let a2 = &after[0].segments[0];
    assert_eq!(a2.len(), n - 1, "one sample dropped");
    let gone = n - 1 - 100;
    let mut expect = approach.force.clone();
    expect.remove(gone);
    assert_eq!(a2.force, expect);
    let height = |s: &Segment| [s.height_measured.clone(), s.height_piezo.clone()];
    let mut expect_h = height(approach);
    expect_h.iter_mut().filter(|h| !h.is_empty()).for_each(|h| {
        h.remove(gone);
    });
    assert_eq!(height(a2), expect_h);
    let mut expect_t = approach.time.clone();
    if !expect_t.is_empty() {
        expect_t.remove(gone);
    }
    assert_eq!(a2.time, expect_t);
    // The other segments are untouched.
    assert_eq!(after[0].segments[1..], before[0].segments[1..]);
}
