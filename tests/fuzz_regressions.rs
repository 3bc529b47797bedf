//! The fuzz targets' inputs replayed on stable: every crash input kept in
//! `fuzz/regressions/<target>/` and every file of the committed corpora
//! `fuzz/corpus/<target>/` goes through the code the fuzzer ran
//! (`fuzz/harness.rs`, included here): read or decode, assemble, preprocess.
//! Each must give curves or a proper error, never a panic. The hand-made
//! seeds (`seed-*`, except `seed-bad-*`) must also still give curves. See
//! FUZZING.md.

#[path = "../fuzz/harness.rs"]
mod harness;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

fn fuzz_dir(sub: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz")
        .join(sub)
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Runs every file under `fuzz/<sub>/<target>/`; returns (files, curves
/// per file) and fails naming each file that panicked.
fn replay(sub: &str) -> Vec<(PathBuf, usize)> {
    let mut ran = Vec::new();
    let mut panicked = Vec::new();
    for (name, target) in harness::TARGETS {
        for path in files(&fuzz_dir(sub).join(name)) {
            let bytes = std::fs::read(&path).unwrap();
            match catch_unwind(AssertUnwindSafe(|| harness::run(target, &bytes))) {
                Ok(curves) => ran.push((path, curves)),
                Err(_) => panicked.push(path.display().to_string()),
            }
        }
    }
    assert!(panicked.is_empty(), "panicked on: {panicked:#?}");
    ran
}

#[test]
fn crash_inputs_give_ok_or_an_error() {
    // Empty until a run finds something (see fuzz/regressions/README.md).
    assert!(fuzz_dir("regressions").is_dir());
    replay("regressions");
}

#[test]
fn corpora_give_ok_or_an_error() {
    let ran = replay("corpus");
    assert!(ran.len() >= 11, "only {} corpus files", ran.len());
    let unread: Vec<_> = ran
        .iter()
        .filter(|(p, n)| {
            let f = p.file_name().unwrap().to_string_lossy();
            *n == 0 && f.starts_with("seed-") && !f.starts_with("seed-bad-")
        })
        .map(|(p, _)| p.display().to_string())
        .collect();
    assert!(
        unread.is_empty(),
        "seeds that no longer give a curve: {unread:#?}"
    );
}

#[test]
fn every_target_has_a_corpus() {
    for (name, _) in harness::TARGETS {
        assert!(
            !files(&fuzz_dir("corpus").join(name)).is_empty(),
            "fuzz/corpus/{name} is empty"
        );
    }
}
