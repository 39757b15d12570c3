"""Tests of priors and ensemble sampling (:mod:`swarm.pce.sampling`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import norm

from swarm.errors import InputError
from swarm.pce import Prior, from_xi, sample_priors, to_xi

PRIORS = (
    Prior("manning_n", 0.035, 0.015, "s m^-1/3"),
    Prior("rain_rate", 20.0, 8.0, "mm h^-1"),
    Prior("runoff", 0.6, 0.2, "1"),
)


@pytest.mark.parametrize(
    ("mean", "std"), [(0.0, 0.0), (0.0, -1.0), (0.0, math.nan), (math.inf, 1.0), (0.0, math.inf)]
)
def test_prior_rejects_bad_moments(mean: float, std: float) -> None:
    with pytest.raises(InputError, match="prior 'p'"):
        Prior("p", mean, std, "m")


def test_prior_rejects_empty_name() -> None:
    with pytest.raises(InputError, match="name"):
        Prior("", 1.0, 1.0, "m")


@pytest.mark.parametrize("n", [1, 7, 50])
def test_lhs_hits_every_stratum_once_per_dimension(n: int) -> None:
    params, xi = sample_priors(PRIORS, n, seed=3)
    assert params.shape == xi.shape == (n, 3)
    strata = np.floor(norm.cdf(xi) * n).astype(int)
    for col in strata.T:
        np.testing.assert_array_equal(np.sort(col), np.arange(n))


@pytest.mark.parametrize("method", ["lhs", "random"])
def test_sampling_is_reproducible_by_seed(method: str) -> None:
    a = sample_priors(PRIORS, 20, seed=11, method=method)  # type: ignore[arg-type]
    b = sample_priors(PRIORS, 20, seed=11, method=method)  # type: ignore[arg-type]
    c = sample_priors(PRIORS, 20, seed=12, method=method)  # type: ignore[arg-type]
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])


@pytest.mark.parametrize("method", ["lhs", "random"])
def test_params_are_mean_plus_std_xi(method: str) -> None:
    params, xi = sample_priors(PRIORS, 4000, seed=0, method=method)  # type: ignore[arg-type]
    mean = np.array([p.mean for p in PRIORS])
    std = np.array([p.std for p in PRIORS])
    np.testing.assert_allclose(params, mean + std * xi, rtol=0, atol=1e-14)
    # 4000 standard-normal draws: sample moments within ~5 standard errors.
    np.testing.assert_allclose(xi.mean(axis=0), 0.0, atol=5 / math.sqrt(4000))
    np.testing.assert_allclose(xi.std(axis=0), 1.0, atol=0.06)


def test_to_xi_from_xi_round_trip() -> None:
    params, xi = sample_priors(PRIORS, 9, seed=5)
    np.testing.assert_allclose(to_xi(PRIORS, params), xi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(from_xi(PRIORS, xi), params, rtol=1e-15, atol=0)


def test_bad_arguments_raise_input_error() -> None:
    with pytest.raises(InputError, match="n:"):
        sample_priors(PRIORS, 0, seed=0)
    with pytest.raises(InputError, match="method"):
        sample_priors(PRIORS, 3, seed=0, method="sobol")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="unique"):
        sample_priors((PRIORS[0], PRIORS[0]), 3, seed=0)
    with pytest.raises(InputError, match="at least one"):
        sample_priors((), 3, seed=0)
    with pytest.raises(InputError, match=r"\(n, 3\)"):
        to_xi(PRIORS, np.zeros((4, 2)))
    with pytest.raises(InputError, match="non-finite"):
        from_xi(PRIORS, np.full((1, 3), np.nan))
