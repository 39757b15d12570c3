#!/usr/bin/env python3
"""A Zenoh router frozen (SIGSTOP) past its lease: do its peers' reliable streams come back?

Plain zenoh-python (eclipse-zenoh 1.10), no floodswarm code. Three router
sessions in three processes on loopback, as a floodswarm mission wires them:

    G  listens on P0                       (the ground station)
    A  listens on P1, connects to P0       (agent uav1)
    B  listens on P2, connects to P0, P1   (agent uav2)

Each agent has two ``AdvancedPublisher`` s (``repro/agent/<name>/drop`` and
``.../measurement``: cache, heartbeat miss detection, publisher detection,
congestion control BLOCK) and publishes one sample on each in turn, each
every ``--period`` s. G declares one ``AdvancedSubscriber`` per key
(``repro/agent/*/drop``, ``repro/agent/*/measurement``: history with late
publisher detection, heartbeat recovery) and, beside it, a plain subscriber
on ``repro/agent/**``, so a sample that reaches G's session but is held by
the advanced subscriber is told from one that never reaches G. G answers
each sample on ``repro/ground/ack/<name>`` with its own advanced publisher
(the agents subscribe to that), as the ground station acknowledges events.

One try: start the three, wait until G got samples of all four publishers,
``SIGSTOP`` G for ``--freeze`` s (the lease is 1 s), ``SIGCONT`` it, and
look ``--recover`` s later whether every publisher's samples published after
the thaw reached G's advanced subscriber. A try fails when one publisher's
did not; the output names it and says whether its samples reached G's plain
subscriber and whether the agent's publisher still had a matching subscriber.

    python docs/zenoh-bugs/frozen_router_repro.py --tries 20

prints one line per try and ends with ``K of N tries failed``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

LEASE_MS = 1000
PREFIX = "repro"
AGENTS = ("uav1", "uav2")
KINDS = ("drop", "measurement")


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


_OUT = threading.Lock()


def say(**line: Any) -> None:
    text = json.dumps({"t": time.time(), **line}) + "\n"
    with _OUT:  # one whole line at a time (callbacks run on several threads)
        sys.stdout.write(text)
        sys.stdout.flush()


#: plain publishers and subscribers unless --advanced (zenoh-ext's, as floodswarm uses)
PLAIN = os.environ.get("REPRO_ADVANCED") != "1"


def advanced_publisher(session: Any, key: str) -> Any:
    import zenoh
    import zenoh.ext as zext

    if PLAIN:
        return session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )  # fmt: skip

    return zext.declare_advanced_publisher(
        session,
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        cache=zext.CacheConfig(
            1024,
            replies_config=zext.RepliesConfig(congestion_control=zenoh.CongestionControl.BLOCK),
        ),
        sample_miss_detection=zext.MissDetectionConfig(heartbeat=0.5, sporadic_heartbeat=None),
        publisher_detection=True,
    )


def advanced_subscriber(session: Any, key: str, callback: Any) -> Any:
    import zenoh.ext as zext

    if PLAIN:
        return session.declare_subscriber(key, callback)

    return zext.declare_advanced_subscriber(
        session,
        key,
        callback,
        history=zext.HistoryConfig(detect_late_publishers=True),
        recovery=zext.RecoveryConfig(periodic_queries=None, heartbeat=True),
    )


# ----------------------------------------------------------------------------- the roles


def ground(port: int) -> None:
    import zenoh

    if os.environ.get("RUST_LOG"):  # Zenoh's own log, to the --logs folder
        zenoh.init_log_from_env_or("error")
    session = zenoh.open(config([f"tcp/127.0.0.1:{port}"], []))
    acks: dict[str, Any] = {}
    lock = threading.Lock()

    def on_adv(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        say(role="ground", via="adv", key=key, id=sample.payload.to_string())
        agent = key.split("/")[2]
        with lock:
            pub = acks.get(agent)
            if pub is None:
                pub = acks[agent] = advanced_publisher(session, f"{PREFIX}/ground/ack/{agent}")
        pub.put(sample.payload.to_string())

    def on_plain(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if key.rsplit("/", 1)[-1] in KINDS:
            say(role="ground", via="plain", key=key, id=sample.payload.to_string())

    def on_alive(sample: zenoh.Sample) -> None:
        say(role="ground", alive=str(sample.key_expr).split("/")[-2],
            up=sample.kind == zenoh.SampleKind.PUT)  # fmt: skip

    subs = [advanced_subscriber(session, f"{PREFIX}/agent/*/{kind}", on_adv) for kind in KINDS]
    subs.append(session.declare_subscriber(f"{PREFIX}/agent/**", on_plain))
    subs.append(
        session.liveliness().declare_subscriber(f"{PREFIX}/alive/*/*", on_alive, history=True)
    )
    token = session.liveliness().declare_token(f"{PREFIX}/alive/ground/{session.zid()}")
    say(role="ground", ready=True)
    signal.sigwait({signal.SIGTERM})
    del subs, token


class Agent:
    """One agent's session and declarations (re-made whole by :meth:`reopen`)."""

    def __init__(self, name: str, listen_port: int, connect: list[int]) -> None:
        self.name = name
        self.endpoints = (
            [f"tcp/127.0.0.1:{listen_port}"], [f"tcp/127.0.0.1:{p}" for p in connect]
        )  # fmt: skip
        self.alive: dict[str, str] = {}  # peer -> the zid its token carries
        self.open()

    def open(self) -> None:
        import zenoh

        s = self.session = zenoh.open(config(*self.endpoints))
        self.alive.clear()
        self.decls: list[Any] = [
            advanced_subscriber(s, f"{PREFIX}/ground/ack/{self.name}", lambda x: None),
            advanced_subscriber(s, f"{PREFIX}/agent/*/drop", lambda x: None),
            s.declare_subscriber(f"{PREFIX}/agent/*/state", lambda x: None),
            s.liveliness().declare_subscriber(f"{PREFIX}/alive/*/*", self.on_alive, history=True),
            s.liveliness().declare_token(f"{PREFIX}/alive/{self.name}/{s.zid()}"),
        ]
        self.state = s.declare_publisher(
            f"{PREFIX}/agent/{self.name}/state",
            congestion_control=zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.BEST_EFFORT,
        )
        self.pubs: dict[str, Any] = {}
        self.probes: dict[str, Any] = {}

    def on_alive(self, sample: Any) -> None:
        import zenoh

        peer, zid = str(sample.key_expr).split("/")[-2:]
        if sample.kind == zenoh.SampleKind.PUT:
            self.alive[peer] = zid
        elif self.alive.get(peer) == zid:
            del self.alive[peer]

    def publish(self, kind: str, mid: str) -> None:
        key = f"{PREFIX}/agent/{self.name}/{kind}"
        pub = self.pubs.get(kind)
        if pub is None:  # declared on first use, as floodswarm's BusNode does, with a
            # plain publisher beside it for the matching status (AdvancedPublisher has none)
            pub = self.pubs[kind] = advanced_publisher(self.session, key)
            self.probes[kind] = self.session.declare_publisher(key)
        pub.put(mid)
        matching = self.probes[kind].matching_status.matching
        say(role=self.name, sent=mid, key=key, matching=matching,
            ground_alive="ground" in self.alive)  # fmt: skip

    def ground_deaf(self) -> bool:
        """A transport to the ground is open, but its liveliness token is not seen."""
        transports = {str(t.zid) for t in self.session.info.transports()}
        return (
            bool(self.ground_zid) and self.ground_zid in transports and "ground" not in self.alive
        )

    def reopen(self, pause: float) -> None:
        self.session.close()
        time.sleep(pause)  # out of the window of the late-declaration bug
        self.open()


