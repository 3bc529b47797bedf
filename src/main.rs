//! `afmfit`: command-line front end. Parses arguments into pipeline
//! options and dispatches to one function per mode.

mod cmd;
mod units;

use afmfit::fit::{EtaMode, FitOptions, FixedParams, KvmConstraints, Solver};
use afmfit::formats::{read_path_each, ReadOptions};
use afmfit::models::{BottomEffect, ModelKind};
use afmfit::output::{Provenance, Row, TableFormat, TableWriter};
use afmfit::pipeline::PipelineOptions;
use afmfit::preprocess::{ContactPointMethod, FitRange, PreprocessOptions, SplitMode};
use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use rayon::prelude::*;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use units::Dim;

/// Fits elastic and viscoelastic (KVM) models to AFM force-indentation curves.
#[derive(Parser, Debug)]
#[command(version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Fit curves from files and write a result table.
    Fit(Box<FitArgs>),
    /// Show what files hold: curves, segments, points, metadata.
    Info(InfoArgs),
    /// Write seeded synthetic KVM curves (known parameters) as CSV files.
    Synth(SynthArgs),
    /// Run the streaming fitter: segments in over zenoh, fits out, MCAP log.
    Serve(Box<cmd::serve::ServeArgs>),
    /// Start the fitter, replay the shipped example curves through it over
    /// zenoh, print each fit as it arrives, leave an MCAP log.
    Demo(cmd::demo::DemoArgs),
    /// Summarise an MCAP log; export its fits; re-fit its raw segments.
    Log(Box<cmd::log::LogArgs>),
    /// Web page of a running fitter (live curves, fits, maps), of a
    /// recorded MCAP log, or of instrument files fitted on the spot.
    View(Box<cmd::view::ViewArgs>),
    /// Print the analysis profile (TOML) the given options make, for
    /// `--profile FILE` (e.g. `afmfit profile -m kvm --radius 5um > lab.toml`).
    Profile(Box<PipelineArgs>),
}

