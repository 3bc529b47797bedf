#!/usr/bin/env python3
"""Latency with viewers reading against viewers paused, in one fitter run.

For scripts/bench_view.sh with INTERLEAVE=MS: the viewers (tests/browser/
viewers.js) switch between reading every frame and pausing every MS ms and
report the switch times; the replay writes every fit it received
(--results-out, with its own send and receive times). Each final fit is
assigned to the phase its triggering segment was sent in (curves the
fitter shed are not fits and are left out); fits sent within
SETTLE_MS after a switch to "paused" are left out (the view may still be
sending the frames queued before it), while everything after a switch to
"reading" counts, the catch-up frame included, so that the comparison errs
against the viewers.

Prints one JSON line: per phase the fits, the curves fitted per second
of the phase's time, p50 and p99 of the end-to-end
latency (replay send to final fit received) and inside the fitter (arrival
to fitted, the fitter's own clock), the ratios reading/paused, and a 95 %
interval of the p99 ratios from a bootstrap over the windows (whole phases
resampled, so slow drifts of the machine are carried along).

    interleaved_latency.py FITS.jsonl VIEWERS.json [SETTLE_MS]
"""
import bisect
import json
import random
import sys

SETTLE_MS = float(sys.argv[3]) if len(sys.argv) > 3 else 500.0


def pct(xs, q):
    if not xs:
        return float("nan")
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def main():
    fits_path, viewers_path = sys.argv[1], sys.argv[2]
    phases = json.load(open(viewers_path))["phases"]  # [[ms, reading], ...]
    starts = [p[0] * 1e6 for p in phases]
    # windows[i] = (reading, e2e latencies, inside latencies, curves, s)
    windows = [(p[1], [], [], set(), [0.0]) for p in phases]
    last_sent, first_sent = 0, None
    for line in open(fits_path):
        f = json.loads(line)
        # Shed curves get a final "fit" saying so: not a fit, not counted.
        if f.get("stage") != "final" or not f.get("replay_sent_ns") or f.get("status") == "shed":
            continue
        sent = f["replay_sent_ns"]
        i = bisect.bisect_right(starts, sent) - 1
        if i < 0:
            continue
        last_sent = max(last_sent, sent)
        first_sent = sent if first_sent is None else min(first_sent, sent)
        reading, e2e, inside, curves, _ = windows[i]
        if not reading and sent - starts[i] < SETTLE_MS * 1e6:
            continue
        e2e.append((f["replay_received_ns"] - sent) / 1e6)
        inside.append((f["fitted_ns"] - f["received_ns"]) / 1e6)
        curves.add((f["instrument"], f["curve_id"]))
    # Each window's length within the sending (the first starts with the
    # first curve sent, the last ends with the last), less the settle time
    # of a paused one.
    for k, w in enumerate(windows):
        start = max(starts[k], first_sent or 0)
        end = min(starts[k + 1], last_sent) if k + 1 < len(windows) else last_sent
        settle = 0.0 if w[0] else min(SETTLE_MS * 1e6, max(0.0, end - starts[k]))
        w[4][0] = max(0.0, (end - max(start, starts[k] + settle)) / 1e9)
    # The last window is cut short by the run's end; drop empty ones.
    windows = [w for w in windows if w[1]]

    def pooled(ws, k):
        return [x for w in ws for x in w[k]]

    out = {"toggle_windows": len(windows), "settle_ms": SETTLE_MS}
    for name, flag in (("reading", True), ("paused", False)):
        ws = [w for w in windows if w[0] == flag]
        e2e, inside = pooled(ws, 1), pooled(ws, 2)
        out[name] = {
            "windows": len(ws),
            "fits": len(e2e),
            "curves_fitted_per_s": round(sum(len(w[3]) for w in ws) / max(1e-9, sum(w[4][0] for w in ws)), 1),
            "p50_ms": round(pct(e2e, 0.5), 3),
            "p99_ms": round(pct(e2e, 0.99), 3),
            "inside_p50_ms": round(pct(inside, 0.5), 3),
            "inside_p99_ms": round(pct(inside, 0.99), 3),
        }
    r, p = out["reading"], out["paused"]

    def ratio(key):
        a, b = r[key], p[key]
        return round(a / b, 3) if b and b == b and a == a else None

    out["p99_ratio"] = ratio("p99_ms")
    out["inside_p99_ratio"] = ratio("inside_p99_ms")
    out["p50_ratio"] = ratio("p50_ms")
    out["fitted_per_s_ratio"] = ratio("curves_fitted_per_s")
    # Bootstrap over windows: resample each phase's windows with
    # replacement, recompute the pooled p99 ratio.
    rng = random.Random(1)
    wr = [w for w in windows if w[0]]
    wp = [w for w in windows if not w[0]]
    if any(w[1] for w in wr) and any(w[1] for w in wp):
        for k, key in ((1, "p99_ratio_95"), (2, "inside_p99_ratio_95")):
            ratios = []
            for _ in range(300):
                a = [rng.choice(wr) for _ in wr]
                b = [rng.choice(wp) for _ in wp]
                ratios.append(pct(pooled(a, k), 0.99) / pct(pooled(b, k), 0.99))
            ratios.sort()
            out[key] = [round(ratios[7], 3), round(ratios[292], 3)]
    print(json.dumps(out))


main()
