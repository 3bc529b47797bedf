// afmfit live view: receives frames over a WebSocket and draws the latest
// curve, the maps, the history, the fitter and the settings. Plain canvas
// drawing, no library, nothing fetched from outside this server.
"use strict";

// ---------------------------------------------------------------- units
// Every number arrives in SI; shown in the units a biophysicist reads.
const PARAMS = [
  { key: "Eapp_Pa", label: "Eapp", name: "apparent modulus", unit: "kPa", scale: 1e-3 },
  { key: "Eu_Pa", label: "Eu", name: "unrelaxed modulus", unit: "kPa", scale: 1e-3 },
  { key: "eta_Pa_s", label: "η", name: "viscosity", unit: "Pa·s", scale: 1 },
  { key: "E_Pa", label: "E", name: "Young's modulus", unit: "kPa", scale: 1e-3 },
  { key: "contact_point_m", label: "contact point", name: "contact point", unit: "µm", scale: 1e6 },
  { key: "r2", label: "r²", name: "coefficient of determination", unit: "", scale: 1 },
  { key: "status", label: "status", name: "fit status", unit: "", scale: 1, categorical: true },
];
// Rows of the parameter table of one fit: key in the fit message, label, unit, scale.
const DETAIL = [
  ["Eapp_Pa", "Eapp (apparent modulus)", "kPa", 1e-3],
  ["Eu_Pa", "Eu (unrelaxed modulus)", "kPa", 1e-3],
  ["eta_Pa_s", "η (viscosity)", "Pa·s", 1],
  ["E_Pa", "E (Young's modulus)", "kPa", 1e-3],
  ["E0_Pa", "E0 (relaxed spring)", "kPa", 1e-3],
  ["E1_Pa", "E1 (Maxwell spring)", "kPa", 1e-3],
  ["lambda_s", "λ (relaxation time)", "s", 1],
  ["t_ind_s", "t_ind (indentation time)", "s", 1],
  ["contact_point_m", "contact point", "µm", 1e6],
  ["max_indentation_m", "max. indentation", "µm", 1e6],
  ["rms_N", "rms residual", "pN", 1e12],
  ["r2", "r²", "", 1],
];
const MODEL_COLOURS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2"];
const STATUS_COLOURS = { ok: "#2e9e52", flagged: "#e0a100", failed: "#c0392b" };
const $ = (id) => document.getElementById(id);

function fmt(v, digits = 4) {
  if (v === null || v === undefined || !isFinite(v)) return "–";
  const a = Math.abs(v);
  if (a !== 0 && (a >= 1e5 || a < 1e-3)) return v.toExponential(digits - 1);
  return Number(v.toPrecision(digits)).toString();
}

// ---------------------------------------------------------------- state
// An animation frame is asked for when something is to be drawn (loop,
// in the frame loop section), at most one at a time; wakeIn asks later.
let framePending = false, wakeTimer = 0;
function wake() {
  if (!framePending) { framePending = true; requestAnimationFrame(loop); }
}
function wakeIn(ms) {
  if (!wakeTimer) wakeTimer = setTimeout(() => { wakeTimer = 0; wake(); }, ms);
}
const S = {
  session: null, mode: null,
  rows: new Map(),          // uid -> row (uid = session:n)
  order: [],                // rows in the order they first arrived
  rowIndex: new Map(),      // uid -> position in order
  maps: new Map(),          // map name -> {name, instrument, source}
  mapNames: {},             // session -> [map names by index]
  latest: null,             // detail of the latest curve (live)
  pinned: null,             // detail of a clicked curve
  fitters: {}, stats: {}, pipeline: null, feedError: null, progress: null,
  events: [], models: new Set(),
  timeMax: null,            // recording: show rows with t_ms <= timeMax
  staged: new Set(),        // map names with curves that carry a stage position
  // latest: a new latest curve, drawn at most 10 times a second; curve:
  // anything else that changes the curve panel (a click), drawn at once.
  // What is to be drawn; setting a flag asks for an animation frame
  // (wake, below), and none is asked for while nothing changed.
  dirty: new Proxy({ map: true, history: true, curve: true, latest: false, fitter: true, events: false, counts: false }, {
    set(o, k, v) { o[k] = v; if (v) wake(); return true; },
  }),
  token: new URLSearchParams(location.search).get("token") || sessionStorage.getItem("afmfit-token") || "",
};
if (S.token) sessionStorage.setItem("afmfit-token", S.token);

function mapNameOf(session, idx) {
  const names = S.mapNames[session] || [];
  return names[idx] || "map " + idx;
}

// The page keeps at most this many curves (as the view does), oldest
// forgotten first, so a long session does not exhaust the browser.
const MAX_ROWS = 262144;
function trimRows() {
  const cut = S.order.length - MAX_ROWS;
  for (const r of S.order.slice(0, cut)) S.rows.delete(r.uid);
  S.order = S.order.slice(cut);
  S.rowIndex = new Map(S.order.map((r, i) => [r.uid, i]));
  liveCells.clear();
  hist.id = null;
}
function applyFrame(f) {
  if (f.session && f.session !== S.session) {
    S.session = f.session;
  }
  if (f.mode) { S.mode = f.mode; showMode(); }
  if (f.maps) {
    S.mapNames[S.session] = f.maps.map((m) => {
      const name = m.source ? m.instrument + " · " + m.source : m.instrument;
      if (!S.maps.has(name)) S.maps.set(name, { name, instrument: m.instrument, source: m.source });
      return name;
    });
    refreshMapSelect();
  }
  if (f.rows) {
    for (const r of f.rows) {
      const uid = S.session + ":" + r.n;
      r.uid = uid;
      r.session = S.session;
      r.mapName = mapNameOf(S.session, r.map);
      const pos = S.rowIndex.get(uid);
      if (pos === undefined) { S.rowIndex.set(uid, S.order.length); S.order.push(r); }
      else { S.order[pos] = r; historyChanged(pos); }
      S.rows.set(uid, r);
      cellsAddRow(r);
      if (r.pos_m && !S.staged.has(r.mapName)) { S.staged.add(r.mapName); refreshAxesSelect(); }
      for (const m of Object.keys(r.fits)) {
        if (!S.models.has(m)) { S.models.add(m); refreshParamSelect(); }
      }
    }
    S.dirty.map = S.dirty.history = true;
    if (S.order.length > MAX_ROWS * 1.25) trimRows();
    S.dirty.counts = true;
    if (S.mode && S.mode.kind === "recording") updateSlider();
  }
  if (f.latest) {
    f.latest.session = S.session;
    S.latest = f.latest;
    if (!S.pinned && !(S.mode && S.mode.kind === "recording")) S.dirty.latest = true;
  }
  if (f.events) {
    for (const e of f.events) S.events.unshift(e);
    S.events.length = Math.min(S.events.length, 100);
    S.dirty.events = true;
  }
  if (f.fitters) {
    S.fitters = f.fitters; S.stats = f.stats || {}; S.feedError = f.feed_error;
    S.progress = f.progress; 
    if (f.pipeline && (!S.pipeline || S.mode.kind !== "live")) { S.pipeline = f.pipeline; drawConfig(); }
    S.dirty.fitter = true;
    const anyAlive = Object.values(S.fitters).some((x) => x.alive);
    if (S.mode && S.mode.kind === "live" && anyAlive && !S.configFrom) loadConfig();
  }
}

// ---------------------------------------------------------------- socket
let socket = null, backoff = 500;
function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  socket = ws;
  ws.onopen = () => { setConn("connected"); backoff = 500; S.configFrom = null; loadConfig(); };
  // Each frame is acknowledged once applied: the view sends a page that
  // stops reading only a few frames, then drops it.
  ws.onmessage = (ev) => {
    try { applyFrame(JSON.parse(ev.data)); } catch (e) { console.error(e); }
    if (ws.readyState === WebSocket.OPEN) ws.send("ack");
  };
  let opened = false;
  ws.addEventListener("open", () => { opened = true; });
  ws.onclose = () => {
    setConn("disconnected");
    // A socket that never opened may have been refused because the view
    // serves as many browsers as it takes: say so (the browser does not
    // show a WebSocket's HTTP answer).
    if (!opened) {
      fetch("/api/stats").then((r) => r.json()).then((st) => {
        if (st.max_viewers && st.stats && st.stats.viewers_connected >= st.max_viewers && $("conn").dataset.state === "disconnected") {
          $("conn").dataset.state = "refused";
          $("conn").textContent = "refused: this view serves " + st.max_viewers + (st.max_viewers === 1 ? " browser" : " browsers") + " at a time, all connected (--max-viewers) — retrying…";
          $("fitter-state").textContent = "view full";
        }
      }).catch(() => {});
    }
    setTimeout(connect, backoff);
    backoff = Math.min(backoff * 2, 4000);
  };
  ws.onerror = () => ws.close();
}
function setConn(state) {
  const c = $("conn");
  c.dataset.state = state;
  c.textContent = state === "connected" ? "view connected" : state === "disconnected" ? "disconnected — reconnecting…" : "connecting…";
  if (state === "disconnected") { $("fitter-state").dataset.state = "down"; $("fitter-state").textContent = "view not reachable"; }
}

