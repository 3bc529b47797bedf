//! The `afmfit` binary at the process boundary: tables written, exit
//! codes, error messages; and the same numbers as the library pipeline
//! (one pipeline, many front ends).

use super::util::{afmfit, shipped, Serve};

/// Runs `afmfit synth -n count --dir dir` and checks it succeeded.
fn synth_into(dir: &std::path::Path, count: u32) {
    let st = afmfit()
        .args(["synth", "-n", &count.to_string(), "--dir"])
        .arg(dir)
        .output()
        .expect("runs");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
}

/// Runs `afmfit fit PATHS -m hertz_para -q`, checks it succeeded, and
/// returns (source, status, reason) of each row of the CSV on stdout.
fn hertz_rows<P: AsRef<std::ffi::OsStr>>(paths: &[P]) -> Vec<(String, String, String)> {
    let (out, rows) = hertz_run(paths);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    rows
}

/// Runs `afmfit fit PATHS -m hertz_para -q`; returns the process output
/// and (source, status, reason) of each row of the CSV on stdout.
fn hertz_run<P: AsRef<std::ffi::OsStr>>(
    paths: &[P],
) -> (std::process::Output, Vec<(String, String, String)>) {
    let out = afmfit()
        .arg("fit")
        .args(paths)
        .args(["-m", "hertz_para", "-q"])
        .output()
        .expect("runs");
    let rows = csv_rows(&out.stdout);
    (out, rows)
}

/// (source, status, reason) of each row of a CSV table.
fn csv_rows(stdout: &[u8]) -> Vec<(String, String, String)> {
    let text = String::from_utf8(stdout.to_vec()).expect("utf8");
    let mut rdr = csv::Reader::from_reader(text.as_bytes());
    let headers = rdr.headers().expect("header").clone();
    let col = |k: &str| headers.iter().position(|h| h == k).expect(k);
    rdr.records()
        .map(|r| {
            let r = r.expect("row");
            let field = |k: &str| r.get(col(k)).unwrap_or("").to_string();
            (field("source"), field("status"), field("reason"))
        })
        .collect()
}

#[test]
fn fit_writes_csv_and_jsonl_with_provenance() {
    let dir = tempfile::tempdir().expect("temp dir");
    synth_into(dir.path(), 2);
    let csv_in = dir.path().join("synth_001.csv");
    let spot3 = shipped("fmt-jpk-fd_spot3-0192.jpk-force");
    let out = dir.path().join("results.csv");
    let st = afmfit()
        .arg("fit")
        .arg(&csv_in)
        .arg(&spot3)
        .args([
            "-m",
            "kvm",
            "-m",
            "hertz_para",
            "--radius",
            "2.5um",
            "-q",
            "-o",
        ])
        .arg(&out)
        .output()
        .expect("runs");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let rows = super::util::read_table(&out);
    assert_eq!(rows.len(), 4);
    for r in &rows {
        assert!(r["source"].ends_with(".csv") || r["source"].ends_with(".jpk-force"));
        assert_eq!(r["curve"], "0");
        assert_eq!(r["status"], "ok", "{:?}", r);
        for k in [
            "model",
            "E_Pa",
            "E_Pa_stderr",
            "Eapp_Pa",
            "Eu_Pa",
            "eta_Pa_s",
            "lambda_s",
            "t_ind_s",
            "contact_point_m",
            "baseline_N",
            "chi2_N2",
            "rms_N",
            "r2",
            "n_points",
            "flags",
            "position_x_m",
            "grid_x",
            "afmfit_version",
        ] {
            assert!(r.contains_key(k), "column {k}");
        }
        assert_eq!(r["afmfit_version"], env!("CARGO_PKG_VERSION"));
        let opts: serde_json::Value =
            serde_json::from_str(&r["options"]).expect("options are JSON");
        assert_eq!(opts["fit"]["model"], r["model"].as_str());
        assert_eq!(opts["preprocess"]["tip_radius"], 2.5e-6);
    }
    let jl = dir.path().join("results.jsonl");
    let st = afmfit()
        .arg("fit")
        .arg(&csv_in)
        .args(["-q", "-o"])
        .arg(&jl)
        .output()
        .expect("runs");
    assert!(st.status.success());
    let text = std::fs::read_to_string(&jl).expect("jsonl");
    let v: serde_json::Value =
        serde_json::from_str(text.lines().next().expect("a line")).expect("json");
    assert_eq!(v["model"], "kvm");
    assert!(v["Eapp_Pa"].as_f64().expect("number") > 0.0);
}

