#!/usr/bin/env python3
"""Benchmark of `afmfit watch` (run by scripts/bench_watch.sh, which makes
the Python venv and picks the binary).

(a) Latency from a file being complete on disk (renamed into place) to
    its final fits being received: JPK single-curve files (the shipped
    tests/data/fmt-jpk-fd_spot3-0192.jpk-force under new names) written at
    a fixed rate into a watched folder, the watcher publishing to an
    `afmfit serve` on loopback (default models, so a curve's latency is
    that of its last final fit), with the operating system's notifications
    and with `--poll`. p50, p99, max, and the fitter's own share (its
    `received_ns` to `fitted_ns`), so the watcher's is the rest.
(b) The watcher's CPU while idle over a folder of many existing files
    (tiny files in 100 sub-folders, already there at its first start):
    CPU seconds from /proc/PID/stat over a quiet window after the ready
    line, with notifications and with `--poll`; also the start-up time
    (walk and state file) and the peak RSS.

Prints one line per measurement, then a JSON summary. Linux only (/proc).
"""
import argparse
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

REPO = Path(__file__).resolve().parents[1]
JPK = REPO / "tests/data/fmt-jpk-fd_spot3-0192.jpk-force"
MODELS = 2  # the fitter's default models (kvm, hertz_para)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(xs, q):
    xs = sorted(xs)
    if not xs:
        return float("nan")
    return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))]


def start_watch(exe, dirs, port, state, poll, work):
    cmd = [exe, "watch", *map(str, dirs), "--connect", f"tcp/127.0.0.1:{port}",
           "--instrument", "bench", "--state", str(state)]
    if poll:
        cmd += ["--poll", poll]
    err = open(work / f"watch-{'poll' if poll else 'notify'}.stderr", "ab")
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
    line = p.stdout.readline()
    if not line.startswith("afmfit watch: watching"):
        p.kill()
        sys.exit(f"bench_watch: the watcher did not start: {line!r} (see {err.name})")
    # Drain the rest so the watcher never blocks on a full pipe.
    threading.Thread(target=p.stdout.read, daemon=True).start()
    return p, time.monotonic() - t0


def stop(p):
    p.send_signal(2)
    try:
        p.wait(timeout=30)
    except subprocess.TimeoutExpired:
        p.kill()


