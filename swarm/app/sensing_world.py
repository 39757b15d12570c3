"""The sensing experiment in the mission's configuration: a world that is not the model.

:func:`run_world_seed` flies every method of :mod:`swarm.app.sensing_experiment`
against a :class:`~swarm.world.model.World` whose hidden truth is not the
ground's flood model (``truth="model-error"``: a finer grid and a correlated
rain perturbation, :mod:`swarm.world.truth`; ``"same-model"``: the idealised
setting, the model itself). For every planning step:

1. each UAV chooses a drop in its reach (``planned``: the mission's planning
   step :func:`swarm.sensing.step.plan_step` on the local surrogate of the
   current posterior, A-optimal, with velocity and depth rows; the baselines
   as in the cell experiment). No method drops where the posterior predicts
   water shallower than the drifter's draft with 90 % confidence
   (:func:`swarm.sensing.local.plan_wet_step`, the agents' planning step); a UAV with no
   such cell in reach repositions without
   dropping;
2. the drifter goes in the world ``step_s - tau_s`` into the step and is
   read at the step's end: velocity from two GPS fixes 10 s apart, depth from
   its pressure sensor (2 cm), at its position. A drifter grounded in
   shallow water (``stranded``) gives its depth, not its velocity;
3. the ground's estimator updates the posterior on the flood model
   (:func:`swarm.sensing.posterior.update_posterior`: local re-fit, full
   model-error covariance; :func:`calibrate_model_error` measures the model
   error's size and correlation beforehand on draws the mission never sees).

Per step: the parameter RMSE against the truth, each parameter's posterior SD
and 90 % interval, the set-membership width, the PCE paper's eq. 9 on the
rows so far (labelled as that), strandings and drops below the draft.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InfeasibleError, InputError
from swarm.pce.database import CoefficientDatabase
from swarm.pce.grid import GridInfo
from swarm.sensing.conditioned import ConditionedSurrogate
from swarm.sensing.design import criterion as design_criterion
from swarm.sensing.local import LocalSurrogate, exit_mask, plan_wet_step, towards_water
from swarm.sensing.local import dry_mask as local_dry_mask
from swarm.sensing.measurement import MeasurementModel
from swarm.sensing.model import FieldSurrogate
from swarm.sensing.posterior import (
    FieldsFn,
    ModelError,
    Posterior,
    Reads,
    fields_function,
    prior_posterior,
    update_posterior,
)
from swarm.sensing.reachable import reachable_cells
from swarm.sensing.step import PlanSettings
from swarm.world.calibrate import calibrate_model_error

__all__ = [
    "WORLD_TRUTHS",
    "WorldProblem",
    "build_world_problem",
    "run_world_seed",
]

#: Truths that are a :class:`~swarm.world.model.World` (drifters, depth, strandings).
WORLD_TRUTHS = ("model-error", "same-model")

#: One-sided 90 % quantile of a Gaussian: the draft rule's confidence.
_Z90 = 1.2815515655446004

#: The GPS read window of a drifter's velocity, s.
READ_WINDOW_S = 10.0


@dataclass
class WorldProblem:
    """What every seed and method of the world experiment shares."""

    scenario: Any
    db: CoefficientDatabase
    grid: GridInfo
    first: int
    steps: int
    agents: int
    horizon: int
    radius_m: float
    step_s: float
    tau_s: float
    starts: NDArray[np.int64]
    lanes: list[NDArray[np.float64]]
    truth: str
    truth_spec: Any
    measure: str
    delta_m_s: float
    depth_error_m: float
    draft_m: float
    min_separation_m: float
    criterion: str
    model_error: ModelError
    prior: Posterior
    fields: FieldsFn
    methods: tuple[str, ...]
    condition: bool = False

    @property
    def k(self) -> int:
        """Number of parameters."""
        return len(self.db.priors)

    @property
    def uses_depth(self) -> bool:
        """Whether drops measure the depth as well as the velocity."""
        return self.measure == "velocity+depth"


def _world(pb: WorldProblem, xi: NDArray[np.float64], seed: int) -> Any:
    from swarm.world.model import World

    return World(
        pb.scenario, xi, truth=pb.truth_spec, first_step=pb.first, seed=seed,
        draft_m=pb.draft_m, depth_error_m=pb.depth_error_m,
    )  # fmt: skip


def free_cells(
    cells: NDArray[np.int64], taken: list[NDArray[np.int64]], spacing: tuple[float, float],
    separation_m: float,
) -> NDArray[np.bool_]:  # fmt: skip
    """(n,) which ``cells`` are neither ``taken`` nor within ``separation_m`` of one."""
    hx, hy = spacing
    ok = np.ones(len(cells), dtype=bool)
    for o in taken:
        d2 = ((cells[:, 0] - o[0]) * hy) ** 2 + ((cells[:, 1] - o[1]) * hx) ** 2
        ok &= (d2 >= separation_m * separation_m) & ~((cells[:, 0] == o[0]) & (cells[:, 1] == o[1]))
    return ok


def _lanes(
    prone: NDArray[np.bool_], j: int, radius: float, spacing: tuple[float, float]
) -> list[NDArray[np.float64]]:
    """Boustrophedon sweep of the flood-prone bounding box, one strip per UAV (metres)."""
    hx, hy = spacing
    rows, cols = np.nonzero(prone)
    if len(rows) == 0:
        rows, cols = np.nonzero(np.ones_like(prone))
    x0, x1 = cols.min() * hx, cols.max() * hx
    y0, y1 = rows.min() * hy, rows.max() * hy
    out = []
    edges = np.linspace(y0, y1, j + 1)
    for u in range(j):
        lo, hi = edges[u], edges[u + 1]
        n = max(1, int(np.ceil((hi - lo) / radius)) + 1)
        ys = np.linspace(lo, hi, n)
        pts = []
        for i, y in enumerate(ys):
            xa, xb = (x0, x1) if i % 2 == 0 else (x1, x0)
            pts += [(xa, y), (xb, y)]
        out.append(np.array(pts))
    return out


def _advance(
    path: NDArray[np.float64], s0: float, dist: float
) -> tuple[NDArray[np.float64], float]:
    """Point at arc length s0 + dist along a polyline (clamped at its end, then reversed)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    total = float(seg.sum())
    s = s0 + dist
    if total <= 0:
        return path[0], s
    s_eff = s % (2 * total)
    if s_eff > total:
        s_eff = 2 * total - s_eff
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    i = int(np.clip(np.searchsorted(cum, s_eff) - 1, 0, len(seg) - 1))
    f = (s_eff - cum[i]) / seg[i] if seg[i] > 0 else 0.0
    return path[i] + f * (path[i + 1] - path[i]), s