#[test]
fn cli_and_library_give_identical_numbers() {
    let spot3 = shipped("fmt-jpk-fd_spot3-0192.jpk-force");
    let out = afmfit()
        .arg("fit")
        .arg(&spot3)
        .args(["-m", "hertz_para", "-o", "/dev/stdout"])
        .output();
    // /dev/stdout has no table suffix: the CLI refuses it with a clear message.
    let out = out.expect("runs");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(".csv, .tsv or .jsonl"));
    let out = afmfit()
        .arg("fit")
        .arg(&spot3)
        .args(["-m", "hertz_para"])
        .output()
        .expect("runs");
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).expect("utf8");
    let mut rdr = csv::Reader::from_reader(text.as_bytes());
    let headers = rdr.headers().expect("header").clone();
    let row = rdr.records().next().expect("row").expect("row");
    let get = |k: &str| {
        row.get(headers.iter().position(|h| h == k).expect(k))
            .expect(k)
            .to_string()
    };
    let curve = afmfit::formats::read_path(&spot3, &Default::default())
        .expect("reads")
        .remove(0);
    let lib = afmfit::pipeline::run_curve(
        &curve,
        &afmfit::pipeline::PipelineOptions {
            fits: vec![afmfit::fit::FitOptions::for_model(
                afmfit::models::ModelKind::HertzPara,
            )],
            ..Default::default()
        },
    )
    .remove(0);
    let lib = afmfit::fit::FitRow::from(lib);
    assert_eq!(get("E_Pa").parse::<f64>().expect("E"), lib.E_Pa.expect("E"));
    assert_eq!(
        get("contact_point_m").parse::<f64>().expect("cp"),
        lib.contact_point_m.expect("cp")
    );
    assert_eq!(
        get("chi2_N2").parse::<f64>().expect("chi2"),
        lib.chi2_N2.expect("chi2")
    );
}

