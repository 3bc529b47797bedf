#!/usr/bin/env python3
"""Reading speed of NanoScope force volumes: afmfit beside pyfmreader.

For each input (by default the force volumes of ``../shared/data/formats``:
``nanoscopepy_FV.spm``, 32 x 32 curves, NanoScope 8.x int16, and
``pyfmreader_20200903_Egel2.0_00023.spm``, 16 x 16 curves, 9.20 int32), it
measures in the same run, each the best of ``--repeat``:

a. afmfit: ``afmfit info FILE`` (decodes every curve, prints a summary),
   whole process: MB/s (file size / wall time) and curves/s;
b. pyfmreader 0.1.3 (``loadfile`` then ``getcurve(i)`` for every curve, as
   its own examples do; it fails on ``nanoscopepy_FV.spm`` with
   ``KeyError: 'QNM_sync_dist'``, as reference.json records), whole process (interpreter start and imports
   included, like (a)), and the same timed inside the process (loading
   only), in the venv of ``--python``.

Prints a Markdown table (and writes it to ``--out`` if given). Figures for
BENCHMARKS.md are the lead's to take; say the machine's load beside them.

Usage::

    cargo build --release
    python3 -m venv target/venv-pyfmreader
    target/venv-pyfmreader/bin/pip install pyfmreader==0.1.3
    python3 scripts/bench_read_formats.py

Standard library only (pyfmreader runs in its venv).
"""
import argparse
import json
import pathlib
import re
import subprocess
import sys
import time

# The timing and afmfit-info helpers of the other read benchmark.
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from bench_read import afmfit_read as afmfit_info, timed  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
DEFAULT_FILES = ("nanoscopepy_FV.spm", "pyfmreader_20200903_Egel2.0_00023.spm")

# Runs inside the pyfmreader venv: loads every curve, prints JSON.
PYFMREADER = r"""
import json, sys, time
t0 = time.perf_counter()
from pyfmreader import loadfile
t1 = time.perf_counter()
uff = loadfile(sys.argv[1])
n = int(uff.filemetadata['Entry_tot_nb_curve'])
points = 0
for i in range(n):
    fc = uff.getcurve(i)
    points += sum(len(next(iter(s.segment_formated_data.values()))) for _, s in fc.get_segments())
t2 = time.perf_counter()
print(json.dumps({"curves": n, "points": points, "import_s": t1 - t0, "load_s": t2 - t1}))
"""


def pyfmreader_load(python, path, repeat):
    best, inner = None, None
    for _ in range(repeat):
        wall, proc = timed([python, "-c", PYFMREADER, str(path)])
        if proc.returncode != 0:
            return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1]}
        res = json.loads(proc.stdout.strip().splitlines()[-1])
        if best is None or wall < best:
            best = wall
        inner = res["load_s"] if inner is None else min(inner, res["load_s"])
        curves = res["curves"]
    return {"wall_s": best, "load_s": inner, "curves": curves}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="*", help="NanoScope files (default: the shared force volumes)")
    ap.add_argument("--afmfit", default=str(ROOT / "target/release/afmfit"))
    ap.add_argument("--python", default=str(ROOT / "target/venv-pyfmreader/bin/python"))
    ap.add_argument("--repeat", type=int, default=5, help="best of N (default %(default)s)")
    ap.add_argument("--no-python", action="store_true")
    ap.add_argument("--out", default=None, help="also write the table here")
    args = ap.parse_args(argv)

    files = [pathlib.Path(f) for f in args.files]
    if not files:
        shared = ROOT.parent / "shared/data/formats"
        files = [shared / f for f in DEFAULT_FILES if (shared / f).is_file()]
    if not files:
        sys.exit("no input: give NanoScope files, or put ../shared/data/formats beside the checkout")
    python_ok = not args.no_python and pathlib.Path(args.python).is_file()
    if not args.no_python and not python_ok:
        print(f"pyfmreader left out: no {args.python} (see the usage above)", file=sys.stderr)

    lines = [
        "| file | MB | curves | afmfit info (whole process) | pyfmreader (whole process) | pyfmreader (loading only) |",
        "|---|---:|---:|---|---|---|",
    ]
    for path in files:
        mb = path.stat().st_size / 1e6
        wall, curves = afmfit_info(args.afmfit, path, args.repeat)
        ours = f"{wall * 1e3:,.0f} ms = {mb / wall:,.0f} MB/s, {curves / wall:,.0f} curves/s"
        theirs, inner = "–", "–"
        if python_ok:
            r = pyfmreader_load(args.python, path, args.repeat)
            if "error" in r:
                theirs = f"failed: {r['error']}"
            else:
                theirs = f"{r['wall_s'] * 1e3:,.0f} ms = {mb / r['wall_s']:,.1f} MB/s ({r['curves']} curves)"
                inner = f"{r['load_s'] * 1e3:,.0f} ms = {mb / r['load_s']:,.1f} MB/s"
        lines.append(f"| {path.name} | {mb:.2f} | {curves} | {ours} | {theirs} | {inner} |")
    table = "\n".join(lines)
    print(table)
    if args.out:
        pathlib.Path(args.out).write_text(table + "\n")


if __name__ == "__main__":
    main()
