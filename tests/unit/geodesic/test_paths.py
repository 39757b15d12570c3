"""Tests of geodesic backtracking and path integrals (:mod:`swarm.geodesic.paths`).

Expected geometry is analytic: straight segments in a constant medium, Snell's
law ``s_A sin(theta_A) = s_B sin(theta_B)`` across a cost interface, a path
through the only gap of a wall, and hand-summed cost integrals.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.geodesic import geodesic_path, path_cost, solve_eikonal, straight_path

N = 200
Y_INTERFACE = 100.5  # cell face between rows 100 and 101


def _deviation(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (cells) of each point from the segment a-b."""
    d = b - a
    t = np.clip(((points - a) @ d) / (d @ d), 0.0, 1.0)
    return np.hypot(*(points - (a + t[:, None] * d)).T)


def _polyline_length(points: np.ndarray, spacing: tuple[float, float]) -> float:
    d = np.diff(points, axis=0)
    return float(np.hypot(d[:, 1] * spacing[0], d[:, 0] * spacing[1]).sum())


# --------------------------------------------------------------------------- constant medium


@pytest.fixture(scope="module")
def constant() -> tuple[np.ndarray, np.ndarray]:
    cost = np.ones((N, N))
    return cost, solve_eikonal(cost, (100, 100)).u[0]


@pytest.mark.parametrize("start", [(20.0, 30.0), (180.0, 190.0), (100.0, 10.0), (37.4, 160.2)])
def test_constant_medium_path_is_straight(
    constant: tuple[np.ndarray, np.ndarray], start: tuple[float, float]
) -> None:
    cost, u = constant
    src = np.array([100.0, 100.0])
    a = np.asarray(start)
    path = geodesic_path(u, (1.0, 1.0), start, src, cost=cost)
    np.testing.assert_array_equal(path.points[0], a)
    np.testing.assert_array_equal(path.points[-1], src)
    euclid = float(np.hypot(*(src - a)))
    assert _deviation(path.points, a, src).max() < 0.5
    assert path.length_m == pytest.approx(euclid, rel=5e-3)
    assert path.length_m == pytest.approx(_polyline_length(path.points, (1.0, 1.0)), rel=1e-12)
    # cost of a unit-cost path is its length, and matches the field at the start
    assert path.cost == pytest.approx(path.length_m, rel=1e-9)
    assert path.cost == pytest.approx(u[round(start[0]), round(start[1])], rel=1e-2)


def test_path_without_cost_map_has_nan_cost(constant: tuple[np.ndarray, np.ndarray]) -> None:
    _, u = constant
    path = geodesic_path(u, (1.0, 1.0), (20, 30), (100, 100))
    assert np.isnan(path.cost)
    assert path.length_m == pytest.approx(np.hypot(80, 70), rel=5e-3)
    back = path.reversed()
    np.testing.assert_array_equal(back.points, path.points[::-1])
    assert back.length_m == path.length_m


def test_anisotropic_spacing_path_is_straight_in_metres() -> None:
    cost = np.ones((120, 120))
    spacing = (2.0, 1.0)  # 2 m between columns, 1 m between rows
    u = solve_eikonal(cost, (60, 60), spacing=spacing).u[0]
    path = geodesic_path(u, spacing, (10, 100), (60, 60), cost=cost)
    euclid = np.hypot(40 * 2.0, 50 * 1.0)
    assert path.length_m == pytest.approx(euclid, rel=5e-3)
    assert _deviation(path.points, np.array([10.0, 100.0]), np.array([60.0, 60.0])).max() < 0.5


def test_start_outside_or_unreachable_raises(constant: tuple[np.ndarray, np.ndarray]) -> None:
    _, u = constant
    with pytest.raises(InputError, match="outside"):
        geodesic_path(u, (1.0, 1.0), (-1, 5), (100, 100))
    with pytest.raises(InputError, match="outside"):
        geodesic_path(u, (1.0, 1.0), (5, N), (100, 100))
    blocked = u.copy()
    blocked[5, 5] = np.inf
    with pytest.raises(InputError, match="not reachable"):
        geodesic_path(blocked, (1.0, 1.0), (5, 5), (100, 100))


# --------------------------------------------------------------------------- two-speed medium


def _refraction_col(
    s_a: float, s_b: float, src: tuple[float, float], dst: tuple[float, float]
) -> float:
    """Column where the least-time ray from src (medium A) to dst (medium B) crosses."""
    (r0, c0), (r1, c1) = src, dst
    h0, h1 = Y_INTERFACE - r0, r1 - Y_INTERFACE
    lo, hi = min(c0, c1), max(c0, c1)
    for _ in range(100):
        x = 0.5 * (lo + hi)
        slope = s_a * (x - c0) / np.hypot(x - c0, h0) - s_b * (c1 - x) / np.hypot(c1 - x, h1)
        lo, hi = (lo, x) if slope > 0 else (x, hi)
    return 0.5 * (lo + hi)


