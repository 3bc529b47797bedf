//! What can be replayed, as a list of curves of segments: MCAP logs
//! written by `afmfit serve` (segments byte for byte, on their recorded
//! keys), instrument files (through afmfit's readers), and synthetic
//! curves (`synth:N` or `synth:N:POINTS`).

use afmfit::curve::Curve;
use afmfit::formats::{read_path, ReadOptions};
use afmfit::mcap_log::read_messages;
use afmfit::synth::{synthesize, SynthParams};
use afmfit::wire::{SegmentMsg, WireEncoding};
use anyhow::{bail, Context, Result};
use std::path::Path;

/// One segment ready to publish.
#[derive(Debug, Clone)]
pub struct Outgoing {
    /// Zenoh key (`<prefix>/<instrument>/segments`).
    pub key: String,
    /// Payload, exactly as it will be sent.
    pub bytes: Vec<u8>,
    /// Zenoh encoding string.
    pub encoding: String,
    /// Seconds to wait before sending it at recorded speed (×1).
    pub delay_s: f64,
    /// True when this segment completes its curve.
    pub completes: bool,
    /// Sequence number inside the payload (for the report).
    pub seq: u64,
}

/// One curve's segments, with where it came from.
#[derive(Debug, Clone)]
pub struct OutgoingCurve {
    /// Instrument id.
    pub instrument: String,
    /// Curve id (matches the fits' `curve_id`).
    pub curve_id: String,
    /// Curve index (matches the fits' `curve_index`).
    pub curve_index: u64,
    /// The segments, in order.
    pub segments: Vec<Outgoing>,
}

/// Settings for turning curves into segment messages.
pub struct Encode<'a> {
    /// Instrument id for files and synthetic curves.
    pub instrument: &'a str,
    /// Reader overrides.
    pub read: &'a ReadOptions,
}

/// Duration of a segment as measured, s: from its time column, else its
/// length over the sampling rate, else 0.
fn duration_s(c: &Curve, i: usize) -> f64 {
    let s = &c.segments[i];
    match (s.time.first(), s.time.last()) {
        (Some(a), Some(b)) if (b - a).is_finite() && b > a => b - a,
        _ => c
            .meta
            .sampling_rate
            .filter(|r| *r > 0.0)
            .map_or(0.0, |r| s.len() as f64 / r),
    }
}

/// Segment messages of curves (files, synthetic). Sequence numbers are
/// assigned later, at send time, so they count up across inputs.
pub fn from_curves(
    curves: &[Curve],
    enc: &Encode,
) -> Vec<(OutgoingCurve, Vec<SegmentMsg>, Vec<f64>)> {
    curves
        .iter()
        .map(|c| {
            let curve_id = afmfit::wire::curve_id(&c.source, c.index);
            let msgs = SegmentMsg::from_curve(c, enc.instrument, &curve_id, 0);
            let delays = (0..c.segments.len()).map(|i| duration_s(c, i)).collect();
            (
                OutgoingCurve {
                    instrument: enc.instrument.to_string(),
                    curve_id,
                    curve_index: c.index as u64,
                    segments: Vec::new(),
                },
                msgs,
                delays,
            )
        })
        .collect()
}

/// A synthetic curve whose approach has about `points` samples.
pub fn synth_curve(seed: u64, points: usize) -> Curve {
    let mut p = SynthParams::varied(seed);
    let n0 = synthesize(&p, seed).segments[0].len().max(1);
    p.sampling_rate *= points as f64 / n0 as f64;
    let mut c = synthesize(&p, seed);
    c.source = format!("synth:{seed}");
    c
}

/// Parses `synth:N` / `synth:N:POINTS`.
pub fn synth_spec(spec: &str) -> Option<Result<(u64, usize)>> {
    let rest = spec.strip_prefix("synth:")?;
    let mut it = rest.split(':');
    let n = it.next().and_then(|s| s.parse::<u64>().ok());
    let points = match it.next() {
        Some(s) => s.parse::<usize>().ok(),
        None => Some(1000),
    };
    Some(match (n, points) {
        (Some(n), Some(p)) if p >= 10 => Ok((n, p)),
        _ => Err(anyhow::anyhow!(
            "{spec}: expected synth:N or synth:N:POINTS (POINTS ≥ 10)"
        )),
    })
}

/// Reads an input: `synth:…`, an MCAP log, or an instrument file.
pub enum Input {
    /// Curves to encode.
    Curves(Vec<Curve>),
    /// Recorded segments, byte for byte.
    Recorded(Vec<OutgoingCurve>),
}

/// The inputs with each folder replaced by the instrument files and MCAP
/// logs under it (recursively, in sorted order, so that a folder of
/// rotated logs replays in order), each marked whether it came from a
/// folder.
pub fn expand_folders(inputs: &[String]) -> Result<Vec<(String, bool)>> {
    let mut out = Vec::new();
    for spec in inputs {
        let path = Path::new(spec);
        if synth_spec(spec).is_none() && path.is_dir() {
            let files = afmfit::formats::find_files_where(&[path.to_path_buf()], |p| {
                afmfit::formats::is_known_suffix(p) || is_mcap(&p.to_string_lossy())
            })?;
            out.extend(files.into_iter().map(|f| (f.display().to_string(), true)));
        } else {
            out.push((spec.clone(), false));
        }
    }
    Ok(out)
}

