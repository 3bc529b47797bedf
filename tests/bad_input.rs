//! Bad input gives a per-curve result with a status and a reason that
//! names the curve, never a panic; a batch goes on with the next curve.

use afmfit::curve::{Curve, Metadata, Segment, SegmentKind};
use afmfit::fit::{EtaSource, FitOptions, Flag, Status};
use afmfit::models::ModelKind;
use afmfit::pipeline::{run_curve, PipelineOptions};
use afmfit::synth::{synthesize, SynthParams};

fn all_models() -> PipelineOptions {
    PipelineOptions {
        fits: ModelKind::ALL
            .iter()
            .map(|m| FitOptions::for_model(*m))
            .collect(),
        ..PipelineOptions::default()
    }
}

fn curve_with(segments: Vec<Segment>, meta: Metadata) -> Curve {
    Curve {
        source: "bad.csv".into(),
        index: 3,
        segments,
        meta,
    }
}

fn expect_status(curve: &Curve, status: Status, words: &str) {
    for r in run_curve(curve, &all_models()) {
        assert_eq!(r.status, status, "{}: {} ({})", r.model, r.status, r.reason);
        assert!(
            r.reason.contains("bad.csv#3"),
            "reason names the curve: {}",
            r.reason
        );
        assert!(
            r.reason.to_lowercase().contains(words),
            "reason {:?} says {words:?}",
            r.reason
        );
    }
}

fn ramp(n: usize) -> Segment {
    let mut s = Segment::new(SegmentKind::Approach);
    for i in 0..n {
        let x = 1e-6 - i as f64 * 2e-9;
        s.tip_position.push(x);
        s.force
            .push(if x < 0.0 { 1e-3 * (-x).powf(1.5) } else { 0.0 });
        s.time.push(i as f64 * 1e-3);
    }
    s
}

#[test]
fn empty_and_one_point_segments() {
    expect_status(
        &curve_with(vec![], Metadata::default()),
        Status::NoApproach,
        "no approach",
    );
    expect_status(
        &curve_with(
            vec![Segment::new(SegmentKind::Approach)],
            Metadata::default(),
        ),
        Status::Empty,
        "empty",
    );
    expect_status(
        &curve_with(vec![ramp(1)], Metadata::default()),
        Status::TooFewPoints,
        "1 finite point",
    );
}

#[test]
fn nan_everywhere_and_partly() {
    let mut s = ramp(800);
    s.force.iter_mut().for_each(|f| *f = f64::NAN);
    expect_status(
        &curve_with(vec![s], Metadata::default()),
        Status::Empty,
        "0 finite",
    );
    // Some NaN samples are dropped, the rest fits.
    let mut s = ramp(800);
    for i in (0..800).step_by(7) {
        s.force[i] = f64::NAN;
    }
    let r = run_curve(
        &curve_with(vec![s], Metadata::default()),
        &PipelineOptions {
            fits: vec![FitOptions::for_model(ModelKind::HertzPara)],
            ..PipelineOptions::default()
        },
    );
    assert_eq!(r[0].status, Status::Ok, "{}", r[0].reason);
}

#[test]
fn no_contact() {
    let mut s = ramp(800);
    for (i, f) in s.force.iter_mut().enumerate() {
        *f = 1e-12 * ((i * 7919) % 13) as f64; // flat noise
    }
    for r in run_curve(&curve_with(vec![s], Metadata::default()), &all_models()) {
        assert_eq!(r.status, Status::NoContact, "{}: {}", r.model, r.reason);
        assert!(r.reason.contains("baseline noise"), "{}", r.reason);
    }
}

