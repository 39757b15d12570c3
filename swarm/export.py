"""The mission's data as GIS data: a flood estimate on its grid, drops and measurements as points.

The conversions behind ``swarm ground export`` (``ground_station/export.py`` reads
the ground's store and writes the files); nothing here touches a file.

- :func:`estimate_fields`: a :class:`~swarm.messages.FloodEstimate`'s fields on the
  grid, ``(T, ny, nx)`` each: depth, velocity along the CRS axes, speed, the flooded
  mask, and the predictive standard deviation of depth and velocity where the
  estimate carries its local surrogate (:data:`FIELDS` lists them, with units).
- :func:`estimate_dataset`: the same as a CF-1.8 :class:`xarray.Dataset` (x/y
  coordinates and grid mapping from :mod:`swarm.pce.cf`, CF time), with the
  parameter estimate beside it.
- :func:`drop_points`, :func:`measurement_points`: drops and measurements as WGS84
  (lon, lat) points with their attributes (:class:`Points`), through
  :meth:`~swarm.pce.grid.GridInfo.to_lonlat`.

Directions
    The messages' local frame has x along the columns and y along the rows (south
    when row 0 is the north edge). What this module returns is along the CRS axes:
    ``vx_crs = sign(dx_m) vx``, ``vy_crs = sign(dy_m) vy`` (east and north for a
    north-up projected grid).
Uncertainty
    Where the estimate carries its local surrogate (``local_jacobian`` ``J`` and
    ``local_error`` ``e``, for its first ``L`` steps), the standard deviation of a
    field is ``sqrt(diag(J cov J^T) + e^2)``: the posterior's spread through the
    surrogate plus the surrogate's own error (the draft rule's ``sd``,
    :mod:`swarm.sensing.local`). Later steps have none: NaN.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

import swarm
from swarm.errors import InputError
from swarm.messages import DropEvent, FloodEstimate, Measurement
from swarm.pce.cf import GRID_MAPPING, cell_centres, coordinate_attrs, grid_mapping_attrs
from swarm.pce.grid import GridInfo
from swarm.pce.reduced import AnyDatabase

__all__ = [
    "FIELDS",
    "Field",
    "Points",
    "drop_points",
    "estimate_dataset",
    "estimate_fields",
    "iso_utc",
    "measurement_points",
    "start_from_drops",
    "step_times",
]


@dataclass(frozen=True)
class Field:
    """One exported field: its variable name and CF attributes."""

    name: str
    long_name: str
    units: str
    standard_name: str | None = None


#: The fields of an estimate, in the order they are written. CF has names for the
#: depth (``flood_water_thickness``) and the speed, none for velocity along grid axes.
FIELDS: tuple[Field, ...] = (
    Field("depth", "predicted flood water depth", "m", "flood_water_thickness"),
    Field("depth_sd", "standard deviation of depth", "m", "flood_water_thickness standard_error"),
    Field("vx", "depth-averaged velocity along the CRS x axis", "m s-1"),
    Field("vx_sd", "standard deviation of vx", "m s-1"),
    Field("vy", "depth-averaged velocity along the CRS y axis", "m s-1"),
    Field("vy_sd", "standard deviation of vy", "m s-1"),
    Field("speed", "depth-averaged flood water speed", "m s-1", "flood_water_speed"),
    Field("flooded", "flooded mask (the ground's depth threshold)", "1"),
)


def estimate_fields(est: FloodEstimate, grid: GridInfo) -> dict[str, npt.NDArray[Any]]:
    """The estimate's fields on ``grid`` (module docstring), keyed by :data:`FIELDS` names.

    Returns
    -------
    dict of str to ndarray
        ``(T, ny, nx)`` float32 each (``flooded``: uint8, 1 = flooded); the ``*_sd``
        fields NaN after the estimate's local-surrogate steps.

    Raises
    ------
    InputError
        The estimate is not on ``grid`` (another shape).
    """
    t, ny, nx = est.depth.shape
    if (ny, nx) != grid.shape:
        raise InputError(
            f"estimate v{est.version} is on a {ny}x{nx} grid, the database's is "
            f"{grid.ny}x{grid.nx}: not the database it was made on"
        )
    sx, sy = float(np.sign(grid.dx_m)), float(np.sign(grid.dy_m))
    vel = np.asarray(est.velocity, dtype=np.float32)
    sd = np.full((t, ny, nx, 3), np.nan, dtype=np.float32)
    if est.local_jacobian is not None and est.local_error is not None:
        j = np.asarray(est.local_jacobian, dtype=np.float64)
        e = np.asarray(est.local_error, dtype=np.float64)
        var = np.einsum("...qk,kl,...ql->...q", j, np.asarray(est.cov, dtype=np.float64), j)
        sd[: j.shape[0]] = np.sqrt(np.clip(var, 0.0, None) + e**2)
    return {
        "depth": np.asarray(est.depth, dtype=np.float32),
        "depth_sd": sd[..., 2],
        "vx": sx * vel[..., 0],
        "vx_sd": sd[..., 0],
        "vy": sy * vel[..., 1],
        "vy_sd": sd[..., 1],
        "speed": np.hypot(vel[..., 0], vel[..., 1]),
        "flooded": (np.asarray(est.flooded) != 0).astype(np.uint8),
    }


def step_times(est: FloodEstimate, db: AnyDatabase) -> npt.NDArray[np.float64]:
    """(T,) model time of each of the estimate's steps, s since the start of the flood run."""
    t = est.depth.shape[0]
    if est.first_step + t > db.times_s.size:
        raise InputError(
            f"estimate v{est.version} has steps {est.first_step}..{est.first_step + t - 1}, "
            f"the database {db.times_s.size}: not the database it was made on"
        )
    return np.asarray(db.times_s[est.first_step : est.first_step + t], dtype=np.float64)


