"""swarm.pce.blockfit: the block-by-block fit and scores equal the whole-array ones."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.pce.blockfit import fit_blocks, score_reduction_blocks
from swarm.pce.coefficients import CoefficientDatabase, GridInfo
from swarm.pce.expansion import fit_pce, holdout_error
from swarm.pce.members import MemberStore
from swarm.pce.reduced import ReducedDatabase, drifter_water, grow_water, score_reduction
from swarm.pce.sampling import Prior

T, NY, NX = 4, 5, 6
PRIORS = (Prior("a", 1.0, 0.2, "1"), Prior("b", 2.0, 0.3, "1"))
GRID = GridInfo(ny=NY, nx=NX, dx_m=30.0, dy_m=-30.0, crs="EPSG:32611", origin=(0.0, 0.0))


def _members(xi: np.ndarray, seed: int) -> dict[str, np.ndarray]:
    """A nonlinear toy 'flood': depth that spreads with xi[0], velocities that follow it."""
    rng = np.random.default_rng(seed)
    base = rng.random((T, NY, NX))
    depth = np.maximum(0.0, base[None] * (1 + 0.1 * xi[:, 0, None, None, None]) - 0.3)
    vx = depth * (0.5 + 0.2 * xi[:, 1, None, None, None] ** 2)
    vy = np.sin(depth + xi[:, 0, None, None, None])
    return {"vx": vx, "vy": vy, "depth": depth}


def _store(fields: dict[str, np.ndarray], limit: int) -> MemberStore:
    s = MemberStore(fields["vx"].shape[0], limit_bytes=limit)
    for i in range(s.n):
        s.put(i, {v: a[i] for v, a in fields.items()})
    return s


@pytest.mark.parametrize("block", [7, 1 << 14])  # blocks that do not divide the grid, and one
def test_fit_and_scores_equal_the_whole_array_ones(block: int) -> None:
    rng = np.random.default_rng(0)
    xi, xt = rng.normal(size=(12, 2)), rng.normal(size=(5, 2))
    tr, te = _members(xi, 1), _members(xt, 1)
    thr = 0.05
    with _store(tr, 1 << 30) as train, _store(te, 1 << 30) as test:
        fit = fit_blocks(
            train, xi, 2, PRIORS, test=test, xi_test=xt, flood_threshold_m=thr, draft_m=0.1,
            block_cells=block,
        )  # fmt: skip
    all_depth = np.concatenate([tr["depth"], te["depth"]])
    wet_all = (all_depth > thr).all(axis=0)
    edge = (all_depth > thr).any(axis=0) & ~wet_all
    assert wet_all.any() and edge.any()  # both masks score something
    for v in ("vx", "vy", "depth"):
        ref = fit_pce(xi, tr[v], 2, transform=PRIORS)
        np.testing.assert_array_equal(fit.coef[v], ref.coef.astype(np.float32))
        e = holdout_error(ref, xt, te[v], mask=edge)
        assert fit.holdout[v].overall == pytest.approx(e.overall, rel=1e-12)
        np.testing.assert_allclose(fit.holdout[v].per_step, e.per_step, rtol=1e-12)
        assert fit.wet_dry_edge[v] == pytest.approx(e.masked_overall, rel=1e-12)
        w = holdout_error(ref, xt, te[v], mask=wet_all)
        assert fit.always_wet[v] == pytest.approx(w.masked_overall, rel=1e-12)
        rms = np.sqrt(np.mean((ref.evaluate(xt) - te[v]) ** 2, axis=0))
        np.testing.assert_allclose(fit.error_maps[v], rms, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(fit.water, (tr["depth"] >= 0.1).any(axis=0))
    px = fit_pce(xi, tr["vx"], 2).evaluate(xt)
    py = fit_pce(xi, tr["vy"], 2).evaluate(xt)
    num = (px - te["vx"]) ** 2 + (py - te["vy"]) ** 2
    den = te["vx"] ** 2 + te["vy"] ** 2
    assert fit.overall["velocity"] == pytest.approx(np.sqrt(num.sum() / den.sum()), rel=1e-12)


def test_without_hold_out_only_the_fit() -> None:
    xi = np.random.default_rng(2).normal(size=(8, 2))
    with _store(_members(xi, 3), 1 << 30) as train:
        fit = fit_blocks(train, xi, 1, PRIORS, flood_threshold_m=0.05, draft_m=0.1)
    assert fit.holdout == {} and fit.error_maps == {} and fit.coef["vx"].shape == (3, T, NY, NX)


def test_reduction_score_by_blocks_equals_the_dense_database_one() -> None:
    rng = np.random.default_rng(4)
    xi, xt = rng.normal(size=(12, 2)), rng.normal(size=(6, 2))
    tr, te = _members(xi, 5), _members(xt, 5)
    with _store(tr, 1 << 30) as train:
        fit = fit_blocks(train, xi, 2, PRIORS, flood_threshold_m=0.05, draft_m=0.1)
    db = CoefficientDatabase(
        grid=GRID, times_s=np.arange(1, T + 1) * 90.0, priors=PRIORS, order=2,
        indices=fit.indices, coef=fit.coef, members=12,
    )  # fmt: skip
    water = drifter_water(tr["depth"], 0.1, margin_cells=1)
    np.testing.assert_array_equal(water, grow_water(fit.water, 1))
    quanta = {"vx": 0.02, "vy": 0.01, "depth": 0.05}  # coarse: the reduction costs something
    red = ReducedDatabase.from_dense(db, water, draft_m=0.1, quanta=quanta)
    want = score_reduction(db, red, xt, te)
    with _store(te, 100) as test:  # on disk: float32 members
        got = score_reduction_blocks(
            fit.coef, fit.indices, water, quanta, test, xt, 0.1, block_cells=11
        )
    for v in quanta:
        assert got.dense[v] == pytest.approx(want.dense[v], rel=1e-5)
        assert got.reduced[v] == pytest.approx(want.reduced[v], rel=1e-5)
        assert got.reduced[v] != pytest.approx(got.dense[v], rel=1e-3)  # the quanta show
