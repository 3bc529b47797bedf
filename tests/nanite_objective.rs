//! Never worse on nanite's own objective: on every curve of
//! `../shared/data/reference/preprocessed/` that nanite fitted, afmfit with
//! the same model, the same free parameters and nanite's contact-point
//! weighting (`weight_cp = 1e-6` m) reaches χ² ≤ nanite's × (1 + 1e-4).
//! For KVM, η and t_ind are fixed to nanite's values and the baseline to
//! 0 as nanite did, on nanite's feasible set (E0 may be negative).

use super::util::{median, nanite, num, read_table, shared};
use afmfit::formats::{read_path, ReadOptions};
use afmfit::pipeline::run_curve;
use afmfit::preprocess::PreprocessOptions;

#[test]
fn chi2_never_above_nanite_on_its_objective() {
    let Some(dir) = shared("chi2_never_above_nanite", "reference") else {
        return;
    };
    let rows = read_table(&dir.join("nanite_results.csv"));
    let mut ratios = Vec::new();
    let mut worse = Vec::new();
    for row in &rows {
        let fitted = row["nanite_success"] == "True"
            || (row["method"] == "nelder_restarts" && !row["chi_sqr"].is_empty());
        if !fitted || row["preprocessed_csv"].is_empty() {
            continue;
        }
        let nanite_chi2 = num(&row["chi_sqr"]);
        if !nanite_chi2.is_finite() {
            continue;
        }
        let opts = nanite::options(
            row,
            PreprocessOptions {
                correct_offset: false, // the files are nanite's preprocessed curves
                ..PreprocessOptions::default()
            },
        );
        let path = dir.join(&row["preprocessed_csv"]);
        let curve = read_path(&path, &ReadOptions::default())
            .expect("preprocessed curve reads")
            .remove(0);
        let r = run_curve(&curve, &opts).remove(0);
        let label = format!(
            "{} {} {}",
            row["preprocessed_csv"], row["model"], row["method"]
        );
        assert!(r.is_ok(), "{label}: {} {}", r.status, r.reason);
        assert_eq!(
            r.n_points,
            num(&row["n_fit_points"]) as usize,
            "{label}: same fit points"
        );
        let ratio = r.chi2_n2.unwrap_or(f64::NAN) / nanite_chi2;
        if ratio.is_nan() || ratio > 1.0 + 1e-4 {
            worse.push(format!("{label}: ratio {ratio}"));
        }
        ratios.push(ratio);
    }
    assert!(ratios.len() > 150, "only {} comparisons", ratios.len());
    let mut sorted = ratios.clone();
    sorted.sort_by(f64::total_cmp);
    let q = |f: f64| sorted[((sorted.len() - 1) as f64 * f).round() as usize];
    println!(
        "chi2 afmfit/nanite over {} fits: min {:.6} p10 {:.6} median {:.6} p90 {:.6} max {:.6}; below 1: {}",
        ratios.len(),
        q(0.0),
        q(0.1),
        median(&ratios),
        q(0.9),
        q(1.0),
        ratios.iter().filter(|r| **r < 1.0).count()
    );
    assert!(
        worse.is_empty(),
        "afmfit above nanite's chi2:\n{}",
        worse.join("\n")
    );
}
