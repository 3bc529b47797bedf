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
of the phase's time, the shed answers (final "fits" with status `shed`,
one per model, by the phase the curve was sent in, settle time included), p50 and p99 of the end-to-end
latency (replay send to final fit received) and inside the fitter (arrival
to fitted, the fitter's own clock), the ratios reading/paused, and two
95 % intervals of each p99 ratio, from bootstraps over the windows:

- `*_p99_ratio_95`: each phase's windows resampled on their own, as if the
  windows were independent. Slow drifts of the machine (steal, the host's
  other guests, the log's files) then count as noise in both phases.
- `*_p99_ratio_95_paired`: whole cycles resampled (one cycle is the
  sequence of phases that repeats: reading, paused, or reading, paused,
  reading, placebo), so that each phase's windows come with their
  neighbours in time. This is the interval the interleaved design is made
  for: a drift slower than a cycle falls on both phases of the cycle alike
  and cancels in the ratio, as it does in the point estimate.

With a third phase, "placebo" (viewers.js with PLACEBO=1: the viewers read
nothing but keep this machine's cores as busy as when reading), it also
prints that phase and the ratios reading/placebo (what the serving costs
the fitter, beyond the viewers' own CPU) and placebo/paused (what the
viewers' own CPU on the same cores costs it), each with its intervals.

Given several runs (FITS VIEWERS pairs), it also prints "pooled": the
runs' fits taken together, the paired bootstrap resampling cycles within
each run (so every run keeps its share).

    interleaved_latency.py FITS.jsonl VIEWERS.json [FITS.jsonl VIEWERS.json ...] [SETTLE_MS]
"""
import bisect
import json
import random
import sys

args = sys.argv[1:] if __name__ == "__main__" else []
SETTLE_MS = float(args.pop()) if len(args) % 2 == 1 else 500.0
RESAMPLES = 1000
E2E, INSIDE = 1, 2


def pct(xs, q):
    if not xs:
        return float("nan")
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def load(fits_path, viewers_path):
    """The run's windows: [phase name, e2e latencies, inside latencies,
    curves, [seconds], cycle number, [shed fit messages]], empty windows
    left out."""
    phases = json.load(open(viewers_path))["phases"]  # [[ms, reading, name], ...]
    names = [p[2] if len(p) > 2 else ("reading" if p[1] else "paused") for p in phases]
    # The cycle: the shortest period of the phase names (reading, paused;
    # or reading, paused, reading, placebo).
    cycle = next((n for n in range(1, len(names) + 1) if all(names[i] == names[i % n] for i in range(len(names)))), len(names))
    starts = [p[0] * 1e6 for p in phases]
    windows = [[name, [], [], set(), [0.0], k // cycle, [0]] for k, name in enumerate(names)]
    last_sent, first_sent = 0, None
    for line in open(fits_path):
        f = json.loads(line)
        if f.get("stage") != "final" or not f.get("replay_sent_ns"):
            continue
        sent = f["replay_sent_ns"]
        i = bisect.bisect_right(starts, sent) - 1
        if i < 0:
            continue
        # Shed curves get a final "fit" saying so: not a fit, counted apart.
        if f.get("status") == "shed":
            windows[i][6][0] += 1
            continue
        last_sent = max(last_sent, sent)
        first_sent = sent if first_sent is None else min(first_sent, sent)
        w = windows[i]
        if w[0] != "reading" and sent - starts[i] < SETTLE_MS * 1e6:
            continue
        w[E2E].append((f["replay_received_ns"] - sent) / 1e6)
        w[INSIDE].append((f["fitted_ns"] - f["received_ns"]) / 1e6)
        w[3].add((f["instrument"], f["curve_id"]))
    # Each window's length within the sending (the first starts with the
    # first curve sent, the last ends with the last), less the settle time
    # of a paused (or placebo) one.
    for k, w in enumerate(windows):
        start = max(starts[k], first_sent or 0)
        end = min(starts[k + 1], last_sent) if k + 1 < len(windows) else last_sent
        settle = 0.0 if w[0] == "reading" else min(SETTLE_MS * 1e6, max(0.0, end - starts[k]))
        w[4][0] = max(0.0, (end - max(start, starts[k] + settle)) / 1e9)
    # The last window is cut short by the run's end; drop empty ones.
    return [w for w in windows if w[E2E]]


class Tails:
    """Each window's count and its values above a threshold (the pooled
    p97 of all windows), so that the p99 of any set of windows is found by
    sorting only their tails: when the set's values above the threshold
    number at least the p99 rank's complement, the p99 is among them."""

    def __init__(self, windows, k):
        self.k = k
        thr = pct([x for w in windows for x in w[k]], 0.97)
        self.tail = {id(w): sorted(x for x in w[k] if x > thr) for w in windows}

    def p99(self, ws):
        n = sum(len(w[self.k]) for w in ws)
        if n == 0:
            return float("nan")
        need = n - min(n - 1, int(0.99 * n))
        top = sorted(x for w in ws for x in self.tail[id(w)])
        if len(top) >= need:
            return top[len(top) - need]
        return pct([x for w in ws for x in w[self.k]], 0.99)


def summary(ws):
    e2e = [x for w in ws for x in w[E2E]]
    inside = [x for w in ws for x in w[INSIDE]]
    return {
        "windows": len(ws),
        "fits": len(e2e),
        "curves_fitted_per_s": round(sum(len(w[3]) for w in ws) / max(1e-9, sum(w[4][0] for w in ws)), 1),
        "shed_fits": sum(w[6][0] for w in ws),
        "p50_ms": round(pct(e2e, 0.5), 3),
        "p99_ms": round(pct(e2e, 0.99), 3),
        "inside_p50_ms": round(pct(inside, 0.5), 3),
        "inside_p99_ms": round(pct(inside, 0.99), 3),
    }


def interval(ratios):
    ratios.sort()
    lo, hi = int(0.025 * len(ratios)), int(0.975 * len(ratios)) - 1
    return [round(ratios[lo], 3), round(ratios[hi], 3)]


def analyse(runs, rng):
    """runs: one list of windows per run."""
    windows = [w for ws in runs for w in ws]
    out = {"runs": len(runs), "toggle_windows": len(windows), "settle_ms": SETTLE_MS}
    names = [n for n in ("reading", "paused", "placebo") if any(w[0] == n for w in windows)]
    for name in names:
        out[name] = summary([w for w in windows if w[0] == name])
    tails = {E2E: Tails(windows, E2E), INSIDE: Tails(windows, INSIDE)}
    # Cycles per run: {cycle number: windows}.
    cycles = []
    for ws in runs:
        by = {}
        for w in ws:
            by.setdefault(w[5], []).append(w)
        cycles.append(list(by.values()))

    def compare(na, nb):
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
        for k, key in ((E2E, "p99_ratio_95"), (INSIDE, "inside_p99_ratio_95")):
            t = tails[k]
            # Windows on their own, within each run.
            wa = [[w for w in ws if w[0] == na] for ws in runs]
            wb = [[w for w in ws if w[0] == nb] for ws in runs]
            ratios = []
            for _ in range(RESAMPLES):
                a = [rng.choice(g) for g in wa for _ in g]
                b = [rng.choice(g) for g in wb for _ in g]
                ratios.append(t.p99(a) / t.p99(b))
            c[key] = interval(ratios)
            # Whole cycles, within each run.
            ratios = []
            for _ in range(RESAMPLES):
                chosen = [w for cs in cycles for _ in cs for w in rng.choice(cs)]
                a = [w for w in chosen if w[0] == na]
                b = [w for w in chosen if w[0] == nb]
                if a and b:
                    ratios.append(t.p99(a) / t.p99(b))
            c[key + "_paired"] = interval(ratios)
        return c

    # reading / paused at the top level, as before.
    if "reading" in out and "paused" in out:
        out.update(compare("reading", "paused"))
    if "placebo" in out:
        out["reading_vs_placebo"] = compare("reading", "placebo")
        out["placebo_vs_paused"] = compare("placebo", "paused")
    return out


def main():
    if len(args) < 2:
        sys.exit(__doc__)
    runs = [load(args[i], args[i + 1]) for i in range(0, len(args), 2)]
    rng = random.Random(1)
    each = [analyse([ws], rng) for ws in runs]
    print(json.dumps(each[0] if len(runs) == 1 else {"pooled": analyse(runs, rng), "each_run": each}))


if __name__ == "__main__":
    main()
