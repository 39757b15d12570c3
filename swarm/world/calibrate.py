"""The flood model's error against a world, measured before a mission (:func:`calibrate_model_error`).

The ground's estimator needs to know how far its flood model is from the
flood (:class:`~swarm.sensing.posterior.ModelError`). Like the PCE database,
that is measured before the mission, offline: on worlds
(:class:`~swarm.world.model.World`) drawn by seeds no mission uses, the truth
against the model at the same parameters, at the points and times drifters
would read. For the canyon's default truth (2x finer grid, rain perturbation
SD 0.3 over 400 m) the fit is quoted in docs/world.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InputError
from swarm.flood.scenario import Scenario
from swarm.sensing.posterior import FieldsFn, ModelError
from swarm.world.model import hidden_parameters
from swarm.world.truth import TruthSpec

__all__ = ["calibrate_model_error"]


def calibrate_model_error(
    scenario: Scenario,
    fields: FieldsFn,
    *,
    first: int,
    steps: int,
    seeds: Sequence[int],
    truth: TruthSpec | None = None,
    draft_m: float = 0.05,
    points: int = 400,
) -> tuple[ModelError, dict[str, Any]]:
    """The flood model's error against the world, measured on draws the mission never sees.

    For each seed: parameters from the prior, the world at them and the flood
    model at them; at ``points`` random wet points (true depth at least the
    draft) of every sensing step, the truth read at the point against the
    model read bilinearly there. Fitted: the floor and relative part of each
    observable's error SD (least squares on squared errors binned by the
    model's value), and the correlation length and time from the
    residuals' empirical correlation (pairs within and across steps).

    Parameters
    ----------
    scenario : Scenario
        The ground's scenario (its model; the world is built from it).
    fields : FieldsFn
        The model's (vx, vy, depth) at normalised points
        (:func:`swarm.sensing.posterior.fields_function`).
    first, steps : int
        Database step of planning step 0 and the mission's planning steps.
    seeds : sequence of int
        Seeds of the calibration worlds (parameters and rain), none of them
        a mission's.
    truth : TruthSpec, optional
        How the worlds differ from the model (default: ``TruthSpec()``).
    draft_m : float
        Only points with at least this true depth count (where drifters float).
    points : int
        Points per world and step.

    Raises
    ------
    InputError
        No calibration world has water above the draft.
    """
    from swarm.pce.build import scenario_grid
    from swarm.world.model import World

    grid = scenario_grid(scenario)
    k = len(scenario.priors)
    rng = np.random.default_rng([len(seeds), 4242])
    rows: list[NDArray[np.float64]] = []  # kind, x, y, flood t, model, error, point, world
    # per cell: squared errors of the truth at the cell centre against the model's cell
    sq = np.zeros((steps, grid.ny, grid.nx, 3))
    count = np.zeros((steps, grid.ny, grid.nx))
    centres = grid.centres_m(np.indices((grid.ny, grid.nx)).reshape(2, -1).T)
    for w_i, seed in enumerate(seeds):
        xi = hidden_parameters(seed, k)
        world = World(scenario, xi, truth=truth, first_step=first, seed=seed, draft_m=draft_m)
        model = fields(xi[None])[0]  # (T, ny, nx, 3)
        # the same points at every step: their errors over time give the correlation time
        xy = np.column_stack([rng.uniform(0, grid.extent_m[0], points * 8),
                              rng.uniform(0, grid.extent_m[1], points * 8)])  # fmt: skip
        ids = w_i * xy.shape[0] + np.arange(xy.shape[0])
        for s in range(steps):
            t = first + s  # its reads are at output time T[t]: world fields index t + 1
            truth_f = np.stack([world.vx[t + 1], world.vy[t + 1], world.depth[t + 1]], -1)
            tv = _bilinear(truth_f, world.truth_grid.fractional_cells(xy))
            wet = np.nonzero(tv[:, 2] >= draft_m)[0][:points]
            if len(wet) == 0:
                continue
            mv = _bilinear(model[t], grid.fractional_cells(xy[wet]))
            ft = float(world.times_s[t + 1])
            tc = _bilinear(truth_f, world.truth_grid.fractional_cells(centres))
            tc = tc.reshape(grid.ny, grid.nx, 3)
            here = tc[..., 2] >= draft_m
            sq[s][here] += (tc[here] - model[t][here]) ** 2
            count[s] += here
            for q in range(3):
                rows.append(np.column_stack([
                    np.full(len(wet), q), xy[wet], np.full(len(wet), ft), mv[:, q],
                    tv[wet, q] - mv[:, q], ids[wet], np.full(len(wet), w_i),
                ]))  # fmt: skip
    if not rows:
        raise InputError("model-error calibration: the world never has water above the draft")
    arr = np.vstack(rows)
    fit: dict[str, Any] = {"seeds": list(seeds), "points": int(arr.shape[0] // 3)}
    floors, rels = [], []
    for kinds in ((0, 1), (2,)):
        sel = np.isin(arr[:, 0], kinds)
        val, err = np.abs(arr[sel, 4]), arr[sel, 5]
        floor2, rel2 = _floor_rel(val, err)
        floors.append(np.sqrt(floor2))
        rels.append(np.sqrt(rel2))
    base = ModelError(
        velocity_floor_m_s=float(floors[0]), velocity_rel=float(rels[0]),
        depth_floor_m=float(floors[1]), depth_rel=float(rels[1]),
    )  # fmt: skip
    sd_map = _sd_map(sq, count, floors)
    mapped = ModelError(sd_map=sd_map, map_first=first)
    pos = grid.fractional_cells(arr[:, 1:3])
    step_of = first + np.rint((arr[:, 3] - arr[:, 3].min()) / scenario.output_dt_s).astype(int)
    sd = mapped.sd(arr[:, 0].astype(int), arr[:, 4], step_of, pos)
    share_map, share_local, length, tcorr = _correlation(arr, sd)
    me = ModelError(
        velocity_floor_m_s=base.velocity_floor_m_s, velocity_rel=base.velocity_rel,
        depth_floor_m=base.depth_floor_m, depth_rel=base.depth_rel,
        corr_length_m=length, corr_time_s=tcorr, corr_map=share_map, corr_local=share_local,
        sd_map=sd_map, map_first=first,
    )  # fmt: skip
    fit["standardised_rms"] = float(np.sqrt(np.mean((arr[:, 5] / sd) ** 2)))
    fit.update(
        velocity_rms_m_s=float(np.sqrt(np.mean(arr[arr[:, 0] < 2, 5] ** 2))),
        depth_rms_m=float(np.sqrt(np.mean(arr[arr[:, 0] == 2, 5] ** 2))),
    )
    return me, fit


def _bilinear(field: NDArray[np.float64], pos: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, 3) a (ny, nx, 3) field read bilinearly at fractional (row, col) positions, clamped."""
    from swarm.sensing.inverse import bilinear_stencil

    ny, nx = field.shape[:2]
    corners, w = bilinear_stencil(pos, ny, nx)
    return np.asarray((w[..., None] * field[corners[..., 0], corners[..., 1]]).sum(axis=1))