def start_from_drops(drops: Sequence[DropEvent], times_s: npt.ArrayLike) -> float:
    """The flood run's time 0 as the drops date it, unix s: the earliest drop's time less
    its step's model time (late by the time into the step the drop came, a flight)."""
    if not drops:
        raise InputError("no drop to date the flood's steps by: give the start time")
    times = np.asarray(times_s, dtype=np.float64)
    first = min(drops, key=lambda d: d.dropped_at)
    if not 0 <= first.step < times.size:
        raise InputError(f"drop {first.drop_id}: step {first.step} is not in the database")
    return float(first.dropped_at - times[first.step])


def _datetimes(unix_s: npt.ArrayLike) -> npt.NDArray[np.datetime64]:
    """Unix seconds as UTC ``datetime64[ms]``."""
    ms = np.round(np.asarray(unix_s, dtype=np.float64) * 1000.0).astype(np.int64)
    return ms.astype("datetime64[ms]")


def iso_utc(unix_s: float) -> str:
    """Unix seconds as ISO 8601 UTC, e.g. ``2026-05-01T12:00:00Z`` (milliseconds if any)."""
    t = dt.datetime.fromtimestamp(round(float(unix_s), 3), tz=dt.UTC)
    text = t.isoformat(timespec="milliseconds" if t.microsecond else "seconds")
    return text.replace("+00:00", "Z")


