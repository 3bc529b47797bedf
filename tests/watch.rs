//! `afmfit watch` with a real fitter (`afmfit serve`) and a real watcher
//! process on loopback: files written into the watched folder the ways
//! instruments write them, and every curve's final fit arriving exactly
//! once; the watcher killed mid-stream and restarted; the same in polling
//! mode. Curve ids are the files' paths under the folder, `#index`.

use super::util::{afmfit, connected, free_port, runtime, Proc, Serve};
use afmfit::daemon::client::{Client, EventStream, FitStream};
use afmfit::wire::{EventMsg, FitMsg, Stage};
use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

const INSTRUMENT: &str = "watched";

/// The shipped single-curve JPK file (also in `afmfit demo`).
fn jpk_bytes() -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fmt-jpk-fd_spot3-0192.jpk-force"),
    )
    .unwrap()
}

/// A shipped example CSV curve.
fn example(n: u32) -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("examples/data/synth_{n:03}.csv")),
    )
    .unwrap()
}

/// A small synthetic CSV curve (about 60 points a segment).
fn small_csv(seed: u64) -> Vec<u8> {
    let mut p = afmfit::synth::SynthParams::varied(seed);
    p.sampling_rate /= 8.0;
    let c = afmfit::synth::synthesize(&p, seed);
    let mut out = Vec::new();
    afmfit::synth::write_csv(&mut out, &p, &c).unwrap();
    out
}

/// A synthetic JPK force map of `cols` × `rows` curves.
fn jpk_map(cols: u32, rows: u32) -> Vec<u8> {
    let spec = afmfit::synth_jpk::MapSpec {
        grid: (cols, rows),
        points: 100,
        ..Default::default()
    };
    let mut out = std::io::Cursor::new(Vec::new());
    afmfit::synth_jpk::write_map(&spec, &mut out).unwrap();
    out.into_inner()
}

/// Written under a temporary name, then renamed into place.
fn write_renamed(path: &Path, bytes: &[u8]) {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".part");
    std::fs::write(&tmp, bytes).unwrap();
    std::fs::rename(&tmp, path).unwrap();
}

/// How the watcher is run.
#[derive(Clone)]
struct WatchRun {
    port: u16,
    dir: PathBuf,
    state: PathBuf,
    stderr: PathBuf,
    poll: bool,
}

impl WatchRun {
    /// Starts `afmfit watch` and waits for its ready line.
    fn start(&self, extra: &[&str]) -> Proc {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.stderr)
            .unwrap();
        let mut c = afmfit();
        c.arg("watch")
            .arg(&self.dir)
            .args(["--connect", &format!("tcp/127.0.0.1:{}", self.port)])
            .args(["--instrument", INSTRUMENT, "--settle", "300ms"])
            .args(["--damaged-after", "2s", "--state"])
            .arg(&self.state)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::from(log));
        if self.poll {
            c.args(["--poll", "100ms"]);
        }
        let mut child = c.spawn().unwrap();
        let out = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(out).lines();
            if let Some(Ok(l)) = lines.next() {
                let _ = tx.send(l);
            }
            for _ in lines {}
        });
        let line = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("the watcher's ready line");
        assert!(line.starts_with("afmfit watch: watching"), "{line}");
        Proc(child)
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }
}

/// A fitter (one model, so a curve has one final fit) and a client of it.
struct Bench {
    // Dropped in this order: the subscriptions and session, the runtime,
    // the fitter, the folder.
    fits: FitStream,
    events: EventStream,
    _client: Client,
    rt: tokio::runtime::Runtime,
    _fitter: Proc,
    run: WatchRun,
    finals: Vec<FitMsg>,
    _tmp: tempfile::TempDir,
}

impl Bench {
    fn new(poll: bool) -> Bench {
        let tmp = tempfile::tempdir().unwrap();
        let port = free_port();
        let fitter = Serve::on(port)
            .id("watchfit")
            .log_dir(&tmp.path().join("logs"))
            .args(&["-m", "hertz_para"])
            .spawn();
        let rt = runtime();
        let (client, fits, events) = rt.block_on(async {
            let client = connected(port, Duration::from_secs(30)).await;
            let fits = client.fits(INSTRUMENT).await.unwrap();
            let events = client.events(INSTRUMENT).await.unwrap();
            (client, fits, events)
        });
        // A folder name with a space and non-ASCII letters.
        let dir = tmp.path().join("save folder ü");
        std::fs::create_dir_all(&dir).unwrap();
        let run = WatchRun {
            port,
            dir,
            state: tmp.path().join("state.json"),
            stderr: tmp.path().join("watch.stderr"),
            poll,
        };
        Bench {
            fits,
            events,
            _client: client,
            rt,
            _fitter: fitter,
            run,
            finals: Vec::new(),
            _tmp: tmp,
        }
    }

