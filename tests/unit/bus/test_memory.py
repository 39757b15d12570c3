"""Tests of the in-memory bus (:mod:`swarm.bus.memory`) and the transport-independent
parts of :mod:`swarm.bus.node` (receiving path, counters, database transfer)."""

from __future__ import annotations

import hashlib
import logging
import os
import threading

import msgpack
import pytest

from swarm.bus.keys import (
    KeyExprError,
    ack_key,
    agents_selector,
    alive_key,
    chunk_key,
    chunks_selector,
    clock_key,
    command_key,
    database_key,
    drifter_key,
    drop_key,
    estimate_announce_key,
    estimate_chunk_key,
    estimate_key,
    measurement_key,
    mission_selector,
    plan_key,
    state_key,
)
from swarm.bus.memory import MemoryBus, MemoryTransport
from swarm.bus.node import (
    COUNTERS,
    BusCounters,
    BusError,
    SequenceCounter,
    database_chunks,
    fetch_database,
    serve_database,
)
from swarm.errors import InputError
from swarm.messages import (
    Ack,
    AgentState,
    DatabaseAnnounce,
    DatabaseChunk,
    DrifterFix,
    DropEvent,
    EstimateAnnounce,
    EstimateChunk,
    FloodEstimate,
    Measurement,
    Message,
    MessageError,
    MissionClock,
    OperatorCommand,
    PlanIntent,
    encode,
)
from tests.unit.test_messages import FACTORIES, HDR, SHA, agent_state, drop_event, plan_intent

M = HDR["mission"]
KEYS: dict[type[Message], str] = {
    AgentState: state_key(M, "uav-1"),
    PlanIntent: plan_key(M, "uav-1"),
    DropEvent: drop_key(M, "uav-1"),
    Measurement: measurement_key(M, "uav-1"),
    Ack: ack_key(M, "uav-1"),
    FloodEstimate: estimate_key(M),
    DatabaseAnnounce: database_key(M),
    DatabaseChunk: chunk_key(M, SHA, 1),
    EstimateAnnounce: estimate_announce_key(M),
    EstimateChunk: estimate_chunk_key(M, SHA, 0),
    MissionClock: clock_key(M),
    DrifterFix: drifter_key(M, "uav1-s0", 90000),
    OperatorCommand: command_key(M),
}


class Inbox:
    """A handler that records what it is given."""

    def __init__(self) -> None:
        self.got: list[tuple[str, Message]] = []

    def __call__(self, key: str, msg: Message) -> None:
        self.got.append((key, msg))

    @property
    def seqs(self) -> list[int]:
        return [m.seq for _, m in self.got]


@pytest.fixture
def bus() -> MemoryBus:
    return MemoryBus()


@pytest.fixture
def pair(bus: MemoryBus) -> tuple[MemoryTransport, MemoryTransport]:
    return bus.transport("ground", mission=M, role="ground"), bus.transport("uav-1", mission=M)


def drops(n: int, start: int = 0) -> list[DropEvent]:
    return [drop_event(seq=i, drop_id=f"uav-1-{i}") for i in range(start, start + n)]


def test_keys_cover_every_message_type() -> None:
    assert set(KEYS) == set(FACTORIES)


@pytest.mark.parametrize("cls", list(FACTORIES), ids=lambda c: c.__name__)
def test_every_message_type_round_trips(
    cls: type[Message], pair: tuple[MemoryTransport, MemoryTransport]
) -> None:
    ground, uav = pair
    inbox = Inbox()
    ground.subscribe(mission_selector(M), inbox)
    msg = FACTORIES[cls]()
    send = uav.publish if cls is AgentState else uav.publish_reliable
    send(KEYS[cls], msg)
    assert inbox.got == [(KEYS[cls], msg)]
    assert type(inbox.got[0][1]) is cls
    assert ground.counters["delivered"] == 1 and uav.counters["published"] == 1
    assert ground.stats.total == 0