def estimate_dataset(
    est: FloodEstimate, db: AnyDatabase, start_unix: float, *, time_comment: str = ""
) -> Any:
    """The estimate as a CF-1.8 :class:`xarray.Dataset`.

    Parameters
    ----------
    est : FloodEstimate
    db : CoefficientDatabase or ReducedDatabase
        The database it was made on: its grid, step times and parameter units.
    start_unix : float
        UTC time of the flood run's time 0 (the database's ``times_s`` origin), unix s;
        step ``s`` is valid at ``start_unix + times_s[s]``.
    time_comment : str
        How ``start_unix`` was found (the time coordinate's ``comment``).

    Returns
    -------
    xarray.Dataset
        Dimensions ``time``, ``y``, ``x`` (and ``parameter``): the :data:`FIELDS`
        (float32, NaN where missing; ``flooded`` uint8 with flag values) with
        ``grid_mapping`` on each, coordinates ``x``, ``y`` (cell centres, CRS units),
        ``time`` (CF time, encoded as seconds since ``start_unix``'s whole second), ``step``
        (database step), the grid-mapping variable ``crs``; the parameter estimate
        ``xi`` (with ``xi_sd``, ``xi_cov``, the set-membership ``xi_lower`` /
        ``xi_upper`` and, if carried, the 90 % credible ``xi_credible_*``) and each
        parameter in physical units with its units, ``param_<name>`` and
        ``param_<name>_sd``.

    Raises
    ------
    InputError
        The estimate does not fit the database, or the grid's CRS is unknown.
    """
    import xarray as xr

    grid = db.grid
    fields = estimate_fields(est, grid)
    model_t = step_times(est, db)
    mapping = grid_mapping_attrs(grid)
    xs, ys = cell_centres(grid)
    x_attrs, y_attrs = coordinate_attrs(grid)
    start = iso_utc(start_unix)
    steps = np.arange(est.first_step, est.first_step + model_t.size, dtype=np.int64)
    coords: dict[str, Any] = {
        "time": ("time", _datetimes(start_unix + model_t), {"standard_name": "time",
                 "long_name": "valid time of the step", "axis": "T", "comment": time_comment}),
        "step": ("time", steps, {"long_name": "database time step"}),
        "y": ("y", ys, y_attrs),
        "x": ("x", xs, x_attrs),
        "parameter": ("parameter", np.array(est.param_names, dtype=object),
                      {"long_name": "model parameter (the database's order)"}),
    }  # fmt: skip
    if mapping is not None:
        coords[GRID_MAPPING] = ((), np.int32(0), mapping)
    data: dict[str, Any] = {}
    for f in FIELDS:
        attrs: dict[str, Any] = {"long_name": f.long_name, "units": f.units}
        if f.standard_name:
            attrs["standard_name"] = f.standard_name
        if mapping is not None:
            attrs["grid_mapping"] = GRID_MAPPING
        if f.name == "flooded":
            attrs.update(flag_values=np.array([0, 1], np.uint8), flag_meanings="dry flooded")
            del attrs["units"]
        elif f.name in ("depth", "vx", "vy"):
            attrs["ancillary_variables"] = f"{f.name}_sd"
        data[f.name] = (("time", "y", "x"), fields[f.name], attrs)
    data.update(_parameter_variables(est, db))
    ds = xr.Dataset(data, coords=coords)
    ds.attrs = {
        "Conventions": "CF-1.8",
        "title": f"floodswarm flood estimate v{est.version} of mission {est.mission}",
        "source": f"floodswarm {swarm.__version__}: the ground station's estimate",
        "history": f"{iso_utc(dt.datetime.now(dt.UTC).timestamp())} swarm ground export",
        "mission": est.mission,
        "estimate_version": np.int64(est.version),
        "estimate_published": iso_utc(est.time),
        "n_measurements": np.int64(est.n_measurements),
        "first_step": np.int64(est.first_step),
        "database_sha256": est.database_sha256,
        "time_coverage_start": iso_utc(start_unix + model_t[0]),
        "time_coverage_end": iso_utc(start_unix + model_t[-1]),
        "flood_start": start,
    }
    # the reference on a whole second (the values keep the start's fraction)
    ref = iso_utc(float(np.floor(start_unix)))
    ds["time"].encoding.update(units=f"seconds since {ref}", calendar="standard")
    return ds


def _parameter_variables(est: FloodEstimate, db: AnyDatabase) -> dict[str, Any]:
    """The parameter estimate: standardised on the ``parameter`` dimension, physical per name."""
    one = {"units": "1"}
    sd = np.sqrt(np.clip(np.diag(est.cov), 0.0, None))
    out: dict[str, Any] = {
        "xi": ("parameter", est.xi, {**one, "long_name": "posterior mean of the standardised "
                                     "parameters (the PCE's Gaussian germ)"}),
        "xi_sd": ("parameter", sd, {**one, "long_name": "posterior standard deviation of xi"}),
        "xi_cov": (("parameter", "parameter_b"), est.cov,
                   {**one, "long_name": "posterior covariance of xi"}),
        "xi_lower": ("parameter", est.lower, {**one, "long_name": "set-membership lower bound of xi"}),
        "xi_upper": ("parameter", est.upper, {**one, "long_name": "set-membership upper bound of xi"}),
    }  # fmt: skip
    if est.credible_lower is not None and est.credible_upper is not None:
        for side, v in (("lower", est.credible_lower), ("upper", est.credible_upper)):
            out[f"xi_credible_{side}"] = ("parameter", v, {**one, "long_name":
                                          f"{side} end of the central 90 % credible interval of xi"})  # fmt: skip
    units = {p.name: p.unit for p in db.priors}
    if est.physical_mean is not None:
        std = est.physical_std if est.physical_std is not None else np.full(len(sd), np.nan)
        for i, name in enumerate(est.param_names):
            u = units.get(name, "")
            mean = {"long_name": f"posterior mean of {name}", "units": u}
            spread = {"long_name": f"posterior standard deviation of {name}", "units": u}
            out[f"param_{name}"] = ((), float(est.physical_mean[i]), mean)
            out[f"param_{name}_sd"] = ((), float(std[i]), spread)
    return out


