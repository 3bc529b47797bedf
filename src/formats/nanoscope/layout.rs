//! The read plan: which stored sample goes into which segment, at what
//! time, for ramps, holds, scripts and PeakForce periods.

use super::channel::count;
use super::header::Section;
use crate::curve::{Modulation, SegmentKind};

/// One sample of the read plan: where it is stored and when it was taken.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sample {
    /// Index within the curve's stored block.
    pub(super) pos: usize,
    /// Time from curve start (s), NaN when the header does not say.
    pub(super) time: f64,
    /// Synthesised piezo height (m), NaN when there is none.
    pub(super) ramp: f64,
}

/// One segment of the read plan.
#[derive(Debug)]
pub(super) struct SegPlan {
    pub(super) kind: SegmentKind,
    /// `hold` or `modulation` for the segments that have a name.
    pub(super) name: Option<&'static str>,
    pub(super) modulation: Option<Modulation>,
    pub(super) samples: Vec<Sample>,
}

/// A segment's plan as columns, computed once per file so that decoding a
/// curve whose samples are all valid is a few straight passes over slices
/// (the per-sample plan walk was most of the read time of a force volume).
#[derive(Debug)]
pub(super) struct PlanColumns {
    /// The stored positions as one consecutive run: the lowest position and
    /// whether the segment runs through them downwards (an extend block is
    /// stored from the turnaround backwards); `None` for any other order
    /// (a PeakForce period wraps round its block).
    pub(super) run: Option<(usize, bool)>,
    /// Number of samples.
    pub(super) n: usize,
    /// Sample times (s) when the header gives every one, else `None`.
    pub(super) time: Option<Vec<f64>>,
    /// Synthesised piezo height (m) per sample (NaN when there is none).
    pub(super) ramp: Vec<f64>,
}

impl PlanColumns {
    pub(super) fn of(sp: &SegPlan) -> PlanColumns {
        let s = &sp.samples;
        let steps = |d: isize| {
            s.windows(2)
                .all(|w| w[1].pos as isize - w[0].pos as isize == d)
        };
        let run = match (s.first(), s.last()) {
            (Some(a), Some(_)) if s.len() == 1 => Some((a.pos, false)),
            (Some(a), Some(_)) if steps(1) => Some((a.pos, false)),
            (Some(_), Some(b)) if steps(-1) => Some((b.pos, true)),
            _ => None,
        };
        PlanColumns {
            run,
            n: s.len(),
            time: s
                .iter()
                .all(|x| x.time.is_finite())
                .then(|| s.iter().map(|x| x.time).collect()),
            ramp: s.iter().map(|x| x.ramp).collect(),
        }
    }

    /// The kept samples (`mask` by stored position) as one range `from..to`
    /// in time order, when they are one range (fill values sit where a ramp
    /// stopped early: at its ends); `None` when none is kept or they are not
    /// consecutive.
    pub(super) fn kept_range(&self, samples: &[Sample], mask: &[bool]) -> Option<(usize, usize)> {
        if let Some((lo, down)) = self.run {
            let m = mask.get(lo..lo.checked_add(self.n)?)?;
            let count = m.iter().filter(|&&k| k).count();
            let (a, b) = (m.iter().position(|&k| k)?, m.iter().rposition(|&k| k)?);
            if count != b + 1 - a {
                return None;
            }
            return Some(if down {
                (self.n - 1 - b, self.n - a)
            } else {
                (a, b + 1)
            });
        }
        let kept = |s: &Sample| mask.get(s.pos) == Some(&true);
        let a = samples.iter().position(kept)?;
        let b = samples.iter().rposition(kept)?;
        samples[a..=b].iter().all(kept).then_some((a, b + 1))
    }

    /// One column of a curve from its stored words: the segment's samples
    /// `from..to` (in time order), each word times `scale`. A slice pass
    /// where the segment is one stored run; by position otherwise, NaN for
    /// a position not in `words`.
    pub(super) fn column(
        &self,
        samples: &[Sample],
        words: &[i32],
        scale: f64,
        (from, to): (usize, usize),
    ) -> Vec<f64> {
        let value = |w: &i32| f64::from(*w) * scale;
        let run = self.run.and_then(|(lo, down)| {
            // Time index i is stored at lo + i upwards, lo + n − 1 − i downwards.
            let (a, b) = if down {
                (lo + self.n - to, lo + self.n - from)
            } else {
                (lo + from, lo + to)
            };
            Some((words.get(a..b)?, down))
        });
        match run {
            Some((block, true)) => block.iter().rev().map(value).collect(),
            Some((block, false)) => block.iter().map(value).collect(),
            None => samples[from..to]
                .iter()
                .map(|s| words.get(s.pos).map_or(f64::NAN, value))
                .collect(),
        }
    }
}