function showMode() {
  const m = S.mode;
  let t = "";
  if (m.kind === "live") t = "live · fitter at " + (m.endpoints.join(", ") || "zenoh config");
  if (m.kind === "recording") t = "recording · " + m.path;
  if (m.kind === "files") t = "files · " + m.paths.join(", ");
  $("mode").textContent = t;
  $("slider-bar").hidden = m.kind !== "recording";
  if (m.kind !== "live") { $("fitter-state").dataset.state = "none"; $("fitter-state").textContent = m.kind === "recording" ? "recorded, no fitter" : "fitted here"; }
}

// ---------------------------------------------------------------- selections
function refreshMapSelect() {
  const sel = $("map-select"), cur = sel.value;
  const names = [...S.maps.keys()];
  if (sel.options.length === names.length) return;
  sel.innerHTML = "";
  for (const n of names) sel.add(new Option(n, n));
  sel.value = names.includes(cur) ? cur : names[names.length - 1];
  refreshAxesSelect();
}
// The stage-position choice is offered for maps whose curves carry one.
function refreshAxesSelect() {
  const sel = $("map-axes"), staged = S.staged.has($("map-select").value);
  sel.querySelector("option[value=stage]").disabled = !staged;
  if (!staged && sel.value === "stage") sel.value = "grid";
  S.dirty.map = true;
}
function paramChoices() {
  const out = [];
  for (const m of S.models) for (const p of PARAMS) out.push({ model: m, p, id: m + "|" + p.key });
  return out;
}
function refreshParamSelect() {
  const sel = $("param-select"), cur = sel.value;
  sel.innerHTML = "";
  for (const c of paramChoices()) {
    const u = c.p.unit ? " (" + c.p.unit + ")" : "";
    sel.add(new Option(c.model + " · " + c.p.label + u, c.id));
  }
  const pref = [cur, "kvm|Eapp_Pa", [...S.models][0] + "|E_Pa"];
  for (const p of pref) if ([...sel.options].some((o) => o.value === p)) { sel.value = p; break; }
  S.dirty.map = S.dirty.history = true;
}
function selectedParam() {
  const [model, key] = ($("param-select").value || "|").split("|");
  return { model, p: PARAMS.find((p) => p.key === key) || PARAMS[0] };
}
function statusClass(fit) {
  if (!fit) return null;
  if (fit.status !== "ok") return "failed";
  return fit.flagged || (fit.flags && fit.flags.length) ? "flagged" : "ok";
}
function valueOf(row, model, p) {
  const f = row.fits[model];
  if (!f) return null;
  if (p.categorical) return statusClass(f);
  const v = f[p.key];
  return v === null || v === undefined ? null : v * p.scale;
}
function visible(row) { return S.timeMax === null || row.t_ms <= S.timeMax; }

// ---------------------------------------------------------------- plotting
// Canvas sizes in CSS px, kept by a ResizeObserver (called after layout):
// reading clientWidth while drawing would force a layout of the page after
// each change of its text, several times a frame.
const canvasSizes = new Map();
const resizes = new ResizeObserver((entries) => {
  for (const e of entries) canvasSizes.set(e.target, { w: e.target.clientWidth, h: e.target.clientHeight });
  S.dirty.map = S.dirty.history = S.dirty.curve = true;
});
for (const id of ["curve-plot", "map-canvas", "history-plot", "histogram-plot"]) resizes.observe($(id));
function canvasSize(c) {
  let s = canvasSizes.get(c);
  if (!s) { s = { w: c.clientWidth, h: c.clientHeight }; canvasSizes.set(c, s); }
  return s;
}
function setupCanvas(c) {
  const dpr = window.devicePixelRatio || 1;
  const { w, h } = canvasSize(c);
  if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
    c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
  }
  const ctx = c.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  ctx.font = "13px system-ui, 'DejaVu Sans', sans-serif";
  return { ctx, w, h };
}
function niceTicks(lo, hi, n = 5) {
  if (!isFinite(lo) || !isFinite(hi)) return [];
  if (hi === lo) { hi = lo + 1; lo = lo - 1; }
  const span = hi - lo, raw = span / n, mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => span / s <= n) || 10 * mag;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return out;
}
function extent(vals, pad = 0.05) {
  let lo = Infinity, hi = -Infinity;
  for (const v of vals) if (isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; }
  if (!isFinite(lo)) return [0, 1];
  if (hi === lo) { const d = Math.abs(lo) * 0.1 || 1; return [lo - d, hi + d]; }
  const d = (hi - lo) * pad;
  return [lo - d, hi + d];
}
// A tick's label: as fmt, with a power of ten written short ("2e9",
// "1.5e-4", not "2.00e+9"), so that labels stay narrow beside the axis.
function tickText(t) {
  const s = fmt(t, 3);
  return s.includes("e") ? s.replace(/\.?0+e/, "e").replace("e+", "e") : s;
}
// Draws axes with ticks and labels in box {x, y, w, h}; returns value->pixel maps.
function axes(ctx, box, xr, yr, xlabel, ylabel, opts = {}) {
  const X = (v) => box.x + ((v - xr[0]) / (xr[1] - xr[0])) * box.w;
  const Y = (v) => box.y + box.h - ((v - yr[0]) / (yr[1] - yr[0])) * box.h;
  ctx.strokeStyle = "#c9ced8"; ctx.lineWidth = 1; ctx.fillStyle = "#333";
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  for (const t of niceTicks(xr[0], xr[1], opts.xticks || 6)) {
    const x = X(t);
    if (opts.grid !== false) { ctx.beginPath(); ctx.moveTo(x, box.y); ctx.lineTo(x, box.y + box.h); ctx.stroke(); }
    if (!opts.noXLabels) ctx.fillText(tickText(t), x, box.y + box.h + 4);
  }
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  let widest = 0;
  for (const t of niceTicks(yr[0], yr[1], opts.yticks || 5)) {
    const y = Y(t), text = tickText(t);
    if (opts.grid !== false) { ctx.beginPath(); ctx.moveTo(box.x, y); ctx.lineTo(box.x + box.w, y); ctx.stroke(); }
    ctx.fillText(text, box.x - 5, y);
    widest = Math.max(widest, ctx.measureText(text).width);
  }
  ctx.strokeStyle = "#555"; ctx.strokeRect(box.x, box.y, box.w, box.h);
  ctx.fillStyle = "#222"; ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  if (xlabel) ctx.fillText(xlabel, box.x + box.w / 2, box.y + box.h + 36);
  if (ylabel) {
    // Left of the widest tick label (as before when they are narrow), not
    // over it, and inside the canvas.
    const left = Math.max(1, Math.min(box.x - 56, box.x - 5 - widest - 18));
    ctx.save(); ctx.translate(left + 8, box.y + box.h / 2); ctx.rotate(-Math.PI / 2);
    ctx.textBaseline = "top"; ctx.fillText(ylabel, 0, -8); ctx.restore();
  }
  return { X, Y, xr, yr };
}
// Viridis, 9 stops.
const VIRIDIS = [[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141], [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]];
function colour(t) {
  t = Math.min(1, Math.max(0, t)) * (VIRIDIS.length - 1);
  const i = Math.min(VIRIDIS.length - 2, Math.floor(t)), f = t - i, a = VIRIDIS[i], b = VIRIDIS[i + 1];
  return [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, a[2] + (b[2] - a[2]) * f];
}
function rgba32(rgb) { return (255 << 24 | (Math.round(rgb[2]) << 16) | (Math.round(rgb[1]) << 8) | Math.round(rgb[0])) >>> 0; }
const LUT = Uint32Array.from({ length: 256 }, (_, i) => rgba32(colour(i / 255)));
const hexRgb = (h) => [parseInt(h.slice(1, 3), 16), parseInt(h.slice(3, 5), 16), parseInt(h.slice(5, 7), 16)];
const STATUS_RGBA = Object.fromEntries(Object.entries(STATUS_COLOURS).map(([k, h]) => [k, rgba32(hexRgb(h))]));
// Sorted values for percentiles: all of them up to 16,384, else an even
// sample of that many (the 2nd and 98th percentiles barely move).
function sortedSample(vals) {
  const n = vals.length, m = 16384;
  if (n <= m) return Float64Array.from(vals).sort();
  const out = new Float64Array(m);
  for (let i = 0; i < m; i++) out[i] = vals[Math.floor((i * n) / m)];
  return out.sort();
}
function percentile(sorted, q) {
  if (!sorted.length) return NaN;
  const i = (sorted.length - 1) * q, lo = Math.floor(i), hi = Math.ceil(i);
  return sorted[lo] + (sorted[hi] - sorted[lo]) * (i - lo);
}

