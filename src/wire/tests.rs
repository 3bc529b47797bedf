use super::*;
use crate::curve::SegmentKind;

fn sample(n: usize) -> SegmentMsg {
    let mut m = SegmentMsg::new("inst-1", "map/0007", 7, SegmentKind::Approach, 41);
    let x: Vec<f64> = (0..n).map(|i| 2e-6 - i as f64 * 1.0e-9 / 3.0).collect();
    let f: Vec<f64> = x
        .iter()
        .map(|x| {
            if *x < 0.0 {
                3e-3 * (-x).powf(1.5)
            } else {
                1e-12 * x.sin()
            }
        })
        .collect();
    m.height_measured_m = Some(x);
    m.force_N = Some(f);
    m.time_s = Some((0..n).map(|i| i as f64 / 2048.0).collect());
    m.spring_constant_N_per_m = Some(0.0412);
    m.tip_radius_m = Some(2.5e-6);
    m.speed_m_per_s = Some(5e-6);
    m.grid_index = Some([3, 9]);
    m.timestamp_ns = Some(1_765_000_000_123_456_789);
    m
}

#[test]
fn both_encodings_round_trip_every_bit() {
    let mut m = sample(2000);
    // Awkward values: subnormal, negative zero, extremes.
    if let Some(f) = m.force_N.as_mut() {
        f[0] = 5e-324;
        f[1] = -0.0;
        f[2] = f64::MAX;
        f[3] = 1.0 / 3.0;
    }
    for enc in [WireEncoding::Json, WireEncoding::Cbor] {
        let back = SegmentMsg::decode(&m.encode(enc), enc).unwrap();
        assert_eq!(back, m, "{enc:?}");
        let bits = |v: &Option<Vec<f64>>| {
            v.as_ref()
                .unwrap()
                .iter()
                .map(|x| x.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&back.force_N), bits(&m.force_N), "{enc:?}");
    }
}

#[test]
fn cbor_is_compact() {
    let m = sample(2000);
    let cbor = m.encode(WireEncoding::Cbor).len();
    // three columns of 2,000 f64 = 48,000 bytes, plus a few hundred of keys
    assert!(cbor < 48_000 + 600, "{cbor}");
    assert!(m.encode(WireEncoding::Json).len() > 2 * cbor);
}

/// CBOR written the way another language's library would: plain number
/// arrays, float32 typed arrays, big-endian float64.
#[test]
fn cbor_from_other_writers_decodes() {
    use ciborium::Value;
    let text = |s: &str| Value::Text(s.into());
    let heights = [2e-6f64, 1e-6, 0.0, -1e-6];
    let forces = [0.0f32, 0.0, 1e-9, 2e-9];
    let mut be = Vec::new();
    for h in heights {
        be.extend_from_slice(&h.to_be_bytes());
    }
    let mut f32le = Vec::new();
    for f in forces {
        f32le.extend_from_slice(&f.to_le_bytes());
    }
    let map = |h: Value, f: Value| {
        Value::Map(vec![
            (text("schema_version"), Value::Integer(1.into())),
            (text("instrument"), text("py")),
            (text("curve_id"), text("c")),
            (text("curve_index"), Value::Integer(0.into())),
            (text("segment_index"), Value::Integer(0.into())),
            (text("kind"), text("approach")),
            (text("seq"), Value::Integer(0.into())),
            (text("height_measured_m"), h),
            (text("force_N"), f),
        ])
    };
    let plain = map(
        Value::Array(heights.iter().map(|h| Value::Float(*h)).collect()),
        Value::Array(vec![
            Value::Integer(0.into()),
            Value::Integer(0.into()),
            Value::Float(1e-9),
            Value::Float(2e-9),
        ]),
    );
    let typed = map(
        Value::Tag(82, Box::new(Value::Bytes(be))),
        Value::Tag(85, Box::new(Value::Bytes(f32le))),
    );
    for v in [plain, typed] {
        let mut bytes = Vec::new();
        ciborium::into_writer(&v, &mut bytes).unwrap();
        let m = SegmentMsg::decode(&bytes, WireEncoding::Cbor).unwrap();
        assert_eq!(m.height_measured_m.as_deref(), Some(&heights[..]));
        let f = m.force_N.unwrap();
        assert!((f[3] - 2e-9).abs() < 1e-15, "{f:?}");
    }
}

