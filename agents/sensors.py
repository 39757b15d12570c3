"""Drifter sensors: how an agent reads the drifter it dropped.

A drifter reports its GPS track; the agent reads the track over a window at
the end of the planning step (:meth:`Sensor.read`) and turns it into a
:class:`~swarm.messages.Measurement`. ``read`` returns None while the reading
cannot be had (the world, or the drifter's radio, is out of reach); the agent
tries again later, and the answer for one window never changes.

:class:`WorldSensor`
    asks the simulated world's queryable on the bus (``swarm world``);
:class:`LocalWorldSensor`
    reads an in-process :class:`~swarm.world.model.World` (unit tests).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from swarm.bus.keys import drifter_key
from swarm.bus.node import BusError, Transport
from swarm.errors import SwarmError
from swarm.messages import DrifterFix, DropEvent

if TYPE_CHECKING:
    from swarm.world.model import World

__all__ = ["DrifterReading", "LocalWorldSensor", "ReadRefused", "Sensor", "WorldSensor"]

log = logging.getLogger(__name__)


class ReadRefused(SwarmError):
    """The world (or the drifter) answered that this read can never succeed."""


@dataclass(frozen=True)
class DrifterReading:
    """A drifter over a read window: mean position (m), velocity and its error bound (m/s),
    depth and its error SD (m, None: no depth sensor), and whether it was grounded."""

    x_m: float
    y_m: float
    velocity: tuple[float, float]
    error_bound: tuple[float, float]
    depth_m: float | None = None
    depth_error_m: float | None = None
    stranded: bool = False


class Sensor(Protocol):
    """What the agent reads its drifters with."""

    def read(self, drop: DropEvent, t1_s: float) -> DrifterReading | None:
        """The drifter of ``drop`` over the window ending at mission time ``t1_s``; None: not now."""
        ...


class WorldSensor:
    """Reads drifters from the simulated world's queryable (``swarm/<m>/world/drifter/...``).

    Parameters
    ----------
    transport : Transport
        The agent's bus.
    timeout_s : float
        How long one read waits for the world's answer, wall s.
    """

    def __init__(self, transport: Transport, *, timeout_s: float = 2.0) -> None:
        self.t = transport
        self.timeout_s = float(timeout_s)
        self.failures = 0

    def read(self, drop: DropEvent, t1_s: float) -> DrifterReading | None:
        """Ask the world; None (logged) when it does not answer in time.

        Raises
        ------
        ReadRefused
            The world refused the read (its error reply names why).
        """
        key = drifter_key(self.t.mission, drop.drifter_id, max(0, round(t1_s * 1000)))
        errors: list[str] = []
        try:
            replies = self.t.query(key, timeout=self.timeout_s, request=drop, errors=errors)
        except BusError as exc:
            self.failures += 1
            log.warning("read of drifter %s failed: %s", drop.drifter_id, exc)
            return None
        for _, msg in replies:
            if isinstance(msg, DrifterFix) and msg.drifter_id == drop.drifter_id:
                return DrifterReading(
                    msg.x_m, msg.y_m, msg.velocity, msg.error_bound, msg.depth_m,
                    msg.depth_error_m, msg.stranded,
                )  # fmt: skip
        refused = [e for e in errors if e.startswith("WorldError")]
        if refused:
            raise ReadRefused(f"drifter {drop.drifter_id}: {refused[0]}")
        self.failures += 1
        log.info("drifter %s: no answer from the world yet", drop.drifter_id)
        return None


class LocalWorldSensor:
    """Reads an in-process world; the drop's unix time maps to mission time by ``epoch``/``scale``."""

    def __init__(self, world: World, *, epoch: float, time_scale: float, window_s: float = 10.0):
        self.world = world
        self.epoch = float(epoch)
        self.scale = float(time_scale)
        self.window_s = float(window_s)

    def read(self, drop: DropEvent, t1_s: float) -> DrifterReading | None:
        """Read the drifter (dropping it in the world first, idempotently)."""
        tau = (drop.dropped_at - self.epoch) * self.scale
        self.world.drop(drop.drifter_id, drop.agent, drop.x_m, drop.y_m, tau)
        r = self.world.read(drop.drifter_id, t1_s, self.window_s)
        return DrifterReading(
            r.x_m, r.y_m, r.velocity, r.error_bound, r.depth_m, r.depth_error_m, r.stranded
        )
