"""Tests of Hermite PCE fitting (:mod:`swarm.pce.expansion`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial.hermite_e import hermegauss

from swarm.errors import InputError
from swarm.pce import (
    PCE,
    Prior,
    basis_norms,
    design_matrix,
    fit_pce,
    hermite_he,
    holdout_error,
    multi_indices,
    n_terms,
    sample_priors,
    to_xi,
)

PRIORS = (
    Prior("manning_n", 0.035, 0.015, "s m^-1/3"),
    Prior("rain_rate", 20.0, 8.0, "mm h^-1"),
    Prior("runoff", 0.6, 0.2, "1"),
)
MEAN = np.array([p.mean for p in PRIORS])
STD = np.array([p.std for p in PRIORS])
SHAPE = (4, 3, 5)  # (T, ny, nx)


def _gauss(nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Hermite nodes and weights for the standard normal density."""
    x, w = hermegauss(nodes)
    return x, w / math.sqrt(2.0 * math.pi)


@pytest.mark.parametrize(("k", "p"), [(1, 0), (1, 4), (2, 2), (3, 1), (3, 3), (5, 2), (6, 4)])
def test_multi_index_count_and_order(k: int, p: int) -> None:
    idx = multi_indices(k, p)
    assert idx.shape == (math.comb(k + p, p), k) == (n_terms(k, p), k)
    assert idx.dtype == np.int64
    assert len({tuple(r) for r in idx}) == idx.shape[0]
    deg = idx.sum(axis=1)
    assert np.all(np.diff(deg) >= 0) and deg.max() == p and np.all(idx >= 0)
    for d in range(p + 1):  # descending lexicographic inside each degree
        rows = [tuple(r) for r in idx[deg == d]]
        assert rows == sorted(rows, reverse=True)
    if p >= 1:
        np.testing.assert_array_equal(idx[1 : k + 1], np.eye(k, dtype=np.int64))


def test_multi_index_example() -> None:
    expected = [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]
    assert [tuple(r) for r in multi_indices(2, 2)] == expected


def test_hermite_closed_forms() -> None:
    x = np.linspace(-3, 3, 13)
    h = hermite_he(x, 4)
    assert h.shape == (13, 5)
    np.testing.assert_allclose(h[:, 2], x**2 - 1, atol=1e-12)
    np.testing.assert_allclose(h[:, 3], x**3 - 3 * x, atol=1e-12)
    np.testing.assert_allclose(h[:, 4], x**4 - 6 * x**2 + 3, atol=1e-11)


def test_hermite_orthogonality_under_standard_normal() -> None:
    x, w = _gauss(20)  # exact for polynomial degree <= 39
    h = hermite_he(x, 8)
    gram = (h * w[:, None]).T @ h
    expected = np.diag([math.factorial(n) for n in range(9)]).astype(float)
    np.testing.assert_allclose(gram, expected, rtol=1e-10, atol=1e-9)


def test_multivariate_basis_orthogonal_with_norms() -> None:
    x, w = _gauss(8)
    gx, gy = np.meshgrid(x, x, indexing="ij")
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    wts = np.outer(w, w).ravel()
    a = design_matrix(pts, 3)
    gram = (a * wts[:, None]).T @ a
    np.testing.assert_allclose(gram, np.diag(basis_norms(multi_indices(2, 3))), atol=1e-10)


def _linear_truth(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=SHAPE), rng.normal(size=(3, *SHAPE))


def _linear_model(alpha: np.ndarray, v0: np.ndarray, c: np.ndarray) -> np.ndarray:
    return v0[None] + np.einsum("nk,k...->n...", alpha, c)


