"""Tests of :func:`swarm.geodesic.solve_eikonal` against analytic travel times.

Every expected field is computed here from geometry (Euclidean distance,
Snell's law, a head wave, visibility through a gap), never from the solver.
Frame: (row, col) continuous cell indices, metric position (col * hx, row * hy).
"""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import GeodesicError, InputError
from swarm.geodesic import directional_metric, solve_eikonal

N = 200
#: Interface of the two-speed medium: rows 0..100 are medium A, rows 101.. medium B,
#: so the boundary is the cell face between rows 100 and 101.
Y_INTERFACE = 100.5


def _rel_err(u: np.ndarray, exact: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return np.abs(u[mask] - exact[mask]) / exact[mask]


def _grid(n: int = N) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.mgrid[0:n, 0:n]
    return rows.astype(float), cols.astype(float)


# --------------------------------------------------------------------------- constant speed


@pytest.fixture(scope="module")
def constant_fields() -> dict[str, np.ndarray]:
    cost = np.ones((N, N))
    return {mode: solve_eikonal(cost, (100, 100), mode=mode).u[0] for mode in ("accurate", "fast")}


def test_constant_speed_is_euclidean_distance_in_both_modes(
    constant_fields: dict[str, np.ndarray],
) -> None:
    rows, cols = _grid()
    exact = np.hypot(rows - 100, cols - 100)
    away = exact > 0
    err_acc = _rel_err(constant_fields["accurate"], exact, away)
    err_fast = _rel_err(constant_fields["fast"], exact, away)
    assert constant_fields["accurate"][100, 100] == 0.0
    assert constant_fields["fast"][100, 100] == 0.0
    assert err_acc.mean() < 1e-3
    assert err_fast.mean() < 2e-2
    # the accurate mode is what it says: clearly better than plain first order
    assert err_fast.mean() > 5 * err_acc.mean()
    # along the axes first-order sweeping is exact
    np.testing.assert_allclose(constant_fields["fast"][100, :], np.abs(np.arange(N) - 100.0))
    np.testing.assert_allclose(constant_fields["fast"][:, 100], np.abs(np.arange(N) - 100.0))


def test_cost_scales_the_field_linearly() -> None:
    cost = np.full((80, 80), 0.25)
    u = solve_eikonal(cost, (40, 40)).u[0]
    u1 = solve_eikonal(np.ones((80, 80)), (40, 40)).u[0]
    np.testing.assert_allclose(u, 0.25 * u1, rtol=1e-12)


@pytest.mark.parametrize("spacing", [(1.0, 2.0), (3.0, 1.5)])
def test_anisotropic_spacing_is_metric_distance(spacing: tuple[float, float]) -> None:
    hx, hy = spacing
    n = 150
    cost = np.full((n, n), 2.0)
    res = solve_eikonal(cost, (75, 75), spacing=spacing)
    rows, cols = _grid(n)
    exact = 2.0 * np.hypot((cols - 75) * hx, (rows - 75) * hy)
    away = exact > 0
    err = _rel_err(res.u[0], exact, away)
    assert res.spacing == spacing
    assert err.mean() < 5e-3
    # one row down costs 2 * hy, one column across 2 * hx (inside the exact disc)
    assert res.u[0, 76, 75] == pytest.approx(2.0 * hy)
    assert res.u[0, 75, 76] == pytest.approx(2.0 * hx)
    fast = solve_eikonal(cost, (75, 75), spacing=spacing, mode="fast").u[0]
    assert _rel_err(fast, exact, away).mean() > err.mean()


def test_sub_cell_source_position() -> None:
    n = 150
    src = (60.3, 70.6)
    cost = np.ones((n, n))
    u = solve_eikonal(cost, src).u[0]
    rows, cols = _grid(n)
    exact = np.hypot(rows - src[0], cols - src[1])
    err = _rel_err(u, exact, exact > 0)
    assert err.mean() < 2e-3
    # the cells around the source are initialised exactly, not at the nearest centre
    assert u[60, 71] == pytest.approx(np.hypot(0.3, 0.4), rel=1e-12)
    assert u[61, 70] == pytest.approx(np.hypot(0.7, 0.6), rel=1e-12)
    # an integer-snapped source would be measurably worse
    snapped = np.hypot(rows - 60, cols - 71)
    assert np.abs(snapped - exact)[exact > 0].mean() > 4 * np.abs(u - exact)[exact > 0].mean()


# --------------------------------------------------------------------------- two-speed medium


def _two_speed_exact(
    s_a: float, s_b: float, src: tuple[float, float], rows: np.ndarray, cols: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact first-arrival times from a source in medium A (rows < Y_INTERFACE).

    Across the interface: the refracted ray, found by minimising the travel time
    over the crossing point x (the minimiser solves Snell's law
    ``s_a sin(theta_a) = s_b sin(theta_b)``; the time is convex in x, so bisection
    on its derivative). On the source side: the direct ray, or, when B is faster,
    the head wave ``t = s_b |dx| + sqrt(s_a^2 - s_b^2) (h0 + h1)``, valid beyond
    the critical distance ``|dx| >= (h0 + h1) tan(theta_c)``.

    Returns the times and the mask of points where the head wave arrives first.
    """
    r0, c0 = src
    h0 = Y_INTERFACE - r0
    direct = s_a * np.hypot(rows - r0, cols - c0)
    t = direct.copy()
    head_first = np.zeros(rows.shape, dtype=bool)
    if s_b < s_a:
        h1 = Y_INTERFACE - rows
        dx = np.abs(cols - c0)
        k = np.sqrt(s_a**2 - s_b**2)
        valid = (rows < Y_INTERFACE) & (dx >= (h0 + h1) * s_b / k)
        head = s_b * dx + k * (h0 + h1)
        head_first = valid & (head < direct)
        t = np.where(head_first, head, t)
    below = rows > Y_INTERFACE
    h1 = rows[below] - Y_INTERFACE
    c1 = cols[below]
    lo = np.minimum(c0, c1)
    hi = np.maximum(c0, c1)
    for _ in range(80):
        x = 0.5 * (lo + hi)
        slope = s_a * (x - c0) / np.hypot(x - c0, h0) - s_b * (c1 - x) / np.hypot(c1 - x, h1)
        hi = np.where(slope > 0, x, hi)
        lo = np.where(slope > 0, lo, x)
    x = 0.5 * (lo + hi)
    t[below] = s_a * np.hypot(x - c0, h0) + s_b * np.hypot(c1 - x, h1)
    return t, head_first


@pytest.mark.parametrize(
    ("s_a", "s_b"),
    [(1.0, 2.0), (2.0, 1.0)],
    ids=["far-side-slower-refraction", "far-side-faster-head-wave"],
)
def test_two_speed_medium_matches_refraction_and_head_wave(s_a: float, s_b: float) -> None:
    cost = np.full((N, N), s_a)
    cost[101:, :] = s_b
    src = (60.0, 100.0)
    rows, cols = _grid()
    exact, head_first = _two_speed_exact(s_a, s_b, src, rows, cols)
    u = solve_eikonal(cost, src, mode="accurate").u[0]
    away = exact > 0
    err = _rel_err(u, exact, away)
    assert err.mean() < 2e-3
    # the far side alone (where refraction matters) is as good
    assert _rel_err(u, exact, away & (rows > Y_INTERFACE)).mean() < 2e-3
    if s_b < s_a:
        # the head wave region is large and the solver follows it there
        assert head_first.sum() > 1000
        direct = s_a * np.hypot(rows - src[0], cols - src[1])
        assert (direct[head_first] / exact[head_first]).max() > 1.1
        assert _rel_err(u, exact, head_first).mean() < 2e-3
    else:
        assert not head_first.any()


# --------------------------------------------------------------------------- forbidden cells


@pytest.fixture(scope="module")
def wall_case() -> tuple[np.ndarray, tuple[float, float], np.ndarray]:
    """A wall of forbidden cells across row 80 with a one-cell gap at column 80,
    and a sealed box of forbidden cells in a corner."""
    n = 160
    cost = np.ones((n, n))
    cost[80, :] = np.inf
    cost[80, 80] = 1.0
    cost[5:15, 5] = cost[5:15, 15] = np.inf
    cost[5, 5:16] = cost[14, 5:16] = np.inf
    src = (30.0, 65.0)
    return cost, src, solve_eikonal(cost, src).u[0]


def test_wall_with_gap_is_shortest_path_through_the_gap(
    wall_case: tuple[np.ndarray, tuple[float, float], np.ndarray],
) -> None:
    cost, src, u = wall_case
    n = cost.shape[0]
    rows, cols = _grid(n)
    to_gap = np.hypot(80 - src[0], 80 - src[1])
    # the source sees the gap centre (|dcol| <= |drow| keeps the segment inside the gap cell)
    assert abs(80 - src[1]) <= abs(80 - src[0])
    assert u[80, 80] == pytest.approx(to_gap, rel=2e-3)
    # points behind the wall, away from the gap: the exact cost is the shortest
    # polyline source -> p -> q -> point with p on the gap cell's north face and
    # q on its south face (the gap is the open square col 79.5..80.5, row 79.5..80.5)
    seen = (rows > 80) & (np.abs(cols - 80) <= rows - 80) & (np.hypot(rows - 80, cols - 80) >= 5)
    pr, pc = rows[seen], cols[seen]
    xs = np.linspace(79.5, 80.5, 81)
    leg1 = np.hypot(79.5 - src[0], xs - src[1])  # source -> p, shape (81,)
    exact_pts = np.full(pr.shape, np.inf)
    for xq in xs:
        via_q = np.min(leg1 + np.hypot(1.0, xq - xs))  # best p for this q
        exact_pts = np.minimum(exact_pts, via_q + np.hypot(pr - 80.5, pc - xq))
    exact = np.full(u.shape, np.nan)
    exact[seen] = exact_pts
    err = _rel_err(u, exact, seen)
    assert seen.sum() > 3000
    assert err.mean() < 5e-3
    assert np.abs(u[seen] - exact[seen]).max() < 1.0  # less than one cell anywhere
    # and behind the wall nothing arrives sooner than the true shortest path (a
    # leak through the wall would be many cells sooner; the second-order
    # stencils may undershoot by a fraction of a cell)
    assert (u[seen] >= exact[seen] - 0.25).all()
    # a straight line from the source would be much shorter: the wall is respected
    straight = np.hypot(rows - src[0], cols - src[1])
    assert (u[seen] - straight[seen]).max() > 10


def test_forbidden_and_sealed_cells_are_inf(
    wall_case: tuple[np.ndarray, tuple[float, float], np.ndarray],
) -> None:
    cost, _, u = wall_case
    np.testing.assert_array_equal(np.isinf(u[~np.isfinite(cost)]), True)
    assert np.isinf(u[6:14, 6:15]).all()  # inside the sealed box
    reachable = np.isfinite(cost)
    reachable[6:14, 6:15] = False
    assert np.isfinite(u[reachable]).all()


# --------------------------------------------------------------------------- many sources


def test_many_sources_in_parallel_equal_one_at_a_time() -> None:
    n = 120
    cost = np.ones((n, n))
    cost[60:, :] = 0.4
    cost[30, 10:100] = np.inf
    cost[90:100, 50:55] = np.inf
    sources = np.array([[5.0, 5.0], [60.0, 60.0], [110.2, 17.7], [45.5, 99.0], [0.0, 119.0]])
    for mode in ("accurate", "fast"):
        many = solve_eikonal(cost, sources, mode=mode)
        assert many.u.shape == (len(sources), n, n)
        np.testing.assert_array_equal(many.sources, sources)
        for k, src in enumerate(sources):
            one = solve_eikonal(cost, src, mode=mode)
            np.testing.assert_array_equal(many.u[k], one.u[0])
            assert many.rounds[k] == one.rounds[0]
            assert many.updates[k] == one.updates[0]


def test_convergence_figures() -> None:
    cost = np.ones((60, 60))
    cost[20, 5:] = np.inf
    res = solve_eikonal(cost, [[10.0, 10.0], [50.0, 50.0]])
    assert res.mode == "accurate"
    assert res.rounds.shape == (2,)
    assert (res.rounds > 0).all()
    assert res.converged.all()
    np.testing.assert_array_equal(res.residual, 0.0)
    # at least one local update per permitted cell
    assert (res.updates >= np.isfinite(cost).sum()).all()


def test_too_few_rounds_raise_geodesic_error() -> None:
    cost = np.ones((60, 60))
    with pytest.raises(GeodesicError, match="did not converge"):
        solve_eikonal(cost, (30, 30), max_rounds=0.05)


# --------------------------------------------------------------------------- bad inputs


def _with(value: float) -> np.ndarray:
    cost = np.ones((10, 10))
    cost[3, 4] = value
    return cost


@pytest.mark.parametrize(
    ("cost", "source", "kwargs", "match"),
    [
        (_with(np.nan), (1, 1), {}, "NaN"),
        (_with(0.0), (1, 1), {}, "> 0"),
        (_with(-1.0), (1, 1), {}, "> 0"),
        (np.ones(10), (1, 1), {}, "2-D"),
        (np.ones((1, 10)), (0, 1), {}, "2x2"),
        (np.ones((10, 10)), (-0.1, 1), {}, "outside"),
        (np.ones((10, 10)), (1, 9.5), {}, "outside"),
        (np.ones((10, 10)), (10, 1), {}, "outside"),
        (_with(np.inf), (3, 4), {}, "forbidden"),
        (_with(np.inf), (3.3, 3.8), {}, "forbidden"),
        (np.ones((10, 10)), (1, 1, 1), {}, "shape"),
        (np.ones((10, 10)), (1, 1), {"spacing": (0.0, 1.0)}, "spacing"),
        (np.ones((10, 10)), (1, 1), {"spacing": (1.0, -2.0)}, "spacing"),
        (np.ones((10, 10)), (1, 1), {"spacing": (np.inf, 1.0)}, "spacing"),
        (np.ones((10, 10)), (1, 1), {"spacing": (1.0, np.nan)}, "spacing"),
        (np.ones((10, 10)), (1, 1), {"mode": "exact"}, "mode"),
    ],
    ids=[
        "nan-cost",
        "zero-cost",
        "negative-cost",
        "1-d-cost",
        "one-row",
        "source-row-negative",
        "source-col-beyond",
        "source-row-beyond",
        "source-on-forbidden",
        "sub-cell-source-on-forbidden",
        "source-three-coords",
        "zero-hx",
        "negative-hy",
        "inf-hx",
        "nan-hy",
        "bad-mode",
    ],
)
def test_bad_inputs_raise_input_error(
    cost: np.ndarray, source: tuple[float, ...], kwargs: dict[str, object], match: str
) -> None:
    with pytest.raises(InputError, match=match):
        solve_eikonal(cost, source, **kwargs)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- anisotropic (metric) mode


@pytest.mark.parametrize(("theta", "along"), [(0.3, 0.5), (0.8, 0.3), (1.2, 0.7)])
def test_metric_mode_constant_tensor_is_the_metric_distance(theta: float, along: float) -> None:
    n = 161
    cost = np.ones((n, n))
    g = directional_metric(cost, theta, along)
    src = (80.0, 70.0)
    u = solve_eikonal(cost, src, mode="metric", metric=g).u[0]
    rows, cols = _grid(n)
    dx, dy = cols - src[1], rows - src[0]
    gxx, gxy, gyy = g[0, 0]
    exact = np.sqrt(gxx * dx * dx + 2 * gxy * dx * dy + gyy * dy * dy)
    away = exact > 5
    assert _rel_err(u, exact, away).mean() < 6e-3
    # travel along theta is cheaper than across it, by the factor asked for
    e = np.array([np.sin(theta), np.cos(theta)])  # (row, col) of the unit direction
    far_along = np.round(np.array(src) + 60 * e).astype(int)
    far_across = np.round(np.array(src) + 60 * np.array([e[1], -e[0]])).astype(int)
    ratio = u[far_along[0], far_along[1]] / u[far_across[0], far_across[1]]
    assert ratio == pytest.approx(along, rel=3e-2)


def test_metric_mode_isotropic_tensor_matches_isotropic_cost() -> None:
    cost = np.full((120, 120), 0.7)
    cost[60:, :] = 0.2
    src = (30.0, 40.0)
    iso = solve_eikonal(cost, src, mode="accurate").u[0]
    met = solve_eikonal(cost, src, mode="metric", metric=directional_metric(cost, 0.0, 1.0)).u[0]
    rows, cols = _grid(120)
    away = np.hypot(rows - src[0], cols - src[1]) > 5
    assert _rel_err(met, iso, away).mean() < 1e-2


def test_metric_mode_respects_forbidden_cells() -> None:
    cost = np.ones((60, 60))
    cost[30, :] = np.inf
    g = directional_metric(np.ones((60, 60)), 0.5, 0.5)
    u = solve_eikonal(cost, (10, 10), mode="metric", metric=g).u[0]
    assert np.isinf(u[30]).all() and np.isinf(u[31:]).all()


def test_metric_mode_bad_inputs() -> None:
    cost = np.ones((20, 20))
    with pytest.raises(InputError, match="needs a metric"):
        solve_eikonal(cost, (5, 5), mode="metric")
    with pytest.raises(InputError, match="shape"):
        solve_eikonal(cost, (5, 5), mode="metric", metric=np.ones((20, 20, 2)))
    bad = directional_metric(cost, 0.0, 1.0)
    bad[3, 3] = (1.0, 2.0, 1.0)  # det < 0
    with pytest.raises(InputError, match="positive definite"):
        solve_eikonal(cost, (5, 5), mode="metric", metric=bad)
    with pytest.raises(InputError, match="only used"):
        solve_eikonal(cost, (5, 5), metric=directional_metric(cost, 0.0, 1.0))
    with pytest.raises(InputError, match="along"):
        directional_metric(cost, 0.0, 0.0)
