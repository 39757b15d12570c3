"""One planning step: where every UAV of a team drops next, the same for the agents and the experiment.

:func:`plan_step` takes the surrogate (a
:class:`~swarm.sensing.model.VelocitySurrogate`), the current estimate and
its information (the prior), the UAVs' cells and the :class:`PlanSettings`,
and

1. builds the rows of every candidate drop from the
   :class:`~swarm.sensing.measurement.MeasurementModel` at the estimate
   (whitened for the surrogate's error), with the rows of deployed drifters a
   drop would re-measure (``settings.retrack_m``, ``drifters``);
2. chooses the plan: with ``method="auto"``, the proven optimum
   (:func:`~swarm.sensing.exact.solve_two_step_exact`, branch and bound) for
   the paper's size (2 UAVs x 2 steps, A-optimal, k <= 4, two rows a drop),
   else greedy with exchange moves
   (:func:`~swarm.sensing.select.solve_drops`);
3. when the plan is not proven optimal and the criterion is A-optimal, certifies
   it (``settings.certify``): the lower bound of the convex relaxation
   (:func:`~swarm.sensing.relax.bound_drops`, the Joshi-Boyd SDP in cvxpy by
   default) and the gap ``(value - lower) / lower``.

Cost of the certificate, measured on the canyon database (50 x 50 cells of
40 x 30 m, k = 4, 300 m reach, greedy plans from spread starts, prior N(0, I);
one run each on 2 shared cores, 2026-12-22, ``plan_step(..., certify=True)``):

====  ==========  =========  ========  =====  =========
UAVs  steps       SDP vars   cvxpy s   fw s   gap cvxpy
====  ==========  =========  ========  =====  =========
2     2           1517       0.82      0.05   9.4 %
3     2           2542       1.41      0.03   2.7 %
4     2           3716       4.24      0.23   2.3 %
2     3           3722       8.73      0.03   2.6 %
3     3           6123       23.2      0.05   4.7 %
====  ==========  =========  ========  =====  =========

(the greedy plan itself: 0.02-0.16 s; Frank-Wolfe's bound is the tighter one,
gaps 9.0, 2.2, 2.1, 1.9, 3.8 %). ``certify=None`` therefore certifies up to
``AUTO_CERTIFY_CANDIDATES`` = 3000 SDP variables: the canyon's 2 x 2 and
3 x 2 (under 1.5 s); ``bound="fw"`` with ``certify=True`` certifies any size
in well under a second.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InputError
from swarm.sensing.measurement import MeasurementModel
from swarm.sensing.model import FieldSurrogate
from swarm.sensing.problem import PLAN_CRITERIA, DropProblem, RowsFn
from swarm.sensing.reachable import reachable_cells
from swarm.sensing.relax import bound_drops, certified_gap
from swarm.sensing.select import DropPlan, solve_drops, solve_two_step_exact

__all__ = [
    "AUTO_CERTIFY_CANDIDATES",
    "METHODS",
    "PlanSettings",
    "StepPlan",
    "certify_plan",
    "plan_step",
]

#: Planner choices of :class:`PlanSettings`.
METHODS: tuple[str, ...] = ("auto", "exact", "greedy", "relaxed", "exhaustive")

#: ``certify=None`` certifies a plan when the SDP has at most this many variables (the
#: candidate (UAV, step, cell) triples: every cell within (s + 1) reach radii of each UAV).
AUTO_CERTIFY_CANDIDATES = 3000


@dataclass(frozen=True)
class PlanSettings:
    """How a team plans its drops (the mission's constants; checked once).

    Parameters
    ----------
    horizon : int
        Drops planned per UAV (receding horizon; only the first is flown),
        capped by the surrogate's remaining steps; >= 1.
    criterion : str
        One of :data:`~swarm.sensing.problem.PLAN_CRITERIA` (``"a_opt"``
        default; ``"paper"`` is the PCE paper's eq. 9).
    method : str
        One of :data:`METHODS`. ``"auto"``: ``"exact"`` where it applies
        (2 UAVs x 2 steps, ``a_opt``, k <= 4, two rows a drop, no
        re-tracking), else ``"greedy"``.
    radius_m : float
        Reach between drops, m (``v (dT - tau)``: 300 m in the paper).
    min_separation_m : float
        Least distance between two UAVs' drops of one step, m.
    retrack_m : float
        A drop re-measures the deployed drifters predicted within this many
        metres of it (0: off, the paper). Re-tracking rules out ``"exact"``.
    exchange_rounds : int
        Exchange rounds of the greedy and relaxed planners.
    certify : bool or None
        Certify a plan that is not proven optimal (A-optimal only): True
        always, False never, None (default) when it is cheap: always with
        ``bound="fw"``, with cvxpy when the SDP has at most
        ``certify_max_candidates`` variables.
    bound : {"cvxpy", "fw"}
        The relaxation of the certificate: the Joshi-Boyd SDP (cvxpy) or
        Frank-Wolfe over the path hull (faster, and tighter).
    certify_max_candidates : int
        See ``certify``.

    Raises
    ------
    InputError
        A bad field (the message names it).
    """

    horizon: int = 2
    criterion: str = "a_opt"
    method: str = "auto"
    radius_m: float = 300.0
    min_separation_m: float = 0.0
    retrack_m: float = 0.0
    exchange_rounds: int = 5
    certify: bool | None = None
    bound: str = "cvxpy"
    certify_max_candidates: int = AUTO_CERTIFY_CANDIDATES

    def __post_init__(self) -> None:
        if int(self.horizon) < 1:
            raise InputError(f"horizon must be >= 1 step, got {self.horizon}")
        if self.criterion not in PLAN_CRITERIA:
            raise InputError(f"criterion {self.criterion!r}: use one of {', '.join(PLAN_CRITERIA)}")
        if self.method not in METHODS:
            raise InputError(f"method {self.method!r}: use one of {', '.join(METHODS)}")
        for name in ("radius_m", "min_separation_m", "retrack_m"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be finite and >= 0 m, got {v}")
        if int(self.exchange_rounds) < 0:
            raise InputError(f"exchange_rounds must be >= 0, got {self.exchange_rounds}")
        if self.bound not in ("cvxpy", "fw"):
            raise InputError(f"bound must be 'cvxpy' or 'fw', got {self.bound!r}")
        if int(self.certify_max_candidates) < 0:
            raise InputError(
                f"certify_max_candidates must be >= 0, got {self.certify_max_candidates}"
            )


@dataclass(frozen=True, eq=False)
class StepPlan:
    """A team's plan for one step, and how it was chosen.

    Attributes
    ----------
    cells : ndarray (j, h, 2)
        (row, col) of UAV u's drop at planning step s (s = 0 is flown now).
    value : float
        The criterion of the plan with the past information (a_opt: summed
        posterior variance of the normalised parameters).
    criterion : str
    method : str
        The planner that chose it: ``"exact"``, ``"exhaustive"``,
        ``"greedy"`` or ``"relaxed"``.
    proven_optimal : bool
        The plan is the optimum of its problem (exact or exhaustive).
    lower_bound : float or None
        Certified lower bound of the optimum (when certified, or from
        ``method="relaxed"``); None otherwise.
    gap : float or None
        ``(value - lower_bound) / lower_bound`` (>= 0): the plan is within
        this fraction of the optimum; 0 when proven optimal; None when not
        certified.
    bound_method : str or None
        ``"cvxpy-CLARABEL"``, ``"fw"``, ... (None: no bound).
    plan_s, bound_s : float
        Wall seconds of the choice (rows included) and of the bound.
    evaluations : int
        The planner's criterion evaluations (work measure).
    """

    cells: NDArray[np.int64]
    value: float
    criterion: str
    method: str
    proven_optimal: bool
    lower_bound: float | None = None
    gap: float | None = None
    bound_method: str | None = None
    plan_s: float = 0.0
    bound_s: float = 0.0
    evaluations: int = 0

    @property
    def first(self) -> NDArray[np.int64]:
        """(j, 2) the drops flown now."""
        return self.cells[:, 0]


def _near(
    cells: NDArray[np.int64], dcells: NDArray[np.int64], spacing: tuple[float, float], r_m: float
) -> NDArray[np.bool_]:
    """(n, m): drifter m lies within ``r_m`` metres of drop n (cell centres)."""
    hx, hy = spacing
    dy = (cells[:, None, 0] - dcells[None, :, 0]) * hy
    dx = (cells[:, None, 1] - dcells[None, :, 1]) * hx
    return np.asarray(dx * dx + dy * dy <= r_m**2)


def _candidates(problem: DropProblem) -> int:
    """Variables of the Joshi-Boyd SDP: cells within (s + 1) radii, per UAV and step."""
    n = 0
    for c in problem.starts:
        for s in range(problem.horizon):
            r_m = (s + 1) * problem.radius_m
            cell = (int(c[0]), int(c[1]))
            n += len(
                reachable_cells(cell, r_m, problem.spacing, problem.shape, no_fly=problem.no_fly)
            )
    return n


def _setup(
    surrogate: FieldSurrogate,
    prior: tuple[NDArray[np.float64], NDArray[np.float64]],
    starts: NDArray[np.int64],
    settings: PlanSettings,
    *,
    step: int,
    spacing: tuple[float, float],
    measurement: MeasurementModel | None,
    no_fly: NDArray[np.bool_] | None,
    past_rows: NDArray[np.float64] | None,
    drifters: Mapping[int, NDArray[np.int64]] | None,
) -> tuple[DropProblem, RowsFn, MeasurementModel]:
    """The checked problem, its rows function and the measurement model of one step."""
    meas = MeasurementModel() if measurement is None else measurement
    k = surrogate.k
    xi = np.asarray(prior[0], dtype=np.float64).reshape(-1).copy()
    if xi.shape != (k,) or not np.isfinite(xi).all():
        raise InputError(f"prior: xi must be {k} finite values, got shape {xi.shape}")
    h = max(1, min(int(settings.horizon), surrogate.shape[0] - int(step)))
    problem = DropProblem(
        starts=starts, horizon=h, first_step=step, radius_m=settings.radius_m, spacing=spacing,
        shape=(surrogate.shape[1], surrogate.shape[2]), k=k, prior_info=prior[1],
        sigma_e=meas.sigma_m_s, delta=meas.delta_m_s, criterion=settings.criterion,
        min_separation_m=settings.min_separation_m, no_fly=no_fly, past_rows=past_rows,
    )  # fmt: skip
    predicted = dict(drifters or {}) if settings.retrack_m > 0 else {}

    def rows(st: int, cells: NDArray[np.int64]) -> NDArray[np.float64]:
        own = meas.rows(surrogate, xi, st, cells)
        dcells = predicted.get(st)
        if dcells is None or len(dcells) == 0:
            return own
        # drifters predicted within reach of each candidate drop are re-measured too
        dc = np.asarray(dcells, dtype=np.int64).reshape(-1, 2)
        near = _near(cells, dc, problem.spacing, settings.retrack_m)  # (n, m)
        extra = near[:, :, None, None] * meas.rows(surrogate, xi, st, dc)[None]
        return np.concatenate([own, extra.reshape(len(cells), -1, k)], axis=1)

    return problem, rows, meas


def plan_step(
    surrogate: FieldSurrogate,
    prior: tuple[NDArray[np.float64], NDArray[np.float64]],
    starts: NDArray[np.int64],
    settings: PlanSettings,
    *,
    step: int,
    spacing: tuple[float, float],
    measurement: MeasurementModel | None = None,
    no_fly: NDArray[np.bool_] | None = None,
    past_rows: NDArray[np.float64] | None = None,
    drifters: Mapping[int, NDArray[np.int64]] | None = None,
) -> StepPlan:
    """Plan a team's next drops (see the module docstring).

    Parameters
    ----------
    surrogate : FieldSurrogate
        The PCE of the drifters' velocities (T steps of (ny, nx) cells, k
        parameters).
    prior : (xi (k,), info (k, k))
        The current estimate, where the rows are linearised, and the
        information of the prior and every past measurement, both in
        normalised parameters (prior standard deviations); ``info`` is
        symmetric positive definite, in the units of rows whitened to
        ``measurement.sigma_m_s``.
    starts : (j, 2) int
        The UAVs' cells (row, col) now.
    settings : PlanSettings
    step : int
        Database step of the first drop; the horizon is capped at
        ``T - step``.
    spacing : (hx, hy)
        Column and row spacing of the grid, m.
    measurement : MeasurementModel, optional
        The error of a drop's reads (default: ``MeasurementModel()``, 0.05
        m/s, the surrogate's error at scale 1).
    no_fly : (ny, nx) bool, optional
    past_rows : (m, k), optional
        Rows of the past measurements, for ``criterion="paper"`` (which
        stacks past and planned rows; the others take the past through
        ``info``).
    drifters : mapping of database step to (m, 2) cells, optional
        Where the deployed drifters are predicted at each step of the
        horizon; used when ``settings.retrack_m > 0``.

    Returns
    -------
    StepPlan

    Raises
    ------
    InputError
        Bad inputs (the message names them), ``method="exact"`` where it does
        not apply, a relaxation the solver did not solve.
    InfeasibleError
        No plan satisfies the reach, no-fly and separation constraints.
    """
    t0 = time.perf_counter()
    problem, rows, meas = _setup(
        surrogate, prior, starts, settings, step=step, spacing=spacing, measurement=measurement,
        no_fly=no_fly, past_rows=past_rows, drifters=drifters,
    )  # fmt: skip
    k, h = surrogate.k, problem.horizon
    method = settings.method
    exact_fits = (
        problem.criterion == "a_opt" and problem.j == 2 and h == 2 and k <= 4
        and settings.retrack_m == 0 and meas.rows_per_drop == 2
    )  # fmt: skip
    if method == "auto":
        method = "exact" if exact_fits else "greedy"
    if method == "exact":
        if not exact_fits:
            raise InputError(
                "method 'exact' is for 2 UAVs x 2 steps, criterion a_opt, k <= 4 and no "
                f"re-tracking; got {problem.j} UAVs x {h} steps, {problem.criterion}, k={k}, "
                f"retrack_m={settings.retrack_m}"
            )
        plan: DropPlan = solve_two_step_exact(rows, problem)
    else:
        plan = solve_drops(rows, problem, method=method, exchange_rounds=settings.exchange_rounds)
    t1 = time.perf_counter()
    proven = plan.method in ("exact", "exhaustive")
    lower, bound_method, bound_s = plan.lower_bound, "fw" if plan.lower_bound else None, 0.0
    wanted = not proven and lower is None and problem.criterion == "a_opt"
    if wanted and settings.certify is None:  # when cheap
        cheap = settings.bound == "fw" or _candidates(problem) <= settings.certify_max_candidates
        wanted = cheap
    elif wanted:
        wanted = bool(settings.certify)
    if wanted:
        bound = bound_drops(rows, problem, method=settings.bound)
        lower, bound_method, bound_s = bound.lower, bound.method, bound.seconds
    gap = 0.0 if proven else (None if lower is None else certified_gap(plan.value, lower))
    return StepPlan(
        cells=plan.cells, value=plan.value, criterion=problem.criterion, method=plan.method,
        proven_optimal=proven, lower_bound=lower, gap=gap, bound_method=bound_method,
        plan_s=t1 - t0, bound_s=bound_s, evaluations=plan.evaluations,
    )  # fmt: skip


def certify_plan(
    plan: StepPlan,
    surrogate: FieldSurrogate,
    prior: tuple[NDArray[np.float64], NDArray[np.float64]],
    starts: NDArray[np.int64],
    settings: PlanSettings,
    *,
    step: int,
    spacing: tuple[float, float],
    measurement: MeasurementModel | None = None,
    no_fly: NDArray[np.bool_] | None = None,
    past_rows: NDArray[np.float64] | None = None,
    drifters: Mapping[int, NDArray[np.int64]] | None = None,
) -> StepPlan:
    """``plan`` (from :func:`plan_step` with the same inputs) with its certified gap.

    The lower bound of the convex relaxation (:func:`~swarm.sensing.relax.bound_drops`,
    by ``settings.bound``: ``"cvxpy"``, the SDP, or ``"fw"``) whatever its size;
    for a plan already proven optimal, or one whose criterion has no relaxation
    (not ``a_opt``), the plan as it is. Lets a caller plan at once and certify
    later (e.g. on a worker thread).
    """
    if plan.proven_optimal or plan.lower_bound is not None or plan.criterion != "a_opt":
        return plan
    problem, rows, _ = _setup(
        surrogate, prior, starts, settings, step=step, spacing=spacing, measurement=measurement,
        no_fly=no_fly, past_rows=past_rows, drifters=drifters,
    )  # fmt: skip
    bound = bound_drops(rows, problem, method=settings.bound)
    return dataclasses.replace(
        plan, lower_bound=bound.lower, gap=certified_gap(plan.value, bound.lower),
        bound_method=bound.method, bound_s=bound.seconds,
    )  # fmt: skip
