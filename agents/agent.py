"""The UAV agent: plan the swarm's drops locally, drop, measure, and never lose a measurement.

:class:`Agent` runs over any :class:`~swarm.bus.node.Transport` with a durable
:class:`~agents.outbox.Outbox`, a vehicle (:mod:`agents.vehicles`: the
simulated point mass, or an autopilot over MAVLink) and a drifter sensor
(:mod:`agents.sensors`).

One planning step ``s`` (mission time ``[s dT, (s + 1) dT)``)
    At its start the agent plans the swarm's drops (below), publishes its
    :class:`~swarm.messages.PlanIntent` and flies to its drop cell along the
    geodesic of the flood cost map (:func:`swarm.routing.legs.plan_leg`). On
    arrival it releases a drifter and publishes the
    :class:`~swarm.messages.DropEvent` (at the latest, ``read_window_s``
    before the step ends, wherever it is then). At the step's end it reads
    the drifter's track over the last ``read_window_s`` and publishes the
    :class:`~swarm.messages.Measurement`: the drifter's velocity where it
    drifted to. A read that fails (the world or the drifter out of reach) is
    retried until it succeeds; its answer does not depend on when it is made.

Joint planning without a central planner
    At each planning step every agent solves the same joint problem from the
    state the swarm shares: the team (itself and every peer whose state it
    heard within ``peer_timeout_s``, sorted by id), each member's position
    (its last drop cell, from the drop events every agent publishes, else its
    start cell), and the latest flood estimate (its version, parameters and
    covariance, which hold every past measurement). The planner
    (:func:`swarm.sensing.select.plan_drops`) is deterministic, so agents with
    the same view choose the same plan; each flies its own row. A peer that
    went silent is dropped from the team and planned around; the separation
    rule keeps two agents out of one cell.

Store-and-forward
    A drop or measurement goes into the outbox (fsynced) before it is sent.
    It is re-sent with backoff, with a fresh sequence number (the bus drops
    repeats of one (source, sequence)), until the ground acknowledges its id;
    the ground's store is idempotent by id, so after an outage everything
    arrives exactly once. The outbox and a small progress file survive a
    crash: an agent restarted with the same id resumes at the next step and
    re-sends what was not acknowledged.

The operator's commands
    :class:`~swarm.messages.OperatorCommand` on ``ground/command`` (the
    dashboard's controls): ``hold`` stops the vehicle where it is and starts
    no step until ``resume`` (the steps that pass are listed as skipped;
    drifters already dropped are still read and delivered); ``recall`` flies
    straight home and ends the mission. Each command id is applied once; the
    command in force is in every :class:`~swarm.messages.AgentState` and in
    the progress file, so a restarted agent keeps it. Peers leave a held or
    recalled agent out of the team.

Without the ground
    The agent keeps planning on its latest estimate and database; its
    measurements wait in the outbox, and reach the ground through a peer
    when the bus relays them (every node is a router).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.outbox import Outbox
from agents.sensors import Sensor
from agents.vehicles import Vehicle, VehicleError, VehicleLinkError, VehicleStatus
from swarm.bus.keys import (
    ack_key,
    agents_selector,
    clock_key,
    command_key,
    database_key,
    drop_key,
    estimate_key,
    measurement_key,
    plan_key,
    state_key,
)
from swarm.bus.node import SequenceCounter, Subscription, Transport, fetch_database
from swarm.errors import InputError, SwarmError
from swarm.messages import (
    Ack,
    AgentState,
    DatabaseAnnounce,
    DropEvent,
    FloodEstimate,
    Measurement,
    Message,
    MissionClock,
    OperatorCommand,
    PlanIntent,
    decode,
    encode,
)
from swarm.pce.database import CoefficientDatabase, read_database
from swarm.routing.missions import simplify_xy
from swarm.sensing.model import VelocitySurrogate
from swarm.sensing.reachable import reach_radius_m
from swarm.sensing.select import plan_drops, plan_two_step_exact

__all__ = ["Agent", "AgentConfig"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AgentConfig:
    """Settings of one agent.

    Attributes
    ----------
    agent_id : str
    start_cell : (row, col)
        Where the UAV starts on the database's grid.
    data_dir : Path
        Holds ``outbox.sqlite``, ``progress.json`` and the fetched database.
    epoch : float
        Wall time (unix s) at which planning step 0 starts.
    time_scale : float
        Mission seconds per wall second (1 on a real UAV, > 1 in simulation).
    first_step, steps : int
        Database step of planning step 0, and the number of steps flown.
    extend_legs : bool
        Spend a leg's spare time on flooded checkpoints before the drop
        (:func:`swarm.routing.legs.extend_leg`; the drop stays in time).
    tour_home_m : float
        Distance budget of the coverage tour home after the last drop, m (the
        tour is the direct geodesic when the budget is shorter; 0: stay).
    """

    agent_id: str
    start_cell: tuple[int, int]
    data_dir: Path
    epoch: float
    time_scale: float = 1.0
    first_step: int = 10
    steps: int = 10
    speed_m_s: float = 10.0
    step_s: float = 90.0
    tau_s: float = 60.0
    horizon: int = 2
    criterion: str = "a_opt"
    min_separation_m: float = 0.0
    state_hz: float = 2.0
    peer_timeout_s: float = 3.0
    ground_id: str = "ground"
    max_clock_skew_s: float = 1.0
    read_window_s: float = 10.0
    alt_m: float = 50.0
    extend_legs: bool = True
    tour_home_m: float = 1500.0

    def check(self) -> None:
        """InputError naming the first bad setting."""
        if self.time_scale <= 0 or self.state_hz <= 0 or self.peer_timeout_s <= 0:
            raise InputError("time_scale, state_hz and peer_timeout_s must be > 0")
        if self.steps < 1 or self.horizon < 1 or self.first_step < 0:
            raise InputError("steps and horizon must be >= 1 and first_step >= 0")
        if not 0 < self.read_window_s < self.step_s - 1.0:
            raise InputError(
                f"read_window_s {self.read_window_s}: must be > 0 and under step_s - 1 s"
            )
        reach_radius_m(self.speed_m_s, self.step_s, self.tau_s)
        if not self.tour_home_m >= 0:
            raise InputError(f"tour_home_m must be >= 0, got {self.tour_home_m}")


class Agent:
    """One UAV's process logic (module docstring)."""

    def __init__(
        self,
        transport: Transport,
        cfg: AgentConfig,
        sensor: Sensor,
        *,
        vehicle: Vehicle | None = None,
        vehicle_factory: Callable[[CoefficientDatabase], Vehicle] | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        cfg.check()
        self.cfg = cfg
        self.t = transport
        self.mission = transport.mission
        self.sensor = sensor
        self.clock = clock
        self.id = cfg.agent_id
        cfg.data_dir.mkdir(parents=True, exist_ok=True)
        self.outbox = Outbox(cfg.data_dir / "outbox.sqlite", owner=self.id, clock=clock)
        self._seq = SequenceCounter()
        self._lock = threading.Lock()
        self._subs: list[Subscription] = []
        self.db: CoefficientDatabase | None = None
        self.sur: VelocitySurrogate | None = None
        self.db_sha = ""
        self.estimate: FloodEstimate | None = None
        self.peers: dict[str, tuple[AgentState, float]] = {}
        self.drops: dict[str, dict[int, tuple[int, int]]] = {}  # id -> {database step: cell}
        # where peers were before their first drop, in metres: a peer's state can come before
        # this agent has the database whose grid turns metres into cells
        self.origins: dict[str, tuple[float, float]] = {}
        self.estimates: list[FloodEstimate] = []  # the latest few, by version
        self.cell: tuple[int, int] = (int(cfg.start_cell[0]), int(cfg.start_cell[1]))
        self.done_step = -1
        self.vehicle = vehicle
        #: builds the vehicle once the database (its map frame) is known; None: the sim
        self._vehicle_factory = vehicle_factory
        self._vehicle_started = False
        self._vehicle_error: str | None = None  # why the last start failed
        self._vehicle_retry_at = 0.0
        self._vehicle_trying = threading.Event()
        self.vehicle_status: VehicleStatus | None = None
        self.leg: _Leg | None = None
        #: planning steps never flown: the agent was behind the clock when they began
        self.skipped_steps: list[int] = []
        #: (mission s, new time scale) of each clock change adopted
        self.clock_changes: list[tuple[float, float]] = []
        #: the tour home after the last drop: "pending", "flying", "home" or "none" (not flown)
        self.home = "pending" if cfg.tour_home_m > 0 else "none"
        #: drops whose drifters are still to be read: (step, drop, end of the read window, mission s)
        self.pending: list[tuple[int, DropEvent, float]] = []
        self._last_read_try: dict[str, float] = {}
        self.late_drops = 0
        self.planning_errors = 0  # steps planned alone, here, because the joint plan failed
        #: (mission s, x m, y m) of the vehicle every 2 mission s
        self.track: list[tuple[float, float, float]] = []
        #: events sent (or re-sent) while the ground was reached only through a peer
        self.relayed_sent = 0
        self._last_state = -np.inf
        self.events: list[str] = []
        self._skew_warned: set[str] = set()
        self._last_link = "unknown"
        #: (mission s, state) of every change of the ground link
        self.link_log: list[tuple[float, str]] = []
        self._pending_announce: DatabaseAnnounce | None = None
        self._last_fetch_try = -np.inf
        self._started = clock()
        #: legs flown and flooded ground inspected, geodesic against straight legs
        self.coverage: dict[str, float] = dict.fromkeys(
            ("legs", "geodesic_legs", "distance_m", "flooded_cells", "straight_distance_m",
             "straight_flooded_cells", "checkpoints", "home_distance_m", "home_flooded_cells",
             "home_straight_flooded_cells"), 0.0,
        )  # fmt: skip
        #: largest |local clock - sender's stamp| seen per source, s (a lower bound of the skew
        #: plus the delivery delay)
        self.skew: dict[str, float] = {}
        #: (step, team, joint plan (j, h, 2)) of every step flown by this process
        self.plans: list[tuple[int, list[str], NDArray[np.int64]]] = []
        #: what each step's joint plan was made from (estimate version, the team's starts):
        #: agents that plan from the same inputs must agree; late data makes inputs differ
        self.plan_inputs: dict[int, dict[str, Any]] = {}
        #: the operator's command in force ("hold" or "recall"), None for none
        self.command: str | None = None
        self._commands_seen: list[str] = []
        self._command_inbox: list[OperatorCommand] = []
        #: every command heard, by id: (action, agents) in the order received
        self._team_commands: dict[str, tuple[str, tuple[str, ...]]] = {}
        #: (mission s, action, command id, operator) of every command applied
        self.command_log: list[tuple[float, str, str, str]] = []
        self._load_progress()

    # ------------------------------------------------------------------ persistence
    def _progress_path(self) -> Path:
        return self.cfg.data_dir / "progress.json"

    def _load_progress(self) -> None:
        p = self._progress_path()
        if p.exists():
            try:
                d = json.loads(p.read_text())
                self.done_step = int(d["done_step"])
                self.cell = (int(d["cell"][0]), int(d["cell"][1]))
                self.pending = [
                    (int(st), decode(bytes.fromhex(hx), DropEvent), float(t1))
                    for st, hx, t1 in d.get("pending", [])
                ]
                cmd = d.get("command")
                self.command = None if cmd is None else str(cmd)
                self._commands_seen = [str(c) for c in d.get("commands_seen", [])]
            except (ValueError, KeyError, TypeError, SwarmError) as exc:
                raise InputError(f"{p}: not an agent progress file ({exc})") from exc

    def _save_progress(self) -> None:
        p = self._progress_path()
        tmp = p.with_suffix(".tmp")
        pending = [[st, encode(d).hex(), t1] for st, d, t1 in self.pending]
        tmp.write_text(
            json.dumps({
                "done_step": self.done_step, "cell": list(self.cell), "pending": pending,
                "command": self.command, "commands_seen": self._commands_seen[-256:],
            })
        )  # fmt: skip
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, p)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Subscribe to the swarm and the ground; re-send what is still unacknowledged."""
        m = self.mission
        sub = self.t.subscribe
        self._subs += [
            sub(estimate_key(m), self._on_estimate),
            sub(database_key(m), self._on_announce),
            sub(ack_key(m, self.id), self._on_ack),
            sub(agents_selector(m, "state"), self._on_state, reliable=False),
            sub(agents_selector(m, "drop"), self._on_drop),
            sub(clock_key(m), self._on_clock),
            sub(command_key(m), self._on_command),
        ]
        self.outbox.retry_now()

    def close(self) -> None:
        """Stop receiving and close the outbox."""
        for s in self._subs:
            s.close()
        self._subs.clear()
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
            and not self.pending
            and self.outbox.depth() == 0
            and self.home in ("home", "none")
        )

    # ------------------------------------------------------------------ handlers
    def _check_clock(self, msg: Message) -> None:
        """Warn once per source whose stamps disagree with this clock by more than allowed.

        Joint planning picks the estimate published before each step's start,
        so every agent's clock must agree with the ground's to well under a step.
        """
        d = abs(self.clock() - msg.time)
        if d > self.skew.get(msg.src, 0.0):
            self.skew[msg.src] = d
        if d > self.cfg.max_clock_skew_s and msg.src not in self._skew_warned:
            self._skew_warned.add(msg.src)
            log.warning(
                "agent %s: clock of %s differs by %.2f s (> max_clock_skew_s %.2f): "
                "synchronise the clocks (NTP) or joint plans may diverge",
                self.id, msg.src, d, self.cfg.max_clock_skew_s,
            )  # fmt: skip

    def _on_estimate(self, key: str, msg: Message) -> None:
        # no clock check here: a late joiner gets the last estimate from the cache, old by design
        if isinstance(msg, FloodEstimate):
            with self._lock:
                if self.estimate is None or msg.version > self.estimate.version:
                    self.estimate = msg
                if all(e.version != msg.version for e in self.estimates):
                    self.estimates = sorted([*self.estimates, msg], key=lambda e: e.version)[-8:]

    def _on_clock(self, key: str, msg: Message) -> None:
        """Adopt a changed mission clock (the world slowed the mission down)."""
        if not isinstance(msg, MissionClock):
            return
        cfg = self.cfg
        if (msg.epoch, msg.time_scale) == (cfg.epoch, cfg.time_scale) or msg.time_scale <= 0:
            return
        now = self.clock()
        before = self.mission_time(now)
        self.cfg = dataclasses.replace(cfg, epoch=msg.epoch, time_scale=msg.time_scale)
        self.clock_changes.append((round(before, 1), msg.time_scale))
        log.warning(
            "agent %s: mission clock from %s: x%g -> x%g at mission time %.0f s (now %.0f s)",
            self.id, msg.src, cfg.time_scale, msg.time_scale, before, self.mission_time(now),
        )  # fmt: skip

    def _on_command(self, key: str, msg: Message) -> None:
        """Queue an operator's command for the loop (applied in :meth:`tick`); note whom it
        holds or recalls, so that every agent leaves them out of the team at once."""
        if not isinstance(msg, OperatorCommand):
            return
        with self._lock:
            if msg.command_id in self._team_commands:
                return
            self._team_commands[msg.command_id] = (msg.action, msg.agents)
            if not msg.agents or self.id in msg.agents:
                self._command_inbox.append(msg)

    def commanded(self, agent: str) -> str | None:
        """The operator's command in force for ``agent`` as this agent heard them ("hold",
        "recall" or None), in the order received; a recall is final."""
        state: str | None = None
        with self._lock:
            for action, targets in self._team_commands.values():
                if (targets and agent not in targets) or state == "recall":
                    continue
                state = None if action == "resume" else action
        return state

    def _apply_commands(self) -> None:
        with self._lock:
            inbox, self._command_inbox = self._command_inbox, []
        for cmd in inbox:
            if cmd.command_id in self._commands_seen:
                continue  # a re-sent command (the reliable cache) is applied once
            self._commands_seen.append(cmd.command_id)
            self.command_log.append(
                (round(self.mission_time(), 1), cmd.action, cmd.command_id, cmd.operator)
            )
            before = self.command
            if self.command == "recall":
                log.warning("agent %s: %s from %s ignored: recalled already",
                            self.id, cmd.action, cmd.operator)  # fmt: skip
                self._save_progress()
                continue
            self.command = None if cmd.action == "resume" else cmd.action
            log.warning("agent %s: operator %s: %s (command %s; was %s)", self.id, cmd.operator,
                        cmd.action, cmd.command_id, before or "flying")  # fmt: skip
            if cmd.action == "resume" and before == "hold":
                missed = list(range(self.done_step + 1, min(self.mission_step(), self.cfg.steps)))
                if missed:
                    self.skipped_steps += missed
                    self.done_step = missed[-1]
                    log.warning("agent %s: steps %s not flown: held by the operator",
                                self.id, missed)  # fmt: skip
            if cmd.action in ("hold", "recall"):
                self._abandon_leg(cmd.action)
                if cmd.action == "recall":
                    self._recall()
                else:
                    self._hold_here()
            self._save_progress()

    def _abandon_leg(self, why: str) -> None:
        """Give up the step being flown (no drop: it is listed as skipped)."""
        if self.leg is None:
            return
        log.warning("agent %s: step %d not dropped: %s", self.id, self.leg.step, why)
        self.skipped_steps.append(self.leg.step)
        self.done_step = self.leg.step
        self.leg = None

    def _here(self) -> tuple[float, float]:
        hx, hy = self._spacing()
        v = self.vehicle_status
        if v is None:
            return ((self.cell[1] + 0.5) * hx, (self.cell[0] + 0.5) * hy)
        return (v.x_m, v.y_m)

    def _hold_here(self) -> None:
        if self.vehicle is None or not self._vehicle_started:
            return
        try:
            self.vehicle.fly_route([self._here()], self.cfg.alt_m)
            self.vehicle_status = None
        except VehicleError as exc:
            log.error("agent %s: the vehicle refused to hold: %s", self.id, exc)

    def _recall(self) -> None:
        """Leave the remaining steps and fly straight home (the start cell)."""
        rest = list(range(self.done_step + 1, self.cfg.steps))
        if rest:
            self.skipped_steps += rest
            log.warning("agent %s: recalled: steps %s not flown", self.id, rest)
        self.done_step = max(self.done_step, self.cfg.steps - 1)
        hx, hy = self._spacing()
        home = ((self.cfg.start_cell[1] + 0.5) * hx, (self.cfg.start_cell[0] + 0.5) * hy)
        self.home = "none"
        if self.vehicle is None or not self._vehicle_started or self.db is None:
            return
        try:
            self.vehicle.fly_route([home], self.cfg.alt_m)
        except VehicleError as exc:
            log.error("agent %s: the vehicle refused to fly home: %s", self.id, exc)
            return
        self.vehicle_status = None
        self.home = "flying"
        self._announce_route([home])

    def _on_announce(self, key: str, msg: Message) -> None:
        if not isinstance(msg, DatabaseAnnounce) or msg.sha256 == self.db_sha:
            return
        path = self.cfg.data_dir / f"pce-{msg.sha256[:16]}.h5"
        try:
            if not path.exists():
                data = fetch_database(self.t, msg)
                tmp = path.with_suffix(".tmp")
                tmp.write_bytes(data)
                os.replace(tmp, path)
            db = read_database(path)
        except SwarmError as exc:
            log.warning("agent %s: database %s not usable: %s", self.id, msg.sha256[:12], exc)
            self._pending_announce = msg  # tick() tries again
            return
        self._pending_announce = None
        with self._lock:
            self.db, self.sur, self.db_sha = db, VelocitySurrogate(db), msg.sha256
        self.events.append(f"database {msg.sha256[:12]}")

    def _on_ack(self, key: str, msg: Message) -> None:
        if isinstance(msg, Ack) and msg.agent == self.id:
            self._check_clock(msg)
            self.outbox.ack(msg.ids, kind=msg.kind)

    def _on_state(self, key: str, msg: Message) -> None:
        if isinstance(msg, AgentState) and msg.agent != self.id:
            self._check_clock(msg)
            with self._lock:
                self.peers[msg.agent] = (msg, self.clock())
                if msg.mode == "idle":
                    self.origins[msg.agent] = (float(msg.x_m), float(msg.y_m))

    def _on_drop(self, key: str, msg: Message) -> None:
        if isinstance(msg, DropEvent):
            with self._lock:
                self.drops.setdefault(msg.agent, {})[msg.step] = msg.cell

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
        """Publish state when due, re-send due events, start, fly and finish steps."""
        now = self.clock()
        self._poll_vehicle()
        if self._command_inbox:
            self._apply_commands()
        if now - self._last_state >= 1.0 / self.cfg.state_hz:
            self._last_state = now
            self.publish_state()
        if self._pending_announce is not None and now - self._last_fetch_try >= 2.0:
            self._last_fetch_try = now
            self._on_announce("", self._pending_announce)
        for item in self.outbox.due(now, limit=50):
            self._resend(item.kind, item.payload, now)
        s = self.mission_step(now)
        # a (re)started agent first listens for its peers' states, or it would plan alone
        listening = now - self._started < min(2.0 / self.cfg.state_hz, self.cfg.peer_timeout_s)
        if self.leg is not None:
            st = self.vehicle_status
            if (st is not None and st.arrived) or self.mission_time(now) >= self.leg.drop_by_s:
                self._drop(now)
        if self.command == "hold":
            self._read_drifters(now)  # held: no step starts, what was dropped is still read
            return
        if self.leg is None and self.done_step < s < self.cfg.steps and not listening:
            if s > self.done_step + 1 and self.done_step >= 0:
                missed = list(range(self.done_step + 1, s))
                self.skipped_steps += missed
                log.warning(
                    "agent %s: steps %s skipped: the agent was behind the mission clock (down, or "
                    "x%g is more than this machine keeps up with)",
                    self.id, missed, self.cfg.time_scale,
                )  # fmt: skip
            self.start_step(s)
        elif self.leg is None and s >= self.cfg.steps > self.done_step + 1:
            # the clock ran past the mission's end while this agent was behind: what is left
            # is not flown (and said), so the agent still reads, delivers, flies home, ends
            missed = list(range(self.done_step + 1, self.cfg.steps))
            self.skipped_steps += missed
            log.warning("agent %s: steps %s not flown: the mission's time ran out first",
                        self.id, missed)  # fmt: skip
            self.done_step = self.cfg.steps - 1
            self._save_progress()
        self._read_drifters(now)
        if self.leg is None and self.done_step >= self.cfg.steps - 1:
            self._fly_home()

    def _resend(self, kind: str, payload: bytes, now: float) -> None:
        msg = decode(payload)
        fresh = dataclasses.replace(msg, seq=self._seq(), time=now)
        if self.t.link_state(self.cfg.ground_id) == "relayed":
            self.relayed_sent += 1
        key = (drop_key if kind == "drop" else measurement_key)(self.mission, self.id)
        self.t.publish_reliable(key, fresh)
        self.outbox.mark_sent([self._msg_id(msg)], now, kind=kind)

    @staticmethod
    def _msg_id(msg: Message) -> str:
        if isinstance(msg, DropEvent):
            return msg.drop_id
        if isinstance(msg, Measurement):
            return msg.measurement_id
        raise InputError(f"not an outbox message: {type(msg).__name__}")

    def publish_state(self) -> None:
        """The agent's state on ``agent/<id>/state`` (best effort)."""
        hx, hy = self._spacing()
        link = self.t.link_state(self.cfg.ground_id)
        if link != self._last_link:
            log.info("agent %s: ground link %s -> %s", self.id, self._last_link, link)
            self._last_link = link
            self.link_log.append((round(self.mission_time(), 2), link))
        v = self.vehicle_status
        x, y = (
            ((self.cell[1] + 0.5) * hx, (self.cell[0] + 0.5) * hy) if v is None else (v.x_m, v.y_m)
        )
        mode = "idle" if self.done_step < 0 and self.leg is None else "measure"
        if self.leg is not None:
            mode = "transit"
        if self.command == "hold":
            mode = "hold"
        elif self.home == "flying":
            mode = "rtl"
        elif self.home == "home" or (self.command == "recall" and self.finished()):
            mode = "landed"
        elif self.command == "recall":
            mode = "rtl"
        st = AgentState(
            src=self.id, seq=self._seq(), time=self.clock(), mission=self.mission,
            agent=self.id, x_m=x, y_m=y, alt_m=0.0 if v is None else v.alt_m,
            vx_mps=0.0 if v is None else v.vx_mps, vy_mps=0.0 if v is None else v.vy_mps,
            battery=1.0 if v is None or not np.isfinite(v.battery) else min(max(v.battery, 0), 1),
            mode=mode, link=link,
            estimate_version=self.estimate.version if self.estimate else 0,
            queue_depth=self.outbox.depth(), plan_step=max(self.done_step, 0),
            relay=self.relay() if link == "relayed" else None, command=self.command,
        )  # fmt: skip
        self.t.publish(state_key(self.mission, self.id), st)

    def relay(self) -> str | None:
        """The peer this agent reaches the ground through: one it has a direct link to that
        says its own ground link is direct (the first by id); None if none is known."""
        now = self.clock()
        with self._lock:
            peers = [
                a for a, (st, at) in self.peers.items()
                if st.link == "direct" and now - at <= self.cfg.peer_timeout_s
            ]  # fmt: skip
        for a in sorted(peers):
            if self.t.link_state(a) == "direct":
                return a
        return None

    def _spacing(self) -> tuple[float, float]:
        if self.db is None:
            return (1.0, 1.0)
        return (abs(self.db.grid.dx_m), abs(self.db.grid.dy_m))

    # ------------------------------------------------------------------ planning
    def team(self) -> list[str]:
        """Ids planned together: this agent and every peer heard within the timeout that no
        operator's command holds or recalled."""
        now = self.clock()
        with self._lock:
            live = [a for a, (_, at) in self.peers.items() if now - at <= self.cfg.peer_timeout_s]
        return sorted({self.id, *(a for a in live if self.commanded(a) is None)})

    def _position(self, agent: str, t: int) -> tuple[int, int]:
        """Where ``agent`` is when database step ``t`` is planned: its last drop before it."""
        with self._lock:
            earlier = {s: c for s, c in self.drops.get(agent, {}).items() if s < t}
            if earlier:
                return earlier[max(earlier)]
            if agent == self.id:
                return self.cell
            if agent in self.origins:
                x, y = self.origins[agent]
            else:
                st = self.peers[agent][0]
                x, y = st.x_m, st.y_m
        return self._cell_of(x, y)

    def _cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """The database grid's cell under (x, y) metres, clipped to the grid (a peer
        reported just outside it is planned from the edge, not refused)."""
        hx, hy = self._spacing()
        r, c = int(y_m // hy), int(x_m // hx)
        if self.db is not None:
            r = min(max(r, 0), self.db.grid.ny - 1)
            c = min(max(c, 0), self.db.grid.nx - 1)
        return (r, c)

    def _estimate_for(self, step: int) -> FloodEstimate | None:
        """The newest estimate published before planning step ``step`` began.

        Every agent picks the same one, whatever the order in which the
        step's own measurements and estimates reach it (clocks are assumed
        synchronised to well under a step).
        """
        start = self.cfg.epoch + step * self.cfg.step_s / self.cfg.time_scale
        with self._lock:
            before = [e for e in self.estimates if e.time < start]
            return before[-1] if before else None

    def plan(self, step: int) -> tuple[tuple[int, int], list[str], NDArray[np.int64]]:
        """(my drop cell, team, the team's plan (j, h, 2)) for planning step ``step``."""
        team = self.team()
        t = self.cfg.first_step + step
        starts = np.array([self._position(a, t) for a in team], dtype=np.int64)
        with self._lock:
            sur, db = self.sur, self.db
        est = self._estimate_for(step)
        self.plan_inputs[step] = {
            "estimate_version": est.version if est is not None else 0,
            "starts": starts.tolist(),
            "database": self.db_sha if db is not None else None,
        }
        if sur is None or db is None:
            # no database yet: measure where we are (still informative, never idle)
            return self.cell, team, starts[:, None, :]
        h = max(1, min(self.cfg.horizon, sur.shape[0] - t))
        xi = np.zeros(sur.k)
        info = np.eye(sur.k)
        if est is not None and est.database_sha256 == self.db_sha:
            xi = np.asarray(est.xi, dtype=np.float64)
            info = np.linalg.inv(np.asarray(est.cov, dtype=np.float64))
            info = 0.5 * (info + info.T)
        delta = 0.05
        sn = delta / np.sqrt(3.0)

        def rows(st: int, cells: NDArray[np.int64]) -> NDArray[np.float64]:
            _, jac = sur.at(xi, st, cells)
            sm = sur.model_sigma(st, cells)
            return jac * (sn / np.sqrt(sn * sn + sm * sm))[:, None, None]

        common = dict(
            first_step=t,
            radius_m=reach_radius_m(self.cfg.speed_m_s, self.cfg.step_s, self.cfg.tau_s),
            spacing=self._spacing(), shape=(sur.shape[1], sur.shape[2]), k=sur.k,
            prior_info=info, sigma_e=sn, delta=delta, criterion=self.cfg.criterion,
            min_separation_m=self.cfg.min_separation_m,
        )  # fmt: skip
        if len(team) == 2 and h == 2 and sur.k <= 4 and self.cfg.criterion == "a_opt":
            # the paper's size: the proven optimum, in well under a second
            plan = plan_two_step_exact(rows, starts, **common)
        else:
            plan = plan_drops(rows, starts, horizon=h, **common)
        me = team.index(self.id)
        c = plan.cells[me, 0]
        return (int(c[0]), int(c[1])), team, plan.cells

    def _plan_leg(self, step: int, t: int, cell: tuple[int, int]) -> list[tuple[float, float]]:
        """The route to the drop (local x, y in m): the geodesic over the estimated flood when it
        fits the reach, else straight.

        Counts the flooded cells inspected on the way, and what the straight
        leg would have inspected (:func:`swarm.routing.legs.plan_leg`).
        """
        hx, hy = self._spacing()
        end = ((cell[1] + 0.5) * hx, (cell[0] + 0.5) * hy)
        est = self._estimate_for(step) or self.estimate
        if est is None or self.db is None or self.cell == cell:
            return [end]
        from swarm.routing.legs import extend_leg, plan_leg

        idx = int(np.clip(t - est.first_step, 0, est.flooded.shape[0] - 1))
        flooded = np.asarray(est.flooded[idx], dtype=bool)
        budget = reach_radius_m(self.cfg.speed_m_s, self.cfg.step_s, self.cfg.tau_s)
        # the time to the drop deadline, flown at the planning speed with a 20 % margin
        drop_by = (step + 1) * self.cfg.step_s - self.cfg.read_window_s - 1.0
        spare_m = 0.8 * self.cfg.speed_m_s * (drop_by - self.mission_time())
        try:
            if self.cfg.extend_legs and spare_m > budget:
                leg = extend_leg(flooded, self.cell, cell, (hx, hy), budget_m=spare_m, seed=step)
            else:
                leg = plan_leg(flooded, self.cell, cell, (hx, hy), budget_m=budget)
        except SwarmError as exc:  # a bad estimate must not stop the mission
            log.warning("agent %s: no geodesic leg for step %d: %s", self.id, step, exc)
            return [end]
        c = self.coverage
        c["checkpoints"] += len(leg.via)
        c["legs"] += 1
        c["geodesic_legs"] += int(leg.geodesic)
        c["distance_m"] += leg.length_m
        c["flooded_cells"] += leg.flooded_cells
        c["straight_distance_m"] += leg.straight_length_m
        c["straight_flooded_cells"] += leg.straight_flooded_cells
        xs = (leg.points[:, 1] + 0.5) * hx
        ys = (leg.points[:, 0] + 0.5) * hy
        keep = simplify_xy(xs, ys, 0.25 * min(hx, hy))[1:]  # the vehicle is at the first point
        return [(float(xs[i]), float(ys[i])) for i in keep] or [end]

    # ------------------------------------------------------------------ the vehicle
    def _ensure_vehicle(self) -> Vehicle:
        if self.vehicle is None and self._vehicle_factory is not None and self.db is not None:
            self.vehicle = self._vehicle_factory(self.db)
        if self.vehicle is None:
            from agents.vehicles.sim import SimVehicle

            hx, hy = self._spacing()
            self.vehicle = SimVehicle(
                (self.cell[1] + 0.5) * hx, (self.cell[0] + 0.5) * hy, clock=self.mission_time,
                speed_m_s=1.2 * self.cfg.speed_m_s, alt_m=self.cfg.alt_m,
            )  # fmt: skip
        if self._vehicle_started:
            return self.vehicle
        if self._vehicle_error is None:  # the first try waits (a healthy autopilot answers)
            self._start_vehicle()
        elif time.monotonic() >= self._vehicle_retry_at and not self._vehicle_trying.is_set():
            # later tries run beside the loop, so a dead autopilot never stalls the agent
            self._vehicle_trying.set()
            threading.Thread(target=self._start_vehicle, daemon=True).start()
        if not self._vehicle_started:
            raise VehicleLinkError(f"autopilot not connected: {self._vehicle_error}")
        return self.vehicle

    def _start_vehicle(self) -> None:
        assert self.vehicle is not None
        try:
            info = self.vehicle.start()
        except VehicleError as exc:
            if str(exc) != self._vehicle_error:
                log.error("agent %s: vehicle: %s (retrying every 10 s; the mission goes on)",
                          self.id, exc)  # fmt: skip
            self._vehicle_error = str(exc)
            self._vehicle_retry_at = time.monotonic() + 10.0
        else:
            self._vehicle_started = True
            log.info("agent %s: vehicle %s (%s) ready", self.id, info.kind, info.autopilot)
        finally:
            self._vehicle_trying.clear()

    def _poll_vehicle(self) -> None:
        if self.vehicle is None or not self._vehicle_started:
            return
        try:
            st = self.vehicle.status()
        except VehicleError as exc:
            log.warning("agent %s: vehicle status: %s", self.id, exc)
            return
        self.vehicle_status = st
        tau = self.mission_time()
        if not self.track or tau - self.track[-1][0] >= 2.0:
            self.track.append((round(tau, 2), round(st.x_m, 2), round(st.y_m, 2)))

    # ------------------------------------------------------------------ one step
    def start_step(self, step: int) -> None:
        """Plan step ``step``, announce the intent and send the vehicle to the drop cell."""
        try:
            cell, team, cells = self.plan(step)
        except SwarmError as exc:  # a bad input to the planner must not end the mission
            self.planning_errors += 1
            log.error("agent %s: step %d: planning failed, measuring where it is: %s",
                      self.id, step, exc)  # fmt: skip
            cell, team, cells = self.cell, [self.id], np.array([[self.cell]], dtype=np.int64)
        t = self.cfg.first_step + step
        route = self._plan_leg(step, t, cell) if self.db is not None else []
        now = self.clock()
        intent = PlanIntent(
            src=self.id, seq=self._seq(), time=now, mission=self.mission, agent=self.id,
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
        step_end = (step + 1) * self.cfg.step_s
        self.leg = _Leg(step, t, cell, drop_by_s=step_end - self.cfg.read_window_s - 1.0)
        if route and self.db is not None:
            try:
                self._ensure_vehicle().fly_route(route, self.cfg.alt_m)
                self.vehicle_status = None  # the last status was of the previous route
            except VehicleError as exc:  # the drop happens where the vehicle is
                log.warning("agent %s: step %d: the vehicle refused the route: %s",
                            self.id, step, exc)  # fmt: skip
        else:
            self.leg = dataclasses.replace(self.leg, drop_by_s=-np.inf)  # drop right here
        self.events.append(f"step {step}: team {team}, drop {cell}")
        log.info("agent %s: step %d, team %s, to %s", self.id, step, team, cell)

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
        if self.home == "flying":
            st = self.vehicle_status
            if st is not None and st.arrived:
                self.home = "home"
                log.info("agent %s: home after the coverage tour", self.id)
            return
        if self.home != "pending":
            return
        home = (int(self.cfg.start_cell[0]), int(self.cfg.start_cell[1]))
        hx, hy = self._spacing()
        est = self.estimate
        if est is None or self.db is None or self.vehicle is None:
            self.home = "none"
            return
        from swarm.routing.legs import extend_leg

        flooded = np.asarray(est.flooded[-1], dtype=bool)
        try:
            leg = extend_leg(flooded, self.cell, home, (hx, hy),
                             budget_m=self.cfg.tour_home_m, max_via=6, seed=self.cfg.steps)  # fmt: skip
        except SwarmError as exc:
            log.warning("agent %s: no tour home: %s", self.id, exc)
            self.home = "none"
            return
        xs = (leg.points[:, 1] + 0.5) * hx
        ys = (leg.points[:, 0] + 0.5) * hy
        keep = simplify_xy(xs, ys, 0.25 * min(hx, hy))[1:]
        route = [(float(xs[i]), float(ys[i])) for i in keep] or [((home[1] + 0.5) * hx,
                                                                   (home[0] + 0.5) * hy)]  # fmt: skip
        try:
            self._ensure_vehicle().fly_route(route, self.cfg.alt_m)
        except VehicleError as exc:
            log.warning("agent %s: the vehicle refused the tour home: %s", self.id, exc)
            self.home = "none"
            return
        self.vehicle_status = None
        self.home = "flying"
        self._announce_route(route)
        self.coverage["home_distance_m"] = leg.length_m
        self.coverage["home_flooded_cells"] = leg.flooded_cells
        self.coverage["home_straight_flooded_cells"] = leg.straight_flooded_cells
        log.info("agent %s: coverage tour home: %.0f m through %d checkpoints, %d flooded cells",
                 self.id, leg.length_m, len(leg.via), leg.flooded_cells)  # fmt: skip

    def _drop(self, now: float) -> None:
        """Release the drifter where the vehicle is; the drop event goes through the outbox."""
        leg = self.leg
        assert leg is not None
        hx, hy = self._spacing()
        if self.vehicle is not None and not self._vehicle_started:
            # no autopilot, no release: a drop event now would be data about nothing
            log.error("agent %s: step %d: no drop, the autopilot is not connected (%s)",
                      self.id, leg.step, self._vehicle_error)  # fmt: skip
            self.skipped_steps.append(leg.step)
            self.done_step = leg.step
            self.leg = None
            self._save_progress()
            return
        st = self.vehicle_status
        if st is not None and self.vehicle is not None:
            try:
                self.vehicle.release()
            except VehicleError as exc:
                log.warning("agent %s: release at step %d: %s", self.id, leg.step, exc)
            x, y = st.x_m, st.y_m
            if not st.arrived:
                self.late_drops += 1
                log.warning("agent %s: step %d: not at the drop cell in time, dropping here",
                            self.id, leg.step)  # fmt: skip
        else:
            x, y = (leg.cell[1] + 0.5) * hx, (leg.cell[0] + 0.5) * hy
        ny, nx = (self.sur.shape[1], self.sur.shape[2]) if self.sur is not None else (2**31, 2**31)
        cell = (int(np.clip(y // hy, 0, ny - 1)), int(np.clip(x // hx, 0, nx - 1)))
        drop = DropEvent(
            src=self.id, seq=self._seq(), time=now, mission=self.mission,
            drop_id=f"{self.id}-d{leg.step}", drifter_id=f"{self.id}-s{leg.step}", agent=self.id,
            step=leg.t, x_m=float(x), y_m=float(y), cell=cell, dropped_at=now,
        )  # fmt: skip
        self._send_event("drop", drop, drop.drop_id, now)
        self.cell = cell
        with self._lock:
            self.drops.setdefault(self.id, {})[leg.t] = cell
        # the read window ends with the step, or later when the drop came late; reads are
        # keyed by the millisecond, so a late end is rounded up to one past the drop's window
        late = math.ceil((self.mission_time(now) + self.cfg.read_window_s) * 1000.0 + 1.0) / 1000.0
        t1 = max((leg.step + 1) * self.cfg.step_s, late)
        self.pending.append((leg.step, drop, t1))
        self.done_step = leg.step
        self.leg = None
        self._save_progress()
        log.info("agent %s: step %d, dropped %s at %s", self.id, leg.step, drop.drifter_id, cell)

    def _send_event(self, kind: str, msg: Message, mid: str, now: float) -> None:
        self.outbox.put(mid, kind, encode(msg), at=now)  # durable before it is sent
        if self.t.link_state(self.cfg.ground_id) == "relayed":
            self.relayed_sent += 1
        key = (drop_key if kind == "drop" else measurement_key)(self.mission, self.id)
        self.t.publish_reliable(key, msg)
        self.outbox.mark_sent([mid], now, kind=kind)

    def _read_drifters(self, now: float) -> None:
        """Read every drifter whose window has ended; a failed read is tried again in 1 s."""
        if not self.pending:
            return
        tau = self.mission_time(now)
        hx, hy = self._spacing()
        done = []
        for i, (step, drop, t1) in enumerate(self.pending):
            if tau < t1 or now - self._last_read_try.get(drop.drifter_id, -np.inf) < 1.0:
                continue
            self._last_read_try[drop.drifter_id] = now
            try:
                r = self.sensor.read(drop, t1)
            except SwarmError as exc:  # the world refused: the reading is lost, say so
                log.error("agent %s: drifter %s cannot be read: %s", self.id, drop.drifter_id, exc)
                done.append(i)
                continue
            if r is None:
                continue
            ny, nx = (self.sur.shape[1], self.sur.shape[2]) if self.sur is not None else (1, 1)
            cell = (int(np.clip(r.y_m // hy, 0, ny - 1)), int(np.clip(r.x_m // hx, 0, nx - 1)))
            meas = Measurement(
                src=self.id, seq=self._seq(), time=now, mission=self.mission,
                measurement_id=f"{self.id}-m{step}", drop_id=drop.drop_id,
                drifter_id=drop.drifter_id, agent=self.id, step=drop.step, cell=cell,
                x_m=r.x_m, y_m=r.y_m, velocity=r.velocity, error_bound=r.error_bound,
                measured_at=now,
            )  # fmt: skip
            self._send_event("measurement", meas, meas.measurement_id, now)
            done.append(i)
            log.info("agent %s: step %d, drifter at %s, v = %s", self.id, step, cell, r.velocity)
        if done:
            self.pending = [p for i, p in enumerate(self.pending) if i not in done]
            self._save_progress()


@dataclass(frozen=True)
class _Leg:
    """The step being flown: to ``cell``, dropping by mission time ``drop_by_s`` at the latest."""

    step: int
    t: int
    cell: tuple[int, int]
    drop_by_s: float
