//! The state model of what the page shows: every curve seen (its fits per
//! model, the fitted curve of the recent ones), the maps they belong to,
//! the fitters and their last status, the last events, and a change log
//! that lets each browser connection ask "what changed since version v".
//!
//! One [`Model`] per view process, behind a std mutex (short sections, no
//! await inside): the feed writes into it, the connections read from it.
//! Memory is bounded: at most [`Limits::max_curves`] curves (oldest
//! forgotten first), fitted curves kept for the last
//! [`Limits::fitted_curves`] only, [`Limits::events`] events.

use crate::wire::{EventMsg, FitMsg, FittedCurveMsg, Stage, StatusMsg};
use serde::Serialize;
use serde_json::{json, Value};
use std::collections::{BTreeMap, HashMap, VecDeque};

/// Bounds on what the model holds.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Curves held (a 512 × 512 map by default); older ones are forgotten.
    pub max_curves: usize,
    /// Curves whose decimated measured and model curves are held.
    pub fitted_curves: usize,
    /// Events held.
    pub events: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_curves: 262_144,
            fitted_curves: 4096,
            events: 200,
        }
    }
}

/// Where the view's data come from.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Mode {
    /// A running fitter, over zenoh.
    Live {
        /// Zenoh endpoints connected to (empty: a zenoh config file's).
        endpoints: Vec<String>,
    },
    /// A recorded MCAP log (time slider).
    Recording {
        /// The log file.
        path: String,
    },
    /// Instrument files fitted by this process.
    Files {
        /// Files and directories given.
        paths: Vec<String>,
    },
}

/// A map: the gridded curves of one instrument from one source (a
/// force-map file), or all curves of an instrument that carry no grid
/// index (`source` empty; the page lays them out in arrival order).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize)]
pub struct MapKey {
    /// Instrument id.
    pub instrument: String,
    /// `source` of the curves (a file path when replayed), or empty.
    pub source: String,
}

/// One curve as the view holds it.
#[derive(Debug, Clone)]
pub struct CurveRecord {
    /// View-wide curve number (arrival order, from 0).
    pub no: u64,
    /// Index into the model's maps.
    pub map: usize,
    /// Curve id.
    pub curve_id: String,
    /// Curve index from the segments.
    pub curve_index: u64,
    /// Map grid index `[column, row]`, if the curve has one.
    pub grid: Option<[u32; 2]>,
    /// Stage position `[x, y]`, m, if the curve has one.
    pub position: Option<[f64; 2]>,
    /// Fitter wall clock when the latest fit's input arrived, ns since the
    /// Unix epoch (the recording's log time for logs).
    pub time_ns: u64,
    /// The latest fit per model (a final one is never replaced by an
    /// approach-stage one).
    pub fits: Vec<FitMsg>,
    /// The latest fitted curve per model (empty once forgotten).
    pub fitted: Vec<HeldFitted>,
    /// [`Model::row`] of this record as JSON text, built once per change
    /// and shared by every browser (cleared whenever the record changes).
    row_json: SharedJson<()>,
}

/// JSON text built once for a key (a version, or nothing) and shared by
/// every browser it is sent to until the key changes or it is cleared:
/// at 2,000 curves/s and 20 browsers, building it per connection and
/// frame was most of the serving's CPU.
#[derive(Debug, Clone, Default)]
struct SharedJson<K>(std::cell::RefCell<Option<(K, std::sync::Arc<str>)>>);

impl<K: PartialEq + Copy> SharedJson<K> {
    /// The text held for `key`, if it is the one held.
    fn held(&self, key: K) -> Option<std::sync::Arc<str>> {
        match self.0.borrow().as_ref() {
            Some((k, text)) if *k == key => Some(std::sync::Arc::clone(text)),
            _ => None,
        }
    }

    /// Holds `text` for `key`, in place of what was held.
    fn hold(&self, key: K, text: String) -> std::sync::Arc<str> {
        let text: std::sync::Arc<str> = text.into();
        *self.0.borrow_mut() = Some((key, std::sync::Arc::clone(&text)));
        text
    }

