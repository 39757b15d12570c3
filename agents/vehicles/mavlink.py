"""MAVLink backend: an ArduPilot or PX4 autopilot through pymavlink.

:class:`MavlinkVehicle` speaks MAVLink 2 to one autopilot over any pymavlink
connection string and implements :class:`~agents.vehicles.Vehicle`:

* the **raw mission protocol** (MISSION_COUNT, MISSION_REQUEST_INT /
  MISSION_REQUEST, MISSION_ITEM_INT, MISSION_ACK) is spoken here, not through a
  high-level library, with timeouts, retries and re-requests;
* the autopilot is chosen from its HEARTBEAT (:class:`ArduPilot`, :class:`PX4`
  or :class:`GenericAutopilot`): ArduPilot keeps home in mission item 0, wants
  the AUTO mode and a MISSION_START with no item range; PX4 gets the custom mode
  AUTO.MISSION;
* :meth:`MavlinkVehicle.status` never blocks: it drains what has arrived and
  reports the newest position, mission progress, battery and mode, and whether
  a heartbeat came within ``link_timeout_s`` (by the injected clock);
* :meth:`MavlinkVehicle.release` drops a drifter by servo or actuator;
* MAVLink 2 message signing when a 32-byte key is given.

Global state
------------
Importing this module changes nothing global. pymavlink picks MAVLink 1 or 2
from ``os.environ["MAVLINK20"]`` and keeps its dialect in a module global
(``mavutil.mavlink``, set by ``set_dialect`` and by the ``dialect=`` argument of
``mavlink_connection``); a connection that first hears a MAVLink 2 frame even
sets ``MAVLINK20`` and swaps that global itself. This backend does none of
that: it opens the transport with ``mavutil.mavlink_connection`` (no
``dialect``), then gives the connection its own MAVLink 2 codec of the
``ardupilotmega`` dialect and turns pymavlink's auto-switch off. So this
connection always sends MAVLink 2 (it still parses MAVLink 1) and other
pymavlink users in the process are left alone. ``pymavlink.mavutil`` is only
imported by :meth:`MavlinkVehicle.start`; its own import sets
``MAVLINK_DIALECT=all`` in the environment when unset (pymavlink's behaviour).
"""

from __future__ import annotations

import hashlib
import logging
import math
import numbers
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from agents.vehicles import (
    MissionRejected,
    VehicleError,
    VehicleInfo,
    VehicleLinkError,
    VehicleStatus,
)
from swarm.errors import InputError

__all__ = [
    "PX4",
    "ArduPilot",
    "Autopilot",
    "DropConfig",
    "GenericAutopilot",
    "LocalFrame",
    "MavlinkVehicle",
    "MissionItem",
    "autopilot_for",
    "passphrase_to_key",
    "read_signing_key",
]

log = logging.getLogger(__name__)

M = mavlink2  # constants and enums of the MAVLink 2 ardupilotmega dialect

# WGS84 ellipsoid.
_WGS84_A = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)

_HEARTBEAT_PERIOD_S = 1.0  # our own HEARTBEAT to the autopilot
_DRAIN_LIMIT = 2000  # messages handled by one status() at most
# Telemetry asked for with SET_MESSAGE_INTERVAL: message id -> interval in us.
_STREAMS = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 200_000,  # 5 Hz
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 500_000,  # 2 Hz
    M.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000,  # 1 Hz
}
# Heartbeats of these kinds never come from the vehicle's autopilot.
_NOT_A_VEHICLE = {
    M.MAV_TYPE_GCS,
    M.MAV_TYPE_ONBOARD_CONTROLLER,
    M.MAV_TYPE_GIMBAL,
    M.MAV_TYPE_CAMERA,
    M.MAV_TYPE_ADSB,
}
_MAVLINK2_MAGIC = 0xFD
# PX4's px4_custom_mode.h (not in the ardupilotmega dialect).
_PX4_MAIN_MODE_AUTO = 4
_PX4_SUB_MODE_AUTO_MISSION = 4


