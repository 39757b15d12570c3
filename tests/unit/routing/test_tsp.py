"""Tests of :mod:`swarm.routing.tsp`: brute force, independent DP, invariants, bad inputs."""

from __future__ import annotations

import itertools

import numpy as np
import numpy.typing as npt
import pytest

from swarm.errors import InputError
from swarm.routing.tsp import TourResult, solve_tsp, tour_length

# TSPLIB eil51 (Christofides & Eilon), EUC_2D; the published optimum under
# TSPLIB's nint-rounded distances is 426.
EIL51 = np.array(
    [
        [37, 52], [49, 49], [52, 64], [20, 26], [40, 30], [21, 47], [17, 63], [31, 62],
        [52, 33], [51, 21], [42, 41], [31, 32], [5, 25], [12, 42], [36, 16], [52, 41],
        [27, 23], [17, 33], [13, 13], [57, 58], [62, 42], [42, 57], [16, 57], [8, 52],
        [7, 38], [27, 68], [30, 48], [43, 67], [58, 48], [58, 27], [37, 69], [38, 46],
        [46, 10], [61, 33], [62, 63], [63, 69], [32, 22], [45, 35], [59, 15], [5, 6],
        [10, 17], [21, 10], [5, 64], [30, 15], [39, 10], [32, 39], [25, 32], [25, 55],
        [48, 28], [56, 37], [30, 40],
    ],
    dtype=np.float64,
)  # fmt: skip
EIL51_OPT = 426.0


def euclidean(n: int, seed: int) -> npt.NDArray[np.float64]:
    """Distances between ``n`` uniform random points of the unit square."""
    p = np.random.default_rng(seed).random((n, 2))
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


def asymmetric(n: int, seed: int) -> npt.NDArray[np.float64]:
    """Euclidean distances with up to 30 % independent noise per direction."""
    rng = np.random.default_rng(1000 + seed)
    d = euclidean(n, seed) * (1.0 + 0.3 * rng.random((n, n)))
    np.fill_diagonal(d, 0.0)
    return d


def brute_force(d: npt.NDArray[np.float64]) -> float:
    """Optimal closed-tour length by enumerating every tour through node 0."""
    n = d.shape[0]
    best = np.inf
    for perm in itertools.permutations(range(1, n)):
        t = np.array((0, *perm))
        best = min(best, float(d[t, np.roll(t, -1)].sum()))
    return best


def held_karp_dp(d: npt.NDArray[np.float64]) -> float:
    """Optimal closed-tour length by the Held-Karp DP in plain numpy (n <= 12)."""
    n = d.shape[0]
    m = n - 1
    g = np.full((1 << m, m), np.inf)
    for k in range(m):
        g[1 << k, k] = d[0, k + 1]
    for s in range(1, 1 << m):
        for k in range(m):
            if not (s >> k) & 1 or not np.isfinite(g[s, k]):
                continue
            free = [q for q in range(m) if not (s >> q) & 1]
            for q in free:
                t = s | (1 << q)
                g[t, q] = min(g[t, q], g[s, k] + d[k + 1, q + 1])
    return float(np.min(g[(1 << m) - 1] + d[1:, 0]))


def check_tour(res: TourResult, d: npt.NDArray[np.float64], start: int) -> None:
    """Invariants every result must satisfy."""
    n = d.shape[0]
    assert res.tour.dtype == np.int64
    assert res.tour.shape == (n,)
    assert res.tour[0] == start
    assert np.array_equal(np.sort(res.tour), np.arange(n))
    legs = d[res.tour, np.roll(res.tour, -1)]
    assert res.length == pytest.approx(float(legs.sum()), rel=1e-12, abs=1e-12)
    assert res.length == pytest.approx(tour_length(d, res.tour), rel=1e-12, abs=1e-12)
    assert 0.0 <= res.lower_bound <= res.length * (1.0 + 1e-12)
    assert res.gap >= 0.0
    if res.optimal:
        assert res.gap == 0.0
        assert res.lower_bound == res.length
    else:
        assert res.gap == pytest.approx(res.length / res.lower_bound - 1.0)
    assert res.solve_s >= 0.0


