"""How each peer is reached: the link monitor of a node (``direct``, ``relayed``, ``lost``).

A node declares the liveliness token ``alive/<role>/<id>``
(:meth:`~swarm.bus.node.BusNode.announce`). :class:`LinkMonitor` combines the
transport events of the session (which peers have a direct link) with
liveliness (which nodes are reachable at all, through relays too) into
``"direct"``, ``"relayed"`` or ``"lost"`` per peer, and tells a link that is up
without its peer's declarations (:meth:`LinkMonitor.deaf_s`,
:meth:`LinkMonitor.unheard_s`): a Zenoh routing bug (docs/zenoh-bugs.md) that
the link state alone hides.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Iterable
from typing import Any

import zenoh

from swarm.bus.config import zenoh_id
from swarm.bus.keys import KeyExprError, Topic, alive_selector, parse_key
from swarm.bus.transport import LinkState

__all__ = ["LinkMonitor"]

log = logging.getLogger(__name__)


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
        #: zid -> (monotonic s it opened, whether the peer is a router) of each open transport
        self._direct: dict[str, tuple[float, bool]] = {}
        #: node -> the (role, zid) of each of its liveliness tokens seen now
        self._tokens: dict[str, set[tuple[str, str | None]]] = {}
        self._known: set[str] = set()
        self._zids: dict[str, str] = {}
        #: zid -> monotonic s its node's token was last seen (its PUT, or its DELETE)
        self._token_at: dict[str, float] = {}
        self._closed = False
        self._parts: list[Any] = []
        self.attach(session)

    def attach(self, session: zenoh.Session) -> None:
        """Listen on ``session`` (at start, and again when the node re-opened its session).

        What was learnt on a previous session (its transports and tokens) is
        forgotten; the peers' Zenoh ids and the nodes ever seen are kept.
        """
        with self._cond:
            old, self._parts = self._parts, []
            self._direct.clear()
            self._tokens.clear()
            self._cond.notify_all()
        self._undeclare(old)
        # history=True reports the transports open already, and the tokens present
        parts = [
            session.info.declare_transport_events_listener(self._on_transport, history=True),
            session.liveliness().declare_subscriber(
                alive_selector(self._mission), self._on_alive, history=True
            ),
        ]
        with self._cond:
            self._parts = parts

    # callbacks: set operations under a lock, nothing blocking
    def _on_transport(self, event: zenoh.TransportEvent) -> None:
        zid = str(event.transport.zid)
        router = event.transport.whatami == zenoh.WhatAmI.ROUTER
        with self._cond:
            if event.kind == zenoh.SampleKind.PUT:
                self._direct.setdefault(zid, (time.monotonic(), router))
            else:
                self._direct.pop(zid, None)
            self._cond.notify_all()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            parsed = parse_key(str(sample.key_expr))
        except KeyExprError:
            return
        if parsed.topic is not Topic.ALIVE or parsed.node is None or parsed.role is None:
            return
        token = (parsed.role, parsed.zid)
        with self._cond:
            if parsed.zid is not None:
                self._token_at[parsed.zid] = time.monotonic()
            tokens = self._tokens.setdefault(parsed.node, set())
            if sample.kind == zenoh.SampleKind.PUT:
                tokens.add(token)
                self._known.add(parsed.node)
                if parsed.zid is not None:
                    self._zids[parsed.node] = parsed.zid  # this start's id
            else:  # only that token: a node that re-opened its session has a new one already
                tokens.discard(token)
                if not tokens:
                    del self._tokens[parsed.node]
            self._cond.notify_all()

    def _roles(self, peer: str) -> set[str]:
        return {role for role, _ in self._tokens.get(peer, ())}

    def _zid(self, peer: str) -> str:
        zid = self._zids.get(peer)
        if zid is None:
            zid = self._zids[peer] = zenoh_id(self._mission, peer)
        return zid

    def _state(self, peer: str) -> LinkState:
        if peer == self._self or self._zid(peer) in self._direct:
            return "direct"
        if peer in self._tokens:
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
            return frozenset(self._roles(peer))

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
                roles = self._roles(peer)
                if roles and (role is None or role in roles):
                    return True
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return False
                self._cond.wait(left)

    def deaf_s(self, peer: str) -> float:
        """How long a transport to ``peer`` has been open without its liveliness token, s.

        Counted from the transport's opening or the token's loss, the later.

        0.0 when there is no such transport (or the token is seen). The
        peer's Zenoh id is the one its last token carried. A transport that
        stays open for seconds without the token means this router got none
        of the peer's declarations: a Zenoh routing bug seen after a router
        that froze past its lease, or a connect right after another router
        closed its session (docs/zenoh-bugs.md). Normally the token follows
        the transport within milliseconds.
        """
        with self._cond:
            if peer == self._self or peer not in self._zids:
                return 0.0
            zid = self._zids[peer]
            opened = self._direct.get(zid)
            if opened is None or any(z == zid for _, z in self._tokens.get(peer, ())):
                return 0.0
            since = max(opened[0], self._token_at.get(zid, -math.inf))
            return max(0.0, time.monotonic() - since)

    def unheard_s(self) -> float:
        """The longest a transport to a router has been open with no token carrying its id, s.

        Counted from the transport's opening or the token's loss, the later.
        A node's router that declares nothing for long (no node behind it)
        is unusual: a node announces once its subscriptions are in place,
        within seconds of opening. 0.0 when there is none.
        """
        with self._cond:
            heard = {z for tokens in self._tokens.values() for _, z in tokens}
            now = time.monotonic()
            ages = [now - max(t, self._token_at.get(zid, -math.inf))
                    for zid, (t, router) in self._direct.items() if router and zid not in heard]  # fmt: skip
            return max(ages, default=0.0)

    @staticmethod
    def _undeclare(parts: Iterable[Any]) -> None:
        for part in parts:
            try:
                part.undeclare()
            except zenoh.ZError as e:  # gone with its session already
                log.debug("link monitor: while undeclaring: %s", e)

    def close(self) -> None:
        """Stop listening (idempotent)."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            parts, self._parts = self._parts, []
            self._cond.notify_all()
        self._undeclare(parts)
