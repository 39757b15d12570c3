"""The planners' surrogate around the current posterior, and the draft rule.

:class:`LocalSurrogate` is the local first-order surrogate the ground
publishes with each estimate (values at the posterior mean, Jacobians and
error per cell for a window of steps; :mod:`swarm.sensing.posterior`), with
the interface of :class:`~swarm.sensing.model.VelocitySurrogate`, so
:func:`~swarm.sensing.step.plan_step` plans on it unchanged.

:func:`plan_wet_step` is the mission's planning step, the same for the agents
and the experiment: no drop where the predicted depth, with its uncertainty,
is below the drifter's draft (:func:`dry_mask`: ``h - 1.28 sd < draft``, 90 %
one-sided, at every step of the horizon; where that leaves a UAV nothing in
reach, at the first step only), nor where the drifter would float off the
map before its read (:func:`exit_mask`); a UAV with no wet cell in reach at
all is left out of the plan (it repositions without dropping).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import InfeasibleError, InputError
from swarm.sensing.measurement import MeasurementModel
from swarm.sensing.model import FieldSurrogate
from swarm.sensing.reachable import reachable_cells
from swarm.sensing.step import PlanSettings, StepPlan, plan_step

__all__ = [
    "Z90",
    "LocalSurrogate",
    "WetPlan",
    "dry_mask",
    "exit_mask",
    "plan_wet_step",
    "towards_water",
]

#: One-sided 90 % quantile of a Gaussian: the draft rule's confidence.
Z90 = 1.2815515655446004


class LocalSurrogate:
    """(vx, vy, depth) = ``values + J (xi - xi0)`` for database steps ``first .. first + L - 1``.

    Parameters
    ----------
    xi0 : (k,)
        Where ``values`` hold (the posterior mean).
    first_step : int
        Database step of ``values[0]``.
    values : (L, ny, nx, 3)
    jac : (L, ny, nx, 3, k)
    error : (L, ny, nx, 3)
        Standard deviation of the surrogate's error (fit residual and model error).
    """

    def __init__(
        self,
        xi0: ArrayLike,
        first_step: int,
        values: ArrayLike,
        jac: ArrayLike,
        error: ArrayLike,
    ) -> None:
        self.xi0 = np.asarray(xi0, dtype=np.float64).reshape(-1)
        self.k = int(self.xi0.shape[0])
        self.values = np.asarray(values, dtype=np.float64)
        self.jac = np.asarray(jac, dtype=np.float64)
        self.error = np.asarray(error, dtype=np.float64)
        n, ny, nx = self.values.shape[:3]
        if (
            self.values.shape != (n, ny, nx, 3)
            or self.jac.shape != (n, ny, nx, 3, self.k)
            or self.error.shape != (n, ny, nx, 3)
            or first_step < 0
        ):
            raise InputError(
                f"local surrogate: values {self.values.shape}, jac {self.jac.shape} and error "
                f"{self.error.shape} do not fit k={self.k} (or first_step {first_step} < 0)"
            )
        self.first = int(first_step)
        #: (database steps, ny, nx): steps before ``first`` are not held
        self.shape = (self.first + n, int(ny), int(nx))
        self.has_depth = True

    def _at(self, xi: ArrayLike, step: int, cells: ArrayLike, q: slice | int) -> tuple[
        NDArray[np.float64], NDArray[np.float64]
    ]:  # fmt: skip
        x = np.asarray(xi, dtype=np.float64).reshape(-1)
        if x.shape != (self.k,) or not np.isfinite(x).all():
            raise InputError(f"xi must be {self.k} finite values, got {x.shape}")
        t = int(step) - self.first
        if not 0 <= t < self.values.shape[0]:
            raise InputError(
                f"step {step} is outside the local surrogate's {self.first}..{self.shape[0] - 1}"
            )
        c = np.atleast_2d(np.asarray(cells, dtype=np.int64))
        j = self.jac[t, c[:, 0], c[:, 1]][:, q]
        return self.values[t, c[:, 0], c[:, 1]][:, q] + j @ (x - self.xi0), j

    def at(self, xi: ArrayLike, step: int, cells: ArrayLike) -> tuple[
        NDArray[np.float64], NDArray[np.float64]
    ]:  # fmt: skip
        """(v (n, 2), jac (n, 2, k)) at ``xi`` for the cells (n, 2) at database ``step``."""
        return self._at(xi, step, cells, slice(0, 2))

    def depth_at(self, xi: ArrayLike, step: int, cells: ArrayLike) -> tuple[
        NDArray[np.float64], NDArray[np.float64]
    ]:  # fmt: skip
        """(h (n,), jac (n, k)) of the depth at ``xi`` for the cells at database ``step``."""
        return self._at(xi, step, cells, 2)

    def _err(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        t = int(step) - self.first
        if not 0 <= t < self.values.shape[0]:
            raise InputError(
                f"step {step} is outside the local surrogate's {self.first}..{self.shape[0] - 1}"
            )
        c = np.atleast_2d(np.asarray(cells, dtype=np.int64))
        return np.asarray(self.error[t, c[:, 0], c[:, 1]])

    def model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) error standard deviation of a velocity component, m/s."""
        e = self._err(step, cells)
        return np.sqrt(0.5 * (e[:, 0] ** 2 + e[:, 1] ** 2))

    def depth_model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) error standard deviation of the depth, m."""
        return self._err(step, cells)[:, 2]


def dry_mask(
    sur: FieldSurrogate,
    xi: ArrayLike,
    cov: ArrayLike,
    steps: range,
    draft_m: float,
) -> NDArray[np.bool_]:
    """(ny, nx) cells where the predicted depth is below ``draft_m`` at 90 % confidence.

    At any database step of ``steps`` that the surrogate holds: ``h - Z90 sd
    < draft`` with ``h`` the depth at ``xi`` and ``sd`` its predictive
    standard deviation, from the posterior covariance ``cov`` and the
    surrogate's own error. A surrogate without depth (a velocity-only
    database) rules out nothing.
    """
    _, ny, nx = sur.shape
    dry = np.zeros((ny, nx), dtype=bool)
    if not getattr(sur, "has_depth", False):
        return dry
    x = np.asarray(xi, dtype=np.float64)
    c = np.asarray(cov, dtype=np.float64)
    cells = np.indices((ny, nx)).reshape(2, -1).T
    lo = getattr(sur, "first", 0)
    for st in steps:
        if not lo <= st < sur.shape[0]:
            continue
        h, j = sur.depth_at(x, st, cells)
        var = np.einsum("ni,ij,nj->n", j, c, j) + sur.depth_model_sigma(st, cells) ** 2
        dry |= (h - Z90 * np.sqrt(var) < draft_m).reshape(ny, nx)
    return dry


def exit_mask(
    sur: FieldSurrogate,
    xi: ArrayLike,
    steps: range,
    drift_s: float,
    spacing: tuple[float, float],
) -> NDArray[np.bool_]:
    """(ny, nx) cells whose drifter is predicted to leave the map before it is read.

    A drifter dropped at a cell's centre moves about ``v drift_s`` before its
    read (``v``: the velocity at ``xi``); one that ends beyond the map's edge
    (with half a cell of margin) floats out and its read says nothing the
    model can use.
    """
    _, ny, nx = sur.shape
    out = np.zeros((ny, nx), dtype=bool)
    if not drift_s > 0:
        return out
    hx, hy = spacing
    cells = np.indices((ny, nx)).reshape(2, -1).T
    x0 = (cells[:, 1] + 0.5) * hx
    y0 = (cells[:, 0] + 0.5) * hy
    lo = getattr(sur, "first", 0)
    for st in steps:
        if not lo <= st < sur.shape[0]:
            continue
        v, _ = sur.at(xi, st, cells)
        x, y = x0 + v[:, 0] * drift_s, y0 + v[:, 1] * drift_s
        gone = (x < 0.5 * hx) | (x > (nx - 0.5) * hx) | (y < 0.5 * hy) | (y > (ny - 0.5) * hy)
        out |= gone.reshape(ny, nx)
    return out


@dataclass(frozen=True, eq=False)
class WetPlan:
    """A team's plan under the draft rule.

    Attributes
    ----------
    able : (j,) bool
        Which UAVs have water in reach and are in ``plan``.
    plan : StepPlan or None
        The plan of the able UAVs (None: none is able).
    dry : (ny, nx) bool
        The cells the plan kept out of.
    moves : (j, 2) int
        Where each UAV goes this step: its first drop, or, for a UAV with no
        water in reach, the cell in reach nearest to the nearest predicted water
        (it repositions without dropping).
    """

    able: NDArray[np.bool_]
    plan: StepPlan | None
    dry: NDArray[np.bool_]
    moves: NDArray[np.int64]

    def cells(self) -> NDArray[np.int64]:
        """(j, h, 2): the plan's cells; a UAV left out at its move for every step."""
        h = 1 if self.plan is None else self.plan.cells.shape[1]
        out = np.repeat(self.moves[:, None, :], h, axis=1)
        if self.plan is not None:
            out[self.able] = self.plan.cells
        return out