def _is_real(value: object) -> bool:
    """A real number (numpy scalars included), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _enum_name(enum: str, value: int) -> str | int:
    """The name of ``value`` in the MAVLink enum ``enum``, or ``value`` if unknown."""
    entry = M.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else value


def _command_name(command: int) -> str:
    """``"DO_SET_MODE"`` for ``MAV_CMD_DO_SET_MODE`` (or ``"MAV_CMD 12345"``)."""
    name = _enum_name("MAV_CMD", command)
    return name.removeprefix("MAV_CMD_") if isinstance(name, str) else f"MAV_CMD {command}"


def _deg_e7(deg: float) -> int:
    """Degrees to the int32 1e-7 degrees of MISSION_ITEM_INT: rounded, never truncated."""
    return round(deg * 1e7)


def passphrase_to_key(passphrase: str) -> bytes:
    """The 32-byte signing key for ``passphrase``: its SHA-256, as MAVProxy's ``signing setup``.

    Parameters
    ----------
    passphrase : str
        Any text; the same on the vehicle (set up with MAVProxy or a GCS) and here.
    """
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def read_signing_key(path: str | Path) -> bytes:
    """Read a MAVLink 2 signing key file: 64 hex digits (whitespace around is ignored).

    Raises
    ------
    InputError
        The file cannot be read or does not hold exactly 32 bytes in hex.
    """
    try:
        text = Path(path).read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"signing key file {str(path)!r}: {exc}") from exc
    try:
        key = bytes.fromhex(text)
    except ValueError as exc:
        raise InputError(f"signing key file {str(path)!r} must hold 64 hex digits") from exc
    if len(key) != 32:
        raise InputError(
            f"signing key file {str(path)!r} holds {len(key)} bytes, a MAVLink 2 key has 32"
        )
    return key


# --------------------------------------------------------------------------- local frame


@dataclass(frozen=True)
class LocalFrame:
    """The map's local frame on the WGS84 ellipsoid.

    ``x_m`` is east and ``y_m`` south of the origin (the map's north-west corner),
    so north is ``-y_m``. Points lie in the plane tangent to the ellipsoid at the
    origin (at ``origin_alt_m``); a latitude/longitude is the foot of the
    ellipsoid normal through the plane point. :meth:`to_global` and
    :meth:`to_local` are exact inverses (to about 1e-9 m).

    Accuracy: distances in the plane exceed distances along the ground by about
    ``s**3 / (3 R**2)`` at a ground distance ``s`` from the origin (R about
    6371 km): 0.2 mm at 3 km, 8 mm at 10 km, 7 cm at 20 km. A map drawn in
    another projection (UTM, ...) differs from this plane by that projection's
    own scale error.

    Parameters
    ----------
    origin_lat, origin_lon : float
        The origin in degrees (WGS84); latitude within +-89.
    origin_alt_m : float
        Ellipsoid height of the tangent plane, m (changes results by about
        ``alt / R``: 1.6e-5 relative at 100 m).
    """

    origin_lat: float
    origin_lon: float
    origin_alt_m: float = 0.0
    _origin: tuple[float, float, float] = field(init=False, repr=False, compare=False)
    _east: tuple[float, float, float] = field(init=False, repr=False, compare=False)
    _north: tuple[float, float, float] = field(init=False, repr=False, compare=False)
    _up: tuple[float, float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("origin_lat", "origin_lon", "origin_alt_m"):
            value = getattr(self, name)
            if not _is_real(value) or not math.isfinite(value):
                raise InputError(f"{name} must be a finite number, got {value!r}")
        if not -89.0 <= self.origin_lat <= 89.0:
            raise InputError(f"origin_lat must be in -89..89 degrees, got {self.origin_lat}")
        if not -180.0 <= self.origin_lon <= 180.0:
            raise InputError(f"origin_lon must be in -180..180 degrees, got {self.origin_lon}")
        lat, lon = math.radians(self.origin_lat), math.radians(self.origin_lon)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        object.__setattr__(self, "_origin", _ecef(lat, lon, self.origin_alt_m))
        object.__setattr__(self, "_east", (-so, co, 0.0))
        object.__setattr__(self, "_north", (-sl * co, -sl * so, cl))
        object.__setattr__(self, "_up", (cl * co, cl * so, sl))

    def to_global(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Latitude and longitude (degrees) of the local point ``(x_m east, y_m south)``."""
        e, n = x_m, -y_m
        p = tuple(
            o + e * ea + n * no
            for o, ea, no in zip(self._origin, self._east, self._north, strict=True)
        )
        lat, lon = _geodetic(p[0], p[1], p[2])
        return math.degrees(lat), math.degrees(lon)

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """The local point ``(x_m east, y_m south)`` of a latitude and longitude in degrees."""
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        foot = _ecef(lat, lon, 0.0)
        normal = (math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat))
        rel = tuple(f - o for f, o in zip(foot, self._origin, strict=True))
        # Where the ellipsoid normal through (lat, lon) meets the tangent plane.
        h = -_dot(self._up, rel) / _dot(self._up, normal)
        d = tuple(r + h * c for r, c in zip(rel, normal, strict=True))
        return _dot(self._east, d), -_dot(self._north, d)


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _ecef(lat: float, lon: float, h: float) -> tuple[float, float, float]:
    """Earth-centred coordinates (m) of a geodetic point (radians, m)."""
    sl = math.sin(lat)
    n = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * sl * sl)
    r = (n + h) * math.cos(lat)
    return r * math.cos(lon), r * math.sin(lon), (n * (1.0 - _WGS84_E2) + h) * sl


