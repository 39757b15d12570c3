"""The local surrogate and the draft rule: no drop is planned where the water is too shallow."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from swarm.errors import InputError
from swarm.sensing.local import LocalSurrogate, dry_mask, plan_wet_step
from swarm.sensing.measurement import MeasurementModel
from swarm.sensing.posterior import ModelError, fit_local
from swarm.sensing.step import PlanSettings

K, T, NY, NX = 3, 5, 12, 14
SPACING = (40.0, 30.0)


def _fields(pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """A channel along the middle rows: deep there, dry at the edges; linear in xi."""
    rows = np.arange(NY)[:, None] * np.ones((1, NX))
    depth = 0.15 - 0.04 * np.abs(rows - NY / 2)  # 0.15 m in the channel, < 0 at the banks
    out = []
    for p in np.atleast_2d(pts):
        f = np.zeros((T, NY, NX, 3))
        f[..., 0] = 0.5 + 0.05 * p[0] + 0.02 * p[1] * rows / NY
        f[..., 1] = 0.1 * p[2] * np.sin(rows)
        f[..., 2] = depth + 0.01 * p[0] - 0.005 * p[1]
        out.append(f)
    return np.stack(out)


def _surrogate(first: int = 1) -> LocalSurrogate:
    fit = fit_local(_fields, np.zeros(K), np.eye(K))
    return fit.surrogate(np.array([0.2, -0.1, 0.3]), ModelError(), first=first, steps=3)


def test_the_local_surrogate_reads_the_fit_at_any_point() -> None:
    sur = _surrogate()
    x = np.array([0.5, 0.4, -0.6])
    cells = np.array([[6, 3], [2, 10]])
    v, jac = sur.at(x, 2, cells)
    want = _fields(x[None])[0][2, cells[:, 0], cells[:, 1]]
    assert np.allclose(v, want[:, :2]) and jac.shape == (2, 2, K)
    h, jh = sur.depth_at(x, 2, cells)
    assert np.allclose(h, want[:, 2]) and jh.shape == (2, K)
    assert sur.shape == (4, NY, NX)
    with pytest.raises(InputError, match="outside the local surrogate"):
        sur.at(x, 0, cells)  # before its first step
    assert (sur.model_sigma(2, cells) > 0).all() and (sur.depth_model_sigma(2, cells) > 0).all()


def test_the_dry_mask_is_the_banks_and_grows_with_the_uncertainty() -> None:
    sur = _surrogate()
    xi = sur.xi0
    sure = dry_mask(sur, xi, 1e-6 * np.eye(K), range(1, 2), 0.05)
    unsure = dry_mask(sur, xi, 4.0 * np.eye(K), range(1, 2), 0.05)
    h, _ = sur.depth_at(xi, 1, np.indices((NY, NX)).reshape(2, -1).T)
    assert sure.reshape(-1)[h < 0.05].all()  # shallower than the draft: always dry
    assert not sure[NY // 2].any()  # the channel floats a drifter
    assert unsure.sum() > sure.sum()  # less known, more kept out


def test_plan_wet_step_never_plans_a_drop_in_dry_cells() -> None:
    sur = _surrogate()
    settings = PlanSettings(horizon=2, radius_m=200.0, min_separation_m=50.0, certify=False)
    starts = np.array([[NY // 2, 2], [NY // 2, 11], [0, 6]])  # the third on a dry bank
    cov = 0.1 * np.eye(K)
    wet = plan_wet_step(
        sur, (sur.xi0, cov), starts, settings, step=1, spacing=SPACING,
        measurement=MeasurementModel(depth_error_m=0.02), draft_m=0.05,
    )  # fmt: skip
    assert wet.plan is not None
    dry = dry_mask(sur, sur.xi0, cov, range(1, 3), 0.05)
    for c in wet.plan.cells.reshape(-1, 2):
        assert not dry[c[0], c[1]]
    cells = wet.cells()
    assert cells.shape == (3, 2, 2)
    # the bank UAV can reach the channel within 200 m? rows 0 -> 6 are 180 m: yes
    assert wet.able.all()


def test_a_uav_with_no_water_in_reach_moves_towards_it_and_is_left_out() -> None:
    sur = _surrogate()
    settings = PlanSettings(horizon=1, radius_m=60.0, certify=False)
    starts = np.array([[NY // 2, 3], [0, 9]])  # the second 180 m from the channel, reach 60 m
    wet = plan_wet_step(
        sur, (sur.xi0, 0.01 * np.eye(K)), starts, settings, step=1, spacing=SPACING,
        measurement=MeasurementModel(), draft_m=0.05,
    )  # fmt: skip
    assert list(wet.able) == [True, False]
    move = wet.moves[1]
    assert move[0] > 0 and abs(move[1] - 9) <= 1  # towards the channel, not sideways
    assert wet.plan is not None and wet.plan.cells.shape[0] == 1
