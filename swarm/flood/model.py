"""The flood model: shallow water on a raster, rain from Gaussian clouds.

The paper's model is the diffusive-wave approximation (du/dt - div(kappa grad
u) = f with the Manning diffusivity). Its explicit step shrinks with dx^2 and
collapses on ponded flat ground (kappa ~ |grad u|^-1/2). This module solves
the **local-inertial** form instead (Bates et al. 2010; de Almeida et al.
2012): the diffusive wave plus the local acceleration term, with implicit
friction. It has the same steady states and flow regime (Manning friction,
gravity-driven, no advection) and converges to the diffusive wave where
inertia is small, but its explicit step is limited by the gravity-wave CFL
(proportional to dx), needs no slope floor on flat ground, and with the
positivity limiter never produces negative depth. Chosen over an implicit
diffusive-wave step because that needs a nonlinear solve per step (Picard or
Newton with sparse linear algebra), which at these grid sizes costs more than
the inertial steps it saves. The outflow boundary uses normal depth with a
slope floor ``s_min`` (the only place a floor is needed); an overfall
boundary drains the edge cell into dry ground (the Riemann solution).

Outputs on a time grid (90 s by default): depth, velocity (vx, vy) at cell
centres, and the flooded mask (depth above a threshold, 1 cm by default).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InputError
from swarm.flood import _kernels

__all__ = [
    "BOUNDARY_CODES",
    "Cloud",
    "FloodResult",
    "FloodSetup",
    "flood_map",
    "rain_rate",
    "run_flood",
]

#: Boundary kinds per side.
BOUNDARY_CODES = {"closed": 0, "outflow": 1, "overfall": 2}


@dataclass(frozen=True)
class Cloud:
    """A Gaussian rain cloud.

    Attributes
    ----------
    x_m, y_m : float
        Centre at t = 0, metres from the grid's west and north edges.
    spread_m : float
        Standard deviation of the Gaussian, m.
    rate_mm_h : float
        Peak rain rate at the centre, mm/h (>= 0).
    vx_m_s, vy_m_s : float
        Velocity of the centre (east, south), m/s.
    """

    x_m: float
    y_m: float
    spread_m: float
    rate_mm_h: float
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0


@dataclass(frozen=True)
class FloodSetup:
    """Everything one model run needs.

    Attributes
    ----------
    z : ndarray (ny, nx)
        Bed elevation, m. Row 0 is the north edge.
    dx, dy : float
        Cell size east-west and north-south, m.
    manning : ndarray (ny, nx) or float
        Manning coefficient, s m^-1/3 (> 0).
    clouds : tuple of Cloud
    duration_s : float
    output_dt_s : float
        Output interval (the planning step dT), s.
    boundary : dict
        Side ("west", "east", "north", "south") -> "closed", "outflow" (free
        outflow at normal depth: the channel goes on beyond the edge at the
        bed's slope) or "overfall" (a free overfall into dry ground below the
        edge, as a weir or a cliff: critical flow at most, whatever the slope).
    infiltration_mm_h : float
        Constant infiltration capacity, mm/h.
    h0 : ndarray (ny, nx), optional
        Initial depth, m (dry by default).
    s_min : float
        Slope floor of the outflow boundary.
    theta : float
        de Almeida et al. (2012) weighting of the old discharge with its
        neighbours; 1 = the scheme of Bates et al. (2010), the default: with
        0.7 a steep, shallow sheet flow (the tilted-plane test) oscillated at
        the outlet at the default CFL, while 1.0 stayed steady.
    cfl : float
        Fraction of the gravity-wave CFL limit used as the step.
    dt_max_s : float
        Largest step, s (dry start).
    froude_max : float
        When > 0, each face's discharge is limited to this Froude number (the
        local-inertial scheme is unstable for supercritical flow on steep
        terrain; :mod:`swarm.flood._kernels`). 0, the default: no limit.
    flood_threshold_m : float
        Depth above which a cell counts as flooded.
    rain_factor : ndarray (ny, nx), optional
        Multiplier of the clouds' rain per cell (>= 0, finite, the terrain's
        shape): a spatial perturbation of the parametric clouds. None (the
        default) is a factor of one everywhere, bit for bit.
    """

    z: NDArray[np.float64]
    dx: float
    dy: float
    manning: NDArray[np.float64] | float
    clouds: tuple[Cloud, ...]
    duration_s: float = 1800.0
    output_dt_s: float = 90.0
    boundary: dict[str, str] = field(
        default_factory=lambda: {
            "west": "outflow",
            "east": "closed",
            "north": "closed",
            "south": "closed",
        }
    )
    infiltration_mm_h: float = 0.0
    h0: NDArray[np.float64] | None = None
    s_min: float = 1e-3
    theta: float = 1.0
    cfl: float = 0.7
    dt_max_s: float = 10.0
    froude_max: float = 0.0
    flood_threshold_m: float = 0.01
    rain_factor: NDArray[np.float64] | None = None

    def check(self) -> None:
        """Raise :class:`InputError` naming the first impossible value."""
        z = np.asarray(self.z)
        if z.ndim != 2 or z.shape[0] < 3 or z.shape[1] < 3:
            raise InputError(f"grid must be at least 3x3 cells, got {z.shape}")
        if not np.isfinite(z).all():
            raise InputError("terrain has no-data holes (NaN/inf elevations); fill them first")
        for name in (
            "dx",
            "dy",
            "duration_s",
            "output_dt_s",
            "cfl",
            "dt_max_s",
            "flood_threshold_m",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"{name} must be > 0, got {v}")
        if self.output_dt_s > self.duration_s:
            raise InputError(
                f"output_dt_s ({self.output_dt_s}) is longer than duration_s ({self.duration_s})"
            )
        n = np.asarray(self.manning, dtype=float)
        if not (np.isfinite(n).all() and (n > 0).all()):
            raise InputError("manning coefficient must be > 0 everywhere")
        if n.ndim == 2 and n.shape != z.shape:
            raise InputError(f"manning map shape {n.shape} differs from the terrain {z.shape}")
        for c in self.clouds:
            if not (np.isfinite(c.rate_mm_h) and c.rate_mm_h >= 0):
                raise InputError(f"rain rate must be >= 0 mm/h, got {c.rate_mm_h}")
            if not (np.isfinite(c.spread_m) and c.spread_m > 0):
                raise InputError(f"cloud spread must be > 0 m, got {c.spread_m}")
        if not (self.infiltration_mm_h >= 0):
            raise InputError(f"infiltration must be >= 0 mm/h, got {self.infiltration_mm_h}")
        for side in ("west", "east", "north", "south"):
            if self.boundary.get(side, "closed") not in BOUNDARY_CODES:
                raise InputError(
                    f"boundary.{side} must be one of {sorted(BOUNDARY_CODES)}, got {self.boundary[side]!r}"
                )
        unknown = set(self.boundary) - {"west", "east", "north", "south"}
        if unknown:
            raise InputError(f"unknown boundary side(s): {', '.join(sorted(unknown))}")
        if not (np.isfinite(self.froude_max) and self.froude_max >= 0):
            raise InputError(f"froude_max must be >= 0 (0: no limit), got {self.froude_max}")
        if not 0.0 < self.theta <= 1.0:
            raise InputError(f"theta must be in (0, 1], got {self.theta}")
        if self.h0 is not None and (np.asarray(self.h0) < 0).any():
            raise InputError("initial depth h0 must be >= 0")
        if self.rain_factor is not None:
            f = np.asarray(self.rain_factor, dtype=float)
            if f.shape != z.shape:
                raise InputError(f"rain_factor shape {f.shape} differs from the terrain {z.shape}")
            if not (np.isfinite(f).all() and (f >= 0).all()):
                raise InputError("rain_factor must be finite and >= 0 everywhere")


@dataclass(frozen=True)
class FloodResult:
    """Model outputs on the output time grid.

    Attributes
    ----------
    times_s : ndarray (T,)
    depth, vx, vy : ndarray (T, ny, nx)
        Depth (m) and depth-averaged velocity (m/s; vx east, vy south).
    flooded : ndarray (T, ny, nx) of bool
    budget : dict
        Volumes in m^3: ``rain``, ``infiltrated``, ``outflow``,
        ``storage_initial``, ``storage_final``; and ``mass_error``: the
        relative imbalance (rain + initial - infiltrated - outflow - final) /
        (rain + initial).
    steps : int
    wall_s : float
    """

    times_s: NDArray[np.float64]
    depth: NDArray[np.float64]
    vx: NDArray[np.float64]
    vy: NDArray[np.float64]
    flooded: NDArray[np.bool_]
    budget: dict[str, float]
    steps: int
    wall_s: float


def _cloud_rows(clouds: tuple[Cloud, ...]) -> NDArray[np.float64]:
    """(m, 6) kernel rows of the clouds: x0, y0, spread (m), rate (m/s), vx, vy (m/s)."""
    return np.array(
        [
            [c.x_m, c.y_m, c.spread_m, c.rate_mm_h / 1000.0 / 3600.0, c.vx_m_s, c.vy_m_s]
            for c in clouds
        ],
        dtype=np.float64,
    ).reshape(-1, 6)


def _factor(setup: FloodSetup) -> NDArray[np.float64]:
    z = np.asarray(setup.z)
    if setup.rain_factor is None:
        return np.ones(z.shape)
    return np.ascontiguousarray(setup.rain_factor, dtype=np.float64)


def rain_rate(setup: FloodSetup, t_s: float) -> NDArray[np.float64]:
    """The rain rate the model puts on each cell at time ``t_s``, mm/h (validated first).

    The clouds evaluated at the cell centres, times ``rain_factor``: exactly
    what :func:`run_flood` rains in a step whose midpoint is ``t_s``.

    Returns
    -------
    ndarray (ny, nx)
        Rain rate, mm/h.
    """
    setup.check()
    ny, nx = np.asarray(setup.z).shape
    out = np.zeros((ny, nx))
    xc = (np.arange(nx) + 0.5) * float(setup.dx)
    yc = (np.arange(ny) + 0.5) * float(setup.dy)
    _kernels.rain_field(_cloud_rows(setup.clouds), float(t_s), xc, yc, out)
    return out * _factor(setup) * 1000.0 * 3600.0


def run_flood(setup: FloodSetup) -> FloodResult:
    """Run the model (validated first).

    Raises
    ------
    InputError
        Impossible setup values (see :meth:`FloodSetup.check`).
    """
    setup.check()
    z = np.ascontiguousarray(setup.z, dtype=np.float64)
    ny, nx = z.shape
    manning = np.ascontiguousarray(np.broadcast_to(np.asarray(setup.manning, float), z.shape))
    h0 = np.zeros_like(z) if setup.h0 is None else np.ascontiguousarray(setup.h0, dtype=np.float64)
    clouds = _cloud_rows(setup.clouds)
    # outputs every output_dt_s; the run ends at the last full output step
    n_out = int(np.floor(setup.duration_s / setup.output_dt_s + 1e-9))
    times = setup.output_dt_s * np.arange(1, n_out + 1, dtype=np.float64)
    depth = np.zeros((n_out, ny, nx))
    vx = np.zeros((n_out, ny, nx))
    vy = np.zeros((n_out, ny, nx))
    budget = np.zeros(5)
    bc = np.array(
        [
            BOUNDARY_CODES[setup.boundary.get(s, "closed")]
            for s in ("west", "east", "north", "south")
        ],
        dtype=np.int64,
    )
    t0 = time.perf_counter()
    steps = _kernels.simulate(
        z,
        manning,
        h0,
        clouds,
        _factor(setup),
        setup.infiltration_mm_h / 1000.0 / 3600.0,
        float(setup.dx),
        float(setup.dy),
        bc,
        float(setup.s_min),
        float(setup.theta),
        float(setup.cfl),
        float(setup.dt_max_s),
        float(setup.froude_max),
        times,
        depth,
        vx,
        vy,
        budget,
    )
    wall = time.perf_counter() - t0
    rain, infil, outflow, s0, s1 = (float(v) for v in budget)
    total = rain + s0
    err = (rain + s0 - infil - outflow - s1) / total if total > 0 else 0.0
    return FloodResult(
        times_s=times,
        depth=depth,
        vx=vx,
        vy=vy,
        flooded=depth > setup.flood_threshold_m,
        budget={
            "rain": rain,
            "infiltrated": infil,
            "outflow": outflow,
            "storage_initial": s0,
            "storage_final": s1,
            "mass_error": err,
        },
        steps=int(steps),
        wall_s=wall,
    )


def flood_map(
    result: FloodResult, terrain: Any, step: int = -1, *, water_depth_m: float | None = None
) -> Any:
    """The flood at one output step as a :class:`swarm.geodesic.FloodMap`.

    The coverage planner can then route over it. Cells deeper than the
    result's flood threshold are flooded (f). With ``water_depth_m``, cells
    deeper than that are watercourse (w) instead: deep, channelled water the
    planner may treat like permanent water. The map carries the terrain's CRS
    and transform.
    """
    from swarm.geodesic.maps import FloodMap

    if not terrain.crs:
        raise InputError("terrain has no CRS: a flood map needs georeferencing")
    depth = result.depth[step]
    f = result.flooded[step].copy()
    w = np.zeros_like(f)
    if water_depth_m is not None:
        w = depth > water_depth_m
        f &= ~w
    return FloodMap(
        flooded=f,
        water=w,
        nodata=np.zeros_like(f),
        crs=terrain.crs,
        transform=tuple(float(v) for v in terrain.transform),
        cell_size_m=(float(terrain.dx), float(terrain.dy)),
        source=f"flood model, t = {result.times_s[step]:g} s",
        layout="masks",
    )
