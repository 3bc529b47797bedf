//! Segments → curves, per instrument: sequence checks, calibration that
//! persists per instrument, and the rules for which segment completes a
//! curve. Pure (no I/O), so every rule has a unit test.

use crate::curve::{Curve, Metadata, SegmentKind};
use crate::wire::SegmentMsg;
use std::collections::HashMap;

/// Most curves one instrument may have open at once; beyond it the oldest
/// is dropped with an `incomplete_curve` notice.
pub const MAX_OPEN_CURVES: usize = 256;

/// What a segment led to.
#[derive(Debug, Clone, PartialEq)]
pub enum Assembled {
    /// The approach arrived; the curve so far (approach only) can be fitted.
    Approach(Curve),
    /// The curve is complete.
    Complete(Curve),
    /// Kept (a pause segment), nothing to fit yet.
    Stored,
    /// Rejected; the notices say why.
    Rejected,
}

/// Something to report as an event.
#[derive(Debug, Clone, PartialEq)]
pub struct Notice {
    /// Event code (`seq_gap`, `seq_repeat`, `orphan_segment`, …).
    pub code: &'static str,
    /// Curve concerned.
    pub curve_id: Option<String>,
    /// Sequence number concerned.
    pub seq: Option<u64>,
    /// The reason, naming the curve.
    pub message: String,
    /// Segments missing (for `seq_gap`), else 0.
    pub missing: u64,
}

#[derive(Default)]
struct Instrument {
    last_seq: Option<u64>,
    calibration: Metadata,
    open: HashMap<String, Open>,
    opened: u64,
}

struct Open {
    curve: Curve,
    order: u64,
}

/// Assembles curves for every instrument.
#[derive(Default)]
pub struct Assembler {
    instruments: HashMap<String, Instrument>,
}

/// Only the cantilever calibration (spring constant, sensitivity) carries
/// over from curve to curve of an instrument, so it may be published once
/// per run; tip radius, speeds, rates and positions belong to one curve
/// (a curve without them is fitted as `afmfit fit` fits a file without
/// them).
fn calibration_of(m: &Metadata) -> Metadata {
    Metadata {
        spring_constant: m.spring_constant,
        sensitivity: m.sensitivity,
        instrument: m.instrument.clone(),
        ..Metadata::default()
    }
}