def towards_water(
    cell: NDArray[np.int64], radius_m: float, spacing: tuple[float, float],
    dry: NDArray[np.bool_],
) -> NDArray[np.int64]:  # fmt: skip
    """The cell within ``radius_m`` of ``cell`` nearest to the nearest non-dry cell."""
    wet = np.argwhere(~dry)
    if len(wet) == 0:
        return np.asarray(cell, dtype=np.int64)
    hx, hy = spacing
    goal = wet[int(np.argmin(np.hypot((wet[:, 0] - cell[0]) * hy, (wet[:, 1] - cell[1]) * hx)))]
    reach = reachable_cells((int(cell[0]), int(cell[1])), radius_m, spacing, dry.shape)
    d = np.hypot((reach[:, 0] - goal[0]) * hy, (reach[:, 1] - goal[1]) * hx)
    return np.asarray(reach[int(np.argmin(d))], dtype=np.int64)


def _in_reach(
    cell: NDArray[np.int64], settings: PlanSettings, spacing: tuple[float, float],
    dry: NDArray[np.bool_],
) -> bool:  # fmt: skip
    try:
        reachable_cells((int(cell[0]), int(cell[1])), settings.radius_m, spacing, dry.shape,
                        no_fly=dry)  # fmt: skip
    except InfeasibleError:
        return False
    return True


