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
    assert!(
        e.to_string()
            .contains("spring_constant_N_per_m: NaN is not a finite number"),
        "{e}"
    );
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
    assert!(
        e.to_string()
            .contains("force_N: typed array of 12 bytes is not a whole number"),
        "{e}"
    );
    let e = SegmentMsg::decode(&enc(ciborium::Value::Integer(3.into())), WireEncoding::Cbor)
        .unwrap_err();
    assert!(e.to_string().contains("not a map"), "{e}");
}

fn entries_pop(v: &mut ciborium::Value) {
    v.as_map_mut().unwrap().pop();
}

fn cbor(v: &ciborium::Value) -> Vec<u8> {
    let mut b = Vec::new();
    ciborium::into_writer(v, &mut b).unwrap();
    b
}

/// The identity fields of a segment, as CBOR map entries.
fn cbor_identity() -> Vec<(ciborium::Value, ciborium::Value)> {
    use ciborium::Value;
    let text = |s: &str| Value::Text(s.into());
    vec![
        (text("schema_version"), Value::Integer(1.into())),
        (text("instrument"), text("py")),
        (text("curve_id"), text("c")),
        (text("curve_index"), Value::Integer(0.into())),
        (text("segment_index"), Value::Integer(0.into())),
        (text("kind"), text("approach")),
        (text("seq"), Value::Integer(0.into())),
    ]
}

/// Our CBOR read back by ciborium's generic reader (as another library
/// would read it): the JSON's keys in the same order, every column a
/// tag-86 byte string of the samples in little endian, the scalars the
/// JSON's values.
#[test]
fn cbor_is_the_json_map_with_typed_array_columns() {
    use ciborium::Value;
    let m = sample(40);
    let json: serde_json::Value = serde_json::from_slice(&m.encode(WireEncoding::Json)).unwrap();
    let json = json.as_object().unwrap();
    let value: Value = ciborium::from_reader(&m.encode(WireEncoding::Cbor)[..]).unwrap();
    let entries = value.as_map().unwrap();
    let keys: Vec<&str> = entries.iter().map(|(k, _)| k.as_text().unwrap()).collect();
    assert_eq!(keys, json.keys().map(String::as_str).collect::<Vec<_>>());
    for (k, v) in entries {
        let k = k.as_text().unwrap();
        if let Some(c) = m.column(k) {
            let Value::Tag(86, inner) = v else {
                panic!("{k}: {v:?}")
            };
            let le: Vec<u8> = c.iter().flat_map(|x| x.to_le_bytes()).collect();
            assert_eq!(inner.as_bytes(), Some(&le), "{k}");
        } else {
            let back: serde_json::Value = v.deserialized().unwrap();
            assert_eq!(&back, &json[k], "{k}");
        }
    }
}

