#!/usr/bin/env python3
"""Recovery of the known parameters of the shared synthetic set from an
afmfit result table (KVM rows). Usage: synth_recovery.py RESULTS.csv TRUTH.csv"""
import csv, os, statistics, sys

res = [r for r in csv.DictReader(open(sys.argv[1])) if r["model"] == "kvm"]
truth = {r["file"]: r for r in csv.DictReader(open(sys.argv[2]))}

def f(x):
    return float(x) if x not in ("", None) else float("nan")

err = {k: [] for k in ("Eapp", "Eu", "eta", "E0", "E1", "lambda", "cp_nm")}
cover = {k: [] for k in ("Eapp", "Eu", "eta")}
failed, bound, bound_flagged = 0, 0, 0
for r in res:
    t = truth[os.path.basename(r["source"])]
    if r["status"] != "ok":
        failed += 1
        continue
    pairs = {"Eapp": ("Eapp_Pa", "Eapp"), "Eu": ("Eu_Pa", "Eu"), "eta": ("eta_Pa_s", "eta"),
             "E0": ("E0_Pa", "E0"), "E1": ("E1_Pa", "E1"), "lambda": ("lambda_s", "lambda")}
    for k, (a, b) in pairs.items():
        e = f(r[a]) - f(t[b])
        err[k].append(abs(e) / f(t[b]) if f(t[b]) != 0 else abs(e))
        if k in cover:
            se = f(r[a + "_stderr"])
            cover[k].append(abs(e) <= 2 * se if se == se else False)
    err["cp_nm"].append(abs(f(r["contact_point_m"]) - f(t["contact_point"])) * 1e9)
    if "lambda_at" in r["flags"]:
        bound_flagged += 1
print(f"n={len(res)} failed={failed} lambda_at_bound_flagged={bound_flagged}")
for k, v in err.items():
    print(f"median |err| {k}: {statistics.median(v):.4g}")
for k, v in cover.items():
    print(f"coverage |err|<=2se {k}: {sum(v)/len(v):.3f}")
times = [f(r["fit_time_s"]) for r in res]
print(f"median fit_time_s kvm: {statistics.median(times)*1e6:.0f} us; median evals {statistics.median([int(r['evaluations']) for r in res])}")
