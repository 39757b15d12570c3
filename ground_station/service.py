"""The ground station's service: database out, measurements in, estimates out.

:class:`GroundStation` runs over any :class:`~swarm.bus.node.Transport` (Zenoh
in the process, the in-memory bus in unit tests) and any
:class:`~ground_station.store.MissionStore`:

1. On :meth:`~GroundStation.start` it reads the PCE database and verifies it.
   It serves the file in chunks from a queryable and announces it on
   ``ground/pce``, reliably, so a late joiner gets the announcement from the
   cache. Then it reloads every stored measurement (a restart resumes where
   it stopped) and publishes the current estimate.
2. Drops and measurements arrive on ``agent/*/drop`` and
   ``agent/*/measurement``. Each one is written to the store **before** it
   is acknowledged on ``ground/ack/<agent>``. A re-sent message (the agent
   did not see the ack) is a duplicate: acknowledged again, counted once.
3. :meth:`~GroundStation.tick` re-estimates when new measurements arrived
   and at least ``estimate_period_s`` has passed since the last estimate.
   With the scenario (``estimator="posterior"``, the default): the posterior
   on the flood model itself, re-fitted locally around it, with the model's
   calibrated error (:class:`~ground_station.estimator.PosteriorEstimator`);
   it publishes the mean, covariance, 90 % credible intervals, the
   set-membership bounds and the local surrogate the agents plan on. Without
   it (or ``estimator="pce"``): the MAP estimate on the PCE
   (:func:`swarm.sensing.inverse.map_estimate`; ``"model"`` refines it on the
   flood model by finite differences, the previous round's estimator). Either
   way the flood predicted at the estimate goes with it: depth, velocity and
   flooded mask from the latest measured step to the database's last (older
   steps are of no use to a planner, and they would double the payload).
   The estimate is stored, then published with a new version: as one
   reliable sample on ``ground/estimate`` when its payload is at most
   ``estimate_sample_max_bytes`` (1 MiB, what one database chunk is sized to
   carry within a second on a 10 Mbit/s radio), else packed (quantised and
   compressed, :mod:`swarm.messages.packing`; a 200 x 200 estimate goes from
   25 MB to about 1 MB) and served in chunks from a queryable that holds the
   last two versions, announced reliably on ``ground/estimate/announce``
   (:mod:`swarm.bus.transfer`; agents fetch it with resume,
   :mod:`swarm.bus.estimates`).

Handlers run in the bus's threads; one lock guards the service's state.
A handler's failure is logged and counted by the bus, never fatal.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ground_station.estimator import PosteriorEstimator
from ground_station.store import MissionStore
from swarm.bus.keys import (
    ack_key,
    agents_selector,
    database_key,
    estimate_announce_key,
    estimate_key,
)
from swarm.bus.node import SequenceCounter, Subscription, Transport, database_chunks, serve_database
from swarm.bus.transfer import ESTIMATE_CHUNK_BYTES, ChunkServer, estimate_chunks, estimate_server
from swarm.errors import InputError
from swarm.messages import (
    MAX_CHUNK_BYTES,
    Ack,
    DropEvent,
    FloodEstimate,
    Measurement,
    Message,
    MessageError,
    encode,
)
from swarm.pce.database import CoefficientDatabase, file_sha256, read_database
from swarm.sensing.design import criterion
from swarm.sensing.inverse import (
    Observations,
    flood_model_at,
    linearised,
    map_estimate,
    membership_bounds,
    refine_on_model,
)
from swarm.sensing.model import VelocitySurrogate
from swarm.sensing.posterior import Reads

__all__ = ["GroundConfig", "GroundStation"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GroundConfig:
    """Settings of the ground service.

    Attributes
    ----------
    estimate_period_s : float
        Least wall time between two estimates, s (measurements in between are
        batched into the next one).
    model_error_scale : float
        Factor on the surrogate's per-cell error in the estimator.
    flood_threshold_m : float
        Depth above which a cell counts as flooded in the published mask.
    database_version : int
        Version announced with the database (>= 1).
    refine_on_model : bool
        With ``estimator="model"``: refine each PCE estimate on the flood
        model (:func:`swarm.sensing.inverse.refine_on_model`).
    estimator : {"posterior", "pce", "model"}
        The estimator when the station has the scenario (module docstring).
    local_steps : int
        Steps of the local surrogate published with each estimate.
    calibration_seeds : int
        Worlds the model error is calibrated on at start.
    draft_m : float
        The drifters' draft, m (the calibration's water).
    estimate_sample_max_bytes : int
        Largest estimate payload published as one sample, bytes; a larger one is
        packed and sent in chunks (module docstring).
    estimate_chunk_bytes : int
        Bytes per chunk of a packed estimate.
    """

    estimate_period_s: float = 1.0
    model_error_scale: float = 1.0
    refine_on_model: bool = True
    flood_threshold_m: float = 0.05
    database_version: int = 1
    estimator: str = "posterior"
    local_steps: int = 6
    calibration_seeds: int = 10
    draft_m: float = 0.05
    estimate_sample_max_bytes: int = 1 << 20
    estimate_chunk_bytes: int = ESTIMATE_CHUNK_BYTES

    def check(self) -> None:
        """InputError naming the first bad setting."""
        if self.estimator not in ("posterior", "pce", "model"):
            raise InputError(f"estimator must be posterior, pce or model, got {self.estimator!r}")
        if self.local_steps < 1 or self.calibration_seeds < 1:
            raise InputError("local_steps and calibration_seeds must be >= 1")
        if not self.estimate_period_s >= 0:
            raise InputError(f"estimate_period_s must be >= 0, got {self.estimate_period_s}")
        if not self.model_error_scale >= 0:
            raise InputError(f"model_error_scale must be >= 0, got {self.model_error_scale}")
        if self.database_version < 1:
            raise InputError(f"database_version must be >= 1, got {self.database_version}")
        if self.estimate_sample_max_bytes < 0:
            raise InputError("estimate_sample_max_bytes must be >= 0")
        if not 1 <= self.estimate_chunk_bytes <= MAX_CHUNK_BYTES:
            raise InputError(f"estimate_chunk_bytes must be in [1, {MAX_CHUNK_BYTES}]")


def _check_same_model(db: CoefficientDatabase, path: Path) -> None:
    """InputError unless the database at ``path`` is ``db`` (the same numbers: its
    ``data_sha256``) or the reduced form of it (made from that ``data_sha256``)."""
    from swarm.pce.reduced import ReducedDatabase, read_any_database

    other = read_any_database(path)
    made_from = (
        other.source_data_sha256 if isinstance(other, ReducedDatabase) else other.data_sha256
    )
    if not db.data_sha256 or made_from != db.data_sha256:
        raise InputError(
            f"agent database {path}: not the ground's database nor its reduced form (made from "
            f"data sha256 {made_from[:16] or 'unknown'}, the ground's is {db.data_sha256[:16]})"
        )


class GroundStation:
    """The ground's service over a transport and a store (module docstring)."""

    def __init__(
        self,
        transport: Transport,
        store: MissionStore,
        database: str | Path,
        cfg: GroundConfig | None = None,
        *,
        scenario: Any = None,
        clock: Callable[[], float] = time.time,
        executor: Executor | None = None,
        agent_database: str | Path | None = None,
    ) -> None:
        self.cfg = cfg or GroundConfig()
        self.scenario = scenario
        self.cfg.check()
        self.transport = transport
        self.store = store
        self.mission = transport.mission
        self.clock = clock
        self.db_path = Path(database)
        self.db: CoefficientDatabase = read_database(self.db_path)
        #: the file served to the agents (the same database, or its reduced form); its file
        #: hash is the one the estimates name, so an agent knows they are on its database
        self.agent_db_path = self.db_path if agent_database is None else Path(agent_database)
        if agent_database is not None:
            _check_same_model(self.db, self.agent_db_path)
        self.db_sha = file_sha256(self.agent_db_path)
        self.sur = VelocitySurrogate(self.db)
        self._seq = SequenceCounter()
        self._lock = threading.Lock()
        #: measurement id: (step, cell, velocity, error bound, (row, col) position, (x, y) m,
        #: depth, depth error, stranded)
        self._obs: dict[str, tuple[Any, ...]] = {}
        self._dirty = False
        self._last_estimate = -np.inf
        self.version = 0
        self.estimate: FloodEstimate | None = None
        self.rejected = 0
        #: one entry per published estimate: version, time, measurements, xi, bounds, criterion
        self.history: list[dict[str, Any]] = []
        self._subs: list[Subscription] = []
        self._chunks: ChunkServer | None = None  # the packed estimates served
        #: how each estimate went out: version, "sample" or "chunks", payload and sent bytes
        self.sent: list[dict[str, Any]] = []
        #: called with (estimate, criterion or None) after each estimate is published
        self.listeners: list[Callable[[FloodEstimate, float | None], None]] = []
        #: called with each drop and measurement received, once stored (re-sent copies too)
        self.event_listeners: list[Callable[[DropEvent | Measurement], None]] = []
        self._depth_pce = self.db.pce("depth") if "depth" in self.db.coef else None
        self.posterior: PosteriorEstimator | None = None
        if scenario is not None and self.cfg.estimator == "posterior":
            self.posterior = PosteriorEstimator(
                scenario, self.db, calibration_seeds=self.cfg.calibration_seeds,
                draft_m=self.cfg.draft_m, local_steps=self.cfg.local_steps, executor=executor,
            )  # fmt: skip

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Serve and announce the agents' database, reload the store, publish the estimate."""
        data = self.agent_db_path.read_bytes()
        announce, chunks = database_chunks(
            data,
            src=self.transport.node_id,
            mission=self.mission,
            version=self.cfg.database_version,
            seq=self._seq,
            now=self.clock,
        )
        self._subs.append(serve_database(self.transport, chunks))
        self.transport.publish_reliable(database_key(self.mission), announce)
        latest = self.store.latest_estimate(self.mission)
        if latest is not None:
            self.version = latest.version
        for rec in self.store.measurements(self.mission):
            self._remember(rec.message)
        self._subs.append(
            self.transport.subscribe(agents_selector(self.mission, "drop"), self._on_message)
        )
        self._subs.append(
            self.transport.subscribe(agents_selector(self.mission, "measurement"), self._on_message)
        )
        log.info(
            "ground: database %s (%d bytes, %d chunks), %d stored measurements, estimate v%d",
            self.db_sha[:12],
            len(data),
            len(chunks),
            len(self._obs),
            self.version,
        )
        self.publish_estimate()

    def close(self) -> None:
        """Stop receiving (the transport and the store belong to the caller)."""
        for s in self._subs:
            s.close()
        self._subs.clear()
        self._chunks = None

    def run(self, stop: threading.Event, *, poll_s: float = 0.05) -> None:
        """Call :meth:`tick` until ``stop`` is set."""
        while not stop.wait(poll_s):
            self.tick()

    # ------------------------------------------------------------------ ingest
    def _remember(self, msg: Measurement) -> bool:
        """Add a measurement to the estimator's set; False if outside the database."""
        t, ny, nx = self.sur.shape
        r, c = msg.cell
        if not (0 <= msg.step < t and 0 <= r < ny and 0 <= c < nx):
            return False
        pos = self.db.grid.fractional_cell(msg.x_m, msg.y_m)
        inside = (
            float(np.clip(pos[0], -0.5, ny - 0.5)),
            float(np.clip(pos[1], -0.5, nx - 0.5)),
        )
        if not (abs(inside[0] - r) <= 1.0 and abs(inside[1] - c) <= 1.0):
            pos = (float(r), float(c))  # a position that disagrees with its cell: the cell
        elif inside != pos:
            return False  # the drifter floated off the map: the model says nothing there
        # else the estimator reads the model where the drifter was (bilinear), not at the centre
        self._obs[msg.measurement_id] = (
            msg.step, msg.cell, msg.velocity, msg.error_bound, pos, (msg.x_m, msg.y_m),
            msg.depth_m, msg.depth_error_m, msg.stranded,
        )  # fmt: skip
        return True

    def _on_message(self, key: str, msg: Message) -> None:
        self._handle(msg)
        if isinstance(msg, DropEvent | Measurement):
            for listener in self.event_listeners:
                try:
                    listener(msg)
                except Exception:  # the dashboard must not stop the acks
                    log.exception("ground: event listener %r raised", listener)

    def _handle(self, msg: Message) -> None:
        if isinstance(msg, DropEvent):
            self.store.add_drop(msg)
            self._ack(msg.agent, "drop", msg.drop_id)
        elif isinstance(msg, Measurement):
            self.store.add_measurement(msg)  # on disk before the ack
            with self._lock:
                if msg.measurement_id not in self._obs:
                    if self._remember(msg):
                        self._dirty = True
                    else:
                        self.rejected += 1
                        log.warning(
                            "ground: measurement %s at step %d cell %s is outside the database"
                            " (its step, or off the map); stored, not used",
                            msg.measurement_id,
                            msg.step,
                            msg.cell,
                        )
            self._ack(msg.agent, "measurement", msg.measurement_id)

    def _ack(self, agent: str, kind: str, msg_id: str) -> None:
        ack = Ack(
            src=self.transport.node_id,
            seq=self._seq(),
            time=self.clock(),
            mission=self.mission,
            agent=agent,
            kind=kind,
            ids=(msg_id,),
        )
        self.transport.publish_reliable(ack_key(self.mission, agent), ack)

    # ------------------------------------------------------------------ estimate
    def tick(self, *, flush: bool = False) -> bool:
        """Re-estimate and publish if due (with ``flush``: whenever measurements are not yet in
        an estimate, however recent the last one); True when a new estimate went out."""
        with self._lock:
            due = self._dirty and (
                flush or self.clock() - self._last_estimate >= self.cfg.estimate_period_s
            )
        if not due:
            return False
        self.publish_estimate()
        return True

    def reads(self) -> Reads:
        """Every measurement, as the posterior reads them (a stranded drifter: its depth only)."""
        with self._lock:
            items = list(self._obs.values())
        times = self.db.times_s
        vel = [(np.nan, np.nan) if i[8] else i[2] for i in items]
        return Reads.build(
            [i[0] for i in items], np.array([i[4] for i in items]).reshape(-1, 2),
            np.array([i[5] for i in items]).reshape(-1, 2), [times[i[0]] for i in items],
            np.array(vel).reshape(-1, 2), [float(np.mean(i[3])) for i in items],
            [np.nan if i[6] is None else i[6] for i in items],
            [1.0 if i[7] is None else i[7] for i in items],
        )  # fmt: skip

    def observations(self) -> Observations:
        """Every velocity measurement the PCE estimator uses (stranded drifters' left out)."""
        with self._lock:
            items = [i for i in self._obs.values() if not i[8]]
        if not items:
            return Observations.build([], [], [], 1.0)
        return Observations.build(
            [i[0] for i in items],
            [i[1] for i in items],
            [i[2] for i in items],
            np.array([i[3] for i in items]),
            pos=[i[4] for i in items],
        )

    def compute_estimate(self) -> dict[str, Any]:
        """Fields of the next :class:`FloodEstimate` (without the header)."""
        obs = self.observations()
        reads = self.reads()
        # the flood from the latest measured step on: what the agents still plan over
        first = int(reads.steps.max()) if reads.m > 0 else 0
        if self.posterior is not None:
            self.posterior.update(reads)
            fields = self.posterior.fields(first)
            bounds = fields.pop("bounds")
            if bounds is None:
                lower, upper = -4.0 * np.ones(self.sur.k), 4.0 * np.ones(self.sur.k)
            else:
                lower, upper = bounds.lower, bounds.upper
            fields.update(lower=lower, upper=upper)
            crit = self._criterion(obs, fields["xi"])
        else:
            fields, crit = self._pce_estimate(obs, first)
        mean = np.array([p.mean for p in self.db.priors])
        std = np.array([p.std for p in self.db.priors])
        cov = fields["cov"]
        return {
            "database_sha256": self.db_sha,
            "param_names": tuple(p.name for p in self.db.priors),
            **fields,
            "first_step": first,
            "flooded": fields["depth"] > self.cfg.flood_threshold_m,
            "n_measurements": reads.m,
            "physical_mean": mean + std * fields["xi"],
            "physical_std": std * np.sqrt(np.clip(np.diag(cov), 0.0, None)),
            "_criterion": crit,
        }

    def _criterion(self, obs: Observations, xi: Any) -> float | None:
        """The PCE paper's eq. 9 on the velocity rows so far (reported as that, labelled)."""
        if obs.m == 0:
            return None
        a, _, _ = linearised(self.sur, obs, xi, model_error_scale=0.0)
        value = criterion("paper", a, delta=obs.bound.reshape(-1))
        return float(value) if np.isfinite(value) else None

    def _pce_estimate(self, obs: Observations, first: int) -> tuple[dict[str, Any], float | None]:
        """The previous round's estimator: MAP on the PCE (refined on the model with "model")."""
        prev = self.estimate.xi if self.estimate is not None else None
        est = map_estimate(self.sur, obs, model_error_scale=self.cfg.model_error_scale, xi0=prev)
        refine = self.cfg.estimator == "model" and self.cfg.refine_on_model
        if refine and self.scenario is not None and obs.m > 0:
            starts = [est.xi, np.zeros(self.sur.k)] + ([prev] if prev is not None else [])
            est = refine_on_model(flood_model_at(self.scenario, obs), obs, starts)
        bounds = membership_bounds(
            self.sur, obs, est.xi, model_error_scale=self.cfg.model_error_scale
        )
        t, ny, nx = self.sur.shape
        cells = np.indices((ny, nx)).reshape(2, -1).T
        vel = np.empty((t - first, ny, nx, 2), dtype=np.float32)
        for s in range(first, t):
            v, _ = self.sur.at(est.xi, s, cells)
            vel[s - first] = v.reshape(ny, nx, 2)
        if self._depth_pce is not None:
            depth = np.maximum(self._depth_pce.evaluate(est.xi)[first:], 0.0).astype(np.float32)
        else:
            depth = np.zeros((t - first, ny, nx), dtype=np.float32)
        fields = {
            "xi": est.xi, "cov": 0.5 * (est.cov + est.cov.T), "lower": bounds.lower,
            "upper": bounds.upper, "depth": depth, "velocity": vel,
        }  # fmt: skip
        return fields, self._criterion(obs, est.xi)

    def publish_estimate(self) -> FloodEstimate:
        """Estimate now, store it, publish it (a new version)."""
        with self._lock:
            self._dirty = False
            self._last_estimate = self.clock()
        fields = self.compute_estimate()
        crit = fields.pop("_criterion", None)
        self.version += 1
        msg = FloodEstimate(
            src=self.transport.node_id,
            seq=self._seq(),
            time=self.clock(),
            mission=self.mission,
            version=self.version,
            **fields,
        )
        self.store.add_estimate(msg)
        self.estimate = msg
        self.history.append(
            {
                "version": msg.version,
                "time": msg.time,
                "n_measurements": msg.n_measurements,
                "xi": msg.xi.tolist(),
                "lower": msg.lower.tolist(),
                "upper": msg.upper.tolist(),
                "sd": np.sqrt(np.clip(np.diag(msg.cov), 0.0, None)).tolist(),
                "credible_lower": None if msg.credible_lower is None
                else msg.credible_lower.tolist(),
                "credible_upper": None if msg.credible_upper is None
                else msg.credible_upper.tolist(),
                "criterion": crit,
            }
        )  # fmt: skip
        self._send(msg)
        for listener in self.listeners:
            try:
                listener(msg, crit)
            except Exception:  # a listener (the dashboard) must not stop the estimates
                log.exception("ground: estimate listener %r raised", listener)
        log.info(
            "ground: estimate v%d from %d measurements: xi = %s",
            self.version,
            msg.n_measurements,
            np.round(msg.xi, 3).tolist(),
        )
        return msg

    def _send(self, msg: FloodEstimate) -> None:
        """Publish ``msg``: one sample if small enough, else packed in chunks (module docstring)."""
        try:
            size = len(encode(msg))
        except MessageError:  # over the largest sample: chunks only
            size = -1
        m = self.mission
        if 0 <= size <= self.cfg.estimate_sample_max_bytes:
            self.transport.publish_reliable(estimate_key(m), msg)
            self.sent.append({"version": msg.version, "as": "sample", "payload": size,
                              "bytes": size})  # fmt: skip
            return
        announce, chunks = estimate_chunks(
            msg, seq=self._seq, chunk_size=self.cfg.estimate_chunk_bytes, now=self.clock
        )
        if self._chunks is None:
            self._chunks = estimate_server(self.transport, keep=2)
            self._subs.append(self._chunks)
        self._chunks.add(chunks)
        self.transport.publish_reliable(estimate_announce_key(m), announce)
        self.sent.append({"version": msg.version, "as": "chunks", "payload": size,
                          "bytes": announce.size_bytes, "chunks": announce.n_chunks})  # fmt: skip
        log.info(
            "ground: estimate v%d packed from %d to %d bytes in %d chunks",
            msg.version, size, announce.size_bytes, announce.n_chunks,
        )  # fmt: skip