#[test]
fn absurd_metadata_and_missing_calibration() {
    // Deflection needs a spring constant.
    let mut s = ramp(400);
    s.deflection = s.force.iter().map(|f| f / 0.05).collect();
    s.force.clear();
    expect_status(
        &curve_with(vec![s.clone()], Metadata::default()),
        Status::MissingMetadata,
        "metadata spring_constant",
    );
    let meta = Metadata {
        spring_constant: Some(-3.0),
        ..Metadata::default()
    };
    expect_status(
        &curve_with(vec![s.clone()], meta),
        Status::AbsurdMetadata,
        "spring constant",
    );
    let meta = Metadata {
        spring_constant: Some(0.05),
        tip_radius: Some(1e3),
        ..Metadata::default()
    };
    expect_status(
        &curve_with(vec![s.clone()], meta),
        Status::AbsurdMetadata,
        "tip radius",
    );
    let meta = Metadata {
        spring_constant: Some(0.05),
        speed_approach: Some(250.0),
        ..Metadata::default()
    };
    expect_status(
        &curve_with(vec![s], meta),
        Status::AbsurdMetadata,
        "velocity",
    );
    // Volts need a sensitivity too.
    let mut v = ramp(400);
    v.deflection_volts = v.force.iter().map(|f| f / 0.05 / 50e-9).collect();
    v.force.clear();
    let meta = Metadata {
        spring_constant: Some(0.05),
        ..Metadata::default()
    };
    expect_status(
        &curve_with(vec![v], meta),
        Status::MissingMetadata,
        "metadata sensitivity",
    );
}

#[test]
fn non_monotonic_height_and_missing_velocity() {
    let mut s = ramp(400);
    s.tip_position.reverse();
    expect_status(
        &curve_with(vec![s], Metadata::default()),
        Status::NonMonotonic,
        "does not decrease",
    );
    // KVM without time stamps or a velocity cannot run; elastic models can.
    let mut s = ramp(800);
    s.time.clear();
    let r = run_curve(&curve_with(vec![s], Metadata::default()), &all_models());
    for r in r {
        if r.model == ModelKind::Kvm {
            assert_eq!(r.status, Status::MissingVelocity, "{}", r.reason);
            assert!(r.reason.contains("preprocess.velocity"), "{}", r.reason);
        } else {
            assert_eq!(r.status, Status::Ok, "{}: {}", r.model, r.reason);
        }
    }
}

/// A synthetic curve whose file gives no speeds (so KVM's velocity comes
/// from its time stamps), its parameters, and KVM alone.
fn kvm_without_speeds() -> (SynthParams, Curve, PipelineOptions) {
    let p = SynthParams::default();
    let mut c = synthesize(&p, 5);
    c.meta.speed_approach = None;
    c.meta.speed_retract = None;
    let kvm = PipelineOptions {
        fits: vec![FitOptions::for_model(ModelKind::Kvm)],
        ..PipelineOptions::default()
    };
    (p, c, kvm)
}

fn approach_of(c: &mut Curve) -> &mut Segment {
    c.segments
        .iter_mut()
        .find(|s| s.kind == SegmentKind::Approach)
        .unwrap()
}

