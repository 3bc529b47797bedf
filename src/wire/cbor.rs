//! CBOR (RFC 8949) for segments: one map with the JSON keys, through
//! serde like the JSON. Two kinds of [`SegmentMsg`] field need more than
//! serde's defaults there, and get them from the modules here (named in
//! the fields' `#[serde(with)]`):
//!
//! - the sample columns ([`column`]) are written as RFC 8746 typed arrays
//!   (tag 86, float64 little endian: the samples' bytes as they are in
//!   memory); on input also tags 82 (float64 BE), 85/81 (float32 LE/BE)
//!   and plain arrays of numbers (integers, half, single and double
//!   floats) are accepted, so any CBOR library can publish;
//! - the float scalars ([`number`]) are also read from integers (serde's
//!   CBOR float takes only floats, JSON's takes both) and must be finite.
//!
//! In JSON both are serde's `Option<Vec<f64>>` and `Option<f64>`,
//! unchanged. Decoding is one pass of `ciborium::from_reader`; only when
//! it fails is the input read again to say which field it failed at.
//!
//! No fast path: the hand-written reader this replaced (up to `2bb5441`)
//! decoded the 2,000-sample segment of `cargo bench --bench stream` only
//! about 1.3× faster (fastest criterion samples 5.0 µs against 6.6 µs,
//! medians 10.4 against 14.1 µs, AMD EPYC, 2 cores shared with other
//! builds), short of the 2× that would have kept it.

use super::{SegmentMsg, WireError, SCHEMA_VERSION};
use serde::Deserialize;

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

/// The segment as one CBOR map, in field order (the columns among the
/// scalars where the struct has them).
pub(super) fn encode_segment(msg: &SegmentMsg) -> Vec<u8> {
    let columns = super::COLUMN_FIELDS
        .iter()
        .filter(|f| msg.column(f).is_some())
        .count();
    let mut out = Vec::with_capacity(msg.len() * 8 * columns + 512);
    // Serialising plain data into a Vec cannot fail.
    let _ = ciborium::into_writer(msg, &mut out);
    out
}

/// The segment in `bytes`, or why not: the field it failed at and the
/// reason, or a wrong `schema_version`.
pub(super) fn decode_segment(bytes: &[u8]) -> Result<SegmentMsg, WireError> {
    // Major type 5: a map. ciborium would skip a tag in front of one, and
    // word anything else as a type error.
    if bytes.first().is_some_and(|b| b >> 5 != 5) {
        return Err(malformed("top level is not a map"));
    }
    // ciborium reads each byte string into this scratch space and the
    // column is converted from there; one the size of the input holds any
    // of them (with its default 4 KiB, longer ones are gathered in a Vec
    // first: a copy and a few reallocations more per column).
    let mut scratch = vec![0u8; bytes.len()];
    ciborium::de::from_reader_with_buffer(bytes, &mut scratch[..]).map_err(|e| {
        // A newer schema may have new fields: its version gets its own
        // error, as in JSON.
        #[derive(Deserialize)]
        struct Version {
            schema_version: Option<u64>,
        }
        if let Ok(Version {
            schema_version: Some(v),
        }) = ciborium::from_reader(bytes)
        {
            if v != u64::from(SCHEMA_VERSION) {
                return WireError::SchemaVersion {
                    found: u32::try_from(v).unwrap_or(u32::MAX),
                    expected: SCHEMA_VERSION,
                };
            }
        }
        let reason = match e {
            ciborium::de::Error::Io(_) => "truncated (unexpected end of input)".to_string(),
            ciborium::de::Error::Syntax(at) => format!("not valid CBOR at byte {at}"),
            ciborium::de::Error::Semantic(_, msg) => msg,
            ciborium::de::Error::RecursionLimitExceeded => "nested too deeply".to_string(),
        };
        match failed_at(bytes) {
            Some(path) => malformed(format!("{path}: {reason}")),
            None => malformed(reason),
        }
    })
}

/// Where decoding `bytes` as a segment fails: the field, and for nested
/// scalars the index (`grid_index/1`). A second pass over the input with
/// [`serde_path_to_error`], taken only for a message that failed (the
/// tracking allocates per key); ciborium keeps no path itself.
fn failed_at(bytes: &[u8]) -> Option<String> {
    struct FailedAt(Option<String>);
    impl<'de> Deserialize<'de> for FailedAt {
        fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            use serde_path_to_error::Segment;
            let Err(e) = serde_path_to_error::deserialize::<_, SegmentMsg>(d) else {
                return Ok(FailedAt(None));
            };
            // Up to the first enum: below it are ciborium's tag internals.
            let parts: Vec<String> = e
                .path()
                .iter()
                .map_while(|s| match s {
                    Segment::Map { key } => Some(key.clone()),
                    Segment::Seq { index } => Some(index.to_string()),
                    Segment::Enum { .. } | Segment::Unknown => None,
                })
                .collect();
            Ok(FailedAt((!parts.is_empty()).then(|| parts.join("/"))))
        }
    }
    ciborium::from_reader::<FailedAt, _>(bytes).ok()?.0
}

