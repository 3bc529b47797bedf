//! Synthetic JPK force maps (`.jpk-force-map`) for reader tests and
//! benchmarks: seeded KVM curves from [`crate::synth`], one per pixel of a
//! grid, written in the layout of a real JPK CellHesion map file.
//!
//! The archive (deflate, explicit directory entries, ZIP64 when it holds
//! more than 65,535 entries) holds, as the instrument writes it:
//!
//! - `header.properties`: `type=force-scan-map`, the grid
//!   (`force-scan-map.position-pattern.grid.{xcenter,ycenter,ulength,vlength,ilength,jlength}`,
//!   scanned back and forth), instrument and software;
//! - `shared-data/header.properties`: the two segment descriptions
//!   (`force-segment-header-info.{0,1}.*`: style `extend`/`retract`,
//!   planned duration, z start/end, set point) and the three channel
//!   descriptions (`lcd-info.{0,1,2}.*`: encoder and conversion chain);
//! - per curve `index/<N>/header.properties` (position in m, position
//!   index `N`), and per segment `index/<N>/segments/<s>/segment-header.properties`
//!   (points, duration, time stamp, `…lcd-info.*` references) and the
//!   channels as headerless big-endian `int32` samples:
//!   `channels/vDeflection.dat` (encoder → V → `distance` (× sensitivity,
//!   m) → `force` (× spring constant, N)), `channels/capacitiveSensorHeight.dat`
//!   (encoder → `absolute` m → `nominal` m, the measured height nanite and
//!   afmfit use) and `channels/height.dat` (the piezo height: encoder → V →
//!   `nominal` m → `calibrated` m).
//!
//! Curve `N` sits at position index `N`: grid row `N / ilength`, column
//! `N % ilength`, reversed on odd rows (back-and-forth scan), at the pixel
//! centre. Every pixel has its own KVM parameters (a softer, more viscous
//! "cell" in the middle of a stiffer gel, with seeded jitter) and its own
//! contact height (the cell is 3 µm high), all derived from the map seed
//! and the curve number, so any curve can be regenerated alone
//! ([`map_curve`]) to check what a reader returns.
//!
//! ```
//! use afmfit::synth_jpk::{map_curve, MapSpec};
//! let spec = MapSpec { grid: (3, 2), points: 200, ..MapSpec::default() };
//! let c = map_curve(&spec, 4).unwrap();
//! assert_eq!(c.grid_index, (1, 1)); // second row runs backwards
//! assert_eq!(c.segments[0].channels[0].raw.len(), 200);
//! ```

use std::io::{Cursor, Seek, Write};
use std::time::{Duration, UNIX_EPOCH};

use rayon::prelude::*;
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, ZipArchive, ZipWriter};

use crate::curve::{Segment, SegmentKind};
use crate::synth::{synthesize, SynthParams};

