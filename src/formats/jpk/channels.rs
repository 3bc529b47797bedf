//! Channel decoding: big-endian samples, the encoder scaling and the
//! conversion chain down `base-calibration-slot` to a slot in SI units.

use super::archive::Archive;
use super::properties::parse_f64;
use super::view::View;
use crate::formats::{FormatError, ReadOptions};

/// Channel giving the force column (slot `force`, N).
pub(super) const FORCE_CHANNEL: &str = "vDeflection";
/// Most affine steps of a channel (encoder plus conversion slots).
const MAX_STEPS: usize = 16;

/// Raw sample encodings (all big-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Enc {
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Enc {
    fn size(self) -> usize {
        match self {
            Enc::I16 | Enc::U16 => 2,
            Enc::I32 | Enc::U32 | Enc::F32 => 4,
            Enc::I64 | Enc::U64 | Enc::F64 => 8,
        }
    }
}

/// The affine steps `v = m·v + o` from raw value to target unit, in order
/// of application (encoder first).
#[derive(Debug, Clone, Copy)]
struct Steps {
    steps: [(f64, f64); MAX_STEPS],
    len: usize,
}

impl Steps {
    fn new() -> Steps {
        Steps {
            steps: [(1.0, 0.0); MAX_STEPS],
            len: 0,
        }
    }

    fn as_slice(&self) -> &[(f64, f64)] {
        self.steps.get(..self.len).unwrap_or_default()
    }

    fn push(&mut self, m: f64, o: f64) -> bool {
        match self.steps.get_mut(self.len) {
            Some(slot) => {
                *slot = (m, o);
                self.len += 1;
                true
            }
            None => false,
        }
    }

    #[inline]
    fn apply(&self, raw: f64) -> f64 {
        self.as_slice().iter().fold(raw, |v, &(m, o)| v * m + o)
    }
}

/// Decodes big-endian samples and converts each through `steps`.
fn decode(data: &[u8], enc: Enc, steps: &Steps) -> Vec<f64> {
    fn go<const N: usize>(data: &[u8], steps: &Steps, f: impl Fn([u8; N]) -> f64) -> Vec<f64> {
        data.chunks_exact(N)
            .map(|c| steps.apply(f(c.try_into().unwrap_or([0; N]))))
            .collect()
    }
    match enc {
        Enc::I16 => go(data, steps, |b| f64::from(i16::from_be_bytes(b))),
        Enc::U16 => go(data, steps, |b| f64::from(u16::from_be_bytes(b))),
        Enc::I32 => go(data, steps, |b| f64::from(i32::from_be_bytes(b))),
        Enc::U32 => go(data, steps, |b| f64::from(u32::from_be_bytes(b))),
        Enc::I64 => go(data, steps, |b| i64::from_be_bytes(b) as f64),
        Enc::U64 => go(data, steps, |b| u64::from_be_bytes(b) as f64),
        Enc::F32 => go(data, steps, |b| f64::from(f32::from_be_bytes(b))),
        Enc::F64 => go(data, steps, f64::from_be_bytes),
    }
}

/// Context for error messages and overrides while converting a channel.
pub(super) struct Conv<'v, 'a> {
    pub(super) view: &'v View<'a>,
    pub(super) name: &'v str,
    pub(super) ctx: &'v str,
    pub(super) opts: &'v ReadOptions,
}

impl Conv<'_, '_> {
    fn bad(&self, ch: &str, reason: impl std::fmt::Display) -> FormatError {
        FormatError::malformed(self.name, format!("{}: channel {ch}: {reason}", self.ctx))
    }

    /// `channel.<ch>.data.<suffix>`, else `channel.<ch>.<suffix>` (the shared
    /// `lcd-info.N.*` keys map to the latter).
    fn channel_key(&self, ch: &str, suffix: &str) -> Option<&str> {
        self.view
            .get(&format!("channel.{ch}.data.{suffix}"))
            .or_else(|| self.view.get(&format!("channel.{ch}.{suffix}")))
    }

    /// Raw encoding and encoder scaling of channel `ch`.
    fn encoder(&self, ch: &str) -> Result<(Enc, Option<(f64, f64)>), FormatError> {
        let scaling = |s: &Self| -> Option<(f64, f64)> {
            let m = s
                .channel_key(ch, "encoder.scaling.multiplier")
                .and_then(parse_f64)?;
            let o = s
                .channel_key(ch, "encoder.scaling.offset")
                .and_then(parse_f64)?;
            Some((m, o))
        };
        let float = |enc: Enc| -> Result<(Enc, Option<(f64, f64)>), FormatError> {
            Ok((enc, scaling(self)))
        };
        match self.channel_key(ch, "encoder.type").map(str::trim) {
            Some(t) => {
                let enc = match t {
                    "signedshort" => Enc::I16,
                    "unsignedshort" => Enc::U16,
                    "signedinteger" => Enc::I32,
                    "unsignedinteger" => Enc::U32,
                    "signedlong" => Enc::I64,
                    "unsignedlong" => Enc::U64,
                    "float" | "signedfloat" | "float-data" => return float(Enc::F32),
                    "double" | "signeddouble" | "double-data" => return float(Enc::F64),
                    other => {
                        return Err(self.bad(ch, format!("unsupported encoder type {other:?}")))
                    }
                };
                match scaling(self) {
                    Some(s) => Ok((enc, Some(s))),
                    None => Err(self.bad(ch, "encoder scaling multiplier/offset missing")),
                }
            }
            None => match self.channel_key(ch, "type").map(str::trim) {
                Some("float-data" | "float") => float(Enc::F32),
                Some("double-data" | "double") => float(Enc::F64),
                Some(other) => Err(self.bad(ch, format!("no encoder for data type {other:?}"))),
                None => Err(self.bad(ch, "no encoder type")),
            },
        }
    }

