//! `afmfit fit`: read files, fit every curve through the pipeline, write
//! one table (and pictures). Exits non-zero when any input could not be
//! read or no curve was fitted; the table is still written, with its
//! header even when it has no row.

use super::args::{advise, pipeline_options, PipelineArgs, ReadArgs};
use afmfit::fit::{Flag, Status};
use afmfit::formats::{find_files, read_path_each, ReadOptions};
use afmfit::models::ModelKind;
use afmfit::output::{Provenance, Row, TableFormat, TableWriter};
use afmfit::pipeline::PipelineOptions;
use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;

/// Numbers take SI units unless they carry a unit: `2.5um`, `10um/s`,
/// `0.05N/m`, `50nm/V`, `3kPa`.
#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// Input files or directories (searched recursively): JPK archives,
    /// CSV/TSV curves, afmformats .tab and .h5 exports, Igor .ibw, NT-MDT
    /// Nova and AFM Workshop exports, Optics11 Chiaro exports (see
    /// `afmfit info` and the README's format table).
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Output table (.csv, .tsv or .jsonl); default: CSV on standard output.
    #[arg(long, short = 'o')]
    out: Option<PathBuf>,
    #[command(flatten)]
    read: ReadArgs,
    /// Worker threads (default: all cores).
    #[arg(long, short = 'j')]
    jobs: Option<usize>,
    /// No progress bar.
    #[arg(long, short = 'q')]
    quiet: bool,
    /// Write pictures to this directory: per curve and model a PNG of force
    /// against indentation with the fit and its residuals; for force maps a
    /// heat map per fitted parameter.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
    #[command(flatten)]
    pipeline: PipelineArgs,
}

/// One file's rows, in curve order: per curve and model its fit, or a
/// `read_error` row for a curve (or a whole file) that could not be read.
/// `options` holds, per model, the JSON of every setting used.
fn fit_file(
    path: &std::path::Path,
    read: &ReadOptions,
    opts: &PipelineOptions,
    options: &[String],
    plots: Option<&std::path::Path>,
) -> Vec<Row> {
    let source = path.display().to_string();
    let provenance = |c: Option<&afmfit::curve::Curve>, k: usize| Provenance {
        position_x_m: c.and_then(|c| c.meta.position_x),
        position_y_m: c.and_then(|c| c.meta.position_y),
        grid_index: c.and_then(|c| c.meta.grid_index),
        options: options.get(k).cloned().unwrap_or_default(),
    };
    let failed = |curve: usize, e: &afmfit::formats::FormatError| -> Vec<Row> {
        opts.fits
            .iter()
            .enumerate()
            .map(|(k, f)| Row {
                source: source.clone(),
                curve,
                fit: afmfit::fit::FitResult::failed(f.model, Status::ReadError, e.to_string()),
                provenance: provenance(None, k),
            })
            .collect()
    };
    // Curves are fitted as they are decoded (in parallel for force maps);
    // the rows stay in curve order. A damaged curve costs only itself.
    let rows = read_path_each(path, read, |c| {
        let c = c?;
        let fits = afmfit::pipeline::run_curve_keep(&c, opts);
        if let Some(dir) = plots {
            for p in crate::cmd::plots::curve_pngs(dir, &source, &c, &fits) {
                tracing::warn!("plot: {p}");
            }
        }
        Ok(fits
            .results
            .into_iter()
            .enumerate()
            .map(|(k, mut fit)| {
                // Library messages name settings; say the flag here.
                fit.reason = advise(&fit.reason);
                Row {
                    source: source.clone(),
                    curve: c.index,
                    fit,
                    provenance: provenance(Some(&c), k),
                }
            })
            .collect::<Vec<Row>>())
    });
    match rows {
        Ok(rows) => rows
            .into_iter()
            .enumerate()
            .flat_map(|(index, r)| r.unwrap_or_else(|e| failed(index, &e)))
            .collect(),
        Err(e) => failed(0, &e),
    }
}