    /// The text for `key`, built by `build` unless it is held.
    fn get_or_build(
        &self,
        key: K,
        build: impl FnOnce() -> Option<Value>,
    ) -> Option<std::sync::Arc<str>> {
        match self.held(key) {
            Some(text) => Some(text),
            None => Some(self.hold(key, build()?.to_string())),
        }
    }

    /// The text for `key`, written by `build` unless it is held.
    fn get_or_insert(&self, key: K, build: impl FnOnce() -> String) -> std::sync::Arc<str> {
        self.held(key).unwrap_or_else(|| self.hold(key, build()))
    }

    /// Forgets the text (its source changed).
    fn clear(&mut self) {
        self.0.get_mut().take();
    }
}

/// [`Model::row`] as it is written: straight from the record, with no
/// JSON tree built in between (a row is written once per change of a
/// curve, 1,000 times a second at 500 curves/s with two models). Members
/// that are null are left out, and the numbers are written to the
/// precision the page shows and maps them at ([`Shown`]): every browser
/// gets every row, so a row's bytes are what each browser receives and
/// parses per curve (506 → 363 bytes with KVM and Hertz fits,
/// BENCHMARKS §15). A curve's numbers in full are in its detail
/// (`/api/curve`, [`Model::detail`]).
#[derive(Serialize)]
struct Row<'a> {
    n: u64,
    map: usize,
    index: u64,
    id: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    grid: Option<[u32; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pos_m: Option<[Shown; 2]>,
    t_ms: u64,
    fits: RowFits<'a>,
}

/// A row's fits as an object keyed by model (one fit per model).
struct RowFits<'a>(&'a [FitMsg]);

#[allow(non_snake_case)] // the wire's field names, units in them
#[derive(Serialize)]
struct RowFit<'a> {
    stage: Stage,
    status: &'a str,
    flagged: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    E_Pa: Option<Shown>,
    #[serde(skip_serializing_if = "Option::is_none")]
    Eapp_Pa: Option<Shown>,
    #[serde(skip_serializing_if = "Option::is_none")]
    Eu_Pa: Option<Shown>,
    #[serde(skip_serializing_if = "Option::is_none")]
    eta_Pa_s: Option<Shown>,
    #[serde(skip_serializing_if = "Option::is_none")]
    contact_point_m: Option<Shown>,
    #[serde(skip_serializing_if = "Option::is_none")]
    r2: Option<Shown>,
}

/// A number as a row carries it: to single precision (7 significant
/// digits, 9–13 characters instead of up to 24; the page shows 4 and maps
/// 256 colours), unless single precision would change its magnitude
/// (beyond its range, or subnormal in it), which is then written in full;
/// non-finite numbers are written as null, as everywhere in JSON.
#[derive(Clone, Copy)]
struct Shown(f64);

impl Serialize for Shown {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let v = self.0;
        #[allow(clippy::cast_possible_truncation)] // the point: checked below
        let single = v as f32;
        if v == 0.0 || single.is_normal() {
            s.serialize_f32(single)
        } else {
            s.serialize_f64(v)
        }
    }
}

impl Serialize for RowFits<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for f in self.0 {
            let r = &f.result;
            let fit = RowFit {
                stage: f.stage,
                status: &r.status,
                flagged: !r.flags.is_empty(),
                E_Pa: r.E_Pa.map(Shown),
                Eapp_Pa: r.Eapp_Pa.map(Shown),
                Eu_Pa: r.Eu_Pa.map(Shown),
                eta_Pa_s: r.eta_Pa_s.map(Shown),
                contact_point_m: r.contact_point_m.map(Shown),
                r2: r.r2.map(Shown),
            };
            map.serialize_entry(&r.model, &fit)?;
        }
        map.end()
    }
}

