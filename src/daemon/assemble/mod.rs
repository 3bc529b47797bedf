//! Segments → curves, per instrument: sequence checks, calibration that
//! persists per instrument, and the rules for which segment completes a
//! curve. Pure (no I/O), so every rule has a unit test.

use super::events::Event;
use crate::curve::{Curve, Metadata, SegmentKind};
use crate::wire::SegmentMsg;
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Most curves one instrument may have open at once; beyond it the oldest
/// is dropped with an `incomplete_curve` notice.
pub const MAX_OPEN_CURVES: usize = 256;

/// What a segment led to.
#[derive(Debug, Clone, PartialEq)]
pub enum Assembled {
    /// The curve's first approach arrived; the curve so far can be fitted
    /// (the approach stage).
    Approach(Curve),
    /// The curve is complete.
    Complete(Curve),
    /// Kept (a pause, a later approach or a retract not marked last),
    /// nothing to fit yet.
    Stored,
    /// Rejected; the notices say why.
    Rejected,
}

/// Something to report as an event.
#[derive(Debug, Clone, PartialEq)]
pub struct Notice {
    /// Instrument concerned (not always the sender's: evicting the oldest
    /// open curve may concern another instrument).
    pub instrument: String,
    /// What happened (`SeqGap`, `SeqRepeat`, `OrphanSegment`, …).
    pub event: Event,
    /// Curve concerned.
    pub curve_id: Option<String>,
    /// Sequence number concerned.
    pub seq: Option<u64>,
    /// The reason, naming the curve.
    pub message: String,
}

struct Instrument {
    last_seq: Option<u64>,
    calibration: Metadata,
    open: HashMap<String, Open>,
    /// Bytes of samples held by `open`.
    open_bytes: usize,
    last_seen: Instant,
    /// The assembler's message count when last heard from (least recent
    /// first when evicting; unlike instants, never equal).
    last_tick: u64,
    /// The last [`RECENTLY_COMPLETED`] curves completed, and the index and
    /// kind of the segment that completed each: a segment of one of them
    /// that arrives later is refused with a hint about `last`.
    completed: std::collections::VecDeque<(String, u32, SegmentKind)>,
}

/// Completed curves remembered per instrument, for the orphan hint.
const RECENTLY_COMPLETED: usize = 16;

impl Instrument {
    fn new(now: Instant) -> Self {
        Instrument {
            last_seq: None,
            calibration: Metadata::default(),
            open: HashMap::new(),
            open_bytes: 0,
            last_seen: now,
            last_tick: 0,
            completed: std::collections::VecDeque::with_capacity(RECENTLY_COMPLETED),
        }
    }

    /// Takes curve `id` out of the open ones.
    fn take(&mut self, id: &str) -> Option<Open> {
        let o = self.open.remove(id)?;
        self.open_bytes -= o.bytes;
        Some(o)
    }

    /// Drops every open curve, with an `incomplete_curve` notice each.
    fn drop_all(&mut self, instrument: &str, why: &str, notices: &mut Vec<Notice>) {
        for (id, _) in self.open.drain() {
            notices.push(Notice {
                instrument: instrument.to_string(),
                event: Event::IncompleteCurve,
                curve_id: Some(id.clone()),
                seq: None,
                message: format!(
                    "{instrument}/{id}: dropped unfinished, {why}; its segments are in the log"
                ),
            });
        }
        self.open_bytes = 0;
    }
}

struct Open {
    curve: Curve,
    /// Global opening order (oldest first when evicting).
    order: u64,
    /// Bytes of samples held.
    bytes: usize,
}

/// Bounds of the assembler's state (see [`Assembler::accept`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Bytes of samples that open (incomplete) curves may hold in all;
    /// beyond it the oldest open curve, of any instrument, is dropped.
    pub max_open_bytes: usize,
    /// Instruments tracked at once; a new one beyond it evicts the one
    /// seen least recently (its open curves and persisted calibration go).
    pub max_instruments: usize,
    /// An instrument not heard from for this long is forgotten (open
    /// curves dropped with `incomplete_curve`, calibration forgotten).
    pub idle: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_open_bytes: 512 << 20,
            max_instruments: 1024,
            idle: Duration::from_secs(600),
        }
    }
}

/// A sequence jump of more than this many segments (either way) is taken
/// as a new run rather than as a gap or a repeat (see
/// [`Assembler::accept`]).
pub const MAX_SEQ_JUMP: u64 = 1_000_000;

/// Assembles curves for every instrument, within [`Limits`].
#[derive(Default)]
pub struct Assembler {
    instruments: HashMap<String, Instrument>,
    limits: Limits,
    /// Bytes held by open curves, all instruments.
    open_bytes: usize,
    opened: u64,
    ticks: u64,
    last_sweep: Option<Instant>,
    expired: Vec<String>,
}