#[test]
fn bad_files_give_rows_and_the_batch_goes_on() {
    let dir = tempfile::tempdir().expect("temp dir");
    let good = dir.path().join("good.csv");
    synth_into(dir.path(), 1);
    std::fs::rename(dir.path().join("synth_001.csv"), &good).expect("rename");
    let truncated = dir.path().join("truncated.csv");
    let text = std::fs::read_to_string(&good).expect("read");
    std::fs::write(&truncated, &text[..text.len() / 3 + 7]).expect("write");
    let jpk = std::fs::read(shipped("fmt-jpk-fd_spot3-0192.jpk-force")).expect("read");
    let cut = dir.path().join("cut.jpk-force");
    std::fs::write(&cut, &jpk[..jpk.len() / 2]).expect("write");
    let missing = dir.path().join("missing.csv");
    let (out, rows) = hertz_run(&[&good, &truncated, &cut, &missing]);
    // Rows for every input, and a failed exit: two inputs could not be read.
    assert!(!out.status.success(), "exit 0 with unreadable inputs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("could not be read"), "{err}");
    assert_eq!(rows.len(), 4);
    let status = |name: &str| {
        rows.iter()
            .find(|r| r.0.ends_with(name))
            .map(|r| (r.1.clone(), r.2.clone()))
            .expect(name)
    };
    assert_eq!(status("good.csv").0, "ok");
    let (s, reason) = status("truncated.csv");
    assert!(
        s == "ok" || s == "read_error" || s == "no_contact",
        "{s}: {reason}"
    );
    let (s, reason) = status("cut.jpk-force");
    assert_eq!(s, "read_error");
    assert!(reason.contains("cut.jpk-force"), "{reason}");
    let (s, reason) = status("missing.csv");
    assert_eq!(s, "read_error");
    assert!(reason.contains("missing.csv"), "{reason}");
}

#[test]
fn bad_flags_are_refused_with_a_reason() {
    let spot3 = shipped("fmt-jpk-fd_spot3-0192.jpk-force");
    for (args, words) in [
        (vec!["-m", "hooke"], "unknown model"),
        (vec!["--radius", "3 furlongs"], "unknown unit"),
        (vec!["--fix", "colour=3"], "unknown parameter"),
        (vec!["--lambda-bounds", "0,5"], "lambda-bounds"),
    ] {
        let out = afmfit()
            .arg("fit")
            .arg(&spot3)
            .args(&args)
            .output()
            .expect("runs");
        assert!(!out.status.success(), "{args:?} accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(words), "{args:?}: {err}");
    }
    // A view that would refuse every browser is refused itself.
    for sub in [
        &["serve", "--http", "127.0.0.1:0"][..],
        &["view", "--connect", "tcp/127.0.0.1:9"],
    ] {
        let out = afmfit()
            .args(sub)
            .args(["--max-viewers", "0"])
            .output()
            .expect("runs");
        assert!(!out.status.success(), "{sub:?} --max-viewers 0 accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("must be at least 1"), "{sub:?}: {err}");
    }
}

#[test]
fn every_shared_plain_csv_loads_as_it_is() {
    for sub in ["synth", "reference/preprocessed"] {
        let Some(dir) = super::util::shared("every_shared_plain_csv_loads", sub) else {
            return;
        };
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).expect("dir") {
            let path = entry.expect("entry").path();
            if path.extension().and_then(|e| e.to_str()) != Some("csv")
                || path.ends_with("truth.csv")
            {
                continue;
            }
            let curves = afmfit::formats::read_path(&path, &Default::default())
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(curves.len(), 1);
            assert!(
                curves[0]
                    .segment(afmfit::curve::SegmentKind::Approach)
                    .is_some(),
                "{}",
                path.display()
            );
            n += 1;
        }
        assert!(n >= 50, "{sub}: {n} files");
    }
}

#[test]
fn info_describes_files_and_fit_walks_directories() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sub = dir.path().join("day1/cell2");
    std::fs::create_dir_all(&sub).expect("mkdir");
    synth_into(&sub, 2);
    std::fs::copy(
        shipped("fmt-jpk-fd_spot3-0192.jpk-force"),
        dir.path().join("spot3.jpk-force"),
    )
    .expect("copy");
    std::fs::write(dir.path().join("notes.md"), "not a curve").expect("write");
    let out = afmfit().arg("info").arg(dir.path()).output().expect("runs");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("spot3.jpk-force (22266 bytes): 1 curve(s)"),
        "{text}"
    );
    assert!(
        text.contains("segments [approach 2000, retract 2000]"),
        "{text}"
    );
    assert!(text.contains("spring constant 0.04349 N/m"), "{text}");
    assert!(text.contains("synth_002.csv"), "{text}");
    assert!(!text.contains("notes.md"), "{text}");
    let out = afmfit()
        .arg("fit")
        .arg(dir.path())
        .args(["-m", "hertz_para"])
        .output()
        .expect("runs");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.lines().count(), 4, "header + 3 curves:\n{text}");
}

