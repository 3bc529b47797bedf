#!/usr/bin/env python3
"""Reading speed of instrument files: afmfit vs afmformats (+ nanite).

For every input -- the JPK maps and QI files of the shared real-data set
(``../shared/data/real``: ``*.jpk-force-map``, ``*.jpk-qi-data``,
``*.jpk-qi-series``; byte-identical copies timed once) and a synthetic
force map written by ``examples/make_jpk_map.rs`` -- it measures, in the
same run:

a. afmfit reading only: ``afmfit info FILE`` (decodes every curve of the
   file, prints a summary), whole process, best of ``--repeat``: MB/s
   (file size / wall time) and curves/s;
b. afmfit reading + KVM + Hertz: ``afmfit fit FILE -m kvm -m hertz_para
   -j JOBS -q -o out.csv``, whole process, best of ``--repeat-fit``:
   curves/s, and how many fits failed;
c. afmformats reading (its ``JPKReader``, per curve metadata + all
   columns) and afmformats + nanite (preprocessing, ``hertz_corr_visco_KVM``
   with its ancillaries, ``hertz_para``; the pipeline of
   ``scripts/nanite/bench_nanite.py``), via
   ``scripts/nanite/bench_read_nanite.py`` in the nanite venv, on JOBS
   worker processes. Each stops after ``--py-max-curves`` curves or
   ``--py-budget`` seconds, so on a large map they are measured on a
   subset: the table says on how many curves, and their MB/s is the file
   size pro rata of the curves read.

Prints a Markdown table (and writes it to ``--out`` if given).

Usage::

    cargo build --release --example make_jpk_map
    target/release/examples/make_jpk_map /work/bench-data/map256.jpk-force-map --grid 256 --points 1000
    python3 scripts/bench_read.py --map /work/bench-data/map256.jpk-force-map

Standard library only; the Python side needs the venv of
``scripts/nanite/setup.sh`` (``.venv-nanite``).
"""
import argparse
import hashlib
import json
import os
import pathlib
import re
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
SUFFIXES = (".jpk-force-map", ".jpk-qi-data", ".jpk-qi-series")


def sha1(path):
    h = hashlib.sha1()
    with open(path, "rb") as fd:
        for block in iter(lambda: fd.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def timed(cmd, **kw):
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, **kw)
    return time.perf_counter() - t0, proc


def afmfit_read(afmfit, path, repeat):
    best, curves = None, None
    for _ in range(repeat):
        wall, proc = timed([afmfit, "info", str(path)])
        if proc.returncode != 0:
            raise RuntimeError(f"afmfit info {path}: {proc.stderr}")
        m = re.search(r"\((\d+) bytes\): (\d+) curve", proc.stdout)
        if not m:
            raise RuntimeError(f"afmfit info {path}: {proc.stdout[:300]}")
        curves = int(m.group(2))
        best = wall if best is None else min(best, wall)
    return best, curves


def afmfit_fit(afmfit, path, repeat, jobs):
    best, ok, failed = None, None, None
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "out.csv"
        for _ in range(repeat):
            wall, proc = timed([afmfit, "fit", str(path), "-m", "kvm", "-m",
                                "hertz_para", "-j", str(jobs), "-q", "-o",
                                str(out)])
            if proc.returncode != 0:
                raise RuntimeError(f"afmfit fit {path}: {proc.stderr}")
            rows = out.read_text().splitlines()[1:]
            status = [r.split(",")[3] for r in rows]
            ok = sum(s == "ok" for s in status)
            failed = len(status) - ok
            best = wall if best is None else min(best, wall)
    return best, ok, failed


