// N viewers that really read: WebSocket clients of `afmfit view`'s page
// (`/ws`: every frame read and acknowledged, as the page does) or of a
// Foxglove server (`--foxglove`: every channel subscribed, every message
// frame read). For scripts/bench_view.sh.
//
//   node --experimental-websocket viewers.js page|foxglove URL N [TOGGLE_MS]
//
// With TOGGLE_MS (page only), the viewers alternate: TOGGLE_MS reading and
// acknowledging every frame, then TOGGLE_MS paused (frames ignored, none
// acknowledged, so the server stops building frames for them after
// MAX_UNACKED; keep TOGGLE_MS under its stall timeout, 5 s), and so on,
// all twenty together, for an interleaved comparison in one fitter run
// (scripts/bench_view.sh with INTERLEAVE).
//
// With PLACEBO=1 in the environment as well, the cycle has a third phase,
// reading -> paused -> reading -> placebo: in the placebo phase the
// viewers read nothing either, but every 50 ms (the server's frame
// interval) this process computes for as long as it used the CPU per
// 50 ms while reading (user + system time over the reading phases so
// far), so that it keeps the cores as busy as when reading while the
// server sends nothing. Reading against placebo then measures the serving
// (the fitter's view thread, the kernel's TCP work) apart from the
// viewers' own CPU on a machine they share with the fitter.
//
// Runs until SIGINT or SIGTERM, then prints one JSON line: the frames and
// bytes each viewer received, how many closed before the end (dropped by
// the server), errors, and with TOGGLE_MS the phases ([wall-clock ms,
// reading?, phase name] at each switch) and this process's CPU seconds
// (user, system) and wall seconds in each phase.
"use strict";

const [kind, url, nArg, toggleArg] = process.argv.slice(2);
const toggleMs = Number(toggleArg || 0);
// Each pause is followed by reading: two in a row would outlast the stall timeout.
const cycle = process.env.PLACEBO === "1" ? ["reading", "paused", "reading", "placebo"] : ["reading", "paused"];
let phase = 0;
let reading = true;
const phases = [[Date.now(), true, "reading"]];
// CPU seconds (user, system) and wall seconds of this process per phase.
const cpu = Object.fromEntries([...new Set(cycle)].map((c) => [c, { user_s: 0, system_s: 0, wall_s: 0 }]));
let cpuMark = process.cpuUsage(), wallMark = Date.now();
function account() {
  const d = process.cpuUsage(cpuMark), c = cpu[cycle[phase]];
  c.user_s += d.user / 1e6; c.system_s += d.system / 1e6; c.wall_s += (Date.now() - wallMark) / 1e3;
  cpuMark = process.cpuUsage(); wallMark = Date.now();
}
let placeboSink = 0;
if (toggleMs > 0) {
  setInterval(() => {
    account();
    phase = (phase + 1) % cycle.length;
    reading = cycle[phase] === "reading";
    phases.push([Date.now(), reading, cycle[phase]]);
    // Back to reading: acknowledge what was ignored, so the server
    // sends again (it waits for acks after MAX_UNACKED frames).
    if (reading) for (const v of viewers) { while (v.owed > 0 && v.ws.readyState === 1) { v.ws.send("ack"); v.owed--; } }
  }, toggleMs);
}
const n = Number(nArg);
if (!["page", "foxglove"].includes(kind) || !url || !(n >= 0)) {
  console.error("usage: viewers.js page|foxglove URL N");
  process.exit(2);
}
const viewers = [];
if (cycle.includes("placebo")) {
  setInterval(() => {
    const r = cpu.reading;
    if (cycle[phase] !== "placebo" || r.wall_s === 0) return;
    // As much CPU per 50 ms as this process used while reading (its user
    // + system time per second of the reading phases so far).
    const until = performance.now() + (50 * (r.user_s + r.system_s)) / r.wall_s;
    while (performance.now() < until) placeboSink = (placeboSink * 31 + 7) % 1000003;
  }, 50);
}
for (let i = 0; i < n; i++) {
  const v = { frames: 0, bytes: 0, closed: false, error: null, owed: 0, ws: null };
  viewers.push(v);
  const ws = kind === "page"
    ? new WebSocket(url.replace(/^http/, "ws").replace(/\/?$/, "/ws"))
    : new WebSocket(url, "foxglove.websocket.v1");
  ws.binaryType = "arraybuffer";
  v.ws = ws;
  let sub = 0;
  ws.onmessage = (ev) => {
    const size = typeof ev.data === "string" ? ev.data.length : ev.data.byteLength;
    if (kind === "page") {
      if (!reading) { v.owed++; return; }
      v.frames++; v.bytes += size;
      ws.send("ack");
      return;
    }
    if (typeof ev.data === "string") {
      const m = JSON.parse(ev.data);
      if (m.op === "advertise") {
        ws.send(JSON.stringify({ op: "subscribe", subscriptions: m.channels.map((c) => ({ id: sub++, channelId: c.id })) }));
      }
    } else {
      v.frames++; v.bytes += size;
    }
  };
  ws.onclose = () => { v.closed = true; };
  ws.onerror = (e) => { v.error = String(e.message || e.type || e); };
}
function report() {
  const frames = viewers.map((v) => v.frames);
  console.log(JSON.stringify({
    kind, viewers: n,
    frames_total: frames.reduce((a, b) => a + b, 0),
    frames_min: n ? Math.min(...frames) : 0,
    frames_max: n ? Math.max(...frames) : 0,
    bytes_total: viewers.reduce((a, v) => a + v.bytes, 0),
    closed_early: viewers.filter((v) => v.closed).length,
    errors: viewers.filter((v) => v.error).map((v) => v.error).slice(0, 3),
    ...(toggleMs > 0 ? { toggle_ms: toggleMs, phases, cpu_by_phase: (account(), cpu), placebo_sink: placeboSink } : {}),
  }));
  process.exit(0);
}
process.on("SIGINT", report);
process.on("SIGTERM", report);
setInterval(() => {}, 1 << 30);