/// Why a map could not be made or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MapError {
    /// The specification cannot be realised (e.g. no curve fits in the
    /// requested number of points).
    #[error("synthetic JPK map: {0}")]
    Spec(String),
    /// Writing the output failed.
    #[error("synthetic JPK map: {0}")]
    Io(#[from] std::io::Error),
    /// The zip writer failed.
    #[error("synthetic JPK map: zip: {0}")]
    Zip(#[from] zip::result::ZipError),
}

/// What map to make. All quantities SI.
#[derive(Debug, Clone, PartialEq)]
pub struct MapSpec {
    /// Grid size (columns `ilength`, rows `jlength`), pixels.
    pub grid: (u32, u32),
    /// Samples per segment (approach and retract each), ≥ 50.
    pub points: usize,
    /// Seed of every pixel's parameters and noise.
    pub seed: u64,
    /// Cantilever spring constant, N/m (the same for the whole map, as on
    /// the instrument).
    pub spring_constant: f64,
    /// Deflection sensitivity, m/V.
    pub sensitivity: f64,
    /// Approach and retract velocity, m/s.
    pub velocity: f64,
    /// Duration of each segment, s (sampling rate = `points / segment_duration`).
    pub segment_duration: f64,
    /// Scanned area (`ulength`, `vlength`), m.
    pub size: (f64, f64),
    /// Centre of the scanned area (`xcenter`, `ycenter`), m.
    pub center: (f64, f64),
    /// Tip radius, m (not in the file: give it to the fit).
    pub tip_radius: f64,
}

impl Default for MapSpec {
    fn default() -> Self {
        MapSpec {
            grid: (256, 256),
            points: 1000,
            seed: 1,
            spring_constant: 0.05,
            sensitivity: 6.425794778156255e-8,
            velocity: 5e-6,
            segment_duration: 0.4,
            size: (100e-6, 100e-6),
            center: (3.0e-4, -4.8e-4),
            tip_radius: 2.5e-6,
        }
    }
}

impl MapSpec {
    /// Number of curves (pixels).
    pub fn curves(&self) -> u64 {
        u64::from(self.grid.0) * u64::from(self.grid.1)
    }

    /// Sampling rate, Hz.
    pub fn sampling_rate(&self) -> f64 {
        self.points as f64 / self.segment_duration
    }

    /// Grid (column, row) of position index `n` (back-and-forth scan).
    pub fn grid_index(&self, n: u64) -> (u32, u32) {
        let cols = u64::from(self.grid.0.max(1));
        let row = n / cols;
        let mut col = n % cols;
        if row % 2 == 1 {
            col = cols - 1 - col;
        }
        (
            u32::try_from(col).unwrap_or(u32::MAX),
            u32::try_from(row).unwrap_or(u32::MAX),
        )
    }

    /// Position (x, y) in m of pixel (column, row): the pixel centre.
    pub fn position(&self, (col, row): (u32, u32)) -> (f64, f64) {
        let axis = |c: f64, size: f64, n: u32, i: u32| {
            let step = size / f64::from(n.max(1));
            c - size / 2.0 + (f64::from(i) + 0.5) * step
        };
        (
            axis(self.center.0, self.size.0, self.grid.0, col),
            axis(self.center.1, self.size.1, self.grid.1, row),
        )
    }
}

/// One channel of one segment: raw samples and how a reader converts them.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// JPK channel name (`vDeflection`, `capacitiveSensorHeight`, `height`).
    pub name: &'static str,
    /// The samples as stored (big-endian `int32` in the file).
    pub raw: Vec<i32>,
    /// Affine steps `v = v·m + o` from raw value to the reader's target
    /// slot (encoder first): `force` in N for `vDeflection`, `nominal` in m
    /// for `capacitiveSensorHeight`, `calibrated` in m for `height`.
    pub steps: Vec<(f64, f64)>,
}

impl Channel {
    /// The values a reader returns: every raw sample through [`Channel::steps`],
    /// in that order (N or m).
    pub fn decoded(&self) -> Vec<f64> {
        self.raw
            .iter()
            .map(|&r| self.steps.iter().fold(f64::from(r), |v, &(m, o)| v * m + o))
            .collect()
    }
}

/// One segment as written.
#[derive(Debug, Clone, PartialEq)]
pub struct MapSegment {
    /// Approach (`extend`) or retract.
    pub kind: SegmentKind,
    /// Duration, s.
    pub duration: f64,
    /// `vDeflection`, `capacitiveSensorHeight`, `height`, in that order.
    pub channels: Vec<Channel>,
}

/// One curve (pixel) as written.
#[derive(Debug, Clone, PartialEq)]
pub struct MapCurve {
    /// Curve number `N` of `index/<N>/` (= position index).
    pub index: u64,
    /// Grid (column, row).
    pub grid_index: (u32, u32),
    /// Position (x, y), m.
    pub position: (f64, f64),
    /// The generating KVM parameters (contact point at measured height
    /// [`MapCurve::contact_height`]).
    pub params: SynthParams,
    /// Measured height (`capacitiveSensorHeight`, nominal) at contact, m.
    pub contact_height: f64,
    /// Approach, then retract.
    pub segments: [MapSegment; 2],
}

/// SplitMix64 step (uniform deviates in (0, 1)).
fn uniform(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
}