/// An analysis profile written by `afmfit profile` gives the same results
/// as the flags that made it; a profile mixed with flags is refused; a
/// profile with a typo names it.
#[test]
fn profiles_reproduce_flags() {
    let dir = tempfile::tempdir().unwrap();
    synth_into(dir.path(), 2);
    let flags = [
        "-m",
        "kvm",
        "-m",
        "ding",
        "--radius",
        "4um",
        "--poisson",
        "0.45",
    ];
    let out = afmfit().arg("profile").args(flags).output().unwrap();
    assert!(out.status.success());
    let profile = dir.path().join("lab.toml");
    std::fs::write(&profile, &out.stdout).unwrap();
    let table = |extra: &[&str], name: &str| {
        let path = dir.path().join(name);
        let st = afmfit()
            .args(["fit", "-q", "-o"])
            .arg(&path)
            .arg(dir.path().join("synth_001.csv"))
            .arg(dir.path().join("synth_002.csv"))
            .args(extra)
            .status()
            .unwrap();
        assert!(st.success());
        let mut rows = crate::util::read_table(&path);
        for r in &mut rows {
            r.remove("fit_time_s");
        }
        rows
    };
    let a = table(&flags, "flags.csv");
    let b = table(&["--profile", profile.to_str().unwrap()], "profile.csv");
    assert_eq!(a.len(), 4);
    assert_eq!(a, b);
    assert!(
        a[0]["options"].contains("4e-6") || a[0]["options"].contains("0.000004"),
        "{}",
        a[0]["options"]
    );
    let mixed = afmfit()
        .args(["fit", "--profile", profile.to_str().unwrap(), "-m", "kvm"])
        .arg(dir.path().join("synth_001.csv"))
        .output()
        .unwrap();
    assert!(!mixed.status.success());
    assert!(String::from_utf8_lossy(&mixed.stderr).contains("do not mix"));
    let typo = dir.path().join("typo.toml");
    std::fs::write(
        &typo,
        "[preprocess]\npoison = 0.4\n[[fits]]\nmodel = \"kvm\"\n",
    )
    .unwrap();
    let bad = afmfit()
        .args(["fit", "--profile", typo.to_str().unwrap()])
        .arg(dir.path().join("synth_001.csv"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("poison"));
}

/// `--plots DIR`: a PNG per curve and model; for a force map (shared
/// data) also heat maps per parameter.
#[test]
fn plots_are_written() {
    let dir = tempfile::tempdir().unwrap();
    let pics = dir.path().join("pics");
    let mut files = vec![crate::util::shipped("fmt-jpk-fd_spot3-0192.jpk-force")];
    let map = crate::util::shared("plots_are_written (map part)", "real")
        .map(|d| d.join("fmt-jpk-fd_map2x2_extracted.jpk-force-map"));
    files.extend(map.clone());
    let st = afmfit()
        .args(["fit", "-q", "-m", "kvm", "-m", "hertz_para", "-o"])
        .arg(dir.path().join("t.csv"))
        .arg("--plots")
        .arg(&pics)
        .args(&files)
        .status()
        .unwrap();
    assert!(st.success());
    let png = |name: &str| {
        let bytes = std::fs::read(pics.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name}");
        assert!(bytes.len() > 10_000, "{name}: {} bytes", bytes.len());
    };
    png("fmt-jpk-fd_spot3-0192.jpk-force_c0_kvm.png");
    png("fmt-jpk-fd_spot3-0192.jpk-force_c0_hertz_para.png");
    assert_eq!(
        png_size(&pics.join("fmt-jpk-fd_spot3-0192.jpk-force_c0_kvm.png")),
        (900, 700)
    );
    if map.is_some() {
        png("fmt-jpk-fd_map2x2_extracted.jpk-force-map_c3_kvm.png");
        for p in ["kvm_Eapp", "kvm_eta", "kvm_contact_point", "hertz_para_E"] {
            png(&format!(
                "fmt-jpk-fd_map2x2_extracted.jpk-force-map_map_{p}.png"
            ));
        }
    }
}

/// Width and height of a PNG from its IHDR chunk (after checking the
/// signature).
fn png_size(path: &std::path::Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.len() > 24, "{}: too short", path.display());
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    (be(16), be(20))
}

