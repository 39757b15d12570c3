"""The bus over ``quic/`` links: real Zenoh sessions on loopback, the mission's keys.

QUIC runs TLS 1.3 inside; the nodes use the certificates of ``swarm keys init``
(:func:`swarm.security.init_keys`) and each node's ``bus.json5`` as written, with
``quic/`` endpoints instead of ``tls/``. The agent of the reliable test is this module
run as a script (``python -m tests.integration.test_bus_quic agent ...``), in its own
process group; the security checks of tests/integration/test_security.py are rerun
with every link on ``quic/``.
"""

from __future__ import annotations

import socket
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from swarm.bus.config import BusConfig, BusConfigError, open_session
from swarm.bus.keys import agents_selector, drop_key
from swarm.bus.node import BusNode
from swarm.messages import DropEvent
from swarm.security import init_keys
from tests.integration.test_bus_loopback import (
    WAIT,
    WARM_UP,
    Child,
    Collector,
    counted,
    warm_up_child,
)
from tests.integration.test_security import NODES as SEC_NODES
from tests.integration.test_security import M as SEC_MISSION
from tests.integration.test_security import Mission
from tests.integration.test_security import (
    test_a_valid_certificate_cannot_write_keys_its_role_does_not_own as _access_control_holds,
)
from tests.integration.test_security import (
    test_no_certificate_or_another_ca_cannot_join as _strangers_get_no_link,
)

M = "quic"
NODES = {"ground": "ground", "uav-1": "agent"}
N = 300


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def quic(port: int) -> str:
    return f"quic/127.0.0.1:{port}"


def drop(i: int) -> DropEvent:
    t = time.time()
    return DropEvent(
        src="uav-1", seq=i, time=t, mission=M, drop_id=f"uav-1-{i}", drifter_id=f"d-{i}",
        agent="uav-1", step=2, x_m=10.0, y_m=20.0, cell=(3, 4), dropped_at=t,
    )  # fmt: skip


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("keys") / "quic"
    init_keys(root, M, NODES)
    return root


def test_reliable_events_cross_a_quic_link_once_and_in_order(keys: Path) -> None:
    port = free_udp_port()
    cfg = BusConfig.from_args([quic(port)], [], keys / "ground" / "bus.json5", environ={})
    assert cfg.secure  # mutual TLS (inside QUIC) and signed payloads
    got = Collector()
    with BusNode(cfg, mission=M, node_id="ground", role="ground", announce=False) as ground:
        ground.subscribe(agents_selector(M, "drop"), got)
        ground.announce()
        with agent(keys, port) as uav:
            warm_up_child(uav, got)  # a stream's first sample may be lost (docs/bus.md)
            assert uav.line() == {"sent": N}
            assert got.wait(lambda g: len(counted(g)) >= N), (len(counted(got.got)), uav.stderr)
            assert ground.link_state("uav-1") == "direct"
        seqs = [m.seq for m in counted(got.got)]
        assert seqs == list(range(N))  # once each, in order
        assert ground.counters["missed"] == 0 and ground.stats.total == 0


@contextmanager
def agent(keys: Path, port: int) -> Iterator[Child]:
    """This module's agent in its own process group, stopped (then killed) at the end."""
    uav = Child("agent", str(keys), str(port), module="tests.integration.test_bus_quic")
    try:
        yield uav
    finally:
        uav.stop()


def test_a_quic_port_in_use_is_a_clear_error(keys: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        ep = quic(busy.getsockname()[1])
        cfg = BusConfig.from_args([ep], [], keys / "ground" / "bus.json5", environ={})
        with pytest.raises(BusConfigError) as info:
            open_session(cfg)
    assert str(info.value) == f"cannot listen on {ep}: address already in use"


class QuicMission(Mission):
    """test_security's mission with every link on quic/ (UDP ports)."""

    def __init__(self, keys: Path) -> None:
        super().__init__(keys)
        self.ports = {"ground": free_udp_port(), "uav2": free_udp_port()}

    def ep(self, node: str) -> str:
        return quic(self.ports[node])


@pytest.fixture(scope="module")
def sec_keys(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("keys")
    init_keys(root / "mission", SEC_MISSION, SEC_NODES)
    init_keys(root / "other", SEC_MISSION, SEC_NODES)  # the same names, another CA
    return root / "mission", root / "other"


@pytest.fixture
def quic_mission(sec_keys: tuple[Path, Path]) -> Iterator[QuicMission]:
    m = QuicMission(sec_keys[0])
    yield m
    m.close()


def test_the_access_control_holds_on_quic_links(quic_mission: QuicMission) -> None:
    _access_control_holds(quic_mission)


def test_no_certificate_or_another_ca_gets_no_quic_link(
    quic_mission: QuicMission, sec_keys: tuple[Path, Path]
) -> None:
    _strangers_get_no_link(quic_mission, *sec_keys)


# ----------------------------------------------------------------------------- the agent


def _agent(keys: Path, port: int) -> int:
    cfg = BusConfig.from_args([], [quic(port)], keys / "uav-1" / "bus.json5", environ={})
    with BusNode(cfg, mission=M, node_id="uav-1", role="agent") as node:
        if not node.links.wait_alive("ground", timeout=WAIT):
            raise SystemExit("the ground station never appeared")
        key = drop_key(M, "uav-1")
        for i in range(40):  # warm-up events until the test says "go"
            node.publish_reliable(key, drop(WARM_UP + i))
            if sys.stdin.readline().strip() == "go":
                break
        for i in range(N):
            node.publish_reliable(key, drop(i))
        print(f'{{"sent": {N}}}', flush=True)
        sys.stdin.read()  # hold the publisher's cache until the test is done
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["agent"]:
        sys.exit(_agent(Path(sys.argv[2]), int(sys.argv[3])))
    raise SystemExit(f"unknown role {sys.argv[1:]!r}")