def test_selectors_follow_zenoh_rules(pair: tuple[MemoryTransport, MemoryTransport]) -> None:
    ground, uav = pair
    states, alls, drops_ = Inbox(), Inbox(), Inbox()
    ground.subscribe(agents_selector(M, "state"), states, reliable=False)
    ground.subscribe(f"swarm/{M}/agent/**", alls)
    ground.subscribe(drop_key(M, "uav-1"), drops_)
    uav.publish(state_key(M, "uav-1"), agent_state())
    uav.publish_reliable(drop_key(M, "uav-1"), drop_event())
    uav.publish_reliable(plan_key(M, "uav-1"), plan_intent())
    assert [type(m) for _, m in states.got] == [AgentState]
    assert [type(m) for _, m in alls.got] == [AgentState, DropEvent, PlanIntent]
    assert [type(m) for _, m in drops_.got] == [DropEvent]
    with pytest.raises(KeyExprError):
        ground.subscribe("swarm//bad", Inbox())


def _bad_payloads() -> dict[str, tuple[bytes, str]]:
    good = encode(plan_intent())
    body = msgpack.unpackb(good, raw=False)
    huge = dict(body, cells={"dtype": "<i4", "shape": [2**40, 2], "data": b""})
    wrong_schema = dict(body, schema=99)
    return {
        "random bytes": (os.urandom(64) + b"\xc1", "not_msgpack"),
        "wrong schema": (msgpack.packb(wrong_schema, use_bin_type=True), "schema"),
        "truncated": (good[:-7], "not_msgpack"),
        "huge declared shape": (msgpack.packb(huge, use_bin_type=True), "too_large"),
        "another type": (encode(drop_event()), "type"),
        "another mission": (encode(plan_intent(mission="other")), "value"),
        "empty": (b"", "not_msgpack"),
    }


def test_bad_payloads_are_counted_and_dropped(
    pair: tuple[MemoryTransport, MemoryTransport], caplog: pytest.LogCaptureFixture
) -> None:
    ground, uav = pair
    inbox = Inbox()
    ground.subscribe(agents_selector(M, "plan"), inbox)
    key = plan_key(M, "uav-1")
    bad = _bad_payloads()
    with caplog.at_level(logging.WARNING):
        for payload, _ in bad.values():
            uav.publish_raw(key, payload, reliable=True)
    good = plan_intent(seq=100)
    uav.publish_reliable(key, good)
    assert inbox.got == [(key, good)]  # the handler never saw a bad one
    by_reason = ground.stats.snapshot()["by_reason"]
    expected: dict[str, int] = {}
    for _, reason in bad.values():
        expected[reason] = expected.get(reason, 0) + 1
    assert by_reason == expected
    assert ground.stats.total == len(bad)
    # "accepted" counts payloads that decoded: the good one and the one of another
    # mission, which the key check drops afterwards
    assert ground.stats.accepted == 2
    assert "dropped a message" in caplog.text


def test_keys_outside_the_key_space_are_counted(
    pair: tuple[MemoryTransport, MemoryTransport],
) -> None:
    ground, uav = pair
    inbox = Inbox()
    ground.subscribe(f"swarm/{M}/**", inbox)
    uav.publish_raw(f"swarm/{M}/agent/uav-1/nonsense", encode(drop_event()))
    uav.publish_raw(alive_key(M, "agent", "uav-1"), b"")
    assert inbox.got == []
    assert ground.stats.count(reason="type") == 2


def test_handler_errors_are_logged_counted_and_survived(
    pair: tuple[MemoryTransport, MemoryTransport], caplog: pytest.LogCaptureFixture
) -> None:
    ground, uav = pair
    seen: list[int] = []

    def flaky(key: str, msg: Message) -> None:
        seen.append(msg.seq)
        if msg.seq % 2 == 0:
            raise RuntimeError(f"boom {msg.seq}")

    ground.subscribe(agents_selector(M, "drop"), flaky)
    with caplog.at_level(logging.ERROR):
        for m in drops(4):
            uav.publish_reliable(drop_key(M, "uav-1"), m)
    assert seen == [0, 1, 2, 3]
    assert ground.counters["handler_errors"] == 2 and ground.counters["delivered"] == 2
    assert "boom 0" in caplog.text