/// `--plots` with a fit range relative to the contact point on the shipped
/// JPK curve: the PNG is written at the documented 900 × 700 px, and the
/// table's fit range (what the picture shades) is the window around the
/// final contact point, not the whole approach.
#[test]
fn plots_with_range_cp_write_a_900x700_png() {
    let dir = tempfile::tempdir().unwrap();
    let pics = dir.path().join("pics");
    let table = dir.path().join("t.csv");
    let out = afmfit()
        .args([
            "fit",
            "-q",
            "-m",
            "hertz_para",
            "--range-cp=-0.08um,0.03um",
            "-o",
        ])
        .arg(&table)
        .arg("--plots")
        .arg(&pics)
        .arg(shipped("fmt-jpk-fd_spot3-0192.jpk-force"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let png = pics.join("fmt-jpk-fd_spot3-0192.jpk-force_c0_hertz_para.png");
    assert_eq!(png_size(&png), (900, 700));
    let mut rdr = csv::Reader::from_path(&table).unwrap();
    let h = rdr.headers().unwrap().clone();
    let row = rdr.records().next().unwrap().unwrap();
    let get = |k: &str| -> f64 { row[h.iter().position(|c| c == k).unwrap()].parse().unwrap() };
    let (lo, hi) = (get("fit_range_min_m"), get("fit_range_max_m"));
    // The approach spans 17.9–22.8 µm of tip position; the window 0.11 µm.
    assert!(hi - lo < 0.12e-6, "fit range {lo}..{hi}");
}

#[test]
fn directory_scan_takes_every_known_suffix() {
    // A directory of mixed instrument files: every suffix a reader knows
    // is fitted (HDF5 and JPK here beside afmfit's CSV), other files left.
    let dir = tempfile::tempdir().expect("temp dir");
    synth_into(dir.path(), 1);
    for name in [
        "fmt-hdf5-fd_version_0.13.3.h5",
        "fmt-jpk-fd_spot3-0192.jpk-force",
    ] {
        std::fs::copy(shipped(name), dir.path().join(name)).expect("copy");
    }
    std::fs::write(dir.path().join("notes.md"), "not a curve").expect("write");
    let mut seen: Vec<(String, String)> = hertz_rows(&[dir.path()])
        .into_iter()
        .map(|(source, status, _)| {
            let file = std::path::Path::new(&source)
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default();
            (file, status)
        })
        .collect();
    seen.sort();
    let ok = |f: &str| (f.to_string(), "ok".to_string());
    assert_eq!(
        seen,
        vec![
            ok("fmt-hdf5-fd_version_0.13.3.h5"),
            ok("fmt-jpk-fd_spot3-0192.jpk-force"),
            ok("synth_001.csv"),
        ]
    );
}

/// Exit codes say whether anything was fitted: a missing file, an empty
/// directory, every curve failing, a path `info` cannot read are failures,
/// each with a message naming it; a table always has its header.
#[test]
fn nothing_fitted_or_unreadable_input_exits_non_zero() {
    let dir = tempfile::tempdir().expect("temp dir");
    // A missing file: non-zero, named.
    let missing = dir.path().join("missing.csv");
    let (out, rows) = hertz_run(&[&missing]);
    assert!(!out.status.success());
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0].1, "read_error");
    assert!(rows[0].2.contains("missing.csv"), "{:?}", rows[0]);
    // An empty directory: non-zero, says what was looked for.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    std::fs::write(empty.join("notes.md"), "not a curve").expect("write");
    let out = afmfit().arg("fit").arg(&empty).output().expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no curve files found in")
            && err.contains("empty")
            && err.contains(".jpk-force"),
        "{err}"
    );
    // Every curve failing (a flat line: no contact), written to a file:
    // non-zero, and the table has its header and the row.
    let flat = dir.path().join("flat.csv");
    let mut text = String::from("time_s,height_measured_m,force_N,segment\n");
    for i in 0..200 {
        let seg = if i < 100 { "approach" } else { "retract" };
        let z = if i < 100 {
            1e-6 - i as f64 * 1e-8
        } else {
            (i - 100) as f64 * 1e-8
        };
        text.push_str(&format!("{},{z},0,{seg}\n", i as f64 * 1e-3));
    }
    std::fs::write(&flat, text).expect("write");
    let table = dir.path().join("out.csv");
    let out = afmfit()
        .arg("fit")
        .arg(&flat)
        .args([
            "-m",
            "hertz_para",
            "-q",
            "--radius",
            "2.5um",
            "--spring-constant",
            "0.05",
        ])
        .arg("-o")
        .arg(&table)
        .output()
        .expect("runs");
    assert!(!out.status.success(), "exit 0 with no curve fitted");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no curve was fitted"), "{err}");
    let written = std::fs::read_to_string(&table).expect("table written");
    assert!(
        written.starts_with("source,curve,model,status"),
        "{written}"
    );
    // info on a path that does not exist: non-zero, the path once.
    let out = afmfit().arg("info").arg(&missing).output().expect("runs");
    assert!(!out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.matches("missing.csv").count(), 1, "{text}");
}

/// A table with no row still has its header (CSV and TSV).
#[test]
fn an_empty_table_has_its_header() {
    let mut buf = Vec::new();
    {
        let mut w = afmfit::output::TableWriter::new(&mut buf, afmfit::output::TableFormat::Tsv);
        w.flush().expect("flush");
    }
    let text = String::from_utf8(buf).expect("utf8");
    assert!(text.starts_with("source\tcurve\tmodel\tstatus\t"), "{text}");
    assert_eq!(text.lines().count(), 1);
}

