//! The assembler's rules, one test each.

use super::*;

fn seg(curve: &str, index: u32, kind: SegmentKind, seq: u64) -> SegmentMsg {
    let mut m = SegmentMsg::new("i", curve, 0, kind, seq);
    m.segment_index = index;
    m.force_N = Some(vec![0.0; 3]);
    m.height_measured_m = Some(vec![0.0; 3]);
    m
}

#[test]
fn approach_then_retract_makes_a_curve() {
    let mut a = Assembler::default();
    let mut s = seg("c", 0, SegmentKind::Approach, 1);
    s.spring_constant_N_per_m = Some(0.1);
    let (r, n) = a.accept(&s);
    assert!(matches!(r, Assembled::Approach(ref c) if c.segments.len() == 1));
    assert!(n.is_empty());
    let (r, _) = a.accept(&seg("c", 1, SegmentKind::Pause, 2));
    assert_eq!(r, Assembled::Stored);
    let (r, _) = a.accept(&seg("c", 2, SegmentKind::Retract, 3));
    let Assembled::Complete(c) = r else {
        panic!("{r:?}")
    };
    assert_eq!(c.segments.len(), 3);
    assert_eq!(c.meta.spring_constant, Some(0.1));
    assert_eq!(a.open_curves(), 0);
    // Calibration persists to the next curve of the instrument.
    let (r, _) = a.accept(&seg("d", 0, SegmentKind::Approach, 4));
    let Assembled::Approach(c) = r else { panic!() };
    assert_eq!(c.meta.spring_constant, Some(0.1));
}

#[test]
fn sequence_rules() {
    let mut a = Assembler::default();
    a.accept(&seg("c", 0, SegmentKind::Approach, 5));
    let (r, n) = a.accept(&seg("c", 1, SegmentKind::Retract, 5));
    assert_eq!(r, Assembled::Rejected);
    assert_eq!(n[0].event.code(), "seq_repeat");
    let (r, n) = a.accept(&seg("c", 1, SegmentKind::Retract, 9));
    assert!(matches!(r, Assembled::Complete(_)));
    assert_eq!(n[0].event, Event::SeqGap { missing: 3 });
    // A restart at 0 is accepted and drops what was open.
    a.accept(&seg("d", 0, SegmentKind::Approach, 10));
    let (r, n) = a.accept(&seg("e", 0, SegmentKind::Approach, 0));
    assert!(matches!(r, Assembled::Approach(_)));
    assert_eq!(n[0].event.code(), "incomplete_curve");
}

#[test]
fn one_huge_number_does_not_lock_an_instrument_out() {
    let mut a = Assembler::default();
    a.accept(&seg("c", 0, SegmentKind::Approach, 0));
    a.accept(&seg("c", 1, SegmentKind::Retract, 1));
    // Another peer publishes seq = 2^64 - 1 for this instrument.
    let (_, n) = a.accept(&seg("rogue", 0, SegmentKind::Approach, u64::MAX));
    assert_eq!(n[0].event, Event::SeqRestart);
    // The instrument goes on with its own numbers: re-based once, then
    // accepted as usual, no gap counted.
    let (r, n) = a.accept(&seg("d", 0, SegmentKind::Approach, 2));
    assert!(matches!(r, Assembled::Approach(_)), "{r:?}");
    assert_eq!(n[0].event.code(), "seq_restart");
    let (r, n) = a.accept(&seg("d", 1, SegmentKind::Retract, 3));
    assert!(matches!(r, Assembled::Complete(_)), "{r:?}");
    assert!(
        n.is_empty(),
        "{:?}",
        n.iter().map(|n| n.event.code()).collect::<Vec<_>>()
    );
    // A real repeat is still refused.
    let (r, n) = a.accept(&seg("d", 1, SegmentKind::Retract, 3));
    assert_eq!(r, Assembled::Rejected);
    assert_eq!(n[0].event.code(), "seq_repeat");
}

