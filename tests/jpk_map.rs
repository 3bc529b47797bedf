//! The synthetic JPK force-map writer (`afmfit::synth_jpk`) against the
//! JPK reader: a small map is written, read back, and every curve, grid
//! position, calibration and sample compared with what was written; the
//! curves fit; and, when the nanite venv (`.venv-nanite`,
//! `scripts/nanite/setup.sh`) is there, afmformats reads the same values.

use afmfit::curve::{Curve, SegmentKind};
use afmfit::formats::{read_path, ReadOptions};
use afmfit::synth_jpk::{map_curve, write_map, MapSpec};
use std::path::{Path, PathBuf};
use std::process::Command;

fn small_spec() -> MapSpec {
    MapSpec {
        grid: (3, 2),
        points: 200,
        seed: 7,
        ..MapSpec::default()
    }
}

/// Writes `spec` to a file in `dir`; returns its path.
fn write(dir: &Path, spec: &MapSpec) -> PathBuf {
    let path = dir.join("synth.jpk-force-map");
    let file = std::fs::File::create(&path).unwrap();
    let summary = write_map(spec, std::io::BufWriter::new(file)).unwrap();
    assert_eq!(summary.curves, spec.curves());
    path
}

#[test]
fn reader_returns_what_the_writer_wrote() {
    let spec = small_spec();
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), &spec);
    let curves = read_path(&path, &ReadOptions::default()).unwrap();
    assert_eq!(curves.len() as u64, spec.curves());
    let mut seen = std::collections::HashSet::new();
    for (n, c) in curves.iter().enumerate() {
        let w = map_curve(&spec, n as u64).unwrap();
        assert_eq!(c.index, n);
        assert_eq!(c.meta.grid_index, Some(w.grid_index), "curve {n}");
        assert!(seen.insert(w.grid_index), "grid index repeated");
        assert_eq!(c.meta.position_x, Some(w.position.0));
        assert_eq!(c.meta.position_y, Some(w.position.1));
        assert_eq!(c.meta.spring_constant, Some(spec.spring_constant));
        assert_eq!(c.meta.sensitivity, Some(spec.sensitivity));
        let rate = c.meta.sampling_rate.unwrap();
        assert!((rate - spec.sampling_rate()).abs() < 1e-9 * rate);
        let v = c.meta.speed_approach.unwrap();
        assert!((v - spec.velocity).abs() < 1e-12 * v);
        assert_eq!(c.meta.format.as_deref(), Some("jpk-force-map"));
        assert_eq!(c.segments.len(), 2);
        for (seg, ws) in c.segments.iter().zip(&w.segments) {
            assert_eq!(seg.kind, ws.kind);
            assert_eq!(seg.len(), spec.points);
            let [defl, measured, piezo] = &ws.channels[..] else {
                panic!("three channels written");
            };
            // Bit for bit: the reader's conversion is the written chain.
            assert_eq!(seg.force, defl.decoded(), "curve {n} force");
            assert_eq!(seg.height_measured, measured.decoded());
            assert_eq!(seg.height_piezo, piezo.decoded());
        }
        let retract = c.segment(SegmentKind::Retract).unwrap();
        assert!((retract.time[0] - spec.segment_duration).abs() < 1e-12);
    }
    // Every pixel of the grid is there once.
    assert_eq!(seen.len() as u64, spec.curves());
}

#[test]
fn written_values_are_the_synthetic_curve_quantised() {
    // Encoding round trip: decoded force within one encoder step of the
    // synthetic force; the measured height minus the contact height is the
    // synthetic height (tip position - force/k) within 1 pm.
    let spec = small_spec();
    let w = map_curve(&spec, 2).unwrap();
    let curve = afmfit::synth::synthesize(
        &w.params,
        spec.seed ^ 2u64.wrapping_mul(0xA076_1D64_78BD_642F),
    );
    let approach = curve.segment(SegmentKind::Approach).unwrap();
    let n = approach.len();
    let defl = &w.segments[0].channels[0];
    let force = defl.decoded();
    let step: f64 = defl.steps.iter().map(|s| s.0.abs()).product();
    for (i, f) in force.iter().enumerate() {
        let truth = approach.force[n - spec.points + i];
        assert!((f - truth).abs() <= step, "{f} vs {truth}");
    }
    let measured = w.segments[0].channels[1].decoded();
    let h_last = approach.height_measured[n - 1];
    assert!((measured[spec.points - 1] - w.contact_height - h_last).abs() < 1e-12);
    // The approach ends at the force trigger.
    assert!(force[spec.points - 1] >= w.params.max_force - 1e-12);
}

#[test]
fn map_curves_fit() {
    let spec = small_spec();
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), &spec);
    let curves: Vec<Curve> = read_path(&path, &ReadOptions::default()).unwrap();
    let opts = afmfit::pipeline::PipelineOptions {
        fits: vec![
            afmfit::fit::FitOptions::for_model(afmfit::models::ModelKind::Kvm),
            afmfit::fit::FitOptions::for_model(afmfit::models::ModelKind::HertzPara),
        ],
        ..afmfit::pipeline::PipelineOptions::default()
    };
    for (n, c) in curves.iter().enumerate() {
        let w = map_curve(&spec, n as u64).unwrap();
        let results = afmfit::pipeline::run_curve(c, &opts);
        assert!(results.iter().all(|r| r.is_ok()), "curve {n}");
        let eapp = results[0].modulus_pa().unwrap();
        let truth = afmfit::synth_jpk::true_apparent_modulus(&w);
        assert!(
            (eapp / truth - 1.0).abs() < 0.25,
            "curve {n}: Eapp {eapp} vs true {truth}"
        );
    }
}

