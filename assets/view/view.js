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
  history: { xs: [], ys: [], ids: [] }, // the points of the last history drawn
  dirty: { map: true, history: true, curve: true, fitter: true },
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
  mapCache.clear();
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
      else S.order[pos] = r;
      S.rows.set(uid, r);
      const cached = mapCache.get(r.mapName);
      if (cached && cached.complete) cacheRow(r);
      if (r.pos_m && !S.staged.has(r.mapName)) { S.staged.add(r.mapName); refreshAxesSelect(); }
      for (const m of Object.keys(r.fits)) {
        if (!S.models.has(m)) { S.models.add(m); refreshParamSelect(); }
      }
    }
    S.dirty.map = S.dirty.history = true;
    if (S.order.length > MAX_ROWS * 1.25) trimRows();
    $("counts").textContent = S.rows.size + " curves";
    $("counts").dataset.count = S.rows.size;
    if (S.mode && S.mode.kind === "recording") updateSlider();
  }
  if (f.latest) {
    f.latest.session = S.session;
    S.latest = f.latest;
    if (!S.pinned && !(S.mode && S.mode.kind === "recording")) S.dirty.curve = true;
  }
  if (f.events) {
    for (const e of f.events) S.events.unshift(e);
    S.events.length = Math.min(S.events.length, 100);
    drawEvents();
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
  ws.onclose = () => {
    setConn("disconnected");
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
function setupCanvas(c) {
  const dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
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
// Draws axes with ticks and labels in box {x, y, w, h}; returns value->pixel maps.
function axes(ctx, box, xr, yr, xlabel, ylabel, opts = {}) {
  const X = (v) => box.x + ((v - xr[0]) / (xr[1] - xr[0])) * box.w;
  const Y = (v) => box.y + box.h - ((v - yr[0]) / (yr[1] - yr[0])) * box.h;
  ctx.strokeStyle = "#c9ced8"; ctx.lineWidth = 1; ctx.fillStyle = "#333";
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  for (const t of niceTicks(xr[0], xr[1], opts.xticks || 6)) {
    const x = X(t);
    if (opts.grid !== false) { ctx.beginPath(); ctx.moveTo(x, box.y); ctx.lineTo(x, box.y + box.h); ctx.stroke(); }
    if (!opts.noXLabels) ctx.fillText(fmt(t, 3), x, box.y + box.h + 4);
  }
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  for (const t of niceTicks(yr[0], yr[1], opts.yticks || 5)) {
    const y = Y(t);
    if (opts.grid !== false) { ctx.beginPath(); ctx.moveTo(box.x, y); ctx.lineTo(box.x + box.w, y); ctx.stroke(); }
    ctx.fillText(fmt(t, 3), box.x - 5, y);
  }
  ctx.strokeStyle = "#555"; ctx.strokeRect(box.x, box.y, box.w, box.h);
  ctx.fillStyle = "#222"; ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  if (xlabel) ctx.fillText(xlabel, box.x + box.w / 2, box.y + box.h + 36);
  if (ylabel) {
    ctx.save(); ctx.translate(box.x - 48, box.y + box.h / 2); ctx.rotate(-Math.PI / 2);
    ctx.textBaseline = "top"; ctx.fillText(ylabel, 0, -8); ctx.restore();
  }
  return { X, Y };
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
  $("curve-title").textContent = S.pinned ? "Selected curve" : "Latest curve";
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
function drawParams(d) {
  const box = $("params");
  if (!d) { box.innerHTML = ""; return; }
  const models = [...S.models];
  let html = "";
  for (const fit of d.fits) {
    const r = fit; // FitMsg is flattened: result fields at top level
    const cls = r.status !== "ok" ? "failed" : r.flags ? "flagged" : "ok";
    const col = MODEL_COLOURS[Math.max(0, models.indexOf(r.model)) % MODEL_COLOURS.length];
    html += '<div class="fitblock" data-model="' + esc(r.model) + '" data-stage="' + r.stage + '" data-status="' + esc(r.status) + '">';
    html += '<h3><span class="swatch" style="background:' + col + '"></span>' + esc(r.model) +
      ' <span class="st">— ' + (r.stage === "approach" ? "approach-stage fit (final fit follows)" : "final fit") +
      ' · <span class="status-' + cls + '">' + (cls === "ok" ? "ok" : cls === "flagged" ? "flagged" : "failed: " + esc(r.status)) + "</span></span></h3>";
    if (r.reason) html += '<div class="reason">' + esc(r.reason) + "</div>";
    if (r.flags) html += '<div class="flags">flags: ' + esc(r.flags.split(";").join(", ")) + "</div>";
    html += "<table><tbody>";
    for (const [key, label, unit, scale] of DETAIL) {
      const v = r[key];
      if (v === null || v === undefined) continue;
      const se = r[key + "_stderr"];
      const txt = fmt(v * scale) + (se !== null && se !== undefined ? " ± " + fmt(se * scale, 2) : "");
      html += '<tr><td>' + label + '</td><td class="v" data-model="' + esc(r.model) + '" data-param="' + key +
        '" data-value="' + v + '">' + txt + '</td><td class="u">' + unit + "</td></tr>";
    }
    html += "<tr><td>points fitted</td><td class=\"v\">" + r.n_points + "</td><td class=\"u\"></td></tr>";
    html += "</tbody></table></div>";
  }
  box.innerHTML = html;
}
function esc(s) { return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]); }

// ---------------------------------------------------------------- map
let mapGeom = null; // {box, W, H, pixels: Map(key -> row)}
// Live maps are kept up to date row by row (a full rebuild per redraw was
// too slow at 65,536 curves); a recording's slider rebuilds them.
const mapCache = new Map(); // map name -> {pixels, W, H, gridded, count}
function cacheRow(r) {
  if (!r.grid || S.timeMax !== null) { mapCache.delete(r.mapName); return; }
  let c = mapCache.get(r.mapName);
  if (!c) { c = { pixels: new Map(), W: 1, H: 1, gridded: true, complete: false }; mapCache.set(r.mapName, c); }
  const g = r.grid, k = g[0] + "," + g[1], old = c.pixels.get(k);
  if (!old || old.row.uid === r.uid || old.row.t_ms <= r.t_ms) c.pixels.set(k, { g, row: r });
  c.W = Math.max(c.W, g[0] + 1); c.H = Math.max(c.H, g[1] + 1);
}
function mapPixels(name) {
  if ($("map-axes").value === "stage" && S.staged.has(name)) return mapPixelsStage(name);
  const cached = mapCache.get(name);
  if (cached && cached.complete && S.timeMax === null) return cached;
  const built = mapPixelsBuild(name);
  if (built.gridded && S.timeMax === null) { built.complete = true; mapCache.set(name, built); }
  return built;
}
function mapPixelsBuild(name) {
  // The latest visible row per pixel; grid index when curves carry one,
  // else the curve index laid out row by row in a square.
  // The map keeps the size of all its curves while a recording's slider
  // shows only some of them.
  const rows = [];
  for (const r of S.rows.values()) if (r.mapName === name) rows.push(r);
  let W = 1, H = 1;
  const gridded = rows.some((r) => r.grid);
  let side = 1;
  if (!gridded) side = Math.max(1, Math.ceil(Math.sqrt(rows.length)));
  const pixels = new Map();
  let k0 = -1;
  for (const r of rows) {
    k0++;
    const g = r.grid || [k0 % side, Math.floor(k0 / side)];
    W = Math.max(W, g[0] + 1); H = Math.max(H, g[1] + 1);
    if (!visible(r)) continue;
    const k = g[0] + "," + g[1];
    const old = pixels.get(k);
    if (!old || old.row.t_ms <= r.t_ms) pixels.set(k, { g, row: r });
  }
  return { pixels, W, H, gridded };
}
// Cells over stage position: each axis's pitch is the median step between
// neighbouring distinct positions (steps under 1/1000 of the range, a
// stage's read-back jitter, do not count), and a curve goes to the cell
// nearest its position. A regular scan gives one cell per curve.
function stageAxis(vals) {
  const u = [...new Set(vals)].sort((a, b) => a - b);
  const lo = u[0], hi = u[u.length - 1], steps = [];
  for (let i = 1; i < u.length; i++) if (u[i] - u[i - 1] > (hi - lo) / 1000) steps.push(u[i] - u[i - 1]);
  steps.sort((a, b) => a - b);
  const p = steps.length ? steps[Math.floor(steps.length / 2)] : 1;
  return { lo, p, n: Math.min(1024, Math.round((hi - lo) / p) + 1) };
}
function mapPixelsStage(name) {
  const rows = [];
  for (const r of S.rows.values()) if (r.mapName === name && r.pos_m) rows.push(r);
  const ax = stageAxis(rows.map((r) => r.pos_m[0] * 1e6)), ay = stageAxis(rows.map((r) => r.pos_m[1] * 1e6));
  const cellOf = (a, v) => Math.max(0, Math.min(a.n - 1, Math.round((v - a.lo) / a.p)));
  const pixels = new Map();
  for (const r of rows) {
    if (!visible(r)) continue;
    const g = [cellOf(ax, r.pos_m[0] * 1e6), cellOf(ay, r.pos_m[1] * 1e6)], k = g[0] + "," + g[1];
    const old = pixels.get(k);
    if (!old || old.row.t_ms <= r.t_ms) pixels.set(k, { g, row: r });
  }
  return { pixels, W: ax.n, H: ay.n, gridded: true, stage: { x0: ax.lo, y0: ay.lo, px: ax.p, py: ay.p } };
}
function drawMap() {
  const c = $("map-canvas");
  const { ctx, w, h } = setupCanvas(c);
  const name = $("map-select").value;
  const { model, p } = selectedParam();
  const info = $("map-info");
  if (!name || !S.models.size) { info.textContent = "no curve yet"; info.dataset.filled = 0; mapGeom = null; return; }
  const { pixels, W, H, gridded, stage } = mapPixels(name);
  const vals = [];
  for (const px of pixels.values()) { const v = valueOf(px.row, model, p); if (!p.categorical && v !== null && isFinite(v)) vals.push(v); }
  const sortedVals = sortedSample(vals);
  let lo = percentile(sortedVals, 0.02), hi = percentile(sortedVals, 0.98);
  if (!(hi > lo)) { const d = Math.abs(lo) * 0.05 || 1; lo -= d; hi += d; }
  // Pixel box, square cells.
  const cb = p.categorical ? 110 : 120;
  const avail = { w: w - 70 - cb, h: h - 60 };
  // Cells as wide and high as the stage's steps (square over grid index).
  const sx = stage ? stage.px : 1, sy = stage ? stage.py : 1;
  const unit = Math.max(1e-6, Math.min(avail.w / (W * sx), avail.h / (H * sy)));
  const cellX = unit * sx, cellY = unit * sy;
  const box = { x: 58, y: 10, w: cellX * W, h: cellY * H };
  const img = ctx.createImageData(W, H);
  // One 32-bit write per pixel (RGBA bytes, little endian), colours from tables.
  const buf = new Uint32Array(img.data.buffer);
  buf.fill(rgba32([235, 236, 240]));
  let filled = 0;
  const span = hi - lo;
  for (const px of pixels.values()) {
    const v = valueOf(px.row, model, p);
    if (v === null) continue;
    filled++;
    // Row 0 at the bottom, as a stage's y axis.
    const i = (H - 1 - px.g[1]) * W + px.g[0];
    buf[i] = p.categorical ? STATUS_RGBA[v] : LUT[Math.max(0, Math.min(255, Math.round(((v - lo) / span) * 255)))];
  }
  const off = document.createElement("canvas"); off.width = W; off.height = H;
  off.getContext("2d").putImageData(img, 0, 0);
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(off, box.x, box.y, box.w, box.h);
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
    for (const t of niceTicks(lo, hi, 7)) { const y = bar.y + bar.h * (1 - (t - lo) / (hi - lo)); ctx.fillText(fmt(t, 3), bar.x + bar.w + 4, y); }
    ctx.save(); ctx.translate(bar.x + bar.w + 58, bar.y + bar.h / 2); ctx.rotate(Math.PI / 2); ctx.textAlign = "center";
    ctx.fillText(p.label + (p.unit ? " (" + p.unit + ")" : ""), 0, 0); ctx.restore();
  }
  mapGeom = { box, W, H, pixels, cellX, cellY, A, stage };
  info.dataset.filled = filled; info.dataset.width = W; info.dataset.height = H;
  info.dataset.axes = stage ? "stage" : "grid";
  info.textContent = filled + " of " + W * H + " pixels filled (" + W + " × " + H + ")" +
    (stage ? " · stage steps " + fmt(stage.px, 3) + " × " + fmt(stage.py, 3) + " µm" : "") +
    (p.categorical ? "" : " · colour range " + fmt(lo, 3) + "–" + fmt(hi, 3) + " " + p.unit + " (2nd–98th percentile)") + " · click a pixel for its curve";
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
  const px = g.pixels.get(gx + "," + gy);
  if (px) pin(px.row);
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
const OK_RGBA = rgba32([31, 119, 180]);
let scatterCanvas = null;
function scatterImage(c, n, xOf, yOf, colourOf) {
  const dpr = window.devicePixelRatio || 1;
  const W = c.ctx.canvas.width, H = c.ctx.canvas.height;
  // A transparent layer drawn over the axes (reading the canvas back is slow).
  const img = new ImageData(W, H);
  const buf = new Uint32Array(img.data.buffer);
  for (let i = 0; i < n; i++) {
    const x = Math.round(xOf(i) * dpr) - 1, y = Math.round(yOf(i) * dpr) - 1, col = colourOf(i);
    if (x < 0 || y < 0 || x + 1 >= W || y + 1 >= H) continue;
    const k = y * W + x;
    buf[k] = buf[k + 1] = buf[k + W] = buf[k + W + 1] = col;
  }
  if (!scatterCanvas) scatterCanvas = document.createElement("canvas");
  scatterCanvas.width = W; scatterCanvas.height = H;
  scatterCanvas.getContext("2d").putImageData(img, 0, 0);
  c.ctx.save(); c.ctx.setTransform(1, 0, 0, 1, 0, 0); c.ctx.drawImage(scatterCanvas, 0, 0); c.ctx.restore();
}
function drawHistory() {
  const { model, p } = selectedParam();
  $("history-param").textContent = S.models.size ? "— " + model + " · " + p.label + (p.unit ? " (" + p.unit + ")" : "") : "";
  // Against curve number (arrival order, from 1) or time since the first
  // curve shown (s, the fitter's arrival times).
  const byTime = $("history-x").value === "time";
  const xlabel = byTime ? "time since the first curve (s)" : "curve number (arrival order)";
  let t0 = Infinity;
  if (byTime) for (const r of S.order) if (visible(r) && r.t_ms < t0) t0 = r.t_ms;
  const xs = [], ys = [], cls = [], ids = [];
  let k = 0;
  for (const r of S.order) {
    if (!visible(r)) continue;
    k++;
    const v = valueOf(r, model, p);
    if (v === null) continue;
    xs.push(byTime ? (r.t_ms - t0) / 1000 : k); ys.push(v); cls.push(statusClass(r.fits[model])); ids.push(r.id);
  }
  S.history = { xs, ys, ids, model, key: p.key };
  $("history-plot").dataset.x = byTime ? "time" : "number";
  $("history-plot").dataset.points = xs.length;
  const c1 = setupCanvas($("history-plot"));
  const box = { x: 74, y: 10, w: c1.w - 90, h: c1.h - 60 };
  if (p.categorical) {
    const code = { ok: 0, flagged: 1, failed: 2 };
    const A = axes(c1.ctx, box, extent(xs.length ? xs : [0, 1], 0.02), [-0.5, 2.5], xlabel, "status", { yticks: 1 });
    c1.ctx.textAlign = "left";
    for (const [k, col] of Object.entries(STATUS_COLOURS)) {
      c1.ctx.fillStyle = col; c1.ctx.beginPath();
      for (let i = 0; i < xs.length; i++) if (ys[i] === k) c1.ctx.rect(A.X(xs[i]) - 1.5, A.Y(code[k]) - 1.5, 3, 3);
      c1.ctx.fill();
    }
  } else {
    const sorted = sortedSample(ys);
    let lo = percentile(sorted, 0.005), hi = percentile(sorted, 0.995);
    const yr = extent([lo, hi], 0.08);
    const A = axes(c1.ctx, box, extent(xs.length ? xs : [0, 1], 0.02), yr, xlabel, p.label + (p.unit ? " (" + p.unit + ")" : ""));
    // Points written into an image (a canvas call per point is too slow
    // for a 65,536-curve map), 2 × 2 device pixels each.
    scatterImage(c1, xs.length, (i) => A.X(xs[i]), (i) => Math.min(box.y + box.h, Math.max(box.y, A.Y(ys[i]))),
      (i) => cls[i] === "ok" ? OK_RGBA : STATUS_RGBA[cls[i]]);
    // Histogram over the robust range.
    const c2 = setupCanvas($("histogram-plot"));
    const hb = { x: 74, y: 10, w: c2.w - 90, h: c2.h - 60 };
    lo = percentile(sorted, 0.02); hi = percentile(sorted, 0.98);
    if (!(hi > lo)) { const d = Math.abs(lo) * 0.05 || 1; lo -= d; hi += d; }
    const n = 30, bins = new Array(n).fill(0);
    let outside = 0;
    for (const v of ys) { const b = Math.floor(((v - lo) / (hi - lo)) * n); if (b >= 0 && b < n) bins[b]++; else if (v === hi) bins[n - 1]++; else outside++; }
    const B = axes(c2.ctx, hb, [lo, hi], [0, Math.max(1, ...bins) * 1.1], p.label + (p.unit ? " (" + p.unit + ")" : "") + " — 2nd to 98th percentile" + (outside ? ", " + outside + " outside" : ""), "curves");
    c2.ctx.fillStyle = "rgba(31,119,180,0.75)";
    bins.forEach((cnt, i) => { const x0 = B.X(lo + ((hi - lo) * i) / n), x1 = B.X(lo + ((hi - lo) * (i + 1)) / n); c2.ctx.fillRect(x0 + 0.5, B.Y(cnt), x1 - x0 - 1, B.Y(0) - B.Y(cnt)); });
    return;
  }
  const c2 = setupCanvas($("histogram-plot"));
  const counts = { ok: 0, flagged: 0, failed: 0 };
  for (const v of ys) counts[v]++;
  const hb = { x: 74, y: 10, w: c2.w - 90, h: c2.h - 60 };
  const B = axes(c2.ctx, hb, [-0.5, 2.5], [0, Math.max(1, ...Object.values(counts)) * 1.1], "status (ok · flagged · failed)", "curves", { xticks: 1 });
  Object.entries(counts).forEach(([k, cnt], i) => { c2.ctx.fillStyle = STATUS_COLOURS[k]; c2.ctx.fillRect(B.X(i - 0.3), B.Y(cnt), B.X(i + 0.3) - B.X(i - 0.3), B.Y(0) - B.Y(cnt)); });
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
      ["queues", "intake " + s.queue_intake + " · fit " + s.queue_fit, "segments · curves waiting"],
      ["latency", "p50 " + fmt(L.p50_ms, 3) + " ms · p99 " + fmt(L.p99_ms, 3) + " ms", "max " + fmt(L.max_ms, 3) + " ms, " + L.count + " fits"],
      ["shed / dropped", c.curves_shed + " curves shed · " + c.segments_dropped + " segments dropped", c.approach_fits_coalesced + " approach fits coalesced, " + c.seq_gaps + " sequence gaps"],
      ["MCAP log", s.log.file ? esc(s.log.file) : "off", (f.log_bytes !== undefined && f.log_bytes !== null ? bytes(f.log_bytes) + " · " : "") + s.log.messages_written + " written, " + s.log.messages_dropped + " dropped, " + s.log.errors + " errors"],
    ];
    html += '<table class="fitter" data-fitter="' + esc(id) + '"><tbody>' + rows.map((r) => "<tr><td>" + r[0] + '</td><td class="v">' + r[1] + '</td><td class="u">' + r[2] + "</td></tr>").join("") + "</tbody></table>";
    if (s.log.last_error) html += '<div class="reason">log: ' + esc(s.log.last_error) + "</div>";
    if (s.last_errors.length) html += '<div class="sub">last errors:</div><ul class="reason">' + s.last_errors.slice(-5).reverse().map((e) => "<li>" + esc(e) + "</li>").join("") + "</ul>";
  }
  if (!ids.length && S.mode && S.mode.kind === "live") html += '<div class="sub">waiting for a fitter on zenoh…</div>';
  box.innerHTML = html;
  const st = S.stats;
  $("view-stats").textContent = (st.viewers_connected || 0) + " browsers connected, " + (st.viewers_dropped || 0) + " dropped for not reading · " +
    (st.messages_received || 0) + " messages received, " + (st.messages_dropped || 0) + " dropped by the view" + (st.curves_forgotten ? " · " + st.curves_forgotten + " old curves forgotten" : "");
  $("view-stats").dataset.viewersDropped = st.viewers_dropped || 0;
}
function drawEvents() {
  $("events").innerHTML = S.events.filter((e) => S.timeMax === null || e.time_ns / 1e6 <= S.timeMax).slice(0, 60).map((e) =>
    '<li class="' + e.level + '"><span class="code">' + esc(e.code) + "</span> " + new Date(e.time_ns / 1e6).toLocaleTimeString() +
    (e.instrument ? " · " + esc(e.instrument) : "") + (e.curve_id ? " · " + esc(e.curve_id) : "") + " — " + esc(e.message) + "</li>").join("");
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
// Draws what changed, the map and history at most 10 times a second.
const frameTimes = [];
const drawTimes = { map: [], history: [] };
let lastHeavy = 0, lastWasMap = false;
function loop(now) {
  const t0 = performance.now();
  if (S.dirty.curve) { S.dirty.curve = false; drawCurve(); }
  if (S.dirty.fitter) { S.dirty.fitter = false; drawFitter(); }
  if (now - lastHeavy > 100 && (S.dirty.map || S.dirty.history)) {
    lastHeavy = now;
    // Never both in one frame (each is the heavy part of a big map's
    // frame); when both wait, they take turns.
    const mapFirst = S.dirty.map && (!S.dirty.history || !lastWasMap);
    if (mapFirst) { S.dirty.map = false; lastWasMap = true; const t = performance.now(); drawMap(); drawTimes.map.push(performance.now() - t); }
    else if (S.dirty.history) { S.dirty.history = false; lastWasMap = false; const t = performance.now(); drawHistory(); drawTimes.history.push(performance.now() - t); }
  }
  const dt = performance.now() - t0;
  if (dt > 0.01) { frameTimes.push(dt); if (frameTimes.length > 2000) frameTimes.shift(); }
  requestAnimationFrame(loop);
}
window.addEventListener("resize", () => { S.dirty.map = S.dirty.history = S.dirty.curve = true; });
// The history's point of curve `id`, {x, y} as plotted, for tests and tools.
function historyPoint(id) {
  const i = S.history.ids.lastIndexOf(id);
  return i < 0 ? null : { x: S.history.xs[i], y: S.history.ys[i], model: S.history.model, key: S.history.key };
}
window.afmView = { state: S, pixelToClient, stageToClient, historyPoint, frameTimes, drawTimes, applyFrame, drawMap, drawHistory, mapPixels };
connect();
requestAnimationFrame(loop);