def _geodetic(x: float, y: float, z: float) -> tuple[float, float]:
    """Geodetic latitude and longitude (radians) of an Earth-centred point (m)."""
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - _WGS84_E2))
    for _ in range(10):
        sl = math.sin(lat)
        n = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * sl * sl)
        h = p / math.cos(lat) - n
        new = math.atan2(z, p * (1.0 - _WGS84_E2 * n / (n + h)))
        if abs(new - lat) < 1e-15:
            lat = new
            break
        lat = new
    return lat, math.atan2(y, x)


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class DropConfig:
    """How the autopilot releases one drifter.

    Parameters
    ----------
    kind : {"servo", "actuator"}
        ``"servo"``: MAV_CMD_DO_SET_SERVO on output ``servo`` to ``pwm``
        (ArduPilot: the servo function must be "RCPassThru"/unassigned, e.g.
        SERVO9_FUNCTION=0). ``"actuator"``: MAV_CMD_DO_SET_ACTUATOR, setting
        actuator ``actuator`` (1..6) to ``value`` (PX4: a "Peripheral via
        Actuator Set" output).
    servo : int
        Servo output number (1-based), >= 1.
    pwm : int
        Pulse width in microseconds, 500..2500.
    actuator : int
        Actuator 1..6 of MAV_CMD_DO_SET_ACTUATOR (param1..param6).
    value : float
        Actuator setting, -1..1.
    """

    kind: Literal["servo", "actuator"] = "servo"
    servo: int = 9
    pwm: int = 1900
    actuator: int = 1
    value: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("servo", "actuator"):
            raise InputError(f"drop kind must be 'servo' or 'actuator', got {self.kind!r}")
        if isinstance(self.servo, bool) or not isinstance(self.servo, int) or self.servo < 1:
            raise InputError(f"drop servo must be an int >= 1, got {self.servo!r}")
        if (
            isinstance(self.pwm, bool)
            or not isinstance(self.pwm, int)
            or not 500 <= self.pwm <= 2500
        ):
            raise InputError(f"drop pwm must be an int in 500..2500 us, got {self.pwm!r}")
        if (
            isinstance(self.actuator, bool)
            or not isinstance(self.actuator, int)
            or not 1 <= self.actuator <= 6
        ):
            raise InputError(f"drop actuator must be an int in 1..6, got {self.actuator!r}")
        if not (_is_real(self.value) and -1.0 <= self.value <= 1.0):
            raise InputError(f"drop value must be in -1..1, got {self.value!r}")

    def command(self) -> tuple[int, tuple[float, ...]]:
        """The MAV_CMD and its seven parameters."""
        if self.kind == "servo":
            return M.MAV_CMD_DO_SET_SERVO, (float(self.servo), float(self.pwm), 0, 0, 0, 0, 0)
        params = [math.nan] * 6
        params[self.actuator - 1] = float(self.value)
        return M.MAV_CMD_DO_SET_ACTUATOR, (*params, 0.0)


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT as uploaded (``x``/``y`` in 1e-7 degrees, ``z`` in m)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


# --------------------------------------------------------------------------- autopilots


class Autopilot:
    """What differs between autopilots; chosen from HEARTBEAT.autopilot.

    Attributes
    ----------
    name : str
        ``"ardupilot"``, ``"px4"`` or ``"generic"`` (:attr:`VehicleInfo.autopilot`).
    home_item : bool
        Mission item 0 is home and the route starts at seq 1.
    """

    name = "generic"
    home_item = False

    def mode_name(self, heartbeat: Any) -> str:
        """The flight mode in ``heartbeat`` by pymavlink's mode tables."""
        from pymavlink import mavutil

        return str(mavutil.mode_string_v10(heartbeat))

    def mission_mode(self, heartbeat: Any) -> tuple[float, float, float] | None:
        """MAV_CMD_DO_SET_MODE param1..3 that select mission flying; None: no mode change."""
        return None

    def mission_start(self, n_items: int) -> tuple[float, float]:
        """MAV_CMD_MISSION_START param1, param2 (first and last item) for ``n_items`` items."""
        return 0.0, float(n_items - 1)


class GenericAutopilot(Autopilot):
    """Any other MAVLink autopilot: items from seq 0, no mode change, MISSION_START."""


class ArduPilot(Autopilot):
    """ArduPilot: home is item 0, AUTO by its mode number, MISSION_START(0, 0)."""

    name = "ardupilot"
    home_item = True

    def mission_mode(self, heartbeat: Any) -> tuple[float, float, float] | None:
        from pymavlink import mavutil

        modes = mavutil.mode_mapping_byname(heartbeat.type) or {}
        if "AUTO" not in modes:
            raise VehicleError(
                f"ArduPilot vehicle of MAV_TYPE {_enum_name('MAV_TYPE', heartbeat.type)} "
                "has no AUTO mode in pymavlink's mode table"
            )
        return float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(modes["AUTO"]), 0.0

    def mission_start(self, n_items: int) -> tuple[float, float]:
        # ArduCopter denies MISSION_START with a first/last item other than 0, 0.
        return 0.0, 0.0


class PX4(Autopilot):
    """PX4: items from seq 0, custom mode AUTO (main 4) . MISSION (sub 4)."""

    name = "px4"

    def mission_mode(self, heartbeat: Any) -> tuple[float, float, float] | None:
        return (
            float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(_PX4_MAIN_MODE_AUTO),
            float(_PX4_SUB_MODE_AUTO_MISSION),
        )


def autopilot_for(heartbeat: Any) -> Autopilot:
    """The :class:`Autopilot` for a vehicle's HEARTBEAT."""
    if heartbeat.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduPilot()
    if heartbeat.autopilot == M.MAV_AUTOPILOT_PX4:
        return PX4()
    return GenericAutopilot()


# --------------------------------------------------------------------------- the backend


