#!/usr/bin/env python3
"""Python interoperability check of `afmfit serve`.

Written only from the JSON Schemas in `schemas/` (the wire contract): a
Python client that knows nothing of the Rust code talks to the daemon over
zenoh with the official Python binding (segments as JSON, and one curve as
CBOR with RFC 8746 typed arrays built with cbor2), then reads the daemon's
MCAP log with the official Python reader.

    scripts/python_env.sh
    .venv-interop/bin/python tests/python/interop.py --afmfit target/release/afmfit

Exits 0 when every check passes, 1 with a list of failures otherwise,
2 on a usage or setup error. The daemon is always stopped (killed if need
be) before the script exits.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

try:
    import cbor2
    import jsonschema
    import zenoh
    from mcap.reader import make_reader
except ImportError as e:  # pragma: no cover - setup error
    sys.exit(
        f"interop.py: missing Python package ({e}); run scripts/python_env.sh "
        "and use .venv-interop/bin/python"
    )

REPO = Path(__file__).resolve().parents[2]
SCHEMAS = REPO / "schemas"

PREFIX = "afm"
INSTRUMENT = "py"
FITTER_ID = "pyfit"
MODELS = ("kvm", "hertz_para")

# Synthetic curves: Hertz paraboloid, F = 4/3 · E/(1−ν²) · √R · δ^1.5.
E_TRUE = 2000.0  # Pa
NU = 0.5
R_TIP = 2.5e-6  # m
K_SPRING = 0.05  # N/m
SPEED = 5e-6  # m/s
N_SAMPLES = 500
Z_TOP, Z_BOTTOM = 2e-6, -1e-6  # tip position range, contact at 0
NOISE_N = 2e-12  # N, σ of the deterministic noise
N_CURVES = 3
TOLERANCE = 0.10  # relative, on E_Pa / Eapp_Pa


class Checks:
    """Collects pass/fail lines for the report."""

    def __init__(self) -> None:
        self.failures: list[str] = []
        self.passed: list[str] = []

    def check(self, ok: bool, what: str) -> bool:
        (self.passed if ok else self.failures).append(what)
        print(f"  {'ok  ' if ok else 'FAIL'} {what}", flush=True)
        return ok


def load_schema(title: str) -> dict:
    with open(SCHEMAS / f"{title}.json", encoding="utf-8") as f:
        schema = json.load(f)
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


def foxglove_form(schema):
    """The schema in the subset Foxglove reads, as schemas/README.md says the
    MCAP log embeds it: a nullable field's ["T", "null"] written as T, a
    oneOf of string constants as {"type": "string", "enum": [...]}."""
    if isinstance(schema, list):
        return [foxglove_form(x) for x in schema]
    if not isinstance(schema, dict):
        return schema
    out = {k: foxglove_form(v) for k, v in schema.items()}
    t = out.get("type")
    if isinstance(t, list):
        kept = [x for x in t if x != "null"]
        if len(kept) == 1:
            out["type"] = kept[0]
    alts = out.get("oneOf")
    if isinstance(alts, list) and alts and all(isinstance(a, dict) and isinstance(a.get("const"), str) for a in alts):
        del out["oneOf"]
        out["type"] = "string"
        out["enum"] = [a["const"] for a in alts]
    return out


def schema_errors(instance, schema: dict) -> list[str]:
    v = jsonschema.Draft202012Validator(schema)
    return [f"{'/'.join(map(str, e.absolute_path)) or '<root>'}: {e.message}" for e in v.iter_errors(instance)]


def to_cbor(m: dict) -> bytes:
    """A segment as CBOR: float arrays as RFC 8746 typed arrays (tag 86)."""
    out = {}
    for k, v in m.items():
        if isinstance(v, list) and v and all(isinstance(x, float) for x in v):
            out[k] = cbor2.CBORTag(86, struct.pack(f"<{len(v)}d", *v))
        else:
            out[k] = v
    return cbor2.dumps(out)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------- curves


def hertz_force(delta: float) -> float:
    if delta <= 0.0:
        return 0.0
    return 4.0 / 3.0 * E_TRUE / (1.0 - NU * NU) * math.sqrt(R_TIP) * delta**1.5


def make_curve(index: int, seq0: int, segment_schema: dict) -> list[dict]:
    """Approach and retract segments of one curve, as schema-shaped dicts.

    Even curves carry `height_measured_m` (base height; the fitter adds
    force/k to get the tip position), odd curves carry `tip_position_m`
    directly: both position columns the schema offers.
    """
    props = segment_schema["properties"]
    rng = random.Random(1000 + index)  # deterministic noise
    dt = (Z_TOP - Z_BOTTOM) / SPEED / (N_SAMPLES - 1)
    z = [Z_TOP + (Z_BOTTOM - Z_TOP) * i / (N_SAMPLES - 1) for i in range(N_SAMPLES)]
    force = [hertz_force(-zi) + rng.gauss(0.0, NOISE_N) for zi in z]
    use_height = index % 2 == 0
    segments = []
    for seg_index, kind in enumerate(("approach", "retract")):
        zs, fs = (z, force) if kind == "approach" else (z[::-1], force[::-1])
        t0 = seg_index * N_SAMPLES * dt
        msg = {
            "schema_version": 1,
            "instrument": INSTRUMENT,
            "curve_id": f"interop/{index:04d}",
            "curve_index": index,
            "segment_index": seg_index,
            "kind": kind,
            "seq": seq0 + seg_index,
            "timestamp_ns": 1_700_000_000_000_000_000 + index * 2_000_000_000 + int(t0 * 1e9),
            "sampling_rate_Hz": 1.0 / dt,
            "time_s": [t0 + i * dt for i in range(N_SAMPLES)],
            "force_N": fs,
            "spring_constant_N_per_m": K_SPRING,
            "tip_radius_m": R_TIP,
            "speed_m_per_s": SPEED,
            "source": "tests/python/interop.py",
        }
        if use_height:
            msg["height_measured_m"] = [zi - fi / K_SPRING for zi, fi in zip(zs, fs)]
        else:
            msg["tip_position_m"] = list(zs)
        unknown = set(msg) - set(props)
        assert not unknown, f"field(s) not in afmfit.Segment: {unknown}"
        segments.append(msg)
    return segments


# ---------------------------------------------------------------- daemon


class Daemon:
    def __init__(self, binary: str, port: int, workdir: Path) -> None:
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.log_dir = workdir / "logs"
        self.stderr_path = workdir / "afmfit-serve.stderr"
        self._stderr = open(self.stderr_path, "wb")
        cmd = [
            binary, "serve",
            "--listen", self.endpoint,
            "--log-dir", str(self.log_dir),
            "--id", FITTER_ID,
            "--prefix", PREFIX,
        ]
        print(f"starting: {' '.join(cmd)}", flush=True)
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._stderr)
        self.stdout = b""

    def stderr_text(self) -> str:
        try:
            return self.stderr_path.read_text(errors="replace")
        except OSError:
            return ""

    def wait_up(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                return False
            if "afmfit serve:" in self.stderr_text():
                return True
            time.sleep(0.05)
        return False

    def stop(self, timeout: float = 30.0) -> int:
        """SIGINT, wait for a clean exit, return the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        self.stdout = out or b""
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        self._stderr.close()


