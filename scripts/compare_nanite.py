#!/usr/bin/env python3
"""Batch results on the real files against nanite's, same model and options.

    scripts/compare_nanite.py [--afmfit target/release/afmfit]
                              [--reference ../shared/data/reference]
                              [--real ../shared/data/real] [--out compare.csv]

For every file and model of `nanite_results.csv` this runs `afmfit fit` on
the original instrument file (not nanite's preprocessed copy) with the
options nanite used there: tip radius R, approach velocity `velocity_used`,
Poisson's ratio 0.5, `weight_cp = 1e-6` m, the baseline offset fitted but no
tilt, contact-point estimator `fit_line_polynomial` for the tip offset, the
approach/retract split moved to the turning point, nanite's placeholder
calibration where `meta_override` says so, and for KVM λ ∈ [0.2, 10]·t_ind
with η from the retract force jump (nanite's pre-step; afmfit computes its
own). It writes one row per nanite row with both results and their relative
difference, and prints a Markdown summary: the share of curves within 2 %
for E (elastic models), Eapp and η (KVM), over the rows where nanite's fit
succeeded on physical calibration, and each row outside with nanite's and
afmfit's χ² on the same objective, so a difference can be traced to the
tool that found the lower minimum.
"""
import argparse, csv, json, os, subprocess, sys, tempfile
from collections import defaultdict

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = {"hertz_para": "hertz_para", "sneddon_spher_approx": "sneddon_spher_approx",
          "hertz_ding": "ding", "hertz_corr_visco_KVM": "kvm"}
# nanite's KVM field → afmfit's column
KVM_FIELDS = {"Eapp": "Eapp_Pa", "Eu": "Eu_Pa", "eta": "eta_Pa_s", "lmd": "lambda_s",
              "time_ind": "t_ind_s"}


def num(s):
    try:
        return float(s)
    except (TypeError, ValueError):
        return float("nan")


def rel(a, b):
    if a is None or b != b or a != a or b == 0:
        return float("nan")
    return (a - b) / abs(b)


