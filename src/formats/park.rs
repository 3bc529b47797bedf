//! Park Systems spectroscopy files (`.tiff`, `.tif`): force–distance
//! curves in private tags of a plain little-endian TIFF.
//!
//! Implemented from the decoding notes in `shared/spec/formats-new.md` §3
//! and the bytes of the shared example; the TIFF container is read with
//! the `tiff` crate, which hands over the raw bytes of two tags:
//!
//! * **50438, spectroscopy header.** Eight 96-byte channel records (name:
//!   32 UTF-16 code units, unit: 8, gain f64, is-x and is-y i32), then at
//!   byte 768 the i32s numOfChannels, average, numOfDataAllDir (samples per
//!   curve, both directions), numOfPoints (curves) and the driving channel;
//!   f32 forward/backward period and speed (µm/s) at 788; the F-D block at
//!   976: ForceConstantNewtonPerMeter (f64), SensitivityVoltPerMicroMeter
//!   (f64), ForceLimitVolt (f32). Observed offsets in the file here (header
//!   of 2972 bytes): dataType i32 at 1108 (0 int16, 1 int32, 2 float32;
//!   checked against the sample width the data length implies) and one
//!   (x, y, time) f32 triple per point (µm) from 1208.
//! * **50439, data.** Point-major: for each point, each channel in order,
//!   numOfDataAllDir samples; value = sample × channel gain, in the
//!   channel's unit (`V`, `nN`, `um`, `usec`).
//!
//! Each curve is split into its halves: the first numOfDataAllDir / 2
//! samples are the approach (forward: the driving `Z Scan` channel goes
//! down and the force rises to the limit), the rest the retract. Neither
//! pspylib nor nanoAFMr splits; Gwyddion's comment says each spectrum
//! "should be two curves, forward and back".
//!
//! | channel | becomes |
//! |---|---|
//! | `Force` (nN) | `force` (N) and `deflection` = force / k (m) |
//! | `Vertical (A-B)` (V) | `deflection_volts` (V) |
//! | `Z Scan` (µm) | `height_piezo` (m), as stored: it decreases towards the sample |
//! | `Time Stamp` (µs) | `time` (s) |
//!
//! Where the readers leave a choice, physics decides:
//!
//! * **Force.** The instrument's `Force` channel is used, not k × sensitivity
//!   × A−B: at the end of the approach it equals ForceLimitVolt × k /
//!   Sensitivity (2.170 V × 42 N/m × 16.67 nm/V = 1.519 µN, to 0.02 %), i.e.
//!   the approach stops where the instrument's force reaches its limit,
//!   while the A−B rise (2.004 V) would give 1.403 µN. A
//!   [`ReadOptions`] spring constant or sensitivity rescales it by the
//!   ratio to the file's value.
//! * **Padding.** A half stops early when the force limit is reached; the
//!   rest of its samples repeat the last one (same time stamp). Samples
//!   whose time stamp does not advance are dropped: no new measurement.
//!
//! Metadata: k; sensitivity = 1 / SensitivityVoltPerMicroMeter (m/V);
//! set point = ForceLimitVolt × sensitivity × k; approach and retract
//! speed (µm/s → m/s); sampling rate from the time stamps; position x, y.
//! A `Z Detector` channel (closed-loop height, constant in the file here)
//! is not read.

use super::{FormatError, ReadOptions};
use crate::curve::{Curve, Metadata, Segment, SegmentKind};
use std::io::Cursor;
use tiff::decoder::{Decoder, Limits};
use tiff::tags::Tag;

/// Park's magic-number tag.
const TAG_MAGIC: u16 = 50432;
/// Spectroscopy header tag.
const TAG_SPECT_HEADER: u16 = 50438;
/// Spectroscopy data tag.
const TAG_SPECT_DATA: u16 = 50439;
/// Largest tag read (bytes); the crate holds a tag as one value per byte.
const MAX_TAG: usize = 16 << 20;
/// Size of one channel record in the header.
const CHANNEL_RECORD: usize = 96;
/// Byte offset of the observed `dataType` word.
const DATA_TYPE_AT: usize = 1108;
/// Byte offset of the observed (x, y, time) triples.
const POSITIONS_AT: usize = 1208;

