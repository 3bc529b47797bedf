//! The daemon's settings: a TOML file, then command-line flags on top.
//!
//! ```toml
//! fitter_id = "afmfit"
//! key_prefix = "afm"
//! listen = ["tcp/127.0.0.1:7447"]
//! connect = []
//! log_dir = "afmfit-logs"
//! log_compression = "zstd"           # or "lz4", "none"
//!
//! [zenoh_set]                        # any zenoh config key, value in JSON5
//! "scouting/gossip/enabled" = "false"
//!
//! [pipeline.preprocess]
//! poisson = 0.5
//!
//! [[pipeline.fits]]
//! model = "kvm"
//! [[pipeline.fits]]
//! model = "hertz_para"
//! ```

use super::status::Counter;
use crate::mcap_log::LogCompression;
use crate::pipeline::PipelineOptions;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Everything `afmfit serve` can be told. Defaults: an embedded zenoh peer
/// listening on `tcp/127.0.0.1:7447`, multicast scouting off, logs in
/// `./afmfit-logs`, KVM and Hertz fits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "ServeConfigFile", into = "ServeConfigFile")]
pub struct ServeConfig {
    /// Id of this fitter (one key-expression chunk); default `afmfit`.
    pub fitter_id: String,
    /// First chunk(s) of every key expression; default `afm`.
    pub key_prefix: String,
    /// Zenoh endpoints to listen on; default `["tcp/127.0.0.1:7447"]`.
    /// With a zenoh configuration file that lists listen endpoints, the
    /// file's are used unless this names others than the default.
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to (routers, other peers); default none.
    pub connect: Vec<String>,
    /// Zenoh mode: `peer` (default) or `client`.
    pub mode: String,
    /// A zenoh configuration file (JSON5) to start from; the settings
    /// above and `zenoh_set` are applied on top.
    pub zenoh_config: Option<PathBuf>,
    /// Raw zenoh settings, key → JSON5 value (e.g.
    /// `"transport/link/tx/queue/size/data" = "4"`).
    pub zenoh_set: BTreeMap<String, String>,
    /// Where MCAP logs go; default `afmfit-logs`.
    pub log_dir: PathBuf,
    /// Write the MCAP log (default true).
    pub log_enabled: bool,
    /// Rotate the log at this size, bytes; default 512 MiB.
    pub log_max_file_bytes: u64,
    /// Rotate the log after this many seconds; default 3,600.
    pub log_max_file_age_s: f64,
    /// Compression of the log's chunks: `none`, `lz4` or `zstd` (default;
    /// TOML `log_compression = "lz4"`, flag `--log-compression lz4`).
    pub log_compression: LogCompression,
    /// Fitting threads; 0 = one per core (default).
    pub workers: usize,
    /// The daemon's queues: each one's bound and what it does when full
    /// (see [`Queues`]). In TOML, three bounds are set by the keys
    /// `intake_queue` (segments, default 8,192), `fit_queue` (curves,
    /// default 1,024) and `publish_queue_bytes` (default 256 MiB); the
    /// rest is fixed.
    pub queues: Queues,
    /// Largest segment payload accepted, bytes; default 64 MiB.
    pub max_message_bytes: usize,
    /// Bytes of samples that curves still being received (approach in,
    /// retract not yet) may hold in all; beyond it the oldest such curve,
    /// of any instrument, is dropped with an `incomplete_curve` event (its
    /// segments are in the log). Default 512 MiB.
    pub max_open_curve_bytes: usize,
    /// Instruments tracked at once (sequence, calibration, open curves);
    /// a new one beyond it makes the fitter forget the one heard from
    /// least recently. Default 1,024.
    pub max_instruments: usize,
    /// An instrument not heard from for this many seconds is forgotten
    /// (open curves dropped with `incomplete_curve`, its persisted
    /// calibration too: it must send it again). Default 600.
    pub instrument_idle_s: f64,
    /// Points per fitted-curve message (decimated); default 100.
    pub fitted_curve_points: usize,
    /// Publish an approach-stage result before the retract arrives
    /// (default true).
    pub approach_results: bool,
    /// Accept configuration changes from other peers (the `config`
    /// queryable with a patch, `config/set` puts); default false: the
    /// configuration is then read-only over zenoh and a patch is refused
    /// with a reply saying how to allow it. Under TLS, the access-control
    /// rules decide further who may send one.
    pub allow_config_changes: bool,
    /// Preprocessing and fits, as in `afmfit fit`.
    pub pipeline: PipelineOptions,
}

