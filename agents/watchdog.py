"""The agent's uplink watchdog: re-open the bus session when the ground link and the data disagree.

Zenoh 1.10 can leave a router link up but dead, without an error on either
side (docs/zenoh-bugs.md): after the ground froze past its lease, or when an
agent connects within about 0.1 s of another router closing its session to
the ground, the agent's router gets none of the ground's declarations. Its
link monitor says ``direct`` (the transport is up), but it never sees the
ground's liveliness token or subscribers, so its events go nowhere and the
outbox re-sends them, with backoff to 60 s, for the rest of the mission.

:class:`UplinkWatchdog` looks at the link four times a second and re-opens the
node's session (:meth:`~swarm.bus.node.BusNode.reopen`: a new Zenoh id, every
subscription declared again) when

- **deaf**: a transport to the ground's Zenoh id has been open for
  ``deaf_s`` (1 s) without the ground's token (normally it follows within
  milliseconds);
- **unheard**: the ground is not reached at all, yet a router's transport
  has been open for ``unheard_s`` (15 s) with no token carrying its id (an
  agent that joined as another router left, and never got the ground's
  declarations); longer, since a node opens its session some seconds before
  it announces;
- **silent**: the ground's token is seen, but the oldest queued event was
  queued ``silent_s`` (8 s) ago, sent twice or more, and no acknowledgement
  has come in that time.

Re-opens are at least ``min_interval_s`` apart. Each is logged once at
WARNING by the node and counted as ``reopens`` in the bus counters (the
agent's report and ``--json`` summary: ``bus.reopens``). After a re-open (and
once more ``resend_s`` later), and whenever the ground becomes reachable again
after it was lost, every pending event is made due at once
(:meth:`~agents.outbox.Outbox.retry_now`), so the queue empties within a round
trip instead of the outbox's backoff. Nothing is
lost or stored twice: events stay in the outbox until acknowledged, and the
ground's store de-duplicates by id.

Over a transport without :meth:`reopen` (the in-memory bus of the unit
tests) the watchdog only does the re-sends.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

from agents.outbox import Outbox
from swarm.bus.node import Transport

__all__ = ["Reopenable", "UplinkWatchdog"]

log = logging.getLogger(__name__)


@runtime_checkable
class Reopenable(Protocol):
    """What the watchdog needs of a bus node beyond :class:`Transport` (:class:`BusNode`)."""

    def deaf_s(self, peer: str) -> float: ...

    def unheard_s(self) -> float: ...

    def reopen(self, reason: str) -> None: ...


class UplinkWatchdog:
    """Watches the ground link of one agent (module docstring); :meth:`check` from the loop.

    Parameters
    ----------
    transport : Transport
        The agent's bus; re-opened only if it is :class:`Reopenable`.
    outbox : Outbox
        The agent's queue of events.
    ground_id : str
        Node id of the ground station.
    deaf_s, unheard_s, silent_s : float
        Thresholds of the three conditions, s.
    min_interval_s : float
        Least time between two re-opens, s.
    period_s : float
        Least time between two looks, s.
    resend_s : float
        When the queued events are re-sent a second time after a re-open, s: the first
        samples of a new publisher can be lost to a subscriber whose history query is
        overtaken by them (zenoh-ext), and the outbox's backoff would wait longer.
    clock : callable
        Monotonic seconds (tests pass a fake one).
    wall : callable
        Unix seconds, the outbox's clock.
    """

    def __init__(
        self,
        transport: Transport,
        outbox: Outbox,
        ground_id: str,
        *,
        deaf_s: float = 1.0,
        unheard_s: float = 15.0,
        silent_s: float = 8.0,
        min_interval_s: float = 10.0,
        period_s: float = 0.25,
        resend_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.t = transport
        self.outbox = outbox
        self.ground = ground_id
        self.deaf_s = deaf_s
        self.unheard_s = unheard_s
        self.silent_s = silent_s
        self.min_interval_s = min_interval_s
        self.period_s = period_s
        self.resend_s = resend_s
        self._clock = clock
        self._wall = wall
        now = clock()
        self._last_look = -float("inf")
        self._last_reopen = -float("inf")
        self._acks = outbox.stats().acks
        self._last_ack = now  # or the start: nothing acknowledged yet is not silence
        self._reached = True  # the agent re-sends at its start already
        self._resend_at = float("inf")  # a second re-send after a re-open
        #: (monotonic s, reason) of every re-open
        self.reopens: list[tuple[float, str]] = []

    def check(self) -> str | None:
        """Look at the link (at most every ``period_s``); the reason of a re-open, if one."""
        now = self._clock()
        if now - self._last_look < self.period_s:
            return None
        self._last_look = now
        acks = self.outbox.stats().acks
        if acks != self._acks:
            self._acks, self._last_ack = acks, now
        reached = self.t.link_state(self.ground) != "lost"
        if not reached:  # silence counts while the ground is reached only
            self._last_ack = now
        elif not self._reached and self.outbox.retry_now():
            log.info("uplink: %s reached again: the queued events are re-sent now", self.ground)
        self._reached = reached
        if now >= self._resend_at:  # what a new publisher's first samples lost, once more
            self._resend_at = float("inf")
            self.outbox.retry_now()
        if not isinstance(self.t, Reopenable) or now - self._last_reopen < self.min_interval_s:
            return None
        reason = self._reason(now, reached)
        if reason is None:
            return None
        self.t.reopen(reason)
        self._last_reopen = self._last_ack = now
        self.reopens.append((now, reason))
        self.outbox.retry_now()
        self._resend_at = now + self.resend_s
        return reason

    def _reason(self, now: float, reached: bool) -> str | None:
        assert isinstance(self.t, Reopenable)
        deaf = self.t.deaf_s(self.ground)
        if deaf >= self.deaf_s:
            return (
                f"the link to {self.ground} has been up {deaf:.1f} s without its declarations "
                "(no liveliness token): a dead route"
            )
        if not reached:
            unheard = self.t.unheard_s()
            if unheard >= self.unheard_s:
                return (
                    f"{self.ground} is not reached, and a router's link has been up "
                    f"{unheard:.1f} s without its declarations: a dead route"
                )
            return None
        if now - self._last_ack < self.silent_s:
            return None
        oldest = self.outbox.pending(limit=1)
        if not oldest or oldest[0].attempts < 2:
            return None
        waited = self._wall() - oldest[0].put_at
        if waited < self.silent_s:
            return None
        return (
            f"{self.ground} is reached ({self.t.link_state(self.ground)}), but event "
            f"{oldest[0].msg_id} has waited {waited:.1f} s ({oldest[0].attempts} sends) and "
            f"nothing was acknowledged for {now - self._last_ack:.1f} s: a dead route"
        )
