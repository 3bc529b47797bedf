// The page's frame times while a SIDE × SIDE map fills at RATE curves/s,
// without building afmfit: a tiny node server serves the page's assets from
// one or more folders and feeds each page over a WebSocket frames shaped
// like `afmfit view`'s (src/view/conn.rs: ≤ 20 frames/s to one page, each with the rows
// of the curves changed since the last one, the latest curve in full, the
// fitters once a second; no new frame while 8 are unacknowledged). Each
// curve arrives first with its approach-stage fits and, a frame later for
// half of them, with its final fits (so rows are also re-sent, as when the
// retract comes a frame after the approach); about 1 curve in 500 comes
// with a failing fit's event. Headless Chromium opens each
// folder's page in turn and the Performance API gives the intervals between
// animation frames, the page's own work per frame (afmView.frameTimes), the
// map's and the history's redraws and the long tasks. For comparing two
// versions of assets/view in the same run on the same machine; the real
// figure is `view::map_frame_times_with_a_real_fitter` (tests/view.rs).
//
//   node map_bench.js [--side 256] [--rate 2000] [--burn N] [--throttle N] [--profile] [--trace] [--eval JS] [--shot DIR] LABEL=ASSETS_DIR...
//
// Prints one JSON line per folder. With --shot, a screenshot of each
// filled page (DIR/LABEL.png) and of its map canvas (DIR/LABEL-map.png).
// --burn N runs N busy threads throughout (the fitter's load, roughly: on a
// 2-core box the real fitter at 2,000 curves/s takes most of both cores);
// --throttle N slows the page's CPU N times (DevTools' CPU throttling), the
// steadier way to stand for a loaded or slower machine.
// Also printed: the page's WebSocket message handling (p50/p95) and the CPU
// seconds Chromium used. --profile adds the page's JavaScript self time per
// function, --trace the main thread's time per kind of work and what each
// long task was made of, --eval JS a value computed in the filled page.
"use strict";
const http = require("http");
const crypto = require("crypto");
const fs = require("fs");
const os = require("os");
const path = require("path");
const { chromium } = require("playwright-core");
const { startTrace, startProfile } = require("./cdp_trace");

const args = process.argv.slice(2);
const opt = (name, d) => { const i = args.indexOf(name); if (i < 0) return d; const v = args[i + 1]; args.splice(i, 2); return v; };
const SIDE = Number(opt("--side", 256));
const RATE = Number(opt("--rate", 2000));
const SHOT = opt("--shot", null);
// Busy threads beside the page, as the fitter at its capacity on a small box.
const BURN = Number(opt("--burn", 0));
// Chromium's CPU throttling (DevTools' "N× slowdown") for the page.
const THROTTLE = Number(opt("--throttle", 1));
// A CPU profile of the page while the map fills: self time per function, top 25.
const PROFILE = args.includes("--profile") ? (args.splice(args.indexOf("--profile"), 1), true) : false;
// A trace of the page's main thread: time per kind of work (script,
// layout, paint...), top level events only.
// JavaScript evaluated in each page after the fill (its value printed), e.g.
// to time one redraw: --eval "(() => { const t = performance.now(); afmView.drawMap(); return performance.now() - t; })()"
const EVAL = opt("--eval", null);
const TRACE = args.includes("--trace") ? (args.splice(args.indexOf("--trace"), 1), true) : false;
const sites = args.map((a) => { const [label, dir] = a.split("="); return { label, dir }; });
if (!sites.length || sites.some((s) => !s.dir) || args.includes("--help")) {
  console.error("usage: node map_bench.js [--side 256] [--rate 2000] [--burn N] [--throttle N] [--profile] [--trace] [--eval JS] [--shot DIR] LABEL=ASSETS_DIR...");
  process.exit(2);
}