impl Default for ServeConfig {
    fn default() -> Self {
        use crate::fit::FitOptions;
        use crate::models::ModelKind;
        ServeConfig {
            fitter_id: "afmfit".into(),
            key_prefix: "afm".into(),
            listen: vec![DEFAULT_LISTEN.into()],
            connect: Vec::new(),
            mode: "peer".into(),
            zenoh_config: None,
            zenoh_set: BTreeMap::new(),
            log_dir: PathBuf::from("afmfit-logs"),
            log_enabled: true,
            log_max_file_bytes: 512 << 20,
            log_max_file_age_s: 3600.0,
            log_compression: LogCompression::Zstd,
            workers: 0,
            queues: Queues::default(),
            max_message_bytes: 64 << 20,
            max_open_curve_bytes: 512 << 20,
            max_instruments: 1024,
            instrument_idle_s: 600.0,
            fitted_curve_points: 100,
            approach_results: true,
            allow_config_changes: false,
            pipeline: PipelineOptions {
                fits: vec![
                    FitOptions::for_model(ModelKind::Kvm),
                    FitOptions::for_model(ModelKind::HertzPara),
                ],
                ..PipelineOptions::default()
            },
        }
    }
}

/// What a bound counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Segment messages as received.
    Segments,
    /// Log records (a segment, a fit, an event…).
    Records,
    /// Curves (a fitting job each).
    Curves,
    /// Bytes of messages (payload and key).
    Bytes,
    /// Config patches.
    Patches,
}

/// What a full queue does with one more item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WhenFull {
    /// The producer waits for room: backpressure. Each wait is counted in
    /// `counter`, if there is one.
    Block {
        /// Counts the items that had to wait.
        counter: Option<Counter>,
    },
    /// The new item is not queued; it is counted in `counter`, if there is
    /// one (and the producer says so otherwise, e.g. with an event).
    DropNewest {
        /// Counts the items not queued.
        counter: Option<Counter>,
    },
    /// The oldest waiting item is taken out to make room, and answered as
    /// not done; it is counted in `counter`.
    ShedOldest {
        /// Counts the items shed.
        counter: Counter,
    },
}

impl WhenFull {
    /// The counter the policy bumps, if any.
    pub fn counter(self) -> Option<Counter> {
        match self {
            WhenFull::Block { counter } | WhenFull::DropNewest { counter } => counter,
            WhenFull::ShedOldest { counter } => Some(counter),
        }
    }

    /// Its name as the documentation's tables give it: `block`, `drop
    /// newest`, `shed oldest`.
    pub fn name(self) -> &'static str {
        match self {
            WhenFull::Block { .. } => "block",
            WhenFull::DropNewest { .. } => "drop newest",
            WhenFull::ShedOldest { .. } => "shed oldest",
        }
    }

    fn same_kind(self, other: WhenFull) -> bool {
        std::mem::discriminant(&self) == std::mem::discriminant(&other)
    }
}

/// One bounded queue between the daemon's threads: its bound and what it
/// does when full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QueuePolicy {
    /// At most this many [`QueuePolicy::unit`]s wait (at least 1).
    pub bound: usize,
    /// What the bound counts.
    pub unit: Unit,
    /// What happens to one more item when the queue is full.
    pub when_full: WhenFull,
}

impl QueuePolicy {
    /// The bound as the documentation's tables give it (`8,192 segments`,
    /// `256 MiB`).
    pub fn bound_text(&self) -> String {
        let unit = match self.unit {
            Unit::Bytes if self.bound.is_multiple_of(1 << 20) => {
                return format!("{} MiB", thousands(self.bound >> 20));
            }
            Unit::Bytes => "bytes",
            Unit::Segments => "segments",
            Unit::Records => "records",
            Unit::Curves => "curves",
            Unit::Patches => "patches",
        };
        format!("{} {unit}", thousands(self.bound))
    }
}