#[test]
fn bad_messages_get_reasons() {
    let good = String::from_utf8(sample(4).encode(WireEncoding::Json)).unwrap();
    let cases: Vec<(String, &str)> = vec![
        ("{not json".into(), "malformed"),
        (good.replace("\"seq\":41", "\"seq\":\"x\""), "malformed"),
        (
            good.replace("\"seq\":41", "\"seq\":41,\"colour\":1"),
            "unknown field",
        ),
        (
            good.replace("\"schema_version\":1", "\"schema_version\":7"),
            "schema_version 7",
        ),
        (
            good.replace("\"kind\":\"approach\"", "\"kind\":\"sideways\""),
            "sideways",
        ),
        (
            good.replace("\"instrument\":\"inst-1\"", "\"instrument\":\"a/b\""),
            "instrument id",
        ),
        (
            good.replace("\"force_N\":[", "\"force_N\":[1.0,"),
            "has 5 samples",
        ),
    ];
    for (text, want) in cases {
        let e = SegmentMsg::decode(text.as_bytes(), WireEncoding::Json).unwrap_err();
        assert!(e.to_string().contains(want), "{want}: {e}");
    }
    // CBOR: truncated, not a map, NaN in a scalar, duplicate key, typed
    // array of the wrong size, wrong version.
    let cbor = sample(4).encode(WireEncoding::Cbor);
    for cut in [0, 1, cbor.len() / 2, cbor.len() - 1] {
        assert!(SegmentMsg::decode(&cbor[..cut], WireEncoding::Cbor).is_err());
    }
    let enc = |v: ciborium::Value| {
        let mut b = Vec::new();
        ciborium::into_writer(&v, &mut b).unwrap();
        b
    };
    let mut value: ciborium::Value = ciborium::from_reader(&cbor[..]).unwrap();
    let entries = value.as_map_mut().unwrap();
    let i = entries
        .iter()
        .position(|(k, _)| k.as_text() == Some("spring_constant_N_per_m"))
        .unwrap();
    entries[i].1 = ciborium::Value::Float(f64::NAN);
    let e = SegmentMsg::decode(&enc(value.clone()), WireEncoding::Cbor).unwrap_err();
    assert!(e.to_string().contains("not a finite number"), "{e}");
    let entries = value.as_map_mut().unwrap();
    entries[i].1 = ciborium::Value::Float(0.05);
    let dup = entries[0].clone();
    entries.push(dup);
    let e = SegmentMsg::decode(&enc(value.clone()), WireEncoding::Cbor).unwrap_err();
    assert!(e.to_string().contains("duplicate"), "{e}");
    entries_pop(&mut value);
    let entries = value.as_map_mut().unwrap();
    let j = entries
        .iter()
        .position(|(k, _)| k.as_text() == Some("force_N"))
        .unwrap();
    entries[j].1 = ciborium::Value::Tag(86, Box::new(ciborium::Value::Bytes(vec![0; 12])));
    let e = SegmentMsg::decode(&enc(value.clone()), WireEncoding::Cbor).unwrap_err();
    assert!(e.to_string().contains("whole number"), "{e}");
    let e = SegmentMsg::decode(&enc(ciborium::Value::Integer(3.into())), WireEncoding::Cbor)
        .unwrap_err();
    assert!(e.to_string().contains("not a map"), "{e}");
}

fn entries_pop(v: &mut ciborium::Value) {
    v.as_map_mut().unwrap().pop();
}

