"""The ground station's inverse model: flood parameters from drifter velocities, on the PCE.

Observations are drifter velocity measurements ``y`` (vx, vy) in cells at
database steps, each with an error bound ``delta`` per component (uniform
errors: standard deviation delta / sqrt 3). The velocity PCE is nonlinear
for order > 1, so the estimate is the maximum a posteriori one with the
prior N(0, I) in normalised parameters, by Gauss-Newton: linearise at the
current estimate (:class:`~swarm.sensing.model.VelocitySurrogate`), solve the
weighted least squares with the prior (:func:`~swarm.sensing.estimate.least_squares`),
repeat. A first-order PCE is linear: one iteration is exact.

Each row's error variance is the instrument's plus the surrogate's own error
in that cell and step (the database's hold-out maps), times
``model_error_scale`` (0 leaves it out: a PCE that is the truth, in tests).

The set-membership bounds use the model linearised at the estimate with the
bounds delta + 3 sigma_model (:func:`~swarm.sensing.estimate.set_membership`).

Where the flood model itself can run (the ground station),
:func:`refine_on_model` refines the estimate on it: the surrogate's error
then stays out of the estimate.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import InputError
from swarm.sensing.estimate import Estimate, MembershipBounds, least_squares, set_membership
from swarm.sensing.model import VelocitySurrogate

__all__ = [
    "ModelFn",
    "Observations",
    "bilinear_stencil",
    "flood_model_at",
    "linearised",
    "map_estimate",
    "membership_bounds",
    "refine_on_model",
]


@dataclass(frozen=True)
class Observations:
    """Drifter velocity measurements.

    Attributes
    ----------
    steps : ndarray (m,) int
        Database step of each measurement.
    cells : ndarray (m, 2) int
        (row, col) of the drifter.
    y : ndarray (m, 2)
        Measured (vx, vy), m/s (vx east, vy south, like the flood model).
    bound : ndarray (m, 2)
        Error bound of each component, m/s, > 0.
    pos : ndarray (m, 2) float or None
        Where in the grid each drifter was, in (row, col) cell-centre
        coordinates (cell (r, c)'s centre is (r, c)): the model is then read
        bilinearly between the four nearest cell centres, as a drifter samples
        the flow at its position, not at its cell's centre. None: at ``cells``.
    """

    steps: NDArray[np.int64]
    cells: NDArray[np.int64]
    y: NDArray[np.float64]
    bound: NDArray[np.float64]
    pos: NDArray[np.float64] | None = None

    @classmethod
    def build(
        cls,
        steps: ArrayLike,
        cells: ArrayLike,
        y: ArrayLike,
        bound: ArrayLike,
        pos: ArrayLike | None = None,
    ) -> Observations:
        """Validated observations; ``bound`` may be one value or (m,) or (m, 2)."""
        st = np.asarray(steps, dtype=np.int64).reshape(-1)
        m = st.shape[0]
        c = np.asarray(cells, dtype=np.int64).reshape(m, 2) if m else np.zeros((0, 2), np.int64)
        yy = np.asarray(y, dtype=np.float64).reshape(m, 2) if m else np.zeros((0, 2))
        b = np.asarray(bound, dtype=np.float64)
        b = np.broadcast_to(b.reshape(m, 1) if b.ndim == 1 else b, (m, 2)).copy()
        if not (np.isfinite(yy).all() and np.isfinite(b).all()):
            raise InputError("observations contain NaN or inf")
        if (b <= 0).any():
            raise InputError("measurement error bounds must be > 0")
        p = None
        if pos is not None:
            p = np.asarray(pos, dtype=np.float64).reshape(m, 2) if m else np.zeros((0, 2))
            if not np.isfinite(p).all():
                raise InputError("observation positions contain NaN or inf")
        return cls(steps=st, cells=c, y=yy, bound=b, pos=p)

    @property
    def m(self) -> int:
        """Number of measurements."""
        return int(self.steps.shape[0])

    def check(self, sur: VelocitySurrogate) -> None:
        """Raise InputError when a measurement is outside the database's grid or steps."""
        t, ny, nx = sur.shape
        if self.m == 0:
            return
        if self.steps.min() < 0 or self.steps.max() >= t:
            raise InputError(f"a measurement's step is outside the database's 0..{t - 1}")
        r, c = self.cells[:, 0], self.cells[:, 1]
        if r.min() < 0 or c.min() < 0 or r.max() >= ny or c.max() >= nx:
            raise InputError(f"a measurement's cell is outside the {ny}x{nx} grid")


def linearised(
    sur: VelocitySurrogate, obs: Observations, xi: ArrayLike, *, model_error_scale: float = 1.0
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Rows A (2m, k), y - intercept (2m,) and surrogate sigma (2m,) at ``xi``.

    Rows are ordered measurement by measurement, vx then vy.
    """
    x = np.asarray(xi, dtype=np.float64).reshape(-1)
    k = sur.k
    a = np.zeros((obs.m, 2, k))
    r = np.zeros((obs.m, 2))
    sm = np.zeros((obs.m, 2))
    _, ny, nx = sur.shape
    for t in np.unique(obs.steps):
        idx = np.nonzero(obs.steps == t)[0]
        if obs.pos is None:
            v, jac = sur.at(x, int(t), obs.cells[idx])
            sig = sur.model_sigma(int(t), obs.cells[idx]) if model_error_scale > 0 else None
        else:
            corners, w = bilinear_stencil(obs.pos[idx], ny, nx)
            n = idx.shape[0]
            v4, j4 = sur.at(x, int(t), corners.reshape(-1, 2))
            v = np.einsum("nq,nqd->nd", w, v4.reshape(n, 4, 2))
            jac = np.einsum("nq,nqdk->ndk", w, j4.reshape(n, 4, 2, k))
            sig = None
            if model_error_scale > 0:
                s4 = sur.model_sigma(int(t), corners.reshape(-1, 2)).reshape(n, 4)
                sig = (w * s4).sum(axis=1)
        a[idx] = jac
        r[idx] = obs.y[idx] - (v - jac @ x)
        if sig is not None:
            sm[idx] = model_error_scale * sig[:, None]
    return a.reshape(-1, k), r.reshape(-1), sm.reshape(-1)


def bilinear_stencil(
    pos: ArrayLike, ny: int, nx: int
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The four cells (n, 4, 2) around each (row, col) position and their weights (n, 4).

    Positions are in cell-centre coordinates and clamped to the grid's centres,
    the weights sum to 1; a position on a centre gives that cell weight 1.
    """
    p = np.atleast_2d(np.asarray(pos, dtype=np.float64))
    fr = np.clip(p[:, 0], 0.0, ny - 1.0)
    fc = np.clip(p[:, 1], 0.0, nx - 1.0)
    r0 = np.minimum(np.floor(fr).astype(np.int64), max(ny - 2, 0))
    c0 = np.minimum(np.floor(fc).astype(np.int64), max(nx - 2, 0))
    r1 = np.minimum(r0 + 1, ny - 1)
    c1 = np.minimum(c0 + 1, nx - 1)
    u, v = fr - r0, fc - c0
    corners = np.stack(
        [np.column_stack(rc) for rc in ((r0, c0), (r0, c1), (r1, c0), (r1, c1))], axis=1
    )
    w = np.column_stack([(1 - u) * (1 - v), (1 - u) * v, u * (1 - v), u * v])
    return corners, w


def map_estimate(
    sur: VelocitySurrogate,
    obs: Observations,
    *,
    model_error_scale: float = 1.0,
    xi0: ArrayLike | None = None,
    iterations: int = 4,
    tol: float = 1e-4,
    box: float = 4.0,
) -> Estimate:
    """Maximum a posteriori parameters (normalised) with their covariance (module docstring).

    With no measurements it is the prior: xi = 0, cov = I.
    """
    obs.check(sur)
    k = sur.k
    if obs.m == 0:
        return Estimate(xi=np.zeros(k), cov=np.eye(k), regularised=True, condition=float("inf"))
    xi = np.zeros(k) if xi0 is None else np.asarray(xi0, dtype=np.float64).reshape(k).copy()
    sn = (obs.bound / np.sqrt(3.0)).reshape(-1)
    n_iter = 1 if int(sur.indices.max()) <= 1 else max(1, iterations)
    est: Estimate | None = None
    for _ in range(n_iter):
        a, r, sm = linearised(sur, obs, xi, model_error_scale=model_error_scale)
        est = least_squares(a, r, np.sqrt(sn * sn + sm * sm), prior=True)
        new = np.clip(est.xi, -box, box)
        moved = float(np.linalg.norm(new - xi))
        xi = new
        if moved < tol:
            break
    assert est is not None
    return Estimate(xi=xi, cov=est.cov, regularised=est.regularised, condition=est.condition)


def membership_bounds(
    sur: VelocitySurrogate,
    obs: Observations,
    xi: ArrayLike,
    *,
    model_error_scale: float = 1.0,
    box: float = 4.0,
) -> MembershipBounds:
    """Set-membership interval of each parameter, on the model linearised at ``xi``."""
    obs.check(sur)
    k = sur.k
    if obs.m == 0:
        return MembershipBounds(lower=-box * np.ones(k), upper=box * np.ones(k), inflation=1.0)
    a, r, sm = linearised(sur, obs, xi, model_error_scale=model_error_scale)
    return set_membership(a, r, obs.bound.reshape(-1) + 3.0 * sm, box=box)


#: ``model(xi) -> (m, 2)``: the flood model's (vx, vy) at the observations, for normalised xi.
ModelFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def refine_on_model(
    model: ModelFn,
    obs: Observations,
    starts: Sequence[ArrayLike],
    *,
    iterations: int = 4,
    fd_step: float = 0.05,
    box: float = 4.0,
    workers: int = 2,
) -> Estimate:
    """Levenberg-Marquardt MAP estimate on the flood model itself (prior N(0, I)).

    The ground station can run the model, so the surrogate's bias need not
    stay in the estimate. From each of ``starts`` (e.g. the PCE estimate, the
    previous refined one and the prior mean; in parallel threads, the model
    releases the GIL): forward-difference Jacobians of the model (k + 1 runs
    per iteration), steps accepted only when they lower the objective
    sum((y - model) / sigma)^2 + |xi|^2. The best end point wins; the
    covariance is the Gauss-Newton one there. Rain rate and roughness trade
    off along a ridge of this objective, so single starts stall at different
    points of it.
    """
    if obs.m == 0:
        raise InputError("refine_on_model needs at least one measurement")
    cands = [np.clip(np.asarray(s, dtype=np.float64).reshape(-1), -box, box) for s in starts]
    if not cands:
        raise InputError("refine_on_model needs a starting point")
    if len(cands) == 1 or workers <= 1:
        results = [_lm(model, obs, x, iterations, fd_step, box) for x in cands]
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=min(workers, len(cands))) as ex:
            results = list(ex.map(lambda x: _lm(model, obs, x, iterations, fd_step, box), cands))
    _, xi, cov = min(results, key=lambda r: r[0])
    return Estimate(xi=xi, cov=cov, regularised=True, condition=float("nan"))


def _lm(
    model: ModelFn,
    obs: Observations,
    x0: NDArray[np.float64],
    iterations: int,
    fd_step: float,
    box: float,
) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """(objective, xi, covariance) of one Levenberg-Marquardt run from ``x0``."""
    y = obs.y.reshape(-1)
    sn = (obs.bound / np.sqrt(3.0)).reshape(-1)
    w = 1.0 / (sn * sn)
    k = x0.shape[0]

    def objective(x: NDArray[np.float64], pred: NDArray[np.float64]) -> float:
        return float((((y - pred) / sn) ** 2).sum() + (x * x).sum())

    xi = x0.copy()
    pred = model(xi).reshape(-1)
    best = objective(xi, pred)
    lam = 1e-2
    jac = np.zeros((y.shape[0], k))

    def jacobian() -> None:
        for q in range(k):
            e = np.zeros(k)
            e[q] = fd_step
            jac[:, q] = (model(xi + e).reshape(-1) - pred) / fd_step

    jacobian()
    for _ in range(iterations):
        f = (jac * w[:, None]).T @ jac + np.eye(k)
        g = (jac * w[:, None]).T @ (y - pred) - xi
        improved = False
        for _try in range(4):
            d = np.linalg.solve(f + lam * np.diag(np.diag(f)), g)
            cand = np.clip(xi + d, -box, box)
            p2 = model(cand).reshape(-1)
            o2 = objective(cand, p2)
            if o2 < best:
                improved = o2 < best - 1e-3 * max(best, 1.0)
                xi, pred, best = cand, p2, o2
                lam = max(lam / 3.0, 1e-4)
                break
            lam *= 4.0
        if not improved:
            break
        jacobian()
    cov = np.linalg.inv((jac * w[:, None]).T @ jac + np.eye(k))
    return best, xi, 0.5 * (cov + cov.T)


def flood_model_at(scenario: Any, obs: Observations) -> ModelFn:
    """``model(xi)``: the scenario's flood model at normalised ``xi``, sampled at the observations."""
    from swarm.pce.build import run_member

    mean = np.array([p.mean for p in scenario.priors])
    std = np.array([p.std for p in scenario.priors])

    def model(xi: NDArray[np.float64]) -> NDArray[np.float64]:
        res = run_member(scenario, mean + std * xi)
        if obs.pos is None:
            r, c = obs.cells[:, 0], obs.cells[:, 1]
            return np.column_stack([res["vx"][obs.steps, r, c], res["vy"][obs.steps, r, c]])
        _, ny, nx = res["vx"].shape
        corners, w = bilinear_stencil(obs.pos, ny, nx)
        st = obs.steps[:, None]
        r, c = corners[..., 0], corners[..., 1]
        return np.column_stack([(w * res[f][st, r, c]).sum(axis=1) for f in ("vx", "vy")])

    return model
