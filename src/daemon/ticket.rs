//! Result tickets: every curve's results leave exactly once.
//!
//! The publisher puts an instrument's results out in the order its curves
//! arrived, per stage (see the `publish` module): a result is held until
//! every earlier ticket of its instrument and stage is completed. So a
//! ticket that was issued and never completed would hold back all of that
//! instrument's later results.
//!
//! The intake issues a [`ResultTicket`] with every job. It is consumed by
//! [`ResultTicket::complete`], once: with the fits (fitted, or `shed`
//! under overload), or with none (a preview coalesced into its final
//! result). A ticket dropped without being completed (a fitting thread
//! that panicked, a job lost on an error path) completes itself: a final
//! result goes out as one `skipped` fit per model, saying it was dropped
//! without a result; a preview (approach stage) goes out as nothing, like
//! a coalesced one, since its final result follows. Either way the
//! instrument's later results are not held back, and since `complete`
//! takes the ticket by value no result can leave twice.

use super::work::{Done, FitOut};
use crate::curve::Curve;
use crate::fit::{FitResult, FitRow, Status};
use crate::models::ModelKind;
use crate::wire::{FitMsg, Stage, SCHEMA_VERSION};
use std::collections::HashMap;
use std::sync::Arc;

/// Where completed tickets go: the daemon's outbox (which publishes them
/// in ticket order), or a test's list.
pub trait Outlet: Send + Sync {
    /// Takes the results of one completed ticket.
    fn done(&self, done: Done);
    /// Id of the fitter the results are from.
    fn fitter(&self) -> &str;
}

/// The curve a ticket stands for: what each of its result messages
/// repeats.
#[derive(Debug, Clone, PartialEq)]
pub struct CurveRef {
    /// Instrument id.
    pub instrument: String,
    /// Curve id from the segments.
    pub curve_id: String,
    /// Approach-only or final.
    pub stage: Stage,
    /// Index of the curve in its source.
    pub curve_index: u64,
    /// Where the curve came from (file, map…).
    pub source: String,
    /// Position in a map, if any.
    pub grid_index: Option<[u32; 2]>,
    /// Stage position `[x, y]`, m, if the segments gave both.
    pub position_m: Option<[f64; 2]>,
    /// Sequence number of the segment that completed the input.
    pub seq: u64,
    /// Arrival time of that segment, ns since the Unix epoch.
    pub received_ns: u64,
}

impl CurveRef {
    /// The reference to `curve` of `instrument`, for `stage`, completed by
    /// segment `seq` received at `received_ns`.
    pub fn new(
        instrument: &str,
        curve_id: &str,
        stage: Stage,
        curve: &Curve,
        seq: u64,
        received_ns: u64,
    ) -> Self {
        CurveRef {
            instrument: instrument.to_string(),
            curve_id: curve_id.to_string(),
            stage,
            curve_index: curve.index as u64,
            source: curve.source.clone(),
            grid_index: curve.meta.grid_index.map(|(x, y)| [x, y]),
            position_m: curve
                .meta
                .position_x
                .zip(curve.meta.position_y)
                .map(|(x, y)| [x, y]),
            seq,
            received_ns,
        }
    }
}

/// The right and the duty to put one curve's results out, in its place
/// in the instrument's order. Consumed by [`ResultTicket::complete`];
/// dropping it instead completes it as `skipped` (see the module doc).
pub struct ResultTicket {
    /// `None` once completed.
    issued: Option<Issued>,
    /// What the results are about (kept after completion for readers).
    about: CurveRef,
}

struct Issued {
    outlet: Arc<dyn Outlet>,
    number: u64,
    models: Vec<ModelKind>,
}

impl ResultTicket {
    /// The curve this ticket stands for.
    pub fn about(&self) -> &CurveRef {
        &self.about
    }

    /// Its place in the instrument's order (per stage), from 0.
    pub fn number(&self) -> u64 {
        self.issued.as_ref().map_or(0, |i| i.number)
    }

    /// The fit message of this curve carrying `result`, fitted at
    /// `fitted_ns`.
    pub fn fit_msg(&self, fitted_ns: u64, result: &FitResult) -> FitMsg {
        let a = &self.about;
        FitMsg {
            schema_version: SCHEMA_VERSION,
            fitter: self
                .issued
                .as_ref()
                .map_or(String::new(), |i| i.outlet.fitter().to_string()),
            instrument: a.instrument.clone(),
            curve_id: a.curve_id.clone(),
            curve_index: a.curve_index,
            source: Some(a.source.clone()),
            grid_index: a.grid_index,
            position_m: a.position_m,
            stage: a.stage,
            seq: a.seq,
            received_ns: a.received_ns,
            fitted_ns,
            result: FitRow::from(result),
        }
    }

    /// One fit message per model of the ticket's pipeline, each a failed
    /// result with `status` and `reason` (no fitted curves).
    pub fn failed_fits(&self, status: Status, reason: &str) -> Vec<FitOut> {
        let now = super::now_ns();
        let models = self.issued.as_ref().map_or(&[][..], |i| &i.models[..]);
        models
            .iter()
            .map(|m| {
                let r = FitResult::failed(*m, status, reason);
                FitOut {
                    msg: self.fit_msg(now, &r),
                    curve: None,
                    status,
                }
            })
            .collect()
    }

