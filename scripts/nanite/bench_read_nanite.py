#!/usr/bin/env python3
"""afmformats / nanite side of scripts/bench_read.py (run in the nanite venv).

Two commands:

``bench FILE``
    Reads JPK curves with afmformats' own JPK reader (``JPKReader``: per
    curve ``get_metadata`` and ``get_data`` of force, height (measured),
    height (piezo), segment and time -- what ``afmformats.load_data`` does
    for every curve, without building the whole list first), and with
    ``--fit`` also preprocesses and fits each curve with nanite exactly as
    ``scripts/nanite/bench_nanite.py`` does (``hertz_corr_visco_KVM`` with
    its ancillaries, then ``hertz_para``; R = 2.5 um, nu = 0.5,
    weight_cp = 1e-6 m). Curves are spread over ``--jobs`` worker
    processes, each with its own reader. The run stops after
    ``--max-curves`` curves or once ``--budget`` seconds have passed
    (curves then finished are counted, the rest is not started), so a
    65,536-curve map is timed on a bounded subset. Prints one JSON line:
    ``{"curves": measured, "total_curves": in file, "wall_s": ...,
    "open_s": ..., "failed": ..., "errors": [...]}``; ``wall_s`` covers
    opening the archive (in each worker) and all curves timed, not the
    start of the worker processes and the imports.

``dump FILE OUT.json``
    Writes, for every curve, what afmformats returns: enum, spring
    constant, sensitivity, position, grid index, speeds, rate and the full
    force / height (measured) / height (piezo) / time arrays of each
    segment (floats as Python's repr, which round-trips exactly), for the
    afmfit test that compares both readers value for value.
"""
import argparse
import json
import multiprocessing
import os
import pathlib
import sys
import time
import warnings

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

COLUMNS = ("force", "height (measured)", "height (piezo)", "segment", "time")

_READER = None


def _reader(path):
    global _READER
    if _READER is None or str(_READER.path) != str(path):
        from afmformats.formats.fmt_jpk.jpk_reader import JPKReader
        _READER = JPKReader(pathlib.Path(path))
    return _READER


def read_curve(path, index):
    """One curve through afmformats' JPK reader: (data dict, metadata)."""
    reader = _reader(path)
    md = reader.get_metadata(index=index)
    data = {}
    for col in COLUMNS:
        try:
            data[col] = reader.get_data(column=col, index=index)
        except Exception:  # noqa: BLE001 - a missing channel is allowed
            if col in ("force", "segment", "time"):
                raise
    return data, md


def fit_curve(data, md):
    """nanite preprocessing + KVM + hertz_para, as bench_nanite.py."""
    import nanite
    import bench_nanite as bn
    bn.setup_nanite()
    idnt = nanite.Indentation(data=data, metadata=md)
    idnt.apply_preprocessing(bn.PREPROCESSING,
                             options=bn.PREPROCESSING_OPTIONS)
    velocity = md.get("speed approach", bn.DEFAULT_VELOCITY)
    ok = True
    bn.fit_kvm(idnt, velocity)
    ok &= bool(idnt.fit_properties.get("success", False))
    bn.fit_elastic(idnt, "hertz_para")
    ok &= bool(idnt.fit_properties.get("success", False))
    return ok


def work(task):
    path, index, fit = task
    warnings.simplefilter("ignore")
    try:
        data, md = read_curve(path, index)
        ok = fit_curve(data, md) if fit else True
        return index, ok, None
    except Exception as exc:  # noqa: BLE001
        return index, False, f"{type(exc).__name__}: {exc}"


def _init(path, fit, barrier):
    warnings.simplefilter("ignore")
    if fit:
        import bench_nanite as bn
        bn.setup_nanite()
    barrier.wait()


def total_curves(path):
    return len(_reader(path))


def bench(args):
    path = pathlib.Path(args.file)
    t0 = time.perf_counter()
    n_total = total_curves(path)  # opens and lists the archive
    open_s = time.perf_counter() - t0
    n = n_total if args.max_curves is None else min(n_total,
                                                    args.max_curves)
    tasks = [(str(path), i, args.fit) for i in range(n)]
    done, failed, errors = 0, 0, []
    budget = args.budget
    if args.jobs == 1:
        warnings.simplefilter("ignore")
        if args.fit:
            import bench_nanite as bn
            bn.setup_nanite()
        t1 = time.perf_counter()
        for task in tasks:
            _, ok, err = work(task)
            done += 1
            if not ok:
                failed += 1
                if err and len(errors) < 3:
                    errors.append(err)
            if budget and time.perf_counter() - t1 > budget:
                break
        wall = time.perf_counter() - t1 + open_s
    else:
        # spawn, not fork: a forked worker would share the parent's open
        # zip file (and its file offset) with the other workers
        ctx = multiprocessing.get_context("spawn")
        barrier = ctx.Barrier(args.jobs + 1)
        pool = ctx.Pool(args.jobs, initializer=_init,
                        initargs=(str(path), args.fit, barrier))
        barrier.wait()
        t1 = time.perf_counter()
        try:
            for _, ok, err in pool.imap_unordered(work, tasks, chunksize=1):
                done += 1
                if not ok:
                    failed += 1
                    if err and len(errors) < 3:
                        errors.append(err)
                if budget and time.perf_counter() - t1 > budget:
                    break
            # the workers open the archive themselves, inside wall
            wall = time.perf_counter() - t1
        finally:
            pool.terminate()
            pool.join()
    from importlib.metadata import version
    print(json.dumps({
        "file": str(path), "fit": args.fit, "jobs": args.jobs,
        "curves": done, "total_curves": n_total, "failed": failed,
        "errors": errors, "wall_s": wall, "open_s": open_s,
        "curves_per_s": done / wall if wall else None,
        "afmformats": version("afmformats"),
        "nanite": version("nanite") if args.fit else None,
    }))


def dump(args):
    import numpy as np
    warnings.simplefilter("ignore")
    path = pathlib.Path(args.file)
    reader = _reader(path)
    curves = []
    for index in range(len(reader)):
        data, md = read_curve(path, index)
        seg = np.asarray(data["segment"])
        entry = {k: md.get(k) for k in (
            "enum", "spring constant", "sensitivity", "position x",
            "position y", "grid index x", "grid index y", "speed approach",
            "speed retract", "rate approach", "point count")}
        entry["segments"] = []
        for s in sorted(set(int(v) for v in seg)):
            sel = seg == s
            entry["segments"].append({
                col: [float(v) for v in np.asarray(data[col])[sel]]
                for col in ("force", "height (measured)", "height (piezo)",
                            "time") if col in data})
        curves.append(entry)
    with open(args.out, "w") as fd:
        json.dump({"file": str(path), "curves": curves}, fd,
                  default=lambda o: o.item() if hasattr(o, "item") else str(o))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("bench")
    b.add_argument("file")
    b.add_argument("--fit", action="store_true",
                   help="also preprocess and fit (KVM + hertz_para)")
    b.add_argument("--jobs", type=int, default=2)
    b.add_argument("--max-curves", type=int, default=None)
    b.add_argument("--budget", type=float, default=None,
                   help="stop after this many seconds")
    d = sub.add_parser("dump")
    d.add_argument("file")
    d.add_argument("out")
    args = ap.parse_args(argv)
    if args.cmd == "bench":
        bench(args)
    else:
        dump(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
