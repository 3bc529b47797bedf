#!/usr/bin/env python3
"""Clients that never read, against a view's WebSocket (BENCHMARKS §15).

    python3 scripts/flood_view.py HOST PORT N [idle|big|drip|answered]

Opens N WebSocket connections to http://HOST:PORT/ws (raw sockets with a
4 KiB receive buffer, so that the server's frames pile up unread), then
holds them for $HOLD seconds (default 30). `big` also sends, on each, one
text frame announcing 60 MiB, 64 KiB at a time. Watch the server's RSS
(`grep VmRSS /proc/PID/status`) and `curl http://HOST:PORT/api/stats`
meanwhile: with the admission limits, all but `--max-viewers` are refused
(`viewers_refused`), the seated ones are dropped as stalled after
`--stall-timeout-s`, and an oversized message closes its connection.

`drip` opens N plain HTTP connections instead, each sending a request
one header byte every $DRIP seconds (default 5) and never finishing it,
and prints every 10 s how many the server has closed (with RECONNECT=1,
each one closed is opened again at once, and counted); time a request
meanwhile (`curl -w '%{time_total}' http://HOST:PORT/api/stats`): with
all of the server's TCP places taken by drippers it waits in the
backlog until the server closes them (60 s after they got nothing).

`answered` is `drip` with each request finished at once: the server
answers it, and the client then keeps the connection idle (a keep-alive
connection nobody uses), opened again as soon as it is closed with
RECONNECT=1. Standard library only.
"""

import base64
import os
import socket
import sys
import time


def main():
    host, port, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    mode = sys.argv[4] if len(sys.argv) > 4 else "idle"
    if mode in ("drip", "answered"):
        return drip(host, port, n, finish=mode == "answered")
    socks = []
    for _ in range(n):
        s = socket.create_connection((host, port))
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        key = base64.b64encode(os.urandom(16)).decode()
        s.sendall(
            (
                f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                "Sec-WebSocket-Version: 13\r\n\r\n"
            ).encode()
        )
        socks.append(s)
    print("opened", n, flush=True)
    if mode == "big":
        length = 60 << 20
        header = bytes([0x81, 0x80 | 127]) + length.to_bytes(8, "big") + b"\0\0\0\0"
        for s in socks:
            try:
                s.sendall(header)
            except OSError:
                pass
        chunk = b"a" * 65536
        for k in range(length // len(chunk)):
            for s in socks:
                try:
                    s.sendall(chunk)
                except OSError:
                    pass
            if k % 100 == 0:
                print("sent MiB per connection", k * len(chunk) >> 20, flush=True)
    time.sleep(float(os.environ.get("HOLD", "30")))


def drip(host, port, n, finish=False):
    every = float(os.environ.get("DRIP", "5"))
    hold = float(os.environ.get("HOLD", "30"))
    reconnect = os.environ.get("RECONNECT") == "1"

    def dripper():
        # Past the server's places the kernel still completes the
        # handshake (the backlog) and buffers the request.
        s = socket.create_connection((host, port))
        end = "\r\n" if finish else ""
        s.sendall(f"GET /api/stats HTTP/1.1\r\nHost: {host}:{port}\r\n{end}".encode())
        s.setblocking(False)
        return s

    socks = [dripper() for _ in range(n)]
    print("opened", n, flush=True)
    t0 = time.monotonic()
    closed = set()
    reopened = 0
    last_drip = last_say = t0

    def lost(k):
        nonlocal reopened
        if reconnect:
            socks[k].close()
            socks[k] = dripper()
            reopened += 1
        else:
            closed.add(k)

    while time.monotonic() - t0 < hold:
        now = time.monotonic()
        if not finish and now - last_drip >= every:
            last_drip = now
            for k, s in enumerate(socks):
                if k not in closed:
                    try:
                        s.send(b"X")
                    except OSError:
                        lost(k)
        for k, s in enumerate(socks):
            if k in closed:
                continue
            try:
                if s.recv(4096) == b"":
                    lost(k)
            except BlockingIOError:
                pass
            except OSError:
                lost(k)
        if now - last_say >= 10:
            last_say = now
            print(f"{now - t0:.0f} s: {len(closed)} of {n} closed by the server, {reopened} opened again", flush=True)
        time.sleep(0.2)


if __name__ == "__main__":
    main()
