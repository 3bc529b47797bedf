#!/usr/bin/env python3
"""Time the incumbent Python tool nanite on the synthetic force curves.

This is the Python side of the afmfit-vs-nanite benchmark. It runs, for every
curve CSV of shared/data/synth/, the same pipeline that produced the reference
results in shared/data/reference/ (see its README.md):

1. load: read the CSV and build a ``nanite.Indentation`` (an
   ``afmformats.AFMForceDistance``) from the columns ``time_s``,
   ``height_measured_m``, ``force_N`` and ``segment`` -- the column
   ``tip_position_m`` is *not* given to nanite, it recomputes the tip
   position from height and force;
2. preprocess: ``compute_tip_position``, ``correct_force_offset``,
   ``correct_tip_offset`` (method ``fit_line_polynomial``),
   ``correct_split_approach_retract``;
3. fit each requested model on the whole approach segment:

   - ``hertz_para`` (and the other elastic models ``sneddon_spher_approx``,
     ``hertz_ding``): ``leastsq``; E, contact point and baseline free;
     R = 2.5 um, nu = 0.5, weight_cp = 1e-6 m (nanite's default);
   - ``hertz_corr_visco_KVM`` (nanite-community 0.1.2): the model's
     ancillaries (the retract force jump) give eta and time_ind, which stay
     fixed; R = 2.5 um, velocity = approach speed; Eu, Eapp <= Eu,
     lambda = s * time_ind (s in [0.2, 10]) and the contact point are fitted
     with Nelder-Mead (baseline fixed at 0, the model's default).

The time of the whole per-curve pipeline (load + preprocess + all fits) is
measured with ``time.perf_counter`` inside the worker; curves are spread over
``--jobs`` worker processes. At the end one JSON line is printed, e.g.::

    {"tool": "nanite", "version": "4.2.3", "curves": 100, "failed": 0,
     "wall_s": ..., "curves_per_s": ..., "median_fit_s": {...},
     "median_preprocess_s": ..., ...}

``wall_s`` runs from handing out the first curve to receiving the last
result, with the worker processes already started and nanite imported in
them (``startup_s`` reports that start-up separately).

Usage (with the venv made by setup.sh)::

    .venv-nanite/bin/python scripts/nanite/bench_nanite.py \
        --truth /work/shared/data/synth/truth.csv --jobs 2 --out results.csv \
        /work/shared/data/synth/curve_*.csv

Metadata per curve (spring constant, approach/retract speed, sampling rate)
come from the row of ``--truth`` whose ``file`` column matches the CSV's
name. Without ``--truth`` they are derived from the CSV itself: spring
constant k = force / (tip position - height) (least squares; the synthetic
height is exactly tip - force/k), speed = |tip position at end of approach -
at start| / approach duration (as afmformats derives "speed approach" from a
JPK file), rate = 1 / median time step. With ``--truth`` the output also
carries the true parameters and the relative errors, and the JSON summary
the median errors, so the result can be checked against
shared/data/reference/synth_nanite_summary.md.
"""
import argparse
import csv
import json
import math
import multiprocessing
import os
import pathlib
import statistics
import sys
import time
import traceback
import warnings

# One thread per worker process: the benchmark parallelises over curves.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

KVM = "hertz_corr_visco_KVM"
ELASTIC = ("hertz_para", "sneddon_spher_approx", "hertz_ding")
DEFAULT_MODELS = ("hertz_para", KVM)

#: the reference preprocessing (shared/data/reference/README.md)
PREPROCESSING = ["compute_tip_position", "correct_force_offset",
                 "correct_tip_offset", "correct_split_approach_retract"]
PREPROCESSING_OPTIONS = {"correct_tip_offset":
                         {"method": "fit_line_polynomial"}}
R_TIP = 2.5e-6           # m, tip radius of the reference fits
NU = 0.5                 # Poisson's ratio
WEIGHT_CP = 1e-6         # m, nanite's default contact-point weighting
DEFAULT_VELOCITY = 5e-6  # m/s, what the reference used when none was known

