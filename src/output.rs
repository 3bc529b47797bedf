//! Result tables: CSV, TSV or JSON lines, one row per curve and model.
//! Every row names its input (`source` = the path as given, `curve` =
//! index within the file) before the fields of [`FitResult`]. Numbers are
//! written in full precision (shortest round-trip form); missing values
//! are empty (CSV/TSV) or `null` (JSON).

use crate::fit::FitResult;
use std::io::Write;

/// Output table format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableFormat {
    /// Comma-separated values with a header row.
    Csv,
    /// Tab-separated values with a header row.
    Tsv,
    /// One JSON object per line.
    JsonLines,
}

impl TableFormat {
    /// Chooses the format by file suffix (`.csv`, `.tsv`, `.jsonl`/`.json`).
    pub fn from_path(path: &std::path::Path) -> Option<Self> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "csv" => Some(TableFormat::Csv),
            "tsv" | "tab" => Some(TableFormat::Tsv),
            "jsonl" | "json" | "ndjson" => Some(TableFormat::JsonLines),
            _ => None,
        }
    }
}

/// One output row: where the curve came from and its fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The input path as given.
    pub source: String,
    /// Curve index within the file.
    pub curve: usize,
    /// The fit.
    pub fit: FitResult,
}

fn fields(fit: &FitResult) -> serde_json::Map<String, serde_json::Value> {
    match serde_json::to_value(fit) {
        Ok(serde_json::Value::Object(m)) => m,
        _ => serde_json::Map::new(),
    }
}

/// Writes result rows as a table.
pub struct TableWriter<W: Write> {
    out: W,
    format: TableFormat,
    header_written: bool,
}

impl<W: Write> TableWriter<W> {
    /// A writer in `format` on `out`.
    pub fn new(out: W, format: TableFormat) -> Self {
        TableWriter {
            out,
            format,
            header_written: false,
        }
    }

    /// Writes one row (and the header before the first one).
    pub fn write(&mut self, row: &Row) -> std::io::Result<()> {
        let map = fields(&row.fit);
        match self.format {
            TableFormat::JsonLines => {
                let mut obj = serde_json::Map::new();
                obj.insert("source".into(), row.source.clone().into());
                obj.insert("curve".into(), row.curve.into());
                obj.extend(map);
                serde_json::to_writer(&mut self.out, &obj)?;
                self.out.write_all(b"\n")
            }
            TableFormat::Csv | TableFormat::Tsv => {
                let sep = if self.format == TableFormat::Csv {
                    b','
                } else {
                    b'\t'
                };
                let mut w = csv::WriterBuilder::new()
                    .delimiter(sep)
                    .from_writer(&mut self.out);
                if !self.header_written {
                    let mut head = vec!["source".to_string(), "curve".to_string()];
                    head.extend(map.keys().cloned());
                    w.write_record(&head)?;
                    self.header_written = true;
                }
                let mut rec = vec![row.source.clone(), row.curve.to_string()];
                rec.extend(map.values().map(|v| match v {
                    serde_json::Value::Null => String::new(),
                    serde_json::Value::String(s) => s.clone(),
                    other => other.to_string(),
                }));
                w.write_record(&rec)?;
                w.flush()
            }
        }
    }

    /// Flushes the output.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}