def test_duplicates_are_dropped_by_key_source_and_sequence(
    pair: tuple[MemoryTransport, MemoryTransport],
) -> None:
    ground, uav = pair
    inbox = Inbox()
    ground.subscribe(mission_selector(M), inbox)
    msg = drop_event(seq=5)
    uav.publish_reliable(drop_key(M, "uav-1"), msg)
    uav.publish_reliable(drop_key(M, "uav-1"), msg)
    # the same (src, seq) on another key is another message
    uav.publish_reliable(plan_key(M, "uav-1"), plan_intent(seq=5))
    assert [type(m) for _, m in inbox.got] == [DropEvent, PlanIntent]
    assert ground.counters["duplicates"] == 1


def test_late_reliable_subscriber_gets_the_history(
    pair: tuple[MemoryTransport, MemoryTransport],
) -> None:
    ground, uav = pair
    for m in drops(5):
        uav.publish_reliable(drop_key(M, "uav-1"), m)
    uav.publish(state_key(M, "uav-1"), agent_state())  # best effort: not kept
    late, plain = Inbox(), Inbox()
    ground.subscribe(mission_selector(M), late)
    ground.subscribe(mission_selector(M), plain, reliable=False)
    assert late.seqs == [0, 1, 2, 3, 4]
    assert plain.got == []
    uav.publish_reliable(drop_key(M, "uav-1"), drop_event(seq=5, drop_id="uav-1-5"))
    assert late.seqs == [0, 1, 2, 3, 4, 5] and plain.seqs == [5]


def test_history_is_bounded() -> None:
    bus = MemoryBus(history=3)
    uav = bus.transport("uav-1", mission=M)
    for m in drops(10):
        uav.publish_reliable(drop_key(M, "uav-1"), m)
    inbox = Inbox()
    bus.transport("ground", mission=M, role="ground").subscribe(mission_selector(M), inbox)
    assert inbox.seqs == [7, 8, 9]


def test_disconnect_loses_state_and_reconnect_recovers_events(
    bus: MemoryBus, pair: tuple[MemoryTransport, MemoryTransport]
) -> None:
    ground, uav = pair
    events, states = Inbox(), Inbox()
    ground.subscribe(agents_selector(M, "drop"), events)
    ground.subscribe(agents_selector(M, "state"), states, reliable=False)
    uav.publish_reliable(drop_key(M, "uav-1"), drops(1)[0])
    bus.disconnect("uav-1")
    assert ground.link_state("uav-1") == "lost" and uav.link_state("ground") == "lost"
    for m in drops(3, start=1):
        uav.publish_reliable(drop_key(M, "uav-1"), m)
    uav.publish(state_key(M, "uav-1"), agent_state(seq=50))
    assert events.seqs == [0] and states.got == []
    bus.reconnect("uav-1")
    assert events.seqs == [0, 1, 2, 3]  # recovered once each, no duplicates
    assert states.got == []  # best effort stays lost
    assert ground.link_state("uav-1") == "direct"


def test_link_states(bus: MemoryBus, pair: tuple[MemoryTransport, MemoryTransport]) -> None:
    ground, uav = pair
    assert ground.link_state("uav-1") == "direct"
    assert ground.link_state("nobody") == "lost"
    bus.set_link("ground", "uav-1", "relayed")
    assert ground.link_state("uav-1") == uav.link_state("ground") == "relayed"
    bus.set_link("ground", "uav-1", None)
    assert ground.link_state("uav-1") == "direct"
    with pytest.raises(ValueError, match="state"):
        bus.set_link("ground", "uav-1", "gone")  # type: ignore[arg-type]
    uav.close()
    assert ground.link_state("uav-1") == "lost"
    assert bus.nodes == ["ground"]


