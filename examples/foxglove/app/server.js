// A static server for the app check: the host page, React, the Studio bundle,
// the layout and the MCAP log, with the byte ranges Studio's remote-file
// reader asks for. `startServer(files)` → Promise<{ url, close }>.
"use strict";
const fs = require("fs");
const http = require("http");
const path = require("path");

const TYPES = {
  ".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
  ".json": "application/json", ".wasm": "application/wasm", ".png": "image/png",
  ".ttf": "font/ttf", ".mcap": "application/octet-stream", ".map": "application/json",
};

// routes: { "/prefix/": directory, "/exact": file }
function startServer(routes, host = "127.0.0.1") {
  const resolve = (urlPath) => {
    if (routes[urlPath] && !urlPath.endsWith("/")) return routes[urlPath];
    for (const [prefix, dir] of Object.entries(routes)) {
      if (prefix.endsWith("/") && urlPath.startsWith(prefix)) {
        const rel = decodeURIComponent(urlPath.slice(prefix.length));
        const file = path.join(dir, rel);
        if (!file.startsWith(path.resolve(dir))) return undefined;
        return file;
      }
    }
    return undefined;
  };
  const server = http.createServer((req, res) => {
    const urlPath = new URL(req.url, "http://x").pathname;
    const file = resolve(urlPath === "/" ? "/index.html" : urlPath);
    let stat;
    try { stat = file && fs.statSync(file); } catch { stat = undefined; }
    if (!stat || !stat.isFile()) { res.writeHead(404); res.end("not found"); return; }
    const headers = {
      "Content-Type": TYPES[path.extname(file)] || "application/octet-stream",
      "Accept-Ranges": "bytes", "Cache-Control": "no-store",
      "Access-Control-Allow-Origin": "*",
    };
    const range = /^bytes=(\d*)-(\d*)$/.exec(req.headers.range || "");
    if (range) {
      let start = range[1] === "" ? stat.size - Number(range[2]) : Number(range[1]);
      let end = range[1] === "" || range[2] === "" ? stat.size - 1 : Number(range[2]);
      end = Math.min(end, stat.size - 1);
      if (start > end || start < 0) { res.writeHead(416, { "Content-Range": `bytes */${stat.size}` }); res.end(); return; }
      res.writeHead(206, { ...headers, "Content-Range": `bytes ${start}-${end}/${stat.size}`, "Content-Length": end - start + 1 });
      if (req.method === "HEAD") { res.end(); return; }
      fs.createReadStream(file, { start, end }).pipe(res);
      return;
    }
    res.writeHead(200, { ...headers, "Content-Length": stat.size });
    if (req.method === "HEAD") { res.end(); return; }
    fs.createReadStream(file).pipe(res);
  });
  return new Promise((ok, fail) => {
    server.once("error", fail);
    server.listen(0, host, () => ok({
      url: `http://${host}:${server.address().port}`,
      close: () => new Promise((done) => server.close(done)),
    }));
  });
}

function appRoutes(extra = {}) {
  const here = __dirname;
  const nm = path.join(here, "node_modules");
  return {
    "/index.html": path.join(here, "index.html"),
    "/boot.js": path.join(here, "boot.js"),
    "/react/": path.join(nm, "react", "umd"),
    "/react-dom/": path.join(nm, "react-dom", "umd"),
    "/studio/": path.join(nm, "@foxglove", "studio-base", "assets"),
    ...extra,
  };
}

module.exports = { startServer, appRoutes };
