"""The publishers a node declared on one Zenoh session, by key, each made on first use.

:class:`~swarm.bus.node.BusNode` keeps one :class:`SessionPublishers` per
session: when it re-opens its session (:meth:`~swarm.bus.node.BusNode.reopen`)
it closes the old set and starts a new one, and a publication that raced with
the re-open (:class:`StalePublishers`) is sent again on the new set.

Plain publishers (state) are best effort with congestion control DROP; reliable
ones (events, estimates) are ``zenoh.ext.AdvancedPublisher`` s with a cache,
heartbeats and publisher detection, congestion control BLOCK. The first use of
a reliable key waits up to ``first_match_s`` for a matching subscriber
(:meth:`SessionPublishers.reliable`).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import zenoh
import zenoh.ext as zext

from swarm.messages import Message

__all__ = ["SessionPublishers", "StalePublishers"]

log = logging.getLogger(__name__)


class StalePublishers(Exception):  # internal: always caught by the node
    """The session of these publishers was closed (the node re-opened it, or closed).

    Internal to the bus: :class:`~swarm.bus.node.BusNode` catches it and uses the new
    session's publishers, or raises :class:`~swarm.bus.transport.BusError`.
    """


class SessionPublishers:
    """The plain and reliable publishers of one session.

    Parameters
    ----------
    session : zenoh.Session
    reliable_cache : int
        Samples cached per reliable key (1 for a type that may exceed 1 MiB).
    heartbeat_s : float
        Heartbeat period of reliable publishers, s.
    first_match_s : float
        Longest wait of the first reliable publication on a key for a subscriber, s.
    """

    def __init__(
        self,
        session: zenoh.Session,
        *,
        reliable_cache: int,
        heartbeat_s: float,
        first_match_s: float,
    ) -> None:
        self._session = session
        self._cache = reliable_cache
        self._heartbeat_s = heartbeat_s
        self._first_match_s = first_match_s
        self._lock = threading.Lock()
        self._closed = False
        self._plain: dict[str, zenoh.Publisher] = {}
        self._reliable: dict[str, zext.AdvancedPublisher] = {}
        self._ready: dict[str, threading.Event] = {}

    def _check(self) -> None:
        if self._closed:
            raise StalePublishers("the publishers' session is closed")

    def plain(self, key: str) -> zenoh.Publisher:
        """The best-effort publisher of ``key``."""
        with self._lock:
            self._check()
            pub = self._plain.get(key)
            if pub is None:
                pub = self._plain[key] = self._session.declare_publisher(
                    key,
                    congestion_control=zenoh.CongestionControl.DROP,
                    reliability=zenoh.Reliability.BEST_EFFORT,
                    express=True,
                )
            return pub

    def wait_matching(self, key: str, timeout: float) -> bool:
        """Wait until some subscriber matches ``key``; whether one did within ``timeout`` s."""
        pub = self.plain(key)
        matched = threading.Event()
        listener = pub.declare_matching_listener(
            lambda status: matched.set() if status.matching else None
        )
        try:
            # matching_status is a MatchingStatus object (always truthy), not a bool
            status: Any = pub.matching_status
            return bool(status.matching) or matched.wait(timeout)
        finally:
            listener.undeclare()

    def reliable(self, key: str, cls: type[Message]) -> zext.AdvancedPublisher:
        """The reliable publisher of ``key`` for messages of ``cls``.

        Its first use declares it and waits up to ``first_match_s`` for a
        matching subscriber: zenoh-ext cannot recover a first sample a
        subscriber never saw when a later one overtakes the history reply.
        Later uses wait until that first wait is over.
        """
        first = False
        with self._lock:
            self._check()
            pub = self._reliable.get(key)
            if pub is None:
                first = True
                cache = 1 if cls.MAX_BYTES > (1 << 20) else self._cache
                pub = self._reliable[key] = zext.declare_advanced_publisher(
                    self._session,
                    key,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE,
                    cache=zext.CacheConfig(
                        cache,
                        replies_config=zext.RepliesConfig(
                            congestion_control=zenoh.CongestionControl.BLOCK
                        ),
                    ),
                    sample_miss_detection=zext.MissDetectionConfig(
                        heartbeat=self._heartbeat_s, sporadic_heartbeat=None
                    ),
                    publisher_detection=True,
                )
                self._ready[key] = threading.Event()
            ready = self._ready[key]
        if not first:
            ready.wait()
            self._check()
            return pub
        try:
            t0 = time.monotonic()
            matched = self.wait_matching(key, self._first_match_s)
            log.info(
                "first reliable sample on %s: %s after %.3f s",
                key,
                "subscriber known" if matched else "no subscriber",
                time.monotonic() - t0,
            )
        finally:
            ready.set()
        return pub

    def close(self) -> None:
        """Undeclare every publisher (idempotent); later uses raise :class:`StalePublishers`."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            pubs: list[zenoh.Publisher | zext.AdvancedPublisher] = [
                *self._plain.values(),
                *self._reliable.values(),
            ]
            self._plain.clear()
            self._reliable.clear()
            for ready in self._ready.values():
                ready.set()
            self._ready.clear()
        for pub in pubs:
            try:
                pub.undeclare()
            except zenoh.ZError as e:
                log.debug("while closing a publisher: %s", e)
