//! The offline sources of the view: a recorded MCAP log (its fits, fitted
//! curves and events, with their times for the page's slider), and
//! instrument files fitted here through the same pipeline as every other
//! front end ([`crate::pipeline::run_curve_keep`]).

use super::feed::lock;
use super::model::{HeldFitted, Model};
use super::ViewError;
use crate::daemon::ticket::CurveRef;
use crate::daemon::work::fitted_curve;
use crate::formats::{read_path_each, ReadOptions};
use crate::mcap_log::reader::{for_each_item, LoggedItem};
use crate::pipeline::{run_curve_keep, PipelineOptions};
use crate::wire::{EventMsg, FitMsg, Stage, SCHEMA_VERSION};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Fitted-curve points per model sent to the page for files.
const CURVE_POINTS: usize = 200;

/// Loads the fits, fitted curves and events of the MCAP log `path` into
/// the model, in file order. Returns the number of fit messages read.
/// An unfinished log is read up to where it stops (the reason is shown
/// as the model's progress line).
pub fn load_recording(path: &Path, model: &Mutex<Model>) -> Result<u64, ViewError> {
    let mut fits = 0u64;
    let mut pipeline = None;
    let mut batch: Vec<LoggedItem> = Vec::new();
    let flush = |batch: &mut Vec<LoggedItem>, fits: &mut u64| {
        let mut m = lock(model);
        for item in batch.drain(..) {
            let LoggedItem::Message(msg) = item else {
                continue;
            };
            let topic = msg.topic.as_str();
            if topic.contains("/fits/") {
                if let Ok(f) = serde_json::from_slice::<FitMsg>(&msg.data) {
                    *fits += 1;
                    m.add_fit(f);
                }
            } else if topic.contains("/fitted/") {
                if let Ok((about, held)) = HeldFitted::from_json(msg.data.to_vec()) {
                    m.add_held_fitted(&about, held);
                }
            } else if topic.ends_with("/events") {
                if let Ok(e) = serde_json::from_slice::<EventMsg>(&msg.data) {
                    m.add_event(e);
                }
            }
        }
    };
    let stopped = for_each_item(path, |item| match item {
        LoggedItem::Metadata { name, entries } if name == "afmfit" => {
            pipeline = entries
                .get("config")
                .and_then(|c| serde_json::from_str::<serde_json::Value>(c).ok())
                .and_then(|c| c.get("pipeline").cloned());
        }
        LoggedItem::Message(ref m) if m.topic.ends_with("/segments") => {}
        other => {
            batch.push(other);
            if batch.len() >= 1024 {
                flush(&mut batch, &mut fits);
            }
        }
    })
    .map_err(|e| ViewError::Source(e.to_string()))?;
    flush(&mut batch, &mut fits);
    let mut m = lock(model);
    m.pipeline = pipeline;
    m.progress = Some(match stopped {
        None => format!("{fits} fits read from {}", path.display()),
        Some(why) => format!(
            "{fits} fits read from {}; reading stopped: {why}",
            path.display()
        ),
    });
    Ok(fits)
}

/// The files among `paths`, directories searched recursively for the
/// suffixes the readers know, in name order.
///
/// A directory without curve files is not an error here: the page opens
/// empty (and says so), which a person may fill by fitting files later.
pub fn expand(paths: &[PathBuf]) -> Result<Vec<PathBuf>, ViewError> {
    match crate::formats::find_files(paths) {
        Ok(files) => Ok(files),
        Err(e @ crate::formats::FormatError::NoCurveFiles { .. }) => {
            tracing::warn!("{e}");
            Ok(Vec::new())
        }
        Err(e) => Err(ViewError::Source(e.to_string())),
    }
}

/// Fits every curve of `files` with `opts` and adds the results to the
/// model as they come, file by file (instrument `files`, one map per
/// file). A file that cannot be read becomes an event; the others go on.
pub fn fit_files(
    files: &[PathBuf],
    opts: &PipelineOptions,
    read: &ReadOptions,
    model: &Mutex<Model>,
) {
    let opts = Arc::new(opts.clone());
    lock(model).pipeline = serde_json::to_value(&*opts).ok();
    let mut curves = 0usize;
    for (k, path) in files.iter().enumerate() {
        lock(model).progress = Some(format!(
            "fitting file {} of {}: {} ({curves} curves so far)",
            k + 1,
            files.len(),
            path.display()
        ));
        // Each curve's results go into the model as soon as it is fitted
        // (the reader fits a file's curves in parallel), so a large map
        // fills in on the page while it is being fitted.
        let result = read_path_each(path, read, |curve| {
            // A curve that cannot be read is reported as an event below;
            // the others are shown.
            let curve = curve?;
            let source = curve.source.clone();
            let about = CurveRef::new(
                "files",
                &format!("{source}#{}", curve.index),
                Stage::Final,
                &curve,
                0,
                crate::daemon::now_ns(),
            );
            let fits = run_curve_keep(&curve, &opts);
            let now = crate::daemon::now_ns();
            let msgs: Vec<_> = fits
                .results
                .iter()
                .map(|r| {
                    let msg = FitMsg {
                        schema_version: SCHEMA_VERSION,
                        fitter: "afmfit view".into(),
                        instrument: about.instrument.clone(),
                        curve_id: about.curve_id.clone(),
                        curve_index: about.curve_index,
                        source: Some(source.clone()),
                        grid_index: about.grid_index,
                        position_m: about.position_m,
                        stage: Stage::Final,
                        seq: 0,
                        received_ns: about.received_ns,
                        fitted_ns: now,
                        result: r.into(),
                    };
                    (msg, fitted_curve(&about, &fits, r, CURVE_POINTS))
                })
                .collect();
            let mut m = lock(model);
            for (fit, curve) in msgs {
                m.add_fit(fit);
                if let Some(c) = curve {
                    m.add_fitted(c);
                }
            }
            Ok::<(), crate::formats::FormatError>(())
        });
        let read_error = |message: String| EventMsg {
            schema_version: SCHEMA_VERSION,
            fitter: "afmfit view".into(),
            time_ns: crate::daemon::now_ns(),
            level: crate::wire::EventLevel::Warning,
            code: "read_error".into(),
            instrument: None,
            curve_id: None,
            seq: None,
            message,
        };
        match result {
            Ok(done) => {
                for r in done {
                    match r {
                        Ok(()) => curves += 1,
                        Err(e) => lock(model).add_event(read_error(e.to_string())),
                    }
                }
            }
            Err(e) => lock(model).add_event(read_error(e.to_string())),
        }
    }
    lock(model).progress = Some(format!("{curves} curves fitted from {} files", files.len()));
}