/// True when `bytes` is a TIFF with Park's spectroscopy data tag.
pub fn detect(bytes: &[u8]) -> bool {
    (bytes.starts_with(b"II*\0") || bytes.starts_with(b"MM\0*"))
        && decoder(bytes).is_ok_and(|mut d| {
            d.find_tag(Tag::Unknown(TAG_SPECT_DATA))
                .is_ok_and(|v| v.is_some())
        })
}

fn decoder(bytes: &[u8]) -> tiff::TiffResult<Decoder<Cursor<&[u8]>>> {
    let mut limits = Limits::default();
    limits.ifd_value_size = MAX_TAG;
    Ok(Decoder::new(Cursor::new(bytes))?.with_limits(limits))
}

/// One channel record of the header.
#[derive(Debug)]
struct Channel {
    name: String,
    unit: String,
    gain: f64,
}

/// Little-endian readers over the header bytes.
struct Le<'a>(&'a [u8]);

impl Le<'_> {
    fn bytes<const N: usize>(&self, at: usize) -> Option<[u8; N]> {
        self.0.get(at..at + N)?.try_into().ok()
    }
    fn i32(&self, at: usize) -> Option<i32> {
        self.bytes(at).map(i32::from_le_bytes)
    }
    fn f32(&self, at: usize) -> Option<f64> {
        self.bytes(at).map(f32::from_le_bytes).map(f64::from)
    }
    fn f64(&self, at: usize) -> Option<f64> {
        self.bytes(at).map(f64::from_le_bytes)
    }
    fn utf16(&self, at: usize, units: usize) -> Option<String> {
        let b = self.0.get(at..at + 2 * units)?;
        let u: Vec<u16> = b
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .take_while(|&c| c != 0)
            .collect();
        Some(String::from_utf16_lossy(&u))
    }
}

