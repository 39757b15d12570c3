"""The receiving side of chunked estimates: fetch, resume after a cut link, the newest wins.

The ground publishes a :class:`~swarm.messages.FloodEstimate` too large for one
sample as an :class:`~swarm.messages.EstimateAnnounce` on
``ground/estimate/announce`` and serves its packed file in
:class:`~swarm.messages.EstimateChunk` replies (:mod:`swarm.bus.transfer`).
An :class:`EstimateReceiver` subscribes to the announcements and fetches each
new version on a worker, one query per chunk
(:class:`~swarm.bus.transfer.ChunkFetch`), then checks the file's SHA-256,
unpacks it (:func:`~swarm.messages.packing.unpack_estimate`) and hands the
estimate to its callback.

Resume
    A chunk that does not come (a cut link, a timeout) is asked again after a
    back-off of 0.25 s doubling to 2 s; the chunks held are kept, so after the
    link is back only the missing ones travel. A version that makes no progress
    for ``give_up_s`` is given up (counted as failed); the next announcement
    starts again.
Supersede
    A newer version announced during a fetch replaces it at the next chunk,
    unless the fetch already holds half its bytes (finishing it is then the
    sooner estimate) or itself replaced one: a fetch that superseded another
    is finished, so that estimates announced faster than the link carries
    them still arrive, every second one at worst. Either way the newest
    version is fetched next; versions in between are skipped. A fetch whose
    last chunk did not come gives way to a newer version all the same (the
    ground serves only its last two versions: the older file may be gone).
Bad input
    Replies that do not decode or are not signed by the ground are counted by
    the transport (:attr:`~swarm.bus.transport.Transport.stats`) and never
    reach the fetch; a chunk of another file or index is counted as
    ``bad_chunks``; a file that does not match its hash is fetched again
    (``bad_files``; given up the second time); one that does not unpack is
    counted in the transport's stats (reason ``packing``, or the decoder's)
    and dropped. None of it raises.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from swarm.bus.keys import estimate_announce_key, estimate_chunk_key
from swarm.bus.transfer import ChunkFetch
from swarm.bus.transport import BusError, MessageHandler, Subscription, Transport
from swarm.messages import DecodeError, EstimateAnnounce, EstimateChunk, FloodEstimate, Message
from swarm.messages.packing import unpack_estimate

__all__ = ["RECEIVER_COUNTS", "EstimateReceiver", "run_in_thread"]

log = logging.getLogger(__name__)

#: The counts of :meth:`EstimateReceiver.snapshot`.
RECEIVER_COUNTS = (
    "announced",  # new versions announced
    "fetched",  # estimates fetched, unpacked and delivered
    "superseded",  # fetches given up for a newer version
    "finished_over_newer",  # fetches finished although a newer version was announced
    "failed",  # versions given up: no progress for give_up_s, or a file that does not unpack
    "bad_files",  # complete files that did not match their hash (fetched again)
    "bad_chunks",  # replies of another file, index or source
    "misses",  # chunk queries that brought nothing (asked again)
    "chunks",  # chunks received
    "bytes",  # chunk bytes received
)


def run_in_thread(job: Callable[[], None]) -> None:
    """Run ``job`` on a daemon thread of its own."""
    threading.Thread(target=job, name="estimate-fetch", daemon=True).start()


@dataclass
class _Fetch:
    fetch: ChunkFetch
    superseder: bool  # it replaced an unfinished fetch: finished unless it stalls
    last_progress: float
    stalled: bool = False  # its last query brought nothing
    bad_files: int = 0  # complete files that did not match the hash

    @property
    def version(self) -> int:
        return int(self.fetch.announce.version)


class EstimateReceiver:
    """Fetches announced estimates and calls ``on_estimate`` with each (module docstring).

    Parameters
    ----------
    transport : Transport
    on_estimate : callable
        ``on_estimate(key, estimate)`` (a subscription's handler; ``key`` is the
        announcement's), on the worker's thread: hand it to your own loop.
    worker : callable
        ``worker(job)`` runs the fetch (default: a thread per fetch; tests run it inline).
    chunk_timeout_s : float
        Time allowed for one chunk's query, s.
    give_up_s : float
        A version that gets no chunk for this long is given up, s.
    clock : callable
        Monotonic seconds (the back-off and ``give_up_s``).
    """

    def __init__(
        self,
        transport: Transport,
        on_estimate: MessageHandler,
        *,
        worker: Callable[[Callable[[], None]], None] = run_in_thread,
        chunk_timeout_s: float = 5.0,
        give_up_s: float = 120.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._t = transport
        self._on_estimate = on_estimate
        self._worker = worker
        self.chunk_timeout_s = chunk_timeout_s
        self.give_up_s = give_up_s
        self._clock = clock
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._counts = dict.fromkeys(RECEIVER_COUNTS, 0)
        self._current: _Fetch | None = None
        self._pending: EstimateAnnounce | None = None
        self._running = False
        #: newest version delivered (0: none)
        self.version = 0

    # ------------------------------------------------------------------ the bus side
    def subscribe(self) -> Subscription:
        """Subscribe to the announcements; closing the result also stops the fetch."""
        sub = self._t.subscribe(estimate_announce_key(self._t.mission), self.announced)
        return _Handle(sub, self)

    def announced(self, key: str, msg: Message) -> None:
        """An announcement heard (any thread): fetch it if it is the newest version."""
        if not isinstance(msg, EstimateAnnounce) or self._stop.is_set():
            return
        with self._lock:
            known = max(
                self.version,
                self._current.version if self._current is not None else 0,
                self._pending.version if self._pending is not None else 0,
            )
            if msg.version <= known:
                return
            self._counts["announced"] += 1
            self._pending = msg
            start = not self._running
            self._running = True
        if start:
            self._worker(self._run)

    def close(self) -> None:
        """Stop fetching (a query in flight ends by its timeout)."""
        self._stop.set()

    def snapshot(self) -> dict[str, Any]:
        """The counts (:data:`RECEIVER_COUNTS`), the version held and the one on its way."""
        with self._lock:
            cur = self._current
            out: dict[str, Any] = dict(self._counts)
            out["version"] = self.version
            out["fetching"] = None if cur is None else cur.version
            out["held_bytes"] = 0 if cur is None else cur.fetch.held_bytes
        return out

    # ------------------------------------------------------------------ the worker
    def _next(self) -> _Fetch | None:
        """The fetch to work on now (with the lock held), after the supersede rule."""
        cur, new = self._current, self._pending
        if new is not None and cur is not None:
            half = 2 * cur.fetch.held_bytes >= cur.fetch.announce.size_bytes
            if (cur.superseder or half) and not cur.stalled:
                return cur
            self._counts["superseded"] += 1
            log.info("estimate v%d: superseded by v%d after %d of %d bytes", cur.version,
                     new.version, cur.fetch.held_bytes, cur.fetch.announce.size_bytes)  # fmt: skip
            cur = None
            superseder = True
        else:
            superseder = False
        if cur is None and new is not None:
            cur = _Fetch(ChunkFetch(new, EstimateChunk, estimate_chunk_key), superseder,
                         self._clock())  # fmt: skip
            self._pending = None
        self._current = cur
        return cur

    def _run(self) -> None:
        backoff = 0.25
        while not self._stop.is_set():
            with self._lock:
                job = self._next()
                if job is None:
                    self._running = False
                    return
            f = job.fetch
            index = f.missing[0]
            before = (f.bytes_received, f.bad_chunks, f.misses)
            try:
                ok = f.fetch_one(self._t, index, timeout=self.chunk_timeout_s)
            except BusError as e:  # the node is closing, or the query could not be sent
                log.warning("estimate v%d: chunk %d: %s", job.version, index, e)
                ok = False
            with self._lock:
                c = self._counts
                c["bytes"] += f.bytes_received - before[0]
                c["bad_chunks"] += f.bad_chunks - before[1]
                c["misses"] += f.misses - before[2]
                c["chunks"] += ok
            job.stalled = not ok
            if ok:
                backoff = 0.25
                job.last_progress = self._clock()
                if job.fetch.complete:
                    self._finish(job)
                continue
            if self._clock() - job.last_progress > self.give_up_s:
                self._drop(job, f"no chunk for {self.give_up_s:g} s")
                continue
            self._stop.wait(backoff)
            backoff = min(2 * backoff, 2.0)
        with self._lock:
            self._running = False

    def _finish(self, job: _Fetch) -> None:
        a = job.fetch.announce
        assert isinstance(a, EstimateAnnounce)
        try:
            blob = job.fetch.data()
        except BusError as e:  # the chunks were forgotten: the next round fetches them again
            log.warning("estimate v%d: %s", job.version, e)
            with self._lock:
                self._counts["bad_files"] += 1
            job.bad_files += 1
            if job.bad_files >= 2:  # the same bad file again: the server's copy is bad
                self._drop(job, "its chunks twice did not make the announced file")
            return
        key = estimate_announce_key(a.mission)
        try:
            est = unpack_estimate(blob, unpacked_bytes=a.unpacked_bytes)
            if (est.version, est.src, est.mission) != (a.version, a.src, a.mission):
                raise DecodeError("value", f"the file holds v{est.version} from {est.src}",
                                  msg_type=FloodEstimate.TAG)  # fmt: skip
        except DecodeError as e:
            self._t.stats.record(e, key=key, expected=FloodEstimate)
            self._drop(job, str(e))
            return
        with self._lock:
            newer = self._pending is not None
            self._counts["fetched"] += 1
            self._counts["finished_over_newer"] += newer
            self.version = max(self.version, job.version)
            self._current = None
        log.info("estimate v%d: %d bytes in %d chunks", a.version, a.size_bytes, a.n_chunks)
        try:
            self._on_estimate(key, est)
        except Exception:  # the receiver goes on with the next version
            log.exception("estimate v%d: the handler raised", a.version)

    def _drop(self, job: _Fetch, why: str) -> None:
        log.warning("estimate v%d: given up: %s", job.version, why)
        with self._lock:
            self._counts["failed"] += 1
            if self._current is job:
                self._current = None


class _Handle:
    def __init__(self, sub: Subscription, receiver: EstimateReceiver) -> None:
        self._sub, self._receiver = sub, receiver

    def close(self) -> None:
        self._receiver.close()
        self._sub.close()