#[test]
fn orphans_and_disorder_are_refused() {
    let mut a = Assembler::default();
    let (r, n) = a.accept(&seg("x", 1, SegmentKind::Retract, 1));
    assert_eq!(r, Assembled::Rejected);
    assert_eq!(n[0].event.code(), "orphan_segment");
    assert!(n[0].message.contains("i/x"), "{}", n[0].message);
    a.accept(&seg("y", 0, SegmentKind::Approach, 2));
    let (r, n) = a.accept(&seg("y", 2, SegmentKind::Retract, 3));
    assert_eq!(r, Assembled::Rejected);
    assert_eq!(n[0].event.code(), "segment_order");
    // An approach that is also the last segment completes at once.
    let mut s = seg("z", 0, SegmentKind::Approach, 4);
    s.last = Some(true);
    assert!(matches!(a.accept(&s).0, Assembled::Complete(_)));
}

/// A stepped ramp script (approach, hold, approach, hold, retract, hold,
/// retract, as Bruker's `Script.spm`): one approach-stage fit, at the first
/// approach, and the curve completes at the segment marked last, whole.
#[test]
fn a_stepped_ramp_completes_at_its_last_segment_with_one_approach_fit() {
    use SegmentKind::{Approach, Pause, Retract};
    let kinds = [Approach, Pause, Approach, Pause, Retract, Pause, Retract];
    let mut a = Assembler::default();
    let mut got = Vec::new();
    for (i, &k) in kinds.iter().enumerate() {
        let mut s = seg("s", i as u32, k, i as u64);
        if i == 4 {
            s.last = Some(false);
        }
        let (r, n) = a.accept(&s);
        assert!(n.is_empty(), "segment {i}: {n:?}");
        got.push(r);
    }
    assert!(matches!(got[0], Assembled::Approach(ref c) if c.segments.len() == 1));
    for (i, r) in got.iter().enumerate().take(6).skip(1) {
        assert_eq!(*r, Assembled::Stored, "segment {i}");
    }
    let Assembled::Complete(ref c) = got[6] else {
        panic!("{:?}", got[6])
    };
    let seen: Vec<SegmentKind> = c.segments.iter().map(|s| s.kind).collect();
    assert_eq!(seen, kinds);
    assert_eq!(a.open_curves(), 0);
}

/// A segment after the retract that completed its curve (the sender left
/// `last` unset on it) is refused with a hint that names the completing
/// segment and `last: false`; an orphan of a curve never seen gets the
/// general reason.
#[test]
fn a_segment_after_the_completing_retract_is_refused_with_the_fix() {
    let mut a = Assembler::default();
    a.accept(&seg("c", 0, SegmentKind::Approach, 0));
    let (r, _) = a.accept(&seg("c", 1, SegmentKind::Retract, 1));
    assert!(matches!(r, Assembled::Complete(_)));
    let (r, n) = a.accept(&seg("c", 2, SegmentKind::Pause, 2));
    assert_eq!(r, Assembled::Rejected);
    assert_eq!(n[0].event.code(), "orphan_segment");
    assert!(
        n[0].message
            .contains("completed by its segment 1, a retract")
            && n[0].message.contains("`last: false`"),
        "{}",
        n[0].message
    );
    // Completed by a segment marked last that is not a retract: no hint
    // about retracts.
    let mut p = seg("p", 0, SegmentKind::Approach, 3);
    p.last = Some(true);
    assert!(matches!(a.accept(&p).0, Assembled::Complete(_)));
    let (_, n) = a.accept(&seg("p", 1, SegmentKind::Retract, 4));
    assert!(
        n[0].message.contains("segment 0 (approach), marked `last`")
            && !n[0].message.contains("last: false"),
        "{}",
        n[0].message
    );
    let (_, n) = a.accept(&seg("never", 3, SegmentKind::Pause, 5));
    assert!(n[0].message.contains("never arrived"), "{}", n[0].message);
    // Only the last few completed curves are remembered.
    for k in 0..RECENTLY_COMPLETED as u64 {
        let id = format!("k{k}");
        a.accept(&seg(&id, 0, SegmentKind::Approach, 6 + 2 * k));
        a.accept(&seg(&id, 1, SegmentKind::Retract, 7 + 2 * k));
    }
    let (_, n) = a.accept(&seg("c", 2, SegmentKind::Pause, 38));
    assert!(n[0].message.contains("never arrived"), "{}", n[0].message);
}

