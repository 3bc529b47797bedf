//! Recovery of known parameters on the shared synthetic set
//! (`../shared/data/synth`, truth in `truth.csv`) with the default KVM
//! settings, and of the noise-free curves.

use super::util::{median, num, read_table, shared};
use afmfit::fit::{EtaMode, FitOptions, FitRow as FitResult};
use afmfit::formats::{read_path, ReadOptions};
use afmfit::models::ModelKind;
use afmfit::pipeline::{run_curve, PipelineOptions};

fn fit_all(
    dir: &std::path::Path,
    noise_free: bool,
    fit: FitOptions,
) -> Vec<(std::collections::HashMap<String, String>, FitResult)> {
    let truth = read_table(&dir.join("truth.csv"));
    let opts = PipelineOptions {
        fits: vec![fit],
        ..PipelineOptions::default()
    };
    truth
        .into_iter()
        .map(|t| {
            let path = dir.join(&t["file"]);
            let mut curve = read_path(&path, &ReadOptions::default())
                .expect("synthetic curve reads")
                .remove(0);
            if noise_free {
                // Replace the measured force by the noise-free model force.
                let rows = read_table(&path);
                let mut it = rows.iter().map(|r| num(&r["force_true_N"]));
                for seg in &mut curve.segments {
                    for f in &mut seg.force {
                        *f = it.next().expect("same row count");
                    }
                }
            }
            let r = FitResult::from(run_curve(&curve, &opts).remove(0));
            (t, r)
        })
        .collect()
}

fn rel(a: Option<f64>, b: f64) -> f64 {
    (a.unwrap_or(f64::NAN) - b).abs() / b.abs()
}

#[test]
fn kvm_defaults_recover_eapp_eu_eta_and_contact_point() {
    let Some(dir) = shared("kvm_defaults_recover", "synth") else {
        return;
    };
    let results = fit_all(&dir, false, FitOptions::for_model(ModelKind::Kvm));
    assert_eq!(results.len(), 100);
    let failed: Vec<_> = results
        .iter()
        .filter(|(_, r)| !r.is_ok())
        .map(|(t, r)| (&t["file"], &r.reason))
        .collect();
    assert!(failed.is_empty(), "failed fits: {failed:?}");
    let col =
        |f: &dyn Fn(&std::collections::HashMap<String, String>, &FitResult) -> f64| -> Vec<f64> {
            results.iter().map(|(t, r)| f(t, r)).collect()
        };
    let eapp = col(&|t, r| rel(r.Eapp_Pa, num(&t["Eapp"])));
    let eu = col(&|t, r| rel(r.Eu_Pa, num(&t["Eu"])));
    let eta = col(&|t, r| rel(r.eta_Pa_s, num(&t["eta"])));
    let cp =
        col(&|t, r| (r.contact_point_m.unwrap_or(f64::NAN) - num(&t["contact_point"])).abs() * 1e9);
    let coverage = |f: &dyn Fn(&std::collections::HashMap<String, String>, &FitResult) -> bool| {
        results.iter().filter(|(t, r)| f(t, r)).count() as f64 / results.len() as f64
    };
    let within = |v: Option<f64>, se: Option<f64>, truth: f64| {
        (v.unwrap_or(f64::NAN) - truth).abs() <= 2.0 * se.unwrap_or(f64::NAN)
    };
    let cov_eapp = coverage(&|t, r| within(r.Eapp_Pa, r.Eapp_Pa_stderr, num(&t["Eapp"])));
    let cov_eu = coverage(&|t, r| within(r.Eu_Pa, r.Eu_Pa_stderr, num(&t["Eu"])));
    let cov_eta = coverage(&|t, r| within(r.eta_Pa_s, r.eta_Pa_s_stderr, num(&t["eta"])));
    println!(
        "synthetic KVM recovery (n=100): median |rel err| Eapp {:.4} Eu {:.4} eta {:.4}; median |cp err| {:.2} nm; \
         coverage(2 se) Eapp {cov_eapp:.2} Eu {cov_eu:.2} eta {cov_eta:.2}",
        median(&eapp),
        median(&eu),
        median(&eta),
        median(&cp)
    );
    assert!(
        median(&eapp) <= 0.005,
        "Eapp median rel err {}",
        median(&eapp)
    );
    assert!(median(&eu) <= 0.025, "Eu median rel err {}", median(&eu));
    assert!(median(&eta) <= 0.10, "eta median rel err {}", median(&eta));
    assert!(
        median(&cp) <= 3.0,
        "contact point median err {} nm",
        median(&cp)
    );
    assert!(
        cov_eapp >= 0.90 && cov_eu >= 0.90 && cov_eta >= 0.85,
        "stderr coverage {cov_eapp} {cov_eu} {cov_eta}"
    );
    // Every fit that ends on a λ bound says so.
    for (t, r) in &results {
        let s = r.lambda_s.unwrap_or(f64::NAN) / r.t_ind_s.unwrap_or(f64::NAN);
        let near =
            (s / 0.2).ln().abs() < 0.005 * 50f64.ln() || (s / 10.0).ln().abs() < 0.005 * 50f64.ln();
        let flagged = r
            .flags
            .split(';')
            .any(|f| f == "lambda_at_lower_bound" || f == "lambda_at_upper_bound");
        assert_eq!(
            near, flagged,
            "{}: lambda/t_ind {s} flags {:?}",
            t["file"], r.flags
        );
    }
}

