#!/usr/bin/env bash
# Do viewers slow the fitter? The streaming benchmark's runs
# (scripts/bench_stream.sh: afmfit serve with its MCAP log, afmfit-replay
# synth:200:1000 at a fixed rate, KVM and Hertz) at 500 and 2,000 curves/s,
# each with 0 and with 20 viewers that really read every frame
# (tests/browser/viewers.js: WebSocket clients of the page served by
# `afmfit serve --http`, acknowledging each frame as the page does; or,
# with KIND=foxglove, Foxglove clients of `--foxglove` subscribed to every
# channel). A fresh fitter per run, its page on in every run.
#
#   scripts/bench_view.sh [SECONDS] [page|foxglove]   # default 60 s, page
#
# Prints each run's replay report, then one table: curves/s sent and
# fitted, final-fit latency p50/p99, curves shed, and the viewers' frames
# (total, fewest per viewer), viewers closed by the server, and the
# server's own counts (page: viewers dropped, feed messages dropped;
# foxglove: messages skipped, clients dropped).
#
# Each run also records the fitter process's CPU seconds over the replay
# (utime + stime from /proc, in all and by thread name: the afmfit-view*
# and afmfit-foxglove threads serve the page and the Foxglove clients, at
# `serve --view-priority`), the viewer processes' own CPU seconds, so that the
# serving's cost is measured apart from the viewers', and the machine's
# busy and steal time (the hypervisor's, which no process here sees), and
# the fitter's and the replay's threads' run-queue wait (/proc/PID/task/TID/schedstat: time
# runnable but kept from a core; needs the kernel's schedstats, which
# `echo 1 >/proc/sys/kernel/task_delayacct` turns on where they are off),
# and the CPU of the kernel's ksoftirqd threads (network work deferred
# from whoever sent it, at ordinary priority whatever the sender's).
# With VIEWERS="0 20 0 20 ..." the runs are paired in order and the
# ratios with/without viewers of fitted/s and p99 printed per pair, with
# their medians.
#
# INTERLEAVE=MS (page viewers) compares within each run instead: the
# viewers alternate MS ms reading every frame and MS ms paused (no frame
# read or acknowledged, so the view stops sending to them), and
# scripts/interleaved_latency.py splits the replay's fits (--results-out)
# by the phase they were sent in: pooled p50/p99 reading vs paused, end to
# end and inside the fitter, with bootstrap intervals over the windows (on
# their own, and paired: whole cycles resampled), and the curves shed by
# phase.
# Slow drifts of a shared machine (steal, the host's other guests) then
# fall on both phases alike. With PLACEBO=1 as well the cycle is reading,
# paused, reading, placebo: in the placebo phase the viewers read nothing
# but their process uses the CPU it used while reading, so that reading /
# placebo is the serving's cost and placebo / paused the viewers' own CPU
# on the fitter's cores (viewers.js, interleaved_latency.py). Use
# VIEWERS=20 and MS under the view's stall timeout (5 s), e.g.
# INTERLEAVE=3000 VIEWERS=20 scripts/bench_view.sh 240;
# KEEP=DIR keeps the fits and the phases there. LOG=none runs the fitter
# without its MCAP log (to tell the log's share of the tail).
#
# BIN=DIR uses the binaries in DIR (e.g. target/debug for a quick try)
# instead of building the release ones; RATES="500 2000" and
# VIEWERS="0 20" change the runs. SCHED=idle runs the viewers under
# SCHED_IDLE (`chrt --idle 0`): they then get only the CPU the fitter and
# the replay leave, as viewers on another machine would; the default runs
# them at the fitter's own priority on the same two cores.
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-60}"
kind="${2:-page}"
rates="${RATES:-500 2000}"
counts="${VIEWERS:-0 20}"
if [[ -z "${BIN:-}" ]]; then
    cargo build --release --workspace --quiet
    BIN="${CARGO_TARGET_DIR:-target}/release"
