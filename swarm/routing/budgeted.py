"""Budgeted coverage: the most flooded ground within a distance budget.

The paper's aim is "maximum inspected flooded surface with the travelled
distance bounded"; its method fixes K random checkpoints and minimises cost.
This module solves the bounded form directly, as an orienteering problem
over geodesic legs:

maximise  |flooded cells under the closed route|
s.t.      route length (metres flown) <= budget,

where the route starts and ends at the departure cell and visits any subset
of candidate checkpoints (the plan's K checkpoints plus ``n_candidates``
further flooded cells), each leg being the backtracked geodesic of the cost
map. Coverage of a union of legs is not additive, so the objective is kept
exact with a per-cell count of the legs that see it.

Heuristic (deterministic for a seed):

1. greedy insertion by ratio: insert the candidate and position with the most
   new flooded cells per extra metre that still fits the budget;
2. re-order the chosen checkpoints by an exact/heuristic TSP on leg lengths
   (freeing budget) and go back to 1 while it helps;
3. drop-and-refill: try removing each checkpoint and refilling greedily,
   keep any change that covers more within the budget.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InfeasibleError, InputError
from swarm.geodesic.eikonal import solve_eikonal
from swarm.geodesic.paths import GeodesicPath, geodesic_path
from swarm.routing.coverage import CoveragePlan, cell_side_m, coverage_of, sample_checkpoints
from swarm.routing.tsp import solve_tsp

__all__ = ["BudgetedRoute", "plan_budgeted"]


@dataclass(frozen=True)
class BudgetedRoute:
    """A budgeted closed route (indices into ``points``; 0 = depot)."""

    order: NDArray[np.int64]
    points: NDArray[np.int64]
    polyline: NDArray[np.float64] = field(repr=False)
    distance_m: float
    distance_cells: float
    budget_m: float
    covered_flooded: int
    coverage_pct: float
    solve_s: float

    def summary(self) -> dict[str, object]:
        """Plain-JSON figures."""
        return {
            "coverage_pct": round(self.coverage_pct, 4),
            "covered_flooded_cells": self.covered_flooded,
            "distance_m": round(self.distance_m, 1),
            "distance_cells": round(self.distance_cells, 3),
            "budget_m": round(self.budget_m, 1),
            "checkpoints": int(len(self.order) - 1),
            "tour_points": [[int(r), int(c)] for r, c in self.points[self.order]],
            "solve_s": round(self.solve_s, 3),
        }


class _Legs:
    """Lazy cache of geodesic legs, their lengths and flooded-cell sets."""

    def __init__(
        self, u: NDArray[np.float64], points: NDArray[np.int64], plan: CoveragePlan, footprint: int
    ):
        self.u = u
        self.points = points
        self.plan = plan
        self.footprint = footprint
        self._cache: dict[tuple[int, int], tuple[GeodesicPath, frozenset[int]]] = {}
        self.flooded = plan.fmap.flooded

    def get(self, a: int, b: int) -> tuple[GeodesicPath, frozenset[int]]:
        key = (a, b) if a < b else (b, a)
        hit = self._cache.get(key)
        if hit is None:
            lo, hi = key
            path = geodesic_path(
                self.u[lo], self.plan.spacing, self.points[hi], self.points[lo], cost=self.plan.cost
            )
            mask, _ = coverage_of(path.points, self.flooded, self.footprint)
            cells = frozenset(np.flatnonzero((mask & self.flooded).ravel()).tolist())
            hit = (path.reversed(), cells)
            self._cache[key] = hit
        if (a, b) == key:
            return hit
        return hit[0].reversed(), hit[1]

    def length(self, a: int, b: int) -> float:
        return self.get(a, b)[0].length_m


def _covered(tour: list[int], legs: _Legs) -> dict[int, int]:
    count: dict[int, int] = {}
    for k in range(len(tour)):
        a, b = tour[k], tour[(k + 1) % len(tour)]
        if a == b:
            continue
        for c in legs.get(a, b)[1]:
            count[c] = count.get(c, 0) + 1
    return count


def _length(tour: list[int], legs: _Legs) -> float:
    if len(tour) < 2:
        return 0.0
    return sum(legs.length(tour[k], tour[(k + 1) % len(tour)]) for k in range(len(tour)))


def _greedy(tour: list[int], pool: list[int], legs: _Legs, budget: float) -> list[int]:
    tour = list(tour)
    count = _covered(tour, legs)
    length = _length(tour, legs)
    while True:
        best = None
        best_ratio = 0.0
        for c in pool:
            if c in tour:
                continue
            for k in range(len(tour)):
                a, b = tour[k], tour[(k + 1) % len(tour)]
                la, ca = legs.get(a, c)[0].length_m, legs.get(a, c)[1]
                lb, cb = legs.get(c, b)[0].length_m, legs.get(c, b)[1]
                if a == b:
                    lab, cab = 0.0, frozenset[int]()
                else:
                    lab, cab = legs.length(a, b), legs.get(a, b)[1]
                dl = la + lb - lab
                if length + dl > budget:
                    continue
                new = ca | cb
                gain = sum(1 for x in new if count.get(x, 0) == 0)
                gain -= sum(1 for x in cab if count.get(x, 0) == 1 and x not in new)
                ratio = gain / max(dl, 1e-9)
                if gain > 0 and ratio > best_ratio:
                    best_ratio = ratio
                    best = (c, k + 1, dl)
        if best is None:
            return tour
        c, pos, dl = best
        tour.insert(pos, c)
        count = _covered(tour, legs)
        length += dl


def _reorder(tour: list[int], legs: _Legs, seed: int) -> list[int]:
    if len(tour) <= 3:
        return tour
    n = len(tour)
    d = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            d[i, j] = d[j, i] = legs.length(tour[i], tour[j])
    res = solve_tsp(d, start=0, seed=seed)
    return [tour[int(i)] for i in res.tour]


def plan_budgeted(
    plan: CoveragePlan,
    *,
    budget_m: float,
    seed: int = 0,
    footprint: int = 1,
    n_candidates: int = 60,
) -> BudgetedRoute:
    """Maximise flooded coverage within ``budget_m`` metres (see module doc).

    Candidates are the plan's checkpoints plus ``n_candidates`` more random
    flooded cells (seeded).

    Raises
    ------
    InputError
        Budget not positive.
    InfeasibleError
        No candidate can be reached and the route closed within the budget.
    """
    if not (budget_m > 0 and np.isfinite(budget_m)):
        raise InputError(f"budget must be a positive distance, got {budget_m} m")
    t0 = time.perf_counter()
    fmap = plan.fmap
    have = {(int(r), int(c)) for r, c in plan.points}
    n_free = int(np.count_nonzero(fmap.flooded)) - sum(1 for r, c in have if fmap.flooded[r, c])
    extra_n = min(n_candidates, max(n_free, 0))
    extra = (
        sample_checkpoints(fmap, extra_n, seed=seed + 7919, exclude=list(have))
        if extra_n > 0
        else np.zeros((0, 2), dtype=np.int64)
    )
    # candidates the depot cannot reach (walled in by forbidden ground) are dropped
    extra = extra[np.isfinite(plan.fields[0][extra[:, 0], extra[:, 1]])] if len(extra) else extra
    points = np.vstack([plan.points, extra]).astype(np.int64)
    if len(extra):
        res = solve_eikonal(
            plan.cost, extra.astype(np.float64), spacing=plan.spacing, mode=plan.mode
        )
        u = np.concatenate([plan.fields, res.u])
    else:
        u = plan.fields
    legs = _Legs(u, points, plan, footprint)
    pool = list(range(1, len(points)))
    tour = _greedy([0], pool, legs, budget_m)
    if len(tour) == 1:
        raise InfeasibleError(
            f"no checkpoint can be visited and the route closed within {budget_m / 1000:.3g} km"
        )
    best_cov = len(_covered(tour, legs))
    for _ in range(4):
        improved = False
        t2 = _greedy(_reorder(tour, legs, seed), pool, legs, budget_m)
        c2 = len(_covered(t2, legs))
        if c2 > best_cov and _length(t2, legs) <= budget_m:
            tour, best_cov, improved = t2, c2, True
        for drop in list(tour[1:]):
            t3 = [x for x in tour if x != drop]
            t3 = _greedy(_reorder(t3, legs, seed), [p for p in pool if p != drop], legs, budget_m)
            c3 = len(_covered(t3, legs))
            if c3 > best_cov and _length(t3, legs) <= budget_m:
                tour, best_cov, improved = t3, c3, True
        if not improved:
            break
    polys = [legs.get(tour[k], tour[(k + 1) % len(tour)])[0].points for k in range(len(tour))]
    poly = np.concatenate([polys[0]] + [p[1:] for p in polys[1:]])
    _, n_cov = coverage_of(poly, fmap.flooded, footprint)
    dist = _length(tour, legs)
    return BudgetedRoute(
        order=np.asarray(tour, dtype=np.int64),
        points=points,
        polyline=poly,
        distance_m=dist,
        distance_cells=dist / cell_side_m(fmap),
        budget_m=float(budget_m),
        covered_flooded=n_cov,
        coverage_pct=100.0 * n_cov / max(fmap.n_flooded, 1),
        solve_s=time.perf_counter() - t0,
    )
