//! Bruker / Veeco NanoScope force files: single ramps (`.spm`, numbered
//! `.000`–`.999`), force volume maps, PeakForce capture (`.pfc`), hold
//! ramps and ramp scripts.
//!
//! Implemented from the decoding notes in `shared/spec/formats-new.md` §1
//! and checked against the bytes of the shared example files; no code of
//! another reader is used.
//!
//! # Container
//!
//! A Latin-1 text header (`\*Force file list` first; parsed by the private `header` module) of
//! `\*Section` lines and `\Key: value` lines, then binary blocks. Each
//! `\*Ciao force image list` section is one channel: `Data offset`,
//! `Data length`, `Bytes/pixel`, `Samps/line: N_ext N_ret`, the signal
//! (`@4:Image Data: S [DeflectionError] …`, `[ZSensor]`, `[Height]`, …),
//! its hard scale (`@4:Z scale: V [Sens. DeflSens] (0.000375 V/LSB) …`) and
//! a `Spring Constant`. Samples are little-endian signed integers.
//!
//! # Scaling (to SI)
//!
//! | signal | becomes |
//! |---|---|
//! | deflection | counts ÷ d × hard scale (V/LSB) × `@Sens. DeflSens` (nm/V) × 1e-9 = `deflection` (m); × k = `force` (N) |
//! | `[ZSensor]` (Height Sensor) | counts × hard scale × `@Sens. ZsensSens` = `height_measured` (m) |
//! | `[Height]` (only without a Z sensor) | counts ÷ d × hard scale × `@Sens. Zsens` = `height_piezo` (m) |
//! | no height channel | `height_piezo` synthesised: the ramp (`@4:Ramp size` V × `@Sens. Zsens`) in equal steps from the turnaround (0) outwards; PeakForce: a cosine of amplitude `Peak Force Amplitude` (nm) |
//!
//! The height sign is chosen so that the base moves *down* during the
//! approach (afmfit's convention, [`crate::curve`]): the Z sensor counts up
//! towards the sample in some files and down in others (ForceHold vs
//! Script here), so the sign is read off the approach of the first curve.
//!
//! Time: ramps take `@4:Ramp size` ÷ `Forward vel.` (both in V, V/s) over
//! N_ext samples (and `Reverse vel.` for the retract); holds take
//! `Hold Time` over `Hold Samples`; script segments their
//! `Segment Sample Period` or `Segment Duration`; PeakForce one period of
//! `PFT Freq` over both blocks. Speeds are the velocities × `@Sens. Zsens`;
//! the set point is `@4:Trig threshold Deflection` (V) × sensitivity × k
//! (above the baseline when `Trigger mode: Relative`).
//!
//! # Layout
//!
//! A curve is N_ext extend samples, then `Hold Samples` hold samples when
//! the header has them, then N_ret retract samples. The **extend block is
//! stored from the turnaround backwards** (its first sample is the one at
//! the trigger, observed in every file here) and is put in time order; the
//! hold and retract run in time order. Ramp scripts (`Use Ramp Script:
//! Yes`) store their `Segment Samples` in time order, each as its own
//! segment: a Z ramp of positive `Segment Ramp Size` is an approach, a
//! negative one a retract, and a segment without a ramp a
//! [`SegmentKind::Pause`] named `modulation` when its `Segment Modulation
//! Frequency` is above 0 (with that frequency in Hz, and the `Segment
//! Modulation Amplitude` when it is a length: the file here gives pN and
//! V, which are not kept), else `hold`. Ramp holds are named `hold` too. Samples equal to the fill value
//! −32768 are dropped (the unrecorded far end of force-volume extends).
//!
//! Force volume and PeakForce capture maps hold their curves one after
//! another, row by row; the grid is `force/line` columns and as many rows
//! as `Data length` holds — **not** the image grid of `\*Ciao scan list`
//! (the `.pfc` here has a 512 × 512 image but 256 × 256 curves). Each curve
//! gets its grid index (column, row) and the centre of its cell as its
//! position (`X Offset`/`Y Offset` ± `Scan Size` / 2; the scan rotation is
//! not applied).
//!
//! PeakForce capture curves (`Operating mode: Image`) are one drive period:
//! extend (reversed) then retract; the deflection maximum sits `Sync
//! Distance` samples into it (observed), so the period is rotated to put
//! that sample last in the approach, at the bottom of the synthesised
//! cosine.
//!
//! # Where readers disagree: the rules chosen
//!
//! * **Sample width.** `Bytes/pixel` is not trusted (9.2+ files say 2 for
//!   4-byte data). The width is the one for which `Data length` holds a
//!   whole number of curves; for maps, where 2 and 4 can both divide, the
//!   width of the software version (4 from 0x09200000 on, else 2) is tried
//!   first.
//! * **Counts × 256.** A 4-byte channel whose header still says
//!   `Bytes/pixel: 2` (a 16-bit hard scale) holds plain counts in some files
//!   and counts × 256 in others (the 9.20 force volume). The file decides
//!   by physics: the approach must turn at the trigger threshold. The
//!   deflection at the turnaround (minus the baseline for a relative
//!   trigger) is compared with `@4:Trig threshold Deflection`; the divisor
//!   d is 256 when the plain reading overshoots it by more than 16 (the
//!   geometric middle of 1 and 256), else 1. Without a trigger, d is 256
//!   only when the counts leave the 16-bit range.
//! * **Spring constant.** k belongs to the deflection channel: the value in
//!   its `\*Ciao force image list` section is used, never that of another
//!   channel (the Sapphire `.001`: 90 N/m in the deflection section, a
//!   stale 0.0678 in the Height Sensor one). When several deflection
//!   sections disagree (`Force.spm`: 10 and 13.8772), the controller's own
//!   conversion decides: `@Sens. ForceDeflSens` (nN/V) is k × DeflSens, and
//!   219 / 21.9 = 10 N/m, so the section whose k is nearest that ratio is
//!   taken (pyfmreader and nanoforce take the last section, 13.8772);
//!   without a ForceDeflSens in nN/V, the first deflection section.
//! * **Extend order.** Reversed to time order (magic-afm); the retract is
//!   kept as stored (pyfmreader reverses both; Gwyddion the retract).
//!
//! Not read: image channels, the PeakForce height image (magic-afm adds it
//! to the synthesised z), `Deflection Sensitivity Correction`, the scan
//! rotation, channels other than deflection and height.

