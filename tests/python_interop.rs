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
    let venv = root.join("target").join("venv-interop");
    let require = std::env::var("AFMFIT_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let env_ok = Command::new("bash")
        .arg(root.join("scripts/python_env.sh"))
        .arg(&venv)
        .status()
        .is_ok_and(|s| s.success());
    if !env_ok {
        assert!(!require, "scripts/python_env.sh failed");
        afmfit::testing::skip(
            "python_interop",
            "no Python venv (scripts/python_env.sh could not make target/venv-interop)",
        );
        return;
    }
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