/// Serde for a sample column (`Option<Vec<f64>>`), for `#[serde(with)]`.
pub(super) mod column {
    use super::{TAG_F32_BE, TAG_F32_LE, TAG_F64_BE, TAG_F64_LE};
    use ciborium::tag::Required;
    use serde::de::{
        self, DeserializeSeed, Deserializer, EnumAccess, SeqAccess, VariantAccess, Visitor,
    };
    use serde::{Deserialize, Serialize, Serializer};
    use std::fmt;

    /// Elements reserved ahead from an array's declared length (the rest
    /// as they arrive: the length is the sender's word).
    const MAX_PREALLOC: usize = 1 << 16;

    /// JSON: a sequence. CBOR: a tag-86 typed array (float64 LE bytes).
    pub(crate) fn serialize<S: Serializer>(
        column: &Option<Vec<f64>>,
        s: S,
    ) -> Result<S::Ok, S::Error> {
        match column {
            Some(v) if !s.is_human_readable() => {
                let mut bytes = vec![0u8; v.len() * 8];
                for (dst, x) in bytes.chunks_exact_mut(8).zip(v) {
                    dst.copy_from_slice(&x.to_le_bytes());
                }
                Required::<ByteString, TAG_F64_LE>(ByteString(bytes)).serialize(s)
            }
            column => column.serialize(s),
        }
    }

    /// JSON: a sequence of numbers (or null). CBOR: null, a float typed
    /// array (tags 86, 82, 85, 81) or a plain array of numbers.
    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<Option<Vec<f64>>, D::Error> {
        if d.is_human_readable() {
            return Option::<Vec<f64>>::deserialize(d);
        }
        struct OrNull;
        impl<'de> Visitor<'de> for OrNull {
            type Value = Option<Vec<f64>>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an array of numbers, a float typed array or null")
            }
            fn visit_none<E: de::Error>(self) -> Result<Self::Value, E> {
                Ok(None)
            }
            fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
                d.deserialize_enum(TAG_ENUM, TAG_VARIANTS, Column).map(Some)
            }
        }
        d.deserialize_option(OrNull)
    }

    /// ciborium's protocol for tags (what `ciborium::tag::Captured` asks
    /// for): an enum of this name whose variant says whether the item is
    /// tagged; the tagged variant is a (tag, item) pair. Asked for here
    /// rather than through `Captured`, the byte string under the tag is
    /// converted as it is read, knowing its tag (`Captured` would keep it
    /// in a `Vec<u8>` first: a copy more per column).
    const TAG_ENUM: &str = "@@TAG@@";
    const TAG_VARIANTS: &[&str] = &["@@UNTAGGED@@", "@@TAGGED@@"];

    /// A CBOR column: the enum of ciborium's tag protocol.
    struct Column;

    impl<'de> Visitor<'de> for Column {
        type Value = Vec<f64>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("an array of numbers or a float typed array")
        }
        fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<Vec<f64>, A::Error> {
            let (Tagged(tagged), item) = data.variant()?;
            if tagged {
                item.tuple_variant(2, TypedArray)
            } else {
                item.newtype_variant_seed(Plain)
            }
        }
    }

    /// Which variant of the tag protocol: tagged or not.
    struct Tagged(bool);

    impl<'de> Deserialize<'de> for Tagged {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct Variant;
            impl Visitor<'_> for Variant {
                type Value = Tagged;
                fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                    f.write_str("a tag protocol variant")
                }
                fn visit_str<E: de::Error>(self, v: &str) -> Result<Tagged, E> {
                    match v {
                        "@@TAGGED@@" => Ok(Tagged(true)),
                        "@@UNTAGGED@@" => Ok(Tagged(false)),
                        _ => Err(E::unknown_variant(v, TAG_VARIANTS)),
                    }
                }
            }
            d.deserialize_identifier(Variant)
        }
    }

    /// A tagged column: the tag, then the byte string it wraps.
    struct TypedArray;

    impl<'de> Visitor<'de> for TypedArray {
        type Value = Vec<f64>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("a tag and its item")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<f64>, A::Error> {
            let missing = || de::Error::invalid_length(0, &self);
            let tag: u64 = seq.next_element()?.ok_or_else(missing)?;
            seq.next_element_seed(Bytes(tag))?.ok_or_else(missing)
        }
    }

    /// The byte string under `tag`, as samples.
    struct Bytes(u64);

    impl<'de> DeserializeSeed<'de> for Bytes {
        type Value = Vec<f64>;
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Vec<f64>, D::Error> {
            d.deserialize_any(self)
        }
    }

    impl Visitor<'_> for Bytes {
        type Value = Vec<f64>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            write!(f, "a byte string under tag {}", self.0)
        }
        fn visit_bytes<E: de::Error>(self, b: &[u8]) -> Result<Vec<f64>, E> {
            match self.0 {
                TAG_F64_LE => floats::<8>(b, f64::from_le_bytes),
                TAG_F64_BE => floats::<8>(b, f64::from_be_bytes),
                TAG_F32_LE => floats::<4>(b, |a| f64::from(f32::from_le_bytes(a))),
                TAG_F32_BE => floats::<4>(b, |a| f64::from(f32::from_be_bytes(a))),
                tag => Err(format!(
                    "tag {tag} is not a float typed array (RFC 8746 tags 81, 82, 85, 86)"
                )),
            }
            .map_err(E::custom)
        }
    }

    /// An untagged column: an array of numbers.
    struct Plain;

    impl<'de> DeserializeSeed<'de> for Plain {
        type Value = Vec<f64>;
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Vec<f64>, D::Error> {
            d.deserialize_any(self)
        }
    }

    impl<'de> Visitor<'de> for Plain {
        type Value = Vec<f64>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("an array of numbers or a float typed array")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<f64>, A::Error> {
            let n = seq.size_hint().unwrap_or(0).min(MAX_PREALLOC);
            let mut out = Vec::with_capacity(n);
            while let Some(Number(x)) = seq.next_element()? {
                out.push(x);
            }
            Ok(out)
        }
        fn visit_bytes<E: de::Error>(self, _: &[u8]) -> Result<Vec<f64>, E> {
            Err(E::custom(
                "a byte string without a typed-array tag (RFC 8746 tags 81, 82, 85, 86)",
            ))
        }
    }

    /// A byte string, written as one (serde writes a `Vec<u8>` as an
    /// array of integers).
    struct ByteString(Vec<u8>);

    impl Serialize for ByteString {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            s.serialize_bytes(&self.0)
        }
    }

    /// One element of a plain array: an integer or a float (any width,
    /// NaN included: the pipeline names the curve when it refuses one).
    struct Number(f64);

    impl<'de> Deserialize<'de> for Number {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct NumberVisitor;
            impl Visitor<'_> for NumberVisitor {
                type Value = Number;
                fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                    f.write_str("a number")
                }
                fn visit_u64<E: de::Error>(self, v: u64) -> Result<Number, E> {
                    Ok(Number(v as f64))
                }
                fn visit_i64<E: de::Error>(self, v: i64) -> Result<Number, E> {
                    Ok(Number(v as f64))
                }
                fn visit_u128<E: de::Error>(self, v: u128) -> Result<Number, E> {
                    Ok(Number(v as f64))
                }
                fn visit_i128<E: de::Error>(self, v: i128) -> Result<Number, E> {
                    Ok(Number(v as f64))
                }
                fn visit_f64<E: de::Error>(self, v: f64) -> Result<Number, E> {
                    Ok(Number(v))
                }
            }
            d.deserialize_any(NumberVisitor)
        }
    }

    /// The `W`-byte floats of a typed array, each converted by `f`.
    fn floats<const W: usize>(b: &[u8], f: impl Fn([u8; W]) -> f64) -> Result<Vec<f64>, String> {
        if !b.len().is_multiple_of(W) {
            return Err(format!(
                "typed array of {} bytes is not a whole number of {W}-byte floats",
                b.len()
            ));
        }
        Ok(b.chunks_exact(W)
            .map(|c| {
                let mut a = [0u8; W];
                a.copy_from_slice(c);
                f(a)
            })
            .collect())
    }
}

