"""Tests of :meth:`BusNode.reopen` and of the link monitor's dead-route signals (real Zenoh, loopback).

A node re-opens its session as a workaround for Zenoh routing bugs that leave
a link up but dead (docs/zenoh-bugs.md): everything it declared must be there
again on the new session, its handlers must keep working without seeing a
message twice, and its peers must follow its new Zenoh id.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator

import pytest

from swarm.bus.config import BusConfig, open_session, zenoh_id
from swarm.bus.keys import ack_key, alive_key, drop_key
from swarm.bus.node import BusError, BusNode
from swarm.messages import Ack, DropEvent, Message
from tests.integration.test_faults import free_ports, loopback
from tests.unit.test_messages import ack, drop_event

M = "reopen"
WAIT = 10.0


class Got:
    """Messages a handler received, with a wait."""

    def __init__(self) -> None:
        self.items: list[Message] = []
        self._cond = threading.Condition()

    def __call__(self, key: str, msg: Message) -> None:
        with self._cond:
            self.items.append(msg)
            self._cond.notify_all()

    def wait(self, n: int) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: len(self.items) >= n, WAIT)


@pytest.fixture
def pair() -> Iterator[tuple[BusNode, BusNode]]:
    """A ground listening on a port and an agent connected to it, each seeing the other."""
    (port,) = free_ports(1)
    g = BusNode(BusConfig(listen=[loopback(port)]), mission=M, node_id="ground", role="ground")
    a = BusNode(BusConfig(connect=[loopback(port)]), mission=M, node_id="uav1", role="agent")
    try:
        assert a.links.wait_for("ground", "direct", timeout=WAIT)
        assert g.links.wait_for("uav1", "direct", timeout=WAIT)
        yield g, a
    finally:
        a.close()
        g.close()


def _drop(i: int) -> DropEvent:
    return drop_event(mission=M, seq=i, drop_id=f"uav1-d{i}", agent="uav1", src="uav1")


def _ack(i: int) -> Ack:
    return ack(mission=M, seq=i, agent="uav1", src="ground", ids=(f"uav1-d{i}",))


def test_a_reopened_agent_is_heard_and_hears_with_a_new_zenoh_id(
    pair: tuple[BusNode, BusNode], caplog: pytest.LogCaptureFixture
) -> None:
    g, a = pair
    drops, acks = Got(), Got()
    g.subscribe(drop_key(M, "uav1"), drops)
    a.subscribe(ack_key(M, "uav1"), acks)
    assert a.wait_matching(drop_key(M, "uav1"), timeout=WAIT)
    a.publish_reliable(drop_key(M, "uav1"), _drop(1))
    g.publish_reliable(ack_key(M, "uav1"), _ack(1))
    assert drops.wait(1) and acks.wait(1)
    old = a.zid
    with caplog.at_level(logging.WARNING, logger="swarm.bus.node"):
        a.reopen("a test")
    assert a.zid != old and a.counters["reopens"] == 1
    assert [r.getMessage() for r in caplog.records if "re-opened" in r.getMessage()] == [
        f"bus node uav1: Zenoh session re-opened (zid {old} -> {a.zid}): a test"
    ]
    # the ground follows the new id (from the new token); the old token is gone, the role stays
    assert g.links.wait_for("uav1", "direct", timeout=WAIT)
    assert g.links.roles("uav1") == {"agent"}
    assert a.links.wait_for("ground", "direct", timeout=WAIT)
    # both directions work again, on the handles made before the re-open
    a.publish_reliable(drop_key(M, "uav1"), _drop(2))
    g.publish_reliable(ack_key(M, "uav1"), _ack(2))
    assert drops.wait(2) and acks.wait(2)
    time.sleep(0.5)  # what the caches send again is dropped as duplicates, never handed twice
    assert [m.seq for m in drops.items] == [1, 2]
    assert [m.seq for m in acks.items] == [1, 2]
    assert a.deaf_s("ground") == 0.0 and a.unheard_s() == 0.0


def test_a_listening_node_reopens_on_its_port(pair: tuple[BusNode, BusNode]) -> None:
    g, a = pair
    drops = Got()
    g.subscribe(drop_key(M, "uav1"), drops)
    g.reopen("a test of the listening side")
    # the agent reconnects to the same port (its connect retry) and learns the new id
    assert a.links.wait_for("ground", "direct", timeout=WAIT)
    assert a.links.wait_alive("ground", timeout=WAIT)
    assert a.wait_matching(drop_key(M, "uav1"), timeout=WAIT)
    a.publish_reliable(drop_key(M, "uav1"), _drop(7))
    assert drops.wait(1), drops.items
    assert g.counters["reopens"] == 1 and a.counters["reopens"] == 0


def test_reopen_refuses_a_closed_node(pair: tuple[BusNode, BusNode]) -> None:
    _, a = pair
    a.close()
    with pytest.raises(BusError, match="closed"):
        a.reopen("too late")


def test_a_link_without_the_peers_token_is_deaf_and_a_router_without_one_unheard() -> None:
    """A raw router session stands for a ground whose declarations stop reaching the agent."""
    (port,) = free_ports(1)
    zid = zenoh_id(M, "ground", "f00d")
    raw = open_session(BusConfig(listen=[loopback(port)]), zid=zid)
    a = BusNode(BusConfig(connect=[loopback(port)]), mission=M, node_id="uav1", role="agent")
    try:
        # no token yet: a router's link with nothing behind it; the ground's id is not known
        deadline = time.monotonic() + WAIT
        while a.unheard_s() < 0.3:
            assert time.monotonic() < deadline, "no transport to the raw router"
            time.sleep(0.05)
        assert a.deaf_s("ground") == 0.0 and a.link_state("ground") == "lost"
        token = raw.liveliness().declare_token(alive_key(M, "ground", "ground", zid))
        assert a.links.wait_for("ground", "direct", timeout=WAIT)
        assert a.deaf_s("ground") == 0.0 and a.unheard_s() == 0.0
        # the token goes while the link stays up: deaf from then on
        time.sleep(0.5)
        token.undeclare()
        t_gone = time.monotonic()
        deadline = time.monotonic() + WAIT
        while a.deaf_s("ground") < 0.3:
            assert time.monotonic() < deadline, "never deaf"
            time.sleep(0.05)
        assert a.deaf_s("ground") <= time.monotonic() - t_gone + 0.05  # not since the link opened
        assert a.link_state("ground") == "direct"  # what the link state alone says
        assert a.unheard_s() >= 0.3
    finally:
        a.close()
        raw.close()


def test_an_agent_that_joins_as_another_leaves_is_unheard_until_it_reopens() -> None:
    """docs/zenoh-bugs.md, bug 2: a router that connects right after another router closed its
    session to the ground may get none of the ground's declarations. When it happens here, the
    new agent sees a router's link with no token behind it and no ground, and a re-open (0.5 s
    out of the window) fixes it; when Zenoh gets it right, the agent simply sees the ground."""
    (port,) = free_ports(1)
    g = BusNode(BusConfig(listen=[loopback(port)]), mission=M, node_id="ground", role="ground")
    c: BusNode | None = None
    try:
        d = BusNode(BusConfig(connect=[loopback(port)]), mission=M, node_id="uav9", role="agent")
        assert d.links.wait_alive("ground", timeout=WAIT)
        d.close()
        c = BusNode(BusConfig(connect=[loopback(port)]), mission=M, node_id="uav1", role="agent")
        deaf = not c.links.wait_alive("ground", timeout=3.0)
        print(f"the new agent {'got none of' if deaf else 'got'} the ground's declarations")
        if deaf:
            assert c.link_state("ground") == "lost" and c.unheard_s() > 1.0
            c.reopen("the ground's declarations never came")
            assert c.links.wait_alive("ground", timeout=WAIT)
        assert c.links.wait_for("ground", "direct", timeout=WAIT)
        drops = Got()
        g.subscribe(drop_key(M, "uav1"), drops)
        assert c.wait_matching(drop_key(M, "uav1"), timeout=WAIT)
        c.publish_reliable(drop_key(M, "uav1"), _drop(3))
        assert drops.wait(1)
    finally:
        if c is not None:
            c.close()
        g.close()