@pytest.mark.parametrize("method", ["exact", "heuristic"])
@pytest.mark.parametrize("kind", ["symmetric", "asymmetric"])
@pytest.mark.parametrize("seed", range(6))
def test_small_instances_match_brute_force(method: str, kind: str, seed: int) -> None:
    n = 4 + seed % 5  # 4..8
    d = euclidean(n, seed) if kind == "symmetric" else asymmetric(n, seed)
    start = seed % n
    res = solve_tsp(d, method=method, start=start, seed=seed)
    check_tour(res, d, start)
    assert res.method == method
    assert res.length == pytest.approx(brute_force(d), rel=1e-9)
    if method == "exact":
        assert res.optimal


@pytest.mark.parametrize("kind", ["symmetric", "asymmetric"])
@pytest.mark.parametrize("seed", range(3))
def test_exact_matches_independent_dp(kind: str, seed: int) -> None:
    d = euclidean(11, 50 + seed) if kind == "symmetric" else asymmetric(11, 50 + seed)
    res = solve_tsp(d, method="exact", seed=seed)
    check_tour(res, d, 0)
    assert res.optimal
    assert res.length == pytest.approx(held_karp_dp(d), rel=1e-9)


def test_exact_proves_tsplib_eil51_optimum() -> None:
    d = np.floor(np.linalg.norm(EIL51[:, None] - EIL51[None, :], axis=-1) + 0.5)
    res = solve_tsp(d, method="exact", start=7)
    check_tour(res, d, 7)
    assert res.optimal
    assert res.length == pytest.approx(EIL51_OPT, abs=1e-9)


def test_exact_points_in_convex_position_give_the_hull_order() -> None:
    # On a convex curve the optimal tour is the angular order (no crossing).
    rng = np.random.default_rng(3)
    n = 45
    theta = np.sort(rng.uniform(0.0, 2.0 * np.pi, n))
    pts = np.column_stack([2.0 * np.cos(theta), np.sin(theta)])
    perm = rng.permutation(n)
    p = pts[perm]
    d = np.linalg.norm(p[:, None] - p[None, :], axis=-1)
    hull = float(np.linalg.norm(pts - np.roll(pts, -1, axis=0), axis=1).sum())
    res = solve_tsp(d, method="exact")
    assert res.optimal
    assert res.length == pytest.approx(hull, rel=1e-9)
    heur = solve_tsp(d, method="heuristic")
    assert heur.length == pytest.approx(hull, rel=1e-9)


@pytest.mark.parametrize(("kind", "n"), [("symmetric", 51), ("asymmetric", 30)])
def test_exact_is_no_longer_than_a_long_heuristic_run(kind: str, n: int) -> None:
    d = euclidean(n, 7) if kind == "symmetric" else asymmetric(n, 7)
    exact = solve_tsp(d, method="exact")
    heur = solve_tsp(d, method="heuristic", max_kicks=200 * n, seed=1)
    check_tour(exact, d, 0)
    check_tour(heur, d, 0)
    assert exact.optimal
    assert exact.length <= heur.length * (1.0 + 1e-9)
    # The heuristic's bound is valid for the optimum.
    assert heur.lower_bound <= exact.length * (1.0 + 1e-9)


def test_symmetric_false_solves_the_same_problem() -> None:
    d = euclidean(18, 11)
    a = solve_tsp(d, method="exact")
    b = solve_tsp(d, method="exact", symmetric=False)
    assert a.optimal and b.optimal
    assert a.length == pytest.approx(b.length, rel=1e-9)


