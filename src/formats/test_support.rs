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
        crate::testing::skip(
            "formats unit tests",
            &format!(
                "{} not found (needs ../shared beside the checkout)",
                dir.display()
            ),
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
            crate::testing::skip("formats unit tests", &format!("{file}: {e}"));
            None
        }
    }
}

/// The bytes of a file of this repository (path relative to its root).
pub fn repo_file(rel: &str) -> Option<Vec<u8>> {
    std::fs::read(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)).ok()
}

/// The detection skeleton: asserts `detect(bytes) == claims(name)` for
/// every shared real-data file whose name `among` selects; how many were
/// checked, or `None` without the shared data (skipped, reason printed).
pub fn check_detection(
    detect: fn(&[u8]) -> bool,
    among: impl Fn(&str) -> bool,
    claims: impl Fn(&str) -> bool,
) -> Option<usize> {
    let dir = data_dir()?;
    let entries = std::fs::read_dir(&dir).ok()?;
    let mut n = 0;
    for e in entries.flatten() {
        let fname = e.file_name().to_string_lossy().into_owned();
        if !among(&fname) {
            continue;
        }
        let Ok(bytes) = std::fs::read(e.path()) else {
            continue;
        };
        assert_eq!(detect(&bytes), claims(&fname), "{fname}");
        n += 1;
    }
    Some(n)
}

/// Asserts that `detect` accepts exactly the shared files whose names
/// start with `prefix`, and none of this repository's plain CSV fixtures
/// (which share the `.csv`/`.txt` suffixes).
pub fn assert_detects_only(detect: fn(&[u8]) -> bool, prefix: &str) {
    let Some(mut n) = check_detection(
        detect,
        |f| f.starts_with("fmt-") || f.starts_with("force-"),
        |f| f.starts_with(prefix),
    ) else {
        return;
    };
    for rel in [
        "tests/data/spot3_approach_force_cfo.txt",
        "examples/data/synth_001.csv",
    ] {
        if let Some(bytes) = repo_file(rel) {
            assert!(!detect(&bytes), "{rel}");
            n += 1;
        }
    }
    assert!(n > 5, "only {n} files checked");
}

/// nanite's preprocessed force (N, both segments in order) for curve
/// `index` of the shared file `file`, or `None` (reason printed).
pub fn reference_force(file: &str, index: usize) -> Option<Vec<f64>> {
    let path = data_dir()?
        .join("../reference/preprocessed")
        .join(format!("{}_{index:03}.csv", file.replace(',', "_")));
    match std::fs::read_to_string(&path) {
        Ok(text) => Some(
            text.lines()
                .skip(1)
                .filter_map(|l| l.split(',').nth(2)?.parse().ok())
                .collect(),
        ),
        Err(e) => {
            crate::testing::skip(
                "formats unit tests",
                &format!("no reference {}: {e}", path.display()),
            );
            None
        }
    }
}

/// Asserts that the forces of `curve` equal nanite's preprocessed ones for
/// the same file and curve, up to the constant offset nanite removed (to
/// 1e-9 of the largest force). Skips (printed) without the reference.
pub fn assert_force_matches_reference(file: &str, curve: &crate::curve::Curve) {
    let Some(reference) = reference_force(file, curve.index) else {
        return;
    };
    let mine: Vec<f64> = curve
        .segments
        .iter()
        .flat_map(|s| s.force.iter().copied())
        .collect();
    assert_eq!(mine.len(), reference.len(), "{file}");
    let offset = mine[0] - reference[0];
    let scale = mine.iter().fold(0.0_f64, |m, f| m.max(f.abs()));
    for (i, (a, b)) in mine.iter().zip(&reference).enumerate() {
        assert!(
            (a - offset - b).abs() <= 1e-9 * scale,
            "{file} sample {i}: {a} - {offset} vs {b}"
        );
    }
}

/// `rounds` copies of `bytes`, each with 8 bytes flipped at positions from
/// a xorshift sequence started at `seed` (deterministic).
pub fn flipped_copies(
    bytes: &[u8],
    rounds: usize,
    seed: u64,
) -> impl Iterator<Item = Vec<u8>> + '_ {
    let n = bytes.len().max(1) as u64;
    let mut state = seed;
    (0..rounds).map(move |_| {
        let mut b = bytes.to_vec();
        for _ in 0..8 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            if let Some(byte) = b.get_mut((state % n) as usize) {
                *byte ^= (state >> 32) as u8 | 1;
            }
        }
        b
    })
}

/// A reader's corrupt-input test: calls `check(bytes, true)` on `cuts`
/// evenly spaced prefixes of `bytes` and `check(bytes, false)` on
/// [`flipped_copies`]`(bytes, flips, seed)`. A panic in the reader fails
/// the test; `check` may assert more (e.g. that a cut is an error).
pub fn cuts_and_flips(
    bytes: &[u8],
    cuts: usize,
    flips: usize,
    seed: u64,
    mut check: impl FnMut(&[u8], bool),
) {
    let n = bytes.len();
    for cut in (0..n).step_by((n / cuts.max(1)).max(1)) {
        check(&bytes[..cut], true);
    }
    for b in flipped_copies(bytes, flips, seed) {
        check(&b, false);
    }
}

/// `a` equals `b` to a relative 1e-12.
pub fn approx(a: Option<f64>, b: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() <= 1e-12 * b.abs())
}

/// Asserts the metadata afmformats 0.18.7 gives for the CellHesion curve
/// its `.tab` and `.h5` example exports hold (same experiment, same
/// metadata); `format` is the reader's name for the export.
pub fn assert_cellhesion_example_meta(m: &crate::curve::Metadata, format: &str) {
    assert!(approx(m.spring_constant, 0.02230065831827453));
    assert!(approx(m.sensitivity, 9.120708714532604e-08));
    assert!(approx(m.speed_approach, 1.111934766493699e-05));
    assert!(approx(m.speed_retract, 2.4999999999999998e-05));
    assert!(approx(m.sampling_rate, 2000.0));
    assert!(approx(m.setpoint, 6.000000000000001e-09));
    assert!(approx(m.position_x, -0.0021390848214285713));
    assert!(approx(m.position_y, -0.002565485491071429));
    assert_eq!(m.instrument.as_deref(), Some("JPK00758-CellHesion-200"));
    assert_eq!(m.software.as_deref(), Some("JPK 5.0.76"));
    assert_eq!(m.format.as_deref(), Some(format));
}

/// The bytes of a file in `../shared/data/formats/` (instrument files in
/// formats added for issue 17), or `None` with `SKIP: <test>: <reason>`
/// printed.
pub fn load_format(file: &str) -> Option<Vec<u8>> {
    let test = std::thread::current().name().unwrap_or("test").to_string();
    let path = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/formats/"
    ))
    .join(file);
    match std::fs::read(&path) {
        Ok(b) => Some(b),
        Err(e) => {
            crate::testing::skip(&test, &format!("{}: {e}", path.display()));
            None
        }
    }
}
