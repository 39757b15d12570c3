"""Tests of parallel ensemble runs (:mod:`swarm.pce.ensemble`)."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from functools import partial

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.pce import PCEError, fit_pce, run_ensemble, sample_priors
from swarm.pce.sampling import Prior


def toy_model(params: np.ndarray, *, scale: float = 1.0) -> dict[str, np.ndarray]:
    """A small picklable model: a (2, 3) field and a (4,) profile per member."""
    return {
        "field": scale * params.sum() * np.ones((2, 3)),
        "profile": scale * params[0] * np.arange(4.0),
    }


def failing_model(params: np.ndarray) -> dict[str, np.ndarray]:
    """Fails for a negative first parameter."""
    if params[0] < 0:
        raise ValueError("negative depth")
    return toy_model(params)


PARAMS = np.array([[1.0, 2.0], [3.0, -1.0], [0.5, 0.5], [2.0, 2.0]])


def _check(out: dict[str, np.ndarray], params: np.ndarray, scale: float = 1.0) -> None:
    assert set(out) == {"field", "profile"}
    assert out["field"].shape == (len(params), 2, 3) and out["profile"].shape == (len(params), 4)
    for i, p in enumerate(params):
        np.testing.assert_array_equal(out["field"][i], scale * p.sum())
        np.testing.assert_array_equal(out["profile"][i], scale * p[0] * np.arange(4.0))


def test_thread_pool_preserves_member_order_under_reversed_completion() -> None:
    n = len(PARAMS)
    done = [threading.Event() for _ in range(n + 1)]
    done[n].set()
    calls: dict[float, int] = {float(p[0] * 10 + p[1]): i for i, p in enumerate(PARAMS)}
    finished: list[int] = []

    def model(params: np.ndarray) -> dict[str, np.ndarray]:
        i = calls[float(params[0] * 10 + params[1])]
        assert done[i + 1].wait(timeout=10)  # member i finishes after member i + 1
        finished.append(i)
        done[i].set()
        return toy_model(params)

    with ThreadPoolExecutor(max_workers=n) as pool:
        out = run_ensemble(model, PARAMS, executor=pool, progress=False)
    assert finished == [3, 2, 1, 0]
    _check(out, PARAMS)


def test_default_process_pool_with_partial() -> None:
    out = run_ensemble(partial(toy_model, scale=2.0), PARAMS[:3], progress=False)
    _check(out, PARAMS[:3], scale=2.0)


def test_failing_member_names_index_and_params() -> None:
    params = PARAMS.copy()
    params[2, 0] = -0.25
    with ThreadPoolExecutor(max_workers=2) as pool:
        with pytest.raises(
            PCEError, match=r"member 2 \(params \[-0.25, 0.5\]\).*negative depth"
        ) as e:
            run_ensemble(failing_model, params, executor=pool, progress=False)
    assert isinstance(e.value.__cause__, ValueError)


def test_failing_member_in_process_pool() -> None:
    params = PARAMS[:2].copy()
    params[1, 0] = -1.0
    with pytest.raises(PCEError, match=r"member 1 \(params \[-1, -1\]\)"):
        run_ensemble(failing_model, params, progress=False)


def test_inconsistent_outputs_rejected() -> None:
    def model(params: np.ndarray) -> dict[str, np.ndarray]:
        return {"v": np.zeros(3 if params[0] > 2 else 2)}

    with ThreadPoolExecutor(max_workers=1) as pool:
        with pytest.raises(PCEError, match="shape"):
            run_ensemble(model, PARAMS, executor=pool, progress=False)
    with ThreadPoolExecutor(max_workers=1) as pool, pytest.raises(InputError, match=r"\(n, k\)"):
        run_ensemble(toy_model, np.ones(3), executor=pool, progress=False)


def test_ensemble_to_expansion() -> None:
    priors = (Prior("a", 1.0, 0.5, "1"), Prior("b", -2.0, 1.0, "1"))
    params, xi = sample_priors(priors, 6, seed=0)
    with ThreadPoolExecutor(max_workers=2) as pool:
        out = run_ensemble(toy_model, params, executor=pool, progress=False)
    pce = fit_pce(xi, out["field"], 1, transform=priors)
    v0, c = pce.linear_coefficients()
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(c, 1.0, atol=1e-12)  # field = a + b
