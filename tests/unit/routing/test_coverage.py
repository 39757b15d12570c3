"""Tests of the coverage planners (:mod:`swarm.routing.coverage`, ``budgeted``, ``fleet``).

Invariants on small synthetic flood maps: a tour visits every checkpoint once
from the depot, a route's length is the sum of its legs, coverage figures
agree with the covered mask, geodesic legs follow a flooded corridor that
straight legs cut across, a budgeted route keeps to its budget, and a fleet
splits the checkpoints without repeats.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import InfeasibleError, InputError
from swarm.geodesic import ClassCosts, FloodMap
from swarm.geodesic.maps import load_flood_map, write_two_mask_geotiff
from swarm.routing.coverage import (
    CoveragePlan,
    Route,
    coverage_of,
    plan_coverage,
    sample_checkpoints,
)

CELL_M = 30.0
N = 60
TRANSFORM = (CELL_M, 0.0, 500000.0, 0.0, -CELL_M, 4000000.0)


def _flood_map(
    flooded: np.ndarray, water: np.ndarray | None = None, nodata: np.ndarray | None = None
) -> FloodMap:
    shape = flooded.shape
    return FloodMap(
        flooded=flooded,
        water=np.zeros(shape, bool) if water is None else water,
        nodata=np.zeros(shape, bool) if nodata is None else nodata,
        crs="EPSG:32611",
        transform=TRANSFORM,
        cell_size_m=(CELL_M, CELL_M),
        source="",
        layout="masks",
    )


def _corridor_masks() -> tuple[np.ndarray, np.ndarray]:
    """A U-shaped flooded corridor 3 cells wide, a flooded disc, and a river."""
    f = np.zeros((N, N), bool)
    f[8:11, 8:52] = True  # top arm
    f[8:52, 49:52] = True  # right arm
    f[49:52, 8:52] = True  # bottom arm
    rows, cols = np.mgrid[0:N, 0:N]
    f |= (rows - 30) ** 2 + (cols - 25) ** 2 <= 36
    w = np.zeros((N, N), bool)
    w[:, 40] = True
    w &= ~f
    return f, w


#: Corners of the U: the depot is the top-left end, checkpoints the other corners/end.
CORRIDOR_START = (9, 9)
CORRIDOR_CHECKPOINTS = np.array([[9, 50], [50, 50], [50, 9]])


@pytest.fixture(scope="module")
def fmap(tmp_path_factory: pytest.TempPathFactory) -> FloodMap:
    """The corridor map, written as a two-mask GeoTIFF and read back."""
    f, w = _corridor_masks()
    path = tmp_path_factory.mktemp("maps") / "corridor.tif"
    write_two_mask_geotiff(path, f, w, crs="EPSG:32611", transform=TRANSFORM)
    m = load_flood_map(path, layout="masks")
    assert m.cell_size_m == pytest.approx((CELL_M, CELL_M))
    np.testing.assert_array_equal(m.flooded, f)
    return m


@pytest.fixture(scope="module")
def random_plan(fmap: FloodMap) -> CoveragePlan:
    return plan_coverage(fmap, k=8, seed=1)


@pytest.fixture(scope="module")
def corridor_plan(fmap: FloodMap) -> CoveragePlan:
    return plan_coverage(fmap, checkpoints=CORRIDOR_CHECKPOINTS, start=CORRIDOR_START)


def _routes(plan: CoveragePlan) -> list[Route]:
    return [plan.continuous, plan.discrete]


def _metres(poly: np.ndarray) -> float:
    d = np.diff(poly, axis=0)
    return float(np.hypot(d[:, 1] * CELL_M, d[:, 0] * CELL_M).sum())


# --------------------------------------------------------------------------- plan_coverage


def test_checkpoints_are_distinct_flooded_cells(random_plan: CoveragePlan, fmap: FloodMap) -> None:
    pts = random_plan.points
    assert pts.shape == (9, 2)
    assert tuple(pts[0]) == (N // 2, N // 2)  # default depot: the map centre
    assert fmap.flooded[pts[1:, 0], pts[1:, 1]].all()
    assert len({tuple(p) for p in pts.tolist()}) == len(pts)
    assert random_plan.fields.shape == (9, N, N)
    assert (random_plan.eikonal_rounds > 0).all()


@pytest.mark.parametrize("plan_name", ["random_plan", "corridor_plan"])
def test_tours_visit_every_checkpoint_once_from_the_depot(
    plan_name: str, request: pytest.FixtureRequest
) -> None:
    plan: CoveragePlan = request.getfixturevalue(plan_name)
    n = len(plan.points)
    for route in _routes(plan):
        assert route.order[0] == 0
        assert sorted(route.order.tolist()) == list(range(n))
        assert len(route.legs) == n
        for k, leg in enumerate(route.legs):
            a, b = route.order[k], route.order[(k + 1) % n]
            np.testing.assert_allclose(leg.points[0], plan.points[a], atol=1e-9)
            np.testing.assert_allclose(leg.points[-1], plan.points[b], atol=1e-9)
        # the polyline is the legs joined end to end, closed at the depot
        np.testing.assert_allclose(route.polyline[0], plan.points[0])
        np.testing.assert_allclose(route.polyline[-1], plan.points[0])


@pytest.mark.parametrize("plan_name", ["random_plan", "corridor_plan"])
def test_route_distance_is_sum_of_leg_lengths(
    plan_name: str, request: pytest.FixtureRequest
) -> None:
    plan: CoveragePlan = request.getfixturevalue(plan_name)
    for route in _routes(plan):
        legs_m = sum(_metres(leg.points) for leg in route.legs)
        assert route.distance_m == pytest.approx(legs_m, rel=1e-9)
        assert route.distance_m == pytest.approx(_metres(route.polyline), rel=1e-9)
        assert route.distance_cells == pytest.approx(route.distance_m / CELL_M, rel=1e-12)
        assert route.cost == pytest.approx(sum(leg.cost for leg in route.legs), rel=1e-12)
    # the discrete route's legs are the straight segments between its stops
    disc = plan.discrete
    stops = plan.points[np.append(disc.order, 0)].astype(float)
    straight = float(np.hypot(*(np.diff(stops, axis=0).T * CELL_M)).sum())
    assert disc.distance_m == pytest.approx(straight, rel=1e-12)
    assert disc.tsp.length == pytest.approx(straight, rel=1e-9)


@pytest.mark.parametrize("plan_name", ["random_plan", "corridor_plan"])
def test_coverage_figures_agree_with_the_covered_mask(
    plan_name: str, request: pytest.FixtureRequest, fmap: FloodMap
) -> None:
    plan: CoveragePlan = request.getfixturevalue(plan_name)
    for route in _routes(plan):
        n_cov = int(np.count_nonzero(route.covered & fmap.flooded))
        assert route.covered_flooded == n_cov
        assert route.coverage_pct == pytest.approx(100.0 * n_cov / fmap.n_flooded)
        assert 0 < route.coverage_pct <= 100
        # every stop and every polyline vertex lies on a covered cell
        cells = np.rint(route.polyline).astype(int)
        assert route.covered[cells[:, 0], cells[:, 1]].all()
        assert route.covered[plan.points[:, 0], plan.points[:, 1]].all()


def test_continuous_route_follows_the_flooded_corridor(
    corridor_plan: CoveragePlan, fmap: FloodMap
) -> None:
    cont, disc = corridor_plan.continuous, corridor_plan.discrete
    assert cont.coverage_pct >= disc.coverage_pct
    # by construction the corridor holds most of what there is to see
    assert cont.coverage_pct > disc.coverage_pct + 5.0
    # geodesic legs stay on flooded ground; straight legs cross dry land
    cells = np.rint(cont.polyline).astype(int)
    assert fmap.flooded[cells[:, 0], cells[:, 1]].mean() > 0.95
    # and are cheaper under eq. 1 though longer
    assert cont.cost < disc.cost
    assert cont.distance_m > disc.distance_m
    # the geodesic tour is no worse than the discrete order under geodesic costs
    d = corridor_plan.geodesic_matrix
    closed = np.append(disc.order, 0)
    assert cont.tsp.length <= d[closed[:-1], closed[1:]].sum() + 1e-9


def test_footprint_widens_coverage(fmap: FloodMap, random_plan: CoveragePlan) -> None:
    wide = plan_coverage(fmap, k=8, seed=1, footprint=3)
    np.testing.assert_array_equal(wide.points, random_plan.points)
    assert wide.continuous.covered_flooded > random_plan.continuous.covered_flooded
    # a footprint-3 mask contains the footprint-1 mask of the same polyline
    narrow, _ = coverage_of(wide.continuous.polyline, fmap.flooded, 1)
    assert (wide.continuous.covered | ~narrow).all()


def test_coverage_of_a_row_segment() -> None:
    flooded = np.zeros((10, 10), bool)
    flooded[4:7, :] = True
    poly = np.array([[5.0, 2.0], [5.0, 7.0]])
    mask, n = coverage_of(poly, flooded, 1)
    expected = np.zeros((10, 10), bool)
    expected[5, 2:8] = True
    np.testing.assert_array_equal(mask, expected)
    assert n == 6
    mask3, n3 = coverage_of(poly, flooded, 3)
    expected[4:7, 1:9] = True
    np.testing.assert_array_equal(mask3, expected)
    assert n3 == 24
    with pytest.raises(InputError, match="footprint"):
        coverage_of(poly, flooded, 0)


def test_start_errors() -> None:
    f, w = _corridor_masks()
    nodata = np.zeros((N, N), bool)
    nodata[0:3, 0:3] = True
    m = _flood_map(f, w, nodata)
    forbid = ClassCosts.from_weights(nodata="forbidden")
    with pytest.raises(InputError, match="outside"):
        plan_coverage(m, k=2, start=(N, 5))
    with pytest.raises(InputError, match="forbidden"):
        plan_coverage(m, k=2, start=(1, 1), costs=forbid)
    # as dry ground the same cell is a fine depot
    plan = plan_coverage(m, k=2, start=(1, 1))
    assert tuple(plan.points[0]) == (1, 1)


def test_unreachable_checkpoint_raises() -> None:
    f, w = _corridor_masks()
    nodata = np.zeros((N, N), bool)
    nodata[:, 30] = True  # a no-data band splits the map
    f &= ~nodata
    w &= ~nodata
    m = _flood_map(f, w, nodata)
    forbid = ClassCosts.from_weights(nodata="forbidden")
    with pytest.raises(InputError, match="cannot be reached"):
        plan_coverage(m, checkpoints=np.array([[9, 50]]), start=(9, 9), costs=forbid)


# --------------------------------------------------------------------------- sample_checkpoints


def test_sample_checkpoints_draws_distinct_flooded_cells(fmap: FloodMap) -> None:
    cps = sample_checkpoints(fmap, 20, seed=3, exclude=[(9, 9)])
    assert cps.shape == (20, 2)
    assert cps.dtype == np.int64
    assert fmap.flooded[cps[:, 0], cps[:, 1]].all()
    assert len({tuple(p) for p in cps.tolist()}) == 20
    assert (9, 9) not in {tuple(p) for p in cps.tolist()}
    np.testing.assert_array_equal(cps, sample_checkpoints(fmap, 20, seed=3, exclude=[(9, 9)]))
    # all of them when K equals the flooded cells
    every = sample_checkpoints(fmap, fmap.n_flooded)
    assert len({tuple(p) for p in every.tolist()}) == fmap.n_flooded


def test_sample_checkpoints_errors(fmap: FloodMap) -> None:
    with pytest.raises(InputError, match="larger than"):
        sample_checkpoints(fmap, fmap.n_flooded + 1)
    with pytest.raises(InputError, match="larger than"):
        sample_checkpoints(fmap, fmap.n_flooded, exclude=[(9, 9)])
    with pytest.raises(InputError, match="no flooded cell"):
        sample_checkpoints(_flood_map(np.zeros((N, N), bool)), 1)
    with pytest.raises(InputError, match="K must be >= 1"):
        sample_checkpoints(fmap, 0)
    with pytest.raises(InputError, match="no flooded cell"):
        plan_coverage(_flood_map(np.zeros((N, N), bool)), k=1)


# --------------------------------------------------------------------------- budgeted


def test_budgeted_route_keeps_budget_and_covers_at_least_fixed_k(
    random_plan: CoveragePlan, fmap: FloodMap
) -> None:
    from swarm.routing.budgeted import plan_budgeted

    budget = random_plan.continuous.distance_m
    b = plan_budgeted(random_plan, budget_m=budget, seed=0, n_candidates=30)
    assert b.distance_m <= budget
    assert b.budget_m == budget
    assert b.covered_flooded >= random_plan.continuous.covered_flooded
    assert b.order[0] == 0
    assert len(set(b.order.tolist())) == len(b.order)
    # its figures are those of its polyline
    assert b.distance_m == pytest.approx(_metres(b.polyline), rel=1e-9)
    _, n_cov = coverage_of(b.polyline, fmap.flooded, 1)
    assert b.covered_flooded == n_cov
    assert b.coverage_pct == pytest.approx(100.0 * n_cov / fmap.n_flooded)
    np.testing.assert_allclose(b.polyline[0], b.polyline[-1])
    np.testing.assert_allclose(b.polyline[0], random_plan.points[0])


def test_budgeted_errors(random_plan: CoveragePlan) -> None:
    from swarm.routing.budgeted import plan_budgeted

    with pytest.raises(InputError, match="budget"):
        plan_budgeted(random_plan, budget_m=-1.0)
    with pytest.raises(InputError, match="budget"):
        plan_budgeted(random_plan, budget_m=float("nan"))
    with pytest.raises(InfeasibleError):
        plan_budgeted(random_plan, budget_m=1.0, n_candidates=5)  # 1 m: no leg fits


# --------------------------------------------------------------------------- fleet


def test_fleet_of_two_covers_every_checkpoint_exactly_once(
    random_plan: CoveragePlan, fmap: FloodMap
) -> None:
    from swarm.routing.fleet import plan_fleet

    fl = plan_fleet(random_plan, n_uavs=2, seed=0)
    assert len(fl.tours) == 2
    for tour in fl.tours:
        assert tour[0] == 0
    visited = np.concatenate([t[1:] for t in fl.tours])
    assert sorted(visited.tolist()) == list(range(1, len(random_plan.points)))
    assert fl.makespan_m == max(fl.distances_m)
    assert fl.total_m == pytest.approx(sum(fl.distances_m))
    for tour, poly, dist in zip(fl.tours, fl.polylines, fl.distances_m, strict=True):
        if len(tour) > 1:
            assert dist == pytest.approx(_metres(poly), rel=1e-9)
            np.testing.assert_allclose(poly[0], random_plan.points[0])
            np.testing.assert_allclose(poly[-1], random_plan.points[0])
    assert fl.union_coverage_pct >= max(fl.coverage_pct)
    assert fl.lower_bound_cost <= fl.makespan_cost + 1e-9
    with pytest.raises(InputError, match="UAVs"):
        plan_fleet(random_plan, n_uavs=0)