# ---------------------------------------------------------------------------------- runs
class _WorldRun:
    """One method on one seed, in the world."""

    def __init__(self, pb: WorldProblem, method: str, seed: int, world: Any, xi_true: Any):
        self.pb, self.method, self.world, self.xi_true = pb, method, world, xi_true
        self.rng = np.random.default_rng([seed, 11, sum(map(ord, method))])
        self.post = pb.prior
        self.reads: list[tuple[Any, ...]] = []
        self.track: list[list[list[int] | None]] = []
        self.path_s = np.zeros(pb.agents)
        self.path_started = np.zeros(pb.agents, dtype=bool)
        self.stranded = 0
        self.below_draft = 0
        self.off_map = 0
        self.skipped = 0
        self._moves = np.zeros((pb.agents, 2), dtype=np.int64)

    # -- choices ---------------------------------------------------------------------
    def _measurement(self) -> MeasurementModel:
        pb = self.pb
        depth = pb.depth_error_m if pb.uses_depth else None
        return MeasurementModel(delta_m_s=pb.delta_m_s, model_error_scale=1.0, depth_error_m=depth)

    def _surrogate(self, t: int) -> LocalSurrogate:
        """The posterior's local surrogate from database step ``t`` (what the agents get)."""
        return self.post.fit.surrogate(
            self.post.mean, self.pb.model_error, first=t, steps=self.pb.horizon + 1
        )

    def choose(self, pos: NDArray[np.int64], t: int) -> list[NDArray[np.int64] | None]:
        """Each UAV's drop cell, or None: no predicted-wet cell in reach (it repositions)."""
        pb = self.pb
        sur = self._surrogate(t)
        dry = local_dry_mask(sur, self.post.mean, self.post.cov, range(t, t + 1), pb.draft_m)
        dry |= exit_mask(sur, self.post.mean, range(t, t + 1), pb.tau_s, pb.grid.spacing)
        out: list[NDArray[np.int64] | None] = [None] * pb.agents
        if self.method in ("planned", "paper"):
            crit = pb.criterion if self.method == "planned" else "paper"
            settings = PlanSettings(
                horizon=pb.horizon, criterion=crit, radius_m=pb.radius_m,
                min_separation_m=pb.min_separation_m, certify=False,
            )  # fmt: skip
            plan_sur: FieldSurrogate = sur
            if pb.condition:  # rows as innovations given the past reads' correlated errors
                plan_sur = ConditionedSurrogate(sur, self.post, self._reads(), pb.model_error,
                                           pb.db.times_s, pb.grid.spacing)  # fmt: skip
            wet = plan_wet_step(
                plan_sur, (self.post.mean, self.post.cov), pos, settings, step=t,
                spacing=pb.grid.spacing, measurement=self._measurement(), draft_m=pb.draft_m,
                drift_s=pb.tau_s,
                past_rows=self._past_rows() if crit == "paper" else None,
            )  # fmt: skip
            self._moves = wet.moves
            return [wet.moves[u] if wet.able[u] else None for u in range(pb.agents)]
        able = [u for u in range(pb.agents) if self._reach(pos[u], dry) is not None]
        taken: list[NDArray[np.int64]] = []
        for u in able:
            cand = self._reach(pos[u], dry)
            assert cand is not None
            cand = cand[self._free(cand, taken)]
            if len(cand) == 0:
                continue
            if self.method == "random":
                pick = cand[int(self.rng.integers(len(cand)))]
            elif self.method == "max_variance":
                pick = cand[int(np.argmax(self._variance(cand, t)))]
            else:
                pick = self._lawn(u, pos[u], cand)
            out[u] = pick
            taken.append(pick)
        return out

    def _reach(self, cell: NDArray[np.int64], dry: NDArray[np.bool_]) -> NDArray[np.int64] | None:
        pb = self.pb
        try:
            return reachable_cells(
                (int(cell[0]), int(cell[1])), pb.radius_m, pb.grid.spacing, pb.grid.shape,
                no_fly=dry,
            )  # fmt: skip
        except InfeasibleError:
            return None

    def _free(self, cells: NDArray[np.int64], taken: list[NDArray[np.int64]]) -> NDArray[np.bool_]:
        return free_cells(cells, taken, self.pb.grid.spacing, self.pb.min_separation_m)

    def _variance(self, cells: NDArray[np.int64], t: int) -> NDArray[np.float64]:
        """Predicted variance of a drop's whitened reads under the posterior."""
        rows = self._measurement().rows(self._surrogate(t), self.post.mean, t, cells)
        return np.asarray(np.einsum("nri,ij,nrj->n", rows, self.post.cov, rows))

    def _lawn(self, u: int, cell: NDArray[np.int64], cand: NDArray[np.int64]) -> NDArray[np.int64]:
        pb = self.pb
        here = pb.grid.centres_m(cell[None])[0]
        lane = pb.lanes[u]
        if not self.path_started[u]:
            d = float(np.linalg.norm(lane[0] - here))
            if d > pb.radius_m:
                target = here + (lane[0] - here) * (pb.radius_m / d)
            else:
                self.path_started[u] = True
                target, self.path_s[u] = _advance(lane, 0.0, pb.radius_m - d)
        else:
            target, self.path_s[u] = _advance(lane, float(self.path_s[u]), pb.radius_m)
        xy = pb.grid.centres_m(cand)
        return cand[int(np.argmin(((xy - target) ** 2).sum(axis=1)))]

    def _reposition(self, cell: NDArray[np.int64], t: int, u: int) -> NDArray[np.int64]:
        """One reach towards the nearest cell predicted wet (no drop): the planning step's
        move for the planned methods, the same rule for the others."""
        if self.method in ("planned", "paper"):
            return np.asarray(self._moves[u], dtype=np.int64)
        pb = self.pb
        sur = self._surrogate(t)
        dry = local_dry_mask(sur, self.post.mean, self.post.cov, range(t, t + 1), pb.draft_m)
        return towards_water(cell, pb.radius_m, pb.grid.spacing, dry)

    def _past_rows(self) -> NDArray[np.float64]:
        if not self.reads:
            return np.zeros((0, self.pb.k))
        reads = self._reads()
        idx, kind, _, _, _ = reads.stacked()
        _, h, _ = self.post.fit.predict(self.post.mean, reads, kind, idx)
        return h

    # -- the world -------------------------------------------------------------------
    def _reads(self) -> Reads:
        pb = self.pb
        if not self.reads:
            return Reads.build(
                [], np.zeros((0, 2)), np.zeros((0, 2)), [], np.zeros((0, 2)), 1.0, [], 1.0
            )
        r = list(zip(*self.reads, strict=True))
        depth = np.array(r[5]) if pb.uses_depth else np.full(len(r[0]), np.nan)
        return Reads.build(
            r[0], np.array(r[1]), np.array(r[2]), r[3], np.array(r[4]), pb.delta_m_s, depth,
            pb.depth_error_m,
        )  # fmt: skip

    def step(self, pos: NDArray[np.int64], s: int) -> tuple[NDArray[np.int64], dict[str, Any]]:
        pb = self.pb
        t = pb.first + s
        picks = self.choose(pos, t)
        drop_s = s * pb.step_s + (pb.step_s - pb.tau_s)
        read_s = (s + 1) * pb.step_s
        new_pos = pos.copy()
        row: list[list[int] | None] = []
        for u, cell in enumerate(picks):
            if cell is None:
                new_pos[u] = self._reposition(pos[u], t, u)
                self.skipped += 1
                row.append(None)
                continue
            new_pos[u] = cell
            row.append([int(cell[0]), int(cell[1])])
            x, y = pb.grid.centres_m(np.asarray(cell)[None])[0]
            did = f"{self.method}-s{s}-u{u}"
            self.world.drop(did, f"uav{u}", float(x), float(y), drop_s)
            if self.world.depth_at(drop_s, float(x), float(y)) < pb.draft_m:
                self.below_draft += 1
            rd = self.world.read(did, read_s, READ_WINDOW_S)
            if not pb.grid.contains_m(rd.x_m, rd.y_m):
                self.off_map += 1
                continue
            vel = (np.nan, np.nan) if rd.stranded else rd.velocity
            self.stranded += int(rd.stranded)
            fr, fc = pb.grid.fractional_cell(rd.x_m, rd.y_m)
            ft = self.world.flood_time(read_s)
            self.reads.append((t, (fr, fc), (rd.x_m, rd.y_m), ft, vel, rd.depth_m))
        self.track.append(row)
        self.post = update_posterior(self._reads(), pb.fields, pb.model_error, self.post)
        return new_pos, self.metrics()

    def metrics(self) -> dict[str, Any]:
        p = self.post
        lo, hi = p.ci90
        width = float(np.mean(p.membership.width)) if p.membership is not None else float("nan")
        crit = float("nan")
        if self.reads:
            h = self._past_rows()
            crit = float(design_criterion("paper", h, delta=self.pb.delta_m_s))
        err = p.mean - self.xi_true
        return {
            "param_rmse": float(np.sqrt(np.mean(err**2))),
            "posterior_sd": p.sd.tolist(),
            "ci90_hit": ((lo <= self.xi_true) & (self.xi_true <= hi)).tolist(),
            "a_opt": float(np.trace(p.cov)),
            "interval_width": width,
            "criterion": crit,
            "measurements": float(len(self.reads)),
            "refits": p.iterations,
            "estimate_s": p.seconds,
        }


