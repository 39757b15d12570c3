"""Large files in chunks over queries: the PCE database and packed estimates.

A file is cut into :class:`~swarm.messages.Chunk` messages named by the file's
SHA-256 (:func:`file_chunks`; :class:`~swarm.messages.DatabaseChunk` for the
database, :class:`~swarm.messages.EstimateChunk` for an estimate) and described
by one announcement (:class:`~swarm.messages.DatabaseAnnounce`,
:class:`~swarm.messages.EstimateAnnounce`), published reliably. A
:class:`ChunkServer` answers queries for them from a queryable (the last few
files of a kind), with congestion control BLOCK and every reply checked against
the links' ``max_message_size`` and signed like any message. A
:class:`ChunkFetch` fetches one file with one query per chunk and keeps what it
got: after a cut link it asks only for the chunks still missing (resume), and
it checks the file's hash at the end.

The database: :func:`database_chunks`, :func:`serve_database`,
:func:`fetch_database`. An estimate: :func:`estimate_chunks` (packed by
:func:`swarm.messages.packing.pack_estimate`), fetched by
:class:`swarm.bus.estimates.EstimateReceiver`.
"""

from __future__ import annotations

import hashlib
import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from typing import TypeVar

import zenoh

from swarm.bus.keys import chunk_key, chunks_selector, estimate_chunk_key, estimate_chunks_selector
from swarm.bus.transport import BusError, Subscription, Transport
from swarm.messages import (
    MAX_CHUNK_BYTES,
    Chunk,
    DatabaseAnnounce,
    DatabaseChunk,
    EstimateAnnounce,
    EstimateChunk,
    FloodEstimate,
    Message,
)
from swarm.messages.packing import ENCODING, pack_estimate

__all__ = [
    "DEFAULT_CHUNK_BYTES",
    "ESTIMATE_CHUNK_BYTES",
    "ChunkFetch",
    "ChunkServer",
    "database_chunks",
    "estimate_chunks",
    "estimate_server",
    "fetch_database",
    "file_chunks",
    "serve_database",
]

log = logging.getLogger(__name__)

#: Chunk size of :func:`database_chunks`, bytes: 1 MiB takes 0.84 s on a 10 Mbit/s radio,
#: well under the 5 s after which a blocked sender closes the link.
DEFAULT_CHUNK_BYTES = 1 << 20
#: Chunk size of :func:`estimate_chunks`, bytes: 0.2 s at 10 Mbit/s, so a cut link costs
#: at most that much of a fetch, against one query's round trip per chunk.
ESTIMATE_CHUNK_BYTES = 256 << 10

_C = TypeVar("_C", bound=Chunk)
#: ``key_of(mission, sha256, index)``: the key a chunk is served on
KeyOf = Callable[[str, str, int], str]