// ------------------------------------------------------------ frames
const MODELS = ["kvm", "hertz_para"];
const T0 = Date.now();
// A deterministic pseudo-random value in [0, 1) per curve and salt.
function rnd(n, salt) { const x = Math.sin(n * 12.9898 + salt * 78.233) * 43758.5453; return x - Math.floor(x); }
// A row's numbers as the view writes them: to single precision, and the
// members that would be null left out (src/view/model.rs, Row).
const single = (v) => Number(Math.fround(v).toPrecision(7));
const ROW_NUMBERS = ["E_Pa", "Eapp_Pa", "Eu_Pa", "eta_Pa_s", "contact_point_m", "r2"];
function fitOf(n, model, stage) {
  const e = 2000 + 3000 * rnd(n, 1) + (stage === "approach" ? 100 : 0);
  const base = { stage, status: "ok", flagged: rnd(n, 2) < 0.03, contact_point_m: single(1e-8 * rnd(n, 3)), r2: single(0.99 + 0.01 * rnd(n, 4)) };
  return model === "kvm"
    ? Object.assign(base, { Eapp_Pa: single(e), Eu_Pa: single(1.7 * e) }, stage === "approach" ? {} : { eta_Pa_s: single(3 * rnd(n, 5)) })
    : Object.assign(base, { E_Pa: single(0.9 * e) });
}
function row(n, stage) {
  const k = n % (SIDE * SIDE);
  const fits = {};
  for (const m of MODELS) fits[m] = fitOf(n, m, stage);
  return { n, map: 0, index: k, id: "b-x" + (k % SIDE) + "-y" + Math.floor(k / SIDE), grid: [k % SIDE, Math.floor(k / SIDE)], t_ms: T0 + Math.round((n * 1000) / RATE), fits };
}
// The latest curve in full, as Model::detail gives it (fit messages with
// their standard errors, decimated measured and model curves of 77 points).
function detail(r) {
  const fits = MODELS.map((m) => {
    const f = r.fits[m], out = { schema_version: 1, fitter: "bench", instrument: "bench", curve_id: r.id, curve_index: r.index, source: "bench-map", stage: f.stage, seq: r.n, received_ns: r.t_ms * 1e6, fitted_ns: r.t_ms * 1e6 + 5e5, model: m, status: "ok", reason: "" };
    for (const k of ["E_Pa", "E0_Pa", "E1_Pa", "eta_Pa_s", "lambda_s", "Eu_Pa", "Eapp_Pa", "t_ind_s", "contact_point_m", "baseline_N", "tilt_N_per_m"]) {
      // A row's member left out was null; the others are not in rows.
      const v = ROW_NUMBERS.includes(k) ? (f[k] !== undefined ? f[k] : null) : 1000 * rnd(r.n, k.length);
      out[k] = v; out[k + "_stderr"] = v === null ? null : Math.abs(v) * 0.03;
    }
    Object.assign(out, { chi2_N2: 1.2e-19, rms_N: 2.3e-11, r2: f.r2, n_points: 228, max_indentation_m: 6e-7, fit_range_min_m: -6e-7, fit_range_max_m: 4.4e-7, velocity_m_per_s: 9.2e-6, flags: f.flagged ? "r2_low" : "" });
    return out;
  });
  const fitted = MODELS.map((m) => {
    const x = [], F = [], M = [];
    for (let i = 0; i < 77; i++) { const d = -4.5e-7 + i * 1.38e-8, c = d > 0 ? 2e-9 * (d / 6e-7) ** 1.5 : 0; x.push(d); M.push(c); F.push(c + 2e-11 * (rnd(r.n + i, 9) - 0.5)); }
    return { schema_version: 1, instrument: "bench", curve_id: r.id, curve_index: r.index, model: m, stage: r.fits[m].stage, indentation_m: x, force_N: F, model_force_N: M };
  });
  return { n: r.n, map: 0, instrument: "bench", source: "bench-map", curve_id: r.id, index: r.index, grid: r.grid, pos_m: null, t_ms: r.t_ms, fits, fitted };
}
function statusOf(done) {
  const counters = { segments_received: 2 * done, bytes_received: 20000 * done, segments_rejected: 0, segments_dropped: 0, curves_completed: done, curves_shed: 0, fits_published: 4 * done, fits_failed: 0, approach_fits_coalesced: 0, seq_gaps: 0, events: 1, intake_backpressure: 0, publish_dropped: 0 };
  return {
    fitters: { bench: { alive: true, status_ns: Date.now() * 1e6, log_bytes: 1000 * done, status: { schema_version: 1, fitter: "bench", version: "0.1.0", uptime_s: (Date.now() - T0) / 1000, counters, queue_intake: 0, queue_fit: 3, queue_publish: 0, segments_per_s: 2 * RATE, fits_per_s: 4 * RATE, latency: { p50_ms: 1.2, p99_ms: 4.7, max_ms: 9, count: done }, log: { file: "/tmp/afmfit-bench.mcap", messages_written: 6 * done, messages_dropped: 0, errors: 0, last_error: null }, last_errors: [] } } },
    stats: { messages_received: 6 * done, messages_dropped: 0, messages_undecodable: 0, viewers_connected: 1, viewers_total: 1, viewers_dropped: 0, frames_sent: 0, frames_shared: 0, curves_forgotten: 0 },
    feed_error: null, progress: null, pipeline: null,
  };
}