impl<'a> Row<'a> {
    fn of(rec: &'a CurveRecord) -> Row<'a> {
        Row {
            n: rec.no,
            map: rec.map,
            index: rec.curve_index,
            id: &rec.curve_id,
            grid: rec.grid,
            pos_m: rec.position.map(|[x, y]| [Shown(x), Shown(y)]),
            t_ms: rec.time_ns / 1_000_000,
            fits: RowFits(&rec.fits),
        }
    }

    fn to_json(&self) -> String {
        // Writing numbers, strings and options into a String cannot fail
        // (non-finite numbers are written as null).
        serde_json::to_string(self).unwrap_or_else(|_| "null".into())
    }
}

/// A fitted curve held for a browser: the model and stage that decide
/// whether it replaces the one held, and the curve itself, which from the
/// wire stays the message's JSON until a browser asks for it
/// ([`Model::detail`]): the feed gets about a thousand a second at 500
/// curves/s, each with 300 numbers, and browsers look at a few of them.
///
/// ```
/// use afmfit::view::model::HeldFitted;
/// let json = br#"{"schema_version":1,"instrument":"afm1","curve_id":"c7","curve_index":7,
///   "model":"kvm","stage":"final","indentation_m":[0.0,1e-7],"force_N":[0.0,2e-9],"model_force_N":[0.0,1.9e-9]}"#;
/// let (about, held) = HeldFitted::from_json(json.to_vec()).unwrap();
/// assert_eq!((about.curve_id.as_str(), held.model.as_str()), ("c7", "kvm"));
/// assert_eq!(held.decode().unwrap().force_N, vec![0.0, 2e-9]);
/// ```
#[derive(Debug, Clone)]
pub struct HeldFitted {
    /// Model key.
    pub model: String,
    /// Stage of the fit drawn.
    pub stage: Stage,
    curve: FittedCurve,
}

#[derive(Debug, Clone)]
enum FittedCurve {
    /// A message's JSON, as received (an [`FittedCurveMsg`]).
    Json(std::sync::Arc<[u8]>),
    /// Made in this process (files fitted here).
    Decoded(Box<FittedCurveMsg>),
}

/// Whom a fitted-curve message is about: its identity fields, read without
/// decoding its points.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct FittedAbout {
    /// Instrument id.
    pub instrument: String,
    /// Curve id.
    pub curve_id: String,
    /// Curve index.
    pub curve_index: u64,
    /// Model key.
    pub model: String,
    /// Stage of the fit drawn.
    pub stage: Stage,
}

impl HeldFitted {
    /// A fitted-curve message's JSON: whom it is about, and the curve to
    /// hold. Only the identity fields are read (the points are checked
    /// to be JSON, not decoded); a message without them is an error.
    pub fn from_json(json: Vec<u8>) -> Result<(FittedAbout, HeldFitted), serde_json::Error> {
        let about: FittedAbout = serde_json::from_slice(&json)?;
        let held = HeldFitted {
            model: about.model.clone(),
            stage: about.stage,
            curve: FittedCurve::Json(json.into()),
        };
        Ok((about, held))
    }

    /// The curve in full; `None` when the message's points do not decode
    /// (a curve whose numbers are not numbers is left out of the page).
    pub fn decode(&self) -> Option<FittedCurveMsg> {
        match &self.curve {
            FittedCurve::Json(json) => match serde_json::from_slice(json) {
                Ok(c) => Some(c),
                Err(e) => {
                    tracing::debug!("a fitted curve held does not decode: {e}");
                    None
                }
            },
            FittedCurve::Decoded(c) => Some((**c).clone()),
        }
    }
}

/// A fitter seen on zenoh.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FitterInfo {
    /// Its liveliness token is visible.
    pub alive: bool,
    /// Its last status reply.
    pub status: Option<StatusMsg>,
    /// When that reply came, ns since the Unix epoch.
    pub status_ns: u64,
    /// Size of its MCAP log file, bytes, when the file is on this machine.
    pub log_bytes: Option<u64>,
}

