//! The fitting stage: a bounded job queue, fitting threads (std threads:
//! fitting is CPU-bound and must never run on zenoh's or tokio's threads),
//! and the messages each job produces.
//!
//! Every job carries a per-instrument ticket; the publisher puts results
//! out in ticket order, so results of one instrument leave in the order
//! its curves arrived even though any thread may fit any curve.
//!
//! Coalescing: when a thread takes an approach-stage job and the final
//! job of the same curve is already queued, the approach fit is skipped
//! (counted in `approach_fits_coalesced`): the final result follows at
//! once, and under load this keeps the cost at one fit per curve and model.

use super::status::{AtomicCounters, Status};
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
    /// The job's ticket.
    pub ticket: u64,
    /// The job's stage.
    pub stage: Stage,
    /// Fits and fitted curves (empty when coalesced).
    pub fits: Vec<(FitMsg, Option<FittedCurveMsg>)>,
}

struct Inner {
    jobs: VecDeque<Job>,
    closed: bool,
}

/// Bounded multi-producer multi-consumer job queue.
pub struct JobQueue {
    inner: Mutex<Inner>,
    not_empty: Condvar,
    not_full: Condvar,
    capacity: usize,
}

/// How far a thread looks ahead for the final job of a curve.
const COALESCE_LOOKAHEAD: usize = 64;

impl JobQueue {
    /// An empty queue holding at most `capacity` jobs.
    pub fn new(capacity: usize) -> Self {
        JobQueue {
            inner: Mutex::new(Inner {
                jobs: VecDeque::new(),
                closed: false,
            }),
            not_empty: Condvar::new(),
            not_full: Condvar::new(),
            capacity: capacity.max(1),
        }
    }

    /// Adds a job, waiting while the queue is full. Returns the queue
    /// length after the push.
    pub fn push(&self, job: Job) -> usize {
        let Ok(mut g) = self.inner.lock() else {
            return 0;
        };
        while g.jobs.len() >= self.capacity && !g.closed {
            g = match self.not_full.wait(g) {
                Ok(g) => g,
                Err(_) => return 0,
            };
        }
        g.jobs.push_back(job);
        let n = g.jobs.len();
        drop(g);
        self.not_empty.notify_one();
        n
    }

    /// Takes the next job (and whether its curve's final job is already
    /// queued); `None` once closed and empty.
    fn pop(&self) -> Option<(Job, bool, usize)> {
        let mut g = self.inner.lock().ok()?;
        loop {
            if let Some(job) = g.jobs.pop_front() {
                let superseded = job.stage == Stage::Approach
                    && g.jobs.iter().take(COALESCE_LOOKAHEAD).any(|j| {
                        j.stage == Stage::Final
                            && j.instrument == job.instrument
                            && j.curve_id == job.curve_id
                    });
                let n = g.jobs.len();
                drop(g);
                self.not_full.notify_one();
                return Some((job, superseded, n));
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
        ticket: job.ticket,
        stage: job.stage,
        fits: out,
    }
}

/// Body of one fitting thread: jobs in, [`Done`]s out, until the queue
/// closes.
pub fn worker(
    queue: Arc<JobQueue>,
    out: std::sync::mpsc::SyncSender<super::Output>,
    status: Arc<Status>,
    fitter: String,
    curve_points: usize,
) {
    while let Some((job, superseded, left)) = queue.pop() {
        status
            .counters
            .queue_fit
            .store(left as u64, std::sync::atomic::Ordering::Relaxed);
        let done = if superseded {
            AtomicCounters::add(&status.counters.approach_fits_coalesced, 1);
            Done {
                instrument: job.instrument.clone(),
                ticket: job.ticket,
                stage: job.stage,
                fits: Vec::new(),
            }
        } else {
            run_job(&job, &fitter, curve_points)
        };
        if out.send(super::Output::Done(done)).is_err() {
            break;
        }
    }
}