mod channel;
mod grid;
mod header;
mod layout;
#[cfg(test)]
mod tests;

use super::{FormatError, ReadOptions};
use crate::curve::{Curve, Metadata, Segment, SegmentKind};
use channel::{
    approach_sign, choose_deflection, count, divisor, fill_word, is_fill, Channel, Signal,
};
use grid::Grid;
use header::{Header, Scaled, Section};
use layout::{peakforce_plan, ramp_plan, script_layout, Layout, PlanColumns, Timing};

/// Maps with at least this many curves are decoded on all cores (rayon).
const PARALLEL_MIN_CURVES: usize = 8;

/// True when `bytes` starts like a NanoScope force file (`\*Force file
/// list`).
pub fn detect(bytes: &[u8]) -> bool {
    bytes.starts_with(b"\\*Force file list")
}

/// True when `name` has a NanoScope suffix: `.spm`, `.pfc` or a number
/// `.000`–`.999`.
pub fn has_suffix(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    if lower.ends_with(".spm") || lower.ends_with(".pfc") {
        return true;
    }
    let b = lower.as_bytes();
    b.len() > 4 && b[b.len() - 4] == b'.' && b[b.len() - 3..].iter().all(u8::is_ascii_digit)
}

/// Reads every force curve of a NanoScope force file.
///
/// # Errors
///
/// [`FormatError::Malformed`] (naming the file) when the header or the
/// data blocks do not follow the format, [`FormatError::MissingMetadata`]
/// when the spring constant or the deflection sensitivity is missing and
/// not given in `opts`.
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    read_each(name, bytes, opts, |c| c)?.into_iter().collect()
}

