"""The agent's store-and-forward queue: every event stays on disk until the ground acknowledges it.

An agent :meth:`Outbox.put` s each drop and measurement (its encoded bytes)
before it publishes it, sends what :meth:`Outbox.due` gives, records each send
with :meth:`Outbox.mark_sent` (which schedules the next try with exponential
backoff) and removes an event from the queue when the ground's
:class:`~swarm.messages.Ack` names it (:meth:`Outbox.ack`). The queue is an
SQLite file in WAL mode with ``synchronous=FULL``: once ``put`` has returned the
event survives a ``kill -9`` of the agent (and a power cut), and an agent
restarted on the same file with the same id resumes where it stopped. With the
ground station's idempotent store (:mod:`ground_station.store`) this gives
exactly-once arrival after any outage: at-least-once sending, de-duplicated by
event id on the ground.

Events are keyed by ``(kind, msg_id)``; ``put`` of a known key is a no-op (the
first payload is kept), also after the key was acknowledged: an acknowledged
event leaves a small tombstone (its key and times; the payload is dropped), so a
restarted agent that replays its log cannot queue it again.

Retry pacing: after the ``n``-th send of an event, its next try is due
``min(max_delay_s, base_delay_s * 2**(n - 1))`` seconds later, shortened by a
random fraction up to ``jitter`` (so agents that lost the link together do not
retry in step). :meth:`Outbox.retry_now` makes every pending event due at once
(the link is back). Times are unix seconds given by the caller (they are stored
across restarts); a next-try time further ahead than ``max_delay_s`` (the clock
went back) counts as due.

Error classes::

    SwarmError
    ├── OutboxError            the queue failed at run time (I/O, used after close)
    │   └── OutboxFileError    also an InputError: a path or file that cannot be a queue
    └── InputError
        └── OutboxFileError    (the same class)
"""

from __future__ import annotations

import logging
import math
import os
import random
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm.durable import DurableFile, open_durable
from swarm.durable import one_line as _one_line
from swarm.errors import InputError, SwarmError
from swarm.messages import MAX_PAYLOAD_BYTES

__all__ = [
    "APPLICATION_ID",
    "SCHEMA_VERSION",
    "Outbox",
    "OutboxError",
    "OutboxFileError",
    "OutboxItem",
    "OutboxStats",
]

log = logging.getLogger(__name__)

#: Version of the queue's table layout written by this code.
SCHEMA_VERSION = 1
#: ``PRAGMA application_id`` of an outbox file (ASCII ``"FSOB"``).
APPLICATION_ID = 0x46534F42
#: How long a writer waits for another process's lock, seconds.
BUSY_TIMEOUT_S = 10.0
#: Longest ``kind`` and ``msg_id``, characters.
MAX_KEY_LEN = 256

_ITEM_COLUMNS = "seq, kind, msg_id, payload, put_at, attempts, last_sent_at, next_at"

_SCHEMA_V1 = (
    """CREATE TABLE schema_version (
        version INTEGER PRIMARY KEY,
        applied_at REAL NOT NULL)""",
    """CREATE TABLE meta (
        key TEXT PRIMARY KEY,
        value TEXT NOT NULL)""",
    """CREATE TABLE outbox (
        seq INTEGER PRIMARY KEY AUTOINCREMENT,
        kind TEXT NOT NULL,
        msg_id TEXT NOT NULL,
        payload BLOB NOT NULL,
        put_at REAL NOT NULL,
        attempts INTEGER NOT NULL DEFAULT 0,
        last_sent_at REAL,
        next_at REAL,
        acked_at REAL,
        UNIQUE (kind, msg_id))""",
    "CREATE INDEX outbox_pending ON outbox (seq) WHERE acked_at IS NULL",
)
_TABLES = frozenset({"schema_version", "meta", "outbox"})


# ----------------------------------------------------------------------------- errors


class OutboxError(SwarmError):
    """The outbox failed at run time (I/O error, used after close)."""


class OutboxFileError(OutboxError, InputError):
    """A path or file that cannot be used as an outbox (message names the path)."""


# ----------------------------------------------------------------------------- records