def test_a_lost_link_cuts_delivery(
    bus: MemoryBus, pair: tuple[MemoryTransport, MemoryTransport]
) -> None:
    ground, uav = pair
    inbox = Inbox()
    ground.subscribe(mission_selector(M), inbox)
    bus.set_link("ground", "uav-1", "lost")
    uav.publish_reliable(drop_key(M, "uav-1"), drop_event())
    assert inbox.got == []


def test_publishing_checks_the_key_and_message(
    pair: tuple[MemoryTransport, MemoryTransport],
) -> None:
    _, uav = pair
    with pytest.raises(MessageError, match="cannot be sent on"):
        uav.publish(drop_key(M, "uav-1"), agent_state())
    with pytest.raises(MessageError, match="mission"):
        uav.publish(state_key("other", "uav-1"), agent_state())
    with pytest.raises(KeyExprError, match="liveliness"):
        uav.publish(alive_key(M, "agent", "uav-1"), agent_state())
    with pytest.raises(KeyExprError):
        uav.publish(f"swarm/{M}/agent/*/state", agent_state())


def test_payloads_over_the_link_size_are_refused() -> None:
    bus = MemoryBus(max_bytes=1000)
    uav = bus.transport("uav-1", mission=M)
    with pytest.raises(BusError, match="over the largest message"):
        uav.publish_reliable(estimate_key(M), FACTORIES[FloodEstimate]())


def test_close_is_idempotent_and_final(pair: tuple[MemoryTransport, MemoryTransport]) -> None:
    ground, uav = pair
    inbox = Inbox()
    sub = ground.subscribe(mission_selector(M), inbox)
    sub.close()
    sub.close()
    uav.publish_reliable(drop_key(M, "uav-1"), drop_event())
    assert inbox.got == []
    with uav:
        pass
    uav.close()
    assert uav.closed
    with pytest.raises(BusError, match="closed"):
        uav.publish(state_key(M, "uav-1"), agent_state())
    with pytest.raises(BusError, match="closed"):
        uav.subscribe(mission_selector(M), inbox)


def test_node_ids_are_unique_and_valid(bus: MemoryBus) -> None:
    bus.transport("uav-1", mission=M)
    with pytest.raises(BusError, match="already"):
        bus.transport("uav-1", mission=M)
    with pytest.raises(KeyExprError):
        bus.transport("uav/2", mission=M)


# ----------------------------------------------------------------------------- database transfer


def test_database_round_trip_through_a_queryable(
    pair: tuple[MemoryTransport, MemoryTransport],
) -> None:
    ground, uav = pair
    data = os.urandom(10_000)
    announce, chunks = database_chunks(
        data, src="ground", mission=M, version=3, seq=SequenceCounter(0), chunk_size=4096
    )
    assert announce.n_chunks == 3 and [len(c.data) for c in chunks] == [4096, 4096, 1808]
    assert announce.sha256 == hashlib.sha256(data).hexdigest() and announce.seq == 0
    assert [c.seq for c in chunks] == [1, 2, 3]
    serve_database(ground, chunks)
    assert fetch_database(uav, announce) == data
    every = uav.query(chunks_selector(M, announce.sha256))
    assert sorted(m.index for _, m in every if isinstance(m, DatabaseChunk)) == [0, 1, 2]
    one = uav.query(chunk_key(M, announce.sha256, 1))
    assert [k for k, _ in one] == [chunk_key(M, announce.sha256, 1)]


def test_missing_chunks_raise(pair: tuple[MemoryTransport, MemoryTransport]) -> None:
    ground, uav = pair
    announce, chunks = database_chunks(
        b"x" * 100, src="ground", mission=M, version=1, seq=SequenceCounter(0), chunk_size=40
    )
    serve_database(ground, chunks[:2])
    with pytest.raises(BusError, match="1 of 3 chunks missing"):
        fetch_database(uav, announce, timeout=0.1, retries=1)


