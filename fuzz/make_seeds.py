#!/usr/bin/env python3
"""Writes the hand-made seeds of the fuzz corpora (fuzz/corpus/<target>/seed-*).

Real-file seeds come only from files whose license allows redistribution:
afmformats' test data (MIT, Copyright (c) 2019 Paul Müller; see
tests/data/SOURCES.md) and the CC0 Igor wave. Nanite-only (GPL-3) files and
the NT-MDT file (figshare license unchecked) are not used; the NT-MDT seeds
are synthetic. Text files are decimated (every n-th data row) to stay small.

Usage: python3 fuzz/make_seeds.py [DATA_DIR]   (default /work/shared/data/real)
"""
import io
import math
import os
import struct
import sys
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
DATA = sys.argv[1] if len(sys.argv) > 1 else "/work/shared/data/real"
SEP = b"\xffSEG"
MEMBER = b"\xffFILE "
SUFFIXES = [".jpk-force", ".jpk-force-map", ".jpk-qi-data", ".csv", ".txt", ".tsv",
            ".zip", ".tab", ".ibw", ".jpk-qi-series", ".unknown"]


def out(target, name, data):
    d = os.path.join(HERE, "corpus", target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "seed-" + name), "wb") as f:
        f.write(data)


def real(name):
    p = os.path.join(DATA, name)
    if not os.path.exists(p):
        p = os.path.join(REPO, "tests", "data", name)
    with open(p, "rb") as f:
        return f.read()


def pack(members):
    return b"".join(MEMBER + n.encode() + b"\n" + c for n, c in members)


def unzip(data, keep=lambda n: True):
    z = zipfile.ZipFile(io.BytesIO(data))
    return [(i.filename, z.read(i)) for i in z.infolist()
            if not i.is_dir() and keep(i.filename)]


def decimate(text, header_end, step, tail=None):
    """Keeps lines[:header_end] and every step-th line after it."""
    lines = text.split(b"\n")
    body = lines[header_end:]
    kept = body[::step]
    if tail:
        kept = kept[:tail]
    return b"\n".join(lines[:header_end] + kept)


# ---------- synthetic curves ----------
def hertz(n=200, k=0.05):
    """Approach: tip from +2 µm to -1 µm, F = 1e-3·δ^1.5 in contact."""
    z = [2e-6 - 3e-6 * i / (n - 1) for i in range(n)]
    f = [1e-3 * (-x) ** 1.5 if x < 0 else 0.0 for x in z]
    h = [x + fi / k for x, fi in zip(z, f)]  # base height = tip + deflection
    t = [i * 1e-3 for i in range(n)]
    return t, h, f


# ---------- tiny CBOR encoder ----------
def cb_head(major, n):
    if n < 24:
        return bytes([major << 5 | n])
    for ai, fmt in ((24, ">B"), (25, ">H"), (26, ">I"), (27, ">Q")):
        if n < 1 << (8 * struct.calcsize(fmt)):
            return bytes([major << 5 | ai]) + struct.pack(fmt, n)


def cb(v):
    if v is None:
        return b"\xf6"
    if v is True:
        return b"\xf5"
    if v is False:
        return b"\xf4"
    if isinstance(v, int):
        return cb_head(0, v) if v >= 0 else cb_head(1, -1 - v)
    if isinstance(v, float):
        return b"\xfb" + struct.pack(">d", v)
    if isinstance(v, str):
        b = v.encode()
        return cb_head(3, len(b)) + b
    if isinstance(v, bytes):
        return cb_head(2, len(v)) + v
    if isinstance(v, list):
        return cb_head(4, len(v)) + b"".join(cb(x) for x in v)
    if isinstance(v, dict):
        return cb_head(5, len(v)) + b"".join(cb(k) + cb(x) for k, x in v.items())
    if isinstance(v, Tag):
        return cb_head(6, v.tag) + cb(v.value)
    raise TypeError(v)


class Tag:
    def __init__(self, tag, value):
        self.tag, self.value = tag, value