#: columns of the output CSV (one row per curve and model)
OUT_COLUMNS = [
    "curve", "file", "model", "method", "success", "error",
    "E", "Eu", "Eapp", "E0", "E1", "eta", "lmd", "time_ind",
    "force_jump_max_indent", "contact_point", "contact_point_orig",
    "baseline", "chi_sqr", "spring_constant", "velocity", "n_approach",
    "n_approach_nanite", "load_s", "preprocess_s", "anc_s", "fit_s",
    "total_s",
    "true_E0", "true_E1", "true_Eu", "true_Eapp", "true_eta",
    "true_lambda", "true_time_ind",
    "relerr_Eu", "relerr_Eapp", "relerr_eta", "relerr_time_ind",
    "relerr_E_vs_Eapp", "abserr_cp_nm",
]


# ---------------------------------------------------------------- nanite setup

def _hertz_ding_module():
    """Elastic Hertz model with Ding's correction F * (1 - 0.15 d/R).

    Not part of nanite; defined here the way the reference did (nanite's
    hertz_para with an extra factor), registered as ``hertz_ding``.
    """
    import types
    import lmfit
    from nanite.model import model_hertz_paraboloidal as hp

    def hertz_ding(delta, E, R, nu, contact_point=0, baseline=0):
        root = contact_point - delta
        pos = root > 0
        out = np.zeros_like(delta, dtype=float)
        out[pos] = (4 / 3 * E / (1 - nu**2) * np.sqrt(R) * root[pos]**1.5
                    * (1 - 0.15 * root[pos] / R))
        return out + baseline

    def get_parameter_defaults():
        params = lmfit.Parameters()
        for name in ("E", "R", "nu", "contact_point", "baseline"):
            p = hp.get_parameter_defaults()[name]
            params.add(name, value=p.value, min=p.min, max=p.max,
                       vary=p.vary)
        return params

    mod = types.ModuleType("model_hertz_ding")
    mod.get_parameter_defaults = get_parameter_defaults
    mod.model_func = hertz_ding
    mod.model_doc = "Hertz paraboloid times (1 - 0.15 delta/R) (Ding 2017)"
    mod.model_key = "hertz_ding"
    mod.model_name = "parabolic indenter (Hertz) with Ding correction"
    mod.parameter_keys = ["E", "R", "nu", "contact_point", "baseline"]
    mod.parameter_names = ["Young's Modulus", "Tip Radius",
                           "Poisson's Ratio", "Contact Point",
                           "Force Baseline"]
    mod.parameter_units = ["Pa", "m", "", "m", "N"]
    mod.valid_axes_x = ["tip position"]
    mod.valid_axes_y = ["force"]
    return mod


def setup_nanite():
    """Import nanite and register the extra models (idempotent).

    nanite-community ships the KVM model as a plain module; it is not
    registered with nanite on import, so register it here.
    """
    warnings.simplefilter("ignore")  # nanite/lmfit warn per curve
    import nanite.model
    if KVM not in nanite.model.models_available:
        from nanite_community.models import \
            model_hertz_corrected_viscoelasticity_KVM as kvm_module
        nanite.model.register_model(kvm_module)
    if "hertz_ding" not in nanite.model.models_available:
        nanite.model.register_model(_hertz_ding_module())


def versions():
    from importlib.metadata import version
    return {name: version(name) for name in
            ("nanite", "nanite-community", "lmfit", "afmformats", "numpy",
             "scipy")}


# ------------------------------------------------------------------ the input

def read_truth(path):
    """truth.csv -> {file name: {column: value}} (numbers as float)"""
    table = {}
    with open(path, newline="") as fd:
        for row in csv.DictReader(fd):
            parsed = {}
            for key, val in row.items():
                try:
                    parsed[key] = float(val)
                except ValueError:
                    parsed[key] = val
            table[row["file"]] = parsed
    return table


def read_curve(path):
    """Read one synthetic curve CSV into a dict of numpy arrays."""
    with open(path) as fd:
        header = fd.readline().strip().split(",")
    arr = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    cols = {name: arr[:, i] for i, name in enumerate(header)}
    for name in ("time_s", "height_measured_m", "force_N", "segment"):
        if name not in cols:
            raise ValueError(f"{path}: missing column '{name}'")
    return cols