fn seg_of(instrument: &str, curve: &str, index: u32, kind: SegmentKind, seq: u64) -> SegmentMsg {
    let mut m = seg(curve, index, kind, seq);
    m.instrument = instrument.to_string();
    m
}

#[test]
fn open_curve_bytes_are_bounded_across_instruments_oldest_first() {
    let one = sample_bytes(&seg("x", 0, SegmentKind::Approach, 0));
    assert!(one > 0);
    let mut a = Assembler::with_limits(Limits {
        max_open_bytes: 2 * one,
        ..Limits::default()
    });
    a.accept(&seg_of("a", "a1", 0, SegmentKind::Approach, 0));
    a.accept(&seg_of("b", "b1", 0, SegmentKind::Approach, 0));
    assert_eq!(a.open_bytes(), 2 * one);
    // A third open curve passes the bound: a's (the oldest) goes.
    let (_, n) = a.accept(&seg_of("b", "b2", 0, SegmentKind::Approach, 1));
    assert_eq!(n.len(), 1, "{n:?}");
    assert_eq!(
        (n[0].event.code(), n[0].instrument.as_str()),
        ("incomplete_curve", "a")
    );
    assert_eq!(n[0].curve_id.as_deref(), Some("a1"));
    assert!(n[0].message.contains("in the log"), "{}", n[0].message);
    assert_eq!((a.open_curves(), a.open_bytes()), (2, 2 * one));
    // Completing a curve frees its bytes.
    let (r, _) = a.accept(&seg_of("b", "b1", 1, SegmentKind::Retract, 2));
    assert!(matches!(r, Assembled::Complete(_)));
    assert_eq!((a.open_curves(), a.open_bytes()), (1, one));
}

#[test]
fn instruments_are_bounded_and_idle_ones_forgotten() {
    let mut a = Assembler::with_limits(Limits {
        max_instruments: 3,
        ..Limits::default()
    });
    for (i, id) in ["a", "b", "c", "d", "e"].iter().enumerate() {
        a.accept(&seg_of(id, "k", 0, SegmentKind::Approach, 0));
        assert!(a.instruments() <= 3, "after {i}");
    }
    assert_eq!(a.instruments(), 3);
    assert_eq!(a.take_expired(), vec!["a".to_string(), "b".to_string()]);
    assert_eq!(a.open_curves(), 3);
    let mut a = Assembler::with_limits(Limits {
        idle: Duration::from_millis(100),
        ..Limits::default()
    });
    a.accept(&seg_of("quiet", "q", 0, SegmentKind::Approach, 0));
    std::thread::sleep(Duration::from_millis(1100));
    let (_, n) = a.accept(&seg_of("busy", "b", 0, SegmentKind::Approach, 0));
    assert_eq!(a.take_expired(), vec!["quiet".to_string()]);
    assert!(n
        .iter()
        .any(|n| n.event == Event::IncompleteCurve && n.instrument == "quiet"));
    assert_eq!((a.instruments(), a.open_curves()), (1, 1));
}

#[test]
fn a_calibration_change_is_reported() {
    let mut a = Assembler::default();
    let mut m = seg("c", 0, SegmentKind::Approach, 0);
    m.spring_constant_N_per_m = Some(0.05);
    let (_, n) = a.accept(&m);
    assert!(n.is_empty(), "a first calibration is no change: {n:?}");
    let mut m = seg("d", 0, SegmentKind::Approach, 1);
    m.spring_constant_N_per_m = Some(0.5);
    let (_, n) = a.accept(&m);
    assert_eq!(n[0].event.code(), "calibration_changed");
    assert!(n[0].message.contains("5e-2 → 5e-1 N/m"), "{}", n[0].message);
    assert!(n[0].message.contains("i/d"), "{}", n[0].message);
}

#[test]
fn open_curves_are_bounded() {
    let mut a = Assembler::default();
    for i in 0..(MAX_OPEN_CURVES as u64 + 5) {
        a.accept(&seg(&format!("c{i}"), 0, SegmentKind::Approach, i + 1));
    }
    assert_eq!(a.open_curves(), MAX_OPEN_CURVES);
}
