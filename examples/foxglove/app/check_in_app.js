// Opens examples/foxglove/afmfit.json in the Foxglove Studio web app with a
// real afmfit MCAP log or a live `afmfit serve --foxglove`, headless, and
// screenshots it. The layout goes in through the app's own Layouts → Import
// layout button (the browser's file picker is answered with afmfit.json).
//
//   node check_in_app.js --log FILE.mcap --shot OUT.png [--layout afmfit.json]
//   node check_in_app.js --ws ws://127.0.0.1:8765 --shot OUT.png [--wait-ms 8000] [--ready-file F]
//
// --ready-file: written once the layout is in (live: start streaming then).
//
// Prints one JSON line: coloured pixels in each plot, the text of the two
// Raw Messages panels, the app's problems (a topic it cannot read), page
// errors. Exits non-zero when a panel shows no data or a topic the layout
// uses is refused.
"use strict";
const path = require("path");
const { chromium } = require("playwright-core");
const { startServer, appRoutes } = require("./server.js");

function args() {
  const a = { layout: path.join(__dirname, "..", "afmfit.json"), waitMs: 8000 };
  const v = process.argv.slice(2);
  for (let i = 0; i < v.length; i++) {
    const k = v[i];
    const next = () => { if (i + 1 >= v.length) throw new Error(`${k} needs a value`); return v[++i]; };
    if (k === "--log") a.log = path.resolve(next());
    else if (k === "--ws") a.ws = next();
    else if (k === "--shot") a.shot = path.resolve(next());
    else if (k === "--layout") a.layout = path.resolve(next());
    else if (k === "--wait-ms") a.waitMs = Number(next());
    else if (k === "--ready-file") a.readyFile = path.resolve(next());
    else throw new Error(`unknown argument ${k}`);
  }
  if (!!a.log === !!a.ws) throw new Error("give one of --log FILE.mcap or --ws URL");
  if (!a.shot) throw new Error("--shot OUT.png is needed");
  return a;
}