# ----------------------------------------------------------------------------- points


@dataclass(frozen=True)
class Points:
    """Point features in WGS84: one row per event.

    Attributes
    ----------
    name : str
        Layer name (``"drops"``, ``"measurements"``).
    lon, lat : ndarray (n,)
        Degrees, EPSG:4326 (longitude east, latitude north).
    columns : dict of str to ndarray (n,)
        Attributes in order: strings (object), integers, floats (NaN: missing), bools,
        and ``time`` as UTC ``datetime64[ms]``.
    """

    name: str
    lon: npt.NDArray[np.float64]
    lat: npt.NDArray[np.float64]
    columns: dict[str, npt.NDArray[Any]]

    def __len__(self) -> int:
        return int(self.lon.size)


def _lonlat(
    grid: GridInfo, x: Sequence[float], y: Sequence[float]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    if not x:
        return np.zeros(0), np.zeros(0)
    return grid.to_lonlat(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))


def _text(values: Iterable[str]) -> npt.NDArray[Any]:
    return np.array(list(values), dtype=object)


def drop_points(drops: Sequence[DropEvent], grid: GridInfo) -> Points:
    """Drops as WGS84 points: kind, ids, agent, step, UTC time, local x/y and cell.

    Raises
    ------
    InputError
        The grid's CRS has no transform to WGS84.
    """
    lon, lat = _lonlat(grid, [d.x_m for d in drops], [d.y_m for d in drops])
    cols = {
        "kind": _text("drop" for _ in drops),
        "drop_id": _text(d.drop_id for d in drops),
        "drifter_id": _text(d.drifter_id for d in drops),
        "agent": _text(d.agent for d in drops),
        "step": np.array([d.step for d in drops], dtype=np.int64),
        "time": _datetimes([d.dropped_at for d in drops]),
        "x_m": np.array([d.x_m for d in drops], dtype=np.float64),
        "y_m": np.array([d.y_m for d in drops], dtype=np.float64),
        "cell_row": np.array([d.cell[0] for d in drops], dtype=np.int64),
        "cell_col": np.array([d.cell[1] for d in drops], dtype=np.int64),
    }
    return Points("drops", lon, lat, cols)


def measurement_points(measurements: Sequence[Measurement], grid: GridInfo) -> Points:
    """Measurements as WGS84 points: kind, ids, agent, step, UTC time, the velocity along
    the CRS axes and its error bounds, the depth and its error (NaN: not measured), whether
    the drifter was stranded, local x/y and cell.

    Raises
    ------
    InputError
        The grid's CRS has no transform to WGS84.
    """
    ms = measurements
    lon, lat = _lonlat(grid, [m.x_m for m in ms], [m.y_m for m in ms])
    sx, sy = float(np.sign(grid.dx_m)), float(np.sign(grid.dy_m))

    def opt(v: float | None) -> float:
        return np.nan if v is None else float(v)

    cols = {
        "kind": _text("measurement" for _ in ms),
        "measurement_id": _text(m.measurement_id for m in ms),
        "drop_id": _text(m.drop_id for m in ms),
        "drifter_id": _text(m.drifter_id for m in ms),
        "agent": _text(m.agent for m in ms),
        "step": np.array([m.step for m in ms], dtype=np.int64),
        "time": _datetimes([m.measured_at for m in ms]),
        "vx_crs_mps": np.array([sx * m.velocity[0] for m in ms], dtype=np.float64),
        "vy_crs_mps": np.array([sy * m.velocity[1] for m in ms], dtype=np.float64),
        "err_vx_mps": np.array([m.error_bound[0] for m in ms], dtype=np.float64),
        "err_vy_mps": np.array([m.error_bound[1] for m in ms], dtype=np.float64),
        "depth_m": np.array([opt(m.depth_m) for m in ms], dtype=np.float64),
        "depth_error_m": np.array([opt(m.depth_error_m) for m in ms], dtype=np.float64),
        "stranded": np.array([m.stranded for m in ms], dtype=bool),
        "x_m": np.array([m.x_m for m in ms], dtype=np.float64),
        "y_m": np.array([m.y_m for m in ms], dtype=np.float64),
        "cell_row": np.array([m.cell[0] for m in ms], dtype=np.int64),
        "cell_col": np.array([m.cell[1] for m in ms], dtype=np.int64),
    }
    return Points("measurements", lon, lat, cols)