def typed(tag, xs):
    fmt = {86: "<d", 82: ">d", 85: "<f", 81: ">f"}[tag]
    return Tag(tag, b"".join(struct.pack(fmt, x) for x in xs))


def segment(kind, index, seq, cols, **extra):
    m = {"schema_version": 1, "instrument": "fuzz1", "curve_id": "map/0001",
         "curve_index": 1, "segment_index": index, "kind": kind, "seq": seq}
    m.update(extra)
    m.update(cols)
    return m


def jnum(x):
    return repr(float(x))


def json_dumps(m):
    import json
    return json.dumps(m, separators=(",", ":")).encode()


def main():
    t, h, f = hertz()
    tr, hr, fr = t[::-1], h[::-1], f[::-1]
    n = 60
    t2, h2, f2 = t[::200 // n], h[::200 // n], f[::200 // n]

    # ----- segment_json -----
    app = segment("approach", 0, 1, {"time_s": t, "height_measured_m": h, "force_N": f},
                  spring_constant_N_per_m=0.05, tip_radius_m=2.5e-6, speed_m_per_s=5e-6,
                  sampling_rate_Hz=1000.0)
    ret = segment("retract", 1, 2, {"time_s": [x + 0.2 for x in t], "height_measured_m": hr,
                                    "force_N": fr}, speed_m_per_s=5e-6)
    out("segment_json", "approach.json", json_dumps(app))
    out("segment_json", "approach-retract.json", json_dumps(app) + SEP + json_dumps(ret))
    volts = segment("approach", 0, 0, {"height_piezo_m": h2, "deflection_V": [x / 0.05 / 5e-8 for x in f2]},
                    spring_constant_N_per_m=0.05, sensitivity_m_per_V=5e-8, last=True,
                    position_x_m=1e-5, position_y_m=2e-5, grid_index=[3, 4], source="x.jpk-force")
    out("segment_json", "volts-last.json", json_dumps(volts))
    tip = segment("approach", 0, 5, {"tip_position_m": h2, "deflection_m": [x / 0.05 for x in f2]},
                  spring_constant_N_per_m=0.05)
    pause = segment("pause", 1, 6, {"tip_position_m": [h2[-1]] * 10, "deflection_m": [f2[-1] / 0.05] * 10})
    out("segment_json", "tip-pause.json", json_dumps(tip) + SEP + json_dumps(pause))
    out("segment_json", "bad-version2.json", b'{"schema_version":2,"instrument":"i"}')

    # ----- segment_cbor -----
    def cbor_seg(m, tag):
        m = dict(m)
        for k in ("time_s", "height_measured_m", "height_piezo_m", "deflection_m",
                  "deflection_V", "force_N", "tip_position_m"):
            if k in m:
                m[k] = typed(tag, m[k]) if tag else [float(x) for x in m[k]]
        return cb(m)
    out("segment_cbor", "approach-f64le.cbor", cbor_seg(app, 86))
    out("segment_cbor", "approach-retract-f64be.cbor", cbor_seg(app, 82) + SEP + cbor_seg(ret, 82))
    out("segment_cbor", "volts-f32le.cbor", cbor_seg(volts, 85))
    out("segment_cbor", "tip-pause-f32be.cbor", cbor_seg(tip, 81) + SEP + cbor_seg(pause, 81))
    out("segment_cbor", "plain-arrays.cbor", cbor_seg(volts, None))
    small = segment("approach", 0, 1, {"height_measured_m": [3, 2, 1, 0], "force_N": [0, 0, 1, 2]})
    out("segment_cbor", "int-arrays.cbor", cb(small))

    # ----- jpk -----
    spot3 = real("fmt-jpk-fd_spot3-0192.jpk-force")
    out("jpk", "spot3-raw.jpk-force", spot3)
    out("jpk", "spot3-unpacked", pack(unzip(spot3)))
    qi = real("fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data")
    keep = lambda n: (not n.startswith("index/") or n.startswith(("index/0/", "index/1/"))) \
        and "smoothed" not in n and not n.endswith((".jpk-qi-image", ".png"))
    out("jpk", "qi-data-2curves-unpacked", pack(unzip(qi, keep)))

    # ----- afm_workshop -----
    def aw(name, step):
        b = real(name)
        hdr = next(i for i, l in enumerate(b.split(b"\n")) if l.startswith(b"Extend")) + 1
        return decimate(b, hdr, step)
    out("afm_workshop", "2018-single.csv", aw("fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv", 4))
    out("afm_workshop", "2020-force-nN.csv", aw("fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv", 10))
    out("afm_workshop", "2021-01-15.csv", aw("fmt-afm-workshop-fd_single_2021-01-15.csv", 30))
    out("afm_workshop", "2021-10-22.csv", aw("fmt-afm-workshop-fd_single_2021-10-22_14.16.csv", 12))

    # ----- afm_workshop_zip -----
    mp = real("fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip")
    out("afm_workshop_zip", "map16-raw.zip", mp)
    members = unzip(mp)[:4]
    out("afm_workshop_zip", "map4-unpacked", pack([(n, decimate(c, 12, 8)) for n, c in members]))

    # ----- chiaro -----
    ch = unzip(real("fmt-chiaro-txt_AEBP1_Indentation_002.zip"))[0][1]
    lines = ch.split(b"\n")
    hdr = next(i for i, l in enumerate(lines) if l.startswith(b"Time (s)\tLoad")) + 1
    out("chiaro", "aebp1.txt", decimate(ch, hdr, 40))
    out("chiaro", "aebp1-unpacked", pack([("a/AEBP1_1.txt", decimate(ch, hdr, 80)),
                                          ("a/AEBP1_2.txt", decimate(ch, hdr, 97))]))

    # ----- ntmdt (synthetic: the real file's license is unchecked) -----
    rows = []
    for i in range(120):
        z = -8000.0 + 100.0 * i  # nm
        a = 1.47 if i < 10 else 1.47 + max(0.0, (i - 60) * 0.02)
        r = 1.47 if i < 5 else 1.47 + max(0.0, (i - 65) * 0.018)
        rows.append(("%.4f\t%.4f\t%.4f" % (z, a, r)).replace(".", ","))
    out("ntmdt", "synthetic.txt", ("\r\n".join(rows) + "\r\n").encode())
    out("ntmdt", "synthetic-point.txt", ("\n".join(r.replace(",", ".") for r in rows[::3]) + "\n").encode())

    # ----- igor -----
    out("igor", "SiN_FD_plot.ibw", real("fmt-igor-fd_SiN_FD_plot.ibw"))

    # ----- tab -----
    tab = real("fmt-tab-fd_version_0.13.3.tab")
    tl = tab.split(b"\n")
    th = next(i for i, l in enumerate(tl) if l.startswith(b"# force")) + 1
    out("tab", "v0.13.3.tab", decimate(tab, th, 20))

    # ----- hdf5 (afmformats' export; needs h5py, e.g. .venv-nanite) -----
    try:
        import h5py
        import numpy as np
    except ImportError:
        print("hdf5: h5py not importable, hdf5 seeds not written")
    else:
        # The real export decimated (every 20th sample) with its attributes,
        # gzip and Fletcher-32 as afmformats writes them.
        buf = io.BytesIO()
        with h5py.File(io.BytesIO(real("fmt-hdf5-fd_version_0.13.3.h5")), "r") as src, \
                h5py.File(buf, "w") as dst:
            dst.attrs.update(src.attrs)
            for key, g in src.items():
                d = dst.create_group(key)
                d.attrs.update(g.attrs)
                for col, ds in g.items():
                    c = d.create_dataset(col, data=ds[::20], compression="gzip", fletcher32=True)
                    c.attrs.update(ds.attrs)
        out("hdf5", "v0.13.3-decimated.h5", buf.getvalue())
        for label, filters in (("plain", {}), ("gzip-fletcher32", {"compression": "gzip", "fletcher32": True})):
            buf = io.BytesIO()
            with h5py.File(buf, "w") as h5:
                h5.attrs["software"] = "afmformats"
                h5.attrs["software version"] = "0.18.7"
                for enum in (0, 1):
                    g = h5.create_group(str(enum))
                    for k, v in (("imaging mode", "force-distance"), ("spring constant", 0.05),
                                 ("sensitivity", 5e-8), ("speed approach", 5e-6), ("rate approach", 2000.0),
                                 ("enum", enum), ("grid index x", enum), ("grid index y", 0)):
                        g.attrs[k] = v
                    n = len(t2)
                    cols = {"force": (list(f2) + list(f2[::-1]), "N"),
                            "height (measured)": (list(h2) + list(h2[::-1]), "m"),
                            "time": ([t for t in t2] + [t + 1 for t in t2], "s")}
                    for col, (v, unit) in cols.items():
                        d = g.create_dataset(col, data=np.asarray(v, dtype=float), **filters)
                        d.attrs["unit"] = unit
                    d = g.create_dataset("segment", data=np.asarray([0] * n + [1] * n, dtype=np.uint8), **filters)
                    d.attrs["unit"] = ""
            out("hdf5", "synthetic-%s.h5" % label, buf.getvalue())

    # ----- csv_curve (afmfit's own columns; synthetic) -----
    def csv(sep, with_segment=True, meta=True):
        lines = []
        if meta:
            lines += ["# spring_constant_N_per_m: 0.05", "# tip_radius_m: 2.5e-6", "# speed_approach_m_per_s: 5e-6"]
        cols = ["time_s", "height_measured_m", "force_N"] + (["segment"] if with_segment else [])
        lines.append(sep.join(cols))
        for i in range(len(t2)):
            r = [repr(t2[i]), repr(h2[i]), repr(f2[i])] + (["approach"] if with_segment else [])
            lines.append(sep.join(r))
        for i in range(len(t2)):
            r = [repr(t2[i] + 1), repr(h2[-1 - i]), repr(f2[-1 - i])] + (["1"] if with_segment else [])
            lines.append(sep.join(r))
        return ("\n".join(lines) + "\n").encode()
    out("csv_curve", "segments.csv", csv(","))
    out("csv_curve", "turning-point.tsv", csv("\t", with_segment=False))
    out("csv_curve", "semicolon-nometa.csv", csv(";", meta=False))
    volts = ["# sensitivity_m_per_V: 5e-8", "# spring_constant: 0.05", "height_piezo_m,deflection_V,segment"]
    volts += ["%r,%r,0" % (h2[i], f2[i] / 0.05 / 5e-8) for i in range(len(h2))]
    volts += ["%r,nan,1" % h2[-1], "%r,,1" % h2[-2]]
    out("csv_curve", "volts.csv", ("\n".join(volts) + "\n").encode())

    # ----- any_file: first byte picks the suffix -----
    def pick(suffix):
        return bytes([SUFFIXES.index(suffix)])
    corpus = os.path.join(HERE, "corpus")
    for target, suffix in (("jpk", ".jpk-force"), ("afm_workshop", ".csv"), ("csv_curve", ".csv"),
                           ("csv_curve", ".tsv"), ("chiaro", ".txt"), ("ntmdt", ".txt"),
                           ("csv_curve", ".txt"), ("igor", ".ibw"), ("tab", ".tab"),
                           ("afm_workshop_zip", ".zip")):
        d = os.path.join(corpus, target)
        for name in sorted(n for n in os.listdir(d) if n.startswith("seed-")):
            if "unpacked" in name and suffix != ".zip":
                continue
            if target == "jpk" and name != "seed-spot3-raw.jpk-force":
                continue
            if target == "csv_curve" and suffix != ".csv" and "segments" not in name:
                continue
            with open(os.path.join(d, name), "rb") as fh:
                data = fh.read()
            if len(data) > 45000:
                continue
            out("any_file", "%s%s-%s" % (target, suffix, name[5:]), pick(suffix) + data)


if __name__ == "__main__":
    main()