def agent(
    name: str, listen_port: int, connect: list[int], period: float, workaround: float
) -> None:
    import zenoh

    if os.environ.get("RUST_LOG"):  # Zenoh's own log, to the --logs folder
        zenoh.init_log_from_env_or("error")
    a = Agent(name, listen_port, connect)
    say(role=name, ready=True)
    a.ground_zid = ""
    n = 0
    next_state = next_event = time.monotonic()
    deaf_since: float | None = None
    while True:
        now = time.monotonic()
        if now >= next_state:
            a.state.put(b"state")
            next_state += 0.5
            a.ground_zid = a.alive.get("ground", a.ground_zid)
            if workaround > 0:  # the watchdog: deaf to the ground for `workaround` s
                deaf = a.ground_deaf()
                deaf_since = (deaf_since or now) if deaf else None
                if deaf_since is not None and now - deaf_since >= workaround:
                    say(role=name, reopen=True)
                    a.reopen(0.5)
                    deaf_since = None
        if now >= next_event:
            kind = KINDS[n % 2]
            a.publish(kind, f"{name}-{kind[0]}{n // 2}")
            n += 1
            next_event += period / 2
        time.sleep(0.01)


# ----------------------------------------------------------------------------- one try


def free_ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


class Child:
    def __init__(self, argv: list[str], log: str) -> None:
        self.lines: list[dict[str, Any]] = []
        self.cond = threading.Condition()
        self.log = log
        with open(log, "wb") as err:  # Zenoh's own log (RUST_LOG, default: errors)
            self.proc = subprocess.Popen(
                [sys.executable, os.path.abspath(__file__), *argv],
                stdout=subprocess.PIPE,
                stderr=err,
                start_new_session=True,
            )
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            with self.cond:
                self.lines.append(json.loads(raw))
                self.cond.notify_all()

    def wait(self, pred: Any, timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: pred(self.lines), timeout)

    def snapshot(self) -> list[dict[str, Any]]:
        with self.cond:
            return list(self.lines)

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)


