//! Parity with nanite on its own test curve (`fmt-jpk-fd_spot3-0192`,
//! shipped in `tests/data`): the values nanite's test suite pins
//! (`../shared/spec/incumbent.md` §3.1), with nanite's tolerances. nanite's
//! defaults there: R = 10 µm, ν = 0.5, baseline offset fitted, no tilt, no
//! contact-point weighting unless stated.

use super::util::{read_table, shared, shipped};
use afmfit::fit::{FitOptions, FitRow, FixedParams};
use afmfit::formats::{read_path, ReadOptions};
use afmfit::models::ModelKind;
/// The flat row of a fit: these tests compare the table's numbers.
fn fit(ind: &afmfit::preprocess::Indentation, opts: &FitOptions) -> FitRow {
    FitRow::from(afmfit::fit::fit(ind, opts))
}

fn fit_with_range(
    ind: &afmfit::preprocess::Indentation,
    opts: &FitOptions,
    range: &afmfit::preprocess::FitRange,
) -> FitRow {
    FitRow::from(afmfit::pipeline::fit_with_range(ind, opts, range))
}
use afmfit::preprocess::contact_point::deviation_from_baseline;
use afmfit::preprocess::{
    preprocess, FitRange, GeometryOptions, Indentation, PreprocessOptions, SplitMode,
};

fn spot3() -> afmfit::curve::Curve {
    read_path(
        &shipped("fmt-jpk-fd_spot3-0192.jpk-force"),
        &ReadOptions::default(),
    )
    .expect("spot3 reads")
    .remove(0)
}

/// nanite's `compute_tip_position` only (no offset correction).
fn cti(geometry: GeometryOptions) -> Indentation {
    preprocess(
        &spot3(),
        &PreprocessOptions {
            correct_offset: false,
            tip_radius: Some(10e-6),
            geometry,
            ..PreprocessOptions::default()
        },
    )
    .expect("preprocesses")
}

fn hertz(fixed: FixedParams) -> FitOptions {
    FitOptions {
        fit_tilt: false,
        fixed,
        ..FitOptions::for_model(ModelKind::HertzPara)
    }
}

fn close(what: &str, got: Option<f64>, want: f64, atol: f64, rtol: f64) {
    let g = got.unwrap_or(f64::NAN);
    assert!(
        (g - want).abs() <= atol + rtol * want.abs(),
        "{what}: got {g:e}, nanite pins {want:e} (atol {atol:e}, rtol {rtol:e})"
    );
}

#[test]
fn tip_position_matches_nanite_exactly() {
    let ind = cti(GeometryOptions::default());
    assert_eq!(ind.approach.tip_position[0], 2.2803841798545836e-05);
    // correct_tip_offset (deviation_from_baseline): tip − tip at the estimate.
    let c = ind.contact_estimate.expect("estimate");
    close(
        "tip after cto",
        Some(ind.approach.tip_position[0] - c),
        4.765854684370548e-06,
        0.0,
        1e-12,
    );
}

#[test]
fn split_at_turning_point_gives_nanite_approach_length() {
    let opts = PreprocessOptions {
        correct_offset: false,
        split: SplitMode::TurningPoint,
        ..PreprocessOptions::default()
    };
    let ind = preprocess(&spot3(), &opts).expect("preprocesses");
    assert_eq!(ind.approach.len(), 2006);
    assert_eq!(cti(GeometryOptions::default()).approach.len(), 2000);
}

#[test]
fn hertz_para_full_absolute_and_relative_ranges() {
    let ind = cti(GeometryOptions::default());
    let r = fit(&ind, &hertz(FixedParams::default()));
    close(
        "cp full",
        r.contact_point_m,
        1.802931023582261e-05,
        2e-10,
        0.0,
    );
    close("E full", r.E_Pa, 14741.958242422093, 1.0, 0.0);

    let mut abs = ind.clone();
    abs.range = (17e-6, 19e-6);
    let r = fit(&abs, &hertz(FixedParams::default()));
    close(
        "cp 17-19 µm",
        r.contact_point_m,
        1.8028461828272924e-05,
        1e-8,
        1e-5,
    );
    close("E 17-19 µm", r.E_Pa, 14838.89245576058, 3.0, 0.0);

    let r = fit_with_range(
        &ind,
        &hertz(FixedParams::default()),
        &FitRange::RelativeToContact {
            min: -2e-6,
            max: 1e-6,
        },
    );
    close(
        "cp relative",
        r.contact_point_m,
        1.8028478083499856e-05,
        1e-8,
        1e-5,
    );
    // nanite's own pin for this case moved between its versions (14839.82
    // with rtol 1e-5 in older tests, 14838.01 with atol 2 at HEAD): which
    // points fall in a contact-relative range hinges on the last digits of
    // the contact point. Accept the span of nanite's answers plus its atol.
    let e = r.E_Pa.unwrap_or(f64::NAN);
    assert!(
        (14838.010069354472 - 2.0..=14839.821714634612 + 2.0).contains(&e),
        "E relative {e}"
    );
}

