"""Benchmark of the swarm bus (:mod:`swarm.bus`) over real processes, against raw Zenoh.

Every node is a :class:`~swarm.bus.node.BusNode` (an in-process Zenoh router)
in its own OS process on loopback; this script starts them (it runs itself
with ``--child ROLE SPEC``), talks to them in JSON lines, and kills their
process groups at the end. Four targets, each with an anchor measured in the
same run:

``latency``
    Agent publish -> ground handler, codec included, one message every
    ``--period-ms``, in rounds that alternate three channels:
    ``publish`` (best-effort ``AgentState``), ``publish_reliable``
    (``DropEvent`` through the AdvancedPublisher/Subscriber) and the anchor,
    the raw Zenoh binding alone (a plain put of the same ``AgentState`` bytes
    to a subscriber callback, with the QoS of ``publish``). Clock: both
    processes are on one host and share ``CLOCK_REALTIME``; the publisher
    takes ``time.time_ns()`` before it builds the message and writes it into
    the message's ``time`` field (float64 unix seconds: +-0.5 us); the
    receiver takes ``time.time_ns()`` on entering the handler (or callback).
    One-way latency, not a round trip.
``failover``
    Ground G, agents A and B. A connects to G through a
    :class:`swarm.bus.linkemu.LinkEmulator` and to B; B connects to G. G publishes a
    small ``FloodEstimate`` every ``--estimate-ms`` (reliable), A publishes
    a ``DropEvent`` every 20 ms (reliable, application ids ``a-<n>``). The
    emulator cuts A-G like a drop rule (it swallows bytes) for ``--hold-s``,
    then restores it, ``--cuts`` times. Measured: from the cut to the first
    estimate *published after the cut* received at A (through B), and the
    events A published during each cut that reached G, by id, exactly once.
    Anchor: the lease (``BusConfig.lease_ms``) and when G sees A "relayed".
``database``
    A 5 MiB PCE database (or ``--db-file``'s bytes) in 1 MiB chunks (``serve_database`` /
    ``fetch_database``) reaches a late joiner, a fresh process: on loopback,
    and over the emulator at 10 Mbit/s and 20 ms each way. Reported both from
    the late node's start (``BusNode`` opened, announcement from history,
    fetch) and from its first chunk query to verified bytes (SHA-256).
    Anchors: raw Zenoh queries of the same chunk bytes (loopback), and a
    plain TCP transfer of the same bytes through the same emulator, with the
    link's floor ``size / rate + delay``.
``soak``
    A ground ``BusNode`` subscribed to ``agents_selector(m, "state")``
    (decoding every message) with 20 agents at 10 Hz: 2 processes of 10
    agent ``BusNode`` each, every agent with its own Zenoh router and its own
    link to the ground (a star), phases spread over the period. Measured
    over ``--soak-s`` after a 2 s warm-up: the ground's CPU (``/proc/<pid>/stat``,
    user + system, % of one core) and the lag (handler time - publish time)
    per second, to see a backlog grow. Anchor: the ground's CPU with the 20
    links open and nothing published.

The machine may be shared: the load average (``os.getloadavg``) is
recorded before and after each part. ``--quick`` runs fewer messages,
cuts and repetitions and a 10 s soak (about a minute in all).

Usage::

    python benchmarks/bench_bus.py [--quick] [--soak-s 60] [--json]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import platform
import queue
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, cast

import numpy as np
import zenoh

from swarm.bus.config import BusConfig
from swarm.bus.keys import (
    agents_selector,
    database_key,
    drop_key,
    estimate_key,
    state_key,
)
from swarm.bus.linkemu import LinkEmulator
from swarm.bus.node import (
    DEFAULT_CHUNK_BYTES,
    BusNode,
    LinkState,
    SequenceCounter,
    database_chunks,
    fetch_database,
    serve_database,
)
from swarm.messages import AgentState, DatabaseAnnounce, DropEvent, FloodEstimate, Message, encode

ROOT = Path(__file__).resolve().parents[1]
M = "bench"
WAIT = 30.0  # s, upper bound of any wait (they return as soon as the event happens)
#: Raw Zenoh keys of the anchors, outside the swarm's key space (no BusNode decodes them).
RAW_STATE_KEY = "bench/raw/state"
RAW_DB_KEY = "bench/rawdb"
#: A time value whose float64 bytes are found in the encoded template (raw anchor).
_SENTINEL = 1234567890.0625
_DB_SHA = hashlib.sha256(b"bench").hexdigest()

TARGETS = {
    "latency_p50_ms": 1.0,
    "latency_p99_ms": 3.0,
    "failover_s": 1.5,
    "db_loopback_s": 0.5,
    "db_emulated_s": 6.0,
    # a real database file (--db-file): #19's reduced catchment database to an agent
    "db_file_emulated_s": 30.0,
    "soak_cpu_pct": 50.0,
    "soak_lag_growth_ms": 1.0,
}


# ----------------------------------------------------------------------------- messages


def agent_state(agent: str, seq: int, t: float) -> AgentState:
    """A typical ``AgentState`` of ``agent`` published at unix time ``t``."""
    return AgentState(
        src=agent,
        seq=seq,
        time=t,
        mission=M,
        agent=agent,
        x_m=1204.5,
        y_m=-310.25,
        alt_m=60.0,
        vx_mps=8.0,
        vy_mps=-1.5,
        battery=0.82,
        mode="transit",
        link="direct",
        estimate_version=3,
        queue_depth=0,
        plan_step=4,
        lat_deg=34.2312,
        lon_deg=-77.9441,
    )


def drop_event(agent: str, seq: int, t: float, drop_id: str) -> DropEvent:
    """A ``DropEvent`` of ``agent`` published at ``t`` with application id ``drop_id``."""
    return DropEvent(
        src=agent,
        seq=seq,
        time=t,
        mission=M,
        drop_id=drop_id,
        drifter_id="d-" + drop_id,
        agent=agent,
        step=2,
        x_m=10.0,
        y_m=20.0,
        cell=(3, 4),
        dropped_at=t,
    )


def flood_estimate(version: int, seq: int, t: float, shape: tuple[int, int, int]) -> FloodEstimate:
    """A small ``FloodEstimate`` (``shape`` = (T, ny, nx)) of ``version``, published at ``t``."""
    rng = np.random.default_rng(version)
    k = 4
    a = rng.normal(size=(k, k))
    return FloodEstimate(
        src="ground",
        seq=seq,
        time=t,
        mission=M,
        version=version,
        database_sha256=_DB_SHA,
        param_names=("rain_rate", "cloud_x", "cloud_y", "manning_n"),
        xi=rng.normal(size=k),
        cov=a @ a.T,
        lower=np.full(k, -3.0),
        upper=np.full(k, 3.0),
        first_step=1,
        depth=rng.random(shape, dtype=np.float32),
        velocity=rng.normal(size=(*shape, 2)).astype(np.float32),
        flooded=rng.random(shape) > 0.5,
        n_measurements=version,
    )


def raw_template() -> tuple[bytearray, int]:
    """The encoded ``AgentState`` of the latency test, and the offset of its ``time`` bytes."""
    payload = encode(agent_state("uav-1", 1, _SENTINEL))
    mark = b"\xcb" + struct.pack(">d", _SENTINEL)  # MessagePack float64
    offset = payload.find(mark)
    if offset < 0 or payload.find(mark, offset + 1) >= 0:
        raise RuntimeError("cannot find the time field in the encoded AgentState")
    return bytearray(payload), offset + 1


# ----------------------------------------------------------------------------- helpers


def free_port() -> int:
    """A free TCP port on loopback."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def endpoint(port: int) -> str:
    """The Zenoh endpoint of a loopback port."""
    return f"tcp/127.0.0.1:{port}"


