//! The live view end to end, with real parts: `afmfit serve` as its own
//! process, curves streamed to it over zenoh, `afmfit view` as its own
//! process, and headless Chromium (Debian's `chromium`, driven by
//! `tests/browser/driver.js` through playwright-core) reading the page.
//! The numbers on the page are checked against the fit messages a zenoh
//! client received.
//!
//! Without chromium or `tests/browser/node_modules` (`npm ci` there) the
//! browser tests print `SKIP view::<name>: <reason>`; with `CI` set they
//! fail instead. The back-pressure test needs no browser.

use super::util::{
    afmfit, cbor_publisher, collect_finals, connected, finals_per_curve, free_port, runtime, Proc,
    Serve, Wait,
};
use afmfit::curve::Curve;
use afmfit::wire::{FitMsg, SegmentMsg};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(40);

/// `afmfit serve` on loopback `port`, with two workers.
fn serve(port: u16, log_dir: &Path, id: &str, extra: &[&str]) -> Proc {
    Serve::on(port)
        .id(id)
        .args(&["--workers", "2"])
        .log_dir(log_dir)
        .args(extra)
        .spawn()
}

/// `afmfit view ARGS`; returns the process and the URL it printed first.
fn view(args: &[&str]) -> (Proc, String) {
    let mut cmd = afmfit();
    cmd.arg("view").args(args);
    with_page(cmd)
}

/// A fitter `id` fitting Hertz only, without a log, and `afmfit view
/// --connect` to it with `view_extra` flags besides, returned (fitter,
/// view, page URL, the fitter's zenoh port) once the view sees the fitter
/// alive.
fn hertz_fitter_and_view(id: &str, view_extra: &[&str]) -> (Proc, Proc, String, u16) {
    let port = free_port();
    let fitter = Serve::on(port)
        .id(id)
        .args(&["--workers", "2", "--no-log", "-m", "hertz_para"])
        .spawn();
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut args = vec!["--connect", &ep, "--http", "127.0.0.1:0"];
    args.extend_from_slice(view_extra);
    let (view, url) = view(&args);
    let t0 = Instant::now();
    while get_json(&url, "/api/stats")["fitters_alive"] != json!([id]) {
        assert!(t0.elapsed() < T, "the view never saw the fitter");
        std::thread::sleep(Duration::from_millis(100));
    }
    (fitter, view, url, port)
}

/// Starts `cmd` (`afmfit view` or `afmfit serve --http`) and reads the
/// page's URL from the first line it prints.
fn with_page(mut cmd: Command) -> (Proc, String) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .strip_prefix("afmfit view: ")
        .and_then(|l| l.split_whitespace().next())
        .unwrap_or_else(|| panic!("the first line printed was {line:?}"))
        .to_string();
    (Proc(child), url)
}

/// Curves of a `nx` × `ny` force map (grid index set; stage position
/// x = 10 µm + 2 µm × column, y = 20 µm + 3 µm × row), seeded synthetic.
pub(super) fn map_curves(nx: u32, ny: u32, seed0: u64) -> Vec<(Curve, String)> {
    let mut out = Vec::new();
    for y in 0..ny {
        for x in 0..nx {
            let seed = seed0 + u64::from(y * nx + x);
            let mut c = afmfit::synth::synthesize(&afmfit::synth::SynthParams::varied(seed), seed);
            c.source = "synth-map".into();
            c.index = (y * nx + x) as usize;
            c.meta.grid_index = Some((x, y));
            c.meta.position_x = Some(10e-6 + f64::from(x) * 2e-6);
            c.meta.position_y = Some(20e-6 + f64::from(y) * 3e-6);
            out.push((c, format!("map{seed0}-x{x}-y{y}")));
        }
    }
    out
}

/// Streams `curves` to the fitter on `port` as instrument `inst` and
/// returns the final fits, per curve id and model.
fn stream(
    port: u16,
    inst: &str,
    curves: &[(Curve, String)],
    models: usize,
) -> HashMap<(String, String), FitMsg> {
    stream_paced(port, inst, curves, models, Duration::ZERO)
}

/// [`stream`] with `pace` between curves (a recording that spans time).
fn stream_paced(
    port: u16,
    inst: &str,
    curves: &[(Curve, String)],
    models: usize,
    pace: Duration,
) -> HashMap<(String, String), FitMsg> {
    let rt = runtime();
    rt.block_on(async {
        let client = connected(port, T).await;
        let fits = client.fits(inst).await.unwrap();
        let p = cbor_publisher(&client, inst, T).await;
        let mut seq = 0;
        for (c, id) in curves {
            for m in SegmentMsg::from_curve(c, inst, id, seq) {
                seq += 1;
                p.send(&m).await.unwrap();
            }
            tokio::time::sleep(pace).await;
        }
        let want = curves.len() * models;
        let finals = finals_per_curve(&fits, want, Wait::quiet(T)).await;
        assert_eq!(finals.len(), want, "every curve and model got a final fit");
        client.close().await;
        finals
    })
}

/// Reads a page's WebSocket as the page does: `on_frame` gets each frame's
/// text, then the frame is acknowledged; ends when the socket does.
fn read_like_a_page<S>(
    mut ws: tokio_tungstenite::WebSocketStream<S>,
    mut on_frame: impl FnMut(&str) + Send + 'static,
) -> tokio::task::JoinHandle<()>
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
{
    use futures_util::{SinkExt, StreamExt};
    tokio::spawn(async move {
        while let Some(Ok(msg)) = ws.next().await {
            on_frame(msg.to_text().unwrap_or(""));
            let ack = tokio_tungstenite::tungstenite::Message::Text("ack".into());
            if ws.send(ack).await.is_err() {
                break;
            }
        }
    })
}

/// The page's WebSocket URL and its `host:port`, for the page at `url`.
fn ws_and_host(url: &str) -> (String, String) {
    let host = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    (format!("ws://{host}/ws"), host)
}

/// GET `path` of the view at `url` (plain HTTP/1.1); the body as JSON.
fn get_json(url: &str, path: &str) -> Value {
    http(url, "GET", path, None).1
}

/// A request to the view; (status code, body as JSON).
fn http(url: &str, method: &str, path: &str, body: Option<&Value>) -> (u16, Value) {
    let host = url
        .trim_start_matches("http://")
        .split('/')
        .next()
        .unwrap()
        .to_string();
    let mut s = std::net::TcpStream::connect(&host).unwrap();
    s.set_read_timeout(Some(T)).unwrap();
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut resp = String::new();
    s.read_to_string(&mut resp).unwrap();
    let code = resp
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = resp.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    (code, serde_json::from_str(body).unwrap_or(Value::Null))
}

/// One browser at a time: the machine has two cores, and the page's
/// timings (and the fitter's) mean little with several Chromiums beside.
static ONE_BROWSER: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Headless Chromium behind `tests/browser/driver.js`.
struct Browser {
    _turn: std::sync::MutexGuard<'static, ()>,
    child: Child,
    stdin: ChildStdin,
    out: BufReader<ChildStdout>,
    _profile: tempfile::TempDir,
}

impl Browser {
    /// The browser, or `None` with `SKIP view::<test>: <reason>` printed
    /// (a failure when `CI` is set).
    fn start(test: &str) -> Option<Browser> {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/browser");
        let chromium =
            std::env::var("CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".to_string());
        let reason = if !Path::new(&chromium).exists() {
            Some(format!(
                "{chromium} not found (apt-get install chromium chromium-driver)"
            ))
        } else if !dir.join("node_modules/playwright-core").is_dir() {
            Some(format!(
                "{} has no node_modules/playwright-core (npm ci there)",
                dir.display()
            ))
        } else if Command::new("node").arg("--version").output().is_err() {
            Some("node not found".to_string())
        } else {
            None
        };
        if let Some(reason) = reason {
            // Past the harness's capture, so the default output and the
            // suite's summary name it (an eprintln! here was swallowed
            // with the passing test's output); a failure under CI.
            afmfit::testing::skip(&format!("view::{test}"), &reason);
            return None;
        }
        let turn = ONE_BROWSER.lock().unwrap_or_else(|e| e.into_inner());
        let profile = tempfile::tempdir().unwrap();
        let mut child = Command::new("node")
            .arg(dir.join("driver.js"))
            .arg(profile.path())
            .current_dir(&dir)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let stdin = child.stdin.take().unwrap();
        let out = BufReader::new(child.stdout.take().unwrap());
        let mut b = Browser {
            _turn: turn,
            child,
            stdin,
            out,
            _profile: profile,
        };
        b.answer().expect("the browser starts");
        Some(b)
    }

    fn answer(&mut self) -> Result<Value, String> {
        let mut line = String::new();
        self.out.read_line(&mut line).unwrap();
        let v: Value = serde_json::from_str(&line).map_err(|e| format!("{e}: {line:?}"))?;
        if v["ok"] == json!(true) {
            Ok(v["value"].clone())
        } else {
            Err(v["error"].as_str().unwrap_or("?").to_string())
        }
    }

    fn cmd(&mut self, c: Value) -> Result<Value, String> {
        writeln!(self.stdin, "{c}").unwrap();
        self.answer()
    }

    /// Waits until the JavaScript expression `js` is truthy; its value.
    fn wait(&mut self, js: &str, what: &str) -> Value {
        self.cmd(json!({"wait": js, "timeout": T.as_millis() as u64}))
            .unwrap_or_else(|e| {
                let page = self.eval("document.body.innerText.slice(0, 1500)");
                panic!("waiting for {what}: {e}\npage: {page}")
            })
    }

    fn eval(&mut self, js: &str) -> Value {
        self.cmd(json!({ "eval": js })).unwrap()
    }

    /// Closes the browser; the page must have thrown no script error
    /// (each is given with its stack) in all the test did.
    fn finish(mut self) {
        let errors = self.cmd(json!({"quit": true})).unwrap();
        assert_eq!(errors, json!([]), "no script errors on the page");
    }