def curve_metadata(cols, truth_row):
    """Spring constant, speeds and sampling rate for one curve."""
    time_s = cols["time_s"]
    rate = 1 / float(np.median(np.diff(time_s)))
    if truth_row is not None:
        return {"spring constant": truth_row["spring_constant"],
                "speed approach": truth_row["velocity"],
                "speed retract": truth_row["velocity"],
                "rate approach": truth_row["sampling_rate"],
                "rate retract": truth_row["sampling_rate"]}
    meta = {"rate approach": rate, "rate retract": rate}
    if "tip_position_m" in cols:
        # height = tip - F/k  ->  k = F / (tip - height), least squares
        defl = cols["tip_position_m"] - cols["height_measured_m"]
        k = float(np.dot(cols["force_N"], defl) / np.dot(defl, defl))
        appr = cols["segment"] == 0
        tip, t = cols["tip_position_m"][appr], time_s[appr]
        v = abs(tip[-1] - tip[0]) / (t[-1] - t[0])
        meta.update({"spring constant": k, "speed approach": v,
                     "speed retract": v})
    else:
        raise ValueError("no tip_position_m column and no --truth row: "
                         "the spring constant is unknown")
    return meta


def make_indentation(path, enum, cols, meta):
    """Build a nanite Indentation from the CSV columns."""
    import nanite
    data = {"time": cols["time_s"],
            "height (measured)": cols["height_measured_m"],
            "force": cols["force_N"],
            "segment": cols["segment"].astype(np.uint8)}
    n = len(cols["time_s"])
    metadata = dict(meta)
    metadata.update({"imaging mode": "force-distance",
                     "feedback mode": "contact",
                     "path": pathlib.Path(path),
                     "enum": enum,
                     "point count": n,
                     "duration": float(cols["time_s"][-1]
                                       - cols["time_s"][0])})
    return nanite.Indentation(data=data, metadata=metadata)


# ---------------------------------------------------------------- the fitting

def fit_elastic(idnt, model_key):
    """leastsq fit of an elastic model (E, contact point, baseline free)."""
    params = idnt.get_initial_fit_parameters(model_key=model_key)
    params["R"].set(value=R_TIP)
    params["nu"].set(value=NU)
    idnt.fit_model(model_key=model_key, params_initial=params,
                   range_x=(0, 0), range_type="absolute", segment=0,
                   weight_cp=WEIGHT_CP, method="leastsq")
    return {}


def fit_kvm(idnt, velocity):
    """KVM fit: ancillaries fix eta/time_ind, then Nelder-Mead.

    Returns the ancillary values and their compute time.

    The fit properties (model, method="nelder", range, weighting) are set
    *before* the ancillaries are computed, in the order
    ``Indentation.fit_model`` sets them. This matters: the ancillary recipe
    deep-copies the Indentation and fits ``hertz_para`` on it to find a
    contact point, and that inner fit inherits ``method`` from the copy, so
    it runs with Nelder-Mead too. That is what the reference did (its
    ancillary eta equals ours bit for bit only this way); computing the
    ancillaries while the method is still leastsq gives eta/time_ind that
    differ by ~1e-7 (rarely much more) and is ~10 ms faster.
    """
    import nanite.model
    fp = idnt.fit_properties
    for key, val in sorted({"model_key": KVM, "method": "nelder",
                            "range_x": (0, 0), "range_type": "absolute",
                            "segment": 0, "weight_cp": WEIGHT_CP}.items()):
        fp[key] = val
    # model defaults + contact point guess, without ancillaries
    params = idnt.get_initial_fit_parameters(model_ancillaries=False)
    params["R"].set(value=R_TIP)
    params["nu"].set(value=NU)
    params["velocity"].set(value=velocity)
    # the ancillary recipe reads R and velocity from params_initial
    fp["params_initial"] = params
    t0 = time.perf_counter()
    anc = nanite.model.compute_anc_parms(idnt, KVM)
    anc_s = time.perf_counter() - t0
    for key in ("eta", "time_ind"):
        val = anc.get(key, np.nan)
        if not np.isfinite(val):
            raise ValueError(f"ancillary '{key}' could not be computed")
        params[key].set(value=val)  # stays fixed (vary=False)
    idnt.fit_model(model_key=KVM, params_initial=params,
                   range_x=(0, 0), range_type="absolute", segment=0,
                   weight_cp=WEIGHT_CP, method="nelder")
    return {"anc_s": anc_s,
            "force_jump_max_indent": anc.get("force_jump_max_indent")}


def relerr(value, true):
    if value is None or true is None or not true:
        return None
    return (value - true) / true


