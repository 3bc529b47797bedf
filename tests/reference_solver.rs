//! The fast separable solver reaches the same or a lower residual than the
//! reference Nelder-Mead over all parameters (model.md §6).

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
            let ratio = fast.chi2_N2.unwrap_or(f64::NAN) / slow.chi2_N2.unwrap_or(f64::NAN);
            assert!(
                ratio <= 1.0 + 1e-4,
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
