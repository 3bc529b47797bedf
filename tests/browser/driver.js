// Drives headless Chromium for tests/view.rs: one JSON command per line on
// stdin, one JSON answer per line on stdout ({"ok": true, "value": ...} or
// {"ok": false, "error": "..."}). The Rust test decides what to check.
//
//   node driver.js USER_DATA_DIR
//   {"goto": "http://127.0.0.1:8080/"}
//   {"wait": "document.querySelector('#conn').dataset.state === 'connected'", "timeout": 20000}
//   {"eval": "document.title"}
//   {"click": [x, y]}                   page coordinates
//   {"clickSel": "#config-apply"}
//   {"fill": ["#config-token", "abc"]}
//   {"shot": "/path/file.png", "full": true}
//   {"viewport": [width, height]}      CSS px
//   {"trace": "start"} … {"trace": "stop"}      the main thread's long tasks and time per kind of work
//   {"profile": "start"} … {"profile": "stop"}  the page's JavaScript self time per function
//   {"quit": true}
"use strict";
const { chromium } = require("playwright-core");
const readline = require("readline");
const { startTrace, startProfile } = require("./cdp_trace");

(async () => {
  const userDataDir = process.argv[2];
  const ctx = await chromium.launchPersistentContext(userDataDir, {
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: true,
    viewport: { width: 1400, height: 1250 },
    args: [
      "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
      "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
    ],
  });
  const page = ctx.pages()[0] || (await ctx.newPage());
  const errors = [];
  // The stack too: a failure on another machine then says where.
  page.on("pageerror", (e) => errors.push(e && e.stack ? String(e.stack) : String(e)));
  const stops = {};
  const say = (o) => process.stdout.write(JSON.stringify(o) + "\n");
  say({ ok: true, value: "ready" });
  const rl = readline.createInterface({ input: process.stdin });
  for await (const line of rl) {
    if (!line.trim()) continue;
    let c;
    try { c = JSON.parse(line); } catch (e) { say({ ok: false, error: "bad command: " + e }); continue; }
    try {
      let value = null;
      if (c.goto) await page.goto(c.goto);
      else if (c.wait) {
        const h = await page.waitForFunction(c.wait, null, { timeout: c.timeout || 20000, polling: 100 });
        value = await h.jsonValue();
      } else if (c.eval) value = await page.evaluate(c.eval);
      else if (c.click) await page.mouse.click(c.click[0], c.click[1]);
      else if (c.clickSel) await page.click(c.clickSel);
      else if (c.fill) await page.fill(c.fill[0], c.fill[1]);
      else if (c.viewport) await page.setViewportSize({ width: c.viewport[0], height: c.viewport[1] });
      else if (c.shot) await page.screenshot({ path: c.shot, fullPage: !!c.full });
      else if (c.trace || c.profile) {
        const kind = c.trace ? "trace" : "profile", what = c[kind];
        if (what === "start") stops[kind] = await (kind === "trace" ? startTrace : startProfile)(await ctx.newCDPSession(page));
        else if (stops[kind]) { value = await stops[kind](); delete stops[kind]; }
        else throw new Error(kind + " stop without start");
      }
      else if (c.quit) { say({ ok: true, value: errors }); break; }
      say({ ok: true, value, errors });
    } catch (e) {
      say({ ok: false, error: String(e && e.message ? e.message : e), errors });
    }
  }
  await ctx.close();
  process.exit(0);
})().catch((e) => {
  process.stdout.write(JSON.stringify({ ok: false, error: "driver: " + e }) + "\n");
  process.exit(1);
});
