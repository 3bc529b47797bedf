//! CBOR (RFC 8949) for segments: one map with the JSON keys. Columns are
//! RFC 8746 typed arrays when written here (tag 86, float64 little
//! endian: the samples' bytes as they are in memory, so a 2,000-sample
//! column decodes with one copy); on input also tags 82 (float64 BE),
//! 85/81 (float32 LE/BE) and plain arrays of numbers are accepted, so any
//! CBOR library can publish.
//!
//! Scalars go through the same serde checks as JSON (unknown fields,
//! types), by way of a small `serde_json::Value` holding only the scalars.

use super::{SegmentMsg, WireError, COLUMN_FIELDS, SCHEMA_VERSION};
use ciborium::Value;

/// RFC 8746 tags for typed arrays of IEEE 754 floats.
const TAG_F64_LE: u64 = 86;
const TAG_F64_BE: u64 = 82;
const TAG_F32_LE: u64 = 85;
const TAG_F32_BE: u64 = 81;

fn malformed(reason: impl Into<String>) -> WireError {
    WireError::Malformed {
        encoding: "cbor",
        reason: reason.into(),
    }
}

pub(super) fn encode_segment(msg: &SegmentMsg) -> Vec<u8> {
    let mut scalars = msg.clone();
    for f in COLUMN_FIELDS {
        if let Some(c) = scalars.column_mut(f) {
            *c = None;
        }
    }
    let mut entries = Vec::new();
    if let Ok(serde_json::Value::Object(map)) = serde_json::to_value(&scalars) {
        for (k, v) in map {
            entries.push((Value::Text(k), value_from_json(v)));
        }
    }
    for f in COLUMN_FIELDS {
        if let Some(c) = msg.column(f) {
            let mut bytes = Vec::with_capacity(c.len() * 8);
            for x in c {
                bytes.extend_from_slice(&x.to_le_bytes());
            }
            entries.push((
                Value::Text(f.to_string()),
                Value::Tag(TAG_F64_LE, Box::new(Value::Bytes(bytes))),
            ));
        }
    }
    let mut out = Vec::with_capacity(msg.len() * 8 * 3 + 512);
    // Writing into a Vec cannot fail.
    let _ = ciborium::into_writer(&Value::Map(entries), &mut out);
    out
}

fn value_from_json(v: serde_json::Value) -> Value {
    match v {
        serde_json::Value::Null => Value::Null,
        serde_json::Value::Bool(b) => Value::Bool(b),
        serde_json::Value::Number(n) => {
            if let Some(u) = n.as_u64() {
                Value::Integer(u.into())
            } else if let Some(i) = n.as_i64() {
                Value::Integer(i.into())
            } else {
                Value::Float(n.as_f64().unwrap_or(f64::NAN))
            }
        }
        serde_json::Value::String(s) => Value::Text(s),
        serde_json::Value::Array(a) => Value::Array(a.into_iter().map(value_from_json).collect()),
        serde_json::Value::Object(m) => Value::Map(
            m.into_iter()
                .map(|(k, v)| (Value::Text(k), value_from_json(v)))
                .collect(),
        ),
    }
}

fn json_from_value(v: Value, path: &str) -> Result<serde_json::Value, WireError> {
    Ok(match v {
        Value::Null => serde_json::Value::Null,
        Value::Bool(b) => serde_json::Value::Bool(b),
        Value::Integer(i) => {
            let i = i128::from(i);
            if let Ok(u) = u64::try_from(i) {
                serde_json::Value::from(u)
            } else if let Ok(s) = i64::try_from(i) {
                serde_json::Value::from(s)
            } else {
                return Err(malformed(format!("{path}: integer {i} out of range")));
            }
        }
        Value::Float(x) => serde_json::Number::from_f64(x)
            .map(serde_json::Value::Number)
            .ok_or_else(|| malformed(format!("{path}: {x} is not a finite number")))?,
        Value::Text(s) => serde_json::Value::String(s),
        Value::Array(a) => serde_json::Value::Array(
            a.into_iter()
                .enumerate()
                .map(|(i, v)| json_from_value(v, &format!("{path}/{i}")))
                .collect::<Result<_, _>>()?,
        ),
        Value::Map(m) => {
            let mut out = serde_json::Map::new();
            for (k, v) in m {
                let Value::Text(k) = k else {
                    return Err(malformed(format!("{path}: map key is not text")));
                };
                let v = json_from_value(v, &format!("{path}/{k}"))?;
                out.insert(k, v);
            }
            serde_json::Value::Object(out)
        }
        Value::Bytes(_) => return Err(malformed(format!("{path}: unexpected byte string"))),
        Value::Tag(t, _) => return Err(malformed(format!("{path}: unexpected tag {t}"))),
        _ => return Err(malformed(format!("{path}: unsupported CBOR item"))),
    })
}