def _floor_rel(val: NDArray[np.float64], err: NDArray[np.float64]) -> tuple[float, float]:
    """(floor^2, rel^2) of ``E[err^2] = floor^2 + rel^2 val^2``, fitted on value bins."""
    edges = np.unique(np.quantile(val, np.linspace(0, 1, 11)))
    xs, ys = [], []
    for lo, hi in pairwise(edges):
        sel = (val >= lo) & (val <= hi)
        if sel.sum() >= 5:
            xs.append(float(np.mean(val[sel] ** 2)))
            ys.append(float(np.mean(err[sel] ** 2)))
    if len(xs) < 2:
        return float(np.mean(err**2)), 0.0
    a = np.column_stack([np.ones(len(xs)), xs])
    from scipy.optimize import nnls

    coef, _ = nnls(a, np.array(ys))
    return float(coef[0]), float(coef[1])


def _sd_map(
    sq: NDArray[np.float64], count: NDArray[np.float64], floors: list[float]
) -> NDArray[np.float64]:
    """(S, ny, nx, 3) RMS error per cell, step and kind, pooled over 3 x 3 cells and 5 steps.

    Cells never wet in a calibration world get the global floor; every value
    is at least half of it (a cell's few samples can be small by chance).
    """
    from scipy.ndimage import uniform_filter

    num = uniform_filter(sq, size=(5, 3, 3, 1), mode="nearest")
    den = uniform_filter(count, size=(5, 3, 3), mode="nearest")[..., None]
    floor = np.array([floors[0], floors[0], floors[1]])
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(num / den)
    rms = np.where(den * 45 >= 3, rms, floor)  # under 3 samples pooled: the floor
    return np.asarray(np.maximum(np.nan_to_num(rms, nan=0.0), 0.5 * floor))


