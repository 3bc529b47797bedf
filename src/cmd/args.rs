//! The command line's shared arguments and their one conversion into the
//! library's options ([`ReadOptions`], [`PipelineOptions`]): `fit`,
//! `info`, `serve`, `log --refit` and `profile` take them from here.
//!
//! Library errors name settings (`preprocess.tip_radius`); the command
//! line names its flags, and [`flag_for_setting`] maps one to the other.

use crate::units::{self, Dim};
use afmfit::fit::{EtaMode, FitOptions, FixedParams, KvmConstraints, Solver};
use afmfit::formats::ReadOptions;
use afmfit::models::{BottomEffect, ModelKind};
use afmfit::pipeline::PipelineOptions;
use afmfit::preprocess::{ContactPointMethod, FitRange, PreprocessOptions, SplitMode};
use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use std::path::PathBuf;

/// Calibration that overrides the file's: `fit`, `info`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ReadArgs {
    /// Spring constant (N/m); overrides the file.
    #[arg(long, value_parser = units::parser(Dim::Stiffness), allow_negative_numbers = true)]
    pub spring_constant: Option<f64>,
    /// Deflection sensitivity (m/V); overrides the file.
    #[arg(long, value_parser = units::parser(Dim::Sensitivity), allow_negative_numbers = true)]
    pub sensitivity: Option<f64>,
}

impl ReadArgs {
    /// The readers' options these flags give.
    pub fn options(&self) -> ReadOptions {
        ReadOptions {
            spring_constant: self.spring_constant,
            sensitivity: self.sensitivity,
        }
    }
}

/// How a client of the fitter reaches it over zenoh: `view`, `watch`
/// (the same flags as `afmfit-replay`).
#[derive(clap::Args, Debug, Clone)]
pub struct ClientArgs {
    /// Zenoh endpoint of the fitter (repeatable) [default:
    /// tcp/127.0.0.1:7447, or the endpoints a --zenoh-config file names].
    #[arg(long)]
    pub connect: Vec<String>,
    /// Zenoh configuration file (JSON5: TLS, credentials, …), as for
    /// afmfit-replay.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Any zenoh setting, KEY=JSON5 (repeatable), applied last.
    #[arg(long = "zenoh-set", value_name = "KEY=JSON5")]
    pub zenoh_set: Vec<String>,
    /// Key prefix of the fitter.
    #[arg(long, default_value = "afm")]
    pub prefix: String,
}

impl ClientArgs {
    /// The endpoints connected to: those given, else the fitter's default
    /// when no configuration file names them.
    pub fn endpoints(&self) -> Vec<String> {
        if self.connect.is_empty() && self.zenoh_config.is_none() {
            vec![afmfit::daemon::config::DEFAULT_LISTEN.to_string()]
        } else {
            self.connect.clone()
        }
    }

    /// A zenoh session to the fitter.
    pub async fn client(&self) -> Result<afmfit::daemon::client::Client> {
        self.client_with(&[]).await
    }