def _refraction_time(
    s_a: float, s_b: float, src: tuple[float, float], dst: tuple[float, float]
) -> float:
    x = _refraction_col(s_a, s_b, src, dst)
    (r0, c0), (r1, c1) = src, dst
    return float(
        s_a * np.hypot(x - c0, Y_INTERFACE - r0) + s_b * np.hypot(c1 - x, r1 - Y_INTERFACE)
    )


def _densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline resampled every ``spacing`` cells of arc length."""
    seg = np.hypot(*np.diff(points, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    at = np.linspace(0.0, arc[-1], max(int(arc[-1] / spacing), 2))
    return np.column_stack([np.interp(at, arc, points[:, 0]), np.interp(at, arc, points[:, 1])])


def _sin_angle_from_normal(points: np.ndarray) -> float:
    """sin of the angle between a fitted line and the interface normal (the row axis)."""
    centred = points - points.mean(axis=0)
    direction = np.linalg.svd(centred)[2][0]
    return float(abs(direction[1]) / np.hypot(*direction))


@pytest.fixture(scope="module", params=[(1.0, 2.0), (2.0, 1.0)], ids=["A-fast", "A-slow"])
def two_speed(request: pytest.FixtureRequest) -> tuple[float, float, np.ndarray, np.ndarray]:
    s_a, s_b = request.param
    cost = np.full((N, N), s_a)
    cost[101:, :] = s_b
    return s_a, s_b, cost, solve_eikonal(cost, (30, 60)).u[0]


@pytest.mark.parametrize("start", [(180.0, 150.0), (170.0, 120.0), (190.0, 170.0)])
def test_two_speed_path_obeys_snell(
    two_speed: tuple[float, float, np.ndarray, np.ndarray], start: tuple[float, float]
) -> None:
    s_a, s_b, cost, u = two_speed
    src = (30.0, 60.0)
    path = geodesic_path(u, (1.0, 1.0), start, src, cost=cost)
    pts = _densify(path.points, 0.25)
    in_a = pts[pts[:, 0] < Y_INTERFACE - 5]
    in_b = pts[pts[:, 0] > Y_INTERFACE + 5]
    assert len(in_a) > 50 and len(in_b) > 50
    sin_a, sin_b = _sin_angle_from_normal(in_a), _sin_angle_from_normal(in_b)
    # the path really bends: a straight line would have equal angles
    assert abs(sin_a - sin_b) > 0.1
    assert s_a * sin_a == pytest.approx(s_b * sin_b, rel=3e-2)
    # it crosses the interface where the least-time ray does
    k = int(np.flatnonzero((pts[:-1, 0] - Y_INTERFACE) * (pts[1:, 0] - Y_INTERFACE) <= 0)[0])
    t = (Y_INTERFACE - pts[k, 0]) / (pts[k + 1, 0] - pts[k, 0])
    crossing = pts[k, 1] + t * (pts[k + 1, 1] - pts[k, 1])
    assert crossing == pytest.approx(_refraction_col(s_a, s_b, src, start), abs=1.0)
    # its cost agrees with the field at the start and with the analytic time
    assert path.cost == pytest.approx(u[int(start[0]), int(start[1])], rel=1e-2)
    assert path.cost == pytest.approx(_refraction_time(s_a, s_b, src, start), rel=1e-2)


# --------------------------------------------------------------------------- wall with a gap


def test_wall_path_passes_through_the_gap() -> None:
    n = 120
    cost = np.ones((n, n))
    cost[60, :] = np.inf
    cost[60, 90] = 1.0
    src = (20.0, 70.0)
    u = solve_eikonal(cost, src).u[0]
    start = (100.0, 60.0)
    path = geodesic_path(u, (1.0, 1.0), start, src, cost=cost)
    pts = path.points
    in_gap = (np.abs(pts[:, 0] - 60) <= 0.5) & (np.abs(pts[:, 1] - 90) <= 0.5)
    assert in_gap.any()
    cells = np.rint(pts).astype(int)
    assert np.isfinite(cost[cells[:, 0], cells[:, 1]]).all()
    # both straight pieces pass through the gap cell (|dcol| <= |drow|): the shortest
    # path is the two segments via the gap centre, much longer than the blocked line
    via_gap = np.hypot(60 - 20, 90 - 70) + np.hypot(100 - 60, 60 - 90)
    assert via_gap > 1.15 * np.hypot(100 - 20, 60 - 70)
    assert path.length_m == pytest.approx(via_gap, rel=1e-2)
    assert path.cost == pytest.approx(u[100, 60], rel=1e-2)


# --------------------------------------------------------------------------- straight paths and costs


def test_straight_path_length_and_cost() -> None:
    spacing = (2.0, 3.0)  # hx between columns, hy between rows
    path = straight_path((0, 0), (4, 3), spacing)
    assert path.length_m == pytest.approx(np.hypot(3 * 2.0, 4 * 3.0), rel=1e-12)
    assert np.isnan(path.cost)
    np.testing.assert_array_equal(path.points, [[0.0, 0.0], [4.0, 3.0]])
    costed = straight_path((0, 0), (4, 3), spacing, cost=np.full((6, 6), 0.5))
    assert costed.cost == pytest.approx(0.5 * np.hypot(6.0, 12.0), rel=1e-9)


def test_path_cost_of_a_segment_across_known_cells() -> None:
    # column j costs j + 1; a row segment from the centre of column 0 to column 9
    # runs half a cell in each end cell and a full cell in columns 1..8
    cost = np.tile(np.arange(1.0, 11.0), (10, 1))
    expected = 0.5 * 1.0 + sum(range(2, 10)) + 0.5 * 10.0
    c, length = path_cost(cost, (1.0, 1.0), [(5.0, 0.0), (5.0, 9.0)])
    assert length == pytest.approx(9.0)
    assert c == pytest.approx(expected, rel=1e-9)
    c2, length2 = path_cost(cost, (2.0, 1.0), [(5.0, 0.0), (5.0, 9.0)])
    assert (c2, length2) == pytest.approx((2.0 * expected, 18.0), rel=1e-9)


def test_path_cost_of_a_diagonal_polyline() -> None:
    cost = np.ones((6, 6))
    diag = np.array([1.0, 2.0, 5.0, 3.0, 4.0])
    cost[np.arange(5), np.arange(5)] = diag
    # the diagonal from centre (0, 0) to centre (4, 4) only touches diagonal cells
    expected = np.sqrt(2.0) * (0.5 * diag[0] + diag[1:4].sum() + 0.5 * diag[4])
    c, length = path_cost(cost, (1.0, 1.0), [(0.0, 0.0), (2.0, 2.0), (4.0, 4.0)])
    assert length == pytest.approx(4 * np.sqrt(2.0))
    assert c == pytest.approx(expected, rel=1e-9)
    # a zero-length segment adds nothing
    c3, l3 = path_cost(cost, (1.0, 1.0), [(0.0, 0.0), (0.0, 0.0), (4.0, 4.0)])
    assert (c3, l3) == pytest.approx((c, length))


# --------------------------------------------------------------------------- both fields, graph fallback


def test_graph_path_constant_medium_is_the_straight_segment() -> None:
    from swarm.geodesic import graph_path

    cost = np.ones((60, 60))
    a, b = np.array([10.0, 5.0]), np.array([47.0, 52.0])
    path = graph_path(cost, (2.0, 3.0), a, b)
    straight = np.hypot((b[1] - a[1]) * 2.0, (b[0] - a[0]) * 3.0)
    assert path.length_m == pytest.approx(straight, rel=1e-3)
    assert path.cost == pytest.approx(straight, rel=1e-3)
    assert np.array_equal(path.points[0], a) and np.array_equal(path.points[-1], b)


def test_graph_path_goes_through_the_gap_and_refuses_a_closed_wall() -> None:
    from swarm.errors import GeodesicError
    from swarm.geodesic import graph_path

    n = 120
    cost = np.ones((n, n))
    cost[60, :] = np.inf
    cost[60, 90] = 1.0
    path = graph_path(cost, (1.0, 1.0), (100.0, 60.0), (20.0, 70.0), margin=40)
    via_gap = np.hypot(60 - 20, 90 - 70) + np.hypot(100 - 60, 60 - 90)
    assert path.cost == pytest.approx(via_gap, rel=1e-2)
    cost[60, 90] = np.inf
    with pytest.raises(GeodesicError, match="no path"):
        graph_path(cost, (1.0, 1.0), (100.0, 60.0), (20.0, 70.0), margin=40)


def test_between_two_sources_is_the_cheaper_walk_or_the_graph_path() -> None:
    """A real leg of the bundled Florence map where backtracking one field crosses the dry
    gap between two flood patches at the wrong place: 12.6 % over the geodesic distance."""
    from swarm.geodesic import build_cost_map, geodesic_between, load_bundled_map

    fmap = load_bundled_map()
    cost = build_cost_map(fmap.flooded, fmap.water, fmap.nodata)
    sp = (float(fmap.cell_size_m[0]), float(fmap.cell_size_m[1]))
    a, b = (237, 412), (242, 404)
    ua, ub = solve_eikonal(cost, [a, b], spacing=sp).u
    d = 0.5 * (ua[b] + ub[a])
    walked = geodesic_path(ua, sp, b, a, cost=cost)
    assert walked.cost > 1.1 * d  # the failure this guards against
    best = geodesic_between(ua, ub, sp, a, b, cost)
    # 1.4 % over d here; a brute force over two bend points on a quarter-cell lattice finds
    # nothing cheaper (795 vs 787 m), so the rest is the field's own error on 200 m cells
    assert best.cost <= 1.02 * d
    assert np.allclose(best.points[0], a) and np.allclose(best.points[-1], b)
    assert best.cost == pytest.approx(path_cost(cost, sp, best.points)[0])