// ---------------------------------------------------------------- latest curve
function shownDetail() { return S.pinned || S.latest; }
function drawCurve() {
  const d = shownDetail();
  const c = $("curve-plot");
  const { ctx, w, h } = setupCanvas(c);
  $("follow").hidden = !S.pinned;
  setText($("curve-title"), S.pinned ? "Selected curve" : "Latest curve");
  if (!d) { ctx.fillStyle = "#666"; ctx.fillText("no curve yet", 80, 60); drawParams(null); return; }
  const idEl = $("curve-id");
  idEl.dataset.curveId = d.curve_id; idEl.dataset.n = d.n;
  const where = (d.grid ? "grid (" + d.grid[0] + ", " + d.grid[1] + ")" : "index " + d.index) +
    (d.pos_m ? " · stage (" + fmt(d.pos_m[0] * 1e6) + ", " + fmt(d.pos_m[1] * 1e6) + ") µm" : "");
  idEl.textContent = "curve " + d.curve_id + " · " + d.instrument + " · " + where + " · " + new Date(d.t_ms).toLocaleTimeString();
  const curves = d.fitted || [];
  const main = { x: 74, y: 12, w: w - 90, h: h * 0.62 - 12 };
  const res = { x: 74, y: h * 0.62 + 34, w: w - 90, h: h * 0.38 - 80 };
  if (!curves.length) {
    ctx.fillStyle = "#666"; ctx.textAlign = "left";
    ctx.fillText("no fitted curve held for this curve (" + (d.fits.length ? d.fits.map((f) => f.model + ": " + f.status).join(", ") : "no fit") + ")", 80, 60);
    drawParams(d); return;
  }
  const xs = [], ys = [], rs = [];
  for (const fc of curves) for (let i = 0; i < fc.indentation_m.length; i++) {
    xs.push(fc.indentation_m[i] * 1e6); ys.push(fc.force_N[i] * 1e9, fc.model_force_N[i] * 1e9);
    rs.push((fc.force_N[i] - fc.model_force_N[i]) * 1e12);
  }
  const xr = extent(xs, 0.03), yr = extent(ys), rr = extent(rs);
  const A = axes(ctx, main, xr, yr, null, "force (nN)", { noXLabels: false });
  // Measured points once (the same for every model).
  const m0 = curves[0];
  ctx.fillStyle = "rgba(60,60,60,0.55)";
  for (let i = 0; i < m0.indentation_m.length; i++) {
    ctx.beginPath(); ctx.arc(A.X(m0.indentation_m[i] * 1e6), A.Y(m0.force_N[i] * 1e9), 2, 0, 7); ctx.fill();
  }
  const models = [...S.models];
  curves.forEach((fc) => {
    const col = MODEL_COLOURS[Math.max(0, models.indexOf(fc.model)) % MODEL_COLOURS.length];
    ctx.strokeStyle = col; ctx.lineWidth = 2.2; ctx.setLineDash(fc.stage === "approach" ? [6, 4] : []);
    ctx.beginPath();
    fc.indentation_m.forEach((x, i) => { const px = A.X(x * 1e6), py = A.Y(fc.model_force_N[i] * 1e9); i ? ctx.lineTo(px, py) : ctx.moveTo(px, py); });
    ctx.stroke(); ctx.setLineDash([]);
  });
  // Legend.
  ctx.textAlign = "left"; ctx.textBaseline = "middle"; let ly = main.y + 14;
  ctx.fillStyle = "rgba(60,60,60,0.7)"; ctx.beginPath(); ctx.arc(main.x + 18, ly, 3, 0, 7); ctx.fill();
  ctx.fillStyle = "#222"; ctx.fillText("measured", main.x + 30, ly);
  curves.forEach((fc) => {
    ly += 18;
    const col = MODEL_COLOURS[Math.max(0, models.indexOf(fc.model)) % MODEL_COLOURS.length];
    ctx.strokeStyle = col; ctx.lineWidth = 2.2; ctx.setLineDash(fc.stage === "approach" ? [6, 4] : []);
    ctx.beginPath(); ctx.moveTo(main.x + 8, ly); ctx.lineTo(main.x + 26, ly); ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = "#222";
    ctx.fillText(fc.model + (fc.stage === "approach" ? " (approach-stage fit, preview)" : " fit"), main.x + 30, ly);
  });
  // Residuals.
  const B = axes(ctx, res, xr, rr, "indentation (µm)", "residual (pN)", { yticks: 4 });
  ctx.strokeStyle = "#888"; ctx.beginPath(); ctx.moveTo(res.x, B.Y(0)); ctx.lineTo(res.x + res.w, B.Y(0)); ctx.stroke();
  curves.forEach((fc) => {
    ctx.fillStyle = MODEL_COLOURS[Math.max(0, models.indexOf(fc.model)) % MODEL_COLOURS.length];
    fc.indentation_m.forEach((x, i) => ctx.fillRect(B.X(x * 1e6) - 1.5, B.Y((fc.force_N[i] - fc.model_force_N[i]) * 1e12) - 1.5, 3, 3));
  });
  drawParams(d);
}
// The parameter tables of the curve shown, patched in place
// (patchHTML): the next curve, or a final fit replacing the
// approach-stage one, changes a few text nodes and attributes, not the
// panel. Building the panel anew whenever its shape changed (every
// approach-stage fit followed by its final fit does) cost the page a
// layout of 250 of its 630 objects at each tick beside a busy fitter.
function drawParams(d) {
  const models = [...S.models];
  let html = "";
  for (const r of d ? d.fits : []) { // FitMsg is flattened: result fields at top level
    const cls = r.status !== "ok" ? "failed" : r.flags ? "flagged" : "ok";
    const col = MODEL_COLOURS[Math.max(0, models.indexOf(r.model)) % MODEL_COLOURS.length];
    html += '<div class="fitblock" data-model="' + esc(r.model) + '" data-stage="' + esc(r.stage) + '" data-status="' + esc(r.status) + '">';
    html += '<h3><span class="swatch" style="background:' + col + '"></span>' + esc(r.model) +
      ' <span class="st">— ' + (r.stage === "approach" ? "approach-stage fit (final fit follows)" : "final fit") +
      ' · <span class="status-' + cls + '">' + (cls === "ok" ? "ok" : cls === "flagged" ? "flagged" : "failed: " + esc(r.status)) + "</span></span></h3>";
    if (r.reason) html += '<div class="reason">' + esc(r.reason) + "</div>";
    if (r.flags) html += '<div class="flags">flags: ' + esc(r.flags.split(";").join(", ")) + "</div>";
    // Fixed column widths: a new value is laid out in its cell alone.
    html += '<table class="params"><colgroup><col style="width:48%"><col style="width:36%"><col style="width:16%"></colgroup><tbody>';
    for (const [key, label, unit, scale] of DETAIL) {
      const v = r[key];
      if (v === null || v === undefined) continue;
      const se = r[key + "_stderr"];
      const txt = fmt(v * scale) + (se !== null && se !== undefined ? " ± " + fmt(se * scale, 2) : "");
      html += "<tr><td>" + label + '</td><td class="v" data-model="' + esc(r.model) + '" data-param="' + key +
        '" data-value="' + v + '">' + txt + '</td><td class="u">' + unit + "</td></tr>";
    }
    html += '<tr><td>points fitted</td><td class="v">' + r.n_points + '</td><td class="u"></td></tr>';
    html += "</tbody></table></div>";
  }
  patchHTML($("params"), html);
}
// Sets an element's text only when it differs (each write is a change the
// page lays out and paints again).
function setText(el, t) { if (el.textContent !== t) el.textContent = t; }
function esc(s) { return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]); }
// Sets `box`'s content to `html` changing only the nodes that differ: a
// text, an attribute, or an element of another kind (replaced with what is
// under it). The parameter tables and the fitter's panel, drawn again
// with each curve and each status, then change their numbers' text nodes
// and are not built anew.
const patchTemplate = document.createElement("template");
function patchHTML(box, html) {
  patchTemplate.innerHTML = html;
  patchChildren(box, patchTemplate.content);
}
function patchChildren(live, next) {
  const a = live.childNodes, b = next.childNodes;
  for (let i = 0; i < b.length; i++) {
    const n = b[i], l = a[i];
    if (!l) live.appendChild(n.cloneNode(true));
    else if (l.nodeType !== n.nodeType || l.nodeName !== n.nodeName) live.replaceChild(n.cloneNode(true), l);
    else if (n.nodeType === Node.ELEMENT_NODE) {
      for (const { name, value } of n.attributes) if (l.getAttribute(name) !== value) l.setAttribute(name, value);
      for (const { name } of [...l.attributes]) if (!n.hasAttribute(name)) l.removeAttribute(name);
      patchChildren(l, n);
    } else if (l.data !== n.data) l.data = n.data;
  }
  while (a.length > b.length) live.removeChild(live.lastChild);
}