    /// Reads fits until every id in `want` has a final one (or a minute
    /// passes); then `quiet` more to catch repeats.
    fn await_finals(&mut self, want: &BTreeSet<String>, quiet: Duration) {
        let t0 = Instant::now();
        self.rt.block_on(async {
            loop {
                let have: BTreeSet<String> =
                    self.finals.iter().map(|f| f.curve_id.clone()).collect();
                if want.is_subset(&have) || t0.elapsed() > Duration::from_secs(90) {
                    break;
                }
                if let Some(f) = self.fits.next(Duration::from_secs(1)).await {
                    if f.stage == Stage::Final {
                        self.finals.push(f);
                    }
                }
            }
            while let Some(f) = self.fits.next(quiet).await {
                if f.stage == Stage::Final {
                    self.finals.push(f);
                }
            }
        });
    }

    /// The watcher's events seen so far.
    fn watcher_events(&self) -> Vec<EventMsg> {
        self.rt.block_on(async {
            let mut out = Vec::new();
            while let Some(e) = self.events.next(Duration::from_millis(300)).await {
                if e.fitter == afmfit::watch::publish::WATCHER_ID {
                    out.push(e);
                }
            }
            out
        })
    }

    /// Asserts each id of `want` had exactly one final fit, and no other
    /// curve any.
    fn assert_exactly_once(&self, want: &BTreeSet<String>) {
        let mut count: BTreeMap<&str, usize> = BTreeMap::new();
        for f in &self.finals {
            *count.entry(&f.curve_id).or_default() += 1;
        }
        let missing: Vec<&String> = want
            .iter()
            .filter(|w| !count.contains_key(w.as_str()))
            .collect();
        let repeated: Vec<(&&str, &usize)> = count.iter().filter(|(_, n)| **n > 1).collect();
        let unexpected: Vec<&&str> = count.keys().filter(|k| !want.contains(**k)).collect();
        if missing.is_empty() && repeated.is_empty() && unexpected.is_empty() {
            return;
        }
        // What the state and the fitter's events say about them.
        let names: Vec<String> = missing
            .iter()
            .map(|m| m.split('#').next().unwrap_or(m).to_string())
            .collect();
        let mut state = String::new();
        for f in [
            self.run.state.clone(),
            afmfit::watch::state::journal_path(&self.run.state),
        ] {
            for l in std::fs::read_to_string(&f)
                .unwrap_or_default()
                .split(['\n', '}'])
            {
                if names.iter().any(|n| l.contains(n.as_str())) {
                    state.push_str(l);
                    state.push('\n');
                }
            }
        }
        let events: Vec<String> = self
            .rt
            .block_on(async {
                let mut out = Vec::new();
                while let Some(e) = self.events.next(Duration::from_millis(300)).await {
                    out.push(e);
                }
                out
            })
            .into_iter()
            .filter(|e| {
                e.curve_id
                    .as_ref()
                    .is_some_and(|c| names.iter().any(|n| c.contains(n.as_str())))
            })
            .map(|e| format!("{} {}", e.code, e.message))
            .collect();
        panic!(
            "missing {missing:?}\nrepeated {repeated:?}\nunexpected {unexpected:?}\nstate:\n{state}\nfitter events: {events:#?}\nwatcher stderr:\n{}",
            self.run.stderr()
        );
    }
}

fn ids(names: &[&str]) -> BTreeSet<String> {
    names.iter().map(|s| s.to_string()).collect()
}