def process_curve(task):
    """Load, preprocess and fit one curve; returns a list of result rows.

    Runs in a worker process. Never raises: errors land in the rows.
    """
    path, enum, models, truth_row = task
    setup_nanite()
    rows = []
    base = {"curve": enum, "file": pathlib.Path(path).name}
    t_start = time.perf_counter()
    try:
        cols = read_curve(path)
        meta = curve_metadata(cols, truth_row)
        idnt = make_indentation(path, enum, cols, meta)
        t_loaded = time.perf_counter()
        idnt.apply_preprocessing(PREPROCESSING,
                                 options=PREPROCESSING_OPTIONS)
        t_pre = time.perf_counter()
    except Exception as exc:  # noqa: BLE001 - report, do not stop the run
        msg = f"{type(exc).__name__}: {exc}"
        return [dict(base, model=m, success=False, error=msg,
                     total_s=time.perf_counter() - t_start) for m in models]
    # offset that correct_tip_offset subtracted (to report the fitted
    # contact point in the CSV's tip-position coordinates too)
    k = meta["spring constant"]
    tip_raw0 = cols["height_measured_m"][0] + cols["force_N"][0] / k
    tip_offset = tip_raw0 - idnt["tip position"][0]
    velocity = meta.get("speed approach", DEFAULT_VELOCITY)
    common = dict(base, spring_constant=k, velocity=velocity,
                  n_approach=int(np.sum(cols["segment"] == 0)),
                  n_approach_nanite=int(np.sum(idnt["segment"] == 0)),
                  load_s=t_loaded - t_start, preprocess_s=t_pre - t_loaded)

    for model_key in models:
        row = dict(common, model=model_key,
                   method="nelder" if model_key == KVM else "leastsq")
        t0 = time.perf_counter()
        try:
            if model_key == KVM:
                row.update(fit_kvm(idnt, velocity))
            else:
                row.update(fit_elastic(idnt, model_key))
            row["fit_s"] = time.perf_counter() - t0
            fp = idnt.fit_properties
            row["success"] = bool(fp.get("success", False))
            if not row["success"]:
                row["error"] = "nanite fit not successful"
            else:
                pf = fp["params_fitted"]
                for key in ("E", "Eu", "Eapp", "eta", "lmd", "time_ind",
                            "contact_point", "baseline"):
                    if key in pf:
                        row[key] = pf[key].value
                row["chi_sqr"] = fp["chi_sqr"]
                row["contact_point_orig"] = row["contact_point"] + tip_offset
                if model_key == KVM:
                    # split Eu/Eapp into the KVM moduli E0, E1
                    decay = 1 - math.exp(-0.365 * row["time_ind"]
                                         / row["lmd"])
                    row["E1"] = (row["Eu"] - row["Eapp"]) / decay
                    row["E0"] = row["Eu"] - row["E1"]
        except Exception as exc:  # noqa: BLE001
            row["fit_s"] = time.perf_counter() - t0
            row["success"] = False
            row["error"] = f"{type(exc).__name__}: {exc}"
            if os.environ.get("BENCH_NANITE_DEBUG"):
                traceback.print_exc()
        rows.append(row)
    t_end = time.perf_counter()

    for row in rows:
        row["total_s"] = t_end - t_start
        if truth_row is not None:
            for key in ("E0", "E1", "Eu", "Eapp", "eta", "lambda",
                        "time_ind"):
                row["true_" + key] = truth_row[key]
            if row.get("success"):
                for key in ("Eu", "Eapp", "eta", "time_ind"):
                    row["relerr_" + key] = relerr(row.get(key),
                                                  truth_row[key])
                row["relerr_E_vs_Eapp"] = relerr(row.get("E"),
                                                 truth_row["Eapp"])
                row["abserr_cp_nm"] = (row["contact_point_orig"]
                                       - truth_row["contact_point"]) * 1e9
    return rows


# -------------------------------------------------------------------- driving

def _init_worker(barrier):
    setup_nanite()
    barrier.wait()


def _median(values):
    values = [v for v in values if v is not None and np.isfinite(v)]
    return statistics.median(values) if values else None


