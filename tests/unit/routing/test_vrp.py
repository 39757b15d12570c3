"""Tests of :mod:`swarm.routing.vrp`: brute force on small cases, invariants, bad inputs."""

from __future__ import annotations

import itertools

import numpy as np
import numpy.typing as npt
import pytest

from swarm.errors import InputError
from swarm.routing.tsp import solve_tsp, tour_length
from swarm.routing.vrp import MultiTourResult, solve_minmax_tours


def euclidean(n: int, seed: int) -> npt.NDArray[np.float64]:
    """Distances between ``n`` uniform random points of the unit square."""
    p = np.random.default_rng(seed).random((n, 2))
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


def perturbed(n: int, seed: int) -> npt.NDArray[np.float64]:
    """Asymmetric, not necessarily metric: Euclidean times up to 1.5 per direction."""
    rng = np.random.default_rng(500 + seed)
    d = euclidean(n, seed) * (1.0 + 0.5 * rng.random((n, n)))
    np.fill_diagonal(d, 0.0)
    return d


def best_closed_tour(d: npt.NDArray[np.float64], depot: int, nodes: tuple[int, ...]) -> float:
    """Shortest closed tour from ``depot`` through ``nodes``, by enumeration."""
    if not nodes:
        return 0.0
    best = np.inf
    for perm in itertools.permutations(nodes):
        t = np.array((depot, *perm))
        best = min(best, float(d[t, np.roll(t, -1)].sum()))
    return best


def brute_force_makespan(d: npt.NDArray[np.float64], n_vehicles: int, depot: int) -> float:
    """Optimal makespan by enumerating every assignment of customers to vehicles."""
    customers = [v for v in range(d.shape[0]) if v != depot]
    best = np.inf
    for assign in itertools.product(range(n_vehicles), repeat=len(customers)):
        groups = [
            tuple(c for c, a in zip(customers, assign, strict=True) if a == k)
            for k in range(n_vehicles)
        ]
        best = min(best, max(best_closed_tour(d, depot, g) for g in groups))
    return best


def check_result(
    res: MultiTourResult, d: npt.NDArray[np.float64], n_vehicles: int, depot: int
) -> None:
    """Invariants every result must satisfy."""
    n = d.shape[0]
    assert len(res.tours) == n_vehicles
    assert res.lengths.shape == (n_vehicles,)
    for tour, length in zip(res.tours, res.lengths, strict=True):
        assert tour.dtype == np.int64
        assert tour[0] == depot
        assert depot not in tour[1:]
        assert length == pytest.approx(tour_length(d, tour), rel=1e-12, abs=1e-12)
    visited = np.sort(np.concatenate([t[1:] for t in res.tours]))
    assert np.array_equal(visited, np.array([v for v in range(n) if v != depot]))
    assert res.makespan == pytest.approx(float(res.lengths.max()), rel=1e-12)
    assert res.total == pytest.approx(float(res.lengths.sum()), rel=1e-12)
    assert 0.0 <= res.lower_bound <= res.makespan * (1.0 + 1e-12)
    assert res.gap >= 0.0
    if res.optimal:
        assert res.gap == 0.0


@pytest.mark.parametrize("method", ["exact", "heuristic"])
@pytest.mark.parametrize("seed", range(8))
def test_small_cases_match_brute_force(method: str, seed: int) -> None:
    n = 4 + seed % 4  # 4..7 nodes
    d = euclidean(n, seed) if seed % 2 == 0 else perturbed(n, seed)
    depot = seed % n
    res = solve_minmax_tours(d, 2, depot=depot, method=method, seed=seed)
    check_result(res, d, 2, depot)
    opt = brute_force_makespan(d, 2, depot)
    assert res.makespan == pytest.approx(opt, rel=1e-9)
    assert res.lower_bound <= opt * (1.0 + 1e-12)
    assert res.method == method
    if method == "exact":
        assert res.optimal


def test_three_vehicles_match_brute_force() -> None:
    d = perturbed(7, 3)
    res = solve_minmax_tours(d, 3, depot=2, method="heuristic")
    check_result(res, d, 3, 2)
    assert res.makespan == pytest.approx(brute_force_makespan(d, 3, 2), rel=1e-9)


def test_heuristic_invariants_and_balance() -> None:
    n, k = 40, 3
    d = euclidean(n, 21)
    res = solve_minmax_tours(d, k, depot=5, n_rounds=20)
    check_result(res, d, k, 5)
    assert res.method == "heuristic"
    assert not res.optimal
    # Min-max must beat the plain TSP tour and balance the tours.
    tsp = solve_tsp(d, start=5)
    assert res.makespan < tsp.length
    assert res.lengths.min() > 0.5 * res.makespan
    # A valid bound: at least a round trip to the farthest node and TSP / k.
    reach = float(np.max(d[5] + d[:, 5]))
    assert res.lower_bound >= max(reach, tsp.lower_bound / k) * (1.0 - 1e-12)


def test_one_vehicle_is_the_tsp() -> None:
    d = perturbed(9, 4)
    res = solve_minmax_tours(d, 1)
    check_result(res, d, 1, 0)
    assert res.optimal
    assert res.makespan == pytest.approx(solve_tsp(d, method="exact").length, rel=1e-9)


def test_more_vehicles_than_customers() -> None:
    d = euclidean(4, 8)
    res = solve_minmax_tours(d, 6, depot=1)
    check_result(res, d, 6, 1)
    assert sum(t.size == 1 for t in res.tours) >= 3
    assert res.makespan == pytest.approx(brute_force_makespan(d, 6, 1), rel=1e-12)
    assert res.optimal


def test_only_the_depot() -> None:
    res = solve_minmax_tours(np.zeros((1, 1)), 2)
    assert [t.tolist() for t in res.tours] == [[0], [0]]
    assert res.makespan == 0.0
    assert res.optimal


def test_heuristic_is_deterministic_for_a_seed() -> None:
    d = euclidean(30, 2)
    a = solve_minmax_tours(d, 3, seed=7, n_rounds=15, time_limit_s=None)
    b = solve_minmax_tours(d, 3, seed=7, n_rounds=15, time_limit_s=None)
    assert [t.tolist() for t in a.tours] == [t.tolist() for t in b.tours]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_vehicles": 0}, "n_vehicles must be >= 1"),
        ({"n_vehicles": 2.0}, "n_vehicles must be an int"),
        ({"n_vehicles": 2, "depot": 6}, "depot must be in 0..5"),
        ({"n_vehicles": 2, "method": "ga"}, "method must be one of"),
        ({"n_vehicles": 2, "time_limit_s": -1.0}, "time_limit_s"),
        ({"n_vehicles": 2, "n_rounds": -3}, "n_rounds"),
    ],
)
def test_bad_inputs_raise_input_error(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(InputError, match=match):
        solve_minmax_tours(euclidean(6, 0), **kwargs)  # type: ignore[arg-type]


def test_bad_matrix_raises_input_error() -> None:
    d = euclidean(6, 0)
    d[2, 3] = -0.5
    with pytest.raises(InputError, match="negative"):
        solve_minmax_tours(d, 2)
