"""The coefficient database the ground announces, fetched beside the agent's loop.

:class:`DatabaseFetch` turns each :class:`~swarm.messages.DatabaseAnnounce`
heard into one job on the agent's worker: fetch the file chunk by chunk
(:func:`swarm.bus.node.fetch_database`, unless it is on disk already), open
it and build its surrogate (a dense or a reduced database, by its format:
:func:`swarm.sensing.reduced.open_surrogate`), then post ``("database", (announce, database,
surrogate, error))`` back into the agent's inbox. One fetch runs at a time; a
failed one is tried again :data:`RETRY_S` s after it failed (the agent's
clock), so a database announced before it is served still arrives.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from agents.flight import Post, Worker
from swarm.bus.node import Transport, fetch_database
from swarm.errors import SwarmError
from swarm.messages import DatabaseAnnounce
from swarm.pce.reduced import AnyDatabase
from swarm.sensing.model import FieldSurrogate
from swarm.sensing.reduced import open_surrogate

__all__ = ["RETRY_S", "DatabaseFetch"]

log = logging.getLogger(__name__)

#: s (the agent's clock) between tries of a fetch that failed
RETRY_S = 2.0


class DatabaseFetch:
    """Fetches announced databases into ``data_dir`` on ``worker`` (module docstring)."""

    def __init__(
        self, agent_id: str, transport: Transport, data_dir: Path, *, worker: Worker, post: Post
    ) -> None:
        self.id = agent_id
        self._t = transport
        self._dir = data_dir
        self._worker = worker
        self._post = post
        self.sha = ""  # the database in use
        self._fetching: str | None = None  # the one being fetched
        self._pending: DatabaseAnnounce | None = None  # to fetch (again)
        self._last_try = -np.inf

    def announced(self, msg: DatabaseAnnounce) -> None:
        """Fetch ``msg``'s database on the worker, unless it is in use or on its way."""
        if msg.sha256 in (self.sha, self._fetching):
            return
        if self._fetching is not None:  # one at a time: this one is tried when that ends
            self._pending = msg
            return
        self._fetching, self._pending = msg.sha256, None
        path = self._dir / f"pce-{msg.sha256[:16]}.h5"
        transport, post = self._t, self._post

        def fetch() -> None:  # on the worker: touches only the bus, the file and the inbox
            try:
                if not path.exists():
                    data = fetch_database(transport, msg)
                    tmp = path.with_suffix(".tmp")
                    tmp.write_bytes(data)
                    os.replace(tmp, path)
                db, sur = open_surrogate(path)  # dense or reduced, by its format
                post("database", (msg, db, sur, None))
            except (SwarmError, OSError) as exc:
                post("database", (msg, None, None, str(exc)))

        self._worker(fetch)

    def fetched(
        self, msg: DatabaseAnnounce, db: AnyDatabase | None,
        sur: FieldSurrogate | None, error: str | None, *, now: float,
    ) -> bool:  # fmt: skip
        """Apply a fetch's result (in the loop); whether ``db`` is now the one in use."""
        self._fetching = None
        if db is None or sur is None:
            log.warning("agent %s: database %s not usable: %s", self.id, msg.sha256[:12], error)
            self._pending = self._pending or msg
            self._last_try = now
            return False
        self.sha = msg.sha256
        return True

    def retry(self, now: float) -> None:
        """Try a failed (or waiting) fetch again when it is due."""
        if self._pending is not None and self._fetching is None:
            if now - self._last_try >= RETRY_S:
                self._last_try = now
                self.announced(self._pending)
