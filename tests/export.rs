//! `afmfit export` (issue 17): files of every kind become the plain CSV
//! `afmfit fit` reads, and fitting the export gives the fits of the
//! original; two readers compared through it.

use super::util::{afmfit, shared, shipped};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Runs `afmfit ARGS`, asserts success, returns stdout.
fn run_ok(args: &[&std::ffi::OsStr]) -> String {
    super::util::stdout_ok(afmfit().args(args))
}

/// `afmfit fit PATH -m hertz_para -q` as rows keyed by (file name of the
/// curve, curve index), each the fields but `source`, `curve` and the
/// fit's wall time. An exported file `x.spm_03.csv` is keyed as curve 3
/// of `x.spm`, so the original and its export share keys.
fn fits(path: &Path, exported: bool) -> BTreeMap<(String, usize), Vec<String>> {
    let out = run_ok(&[
        "fit".as_ref(),
        path.as_os_str(),
        "-m".as_ref(),
        "hertz_para".as_ref(),
        "-q".as_ref(),
    ]);
    let mut rdr = csv::Reader::from_reader(out.as_bytes());
    let headers = rdr.headers().expect("header").clone();
    let skip = ["source", "curve", "fit_time_s"];
    let mut rows = BTreeMap::new();
    for r in rdr.records() {
        let r = r.expect("row");
        let file = Path::new(&r[0])
            .file_name()
            .unwrap()
            .to_string_lossy()
            .to_string();
        let key = match file.strip_suffix(".csv").and_then(|f| f.rsplit_once('_')) {
            Some((base, index)) if exported && index.parse::<usize>().is_ok() => {
                (base.to_string(), index.parse().unwrap())
            }
            _ => (file, r[1].parse().unwrap()),
        };
        let fields = headers
            .iter()
            .zip(r.iter())
            .filter(|(h, _)| !skip.contains(h))
            .map(|(h, v)| format!("{h}={v}"))
            .collect();
        rows.insert(key, fields);
    }
    rows
}

/// Shipped files of four readers (JPK, NanoScope, Optics11, CSV), and the
/// shared JPK map with modulation segments and the NanoScope ramp script
/// with modulations: exported, the export read by `afmfit info` and
/// fitted by `afmfit fit` gives every fit of the original, field for
/// field.
#[test]
fn fitting_the_export_gives_the_fits_of_the_original() {
    let dir = tempfile::tempdir().unwrap();
    let mut files: Vec<PathBuf> = vec![
        shipped("fmt-jpk-fd_spot3-0192.jpk-force"),
        shipped("nanoscopepy_Force.spm"),
        shipped("softmech_optics11_new_new.txt"),
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/data/synth_001.csv"),
    ];
    if let Some(formats) = shared(
        "fitting_the_export_gives_the_fits_of_the_original",
        "formats",
    ) {
        files.push(formats.join("pyfmreader_map-data-2021.11.05-17.37.44.432.jpk-force-map"));
        files.push(formats.join("nanoscopepy_ScriptModulation.spm"));
    }
    for (i, file) in files.iter().enumerate() {
        // One directory per file: `afmfit fit DIR` then reads its export alone.
        let out = dir.path().join(i.to_string());
        let said = run_ok(&[
            "export".as_ref(),
            file.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ]);
        assert!(said.contains("curve(s) ->"), "{said}");
        let original = fits(file, false);
        let exported = fits(&out, true);
        assert!(!original.is_empty(), "{}", file.display());
        assert_eq!(original, exported, "{}", file.display());
    }
    let Some(map_dir) = files
        .iter()
        .position(|f| f.to_string_lossy().ends_with(".jpk-force-map"))
    else {
        return;
    };
    // 16 curves: names padded to two digits; info shows the named
    // segments of the export as of the original.
    let map_out = dir.path().join(map_dir.to_string());
    let first = map_out.join("pyfmreader_map-data-2021.11.05-17.37.44.432.jpk-force-map_00.csv");
    assert!(map_out
        .join("pyfmreader_map-data-2021.11.05-17.37.44.432.jpk-force-map_15.csv")
        .is_file());
    let info = run_ok(&["info".as_ref(), first.as_os_str()]);
    assert!(
        info.contains("pause 1024, modulation 2000 (pause, 300 Hz, 15 nm), modulation 2000 (pause, 3 Hz, 15 nm)"),
        "{info}"
    );
    let original = run_ok(&["info".as_ref(), files[map_dir].as_os_str()]);
    assert!(
        original.contains("modulation 4000 (pause, 100 Hz, 15 nm)"),
        "{original}"
    );
}

/// Two readers, one curve: afmformats wrote the same CellHesion curve as
/// HDF5 (shipped, 7,796 samples, 0-3.8975 s) and as `.tab` (shared real
/// data, a window of it: 4,028 samples, 1.125-3.1385 s). Exported and read
/// back, every sample of the tab reader's view is the HDF5 reader's sample
/// of the same time (2 kHz: same index), in the same segment kind, to the
/// tab's 8 significant digits, and the metadata agree exactly. The new
/// formats of `../shared/data/formats` have no such pair (each file there
/// is the only copy of its data).
#[test]
fn two_readers_of_one_curve_agree_through_the_export() {
    let Some(real) = shared("two_readers_of_one_curve_agree_through_the_export", "real") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let read_back = |file: &Path, sub: &str| {
        let out = dir.path().join(sub);
        run_ok(&[
            "export".as_ref(),
            file.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ]);
        let csv = std::fs::read_dir(&out)
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path();
        let bytes = std::fs::read(&csv).unwrap();
        afmfit::formats::csv::read("x.csv", &bytes, &Default::default())
            .unwrap()
            .remove(0)
    };
    let h5 = read_back(&shipped("fmt-hdf5-fd_version_0.13.3.h5"), "h5");
    let tab = read_back(&real.join("fmt-tab-fd_version_0.13.3.tab"), "tab");
    let rate = h5.meta.sampling_rate.unwrap();
    type Sample = (afmfit::curve::SegmentKind, [f64; 3]);
    let samples = |c: &afmfit::curve::Curve| -> BTreeMap<i64, Sample> {
        c.segments
            .iter()
            .flat_map(|s| {
                (0..s.len()).map(move |i| {
                    let at = (s.time[i] * rate).round() as i64;
                    (
                        at,
                        (
                            s.kind,
                            [s.force[i], s.height_measured[i], s.height_piezo[i]],
                        ),
                    )
                })
            })
            .collect()
    };
    let (all, window) = (samples(&h5), samples(&tab));
    assert_eq!((all.len(), window.len()), (7796, 4028));
    let scale: Vec<f64> = (0..3)
        .map(|j| all.values().fold(0.0_f64, |m, (_, v)| m.max(v[j].abs())))
        .collect();
    for (at, (kind, v)) in &window {
        let (k, w) = all
            .get(at)
            .unwrap_or_else(|| panic!("no HDF5 sample at {at}"));
        assert_eq!(kind, k, "sample {at}");
        for j in 0..3 {
            assert!(
                (v[j] - w[j]).abs() <= 1e-7 * scale[j],
                "sample {at} column {j}: {} vs {}",
                v[j],
                w[j]
            );
        }
    }
    assert_eq!(h5.meta, tab.meta);
}