/// Reads every curve of a Park spectroscopy TIFF.
///
/// # Errors
///
/// [`FormatError::Malformed`] (naming the file) when the TIFF or its Park
/// tags cannot be read or do not fit together;
/// [`FormatError::MissingMetadata`] when the spring constant or the
/// sensitivity is not positive and not given in `opts`.
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    let bad = |why: String| FormatError::malformed(name, why);
    let tiff_err = |e: tiff::TiffError| bad(format!("TIFF: {e}"));
    let mut d = decoder(bytes).map_err(tiff_err)?;
    if d.find_tag(Tag::Unknown(TAG_MAGIC))
        .map_err(tiff_err)?
        .is_none()
    {
        return Err(bad(
            "TIFF without Park Systems' tag 50432: not a Park file".into()
        ));
    }
    let tag = |d: &mut Decoder<Cursor<&[u8]>>, t: u16| -> Result<Vec<u8>, FormatError> {
        match d.find_tag(Tag::Unknown(t)).map_err(tiff_err)? {
            Some(v) => v.into_u8_vec().map_err(tiff_err),
            None => Err(bad(format!(
                "Park TIFF without tag {t}: an image, not spectroscopy"
            ))),
        }
    };
    let header = tag(&mut d, TAG_SPECT_HEADER)?;
    let data = tag(&mut d, TAG_SPECT_DATA)?;
    let h = Le(&header);
    let short = || {
        bad(format!(
            "spectroscopy header of {} bytes is too short",
            header.len()
        ))
    };

    let n_channels = h.i32(768).ok_or_else(short)?;
    let n_all = h.i32(776).ok_or_else(short)?;
    let n_points = h.i32(780).ok_or_else(short)?;
    if !(1..=8).contains(&n_channels) || n_all < 2 || n_points < 1 {
        return Err(bad(format!(
            "spectroscopy header: {n_channels} channels, {n_all} samples, {n_points} points"
        )));
    }
    let (n_channels, n_all, n_points) = (n_channels as usize, n_all as usize, n_points as usize);
    let channels: Vec<Channel> = (0..n_channels)
        .map(|c| {
            let at = c * CHANNEL_RECORD;
            Some(Channel {
                name: h.utf16(at, 32)?,
                unit: h.utf16(at + 64, 8)?,
                gain: h.f64(at + 80)?,
            })
        })
        .collect::<Option<_>>()
        .ok_or_else(short)?;
    let speed_fwd = h.f32(796);
    let speed_bwd = h.f32(800);
    let k_file = h.f64(976).ok_or_else(short)?;
    let volt_per_um = h.f64(984).ok_or_else(short)?;
    let force_limit = h.f32(992);

    let values = n_points
        .checked_mul(n_channels)
        .and_then(|v| v.checked_mul(n_all))
        .filter(|&v| v > 0 && data.len() % v == 0)
        .ok_or_else(|| {
            bad(format!(
                "data tag of {} bytes is not {n_points} points × {n_channels} channels × {n_all} samples",
                data.len()
            ))
        })?;
    let width = data.len() / values;
    let data_type = h.i32(DATA_TYPE_AT);
    let decode: fn(&[u8]) -> f64 = match (width, data_type) {
        (2, Some(0) | None) => |b| f64::from(i16::from_le_bytes([b[0], b[1]])),
        (4, Some(1)) => |b| f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        (4, Some(2) | None) => |b| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        _ => {
            return Err(bad(format!(
                "{width}-byte samples but dataType {data_type:?} (0 int16, 1 int32, 2 float32)"
            )))
        }
    };

    let file_sens = (volt_per_um.is_finite() && volt_per_um > 0.0).then(|| 1e-6 / volt_per_um);
    let file_k = (k_file.is_finite() && k_file > 0.0).then_some(k_file);
    let k = opts
        .spring_constant
        .or(file_k)
        .ok_or_else(|| FormatError::MissingMetadata {
            path: name.to_string(),
            what: "spring constant".into(),
            flag: "--spring-constant".into(),
        })?;
    let sensitivity =
        opts.sensitivity
            .or(file_sens)
            .ok_or_else(|| FormatError::MissingMetadata {
                path: name.to_string(),
                what: "deflection sensitivity".into(),
                flag: "--sensitivity".into(),
            })?;
    // The Force channel is the instrument's k × sensitivity × signal:
    // user calibration rescales it.
    let rescale = file_k.map_or(1.0, |f| k / f) * file_sens.map_or(1.0, |f| sensitivity / f);

    let find = |pred: &dyn Fn(&Channel) -> bool| channels.iter().position(pred);
    let force_ch = find(&|c| c.name == "Force");
    let volts_ch = find(&|c| c.name.starts_with("Vertical") && c.unit == "V");
    let z_ch = find(&|c| c.name == "Z Scan");
    let time_ch = find(&|c| c.name == "Time Stamp");
    let z_ch = z_ch.ok_or_else(|| bad("no Z Scan channel".into()))?;
    if force_ch.is_none() && volts_ch.is_none() {
        return Err(bad("neither a Force nor a Vertical (A-B) channel".into()));
    }
    let unit_factor = |c: &Channel| -> Result<f64, FormatError> {
        Ok(match c.unit.as_str() {
            "nN" => 1e-9,
            "uN" | "µN" => 1e-6,
            "N" | "V" | "m" | "s" => 1.0,
            "um" | "µm" | "usec" | "us" => 1e-6,
            "nm" | "nsec" | "ns" => 1e-9,
            "msec" | "ms" => 1e-3,
            u => return Err(bad(format!("channel {:?}: unknown unit {u:?}", c.name))),
        })
    };
    let channel = |p: usize, c: usize| -> Result<Vec<f64>, FormatError> {
        let ch = &channels[c];
        let f = unit_factor(ch)? * ch.gain;
        let start = ((p * n_channels + c) * n_all) * width;
        Ok(data[start..start + n_all * width]
            .chunks_exact(width)
            .map(|b| decode(b) * f)
            .collect())
    };

    let mut curves = Vec::with_capacity(n_points);
    for p in 0..n_points {
        let z = channel(p, z_ch)?;
        let force = force_ch.map(|c| channel(p, c)).transpose()?;
        let volts = volts_ch.map(|c| channel(p, c)).transpose()?;
        let time = time_ch.map(|c| channel(p, c)).transpose()?;
        let half = n_all / 2;
        let mut segments = Vec::with_capacity(2);
        for (kind, range) in [
            (SegmentKind::Approach, 0..half),
            (SegmentKind::Retract, half..n_all),
        ] {
            let mut s = Segment::new(kind);
            let mut last_t = f64::NEG_INFINITY;
            for i in range {
                if let Some(t) = &time {
                    if t[i] <= last_t {
                        continue;
                    }
                    last_t = t[i];
                    s.time.push(t[i]);
                }
                s.height_piezo.push(z[i]);
                if let Some(v) = &volts {
                    s.deflection_volts.push(v[i]);
                }
                match &force {
                    Some(f) => {
                        let fi = f[i] * rescale;
                        s.force.push(fi);
                        s.deflection.push(fi / k);
                    }
                    None => {
                        if let Some(v) = &volts {
                            let d = v[i] * sensitivity;
                            s.deflection.push(d);
                            s.force.push(d * k);
                        }
                    }
                }
            }
            if !s.is_empty() {
                segments.push(s);
            }
        }
        let at = POSITIONS_AT + 12 * p;
        let um = |v: Option<f64>| v.filter(|v| v.is_finite()).map(|v| v * 1e-6);
        let rate = segments.first().and_then(|s| {
            let (a, b) = (s.time.first()?, s.time.last()?);
            let r = (s.time.len() - 1) as f64 / (b - a);
            r.is_finite().then_some(r)
        });
        curves.push(Curve {
            source: name.to_string(),
            index: p,
            segments,
            meta: Metadata {
                spring_constant: Some(k),
                sensitivity: Some(sensitivity),
                speed_approach: um(speed_fwd).filter(|v| *v > 0.0),
                speed_retract: um(speed_bwd).filter(|v| *v > 0.0),
                sampling_rate: rate,
                setpoint: force_limit
                    .map(|v| v * sensitivity * k)
                    .filter(|v| v.is_finite() && *v > 0.0),
                position_x: um(h.f32(at)),
                position_y: um(h.f32(at + 4)),
                instrument: Some("Park Systems".into()),
                format: Some("park".into()),
                ..Metadata::default()
            },
        });
    }
    Ok(curves)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::test_support::{cuts_and_flips, load_format};

    const FILE: &str = "nanoafmr_ForceCurve_009.tiff";

    fn rel(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs()
    }

    #[test]
    fn spectroscopy_curves_split_in_halves() {
        let Some(b) = load_format(FILE) else { return };
        assert!(detect(&b));
        let cs = match read(FILE, &b, &ReadOptions::default()) {
            Ok(c) => c,
            Err(e) => panic!("{e}"),
        };
        // pspylib and nanoAFMr: 7 points of 1024 samples, k 42 N/m,
        // sensitivity 1 / 59.988 V/µm = 1.667e-8 m/V.
        assert_eq!(cs.len(), 7);
        let m = &cs[0].meta;
        assert_eq!(m.spring_constant, Some(42.0));
        assert!(rel(m.sensitivity.unwrap_or(0.0), 1.667e-8, 1e-9));
        // pspylib: point 0 at (2.6475610733032227, 1.9969512224197388) µm.
        assert!(rel(
            m.position_x.unwrap_or(0.0),
            2.6475610733032227e-6,
            1e-12
        ));
        assert!(rel(
            cs[6].meta.position_y.unwrap_or(0.0),
            0.8871951103210449e-6,
            1e-12
        ));
        let (a, r) = (&cs[0].segments[0], &cs[0].segments[1]);
        assert_eq!(
            (a.kind, r.kind),
            (SegmentKind::Approach, SegmentKind::Retract)
        );
        // pspylib / nanoAFMr first approach samples (stored nN, µm, µs).
        assert!(rel(a.force[0], 6.93946897983551e-10, 1e-6));
        assert!(rel(a.height_piezo[0], -3.8532856106758115e-07, 1e-6));
        assert!(rel(a.time[0], 0.00012, 1e-6));
        assert!(rel(a.deflection_volts[0], -0.5877685546875, 1e-9));
        // Both readers end the half on 1.519512451171875e-06 N at time
        // 14.29652 s, repeated: the repeats (no new time stamp) are dropped.
        assert!(rel(
            *a.force.last().unwrap_or(&0.0),
            1.519512451171875e-06,
            1e-6
        ));
        assert!(rel(*a.time.last().unwrap_or(&0.0), 14.29652, 1e-6));
        assert!(a.len() < 512 && a.time.windows(2).all(|w| w[1] > w[0]));
        // Physics: the approach stops at the force limit,
        // ForceLimitVolt 2.170023 V × k × sensitivity.
        let limit = m.setpoint.unwrap_or(0.0);
        assert!(rel(limit, 2.170023202896118 * 42.0 * 1.667e-8, 1e-6));
        for c in &cs {
            let f = &c.segments[0].force;
            assert!(rel(f[f.len() - 1], limit, 0.002), "point {}", c.index);
        }
        // The retract starts at the force limit and ends off the surface.
        assert!(r.force[0] > 0.9 * limit && r.force[r.len() - 1].abs() < 0.01 * limit);
        // Z Scan goes down on approach (towards the sample) and back up.
        assert!(a.height_piezo[0] > a.height_piezo[a.len() - 1]);
    }

    #[test]
    fn synthetic_file_runs_on_a_fresh_clone() {
        // Made by fuzz/make_seeds_new_formats.py from the layout above: 2
        // points × 4 channels × 64 samples, k 0.5 N/m, 50 V/µm, the
        // approach's last 4 samples repeats of its 28th.
        let Some(b) = crate::formats::test_support::repo_file("tests/data/park_synthetic.tiff")
        else {
            panic!("tests/data/park_synthetic.tiff missing")
        };
        assert!(detect(&b));
        let cs = match read("syn.tiff", &b, &ReadOptions::default()) {
            Ok(c) => c,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(cs.len(), 2);
        let (a, r) = (&cs[1].segments[0], &cs[1].segments[1]);
        assert_eq!((a.len(), r.len()), (28, 32));
        assert_eq!(cs[1].meta.spring_constant, Some(0.5));
        assert!(rel(cs[1].meta.sensitivity.unwrap_or(0.0), 2e-8, 1e-12));
        assert!(rel(cs[1].meta.position_x.unwrap_or(0.0), 2.5e-6, 1e-7));
        assert!(rel(cs[1].meta.speed_approach.unwrap_or(0.0), 2e-8, 1e-6));
        // Time stamps 100 µs + 0.1 s × i; Z Scan 0 → −0.3 µm × 27/31.
        assert!(rel(a.time[27], 100e-6 + 2.7, 1e-6));
        assert!(rel(a.height_piezo[27], -0.3e-6 * 27.0 / 31.0, 1e-6));
        // deflection = force / k.
        assert!(rel(a.deflection[27], a.force[27] / 0.5, 1e-12));
    }

    #[test]
    fn user_calibration_rescales_the_force() {
        let Some(b) = load_format(FILE) else { return };
        let opts = ReadOptions {
            spring_constant: Some(21.0),
            sensitivity: None,
        };
        let cs = read(FILE, &b, &opts).unwrap_or_default();
        assert!(rel(
            cs[0].segments[0].force[0],
            6.93946897983551e-10 / 2.0,
            1e-6
        ));
    }

    #[test]
    fn corrupt_input_gives_an_error_naming_the_file_or_curves() {
        let Some(b) = load_format(FILE) else { return };
        cuts_and_flips(&b, 40, 150, 5, |bytes, _| {
            match read("bad.tiff", bytes, &ReadOptions::default()) {
                Ok(_) => {}
                Err(FormatError::Malformed { path, .. })
                | Err(FormatError::MissingMetadata { path, .. }) => {
                    assert_eq!(path, "bad.tiff")
                }
                Err(e) => panic!("{e}"),
            }
        });
        assert!(!detect(b"II*\0"));
        assert!(read("x.tif", b"not a tiff", &ReadOptions::default()).is_err());
    }
}