/// A few time stamps missing (NaN or infinite) do not cost KVM its
/// velocity: those samples are dropped, and the velocity is estimated
/// from the rest. With most stamps missing the time column is left out,
/// and KVM asks for the velocity.
#[test]
fn a_few_missing_time_stamps_still_give_the_velocity() {
    let (p, mut c, kvm) = kvm_without_speeds();
    let approach = approach_of(&mut c);
    let n = approach.time.len();
    approach.time[n / 3] = f64::NAN;
    approach.time[n / 3 + 1] = f64::INFINITY;
    approach.time[n / 2] = f64::NAN;
    let r = run_curve(&c, &kvm);
    assert_eq!(r[0].status, Status::Ok, "{}", r[0].reason);
    let ind = afmfit::preprocess::preprocess(&c, &kvm.preprocess).unwrap();
    assert_eq!(
        ind.velocity_source.as_deref(),
        Some("tip_position_over_time")
    );
    let v = ind.velocity.unwrap();
    assert!(
        (v - p.velocity).abs() < 0.02 * p.velocity,
        "velocity {v} m/s, synthesised at {} m/s",
        p.velocity
    );
    // Most stamps missing: no time column, no velocity.
    let approach = approach_of(&mut c);
    for t in approach.time.iter_mut().step_by(2) {
        *t = f64::NAN;
    }
    approach.time[1] = f64::NAN;
    let r = run_curve(&c, &kvm);
    assert_eq!(r[0].status, Status::MissingVelocity, "{}", r[0].reason);
    assert!(r[0].reason.contains("give time stamps"), "{}", r[0].reason);
    // Stamps all there but all equal: the reason says they give none.
    for s in c.segments.iter_mut() {
        s.time.iter_mut().for_each(|t| *t = 0.0);
    }
    let r = run_curve(&c, &kvm);
    assert_eq!(r[0].status, Status::MissingVelocity, "{}", r[0].reason);
    assert!(
        r[0].reason.contains("time stamps give none")
            && r[0].reason.contains("preprocess.velocity"),
        "{}",
        r[0].reason
    );
}

/// A few garbled time stamps (a counter reset to 0, a stray 1e308, a
/// flipped sign) in the approach neither cost KVM its velocity nor bend
/// it: those samples are left out as glitches, and the velocity is that of
/// the clean curve (a reset stamp used to move it by 17 %, a 1e308 one to
/// leave none).
#[test]
fn a_few_garbled_time_stamps_are_left_out_as_glitches() {
    let (_, clean, kvm) = kvm_without_speeds();
    let velocity = |c: &afmfit::curve::Curve| {
        let ind = afmfit::preprocess::preprocess(c, &kvm.preprocess).unwrap();
        (ind.velocity.unwrap(), ind.approach.len())
    };
    let (v_clean, n_clean) = velocity(&clean);
    for bad in [0.0, 1e308, -1e12] {
        let mut c = clean.clone();
        let approach = approach_of(&mut c);
        let n = approach.time.len();
        approach.time[n / 2] = bad;
        approach.time[n - 5] = bad;
        let r = run_curve(&c, &kvm);
        assert_eq!(r[0].status, Status::Ok, "{bad}: {}", r[0].reason);
        let (v, len) = velocity(&c);
        assert!(
            (v - v_clean).abs() < 1e-3 * v_clean,
            "{bad}: velocity {v} m/s, {v_clean} m/s without the glitches"
        );
        assert_eq!(len, n_clean - 2, "{bad}: the two samples left out");
    }
}

#[test]
fn mismatched_columns_and_garbage_never_panic() {
    let mut s = ramp(400);
    s.time.truncate(10);
    expect_status(
        &curve_with(vec![s], Metadata::default()),
        Status::LengthMismatch,
        "disagree",
    );
    // Deterministic garbage: huge, tiny, negative, infinite values.
    for seed in 0..50u64 {
        let mut s = ramp(64);
        let mut z = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        for i in 0..64 {
            z = z
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let v = f64::from_bits(z);
            match (z >> 60) % 3 {
                0 => s.force[i] = v,
                1 => s.tip_position[i] = v,
                _ => s.time[i] = v,
            }
        }
        let _ = run_curve(&curve_with(vec![s], Metadata::default()), &all_models());
    }
}

#[test]
fn retract_without_usable_jump_still_fits() {
    // A curve whose retract is only two points: η cannot come from the
    // jump, the fit falls back to η from the approach and says so.
    let mut c = synthesize(&SynthParams::default(), 5);
    c.segments[1].time.truncate(2);
    c.segments[1].tip_position.truncate(2);
    c.segments[1].force.truncate(2);
    c.segments[1].height_measured.truncate(2);
    let r = &run_curve(&c, &PipelineOptions::default())[0];
    assert_eq!(r.status, Status::Ok, "{}", r.reason);
    assert!(
        r.flags.contains(&Flag::EtaJumpUnavailable(String::new())),
        "{}",
        r.flags
    );
    assert_eq!(r.eta_source, Some(EtaSource::Fit));
}