/// Counters of the view itself (shown on the page, in `/api/stats`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct ViewStats {
    /// Zenoh messages received by the feed.
    pub messages_received: u64,
    /// Messages dropped because the feed's queue was full (the feed never
    /// makes zenoh wait).
    pub messages_dropped: u64,
    /// Messages that did not decode (of a fitted curve, its identity: its
    /// points are decoded only when a browser asks for the curve, and a
    /// curve whose points do not decode then is left out of the page).
    pub messages_undecodable: u64,
    /// Browser connections open now.
    pub viewers_connected: u64,
    /// Browser connections ever opened.
    pub viewers_total: u64,
    /// Browser connections closed because they stopped reading.
    pub viewers_dropped: u64,
    /// Frames a second each browser gets at most now: 20, or fewer while
    /// more than ten share [`super::conn::FRAME_BUDGET_PER_S`] (0 before
    /// the first browser).
    pub frames_per_s_each: f64,
    /// Frames sent to browsers.
    pub frames_sent: u64,
    /// Of them, frames built for another connection in the same tick and
    /// state and sent as the same bytes.
    pub frames_shared: u64,
    /// Curves forgotten to stay within the memory bound.
    pub curves_forgotten: u64,
}

/// Everything the page shows, for all connections.
#[derive(Debug)]
pub struct Model {
    /// Random id of this view process: the page tells a restarted view
    /// from a reconnect.
    pub session: String,
    /// Where the data come from.
    pub mode: Mode,
    /// Bounds.
    pub limits: Limits,
    curves: VecDeque<CurveRecord>,
    by_key: HashMap<(String, String), u64>,
    maps: Vec<MapKey>,
    map_index: HashMap<MapKey, usize>,
    version: u64,
    changes: VecDeque<(u64, u64)>,
    latest: Option<u64>,
    latest_version: u64,
    /// The latest curve's detail as JSON text, built once per
    /// `latest_version` however many browsers are sent it (building it per
    /// connection and frame was most of the serving's cost).
    latest_json: SharedJson<u64>,
    fitted_held: VecDeque<u64>,
    events: VecDeque<(u64, EventMsg)>,
    event_version: u64,
    fitters: BTreeMap<String, FitterInfo>,
    fitter_version: u64,
    /// The pipeline in force, when known without asking a fitter (files,
    /// recordings).
    pub pipeline: Option<Value>,
    /// The view's counters.
    pub stats: ViewStats,
    /// Set when the feed cannot work (e.g. zenoh failed), shown on the page.
    pub feed_error: Option<String>,
    /// Work in progress for offline modes (e.g. "fitting 12 of 300 files").
    pub progress: Option<String>,
}

impl Model {
    /// An empty model.
    pub fn new(session: String, mode: Mode, limits: Limits) -> Self {
        Model {
            session,
            mode,
            limits,
            curves: VecDeque::new(),
            by_key: HashMap::new(),
            maps: Vec::new(),
            map_index: HashMap::new(),
            version: 0,
            changes: VecDeque::new(),
            latest: None,
            latest_version: 0,
            latest_json: SharedJson::default(),
            fitted_held: VecDeque::new(),
            events: VecDeque::new(),
            event_version: 0,
            fitters: BTreeMap::new(),
            fitter_version: 0,
            pipeline: None,
            stats: ViewStats::default(),
            feed_error: None,
            progress: None,
        }
    }

    /// The version of the last change (0: nothing yet).
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Number of curves held.
    pub fn curve_count(&self) -> usize {
        self.curves.len()
    }

    /// The maps seen so far, index = [`CurveRecord::map`].
    pub fn maps(&self) -> &[MapKey] {
        &self.maps
    }

    /// The curve numbered `no`, if still held.
    pub fn curve(&self, no: u64) -> Option<&CurveRecord> {
        let first = self.curves.front()?.no;
        let i = usize::try_from(no.checked_sub(first)?).ok()?;
        self.curves.get(i)
    }

