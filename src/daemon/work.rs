//! The fitting stage: a bounded job queue, fitting threads (std threads:
//! fitting is CPU-bound and must never run on zenoh's or tokio's threads),
//! and the messages each job produces.
//!
//! Every job carries a [`ResultTicket`] (per instrument and stage);
//! results are put out in ticket order (see the `publish` module), so
//! results of one instrument leave in the order its curves arrived even
//! though any thread may fit any curve. A job's ticket is completed once,
//! whatever becomes of the job (fitted, shed, coalesced, or dropped on an
//! error path: see the `ticket` module).
//!
//! Coalescing: when the final job of a curve is queued while its
//! approach-stage job is still waiting, the approach job is dropped
//! (counted in `approach_fits_coalesced`): the final result follows at
//! once, and under load this keeps the cost near one fit per curve and
//! model. Final jobs go first.

use super::status::Status;
use super::ticket::{CurveRef, ResultTicket};
use crate::curve::Curve;
use crate::fit::{model_force, FitResult, Status as FitStatus};
use crate::pipeline::{run_curve_keep, CurveFits, PipelineOptions};
use crate::wire::{FitMsg, FittedCurveMsg, Stage, SCHEMA_VERSION};
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};

/// One curve (or its approach) to fit.
pub struct Job {
    /// Its place in the instrument's result order, and what the results
    /// are about (instrument, curve id, stage, triggering segment).
    pub ticket: ResultTicket,
    /// The curve to fit.
    pub curve: Curve,
    /// The pipeline in force when the segment arrived.
    pub opts: Arc<PipelineOptions>,
}

impl Job {
    fn instrument(&self) -> &str {
        &self.ticket.about().instrument
    }
    fn curve_id(&self) -> &str {
        &self.ticket.about().curve_id
    }
    fn stage(&self) -> Stage {
        self.ticket.about().stage
    }
}

/// What a job produced, for the publisher (made by
/// [`ResultTicket::complete`]).
pub struct Done {
    /// Instrument id.
    pub instrument: String,
    /// Curve id.
    pub curve_id: String,
    /// The job's ticket.
    pub ticket: u64,
    /// The job's stage.
    pub stage: Stage,
    /// Fits and fitted curves (empty when coalesced).
    pub fits: Vec<FitOut>,
}

/// One model's answer for a curve: its fit message, maybe its fitted
/// curve, and its status (typed, so that nobody reads it back from the
/// message).
pub struct FitOut {
    /// The fit message.
    pub msg: FitMsg,
    /// The decimated measured and model curves (successful fits).
    pub curve: Option<FittedCurveMsg>,
    /// The fit's status.
    pub status: FitStatus,
}

/// What [`JobQueue::push`] did.
#[derive(Default)]
pub struct Pushed {
    /// Jobs queued after the push.
    pub len: usize,
    /// The same curve's approach job, taken out (not fitted).
    pub superseded: Option<Job>,
    /// Jobs shed to stay within capacity (not fitted).
    pub shed: Vec<Job>,
}

struct Inner {
    finals: VecDeque<Job>,
    approaches: VecDeque<Job>,
    closed: bool,
}

impl Inner {
    fn len(&self) -> usize {
        self.finals.len() + self.approaches.len()
    }
}

/// Bounded job queue, final-stage jobs first: a final result is what a
/// client waits for, an approach-stage one only a preview. Pushing a final
/// job takes the same curve's approach job out of the queue if it has not
/// started (its result would be superseded at once).
pub struct JobQueue {
    inner: Mutex<Inner>,
    not_empty: Condvar,
    capacity: usize,
}

impl JobQueue {
    /// An empty queue holding at most `capacity` jobs.
    pub fn new(capacity: usize) -> Self {
        JobQueue {
            inner: Mutex::new(Inner {
                finals: VecDeque::new(),
                approaches: VecDeque::new(),
                closed: false,
            }),
            not_empty: Condvar::new(),
            capacity: capacity.max(1),
        }
    }

