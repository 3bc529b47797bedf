//! JSON Schemas of the messages, generated from the Rust types with every
//! subschema inlined (no `$ref`, as Foxglove wants). The files in
//! `schemas/` are these, committed; a test regenerates them and fails on
//! any difference (`AFMFIT_BLESS=1 cargo test` rewrites them).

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