    /// Number of the first curve held.
    pub fn first_no(&self) -> Option<u64> {
        self.curves.front().map(|c| c.no)
    }

    /// The curve changed last, and the version of that change.
    pub fn latest(&self) -> (Option<u64>, u64) {
        (self.latest, self.latest_version)
    }

    /// [`Model::detail`] of the latest curve as JSON text, built once per
    /// change of the latest curve ([`Model::latest`]'s version) and shared.
    pub fn latest_json(&self) -> Option<std::sync::Arc<str>> {
        let no = self.latest?;
        self.latest_json
            .get_or_build(self.latest_version, || self.detail(no))
    }

    /// The record to change; its cached row is dropped (every change goes
    /// through here).
    fn record_mut(&mut self, no: u64) -> Option<&mut CurveRecord> {
        let first = self.curves.front()?.no;
        let i = usize::try_from(no.checked_sub(first)?).ok()?;
        let rec = self.curves.get_mut(i)?;
        rec.row_json.clear();
        Some(rec)
    }

    /// [`Model::row`] as JSON text, built once per change of the record and
    /// shared.
    pub fn row_json(&self, rec: &CurveRecord) -> std::sync::Arc<str> {
        rec.row_json.get_or_insert((), || Row::of(rec).to_json())
    }

    fn map_of(&mut self, instrument: &str, source: Option<&str>) -> usize {
        let key = MapKey {
            instrument: instrument.to_string(),
            source: source.unwrap_or("").to_string(),
        };
        if let Some(&i) = self.map_index.get(&key) {
            return i;
        }
        self.maps.push(key.clone());
        self.map_index.insert(key, self.maps.len() - 1);
        self.maps.len() - 1
    }

    /// The record of (instrument, curve id), created if new.
    fn record_for(
        &mut self,
        instrument: &str,
        curve_id: &str,
        source: Option<&str>,
        grid: Option<[u32; 2]>,
        curve_index: u64,
    ) -> u64 {
        let key = (instrument.to_string(), curve_id.to_string());
        if let Some(&no) = self.by_key.get(&key) {
            if self.curve(no).is_some() {
                return no;
            }
        }
        let map = self.map_of(instrument, grid.and(source));
        let no = self.curves.back().map_or(0, |c| c.no + 1);
        self.curves.push_back(CurveRecord {
            no,
            map,
            curve_id: curve_id.to_string(),
            curve_index,
            grid: None,
            position: None,
            time_ns: 0,
            fits: Vec::new(),
            fitted: Vec::new(),
            row_json: SharedJson::default(),
        });
        self.by_key.insert(key, no);
        while self.curves.len() > self.limits.max_curves.max(1) {
            if let Some(old) = self.curves.pop_front() {
                let k = (self.maps[old.map].instrument.clone(), old.curve_id);
                if self.by_key.get(&k) == Some(&old.no) {
                    self.by_key.remove(&k);
                }
                self.stats.curves_forgotten += 1;
            }
        }
        no
    }

    fn changed(&mut self, no: u64) {
        self.version += 1;
        self.changes.push_back((self.version, no));
        // The log only needs to reach back as far as a slow connection's
        // cursor; one that fell further behind gets a snapshot instead.
        let cap = 4 * self.limits.max_curves.max(1024);
        while self.changes.len() > cap {
            self.changes.pop_front();
        }
        self.latest = Some(no);
        self.latest_version = self.version;
    }

    /// Adds a fit message. An approach-stage fit never replaces a final
    /// one of the same curve and model.
    pub fn add_fit(&mut self, fit: FitMsg) {
        let no = self.record_for(
            &fit.instrument,
            &fit.curve_id,
            fit.source.as_deref(),
            fit.grid_index,
            fit.curve_index,
        );
        let Some(rec) = self.record_mut(no) else {
            return;
        };
        if rec.grid.is_none() {
            rec.grid = fit.grid_index;
        }
        if rec.position.is_none() {
            rec.position = fit.position_m;
        }
        match rec
            .fits
            .iter_mut()
            .find(|f| f.result.model == fit.result.model)
        {
            Some(old) if old.stage == Stage::Final && fit.stage == Stage::Approach => return,
            Some(old) => {
                rec.time_ns = fit.received_ns;
                *old = fit;
            }
            None => {
                rec.time_ns = fit.received_ns;
                rec.fits.push(fit);
            }
        }
        self.changed(no);
    }