    /// A zenoh session to the fitter with `defaults` (key, JSON5 value)
    /// applied before the `--zenoh-set` settings (which win).
    pub async fn client_with(
        &self,
        defaults: &[(&str, &str)],
    ) -> Result<afmfit::daemon::client::Client> {
        let mut set: Vec<(String, String)> = defaults
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        for kv in &self.zenoh_set {
            set.push(afmfit::daemon::config::zenoh_setting(kv)?);
        }
        let endpoints = self.endpoints();
        afmfit::daemon::client::Client::connect_configured(
            &endpoints,
            &self.prefix,
            self.zenoh_config.as_deref(),
            &set,
        )
        .await
        .with_context(|| format!("connecting to the fitter at {endpoints:?}"))
    }
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum EtaArg {
    Fit,
    Jump,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum SolverArg {
    Separable,
    NelderMead,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum BottomArg {
    GarciaGarcia2018,
    Dimitriadis2002,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum ConstraintsArg {
    Physical,
    Nanite,
}

/// A set of defaults (see the README's "Defaults: afmfit's and nanite's").
#[derive(Clone, Copy, Debug, Default, PartialEq, ValueEnum)]
pub(crate) enum PresetArg {
    /// afmfit's defaults: no contact-point weighting, baseline offset and
    /// tilt fitted, E0 ≥ 0.
    #[default]
    Afmfit,
    /// nanite's defaults (FP_DEFAULT and its CLI pipeline): contact-point
    /// weighting 1 µm, baseline offset only (no tilt), nanite-community's
    /// KVM constraint set.
    Nanite,
}

/// Preprocessing and fit options, shared by `fit`, `serve` and `log --refit`.
#[derive(clap::Args, Debug)]
pub struct PipelineArgs {
    /// Analysis profile: a TOML file with every preprocessing and fit
    /// setting (`[preprocess]`, `[[fits]]`), as `afmfit profile` writes it.
    /// Not combined with the other analysis flags.
    #[arg(long, value_name = "FILE.toml")]
    profile: Option<PathBuf>,
    /// Defaults to start from: afmfit's, or nanite's (weight_cp 1 µm, no
    /// tilt, nanite's KVM constraints), to compare with nanite's results.
    /// Flags given with it override its values.
    #[arg(long, value_enum, default_value_t = PresetArg::Afmfit)]
    preset: PresetArg,
    /// Model to fit; repeat for several (hertz_para, sneddon_spher_approx,
    /// sneddon_spher, hertz_cone, hertz_pyr3s, ding, kvm; aliases: hertz and
    /// hertz_paraboloidal = hertz_para, hertz_ding = ding,
    /// hertz_corr_visco_KVM = kvm) [default: kvm; serve: kvm and hertz_para].
    #[arg(long = "model", short = 'm')]
    models: Vec<ModelKind>,
    /// Tip radius (m) [default: file, else 2.5um].
    #[arg(long, value_parser = units::parser(Dim::Length), allow_negative_numbers = true)]
    radius: Option<f64>,
    /// Approach velocity (m/s) [default: file, else estimated from tip position over time].
    #[arg(long, value_parser = units::parser(Dim::Velocity), allow_negative_numbers = true)]
    velocity: Option<f64>,
    /// Poisson's ratio of the sample.
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    poisson: f64,
    /// Contact-point weighting width (m), nanite's weight_cp; 0 = off.
    #[arg(long, default_value = "0", value_parser = units::parser(Dim::Length), allow_negative_numbers = true)]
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
    #[arg(long, value_parser = units::parser(Dim::Time), allow_negative_numbers = true)]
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
    #[arg(long, conflicts_with = "range_cp", allow_hyphen_values = true)]
    range_abs: Option<String>,
    /// Fit range relative to the contact point, MIN,MAX (m), e.g. -2um,1um.
    #[arg(long)]
    range_cp: Option<String>,
    /// Round cell radius (m): effective radius 1/R = 1/R_cell + 1/R_tip.
    #[arg(long, value_parser = units::parser(Dim::Length), allow_negative_numbers = true)]
    cell_radius: Option<f64>,
    /// With --cell-radius: also scale indentation by the deformation factor K.
    #[arg(long)]
    deformation: bool,
    /// Bottom-effect correction for thin samples (needs --thickness).
    #[arg(long, value_enum, requires = "thickness")]
    bottom_effect: Option<BottomArg>,
    /// Sample thickness (m) for the bottom-effect correction.
    #[arg(long, value_parser = units::parser(Dim::Length), allow_negative_numbers = true)]
    thickness: Option<f64>,
    /// Cone half angle in degrees (hertz_cone).
    #[arg(long)]
    cone_half_angle_deg: Option<f64>,
    /// Pyramid face angle in degrees (hertz_pyr3s).
    #[arg(long)]
    pyramid_face_angle_deg: Option<f64>,
}

/// The command-line flag that sets a library setting (the names
/// [`afmfit::SettingError`] and the preprocessing messages use).
pub fn flag_for_setting(setting: &str) -> Option<&'static str> {
    // `fits[N].x` names a fit setting, anything else a preprocessing one.
    let base = if setting.starts_with("fits") {
        "fits"
    } else {
        "preprocess"
    };
    let field = setting.rsplit('.').next().unwrap_or(setting);
    Some(match (base, field) {
        (_, "tip_radius") => "--radius",
        (_, "poisson") => "--poisson",
        (_, "velocity") => "--velocity",
        (_, "cell_radius") => "--cell-radius",
        (_, "thickness") => "--thickness",
        (_, "cone_half_angle") => "--cone-half-angle-deg",
        (_, "pyramid_face_angle") => "--pyramid-face-angle-deg",
        (_, "range") => "--range-abs/--range-cp",
        ("fits", "weight_cp") => "--weight-cp",
        ("fits", "lambda_bounds") => "--lambda-bounds",
        ("fits", "t_ind") => "--t-ind",
        ("fits", "fits") => "--model",
        (_, "spring_constant") => "--spring-constant",
        (_, "sensitivity") => "--sensitivity",
        _ => return None,
    })
}

/// A library message with its setting names turned into this command
/// line's flags: "set preprocess.tip_radius" → "set it with --radius",
/// "(metadata spring_constant)" → "; give it with --spring-constant".
pub fn advise(message: &str) -> String {
    let mut out = message.to_string();
    for setting in [
        "preprocess.tip_radius",
        "preprocess.poisson",
        "preprocess.velocity",
        "preprocess.geometry.cell_radius",
        "preprocess.geometry.bottom_effect.thickness",
    ] {
        if let Some(flag) = flag_for_setting(setting) {
            out = out.replace(&format!("set {setting}"), &format!("set it with {flag}"));
        }
    }
    for field in ["spring_constant", "sensitivity"] {
        if let Some(flag) = flag_for_setting(field) {
            out = out
                .replace(
                    &format!(" (metadata {field})"),
                    &format!("; give it with {flag}"),
                )
                .replace(
                    &format!("override metadata {field}"),
                    &format!("override it with {flag}"),
                );
        }
    }
    out
}

/// A refused setting in the words of the command line: the flag the user
/// typed (or the profile's setting) and why, without advising the flag
/// just given.
fn refused(e: &afmfit::SettingError, from_profile: Option<&std::path::Path>) -> anyhow::Error {
    match (from_profile, flag_for_setting(&e.setting)) {
        (None, Some(flag)) if e.setting != "fits" => {
            anyhow::anyhow!("{flag} {} is {}", e.value, e.reason)
        }
        (Some(p), _) => anyhow::anyhow!("profile {}: {e}", p.display()),
        (None, _) => anyhow::anyhow!("{e}"),
    }
}

/// Whether any pipeline flag other than `--profile` was typed (set once by
/// `main` from the parsed matches).
pub(crate) static PIPELINE_FLAGS_TYPED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();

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

/// The pipeline the flags (or the `--profile` file) describe; models
/// default to `default_models`.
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
        opts.validate().map_err(|e| refused(&e, Some(path)))?;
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
    let mut opts = PipelineOptions {
        preprocess: pre,
        fits,
    };
    if a.preset == PresetArg::Nanite {
        // nanite's FP_DEFAULT and CLI pipeline; a flag the user typed wins.
        for f in &mut opts.fits {
            if a.weight_cp == 0.0 {
                f.weight_cp = 1e-6;
            }
            f.fit_tilt = false;
            if matches!(a.kvm_constraints, ConstraintsArg::Physical) {
                f.kvm_constraints = KvmConstraints::Nanite;
            }
        }
    }
    opts.validate().map_err(|e| refused(&e, None))?;
    Ok(opts)
}

/// A count of at least one (`--max-viewers`): 0 would refuse every client.
pub fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1 (0 would refuse every client)".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(format!("not a whole number: {e}")),
    }
}