// ------------------------------------------------------------ WebSocket
function wsFrame(text) {
  const body = Buffer.from(text);
  let head;
  if (body.length < 126) head = Buffer.from([0x81, body.length]);
  else if (body.length < 65536) { head = Buffer.alloc(4); head[0] = 0x81; head[1] = 126; head.writeUInt16BE(body.length, 2); }
  else { head = Buffer.alloc(10); head[0] = 0x81; head[1] = 127; head.writeBigUInt64BE(BigInt(body.length), 2); }
  return Buffer.concat([head, body]);
}
// Counts the client's (masked) text messages: each is an "ack".
function onClientData(state, chunk) {
  state.buf = Buffer.concat([state.buf, chunk]);
  for (;;) {
    const b = state.buf;
    if (b.length < 2) return;
    let len = b[1] & 0x7f, off = 2;
    if (len === 126) { if (b.length < 4) return; len = b.readUInt16BE(2); off = 4; }
    else if (len === 127) { if (b.length < 10) return; len = Number(b.readBigUInt64BE(2)); off = 10; }
    const total = off + 4 + len;
    if (b.length < total) return;
    if ((b[0] & 0x0f) === 1) state.acks++;
    if ((b[0] & 0x0f) === 8) state.closed = true;
    state.buf = b.subarray(total);
  }
}
// Streams one map to one page: new curves at RATE/s, a frame every 50 ms.
function stream(sock, done) {
  const st = { buf: Buffer.alloc(0), acks: 0, closed: false };
  sock.on("data", (c) => onClientData(st, c));
  sock.on("error", () => { st.closed = true; });
  let sent = 0, made = 0, lastStatus = -1, final = [];
  const total = SIDE * SIDE, t0 = Date.now();
  const send = (f) => { sock.write(wsFrame(JSON.stringify(f))); sent++; };
  send(Object.assign({ session: "bench" + t0, mode: { kind: "live", endpoints: ["tcp/127.0.0.1:7447"] }, reset: true, maps: [], version: 0 }, statusOf(0)));
  const tick = setInterval(() => {
    if (st.closed) { clearInterval(tick); return; }
    if (sent - st.acks >= 8) return; // the page is behind: the next frame carries more
    const due = Math.min(total, Math.floor(((Date.now() - t0) / 1000) * RATE));
    const rows = [];
    // Last frame's curves whose final fits came a frame later.
    for (const n of final) rows.push(row(n, "final"));
    final = [];
    for (; made < due; made++) {
      if (made % 2) { rows.push(row(made, "approach")); final.push(made); } else rows.push(row(made, "final"));
    }
    const f = { version: made };
    // A failing fit's event for about 1 curve in 500, as the real
    // fitter's map gives (128 of 65,536 curves fail there, a few events a
    // second at 2,000 curves/s).
    const evs = rows.filter((r) => r.fits.kvm.stage === "final" && rnd(r.n, 11) < 0.002).map((r) => ({
      schema_version: 1, fitter: "bench", time_ns: Date.now() * 1e6, level: "warning", code: "fit_failed",
      instrument: "bench", curve_id: r.id, seq: r.n, message: "bench/" + r.id + ": kvm: no contact found in the approach (the force never rose 3 noise levels above the baseline)" }));
    if (evs.length) f.events = evs;
    if (sent === 1) f.maps = [{ instrument: "bench", source: "bench-map" }];
    if (rows.length) { f.rows = rows; f.latest = detail(rows[rows.length - 1]); }
    const sec = Math.floor((Date.now() - t0) / 1000);
    if (sec !== lastStatus) { lastStatus = sec; Object.assign(f, statusOf(made)); }
    if (rows.length || f.fitters) send(f);
    if (made === total && !final.length) { clearInterval(tick); done(Date.now() - t0); }
  }, 50);
}

