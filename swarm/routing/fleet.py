"""Several UAVs from one depot: min-max split of the checkpoints.

The checkpoints of a :class:`~swarm.routing.coverage.CoveragePlan` are split
into ``n_uavs`` closed tours from the departure cell that minimise the
longest tour's geodesic cost (:func:`swarm.routing.vrp.solve_minmax_tours`);
each tour's legs are the same backtracked geodesics as the single route.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InputError
from swarm.routing.coverage import CoveragePlan, geodesic_legs, route_from_tour
from swarm.routing.tsp import TourResult
from swarm.routing.vrp import solve_minmax_tours

__all__ = ["FleetPlan", "plan_fleet"]


@dataclass(frozen=True)
class FleetPlan:
    """Per-UAV routes of a min-max split (UAV ``i`` flies ``polylines[i]``)."""

    tours: list[NDArray[np.int64]]
    polylines: list[NDArray[np.float64]] = field(repr=False)
    distances_m: list[float]
    coverage_pct: list[float]
    union_coverage_pct: float
    makespan_m: float
    total_m: float
    lower_bound_cost: float
    makespan_cost: float

    def summary(self) -> dict[str, object]:
        """Plain-JSON figures."""
        return {
            "n": len(self.tours),
            "tours": [[int(v) for v in t] for t in self.tours],
            "distance_m": [round(d, 1) for d in self.distances_m],
            "coverage_pct": [round(c, 4) for c in self.coverage_pct],
            "union_coverage_pct": round(self.union_coverage_pct, 4),
            "idle_uavs": [i + 1 for i, tr in enumerate(self.tours) if len(tr) < 2],
            "makespan_m": round(self.makespan_m, 1),
            "total_m": round(self.total_m, 1),
            "makespan_cost": round(self.makespan_cost, 3),
            "lower_bound_cost": round(self.lower_bound_cost, 3),
        }


def plan_fleet(plan: CoveragePlan, *, n_uavs: int, seed: int = 0, footprint: int = 1) -> FleetPlan:
    """Split the plan's checkpoints over ``n_uavs`` closed geodesic tours."""
    if n_uavs < 1:
        raise InputError(f"number of UAVs must be >= 1, got {n_uavs}")
    res = solve_minmax_tours(plan.geodesic_matrix, n_uavs, depot=0, seed=seed)
    fmap = plan.fmap
    polys, dists, covs = [], [], []
    union = np.zeros(fmap.shape, dtype=bool)
    for tour in res.tours:
        t = np.asarray(tour, dtype=np.int64)
        if len(t) < 2:
            polys.append(plan.points[:1].astype(np.float64))
            dists.append(0.0)
            covs.append(0.0)
            continue
        legs = geodesic_legs(plan.fields, plan.points, t, plan.spacing, plan.cost)
        fake = TourResult(t, 0.0, False, 0.0, float("inf"), "split", 0.0, 0)
        r = route_from_tour("continuous", fake, legs, fmap, footprint)
        polys.append(r.polyline)
        dists.append(r.distance_m)
        covs.append(r.coverage_pct)
        union |= r.covered
    n_f = max(fmap.n_flooded, 1)
    lb = float(getattr(res, "lower_bound", float("nan")))
    return FleetPlan(
        tours=[np.asarray(t, dtype=np.int64) for t in res.tours],
        polylines=polys,
        distances_m=dists,
        coverage_pct=covs,
        union_coverage_pct=100.0 * int(np.count_nonzero(union & fmap.flooded)) / n_f,
        makespan_m=max(dists),
        total_m=float(sum(dists)),
        lower_bound_cost=lb,
        makespan_cost=float(res.makespan),
    )
