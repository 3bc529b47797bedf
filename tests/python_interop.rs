//! Python interoperability check (tests/python/interop.py): a client built
//! only from schemas/ talks to `afmfit serve` with the Python zenoh binding
//! and reads its MCAP log with the Python mcap reader.
//! Skipped (with a note) when python3 is missing or the venv cannot be made,
//! unless AFMFIT_REQUIRE_PYTHON=1 (CI), where that is a failure.

use std::path::Path;
use std::process::Command;

#[test]
fn python_interop() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let Some(venv) = super::util::python_venv("python_interop") else {
        return;
    };
    let out = Command::new(venv.join("bin/python"))
        .arg(root.join("tests/python/interop.py"))
        .arg("--afmfit")
        .arg(env!("CARGO_BIN_EXE_afmfit"))
        .output()
        .expect("run interop.py");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "interop.py failed:\n{text}");
}
