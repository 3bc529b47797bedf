//! Issue 17, "No 'ok' without contact" (`afmfit::fit::contact_evidence`):
//! a curve without contact is `no_contact` (or at least flagged
//! `weak_contact`) in batch and in the stream, and no curve with a clear
//! contact is flagged. https://github.com/afmfit/afmfit/issues/17

use super::util::{
    afmfit, cbor_publisher, collect_finals, connected, free_port, read_table, runtime, shared,
    shipped, Serve, Wait,
};
use afmfit::curve::Curve;
use afmfit::fit::{FitOptions, FitRow};
use afmfit::formats::{find_files, read_path, ReadOptions};
use afmfit::models::ModelKind;
use afmfit::pipeline::{run_curve, PipelineOptions};
use afmfit::wire::SegmentMsg;
use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::time::Duration;

const T: Duration = Duration::from_secs(30);
const MODELS: [&str; 2] = ["kvm", "hertz_para"];
/// The real JPK stress-relaxation curve without contact of the issue.
const NO_CONTACT_JPK: &str = "jpkfile_force-save-2016.06.15-13.17.08.jpk-force";

/// No contact, or a contact too weak to trust: what a curve without
/// contact must get.
fn flagged(status: &str, flags: &str) -> bool {
    status == "no_contact" || flags.contains("weak_contact")
}

fn pipeline() -> PipelineOptions {
    PipelineOptions {
        fits: MODELS
            .iter()
            .map(|m| FitOptions::for_model(m.parse::<ModelKind>().unwrap()))
            .collect(),
        ..PipelineOptions::default()
    }
}

/// `afmfit fit -m kvm -m hertz_para` on `paths`: (file name, curve, model)
/// → (status, reason, flags).
fn batch(paths: &[PathBuf]) -> HashMap<(String, u64, String), (String, String, String)> {
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("fits.jsonl");
    let out = afmfit()
        .args(["fit", "-q", "-m", MODELS[0], "-m", MODELS[1], "-o"])
        .arg(&table)
        .args(paths)
        .output()
        .unwrap();
    // Exit code 1 when nothing was fitted (every fit `no_contact`): the
    // table is written all the same.
    let text = std::fs::read_to_string(&table)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    text.lines()
        .map(|l| {
            let r: serde_json::Value = serde_json::from_str(l).unwrap();
            let s = |k: &str| r[k].as_str().unwrap_or_default().to_string();
            let name = Path::new(&s("source"))
                .file_name()
                .unwrap()
                .to_string_lossy()
                .into_owned();
            let key = (name, r["curve"].as_u64().unwrap(), s("model"));
            (key, (s("status"), s("reason"), s("flags")))
        })
        .collect()
}

/// The same curves through a real `afmfit serve` on loopback: curve id →
/// final fits.
fn stream(curves: &[(String, Curve)]) -> HashMap<String, Vec<FitRow>> {
    let port = free_port();
    let _fitter = Serve::on(port)
        .args(&["--no-log", "-m", MODELS[0], "-m", MODELS[1]])
        .spawn();
    let rt = runtime();
    let finals = rt.block_on(async {
        let client = connected(port, T).await;
        let fits = client.fits("*").await.unwrap();
        let p = cbor_publisher(&client, "nc", T).await;
        let mut seq = 0;
        for (id, c) in curves {
            for m in SegmentMsg::from_curve(c, "nc", id, seq) {
                seq += 1;
                p.send(&m).await.unwrap();
            }
        }
        let got = collect_finals(&fits, curves.len() * MODELS.len(), Wait::quiet(T)).await;
        client.close().await;
        got.finals
    });
    let mut out: HashMap<String, Vec<FitRow>> = HashMap::new();
    for f in finals {
        out.entry(f.curve_id).or_default().push(f.result);
    }
    assert_eq!(out.len(), curves.len(), "a final fit per curve: {out:?}");
    out
}

