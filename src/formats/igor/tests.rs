//! Unit tests of the Igor `.ibw` reader: pins, the split, metadata,
//! overrides, byte order, detection, damaged input.

use super::*;
#[allow(unused_imports)]
use crate::formats::test_support::{check_detection, load, repo_file};

const U3: &str = "fmt-igor-fd_U3_3_p10004.ibw";
const SIN: &str = "fmt-igor-fd_SiN_FD_plot.ibw";

fn close(a: f64, b: f64, rtol: f64) -> bool {
    (a - b).abs() <= rtol * b.abs()
}

#[test]
fn u3_pins() {
    let Some(bytes) = load(U3) else { return };
    assert!(detect(&bytes));
    let curves = read(U3, &bytes, &ReadOptions::default()).expect("read");
    assert_eq!(curves.len(), 1);
    let c = &curves[0];
    let m = &c.meta;
    assert_eq!(m.sensitivity, Some(2.0364e-07));
    assert_eq!(m.spring_constant, Some(0.31451));
    assert_eq!(m.setpoint, Some(1.8e-07));
    assert_eq!(m.sampling_rate, Some(2000.0));
    assert_eq!(m.speed_approach, Some(1.9841e-06));
    assert_eq!(m.speed_retract, Some(1.9841e-06));
    assert_eq!(m.instrument.as_deref(), Some("MFP3D"));
    assert_eq!(m.software.as_deref(), Some("Asylum Research 15.00.78"));
    assert_eq!(m.date.as_deref(), Some("2018-05-01 18:18:49"));
    let total: usize = c.segments.iter().map(Segment::len).sum();
    assert_eq!(total, 10097);
    let fmax = c
        .segments
        .iter()
        .flat_map(|s| s.force.iter().copied())
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(close(fmax, 1.778407e-07, 1e-6), "max force {fmax}");
    check_split(c);
}

/// Approach ends at the deepest point, retract follows; columns agree.
fn check_split(c: &Curve) {
    assert_eq!(c.segments.len(), 2);
    let (a, r) = (&c.segments[0], &c.segments[1]);
    assert_eq!(a.kind, SegmentKind::Approach);
    assert_eq!(r.kind, SegmentKind::Retract);
    for s in [a, r] {
        let n = s.len();
        assert!(n > 10);
        for col in [&s.time, &s.height_measured, &s.height_piezo, &s.force] {
            assert_eq!(col.len(), n);
        }
    }
    let low = a.height_measured.last().copied().expect("non-empty");
    assert!(a.height_measured.iter().all(|&h| h >= low));
    assert!(r.height_measured.iter().all(|&h| h >= low));
    // Approach goes down, retract comes back up.
    assert!(a.height_measured[0] > low);
    assert!(*r.height_measured.last().expect("non-empty") > low);
    // Force peaks near the turning point.
    let fa = a.force.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!((a.force.last().expect("non-empty") - fa).abs() < 0.2 * fa.abs());
    assert!((r.time[0] - a.time.last().expect("non-empty") - 1.0 / 2000.0).abs() < 1e-9);
}

#[test]
fn sin_metadata() {
    let Some(bytes) = load(SIN) else { return };
    assert!(detect(&bytes));
    let c = &read(SIN, &bytes, &ReadOptions::default()).expect("read")[0];
    let m = &c.meta;
    assert_eq!(m.spring_constant, Some(1.1841));
    assert_eq!(m.sensitivity, Some(4.499e-08));
    assert_eq!(m.speed_approach, Some(1.1981e-07));
    assert_eq!(m.speed_retract, Some(5e-07));
    assert_eq!(m.sampling_rate, Some(2000.0));
    assert_eq!(m.setpoint, Some(1e-08));
    assert_eq!(m.instrument.as_deref(), Some("MFP3D"));
    assert_eq!(m.software.as_deref(), Some("Asylum Research 16.11.212"));
    assert_eq!(m.date.as_deref(), Some("2020-02-05 10:47:31"));
    let total: usize = c.segments.iter().map(Segment::len).sum();
    assert_eq!(total, 2016);
    check_split(c);
}

#[test]
fn overrides_win() {
    let Some(bytes) = load(U3) else { return };
    let base = &read(U3, &bytes, &ReadOptions::default()).expect("read")[0];
    let opts = ReadOptions {
        spring_constant: Some(0.5),
        sensitivity: Some(1e-7),
    };
    let c = &read(U3, &bytes, &opts).expect("read")[0];
    assert_eq!(c.meta.spring_constant, Some(0.5));
    assert_eq!(c.meta.sensitivity, Some(1e-7));
    let scale = 0.5 / 0.31451 * 1e-7 / 2.0364e-07;
    for (a, b) in base.segments[0].force.iter().zip(&c.segments[0].force) {
        assert!((b - a * scale).abs() <= 1e-12 * a.abs().max(1e-12));
    }
    let k_only = ReadOptions {
        spring_constant: Some(0.5),
        sensitivity: None,
    };
    let c = &read(U3, &bytes, &k_only).expect("read")[0];
    let d = &base.segments[1].deflection;
    assert!((c.segments[1].force[5] - d[5] * 0.5).abs() < 1e-20);
}

