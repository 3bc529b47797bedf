use afmfit::fit::{fit, EtaMode, FitOptions};
use afmfit::models::ModelKind;
use afmfit::preprocess::{preprocess, PreprocessOptions};
use afmfit::synth::{synthesize, SynthParams};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let points: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let model = args.get(2).map(|s| s.as_str()).unwrap_or("kvm");
    let iters: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(2000);
    let base = SynthParams::default();
    let distance = 0.85e-6;
    let p = SynthParams {
        velocity: distance * base.sampling_rate / points as f64,
        lambda: 0.5 * 0.55e-6 / (distance * base.sampling_rate / points as f64),
        ..base
    };
    let set: Vec<_> = (0..8)
        .filter_map(|s| preprocess(&synthesize(&p, s), &PreprocessOptions::default()).ok())
        .collect();
    let m = match model {
        "hertz" => ModelKind::HertzPara,
        "ding" => ModelKind::Ding,
        _ => ModelKind::Kvm,
    };
    // `kvm-fit`: η fitted from the approach (`--eta fit`) instead of the
    // default jump estimate.
    let opts = FitOptions {
        eta_mode: if model == "kvm-fit" {
            EtaMode::Fit
        } else {
            FitOptions::for_model(m).eta_mode
        },
        ..FitOptions::for_model(m)
    };
    let t = std::time::Instant::now();
    let mut ev = 0usize;
    for i in 0..iters {
        let r = fit(&set[i % set.len()], &opts);
        ev += r.evaluations;
    }
    let dt = t.elapsed().as_secs_f64() / iters as f64;
    println!(
        "{model} {points}: {:.1} us/fit, {:.1} evals, n_app {}",
        dt * 1e6,
        ev as f64 / iters as f64,
        set[0].approach.len()
    );
}
