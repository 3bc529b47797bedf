//! Criterion benchmarks of the readers, bytes already in memory (what
//! `afmfit fit` does per file after reading it): afmfit's CSV (a seeded
//! synthetic curve written by `afmfit::synth::write_csv`, ~1,000 + 1,000
//! samples), the shipped JPK curve and the shipped HDF5 export
//! (`tests/data/`), and the NanoScope force volumes of the shared data
//! (`../shared/data/formats/`: `nanoscopepy_FV.spm`, 32 × 32 curves of
//! 1,024 + 1,024 int16 samples, NanoScope 8.x;
//! `pyfmreader_..._Egel2.0_00023.spm`, 16 × 16 curves of int32 counts ×
//! 256, 9.20), left out with a printed note when that directory is
//! absent. Single curves decode on one thread, the NanoScope maps on all
//! cores (rayon, as in `afmfit fit`). Throughput in bytes, so the report
//! reads as MB/s. Run one case with e.g. `cargo bench --bench read -- csv`
//! or `-- nanoscope`.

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
    let mut files = vec![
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
    let formats = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/formats");
    for (label, file) in [
        ("nanoscope_fv", "nanoscopepy_FV.spm"),
        ("nanoscope_fv_9.20", "pyfmreader_20200903_Egel2.0_00023.spm"),
    ] {
        match std::fs::read(formats.join(file)) {
            Ok(bytes) => files.push((label, file.to_string(), bytes)),
            Err(e) => eprintln!(
                "read bench: {label} left out: {}: {e}",
                formats.join(file).display()
            ),
        }
    }
    let opts = ReadOptions::default();
    let mut g = c.benchmark_group("read");
    for (label, name, bytes) in &files {
        let curves = read_bytes(name, bytes, &opts).expect("reads");
        let samples: usize = curves[0].segments.iter().map(|s| s.len()).sum();
        let what = if curves.len() > 1 {
            format!("{}curves_{samples}samples", curves.len())
        } else {
            format!("{samples}samples")
        };
        g.throughput(Throughput::Bytes(bytes.len() as u64));
        g.bench_function(format!("{label}_{what}_{}B", bytes.len()), |b| {
            b.iter(|| read_bytes(name, bytes, &opts))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_read);
criterion_main!(benches);