// ------------------------------------------------------------ server
function serve(dir) {
  let onDone = null;
  const finished = new Promise((r) => { onDone = r; });
  const types = { ".html": "text/html", ".css": "text/css", ".js": "text/javascript" };
  const srv = http.createServer((req, res) => {
    const u = new URL(req.url, "http://x");
    if (u.pathname.startsWith("/api/")) { res.writeHead(200, { "Content-Type": "application/json" }); res.end(u.pathname === "/api/curve" ? JSON.stringify(detail(row(Number(u.searchParams.get("n")), "final"))) : "{}"); return; }
    const file = path.join(dir, u.pathname === "/" ? "index.html" : path.basename(u.pathname));
    fs.readFile(file, (err, data) => {
      if (err) { res.writeHead(404); res.end(); return; }
      res.writeHead(200, { "Content-Type": types[path.extname(file)] || "application/octet-stream" });
      res.end(data);
    });
  });
  srv.on("upgrade", (req, sock) => {
    const accept = crypto.createHash("sha1").update(req.headers["sec-websocket-key"] + "258EAFA5-E914-47DA-95CA-C5AB0DC85B11").digest("base64");
    sock.write("HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: " + accept + "\r\n\r\n");
    stream(sock, onDone);
  });
  return new Promise((r) => srv.listen(0, "127.0.0.1", () => r({ srv, port: srv.address().port, finished })));
}

// ------------------------------------------------------------ measurement
// CPU seconds used so far by Chromium (every process this one started),
// in all and per kind of process: on a shared machine, steadier than the
// frame times.
function chromiumCpuS() {
  const parent = new Map(), cpu = new Map();
  for (const d of fs.readdirSync("/proc")) {
    if (!/^[0-9]+$/.test(d)) continue;
    try {
      const st = fs.readFileSync("/proc/" + d + "/stat", "utf8"), f = st.slice(st.lastIndexOf(")") + 2).split(" ");
      parent.set(Number(d), Number(f[1]));
      cpu.set(Number(d), (Number(f[11]) + Number(f[12])) / 100); // utime + stime, clock ticks of 10 ms
    } catch (e) { /* gone */ }
  }
  const by = { total: 0 };
  for (const [pid, s] of cpu) {
    let p = parent.get(pid);
    while (p && p !== process.pid) p = parent.get(p);
    if (p !== process.pid) continue;
    let type = "browser";
    try { const m = /--type=([a-z-]+)/.exec(fs.readFileSync("/proc/" + pid + "/cmdline", "utf8")); if (m) type = m[1]; } catch (e) { /* gone */ }
    by.total += s; by[type] = (by[type] || 0) + s;
  }
  return by;
}
const OBSERVE = `(() => { const B = window.__bench = { raf: [], long: [] }; let last = performance.now();
  const f = (t) => { B.raf.push(t - last); last = t; if (!B.stop) requestAnimationFrame(f); }; requestAnimationFrame(f);
  try { new PerformanceObserver((l) => { for (const e of l.getEntries()) B.long.push(e.duration); }).observe({ type: 'longtask' }); } catch (e) {}
  __msg.handler.length = 0; __msg.parse.length = 0; afmView.frameTimes.length = 0; afmView.drawTimes.map.length = 0; afmView.drawTimes.history.length = 0; return true; })()`;
const REPORT = `(() => { const B = window.__bench; B.stop = true;
  const q = (v, p) => { const s = v.slice().sort((a, b) => a - b); return s.length ? Math.round(10 * s[Math.min(s.length - 1, Math.floor(p * s.length))]) / 10 : null; };
  const i = document.querySelector('#map-info').dataset;
  return { frames: B.raf.length, frame_p50_ms: q(B.raf, 0.5), frame_p95_ms: q(B.raf, 0.95), frame_max_ms: q(B.raf, 1),
    work_p50_ms: q(afmView.frameTimes, 0.5), work_p95_ms: q(afmView.frameTimes, 0.95),
    map_draws: afmView.drawTimes.map.length, map_p50_ms: q(afmView.drawTimes.map, 0.5), map_p95_ms: q(afmView.drawTimes.map, 0.95),
    history_draws: afmView.drawTimes.history.length, history_p50_ms: q(afmView.drawTimes.history, 0.5), history_p95_ms: q(afmView.drawTimes.history, 0.95),
    message_p50_ms: q(__msg.handler, 0.5), message_p95_ms: q(__msg.handler, 0.95), messages: __msg.handler.length, parse_p50_ms: q(__msg.parse, 0.5), parse_p95_ms: q(__msg.parse, 0.95),
    long_tasks: B.long.length, long_task_ms: Math.round(B.long.reduce((a, b) => a + b, 0)),
    filled: Number(i.filled), width: Number(i.width), height: Number(i.height), points: Number(document.querySelector('#history-plot').dataset.points),
    curves: Number(document.querySelector('#counts').dataset.count) }; })()`;

