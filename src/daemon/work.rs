//! The fitting stage: a bounded job queue, fitting threads (std threads:
//! fitting is CPU-bound and must never run on zenoh's or tokio's threads),
//! and the messages each job produces.
//!
//! Every job carries a ticket per instrument and stage; results are put
//! out in ticket order (see the `publish` module), so results of one
//! instrument leave in the order its curves arrived even though any
//! thread may fit any curve.
//!
//! Coalescing: when the final job of a curve is queued while its
//! approach-stage job is still waiting, the approach job is dropped
//! (counted in `approach_fits_coalesced`): the final result follows at
//! once, and under load this keeps the cost near one fit per curve and
//! model. Final jobs go first.

use super::status::Status;
use crate::curve::Curve;
use crate::fit::{model_force, FitResult, FitRow};
use crate::pipeline::{run_curve_keep, CurveFits, PipelineOptions};
use crate::wire::{FitMsg, FittedCurveMsg, Stage, SCHEMA_VERSION};
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};

/// One curve (or its approach) to fit.
pub struct Job {
    /// Instrument id.
    pub instrument: String,
    /// Per-instrument ticket (publish order).
    pub ticket: u64,
    /// Approach-only or final.
    pub stage: Stage,
    /// Curve id from the segments.
    pub curve_id: String,
    /// The curve to fit.
    pub curve: Curve,
    /// Sequence number of the segment that triggered the job.
    pub seq: u64,
    /// Arrival time of that segment, ns since the Unix epoch.
    pub received_ns: u64,
    /// The pipeline in force when the segment arrived.
    pub opts: Arc<PipelineOptions>,
}

/// What a job produced, for the publisher.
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
    pub fits: Vec<(FitMsg, Option<FittedCurveMsg>)>,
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
    /// the log, for `afmfit log --refit`).
    pub fn push(&self, job: Job) -> Pushed {
        let mut out = Pushed::default();
        let Ok(mut g) = self.inner.lock() else {
            return out;
        };
        match job.stage {
            Stage::Final => {
                if let Some(i) = g
                    .approaches
                    .iter()
                    .position(|j| j.instrument == job.instrument && j.curve_id == job.curve_id)
                {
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
    job: &Job,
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
        instrument: job.instrument.clone(),
        curve_id: job.curve_id.clone(),
        curve_index: job.curve.index as u64,
        model: result.model.key().to_string(),
        stage: job.stage,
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

/// The fit message of `job` carrying `result`.
fn fit_msg(job: &Job, fitter: &str, fitted_ns: u64, result: &FitResult) -> FitMsg {
    FitMsg {
        schema_version: SCHEMA_VERSION,
        fitter: fitter.to_string(),
        instrument: job.instrument.clone(),
        curve_id: job.curve_id.clone(),
        curve_index: job.curve.index as u64,
        source: Some(job.curve.source.clone()),
        grid_index: job.curve.meta.grid_index.map(|(x, y)| [x, y]),
        stage: job.stage,
        seq: job.seq,
        received_ns: job.received_ns,
        fitted_ns,
        result: FitRow::from(result),
    }
}

/// Fits one job into its messages.
pub fn run_job(job: &Job, fitter: &str, curve_points: usize) -> Done {
    let fits = run_curve_keep(&job.curve, &job.opts);
    let fitted_ns = super::now_ns();
    let out = fits
        .results
        .iter()
        .map(|r| {
            let curve = fitted_curve(job, &fits, r, curve_points);
            (fit_msg(job, fitter, fitted_ns, r), curve)
        })
        .collect();
    Done {
        instrument: job.instrument.clone(),
        curve_id: job.curve_id.clone(),
        ticket: job.ticket,
        stage: job.stage,
        fits: out,
    }
}

/// Body of one fitting thread: jobs in, [`Done`]s to `publish`, until the
/// queue closes.
pub fn worker(
    queue: &JobQueue,
    status: &Status,
    fitter: &str,
    curve_points: usize,
    publish: impl Fn(Done),
) {
    while let Some((job, left)) = queue.pop() {
        status
            .counters
            .queue_fit
            .store(left as u64, std::sync::atomic::Ordering::Relaxed);
        publish(run_job(&job, fitter, curve_points));
    }
}

/// The empty result of a job that was not run (superseded).
pub fn skipped(job: &Job) -> Done {
    Done {
        instrument: job.instrument.clone(),
        curve_id: job.curve_id.clone(),
        ticket: job.ticket,
        stage: job.stage,
        fits: Vec::new(),
    }
}

/// The result of a job shed under overload: one `shed` fit per model, so
/// clients see that the curve arrived and was not fitted.
pub fn shed(job: &Job, fitter: &str) -> Done {
    let now = super::now_ns();
    let reason = format!(
        "{}/{}: not fitted, the fitter was overloaded (fit queue full); its raw segments are in the MCAP log, re-fit them with `afmfit log LOG --refit`",
        job.instrument, job.curve_id
    );
    let fits = job
        .opts
        .fits
        .iter()
        .map(|f| {
            let result = FitResult::failed(f.model, crate::fit::Status::Shed, reason.clone());
            (fit_msg(job, fitter, now, &result), None)
        })
        .collect();
    Done {
        fits,
        ..skipped(job)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(curve: &str, stage: Stage, ticket: u64) -> Job {
        Job {
            instrument: "i".into(),
            ticket,
            stage,
            curve_id: curve.into(),
            curve: crate::synth::synthesize(&crate::synth::SynthParams::default(), 1),
            seq: ticket,
            received_ns: 0,
            opts: Arc::new(PipelineOptions::default()),
        }
    }

    #[test]
    fn finals_first_superseded_previews_and_shedding() {
        let q = JobQueue::new(3);
        assert_eq!(q.push(job("a", Stage::Approach, 0)).len, 1);
        assert_eq!(q.push(job("b", Stage::Approach, 1)).len, 2);
        // The final of `a` takes its queued preview out.
        let p = q.push(job("a", Stage::Final, 0));
        assert_eq!(p.superseded.map(|j| j.curve_id), Some("a".to_string()));
        assert_eq!(p.len, 2);
        // Over capacity: previews go first, then the oldest final.
        assert!(q.push(job("c", Stage::Final, 1)).shed.is_empty());
        let p = q.push(job("d", Stage::Final, 2));
        assert_eq!(
            p.shed
                .iter()
                .map(|j| j.curve_id.as_str())
                .collect::<Vec<_>>(),
            ["b"]
        );
        let p = q.push(job("e", Stage::Final, 3));
        assert_eq!(
            p.shed
                .iter()
                .map(|j| j.curve_id.as_str())
                .collect::<Vec<_>>(),
            ["a"]
        );
        let shed = shed(&p.shed[0], "f");
        assert!(shed
            .fits
            .iter()
            .all(|(f, _)| f.result.status == "shed" && f.result.reason.contains("i/a")));
        // Finals come out first, in order.
        let order: Vec<String> = std::iter::from_fn(|| {
            let g = q.inner.lock().unwrap();
            let empty = g.len() == 0;
            drop(g);
            (!empty).then(|| q.pop().unwrap().0.curve_id)
        })
        .collect();
        assert_eq!(order, ["c", "d", "e"]);
    }
}
