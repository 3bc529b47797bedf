//! `afmfit export`: every curve a reader opens, written as the plain CSV
//! that `afmfit fit` reads (`formats::csv_export`), one file per curve,
//! named after the source file and the curve index. Exits non-zero when
//! any path, or any curve in it, cannot be read or written.

use super::args::ReadArgs;
use afmfit::formats::{csv_export, find_files, read_path_each};
use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The formats `afmfit export` writes.
#[derive(Clone, Copy, Debug, Default, clap::ValueEnum)]
enum ExportFormat {
    /// The plain CSV of `afmfit fit`: SI columns, `segment` and
    /// `segment_index`, metadata in `# key: value` lines.
    #[default]
    Csv,
}

#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// Files or directories (searched recursively).
    #[arg(required = true)]
    paths: Vec<PathBuf>,
    /// Directory the files go to (made if missing); existing files of the
    /// same names are replaced.
    #[arg(long, short)]
    out: PathBuf,
    /// What to write.
    #[arg(long, value_enum, default_value_t)]
    format: ExportFormat,
    #[command(flatten)]
    read: ReadArgs,
}

/// Runs `afmfit export`.
pub fn run(a: ExportArgs) -> Result<()> {
    let ExportFormat::Csv = a.format;
    let read = a.read.options();
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot make the output directory {}", a.out.display()))?;
    let mut out = std::io::stdout().lock();
    let mut failed = 0usize;
    // Output names come from file names: two inputs of one name would
    // overwrite each other's curves.
    let mut names: HashMap<String, PathBuf> = HashMap::new();
    for path in find_files(&a.paths)? {
        let source = path.display().to_string();
        let base = csv_export::file_name(&source, 0, 1);
        if let Some(first) = names.insert(base, path.clone()) {
            bail!(
                "{} and {} have the same file name, so their curves would get the same names; export them to different --out directories",
                first.display(),
                path.display()
            );
        }
        // Each curve is written as it is decoded (in parallel), under a
        // temporary name; renamed once the count (the index width) is known.
        let written = read_path_each(&path, &read, |c| -> Result<(usize, PathBuf), String> {
            let c = c.map_err(|e| format!("cannot read: {e}"))?;
            let part = a.out.join(format!(
                "{}.part",
                csv_export::file_name(&source, c.index, 1)
            ));
            write_file(&part, &c).map_err(|e| format!("cannot write {}: {e}", part.display()))?;
            Ok((c.index, part))
        });
        let written = match written {
            Ok(w) => w,
            Err(e) => {
                failed += 1;
                // The error names the file already.
                writeln!(out, "cannot read {e}")?;
                continue;
            }
        };
        let count = written.len();
        // Named by each curve's own index (a reader may skip an empty one).
        let last = written
            .iter()
            .filter_map(|w| w.as_ref().ok().map(|(i, _)| *i))
            .max()
            .unwrap_or(0);
        let mut first_last: Vec<PathBuf> = Vec::new();
        for (position, w) in written.into_iter().enumerate() {
            match w {
                Ok((index, part)) => {
                    let name = csv_export::file_name(&source, index, last + 1);
                    let target = a.out.join(name);
                    std::fs::rename(&part, &target).with_context(|| {
                        format!("cannot rename {} to {}", part.display(), target.display())
                    })?;
                    if first_last.len() < 2 {
                        first_last.push(target);
                    } else {
                        first_last[1] = target;
                    }
                }
                Err(e) => {
                    failed += 1;
                    writeln!(out, "{} curve {position}: {e}", path.display())?;
                }
            }
        }
        let shown: Vec<String> = first_last.iter().map(|p| p.display().to_string()).collect();
        writeln!(
            out,
            "{}: {count} curve(s) -> {}",
            path.display(),
            if shown.is_empty() {
                "nothing written".to_string()
            } else {
                shown.join(" … ")
            }
        )?;
    }
    drop(out);
    if failed > 0 {
        bail!("{failed} file(s) or curve(s) could not be exported");
    }
    Ok(())
}

/// Writes one curve to `path`, buffered.
fn write_file(path: &Path, curve: &afmfit::curve::Curve) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    csv_export::write_curve(&mut w, curve)?;
    w.flush()
}