(async () => {
  const { Worker } = require("worker_threads");
  const burners = [];
  for (let i = 0; i < BURN; i++) burners.push(new Worker("for (;;) {}", { eval: true }));
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), "afmfit-map-bench-"));
  const ctx = await chromium.launchPersistentContext(profile, {
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: true,
    viewport: { width: 1400, height: 1250 },
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
      "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"],
  });
  const page = ctx.pages()[0] || (await ctx.newPage());
  // Times of the page's WebSocket message handler and of its JSON.parse.
  await page.addInitScript(() => {
    const M = window.__msg = { handler: [], parse: [] };
    const parse = JSON.parse;
    JSON.parse = function (t) { const a = performance.now(); const v = parse.apply(this, arguments); if (t.length > 1000) M.parse.push(performance.now() - a); return v; };
    const WS = window.WebSocket;
    window.WebSocket = class extends WS {
      set onmessage(f) { super.onmessage = (ev) => { const a = performance.now(); f(ev); M.handler.push(performance.now() - a); }; }
      get onmessage() { return super.onmessage; }
    };
  });
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  for (const s of sites) {
    const { srv, port, finished } = await serve(path.resolve(s.dir));
    await page.goto("http://127.0.0.1:" + port + "/");
    await page.waitForFunction(() => window.afmView && document.querySelector("#conn").dataset.state === "connected");
    const cdp = await ctx.newCDPSession(page);
    if (THROTTLE > 1) await cdp.send("Emulation.setCPUThrottlingRate", { rate: THROTTLE });
    const stopProfile = PROFILE ? await startProfile(cdp) : null;
    const stopTrace = TRACE ? await startTrace(cdp) : null;
    await page.evaluate(OBSERVE);
    const cpu0 = chromiumCpuS();
    const ms = await finished;
    const cpu1 = chromiumCpuS(), cpuS = {};
    for (const k in cpu1) cpuS[k] = Math.round(10 * (cpu1[k] - (cpu0[k] || 0))) / 10;
    if (stopTrace) {
      const t = await stopTrace();
      console.log(JSON.stringify({ label: s.label, long_tasks: t.long_tasks }));
      console.log(JSON.stringify({ label: s.label, trace_ms: t.trace_ms }));
      console.log(JSON.stringify({ label: s.label, layouts: t.layouts }));
    }
    if (stopProfile) console.log(JSON.stringify({ label: s.label, profile_self_ms: await stopProfile() }));
    await page.waitForTimeout(1500); // the last frames drawn
    const r = await page.evaluate(REPORT);
    console.log(JSON.stringify(Object.assign({ label: s.label, side: SIDE, rate: RATE, burn: BURN, throttle: THROTTLE, streamed_s: ms / 1000, chromium_cpu_s: cpuS }, r, { errors: errors.splice(0) })));
    if (EVAL) console.log(JSON.stringify({ label: s.label, eval: await page.evaluate(EVAL) }));
    if (SHOT) {
      fs.mkdirSync(SHOT, { recursive: true });
      await page.screenshot({ path: path.join(SHOT, s.label + ".png"), fullPage: true });
      await page.locator("#map-canvas").screenshot({ path: path.join(SHOT, s.label + "-map.png") });
      await page.locator("#history-plot").screenshot({ path: path.join(SHOT, s.label + "-history.png") });
    }
    srv.closeAllConnections(); srv.close();
  }
  await ctx.close();
  for (const w of burners) await w.terminate();
  fs.rmSync(profile, { recursive: true, force: true });
})().catch((e) => { console.error(e); process.exit(1); });
