"""Discovery on loopback: agents that know only the ground's endpoint link to each other.

Every agent connects to the ground and listens on a port of its own; with
``autoconnect`` (Zenoh's gossip scouting, router autoconnect) the ground's gossip tells
each the others' ports and they link directly. Secured by ``swarm keys init``'s keys:
a node of another CA learns nothing and links to nobody, whichever port it dials.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from swarm.bus.config import BusConfig
from swarm.bus.node import BusNode
from swarm.security import init_keys
from tests.integration.test_faults import free_ports

M = "disc"
AGENTS = ("uav1", "uav2", "uav3")
NODES = {"ground": "ground", **dict.fromkeys(AGENTS, "agent")}


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("keys")
    init_keys(base / "mission", M, NODES, days=1)
    init_keys(base / "other", M, NODES, days=1)  # the same names, another CA
    return base / "mission", base / "other"


def _wait(cond: Callable[[], bool], timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.1)
    return cond()


@pytest.fixture
def nodes() -> Iterator[list[BusNode]]:
    made: list[BusNode] = []
    yield made
    for n in reversed(made):
        n.close()


def _node(made: list[BusNode], keys: Path, node: str, listen: int | None, connect: int,
          *, autoconnect: bool = True) -> BusNode:  # fmt: skip
    cfg = BusConfig.from_args(
        [f"tls/127.0.0.1:{listen}"] if listen else [], [f"tls/127.0.0.1:{connect}"],
        keys / node / "bus.json5", environ={},
    )  # fmt: skip
    if autoconnect:
        cfg = BusConfig(listen=cfg.listen, connect=cfg.connect, tls=cfg.tls,
                        signing=cfg.signing, autoconnect=True)  # fmt: skip
    n = BusNode(cfg, mission=M, node_id=node, role=NODES[node])
    made.append(n)
    return n


def test_agents_that_know_only_the_ground_link_to_each_other(
    keys: tuple[Path, Path], nodes: list[BusNode]
) -> None:
    mission, _ = keys
    g_port, *ports = free_ports(1 + len(AGENTS))
    ground = BusNode(
        BusConfig.from_args([f"tls/127.0.0.1:{g_port}"], [], mission / "ground" / "bus.json5",
                            environ={}),
        mission=M, node_id="ground", role="ground",
    )  # fmt: skip
    nodes.append(ground)
    agents = {a: _node(nodes, mission, a, p, g_port) for a, p in zip(AGENTS, ports, strict=True)}
    t0 = time.monotonic()
    for a, node in agents.items():
        for b in AGENTS:
            if b != a:
                assert _wait(lambda n=node, b=b: n.link_state(b) == "direct"), (a, b)
    print(f"full mesh of {len(AGENTS)} agents in {time.monotonic() - t0:.2f} s")


def test_a_node_of_another_ca_links_to_nobody(
    keys: tuple[Path, Path], nodes: list[BusNode]
) -> None:
    mission, other = keys
    g_port, p1, p2 = free_ports(3)
    nodes.append(BusNode(
        BusConfig.from_args([f"tls/127.0.0.1:{g_port}"], [], mission / "ground" / "bus.json5",
                            environ={}),
        mission=M, node_id="ground", role="ground",
    ))  # fmt: skip
    uav1 = _node(nodes, mission, "uav1", p1, g_port)
    # an impostor with the same name and another CA's keys dials uav1 (not even the ground)
    impostor = _node(nodes, other, "uav2", p2, p1)
    time.sleep(3.0)
    assert impostor.link_state("uav1") == "lost" and impostor.link_state("ground") == "lost"
    assert uav1.link_state("uav2") == "lost"
