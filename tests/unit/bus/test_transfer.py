"""Tests of chunked files (:mod:`swarm.bus.transfer`): chunking, serving, resume, bad chunks."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from swarm.bus.keys import estimate_chunk_key, estimate_chunks_selector
from swarm.bus.memory import MemoryBus, MemoryTransport
from swarm.bus.transfer import (
    ChunkFetch,
    ChunkServer,
    estimate_chunks,
    estimate_server,
    file_chunks,
)
from swarm.bus.transport import BusError, SequenceCounter
from swarm.messages import EstimateAnnounce, EstimateChunk, Message
from swarm.messages.packing import unpack_estimate
from tests.unit.messages.test_packing import estimate

M = "m"


@pytest.fixture
def pair() -> Iterator[tuple[MemoryBus, MemoryTransport, MemoryTransport]]:
    bus = MemoryBus()
    ground = bus.transport("ground", mission=M, role="ground")
    uav = bus.transport("uav-1", mission=M)
    yield bus, ground, uav
    uav.close()
    ground.close()


def announce_of(data: bytes, chunks: list[EstimateChunk]) -> EstimateAnnounce:
    c = chunks[0]
    return EstimateAnnounce(
        src="ground", seq=1, time=1.0, mission=M, version=1, database_sha256=c.sha256,
        n_measurements=0, encoding="zstd-q1", sha256=c.sha256, size_bytes=len(data),
        unpacked_bytes=1, chunk_size=len(c.data), n_chunks=c.n_chunks,
    )  # fmt: skip


def cut(data: bytes, size: int) -> tuple[EstimateAnnounce, list[EstimateChunk]]:
    _, chunks = file_chunks(
        data, EstimateChunk, src="ground", mission=M, seq=SequenceCounter(0), chunk_size=size
    )
    return announce_of(data, chunks), chunks


def test_estimate_chunks_describe_the_packed_file() -> None:
    est = estimate()
    announce, chunks = estimate_chunks(est, seq=SequenceCounter(5), chunk_size=1000)
    assert (announce.version, announce.src, announce.seq) == (est.version, "ground", 5)
    assert announce.n_chunks == len(chunks) > 3 and announce.encoding == "zstd-q1"
    assert [c.index for c in chunks] == list(range(announce.n_chunks))
    blob = b"".join(c.data for c in chunks)
    assert len(blob) == announce.size_bytes
    back = unpack_estimate(blob, unpacked_bytes=announce.unpacked_bytes)
    assert back.version == est.version and back.depth.shape == est.depth.shape


def test_fetch_resumes_with_only_the_missing_chunks(
    pair: tuple[MemoryBus, MemoryTransport, MemoryTransport],
) -> None:
    bus, ground, uav = pair
    data = os.urandom(10_000)
    announce, chunks = cut(data, 1024)
    server = estimate_server(ground)
    server.add(chunks)
    fetch = ChunkFetch(announce, EstimateChunk, estimate_chunk_key)
    assert fetch.fetch_one(uav, 0, timeout=1.0) and fetch.fetch_one(uav, 1, timeout=1.0)
    bus.disconnect("uav-1")  # the link drops: nothing comes
    assert fetch.fetch_missing(uav, timeout=0.1) == 0 and fetch.misses == announce.n_chunks - 2
    bus.reconnect("uav-1")
    assert fetch.fetch_missing(uav, timeout=1.0) == announce.n_chunks - 2
    assert fetch.complete and fetch.data() == data
    assert fetch.bytes_received == len(data)  # nothing held was sent again


def test_fetch_stops_when_asked(pair: tuple[MemoryBus, MemoryTransport, MemoryTransport]) -> None:
    _, ground, uav = pair
    announce, chunks = cut(os.urandom(5000), 1000)
    estimate_server(ground).add(chunks)
    fetch = ChunkFetch(announce, EstimateChunk, estimate_chunk_key)
    assert fetch.fetch_missing(uav, timeout=1.0, stop=lambda: len(fetch.got) >= 2) == 2
    assert fetch.missing == [2, 3, 4]


def test_a_server_keeps_the_last_files(
    pair: tuple[MemoryBus, MemoryTransport, MemoryTransport],
) -> None:
    _, ground, uav = pair
    server = ChunkServer(ground, estimate_chunks_selector(M), estimate_chunk_key, keep=2)
    files = [cut(os.urandom(300), 100) for _ in range(3)]
    for _, chunks in files:
        server.add(chunks)
    assert server.served() == [files[1][0].sha256, files[2][0].sha256]
    old = ChunkFetch(files[0][0], EstimateChunk, estimate_chunk_key)
    assert not old.fetch_one(uav, 0, timeout=0.1)
    new = ChunkFetch(files[2][0], EstimateChunk, estimate_chunk_key)
    assert new.fetch_missing(uav, timeout=1.0) == 3
    server.close()
    assert uav.query(estimate_chunk_key(M, files[2][0].sha256, 0)) == []
    with pytest.raises(ValueError, match="keep"):
        ChunkServer(ground, estimate_chunks_selector(M), estimate_chunk_key, keep=0)


def test_bad_chunks_are_counted_and_left_out(
    pair: tuple[MemoryBus, MemoryTransport, MemoryTransport],
) -> None:
    _, ground, uav = pair
    data = os.urandom(3000)
    announce, chunks = cut(data, 1000)
    other_announce, other = cut(os.urandom(3000), 1000)

    def wrong(asked: str, _req: Message | None) -> list[tuple[str, Message]]:
        # the right key, but a chunk of another file, then of another index
        return [(asked, other[0]), (asked, chunks[2])]

    ground.declare_queryable(estimate_chunk_key(M, announce.sha256, 0), wrong)
    fetch = ChunkFetch(announce, EstimateChunk, estimate_chunk_key)
    assert not fetch.fetch_one(uav, 0, timeout=0.1)
    assert fetch.bad_chunks == 2 and fetch.got == {}
    assert other_announce.sha256 != announce.sha256


def test_chunks_that_do_not_make_the_file_are_forgotten(
    pair: tuple[MemoryBus, MemoryTransport, MemoryTransport],
) -> None:
    _, ground, uav = pair
    data = os.urandom(2000)
    announce, chunks = cut(data, 1000)
    forged = [
        EstimateChunk.of(os.urandom(1000), src="ground", seq=9 + c.index, time=1.0, mission=M,
                         sha256=c.sha256, index=c.index, n_chunks=c.n_chunks)
        for c in chunks
    ]  # fmt: skip
    estimate_server(ground).add(forged)
    fetch = ChunkFetch(announce, EstimateChunk, estimate_chunk_key)
    assert fetch.fetch_missing(uav, timeout=1.0) == 2
    with pytest.raises(BusError, match="do not make the announced file"):
        fetch.data()
    assert fetch.got == {}  # asked again on the next round
    with pytest.raises(BusError, match="2 of 2 chunks missing"):
        fetch.data()


def test_file_chunks_checks() -> None:
    with pytest.raises(ValueError, match="chunk_size"):
        file_chunks(b"abc", EstimateChunk, src="g", mission=M, seq=SequenceCounter(0), chunk_size=0)
    with pytest.raises(ValueError, match="empty"):
        file_chunks(b"", EstimateChunk, src="g", mission=M, seq=SequenceCounter(0), chunk_size=9)