    /// The conversion steps from the base slot to `target`, in order of
    /// application.
    fn chain(&self, ch: &str, target: &str, steps: &mut Steps) -> Result<(), FormatError> {
        let conv = format!("channel.{ch}.conversion-set");
        let base = self
            .view
            .get(&format!("{conv}.conversions.base"))
            .map(str::trim)
            .ok_or_else(|| self.bad(ch, "no conversion-set.conversions.base"))?;
        let mut collected: Vec<(f64, f64)> = Vec::new();
        let mut slot = target.to_string();
        while slot != base {
            if collected.len() >= MAX_STEPS - 1 {
                return Err(self.bad(
                    ch,
                    format!("conversion chain to slot {target:?} too long or cyclic"),
                ));
            }
            let overridden = match (ch, slot.as_str()) {
                (FORCE_CHANNEL, "force") => self.opts.spring_constant.map(|k| (k, "distance")),
                (FORCE_CHANNEL, "distance") => self.opts.sensitivity.map(|s| (s, "volts")),
                _ => None,
            };
            let next = match overridden {
                Some((m, next)) => {
                    collected.push((m, 0.0));
                    next.to_string()
                }
                None => {
                    let key = |what: &str| format!("{conv}.conversion.{slot}.{what}");
                    let m = self
                        .view
                        .get_f64(&key("scaling.multiplier"))
                        .ok_or_else(|| {
                            self.bad(
                                ch,
                                format!("conversion slot {slot:?} has no scaling multiplier"),
                            )
                        })?;
                    let o = self.view.get_f64(&key("scaling.offset")).ok_or_else(|| {
                        self.bad(
                            ch,
                            format!("conversion slot {slot:?} has no scaling offset"),
                        )
                    })?;
                    collected.push((m, o));
                    self.view
                        .get(&key("base-calibration-slot"))
                        .map(|s| s.trim().to_string())
                        .ok_or_else(|| {
                            self.bad(
                                ch,
                                format!("conversion slot {slot:?} has no base-calibration-slot"),
                            )
                        })?
                }
            };
            slot = next;
        }
        for &(m, o) in collected.iter().rev() {
            if !steps.push(m, o) {
                return Err(self.bad(ch, "conversion chain too long"));
            }
        }
        Ok(())
    }

    /// Decodes channel `ch` (archive entry `entry`) into slot `target`,
    /// expecting the channel's `num-points` samples, else `segment_points`
    /// (else as many as the entry holds).
    pub(super) fn column(
        &self,
        arc: &mut Archive<'_>,
        ch: &str,
        entry: usize,
        target: &str,
        segment_points: Option<usize>,
    ) -> Result<Vec<f64>, FormatError> {
        let (enc, scaling) = self.encoder(ch)?;
        let mut steps = Steps::new();
        if let Some((m, o)) = scaling {
            steps.push(m, o);
        }
        self.chain(ch, target, &mut steps)?;
        let points = match self.channel_key(ch, "num-points") {
            Some(v) => {
                Some(count(v).ok_or_else(|| self.bad(ch, format!("invalid num-points {v:?}")))?)
            }
            None => segment_points,
        };
        let what = format!("{}: channel {ch}", self.ctx);
        let data = match points {
            Some(n) => {
                let bytes = n
                    .checked_mul(enc.size())
                    .ok_or_else(|| self.bad(ch, format!("num-points {n} too large")))?;
                let data = arc.read_entry(entry, bytes as u64, &what)?;
                if data.len() != bytes {
                    let found = if data.len() > bytes {
                        "more".to_string()
                    } else {
                        format!("{} bytes", data.len())
                    };
                    return Err(self.bad(
                        ch,
                        format!("expected {n} samples ({bytes} bytes), found {found}"),
                    ));
                }
                data
            }
            None => {
                let data = arc.read_entry(entry, u64::MAX - 1, &what)?;
                if data.len() % enc.size() != 0 {
                    return Err(self.bad(
                        ch,
                        format!(
                            "{} bytes is not a whole number of {}-byte samples",
                            data.len(),
                            enc.size()
                        ),
                    ));
                }
                data
            }
        };
        Ok(decode(data, enc, &steps))
    }
}

/// A sample count from a property value (`2000`, `2000.0`).
pub(super) fn count(v: &str) -> Option<usize> {
    let x = parse_f64(v)?;
    if x >= 0.0 && x.fract() == 0.0 && x < 9.0e15 {
        Some(x as usize)
    } else {
        None
    }
}
