//! Test support shared by the unit tests and the integration tests (not
//! public API): how a test that lacks its data says so.

use std::io::Write;

/// True when running under CI (`CI` set to anything but `false` or empty):
/// there the shared data and the Python environments exist, so a test
/// that would skip fails instead.
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false" && v != "0")
}

/// Reports that `test` skipped (all or part of) its checks because of
/// `reason`. The line goes straight to the process's standard error, past
/// the test harness's output capture, so the default `cargo test` output
/// shows it beside the `ok`. Under CI ([`in_ci`]) it panics instead: no
/// test may skip there.
///
/// # Panics
///
/// Under CI, always.
pub fn skip(test: &str, reason: &str) {
    assert!(!in_ci(), "{test}: would skip under CI: {reason}");
    let _ = writeln!(std::io::stderr().lock(), "SKIP {test}: {reason}");
}