/// The pure-noise curve of the issue as the plain CSV `afmfit fit` reads.
fn write_noise_csv(dir: &Path, seed: u64) -> PathBuf {
    let c = afmfit::synth::pure_noise(seed);
    let mut s = String::from(
        "# spring_constant_N_per_m: 0.05\n# tip_radius_m: 2.5e-6\n# speed_approach_m_per_s: 6e-6\ntime_s,tip_position_m,force_N,segment\n",
    );
    for (k, seg) in c.segments.iter().enumerate() {
        for i in 0..seg.len() {
            s += &format!(
                "{},{},{},{k}\n",
                seg.time[i], seg.tip_position[i], seg.force[i]
            );
        }
    }
    let path = dir.join(format!("noise_{seed}.csv"));
    std::fs::write(&path, s).unwrap();
    path
}

/// Pure noise (1,000 points, 2 → −1 µm, N(0, 2 pN), k 0.05 N/m, R 2.5 µm),
/// five seeds: no fit is `ok` without a flag, in batch or in the stream,
/// and the stream says what the batch says.
#[test]
fn issue17_pure_noise_is_never_ok_without_a_flag() {
    let dir = tempfile::tempdir().unwrap();
    let seeds = 1..=5u64;
    let files: Vec<PathBuf> = seeds
        .clone()
        .map(|s| write_noise_csv(dir.path(), s))
        .collect();
    let rows = batch(&files);
    assert_eq!(rows.len(), 5 * MODELS.len());
    for (key, (status, reason, flags)) in &rows {
        assert!(flagged(status, flags), "{key:?}: {status} {flags}");
        if status == "no_contact" {
            // The quick check before the fit, or the evidence after it.
            let why = reason.contains("baseline noise") || reason.contains("F = ");
            assert!(why, "{key:?}: {reason}");
        }
    }
    // The quick check alone lets most of them through (4 of 5 were `ok`).
    let judged = rows.values().filter(|(_, r, _)| r.contains("F = ")).count();
    assert!(
        judged >= 4,
        "{judged} fits judged on their evidence: {rows:?}"
    );
    let curves: Vec<(String, Curve)> = seeds
        .map(|s| (format!("noise_{s}.csv"), afmfit::synth::pure_noise(s)))
        .collect();
    for (id, fits) in stream(&curves) {
        for f in fits {
            assert!(
                flagged(&f.status, &f.flags),
                "{id} {}: {} {}",
                f.model,
                f.status,
                f.flags
            );
            let (status, _, flags) = &rows[&(id.clone(), 0, f.model.clone())];
            assert_eq!((&f.status, &f.flags), (status, flags), "{id} {}", f.model);
        }
    }
}

/// The real JPK curve without contact (force drifting 0.45 nN against
/// 37 pN of noise; it was `ok`, E = 4 Pa, r² = 0.48): `no_contact` for
/// every model, in batch and in the stream.
#[test]
fn issue17_the_real_curve_without_contact_is_no_contact() {
    let Some(dir) = shared(
        "contact_evidence::issue17_the_real_curve_without_contact_is_no_contact",
        "formats",
    ) else {
        return;
    };
    let path = dir.join(NO_CONTACT_JPK);
    let rows = batch(std::slice::from_ref(&path));
    assert_eq!(rows.len(), MODELS.len());
    for (key, (status, reason, _)) in &rows {
        assert_eq!(status, "no_contact", "{key:?}: {reason}");
        assert!(reason.contains("contact force"), "{reason}");
    }
    let curve = read_path(&path, &ReadOptions::default()).unwrap().remove(0);
    for (id, fits) in stream(&[(NO_CONTACT_JPK.to_string(), curve)]) {
        for f in fits {
            let (status, reason, _) = &rows[&(id.clone(), 0, f.model.clone())];
            assert_eq!((&f.status, &f.reason), (status, reason), "{id} {}", f.model);
        }
    }
}

/// Every curve of `paths` the readers open, fitted here: (file name#curve,
/// model) of the flagged fits.
fn flagged_fits(paths: &[PathBuf]) -> (usize, BTreeSet<(String, String)>) {
    let opts = pipeline();
    let (mut fitted, mut out) = (0, BTreeSet::new());
    for path in paths {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let Ok(curves) = read_path(path, &ReadOptions::default()) else {
            continue;
        };
        for c in curves {
            for r in run_curve(&c, &opts) {
                let row = FitRow::from(&r);
                fitted += usize::from(r.is_ok());
                if flagged(&row.status, &row.flags) {
                    out.insert((format!("{name}#{}", c.index), row.model));
                }
            }
        }
    }
    (fitted, out)
}