// ---------------------------------------------------------------- map
// A map's pixels are "cells": the latest row of each pixel and the selected
// parameter's value of each, kept in arrays indexed by cell number
// (y * cw + x; cw, ch: capacities, powers of two that grow with the map),
// with the image painted from them. A live map's cells are kept up to date
// row by row as frames arrive and a redraw repaints only the cells that
// changed (all of them when the colour range or the parameter changes: a
// loop over a Float64Array with a colour table), so a redraw of a 256 × 256
// map filling at 2,000 curves/s reads typed arrays, not 65,536 objects.
// A recording's time slider and the stage-position axes lay the cells out
// afresh on each redraw.
let mapGeom = null; // {box, W, H, cells, cellX, cellY, A, stage}: the map drawn last
const liveCells = new Map(); // map name -> cells, for maps drawn at least once
const EMPTY_RGBA = rgba32([235, 236, 240]);
const STATUS_CODES = ["ok", "flagged", "failed"]; // a status as a number: its index here
const STATUS_CODE_RGBA = Uint32Array.from(STATUS_CODES, (k) => STATUS_RGBA[k]);
function pow2(n) { let p = 1; while (p < n) p *= 2; return p; }
function newCells(gridded, uniform) {
  return {
    gridded, uniform,                // by grid index (else arrival order); all rows alike
    W: 1, H: 1, cw: 0, ch: 0,        // size in pixels; capacity
    rows: [],                        // cell -> latest row (or undefined)
    vals: new Float64Array(0),       // cell -> value of the parameter valId (NaN: none)
    valId: null, gen: 0,             // parameter of vals; bumped when vals are all recomputed
    filled: 0,                       // cells with a value
    dirty: [],                       // cells whose row changed since vals were brought up to date
    side: 1, count: 0, kOf: null,    // arrival-order layout: row width, rows placed, uid -> k
    stage: null,                     // over stage position: origin and steps, µm
    image: null, range: null,        // the painted image; the colour range and when it was taken
  };
}
// Room for W × H pixels; a wider map moves the cells, and their values are
// then all recomputed at the next redraw.
function reserve(c, W, H) {
  if (W <= c.cw && H <= c.ch) return;
  const cw = Math.max(c.cw, pow2(W)), ch = Math.max(c.ch, pow2(H));
  const rows = new Array(cw * ch);
  for (let y = 0; y < c.ch; y++) for (let x = 0; x < c.cw; x++) rows[y * cw + x] = c.rows[y * c.cw + x];
  c.rows = rows; c.vals = new Float64Array(cw * ch).fill(NaN); c.cw = cw; c.ch = ch;
  c.valId = null; c.dirty = [];
}
// Row r at pixel (x, y), unless the pixel already holds a later curve.
function cellsPut(c, x, y, r) {
  if (x >= c.W || y >= c.H) { c.W = Math.max(c.W, x + 1); c.H = Math.max(c.H, y + 1); reserve(c, c.W, c.H); }
  const i = y * c.cw + x, old = c.rows[i];
  if (old && old.uid !== r.uid && old.t_ms > r.t_ms) return;
  c.rows[i] = r;
  // A map not shown for long: recompute all its values when it is.
  if (c.dirty.length > c.rows.length / 4) { c.valId = null; c.dirty = []; }
  else if (c.valId !== null) c.dirty.push(i);
}
// The cells of map `name` from every row held (only the visible ones when
// onlyVisible): the latest row per pixel, by grid index when curves carry
// one, else the curve index laid out row by row in a square. The map keeps
// the size of all its curves while a recording's slider shows only some.
function buildCells(name, onlyVisible) {
  const rows = [];
  for (const r of S.rows.values()) if (r.mapName === name) rows.push(r);
  const gridded = rows.some((r) => r.grid);
  const c = newCells(gridded, rows.every((r) => !r.grid === !gridded));
  c.side = gridded ? 1 : Math.max(1, Math.ceil(Math.sqrt(rows.length)));
  if (!gridded) c.kOf = new Map();
  const at = (r, k) => r.grid || [k % c.side, Math.floor(k / c.side)];
  let W = 1, H = 1;
  rows.forEach((r, k) => { const g = at(r, k); W = Math.max(W, g[0] + 1); H = Math.max(H, g[1] + 1); });
  c.W = W; c.H = H; reserve(c, W, H);
  rows.forEach((r, k) => {
    if (c.kOf) c.kOf.set(r.uid, k);
    if (onlyVisible && !visible(r)) return;
    const g = at(r, k);
    cellsPut(c, g[0], g[1], r);
  });
  c.count = rows.length;
  return c;
}
// A new or changed row into its live map's cells (called for every row a
// frame brings). A map whose layout changes (a wider square of curves in
// arrival order, a curve with a grid index among ones without) is dropped
// and built again at its next redraw.
function cellsAddRow(r) {
  const c = liveCells.get(r.mapName);
  if (!c) return;
  if (!c.uniform || !r.grid !== !c.gridded) { liveCells.delete(r.mapName); return; }
  if (c.gridded) { cellsPut(c, r.grid[0], r.grid[1], r); return; }
  let k = c.kOf.get(r.uid);
  if (k === undefined) {
    k = c.count++;
    if (Math.ceil(Math.sqrt(c.count)) !== c.side) { liveCells.delete(r.mapName); return; }
    c.kOf.set(r.uid, k);
  }
  cellsPut(c, k % c.side, Math.floor(k / c.side), r);
}
// A row's value as a cell holds it: a number, a status's code, NaN for none.
function cellValue(r, model, p) {
  if (!r) return NaN;
  const v = valueOf(r, model, p);
  if (v === null) return NaN;
  return p.categorical ? STATUS_CODES.indexOf(v) : v;
}
// Brings the values up to date for the selected parameter; returns the
// cells whose value may have changed (null: all of them).
function cellsValues(c, model, p) {
  const id = model + "|" + p.key;
  if (c.valId !== id) {
    let filled = 0;
    for (let y = 0; y < c.H; y++) for (let x = 0, i = y * c.cw; x < c.W; x++, i++) {
      const v = cellValue(c.rows[i], model, p);
      c.vals[i] = v;
      if (v === v) filled++;
    }
    c.valId = id; c.gen++; c.filled = filled; c.dirty = [];
    return null;
  }
  const changed = c.dirty;
  for (const i of changed) {
    const was = c.vals[i], v = cellValue(c.rows[i], model, p);
    c.vals[i] = v;
    c.filled += (v === v) - (was === was);
  }
  c.dirty = [];
  return changed;
}
// The robust colour range: the 2nd and 98th percentiles of the values
// (of an even sample of 16,384 of them on a bigger map), in row order.
let rangeScratch = new Float64Array(0);
function cellsRange(c) {
  if (rangeScratch.length < c.W * c.H) rangeScratch = new Float64Array(pow2(c.W * c.H));
  let n = 0;
  for (let y = 0; y < c.H; y++) for (let x = 0, i = y * c.cw; x < c.W; x++, i++) { const v = c.vals[i]; if (isFinite(v)) rangeScratch[n++] = v; }
  const sorted = sortedSample(rangeScratch.subarray(0, n));
  let lo = percentile(sorted, 0.02), hi = percentile(sorted, 0.98);
  if (!(hi > lo)) { const d = Math.abs(lo) * 0.05 || 1; lo -= d; hi += d; }
  return [lo, hi];
}
// Paints the cells into their W × H image (row 0 at the bottom, as a
// stage's y axis), one 32-bit write per pixel (RGBA bytes, little endian):
// every pixel when the size, the values or the colour range changed since
// the last paint, else only the cells in `changed`.
function cellsPaint(c, changed, lo, hi, categorical) {
  let im = c.image;
  if (!im || im.W !== c.W || im.H !== c.H) {
    const off = im ? im.off : document.createElement("canvas");
    off.width = c.W; off.height = c.H;
    const img = new ImageData(c.W, c.H);
    im = c.image = { W: c.W, H: c.H, img, buf: new Uint32Array(img.data.buffer), off, ctx: off.getContext("2d"), gen: -1 };
  }
  const { W, H, buf } = im, vals = c.vals, cw = c.cw, span = hi - lo;
  const rgba = (v) => v !== v ? EMPTY_RGBA : categorical ? STATUS_CODE_RGBA[v]
    : LUT[Math.max(0, Math.min(255, Math.round(((v - lo) / span) * 255)))];
  if (changed === null || im.gen !== c.gen || im.lo !== lo || im.hi !== hi) {
    for (let y = 0; y < H; y++) {
      const out = (H - 1 - y) * W, at = y * cw;
      for (let x = 0; x < W; x++) buf[out + x] = rgba(vals[at + x]);
    }
    im.gen = c.gen; im.lo = lo; im.hi = hi;
  } else {
    if (!changed.length) return;
    for (const i of changed) { const x = i % cw, y = (i - x) / cw; buf[(H - 1 - y) * W + x] = rgba(vals[i]); }
  }
  im.ctx.putImageData(im.img, 0, 0);
}
// The row shown at pixel (x, y), if any.
function cellRow(c, x, y) {
  return x >= 0 && y >= 0 && x < c.W && y < c.H ? c.rows[y * c.cw + x] : undefined;
}
// The cells of map `name` as drawn now.
function mapCells(name) {
  if ($("map-axes").value === "stage" && S.staged.has(name)) return stageCells(name);
  if (S.timeMax !== null) return buildCells(name, true);
  let c = liveCells.get(name);
  if (!c) { c = buildCells(name, false); if (c.uniform) liveCells.set(name, c); }
  return c;
}
// For tests and tools: the map's pixels, "x,y" -> {g: [x, y], row}, and its size.
function mapPixels(name) {
  const c = mapCells(name), pixels = new Map();
  for (let y = 0; y < c.H; y++) for (let x = 0; x < c.W; x++) { const row = cellRow(c, x, y); if (row) pixels.set(x + "," + y, { g: [x, y], row }); }
  return { pixels, W: c.W, H: c.H, gridded: c.gridded, stage: c.stage };
}
// Cells over stage position: each axis's pitch is the median step between
// neighbouring distinct positions (steps under 1/1000 of the range, a
// stage's read-back jitter, do not count), and a curve goes to the cell
// nearest its position. A regular scan gives one cell per curve.
function stageAxis(vals) {
  if (!vals.length) return { lo: 0, p: 1, n: 1 };
  const u = [...new Set(vals)].sort((a, b) => a - b);
  const lo = u[0], hi = u[u.length - 1], steps = [];
  for (let i = 1; i < u.length; i++) if (u[i] - u[i - 1] > (hi - lo) / 1000) steps.push(u[i] - u[i - 1]);
  steps.sort((a, b) => a - b);
  const p = steps.length ? steps[Math.floor(steps.length / 2)] : 1;
  return { lo, p, n: Math.min(1024, Math.round((hi - lo) / p) + 1) };
}
function stageCells(name) {
  const rows = [];
  for (const r of S.rows.values()) if (r.mapName === name && r.pos_m) rows.push(r);
  const ax = stageAxis(rows.map((r) => r.pos_m[0] * 1e6)), ay = stageAxis(rows.map((r) => r.pos_m[1] * 1e6));
  const cellOf = (a, v) => Math.max(0, Math.min(a.n - 1, Math.round((v - a.lo) / a.p)));
  const c = newCells(true, false);
  c.W = ax.n; c.H = ay.n; reserve(c, ax.n, ay.n);
  for (const r of rows) if (visible(r)) cellsPut(c, cellOf(ax, r.pos_m[0] * 1e6), cellOf(ay, r.pos_m[1] * 1e6), r);
  c.stage = { x0: ax.lo, y0: ay.lo, px: ax.p, py: ay.p };
  return c;
}
// The colour range is taken again at most this often while values change
// (sorting the sample is the costly part of a redraw), and once more after
// they stopped changing.
const RANGE_EVERY_MS = 500;
function drawMap() {
  const c = $("map-canvas");
  const { w, h } = canvasSize(c);
  const name = $("map-select").value;
  const { model, p } = selectedParam();
  const info = $("map-info");
  if (!name || !S.models.size) { setupCanvas(c); info.textContent = "no curve yet"; info.dataset.filled = 0; mapGeom = null; return; }
  const cells = mapCells(name), { W, H, gridded, stage } = cells;
  const changed = cellsValues(cells, model, p);
  if (!p.categorical) {
    const now = performance.now(), r = cells.range;
    if (!r || r.gen !== cells.gen || ((r.stale || changed === null || changed.length) && now - r.t >= RANGE_EVERY_MS)) {
      cells.range = { gen: cells.gen, lohi: cellsRange(cells), t: now, stale: false };
    } else if (changed.length) r.stale = true;
    if (cells.range.stale) S.dirty.map = true; // taken at a later redraw
  }
  const [lo, hi] = p.categorical ? [0, 1] : cells.range.lohi;
  cellsPaint(cells, changed, lo, hi, p.categorical);
  // Pixel box, square cells.
  const cb = p.categorical ? 110 : 120;
  const avail = { w: w - 70 - cb, h: h - 60 };
  // Cells as wide and high as the stage's steps (square over grid index).
  const sx = stage ? stage.px : 1, sy = stage ? stage.py : 1;
  const unit = Math.max(1e-6, Math.min(avail.w / (W * sx), avail.h / (H * sy)));
  const cellX = unit * sx, cellY = unit * sy;
  const box = { x: 58, y: 10, w: cellX * W, h: cellY * H };
  // Only pixels changed since the last redraw of the same map, size,
  // parameter and colour range: the image again over its own place (and
  // its frame), the axes and the colour bar are already there.
  const key = [w, h, window.devicePixelRatio, W, H, lo, hi, cells.valId, $("map-axes").value].join("|");
  if (mapGeom && mapGeom.cells === cells && mapGeom.key === key) {
    const ctx = c.getContext("2d");
    ctx.clearRect(Math.floor(box.x) - 2, Math.floor(box.y) - 2, Math.ceil(box.w) + 5, Math.ceil(box.h) + 5);
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(cells.image.off, box.x, box.y, box.w, box.h);
    ctx.strokeStyle = "#555"; ctx.lineWidth = 1; ctx.strokeRect(box.x, box.y, box.w, box.h);
    mapInfo(cells, lo, hi, p);
    return;
  }
  const { ctx } = setupCanvas(c);
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(cells.image.off, box.x, box.y, box.w, box.h);
  // Integer ticks at pixel centres; over stage position, µm.
  const A = stage
    ? axes(ctx, box, [stage.x0 - stage.px / 2, stage.x0 + (W - 0.5) * stage.px], [stage.y0 - stage.py / 2, stage.y0 + (H - 0.5) * stage.py],
      "stage x (µm)", "stage y (µm)", { grid: false })
    : axes(ctx, box, [-0.5, W - 0.5], [-0.5, H - 0.5], gridded ? "grid column" : "curves in arrival order, " + W + " per row", gridded ? "grid row" : "row", { grid: false, xticks: Math.min(6, W), yticks: Math.min(5, H) });
  // Colour bar.
  const bar = { x: box.x + box.w + 18, y: box.y, w: 16, h: Math.min(box.h, 300) };
  ctx.textAlign = "left"; ctx.textBaseline = "middle"; ctx.fillStyle = "#222";
  if (p.categorical) {
    let y = bar.y + 8;
    for (const [k, col] of Object.entries(STATUS_COLOURS)) { ctx.fillStyle = col; ctx.fillRect(bar.x, y - 7, 14, 14); ctx.fillStyle = "#222"; ctx.fillText(k, bar.x + 20, y); y += 22; }
  } else {
    for (let i = 0; i < bar.h; i++) { const rgb = colour(1 - i / bar.h); ctx.fillStyle = "rgb(" + rgb.map(Math.round).join(",") + ")"; ctx.fillRect(bar.x, bar.y + i, bar.w, 1.5); }
    ctx.strokeStyle = "#555"; ctx.strokeRect(bar.x, bar.y, bar.w, bar.h);
    ctx.fillStyle = "#222";
    let widest = 0;
    for (const t of niceTicks(lo, hi, 7)) {
      const y = bar.y + bar.h * (1 - (t - lo) / (hi - lo)), text = tickText(t);
      ctx.fillText(text, bar.x + bar.w + 4, y);
      widest = Math.max(widest, ctx.measureText(text).width);
    }
    // Right of the widest tick label, inside the canvas.
    const right = Math.min(w - 8, Math.max(bar.x + bar.w + 58, bar.x + bar.w + 4 + widest + 14));
    ctx.save(); ctx.translate(right, bar.y + bar.h / 2); ctx.rotate(Math.PI / 2); ctx.textAlign = "center";
    ctx.fillText(p.label + (p.unit ? " (" + p.unit + ")" : ""), 0, 0); ctx.restore();
  }
  mapGeom = { box, W, H, cells, cellX, cellY, A, stage, key };
  mapInfo(cells, lo, hi, p);
}
// The line under the map: pixels filled, size, colour range.
function mapInfo(cells, lo, hi, p) {
  const info = $("map-info"), { W, H, stage, filled } = cells;
  info.dataset.filled = filled; info.dataset.width = W; info.dataset.height = H;
  info.dataset.axes = stage ? "stage" : "grid";
  setText(info, filled + " of " + W * H + " pixels filled (" + W + " × " + H + ")" +
    (stage ? " · stage steps " + fmt(stage.px, 3) + " × " + fmt(stage.py, 3) + " µm" : "") +
    (p.categorical ? "" : " · colour range " + fmt(lo, 3) + "–" + fmt(hi, 3) + " " + p.unit + " (2nd–98th percentile)") + " · click a pixel for its curve");
}
// Page coordinates of the centre of grid pixel (gx, gy), for tests and tools.
function pixelToClient(gx, gy) {
  if (!mapGeom) return null;
  const r = $("map-canvas").getBoundingClientRect(), g = mapGeom;
  return { x: r.left + g.box.x + (gx + 0.5) * g.cellX, y: r.top + g.box.y + (g.H - 1 - gy + 0.5) * g.cellY };
}
// Page coordinates of stage position (x, y) in m on a map drawn over stage position.
function stageToClient(x, y) {
  if (!mapGeom || !mapGeom.stage) return null;
  const r = $("map-canvas").getBoundingClientRect(), A = mapGeom.A;
  return { x: r.left + A.X(x * 1e6), y: r.top + A.Y(y * 1e6) };
}
$("map-canvas").addEventListener("click", (ev) => {
  if (!mapGeom) return;
  const r = ev.currentTarget.getBoundingClientRect(), g = mapGeom;
  const gx = Math.floor((ev.clientX - r.left - g.box.x) / g.cellX), gy = g.H - 1 - Math.floor((ev.clientY - r.top - g.box.y) / g.cellY);
  const row = cellRow(g.cells, gx, gy);
  if (row) pin(row);
});
async function pin(row) {
  if (row.session !== S.session) { S.pinned = rowAsDetail(row); S.dirty.curve = true; return; }
  try {
    const res = await fetch("/api/curve?n=" + row.n);
    S.pinned = res.ok ? await res.json() : rowAsDetail(row);
  } catch (e) { S.pinned = rowAsDetail(row); }
  S.pinned.session = row.session;
  S.dirty.curve = true;
}
// What the page knows of a curve it can no longer ask the view about.
function rowAsDetail(row) {
  return {
    n: row.n, curve_id: row.id, index: row.index, grid: row.grid, pos_m: row.pos_m, t_ms: row.t_ms, instrument: row.mapName,
    fits: Object.entries(row.fits).map(([m, f]) => Object.assign({ model: m, flags: f.flagged ? "flagged" : "", reason: "", n_points: "–" }, f)),
    fitted: [],
  };
}
$("follow").addEventListener("click", () => { S.pinned = null; S.dirty.curve = true; });
$("map-select").addEventListener("change", refreshAxesSelect);
$("map-axes").addEventListener("change", () => { S.dirty.map = true; });
$("history-x").addEventListener("change", () => { S.dirty.history = true; });
$("param-select").addEventListener("change", () => { S.dirty.map = S.dirty.history = true; });

