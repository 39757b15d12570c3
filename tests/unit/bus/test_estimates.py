"""Tests of the receiving side of chunked estimates (:mod:`swarm.bus.estimates`):
whole estimates, resume after a cut, supersede, bad chunks and files, giving up."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from swarm.bus.estimates import EstimateReceiver
from swarm.bus.keys import estimate_announce_key
from swarm.bus.memory import MemoryBus, MemoryTransport
from swarm.bus.transfer import ChunkServer, estimate_chunks, estimate_server, file_chunks
from swarm.bus.transport import SequenceCounter
from swarm.messages import EstimateAnnounce, EstimateChunk, FloodEstimate, Message
from tests.unit.messages.test_packing import estimate

M = "m"


class Hooked:
    """A transport that calls ``hook(n)`` before its ``n``-th query (from 0)."""

    def __init__(self, inner: MemoryTransport, hook: Callable[[int], None]) -> None:
        self._inner, self._hook, self.n = inner, hook, 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def query(self, selector: str, **kw: Any) -> list[tuple[str, Message]]:
        n, self.n = self.n, self.n + 1
        self._hook(n)
        return self._inner.query(selector, **kw)


class Ground:
    """The ground's side: serve each version and announce it."""

    def __init__(self, transport: MemoryTransport) -> None:
        self.t = transport
        self.server: ChunkServer = estimate_server(transport)
        self.seq = SequenceCounter(0)
        self.announces: dict[int, EstimateAnnounce] = {}

    def publish(self, version: int, chunk_size: int = 2000) -> EstimateAnnounce:
        announce, chunks = estimate_chunks(
            estimate(version=version), seq=self.seq, chunk_size=chunk_size
        )
        self.server.add(chunks)
        self.announces[version] = announce
        self.t.publish_reliable(estimate_announce_key(M), announce)
        return announce


@pytest.fixture
def mission() -> Iterator[tuple[MemoryBus, Ground, MemoryTransport]]:
    bus = MemoryBus()
    ground = Ground(bus.transport("ground", mission=M, role="ground"))
    uav = bus.transport("uav-1", mission=M)
    yield bus, ground, uav
    uav.close()
    ground.t.close()


def receiver(transport: Any, got: list[FloodEstimate], **kw: Any) -> EstimateReceiver:
    def on(key: str, msg: Message) -> None:
        assert key == estimate_announce_key(M) and isinstance(msg, FloodEstimate)
        got.append(msg)

    r = EstimateReceiver(transport, on, worker=lambda job: job(), **kw)
    r.subscribe()
    return r


def test_an_announced_estimate_arrives_whole(
    mission: tuple[MemoryBus, Ground, MemoryTransport],
) -> None:
    _, ground, uav = mission
    got: list[FloodEstimate] = []
    r = receiver(uav, got)
    a = ground.publish(1)
    assert a.n_chunks >= 4
    assert [e.version for e in got] == [1]
    sent = estimate(version=1)
    assert np.abs(got[0].depth - sent.depth).max() <= 0.0005 + 1e-6
    assert got[0].time == sent.time and got[0].seq == sent.seq  # the estimate's own header
    snap = r.snapshot()
    assert snap["fetched"] == 1 and snap["bytes"] == a.size_bytes and snap["chunks"] == a.n_chunks
    assert snap["version"] == 1 and snap["fetching"] is None
    ground.t.publish_reliable(estimate_announce_key(M), a)  # again (a cache): nothing new
    assert len(got) == 1 and r.snapshot()["announced"] == 1


def test_a_late_joiner_gets_the_cached_announcement(
    mission: tuple[MemoryBus, Ground, MemoryTransport],
) -> None:
    _, ground, uav = mission
    ground.publish(1)
    ground.publish(2)
    got: list[FloodEstimate] = []
    receiver(uav, got)
    assert [e.version for e in got][-1] == 2


def test_a_cut_link_resumes_from_the_chunks_held(
    mission: tuple[MemoryBus, Ground, MemoryTransport],
) -> None:
    bus, ground, uav = mission

    def link(n: int) -> None:  # queries 2 and 3 go into a cut link
        if n == 2:
            bus.disconnect("uav-1")
        if n == 4:
            bus.reconnect("uav-1")

    got: list[FloodEstimate] = []
    r = receiver(Hooked(uav, link), got)
    a = ground.publish(1)
    assert [e.version for e in got] == [1]
    snap = r.snapshot()
    assert snap["misses"] == 2 and snap["bytes"] == a.size_bytes  # nothing was sent twice


def test_a_newer_version_supersedes_a_fetch_under_half_way(
    mission: tuple[MemoryBus, Ground, MemoryTransport],
) -> None:
    _, ground, uav = mission
    hook = Hook(ground, at={1: 2})  # v2 announced during v1's second chunk
    got: list[FloodEstimate] = []
    r = receiver(Hooked(uav, hook), got)
    ground.publish(1, chunk_size=500)
    assert [e.version for e in got] == [2]
    assert r.snapshot()["superseded"] == 1