def run_world_seed(pb: WorldProblem, seed: int) -> dict[str, Any]:
    """Every method of ``pb`` on one seed: per-step metrics, tracks, final estimate."""
    xi_true = np.clip(np.random.default_rng([seed, 7]).standard_normal(pb.k), -2.5, 2.5)
    world = _world(pb, xi_true, seed)
    out: dict[str, Any] = {"seed": seed, "xi_true": xi_true.tolist(), "methods": {}}
    for m in pb.methods:
        run = _WorldRun(pb, m, seed, world, xi_true)
        pos = pb.starts.copy()
        rows = []
        for s in range(pb.steps):
            pos, met = run.step(pos, s)
            rows.append(met)
        lo, hi = run.post.ci90
        out["methods"][m] = {
            "per_step": rows, "track": run.track, "xi_hat": run.post.mean.tolist(),
            "ci90": [lo.tolist(), hi.tolist()], "stranded": run.stranded,
            "below_draft": run.below_draft, "off_map": run.off_map, "skipped": run.skipped,
        }  # fmt: skip
    return out


# ---------------------------------------------------------------------------------- setup
def mission_scenario(
    scenario: Any, start_s: float | None, steps: int, horizon: int
) -> tuple[Any, int]:
    """(the scenario run long enough for the mission, database step of planning step 0).

    Planning step 0 covers flood time ``(start_s, start_s + dT]``: its reads
    are at the output time ``start_s + dT``, database step ``start_s / dT``.
    The scenario's duration is extended (never shortened) to hold every step
    of the mission (plans near the end see a shorter horizon). ``start_s`` None: the scenario's
    ``sensing_start_s``.
    """
    import dataclasses

    dt = float(scenario.output_dt_s)
    if start_s is None:
        start_s = float(scenario.sensing_start_s)
    if not (np.isfinite(start_s) and start_s >= 0):
        raise InputError(f"--sensing-start must be >= 0 s, got {start_s}")
    first = round(start_s / dt)
    if abs(first * dt - start_s) > 1e-6:
        raise InputError(f"--sensing-start {start_s:g} s is not a multiple of the {dt:g} s step")
    need = (first + steps) * dt  # the last horizon is capped at the database's end
    if need > scenario.duration_s:
        scenario = dataclasses.replace(scenario, duration_s=need)
    return scenario, first