#[test]
fn afmformats_reads_the_same_values() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = root.join(".venv-nanite/bin/python");
    if !python.exists() {
        afmfit::testing::skip(
            "jpk_map::afmformats_reads_the_same_values",
            "no nanite venv (.venv-nanite; `bash scripts/nanite/setup.sh` makes it)",
        );
        return;
    }
    let spec = small_spec();
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), &spec);
    let dump = dir.path().join("afmformats.json");
    let out = Command::new(&python)
        .arg(root.join("scripts/nanite/bench_read_nanite.py"))
        .arg("dump")
        .arg(&path)
        .arg(&dump)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: serde_json::Value = serde_json::from_slice(&std::fs::read(&dump).unwrap()).unwrap();
    let theirs = theirs["curves"].as_array().unwrap();
    let ours = read_path(&path, &ReadOptions::default()).unwrap();
    assert_eq!(theirs.len(), ours.len());
    let floats = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    for (c, t) in ours.iter().zip(theirs) {
        assert_eq!(t["enum"].as_u64(), Some(c.index as u64));
        let (gx, gy) = c.meta.grid_index.unwrap();
        assert_eq!(t["grid index x"].as_u64(), Some(u64::from(gx)));
        assert_eq!(t["grid index y"].as_u64(), Some(u64::from(gy)));
        assert_eq!(t["spring constant"].as_f64(), c.meta.spring_constant);
        assert_eq!(t["sensitivity"].as_f64(), c.meta.sensitivity);
        assert_eq!(t["position x"].as_f64(), c.meta.position_x);
        assert_eq!(t["position y"].as_f64(), c.meta.position_y);
        assert_eq!(t["speed approach"].as_f64(), c.meta.speed_approach);
        let segs = t["segments"].as_array().unwrap();
        assert_eq!(segs.len(), c.segments.len());
        for (s, ts) in c.segments.iter().zip(segs) {
            assert_eq!(floats(&ts["force"]), s.force, "curve {}", c.index);
            assert_eq!(floats(&ts["height (measured)"]), s.height_measured);
            assert_eq!(floats(&ts["height (piezo)"]), s.height_piezo);
            assert_eq!(floats(&ts["time"]), s.time);
        }
    }
}

/// A JPK map in which one curve's force channel is damaged (cut short):
/// `afmfit fit` writes a `read_error` row for that curve, with its index,
/// and every other curve's row is identical to the undamaged map's.
#[test]
fn a_damaged_curve_costs_only_itself() {
    use std::io::{Read, Write};
    let spec = MapSpec {
        grid: (4, 3),
        points: 300,
        seed: 11,
        ..MapSpec::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let good = write(dir.path(), &spec);
    // Rewrite the archive with curve 5's approach force data cut to 10 bytes.
    let damaged_index = 5usize;
    let bad = dir.path().join("damaged.jpk-force-map");
    {
        let mut zin = zip::ZipArchive::new(std::fs::File::open(&good).unwrap()).unwrap();
        let mut zout = zip::ZipWriter::new(std::fs::File::create(&bad).unwrap());
        let target = format!("index/{damaged_index}/segments/0/channels/vDeflection.dat");
        let mut hit = false;
        for i in 0..zin.len() {
            let mut entry = zin.by_index(i).unwrap();
            let name = entry.name().to_string();
            let mut data = Vec::new();
            entry.read_to_end(&mut data).unwrap();
            if name == target {
                data.truncate(10);
                hit = true;
            }
            let opts: zip::write::SimpleFileOptions = zip::write::SimpleFileOptions::default()
                .compression_method(zip::CompressionMethod::Stored);
            zout.start_file(name, opts).unwrap();
            zout.write_all(&data).unwrap();
        }
        zout.finish().unwrap();
        assert!(hit, "{target} not in the archive");
    }
    let fit = |path: &Path| -> (bool, Vec<csv::StringRecord>, csv::StringRecord) {
        let out = Command::new(env!("CARGO_BIN_EXE_afmfit"))
            .arg("fit")
            .arg(path)
            .args(["-m", "hertz_para", "-m", "kvm", "-q"])
            .output()
            .unwrap();
        let mut rdr = csv::Reader::from_reader(&out.stdout[..]);
        let head = rdr.headers().unwrap().clone();
        (
            out.status.success(),
            rdr.records().map(|r| r.unwrap()).collect(),
            head,
        )
    };
    let (good_ok, good_rows, head) = fit(&good);
    let (bad_ok, bad_rows, _) = fit(&bad);
    assert!(good_ok, "the undamaged map fits");
    assert!(!bad_ok, "a damaged curve makes the exit code non-zero");
    let n = spec.curves() as usize * 2;
    assert_eq!(good_rows.len(), n);
    assert_eq!(
        bad_rows.len(),
        n,
        "one row per curve and model, damaged or not"
    );
    let col = |k: &str| head.iter().position(|h| h == k).unwrap();
    let (curve, status, reason) = (col("curve"), col("status"), col("reason"));
    let skip = [col("source"), col("fit_time_s")];
    for (g, b) in good_rows.iter().zip(&bad_rows) {
        assert_eq!(g.get(curve), b.get(curve), "rows in curve order");
        if b.get(curve) == Some(&damaged_index.to_string()) {
            assert_eq!(b.get(status), Some("read_error"));
            let why = b.get(reason).unwrap();
            assert!(why.contains("damaged.jpk-force-map"), "{why}");
            continue;
        }
        assert_eq!(g.get(status), Some("ok"), "{g:?}");
        for (k, (x, y)) in g.iter().zip(b.iter()).enumerate() {
            if !skip.contains(&k) {
                assert_eq!(x, y, "column {} of curve {:?}", &head[k], g.get(curve));
            }
        }
    }
}