/// `n` with a comma every three digits.
fn thousands(n: usize) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// Every queue of the daemon, with its bound and its policy when full;
/// the code that makes each queue reads it from here. Three bounds can be
/// set (TOML keys `intake_queue`, `fit_queue`, `publish_queue_bytes`);
/// the policies, and the other two bounds, are fixed by design
/// ([`Queues::check`] refuses others). Events travel with the results:
/// they share the log and publish queues.
///
/// ```
/// let q = afmfit::daemon::config::Queues::default();
/// assert_eq!(q.intake.bound_text(), "8,192 segments");
/// assert_eq!(q.fit.when_full.name(), "shed oldest");
/// assert_eq!(q.publish.bound_text(), "256 MiB");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Queues {
    /// zenoh's receive thread → the intake thread (`afmfit-intake`):
    /// segments as received, 8,192 (`intake_queue`). Full: **block**, the
    /// subscriber callback waits, which holds zenoh's receive thread and
    /// slows the instruments' publishers down; counted in
    /// `intake_backpressure`, reported by a `backpressure` event. Nothing
    /// is dropped before it is logged.
    pub intake: QueuePolicy,
    /// The intake (raw segments) and the outbox (results and events) →
    /// the log writer thread (`afmfit-mcap-log`): 4,096 records (the
    /// bound counts single records; the thread takes what is queued in
    /// batches of up to 256). Full: **block**, the sender waits (a slow
    /// disk becomes backpressure).
    pub log: QueuePolicy,
    /// The intake → the fitting threads (`afmfit-fit-N`): 1,024 curves
    /// (`fit_queue`). Full: **shed oldest**, approach previews first, then
    /// the oldest waiting final, each answered with status `shed` and
    /// counted in `curves_shed`; reported by an `overload` event.
    pub fit: QueuePolicy,
    /// The outbox (results and events, from the fitting threads, the
    /// intake and the tasks) → the publisher thread (`afmfit-publish`):
    /// 256 MiB (`publish_queue_bytes`). Full: **drop newest**, not sent to
    /// zenoh and counted in `publish_dropped` (already logged). Nothing
    /// upstream waits on zenoh.
    pub publish: QueuePolicy,
    /// The `config/set` subscriber → the task that applies patches in
    /// order: 16 patches. Full: **drop newest**, the patch is refused with
    /// a `config_rejected` event.
    pub config_patches: QueuePolicy,
}

impl Default for Queues {
    fn default() -> Self {
        Queues {
            intake: QueuePolicy {
                bound: 8_192,
                unit: Unit::Segments,
                when_full: WhenFull::Block {
                    counter: Some(Counter::IntakeBackpressure),
                },
            },
            log: QueuePolicy {
                bound: 4_096,
                unit: Unit::Records,
                when_full: WhenFull::Block { counter: None },
            },
            fit: QueuePolicy {
                bound: 1_024,
                unit: Unit::Curves,
                when_full: WhenFull::ShedOldest {
                    counter: Counter::CurvesShed,
                },
            },
            publish: QueuePolicy {
                bound: 256 << 20,
                unit: Unit::Bytes,
                when_full: WhenFull::DropNewest {
                    counter: Some(Counter::PublishDropped),
                },
            },
            config_patches: QueuePolicy {
                bound: 16,
                unit: Unit::Patches,
                when_full: WhenFull::DropNewest { counter: None },
            },
        }
    }
}

impl Queues {
    /// Each queue by the name the documentation's tables give it, with
    /// the TOML key of its bound (if it has one).
    pub fn all(&self) -> [(&'static str, Option<&'static str>, QueuePolicy); 5] {
        [
            ("intake", Some("intake_queue"), self.intake),
            ("log", None, self.log),
            ("fit", Some("fit_queue"), self.fit),
            ("publish", Some("publish_queue_bytes"), self.publish),
            ("config patches", None, self.config_patches),
        ]
    }

    /// Checks the bounds (at least 1: the intake's and the fit queue's
    /// are refused at 0, the others taken as 1) and that each policy is
    /// the one its queue implements.
    pub fn check(&self) -> Result<(), ConfigError> {
        if self.intake.bound == 0 || self.fit.bound == 0 {
            return Err(ConfigError("queue sizes must be at least 1".into()));
        }
        let fixed = Queues::default();
        for ((name, _, q), (_, _, d)) in self.all().into_iter().zip(fixed.all()) {
            if !q.when_full.same_kind(d.when_full) || q.unit != d.unit {
                return Err(ConfigError(format!(
                    "the {name} queue is bounded in {:?} and does `{}` when full (asked for {:?}, {:?})",
                    d.unit,
                    d.when_full.name(),
                    q.unit,
                    q.when_full
                )));
            }
        }
        Ok(())
    }
}