/// Runs `afmfit fit`.
pub fn run(mut a: FitArgs) -> Result<()> {
    a.files = find_files(&a.files)?;
    let opts = pipeline_options(&a.pipeline, &[ModelKind::Kvm])?;
    if let Some(dir) = &a.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let options: Vec<String> = opts
        .fits
        .iter()
        .map(|f| {
            serde_json::json!({
                "preprocess": &opts.preprocess,
                "fit": f,
                "spring_constant_override": a.read.spring_constant,
                "sensitivity_override": a.read.sensitivity,
            })
            .to_string()
        })
        .collect();
    let read = a.read.options();
    if let Some(j) = a.jobs {
        rayon::ThreadPoolBuilder::new()
            .num_threads(j.max(1))
            .build_global()
            .context("setting up worker threads")?;
    }
    let bar = if a.quiet || a.files.len() < 2 {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(a.files.len() as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} files, {per_sec}, eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        )
    };
    let rows: Vec<Vec<Row>> = a
        .files
        .par_iter()
        .map(|p| {
            let r = fit_file(p, &read, &opts, &options, a.plots.as_deref());
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    if let Some(dir) = &a.plots {
        let flat: Vec<Row> = rows.iter().flatten().cloned().collect();
        let (maps, problems) = crate::cmd::plots::map_pngs(dir, &flat);
        for p in problems {
            tracing::warn!("plot: {p}");
        }
        if !a.quiet {
            eprintln!(
                "afmfit: pictures in {} ({} heat map(s))",
                dir.display(),
                maps.len()
            );
        }
    }
    let all: Vec<&Row> = rows.iter().flatten().collect();
    let outcome = Outcome::of(&all);
    let defaulted: std::collections::HashSet<(&str, usize)> = all
        .iter()
        .filter(|r| r.fit.flags.contains(&Flag::TipRadiusDefault))
        .map(|r| (r.source.as_str(), r.curve))
        .collect();
    if !defaulted.is_empty() {
        eprintln!(
            "afmfit: warning: {} curve(s) have no tip radius in the file and none was given: fitted with the default 2.5 µm (flag tip_radius_default); give it with --radius",
            defaulted.len()
        );
    }
    for row in all.iter().filter(|r| !r.fit.is_ok()) {
        tracing::warn!(source = %row.source, curve = row.curve, model = %row.fit.model, status = %row.fit.status, "{}", row.fit.reason);
    }
    if a.out.is_none() && std::io::stdout().is_terminal() {
        // A person at a terminal gets a readable summary; pipes get CSV.
        let flat: Vec<Row> = all.iter().map(|r| (*r).clone()).collect();
        let mut out = std::io::stdout().lock();
        afmfit::output::write_summary(&flat, &mut out)?;
    } else {
        let (out, format): (Box<dyn Write>, TableFormat) = match &a.out {
            Some(path) => {
                let format = TableFormat::from_path(path).with_context(|| {
                    format!("--out {}: use a .csv, .tsv or .jsonl file", path.display())
                })?;
                let f = std::fs::File::create(path)
                    .with_context(|| format!("creating {}", path.display()))?;
                (Box::new(std::io::BufWriter::new(f)), format)
            }
            None => (
                Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
                TableFormat::Csv,
            ),
        };
        let mut w = TableWriter::new(out, format);
        w.write_many(&all)?;
        w.flush()?;
        if a.out.is_some() && !a.quiet {
            eprintln!("afmfit: {} fits ok, {} failed", outcome.ok, outcome.failed);
        }
    }
    outcome.check()
}

/// What a run fitted, for its exit code.
struct Outcome {
    ok: usize,
    failed: usize,
    /// Distinct (file, curve) pairs that could not be read.
    unreadable: usize,
}

impl Outcome {
    fn of(rows: &[&Row]) -> Outcome {
        let ok = rows.iter().filter(|r| r.fit.is_ok()).count();
        let mut unreadable: Vec<(&str, usize)> = rows
            .iter()
            .filter(|r| r.fit.status == Status::ReadError)
            .map(|r| (r.source.as_str(), r.curve))
            .collect();
        unreadable.dedup();
        Outcome {
            ok,
            failed: rows.len() - ok,
            unreadable: unreadable.len(),
        }
    }

    /// An error when any input could not be read or nothing was fitted.
    fn check(&self) -> Result<()> {
        if self.unreadable > 0 {
            bail!(
                "{} curve(s) or file(s) could not be read (see the read_error rows and the messages above)",
                self.unreadable
            );
        }
        if self.ok == 0 {
            bail!("no curve was fitted ({} fit(s) failed)", self.failed);
        }
        Ok(())
    }
}