fn column_from_value(v: Value, field: &str) -> Result<Option<Vec<f64>>, WireError> {
    let typed = |bytes: &[u8], width: usize, f: &dyn Fn(&[u8]) -> f64| {
        if bytes.len() % width != 0 {
            return Err(malformed(format!(
                "{field}: typed array of {} bytes is not a whole number of {width}-byte floats",
                bytes.len()
            )));
        }
        Ok(Some(bytes.chunks_exact(width).map(f).collect()))
    };
    let arr8 = |c: &[u8]| {
        let mut a = [0u8; 8];
        a.copy_from_slice(c);
        a
    };
    let arr4 = |c: &[u8]| {
        let mut a = [0u8; 4];
        a.copy_from_slice(c);
        a
    };
    match v {
        Value::Null => Ok(None),
        Value::Tag(tag, inner) => {
            let Value::Bytes(b) = *inner else {
                return Err(malformed(format!(
                    "{field}: tag {tag} must wrap a byte string"
                )));
            };
            match tag {
                TAG_F64_LE => typed(&b, 8, &|c| f64::from_le_bytes(arr8(c))),
                TAG_F64_BE => typed(&b, 8, &|c| f64::from_be_bytes(arr8(c))),
                TAG_F32_LE => typed(&b, 4, &|c| f32::from_le_bytes(arr4(c)) as f64),
                TAG_F32_BE => typed(&b, 4, &|c| f32::from_be_bytes(arr4(c)) as f64),
                _ => Err(malformed(format!(
                    "{field}: tag {tag} is not a float typed array (RFC 8746 tags 81, 82, 85, 86)"
                ))),
            }
        }
        Value::Array(a) => a
            .into_iter()
            .enumerate()
            .map(|(i, v)| match v {
                Value::Float(x) => Ok(x),
                Value::Integer(n) => Ok(i128::from(n) as f64),
                _ => Err(malformed(format!("{field}/{i}: not a number"))),
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some),
        _ => Err(malformed(format!(
            "{field}: expected an array of numbers or a typed array"
        ))),
    }
}

pub(super) fn decode_segment(bytes: &[u8]) -> Result<SegmentMsg, WireError> {
    let value: Value = ciborium::from_reader(bytes).map_err(|e| malformed(e.to_string()))?;
    let Value::Map(entries) = value else {
        return Err(malformed("top level is not a map"));
    };
    let mut scalars = serde_json::Map::new();
    let mut columns = Vec::new();
    for (k, v) in entries {
        let Value::Text(k) = k else {
            return Err(malformed("map key is not text"));
        };
        if scalars.contains_key(&k) || columns.iter().any(|(c, _)| *c == k) {
            return Err(malformed(format!("duplicate field `{k}`")));
        }
        if COLUMN_FIELDS.contains(&k.as_str()) {
            let c = column_from_value(v, &k)?;
            columns.push((k, c));
        } else {
            let v = json_from_value(v, &k)?;
            scalars.insert(k, v);
        }
    }
    if let Some(v) = scalars.get("schema_version").and_then(|v| v.as_u64()) {
        if v != u64::from(SCHEMA_VERSION) {
            return Err(WireError::SchemaVersion {
                found: u32::try_from(v).unwrap_or(u32::MAX),
                expected: SCHEMA_VERSION,
            });
        }
    }
    let mut msg: SegmentMsg = serde_json::from_value(serde_json::Value::Object(scalars))
        .map_err(|e| malformed(e.to_string()))?;
    for (k, c) in columns {
        if let Some(slot) = msg.column_mut(&k) {
            *slot = c;
        }
    }
    Ok(msg)
}
