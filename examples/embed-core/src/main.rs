//! A program that uses afmfit's fitting core alone, as an instrument's
//! control software or a language binding would: build a curve in memory,
//! run the pipeline, read typed results. Its dependency tree holds no
//! zenoh, tokio, plotters, mcap, zip, hdf5 or clap (`tests/core_only.rs`
//! checks it with `cargo tree`, and CI builds and runs this program).

use afmfit::fit::Params;
use afmfit::synth::{synthesize, SynthParams};
use afmfit::{run_curve, FitOptions, ModelKind, PipelineOptions};

fn main() {
    // A synthetic KVM curve with known parameters, in SI units.
    let truth = SynthParams::default();
    let curve = synthesize(&truth, 7);
    let opts = PipelineOptions {
        fits: vec![
            FitOptions::for_model(ModelKind::Kvm),
            FitOptions::for_model(ModelKind::HertzPara),
        ],
        ..PipelineOptions::default()
    };
    for r in run_curve(&curve, &opts) {
        let (eapp, e) = match r.params {
            Some(Params::Kvm(p)) => (p.eapp_pa.value, f64::NAN),
            Some(Params::Elastic { e_pa }) => (f64::NAN, e_pa.value),
            None => (f64::NAN, f64::NAN),
        };
        println!(
            "{:<10} {:<6} Eapp = {:>10.1} Pa  E = {:>10.1} Pa  r2 = {:.5}",
            r.model.key(),
            r.status.code(),
            eapp,
            e,
            r.r2.unwrap_or(f64::NAN)
        );
        if !r.is_ok() {
            std::process::exit(1);
        }
    }
}
