//! `afmfit info`: what files hold (curves, segments, points, metadata).
//! Exits non-zero when any path, or any curve in it, cannot be read.

use super::args::ReadArgs;
use afmfit::formats::{find_files, read_path_each};
use anyhow::{bail, Result};
use std::io::Write;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// Files or directories (searched recursively).
    #[arg(required = true)]
    paths: Vec<PathBuf>,
    #[command(flatten)]
    read: ReadArgs,
}

/// `approach 1200`; a named segment as `modulation 2000 (pause, 300 Hz,
/// 15 nm)`.
fn segment_summary(s: &afmfit::curve::Segment) -> String {
    let Some(name) = &s.name else {
        return format!("{} {}", s.kind, s.len());
    };
    let mut about = vec![s.kind.to_string()];
    if let Some(m) = s.modulation {
        about.push(afmfit::settings::human(m.frequency, "Hz"));
        if let Some(a) = m.amplitude {
            about.push(afmfit::settings::human(a, "m"));
        }
    }
    format!("{name} {} ({})", s.len(), about.join(", "))
}

/// Runs `afmfit info`.
pub fn run(a: InfoArgs) -> Result<()> {
    let read = a.read.options();
    let mut out = std::io::stdout().lock();
    let mut unreadable = 0usize;
    for path in find_files(&a.paths)? {
        let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        // Every curve is decoded; the first three are kept to show, and
        // the errors of any that cannot be read.
        match read_path_each(&path, &read, |c| match c {
            Ok(c) => Ok((c.index < 3).then_some(c)),
            Err(e) => Err(e),
        }) {
            Err(e) => {
                unreadable += 1;
                // The error names the file already.
                writeln!(out, "cannot read {e}")?;
            }
            Ok(curves) => {
                let total = curves.len();
                let mut shown = Vec::new();
                let mut errors = Vec::new();
                for (index, c) in curves.into_iter().enumerate() {
                    match c {
                        Ok(Some(c)) => shown.push(c),
                        Ok(None) => {}
                        Err(e) => errors.push((index, e)),
                    }
                }
                unreadable += errors.len();
                let curves = shown;
                writeln!(
                    out,
                    "{} ({} bytes): {} curve(s)",
                    path.display(),
                    size,
                    total
                )?;
                for c in curves.iter().take(3) {
                    let segs: Vec<String> = c.segments.iter().map(segment_summary).collect();
                    writeln!(out, "  curve {}: segments [{}]", c.index, segs.join(", "))?;
                    let m = &c.meta;
                    let show = |v: Option<f64>, unit: &str, scale: f64| {
                        v.map(|x| format!("{} {unit}", afmfit::settings::sig4(x * scale)))
                            .unwrap_or_else(|| "–".into())
                    };
                    writeln!(
                        out,
                        "    format {}, spring constant {}, sensitivity {}, speed approach {}, retract {}, sampling rate {}, tip radius {}",
                        m.format.as_deref().unwrap_or("–"),
                        show(m.spring_constant, "N/m", 1.0),
                        show(m.sensitivity, "nm/V", 1e9),
                        show(m.speed_approach, "µm/s", 1e6),
                        show(m.speed_retract, "µm/s", 1e6),
                        show(m.sampling_rate, "Hz", 1.0),
                        show(m.tip_radius, "µm", 1e6),
                    )?;
                    if let Some(e) = m.modulus_reported {
                        writeln!(
                            out,
                            "    modulus reported by the instrument {}",
                            afmfit::settings::human(e, "Pa")
                        )?;
                    }
                    if m.position_x.is_some() || m.grid_index.is_some() {
                        writeln!(
                            out,
                            "    position x {} y {}, grid index {}",
                            show(m.position_x, "µm", 1e6),
                            show(m.position_y, "µm", 1e6),
                            m.grid_index
                                .map_or_else(|| "–".into(), |(x, y)| format!("({x}, {y})"))
                        )?;
                    }
                    if m.instrument.is_some() || m.software.is_some() || m.date.is_some() {
                        writeln!(
                            out,
                            "    instrument {:?}, software {:?}, date {:?}",
                            m.instrument.as_deref().unwrap_or("–"),
                            m.software.as_deref().unwrap_or("–"),
                            m.date.as_deref().unwrap_or("–")
                        )?;
                    }
                }
                if total > 3 {
                    writeln!(out, "  … {} more curve(s)", total - 3)?;
                }
                for (index, e) in &errors {
                    writeln!(out, "  curve {index}: cannot read: {e}")?;
                }
            }
        }
    }
    drop(out);
    if unreadable > 0 {
        bail!("{unreadable} file(s) or curve(s) could not be read");
    }
    Ok(())
}