def test_order1_recovers_linear_model_exactly() -> None:
    v0, c = _linear_truth(1)
    params, xi = sample_priors(PRIORS, 12, seed=2)
    pce = fit_pce(xi, _linear_model(params, v0, c), 1, transform=PRIORS)
    assert pce.coef.shape == (4, *SHAPE) and pce.output_shape == SHAPE
    # In xi: coef_0 = v0 + c . mean, coef_k = c_k std_k.
    np.testing.assert_allclose(pce.coef[0], v0 + np.einsum("k,k...->...", MEAN, c), atol=1e-10)
    np.testing.assert_allclose(pce.coef[1:], c * STD[:, None, None, None], atol=1e-10)
    # Physical-unit form of eq. 5 gives the truth back.
    lv0, lc = pce.linear_coefficients()
    assert lv0.shape == SHAPE and lc.shape == (3, *SHAPE)
    np.testing.assert_allclose(lv0, v0, atol=1e-10)
    np.testing.assert_allclose(lc, c, atol=1e-10)
    # and v = v0 + c^T alpha reproduces the model at new parameters.
    new, new_xi = sample_priors(PRIORS, 6, seed=99, method="random")
    np.testing.assert_allclose(_linear_model(new, lv0, lc), _linear_model(new, v0, c), atol=1e-9)
    np.testing.assert_allclose(pce.evaluate(new_xi), _linear_model(new, v0, c), atol=1e-10)
    # Moments: mean = v(mean alpha), variance = sum_k c_k^2 std_k^2.
    np.testing.assert_allclose(pce.mean, v0 + np.einsum("k,k...->...", MEAN, c), atol=1e-10)
    np.testing.assert_allclose(
        pce.variance, np.einsum("k,k...->...", STD**2, c**2), rtol=1e-10, atol=1e-12
    )


def test_order1_linear_coefficients_formula() -> None:
    rng = np.random.default_rng(4)
    coef = rng.normal(size=(4, 2, 3))
    pce = PCE(order=1, indices=multi_indices(3, 1), coef=coef, priors=PRIORS)
    v0, c = pce.linear_coefficients()
    np.testing.assert_allclose(c, coef[1:] / STD[:, None, None], rtol=1e-14)
    np.testing.assert_allclose(
        v0, coef[0] - np.einsum("k,k...->...", MEAN / STD, coef[1:]), rtol=1e-13
    )


def _quadratic_model(alpha: np.ndarray, seed: int) -> np.ndarray:
    """A full quadratic in the physical parameters, per output cell."""
    rng = np.random.default_rng(seed)
    z = (alpha - MEAN) / STD  # keep the terms O(1)
    a0 = rng.normal(size=SHAPE)
    a1 = rng.normal(size=(3, *SHAPE))
    a2 = rng.normal(size=(3, 3, *SHAPE))
    return (
        a0[None]
        + np.einsum("nk,k...->n...", z, a1)
        + np.einsum("nk,nl,kl...->n...", z, z, a2)
        + 0.1 * np.einsum("nk,k...->n...", alpha, a1)
    )


def test_order2_recovers_quadratic_model() -> None:
    params, xi = sample_priors(PRIORS, 25, seed=6)
    test_params, test_xi = sample_priors(PRIORS, 10, seed=7, method="random")
    pce2 = fit_pce(xi, _quadratic_model(params, 3), 2, transform=PRIORS)
    err2 = holdout_error(pce2, test_xi, _quadratic_model(test_params, 3))
    assert err2.overall < 1e-12
    assert err2.per_step.shape == (4,) and np.all(err2.per_step < 1e-12)
    pce1 = fit_pce(xi, _quadratic_model(params, 3), 1)
    assert holdout_error(pce1, test_xi, _quadratic_model(test_params, 3)).overall > 0.05


def test_order2_linearisation_is_gradient_at_prior_mean() -> None:
    params, xi = sample_priors(PRIORS, 25, seed=8)
    pce = fit_pce(xi, _quadratic_model(params, 5), 2, transform=PRIORS)
    v0, c = pce.linear_coefficients()
    h = 1e-4 * STD

    def v(alpha: np.ndarray) -> np.ndarray:
        return pce.evaluate(to_xi(PRIORS, alpha[None]))[0]

    fd = np.stack(
        [
            (v(MEAN + h[k] * np.eye(3)[k]) - v(MEAN - h[k] * np.eye(3)[k])) / (2 * h[k])
            for k in range(3)
        ]
    )
    np.testing.assert_allclose(
        c * STD[:, None, None, None], fd * STD[:, None, None, None], atol=1e-7
    )
    np.testing.assert_allclose(v0 + np.einsum("k,k...->...", MEAN, c), v(MEAN), atol=1e-10)


def test_known_expansion_moments() -> None:
    # v = 2 + 3 He1(xi1) + 0.5 He2(xi2): mean 2, variance 9 * 1! + 0.25 * 2! = 9.5.
    idx = multi_indices(2, 2)  # (0,0) (1,0) (0,1) (2,0) (1,1) (0,2)
    coef = np.array([2.0, 3.0, 0.0, 0.0, 0.0, 0.5])[:, None]
    pce = PCE(order=2, indices=idx, coef=coef)
    assert pce.mean[0] == pytest.approx(2.0)
    assert pce.variance[0] == pytest.approx(9.5)
    xi = np.random.default_rng(0).standard_normal((200_000, 2))
    vals = pce.evaluate(xi)[:, 0]
    assert vals.mean() == pytest.approx(2.0, abs=0.05)
    assert vals.var() == pytest.approx(9.5, rel=0.03)
    assert pce.evaluate(np.array([1.0, 2.0]))[0] == pytest.approx(2 + 3 * 1 + 0.5 * (4 - 1))