def build_world_problem(
    cfg: Any, scenario: Any, db: CoefficientDatabase, first: int, *, progress: bool = False
) -> tuple[WorldProblem, dict[str, Any]]:
    """The shared part of the world experiment: starts, lanes, prior fit, model error."""
    from swarm.sensing.reachable import reach_radius_m, spread_starts
    from swarm.world.truth import TruthSpec

    grid = db.grid
    radius = reach_radius_m(cfg.speed_m_s, cfg.step_s, cfg.tau_s)
    fields = fields_function(scenario, workers=1)
    prior = prior_posterior(fields_function(scenario, workers=max(1, cfg.workers)), len(db.priors))
    depth0 = prior.fit.values[first, :, :, 2]
    vel_var = (prior.fit.jac[first, :, :, :2, :] ** 2).sum(axis=(-1, -2))
    wet = depth0 >= cfg.draft_m
    var = np.where(wet, vel_var, 0.0)
    starts = (
        np.array(cfg.starts, dtype=np.int64)
        if cfg.starts is not None
        else spread_starts(var, cfg.agents, radius, grid.spacing)
    )
    prone = prior.fit.values[first + cfg.steps - 1, :, :, 2] > scenario.flood_threshold_m
    spec = TruthSpec(kind=cfg.truth)
    pb = WorldProblem(
        scenario=scenario, db=db, grid=grid, first=first, steps=cfg.steps, agents=cfg.agents,
        horizon=cfg.horizon, radius_m=radius, step_s=float(scenario.output_dt_s), tau_s=cfg.tau_s,
        starts=starts, lanes=_lanes(prone, cfg.agents, radius, grid.spacing), truth=cfg.truth,
        truth_spec=spec, measure=cfg.measure, delta_m_s=cfg.delta_m_s,
        depth_error_m=cfg.depth_error_m, draft_m=cfg.draft_m,
        min_separation_m=cfg.min_separation_m, criterion=cfg.criterion,
        model_error=ModelError(), prior=prior, fields=fields, methods=cfg.method_list,
        condition=bool(cfg.extra.get("condition", False)),
    )  # fmt: skip
    seeds = [100_000 + i for i in range(cfg.calibration_seeds)]
    me, info = calibrate_model_error(
        scenario, fields, first=first, steps=cfg.steps, seeds=seeds, truth=spec,
        draft_m=cfg.draft_m,
    )  # fmt: skip
    pb.model_error = me
    import dataclasses

    info["model_error"] = {k: v for k, v in dataclasses.asdict(me).items() if k != "sd_map"}
    assert me.sd_map is not None
    info["model_error"]["sd_map_median"] = np.median(me.sd_map, axis=(0, 1, 2)).tolist()
    return pb, info


