"""The UAV agent: plan the swarm's drops locally, drop, measure, and never lose a measurement.

:class:`Agent` runs over any :class:`~swarm.bus.node.Transport` with a durable
:class:`~agents.outbox.Outbox`, a vehicle (:mod:`agents.vehicles`: the
simulated point mass, or an autopilot over MAVLink) and a drifter sensor
(:mod:`agents.sensors`).

One loop owns the agent
    The bus handlers (``_on_estimate``, ``_on_clock``, ``_on_command``,
    ``_on_announce``, ``_on_ack``, ``_on_state``, ``_on_drop``) only put
    ``(kind, message, when heard)`` into :attr:`Agent.inbox` (a
    :class:`queue.SimpleQueue`). :meth:`Agent.tick`, called by one loop
    (:meth:`Agent.run`, or ``swarm agent``'s), first applies the inbox
    (:meth:`Agent.drain`), then flies; nothing else touches the agent's state,
    so it needs no lock. Blocking work runs on a worker (``worker``, a thread
    per job by default) that posts its result back into the inbox: the
    database download (``("database", ...)``) and the vehicle's start-up
    (``("vehicle", ...)``); tests run jobs at once (:func:`run_inline`) and
    call :meth:`Agent.drain`, so nothing waits on a thread. The parts live in
    :mod:`agents.swarm_view`, :mod:`agents.progress`, :mod:`agents.flight`.

One planning step ``s`` (mission time ``[s dT, (s + 1) dT)``)
    At its start the agent plans the swarm's drops (below), publishes its
    :class:`~swarm.messages.PlanIntent` and flies to its drop cell along the
    geodesic of the flood cost map. On arrival (at the latest ``read_window_s``
    before the step ends) it releases a drifter and publishes the
    :class:`~swarm.messages.DropEvent`; a release that fails sends none. At
    the step's end it reads the drifter's track and publishes the
    :class:`~swarm.messages.Measurement` (a failed read is retried).

Joint planning without a central planner
    At each planning step every agent solves the same joint problem from the
    state the swarm shares: the team (itself and every peer whose state it
    heard within ``peer_timeout_s``, sorted by id), each member's position (its last drop
    cell, from the drop events every agent publishes, or where the team's last plan moved it
    without a drop, else its start cell), and the latest flood estimate (its version,
    parameters and covariance, which hold every past measurement). The planner
    (:mod:`agents.planning`) is deterministic, so agents with the same view choose the same
    plan; each flies its own row. A peer that went silent is dropped from the team and
    planned around; the separation rule keeps two agents out of one cell. A joint plan that
    fails is logged and listed in the report (step, team, reason); the agent then measures
    where it is.

Store-and-forward, and the report
    Drops and measurements go through the outbox (:class:`~agents.progress.Courier`) until
    the ground acknowledges them; the outbox and the progress file survive a crash, so an
    agent restarted with the same id resumes at the next step.
    :class:`~agents.report.AgentReport` is written to ``<data_dir>/report.json`` whenever
    the progress changes and on :meth:`Agent.close`, so it outlives the process.

The operator's commands
    :class:`~swarm.messages.OperatorCommand` on ``ground/command``: ``hold`` stops the
    vehicle where it is and starts no step until ``resume`` (the steps that pass are
    skipped; drifters already dropped are still read); ``recall`` flies straight home and
    ends the mission. Each command id is applied once; the command in force is in every
    :class:`~swarm.messages.AgentState` and in the progress file. Peers leave a held or
    recalled agent out of the team.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents import homing
from agents.agent_config import AgentConfig
from agents.database import DatabaseFetch
from agents.flight import UNIT_GRID, Flight, Leg, Worker, run_in_thread, run_inline
from agents.modes import Command, Home, Link, Mode, StepOutcome, StepReason
from agents.outbox import Outbox
from agents.planning import StepPlanner, planning_surrogate
from agents.progress import Courier, Progress
from agents.report import SCHEMA, AgentReport, VehicleSummary, write_report
from agents.sensors import Sensor
from agents.swarm_view import SwarmView
from agents.vehicles import Vehicle, VehicleStatus
from agents.watchdog import UplinkWatchdog
from swarm.bus.estimates import EstimateReceiver
from swarm.bus.keys import (
    ack_key,
    agents_selector,
    clock_key,
    command_key,
    database_key,
    estimate_key,
    plan_key,
    state_key,
)
from swarm.bus.node import SequenceCounter, Subscription, Transport
from swarm.errors import SwarmError
from swarm.messages import (
    Ack,
    AgentState,
    DatabaseAnnounce,
    DropEvent,
    FloodEstimate,
    Message,
    MissionClock,
    OperatorCommand,
    PlanIntent,
)
from swarm.pce.database import GridInfo
from swarm.pce.reduced import AnyDatabase
from swarm.sensing.model import FieldSurrogate
from swarm.sensing.reachable import reach_radius_m

__all__ = ["Agent", "AgentConfig", "run_inline"]

log = logging.getLogger(__name__)

Cell = tuple[int, int]


class Agent:
    """One UAV's process logic (module docstring).

    Parameters
    ----------
    transport : Transport
    cfg : AgentConfig
    sensor : Sensor
    vehicle : Vehicle, optional
        A ready-made vehicle (default: built by ``vehicle_factory``, else simulated).
    vehicle_factory : callable, optional
        ``factory(database) -> Vehicle`` once the database (its map frame) is known.
    clock : callable
        Unix time, s (tests pass a fake one).
    worker : callable
        ``worker(job)`` runs blocking work (default: a thread per job; :func:`run_inline`).
    started_at : float, optional
        Unix time the process started (the report's ``seconds``); default: now.
    """

    def __init__(
        self,
        transport: Transport,
        cfg: AgentConfig,
        sensor: Sensor,
        *,
        vehicle: Vehicle | None = None,
        vehicle_factory: Callable[[AnyDatabase], Vehicle] | None = None,
        clock: Callable[[], float] = time.time,
        worker: Worker = run_in_thread,
        started_at: float | None = None,
    ) -> None:
        cfg.check()
        self.cfg = cfg
        self.t = transport
        self.mission = transport.mission
        self.sensor = sensor
        self.clock = clock
        self.id = cfg.agent_id
        cfg.data_dir.mkdir(parents=True, exist_ok=True)
        #: (kind, payload, unix s heard) from the bus handlers and the worker, for the loop
        self.inbox: queue.SimpleQueue[tuple[str, Any, float]] = queue.SimpleQueue()
        self._worker = worker
        self.outbox = Outbox(cfg.data_dir / "outbox.sqlite", owner=self.id, clock=clock)
        self._seq = SequenceCounter()
        self._subs: list[Subscription] = []
        self.db: AnyDatabase | None = None  # dense or reduced: the agent reads its grid
        self.sur: FieldSurrogate | None = None
        #: planning steps at which this UAV had no water in reach (moved, did not drop)
        self.dry_steps: set[int] = set()
        self.db_sha = ""
        self.fetch = DatabaseFetch(self.id, transport, cfg.data_dir, worker=worker,
                                   post=self._post)  # fmt: skip
        self.planner = StepPlanner.for_agent(cfg, worker=worker, post=self._post)
        self.view = SwarmView(self.id)
        self.progress = Progress(cfg.data_dir / "progress.json", cfg.start_cell or (0, 0))
        #: where the UAV started (and goes home to), and whether that is on the map yet
        self.home_cell, self.start_placed = homing.initial_home(cfg, self.progress)
        self.courier = Courier(self.id, transport, self.outbox, self._seq, cfg.ground_id)
        self.watchdog = UplinkWatchdog(transport, self.outbox, cfg.ground_id)  # dead links
        self.flight = Flight(
            self.id, vehicle=vehicle, factory=vehicle_factory, worker=worker, post=self._post,
            tour_home=cfg.tour_home_m > 0, takeoff_alt_m=cfg.alt_m if cfg.takeoff else None,
        )  # fmt: skip
        #: (mission s, new time scale) of each clock change adopted
        self.clock_changes: list[tuple[float, float]] = []
        self._last_read_try: dict[str, float] = {}
        self._last_state = -np.inf
        self._last_link = Link.UNKNOWN
        #: (mission s, state) of every change of the ground link
        self.link_log: list[tuple[float, Link]] = []
        #: (mission s, action, command id, operator) of every command applied
        self.command_log: list[tuple[float, str, str, str]] = []
        self._started = clock()
        self._t0 = time.time() if started_at is None else started_at
        #: where the report is written (:meth:`write_report`)
        self.report_path = cfg.data_dir / "report.json"

    # ------------------------------------------------------------------ the parts' state
    @property
    def grid(self) -> GridInfo:
        """The database's grid (1 m cells before a database is known)."""
        return UNIT_GRID if self.db is None else self.db.grid

    @property
    def estimate(self) -> FloodEstimate | None:
        """The newest flood estimate heard."""
        return self.view.estimate

    @property
    def done_step(self) -> int:
        """The last step done (flown, skipped or failed); -1 before the first."""
        return self.progress.done_step

    @property
    def cell(self) -> Cell:
        """Where the agent is for planning: its last drop cell, else its start cell."""
        return self.progress.cell

    @property
    def command(self) -> Command | None:
        """The operator's command in force."""
        return self.progress.command

    @property
    def skipped_steps(self) -> list[int]:
        """Steps never flown."""
        return self.progress.skipped_steps

    @property
    def plans(self) -> list[tuple[int, list[str], NDArray[np.int64]]]:
        """(step, team, joint plan (j, h, 2)) of every step planned by this process."""
        return self.progress.plans

    @property
    def leg(self) -> Leg | None:
        """The step being flown."""
        return self.flight.leg

    @property
    def home(self) -> Home:
        """The flight home after the last drop."""
        return self.flight.home

    @property
    def vehicle(self) -> Vehicle | None:
        """The vehicle (None until the database is known)."""
        return self.flight.vehicle

    @property
    def vehicle_status(self) -> VehicleStatus | None:
        """The vehicle's last status (None right after a new route)."""
        return self.flight.status

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Subscribe to the swarm and the ground; re-send what is still unacknowledged."""
        m = self.mission
        sub = self.t.subscribe
        self._subs += [
            sub(estimate_key(m), self._on_estimate),  # small ones; large ones in chunks:
            EstimateReceiver(self.t, self._on_estimate, worker=self._worker).subscribe(),
            sub(database_key(m), self._on_announce),
            sub(ack_key(m, self.id), self._on_ack),
            sub(agents_selector(m, "state"), self._on_state, reliable=False),
            sub(agents_selector(m, "drop"), self._on_drop),
            sub(clock_key(m), self._on_clock),
            sub(command_key(m), self._on_command),
        ]
        self.outbox.retry_now()
        self.drain()

    def close(self) -> None:
        """Stop receiving, write the final report and close the outbox."""
        for s in self._subs:
            s.close()
        self._subs.clear()
        self.planner.close()  # a certificate still being computed: finished first
        self.drain()
        self.write_report(exited=True)
        self.outbox.close()
        if self.vehicle is not None:
            self.vehicle.close()

    def run(self, stop: threading.Event, *, poll_s: float = 0.02) -> None:
        """Call :meth:`tick` until ``stop`` is set or the mission is flown and acknowledged."""
        while not stop.wait(poll_s):
            self.tick()
            if self.finished():
                break

    def finished(self) -> bool:
        """Every step flown, every drifter read and every event acknowledged."""
        return (
            self.done_step >= self.cfg.steps - 1
            and self.leg is None
            and not self.progress.pending
            and self.outbox.depth() == 0
            and self.home in (Home.HOME, Home.NONE, Home.LANDED)
        )

    def _save(self) -> None:
        """Save the progress and write the report (both survive the process)."""
        self.progress.save()
        self.write_report()

    # ------------------------------------------------------------------ the inbox
    def _post(self, kind: str, payload: Any) -> None:
        """Hand ``payload`` to the loop (any thread)."""
        self.inbox.put((kind, payload, self.clock()))

    def _on_estimate(self, key: str, msg: Message) -> None:
        self._post("estimate", msg)

    def _on_clock(self, key: str, msg: Message) -> None:
        self._post("clock", msg)

    def _on_command(self, key: str, msg: Message) -> None:
        self._post("command", msg)

    def _on_announce(self, key: str, msg: Message) -> None:
        self._post("announce", msg)

    def _on_ack(self, key: str, msg: Message) -> None:
        self._post("ack", msg)

    def _on_state(self, key: str, msg: Message) -> None:
        self._post("state", msg)

    def _on_drop(self, key: str, msg: Message) -> None:
        self._post("drop", msg)

    def drain(self) -> int:
        """Apply everything in the inbox, in order, and what arrives meanwhile (a worker that
        runs inline posts at once); how many were applied."""
        n = 0
        while True:
            try:
                kind, payload, at = self.inbox.get_nowait()
            except queue.Empty:
                return n
            self._apply(kind, payload, at)
            n += 1

    def _apply(self, kind: str, msg: Any, at: float) -> None:
        if kind == "estimate" and isinstance(msg, FloodEstimate):
            # no clock check: a late joiner gets the last estimate from the cache, old by design
            self.view.hear_estimate(msg)
        elif kind == "state" and isinstance(msg, AgentState) and msg.agent != self.id:
            self._check_clock(msg, at)
            self.view.hear_state(msg, at)
        elif kind == "drop" and isinstance(msg, DropEvent):
            self.view.hear_drop(msg.agent, msg.step, msg.cell)
        elif kind == "ack" and isinstance(msg, Ack) and msg.agent == self.id:
            self._check_clock(msg, at)
            self.outbox.ack(msg.ids, kind=msg.kind)
        elif kind == "clock" and isinstance(msg, MissionClock):
            self._adopt_clock(msg, at)
        elif kind == "command" and isinstance(msg, OperatorCommand):
            if self.view.hear_command(msg):
                self._apply_command(msg)
        elif kind == "announce" and isinstance(msg, DatabaseAnnounce):
            self.fetch.announced(msg)
        elif kind == "database":
            self._database(*msg)
        elif kind == "vehicle":
            self.flight.started(*msg)
        elif kind == "certificate":
            self.planner.on_certificate(msg)

    def _check_clock(self, msg: Message, at: float) -> None:
        """Warn once per source whose stamps disagree with this clock by more than allowed.

        Joint planning picks the estimate published before each step's start,
        so every agent's clock must agree with the ground's to well under a step.
        """
        d = abs(at - msg.time)
        if self.view.note_clock(msg.src, d, self.cfg.max_clock_skew_s):
            log.warning(
                "agent %s: clock of %s differs by %.2f s (> max_clock_skew_s %.2f): "
                "synchronise the clocks (NTP) or joint plans may diverge",
                self.id, msg.src, d, self.cfg.max_clock_skew_s,
            )  # fmt: skip

    def _adopt_clock(self, msg: MissionClock, now: float) -> None:
        """Adopt a changed mission clock (the world slowed the mission down)."""
        cfg = self.cfg
        if (msg.epoch, msg.time_scale) == (cfg.epoch, cfg.time_scale) or msg.time_scale <= 0:
            return
        before = self.mission_time(now)
        self.cfg = dataclasses.replace(cfg, epoch=msg.epoch, time_scale=msg.time_scale)
        self.clock_changes.append((round(before, 1), msg.time_scale))
        log.warning(
            "agent %s: mission clock from %s: x%g -> x%g at mission time %.0f s (now %.0f s)",
            self.id, msg.src, cfg.time_scale, msg.time_scale, before, self.mission_time(now),
        )  # fmt: skip

    def _database(self, msg: DatabaseAnnounce, *result: Any) -> None:
        """A fetch's result: the database, its surrogate, or the error."""
        if self.fetch.fetched(msg, *result, now=self.clock()):
            self.db, self.sur, self.db_sha = result[0], result[1], msg.sha256
            log.info("agent %s: database %s", self.id, msg.sha256[:12])
            homing.place_start(self)

    # ------------------------------------------------------------------ the operator
    def _apply_command(self, cmd: OperatorCommand) -> None:
        p = self.progress
        if cmd.command_id in p.commands_seen:
            return  # a re-sent command (the reliable cache) is applied once
        p.commands_seen.append(cmd.command_id)
        self.command_log.append(
            (round(self.mission_time(), 1), cmd.action, cmd.command_id, cmd.operator)
        )
        before = p.command
        if before is Command.RECALL:
            log.warning("agent %s: %s from %s ignored: recalled already",
                        self.id, cmd.action, cmd.operator)  # fmt: skip
            self._save()
            return
        action = Command(cmd.action)
        p.command = None if action is Command.RESUME else action
        log.warning("agent %s: operator %s: %s (command %s; was %s)", self.id, cmd.operator,
                    cmd.action, cmd.command_id, before or "flying")  # fmt: skip
        if action is Command.RESUME and before is Command.HOLD:
            missed = range(p.done_step + 1, min(self.mission_step(), self.cfg.steps))
            if p.not_flown(missed, StepOutcome.SKIPPED, StepReason.HELD):
                log.warning("agent %s: steps %s not flown: held by the operator",
                            self.id, list(missed))  # fmt: skip
        if action is Command.HOLD:
            self._abandon_leg(StepReason.HELD)
            if self.flight.ready:
                self.flight.fly([self.flight.here(self.grid, self.cell)], self.cfg.alt_m, "to hold")
        elif action is Command.RECALL:
            self._abandon_leg(StepReason.RECALLED)
            self._recall()
        self._save()

    def _abandon_leg(self, why: StepReason) -> None:
        """Give up the step being flown (no drop: it is listed as skipped)."""
        leg = self.flight.leg
        if leg is None:
            return
        log.warning("agent %s: step %d not dropped: %s", self.id, leg.step, why)
        self.progress.not_flown([leg.step], StepOutcome.SKIPPED, why)
        self.flight.leg = None

    def _recall(self) -> None:
        """Leave the remaining steps and fly straight home (the start cell)."""
        rest = list(range(self.done_step + 1, self.cfg.steps))
        if self.progress.not_flown(rest, StepOutcome.SKIPPED, StepReason.RECALLED):
            log.warning("agent %s: recalled: steps %s not flown", self.id, rest)
        homing.straight_home(self)

    # ------------------------------------------------------------------ the loop
    def mission_step(self, now: float | None = None) -> int:
        """Planning step at ``now`` (negative before the epoch)."""
        t = self.clock() if now is None else now
        return int(np.floor((t - self.cfg.epoch) * self.cfg.time_scale / self.cfg.step_s))

    def mission_time(self, now: float | None = None) -> float:
        """Mission seconds at unix time ``now`` (negative before the epoch)."""
        t = self.clock() if now is None else now
        return (t - self.cfg.epoch) * self.cfg.time_scale

    def tick(self) -> None:
        """Apply the inbox, publish state when due, re-send due events, start, fly and finish
        steps."""
        self.drain()
        now = self.clock()
        cfg, f = self.cfg, self.flight
        if self.db is not None:
            f.ensure(self.db, self.cell, clock=self.mission_time, speed_m_s=1.2 * cfg.speed_m_s,
                     alt_m=cfg.alt_m)  # fmt: skip
        f.poll(self.mission_time(now))
        homing.check_battery(self)
        homing.start_from_vehicle(self)
        f.resume_leg(cfg.alt_m)
        if now - self._last_state >= 1.0 / cfg.state_hz:
            self._last_state = now
            self.publish_state()
        self.fetch.retry(now)
        self.watchdog.check()  # before the re-sends: a re-open makes every event due
        self.courier.resend_due(now)
        s = self.mission_step(now)
        # a (re)started agent first listens for its peers' states, or it would plan alone
        listening = now - self._started < min(2.0 / cfg.state_hz, cfg.peer_timeout_s)
        if f.leg is not None:
            st = f.status
            if (st is not None and st.arrived) or self.mission_time(now) >= f.leg.drop_by_s:
                self._drop(now)
        if self.command is Command.HOLD:
            self._read_drifters(now)  # held: no step starts, what was dropped is still read
            return
        done = self.done_step
        if f.leg is None and done < s < cfg.steps and not listening and self.start_placed:
            if s > done + 1:  # before its first step too: those steps were never measured
                missed = list(range(done + 1, s))
                self.progress.not_flown(missed, StepOutcome.SKIPPED, StepReason.BEHIND_CLOCK)
                log.warning(
                    "agent %s: steps %s skipped: the agent was behind the mission clock (down, or "
                    "x%g is more than this machine keeps up with)", self.id, missed, cfg.time_scale,
                )  # fmt: skip
            self.start_step(s)
        elif f.leg is None and s >= cfg.steps > done + 1:
            # the clock ran past the mission's end while this agent was behind: what is left
            # is not flown (and said), so the agent still reads, delivers, flies home, ends
            missed = list(range(done + 1, cfg.steps))
            self.progress.not_flown(missed, StepOutcome.SKIPPED, StepReason.TIME_RAN_OUT)
            log.warning("agent %s: steps %s not flown: the mission's time ran out first",
                        self.id, missed)  # fmt: skip
            self._save()
        self._read_drifters(now)
        if f.leg is None and self.done_step >= cfg.steps - 1:
            self._fly_home()

    def publish_state(self) -> None:
        """The agent's state on ``agent/<id>/state`` (best effort)."""
        link = Link(self.t.link_state(self.cfg.ground_id))
        if link != self._last_link:
            log.info("agent %s: ground link %s -> %s", self.id, self._last_link, link)
            self._last_link = link
            self.link_log.append((round(self.mission_time(), 2), link))
        v = self.vehicle_status
        x, y = self.flight.here(self.grid, self.cell)
        st = AgentState(
            src=self.id, seq=self._seq(), time=self.clock(), mission=self.mission,
            agent=self.id, x_m=x, y_m=y, alt_m=0.0 if v is None else v.alt_m,
            vx_mps=0.0 if v is None else v.vx_mps, vy_mps=0.0 if v is None else v.vy_mps,
            battery=1.0 if v is None or not np.isfinite(v.battery) else min(max(v.battery, 0), 1),
            mode=self.mode().value, link=link.value,
            estimate_version=self.estimate.version if self.estimate else 0,
            queue_depth=self.outbox.depth(), plan_step=max(self.done_step, 0),
            relay=self.relay() if link is Link.RELAYED else None,
            command=None if self.command is None else self.command.value,
            late_drops=self.progress.late_drops,
        )  # fmt: skip
        self.t.publish(state_key(self.mission, self.id), st)

    def mode(self) -> Mode:
        """The flight mode this agent reports (:meth:`Mode.of`)."""
        return Mode.of(self.command, self.home, leg=self.leg is not None,
                       begun=self.done_step >= 0, finished=self.finished())  # fmt: skip

    def relay(self) -> str | None:
        """The peer this agent reaches the ground through: one it has a direct link to that
        says its own ground link is direct (the first by id); None if none is known."""
        for a in self.view.direct_peers(self.clock(), self.cfg.peer_timeout_s):
            if self.t.link_state(a) == Link.DIRECT:
                return a
        return None

    def _spacing(self) -> tuple[float, float]:
        return self.grid.spacing

    # ------------------------------------------------------------------ planning
    def team(self) -> list[str]:
        """Ids planned together: this agent and every peer heard within the timeout that no
        operator's command holds or recalled."""
        return self.view.team(self.clock(), self.cfg.peer_timeout_s)

    def _position(self, agent: str, t: int) -> Cell:
        """Where ``agent`` is when database step ``t`` is planned: its last drop before it."""
        return self.view.position(agent, t, self.cell, self.grid)

    def _estimate_for(self, step: int) -> FloodEstimate | None:
        """The newest estimate published before planning step ``step`` began.

        Every agent picks the same one, whatever the order in which the
        step's own measurements and estimates reach it (clocks are assumed
        synchronised to well under a step).
        """
        return self.view.estimate_before(
            self.cfg.epoch + step * self.cfg.step_s / self.cfg.time_scale
        )

    def plan(self, step: int) -> tuple[Cell, list[str], NDArray[np.int64]]:
        """(my drop cell, team, the team's plan (j, h, 2)) for planning step ``step``."""
        team = self.team()
        t = self.cfg.first_step + step
        starts = np.array([self._position(a, t) for a in team], dtype=np.int64)
        sur, db = self.sur, self.db
        est = self._estimate_for(step)
        self.progress.plan_inputs[step] = {
            "estimate_version": est.version if est is not None else 0,
            "starts": starts.tolist(),
            "database": self.db_sha if db is not None else None,
        }
        if sur is None or db is None:
            # no database yet: measure where we are (still informative, never idle)
            return self.cell, team, starts[:, None, :]
        cells = self._solve(sur, t, starts, est, team=team, step=step)
        c = cells[team.index(self.id), 0]
        return (int(c[0]), int(c[1])), team, cells

    def _solve(
        self, sur: FieldSurrogate, t: int, starts: NDArray[np.int64],
        est: FloodEstimate | None, *, team: list[str], step: int,
    ) -> NDArray[np.int64]:  # fmt: skip
        """The planner's call, in one place: the team's drop cells (j, h, 2) from ``starts``
        at database step ``t`` on the posterior ``est`` (None: the model's prior), on the
        estimate's local surrogate where it holds step ``t``, else on the database's PCE.
        A UAV with no water in reach moves towards it and does not drop (:attr:`dry_steps`)."""
        used, posterior = planning_surrogate(sur, est, self.db_sha, t)
        wet = self.planner.solve(used, posterior, starts, team, step=step, db_step=t,
                                 spacing=self._spacing())  # fmt: skip
        self.view.note_moves(team, t, wet.able, wet.moves)
        if not wet.able[team.index(self.id)]:
            self.dry_steps.add(step)
        return wet.cells()

    # ------------------------------------------------------------------ one step
    def start_step(self, step: int) -> None:
        """Plan step ``step``, announce the intent and send the vehicle to the drop cell."""
        team = self.team()
        try:
            cell, team, cells = self.plan(step)
        except SwarmError as exc:  # a bad input to the planner must not end the mission
            self.progress.plan_failed(step, team, str(exc))
            log.error("agent %s: step %d: planning failed, measuring where it is: %s (team %s)",
                      self.id, step, exc, team)  # fmt: skip
            cell, team, cells = self.cell, [self.id], np.array([[self.cell]], dtype=np.int64)
        t = self.cfg.first_step + step
        route = self._route(step, t, cell) if self.db is not None else []
        intent = PlanIntent(
            src=self.id, seq=self._seq(), time=self.clock(), mission=self.mission, agent=self.id,
            estimate_version=self.estimate.version if self.estimate else 0,
            first_step=t, cells=cells[team.index(self.id)],
            drop_times=np.asarray(
                self.cfg.epoch
                + (step + np.arange(cells.shape[1])) * self.cfg.step_s / self.cfg.time_scale,
                dtype=np.float64,
            ),
            route=np.asarray(route, dtype=np.float32).reshape(-1, 2) if route else None,
        )  # fmt: skip
        self.t.publish(plan_key(self.mission, self.id), intent)
        self.plans.append((step, team, np.asarray(cells).copy()))
        # with no database there is no route and no vehicle: the drop happens right here
        drop_by = (step + 1) * self.cfg.step_s - self.cfg.read_window_s - 1.0 if route else -np.inf
        drop = step not in self.dry_steps
        self.flight.begin_leg(Leg(step, t, cell, drop_by, tuple(route), drop=drop),
                              self.cfg.alt_m)  # fmt: skip
        log.info("agent %s: step %d, team %s, to %s", self.id, step, team, cell)

    def _route(self, step: int, t: int, cell: Cell) -> list[tuple[float, float]]:
        """The route to the drop (local x, y in m): the geodesic over the estimated flood when
        it fits the reach, else straight (:meth:`Flight.route_to`)."""
        est = self._estimate_for(step) or self.estimate
        flooded = None
        if est is not None:
            idx = int(np.clip(t - est.first_step, 0, est.flooded.shape[0] - 1))
            flooded = np.asarray(est.flooded[idx], dtype=bool)
        budget = reach_radius_m(self.cfg.speed_m_s, self.cfg.step_s, self.cfg.tau_s)
        # the time to the drop deadline, flown at the planning speed with a 20 % margin
        drop_by = (step + 1) * self.cfg.step_s - self.cfg.read_window_s - 1.0
        spare_m = 0.8 * self.cfg.speed_m_s * (drop_by - self.mission_time())
        return self.flight.route_to(
            self.grid, flooded, self.cell, cell, budget_m=budget, spare_m=spare_m,
            extend=self.cfg.extend_legs, seed=step,
        )  # fmt: skip

    def _announce_route(self, route: list[tuple[float, float]]) -> None:
        """A plan with no drops left and the route home (what the dashboard draws)."""
        intent = PlanIntent(
            src=self.id, seq=self._seq(), time=self.clock(), mission=self.mission, agent=self.id,
            estimate_version=self.estimate.version if self.estimate else 0,
            first_step=self.cfg.first_step + self.cfg.steps, cells=np.zeros((0, 2), np.int64),
            drop_times=np.zeros(0), route=np.asarray(route, dtype=np.float32).reshape(-1, 2),
        )  # fmt: skip
        self.t.publish(plan_key(self.mission, self.id), intent)

    def _fly_home(self) -> None:
        """After the last drop: a coverage tour home (to the start cell), then done."""
        f = self.flight
        if f.home is Home.FLYING:
            f.arrived_home()
            return
        if f.home is not Home.PENDING:
            return
        est = self.estimate
        flooded = None if est is None or self.db is None else np.asarray(est.flooded[-1], bool)
        route = f.tour_home(
            self.grid, flooded, self.cell, self.home_cell, budget_m=self.cfg.tour_home_m,
            seed=self.cfg.steps, alt_m=self.cfg.alt_m,
        )  # fmt: skip
        if route is not None:
            self._announce_route(route)

    def _drop(self, now: float) -> None:
        """Release the drifter where the vehicle is; the drop event goes through the outbox.

        No release, no drop event: without an autopilot the step is skipped; a release that
        raises fails the step (both said in the log and the report)."""
        f, leg = self.flight, self.flight.leg
        assert leg is not None
        f.leg = None
        if not leg.drop:  # no water in reach: the UAV moved towards it, a drifter would strand
            why = f"no cell in reach predicted deeper than the draft ({self.cfg.draft_m:g} m)"
            log.warning("agent %s: step %d: %s: moved towards water, no drop", self.id, leg.step,
                        why)  # fmt: skip
            self.progress.not_flown([leg.step], StepOutcome.SKIPPED, StepReason.NO_WATER, why)
            self._save()
            return
        if f.vehicle is not None and not f.ready:
            # no autopilot, no release: a drop event now would be data about nothing
            log.error("agent %s: step %d: no drop, the autopilot is not connected (%s)",
                      self.id, leg.step, f.error)  # fmt: skip
            self.progress.not_flown([leg.step], StepOutcome.SKIPPED, StepReason.NO_AUTOPILOT,
                                    f.error or "")  # fmt: skip
            self._save()
            return
        x, y = self.grid.centre_m(leg.cell)
        late = False
        if f.vehicle is not None:
            try:
                f.vehicle.release()
            except Exception as exc:  # any failure: no drifter left the vehicle
                why = f"{type(exc).__name__}: {exc}"
                log.error("agent %s: step %d: release failed, no drop event sent: %s",
                          self.id, leg.step, why)  # fmt: skip
                self.progress.not_flown([leg.step], StepOutcome.FAILED,
                                        StepReason.RELEASE_FAILED, why)  # fmt: skip
                self._save()
                return
            st = f.status
            if st is not None:
                x, y, late = st.x_m, st.y_m, not st.arrived
                if late:
                    log.warning("agent %s: step %d: not at the drop cell in time, dropping here",
                                self.id, leg.step)  # fmt: skip
        cell = self.grid.cell_of(x, y)
        drop = self.courier.drop(leg.step, leg.t, x, y, cell, now)
        self.view.hear_drop(self.id, leg.t, cell)
        # the read window ends with the step, or later when the drop came late; reads are
        # keyed by the millisecond, so a late end is rounded up to one past the drop's window
        late_end = math.ceil((self.mission_time(now) + self.cfg.read_window_s) * 1000.0 + 1.0)
        t1 = max((leg.step + 1) * self.cfg.step_s, late_end / 1000.0)
        self.progress.pending.append((leg.step, drop, t1))
        self.progress.flown(leg.step, drop, late=late)
        self._save()
        log.info("agent %s: step %d, dropped %s at %s", self.id, leg.step, drop.drifter_id, cell)

    def _read_drifters(self, now: float) -> None:
        """Read every drifter whose window has ended; a failed read is tried again in 1 s."""
        p = self.progress
        if not p.pending:
            return
        tau = self.mission_time(now)
        done = []
        for i, (step, drop, t1) in enumerate(p.pending):
            if tau < t1 or now - self._last_read_try.get(drop.drifter_id, -np.inf) < 1.0:
                continue
            self._last_read_try[drop.drifter_id] = now
            try:
                r = self.sensor.read(drop, t1)
            except SwarmError as exc:  # the world refused: the reading is lost, say so
                log.error("agent %s: drifter %s cannot be read: %s", self.id, drop.drifter_id, exc)
                p.read_failed(step, str(exc))
                done.append(i)
                continue
            if r is None:
                continue
            cell = self.grid.cell_of(r.x_m, r.y_m)
            meas = self.courier.measurement(step, drop, r, cell, now)
            p.measured(step, meas.measurement_id)
            done.append(i)
            log.info("agent %s: step %d, drifter at %s, v = %s", self.id, step, cell, r.velocity)
        if done:
            p.pending = [x for i, x in enumerate(p.pending) if i not in done]
            self._save()

    # ------------------------------------------------------------------ the report
    def report(self, *, exited: bool = False, seconds: float | None = None) -> AgentReport:
        """The agent's report now (:class:`~agents.report.AgentReport`)."""
        p, f = self.progress, self.flight
        return AgentReport(
            schema=SCHEMA, agent=self.id, mission=self.mission, written_at=time.time(),
            exited=exited, steps_flown=p.done_step + 1, queued=self.outbox.depth(),
            finished=self.finished(), estimate_version=self.estimate.version if self.estimate
            else 0, coverage={k: float(v) for k, v in f.coverage.items()},
            late_drops=p.late_drops, planning_errors=p.planning_errors,
            skipped_steps=tuple(p.skipped_steps), clock_changes=tuple(self.clock_changes),
            relayed_sent=self.courier.relayed_sent, link_log=tuple(self.link_log),
            track=tuple(f.track), vehicle=VehicleSummary(**f.summary()), plans=p.plan_records(),
            plan_failures=tuple(p.plan_failures),
            certificates=tuple(self.planner.certificates), steps=tuple(p.steps[s] for s in sorted(p.steps)),
            command=None if p.command is None else p.command.value, home=f.home,
            bus=self.t.counters.snapshot(), bad_messages=self.t.stats.snapshot(),
            seconds=(time.time() - self._t0) if seconds is None else seconds,
        )  # fmt: skip

    def write_report(self, *, exited: bool = False, seconds: float | None = None) -> AgentReport:
        """Write the report to :attr:`report_path` (atomically) and return it."""
        rep = self.report(exited=exited, seconds=seconds)
        write_report(self.report_path, rep)
        return rep