#[derive(clap::Args, Debug)]
struct InfoArgs {
    /// Files or directories (searched recursively).
    #[arg(required = true)]
    paths: Vec<PathBuf>,
    /// Spring constant (N/m); overrides the file.
    #[arg(long, value_parser = units::parser(Dim::Stiffness))]
    spring_constant: Option<f64>,
    /// Deflection sensitivity (m/V); overrides the file.
    #[arg(long, value_parser = units::parser(Dim::Sensitivity))]
    sensitivity: Option<f64>,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum EtaArg {
    Fit,
    Jump,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum SolverArg {
    Separable,
    NelderMead,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum BottomArg {
    GarciaGarcia2018,
    Dimitriadis2002,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ConstraintsArg {
    Physical,
    Nanite,
}

/// Numbers take SI units unless they carry a unit: `2.5um`, `10um/s`,
/// `0.05N/m`, `50nm/V`, `3kPa`.
#[derive(clap::Args, Debug)]
struct FitArgs {
    /// Input files or directories (searched recursively): CSV/TSV curves,
    /// JPK files.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Output table (.csv, .tsv or .jsonl); default: CSV on standard output.
    #[arg(long, short = 'o')]
    out: Option<PathBuf>,
    /// Spring constant (N/m); overrides the file.
    #[arg(long, value_parser = units::parser(Dim::Stiffness))]
    spring_constant: Option<f64>,
    /// Deflection sensitivity (m/V); overrides the file.
    #[arg(long, value_parser = units::parser(Dim::Sensitivity))]
    sensitivity: Option<f64>,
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

/// Preprocessing and fit options, shared by `fit`, `serve` and `log --refit`.
#[derive(clap::Args, Debug)]
pub struct PipelineArgs {
    /// Analysis profile: a TOML file with every preprocessing and fit
    /// setting (`[preprocess]`, `[[fits]]`), as `afmfit profile` writes it.
    /// Not combined with the other analysis flags.
    #[arg(long, value_name = "FILE.toml")]
    profile: Option<PathBuf>,
    /// Model to fit; repeat for several (hertz_para, sneddon_spher_approx,
    /// sneddon_spher, hertz_cone, hertz_pyr3s, ding, kvm) [default: kvm;
    /// serve: kvm and hertz_para].
    #[arg(long = "model", short = 'm')]
    models: Vec<ModelKind>,
    /// Tip radius (m) [default: file, else 2.5um].
    #[arg(long, value_parser = units::parser(Dim::Length))]
    radius: Option<f64>,
    /// Approach velocity (m/s) [default: file, else estimated from tip position over time].
    #[arg(long, value_parser = units::parser(Dim::Velocity))]
    velocity: Option<f64>,
    /// Poisson's ratio of the sample.
    #[arg(long, default_value_t = 0.5)]
    poisson: f64,
    /// Contact-point weighting width (m), nanite's weight_cp; 0 = off.
    #[arg(long, default_value = "0", value_parser = units::parser(Dim::Length))]
    weight_cp: f64,
    /// Fix a parameter: NAME=VALUE with NAME among E, E0, E1, eta, lambda,
    /// contact_point, baseline, tilt (repeatable).
    #[arg(long = "fix", value_name = "NAME=VALUE")]
    fixes: Vec<String>,
    /// Do not fit a baseline slope (tilt), only its offset.
    #[arg(long)]
    no_tilt: bool,
    /// KVM: η from the force jump at the turning point, or from the approach fit.
    #[arg(long, value_enum, default_value_t = EtaArg::Jump)]
    eta: EtaArg,
    /// KVM: indentation time t_ind (s) instead of δ_max/v.
    #[arg(long, value_parser = units::parser(Dim::Time))]
    t_ind: Option<f64>,
    /// KVM: λ bounds as multiples of t_ind, LO,HI.
    #[arg(long, default_value = "0.2,10")]
    lambda_bounds: String,
    /// KVM constraint set (nanite: E0 may be negative, as nanite-community allows).
    #[arg(long, value_enum, default_value_t = ConstraintsArg::Physical)]
    kvm_constraints: ConstraintsArg,
    /// Solver: separable (fast) or nelder-mead (reference, slow).
    #[arg(long, value_enum, default_value_t = SolverArg::Separable)]
    solver: SolverArg,
    /// Contact-point estimator that seeds the fit (nanite keys).
    #[arg(long, default_value = "deviation_from_baseline")]
    contact_point_method: ContactPointMethod,
    /// Move the approach/retract split to the turning point (nanite's
    /// correct_split_approach_retract).
    #[arg(long)]
    split_turning_point: bool,
    /// Also subtract a baseline tilt in preprocessing.
    #[arg(long)]
    correct_tilt: bool,
    /// Do not subtract the baseline offset in preprocessing.
    #[arg(long)]
    no_offset_correction: bool,
    /// Fit range in absolute tip position, MIN,MAX (m).
    #[arg(long, conflicts_with = "range_cp")]
    range_abs: Option<String>,
    /// Fit range relative to the contact point, MIN,MAX (m), e.g. -2um,1um.
    #[arg(long)]
    range_cp: Option<String>,
    /// Round cell radius (m): effective radius 1/R = 1/R_cell + 1/R_tip.
    #[arg(long, value_parser = units::parser(Dim::Length))]
    cell_radius: Option<f64>,
    /// With --cell-radius: also scale indentation by the deformation factor K.
    #[arg(long)]
    deformation: bool,
    /// Bottom-effect correction for thin samples (needs --thickness).
    #[arg(long, value_enum, requires = "thickness")]
    bottom_effect: Option<BottomArg>,
    /// Sample thickness (m) for the bottom-effect correction.
    #[arg(long, value_parser = units::parser(Dim::Length))]
    thickness: Option<f64>,
    /// Cone half angle in degrees (hertz_cone).
    #[arg(long)]
    cone_half_angle_deg: Option<f64>,
    /// Pyramid face angle in degrees (hertz_pyr3s).
    #[arg(long)]
    pyramid_face_angle_deg: Option<f64>,
}

#[derive(clap::Args, Debug)]
struct SynthArgs {
    /// Output directory.
    #[arg(long, default_value = "synth")]
    dir: PathBuf,
    /// Number of curves.
    #[arg(long, short = 'n', default_value_t = 10)]
    count: u64,
    /// First seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// mimalloc instead of the system allocator: readers and results allocate
/// per curve, and glibc malloc was ~8 % of a force-map batch run (perf).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    afmfit::logging::init();
    use clap::{Args, CommandFactory, FromArgMatches};
    let matches = Cli::command().get_matches();
    // Pipeline flags given to `serve` replace the config file's pipeline.
    // Which pipeline flags were typed (not defaults): a profile file and
    // flags do not mix, and for `serve` either replaces the config file's.
    let typed = |with_profile: bool| {
        matches.subcommand().is_some_and(|(_, m)| {
            PipelineArgs::augment_args(clap::Command::new("x"))
                .get_arguments()
                .filter(|a| with_profile || a.get_id() != "profile")
                .any(|a| {
                    m.try_get_raw(a.get_id().as_str()).is_ok()
                        && m.value_source(a.get_id().as_str())
                            == Some(clap::parser::ValueSource::CommandLine)
                })
        })
    };
    let _ = PIPELINE_FLAGS_TYPED.set(typed(false));
    let pipeline_given = typed(true);
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    match run(cli, pipeline_given) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            if e.downcast_ref::<std::io::Error>().map(|io| io.kind())
                == Some(std::io::ErrorKind::BrokenPipe)
            {
                return std::process::ExitCode::SUCCESS;
            }
            eprintln!("afmfit: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Whether any pipeline flag other than `--profile` was typed.
static PIPELINE_FLAGS_TYPED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();

fn run(cli: Cli, pipeline_given: bool) -> Result<()> {
    match cli.command {
        Command::Profile(args) => {
            let opts = pipeline_options(&args, &[ModelKind::Kvm])?;
            print!(
                "{}",
                toml::to_string(&opts).context("writing the profile as TOML")?
            );
            Ok(())
        }
        Command::Serve(args) => cmd::serve::run(*args, pipeline_given),
        Command::Demo(args) => cmd::demo::run(args),
        Command::Log(args) => cmd::log::run(*args),
        Command::View(args) => cmd::view::run(*args),
        Command::Fit(args) => fit_files(*args),
        Command::Info(args) => info(args),
        Command::Synth(args) => write_synth(args),
    }
}

fn pair(s: &str, dim: Dim, what: &str) -> Result<(f64, f64)> {
    let (a, b) = s
        .split_once(',')
        .with_context(|| format!("{what}: expected MIN,MAX, got {s:?}"))?;
    let a = units::parse(a, dim)
        .map_err(anyhow::Error::msg)
        .with_context(|| what.to_string())?;
    let b = units::parse(b, dim)
        .map_err(anyhow::Error::msg)
        .with_context(|| what.to_string())?;
    Ok((a.min(b), a.max(b)))
}

pub(crate) fn pipeline_options(
    a: &PipelineArgs,
    default_models: &[ModelKind],
) -> Result<PipelineOptions> {
    if let Some(path) = &a.profile {
        if PIPELINE_FLAGS_TYPED.get().copied().unwrap_or(false) {
            bail!(
                "--profile {} and analysis flags (models, radius, …) do not mix: put the settings in the profile",
                path.display()
            );
        }
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading profile {}", path.display()))?;
        let opts: PipelineOptions =
            toml::from_str(&text).with_context(|| format!("profile {}", path.display()))?;
        if opts.fits.is_empty() {
            bail!("profile {}: no [[fits]] entry", path.display());
        }
        return Ok(opts);
    }
    let mut fixed = FixedParams::default();
    for f in &a.fixes {
        let (name, value) = f
            .split_once('=')
            .with_context(|| format!("--fix {f:?}: expected NAME=VALUE"))?;
        let dim = match name.trim() {
            n if n.starts_with('E') => Dim::Modulus,
            n if n.starts_with("eta") => Dim::Viscosity,
            n if n.starts_with("lambda") => Dim::Time,
            n if n.starts_with("contact_point") => Dim::Length,
            n if n.starts_with("baseline") => Dim::Force,
            n if n.starts_with("tilt") => Dim::Stiffness,
            other => bail!("--fix: unknown parameter {other:?}; known: E, E0, E1, eta, lambda, contact_point, baseline, tilt"),
        };
        let v = units::parse(value, dim)
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("--fix {f:?}"))?;
        fixed.set(name, v);
    }
    let (lo, hi) = pair(&a.lambda_bounds, Dim::Number, "--lambda-bounds")?;
    if !(lo > 0.0 && hi > lo) {
        bail!("--lambda-bounds: need 0 < LO < HI, got {lo},{hi}");
    }
    let range = match (&a.range_abs, &a.range_cp) {
        (Some(s), _) => {
            let (min, max) = pair(s, Dim::Length, "--range-abs")?;
            FitRange::Absolute { min, max }
        }
        (None, Some(s)) => {
            let (min, max) = pair(s, Dim::Length, "--range-cp")?;
            FitRange::RelativeToContact { min, max }
        }
        (None, None) => FitRange::Full,
    };
    let bottom = match (a.bottom_effect, a.thickness) {
        (Some(BottomArg::GarciaGarcia2018), Some(thickness)) => {
            Some(BottomEffect::GarciaGarcia2018 { thickness })
        }
        (Some(BottomArg::Dimitriadis2002), Some(thickness)) => {
            Some(BottomEffect::Dimitriadis2002 { thickness })
        }
        _ => None,
    };
    let mut pre = PreprocessOptions {
        split: if a.split_turning_point {
            SplitMode::TurningPoint
        } else {
            SplitMode::Source
        },
        correct_offset: !a.no_offset_correction,
        correct_tilt: a.correct_tilt,
        contact_point_method: a.contact_point_method,
        tip_radius: a.radius,
        poisson: a.poisson,
        velocity: a.velocity,
        range,
        ..PreprocessOptions::default()
    };
    pre.geometry.cell_radius = a.cell_radius;
    pre.geometry.deformation = a.deformation;
    pre.geometry.bottom_effect = bottom;
    pre.geometry.cone_half_angle = a.cone_half_angle_deg.map(f64::to_radians);
    pre.geometry.pyramid_face_angle = a.pyramid_face_angle_deg.map(f64::to_radians);
    let mut models = if a.models.is_empty() {
        default_models.to_vec()
    } else {
        a.models.clone()
    };
    models.dedup();
    let fits = models
        .into_iter()
        .map(|model| FitOptions {
            model,
            weight_cp: a.weight_cp,
            fit_tilt: !a.no_tilt,
            fixed,
            eta_mode: match a.eta {
                EtaArg::Fit => EtaMode::Fit,
                EtaArg::Jump => EtaMode::Jump,
            },
            t_ind: a.t_ind,
            lambda_bounds: (lo, hi),
            solver: match a.solver {
                SolverArg::Separable => Solver::Separable,
                SolverArg::NelderMead => Solver::NelderMead,
            },
            kvm_constraints: match a.kvm_constraints {
                ConstraintsArg::Physical => KvmConstraints::Physical,
                ConstraintsArg::Nanite => KvmConstraints::Nanite,
            },
        })
        .collect();
    Ok(PipelineOptions {
        preprocess: pre,
        fits,
    })
}

/// One file's outcome: rows, or the error that stopped its reading.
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
    // Curves are fitted as they are decoded (in parallel for force maps);
    // the rows stay in curve order.
    let rows = read_path_each(path, read, |c| {
        let fits = afmfit::pipeline::run_curve_keep(&c, opts);
        if let Some(dir) = plots {
            for p in cmd::plots::curve_pngs(dir, &source, &c, &fits) {
                tracing::warn!("plot: {p}");
            }
        }
        fits.results
            .into_iter()
            .enumerate()
            .map(|(k, fit)| Row {
                source: source.clone(),
                curve: c.index,
                fit,
                provenance: provenance(Some(&c), k),
            })
            .collect::<Vec<Row>>()
    });
    match rows {
        Ok(rows) => rows.into_iter().flatten().collect(),
        Err(e) => opts
            .fits
            .iter()
            .enumerate()
            .map(|(k, f)| Row {
                source: source.clone(),
                curve: 0,
                fit: afmfit::fit::FitResult::failed(f.model.key(), "read_error", e.to_string()),
                provenance: provenance(None, k),
            })
            .collect(),
    }
}

/// Files under `paths`: files as given, directories searched recursively
/// for the suffixes a reader knows, in sorted order.
fn expand(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    fn walk(dir: &std::path::Path, out: &mut Vec<PathBuf>) -> Result<()> {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("reading directory {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out)?;
            } else if afmfit::formats::is_known_suffix(&p) {
                out.push(p);
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            walk(p, &mut out)?;
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

fn info(a: InfoArgs) -> Result<()> {
    let read = ReadOptions {
        spring_constant: a.spring_constant,
        sensitivity: a.sensitivity,
    };
    let mut out = std::io::stdout().lock();
    for path in expand(&a.paths)? {
        let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        // Every curve is decoded; the first three are kept to show.
        match read_path_each(&path, &read, |c| (c.index < 3).then_some(c)) {
            Err(e) => writeln!(out, "{}: cannot read: {e}", path.display())?,
            Ok(curves) => {
                let total = curves.len();
                let curves: Vec<afmfit::curve::Curve> = curves.into_iter().flatten().collect();
                writeln!(
                    out,
                    "{} ({} bytes): {} curve(s)",
                    path.display(),
                    size,
                    total
                )?;
                for c in curves.iter().take(3) {
                    let segs: Vec<String> = c
                        .segments
                        .iter()
                        .map(|s| format!("{} {}", s.kind, s.len()))
                        .collect();
                    writeln!(out, "  curve {}: segments [{}]", c.index, segs.join(", "))?;
                    let m = &c.meta;
                    let show = |v: Option<f64>, unit: &str, scale: f64| {
                        v.map(|x| format!("{} {unit}", x * scale))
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
            }
        }
    }
    Ok(())
}

fn fit_files(mut a: FitArgs) -> Result<()> {
    a.files = expand(&a.files)?;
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
                "spring_constant_override": a.spring_constant,
                "sensitivity_override": a.sensitivity,
            })
            .to_string()
        })
        .collect();
    let read = ReadOptions {
        spring_constant: a.spring_constant,
        sensitivity: a.sensitivity,
    };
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
        let (maps, problems) = cmd::plots::map_pngs(dir, &flat);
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
    if a.out.is_none() && std::io::stdout().is_terminal() {
        // A person at a terminal gets a readable summary; pipes get CSV.
        let flat: Vec<Row> = rows.into_iter().flatten().collect();
        let mut out = std::io::stdout().lock();
        afmfit::output::write_summary(&flat, &mut out)?;
        return Ok(());
    }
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
    let (mut ok, mut failed) = (0usize, 0usize);
    let all: Vec<&Row> = rows.iter().flatten().collect();
    for row in &all {
        if row.fit.is_ok() {
            ok += 1;
        } else {
            failed += 1;
            tracing::warn!(source = %row.source, curve = row.curve, model = %row.fit.model, status = %row.fit.status, "{}", row.fit.reason);
        }
    }
    w.write_many(&all)?;
    w.flush()?;
    if a.out.is_some() && !a.quiet {
        eprintln!("afmfit: {ok} fits ok, {failed} failed");
    }
    Ok(())
}

fn write_synth(a: SynthArgs) -> Result<()> {
    std::fs::create_dir_all(&a.dir).with_context(|| format!("creating {}", a.dir.display()))?;
    for i in 0..a.count {
        let seed = a.seed + i;
        let params = afmfit::synth::SynthParams::varied(seed);
        let curve = afmfit::synth::synthesize(&params, seed);
        let path = a.dir.join(format!("synth_{seed:03}.csv"));
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        afmfit::synth::write_csv(&mut f, &params, &curve)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("{}", path.display());
    }
    Ok(())
}
