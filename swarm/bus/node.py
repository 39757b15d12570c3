"""One swarm node on the Zenoh bus, and the transport interface processes depend on.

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

Receiving
    Zenoh callbacks only copy the payload into the subscription's inbox (a
    ring for best-effort subscriptions, a FIFO for reliable ones); one thread
    per subscription decodes it against the type its key carries
    (:func:`swarm.bus.keys.parse_key`), counts and drops bad payloads
    (:class:`~swarm.messages.DecodeStats`: the handler never sees them),
    drops duplicates, and calls the handler. An exception in a handler is
    logged and counted; it never stops the node.

Database transfer
    Large payloads (the PCE database) are served by a queryable in chunks
    (:func:`database_chunks`, :func:`serve_database`) and fetched with
    queries (:func:`fetch_database`), with congestion control BLOCK and the
    size checked against the link's ``max_message_size`` before sending.

Presence and links
    A node declares the liveliness token ``alive/<role>/<id>``
    (:meth:`BusNode.announce`). :class:`LinkMonitor` combines the transport
    events of the session (which peers have a direct link) with liveliness
    (which nodes are reachable at all, through relays too) into ``"direct"``,
    ``"relayed"`` or ``"lost"`` per peer.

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

import hashlib
import logging
import math
import queue
import secrets
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, Literal, Protocol, Self, TypeVar

import zenoh
import zenoh.ext as zext

from swarm.bus.config import BusConfig, BusConfigError, open_session, zenoh_id
from swarm.bus.keys import (
    KeyExprError,
    Topic,
    alive_key,
    alive_selector,
    chunk_key,
    chunks_selector,
    parse_key,
)
from swarm.errors import SwarmError
from swarm.messages import (
    MAX_CHUNK_BYTES,
    MAX_PAYLOAD_BYTES,
    DatabaseAnnounce,
    DatabaseChunk,
    DecodeError,
    DecodeStats,
    Message,
    MessageError,
    Payload,
    encode,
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

#: What :meth:`Transport.link_state` says about a peer.
LinkState = Literal["direct", "relayed", "lost"]
LINK_STATES: tuple[LinkState, ...] = ("direct", "relayed", "lost")
#: ``handler(key, message)``: called for every valid, new message of a subscription.
MessageHandler = Callable[[str, Message], None]
#: ``handler(key_expr, request)``: the replies ``(key, message)`` to a query on ``key_expr``;
#: ``request`` is the message the querier attached (None when none, or when it was invalid).
QueryHandler = Callable[[str, Message | None], Iterable[tuple[str, Message]]]
#: Chunk size of :func:`database_chunks`, bytes: 1 MiB takes 0.84 s on a 10 Mbit/s radio,
#: well under the 5 s after which a blocked sender closes the link.
DEFAULT_CHUNK_BYTES = 1 << 20
#: The counters of :class:`BusCounters`.
COUNTERS = (
    "published",  # messages sent (publish, publish_reliable, query replies)
    "delivered",  # messages handed to a handler
    "duplicates",  # messages dropped as already seen (same key, src, seq)
    "handler_errors",  # exceptions raised by handlers (logged)
    "missed",  # samples a reliable subscription reports as missed (not recovered)
    "overflow",  # samples dropped because a subscription's inbox was full
    "query_errors",  # error replies and failed query handlers
)

_T = TypeVar("_T")


class BusError(SwarmError):
    """The bus refused an operation: a closed node, a payload over the message size, ..."""


# ----------------------------------------------------------------------------- interface


class Subscription(Protocol):
    """A declared subscription or queryable; :meth:`close` undeclares it (idempotent)."""

    def close(self) -> None:
        """Stop receiving."""


class Transport(Protocol):
    """What a process needs of the bus (:class:`BusNode`, :class:`~swarm.bus.memory.MemoryTransport`)."""

    @property
    def node_id(self) -> str:
        """This node's id."""

    @property
    def mission(self) -> str:
        """The mission id."""

    @property
    def stats(self) -> DecodeStats:
        """Bad payloads received, counted by key, type and reason."""

    @property
    def counters(self) -> BusCounters:
        """Published, delivered, duplicate, ... counts (:data:`COUNTERS`)."""

    def publish(self, key: str, msg: Message) -> None:
        """Send state, best effort: a lost sample is replaced by the next one."""

    def publish_reliable(self, key: str, msg: Message) -> None:
        """Send an event or estimate: cached, recovered after losses, given to late joiners."""

    def subscribe(
        self, selector: str, handler: MessageHandler, *, reliable: bool = True
    ) -> Subscription:
        """Call ``handler(key, msg)`` for every valid, new message on ``selector``."""

    def declare_queryable(self, key: str, handler: QueryHandler) -> Subscription:
        """Answer queries on ``key`` (wildcards allowed) with ``handler(key_expr, request)``."""

    def query(
        self,
        selector: str,
        *,
        timeout: float = 10.0,
        request: Message | None = None,
        errors: list[str] | None = None,
    ) -> list[tuple[str, Message]]:
        """Ask the queryables on ``selector`` (with ``request`` attached); the valid replies.

        The text of each error reply is appended to ``errors`` when given.
        """

    def link_state(self, peer: str) -> LinkState:
        """``"direct"``, ``"relayed"`` or ``"lost"``: how node ``peer`` is reached."""

    def close(self) -> None:
        """Leave the bus (idempotent)."""