def run_afmfit(exe, path, model, row, kvm_constraints, kvm_fixed=False):
    args = [exe, "fit", path, "-q", "-j", "2", "-m", model,
            "--radius", row["R"], "--velocity", row["velocity_used"], "--poisson", "0.5",
            "--weight-cp", "1e-6", "--no-tilt", "--contact-point-method", "fit_line_polynomial",
            "--split-turning-point"]
    if model == "kvm":
        args += ["--lambda-bounds", "0.2,10",
                 "--kvm-constraints", "nanite" if kvm_fixed else kvm_constraints]
        if kvm_fixed:  # nanite's own η and t_ind, baseline fixed at 0, nanite's feasible set
            args += ["--eta", "fit", "--fix", f"eta={row['eta']}", "--t-ind", row["time_ind"],
                     "--fix", "baseline=0"]
    if row["meta_override"]:
        meta = json.loads(row["meta_override"])
        if "spring constant" in meta:
            args += ["--spring-constant", str(meta["spring constant"])]
        if "sensitivity" in meta:
            args += ["--sensitivity", str(meta["sensitivity"])]
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "r.jsonl")
        p = subprocess.run(args + ["-o", out], capture_output=True, text=True)
        if p.returncode != 0 and not os.path.exists(out):
            return {}, p.stderr.strip().splitlines()[-1:] or ["failed"]
        res = {}
        for line in open(out):
            r = json.loads(line)
            res[r["curve"]] = r
        return res, None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--afmfit", default=os.path.join(REPO, "target", "release", "afmfit"))
    ap.add_argument("--reference", default=os.path.join(REPO, "..", "shared", "data", "reference"))
    ap.add_argument("--real", default=os.path.join(REPO, "..", "shared", "data", "real"))
    ap.add_argument("--kvm-constraints", default="physical", choices=["physical", "nanite"])
    ap.add_argument("--kvm-fixed", action="store_true",
                    help="KVM with nanite's η and t_ind fixed, baseline 0, nanite's feasible set (compares the fit alone)")
    ap.add_argument("--out", default=None, help="per-row comparison table (CSV)")
    a = ap.parse_args()

    rows = list(csv.DictReader(open(os.path.join(a.reference, "nanite_results.csv"))))
    groups = defaultdict(list)
    for r in rows:
        if r["method"] == "nelder_restarts":
            continue  # nanite's own restarts of the KVM row: kept as a χ² reference below
        groups[(r["file"], r["model"], r["meta_override"], r["velocity_used"])].append(r)
    restarts = {(r["file"], r["curve"]): r for r in rows if r["method"] == "nelder_restarts"}

    out_rows = []
    for (file, nmodel, _, _), grp in sorted(groups.items()):
        model = MODELS[nmodel]
        path = os.path.join(a.real, file)
        per_curve = model == "kvm" and a.kvm_fixed
        if not per_curve:
            res, err = run_afmfit(a.afmfit, path, model, grp[0], a.kvm_constraints)
        for r in grp:
            if per_curve:  # options differ per curve: one run each
                if r["eta"] == "" or r["time_ind"] == "":
                    res, err = {}, ["nanite gave no eta/t_ind"]
                else:
                    res, err = run_afmfit(a.afmfit, path, model, r, a.kvm_constraints, True)
            f = res.get(int(r["curve"]))
            o = {"file": file, "curve": r["curve"], "model": nmodel,
                 "physical": r["meta_override"] == "", "nanite_ok": r["nanite_success"] == "True",
                 "nanite_at_bound": r["at_bound"], "nanite_error": r["error"],
                 "afmfit_status": f["status"] if f else "not read",
                 "afmfit_reason": (f["reason"] if f else (err[0] if err else "curve missing")),
                 "nanite_chi2": num(r["chi_sqr"]), "afmfit_chi2": f["chi2_N2"] if f else None,
                 "nanite_restart_chi2": num(restarts.get((file, r["curve"]), {}).get("chi_sqr"))}
            if model == "kvm":
                for nk, ak in KVM_FIELDS.items():
                    o["nanite_" + nk] = num(r[nk])
                    o["afmfit_" + nk] = f.get(ak) if f else None
                    o["rel_" + nk] = rel(o["afmfit_" + nk], o["nanite_" + nk])
                o["afmfit_flags"] = f.get("flags") if f else ""
            else:
                o["nanite_E"] = num(r["E"])
                o["afmfit_E"] = f.get("E_Pa") if f else None
                o["rel_E"] = rel(o["afmfit_E"], o["nanite_E"])
            o["nanite_cp"] = num(r["contact_point"])
            o["afmfit_cp"] = f.get("contact_point_m") if f else None
            out_rows.append(o)

    if a.out:
        keys = sorted({k for o in out_rows for k in o})
        with open(a.out, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(out_rows)

    def summary(rowsel, field):
        vals = [abs(o["rel_" + field]) for o in rowsel if o.get("rel_" + field) == o.get("rel_" + field)]
        within = sum(v <= 0.02 for v in vals)
        vals.sort()
        med = vals[len(vals) // 2] if vals else float("nan")
        return len(rowsel), len(vals), within, med

    phys = [o for o in out_rows if o["physical"] and o["nanite_ok"]]
    print("| model | field | nanite ok, physical | compared | within 2 % | median abs rel diff |")
    print("|---|---|---|---|---|---|")
    for nmodel in MODELS:
        sel = [o for o in phys if o["model"] == nmodel]
        fields = ["Eapp", "eta", "Eu"] if nmodel == "hertz_corr_visco_KVM" else ["E"]
        for fld in fields:
            n, c, w, med = summary(sel, fld)
            print(f"| {nmodel} | {fld} | {n} | {c} | {w} | {med:.2e} |")
    print()
    print("Outside 2 % (physical calibration, nanite succeeded):")
    for o in phys:
        fields = ["Eapp", "eta"] if o["model"] == "hertz_corr_visco_KVM" else ["E"]
        bad = [f for f in fields if not (abs(o.get("rel_" + f, float("nan"))) <= 0.02)]
        if bad:
            desc = ", ".join(f"{f}: nanite {o['nanite_' + f]:.6g} afmfit {o['afmfit_' + f] if o['afmfit_' + f] is not None else 'none'}"
                             f" ({o['rel_' + f]:+.2%})" for f in bad)
            print(f"- {o['file']} #{o['curve']} {o['model']}: {desc}; chi2 nanite {o['nanite_chi2']:.4g}"
                  f" (restarts {o['nanite_restart_chi2']:.4g}) afmfit {o['afmfit_chi2']}; nanite at bound '{o['nanite_at_bound']}';"
                  f" afmfit {o['afmfit_status']} {o['afmfit_reason']} {o.get('afmfit_flags', '')}")


if __name__ == "__main__":
    sys.exit(main())
