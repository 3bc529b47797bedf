//! afmfit integration tests: one binary, a module per area (see
//! `util` for the shared-data lookup every data-driven test uses).

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

mod access;
mod bad_input;
mod cli;
mod config_patches;
mod contact_evidence;
mod core_only;
mod export;
mod faults;
mod foxglove;
mod fuzz_regressions;
mod hardening;
mod jpk_map;
mod nanite_batch;
mod nanite_objective;
mod overload;
mod python_interop;
mod reference_solver;
mod spot3_parity;
mod streaming;
mod synth_recovery;
mod util;
mod view;
mod watch;
