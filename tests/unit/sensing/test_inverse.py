"""The MAP inverse model on the PCE: recovery without noise, bounds that contain the truth."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.sensing.inverse import (
    Observations,
    bilinear_stencil,
    linearised,
    map_estimate,
    membership_bounds,
)
from swarm.sensing.model import VelocitySurrogate
from tests.unit.sensing.test_model import _db


def _observe(sur: VelocitySurrogate, xi: np.ndarray, n: int, seed: int = 0) -> Observations:
    rng = np.random.default_rng(seed)
    t, ny, nx = sur.shape
    steps = rng.integers(0, t, n)
    cells = np.column_stack([rng.integers(0, ny, n), rng.integers(0, nx, n)])
    y = np.array([sur.at(xi, int(s), c[None])[0][0] for s, c in zip(steps, cells, strict=True)])
    return Observations.build(steps, cells, y, 1e-4)


@pytest.mark.parametrize("order", [1, 2])
def test_recovers_the_parameters_without_noise(order: int) -> None:
    sur = VelocitySurrogate(_db(order, seed=3))
    truth = np.array([0.8, -0.5, 1.3])
    obs = _observe(sur, truth, 25)
    est = map_estimate(sur, obs, model_error_scale=0.0, iterations=20, tol=1e-10)
    assert np.allclose(est.xi, truth, atol=1e-4)
    assert est.cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(est.cov) > 0)


def test_linearisation_is_exact_at_the_point() -> None:
    sur = VelocitySurrogate(_db(2, seed=1))
    xi = np.array([0.3, 0.1, -0.2])
    obs = _observe(sur, xi, 6)
    a, r, _ = linearised(sur, obs, xi, model_error_scale=0.0)
    assert np.allclose(a @ xi, r, atol=1e-9)  # y = intercept + A xi at xi itself


def test_bilinear_stencil_weights_and_clamping() -> None:
    corners, w = bilinear_stencil([[2.0, 3.0], [2.25, 3.5], [-1.0, 9.7]], 5, 10)
    assert np.allclose(w.sum(axis=1), 1.0)
    # on a centre: that cell alone
    assert w[0] @ (corners[0] == [2, 3]).all(axis=1) == pytest.approx(1.0)
    # between four centres: the textbook weights
    got = {tuple(c): wt for c, wt in zip(corners[1].tolist(), w[1], strict=True)}
    assert got == pytest.approx({(2, 3): 0.375, (2, 4): 0.375, (3, 3): 0.125, (3, 4): 0.125})
    # outside the grid: clamped to the nearest centre (row 0, col 9)
    assert (
        (corners[2] >= 0).all() and (corners[2][:, 0] < 5).all() and (corners[2][:, 1] < 10).all()
    )
    assert sum(wt for c, wt in zip(corners[2].tolist(), w[2], strict=True) if c == [0, 9]) == (
        pytest.approx(1.0)
    )


def test_positions_read_the_model_bilinearly() -> None:
    """On a centre a position is its cell; half-way it is the mean of the neighbours."""
    sur = VelocitySurrogate(_db(2, seed=4))
    xi = np.array([0.2, -0.4, 0.6])
    cells = np.array([[1, 1], [1, 1]])
    pos = np.array([[1.0, 1.0], [1.0, 1.5]])
    obs = Observations.build([1, 1], cells, np.zeros((2, 2)), 0.05, pos=pos)
    a, r, sm = linearised(sur, obs, xi)
    pred = (a @ xi - r).reshape(2, 2)  # the model at xi (y = 0)
    v, _ = sur.at(xi, 1, [[1, 1], [1, 2]])
    assert np.allclose(pred[0], v[0], atol=1e-12)
    assert np.allclose(pred[1], 0.5 * (v[0] + v[1]), atol=1e-12)
    s = sur.model_sigma(1, [[1, 1], [1, 2]])
    assert np.allclose(sm.reshape(2, 2)[1], 0.5 * (s[0] + s[1]))
    with pytest.raises(InputError, match="positions"):
        Observations.build([1], [[1, 1]], [[0, 0]], 0.05, pos=[[np.nan, 1.0]])


def test_membership_contains_the_truth_and_prior_without_data() -> None:
    sur = VelocitySurrogate(_db(1, seed=2))
    truth = np.array([-1.0, 0.4, 0.9])
    rng = np.random.default_rng(5)
    obs0 = _observe(sur, truth, 12)
    noisy = Observations.build(
        obs0.steps, obs0.cells, obs0.y + rng.uniform(-0.05, 0.05, obs0.y.shape), 0.05
    )
    est = map_estimate(sur, noisy, model_error_scale=0.0)
    b = membership_bounds(sur, noisy, est.xi, model_error_scale=0.0)
    assert b.inflation == 1.0
    assert np.all(b.lower <= truth + 1e-9) and np.all(truth <= b.upper + 1e-9)
    empty = Observations.build([], [], [], 0.05)
    prior = map_estimate(sur, empty)
    assert np.allclose(prior.xi, 0) and np.allclose(prior.cov, np.eye(3)) and prior.regularised
    assert np.allclose(membership_bounds(sur, empty, prior.xi).width, 8.0)


def test_bad_observations() -> None:
    sur = VelocitySurrogate(_db(1))
    with pytest.raises(InputError, match="> 0"):
        Observations.build([0], [[0, 0]], [[0.1, 0.2]], 0.0)
    with pytest.raises(InputError, match="NaN"):
        Observations.build([0], [[0, 0]], [[np.nan, 0.2]], 0.1)
    with pytest.raises(InputError, match="grid"):
        map_estimate(sur, Observations.build([0], [[9, 0]], [[0.1, 0.2]], 0.1))
    with pytest.raises(InputError, match="step"):
        map_estimate(sur, Observations.build([7], [[0, 0]], [[0.1, 0.2]], 0.1))
