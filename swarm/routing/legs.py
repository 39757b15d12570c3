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

:func:`extend_leg` spends what is left of a budget (budgeted coverage): it
inserts flooded checkpoints into the leg, one at a time, each the one that
adds the most flooded cells not yet inspected while the whole leg still fits.
Every piece is a geodesic (one Eikonal solve per candidate, all candidates
of a round at once). A UAV uses it between drops when it has spare time, and
after its last drop for the coverage tour home.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import GeodesicError, InputError
from swarm.geodesic.cost import build_cost_map
from swarm.geodesic.eikonal import solve_eikonal
from swarm.geodesic.paths import geodesic_path, straight_path
from swarm.routing.coverage import coverage_of

__all__ = ["Leg", "extend_leg", "plan_leg"]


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
    via : tuple of (row, col)
        Checkpoints :func:`extend_leg` inserted, in flying order (empty: none).
    """

    points: NDArray[np.float64]
    length_m: float
    flooded_cells: int
    straight_length_m: float
    straight_flooded_cells: int
    geodesic: bool
    via: tuple[tuple[int, int], ...] = ()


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


def extend_leg(
    flooded: ArrayLike,
    start: tuple[int, int],
    end: tuple[int, int],
    spacing: tuple[float, float],
    *,
    budget_m: float,
    water: ArrayLike | None = None,
    footprint: int = 1,
    max_via: int = 3,
    n_candidates: int = 24,
    seed: int = 0,
) -> Leg:
    """The leg of :func:`plan_leg`, extended through flooded checkpoints within ``budget_m``.

    Each round takes up to ``n_candidates`` flooded cells not yet under the
    leg's footprint whose detour fits the budget by straight-line distance (a
    lower bound of the geodesic one), the cheapest detours first (ties broken
    by ``seed``). It routes the detour through each by geodesics and keeps the
    one that inspects the most new flooded cells, if any; at most ``max_via``
    rounds. The result never inspects fewer flooded cells than the plain leg
    and never exceeds ``budget_m``, unless the plain leg itself does not fit;
    that one is returned unchanged.

    Raises
    ------
    InputError
        As :func:`plan_leg`, or ``max_via`` / ``n_candidates`` < 0.
    """
    if max_via < 0 or n_candidates < 0:
        raise InputError(f"max_via and n_candidates must be >= 0, got {max_via}, {n_candidates}")
    base = plan_leg(flooded, start, end, spacing, budget_m=budget_m, water=water,
                    footprint=footprint)  # fmt: skip
    if base.length_m > budget_m or max_via == 0 or n_candidates == 0:
        return base
    f = np.asarray(flooded, dtype=bool)
    w = np.zeros_like(f) if water is None else np.asarray(water, dtype=bool)
    cost = build_cost_map(f, w)
    h = (float(spacing[0]), float(spacing[1]))
    tie = np.random.default_rng(seed).random(f.shape)
    stops: list[tuple[int, int]] = [(int(start[0]), int(start[1])), (int(end[0]), int(end[1]))]
    pieces: list[NDArray[np.float64]] = [base.points]
    lengths: list[float] = [base.length_m]
    n_seen = base.flooded_cells
    to_stop: dict[tuple[int, int], NDArray[np.float64]] = {}  # field of each stop, as a source

    def field_of(stop: tuple[int, int]) -> NDArray[np.float64]:
        if stop not in to_stop:
            to_stop[stop] = solve_eikonal(cost, np.array([stop], dtype=float), spacing=h).u[0]
        return to_stop[stop]

    for _ in range(max_via):
        total = sum(lengths)
        seen, _ = coverage_of(_join(pieces), f, footprint)
        rr, cc = np.nonzero(f & ~seen)
        if rr.size == 0 or budget_m - total <= 0.5 * min(h):
            break
        # cheapest segment for each cell, by straight lines (a lower bound of the geodesics)
        st = np.array(stops, dtype=float)
        da = np.hypot(
            (cc[:, None] - st[None, :-1, 1]) * h[0], (rr[:, None] - st[None, :-1, 0]) * h[1]
        )
        db = np.hypot(
            (cc[:, None] - st[None, 1:, 1]) * h[0], (rr[:, None] - st[None, 1:, 0]) * h[1]
        )
        extra = da + db - np.array(lengths)[None, :]
        seg = np.argmin(extra, axis=1)
        ext = extra[np.arange(rr.size), seg]
        ok = np.nonzero(total + ext <= budget_m)[0]
        if ok.size == 0:
            break
        order = ok[np.lexsort((tie[rr[ok], cc[ok]], ext[ok]))][:n_candidates]
        cands = np.column_stack([rr[order], cc[order]])
        fields = solve_eikonal(cost, cands.astype(float), spacing=h).u
        best: tuple[int, float, int, tuple[int, int], list[NDArray[np.float64]], list[float]] | None
        best = None
        for q, j in enumerate(order):
            i, c = int(seg[j]), (int(rr[j]), int(cc[j]))
            try:
                to_c = geodesic_path(fields[q], h, stops[i], c, cost=cost)
                from_c = geodesic_path(field_of(stops[i + 1]), h, c, stops[i + 1], cost=cost)
            except GeodesicError:
                continue  # walled in: no geodesic through this checkpoint
            new_len = total - lengths[i] + to_c.length_m + from_c.length_m
            if new_len > budget_m:
                continue
            trial = [*pieces[:i], to_c.points, from_c.points, *pieces[i + 1 :]]
            _, n_new = coverage_of(_join(trial), f, footprint)
            if n_new > n_seen and (best is None or (n_new, -new_len) > (best[0], -best[1])):
                lens = [*lengths[:i], to_c.length_m, from_c.length_m, *lengths[i + 1 :]]
                best = (n_new, new_len, i, c, trial, lens)
        if best is None:
            break
        n_seen, _, i, c, pieces, lengths = best
        stops.insert(i + 1, c)
    return Leg(
        _join(pieces), float(sum(lengths)), n_seen, base.straight_length_m,
        base.straight_flooded_cells, base.geodesic, tuple(stops[1:-1]),
    )  # fmt: skip


def _join(pieces: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """One polyline from pieces that share their end points."""
    return np.concatenate([pieces[0]] + [p[1:] for p in pieces[1:]])