def summarise(
    records: list[dict[str, Any]], methods: tuple[str, ...], steps: int
) -> dict[str, Any]:
    """Per-step medians per method, CI coverage, strandings, and bootstrap ratio intervals."""
    out: dict[str, Any] = {}
    for m in methods:
        per = [r["methods"][m]["per_step"] for r in records]
        med: dict[str, Any] = {}
        for key in ("param_rmse", "a_opt", "interval_width", "criterion", "measurements"):
            arr = np.array([[p[s][key] for s in range(steps)] for p in per], dtype=np.float64)
            med[key] = [float(np.nanmedian(c)) if np.isfinite(c).any() else None for c in arr.T]
        sd = np.array([[p[s]["posterior_sd"] for s in range(steps)] for p in per])  # (n, S, k)
        med["posterior_sd"] = np.median(sd, axis=0).tolist()
        hits = np.array([p[-1]["ci90_hit"] for p in per], dtype=bool)
        med["ci90_coverage"] = float(hits.mean())
        for key in ("stranded", "below_draft", "off_map", "skipped"):
            med[key] = int(sum(r["methods"][m][key] for r in records))
        out[m] = med
    return out


def ratio_intervals(
    records: list[dict[str, Any]], methods: tuple[str, ...], *, draws: int = 2000
) -> dict[str, Any]:
    """Median final RMSE of ``planned`` over each other method's, with a 90 % bootstrap interval.

    Seeds are resampled in pairs (both methods ran on the same seed's world).
    """
    if "planned" not in methods:
        return {}
    rng = np.random.default_rng(2026)
    final = {m: np.array([r["methods"][m]["per_step"][-1]["param_rmse"] for r in records])
             for m in methods}  # fmt: skip
    n = len(records)
    out: dict[str, Any] = {}
    for m in methods:
        if m == "planned":
            continue
        point = float(np.median(final["planned"]) / np.median(final[m]))
        idx = rng.integers(n, size=(draws, n))
        boot = np.median(final["planned"][idx], axis=1) / np.median(final[m][idx], axis=1)
        lo, hi = np.quantile(boot, [0.05, 0.95])
        out[f"planned/{m}"] = {"ratio": point, "ci90": [float(lo), float(hi)]}
    return out


