"""The bus over real Zenoh: routers in separate OS processes on loopback.

The test process is the ground station (node ``ground``); the other nodes are
this module run as a script (``python -m tests.integration.test_bus_loopback
<role> ...``) in their own process group, killed at the end. Every wait is on
a liveliness token, a message or a line from the child, with a timeout; ports
are free ones picked by the system.
"""

from __future__ import annotations

import hashlib
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from swarm.bus.config import BusConfig, BusConfigError
from swarm.bus.keys import (
    ack_key,
    agents_selector,
    database_key,
    drop_key,
    mission_selector,
    plan_key,
)
from swarm.bus.node import (
    BusError,
    BusNode,
    SequenceCounter,
    database_chunks,
    fetch_database,
    serve_database,
)
from swarm.messages import (
    Ack,
    AgentState,
    DatabaseAnnounce,
    DropEvent,
    Message,
    PlanIntent,
    encode,
)
from tests.unit.bus.test_memory import KEYS
from tests.unit.test_messages import FACTORIES, HDR, drop_event, plan_intent

ROOT = Path(__file__).resolve().parents[2]
M = HDR["mission"]
WAIT = 20.0  # s, upper bound of any wait (they return as soon as the event happens)


# ----------------------------------------------------------------------------- helpers


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


class Collector:
    """A subscription handler that lets the test wait for what it got."""

    def __init__(self) -> None:
        self.got: list[tuple[str, Message]] = []
        self._cond = threading.Condition()

    def __call__(self, key: str, msg: Message) -> None:
        with self._cond:
            self.got.append((key, msg))
            self._cond.notify_all()

    def wait(
        self, pred: Callable[[list[tuple[str, Message]]], bool], timeout: float = WAIT
    ) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: pred(self.got), timeout)

    def wait_count(self, n: int, timeout: float = WAIT) -> bool:
        return self.wait(lambda got: len(got) >= n, timeout)


def wait_until(pred: Callable[[], bool], timeout: float = WAIT) -> bool:
    """Poll a counter that has no event of its own (decode statistics)."""
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