// ---------------------------------------------------------------- history
// The history's points, one slot per row of S.order (the same index): the
// selected parameter's value (NaN: none; a status as its code), the fit's
// status code and the row's time. New rows are appended and changed rows
// (a final fit after the approach-stage one) recomputed, so a redraw reads
// typed arrays instead of building arrays of 65,536 points.
const hist = {
  id: null, model: null, key: null, n: 0,    // parameter of the slots; slots filled
  gen: 0,                                    // bumped when all slots are filled again
  sample: null,                              // sorted sample of the values for the percentiles
  ys: new Float64Array(0), st: new Uint8Array(0), ts: new Float64Array(0),
  xs: new Float64Array(0),                   // x as plotted last (NaN: not plotted)
  changed: [],                               // slots whose row changed since they were filled
  t0: 0,
};
const NO_STATUS = 255;
// A slot's row was replaced (called by applyFrame).
function historyChanged(pos) {
  if (pos >= hist.n) return;
  if (hist.changed.length > hist.n / 2) hist.id = null; // recompute them all
  else hist.changed.push(pos);
}
function historySlot(i, model, p) {
  const r = S.order[i], f = r.fits[model], v = valueOf(r, model, p);
  hist.ts[i] = r.t_ms;
  hist.st[i] = f ? STATUS_CODES.indexOf(statusClass(f)) : NO_STATUS;
  hist.ys[i] = v === null ? NaN : p.categorical ? STATUS_CODES.indexOf(v) : v;
}
// Brings the slots up to date with S.order for the selected parameter;
// returns how many were filled.
function historySync(model, p) {
  const id = model + "|" + p.key, n = S.order.length;
  if (hist.id !== id) { hist.id = id; hist.model = model; hist.key = p.key; hist.n = 0; hist.changed = []; hist.gen++; }
  const updated = hist.changed.length + n - hist.n;
  if (hist.ys.length < n) {
    const cap = pow2(n), grow = (a, T) => { const b = new T(cap); b.set(a.subarray(0, hist.n)); return b; };
    hist.ys = grow(hist.ys, Float64Array); hist.st = grow(hist.st, Uint8Array);
    hist.ts = grow(hist.ts, Float64Array); hist.xs = grow(hist.xs, Float64Array);
  }
  for (const i of hist.changed) if (i < hist.n) historySlot(i, model, p);
  hist.changed = [];
  for (let i = hist.n; i < n; i++) historySlot(i, model, p);
  hist.n = n;
  return updated;
}
let scatterCanvas = null, scatterImg = null;
const OK_RGBA = rgba32([31, 119, 180]);
const HISTORY_RGBA = Uint32Array.from(STATUS_CODES, (k) => k === "ok" ? OK_RGBA : STATUS_RGBA[k]);
// The plotted points (hist.xs not NaN) written into a transparent layer
// drawn over the axes (a canvas call per point is too slow for a
// 65,536-curve map; reading the canvas back is slow too), 2 × 2 device
// pixels each, coloured by status.
function scatterImage(c, A, box) {
  const dpr = window.devicePixelRatio || 1;
  const W = c.ctx.canvas.width, H = c.ctx.canvas.height;
  // A window too small to show the plot (a 1-pixel one; a CI machine's
  // page had such a moment, cause unknown) leaves the canvas without
  // pixels: nothing to draw, and an image of no pixels cannot be made.
  if (W < 1 || H < 1) return;
  if (!scatterImg || scatterImg.width !== W || scatterImg.height !== H) {
    scatterImg = new ImageData(W, H);
    if (!scatterCanvas) scatterCanvas = document.createElement("canvas");
    scatterCanvas.width = W; scatterCanvas.height = H;
  }
  const buf = new Uint32Array(scatterImg.data.buffer);
  buf.fill(0);
  const { xs, ys, st, n } = hist, ylo = box.y, yhi = box.y + box.h;
  // A.X and A.Y written out (the same arithmetic, so the same pixels).
  const [x0, x1] = A.xr, [y0, y1] = A.yr;
  for (let i = 0; i < n; i++) {
    const xv = xs[i];
    if (xv !== xv) continue;
    const px = box.x + ((xv - x0) / (x1 - x0)) * box.w, py = box.y + box.h - ((ys[i] - y0) / (y1 - y0)) * box.h;
    const x = Math.round(px * dpr) - 1, y = Math.round(Math.min(yhi, Math.max(ylo, py)) * dpr) - 1;
    if (x < 0 || y < 0 || x + 1 >= W || y + 1 >= H) continue;
    const k = y * W + x, col = HISTORY_RGBA[st[i]];
    buf[k] = buf[k + 1] = buf[k + W] = buf[k + W + 1] = col;
  }
  scatterCanvas.getContext("2d").putImageData(scatterImg, 0, 0);
  c.ctx.save(); c.ctx.setTransform(1, 0, 0, 1, 0, 0); c.ctx.drawImage(scatterCanvas, 0, 0); c.ctx.restore();
}
let histScratch = new Float64Array(0);
function drawHistory() {
  const { model, p } = selectedParam();
  setText($("history-param"), S.models.size ? "— " + model + " · " + p.label + (p.unit ? " (" + p.unit + ")" : "") : "");
  const updated = historySync(model, p);
  // Against curve number (arrival order of the curves shown, from 1) or
  // time since the first curve shown (s, the fitter's arrival times).
  const byTime = $("history-x").value === "time";
  const xlabel = byTime ? "time since the first curve (s)" : "curve number (arrival order)";
  const { n, ys, ts, xs } = hist, tMax = S.timeMax;
  let t0 = Infinity;
  if (byTime) for (let i = 0; i < n; i++) if ((tMax === null || ts[i] <= tMax) && ts[i] < t0) t0 = ts[i];
  hist.t0 = t0;
  // The points: their x, their x extent, and their values in order (for
  // the percentiles and the histogram).
  if (histScratch.length < n) histScratch = new Float64Array(pow2(n));
  let k = 0, points = 0, xlo = Infinity, xhi = -Infinity;
  for (let i = 0; i < n; i++) {
    if (tMax !== null && ts[i] > tMax) { xs[i] = NaN; continue; }
    k++;
    const y = ys[i];
    if (y !== y) { xs[i] = NaN; continue; }
    const x = byTime ? (ts[i] - t0) / 1000 : k;
    xs[i] = x; histScratch[points++] = y;
    if (x < xlo) xlo = x;
    if (x > xhi) xhi = x;
  }
  const vals = histScratch.subarray(0, points);
  const xr = extent(points ? [xlo, xhi] : [0, 1], 0.02);
  $("history-plot").dataset.x = byTime ? "time" : "number";
  $("history-plot").dataset.points = points;
  const c1 = setupCanvas($("history-plot"));
  const box = { x: 74, y: 10, w: c1.w - 90, h: c1.h - 60 };
  if (p.categorical) {
    const A = axes(c1.ctx, box, xr, [-0.5, 2.5], xlabel, "status", { yticks: 1 });
    c1.ctx.textAlign = "left";
    STATUS_CODES.forEach((name, code) => {
      c1.ctx.fillStyle = STATUS_COLOURS[name]; c1.ctx.beginPath();
      for (let i = 0; i < n; i++) if (ys[i] === code && xs[i] === xs[i]) c1.ctx.rect(A.X(xs[i]) - 1.5, A.Y(code) - 1.5, 3, 3);
      c1.ctx.fill();
    });
    const c2 = setupCanvas($("histogram-plot"));
    const counts = [0, 0, 0];
    for (const v of vals) counts[v]++;
    const hb = { x: 74, y: 10, w: c2.w - 90, h: c2.h - 60 };
    const B = axes(c2.ctx, hb, [-0.5, 2.5], [0, Math.max(1, ...counts) * 1.1], "status (ok · flagged · failed)", "curves", { xticks: 1 });
    counts.forEach((cnt, i) => { c2.ctx.fillStyle = STATUS_COLOURS[STATUS_CODES[i]]; c2.ctx.fillRect(B.X(i - 0.3), B.Y(cnt), B.X(i + 0.3) - B.X(i - 0.3), B.Y(0) - B.Y(cnt)); });
    return;
  }
  // The sorted sample for the percentiles, taken again as the map's colour
  // range is (at most every RANGE_EVERY_MS while values change).
  const now = performance.now(), q = hist.sample;
  if (!q || q.gen !== hist.gen || q.tMax !== tMax || ((q.stale || updated) && now - q.t >= RANGE_EVERY_MS)) {
    hist.sample = { sorted: sortedSample(vals), gen: hist.gen, tMax, t: now, stale: false };
  } else if (updated) q.stale = true;
  if (hist.sample.stale) S.dirty.history = true; // taken at a later redraw
  const sorted = hist.sample.sorted;
  let lo = percentile(sorted, 0.005), hi = percentile(sorted, 0.995);
  const yr = extent([lo, hi], 0.08);
  const A = axes(c1.ctx, box, xr, yr, xlabel, p.label + (p.unit ? " (" + p.unit + ")" : ""));
  scatterImage(c1, A, box);
  // Histogram over the robust range.
  const c2 = setupCanvas($("histogram-plot"));
  const hb = { x: 74, y: 10, w: c2.w - 90, h: c2.h - 60 };
  lo = percentile(sorted, 0.02); hi = percentile(sorted, 0.98);
  if (!(hi > lo)) { const d = Math.abs(lo) * 0.05 || 1; lo -= d; hi += d; }
  const bins = 30, counts = new Array(bins).fill(0);
  let outside = 0;
  for (let i = 0; i < points; i++) { const v = vals[i], b = Math.floor(((v - lo) / (hi - lo)) * bins); if (b >= 0 && b < bins) counts[b]++; else if (v === hi) counts[bins - 1]++; else outside++; }
  const B = axes(c2.ctx, hb, [lo, hi], [0, Math.max(1, ...counts) * 1.1], p.label + (p.unit ? " (" + p.unit + ")" : "") + " — 2nd to 98th percentile" + (outside ? ", " + outside + " outside" : ""), "curves");
  c2.ctx.fillStyle = "rgba(31,119,180,0.75)";
  counts.forEach((cnt, i) => { const x0 = B.X(lo + ((hi - lo) * i) / bins), x1 = B.X(lo + ((hi - lo) * (i + 1)) / bins); c2.ctx.fillRect(x0 + 0.5, B.Y(cnt), x1 - x0 - 1, B.Y(0) - B.Y(cnt)); });
}
// The history's point of curve `id` as plotted last, {x, y}, for tests and tools.
function historyPoint(id) {
  for (let i = hist.n - 1; i >= 0; i--) {
    if (S.order[i].id !== id || hist.xs[i] !== hist.xs[i]) continue;
    const y = hist.ys[i];
    return { x: hist.xs[i], y: hist.key === "status" ? STATUS_CODES[y] : y, model: hist.model, key: hist.key };
  }
  return null;
}

