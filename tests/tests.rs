//! afmfit integration tests: one binary, a module per area (see
//! `util` for the shared-data lookup every data-driven test uses).

mod bad_input;
mod cli;
mod nanite_objective;
mod reference_solver;
mod spot3_parity;
mod synth_recovery;
mod util;