// Encoders and conversion constants, as in a real CellHesion map
// (fmt-jpk-fd_map2x2): vDeflection, capacitiveSensorHeight, height.
const DEFL_ENC: (f64, f64) = (5.547880093333494e-9, -5.308620175410492e-4);
const CAP_ENC: (f64, f64) = (-7.654320990000001e-14, -3.668313127050087e-5);
const CAP_NOMINAL: (f64, f64) = (1.0, 1.0e-4);
const PIEZO_ENC: (f64, f64) = (2.3283064370807974e-8, 50.00000001164153);
const PIEZO_NOMINAL: (f64, f64) = (-1.0e-6, 1.0e-4);
const PIEZO_CALIBRATED: (f64, f64) = (0.766434537, 0.0);
/// Measured height (nominal) of the gel surface, m.
const SURFACE_HEIGHT: f64 = 70e-6;
/// Height of the cell in the middle of the map, m.
const CELL_HEIGHT: f64 = 3e-6;
/// Piezo height (calibrated) minus measured height, m.
const PIEZO_OFFSET: f64 = -20e-6;
/// Extra approach samples synthesised beyond `points` (dropped).
const MARGIN_POINTS: usize = 4;

/// Raw samples for `values` through `steps` (inverted, rounded, clamped).
fn encode(name: &'static str, values: &[f64], steps: Vec<(f64, f64)>) -> Channel {
    let raw = values
        .iter()
        .map(|&v| {
            let x = steps.iter().rev().fold(v, |x, &(m, o)| (x - o) / m);
            x.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
        })
        .collect();
    Channel { name, raw, steps }
}

/// The KVM parameters of pixel `n` and its contact height (m).
fn pixel_params(spec: &MapSpec, n: u64) -> (SynthParams, f64) {
    let (col, row) = spec.grid_index(n);
    let mut state = spec.seed.wrapping_mul(0xD1B5_4A32_D192_ED03) ^ n.wrapping_mul(0x9E37_79B9);
    let mut jitter = |spread: f64| 1.0 + spread * (2.0 * uniform(&mut state) - 1.0);
    // Distance from the map centre, 1 at the middle of an edge.
    let rel = |i: u32, len: u32| 2.0 * (f64::from(i) + 0.5) / f64::from(len.max(1)) - 1.0;
    let r = rel(col, spec.grid.0).hypot(rel(row, spec.grid.1));
    let cell = (-(r / 0.6).powi(4)).exp();
    let lerp = |gel: f64, inside: f64| gel + (inside - gel) * cell;
    let e0 = lerp(4000.0, 1500.0) * jitter(0.15);
    let e1 = lerp(500.0, 1200.0) * jitter(0.2);
    let eta = lerp(0.2, 0.8) * jitter(0.2);
    let max_force = 2.5e-9 * jitter(0.1);
    let noise = 8e-12 * jitter(0.3);
    let offset = 150e-12 * (jitter(1.0) - 1.0);
    // λ/t_ind log-uniform in [0.5, 3].
    let ratio = (0.5f64.ln() + 6f64.ln() * jitter(1.0) / 2.0).exp();
    let contact_height = SURFACE_HEIGHT + CELL_HEIGHT * cell + 20e-9 * (jitter(1.0) - 1.0);
    // t_ind from the Hertz indentation at F_max for the unrelaxed modulus.
    let radius = spec.tip_radius;
    let d = (max_force * 0.75 * 3.0 / (4.0 * (e0 + e1) * radius.sqrt())).powf(2.0 / 3.0);
    let params = SynthParams {
        e0,
        e1,
        eta,
        lambda: ratio * d / spec.velocity,
        velocity: spec.velocity,
        radius,
        sampling_rate: spec.sampling_rate(),
        max_force,
        baseline_length: spec.velocity * spec.segment_duration,
        noise,
        offset,
        tilt: 0.0,
        spring_constant: spec.spring_constant,
        turnaround: 2e-3,
    };
    (params, contact_height)
}