@pytest.mark.parametrize("kind", ["symmetric", "asymmetric"])
def test_heuristic_invariants_on_large_instances(kind: str) -> None:
    n = 150
    d = euclidean(n, 5) if kind == "symmetric" else asymmetric(n, 5)
    res = solve_tsp(d, method="heuristic", start=42, max_kicks=3000)
    check_tour(res, d, 42)
    assert res.method == "heuristic"
    assert res.iterations == 3000
    assert not res.optimal
    # Held-Karp is within ~1 % of the optimum on random Euclidean instances.
    assert res.gap < (0.03 if kind == "symmetric" else 0.2)


def test_heuristic_is_deterministic_for_a_seed() -> None:
    d = euclidean(120, 9)
    a = solve_tsp(d, method="heuristic", seed=4, max_kicks=2000)
    b = solve_tsp(d, method="heuristic", seed=4, max_kicks=2000)
    assert np.array_equal(a.tour, b.tour)
    assert a.length == b.length


def test_auto_picks_exact_for_small_and_heuristic_for_large() -> None:
    assert solve_tsp(euclidean(20, 1)).method == "exact"
    assert solve_tsp(euclidean(80, 1), max_kicks=500).method == "heuristic"


def test_time_limit_returns_a_valid_tour() -> None:
    d = euclidean(60, 2)
    res = solve_tsp(d, method="exact", time_limit_s=1e-4)
    check_tour(res, d, 0)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_trivial_sizes(n: int) -> None:
    d = asymmetric(n, 0) if n > 1 else np.zeros((1, 1))
    res = solve_tsp(d, start=n - 1)
    check_tour(res, d, n - 1)
    assert res.method == "trivial"
    assert res.optimal
    assert res.length == pytest.approx(brute_force(d) if n > 1 else 0.0, rel=1e-12)


def test_diagonal_is_ignored() -> None:
    d = euclidean(6, 0)
    np.fill_diagonal(d, np.nan)
    res = solve_tsp(d)
    np.fill_diagonal(d, 0.0)
    assert res.length == pytest.approx(brute_force(d), rel=1e-9)


def test_tour_length_of_a_partial_tour() -> None:
    d = np.array([[0.0, 1.0, 5.0], [2.0, 0.0, 3.0], [4.0, 6.0, 0.0]])
    assert tour_length(d, [0, 1, 2]) == 1.0 + 3.0 + 4.0
    assert tour_length(d, [2, 1]) == 6.0 + 3.0
    assert tour_length(d, [1]) == 0.0
    with pytest.raises(InputError, match="outside"):
        tour_length(d, [0, 3])


def _with(value: float, at: tuple[int, int]) -> npt.NDArray[np.float64]:
    d = euclidean(5, 0)
    d[at] = value
    return d


@pytest.mark.parametrize(
    ("dist", "kwargs", "match"),
    [
        (np.zeros((3, 4)), {}, "square"),
        (np.zeros((0, 0)), {}, "at least one node"),
        (np.zeros(4), {}, "square"),
        (_with(np.nan, (1, 2)), {}, r"NaN .*\[1, 2\]"),
        (_with(np.inf, (3, 0)), {}, r"infinite .*\[3, 0\]"),
        (_with(-1.0, (0, 4)), {}, r"negative .*\[0, 4\]"),
        (euclidean(5, 0), {"start": 5}, "start must be in 0..4"),
        (euclidean(5, 0), {"start": -1}, "start must be in 0..4"),
        (euclidean(5, 0), {"start": 1.0}, "start must be an int"),
        (euclidean(5, 0), {"method": "lkh"}, "method must be one of"),
        (euclidean(5, 0), {"time_limit_s": 0.0}, "time_limit_s"),
        (euclidean(5, 0), {"max_kicks": -1}, "max_kicks"),
        (asymmetric(5, 0), {"symmetric": True}, "not symmetric"),
        ([["a", "b"], ["c", "d"]], {}, "numeric"),
    ],
)
def test_bad_inputs_raise_input_error(dist: object, kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(InputError, match=match):
        solve_tsp(dist, **kwargs)  # type: ignore[arg-type]
