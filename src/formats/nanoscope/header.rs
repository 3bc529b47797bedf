//! The text header of a NanoScope file: `\*Section` lines opening sections
//! of `\Key: value` lines, Latin-1, ending at `\*File list end` or the SUB
//! byte (0x1A).

/// Largest header read (bytes); real headers are 40–80 KB.
const MAX_HEADER: usize = 8 << 20;

/// One `\*Name` section and its fields in file order.
#[derive(Debug, Default)]
pub(super) struct Section {
    /// The section name without `\*` (`Ciao force image list`).
    pub name: String,
    /// `(key, value)`, both trimmed; a key keeps its `@N:` group prefix.
    pub fields: Vec<(String, String)>,
}

impl Section {
    /// The value of the first field whose key equals `key` (ASCII case
    /// ignored: 8.x files write `Trig threshold`, 9.x `Trig Threshold`).
    pub fn get(&self, key: &str) -> Option<&str> {
        self.fields
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(key))
            .map(|(_, v)| v.as_str())
    }

    /// The first number of the field `key` (`Samps/line: 512 512` → 512).
    pub fn number(&self, key: &str) -> Option<f64> {
        first_number(self.get(key)?)
    }

    /// The numbers of a list field (`1041, 2083, 1041,`, `1024 1024`);
    /// fields that are not numbers are `None`.
    pub fn list(&self, key: &str) -> Vec<Option<f64>> {
        split_list(self.get(key).unwrap_or(""))
    }
}

/// The parsed header.
#[derive(Debug, Default)]
pub(super) struct Header {
    /// Sections in file order (names can repeat).
    pub sections: Vec<Section>,
}

impl Header {
    /// Parses the header at the start of `bytes`.
    pub fn parse(bytes: &[u8]) -> Header {
        let head = &bytes[..bytes.len().min(MAX_HEADER)];
        let end = head.iter().position(|&b| b == 0x1a).unwrap_or(head.len());
        let mut h = Header::default();
        for raw in head[..end].split(|&b| b == b'\n') {
            // Latin-1: every byte is the code point of the same value.
            let line: String = raw.iter().map(|&b| b as char).collect();
            let line = line.trim_end_matches(['\r', '\n']);
            let Some(rest) = line.strip_prefix('\\') else {
                continue;
            };
            if let Some(name) = rest.strip_prefix('*') {
                let name = name.trim();
                if name.eq_ignore_ascii_case("File list end") {
                    break;
                }
                h.sections.push(Section {
                    name: name.to_string(),
                    fields: Vec::new(),
                });
                continue;
            }
            let Some((key, value)) = split_key(rest) else {
                continue;
            };
            if h.sections.is_empty() {
                h.sections.push(Section::default());
            }
            if let Some(s) = h.sections.last_mut() {
                s.fields
                    .push((key.trim().to_string(), value.trim().to_string()));
            }
        }
        h
    }

    /// The first section called `name`.
    pub fn section(&self, name: &str) -> Option<&Section> {
        self.sections
            .iter()
            .find(|s| s.name.eq_ignore_ascii_case(name))
    }

    /// Every section called `name`, in file order.
    pub fn sections_named<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Section> + 'a {
        self.sections
            .iter()
            .filter(move |s| s.name.eq_ignore_ascii_case(name))
    }

    /// The first value of `key` in any section.
    pub fn find(&self, key: &str) -> Option<&str> {
        self.sections.iter().find_map(|s| s.get(key))
    }

    /// The soft scale `name` (`Sens. DeflSens`, from a `[…]` reference) as
    /// the value and unit of its `\@Sens. …: V value unit` line.
    pub fn soft_scale(&self, name: &str) -> Option<(f64, String)> {
        let s = Scaled::parse(self.find(&format!("@{name}"))?);
        Some((s.value?, s.unit))
    }

    /// A soft scale that is a length per volt (nm/V, µm/V), in m/V. A
    /// missing unit is read as nm/V (the 9.20 force volume here writes
    /// `\@Sens. DeflSens: V 27.39000` with none).
    pub fn length_per_volt(&self, name: &str) -> Option<f64> {
        let (v, unit) = self.soft_scale(name)?;
        let per = match unit.trim() {
            "" | "nm/V" => 1e-9,
            "um/V" | "~m/V" | "µm/V" => 1e-6,
            _ => return None,
        };
        (v.is_finite() && v > 0.0).then_some(v * per)
    }
}