/// Every accepted form of a column gives the same samples: the four
/// typed-array tags (bit for bit where the width allows) and plain
/// arrays of integers and half, single and double floats.
#[test]
fn cbor_columns_in_every_form_decode() {
    use ciborium::Value;
    let xs = [0.0, -1.5e-9, 3.25, f64::MIN_POSITIVE, 1e300, -0.0];
    let tagged = |t: u64, b: Vec<u8>| Value::Tag(t, Box::new(Value::Bytes(b)));
    let decode = |column: Value| {
        let mut entries = cbor_identity();
        entries.push((Value::Text("force_N".into()), column));
        entries.push((
            Value::Text("tip_position_m".into()),
            Value::Array(vec![Value::Integer(0.into()); 6]),
        ));
        let m = SegmentMsg::decode(&cbor(&Value::Map(entries)), WireEncoding::Cbor)
            .unwrap_or_else(|e| panic!("{e}"));
        m.force_N.unwrap()
    };
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let f32s: Vec<f64> = xs.iter().map(|&x| f64::from(x as f32)).collect();
    let le = tagged(86, xs.iter().flat_map(|x| x.to_le_bytes()).collect());
    let be = tagged(82, xs.iter().flat_map(|x| x.to_be_bytes()).collect());
    assert_eq!(bits(&decode(le)), bits(&xs));
    assert_eq!(bits(&decode(be)), bits(&xs));
    let le32 = tagged(
        85,
        xs.iter().flat_map(|&x| (x as f32).to_le_bytes()).collect(),
    );
    let be32 = tagged(
        81,
        xs.iter().flat_map(|&x| (x as f32).to_be_bytes()).collect(),
    );
    assert_eq!(bits(&decode(le32)), bits(&f32s));
    assert_eq!(bits(&decode(be32)), bits(&f32s));
    // ciborium writes each float in its shortest exact form: 1.0 and
    // 2^-24 as half, 0.1f32 as single, 1e-9 as double.
    let plain = Value::Array(vec![
        Value::Integer(3.into()),
        Value::Integer((-70_000i64).into()),
        Value::Float(1.0),
        Value::Float(5.960464477539063e-8),
        Value::Float(f64::from(0.1f32)),
        Value::Float(1e-9),
    ]);
    let want = [
        3.0,
        -70_000.0,
        1.0,
        5.960464477539063e-8,
        f64::from(0.1f32),
        1e-9,
    ];
    assert_eq!(bits(&decode(plain)), bits(&want));
    // Half floats written by hand: -2, 65504, +inf (a column may hold
    // non-finite samples; the pipeline refuses them naming the curve).
    let mut entries = cbor(&Value::Map(cbor_identity()));
    entries[0] += 2; // two more entries
    for (key, column) in [
        (
            "force_N",
            &[0x83, 0xf9, 0xc0, 0x00, 0xf9, 0x7b, 0xff, 0xf9, 0x7c, 0x00][..],
        ),
        ("tip_position_m", &[0x83, 0, 0, 0][..]),
    ] {
        entries.push(0x60 + key.len() as u8);
        entries.extend_from_slice(key.as_bytes());
        entries.extend_from_slice(column);
    }
    let m = SegmentMsg::decode(&entries, WireEncoding::Cbor).unwrap();
    assert_eq!(m.force_N, Some(vec![-2.0, 65504.0, f64::INFINITY]));
    // Indefinite-length map and arrays.
    let mut indefinite = vec![0xbf];
    indefinite.extend_from_slice(&entries[1..]);
    indefinite.push(0xff);
    assert_eq!(
        SegmentMsg::decode(&indefinite, WireEncoding::Cbor).unwrap(),
        m
    );
}

#[test]
fn cbor_float_scalars_take_integers_and_must_be_finite() {
    use ciborium::Value;
    let with = |v: Value| {
        let mut entries = cbor_identity();
        for (k, c) in [("force_N", 1e-9), ("height_piezo_m", 1e-6)] {
            entries.push((Value::Text(k.into()), Value::Array(vec![Value::Float(c)])));
        }
        entries.push((Value::Text("sampling_rate_Hz".into()), v));
        SegmentMsg::decode(&cbor(&Value::Map(entries)), WireEncoding::Cbor)
    };
    let m = with(Value::Integer(2048.into())).unwrap();
    assert_eq!(m.sampling_rate_Hz, Some(2048.0));
    assert_eq!(with(Value::Null).unwrap().sampling_rate_Hz, None);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let e = with(Value::Float(bad)).unwrap_err().to_string();
        assert!(
            e.contains("sampling_rate_Hz") && e.contains("is not a finite number"),
            "{e}"
        );
    }
    for bad in [
        Value::Text("2048".into()),
        Value::Tag(1, Box::new(Value::Float(2.0))),
    ] {
        let e = with(bad).unwrap_err().to_string();
        assert!(
            e.contains("sampling_rate_Hz") && e.contains("expected a finite number"),
            "{e}"
        );
    }
    // A non-finite scalar is written as null (as JSON writes it), so the
    // message still decodes, without it.
    let mut m = sample(3);
    m.spring_constant_N_per_m = Some(f64::NAN);
    for enc in [WireEncoding::Json, WireEncoding::Cbor] {
        let back = SegmentMsg::decode(&m.encode(enc), enc).unwrap();
        assert_eq!(back.spring_constant_N_per_m, None, "{enc:?}");
    }
}