/// Curve `n` of the map: parameters, position and the raw channels.
///
/// The approach is synthesised with a baseline just long enough for the
/// contact part to end at sample `points` (the first samples of the
/// baseline are dropped); the retract keeps its first `points` samples.
///
/// # Errors
///
/// [`MapError::Spec`] when the curve does not fit in `points` samples (the
/// indentation at the force trigger is longer than the approach travel).
pub fn map_curve(spec: &MapSpec, n: u64) -> Result<MapCurve, MapError> {
    let points = spec.points;
    if points < 50 {
        return Err(MapError::Spec(format!("{points} points: at least 50")));
    }
    let (mut params, contact_height) = pixel_params(spec, n);
    let dt = 1.0 / params.sampling_rate;
    let seed = spec.seed ^ n.wrapping_mul(0xA076_1D64_78BD_642F);
    // Pass 1: the indentation at the trigger.
    let probe = synthesize(&params, seed);
    let d_max = probe
        .segment(SegmentKind::Approach)
        .and_then(|s| s.tip_position.last().copied())
        .map_or(0.0, |z| -z);
    let baseline = (points + MARGIN_POINTS) as f64 * spec.velocity * dt - d_max;
    if baseline.is_nan() || baseline <= 0.25 * spec.velocity * spec.segment_duration {
        return Err(MapError::Spec(format!(
            "curve {n}: indentation {d_max:e} m leaves too little baseline in {points} points"
        )));
    }
    params.baseline_length = baseline;
    let curve = synthesize(&params, seed);
    let take = |kind: SegmentKind, from_end: bool| -> Result<Segment, MapError> {
        let s = curve
            .segment(kind)
            .ok_or_else(|| MapError::Spec(format!("curve {n}: no {kind} segment")))?;
        let len = s.len();
        if len < points {
            return Err(MapError::Spec(format!(
                "curve {n}: {kind} has {len} samples, fewer than {points}"
            )));
        }
        let range = if from_end {
            len - points..len
        } else {
            0..points
        };
        let cut = |v: &Vec<f64>| v.get(range.clone()).unwrap_or_default().to_vec();
        let mut out = Segment::new(kind);
        out.force = cut(&s.force);
        out.height_measured = cut(&s.height_measured);
        Ok(out)
    };
    let approach = take(SegmentKind::Approach, true)?;
    let retract = take(SegmentKind::Retract, false)?;
    let (k, sens) = (spec.spring_constant, spec.sensitivity);
    let channels = |s: &Segment| {
        let measured: Vec<f64> = s
            .height_measured
            .iter()
            .map(|h| contact_height + h)
            .collect();
        let piezo: Vec<f64> = measured.iter().map(|h| h + PIEZO_OFFSET).collect();
        vec![
            encode(
                "vDeflection",
                &s.force,
                vec![DEFL_ENC, (sens, 0.0), (k, 0.0)],
            ),
            encode(
                "capacitiveSensorHeight",
                &measured,
                vec![CAP_ENC, CAP_NOMINAL],
            ),
            encode(
                "height",
                &piezo,
                vec![PIEZO_ENC, PIEZO_NOMINAL, PIEZO_CALIBRATED],
            ),
        ]
    };
    let grid_index = spec.grid_index(n);
    Ok(MapCurve {
        index: n,
        grid_index,
        position: spec.position(grid_index),
        params,
        contact_height,
        segments: [
            MapSegment {
                kind: SegmentKind::Approach,
                duration: spec.segment_duration,
                channels: channels(&approach),
            },
            MapSegment {
                kind: SegmentKind::Retract,
                duration: spec.segment_duration,
                channels: channels(&retract),
            },
        ],
    })
}

/// What [`write_map`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct MapSummary {
    /// Curves written.
    pub curves: u64,
    /// Zip entries written (files and directories).
    pub entries: u64,
    /// Uncompressed bytes of all channel files.
    pub channel_bytes: u64,
}

