"""Legs between drops: geodesic over the flood estimate when it fits the budget."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.routing.legs import plan_leg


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
