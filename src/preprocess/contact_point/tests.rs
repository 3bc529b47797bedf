//! Unit tests of the contact-point estimators: nanite's indices on spot3,
//! synthetic curves, degenerate inputs.

use super::*;

/// Approach force (N) of afmformats' `fmt-jpk-fd_spot3-0192.jpk-force`
/// after nanite's compute_tip_position and correct_force_offset, as
/// re-split by correct_split_approach_retract (2006 points: it runs up to
/// the force maximum at index 2005 of the whole curve, so it gives the
/// same `compute_poc` results as nanite's tests on the whole curve).
fn spot3() -> Vec<f64> {
    let primary = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/spot3_approach_force_cfo.txt"
    );
    let text = std::fs::read_to_string(primary).expect("fixture spot3_approach_force_cfo.txt");
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.trim().parse::<f64>().expect("f64 in fixture"))
        .collect()
}

fn close(a: f64, b: f64, rtol: f64) -> bool {
    (a - b).abs() <= rtol * b.abs()
}

#[test]
fn fixture_shape() {
    let f = spot3();
    assert_eq!(f.len(), 2006);
    assert_eq!(argmax(&f), Some(2005));
}

/// nanite tests/test_poc.py: compute_poc on spot3 after cti + cfo.
#[test]
fn spot3_pinned_indices() {
    let f = spot3();
    let pins = [
        (ContactPointMethod::GradientZeroCrossing, 1895),
        (ContactPointMethod::FitConstantLine, 1919),
        (ContactPointMethod::FitConstantPolynomial, 1898),
        (ContactPointMethod::FitLinePolynomial, 1899),
        (ContactPointMethod::FrechetDirectPath, 1903),
        (ContactPointMethod::DeviationFromBaseline, 1908),
    ];
    for (method, want) in pins {
        assert_eq!(estimate_index(&f, method), Some(want), "{method}");
    }
}

/// The fitted contact points themselves, against nanite 4.2.3 (lmfit
/// 1.3.4, scipy 1.17.1) on numpy without SIMD dispatch
/// (`NPY_DISABLE_CPU_FEATURES="X86_V3 X86_V4 AVX512_ICL AVX512_SPR"`):
/// bit-identical with glibc's `pow`. With AVX2/AVX-512 numpy (SVML
/// `pow`, unstable small argsort) nanite itself lands ~1e-9 elsewhere
/// (constant+polynomial 1898.9955882762592, line+polynomial
/// 1899.8584018418417).
#[test]
fn spot3_fitted_x0_matches_nanite() {
    let f = spot3();
    let clipped = clip_approach(&f).expect("clipped");
    let want = [
        (Piecewise::ConstantLine, 1919.7752813614088),
        (Piecewise::ConstantPolynomial, 1898.9955883172138),
        (Piecewise::LinePolynomial, 1899.8584017303324),
    ];
    for (kind, want) in want {
        let got = fit_piecewise(clipped, kind).expect("fit");
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }
}

/// The first 2000 points (the nominal approach before
/// correct_split_approach_retract, maximum at 1999): the clipped curve is
/// 6 points shorter, so the baseline has 199 instead of 200 points and
/// the gradient cut-off moves; values computed with nanite 4.2.3. This
/// is why nanite's pins need the curve up to its force maximum.
#[test]
fn spot3_nominal_approach_matches_nanite() {
    let f = spot3();
    let f = &f[..2000];
    let want = [
        (ContactPointMethod::GradientZeroCrossing, 1894),
        (ContactPointMethod::FitConstantLine, 1919),
        (ContactPointMethod::FitConstantPolynomial, 1898),
        (ContactPointMethod::FitLinePolynomial, 1899),
        (ContactPointMethod::FrechetDirectPath, 1903),
        (ContactPointMethod::DeviationFromBaseline, 1908),
    ];
    for (method, want) in want {
        assert_eq!(estimate_index(f, method), Some(want), "{method}");
    }
    let (i, mean, thr) = deviation_from_baseline(f).expect("details");
    assert_eq!(i, 1908);
    assert!(close(mean, -7.544515157230902e-12, 1e-12), "{mean:e}");
    assert!(close(thr, 8.428959278710737e-11, 1e-12), "{thr:e}");
}

