//! The fast separable solver against the reference Nelder-Mead over all
//! parameters (model.md §6): the same or a lower residual for the elastic
//! models and for KVM with η fixed; for KVM with η fitted, within 1e-3
//! (the Nelder-Mead polish of a flat valley, after the λ-basin probe).

use afmfit::fit::{fit, EtaMode, FitOptions, Solver};
use afmfit::models::ModelKind;
use afmfit::preprocess::{preprocess, PreprocessOptions};
use afmfit::synth::{synthesize, SynthParams};

#[test]
fn separable_never_worse_than_reference_nelder_mead() {
    let mut ratios = Vec::new();
    for seed in 0..12u64 {
        let curve = synthesize(&SynthParams::varied(seed), seed);
        let ind = preprocess(&curve, &PreprocessOptions::default()).expect("preprocesses");
        // η as the default `eta = jump` measures it, then fixed for both
        // solvers (the reference fits every parameter it is not given).
        let eta_jump = fit(&ind, &FitOptions::for_model(ModelKind::Kvm))
            .kvm()
            .map(|p| p.eta_pa_s.value);
        assert!(eta_jump.is_some(), "seed {seed}: no jump viscosity");
        for (model, eta_fixed) in [
            (ModelKind::HertzPara, None),
            (ModelKind::SneddonSpherApprox, None),
            (ModelKind::Ding, None),
            (ModelKind::Kvm, None),
            (ModelKind::Kvm, eta_jump),
        ] {
            let mut opts = FitOptions {
                eta_mode: EtaMode::Fit,
                ..FitOptions::for_model(model)
            };
            opts.fixed.eta = eta_fixed;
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
            assert_eq!(slow.solver, Some(Solver::NelderMead));
            assert!(
                slow.evaluations > 10,
                "{model} seed {seed}: the Nelder-Mead must actually search ({} evaluations)",
                slow.evaluations
            );
            let ratio = fast.chi2_n2.unwrap_or(f64::NAN) / slow.chi2_n2.unwrap_or(f64::NAN);
            let eta = if eta_fixed.is_some() {
                " (eta fixed)"
            } else {
                ""
            };
            println!("{model}{eta} seed {seed}: separable/Nelder-Mead chi2 {ratio:.8}");
            // The separable solver reaches the reference's optimum. KVM with
            // a free η: within 1e-3 (2e-4 at worst when measured; before the
            // λ-basin probe of fit::other_lambda_basin up to 3.9 % above,
            // in another λ basin; BENCHMARKS.md §3).
            let limit = if model == ModelKind::Kvm && eta_fixed.is_none() {
                1.0 + 1e-3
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
