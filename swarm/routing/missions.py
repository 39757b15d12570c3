"""Mission files for the autopilots and map viewers, from routes in WGS84.

A route is given as WGS84 longitude/latitude arrays (degrees, shape ``(n,)``) and an
altitude in metres **relative to home** (a scalar, or one value per vertex).

Writers
-------
:func:`write_geojson`
    RFC 7946 FeatureCollection: one LineString per route and ordered Points for
    checkpoints, for QGIS, geojson.io, Leaflet...
:func:`write_qgc_plan`
    QGroundControl ``.plan`` JSON (file version 1, mission version 2) of
    ``MAV_CMD_NAV_WAYPOINT`` items in ``MAV_FRAME_GLOBAL_RELATIVE_ALT``, for
    ArduPilot or PX4; read by QGroundControl and MAVSDK.
:func:`write_wpl`
    ``QGC WPL 110`` plain text (the MAVLink "mission plain-text" format), as
    written by Mission Planner and MAVProxy; index 0 is the home position.

Readers :func:`read_qgc_plan` and :func:`read_wpl` check the structure of such
files and return the waypoints as a :class:`MissionWaypoints`; they accept the
simple missions these writers produce (an optional take-off, waypoints, an
optional final return-to-launch), not the whole of either format.

Waypoint count
--------------
A geodesic route from the planner has one vertex per grid cell it crosses, far
more than a mission needs. :func:`simplify_lonlat` drops vertices with the
Douglas-Peucker algorithm in a local metric projection, keeping the end points
and any forced vertices (checkpoints), so that no dropped vertex lies farther
than the tolerance from the simplified route.

Take-off
--------
ArduCopter in AUTO mode takes off from the ground only if the mission starts with
``MAV_CMD_NAV_TAKEOFF``, and PX4 may require one (``MIS_TKO_LAND_REQ``); pass
``takeoff_alt_m=`` to write that item. It is off by default.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeAlias

import numpy as np
import numpy.typing as npt
from rasterio.warp import transform as warp_transform

from swarm.errors import InputError, RoutingError

__all__ = [
    "MAV_AUTOPILOT_ARDUPILOTMEGA",
    "MAV_AUTOPILOT_PX4",
    "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_NAV_WAYPOINT",
    "MAV_FRAME_GLOBAL",
    "MAV_FRAME_GLOBAL_RELATIVE_ALT",
    "MAV_FRAME_MISSION",
    "MAV_TYPE_QUADROTOR",
    "Firmware",
    "MissionWaypoints",
    "read_qgc_plan",
    "read_wpl",
    "simplify_lonlat",
    "simplify_xy",
    "write_geojson",
    "write_qgc_plan",
    "write_wpl",
]

# MAVLink enum values (common.xml).
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_TAKEOFF = 22
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_QUADROTOR = 2

Firmware: TypeAlias = Literal["ardupilot", "px4"]
_FIRMWARE_TYPE: dict[str, int] = {
    "ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA,
    "px4": MAV_AUTOPILOT_PX4,
}

_GROUND_STATION = "floodswarm"
_WPL_HEADER = "QGC WPL 110"
_WPL_FIELDS = 12
_LATLON_DECIMALS = 8  # 1.1 mm at the equator
_ALT_DECIMALS = 3

FloatArray: TypeAlias = npt.NDArray[np.float64]
IndexArray: TypeAlias = npt.NDArray[np.intp]


@dataclass(frozen=True, eq=False)
class MissionWaypoints:
    """Waypoints read back from a mission file.

    Attributes
    ----------
    lon, lat : numpy.ndarray of float64, shape (n,)
        WGS84 degrees of the ``MAV_CMD_NAV_WAYPOINT`` items, in mission order.
    alt_m : numpy.ndarray of float64, shape (n,)
        Altitude of each waypoint in metres relative to home.
    home : tuple of float
        ``(lon, lat, alt_m)``: home position, degrees, altitude in metres AMSL.
    takeoff_alt_m : float or None
        Altitude (m, relative to home) of the leading take-off item, if any.
    return_to_launch : bool
        Whether the mission ends with ``MAV_CMD_NAV_RETURN_TO_LAUNCH``.
    """

    lon: FloatArray
    lat: FloatArray
    alt_m: FloatArray
    home: tuple[float, float, float]
    takeoff_alt_m: float | None
    return_to_launch: bool


# --------------------------------------------------------------------------- GeoJSON


def write_geojson(
    path: str | Path,
    tracks: Mapping[str, tuple[npt.ArrayLike, npt.ArrayLike]],
    checkpoints: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    properties: Mapping[str, Mapping[str, Any]] | None = None,
) -> Path:
    """Write routes and checkpoints as an RFC 7946 GeoJSON FeatureCollection.

    Parameters
    ----------
    path : str or Path
        Output file (overwritten), UTF-8 JSON.
    tracks : mapping of str to (lon, lat)
        Route name (e.g. the UAV id) to WGS84 degree arrays of shape ``(n,)``,
        ``n >= 2``. Each becomes a LineString Feature with properties
        ``{"kind": "route", "name": name, "n_vertices": n}``.
    checkpoints : (lon, lat), optional
        Degree arrays of shape ``(k,)``. Each becomes a Point Feature with
        properties ``{"kind": "checkpoint", "order": i}``, ``i = 0 .. k-1`` in the
        given order.
    properties : mapping of str to mapping, optional
        Extra properties per route name, merged into that route's properties
        (JSON-serialisable values; numpy scalars are converted).

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        Bad coordinates, a route with fewer than 2 vertices, properties for an
        unknown route.
    RoutingError
        The file cannot be written.

    Notes
    -----
    Positions are ``[lon, lat]`` rounded to 8 decimals. Routes that cross the
    antimeridian are not split as RFC 7946 section 3.1.9 asks.
    """
    props = dict(properties or {})
    unknown = sorted(set(props) - set(tracks))
    if unknown:
        raise InputError(f"properties: no route named {', '.join(map(repr, unknown))}")
    features: list[dict[str, Any]] = []
    for name, (lon, lat) in tracks.items():
        lo, la = _lonlat(lon, lat, f"tracks[{name!r}]")
        if lo.size < 2:
            raise InputError(f"tracks[{name!r}]: a LineString needs >= 2 vertices, got {lo.size}")
        feature_props: dict[str, Any] = {"kind": "route", "name": name, "n_vertices": lo.size}
        feature_props.update(props.get(name, {}))
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": _positions(lo, la)},
                "properties": feature_props,
            }
        )
    if checkpoints is not None:
        clo, cla = _lonlat(checkpoints[0], checkpoints[1], "checkpoints")
        for i, pos in enumerate(_positions(clo, cla)):
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Point", "coordinates": pos},
                    "properties": {"kind": "checkpoint", "order": i},
                }
            )
    doc = {"type": "FeatureCollection", "features": features}
    try:
        text = json.dumps(doc, indent=2, allow_nan=False, default=_json_default)
    except (TypeError, ValueError) as exc:
        raise InputError(f"properties: not JSON-serialisable ({exc})") from exc
    return _write_text(Path(path), text + "\n")


# --------------------------------------------------------------------------- QGC .plan


def write_qgc_plan(
    path: str | Path,
    lon: npt.ArrayLike,
    lat: npt.ArrayLike,
    *,
    altitude_m: npt.ArrayLike,
    home: Sequence[float],
    cruise_speed_m_s: float = 10.0,
    hover_speed_m_s: float | None = None,
    firmware: Firmware = "ardupilot",
    takeoff_alt_m: float | None = None,
    return_to_launch: bool = True,
    hold_s: float = 0.0,
    accept_radius_m: float = 0.0,
) -> Path:
    """Write a QGroundControl ``.plan`` file of waypoints.

    The file follows the QGC plan format: ``{"fileType": "Plan", "version": 1,
    "groundStation": "floodswarm", "mission": {...}, "geoFence": {"circles": [],
    "polygons": [], "version": 2}, "rallyPoints": {"points": [], "version": 2}}``
    with mission ``{"version": 2, "firmwareType", "vehicleType": 2, "cruiseSpeed",
    "hoverSpeed", "plannedHomePosition": [lat, lon, alt], "items"}``. Each
    waypoint is a ``SimpleItem`` ``{"type": "SimpleItem", "autoContinue": true,
    "command": 16, "doJumpId": k, "frame": 3, "params": [hold, acceptRadius,
    passRadius, yaw, lat, lon, alt]}`` with ``yaw`` null (unchanged) and
    ``doJumpId`` numbered from 1.

    Parameters
    ----------
    path : str or Path
        Output file (overwritten).
    lon, lat : array_like of float, shape (n,)
        Waypoints, WGS84 degrees, ``n >= 1``.
    altitude_m : float or array_like of float, shape (n,)
        Altitude in metres relative to home (``MAV_FRAME_GLOBAL_RELATIVE_ALT``).
    home : (lon, lat) or (lon, lat, alt_m)
        Planned home position, degrees; ``alt_m`` is AMSL (default 0). QGC shows
        it when no vehicle is connected; the vehicle uses its own home.
    cruise_speed_m_s, hover_speed_m_s : float
        ``cruiseSpeed`` and ``hoverSpeed`` (m/s; ``hoverSpeed`` defaults to the
        cruise speed). QGC uses them for time estimates only; they are not sent
        to the vehicle.
    firmware : {"ardupilot", "px4"}
        ``firmwareType`` (MAV_AUTOPILOT 3 or 12).
    takeoff_alt_m : float, optional
        Prepend ``MAV_CMD_NAV_TAKEOFF`` (22) at home to this relative altitude (m).
    return_to_launch : bool
        Append ``MAV_CMD_NAV_RETURN_TO_LAUNCH`` (20, frame ``MAV_FRAME_MISSION``).
    hold_s, accept_radius_m : float
        Waypoint ``params[0]`` (hold time, s) and ``params[1]`` (acceptance
        radius, m; 0 lets the autopilot use its default). Pass radius is 0.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        Bad coordinates, altitudes, home, speeds or firmware.
    RoutingError
        The file cannot be written.
    """
    lo, la = _lonlat(lon, lat, "lon/lat")
    alt = _altitudes(altitude_m, lo.size)
    h_lon, h_lat, h_alt = _home(home)
    fw = _firmware(firmware)
    cruise = _positive(cruise_speed_m_s, "cruise_speed_m_s")
    hover = cruise if hover_speed_m_s is None else _positive(hover_speed_m_s, "hover_speed_m_s")
    hold = _nonneg(hold_s, "hold_s")
    accept = _nonneg(accept_radius_m, "accept_radius_m")

    items: list[dict[str, Any]] = []

    def add(command: int, frame: int, params: list[float | None]) -> None:
        items.append(
            {
                "autoContinue": True,
                "command": command,
                "doJumpId": len(items) + 1,
                "frame": frame,
                "params": params,
                "type": "SimpleItem",
            }
        )

    if takeoff_alt_m is not None:
        t_alt = _nonneg(takeoff_alt_m, "takeoff_alt_m")
        add(
            MAV_CMD_NAV_TAKEOFF,
            MAV_FRAME_GLOBAL_RELATIVE_ALT,
            [0.0, 0.0, 0.0, None, _r(h_lat), _r(h_lon), _ra(t_alt)],
        )
    for x, y, z in zip(lo.tolist(), la.tolist(), alt.tolist(), strict=True):
        add(
            MAV_CMD_NAV_WAYPOINT,
            MAV_FRAME_GLOBAL_RELATIVE_ALT,
            [hold, accept, 0.0, None, _r(y), _r(x), _ra(z)],
        )
    if return_to_launch:
        add(MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_FRAME_MISSION, [0.0] * 7)

    plan = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": _GROUND_STATION,
        "mission": {
            "cruiseSpeed": cruise,
            "firmwareType": fw,
            "hoverSpeed": hover,
            "items": items,
            "plannedHomePosition": [_r(h_lat), _r(h_lon), _ra(h_alt)],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return _write_text(Path(path), json.dumps(plan, indent=4, allow_nan=False) + "\n")


def read_qgc_plan(path: str | Path) -> MissionWaypoints:
    """Read and check a QGroundControl ``.plan`` file of simple waypoints.

    Parameters
    ----------
    path : str or Path
        A ``.plan`` file as written by :func:`write_qgc_plan` (or by QGC, for a
        mission of take-off, waypoints and return-to-launch only).

    Returns
    -------
    MissionWaypoints

    Raises
    ------
    RoutingError
        Unreadable file, invalid JSON, or a structure that is not a version-1 plan
        with a version-2 mission of ``SimpleItem`` commands 22 (first only), 16
        (frame 3) and 20 (last only); the message names the problem.
    """
    p = Path(path)
    try:
        doc = json.loads(_read_text(p))
    except json.JSONDecodeError as exc:
        raise RoutingError(f"{p}: not valid JSON (line {exc.lineno}: {exc.msg})") from exc
    if not isinstance(doc, dict):
        raise RoutingError(f"{p}: top level is not a JSON object")
    _expect(doc, "fileType", "Plan", p)
    _expect(doc, "version", 1, p)
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise RoutingError(f"{p}: 'mission' is missing or not an object")
    _expect(mission, "version", 2, p, where="mission.")
    if not _is_number(mission.get("firmwareType")):
        raise RoutingError(f"{p}: mission.firmwareType is missing or not a number")
    home = mission.get("plannedHomePosition")
    if not (isinstance(home, list) and len(home) == 3 and all(_is_number(v) for v in home)):
        raise RoutingError(f"{p}: mission.plannedHomePosition must be [lat, lon, alt] numbers")
    items = mission.get("items")
    if not isinstance(items, list) or not items:
        raise RoutingError(f"{p}: mission.items is missing, not a list, or empty")

    rows: list[tuple[str, int, int, list[float]]] = []
    for i, item in enumerate(items):
        where = f"{p}: mission.items[{i}]"
        if not isinstance(item, dict):
            raise RoutingError(f"{where} is not an object")
        if item.get("type") != "SimpleItem":
            raise RoutingError(f"{where}: type {item.get('type')!r} is not supported (SimpleItem)")
        for key in ("command", "frame"):
            if not isinstance(item.get(key), int) or isinstance(item.get(key), bool):
                raise RoutingError(f"{where}: '{key}' is missing or not an integer")
        if not isinstance(item.get("autoContinue"), bool):
            raise RoutingError(f"{where}: 'autoContinue' is missing or not a boolean")
        if "doJumpId" in item and not isinstance(item["doJumpId"], int):
            raise RoutingError(f"{where}: 'doJumpId' is not an integer")
        params = item.get("params")
        if not (isinstance(params, list) and len(params) == 7):
            raise RoutingError(f"{where}: 'params' must be a list of 7 values")
        if not all(v is None or _is_number(v) for v in params):
            raise RoutingError(f"{where}: 'params' holds a value that is not a number or null")
        values = [math.nan if v is None else float(v) for v in params]
        rows.append((where, int(item["command"]), int(item["frame"]), values))

    h_lat, h_lon, h_alt = (float(v) for v in home)
    return _waypoints_from_items(rows, (h_lon, h_lat, h_alt), p)


# --------------------------------------------------------------------------- QGC WPL 110


def write_wpl(
    path: str | Path,
    lon: npt.ArrayLike,
    lat: npt.ArrayLike,
    *,
    altitude_m: npt.ArrayLike,
    home: Sequence[float],
    takeoff_alt_m: float | None = None,
    return_to_launch: bool = True,
    hold_s: float = 0.0,
    accept_radius_m: float = 0.0,
) -> Path:
    """Write a ``QGC WPL 110`` mission (Mission Planner / MAVProxy text format).

    The first line is ``QGC WPL 110``; each further line holds 12 tab-separated
    fields ``INDEX CURRENT_WP COORD_FRAME COMMAND P1 P2 P3 P4 LAT LON ALT
    AUTOCONTINUE``. Line index 0 is home (current 1, frame 0 ``MAV_FRAME_GLOBAL``,
    command 16, altitude AMSL); waypoints follow with frame 3
    (``MAV_FRAME_GLOBAL_RELATIVE_ALT``) and command 16. Latitude and longitude
    are rounded (not truncated) to 8 decimals, altitudes to 3.

    Parameters
    ----------
    path : str or Path
        Output file (overwritten).
    lon, lat : array_like of float, shape (n,)
        Waypoints, WGS84 degrees, ``n >= 1``.
    altitude_m : float or array_like of float, shape (n,)
        Altitude in metres relative to home.
    home : (lon, lat) or (lon, lat, alt_m)
        Home position, degrees; ``alt_m`` AMSL (default 0). ArduPilot replaces
        it with its own home when the mission is uploaded.
    takeoff_alt_m : float, optional
        Insert ``MAV_CMD_NAV_TAKEOFF`` (22) at home to this relative altitude (m)
        as item 1.
    return_to_launch : bool
        Append ``MAV_CMD_NAV_RETURN_TO_LAUNCH`` (20, frame 2, zero parameters).
    hold_s, accept_radius_m : float
        Waypoint P1 (hold time, s) and P2 (acceptance radius, m). P4 (yaw) is 0:
        the text format has no "unchanged" value.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        Bad coordinates, altitudes or home.
    RoutingError
        The file cannot be written.
    """
    lo, la = _lonlat(lon, lat, "lon/lat")
    alt = _altitudes(altitude_m, lo.size)
    h_lon, h_lat, h_alt = _home(home)
    hold = _nonneg(hold_s, "hold_s")
    accept = _nonneg(accept_radius_m, "accept_radius_m")

    lines = [_WPL_HEADER]

    def add(
        current: int, frame: int, command: int, p: Sequence[float], pos: Sequence[float]
    ) -> None:
        fields = [str(len(lines) - 1), str(current), str(frame), str(command)]
        fields += [_fmt(v, _LATLON_DECIMALS) for v in p]
        fields += [_fmt(pos[0], _LATLON_DECIMALS), _fmt(pos[1], _LATLON_DECIMALS)]
        fields += [_fmt(pos[2], _ALT_DECIMALS), "1"]
        lines.append("\t".join(fields))

    add(1, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), (h_lat, h_lon, h_alt))
    if takeoff_alt_m is not None:
        t_alt = _nonneg(takeoff_alt_m, "takeoff_alt_m")
        add(
            0,
            MAV_FRAME_GLOBAL_RELATIVE_ALT,
            MAV_CMD_NAV_TAKEOFF,
            (0, 0, 0, 0),
            (h_lat, h_lon, t_alt),
        )
    for x, y, z in zip(lo.tolist(), la.tolist(), alt.tolist(), strict=True):
        add(
            0,
            MAV_FRAME_GLOBAL_RELATIVE_ALT,
            MAV_CMD_NAV_WAYPOINT,
            (hold, accept, 0, 0),
            (y, x, z),
        )
    if return_to_launch:
        add(0, MAV_FRAME_MISSION, MAV_CMD_NAV_RETURN_TO_LAUNCH, (0, 0, 0, 0), (0, 0, 0))
    return _write_text(Path(path), "\n".join(lines) + "\n")


def read_wpl(path: str | Path) -> MissionWaypoints:
    """Read and check a ``QGC WPL 110`` mission.

    Parameters
    ----------
    path : str or Path
        A file as written by :func:`write_wpl` (or by Mission Planner, for a
        mission of take-off, waypoints and return-to-launch only).

    Returns
    -------
    MissionWaypoints
        Waypoints of lines 1.. ; ``home`` from line 0 (altitude AMSL).

    Raises
    ------
    RoutingError
        Unreadable file, wrong header, a line without 12 tab-separated fields,
        unparsable numbers, an index out of sequence, a line 0 that is not a
        home waypoint, or unsupported commands and frames (as for
        :func:`read_qgc_plan`); the message names the line.
    """
    p = Path(path)
    lines = _read_text(p).splitlines()
    if not lines or lines[0].strip() != _WPL_HEADER:
        first = lines[0].strip() if lines else ""
        raise RoutingError(f"{p}: header is {first!r}, expected {_WPL_HEADER!r}")
    rows: list[tuple[str, int, int, list[float]]] = []
    home: tuple[float, float, float] | None = None
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.rstrip("\r\n").split("\t")
        if len(fields) != _WPL_FIELDS:
            raise RoutingError(
                f"{p}: line {n} has {len(fields)} tab-separated fields, expected {_WPL_FIELDS}"
            )
        try:
            index, current, frame, command = (int(v) for v in fields[:4])
            values = [float(v) for v in fields[4:11]]
            autocontinue = int(fields[11])
        except ValueError as exc:
            raise RoutingError(f"{p}: line {n}: bad number ({exc})") from exc
        expected = len(rows) + (0 if home is None else 1)
        if index != expected:
            raise RoutingError(f"{p}: line {n}: index {index}, expected {expected}")
        if autocontinue not in (0, 1) or current not in (0, 1):
            raise RoutingError(f"{p}: line {n}: CURRENT_WP and AUTOCONTINUE must be 0 or 1")
        if home is None:
            if command != MAV_CMD_NAV_WAYPOINT or frame != MAV_FRAME_GLOBAL:
                raise RoutingError(
                    f"{p}: line {n}: home (index 0) must be command 16 in frame 0, "
                    f"got command {command} frame {frame}"
                )
            home = (values[5], values[4], values[6])
            continue
        rows.append((f"{p}: line {n} (index {index})", command, frame, values))
    if home is None:
        raise RoutingError(f"{p}: no mission items after the header")
    return _waypoints_from_items(rows, home, p)


# --------------------------------------------------------------------------- simplification


def simplify_lonlat(
    lon: npt.ArrayLike,
    lat: npt.ArrayLike,
    tolerance_m: float,
    *,
    keep: npt.ArrayLike | None = None,
) -> IndexArray:
    """Indices of the vertices a Douglas-Peucker simplification keeps.

    The polyline is projected to an azimuthal equidistant projection (WGS84)
    centred on its bounding box, where distances within tens of kilometres are
    true to better than 0.01 %. Between consecutive kept vertices the vertex
    farthest from the segment joining them is kept while that distance exceeds
    ``tolerance_m``, so every dropped vertex lies within ``tolerance_m`` of the
    segment of the simplified route that replaces it.

    Parameters
    ----------
    lon, lat : array_like of float, shape (n,)
        Polyline vertices, WGS84 degrees, ``n >= 1``.
    tolerance_m : float
        Maximum distance (m, >= 0) of a dropped vertex from the simplified route.
    keep : array_like of int, optional
        Indices that must be kept (checkpoints, turn points); negative indices
        count from the end.

    Returns
    -------
    numpy.ndarray of intp, shape (m,)
        Increasing indices into ``lon``/``lat``, always with ``0`` and ``n - 1``;
        index ``lon``, ``lat`` and the altitudes with it.

    Raises
    ------
    InputError
        Bad coordinates, a negative or non-finite tolerance, or ``keep`` indices
        out of range.
    """
    lo, la = _lonlat(lon, lat, "lon/lat")
    tol = _nonneg(tolerance_m, "tolerance_m")
    n = lo.size
    kept = np.zeros(n, dtype=np.bool_)
    kept[0] = kept[-1] = True
    if keep is not None:
        k = np.asarray(keep).ravel()
        if k.size and (k.dtype.kind not in "iu" or np.any((k < -n) | (k >= n))):
            raise InputError(f"keep: indices must be integers in [-{n}, {n}), got {k.tolist()}")
        kept[k.astype(np.intp)] = True
    if n <= 2:
        return np.flatnonzero(kept).astype(np.intp)
    x, y = _local_metric(lo, la)
    return _douglas_peucker(x, y, tol, kept)


def simplify_xy(x: npt.ArrayLike, y: npt.ArrayLike, tolerance_m: float) -> IndexArray:
    """Douglas-Peucker on a polyline already in metres (a local frame); see :func:`simplify_lonlat`.

    Returns the increasing indices of the kept vertices, with ``0`` and ``n - 1``.
    """
    xs = np.asarray(x, dtype=np.float64).ravel()
    ys = np.asarray(y, dtype=np.float64).ravel()
    if xs.size == 0 or xs.shape != ys.shape or not np.all(np.isfinite(xs) & np.isfinite(ys)):
        raise InputError("x, y: need equal, non-empty arrays of finite numbers")
    tol = _nonneg(tolerance_m, "tolerance_m")
    kept = np.zeros(xs.size, dtype=np.bool_)
    kept[0] = kept[-1] = True
    if xs.size <= 2:
        return np.flatnonzero(kept).astype(np.intp)
    return _douglas_peucker(xs, ys, tol, kept)


def _douglas_peucker(
    x: npt.NDArray[np.float64], y: npt.NDArray[np.float64], tol: float, kept: npt.NDArray[np.bool_]
) -> IndexArray:
    anchors = np.flatnonzero(kept)
    stack = list(zip(anchors[:-1].tolist(), anchors[1:].tolist(), strict=True))
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        d = _segment_distance(x[i + 1 : j], y[i + 1 : j], x[i], y[i], x[j], y[j])
        m = int(np.argmax(d))
        if d[m] > tol:
            mid = i + 1 + m
            kept[mid] = True
            stack.append((i, mid))
            stack.append((mid, j))
    return np.flatnonzero(kept).astype(np.intp)


# --------------------------------------------------------------------------- internals


def _waypoints_from_items(
    rows: list[tuple[str, int, int, list[float]]],
    home: tuple[float, float, float],
    path: Path,
) -> MissionWaypoints:
    """Check the command sequence [takeoff] waypoint+ [RTL] and collect waypoints.

    ``rows`` holds ``(where, command, frame, [p1..p4, lat, lon, alt])`` per item,
    ``where`` naming the item in error messages.
    """
    lon: list[float] = []
    lat: list[float] = []
    alt: list[float] = []
    takeoff: float | None = None
    rtl = False
    for i, (where, command, frame, v) in enumerate(rows):
        if rtl:
            raise RoutingError(f"{where}: item after MAV_CMD_NAV_RETURN_TO_LAUNCH")
        if command == MAV_CMD_NAV_TAKEOFF:
            if i != 0:
                raise RoutingError(f"{where}: MAV_CMD_NAV_TAKEOFF is only allowed first")
            _check_frame(frame, where)
            takeoff = v[6]
        elif command == MAV_CMD_NAV_WAYPOINT:
            _check_frame(frame, where)
            if not all(math.isfinite(c) for c in v[4:7]):
                raise RoutingError(f"{where}: waypoint lat/lon/alt must be finite numbers")
            if not (-90.0 <= v[4] <= 90.0 and -180.0 <= v[5] <= 180.0):
                raise RoutingError(f"{where}: lat {v[4]} / lon {v[5]} out of range")
            lat.append(v[4])
            lon.append(v[5])
            alt.append(v[6])
        elif command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            rtl = True
        else:
            raise RoutingError(f"{where}: command {command} is not supported (16, 20, 22)")
    if not lon:
        raise RoutingError(f"{path}: mission has no MAV_CMD_NAV_WAYPOINT item")
    return MissionWaypoints(
        lon=np.asarray(lon, dtype=np.float64),
        lat=np.asarray(lat, dtype=np.float64),
        alt_m=np.asarray(alt, dtype=np.float64),
        home=home,
        takeoff_alt_m=takeoff,
        return_to_launch=rtl,
    )


def _check_frame(frame: int, where: str) -> None:
    if frame != MAV_FRAME_GLOBAL_RELATIVE_ALT:
        raise RoutingError(
            f"{where}: frame {frame} is not supported (3, MAV_FRAME_GLOBAL_RELATIVE_ALT)"
        )


def _lonlat(lon: npt.ArrayLike, lat: npt.ArrayLike, name: str) -> tuple[FloatArray, FloatArray]:
    lo = np.asarray(lon, dtype=np.float64)
    la = np.asarray(lat, dtype=np.float64)
    if lo.ndim != 1 or lo.shape != la.shape or lo.size == 0:
        raise InputError(
            f"{name}: need two 1-D arrays of equal length >= 1, got {lo.shape}, {la.shape}"
        )
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(la))):
        raise InputError(f"{name}: coordinates must be finite")
    if np.any(np.abs(lo) > 180.0) or np.any(np.abs(la) > 90.0):
        raise InputError(f"{name}: lon must be in [-180, 180] and lat in [-90, 90] degrees")
    return lo, la


def _altitudes(altitude_m: npt.ArrayLike, n: int) -> FloatArray:
    alt = np.asarray(altitude_m, dtype=np.float64)
    if alt.ndim == 0:
        alt = np.full(n, float(alt))
    if alt.shape != (n,):
        raise InputError(f"altitude_m: need a scalar or shape ({n},), got {alt.shape}")
    if not np.all(np.isfinite(alt)):
        raise InputError("altitude_m: altitudes must be finite")
    return alt


def _home(home: Sequence[float]) -> tuple[float, float, float]:
    h = [float(v) for v in home]
    if len(h) not in (2, 3):
        raise InputError(f"home: need (lon, lat) or (lon, lat, alt_m), got {len(h)} values")
    if len(h) == 2:
        h.append(0.0)
    if not all(math.isfinite(v) for v in h) or abs(h[0]) > 180.0 or abs(h[1]) > 90.0:
        raise InputError(f"home: {tuple(h)} is not a valid (lon, lat, alt_m)")
    return h[0], h[1], h[2]


def _firmware(firmware: str) -> int:
    try:
        return _FIRMWARE_TYPE[firmware]
    except KeyError:
        raise InputError(
            f"firmware: {firmware!r} is not one of {', '.join(_FIRMWARE_TYPE)}"
        ) from None


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise InputError(f"{name}: must be a positive finite number, got {value!r}")
    return v


def _nonneg(value: float, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise InputError(f"{name}: must be a finite number >= 0, got {value!r}")
    return v


def _r(v: float) -> float:
    return round(float(v), _LATLON_DECIMALS)


def _ra(v: float) -> float:
    return round(float(v), _ALT_DECIMALS)


def _fmt(v: float, decimals: int) -> str:
    """Fixed-point text, correctly rounded (``format`` rounds, never truncates)."""
    s = f"{float(v):.{decimals}f}"
    return "0." + "0" * decimals if s.startswith("-") and float(s) == 0.0 else s


def _positions(lon: FloatArray, lat: FloatArray) -> list[list[float]]:
    return [[_r(x), _r(y)] for x, y in zip(lon.tolist(), lat.tolist(), strict=True)]


def _json_default(obj: object) -> object:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _expect(obj: dict[str, Any], key: str, value: object, path: Path, where: str = "") -> None:
    if key not in obj:
        raise RoutingError(f"{path}: '{where}{key}' is missing (expected {value!r})")
    if obj[key] != value or isinstance(obj[key], bool):
        raise RoutingError(f"{path}: '{where}{key}' is {obj[key]!r}, expected {value!r}")


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise RoutingError(f"{path}: no such file") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise RoutingError(f"{path}: cannot read mission file ({exc})") from exc


def _write_text(path: Path, text: str) -> Path:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise RoutingError(f"{path}: cannot write mission file ({exc.strerror})") from exc
    return path


def _local_metric(lon: FloatArray, lat: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Project to an azimuthal equidistant plane (m) centred on the bounding box."""
    lon_u = lon[0] + (lon - lon[0] + 180.0) % 360.0 - 180.0  # unwrap across +-180
    lon_c = (float(lon_u.min()) + float(lon_u.max())) / 2.0
    lon_c = (lon_c + 180.0) % 360.0 - 180.0
    lat_c = (float(lat.min()) + float(lat.max())) / 2.0
    aeqd = f"+proj=aeqd +lat_0={lat_c:.10f} +lon_0={lon_c:.10f} +datum=WGS84 +units=m +no_defs"
    xs, ys = warp_transform("EPSG:4326", aeqd, lon.tolist(), lat.tolist())
    return np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)


def _segment_distance(
    px: FloatArray, py: FloatArray, ax: float, ay: float, bx: float, by: float
) -> FloatArray:
    """Distance of points ``p`` from the segment ``a``-``b`` (same units)."""
    vx, vy = bx - ax, by - ay
    vv = vx * vx + vy * vy
    if vv == 0.0:
        t = np.zeros_like(px)
    else:
        t = np.clip(((px - ax) * vx + (py - ay) * vy) / vv, 0.0, 1.0)
    return np.asarray(np.hypot(px - (ax + t * vx), py - (ay + t * vy)), dtype=np.float64)