    /// Adds a job without ever waiting. Returns the queue length after the
    /// push, the approach job it superseded (same curve), and the jobs shed
    /// to stay within capacity: approach-stage jobs first (oldest first),
    /// then the oldest waiting final job. Shed jobs are not fitted; the
    /// caller publishes `shed` results for them (their raw segments are in
    /// the log, for `afmfit log --refit`). Should the queue be unusable (a
    /// thread panicked holding its lock), the job is dropped and its ticket
    /// answers `skipped`.
    pub fn push(&self, job: Job) -> Pushed {
        let mut out = Pushed::default();
        let Ok(mut g) = self.inner.lock() else {
            return out;
        };
        match job.stage() {
            Stage::Final => {
                if let Some(i) = g.approaches.iter().position(|j| {
                    j.instrument() == job.instrument() && j.curve_id() == job.curve_id()
                }) {
                    out.superseded = g.approaches.remove(i);
                }
                g.finals.push_back(job);
            }
            Stage::Approach => g.approaches.push_back(job),
        }
        while g.len() > self.capacity {
            let Some(j) = g.approaches.pop_front().or_else(|| g.finals.pop_front()) else {
                break;
            };
            out.shed.push(j);
        }
        out.len = g.len();
        drop(g);
        self.not_empty.notify_one();
        out
    }

    /// Takes the next job; `None` once closed and empty.
    fn pop(&self) -> Option<(Job, usize)> {
        let mut g = self.inner.lock().ok()?;
        loop {
            if let Some(job) = g.finals.pop_front().or_else(|| g.approaches.pop_front()) {
                let n = g.len();
                return Some((job, n));
            }
            if g.closed {
                return None;
            }
            g = self.not_empty.wait(g).ok()?;
        }
    }

    /// No more jobs will come; threads finish what is queued, then stop.
    pub fn close(&self) {
        if let Ok(mut g) = self.inner.lock() {
            g.closed = true;
        }
        self.not_empty.notify_all();
    }
}

/// Decimated measured and model curves (at most `points` points).
pub fn fitted_curve(
    about: &CurveRef,
    fits: &CurveFits,
    result: &FitResult,
    points: usize,
) -> Option<FittedCurveMsg> {
    let ind = fits.indentation.as_ref()?;
    let c = result.contact_point_m?.value * ind.deformation_factor;
    let n = ind.approach.len();
    if n == 0 {
        return None;
    }
    let step = n.div_ceil(points.max(2)).max(1);
    let idx: Vec<usize> = (0..n)
        .step_by(step)
        .chain((n % step != 1).then(|| n - 1))
        .collect();
    let mut msg = FittedCurveMsg {
        schema_version: SCHEMA_VERSION,
        instrument: about.instrument.clone(),
        curve_id: about.curve_id.clone(),
        curve_index: about.curve_index,
        model: result.model.key().to_string(),
        stage: about.stage,
        indentation_m: Vec::with_capacity(idx.len()),
        force_N: Vec::with_capacity(idx.len()),
        model_force_N: Vec::with_capacity(idx.len()),
    };
    for i in idx {
        let x = ind.approach.tip_position[i];
        let f = ind.approach.force[i];
        let m = model_force(result, ind, x)?;
        if !(x.is_finite() && f.is_finite() && m.is_finite()) {
            continue;
        }
        msg.indentation_m.push(c - x);
        msg.force_N.push(f);
        msg.model_force_N.push(m);
    }
    Some(msg)
}

/// Fits one job into its messages (one fit, and maybe a fitted curve,
/// per model).
pub fn run_job(job: &Job, curve_points: usize) -> Vec<FitOut> {
    let fits = run_curve_keep(&job.curve, &job.opts);
    let fitted_ns = super::now_ns();
    fits.results
        .iter()
        .map(|r| {
            let curve = fitted_curve(job.ticket.about(), &fits, r, curve_points);
            FitOut {
                msg: job.ticket.fit_msg(fitted_ns, r),
                curve,
                status: r.status,
            }
        })
        .collect()
}

