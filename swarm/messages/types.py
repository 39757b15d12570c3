"""The message types of the swarm, one frozen dataclass per wire type tag.

Agent telemetry and events (:class:`AgentState`, :class:`PlanIntent`,
:class:`DropEvent`, :class:`Measurement`), the ground's answers and orders
(:class:`Ack`, :class:`OperatorCommand`, :class:`FloodEstimate`), the world's
(:class:`MissionClock`, :class:`DrifterFix`), the PCE database transfer
(:class:`DatabaseAnnounce`, :class:`DatabaseChunk`) and the transfer of a large
estimate (:class:`EstimateAnnounce`, :class:`EstimateChunk`). Each is registered in
:data:`~swarm.messages.codec.MESSAGE_TYPES` in this order.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np
from numpy.typing import NDArray

from swarm.messages.codec import Message, register
from swarm.messages.rules import (
    ACK_KINDS,
    AGENT_MODES,
    CELL,
    COMMAND_ACTIONS,
    COUNT,
    ESTIMATE_ENCODINGS,
    EVENT_ID,
    ID,
    INT64_MAX,
    LINK_STATES,
    MAX_CHUNK_BYTES,
    MAX_PAYLOAD_BYTES,
    NAME_RE,
    SHA,
    STEP,
    UNIX_S,
    XY,
    Array,
    Bool,
    Bytes,
    Float,
    Int,
    Invalid,
    Optional,
    Rule,
    Str,
    Tuple,
)

__all__ = [
    "Ack",
    "AgentState",
    "Chunk",
    "DatabaseAnnounce",
    "DatabaseChunk",
    "DrifterFix",
    "DropEvent",
    "EstimateAnnounce",
    "EstimateChunk",
    "FloodEstimate",
    "Measurement",
    "MissionClock",
    "OperatorCommand",
    "PlanIntent",
]


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class AgentState(Message):
    """Telemetry of one agent, published at 2 Hz or more on ``agent/<id>/state``.

    Attributes
    ----------
    agent : str
        Agent id (the key's ``<id>``).
    x_m, y_m : float
        Position in the mission's local frame (:class:`swarm.geo.MapFrame`: metres of
        the map grid's CRS from the grid's corner, x along its columns, y along its rows,
        so y grows southward on a north-up grid), m.
    alt_m : float
        Altitude above the take-off point, m.
    vx_mps, vy_mps : float
        Ground velocity in the local frame, m/s.
    battery : float
        State of charge, fraction in [0, 1].
    mode : str
        Flight mode, one of :data:`AGENT_MODES`.
    link : str
        Ground link as the agent sees it: ``"direct"``, ``"relayed"`` or ``"lost"``.
    estimate_version : int
        Version of the newest :class:`FloodEstimate` the agent holds, 0 for none.
    queue_depth : int
        Events (drops, measurements) not yet acknowledged by the ground.
    plan_step : int
        Planning epoch the agent is executing, >= 0.
    lat_deg, lon_deg : float or None
        WGS 84 position, degrees, when known.
    relay : str or None
        With ``link == "relayed"``: the peer the agent reaches the ground
        through (a peer it holds a direct link to that reports a direct ground
        link), when it knows one.
    command : str or None
        The operator's last command in force (:data:`COMMAND_ACTIONS`), None
        for none.
    late_drops : int or None
        Drops so far that were not at the planned cell in time (the vehicle, or
        a simulation's machine, did not keep up with the plan); None: not told.
    """

    TAG: ClassVar[str] = "agent_state"
    MAX_BYTES: ClassVar[int] = 4096
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "agent": ID,
        "x_m": XY,
        "y_m": XY,
        "alt_m": Float(),
        "vx_mps": Float(),
        "vy_mps": Float(),
        "battery": Float(0.0, 1.0),
        "mode": Str(choices=AGENT_MODES),
        "link": Str(choices=LINK_STATES),
        "estimate_version": COUNT,
        "queue_depth": COUNT,
        "plan_step": STEP,
        "lat_deg": Optional(Float(-90.0, 90.0)),
        "lon_deg": Optional(Float(-180.0, 180.0)),
        "relay": Optional(ID),
        "command": Optional(Str(choices=COMMAND_ACTIONS)),
        "late_drops": Optional(COUNT),
    }

    agent: str
    x_m: float
    y_m: float
    alt_m: float
    vx_mps: float
    vy_mps: float
    battery: float
    mode: str
    link: str
    estimate_version: int
    queue_depth: int
    plan_step: int
    lat_deg: float | None = None
    lon_deg: float | None = None
    relay: str | None = None
    command: str | None = None
    late_drops: int | None = None


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class PlanIntent(Message):
    """An agent's intended next drops, on ``agent/<id>/plan``.

    Attributes
    ----------
    agent : str
        Agent id.
    estimate_version : int
        Version of the :class:`FloodEstimate` the plan was made with (0: none).
    first_step : int
        Planning epoch of the first drop.
    cells : ndarray, int (h, 2)
        Grid cells (row, column) of the next ``h`` drops, one per epoch,
        ``h <= 1024``; any integer dtype, values in [0, 2**31).
    drop_times : ndarray, float64 (h,)
        Planned drop times, unix seconds.
    route : ndarray, float32 or float64 (n, 2), or None
        The leg to the first drop as the vehicle flies it: waypoints (x, y)
        in the local frame, m, ``n <= 4096``; None when not known.
    """

    TAG: ClassVar[str] = "plan_intent"
    MAX_BYTES: ClassVar[int] = 128 * 1024
    DIM_MAX: ClassVar[Mapping[str, int]] = {"h": 1024, "n": 4096}
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "agent": ID,
        "estimate_version": COUNT,
        "first_step": STEP,
        "cells": Array(
            ("int64", "int32", "int16", "int8", "uint32", "uint16", "uint8"),
            ("h", 2),
            lo=0,
            hi=2**31 - 1,
        ),
        "drop_times": Array(("float64",), ("h",), finite=True, lo=0.0),
        "route": Optional(Array(("float32", "float64"), ("n", 2), finite=True)),
    }

    agent: str
    estimate_version: int
    first_step: int
    cells: NDArray[np.integer[Any]]
    drop_times: NDArray[np.float64]
    route: NDArray[np.floating[Any]] | None = None


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class DropEvent(Message):
    """A drifter dropped, on ``agent/<id>/drop``; the ground answers with an :class:`Ack`.

    Attributes
    ----------
    drop_id : str
        Unique id of this drop, e.g. ``"<agent>-<n>"`` (1 to 128 of ``[A-Za-z0-9_-]``).
    drifter_id : str
        Id of the drifter dropped.
    agent : str
        Agent id.
    step : int
        Planning epoch of the drop.
    x_m, y_m : float
        Drop position in the local frame, m.
    cell : (int, int)
        Grid cell (row, column) of the drop.
    dropped_at : float
        Time of the drop, unix seconds.
    """

    TAG: ClassVar[str] = "drop_event"
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "drop_id": EVENT_ID,
        "drifter_id": EVENT_ID,
        "agent": ID,
        "step": STEP,
        "x_m": XY,
        "y_m": XY,
        "cell": CELL,
        "dropped_at": UNIX_S,
    }

    drop_id: str
    drifter_id: str
    agent: str
    step: int
    x_m: float
    y_m: float
    cell: tuple[int, int]
    dropped_at: float


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Measurement(Message):
    """A drifter velocity measurement, on ``agent/<id>/measurement``.

    Attributes
    ----------
    measurement_id : str
        Unique id of this measurement (event-id charset).
    drop_id : str
        The :class:`DropEvent` of the drifter measured.
    drifter_id : str
        Id of the drifter measured.
    agent : str
        Agent id.
    step : int
        Planning epoch of the measurement.
    cell : (int, int)
        Grid cell (row, column) where the drifter was measured.
    x_m, y_m : float
        Drifter position in the local frame, m.
    velocity : (float, float)
        Drifter velocity (vx, vy) in the local frame, m/s.
    error_bound : (float, float)
        Bound of the measurement error on (vx, vy), m/s, both > 0.
    measured_at : float
        Time of the measurement, unix seconds.
    depth_m : float, optional
        Water depth at the drifter at the end of the read (its pressure
        sensor, or the UAV's altimeter over the water against the known bed),
        m; may read slightly below 0 where the ground is dry (the error is
        not clipped). None: not measured.
    depth_error_m : float, optional
        Standard deviation of the depth's error, m (> 0); given with ``depth_m``.
    stranded : bool
        The drifter was grounded (water shallower than its draft) during the
        read: its velocity says nothing about the flow (the depth still does).
    """

    TAG: ClassVar[str] = "measurement"
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "measurement_id": EVENT_ID,
        "drop_id": EVENT_ID,
        "drifter_id": EVENT_ID,
        "agent": ID,
        "step": STEP,
        "cell": CELL,
        "x_m": XY,
        "y_m": XY,
        "velocity": Tuple(Float(), length=2),
        "error_bound": Tuple(Float(positive=True), length=2),
        "measured_at": UNIX_S,
        "depth_m": Optional(Float()),
        "depth_error_m": Optional(Float(positive=True)),
        "stranded": Bool(),
    }

    measurement_id: str
    drop_id: str
    drifter_id: str
    agent: str
    step: int
    cell: tuple[int, int]
    x_m: float
    y_m: float
    velocity: tuple[float, float]
    error_bound: tuple[float, float]
    measured_at: float
    depth_m: float | None = None
    depth_error_m: float | None = None
    stranded: bool = False

    def _check(self) -> None:
        if (self.depth_m is None) != (self.depth_error_m is None):
            raise Invalid("value", "depth_m and depth_error_m come together")


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Ack(Message):
    """The ground's acknowledgement of events, on ``ground/ack/<agent>``.

    Attributes
    ----------
    agent : str
        The agent whose events are acknowledged.
    kind : str
        ``"drop"`` (:class:`DropEvent` ids) or ``"measurement"``
        (:class:`Measurement` ids).
    ids : tuple of str
        The ids acknowledged, 1 to 1024, unique.
    """

    TAG: ClassVar[str] = "ack"
    MAX_BYTES: ClassVar[int] = 256 * 1024
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "agent": ID,
        "kind": Str(choices=ACK_KINDS),
        "ids": Tuple(EVENT_ID, min_len=1, max_len=1024, unique=True),
    }

    agent: str
    kind: str
    ids: tuple[str, ...]


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class OperatorCommand(Message):
    """An operator's order to the agents, on ``ground/command`` (from the dashboard).

    Attributes
    ----------
    command_id : str
        Unique id of the command (an agent applies each id once).
    action : str
        One of :data:`COMMAND_ACTIONS`: ``"hold"`` (stop where you are, drop
        nothing until ``"resume"``), ``"resume"`` or ``"recall"`` (fly home and
        end the mission).
    agents : tuple of str
        The agents it is for, 0 to 256 ids; empty: every agent.
    operator : str
        Who gave it, as the dashboard logged it (free text, <= 64 characters).
    """

    TAG: ClassVar[str] = "operator_command"
    MAX_BYTES: ClassVar[int] = 16 * 1024
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "command_id": EVENT_ID,
        "action": Str(choices=COMMAND_ACTIONS),
        "agents": Tuple(ID, min_len=0, max_len=256, unique=True),
        "operator": Str(max_len=64),
    }

    command_id: str
    action: str
    agents: tuple[str, ...]
    operator: str


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class FloodEstimate(Message):
    """The ground's flood and parameter estimate, on ``ground/estimate``.

    ``k`` parameters, ``T`` time steps from ``first_step``, a ``(ny, nx)`` grid
    (the PCE database's).

    Attributes
    ----------
    version : int
        Estimate version, >= 1, increasing with every re-estimation.
    database_sha256 : str
        File SHA-256 (64 lowercase hex digits) of the PCE database the
        estimate uses (:class:`DatabaseAnnounce`).
    param_names : tuple of str
        The ``k`` parameter names (database order), unique, ``k <= 256``.
    xi : ndarray, float64 (k,)
        Estimated standardised parameters (the PCE's Gaussian germ).
    cov : ndarray, float64 (k, k)
        Covariance of ``xi``, symmetric.
    lower, upper : ndarray, float64 (k,)
        Set-membership bounds of ``xi``, ``lower <= upper``.
    first_step : int
        Planning epoch of ``depth[0]``.
    depth : ndarray, float32 (T, ny, nx)
        Predicted water depth, m, >= 0.
    velocity : ndarray, float32 (T, ny, nx, 2)
        Predicted depth-averaged velocity (vx, vy), m/s.
    flooded : ndarray, bool or uint8 (T, ny, nx)
        Flooded mask ``f`` (non-zero: flooded).
    n_measurements : int
        Measurements the estimate is based on.
    physical_mean, physical_std : ndarray, float64 (k,), optional
        The estimate in physical units (mean, standard deviation >= 0).
    credible_lower, credible_upper : ndarray, float64 (k,), optional
        Each parameter's central 90 % credible interval (of ``xi``).
    local_jacobian : ndarray, float32 (L, ny, nx, 3, k), optional
        The local surrogate the estimate was computed on, for the first ``L``
        steps (``L <= T``): d(vx, vy, depth)/dxi at ``xi``, so that a field at
        ``x`` is ``velocity``/``depth`` + ``J (x - xi)``. Agents plan on it.
    local_error : ndarray, float32 (L, ny, nx, 3), optional
        Standard deviation of that surrogate's error per cell and step (its
        fit residual and the flood model's error), m/s and m, >= 0.
    """

    TAG: ClassVar[str] = "flood_estimate"
    MAX_BYTES: ClassVar[int] = MAX_PAYLOAD_BYTES
    DIM_MAX: ClassVar[Mapping[str, int]] = {"k": 256}
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "version": Int(1, INT64_MAX),
        "database_sha256": SHA,
        "param_names": Tuple(Str(NAME_RE), max_len=256, dim="k", unique=True),
        "xi": Array(("float64",), ("k",), finite=True),
        "cov": Array(("float64",), ("k", "k"), finite=True),
        "lower": Array(("float64",), ("k",), finite=True),
        "upper": Array(("float64",), ("k",), finite=True),
        "first_step": STEP,
        "depth": Array(("float32",), ("T", "ny", "nx"), finite=True, lo=0.0),
        "velocity": Array(("float32",), ("T", "ny", "nx", 2), finite=True),
        "flooded": Array(("bool", "uint8"), ("T", "ny", "nx")),
        "n_measurements": COUNT,
        "physical_mean": Optional(Array(("float64",), ("k",), finite=True)),
        "physical_std": Optional(Array(("float64",), ("k",), finite=True, lo=0.0)),
        "credible_lower": Optional(Array(("float64",), ("k",), finite=True)),
        "credible_upper": Optional(Array(("float64",), ("k",), finite=True)),
        "local_jacobian": Optional(Array(("float32",), ("L", "ny", "nx", 3, "k"), finite=True)),
        "local_error": Optional(Array(("float32",), ("L", "ny", "nx", 3), finite=True, lo=0.0)),
    }

    version: int
    database_sha256: str
    param_names: tuple[str, ...]
    xi: NDArray[np.float64]
    cov: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    first_step: int
    depth: NDArray[np.float32]
    velocity: NDArray[np.float32]
    flooded: NDArray[np.bool_ | np.uint8]
    n_measurements: int
    physical_mean: NDArray[np.float64] | None = None
    physical_std: NDArray[np.float64] | None = None
    credible_lower: NDArray[np.float64] | None = None
    credible_upper: NDArray[np.float64] | None = None
    local_jacobian: NDArray[np.float32] | None = None
    local_error: NDArray[np.float32] | None = None

    def _check(self) -> None:
        if self.local_jacobian is not None and self.local_jacobian.shape[0] > self.depth.shape[0]:
            raise Invalid("value", "local_jacobian has more steps than depth")
        if (self.local_jacobian is None) != (self.local_error is None):
            raise Invalid("value", "local_jacobian and local_error come together")
        cov = self.cov
        with np.errstate(all="ignore"):  # an overflow means "not symmetric", not a warning
            symmetric = not cov.size or bool(
                np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12 * float(np.abs(cov).max()))
            )
        if not symmetric:
            raise Invalid("value", "cov is not symmetric")
        if np.any(self.lower > self.upper):
            raise Invalid("value", "lower > upper")


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class MissionClock(Message):
    """The mission's shared time, on ``clock`` (a queryable of the world, or of the ground).

    Mission time ``tau`` (s) at unix time ``t`` is ``(t - epoch) * time_scale``;
    planning step ``s`` starts at ``tau = s * step_s`` and is database step
    ``first_step + s``.

    Attributes
    ----------
    epoch : float
        Unix time of mission time 0 (the start of planning step 0), s.
    time_scale : float
        Mission seconds per wall second, > 0 (1 on a real mission).
    step_s : float
        Planning step, mission s, > 0.
    first_step : int
        Database step of planning step 0.
    steps : int
        Planning steps of the mission, >= 1.
    """

    TAG: ClassVar[str] = "mission_clock"
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "epoch": UNIX_S,
        "time_scale": Float(positive=True),
        "step_s": Float(positive=True),
        "first_step": STEP,
        "steps": Int(1, 2**31 - 1),
    }

    epoch: float
    time_scale: float
    step_s: float
    first_step: int
    steps: int


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class DrifterFix(Message):
    """A drifter's track over a read window, from the world's queryable ``world/drifter/<id>/<ms>``.

    The drifter's GPS fixes at both ends of the window ``[t0_s, t1_s]`` give
    the velocity; their bounded errors give ``error_bound``. A query carries
    the :class:`DropEvent` of the drifter, so the answer does not depend on
    whether the world has heard the drop yet.

    Attributes
    ----------
    drifter_id : str
        The drifter.
    t0_s, t1_s : float
        Read window, mission seconds (``t1_s`` is the key's ``<ms>`` / 1000).
    x_m, y_m : float
        Mean position over the window in the local frame, m.
    velocity : (float, float)
        Mean velocity (vx east, vy south) over the window, m/s.
    error_bound : (float, float)
        Bound of the velocity error, m/s, both > 0.
    depth_m, depth_error_m : float, optional
        The drifter's pressure-sensor depth at ``t1_s`` and its error SD, m.
    stranded : bool
        The drifter was grounded during the window (:class:`Measurement`).
    """

    TAG: ClassVar[str] = "drifter_fix"
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "drifter_id": EVENT_ID,
        "t0_s": Float(),
        "t1_s": Float(),
        "x_m": XY,
        "y_m": XY,
        "velocity": Tuple(Float(), length=2),
        "error_bound": Tuple(Float(positive=True), length=2),
        "depth_m": Optional(Float()),
        "depth_error_m": Optional(Float(positive=True)),
        "stranded": Bool(),
    }

    drifter_id: str
    t0_s: float
    t1_s: float
    x_m: float
    y_m: float
    velocity: tuple[float, float]
    error_bound: tuple[float, float]
    depth_m: float | None = None
    depth_error_m: float | None = None
    stranded: bool = False

    def _check(self) -> None:
        if not self.t0_s < self.t1_s:
            raise Invalid("value", f"window [{self.t0_s}, {self.t1_s}] is empty")


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class DatabaseAnnounce(Message):
    """The current PCE coefficient database, on ``ground/pce``.

    Its chunks are served on ``ground/pce/<sha256>/<index>``
    (:class:`DatabaseChunk`).

    Attributes
    ----------
    sha256 : str
        SHA-256 of the database file (64 lowercase hex digits).
    size_bytes : int
        File size, bytes, >= 1.
    chunk_size : int
        Bytes per chunk (the last may be shorter), 1 to :data:`MAX_CHUNK_BYTES`.
    n_chunks : int
        ``ceil(size_bytes / chunk_size)``.
    version : int
        Database version, >= 1.
    """

    TAG: ClassVar[str] = "database_announce"
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "sha256": SHA,
        "size_bytes": Int(1, INT64_MAX),
        "chunk_size": Int(1, MAX_CHUNK_BYTES),
        "n_chunks": Int(1, INT64_MAX),
        "version": Int(1, INT64_MAX),
    }

    sha256: str
    size_bytes: int
    chunk_size: int
    n_chunks: int
    version: int

    def _check(self) -> None:
        expected = -(-self.size_bytes // self.chunk_size)
        if self.n_chunks != expected:
            raise Invalid("value", f"n_chunks {self.n_chunks}, expected {expected}")


#: The fields of a chunk of a content-addressed file (:class:`DatabaseChunk`, :class:`EstimateChunk`).
_CHUNK_FIELDS: dict[str, Rule] = {
    "sha256": SHA,
    "index": Int(0, INT64_MAX),
    "n_chunks": Int(1, INT64_MAX),
    "data": Bytes(min_len=1, max_len=MAX_CHUNK_BYTES),
    "chunk_sha256": SHA,
}


@dataclass(frozen=True, kw_only=True, eq=False)
class Chunk(Message):
    """One piece of a file sent in chunks, named by the file's SHA-256 (not a wire type itself).

    Attributes
    ----------
    sha256 : str
        SHA-256 of the whole file.
    index : int
        Chunk index, ``0 <= index < n_chunks``.
    n_chunks : int
        Number of chunks of the file.
    data : bytes
        The chunk's bytes, 1 to :data:`MAX_CHUNK_BYTES`.
    chunk_sha256 : str
        SHA-256 of ``data``; checked on construction and decoding
        (:meth:`of` computes it).
    """

    MAX_BYTES: ClassVar[int] = MAX_CHUNK_BYTES + 4096
    _FIELDS: ClassVar[dict[str, Rule]] = _CHUNK_FIELDS

    sha256: str
    index: int
    n_chunks: int
    data: bytes
    chunk_sha256: str

    def _check(self) -> None:
        if self.index >= self.n_chunks:
            raise Invalid("value", f"index {self.index} >= n_chunks {self.n_chunks}")
        if hashlib.sha256(self.data).hexdigest() != self.chunk_sha256:
            raise Invalid("value", "chunk_sha256 does not match data")

    @classmethod
    def of(
        cls: type[_C],
        data: bytes,
        *,
        src: str,
        seq: int,
        time: float,
        mission: str,
        sha256: str,
        index: int,
        n_chunks: int,
    ) -> _C:
        """A chunk with its ``chunk_sha256`` computed from ``data``."""
        return cls(
            src=src,
            seq=seq,
            time=time,
            mission=mission,
            sha256=sha256,
            index=index,
            n_chunks=n_chunks,
            data=data,
            chunk_sha256=hashlib.sha256(data).hexdigest(),
        )


_C = TypeVar("_C", bound=Chunk)


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class DatabaseChunk(Chunk):
    """One piece of the PCE database file, a reply on ``ground/pce/<sha256>/<index>``.

    The fields are :class:`Chunk`'s.
    """

    TAG: ClassVar[str] = "database_chunk"
    _FIELDS: ClassVar[dict[str, Rule]] = _CHUNK_FIELDS


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class EstimateAnnounce(Message):
    """A flood estimate too large for one sample, on ``ground/estimate/announce``.

    The estimate is packed (:func:`swarm.messages.packing.pack_estimate`:
    quantised, zstd) into one file whose chunks are served on
    ``ground/estimate/<sha256>/<index>`` (:class:`EstimateChunk`); an agent
    fetches them, checks the file's SHA-256 and unpacks the
    :class:`FloodEstimate` (docs/wire-format.md).

    Attributes
    ----------
    version : int
        The estimate's version (:attr:`FloodEstimate.version`), >= 1.
    database_sha256 : str
        The PCE database the estimate uses.
    n_measurements : int
        Measurements the estimate rests on.
    encoding : str
        How the file is packed, one of :data:`ESTIMATE_ENCODINGS`.
    sha256 : str
        SHA-256 of the packed file.
    size_bytes : int
        Packed file size, bytes, >= 1.
    unpacked_bytes : int
        Size of what the file unpacks to, bytes, 1 to :data:`MAX_PAYLOAD_BYTES`
        (a receiver refuses to inflate it further).
    chunk_size : int
        Bytes per chunk (the last may be shorter), 1 to :data:`MAX_CHUNK_BYTES`.
    n_chunks : int
        ``ceil(size_bytes / chunk_size)``.
    """

    TAG: ClassVar[str] = "estimate_announce"
    _FIELDS: ClassVar[dict[str, Rule]] = {
        "version": Int(1, INT64_MAX),
        "database_sha256": SHA,
        "n_measurements": COUNT,
        "encoding": Str(choices=ESTIMATE_ENCODINGS),
        "sha256": SHA,
        "size_bytes": Int(1, INT64_MAX),
        "unpacked_bytes": Int(1, MAX_PAYLOAD_BYTES),
        "chunk_size": Int(1, MAX_CHUNK_BYTES),
        "n_chunks": Int(1, INT64_MAX),
    }

    version: int
    database_sha256: str
    n_measurements: int
    encoding: str
    sha256: str
    size_bytes: int
    unpacked_bytes: int
    chunk_size: int
    n_chunks: int

    def _check(self) -> None:
        expected = -(-self.size_bytes // self.chunk_size)
        if self.n_chunks != expected:
            raise Invalid("value", f"n_chunks {self.n_chunks}, expected {expected}")


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class EstimateChunk(Chunk):
    """One piece of a packed estimate, a reply on ``ground/estimate/<sha256>/<index>``.

    The fields are :class:`Chunk`'s.
    """

    TAG: ClassVar[str] = "estimate_chunk"
    _FIELDS: ClassVar[dict[str, Rule]] = _CHUNK_FIELDS