/// A stepped ramp (approach, hold, approach, hold, retract, as Bruker's
/// ramp scripts): the retract turns around from the second approach, not
/// from the first one that is fitted, so its force jump says nothing of
/// it. KVM then fits η and says why; a hold alone between the approach
/// and the retract still gives η from the jump. Bruker's `Script.spm`
/// (shipped) is such a ramp.
#[test]
fn a_stepped_ramp_takes_eta_from_the_fit_not_from_a_jump_of_another_approach() {
    let c = synthesize(&SynthParams::default(), 5);
    let (approach, retract) = (c.segments[0].clone(), c.segments[1].clone());
    let hold = Segment::new(SegmentKind::Pause);
    let kvm = |segments: Vec<Segment>| {
        let c = Curve {
            segments,
            ..c.clone()
        };
        run_curve(&c, &PipelineOptions::default()).remove(0)
    };
    let r = kvm(vec![approach.clone(), hold.clone(), retract.clone()]);
    assert_eq!(r.status, Status::Ok, "{}", r.reason);
    assert_eq!(r.eta_source, Some(EtaSource::Jump), "{}", r.flags);
    let r = kvm(vec![
        approach.clone(),
        hold.clone(),
        approach,
        hold,
        retract,
    ]);
    assert_eq!(r.status, Status::Ok, "{}", r.reason);
    assert_eq!(r.eta_source, Some(EtaSource::Fit));
    assert!(r.flags.to_string().contains("stepped ramp"), "{}", r.flags);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let script = afmfit::formats::read_path(
        &root.join("tests/data/nanoscopepy_Script.spm"),
        &afmfit::formats::ReadOptions::default(),
    )
    .unwrap();
    let r = run_curve(&script[0], &PipelineOptions::default()).remove(0);
    assert_eq!(r.model, ModelKind::Kvm);
    assert_eq!(r.eta_source, Some(EtaSource::Fit), "{}", r.flags);
    assert!(r.flags.to_string().contains("stepped ramp"), "{}", r.flags);
}

/// A curve of two approach–retract cycles (a new approach after the
/// retract): the first cycle is fitted, as alone, and every fit says that
/// a later one was not. One cycle with a hold, or a stepped ramp, is one
/// cycle.
#[test]
fn later_cycles_are_named_in_the_flags() {
    let c = synthesize(&SynthParams::default(), 5);
    let (approach, retract) = (c.segments[0].clone(), c.segments[1].clone());
    let hold = Segment::new(SegmentKind::Pause);
    let with = |segments: Vec<Segment>| Curve {
        segments,
        ..c.clone()
    };
    let later = Flag::LaterCyclesNotFitted(String::new());
    let one = run_curve(&c, &all_models());
    let two = run_curve(
        &with(vec![
            approach.clone(),
            retract.clone(),
            hold.clone(),
            approach.clone(),
            retract.clone(),
        ]),
        &all_models(),
    );
    for (a, b) in one.iter().zip(&two) {
        assert_eq!(b.status, Status::Ok, "{}: {}", b.model, b.reason);
        assert!(b.flags.contains(&later), "{}: {}", b.model, b.flags);
        assert!(
            b.flags.to_string().contains("2 approach–retract cycles"),
            "{}",
            b.flags
        );
        assert!(!a.flags.contains(&later), "{}: {}", a.model, a.flags);
        assert_eq!(a.params, b.params, "{}: the first cycle, as alone", a.model);
    }
    for segments in [
        vec![approach.clone(), hold.clone(), retract.clone()],
        vec![approach.clone(), hold.clone(), approach, hold, retract],
    ] {
        for r in run_curve(&with(segments), &all_models()) {
            assert!(!r.flags.contains(&later), "{}: {}", r.model, r.flags);
        }
    }
}