/// Whole files, two halves with a pause (shorter than the settle time for
/// a CSV; longer for a JPK zip, which does not read until its central
/// directory is written), a temporary name then a rename, an invalid
/// file (one event, one log line), files deleted or replaced before they
/// settle, paths with spaces and non-ASCII names, and a map that grows.
fn the_ways_instruments_write(poll: bool) {
    let mut b = Bench::new(poll);
    let _watch = b.run.start(&[]);
    let dir = b.run.dir.clone();
    let sub = dir.join("Probe Ω 1");
    std::fs::create_dir_all(&sub).unwrap();
    std::fs::write(dir.join("whole 1.csv"), example(1)).unwrap();
    std::fs::write(sub.join("whole é.csv"), example(2)).unwrap();
    std::fs::write(sub.join("spot3.jpk-force"), jpk_bytes()).unwrap();
    // Two halves, 50 ms apart (settle 300 ms).
    let csv = example(3);
    let mut f = std::fs::File::create(dir.join("halves.csv")).unwrap();
    f.write_all(&csv[..csv.len() / 2]).unwrap();
    f.flush().unwrap();
    std::thread::sleep(Duration::from_millis(50));
    f.write_all(&csv[csv.len() / 2..]).unwrap();
    drop(f);
    // A zip in two halves, 1 s apart: tried again, not reported.
    let jpk = jpk_bytes();
    let mut f = std::fs::File::create(dir.join("halves.jpk-force")).unwrap();
    f.write_all(&jpk[..jpk.len() / 2]).unwrap();
    f.flush().unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    f.write_all(&jpk[jpk.len() / 2..]).unwrap();
    drop(f);
    write_renamed(&dir.join("renamed.csv"), &example(4));
    std::fs::write(dir.join("invalid.csv"), "this is no force curve\n1;2\n").unwrap();
    // Deleted before it settles; replaced before it settles (the second
    // content is the one sent).
    std::fs::write(dir.join("deleted.jpk-force"), jpk_bytes()).unwrap();
    std::fs::write(dir.join("replaced.csv"), example(1)).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    std::fs::remove_file(dir.join("deleted.jpk-force")).unwrap();
    write_renamed(&dir.join("replaced.csv"), &small_csv(7));
    let mut want = ids(&[
        "whole 1.csv#0",
        "Probe Ω 1/whole é.csv#0",
        "Probe Ω 1/spot3.jpk-force#0",
        "halves.csv#0",
        "halves.jpk-force#0",
        "renamed.csv#0",
        "replaced.csv#0",
    ]);
    b.await_finals(&want, Duration::from_millis(500));
    // A map written with two curves, then again with four: only the two
    // new ones are sent.
    write_renamed(&dir.join("map.jpk-force-map"), &jpk_map(2, 1));
    want.extend(ids(&["map.jpk-force-map#0", "map.jpk-force-map#1"]));
    b.await_finals(&want, Duration::from_millis(500));
    write_renamed(&dir.join("map.jpk-force-map"), &jpk_map(2, 2));
    want.extend(ids(&["map.jpk-force-map#2", "map.jpk-force-map#3"]));
    b.await_finals(&want, Duration::from_secs(2));
    b.assert_exactly_once(&want);
    // The replaced file's fit is of its second content (60-odd points).
    let replaced = b
        .finals
        .iter()
        .find(|f| f.curve_id == "replaced.csv#0")
        .unwrap();
    assert!(replaced
        .source
        .as_deref()
        .is_some_and(|s| s.ends_with("replaced.csv")));
    // The invalid file: one event, one log line, both naming it.
    let events = b.watcher_events();
    let bad: Vec<&EventMsg> = events
        .iter()
        .filter(|e| e.code == "unreadable_file")
        .collect();
    assert_eq!(bad.len(), 1, "{events:?}");
    assert!(bad[0].message.contains("invalid.csv"), "{:?}", bad[0]);
    assert_eq!(
        events.len(),
        1,
        "no other event from the watcher: {events:?}"
    );
    let stderr = b.run.stderr();
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("invalid.csv"))
        .collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(
        !stderr.contains("halves.jpk-force"),
        "the half-written zip is not an error: {stderr}"
    );
}

#[test]
fn files_written_the_ways_instruments_write_them_are_each_fitted_once() {
    the_ways_instruments_write(false);
}

#[test]
fn files_written_the_ways_instruments_write_them_are_each_fitted_once_polling() {
    the_ways_instruments_write(true);
}

/// 1,000 small files written at once.
fn thousand_files(poll: bool) {
    let mut b = Bench::new(poll);
    let _watch = b.run.start(&[]);
    let bytes = small_csv(3);
    let mut want = BTreeSet::new();
    for i in 0..1000 {
        let name = format!("c{i:04}.csv");
        std::fs::write(b.run.dir.join(&name), &bytes).unwrap();
        want.insert(format!("{name}#0"));
    }
    b.await_finals(&want, Duration::from_secs(2));
    b.assert_exactly_once(&want);
}

#[test]
fn a_thousand_files_at_once_are_each_fitted_once() {
    thousand_files(false);
}

#[test]
fn a_thousand_files_at_once_are_each_fitted_once_polling() {
    thousand_files(true);
}