/// Splits `\Key: value` (without the backslash) at its separating colon;
/// the colon of an `@N:` group prefix belongs to the key.
fn split_key(rest: &str) -> Option<(&str, &str)> {
    let skip = rest
        .strip_prefix('@')
        .and_then(|r| {
            let digits = r.bytes().take_while(u8::is_ascii_digit).count();
            (digits > 0 && r.as_bytes().get(digits) == Some(&b':')).then_some(digits + 2)
        })
        .unwrap_or(0);
    let colon = skip + rest.get(skip..)?.find(':')?;
    Some((&rest[..colon], &rest[colon + 1..]))
}

/// The first whitespace-separated token of `s` that parses as a number.
pub(super) fn first_number(s: &str) -> Option<f64> {
    s.split_whitespace()
        .next()
        .and_then(|t| t.trim_end_matches(',').parse().ok())
}

/// Splits a list on commas (or whitespace when there is no comma); the
/// empty field after a trailing comma is dropped.
pub(super) fn split_list(s: &str) -> Vec<Option<f64>> {
    let parse = |t: &str| first_number(t.trim());
    if s.contains(',') {
        let mut v: Vec<&str> = s.split(',').collect();
        if v.last().is_some_and(|t| t.trim().is_empty()) {
            v.pop();
        }
        v.into_iter().map(parse).collect()
    } else {
        s.split_whitespace().map(parse).collect()
    }
}

/// A scaled parameter `V [soft scale] (hard scale unit/LSB) value unit`;
/// every part may be absent.
#[derive(Debug, Default, PartialEq)]
pub(super) struct Scaled {
    /// The soft-scale name in brackets (`Sens. DeflSens`).
    pub soft: Option<String>,
    /// The hard scale per stored integer step (V/LSB, mV/LSB, …).
    pub per_lsb: Option<f64>,
    /// The hard value after the parentheses.
    pub value: Option<f64>,
    /// The unit after the hard value.
    pub unit: String,
}

impl Scaled {
    /// Parses the value of a `\@…` line.
    pub fn parse(v: &str) -> Scaled {
        let mut s = Scaled::default();
        let mut rest = v.trim();
        if let Some(r) = rest.strip_prefix(['V', 'C', 'S']) {
            if r.starts_with(' ') || r.is_empty() {
                rest = r.trim_start();
            }
        }
        if let Some(r) = rest.strip_prefix('[') {
            if let Some(close) = r.find(']') {
                s.soft = Some(r[..close].trim().to_string());
                rest = r[close + 1..].trim_start();
            }
        }
        if let Some(r) = rest.strip_prefix('(') {
            if let Some(close) = r.find(')') {
                s.per_lsb = first_number(&r[..close]);
                rest = r[close + 1..].trim_start();
            }
        }
        let mut parts = rest.splitn(2, char::is_whitespace);
        s.value = parts.next().and_then(|t| t.parse().ok());
        s.unit = parts.next().unwrap_or("").trim().to_string();
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_keep_their_group_prefix_and_scaled_values_split() {
        assert_eq!(
            split_key("@4:Z scale: V [Sens. DeflSens] (0.0003750000 V/LSB) 2.5 V"),
            Some((
                "@4:Z scale",
                " V [Sens. DeflSens] (0.0003750000 V/LSB) 2.5 V"
            ))
        );
        assert_eq!(
            split_key("Capture mode : Previous"),
            Some(("Capture mode ", " Previous"))
        );
        let s = Scaled::parse("V [Sens. DeflSens] (0.0003750000 V/LSB) 2.500000 V");
        assert_eq!(s.soft.as_deref(), Some("Sens. DeflSens"));
        assert_eq!(s.per_lsb, Some(0.000375));
        assert_eq!(s.value, Some(2.5));
        assert_eq!(s.unit, "V");
        let s = Scaled::parse("V 21.90000 nm/V");
        assert_eq!((s.value, s.unit.as_str()), (Some(21.9), "nm/V"));
        // The broken field of the 9.20 force volume: no hard scale.
        let s = Scaled::parse("V [Sens. Zsens] (\\Data length V/LSB) 151.4807 V");
        assert_eq!((s.per_lsb, s.value), (None, Some(151.4807)));
        assert_eq!(
            split_list("1041, 2083, 1041,"),
            [Some(1041.0), Some(2083.0), Some(1041.0)]
        );
        assert_eq!(split_list("Z,  , Z,"), [None, None, None]);
        assert_eq!(split_list("512 0"), [Some(512.0), Some(0.0)]);
    }
}
