"""The agent's flight: its vehicle, the leg to each step's drop, and the way home.

:class:`Flight` owns the vehicle (:mod:`agents.vehicles`) and what it is
flying. It runs in the agent's loop, except the vehicle's start-up (an
autopilot may take seconds to answer, or never): that runs on the agent's
worker, which posts ``("vehicle", (info, error))`` back into the agent's
inbox; :meth:`Flight.started` applies it in the loop. A failed start is
retried every :data:`RETRY_S` s of wall time; meanwhile the mission goes on
(a step with no autopilot drops nothing and is listed as skipped).

Routes are in the map's local frame (:class:`~swarm.pce.database.GridInfo`):
a leg follows the geodesic over the estimated flood
(:func:`swarm.routing.legs.plan_leg`, or :func:`~swarm.routing.legs.extend_leg`
through flooded checkpoints when there is time to spare), a drop cell is
reached at its centre (:meth:`GridInfo.centre_m`).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.modes import Home
from agents.vehicles import Vehicle, VehicleError, VehicleInfo, VehicleStatus
from swarm.errors import SwarmError
from swarm.pce.database import GridInfo
from swarm.pce.reduced import AnyDatabase
from swarm.routing.missions import simplify_xy

__all__ = ["RETRY_S", "UNIT_GRID", "Flight", "Leg", "Post", "Worker", "run_in_thread", "run_inline"]

log = logging.getLogger(__name__)

Cell = tuple[int, int]
Point = tuple[float, float]
#: ``post(kind, payload)``: hand a result to the agent's loop (its inbox)
Post = Callable[[str, Any], None]
#: ``worker(job)``: run ``job()`` (blocking work) outside the loop; the job posts its result
Worker = Callable[[Callable[[], None]], None]
#: s of wall time between tries to start a vehicle that did not answer
RETRY_S = 10.0
#: the geometry before a database is known: 1 m cells, a grid no point leaves
UNIT_GRID = GridInfo(ny=2**31 - 1, nx=2**31 - 1, dx_m=1.0, dy_m=1.0, crs="", origin=(0.0, 0.0))
COVERAGE_KEYS = (
    "legs", "geodesic_legs", "distance_m", "flooded_cells", "straight_distance_m",
    "straight_flooded_cells", "checkpoints", "home_distance_m", "home_flooded_cells",
    "home_straight_flooded_cells",
)  # fmt: skip


def run_in_thread(job: Callable[[], None]) -> None:
    """The default :data:`Worker`: a daemon thread per job."""
    import threading

    threading.Thread(target=job, daemon=True).start()


def run_inline(job: Callable[[], None]) -> None:
    """A :data:`Worker` that runs the job at once (tests: no threads, nothing to wait on)."""
    job()


@dataclass(frozen=True)
class Leg:
    """The step being flown: to ``cell`` along ``route``, dropping by mission time
    ``drop_by_s`` at the latest; ``sent`` once the route went to the vehicle (taken or
    refused: a refused route is not sent again, the drop happens where the vehicle is)."""

    step: int
    t: int
    cell: Cell
    drop_by_s: float
    route: tuple[Point, ...] = ()
    sent: bool = False
    #: False: no water in reach (the draft rule): fly to ``cell`` and do not drop
    drop: bool = True


def waypoints(grid: GridInfo, points: NDArray[np.float64]) -> list[Point]:
    """A leg's fractional cells (row, col) as local waypoints, m, simplified to a quarter
    cell, without the first (where the vehicle is). The inverse of
    :meth:`GridInfo.fractional_cell`."""
    xy = grid.centres_m(points)
    xs, ys = xy[:, 0], xy[:, 1]
    keep = simplify_xy(xs, ys, 0.25 * min(grid.spacing))[1:]
    return [(float(xs[i]), float(ys[i])) for i in keep]


class Flight:
    """The vehicle and what it flies (module docstring).

    Parameters
    ----------
    agent_id : str
    vehicle : Vehicle or None
        A vehicle given ready-made; None: built by ``factory`` once the database is
        known, else the simulated point mass.
    factory : callable or None
        ``factory(database) -> Vehicle`` (the map's frame is the vehicle's).
    worker : Worker
        Runs the vehicle's start-up outside the loop.
    post : Post
        Where the start-up's result goes (the agent's inbox).
    tour_home : bool
        Whether a tour home follows the last drop.
    takeoff_alt_m : float or None
        Take off to this altitude once the vehicle has started (the opt-in
        ``[vehicle] takeoff``); None: the operator launches it.
    """

    def __init__(
        self, agent_id: str, *, vehicle: Vehicle | None,
        factory: Callable[[AnyDatabase], Vehicle] | None, worker: Worker, post: Post,
        tour_home: bool, takeoff_alt_m: float | None = None,
    ) -> None:  # fmt: skip
        self.id = agent_id
        self.vehicle = vehicle
        self._factory = factory
        self._worker = worker
        self._post = post
        self.started_ok = False
        self.error: str | None = None  # why the last start failed
        self._retry_at = 0.0
        self._trying = False
        self.status: VehicleStatus | None = None
        self.leg: Leg | None = None
        self.home = Home.PENDING if tour_home else Home.NONE
        self.takeoff_alt_m = takeoff_alt_m
        #: (mission s, x m, y m) of the vehicle every 2 mission s
        self.track: list[tuple[float, float, float]] = []
        #: legs flown and flooded ground inspected, geodesic against straight legs
        self.coverage: dict[str, float] = dict.fromkeys(COVERAGE_KEYS, 0.0)

    # ------------------------------------------------------------------ the vehicle
    @property
    def ready(self) -> bool:
        """A vehicle is there and started."""
        return self.vehicle is not None and self.started_ok

    def ensure(
        self, db: AnyDatabase, cell: Cell, *, clock: Callable[[], float],
        speed_m_s: float, alt_m: float,
    ) -> None:  # fmt: skip
        """Have a vehicle (built at ``cell`` of ``db``'s grid) and start it on the worker when
        it is not started, no start is under way and the last failure is old enough."""
        if self.vehicle is None and self._factory is not None:
            self.vehicle = self._factory(db)
        if self.vehicle is None:
            from agents.vehicles.sim import SimVehicle

            x, y = db.grid.centre_m(cell)
            self.vehicle = SimVehicle(x, y, clock=clock, speed_m_s=speed_m_s, alt_m=alt_m)
        if self.started_ok or self._trying:
            return
        if self.error is not None and time.monotonic() < self._retry_at:
            return
        self._trying = True
        vehicle, post, takeoff = self.vehicle, self._post, self.takeoff_alt_m

        def start() -> None:  # on the worker: touches nothing but the vehicle and the inbox
            try:
                info = vehicle.start()
                if takeoff is not None:
                    vehicle.takeoff(takeoff)
            except VehicleError as exc:
                post("vehicle", (None, str(exc)))
            except Exception as exc:  # a bug in a backend: said in the loop, retried
                log.exception("agent %s: vehicle start raised", self.id)
                post("vehicle", (None, f"{type(exc).__name__}: {exc}"))
            else:
                post("vehicle", (info, None))

        self._worker(start)

    def started(self, info: VehicleInfo | None, error: str | None) -> None:
        """Apply the start-up's result (in the loop)."""
        self._trying = False
        if info is not None:
            self.started_ok, self.error = True, None
            log.info("agent %s: vehicle %s (%s) ready", self.id, info.kind, info.autopilot)
            return
        if error != self.error:
            log.error("agent %s: vehicle: %s (retrying every %g s; the mission goes on)",
                      self.id, error, RETRY_S)  # fmt: skip
        self.error = error
        self._retry_at = time.monotonic() + RETRY_S

    def poll(self, tau: float) -> None:
        """Read the vehicle's status; add to the track every 2 mission s."""
        if self.vehicle is None or not self.started_ok:
            return
        try:
            st = self.vehicle.status()
        except VehicleError as exc:
            log.warning("agent %s: vehicle status: %s", self.id, exc)
            return
        self.status = st
        if not self.track or tau - self.track[-1][0] >= 2.0:
            self.track.append((round(tau, 2), round(st.x_m, 2), round(st.y_m, 2)))

    def fly(self, route: Sequence[Point], alt_m: float, what: str) -> bool:
        """Send ``route`` to the vehicle; whether it took it (a refusal is logged)."""
        if self.vehicle is None or not self.started_ok:
            return False
        try:
            self.vehicle.fly_route(list(route), alt_m)
        except VehicleError as exc:
            log.warning("agent %s: the vehicle refused %s: %s", self.id, what, exc)
            return False
        self.status = None  # the last status was of the previous route
        return True

    def land(self) -> bool:
        """Land where the vehicle is; whether it took the command (a refusal is logged)."""
        if self.vehicle is None or not self.started_ok:
            return False
        try:
            self.vehicle.land()
        except VehicleError as exc:
            log.warning("agent %s: the vehicle refused to land: %s", self.id, exc)
            return False
        self.status = None
        return True

    def here(self, grid: GridInfo, cell: Cell) -> Point:
        """Where the vehicle is (the centre of ``cell`` before any status)."""
        st = self.status
        return grid.centre_m(cell) if st is None else (st.x_m, st.y_m)

    # ------------------------------------------------------------------ legs
    def begin_leg(self, leg: Leg, alt_m: float) -> None:
        """Fly ``leg`` (now, or as soon as the vehicle is ready: :meth:`resume_leg`)."""
        self.leg = leg
        self.resume_leg(alt_m)

    def resume_leg(self, alt_m: float) -> None:
        """Send the leg's route to the vehicle if it was not sent yet and it is ready."""
        leg = self.leg
        if leg is None or leg.sent or not leg.route or not self.ready:
            return
        self.fly(leg.route, alt_m, f"the route of step {leg.step}")
        self.leg = dataclasses.replace(leg, sent=True)

    def route_to(
        self, grid: GridInfo, flooded: NDArray[np.bool_] | None, start: Cell, cell: Cell, *,
        budget_m: float, spare_m: float, extend: bool, seed: int,
    ) -> list[Point]:  # fmt: skip
        """The route from ``start`` to the drop ``cell``: the geodesic over ``flooded`` when
        it fits ``budget_m`` (extended through checkpoints when ``spare_m`` allows), else
        straight; counts the flooded cells inspected, and what a straight leg would see."""
        end = grid.centre_m(cell)
        if flooded is None or start == cell:
            return [end]
        from swarm.routing.legs import extend_leg, plan_leg

        spacing = grid.spacing
        try:
            if extend and spare_m > budget_m:
                leg = extend_leg(flooded, start, cell, spacing, budget_m=spare_m, seed=seed)
            else:
                leg = plan_leg(flooded, start, cell, spacing, budget_m=budget_m)
        except SwarmError as exc:  # a bad estimate must not stop the mission
            log.warning("agent %s: no geodesic leg for step %d: %s", self.id, seed, exc)
            return [end]
        c = self.coverage
        c["checkpoints"] += len(leg.via)
        c["legs"] += 1
        c["geodesic_legs"] += int(leg.geodesic)
        c["distance_m"] += leg.length_m
        c["flooded_cells"] += leg.flooded_cells
        c["straight_distance_m"] += leg.straight_length_m
        c["straight_flooded_cells"] += leg.straight_flooded_cells
        return waypoints(grid, leg.points) or [end]

    # ------------------------------------------------------------------ home
    def tour_home(
        self, grid: GridInfo, flooded: NDArray[np.bool_] | None, start: Cell, home: Cell, *,
        budget_m: float, seed: int, alt_m: float,
    ) -> list[Point] | None:  # fmt: skip
        """Start the coverage tour home (to ``home``) after the last drop; the route flown,
        None when there is none (``home`` is then :attr:`Home.NONE`)."""
        if flooded is None or self.vehicle is None:
            self.home = Home.NONE
            return None
        from swarm.routing.legs import extend_leg

        try:
            leg = extend_leg(flooded, start, home, grid.spacing, budget_m=budget_m, max_via=6,
                             seed=seed)  # fmt: skip
        except SwarmError as exc:
            log.warning("agent %s: no tour home: %s", self.id, exc)
            self.home = Home.NONE
            return None
        route = waypoints(grid, leg.points) or [grid.centre_m(home)]
        if not self.fly(route, alt_m, "the tour home"):
            self.home = Home.NONE
            return None
        self.home = Home.FLYING
        self.coverage["home_distance_m"] = leg.length_m
        self.coverage["home_flooded_cells"] = leg.flooded_cells
        self.coverage["home_straight_flooded_cells"] = leg.straight_flooded_cells
        log.info("agent %s: coverage tour home: %.0f m through %d checkpoints, %d flooded cells",
                 self.id, leg.length_m, len(leg.via), leg.flooded_cells)  # fmt: skip
        return route

    def arrived_home(self) -> bool:
        """While flying home: whether the vehicle got there (``home`` becomes HOME)."""
        st = self.status
        if self.home is Home.FLYING and st is not None and st.arrived:
            self.home = Home.HOME
            log.info("agent %s: home", self.id)
            return True
        return False

    def summary(self) -> dict[str, Any]:
        """The vehicle's kind, last status and distance flown (for the report)."""
        v, st = self.vehicle, self.status
        return {
            "kind": type(v).__name__ if v is not None else None,
            "x_m": None if st is None else st.x_m,
            "y_m": None if st is None else st.y_m,
            "battery": None if st is None else st.battery,
            "mode": None if st is None else st.mode,
            "distance_m": float(v.distance_m) if v is not None and hasattr(v, "distance_m")
            else None,
            "trajectory": v.trajectory_stats() if v is not None
            and hasattr(v, "trajectory_stats") else None,
        }  # fmt: skip