/// Writes the whole map to `out` as a `.jpk-force-map` archive. Curves are
/// synthesised and compressed in parallel (rayon), a grid row at a time,
/// and written in curve order.
///
/// # Errors
///
/// [`MapError::Spec`] for an empty grid or a curve that does not fit (see
/// [`map_curve`]); [`MapError::Io`] and [`MapError::Zip`] when writing fails.
pub fn write_map<W: Write + Seek>(spec: &MapSpec, out: W) -> Result<MapSummary, MapError> {
    let n_curves = spec.curves();
    if n_curves == 0 {
        return Err(MapError::Spec("empty grid".into()));
    }
    let mut zip = ZipWriter::new(out);
    let file = file_options();
    let dir = dir_options();
    zip.start_file("header.properties", file)?;
    zip.write_all(top_header(spec).as_bytes())?;
    zip.add_directory("index/", dir)?;
    let mut summary = MapSummary {
        curves: n_curves,
        entries: 2,
        channel_bytes: 0,
    };
    // A batch of rows per parallel step bounds the memory held.
    let per_chunk = u64::from(spec.grid.0.max(1));
    let chunks: Vec<u64> = (0..n_curves.div_ceil(per_chunk)).collect();
    for batch in chunks.chunks(8) {
        let parts: Vec<Result<Chunk, MapError>> = batch
            .par_iter()
            .map(|&c| {
                let first = c * per_chunk;
                let last = (first + per_chunk).min(n_curves);
                chunk_zip(spec, first..last)
            })
            .collect();
        for part in parts {
            let (bytes, entries, channel_bytes) = part?;
            zip.merge_archive(ZipArchive::new(Cursor::new(bytes))?)?;
            summary.entries += entries;
            summary.channel_bytes += channel_bytes;
        }
    }
    zip.add_directory("shared-data/", dir)?;
    zip.start_file("shared-data/header.properties", file)?;
    zip.write_all(shared_header(spec).as_bytes())?;
    summary.entries += 2;
    zip.finish()?;
    Ok(summary)
}

fn stamp() -> zip::DateTime {
    zip::DateTime::from_date_and_time(2024, 5, 1, 12, 0, 0).unwrap_or_default()
}

fn file_options() -> SimpleFileOptions {
    SimpleFileOptions::default()
        .compression_method(CompressionMethod::Deflated)
        .last_modified_time(stamp())
}

fn dir_options() -> SimpleFileOptions {
    SimpleFileOptions::default()
        .compression_method(CompressionMethod::Stored)
        .last_modified_time(stamp())
}

/// An in-memory zip of some curves: (bytes, entries, channel bytes).
type Chunk = (Vec<u8>, u64, u64);

/// An in-memory zip with curves `range`.
fn chunk_zip(spec: &MapSpec, range: std::ops::Range<u64>) -> Result<Chunk, MapError> {
    let mut zip = ZipWriter::new(Cursor::new(Vec::new()));
    let (file, dir) = (file_options(), dir_options());
    let (mut entries, mut channel_bytes) = (0u64, 0u64);
    let mut buf: Vec<u8> = Vec::new();
    for n in range {
        let c = map_curve(spec, n)?;
        let base = format!("index/{n}/");
        zip.add_directory(base.as_str(), dir)?;
        zip.start_file(format!("{base}header.properties"), file)?;
        zip.write_all(index_header(&c).as_bytes())?;
        zip.add_directory(format!("{base}segments/"), dir)?;
        entries += 3;
        for (s, seg) in c.segments.iter().enumerate() {
            let sbase = format!("{base}segments/{s}/");
            zip.add_directory(sbase.as_str(), dir)?;
            zip.add_directory(format!("{sbase}channels/"), dir)?;
            for ch in &seg.channels {
                zip.start_file(format!("{sbase}channels/{}.dat", ch.name), file)?;
                buf.clear();
                for r in &ch.raw {
                    buf.extend_from_slice(&r.to_be_bytes());
                }
                zip.write_all(&buf)?;
                channel_bytes += buf.len() as u64;
            }
            zip.start_file(format!("{sbase}segment-header.properties"), file)?;
            zip.write_all(segment_header(spec, &c, s).as_bytes())?;
            entries += 3 + seg.channels.len() as u64;
        }
    }
    let bytes = zip.finish()?.into_inner();
    Ok((bytes, entries, channel_bytes))
}

// ---------------------------------------------------------------------------
// Property files
// ---------------------------------------------------------------------------

/// A Java `.properties` file being written.
struct Props(String);

impl Props {
    fn new() -> Props {
        Props(String::from("#Wed May 01 12:00:00 UTC 2024\n"))
    }