def plan_wet_step(
    sur: FieldSurrogate,
    posterior: tuple[NDArray[np.float64], NDArray[np.float64]],
    starts: NDArray[np.int64],
    settings: PlanSettings,
    *,
    step: int,
    spacing: tuple[float, float],
    measurement: MeasurementModel,
    draft_m: float,
    drift_s: float = 0.0,
    past_rows: NDArray[np.float64] | None = None,
) -> WetPlan:
    """The mission's planning step under the draft rule (module docstring).

    ``sur`` is the estimate's :class:`LocalSurrogate` or, before there is one
    for this step, the global :class:`~swarm.sensing.model.VelocitySurrogate`;
    ``posterior`` is (mean, covariance) of the normalised parameters. With
    ``drift_s`` > 0, cells whose drifter would float off the map in that time
    before its read are kept out too (:func:`exit_mask`).

    Raises
    ------
    InfeasibleError
        No plan meets the reach, draft and separation rules for the UAVs
        that have wet cells in reach.
    """
    xi, cov = posterior
    info = np.linalg.inv(np.asarray(cov, dtype=np.float64))
    info = 0.5 * (info + info.T)
    h = max(1, min(int(settings.horizon), sur.shape[0] - int(step)))
    first_dry = dry_mask(sur, xi, cov, range(step, step + 1), draft_m)
    first_dry |= exit_mask(sur, xi, range(step, step + 1), drift_s, spacing)
    able = np.array([_in_reach(c, settings, spacing, first_dry) for c in starts], dtype=bool)
    moves = np.array(
        [c if ok else towards_water(c, settings.radius_m, spacing, first_dry)
         for c, ok in zip(np.asarray(starts, dtype=np.int64), able, strict=True)],
        dtype=np.int64,
    ).reshape(-1, 2)  # fmt: skip
    if not able.any():
        return WetPlan(able=able, plan=None, dry=first_dry, moves=moves)
    for steps in (range(step, step + h), range(step, step + 1)):
        dry = dry_mask(sur, xi, cov, steps, draft_m) | exit_mask(sur, xi, steps, drift_s, spacing)
        try:
            plan = plan_step(
                sur, (np.asarray(xi, dtype=np.float64), info), starts[able],
                settings if len(steps) == h else _one_step(settings), step=step,
                spacing=spacing, measurement=measurement, no_fly=dry, past_rows=past_rows,
            )  # fmt: skip
        except InfeasibleError:
            if len(steps) == 1:
                raise
            continue  # wet all along the horizon is too strict: the first step only
        moves[able] = plan.first
        return WetPlan(able=able, plan=plan, dry=dry, moves=moves)
    raise AssertionError("unreachable")  # pragma: no cover


def _one_step(settings: PlanSettings) -> PlanSettings:
    import dataclasses

    return dataclasses.replace(settings, horizon=1)