/// `--preset nanite` sets nanite's defaults (weight_cp 1 µm, no tilt,
/// nanite's KVM constraints); a typed flag overrides it.
#[test]
fn the_nanite_preset_sets_nanites_defaults() {
    let profile = |args: &[&str]| {
        let out = afmfit().arg("profile").args(args).output().expect("runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let opts: afmfit::PipelineOptions =
            toml::from_str(&String::from_utf8_lossy(&out.stdout)).expect("a profile");
        opts
    };
    let ours = profile(&[]);
    assert_eq!(ours.fits[0].weight_cp, 0.0);
    assert!(ours.fits[0].fit_tilt);
    let nanite = profile(&["--preset", "nanite"]);
    assert_eq!(nanite.fits[0].weight_cp, 1e-6);
    assert!(!nanite.fits[0].fit_tilt);
    assert_eq!(
        nanite.fits[0].kvm_constraints,
        afmfit::fit::KvmConstraints::Nanite
    );
    let typed = profile(&["--preset", "nanite", "--weight-cp", "0.5um"]);
    assert_eq!(typed.fits[0].weight_cp, 0.5e-6);
}

/// Messages a new user meets: a refused value in units, without advising
/// the flag just given; a negative number taken as a value; aliases
/// listed; a port in use is one line without zenoh's source paths and
/// leaves no log file.
#[test]
fn messages_are_for_people() {
    let spot3 = shipped("fmt-jpk-fd_spot3-0192.jpk-force");
    let err = |args: &[&str]| {
        let out = afmfit()
            .arg("fit")
            .arg(&spot3)
            .args(args)
            .output()
            .expect("runs");
        assert!(!out.status.success(), "{args:?} accepted");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = err(&["--radius", "5"]);
    assert!(e.contains("--radius 5 m is outside"), "{e}");
    assert!(!e.contains("set it with --radius"), "{e}");
    let e = err(&["--radius", "-1"]);
    assert!(e.contains("--radius -1 m is outside"), "{e}");
    let e = err(&["-m", "hooke"]);
    assert!(e.contains("hertz = hertz_para"), "{e}");
    // A port in use.
    let busy = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let port = busy.local_addr().expect("addr").port();
    let logs = tempfile::tempdir().expect("dir");
    let out = Serve::on(port)
        .log_dir(logs.path())
        .command()
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!e.contains(".rs:"), "zenoh's source paths: {e}");
    let mcaps = std::fs::read_dir(logs.path())
        .map(|d| {
            d.flatten()
                .filter(|f| f.path().extension().is_some_and(|x| x == "mcap"))
                .count()
        })
        .unwrap_or(0);
    assert_eq!(
        mcaps, 0,
        "no log file left by a fitter that could not start"
    );
}

/// `afmfit demo` (piped, no view): each synthetic curve gets a `true`
/// line with the values from its file's `# truth:` header, the JPK curve
/// none; approach-stage lines are marked as previews, carry their flags
/// and no η; the contact column's header says it is a tip position.
#[test]
fn demo_prints_the_truth_and_marks_approach_previews() {
    let dir = tempfile::tempdir().unwrap();
    let text = super::util::stdout_ok(
        afmfit()
            .args(["demo", "--no-view", "--log-dir"])
            .arg(dir.path()),
    );
    let cells = |l: &str| l.split_whitespace().map(str::to_owned).collect::<Vec<_>>();
    let header = text
        .lines()
        .find(|l| l.starts_with("curve "))
        .expect("header");
    assert!(header.contains("contact (tip pos.)"), "{header}");

    let examples = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data");
    for n in 1..=4 {
        let name = format!("synth_{n:03}.csv");
        let truth = afmfit::synth::read_truth(&std::fs::read(examples.join(&name)).unwrap())
            .expect("the shipped example states its truth");
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("{name}#0")) && cells(l)[1] == "true")
            .unwrap_or_else(|| panic!("no truth line for {name}:\n{text}"));
        let eapp = format!("{:.3} kPa", truth.eapp_pa * 1e-3);
        let eta = format!("{:.3} Pa·s", truth.eta_pa_s);
        assert!(line.contains(&eapp) && line.contains(&eta), "{line}");
    }
    assert!(
        !text
            .lines()
            .any(|l| l.starts_with("fmt-jpk") && cells(l)[1] == "true"),
        "a truth line for a curve without known truth:\n{text}"
    );

    // Previews can be overtaken by their finals on a loaded machine, but
    // not all of them at 150 ms between segments.
    let approach: Vec<&str> = text
        .lines()
        .filter(|l| cells(l).get(2).is_some_and(|s| s == "approach"))
        .collect();
    assert!(!approach.is_empty(), "no approach-stage line:\n{text}");
    for l in &approach {
        assert!(l.contains("preview"), "{l}");
        assert!(!l.contains("Pa·s"), "an η on an approach line: {l}");
        if cells(l)[1] == "kvm" {
            assert!(l.contains("eta_jump_unavailable"), "flag not printed: {l}");
        }
    }
}