def summarise(rows, models, wall_s, startup_s, n_curves, jobs, truth):
    failed = {r["curve"] for r in rows if not r.get("success")}
    per_curve = {}
    for r in rows:
        per_curve.setdefault(r["curve"], r)
    first = list(per_curve.values())
    summary = {
        "tool": "nanite",
        "version": versions()["nanite"],
        "versions": versions(),
        "curves": n_curves,
        "failed": len(failed),
        "jobs": jobs,
        "models": list(models),
        "wall_s": round(wall_s, 4),
        "curves_per_s": round(n_curves / wall_s, 4) if wall_s else None,
        "startup_s": round(startup_s, 4),
        "median_total_s": _median([r.get("total_s") for r in first]),
        "median_load_s": _median([r.get("load_s") for r in first]),
        "median_preprocess_s": _median([r.get("preprocess_s")
                                        for r in first]),
        "median_fit_s": {m: _median([r.get("fit_s") for r in rows
                                     if r["model"] == m and r.get("success")])
                         for m in models},
    }
    if KVM in models:
        summary["median_kvm_anc_s"] = _median(
            [r.get("anc_s") for r in rows if r["model"] == KVM])
    if truth:
        acc = {}
        for m in models:
            ok = [r for r in rows if r["model"] == m and r.get("success")]
            if m == KVM:
                acc[m] = {key: _median([abs(r[key]) for r in ok
                                        if r.get(key) is not None])
                          for key in ("relerr_Eu", "relerr_Eapp",
                                      "relerr_eta", "relerr_time_ind",
                                      "abserr_cp_nm")}
            else:
                acc[m] = {"median_relerr_E_vs_Eapp": _median(
                    [r["relerr_E_vs_Eapp"] for r in ok]),
                    "abserr_cp_nm": _median(
                        [abs(r["abserr_cp_nm"]) for r in ok])}
            acc[m]["n"] = len(ok)
        summary["accuracy_vs_truth"] = acc
    return summary


def write_rows(path, rows):
    with open(path, "w", newline="") as fd:
        writer = csv.DictWriter(fd, fieldnames=OUT_COLUMNS,
                                extrasaction="ignore")
        writer.writeheader()
        for row in sorted(rows, key=lambda r: (r["curve"], r["model"])):
            writer.writerow({k: ("" if row.get(k) is None else row[k])
                             for k in OUT_COLUMNS})


def curve_index(path, fallback):
    """curve_042.csv -> 42 (else the position in the argument list)"""
    stem = pathlib.Path(path).stem
    digits = stem.rsplit("_", 1)[-1]
    return int(digits) if digits.isdigit() else fallback


def _ncores():
    """Cores this process may run on (what `nproc` prints)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("curves", nargs="+", metavar="CURVE.csv")
    ap.add_argument("--models", default=",".join(DEFAULT_MODELS),
                    help="comma-separated model keys (default: %(default)s;"
                         " also sneddon_spher_approx, hertz_ding)")
    ap.add_argument("--jobs", type=int, default=_ncores(),
                    help="worker processes (default: number of cores, "
                         "%(default)s); 1 runs in this process")
    ap.add_argument("--limit", type=int, default=None,
                    help="only the first N curves")
    ap.add_argument("--truth", default=None,
                    help="truth.csv for metadata and error columns")
    ap.add_argument("--out", default=None,
                    help="write per-curve results (CSV)")
    args = ap.parse_args(argv)

    models = [m.strip() for m in args.models.split(",") if m.strip()]
    for m in models:
        if m != KVM and m not in ELASTIC:
            ap.error(f"unknown model '{m}' (choose from "
                     f"{', '.join(ELASTIC + (KVM,))})")
    paths = sorted(args.curves)
    if args.limit is not None:
        paths = paths[:args.limit]
    truth = read_truth(args.truth) if args.truth else None
    tasks = []
    for i, path in enumerate(paths):
        name = pathlib.Path(path).name
        if truth is not None and name not in truth:
            ap.error(f"{name} has no row in {args.truth}")
        tasks.append((path, curve_index(path, i), models,
                      truth[name] if truth else None))
    jobs = max(1, min(args.jobs, len(tasks)))

    t0 = time.perf_counter()
    rows = []
    if jobs == 1:
        setup_nanite()
        startup_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        for task in tasks:
            rows.extend(process_curve(task))
        wall_s = time.perf_counter() - t1
    else:
        barrier = multiprocessing.Barrier(jobs + 1)
        with multiprocessing.Pool(jobs, initializer=_init_worker,
                                  initargs=(barrier,)) as pool:
            barrier.wait()  # all workers have imported nanite
            startup_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            for result in pool.imap_unordered(process_curve, tasks,
                                              chunksize=1):
                rows.extend(result)
            wall_s = time.perf_counter() - t1

    for r in rows:
        if not r.get("success"):
            print(f"failed: {r['file']} {r['model']}: {r.get('error')}",
                  file=sys.stderr)
    if args.out:
        write_rows(args.out, rows)
    summary = summarise(rows, models, wall_s, startup_s, len(tasks), jobs,
                        truth)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