    /// Puts the curve's results out (none for a coalesced preview), in
    /// the ticket's turn.
    pub fn complete(mut self, fits: Vec<FitOut>) {
        self.finish(fits);
    }

    fn finish(&mut self, fits: Vec<FitOut>) {
        if let Some(i) = self.issued.take() {
            i.outlet.done(Done {
                instrument: self.about.instrument.clone(),
                curve_id: self.about.curve_id.clone(),
                ticket: i.number,
                stage: self.about.stage,
                fits,
            });
        }
    }
}

impl Drop for ResultTicket {
    fn drop(&mut self) {
        if self.issued.is_none() {
            return;
        }
        let a = &self.about;
        tracing::warn!(
            instrument = a.instrument,
            curve_id = a.curve_id,
            "result ticket dropped without a result: answered `skipped`"
        );
        let fits = match a.stage {
            Stage::Final => {
                let reason = format!(
                    "{}/{}: dropped without a result (the fitter lost the job on an error path); its raw segments are in the MCAP log, re-fit them with `afmfit log LOG --refit`",
                    a.instrument, a.curve_id
                );
                self.failed_fits(Status::Skipped, &reason)
            }
            // A preview: its final result follows.
            Stage::Approach => Vec::new(),
        };
        self.finish(fits);
    }
}

impl std::fmt::Debug for ResultTicket {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ResultTicket")
            .field("about", &self.about)
            .field("number", &self.issued.as_ref().map(|i| i.number))
            .finish()
    }
}

/// Issues tickets in order, per instrument and stage.
#[derive(Default)]
pub struct Tickets {
    next: HashMap<(String, Stage), u64>,
}

impl Tickets {
    /// The next ticket for `about`'s instrument and stage; its results go
    /// to `outlet`, and a `skipped` answer names `models`.
    pub fn issue(
        &mut self,
        outlet: Arc<dyn Outlet>,
        about: CurveRef,
        models: Vec<ModelKind>,
    ) -> ResultTicket {
        let next = self
            .next
            .entry((about.instrument.clone(), about.stage))
            .or_insert(0);
        let number = *next;
        *next += 1;
        ResultTicket {
            issued: Some(Issued {
                outlet,
                number,
                models,
            }),
            about,
        }
    }

    /// Tickets issued so far for `instrument` and `stage`.
    pub fn issued(&self, instrument: &str, stage: Stage) -> u64 {
        self.next
            .get(&(instrument.to_string(), stage))
            .copied()
            .unwrap_or(0)
    }

    /// Forgets `instrument` (its next tickets start at 0 again).
    pub fn forget(&mut self, instrument: &str) {
        self.next.remove(&(instrument.to_string(), Stage::Approach));
        self.next.remove(&(instrument.to_string(), Stage::Final));
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use std::sync::Mutex;

    /// An outlet that keeps what it is given.
    #[derive(Default)]
    pub struct Kept(pub Mutex<Vec<Done>>);

    impl Outlet for Kept {
        fn done(&self, done: Done) {
            self.0.lock().unwrap().push(done);
        }
        fn fitter(&self) -> &str {
            "f"
        }
    }

    fn about(curve: &str, stage: Stage) -> CurveRef {
        let c = crate::synth::synthesize(&crate::synth::SynthParams::default(), 1);
        CurveRef::new("i", curve, stage, &c, 7, 0)
    }

    #[test]
    fn tickets_are_numbered_per_instrument_and_stage_and_answered_once() {
        let kept = Arc::new(Kept::default());
        let outlet: Arc<dyn Outlet> = kept.clone();
        let mut t = Tickets::default();
        let a = t.issue(
            outlet.clone(),
            about("a", Stage::Final),
            vec![ModelKind::Kvm],
        );
        let p = t.issue(
            outlet.clone(),
            about("b", Stage::Approach),
            vec![ModelKind::Kvm],
        );
        let b = t.issue(
            outlet.clone(),
            about("b", Stage::Final),
            vec![ModelKind::Kvm],
        );
        assert_eq!((a.number(), p.number(), b.number()), (0, 0, 1));
        assert_eq!(t.issued("i", Stage::Final), 2);
        // Completed: once, with what it was given; its drop adds nothing.
        let fits = a.failed_fits(Status::Shed, "x");
        a.complete(fits);
        // Dropped: a preview goes out empty, a final as `skipped`.
        drop(p);
        drop(b);
        let done = std::mem::take(&mut *kept.0.lock().unwrap());
        let summary: Vec<_> = done
            .iter()
            .map(|d| {
                let statuses: Vec<&str> = d.fits.iter().map(|f| f.status.code()).collect();
                (d.curve_id.as_str(), d.stage, d.ticket, statuses)
            })
            .collect();
        assert_eq!(
            summary,
            [
                ("a", Stage::Final, 0, vec!["shed"]),
                ("b", Stage::Approach, 0, vec![]),
                ("b", Stage::Final, 1, vec!["skipped"]),
            ]
        );
        let skipped = &done[2].fits[0].msg;
        assert!(
            skipped
                .result
                .reason
                .contains("i/b: dropped without a result"),
            "{}",
            skipped.result.reason
        );
        assert_eq!((skipped.fitter.as_str(), skipped.seq), ("f", 7));
        t.forget("i");
        assert_eq!(t.issued("i", Stage::Final), 0);
    }
}