    /// Adds a fitted curve made in this process (same rule as
    /// [`Model::add_fit`]).
    pub fn add_fitted(&mut self, c: FittedCurveMsg) {
        let about = FittedAbout {
            instrument: c.instrument.clone(),
            curve_id: c.curve_id.clone(),
            curve_index: c.curve_index,
            model: c.model.clone(),
            stage: c.stage,
        };
        let held = HeldFitted {
            model: c.model.clone(),
            stage: c.stage,
            curve: FittedCurve::Decoded(Box::new(c)),
        };
        self.add_held_fitted(&about, held);
    }

    /// Adds a fitted curve received ([`HeldFitted::from_json`]; same rule
    /// as [`Model::add_fit`]).
    pub fn add_held_fitted(&mut self, about: &FittedAbout, c: HeldFitted) {
        let key = (about.instrument.clone(), about.curve_id.clone());
        let no = match self.by_key.get(&key) {
            Some(&no) if self.curve(no).is_some() => no,
            _ => self.record_for(
                &about.instrument,
                &about.curve_id,
                None,
                None,
                about.curve_index,
            ),
        };
        let Some(rec) = self.record_mut(no) else {
            return;
        };
        let first = rec.fitted.is_empty();
        match rec.fitted.iter_mut().find(|f| f.model == c.model) {
            Some(old) if old.stage == Stage::Final && c.stage == Stage::Approach => return,
            Some(old) => *old = c,
            None => rec.fitted.push(c),
        }
        if first {
            self.fitted_held.push_back(no);
            while self.fitted_held.len() > self.limits.fitted_curves.max(1) {
                if let Some(old) = self.fitted_held.pop_front() {
                    if let Some(r) = self.record_mut(old) {
                        r.fitted = Vec::new();
                    }
                }
            }
        }
        self.changed(no);
    }

    /// Adds an event.
    pub fn add_event(&mut self, ev: EventMsg) {
        self.event_version += 1;
        self.events.push_back((self.event_version, ev));
        while self.events.len() > self.limits.events.max(1) {
            self.events.pop_front();
        }
    }

    /// Events newer than `version`, with their versions.
    pub fn events_since(&self, version: u64) -> impl Iterator<Item = &(u64, EventMsg)> {
        self.events.iter().filter(move |(v, _)| *v > version)
    }

    /// Version of the newest event.
    pub fn event_version(&self) -> u64 {
        self.event_version
    }

    /// A fitter's liveliness token appeared (`true`) or went (`false`).
    pub fn set_alive(&mut self, fitter: &str, alive: bool) {
        self.fitters.entry(fitter.to_string()).or_default().alive = alive;
        self.fitter_version += 1;
    }

    /// A fitter's status reply.
    pub fn set_status(&mut self, fitter: &str, status: StatusMsg, now_ns: u64) {
        let f = self.fitters.entry(fitter.to_string()).or_default();
        f.log_bytes = status
            .log
            .file
            .as_ref()
            .and_then(|p| std::fs::metadata(p).ok())
            .map(|m| m.len());
        f.status = Some(status);
        f.status_ns = now_ns;
        self.fitter_version += 1;
    }

    /// The fitters seen.
    pub fn fitters(&self) -> &BTreeMap<String, FitterInfo> {
        &self.fitters
    }

    /// Version of the fitter table.
    pub fn fitter_version(&self) -> u64 {
        self.fitter_version
    }