    /// `key=value`, with `\`, `:` and `=` escaped in the value.
    fn put(&mut self, key: &str, value: impl std::fmt::Display) {
        self.0.push_str(key);
        self.0.push('=');
        for ch in value.to_string().chars() {
            if matches!(ch, '\\' | ':' | '=') {
                self.0.push('\\');
            }
            self.0.push(ch);
        }
        self.0.push('\n');
    }

    /// A float the way Java writes it back exactly (`1.0E-4`).
    fn num(&mut self, key: &str, v: f64) {
        self.put(key, format!("{v:E}"));
    }
}

const INSTRUMENT: &str = "afmfit-synthetic-CellHesion";
const APPROACH_ID: &str = "2024.05.01-12.00.00-synthetic";

fn software() -> String {
    format!("afmfit {}", env!("CARGO_PKG_VERSION"))
}

/// `YYYY-MM-DD HH:MM:SS.mmm +0000` of `secs` after 2024-05-01 12:00 UTC.
fn time_stamp(secs: f64) -> String {
    /// 2024-05-01T12:00:00Z, s since the Unix epoch.
    const START: u64 = 1_714_564_800;
    let millis = (secs.max(0.0) * 1000.0).round() as u64;
    let t = UNIX_EPOCH + Duration::from_secs(START) + Duration::from_millis(millis);
    // `2024-05-01T12:00:00.000Z`
    let iso = humantime::format_rfc3339_millis(t).to_string();
    format!("{} {} +0000", &iso[..10], &iso[11..23])
}

fn top_header(spec: &MapSpec) -> String {
    let mut p = Props::new();
    let t = "force-scan-map";
    p.put("jpk-data-file", "spm-force-scan-map-file");
    p.put("file-format-version", "2.0");
    p.put("type", t);
    p.put(&format!("{t}.indexes.type"), "range");
    p.put(&format!("{t}.indexes.min"), 0);
    p.put(&format!("{t}.indexes.max"), spec.curves().saturating_sub(1));
    p.put(&format!("{t}.start-time"), time_stamp(0.0));
    p.put(&format!("{t}.description.comment"), "synthetic KVM map");
    p.put(&format!("{t}.description.instrument"), INSTRUMENT);
    p.put(&format!("{t}.description.source-software"), software());
    p.put(
        &format!("{t}.settings.force-settings.type"),
        "relative-force-settings",
    );
    p.num(
        &format!("{t}.settings.force-settings.extend-scan-time"),
        spec.segment_duration,
    );
    p.num(
        &format!("{t}.settings.force-settings.retract-scan-time"),
        spec.segment_duration,
    );
    p.put(
        &format!("{t}.position-pattern.type"),
        "grid-position-pattern",
    );
    p.put(&format!("{t}.position-pattern.back-and-forth"), "true");
    p.num(&format!("{t}.position-pattern.grid.xcenter"), spec.center.0);
    p.num(&format!("{t}.position-pattern.grid.ycenter"), spec.center.1);
    p.num(&format!("{t}.position-pattern.grid.ulength"), spec.size.0);
    p.num(&format!("{t}.position-pattern.grid.vlength"), spec.size.1);
    p.num(&format!("{t}.position-pattern.grid.theta"), 0.0);
    p.put(&format!("{t}.position-pattern.grid.reflect"), "false");
    p.put(
        &format!("{t}.position-pattern.grid.unit.type"),
        "metric-unit",
    );
    p.put(&format!("{t}.position-pattern.grid.unit.unit"), "m");
    p.put(&format!("{t}.position-pattern.grid.ilength"), spec.grid.0);
    p.put(&format!("{t}.position-pattern.grid.jlength"), spec.grid.1);
    p.put(&format!("{t}.feedback-mode.name"), "contact");
    p.0
}

fn index_header(c: &MapCurve) -> String {
    let mut p = Props::new();
    let t = "force-scan-series";
    p.put("type", t);
    p.put(&format!("{t}.force-segments.count"), 2);
    p.put(
        &format!("{t}.header.type"),
        "xy-position-force-scan-series-header",
    );
    p.num(&format!("{t}.header.position.x"), c.position.0);
    p.num(&format!("{t}.header.position.y"), c.position.1);
    p.put(&format!("{t}.header.position-index"), c.index);
    p.put(&format!("{t}.description.instrument"), INSTRUMENT);
    p.put(&format!("{t}.description.source-software"), software());
    p.0
}