impl Assembler {
    /// Takes one decoded segment. Sequence rules, per instrument: `seq` 0
    /// starts a new run (state reset); otherwise it must exceed the last
    /// one (a repeat or an older number is refused), and a jump is
    /// reported as a gap.
    pub fn accept(&mut self, msg: &SegmentMsg) -> (Assembled, Vec<Notice>) {
        let mut notices = Vec::new();
        let name = format!("{}/{}", msg.instrument, msg.curve_id);
        let inst = self.instruments.entry(msg.instrument.clone()).or_default();
        match inst.last_seq {
            Some(_) if msg.seq == 0 => {
                for (id, _) in inst.open.drain() {
                    notices.push(Notice {
                        code: "incomplete_curve",
                        curve_id: Some(id.clone()),
                        seq: Some(0),
                        message: format!("{}/{id}: dropped unfinished, the instrument restarted its sequence at 0", msg.instrument),
                        missing: 0,
                    });
                }
            }
            Some(last) if msg.seq <= last => {
                notices.push(Notice {
                    code: "seq_repeat",
                    curve_id: Some(msg.curve_id.clone()),
                    seq: Some(msg.seq),
                    message: format!(
                        "{name} segment {}: sequence number {} is not after the last one ({last}); duplicate or out of order, refused",
                        msg.segment_index, msg.seq
                    ),
                    missing: 0,
                });
                return (Assembled::Rejected, notices);
            }
            Some(last) if msg.seq > last + 1 => notices.push(Notice {
                code: "seq_gap",
                curve_id: Some(msg.curve_id.clone()),
                seq: Some(msg.seq),
                message: format!(
                    "{}: sequence jumped from {last} to {}: {} segment(s) missing",
                    msg.instrument,
                    msg.seq,
                    msg.seq - last - 1
                ),
                missing: msg.seq - last - 1,
            }),
            _ => {}
        }
        inst.last_seq = Some(msg.seq);

        let starts = msg.segment_index == 0;
        if starts {
            if inst.open.remove(&msg.curve_id).is_some() {
                notices.push(Notice {
                    code: "incomplete_curve",
                    curve_id: Some(msg.curve_id.clone()),
                    seq: Some(msg.seq),
                    message: format!("{name}: started again before it was complete; the unfinished copy is dropped"),
                    missing: 0,
                });
            }
            if inst.open.len() >= MAX_OPEN_CURVES {
                if let Some(oldest) = inst
                    .open
                    .iter()
                    .min_by_key(|(_, o)| o.order)
                    .map(|(k, _)| k.clone())
                {
                    inst.open.remove(&oldest);
                    notices.push(Notice {
                        code: "incomplete_curve",
                        curve_id: Some(oldest.clone()),
                        seq: Some(msg.seq),
                        message: format!(
                            "{}/{oldest}: dropped unfinished, more than {MAX_OPEN_CURVES} curves open",
                            msg.instrument
                        ),
                        missing: 0,
                    });
                }
            }
            let mut meta = inst.calibration.clone();
            msg.apply_metadata(&mut meta);
            inst.opened += 1;
            inst.open.insert(
                msg.curve_id.clone(),
                Open {
                    curve: Curve {
                        source: msg.source.clone().unwrap_or_else(|| name.clone()),
                        index: msg.curve_index as usize,
                        segments: Vec::new(),
                        meta,
                    },
                    order: inst.opened,
                },
            );
        }
        let Some(open) = inst.open.get_mut(&msg.curve_id) else {
            notices.push(Notice {
                code: "orphan_segment",
                curve_id: Some(msg.curve_id.clone()),
                seq: Some(msg.seq),
                message: format!(
                    "{name} segment {} ({}): its curve has no segment 0 (approach) here; refused",
                    msg.segment_index, msg.kind
                ),
                missing: 0,
            });
            return (Assembled::Rejected, notices);
        };
        let expected = open.curve.segments.len() as u32;
        if msg.segment_index != expected {
            notices.push(Notice {
                code: "segment_order",
                curve_id: Some(msg.curve_id.clone()),
                seq: Some(msg.seq),
                message: format!(
                    "{name}: segment {} arrived where segment {expected} was expected; the curve is dropped",
                    msg.segment_index
                ),
                missing: 0,
            });
            inst.open.remove(&msg.curve_id);
            return (Assembled::Rejected, notices);
        }
        if !starts {
            msg.apply_metadata(&mut open.curve.meta);
        }
        open.curve.segments.push(msg.to_segment());
        inst.calibration = calibration_of(&open.curve.meta);
        if msg.completes_curve() {
            let done = inst.open.remove(&msg.curve_id).map(|o| o.curve);
            return match done {
                Some(c) => (Assembled::Complete(c), notices),
                None => (Assembled::Rejected, notices),
            };
        }
        match msg.kind {
            SegmentKind::Approach => (Assembled::Approach(open.curve.clone()), notices),
            _ => (Assembled::Stored, notices),
        }
    }

    /// Curves started but not complete, per instrument (for status).
    pub fn open_curves(&self) -> usize {
        self.instruments.values().map(|i| i.open.len()).sum()
    }
}

#[cfg(test)]
mod tests {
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
        assert_eq!(n[0].code, "seq_repeat");
        let (r, n) = a.accept(&seg("c", 1, SegmentKind::Retract, 9));
        assert!(matches!(r, Assembled::Complete(_)));
        assert_eq!((n[0].code, n[0].missing), ("seq_gap", 3));
        // A restart at 0 is accepted and drops what was open.
        a.accept(&seg("d", 0, SegmentKind::Approach, 10));
        let (r, n) = a.accept(&seg("e", 0, SegmentKind::Approach, 0));
        assert!(matches!(r, Assembled::Approach(_)));
        assert_eq!(n[0].code, "incomplete_curve");
    }

    #[test]
    fn orphans_and_disorder_are_refused() {
        let mut a = Assembler::default();
        let (r, n) = a.accept(&seg("x", 1, SegmentKind::Retract, 1));
        assert_eq!(r, Assembled::Rejected);
        assert_eq!(n[0].code, "orphan_segment");
        assert!(n[0].message.contains("i/x"), "{}", n[0].message);
        a.accept(&seg("y", 0, SegmentKind::Approach, 2));
        let (r, n) = a.accept(&seg("y", 2, SegmentKind::Retract, 3));
        assert_eq!(r, Assembled::Rejected);
        assert_eq!(n[0].code, "segment_order");
        // An approach that is also the last segment completes at once.
        let mut s = seg("z", 0, SegmentKind::Approach, 4);
        s.last = Some(true);
        assert!(matches!(a.accept(&s).0, Assembled::Complete(_)));
    }

    #[test]
    fn open_curves_are_bounded() {
        let mut a = Assembler::default();
        for i in 0..(MAX_OPEN_CURVES as u64 + 5) {
            a.accept(&seg(&format!("c{i}"), 0, SegmentKind::Approach, i + 1));
        }
        assert_eq!(a.open_curves(), MAX_OPEN_CURVES);
    }
}
