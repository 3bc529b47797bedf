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

/// `examples/publish_from_python.py` (the README's lines for an
/// acquisition script) publishes one curve to a real fitter; its final
/// fits arrive (checked here, in Rust, not only by the script).
#[test]
fn the_python_publishing_example_gets_its_curve_fitted() {
    use super::util::{connected, free_port, runtime, Serve};
    use afmfit::wire::Stage;
    use std::time::{Duration, Instant};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let Some(venv) =
        super::util::python_venv("the_python_publishing_example_gets_its_curve_fitted")
    else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let port = free_port();
    let _fitter = Serve::on(port).id("pyexample").log_dir(tmp.path()).spawn();
    let rt = runtime();
    let (client, fits) = rt.block_on(async {
        let client = connected(port, Duration::from_secs(30)).await;
        let fits = client.fits("lab-afm").await.unwrap();
        (client, fits)
    });
    let script = std::process::Command::new(venv.join("bin/python"))
        .arg(root.join("examples/publish_from_python.py"))
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .args(["--instrument", "lab-afm", "--curve-id", "acq/0001"])
        .output()
        .expect("run publish_from_python.py");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&script.stdout),
        String::from_utf8_lossy(&script.stderr)
    );
    assert!(
        script.status.success(),
        "publish_from_python.py failed:\n{text}"
    );
    let finals = rt.block_on(async {
        let mut finals = Vec::new();
        let t0 = Instant::now();
        // The default models: kvm and hertz_para, one final fit each.
        while finals.len() < 2 && t0.elapsed() < Duration::from_secs(30) {
            if let Some(f) = fits.next(Duration::from_secs(1)).await {
                if f.stage == Stage::Final && f.curve_id == "acq/0001" {
                    finals.push(f);
                }
            }
        }
        finals
    });
    assert_eq!(finals.len(), 2, "{finals:?}\n{text}");
    let hertz = finals
        .iter()
        .find(|f| f.result.model == "hertz_para")
        .unwrap();
    let e = hertz.result.E_Pa.unwrap();
    assert!(
        (e - 2000.0).abs() < 200.0,
        "E = {e} Pa, generated with 2000 Pa"
    );
    drop(fits);
    rt.block_on(client.close());
}
