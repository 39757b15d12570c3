"""One swarm node on the Zenoh bus; the bus's names (transport, receive, links, transfer) in one place.

A :class:`BusNode` wraps one Zenoh session (the node is an in-process router,
see :mod:`swarm.bus.config`) and offers the few operations the ground station,
the agents and the world need; they depend on the :class:`Transport`
protocol only, so their unit tests run over :class:`swarm.bus.memory.MemoryBus`.

Channels
    :meth:`BusNode.publish` is for state (``agent/<id>/state``): a plain
    publisher, best effort, congestion control DROP; a lost sample is replaced
    by the next one. :meth:`BusNode.publish_reliable` is for events and
    estimates: a ``zenoh.ext.AdvancedPublisher`` with a cache, heartbeats and
    publisher detection, congestion control BLOCK; an
    ``AdvancedSubscriber`` (history for late joiners, heartbeat recovery, miss
    detection) gets back what was published while a link was dying. Every
    subscription still drops duplicates by ``(key, src, seq)``.

Presence
    A node declares the liveliness token ``alive/<role>/<id>``
    (:meth:`BusNode.announce`); :class:`~swarm.bus.links.LinkMonitor` tells
    ``"direct"``, ``"relayed"`` or ``"lost"`` per peer, and how long a link
    has been up without its peer's declarations (:meth:`BusNode.deaf_s`,
    :meth:`BusNode.unheard_s`: a Zenoh routing bug, docs/zenoh-bugs.md).

Re-opening
    :meth:`BusNode.reopen` closes the session and opens a new one (a new Zenoh
    id) with everything declared again; the agents' uplink watchdog
    (:mod:`agents.watchdog`) does so when a link is up but dead.

The parts, by job (every name is also importable from this module):

- :mod:`swarm.bus.transport`: the :class:`Transport` protocol, its types and
  errors, :class:`BusCounters`, :class:`SequenceCounter` and the checks on what
  is sent (:func:`check_outgoing`, :func:`request_payload`);
- :mod:`swarm.bus.receive`: the receiving path (inbox thread, decode,
  de-duplication, handler: :class:`Receiver`, :func:`decode_on`);
- :mod:`swarm.bus.links`: :class:`LinkMonitor`;
- :mod:`swarm.bus.publishers`: the publishers of one session, made on first use
  (:class:`~swarm.bus.publishers.SessionPublishers`);
- :mod:`swarm.bus.queries`: answering a query, reading its replies;
- :mod:`swarm.bus.transfer`: database transfer in chunks
  (:func:`database_chunks`, :func:`serve_database`, :func:`fetch_database`);
- this module: :class:`BusNode`, the Zenoh session, its channels and its re-opening.

Errors::

    SwarmError
    ├── BusError            the bus refused an operation (closed node, payload
    │                       over the message size, incomplete transfer)
    └── InputError
        ├── BusConfigError  bad settings; a listen endpoint that cannot open
        ├── KeyExprError    a key outside the key space
        └── MessageError    a message that does not fit its key
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Self

import zenoh
import zenoh.ext as zext

from swarm.bus.config import BusConfig, BusConfigError, open_session, zenoh_id
from swarm.bus.keys import KeyExprError, alive_key, alive_selector, parse_key
from swarm.bus.links import LinkMonitor
from swarm.bus.publishers import SessionPublishers, StalePublishers
from swarm.bus.queries import answer_query, read_replies
from swarm.bus.receive import Handle, Inbox, Receiver, decode_on, key_expr
from swarm.bus.transfer import (
    DEFAULT_CHUNK_BYTES,
    database_chunks,
    fetch_database,
    serve_database,
)
from swarm.bus.transport import (
    COUNTERS,
    LINK_STATES,
    BusCounters,
    BusError,
    LinkState,
    MessageHandler,
    QueryHandler,
    SequenceCounter,
    Subscription,
    Transport,
    check_outgoing,
    request_payload,
)
from swarm.messages import (
    MAX_PAYLOAD_BYTES,
    DecodeStats,
    Message,
)

__all__ = [
    "COUNTERS",
    "DEFAULT_CHUNK_BYTES",
    "LINK_STATES",
    "BusCounters",
    "BusError",
    "BusNode",
    "LinkMonitor",
    "LinkState",
    "MessageHandler",
    "QueryHandler",
    "Receiver",
    "SequenceCounter",
    "Subscription",
    "Transport",
    "check_outgoing",
    "database_chunks",
    "decode_on",
    "fetch_database",
    "request_payload",
    "serve_database",
]

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- the node


@dataclass(frozen=True)
class _Tuning:
    dedup_size: int
    reliable_cache: int
    heartbeat_s: float
    first_match_s: float
    ring_size: int
    fifo_size: int


class BusNode:
    """One swarm node: a Zenoh session (an in-process router) and the swarm's channels.

    Parameters
    ----------
    config : BusConfig
        Endpoints and link settings.
    mission : str
        Mission id.
    node_id : str
        This node's id (also fixes its Zenoh id, :func:`~swarm.bus.config.zenoh_id`).
    role : str
        Role of the liveliness token (``"ground"``, ``"agent"``, ``"world"``).
    announce : bool
        Declare the liveliness token now. Pass False to declare subscriptions
        and queryables first and call :meth:`announce` when ready, so that a
        peer that sees the token (:meth:`LinkMonitor.wait_alive`) knows they
        are in place.
    dedup_size : int
        Message identities remembered per subscription for de-duplication.
    reliable_cache : int
        Samples cached per key by reliable publishers (for recovery and late
        joiners); a type whose payloads may exceed 1 MiB (the estimate)
        caches only the latest.
    heartbeat_s : float
        Heartbeat period of reliable publishers, s: a subscriber detects a
        lost last sample within about this time.
    first_match_s : float
        Longest wait of the first reliable publication on a key for a
        matching subscriber, s (:meth:`publish_reliable`).
    ring_size, fifo_size : int
        Inbox capacity of best-effort and reliable subscriptions.

    Raises
    ------
    BusConfigError
        A listen endpoint cannot be opened (port in use, ...), bad ids.

    Notes
    -----
    Use it as a context manager or call :meth:`close`. Callbacks of Zenoh
    never run user code: every subscription has its own thread.
    """

    def __init__(
        self,
        config: BusConfig,
        *,
        mission: str,
        node_id: str,
        role: str,
        announce: bool = True,
        dedup_size: int = 4096,
        reliable_cache: int = 1024,
        heartbeat_s: float = 0.5,
        first_match_s: float = 0.5,
        ring_size: int = 256,
        fifo_size: int = 65536,
    ) -> None:
        alive_key(mission, role, node_id)  # validates the ids
        if not math.isfinite(heartbeat_s) or heartbeat_s <= 0:
            raise ValueError(f"heartbeat_s: {heartbeat_s} is not > 0")
        if not math.isfinite(first_match_s) or first_match_s < 0:
            raise ValueError(f"first_match_s: {first_match_s} is not >= 0")
        for name, value in (
            ("dedup_size", dedup_size),
            ("reliable_cache", reliable_cache),
            ("ring_size", ring_size),
            ("fifo_size", fifo_size),
        ):
            if value < 1:
                raise ValueError(f"{name}: {value} < 1")
        self._tuning = _Tuning(
            dedup_size, reliable_cache, heartbeat_s, first_match_s, ring_size, fifo_size
        )
        self._config = config
        self._mission = mission
        self._node_id = node_id
        self._role = role
        self._max_bytes = min(config.max_message_bytes, MAX_PAYLOAD_BYTES)
        self._stats = DecodeStats(logger=log)
        self._counters = BusCounters()
        self._lock = threading.RLock()
        self._closed = False
        self._handles: list[Handle] = []
        self._token: zenoh.LivelinessToken | None = None
        self._announced = False
        self._security: Any = None
        acl = None
        if config.signing is not None:
            from swarm.security import PayloadSecurity, access_control
            from swarm.security.pki import KeysError

            try:
                self._security = PayloadSecurity.from_settings(
                    config.signing, mission=mission, node_id=node_id, role=role
                )
            except KeysError as exc:
                raise BusConfigError(f"signing: {exc}") from None
            if config.tls is not None:
                acl = access_control(self._security.verifier.roster, mission, role)
        self._acl = acl
        self._session = self._open_session()
        self._pubs = self._publishers_of(self._session)
        try:
            self._links = LinkMonitor(self._session, mission, node_id=node_id)
            if announce:
                self.announce()
        except BaseException:
            self._session.close()
            raise

    # ------------------------------------------------------------------ properties

    @property
    def node_id(self) -> str:
        """This node's id."""
        return self._node_id

    @property
    def mission(self) -> str:
        """The mission id."""
        return self._mission

    @property
    def role(self) -> str:
        """The role of this node's liveliness token."""
        return self._role

    @property
    def config(self) -> BusConfig:
        """The settings the session was opened with."""
        return self._config

    @property
    def stats(self) -> DecodeStats:
        """Bad payloads received by every subscription and query of this node."""
        return self._stats

    @property
    def counters(self) -> BusCounters:
        """Published, delivered, duplicate, missed, ... counts."""
        return self._counters

    @property
    def links(self) -> LinkMonitor:
        """Direct / relayed / lost per peer."""
        return self._links

    @property
    def session(self) -> zenoh.Session:
        """The Zenoh session (for what this class does not wrap)."""
        self._check_open()
        return self._session

    @property
    def zid(self) -> str:
        """This node's Zenoh id (a new one after each :meth:`reopen`)."""
        return str(self._session.zid())

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise BusError(f"bus node {self._node_id!r} is closed")

    # ------------------------------------------------------------------ presence

    def announce(self) -> None:
        """Declare this node's liveliness token ``alive/<role>/<id>`` (idempotent)."""
        with self._lock:
            self._check_open()
            self._announced = True
            if self._token is None:
                self._token = self._session.liveliness().declare_token(self._token_key)

    def link_state(self, peer: str) -> LinkState:
        """``"direct"``, ``"relayed"`` or ``"lost"`` for node ``peer`` (:class:`LinkMonitor`)."""
        return self._links.state(peer)

    def watch_alive(
        self, handler: Callable[[str, str, bool], None], *, role: str | None = None
    ) -> Subscription:
        """Call ``handler(role, node, alive)`` when a liveliness token appears or goes.

        Tokens present already are reported first. ``role`` limits the watch
        to one role. Runs in its own thread, like a subscription.
        """
        self._check_open()
        selector = alive_selector(self._mission, role)

        def process(sample: tuple[str, bool]) -> None:
            key, alive = sample
            parsed = parse_key(key)
            assert parsed.role is not None and parsed.node is not None
            try:
                handler(parsed.role, parsed.node, alive)
            except Exception:
                self._counters.add("handler_errors")
                log.exception("liveliness handler raised on %s", key)

        inbox: Inbox[tuple[str, bool]] = Inbox(
            f"alive:{selector}", process, maxlen=self._tuning.fifo_size, counters=self._counters
        )

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            try:
                parse_key(key)
            except KeyExprError:
                return
            inbox.put((key, sample.kind == zenoh.SampleKind.PUT))

        def declare(session: zenoh.Session) -> list[Callable[[], Any]]:
            sub = session.liveliness().declare_subscriber(selector, on_sample, history=True)
            return [sub.undeclare]

        return self._declare(f"alive {selector}", declare, inbox)

    # ------------------------------------------------------------------ publishing

    def wait_matching(self, key: str, *, timeout: float) -> bool:
        """Wait until some subscriber (this node's included) matches concrete ``key``.

        Returns whether one did within ``timeout`` s. For a best-effort
        publisher whose first sample matters (:meth:`LinkMonitor.wait_alive`
        explains why a liveliness token alone is not enough).

        Raises
        ------
        KeyExprError
            ``key`` is not a key of the key space.
        BusError
            The node is closed.
        """
        parse_key(key)
        for _ in range(2):
            self._check_open()
            pubs = self._pubs
            try:
                return pubs.wait_matching(key, timeout)
            except StalePublishers:
                with self._lock:  # a re-open under way holds it: wait for its end
                    self._check_open()
                    if pubs is self._pubs:
                        raise BusError(f"bus node {self._node_id!r}: publishers closed") from None
        raise BusError(f"wait on {key!r} failed: the session was re-opened twice")

    def publish(self, key: str, msg: Message) -> None:
        """Send state on concrete ``key``: best effort, congestion control DROP.

        Raises
        ------
        KeyExprError, MessageError
            ``msg`` does not fit ``key`` (:func:`check_outgoing`).
        BusError
            Too large for the links, or the node is closed.
        """
        payload = check_outgoing(key, msg, max_bytes=self._max_bytes, security=self._security)
        self._put(key, payload, lambda pubs: pubs.plain(key))

    def publish_reliable(self, key: str, msg: Message) -> None:
        """Send an event or estimate on concrete ``key``: cached, heartbeats, BLOCK.

        The publisher keeps the last ``reliable_cache`` samples of the key (1
        for a type that may exceed 1 MiB) for recovery and late joiners.

        The first call on a key declares the publisher and waits up to
        ``first_match_s`` for a matching subscriber before sending: zenoh-ext
        cannot recover a first sample a subscriber never saw when a later one
        overtakes the history reply (see :meth:`LinkMonitor.wait_alive` for
        why a subscriber may not be known yet). Without a subscriber the
        sample stays in the cache for late joiners.

        Raises
        ------
        KeyExprError, MessageError
            ``msg`` does not fit ``key`` (:func:`check_outgoing`).
        BusError
            Too large for the links, or the node is closed.
        """
        payload = check_outgoing(key, msg, max_bytes=self._max_bytes, security=self._security)
        self._put(key, payload, lambda pubs: pubs.reliable(key, type(msg)))

    def publish_raw(self, key: str, payload: bytes, *, reliable: bool = False) -> None:
        """Send bytes without any check (tests of receivers; never for real data)."""
        self._check_open()
        if reliable:
            self._session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        else:
            self._session.put(key, payload)

    def _put(
        self,
        key: str,
        payload: bytes,
        publisher: Callable[[SessionPublishers], zenoh.Publisher | zext.AdvancedPublisher],
    ) -> None:
        """Put ``payload`` on ``publisher(...)`` of this session's publishers; once more on the
        new session's if the node re-opened its session meanwhile."""
        for _ in range(2):
            self._check_open()
            pubs = self._pubs
            try:
                publisher(pubs).put(payload)
            except (zenoh.ZError, StalePublishers) as e:
                with self._lock:  # a re-open under way holds it: wait for its end
                    self._check_open()
                    if pubs is self._pubs:
                        raise BusError(f"publishing on {key!r} failed: {e}") from None
                continue  # re-opened meanwhile: once more on the new session
            self._counters.add("published")
            return
        raise BusError(f"publishing on {key!r} failed: the session was re-opened twice")

    # ------------------------------------------------------------------ subscribing

    def subscribe(
        self, selector: str, handler: MessageHandler, *, reliable: bool = True
    ) -> Subscription:
        """Call ``handler(key, msg)`` for every valid, new message on ``selector``.

        Parameters
        ----------
        selector : str
            A key or key expression with wildcards (``agents_selector(...)``).
        handler : MessageHandler
            Runs in the subscription's own thread, one message at a time, in
            order of arrival. Exceptions are logged and counted.
        reliable : bool
            True: an ``AdvancedSubscriber`` (history of reliable publishers
            present and joining later, heartbeat recovery, misses counted) and
            a FIFO inbox. False: a plain subscriber and a ring inbox that
            drops the oldest sample when the handler falls behind (state).

        Returns
        -------
        Subscription
            Close it to stop (closing the node closes it too).
        """
        ke = key_expr(selector, "selector")
        self._check_open()
        receiver = Receiver(
            handler,
            stats=self._stats,
            counters=self._counters,
            dedup_size=self._tuning.dedup_size,
            name=f"subscription {selector}",
            max_bytes=self._max_bytes,
            security=self._security,
        )
        inbox: Inbox[tuple[str, bytes]] = Inbox(
            f"sub:{selector}",
            lambda item: receiver(*item),
            maxlen=self._tuning.fifo_size if reliable else self._tuning.ring_size,
            counters=self._counters,
        )

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                inbox.put((str(sample.key_expr), sample.payload.to_bytes()))

        def on_miss(miss: zext.Miss) -> None:
            self._counters.add("missed", miss.nb)
            log.warning("%s: %d samples missed from %s", selector, miss.nb, miss.source)

        def declare(session: zenoh.Session) -> list[Callable[[], Any]]:
            if not reliable:
                return [session.declare_subscriber(ke, on_sample).undeclare]
            sub = zext.declare_advanced_subscriber(
                session,
                ke,
                on_sample,
                history=zext.HistoryConfig(detect_late_publishers=True),
                recovery=zext.RecoveryConfig(periodic_queries=None, heartbeat=True),
            )
            listener = sub.sample_miss_listener(on_miss)
            return [listener.undeclare, sub.undeclare]

        return self._declare(f"subscription {selector}", declare, inbox)

    # ------------------------------------------------------------------ queries

    def declare_queryable(self, key: str, handler: QueryHandler) -> Subscription:
        """Answer queries on ``key`` with the replies of ``handler(query_key_expr)``.

        Parameters
        ----------
        key : str
            Key expression served (wildcards allowed, e.g. ``chunks_selector(...)``).
        handler : QueryHandler
            Runs in the queryable's own thread with the query's key expression
            and its request message (None when the query carried none; a
            request that does not decode is counted in :attr:`stats` and
            answered with an error reply); returns (or yields) ``(key,
            message)`` pairs. Each reply key must be a concrete key that
            intersects the query (others are skipped with a warning). Replies
            go out with congestion control BLOCK, after the size check. An
            exception is logged, counted and sent back as an error reply.
        """
        ke = key_expr(key, "queryable key")
        self._check_open()

        def process(query: zenoh.Query) -> None:
            answer_query(
                query, handler, key=key, stats=self._stats, counters=self._counters,
                max_bytes=self._max_bytes, security=self._security,
            )  # fmt: skip

        inbox: Inbox[zenoh.Query] = Inbox(
            f"queryable:{key}", process, maxlen=self._tuning.fifo_size, counters=self._counters
        )

        def declare(session: zenoh.Session) -> list[Callable[[], Any]]:
            return [session.declare_queryable(ke, inbox.put, complete=True).undeclare]

        return self._declare(f"queryable {key}", declare, inbox)

    def query(
        self,
        selector: str,
        *,
        timeout: float = 10.0,
        request: Message | None = None,
        errors: list[str] | None = None,
    ) -> list[tuple[str, Message]]:
        """Ask every queryable on ``selector``; the valid replies ``(key, msg)``.

        ``request`` (checked against the size limit) travels with the query
        to the queryables' handlers. Blocks until every queryable has answered or ``timeout`` (s) ran out.
        Bad replies are counted in :attr:`stats` and left out; error replies
        are logged, counted as ``query_errors`` and their texts appended to
        ``errors`` when given. Replies are not
        de-duplicated (two queryables may both answer).

        Raises
        ------
        KeyExprError
            ``selector`` is not a key expression.
        BusError
            The node is closed or the query could not be sent.
        """
        ke = key_expr(selector, "selector")
        if not math.isfinite(timeout) or timeout <= 0:
            raise ValueError(f"timeout: {timeout} is not > 0")
        self._check_open()
        body = (
            None if request is None else request_payload(
                request, max_bytes=self._max_bytes, security=self._security, key=selector
            )
        )  # fmt: skip
        try:
            replies = self._session.get(
                ke,
                payload=body,
                timeout=timeout,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        except zenoh.ZError as e:
            self._check_open()
            raise BusError(f"query {selector!r} failed: {e}") from None
        return read_replies(
            replies, selector, stats=self._stats, counters=self._counters,
            max_bytes=self._max_bytes, security=self._security, errors=errors,
        )  # fmt: skip

    def get(
        self, selector: str, *, timeout: float = 10.0, request: Message | None = None
    ) -> list[tuple[str, Message]]:
        """Same as :meth:`query` (Zenoh's name for it)."""
        return self.query(selector, timeout=timeout, request=request)

    # ------------------------------------------------------------------ lifecycle

    def _declare(
        self,
        name: str,
        declare: Callable[[zenoh.Session], list[Callable[[], Any]]],
        inbox: Inbox[Any],
    ) -> Handle:
        """A handle whose Zenoh side ``declare`` makes now, and again after :meth:`reopen`."""
        with self._lock:
            self._check_open()
            try:
                handle = Handle(name, [inbox.close], declare=declare, session=self._session)
            except BaseException:
                inbox.close()
                raise
            return self._register(handle)

    def _publishers_of(self, session: zenoh.Session) -> SessionPublishers:
        t = self._tuning
        return SessionPublishers(
            session,
            reliable_cache=t.reliable_cache,
            heartbeat_s=t.heartbeat_s,
            first_match_s=t.first_match_s,
        )

    def _open_session(self) -> zenoh.Session:
        """A session with a new Zenoh id (and the token key that carries it)."""
        self._zid = zenoh_id(self._mission, self._node_id, secrets.token_hex(8))
        self._token_key = alive_key(self._mission, self._role, self._node_id, self._zid)
        return open_session(self._config, zid=self._zid, access_control=self._acl)

    def deaf_s(self, peer: str) -> float:
        """How long a transport to ``peer`` has been open without its token, s (:meth:`LinkMonitor.deaf_s`)."""
        return self._links.deaf_s(peer)

    def unheard_s(self) -> float:
        """The longest a router's transport has been open with no token of it, s (:meth:`LinkMonitor.unheard_s`)."""
        return self._links.unheard_s()

    def reopen(self, reason: str, *, pause_s: float = 0.5, tries: int = 5) -> None:
        """Close the Zenoh session and open a new one (a new Zenoh id), with everything on it.

        A workaround for Zenoh routing bugs that leave a link up but dead
        (docs/zenoh-bugs.md): the subscriptions, queryables, alive watches and
        the liveliness token are declared again on the new session, publishers
        on their next use. The handles, their inbox threads and their
        de-duplication stay, so a handler never sees a message twice; what the
        new subscriptions get from the publishers' caches is counted as
        duplicates. A publication racing with the re-open is sent again on the
        new session. Samples in the old session's publisher caches are gone
        with it: reliable data must be re-sent by its owner (the agent's outbox
        does). Logged once at WARNING with ``reason``, counted as ``reopens``.

        The new session opens ``pause_s`` after the old one closed: a router
        that connects within about 0.1 s of another router closing its
        session to the same router gets none of that router's declarations.
        Opening is tried ``tries`` times, ``pause_s`` apart (a listen port
        still held).

        Raises
        ------
        BusError
            The node is closed, or no new session could be opened (the node
            is closed then).
        """
        with self._lock:
            self._check_open()
            old_zid = self._zid
            self._token = None
            self._pubs.close()
            self._session.close()
            error: BusConfigError | None = None
            for _ in range(max(1, tries)):
                time.sleep(pause_s)
                try:
                    session = self._open_session()
                    break
                except BusConfigError as e:
                    error = e
            else:
                self._closed = True
                handles, self._handles = list(self._handles), []
                log.error("bus node %s: could not re-open its session: %s", self._node_id, error)
                for handle in handles:
                    handle.on_close = None
                    handle.close()
                self._links.close()
                raise BusError(f"bus node {self._node_id!r}: re-open failed: {error}")
            self._session = session
            self._pubs = self._publishers_of(session)
            self._links.attach(session)
            for handle in self._handles:
                try:
                    handle.redeclare(session)
                except zenoh.ZError as e:  # not expected: say which one is gone
                    self._counters.add("handler_errors")
                    log.error(
                        "bus node %s: %s not declared again: %s", self._node_id, handle.name, e
                    )
            if self._announced:
                self._token = session.liveliness().declare_token(self._token_key)
            self._counters.add("reopens")
        log.warning(
            "bus node %s: Zenoh session re-opened (zid %s -> %s): %s",
            self._node_id, old_zid, self._zid, reason,
        )  # fmt: skip

    def _register(self, handle: Handle) -> Handle:
        self._handles.append(handle)
        handle.on_close = self._forget
        return handle

    def _forget(self, handle: Handle) -> None:
        with self._lock:
            if handle in self._handles:
                self._handles.remove(handle)

    def close(self) -> None:
        """Undeclare everything, stop the subscription threads, close the session.

        Idempotent; safe to call from a handler.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            handles = list(self._handles)
            self._handles.clear()
            token, self._token = self._token, None
        for handle in handles:
            handle.on_close = None
            handle.close()
        self._pubs.close()
        if token is not None:
            try:
                token.undeclare()
            except zenoh.ZError as e:
                log.debug("while closing the liveliness token: %s", e)
        self._links.close()
        self._session.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"BusNode({self._mission}/{self._node_id}, role={self._role}, {state})"


if TYPE_CHECKING:

    def _is_transport(node: BusNode) -> Transport:  # checked by mypy only
        return node