def test_too_few_members_names_both_numbers() -> None:
    _, xi = sample_priors(PRIORS, 9, seed=0)
    with pytest.raises(InputError, match=r"9 ensemble members for 10 polynomial terms"):
        fit_pce(xi, np.zeros((9, 2)), 2)


def test_degenerate_samples_rejected() -> None:
    xi = np.repeat(np.array([[0.1, 0.2, 0.3], [1.0, -1.0, 0.5]]), 3, axis=0)
    with pytest.raises(InputError, match="rank"):
        fit_pce(xi, np.zeros((6, 2)), 1)


def test_fit_input_checks() -> None:
    _, xi = sample_priors(PRIORS, 8, seed=0)
    with pytest.raises(InputError, match="leading axis of 8"):
        fit_pce(xi, np.zeros((7, 2)), 1)
    bad = np.zeros((8, 2))
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match="1 non-finite"):
        fit_pce(xi, bad, 1)
    with pytest.raises(InputError, match="order"):
        fit_pce(xi, np.zeros((8, 2)), -1)
    pce = fit_pce(xi, np.zeros((8, 2)), 1)
    with pytest.raises(InputError, match="no priors"):
        pce.linear_coefficients()


def _exact_pce() -> tuple[PCE, np.ndarray, np.ndarray]:
    v0, c = _linear_truth(9)
    params, xi = sample_priors(PRIORS, 12, seed=10)
    pce = fit_pce(xi, _linear_model(params, v0, c), 1, transform=PRIORS)
    tp, txi = sample_priors(PRIORS, 5, seed=11, method="random")
    return pce, txi, _linear_model(tp, v0, c)


def test_holdout_error_of_known_perturbation() -> None:
    pce, txi, truth = _exact_pce()
    eps = np.array([0.0, 0.1, -0.2, 0.05])
    # The "true" outputs are the exact ones scaled per step: pred = true / (1 + eps).
    true = truth * (1 + eps)[None, :, None, None]
    err = holdout_error(pce, txi, true)
    np.testing.assert_allclose(err.per_step, np.abs(eps) / (1 + eps), rtol=1e-9, atol=1e-12)
    sq = np.sum(truth**2, axis=(0, 2, 3))
    overall = math.sqrt(np.sum(eps**2 * sq) / np.sum((1 + eps) ** 2 * sq))
    assert err.overall == pytest.approx(overall, rel=1e-9)
    assert err.masked_overall is None and err.masked_per_step is None


def test_holdout_error_with_mask() -> None:
    pce, txi, truth = _exact_pce()
    mask = np.zeros(SHAPE[1:], dtype=bool)  # (ny, nx), broadcast over steps
    mask[1:, 2:] = True
    true = truth.copy()
    true[:, :, ~mask] += 0.3  # error only outside the mask
    err = holdout_error(pce, txi, true, mask=mask)
    assert err.masked_overall is not None and err.masked_per_step is not None
    assert err.masked_overall < 1e-12 and np.all(err.masked_per_step < 1e-12)
    assert err.overall > 0.01
    d = 0.3 * np.sqrt((~mask).sum() * 5)
    np.testing.assert_allclose(
        err.per_step, d / np.sqrt(np.sum(true**2, axis=(0, 2, 3))), rtol=1e-9
    )
    # Zero reference on the mask: the relative error is undefined (NaN).
    true[:, 0][:, mask] = 0.0
    err0 = holdout_error(pce, txi, true, mask=mask)
    assert err0.masked_per_step is not None
    assert np.isnan(err0.masked_per_step[0]) and np.isfinite(err0.masked_per_step[1])


def test_holdout_error_input_checks() -> None:
    pce, txi, truth = _exact_pce()
    with pytest.raises(InputError, match="outputs_test"):
        holdout_error(pce, txi, truth[:, :2])
    with pytest.raises(InputError, match="boolean"):
        holdout_error(pce, txi, truth, mask=np.ones(SHAPE[1:]))
    with pytest.raises(InputError, match="broadcast"):
        holdout_error(pce, txi, truth, mask=np.ones((2, 2), dtype=bool))
