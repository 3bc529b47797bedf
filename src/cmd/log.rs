//! `afmfit log LOG.mcap`: what a log holds; its fit results as a table;
//! or the log's raw segments re-fitted with other options, through the
//! same assembler and pipeline as the daemon.

use afmfit::daemon::assemble::{Assembled, Assembler};
use afmfit::mcap_log::{read_messages, summarize};
use afmfit::output::{Provenance, Row, TableFormat, TableWriter};
use afmfit::pipeline::run_curve;
use afmfit::wire::{EventMsg, FitMsg, SegmentMsg, Stage, WireEncoding};
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Settings of `afmfit log`.
#[derive(clap::Args, Debug)]
pub struct LogArgs {
    /// MCAP files written by `afmfit serve` (finished or not).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Write the logged fit results (final stage) to a table (.csv, .tsv, .jsonl).
    #[arg(long, conflicts_with = "refit")]
    pub export: Option<PathBuf>,
    /// Re-fit the logged raw segments with the pipeline flags given here and
    /// write the results to this table.
    #[arg(long)]
    pub refit: Option<PathBuf>,
    /// Also export approach-stage results (column `stage` is not in the
    /// table; use .jsonl and the `stage` of the messages to tell them apart).
    #[arg(long)]
    pub all_stages: bool,
    #[command(flatten)]
    pub pipeline: crate::cmd::args::PipelineArgs,
}

fn span(first: Option<u64>, last: Option<u64>) -> String {
    match (first, last) {
        (Some(a), Some(b)) => format!(
            "{} + {:.3} s",
            afmfit::mcap_log::utc_from_ns(a),
            b.saturating_sub(a) as f64 * 1e-9
        ),
        _ => "–".into(),
    }
}

fn table(path: &Path) -> Result<TableWriter<Box<dyn Write>>> {
    let format = TableFormat::from_path(path)
        .with_context(|| format!("{}: use a .csv, .tsv or .jsonl file", path.display()))?;
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    Ok(TableWriter::new(
        Box::new(std::io::BufWriter::new(f)),
        format,
    ))
}

/// Runs `afmfit log`.
pub fn run(a: LogArgs) -> Result<()> {
    let mut out = std::io::stdout().lock();
    let mut export = a.export.as_deref().map(table).transpose()?;
    let mut refit = a.refit.as_deref().map(table).transpose()?;
    let opts = crate::cmd::args::pipeline_options(
        &a.pipeline,
        &[
            afmfit::models::ModelKind::Kvm,
            afmfit::models::ModelKind::HertzPara,
        ],
    )?;
    let mut rows = 0usize;
    for path in &a.files {
        let s = summarize(path).with_context(|| format!("reading {}", path.display()))?;
        writeln!(
            out,
            "{}: {} messages, {}{}",
            path.display(),
            s.message_count,
            if s.finished {
                "finished".to_string()
            } else {
                match afmfit::mcap_log::recover::recovered_copy_of(path) {
                    Some(copy) => format!(
                        "NOT finished: the original of a log already recovered into {} (kept as written)",
                        copy.display()
                    ),
                    None if path.to_string_lossy().contains(".mcap.unfinished") => {
                        "NOT finished: an original kept after recovery (its recovered copy is not beside it)".to_string()
                    }
                    None => "NOT finished (recover it by starting afmfit serve on its directory)"
                        .to_string(),
                }
            },
            s.stopped_early
                .as_ref()
                .map_or(String::new(), |r| format!("; reading stopped early: {r}"))
        )?;
        for c in &s.channels {
            writeln!(
                out,
                "  {:<40} {:>7} msgs  {:<5} {:<20} {}",
                c.topic,
                c.count,
                c.message_encoding,
                c.schema_name.as_deref().unwrap_or("(schemaless)"),
                span(c.first_log_time_ns, c.last_log_time_ns),
            )?;
        }
        for (name, entries) in &s.metadata {
            let keys: Vec<&str> = entries.keys().map(String::as_str).collect();
            writeln!(out, "  metadata {name}: {}", keys.join(", "))?;
        }
        let (messages, _, _) = read_messages(path)?;
        let mut codes: BTreeMap<String, usize> = BTreeMap::new();
        let mut warnings = Vec::new();
        let mut assembler = Assembler::default();
        for m in &messages {
            if m.topic.ends_with("/events") {
                if let Ok(e) = serde_json::from_slice::<EventMsg>(&m.data) {
                    *codes.entry(e.code.clone()).or_default() += 1;
                    if e.level != afmfit::wire::EventLevel::Info && warnings.len() < 10 {
                        warnings.push(format!("{}: {}", e.code, e.message));
                    }
                }
            } else if m.topic.contains("/fits/") {
                if let (Some(w), Ok(f)) =
                    (export.as_mut(), serde_json::from_slice::<FitMsg>(&m.data))
                {
                    if a.all_stages || f.stage == Stage::Final {
                        w.write_flat(
                            f.source.as_deref().unwrap_or_default(),
                            f.curve_index as usize,
                            &f.result,
                            &Provenance::default(),
                        )?;
                        rows += 1;
                    }
                }
            } else if m.topic.ends_with("/segments") {
                let Some(w) = refit.as_mut() else { continue };
                let Some(enc) = WireEncoding::from_mcap(&m.message_encoding) else {
                    continue;
                };
                let Ok(seg) = SegmentMsg::decode(&m.data, enc) else {
                    continue;
                };
                if let (Assembled::Complete(curve), _) = assembler.accept(&seg) {
                    let position = Provenance {
                        position_x_m: curve.meta.position_x,
                        position_y_m: curve.meta.position_y,
                        grid_index: curve.meta.grid_index,
                        options: serde_json::to_string(&opts).unwrap_or_default(),
                    };
                    for fit in run_curve(&curve, &opts) {
                        w.write(&Row {
                            source: curve.source.clone(),
                            curve: curve.index,
                            fit,
                            provenance: position.clone(),
                        })?;
                        rows += 1;
                    }
                }
            }
        }
        if !codes.is_empty() {
            let list: Vec<String> = codes.iter().map(|(k, v)| format!("{k} {v}")).collect();
            writeln!(out, "  events: {}", list.join(", "))?;
        }
        for w in &warnings {
            writeln!(out, "    {w}")?;
        }
    }
    for (w, p) in [(export.as_mut(), &a.export), (refit.as_mut(), &a.refit)] {
        if let (Some(w), Some(p)) = (w, p) {
            w.flush()?;
            writeln!(out, "afmfit log: {rows} rows written to {}", p.display())?;
        }
    }
    Ok(())
}