@dataclass(frozen=True)
class OutboxItem:
    """One queued event.

    Attributes
    ----------
    seq : int
        Queue position (insertion order, increasing).
    kind : str
        Event kind, e.g. ``"drop"`` or ``"measurement"``.
    msg_id : str
        Event id (unique within its kind).
    payload : bytes
        The bytes to send.
    put_at : float
        When it was queued, unix seconds.
    attempts : int
        Sends so far.
    last_sent_at, next_at : float or None
        Last send and next due time, unix seconds (None before the first send).
    """

    seq: int
    kind: str
    msg_id: str
    payload: bytes
    put_at: float
    attempts: int
    last_sent_at: float | None
    next_at: float | None


@dataclass(frozen=True)
class OutboxStats:
    """Counters of an outbox.

    Attributes
    ----------
    depth : int
        Events not yet acknowledged (persisted).
    acked : int
        Events acknowledged (persisted tombstones).
    put_new, put_duplicate : int
        ``put`` calls of this process that queued an event / found it known.
    acks, repeat_acks, unknown_acks : int
        Ids of ``ack`` calls of this process that removed a pending event /
        named one already acknowledged / named an id never queued.
    """

    depth: int
    acked: int
    put_new: int
    put_duplicate: int
    acks: int
    repeat_acks: int
    unknown_acks: int


# ----------------------------------------------------------------------------- opening


def _fail(path: object, what: str) -> OutboxFileError:
    return OutboxFileError(f"outbox {path}: {what}")


def _open(path: Path | str) -> sqlite3.Connection:
    """Open (creating if needed) the SQLite file in WAL mode with synchronous=FULL."""
    return open_durable(path, _fail, "queue file", busy_timeout_s=BUSY_TIMEOUT_S)


def _check_key(name: str, value: object) -> str:
    if not isinstance(value, str) or not 1 <= len(value) <= MAX_KEY_LEN:
        raise InputError(
            f"{name}: expected a string of 1 to {MAX_KEY_LEN} characters, got {value!r}"
        )
    return value