/// The configuration as written in TOML (and logged as JSON): the
/// fields of [`ServeConfig`], in its order, with the queue bounds that
/// can be set as the flat keys users write (`intake_queue`, `fit_queue`,
/// `publish_queue_bytes`). A plain struct rather than `flatten`, so that
/// TOML errors keep pointing at the key (and unknown keys are refused).
#[derive(Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ServeConfigFile {
    fitter_id: String,
    key_prefix: String,
    listen: Vec<String>,
    connect: Vec<String>,
    mode: String,
    zenoh_config: Option<PathBuf>,
    zenoh_set: BTreeMap<String, String>,
    log_dir: PathBuf,
    log_enabled: bool,
    log_max_file_bytes: u64,
    log_max_file_age_s: f64,
    #[serde(deserialize_with = "log_compression_setting")]
    log_compression: LogCompression,
    workers: usize,
    intake_queue: usize,
    fit_queue: usize,
    max_message_bytes: usize,
    publish_queue_bytes: usize,
    max_open_curve_bytes: usize,
    max_instruments: usize,
    instrument_idle_s: f64,
    fitted_curve_points: usize,
    approach_results: bool,
    allow_config_changes: bool,
    pipeline: PipelineOptions,
}

/// `log_compression` as TOML gives it, refused with the key's name.
fn log_compression_setting<'de, D>(d: D) -> Result<LogCompression, D::Error>
where
    D: serde::Deserializer<'de>,
{
    let name = String::deserialize(d)?;
    name.parse().map_err(|_| {
        serde::de::Error::custom(format!(
            "log_compression = {name:?}: use one of {}",
            LogCompression::NAMES.join(", ")
        ))
    })
}

impl Default for ServeConfigFile {
    fn default() -> Self {
        ServeConfig::default().into()
    }
}

impl From<ServeConfig> for ServeConfigFile {
    fn from(c: ServeConfig) -> Self {
        let ServeConfig {
            fitter_id,
            key_prefix,
            listen,
            connect,
            mode,
            zenoh_config,
            zenoh_set,
            log_dir,
            log_enabled,
            log_max_file_bytes,
            log_max_file_age_s,
            log_compression,
            workers,
            queues,
            max_message_bytes,
            max_open_curve_bytes,
            max_instruments,
            instrument_idle_s,
            fitted_curve_points,
            approach_results,
            allow_config_changes,
            pipeline,
        } = c;
        ServeConfigFile {
            fitter_id,
            key_prefix,
            listen,
            connect,
            mode,
            zenoh_config,
            zenoh_set,
            log_dir,
            log_enabled,
            log_max_file_bytes,
            log_max_file_age_s,
            log_compression,
            workers,
            intake_queue: queues.intake.bound,
            fit_queue: queues.fit.bound,
            max_message_bytes,
            publish_queue_bytes: queues.publish.bound,
            max_open_curve_bytes,
            max_instruments,
            instrument_idle_s,
            fitted_curve_points,
            approach_results,
            allow_config_changes,
            pipeline,
        }
    }
}

impl From<ServeConfigFile> for ServeConfig {
    fn from(f: ServeConfigFile) -> Self {
        let ServeConfigFile {
            fitter_id,
            key_prefix,
            listen,
            connect,
            mode,
            zenoh_config,
            zenoh_set,
            log_dir,
            log_enabled,
            log_max_file_bytes,
            log_max_file_age_s,
            log_compression,
            workers,
            intake_queue,
            fit_queue,
            max_message_bytes,
            publish_queue_bytes,
            max_open_curve_bytes,
            max_instruments,
            instrument_idle_s,
            fitted_curve_points,
            approach_results,
            allow_config_changes,
            pipeline,
        } = f;
        let mut queues = Queues::default();
        queues.intake.bound = intake_queue;
        queues.fit.bound = fit_queue;
        queues.publish.bound = publish_queue_bytes;
        ServeConfig {
            fitter_id,
            key_prefix,
            listen,
            connect,
            mode,
            zenoh_config,
            zenoh_set,
            log_dir,
            log_enabled,
            log_max_file_bytes,
            log_max_file_age_s,
            log_compression,
            workers,
            queues,
            max_message_bytes,
            max_open_curve_bytes,
            max_instruments,
            instrument_idle_s,
            fitted_curve_points,
            approach_results,
            allow_config_changes,
            pipeline,
        }
    }
}