    /// A screenshot into the test's target directory, and into `docs/`
    /// as `docs_name` when AFMFIT_SCREENSHOTS=docs.
    fn shot(&mut self, name: &str, docs_name: Option<&str>) {
        let p = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
        self.cmd(json!({"shot": p, "full": true})).unwrap();
        if let (Some(d), Ok("docs")) = (docs_name, std::env::var("AFMFIT_SCREENSHOTS").as_deref()) {
            let docs = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("docs")
                .join(d);
            std::fs::copy(&p, docs).unwrap();
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "{}", json!({"quit": true}));
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(5) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The curve the page shows: its id and every parameter's value (SI, as
/// in the fit messages) per model, and each fit's stage.
const SHOWN: &str = "(() => { const o = {}; \
    document.querySelectorAll('#params td.v[data-param]').forEach(td => { \
      (o[td.dataset.model] = o[td.dataset.model] || {})[td.dataset.param] = Number(td.dataset.value); }); \
    return { id: document.querySelector('#curve-id').dataset.curveId || null, values: o, \
      stages: [...document.querySelectorAll('#params .fitblock')].map(b => b.dataset.stage) }; })()";

/// Asserts the page shows `id` with Eapp and η (KVM) and E (Hertz)
/// exactly as in the fit messages.
fn assert_shows(shown: &Value, id: &str, fits: &HashMap<(String, String), FitMsg>) {
    assert_eq!(shown["id"], json!(id), "{shown}");
    let kvm = &fits[&(id.to_string(), "kvm".to_string())].result;
    let hertz = &fits[&(id.to_string(), "hertz_para".to_string())].result;
    let v = &shown["values"];
    assert_eq!(v["kvm"]["Eapp_Pa"].as_f64(), kvm.Eapp_Pa, "Eapp of {id}");
    assert_eq!(v["kvm"]["eta_Pa_s"].as_f64(), kvm.eta_Pa_s, "η of {id}");
    assert_eq!(v["hertz_para"]["E_Pa"].as_f64(), hertz.E_Pa, "E of {id}");
    assert!(
        shown["stages"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s == "final"),
        "{shown}"
    );
}

/// JavaScript that selects `value` in the `<select>` `sel` as a person
/// would (a change event).
fn select(sel: &str, value: &str) -> String {
    format!(
        "(() => {{ const s = document.querySelector('{sel}'); s.value = '{value}'; \
         s.dispatchEvent(new Event('change')); return s.value; }})()"
    )
}

fn last_id(curves: &[(Curve, String)]) -> &str {
    &curves[curves.len() - 1].1
}

/// A live fitter, a 12 × 8 map streamed to it: the latest curve's Eapp and
/// η on the page equal the fit messages, every map pixel is filled,
/// clicking a pixel shows that curve's values, a settings change without
/// `--allow-config` is refused with the reason on the page, and a curve's
/// approach-stage fit is shown at once and replaced by its final fit.
#[test]
fn live_page_shows_the_fits_and_the_map() {
    let Some(mut b) = Browser::start("live_page_shows_the_fits_and_the_map") else {
        return;
    };
    let logs = tempfile::tempdir().unwrap();
    let port = free_port();
    let _fitter = serve(port, logs.path(), "v1", &[]);
    let ep = format!("tcp/127.0.0.1:{port}");
    let (_view, url) = view(&["--connect", &ep, "--http", "127.0.0.1:0"]);
    b.cmd(json!({ "goto": url })).unwrap();
    b.wait(
        "document.querySelector('#conn').dataset.state === 'connected' && \
         document.querySelector('#fitter-state').dataset.state === 'up'",
        "the page connects and the view sees the fitter",
    );
    let curves = map_curves(12, 8, 100);
    let fits = stream(port, "afm1", &curves, 2);
    b.wait(
        &format!(
            "document.querySelector('#curve-id').dataset.curveId === '{}' && \
             [...document.querySelectorAll('#params .fitblock')].filter(b => b.dataset.stage === 'final').length === 2 && \
             document.querySelector('#map-info').dataset.filled === '96'",
            last_id(&curves)
        ),
        "the last curve's final fits and a full map",
    );
    let shown = b.eval(SHOWN);
    assert_shows(&shown, last_id(&curves), &fits);
    // The fitted curves, held as the fitter sent them, decode when asked
    // for: one per model, the decimated points as numbers.
    let n = get_json(&url, "/api/stats")["curves"].as_u64().unwrap() - 1;
    let detail = get_json(&url, &format!("/api/curve?n={n}"));
    assert_eq!(detail["curve_id"], json!(last_id(&curves)), "{detail}");
    let fitted = detail["fitted"].as_array().unwrap();
    assert_eq!(fitted.len(), 2, "a fitted curve per model: {detail}");
    for f in fitted {
        let force = f["force_N"].as_array().unwrap();
        assert!(force.len() > 10 && force.iter().all(Value::is_f64), "{f}");
        assert_eq!(f["model_force_N"].as_array().unwrap().len(), force.len());
    }
    let info = b.eval("({...document.querySelector('#map-info').dataset})");
    assert_eq!(info["filled"], json!("96"));
    assert_eq!(
        (info["width"].clone(), info["height"].clone()),
        (json!("12"), json!("8"))
    );

    // A window too small to hold a plot (a CI machine's page had a 0 px
    // wide history canvas at some moment) is drawn into without a script
    // error (checked at the end), and the page draws again at full size.
    b.cmd(json!({"viewport": [1, 1]})).unwrap();
    b.wait(
        "document.querySelector('#history-plot').width === 0",
        "a history drawn into a canvas of no pixels",
    );
    b.cmd(json!({"viewport": [1400, 1250]})).unwrap();
    // The map and the history are redrawn in turns: wait for both, the
    // map's cells full size again (a click needs the map as drawn now).
    b.wait(
        "document.querySelector('#history-plot').width > 500 && \
         document.querySelector('#map-info').dataset.filled === '96' && \
         (() => { const p = afmView.pixelToClient(2, 1), q = afmView.pixelToClient(3, 1); \
                  return p && q && q.x - p.x > 10; })()",
        "the page at full size again",
    );

    // Click the pixel at grid (2, 1): that curve and its fits.
    let at = b.eval("afmView.pixelToClient(2, 1)");
    b.cmd(json!({"click": [at["x"], at["y"]]})).unwrap();
    let clicked = &curves[12 + 2].1;
    b.wait(
        &format!("document.querySelector('#curve-id').dataset.curveId === '{clicked}'"),
        "the clicked curve",
    );
    assert_shows(&b.eval(SHOWN), clicked, &fits);
    assert_eq!(
        b.eval("document.querySelector('#follow').hidden"),
        json!(false)
    );

    // Over stage position (µm): the same 12 × 8 cells in steps of 2 × 3
    // µm; clicking at a curve's stage position shows that curve.
    b.eval(&select("#map-axes", "stage"));
    b.wait(
        "document.querySelector('#map-info').dataset.axes === 'stage' && \
         document.querySelector('#map-info').dataset.filled === '96'",
        "the map over stage position",
    );
    let info = b.eval("({...document.querySelector('#map-info').dataset, text: document.querySelector('#map-info').textContent})");
    assert_eq!(
        (&info["width"], &info["height"]),
        (&json!("12"), &json!("8"))
    );
    assert!(
        info["text"]
            .as_str()
            .unwrap()
            .contains("stage steps 2 × 3 µm"),
        "{info}"
    );
    let (c, id) = &curves[3 * 12 + 7];
    let at = b.eval(&format!(
        "afmView.stageToClient({}, {})",
        c.meta.position_x.unwrap(),
        c.meta.position_y.unwrap()
    ));
    b.cmd(json!({"click": [at["x"], at["y"]]})).unwrap();
    b.wait(
        &format!("document.querySelector('#curve-id').dataset.curveId === '{id}'"),
        "the curve at stage position (24, 29) µm",
    );
    assert_shows(&b.eval(SHOWN), id, &fits);
    let text = b.eval("document.querySelector('#curve-id').textContent");
    assert!(
        text.as_str().unwrap().contains("stage (24, 29) µm"),
        "{text}"
    );

    // History against time since the first curve (s): the last curve's
    // point is at its fitter arrival time, with its Eapp (kPa).
    b.eval(&select("#param-select", "kvm|Eapp_Pa"));
    b.eval(&select("#history-x", "time"));
    b.wait(
        "document.querySelector('#history-plot').dataset.x === 'time' && \
         document.querySelector('#history-plot').dataset.points === '96'",
        "the history against time",
    );
    let last = last_id(&curves);
    let point = b.eval(&format!("afmView.historyPoint('{last}')"));
    let t_ms = |id: &str| fits[&(id.to_string(), "kvm".to_string())].received_ns / 1_000_000;
    let t0 = curves.iter().map(|(_, id)| t_ms(id)).min().unwrap();
    assert_eq!(point["key"], json!("Eapp_Pa"), "{point}");
    assert_eq!(
        point["x"].as_f64(),
        Some((t_ms(last) - t0) as f64 / 1000.0),
        "{point}"
    );
    // Rows (the map's and the history's numbers) carry single precision.
    let eapp = fits[&(last.to_string(), "kvm".to_string())]
        .result
        .Eapp_Pa
        .unwrap()
        * 1e-3;
    let y = point["y"].as_f64().unwrap();
    assert!(
        (y - eapp).abs() <= 1e-7 * eapp.abs(),
        "{point}: Eapp {eapp} kPa"
    );
    // Back from the clicked curve to the latest one.
    b.cmd(json!({"clickSel": "#follow"})).unwrap();
    b.wait(
        &format!("document.querySelector('#curve-id').dataset.curveId === '{last}'"),
        "the latest curve again",
    );
    // The fitter's panel as of after the curves (its status comes once
    // a second), for the screenshot.
    b.wait(
        "(afmView.state.fitters.v1?.status?.counters.curves_completed ?? 0) >= 96",
        "the fitter's status after the curves",
    );
    b.shot("view-live.png", Some("view.png"));
    // The narrowest two-column page (the panels at their 420 px least
    // plus margins), for a look at the tables' fixed columns.
    b.cmd(json!({"viewport": [1000, 1250]})).unwrap();
    b.wait(
        "(() => { const c = document.querySelector('#curve-plot'), h = document.querySelector('#history-plot'), \
                  f = document.querySelector('#fitters'); \
                  return c.clientWidth < 500 && h.width === Math.round(h.clientWidth * devicePixelRatio) && \
                         f.scrollWidth <= f.clientWidth; })()",
        "the page two columns at their narrowest, redrawn, the fitter's table within its panel",
    );
    b.shot("view-narrow.png", None);
    b.cmd(json!({"viewport": [1400, 1250]})).unwrap();

    // Read-only by default: the page shows the refusal and its reason.
    b.cmd(json!({"clickSel": "#config-edit summary"})).unwrap();
    b.cmd(json!({"fill": ["#config-token", "0123456789abcdef"]}))
        .unwrap();
    b.cmd(json!({"clickSel": "#config-apply"})).unwrap();
    let refusal = b.wait(
        "document.querySelector('#config-result').dataset.outcome === 'refused' && \
         document.querySelector('#config-result').textContent",
        "the refusal",
    );
    assert!(refusal.as_str().unwrap().contains("read-only"), "{refusal}");
    let (code, _) = http(
        &url,
        "POST",
        "/api/config",
        Some(&json!({"token": "", "patch": {"preprocess": {"poisson": 0.4}}})),
    );
    assert_eq!(code, 403);

    // A curve arriving segment by segment: the approach-stage fit is shown
    // at once, then replaced by the final one.
    let (curve, id) = map_curves(1, 1, 900).remove(0);
    let rt = runtime();
    let (client, p) = rt.block_on(async {
        let client = connected(port, T).await;
        let p = cbor_publisher(&client, "afm1", T).await;
        (client, p)
    });
    let segs = SegmentMsg::from_curve(&curve, "afm1", &id, 0);
    rt.block_on(p.send(&segs[0])).unwrap();
    b.wait(
        &format!(
            "document.querySelector('#curve-id').dataset.curveId === '{id}' && \
             document.querySelector('#params .fitblock[data-model=kvm]').dataset.stage === 'approach'"
        ),
        "the approach-stage fit",
    );
    assert!(b
        .eval("document.querySelector('#params').textContent")
        .as_str()
        .unwrap()
        .contains("approach-stage fit"));
    for s in &segs[1..] {
        rt.block_on(p.send(s)).unwrap();
    }
    b.wait(
        &format!(
            "document.querySelector('#curve-id').dataset.curveId === '{id}' && \
             [...document.querySelectorAll('#params .fitblock')].every(b => b.dataset.stage === 'final')"
        ),
        "the final fit replacing it",
    );
    rt.block_on(client.close());
    b.finish();
}

/// The page survives restarts and keeps what it showed: the fitter is
/// stopped (the page says so) and started again, then the view itself.
/// With `--allow-config`, a change with a wrong token is refused and the
/// token printed at start (in the URL) changes the fitter's pipeline.
/// Then `afmfit view LOG.mcap` shows the logged fits, with a time slider.
/// A browser on the page of [`hertz_fitter_and_view`]`(id)` once the page
/// sees the fitter running, with the fitter, the view and the fitter's
/// zenoh port; `None` (the test is skipped, saying why) without Chromium.
fn browser_on_hertz_fitter(test: &str, id: &str) -> Option<(Browser, Proc, Proc, u16)> {
    let mut b = Browser::start(test)?;
    let (fitter, view, url, port) = hertz_fitter_and_view(id, &[]);
    b.cmd(json!({ "goto": url })).unwrap();
    b.wait(
        "document.querySelector('#conn').dataset.state === 'connected' && \
         document.querySelector('#fitter-state').dataset.state === 'up'",
        "the page and its fitter",
    );
    Some((b, fitter, view, port))
}

/// The Events panel lists the newest 60 events, newest first, with each
/// one's curve: events arriving a few at a time are put at the top of the
/// list the page holds, and a burst longer than the list leaves only its
/// newest 60. Each event here is a refused segment of its own curve (a
/// retract with no approach), so that the order can be read from the page.
#[test]
fn the_events_list_shows_the_newest_events_first() {
    let Some((mut b, _fitter, _view, port)) =
        browser_on_hertz_fitter("the_events_list_shows_the_newest_events_first", "ev")
    else {
        return;
    };
    let curve = map_curves(1, 1, 7).remove(0).0;
    let rt = runtime();
    let client = rt.block_on(connected(port, T));
    let events = rt.block_on(client.events("ev1")).unwrap();
    let p = rt.block_on(cbor_publisher(&client, "ev1", T));
    let mut ids: Vec<String> = Vec::new();
    let list = "[...document.querySelectorAll('#events li')].map(li => li.textContent)";
    for burst in [3, 70, 5] {
        for _ in 0..burst {
            let id = format!("o-{}", ids.len());
            let mut orphan = SegmentMsg::from_curve(&curve, "ev1", &id, 0).remove(1);
            orphan.seq = ids.len() as u64;
            rt.block_on(p.send(&orphan)).unwrap();
            ids.push(id);
        }
        // The fitter told of every one, in the order sent.
        for id in &ids[ids.len() - burst..] {
            let e = rt
                .block_on(events.next(T))
                .expect("an event for each refused segment");
            assert_eq!(
                (e.code.as_str(), e.curve_id.as_deref()),
                ("orphan_segment", Some(id.as_str()))
            );
        }
        let newest = ids.last().unwrap();
        b.wait(
            &format!("(() => {{ const l = {list}; return l.length && l[0].includes(' · {newest} — '); }})()"),
            "the newest event at the top",
        );
        let shown = b.eval(list);
        let shown: Vec<&str> = shown
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_str().unwrap())
            .collect();
        // Newest first; before the list is full, the fitter's own events
        // (it started) may follow the refusals.
        let want: Vec<&String> = ids.iter().rev().take(60).collect();
        assert!(shown.len() <= 60, "{} events shown", shown.len());
        assert!(shown.len() >= want.len(), "{shown:?}");
        for (text, id) in shown.iter().zip(&want) {
            assert!(
                text.starts_with("orphan_segment ") && text.contains(&format!(" · {id} — ")),
                "{text} for {id}: {shown:?}"
            );
        }
    }
    b.shot("view-events.png", None);
    rt.block_on(client.close());
    b.finish();
}

/// The page's panel patcher (`afmView.patchHTML`, which redraws the
/// Fitter panel by changing only what differs) leaves exactly the new
/// content, whatever changed: a text, an attribute added or taken away, an
/// element of another kind, more or fewer children.
#[test]
fn the_page_patches_a_panel_to_exactly_its_new_content() {
    let Some((mut b, _fitter, _view, _port)) =
        browser_on_hertz_fitter("the_page_patches_a_panel_to_exactly_its_new_content", "pt")
    else {
        return;
    };
    let steps = [
        r#"<h3>a <span class="thin">running</span></h3><table class="fitter"><tbody><tr><td>x</td><td class="v">1 /s</td></tr></tbody></table>"#,
        r#"<h3>a <span class="thin">disconnected</span></h3><table class="fitter" data-fitter="a"><tbody><tr><td>x</td><td class="v">2 /s</td></tr><tr><td>y</td></tr></tbody></table>"#,
        r#"<h3>a</h3><table><tbody><tr><td>x</td></tr></tbody></table><div class="reason">gone &amp; back</div><ul class="reason"><li>e1</li><li>e2</li></ul>"#,
        r#"<div class="sub">b <span>up</span></div>"#,
        "",
        r#"<h3>a <span class="thin">running</span></h3>"#,
    ];
    let check = format!(
        "(() => {{ const box = document.createElement('div'), t = document.createElement('template'), out = []; \
           const kept = []; \
           for (const h of {steps}) {{ const before = box.firstChild; afmView.patchHTML(box, h); t.innerHTML = h; \
             out.push(box.innerHTML === t.innerHTML); kept.push(before !== null && box.firstChild === before); }} \
           return {{ out, kept }}; }})()",
        steps = serde_json::to_string(&steps).unwrap()
    );
    let r = b.eval(&check);
    assert_eq!(r["out"], json!([true, true, true, true, true, true]), "{r}");
    // A text or attribute change keeps the element: steps 2 and 3 start
    // with an h3 as the step before them did, step 4 with a div.
    assert_eq!(
        r["kept"],
        json!([false, true, true, false, false, false]),
        "{r}"
    );
    b.finish();
}

/// Text in the messages is shown as text: a curve id or an event made of
/// markup (any peer the ACL lets publish segments chooses the curve ids
/// and so the events' text) puts no element on the page and runs no
/// script, in the curve panel, the Events list and the map's click.
#[test]
fn markup_in_curve_ids_and_events_is_shown_as_text() {
    let Some((mut b, _fitter, _view, port)) =
        browser_on_hertz_fitter("markup_in_curve_ids_and_events_is_shown_as_text", "mk")
    else {
        return;
    };
    let fitted_id = r#"<img src=x onerror="window.__pwned=1">&amp;"#;
    let orphan_id = "<script>window.__pwned=2</script><b>bold</b>";
    let mut curves = map_curves(1, 1, 11);
    curves[0].1 = fitted_id.to_string();
    let _ = stream(port, "mk1", &curves, 1);
    let rt = runtime();
    rt.block_on(async {
        let client = connected(port, T).await;
        let p = cbor_publisher(&client, "mk1", T).await;
        let mut orphan = SegmentMsg::from_curve(&curves[0].0, "mk1", orphan_id, 10).remove(1);
        orphan.seq = 10;
        p.send(&orphan).await.unwrap();
        client.close().await;
    });
    let shown = |id: &str| {
        format!(
            "document.querySelector('#curve-id').dataset.curveId === {id} && \
             [...document.querySelectorAll('#events li')].some(li => li.textContent.includes({orphan}))",
            id = serde_json::to_string(id).unwrap(),
            orphan = serde_json::to_string(orphan_id).unwrap()
        )
    };
    b.wait(
        &shown(fitted_id),
        "the curve and the refused segment's event",
    );
    // Clicking the curve's pixel draws its panel again from /api/curve.
    b.wait(
        "document.querySelector('#map-info').dataset.filled === '1' && afmView.pixelToClient(0, 0) !== null",
        "the curve's pixel drawn",
    );
    let at = b.eval("afmView.pixelToClient(0, 0)");
    b.cmd(json!({"click": [at["x"], at["y"]]})).unwrap();
    b.wait(
        "document.querySelector('#follow').hidden === false",
        "the clicked curve",
    );
    let r = b.eval(
        "({ pwned: window.__pwned === undefined ? null : window.__pwned, \
            elements: document.querySelectorAll('main img, main script, main b').length, \
            id: document.querySelector('#curve-id').textContent })",
    );
    assert_eq!(r["pwned"], Value::Null, "{r}");
    assert_eq!(r["elements"], json!(0), "{r}");
    assert!(
        r["id"].as_str().unwrap().contains(fitted_id),
        "the id as text: {r}"
    );
    b.finish();
}

#[test]
fn restarts_token_and_recording() {
    let Some(mut b) = Browser::start("restarts_token_and_recording") else {
        return;
    };
    let logs = tempfile::tempdir().unwrap();
    let port = free_port();
    let http_port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let http_addr = format!("127.0.0.1:{http_port}");
    let fitter = serve(port, logs.path(), "v2", &["--allow-config-changes"]);
    let args = ["--connect", &ep, "--http", &http_addr, "--allow-config"];
    let (view1, url) = view(&args);
    let token = url
        .split("token=")
        .nth(1)
        .expect("URL with the token")
        .to_string();
    assert_eq!(token.len(), 32);
    b.cmd(json!({ "goto": url })).unwrap();
    b.wait(
        "document.querySelector('#fitter-state').dataset.state === 'up'",
        "the view sees the fitter",
    );
    let first = map_curves(3, 2, 200);
    // Paced, so that the recording of this run spans time (its slider).
    let fits1 = stream_paced(port, "afm2", &first, 2, Duration::from_millis(300));
    b.wait(
        "document.querySelector('#counts').dataset.count === '6' && \
         document.querySelector('#fitter-state').dataset.state === 'up'",
        "six curves",
    );
    // The fitter stops: the page says so and keeps its curves.
    let log1 = fitter.term();
    b.wait(
        "document.querySelector('#fitter-state').dataset.state === 'down'",
        "fitter shown disconnected",
    );
    assert_eq!(
        b.eval("document.querySelector('#counts').dataset.count"),
        json!("6")
    );
    // It comes back on the same endpoint: the view reconnects by itself.
    let _fitter = serve(port, logs.path(), "v2", &["--allow-config-changes"]);
    b.wait(
        "document.querySelector('#fitter-state').dataset.state === 'up'",
        "fitter shown running again",
    );
    let second = map_curves(3, 2, 300);
    let fits2 = stream(port, "afm2", &second, 2);
    b.wait(
        &format!(
            "document.querySelector('#counts').dataset.count === '12' && \
             document.querySelector('#curve-id').dataset.curveId === '{}'",
            last_id(&second)
        ),
        "twelve curves after the fitter restart",
    );
    assert_shows(&b.eval(SHOWN), last_id(&second), &fits2);
    // The view restarts: disconnected, then back, nothing lost.
    drop(view1);
    b.wait(
        "document.querySelector('#conn').dataset.state === 'disconnected'",
        "view shown disconnected",
    );
    let (_view2, url2) = view(&args);
    assert_ne!(url2, url, "a new token per start");
    b.wait(
        "document.querySelector('#conn').dataset.state === 'connected' && \
         document.querySelector('#fitter-state').dataset.state === 'up'",
        "view reconnected",
    );
    assert_eq!(
        b.eval("document.querySelector('#counts').dataset.count"),
        json!("12")
    );
    // The old token is refused with its reason; the new one is accepted.
    b.cmd(json!({"clickSel": "#config-edit summary"})).unwrap();
    b.cmd(json!({"fill": ["#config-patch", "{\"preprocess\": {\"poisson\": 0.45}}"]}))
        .unwrap();
    b.cmd(json!({"clickSel": "#config-apply"})).unwrap();
    let refusal = b.wait(
        "document.querySelector('#config-result').dataset.outcome === 'refused' && \
         document.querySelector('#config-result').textContent",
        "the refusal of the old token",
    );
    assert!(
        refusal.as_str().unwrap().contains("wrong token"),
        "{refusal}"
    );
    let token2 = url2.split("token=").nth(1).unwrap().to_string();
    b.cmd(json!({"fill": ["#config-token", token2]})).unwrap();
    b.cmd(json!({"clickSel": "#config-apply"})).unwrap();
    b.wait(
        "document.querySelector('#config-result').dataset.outcome === 'applied'",
        "the change applied",
    );
    let rt = runtime();
    let poisson = rt.block_on(async {
        let c = connected(port, T).await;
        let p = c.configure("v2", "").await.unwrap();
        c.close().await;
        p["preprocess"]["poisson"].clone()
    });
    assert_eq!(poisson, json!(0.45));

    // The first run's log, recorded: the same fits, a slider.
    let log = log1.log_file();
    let (_rec, rec_url) = view(&[log.to_str().unwrap(), "--http", "127.0.0.1:0"]);
    b.cmd(json!({ "goto": rec_url })).unwrap();
    b.wait(
        &format!(
            "document.querySelector('#counts').dataset.count === '6' && \
             !document.querySelector('#slider-bar').hidden && \
             document.querySelector('#curve-id').dataset.curveId === '{}' && \
             document.querySelector('#map-info').dataset.filled === '6'",
            last_id(&first)
        ),
        "the recording",
    );
    assert_shows(&b.eval(SHOWN), last_id(&first), &fits1);
    b.eval("(() => { const s = document.querySelector('#time'); s.value = 0; s.dispatchEvent(new Event('input')); })()");
    let filled = b.wait(
        "Number(document.querySelector('#map-info').dataset.filled) < 6 && \
         document.querySelector('#map-info').dataset.filled",
        "the slider at the start",
    );
    assert!(filled.as_str().unwrap().parse::<u32>().unwrap() >= 1);
    assert_eq!(
        b.eval("document.querySelector('#map-info').dataset.width"),
        json!("3")
    );
    b.eval("(() => { const s = document.querySelector('#time'); s.value = 600; s.dispatchEvent(new Event('input')); })()");
    // The map redrawn for the slider (each shown curve has its own pixel).
    b.wait(
        "(() => { const S = afmView.state; const shown = S.order.filter((r) => r.t_ms <= S.timeMax).length; \
         return shown > 0 && Number(document.querySelector('#map-info').dataset.filled) === shown; })()",
        "the map at the slider's time",
    );
    b.shot("view-recording.png", Some("view-recording.png"));
    // The Events list follows the slider: the recorded events up to its
    // time, newest first, whether it moves back (the list built anew) or
    // on (newer events put on top).
    let mut events_at = |value: u32, what: &str| {
        b.eval(&format!(
            "(() => {{ const s = document.querySelector('#time'); s.value = {value}; s.dispatchEvent(new Event('input')); }})()"
        ));
        b.wait(
            "(() => { const S = afmView.state, lis = [...document.querySelectorAll('#events li')]; \
               const want = S.events.filter((e) => S.timeMax === null || e.time_ns / 1e6 <= S.timeMax).slice(0, 60); \
               return lis.length === want.length && want.every((e, i) => lis[i].textContent.startsWith(e.code + ' ')); })()",
            what,
        );
        b.eval("[...document.querySelectorAll('#events li .code')].map((c) => c.textContent)")
    };
    let at_start = events_at(0, "the events at the recording's start");
    let at_end = events_at(1000, "the events at the recording's end");
    let codes = |v: &Value| -> Vec<String> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_str().unwrap().to_string())
            .collect()
    };
    let (start, end) = (codes(&at_start), codes(&at_end));
    // The log's first event is the fitter's start, its last the stop.
    assert_eq!(
        (
            end.first().map(String::as_str),
            end.last().map(String::as_str)
        ),
        (Some("stopping"), Some("started")),
        "{end:?}"
    );
    assert!(start.len() < end.len(), "{start:?} then {end:?}");
    assert_eq!(
        end[end.len() - start.len()..],
        start[..],
        "the older events stay below the newer"
    );
    assert_eq!(codes(&events_at(0, "the events at the start again")), start);
    b.finish();
}