fi
# threads_cpu, proc_cpu: CPU seconds from /proc.
source scripts/cpu_seconds.sh
[[ -w /proc/sys/kernel/task_delayacct ]] && echo 1 >/proc/sys/kernel/task_delayacct 2>/dev/null || true
# Thread CPU growth between two threads_cpu outputs, as JSON.
cpu_json() {
    python3 -c 'import json, sys
def load(p):
    return {l.split()[0]: float(l.split()[1]) for l in open(p) if l.strip()}
a, b = load(sys.argv[1]), load(sys.argv[2])
d = {k: round(v - a.get(k, 0.0), 2) for k, v in b.items()}
print(json.dumps({"total_s": round(sum(d.values()), 2), "by_thread_s": dict(sorted(d.items(), key=lambda kv: -kv[1]))}))' "$1" "$2"
}
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
get() { python3 -c 'import sys, urllib.request; print(urllib.request.urlopen(sys.argv[1], timeout=5).read().decode())' "$1"; }
work=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; sleep 1; rm -rf "$work"; }
trap cleanup EXIT
results="$work/results.jsonl"
for rate in $rates; do
    for n in $counts; do
        port=$(free_port); hport=$(free_port); fport=$(free_port)
        logs="$work/logs-$rate-$n"
        extra=(--http "127.0.0.1:$hport")
        [[ "$kind" == foxglove ]] && extra+=(--foxglove "127.0.0.1:$fport")
        logging=(--log-dir "$logs")
        [[ "${LOG:-}" == none ]] && logging=(--no-log)
        "$BIN/afmfit" serve --listen "tcp/127.0.0.1:$port" "${logging[@]}" "${extra[@]}" \
            >"$work/serve.out" 2>"$work/serve.err" &
        spid=$!; pids+=("$spid")
        for _ in $(seq 100); do get "http://127.0.0.1:$hport/api/stats" >/dev/null 2>&1 && break; sleep 0.1; done
        if [[ "$kind" == foxglove ]]; then url="ws://127.0.0.1:$fport/"; else url="http://127.0.0.1:$hport/"; fi
        vpid=""
        if (( n > 0 )); then
            sched=()
            [[ "${SCHED:-}" == idle ]] && sched=(chrt --idle 0)
            "${sched[@]}" node --experimental-websocket --no-warnings tests/browser/viewers.js "$kind" "$url" "$n" \
                ${INTERLEAVE:+"$INTERLEAVE"} >"$work/viewers.json" &
            vpid=$!; pids+=("$vpid")
            sleep 2
        fi
        echo "== $rate curves/s, $n $kind viewers${SCHED:+ (viewers $SCHED)}"
        threads_cpu "$spid" >"$work/cpu0"; threads_wait "$spid" >"$work/wait0"; v0=$(proc_cpu "$vpid"); m0=$(machine_ticks)
        k0=$(softirq_cpu)
        "$BIN/afmfit-replay" --connect "tcp/127.0.0.1:$port" synth:200:1000 \
            --duration "$secs" --wait -q --timeout 120 --rate "$rate" \
            ${INTERLEAVE:+--results-out "$work/fits.jsonl"} >"$work/replay.out" &
        rpid=$!; pids+=("$rpid")
        # The replay's own run-queue wait, sampled until it ends.
        while kill -0 "$rpid" 2>/dev/null; do
            threads_wait "$rpid" >"$work/rwait.new" 2>/dev/null && [[ -s "$work/rwait.new" ]] && mv "$work/rwait.new" "$work/rwait"
            sleep 0.5
        done
        wait "$rpid" || true
        report=$(tail -1 "$work/replay.out")
        rwait=$(awk '{s += $2} END {printf "%.2f", s}' "$work/rwait" 2>/dev/null || echo null)
        rm -f "$work/rwait"
        threads_cpu "$spid" >"$work/cpu1"; threads_wait "$spid" >"$work/wait1"; v1=$(proc_cpu "$vpid"); m1=$(machine_ticks)
        k1=$(softirq_cpu)
        cpu=$(cpu_json "$work/cpu0" "$work/cpu1" | python3 -c 'import json, sys
d = json.load(sys.stdin)
d["wait"] = json.loads(sys.argv[5])
d["replay_wait_s"] = float(sys.argv[6]) if sys.argv[6] not in ("", "null") else None
d["ksoftirqd_s"] = round(float(sys.argv[8]) - float(sys.argv[7]), 2)
d["viewers_s"] = round(float(sys.argv[2]) - float(sys.argv[1]), 2)
a, b = [list(map(float, x.split())) for x in sys.argv[3:5]]
total = b[2] - a[2]
d["machine_busy_pct"] = round(100 * (b[0] - a[0]) / total, 1) if total else None
d["steal_pct"] = round(100 * (b[1] - a[1]) / total, 1) if total else None
print(json.dumps(d))' "$v0" "$v1" "$m0" "$m1" "$(cpu_json "$work/wait0" "$work/wait1")" "$rwait" "$k0" "$k1")
        echo "$report"
        echo "fitter CPU: $cpu"
        viewers='{}'
        if [[ -n "$vpid" ]]; then
            kill -INT "$vpid"; wait "$vpid" || true
            viewers=$(cat "$work/viewers.json")
            if [[ -n "${INTERLEAVE:-}" ]]; then
                echo "interleaved at $rate/s ($n viewers reading / paused every $INTERLEAVE ms): $(python3 scripts/interleaved_latency.py "$work/fits.jsonl" "$work/viewers.json")" | tee -a "$work/interleaved.txt"
                if [[ -n "${KEEP:-}" ]]; then
                    mkdir -p "$KEEP"; cp "$work/fits.jsonl" "$KEEP/fits-$rate-$n.jsonl"; cp "$work/viewers.json" "$KEEP/viewers-$rate-$n.json"
                fi
                viewers=$(python3 -c 'import json, sys; d = json.load(open(sys.argv[1])); d.pop("phases", None); print(json.dumps(d))' "$work/viewers.json")
            fi
        fi
        if [[ "$kind" == foxglove ]]; then
            server=$(get "http://127.0.0.1:$fport/stats")
        else
            server=$(get "http://127.0.0.1:$hport/api/stats")
        fi
        kill -INT "$spid"; wait "$spid" || true
        python3 -c 'import json, sys; print(json.dumps({"rate": int(sys.argv[1]), "n": int(sys.argv[2]), "replay": json.loads(sys.argv[3] or "{}"), "viewers": json.loads(sys.argv[4]), "server": json.loads(sys.argv[5]), "cpu": json.loads(sys.argv[6])}))' \
            "$rate" "$n" "$report" "$viewers" "$server" "$cpu" >>"$results"
    done
done
echo
[[ -s "$work/interleaved.txt" ]] && { echo "== interleaved"; cat "$work/interleaved.txt"; }
echo
echo "== side by side ($kind viewers${SCHED:+ under SCHED_$SCHED}, ${secs} s per run, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg))"
python3 - "$results" "$kind" <<'EOF'
import json, sys
kind = sys.argv[2]
rows = [json.loads(l) for l in open(sys.argv[1])]
head = ["rate/s", "viewers", "sent/s", "fitted/s", "p50 ms", "p99 ms", "shed", "fitter CPU s", "serving s", "fitter's wait s", "replay's wait s", "ksoftirqd s", "viewers' CPU s", "busy %", "steal %", "frames", "min/viewer", "closed", "server"]
# Threads that serve viewers: the page's and the Foxglove server's runtime
# beside the fitter (afmfit-view, at --view-priority), their feed and fan-out.
def serving_s(by):
    return round(sum(v for k, v in by.items() if k.startswith(("afmfit-view", "afmfit-foxglo"))), 2)
# Run-queue wait of the fitter's own threads (all but the serving ones):
# time they were runnable and kept from a core.
def fitting_wait(r):
    w = r["cpu"].get("wait", {}).get("by_thread_s", {})
    return round(sum(v for k, v in w.items() if not k.startswith(("afmfit-view", "afmfit-foxglo"))), 2)
print(" | ".join(head))
for r in rows:
    rep, v, s = r["replay"], r["viewers"], r["server"]
    sent = rep.get("curves_sent", 0)
    shed = rep.get("fitter_curves_shed", 0)
    send_s = rep.get("send_s") or float("nan")
    lat = rep.get("latency_final") or {}
    if kind == "foxglove":
        srv = f"skipped {s.get('messages_skipped')}, dropped clients {s.get('clients_dropped')}, feed dropped {s.get('messages_dropped')}"
    else:
        st = s.get("stats", {})
        srv = f"viewers dropped {st.get('viewers_dropped')}, feed dropped {st.get('messages_dropped')}, frames sent {st.get('frames_sent')} (shared {st.get('frames_shared')})"
    print(" | ".join(str(x) for x in [
        r["rate"], r["n"], f"{rep.get('curves_per_s', float('nan')):.0f}", f"{(sent - shed) / send_s:.0f}",
        f"{lat.get('p50_ms', float('nan')):.2f}", f"{lat.get('p99_ms', float('nan')):.2f}", shed,
        r["cpu"]["total_s"], serving_s(r["cpu"]["by_thread_s"]), fitting_wait(r), r["cpu"].get("replay_wait_s"), r["cpu"].get("ksoftirqd_s"), r["cpu"].get("viewers_s", 0.0),
        r["cpu"].get("machine_busy_pct"), r["cpu"].get("steal_pct"),
        v.get("frames_total", "-"), v.get("frames_min", "-"), v.get("closed_early", "-"), srv]))
# Runs with and without viewers at the same rate, taken in turn (VIEWERS="0
# 20 0 20 ..."), paired in order: the ratio with/without of fitted/s and
# p99 per pair, and their medians (pairs taken minutes apart differ more
# than a pair's two runs).
import statistics
for rate in sorted({r["rate"] for r in rows}):
    at = [r for r in rows if r["rate"] == rate]
    pairs = list(zip([r for r in at if r["n"] == 0], [r for r in at if r["n"] > 0]))
    if not pairs:
        continue
    def fitted(r):
        rep = r["replay"]
        return (rep.get("curves_sent", 0) - rep.get("fitter_curves_shed", 0)) / (rep.get("send_s") or float("nan"))
    def p99(r):
        return (r["replay"].get("latency_final") or {}).get("p99_ms", float("nan"))
    def inner_p99(r):
        return (r["replay"].get("fitter_latency") or {}).get("p99_ms", float("nan"))
    def show(name, ratios):
        return (f"{name} with/without " + ", ".join(f"{x:.3f}" for x in ratios)
                + f" (median {statistics.median(ratios):.3f})")
    print(f"{rate}/s, {len(pairs)} pairs: "
          + "; ".join([show("fitted/s", [fitted(b) / fitted(a) for a, b in pairs]),
                       show("p99", [p99(b) / p99(a) for a, b in pairs]),
                       show("p99 inside the fitter", [inner_p99(b) / inner_p99(a) for a, b in pairs]),
                       show("fitter's run-queue wait", [fitting_wait(b) / max(fitting_wait(a), 1e-9) for a, b in pairs]),
                       show("replay's run-queue wait", [(b["cpu"].get("replay_wait_s") or 0) / max(a["cpu"].get("replay_wait_s") or 0, 1e-9) for a, b in pairs])]))
    # The spread of the runs without viewers alone: what a ratio can tell.
    base = [p99(a) for a, _ in pairs]
    print(f"{rate}/s without viewers: p99 {min(base):.2f}-{max(base):.2f} ms over {len(base)} runs")
EOF