#[test]
fn deformation_factor_scales_as_nanite_gcf_k() {
    for k in [0.1, 0.23, 0.3, 1.0 / std::f64::consts::PI, 0.5, 0.6, 1.0] {
        let ind = cti(GeometryOptions {
            deformation_factor: Some(k),
            ..GeometryOptions::default()
        });
        let r = fit(&ind, &hertz(FixedParams::default()));
        close(
            &format!("cp at K={k}"),
            r.contact_point_m,
            1.802931023582261e-05,
            2e-11,
            0.0,
        );
        close(
            &format!("E at K={k}"),
            r.E_Pa,
            14741.950622347102 * k.powf(-1.5),
            0.0,
            1e-4,
        );
    }
}

#[test]
fn weighted_fit_with_fixed_baseline_matches_nanite() {
    let ind = cti(GeometryOptions::default());
    let r = fit(
        &ind,
        &FitOptions {
            weight_cp: 1e-6,
            ..hertz(FixedParams {
                baseline: Some(0.0),
                ..FixedParams::default()
            })
        },
    );
    close(
        "E (baseline 0, weight_cp 1 µm)",
        r.E_Pa,
        1584.8941261696934,
        1.0,
        0.0,
    );
}

/// nanite's comparisons with the JPK data processing software: approach
/// after compute_tip_position + correct_force_offset, cropped to its last
/// 3·(N − idp) points, baseline fixed at 0, no weighting.
fn jpk_dp(model: ModelKind, geometry: GeometryOptions, radius: f64) -> FitRow {
    let curve = spot3();
    let mut ind = preprocess(
        &curve,
        &PreprocessOptions {
            tip_radius: Some(radius),
            geometry,
            ..PreprocessOptions::default()
        },
    )
    .expect("preprocesses");
    let n = ind.approach.len();
    let (idp, _, _) = deviation_from_baseline(&ind.approach.force).expect("contact estimate");
    let start = n - 3 * (n - idp);
    let xs = &ind.approach.tip_position[start..];
    let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    ind.range = (lo, hi);
    fit(
        &ind,
        &FitOptions {
            fit_tilt: false,
            fixed: FixedParams {
                baseline: Some(0.0),
                ..FixedParams::default()
            },
            ..FitOptions::for_model(model)
        },
    )
}

#[test]
fn models_agree_with_jpk_data_processing_as_nanite_pins() {
    let deg = |d: f64| d.to_radians();
    let r = jpk_dp(
        ModelKind::HertzCone,
        GeometryOptions {
            cone_half_angle: Some(deg(30.0)),
            ..GeometryOptions::default()
        },
        10e-6,
    );
    close("cone E", r.E_Pa, 348.6e3, 0.0, 8e-2);
    close("cone cp", r.contact_point_m, 18.06e-6, 0.0, 4e-3);
    let r = jpk_dp(ModelKind::HertzPara, GeometryOptions::default(), 40e-9);
    close("paraboloid E", r.E_Pa, 233.1e3, 0.0, 2e-3);
    close("paraboloid cp", r.contact_point_m, 18.03e-6, 0.0, 4e-5);
    let r = jpk_dp(
        ModelKind::HertzPyr3s,
        GeometryOptions {
            pyramid_face_angle: Some(deg(20.0)),
            ..GeometryOptions::default()
        },
        10e-6,
    );
    close("pyramid E", r.E_Pa, 396.1e3, 0.0, 8e-2);
    close("pyramid cp", r.contact_point_m, 18.06e-6, 0.0, 4e-3);
    let r = jpk_dp(ModelKind::SneddonSpher, GeometryOptions::default(), 10e-6);
    close("sneddon E", r.E_Pa, 14.94e3, 0.0, 1e-1);
    close("sneddon cp", r.contact_point_m, 18.04e-6, 0.0, 4e-3);
}

#[test]
fn force_map_reference_points_sneddon_approx() {
    let Some(dir) = shared("force_map_reference_points", "real") else {
        return;
    };
    let _ = read_table; // (tables not needed here)
    let curves = read_path(
        &dir.join("fmt-jpk-fd_map-data-reference-points.jpk-force-map"),
        &ReadOptions::default(),
    )
    .expect("map reads");
    let mut e: Vec<f64> = curves
        .iter()
        .map(|c| {
            let ind = preprocess(
                c,
                &PreprocessOptions {
                    tip_radius: Some(18.64e-6),
                    ..PreprocessOptions::default()
                },
            )
            .expect("preprocesses");
            let r = fit(
                &ind,
                &FitOptions {
                    weight_cp: 2e-6,
                    fit_tilt: false,
                    fixed: FixedParams {
                        baseline: Some(0.0),
                        ..FixedParams::default()
                    },
                    ..FitOptions::for_model(ModelKind::SneddonSpherApprox)
                },
            );
            r.E_Pa.unwrap_or(f64::NAN)
        })
        .collect();
    e.sort_by(f64::total_cmp);
    // nanite: white 46.61 Pa, gray 57.63 Pa (rtol 1e-2), background 17608.12 Pa (atol 4).
    close("white E", Some(e[0]), 46.61406865570242, 0.0, 1e-2);
    close("gray E", Some(e[1]), 57.62946472325552, 0.0, 1e-2);
    close("background E", Some(e[2]), 17608.123636775974, 4.0, 0.0);
}