fn is_mcap(spec: &str) -> bool {
    spec.to_ascii_lowercase().ends_with(".mcap")
}

/// Reads one input path or spec.
pub fn read_input(spec: &str, prefix: &str, read: &ReadOptions) -> Result<Input> {
    if let Some(s) = synth_spec(spec) {
        let (n, points) = s?;
        return Ok(Input::Curves(
            (1..=n).map(|seed| synth_curve(seed, points)).collect(),
        ));
    }
    let path = Path::new(spec);
    if is_mcap(spec) {
        return Ok(Input::Recorded(from_mcap(path, prefix)?));
    }
    // The reader's error names the file and the reason.
    let curves = read_path(path, read)?;
    Ok(Input::Curves(curves))
}

/// The raw segments of an MCAP log, grouped into curves in the order they
/// were received, with the recorded time between them.
pub fn from_mcap(path: &Path, prefix: &str) -> Result<Vec<OutgoingCurve>> {
    let (messages, _, stopped) =
        read_messages(path).with_context(|| format!("reading {}", path.display()))?;
    if let Some(why) = stopped {
        eprintln!(
            "afmfit-replay: {}: unfinished log, replaying what was read ({why})",
            path.display()
        );
    }
    let mut curves: Vec<OutgoingCurve> = Vec::new();
    let mut open: std::collections::HashMap<(String, String), usize> = Default::default();
    let mut last_time: Option<u64> = None;
    for m in messages {
        let Some(key) = m.topic.strip_prefix('/') else {
            continue;
        };
        if !(key.starts_with(prefix) && key.ends_with("/segments")) {
            continue;
        }
        let delay_s = last_time.map_or(0.0, |t| m.log_time_ns.saturating_sub(t) as f64 * 1e-9);
        last_time = Some(m.log_time_ns);
        let (encoding, parsed) = match WireEncoding::from_mcap(&m.message_encoding) {
            Some(e) => (e.mime().to_string(), SegmentMsg::decode(&m.data, e).ok()),
            None => (m.message_encoding.clone(), None),
        };
        // Segments that do not decode are replayed too (as recorded), each
        // as a curve of its own: the fitter will refuse them again.
        let (instrument, curve_id, index, completes, seq) = match &parsed {
            Some(s) => (
                s.instrument.clone(),
                s.curve_id.clone(),
                s.curve_index,
                s.completes_curve(),
                s.seq,
            ),
            None => (
                String::new(),
                format!("undecodable@{}", m.log_time_ns),
                0,
                true,
                0,
            ),
        };
        let out = Outgoing {
            key: key.to_string(),
            bytes: m.data,
            encoding,
            delay_s,
            completes,
            seq,
        };
        let k = (instrument.clone(), curve_id.clone());
        let starts = parsed.as_ref().is_none_or(|s| s.segment_index == 0);
        let slot = match open.get(&k) {
            Some(&i) if !starts => i,
            _ => {
                curves.push(OutgoingCurve {
                    instrument,
                    curve_id,
                    curve_index: index,
                    segments: Vec::new(),
                });
                open.insert(k.clone(), curves.len() - 1);
                curves.len() - 1
            }
        };
        curves[slot].segments.push(out);
        if completes {
            open.remove(&k);
        }
    }
    if curves.is_empty() {
        bail!("{}: no segments under /{prefix}/*/segments", path.display());
    }
    Ok(curves)
}

/// Parses a curve selection like `0-9,12,20-` (ordinals over all inputs).
pub fn parse_selection(spec: &str) -> Result<Vec<(usize, usize)>> {
    spec.split(',')
        .map(|part| {
            let part = part.trim();
            let (a, b) = match part.split_once('-') {
                Some((a, b)) => (a, b),
                None => (part, part),
            };
            let a: usize = if a.is_empty() {
                0
            } else {
                a.parse().with_context(|| format!("--curves {spec:?}"))?
            };
            let b: usize = if b.is_empty() {
                usize::MAX
            } else {
                b.parse().with_context(|| format!("--curves {spec:?}"))?
            };
            if b < a {
                bail!("--curves {spec:?}: {b} < {a}");
            }
            Ok((a, b))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selections_and_specs_parse() {
        assert_eq!(
            parse_selection("0-2,5,7-").unwrap(),
            vec![(0, 2), (5, 5), (7, usize::MAX)]
        );
        assert!(parse_selection("3-1").is_err());
        assert_eq!(synth_spec("synth:4").unwrap().unwrap(), (4, 1000));
        assert_eq!(synth_spec("synth:4:200").unwrap().unwrap(), (4, 200));
        assert!(synth_spec("synth:x").unwrap().is_err());
        assert!(synth_spec("file.csv").is_none());
    }

    #[test]
    fn synthetic_curves_have_the_asked_length() {
        let c = synth_curve(3, 1000);
        let n = c.segments[0].len();
        assert!((950..=1050).contains(&n), "{n}");
    }
}