/// `--log-compression` takes none, lz4 or zstd (over the file's
/// `log_compression`), and refuses anything else naming the flag.
#[test]
fn serve_log_compression_flag() {
    let dir = tempfile::tempdir().expect("dir");
    let file = dir.path().join("fitter.toml");
    std::fs::write(&file, "log_compression = \"none\"\n").expect("write");
    let config = |args: &[&str]| {
        let out = afmfit()
            .args(["serve", "--print-config"])
            .args(args)
            .output()
            .expect("runs");
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (ok, toml, _) = config(&[]);
    assert!(ok && toml.contains("log_compression = \"zstd\""), "{toml}");
    let path = file.to_str().expect("utf-8 path");
    let (ok, toml, _) = config(&["-c", path]);
    assert!(ok && toml.contains("log_compression = \"none\""), "{toml}");
    let (ok, toml, _) = config(&["-c", path, "--log-compression", "lz4"]);
    assert!(ok && toml.contains("log_compression = \"lz4\""), "{toml}");
    let (ok, _, err) = config(&["--log-compression", "gzip"]);
    assert!(!ok, "gzip accepted");
    assert!(
        err.contains("--log-compression") && err.contains("lz4"),
        "{err}"
    );
    std::fs::write(&file, "log_compression = \"gzip\"\n").expect("write");
    let (ok, _, err) = config(&["-c", path]);
    assert!(!ok, "gzip accepted in the file");
    assert!(err.contains("log_compression = \"gzip\""), "{err}");
}

/// The summary `scripts/test.sh` prints at the end names every skipped
/// check with its reason (once, however often it was printed) and every
/// ignored test; a run without skips says so.
#[test]
fn the_test_summary_names_each_skipped_check_and_why() {
    let dir = tempfile::tempdir().expect("dir");
    let log = dir.path().join("test.log");
    std::fs::write(
        &log,
        "running 3 tests\n\
         SKIP nanite_batch: ../shared/data/reference not found\n\
         test nanite_batch ... ok\n\
         SKIP view::page: no chromium\n\
         SKIP nanite_batch: ../shared/data/reference not found\n\
         test formats::jpk::tests::read_speed ... ignored\n\
         test result: ok. 2 passed; 0 failed; 1 ignored\n",
    )
    .expect("write");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/skip_summary.sh");
    let run = |log: &std::path::Path| {
        let out = std::process::Command::new("bash")
            .arg(&script)
            .arg(log)
            .output()
            .expect("runs");
        assert!(out.status.success());
        String::from_utf8(out.stdout).expect("utf-8")
    };
    let text = run(&log);
    assert!(text.contains("== 2 check(s) skipped"), "{text}");
    assert!(
        text.contains("  nanite_batch: ../shared/data/reference not found")
            && text.contains("  view::page: no chromium"),
        "{text}"
    );
    assert!(
        text.contains("== 1 test(s) ignored") && text.contains("formats::jpk::tests::read_speed"),
        "{text}"
    );
    std::fs::write(&log, "test a ... ok\ntest result: ok. 1 passed\n").expect("write");
    assert_eq!(run(&log).trim(), "== no check skipped");
}
