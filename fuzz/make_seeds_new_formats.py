#!/usr/bin/env python3
"""Writes the seeds of the nanoscope and park fuzz corpora (issue 17) and the
synthetic Park file of the unit tests.

The NanoScope seeds are Bruker's Apache-2.0 example Force.spm and the MIT
Sapphire .001 (both in tests/data/, see tests/data/SOURCES.md). The only real
Park file is AGPL and is not copied: `park_synthetic.tiff` is made here from
the layout in src/formats/park.rs (2 points, 4 channels, 64 float32 samples,
the approach padded with repeats after its last real sample).

Usage: python3 fuzz/make_seeds_new_formats.py
"""
import math
import os
import shutil
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


def park_synthetic():
    n_all, n_points = 64, 2
    chans = [("Vertical (A-B)", "V"), ("Force", "nN"), ("Z Scan", "um"), ("Time Stamp", "usec")]
    h = bytearray(1400)
    for i, (name, unit) in enumerate(chans):
        rec = name.encode("utf-16-le").ljust(64, b"\0") + unit.encode("utf-16-le").ljust(16, b"\0")
        rec += struct.pack("<dii", 1.0, 1 if unit in ("um", "usec") else 0, 0 if unit in ("um", "usec") else 1)
        h[96 * i:96 * i + 96] = rec
    h[768:788] = struct.pack("<5i", len(chans), 0, n_all, n_points, 2)
    h[788:804] = struct.pack("<4f", 10.0, 10.0, 0.02, 0.02)
    k, volt_per_um, limit_v = 0.5, 50.0, 1.0
    h[976:1000] = struct.pack("<ddff", k, volt_per_um, limit_v, 0.0)
    h[1108:1112] = struct.pack("<i", 2)
    for p in range(n_points):
        h[1208 + 12 * p:1220 + 12 * p] = struct.pack("<3f", 1.5 + p, -2.0, 0.0)
    sens = 1e-6 / volt_per_um  # m/V
    data = bytearray()
    half, real = n_all // 2, n_all // 2 - 4
    for p in range(n_points):
        z, f, v, t = [], [], [], []
        for i in range(n_all):
            j = min(i, real - 1) if i < half else i  # the approach stops early: repeats
            if j < half:
                zz = -0.3 * j / (half - 1)  # µm, down towards the sample
            else:
                zz = -0.3 * (1 - (j - half) / (half - 1))
            delta = max(0.0, -zz - 0.15)  # µm of indentation
            ff = 2000.0 * delta ** 1.5  # nN
            z.append(zz)
            f.append(ff)
            v.append(ff * 1e-9 / k / sens)
            t.append(100.0 + 1e5 * j)
        for col in (v, f, z, t):
            data += struct.pack("<%df" % n_all, *col)
    # TIFF: 1 × 1 grey image, Park magic tag, spectroscopy header and data.
    entries = []
    pixel_at = 8
    extra = bytearray(b"\0")  # the pixel
    def blob(b):
        nonlocal extra
        at = 8 + len(extra)
        extra += b
        if len(extra) % 2:
            extra += b"\0"
        return at
    h_at = blob(bytes(h))
    d_at = blob(bytes(data))
    ifd_at = 8 + len(extra)
    tags = [
        (256, 4, 1, 1), (257, 4, 1, 1), (258, 3, 1, 8), (259, 3, 1, 1), (262, 3, 1, 1),
        (273, 4, 1, pixel_at), (277, 3, 1, 1), (278, 4, 1, 1), (279, 4, 1, 1),
        (50432, 4, 1, 235082497), (50438, 7, len(h), h_at), (50439, 1, len(data), d_at),
    ]
    ifd = struct.pack("<H", len(tags))
    for tag, typ, count, value in tags:
        if typ == 3:
            ifd += struct.pack("<HHIHH", tag, typ, count, value, 0)
        else:
            ifd += struct.pack("<HHII", tag, typ, count, value)
    ifd += struct.pack("<I", 0)
    return b"II*\0" + struct.pack("<I", ifd_at) + bytes(extra) + ifd


def out(target, name, data):
    d = os.path.join(HERE, "corpus", target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "seed-" + name), "wb") as f:
        f.write(data)


def main():
    tiff = park_synthetic()
    with open(os.path.join(REPO, "tests", "data", "park_synthetic.tiff"), "wb") as f:
        f.write(tiff)
    out("park", "synthetic.tiff", tiff)
    for name in ["nanoscopepy_Force.spm", "scifidatasets_BrukerReader_ForceCurve_Sapphire_TAP525.001"]:
        with open(os.path.join(REPO, "tests", "data", name), "rb") as f:
            out("nanoscope", name.split("_", 1)[1], f.read())


if __name__ == "__main__":
    main()
