#!/usr/bin/env python3
"""A router that connects right after another router closed its session gets no declarations.

Plain zenoh-python (eclipse-zenoh 1.10), no floodswarm code. Three router
sessions on loopback: G in a child process (listens, declares a liveliness
token ``repro/alive/ground`` and a subscriber on ``repro/data``), D and C in
this process, both connecting to G.

One try: D opens, waits until it sees G's token, and closes its session;
``--gap`` s later C opens. A try fails when C does not see G's token within
``--wait`` s, or G's subscriber (C's publisher's matching status stays
false, and a sample C puts does not reach G), although C's transport to G is
up and G sees C's token.

    python docs/zenoh-bugs/late_declaration_repro.py --tries 20 --gap 0 0.05 0.1 0.2 0.5

prints one line per try and, per gap, ``K of N tries failed``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import Any

LEASE_MS = 1000


def config(listen: list[str], connect: list[str]) -> Any:
    import zenoh

    conf = zenoh.Config()
    for path, value in (
        ("mode", "router"),
        ("listen/endpoints", listen),
        ("connect/endpoints", connect),
        ("scouting/multicast/enabled", False),
        ("scouting/delay", 0),
        ("transport/link/tx/lease", LEASE_MS),
        ("transport/link/tx/keep_alive", 4),
        ("transport/shared_memory/enabled", False),
    ):
        conf.insert_json5(path, json.dumps(value))
    return conf


def ground(port: int) -> None:
    """G: a token, a subscriber that prints what it gets, and a watch of the others' tokens."""
    import zenoh

    session = zenoh.open(config([f"tcp/127.0.0.1:{port}"], []))
    out = threading.Lock()

    def say(**line: Any) -> None:
        with out:
            sys.stdout.write(json.dumps(line) + "\n")
            sys.stdout.flush()

    def on_data(sample: zenoh.Sample) -> None:
        say(data=sample.payload.to_string())

    def on_alive(sample: zenoh.Sample) -> None:
        say(alive=str(sample.key_expr).rsplit("/", 1)[-1], up=sample.kind == zenoh.SampleKind.PUT)

    sub = session.declare_subscriber("repro/data", on_data)
    watch = session.liveliness().declare_subscriber("repro/alive/*", on_alive, history=True)
    token = session.liveliness().declare_token("repro/alive/ground")
    say(ready=True)
    signal.sigwait({signal.SIGTERM})
    del sub, watch, token


class Router:
    """C or D: a router session connected to G, with a token and a watch of the tokens."""

    def __init__(self, name: str, port: int) -> None:
        import zenoh

        self.session = zenoh.open(config([], [f"tcp/127.0.0.1:{port}"]))
        self.alive: set[str] = set()
        self.seen = threading.Event()

        def on_alive(sample: zenoh.Sample) -> None:
            peer = str(sample.key_expr).rsplit("/", 1)[-1]
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(peer)
                if peer == "ground":
                    self.seen.set()
            else:
                self.alive.discard(peer)

        self.watch = self.session.liveliness().declare_subscriber(
            "repro/alive/*", on_alive, history=True
        )
        self.token = self.session.liveliness().declare_token(f"repro/alive/{name}")
        self.pub = self.session.declare_publisher("repro/data")
        self.gzid = ""

    def transports(self) -> set[str]:
        return {str(t.zid) for t in self.session.info.transports()}

    def close(self) -> None:
        self.session.close()


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port: int = s.getsockname()[1]
    s.close()
    return port


def one_try(gap: float, wait: float) -> dict[str, Any]:
    port = free_port()
    g = subprocess.Popen(
        [sys.executable, os.path.abspath(__file__), "ground", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True,
    )  # fmt: skip
    lines: list[dict[str, Any]] = []

    def read() -> None:
        assert g.stdout is not None
        for raw in g.stdout:
            lines.append(json.loads(raw))

    threading.Thread(target=read, daemon=True).start()
    try:
        deadline = time.monotonic() + 30
        while not any(x.get("ready") for x in lines):
            if time.monotonic() > deadline:
                return {"error": "G not ready"}
            time.sleep(0.02)
        d = Router("d", port)
        if not d.seen.wait(10):
            return {"error": "D never saw G's token"}
        d.close()
        time.sleep(gap)
        c = Router("c", port)
        try:
            seen = c.seen.wait(wait)
            matching = bool(c.pub.matching_status.matching)  # type: ignore[attr-defined]
            c.pub.put("hello from c")
            time.sleep(1.0)
            return {
                "c_sees_g_token": seen,
                "c_publisher_matching": matching,
                "sample_reached_g": any(x.get("data") == "hello from c" for x in lines),
                "c_transports": len(c.transports()),
                "g_sees_c_token": any(x.get("alive") == "c" and x["up"] for x in lines),
            }
        finally:
            c.close()
    finally:
        g.send_signal(signal.SIGTERM)
        try:
            g.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(g.pid, signal.SIGKILL)
            g.wait(5)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("role", nargs="?", default="run", choices=("run", "ground"))
    p.add_argument("port", nargs="?", type=int)
    p.add_argument("--tries", type=int, default=10, help="tries per gap")
    p.add_argument("--gap", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2, 0.5],
                   help="s from D's close to C's open")  # fmt: skip
    p.add_argument("--wait", type=float, default=5.0, help="how long C waits for G's token, s")
    args = p.parse_args()
    if args.role == "ground":
        ground(args.port)
        return 0
    from importlib.metadata import version

    print(f"eclipse-zenoh {version('eclipse-zenoh')}; {args.tries} tries per gap, "
          f"C waits {args.wait} s for G's token", flush=True)  # fmt: skip
    failed_any = False
    totals = []
    for gap in args.gap:
        failed = 0
        for i in range(args.tries):
            r = one_try(gap, args.wait)
            bad = "error" in r or not (r["c_sees_g_token"] and r["sample_reached_g"])
            failed += bad
            print(f"gap {gap:g} s, try {i + 1}: {'FAILED' if bad else 'ok'} {json.dumps(r)}",
                  flush=True)  # fmt: skip
        totals.append(f"gap {gap:g} s: {failed} of {args.tries} tries failed")
        failed_any |= failed > 0
    print("\n".join(totals))
    return 1 if failed_any else 0


if __name__ == "__main__":
    sys.exit(main())