# ----------------------------------------------------------------------------- shared parts


class BusCounters:
    """Thread-safe event counters of a node (:data:`COUNTERS`)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._n = dict.fromkeys(COUNTERS, 0)

    def add(self, name: str, n: int = 1) -> None:
        """Add ``n`` to counter ``name``."""
        if name not in self._n:
            raise KeyError(f"unknown counter {name!r} (known: {', '.join(COUNTERS)})")
        with self._lock:
            self._n[name] += n

    def __getitem__(self, name: str) -> int:
        with self._lock:
            return self._n[name]

    def snapshot(self) -> dict[str, int]:
        """Every counter, as plain data."""
        with self._lock:
            return dict(self._n)


class SequenceCounter:
    """Sequence numbers for the ``seq`` header of one publisher; thread-safe.

    Parameters
    ----------
    start : int, optional
        First number. Default: the current unix time in microseconds, so that
        a restarted process does not reuse numbers its receivers have seen
        (they de-duplicate by source and sequence number).
    """

    def __init__(self, start: int | None = None) -> None:
        if start is None:
            start = time.time_ns() // 1000
        if isinstance(start, bool) or not isinstance(start, int) or not 0 <= start < 2**63:
            raise ValueError(f"start: {start!r} is not an integer in [0, 2**63)")
        self._next = start
        self._lock = threading.Lock()

    def __call__(self) -> int:
        """The next number."""
        with self._lock:
            n = self._next
            self._next += 1
            return n


class _Seen:
    """A bounded LRU set of message identities."""

    def __init__(self, size: int) -> None:
        self._size = size
        self._items: OrderedDict[tuple[str, str, int], None] = OrderedDict()

    def check_and_add(self, item: tuple[str, str, int]) -> bool:
        """Whether ``item`` was seen; remember it either way."""
        if item in self._items:
            self._items.move_to_end(item)
            return True
        self._items[item] = None
        if len(self._items) > self._size:
            self._items.popitem(last=False)
        return False


class Receiver:
    """The receiving path of one subscription: key check, decode, de-duplication, handler.

    Shared by :class:`BusNode` and the in-memory bus, so bad payloads are
    handled the same way on both.

    Parameters
    ----------
    handler : MessageHandler
        Called with ``(key, message)`` for every valid message not seen before.
    stats : DecodeStats
        Where bad payloads are counted.
    counters : BusCounters
        Where duplicates, deliveries and handler errors are counted.
    dedup_size : int
        Message identities ``(key, src, seq)`` remembered for de-duplication.
    name : str
        Name of the subscription in log messages.
    max_bytes : int, optional
        Largest payload decoded, bytes.
    """

    def __init__(
        self,
        handler: MessageHandler,
        *,
        stats: DecodeStats,
        counters: BusCounters,
        dedup_size: int = 4096,
        name: str = "",
        max_bytes: int | None = None,
        security: Any = None,
    ) -> None:
        if dedup_size < 1:
            raise ValueError(f"dedup_size: {dedup_size} < 1")
        self._security = security
        self._handler = handler
        self._stats = stats
        self._counters = counters
        self._seen = _Seen(dedup_size)
        self._name = name
        self._max_bytes = max_bytes
        self._lock = threading.Lock()

    def decode(self, key: str, payload: Payload) -> Message | None:
        """The message of ``payload`` on ``key``, or None (bad payload: counted and logged)."""
        return decode_on(
            key, payload, self._stats, max_bytes=self._max_bytes, security=self._security
        )

    def __call__(self, key: str, payload: Payload) -> bool:
        """Process one payload; whether the handler was called (and returned)."""
        msg = self.decode(key, payload)
        if msg is None:
            return False
        with self._lock:
            seen = self._seen.check_and_add((key, msg.src, msg.seq))
        if seen:
            self._counters.add("duplicates")
            return False
        try:
            self._handler(key, msg)
        except Exception:
            self._counters.add("handler_errors")
            log.exception(
                "handler of %s raised on %s from %s seq %d", self._name, key, msg.src, msg.seq
            )
            return False
        self._counters.add("delivered")
        return True


def decode_on(
    key: str,
    payload: Payload,
    stats: DecodeStats,
    *,
    max_bytes: int | None = None,
    security: Any = None,
    fresh: bool = True,
) -> Message | None:
    """Decode ``payload`` as the type ``key`` carries; None (counted in ``stats``) if bad.

    Besides :func:`~swarm.messages.decode`'s checks, a key outside the key
    space, a liveliness key (reason ``"type"``) and a message of another
    mission than the key's (reason ``"value"``; it has been counted as
    accepted by the decoder already) are rejected. With ``security`` (a
    :class:`~swarm.security.PayloadSecurity`) the payload must be an envelope
    signed by a node allowed to write ``key``, and the message fresh (unless
    ``fresh`` is False: a query's request).
    """
    try:
        parsed = parse_key(key)
    except KeyExprError as e:
        stats.record(DecodeError("type", f"no message type for this key: {e}"), key=key)
        return None
    expected = parsed.message_type
    if expected is None:
        stats.record(DecodeError("type", "a liveliness key carries no messages"), key=key)
        return None
    signer = None
    if security is not None:
        try:
            signer, payload = security.open(key, payload)
        except DecodeError as e:
            e.msg_type = e.msg_type or expected.TAG
            stats.record(e, key=key)
            return None
    msg = stats.decode(payload, expected, key=key, max_bytes=max_bytes)
    if msg is not None and signer is not None:
        try:
            security.check(key, signer, msg, fresh=fresh)
        except DecodeError as e:
            e.msg_type = expected.TAG
            stats.record(e, key=key)
            return None
    if msg is not None and msg.mission != parsed.mission:
        err = DecodeError(
            "value",
            f"mission {msg.mission!r} of the message is not the key's {parsed.mission!r}",
            field="mission",
            msg_type=expected.TAG,
        )
        stats.record(err, key=key)
        return None
    return msg


def request_payload(
    msg: Message, *, max_bytes: int = MAX_PAYLOAD_BYTES, security: Any = None, key: str = ""
) -> bytes:
    """Encode the request message of a query (any type), checking the links' size limit;
    sealed for ``key`` (the query's selector) with ``security``.

    Raises
    ------
    BusError
        The payload is over ``max_bytes``.
    """
    payload = encode(msg)
    if security is not None:
        payload = security.seal(key, payload)
    if len(payload) > max_bytes:
        raise BusError(
            f"{type(msg).__name__} request: payload of {len(payload)} bytes is over the "
            f"largest message of the links, {max_bytes} bytes"
        )
    return payload


def check_outgoing(
    key: str, msg: Message, *, max_bytes: int = MAX_PAYLOAD_BYTES, security: Any = None
) -> bytes:
    """Check that ``msg`` fits concrete key ``key`` and encode it.

    Parameters
    ----------
    key : str
        A concrete key of the key space.
    msg : Message
        The message to send.
    max_bytes : int
        Largest message the links carry, bytes (Zenoh drops larger ones silently).

    Returns
    -------
    bytes
        The payload.

    Raises
    ------
    KeyExprError
        ``key`` is not a key of the key space, or a liveliness key.
    MessageError
        ``msg`` is not the type ``key`` carries, of another mission, or too large for its type.
    BusError
        The payload is over ``max_bytes``.
    """
    parsed = parse_key(key)
    expected = parsed.message_type
    if expected is None:
        raise KeyExprError(f"key {key!r} is a liveliness key; it carries no messages")
    if type(msg) is not expected:
        raise MessageError(
            "type",
            f"{type(msg).__name__} cannot be sent on {key!r}, which carries {expected.__name__}",
        )
    if msg.mission != parsed.mission:
        raise MessageError(
            "value",
            f"{type(msg).__name__}.mission {msg.mission!r} is not the key's {parsed.mission!r}",
            field="mission",
        )
    payload = encode(msg)
    if security is not None:
        payload = security.seal(key, payload)
    if len(payload) > max_bytes:
        raise BusError(
            f"{type(msg).__name__} on {key!r}: payload of {len(payload)} bytes is over the "
            f"largest message of the links, {max_bytes} bytes"
        )
    return payload


class _Inbox(Generic[_T]):
    """A queue drained by one thread that calls ``fn(item)``; ``put`` never blocks.

    A full inbox (``maxlen`` items) drops its oldest item, counted as
    ``overflow``. Items sit in a bounded deque; a ``SimpleQueue`` of wake-up
    tokens wakes the thread (half the hand-off latency of a Condition).
    """

    _STOP = object()

    def __init__(
        self, name: str, fn: Callable[[_T], Any], *, maxlen: int, counters: BusCounters
    ) -> None:
        self._fn = fn
        self._name = name
        self._maxlen = maxlen
        self._counters = counters
        self._items: deque[_T] = deque(maxlen=maxlen)
        self._wake: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._closed = False
        self._warned = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, item: _T) -> None:
        if self._closed:
            return
        if len(self._items) >= self._maxlen:  # the append below drops the oldest
            self._counters.add("overflow")
            if not self._warned:
                self._warned = True
                log.warning("%s: inbox full (%d), dropping the oldest", self._name, self._maxlen)
        self._items.append(item)
        self._wake.put(None)

    def _run(self) -> None:
        while True:
            if self._wake.get() is self._STOP or self._closed:
                return
            try:
                item = self._items.popleft()
            except IndexError:  # dropped by an overflow; its token is left over
                continue
            try:
                self._fn(item)
            except Exception:  # fn handles its own errors; this is a last guard
                log.exception("%s: failure while processing an item", self._name)

    def close(self, timeout: float = 5.0) -> None:
        self._closed = True
        self._items.clear()
        self._wake.put(self._STOP)
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)


class _Handle:
    """A :class:`Subscription` closing a list of parts once."""

    def __init__(self, name: str, parts: list[Callable[[], Any]]) -> None:
        self.name = name
        self._parts = parts
        self._lock = threading.Lock()
        self._closed = False
        self.on_close: Callable[[_Handle], None] | None = None

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for part in self._parts:
            try:
                part()
            except zenoh.ZError as e:  # already undeclared with the session
                log.debug("%s: while closing: %s", self.name, e)
        if self.on_close is not None:
            self.on_close(self)

    @property
    def closed(self) -> bool:
        return self._closed


def _key_expr(selector: str, what: str) -> zenoh.KeyExpr:
    if not isinstance(selector, str):
        raise KeyExprError(f"{what}: expected a key expression string, got {selector!r}")
    try:
        return zenoh.KeyExpr(selector)
    except zenoh.ZError as e:
        raise KeyExprError(f"{what} {selector!r} is not a valid key expression: {e}") from None


# ----------------------------------------------------------------------------- links


class LinkMonitor:
    """How each peer is reached: ``"direct"``, ``"relayed"`` or ``"lost"``.

    ``"direct"``: this node has an open transport to the peer's Zenoh id
    (learnt from the peer's liveliness token; :func:`swarm.bus.config.zenoh_id`
    of the peer's node id for a token without one); the transport
    events listener reports a cut link once its lease runs out (about 1 s).
    ``"relayed"``: no direct transport, but the peer's liveliness token is
    seen, so routers relay for it. ``"lost"``: neither.

    Parameters
    ----------
    session : zenoh.Session
        The node's open session.
    mission : str
        Mission id (Zenoh ids and liveliness keys depend on it).
    node_id : str
        This node's id (always ``"direct"``, left out of :meth:`snapshot`).
    """

    def __init__(self, session: zenoh.Session, mission: str, *, node_id: str) -> None:
        self._mission = mission
        self._self = node_id
        self._cond = threading.Condition()
        self._direct: set[str] = set()
        self._alive: dict[str, set[str]] = {}
        self._known: set[str] = set()
        self._zids: dict[str, str] = {}
        self._closed = False
        # history=True reports the transports open already
        self._transports = session.info.declare_transport_events_listener(
            self._on_transport, history=True
        )
        self._liveliness = session.liveliness().declare_subscriber(
            alive_selector(mission), self._on_alive, history=True
        )

    # callbacks: set operations under a lock, nothing blocking
    def _on_transport(self, event: zenoh.TransportEvent) -> None:
        zid = str(event.transport.zid)
        with self._cond:
            if event.kind == zenoh.SampleKind.PUT:
                self._direct.add(zid)
            else:
                self._direct.discard(zid)
            self._cond.notify_all()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            parsed = parse_key(str(sample.key_expr))
        except KeyExprError:
            return
        if parsed.topic is not Topic.ALIVE or parsed.node is None or parsed.role is None:
            return
        with self._cond:
            roles = self._alive.setdefault(parsed.node, set())
            if sample.kind == zenoh.SampleKind.PUT:
                roles.add(parsed.role)
                self._known.add(parsed.node)
                if parsed.zid is not None:
                    self._zids[parsed.node] = parsed.zid  # this start's id
            else:
                roles.discard(parsed.role)
                if not roles:
                    del self._alive[parsed.node]
            self._cond.notify_all()

    def _zid(self, peer: str) -> str:
        zid = self._zids.get(peer)
        if zid is None:
            zid = self._zids[peer] = zenoh_id(self._mission, peer)
        return zid

    def _state(self, peer: str) -> LinkState:
        if peer == self._self or self._zid(peer) in self._direct:
            return "direct"
        if peer in self._alive:
            return "relayed"
        return "lost"

    def state(self, peer: str) -> LinkState:
        """How node ``peer`` is reached now.

        Raises
        ------
        BusConfigError
            ``peer`` is not a valid node id.
        """
        with self._cond:
            return self._state(peer)

    def roles(self, peer: str) -> frozenset[str]:
        """Roles under which ``peer`` holds a liveliness token now (empty: none seen)."""
        with self._cond:
            return frozenset(self._alive.get(peer, ()))

    def snapshot(self) -> dict[str, LinkState]:
        """The state of every node whose token was ever seen (for a status page)."""
        with self._cond:
            return {peer: self._state(peer) for peer in sorted(self._known - {self._self})}

    def wait_for(
        self, peer: str, states: LinkState | Iterable[LinkState], *, timeout: float
    ) -> bool:
        """Wait until ``peer``'s state is one of ``states``; whether it was within ``timeout`` s."""
        wanted = {states} if isinstance(states, str) else set(states)
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._state(peer) not in wanted:
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return False
                self._cond.wait(left)
            return True

    def wait_alive(self, peer: str, *, timeout: float, role: str | None = None) -> bool:
        """Wait until ``peer``'s liveliness token (of ``role``, if given) is seen.

        A node announces after declaring its subscriptions and queryables
        (:meth:`BusNode.announce`): this is the readiness wait. It is not a
        strict guarantee that this node's router knows those subscriptions
        yet: when a link opens, Zenoh sends the existing declarations in an
        order of its own (the token occasionally came first in the loopback
        tests). Reliable channels do not care (history recovers
        the first samples); a best-effort publisher that must not lose its
        first sample also waits with :meth:`BusNode.wait_matching`.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                roles = self._alive.get(peer, set())
                if roles and (role is None or role in roles):
                    return True
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return False
                self._cond.wait(left)

    def close(self) -> None:
        """Stop listening (idempotent)."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        for part in (self._transports, self._liveliness):
            try:
                part.undeclare()
            except zenoh.ZError as e:
                log.debug("link monitor: while closing: %s", e)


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
        self._zid = zenoh_id(mission, node_id, secrets.token_hex(8))
        self._token_key = alive_key(mission, role, node_id, self._zid)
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
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._reliable: dict[str, zext.AdvancedPublisher] = {}
        self._reliable_ready: dict[str, threading.Event] = {}
        self._handles: list[_Handle] = []
        self._token: zenoh.LivelinessToken | None = None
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
        self._session = open_session(config, zid=self._zid, access_control=acl)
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
        """This node's Zenoh id."""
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

        inbox: _Inbox[tuple[str, bool]] = _Inbox(
            f"alive:{selector}", process, maxlen=self._tuning.fifo_size, counters=self._counters
        )

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            try:
                parse_key(key)
            except KeyExprError:
                return
            inbox.put((key, sample.kind == zenoh.SampleKind.PUT))

        with self._lock:
            self._check_open()
            sub = self._session.liveliness().declare_subscriber(selector, on_sample, history=True)
            return self._register(_Handle(f"alive {selector}", [sub.undeclare, inbox.close]))

    # ------------------------------------------------------------------ publishing

    def _plain_publisher(self, key: str) -> zenoh.Publisher:
        with self._lock:
            self._check_open()
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._session.declare_publisher(
                    key,
                    congestion_control=zenoh.CongestionControl.DROP,
                    reliability=zenoh.Reliability.BEST_EFFORT,
                    express=True,
                )
                self._publishers[key] = pub
            return pub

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
        pub = self._plain_publisher(key)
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
        self._put(self._plain_publisher(key), key, payload)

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
        first = False
        with self._lock:
            self._check_open()
            pub = self._reliable.get(key)
            if pub is None:
                first = True
                cache = 1 if type(msg).MAX_BYTES > (1 << 20) else self._tuning.reliable_cache
                pub = zext.declare_advanced_publisher(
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
                        heartbeat=self._tuning.heartbeat_s, sporadic_heartbeat=None
                    ),
                    publisher_detection=True,
                )
                self._reliable[key] = pub
                self._reliable_ready[key] = threading.Event()
            ready = self._reliable_ready[key]
        if first:
            try:
                t0 = time.monotonic()
                matched = self.wait_matching(key, timeout=self._tuning.first_match_s)
                log.info(
                    "first reliable sample on %s: %s after %.3f s",
                    key,
                    "subscriber known" if matched else "no subscriber",
                    time.monotonic() - t0,
                )
            finally:
                ready.set()
        else:
            ready.wait()
        self._put(pub, key, payload)

    def publish_raw(self, key: str, payload: bytes, *, reliable: bool = False) -> None:
        """Send bytes without any check (tests of receivers; never for real data)."""
        self._check_open()
        if reliable:
            self._session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        else:
            self._session.put(key, payload)

    def _put(self, pub: zenoh.Publisher | zext.AdvancedPublisher, key: str, payload: bytes) -> None:
        try:
            pub.put(payload)
        except zenoh.ZError as e:
            self._check_open()
            raise BusError(f"publishing on {key!r} failed: {e}") from None
        self._counters.add("published")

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
        ke = _key_expr(selector, "selector")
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
        inbox: _Inbox[tuple[str, bytes]] = _Inbox(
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

        parts: list[Callable[[], Any]] = []
        with self._lock:
            self._check_open()
            try:
                if reliable:
                    sub = zext.declare_advanced_subscriber(
                        self._session,
                        ke,
                        on_sample,
                        history=zext.HistoryConfig(detect_late_publishers=True),
                        recovery=zext.RecoveryConfig(periodic_queries=None, heartbeat=True),
                    )
                    listener = sub.sample_miss_listener(on_miss)
                    parts += [listener.undeclare, sub.undeclare]
                else:
                    plain = self._session.declare_subscriber(ke, on_sample)
                    parts.append(plain.undeclare)
            except BaseException:
                inbox.close()
                raise
            parts.append(inbox.close)
            return self._register(_Handle(f"subscription {selector}", parts))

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
        ke = _key_expr(key, "queryable key")
        self._check_open()

        def process(query: zenoh.Query) -> None:
            asked = str(query.key_expr)
            try:
                request: Message | None = None
                if query.payload is not None:
                    raw = query.payload.to_bytes()
                    if self._security is None:
                        request = self._stats.decode(raw, key=asked, max_bytes=self._max_bytes)
                    else:  # a request names no type by its key: open, then any type
                        try:
                            signer, raw = self._security.open(asked, raw)
                        except DecodeError as e:
                            self._stats.record(e, key=asked)
                            raise BusError(
                                "the query's request is not signed by the mission"
                            ) from None
                        request = self._stats.decode(raw, key=asked, max_bytes=self._max_bytes)
                        if request is not None:
                            try:
                                self._security.check(asked, signer, request, fresh=False)
                            except DecodeError as e:
                                self._stats.record(e, key=asked)
                                request = None
                    if request is None:
                        raise BusError("the query's request message does not decode")
                for reply_key, msg in handler(asked, request):
                    if not _key_expr(reply_key, "reply key").intersects(asked):
                        log.warning(
                            "queryable %s: reply key %s is outside query %s", key, reply_key, asked
                        )
                        continue
                    payload = check_outgoing(
                        reply_key, msg, max_bytes=self._max_bytes, security=self._security
                    )
                    query.reply(
                        reply_key, payload, congestion_control=zenoh.CongestionControl.BLOCK
                    )
                    self._counters.add("published")
            except SwarmError as e:  # a typed refusal (bad request): one line, no traceback
                self._counters.add("query_errors")
                log.warning("queryable %s refused query %s: %s", key, asked, e)
                try:
                    query.reply_err(f"{type(e).__name__}: {e}".encode())
                except zenoh.ZError:
                    pass
            except Exception as e:
                self._counters.add("query_errors")
                log.exception("queryable %s failed on query %s", key, asked)
                try:
                    query.reply_err(f"{type(e).__name__}: {e}".encode())
                except zenoh.ZError:
                    pass  # the querier is gone; nothing to tell
            finally:
                query.drop()

        inbox: _Inbox[zenoh.Query] = _Inbox(
            f"queryable:{key}", process, maxlen=self._tuning.fifo_size, counters=self._counters
        )
        with self._lock:
            self._check_open()
            try:
                queryable = self._session.declare_queryable(ke, inbox.put, complete=True)
            except BaseException:
                inbox.close()
                raise
            return self._register(_Handle(f"queryable {key}", [queryable.undeclare, inbox.close]))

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
        ke = _key_expr(selector, "selector")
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
        out: list[tuple[str, Message]] = []
        for reply in replies:
            sample = reply.ok
            if sample is None:
                self._counters.add("query_errors")
                err = reply.err
                text = err.payload.to_string() if err is not None else "?"
                log.warning("query %s: error reply: %s", selector, text)
                if errors is not None:
                    errors.append(text)
                continue
            key = str(sample.key_expr)
            msg = decode_on(
                key, sample.payload.to_bytes(), self._stats, max_bytes=self._max_bytes,
                security=self._security,
            )  # fmt: skip
            if msg is not None:
                out.append((key, msg))
        return out

    def get(
        self, selector: str, *, timeout: float = 10.0, request: Message | None = None
    ) -> list[tuple[str, Message]]:
        """Same as :meth:`query` (Zenoh's name for it)."""
        return self.query(selector, timeout=timeout, request=request)

    # ------------------------------------------------------------------ lifecycle

    def _register(self, handle: _Handle) -> _Handle:
        self._handles.append(handle)
        handle.on_close = self._forget
        return handle

    def _forget(self, handle: _Handle) -> None:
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
            publishers: list[zenoh.Publisher | zext.AdvancedPublisher] = [
                *self._publishers.values(),
                *self._reliable.values(),
            ]
            self._publishers.clear()
            self._reliable.clear()
            for ready in self._reliable_ready.values():
                ready.set()
            self._reliable_ready.clear()
            token, self._token = self._token, None
        for handle in handles:
            handle.on_close = None
            handle.close()
        for pub in publishers:
            try:
                pub.undeclare()
            except zenoh.ZError as e:
                log.debug("while closing a publisher: %s", e)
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


# ----------------------------------------------------------------------------- database transfer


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
        Sequence numbers (e.g. a :class:`SequenceCounter`).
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
    sha = hashlib.sha256(data).hexdigest()
    n = -(-len(data) // chunk_size)
    announce = DatabaseAnnounce(
        src=src,
        seq=seq(),
        time=now(),
        mission=mission,
        sha256=sha,
        size_bytes=len(data),
        chunk_size=chunk_size,
        n_chunks=n,
        version=version,
    )
    view = memoryview(data)
    chunks = [
        DatabaseChunk.of(
            bytes(view[i * chunk_size : (i + 1) * chunk_size]),
            src=src,
            seq=seq(),
            time=now(),
            mission=mission,
            sha256=sha,
            index=i,
            n_chunks=n,
        )
        for i in range(n)
    ]
    return announce, chunks


def serve_database(transport: Transport, chunks: list[DatabaseChunk]) -> Subscription:
    """Serve ``chunks`` (of one file, as from :func:`database_chunks`) from a queryable.

    A query on ``chunks_selector(mission, sha256)`` gets every chunk, one on
    ``chunk_key(mission, sha256, i)`` gets chunk ``i``.
    """
    if not chunks:
        raise ValueError("chunks: nothing to serve")
    mission, sha = chunks[0].mission, chunks[0].sha256
    keyed = [(chunk_key(mission, sha, c.index), c) for c in chunks]

    def answer(asked: str, _request: Message | None) -> Iterator[tuple[str, Message]]:
        ke = zenoh.KeyExpr(asked)
        for key, chunk in keyed:
            if ke.intersects(key):
                yield key, chunk

    return transport.declare_queryable(chunks_selector(mission, sha), answer)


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
    mission, sha, n = announce.mission, announce.sha256, announce.n_chunks
    got: dict[int, bytes] = {}
    for attempt in range(retries + 1):
        if attempt:
            # a query no known queryable matches returns empty at once: give the
            # queryable's declaration time to arrive (it may trail the liveliness token)
            time.sleep(min(0.25 * 2 ** (attempt - 1), 2.0))
        for i in range(n):
            if i in got:
                continue
            for _, msg in transport.query(chunk_key(mission, sha, i), timeout=timeout):
                if (
                    isinstance(msg, DatabaseChunk)
                    and msg.sha256 == sha
                    and msg.index == i
                    and msg.n_chunks == n
                ):
                    got[i] = msg.data
                    break
        if len(got) == n:
            break
    if len(got) != n:
        missing = sorted(set(range(n)) - set(got))
        raise BusError(
            f"database {sha[:12]}: {len(missing)} of {n} chunks missing (first {missing[:5]})"
        )
    data = b"".join(got[i] for i in range(n))
    if len(data) != announce.size_bytes or hashlib.sha256(data).hexdigest() != sha:
        raise BusError(f"database {sha[:12]}: the chunks do not make the announced file")
    return data


if TYPE_CHECKING:

    def _is_transport(node: BusNode) -> Transport:  # checked by mypy only
        return node
