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

With a third phase, "placebo" (viewers.js with PLACEBO=1: the viewers read
nothing but keep this machine's cores as busy as when reading), it also
prints that phase and the ratios reading/placebo (what the serving costs
the fitter, beyond the viewers' own CPU) and placebo/paused (what the
viewers' own CPU on the same cores costs it), each with its interval.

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
    phases = json.load(open(viewers_path))["phases"]  # [[ms, reading, name], ...]
    starts = [p[0] * 1e6 for p in phases]
    # windows[i] = (phase name, e2e latencies, inside latencies, curves, s);
    # a phase is [ms, reading?, name], or [ms, reading?] from an older
    # viewers.js.
    windows = [(p[2] if len(p) > 2 else ("reading" if p[1] else "paused"), [], [], set(), [0.0]) for p in phases]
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
        name, e2e, inside, curves, _ = windows[i]
        if name != "reading" and sent - starts[i] < SETTLE_MS * 1e6:
            continue
        e2e.append((f["replay_received_ns"] - sent) / 1e6)
        inside.append((f["fitted_ns"] - f["received_ns"]) / 1e6)
        curves.add((f["instrument"], f["curve_id"]))
    # Each window's length within the sending (the first starts with the
    # first curve sent, the last ends with the last), less the settle time
    # of a paused (or placebo) one.
    for k, w in enumerate(windows):
        start = max(starts[k], first_sent or 0)
        end = min(starts[k + 1], last_sent) if k + 1 < len(windows) else last_sent
        settle = 0.0 if w[0] == "reading" else min(SETTLE_MS * 1e6, max(0.0, end - starts[k]))
        w[4][0] = max(0.0, (end - max(start, starts[k] + settle)) / 1e9)
    # The last window is cut short by the run's end; drop empty ones.
    windows = [w for w in windows if w[1]]

    def pooled(ws, k):
        return [x for w in ws for x in w[k]]

    out = {"toggle_windows": len(windows), "settle_ms": SETTLE_MS}
    names = [n for n in ("reading", "paused", "placebo") if any(w[0] == n for w in windows)]
    for name in names:
        ws = [w for w in windows if w[0] == name]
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
    rng = random.Random(1)

    def compare(na, nb):
        """Ratios na/nb, and a bootstrap over windows of the p99 ratios:
        resample each phase's windows with replacement, recompute the
        pooled p99 ratio."""
        r, p = out[na], out[nb]

        def ratio(key):
            a, b = r[key], p[key]
            return round(a / b, 3) if b and b == b and a == a else None

        c = {
            "p99_ratio": ratio("p99_ms"),
            "inside_p99_ratio": ratio("inside_p99_ms"),
            "p50_ratio": ratio("p50_ms"),
            "fitted_per_s_ratio": ratio("curves_fitted_per_s"),
        }
        wa = [w for w in windows if w[0] == na]
        wb = [w for w in windows if w[0] == nb]
        if any(w[1] for w in wa) and any(w[1] for w in wb):
            for k, key in ((1, "p99_ratio_95"), (2, "inside_p99_ratio_95")):
                ratios = []
                for _ in range(300):
                    a = [rng.choice(wa) for _ in wa]
                    b = [rng.choice(wb) for _ in wb]
                    ratios.append(pct(pooled(a, k), 0.99) / pct(pooled(b, k), 0.99))
                ratios.sort()
                c[key] = [round(ratios[7], 3), round(ratios[292], 3)]
        return c

    # reading / paused at the top level, as before.
    if "reading" in out and "paused" in out:
        out.update(compare("reading", "paused"))
    if "placebo" in out:
        out["reading_vs_placebo"] = compare("reading", "placebo")
        out["placebo_vs_paused"] = compare("placebo", "paused")
    print(json.dumps(out))


main()