#[test]
fn cbor_column_errors_name_the_field_and_the_reason() {
    use ciborium::Value;
    let tagged = |t: u64, v: Value| Value::Tag(t, Box::new(v));
    let cases = [
        (
            tagged(86, Value::Bytes(vec![0; 12])),
            "typed array of 12 bytes is not a whole number of 8-byte floats",
        ),
        (
            tagged(85, Value::Bytes(vec![0; 6])),
            "typed array of 6 bytes is not a whole number of 4-byte floats",
        ),
        (
            tagged(64, Value::Bytes(vec![0; 8])),
            "tag 64 is not a float typed array",
        ),
        (
            tagged(86, Value::Array(vec![Value::Float(1.0)])),
            "expected a byte string under tag 86",
        ),
        (
            Value::Bytes(vec![0; 8]),
            "a byte string without a typed-array tag",
        ),
        (
            Value::Array(vec![Value::Float(1.0), Value::Text("x".into())]),
            "expected a number",
        ),
        (
            Value::Array(vec![tagged(86, Value::Bytes(vec![0; 8]))]),
            "expected a number",
        ),
        (Value::Integer(3.into()), "expected an array of numbers"),
        (Value::Bool(true), "expected an array of numbers"),
    ];
    for (column, want) in cases {
        let mut entries = cbor_identity();
        entries.push((Value::Text("force_N".into()), column));
        entries.push((
            Value::Text("height_piezo_m".into()),
            Value::Array(vec![Value::Float(0.0)]),
        ));
        let e = SegmentMsg::decode(&cbor(&Value::Map(entries)), WireEncoding::Cbor)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("malformed cbor message: force_N"), "{e}");
        assert!(e.contains(want), "{want}: {e}");
    }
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