def load() -> list[float]:
    """The 1, 5 and 15 min load averages."""
    return [round(x, 2) for x in os.getloadavg()]


def proc_cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far, s (``/proc/<pid>/stat``)."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    # fields[0] is field 3 (state); utime and stime are fields 14 and 15
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def summary(values: list[float] | np.ndarray) -> dict[str, float]:
    """n, median, p90, p99 and max of ``values``."""
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return {"n": 0, "p50": float("nan"), "p90": float("nan"), "p99": float("nan"), "max": 0.0}
    p50, p90, p99 = np.percentile(arr, [50, 90, 99])
    return {"n": int(arr.size), "p50": p50, "p90": p90, "p99": p99, "max": float(arr.max())}


def log(text: str) -> None:
    """Progress, on stderr."""
    print(f"[bench_bus {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


class Child:
    """A node in its own OS process group; it reports in JSON lines on stdout."""

    def __init__(self, role: str, spec: dict[str, Any]) -> None:
        self.role = role
        self.t_spawn = time.time()
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--child", role, json.dumps(spec)],
            cwd=ROOT,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._err: list[str] = []
        threading.Thread(target=self._read_out, daemon=True).start()
        threading.Thread(target=self._read_err, daemon=True).start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _read_out(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.put(line)
        self._lines.put(None)

    def _read_err(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self._err.append(line)

    def line(self, timeout: float = WAIT) -> dict[str, Any]:
        """The child's next report."""
        try:
            line = self._lines.get(timeout=timeout)
        except queue.Empty:
            raise RuntimeError(
                f"child {self.role} said nothing in {timeout} s:\n{self.stderr}"
            ) from None
        if line is None:
            self.proc.wait(5)
            raise RuntimeError(f"child {self.role} exited ({self.proc.returncode}):\n{self.stderr}")
        out: dict[str, Any] = json.loads(line)
        return out

    def ask(self, command: str, timeout: float = WAIT) -> dict[str, Any]:
        """Send one command line and return the answer."""
        self.send(command)
        return self.line(timeout)

    def send(self, text: str) -> None:
        """One line to the child's stdin."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    @property
    def stderr(self) -> str:
        return "".join(self._err[-40:])

    def stop(self) -> None:
        """Close stdin (the child exits cleanly), then kill its group if it did not."""
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            try:
                self.proc.stdin.close()
            except BrokenPipeError:
                pass
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            pass
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)


@contextmanager
def children() -> Iterator[Callable[[str, dict[str, Any]], Child]]:
    """Start children with the yielded function; every one is stopped at the end."""
    started: list[Child] = []

    def start(role: str, spec: dict[str, Any]) -> Child:
        child = Child(role, spec)
        started.append(child)
        return child

    try:
        yield start
    finally:
        for child in reversed(started):
            child.stop()


# ----------------------------------------------------------------------------- latency


def bench_latency(args: argparse.Namespace) -> dict[str, Any]:
    """Publish -> handler latency of the three channels, in alternating rounds."""
    _, offset = raw_template()
    port = free_port()
    spec = {"port": port, "offset": offset}
    out: dict[str, Any] = {"load_before": load()}
    with children() as start:
        ground = start("lat-ground", spec)
        ground.line()
        agent = start(
            "lat-agent",
            {
                **spec,
                "n": args.lat_n,
                "rounds": args.lat_rounds,
                "warmup": 50,
                "period_s": args.period_ms / 1000.0,
            },
        )
        blocks = agent.line(timeout=WAIT + 3 * args.lat_n * args.period_ms / 1000.0)["blocks"]
        time.sleep(0.5)  # the last messages are handled
        got = ground.ask("report")
    out["load_after"] = load()
    channels: dict[str, Any] = {}
    t_start = min(b[1] for b in blocks)
    for mode in ("raw", "state", "event"):
        rows: list[tuple[float, float]] = []
        sent = 0
        for b_mode, t_first, t_last, n in blocks:
            if b_mode != mode:
                continue
            sent += n
            rows += [(t0, us) for t0, us in got[mode] if t_first <= t0 <= t_last]
        lat_ms = np.asarray([us for _, us in rows]) / 1000.0
        s = summary(lat_ms)
        # the tail: messages over the p99 target, and in how many 100 ms spells they came
        # (a few spells: the machine stalled; many: the channel itself)
        slow = sorted(t0 for (t0, _), ms in zip(rows, lat_ms, strict=True) if ms > 3.0)
        spells = sum(1 for a, b in zip([-1.0, *slow], slow, strict=False) if b - a > 0.1)
        channels[mode] = {
            **s,
            "sent": sent,
            "lost": sent - s["n"],
            "over_3ms": len(slow),
            "over_3ms_spells": spells,
            "over_3ms_at": [t - t_start for t in slow],  # s after the part's first message
        }
    out["channels"] = channels
    out["clock"] = "one-way, time.time_ns() in the message's time field (one host)"
    return out


def _child_lat_ground(spec: dict[str, Any]) -> None:
    offset = spec["offset"]
    got: dict[str, list[tuple[float, float]]] = {"raw": [], "state": [], "event": []}
    unpack = struct.Struct(">d").unpack_from

    def on_raw(sample: zenoh.Sample) -> None:
        t1 = time.time_ns()
        t0 = unpack(sample.payload.to_bytes(), offset)[0]
        got["raw"].append((t0, (t1 - t0 * 1e9) / 1e3))

    def handler(mode: str) -> Callable[[str, Message], None]:
        rows = got[mode]

        def on_msg(key: str, msg: Message) -> None:
            t1 = time.time_ns()
            rows.append((msg.time, (t1 - msg.time * 1e9) / 1e3))

        return on_msg

    config = BusConfig(listen=[endpoint(spec["port"])])
    with BusNode(config, mission=M, node_id="ground", role="ground", announce=False) as node:
        raw = node.session.declare_subscriber(RAW_STATE_KEY, on_raw)
        node.subscribe(agents_selector(M, "state"), handler("state"), reliable=False)
        node.subscribe(agents_selector(M, "drop"), handler("event"), reliable=True)
        node.announce()
        _say(ready=True)
        for line in sys.stdin:
            if line.strip() == "report":
                _say(**got)
        raw.undeclare()


def _child_lat_agent(spec: dict[str, Any]) -> None:
    period = spec["period_s"]
    n_round = max(1, spec["n"] // spec["rounds"])
    buf, offset = raw_template()
    pack = struct.Struct(">d").pack_into
    config = BusConfig(connect=[endpoint(spec["port"])])
    with BusNode(config, mission=M, node_id="uav-1", role="agent") as node:
        _wait_ground(node)
        skey, dkey = state_key(M, "uav-1"), drop_key(M, "uav-1")
        raw_pub = node.session.declare_publisher(
            RAW_STATE_KEY,
            congestion_control=zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.BEST_EFFORT,
            express=True,
        )
        deadline = time.monotonic() + WAIT
        while not raw_pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        if not node.wait_matching(skey, timeout=WAIT):
            raise SystemExit("no subscriber for the state key")
        seq = SequenceCounter()
        # declare the reliable publisher (its first publication waits for a subscriber)
        node.publish_reliable(dkey, drop_event("uav-1", seq(), time.time(), "uav-1-0"))

        def send_raw(i: int) -> float:
            t0 = time.time_ns() / 1e9
            pack(buf, offset, t0)
            raw_pub.put(bytes(buf))
            return t0

        def send_state(i: int) -> float:
            t0 = time.time_ns() / 1e9
            node.publish(skey, agent_state("uav-1", seq(), t0))
            return t0

        def send_event(i: int) -> float:
            t0 = time.time_ns() / 1e9
            node.publish_reliable(dkey, drop_event("uav-1", seq(), t0, f"uav-1-{i}"))
            return t0

        senders = {"raw": send_raw, "state": send_state, "event": send_event}
        blocks: list[tuple[str, float, float, int]] = []
        counter = 0
        for _ in range(spec["rounds"]):
            for mode, send in senders.items():
                times: list[float] = []
                t_next = time.perf_counter()
                for i in range(spec["warmup"] + n_round):
                    t_next += period
                    delay = t_next - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    elif delay < -period:  # stalled (first publication on a key): no burst
                        t_next = time.perf_counter()
                    counter += 1
                    t0 = send(counter)
                    if i >= spec["warmup"]:
                        times.append(t0)
                blocks.append((mode, times[0], times[-1], len(times)))
        _say(blocks=blocks)
        _hold()
        raw_pub.undeclare()


# ----------------------------------------------------------------------------- failover


def bench_failover(args: argparse.Namespace) -> dict[str, Any]:
    """Cut the A-G link several times; estimates at A via B, events of A at G."""
    p_ground, p_relay = free_port(), free_port()
    out: dict[str, Any] = {"load_before": load(), "lease_ms": BusConfig().lease_ms}
    cuts: list[dict[str, Any]] = []
    with ExitStack() as stack:
        start = stack.enter_context(children())
        ground = start(
            "fo-ground",
            {"port": p_ground, "period_s": args.estimate_ms / 1000.0, "shape": [4, 20, 20]},
        )
        ground.line()
        proxy = stack.enter_context(LinkEmulator(("127.0.0.1", p_ground)))
        relay = start("fo-relay", {"listen": p_relay, "connect": p_ground})
        relay.line()
        agent = start(
            "fo-agent", {"connect": [endpoint(proxy.port), endpoint(p_relay)], "period_s": 0.02}
        )
        agent.line()
        for peer in ("uav-a", "uav-b"):
            if not ground.ask(f"state {peer} direct {WAIT}", WAIT + 5)["ok"]:
                raise RuntimeError(f"the ground never saw {peer} direct")
        agent.send("start")
        deadline = time.monotonic() + WAIT
        while ground.ask("count")["n"] < 25:
            if time.monotonic() > deadline:
                raise RuntimeError("no events reach the ground")
            time.sleep(0.1)
        time.sleep(args.settle_s)
        for k in range(args.cuts):
            t_cut = time.time()
            proxy.cut()
            relayed = ground.ask(f"state uav-a relayed {WAIT}", WAIT + 5)
            time.sleep(max(0.0, t_cut + args.hold_s - time.time()))
            t_restore = time.time()
            proxy.restore()
            direct = ground.ask(f"state uav-a direct {WAIT}", WAIT + 5)
            cuts.append(
                {
                    "t_cut": t_cut,
                    "t_restore": t_restore,
                    "relayed_at_ground_s": relayed["t"] - t_cut if relayed["ok"] else None,
                    "direct_again_s": direct["t"] - t_restore if direct["ok"] else None,
                }
            )
            log(f"failover: cut {k + 1}/{args.cuts} done")
            time.sleep(args.settle_s)
        rep_a = agent.ask("stop")
        n_events = len(rep_a["events"])
        deadline = time.monotonic() + 15.0
        while ground.ask("count")["n"] < n_events and time.monotonic() < deadline:
            time.sleep(0.2)
        rep_g = ground.ask("report")
        out["emulator"] = proxy.stats()
    out["load_after"] = load()
    estimates = sorted(rep_a["estimates"], key=lambda e: e[2])  # (version, t_pub, t_recv)
    seen: dict[str, int] = rep_g["events"]
    events = rep_a["events"]  # (id, t_pub)
    first_id = min(int(i.split("-")[1]) for i in seen) if seen else 0
    for cut in cuts:
        t_cut, t_restore = cut["t_cut"], cut["t_restore"]
        after = [e for e in estimates if e[1] >= t_cut]
        resume = after[0][2] - t_cut if after else None
        cut["estimate_resumed_s"] = resume
        cut["resumed_before_restore"] = bool(after) and after[0][2] < t_restore
        recv = [e[2] for e in estimates if t_cut - 1.0 <= e[2] <= t_restore]
        cut["largest_estimate_gap_s"] = max(np.diff(recv), default=None) if len(recv) > 1 else None
        during = [i for i, t in events if t_cut <= t <= t_restore]
        counts = [seen.get(i, 0) for i in during]
        cut["events_sent"] = len(during)
        cut["events_once"] = counts.count(1)
        cut["events_lost"] = counts.count(0)
        cut["events_duplicated"] = sum(1 for c in counts if c > 1)
    counted = [seen.get(i, 0) for i, _ in events if int(i.split("-")[1]) >= first_id]
    resumes = [c["estimate_resumed_s"] for c in cuts if c["estimate_resumed_s"] is not None]
    out.update(
        cuts=cuts,
        hold_s=args.hold_s,
        estimate_period_ms=args.estimate_ms,
        estimates_published=rep_g["published"],
        estimates_received=len(estimates),
        resume_s=summary(resumes),
        all_resumed_via_relay=all(c["resumed_before_restore"] for c in cuts),
        relayed_at_ground_s=summary([c["relayed_at_ground_s"] for c in cuts]),
        events_during_cuts=sum(c["events_sent"] for c in cuts),
        events_during_cuts_once=sum(c["events_once"] for c in cuts),
        events_during_cuts_lost=sum(c["events_lost"] for c in cuts),
        events_during_cuts_duplicated=sum(c["events_duplicated"] for c in cuts),
        events_total=len(counted),
        events_total_lost=counted.count(0),
        events_total_duplicated=sum(1 for c in counted if c > 1),
        ground_counters=rep_g["counters"],
    )
    return out


def _child_fo_ground(spec: dict[str, Any]) -> None:
    events: dict[str, int] = {}
    lock = threading.Lock()

    def on_drop(key: str, msg: Message) -> None:
        assert isinstance(msg, DropEvent)
        with lock:
            events[msg.drop_id] = events.get(msg.drop_id, 0) + 1

    config = BusConfig(listen=[endpoint(spec["port"])])
    with BusNode(config, mission=M, node_id="ground", role="ground", announce=False) as node:
        node.subscribe(agents_selector(M, "drop"), on_drop)
        node.announce()
        stop = threading.Event()
        version = [0]
        t_, ny, nx = spec["shape"]
        shape = (t_, ny, nx)

        def publish() -> None:
            seq = SequenceCounter()
            while not stop.wait(spec["period_s"]):
                version[0] += 1
                est = flood_estimate(version[0], seq(), time.time(), shape)
                node.publish_reliable(estimate_key(M), est)

        publisher = threading.Thread(target=publish, daemon=True)
        publisher.start()
        _say(ready=True)
        for line in sys.stdin:
            cmd = line.split()
            if not cmd:
                continue
            if cmd[0] == "state":
                state = cast(LinkState, cmd[2])
                ok = node.links.wait_for(cmd[1], state, timeout=float(cmd[3]))
                _say(ok=ok, t=time.time())
            elif cmd[0] == "count":
                with lock:
                    _say(n=len(events))
            elif cmd[0] == "report":
                with lock:
                    _say(events=events, published=version[0], counters=node.counters.snapshot())
        stop.set()
        publisher.join(5)


def _child_fo_relay(spec: dict[str, Any]) -> None:
    config = BusConfig(listen=[endpoint(spec["listen"])], connect=[endpoint(spec["connect"])])
    with BusNode(config, mission=M, node_id="uav-b", role="agent") as node:
        _wait_ground(node)
        _say(ready=True)
        _hold()


def _child_fo_agent(spec: dict[str, Any]) -> None:
    estimates: list[tuple[int, float, float]] = []
    got_one = threading.Event()

    def on_estimate(key: str, msg: Message) -> None:
        assert isinstance(msg, FloodEstimate)
        estimates.append((msg.version, msg.time, time.time()))
        got_one.set()

    config = BusConfig(connect=spec["connect"])
    with BusNode(config, mission=M, node_id="uav-a", role="agent", announce=False) as node:
        node.subscribe(estimate_key(M), on_estimate)
        node.announce()
        _wait_ground(node)
        if not got_one.wait(WAIT):
            raise SystemExit("no estimate came")
        _say(ready=True)
        if sys.stdin.readline().strip() != "start":
            return
        stop = threading.Event()
        sent: list[tuple[str, float]] = []

        def publish() -> None:
            seq = SequenceCounter()
            key = drop_key(M, "uav-a")
            t_next = time.monotonic()
            i = 0
            while not stop.is_set():
                t = time.time()
                drop_id = f"a-{i}"
                node.publish_reliable(key, drop_event("uav-a", seq(), t, drop_id))
                sent.append((drop_id, t))
                i += 1
                t_next += spec["period_s"]
                stop.wait(max(0.0, t_next - time.monotonic()))

        publisher = threading.Thread(target=publish)
        publisher.start()
        sys.stdin.readline()  # "stop"
        stop.set()
        publisher.join()
        _say(events=sent, estimates=estimates)
        _hold()


# ----------------------------------------------------------------------------- database


def bench_database(args: argparse.Namespace) -> dict[str, Any]:
    """A late joiner fetches the database: loopback, then over an emulated radio."""
    size = Path(args.db_file).stat().st_size if args.db_file else args.db_mib << 20
    rate, delay = args.rate_mbit * 1e6, args.delay_ms / 1000.0
    port = free_port()
    out: dict[str, Any] = {
        "load_before": load(),
        "size_bytes": size,
        "chunk_bytes": DEFAULT_CHUNK_BYTES,
        "rate_mbit": args.rate_mbit,
        "delay_ms": args.delay_ms,
        "link_floor_s": size * 8 / rate + delay,
        "file": args.db_file,
    }
    runs: dict[str, list[dict[str, Any]]] = {}
    n_joiner = 0
    with ExitStack() as stack:
        start = stack.enter_context(children())
        server = start("db-server", {"port": port, "size": size, "seed": 7, "file": args.db_file})
        ready = server.line()
        expected = {"sha256": ready["sha256"], "size": size, "n_chunks": ready["n_chunks"]}
        emu = stack.enter_context(LinkEmulator(("127.0.0.1", port), rate_bps=rate, delay_s=delay))
        plan = [
            ("loopback", "bus", endpoint(port), args.db_reps),
            ("loopback", "raw", endpoint(port), args.db_reps),
            ("emulated", "bus", endpoint(emu.port), args.db_emu_reps),
        ]
        for link, mode, ep, reps in plan:
            for _ in range(reps):
                n_joiner += 1
                # a router that connects within ~0.1 s of another one leaving gets no
                # declarations from the server (Zenoh 1.10.2; docs/benchmarks.md)
                time.sleep(0.3)
                joiner = start(
                    "db-joiner",
                    {"connect": ep, "mode": mode, "node": f"late-{n_joiner}", **expected},
                )
                rep = joiner.line(timeout=60.0)
                joiner.stop()
                if not rep["ok"]:
                    raise RuntimeError(f"the late joiner got the wrong bytes: {rep}")
                rep["from_spawn_s"] = rep["t_done"] - joiner.t_spawn
                runs.setdefault(f"{link}_{mode}", []).append(rep)
                log(f"database: {link} {mode}: {rep['from_start_s']:.3f} s from start")
        out["emulator"] = emu.stats()
    out["tcp_anchor"] = tcp_through_emulator(size, rate, delay)
    out["load_after"] = load()
    for name, reps in runs.items():
        out[name] = {
            "from_start_s": summary([r["from_start_s"] for r in reps]),
            "from_query_s": summary([r["from_query_s"] for r in reps]),
            "from_spawn_s": summary([r["from_spawn_s"] for r in reps]),
            "runs": reps,
        }
    return out


def tcp_through_emulator(size: int, rate: float, delay: float) -> dict[str, Any]:
    """The link's anchor: ``size`` bytes over plain TCP through a fresh emulator, and pings."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen()

    def sink() -> None:
        conn, _ = srv.accept()
        with conn:
            n = 0
            while n < size and (data := conn.recv(65536)):
                n += len(data)
            conn.sendall(b"k")
            while data := conn.recv(256):  # echo for the pings
                conn.sendall(data)

    threading.Thread(target=sink, daemon=True).start()
    with LinkEmulator(srv.getsockname(), rate_bps=rate, delay_s=delay) as emu:
        t0 = time.perf_counter()
        with socket.create_connection(("127.0.0.1", emu.port)) as s:
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            s.sendall(np.random.default_rng(1).bytes(size))
            if s.recv(1) != b"k":
                raise RuntimeError("the TCP anchor's sink did not confirm")
            bulk = time.perf_counter() - t0
            rtts = []
            for _ in range(10):
                t1 = time.perf_counter()
                s.sendall(b"p" * 64)
                got = b""
                while len(got) < 64:
                    got += s.recv(64)
                rtts.append(time.perf_counter() - t1)
    srv.close()
    return {
        "bulk_s": bulk,
        "goodput_mbit": size * 8 / bulk / 1e6,
        "rtt_ms": summary(np.asarray(rtts) * 1000.0),
    }


def _child_db_server(spec: dict[str, Any]) -> None:
    if spec.get("file"):
        data = Path(spec["file"]).read_bytes()
    else:
        data = np.random.default_rng(spec["seed"]).bytes(spec["size"])
    config = BusConfig(listen=[endpoint(spec["port"])])
    with BusNode(config, mission=M, node_id="ground", role="ground", announce=False) as node:
        announce, chunks = database_chunks(
            data, src="ground", mission=M, version=1, seq=SequenceCounter()
        )
        serve_database(node, chunks)
        node.publish_reliable(database_key(M), announce)
        # the anchor: the same chunk bytes from a raw queryable, replied from a thread
        pieces = [c.data for c in chunks]
        queries: queue.SimpleQueue[zenoh.Query | None] = queue.SimpleQueue()
        raw = node.session.declare_queryable(f"{RAW_DB_KEY}/*", queries.put, complete=True)

        def answer() -> None:
            while (q := queries.get()) is not None:
                last = str(q.key_expr).rsplit("/", 1)[1]
                piece = b"" if last == "ping" else pieces[int(last)]
                q.reply(
                    f"{RAW_DB_KEY}/{last}", piece, congestion_control=zenoh.CongestionControl.BLOCK
                )
                q.drop()

        threading.Thread(target=answer, daemon=True).start()
        node.announce()
        _say(sha256=announce.sha256, n_chunks=announce.n_chunks)
        _hold()
        queries.put(None)
        raw.undeclare()


def _child_db_joiner(spec: dict[str, Any]) -> None:
    t_start = time.time()
    config = BusConfig(connect=[spec["connect"]])
    with BusNode(config, mission=M, node_id=spec["node"], role="agent") as node:
        t_open = time.time()
        if spec["mode"] == "bus":
            announces: queue.Queue[Message] = queue.Queue()
            node.subscribe(database_key(M), lambda key, msg: announces.put(msg))
            announce = announces.get(timeout=WAIT)
            assert isinstance(announce, DatabaseAnnounce)
            t_query = time.time()
            data = fetch_database(node, announce, timeout=10.0)
        else:

            def get(last: str) -> bytes | None:
                replies = node.session.get(
                    f"{RAW_DB_KEY}/{last}",
                    timeout=10.0,
                    target=zenoh.QueryTarget.ALL,
                    consolidation=zenoh.ConsolidationMode.NONE,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
                for reply in replies:
                    if reply.ok is not None:
                        return reply.ok.payload.to_bytes()
                return None

            # untimed: until the queryable is known here (an empty reply; the token
            # of a node may arrive before its queryable's declaration)
            deadline = time.monotonic() + WAIT
            while get("ping") is None and time.monotonic() < deadline:
                time.sleep(0.005)
            t_query = time.time()
            parts = [get(str(i)) or b"" for i in range(spec["n_chunks"])]
            data = b"".join(parts)
        ok = len(data) == spec["size"] and hashlib.sha256(data).hexdigest() == spec["sha256"]
        t_done = time.time()
    _say(
        ok=ok,
        t_done=t_done,
        from_start_s=t_done - t_start,
        open_s=t_open - t_start,
        open_to_query_s=t_query - t_open,
        from_query_s=t_done - t_query,
    )


# ----------------------------------------------------------------------------- soak


def bench_soak(args: argparse.Namespace) -> dict[str, Any]:
    """20 agents at 10 Hz to one ground: its CPU and the lag over the run."""
    port = free_port()
    n_agents, per_proc = 20, 10
    out: dict[str, Any] = {
        "load_before": load(),
        "agents": n_agents,
        "rate_hz": args.soak_hz,
        "layout": f"{n_agents // per_proc} processes x {per_proc} agent BusNodes, star to the ground",
        "soak_s": args.soak_s,
    }
    with children() as start:
        ground = start("soak-ground", {"port": port})
        ground.line()
        agents = [
            start(
                "soak-agents",
                {
                    "port": port,
                    "first": first,
                    "count": per_proc,
                    "total": n_agents,
                    "rate_hz": args.soak_hz,
                },
            )
            for first in range(0, n_agents, per_proc)
        ]
        for a in agents:
            a.line(timeout=60.0)
        idle_s = 3.0
        c0, w0 = proc_cpu_s(ground.pid), time.monotonic()
        time.sleep(idle_s)
        idle_pct = 100 * (proc_cpu_s(ground.pid) - c0) / (time.monotonic() - w0)
        for a in agents:
            a.send("go")
        time.sleep(2.0)  # warm-up
        ground.ask("mark")
        cpu0, wall0 = proc_cpu_s(ground.pid), time.monotonic()
        agent_cpu0 = [proc_cpu_s(a.pid) for a in agents]
        time.sleep(args.soak_s)
        cpu1, wall1 = proc_cpu_s(ground.pid), time.monotonic()
        agent_cpu1 = [proc_cpu_s(a.pid) for a in agents]
        ground.ask("end")
        load_during = load()
        reps = [a.ask("stop") for a in agents]
        time.sleep(1.0)  # drain
        rep = ground.ask("report")
    published: dict[str, int] = {}
    for r in reps:
        published.update(r["published"])
    delivered = rep["delivered_by_src"]
    wall = wall1 - wall0
    out.update(
        load_during=load_during,
        load_after=load(),
        ground_cpu_pct=100 * (cpu1 - cpu0) / wall,
        ground_idle_cpu_pct=idle_pct,
        agent_procs_cpu_pct=[
            100 * (b - a) / wall for a, b in zip(agent_cpu0, agent_cpu1, strict=True)
        ],
        published=sum(published.values()),
        delivered=sum(delivered.values()),
        lost=sum(published.values()) - sum(delivered.get(k, 0) for k in published),
        publisher_max_late_ms=max(r["max_late_ms"] for r in reps),
        windows=rep["windows"],
        lag_first_quarter_ms=rep["first_quarter"],
        lag_last_quarter_ms=rep["last_quarter"],
        lag_growth_ms=rep["last_quarter"]["p50"] - rep["first_quarter"]["p50"],
        lag_slope_ms_per_min=rep["slope_ms_per_min"],
        ground_counters=rep["counters"],
        bad_payloads=rep["bad_payloads"],
    )
    return out


def _child_soak_ground(spec: dict[str, Any]) -> None:
    lags: list[tuple[float, float]] = []  # (monotonic receive time, lag ms)
    counts: dict[str, int] = {}

    def on_state(key: str, msg: Message) -> None:
        now = time.time()
        lags.append((time.monotonic(), (now - msg.time) * 1000.0))
        counts[msg.src] = counts.get(msg.src, 0) + 1

    config = BusConfig(listen=[endpoint(spec["port"])])
    with BusNode(config, mission=M, node_id="ground", role="ground", announce=False) as node:
        node.subscribe(agents_selector(M, "state"), on_state, reliable=False)
        node.announce()
        _say(ready=True)
        t_mark, t_end = time.monotonic(), math.inf
        for line in sys.stdin:
            cmd = line.strip()
            if cmd in ("mark", "end"):
                if cmd == "mark":
                    t_mark = time.monotonic()
                else:
                    t_end = time.monotonic()
                _say(ok=True)
            elif cmd == "report":
                rows = np.asarray([r for r in lags if t_mark <= r[0] < t_end]).reshape(-1, 2)
                t = rows[:, 0] - t_mark
                windows = []
                for w in range(int(t.max()) + 1 if t.size else 0):
                    lag = rows[(t >= w) & (t < w + 1), 1]
                    if lag.size:
                        windows.append({"s": w, **summary(lag)})
                q = t.max() / 4 if t.size else 0.0
                slope = (
                    float(np.polyfit([w["s"] for w in windows], [w["p50"] for w in windows], 1)[0])
                    if len(windows) > 2
                    else 0.0
                )
                _say(
                    windows=windows,
                    first_quarter=summary(rows[t < q, 1]),
                    last_quarter=summary(rows[t >= 3 * q, 1]),
                    slope_ms_per_min=60.0 * slope,
                    delivered_by_src=counts,
                    counters=node.counters.snapshot(),
                    bad_payloads=node.stats.total,
                )


def _child_soak_agents(spec: dict[str, Any]) -> None:
    ids = [f"uav-{i:02d}" for i in range(spec["first"], spec["first"] + spec["count"])]
    period = 1.0 / spec["rate_hz"]
    with ExitStack() as stack:
        config = BusConfig(connect=[endpoint(spec["port"])])
        nodes = [
            stack.enter_context(BusNode(config, mission=M, node_id=a, role="agent")) for a in ids
        ]
        for node, a in zip(nodes, ids, strict=True):
            _wait_ground(node)
            if not node.wait_matching(state_key(M, a), timeout=WAIT):
                raise SystemExit(f"{a}: no subscriber for its state")
        _say(ready=True)
        if sys.stdin.readline().strip() != "go":
            return
        stop = threading.Event()
        published = dict.fromkeys(ids, 0)
        late = [0.0]
        # phases spread over the period, as the agents are not synchronised
        phases = [(spec["first"] + k) / spec["total"] * period for k in range(len(ids))]

        def publish() -> None:
            seqs = [SequenceCounter() for _ in ids]
            keys = [state_key(M, a) for a in ids]
            t0 = time.monotonic()
            tick = 0
            while not stop.is_set():
                for k, node in enumerate(nodes):
                    due = t0 + tick * period + phases[k]
                    delay = due - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    else:
                        late[0] = max(late[0], -delay)
                    node.publish(keys[k], agent_state(ids[k], seqs[k](), time.time()))
                    published[ids[k]] += 1
                tick += 1

        publisher = threading.Thread(target=publish)
        publisher.start()
        sys.stdin.readline()  # "stop"
        stop.set()
        publisher.join()
        _say(published=published, max_late_ms=1000.0 * late[0])


# ----------------------------------------------------------------------------- children


def _say(**report: Any) -> None:
    print(json.dumps(report), flush=True)


def _wait_ground(node: BusNode) -> None:
    if not node.links.wait_alive("ground", timeout=WAIT):
        raise SystemExit("the ground station never appeared")


def _hold() -> None:
    """Keep the node up until the parent closes stdin."""
    sys.stdin.read()


CHILDREN: dict[str, Callable[[dict[str, Any]], None]] = {
    "lat-ground": _child_lat_ground,
    "lat-agent": _child_lat_agent,
    "fo-ground": _child_fo_ground,
    "fo-relay": _child_fo_relay,
    "fo-agent": _child_fo_agent,
    "db-server": _child_db_server,
    "db-joiner": _child_db_joiner,
    "soak-ground": _child_soak_ground,
    "soak-agents": _child_soak_agents,
}


# ----------------------------------------------------------------------------- report


def _met(ok: bool | None) -> str:
    return "-" if ok is None else ("met" if ok else "NOT met")


def rows_of(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The table: one row per target, measured vs target, met or not, and the anchor."""
    rows: list[dict[str, Any]] = []
    lat = results.get("latency")
    if lat:
        raw = lat["channels"]["raw"]
        for mode, name in (("state", "publish (state)"), ("event", "publish_reliable (event)")):
            ch = lat["channels"][mode]
            for q, goal in (("p50", TARGETS["latency_p50_ms"]), ("p99", TARGETS["latency_p99_ms"])):
                rows.append(
                    {
                        "target": f"latency {q}, {name}",
                        "measured": f"{ch[q]:.3f} ms",
                        "goal": f"<= {goal:g} ms",
                        "met": bool(ch[q] <= goal),
                        "anchor": f"raw zenoh {raw[q]:.3f} ms ({ch[q] / raw[q]:.1f}x)",
                        "value": ch[q],
                    }
                )
        rows.append(
            {
                "target": "latency messages lost (state/event/raw)",
                "measured": "/".join(
                    str(lat["channels"][m]["lost"]) for m in ("state", "event", "raw")
                ),
                "goal": "event 0",
                "met": lat["channels"]["event"]["lost"] == 0,
                "anchor": f"of {lat['channels']['event']['sent']} each",
                "value": lat["channels"]["event"]["lost"],
            }
        )
    fo = results.get("failover")
    if fo:
        r = fo["resume_s"]
        rows.append(
            {
                "target": f"failover: estimates via relay, median of {r['n']} cuts",
                "measured": f"{r['p50']:.2f} s (max {r['max']:.2f})",
                "goal": f"<= {TARGETS['failover_s']:g} s",
                "met": bool(r["p50"] <= TARGETS["failover_s"]) and fo["all_resumed_via_relay"],
                "anchor": f"lease {fo['lease_ms'] / 1000:g} s; ground sees A relayed "
                f"{fo['relayed_at_ground_s']['p50']:.2f} s",
                "value": r["p50"],
            }
        )
        rows.append(
            {
                "target": "failover: events of A in the cuts, at G",
                "measured": f"{fo['events_during_cuts_once']}/{fo['events_during_cuts']} once, "
                f"{fo['events_during_cuts_lost']} lost, {fo['events_during_cuts_duplicated']} dup",
                "goal": "0 lost, 0 dup",
                "met": fo["events_during_cuts_lost"] == 0
                and fo["events_during_cuts_duplicated"] == 0
                and fo["events_during_cuts"] > 0,
                "anchor": f"whole run: {fo['events_total_lost']} lost, "
                f"{fo['events_total_duplicated']} dup of {fo['events_total']}",
                "value": fo["events_during_cuts_lost"],
            }
        )
    db = results.get("database")
    if db:
        mib = db["size_bytes"] / 2**20
        lb, raw = db["loopback_bus"], db["loopback_raw"]
        rows.append(
            {
                "target": f"database {mib:g} MiB, loopback, node start -> verified",
                "measured": f"{lb['from_start_s']['p50']:.3f} s (query->verified "
                f"{lb['from_query_s']['p50']:.3f})",
                "goal": f"<= {TARGETS['db_loopback_s']:g} s",
                "met": bool(lb["from_start_s"]["p50"] <= TARGETS["db_loopback_s"]),
                "anchor": f"raw zenoh queries {raw['from_query_s']['p50']:.3f} s query->verified",
                "value": lb["from_start_s"]["p50"],
            }
        )
        em, tcp = db["emulated_bus"], db["tcp_anchor"]
        goal = TARGETS["db_file_emulated_s" if db.get("file") else "db_emulated_s"]
        rows.append(
            {
                "target": f"database {mib:g} MiB, {db['rate_mbit']:g} Mbit/s + {db['delay_ms']:g} ms, "
                "node start -> verified",
                "measured": f"{em['from_start_s']['p50']:.2f} s (query->verified "
                f"{em['from_query_s']['p50']:.2f})",
                "goal": f"<= {goal:g} s",
                "met": bool(em["from_start_s"]["p50"] <= goal),
                "anchor": f"TCP {tcp['bulk_s']:.2f} s, floor {db['link_floor_s']:.2f} s, "
                f"RTT {tcp['rtt_ms']['p50']:.1f} ms",
                "value": em["from_start_s"]["p50"],
            }
        )
    soak = results.get("soak")
    if soak:
        rows.append(
            {
                "target": f"soak {soak['agents']} agents x {soak['rate_hz']:g} Hz, ground CPU "
                f"({soak['soak_s']:g} s)",
                "measured": f"{soak['ground_cpu_pct']:.1f} % of a core",
                "goal": f"< {TARGETS['soak_cpu_pct']:g} %",
                "met": bool(soak["ground_cpu_pct"] < TARGETS["soak_cpu_pct"]),
                "anchor": f"idle with {soak['agents']} links {soak['ground_idle_cpu_pct']:.1f} %",
                "value": soak["ground_cpu_pct"],
            }
        )
        f, last = soak["lag_first_quarter_ms"], soak["lag_last_quarter_ms"]
        rows.append(
            {
                "target": "soak: backlog (lag p50, first -> last quarter)",
                "measured": f"{f['p50']:.2f} -> {last['p50']:.2f} ms (p99 {f['p99']:.1f} -> "
                f"{last['p99']:.1f})",
                "goal": f"growth < {TARGETS['soak_lag_growth_ms']:g} ms, 0 overflow",
                "met": bool(soak["lag_growth_ms"] < TARGETS["soak_lag_growth_ms"])
                and soak["ground_counters"]["overflow"] == 0,
                "anchor": f"{soak['delivered']}/{soak['published']} delivered, "
                f"slope {soak['lag_slope_ms_per_min']:+.2f} ms/min",
                "value": soak["lag_growth_ms"],
            }
        )
    return rows


def print_table(rows: list[dict[str, Any]], meta: dict[str, Any]) -> None:
    """Human-readable table of the rows."""
    w = [
        max(len(title), *(len(r[k]) for r in rows))
        for k, title in (("target", "target"), ("measured", "measured"), ("goal", "target value"))
    ]
    head = (
        f"{'target':<{w[0]}}  {'measured':<{w[1]}}  {'target value':<{w[2]}}  {'met':<7}  "
        "anchor (same run)"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['target']:<{w[0]}}  {r['measured']:<{w[1]}}  {r['goal']:<{w[2]}}  "
            f"{_met(r['met']):<7}  {r['anchor']}"
        )
    print(
        f"load average (1/5/15 min) at start {meta['load_start']}, at end {meta['load_end']}; "
        f"{meta['cpus']} CPUs; {meta['wall_s']:.0f} s wall"
    )


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a shorter run (about a minute)")
    parser.add_argument(
        "--only",
        nargs="+",
        choices=("latency", "failover", "database", "soak"),
        help="run only these parts",
    )
    parser.add_argument("--period-ms", type=float, default=2.0, help="latency: message period")
    parser.add_argument(
        "--lat-n", type=int, help="latency: messages per channel (5000; quick 1500)"
    )
    parser.add_argument("--cuts", type=int, help="failover: link cuts (5; quick 3)")
    parser.add_argument("--hold-s", type=float, help="failover: length of a cut, s (3; quick 2)")
    parser.add_argument("--estimate-ms", type=float, default=50.0, help="failover: estimate period")
    parser.add_argument("--db-mib", type=int, default=5, help="database size, MiB")
    parser.add_argument(
        "--db-file", metavar="FILE", help="database: serve this file (e.g. a reduced database)"
    )
    parser.add_argument("--db-reps", type=int, help="database: loopback runs (5; quick 3)")
    parser.add_argument("--db-emu-reps", type=int, help="database: emulated-link runs (3; quick 1)")
    parser.add_argument("--rate-mbit", type=float, default=10.0, help="emulated link rate")
    parser.add_argument("--delay-ms", type=float, default=20.0, help="emulated one-way delay")
    parser.add_argument("--soak-s", type=float, help="soak length, s (60; quick 10)")
    parser.add_argument("--soak-hz", type=float, default=10.0, help="soak: state rate per agent")
    parser.add_argument("--json", action="store_true", help="print one JSON object, not a table")
    parser.add_argument("--child", nargs=2, metavar=("ROLE", "SPEC"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        CHILDREN[args.child[0]](json.loads(args.child[1]))
        return 0
    quick = args.quick
    defaults = {
        "lat_n": 1500 if quick else 5000,
        "cuts": 3 if quick else 5,
        "hold_s": 2.0 if quick else 3.0,
        "db_reps": 3 if quick else 5,
        "db_emu_reps": 1 if quick else 3,
        "soak_s": 10.0 if quick else 60.0,
    }
    for name, value in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    args.lat_rounds = 3 if quick else 5
    args.settle_s = 1.0
    if args.lat_n < args.lat_rounds or args.cuts < 1 or args.soak_s < 4 or args.db_reps < 1:
        parser.error("--lat-n >= rounds, --cuts >= 1, --soak-s >= 4 and --db-reps >= 1")
    parts: dict[str, Callable[[argparse.Namespace], dict[str, Any]]] = {
        "latency": bench_latency,
        "failover": bench_failover,
        "database": bench_database,
        "soak": bench_soak,
    }
    t0 = time.monotonic()
    meta: dict[str, Any] = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "load_start": load(),
        "config": {k: v for k, v in vars(args).items() if k != "child"},
        "targets": TARGETS,
    }
    results: dict[str, Any] = {}
    for name, fn in parts.items():
        if args.only and name not in args.only:
            continue
        log(f"{name} (load {load()})")
        results[name] = fn(args)
    meta["load_end"] = load()
    meta["wall_s"] = time.monotonic() - t0
    rows = rows_of(results)
    if args.json:
        json.dump(
            {"meta": meta, "rows": rows, "results": results}, sys.stdout, indent=2, default=float
        )
        print()
    else:
        print_table(rows, meta)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
