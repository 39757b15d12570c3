"""Flood scenarios as TOML files, and their uncertain parameters.

A scenario names the terrain, the rain clouds, friction, boundaries, the
time grid and the priors of the uncertain parameters. Bundled ones:
``canyon`` (the PCE paper's setting) and ``bigtujunga`` (a 200 x 200 crop of
the SRTM Big Tujunga DEM, 30 m). A user scenario is a file with the same keys::

    name = "canyon"
    duration_s = 1800          # simulated time, s
    output_dt_s = 90           # output / planning step dT, s
    sensing_start_s = 0        # flood time of the first drop (when the flood exists), s
    froude_max = 0             # limit each face's flow to this Froude number (0: none)
    infiltration_mm_h = 0.0

    [terrain]                  # kind = "canyon" | "dem"
    kind = "canyon"
    nx = 50
    ny = 50
    length_x_m = 2000.0
    length_y_m = 1500.0
    # kind = "dem": path = "dem.tif" (relative to this file, or "bundled:bigtujunga"),
    #               window = [row0, row1, col0, col1] or bbox = [west, south, east, north]
    #               (lon/lat degrees), step = 1; a geographic DEM (EPSG:4326) is warped
    #               onto the UTM zone of its centre (clouds and zones are on that grid)

    [[clouds]]                 # one or more Gaussian clouds
    x_m = 1000.0               # metres from the west edge
    y_m = 750.0                # metres from the north edge
    spread_m = 300.0
    rate_mm_h = 290.0
    # vx_m_s = 0.0, vy_m_s = 0.0 (a moving cloud)

    [manning]
    default = 0.03
    # zones = [{ rows = [0, 10], cols = [0, 50], value = 0.05 }]

    [boundary]                 # "closed" | "outflow" | "overfall" per side
    west = "outflow"

    [priors]                   # Gaussian; std may be given as std_rel
    rain_rate = { mean = 290.0, std_rel = 0.15, unit = "mm/h" }
    cloud_x = { mean = 1000.0, std_rel = 0.15, unit = "m" }
    cloud_y = { mean = 750.0, std_rel = 0.15, unit = "m" }
    manning = { mean = 0.03, std_rel = 0.15, unit = "s m^-1/3" }

Uncertain parameters a prior may name: ``rain_rate`` (peak rate of the first
cloud), ``cloud_x``/``cloud_y`` (its centre), ``spread`` (its spread),
``manning`` (the default Manning coefficient; zones keep their values) and
``infiltration``.

A prior's ``unit`` is checked against its parameter (:data:`PARAMETER_UNITS`):
the model's own unit (mm/h, m, s m^-1/3; also when ``unit`` is left out), or
another spelling of a unit of the same kind, which is **converted**: its
``mean`` and ``std`` are multiplied by the exact factor to the model's unit
(``rain_rate = { mean = 8.05e-5, unit = "m/s" }`` is 289.8 mm/h), because the
model, the PCE database and the estimates all read the parameter in the
model's unit; a prior kept in m/s would be a rain rate 3.6 million times too
small. Any other unit is refused in one line naming the parameter, the unit
and the accepted ones (``furlongs/fortnight`` is not a rain rate).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from swarm.errors import InputError
from swarm.flood.model import Cloud, FloodSetup
from swarm.flood.terrain import Terrain, canyon, load_dem

__all__ = [
    "PARAMETERS",
    "PARAMETER_UNITS",
    "PriorSpec",
    "Scenario",
    "bundled_scenarios",
    "load_scenario",
]

#: Uncertain parameters a scenario may put priors on.
PARAMETERS = ("rain_rate", "cloud_x", "cloud_y", "spread", "manning", "infiltration")

_RATE = {"mm/h": 1.0, "mm h^-1": 1.0, "mm h-1": 1.0, "mm/hr": 1.0, "cm/h": 10.0,
         "in/h": 25.4, "mm/s": 3600.0, "m/s": 3.6e6, "m s^-1": 3.6e6}  # fmt: skip
_LENGTH = {"m": 1.0, "km": 1000.0}
_MANNING = {"s m^-1/3": 1.0, "s m^(-1/3)": 1.0, "s/m^(1/3)": 1.0, "s/m^1/3": 1.0}
#: Per parameter: its unit in the model, what kind of quantity it is, and the unit
#: spellings a prior may use with the factor to the model's unit (value x factor).
PARAMETER_UNITS: dict[str, tuple[str, str, dict[str, float]]] = {
    "rain_rate": ("mm/h", "a rain rate", _RATE),
    "cloud_x": ("m", "a length", _LENGTH),
    "cloud_y": ("m", "a length", _LENGTH),
    "spread": ("m", "a length", _LENGTH),
    "manning": ("s m^-1/3", "a Manning coefficient", _MANNING),
    "infiltration": ("mm/h", "an infiltration rate", _RATE),
}

_TOP = {
    "name",
    "duration_s",
    "output_dt_s",
    "infiltration_mm_h",
    "terrain",
    "clouds",
    "manning",
    "boundary",
    "priors",
    "flood_threshold_m",
    "sensing_start_s",
    "froude_max",
}
_TERRAIN = {"kind", "nx", "ny", "length_x_m", "length_y_m", "path", "window", "bbox", "step"}
_CLOUD = {"x_m", "y_m", "spread_m", "rate_mm_h", "vx_m_s", "vy_m_s"}
_PRIOR = {"mean", "std", "std_rel", "unit"}


@dataclass(frozen=True)
class PriorSpec:
    """Gaussian prior of one uncertain parameter (physical units)."""

    name: str
    mean: float
    std: float
    unit: str


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario; :meth:`setup` makes a model run's input.

    ``rain_factor`` (ny, nx), optional: a multiplier of the clouds' rain per
    cell that :meth:`setup` passes on (:class:`~swarm.flood.model.FloodSetup`);
    not a TOML key, set it with :func:`dataclasses.replace`.
    """

    name: str
    terrain: Terrain
    clouds: tuple[Cloud, ...]
    manning: np.ndarray
    duration_s: float
    output_dt_s: float
    infiltration_mm_h: float
    boundary: dict[str, str]
    priors: tuple[PriorSpec, ...] = field(default=())
    flood_threshold_m: float = 0.01
    manning_default: float = 0.03
    sensing_start_s: float = 0.0
    #: the model's Froude limit (:class:`~swarm.flood.model.FloodSetup`); 0: none
    froude_max: float = 0.0

    @property
    def sensing_first_step(self) -> int:
        """Output step whose reads the first planning step makes (``sensing_start_s / dT``).

        Planning step 0 covers flood time ``(sensing_start_s, sensing_start_s + dT]``.
        """
        return round(self.sensing_start_s / self.output_dt_s)

    rain_factor: np.ndarray | None = None

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the uncertain parameters, in prior order."""
        return tuple(p.name for p in self.priors)

    def setup(self, values: dict[str, float] | None = None) -> FloodSetup:
        """The model input with the uncertain parameters set to ``values``.

        Parameters missing from ``values`` keep the scenario's nominal values.
        """
        clouds = list(self.clouds)
        manning = self.manning
        infil = self.infiltration_mm_h
        for name, v in (values or {}).items():
            if name not in PARAMETERS:
                raise InputError(f"unknown parameter {name!r}; known: {', '.join(PARAMETERS)}")
            if name in ("rain_rate", "cloud_x", "cloud_y", "spread") and not clouds:
                raise InputError(f"parameter {name!r} needs at least one cloud")
            c0 = clouds[0] if clouds else None
            if name == "rain_rate" and c0 is not None:
                clouds[0] = replace(c0, rate_mm_h=max(float(v), 0.0))
            elif name == "cloud_x" and c0 is not None:
                clouds[0] = replace(c0, x_m=float(v))
            elif name == "cloud_y" and c0 is not None:
                clouds[0] = replace(c0, y_m=float(v))
            elif name == "spread" and c0 is not None:
                clouds[0] = replace(c0, spread_m=float(v))
            elif name == "manning":
                if not v > 0:
                    raise InputError(f"manning must be > 0, got {v}")
                manning = np.where(self.manning == self.manning_default, float(v), self.manning)
            elif name == "infiltration":
                infil = max(float(v), 0.0)
        return FloodSetup(
            z=self.terrain.z,
            dx=self.terrain.dx,
            dy=self.terrain.dy,
            manning=manning,
            clouds=tuple(clouds),
            duration_s=self.duration_s,
            output_dt_s=self.output_dt_s,
            boundary=dict(self.boundary),
            infiltration_mm_h=infil,
            flood_threshold_m=self.flood_threshold_m,
            rain_factor=self.rain_factor,
            froude_max=self.froude_max,
        )


def _keys(d: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise InputError(
            f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}"
        )


def _num(d: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in d:
        if default is None:
            raise InputError(f"{where}: missing {key}")
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise InputError(f"{where}.{key} must be a number, got {v!r}")
    return float(v)


def _unit(name: str, given: Any, where: str) -> tuple[str, float]:
    """The model's unit of parameter ``name`` and the factor from the prior's ``given`` unit."""
    unit, kind, accepted = PARAMETER_UNITS[name]
    if given is None:
        return unit, 1.0
    if not isinstance(given, str):
        raise InputError(f"{where}.unit must be a string such as {unit!r}, got {given!r}")
    spelled = " ".join(given.split())
    if spelled not in accepted:
        raise InputError(
            f"{where}.unit: {given!r} is not {kind} for {name}; accepted: "
            f"{', '.join(accepted)} (converted to {unit})"
        )
    return unit, accepted[spelled]


def _terrain(t: dict[str, Any], base: Path | None) -> Terrain:
    _keys(t, _TERRAIN, "terrain")
    kind = t.get("kind", "canyon")
    if kind == "canyon":
        nx, ny = int(_num(t, "nx", "terrain", 50)), int(_num(t, "ny", "terrain", 50))
        if nx < 3 or ny < 3:
            raise InputError(f"terrain: grid must be at least 3x3 cells, got {ny}x{nx}")
        return canyon(
            nx,
            ny,
            length_x_m=_num(t, "length_x_m", "terrain", 2000.0),
            length_y_m=_num(t, "length_y_m", "terrain", 1500.0),
        )
    if kind == "dem":
        if "path" not in t:
            raise InputError("terrain: kind = 'dem' needs a path")
        path = str(t["path"])
        if path.startswith("bundled:"):
            p = Path(str(resources.files("swarm") / "data" / f"{path.split(':', 1)[1]}.tif"))
        else:
            p = Path(path) if base is None or Path(path).is_absolute() else base / path
        window = t.get("window")
        if window is not None and (not isinstance(window, list) or len(window) != 4):
            raise InputError("terrain.window must be [row0, row1, col0, col1]")
        bbox = _bbox(t)
        if window is not None and bbox is not None:
            raise InputError("terrain: give window (rows/cols) or bbox (lon/lat), not both")
        step = int(_num(t, "step", "terrain", 1))
        if step < 1:
            raise InputError(f"terrain.step must be >= 1, got {step}")
        ter = load_dem(
            p,
            window=tuple(int(v) for v in window) if window else None,  # type: ignore[arg-type]
            step=step,
            bbox=bbox,
        )
        if ter.shape[0] < 3 or ter.shape[1] < 3:
            raise InputError(f"terrain: grid must be at least 3x3 cells, got {ter.shape}")
        return ter
    raise InputError(f"terrain.kind must be 'canyon' or 'dem', got {kind!r}")


def _bbox(t: dict[str, Any]) -> Any:
    """``terrain.bbox`` as a :class:`~swarm.geodesic.places.BBox`, or None."""
    if "bbox" not in t:
        return None
    from swarm.geodesic.places import BBox

    return BBox.of(t["bbox"], "terrain.bbox")


def parse_scenario(data: dict[str, Any], *, base: Path | None = None, source: str = "") -> Scenario:
    """Validate a scenario mapping (as read from TOML)."""
    where = source or "scenario"
    _keys(data, _TOP, where)
    terrain = _terrain(dict(data.get("terrain", {})), base)
    clouds = []
    for k, c in enumerate(data.get("clouds", [])):
        w = f"clouds[{k}]"
        _keys(c, _CLOUD, w)
        rate = _num(c, "rate_mm_h", w)
        if rate < 0:
            raise InputError(f"{w}.rate_mm_h must be >= 0 (rain cannot be negative), got {rate}")
        spread = _num(c, "spread_m", w)
        if spread <= 0:
            raise InputError(f"{w}.spread_m must be > 0, got {spread}")
        clouds.append(
            Cloud(
                x_m=_num(c, "x_m", w),
                y_m=_num(c, "y_m", w),
                spread_m=spread,
                rate_mm_h=rate,
                vx_m_s=_num(c, "vx_m_s", w, 0.0),
                vy_m_s=_num(c, "vy_m_s", w, 0.0),
            )
        )
    man = dict(data.get("manning", {}))
    _keys(man, {"default", "zones"}, "manning")
    n0 = _num(man, "default", "manning", 0.03)
    if n0 <= 0:
        raise InputError(f"manning.default must be > 0, got {n0}")
    manning = np.full(terrain.shape, n0)
    for k, zone in enumerate(man.get("zones", [])):
        w = f"manning.zones[{k}]"
        _keys(zone, {"rows", "cols", "value"}, w)
        v = _num(zone, "value", w)
        if v <= 0:
            raise InputError(f"{w}.value must be > 0, got {v}")
        (r0, r1), (c0, c1) = (
            zone.get("rows", [0, terrain.shape[0]]),
            zone.get("cols", [0, terrain.shape[1]]),
        )
        manning[int(r0) : int(r1), int(c0) : int(c1)] = v
    boundary = {"west": "closed", "east": "closed", "north": "closed", "south": "closed"}
    b = dict(data.get("boundary", {}))
    _keys(b, set(boundary), "boundary")
    boundary.update({k: str(v) for k, v in b.items()})
    priors = []
    for name, spec in dict(data.get("priors", {})).items():
        w = f"priors.{name}"
        if name not in PARAMETERS:
            raise InputError(f"{w}: unknown parameter; known: {', '.join(PARAMETERS)}")
        _keys(spec, _PRIOR, w)
        mean = _num(spec, "mean", w)
        if "std" in spec:
            std = _num(spec, "std", w)
        elif "std_rel" in spec:
            std = abs(mean) * _num(spec, "std_rel", w)
        else:
            raise InputError(f"{w}: needs std or std_rel")
        if not std > 0:
            raise InputError(f"{w}: std must be > 0, got {std}")
        unit, factor = _unit(name, spec.get("unit"), f"scenario {source}: {w}" if source else w)
        priors.append(PriorSpec(name, mean * factor, std * factor, unit))
    duration = _num(data, "duration_s", where, 1800.0)
    out_dt = _num(data, "output_dt_s", where, 90.0)
    sc = Scenario(
        name=str(data.get("name", Path(source).stem if source else "scenario")),
        terrain=terrain,
        clouds=tuple(clouds),
        manning=manning,
        duration_s=duration,
        output_dt_s=out_dt,
        infiltration_mm_h=_num(data, "infiltration_mm_h", where, 0.0),
        boundary=boundary,
        priors=tuple(priors),
        flood_threshold_m=_num(data, "flood_threshold_m", where, 0.01),
        manning_default=n0,
        sensing_start_s=_num(data, "sensing_start_s", where, 0.0),
        froude_max=_num(data, "froude_max", where, 0.0),
    )
    sc.setup().check()
    n_start = sc.sensing_start_s / out_dt
    if not (0 <= sc.sensing_start_s < duration and abs(n_start - round(n_start)) < 1e-9):
        raise InputError(
            f"{where}.sensing_start_s must be a multiple of output_dt_s ({out_dt:g} s) in "
            f"[0, duration_s), got {sc.sensing_start_s:g}"
        )
    return sc


def bundled_scenarios() -> dict[str, Path]:
    """Name -> path of the scenarios shipped with the package."""
    d = resources.files("swarm") / "data" / "scenarios"
    return {Path(str(p)).stem: Path(str(p)) for p in d.iterdir() if str(p).endswith(".toml")}


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A bundled scenario by name (``canyon``, ``bigtujunga``, ``bigtujunga-catchment``) or a
    TOML file.

    Raises
    ------
    InputError
        Unknown scenario, unreadable or invalid TOML, unknown keys, impossible values.
    """
    bundled = bundled_scenarios()
    key = str(name_or_path)
    path = bundled[key] if key in bundled else Path(key)
    if not path.is_file():
        raise InputError(
            f"unknown scenario {key!r}: not a bundled one ({', '.join(sorted(bundled))}) nor a file"
        )
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"cannot read scenario {path}: {exc}") from None
    return parse_scenario(data, base=path.parent, source=str(path))
