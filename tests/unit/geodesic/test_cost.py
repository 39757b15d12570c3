"""Tests of the cost map of eq. 1 (:mod:`swarm.geodesic.cost`)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import CostMapError
from swarm.geodesic import ClassCosts, build_cost_map


def _masks() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f = np.zeros((4, 5), dtype=bool)
    w = np.zeros((4, 5), dtype=bool)
    nd = np.zeros((4, 5), dtype=bool)
    f[0, :2] = True
    w[1, :] = True
    nd[3, 4] = True
    return f, w, nd


def test_eq1_default_class_costs() -> None:
    f, w, nd = _masks()
    m = build_cost_map(f, w, nd)
    assert m.dtype == np.float64
    assert m.shape == (4, 5)
    expected = np.ones((4, 5))
    expected[0, :2] = 0.1  # 1 - alpha, alpha = 0.9
    expected[1, :] = 0.7  # 1 - beta, beta = 0.3
    np.testing.assert_allclose(m, expected, rtol=0, atol=1e-15)


def test_from_weights_is_eq1() -> None:
    c = ClassCosts.from_weights(0.5, 0.2)
    assert (c.dry, c.flooded, c.water, c.nodata) == pytest.approx((1.0, 0.5, 0.8, 1.0))
    d, e = ClassCosts.from_weights(), ClassCosts()
    assert (d.dry, d.flooded, d.water, d.nodata) == pytest.approx(
        (e.dry, e.flooded, e.water, e.nodata)
    )
    f, w, _ = _masks()
    m = build_cost_map(f, w, costs=c)
    np.testing.assert_allclose(np.unique(m), [0.5, 0.8, 1.0])


def test_flooded_wins_over_water_on_overlap() -> None:
    f = np.zeros((3, 3), dtype=bool)
    w = np.zeros((3, 3), dtype=bool)
    f[1, :] = True
    w[:, 1] = True  # (1, 1) is both
    m = build_cost_map(f, w)
    assert m[1, 1] == pytest.approx(0.1)
    assert m[0, 1] == pytest.approx(0.7)
    assert m[1, 0] == pytest.approx(0.1)
    assert (m > 0).all()


def test_nodata_dry_or_forbidden() -> None:
    f, w, nd = _masks()
    dry = build_cost_map(f, w, nd, ClassCosts.from_weights(nodata="dry"))
    forbidden = build_cost_map(f, w, nd, ClassCosts.from_weights(nodata="forbidden"))
    assert dry[3, 4] == 1.0
    assert forbidden[3, 4] == np.inf
    # nothing else changes
    keep = ~nd
    np.testing.assert_array_equal(dry[keep], forbidden[keep])
    assert np.isfinite(forbidden[keep]).all()


def test_nodata_never_overrides_flooded_or_water() -> None:
    f, w, _ = _masks()
    nd = np.ones_like(f)
    m = build_cost_map(f, w, nd, ClassCosts.from_weights(nodata="forbidden"))
    np.testing.assert_allclose(m[f], 0.1)
    np.testing.assert_allclose(m[w & ~f], 0.7)
    assert np.isinf(m[~f & ~w]).all()


@pytest.mark.parametrize(
    ("alpha", "beta", "name"),
    [(1.0, 0.3, "alpha"), (1.5, 0.3, "alpha"), (0.9, 1.0, "beta"), (0.9, 2.0, "beta")],
)
def test_weights_at_or_above_one_raise(alpha: float, beta: float, name: str) -> None:
    with pytest.raises(CostMapError, match=rf"{name}.*need {name} < 1"):
        ClassCosts.from_weights(alpha, beta)


@pytest.mark.parametrize(("alpha", "beta", "name"), [(np.nan, 0.3, "alpha"), (0.9, np.inf, "beta")])
def test_non_finite_weights_raise(alpha: float, beta: float, name: str) -> None:
    with pytest.raises(CostMapError, match=rf"{name} must be finite"):
        ClassCosts.from_weights(alpha, beta)


def test_bad_nodata_choice_raises() -> None:
    with pytest.raises(CostMapError, match="nodata"):
        ClassCosts.from_weights(nodata="water")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "value"),
    [("dry", 0.0), ("flooded", -0.1), ("water", np.nan), ("nodata", -np.inf)],
)
def test_custom_costs_must_be_positive(field: str, value: float) -> None:
    f, w, nd = _masks()
    costs = ClassCosts(**{field: value})
    with pytest.raises(CostMapError, match=f"'{field}'"):
        costs.check()
    with pytest.raises(CostMapError, match=f"'{field}'"):
        build_cost_map(f, w, nd, costs)


def test_custom_inf_cost_forbids_a_class() -> None:
    f, w, nd = _masks()
    m = build_cost_map(f, w, nd, ClassCosts(water=np.inf))
    assert np.isinf(m[w]).all()
    assert np.isfinite(m[~w]).all()


def test_mask_shapes_must_match() -> None:
    f, w, nd = _masks()
    with pytest.raises(CostMapError, match="equal"):
        build_cost_map(f, w[:, :3])
    with pytest.raises(CostMapError, match="nodata"):
        build_cost_map(f, w, nd[:2])
    with pytest.raises(CostMapError, match="2-D"):
        build_cost_map(f.ravel(), w.ravel())
