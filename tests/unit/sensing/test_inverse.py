"""The MAP inverse model on the PCE: recovery without noise, bounds that contain the truth."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.sensing.inverse import Observations, linearised, map_estimate, membership_bounds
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