/// Named segments (issue 17): the name and the modulation travel in
/// optional fields; a segment without them encodes as before, and
/// messages written before the fields existed (the fuzz seeds) decode.
#[test]
fn named_segments_travel_in_optional_fields() {
    let mut m = sample(50);
    m.kind = SegmentKind::Pause;
    m.name = Some("modulation".into());
    m.modulation_frequency_Hz = Some(300.0);
    m.modulation_amplitude_m = Some(1.5000000000000002e-8);
    for enc in [WireEncoding::Json, WireEncoding::Cbor] {
        let back = SegmentMsg::decode(&m.encode(enc), enc).unwrap();
        assert_eq!(back, m, "{enc:?}");
    }
    let seg = m.to_segment();
    assert_eq!(seg.name.as_deref(), Some("modulation"));
    assert_eq!(
        seg.modulation,
        Some(crate::curve::Modulation {
            frequency: 300.0,
            amplitude: Some(1.5000000000000002e-8)
        })
    );
    let json = String::from_utf8(sample(5).encode(WireEncoding::Json)).unwrap();
    assert!(
        !json.contains("name") && !json.contains("modulation"),
        "{json}"
    );
    let s = schema::segment();
    let v = jsonschema::validator_for(&serde_json::from_str(&s.json).unwrap()).unwrap();
    let named: serde_json::Value = serde_json::from_slice(&m.encode(WireEncoding::Json)).unwrap();
    assert!(v.is_valid(&named), "{named}");
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    for (file, enc) in [
        ("segment_json/seed-approach.json", WireEncoding::Json),
        ("segment_cbor/seed-approach-f64le.cbor", WireEncoding::Cbor),
    ] {
        let bytes = std::fs::read(dir.join(file)).unwrap();
        let old = SegmentMsg::decode(&bytes, enc).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(old.name, None, "{file}");
        assert_eq!(old.modulation_frequency_Hz, None, "{file}");
    }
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

/// A status or flag added to the code is documented where users look: the
/// Fit schema's `flags` field (generated from `FitRow`) and README's
/// status and flag table.
#[test]
fn every_status_and_flag_is_in_the_schema_and_the_readme() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let fit: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("schemas/afmfit.Fit.json")).unwrap(),
    )
    .unwrap();
    let flags_doc = fit["properties"]["flags"]["description"].as_str().unwrap();
    for f in crate::fit::Flag::every_kind() {
        let code = format!("`{}`", f.name());
        assert!(
            flags_doc.contains(&code),
            "{code} missing from the Fit schema's flags"
        );
        assert!(
            readme.contains(&format!("| {code} |")),
            "{code} missing from README's table"
        );
    }
    for s in crate::fit::Status::ALL {
        let code = format!("| `{}` |", s.code());
        assert!(readme.contains(&code), "{code} missing from README's table");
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
        position_m: None,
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

/// What Foxglove's `parseJsonSchema` accepts (Foxglove Studio 1.48 and
/// Lichtblick, `packages/mcap-support/src/parseJsonSchema.ts`): `Err` names
/// the first field that would make it refuse the whole channel.
fn foxglove_accepts(schema: &serde_json::Value, path: &str) -> Result<(), String> {
    if schema["type"] != "object" {
        return Err(format!("{path}: type {} is not \"object\"", schema["type"]));
    }
    let props = schema["properties"]
        .as_object()
        .ok_or(format!("{path}: an object without properties"))?;
    for (name, field) in props {
        let at = format!("{path}.{name}");
        if let Some(alts) = field["oneOf"].as_array() {
            if alts.iter().all(|a| a["const"].is_number()) {
                continue;
            }
            return Err(format!("{at}: oneOf alternatives must have number values"));
        }
        match field["type"].as_str() {
            Some("boolean" | "string" | "number" | "integer") => {}
            Some("object") => foxglove_accepts(field, &at)?,
            Some("array") => match field["items"]["type"].as_str() {
                Some("boolean" | "string" | "number" | "integer") => {}
                Some("object") => foxglove_accepts(&field["items"], &at)?,
                _ => {
                    return Err(format!(
                        "{at}: array items of type {}",
                        field["items"]["type"]
                    ))
                }
            },
            _ => return Err(format!("{at}: unsupported type {}", field["type"])),
        }
    }
    Ok(())
}

#[test]
fn foxglove_reads_every_schema_in_its_foxglove_form() {
    for s in schema::all() {
        let plain: serde_json::Value = serde_json::from_str(&s.json).unwrap();
        let fox: serde_json::Value = serde_json::from_str(&s.for_foxglove()).unwrap();
        if let Err(e) = foxglove_accepts(&fox, s.name) {
            panic!("Foxglove would refuse {}: {e}", s.name);
        }
        // Only `type` and `enum` change: same fields, same descriptions.
        assert_eq!(
            plain["properties"]
                .as_object()
                .unwrap()
                .keys()
                .collect::<Vec<_>>(),
            fox["properties"]
                .as_object()
                .unwrap()
                .keys()
                .collect::<Vec<_>>(),
            "{}",
            s.name
        );
    }
    // The plain schemas are what Foxglove refused (checked in the app, see
    // examples/foxglove/README.md): the check above is not vacuous.
    let fit: serde_json::Value =
        serde_json::from_str(&schema::by_name("afmfit.Fit").unwrap().json).unwrap();
    let refused = foxglove_accepts(&fit, "afmfit.Fit").unwrap_err();
    assert!(refused.contains("afmfit.Fit.source"), "{refused}");
    let fox: serde_json::Value =
        serde_json::from_str(&schema::by_name("afmfit.Fit").unwrap().for_foxglove()).unwrap();
    assert_eq!(
        fox["properties"]["stage"]["enum"],
        serde_json::json!(["approach", "final"])
    );
    assert_eq!(fox["properties"]["E_Pa"]["type"], "number");
}

/// `from_curve` marks where a curve ends when the kind alone would not say
/// it: a retract with segments after it is not last, a final pause is.
#[test]
fn from_curve_marks_the_last_segment_where_the_kind_does_not() {
    use crate::curve::{Curve, Metadata, Segment};
    let curve = |kinds: &[SegmentKind]| Curve {
        source: "s".into(),
        index: 0,
        segments: kinds.iter().map(|&k| Segment::new(k)).collect(),
        meta: Metadata::default(),
    };
    let lasts = |kinds: &[SegmentKind]| -> Vec<Option<bool>> {
        SegmentMsg::from_curve(&curve(kinds), "i", "c", 0)
            .iter()
            .map(|m| m.last)
            .collect()
    };
    use SegmentKind::{Approach as A, Pause as P, Retract as R};
    assert_eq!(lasts(&[A, R]), [None, None]);
    assert_eq!(lasts(&[A, P, R, P]), [None, None, Some(false), Some(true)]);
    assert_eq!(
        lasts(&[A, P, A, P, R, P, R]),
        [None, None, None, None, Some(false), None, None]
    );
    assert_eq!(lasts(&[A]), [Some(true)]);
    // What the fitter makes of them: every one completes its curve at the
    // last segment only.
    for kinds in [&[A, R][..], &[A, P, R, P], &[A, P, A, P, R, P, R], &[A]] {
        let msgs = SegmentMsg::from_curve(&curve(kinds), "i", "c", 0);
        let done: Vec<bool> = msgs.iter().map(SegmentMsg::completes_curve).collect();
        let mut want = vec![false; kinds.len()];
        want[kinds.len() - 1] = true;
        assert_eq!(done, want, "{kinds:?}");
    }
}
