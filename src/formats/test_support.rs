//! Helpers shared by the readers' unit tests: where the shared instrument
//! files are (`../shared/data/real` beside the checkout; tests skip with a
//! printed reason without it) and files of this repository.

use std::path::PathBuf;

/// The shared real-data directory, if present.
pub fn data_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/real/"));
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "SKIP: {} not found (needs ../shared beside the checkout)",
            dir.display()
        );
        None
    }
}

/// The bytes of a shared real-data file, or `None` (with the reason printed).
pub fn load(file: &str) -> Option<Vec<u8>> {
    let dir = data_dir()?;
    match std::fs::read(dir.join(file)) {
        Ok(b) => Some(b),
        Err(e) => {
            eprintln!("SKIP: {file}: {e}");
            None
        }
    }
}

/// The bytes of a file of this repository (path relative to its root).
pub fn repo_file(rel: &str) -> Option<Vec<u8>> {
    std::fs::read(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)).ok()
}