/// A configuration that cannot be used, with the reason.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

impl ServeConfig {
    /// Reads a TOML file; keys left out keep their defaults, unknown keys
    /// are an error naming them.
    pub fn from_toml_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError(format!("reading {}: {e}", path.display())))?;
        Self::from_toml(&text).map_err(|e| ConfigError(format!("{}: {}", path.display(), e.0)))
    }

    /// Parses TOML text.
    ///
    /// ```
    /// let c = afmfit::daemon::ServeConfig::from_toml("key_prefix = \"lab\"\n[[pipeline.fits]]\nmodel = \"ding\"").unwrap();
    /// assert_eq!(c.key_prefix, "lab");
    /// assert_eq!(c.pipeline.fits[0].model.key(), "ding");
    /// ```
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let c: ServeConfig = toml::from_str(text).map_err(|e| ConfigError(e.to_string()))?;
        c.check()?;
        Ok(c)
    }

    /// Checks ids, prefix and sizes.
    pub fn check(&self) -> Result<(), ConfigError> {
        if !crate::wire::valid_id(&self.fitter_id) {
            return Err(ConfigError(format!(
                "fitter_id {:?}: use 1-64 letters, digits, '_', '-' or '.'",
                self.fitter_id
            )));
        }
        let prefix_ok = !self.key_prefix.is_empty()
            && self
                .key_prefix
                .split('/')
                .all(|c| !c.is_empty() && !c.contains(['*', '$', '#', '?', '@']));
        if !prefix_ok {
            return Err(ConfigError(format!(
                "key_prefix {:?}: chunks separated by '/', no wildcards, no leading or trailing '/'",
                self.key_prefix
            )));
        }
        self.pipeline
            .validate()
            .map_err(|e| ConfigError(format!("pipeline.{e}")))?;
        self.queues.check()
    }

    /// The zenoh configuration: the file (if any), then mode, endpoints,
    /// multicast scouting off, then `zenoh_set`.
    pub fn zenoh(&self) -> Result<zenoh::Config, ConfigError> {
        let mut c = match &self.zenoh_config {
            Some(p) => zenoh::Config::from_file(p)
                .map_err(|e| ConfigError(format!("zenoh config {}: {e}", p.display())))?,
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, k: &str, v: String| {
            c.insert_json5(k, &v)
                .map_err(|e| ConfigError(format!("zenoh setting {k} = {v}: {e}")))
        };
        set(&mut c, "mode", format!("{:?}", self.mode))?;
        // The default endpoint stands back for one the file names (a TLS
        // endpoint, say: listen endpoints other than zenoh's defaults);
        // endpoints given here replace the file's.
        let endpoints = |c: &zenoh::Config| c.get_json("listen/endpoints").ok();
        let file_listens =
            self.zenoh_config.is_some() && endpoints(&c) != endpoints(&zenoh::Config::default());
        // (A `listen` equal to the default counts as the default.)
        let default_listen = self.listen.len() == 1 && self.listen[0] == DEFAULT_LISTEN;
        let keep_file_listen = self.zenoh_config.is_some()
            && (self.listen.is_empty() || (file_listens && default_listen));
        if !keep_file_listen {
            set(&mut c, "listen/endpoints", json_list(&self.listen))?;
        }
        if self.zenoh_config.is_none() || !self.connect.is_empty() {
            set(&mut c, "connect/endpoints", json_list(&self.connect))?;
        }
        if self.zenoh_config.is_none() {
            set(&mut c, "scouting/multicast/enabled", "false".into())?;
        }
        for (k, v) in &self.zenoh_set {
            set(&mut c, k, v.clone())?;
        }
        Ok(c)
    }
}