def file_chunks(
    data: bytes,
    chunk_type: type[_C],
    *,
    src: str,
    mission: str,
    seq: Callable[[], int],
    chunk_size: int,
    now: Callable[[], float] = time.time,
) -> tuple[str, list[_C]]:
    """Cut ``data`` into chunks of ``chunk_type``; (its SHA-256, the chunks in index order).

    Raises
    ------
    ValueError
        An empty file, or ``chunk_size`` not in [1, :data:`~swarm.messages.MAX_CHUNK_BYTES`].
    """
    if not 1 <= chunk_size <= MAX_CHUNK_BYTES:
        raise ValueError(f"chunk_size: {chunk_size} is not in [1, {MAX_CHUNK_BYTES}]")
    if not data:
        raise ValueError("data: an empty file cannot be sent")
    sha = hashlib.sha256(data).hexdigest()
    n = -(-len(data) // chunk_size)
    view = memoryview(data)
    chunks = []
    for i in range(n):
        piece = bytes(view[i * chunk_size : (i + 1) * chunk_size])
        chunks.append(chunk_type.of(
            piece, src=src, seq=seq(), time=now(), mission=mission, sha256=sha, index=i,
            n_chunks=n,
        ))  # fmt: skip
    return sha, chunks


def database_chunks(
    data: bytes,
    *,
    src: str,
    mission: str,
    version: int,
    seq: Callable[[], int],
    chunk_size: int = DEFAULT_CHUNK_BYTES,
    now: Callable[[], float] = time.time,
) -> tuple[DatabaseAnnounce, list[DatabaseChunk]]:
    """Cut a database file into chunks, with the announcement that describes them.

    Parameters
    ----------
    data : bytes
        The whole file.
    src, mission : str
        Header ids of the messages.
    version : int
        Database version (>= 1).
    seq : callable
        Sequence numbers (e.g. a :class:`SequenceCounter`); the announcement takes the first.
    chunk_size : int
        Bytes per chunk, 1 to :data:`~swarm.messages.MAX_CHUNK_BYTES`; the
        default, 1 MiB, takes under 1 s on a 10 Mbit/s radio.
    now : callable
        Clock for the ``time`` header, unix seconds.

    Returns
    -------
    (DatabaseAnnounce, list of DatabaseChunk)
        The announcement (publish it reliably on ``database_key``) and the
        chunks, in index order.
    """
    if not 1 <= chunk_size <= MAX_CHUNK_BYTES:
        raise ValueError(f"chunk_size: {chunk_size} is not in [1, {MAX_CHUNK_BYTES}]")
    if not data:
        raise ValueError("data: an empty database cannot be sent")
    announce_seq = seq()
    sha, chunks = file_chunks(
        data, DatabaseChunk, src=src, mission=mission, seq=seq, chunk_size=chunk_size, now=now
    )
    announce = DatabaseAnnounce(
        src=src, seq=announce_seq, time=now(), mission=mission, sha256=sha,
        size_bytes=len(data), chunk_size=chunk_size, n_chunks=len(chunks), version=version,
    )  # fmt: skip
    return announce, chunks


def estimate_chunks(
    est: FloodEstimate,
    *,
    seq: Callable[[], int],
    chunk_size: int = ESTIMATE_CHUNK_BYTES,
    now: Callable[[], float] = time.time,
) -> tuple[EstimateAnnounce, list[EstimateChunk]]:
    """Pack ``est`` (:func:`~swarm.messages.packing.pack_estimate`) and cut it into chunks.

    Returns
    -------
    (EstimateAnnounce, list of EstimateChunk)
        The announcement (publish it reliably on ``estimate_announce_key``)
        and the chunks (serve them with a :class:`ChunkServer` for
        ``estimate_chunk_key``), from ``est``'s ``src`` and ``mission``.
    """
    blob, unpacked = pack_estimate(est)
    announce_seq = seq()
    sha, chunks = file_chunks(
        blob, EstimateChunk, src=est.src, mission=est.mission, seq=seq, chunk_size=chunk_size,
        now=now,
    )  # fmt: skip
    announce = EstimateAnnounce(
        src=est.src, seq=announce_seq, time=now(), mission=est.mission, version=est.version,
        database_sha256=est.database_sha256, n_measurements=est.n_measurements,
        encoding=ENCODING, sha256=sha, size_bytes=len(blob), unpacked_bytes=unpacked,
        chunk_size=chunk_size, n_chunks=len(chunks),
    )  # fmt: skip
    return announce, chunks


class ChunkServer:
    """A queryable that serves the chunks of the last ``keep`` files added (module docstring).

    Parameters
    ----------
    transport : Transport
    selector : str
        What the queryable answers, e.g. ``estimate_chunks_selector(mission)``.
    key_of : callable
        ``key_of(mission, sha256, index)``: the key of a chunk.
    keep : int
        Files served at once; adding one more drops the oldest (an agent part
        way through the previous estimate can still finish it).
    """

    def __init__(self, transport: Transport, selector: str, key_of: KeyOf, *, keep: int = 1):
        if keep < 1:
            raise ValueError(f"keep: {keep} < 1")
        self._key_of = key_of
        self._keep = keep
        self._lock = threading.Lock()
        self._files: OrderedDict[str, list[tuple[str, Chunk]]] = OrderedDict()
        self._sub = transport.declare_queryable(selector, self._answer)

    def add(self, chunks: list[_C]) -> None:
        """Serve ``chunks`` (one file, from :func:`file_chunks`)."""
        if not chunks:
            raise ValueError("chunks: nothing to serve")
        mission, sha = chunks[0].mission, chunks[0].sha256
        keyed: list[tuple[str, Chunk]] = [(self._key_of(mission, sha, c.index), c) for c in chunks]
        with self._lock:
            self._files[sha] = keyed
            self._files.move_to_end(sha)
            while len(self._files) > self._keep:
                self._files.popitem(last=False)

    def served(self) -> list[str]:
        """The SHA-256 of the files served, oldest first."""
        with self._lock:
            return list(self._files)

    def _answer(self, asked: str, _request: Message | None) -> Iterator[tuple[str, Message]]:
        ke = zenoh.KeyExpr(asked)
        with self._lock:
            files = list(self._files.values())
        for keyed in files:
            for key, chunk in keyed:
                if ke.intersects(key):
                    yield key, chunk

    def close(self) -> None:
        """Stop serving."""
        self._sub.close()


def serve_database(transport: Transport, chunks: list[DatabaseChunk]) -> Subscription:
    """Serve ``chunks`` (of one file, as from :func:`database_chunks`) from a queryable.

    A query on ``chunks_selector(mission, sha256)`` gets every chunk, one on
    ``chunk_key(mission, sha256, i)`` gets chunk ``i``.
    """
    if not chunks:
        raise ValueError("chunks: nothing to serve")
    server = ChunkServer(transport, chunks_selector(chunks[0].mission, chunks[0].sha256), chunk_key)
    server.add(chunks)
    return server


def estimate_server(transport: Transport, *, keep: int = 2) -> ChunkServer:
    """A :class:`ChunkServer` of packed estimates (``ground/estimate/*/*``)."""
    return ChunkServer(
        transport, estimate_chunks_selector(transport.mission), estimate_chunk_key, keep=keep
    )


class ChunkFetch:
    """The chunks of one file fetched so far, and the queries for the rest (module docstring).

    Parameters
    ----------
    announce : DatabaseAnnounce or EstimateAnnounce
        What to fetch (``mission``, ``sha256``, ``n_chunks``, ``size_bytes``).
    chunk_type : type
        The chunk class the keys carry.
    key_of : callable
        ``key_of(mission, sha256, index)``: a chunk's key.
    """

    def __init__(
        self,
        announce: DatabaseAnnounce | EstimateAnnounce,
        chunk_type: type[Chunk],
        key_of: KeyOf,
    ) -> None:
        self.announce = announce
        self._type = chunk_type
        self._key_of = key_of
        self.got: dict[int, bytes] = {}
        self._held = 0
        #: chunk bytes received (those of chunks dropped as bad included)
        self.bytes_received = 0
        #: replies dropped: another file, index or chunk count than the key's
        self.bad_chunks = 0
        #: queries that brought no usable chunk (a cut link, a server that lost the file)
        self.misses = 0

    @property
    def n_chunks(self) -> int:
        return self.announce.n_chunks

    @property
    def missing(self) -> list[int]:
        """Indices still to fetch, in order."""
        return [i for i in range(self.n_chunks) if i not in self.got]

    @property
    def held_bytes(self) -> int:
        """Bytes of the chunks held (safe to read from another thread)."""
        return self._held

    @property
    def complete(self) -> bool:
        return len(self.got) == self.n_chunks

    def fetch_one(self, transport: Transport, index: int, *, timeout: float) -> bool:
        """Query chunk ``index``; whether it is held now."""
        a = self.announce
        key = self._key_of(a.mission, a.sha256, index)
        for reply_key, msg in transport.query(key, timeout=timeout):
            if isinstance(msg, self._type):
                self.bytes_received += len(msg.data)
            if (
                isinstance(msg, self._type)
                and reply_key == key
                and msg.sha256 == a.sha256
                and msg.index == index
                and msg.n_chunks == a.n_chunks
                and msg.src == a.src
            ):
                if index not in self.got:
                    self._held += len(msg.data)
                self.got[index] = msg.data
                return True
            self.bad_chunks += 1
            log.warning("chunk %s: dropped a reply of another file, index or source", key)
        self.misses += 1
        return False

    def fetch_missing(
        self,
        transport: Transport,
        *,
        timeout: float,
        stop: Callable[[], bool] = lambda: False,
    ) -> int:
        """One round: query every missing chunk in order, until ``stop()``; the chunks got."""
        n = 0
        for i in self.missing:
            if stop():
                break
            n += self.fetch_one(transport, i, timeout=timeout)
        return n

    def data(self) -> bytes:
        """The file, once :attr:`complete`; checked against the announced size and hash.

        Raises
        ------
        BusError
            Chunks missing, or chunks that do not make the announced file (they are
            forgotten, so that the next round fetches them again).
        """
        a = self.announce
        if not self.complete:
            missing = self.missing
            raise BusError(
                f"file {a.sha256[:12]}: {len(missing)} of {a.n_chunks} chunks missing "
                f"(first {missing[:5]})"
            )
        data = b"".join(self.got[i] for i in range(a.n_chunks))
        if len(data) != a.size_bytes or hashlib.sha256(data).hexdigest() != a.sha256:
            self.got.clear()
            self._held = 0
            raise BusError(f"file {a.sha256[:12]}: the chunks do not make the announced file")
        return data


def fetch_database(
    transport: Transport,
    announce: DatabaseAnnounce,
    *,
    timeout: float = 10.0,
    retries: int = 2,
) -> bytes:
    """Fetch the database ``announce`` describes, chunk by chunk, and check its hash.

    Each chunk is one query (a reply of at most 4 MiB, so no query runs into
    its timeout on a slow link); missing chunks are asked again up to
    ``retries`` times.

    Parameters
    ----------
    transport : Transport
        The bus.
    announce : DatabaseAnnounce
        What to fetch.
    timeout : float
        Time allowed for each chunk, s.
    retries : int
        Further rounds for chunks that did not come.

    Returns
    -------
    bytes
        The file; its SHA-256 is ``announce.sha256``.

    Raises
    ------
    BusError
        Chunks still missing after the retries, or a file that does not match
        its hash or size.
    """
    fetch = ChunkFetch(announce, DatabaseChunk, chunk_key)
    for attempt in range(retries + 1):
        if attempt:
            # a query no known queryable matches returns empty at once: give the
            # queryable's declaration time to arrive (it may trail the liveliness token)
            time.sleep(min(0.25 * 2 ** (attempt - 1), 2.0))
        fetch.fetch_missing(transport, timeout=timeout)
        if fetch.complete:
            break
    if not fetch.complete:
        missing = fetch.missing
        raise BusError(
            f"database {announce.sha256[:12]}: {len(missing)} of {announce.n_chunks} chunks "
            f"missing (first {missing[:5]})"
        )
    try:
        return fetch.data()
    except BusError:
        raise BusError(
            f"database {announce.sha256[:12]}: the chunks do not make the announced file"
        ) from None