def _check_time(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{name}: expected a finite time, got {value!r}")
    return v


# ----------------------------------------------------------------------------- the queue


class Outbox(DurableFile):
    """A durable store-and-forward queue of an agent's outgoing events.

    Parameters
    ----------
    path : str or Path
        Queue file; created if missing (its folder must exist and be writable).
    owner : str, optional
        Agent id. A new file records it; opening a file of another owner
        raises :class:`OutboxFileError` (two agents must not share a queue).
    base_delay_s : float
        Wait after the first send before a retry, s (> 0).
    max_delay_s : float
        Cap of the backoff, s (>= ``base_delay_s``).
    jitter : float
        Fraction in [0, 1): each wait is shortened by ``jitter * U(0, 1)``.
    rng : random.Random, optional
        Source of the jitter (tests pass a seeded one).
    clock : callable, optional
        Unix seconds for ``put_at`` and ``acked_at``; default :func:`time.time`.

    Raises
    ------
    OutboxFileError
        (an :class:`~swarm.errors.InputError`) The folder does not exist or is
        not writable, the file is not an SQLite database or not an outbox, has
        a newer schema, or belongs to another owner.
    InputError
        A bad backoff setting.

    Notes
    -----
    Every call is one transaction, committed (fsynced) before it returns.
    One connection serves all threads under a lock: safe to call from any
    thread.
    """

    _error = OutboxError
    _label = "outbox"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        owner: str | None = None,
        base_delay_s: float = 1.0,
        max_delay_s: float = 60.0,
        jitter: float = 0.0,
        rng: random.Random | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        if not (math.isfinite(base_delay_s) and base_delay_s > 0):
            raise InputError(f"base_delay_s: expected > 0, got {base_delay_s}")
        if not (math.isfinite(max_delay_s) and max_delay_s >= base_delay_s):
            raise InputError(f"max_delay_s: expected >= base_delay_s, got {max_delay_s}")
        if not (math.isfinite(jitter) and 0.0 <= jitter < 1.0):
            raise InputError(f"jitter: expected in [0, 1), got {jitter}")
        if owner is not None:
            _check_key("owner", owner)
        self.path = Path(path)
        self.owner = owner
        self.base_delay_s = float(base_delay_s)
        self.max_delay_s = float(max_delay_s)
        self.jitter = float(jitter)
        self._rng = rng if rng is not None else random.Random()
        self._clock = clock
        self._lock = threading.RLock()
        self._counters = {
            "put_new": 0,
            "put_duplicate": 0,
            "acks": 0,
            "repeat_acks": 0,
            "unknown_acks": 0,
        }
        self._conn: sqlite3.Connection | None = _open(self.path)
        try:
            self._init_schema()
        except sqlite3.DatabaseError as e:
            self._close_quietly()
            raise _fail(self.path, f"cannot read the queue: {_one_line(e)}") from None
        except BaseException:
            self._close_quietly()
            raise

    # ---------------------------------------------------------------- lifecycle

    def _init_schema(self) -> None:
        with self._transaction() as cur:
            app_id = int(cur.execute("PRAGMA application_id").fetchone()[0])
            tables = {
                r[0] for r in cur.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
            }
            tables.discard("sqlite_sequence")
            if app_id == 0 and not tables:
                for stmt in _SCHEMA_V1:
                    cur.execute(stmt)
                cur.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                cur.execute(
                    "INSERT INTO schema_version (version, applied_at) VALUES (?, ?)",
                    (SCHEMA_VERSION, self._clock()),
                )
                if self.owner is not None:
                    cur.execute("INSERT INTO meta (key, value) VALUES ('owner', ?)", (self.owner,))
                return
            if app_id != APPLICATION_ID:
                raise _fail(
                    self.path,
                    f"an SQLite database, but not a floodswarm outbox "
                    f"(application_id {app_id:#x}, tables {sorted(tables)[:5]})",
                )
            if not _TABLES <= tables:
                raise _fail(self.path, f"damaged outbox: missing {sorted(_TABLES - tables)}")
            row = cur.execute("SELECT MAX(version) FROM schema_version").fetchone()
            if row is None or not isinstance(row[0], int):
                raise _fail(self.path, "damaged outbox: no schema version recorded")
            if row[0] != SCHEMA_VERSION:
                newer = "newer" if row[0] > SCHEMA_VERSION else "older"
                raise _fail(
                    self.path,
                    f"schema version {row[0]} is {newer} than this floodswarm's "
                    f"({SCHEMA_VERSION}); no migration exists",
                )
            found = cur.execute("SELECT value FROM meta WHERE key = 'owner'").fetchone()
            if found is None and self.owner is not None:
                cur.execute("INSERT INTO meta (key, value) VALUES ('owner', ?)", (self.owner,))
            elif found is not None and self.owner is not None and found[0] != self.owner:
                raise _fail(self.path, f"belongs to agent {found[0]}, not {self.owner}")
            elif found is not None and self.owner is None:
                self.owner = str(found[0])

    def __repr__(self) -> str:
        state = "closed" if self._conn is None else "open"
        return f"Outbox({str(self.path)!r}, owner={self.owner!r}, {state})"

    # ---------------------------------------------------------------- helpers

    @contextmanager
    def _errors(self, what: str) -> Iterator[None]:
        try:
            yield
        except sqlite3.Error as e:
            raise OutboxError(f"outbox {self.path}: {what} failed: {_one_line(e)}") from e

    def _read(self, sql: str, args: tuple[Any, ...] = ()) -> list[Any]:
        with self._lock, self._errors("read"):
            return self._require().execute(sql, args).fetchall()

    @staticmethod
    def _item(row: tuple[Any, ...]) -> OutboxItem:
        seq, kind, msg_id, payload, put_at, attempts, last_sent_at, next_at = row
        return OutboxItem(
            seq, kind, msg_id, bytes(payload), put_at, attempts, last_sent_at, next_at
        )

    def backoff_s(self, attempts: int) -> float:
        """Wait after the ``attempts``-th send before the next, s (no jitter)."""
        if attempts < 1:
            return 0.0
        # 2**k overflows a float beyond k ~ 1023; the cap is reached long before.
        return min(self.max_delay_s, self.base_delay_s * 2.0 ** min(attempts - 1, 1000))

    @staticmethod
    def _chunks(ids: list[str], n: int = 500) -> Iterator[list[str]]:
        for i in range(0, len(ids), n):
            yield ids[i : i + n]

    @staticmethod
    def _kind_clause(kind: str | None) -> tuple[str, tuple[Any, ...]]:
        return ("", ()) if kind is None else (" AND kind = ?", (kind,))

    # ---------------------------------------------------------------- writing

    def put(self, msg_id: str, kind: str, payload: bytes, *, at: float | None = None) -> bool:
        """Queue an event, durably (idempotent by ``(kind, msg_id)``).

        Parameters
        ----------
        msg_id : str
            Event id, e.g. the ``measurement_id``.
        kind : str
            Event kind, e.g. ``"measurement"`` (as in :attr:`Ack.kind`).
        payload : bytes
            The bytes to send (an encoded message), at most
            :data:`~swarm.messages.MAX_PAYLOAD_BYTES`.
        at : float, optional
            Queue time, unix seconds; default the clock.

        Returns
        -------
        bool
            True if the event was queued now; False if the key was already
            known (pending or acknowledged): nothing changes, the first
            payload is kept.

        Raises
        ------
        InputError
            A bad id, kind or payload.
        OutboxError
            The write failed (nothing was queued).
        """
        return self.put_many([(msg_id, kind, payload)], at=at)[0]

    def put_many(
        self, items: Iterable[tuple[str, str, bytes]], *, at: float | None = None
    ) -> list[bool]:
        """Queue ``(msg_id, kind, payload)`` events in one transaction; see :meth:`put`."""
        rows = []
        for msg_id, kind, payload in items:
            _check_key("msg_id", msg_id)
            _check_key("kind", kind)
            if not isinstance(payload, bytes | bytearray | memoryview):
                raise InputError(f"payload: expected bytes, got {type(payload).__name__}")
            data = bytes(payload)
            if len(data) > MAX_PAYLOAD_BYTES:
                raise InputError(f"payload: {len(data)} bytes > {MAX_PAYLOAD_BYTES}")
            rows.append((kind, msg_id, data))
        now = _check_time("at", self._clock() if at is None else at)
        out = []
        with self._errors("put"), self._transaction() as cur:
            for kind, msg_id, data in rows:
                cur.execute(
                    "INSERT INTO outbox (kind, msg_id, payload, put_at) VALUES (?, ?, ?, ?) "
                    "ON CONFLICT (kind, msg_id) DO NOTHING",
                    (kind, msg_id, data, now),
                )
                out.append(cur.rowcount == 1)
            n_new = sum(out)
            self._counters["put_new"] += n_new
            self._counters["put_duplicate"] += len(out) - n_new
        return out

    def mark_sent(self, ids: Iterable[str], at: float, *, kind: str | None = None) -> int:
        """Record a send of each pending event and schedule its next try.

        Parameters
        ----------
        ids : iterable of str
            Event ids sent.
        at : float
            Send time, unix seconds.
        kind : str, optional
            Only events of this kind (default: any kind with these ids).

        Returns
        -------
        int
            Pending events updated (acknowledged or unknown ids are skipped).
        """
        t = _check_time("at", at)
        wanted = list(dict.fromkeys(ids))
        clause, extra = self._kind_clause(kind)
        n = 0
        with self._errors("mark_sent"), self._transaction() as cur:
            for chunk in self._chunks(wanted):
                marks = ", ".join("?" * len(chunk))
                rows = cur.execute(
                    f"SELECT seq, attempts FROM outbox WHERE acked_at IS NULL "
                    f"AND msg_id IN ({marks}){clause}",
                    (*chunk, *extra),
                ).fetchall()
                for seq, attempts in rows:
                    delay = self.backoff_s(attempts + 1)
                    if self.jitter:
                        delay *= 1.0 - self.jitter * self._rng.random()
                    cur.execute(
                        "UPDATE outbox SET attempts = attempts + 1, last_sent_at = ?, "
                        "next_at = ? WHERE seq = ?",
                        (t, t + delay, seq),
                    )
                n += len(rows)
        return n

    def ack(self, ids: Iterable[str], *, kind: str | None = None, at: float | None = None) -> int:
        """Remove acknowledged events from the queue (keeping a tombstone of each).

        Parameters
        ----------
        ids : iterable of str
            Event ids the ground acknowledged (:attr:`Ack.ids`).
        kind : str, optional
            Their kind (:attr:`Ack.kind`); default any kind with these ids.
        at : float, optional
            Acknowledgement time, unix seconds; default the clock.

        Returns
        -------
        int
            Pending events acknowledged now. Ids already acknowledged and ids
            never queued are ignored and counted (:meth:`stats`).
        """
        now = _check_time("at", self._clock() if at is None else at)
        wanted = list(dict.fromkeys(ids))
        clause, extra = self._kind_clause(kind)
        acked = repeat = 0
        with self._errors("ack"), self._transaction() as cur:
            for chunk in self._chunks(wanted):
                marks = ", ".join("?" * len(chunk))
                rows = cur.execute(
                    f"SELECT seq, msg_id, acked_at FROM outbox WHERE msg_id IN ({marks}){clause}",
                    (*chunk, *extra),
                ).fetchall()
                fresh = [r[0] for r in rows if r[2] is None]
                found = {r[1] for r in rows}
                repeat += sum(1 for r in rows if r[2] is not None)
                for seq in fresh:
                    cur.execute(
                        "UPDATE outbox SET acked_at = ?, payload = X'' WHERE seq = ?", (now, seq)
                    )
                acked += len(fresh)
                unknown = len(chunk) - len(found)
                if unknown:
                    self._counters["unknown_acks"] += unknown
                    log.debug("outbox %s: ack of %d unknown ids ignored", self.path, unknown)
            self._counters["acks"] += acked
            self._counters["repeat_acks"] += repeat
        return acked

    def retry_now(self) -> int:
        """Make every pending event due at once (e.g. the ground link is back); returns how many."""
        with self._errors("retry_now"), self._transaction() as cur:
            cur.execute("UPDATE outbox SET next_at = NULL WHERE acked_at IS NULL")
            return int(cur.rowcount)

    # ---------------------------------------------------------------- reading

    def pending(self, limit: int | None = None) -> list[OutboxItem]:
        """Events not yet acknowledged, in insertion order (at most ``limit``)."""
        sql = f"SELECT {_ITEM_COLUMNS} FROM outbox WHERE acked_at IS NULL ORDER BY seq"
        args: tuple[Any, ...] = ()
        if limit is not None:
            if limit < 0:
                raise InputError(f"limit: expected >= 0, got {limit}")
            sql += " LIMIT ?"
            args = (int(limit),)
        return [self._item(r) for r in self._read(sql, args)]

    def due(self, now: float, limit: int | None = None) -> list[OutboxItem]:
        """Pending events to send at ``now``, in insertion order.

        An event is due if it was never sent, its next try time has passed, or
        that time lies more than ``max_delay_s`` ahead (the clock went back).
        """
        t = _check_time("now", now)
        sql = (
            f"SELECT {_ITEM_COLUMNS} FROM outbox WHERE acked_at IS NULL "
            "AND (next_at IS NULL OR next_at <= ? OR next_at > ?) ORDER BY seq"
        )
        args: tuple[Any, ...] = (t, t + self.max_delay_s)
        if limit is not None:
            if limit < 0:
                raise InputError(f"limit: expected >= 0, got {limit}")
            sql += " LIMIT ?"
            args += (int(limit),)
        return [self._item(r) for r in self._read(sql, args)]

    def next_due_at(self) -> float | None:
        """Earliest next try time of a pending event that was sent, or None.

        ``-inf`` if an event was never sent (due now).
        """
        rows = self._read(
            "SELECT COUNT(*) - COUNT(next_at), MIN(next_at) FROM outbox WHERE acked_at IS NULL"
        )
        unsent, first = rows[0]
        if unsent:
            return -math.inf
        return None if first is None else float(first)

    def depth(self) -> int:
        """Events not yet acknowledged."""
        return int(self._read("SELECT COUNT(*) FROM outbox WHERE acked_at IS NULL")[0][0])

    def stats(self) -> OutboxStats:
        """Queue depth, tombstones and this process's counters."""
        with self._lock:
            depth, acked = self._read(
                "SELECT COUNT(*) - COUNT(acked_at), COUNT(acked_at) FROM outbox"
            )[0]
            return OutboxStats(depth=int(depth), acked=int(acked), **self._counters)

    def purge_acked(self, before: float) -> int:
        """Delete tombstones acknowledged before ``before`` (unix s); returns how many.

        A purged id can be queued again by :meth:`put`.
        """
        t = _check_time("before", before)
        with self._errors("purge"), self._transaction() as cur:
            cur.execute("DELETE FROM outbox WHERE acked_at IS NOT NULL AND acked_at < ?", (t,))
            return int(cur.rowcount)

    def pragmas(self) -> dict[str, Any]:
        """The durability settings in force: ``journal_mode``, ``synchronous``, ``application_id``."""
        with self._lock:
            conn = self._require()
            return {
                name: conn.execute(f"PRAGMA {name}").fetchone()[0]
                for name in ("journal_mode", "synchronous", "application_id")
            }