#[test]
fn noise_free_curves_recovered_to_a_tenth_of_a_percent() {
    let Some(dir) = shared("noise_free_recovered", "synth") else {
        return;
    };
    // η from the approach (the model is exact on clean curves; the jump
    // estimator's straight lines are an approximation).
    let fit = FitOptions {
        eta_mode: EtaMode::Fit,
        ..FitOptions::for_model(ModelKind::Kvm)
    };
    let results = fit_all(&dir, true, fit);
    let mut worst = (0.0f64, String::new());
    let mut within = [0usize; 4];
    for (t, r) in &results {
        assert!(r.is_ok(), "{}: {}", t["file"], r.reason);
        // The robust outputs on every curve.
        for (name, v, truth) in [
            ("Eapp", r.Eapp_Pa, num(&t["Eapp"])),
            ("Eu", r.Eu_Pa, num(&t["Eu"])),
        ] {
            let e = rel(v, truth);
            if e > worst.0 {
                worst = (e, format!("{} {name}", t["file"]));
            }
        }
        let cp = (r.contact_point_m.unwrap_or(f64::NAN) - num(&t["contact_point"])).abs();
        // 0.5 nm: 0.05 % of a typical indentation; the optimiser may stop at
        // a kink of the profile (a data point entering contact) next to it.
        assert!(cp < 0.5e-9, "{}: contact point off by {cp:e} m", t["file"]);
        // η, E0, E1, λ: counted (a few curves sit in the flat E0/E1/λ valley).
        for (i, (v, truth)) in [
            (r.eta_Pa_s, num(&t["eta"])),
            (r.E0_Pa, num(&t["E0"])),
            (r.E1_Pa, num(&t["E1"])),
            (r.lambda_s, num(&t["lambda"])),
        ]
        .into_iter()
        .enumerate()
        {
            if rel(v, truth) <= 1e-3 || (v.unwrap_or(f64::NAN) - truth).abs() < 1e-3 {
                within[i] += 1;
            }
        }
    }
    println!(
        "noise-free (eta=fit): worst Eapp/Eu relative error {:.2e} ({}); within 0.1 %: eta {} E0 {} E1 {} lambda {} of {}",
        worst.0,
        worst.1,
        within[0],
        within[1],
        within[2],
        within[3],
        results.len()
    );
    assert!(
        worst.0 <= 1e-3,
        "worst relative error {} at {}",
        worst.0,
        worst.1
    );
    assert!(
        within.iter().all(|&w| w * 100 >= 85 * results.len()),
        "{within:?}"
    );
}