# ---------------------------------------------------------------- zenoh


def open_session(endpoint: str) -> "zenoh.Session":
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", json.dumps([]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def wait_alive(session, key: str, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for reply in session.liveliness().get(key, timeout=1.0):
            try:
                if str(reply.ok.key_expr) == key:
                    return True
            except Exception:  # an error reply: try again
                pass
        time.sleep(0.2)
    return False


class Collector:
    """Thread-safe list of (key, encoding, bytes) from a subscriber callback."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.items: list[tuple[str, str, bytes]] = []

    def __call__(self, sample) -> None:
        item = (str(sample.key_expr), str(sample.encoding), sample.payload.to_bytes())
        with self.lock:
            self.items.append(item)

    def snapshot(self) -> list[tuple[str, str, bytes]]:
        with self.lock:
            return list(self.items)


def wait_for(pred, timeout: float, step: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return pred()


# ---------------------------------------------------------------- main


def run(args, c: Checks) -> None:
    seg_schema = load_schema("afmfit.Segment")
    fit_schema = load_schema("afmfit.Fit")
    event_schema = load_schema("afmfit.Event")
    status_schema = load_schema("afmfit.Status")
    fitted_schema = load_schema("afmfit.FittedCurve")

    # Messages first, so a schema mismatch shows before anything starts.
    good: list[dict] = []
    for i in range(N_CURVES):
        good += make_curve(i, seq0=2 * i, segment_schema=seg_schema)
    for m in good:
        errs = schema_errors(m, seg_schema)
        assert not errs, f"our own segment fails afmfit.Segment: {errs[:3]}"
    bad = dict(good[0], curve_id="interop/bad", curve_index=99, kind="sideways", seq=len(good))
    c.check(bool(schema_errors(bad, seg_schema)), "the bad segment (kind 'sideways') is invalid per afmfit.Segment")
    # The last curve goes as CBOR, sample arrays as RFC 8746 typed arrays
    # (tag 86: float64 little endian), built with cbor2 from the same keys.
    cbor_from = len(good) - 2
    sent = [json.dumps(m, separators=(",", ":")).encode() for m in good[:cbor_from]]
    sent += [to_cbor(m) for m in good[cbor_from:]]
    encodings = [zenoh.Encoding.APPLICATION_JSON] * cbor_from + [zenoh.Encoding.APPLICATION_CBOR] * 2
    sent_bad = json.dumps(bad, separators=(",", ":")).encode()

    port = args.port or free_port()
    workdir = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="afmfit-interop-"))
    workdir.mkdir(parents=True, exist_ok=True)
    daemon = Daemon(args.afmfit, port, workdir)
    session = None
    try:
        if not daemon.wait_up(15.0):
            raise RuntimeError(f"daemon did not come up; stderr:\n{daemon.stderr_text()}")
        session = open_session(daemon.endpoint)
        alive_key = f"{PREFIX}/fitter/{FITTER_ID}/alive"
        if not c.check(wait_alive(session, alive_key, 10.0), f"liveliness token {alive_key} seen"):
            raise RuntimeError("fitter not alive")

        fits, events, fitted = Collector(), Collector(), Collector()
        subs = [
            session.declare_subscriber(f"{PREFIX}/{INSTRUMENT}/fits/*", fits),
            session.declare_subscriber(f"{PREFIX}/{INSTRUMENT}/events", events),
            session.declare_subscriber(f"{PREFIX}/{INSTRUMENT}/fitted/*", fitted),
        ]
        time.sleep(0.5)  # let the subscriptions propagate to the daemon

        seg_key = f"{PREFIX}/{INSTRUMENT}/segments"
        pub = session.declare_publisher(
            seg_key,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        # The attachment states who sends (schemas/README.md): optional.
        sender = f"zid={session.info.zid()}"
        for payload, encoding in zip(sent, encodings):
            pub.put(payload, encoding=encoding, attachment=sender)
            time.sleep(0.02)
        pub.put(sent_bad)

        def finals() -> dict:
            out = {}
            for key, _enc, data in fits.snapshot():
                try:
                    f = json.loads(data)
                except ValueError:
                    continue
                if f.get("stage") == "final":
                    out[(f.get("curve_id"), f.get("model"))] = f
            return out

        want = {(f"interop/{i:04d}", m) for i in range(N_CURVES) for m in MODELS}

        def bad_event():
            for _k, _e, data in events.snapshot():
                try:
                    ev = json.loads(data)
                except ValueError:
                    continue
                # A message that does not parse has no trusted seq or
                # curve_id: any warning about this instrument is it (the
                # good curves raise none, checked below).
                if ev.get("level") == "warning" and ev.get("instrument") in (INSTRUMENT, None):
                    return ev
            return None

        wait_for(lambda: want <= set(finals()) and bad_event() is not None, args.timeout)

        # ---- fits
        print("fits:", flush=True)
        all_fits = fits.snapshot()
        c.check(len(all_fits) > 0, f"{len(all_fits)} fit messages received on {PREFIX}/{INSTRUMENT}/fits/*")
        invalid = []
        for key, enc, data in all_fits:
            try:
                f = json.loads(data)
            except ValueError as e:
                invalid.append(f"{key}: not JSON ({e})")
                continue
            errs = schema_errors(f, fit_schema)
            if errs:
                invalid.append(f"{key}: {errs[:3]}")
            if key.rsplit("/", 1)[-1] != f.get("model"):
                invalid.append(f"{key}: model {f.get('model')!r} does not match the key")
            if f.get("stage") not in ("approach", "final"):
                invalid.append(f"{key}: stage {f.get('stage')!r}")
        c.check(not invalid, "every fit validates against schemas/afmfit.Fit.json" + (f": {invalid[:5]}" if invalid else ""))
        encs = sorted({enc for _k, enc, _d in all_fits})
        c.check(all(e.startswith("application/json") for e in encs), f"fit encoding is application/json ({encs})")

        got = finals()
        for cid, model in sorted(want):
            f = got.get((cid, model))
            if not c.check(f is not None, f"final {model} fit for {cid} received"):
                continue
            c.check(
                f["status"] == "ok" and f["fitter"] == FITTER_ID and f["instrument"] == INSTRUMENT,
                f"  {cid} {model}: status {f['status']!r} {f.get('reason') or ''}".rstrip(),
            )
            field = "Eapp_Pa" if model == "kvm" else "E_Pa"
            e = f.get(field)
            rel = (e / E_TRUE - 1.0) if isinstance(e, (int, float)) else None
            c.check(
                rel is not None and abs(rel) <= TOLERANCE,
                f"  {cid} {model}: {field} = {e!r} Pa (truth {E_TRUE:g}, "
                + (f"{rel:+.2%})" if rel is not None else "missing)"),
            )

        # ---- fitted curves (decimated, for plotting)
        fitted_msgs = fitted.snapshot()
        bad_fitted = []
        for key, _enc, data in fitted_msgs:
            try:
                errs = schema_errors(json.loads(data), fitted_schema)
            except ValueError as e:
                errs = [f"not JSON: {e}"]
            if errs:
                bad_fitted.append(f"{key}: {errs[:3]}")
        c.check(
            fitted_msgs and not bad_fitted,
            f"{len(fitted_msgs)} fitted-curve messages validate against afmfit.FittedCurve"
            + (f": {bad_fitted[:3]}" if bad_fitted else ""),
        )

        # ---- events
        print("events:", flush=True)
        bad_events = []
        for key, _enc, data in events.snapshot():
            try:
                errs = schema_errors(json.loads(data), event_schema)
            except ValueError as e:
                errs = [f"not JSON: {e}"]
            if errs:
                bad_events.append(f"{key}: {errs[:3]}")
        c.check(not bad_events, f"{len(events.snapshot())} events validate against afmfit.Event" + (f": {bad_events[:3]}" if bad_events else ""))
        ev = bad_event()
        if c.check(ev is not None, "an event about the bad segment arrived on afm/py/events"):
            c.check(
                bool(ev.get("code")) and bool(ev.get("message")) and ev.get("level") == "warning",
                f"  event: level={ev.get('level')!r} code={ev.get('code')!r} message={ev.get('message')!r}",
            )
        n_ev = len(events.snapshot())
        c.check(n_ev == 1, f"exactly one event on afm/py/events (the good curves raise none): {n_ev}")

        # ---- status
        print("status:", flush=True)
        status = None
        for reply in session.get(f"{PREFIX}/fitter/{FITTER_ID}/status", timeout=5.0):
            try:
                status = json.loads(reply.ok.payload.to_bytes())
                break
            except Exception as e:  # error reply or bad JSON
                c.check(False, f"status reply: {e!r}")
        if c.check(status is not None, f"status reply on {PREFIX}/fitter/{FITTER_ID}/status"):
            errs = schema_errors(status, status_schema)
            c.check(not errs, "status validates against afmfit.Status" + (f": {errs[:3]}" if errs else ""))
            cnt = status.get("counters", {})
            c.check(
                cnt.get("segments_received", 0) >= len(sent) + 1 and cnt.get("segments_rejected", 0) >= 1,
                f"  counters: segments_received={cnt.get('segments_received')} (≥ {len(sent) + 1}), "
                f"segments_rejected={cnt.get('segments_rejected')} (≥ 1), "
                f"curves_completed={cnt.get('curves_completed')}, fits_published={cnt.get('fits_published')}",
            )

        for s in subs:
            s.undeclare()
        pub.undeclare()
        session.close()
        session = None

        # ---- stop and read the log
        print("log:", flush=True)
        rc = daemon.stop()
        c.check(rc == 0, f"daemon exited {rc} after SIGINT")
        paths = [Path(p) for p in daemon.stdout.decode(errors="replace").split() if p.endswith(".mcap")]
        if not c.check(bool(paths) and all(p.is_file() for p in paths), f"MCAP file(s) printed on stdout: {[str(p) for p in paths]}"):
            return
        check_mcap(paths, sent, sent_bad, c)
    finally:
        if session is not None:
            try:
                session.close()
            except Exception:
                pass
        daemon.kill()
        if c.failures:
            print(f"daemon stderr ({daemon.stderr_path}):\n{daemon.stderr_text()}", flush=True)
        elif not args.workdir and not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)


def check_mcap(paths: list[Path], sent: list[bytes], sent_bad: bytes, c: Checks) -> None:
    seg_topic = f"/{PREFIX}/{INSTRUMENT}/segments"
    logged_segments: list[bytes] = []
    channels: dict[str, tuple[str, str, str]] = {}  # topic -> (message enc, schema enc, schema name)
    json_bad: list[str] = []
    n_messages = 0
    metadata_names: list[str] = []
    exact_schemas: dict = {}
    for path in paths:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages():
                n_messages += 1
                channels[channel.topic] = (
                    channel.message_encoding,
                    schema.encoding if schema else "",
                    schema.name if schema else "",
                )
                if channel.topic == seg_topic:
                    logged_segments.append(bytes(message.data))
                if channel.message_encoding == "json":
                    try:
                        obj = json.loads(message.data)
                    except ValueError as e:
                        json_bad.append(f"{channel.topic}: not JSON ({e})")
                        continue
                    if schema is not None and schema.encoding == "jsonschema":
                        # The log embeds the Foxglove form of the contract's
                        # schema; messages are checked against the contract.
                        if schema.name not in exact_schemas:
                            exact_schemas[schema.name] = load_schema(schema.name)
                            if json.loads(schema.data) != foxglove_form(exact_schemas[schema.name]):
                                json_bad.append(f"{channel.topic}: embedded schema {schema.name} is not the Foxglove form of schemas/{schema.name}.json")
                        exact = exact_schemas[schema.name]
                        errs = schema_errors(obj, exact)
                        # The deliberately bad segment is logged as received: it
                        # must be the only message that fails its schema.
                        if errs and bytes(message.data) != sent_bad:
                            json_bad.append(f"{channel.topic}: {errs[:3]}")
                elif channel.message_encoding == "cbor":
                    try:
                        cbor2.loads(message.data)
                    except Exception as e:
                        json_bad.append(f"{channel.topic}: not CBOR ({e})")
            # iter_metadata reads the summary/index; open afresh.
            f.seek(0)
            metadata_names += [m.name for m in make_reader(f).iter_metadata()]
    print(f"  {n_messages} messages on {len(channels)} channels in {len(paths)} file(s)", flush=True)
    for topic in sorted(channels):
        print(f"    {topic}: {channels[topic]}", flush=True)
    missing = [i for i, b in enumerate(sent) if b not in logged_segments]
    c.check(not missing, f"all {len(sent)} published segments are on {seg_topic}, byte-identical" + (f" (missing #{missing})" if missing else ""))
    c.check(sent_bad in logged_segments, f"the bad segment is logged on {seg_topic} too")
    seg_ch = channels.get(seg_topic)
    c.check(seg_ch is not None and seg_ch[0] == "json" and seg_ch[1] == "jsonschema", f"{seg_topic} is json with a jsonschema schema ({seg_ch})")
    for model in MODELS:
        t = f"/{PREFIX}/{INSTRUMENT}/fits/{model}"
        ch = channels.get(t)
        c.check(ch is not None and ch[0] == "json" and ch[1] == "jsonschema", f"{t} present, json + jsonschema ({ch})")
    ev_t = f"/{PREFIX}/{INSTRUMENT}/events"
    c.check(ev_t in channels, f"{ev_t} present")
    c.check(not json_bad, "every json message validates against the schema stored in the file" + (f": {json_bad[:5]}" if json_bad else ""))
    c.check("afmfit" in metadata_names, f"metadata record 'afmfit' present ({metadata_names})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--afmfit", required=True, help="path to the afmfit binary")
    ap.add_argument("--port", type=int, default=0, help="loopback TCP port for the daemon (default: a free one)")
    ap.add_argument("--workdir", help="directory for the daemon's log and stderr (default: a temp dir, removed on success)")
    ap.add_argument("--keep", action="store_true", help="keep the temp dir on success")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for all fits (default 60)")
    args = ap.parse_args()
    if not (os.path.isfile(args.afmfit) and os.access(args.afmfit, os.X_OK)):
        print(f"interop.py: {args.afmfit} is not an executable file", file=sys.stderr)
        return 2
    args.afmfit = os.path.abspath(args.afmfit)

    c = Checks()
    t0 = time.monotonic()
    try:
        run(args, c)
    except Exception as e:
        c.failures.append(f"aborted: {type(e).__name__}: {e}")
        print(f"  FAIL aborted: {type(e).__name__}: {e}", flush=True)
    dt = time.monotonic() - t0
    if c.failures:
        print(f"\ninterop: FAILED, {len(c.passed)} passed, {len(c.failures)} failed ({dt:.1f} s):")
        for f in c.failures:
            print(f"  - {f}")
        return 1
    print(f"\ninterop: OK, {len(c.passed)} passed, 0 failed ({dt:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