/// A `KEY=JSON5` zenoh setting as the command lines take it
/// (`--zenoh-set scouting/gossip/enabled=false`): key and value, trimmed.
pub fn zenoh_setting(kv: &str) -> Result<(String, String), ConfigError> {
    kv.split_once('=')
        .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        .ok_or_else(|| ConfigError(format!("--zenoh-set {kv:?}: expected KEY=JSON5")))
}

/// The fitter's listen endpoint when none is configured.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// `v` as a JSON list of strings (zenoh endpoint lists).
pub(crate) fn json_list(v: &[String]) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "[]".into())
}

/// Applies an RFC 7386 JSON merge patch to the pipeline options: objects
/// merge key by key, `null` removes (back to the default), anything else
/// replaces (arrays such as `fits` are replaced whole).
///
/// ```
/// use afmfit::daemon::config::patch_pipeline;
/// use afmfit::pipeline::PipelineOptions;
/// let p = patch_pipeline(&PipelineOptions::default(), r#"{"preprocess": {"poisson": 0.45}}"#).unwrap();
/// assert_eq!(p.preprocess.poisson, 0.45);
/// assert!(patch_pipeline(&p, r#"{"preprocess": {"poison": 1}}"#).is_err());
/// // Values are checked like the command line's; a patch is an object.
/// let e = patch_pipeline(&p, r#"{"preprocess": {"poisson": 1.5}}"#).unwrap_err();
/// assert!(e.to_string().contains("preprocess.poisson"));
/// assert!(patch_pipeline(&p, "[]").is_err());
/// ```
pub fn patch_pipeline(
    current: &PipelineOptions,
    patch: &str,
) -> Result<PipelineOptions, ConfigError> {
    if patch.len() > MAX_PATCH_BYTES {
        return Err(ConfigError(format!(
            "patch of {} bytes refused: at most {MAX_PATCH_BYTES} bytes",
            patch.len()
        )));
    }
    let patch: serde_json::Value =
        serde_json::from_str(patch).map_err(|e| ConfigError(format!("not JSON: {e}")))?;
    if !patch.is_object() {
        return Err(ConfigError(format!(
            "a config patch is a JSON object (an RFC 7386 merge patch such as {{\"preprocess\": {{\"poisson\": 0.45}}}}), not {}",
            json_kind(&patch)
        )));
    }
    let mut doc = serde_json::to_value(current).map_err(|e| ConfigError(e.to_string()))?;
    merge(&mut doc, patch);
    let opts: PipelineOptions = serde_json::from_value(doc)
        .map_err(|e| ConfigError(format!("not a valid pipeline: {e}")))?;
    opts.validate().map_err(|e| ConfigError(e.to_string()))?;
    Ok(opts)
}

/// Largest config patch accepted, in bytes (a whole pipeline with every
/// model is about 3 KB of JSON).
pub const MAX_PATCH_BYTES: usize = 64 * 1024;

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