    /// Curve numbers changed after `version`, oldest change first, at most
    /// `max` distinct ones, and the version reached. `None` when the
    /// change log no longer reaches back to `version` (the caller then
    /// sends a snapshot).
    pub fn changed_since(&self, version: u64, max: usize) -> Option<(Vec<u64>, u64)> {
        if version >= self.version {
            return Some((Vec::new(), self.version));
        }
        let front = self.changes.front().map_or(self.version + 1, |c| c.0);
        if front > version + 1 {
            return None;
        }
        let start = self.changes.partition_point(|c| c.0 <= version);
        let mut seen = std::collections::HashSet::new();
        let mut out = Vec::new();
        let mut reached = version;
        for &(v, no) in self.changes.iter().skip(start) {
            if seen.insert(no) {
                if out.len() == max {
                    break;
                }
                out.push(no);
            }
            reached = v;
        }
        Some((out, reached))
    }

    /// The compact row of a curve, for maps and histories: identity, grid,
    /// stage position (`pos_m`, m), time (`t_ms`, ms since the Unix
    /// epoch), and per model the stage, status and the numbers the page
    /// maps (SI units, as their names say), to single precision; members
    /// that would be null are left out: [`Model::row_json`], the text
    /// sent, as a page reads it.
    pub fn row(&self, rec: &CurveRecord) -> Value {
        serde_json::from_str(&self.row_json(rec)).unwrap_or(Value::Null)
    }