class Child:
    """A node in its own OS process; it talks to the test in JSON lines on stdout."""

    def __init__(self, *args: str, module: str = "tests.integration.test_bus_loopback") -> None:
        self.args = args
        self.proc = subprocess.Popen(
            [sys.executable, "-m", module, *args],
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
            raise AssertionError(
                f"child {self.args} said nothing in {timeout} s:\n{self.stderr}"
            ) from None
        if line is None:
            self.proc.wait(5)
            raise AssertionError(
                f"child {self.args} exited ({self.proc.returncode}):\n{self.stderr}"
            )
        out: dict[str, Any] = json.loads(line)
        return out

    def send(self, text: str) -> None:
        """One line to the child's stdin."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    @property
    def stderr(self) -> str:
        return "".join(self._err[-40:])

    def kill(self, sig: int = signal.SIGKILL) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)
            self.proc.wait(10)

    def stop(self) -> None:
        """Close stdin (the child exits cleanly), then kill the group if it did not."""
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            self.proc.stdin.close()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            pass
        self.kill()


@contextmanager
def children(*specs: tuple[str, ...]) -> Iterator[list[Child]]:
    started: list[Child] = []
    try:
        for spec in specs:
            started.append(Child(*spec))
        yield started
    finally:
        for c in started:
            c.stop()


@contextmanager
def ground_node(**kwargs: Any) -> Iterator[tuple[BusNode, int]]:
    """The test's node, listening on a free port, not announced yet."""
    port = free_port()
    node = BusNode(
        BusConfig(listen=[endpoint(port)]),
        mission=M,
        node_id="ground",
        role="ground",
        announce=False,
        **kwargs,
    )
    with node:
        yield node, port


class BlackholeProxy:
    """A TCP relay on loopback whose link can be cut like a firewall drop rule.

    While cut, bytes in both directions are read and thrown away (no reset,
    no close), and new connections are refused: what a radio out of range
    looks like to Zenoh, which notices only when the lease runs out.
    """

    def __init__(self, upstream: int) -> None:
        self.upstream = upstream
        self.cut = threading.Event()
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.bind(("127.0.0.1", 0))
        self._listener.listen()
        self.port: int = self._listener.getsockname()[1]
        self._socks: list[socket.socket] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                down, _ = self._listener.accept()
            except OSError:
                return
            if self.cut.is_set():
                down.close()
                continue
            try:
                up = socket.create_connection(("127.0.0.1", self.upstream))
            except OSError:  # the far end is gone (test teardown)
                down.close()
                continue
            with self._lock:
                self._socks += [down, up]
            for a, b in ((down, up), (up, down)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                if not self.cut.is_set():
                    dst.sendall(data)
        except OSError:
            pass
        for sock in (src, dst):
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()

    def __enter__(self) -> BlackholeProxy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._listener.close()
        with self._lock:
            for sock in self._socks:
                try:
                    sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass


#: Sequence numbers from here on are warm-up messages (:func:`warm_up`).
WARM_UP = 1_000_000


def counted(got: list[tuple[str, Message]]) -> list[Message]:
    """The messages of a collector, without the warm-up ones."""
    return [m for _, m in got if m.seq < WARM_UP]


def _warmed(got: list[tuple[str, Message]]) -> bool:
    return any(m.seq >= WARM_UP for _, m in got)


def warm_up(uav: BusNode, events: Collector) -> None:
    """Send reliable drop events until one arrives (in-process publisher).

    A stream's first sample can be lost while the links are new, and
    zenoh-ext does not recover it once a later sample of the same publisher
    has been delivered (docs/bus.md, "Known limits"). The tests of a stream
    warm its publisher up first, so they test what they claim.
    """
    for i in range(40):
        uav.publish_reliable(drop_key(M, "uav-1"), drop_event(seq=WARM_UP + i, drop_id=f"w-{i}"))
        if events.wait(_warmed, timeout=0.5):
            return
    raise AssertionError("no warm-up message came through")


def warm_up_child(child: Child, got: Collector) -> None:
    """The test's side of :func:`_child_warm_up`: "go" once a warm-up message came."""
    for _ in range(40):
        if got.wait(_warmed, timeout=0.5):
            child.send("go")
            return
        child.send("again")
    raise AssertionError(f"no warm-up message came from {child.args}:\n{child.stderr}")


def bad_payloads() -> dict[str, tuple[bytes, str]]:
    """Malformed payloads for a ``PlanIntent`` key, with the reason each is dropped for."""
    good = encode(plan_intent())
    body = msgpack.unpackb(good, raw=False)
    huge = dict(body, cells={"dtype": "<i4", "shape": [2**40, 2], "data": b""})
    lying = dict(body, drop_times={"dtype": "<f8", "shape": [3], "data": b"\x00" * 8})
    return {
        "random bytes": (np.random.default_rng(3).bytes(200) + b"\xc1", "not_msgpack"),
        "wrong schema": (msgpack.packb(dict(body, schema=99), use_bin_type=True), "schema"),
        "not a map": (msgpack.packb([1, 2, 3]), "schema"),
        "truncated array": (good[: len(good) - 9], "not_msgpack"),
        "huge declared shape": (msgpack.packb(huge, use_bin_type=True), "too_large"),
        "data shorter than shape": (msgpack.packb(lying, use_bin_type=True), "array"),
        "another type": (encode(drop_event()), "type"),
    }


def database_bytes(size: int, seed: int) -> bytes:
    return np.random.default_rng(seed).bytes(size)


# ----------------------------------------------------------------------------- tests


def test_every_message_type_crosses_processes() -> None:
    with ground_node() as (ground, port):
        got = Collector()
        ground.subscribe(mission_selector(M), got)
        ground.announce()
        with children(("publish-every", str(port))) as (uav,):
            assert uav.line() == {"sent": len(FACTORIES)}

            def missing() -> list[str]:
                return sorted(c.__name__ for c in set(FACTORIES) - {type(m) for _, m in got.got})

            assert got.wait(lambda _: not missing()), (missing(), uav.stderr)
            assert ground.link_state("uav-1") == "direct"
            # the state is sent every 20 ms, always with the same seq: repeats are dropped
            assert wait_until(lambda: ground.counters["duplicates"] >= 1)
    received = {type(m): (k, m) for k, m in got.got}
    for cls, make in FACTORIES.items():
        key, msg = received[cls]
        assert key == KEYS[cls] and msg == make()
    assert [type(m) for _, m in got.got].count(AgentState) == 1
    assert ground.stats.total == 0 and ground.counters["handler_errors"] == 0


def test_reliable_channel_delivers_1000_events_in_order() -> None:
    with ground_node() as (ground, port):
        got = Collector()
        ground.subscribe(agents_selector(M, "drop"), got)
        ground.announce()
        with children(("publish-events", str(port), "1000", "warm")) as (uav,):
            warm_up_child(uav, got)
            assert uav.line() == {"sent": 1000}
            assert got.wait(lambda g: len(counted(g)) >= 1000), len(counted(got.got))
    seqs = [m.seq for m in counted(got.got)]
    assert seqs == list(range(1000))
    assert ground.counters["missed"] == 0 and ground.stats.total == 0


def test_late_joining_subscriber_gets_the_history() -> None:
    with ground_node() as (ground, port):
        ground.announce()
        with children(("publish-events", str(port), "20", "cold")) as (uav,):
            assert uav.line() == {"sent": 20}
            got = Collector()  # subscribes after everything was published
            ground.subscribe(agents_selector(M, "drop"), got)
            assert got.wait_count(20), len(got.got)
            plain = Collector()
            ground.subscribe(agents_selector(M, "drop"), plain, reliable=False)
    assert [m.seq for _, m in got.got] == list(range(20))
    assert all(isinstance(m, DropEvent) for _, m in got.got)
    assert plain.got == []  # no history for a plain subscriber


def test_late_joiner_fetches_the_database_from_a_queryable() -> None:
    size, seed = 5 * 1024 * 1024 + 12345, 7
    port = free_port()
    with children(("serve-database", str(port), str(size), str(seed))) as (server,):
        ready = server.line()
        expected = hashlib.sha256(database_bytes(size, seed)).hexdigest()
        assert ready == {"sha256": expected, "n_chunks": 6}
        config = BusConfig(connect=[endpoint(port)])
        with BusNode(config, mission=M, node_id="uav-3", role="agent") as uav:
            announces = Collector()
            uav.subscribe(database_key(M), announces)  # history of the reliable announce
            assert announces.wait_count(1)
            announce = announces.got[0][1]
            assert isinstance(announce, DatabaseAnnounce) and announce.sha256 == expected
            t0 = time.monotonic()
            data = fetch_database(uav, announce, timeout=10.0)
            elapsed = time.monotonic() - t0
    assert hashlib.sha256(data).hexdigest() == expected and len(data) == size
    assert elapsed < 10.0


def test_malformed_payloads_are_counted_and_dropped() -> None:
    bad = bad_payloads()
    with ground_node() as (ground, port):
        got = Collector()
        ground.subscribe(agents_selector(M, "plan"), got)
        ground.announce()
        with children(("publish-garbage", str(port))) as (uav,):
            warm_up_child(uav, got)
            assert uav.line() == {"sent": len(bad) + 2}
            assert got.wait(lambda g: len(counted(g)) >= 2), ground.stats.snapshot()
            assert wait_until(lambda: ground.stats.total == len(bad)), ground.stats.snapshot()
    # the receiver kept going: the valid messages before and after the garbage came through
    assert counted(got.got) == [plan_intent(seq=1000), plan_intent(seq=1001)]
    expected: dict[str, int] = {}
    for _, reason in bad.values():
        expected[reason] = expected.get(reason, 0) + 1
    assert ground.stats.snapshot()["by_reason"] == expected
    assert ground.counters["handler_errors"] == 0


def test_relay_through_a_third_router() -> None:
    """uav-1 reaches the ground only through uav-2: both directions, link states."""
    relay_port = free_port()
    with ground_node() as (ground, port):
        drops = Collector()
        ground.subscribe(agents_selector(M, "drop"), drops)
        ground.announce()
        with children(
            ("relay", str(port), str(relay_port)), ("relayed-agent", str(relay_port))
        ) as (relay, uav):
            assert relay.line() == {"ready": True}
            warm_up_child(uav, drops)
            assert uav.line() == {"sent": 5}
            assert drops.wait(lambda g: len(counted(g)) >= 5), counted(drops.got)
            assert ground.links.wait_for("uav-1", "relayed", timeout=WAIT)
            assert ground.links.wait_for("uav-2", "direct", timeout=WAIT)
            ack = Ack(
                src="ground", seq=1, time=1.0, mission=M, agent="uav-1", kind="drop", ids=("a",)
            )
            ground.publish_reliable(ack_key(M, "uav-1"), ack)
            assert uav.line() == {"ack": ["a"], "link": "relayed"}
            uav.kill()  # no goodbye: the lease runs out
            t0 = time.monotonic()
            assert ground.links.wait_for("uav-1", "lost", timeout=WAIT)
            lost_after = time.monotonic() - t0
            assert ground.link_state("uav-2") == "direct"
    assert [m.seq for m in counted(drops.got)] == list(range(5))
    assert lost_after < 5.0


def test_cut_link_fails_over_to_the_relay_without_losing_events() -> None:
    """uav-1 has a direct link to the ground (through a cuttable proxy) and one to uav-2.

    Cutting the direct link: the ground sees uav-1 "relayed" after about one
    lease, every event published meanwhile arrives (recovered through uav-2),
    in order and once; best-effort state published meanwhile is lost.
    Restoring it: "direct" again.
    """
    relay_port = free_port()
    with ground_node() as (ground, port):
        events, states = Collector(), Collector()
        ground.subscribe(agents_selector(M, "drop"), events)
        ground.subscribe(agents_selector(M, "state"), states, reliable=False)
        ground.announce()
        stack = ExitStack()
        proxy = stack.enter_context(BlackholeProxy(port))
        stack.enter_context(
            BusNode(
                BusConfig(listen=[endpoint(relay_port)], connect=[endpoint(port)]),
                mission=M,
                node_id="uav-2",
                role="agent",
            )
        )
        uav = stack.enter_context(
            BusNode(
                BusConfig(connect=[endpoint(proxy.port), endpoint(relay_port)]),
                mission=M,
                node_id="uav-1",
                role="agent",
            )
        )
        stop = threading.Event()
        sent: list[int] = []

        def publish() -> None:
            make_state = FACTORIES[AgentState]
            while not stop.is_set():
                i = len(sent)
                uav.publish_reliable(drop_key(M, "uav-1"), drop_event(seq=i, drop_id=f"d-{i}"))
                uav.publish(KEYS[AgentState], make_state(seq=i))
                sent.append(i)
                stop.wait(0.02)

        publisher = threading.Thread(target=publish)
        with stack:
            try:
                assert ground.links.wait_for("uav-1", "direct", timeout=WAIT)
                assert uav.links.wait_alive("ground", timeout=WAIT)
                assert ground.links.wait_for("uav-2", "direct", timeout=WAIT)
                warm_up(uav, events)
                publisher.start()
                assert events.wait(lambda got: len(counted(got)) >= 20)
                t_cut = time.monotonic()
                proxy.cut.set()
                assert ground.links.wait_for("uav-1", "relayed", timeout=WAIT)
                failover = time.monotonic() - t_cut
                n = len(counted(events.got))
                assert events.wait(lambda got: len(counted(got)) >= n + 25)  # flowing, via uav-2
                proxy.cut.clear()
                assert ground.links.wait_for("uav-1", "direct", timeout=WAIT)
                n = len(counted(events.got))
                assert events.wait(lambda got: len(counted(got)) >= n + 25)
            finally:
                stop.set()
                if publisher.is_alive():
                    publisher.join()
            complete = events.wait(lambda got: len(counted(got)) >= len(sent))
            seqs = [m.seq for m in counted(events.got)]
            assert complete, (sorted(set(range(len(sent))) - set(seqs)), ground.counters.snapshot())
    assert seqs == list(range(len(sent)))  # none lost, none twice, in order
    assert 0.5 < failover < 3.0  # the lease (1 s, 4 keep-alives) and a little
    assert len(states.got) < len(sent)  # best effort: the state sent into the cut is gone


def test_port_in_use_is_a_clear_error() -> None:
    with ground_node() as (_, port):
        t0 = time.monotonic()
        with pytest.raises(BusConfigError) as info:
            BusNode(BusConfig(listen=[endpoint(port)]), mission=M, node_id="g2", role="ground")
        assert time.monotonic() - t0 < 5.0
    assert str(info.value) == f"cannot listen on {endpoint(port)}: address already in use"


def test_port_in_use_in_a_child_process() -> None:
    with ground_node() as (_, port), children(("open-only", str(port))) as (child,):
        report = child.line()
    assert report == {"error": f"cannot listen on {endpoint(port)}: address already in use"}


def test_handler_exceptions_never_stop_the_node(caplog: pytest.LogCaptureFixture) -> None:
    with ground_node() as (ground, port):
        got = Collector()

        def flaky(key: str, msg: Message) -> None:
            if msg.seq % 2:
                raise RuntimeError(f"handler bug on {msg.seq}")
            got(key, msg)

        ground.subscribe(agents_selector(M, "drop"), flaky)
        ground.announce()
        with BusNode(
            BusConfig(connect=[endpoint(port)]), mission=M, node_id="uav-1", role="agent"
        ) as uav:
            assert uav.links.wait_alive("ground", timeout=WAIT)
            warm_up(uav, got)
            for i in range(6):
                uav.publish_reliable(drop_key(M, "uav-1"), drop_event(seq=i))
            assert got.wait(lambda g: len(counted(g)) >= 3), counted(got.got)
            assert wait_until(lambda: ground.counters["handler_errors"] == 3)
    assert [m.seq for m in counted(got.got)] == [0, 2, 4]
    assert "handler bug on 1" in caplog.text


def test_watch_alive_reports_nodes_coming_and_going() -> None:
    events: queue.Queue[tuple[str, str, bool]] = queue.Queue()
    with ground_node() as (ground, port):
        ground.announce()
        ground.watch_alive(lambda role, node, alive: events.put((role, node, alive)))
        assert events.get(timeout=WAIT) == ("ground", "ground", True)  # present already
        uav = BusNode(BusConfig(connect=[endpoint(port)]), mission=M, node_id="uav-1", role="agent")
        assert events.get(timeout=WAIT) == ("agent", "uav-1", True)
        # the link monitor has its own liveliness subscriber, served by another callback: on
        # a busy host it may see the token after the watch did ("lost" also means never seen)
        assert ground.links.wait_alive("uav-1", timeout=WAIT)
        uav.close()
        assert events.get(timeout=WAIT) == ("agent", "uav-1", False)
        assert ground.links.wait_for("uav-1", "lost", timeout=WAIT)  # the transport closes too
        assert ground.links.snapshot() == {"uav-1": "lost"}


def test_node_lifecycle() -> None:
    with ground_node() as (ground, _):
        ground.announce()
        ground.announce()
        sub = ground.subscribe(mission_selector(M), Collector())
        sub.close()
        sub.close()
        assert ground.link_state("ground") == "direct"
        assert ground.link_state("uav-9") == "lost"
    assert ground.closed
    ground.close()  # idempotent
    with pytest.raises(BusError, match="closed"):
        ground.publish_reliable(drop_key(M, "uav-1"), drop_event())
    with pytest.raises(BusError, match="closed"):
        ground.subscribe(mission_selector(M), Collector())


def test_payload_over_the_message_size_is_refused() -> None:
    config = BusConfig(extra={"transport/link/rx/max_message_size": 1000})
    big = plan_intent(cells=np.zeros((200, 2), np.int32), drop_times=np.zeros(200))
    with BusNode(config, mission=M, node_id="g", role="ground") as node:
        with pytest.raises(BusError, match="over the largest message of the links, 1000 bytes"):
            node.publish_reliable(KEYS[PlanIntent], big)
        node.publish(KEYS[AgentState], FACTORIES[AgentState]())  # small enough


# ----------------------------------------------------------------------------- the children


def _say(**report: Any) -> None:
    print(json.dumps(report), flush=True)


def _node(node_id: str, *, connect: list[str], listen: list[str] | None = None) -> BusNode:
    return BusNode(
        BusConfig(listen=listen or [], connect=connect),
        mission=M,
        node_id=node_id,
        role="agent",
        announce=False,
    )


def _wait_ground(node: BusNode) -> None:
    if not node.links.wait_alive("ground", timeout=WAIT):
        raise SystemExit("the ground station never appeared")


def _hold() -> None:
    """Keep the node (and its publishers' caches) up until the test closes stdin."""
    sys.stdin.read()


def _child_warm_up(node: BusNode, key: str, make: Callable[[int], Message]) -> None:
    """Publish warm-up messages on ``key`` until the test says "go" (:func:`warm_up_child`)."""
    for i in range(40):
        node.publish_reliable(key, make(WARM_UP + i))
        if sys.stdin.readline().strip() == "go":
            return
    raise SystemExit("the test never saw a warm-up message")


def _warm_drop(seq: int) -> Message:
    return drop_event(seq=seq, drop_id=f"w-{seq}")


def _child_main(argv: list[str]) -> int:
    role, args = argv[0], argv[1:]
    if role == "open-only":
        try:
            BusNode(
                BusConfig(listen=[endpoint(int(args[0]))]), mission=M, node_id="x", role="agent"
            )
        except BusConfigError as e:
            _say(error=str(e))
            return 2
        _say(error=None)
        return 0
    if role == "publish-every":
        with _node("uav-1", connect=[endpoint(int(args[0]))]) as node:
            node.announce()
            _wait_ground(node)
            stop = threading.Event()
            state = FACTORIES[AgentState]()

            def send_state() -> None:  # state is periodic: a lost sample is replaced
                while not stop.wait(0.02):
                    node.publish(KEYS[AgentState], state)

            sender = threading.Thread(target=send_state)
            sender.start()
            for cls, make in FACTORIES.items():
                if cls is not AgentState:
                    node.publish_reliable(KEYS[cls], make())
            _say(sent=len(FACTORIES))
            _hold()
            stop.set()
            sender.join()
        return 0
    if role == "publish-events":
        n = int(args[1])
        with _node("uav-1", connect=[endpoint(int(args[0]))]) as node:
            node.announce()
            _wait_ground(node)
            key = drop_key(M, "uav-1")
            if args[2] == "warm":
                _child_warm_up(node, key, _warm_drop)
            for i in range(n):
                node.publish_reliable(key, drop_event(seq=i, drop_id=f"uav-1-{i}"))
            _say(sent=n)
            _hold()
        return 0
    if role == "publish-garbage":
        with _node("uav-1", connect=[endpoint(int(args[0]))]) as node:
            node.announce()
            _wait_ground(node)
            key = plan_key(M, "uav-1")
            _child_warm_up(node, key, lambda seq: plan_intent(seq=seq))
            node.publish_reliable(key, plan_intent(seq=1000))
            bad = bad_payloads()
            for payload, _ in bad.values():
                node.publish_raw(key, payload, reliable=True)
            node.publish_reliable(key, plan_intent(seq=1001))
            _say(sent=len(bad) + 2)
            _hold()
        return 0
    if role == "serve-database":
        port, size, seed = (int(a) for a in args)
        data = database_bytes(size, seed)
        with BusNode(
            BusConfig(listen=[endpoint(port)]),
            mission=M,
            node_id="ground",
            role="ground",
            announce=False,
        ) as node:
            announce, chunks = database_chunks(
                data, src="ground", mission=M, version=1, seq=SequenceCounter()
            )
            serve_database(node, chunks)
            node.publish_reliable(database_key(M), announce)
            node.announce()
            _say(sha256=announce.sha256, n_chunks=announce.n_chunks)
            _hold()
        return 0
    if role == "relay":
        with _node(
            "uav-2", connect=[endpoint(int(args[0]))], listen=[endpoint(int(args[1]))]
        ) as node:
            node.announce()
            _wait_ground(node)
            _say(ready=True)
            _hold()
        return 0
    if role == "relayed-agent":
        with _node("uav-1", connect=[endpoint(int(args[0]))]) as node:
            acks: queue.Queue[Message] = queue.Queue()
            node.subscribe(ack_key(M, "uav-1"), lambda k, m: acks.put(m))
            node.announce()
            _wait_ground(node)
            _child_warm_up(node, drop_key(M, "uav-1"), _warm_drop)
            for i in range(5):
                node.publish_reliable(drop_key(M, "uav-1"), drop_event(seq=i, drop_id=f"uav-1-{i}"))
            _say(sent=5)
            ack = acks.get(timeout=WAIT)
            assert isinstance(ack, Ack)
            _say(ack=list(ack.ids), link=node.link_state("ground"))
            _hold()
        return 0
    raise SystemExit(f"unknown child role {role!r}")


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
