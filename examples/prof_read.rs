//! Times the batch's stages in one process, one thread, files already in
//! memory: `prof_read PASSES FILE...` parses every file PASSES times, then
//! runs the pipeline (preprocessing, KVM and Hertz fits, as
//! `afmfit fit -m kvm -m hertz_para`) on the parsed curves PASSES times,
//! and prints the fastest and the median pass of each stage (for perf, and
//! for comparing changes on a noisy machine).
use afmfit::curve::Curve;
use afmfit::fit::FitOptions;
use afmfit::formats::{read_bytes, ReadOptions};
use afmfit::models::ModelKind;
use afmfit::pipeline::{run_curve, PipelineOptions};

/// Fastest and median of `passes` runs of `f`, in s.
fn time(passes: usize, mut f: impl FnMut()) -> (f64, f64) {
    let mut times: Vec<f64> = (0..passes.max(1))
        .map(|_| {
            let t = std::time::Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    (times[0], times[times.len() / 2])
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let passes: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let files: Vec<(String, Vec<u8>)> = args[2..]
        .iter()
        .map(|p| (p.clone(), std::fs::read(p).expect("readable file")))
        .collect();
    let bytes: usize = files.iter().map(|f| f.1.len()).sum();
    let opts = ReadOptions::default();
    let parse_all = || -> Vec<Curve> {
        files
            .iter()
            .flat_map(|(name, b)| read_bytes(name, b, &opts).expect("parses"))
            .collect()
    };
    let (best, median) = time(passes, || {
        std::hint::black_box(parse_all());
    });
    let curves = parse_all();
    let points: usize = curves
        .iter()
        .flat_map(|c| &c.segments)
        .map(|s| s.len())
        .sum();
    println!(
        "parse: {} files, {:.2} MB, {points} points: best {:.3} ms ({:.0} MB/s), median {:.3} ms",
        files.len(),
        bytes as f64 / 1e6,
        best * 1e3,
        bytes as f64 / best / 1e6,
        median * 1e3,
    );
    let pipeline = PipelineOptions {
        fits: vec![
            FitOptions::for_model(ModelKind::Kvm),
            FitOptions::for_model(ModelKind::HertzPara),
        ],
        ..PipelineOptions::default()
    };
    let (best, median) = time(passes, || {
        for c in &curves {
            std::hint::black_box(run_curve(c, &pipeline));
        }
    });
    println!(
        "pipeline (preprocess, kvm, hertz_para): {} curves: best {:.3} ms ({:.1} us per curve), median {:.3} ms",
        curves.len(),
        best * 1e3,
        best * 1e6 / curves.len().max(1) as f64,
        median * 1e3,
    );
}