def test_failing_queryable_is_counted(
    pair: tuple[MemoryTransport, MemoryTransport], caplog: pytest.LogCaptureFixture
) -> None:
    ground, uav = pair

    def broken(asked: str, request: Message | None) -> list[tuple[str, Message]]:
        raise RuntimeError("disk gone")

    def outside(asked: str, request: Message | None) -> list[tuple[str, Message]]:
        return [(drop_key(M, "uav-9"), drop_event())]  # not what was asked

    ground.declare_queryable(f"swarm/{M}/ground/pce/**", broken)
    ground.declare_queryable(f"swarm/{M}/ground/pce/**", outside)
    with caplog.at_level(logging.ERROR):
        assert uav.query(chunks_selector(M, SHA)) == []
    assert ground.counters["query_errors"] == 1
    assert "disk gone" in caplog.text


def test_a_refusal_reaches_the_querier_in_one_line(
    pair: tuple[MemoryTransport, MemoryTransport], caplog: pytest.LogCaptureFixture
) -> None:
    ground, uav = pair

    def refuse(asked: str, request: Message | None) -> list[tuple[str, Message]]:
        raise InputError("window starts before the drop")

    ground.declare_queryable(f"swarm/{M}/ground/pce/**", refuse)
    errors: list[str] = []
    with caplog.at_level(logging.WARNING):
        assert uav.query(chunks_selector(M, SHA), errors=errors) == []
    assert errors == ["InputError: window starts before the drop"]
    assert "Traceback" not in caplog.text and "refused" in caplog.text


@pytest.mark.parametrize("chunk_size", [0, 5 << 20])
def test_database_chunks_checks(chunk_size: int) -> None:
    with pytest.raises(ValueError, match="chunk_size"):
        database_chunks(
            b"abc", src="g", mission=M, version=1, seq=SequenceCounter(0), chunk_size=chunk_size
        )
    with pytest.raises(ValueError, match="empty"):
        database_chunks(b"", src="g", mission=M, version=1, seq=SequenceCounter(0))


# ----------------------------------------------------------------------------- small parts


def test_sequence_counter_is_increasing_across_threads() -> None:
    seq = SequenceCounter(10)
    out: list[int] = []
    lock = threading.Lock()

    def take() -> None:
        mine = [seq() for _ in range(1000)]
        with lock:
            out.extend(mine)

    threads = [threading.Thread(target=take) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(out) == list(range(10, 4010))
    assert SequenceCounter()() > SequenceCounter(0)() + 1_600_000_000 * 10**6  # unix us
    with pytest.raises(ValueError):
        SequenceCounter(-1)


def test_counters() -> None:
    c = BusCounters()
    c.add("duplicates")
    c.add("missed", 3)
    snap = c.snapshot()
    assert set(snap) == set(COUNTERS) and snap["duplicates"] == 1 and c["missed"] == 3
    with pytest.raises(KeyError, match="unknown counter"):
        c.add("nope")


def test_reentrant_handlers(pair: tuple[MemoryTransport, MemoryTransport]) -> None:
    """A handler may publish (the ground acknowledging a drop)."""
    ground, uav = pair
    acks = Inbox()
    uav.subscribe(ack_key(M, "uav-1"), acks)

    def on_drop(key: str, msg: Message) -> None:
        assert isinstance(msg, DropEvent)
        ack = Ack(
            src="ground",
            seq=msg.seq,
            time=1.0,
            mission=M,
            agent=msg.agent,
            kind="drop",
            ids=(msg.drop_id,),
        )
        ground.publish_reliable(ack_key(M, msg.agent), ack)

    ground.subscribe(agents_selector(M, "drop"), on_drop)
    uav.publish_reliable(drop_key(M, "uav-1"), drop_event(drop_id="uav-1-7"))
    assert [m.ids for _, m in acks.got if isinstance(m, Ack)] == [("uav-1-7",)]
