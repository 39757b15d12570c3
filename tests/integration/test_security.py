"""Security over real Zenoh sessions on loopback: mutual TLS, access control, signatures.

Every node's keys come from ``swarm keys init`` (:func:`swarm.security.init_keys`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from swarm.bus.config import BusConfig, BusConfigError
from swarm.bus.keys import ack_key, agents_selector, estimate_key, state_key
from swarm.bus.node import BusNode
from swarm.messages import Ack, AgentState, Message
from swarm.security import init_keys
from tests.integration.test_faults import free_ports

M = "sec"
NODES = {"ground": "ground", "uav1": "agent", "uav2": "agent", "world": "world"}


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("keys") / "mission"
    init_keys(root, M, NODES)
    return root


@pytest.fixture(scope="module")
def other_ca(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("keys") / "other"
    init_keys(root, M, NODES)  # the same names, another CA and other signing keys
    return root


def wait(cond: Callable[[], bool], timeout: float = 5.0) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


def state(agent: str, src: str | None = None, t: float | None = None, seq: int = 1) -> AgentState:
    return AgentState(
        src=src or agent, seq=seq, time=time.time() if t is None else t, mission=M, agent=agent,
        x_m=10.0, y_m=20.0, alt_m=50.0, vx_mps=1.0, vy_mps=0.0, battery=0.8, mode="transit",
        link="direct", estimate_version=0, queue_depth=0, plan_step=0,
    )  # fmt: skip


def ack(seq: int = 1) -> Ack:
    return Ack(src="ground", seq=seq, time=time.time(), mission=M, agent="uav1", kind="drop",
               ids=("uav1-d0",))  # fmt: skip


class Mission:
    """Secured nodes on loopback; the ground listens, the others connect as told."""

    def __init__(self, keys: Path) -> None:
        self.keys = keys
        self.nodes: list[BusNode] = []
        self.ports = dict(zip(("ground", "uav2"), free_ports(2), strict=True))

    def ep(self, node: str) -> str:
        return f"tls/127.0.0.1:{self.ports[node]}"

    def node(self, node: str, role: str, *, listen: bool = False, connect: tuple[str, ...] = (),
             keys: Path | None = None, window_s: float | None = None) -> BusNode:  # fmt: skip
        cfg = BusConfig.from_args(
            [self.ep(node)] if listen else [], [self.ep(c) for c in connect],
            (keys or self.keys) / node / "bus.json5",
        )  # fmt: skip
        if window_s is not None:
            cfg = BusConfig(
                listen=cfg.listen, connect=cfg.connect, tls=cfg.tls,
                signing={**(cfg.signing or {}), "window_s": window_s},
            )  # fmt: skip
        n = BusNode(cfg, mission=M, node_id=node, role=role)
        self.nodes.append(n)
        return n

    def close(self) -> None:
        for n in reversed(self.nodes):
            n.close()


@pytest.fixture
def mission(keys: Path) -> Iterator[Mission]:
    m = Mission(keys)
    yield m
    m.close()


def inbox(node: BusNode, selector: str, reliable: bool = True) -> list[Message]:
    got: list[Message] = []
    node.subscribe(selector, lambda k, msg: got.append(msg), reliable=reliable)
    return got


def raw_session(keys: Path | None, node: str, endpoint: str) -> zenoh.Session:
    """A plain Zenoh session (no BusNode, no signing), with ``node``'s certificate or none."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    if keys is not None:
        tls = "transport/link/tls"
        conf.insert_json5(f"{tls}/root_ca_certificate", json.dumps(str(keys / "ca.pem")))
        for side in ("listen", "connect"):
            conf.insert_json5(f"{tls}/{side}_certificate", json.dumps(str(keys / node / "tls.pem")))
            conf.insert_json5(f"{tls}/{side}_private_key", json.dumps(str(keys / node / "tls.key")))
        conf.insert_json5(f"{tls}/enable_mtls", "true")
        conf.insert_json5(f"{tls}/verify_name_on_connect", "false")
    return zenoh.open(conf)


