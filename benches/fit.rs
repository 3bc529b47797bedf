//! Criterion benchmarks of the fitting core, single thread, fit only (the
//! curve is preprocessed once outside the timed loop).
//!
//! Workloads: seeded synthetic KVM curves generated at run time
//! (`afmfit::synth`), ~250-point approaches (10 µm/s at 2 kHz, like the
//! shared synthetic set) and 2,000-point approaches (1.25 µm/s at 2 kHz... see
//! `long_params`). Every fit includes its contact evidence
//! (`fit::contact_evidence`); `no_contact/*` fits pure-noise curves
//! (`synth::pure_noise`, 1,000 points), the case it turns into
//! `no_contact`. Run one case with e.g. `cargo bench --bench fit -- kvm/250`.

use afmfit::fit::{fit, FitOptions};
use afmfit::models::ModelKind;
use afmfit::preprocess::{preprocess, Indentation, PreprocessOptions};
use afmfit::synth::{pure_noise, synthesize, SynthParams};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

fn curves(params: &SynthParams, n: u64) -> Vec<Indentation> {
    (0..n)
        .filter_map(|seed| {
            preprocess(&synthesize(params, seed), &PreprocessOptions::default()).ok()
        })
        .collect()
}

/// Parameters giving about `points` approach points in all.
fn params_for(points: usize) -> SynthParams {
    let base = SynthParams::default();
    // ~0.55 µm indentation + 0.3 µm baseline at 2 kHz: v = distance·f/points.
    let distance = 0.85e-6;
    SynthParams {
        velocity: distance * base.sampling_rate / points as f64,
        lambda: 0.5 * 0.55e-6 / (distance * base.sampling_rate / points as f64),
        ..base
    }
}

fn bench_fits(c: &mut Criterion) {
    for points in [250usize, 2000] {
        let set = curves(&params_for(points), 8);
        let n_app: usize = set.iter().map(|i| i.approach.len()).sum::<usize>() / set.len();
        for (name, model) in [
            ("hertz", ModelKind::HertzPara),
            ("ding", ModelKind::Ding),
            ("kvm", ModelKind::Kvm),
        ] {
            let mut g = c.benchmark_group(name);
            g.throughput(Throughput::Elements(1));
            let opts = FitOptions::for_model(model);
            g.bench_with_input(
                BenchmarkId::new(format!("{n_app}pt"), points),
                &set,
                |b, set| {
                    let mut i = 0;
                    b.iter(|| {
                        i = (i + 1) % set.len();
                        fit(&set[i], &opts)
                    })
                },
            );
            g.finish();
        }
    }
}

/// Curves without contact: what judging them costs (issue 17).
fn bench_no_contact(c: &mut Criterion) {
    let set: Vec<Indentation> = (1..=8)
        .filter_map(|seed| preprocess(&pure_noise(seed), &PreprocessOptions::default()).ok())
        .collect();
    let mut g = c.benchmark_group("no_contact");
    g.throughput(Throughput::Elements(1));
    for (name, model) in [("hertz", ModelKind::HertzPara), ("kvm", ModelKind::Kvm)] {
        let opts = FitOptions::for_model(model);
        g.bench_with_input(BenchmarkId::new(name, 1000), &set, |b, set| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % set.len();
                fit(&set[i], &opts)
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = bench_fits, bench_no_contact
}
criterion_main!(benches);