    /// Everything about one curve: its fits in full and its fitted curves.
    pub fn detail(&self, no: u64) -> Option<Value> {
        let rec = self.curve(no)?;
        let map = self.maps.get(rec.map)?;
        Some(json!({
            "n": rec.no,
            "map": rec.map,
            "instrument": map.instrument,
            "source": map.source,
            "curve_id": rec.curve_id,
            "index": rec.curve_index,
            "grid": rec.grid,
            "pos_m": rec.position,
            "t_ms": rec.time_ns / 1_000_000,
            "fits": rec.fits,
            "fitted": rec.fitted.iter().filter_map(HeldFitted::decode).collect::<Vec<_>>(),
        }))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::fit::FitRow;

    fn fit(curve: &str, model: &str, stage: Stage, e: f64) -> FitMsg {
        FitMsg {
            schema_version: 1,
            fitter: "f".into(),
            instrument: "i".into(),
            curve_id: curve.into(),
            curve_index: 0,
            source: None,
            grid_index: Some([1, 2]),
            position_m: None,
            stage,
            seq: 0,
            received_ns: 5_000_000,
            fitted_ns: 6_000_000,
            result: FitRow {
                model: model.into(),
                status: "ok".into(),
                Eapp_Pa: Some(e),
                ..FitRow::default()
            },
        }
    }

    #[test]
    fn a_row_leaves_out_nulls_and_carries_numbers_to_single_precision() {
        let mut m = Model::new("s".into(), Mode::Files { paths: vec![] }, Limits::default());
        let mut f = fit("a", "kvm", Stage::Final, 647.1405293592843);
        f.result.contact_point_m = Some(-4.207288171282415e-9);
        f.result.r2 = Some(0.9994933086182584);
        f.result.eta_Pa_s = Some(1e300); // beyond single precision: in full
        f.result.Eu_Pa = Some(1e-41); // subnormal in it: in full
        f.result.E_Pa = Some(0.0);
        m.add_fit(f);
        let rec = m.curve(0).unwrap();
        let text = m.row_json(rec);
        assert!(!text.contains("null"), "{text}");
        for shown in ["647.1405,", "-4.2072883e-9", "0.9994933", "1e+300", "1e-41"] {
            assert!(text.contains(shown), "{shown} in {text}");
        }
        let v: Value = serde_json::from_str(&text).unwrap();
        let k = &v["fits"]["kvm"];
        assert_eq!(k["E_Pa"].as_f64(), Some(0.0));
        assert!(k.get("lambda_s").is_none() && v.get("pos_m").is_none());
        assert_eq!(v["grid"], json!([1, 2]));
        assert_eq!(m.row(rec), v);
        // Within single precision of the fit's numbers.
        for (key, full) in [
            ("Eapp_Pa", 647.1405293592843),
            ("contact_point_m", -4.207288171282415e-9),
        ] {
            let shown = k[key].as_f64().unwrap();
            assert!(
                (shown - full).abs() <= 6e-8 * full.abs(),
                "{key}: {shown} for {full}"
            );
        }
    }

    #[test]
    fn final_fits_are_not_replaced_by_approach_fits() {
        let mut m = Model::new("s".into(), Mode::Files { paths: vec![] }, Limits::default());
        m.add_fit(fit("a", "kvm", Stage::Approach, 1.0));
        m.add_fit(fit("a", "kvm", Stage::Final, 2.0));
        m.add_fit(fit("a", "kvm", Stage::Approach, 3.0));
        assert_eq!(m.curve_count(), 1);
        let rec = m.curve(0).unwrap();
        assert_eq!(rec.fits[0].result.Eapp_Pa, Some(2.0));
        assert_eq!(rec.grid, Some([1, 2]));
    }

    fn fitted_json(curve: &str, stage: &str, force: &str) -> Vec<u8> {
        format!(
            r#"{{"schema_version":1,"instrument":"i","curve_id":"{curve}","curve_index":0,"model":"kvm","stage":"{stage}","indentation_m":[0.0,1e-7],"force_N":{force},"model_force_N":[0.0,1.5e-9]}}"#
        )
        .into_bytes()
    }

    #[test]
    fn fitted_curves_received_are_decoded_when_shown_and_bad_points_left_out() {
        let mut m = Model::new("s".into(), Mode::Files { paths: vec![] }, Limits::default());
        m.add_fit(fit("a", "kvm", Stage::Final, 2.0));
        m.add_fit(fit("b", "kvm", Stage::Final, 2.0));
        let (about, held) = HeldFitted::from_json(fitted_json("a", "final", "[0.0,2e-9]")).unwrap();
        m.add_held_fitted(&about, held);
        // An approach-stage curve does not replace the final one.
        let (about, held) =
            HeldFitted::from_json(fitted_json("a", "approach", "[0.0,9e-9]")).unwrap();
        m.add_held_fitted(&about, held);
        let d = m.detail(0).unwrap();
        assert_eq!(d["fitted"][0]["force_N"], json!([0.0, 2e-9]), "{d}");
        assert_eq!(d["fitted"][0]["stage"], json!("final"));
        // Points that are not numbers pass the identity check and are
        // left out when shown; a message without identity is an error.
        let (about, held) = HeldFitted::from_json(fitted_json("b", "final", r#"["x"]"#)).unwrap();
        m.add_held_fitted(&about, held);
        assert_eq!(m.detail(1).unwrap()["fitted"], json!([]));
        assert!(HeldFitted::from_json(br#"{"force_N":[1.0]}"#.to_vec()).is_err());
    }

    #[test]
    fn change_log_is_deduplicated_bounded_and_forgets() {
        let limits = Limits {
            max_curves: 3,
            fitted_curves: 1,
            events: 2,
        };
        let mut m = Model::new("s".into(), Mode::Files { paths: vec![] }, limits);
        for c in ["a", "b", "a", "c"] {
            m.add_fit(fit(c, "kvm", Stage::Final, 1.0));
        }
        let (nos, v) = m.changed_since(0, 10).unwrap();
        assert_eq!(nos, vec![0, 1, 2]);
        assert_eq!(v, 4);
        let (nos, v) = m.changed_since(0, 1).unwrap();
        assert_eq!((nos, v), (vec![0], 1));
        for c in ["d", "e"] {
            m.add_fit(fit(c, "kvm", Stage::Final, 1.0));
        }
        assert_eq!(m.curve_count(), 3);
        assert!(m.curve(0).is_none());
        assert_eq!(m.stats.curves_forgotten, 2);
        assert_eq!(m.first_no(), Some(2));
    }
}
