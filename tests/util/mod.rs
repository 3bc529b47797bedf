//! Shared helpers of the integration tests, one file per kind:
//! - [`data`]: where the shipped and the shared data live, tables read;
//! - [`session`]: zenoh sessions on loopback (port, runtime, client,
//!   publisher);
//! - [`fitter`]: `afmfit serve` as a process (options, signals, waits,
//!   killed when dropped), or a fitter in the test's process (its
//!   configuration);
//! - [`fits`]: final fits collected from a fit stream, the wait bounded;
//! - [`nanite`]: nanite's reference run as afmfit options, row by row.

pub mod data;
pub mod fits;
pub mod fitter;
pub mod nanite;
pub mod session;

pub use data::{median, num, read_table, shared, shipped};
pub use fits::{
    collect_finals, collect_finals_by, collect_finals_where, finals_per_curve, Fits, Wait,
};
pub use fitter::{afmfit, fitter_config, stdout_ok, Proc, Serve};
pub use session::{cbor_publisher, connected, free_port, python_venv, runtime};
