//! The fast separable solver against the reference Nelder-Mead over all
//! parameters (model.md §6): the same or a lower residual for the elastic
//! models; for KVM with η fitted, within a bound (a known shortfall).

use afmfit::fit::{fit, EtaMode, FitOptions, Solver};
use afmfit::models::ModelKind;
use afmfit::preprocess::{preprocess, PreprocessOptions};
use afmfit::synth::{synthesize, SynthParams};

#[test]
fn separable_never_worse_than_reference_nelder_mead() {
    let mut ratios = Vec::new();
    for seed in 0..6u64 {
        let curve = synthesize(&SynthParams::varied(seed), seed);
        let ind = preprocess(&curve, &PreprocessOptions::default()).expect("preprocesses");
        for model in [
            ModelKind::HertzPara,
            ModelKind::SneddonSpherApprox,
            ModelKind::Ding,
            ModelKind::Kvm,
        ] {
            let opts = FitOptions {
                eta_mode: EtaMode::Fit,
                ..FitOptions::for_model(model)
            };
            let fast = fit(&ind, &opts);
            let slow = fit(
                &ind,
                &FitOptions {
                    solver: Solver::NelderMead,
                    ..opts.clone()
                },
            );
            assert!(
                fast.is_ok() && slow.is_ok(),
                "{model} seed {seed}: {} / {}",
                fast.reason,
                slow.reason
            );
            assert_eq!(slow.solver, "nelder_mead");
            assert!(
                slow.evaluations > 10,
                "{model} seed {seed}: the Nelder-Mead must actually search ({} evaluations)",
                slow.evaluations
            );
            let ratio = fast.chi2_N2.unwrap_or(f64::NAN) / slow.chi2_N2.unwrap_or(f64::NAN);
            println!("{model} seed {seed}: separable/Nelder-Mead chi2 {ratio:.8}");
            // Elastic: the separable solver reaches the reference's optimum.
            // KVM with a free η: a known shortfall of the separable search
            // (up to 3.9 % above the reference on 2 of these 6 curves, where
            // the reference finds another (λ, η) basin; BENCHMARKS.md §3);
            // bounded here so that it cannot grow unnoticed.
            let limit = if model == ModelKind::Kvm {
                1.05
            } else {
                1.0 + 1e-4
            };
            assert!(
                ratio <= limit,
                "{model} seed {seed}: separable chi2 / Nelder-Mead chi2 = {ratio}"
            );
            ratios.push(ratio);
        }
    }
    let worst = ratios.iter().copied().fold(0.0f64, f64::max);
    println!(
        "separable/Nelder-Mead chi2 over {} fits: worst {worst:.8}",
        ratios.len()
    );
}
