//! Where the shipped and the shared data live, and reading their tables.

use std::path::PathBuf;

/// Data shipped in the repository (`tests/data`).
pub fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// The shared data directory (`../shared/data` beside the checkout), or
/// `None` with a printed reason: tests that need it skip on a fresh clone
/// without it (CI always has it).
pub fn shared(test: &str, sub: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(sub);
    if dir.is_dir() {
        Some(dir)
    } else {
        afmfit::testing::skip(
            test,
            &format!(
                "{} not found (needs ../shared/data beside the checkout)",
                dir.display()
            ),
        );
        None
    }
}

/// Median of a slice (sorted copy).
pub fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Reads a CSV file into a vector of header → value maps.
pub fn read_table(path: &std::path::Path) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_path(path).expect("table opens");
    let headers = r.headers().expect("header").clone();
    r.records()
        .map(|rec| {
            let rec = rec.expect("row");
            headers
                .iter()
                .zip(rec.iter())
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect()
        })
        .collect()
}

/// Parses a number field, NaN when empty.
pub fn num(s: &str) -> f64 {
    s.trim().parse().unwrap_or(f64::NAN)
}