def run_world_experiment(
    cfg: Any, scenario: Any, db: CoefficientDatabase, first: int, *, progress: bool = False
) -> dict[str, Any]:
    """Every seed and method in the world; the experiment's result dict (see the CLI)."""
    import time
    from concurrent.futures import ThreadPoolExecutor

    from tqdm import tqdm

    t0 = time.perf_counter()
    if scenario.parameter_names != tuple(p.name for p in db.priors):
        raise InputError("the database's parameters are not the scenario's")
    if first + cfg.steps > db.times_s.size:
        raise InputError(f"{cfg.steps} steps from step {first} exceed the database's steps")
    pb, calib = build_world_problem(cfg, scenario, db, first, progress=progress)
    t1 = time.perf_counter()
    seeds = list(range(cfg.seed_offset, cfg.seed_offset + cfg.seeds))
    with ThreadPoolExecutor(max_workers=max(1, cfg.workers)) as ex:
        it = ex.map(lambda s: run_world_seed(pb, s), seeds)
        records = list(tqdm(it, total=len(seeds), desc="seeds", disable=not progress, unit="seed"))
    t2 = time.perf_counter()
    methods = summarise(records, pb.methods, cfg.steps)
    final = {m: {key: methods[m][key][-1] for key in ("param_rmse", "a_opt", "interval_width",
                                                      "criterion", "measurements")}
             for m in pb.methods}  # fmt: skip
    for m in pb.methods:
        final[m]["ci90_coverage"] = methods[m]["ci90_coverage"]
    return {
        "scenario": cfg.scenario, "truth": cfg.truth, "criterion": cfg.criterion,
        "measure": cfg.measure, "agents": cfg.agents, "horizon": cfg.horizon, "seeds": cfg.seeds,
        "steps": cfg.steps, "first_step": first, "sensing_start_s": first * float(scenario.output_dt_s),
        "delta_m_s": cfg.delta_m_s, "depth_error_m": cfg.depth_error_m, "draft_m": cfg.draft_m,
        "min_separation_m": cfg.min_separation_m, "estimator": "posterior",
        "reach_radius_m": pb.radius_m, "starts": pb.starts.tolist(), "calibration": calib,
        "param_names": [p.name for p in db.priors], "methods": methods, "final": final,
        "condition_on_past": pb.condition,
        "ratios": ratio_intervals(records, pb.methods),
        "seconds": {"start": t0, "setup": t1 - t0, "runs": t2 - t1},
        "records": records, "_pb": pb,
    }  # fmt: skip
