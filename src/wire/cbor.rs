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

/// Head of a CBOR item: major type and argument, shortest form.
fn write_head(out: &mut Vec<u8>, major: u8, arg: u64) {
    let m = major << 5;
    match arg {
        0..=23 => out.push(m | arg as u8),
        24..=0xff => out.extend_from_slice(&[m | 24, arg as u8]),
        0x100..=0xffff => {
            out.push(m | 25);
            out.extend_from_slice(&(arg as u16).to_be_bytes());
        }
        0x1_0000..=0xffff_ffff => {
            out.push(m | 26);
            out.extend_from_slice(&(arg as u32).to_be_bytes());
        }
        _ => {
            out.push(m | 27);
            out.extend_from_slice(&arg.to_be_bytes());
        }
    }
}

/// Scalars through ciborium (shortest float forms), then each column as
/// a tag-86 typed array written straight into the output: one copy of
/// the samples.
pub(super) fn encode_segment(msg: &SegmentMsg) -> Vec<u8> {
    let map = match serde_json::to_value(msg.clone_scalars()) {
        Ok(serde_json::Value::Object(map)) => map,
        _ => serde_json::Map::new(),
    };
    let columns: Vec<(&str, &Vec<f64>)> = COLUMN_FIELDS
        .iter()
        .filter_map(|f| msg.column(f).map(|c| (*f, c)))
        .collect();
    let mut out = Vec::with_capacity(msg.len() * 8 * columns.len() + 512);
    write_head(&mut out, 5, (map.len() + columns.len()) as u64);
    for (k, v) in map {
        // Writing into a Vec cannot fail.
        let _ = ciborium::into_writer(&Value::Text(k), &mut out);
        let _ = ciborium::into_writer(&value_from_json(v), &mut out);
    }
    for (f, c) in columns {
        write_head(&mut out, 3, f.len() as u64);
        out.extend_from_slice(f.as_bytes());
        write_head(&mut out, 6, TAG_F64_LE);
        write_head(&mut out, 2, (c.len() * 8) as u64);
        let start = out.len();
        out.resize(start + c.len() * 8, 0);
        for (dst, x) in out[start..].chunks_exact_mut(8).zip(c) {
            dst.copy_from_slice(&x.to_le_bytes());
        }
    }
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
        if !bytes.len().is_multiple_of(width) {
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

/// One top-level field of a segment: a scalar (checked by serde like
/// JSON) or a sample column (`None` for CBOR null).
enum Field {
    Scalar(serde_json::Value),
    Column(Option<Vec<f64>>),
}

pub(super) fn decode_segment(bytes: &[u8]) -> Result<SegmentMsg, WireError> {
    let fields = match fast::fields(bytes) {
        Some(f) => f,
        None => general_fields(bytes)?,
    };
    let mut scalars = serde_json::Map::new();
    let mut columns = Vec::new();
    for (k, f) in fields {
        if scalars.contains_key(&k) || columns.iter().any(|(c, _)| *c == k) {
            return Err(malformed(format!("duplicate field `{k}`")));
        }
        match f {
            Field::Column(c) => columns.push((k, c)),
            Field::Scalar(v) => {
                scalars.insert(k, v);
            }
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

/// Fields through ciborium's generic [`Value`]: any valid CBOR, and the
/// error messages for what is not a segment.
fn general_fields(bytes: &[u8]) -> Result<Vec<(String, Field)>, WireError> {
    let value: Value = ciborium::from_reader(bytes).map_err(|e| malformed(e.to_string()))?;
    let Value::Map(entries) = value else {
        return Err(malformed("top level is not a map"));
    };
    let mut out = Vec::with_capacity(entries.len());
    for (k, v) in entries {
        let Value::Text(k) = k else {
            return Err(malformed("map key is not text"));
        };
        let f = if COLUMN_FIELDS.contains(&k.as_str()) {
            Field::Column(column_from_value(v, &k)?)
        } else {
            Field::Scalar(json_from_value(v, &k)?)
        };
        out.push((k, f));
    }
    Ok(out)
}

/// The common shape read straight from the bytes: a definite-length map
/// of text keys, typed-array (or null) columns and plain scalars. It
/// borrows the input and copies each column once, where the generic path
/// builds a [`Value`] tree first (a byte-string copy per column and an
/// allocation per item): 18 us for a 2,000-sample segment that way. Any
/// other form (indefinite lengths, plain number arrays as columns, tags
/// on scalars, trailing bytes, truncation) gives `None`, and the generic
/// path decodes it or says what is wrong.
mod fast {
    use super::{Field, COLUMN_FIELDS, TAG_F32_BE, TAG_F32_LE, TAG_F64_BE, TAG_F64_LE};

    /// Nesting allowed inside a scalar (the schema has one level).
    const MAX_DEPTH: usize = 8;

    struct Cursor<'a> {
        b: &'a [u8],
        i: usize,
    }

    impl<'a> Cursor<'a> {
        fn take(&mut self, n: usize) -> Option<&'a [u8]> {
            let end = self.i.checked_add(n)?;
            let s = self.b.get(self.i..end)?;
            self.i = end;
            Some(s)
        }

        fn uint(&mut self, n: usize) -> Option<u64> {
            Some(
                self.take(n)?
                    .iter()
                    .fold(0u64, |a, &x| (a << 8) | u64::from(x)),
            )
        }

        /// Major type, additional information and argument of the next
        /// item's head (definite lengths only).
        fn head(&mut self) -> Option<(u8, u8, u64)> {
            let byte = *self.take(1)?.first()?;
            let (major, info) = (byte >> 5, byte & 0x1f);
            let arg = match info {
                0..=23 => u64::from(info),
                24 => self.uint(1)?,
                25 => self.uint(2)?,
                26 => self.uint(4)?,
                27 => self.uint(8)?,
                _ => return None,
            };
            Some((major, info, arg))
        }

        fn len(&self, arg: u64) -> Option<usize> {
            usize::try_from(arg)
                .ok()
                .filter(|&n| n <= self.b.len() - self.i)
        }

        /// A text string of `arg` bytes (its head already read).
        fn str_of(&mut self, arg: u64) -> Option<&'a str> {
            let n = self.len(arg)?;
            std::str::from_utf8(self.take(n)?).ok()
        }

        fn text(&mut self) -> Option<&'a str> {
            let (major, _, arg) = self.head()?;
            if major != 3 {
                return None;
            }
            self.str_of(arg)
        }

        fn scalar(&mut self, depth: usize) -> Option<serde_json::Value> {
            use serde_json::Value as J;
            if depth > MAX_DEPTH {
                return None;
            }
            let (major, info, arg) = self.head()?;
            Some(match major {
                0 => J::from(arg),
                1 => J::from(-1 - i64::try_from(arg).ok()?),
                3 => J::String(self.str_of(arg)?.to_string()),
                4 => {
                    let n = self.len(arg)?;
                    J::Array(
                        (0..n)
                            .map(|_| self.scalar(depth + 1))
                            .collect::<Option<_>>()?,
                    )
                }
                5 => {
                    let n = self.len(arg)?;
                    let mut m = serde_json::Map::new();
                    for _ in 0..n {
                        let k = self.text()?.to_string();
                        let v = self.scalar(depth + 1)?;
                        if m.insert(k, v).is_some() {
                            return None;
                        }
                    }
                    J::Object(m)
                }
                7 => match info {
                    20 => J::Bool(false),
                    21 => J::Bool(true),
                    22 => J::Null,
                    25 => number(f16_to_f64(arg as u16))?,
                    26 => number(f64::from(f32::from_bits(arg as u32)))?,
                    27 => number(f64::from_bits(arg))?,
                    _ => return None,
                },
                _ => return None,
            })
        }

        fn column(&mut self) -> Option<Option<Vec<f64>>> {
            let (major, info, tag) = self.head()?;
            if major == 7 && info == 22 {
                return Some(None);
            }
            if major != 6 {
                return None;
            }
            let (major, _, arg) = self.head()?;
            if major != 2 {
                return None;
            }
            let n = self.len(arg)?;
            let b = self.take(n)?;
            fn floats<const W: usize>(b: &[u8], f: impl Fn([u8; W]) -> f64) -> Option<Vec<f64>> {
                if !b.len().is_multiple_of(W) {
                    return None;
                }
                let mut out = Vec::with_capacity(b.len() / W);
                out.extend(b.chunks_exact(W).map(|c| {
                    let mut a = [0u8; W];
                    a.copy_from_slice(c);
                    f(a)
                }));
                Some(out)
            }
            Some(Some(match tag {
                TAG_F64_LE => floats::<8>(b, f64::from_le_bytes)?,
                TAG_F64_BE => floats::<8>(b, f64::from_be_bytes)?,
                TAG_F32_LE => floats::<4>(b, |a| f64::from(f32::from_le_bytes(a)))?,
                TAG_F32_BE => floats::<4>(b, |a| f64::from(f32::from_be_bytes(a)))?,
                _ => return None,
            }))
        }
    }

    /// A finite number as JSON (the generic path rejects the others, with
    /// its message).
    fn number(x: f64) -> Option<serde_json::Value> {
        serde_json::Number::from_f64(x).map(serde_json::Value::Number)
    }

    /// IEEE 754 half precision (RFC 8949 appendix D).
    pub(super) fn f16_to_f64(h: u16) -> f64 {
        let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
        let exp = i32::from((h >> 10) & 0x1f);
        let frac = f64::from(h & 0x3ff);
        match exp {
            0 => sign * frac * 2f64.powi(-24),
            31 if frac == 0.0 => sign * f64::INFINITY,
            31 => f64::NAN,
            e => sign * (1.0 + frac / 1024.0) * 2f64.powi(e - 15),
        }
    }

    /// The segment's fields, or `None` when the generic path must decide.
    pub(super) fn fields(bytes: &[u8]) -> Option<Vec<(String, Field)>> {
        let mut c = Cursor { b: bytes, i: 0 };
        let (major, _, arg) = c.head()?;
        if major != 5 {
            return None;
        }
        let n = c.len(arg)?;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let k = c.text()?;
            let f = if COLUMN_FIELDS.contains(&k) {
                Field::Column(c.column()?)
            } else {
                Field::Scalar(c.scalar(0)?)
            };
            out.push((k.to_string(), f));
        }
        (c.i == bytes.len()).then_some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both paths, field by field (columns bit for bit).
    fn same_fields(bytes: &[u8]) {
        let fast = fast::fields(bytes).expect("fast path takes it");
        let general = general_fields(bytes).expect("general path takes it");
        assert_eq!(fast.len(), general.len());
        for ((k1, f1), (k2, f2)) in fast.iter().zip(&general) {
            assert_eq!(k1, k2);
            match (f1, f2) {
                (Field::Scalar(a), Field::Scalar(b)) => assert_eq!(a, b, "{k1}"),
                (Field::Column(a), Field::Column(b)) => {
                    let bits = |c: &Option<Vec<f64>>| {
                        c.as_ref()
                            .map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
                    };
                    assert_eq!(bits(a), bits(b), "{k1}");
                }
                _ => panic!("{k1}: different kinds"),
            }
        }
    }

    fn entry(k: &str, v: Value) -> (Value, Value) {
        (Value::Text(k.into()), v)
    }

    fn write(v: &Value) -> Vec<u8> {
        let mut out = Vec::new();
        ciborium::into_writer(v, &mut out).unwrap();
        out
    }

    #[test]
    fn fast_path_equals_general_path() {
        let xs = [0.0, -1.5e-9, 3.25, f64::MIN_POSITIVE, 1e300, -0.0];
        let le: Vec<u8> = xs.iter().flat_map(|x| x.to_le_bytes()).collect();
        let be: Vec<u8> = xs.iter().flat_map(|x| x.to_be_bytes()).collect();
        let le32: Vec<u8> = xs.iter().flat_map(|&x| (x as f32).to_le_bytes()).collect();
        let be32: Vec<u8> = xs.iter().flat_map(|&x| (x as f32).to_be_bytes()).collect();
        let tagged = |t: u64, b: &[u8]| Value::Tag(t, Box::new(Value::Bytes(b.to_vec())));
        let msg = Value::Map(vec![
            entry("schema_version", Value::Integer(1.into())),
            entry("instrument", Value::Text("afm-1 µ".into())),
            entry("seq", Value::Integer(u64::MAX.into())),
            entry("offset", Value::Integer((-70_000i64).into())),
            // ciborium writes these as half, single and double floats.
            entry("sampling_rate_Hz", Value::Float(1000.0)),
            entry("speed_m_per_s", Value::Float(0.1f32 as f64)),
            entry("tip_radius_m", Value::Float(2.5e-6)),
            entry("tiny", Value::Float(5.960464477539063e-8)),
            entry("last", Value::Bool(true)),
            entry("gone", Value::Null),
            entry(
                "grid_index",
                Value::Array(vec![Value::Integer(3.into()), Value::Integer(4.into())]),
            ),
            entry(
                "extra",
                Value::Map(vec![entry("a", Value::Array(vec![Value::Float(-2.0)]))]),
            ),
            entry("time_s", tagged(TAG_F64_LE, &le)),
            entry("force_N", tagged(TAG_F64_BE, &be)),
            entry("height_measured_m", tagged(TAG_F32_LE, &le32)),
            entry("tip_position_m", tagged(TAG_F32_BE, &be32)),
            entry("deflection_m", Value::Null),
        ]);
        same_fields(&write(&msg));
        let mut seg = SegmentMsg::new("i", "c/1", 2, crate::wire::SegmentKind::Retract, 9);
        seg.force_N = Some(xs.to_vec());
        seg.tip_position_m = Some(xs.iter().map(|x| x * 0.5).collect());
        seg.sampling_rate_Hz = Some(2048.0);
        seg.spring_constant_N_per_m = Some(0.0412);
        seg.grid_index = Some([3, 9]);
        seg.timestamp_ns = Some(1_765_000_000_123_456_789);
        let bytes = encode_segment(&seg);
        same_fields(&bytes);
        assert_eq!(decode_segment(&bytes).unwrap(), seg);
    }

    /// The direct writer gives the bytes ciborium gives for the same tree.
    #[test]
    fn encoder_writes_what_ciborium_writes() {
        let mut seg = SegmentMsg::new(
            "inst",
            "c/2",
            300,
            crate::wire::SegmentKind::Approach,
            70_000,
        );
        seg.time_s = Some((0..40).map(|i| i as f64 * 1e-3).collect());
        seg.force_N = Some((0..40).map(|i| (i as f64).sin() * 1e-9).collect());
        seg.sampling_rate_Hz = Some(1000.0);
        seg.tip_radius_m = Some(2.5e-6);
        let mut entries = Vec::new();
        let mut scalars = seg.clone();
        for f in COLUMN_FIELDS {
            if let Some(c) = scalars.column_mut(f) {
                *c = None;
            }
        }
        if let Ok(serde_json::Value::Object(map)) = serde_json::to_value(&scalars) {
            for (k, v) in map {
                entries.push((Value::Text(k), value_from_json(v)));
            }
        }
        for f in COLUMN_FIELDS {
            if let Some(c) = seg.column(f) {
                let bytes = c.iter().flat_map(|x| x.to_le_bytes()).collect();
                entries.push((
                    Value::Text(f.to_string()),
                    Value::Tag(TAG_F64_LE, Box::new(Value::Bytes(bytes))),
                ));
            }
        }
        assert_eq!(encode_segment(&seg), write(&Value::Map(entries)));
        let mut heads = Vec::new();
        for arg in [0, 23, 24, 255, 256, 65535, 65536, u32::MAX as u64, 1 << 40] {
            heads.clear();
            write_head(&mut heads, 0, arg);
            assert_eq!(heads, write(&Value::Integer(arg.into())), "{arg}");
        }
    }

    #[test]
    fn half_floats_decode() {
        assert_eq!(fast::f16_to_f64(0x3c00), 1.0);
        assert_eq!(fast::f16_to_f64(0xc000), -2.0);
        assert_eq!(fast::f16_to_f64(0x7bff), 65504.0);
        assert_eq!(fast::f16_to_f64(0x0001), 5.960464477539063e-8);
        assert_eq!(fast::f16_to_f64(0x7c00), f64::INFINITY);
        assert!(fast::f16_to_f64(0x7e00).is_nan());
    }

    #[test]
    fn other_forms_go_to_the_general_path() {
        let plain = Value::Map(vec![entry(
            "time_s",
            Value::Array(vec![Value::Float(1.0), Value::Integer(2.into())]),
        )]);
        let b = write(&plain);
        assert!(fast::fields(&b).is_none());
        assert!(general_fields(&b).is_ok());
        // Indefinite-length map with one field.
        let indefinite = [0xbf, 0x63, b's', b'e', b'q', 0x01, 0xff];
        assert!(fast::fields(&indefinite).is_none());
        assert!(general_fields(&indefinite).is_ok());
        // Trailing bytes, truncation, a non-finite scalar, a column tag of
        // the wrong kind, an odd typed-array length.
        let ok = write(&Value::Map(vec![entry("seq", Value::Integer(1.into()))]));
        assert!(fast::fields(&ok).is_some());
        let mut trailing = ok.clone();
        trailing.push(0);
        assert!(fast::fields(&trailing).is_none());
        assert!(fast::fields(&ok[..ok.len() - 1]).is_none());
        let nan = write(&Value::Map(vec![entry("x", Value::Float(f64::NAN))]));
        assert!(fast::fields(&nan).is_none());
        assert!(general_fields(&nan).is_err());
        let wrong = write(&Value::Map(vec![entry(
            "force_N",
            Value::Tag(64, Box::new(Value::Bytes(vec![0; 8]))),
        )]));
        assert!(fast::fields(&wrong).is_none());
        assert!(general_fields(&wrong).is_err());
        let odd = write(&Value::Map(vec![entry(
            "force_N",
            Value::Tag(TAG_F64_LE, Box::new(Value::Bytes(vec![0; 12]))),
        )]));
        assert!(fast::fields(&odd).is_none());
        assert!(general_fields(&odd).is_err());
    }
}