/// The three channels: (lcd-info number, name).
const CHANNELS: [(usize, &str); 3] = [
    (0, "height"),
    (1, "vDeflection"),
    (2, "capacitiveSensorHeight"),
];

fn segment_header(spec: &MapSpec, c: &MapCurve, s: usize) -> String {
    let mut p = Props::new();
    let h = "force-segment-header";
    let n = spec.points;
    let start =
        c.index as f64 * (2.0 * spec.segment_duration + 0.25) + s as f64 * spec.segment_duration;
    p.put(&format!("{h}.force-segment-header-info.*"), s);
    p.put(&format!("{h}.type"), "spm-force-segment-header");
    p.put(&format!("{h}.num-points"), n);
    p.num(&format!("{h}.duration"), spec.segment_duration);
    p.put(&format!("{h}.time-stamp"), time_stamp(start));
    p.put(
        &format!("{h}.environment.xy-scanner-position-map.xy-scanners.position-index"),
        c.index,
    );
    p.put("channels.list", CHANNELS.map(|(_, name)| name).join(" "));
    for (lcd, name) in CHANNELS {
        let ch = format!("channel.{name}");
        p.put(&format!("{ch}.lcd-info.*"), lcd);
        p.put(
            &format!("{ch}.data.file.name"),
            format!("channels/{name}.dat"),
        );
        p.put(&format!("{ch}.data.file.format"), "raw");
        p.put(&format!("{ch}.data.num-points"), n);
    }
    p.0
}

/// `lcd-info.<i>.conversion-set.conversion.<slot>.*` of one slot.
fn slot(
    p: &mut Props,
    pre: &str,
    slot: &str,
    name: &str,
    base: &str,
    (m, o): (f64, f64),
    unit: &str,
) {
    let k = format!("{pre}.conversion-set.conversion.{slot}");
    p.put(&format!("{k}.name"), name);
    p.put(&format!("{k}.defined"), "true");
    p.put(&format!("{k}.type"), "simple");
    p.put(&format!("{k}.comment"), name);
    p.put(&format!("{k}.base-calibration-slot"), base);
    p.put(&format!("{k}.calibration-slot"), slot);
    p.put(&format!("{k}.scaling.type"), "linear");
    p.put(&format!("{k}.scaling.style"), "offsetmultiplier");
    p.num(&format!("{k}.scaling.offset"), o);
    p.num(&format!("{k}.scaling.multiplier"), m);
    p.put(&format!("{k}.scaling.unit.type"), "metric-unit");
    p.put(&format!("{k}.scaling.unit.unit"), unit);
}

fn encoder(p: &mut Props, pre: &str, (m, o): (f64, f64), unit: &str) {
    p.put(&format!("{pre}.encoder.type"), "signedinteger");
    p.put(&format!("{pre}.encoder.scaling.type"), "linear");
    p.put(&format!("{pre}.encoder.scaling.style"), "offsetmultiplier");
    p.num(&format!("{pre}.encoder.scaling.offset"), o);
    p.num(&format!("{pre}.encoder.scaling.multiplier"), m);
    p.put(&format!("{pre}.encoder.scaling.unit.type"), "metric-unit");
    p.put(&format!("{pre}.encoder.scaling.unit.unit"), unit);
}

/// `lcd-info.<i>.*` up to the base slot; `slots` = (list, default, base).
fn lcd_head(
    p: &mut Props,
    pre: &str,
    name: &str,
    unit: &str,
    (list, default, base): (&str, &str, &str),
) {
    let base_name = if base == "volts" {
        "Volts"
    } else {
        "Absolute height"
    };
    p.put(&format!("{pre}.type"), "integer-data");
    p.put(&format!("{pre}.channel.type"), "channel");
    p.put(&format!("{pre}.channel.name"), name);
    p.put(&format!("{pre}.unit.type"), "metric-unit");
    p.put(&format!("{pre}.unit.unit"), unit);
    p.put(&format!("{pre}.conversion-set.conversions.list"), list);
    p.put(
        &format!("{pre}.conversion-set.conversions.default"),
        default,
    );
    p.put(&format!("{pre}.conversion-set.conversions.base"), base);
    p.put(
        &format!("{pre}.conversion-set.conversion.{base}.name"),
        base_name,
    );
    p.put(
        &format!("{pre}.conversion-set.conversion.{base}.defined"),
        "false",
    );
}