#[test]
fn missing_columns_and_empty_segments() {
    let mut m = sample(3);
    m.force_N = None;
    let e = SegmentMsg::decode(&m.encode(WireEncoding::Json), WireEncoding::Json).unwrap_err();
    assert!(e.to_string().contains("no force column"), "{e}");
    // Empty segments decode (the pipeline rejects them naming the curve).
    let mut m = sample(0);
    m.time_s = None;
    assert!(
        SegmentMsg::decode(&m.encode(WireEncoding::Cbor), WireEncoding::Cbor)
            .unwrap()
            .is_empty()
    );
}

#[test]
fn curves_become_segments_and_back() {
    let curve = crate::synth::synthesize(&crate::synth::SynthParams::default(), 5);
    let msgs = SegmentMsg::from_curve(&curve, "synth", "c5", 100);
    assert_eq!(msgs.len(), curve.segments.len());
    assert_eq!(msgs[0].seq, 100);
    assert!(msgs.last().unwrap().completes_curve());
    for (m, s) in msgs.iter().zip(&curve.segments) {
        assert_eq!(&m.to_segment(), s);
    }
    let mut meta = crate::curve::Metadata::default();
    for m in &msgs {
        m.apply_metadata(&mut meta);
    }
    assert_eq!(meta.spring_constant, curve.meta.spring_constant);
    assert_eq!(meta.speed_approach, curve.meta.speed_approach);
}

#[test]
fn encodings_name_themselves() {
    for e in [WireEncoding::Json, WireEncoding::Cbor] {
        assert_eq!(WireEncoding::from_mime(e.mime()), Some(e));
        assert_eq!(WireEncoding::from_mcap(e.mcap()), Some(e));
    }
    assert_eq!(
        WireEncoding::from_mime("application/json;afmfit.Segment"),
        Some(WireEncoding::Json)
    );
    assert_eq!(WireEncoding::from_mime("text/plain"), None);
}

#[test]
fn committed_schemas_match_the_types() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("schemas");
    let bless = std::env::var_os("AFMFIT_BLESS").is_some();
    for s in schema::all() {
        let path = dir.join(format!("{}.json", s.name));
        if bless {
            std::fs::write(&path, &s.json).unwrap();
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_else(|e| {
            panic!(
                "{}: {e} (AFMFIT_BLESS=1 cargo test writes it)",
                path.display()
            )
        });
        assert_eq!(
            committed,
            s.json,
            "{} differs from the Rust types; AFMFIT_BLESS=1 cargo test rewrites it",
            path.display()
        );
        assert!(
            !s.json.contains("$ref"),
            "{}: subschemas must be inlined",
            s.name
        );
    }
}

#[test]
fn messages_validate_against_their_schemas() {
    let validator = |name: &str| {
        let s = schema::by_name(name).unwrap();
        jsonschema::validator_for(&serde_json::from_str(&s.json).unwrap()).unwrap()
    };
    let seg = validator("afmfit.Segment");
    let good: serde_json::Value =
        serde_json::from_slice(&sample(5).encode(WireEncoding::Json)).unwrap();
    assert!(seg.is_valid(&good));
    let mut bad = good.clone();
    bad["kind"] = "sideways".into();
    assert!(!seg.is_valid(&bad));
    let mut bad = good.clone();
    bad["colour"] = 1.into();
    assert!(
        !seg.is_valid(&bad),
        "unknown fields must be refused by the schema too"
    );

    let curve = crate::synth::synthesize(&crate::synth::SynthParams::default(), 1);
    let opts = crate::pipeline::PipelineOptions::default();
    let result = crate::pipeline::run_curve(&curve, &opts).remove(0);
    let fit = FitMsg {
        schema_version: SCHEMA_VERSION,
        fitter: "f".into(),
        instrument: "i".into(),
        curve_id: "c".into(),
        curve_index: 0,
        source: None,
        grid_index: None,
        stage: Stage::Final,
        seq: 1,
        received_ns: 2,
        fitted_ns: 3,
        result: result.into(),
    };
    let v = serde_json::to_value(&fit).unwrap();
    assert!(validator("afmfit.Fit").is_valid(&v), "{v}");
    let back: FitMsg = serde_json::from_value(v).unwrap();
    assert_eq!(back, fit);
}