/// Serde for a float scalar (`Option<f64>`: calibration, rate, speed,
/// position), for `#[serde(with)]`.
pub(super) mod number {
    use serde::de::{self, Deserializer, Visitor};
    use serde::{Deserialize, Serializer};
    use std::fmt;

    /// The number, or null when it is not finite (as serde_json writes
    /// NaN, so a CBOR NaN does not make the message undecodable either).
    pub(crate) fn serialize<S: Serializer>(x: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match x {
            Some(x) if x.is_finite() => s.serialize_some(x),
            _ => s.serialize_none(),
        }
    }

    /// JSON: a number or null. CBOR: null, an integer or a finite float.
    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        if d.is_human_readable() {
            return Option::<f64>::deserialize(d);
        }
        struct Finite;
        impl<'de> Visitor<'de> for Finite {
            type Value = Option<f64>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a finite number or null")
            }
            fn visit_none<E: de::Error>(self) -> Result<Self::Value, E> {
                Ok(None)
            }
            fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
                d.deserialize_any(self)
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
                Ok(Some(v as f64))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
                Ok(Some(v as f64))
            }
            fn visit_u128<E: de::Error>(self, v: u128) -> Result<Self::Value, E> {
                Ok(Some(v as f64))
            }
            fn visit_i128<E: de::Error>(self, v: i128) -> Result<Self::Value, E> {
                Ok(Some(v as f64))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
                if v.is_finite() {
                    Ok(Some(v))
                } else {
                    Err(E::custom(format!("{v} is not a finite number")))
                }
            }
        }
        d.deserialize_option(Finite)
    }
}
