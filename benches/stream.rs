//! Criterion benchmarks of the streaming path, per message or curve, single
//! thread: decoding a 2,000-sample segment (JSON, CBOR typed arrays),
//! preprocessing a curve of 1,000 + 1,000 samples, the whole pipeline on
//! it (KVM and Hertz), and encoding the fit message.
//! Run one case with e.g. `cargo bench --bench stream -- decode`.

use afmfit::curve::Curve;
use afmfit::pipeline::{run_curve_keep, PipelineOptions};
use afmfit::preprocess::{preprocess, PreprocessOptions};
use afmfit::synth::{synthesize, SynthParams};
use afmfit::view::model::HeldFitted;
use afmfit::wire::{FitMsg, FittedCurveMsg, SegmentMsg, Stage, WireEncoding, SCHEMA_VERSION};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

/// A synthetic curve with about `points` approach samples.
fn curve(points: usize, seed: u64) -> Curve {
    let mut p = SynthParams::varied(seed);
    let n0 = synthesize(&p, seed).segments[0].len().max(1);
    p.sampling_rate *= points as f64 / n0 as f64;
    synthesize(&p, seed)
}

fn bench_wire(c: &mut Criterion) {
    let seg = SegmentMsg::from_curve(&curve(2000, 1), "bench", "c", 0).remove(0);
    let mut g = c.benchmark_group("decode");
    g.throughput(Throughput::Elements(1));
    for enc in [WireEncoding::Cbor, WireEncoding::Json] {
        let bytes = seg.encode(enc);
        g.bench_function(
            format!("{}_{}samples_{}B", enc.mcap(), seg.len(), bytes.len()),
            |b| b.iter(|| SegmentMsg::decode(&bytes, enc)),
        );
    }
    g.finish();
    let mut g = c.benchmark_group("encode");
    g.bench_function(format!("cbor_{}samples", seg.len()), |b| {
        b.iter(|| seg.encode(WireEncoding::Cbor))
    });
    g.finish();
}

fn bench_pipeline(c: &mut Criterion) {
    let curves: Vec<Curve> = (1..=8).map(|s| curve(1000, s)).collect();
    let opts = PipelineOptions {
        fits: vec![
            afmfit::fit::FitOptions::for_model(afmfit::models::ModelKind::Kvm),
            afmfit::fit::FitOptions::for_model(afmfit::models::ModelKind::HertzPara),
        ],
        ..PipelineOptions::default()
    };
    let mut g = c.benchmark_group("curve_1000+1000");
    g.throughput(Throughput::Elements(1));
    let mut i = 0;
    g.bench_function("preprocess", |b| {
        b.iter(|| {
            i = (i + 1) % curves.len();
            preprocess(&curves[i], &PreprocessOptions::default())
        })
    });
    g.bench_function("pipeline_kvm_hertz", |b| {
        b.iter(|| {
            i = (i + 1) % curves.len();
            run_curve_keep(&curves[i], &opts)
        })
    });
    let result = run_curve_keep(&curves[0], &opts).results.remove(0);
    let msg = FitMsg {
        schema_version: SCHEMA_VERSION,
        fitter: "bench".into(),
        instrument: "bench".into(),
        curve_id: "c".into(),
        curve_index: 0,
        source: Some("synth".into()),
        grid_index: None,
        position_m: None,
        stage: Stage::Final,
        seq: 1,
        received_ns: 1,
        fitted_ns: 2,
        result: result.into(),
    };
    g.bench_function("fit_message_json", |b| b.iter(|| serde_json::to_vec(&msg)));
    g.finish();

    // What the live view's feed does with each message it receives
    // (src/view/feed.rs): a fit message decoded, a fitted-curve message
    // (100 points, the fitter's default) read for whom it is about.
    let fit_json = serde_json::to_vec(&msg).expect("a fit message serialises");
    let n = 100;
    let fitted = FittedCurveMsg {
        schema_version: SCHEMA_VERSION,
        instrument: "bench".into(),
        curve_id: "c".into(),
        curve_index: 0,
        model: "kvm".into(),
        stage: Stage::Final,
        indentation_m: (0..n).map(|i| -4.5e-7 + 1.37e-8 * f64::from(i)).collect(),
        force_N: (0..n)
            .map(|i| 2.1e-9 * (f64::from(i) / 99.0).powf(1.5) + 1.3e-11)
            .collect(),
        model_force_N: (0..n)
            .map(|i| 2.1e-9 * (f64::from(i) / 99.0).powf(1.5))
            .collect(),
    };
    let fitted_json = serde_json::to_vec(&fitted).expect("a fitted curve serialises");
    let mut g = c.benchmark_group("view_feed");
    g.throughput(Throughput::Elements(1));
    g.bench_function(format!("fit_message_decode_{}B", fit_json.len()), |b| {
        b.iter(|| serde_json::from_slice::<FitMsg>(&fit_json).expect("decodes"))
    });
    g.bench_function(format!("fitted_curve_about_{}B", fitted_json.len()), |b| {
        b.iter(|| HeldFitted::from_json(fitted_json.clone()).expect("decodes"))
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = bench_wire, bench_pipeline
}
criterion_main!(benches);
