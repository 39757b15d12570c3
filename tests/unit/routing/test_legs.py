"""Legs between drops: geodesic over the flood estimate when it fits the budget."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.geodesic.cost import build_cost_map
from swarm.geodesic.eikonal import solve_eikonal
from swarm.geodesic.paths import geodesic_path
from swarm.routing.coverage import coverage_of
from swarm.routing.legs import extend_leg, plan_leg


def _band() -> np.ndarray:
    f = np.zeros((30, 30), dtype=bool)
    f[6:9, 2:28] = True  # a flooded band north of the straight line
    return f


def test_geodesic_follows_the_flood_when_it_fits() -> None:
    f = _band()
    leg = plan_leg(f, (15, 2), (15, 27), (10.0, 10.0), budget_m=500.0)
    assert leg.geodesic
    assert leg.flooded_cells > leg.straight_flooded_cells == 0
    assert leg.straight_length_m == pytest.approx(250.0)
    assert 250.0 < leg.length_m <= 500.0
    assert np.allclose(leg.points[0], (15, 2)) and np.allclose(leg.points[-1], (15, 27))


def test_straight_when_the_budget_is_short() -> None:
    leg = plan_leg(_band(), (15, 2), (15, 27), (10.0, 10.0), budget_m=260.0)
    assert not leg.geodesic and leg.length_m == pytest.approx(250.0)
    assert leg.points.shape == (2, 2)


def test_degenerate_and_bad_legs() -> None:
    f = _band()
    same = plan_leg(f, (7, 5), (7, 5), (10.0, 10.0), budget_m=100.0)
    assert same.length_m == 0.0 and same.flooded_cells == 1
    with pytest.raises(InputError, match="outside"):
        plan_leg(f, (40, 0), (1, 1), (10.0, 10.0), budget_m=100.0)
    with pytest.raises(InputError, match="budget"):
        plan_leg(f, (1, 1), (2, 2), (10.0, 10.0), budget_m=-1.0)


def _blobs() -> np.ndarray:
    f = np.zeros((24, 24), dtype=bool)
    f[2:5, 10:13] = True  # a pond north of the straight leg
    f[19:22, 4:7] = True  # and one south-west, further away
    return f


def test_extension_visits_flood_off_the_leg_within_the_budget() -> None:
    f = _blobs()
    plain = plan_leg(f, (12, 2), (12, 21), (10.0, 10.0), budget_m=600.0)
    ext = extend_leg(f, (12, 2), (12, 21), (10.0, 10.0), budget_m=600.0, max_via=3)
    assert plain.flooded_cells == 0  # the plain leg inspects nothing here
    assert ext.flooded_cells > 0 and ext.via
    assert ext.length_m <= 600.0 + 1e-9
    assert np.allclose(ext.points[0], (12, 2)) and np.allclose(ext.points[-1], (12, 21))
    # the reported figures are those of the polyline returned
    _, n = coverage_of(ext.points, f, 1)
    assert n == ext.flooded_cells
    steps = np.hypot(np.diff(ext.points[:, 0]) * 10.0, np.diff(ext.points[:, 1]) * 10.0)
    assert steps.sum() == pytest.approx(ext.length_m, rel=1e-6)
    # each via point is a flooded cell on the path
    for r, c in ext.via:
        assert f[r, c] and np.min(np.hypot(*(ext.points - (r, c)).T)) < 0.51


def test_no_spare_budget_is_the_plain_leg() -> None:
    f = _blobs()
    plain = plan_leg(f, (12, 2), (12, 21), (10.0, 10.0), budget_m=195.0)
    ext = extend_leg(f, (12, 2), (12, 21), (10.0, 10.0), budget_m=195.0)
    assert ext.via == () and ext.length_m == plain.length_m
    assert np.array_equal(ext.points, plain.points)


def test_one_checkpoint_matches_brute_force_over_every_flooded_cell() -> None:
    """With every candidate allowed, the first round finds the best single detour."""
    f = _blobs()
    start, end, h, budget = (12, 2), (12, 21), (10.0, 10.0), 420.0
    ext = extend_leg(f, start, end, h, budget_m=budget, max_via=1, n_candidates=10_000)
    cost = build_cost_map(f, np.zeros_like(f))
    u_end = solve_eikonal(cost, np.array([end], float), spacing=h).u[0]
    best = plan_leg(f, start, end, h, budget_m=budget).flooded_cells
    for r, c in zip(*np.nonzero(f), strict=True):
        u_c = solve_eikonal(cost, np.array([(r, c)], float), spacing=h).u[0]
        a = geodesic_path(u_c, h, start, (r, c), cost=cost)
        b = geodesic_path(u_end, h, (r, c), end, cost=cost)
        if a.length_m + b.length_m <= budget:
            _, n = coverage_of(np.concatenate([a.points, b.points[1:]]), f, 1)
            best = max(best, n)
    assert ext.flooded_cells == best


def test_bad_extension_settings() -> None:
    with pytest.raises(InputError, match="max_via"):
        extend_leg(_blobs(), (1, 1), (2, 2), (10.0, 10.0), budget_m=100.0, max_via=-1)
