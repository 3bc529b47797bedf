// A trace and a CPU profile of a page's main thread over the DevTools
// protocol, summarised: shared by map_bench.js (--trace, --profile) and
// driver.js (the "trace" and "profile" commands of tests/view.rs).
"use strict";
const path = require("path");

// Starts a timeline trace on `cdp` (a CDP session of the page); stop() ends
// it and returns { long_tasks, trace_ms }: what each task over 50 ms on the
// renderer's main thread was made of (top 4 parts), and the main thread's
// time per kind of work (top 30), in ms.
async function startTrace(cdp) {
  const events = [];
  const onData = (d) => events.push(...d.value);
  cdp.on("Tracing.dataCollected", onData);
  await cdp.send("Tracing.start", { traceConfig: { includedCategories: ["devtools.timeline", "disabled-by-default-devtools.timeline"] }, transferMode: "ReportEvents" });
  return async function stop() {
    const ended = new Promise((r) => cdp.once("Tracing.tracingComplete", r));
    await cdp.send("Tracing.end");
    await ended;
    cdp.off("Tracing.dataCollected", onData);
    // The renderer's main thread: the thread of the most FunctionCall events.
    const threads = new Map();
    for (const e of events) if (e.name === "FunctionCall") threads.set(e.pid + ":" + e.tid, (threads.get(e.pid + ":" + e.tid) || 0) + 1);
    if (!threads.size) return { long_tasks: [], trace_ms: [] };
    const main = [...threads].sort((a, b) => b[1] - a[1])[0][0];
    const total = new Map();
    for (const e of events) {
      if (e.pid + ":" + e.tid !== main || e.ph !== "X" || !e.dur) continue;
      const d = e.args && e.args.data, k = e.name === "FunctionCall" && d ? "FunctionCall " + (d.functionName || "?") + ":" + (d.lineNumber || 0) : e.name;
      total.set(k, (total.get(k) || 0) + e.dur / 1000);
    }
    const mine = events.filter((e) => e.pid + ":" + e.tid === main && e.ph === "X" && e.dur).sort((a, b) => a.ts - b.ts);
    const long = [];
    for (const t of mine) {
      if (t.name !== "RunTask" || t.dur < 50000) continue;
      const parts = new Map();
      for (const e of mine) {
        if (e.ts < t.ts || e.ts >= t.ts + t.dur || e === t || e.name === "RunTask" || e.name.startsWith("V8.GC_")) continue;
        const d = e.args && e.args.data, k = e.name === "FunctionCall" && d ? d.functionName : e.name;
        parts.set(k, (parts.get(k) || 0) + e.dur / 1000);
      }
      long.push(Math.round(t.dur / 1000) + " ms: " + [...parts].sort((a, b) => b[1] - a[1]).slice(0, 4).map(([k, v]) => k + " " + Math.round(v)).join(", "));
    }
    // Layouts: how many objects each laid out (of the page's), summed.
    let layouts = 0, dirty = 0, objects = 0, partial = 0;
    for (const e of events) {
      if (e.pid + ":" + e.tid !== main || e.name !== "Layout" || e.ph !== "X") continue;
      const b = (e.args && e.args.beginData) || {};
      layouts++; dirty += b.dirtyObjects || 0; objects += b.totalObjects || 0; partial += b.partialLayout ? 1 : 0;
    }
    return { layouts: { count: layouts, dirty_objects_mean: layouts ? Math.round(dirty / layouts) : 0, total_objects_mean: layouts ? Math.round(objects / layouts) : 0, partial }, long_tasks: long.slice(0, 40), trace_ms: [...total].sort((a, b) => b[1] - a[1]).slice(0, 30).map(([k, v]) => k + " " + Math.round(v)) };
  };
}

// Starts the sampling profiler (1 ms); stop() returns the top 25
// functions by self time ("name file:line N ms").
async function startProfile(cdp) {
  await cdp.send("Profiler.enable");
  await cdp.send("Profiler.setSamplingInterval", { interval: 1000 });
  await cdp.send("Profiler.start");
  return async function stop() {
    const { profile } = await cdp.send("Profiler.stop");
    const self = new Map(), dt = new Map();
    profile.samples.forEach((id, i) => dt.set(id, (dt.get(id) || 0) + (profile.timeDeltas[i] || 0)));
    for (const n of profile.nodes) {
      const k = (n.callFrame.functionName || "(anonymous)") + " " + path.basename(n.callFrame.url || "") + ":" + n.callFrame.lineNumber;
      self.set(k, (self.get(k) || 0) + (dt.get(n.id) || 0) / 1000);
    }
    return [...self].sort((a, b) => b[1] - a[1]).slice(0, 25).map(([k, v]) => k + " " + Math.round(v) + " ms");
  };
}

module.exports = { startTrace, startProfile };
