//! Shared helpers of the integration tests, one file per kind:
//! - [`data`]: where the shipped and the shared data live, tables read;
//! - [`session`]: zenoh sessions on loopback (port, runtime, client,
//!   publisher);
//! - [`fitter`]: a fitter in the test's process (its configuration).

pub mod data;
pub mod fitter;
pub mod session;

pub use data::{median, num, read_table, shared, shipped};
pub use fitter::fitter_config;
pub use session::{cbor_publisher, connected, free_port, runtime};
