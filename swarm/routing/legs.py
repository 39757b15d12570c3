"""A UAV's leg between two drops, flown along the geodesic over the flood estimate.

The coverage paper's idea inside a sensing mission. Between drops a UAV has
a distance budget, ``v (dT - tau)``. Flying the geodesic of the cost map
M = 1 - 0.9 f - 0.3 w instead of the straight line inspects more flooded
ground on the way. Here f is the flooded mask the ground station predicts
at its estimate, w the permanent water.

:func:`plan_leg` solves the Eikonal equation from the leg's end cell. It
backtracks the geodesic from the start, and keeps it when its length fits the
budget. Otherwise it falls back to the straight leg, which always fits,
because the drop planner only picks cells in reach. It reports both legs'
lengths and flooded cells, so a mission can say how much the geodesic
routing added.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import InputError
from swarm.geodesic.cost import build_cost_map
from swarm.geodesic.eikonal import solve_eikonal
from swarm.geodesic.paths import geodesic_path, straight_path
from swarm.routing.coverage import coverage_of

__all__ = ["Leg", "plan_leg"]


@dataclass(frozen=True)
class Leg:
    """The leg flown and the straight one it replaces.

    Attributes
    ----------
    points : ndarray (n, 2)
        (row, col) continuous cell indices of the leg flown, start to end.
    length_m, flooded_cells : float, int
        Its length and the flooded cells under its footprint.
    straight_length_m, straight_flooded_cells : float, int
        The same for the straight leg.
    geodesic : bool
        True when the geodesic was flown (it fitted the budget).
    """

    points: NDArray[np.float64]
    length_m: float
    flooded_cells: int
    straight_length_m: float
    straight_flooded_cells: int
    geodesic: bool


def plan_leg(
    flooded: ArrayLike,
    start: tuple[int, int],
    end: tuple[int, int],
    spacing: tuple[float, float],
    *,
    budget_m: float,
    water: ArrayLike | None = None,
    footprint: int = 1,
) -> Leg:
    """The geodesic leg from ``start`` to ``end`` if it fits ``budget_m``, else the straight one.

    Raises
    ------
    InputError
        A cell outside the map, masks of different shapes, or a negative budget.
    """
    f = np.asarray(flooded, dtype=bool)
    w = np.zeros_like(f) if water is None else np.asarray(water, dtype=bool)
    if f.ndim != 2 or w.shape != f.shape:
        raise InputError(f"flooded and water masks must be 2-D and equal, got {f.shape}, {w.shape}")
    ny, nx = f.shape
    for name, c in (("start", start), ("end", end)):
        if not (0 <= c[0] < ny and 0 <= c[1] < nx):
            raise InputError(f"leg {name} {c} is outside the {ny}x{nx} map")
    if not budget_m >= 0:
        raise InputError(f"budget must be >= 0 m, got {budget_m}")
    cost = build_cost_map(f, w)
    straight = straight_path(start, end, spacing, cost=cost)
    _, s_flooded = coverage_of(straight.points, f, footprint)
    if tuple(start) == tuple(end):
        return Leg(straight.points, 0.0, s_flooded, 0.0, s_flooded, False)
    u = solve_eikonal(cost, np.array([end], dtype=float), spacing=spacing).u[0]
    geo = geodesic_path(u, spacing, start, end, cost=cost)
    _, g_flooded = coverage_of(geo.points, f, footprint)
    if geo.length_m <= budget_m and g_flooded >= s_flooded:
        return Leg(geo.points, geo.length_m, g_flooded, straight.length_m, s_flooded, True)
    return Leg(straight.points, straight.length_m, s_flooded, straight.length_m, s_flooded, False)
