//! Criterion benchmarks of the readers, single thread, bytes already in
//! memory (what `afmfit fit` does per file after reading it): afmfit's CSV
//! (a seeded synthetic curve written by `afmfit::synth::write_csv`, ~1,000 +
//! 1,000 samples), the shipped JPK curve and the shipped HDF5 export
//! (`tests/data/`). Throughput in bytes, so the report reads as MB/s.
//! Run one case with e.g. `cargo bench --bench read -- csv`.

use afmfit::formats::{read_bytes, ReadOptions};
use afmfit::synth::{synthesize, write_csv, SynthParams};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn shipped(name: &str) -> Vec<u8> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn bench_read(c: &mut Criterion) {
    let mut p = SynthParams::varied(3);
    let n0 = synthesize(&p, 3).segments[0].len().max(1);
    p.sampling_rate *= 1000.0 / n0 as f64;
    let mut csv = Vec::new();
    write_csv(&mut csv, &p, &synthesize(&p, 3)).expect("in-memory write");
    let files = [
        ("csv", "synth.csv".to_string(), csv),
        (
            "jpk",
            "spot3.jpk-force".to_string(),
            shipped("fmt-jpk-fd_spot3-0192.jpk-force"),
        ),
        (
            "hdf5",
            "example.h5".to_string(),
            shipped("fmt-hdf5-fd_version_0.13.3.h5"),
        ),
    ];
    let opts = ReadOptions::default();
    let mut g = c.benchmark_group("read");
    for (label, name, bytes) in &files {
        let samples: usize = read_bytes(name, bytes, &opts).expect("reads")[0]
            .segments
            .iter()
            .map(|s| s.len())
            .sum();
        g.throughput(Throughput::Bytes(bytes.len() as u64));
        g.bench_function(format!("{label}_{samples}samples_{}B", bytes.len()), |b| {
            b.iter(|| read_bytes(name, bytes, &opts))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_read);
criterion_main!(benches);
