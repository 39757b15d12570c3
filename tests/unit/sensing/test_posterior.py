"""The posterior on local re-fits: exact on linear fields, honest under correlated errors."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from swarm.errors import InputError
from swarm.pce.database import CoefficientDatabase, GridInfo
from swarm.pce.expansion import multi_indices
from swarm.pce.sampling import Prior
from swarm.sensing.measurement import MeasurementModel
from swarm.sensing.model import VelocitySurrogate
from swarm.sensing.posterior import (
    CI90_Z,
    ModelError,
    Reads,
    fit_local,
    prior_posterior,
    update_posterior,
)

K, T, NY, NX = 3, 4, 6, 7


def _linear_fields(seed: int = 0, smooth: bool = False):  # type: ignore[no-untyped-def]
    """Fields linear in xi: f = a + b . xi per cell, step and kind (``smooth``: b varies
    little between cells, as a flood's sensitivities do)."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(T, NY, NX, 3))
    a[..., 2] = 0.3 + 0.1 * np.abs(a[..., 2])
    b = 0.1 * rng.normal(size=(T, NY, NX, 3, K))
    if smooth:
        b = 0.1 * rng.normal(size=(1, 1, 1, 3, K)) * (1.0 + 0.2 * rng.normal(size=b.shape))

    def fields(pts: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([a + b @ p for p in np.atleast_2d(pts)])

    return fields, a, b


def _quadratic_fields():  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(3)
    a = 0.4 + 0.1 * rng.random(size=(T, NY, NX, 3))
    b = 0.1 * rng.normal(size=(T, NY, NX, 3, K))

    def fields(pts: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([a + b @ p + 0.05 * (p @ p) for p in np.atleast_2d(pts)])

    return fields


def _reads(n: int, seed: int = 1, depth: bool = True) -> Reads:
    rng = np.random.default_rng(seed)
    steps = rng.integers(0, T, n)
    pos = np.column_stack([rng.integers(0, NY, n), rng.integers(0, NX, n)]).astype(float)
    xy = pos[:, ::-1] * 50.0
    v = np.zeros((n, 2))
    d = np.zeros(n) if depth else np.full(n, np.nan)
    return Reads.build(steps, pos, xy, steps * 90.0, v, 0.05, d, 0.02)


def _with_values(reads: Reads, fields, xi, noise_seed=None):  # type: ignore[no-untyped-def]
    f = fields(np.asarray(xi)[None])[0]
    r, c = reads.pos[:, 0].astype(int), reads.pos[:, 1].astype(int)
    vals = f[reads.steps, r, c]
    vel, dep = vals[:, :2].copy(), vals[:, 2].copy()
    if noise_seed is not None:
        rng = np.random.default_rng(noise_seed)
        vel += rng.uniform(-0.05, 0.05, vel.shape)
        dep += rng.normal(0, 0.02, dep.shape)
    dep = np.where(np.isfinite(reads.depth), dep, np.nan)
    return Reads.build(
        reads.steps, reads.pos, reads.xy_m, reads.time_s, vel, reads.velocity_bound, dep,
        reads.depth_sd,
    )  # fmt: skip


def test_a_local_fit_of_linear_fields_is_exact() -> None:
    fields, a, b = _linear_fields()
    fit = fit_local(fields, np.array([0.3, -0.2, 0.5]), 0.2 * np.eye(K))
    assert fit.runs == 2 * K + 1
    assert np.allclose(fit.jac, b, atol=1e-10)
    assert np.allclose(fit.values, a + b @ np.array([0.3, -0.2, 0.5]), atol=1e-10)
    assert fit.residual_sd.max() < 1e-10


def test_the_posterior_of_linear_fields_is_the_exact_bayesian_one() -> None:
    """Linear-Gaussian: the posterior is closed form; the local fit must reproduce it."""
    fields, a, b = _linear_fields()
    xi_true = np.array([0.8, -0.4, 0.2])
    reads = _with_values(_reads(12), fields, xi_true, noise_seed=5)
    me = ModelError(
        velocity_floor_m_s=0.01, velocity_rel=0.0, depth_floor_m=0.005, depth_rel=0.0,
        corr_length_m=80.0, corr_time_s=200.0,
    )  # fmt: skip
    post = update_posterior(reads, fields, me, prior_posterior(fields, K))
    # the closed form
    idx, kind, y, sd, _ = reads.stacked()
    r, c = reads.pos[idx, 0].astype(int), reads.pos[idx, 1].astype(int)
    h = b[reads.steps[idx], r, c, kind]
    y0 = a[reads.steps[idx], r, c, kind]
    cov_e = me.covariance(kind, reads.xy_m[idx], reads.time_s[idx], me.sd(kind, y))
    cov_e += np.diag(sd**2)
    w = np.linalg.inv(cov_e)
    cov = np.linalg.inv(h.T @ w @ h + np.eye(K))
    mean = cov @ h.T @ w @ (y - y0)
    assert np.allclose(post.mean, mean, atol=1e-8)
    assert np.allclose(post.cov, cov, atol=1e-10)
    lo, hi = post.ci90
    assert np.allclose(hi - lo, 2 * CI90_Z * np.sqrt(np.diag(cov)))
    assert post.membership is not None and (post.membership.width > 0).all()


def test_credible_intervals_hold_the_truth_90_percent_of_the_time_under_correlated_errors() -> None:
    """Errors drawn from the correlated model: its 90 % intervals cover about 90 %, and the
    same data read as independent errors give intervals that cover less."""
    fields, _, _ = _linear_fields(smooth=True)
    start = prior_posterior(fields, K)
    me = ModelError(
        velocity_floor_m_s=0.05, velocity_rel=0.0, depth_floor_m=0.03, depth_rel=0.0,
        corr_length_m=400.0, corr_time_s=600.0,
    )  # fmt: skip
    alone = ModelError(
        velocity_floor_m_s=0.05, velocity_rel=0.0, depth_floor_m=0.03, depth_rel=0.0,
        corr_length_m=1e-6, corr_time_s=1e-6,
    )  # fmt: skip
    base = _reads(15)
    near = np.clip(base.pos, 0, 2)  # drops close together, as a swarm's are
    base = Reads.build(base.steps, near, near[:, ::-1] * 50.0, base.time_s, base.velocity, 0.05,
                       base.depth, 0.02)  # fmt: skip
    idx, kind, _, _, _ = base.stacked()
    cov = me.covariance(kind, base.xy_m[idx], base.time_s[idx], me.sd(kind, np.zeros(len(idx))))
    chol = np.linalg.cholesky(cov + 1e-12 * np.eye(len(idx)))
    rng = np.random.default_rng(11)
    hits = {"correlated": 0, "independent": 0}
    n = 200
    for _ in range(n):
        xi = rng.standard_normal(K)
        clean = _with_values(base, fields, xi)
        e = chol @ rng.standard_normal(len(idx))
        vel, dep = clean.velocity.copy(), clean.depth.copy()
        for q in range(3):
            sel = kind == q
            if q < 2:
                vel[idx[sel], q] += e[sel] + rng.uniform(-0.05, 0.05, sel.sum())
            else:
                dep[idx[sel]] += e[sel] + rng.normal(0, 0.02, sel.sum())
        reads = Reads.build(base.steps, base.pos, base.xy_m, base.time_s, vel, 0.05, dep, 0.02)
        for name, model in (("correlated", me), ("independent", alone)):
            post = update_posterior(reads, fields, model, start)
            lo, hi = post.ci90
            hits[name] += int(((lo <= xi) & (xi <= hi)).sum())
    cover = {k: v / (n * K) for k, v in hits.items()}
    assert 0.85 <= cover["correlated"] <= 0.95, cover
    assert cover["independent"] < cover["correlated"] - 0.05, cover  # measured: 0.92 vs 0.48


def test_depth_reads_add_information() -> None:
    fields, _, _ = _linear_fields()
    start = prior_posterior(fields, K)
    me = ModelError()
    both = update_posterior(_with_values(_reads(10), fields, np.zeros(K)), fields, me, start)
    vel = _with_values(_reads(10, depth=False), fields, np.zeros(K))
    only = update_posterior(vel, fields, me, start)
    assert both.n_obs == 30 and only.n_obs == 20
    assert np.trace(both.cov) < np.trace(only.cov)


def test_a_stranded_read_gives_its_depth_only() -> None:
    fields, _, _ = _linear_fields()
    reads = _with_values(_reads(4), fields, np.zeros(K))
    vel = reads.velocity.copy()
    vel[1] = np.nan
    stranded = Reads.build(
        reads.steps, reads.pos, reads.xy_m, reads.time_s, vel, 0.05, reads.depth, 0.02
    )
    idx, kind, *_ = stranded.stacked()
    assert len(idx) == 10
    assert list(kind[idx == 1]) == [2]


def test_a_curved_model_converges_to_the_map_estimate() -> None:
    """On a quadratic model the re-fits walk to the MAP point (checked by brute-force search)."""
    fields = _quadratic_fields()
    xi_true = np.array([1.0, -0.8, 0.6])
    reads = _with_values(_reads(25), fields, xi_true)
    me = ModelError(velocity_floor_m_s=0.01, velocity_rel=0.0, depth_floor_m=0.01, depth_rel=0.0)
    post = update_posterior(reads, fields, me, prior_posterior(fields, K), iterations=8)
    idx, kind, y, sd, _ = reads.stacked()
    cov_e = me.covariance(kind, reads.xy_m[idx], reads.time_s[idx], me.sd(kind, y))
    w = np.linalg.inv(cov_e + np.diag(sd**2))
    r, c = reads.pos[idx, 0].astype(int), reads.pos[idx, 1].astype(int)

    def objective(x: NDArray[np.float64]) -> float:
        f = fields(x[None])[0][reads.steps[idx], r, c, kind]
        e = y - f
        return float(e @ w @ e + x @ x)

    from scipy.optimize import minimize

    best = minimize(objective, np.zeros(K), method="Nelder-Mead", options={"xatol": 1e-8,
                    "fatol": 1e-10, "maxiter": 20000}).x  # fmt: skip
    assert np.allclose(post.mean, best, atol=0.02)
    assert objective(post.mean) <= objective(best) + 0.05


def test_the_local_fit_is_a_database_of_order_one() -> None:
    fields, a, b = _linear_fields()
    fit = fit_local(fields, np.zeros(K), np.eye(K))
    priors = tuple(Prior(f"p{i}", 1.0, 0.1, "u") for i in range(K))
    grid = GridInfo(ny=NY, nx=NX, dx_m=50.0, dy_m=-50.0, crs="EPSG:32611", origin=(0.0, 0.0))
    template = CoefficientDatabase(
        grid=grid, times_s=np.arange(1, T + 1) * 90.0, priors=priors, order=1,
        indices=multi_indices(K, 1), coef={v: np.zeros((K + 1, T, NY, NX)) for v in ("vx", "vy")},
        members=K + 1,
    )  # fmt: skip
    db = fit.database(template, ModelError())
    sur = VelocitySurrogate(db)
    xi = np.array([0.5, -1.0, 0.25])
    cells = np.array([[1, 2], [4, 6]])
    v, _jac = sur.at(xi, 2, cells)
    want = (a + b @ xi)[2, cells[:, 0], cells[:, 1]]
    assert np.allclose(v, want[:, :2], atol=1e-5)
    h, jh = sur.depth_at(xi, 2, cells)
    assert np.allclose(h, want[:, 2], atol=1e-5)
    assert np.allclose(jh, b[2, cells[:, 0], cells[:, 1], 2], atol=1e-6)
    # depth rows: a third row per drop, whitened by the depth error
    mm = MeasurementModel(depth_error_m=0.02)
    rows = mm.rows(sur, xi, 2, cells)
    assert rows.shape == (2, 3, K) and mm.rows_per_drop == 3
    assert sur.depth_sigma is not None and (sur.depth_sigma > 0).all()


def test_bad_inputs_name_what_is_wrong() -> None:
    _fields, _, _ = _linear_fields()
    with pytest.raises(InputError, match="depth_error_m"):
        MeasurementModel(depth_error_m=-1.0)
    with pytest.raises(InputError, match="corr_length_m"):
        ModelError(corr_length_m=0.0)
    with pytest.raises(InputError, match="velocity bounds"):
        Reads.build([0], [[0, 0]], [[0, 0]], [0], [[0, 0]], 0.0, [0.1], 0.02)
    with pytest.raises(InputError, match="fields returned"):
        fit_local(lambda p: np.zeros((1, 2)), np.zeros(K), np.eye(K))


def test_a_failing_executor_falls_back_to_local_threads(caplog: pytest.LogCaptureFixture) -> None:
    from concurrent.futures import Executor

    from swarm.flood.scenario import parse_scenario
    from swarm.sensing.posterior import fields_function

    class Lost(Executor):  # a cluster whose scheduler has gone
        calls = 0

        def map(self, *args: object, **kwargs: object):  # type: ignore[no-untyped-def, override]
            Lost.calls += 1
            raise OSError("Timed out trying to connect to tcp://10.0.0.9:8786")

    sc = parse_scenario({
        "name": "t", "duration_s": 180.0, "output_dt_s": 90.0,
        "terrain": {"kind": "canyon", "nx": 8, "ny": 6},
        "clouds": [{"x_m": 1000.0, "y_m": 750.0, "spread_m": 300.0, "rate_mm_h": 290.0}],
        "priors": {"rain_rate": {"mean": 290.0, "std_rel": 0.15, "unit": "mm/h"}},
    })  # fmt: skip
    pts = np.array([[0.0], [1.0]])
    local = fields_function(sc, workers=2)(pts)
    fn = fields_function(sc, workers=2, executor=Lost())
    with caplog.at_level("WARNING"):
        first = fn(pts)
        second = fn(pts)
    np.testing.assert_array_equal(first, local)
    np.testing.assert_array_equal(second, local)
    assert Lost.calls == 1 and fn.fallbacks == 1  # type: ignore[attr-defined]
    assert (
        "running them on 2 local thread(s) from now on" in caplog.text and "OSError" in caplog.text
    )
