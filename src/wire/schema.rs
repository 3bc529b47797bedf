//! JSON Schemas of the messages, generated from the Rust types with every
//! subschema inlined (no `$ref`, as Foxglove wants). The files in
//! `schemas/` are these, committed; a test regenerates them and fails on
//! any difference (`AFMFIT_BLESS=1 cargo test` rewrites them).
//!
//! Foxglove (and its open-source forks, Foxglove Studio and Lichtblick)
//! reads a `jsonschema` channel only if every property has one `type`
//! (`boolean`, `string`, `number`, `integer`, `object`, `array` with one
//! item `type`) and uses `oneOf` only for numeric enums; any other field
//! refuses the whole channel ("Unsupported type [\"string\",\"null\"] for
//! source", "oneOf alternatives must have number values"). The MCAP log and
//! `afmfit serve --foxglove` therefore carry [`NamedSchema::for_foxglove`]:
//! the same schema with an optional field's `["T", "null"]` written as `T`
//! and a string enum's `oneOf` of constants as `"type": "string"` with
//! `enum`.

use super::{EventMsg, FitMsg, FittedCurveMsg, SegmentMsg, StatusMsg};
use schemars::generate::SchemaSettings;
use schemars::JsonSchema;

/// Schema name (as in MCAP and the file name) and the schema document.
pub struct NamedSchema {
    /// e.g. `afmfit.Segment`; the file is `schemas/afmfit.Segment.json`.
    pub name: &'static str,
    /// The JSON Schema (draft 2020-12), pretty-printed with a final newline.
    pub json: String,
}

impl NamedSchema {
    /// This schema in the subset Foxglove reads (see the module doc): the
    /// `null` dropped from a nullable field's `type`, a `oneOf` of string
    /// constants written as `"type": "string"` with `enum`. Messages are
    /// unchanged; an absent value still arrives as `null` (shown as such).
    ///
    /// ```
    /// let fit = afmfit::wire::schema::by_name("afmfit.Fit").unwrap().for_foxglove();
    /// let v: serde_json::Value = serde_json::from_str(&fit).unwrap();
    /// assert_eq!(v["properties"]["source"]["type"], "string");
    /// assert_eq!(v["properties"]["stage"]["enum"], serde_json::json!(["approach", "final"]));
    /// ```
    pub fn for_foxglove(&self) -> String {
        match serde_json::from_str::<serde_json::Value>(&self.json) {
            Ok(mut v) => {
                foxglove_subset(&mut v);
                let mut json = serde_json::to_string_pretty(&v).unwrap_or_default();
                json.push('\n');
                json
            }
            Err(_) => self.json.clone(),
        }
    }
}

/// Rewrites `v` (a schema or any part of one) in place, see
/// [`NamedSchema::for_foxglove`].
fn foxglove_subset(v: &mut serde_json::Value) {
    use serde_json::Value;
    match v {
        Value::Array(items) => items.iter_mut().for_each(foxglove_subset),
        Value::Object(map) => {
            map.values_mut().for_each(foxglove_subset);
            if let Some(Value::Array(types)) = map.get("type") {
                let kept: Vec<Value> = types
                    .iter()
                    .filter(|t| t.as_str() != Some("null"))
                    .cloned()
                    .collect();
                if kept.len() == 1 {
                    map.insert("type".into(), kept[0].clone());
                }
            }
            let string_consts: Option<Vec<Value>> = match map.get("oneOf") {
                Some(Value::Array(alts)) => alts
                    .iter()
                    .map(|a| a.get("const").filter(|c| c.is_string()).cloned())
                    .collect(),
                _ => None,
            };
            if let Some(consts) = string_consts {
                map.remove("oneOf");
                map.insert("type".into(), Value::String("string".into()));
                map.insert("enum".into(), Value::Array(consts));
            }
        }
        _ => {}
    }
}

fn generate<T: JsonSchema>(name: &'static str) -> NamedSchema {
    let generator = SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator();
    let schema = generator.into_root_schema_for::<T>();
    let mut json = serde_json::to_string_pretty(&schema).unwrap_or_default();
    json.push('\n');
    NamedSchema { name, json }
}

/// Every message schema, in a fixed order.
///
/// ```
/// let all = afmfit::wire::schema::all();
/// assert!(all.iter().any(|s| s.name == "afmfit.Segment" && s.json.contains("force_N")));
/// ```
pub fn all() -> Vec<NamedSchema> {
    vec![
        segment(),
        generate::<FitMsg>("afmfit.Fit"),
        generate::<FittedCurveMsg>("afmfit.FittedCurve"),
        generate::<EventMsg>("afmfit.Event"),
        generate::<StatusMsg>("afmfit.Status"),
    ]
}

/// The segment schema alone.
pub fn segment() -> NamedSchema {
    generate::<SegmentMsg>("afmfit.Segment")
}

/// The schema called `name`, if there is one.
pub fn by_name(name: &str) -> Option<NamedSchema> {
    all().into_iter().find(|s| s.name == name)
}