def one_try(args: argparse.Namespace) -> dict[str, Any]:
    p0, p1, p2 = free_ports(3)
    logs = args.logs
    os.makedirs(logs, exist_ok=True)
    g = Child(["ground", str(p0)], os.path.join(logs, "ground.log"))
    kids = [g]
    try:
        if not g.wait(lambda ls: any(x.get("ready") for x in ls), 30):
            return {"error": "ground not ready"}
        opts = ["--period", str(args.period), "--workaround", str(args.workaround)]
        kids.append(
            Child(["agent", "uav1", str(p1), str(p0), *opts], os.path.join(logs, "uav1.log"))
        )
        if args.agents == 2:
            b_connect = [str(p0), str(p1)] if args.ab_link else [str(p0)]
            kids.append(
                Child(["agent", "uav2", str(p2), *b_connect, *opts], os.path.join(logs, "uav2.log"))
            )
        keys = {f"{PREFIX}/agent/{a}/{k}" for a in AGENTS[: args.agents] for k in KINDS}

        def all_heard(lines: list[dict[str, Any]]) -> bool:
            return keys <= {x["key"] for x in lines if x.get("via") == "adv"}

        if not g.wait(all_heard, 30):
            return {"error": "not every publisher reached the ground before the freeze"}
        time.sleep(args.settle)
        os.killpg(g.proc.pid, signal.SIGSTOP)
        t_stop = time.time()
        time.sleep(args.freeze)
        os.killpg(g.proc.pid, signal.SIGCONT)
        t_cont = time.time()
        time.sleep(args.recover + 0.5)
        got = g.snapshot()
        sent = [x for k in kids[1:] for x in k.snapshot() if "sent" in x]
        result: dict[str, Any] = {"freeze_s": round(t_cont - t_stop, 2), "dead": {}, "back_s": {}}
        for key in sorted(keys):
            after = [x for x in sent if x["key"] == key and x["t"] > t_cont]
            ids = {x["sent"]: x for x in after}
            adv = [x for x in got if x.get("via") == "adv" and x["id"] in ids]
            plain = [x for x in got if x.get("via") == "plain" and x["id"] in ids]
            short = key.split("/", 2)[2]
            if adv:
                result["back_s"][short] = round(adv[0]["t"] - t_cont, 2)
                continue
            name = short.split("/")[0]
            last_up = [x["up"] for x in got if x.get("alive") == name]
            result["dead"][short] = {
                "sent_after_thaw": len(after),
                "reached_ground_session": len(plain),
                "publisher_matching": sorted({x["matching"] for x in after}),
                "agent_sees_ground_token": sorted({x["ground_alive"] for x in after}),
                "ground_sees_agent_token": last_up[-1] if last_up else None,
            }
        errors = {}
        for k in kids:
            with open(k.log, errors="replace") as fh:
                lines = [ln.strip() for ln in fh if " ERROR " in ln or " WARN " in ln]
            if lines:
                errors[os.path.basename(k.log)[:-4]] = sorted({_strip(ln) for ln in lines})
        result["zenoh_log"] = errors
        return result
    finally:
        for k in kids:
            k.kill()