fn shared_header(spec: &MapSpec) -> String {
    let mut p = Props::new();
    p.put("force-segment-header-infos.count", 2);
    p.put("lcd-infos.count", CHANNELS.len());
    let travel = spec.velocity * spec.segment_duration;
    // Set point of the approach (V): the typical trigger force / (k · sensitivity).
    let setpoint = 2.5e-9 / (spec.spring_constant * spec.sensitivity);
    for (s, style, kind) in [
        (0, "extend", "z-extend-force"),
        (1, "retract", "z-retract-height"),
    ] {
        let f = format!("force-segment-header-info.{s}");
        p.put(&format!("{f}.type"), "spm-force-segment-header");
        p.put(&format!("{f}.approach-id"), APPROACH_ID);
        p.put(&format!("{f}.name.type"), "standard");
        p.put(&format!("{f}.name.name"), format!("{style}-cellhesion200"));
        p.put(&format!("{f}.settings.type"), "combined");
        p.put(&format!("{f}.settings.style"), style);
        p.put(&format!("{f}.settings.feedback-mode.name"), "contact");
        let ss = format!("{f}.settings.segment-settings");
        p.put(&format!("{ss}.type"), kind);
        p.put(&format!("{ss}.style"), style);
        p.num(&format!("{ss}.duration"), spec.segment_duration);
        p.put(&format!("{ss}.num-points"), spec.points);
        p.num(&format!("{ss}.z-start"), travel);
        p.num(&format!("{ss}.z-end"), 0.0);
        if s == 0 {
            p.num(&format!("{ss}.setpoint"), setpoint);
        } else {
            p.put(&format!("{ss}.setpoint"), "NaN");
        }
    }
    // lcd-info.0: height (piezo), V -> nominal -> calibrated.
    let pre = "lcd-info.0";
    lcd_head(
        &mut p,
        pre,
        "height",
        "V",
        ("nominal calibrated", "calibrated", "volts"),
    );
    slot(
        &mut p,
        pre,
        "nominal",
        "Nominal height",
        "volts",
        PIEZO_NOMINAL,
        "m",
    );
    slot(
        &mut p,
        pre,
        "calibrated",
        "Calibrated height",
        "nominal",
        PIEZO_CALIBRATED,
        "m",
    );
    encoder(&mut p, pre, PIEZO_ENC, "V");
    // lcd-info.1: vDeflection, V -> distance -> force.
    let pre = "lcd-info.1";
    lcd_head(
        &mut p,
        pre,
        "vDeflection",
        "V",
        ("distance force", "force", "volts"),
    );
    slot(
        &mut p,
        pre,
        "distance",
        "Distance",
        "volts",
        (spec.sensitivity, 0.0),
        "m",
    );
    slot(
        &mut p,
        pre,
        "force",
        "Force",
        "distance",
        (spec.spring_constant, 0.0),
        "N",
    );
    encoder(&mut p, pre, DEFL_ENC, "V");
    // lcd-info.2: capacitiveSensorHeight (measured), absolute -> nominal.
    let pre = "lcd-info.2";
    lcd_head(
        &mut p,
        pre,
        "capacitiveSensorHeight",
        "m",
        ("nominal", "nominal", "absolute"),
    );
    slot(
        &mut p,
        pre,
        "nominal",
        "Nominal height",
        "absolute",
        CAP_NOMINAL,
        "m",
    );
    encoder(&mut p, pre, CAP_ENC, "m");
    p.0
}

/// Eapp (Pa) of a written curve's generating parameters, with t_ind from
/// the indentation at its force trigger (to check fits against truth).
pub fn true_apparent_modulus(c: &MapCurve) -> f64 {
    crate::synth::true_apparent_modulus(&c.params, &synthesize(&c.params, 0))
}