#[test]
fn missing_spring_constant() {
    let Some(bytes) = load(U3) else { return };
    // Rename the key in the note (same length, checksum unaffected).
    let pos = bytes
        .windows(15)
        .position(|w| w == b"SpringConstant:")
        .expect("key");
    let mut b = bytes.clone();
    b[pos] = b'X';
    match read(U3, &b, &ReadOptions::default()) {
        Err(FormatError::MissingMetadata { what, flag, .. }) => {
            assert_eq!(what, "spring constant");
            assert_eq!(flag, "--spring-constant");
        }
        other => panic!("expected MissingMetadata, got {other:?}"),
    }
    let opts = ReadOptions {
        spring_constant: Some(0.3),
        sensitivity: None,
    };
    assert!(read(U3, &b, &opts).is_ok());
}

#[test]
fn big_endian_copy() {
    let Some(bytes) = load(SIN) else { return };
    let little = &read(SIN, &bytes, &ReadOptions::default()).expect("read")[0];
    // Swap every header field and float32 sample to big endian.
    let mut b = bytes.clone();
    let swap = |b: &mut [u8], at: usize, n: usize| b[at..at + n].reverse();
    swap(&mut b, 0, 2);
    swap(&mut b, 2, 2);
    for i in 0..13 {
        swap(&mut b, 4 + 4 * i, 4);
    }
    swap(&mut b, 64 + 12, 4);
    swap(&mut b, 64 + 16, 2);
    for i in 0..4 {
        swap(&mut b, 64 + 68 + 4 * i, 4);
    }
    for i in 0..6048 {
        swap(&mut b, HEADERS + 4 * i, 4);
    }
    // Recompute the checksum (big endian).
    b[2] = 0;
    b[3] = 0;
    let sum = (0..HEADERS / 2)
        .map(|i| u16::from_be_bytes([b[2 * i], b[2 * i + 1]]))
        .fold(0u16, u16::wrapping_add);
    b[2..4].copy_from_slice(&0u16.wrapping_sub(sum).to_be_bytes());
    assert!(detect(&b));
    let big = &read(SIN, &b, &ReadOptions::default()).expect("read big endian")[0];
    assert_eq!(big.segments, little.segments);
}

#[test]
fn clock() {
    assert_eq!(clock24("6:18:49 PM"), "18:18:49");
    assert_eq!(clock24("12:01:00 AM"), "00:01:00");
    assert_eq!(clock24("12:01:00 PM"), "12:01:00");
    assert_eq!(clock24("10:47:31"), "10:47:31");
}

#[test]
fn detect_only_igor() {
    // Every shared file, whatever its name: only the `.ibw` ones are Igor's.
    let Some(n) = check_detection(detect, |_| true, |f| f.ends_with(".ibw")) else {
        return;
    };
    assert!(n > 5, "only {n} files checked");
    assert!(!detect(b""));
    assert!(!detect(&[5, 0, 0, 0]));
    assert!(read("x.ibw", b"", &ReadOptions::default()).is_err());
}

#[test]
fn corrupt_inputs_never_panic() {
    for file in [U3, SIN] {
        let Some(bytes) = load(file) else { return };
        let n = bytes.len();
        for cut in (0..n).step_by((n / 500).max(1)).chain(0..HEADERS + 64) {
            let _ = detect(&bytes[..cut]);
            let r = read("cut", &bytes[..cut], &ReadOptions::default());
            if cut < HEADERS + 4 * 1000 {
                assert!(r.is_err(), "cut at {cut} accepted");
            }
        }
        let mut state: u64 = 0x2545_F491_4F6C_DD1D;
        for round in 0..400 {
            let mut b = bytes.clone();
            for _ in 0..8 {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                // Half the rounds hit the headers, where it matters most.
                let span = if round % 2 == 0 { HEADERS } else { n };
                let i = (state % span as u64) as usize;
                b[i] ^= (state >> 32) as u8 | 1;
            }
            let _ = detect(&b);
            let _ = read("flip", &b, &ReadOptions::default());
            // Flips with a repaired checksum reach the size checks.
            b[2] = 0;
            b[3] = 0;
            let little = b[0] == 5;
            let word = |i: usize| {
                let p = [b[2 * i], b[2 * i + 1]];
                if little {
                    u16::from_le_bytes(p)
                } else {
                    u16::from_be_bytes(p)
                }
            };
            let sum = (0..HEADERS / 2).map(word).fold(0u16, u16::wrapping_add);
            let fix = 0u16.wrapping_sub(sum);
            b[2..4].copy_from_slice(&if little {
                fix.to_le_bytes()
            } else {
                fix.to_be_bytes()
            });
            let _ = read("flip", &b, &ReadOptions::default());
        }
    }
}