/// nanite tests/test_poc.py::test_poc_details_deviation_from_baseline.
#[test]
fn spot3_deviation_details() {
    let f = spot3();
    let (i, mean, thr) = deviation_from_baseline(&f).expect("details");
    assert_eq!(i, 1908);
    assert!(close(mean, -7.573822405258677e-12, 1e-5), "{mean:e}");
    assert!(close(thr, 8.431890003513514e-11, 1e-5), "{thr:e}");
}

/// nanite tests/test_poc.py: zeros(100), [50:] = arange(50)².
#[test]
fn synthetic_frechet() {
    let mut f = vec![0.0; 100];
    for (k, v) in f[50..].iter_mut().enumerate() {
        *v = (k * k) as f64;
    }
    assert_eq!(frechet_direct_path(&f), Some(62));
    assert_eq!(
        estimate_index(&f, ContactPointMethod::FrechetDirectPath),
        Some(62)
    );
}

#[test]
fn keys_round_trip() {
    for m in ContactPointMethod::ALL {
        assert_eq!(ContactPointMethod::from_key(m.key()), Some(m));
        assert_eq!(m.key().parse::<ContactPointMethod>(), Ok(m));
        let json = serde_json::to_string(&m).expect("serialize");
        assert_eq!(json, format!("\"{}\"", m.key()));
        let back: ContactPointMethod = serde_json::from_str(&json).expect("deserialize");
        assert_eq!(back, m);
    }
    let err = "nope"
        .parse::<ContactPointMethod>()
        .expect_err("unknown key");
    assert!(
        err.contains("gradient_zero_crossing") && err.contains("nope"),
        "{err}"
    );
    assert_eq!(
        ContactPointMethod::from_key("Deviation_From_Baseline"),
        None
    );
}

#[test]
fn degenerate_inputs_do_not_panic() {
    let ramp: Vec<f64> = (0..50).map(|i| i as f64).collect();
    let mut with_nan = ramp.clone();
    with_nan[10] = f64::NAN;
    let mut with_inf = ramp.clone();
    with_inf[3] = f64::INFINITY;
    let mut flat_then_peak = vec![1.0; 40];
    flat_then_peak.push(2.0);
    let mut huge = vec![-f64::MAX, f64::MAX / 2.0, 0.0, -1.0, 3.0];
    huge.extend([f64::MAX; 2]);
    let cases: Vec<(&str, Vec<f64>)> = vec![
        ("empty", vec![]),
        ("one", vec![1.0]),
        ("two", vec![0.0, 1.0]),
        ("three", vec![0.0, 0.5, 0.2, 1.0]),
        ("constant", vec![3.0; 100]),
        ("decreasing", (0..100).map(|i| -(i as f64)).collect()),
        ("nan", with_nan),
        ("inf", with_inf),
        ("flat_then_peak", flat_then_peak),
        ("huge", huge),
        ("ramp", ramp),
        (
            "noise",
            (0..300)
                .map(|i| ((i * 7919) % 101) as f64 * 1e-12)
                .collect(),
        ),
    ];
    for (name, f) in &cases {
        for m in ContactPointMethod::ALL {
            let r = estimate_index(f, m);
            if let Some(i) = r {
                assert!(i < f.len(), "{name} {m}: {i}");
            }
        }
        let d = deviation_from_baseline(f);
        if let Some((i, _, _)) = d {
            assert!(i < f.len(), "{name}: {i}");
        }
    }
    for name in [
        "empty",
        "one",
        "two",
        "constant",
        "decreasing",
        "nan",
        "inf",
    ] {
        let f = &cases.iter().find(|c| c.0 == name).expect("case").1;
        for m in ContactPointMethod::ALL {
            assert_eq!(estimate_index(f, m), None, "{name} {m}");
        }
        assert_eq!(deviation_from_baseline(f), None, "{name}");
    }
    // flat before the maximum: nothing to normalise, nanite's fallback
    let flat = &cases
        .iter()
        .find(|c| c.0 == "flat_then_peak")
        .expect("case")
        .1;
    for m in ContactPointMethod::ALL {
        assert_eq!(estimate_index(flat, m), Some(20), "{m}");
    }
}