/// The stored layout of one curve.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Layout {
    /// Extend (reversed), optional hold, retract.
    Ramp { ext: usize, hold: usize, ret: usize },
    /// Script segments in time order.
    Script(Vec<ScriptSeg>),
    /// One PeakForce period: `n` extend (reversed) and `n` retract samples.
    PeakForce { n: usize },
}

/// One segment of a ramp script.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct ScriptSeg {
    pub(super) kind: SegmentKind,
    /// `hold` (no Z ramp, no modulation) or `modulation` (no Z ramp, a
    /// `Segment Modulation Frequency` above 0).
    pub(super) name: Option<&'static str>,
    pub(super) modulation: Option<Modulation>,
    /// Stored samples.
    pub(super) n: usize,
    /// Sample period (s), NaN when unknown.
    pub(super) dt: f64,
    /// Z ramp start and size (m, towards the sample positive), NaN when
    /// the segment has none.
    pub(super) start: f64,
    pub(super) size: f64,
}

impl Layout {
    pub(super) fn samples(&self) -> usize {
        match self {
            // Saturating: a corrupt header's counts then fail the length
            // check instead of overflowing.
            Layout::Ramp { ext, hold, ret } => ext.saturating_add(*hold).saturating_add(*ret),
            Layout::Script(s) => s.iter().fold(0usize, |a, s| a.saturating_add(s.n)),
            Layout::PeakForce { n } => n.saturating_mul(2),
        }
    }
}

/// Segment durations (s) and ramp length (m) from the header.
pub(super) struct Timing {
    pub(super) ext: Option<f64>,
    pub(super) ret: Option<f64>,
    pub(super) hold: Option<f64>,
    pub(super) ramp_m: Option<f64>,
}

/// The read plan of a ramp or script layout.
pub(super) fn ramp_plan(layout: &Layout, t: &Timing) -> Vec<SegPlan> {
    let mut plan = Vec::new();
    match layout {
        Layout::Ramp { ext, hold, ret } => {
            let (ext, hold, ret) = (*ext, *hold, *ret);
            let step = |dur: Option<f64>, n: usize| dur.map_or(f64::NAN, |d| d / n.max(1) as f64);
            let (de, dh, dr) = (step(t.ext, ext), step(t.hold, hold), step(t.ret, ret));
            let r = t.ramp_m.unwrap_or(f64::NAN);
            let te = de * ext as f64;
            let th = if hold > 0 { te + dh * hold as f64 } else { te };
            let seg = |kind, n: usize, f: &dyn Fn(usize) -> Sample| SegPlan {
                kind,
                name: (kind == SegmentKind::Pause).then_some("hold"),
                modulation: None,
                samples: (0..n).map(f).collect(),
            };
            plan.push(seg(SegmentKind::Approach, ext, &|i| {
                let pos = ext - 1 - i;
                Sample {
                    pos,
                    time: i as f64 * de,
                    ramp: r * pos as f64 / ext as f64,
                }
            }));
            if hold > 0 {
                plan.push(seg(SegmentKind::Pause, hold, &|i| Sample {
                    pos: ext + i,
                    time: te + i as f64 * dh,
                    ramp: 0.0 * r,
                }));
            }
            plan.push(seg(SegmentKind::Retract, ret, &|i| Sample {
                pos: ext + hold + i,
                time: th + i as f64 * dr,
                ramp: r * i as f64 / ret.max(1) as f64,
            }));
        }
        Layout::Script(segs) => {
            let (mut pos, mut time, mut z) = (0usize, 0.0, f64::NAN);
            for &ScriptSeg {
                kind,
                name,
                modulation,
                n,
                dt,
                start,
                size,
            } in segs
            {
                if start.is_finite() {
                    z = start;
                }
                let z0 = z;
                let samples = (0..n)
                    .map(|i| {
                        let zi = if size.is_finite() {
                            z0 + size * i as f64 / n as f64
                        } else {
                            z0
                        };
                        Sample {
                            pos: pos + i,
                            time: time + i as f64 * dt,
                            ramp: -zi,
                        }
                    })
                    .collect();
                if size.is_finite() {
                    z = z0 + size;
                }
                pos += n;
                time += n as f64 * dt;
                plan.push(SegPlan {
                    kind,
                    name,
                    modulation,
                    samples,
                });
            }
        }
        Layout::PeakForce { .. } => {}
    }
    plan.retain(|s| !s.samples.is_empty());
    plan
}