// ---------------------------------------------------------------- fitter, events, settings
function bytes(n) { if (n === null || n === undefined) return "–"; const u = ["B", "KiB", "MiB", "GiB"]; let i = 0; while (n >= 1024 && i < 3) { n /= 1024; i++; } return n.toFixed(i ? 1 : 0) + " " + u[i]; }
function drawFitter() {
  const box = $("fitters");
  const ids = Object.keys(S.fitters);
  const badge = $("fitter-state");
  if (S.mode && S.mode.kind === "live" && $("conn").dataset.state === "connected") {
    const up = ids.filter((id) => S.fitters[id].alive);
    if (!ids.length) { badge.dataset.state = "none"; badge.textContent = "no fitter seen yet"; }
    else if (up.length) { badge.dataset.state = "up"; badge.textContent = "fitter " + up.join(", ") + " running"; }
    else { badge.dataset.state = "down"; badge.textContent = "fitter " + ids.join(", ") + " disconnected — waiting for it"; S.configFrom = null; }
  }
  let html = "";
  if (S.feedError) html += '<div class="reason">' + esc(S.feedError) + "</div>";
  if (S.progress) html += '<div class="sub" id="progress">' + esc(S.progress) + "</div>";
  for (const id of ids) {
    const f = S.fitters[id], s = f.status;
    html += "<h3>" + esc(id) + ' <span class="thin">' + (f.alive ? "running" : "disconnected") + (s ? " · afmfit " + esc(s.version) + " · up " + fmt(s.uptime_s, 3) + " s" : "") + "</span></h3>";
    if (!s) { html += '<div class="sub">no status reply yet</div>'; continue; }
    const c = s.counters, L = s.latency;
    const rows = [
      ["segments in", fmt(s.segments_per_s, 3) + " /s", c.segments_received + " total, " + c.segments_rejected + " rejected"],
      ["fits out", fmt(s.fits_per_s, 3) + " /s", c.fits_published + " total, " + c.fits_failed + " not ok"],
      ["queues", "intake " + s.queue_intake + " · fit " + s.queue_fit + (s.log.file ? " · log " + (s.log.queue_depth || 0) : ""), "segments · curves" + (s.log.file ? " · messages" : "") + " waiting" + (s.log.queue_waits ? "; " + s.log.queue_waits + " waited for the log's disk" : "")],
      ["latency", "p50 " + fmt(L.p50_ms, 3) + " ms · p99 " + fmt(L.p99_ms, 3) + " ms", "max " + fmt(L.max_ms, 3) + " ms, " + L.count + " fits"],
      ["shed / dropped", c.curves_shed + " curves shed · " + c.segments_dropped + " segments dropped", c.approach_fits_coalesced + " approach fits coalesced, " + c.seq_gaps + " sequence gaps"],
      ["MCAP log", s.log.file ? esc(s.log.file) : "off", (f.log_bytes !== undefined && f.log_bytes !== null ? bytes(f.log_bytes) + " · " : "") + s.log.messages_written + " written, " + s.log.messages_dropped + " dropped, " + s.log.errors + " errors"],
    ];
    html += '<table class="fitter" data-fitter="' + esc(id) + '"><tbody>' + rows.map((r) => "<tr><td>" + r[0] + '</td><td class="v">' + r[1] + '</td><td class="u">' + r[2] + "</td></tr>").join("") + "</tbody></table>";
    if (s.log.last_error) html += '<div class="reason">log: ' + esc(s.log.last_error) + "</div>";
    if (s.last_errors.length) html += '<div class="sub">last errors:</div><ul class="reason">' + s.last_errors.slice(-5).reverse().map((e) => "<li>" + esc(e) + "</li>").join("") + "</ul>";
  }
  if (!ids.length && S.mode && S.mode.kind === "live") html += '<div class="sub">waiting for a fitter on zenoh…</div>';
  patchHTML(box, html);
  const st = S.stats;
  $("view-stats").textContent = (st.viewers_connected || 0) + (st.viewers_connected === 1 ? " browser" : " browsers") + " connected" +
    (st.frames_per_s_each ? " (" + (+st.frames_per_s_each.toFixed(1)) + " updates/s" + (st.viewers_connected > 1 ? " each" : "") + ")" : "") + ", " + (st.viewers_dropped || 0) + " dropped for not reading · " +
    (st.messages_received || 0) + " messages received, " + (st.messages_dropped || 0) + " dropped by the view" + (st.curves_forgotten ? " · " + st.curves_forgotten + " old curves forgotten" : "");
  $("view-stats").dataset.viewersDropped = st.viewers_dropped || 0;
}
// The events list, newest first, at most 60: new events are put at its
// top and the oldest taken off its end, so that a fitter telling of a
// failed fit a few times a second changes a few items, not the list (a
// rebuilt list was 240 of the page's 630 objects to lay out again at each
// frame). The list is built anew only when the recording slider changed
// which events are shown.
let eventsShown = [];
function eventItem(e) {
  const li = document.createElement("li");
  li.className = e.level;
  li.innerHTML = '<span class="code">' + esc(e.code) + "</span> " + new Date(e.time_ns / 1e6).toLocaleTimeString() +
    (e.instrument ? " · " + esc(e.instrument) : "") + (e.curve_id ? " · " + esc(e.curve_id) : "") + " — " + esc(e.message);
  return li;
}
function drawEvents() {
  const want = S.events.filter((e) => S.timeMax === null || e.time_ns / 1e6 <= S.timeMax).slice(0, 60);
  const ol = $("events");
  // want = [new events..., the events shown (their newest part)]?
  const k = eventsShown.length ? want.indexOf(eventsShown[0]) : -1;
  let tail = k >= 0 && ol.children.length === eventsShown.length;
  for (let j = 0; tail && k + j < want.length; j++) tail = want[k + j] === eventsShown[j];
  if (tail) {
    for (let i = k - 1; i >= 0; i--) ol.insertBefore(eventItem(want[i]), ol.firstChild);
    while (ol.children.length > want.length) ol.lastChild.remove();
  } else {
    ol.replaceChildren(...want.map(eventItem));
  }
  eventsShown = want;
}
function drawConfig() {
  $("config").textContent = S.pipeline ? JSON.stringify(S.pipeline, null, 2) : "(not known yet)";
}
async function loadConfig() {
  try {
    const res = await fetch("/api/config");
    const j = await res.json();
    if (j.pipeline) { S.pipeline = j.pipeline; drawConfig(); }
    S.configFrom = j.fitter || null;
    $("config-note").textContent = j.refused ? j.reason :
      (S.mode && S.mode.kind !== "live" ? "as used for these fits (read-only)" :
        (j.editable ? "of fitter " + j.fitter + "; changes allowed with the token" : "of fitter " + j.fitter + " · read-only (the view was started without --allow-config)"));
  } catch (e) { /* shown on the next frame */ }
}
$("config-token").value = S.token;
$("config-apply").addEventListener("click", async () => {
  const out = $("config-result");
  let patch;
  try { patch = JSON.parse($("config-patch").value); } catch (e) { out.dataset.outcome = "refused"; out.textContent = "not JSON: " + e.message; return; }
  const token = $("config-token").value.trim();
  try {
    const res = await fetch("/api/config", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ token, patch }) });
    const j = await res.json();
    if (j.refused) { out.dataset.outcome = "refused"; out.textContent = j.reason; }
    else { out.dataset.outcome = "applied"; out.textContent = "applied to fitter " + j.fitter; S.pipeline = j.pipeline; drawConfig(); }
  } catch (e) { out.dataset.outcome = "refused"; out.textContent = "no answer: " + e; }
});

