//! Result tables: CSV, TSV or JSON lines, one row per curve and model.
//! Every row names its input (`source` = the path as given, `curve` =
//! index within the file) before the fields of [`FitResult`]. Numbers are
//! written in full precision (shortest round-trip form); missing values
//! are empty (CSV/TSV) or `null` (JSON).

use crate::fit::{FitResult, FitRow};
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
    /// Where the curve sits in a map, and the settings that made the fit.
    pub provenance: Provenance,
}

/// Map position and settings of a row (written after the fit fields).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Provenance {
    /// Map position x in m.
    pub position_x_m: Option<f64>,
    /// Map position y in m.
    pub position_y_m: Option<f64>,
    /// Map grid index (column, row).
    pub grid_index: Option<(u32, u32)>,
    /// Every preprocessing and fit option used, as compact JSON.
    pub options: String,
}

fn fields_of(fit: &FitRow, p: &Provenance) -> serde_json::Map<String, serde_json::Value> {
    let mut m = match serde_json::to_value(fit) {
        Ok(serde_json::Value::Object(m)) => m,
        _ => serde_json::Map::new(),
    };
    m.insert("position_x_m".into(), p.position_x_m.into());
    m.insert("position_y_m".into(), p.position_y_m.into());
    m.insert("grid_x".into(), p.grid_index.map(|g| g.0).into());
    m.insert("grid_y".into(), p.grid_index.map(|g| g.1).into());
    m.insert("afmfit_version".into(), env!("CARGO_PKG_VERSION").into());
    m.insert("options".into(), p.options.clone().into());
    m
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
        self.write_flat(
            &row.source,
            row.curve,
            &FitRow::from(&row.fit),
            &row.provenance,
        )
    }

    /// Writes one row of a fit already flat (a fit message read from a
    /// log): `source` path, `curve` index within the file.
    pub fn write_flat(
        &mut self,
        source: &str,
        curve: usize,
        fit: &FitRow,
        provenance: &Provenance,
    ) -> std::io::Result<()> {
        let map = fields_of(fit, provenance);
        match self.format {
            TableFormat::JsonLines => {
                let mut obj = serde_json::Map::new();
                obj.insert("source".into(), source.into());
                obj.insert("curve".into(), curve.into());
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
                let mut rec = vec![source.to_string(), curve.to_string()];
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

    /// Writes `rows` as repeated [`TableWriter::write`] would, formatting
    /// them on all cores first (rayon; formatting 131,072 rows of a force
    /// map was 1.6 s of serial time after the parallel fits).
    pub fn write_many(&mut self, rows: &[&Row]) -> std::io::Result<()> {
        use rayon::prelude::*;
        let Some((first, rest)) = rows.split_first() else {
            return Ok(());
        };
        self.write(first)?;
        let format = self.format;
        let parts: Vec<std::io::Result<Vec<u8>>> = rest
            .par_chunks(512)
            .map(|chunk| {
                let mut w = TableWriter {
                    out: Vec::new(),
                    format,
                    header_written: true,
                };
                for row in chunk {
                    w.write(row)?;
                }
                Ok(w.out)
            })
            .collect();
        for part in parts {
            self.out.write_all(&part?)?;
        }
        Ok(())
    }

    /// Writes the header row now if no row has been written (CSV and TSV;
    /// JSON lines have none), so that a table without rows still says what
    /// its columns are.
    pub fn write_header(&mut self) -> std::io::Result<()> {
        if self.header_written || self.format == TableFormat::JsonLines {
            return Ok(());
        }
        let sep = if self.format == TableFormat::Csv {
            b','
        } else {
            b'\t'
        };
        let mut head = vec!["source".to_string(), "curve".to_string()];
        head.extend(
            fields_of(&FitRow::default(), &Provenance::default())
                .keys()
                .cloned(),
        );
        let mut w = csv::WriterBuilder::new()
            .delimiter(sep)
            .from_writer(&mut self.out);
        w.write_record(&head)?;
        w.flush()?;
        self.header_written = true;
        Ok(())
    }

    /// Flushes the output; a CSV or TSV table gets its header even when it
    /// has no row.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.write_header()?;
        self.out.flush()
    }
}

/// A compact, aligned summary for a terminal (not a data format): one line
/// per fit with the robust outputs in convenient units (kPa, Pa·s, µm),
/// then a hint to write the full table.
pub fn write_summary(rows: &[Row], out: &mut impl Write) -> std::io::Result<()> {
    let kpa = |v: Option<f64>| v.map(|x| format!("{:.3}", x / 1e3)).unwrap_or_default();
    let num = |v: Option<f64>, scale: f64, digits: usize| {
        v.map(|x| format!("{:.*}", digits, x * scale))
            .unwrap_or_default()
    };
    let mut lines = vec![[
        "file".to_string(),
        "curve".into(),
        "model".into(),
        "status".into(),
        "E|Eapp kPa".into(),
        "Eu kPa".into(),
        "eta Pa·s".into(),
        "contact tip position µm".into(),
        "notes".into(),
    ]];
    for r in rows {
        let f = &r.fit;
        let file = std::path::Path::new(&r.source)
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| r.source.clone());
        let notes = if f.is_ok() {
            f.flags.to_string()
        } else {
            f.reason.clone()
        };
        lines.push([
            file,
            r.curve.to_string(),
            f.model.key().to_string(),
            f.status.code().to_string(),
            kpa(f.modulus_pa()),
            kpa(f.kvm().map(|p| p.eu_pa.value)),
            num(f.kvm().map(|p| p.eta_pa_s.value), 1.0, 3),
            num(f.contact_point_m.map(|c| c.value), 1e6, 4),
            notes,
        ]);
    }
    let mut width = [0usize; 9];
    for l in &lines {
        for (w, cell) in width.iter_mut().zip(l.iter()) {
            *w = (*w).max(cell.chars().count());
        }
    }
    for l in &lines {
        let mut text = String::new();
        for (i, cell) in l.iter().enumerate() {
            if i == 8 {
                text.push_str(cell);
            } else if (4..8).contains(&i) || i == 1 {
                text.push_str(&format!("{:>w$}  ", cell, w = width[i]));
            } else {
                text.push_str(&format!("{:<w$}  ", cell, w = width[i]));
            }
        }
        writeln!(out, "{}", text.trim_end())?;
    }
    writeln!(
        out,
        "({} fits; the full table with standard errors: -o results.csv, .tsv or .jsonl)",
        rows.len()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::{Estimate, KvmParams, Params, Status};
    use crate::models::ModelKind;

    #[test]
    fn summary_shows_units_and_reasons() {
        let est = |v| Estimate::new(v, None);
        let mut ok = FitResult::failed(ModelKind::Kvm, Status::Ok, "");
        ok.params = Some(Params::Kvm(KvmParams {
            e0_pa: est(2000.0),
            e1_pa: est(1000.0),
            eta_pa_s: est(0.5),
            lambda_s: est(0.1),
            t_ind_s: est(0.2),
            eu_pa: est(3000.0),
            eapp_pa: est(2500.0),
        }));
        ok.contact_point_m = Some(est(1.5e-6));
        let bad = FitResult::failed(
            ModelKind::HertzPara,
            Status::NoContact,
            "x.csv#0: the force never rises",
        );
        let rows = [
            Row {
                source: "dir/x.csv".into(),
                curve: 0,
                fit: ok,
                provenance: Provenance::default(),
            },
            Row {
                source: "dir/x.csv".into(),
                curve: 0,
                fit: bad,
                provenance: Provenance::default(),
            },
        ];
        let mut out = Vec::new();
        write_summary(&rows, &mut out).expect("writes");
        let text = String::from_utf8(out).expect("utf8");
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].starts_with("file") && lines[0].contains("E|Eapp kPa"));
        assert!(
            lines[1].contains("x.csv")
                && lines[1].contains("2.500")
                && lines[1].contains("3.000")
                && lines[1].contains("1.5000")
        );
        assert!(lines[2].contains("no_contact") && lines[2].contains("never rises"));
        assert!(lines[3].contains("2 fits"));
    }

    #[test]
    fn write_many_writes_what_write_writes() {
        let rows: Vec<Row> = (0..1500)
            .map(|i| {
                let mut fit = FitResult::failed(ModelKind::HertzPara, Status::Ok, "");
                fit.params = Some(Params::Elastic {
                    e_pa: Estimate::new(1000.0 + i as f64, Some(1.0)),
                });
                Row {
                    source: format!("m{}.csv", i % 7),
                    curve: i,
                    fit,
                    provenance: Provenance::default(),
                }
            })
            .collect();
        let refs: Vec<&Row> = rows.iter().collect();
        for format in [TableFormat::Csv, TableFormat::Tsv, TableFormat::JsonLines] {
            let mut one = TableWriter::new(Vec::new(), format);
            for r in &rows {
                one.write(r).expect("writes");
            }
            let mut many = TableWriter::new(Vec::new(), format);
            many.write_many(&refs).expect("writes");
            assert_eq!(one.out, many.out);
        }
    }
}