def test_secured_nodes_talk_and_the_config_names_bad_files(mission: Mission, keys: Path) -> None:
    g = mission.node("ground", "ground", listen=True)
    got = inbox(g, agents_selector(M, "state"), reliable=False)
    a = mission.node("uav1", "agent", connect=("ground",))
    assert wait(lambda: a.link_state("ground") == "direct")
    assert wait(lambda: (a.publish(state_key(M, "uav1"), state("uav1")), bool(got))[1])
    assert g.stats.total == 0
    # a plain endpoint with TLS on, a missing file, another node's settings: one line each
    with pytest.raises(BusConfigError, match="every endpoint must be tls"):
        BusConfig.from_args(["tcp/127.0.0.1:1"], [], keys / "uav1" / "bus.json5")
    with pytest.raises(BusConfigError, match=r"tls.cert: .* is not a file"):
        BusConfig(tls={"ca": str(keys / "ca.pem"), "cert": "/nope.pem", "key": "/nope.key"})
    cfg = BusConfig.from_args([], [mission.ep("ground")], keys / "uav1" / "bus.json5")
    with pytest.raises(BusConfigError, match="is not uav2's key in the roster"):
        BusNode(cfg, mission=M, node_id="uav2", role="agent")
    with pytest.raises(BusConfigError, match="has the role agent in the roster, not ground"):
        BusNode(cfg, mission=M, node_id="uav1", role="ground")


def test_no_certificate_or_another_ca_cannot_join(
    mission: Mission, keys: Path, other_ca: Path
) -> None:
    g = mission.node("ground", "ground", listen=True)
    got = inbox(g, agents_selector(M, "state"), reliable=False)
    bare = raw_session(None, "uav1", mission.ep("ground"))  # TLS without a client certificate
    stranger = raw_session(other_ca, "uav1", mission.ep("ground"))  # a certificate of another CA
    try:
        time.sleep(1.5)
        for s in (bare, stranger):
            assert list(s.info.routers_zid()) == []  # the ground refused the link
            s.put(state_key(M, "uav1"), b"hello")
        # a whole BusNode with the other CA's keys: no link either
        impostor = mission.node("uav1", "agent", connect=("ground",), keys=other_ca)
        time.sleep(1.5)
        impostor.publish(state_key(M, "uav1"), state("uav1"))
        time.sleep(0.5)
        assert impostor.link_state("ground") == "lost"
        assert got == [] and g.stats.total == 0
    finally:
        bare.close()
        stranger.close()


def test_a_valid_certificate_cannot_write_keys_its_role_does_not_own(mission: Mission) -> None:
    g = mission.node("ground", "ground", listen=True)
    acks = inbox(g, ack_key(M, "uav1"))
    ests = inbox(g, estimate_key(M))
    states = inbox(g, agents_selector(M, "state"), reliable=False)
    u2 = mission.node("uav2", "agent", connect=("ground",))
    u2_acks = inbox(u2, ack_key(M, "uav1"))
    assert wait(lambda: u2.link_state("ground") == "direct")
    # uav1's certificate on a raw session (no signature at all): the ground's access control
    # keeps ground keys from it, so neither the ground nor uav2 behind it ever sees these
    s = raw_session(mission.keys, "uav1", mission.ep("ground"))
    try:
        assert wait(lambda: list(s.info.routers_zid()) != [])
        for _ in range(5):
            s.put(ack_key(M, "uav1"), b"forged ack")
            s.put(estimate_key(M), b"forged estimate")
            time.sleep(0.1)
        time.sleep(0.5)
        assert acks == [] and ests == [] and u2_acks == []
        assert g.stats.total == 0 and u2.stats.total == 0  # never reached a decoder
    finally:
        s.close()
    # uav1 as a full node, signing properly, writing uav2's state and a ground ack
    u1 = mission.node("uav1", "agent", connect=("ground",))
    assert wait(lambda: u1.link_state("ground") == "direct")
    for i in range(3):
        u1.publish(state_key(M, "uav2"), state("uav2", src="uav1", seq=10 + i))
        u1.publish(state_key(M, "uav1"), state("uav1", seq=20 + i))
        time.sleep(0.1)
    assert wait(lambda: g.stats.snapshot()["by_reason"].get("unauthorized", 0) >= 3)
    assert {m.agent for m in states} == {"uav1"}  # its own state passes, uav2's does not
    u1.publish_reliable(ack_key(M, "uav1"), ack())
    time.sleep(0.5)
    assert acks == [] and u2_acks == []


