"""Tests of the agent's uplink watchdog (:mod:`agents.watchdog`), on a fake bus node and clocks."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.outbox import Outbox
from agents.watchdog import UplinkWatchdog
from swarm.bus.memory import MemoryBus


class FakeNode:
    """What the watchdog reads of a :class:`BusNode`, set by the test."""

    def __init__(self) -> None:
        self.state = "direct"
        self.deaf = 0.0
        self.unheard = 0.0
        self.reasons: list[str] = []

    def link_state(self, peer: str) -> str:
        assert peer == "ground"
        return self.state

    def deaf_s(self, peer: str) -> float:
        return self.deaf

    def unheard_s(self) -> float:
        return self.unheard

    def reopen(self, reason: str) -> None:
        self.reasons.append(reason)


class Clock:
    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def setup(tmp_path: Path) -> tuple[UplinkWatchdog, FakeNode, Outbox, Clock]:
    clock = Clock()
    outbox = Outbox(tmp_path / "outbox.sqlite", owner="uav1", clock=clock)
    node = FakeNode()
    dog = UplinkWatchdog(node, outbox, "ground", clock=clock, wall=clock)  # type: ignore[arg-type]
    return dog, node, outbox, clock


def _step(dog: UplinkWatchdog, clock: Clock, s: float = 0.5) -> str | None:
    clock.t += s
    return dog.check()


def test_a_deaf_link_is_reopened_once_and_every_event_resent(
    setup: tuple[UplinkWatchdog, FakeNode, Outbox, Clock],
) -> None:
    dog, node, outbox, clock = setup
    outbox.put("uav1-m1", "measurement", b"x")
    outbox.mark_sent(["uav1-m1"], clock.t)
    assert outbox.due(clock.t) == []  # backing off
    node.deaf = 0.9
    assert _step(dog, clock) is None
    node.deaf = 1.1
    reason = _step(dog, clock)
    assert reason is not None and "without its declarations" in reason
    assert node.reasons == [reason] and [r for _, r in dog.reopens] == [reason]
    assert [i.msg_id for i in outbox.due(clock.t)] == ["uav1-m1"]  # due at once
    outbox.mark_sent(["uav1-m1"], clock.t)  # sent: backing off (2 s)...
    assert _step(dog, clock) is None and outbox.due(clock.t) == []
    assert _step(dog, clock) is None  # ...but due again 1 s after the re-open
    assert [i.msg_id for i in outbox.due(clock.t)] == ["uav1-m1"]
    # still deaf: not again before min_interval_s
    for _ in range(17):
        assert _step(dog, clock) is None
    assert _step(dog, clock) is not None and len(node.reasons) == 2
    outbox.close()


def test_looks_at_most_every_period(setup: tuple[UplinkWatchdog, FakeNode, Outbox, Clock]) -> None:
    dog, node, outbox, clock = setup
    node.deaf = 5.0
    assert _step(dog, clock, 0.1) is not None
    node.reasons.clear()
    clock.t += 20.0  # past min_interval_s, but the next look is within the period
    dog._last_look = clock.t - 0.2  # as if it had looked 0.2 s ago
    assert dog.check() is None and node.reasons == []
    outbox.close()


def test_an_unheard_router_counts_only_while_the_ground_is_lost(
    setup: tuple[UplinkWatchdog, FakeNode, Outbox, Clock],
) -> None:
    dog, node, outbox, clock = setup
    node.unheard = 60.0  # e.g. a check node that connected without announcing
    assert _step(dog, clock) is None  # the ground is heard: someone else's business
    node.state = "lost"
    node.unheard = 14.0
    assert _step(dog, clock) is None
    node.unheard = 15.0
    reason = _step(dog, clock)
    assert reason is not None and "not reached" in reason
    outbox.close()


def test_silence_with_the_ground_heard_and_an_event_sent_again_and_again(
    setup: tuple[UplinkWatchdog, FakeNode, Outbox, Clock],
) -> None:
    dog, _node, outbox, clock = setup
    outbox.put("uav1-d1", "drop", b"x", at=clock.t)
    outbox.mark_sent(["uav1-d1"], clock.t)
    for _ in range(10):  # 5 s: sent twice, too early
        assert _step(dog, clock) is None
    outbox.mark_sent(["uav1-d1"], clock.t)
    for _ in range(5):
        assert _step(dog, clock) is None
    reason = _step(dog, clock)  # 8 s without an ack, the event 8 s old, 2 sends
    assert reason is not None and "uav1-d1" in reason and "2 sends" in reason
    outbox.close()


def test_acks_or_a_lost_ground_are_not_silence(
    setup: tuple[UplinkWatchdog, FakeNode, Outbox, Clock],
) -> None:
    dog, node, outbox, clock = setup
    outbox.put_many([("uav1-d1", "drop", b"x"), ("uav1-d2", "drop", b"y")], at=clock.t)
    outbox.mark_sent(["uav1-d1", "uav1-d2"], clock.t)
    outbox.mark_sent(["uav1-d1", "uav1-d2"], clock.t)
    for _ in range(12):
        assert _step(dog, clock) is None
    outbox.ack(["uav1-d2"])  # acks flow: the route works, uav1-d1 is the ground's business
    for _ in range(12):
        assert _step(dog, clock) is None
    node.state = "lost"
    for _ in range(40):  # 20 s unreachable: no ack can come
        assert _step(dog, clock) is None
    outbox.mark_sent(["uav1-d1"], clock.t)  # a re-send into the void: backing off
    assert outbox.due(clock.t) == []
    node.state = "relayed"
    assert _step(dog, clock) is None  # reached again: re-sent at once, silence counted anew
    assert [i.msg_id for i in outbox.due(clock.t)] == ["uav1-d1"]
    assert node.reasons == []
    outbox.close()


def test_over_a_bus_that_cannot_reopen_it_only_resends(tmp_path: Path) -> None:
    bus = MemoryBus()
    t = bus.transport("uav1", mission="m")
    clock = Clock()
    outbox = Outbox(tmp_path / "outbox.sqlite", owner="uav1", clock=clock)
    dog = UplinkWatchdog(t, outbox, "ground", clock=clock, wall=clock)
    outbox.put("uav1-m1", "measurement", b"x", at=clock.t)
    outbox.mark_sent(["uav1-m1"], clock.t)
    outbox.mark_sent(["uav1-m1"], clock.t)
    for _ in range(60):
        assert _step(dog, clock) is None
    assert dog.reopens == []
    outbox.close()
