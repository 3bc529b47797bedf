//! Unit tests of the HDF5 reader: the afmformats example, reference values,
//! overrides, nanite rating containers, fuzz findings.

use super::*;
use crate::curve::SegmentKind;
use crate::formats::test_support::{
    assert_cellhesion_example_meta, assert_detects_only, assert_force_matches_reference,
    cuts_and_flips, load, repo_file,
};

const FILE: &str = "fmt-hdf5-fd_version_0.13.3.h5";

/// The file as shipped in tests/data (a copy of the shared one).
fn example() -> Vec<u8> {
    repo_file(&format!("tests/data/{FILE}")).expect("tests/data holds the HDF5 example")
}

#[test]
fn reads_the_example_as_afmformats_does() {
    let bytes = example();
    assert!(detect(&bytes));
    let curves = read(FILE, &bytes, &ReadOptions::default()).expect("read");
    assert_eq!(curves.len(), 1);
    let c = &curves[0];
    assert_eq!(c.index, 0);
    assert_eq!(c.segments.len(), 2);
    let (a, r) = (&c.segments[0], &c.segments[1]);
    assert_eq!(a.kind, SegmentKind::Approach);
    assert_eq!(r.kind, SegmentKind::Retract);
    // afmformats 0.18.7 (`afmformats.load_data`) on the same file: 5396
    // approach and 2400 retract samples, first and last of each column.
    assert_eq!((a.len(), r.len()), (5396, 2400));
    for s in [a, r] {
        assert_eq!(s.height_measured.len(), s.len());
        assert_eq!(s.height_piezo.len(), s.len());
        assert_eq!(s.time.len(), s.len());
        assert!(s.tip_position.is_empty());
    }
    let ends = |v: &[f64]| (v[0], v[v.len() - 1]);
    let expected = [
        (&a.force, (-7.36223287566781e-10, 5.302704084247911e-09)),
        (
            &a.height_measured,
            (6.637989440338062e-05, 3.946338523171967e-05),
        ),
        (
            &a.height_piezo,
            (4.8831676742721277e-05, 2.5166159946277312e-05),
        ),
        (&a.time, (0.0, 2.6975000000000002)),
        (&r.force, (5.320958811488987e-09, -7.838136209659785e-10)),
        (
            &r.height_measured,
            (3.9455740689558794e-05, 6.930648809318443e-05),
        ),
        (
            &r.height_piezo,
            (2.5160591473141833e-05, 5.156977445156542e-05),
        ),
        (&r.time, (2.698, 3.8975)),
    ];
    for (i, (column, first_last)) in expected.into_iter().enumerate() {
        assert_eq!(ends(column), first_last, "column {i} of the table");
    }
    assert_cellhesion_example_meta(&c.meta, "hdf5");
}

#[test]
fn force_matches_reference() {
    let c = &read(FILE, &example(), &ReadOptions::default()).expect("read")[0];
    assert_force_matches_reference(FILE, c);
}

#[test]
fn the_shipped_copy_is_the_shared_file() {
    let Some(shared) = load(FILE) else { return };
    assert_eq!(shared, example());
}

#[test]
fn override_rescales_force() {
    let bytes = example();
    let base = &read(FILE, &bytes, &ReadOptions::default()).expect("read")[0];
    let s0 = base.meta.sensitivity.expect("sensitivity");
    let opts = ReadOptions {
        spring_constant: None,
        sensitivity: Some(0.5 * s0),
    };
    let c = &read(FILE, &bytes, &opts).expect("read")[0];
    assert_eq!(c.meta.sensitivity, Some(0.5 * s0));
    let (f0, f1) = (base.segments[1].force[7], c.segments[1].force[7]);
    assert!((f1 - 0.5 * f0).abs() <= 1e-12 * f0.abs());
}

#[test]
fn nanite_rating_container_is_named() {
    let Some(bytes) = load("rate-export_1.7.8.h5") else {
        return;
    };
    assert!(detect(&bytes));
    let e = read("rate.h5", &bytes, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("rate.h5") && e.contains("nanite rating container"),
        "{e}"
    );
}

#[test]
fn detect_rejects_other_formats() {
    assert_detects_only(detect, "fmt-hdf5");
    assert!(!detect(b""));
    assert!(!detect(b"\x89HDF\r\n"));
    let mut late = vec![0u8; 600];
    late[512..520].copy_from_slice(SIGNATURE);
    assert!(detect(&late));
}

#[test]
fn fuzz_findings_are_errors() {
    // Inputs on which the decoder overflowed (a panic with overflow
    // checks on): an error naming the file in every build profile.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions/hdf5");
    let mut n = 0;
    for e in std::fs::read_dir(&dir)
        .expect("fuzz/regressions/hdf5")
        .flatten()
    {
        let bytes = std::fs::read(e.path()).expect("read");
        let e = read("crash.h5", &bytes, &ReadOptions::default()).unwrap_err();
        assert!(e.to_string().contains("crash.h5"), "{e}");
        n += 1;
    }
    assert!(n >= 1);
}

#[test]
fn corrupt_inputs_never_panic() {
    let bytes = example();
    cuts_and_flips(&bytes, 300, 300, 0x0BAD_5EED_1234_5678, |b, cut| {
        let _ = detect(b);
        match read("corrupt", b, &ReadOptions::default()) {
            // Every cut loses data the curve needs: an error.
            Ok(_) if cut => panic!("a cut to {} of {} bytes was read", b.len(), bytes.len()),
            Ok(curves) => assert!(curves.iter().all(|c| !c.segments.is_empty())),
            Err(_) => {}
        }
    });
    let e = read("x.h5", b"not hdf5 at all", &ReadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("x.h5"), "{e}");
}