/// Reads every force curve like [`read`] and hands each to `f` as soon as
/// it is decoded, returning what `f` returns, in curve order (curves whose
/// samples are all the fill value are left out). Maps of eight curves or
/// more are decoded on all cores (rayon), `f` running on the thread that
/// decoded the curve: a force volume is decoded and, say, fitted in one
/// pass, and only the curves in flight are held (decoded whole, the
/// 4.2 MB `FV.spm` is 67 MB of samples, and first touching that memory
/// was most of `afmfit info`'s time).
///
/// # Errors
///
/// As [`read`]; `f` only ever gets `Ok` curves (the file is checked
/// whole before any curve is decoded).
pub fn read_each<T, F>(
    name: &str,
    bytes: &[u8],
    opts: &ReadOptions,
    f: F,
) -> Result<Vec<T>, FormatError>
where
    T: Send,
    F: Fn(Result<Curve, FormatError>) -> T + Sync + Send,
{
    let bad = |why: String| FormatError::malformed(name, why);
    if !detect(bytes) {
        return Err(bad(if bytes.starts_with(b"\\*File list") {
            "NanoScope image file: it holds no force curves".into()
        } else {
            "not a NanoScope force file (no \\*Force file list line at the start)".into()
        }));
    }
    let h = Header::parse(bytes);
    let empty = Section::default();
    let scan = h.section("Ciao scan list").unwrap_or(&empty);
    let force = h.section("Ciao force list").unwrap_or(&empty);
    let channels: Vec<Channel> = h
        .sections_named("Ciao force image list")
        .filter_map(Channel::parse)
        .collect();
    let defl = choose_deflection(&h, &channels).ok_or_else(|| {
        bad("no deflection channel (\\*Ciao force image list with [DeflectionError])".into())
    })?;
    let height = channels
        .iter()
        .find(|c| c.signal == Signal::ZSensor)
        .or_else(|| channels.iter().find(|c| c.signal == Signal::Height));

    // Calibration.
    let sens_file = defl
        .soft
        .as_deref()
        .and_then(|s| h.length_per_volt(s))
        .or_else(|| {
            h.length_per_volt("Sens. DeflSens")
                .or_else(|| h.length_per_volt("Sens. Deflection"))
        });
    let sensitivity =
        opts.sensitivity
            .or(sens_file)
            .ok_or_else(|| FormatError::MissingMetadata {
                path: name.to_string(),
                what: "deflection sensitivity".into(),
                flag: "--sensitivity".into(),
            })?;
    let k = opts
        .spring_constant
        .or(defl.spring_constant)
        .ok_or_else(|| FormatError::MissingMetadata {
            path: name.to_string(),
            what: "spring constant".into(),
            flag: "--spring-constant".into(),
        })?;
    if !defl.per_lsb.is_finite() {
        return Err(bad(
            "deflection channel has no hard scale (@4:Z scale … V/LSB)".into(),
        ));
    }

    // Ramp, speeds, hold and script timing.
    let ramp_field = defl
        .section
        .get("@4:Ramp size")
        .or_else(|| force.get("@4:Ramp size Zsweep"))
        .map(Scaled::parse)
        .unwrap_or_default();
    let zsens = ramp_field
        .soft
        .as_deref()
        .and_then(|s| h.length_per_volt(s))
        .or_else(|| h.length_per_volt("Sens. Zsens"))
        .or_else(|| h.length_per_volt("Sens. Zscan"));
    let ramp_v = ramp_field.value.filter(|v| v.is_finite() && *v > 0.0);
    let fwd = force
        .number("Forward vel.")
        .filter(|v| v.is_finite() && *v > 0.0);
    let rev = force
        .number("Reverse vel.")
        .filter(|v| v.is_finite() && *v > 0.0);
    let ramp_m = ramp_v.zip(zsens).map(|(r, z)| r * z);

    let samps = defl.section.list("Samps/line");
    let samps = if samps.first().copied().flatten().is_some() {
        samps
    } else {
        force.list("Samps/line")
    };
    let n_ext = samps
        .first()
        .copied()
        .flatten()
        .and_then(count)
        .unwrap_or(0);
    let n_ret = samps.get(1).copied().flatten().and_then(count).unwrap_or(0);
    let mode = scan
        .get("Operating mode")
        .unwrap_or("Force")
        .to_ascii_lowercase();
    let peakforce = mode != "force" && !mode.contains("volume") && scan.get("PFT Freq").is_some();
    let map = peakforce || mode.contains("volume");
    let version = h
        .find("Version")
        .and_then(|v| u32::from_str_radix(v.trim().trim_start_matches("0x"), 16).ok())
        .unwrap_or(0);

    let mut layouts = Vec::new();
    if peakforce {
        if n_ext == 0 || n_ext != n_ret {
            return Err(bad(format!("PeakForce capture with {n_ext} extend and {n_ret} retract samples (expected equal)")));
        }
        layouts.push(Layout::PeakForce { n: n_ext });
    } else {
        if force
            .get("Use Ramp Script")
            .is_some_and(|v| v.eq_ignore_ascii_case("yes"))
        {
            if let Some(s) = script_layout(force) {
                layouts.push(Layout::Script(s));
            }
        }
        let hold = force.number("Hold Samples").and_then(count).unwrap_or(0);
        if hold > 0 {
            layouts.push(Layout::Ramp {
                ext: n_ext,
                hold,
                ret: n_ret,
            });
        }
        layouts.push(Layout::Ramp {
            ext: n_ext,
            hold: 0,
            ret: n_ret,
        });
    }
    let widths: [usize; 2] = if version >= 0x0920_0000 {
        [4, 2]
    } else {
        [2, 4]
    };
    let nx = if map {
        force
            .number("force/line")
            .and_then(count)
            .filter(|&n| n > 0)
            .unwrap_or(1)
    } else {
        1
    };
    let (layout, width, n_curves) = layouts
        .iter()
        .flat_map(|l| widths.iter().map(move |&w| (l, w)))
        .find_map(|(l, w)| {
            let per = l.samples().checked_mul(w)?;
            if per == 0 || defl.length % per != 0 {
                return None;
            }
            let c = defl.length / per;
            let ok = if map { c > 0 && c % nx == 0 } else { c == 1 };
            ok.then(|| (l.clone(), w, c))
        })
        .ok_or_else(|| {
            bad(format!(
                "deflection channel: Data length {} is not a whole number of curves of {} samples ({} per line) at 2 or 4 bytes",
                defl.length,
                layouts.first().map_or(0, Layout::samples),
                nx
            ))
        })?;
    let per_curve = layout.samples();
    for c in std::iter::once(defl).chain(height) {
        let need = n_curves * per_curve * width;
        if c.length < need
            || c.offset
                .checked_add(need)
                .is_none_or(|end| end > bytes.len())
        {
            return Err(bad(format!(
                "channel at Data offset {}: {} bytes needed, file has {}",
                c.offset,
                need,
                bytes.len()
            )));
        }
    }

    let timing = Timing {
        ext: ramp_v.zip(fwd).map(|(r, v)| r / v),
        ret: ramp_v.zip(rev).map(|(r, v)| r / v),
        hold: force
            .number("Hold Time")
            .filter(|t| t.is_finite() && *t >= 0.0),
        ramp_m,
    };
    let plan = match &layout {
        Layout::PeakForce { n } => {
            let freq = scan
                .get("PFT Freq")
                .and_then(frequency)
                .ok_or_else(|| bad("PeakForce capture without a PFT Freq".into()))?;
            let sync = scan
                .number("Sync Distance QNM")
                .filter(|s| s.is_finite() && *s > 0.0)
                .or_else(|| scan.number("Sync Distance").map(|s| s * freq / 2000.0))
                .filter(|s| s.is_finite())
                .unwrap_or(0.0);
            let amp = scan.number("Peak Force Amplitude").unwrap_or(f64::NAN) * 1e-9;
            peakforce_plan(*n, freq, sync, amp)
        }
        l => ramp_plan(l, &timing),
    };

    // 16-bit counts in 32-bit words: plain or × 256 (see the module doc).
    let trigger = trigger(force);
    let defl_div = divisor(defl, bytes, width, per_curve, n_curves, &plan, trigger);
    let height_div = height.map_or(1.0, |c| {
        divisor(c, bytes, width, per_curve, n_curves, &plan, None)
    });
    let defl_scale = defl.per_lsb / defl_div * sensitivity;
    let height_scale = match height {
        Some(c) => {
            let soft = c
                .soft
                .as_deref()
                .and_then(|s| h.length_per_volt(s))
                .or(match c.signal {
                    Signal::ZSensor => h.length_per_volt("Sens. ZsensSens"),
                    _ => zsens,
                });
            let s = soft
                .map(|s| c.per_lsb / height_div * s)
                .filter(|s| s.is_finite());
            Some(s.ok_or_else(|| bad("height channel without a hard or soft scale".into()))?)
        }
        None => None,
    };
    if height.is_none()
        && plan
            .iter()
            .any(|s| s.samples.iter().any(|x| x.ramp.is_nan()))
    {
        return Err(bad(
            "no height channel, and no ramp size and Z sensitivity to synthesise one".into(),
        ));
    }
    let height_sign = match (height, height_scale) {
        (Some(c), Some(s)) => approach_sign(c, bytes, width, per_curve, &plan, s, height_div),
        _ => 1.0,
    };

    let meta = Metadata {
        spring_constant: Some(k),
        sensitivity: Some(sensitivity),
        speed_approach: fwd.zip(zsens).map(|(v, z)| v * z),
        speed_retract: rev.zip(zsens).map(|(v, z)| v * z),
        sampling_rate: plan
            .iter()
            .find(|s| s.kind == SegmentKind::Approach)
            .and_then(|s| {
                let t0 = s.samples.first()?.time;
                let t1 = s.samples.get(1)?.time;
                let r = 1.0 / (t1 - t0);
                r.is_finite().then_some(r)
            }),
        setpoint: trigger
            .map(|(v, _)| v * sensitivity * k)
            .filter(|v| v.is_finite()),
        instrument: h
            .find("Description")
            .or_else(|| h.find("Microscope"))
            .map(str::to_string),
        software: Some(format!("NanoScope {}", software_version(version))),
        date: h.find("Date").map(str::to_string),
        format: Some("nanoscope".into()),
        ..Metadata::default()
    };
    let grid = map.then(|| Grid::new(scan, nx, n_curves / nx));

    // One curve from its stored samples; `None` when every sample is the
    // fill value. Curves are independent: a map is decoded on all cores.
    let measured = height.map(|c| c.signal) == Some(Signal::ZSensor);
    let columns: Vec<PlanColumns> = plan.iter().map(PlanColumns::of).collect();
    let (defl_fill, height_fill) = (
        fill_word(defl, defl_div),
        height.map_or(i32::MIN, |c| fill_word(c, height_div)),
    );
    let decode = |c: usize| -> Option<Curve> {
        let defl_words = defl.words(bytes, width, per_curve, c)?;
        let height_words = match (height, height_scale) {
            (Some(hc), Some(scale)) => Some((hc, scale, hc.words(bytes, width, per_curve, c)?)),
            _ => None,
        };
        // Which stored samples are kept: not the fill value in either
        // channel. Checked once per block, in integer compares; a block
        // without any fill value (the usual case) needs no mask at all.
        let clean = |words: &[i32], f: i32| !words.iter().fold(false, |a, &w| a | is_fill(w, f));
        let hw = height_words.as_ref().map(|(_, _, w)| w.as_slice());
        let mask: Option<Vec<bool>> = (!(clean(&defl_words, defl_fill)
            && hw.is_none_or(|w| clean(w, height_fill))))
        .then(|| {
            let mut m: Vec<bool> = defl_words.iter().map(|&d| !is_fill(d, defl_fill)).collect();
            if let Some(w) = hw {
                for (k, &r) in m.iter_mut().zip(w) {
                    *k &= !is_fill(r, height_fill);
                }
                if let Some(rest) = m.get_mut(w.len()..) {
                    rest.fill(false);
                }
            }
            m
        });
        let kept = |s: &layout::Sample| mask.as_ref().is_none_or(|m| m.get(s.pos) == Some(&true));
        let mut segments = Vec::with_capacity(plan.len());
        for (sp, cols) in plan.iter().zip(&columns) {
            let n = sp.samples.len();
            let mut seg = Segment::new(sp.kind);
            seg.name = sp.name.map(str::to_string);
            seg.modulation = sp.modulation;
            let heights: Vec<f64>;
            // The kept samples as one range in time order, when they are
            // (fill values sit where a ramp stopped early: at its ends).
            let range = match &mask {
                None => Some((0, n)),
                Some(m) => cols.kept_range(&sp.samples, m),
            };
            if let Some(range) = range {
                // Each column in one pass of its own over a slice where the
                // segment is one stored run (ramps), by position otherwise
                // (PeakForce); no per-sample checks or pushes.
                let (a, b) = range;
                seg.deflection = cols.column(&sp.samples, &defl_words, defl_scale, range);
                seg.force = seg.deflection.iter().map(|d| d * k).collect();
                heights = match &height_words {
                    Some((_, scale, words)) => {
                        let mut h = cols.column(&sp.samples, words, *scale, range);
                        // × 1 is exact, so only a −1 needs the pass.
                        if height_sign != 1.0 {
                            h.iter_mut().for_each(|x| *x *= height_sign);
                        }
                        h
                    }
                    None => cols.ramp[a..b].to_vec(),
                };
                if let Some(t) = &cols.time {
                    seg.time = t[a..b].to_vec();
                }
            } else {
                seg.deflection.reserve_exact(n);
                seg.force.reserve_exact(n);
                seg.time.reserve_exact(n);
                let mut kept_heights = Vec::with_capacity(n);
                for s in sp.samples.iter().filter(|s| kept(s)) {
                    let (Some(&d), hv) = (
                        defl_words.get(s.pos),
                        match &height_words {
                            Some((_, scale, words)) => words
                                .get(s.pos)
                                .map(|&r| f64::from(r) * scale * height_sign),
                            None => Some(s.ramp),
                        },
                    ) else {
                        continue;
                    };
                    let Some(hv) = hv else {
                        continue;
                    };
                    let defl_m = f64::from(d) * defl_scale;
                    seg.deflection.push(defl_m);
                    seg.force.push(defl_m * k);
                    kept_heights.push(hv);
                    if s.time.is_finite() {
                        seg.time.push(s.time);
                    }
                }
                heights = kept_heights;
            }
            if measured {
                seg.height_measured = heights;
            } else {
                seg.height_piezo = heights;
            }
            if seg.time.len() != seg.deflection.len() {
                seg.time = Vec::new();
            }
            if !seg.is_empty() {
                segments.push(seg);
            }
        }
        if segments.is_empty() {
            return None;
        }
        let mut m = meta.clone();
        if let Some(g) = &grid {
            g.place(c, &mut m);
        }
        Some(Curve {
            source: name.to_string(),
            index: c,
            segments,
            meta: m,
        })
    };
    let each = |c: usize| decode(c).map(|curve| f(Ok(curve)));
    let out: Vec<T> = if n_curves >= PARALLEL_MIN_CURVES {
        use rayon::prelude::*;
        (0..n_curves).into_par_iter().filter_map(each).collect()
    } else {
        (0..n_curves).filter_map(each).collect()
    };
    if out.is_empty() {
        return Err(bad("every sample is the fill value −32768".into()));
    }
    Ok(out)
}

/// `2 KHz`, `1 kHz`, `500 Hz` in Hz.
fn frequency(v: &str) -> Option<f64> {
    let mut p = v.split_whitespace();
    let x: f64 = p.next()?.parse().ok()?;
    let f = match p.next().unwrap_or("Hz").to_ascii_lowercase().as_str() {
        "hz" => 1.0,
        "khz" => 1e3,
        "mhz" => 1e6,
        _ => return None,
    };
    let r = x * f;
    (r.is_finite() && r > 0.0).then_some(r)
}

/// The trigger threshold (V) and whether it is relative to the baseline.
fn trigger(force: &Section) -> Option<(f64, bool)> {
    let v = Scaled::parse(force.get("@4:Trig threshold Deflection")?).value?;
    let relative = force
        .get("Trigger mode")
        .is_none_or(|m| m.eq_ignore_ascii_case("relative"));
    (v.is_finite() && v > 0.0).then_some((v, relative))
}

/// `0x08150303` → `8.15 (0x08150303)`.
fn software_version(v: u32) -> String {
    format!("{:x}.{:02x} (0x{v:08x})", v >> 24, (v >> 16) & 0xff)
}