def _correlation(
    arr: NDArray[np.float64], sd: NDArray[np.float64]
) -> tuple[float, float, float, float]:
    """(map-wide share, local share, length m, time s) of the standardised errors' correlation.

    In space from pairs of one world and one step (binned by distance, the
    shares by non-negative least squares for each candidate length); in time
    from the same point of one world at two steps.
    """
    from scipy.optimize import nnls

    z = arr[:, 5] / np.maximum(sd, 1e-12)
    rng = np.random.default_rng(5)
    n = len(z)
    i = rng.integers(n, size=600_000)
    j = rng.integers(n, size=600_000)
    ok = (arr[i, 0] == arr[j, 0]) & (arr[i, 7] == arr[j, 7]) & (arr[i, 3] == arr[j, 3]) & (i != j)
    i, j = i[ok], j[ok]
    d = np.hypot(arr[i, 1] - arr[j, 1], arr[i, 2] - arr[j, 2])
    prod = z[i] * z[j]
    edges = np.quantile(d, np.linspace(0, 1, 21)) if len(d) else np.zeros(1)
    centres, corr, count = [], [], []
    for lo, hi in pairwise(edges):
        sel = (d >= lo) & (d < hi)
        if sel.sum() >= 20:
            centres.append(float(d[sel].mean()))
            corr.append(float(prod[sel].mean()))
            count.append(float(sel.sum()))
    share_map, share_local, length = 0.0, 1.0, 300.0
    if len(centres) >= 3:
        lc, cc, wt = np.array(centres), np.array(corr), np.sqrt(np.array(count))
        best = np.inf
        for scale in np.geomspace(20.0, max(lc.max(), 100.0), 120):
            a = np.column_stack([np.ones_like(lc), np.exp(-0.5 * (lc / scale) ** 2)])
            w, res = nnls(a * wt[:, None], cc * wt)
            if res < best:
                best, share_map, share_local, length = res, w[0], w[1], float(scale)
        total = share_map + share_local
        if total > 1.0:
            share_map, share_local = share_map / total, share_local / total
    # in time: the same point at two steps
    order = np.lexsort((arr[:, 3], arr[:, 0], arr[:, 6]))
    key = arr[order][:, [6, 0]]
    lags, prods = [], []
    for lag in range(1, 64):
        a_, b_ = order[:-lag], order[lag:]
        same = (key[:-lag] == key[lag:]).all(axis=1)
        if not same.any():
            break
        lags.append(np.abs(arr[b_[same], 3] - arr[a_[same], 3]))
        prods.append(z[a_[same]] * z[b_[same]])
    tcorr = 900.0
    if lags:
        tcorr = _fit_scale(np.concatenate(lags), np.concatenate(prods), gaussian=False,
                           default=900.0)  # fmt: skip
    return float(share_map), float(share_local), length, tcorr


def _fit_scale(
    lag: NDArray[np.float64], prod: NDArray[np.float64], *, gaussian: bool, default: float
) -> float:
    """Scale of exp(-lag^2 / 2 L^2) (``gaussian``) or exp(-lag / L) fitted to binned products."""
    if lag.size < 100 or not (lag > 0).any():
        return default
    edges = np.quantile(lag, np.linspace(0, 1, 16))
    best, best_l = np.inf, default
    centres, corr = [], []
    for lo, hi in pairwise(edges):
        sel = (lag >= lo) & (lag < hi)
        if sel.sum() >= 20:
            centres.append(float(lag[sel].mean()))
            corr.append(float(prod[sel].mean()))
    if not centres:
        return default
    c0 = max(corr[0], 1e-3)
    lc, cc = np.array(centres), np.array(corr) / c0
    for scale in np.geomspace(max(lc.max() * 1e-3, 1e-3), lc.max() * 20.0, 400):
        model = np.exp(-0.5 * (lc / scale) ** 2) if gaussian else np.exp(-lc / scale)
        e = float(((cc - model) ** 2).sum())
        if e < best:
            best, best_l = e, float(scale)
    return best_l