def test_a_relay_that_alters_ground_data_is_detected(mission: Mission) -> None:
    """G - uav2 - uav1: uav1 reaches the ground only through uav2, which re-publishes every
    ack it forwards with one byte changed. uav1 gets the true acks and drops the altered."""
    g = mission.node("ground", "ground", listen=True)
    relay = mission.node("uav2", "agent", listen=True, connect=("ground",))
    victim = mission.node("uav1", "agent", connect=("uav2",))
    got = inbox(victim, ack_key(M, "uav1"))
    assert wait(lambda: victim.link_state("ground") == "relayed", 8.0)
    tampered: list[bytes] = []

    def tamper(sample: zenoh.Sample) -> None:
        data = bytearray(sample.payload.to_bytes())
        if data.startswith(b"FSG1") and len(tampered) < 20:
            data[-1] ^= 0x01
            tampered.append(bytes(data))
            relay.session.put(str(sample.key_expr), bytes(data))

    relay.session.declare_subscriber(ack_key(M, "uav1"), tamper)
    time.sleep(0.5)
    for i in range(3):
        g.publish_reliable(ack_key(M, "uav1"), ack(seq=100 + i))
        time.sleep(0.2)
    assert wait(lambda: len(got) == 3 and len(tampered) >= 3)
    assert all(isinstance(m, Ack) and m.src == "ground" for m in got)
    assert wait(lambda: victim.stats.snapshot()["by_reason"].get("bad_signature", 0) >= 3)
    # the ground's access control kept the altered copies from the ground itself
    assert g.stats.total == 0


def test_replayed_messages_are_rejected(mission: Mission) -> None:
    g = mission.node("ground", "ground", listen=True, window_s=2.0)
    got = inbox(g, agents_selector(M, "state"), reliable=False)
    u1 = mission.node("uav1", "agent", connect=("ground",))
    captured: list[bytes] = []
    tap = raw_session(mission.keys, "uav2", mission.ep("ground"))
    try:
        tap.declare_subscriber(
            state_key(M, "uav1"), lambda s: captured.append(s.payload.to_bytes())
        )
        assert wait(lambda: u1.link_state("ground") == "direct")
        time.sleep(0.5)
        assert wait(
            lambda: (u1.publish(state_key(M, "uav1"), state("uav1", seq=7)), bool(captured))[1]
        )
        n = len(got)
        # at once: the same (source, sequence) again is a duplicate, dropped
        tap.put(state_key(M, "uav1"), captured[0])
        assert wait(lambda: g.counters["duplicates"] >= 1)
        # later, past the window: a replay, dropped and counted as such
        time.sleep(2.5)
        tap.put(state_key(M, "uav1"), captured[0])
        assert wait(lambda: g.stats.snapshot()["by_reason"].get("replayed", 0) == 1)
        # an old message signed anew is no better
        u1.publish(state_key(M, "uav1"), state("uav1", seq=8, t=time.time() - 60))
        assert wait(lambda: g.stats.snapshot()["by_reason"].get("replayed", 0) == 2)
        assert len(got) == n
    finally:
        tap.close()


def test_user_and_password_on_top_of_tls(mission: Mission, keys: Path, tmp_path: Path) -> None:
    """Zenoh's user/password authentication, set through ``extra``, as docs/security.md shows."""
    users = tmp_path / "users.txt"
    users.write_text("uav1:s3cret-uav1\n")
    base = BusConfig.from_file(keys / "ground" / "bus.json5")
    auth = {"transport/auth/usrpwd/dictionary_file": str(users)}
    g_cfg = BusConfig(listen=[mission.ep("ground")], tls=base.tls, signing=base.signing,
                      extra={**auth, "transport/auth/usrpwd/user": "ground",
                             "transport/auth/usrpwd/password": "unused"})  # fmt: skip
    g = BusNode(g_cfg, mission=M, node_id="ground", role="ground")
    mission.nodes.append(g)
    got = inbox(g, agents_selector(M, "state"), reliable=False)

    def agent(password: str) -> BusNode:
        b = BusConfig.from_file(keys / "uav1" / "bus.json5")
        cfg = BusConfig(connect=[mission.ep("ground")], tls=b.tls, signing=b.signing,
                        extra={"transport/auth/usrpwd/user": "uav1",
                               "transport/auth/usrpwd/password": password})  # fmt: skip
        n = BusNode(cfg, mission=M, node_id="uav1", role="agent")
        mission.nodes.append(n)
        return n

    wrong = agent("guess")
    time.sleep(1.5)
    assert wrong.link_state("ground") == "lost"
    wrong.close()
    right = agent("s3cret-uav1")
    assert wait(lambda: right.link_state("ground") == "direct")
    assert wait(lambda: (right.publish(state_key(M, "uav1"), state("uav1")), bool(got))[1])
