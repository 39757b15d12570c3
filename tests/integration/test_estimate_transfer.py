"""A large estimate to an agent over real Zenoh on loopback: whole, and resumed after a cut.

The ground's side (a :class:`~swarm.bus.transfer.ChunkServer` and the announcement) and the
agent's (:class:`~swarm.bus.estimates.EstimateReceiver`) on two ``BusNode`` sessions; the
agent reaches the ground through a :class:`~swarm.bus.linkemu.LinkEmulator` that can be cut.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from swarm.bus.config import BusConfig
from swarm.bus.estimates import EstimateReceiver
from swarm.bus.keys import estimate_announce_key, estimate_chunks_selector
from swarm.bus.linkemu import LinkEmulator
from swarm.bus.node import BusNode, SequenceCounter
from swarm.bus.transfer import estimate_chunks, estimate_server
from swarm.messages import EstimateAnnounce, EstimateChunk, FloodEstimate, Message, encode
from tests.integration.test_security import M as SEC
from tests.integration.test_security import Mission, keys
from tests.unit.messages.test_packing import estimate as small_estimate

__all__ = ["keys"]  # the secured mission's keys (a fixture of test_security)

M = "xfer"
T, L, N, K = 20, 6, 200, 4


def big_estimate() -> FloodEstimate:
    """A 200 x 200 flood of 20 steps with its surrogate: a wet valley on a wet-sheet slope."""
    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[0:N, 0:N] / N
    t = np.arange(T, dtype=np.float64)[:, None, None] / T
    valley = np.exp(-(((xx - 0.5 - 0.1 * np.sin(6 * yy)) / 0.04) ** 2))
    depth = (1.5 * valley * (0.3 + t) + 0.004 * (1 + np.sin(9 * xx + 7 * yy))).astype(np.float32)
    speed = 2.0 * valley * (0.5 + t)
    vel = np.stack([speed * np.cos(3 * yy), speed * np.sin(3 * yy) + 0.01 * xx + 0 * t], -1)
    wet = (depth[:L] > 0.01)[..., None, None]
    jac = np.where(wet, 0.1 * rng.normal(size=(L, N, N, 3, K)), 0.001)
    err = 0.02 + 0.1 * np.abs(vel[:L]).sum(-1, keepdims=True) * np.ones(3)
    return FloodEstimate(
        src="ground", seq=1, time=time.time(), mission=M, version=1, database_sha256="0" * 64,
        param_names=("rain_rate", "cloud_x", "cloud_y", "manning"), xi=np.zeros(K),
        cov=np.eye(K), lower=-4 * np.ones(K), upper=4 * np.ones(K), first_step=0,
        depth=depth, velocity=vel.astype(np.float32), flooded=depth > 0.05, n_measurements=0,
        local_jacobian=jac.astype(np.float32), local_error=err.astype(np.float32),
    )  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(pred: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


@pytest.fixture
def link() -> Iterator[tuple[BusNode, BusNode, LinkEmulator]]:
    port = free_port()
    ground = BusNode(BusConfig(listen=[f"tcp/127.0.0.1:{port}"]), mission=M, node_id="ground",
                     role="ground")  # fmt: skip
    emu = LinkEmulator(("127.0.0.1", port), rate_bps=4e6, delay_s=0.005)
    uav = BusNode(BusConfig(connect=[f"tcp/127.0.0.1:{emu.port}"]), mission=M, node_id="uav-1",
                  role="agent")  # fmt: skip
    try:
        assert uav.links.wait_alive("ground", timeout=20)
        yield ground, uav, emu
    finally:
        uav.close()
        emu.close()
        ground.close()


def receive(uav: BusNode) -> tuple[EstimateReceiver, list[FloodEstimate], threading.Event]:
    got: list[FloodEstimate] = []
    done = threading.Event()

    def on(key: str, msg: Message) -> None:
        assert isinstance(msg, FloodEstimate)
        got.append(msg)
        done.set()

    r = EstimateReceiver(uav, on)
    r.subscribe()
    return r, got, done


def publish(ground: BusNode, est: FloodEstimate) -> EstimateAnnounce:
    announce, chunks = estimate_chunks(est, seq=SequenceCounter())
    estimate_server(ground).add(chunks)
    ground.publish_reliable(estimate_announce_key(M), announce)
    return announce


def test_an_agent_gets_a_large_estimate_whole(link: tuple[BusNode, BusNode, LinkEmulator]) -> None:
    ground, uav, _ = link
    r, got, done = receive(uav)
    est = big_estimate()
    assert len(encode(est)) > 20_000_000
    announce = publish(ground, est)
    assert announce.size_bytes < 2_000_000 and announce.n_chunks >= 2
    assert done.wait(60), r.snapshot()
    back = got[0]
    assert (back.version, back.src, back.time) == (1, "ground", est.time)
    assert back.depth.shape == (T, N, N) and back.local_jacobian is not None
    assert np.abs(back.depth - est.depth).max() <= 5e-4 + 1e-6
    wet = est.depth >= 0.01
    assert np.abs(back.velocity - est.velocity)[wet].max() <= 5e-4 + 1e-6
    assert np.array_equal(back.flooded, est.flooded)
    snap = r.snapshot()
    assert snap["bytes"] == announce.size_bytes and snap["misses"] == 0
    assert uav.stats.total == 0


def test_a_cut_link_resumes_the_fetch(link: tuple[BusNode, BusNode, LinkEmulator]) -> None:
    ground, uav, emu = link
    r, got, done = receive(uav)
    announce = publish(ground, big_estimate())
    assert wait_until(lambda: r.snapshot()["chunks"] >= 1, 30), r.snapshot()
    emu.cut()
    time.sleep(2.0)
    held = r.snapshot()["chunks"]
    assert not done.is_set() and held < announce.n_chunks
    emu.restore()
    assert done.wait(60), r.snapshot()
    snap = r.snapshot()
    assert got[0].version == 1 and snap["fetched"] == 1
    assert snap["bytes"] == announce.size_bytes  # the chunks held were not fetched again
    assert snap["misses"] >= 1 and held >= 1


def test_signed_chunks_and_a_relay_that_forges_them(keys: Path) -> None:
    """Secured nodes, G - uav2 - uav1: uav2 relays and also answers uav1's chunk queries with
    forged chunks under the ground's name. uav1 drops them (signed by uav2, which may not
    write ground keys), counts them, and still builds the ground's estimate."""
    mission = Mission(keys)
    try:
        g = mission.node("ground", "ground", listen=True)
        relay = mission.node("uav2", "agent", listen=True, connect=("ground",))
        uav = mission.node("uav1", "agent", connect=("uav2",))
        assert wait_until(lambda: uav.link_state("ground") == "relayed", 10)
        est = small_estimate(version=2, mission=SEC)
        announce, chunks = estimate_chunks(est, seq=SequenceCounter(), chunk_size=2000)

        def forge(asked: str, _req: Message | None) -> list[tuple[str, Message]]:
            i = int(asked.rsplit("/", 1)[1])
            fake = EstimateChunk.of(b"forged" * 50, src="ground", seq=10**6 + i, time=1.0,
                                    mission=SEC, sha256=announce.sha256, index=i,
                                    n_chunks=announce.n_chunks)  # fmt: skip
            return [(asked, fake)]

        relay.declare_queryable(estimate_chunks_selector(SEC, announce.sha256), forge)
        r, got, done = receive(uav)
        estimate_server(g).add(chunks)
        g.publish_reliable(estimate_announce_key(SEC), announce)
        assert done.wait(30), r.snapshot()
        assert got[0].version == 2 and np.array_equal(got[0].flooded, est.flooded)
        assert r.snapshot()["bytes"] == announce.size_bytes  # no forged byte was taken
        assert wait_until(lambda: uav.stats.count(reason="unauthorized") >= announce.n_chunks, 5)
    finally:
        mission.close()
