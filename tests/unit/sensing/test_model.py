"""The linear measurement model: values and Jacobians of the database's PCE."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.pce.database import CoefficientDatabase, GridInfo
from swarm.pce.expansion import HoldoutError, multi_indices
from swarm.pce.sampling import Prior
from swarm.sensing.model import linear_model


def _db(order: int, seed: int = 0) -> CoefficientDatabase:
    rng = np.random.default_rng(seed)
    priors = tuple(Prior(f"p{i}", 1.0 + i, 0.1 * (i + 1), "u") for i in range(3))
    idx = multi_indices(3, order)
    shape = (idx.shape[0], 4, 3, 5)
    coef = {v: rng.normal(size=shape).astype(np.float32) for v in ("vx", "vy")}
    hold = {
        "vx": HoldoutError(overall=0.1, per_step=np.array([0.1, 0.2, 0.1, 0.05])),
        "vy": HoldoutError(
            overall=0.1,
            per_step=np.array([0.1, 0.1, 0.1, 0.1]),
            masked_overall=0.3,
            masked_per_step=np.array([0.3, np.nan, 0.1, 0.1]),
        ),
    }
    grid = GridInfo(ny=3, nx=5, dx_m=10.0, dy_m=-10.0, crs="EPSG:32611", origin=(0.0, 0.0))
    return CoefficientDatabase(
        grid=grid, times_s=np.arange(1, 5) * 90.0, priors=priors, order=order,
        indices=idx, coef=coef, members=40, holdout=hold,
    )  # fmt: skip


@pytest.mark.parametrize("order", [1, 2, 3])
def test_values_and_jacobian_match_the_expansion(order: int) -> None:
    db = _db(order)
    xi0 = np.array([0.3, -0.7, 1.1])
    lm = linear_model(db, xi0)
    px, py = db.pce("vx"), db.pce("vy")
    assert np.allclose(lm.v0[..., 0], px.evaluate(xi0), atol=1e-5)
    assert np.allclose(lm.v0[..., 1], py.evaluate(xi0), atol=1e-5)
    h = 1e-5
    for q in range(3):
        e = np.zeros(3)
        e[q] = h
        fd = (px.evaluate(xi0 + e) - px.evaluate(xi0 - e)) / (2 * h)
        assert np.allclose(lm.jac[..., 0, q], fd, atol=1e-4)


def test_first_order_is_exact_and_intercept_consistent() -> None:
    db = _db(1)
    lm = linear_model(db, np.array([0.5, 0.0, -1.0]))
    cells = np.array([[0, 0], [2, 4], [1, 3]])
    xi = np.array([-1.2, 0.4, 2.0])
    pred = lm.intercept(2, cells) + lm.rows(2, cells) @ xi
    truth = np.stack([db.pce(v).evaluate(xi)[2][cells[:, 0], cells[:, 1]] for v in ("vx", "vy")], 1)
    assert np.allclose(pred, truth, atol=1e-5)


def test_model_error_uses_the_worst_holdout_per_step() -> None:
    db = _db(1)
    lm = linear_model(db)
    c = {v: db.coef[v].astype(float) for v in ("vx", "vy")}
    ms = np.mean([c[v][0] ** 2 + (c[v][1:] ** 2).sum(0) for v in ("vx", "vy")], axis=0)
    rel = np.array([0.3, 0.2, 0.1, 0.1])  # max of vx per-step and vy masked (NaN -> 0)
    assert np.allclose(lm.sigma_model, rel[:, None, None] * np.sqrt(ms), rtol=1e-5)


def test_bad_inputs() -> None:
    db = _db(1)
    with pytest.raises(InputError):
        linear_model(db, [0.0, 1.0])
    with pytest.raises(InputError):
        linear_model(db, [0.0, np.nan, 1.0])
    with pytest.raises(InputError):
        linear_model(db).rows(4, [[0, 0]])


def test_surrogate_matches_the_full_linearisation() -> None:
    from swarm.sensing.model import VelocitySurrogate

    db = _db(2)
    xi = np.array([0.2, -1.0, 0.5])
    lm = linear_model(db, xi)
    sur = VelocitySurrogate(db)
    cells = np.array([[0, 0], [2, 4], [1, 3], [1, 3]])
    v, jac = sur.at(xi, 3, cells)
    assert np.allclose(v, lm.v0[3, cells[:, 0], cells[:, 1]])
    assert np.allclose(jac, lm.rows(3, cells))
    assert np.allclose(sur.model_sigma(3, cells), lm.model_sigma(3, cells))
    with pytest.raises(InputError):
        sur.at(xi, 9, cells)


def test_model_error_from_error_maps_takes_the_neighbourhood_max() -> None:
    base = _db(1)
    ex = np.zeros((4, 3, 5))
    ex[1, 0, 0] = 0.2  # one bad cell at step 1
    ey = np.full((4, 3, 5), 0.01)
    db = CoefficientDatabase(
        grid=base.grid, times_s=base.times_s, priors=base.priors, order=1,
        indices=base.indices, coef=base.coef, members=40, holdout=base.holdout,
        error_maps={"vx": ex, "vy": ey},
    )  # fmt: skip
    sm = linear_model(db).sigma_model
    bad = np.sqrt(0.5 * (0.2**2 + 0.01**2))
    assert np.isclose(sm[1, 1, 1], bad, rtol=1e-5) and np.isclose(sm[1, 0, 0], bad, rtol=1e-5)
    assert np.isclose(sm[1, 2, 4], np.sqrt(0.5 * 0.01**2), rtol=1e-5)  # far from it
    assert np.isclose(sm[0, 0, 0], np.sqrt(0.5 * 0.01**2), rtol=1e-5)  # other step
