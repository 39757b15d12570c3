"""``swarm experiment sensing``: the PCE paper's Figs. 4-5, with baselines and a truth.

For every seed, hidden parameters xi* are drawn from the priors (standard
normal in prior standard deviations, clipped to +-2.5). The truth is the
flood model run at xi* (``truth="model"``, the default: the surrogate's own
error is then part of the problem) or the PCE evaluated at xi*
(``truth="pce"``: the planner in isolation). Then, for ``steps`` planning
steps of dT, every method chooses one drop per UAV inside its reachable set;
the drifters report the true velocity of their cell at that step plus a
uniform error within +-delta per component; the estimator updates.

Methods:

``planned``
    Receding horizon: plan ``horizon`` steps with the chosen criterion
    (default A-optimal), fly the first: :func:`swarm.sensing.step.plan_step`,
    the agents' planning step. For 2 UAVs x 2 steps (the paper's
    size) the plan is the proven A-optimum (branch and bound), otherwise
    greedy with exchange moves (not certified here: the certificate changes
    no drop and would only cost time). Rows are whitened by each cell's
    error (instrument plus surrogate), past measurements enter as
    information.
``paper``
    The same with the paper's criterion (eq. 9) taken literally.
``random``
    A uniformly random reachable cell per UAV.
``lawnmower``
    Each UAV sweeps its strip of the flood-prone area (the cells the PCE's
    mean depth floods at the last step) in lanes one reach radius apart,
    advancing one reach radius per step.
``max_variance``
    Each UAV takes the reachable cell where the predicted velocity variance
    under the current estimate is largest.

Estimator (all methods alike): Gauss-Newton on the PCE with the prior
N(0, I) (maximum a posteriori; exact in one step for a first-order PCE), row
errors sigma^2 = delta^2 / 3 + sigma_model^2; set-membership bounds on the
model linearised at the estimate with bounds delta + 3 sigma_model. With
``truth="pce"`` the surrogate error is zero by construction and is left out.

Reported per step, medians over seeds: the paper's criterion on all rows so
far (``criterion``), the RMSE of the estimate in prior standard deviations
(``param_rmse``), the mean set-membership interval width (``interval_width``,
prior SDs, box +-4) and the posterior trace (``a_opt``).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.app.sensing_world import WORLD_TRUTHS, _advance, _lanes, free_cells
from swarm.errors import InputError, SwarmError
from swarm.pce.grid import GridInfo
from swarm.sensing.design import criterion as design_criterion
from swarm.sensing.inverse import (
    Observations,
    flood_model_at,
    linearised,
    map_estimate,
    membership_bounds,
    refine_on_model,
)
from swarm.sensing.measurement import MeasurementModel
from swarm.sensing.model import VelocitySurrogate
from swarm.sensing.reachable import reach_radius_m, reachable_cells, spread_starts
from swarm.sensing.step import PlanSettings, plan_step

__all__ = ["METHODS", "SensingConfig", "run_cli", "run_experiment"]

METHODS: tuple[str, ...] = ("planned", "paper", "random", "lawnmower", "max_variance")
#: ``--truth``: a world with model error (the mission's), the model in the world, and the
#: cell experiments' truths (the flood model, or the PCE itself, read at cell centres).
TRUTHS: tuple[str, ...] = (*WORLD_TRUTHS, "model", "pce")
_METRICS = ("criterion", "param_rmse", "interval_width", "a_opt", "measurements")


@dataclass(frozen=True)
class SensingConfig:
    """Settings of the experiment (see the module docstring)."""

    scenario: str = "canyon"
    agents: int = 2
    horizon: int = 2
    steps: int = 10
    seeds: int = 20
    seed_offset: int = 0
    truth: str = "model-error"
    criterion: str = "a_opt"
    members: int = 40
    holdout: int = 10
    order: int = 2
    delta_m_s: float = 0.05
    speed_m_s: float = 10.0
    step_s: float = 90.0
    tau_s: float = 60.0
    first_step: int | None = None
    min_separation_m: float = 100.0
    methods: tuple[str, ...] | None = None
    database: str | None = None
    starts: tuple[tuple[int, int], ...] | None = None
    gauss_newton: int = 4
    estimator: str = "pce"
    workers: int = 2
    retrack_m: float = 0.0
    model_error_scale: float = 1.0
    measure: str = "velocity+depth"
    depth_error_m: float = 0.02
    draft_m: float = 0.05
    sensing_start_s: float | None = None
    calibration_seeds: int = 10
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def in_world(self) -> bool:
        """The truth is a world with drifters (the mission's configuration)."""
        return self.truth in WORLD_TRUTHS

    @property
    def method_list(self) -> tuple[str, ...]:
        """The methods run: as given, else every one (the world: all but ``paper``)."""
        if self.methods is not None:
            return self.methods
        return tuple(m for m in METHODS if m != "paper") if self.in_world else METHODS

    def check(self) -> None:
        """Raise InputError naming the first bad setting."""
        if self.agents < 1 or self.horizon < 1 or self.steps < 1 or self.seeds < 1:
            raise InputError("--agents, --horizon, --steps and --seeds must be >= 1")
        if self.truth not in TRUTHS:
            raise InputError(f"--truth must be one of {', '.join(TRUTHS)}, got {self.truth!r}")
        if self.measure not in ("velocity", "velocity+depth"):
            raise InputError(f"--measure must be velocity or velocity+depth, got {self.measure!r}")
        for name in ("depth_error_m", "draft_m"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"--{name[:-2].replace('_', '-')} must be > 0 m, got {v}")
        if self.calibration_seeds < 1:
            raise InputError(f"--calibration-seeds must be >= 1, got {self.calibration_seeds}")
        if self.criterion not in ("a_opt", "d_opt", "e_opt", "paper"):
            raise InputError(f"--criterion {self.criterion!r}: use a_opt, d_opt, e_opt or paper")
        unknown = [m for m in self.method_list if m not in METHODS]
        if unknown or not self.method_list:
            raise InputError(f"--methods: unknown {unknown}; choose from {', '.join(METHODS)}")
        if not self.delta_m_s > 0:
            raise InputError(f"--delta must be > 0 m/s, got {self.delta_m_s}")
        if not self.model_error_scale >= 0:
            raise InputError(f"--model-error-scale must be >= 0, got {self.model_error_scale}")
        if not self.retrack_m >= 0:
            raise InputError(f"--retrack must be >= 0 m, got {self.retrack_m}")
        if self.starts is not None and len(self.starts) != self.agents:
            raise InputError(f"--starts gives {len(self.starts)} cells for {self.agents} agents")


@dataclass
class _Problem:
    """What every seed and method shares."""

    cfg: SensingConfig
    sur: VelocitySurrogate
    scenario: Any
    priors_mean: NDArray[np.float64]
    priors_std: NDArray[np.float64]
    shape: tuple[int, int]
    spacing: tuple[float, float]
    grid: GridInfo
    radius: float
    first: int
    starts: NDArray[np.int64]
    lanes: list[NDArray[np.float64]]
    prone: NDArray[np.bool_]
    depth_mean: NDArray[np.float64]


def _sigma_noise(cfg: SensingConfig) -> float:
    return cfg.delta_m_s / np.sqrt(3.0)


class _Run:
    """One method on one seed."""

    def __init__(self, pb: _Problem, method: str, seed: int, truth: NDArray[np.float64]):
        self.pb = pb
        self.method = method
        self.truth = truth  # (T, ny, nx, 2)
        self.rng = np.random.default_rng([seed, METHODS.index(method)])
        self.noise_rng = np.random.default_rng([seed, 99])
        self.k = pb.sur.k
        self.cells: list[tuple[int, int, int]] = []  # (step, row, col)
        self.y: list[NDArray[np.float64]] = []
        self.xi = np.zeros(self.k)
        self.cov: NDArray[np.float64] = np.eye(self.k)
        self.xi_model: NDArray[np.float64] | None = None
        self.path_s = np.zeros(pb.cfg.agents)
        self.path_started = np.zeros(pb.cfg.agents, dtype=bool)
        self.track: list[NDArray[np.int64]] = []
        # deployed drifters: position (x, y) in metres from the map's corner, alive flag
        self.drifter_xy = np.zeros((0, 2))
        self.drifter_alive = np.zeros(0, dtype=bool)
        self.remeasured = 0
        use_model_error = pb.cfg.truth == "model"
        self.model_error = use_model_error

    # -- measurement model at the current estimate -----------------------------------
    def _obs(self) -> Observations:
        st = np.array([t for t, _, _ in self.cells], dtype=np.int64)
        cells = np.array([[r, c] for _, r, c in self.cells], dtype=np.int64).reshape(-1, 2)
        return Observations.build(st, cells, np.array(self.y).reshape(-1, 2), self.pb.cfg.delta_m_s)

    def _error_scale(self) -> float:
        return self.pb.cfg.model_error_scale if self.model_error else 0.0

    def _stacked(
        self, xi: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Rows (m, k), observations minus intercept (m,), model sigma (m,) of all measurements."""
        return linearised(self.pb.sur, self._obs(), xi, model_error_scale=self._error_scale())

    def _estimate(self) -> None:
        est = map_estimate(
            self.pb.sur,
            self._obs(),
            model_error_scale=self._error_scale(),
            xi0=self.xi,
            iterations=self.pb.cfg.gauss_newton,
        )
        self.xi, self.cov = est.xi, est.cov
        if self.pb.cfg.estimator == "model":
            self._refine_with_model()

    def _refine_with_model(self) -> None:
        """Levenberg-Marquardt on the flood model itself (:func:`refine_on_model`)."""
        obs = self._obs()
        starts = [self.xi] + ([self.xi_model] if self.xi_model is not None else [])
        est = refine_on_model(
            flood_model_at(self.pb.scenario, obs), obs, starts, iterations=self.pb.cfg.gauss_newton
        )
        self.xi, self.cov = est.xi, est.cov
        self.xi_model = est.xi.copy()

    def _info(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Prior-plus-past information in whitened units, and the raw past rows."""
        if not self.cells:
            return np.eye(self.k), np.zeros((0, self.k))
        sn = _sigma_noise(self.pb.cfg)
        a, _, sm = self._stacked(self.xi)
        w = sn * sn / (sn * sn + sm * sm)
        return np.eye(self.k) + (a * w[:, None]).T @ a / (sn * sn), a

    # -- methods ---------------------------------------------------------------------
    def _reach(self, cell: NDArray[np.int64]) -> NDArray[np.int64]:
        pb = self.pb
        return reachable_cells((int(cell[0]), int(cell[1])), pb.radius, pb.spacing, pb.shape)

    def _free(self, cells: NDArray[np.int64], taken: list[NDArray[np.int64]]) -> NDArray[np.bool_]:
        return free_cells(cells, taken, self.pb.spacing, self.pb.cfg.min_separation_m)

    def choose(self, pos: NDArray[np.int64], t: int) -> NDArray[np.int64]:
        pb, cfg = self.pb, self.pb.cfg
        j = cfg.agents
        if self.method in ("planned", "paper"):
            crit = cfg.criterion if self.method == "planned" else "paper"
            paper = crit == "paper"
            h = min(cfg.horizon, pb.sur.shape[0] - t)
            settings = PlanSettings(
                horizon=cfg.horizon, criterion=crit, radius_m=pb.radius,
                min_separation_m=cfg.min_separation_m, retrack_m=cfg.retrack_m, certify=False,
            )  # fmt: skip
            # the paper's criterion taken literally: rows not weighted by the surrogate's error
            scale = 0.0 if paper else self._error_scale()
            measurement = MeasurementModel(delta_m_s=cfg.delta_m_s, model_error_scale=scale)
            predicted = self._predict_drifters(self.xi, t, h) if cfg.retrack_m > 0 else {}
            f0, past = self._info()
            plan = plan_step(
                pb.sur, (self.xi, f0), pos, settings, step=t, spacing=pb.spacing,
                measurement=measurement, past_rows=past if paper else None, drifters=predicted,
            )  # fmt: skip
            return plan.first
        out: list[NDArray[np.int64]] = []
        for u in range(j):
            cand = self._reach(pos[u])
            cand = cand[self._free(cand, out)]
            if len(cand) == 0:
                raise InputError(f"agent {u} has no free reachable cell at step {t}")
            if self.method == "random":
                pick = cand[int(self.rng.integers(len(cand)))]
            elif self.method == "max_variance":
                _, jac = pb.sur.at(self.xi, t, cand)
                var = np.einsum("nri,ij,nrj->n", jac, self.cov, jac)
                pick = cand[int(np.argmax(var))]
            else:  # lawnmower
                pick = self._lawn(u, pos[u], cand)
            out.append(pick)
        return np.array(out, dtype=np.int64)

    def _lawn(self, u: int, cell: NDArray[np.int64], cand: NDArray[np.int64]) -> NDArray[np.int64]:
        pb = self.pb
        hx, hy = pb.spacing
        here = np.array([cell[1] * hx, cell[0] * hy])
        lane = pb.lanes[u]
        if not self.path_started[u]:
            d = float(np.linalg.norm(lane[0] - here))
            if d > pb.radius:
                target = here + (lane[0] - here) * (pb.radius / d)
            else:
                self.path_started[u] = True
                target, self.path_s[u] = _advance(lane, 0.0, pb.radius - d)
        else:
            target, self.path_s[u] = _advance(lane, float(self.path_s[u]), pb.radius)
        xy = np.column_stack([cand[:, 1] * hx, cand[:, 0] * hy])
        return cand[int(np.argmin(((xy - target) ** 2).sum(axis=1)))]

    # -- drifters (re-tracking) -------------------------------------------------------
    def _cells_of(self, xy: NDArray[np.float64]) -> NDArray[np.int64]:
        return self.pb.grid.cells_of(xy)

    def _near(self, cells: NDArray[np.int64], dcells: NDArray[np.int64]) -> NDArray[np.bool_]:
        hx, hy = self.pb.spacing
        dy = (cells[:, None, 0] - dcells[None, :, 0]) * hy
        dx = (cells[:, None, 1] - dcells[None, :, 1]) * hx
        return np.asarray(dx * dx + dy * dy <= self.pb.cfg.retrack_m**2)

    def _move(
        self, xy: NDArray[np.float64], alive: NDArray[np.bool_], vel_at: Any
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Advect drifters through one step with the cell velocities ``vel_at(cells)``."""
        hx, hy = self.pb.spacing
        ny, nx = self.pb.shape
        xy, alive = xy.copy(), alive.copy()
        sub = 9
        dt = self.pb.cfg.step_s / sub
        for _ in range(sub):
            if not alive.any():
                break
            v = vel_at(self._cells_of(xy[alive]))
            xy[alive] += v * dt
            inside = (xy[:, 0] >= 0) & (xy[:, 0] < nx * hx) & (xy[:, 1] >= 0) & (xy[:, 1] < ny * hy)
            alive &= inside
        return xy, alive

    def _predict_drifters(
        self, xi: NDArray[np.float64], t: int, h: int
    ) -> dict[int, NDArray[np.int64]]:
        """Cells of the alive drifters at steps t..t+h-1, advected with the PCE at ``xi``."""
        xy, alive = self.drifter_xy, self.drifter_alive
        out: dict[int, NDArray[np.int64]] = {}
        for s in range(h):
            out[t + s] = self._cells_of(xy[alive])
            if s + 1 < h:
                step = t + s
                xy, alive = self._move(xy, alive, lambda c, st=step: self.pb.sur.at(xi, st, c)[0])
        return out

    # -- one step --------------------------------------------------------------------
    def _measure(self, t: int, cell: NDArray[np.int64]) -> None:
        cfg = self.pb.cfg
        v = self.truth[t, cell[0], cell[1]]
        noise = self.noise_rng.uniform(-cfg.delta_m_s, cfg.delta_m_s, 2)
        self.cells.append((t, int(cell[0]), int(cell[1])))
        self.y.append(v + noise)

    def step(self, pos: NDArray[np.int64], t: int) -> tuple[NDArray[np.int64], dict[str, float]]:
        cfg, pb = self.pb.cfg, self.pb
        cells = self.choose(pos, t)
        for c in cells:
            self._measure(t, c)
        if cfg.retrack_m > 0 and self.drifter_alive.any():
            idx = np.nonzero(self.drifter_alive)[0]
            dcells = self._cells_of(self.drifter_xy[idx])
            seen = self._near(cells, dcells).any(axis=0)
            for i in np.nonzero(seen)[0]:
                self._measure(t, dcells[i])
                self.remeasured += 1
        new = pb.grid.centres_m(cells)
        self.drifter_xy = np.vstack([self.drifter_xy, new])
        self.drifter_alive = np.concatenate([self.drifter_alive, np.ones(len(cells), dtype=bool)])
        self.track.append(cells.copy())
        self._estimate()
        if cfg.retrack_m > 0:
            self.drifter_xy, self.drifter_alive = self._move(
                self.drifter_xy, self.drifter_alive, lambda c: self.truth[t, c[:, 0], c[:, 1]]
            )
        return cells, self.metrics()

    def metrics(self) -> dict[str, float]:
        cfg = self.pb.cfg
        a, _, _ = self._stacked(self.xi)
        crit = design_criterion("paper", a, delta=cfg.delta_m_s)
        try:
            sm_bounds = membership_bounds(
                self.pb.sur, self._obs(), self.xi, model_error_scale=self._error_scale()
            )
            width = float(np.mean(sm_bounds.width))
        except SwarmError:
            width = float("nan")
        return {
            "criterion": float(crit),
            "param_rmse": float("nan"),  # filled by the caller (needs the truth)
            "interval_width": width,
            "a_opt": float(np.trace(self.cov)),
            "measurements": float(len(self.cells)),
        }


def _truth(pb: _Problem, xi_true: NDArray[np.float64]) -> NDArray[np.float64]:
    t, ny, nx = pb.sur.shape
    if pb.cfg.truth == "pce":
        out = np.empty((t, ny, nx, 2))
        cells = np.indices((ny, nx)).reshape(2, -1).T
        for s in range(t):
            v, _ = pb.sur.at(xi_true, s, cells)
            out[s] = v.reshape(ny, nx, 2)
        return out
    from swarm.pce.build import run_member

    params = pb.priors_mean + pb.priors_std * xi_true
    res = run_member(pb.scenario, params)
    if res["vx"].shape != (t, ny, nx):
        raise InputError(
            f"the flood model gives {res['vx'].shape} velocity steps, the database {(t, ny, nx)}"
        )
    return np.stack([res["vx"], res["vy"]], axis=-1)


def _one_seed(pb: _Problem, seed: int) -> dict[str, Any]:
    cfg = pb.cfg
    rng = np.random.default_rng([seed, 7])
    xi_true = np.clip(rng.standard_normal(pb.sur.k), -2.5, 2.5)
    truth = _truth(pb, xi_true)
    out: dict[str, Any] = {"seed": seed, "xi_true": xi_true.tolist(), "methods": {}}
    for m in cfg.method_list:
        run = _Run(pb, m, seed, truth)
        pos = pb.starts.copy()
        rows = []
        for s in range(cfg.steps):
            pos, met = run.step(pos, pb.first + s)
            met["param_rmse"] = float(np.sqrt(np.mean((run.xi - xi_true) ** 2)))
            rows.append(met)
        out["methods"][m] = {
            "per_step": rows,
            "track": [t.tolist() for t in run.track],
            "xi_hat": run.xi.tolist(),
        }
    return out


def _database(cfg: SensingConfig, scenario: Any, workdir: Path, progress: bool) -> tuple[Any, dict]:
    from swarm.pce.build import build_database
    from swarm.pce.database import read_database

    if cfg.database:
        db = read_database(cfg.database)
        return db, {"path": cfg.database, "built": False}
    path = workdir / f"{scenario.name}-o{cfg.order}-m{cfg.members}-d{scenario.duration_s:g}.h5"
    if path.exists():
        try:
            return read_database(path), {"path": str(path), "built": False, "reused": True}
        except SwarmError:
            path.unlink()
    rep = build_database(
        scenario, path, members=cfg.members, holdout=cfg.holdout, order=cfg.order, progress=progress
    )
    return read_database(path), {
        "path": str(path),
        "built": True,
        "seconds": rep.total_s,
        "holdout_rel_error": rep.holdout_rel_error,
    }


def _database_in(
    cfg: SensingConfig, scenario: Any, workdir: str | Path | None, progress: bool
) -> tuple[Any, dict]:
    """:func:`_database` in ``workdir``, or in a temporary folder removed after."""
    if workdir is not None:
        return _database(cfg, scenario, Path(workdir), progress)
    with tempfile.TemporaryDirectory(prefix="swarm-sensing-") as tmp:
        return _database(cfg, scenario, Path(tmp), progress)


def run_experiment(
    cfg: SensingConfig, *, progress: bool = True, workdir: str | Path | None = None
) -> dict[str, Any]:
    """Run every seed and method; return per-step medians and the per-seed records."""
    from swarm.flood.scenario import load_scenario

    cfg.check()
    scenario = load_scenario(cfg.scenario)
    t0 = time.perf_counter()
    first_world = 0
    if cfg.in_world:
        from swarm.app.sensing_world import mission_scenario

        scenario, first_world = mission_scenario(
            scenario, cfg.sensing_start_s, cfg.steps, cfg.horizon
        )
    db, db_info = _database_in(cfg, scenario, workdir, progress)
    if cfg.in_world:
        from swarm.app.sensing_world import run_world_experiment

        res = run_world_experiment(cfg, scenario, db, first_world, progress=progress)
        res["database"] = db_info
        res["seconds"]["setup"] += res["seconds"].pop("start", 0.0) - t0
        return res
    sur = VelocitySurrogate(db)
    t_steps, ny, nx = sur.shape
    first = t_steps - cfg.steps if cfg.first_step is None else cfg.first_step
    if first < 0 or first + cfg.steps > t_steps:
        raise InputError(
            f"{cfg.steps} steps from step {first} do not fit the database's {t_steps} steps "
            f"(lower --steps or --first-step)"
        )
    if scenario.parameter_names != tuple(p.name for p in db.priors):
        raise InputError(
            f"database parameters {[p.name for p in db.priors]} are not the scenario's "
            f"{list(scenario.parameter_names)}"
        )
    spacing = db.grid.spacing
    radius = reach_radius_m(cfg.speed_m_s, cfg.step_s, cfg.tau_s)
    var = (sur._coef[1:, first] ** 2).sum(axis=(0, 2)).reshape(ny, nx)
    if cfg.starts is not None:
        starts = np.array(cfg.starts, dtype=np.int64)
        if ((starts < 0) | (starts >= np.array([ny, nx]))).any():
            raise InputError(f"--starts: a cell is outside the {ny}x{nx} map")
    else:
        starts = spread_starts(var, cfg.agents, radius, spacing)
    depth_mean = (
        db.coef["depth"][0, first + cfg.steps - 1].astype(np.float64)
        if "depth" in db.coef
        else np.zeros((ny, nx))
    )
    # the flood-prone area the lawnmower sweeps: expected wet at the last step
    prone = depth_mean > scenario.flood_threshold_m
    if prone.sum() < cfg.agents:
        prone = var > 0.1 * var.max() if var.max() > 0 else np.ones((ny, nx), dtype=bool)
    pb = _Problem(
        cfg=cfg,
        sur=sur,
        scenario=scenario,
        priors_mean=np.array([p.mean for p in db.priors]),
        priors_std=np.array([p.std for p in db.priors]),
        shape=(ny, nx),
        spacing=spacing,
        grid=db.grid,
        radius=radius,
        first=first,
        starts=starts,
        lanes=_lanes(prone, cfg.agents, radius, spacing),
        prone=prone,
        depth_mean=depth_mean,
    )
    t1 = time.perf_counter()
    from tqdm import tqdm

    seeds = list(range(cfg.seed_offset, cfg.seed_offset + cfg.seeds))
    with ThreadPoolExecutor(max_workers=max(1, cfg.workers)) as ex:
        it = ex.map(lambda s: _one_seed(pb, s), seeds)
        records = list(tqdm(it, total=len(seeds), desc="seeds", disable=not progress, unit="seed"))
    t2 = time.perf_counter()
    methods: dict[str, dict[str, list[float]]] = {}
    for m in cfg.method_list:
        methods[m] = {}
        for key in _METRICS:
            arr = np.array([[r["methods"][m]["per_step"][s][key] for s in range(cfg.steps)]
                            for r in records])  # fmt: skip
            med = [float(np.nanmedian(col)) if np.isfinite(col).any() else None for col in arr.T]
            methods[m][key] = med  # type: ignore[assignment]
    final = {m: {key: methods[m][key][-1] for key in _METRICS} for m in cfg.method_list}
    ratios = {}
    if "random" in cfg.method_list:
        rr = np.array([r["methods"]["random"]["per_step"][-1]["param_rmse"] for r in records])
        for m in cfg.method_list:
            mm = np.array([r["methods"][m]["per_step"][-1]["param_rmse"] for r in records])
            ratios[m] = float(np.median(rr) / np.median(mm)) if np.median(mm) > 0 else None
    return {
        "scenario": cfg.scenario,
        "truth": cfg.truth,
        "criterion": cfg.criterion,
        "agents": cfg.agents,
        "horizon": cfg.horizon,
        "seeds": cfg.seeds,
        "steps": cfg.steps,
        "first_step": first,
        "delta_m_s": cfg.delta_m_s,
        "retrack_m": cfg.retrack_m,
        "estimator": cfg.estimator,
        "reach_radius_m": radius,
        "starts": starts.tolist(),
        "database": db_info,
        "methods": methods,
        "final": final,
        "rmse_gain_vs_random": ratios,
        "seconds": {"setup": t1 - t0, "runs": t2 - t1},
        "records": records,
        "_pb": pb,
    }


def markdown_table(res: dict[str, Any]) -> str:
    """Final-step medians per method, and the per-step RMSE."""
    lines = [
        f"# sensing experiment: {res['scenario']}, truth={res['truth']}, "
        f"{res['agents']} UAVs x {res['horizon']}-step horizon, {res['steps']} steps, "
        f"{res['seeds']} seeds (medians)",
        "",
        "| method | paper criterion | param RMSE (prior SD) | interval width | trace cov | RMSE gain vs random |",
        "|---|---|---|---|---|---|",
    ]

    def f(x: Any) -> str:
        return "n/a" if x is None or not np.isfinite(x) else f"{x:.4g}"

    for m, v in res["final"].items():
        g = res["rmse_gain_vs_random"].get(m)
        lines.append(
            f"| {m} | {f(v['criterion'])} | {f(v['param_rmse'])} | {f(v['interval_width'])} "
            f"| {f(v['a_opt'])} | {f(g)} |"
        )
    lines += ["", "param RMSE per step:", ""]
    lines.append("| step | " + " | ".join(res["methods"]) + " |")
    lines.append("|---|" + "---|" * len(res["methods"]))
    for s in range(res["steps"]):
        lines.append(
            f"| {s + 1} | "
            + " | ".join(f(res["methods"][m]["param_rmse"][s]) for m in res["methods"])
            + " |"
        )
    return "\n".join(lines) + "\n"


def write_figures(res: dict[str, Any], out: Path) -> list[str]:
    """trajectories.png (seed 0 on the depth map, like Figs. 4-5) and uncertainty.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pb: _Problem = res["_pb"]
    rec = res["records"][0]
    methods = list(res["methods"])
    fig, axes = plt.subplots(1, len(methods), figsize=(3.6 * len(methods), 3.4), squeeze=False)
    hx, hy = pb.spacing
    ny, nx = pb.shape
    ext = (0, nx * hx, ny * hy, 0)
    for ax, m in zip(axes[0], methods, strict=True):
        ax.imshow(pb.depth_mean, cmap="Blues", extent=ext)
        track = np.array(rec["methods"][m]["track"])  # (steps, j, 2)
        for u in range(track.shape[1]):
            pts = np.vstack([pb.starts[u][None], track[:, u]])
            xy = pb.grid.centres_m(pts)
            ax.plot(xy[:, 0], xy[:, 1], "-o", ms=3, lw=1.2)
        ax.set_title(m, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("drops of seed 0 on the mean depth at the last step", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "trajectories.png", dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    steps = np.arange(1, res["steps"] + 1)
    for ax, key, title in zip(
        axes,
        ("param_rmse", "interval_width", "criterion"),
        ("parameter RMSE (prior SD)", "set-membership width (prior SD)", "paper criterion"),
        strict=True,
    ):
        for m in methods:
            vals = [np.nan if v is None else v for v in res["methods"][m][key]]
            ax.plot(steps, vals, "-o", ms=3, label=m)
        ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_title(title, fontsize=9)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "uncertainty.png", dpi=110)
    plt.close(fig)
    return ["trajectories.png", "uncertainty.png"]


def _starts_arg(text: str | None) -> tuple[tuple[int, int], ...] | None:
    if not text:
        return None
    try:
        pairs = [tuple(int(v) for v in p.split(",")) for p in text.split(";") if p.strip()]
    except ValueError as exc:
        raise InputError(f"--starts {text!r}: expected 'row,col;row,col'") from exc
    if any(len(p) != 2 for p in pairs):
        raise InputError(f"--starts {text!r}: expected 'row,col;row,col'")
    return tuple((p[0], p[1]) for p in pairs)


def run_cli(args: argparse.Namespace) -> dict[str, Any]:
    """``swarm experiment sensing``."""
    from swarm.app.args import check_out_dir

    out = check_out_dir(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    cfg = SensingConfig(
        scenario=args.scenario,
        agents=args.agents,
        horizon=args.horizon,
        steps=args.steps,
        seeds=args.seeds,
        truth=args.truth,
        criterion=args.criterion,
        order=args.order,
        members=args.members,
        database=args.database,
        delta_m_s=args.delta,
        estimator=args.estimator,
        first_step=args.first_step,
        starts=_starts_arg(args.starts),
        min_separation_m=args.min_separation,
        methods=tuple(args.methods) if args.methods else None,
        measure=args.measure,
        depth_error_m=args.depth_error,
        draft_m=args.draft,
        sensing_start_s=args.sensing_start,
        calibration_seeds=args.calibration_seeds,
        extra={"condition": bool(args.condition_on_past)},
        workers=args.workers,
        retrack_m=args.retrack,
        model_error_scale=args.model_error_scale,
    )
    progress = not args.no_progress and not args.json
    res = run_experiment(cfg, progress=progress, workdir=out)
    public = {k: v for k, v in res.items() if not k.startswith("_")}
    table, figures = markdown_table, write_figures
    if cfg.in_world:
        from swarm.app.sensing_world_report import world_figures, world_markdown

        table, figures = world_markdown, world_figures
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "table.md").write_text(table(res))
        (out / "results.json").write_text(json.dumps(public, indent=2) + "\n")
        public["figures"] = figures(res, out)
    if not args.json:
        print(table(res), end="")
    public.pop("records", None) if args.json else None
    return public
