#!/usr/bin/env python3
"""End-to-end benchmark: `afmfit fit` versus nanite on the same curves, in
the same run, on the same machine.

    scripts/bench_e2e.py [--jobs 2] [--repeat 5] [--models kvm,hertz_para]
                         [--data ../shared/data/synth] [--parts]

afmfit: the whole process (start, read every CSV, preprocess, fit every
model, write the table), best and median of --repeat runs.
nanite 4.2.3 (+ nanite-community KVM): scripts/nanite/bench_nanite.py with
the same curves and models over the same number of worker processes; its
pipeline time (load + preprocess + fits, workers already started) and its
whole process time. The nanite virtual environment is made by
scripts/nanite/setup.sh when missing. Prints a Markdown table.

--parts: where afmfit's whole-process time goes, instead of the nanite
comparison: process start alone (/bin/true, `afmfit --version`), the fit
with Hertz alone and with the models given, on one and on --jobs workers
(all alternated, --repeat runs each: wall and CPU time, best and median),
then the `prof_read` example (parsing and the pipeline in one process, one
thread, files already in memory).
"""
import argparse, glob, json, os, platform, statistics, subprocess, sys, time


def parts(exe, files, models, jobs, repeat):
    """Times the pieces of an `afmfit fit` run, alternating the commands."""
    fit = [exe, "fit", *files, "-q", "-o", "/tmp/afmfit_e2e_parts.csv"]
    mflags = [f for m in models for f in ("-m", m)]
    cmds = {
        "/bin/true (process start and exit)": ["/bin/true"],
        "afmfit --version": [exe, "--version"],
        "afmfit fit -m hertz_para -j %d" % jobs: [*fit, "-j", str(jobs), "-m", "hertz_para"],
        "afmfit fit %s -j 1" % " ".join(mflags): [*fit, "-j", "1", *mflags],
        "afmfit fit %s -j %d" % (" ".join(mflags), jobs): [*fit, "-j", str(jobs), *mflags],
    }
    res = {k: ([], []) for k in cmds}
    for _ in range(repeat):
        for k, c in cmds.items():
            t0 = time.perf_counter()
            p = subprocess.Popen(c, stdout=subprocess.DEVNULL)
            _, _, ru = os.wait4(p.pid, 0)
            res[k][0].append(time.perf_counter() - t0)
            res[k][1].append(ru.ru_utime + ru.ru_stime)
    print(f"{repeat} runs of each, alternated")
    print()
    print("| command | wall best ms | wall median ms | CPU best ms | CPU median ms |")
    print("|---|---|---|---|---|")
    for k, (w, c) in res.items():
        print(f"| `{k}` | {min(w) * 1e3:.2f} | {statistics.median(w) * 1e3:.2f} | "
              f"{min(c) * 1e3:.2f} | {statistics.median(c) * 1e3:.2f} |")
    print()
    subprocess.run(["cargo", "build", "--release", "--quiet", "--example", "prof_read"], cwd=REPO, check=True)
    prof = os.path.join(REPO, "target", "release", "examples", "prof_read")
    print("`prof_read %d` (one thread, in memory):" % (4 * repeat))
    subprocess.run([prof, str(4 * repeat), *files], check=True)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NANITE_MODELS = {"kvm": "hertz_corr_visco_KVM", "hertz_para": "hertz_para",
                 "sneddon_spher_approx": "sneddon_spher_approx", "ding": "hertz_ding"}


def cpu_name():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--models", default="kvm,hertz_para")
    ap.add_argument("--data", default=os.path.join(REPO, "..", "shared", "data", "synth"))
    ap.add_argument("--skip-nanite", action="store_true")
    ap.add_argument("--parts", action="store_true", help="time the pieces of afmfit's run instead")
    a = ap.parse_args()
    files = sorted(glob.glob(os.path.join(a.data, "curve_*.csv")))
    if not files:
        sys.exit(f"no curves in {a.data}")
    models = a.models.split(",")
    subprocess.run(["cargo", "build", "--release", "--quiet", "--bin", "afmfit"], cwd=REPO, check=True)
    exe = os.path.join(REPO, "target", "release", "afmfit")
    if a.parts:
        print(f"machine: {os.cpu_count()} cores, {cpu_name()}; date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
        print(f"curves: {len(files)} from {a.data}")
        parts(exe, files, models, a.jobs, a.repeat)
        return
    cmd = [exe, "fit", *files, "-q", "-j", str(a.jobs), "-o", "/tmp/afmfit_e2e.csv"]
    for m in models:
        cmd += ["-m", m]
    times = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        times.append(time.perf_counter() - t0)
    n = len(files)
    rows = [("afmfit (whole process)", n, min(times), statistics.median(times))]
    if not a.skip_nanite:
        venv = os.environ.get("NANITE_VENV", os.path.join(REPO, ".venv-nanite"))
        py = os.path.join(venv, "bin", "python")
        if not os.path.exists(py):
            subprocess.run([os.path.join(REPO, "scripts", "nanite", "setup.sh")], check=True)
        ncmd = [py, os.path.join(REPO, "scripts", "nanite", "bench_nanite.py"),
                "--models", ",".join(NANITE_MODELS[m] for m in models), "--jobs", str(a.jobs),
                "--truth", os.path.join(a.data, "truth.csv"), *files]
        t0 = time.perf_counter()
        out = subprocess.run(ncmd, check=True, capture_output=True, text=True).stdout
        whole = time.perf_counter() - t0
        summary = json.loads(out.strip().splitlines()[-1])
        rows.append(("nanite 4.2.3 (pipeline, workers started)", summary["curves"], summary["wall_s"], summary["wall_s"]))
        rows.append(("nanite 4.2.3 (whole process)", summary["curves"], whole, whole))
    print(f"machine: {os.cpu_count()} cores, {cpu_name()}; date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"curves: {n} from {a.data}; models: {', '.join(models)}; jobs: {a.jobs}")
    print()
    print("| tool | curves | best s | median s | curves/s (best) |")
    print("|---|---|---|---|---|")
    for name, k, best, med in rows:
        print(f"| {name} | {k} | {best:.4f} | {med:.4f} | {k / best:,.0f} |")
    if len(rows) > 1:
        print()
        print(f"speed-up, afmfit whole process vs nanite pipeline: {rows[1][2] / rows[0][2] * rows[0][1] / rows[1][1]:,.0f}x; "
              f"vs nanite whole process: {rows[2][2] / rows[0][2] * rows[0][1] / rows[2][1]:,.0f}x")


if __name__ == "__main__":
    main()