def _strip(line: str) -> str:
    """A log line without its time stamp and thread (to count repeats once)."""
    for word in (" ERROR ", " WARN "):
        if word in line:
            return word.strip() + " " + line.split(word, 1)[1].split(": ", 1)[-1][:200]
    return line[:200]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="role")
    p_try = sub.add_parser("run", help="the reproduction (default)")
    for q in (p, p_try):
        q.add_argument("--tries", type=int, default=10)
        q.add_argument("--freeze", type=float, default=2.3, help="SIGSTOP length, s")
        q.add_argument("--recover", type=float, default=5.0, help="time allowed after SIGCONT, s")
        q.add_argument("--settle", type=float, default=1.0, help="from all heard to SIGSTOP, s")
        q.add_argument("--period", type=float, default=2.0, help="each publisher's period, s")
        q.add_argument("--agents", type=int, choices=(1, 2), default=2, help="1: A only")
        q.add_argument("--ab-link", action="store_true", help="B connects to A too (floodswarm's)")
        q.add_argument(
            "--logs",
            default=os.path.join(tempfile.gettempdir(), "frozen-repro-logs"),
            help="folder of Zenoh's logs (last try)",
        )
        q.add_argument(
            "--advanced", action="store_true",
            help="zenoh-ext AdvancedPublisher/AdvancedSubscriber (floodswarm's) for the events",
        )  # fmt: skip
        q.add_argument(
            "--workaround", type=float, default=0.0, metavar="S",
            help="agents re-open their session when deaf to the ground for S s (0: never)",
        )  # fmt: skip
    p_g = sub.add_parser("ground")
    p_g.add_argument("port", type=int)
    p_a = sub.add_parser("agent")
    p_a.add_argument("name")
    p_a.add_argument("listen", type=int)
    p_a.add_argument("connect", type=int, nargs="+")
    p_a.add_argument("--period", type=float, default=2.0)
    p_a.add_argument("--workaround", type=float, default=0.0)
    args = p.parse_args()
    if args.role == "ground":
        ground(args.port)
        return 0
    if args.role == "agent":
        agent(args.name, args.listen, args.connect, args.period, args.workaround)
        return 0
    from importlib.metadata import version

    print(f"eclipse-zenoh {version('eclipse-zenoh')}; {args.tries} tries, freeze {args.freeze} s, "
          f"recover {args.recover} s, lease {LEASE_MS} ms, agents {args.agents}, "
          f"{'advanced' if args.advanced else 'plain'} pub/sub, A-B link {args.ab_link}, "
          f"workaround {args.workaround or 'off'}", flush=True)  # fmt: skip
    if args.advanced:
        os.environ["REPRO_ADVANCED"] = "1"  # for the children
    failed = 0
    for i in range(args.tries):
        r = one_try(args)
        bad = bool(r.get("dead")) or "error" in r
        failed += bad
        print(f"try {i + 1}: {'FAILED' if bad else 'ok'} {json.dumps(r)}", flush=True)
    print(f"{failed} of {args.tries} tries failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