/// The shipped curves (`examples/data`, `tests/data`) and the shared
/// synthetic set have clear contacts: none is flagged. The one exception
/// is `park_synthetic.tiff`, a reader fixture whose force rises with the
/// piezo but whose tip position (height + force/k) never indents (E = 0
/// at its bound before this check too).
#[test]
fn issue17_shipped_and_synthetic_curves_are_not_flagged() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut paths = find_files(&[root.join("examples/data"), root.join("tests/data")]).unwrap();
    paths.retain(|p| !p.ends_with("park_synthetic.tiff"));
    let (fitted, got) = flagged_fits(&paths);
    assert!(fitted >= 20, "{fitted} fits");
    assert!(got.is_empty(), "{got:?}");
    let (_, park) = flagged_fits(&[shipped("park_synthetic.tiff")]);
    assert_eq!(park.len(), 2 * MODELS.len(), "{park:?}");
    let Some(synth) = shared(
        "contact_evidence::issue17_shipped_and_synthetic_curves_are_not_flagged",
        "synth",
    ) else {
        return;
    };
    let (fitted, got) = flagged_fits(&find_files(&[synth]).unwrap());
    assert_eq!(fitted, 200);
    assert!(got.is_empty(), "{got:?}");
}

/// The shared real files: exactly these curves are flagged, and nanite
/// does not find a clear contact on any of them either: on the three bad
/// curves its E is below 0.1 Pa (or it fails), and on the QI curves (a
/// contact force 6–10 × the noise over the last 20 of 300 points, 25–58 nm)
/// it puts the contact point 0.43–0.56 µm before the end of the approach.
#[test]
fn issue17_real_curves_flagged_are_those_without_a_clear_contact() {
    let Some(real) = shared(
        "contact_evidence::issue17_real_curves_flagged_are_those_without_a_clear_contact",
        "real",
    ) else {
        return;
    };
    let Some(reference) = shared(
        "contact_evidence::issue17_real_curves_flagged_are_those_without_a_clear_contact",
        "reference",
    ) else {
        return;
    };
    let (_, got) = flagged_fits(&find_files(&[real]).unwrap());
    let curves: BTreeSet<&str> = got.iter().map(|(c, _)| c.as_str()).collect();
    let bad = [
        "fmt-jpk-fd_single_bad_2017-01-16_1.jpk-force#0",
        "fmt-jpk-fd_map_bad_2013-05-27_1.jpk-force-map#0",
        "fmt-jpk-fd_map_bad_2013-05-27_2.jpk-force-map#0",
    ];
    let qi: Vec<String> = (0..4)
        .map(|i| format!("fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data#{i}"))
        .collect();
    let want: BTreeSet<&str> = bad
        .iter()
        .copied()
        .chain(qi.iter().map(String::as_str))
        .collect();
    assert_eq!(curves, want, "{got:?}");
    let nanite = read_table(&reference.join("nanite_results.csv"));
    for row in nanite.iter().filter(|r| r["model"] == "hertz_para") {
        let id = format!("{}#{}", row["file"], row["curve"]);
        let e = super::util::num(&row["E"]);
        if bad.contains(&id.as_str()) {
            assert!(e.is_nan() || e < 0.1, "{id}: nanite E {e} Pa");
        }
        if qi.contains(&id) {
            let cp = super::util::num(&row["contact_point"]);
            let pre = read_table(&reference.join(&row["preprocessed_csv"]));
            let deepest = pre
                .iter()
                .filter(|p| p["segment"] == "0")
                .map(|p| super::util::num(&p["tip_position_m"]))
                .fold(f64::INFINITY, f64::min);
            assert!(
                cp - deepest > 0.3e-6,
                "{id}: nanite's indentation {} m",
                cp - deepest
            );
        }
    }
}