/// Files written at a pace; the watcher killed (SIGKILL) while they come,
/// more written while it is down, then restarted on its state: every
/// curve fitted once. Files there before its first start are left alone;
/// `--from-start` would send them.
fn killed_and_restarted(poll: bool) {
    let mut b = Bench::new(poll);
    let bytes = small_csv(5);
    std::fs::write(b.run.dir.join("before.csv"), &bytes).unwrap();
    let mut watch = b.run.start(&[]);
    let dir = b.run.dir.clone();
    let writer = std::thread::spawn(move || {
        for i in 0..300 {
            let map = i % 10 == 0;
            let name = if map {
                format!("m{i:03}.jpk-force-map")
            } else {
                format!("c{i:03}.csv")
            };
            let data = if map { jpk_map(3, 1) } else { small_csv(i) };
            write_renamed(&dir.join(name), &data);
            std::thread::sleep(Duration::from_millis(10));
        }
    });
    let mut want = BTreeSet::new();
    for i in 0..300u64 {
        if i % 10 == 0 {
            for k in 0..3 {
                want.insert(format!("m{i:03}.jpk-force-map#{k}"));
            }
        } else {
            want.insert(format!("c{i:03}.csv#0"));
        }
    }
    // Killed once a good part has been fitted.
    b.rt.block_on(async {
        let t0 = Instant::now();
        while b.finals.len() < 60 && t0.elapsed() < Duration::from_secs(60) {
            if let Some(f) = b.fits.next(Duration::from_secs(1)).await {
                if f.stage == Stage::Final {
                    b.finals.push(f);
                }
            }
        }
    });
    watch.kill();
    let before_kill = b.finals.len();
    writer.join().unwrap();
    let _watch = b.run.start(&[]);
    b.await_finals(&want, Duration::from_secs(2));
    assert!(
        before_kill >= 60 && before_kill < want.len(),
        "{before_kill}"
    );
    b.assert_exactly_once(&want);
}

#[test]
fn a_watcher_killed_and_restarted_sends_nothing_twice_and_misses_nothing() {
    killed_and_restarted(false);
}

#[test]
fn a_watcher_killed_and_restarted_sends_nothing_twice_and_misses_nothing_polling() {
    killed_and_restarted(true);
}

/// `--from-start` sends what was already there, ignoring the state; the
/// final fit that comes back acknowledges the curve in the state.
#[test]
fn from_start_sends_the_files_already_there() {
    let mut b = Bench::new(false);
    std::fs::write(b.run.dir.join("old.csv"), small_csv(1)).unwrap();
    let watch = b.run.start(&["--from-start"]);
    let want = ids(&["old.csv#0"]);
    b.await_finals(&want, Duration::from_secs(1));
    b.assert_exactly_once(&want);
    // Stopped, it leaves a state with the curve sent and answered: its
    // final fit acknowledged it (the seq of its retract, the second
    // segment of a run started at 0).
    let exit = watch.term();
    assert!(exit.status.success(), "{}", b.run.stderr());
    let state: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&b.run.state).unwrap()).unwrap();
    assert_eq!(state["acked_seq"], 1, "{state}");
    assert_eq!(state["unacked"], serde_json::json!([]), "{state}");
    assert_eq!(state["next_seq"], 2, "{state}");
    let old = b.run.dir.join("old.csv").to_string_lossy().into_owned();
    assert_eq!(state["files"][&old]["status"], "sent", "{state}");
}

/// `afmfit demo --watch`: the played instrument's files go through a
/// watcher to the fitter; every example curve gets its final fits (two
/// models) and each synthetic one its truth line.
#[test]
fn the_demo_plays_an_instrument_through_a_watcher() {
    let dir = tempfile::tempdir().unwrap();
    let out = afmfit()
        .args([
            "demo",
            "--watch",
            "--no-view",
            "--pace-ms",
            "40",
            "--log-dir",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("a watcher publishes each as it completes"),
        "{text}"
    );
    let finals = |id: &str| {
        text.lines()
            .filter(|l| {
                l.starts_with(&format!("{id} ")) && l.split_whitespace().nth(2) == Some("final")
            })
            .count()
    };
    for n in 1..=4 {
        let id = format!("synth_{n:03}.csv#0");
        assert_eq!(finals(&id), 2, "{id}:\n{text}");
        assert!(
            text.lines()
                .any(|l| l.starts_with(&id) && l.split_whitespace().nth(1) == Some("true")),
            "{id}: no truth line:\n{text}"
        );
    }
    assert_eq!(finals("fmt-jpk-fd_spot3-0192.jpk-force#0"), 2, "{text}");
}

/// A `--glob` match that no reader claims is reported at once (one
/// event naming it), without waiting for `--damaged-after`; files the
/// glob does not match are not read at all.
#[test]
fn a_file_no_reader_claims_is_reported_once() {
    let mut b = Bench::new(false);
    let _watch = b.run.start(&["--glob", "*.dat", "--glob", "keep/*.csv"]);
    std::fs::write(b.run.dir.join("notes.dat"), "not a curve").unwrap();
    std::fs::write(b.run.dir.join("ignored.csv"), small_csv(2)).unwrap();
    std::fs::create_dir_all(b.run.dir.join("keep")).unwrap();
    std::fs::write(b.run.dir.join("keep/kept.csv"), small_csv(3)).unwrap();
    let want = ids(&["keep/kept.csv#0"]);
    b.await_finals(&want, Duration::from_secs(1));
    b.assert_exactly_once(&want);
    let events = b.watcher_events();
    assert_eq!(events.len(), 1, "{events:?}");
    assert_eq!(events[0].code, "unreadable_file");
    assert!(events[0].message.contains("notes.dat"), "{:?}", events[0]);
}