// ---------------------------------------------------------------- recording slider
let tRange = [0, 0];
function updateSlider() {
  let lo = Infinity, hi = -Infinity;
  for (const r of S.rows.values()) { lo = Math.min(lo, r.t_ms); hi = Math.max(hi, r.t_ms); }
  if (!isFinite(lo)) return;
  tRange = [lo, hi];
  sliderMoved();
}
function sliderMoved() {
  const v = Number($("time").value) / 1000;
  S.timeMax = v >= 1 ? null : tRange[0] + (tRange[1] - tRange[0]) * v;
  const t = S.timeMax === null ? tRange[1] : S.timeMax;
  const shown = [...S.rows.values()].filter(visible).length;
  $("time-label").textContent = new Date(t).toLocaleTimeString() + " (+" + fmt((t - tRange[0]) / 1000, 4) + " s) · " + shown + " curves";
  // Latest curve at the slider time.
  let best = null;
  for (const r of S.rows.values()) if (visible(r) && (!best || r.t_ms >= best.t_ms)) best = r;
  if (best && !S.pinned && (!S.latest || S.latest.n !== best.n)) {
    fetch("/api/curve?n=" + best.n).then((r) => r.json()).then((d) => { S.latest = d; S.dirty.curve = true; }).catch(() => {});
  }
  S.dirty.map = S.dirty.history = true; drawEvents();
}
$("time").addEventListener("input", sliderMoved);
$("time-end").addEventListener("click", () => { $("time").value = 1000; sliderMoved(); });

