"""Min-max multi-vehicle tours: N closed tours from one depot, longest one minimal.

Every node other than the depot is visited by exactly one tour; the objective
is the makespan (the longest tour), the natural one for a swarm that must all
be back before the first battery runs out.

Methods
-------
``"exact"`` (at most :data:`EXACT_MAX_CUSTOMERS` customers)
    Held-Karp dynamic programme for the optimal tour of every customer subset,
    then a dynamic programme over subsets for the best partition.
``"heuristic"``
    Route first, cluster second: a giant TSP tour (:func:`~swarm.routing.tsp.solve_tsp`),
    split optimally into at most N consecutive segments (exact DP on the
    giant tour, both orientations). Then a descent on the longest tour
    (numba kernel): relocate one of its customers to another tour, or
    exchange it with a customer of another tour (cheapest insertions),
    accepted when both touched tours end shorter than the longest one was;
    touched tours are re-optimised by the TSP local search. Around the
    descent, ruin-and-recreate rounds remove a customer and its nearest
    customers, re-insert each into the tour that stays shortest, descend
    again and keep the result if the makespan (then the total) improved.
    Every tour is finally re-solved with ``solve_tsp(method="auto")``.
``"auto"``
    ``"exact"`` up to :data:`EXACT_MAX_CUSTOMERS` customers, ``"heuristic"`` above.

Lower bound
-----------
With ``S`` the shortest-path closure of the cost matrix (equal to it when
the triangle inequality holds), the makespan is at least

* ``max_i S[depot, i] + S[i, depot]`` (some tour visits ``i``), and
* ``LB_TSP(S) / N``: the N tours joined at the depot form a closed walk
  through every node; shortcutting it under ``S`` gives a tour, so the total
  length, hence ``N`` times the makespan, is at least the optimal TSP length.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from swarm.errors import InputError
from swarm.routing import _tsp_kernels as _k
from swarm.routing.tsp import _check_dist, _heuristic, _is_symmetric, solve_tsp

__all__ = ["EXACT_MAX_CUSTOMERS", "MultiTourResult", "solve_minmax_tours"]

#: Largest number of customers (nodes other than the depot) solved exactly by "auto".
EXACT_MAX_CUSTOMERS: Final = 12
_METHODS: Final = ("auto", "exact", "heuristic")
_DEFAULT_TIME_LIMIT_S: Final = 10.0
_DEFAULT_ROUNDS: Final = 200
#: Relative makespan excess a ruin-and-recreate round may be accepted with (at the start).
_ACCEPT_EXCESS: Final = 0.02
_ROUTE_KICKS: Final = 20  # ILS kicks per node when re-optimising a tour inside the search


@dataclass(frozen=True)
class MultiTourResult:
    """N closed tours from one depot and what is known about their optimality.

    Attributes
    ----------
    tours : list of (k_r,) int64 ndarray
        One tour per vehicle, longest first, each starting at the depot
        (``tours[r][0] == depot``) and returning to it implicitly; an idle
        vehicle's tour is ``[depot]``. Every other node appears in exactly
        one tour.
    lengths : (n_vehicles,) float64 ndarray
        Closed length of each tour (same order), in the units of the cost matrix.
    makespan : float
        ``max(lengths)``, the objective, in cost units.
    total : float
        ``sum(lengths)``, in cost units.
    lower_bound : float
        A proven lower bound on the optimal makespan, in cost units.
    gap : float
        ``makespan / lower_bound - 1`` (dimensionless); 0.0 when ``optimal``.
    optimal : bool
        Whether ``makespan`` is proven minimal.
    method : str
        ``"exact"``, ``"heuristic"`` or ``"trivial"`` (no customers).
    solve_s : float
        Wall-clock time of the solve, in seconds.
    """

    tours: list[npt.NDArray[np.int64]]
    lengths: npt.NDArray[np.float64]
    makespan: float
    total: float
    lower_bound: float
    gap: float
    optimal: bool
    method: str
    solve_s: float


def solve_minmax_tours(
    dist: npt.ArrayLike,
    n_vehicles: int,
    *,
    depot: int = 0,
    seed: int = 0,
    time_limit_s: float | None = _DEFAULT_TIME_LIMIT_S,
    method: str = "auto",
    n_rounds: int = _DEFAULT_ROUNDS,
) -> MultiTourResult:
    """Split the nodes among ``n_vehicles`` closed tours from ``depot``, minimising the longest.

    Parameters
    ----------
    dist : (n, n) array_like of float
        Cost matrix, ``dist[i, j]`` the cost from ``i`` to ``j`` (finite,
        non-negative off the diagonal; the diagonal is ignored).
    n_vehicles : int
        Number of tours, >= 1. More vehicles than customers is allowed: the
        spare ones get the tour ``[depot]``.
    depot : int, default 0
        Start and end node of every tour.
    seed : int, default 0
        Seed of the TSP heuristic.
    time_limit_s : float or None, default 10.0
        Wall-clock budget of the heuristic search, in seconds (None: no
        limit). The giant tour and the final per-tour re-solve are not
        counted.
    method : {"auto", "exact", "heuristic"}, default "auto"
        See the module docstring.
    n_rounds : int, default 200
        Ruin-and-recreate rounds of the heuristic. The result is
        deterministic for a seed when the rounds, not the time limit, end
        the search.

    Returns
    -------
    MultiTourResult

    Raises
    ------
    InputError
        Bad ``dist``, ``n_vehicles < 1``, ``depot`` out of range, an unknown
        ``method``, ``"exact"`` with more than 16 customers, a non-positive
        ``time_limit_s`` or a negative ``n_rounds``.
    """
    t0 = time.perf_counter()
    d = _check_dist(dist)
    n = d.shape[0]
    if isinstance(n_vehicles, bool) or not isinstance(n_vehicles, int | np.integer):
        raise InputError(f"n_vehicles must be an int >= 1, got {n_vehicles!r}")
    if n_vehicles < 1:
        raise InputError(f"n_vehicles must be >= 1, got {n_vehicles}")
    if isinstance(depot, bool) or not isinstance(depot, int | np.integer):
        raise InputError(f"depot must be an int node index, got {depot!r}")
    if not 0 <= depot < n:
        raise InputError(f"depot must be in 0..{n - 1}, got {depot}")
    if method not in _METHODS:
        raise InputError(f"method must be one of {_METHODS}, got {method!r}")
    if time_limit_s is not None and not time_limit_s > 0.0:
        raise InputError(f"time_limit_s must be > 0 or None, got {time_limit_s!r}")
    if isinstance(n_rounds, bool) or not isinstance(n_rounds, int | np.integer) or n_rounds < 0:
        raise InputError(f"n_rounds must be an int >= 0, got {n_rounds!r}")
    depot = int(depot)
    n_vehicles = int(n_vehicles)
    customers = np.array([v for v in range(n) if v != depot], dtype=np.int64)
    m = customers.size
    if method == "exact" and m > 16:
        raise InputError(f"method='exact' handles at most 16 customers, got {m}")
    if m == 0:
        return _package([[] for _ in range(n_vehicles)], d, depot, 0.0, True, "trivial", t0)

    closure = _shortest_path_closure(d)
    metric = bool(np.allclose(closure, d, rtol=1e-12, atol=0.0))
    reach = float(np.max(closure[depot, customers] + closure[customers, depot]))

    if method == "exact" or (method == "auto" and m <= EXACT_MAX_CUSTOMERS):
        routes = _exact(d, depot, customers, n_vehicles)
        return _package(routes, d, depot, reach, True, "exact", t0)

    deadline = None if time_limit_s is None else t0 + float(time_limit_s)
    giant = solve_tsp(d, start=depot, seed=seed)
    if metric:  # shortcuts found by Floyd-Warshall, if any, are rounding-level
        tsp_lb = giant.lower_bound * (1.0 - 1e-9)
    else:
        tsp_lb = solve_tsp(closure, seed=seed).lower_bound
    lower = max(reach, tsp_lb / n_vehicles)
    sym = _is_symmetric(d)
    routes = _split(d, depot, giant.tour[1:], n_vehicles)
    routes = _heuristic_minmax(
        d, depot, routes, sym=sym, seed=seed, n_rounds=n_rounds, deadline=deadline
    )
    routes = [_improve_route(d, depot, r, sym=sym, seed=seed, exact=True) for r in routes]
    return _package(routes, d, depot, lower, False, "heuristic", t0)


# ----------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------


def _shortest_path_closure(d: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """All-pairs shortest paths (Floyd-Warshall, O(n^3) vectorised)."""
    sp = d.copy()
    for k in range(sp.shape[0]):
        np.minimum(sp, sp[:, k : k + 1] + sp[k : k + 1, :], out=sp)
    return sp


def _route_length(d: npt.NDArray[np.float64], depot: int, route: list[int]) -> float:
    """Closed length depot -> route -> depot (0 for an empty route)."""
    if not route:
        return 0.0
    ext = np.array([depot, *route, depot], dtype=np.int64)
    return float(d[ext[:-1], ext[1:]].sum())


def _package(
    routes: list[list[int]],
    d: npt.NDArray[np.float64],
    depot: int,
    lower: float,
    proven: bool,
    method: str,
    t0: float,
) -> MultiTourResult:
    """Build the result; tours sorted longest first."""
    lengths = np.array([_route_length(d, depot, r) for r in routes])
    order = np.argsort(-lengths, kind="stable")
    tours = [np.array([depot, *routes[i]], dtype=np.int64) for i in order]
    lengths = lengths[order]
    makespan = float(lengths.max())
    if proven:
        lower = makespan
    lower = min(lower, makespan)
    proven = proven or (makespan > 0.0 and lower >= makespan * (1.0 - 1e-12)) or makespan == 0.0
    if proven:
        gap = 0.0
    elif lower > 0.0:
        gap = makespan / lower - 1.0
    else:
        gap = float("inf")
    return MultiTourResult(
        tours=tours,
        lengths=lengths,
        makespan=makespan,
        total=float(lengths.sum()),
        lower_bound=float(lower),
        gap=gap,
        optimal=proven,
        method=method,
        solve_s=time.perf_counter() - t0,
    )


def _exact(
    d: npt.NDArray[np.float64], depot: int, customers: npt.NDArray[np.int64], n_vehicles: int
) -> list[list[int]]:
    """Optimal partition by DP over customer subsets (m <= 16)."""
    m = customers.size
    cost = _k.subset_tsp_dp(d, customers, depot=depot)
    k = min(n_vehicles, m)
    choice = np.zeros((k + 1, 1 << m), dtype=np.int64)
    _k.minmax_partition(cost, choice, n_routes=k)
    routes: list[list[int]] = []
    s = (1 << m) - 1
    for r in range(k, 0, -1):
        t = int(choice[r, s])
        if t:
            nodes = customers[[q for q in range(m) if (t >> q) & 1]]
            order = np.empty(nodes.size, dtype=np.int64)
            _k.held_karp_tour(d, nodes, order, depot=depot)
            routes.append(order.tolist())
            s ^= t
    routes.extend([] for _ in range(n_vehicles - len(routes)))
    return routes


def _split(
    d: npt.NDArray[np.float64], depot: int, seq: npt.NDArray[np.int64], n_vehicles: int
) -> list[list[int]]:
    """Best min-max split of the giant tour, in either orientation."""
    best: list[list[int]] = []
    best_val = np.inf
    k = min(n_vehicles, seq.size)
    cuts = np.empty(k + 1, dtype=np.int64)
    for s in (seq, seq[::-1].copy()):
        val = _k.minmax_split(d, s, cuts, depot=depot, n_routes=k)
        if val < best_val:
            best_val = val
            best = [s[cuts[r] : cuts[r + 1]].tolist() for r in range(k)]
    best.extend([] for _ in range(n_vehicles - len(best)))
    return best


def _improve_route(
    d: npt.NDArray[np.float64],
    depot: int,
    route: list[int],
    *,
    sym: bool,
    seed: int,
    exact: bool = False,
) -> list[int]:
    """Re-optimise one tour through ``depot`` and ``route``; returns the customer order.

    ``exact`` re-solves with ``solve_tsp(method="auto")`` (exact up to
    60 nodes); otherwise a short ILS starts from the current order. The old
    order is kept unless the new one is strictly shorter.
    """
    if len(route) <= 1:
        return list(route)
    if len(route) == 2:
        alt = route[::-1]
        return alt if _route_length(d, depot, alt) < _route_length(d, depot, route) else list(route)
    nodes = np.array([depot, *route], dtype=np.int64)
    sub = d[np.ix_(nodes, nodes)]
    if exact:
        tour = solve_tsp(sub, start=0, seed=seed, symmetric=sym or None).tour
    else:
        init = np.arange(nodes.size, dtype=np.int64)
        tour, _, _ = _heuristic(
            sub, sym, seed=seed, n_kicks=_ROUTE_KICKS * nodes.size, deadline=None, init=init
        )
        tour = np.roll(tour, -int(np.flatnonzero(tour == 0)[0]))
    new = [int(v) for v in nodes[tour[1:]]]
    if _route_length(d, depot, new) < _route_length(d, depot, route):
        return new
    return list(route)


def _insertion(
    d: npt.NDArray[np.float64], depot: int, route: list[int], u: int
) -> tuple[float, int]:
    """Cheapest insertion of ``u`` into ``route``: (added cost, index to insert at)."""
    ext = np.array([depot, *route, depot], dtype=np.int64)
    add = d[ext[:-1], u] + d[u, ext[1:]] - d[ext[:-1], ext[1:]]
    g = int(np.argmin(add))
    return float(add[g]), g


class _Search:
    """State of the min-max heuristic: the matrix, the depot and the settings."""

    def __init__(self, d: npt.NDArray[np.float64], depot: int, *, sym: bool, seed: int) -> None:
        self.d = d
        self.depot = depot
        self.sym = sym
        self.seed = seed
        n = d.shape[0]
        w = d + d.T
        np.fill_diagonal(w, np.inf)
        w[:, depot] = np.inf
        #: Customers of each node, nearest first (depot and self last).
        self.near = np.argsort(w, axis=1, kind="stable")[:, : max(n - 2, 0)]

    def lengths(self, routes: list[list[int]]) -> list[float]:
        return [_route_length(self.d, self.depot, r) for r in routes]

    def improve(self, route: list[int]) -> list[int]:
        return _improve_route(self.d, self.depot, route, sym=self.sym, seed=self.seed)

    def descent(self, routes: list[list[int]], deadline: float | None) -> list[list[int]]:
        """Shorten the longest tour by relocate/exchange moves until none helps.

        Each accepted move replaces the longest tour and another by two tours
        both shorter than the longest was, so the sorted length vector
        decreases lexicographically and the descent ends.
        """
        routes = [list(r) for r in routes]
        lengths = self.lengths(routes)
        n_r = len(routes)
        cap = max(1, sum(len(r) for r in routes))
        arr = np.zeros((n_r, cap), dtype=np.int64)
        counts = np.zeros(n_r, dtype=np.int64)
        move = np.zeros(6, dtype=np.int64)
        while deadline is None or time.perf_counter() < deadline:
            for r, route in enumerate(routes):
                arr[r, : len(route)] = route
                counts[r] = len(route)
            a = int(np.argmax(lengths))
            _k.best_minmax_move(
                self.d, arr, counts, np.asarray(lengths), move, depot=self.depot, a=a
            )
            kind, p, b, q, ga, gb = (int(v) for v in move)
            if kind == 0:
                break
            ra, rb = routes[a], routes[b]
            u = ra[p]
            rest_a = ra[:p] + ra[p + 1 :]
            if kind == 1:
                new_a, new_b = rest_a, [*rb[:gb], u, *rb[gb:]]
            else:
                v = rb[q]
                rest_b = rb[:q] + rb[q + 1 :]
                new_a = [*rest_a[:ga], v, *rest_a[ga:]]
                new_b = [*rest_b[:gb], u, *rest_b[gb:]]
            routes[a] = self.improve(new_a)
            routes[b] = self.improve(new_b)
            lengths[a] = _route_length(self.d, self.depot, routes[a])
            lengths[b] = _route_length(self.d, self.depot, routes[b])
        return routes

    def ruin_recreate(
        self, routes: list[list[int]], rng: np.random.Generator, n_remove: int
    ) -> list[list[int]]:
        """Remove a customer and its nearest customers, then re-insert them one by
        one in random order.

        Half of the rounds insert each customer where its tour stays shortest
        (balance); the others at the cheapest position among the tours that
        stay below the current makespan (structure), falling back to balance.
        """
        seed_c = int(rng.choice(np.concatenate([np.array(r, dtype=np.int64) for r in routes])))
        removed = {seed_c, *self.near[seed_c, : n_remove - 1].tolist()}
        new = [[v for v in r if v not in removed] for r in routes]
        touched = {r for r, route in enumerate(routes) if len(route) != len(new[r])}
        lengths = self.lengths(new)
        limit = max(self.lengths(routes))
        balance = bool(rng.random() < 0.5)
        for u in rng.permutation(np.array(sorted(removed), dtype=np.int64)).tolist():
            best_bal = (np.inf, np.inf, 0, 0)
            best_cheap = (np.inf, np.inf, 0, 0)
            for r, route in enumerate(new):
                add, g = _insertion(self.d, self.depot, route, u)
                bal = (lengths[r] + add, add, r, g)
                if bal[:2] < best_bal[:2]:
                    best_bal = bal
                if lengths[r] + add <= limit and add < best_cheap[0]:
                    best_cheap = (add, lengths[r] + add, r, g)
            if balance or best_cheap[0] == np.inf:
                _, add, r, g = best_bal
            else:
                add, _, r, g = best_cheap
            new[r].insert(g, u)
            lengths[r] += add
            touched.add(r)
        for r in touched:
            new[r] = self.improve(new[r])
        return new


def _key(lengths: list[float]) -> tuple[float, float]:
    """Objective: makespan, then total length."""
    return max(lengths), sum(lengths)


def _heuristic_minmax(
    d: npt.NDArray[np.float64],
    depot: int,
    routes: list[list[int]],
    *,
    sym: bool,
    seed: int,
    n_rounds: int,
    deadline: float | None,
) -> list[list[int]]:
    """Descent, then ruin-and-recreate rounds from the best solution (kept if better)."""
    search = _Search(d, depot, sym=sym, seed=seed)
    rng = np.random.default_rng(seed)
    best = search.descent([search.improve(r) for r in routes], deadline)
    best_key = _key(search.lengths(best))
    cur, cur_key = best, best_key
    m = d.shape[0] - 1
    max_remove = int(np.clip(m // 4, 2, 12))
    for it in range(n_rounds):
        if deadline is not None and time.perf_counter() >= deadline:
            break
        n_remove = int(rng.integers(2, max_remove + 1))
        cand = search.descent(search.ruin_recreate(cur, rng, n_remove), deadline)
        key = _key(search.lengths(cand))
        tol = 1e-12 * max(best_key[0], 1.0)
        # Threshold acceptance: the tolerated excess shrinks linearly to 0.
        threshold = _ACCEPT_EXCESS * (1.0 - it / max(n_rounds, 1)) * cur_key[0]
        if key[0] < cur_key[0] + threshold:
            cur, cur_key = cand, key
        if key[0] < best_key[0] - tol or (
            key[0] <= best_key[0] + tol and key[1] < best_key[1] - tol
        ):
            best, best_key = cand, key
    return best
