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
// Runs until SIGINT or SIGTERM, then prints one JSON line: the frames and
// bytes each viewer received, how many closed before the end (dropped by
// the server), errors, and with TOGGLE_MS the phases ([wall-clock ms,
// reading?] at each switch).
"use strict";

const [kind, url, nArg, toggleArg] = process.argv.slice(2);
const toggleMs = Number(toggleArg || 0);
let reading = true;
const phases = [[Date.now(), true]];
if (toggleMs > 0) {
  setInterval(() => {
    reading = !reading;
    phases.push([Date.now(), reading]);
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
    ...(toggleMs > 0 ? { toggle_ms: toggleMs, phases } : {}),
  }));
  process.exit(0);
}
process.on("SIGINT", report);
process.on("SIGTERM", report);
setInterval(() => {}, 1 << 30);