(async () => {
  const a = args();
  const srv = await startServer(appRoutes({ "/log.mcap": a.log || "/nonexistent", "/layout.json": a.layout }));
  const userDataDir = require("fs").mkdtempSync(path.join(require("os").tmpdir(), "afmfit-foxglove-"));
  const ctx = await chromium.launchPersistentContext(userDataDir, {
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: true,
    viewport: { width: 1600, height: 1000 },
    args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
      "--disable-component-update", "--disable-sync", "--no-first-run"],
  });
  const page = ctx.pages()[0] || (await ctx.newPage());
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  if (process.env.AFMFIT_FOXGLOVE_CONSOLE) page.on("console", (m) => console.error("console:", m.type(), m.text().slice(0, 400)));
  // The app's "Import layout" asks the File System Access API for a file.
  await page.addInitScript(() => {
    window.showOpenFilePicker = async () => {
      const text = await (await fetch("/layout.json")).text();
      return [{ getFile: async () => new File([text], "afmfit.json", { type: "application/json" }) }];
    };
  });
  const q = a.log
    ? `ds=remote-file&ds.url=${encodeURIComponent(srv.url + "/log.mcap")}`
    : `ds=foxglove-websocket&ds.url=${encodeURIComponent(a.ws)}`;
  await page.goto(`${srv.url}/?${q}`);
  await page.click('button[title="Layouts"]', { timeout: 60000 });
  await page.click('button[title="Import layout"]');
  await page.getByText("Eapp (Pa)").first().waitFor({ timeout: 30000 });
  if (a.readyFile) require("fs").writeFileSync(a.readyFile, "ready\n");
  if (a.log) {
    // Seek to the end of the log: the latest curve and fit, every point of the series.
    // The scrubber is the bar above the playback buttons; click its right
    // end until the playhead has moved (the log may still be loading).
    const seekBack = page.locator('button[title="Seek backward"]');
    await page.waitForFunction(() => !document.querySelector('button[title="Seek backward"]').disabled, null, { timeout: 60000 });
    const clock = () => page.evaluate(() => document.querySelector('button[title="Seek backward"]')
      .closest("div").parentElement.parentElement.innerText);
    const before = await clock();
    for (let i = 0; i < 20 && (await clock()) === before; i++) {
      const b = await seekBack.boundingBox();
      await page.mouse.click(page.viewportSize().width - 14, b.y + b.height / 2 - 33);
      await page.waitForTimeout(1000);
    }
  }
  await page.waitForTimeout(a.waitMs);
  await page.mouse.move(5, 5);
  await page.screenshot({ path: a.shot });

  // Coloured (series) pixels in each plot panel, found by its legend label.
  const plots = {};
  for (const label of ["measured (nN)", "Eapp (Pa)", "η (Pa·s)", "E (Pa)"]) {
    const panel = page.locator(".mosaic-window", { has: page.getByText(label, { exact: true }) }).first();
    const box = await panel.boundingBox();
    const png = await page.screenshot({ clip: { x: box.x, y: box.y + 70, width: box.width, height: box.height - 70 } });
    plots[label] = await page.evaluate(async (b64) => {
      const img = await createImageBitmap(await (await fetch("data:image/png;base64," + b64)).blob());
      const c = new OffscreenCanvas(img.width, img.height);
      const g = c.getContext("2d");
      g.drawImage(img, 0, 0);
      const d = g.getImageData(0, 0, img.width, img.height).data;
      // Series pixels (saturated colours) and the rows they span: a flat
      // line at 0 spans a few rows, a curve or a scatter many.
      let px = 0;
      const rows = new Set();
      for (let i = 0; i < d.length; i += 4) {
        const mx = Math.max(d[i], d[i + 1], d[i + 2]), mn = Math.min(d[i], d[i + 1], d[i + 2]);
        if (mx - mn > 60) { px++; rows.add(Math.floor(i / 4 / img.width)); }
      }
      return { px, rows: rows.size };
    }, png.toString("base64"));
  }
  const raw = await page.evaluate(() => [...document.querySelectorAll(".mosaic-window")]
    .map((w) => w.innerText).filter((t) => t.includes("@")));
  await page.click('button[title="Data source"]');
  await page.waitForTimeout(500);
  const problemsTab = page.getByText("Problems", { exact: true });
  let problems = [];
  if (await problemsTab.count()) {
    await problemsTab.first().click();
    await page.waitForTimeout(500);
    problems = await page.evaluate(() => document.body.innerText.split("\n")
      .filter((l) => /^(Error|Received|Unsupported)/.test(l)));
  }
  const fit = raw.find((t) => t.includes("afmfit.Fit")) || "";
  const events = raw.find((t) => t.includes("afmfit.Event")) || "";
  const missing = [];
  for (const [label, n] of Object.entries(plots)) {
    if (n.rows < 20) missing.push(`plot "${label}" shows no data (${n.px} coloured px over ${n.rows} rows)`);
  }
  if (!/Eapp_Pa\s+\d/.test(fit)) missing.push("Raw Messages shows no afmfit.Fit with an Eapp_Pa value");
  // Live, the fitter's events are those published while the app is
  // connected (`started` came before); the log holds them all.
  if (a.log && !/code\s+"/.test(events)) missing.push("Raw Messages shows no afmfit.Event");
  // The raw segments (CBOR) are in the log for re-fitting, not for Foxglove.
  const unexpected = problems.filter((p) => !/\/segments .*Unsupported encoding cbor/.test(p));
  for (const p of unexpected) missing.push("problem: " + p);
  console.log(JSON.stringify({ ok: missing.length === 0, missing, plots, problems, errors,
    fit: fit.slice(0, 300), events: events.slice(0, 300) }));
  process.exitCode = missing.length === 0 ? 0 : 1;
  await ctx.close();
  await srv.close();
})().catch((e) => { console.error("check_in_app: " + (e && e.stack ? e.stack : e)); process.exit(1); });