class MavlinkVehicle:
    """A vehicle flown by an ArduPilot or PX4 autopilot over MAVLink 2.

    Parameters
    ----------
    url : str
        A pymavlink connection string: ``udp:0.0.0.0:14550`` or
        ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send to),
        ``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (accept), or a serial
        device ``/dev/ttyACM0`` with an optional baud rate ``/dev/ttyACM0,57600``.
    origin_lat, origin_lon : float
        The map's north-west corner in degrees (WGS84): the local frame's origin.
    origin_alt_m : float
        Ellipsoid height of the local tangent plane, m (see :class:`LocalFrame`).
    drop : DropConfig
        How :meth:`release` drops a drifter.
    signing_key : bytes or None
        A 32-byte MAVLink 2 signing key: outgoing frames are signed and incoming
        frames that are unsigned or signed with another key are dropped.
    heartbeat_timeout_s : float
        How long :meth:`start` waits for the autopilot's first heartbeat, s.
    link_timeout_s : float
        The link counts as lost when no heartbeat came for this long, s (by ``clock``).
    clock : callable
        Monotonic seconds, used to judge heartbeat age (``status().link_ok``).
        Blocking waits on the socket always use :func:`time.monotonic`.
    source_system, source_component : int
        This program's MAVLink address (default 255 / 191, the onboard computer).
    request_timeout_s : float
        How long one command or mission message waits for its answer, s.
    retries : int
        How often an unanswered command or mission message is sent again.

    Notes
    -----
    Not thread-safe: use one instance from one thread. A socket error marks the
    link failed for good; :meth:`close` and :meth:`start` again to reconnect.
    The agent neither arms nor takes off: :meth:`fly_route` uploads the route,
    selects the mission mode and sends MISSION_START, and the autopilot refuses
    (:class:`MissionRejected`) whatever its state does not allow.
    """

    def __init__(
        self,
        url: str,
        *,
        origin_lat: float,
        origin_lon: float,
        origin_alt_m: float = 0.0,
        drop: DropConfig | None = None,
        signing_key: bytes | None = None,
        heartbeat_timeout_s: float = 3.0,
        link_timeout_s: float = 3.0,
        clock: Callable[[], float] = time.monotonic,
        source_system: int = 255,
        source_component: int = M.MAV_COMP_ID_ONBOARD_COMPUTER,
        request_timeout_s: float = 1.0,
        retries: int = 3,
    ) -> None:
        if not isinstance(url, str) or not url.strip():
            raise InputError(f"url must be a pymavlink connection string, got {url!r}")
        if signing_key is not None and (
            not isinstance(signing_key, bytes | bytearray) or len(signing_key) != 32
        ):
            raise InputError("signing_key must be 32 bytes (see read_signing_key)")
        for name, value in (
            ("heartbeat_timeout_s", heartbeat_timeout_s),
            ("link_timeout_s", link_timeout_s),
            ("request_timeout_s", request_timeout_s),
        ):
            if not (_is_real(value) and math.isfinite(value) and value > 0):
                raise InputError(f"{name} must be a positive number of seconds, got {value!r}")
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise InputError(f"retries must be an int >= 0, got {retries!r}")
        for name, value, low in (
            ("source_system", source_system, 1),
            ("source_component", source_component, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= 255:
                raise InputError(f"{name} must be an int in {low}..255, got {value!r}")
        self.url = url
        self.frame = LocalFrame(origin_lat, origin_lon, origin_alt_m)
        self.drop = drop if drop is not None else DropConfig()
        self._signing_key = bytes(signing_key) if signing_key is not None else None
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.link_timeout_s = float(link_timeout_s)
        self._clock = clock
        self.source_system = source_system
        self.source_component = source_component
        self.request_timeout_s = float(request_timeout_s)
        self.retries = retries

        self._conn: Any = None
        self._datagrams = False  # UDP: whole frames per datagram
        self._autopilot: Autopilot = GenericAutopilot()
        self._target_system = 0
        self._target_component = 0
        self._last_heartbeat: Any = None
        self._last_heartbeat_at = -math.inf  # by self._clock
        self._last_sent_heartbeat = -math.inf  # by time.monotonic
        self._link_failure: str | None = None
        self._position: Any = None
        self._home: Any = None
        self._battery = math.nan
        # The current route on the vehicle.
        self._route_len = 0
        self._seq_offset = 0
        self._waypoint = 0
        self._arrived = False
        self.bad_messages = 0
        """Frames dropped as malformed or failing the signature check."""
        self._bad_signatures = 0

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> VehicleInfo:
        """Connect, wait for the autopilot's heartbeat and ask for telemetry.

        Returns
        -------
        VehicleInfo
            ``kind="mavlink"``, the autopilot (``"ardupilot"``, ``"px4"`` or
            ``"generic"``) and its system id.

        Raises
        ------
        VehicleLinkError
            The connection cannot be opened, or no MAVLink 2 heartbeat of an
            autopilot came within ``heartbeat_timeout_s``.
        """
        if self._conn is not None:
            raise VehicleError(f"MavlinkVehicle({self.url!r}) is already started")
        self._link_failure, self._bad_signatures = None, 0
        self._last_heartbeat, self._last_heartbeat_at = None, -math.inf
        self._position = self._home = None
        self._battery = math.nan
        self._route_len, self._waypoint, self._arrived = 0, 0, False
        self._conn = self._open()
        try:
            heartbeat = self._wait_for_autopilot()
        except VehicleLinkError:
            self.close()
            raise
        self._target_system = heartbeat.get_srcSystem()
        self._target_component = heartbeat.get_srcComponent()
        self._autopilot = autopilot_for(heartbeat)
        self._note_heartbeat(heartbeat)
        self._request_streams()
        log.info(
            "MAVLink vehicle on %s: %s, system %d component %d",
            self.url,
            self._autopilot.name,
            self._target_system,
            self._target_component,
        )
        return VehicleInfo(
            kind="mavlink", autopilot=self._autopilot.name, system_id=self._target_system
        )

    def close(self) -> None:
        """Close the connection (idempotent); the autopilot's failsafe decides what it does."""
        conn, self._conn = self._conn, None
        if conn is None:
            return
        try:
            conn.close()
        except OSError as exc:
            log.warning("closing MAVLink connection %s: %s", self.url, exc)

    def __enter__(self) -> MavlinkVehicle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def heartbeat_age_s(self) -> float:
        """Seconds (by ``clock``) since the autopilot's last heartbeat was handled; inf before."""
        return self._clock() - self._last_heartbeat_at

    # ------------------------------------------------------------------ the Vehicle protocol

    def fly_route(self, route: Sequence[tuple[float, float]], alt_m: float) -> None:
        """Upload ``route`` (local x east, y south, m) at ``alt_m`` above home, and fly it.

        Items are MAV_CMD_NAV_WAYPOINT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT; on
        ArduPilot item 0 is home (MAV_FRAME_GLOBAL) and ``route[0]`` is seq 1.
        Then the mission mode is selected (ArduPilot AUTO, PX4 AUTO.MISSION) and
        MAV_CMD_MISSION_START is sent.

        Raises
        ------
        InputError
            An empty route or a coordinate that is not a finite number.
        MissionRejected
            A MISSION_ACK other than accepted (``command="MISSION_ACK"``, result
            the MAV_MISSION_RESULT name), or a refused command (``"DO_SET_MODE"``,
            ``"MISSION_START"``, with the MAV_RESULT name).
        VehicleLinkError
            The link is lost or the autopilot stopped answering.
        """
        points = _check_route(route)
        if not (_is_real(alt_m) and math.isfinite(alt_m)):
            raise InputError(f"alt_m must be a finite number, got {alt_m!r}")
        self._require_link()
        items = self.mission_items(points, float(alt_m))
        self._route_len = 0  # what the vehicle holds is unknown until the upload is accepted
        self._upload(items)
        self._route_len = len(points)
        self._seq_offset = 1 if self._autopilot.home_item else 0
        self._waypoint = 0
        self._arrived = False
        mode = self._autopilot.mission_mode(self._last_heartbeat)
        if mode is not None:
            self._command(M.MAV_CMD_DO_SET_MODE, (*mode, 0, 0, 0, 0))
        first, last = self._autopilot.mission_start(len(items))
        self._command(M.MAV_CMD_MISSION_START, (first, last, 0, 0, 0, 0, 0))

    def status(self) -> VehicleStatus:
        """The newest telemetry, after handling what has arrived (never blocks).

        ``x_m``, ``y_m``, ``alt_m`` and the velocities are nan until the first
        GLOBAL_POSITION_INT, ``battery`` is nan while SYS_STATUS says -1.
        """
        conn = self._require_started()
        for _ in range(_DRAIN_LIMIT):
            if self._poll(conn) is None:
                break
        self._heartbeat_if_due()
        pos = self._position
        if pos is None:
            x = y = alt = vx = vy = math.nan
        else:
            x, y = self.frame.to_local(pos.lat * 1e-7, pos.lon * 1e-7)
            alt = pos.relative_alt * 1e-3
            vx, vy = pos.vy * 0.01, -pos.vx * 0.01  # east, south from north, east
        mode = "UNKNOWN"
        if self._last_heartbeat is not None:
            mode = self._autopilot.mode_name(self._last_heartbeat)
        return VehicleStatus(
            x_m=x,
            y_m=y,
            alt_m=alt,
            vx_mps=vx,
            vy_mps=vy,
            battery=self._battery,
            waypoint=self._route_len if self._arrived else self._waypoint,
            arrived=self._arrived,
            link_ok=self._link_ok(),
            mode=mode,
        )

    def release(self) -> None:
        """Drop one drifter with the configured servo or actuator command.

        Raises
        ------
        MissionRejected
            The autopilot refused the command (``"DO_SET_SERVO"`` or
            ``"DO_SET_ACTUATOR"`` with the MAV_RESULT name).
        VehicleLinkError
            The link is lost or the autopilot did not answer.
        """
        self._require_link()
        command, params = self.drop.command()
        self._command(command, params)

    # ------------------------------------------------------------------ mission items

    def mission_items(
        self, route: Sequence[tuple[float, float]], alt_m: float
    ) -> list[MissionItem]:
        """The MISSION_ITEM_INTs that :meth:`fly_route` uploads for ``route`` (for tests and logs)."""
        items: list[MissionItem] = []
        if self._autopilot.home_item:
            lat, lon, alt = self._home_guess()
            items.append(
                MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                            _deg_e7(lat), _deg_e7(lon), alt)
            )  # fmt: skip
        for x_m, y_m in route:
            lat, lon = self.frame.to_global(x_m, y_m)
            seq = len(items)
            items.append(
                MissionItem(
                    seq=seq,
                    frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    command=M.MAV_CMD_NAV_WAYPOINT,
                    current=1 if seq == (1 if self._autopilot.home_item else 0) else 0,
                    autocontinue=1,
                    param1=0.0,  # hold time, s
                    param2=0.0,  # acceptance radius: the autopilot's default
                    param3=0.0,  # pass through
                    param4=math.nan,  # yaw: the autopilot's heading mode
                    x=_deg_e7(lat),
                    y=_deg_e7(lon),
                    z=alt_m,
                )
            )
        return items

    def _home_guess(self) -> tuple[float, float, float]:
        """Home for ArduPilot's item 0 (ArduPilot keeps its own home and ignores it)."""
        if self._home is not None:
            return (
                self._home.latitude * 1e-7,
                self._home.longitude * 1e-7,
                self._home.altitude * 1e-3,
            )
        if self._position is not None:
            pos = self._position
            return pos.lat * 1e-7, pos.lon * 1e-7, (pos.alt - pos.relative_alt) * 1e-3
        return self.frame.origin_lat, self.frame.origin_lon, self.frame.origin_alt_m

    # ------------------------------------------------------------------ the mission protocol

    def _upload(self, items: Sequence[MissionItem]) -> None:
        """Upload ``items`` with MISSION_COUNT / MISSION_REQUEST(_INT) / MISSION_ITEM_INT / MISSION_ACK."""
        conn = self._require_started()
        count = len(items)

        def send_count() -> None:
            conn.mav.mission_count_send(
                self._target_system, self._target_component, count, M.MAV_MISSION_TYPE_MISSION
            )

        def send_item(seq: int) -> None:
            it = items[seq]
            conn.mav.mission_item_int_send(
                self._target_system, self._target_component, it.seq, it.frame, it.command,
                it.current, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                it.x, it.y, it.z, M.MAV_MISSION_TYPE_MISSION,
            )  # fmt: skip

        def mine(msg: Any) -> bool:
            return (
                msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                and self._from_vehicle(msg)
                and self._to_me(msg)
                and getattr(msg, "mission_type", 0) == M.MAV_MISSION_TYPE_MISSION
            )

        self._send(send_count)
        resend: Callable[[], None] = send_count
        stage = "MISSION_COUNT"
        silent = 0
        last_sent = False
        while True:
            msg = self._wait_for(mine, self.request_timeout_s)
            if msg is None:
                silent += 1
                if silent > self.retries:
                    self._send(self._cancel_upload)
                    raise VehicleLinkError(
                        f"mission upload to {self.url}: no answer to {stage} after "
                        f"{self.retries + 1} tries of {self.request_timeout_s:g} s"
                    )
                log.info("mission upload: no answer to %s, sending it again", stage)
                self._send(resend)
                continue
            silent = 0
            if msg.get_type() == "MISSION_ACK":
                if msg.type == M.MAV_MISSION_ACCEPTED:
                    if last_sent:
                        return
                    # Not for this upload (the last item was never asked for).
                    log.warning("mission upload: early MISSION_ACK accepted ignored")
                    continue
                raise MissionRejected(
                    "MISSION_ACK",
                    _enum_name("MAV_MISSION_RESULT", msg.type),
                    f"{count} items to system {self._target_system} on {self.url}",
                )
            seq = msg.seq
            if not 0 <= seq < count:
                log.warning("mission upload: request for item %d of %d ignored", seq, count)
                continue

            def resend_item(seq: int = seq) -> None:
                send_item(seq)

            self._send(resend_item)
            resend, stage = resend_item, f"MISSION_ITEM_INT {seq}"
            last_sent = last_sent or seq == count - 1

    def _cancel_upload(self) -> None:
        self._conn.mav.mission_ack_send(
            self._target_system,
            self._target_component,
            M.MAV_MISSION_OPERATION_CANCELLED,
            M.MAV_MISSION_TYPE_MISSION,
        )

    # ------------------------------------------------------------------ commands

    def _command(self, command: int, params: Sequence[float]) -> None:
        """Send COMMAND_LONG and wait for its COMMAND_ACK; raise unless accepted."""
        conn = self._require_started()
        name = _command_name(command)
        p = [float(v) for v in params]

        def mine(msg: Any) -> bool:
            return (
                msg.get_type() == "COMMAND_ACK"
                and msg.command == command
                and self._from_vehicle(msg)
                and self._to_me(msg)
            )

        for attempt in range(self.retries + 1):
            self._send(
                conn.mav.command_long_send,
                self._target_system,
                self._target_component,
                command,
                min(attempt, 255),  # confirmation: 0 first, then the retry count
                *p,
            )
            ack = self._wait_for(mine, self.request_timeout_s)
            while ack is not None and ack.result == M.MAV_RESULT_IN_PROGRESS:
                ack = self._wait_for(mine, self.request_timeout_s)
            if ack is None:
                continue
            if ack.result == M.MAV_RESULT_ACCEPTED:
                return
            raise MissionRejected(
                name,
                _enum_name("MAV_RESULT", ack.result),
                f"system {self._target_system} on {self.url}",
            )
        raise VehicleLinkError(
            f"no COMMAND_ACK for {name} from {self.url} after {self.retries + 1} tries "
            f"of {self.request_timeout_s:g} s"
        )

    def _request_streams(self) -> None:
        """Ask for position, mission progress and battery with SET_MESSAGE_INTERVAL.

        Refusals and silence are logged, not raised: many set-ups stream these
        anyway (ArduPilot SRn_* parameters, PX4 MAVLink modes).
        """
        conn = self._require_started()
        cmd = M.MAV_CMD_SET_MESSAGE_INTERVAL
        for msg_id, interval_us in _STREAMS.items():
            self._send(
                conn.mav.command_long_send,
                self._target_system,
                self._target_component,
                cmd,
                0,
                msg_id,
                interval_us,
                0,
                0,
                0,
                0,
                0,
            )
        acks: list[Any] = []

        def mine(msg: Any) -> bool:
            return (
                msg.get_type() == "COMMAND_ACK" and msg.command == cmd and self._from_vehicle(msg)
            )

        while len(acks) < len(_STREAMS):
            ack = self._wait_for(mine, self.request_timeout_s)
            if ack is None:
                break
            acks.append(ack)
        refused = [
            _enum_name("MAV_RESULT", a.result) for a in acks if a.result != M.MAV_RESULT_ACCEPTED
        ]
        if len(acks) < len(_STREAMS) or refused:
            log.warning(
                "%s: SET_MESSAGE_INTERVAL: %d of %d acknowledged, refused: %s",
                self.url,
                len(acks),
                len(_STREAMS),
                refused,
            )

    # ------------------------------------------------------------------ link

    def _open(self) -> Any:
        from pymavlink import mavutil

        device, baud = _split_baud(self.url)
        try:
            conn = mavutil.mavlink_connection(
                device,
                baud=baud,
                source_system=self.source_system,
                source_component=self.source_component,
                retries=0,
            )
        except (OSError, ValueError) as exc:
            raise VehicleLinkError(f"cannot open MAVLink connection {self.url!r}: {exc}") from exc
        self._datagrams = isinstance(conn, mavutil.mavudp)
        # Our own MAVLink 2 codec; no auto-switch (it would set MAVLINK20 and
        # swap pymavlink's global dialect).
        mav = M.MAVLink(conn, srcSystem=self.source_system, srcComponent=self.source_component)
        mav.robust_parsing = True
        conn.mav = mav
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        conn.first_byte = False
        if self._signing_key is not None:
            conn.setup_signing(self._signing_key, sign_outgoing=True, link_id=0)
        return conn

    def _wait_for_autopilot(self) -> Any:
        """The first MAVLink 2 heartbeat of an autopilot, or VehicleLinkError."""
        saw_v1 = False

        def autopilot_heartbeat(msg: Any) -> bool:
            nonlocal saw_v1
            if msg.get_type() != "HEARTBEAT" or msg.autopilot == M.MAV_AUTOPILOT_INVALID:
                return False
            if msg.type in _NOT_A_VEHICLE:
                return False
            if msg.get_msgbuf()[0] != _MAVLINK2_MAGIC:
                saw_v1 = True  # answering our MAVLink 2 heartbeats may switch it
                return False
            return True

        self._heartbeat_if_due()
        heartbeat = self._wait_for(autopilot_heartbeat, self.heartbeat_timeout_s)
        if heartbeat is not None:
            return heartbeat
        reason = (
            f"no heartbeat from an autopilot on {self.url} within {self.heartbeat_timeout_s:g} s"
        )
        if saw_v1:
            reason += (
                "; it speaks MAVLink 1 only, MAVLink 2 is required "
                "(ArduPilot: SERIALn_PROTOCOL=2; PX4: MAV_PROTO_VER=2)"
            )
        if self._bad_signatures:
            reason += f"; {self._bad_signatures} frames failed the signature check (another key?)"
        elif self._signing_key is not None:
            reason += "; signing is on: unsigned frames are dropped"
        if self._link_failure is not None:
            reason += f"; {self._link_failure}"
        raise VehicleLinkError(reason)

    def _link_ok(self) -> bool:
        return (
            self._link_failure is None
            and self._clock() - self._last_heartbeat_at <= self.link_timeout_s
        )

    def _require_started(self) -> Any:
        if self._conn is None:
            raise VehicleError(f"MavlinkVehicle({self.url!r}) is not started (call start())")
        return self._conn

    def _require_link(self) -> None:
        """Handle what has arrived, then raise VehicleLinkError if the link is lost."""
        self.status()
        if self._link_failure is not None:
            raise VehicleLinkError(f"link to {self.url} failed: {self._link_failure}")
        age = self._clock() - self._last_heartbeat_at
        if age > self.link_timeout_s:
            raise VehicleLinkError(
                f"link to {self.url} lost: no heartbeat for {age:.1f} s "
                f"(link_timeout_s={self.link_timeout_s:g})"
            )

    def _send(self, send: Callable[..., object], *args: Any) -> None:
        """``send(*args)``; an OSError marks the link failed and raises VehicleLinkError."""
        try:
            send(*args)
        except OSError as exc:
            self._link_failure = f"send failed: {exc}"
            raise VehicleLinkError(f"link to {self.url} failed: {exc}") from exc

    def _heartbeat_if_due(self) -> None:
        now = time.monotonic()
        if now - self._last_sent_heartbeat < _HEARTBEAT_PERIOD_S or self._conn is None:
            return
        self._last_sent_heartbeat = now
        conn = self._conn
        try:
            conn.mav.heartbeat_send(
                M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
            )
        except OSError as exc:
            self._link_failure = f"send failed: {exc}"
            log.warning("%s: heartbeat not sent: %s", self.url, exc)

    # ------------------------------------------------------------------ receiving

    def _wait_for(self, predicate: Callable[[Any], bool], timeout_s: float) -> Any:
        """Handle messages until one satisfies ``predicate`` (returned) or ``timeout_s`` passes (None)."""
        conn = self._require_started()
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self._poll(conn)
            if msg is not None:
                if predicate(msg):
                    return msg
                continue
            self._heartbeat_if_due()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            conn.select(min(remaining, 0.05))

    def _poll(self, conn: Any) -> Any:
        """Read and handle one message; None when nothing (complete) has arrived."""
        while True:
            try:
                msg = self._recv_datagram(conn) if self._datagrams else conn.recv_msg()
            except OSError as exc:
                if self._link_failure is None:
                    log.warning("%s: receive failed: %s", self.url, exc)
                self._link_failure = f"receive failed: {exc}"
                return None
            except (M.MAVError, struct.error, ValueError, TypeError, IndexError) as exc:
                self.bad_messages += 1
                log.debug("%s: malformed MAVLink data dropped: %s", self.url, exc)
                continue
            if msg is None:
                return None
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.bad_messages += 1
                if "signature" in str(getattr(msg, "reason", "")).lower():
                    self._bad_signatures += 1
                continue
            if kind.startswith("UNKNOWN_"):
                continue
            self._handle(msg)
            return msg

    def _recv_datagram(self, conn: Any) -> Any:
        """The next message over UDP, where every datagram holds whole frames.

        pymavlink parses UDP as a byte stream: a frame cut short (or a corrupt
        length byte) would swallow the frames of the following datagrams. Here
        an incomplete frame left over from one datagram is dropped when the next
        one arrives.
        """
        mav = conn.mav
        while True:
            msg = mav.parse_char(b"")  # a further frame of the last datagram
            if msg is not None:
                break
            data = conn.recv()
            if not data:
                return None
            if mav.buf_len() > 0:
                self.bad_messages += 1
                mav.buf, mav.buf_index = bytearray(), 0
                mav.expected_length = M.HEADER_LEN_V1 + 2
            msg = mav.parse_char(data)
            if msg is not None:
                break
        conn.post_message(msg)
        return msg

    def _from_vehicle(self, msg: Any) -> bool:
        return bool(
            msg.get_srcSystem() == self._target_system
            and msg.get_srcComponent() == self._target_component
        )

    def _to_me(self, msg: Any) -> bool:
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return system in (0, self.source_system) and component in (0, self.source_component)

    def _note_heartbeat(self, msg: Any) -> None:
        self._last_heartbeat = msg
        self._last_heartbeat_at = self._clock()

    def _handle(self, msg: Any) -> None:
        """Keep the newest telemetry of the vehicle."""
        if self._target_system == 0 or not self._from_vehicle(msg):
            return
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self._note_heartbeat(msg)
        elif kind == "GLOBAL_POSITION_INT":
            self._position = msg
        elif kind == "HOME_POSITION":
            self._home = msg
        elif kind == "SYS_STATUS":
            remaining = msg.battery_remaining
            self._battery = math.nan if remaining < 0 else min(remaining, 100) / 100.0
        elif kind == "MISSION_CURRENT" and self._route_len:
            index = msg.seq - self._seq_offset
            self._waypoint = min(max(index, 0), self._route_len)
            if getattr(msg, "mission_state", 0) == M.MISSION_STATE_COMPLETE:
                self._arrived = True
        elif kind == "MISSION_ITEM_REACHED" and self._route_len:
            if msg.seq == self._route_len - 1 + self._seq_offset:
                self._arrived = True


def _check_route(route: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    points: list[tuple[float, float]] = []
    for i, point in enumerate(route):
        try:
            x, y = point
        except (TypeError, ValueError) as exc:
            raise InputError(f"route[{i}] must be an (x_m, y_m) pair, got {point!r}") from exc
        if not all(_is_real(v) and math.isfinite(v) for v in (x, y)):
            raise InputError(f"route[{i}] must hold finite numbers, got {point!r}")
        points.append((float(x), float(y)))
    if not points:
        raise InputError("route must hold at least one point")
    return points


def _split_baud(url: str) -> tuple[str, int]:
    """``"/dev/ttyACM0,57600"`` -> ``("/dev/ttyACM0", 57600)``; other strings keep pymavlink's baud."""
    device, sep, baud = url.rpartition(",")
    if sep and ":" not in url.split(",")[0] and baud.isdigit():
        return device, int(baud)
    return url, 115200