def python_side(python, path, fit, jobs, max_curves, budget):
    cmd = [python, str(ROOT / "scripts/nanite/bench_read_nanite.py"), "bench",
           str(path), "--jobs", str(jobs)]
    if fit:
        cmd.append("--fit")
    if max_curves:
        cmd += ["--max-curves", str(max_curves)]
    if budget:
        cmd += ["--budget", str(budget)]
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1:]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def fmt(v, digits=0):
    if v is None:
        return "–"
    if digits == 0:
        return f"{v:,.0f}"
    return f"{v:,.{digits}f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--afmfit", default=str(ROOT / "target/release/afmfit"))
    ap.add_argument("--python", default=str(ROOT / ".venv-nanite/bin/python"))
    ap.add_argument("--real-dir", default=str(ROOT.parent / "shared/data/real"))
    ap.add_argument("--map", action="append", default=[],
                    help="synthetic map(s) to time as well")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=5,
                    help="afmfit reading: best of N (default %(default)s)")
    ap.add_argument("--repeat-fit", type=int, default=3,
                    help="afmfit fitting: best of N (default %(default)s)")
    ap.add_argument("--py-max-curves", type=int, default=None,
                    help="afmformats/nanite: at most N curves per file")
    ap.add_argument("--py-budget", type=float, default=60.0,
                    help="afmformats/nanite: at most S seconds per file "
                         "and mode (default %(default)s)")
    ap.add_argument("--no-python", action="store_true")
    ap.add_argument("--out", default=None, help="also write the table here")
    args = ap.parse_args(argv)

    inputs, seen = [], {}
    real = pathlib.Path(args.real_dir)
    if real.is_dir():
        for p in sorted(real.iterdir(), key=lambda p: -p.stat().st_size):
            if p.name.endswith(SUFFIXES):
                digest = sha1(p)
                if digest in seen:
                    seen[digest].append(p.name)
                    continue
                seen[digest] = [p.name]
                inputs.append(p)
    else:
        print(f"note: {real} not found, real files skipped", file=sys.stderr)
    inputs += [pathlib.Path(m) for m in args.map]

    rows = []
    for path in inputs:
        size = path.stat().st_size
        print(f"timing {path.name} ({size / 1e6:.1f} MB)", file=sys.stderr)
        r_wall, curves = afmfit_read(args.afmfit, path, args.repeat)
        f_wall, ok, failed = afmfit_fit(args.afmfit, path, args.repeat_fit,
                                        args.jobs)
        row = {"file": path, "size": size, "curves": curves,
               "read_s": r_wall, "fit_s": f_wall, "fits_ok": ok,
               "fits_failed": failed}
        if not args.no_python:
            for key, fit in (("py_read", False), ("py_fit", True)):
                row[key] = python_side(args.python, path, fit, args.jobs,
                                       args.py_max_curves, args.py_budget)
        rows.append(row)

    lines = [
        "| file | MB | curves | afmfit read s | afmfit read MB/s | afmfit read curves/s "
        "| afmfit read+KVM+Hertz s | afmfit read+KVM+Hertz curves/s | fits ok/failed "
        "| afmformats read curves/s (curves timed) | afmformats read MB/s "
        "| afmformats+nanite curves/s (curves timed) | speed-up read / read+fit |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        mb = r["size"] / 1e6
        name = r["file"].name
        same = seen.get(sha1(r["file"])) if r["file"].parent == real else None
        if same and len(same) > 1:
            name += " (= " + ", ".join(same[1:]) + ")"
        cells = [f"`{name}`", fmt(mb, 2), fmt(r["curves"]),
                 fmt(r["read_s"], 3), fmt(mb / r["read_s"], 1),
                 fmt(r["curves"] / r["read_s"]), fmt(r["fit_s"], 3),
                 fmt(r["curves"] / r["fit_s"]),
                 f"{r['fits_ok']}/{r['fits_failed']}"]
        speed = []
        for key in ("py_read", "py_fit"):
            res = r.get(key)
            if res is None:
                cells.append("–")
                if key == "py_read":
                    cells.append("–")
                continue
            if "error" in res or not res.get("curves"):
                cells.append("failed: " + " ".join(res.get("error", res.get("errors", []))[:1]))
                if key == "py_read":
                    cells.append("–")
                continue
            cps = res["curves_per_s"]
            note = f" ({res['curves']} of {res['total_curves']}"
            if res.get("failed"):
                note += f", {res['failed']} failed"
            note += ")"
            cells.append(fmt(cps, 1) + note)
            if key == "py_read":
                cells.append(fmt(mb * res["curves"] / res["total_curves"]
                                 / res["wall_s"], 2))
                speed.append(r["curves"] / r["read_s"] / cps)
            else:
                speed.append(r["curves"] / r["fit_s"] / cps)
        cells.append(" / ".join(f"{s:,.0f}×" for s in speed) or "–")
        lines.append("| " + " | ".join(cells) + " |")
    table = "\n".join(lines)
    print(table)
    if args.out:
        pathlib.Path(args.out).write_text(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
