"""The receiving path of a subscription: inbox thread, key check, decode, de-duplication.

Zenoh callbacks only copy the payload into the subscription's :class:`Inbox`
(a ring for best-effort subscriptions, a FIFO for reliable ones); one thread
per subscription decodes it against the type its key carries
(:func:`swarm.bus.keys.parse_key`, :func:`decode_on`), counts and drops bad
payloads (:class:`~swarm.messages.DecodeStats`: the handler never sees them),
drops duplicates, and calls the handler (:class:`Receiver`). An exception in a
handler is logged and counted; it never stops the node. :class:`Handle` is the
:class:`~swarm.bus.transport.Subscription` that undeclares a subscription's
parts; :func:`key_expr` checks a selector.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from swarm.bus.keys import KeyExprError, parse_key
from swarm.bus.transport import BusCounters, MessageHandler
from swarm.messages import DecodeError, DecodeStats, Message, Payload

__all__ = ["Handle", "Inbox", "Receiver", "decode_on", "key_expr"]

log = logging.getLogger(__name__)

_T = TypeVar("_T")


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


class Inbox(Generic[_T]):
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


class Handle:
    """A :class:`Subscription` closing a list of parts once.

    ``declare(session)``, when given, makes the Zenoh side of the subscription
    on ``session`` and returns its undeclare callables: it runs at once on
    ``session``, and again on the new session when the node re-opens
    (:meth:`redeclare`). ``parts`` are the parts that outlive a session (the
    inbox thread); they are closed after the Zenoh side.
    """

    def __init__(
        self,
        name: str,
        parts: list[Callable[[], Any]],
        *,
        declare: Callable[[Any], list[Callable[[], Any]]] | None = None,
        session: Any = None,
    ) -> None:
        self.name = name
        self._parts = parts
        self._declare = declare
        self._zenoh: list[Callable[[], Any]] = [] if declare is None else declare(session)
        self._lock = threading.Lock()
        self._closed = False
        self.on_close: Callable[[Handle], None] | None = None

    def redeclare(self, session: Any) -> None:
        """Make the Zenoh side again on ``session`` (the old one went with its session)."""
        with self._lock:
            if self._closed or self._declare is None:
                return
            self._zenoh = self._declare(session)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            parts = [*self._zenoh, *self._parts]
        for part in parts:
            try:
                part()
            except zenoh.ZError as e:  # already undeclared with the session
                log.debug("%s: while closing: %s", self.name, e)
        if self.on_close is not None:
            self.on_close(self)

    @property
    def closed(self) -> bool:
        return self._closed


def key_expr(selector: str, what: str) -> zenoh.KeyExpr:
    """``selector`` as a Zenoh key expression; :class:`KeyExprError` naming ``what`` if not one."""
    if not isinstance(selector, str):
        raise KeyExprError(f"{what}: expected a key expression string, got {selector!r}")
    try:
        return zenoh.KeyExpr(selector)
    except zenoh.ZError as e:
        raise KeyExprError(f"{what} {selector!r} is not a valid key expression: {e}") from None
