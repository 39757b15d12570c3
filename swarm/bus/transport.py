"""The transport interface processes depend on, and what every transport shares.

:class:`Transport` is what the ground station, the agents and the world need
of the bus; :class:`~swarm.bus.node.BusNode` (Zenoh) and
:class:`~swarm.bus.memory.MemoryTransport` (unit tests) implement it. Both
count events in :class:`BusCounters`, number what they publish with a
:class:`SequenceCounter`, and check and encode what they send with
:func:`check_outgoing` and :func:`request_payload`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from typing import Any, Literal, Protocol

from swarm.bus.keys import KeyExprError, parse_key
from swarm.errors import SwarmError
from swarm.messages import (
    MAX_PAYLOAD_BYTES,
    DecodeStats,
    Message,
    MessageError,
    encode,
)

__all__ = [
    "COUNTERS",
    "LINK_STATES",
    "BusCounters",
    "BusError",
    "LinkState",
    "MessageHandler",
    "QueryHandler",
    "SequenceCounter",
    "Subscription",
    "Transport",
    "check_outgoing",
    "request_payload",
]

#: What :meth:`Transport.link_state` says about a peer.
LinkState = Literal["direct", "relayed", "lost"]
LINK_STATES: tuple[LinkState, ...] = ("direct", "relayed", "lost")
#: ``handler(key, message)``: called for every valid, new message of a subscription.
MessageHandler = Callable[[str, Message], None]
#: ``handler(key_expr, request)``: the replies ``(key, message)`` to a query on ``key_expr``;
#: ``request`` is the message the querier attached (None when none, or when it was invalid).
QueryHandler = Callable[[str, Message | None], Iterable[tuple[str, Message]]]
#: The counters of :class:`BusCounters`.
COUNTERS = (
    "published",  # messages sent (publish, publish_reliable, query replies)
    "delivered",  # messages handed to a handler
    "duplicates",  # messages dropped as already seen (same key, src, seq)
    "handler_errors",  # exceptions raised by handlers (logged)
    "missed",  # samples a reliable subscription reports as missed (not recovered)
    "overflow",  # samples dropped because a subscription's inbox was full
    "query_errors",  # error replies and failed query handlers
    "reopens",  # Zenoh sessions re-opened by a watchdog (BusNode.reopen, a dead link)
)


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