def cpu_s(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def peak_rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmHWM"):
                return int(line.split()[1])
    return 0


def latency(exe, port, session, files, rate, poll, work):
    folder = work / f"lat-{'poll' if poll else 'notify'}"
    folder.mkdir()
    done = {}
    fitting = []  # the fitter's own share: segment received to fit published, ms
    lock = threading.Lock()

    def on_fit(sample):
        fit = json.loads(sample.payload.to_bytes())
        if fit.get("stage") != "final":
            return
        now = time.monotonic()
        with lock:
            fitting.append((fit["fitted_ns"] - fit["received_ns"]) * 1e-6)
            n, _ = done.get(fit["curve_id"], (0, now))
            done[fit["curve_id"]] = (n + 1, now)

    sub = session.declare_subscriber("afm/bench/fits/*", on_fit)
    watch, _ = start_watch(exe, [folder], port, work / f"state-{folder.name}.json", poll, work)
    data = JPK.read_bytes()
    complete = {}
    t0 = time.monotonic()
    for i in range(files):
        name = f"bench_{i:05d}.jpk-force"
        tmp = folder / (name + ".part")
        tmp.write_bytes(data)
        os.replace(tmp, folder / name)
        complete[f"{name}#0"] = time.monotonic()
        # A fixed rate, not a fixed pause: late writes catch up.
        ahead = t0 + (i + 1) / rate - time.monotonic()
        if ahead > 0:
            time.sleep(ahead)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        with lock:
            if sum(1 for n, _ in done.values() if n >= MODELS) >= files:
                break
        time.sleep(0.1)
    stop(watch)
    sub.undeclare()
    with lock:
        lat = [(done[c][1] - t) * 1e3 for c, t in complete.items() if done.get(c, (0,))[0] >= MODELS]
    return {
        "mode": f"--poll {poll}" if poll else "notifications",
        "files": files, "rate_per_s": rate, "received": len(lat),
        "p50_ms": round(pct(lat, 50), 1), "p99_ms": round(pct(lat, 99), 1),
        "max_ms": round(max(lat), 1) if lat else None,
        "fitter_p50_ms": round(pct(fitting, 50), 1),
    }


def idle(exe, port, n_files, seconds, poll, work):
    folder = work / "idle"
    if not folder.exists():
        small = (REPO / "examples/data/synth_001.csv").read_bytes()[:200]
        per = max(1, n_files // 100)
        for d in range(100):
            sub = folder / f"cell {d:02d}"
            sub.mkdir(parents=True)
            for i in range(per):
                (sub / f"c{i:05d}.csv").write_bytes(small)
    state = work / f"state-idle-{'poll' if poll else 'notify'}.json"
    watch, startup = start_watch(exe, [folder], port, state, poll, work)
    time.sleep(2)
    c0, t0 = cpu_s(watch.pid), time.monotonic()
    time.sleep(seconds)
    c1, t1 = cpu_s(watch.pid), time.monotonic()
    rss = peak_rss_kb(watch.pid)
    stop(watch)
    return {
        "mode": f"--poll {poll}" if poll else "notifications",
        "existing_files": sum(1 for _ in folder.rglob("*.csv")),
        "startup_s": round(startup, 2), "window_s": round(t1 - t0, 1),
        "cpu_percent_of_one_core": round(100 * (c1 - c0) / (t1 - t0), 2),
        "peak_rss_mb": round(rss / 1024, 1),
        "state_file_mb": round(state.stat().st_size / 2**20, 1) if state.exists() else None,
    }


def main():
    ap = argparse.ArgumentParser(description="afmfit watch benchmark")
    ap.add_argument("--afmfit", required=True)
    ap.add_argument("--files", type=int, default=500)
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--poll", default="500ms")
    ap.add_argument("--idle-files", type=int, default=100_000)
    ap.add_argument("--idle-seconds", type=float, default=10.0)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="afmfit-bench-watch-"))
    port = free_port()
    serve = subprocess.Popen(
        [args.afmfit, "serve", "--listen", f"tcp/127.0.0.1:{port}", "--id", "bench",
         "--log-dir", str(work / "logs")],
        stdout=subprocess.DEVNULL, stderr=open(work / "serve.stderr", "wb"))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    results = {"latency": [], "idle": []}
    try:
        time.sleep(1.5)
        session = zenoh.open(conf)
        for poll in (None, args.poll):
            r = latency(args.afmfit, port, session, args.files, args.rate, poll, work)
            print(f"latency {r['mode']}: {r['received']}/{r['files']} files at {r['rate_per_s']}/s, "
                  f"p50 {r['p50_ms']} ms, p99 {r['p99_ms']} ms, max {r['max_ms']} ms "
                  f"(the fitter's own share, received to published: p50 {r['fitter_p50_ms']} ms)", flush=True)
            results["latency"].append(r)
        for poll in (None, args.poll):
            r = idle(args.afmfit, port, args.idle_files, args.idle_seconds, poll, work)
            print(f"idle {r['mode']}: {r['existing_files']} existing files, start {r['startup_s']} s, "
                  f"CPU {r['cpu_percent_of_one_core']} % of a core over {r['window_s']} s, "
                  f"peak RSS {r['peak_rss_mb']} MB, state {r['state_file_mb']} MB", flush=True)
            results["idle"].append(r)
        session.close()
    finally:
        serve.send_signal(2)
        try:
            serve.wait(timeout=30)
        except subprocess.TimeoutExpired:
            serve.kill()
        shutil.rmtree(work, ignore_errors=True)
    print(json.dumps(results))


if __name__ == "__main__":
    main()