/// A WebSocket client that never reads (nor acknowledges) is dropped and
/// counted, while a reading one goes on at ≤ 20 frames/s and the fitter keeps fitting and
/// publishing every curve (nothing shed, nothing dropped by the view).
#[test]
fn a_stalled_browser_is_dropped_and_the_fits_keep_flowing() {
    let (_fitter, _view, url, port) = hertz_fitter_and_view("v3", &["--stall-timeout-s", "1"]);
    let (ws_url, host) = ws_and_host(&url);
    let rt = runtime();
    rt.block_on(async {
        // The stalled one: a tiny receive buffer, and it never reads.
        let sock = tokio::net::TcpSocket::new_v4().unwrap();
        sock.set_recv_buffer_size(4096).unwrap();
        let tcp = sock.connect(host.parse().unwrap()).await.unwrap();
        let (stalled, _) = tokio_tungstenite::client_async(ws_url.as_str(), tcp)
            .await
            .unwrap();
        // The reading one counts frames and acknowledges each, as the
        // page does.
        let (reader, _) = tokio_tungstenite::connect_async(ws_url.as_str()).await.unwrap();
        let frames = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let counted = std::sync::Arc::clone(&frames);
        let read_task = read_like_a_page(reader, move |_| {
            counted.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        });
        let client = connected(port, T).await;
        let fits = client.fits("*").await.unwrap();
        let p = cbor_publisher(&client, "afm3", T).await;
        let curves = map_curves(20, 10, 1000);
        let t0 = Instant::now();
        let mut seq = 0;
        let mut dropped_at = None;
        for (i, (c, id)) in curves.iter().enumerate() {
            for m in SegmentMsg::from_curve(c, "afm3", id, seq) {
                seq += 1;
                p.send(&m).await.unwrap();
            }
            tokio::time::sleep(Duration::from_millis(25)).await;
            if i % 10 == 0 && dropped_at.is_none() {
                let s = get_json(&url, "/api/stats");
                if s["stats"]["viewers_dropped"] == json!(1) {
                    dropped_at = Some(i);
                }
            }
        }
        let sent_for = t0.elapsed();
        let got = finals_per_curve(&fits, curves.len(), Wait::quiet(T)).await;
        assert_eq!(
            got.len(),
            curves.len(),
            "every curve and model got a final fit"
        );
        // The drop is counted (wait for it if it came after the last curve).
        let t1 = Instant::now();
        loop {
            let s = get_json(&url, "/api/stats");
            if s["stats"]["viewers_dropped"] == json!(1) {
                assert_eq!(s["stats"]["messages_dropped"], json!(0), "{s}");
                assert!(s["stats"]["viewers_connected"].as_u64() == Some(1), "{s}");
                break;
            }
            assert!(t1.elapsed() < T, "the stalled client was never dropped: {s}");
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        let status = client.status("v3").await.unwrap();
        assert_eq!(status.counters.curves_shed, 0);
        assert_eq!(status.counters.segments_dropped, 0);
        // The reader got frames all along, at most 20 a second.
        let n = frames.load(std::sync::atomic::Ordering::Relaxed);
        let secs = t0.elapsed().as_secs_f64();
        assert!(n >= 10, "{n} frames in {secs:.1} s");
        assert!(n as f64 <= 20.0 * secs + 5.0, "{n} frames in {secs:.1} s");
        eprintln!(
            "view::stalled: dropped after curve {dropped_at:?} of {} ({:.1} s of sending), reader {n} frames in {secs:.1} s",
            curves.len(),
            sent_for.as_secs_f64()
        );
        drop(stalled);
        read_task.abort();
        client.close().await;
    });
}

/// Twenty browsers share the frame budget (`view::conn::FRAME_BUDGET_PER_S`,
/// 200 frames a second in all): each gets 10 frames a second, not 20, and
/// still every curve's row, only more rows per frame.
#[test]
fn twenty_browsers_share_the_frame_budget_and_each_gets_every_curve() {
    // The view at normal priority: the budget is under test here, not the
    // priority (see `the_view_beside_a_fitter_runs_at_a_lower_priority`).
    // At SCHED_IDLE, the default, it gets only the CPU time nothing else
    // wants, and with two busy loops beside it (other tests, on a box of
    // two cores) that was 1.1 frames a second each.
    let (_fitter, _view, url, port) = hertz_fitter_and_view("v9", &["--priority", "0"]);
    let (ws_url, _) = ws_and_host(&url);
    const BROWSERS: usize = 20;
    let rt = runtime();
    rt.block_on(async {
        // Each reader counts its frames and the curves (row numbers) they
        // carried, and acknowledges each frame as the page does.
        type Seen = std::sync::Arc<std::sync::Mutex<(u64, std::collections::BTreeSet<u64>)>>;
        let mut seen: Vec<Seen> = Vec::new();
        let mut tasks = Vec::new();
        for _ in 0..BROWSERS {
            let (reader, _) = tokio_tungstenite::connect_async(ws_url.as_str()).await.unwrap();
            let mine: Seen = Seen::default();
            seen.push(std::sync::Arc::clone(&mine));
            tasks.push(read_like_a_page(reader, move |text| {
                let frame: Value = serde_json::from_str(text).unwrap();
                let mut m = mine.lock().unwrap();
                m.0 += 1;
                for row in frame["rows"].as_array().into_iter().flatten() {
                    m.1.insert(row["n"].as_u64().unwrap());
                }
            }));
        }
        let client = connected(port, T).await;
        let fits = client.fits("*").await.unwrap();
        let p = cbor_publisher(&client, "afm9", T).await;
        let curves = map_curves(16, 10, 1000);
        // Frames counted from here: the first ones (hello, snapshot) are each
        // browser's own.
        tokio::time::sleep(Duration::from_millis(500)).await;
        let before: Vec<u64> = seen.iter().map(|s| s.lock().unwrap().0).collect();
        let t1 = Instant::now();
        let mut seq = 0;
        for (c, id) in &curves {
            for m in SegmentMsg::from_curve(c, "afm9", id, seq) {
                seq += 1;
                p.send(&m).await.unwrap();
            }
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
        let got = finals_per_curve(&fits, curves.len(), Wait::quiet(T)).await;
        assert_eq!(got.len(), curves.len(), "every curve got a final fit");
        // Every browser gets every curve's row.
        let t2 = Instant::now();
        while seen.iter().any(|s| s.lock().unwrap().1.len() < curves.len()) {
            assert!(t2.elapsed() < T, "a browser never got every curve");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let secs = t1.elapsed().as_secs_f64();
        let frames: Vec<u64> = seen
            .iter()
            .zip(&before)
            .map(|(s, b)| s.lock().unwrap().0 - b)
            .collect();
        let total: u64 = frames.iter().sum();
        // 20 browsers: one frame every other tick each, 10 a second; at
        // 40 curves a second every tick has a change, so each gets about
        // 10 a second (and far fewer than the 20 a lone browser gets).
        // Fewer when the view waits for a core (4.9 a second at SCHED_IDLE
        // with a build on both cores), but more than the status alone,
        // once a second.
        for &n in &frames {
            assert!(n as f64 <= 10.0 * secs + 3.0, "{n} frames in {secs:.1} s: {frames:?}");
            assert!(n as f64 >= 2.5 * secs, "{n} frames in {secs:.1} s: {frames:?}");
        }
        assert!(total as f64 <= 200.0 * secs + 60.0, "{total} frames in {secs:.1} s");
        let stats = get_json(&url, "/api/stats");
        assert_eq!(stats["stats"]["viewers_dropped"], json!(0), "{stats}");
        assert_eq!(stats["stats"]["frames_per_s_each"], json!(10.0), "{stats}");
        eprintln!(
            "view::budget: {BROWSERS} browsers, {} curves in {secs:.1} s, frames per browser {}-{} ({:.1}/s each), shared {}",
            curves.len(),
            frames.iter().min().unwrap(),
            frames.iter().max().unwrap(),
            total as f64 / BROWSERS as f64 / secs,
            stats["stats"]["frames_shared"]
        );
        for t in tasks {
            t.abort();
        }
        client.close().await;
    });
}

/// Clients cannot grow the fitter's process without bound through its
/// page (`serve --http`): at most `--max-viewers` browsers at a time, the
/// next refused with HTTP 503 and the reason (counted), a flood of them
/// refused without locking out the page's other routes, and a client that
/// sends a message larger than the page ever does is disconnected. Before
/// these limits, 1,000 WebSockets that never read took such a process
/// from 0.1 to 3.7 GB in 20 s.
#[test]
fn the_page_takes_at_most_max_viewers_and_a_flood_of_clients_does_not_grow_the_fitter() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::{Error as WsError, Message};
    let port = free_port();
    let cmd = Serve::on(port)
        .id("v9")
        .args(&["--no-log", "--workers", "2", "-m", "hertz_para"])
        .args(&["--http", "127.0.0.1:0", "--max-viewers", "3"])
        .command();
    let (fitter, url) = with_page(cmd);
    let pid = fitter.0.id();
    let rss_mb = || -> f64 {
        let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        s.lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
            .map_or(0.0, |kb| kb / 1024.0)
    };
    // Rows enough that a new browser's catch-up frames are large (2,048
    // rows each).
    let curves = map_curves(50, 50, 3000);
    stream(port, "afm9", &curves, 1);
    let (ws_url, host) = ws_and_host(&url);
    let rss_before = rss_mb();
    let rt = runtime();
    rt.block_on(async {
        // Three that never read (tiny receive buffers), in every seat.
        let mut seated = Vec::new();
        for _ in 0..3 {
            let sock = tokio::net::TcpSocket::new_v4().unwrap();
            sock.set_recv_buffer_size(4096).unwrap();
            let tcp = sock.connect(host.parse().unwrap()).await.unwrap();
            let (ws, _) = tokio_tungstenite::client_async(ws_url.as_str(), tcp).await.unwrap();
            seated.push(ws);
        }
        let seated_at = Instant::now();
        // The fourth is refused, with the reason.
        match tokio_tungstenite::connect_async(ws_url.as_str()).await {
            Err(WsError::Http(resp)) => {
                assert_eq!(resp.status().as_u16(), 503);
                let body = String::from_utf8_lossy(resp.body().as_deref().unwrap_or_default()).to_string();
                assert!(
                    body.contains("refused: the most browsers this server takes at a time (3)") && body.contains("--max-viewers"),
                    "{body}"
                );
            }
            other => panic!("a fourth browser was not refused: {:?}", other.map(|(_, r)| r.status())),
        }
        // A flood of 300 more: none served, and the page's other routes
        // still answer while it lasts (refused connections are closed).
        // Each is refused with 503 and the reason; or, where the box is
        // so busy that the handshakes queue up, closed unanswered by the
        // listener (a connection never answered for a second is closed
        // to make room when every TCP place is taken, the defence against
        // clients that never finish a request). The three seated never
        // read: once they have been so for the stall limit (5 s) they are
        // dropped, or closed to make room, as any stalled browser is; on a
        // slow box that can happen before the flood is through, and a
        // flood client then takes the seat one of them freed.
        let flood: Vec<_> = (0..300)
            .map(|_| tokio::spawn(tokio_tungstenite::connect_async(ws_url.clone())))
            .collect();
        let (mut refused, mut closed_unanswered) = (0usize, 0usize);
        let (mut seated_in_freed, mut other) = (Vec::new(), Vec::new());
        for f in flood {
            match f.await.unwrap() {
                Err(WsError::Http(r)) if r.status().as_u16() == 503 => refused += 1,
                Err(WsError::Protocol(_) | WsError::Io(_) | WsError::ConnectionClosed) => {
                    closed_unanswered += 1
                }
                // Kept open until the flood is through, so that it frees
                // no seat for the rest of the flood.
                Ok((ws, _)) => seated_in_freed.push(ws),
                Err(e) => other.push(e.to_string()),
            }
        }
        let seated_in_freed_n = seated_in_freed.len();
        assert!(other.is_empty(), "flood clients neither refused nor seated: {other:?}");
        // Seats free only as stalled clients are dropped, each after 5 s
        // of reading nothing (the flood's own seated ones too: they do not
        // read either): at most three per 5 s since the first were seated.
        let frees = 3 * (1 + (seated_at.elapsed().as_secs_f64() / 5.0).floor() as usize);
        assert!(
            seated_in_freed_n <= frees,
            "{seated_in_freed_n} of the flood got a seat in {:.1} s: more than stalled ones freed",
            seated_at.elapsed().as_secs_f64()
        );
        assert!(refused > 0, "none of the flood was told why it was refused");
        if refused < 300 {
            eprintln!(
                "view::flood (a busy box): {refused} refused with 503, {closed_unanswered} closed \
                 unanswered, {seated_in_freed_n} seated where a stalled browser was dropped"
            );
        }
        let stats = tokio::task::spawn_blocking({
            let url = url.clone();
            move || get_json(&url, "/api/stats")
        })
        .await
        .unwrap();
        assert_eq!(stats["max_viewers"], json!(3), "{stats}");
        assert_eq!(stats["viewers_refused"], json!(1 + refused), "{stats}");
        let connected = stats["stats"]["viewers_connected"].as_u64().unwrap();
        // All three still seated, unless they had been stalled for the
        // limit (5 s) by now.
        if seated_at.elapsed() < Duration::from_secs(4) {
            assert_eq!(connected, 3, "{stats}");
        }
        assert!(connected <= 3, "{stats}");
        drop(seated_in_freed);
        let rss_after = rss_mb();
        eprintln!("view::flood: the fitter's RSS {rss_before:.0} MB before the clients, {rss_after:.0} MB with stalled clients seated and {} refused", 1 + refused);
        assert!(
            rss_after - rss_before < 300.0,
            "the fitter grew from {rss_before:.0} to {rss_after:.0} MB"
        );
        // A seat freed is taken again; a client sending 100 KiB in one
        // message (the page sends only "ack") is disconnected.
        drop(seated.pop());
        let t0 = Instant::now();
        let mut big = loop {
            match tokio_tungstenite::connect_async(ws_url.as_str()).await {
                Ok((ws, _)) => break ws,
                Err(_) => {
                    assert!(t0.elapsed() < T, "the freed seat was never taken again");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        };
        big.send(Message::Text("a".repeat(100 * 1024).into())).await.unwrap();
        let closed = tokio::time::timeout(T, async {
            loop {
                match big.next().await {
                    None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                    Some(Ok(_)) => {}
                }
            }
        })
        .await;
        assert!(closed.is_ok(), "a client that sent 100 KiB was not disconnected");
        let t0 = Instant::now();
        loop {
            let s = tokio::task::spawn_blocking({
                let url = url.clone();
                move || get_json(&url, "/api/stats")
            })
            .await
            .unwrap();
            // The two seated left (fewer, if they were dropped as stalled).
            if s["stats"]["viewers_connected"].as_u64().unwrap() <= 2 {
                break;
            }
            assert!(t0.elapsed() < T, "the oversized client kept its seat: {s}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        drop(seated);
    });
}

/// A page opened while every seat is taken says it was refused and why,
/// and connects by itself when a seat frees.
#[test]
fn a_page_past_max_viewers_says_it_was_refused_and_connects_when_a_seat_frees() {
    let Some(mut b) = Browser::start("a_page_past_max_viewers_says_it_was_refused") else {
        return;
    };
    let port = free_port();
    let cmd = Serve::on(port)
        .id("v10")
        .args(&["--no-log", "--http", "127.0.0.1:0", "--max-viewers", "1"])
        .command();
    let (_fitter, url) = with_page(cmd);
    let (ws_url, _) = ws_and_host(&url);
    let rt = runtime();
    let seat = rt.block_on(async {
        let (ws, _) = tokio_tungstenite::connect_async(ws_url.as_str())
            .await
            .unwrap();
        ws
    });
    b.cmd(json!({ "goto": url })).unwrap();
    let shown = b.wait(
        "document.querySelector('#conn').dataset.state === 'refused' && document.querySelector('#conn').textContent",
        "the page says it was refused",
    );
    let shown = shown.as_str().unwrap_or_default().to_string();
    assert!(
        shown.contains("serves 1 browser at a time") && shown.contains("--max-viewers"),
        "{shown}"
    );
    drop(seat);
    b.wait(
        "document.querySelector('#conn').dataset.state === 'connected'",
        "the page connects once the seat is free",
    );
    b.finish();
}

/// `afmfit view FILE...` fits the files through the pipeline and serves
/// them: every curve's fits equal the batch pipeline's (checked over the
/// JSON routes, no browser needed).
#[test]
fn files_are_fitted_and_served() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let files: Vec<PathBuf> = [
        "examples/data/synth_001.csv",
        "examples/data/synth_002.csv",
        "tests/data/fmt-jpk-fd_spot3-0192.jpk-force",
    ]
    .iter()
    .map(|f| root.join(f))
    .collect();
    let mut args: Vec<&str> = files.iter().map(|p| p.to_str().unwrap()).collect();
    args.extend(["--http", "127.0.0.1:0"]);
    let (_view, url) = view(&args);
    let t0 = Instant::now();
    while get_json(&url, "/api/stats")["version"].as_u64() < Some(3 * 4) {
        assert!(t0.elapsed() < T, "the files were not fitted");
        std::thread::sleep(Duration::from_millis(100));
    }
    let opts = afmfit::daemon::ServeConfig::default().pipeline;
    for (n, path) in files.iter().enumerate() {
        let curve = afmfit::formats::read_path(path, &Default::default())
            .unwrap()
            .remove(0);
        let want: Vec<afmfit::fit::FitRow> = afmfit::pipeline::run_curve(&curve, &opts)
            .iter()
            .map(Into::into)
            .collect();
        let got = get_json(&url, &format!("/api/curve?n={n}"));
        assert_eq!(got["curve_id"], json!(format!("{}#0", curve.source)));
        for w in &want {
            let f = got["fits"]
                .as_array()
                .unwrap()
                .iter()
                .find(|f| f["model"] == json!(w.model))
                .unwrap_or_else(|| panic!("{got}"));
            for (key, v) in [
                ("Eapp_Pa", w.Eapp_Pa),
                ("eta_Pa_s", w.eta_Pa_s),
                ("E_Pa", w.E_Pa),
            ] {
                assert_eq!(f[key].as_f64(), v, "{} {} {key}", curve.source, w.model);
            }
        }
        let fitted = got["fitted"].as_array().unwrap();
        assert_eq!(fitted.len(), want.len(), "a fitted curve per model");
    }
}

/// `afmfit serve --http` serves the page from the fitter's process: the
/// URL is printed first and the page's view sees its own fitter.
#[test]
fn serve_http_serves_the_page_beside_the_fitter() {
    let port = free_port();
    let cmd = Serve::on(port)
        .id("v5")
        .args(&["--no-log", "--http", "127.0.0.1:0"])
        .command();
    let (fitter, url) = with_page(cmd);
    let t0 = Instant::now();
    while get_json(&url, "/api/stats")["fitters_alive"] != json!(["v5"]) {
        assert!(t0.elapsed() < T, "the view never saw its fitter");
        std::thread::sleep(Duration::from_millis(100));
    }
    let (code, cfg) = http(&url, "GET", "/api/config", None);
    assert_eq!(code, 200);
    assert_eq!(cfg["fitter"], json!("v5"));
    assert_eq!(cfg["editable"], json!(false));
    let _ = fitter.term();
}

/// Beside a fitter, the page's and the Foxglove server's threads (their
/// runtime, the feed, the fan-out) run at `--view-priority` (SCHED_IDLE by
/// default, or a nice value) and every other thread of the process
/// (fitting, intake, publish, zenoh's) keeps the fitter's priority:
/// viewers never take a core a fit wants.
#[cfg(target_os = "linux")]
#[test]
fn the_view_beside_a_fitter_runs_at_a_lower_priority() {
    // (nice, policy) of a thread: fields 19 and 41 of /proc/PID/task/TID/stat.
    const SCHED_OTHER: i64 = 0;
    const SCHED_IDLE: i64 = 5;
    for (flag, want_view) in [(None, (0, SCHED_IDLE)), (Some("12"), (12, SCHED_OTHER))] {
        let port = free_port();
        let mut args = vec![
            "--no-log",
            "--http",
            "127.0.0.1:0",
            "--foxglove",
            "127.0.0.1:0",
        ];
        if let Some(p) = flag {
            args.extend(["--view-priority", p]);
        }
        let cmd = Serve::on(port).id("v6").args(&args).command();
        let (fitter, url) = with_page(cmd);
        // The feed and zenoh's threads are up once the view has seen its fitter.
        let t0 = Instant::now();
        while get_json(&url, "/api/stats")["fitters_alive"] != json!(["v6"]) {
            assert!(t0.elapsed() < T, "the view never saw its fitter");
            std::thread::sleep(Duration::from_millis(100));
        }
        let pid = fitter.0.id();
        let threads_now = || -> Vec<(String, (i64, i64))> {
            let mut threads = Vec::new();
            for t in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
                let Ok(stat) = std::fs::read_to_string(t.unwrap().path().join("stat")) else {
                    continue; // a thread that just ended
                };
                let (open, close) = (stat.find('(').unwrap(), stat.rfind(')').unwrap());
                let name = stat[open + 1..close].to_string();
                // After "pid (comm) " comes field 3 (the state).
                let f: Vec<&str> = stat[close + 2..].split(' ').collect();
                threads.push((
                    name,
                    (f[19 - 3].parse().unwrap(), f[41 - 3].parse().unwrap()),
                ));
            }
            threads
        };
        // The Foxglove server starts after the page's URL is printed.
        let mut threads = threads_now();
        while !threads.iter().any(|(n, _)| n == "afmfit-foxglove") {
            assert!(t0.elapsed() < T, "no Foxglove fan-out thread: {threads:?}");
            std::thread::sleep(Duration::from_millis(100));
            threads = threads_now();
        }
        let view = |n: &str| n.starts_with("afmfit-view") || n.starts_with("afmfit-foxglo");
        assert!(
            threads
                .iter()
                .any(|(n, _)| n.starts_with("afmfit-view-fee")),
            "the feed thread: {threads:?}"
        );
        assert!(
            threads.iter().any(|(n, _)| n.starts_with("afmfit-fit-")),
            "{threads:?}"
        );
        for (n, got) in &threads {
            let want = if view(n) { want_view } else { (0, SCHED_OTHER) };
            assert_eq!(
                *got, want,
                "{flag:?}: thread {n} (nice, policy): {threads:?}"
            );
        }
        let _ = fitter.term();
    }
}

/// The page stays responsive with a 256 × 256 map: 60,000 curves arrive
/// at once (as a reconnect's snapshot would bring them), then 2,000
/// curves/s for 3 s (100 per frame at 20 frames/s). Frames are fed into
/// the page's own frame handler; the time to apply each frame and the time
/// of each redraw are measured in Chromium (Performance API). Prints the
/// 95th percentiles for the record (BENCHMARKS.md has the figures; speed
/// is measured there, not asserted here: under a loaded machine the
/// redraw p95 went from 24–39 ms to 277 ms). Checked: every curve reaches
/// the map, the page keeps redrawing, and no frame fails to apply.
#[test]
fn a_256_by_256_map_fills_while_2000_curves_per_s_arrive() {
    let Some(mut b) = Browser::start("a_256_by_256_map_fills_while_2000_curves_per_s_arrive")
    else {
        return;
    };
    let empty = tempfile::tempdir().unwrap();
    let (_view, url) = view(&[empty.path().to_str().unwrap(), "--http", "127.0.0.1:0"]);
    b.cmd(json!({ "goto": url })).unwrap();
    b.wait(
        "document.querySelector('#conn').dataset.state === 'connected'",
        "the page",
    );
    let js = r#"(async () => {
      const A = window.afmView;
      A.applyFrame({ session: "perf", maps: [{ instrument: "perf", source: "256x256" }] });
      let n = 0;
      const rows = (k) => { const out = []; for (let j = 0; j < k; j++, n++) { const i = n % 65536;
        out.push({ n, map: 0, index: i, id: "p" + n, grid: [i % 256, Math.floor(i / 256)], t_ms: Date.now(),
          fits: { kvm: { stage: "final", status: "ok", flagged: false, Eapp_Pa: 1000 + ((n * 7919) % 5000),
            Eu_Pa: 2000, eta_Pa_s: 1, contact_point_m: 1e-6, r2: 0.99 } } }); } return out; };
      for (let k = 0; k < 60000; k += 8192) A.applyFrame({ rows: rows(Math.min(8192, 60000 - k)) });
      await new Promise((r) => setTimeout(r, 500));
      A.frameTimes.length = 0;
      const apply = [];
      const t0 = performance.now();
      while (performance.now() - t0 < 3000) {
        const t = performance.now();
        A.applyFrame({ rows: rows(100) });
        apply.push(performance.now() - t);
        await new Promise((r) => setTimeout(r, 50));
      }
      const p95 = (v) => { const s = v.slice().sort((a, b) => a - b); return s[Math.floor(0.95 * (s.length - 1))] || 0; };
      return { map_p95_ms: p95(A.drawTimes.map.slice(-20)), history_p95_ms: p95(A.drawTimes.history.slice(-20)), draw_p95_ms: p95(A.frameTimes), draws: A.frameTimes.length, apply_p95_ms: p95(apply), frames: apply.length,
        filled: Number(document.querySelector('#map-info').dataset.filled) };
    })()"#;
    let r = b.eval(js);
    eprintln!("view::a_256_by_256_map: {r}");
    assert!(r["filled"].as_u64().unwrap() >= 60_000, "{r}");
    // The page redrew while frames arrived, and applied every frame.
    assert!(r["draws"].as_u64().unwrap() > 0, "{r}");
    assert!(r["frames"].as_u64().unwrap() >= 20, "{r}");
    b.finish();
}

/// Over mutual TLS with the access control of
/// `examples/zenoh/tls-acl.json5`, `afmfit view --zenoh-config
/// examples/zenoh/viewer-tls.json5` (the `viewer` certificate) sees the
/// fitter and every fit an instrument's curves give; reading the
/// configuration is refused to it, with the reason shown.
#[test]
fn the_tls_viewer_role_sees_the_fits() {
    use super::access::{fitter_config, json_path, make_certificates, peer_config};
    let certs = tempfile::tempdir().unwrap();
    make_certificates(certs.path(), &["instrument-a", "viewer"]);
    let logs = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    let daemon = rt
        .block_on(afmfit::daemon::Daemon::start(fitter_config(
            certs.path(),
            port,
            logs.path(),
        )))
        .unwrap();
    let example = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/zenoh/viewer-tls.json5");
    let tls = "transport/link/tls";
    let sets: Vec<String> = [
        ("root_ca_certificate", "ca.pem"),
        ("connect_certificate", "viewer.pem"),
        ("connect_private_key", "viewer-key.pem"),
    ]
    .iter()
    .map(|(k, f)| format!("{tls}/{k}={}", json_path(certs.path(), f)))
    .collect();
    let ep = format!("tls/127.0.0.1:{port}");
    let mut args = vec![
        "--zenoh-config",
        example.to_str().unwrap(),
        "--connect",
        &ep,
        "--http",
        "127.0.0.1:0",
    ];
    for s in &sets {
        args.extend(["--zenoh-set", s.as_str()]);
    }
    let (_view, url) = view(&args);
    let t0 = Instant::now();
    while get_json(&url, "/api/stats")["fitters_alive"] != json!(["acl"]) {
        assert!(t0.elapsed() < T, "the viewer never saw the fitter");
        std::thread::sleep(Duration::from_millis(100));
    }
    let curves = map_curves(2, 2, 500);
    rt.block_on(async {
        let inst = afmfit::daemon::client::Client::open(
            peer_config(certs.path(), port, Some("instrument-a")),
            "afm",
        )
        .await
        .unwrap();
        let p = cbor_publisher(&inst, "instrument-a", T).await;
        let mut seq = 0;
        for (c, id) in &curves {
            for m in SegmentMsg::from_curve(c, "instrument-a", id, seq) {
                seq += 1;
                p.send(&m).await.unwrap();
            }
        }
        inst.close().await;
    });
    let t0 = Instant::now();
    loop {
        let finals: usize = (0..curves.len())
            .map(|n| get_json(&url, &format!("/api/curve?n={n}")))
            .filter(|c| {
                c["fits"].as_array().is_some_and(|f| {
                    f.len() == 2
                        && f.iter()
                            .all(|f| f["stage"] == json!("final") && f["status"] == json!("ok"))
                })
            })
            .count();
        if finals == curves.len() {
            break;
        }
        assert!(
            t0.elapsed() < T,
            "{finals} of {} curves with final fits",
            curves.len()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let (code, refusal) = http(&url, "GET", "/api/config", None);
    assert_ne!(
        code, 200,
        "the viewer may not read the configuration: {refusal}"
    );
    assert!(
        refusal["reason"].as_str().unwrap().contains("acl"),
        "{refusal}"
    );
    rt.block_on(daemon.stop()).unwrap();
}

/// The page's frame-time probes for the map benchmarks: every interval
/// between animation frames, long tasks, and each WebSocket message's
/// handling time and size (wrapping the page's `socket` handler).
const FRAME_PROBES: &str = "(() => { const B = window.__bench = { raf: [], long: [] }; let last = performance.now(); \
     const f = (t) => { B.raf.push(t - last); last = t; if (!B.stop) requestAnimationFrame(f); }; \
     requestAnimationFrame(f); \
     try { new PerformanceObserver((l) => { for (const e of l.getEntries()) B.long.push(e.duration); }) \
       .observe({ type: 'longtask' }); } catch (e) {} \
     afmView.frameTimes.length = 0; afmView.drawTimes.map.length = 0; afmView.drawTimes.history.length = 0; \
     B.msg = []; B.bytes = []; B.rows = []; \
     const ws = socket, on = ws.onmessage; \
     ws.onmessage = (ev) => { const t = performance.now(); on(ev); B.msg.push(performance.now() - t); \
       B.bytes.push(ev.data.length); }; \
     return true; })()";

/// What [`FRAME_PROBES`] measured, as JSON (ms, kB, pixels).
const FRAME_REPORT: &str = "(() => { const B = window.__bench; B.stop = true; \
     const q = (v, p) => { const s = v.slice().sort((a, b) => a - b); return s.length ? Math.round(10 * s[Math.min(s.length - 1, Math.floor(p * s.length))]) / 10 : null; }; \
     const i = document.querySelector('#map-info').dataset; \
     return { frames: B.raf.length, frame_p50_ms: q(B.raf, 0.5), frame_p95_ms: q(B.raf, 0.95), frame_max_ms: q(B.raf, 1), \
       work_p50_ms: q(afmView.frameTimes, 0.5), work_p95_ms: q(afmView.frameTimes, 0.95), \
       map_draws: afmView.drawTimes.map.length, map_p95_ms: q(afmView.drawTimes.map, 0.95), \
       history_draws: afmView.drawTimes.history.length, history_p95_ms: q(afmView.drawTimes.history, 0.95), \
       long_tasks: B.long.length, long_task_ms: Math.round(B.long.reduce((a, b) => a + b, 0)), \
       messages: B.msg.length, message_p50_ms: q(B.msg, 0.5), message_p95_ms: q(B.msg, 0.95), message_max_ms: q(B.msg, 1), \
       message_ms: Math.round(B.msg.reduce((a, b) => a + b, 0)), message_kb_p50: q(B.bytes, 0.5) / 1000, message_kb_p95: q(B.bytes, 0.95) / 1000, \
       filled: Number(i.filled), width: Number(i.width), height: Number(i.height) }; })()";

/// The map benchmarks' size and rate: `AFMFIT_BENCH_MAP_SIDE` (default
/// 256) and `AFMFIT_BENCH_MAP_RATE` (curves/s, default 2,000).
fn map_bench_size() -> (u32, f64) {
    let env = |k: &str, d: f64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    (
        env("AFMFIT_BENCH_MAP_SIDE", 256.0) as u32,
        env("AFMFIT_BENCH_MAP_RATE", 2000.0),
    )
}

/// 512 distinct synthetic curves, made before a map benchmark runs and
/// sent in turn under the map's grid positions, as the replay's synth:N
/// does: synthesising each curve as it was sent competed with the fitter
/// and the page for the same two cores.
fn map_bench_curves() -> Vec<Curve> {
    (0..512u64)
        .map(|i| {
            let seed = 50_000 + i;
            afmfit::synth::synthesize(&afmfit::synth::SynthParams::varied(seed), seed)
        })
        .collect()
}

/// `AFMFIT_BENCH_TRACE=trace` or `=profile` starts the page's main
/// thread's trace (long tasks and their parts) or profile (self time per
/// function); returns the kind, to stop it with [`map_bench_trace_stop`].
fn map_bench_trace_start(b: &mut Browser) -> Option<String> {
    let trace = std::env::var("AFMFIT_BENCH_TRACE").ok();
    if let Some(kind) = &trace {
        b.cmd(json!({ kind.as_str(): "start" })).unwrap();
    }
    trace
}

/// Stops and prints what [`map_bench_trace_start`] started.
fn map_bench_trace_stop(b: &mut Browser, trace: Option<String>) {
    if let Some(kind) = &trace {
        let t = b.cmd(json!({ kind.as_str(): "stop" })).unwrap();
        eprintln!("view::map_frame_times {kind}: {t:#}");
    }
}

/// Waits, when it is more than 2 ms ahead, until `sent` curves are due
/// at `rate` curves/s from `t0`: the map benchmarks' pacing.
async fn pace_curves(t0: Instant, sent: f64, rate: f64) {
    let ahead = sent / rate - t0.elapsed().as_secs_f64();
    if ahead > 0.002 {
        tokio::time::sleep(Duration::from_secs_f64(ahead)).await;
    }
}

/// Benchmark, ignored by default: the page's frame times while a real
/// fitter's map fills on the same cores. `afmfit serve --http` (its log
/// on, a worker per core) gets a SIDE × SIDE map of synthetic curves at
/// RATE curves/s ([`map_bench_size`]), 512 distinct ones in turn; the
/// page is open in headless Chromium throughout. Printed, from the
/// Performance API: the intervals between animation frames (p50, p95,
/// max: what a person sees as responsiveness), the page's own work per
/// frame, the map's and the history's redraws (p95), long tasks, and the
/// pixels filled and curves shed. Run with
/// `cargo test --release --test tests view::map_frame_times_with_a_real_fitter -- --ignored --nocapture`.
#[test]
#[ignore = "benchmark: prints the page's frame times; run with --ignored --nocapture"]
fn map_frame_times_with_a_real_fitter() {
    let Some(mut b) = Browser::start("map_frame_times_with_a_real_fitter") else {
        return;
    };
    let (side, rate) = map_bench_size();
    let logs = tempfile::tempdir().unwrap();
    let port = free_port();
    let cmd = Serve::on(port)
        .id("vb")
        .log_dir(logs.path())
        .args(&["--http", "127.0.0.1:0"])
        .command();
    let (_fitter, url) = with_page(cmd);
    b.cmd(json!({ "goto": url })).unwrap();
    b.wait(
        "document.querySelector('#conn').dataset.state === 'connected' && \
         document.querySelector('#fitter-state').dataset.state === 'up'",
        "the page and its fitter",
    );
    b.eval(FRAME_PROBES);
    let distinct = map_bench_curves();
    let trace = map_bench_trace_start(&mut b);
    let rt = runtime();
    let (sent_s, status) = rt.block_on(async {
        let client = connected(port, T).await;
        let p = cbor_publisher(&client, "bench", T).await;
        let t0 = Instant::now();
        let mut seq = 0;
        for k in 0..side * side {
            let (x, y) = (k % side, k / side);
            let mut c = distinct[k as usize % distinct.len()].clone();
            c.source = "bench-map".into();
            c.index = k as usize;
            c.meta.grid_index = Some((x, y));
            for m in SegmentMsg::from_curve(&c, "bench", &format!("b-x{x}-y{y}"), seq) {
                seq += 1;
                p.send(&m).await.unwrap();
            }
            pace_curves(t0, f64::from(k + 1), rate).await;
        }
        let sent_s = t0.elapsed().as_secs_f64();
        // The last fits and frames.
        tokio::time::sleep(Duration::from_secs(2)).await;
        let status = client.status("vb").await.unwrap();
        client.close().await;
        (sent_s, status)
    });
    map_bench_trace_stop(&mut b, trace);
    let r = b.eval(FRAME_REPORT);
    eprintln!(
        "view::map_frame_times: {side} x {side} curves at {rate} curves/s (sent in {sent_s:.1} s, \
         {:.0} curves/s), fitter: {} curves, {} shed, {:.0} fits/s, latency p99 {:.1} ms; page: {r}",
        f64::from(side * side) / sent_s,
        status.counters.curves_completed,
        status.counters.curves_shed,
        status.fits_per_s,
        status.latency.p99_ms,
    );
    assert!(r["frames"].as_u64().unwrap() > 0, "{r}");
    assert!(r["filled"].as_u64().unwrap() > 0, "{r}");
}

/// Benchmark, ignored by default: the same map filling in the page, with
/// the fitter on another machine, the set-up where the person at the
/// instrument runs `afmfit view --connect` on their own computer. This box
/// has no second machine, so the fitter's work is done before: a real
/// `afmfit serve` fits the 512 distinct curves of [`map_bench_curves`]
/// and this test keeps every fit and fitted-curve message it published,
/// then stops it. Then `afmfit view --connect` (its own process, a zenoh
/// client of this test's session, as it would be of a remote fitter's)
/// serves the page in headless Chromium, and this test publishes those
/// messages, the same JSON with only the curve's identity changed (id,
/// index, grid position), for SIDE × SIDE grid curves at RATE curves/s
/// ([`map_bench_size`]): what the view would receive from a fitter
/// elsewhere keeping up with that rate. Printed: the same page figures
/// as [`map_frame_times_with_a_real_fitter`]. Run with
/// `cargo test --release --test tests view::map_frame_times_with_the_fitter_elsewhere -- --ignored --nocapture`.
#[test]
#[ignore = "benchmark: prints the page's frame times; run with --ignored --nocapture"]
fn map_frame_times_with_the_fitter_elsewhere() {
    let Some(mut b) = Browser::start("map_frame_times_with_the_fitter_elsewhere") else {
        return;
    };
    let (side, rate) = map_bench_size();
    let distinct = map_bench_curves();
    let rt = runtime();
    // 1. The fitter's messages for the distinct curves, as published.
    let logs = tempfile::tempdir().unwrap();
    let port = free_port();
    let mut fitter = Serve::on(port).id("vb").log_dir(logs.path()).spawn();
    let captured: Vec<Vec<(String, Value)>> = rt.block_on(async {
        let client = connected(port, T).await;
        // (key, payload) of every message, in the order received.
        type Published = Vec<(String, Vec<u8>)>;
        let got: std::sync::Arc<std::sync::Mutex<Published>> = Default::default();
        let sink = std::sync::Arc::clone(&got);
        let _sub = client
            .session()
            .declare_subscriber("afm/bench/*/*")
            .callback(move |s| {
                sink.lock().unwrap().push((
                    s.key_expr().as_str().to_string(),
                    s.payload().to_bytes().into_owned(),
                ));
            })
            .await
            .unwrap();
        let models = client.configure("vb", "").await.unwrap()["fits"]
            .as_array()
            .unwrap()
            .len();
        let fits = client.fits("bench").await.unwrap();
        let p = cbor_publisher(&client, "bench", T).await;
        let mut seq = 0;
        for (i, c) in distinct.iter().enumerate() {
            for m in SegmentMsg::from_curve(c, "bench", &format!("d{i}"), seq) {
                seq += 1;
                p.send(&m).await.unwrap();
            }
        }
        let want = distinct.len() * models;
        let finals = collect_finals(&fits, want, Wait::within(T)).await.finals;
        assert_eq!(finals.len(), want, "final fits of the distinct curves");
        // Fitted curves are published after their fits.
        tokio::time::sleep(Duration::from_millis(500)).await;
        client.close().await;
        let mut by_curve: Vec<Vec<(String, Value)>> = vec![Vec::new(); distinct.len()];
        for (key, bytes) in got.lock().unwrap().drain(..) {
            let v: Value = serde_json::from_slice(&bytes).unwrap();
            let i: usize = v["curve_id"].as_str().unwrap()[1..].parse().unwrap();
            by_curve[i].push((key, v));
        }
        by_curve
    });
    fitter.kill();
    let keys: Vec<String> = {
        let mut k: Vec<String> = captured.iter().flatten().map(|(k, _)| k.clone()).collect();
        k.sort();
        k.dedup();
        k
    };
    // 2. Every grid curve's messages, made before the run.
    let mut bytes_total = 0usize;
    let outgoing: Vec<Vec<(usize, Vec<u8>)>> = (0..side * side)
        .map(|k| {
            let (x, y) = (k % side, k / side);
            captured[k as usize % captured.len()]
                .iter()
                .map(|(key, v)| {
                    let mut v = v.clone();
                    v["curve_id"] = json!(format!("b-x{x}-y{y}"));
                    v["curve_index"] = json!(k);
                    if v.get("grid_index").is_some() || key.contains("/fits/") {
                        v["grid_index"] = json!([x, y]);
                    }
                    if v.get("source").is_some() {
                        v["source"] = json!("bench-map");
                    }
                    let bytes = serde_json::to_vec(&v).unwrap();
                    bytes_total += bytes.len();
                    (keys.binary_search(key).unwrap(), bytes)
                })
                .collect()
        })
        .collect();
    let messages: usize = outgoing.iter().map(Vec::len).sum();
    // 3. The view, a client of this test's session as of a remote fitter.
    let port2 = free_port();
    let (sent_s, r) = rt.block_on(async {
        let mut config = zenoh::Config::default();
        for (k, v) in [
            ("mode", "\"peer\"".to_string()),
            ("listen/endpoints", format!("[\"tcp/127.0.0.1:{port2}\"]")),
            ("connect/endpoints", "[]".to_string()),
            ("scouting/multicast/enabled", "false".to_string()),
        ] {
            config.insert_json5(k, &v).unwrap();
        }
        let session = zenoh::open(config).await.unwrap();
        let (_view, url) = view(&[
            "--connect",
            &format!("tcp/127.0.0.1:{port2}"),
            "--http",
            "127.0.0.1:0",
        ]);
        b.cmd(json!({ "goto": url })).unwrap();
        b.wait(
            "document.querySelector('#conn').dataset.state === 'connected'",
            "the page",
        );
        let mut publishers = Vec::new();
        for key in &keys {
            let p = session
                .declare_publisher(key.clone())
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .express(true)
                .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                .await
                .unwrap();
            let t0 = Instant::now();
            while !p.matching_status().await.unwrap().matching() {
                assert!(t0.elapsed() < T, "the view does not subscribe to {key}");
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            publishers.push(p);
        }
        b.eval(FRAME_PROBES);
        let trace = map_bench_trace_start(&mut b);
        let t0 = Instant::now();
        for (k, msgs) in outgoing.into_iter().enumerate() {
            for (key, bytes) in msgs {
                publishers[key].put(bytes).await.unwrap();
            }
            pace_curves(t0, (k + 1) as f64, rate).await;
        }
        let sent_s = t0.elapsed().as_secs_f64();
        tokio::time::sleep(Duration::from_secs(2)).await;
        map_bench_trace_stop(&mut b, trace);
        let r = b.eval(FRAME_REPORT);
        let _ = session.close().await;
        (sent_s, r)
    });
    eprintln!(
        "view::map_frame_times (fitter elsewhere): {side} x {side} curves at {rate} curves/s \
         (sent in {sent_s:.1} s, {:.0} curves/s; {messages} messages, {:.0} MB, from {} fitted \
         curves); page: {r}",
        f64::from(side * side) / sent_s,
        bytes_total as f64 / 1e6,
        captured.len(),
    );
    assert!(r["frames"].as_u64().unwrap() > 0, "{r}");
    // A distinct curve whose fit has no value on the map leaves its
    // repeats empty (1 of the 512 here).
    assert!(
        r["filled"].as_u64().unwrap() >= u64::from(side * side) * 99 / 100,
        "{r}"
    );
}
