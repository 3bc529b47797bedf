//! # afmfit
//!
//! Fits elastic (Hertz, Sneddon, Ding) and viscoelastic (Kelvin-Voigt-Maxwell,
//! Abuhattum et al. 2022) models to AFM force-indentation curves, fast
//! enough to fit every curve while it is measured.
//!
//! The flow, one module per stage (all SI units inside):
//!
//! - [`curve`]: the data model (curves, segments, metadata);
//! - [`formats`]: file readers, each ending in [`curve::Curve`]s;
//! - [`preprocess`]: force and tip position, baseline, contact point
//!   estimate, geometry, fit range → [`preprocess::Indentation`];
//! - [`models`]: the force laws, one file each;
//! - [`fit`]: the separable solver, the reference Nelder-Mead, results;
//! - [`pipeline`]: curve → results, the only path front ends call;
//! - [`output`]: result tables (CSV, TSV, JSON lines);
//! - [`plots`]: PNG pictures of fits and of parameter maps;
//! - [`mcap_log`]: the MCAP log: writer thread, rotation, recovery, reading;
//! - [`daemon`]: `afmfit serve`: zenoh in, assemble, fit, publish, log;
//! - [`wire`]: the message types and their JSON/CBOR encodings;
//! - [`watch`]: `afmfit watch`: instrument files, as they are written, → segments on zenoh;
//! - [`view`]: `afmfit view`: the web page of live fits, maps and the fitter;
//! - [`synth`]: seeded synthetic curves with known parameters;
//! - [`synth_jpk`]: synthetic JPK force maps of such curves (reader tests, benchmarks);
//! - [`linefit`]: the small straight-line fits several steps share;
//! - [`logging`]: the binaries' log set-up (stderr, `RUST_LOG`).
//!
//! ```
//! use afmfit::pipeline::{run_curve, PipelineOptions};
//! use afmfit::fit::{FitOptions, Params, Status};
//! use afmfit::models::ModelKind;
//! use afmfit::synth::{synthesize, SynthParams};
//!
//! let curve = synthesize(&SynthParams::default(), 42);
//! let opts = PipelineOptions {
//!     fits: vec![FitOptions::for_model(ModelKind::Kvm), FitOptions::for_model(ModelKind::HertzPara)],
//!     ..PipelineOptions::default()
//! };
//! let results = run_curve(&curve, &opts);
//! let kvm = &results[0];
//! assert_eq!(kvm.status, Status::Ok);
//! let Some(Params::Kvm(p)) = kvm.params else { panic!("a KVM fit") };
//! assert!(p.eapp_pa.value > 1000.0 && p.eapp_pa.value < 3000.0);
//! // The flat row the tables and the wire carry, field names with units:
//! let row = afmfit::fit::FitRow::from(kvm);
//! assert_eq!(row.Eapp_Pa, Some(p.eapp_pa.value));
//! ```
#![warn(missing_docs)]
// Dense small-matrix code reads best with explicit indices.
#![allow(clippy::needless_range_loop)]

// The fitting core: no I/O, no async runtime. A program that needs only
// this builds afmfit with `default-features = false`
// (examples/embed-core).
pub mod curve;
pub mod fit;
pub mod linefit;
pub mod models;
pub mod pipeline;
pub mod preprocess;
pub mod settings;
pub mod synth;
#[doc(hidden)]
pub mod testing;

// Readers (feature `readers`).
#[cfg(feature = "readers")]
pub mod formats;
#[cfg(feature = "readers")]
pub mod output;
#[cfg(feature = "readers")]
#[doc(hidden)]
pub mod synth_jpk;

// The live view (feature `view`): a web page over the fitter's messages.
#[cfg(feature = "view")]
pub mod view;

// The streaming fitter (feature `stream`).
#[cfg(feature = "stream")]
pub mod daemon;
#[cfg(feature = "stream")]
pub mod mcap_log;
#[cfg(feature = "stream")]
pub mod wire;

// The folder watcher (feature `watch`): instrument files → segments.
#[cfg(feature = "watch")]
pub mod watch;

// Plots (feature `plots`) and the binaries' log set-up (feature `cli`).
#[cfg(feature = "cli")]
pub mod logging;
#[cfg(feature = "plots")]
pub mod plots;

pub use curve::Curve;
pub use fit::{FitOptions, FitResult, FitRow, Status};
#[cfg(feature = "readers")]
pub use formats::{read_path, ReadOptions};
pub use models::ModelKind;
pub use pipeline::{run_curve, PipelineOptions};
pub use settings::SettingError;
