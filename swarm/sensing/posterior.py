"""The posterior of the flood parameters on the flood model, by local re-fits.

The global PCE database is fitted once, over the whole prior; as the
measurements come in, the posterior shrinks to a small part of it, where the
global surrogate's error (largest at the moving wet/dry edge) is larger than
what the data can resolve. So each estimate re-fits a **local surrogate**
around the current posterior and updates the posterior on it
(:func:`update_posterior`):

1. **Local fit** (:func:`fit_local`): the flood model runs at the posterior
   mean and at ``mean +- step_q u_q`` along each eigenvector ``u_q`` of the
   posterior covariance, ``step_q`` its standard deviation clipped to
   ``[min_step, max_step]`` prior SDs (a star design of 2k + 1 runs; 9 for the
   canyon's 4 parameters, 0.03 s each at 50 x 50). A least-squares linear fit
   through them gives every field (vx, vy, depth) at every cell and step as
   ``f(xi) = f(c) + J (xi - c)``, and the fit's residual standard deviation
   per cell and step: the local first-order PCE that the agents plan on
   (:meth:`LocalFit.database`, a database of order 1). A fit over points one
   posterior SD apart is smooth where finite differences of the model (steps
   of 0.05 prior SD) jitter.
2. **Update**: the measurements (velocity, depth; :class:`Reads`) read the
   local fit bilinearly at the drifters' positions; their error covariance
   is the instrument's (uniform velocity error of bound delta, Gaussian depth
   error), the local fit's residual, and the **model error**
   (:class:`ModelError`): the flood model is not the flood, and its errors are
   correlated in space and time, so they enter as a full covariance, not as
   independent noise (independent errors make the posterior over-confident).
   With the prior N(0, I), the Gauss-Newton step on the local fit gives the
   new mean and covariance (Laplace).
3. **Iterate**: re-fit at the new mean until the mean moves less than
   ``tol`` posterior SDs (0.25: the fit spans one SD around its centre); a
   step that raises the objective (misfit plus prior) on the model itself is
   halved. Started from the previous posterior, one or two re-fits per
   estimate.

The 90 % credible interval of each parameter is ``mean +- 1.645 sd``; the
set-membership bounds use the same local fit
(:func:`~swarm.sensing.estimate.set_membership`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import InputError
from swarm.pce.database import CoefficientDatabase
from swarm.pce.expansion import multi_indices
from swarm.sensing.estimate import MembershipBounds, set_membership

if TYPE_CHECKING:
    from concurrent.futures import Executor

    from swarm.sensing.local import LocalSurrogate

log = logging.getLogger(__name__)

__all__ = [
    "CI90_Z",
    "FieldsFn",
    "LocalFit",
    "ModelError",
    "Posterior",
    "Reads",
    "error_covariance",
    "fields_function",
    "fit_local",
    "prior_posterior",
    "update_posterior",
]

#: ``fields(points (n, k)) -> (n, T, ny, nx, 3)``: the flood model's (vx, vy, depth) at
#: normalised parameters, every cell and output step (the caller may run them in parallel).
FieldsFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]

#: Half-width of a central 90 % interval of a Gaussian, in standard deviations.
CI90_Z = 1.6448536269514722

#: Observable kinds, in the order of a read's rows.
KINDS = ("vx", "vy", "depth")


@dataclass(frozen=True, eq=False)
class ModelError:
    """The flood model's error against the flood, per observable (standard deviations).

    A velocity component's error has the standard deviation
    ``sqrt(velocity_floor^2 + (velocity_rel * |v|)^2)``, the depth's
    ``sqrt(depth_floor^2 + (depth_rel * h)^2)`` (``|v|``, ``h``: the values
    measured). Errors of the same kind at distance ``d`` (m) and flood-time
    lag ``dt`` (s) are correlated as

        rho = (corr_map + corr_local exp(-d^2 / (2 L^2))) exp(-|dt| / T),

    a map-wide part (an offset the whole flood shares, e.g. from the rain
    the model does not have), a local part of length ``L``, and the rest
    (``1 - corr_map - corr_local``) independent per read; different kinds are
    independent. The defaults are placeholders;
    :func:`swarm.world.calibrate.calibrate_model_error` measures them.
    """

    velocity_floor_m_s: float = 0.02
    velocity_rel: float = 0.1
    depth_floor_m: float = 0.01
    depth_rel: float = 0.1
    corr_length_m: float = 300.0
    corr_time_s: float = 900.0
    corr_map: float = 0.0
    corr_local: float = 1.0
    #: (S, ny, nx, 3) error SD per cell, step and kind (vx, vy, depth), from database step
    #: ``map_first`` on; where given it replaces the floor and relative parts
    sd_map: NDArray[np.float64] | None = field(default=None, repr=False, compare=False)
    map_first: int = 0

    def __post_init__(self) -> None:
        if self.sd_map is not None:
            m = np.asarray(self.sd_map, dtype=np.float64)
            if m.ndim != 4 or m.shape[-1] != 3 or not (np.isfinite(m).all() and (m > 0).all()):
                raise InputError(
                    f"model error sd_map must be (S, ny, nx, 3), finite, > 0: {m.shape}"
                )
            object.__setattr__(self, "sd_map", m)
        for name in (
            "velocity_floor_m_s", "velocity_rel", "depth_floor_m", "depth_rel", "corr_map",
            "corr_local",
        ):  # fmt: skip
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"model error {name} must be finite and >= 0, got {v}")
        for name in ("corr_length_m", "corr_time_s"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"model error {name} must be finite and > 0, got {v}")
        if self.corr_map + self.corr_local > 1.0 + 1e-9:
            raise InputError(
                f"model error corr_map + corr_local must be <= 1, got "
                f"{self.corr_map} + {self.corr_local}"
            )

    def sd(
        self,
        kind: ArrayLike,
        value: ArrayLike,
        step: ArrayLike | None = None,
        pos: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """(n,) error SD of observables of ``kind`` (0 vx, 1 vy, 2 depth) of ``value``.

        With a map and the observables' database ``step`` and ``pos`` ((row,
        col) in cell-centre units): the map, read bilinearly (its nearest step
        outside its range).
        """
        k = np.asarray(kind).reshape(-1)
        if self.sd_map is not None and step is not None and pos is not None:
            from swarm.sensing.inverse import bilinear_stencil

            m = self.sd_map
            st = np.clip(np.asarray(step, dtype=np.int64).reshape(-1) - self.map_first, 0,
                         m.shape[0] - 1)  # fmt: skip
            p = np.asarray(pos, dtype=np.float64).reshape(-1, 2)
            corners, w = bilinear_stencil(p, m.shape[1], m.shape[2])
            vals = m[st[:, None], corners[..., 0], corners[..., 1], k[:, None]]
            return np.asarray((w * vals).sum(axis=1))
        v = np.abs(np.asarray(value, dtype=np.float64)).reshape(-1)
        vel = np.hypot(self.velocity_floor_m_s, self.velocity_rel * v)
        dep = np.hypot(self.depth_floor_m, self.depth_rel * v)
        return np.where(k == 2, dep, vel)

    def sd_field(self, values: NDArray[np.float64], first: int) -> NDArray[np.float64]:
        """(L, ny, nx, 3) error SD of fields ``values`` of database steps ``first ..``."""
        shape = values.shape
        if self.sd_map is not None and self.sd_map.shape[1:] == shape[1:]:
            st = np.clip(np.arange(first, first + shape[0]) - self.map_first, 0,
                         self.sd_map.shape[0] - 1)  # fmt: skip
            return np.asarray(self.sd_map[st])
        kind = np.broadcast_to(np.arange(3), shape).ravel()
        return self.sd(kind, values.ravel()).reshape(shape)

    def correlation(self, d2: NDArray[np.float64], dt: NDArray[np.float64]) -> NDArray[np.float64]:
        """Correlation of two errors of one kind at squared distance ``d2`` and lag ``dt``
        (off the diagonal: the independent part is not in it)."""
        space = self.corr_map + self.corr_local * np.exp(-0.5 * d2 / self.corr_length_m**2)
        return np.asarray(space * np.exp(-np.abs(dt) / self.corr_time_s))

    def covariance(
        self,
        kind: NDArray[np.int64],
        xy_m: NDArray[np.float64],
        time_s: NDArray[np.float64],
        sd: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """(n, n) covariance of the model errors of n observables (class docstring)."""
        d2 = ((xy_m[:, None, :] - xy_m[None, :, :]) ** 2).sum(axis=-1)
        dt = np.abs(time_s[:, None] - time_s[None, :])
        rho = self.correlation(d2, dt) * (kind[:, None] == kind[None, :])
        rho[np.diag_indices_from(rho)] = 1.0
        return np.asarray(rho * np.outer(sd, sd))


@dataclass(frozen=True)
class Reads:
    """Drifter reads for the posterior: velocity and depth, each optional per read.

    Attributes
    ----------
    steps : (m,) int
        Database step of each read.
    pos : (m, 2) float
        Where the drifter was, (row, col) in cell-centre coordinates of the
        map grid (cell (r, c)'s centre is (r, c)).
    xy_m : (m, 2) float
        The same in metres (x east, y south), for the error correlation.
    time_s : (m,) float
        Flood time of each read, s.
    velocity : (m, 2) float
        Measured (vx, vy), m/s; NaN where the read has no velocity (a stranded
        drifter's says nothing about the flow).
    velocity_bound : (m,) float
        Bound of the uniform velocity error per component, m/s (> 0).
    depth : (m,) float
        Measured depth, m; NaN where there is none.
    depth_sd : (m,) float
        Standard deviation of the depth error, m (> 0).
    """

    steps: NDArray[np.int64]
    pos: NDArray[np.float64]
    xy_m: NDArray[np.float64]
    time_s: NDArray[np.float64]
    velocity: NDArray[np.float64]
    velocity_bound: NDArray[np.float64]
    depth: NDArray[np.float64]
    depth_sd: NDArray[np.float64]

    @classmethod
    def build(
        cls,
        steps: ArrayLike,
        pos: ArrayLike,
        xy_m: ArrayLike,
        time_s: ArrayLike,
        velocity: ArrayLike,
        velocity_bound: ArrayLike,
        depth: ArrayLike,
        depth_sd: ArrayLike,
    ) -> Reads:
        """Validated reads (bounds and SDs may be one value for all)."""
        st = np.asarray(steps, dtype=np.int64).reshape(-1)
        m = st.shape[0]

        def arr(a: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.float64]:
            x = np.asarray(a, dtype=np.float64)
            return np.broadcast_to(x, shape).astype(np.float64) if x.size <= 1 else x.reshape(shape)

        out = cls(
            steps=st, pos=arr(pos, (m, 2)), xy_m=arr(xy_m, (m, 2)), time_s=arr(time_s, (m,)),
            velocity=arr(velocity, (m, 2)), velocity_bound=arr(velocity_bound, (m,)),
            depth=arr(depth, (m,)), depth_sd=arr(depth_sd, (m,)),
        )  # fmt: skip
        for name in ("pos", "xy_m", "time_s", "velocity_bound", "depth_sd"):
            if not np.isfinite(getattr(out, name)).all():
                raise InputError(f"reads: {name} contains NaN or inf")
        if (out.velocity_bound <= 0).any() or (out.depth_sd <= 0).any():
            raise InputError("reads: velocity bounds and depth errors must be > 0")
        if np.isinf(out.velocity).any() or np.isinf(out.depth).any():
            raise InputError("reads: a velocity or depth is infinite")
        return out

    @property
    def m(self) -> int:
        """Number of reads."""
        return int(self.steps.shape[0])

    def stacked(
        self,
    ) -> tuple[
        NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
        NDArray[np.float64],
    ]:  # fmt: skip
        """(read index, kind, value, instrument SD, instrument bound) of every scalar observable."""
        idx, kind, val, sd, bound = [], [], [], [], []
        for q in range(3):
            col = self.velocity[:, q] if q < 2 else self.depth
            ok = np.nonzero(np.isfinite(col))[0]
            idx.append(ok)
            kind.append(np.full(len(ok), q))
            val.append(col[ok])
            if q < 2:
                sd.append(self.velocity_bound[ok] / np.sqrt(3.0))
                bound.append(self.velocity_bound[ok])
            else:
                sd.append(self.depth_sd[ok])
                bound.append(3.0 * self.depth_sd[ok])
        order = np.lexsort((np.concatenate(kind), np.concatenate(idx)))
        return (
            np.concatenate(idx)[order].astype(np.int64),
            np.concatenate(kind)[order].astype(np.int64),
            np.concatenate(val)[order],
            np.concatenate(sd)[order],
            np.concatenate(bound)[order],
        )


def _fields_at(
    scenario: Any, mean: NDArray[np.float64], std: NDArray[np.float64], x: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(vx, vy, depth) of the scenario's flood model at normalised point ``x``, (T, ny, nx, 3)."""
    from swarm.pce.build import run_member

    r = run_member(scenario, mean + std * x)
    return np.stack([r["vx"], r["vy"], r["depth"]], axis=-1)


def fields_function(
    scenario: Any, *, workers: int = 1, executor: Executor | None = None,
    timeout_s: float | None = 600.0,
) -> FieldsFn:  # fmt: skip
    """``fields(points)``: the scenario's flood model (vx, vy, depth) at normalised points.

    The points run on ``executor`` when given (e.g. a Dask cluster's,
    :func:`swarm.pce.cluster.ensemble_executor`; each point is a pure function of
    the scenario, so the result is the same on any machine of the same CPU and
    software), else on ``workers`` local threads (the model releases the GIL).
    A call on the executor that fails (a lost scheduler, no workers left) or
    takes over ``timeout_s`` is logged as a warning and run on the local threads
    instead, and so is every later call: a running ground does not stop for its
    cluster. ``fields.fallbacks`` counts those changes (0 or 1).
    """
    mean = np.array([p.mean for p in scenario.priors])
    std = np.array([p.std for p in scenario.priors])
    one = partial(_fields_at, scenario, mean, std)
    state: dict[str, Any] = {"executor": executor}

    def fields(points: NDArray[np.float64]) -> NDArray[np.float64]:
        pts = [np.array(p, dtype=np.float64) for p in np.atleast_2d(points)]
        ex = state["executor"]
        if ex is not None:
            try:
                return np.stack(list(ex.map(one, pts, timeout=timeout_s)))
            except InputError:
                raise  # the model refused the point: it would here too
            except Exception as exc:  # the cluster's errors are its own types
                log.warning(
                    "the executor's model runs failed (%s: %s): running them on %d local "
                    "thread(s) from now on", type(exc).__name__, exc, max(1, workers),
                )  # fmt: skip
                state["executor"] = None
                fields.fallbacks += 1  # type: ignore[attr-defined]
        if workers <= 1 or len(pts) == 1:
            return np.stack([one(p) for p in pts])
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=workers) as pool:  # the model releases the GIL
            return np.stack(list(pool.map(one, pts)))

    fields.fallbacks = 0  # type: ignore[attr-defined]
    return fields


def _stencil(
    pos: NDArray[np.float64], ny: int, nx: int
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Bilinear corners (n, 4, 2) and weights (n, 4) of (row, col) positions, clamped."""
    from swarm.sensing.inverse import bilinear_stencil

    return bilinear_stencil(pos, ny, nx)


@dataclass(frozen=True, eq=False)
class LocalFit:
    """A first-order surrogate of every field around ``centre`` (module docstring).

    Attributes
    ----------
    centre : (k,)
        Where the fit is centred (normalised parameters).
    steps : (k, k)
        The design's step vectors (columns), normalised parameters.
    values : (T, ny, nx, 3)
        (vx, vy, depth) of the model at ``centre``.
    jac : (T, ny, nx, 3, k)
        Their derivatives by the parameters (the fit's slopes).
    residual_sd : (T, ny, nx, 3)
        Residual standard deviation of the linear fit over the design points.
    runs : int
        Model runs of the fit.
    seconds : float
    """

    centre: NDArray[np.float64]
    steps: NDArray[np.float64]
    values: NDArray[np.float64]
    jac: NDArray[np.float64]
    residual_sd: NDArray[np.float64]
    runs: int
    seconds: float

    @property
    def k(self) -> int:
        """Number of parameters."""
        return int(self.centre.shape[0])

    def predict(
        self, xi: ArrayLike, reads: Reads, kind: NDArray[np.int64], idx: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(value (n,), rows (n, k), fit residual SD (n,)) of observables at ``xi``.

        ``kind`` and ``idx`` are from :meth:`Reads.stacked`: observable n is
        kind ``kind[n]`` of read ``idx[n]``, read bilinearly at its position.
        """
        x = np.asarray(xi, dtype=np.float64).reshape(-1)
        _, ny, nx, _ = self.values.shape
        corners, w = _stencil(reads.pos[idx], ny, nx)
        st = reads.steps[idx][:, None]
        r, c, q = corners[..., 0], corners[..., 1], kind[:, None]
        val = (w * self.values[st, r, c, q]).sum(axis=1)
        jac = np.einsum("nq,nqk->nk", w, self.jac[st, r, c, q])
        res = (w * self.residual_sd[st, r, c, q]).sum(axis=1)
        return val + jac @ (x - self.centre), jac, res

    def surrogate(
        self, xi: ArrayLike, model_error: ModelError, *, first: int = 0, steps: int | None = None
    ) -> LocalSurrogate:
        """The fit as a :class:`~swarm.sensing.local.LocalSurrogate` at ``xi``, for
        database steps ``first`` to ``first + steps - 1`` (default: to the last).

        Its values are the fit's at ``xi``; its error is the fit residual and
        the model error at those values.
        """
        from swarm.sensing.local import LocalSurrogate

        x = np.asarray(xi, dtype=np.float64).reshape(-1)
        last = self.values.shape[0] if steps is None else min(first + steps, self.values.shape[0])
        if not 0 <= first < last:
            raise InputError(f"local surrogate: steps {first}..{last - 1} are empty")
        jac = self.jac[first:last]
        vals = self.values[first:last] + jac @ (x - self.centre)
        res = self.residual_sd[first:last]
        return LocalSurrogate(x, first, vals, jac, np.hypot(res, model_error.sd_field(vals, first)))

    def database(
        self, template: CoefficientDatabase, model_error: ModelError | None = None
    ) -> CoefficientDatabase:
        """The fit as a PCE database of order 1 over the template's grid, times and priors.

        ``f(xi) = (f(c) - J c) + J xi``: Hermite He_1(xi) = xi, so the
        coefficients are the fit's intercept and slopes. The error maps are
        the fit's residual and, with ``model_error``, the model error at the
        fitted values (independent per cell: what a planner can score).
        """
        k = self.k
        if len(template.priors) != k:
            raise InputError(f"template has {len(template.priors)} parameters, the fit {k}")
        t, ny, nx, _ = self.values.shape
        if (t, ny, nx) != (template.times_s.size, template.grid.ny, template.grid.nx):
            raise InputError("the fit's steps and grid are not the template database's")
        coef, maps = {}, {}
        for q, name in enumerate(KINDS):
            j = np.moveaxis(self.jac[..., q, :], -1, 0)  # (k, T, ny, nx)
            c0 = self.values[..., q] - np.tensordot(self.centre, j, axes=1)
            coef[name] = np.concatenate([c0[None], j])
            e = self.residual_sd[..., q]
            if model_error is not None:
                e = np.hypot(e, model_error.sd_field(self.values, 0)[..., q])
            maps[name] = e
        return CoefficientDatabase(
            grid=template.grid, times_s=template.times_s, priors=template.priors, order=1,
            indices=multi_indices(k, 1), coef=coef, members=self.runs, error_maps=maps,
        )  # fmt: skip


def fit_local(
    fields: FieldsFn,
    centre: ArrayLike,
    cov: ArrayLike,
    *,
    min_step: float = 0.05,
    max_step: float = 1.0,
    box: float = 4.0,
) -> LocalFit:
    """Fit the local first-order surrogate around (``centre``, ``cov``) (module docstring).

    Raises
    ------
    InputError
        A bad centre or covariance, or ``fields`` returning the wrong shape.
    """
    t0 = time.perf_counter()
    c = np.asarray(centre, dtype=np.float64).reshape(-1)
    k = c.shape[0]
    s = np.asarray(cov, dtype=np.float64)
    if s.shape != (k, k) or not (np.isfinite(c).all() and np.isfinite(s).all()):
        raise InputError(f"local fit: centre (k,) and covariance (k, k) must be finite, k={k}")
    if not 0 < min_step <= max_step:
        raise InputError(f"local fit: need 0 < min_step <= max_step, got {min_step}, {max_step}")
    lam, u = np.linalg.eigh(0.5 * (s + s.T))
    step = np.clip(np.sqrt(np.clip(lam, 0.0, None)), min_step, max_step)
    d = u * step[None, :]  # columns: step vectors
    pts = np.vstack([c[None], c[None] + d.T, c[None] - d.T])
    pts = np.clip(pts, -box, box)
    out = np.asarray(fields(pts), dtype=np.float64)
    if out.ndim != 5 or out.shape[0] != len(pts) or out.shape[-1] != 3:
        raise InputError(
            f"local fit: fields returned {out.shape}, expected ({len(pts)}, T, ny, nx, 3)"
        )
    x = np.column_stack([np.ones(len(pts)), pts - c[None]])  # (n, k + 1)
    flat = out.reshape(len(pts), -1)
    beta = np.linalg.pinv(x) @ flat  # (k + 1, F): least squares, the small design inverted once
    resid = flat - x @ beta
    dof = max(len(pts) - k - 1, 1)
    shape = out.shape[1:]
    return LocalFit(
        centre=c, steps=d, values=out[0],  # the model at the centre itself
        jac=np.moveaxis(beta[1:].reshape((k, *shape)), 0, -1),
        residual_sd=np.sqrt((resid**2).sum(axis=0) / dof).reshape(shape),
        runs=len(pts), seconds=time.perf_counter() - t0,
    )  # fmt: skip


@dataclass(frozen=True, eq=False)
class Posterior:
    """The posterior of the normalised parameters given every read (module docstring).

    Attributes
    ----------
    mean, cov : (k,), (k, k)
    fit : LocalFit
        The local surrogate the posterior was computed on.
    iterations : int
        Re-fits of this update.
    objective : float
        Misfit (whitened by the full error covariance) plus prior, at ``mean``.
    n_obs : int
        Scalar observables used (velocity components and depths).
    membership : MembershipBounds or None
        Set-membership interval of each parameter on the local fit (None: no reads).
    seconds : float
    """

    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    fit: LocalFit
    iterations: int
    objective: float
    n_obs: int
    membership: MembershipBounds | None
    seconds: float

    @property
    def sd(self) -> NDArray[np.float64]:
        """Posterior standard deviation of each parameter."""
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))

    @property
    def ci90(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(lower, upper) of each parameter's central 90 % credible interval."""
        return self.mean - CI90_Z * self.sd, self.mean + CI90_Z * self.sd


def error_covariance(
    reads: Reads,
    idx: NDArray[np.int64],
    kind: NDArray[np.int64],
    val: NDArray[np.float64],
    sd: NDArray[np.float64],
    fit_sd: NDArray[np.float64],
    model_error: ModelError,
) -> NDArray[np.float64]:
    """Full error covariance of the observables: instrument + fit residual + model error."""
    ms = model_error.sd(kind, val, reads.steps[idx], reads.pos[idx])
    r = model_error.covariance(kind, reads.xy_m[idx], reads.time_s[idx], ms)
    r[np.diag_indices_from(r)] += sd * sd + fit_sd * fit_sd
    return r


def update_posterior(
    reads: Reads,
    fields: FieldsFn,
    model_error: ModelError,
    start: Posterior,
    *,
    iterations: int = 4,
    tol: float = 0.25,
    min_step: float = 0.05,
    max_step: float = 1.0,
    box: float = 4.0,
) -> Posterior:
    """The posterior given ``reads``, from the previous one (``start``; see :func:`prior_posterior`).

    See the module docstring. With no reads it is the prior N(0, I) on the
    start's fit.
    """
    t0 = time.perf_counter()
    fit = start.fit
    k = fit.k
    if reads.m == 0:
        return Posterior(np.zeros(k), np.eye(k), fit, 0, 0.0, 0, None, time.perf_counter() - t0)
    idx, kind, y, sd, bound = reads.stacked()
    # instrument + model error: fixed over the iterations (it depends on the data only)
    r0 = error_covariance(reads, idx, kind, y, sd, np.zeros_like(y), model_error)
    l0 = np.linalg.cholesky(r0)

    def objective(f: LocalFit) -> float:
        pred, _, _ = f.predict(f.centre, reads, kind, idx)
        z = np.linalg.solve(l0, y - pred)
        return float(z @ z + f.centre @ f.centre)

    def gauss_newton(f: LocalFit) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        pred, h, fsd = f.predict(f.centre, reads, kind, idx)
        chol = np.linalg.cholesky(r0 + np.diag(fsd * fsd))
        hw = np.linalg.solve(chol, h)
        rw = np.linalg.solve(chol, y - pred + h @ f.centre)
        info = hw.T @ hw + np.eye(k)
        cov = np.linalg.inv(info)
        mean = np.clip(np.linalg.solve(info, hw.T @ rw), -box, box)
        d = mean - f.centre
        return mean, 0.5 * (cov + cov.T), float(np.sqrt(d @ info @ d))

    best = objective(fit)
    refits = 0
    mean, cov, move = gauss_newton(fit)
    for _ in range(max(1, iterations)):
        if move < tol:
            break
        trial, new = mean, None
        for _half in range(3):  # damped: a step that raises the objective is halved
            cand = fit_local(fields, trial, cov, min_step=min_step, max_step=max_step, box=box)
            refits += 1
            value = objective(cand)
            if value <= best + 1e-9 * max(best, 1.0):
                new = cand
                break
            trial = 0.5 * (trial + fit.centre)
        if new is None:  # no better point along the step: the fit's centre is the estimate
            mean, cov, _ = gauss_newton(fit)
            mean = fit.centre.copy()
            break
        fit, best = new, value
        mean, cov, move = gauss_newton(fit)
    else:
        mean = fit.centre.copy()  # out of iterations: the last verified point
    pred, h, fsd = fit.predict(fit.centre, reads, kind, idx)
    ms = model_error.sd(kind, y, reads.steps[idx], reads.pos[idx])
    membership = set_membership(h, y - pred + h @ fit.centre, bound + 3.0 * (ms + fsd), box=box)
    return Posterior(
        mean=mean, cov=cov, fit=fit, iterations=refits, objective=best, n_obs=len(y),
        membership=membership, seconds=time.perf_counter() - t0,
    )  # fmt: skip


def prior_posterior(fields: FieldsFn, k: int, **fit_kw: float) -> Posterior:
    """The prior N(0, I) as a :class:`Posterior`, with the local fit around it."""
    t0 = time.perf_counter()
    fit = fit_local(fields, np.zeros(k), np.eye(k), **fit_kw)
    return Posterior(np.zeros(k), np.eye(k), fit, 1, 0.0, 0, None, time.perf_counter() - t0)
