//! The fitting core embeds alone: a program that depends on afmfit with
//! `default-features = false` (examples/embed-core) pulls in none of the
//! streaming, reading, plotting or command-line stacks. CI also builds and
//! runs that program (`.ci/run`).

use std::process::Command;

/// Crates that must not be in the core's tree (matched as whole names or
/// name prefixes such as `zenoh-transport`, `hdf5-reader`).
const FORBIDDEN: [&str; 8] = [
    "zenoh", "tokio", "plotters", "mcap", "zip", "hdf5", "clap", "rayon",
];

fn tree(package: &str) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["tree", "--locked", "--offline", "-p", package])
        .args(["-e", "normal,build", "--prefix", "none", "--format", "{p}"])
        .output()
        .expect("run cargo tree");
    assert!(
        out.status.success(),
        "cargo tree -p {package} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

fn is_forbidden(name: &str) -> bool {
    FORBIDDEN.iter().any(|f| {
        name == *f || name.starts_with(&format!("{f}-")) || name.starts_with(&format!("{f}_"))
    })
}

#[test]
fn core_alone_pulls_in_no_stream_reader_plot_or_cli_crate() {
    let core = tree("afmfit-embed-core");
    assert!(core.iter().any(|n| n == "afmfit"), "afmfit not in {core:?}");
    assert!(
        core.iter().any(|n| n == "nalgebra"),
        "nalgebra not in {core:?}"
    );
    let bad: Vec<&String> = core.iter().filter(|n| is_forbidden(n)).collect();
    assert!(bad.is_empty(), "the core's tree holds {bad:?}");
}

#[test]
fn the_check_sees_those_crates_in_the_full_build() {
    // The same check on the full binary finds every forbidden crate but
    // rayon's absence is not required there: proves the check can fail.
    let full = tree("afmfit");
    for f in [
        "zenoh",
        "tokio",
        "plotters",
        "mcap",
        "zip",
        "hdf5-reader",
        "clap",
    ] {
        assert!(
            full.iter().any(|n| n == f),
            "{f} not found in the full tree"
        );
    }
}
