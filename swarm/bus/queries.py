"""The query side of a node: one query answered by a queryable, and the replies a query got.

:class:`~swarm.bus.node.BusNode` declares the queryables and sends the
queries; the checks on both ends live here: :func:`answer_query` (the request
opened and decoded, the handler's replies checked and sent, every failure an
error reply) and :func:`read_replies` (each reply decoded against its key's
type, error replies counted and logged).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Any

import zenoh

from swarm.bus.receive import decode_on, key_expr
from swarm.bus.transport import BusCounters, BusError, QueryHandler, check_outgoing
from swarm.errors import SwarmError
from swarm.messages import DecodeError, DecodeStats, Message

__all__ = ["answer_query", "read_replies"]

log = logging.getLogger(__name__)


def _request(
    query: zenoh.Query, asked: str, stats: DecodeStats, max_bytes: int, security: Any
) -> Message | None:
    """The request message ``query`` carries (None: none); :class:`BusError` if it is bad."""
    if query.payload is None:
        return None
    raw = query.payload.to_bytes()
    if security is None:
        request = stats.decode(raw, key=asked, max_bytes=max_bytes)
    else:  # a request names no type by its key: open, then any type
        try:
            signer, raw = security.open(asked, raw)
        except DecodeError as e:
            stats.record(e, key=asked)
            raise BusError("the query's request is not signed by the mission") from None
        request = stats.decode(raw, key=asked, max_bytes=max_bytes)
        if request is not None:
            try:
                security.check(asked, signer, request, fresh=False)
            except DecodeError as e:
                stats.record(e, key=asked)
                request = None
    if request is None:
        raise BusError("the query's request message does not decode")
    return request


def answer_query(
    query: zenoh.Query,
    handler: QueryHandler,
    *,
    key: str,
    stats: DecodeStats,
    counters: BusCounters,
    max_bytes: int,
    security: Any,
) -> None:
    """Answer ``query`` (on the queryable of ``key``) with ``handler``'s replies.

    See :meth:`~swarm.bus.node.BusNode.declare_queryable`: a reply key outside
    the query is skipped with a warning; a refusal (:class:`SwarmError`) is one
    warning line, any other exception a logged traceback, and both an error
    reply; the query is dropped (final) in every case.
    """
    asked = str(query.key_expr)
    try:
        request = _request(query, asked, stats, max_bytes, security)
        for reply_key, msg in handler(asked, request):
            if not key_expr(reply_key, "reply key").intersects(asked):
                log.warning("queryable %s: reply key %s is outside query %s", key, reply_key, asked)
                continue
            payload = check_outgoing(reply_key, msg, max_bytes=max_bytes, security=security)
            query.reply(reply_key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
            counters.add("published")
    except SwarmError as e:  # a typed refusal (bad request): one line, no traceback
        counters.add("query_errors")
        log.warning("queryable %s refused query %s: %s", key, asked, e)
        _reply_err(query, e)
    except Exception as e:
        counters.add("query_errors")
        log.exception("queryable %s failed on query %s", key, asked)
        _reply_err(query, e)
    finally:
        query.drop()


def _reply_err(query: zenoh.Query, e: Exception) -> None:
    try:
        query.reply_err(f"{type(e).__name__}: {e}".encode())
    except zenoh.ZError:
        pass  # the querier is gone; nothing to tell


def read_replies(
    replies: Iterable[zenoh.Reply],
    selector: str,
    *,
    stats: DecodeStats,
    counters: BusCounters,
    max_bytes: int,
    security: Any,
    errors: list[str] | None = None,
) -> list[tuple[str, Message]]:
    """The valid ``(key, message)`` replies of a query on ``selector``, in arrival order.

    Bad replies are counted in ``stats`` and left out; error replies are
    logged, counted as ``query_errors`` and their texts appended to ``errors``.
    """
    out: list[tuple[str, Message]] = []
    for reply in replies:
        sample = reply.ok
        if sample is None:
            counters.add("query_errors")
            err = reply.err
            text = err.payload.to_string() if err is not None else "?"
            log.warning("query %s: error reply: %s", selector, text)
            if errors is not None:
                errors.append(text)
            continue
        key = str(sample.key_expr)
        msg = decode_on(
            key, sample.payload.to_bytes(), stats, max_bytes=max_bytes, security=security
        )
        if msg is not None:
            out.append((key, msg))
    return out