// ---------------------------------------------------------------- frame loop
// Draws what changed, in animation frames asked for only when something
// did, and all of it in one frame per tick: each change of the page's
// text or canvases costs Chromium a whole frame of style, layout, paint
// and compositing (a text changed 60 times a second took 15 % of a core
// in headless Chromium here), so the latest curve, the fitter's numbers,
// the curve count and one of the map and the history (taking turns) are
// drawn together, at most every max(100 ms, 8 × what a tick took). Drawing
// then takes at most about an eighth of the page's time on any machine:
// on a box whose cores a fitter at capacity keeps busy a tick takes
// several times longer (the page waits for a core) and the page draws
// less often instead of falling behind. A click (a curve chosen) is drawn
// at the next frame.
const frameTimes = [];
const drawTimes = { map: [], history: [] };
const SHARE = 8, TICK_MS = 100;
// Moving average of a tick's wall-clock time, ms.
let tickCost = 0, lastTick = -1e9, lastWasMap = false;
function loop(now) {
  framePending = false;
  const d = S.dirty;
  const every = Math.max(TICK_MS, SHARE * tickCost);
  const due = now - lastTick >= every;
  if (!d.curve && !due) {
    if (d.latest || d.fitter || d.events || d.counts || d.map || d.history) wakeIn(lastTick + every - now);
    return;
  }
  const t0 = performance.now();
  if (d.curve || d.latest) { d.curve = d.latest = false; drawCurve(); }
  if (due) {
    lastTick = now;
    if (d.fitter) { d.fitter = false; drawFitter(); }
    if (d.events) { d.events = false; drawEvents(); }
    if (d.counts) {
      d.counts = false;
      setText($("counts"), S.rows.size + " curves");
      $("counts").dataset.count = S.rows.size;
    }
    if (d.map || d.history) {
      // Never both in one tick (each is the heavy part of a big map's
      // frame); when both wait, they take turns.
      const mapFirst = d.map && (!d.history || !lastWasMap);
      const t = performance.now();
      if (mapFirst) { d.map = false; lastWasMap = true; drawMap(); drawTimes.map.push(performance.now() - t); }
      else { d.history = false; lastWasMap = false; drawHistory(); drawTimes.history.push(performance.now() - t); }
      if (drawTimes.map.length > 2000) drawTimes.map.shift();
      if (drawTimes.history.length > 2000) drawTimes.history.shift();
    }
  }
  const dt = performance.now() - t0;
  if (due) tickCost = tickCost === 0 ? dt : 0.8 * tickCost + 0.2 * dt;
  if (dt > 0.01) { frameTimes.push(dt); if (frameTimes.length > 2000) frameTimes.shift(); }
  // What is left (drawn meanwhile, or the other of map and history) waits
  // for the next tick: a timer, not a frame per vsync.
  if (d.latest || d.fitter || d.events || d.counts || d.map || d.history) wakeIn(Math.max(0, lastTick + Math.max(TICK_MS, SHARE * tickCost) - now));
}
window.addEventListener("resize", () => { S.dirty.map = S.dirty.history = S.dirty.curve = true; });
window.afmView = { state: S, pixelToClient, stageToClient, historyPoint, frameTimes, drawTimes, applyFrame, drawMap, drawHistory, mapPixels, patchHTML };
connect();
wake();