/// What changed between two persisted calibrations, when a value that
/// was set before is now different (a first value is not a change).
fn calibration_change(old: &Metadata, new: &Metadata) -> Option<String> {
    let mut parts = Vec::new();
    for (what, unit, a, b) in [
        (
            "spring constant",
            "N/m",
            old.spring_constant,
            new.spring_constant,
        ),
        ("sensitivity", "m/V", old.sensitivity, new.sensitivity),
    ] {
        if let (Some(a), Some(b)) = (a, b) {
            if a != b {
                parts.push(format!("{what} {a:e} → {b:e} {unit}"));
            }
        }
    }
    (!parts.is_empty()).then(|| parts.join(", "))
}

/// Bytes of samples a segment message carries.
fn sample_bytes(msg: &SegmentMsg) -> usize {
    let len = |c: &Option<Vec<f64>>| c.as_ref().map_or(0, Vec::len);
    8 * (len(&msg.time_s)
        + len(&msg.height_measured_m)
        + len(&msg.height_piezo_m)
        + len(&msg.deflection_m)
        + len(&msg.deflection_V)
        + len(&msg.force_N)
        + len(&msg.tip_position_m))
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
    /// Takes one decoded segment. Sequence rules, per instrument:
    ///
    /// - `seq` 0 starts a new run (what was open is dropped, with an
    ///   `incomplete_curve` notice each);
    /// - a number at most [`MAX_SEQ_JUMP`] behind the last one (or equal
    ///   to it) is a duplicate or out of order: refused (`seq_repeat`);
    /// - a number up to [`MAX_SEQ_JUMP`] ahead of the last is accepted, and
    ///   a jump of more than one is reported as a gap (`seq_gap`, counting
    ///   the missing segments);
    /// - a number further away in either direction cannot be a gap or a
    ///   repeat of this run: it re-bases the sequence there (`seq_restart`,
    ///   open curves kept, no gap counted). So no single message (say
    ///   `seq = 2^64 − 1` from another peer) locks an instrument out: its
    ///   next genuine segment re-bases the sequence again.
    pub fn accept(&mut self, msg: &SegmentMsg) -> (Assembled, Vec<Notice>) {
        let now = Instant::now();
        let mut notices = Vec::new();
        self.sweep(now, &mut notices);
        if !self.instruments.contains_key(&msg.instrument)
            && self.instruments.len() >= self.limits.max_instruments.max(1)
        {
            self.evict_least_recent(&mut notices);
        }
        let inst = self
            .instruments
            .entry(msg.instrument.clone())
            .or_insert_with(|| Instrument::new(now));
        self.ticks += 1;
        inst.last_seen = now;
        inst.last_tick = self.ticks;
        let before = inst.open_bytes;
        let order = self.opened;
        let (assembled, opened) = Self::accept_in(inst, msg, order, &mut notices);
        let after = inst.open_bytes;
        self.opened += u64::from(opened);
        self.open_bytes = self.open_bytes - before + after;
        self.enforce_bytes(&mut notices);
        (assembled, notices)
    }

    /// The sequence and assembly rules for one instrument; the bool says
    /// whether a curve was opened (it took the order number `order`).
    fn accept_in(
        inst: &mut Instrument,
        msg: &SegmentMsg,
        order: u64,
        notices: &mut Vec<Notice>,
    ) -> (Assembled, bool) {
        let name = format!("{}/{}", msg.instrument, msg.curve_id);
        match inst.last_seq {
            Some(_) if msg.seq == 0 => {
                inst.drop_all(
                    &msg.instrument,
                    "the instrument restarted its sequence at 0",
                    notices,
                );
            }
            Some(last) if msg.seq.abs_diff(last) > MAX_SEQ_JUMP => {
                notices.push(Notice {
                    instrument: msg.instrument.clone(),
                    event: Event::SeqRestart,
                    curve_id: Some(msg.curve_id.clone()),
                    seq: Some(msg.seq),
                    message: format!(
                        "{}: sequence number jumped from {last} to {} (more than {MAX_SEQ_JUMP} away): taken as a new run, not as a gap",
                        msg.instrument, msg.seq
                    ),
                });
            }
            Some(last) if msg.seq <= last => {
                notices.push(Notice {
                    instrument: msg.instrument.clone(),
                    event: Event::SeqRepeat,
                    curve_id: Some(msg.curve_id.clone()),
                    seq: Some(msg.seq),
                    message: format!(
                        "{name} segment {}: sequence number {} is not after the last one ({last}); duplicate or out of order, refused",
                        msg.segment_index, msg.seq
                    ),
                });
                return (Assembled::Rejected, false);
            }
            Some(last) if msg.seq > last + 1 => notices.push(Notice {
                instrument: msg.instrument.clone(),
                event: Event::SeqGap {
                    missing: msg.seq - last - 1,
                },
                curve_id: Some(msg.curve_id.clone()),
                seq: Some(msg.seq),
                message: format!(
                    "{}: sequence jumped from {last} to {}: {} segment(s) missing",
                    msg.instrument,
                    msg.seq,
                    msg.seq - last - 1
                ),
            }),
            _ => {}
        }
        inst.last_seq = Some(msg.seq);

        let starts = msg.segment_index == 0;
        if starts {
            if inst.take(&msg.curve_id).is_some() {
                notices.push(Notice {
                    instrument: msg.instrument.clone(),
                    event: Event::IncompleteCurve,
                    curve_id: Some(msg.curve_id.clone()),
                    seq: Some(msg.seq),
                    message: format!("{name}: started again before it was complete; the unfinished copy is dropped"),
                });
            }
            if inst.open.len() >= MAX_OPEN_CURVES {
                if let Some(oldest) = inst
                    .open
                    .iter()
                    .min_by_key(|(_, o)| o.order)
                    .map(|(k, _)| k.clone())
                {
                    inst.take(&oldest);
                    notices.push(Notice {
                    instrument: msg.instrument.clone(),
                        event: Event::IncompleteCurve,
                        curve_id: Some(oldest.clone()),
                        seq: Some(msg.seq),
                        message: format!(
                            "{}/{oldest}: dropped unfinished, more than {MAX_OPEN_CURVES} curves open",
                            msg.instrument
                        ),
                    });
                }
            }
            let mut meta = inst.calibration.clone();
            msg.apply_metadata(&mut meta);
            inst.open.insert(
                msg.curve_id.clone(),
                Open {
                    curve: Curve {
                        source: msg.source.clone().unwrap_or_else(|| name.clone()),
                        index: msg.curve_index as usize,
                        segments: Vec::new(),
                        meta,
                    },
                    order,
                    bytes: 0,
                },
            );
        }
        let Some(open) = inst.open.get_mut(&msg.curve_id) else {
            let completed_by = inst
                .completed
                .iter()
                .find(|(id, _, _)| *id == msg.curve_id)
                .map(|(_, i, k)| (*i, *k));
            let why = match completed_by {
                Some((i, SegmentKind::Retract)) => format!(
                    "the curve was already completed by its segment {i}, a retract, and fitted \
                     (a retract completes a curve unless it carries `last: false`: set that on \
                     a retract that more segments follow)"
                ),
                Some((i, k)) => format!(
                    "the curve was already completed by its segment {i} ({k}), marked `last`, \
                     and fitted"
                ),
                None => "its curve is not open here (its segment 0, the approach, never arrived, \
                         or the curve was already completed by a segment marked last and fitted)"
                    .to_string(),
            };
            notices.push(Notice {
                instrument: msg.instrument.clone(),
                event: Event::OrphanSegment,
                curve_id: Some(msg.curve_id.clone()),
                seq: Some(msg.seq),
                message: format!(
                    "{name} segment {} ({}): {why}; refused",
                    msg.segment_index, msg.kind
                ),
            });
            return (Assembled::Rejected, false);
        };
        let expected = open.curve.segments.len() as u32;
        if msg.segment_index != expected {
            notices.push(Notice {
                    instrument: msg.instrument.clone(),
                event: Event::SegmentOrder,
                curve_id: Some(msg.curve_id.clone()),
                seq: Some(msg.seq),
                message: format!(
                    "{name}: segment {} arrived where segment {expected} was expected; the curve is dropped",
                    msg.segment_index
                ),
            });
            inst.take(&msg.curve_id);
            return (Assembled::Rejected, starts);
        }
        if !starts {
            msg.apply_metadata(&mut open.curve.meta);
        }
        open.curve.segments.push(msg.to_segment());
        let added = sample_bytes(msg);
        open.bytes += added;
        inst.open_bytes += added;
        let calibration = calibration_of(&open.curve.meta);
        if let Some(change) = calibration_change(&inst.calibration, &calibration) {
            // Calibration persists for the instrument's later curves: say
            // who changed it (the segment, on this instrument's key; under
            // the TLS example's ACL only this instrument's certificate may
            // publish there).
            notices.push(Notice {
                instrument: msg.instrument.clone(),
                event: Event::CalibrationChanged,
                curve_id: Some(msg.curve_id.clone()),
                seq: Some(msg.seq),
                message: format!(
                    "{name} segment {} (seq {}) changed the instrument's calibration for its later curves: {change}",
                    msg.segment_index, msg.seq
                ),
            });
        }
        inst.calibration = calibration;
        if msg.completes_curve() {
            let done = inst.take(&msg.curve_id).map(|o| o.curve);
            if inst.completed.len() == RECENTLY_COMPLETED {
                inst.completed.pop_front();
            }
            inst.completed
                .push_back((msg.curve_id.clone(), msg.segment_index, msg.kind));
            return match done {
                Some(c) => (Assembled::Complete(c), starts),
                None => (Assembled::Rejected, starts),
            };
        }
        // The approach stage is fitted once, when the curve's first
        // approach arrived: the fits take the first approach, so a later
        // one (a stepped ramp script) would give the same fit again.
        let first_approach = msg.kind == SegmentKind::Approach
            && open
                .curve
                .segments
                .iter()
                .filter(|s| s.kind == SegmentKind::Approach)
                .count()
                == 1;
        if first_approach {
            (Assembled::Approach(open.curve.clone()), starts)
        } else {
            (Assembled::Stored, starts)
        }
    }

    /// Forgets instruments not heard from for [`Limits::idle`] (checked
    /// at most once a second).
    fn sweep(&mut self, now: Instant, notices: &mut Vec<Notice>) {
        if self
            .last_sweep
            .is_some_and(|t| now.duration_since(t) < Duration::from_secs(1))
        {
            return;
        }
        self.last_sweep = Some(now);
        let idle = self.limits.idle;
        let gone: Vec<String> = self
            .instruments
            .iter()
            .filter(|(_, i)| now.duration_since(i.last_seen) >= idle)
            .map(|(k, _)| k.clone())
            .collect();
        for id in gone {
            self.forget(
                &id,
                &format!("not heard from for {} s", idle.as_secs()),
                notices,
            );
        }
    }

    /// Evicts the instrument seen least recently.
    fn evict_least_recent(&mut self, notices: &mut Vec<Notice>) {
        let oldest = self
            .instruments
            .iter()
            .min_by_key(|(_, i)| i.last_tick)
            .map(|(k, _)| k.clone());
        if let Some(id) = oldest {
            let why = format!(
                "more than {} instruments are tracked (the one seen least recently is forgotten)",
                self.limits.max_instruments
            );
            self.forget(&id, &why, notices);
        }
    }

    fn forget(&mut self, id: &str, why: &str, notices: &mut Vec<Notice>) {
        if let Some(mut inst) = self.instruments.remove(id) {
            self.open_bytes -= inst.open_bytes;
            inst.drop_all(id, why, notices);
            self.expired.push(id.to_string());
        }
    }

    /// Drops the oldest open curves, of any instrument, while their samples
    /// pass [`Limits::max_open_bytes`].
    fn enforce_bytes(&mut self, notices: &mut Vec<Notice>) {
        while self.open_bytes > self.limits.max_open_bytes {
            let oldest = self
                .instruments
                .iter()
                .flat_map(|(i, inst)| inst.open.iter().map(move |(c, o)| (o.order, i, c)))
                .min_by_key(|(order, _, _)| *order)
                .map(|(_, i, c)| (i.clone(), c.clone()));
            let Some((i, c)) = oldest else {
                self.open_bytes = 0;
                break;
            };
            let Some(inst) = self.instruments.get_mut(&i) else {
                break;
            };
            if let Some(o) = inst.take(&c) {
                self.open_bytes -= o.bytes;
                notices.push(Notice {
                    instrument: i.clone(),
                    event: Event::IncompleteCurve,
                    curve_id: Some(c.clone()),
                    seq: None,
                    message: format!(
                        "{i}/{c}: dropped unfinished, open curves held more than {} bytes (the oldest is dropped); its segments are in the log",
                        self.limits.max_open_bytes
                    ),
                });
            }
        }
    }

    /// An assembler within `limits`.
    pub fn with_limits(limits: Limits) -> Self {
        Assembler {
            limits,
            ..Assembler::default()
        }
    }

    /// Instruments forgotten (idle or evicted) since the last call.
    pub fn take_expired(&mut self) -> Vec<String> {
        std::mem::take(&mut self.expired)
    }

    /// Instruments tracked now.
    pub fn instruments(&self) -> usize {
        self.instruments.len()
    }

    /// Bytes of samples held by open curves now.
    pub fn open_bytes(&self) -> usize {
        self.open_bytes
    }

    /// Curves started but not complete, per instrument (for status).
    pub fn open_curves(&self) -> usize {
        self.instruments.values().map(|i| i.open.len()).sum()
    }
}

#[cfg(test)]
mod tests;
