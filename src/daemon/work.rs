//! The fitting stage: a bounded job queue, fitting threads (std threads:
//! fitting is CPU-bound and must never run on zenoh's or tokio's threads),
//! and the messages each job produces.
//!
//! Every job carries a ticket per instrument and stage; results are put
//! out in ticket order (see [`super::publish`]), so results of one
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
use crate::fit::{model_force, FitResult};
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
    not_full: Condvar,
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
            not_full: Condvar::new(),
            capacity: capacity.max(1),
        }
    }

    /// Adds a job, waiting while the queue is full. Returns the queue
    /// length after the push and the approach job it superseded, if any.
    pub fn push(&self, job: Job) -> (usize, Option<Job>) {
        let Ok(mut g) = self.inner.lock() else {
            return (0, None);
        };
        while g.len() >= self.capacity && !g.closed {
            g = match self.not_full.wait(g) {
                Ok(g) => g,
                Err(_) => return (0, None),
            };
        }
        let mut superseded = None;
        match job.stage {
            Stage::Final => {
                if let Some(i) = g
                    .approaches
                    .iter()
                    .position(|j| j.instrument == job.instrument && j.curve_id == job.curve_id)
                {
                    superseded = g.approaches.remove(i);
                }
                g.finals.push_back(job);
            }
            Stage::Approach => g.approaches.push_back(job),
        }
        let n = g.len();
        drop(g);
        self.not_empty.notify_one();
        (n, superseded)
    }

    /// Takes the next job; `None` once closed and empty.
    fn pop(&self) -> Option<(Job, usize)> {
        let mut g = self.inner.lock().ok()?;
        loop {
            if let Some(job) = g.finals.pop_front().or_else(|| g.approaches.pop_front()) {
                let n = g.len();
                drop(g);
                self.not_full.notify_one();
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
        self.not_full.notify_all();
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
    let c = result.contact_point_m? * ind.deformation_factor;
    let n = ind.approach.len();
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
        model: result.model.clone(),
        stage: job.stage,
        tip_position_m: Vec::with_capacity(idx.len()),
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
        msg.tip_position_m.push(x);
        msg.indentation_m.push(c - x);
        msg.force_N.push(f);
        msg.model_force_N.push(m);
    }
    Some(msg)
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
            (
                FitMsg {
                    schema_version: SCHEMA_VERSION,
                    fitter: fitter.to_string(),
                    instrument: job.instrument.clone(),
                    curve_id: job.curve_id.clone(),
                    curve_index: job.curve.index as u64,
                    source: Some(job.curve.source.clone()),
                    stage: job.stage,
                    seq: job.seq,
                    received_ns: job.received_ns,
                    fitted_ns,
                    result: r.clone(),
                },
                curve,
            )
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