/// The read plan of one PeakForce period of `2n` samples at `freq` (Hz):
/// rotated so that the sample `sync` samples into the time-ordered period
/// ends the approach, with a cosine of amplitude `amp` (m) as the piezo.
pub(super) fn peakforce_plan(n: usize, freq: f64, sync: f64, amp: f64) -> Vec<SegPlan> {
    let period = 2 * n;
    let dt = 1.0 / (freq * period as f64);
    let s = (sync.round() as i64).rem_euclid(period as i64) as usize;
    let stored = |c: usize| if c < n { n - 1 - c } else { c };
    let sample = |j: usize| {
        let c = (j + s + 1 + n) % period;
        Sample {
            pos: stored(c),
            time: j as f64 * dt,
            ramp: amp * (std::f64::consts::PI * (j + 1) as f64 / n as f64).cos(),
        }
    };
    vec![
        SegPlan {
            kind: SegmentKind::Approach,
            name: None,
            modulation: None,
            samples: (0..n).map(sample).collect(),
        },
        SegPlan {
            kind: SegmentKind::Retract,
            name: None,
            modulation: None,
            samples: (n..period).map(sample).collect(),
        },
    ]
}

/// The script segments of a `\*Ciao force list`.
pub(super) fn script_layout(force: &Section) -> Option<Vec<ScriptSeg>> {
    let samples = force.list("Segment Samples");
    let periods: Vec<f64> = list_with_units(force.get("Segment Sample Period").unwrap_or(""));
    let durations = force.list("Segment Duration");
    let starts = list_with_units(force.get("Segment Ramp Start").unwrap_or(""));
    let sizes = list_with_units(force.get("Segment Ramp Size").unwrap_or(""));
    // Modulations (ScriptModulation.spm): frequencies as plain numbers
    // (Hz), amplitudes with units (`200000 pN`, `0.2 V`); only a length
    // unit gives an amplitude in m.
    let frequencies = force.list("Segment Modulation Frequency");
    let amplitudes = list_with_units(force.get("Segment Modulation Amplitude").unwrap_or(""));
    if samples.is_empty() {
        return None;
    }
    samples
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let n = count((*n)?)?;
            let dt = periods
                .get(i)
                .copied()
                .filter(|p| p.is_finite() && *p > 0.0)
                .or_else(|| {
                    durations
                        .get(i)
                        .copied()
                        .flatten()
                        .map(|d| d / n.max(1) as f64)
                })
                .unwrap_or(f64::NAN);
            let size = sizes.get(i).copied().unwrap_or(f64::NAN);
            let kind = if size > 0.0 {
                SegmentKind::Approach
            } else if size < 0.0 {
                SegmentKind::Retract
            } else {
                SegmentKind::Pause
            };
            let modulation = frequencies
                .get(i)
                .copied()
                .flatten()
                .filter(|f| f.is_finite() && *f > 0.0)
                .map(|frequency| Modulation {
                    frequency,
                    amplitude: amplitudes.get(i).copied().filter(|a| a.is_finite()),
                });
            let name = match (kind, modulation) {
                (SegmentKind::Pause, Some(_)) => Some("modulation"),
                (SegmentKind::Pause, None) => Some("hold"),
                _ => None,
            };
            Some(ScriptSeg {
                kind,
                name,
                modulation: modulation.filter(|_| kind == SegmentKind::Pause),
                n,
                dt,
                start: starts.get(i).copied().unwrap_or(f64::NAN),
                size,
            })
        })
        .collect()
}

/// A comma list of numbers with units (`48 µs, 976 µs,`, `0.0 nm,  ,
/// 200.0 nm,`) in SI; empty or unknown fields are NaN.
pub(super) fn list_with_units(s: &str) -> Vec<f64> {
    let mut v: Vec<&str> = s.split(',').collect();
    if v.last().is_some_and(|t| t.trim().is_empty()) {
        v.pop();
    }
    v.into_iter()
        .map(|t| {
            let mut p = t.split_whitespace();
            let Some(x) = p.next().and_then(|x| x.parse::<f64>().ok()) else {
                return f64::NAN;
            };
            let f = match p.next().unwrap_or("") {
                "nm" | "ns" => 1e-9,
                "µs" | "us" | "µm" | "um" | "~m" => 1e-6,
                "ms" | "mm" => 1e-3,
                "s" | "m" | "" => 1.0,
                _ => f64::NAN,
            };
            x * f
        })
        .collect()
}