/// Body of one fitting thread: jobs in, each ticket completed with its
/// fits, until the queue closes.
pub fn worker(queue: &JobQueue, status: &Status, curve_points: usize) {
    while let Some((job, left)) = queue.pop() {
        status
            .counters
            .queue_fit
            .store(left as u64, std::sync::atomic::Ordering::Relaxed);
        let fits = run_job(&job, curve_points);
        job.ticket.complete(fits);
    }
}

/// Completes a job that was not run because it was superseded (a
/// preview): nothing is published for it.
pub fn coalesce(job: Job) {
    job.ticket.complete(Vec::new());
}

/// Completes a job shed under overload: one `shed` fit per model, so
/// clients see that the curve arrived and was not fitted.
pub fn shed(job: Job) {
    let a = job.ticket.about();
    let reason = format!(
        "{}/{}: not fitted, the fitter was overloaded (fit queue full); its raw segments are in the MCAP log, re-fit them with `afmfit log LOG --refit`",
        a.instrument, a.curve_id
    );
    let fits = job.ticket.failed_fits(FitStatus::Shed, &reason);
    job.ticket.complete(fits);
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::daemon::ticket::tests::Kept;
    use crate::daemon::ticket::{Outlet, Tickets};

    fn job(tickets: &mut Tickets, outlet: &Arc<dyn Outlet>, curve: &str, stage: Stage) -> Job {
        let c = crate::synth::synthesize(&crate::synth::SynthParams::default(), 1);
        let opts = Arc::new(PipelineOptions::default());
        let models = opts.fits.iter().map(|f| f.model).collect();
        Job {
            ticket: tickets.issue(
                Arc::clone(outlet),
                CurveRef::new("i", curve, stage, &c, 0, 0),
                models,
            ),
            curve: c,
            opts,
        }
    }

    #[test]
    fn finals_first_superseded_previews_and_shedding() {
        let kept = Arc::new(Kept::default());
        let outlet: Arc<dyn Outlet> = kept.clone();
        let mut t = Tickets::default();
        let mut job = |curve: &str, stage| job(&mut t, &outlet, curve, stage);
        let q = JobQueue::new(3);
        assert_eq!(q.push(job("a", Stage::Approach)).len, 1);
        assert_eq!(q.push(job("b", Stage::Approach)).len, 2);
        // The final of `a` takes its queued preview out.
        let p = q.push(job("a", Stage::Final));
        let superseded = p.superseded.expect("a's preview");
        assert_eq!(superseded.curve_id(), "a");
        coalesce(superseded);
        assert_eq!(p.len, 2);
        // Over capacity: previews go first, then the oldest final.
        assert!(q.push(job("c", Stage::Final)).shed.is_empty());
        let p = q.push(job("d", Stage::Final));
        assert_eq!(p.shed.iter().map(Job::curve_id).collect::<Vec<_>>(), ["b"]);
        p.shed.into_iter().for_each(coalesce);
        let mut p = q.push(job("e", Stage::Final));
        assert_eq!(p.shed.iter().map(Job::curve_id).collect::<Vec<_>>(), ["a"]);
        shed(p.shed.remove(0));
        {
            let done = kept.0.lock().unwrap();
            let shed = done.last().unwrap();
            assert_eq!((shed.curve_id.as_str(), shed.ticket), ("a", 0));
            assert!(shed
                .fits
                .iter()
                .all(|f| f.status == FitStatus::Shed && f.msg.result.reason.contains("i/a")));
            // The coalesced previews were answered with nothing.
            assert!(done[..2].iter().all(|d| d.fits.is_empty()));
        }
        // Finals come out first, in order.
        let order: Vec<String> = std::iter::from_fn(|| {
            let g = q.inner.lock().unwrap();
            let empty = g.len() == 0;
            drop(g);
            (!empty).then(|| {
                let job = q.pop().unwrap().0;
                let id = job.curve_id().to_string();
                coalesce(job);
                id
            })
        })
        .collect();
        assert_eq!(order, ["c", "d", "e"]);
    }
}