def test_a_fetch_past_half_way_is_finished_first(
    mission: tuple[MemoryBus, Ground, MemoryTransport],
) -> None:
    _, ground, uav = mission
    got: list[FloodEstimate] = []
    hook = Hook(ground, at={})
    r = receiver(Hooked(uav, hook), got)
    n = ground.publish(1, chunk_size=500).n_chunks
    got.clear()
    hook.at = {hook.calls + n - 1: 3}  # v3 during v2's last chunk
    ground.publish(2, chunk_size=500)
    assert [e.version for e in got] == [2, 3]
    snap = r.snapshot()
    assert snap["finished_over_newer"] == 1 and snap["superseded"] == 0


def test_a_fetch_that_superseded_one_is_always_finished(
    mission: tuple[MemoryBus, Ground, MemoryTransport],
) -> None:
    _, ground, uav = mission
    got: list[FloodEstimate] = []
    # v2 during v1's 2nd chunk (v1 superseded), v3 during v2's 1st
    hook = Hook(ground, at={1: 2, 2: 3})
    r = receiver(Hooked(uav, hook), got)
    ground.publish(1, chunk_size=500)
    assert [e.version for e in got] == [2, 3]  # v2 finished, then the newest
    snap = r.snapshot()
    assert snap["superseded"] == 1 and snap["finished_over_newer"] == 1


def test_a_fetch_whose_file_is_gone_gives_way_to_the_newest(
    mission: tuple[MemoryBus, Ground, MemoryTransport],
) -> None:
    _, ground, uav = mission
    got: list[FloodEstimate] = []
    # v2 supersedes v1; v3 and v4 come during v2's first chunks: the ground, which serves
    # its last two versions, drops v2's file, so v2 gives way to v4 at its next miss; v5
    # comes during v4, which superseded v2 and is finished
    hook = Hook(ground, at={1: 2, 2: 3, 3: 4, 4: 5})
    r = receiver(Hooked(uav, hook), got)
    ground.publish(1, chunk_size=500)
    assert [e.version for e in got] == [4, 5]
    snap = r.snapshot()
    assert snap["superseded"] == 2 and snap["failed"] == 0 and snap["misses"] == 1


class Hook:
    """Publishes version ``at[n]`` before query ``n``."""

    def __init__(self, ground: Ground, at: dict[int, int]) -> None:
        self.ground, self.at, self.calls = ground, at, 0

    def __call__(self, n: int) -> None:
        self.calls = n + 1
        if n in self.at:
            self.ground.publish(self.at.pop(n), chunk_size=500)


def test_bad_chunks_and_a_file_that_does_not_unpack_are_counted(
    mission: tuple[MemoryBus, Ground, MemoryTransport],
) -> None:
    _, ground, uav = mission
    got: list[FloodEstimate] = []
    r = receiver(uav, got)
    data = os.urandom(3000)  # not a packed estimate, but a file of the right hash
    sha, chunks = file_chunks(
        data, EstimateChunk, src="ground", mission=M, seq=SequenceCounter(50), chunk_size=1000
    )
    ground.server.add(chunks)
    bogus = EstimateAnnounce(
        src="ground", seq=99, time=1.0, mission=M, version=7, database_sha256=sha,
        n_measurements=0, encoding="zstd-q1", sha256=sha, size_bytes=3000,
        unpacked_bytes=10_000, chunk_size=1000, n_chunks=3,
    )  # fmt: skip
    ground.t.publish_reliable(estimate_announce_key(M), bogus)
    assert got == []
    snap = r.snapshot()
    assert snap["failed"] == 1 and snap["fetched"] == 0
    assert uav.stats.count(reason="packing") == 1
    ground.publish(8)  # and the next one still comes
    assert [e.version for e in got] == [8]


def test_a_version_without_progress_is_given_up(
    mission: tuple[MemoryBus, Ground, MemoryTransport],
) -> None:
    bus, ground, uav = mission
    now = [0.0]

    def later(n: int) -> None:
        now[0] += 10.0

    bus.disconnect("uav-1")
    got: list[FloodEstimate] = []
    r = receiver(Hooked(uav, later), got, give_up_s=25.0, clock=lambda: now[0])
    r.announced(estimate_announce_key(M), ground.publish(1))
    assert got == [] and r.snapshot()["failed"] == 1 and r.snapshot()["misses"] == 3


def test_a_file_whose_chunks_never_match_its_hash_is_given_up(
    mission: tuple[MemoryBus, Ground, MemoryTransport],
) -> None:
    _, ground, uav = mission
    got: list[FloodEstimate] = []
    r = receiver(uav, got)
    sha, good = file_chunks(
        os.urandom(2000), EstimateChunk, src="ground", mission=M, seq=SequenceCounter(70),
        chunk_size=1000,
    )  # fmt: skip
    forged = [
        EstimateChunk.of(os.urandom(1000), src="ground", seq=80 + c.index, time=1.0, mission=M,
                         sha256=sha, index=c.index, n_chunks=c.n_chunks)
        for c in good
    ]  # fmt: skip
    ground.server.add(forged)
    ground.t.publish_reliable(estimate_announce_key(M), EstimateAnnounce(
        src="ground", seq=99, time=1.0, mission=M, version=3, database_sha256=sha,
        n_measurements=0, encoding="zstd-q1", sha256=sha, size_bytes=2000,
        unpacked_bytes=5000, chunk_size=1000, n_chunks=2,
    ))  # fmt: skip
    snap = r.snapshot()
    assert got == [] and snap["bad_files"] == 2 and snap["failed"] == 1 and snap["chunks"] == 4
