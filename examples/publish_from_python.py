#!/usr/bin/env python3
"""Publish force curves to the afmfit fitter from an instrument's own Python.

Written only from the wire contract (schemas/afmfit.Segment.json): each
segment of a curve (approach, then retract) is one JSON object put on
`<prefix>/<instrument>/segments` with the official zenoh binding
(`pip install eclipse-zenoh==1.10.2`, the version afmfit is built with).
The fits come back on `<prefix>/<instrument>/fits/<model>`.

    python examples/publish_from_python.py --connect tcp/FITTER-PC:7447

sends one synthetic curve (Hertz, E = 2 kPa) and prints the fitter's
final fits for it. An acquisition script needs only `open_session` and
`publish_curve` (the ten lines the README shows), called after each curve
with its own arrays (SI units: m, N).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading

import zenoh


def open_session(endpoint: str) -> zenoh.Session:
    """A zenoh client session to the fitter (or a router) at `endpoint`."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return zenoh.open(conf)


def publish_curve(session, instrument, curve_id, index, seq, segments, k, radius, prefix="afm"):
    """Puts one curve, `segments` = [(kind, height_m, force_N), ...] in order;
    `seq` counts every segment of the instrument (start at 0). Returns the next seq."""
    for i, (kind, height_m, force_n) in enumerate(segments):
        msg = {"schema_version": 1, "instrument": instrument, "curve_id": curve_id,
               "curve_index": index, "segment_index": i, "kind": kind, "seq": seq + i,
               "height_measured_m": list(height_m), "force_N": list(force_n),
               "spring_constant_N_per_m": k, "tip_radius_m": radius}
        session.put(f"{prefix}/{instrument}/segments", json.dumps(msg),
                    encoding=zenoh.Encoding.APPLICATION_JSON,
                    attachment=f"zid={session.info.zid()}")  # optional: names the sender
    return seq + len(segments)


def synthetic_curve(e_pa=2000.0, radius=2.5e-6, k=0.05, n=500):
    """Approach and retract of a Hertz paraboloid (ν = 0.5), contact at
    base height 0: F = 4/3 · E/(1-ν²) · √R · δ^1.5."""
    z = [2e-6 - 3e-6 * i / (n - 1) for i in range(n)]  # tip position, m
    f = [4 / 3 * e_pa / 0.75 * math.sqrt(radius) * max(-zi, 0.0) ** 1.5 for zi in z]
    height = [zi - fi / k for zi, fi in zip(z, f)]  # base = tip - deflection
    return [("approach", height, f), ("retract", height[::-1], f[::-1])]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="zenoh endpoint of the fitter")
    ap.add_argument("--prefix", default="afm", help="key prefix of the fitter")
    ap.add_argument("--instrument", default="python", help="instrument id")
    ap.add_argument("--curve-id", default="python/0000", help="curve id")
    ap.add_argument("--seq", type=int, default=0, help="sequence number of the first segment")
    ap.add_argument("--wait", type=float, default=20.0, help="seconds to wait for the final fits (0: do not)")
    args = ap.parse_args()

    session = open_session(args.connect)
    finals = []
    done = threading.Event()

    def on_fit(sample):
        fit = json.loads(sample.payload.to_bytes())
        if fit.get("curve_id") == args.curve_id and fit.get("stage") == "final":
            finals.append(fit)
            print(f"final fit: {fit['model']} {fit['status']} E_Pa={fit.get('E_Pa')} "
                  f"Eapp_Pa={fit.get('Eapp_Pa')}", flush=True)
            done.set()

    sub = session.declare_subscriber(f"{args.prefix}/{args.instrument}/fits/*", on_fit)
    # A put with nobody subscribed is lost: wait until the fitter listens.
    pub = session.declare_publisher(f"{args.prefix}/{args.instrument}/segments")
    for _ in range(100):
        if pub.matching_status.matching:
            break
        threading.Event().wait(0.1)
    else:
        print(f"no fitter subscribes to {args.prefix}/{args.instrument}/segments", file=sys.stderr)
        return 1
    pub.undeclare()
    publish_curve(session, args.instrument, args.curve_id, 0, args.seq,
                  synthetic_curve(), k=0.05, radius=2.5e-6, prefix=args.prefix)
    ok = args.wait <= 0 or done.wait(args.wait)
    sub.undeclare()
    session.close()
    if not ok:
        print(f"no final fit for {args.curve_id} within {args.wait} s", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