fn merge(doc: &mut serde_json::Value, patch: serde_json::Value) {
    match patch {
        serde_json::Value::Object(p) => {
            if !doc.is_object() {
                *doc = serde_json::Value::Object(serde_json::Map::new());
            }
            if let serde_json::Value::Object(d) = doc {
                for (k, v) in p {
                    if v.is_null() {
                        d.remove(&k);
                    } else {
                        merge(d.entry(k).or_insert(serde_json::Value::Null), v);
                    }
                }
            }
        }
        other => *doc = other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_through_toml() {
        let c = ServeConfig::default();
        let text = toml::to_string(&c).unwrap();
        assert_eq!(ServeConfig::from_toml(&text).unwrap(), c);
        assert!(c.zenoh().is_ok());
    }

    /// The queue bounds keep their TOML keys; each queue's policy is read
    /// from `Queues`, and a policy the daemon does not implement is refused.
    #[test]
    fn queue_bounds_keep_their_keys() {
        let c = ServeConfig::from_toml(
            "intake_queue = 10\nfit_queue = 3\npublish_queue_bytes = 4096\nworkers = 1",
        )
        .unwrap();
        let q = c.queues;
        assert_eq!(
            (q.intake.bound, q.fit.bound, q.publish.bound),
            (10, 3, 4096)
        );
        assert_eq!((q.log, q.config_patches), {
            let d = Queues::default();
            (d.log, d.config_patches)
        });
        assert_eq!(c.workers, 1);
        let text = toml::to_string(&c).unwrap();
        for key in [
            "intake_queue = 10",
            "fit_queue = 3",
            "publish_queue_bytes = 4096",
        ] {
            assert!(text.contains(key), "{key}: {text}");
        }
        let json = serde_json::to_value(&c).unwrap();
        assert_eq!(json["fit_queue"], 3);
        assert!(json.get("queues").is_none(), "{json}");
        // Unknown keys are still refused, with their name.
        let e = ServeConfig::from_toml("fit_queue = 3\nfit_queeu = 4").unwrap_err();
        assert!(e.to_string().contains("fit_queeu"), "{e}");
        let e = ServeConfig::from_toml("fit_queue = 0").unwrap_err();
        assert!(e.to_string().contains("at least 1"), "{e}");
        assert!(ServeConfig::from_toml("intake_queue = \"big\"").is_err());
        let mut c = ServeConfig::default();
        c.queues.intake.when_full = WhenFull::DropNewest { counter: None };
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains("intake queue") && e.contains("`block`"), "{e}");
    }

    /// The queue tables of the README, ARCHITECTURE.md and the daemon's
    /// module doc give each queue's default bound, TOML key, policy and
    /// counter, and no other queue.
    #[test]
    fn queue_tables_match_the_defaults() {
        let queues = Queues::default();
        for (doc, text) in [
            ("README.md", include_str!("../../README.md")),
            ("ARCHITECTURE.md", include_str!("../../ARCHITECTURE.md")),
            ("src/daemon/mod.rs", include_str!("mod.rs")),
        ] {
            let rows: Vec<String> = text
                .lines()
                .map(|l| l.trim_start().trim_start_matches("//!").trim().to_string())
                .filter(|l| l.starts_with("| ") && l.contains("| **"))
                .collect();
            assert_eq!(rows.len(), queues.all().len(), "{doc}: {rows:#?}");
            for (name, key, q) in queues.all() {
                let row = rows
                    .iter()
                    .find(|r| r.starts_with(&format!("| {name} |")))
                    .unwrap_or_else(|| panic!("{doc}: no row for the {name} queue"));
                let bound = match key {
                    Some(k) => format!("`{k}` = {}", q.bound_text()),
                    None => format!("| {} |", q.bound_text()),
                };
                assert!(row.contains(&bound), "{doc}, {name}: {bound:?} in {row}");
                let policy = format!("**{}", q.when_full.name());
                assert!(row.contains(&policy), "{doc}, {name}: {policy:?} in {row}");
                if let Some(c) = q.when_full.counter() {
                    let c = format!("`{}`", c.name());
                    assert!(row.contains(&c), "{doc}, {name}: {c} in {row}");
                }
            }
        }
    }

    /// `log_compression` takes none, lz4 or zstd (default), and names
    /// itself when refused.
    #[test]
    fn log_compression_is_a_named_choice() {
        assert_eq!(ServeConfig::default().log_compression, LogCompression::Zstd);
        for (name, want) in LogCompression::NAMES.into_iter().zip(LogCompression::ALL) {
            let c = ServeConfig::from_toml(&format!("log_compression = {name:?}")).unwrap();
            assert_eq!(c.log_compression, want);
            let text = toml::to_string(&c).unwrap();
            assert!(
                text.contains(&format!("log_compression = {name:?}")),
                "{text}"
            );
        }
        for bad in ["\"gzip\"", "\"ZSTD\"", "3"] {
            let e = ServeConfig::from_toml(&format!("log_compression = {bad}"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("log_compression"), "{bad}: {e}");
            if bad != "3" {
                assert!(e.contains("none, lz4, zstd"), "{bad}: {e}");
            }
        }
    }

    #[test]
    fn bad_settings_are_named() {
        for (text, want) in [
            ("fitter_id = \"a b\"", "fitter_id"),
            ("key_prefix = \"afm/*\"", "key_prefix"),
            ("colour = 1", "colour"),
            (
                "[[pipeline.fits]]\nmodel = \"hertz_banana\"",
                "hertz_banana",
            ),
        ] {
            let e = ServeConfig::from_toml(text).unwrap_err().to_string();
            assert!(e.contains(want), "{want}: {e}");
        }
        let c = ServeConfig {
            zenoh_set: [(
                "scouting/multicast/enabled".to_string(),
                "maybe".to_string(),
            )]
            .into(),
            ..ServeConfig::default()
        };
        assert!(c.zenoh().is_err());
    }

    /// The listen endpoints of a zenoh config file stay unless others are
    /// given; without any in the file, the default applies.
    #[test]
    fn zenoh_file_listen_endpoints_are_kept() {
        let dir = tempfile::tempdir().unwrap();
        let with = dir.path().join("with.json5");
        std::fs::write(
            &with,
            r#"{ listen: { endpoints: ["tcp/127.0.0.1:17448"] } }"#,
        )
        .unwrap();
        let without = dir.path().join("without.json5");
        std::fs::write(&without, "{ }").unwrap();
        let listen = |file: &std::path::Path, listen: &[&str]| {
            let c = ServeConfig {
                zenoh_config: Some(file.to_path_buf()),
                listen: listen.iter().map(|s| s.to_string()).collect(),
                ..ServeConfig::default()
            };
            let z = c.zenoh().unwrap();
            let v: serde_json::Value =
                serde_json::from_str(&z.get_json("listen/endpoints").unwrap()).unwrap();
            v.to_string()
        };
        assert!(listen(&with, &[DEFAULT_LISTEN]).contains("17448"));
        assert!(!listen(&with, &[DEFAULT_LISTEN]).contains("7447\""));
        let other = listen(&with, &["tcp/127.0.0.1:17449"]);
        assert!(
            other.contains("17449") && !other.contains("17448"),
            "{other}"
        );
        assert!(listen(&without, &[DEFAULT_LISTEN]).contains("127.0.0.1:7447"));
        let none = ServeConfig::default().zenoh().unwrap();
        assert!(none
            .get_json("listen/endpoints")
            .unwrap()
            .contains("127.0.0.1:7447"));
    }

    #[test]
    fn patches_merge_and_replace() {
        let base = ServeConfig::default().pipeline;
        let p = patch_pipeline(&base, r#"{"fits": [{"model": "ding"}]}"#).unwrap();
        assert_eq!(p.fits.len(), 1);
        assert_eq!(p.preprocess, base.preprocess);
        let p = patch_pipeline(&base, r#"{"preprocess": {"tip_radius": 5e-6}}"#).unwrap();
        assert_eq!(p.preprocess.tip_radius, Some(5e-6));
        let p = patch_pipeline(&p, r#"{"preprocess": {"tip_radius": null}}"#).unwrap();
        assert_eq!(p.preprocess.tip_radius, None);
        assert!(patch_pipeline(&base, r#"{"fits": []}"#).is_err());
        assert!(patch_pipeline(&base, "{oops").is_err());
    }

    #[test]
    fn patches_are_checked_like_the_command_line() {
        let base = ServeConfig::default().pipeline;
        for (patch, want) in [
            (
                r#"{"preprocess": {"poisson": 1.5}}"#,
                "preprocess.poisson = 1.5",
            ),
            (
                r#"{"preprocess": {"tip_radius": 0}}"#,
                "preprocess.tip_radius = 0 m",
            ),
            (
                r#"{"preprocess": {"tip_radius": -1e-6}}"#,
                "preprocess.tip_radius = -1 µm",
            ),
            (
                r#"{"fits": [{"model": "kvm", "lambda_bounds": [3, 1]}]}"#,
                "fits[0].lambda_bounds",
            ),
            ("[]", "not an array"),
            ("3", "not a number"),
            ("null", "not null"),
        ] {
            let e = patch_pipeline(&base, patch).unwrap_err().to_string();
            assert!(e.contains(want), "{patch}: {e}");
            assert!(!e.contains("--"), "{patch}: names a flag: {e}");
        }
        // {} changes nothing.
        assert_eq!(patch_pipeline(&base, "{}").unwrap(), base);
        let big = format!(r#"{{"x": "{}"}}"#, "a".repeat(MAX_PATCH_BYTES));
        assert!(patch_pipeline(&base, &big)
            .unwrap_err()
            .to_string()
            .contains("bytes"));
    }
}
